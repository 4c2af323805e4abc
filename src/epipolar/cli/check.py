"""``epipolar check``: is the rig still the one its file describes? Ordinary pairs, no board; ``--fix``
re-estimates the right camera's pitch and roll and writes a corrected rig."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import click

from epipolar.calibration.correction import (
    NOT_OBSERVABLE,
    CorrectionOptions,
    correct_rig,
    corrected_calibration,
    target_disparity_offset,
)
from epipolar.calibration.health import DEFAULT_THRESHOLD_DEG, HealthMonitor, HealthOptions
from epipolar.cli._common import BOARD, ParsedType, guard_outputs
from epipolar.cli._vocabulary import JSON, QUIET, Command, output_option, stereo_inputs, stereo_sources
from epipolar.core.errors import InputError
from epipolar.io.fields import now_utc
from epipolar.io.rig_file import open_rig, save_rig
from epipolar.sources.pairs import StereoPair, pair_files, pair_side_by_side
from epipolar.targets.board import Board

_THRESHOLD = re.compile(r"^\s*((?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)\s*(deg|°|px)\s*$")

#: Exit code of ``--fix`` when no corrected rig was written (the reason is printed).
EXIT_NOT_CORRECTED = 5


def parse_threshold(text: str) -> tuple[float, str]:
    """``"0.1deg"`` -> ``(0.1, "deg")``, ``"1px"`` -> ``(1.0, "px")``. A bare number is refused.

    Raises
    ------
    InputError
        Without a unit (deg or px), or not positive.
    """
    m = _THRESHOLD.match(str(text))
    if m is None:
        raise InputError(f"expected an angle or a number of pixels with its unit, such as '0.1deg' or '1px', "
                         f"got {text!r}")
    value, unit = float(m.group(1)), "px" if m.group(2) == "px" else "deg"
    if not value > 0:
        raise InputError(f"expected a positive threshold, got {text!r}")
    return value, unit


THRESHOLD = ParsedType("ANGLE|PIXELS", parse_threshold)


def _pairs(inputs: tuple[str, ...], sbs: bool) -> list[StereoPair]:
    if sbs:
        if not inputs:
            raise click.UsageError("give the side-by-side image(s) (with --sbs each holds both views)")
        return pair_side_by_side(list(inputs))
    left, right = stereo_sources(inputs, sbs)
    assert right is not None  # two inputs without --sbs
    if Path(left).is_file() and Path(right).is_file():
        return [StereoPair(Path(left), Path(right))]
    return pair_files(left, right)


@click.command(cls=Command, renamed={"--out": "--output"}, flags={"--split": ("sbs", "--sbs")})
@click.option("--rig", "rig_path", type=click.Path(dir_okay=False), required=True,
              help="Rig file from 'epipolar calibrate-stereo'.")
@stereo_inputs(sbs_help="The input holds side-by-side images with both views (left view in the left half).")
@click.option("--threshold", type=THRESHOLD, default=f"{DEFAULT_THRESHOLD_DEG:g}deg", show_default=True,
              help="Vertical offset above which the rig is suspect: an angle (0.1deg: the same at every image "
                   "size) or rectified pixels (1px).")
@click.option("--fix", is_flag=True,
              help="Re-estimate the right camera's pitch and roll from the matches and write the corrected rig "
                   "to -o (intrinsics and baseline length kept, rectification rebuilt).")
@output_option("With --fix: the corrected rig file to write (never the input rig).", dest="out_path")
@click.option("--board", type=BOARD, default=None,
              help="A board of known size in view (chessboard:9x6:25mm): with --fix, detect the disparity offset "
                   "a yaw or a wrong baseline length causes (reported, not corrected).")
@JSON
@QUIET
def check(rig_path: str, inputs: tuple[str, ...], sbs: bool, threshold: tuple[float, str], fix: bool,
          out_path: str | None, board: Board | None, as_json: bool, quiet: bool) -> int:
    """Check a rig's calibration on ordinary pairs of images (no board needed), and repair it.

    Features are matched between the raw images; wrong matches are removed with the
    images' own epipolar geometry (so the check does not trust the rig it checks); the
    rest are rectified with the rig. A healthy rig puts them on the same row, a few tenths
    of a pixel apart. A rig that was knocked or flexed since calibration puts them pixels
    apart, and its depth is wrong without looking wrong. LEFT and RIGHT are image files,
    folders or globs (paired by the numbers in their names, as calibrate-stereo pairs them).

    With --fix the right camera's pitch (a turn about the baseline) and roll (about the
    viewing axis) are fitted to the matches of all pairs, with their uncertainty; the rig
    is turned by them (intrinsics and baseline length kept), its rectification rebuilt, and
    written to -o with a record of what was corrected, by how much, from how many matches,
    and the vertical error before and after. A yaw or a change of the baseline length
    moves matches along their rows, as distance does: the images alone cannot tell them,
    so they are not corrected (a board of known size, --board, detects their offset). No
    rig is written when the matches do not determine the correction (too few, all in one
    image region, all at one distance) or when it would not lower the vertical error: the
    reason is printed.

    \b
    Examples:
      epipolar check --rig rig.json left.png right.png
      epipolar check --rig rig.json --sbs pair.jpg --threshold 0.05deg
      epipolar check --rig rig.json 'left/*.png' 'right/*.png' --fix -o fixed-rig.json
      epipolar check --rig rig.json left/ right/ --fix -o fixed.json --board chessboard:9x6:25mm --json

    Pick scenes with texture at several depths across the whole view (not a blank wall).
    The same check runs in 'epipolar run' every few cycles (--auto-correct repairs there).

    Exit codes: 0 ok (with --fix: the corrected rig was written), 1 error, 2 usage,
    3 calibration suspect, 4 too few matches to tell, 5 (--fix) nothing written: the
    reason is printed.
    """
    if out_path is not None and not fix:
        raise click.UsageError("-o/--output is the corrected rig of --fix; add --fix")
    if fix and out_path is None:
        raise click.UsageError("--fix needs -o FILE: the corrected rig is written there (never over --rig)")
    if board is not None and not fix:
        raise click.UsageError("--board detects a disparity offset for --fix; add --fix")
    pairs = _pairs(inputs, sbs)
    if fix:  # never over the rig or an image it reads
        guard_outputs(outputs=[out_path], inputs=[rig_path, *(p for pair in pairs for p in (pair.left_path,
                                                                                              pair.right_path))])
    setup = open_rig(rig_path)
    rig, rect, calibration = setup.rig, setup.rectification, setup.calibration
    value, unit = threshold
    history = max(1, len(pairs))
    options = (HealthOptions(threshold_deg=value, history=history) if unit == "deg"
               else HealthOptions(threshold_px=value, history=history))
    monitor = HealthMonitor(setup, options=options)
    images = []
    for pair in pairs:
        left_img, right_img = pair.load(color=True)  # grey as the monitor makes it (as batch and run do)
        images.append((left_img, right_img))
        status = monitor.update(left_img, right_img)
    checks = list(monitor.checks)
    n_matched = sum(c.n_matches for c in checks)
    n_used = sum(c.n_consistent for c in checks)
    code = {"ok": 0, "calibration-suspect": 3, "unknown": 4}[status.status]
    result: dict = {**status.to_dict(), "n_matched": n_matched, "n_pairs": len(pairs)}
    if not as_json:
        where = f"{len(pairs)} pairs: " if len(pairs) > 1 else ""
        if not quiet:
            click.echo(f"{where}{n_matched} features matched, {n_used} consistent with the images' own epipolar "
                       "geometry")
        click.echo(f"{status.status}: {status.summary}")
    if fix:
        assert out_path is not None  # --fix needs -o, checked above
        # a rig within half the check's threshold needs no correction
        correction = correct_rig(rig, rect, [(c.left_px, c.right_px) for c in checks], options=CorrectionOptions(),
                                 require_error_deg=0.5 * status.threshold_deg)
        if board is not None:  # what the board says of the rig that results (corrected or not)
            offset = target_disparity_offset(correction.rig, correction.rectification, images, board)
            correction = dataclasses.replace(correction, disparity_offset=offset)
        if correction.applied:
            records = [*setup.corrections, correction.record(source=str(rig_path), created=now_utc())]
            if calibration is not None:
                save_rig(out_path, corrected_calibration(calibration, correction), corrections=records)
            else:
                save_rig(out_path, correction.rig, rectification=correction.rectification, corrections=records)
            code = 0
        else:
            code = EXIT_NOT_CORRECTED
        result["correction"] = correction.to_dict()
        result["correction"]["written"] = str(out_path) if correction.applied else None
        if not as_json and quiet:
            click.echo(f"wrote {out_path}" if correction.applied else f"nothing written to {out_path}: "
                       f"{correction.summary}")
        elif not as_json:
            click.echo(correction.summary)
            if correction.disparity_offset is not None:
                click.echo(f"yaw and baseline: {correction.disparity_offset.summary}")
            elif board is not None:
                click.echo(f"yaw and baseline: the board {board.spec} was not seen in both views of any pair")
            else:
                click.echo(f"not corrected: {NOT_OBSERVABLE}")
            click.echo(f"wrote {out_path}" if correction.applied else f"nothing written to {out_path}")
    if as_json:
        click.echo(json.dumps(result, indent=2))
    return code


COMMANDS = [check]
