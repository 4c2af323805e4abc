"""``epipolar board``: print a calibration target at its exact size."""

from __future__ import annotations

from pathlib import Path

import click

from epipolar.cli._common import BOARD, guard_outputs
from epipolar.cli._vocabulary import QUIET
from epipolar.core.units import format_length
from epipolar.targets.board import Board
from epipolar.targets.printing import MAX_DPI, MIN_DPI, Paper, save_board_sheet


@click.command("board")
@click.argument("spec", type=BOARD)
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="File to write: .pdf or .svg (vector) or .png (raster at --dpi).")
@click.option("--paper", type=click.Choice([p.label for p in Paper], case_sensitive=False), default="A4",
              show_default=True, help="Paper size; landscape is chosen when the board needs it.")
@click.option("--dpi", type=click.IntRange(MIN_DPI, MAX_DPI), default=300, show_default=True,
              help="Resolution of a PNG, dots per inch.")
@QUIET
def board(spec: Board, output: Path, paper: str, dpi: int, quiet: bool) -> None:
    """Write a calibration target at exact physical size on one sheet.

    SPEC is a board spec (lengths need a unit) or a YAML/JSON board file. The sheet
    carries the spec, a 100 mm ruler and what to measure after printing, and keeps a white
    border around the pattern, which the detectors need.

    \b
    Examples:
      epipolar board chessboard:9x6:25mm -o board.pdf
          9x6 inner corners (10x7 squares) of 25 mm, on A4 (turned to landscape)
      epipolar board charuco:5x7:40mm:30mm:DICT_5X5_100 -o charuco.pdf --paper A3
          ChArUco, 5x7 squares of 40 mm with 30 mm markers
      epipolar board circles:4x11:20mm:asym -o circles.svg --paper letter
          asymmetric circle grid, 20 mm between rows
      epipolar board chessboard:9x6:25mm -o board.png --dpi 600
          a PNG at 600 dpi, for print shops that want an image

    \b
    Print at 100 % / "actual size", never "fit to page", then check the ruler (100 mm)
    and a square with a ruler or calliper: a board printed 2 % off gives a camera 2 % off.
    """
    guard_outputs(outputs=[output])  # never over the board file it was given
    layout = save_board_sheet(spec, output, paper=Paper(paper), dpi=dpi)
    width_m, height_m = layout.sheet_size_m
    for warning in layout.warnings:
        click.echo(f"warning: {warning}", err=True)
    if quiet:
        return
    click.echo(f"wrote {output}: {spec.spec} ({spec.describe()})")
    sheet = f"{layout.paper.label} {layout.orientation} ({width_m * 1000:.4g} x {height_m * 1000:.4g} mm)"
    if output.suffix.lower() == ".png":
        sheet += f", {dpi} dpi"
    click.echo(f"sheet: {sheet}")
    click.echo("print it at 100 % / actual size (not 'fit to page'), then measure:")
    for what, length_m in layout.measurements:
        click.echo(f"  {what:<40} {format_length(length_m)}")


COMMANDS = [board]
