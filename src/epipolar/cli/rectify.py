"""``epipolar rectify``: warp a stereo pair so that matching points share a row, and check it."""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from epipolar.cli._common import guard_outputs
from epipolar.cli._vocabulary import QUIET, Command, output_option, stereo_inputs, stereo_sources
from epipolar.core.camera import ImageSize
from epipolar.core.errors import InputError
from epipolar.core.files import write_image
from epipolar.io.rig_file import open_rig
from epipolar.sources.pairs import read_pair
from epipolar.stereo.features import match_features, rectified_feature_offsets
from epipolar.stereo.hartley import rectify_uncalibrated
from epipolar.stereo.rectification import (
    Rectification,
    RectifyMethod,
    rectify_calibrated,
)
from epipolar.stereo.rectifier import Rectifier, draw_rectified_pair

#: Median offset across the epipolar lines above which the check warns, pixels. A good
#: rectification leaves a few tenths of a pixel (feature noise); a rig that moved shows pixels.
WARN_OFFSET_PX = 0.5


def _write_png(path: Path, image: np.ndarray) -> None:
    write_image(path, image)


@click.command(cls=Command, renamed={"--out": "--output"}, flags={"--split": ("sbs", "--sbs")})
@click.option("--rig", "rig_path", type=click.Path(dir_okay=False),
              help="Rig file (rig.json) from 'epipolar calibrate-stereo'. Needed unless --method hartley.")
@stereo_inputs(sbs_help="The one input is a side-by-side image holding both views (left half, right half).")
@output_option("Folder for left_rect.png, right_rect.png and pair_lines.png (created if missing).", required=True,
               dir_okay=True, file_okay=False, dest="out_dir")
@click.option("--method", type=click.Choice([m.value for m in RectifyMethod]), default=None,
              help="bouguet: from the calibrated rig. hartley: from features matched in these two images "
                   "(no calibration needed; no metric depth). Default: the rig file's rectification, else bouguet.")
@click.option("--alpha", type=click.FloatRange(0, 1), default=None,
              help="0: crop to pixels valid in both images; 1: keep every source pixel. [default: 0]")
@click.option("--step", "step_px", type=click.IntRange(2, None), default=16, show_default=True,
              help="Distance between the lines of pair_lines.png, pixels.")
@click.option("--max-offset", "max_offset_px", type=click.FloatRange(0, None, min_open=True), default=None,
              help="Exit with code 3 when matched features are further apart than this across the epipolar "
                   "lines (median, pixels), or too few match to tell.")
