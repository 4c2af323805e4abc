"""``epipolar diff``: are two calibrations the same camera, within their noise?"""

from __future__ import annotations

import json

import click
import numpy as np

from epipolar.calibration.diff import diff_calibrations
from epipolar.cli._common import LengthType, guard_outputs
from epipolar.cli._vocabulary import JSON, QUIET, Command, output_option
from epipolar.core.files import atomic_write_bytes
from epipolar.io.camera_source import load_camera_from


@click.command(cls=Command, renamed={"--camera": "--side", "--plot": "--output"})
@click.argument("first", type=click.Path(dir_okay=False))
@click.argument("second", type=click.Path(dir_okay=False))
@click.option("--distance", "distance_m", type=LengthType(), default=None,
              help="Compare world points at this distance (e.g. 2m); default: at infinity.")
@click.option("--side", "side", type=click.Choice(["left", "right"]), default=None,
              help="Which camera of a rig file (both files, when both are rig files).")
@output_option("Write the difference map (PNG) here.", dest="plot_path")
@JSON
@QUIET
def diff(first: str, second: str, distance_m: float | None, side: str | None, plot_path: str | None, as_json: bool,
         quiet: bool) -> int:
    """Compare two calibrations of the same camera: the difference of their projections.

    Each pixel of a grid is unprojected through the first calibration and projected through
    the second, after fitting the rotation between their camera frames (mrcal's idea; at a
    finite --distance, the rotation and translation). The difference is set against the two
    calibrations' combined projection uncertainty: "the same camera within its noise" or
    "they disagree by 1.3 px at the edges: one of them is wrong or the lens moved".

    \b
    Examples:
      epipolar diff monday.json friday.json
      epipolar diff camera.json rig.json --side left --distance 2m -o diff.png

    FIRST and SECOND are camera files or rig files (with --side left|right).

    Exit codes: 0 within noise (or noise unknown), 1 error, 2 usage, 3 beyond noise.
    """
    guard_outputs(outputs=[plot_path], inputs=[first, second])
    a = load_camera_from(first, side=_side_for(first, side))
    b = load_camera_from(second, side=_side_for(second, side))
    result = diff_calibrations(a, b, distance_m=distance_m)
    if plot_path is not None:
        from epipolar.report.uncertainty_plots import plot_diff_map

        atomic_write_bytes(plot_path, plot_diff_map(result))
    if as_json:
        def grid(v):
            return None if v is None else [[None if not np.isfinite(x) else round(float(x), 4) for x in row] for row in v]

        click.echo(json.dumps({
            "within_noise": result.within_noise, "message": result.message, "distance_m": result.distance_m,
            "median_px": result.median_px, "p95_px": result.p95_px, "worst_px": result.worst_px,
            "worst_at_px": [float(v) for v in result.worst_at_px], "p95_ratio": result.p95_ratio,
            "rotation_deg": result.rotation_deg, "translation_m": result.translation_m,
            "grid_x_px": [float(v) for v in result.grid_x_px], "grid_y_px": [float(v) for v in result.grid_y_px],
            "difference_px": grid(result.difference_px), "combined_sigma_px": grid(result.combined_sigma_px),
        }, indent=2))
    elif quiet:
        click.echo(result.message)
    else:
        click.echo(f"fitted rotation between the camera frames: {result.rotation_deg:.3f}°"
                   + (f", translation {1000 * result.translation_m:.1f} mm" if result.distance_m is not None else ""))
        click.echo(f"difference: median {result.median_px:.3f} px, 95 % under {result.p95_px:.3f} px, "
                   f"worst {result.worst_px:.3f} px")
        click.echo(result.message)
        if plot_path is not None:
            click.echo(f"wrote {plot_path}")
    return 3 if result.within_noise is False else 0


def _side_for(path: str, side: str | None) -> str | None:
    """--side applies to rig files; a camera file beside a rig file ignores it."""
    from epipolar.io.camera_source import file_kind

    return side if file_kind(path) == "rig" else None


COMMANDS = [diff]
