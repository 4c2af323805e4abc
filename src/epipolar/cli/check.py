"""``epipolar check``: is the rig still the one its file describes? One pair, no board."""

from __future__ import annotations

import json

import click

from epipolar.calibration.health import HealthOptions, check_pair
from epipolar.cli._common import read_pair
from epipolar.io.rig_file import load_rig_file


@click.command()
@click.option("--rig", "rig_path", type=click.Path(dir_okay=False), required=True,
              help="Rig file from 'epipolar calibrate-stereo'.")
@click.argument("left")
@click.argument("right", required=False)
@click.option("--threshold", "threshold_px", type=click.FloatRange(0, None, min_open=True), default=1.0,
              show_default=True, help="Vertical disparity (rectified pixels) above which the rig is suspect.")
@click.option("--split", type=click.Choice(["sbs"]), default=None,
              help="sbs: LEFT is one side-by-side image holding both views; omit RIGHT.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON on standard output.")
def check(rig_path, left, right, threshold_px, split, as_json) -> int:
    """Check a rig's calibration on an ordinary pair of images (no board needed).

    Features are matched between the raw images; wrong matches are removed with the
    images' own epipolar geometry (so the check does not trust the rig it checks); the
    rest are rectified with the rig. A healthy rig puts them on the same row, a few tenths
    of a pixel apart. A rig that was knocked or flexed since calibration puts them pixels
    apart, and its depth is wrong without looking wrong.

    \b
    Examples:
      epipolar check --rig rig.json left.png right.png
      epipolar check --rig rig.json pair.jpg --split sbs --threshold 0.5
      epipolar check --rig rig.json left.png right.png --json

    Pick a scene with texture at several depths (not a blank wall). The same check runs
    in 'epipolar run' every few cycles.

    Exit codes: 0 ok, 1 error, 2 usage, 3 calibration suspect, 4 too few matches to tell.
    """
    rig, rect, calibration = load_rig_file(rig_path)
    left_img, right_img = read_pair(left, right, split)
    status, result = check_pair(rig, left_img, right_img, rect=rect, options=HealthOptions(threshold_px=threshold_px),
                                calibration=calibration)
    if as_json:
        click.echo(json.dumps({**status.to_dict(), "n_matched": result.n_matches}, indent=2))
    else:
        click.echo(f"{result.n_matches} features matched, {result.n_consistent} consistent with the images' own "
                   "epipolar geometry")
        click.echo(f"{status.status}: {status.summary}")
    return {"ok": 0, "calibration-suspect": 3, "unknown": 4}[status.status]


COMMANDS = [check]
