"""``epipolar report``: one self-contained HTML report of a camera, rig or array file."""

from __future__ import annotations

import json
from pathlib import Path

import click

from epipolar.cli._common import console, guard_outputs, is_stdout, messages_to_stderr, text_output
from epipolar.cli._vocabulary import QUIET, Command, output_option
from epipolar.core.checks import describe_value
from epipolar.core.documents import parse_json
from epipolar.core.errors import EpipolarError, FileFormatError
from epipolar.core.files import read_text_file
from epipolar.io.camera_file import open_camera_file
from epipolar.io.rig_file import open_rig


def _kind(path: Path) -> str:
    """``rig`` or ``camera``, from the file's "format" field (a camera file may omit it)."""
    try:
        data = parse_json(read_text_file(path, "file"), str(path))
    except (EpipolarError, json.JSONDecodeError):
        return "camera"  # the camera loader says what is wrong with it
    fmt = data.get("format") if isinstance(data, dict) else None
    if isinstance(fmt, str) and fmt.split("/")[0] in ("epipolar.rig", "epipolar.stereo"):
        return "rig"
    if isinstance(fmt, str) and fmt.split("/")[0] == "epipolar.array":
        return "array"
    if isinstance(fmt, str) and fmt.split("/")[0] not in ("epipolar.camera",):
        raise FileFormatError(f"{str(path)!r}: its format is {describe_value(fmt)}; a report is made of an epipolar "
                              "camera file (epipolar.camera/1), rig file (epipolar.rig/1) or array file (epipolar.array/1)")
    return "camera"


@click.command(cls=Command)
@click.argument("file", type=click.Path(dir_okay=False))
@click.option("--images", "images", multiple=True, type=click.Path(file_okay=False),
              help="Folder holding the calibration images (repeatable), for thumbnails and the rectified pair "
                   "when the paths recorded in FILE do not exist here.")
@output_option("HTML file to write ('-': standard output).", required=True, allow_dash=True)
@QUIET
def report(file: str, images: tuple[str, ...], output: str, quiet: bool) -> int:
    """Write an HTML report of a camera, rig or array file, or a batch's frames.csv (its timeline).

    The report is one file with everything inside (no network needed): parameters with
    their standard deviations, per-view RMS, corner coverage, residuals, the distortion
    field, board poses in 3-D and each view with its corners; for a rig also the relative
    pose, the epipolar and rectified vertical error histograms, a rectified pair and the
    depth uncertainty versus range; for an array every camera and board pose in 3-D, each
    camera's coverage and each pair's errors. A file without a calibration record (an imported
    camera or rig) gets what it has, and the report says what is missing.

    \b
    Examples:
      epipolar report camera.json -o camera.html
      epipolar report rig.json --images photos/ -o rig.html
      epipolar report array.json -o array.html
      epipolar report drive/frames.csv -o timeline.html     (from 'epipolar batch')
    """
    from epipolar.report.camera import camera_report
    from epipolar.report.html import write_report
    from epipolar.report.rig import rig_report

    guard_outputs(text_outputs=[output], inputs=[file, *images])
    path = Path(file)
    kind = "timeline" if path.suffix.lower() == ".csv" else _kind(path)
    if kind == "timeline":
        from epipolar.report.timeline import timeline_report

        html = timeline_report(path, title=f"Timeline: {path}")
    elif kind == "array":
        from epipolar.io.array_file import load_array
        from epipolar.report.array import array_report

        html = array_report(load_array(path), images=list(images), title=f"Camera array report: {path.name}")
    elif kind == "rig":
        html = rig_report(open_rig(path), images=list(images), title=f"Stereo rig report: {path.name}")
    else:
        html = camera_report(open_camera_file(path), images=list(images), title=f"Camera report: {path.name}")
    with text_output(output, ".html") as target:
        write_report(target, html)
    with messages_to_stderr(is_stdout(output)):
        if not quiet:
            console.print(f"wrote {'standard output' if is_stdout(output) else output} ({len(html) / 1e6:.1f} MB)")
    return 0


COMMANDS = [report]