@QUIET
def rectify(rig_path: str | None, inputs: tuple[str, ...], sbs: bool, out_dir: str, method: str | None,
            alpha: float | None, step_px: int, max_offset_px: float | None, quiet: bool) -> int:
    """Rectify a stereo pair and draw the lines that show whether it worked.

    Writes OUT/left_rect.png, OUT/right_rect.png and OUT/pair_lines.png (the pair side by
    side with a line every 16 px: a feature must sit on the same line in both halves; a
    vertical rig is stacked, with vertical lines). Then it matches features between the two
    images and reports how far apart they are across the lines, so a rig that moved since
    calibration is seen, not guessed.

    \b
    Examples:
      epipolar rectify --rig rig.json left.png right.png -o rect/
      epipolar rectify --rig rig.json left.png right.png -o rect/ --alpha 1
      epipolar rectify --rig rig.json --sbs pair.jpg -o rect/
      epipolar rectify left.png right.png -o rect/ --method hartley   no calibration
      epipolar rectify --rig rig.json l.png r.png -o rect/ --max-offset 0.5   fail a moved rig

    \b
    The rig file's own rectification is used unless --alpha or --method is given.
    With --method hartley and a rig, the images are undistorted with the rig's cameras.
    Exit codes: 0 done, 1 error (message says why), 2 usage, 3 offset above --max-offset.
    """
    left, right = stereo_sources(inputs, sbs)
    out = Path(out_dir)
    guard_outputs(outputs=[out / n for n in ("left_rect.png", "right_rect.png", "pair_lines.png")], folders=[out],
                  inputs=[rig_path, left, right])
    left_img, right_img = read_pair(left, right, sbs=sbs)

    rig = rect = None
    if rig_path is not None:
        setup = open_rig(rig_path)
        rig, rect = setup.rig, setup.stored_rectification
    elif method != RectifyMethod.HARTLEY:
        raise click.UsageError("give --rig rig.json (or --method hartley to rectify without calibration)")
    if method is not None or alpha is not None:
        rect = None  # recompute as asked
    method = RectifyMethod(method) if method else RectifyMethod.BOUGUET
    alpha = 0.0 if alpha is None else alpha
    cameras = (rig.left, rig.right) if rig is not None else (None, None)
    # say both sizes before doing any work
    if rig is not None:
        for name, img, cam in (("left", left_img, rig.left), ("right", right_img, rig.right)):
            if ImageSize.of(img) != cam.image_size:
                raise InputError(f"{name} image is {ImageSize.of(img)} but the rig's {name} camera is {cam.image_size}")
    elif ImageSize.of(left_img) != ImageSize.of(right_img):
        raise InputError(f"left image is {ImageSize.of(left_img)} but right image is {ImageSize.of(right_img)}")

    source = f"from {rig_path}"
    matched = None
    if rect is None:
        if method is RectifyMethod.HARTLEY:
            matched = match_features(left_img, right_img)
            lp, rp = matched
            size = ImageSize.of(left_img)
            rect = rectify_uncalibrated(lp, rp, size, left_camera=cameras[0], right_camera=cameras[1], alpha=alpha)
            source = f"hartley, from {rect.n_inliers} of {rect.n_matches} feature matches"
        else:
            if rig is None:  # pragma: no cover - the rig file gives a rig or a rectification
                raise InputError(f"{rig_path}: holds no rig to rectify with")
            rect = rectify_calibrated(rig, alpha=alpha)
            source = f"bouguet, alpha {alpha:g}"
    if rect.raw_pixels:  # a Hartley rectification made without cameras applies to raw pixels
        cameras = (None, None)
    rectifier = Rectifier(rect, *cameras)
    left_rect, right_rect = rectifier(left_img, right_img)

    _write_png(out / "left_rect.png", left_rect)
    _write_png(out / "right_rect.png", right_rect)
    _write_png(out / "pair_lines.png", draw_rectified_pair(left_rect, right_rect, step_px=step_px,
                                                             vertical=rect.vertical))
    if not quiet:
        _report(rect, source)
    offsets = rectified_feature_offsets(left_img, right_img, rect, left_camera=cameras[0], right_camera=cameras[1],
                                        matches=matched)
    code = _report_check(rect, offsets, max_offset_px)
    click.echo(f"wrote {out / 'left_rect.png'}, {out / 'right_rect.png'} and {out / 'pair_lines.png'}")
    return code


def _report(rect: Rectification, source: str) -> None:
    layout = ("vertical rig: matching points share a column" if rect.vertical
              else "horizontal rig: matching points share a row")
    click.echo(f"rectified size {rect.image_size} ({source}; {layout})")
    if rect.has_metric_depth:
        click.echo(f"focal length {rect.focal_px:.2f} px, baseline {rect.baseline_m:.4f} m")
    else:
        click.echo(f"focal length {rect.focal_px:.2f} px (scale of the left image), baseline unknown: "
                   "Hartley's rectification is uncalibrated and gives no metric depth")


def _report_check(rect: Rectification, offsets: np.ndarray, max_offset_px: float | None) -> int:
    across = "columns" if rect.vertical else "rows"
    if len(offsets) == 0:
        click.echo("check: too few features matched between the images; the rectification was not checked", err=True)
        return 3 if max_offset_px is not None else 0
    med, p95 = float(np.median(np.abs(offsets))), float(np.percentile(np.abs(offsets), 95))
    click.echo(f"check: {len(offsets)} matched features differ in their {across} by {med:.2f} px "
               f"(median), {p95:.2f} px (95 %)")
    if med > WARN_OFFSET_PX:
        click.echo(f"warning: matching points do not share their {across[:-1]} (median offset {med:.2f} px > "
                   f"{WARN_OFFSET_PX} px); the rig has moved since calibration, or the rig file does not belong "
                   "to these cameras", err=True)
    if max_offset_px is not None and med > max_offset_px:
        click.echo(f"failed: median offset {med:.2f} px exceeds --max-offset {max_offset_px:g} px", err=True)
        return 3
    return 0


COMMANDS = [rectify]
