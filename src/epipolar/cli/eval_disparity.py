"""``epipolar eval-disparity``: score a disparity map against ground truth."""

from __future__ import annotations

import json
import math
from pathlib import Path

import click

from epipolar.cli._common import Table, console
from epipolar.cli._vocabulary import QUIET
from epipolar.core.errors import InputError
from epipolar.depth.evaluation import DisparityScores, evaluate_disparity
from epipolar.io.depth_files import read_disparity
from epipolar.io.middlebury import read_mask


def _parse_thresholds(ctx: click.Context, param: click.Parameter, value: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in value.split(",") if v.strip())
    except ValueError:
        raise click.BadParameter(f"expected pixel thresholds separated by commas, such as 1,2,4; got {value!r}") \
            from None
    if not values or not all(math.isfinite(v) and v > 0 for v in values):
        raise click.BadParameter(f"expected positive pixel thresholds separated by commas, such as 1,2,4; "
                                 f"got {value!r}")
    return values


def _percent(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{100 * x:.2f} %"


def _px(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{x:.3f} px"


def print_scores(scores: DisparityScores, disp: Path, gt: Path, mask: Path | None) -> None:
    """The scores as a small table on stdout."""
    t = Table(title=f"{disp.name} against {gt.name}" + (f", mask {mask.name}" if mask else ""), show_edge=False)
    t.add_column("measure")
    t.add_column("all pixels", justify="right")
    t.add_column("with an estimate", justify="right")
    for threshold, bad, bad_est in zip(scores.thresholds_px, scores.bad, scores.bad_estimated, strict=True):
        t.add_row(f"bad-{threshold:g} (error > {threshold:g} px)", _percent(bad), _percent(bad_est))
    t.add_row("mean |error|", "", _px(scores.mean_abs_error_px))
    t.add_row("RMS error", "", _px(scores.rms_px))
    t.add_row("density (have an estimate)", _percent(scores.density), "")
    t.add_row("pixels evaluated", f"{scores.n_evaluated}", "")
    console.print(t)
    console.print("'all pixels' counts a pixel without an estimate as bad; 'with an estimate' leaves such pixels out.",
                  markup=False, highlight=False)


@click.command("eval-disparity")
@click.argument("disp", type=click.Path(dir_okay=False))
@click.argument("gt", type=click.Path(dir_okay=False))
@click.option("--mask", "mask_path", type=click.Path(dir_okay=False), default=None,
              help="Evaluate only where this mask is 255 (Middlebury mask0nocc.png, nonocc.png). "
                   "Default: every pixel with ground truth.")
@click.option("--gt-scale", type=click.FloatRange(min=0, min_open=True), default=None,
              help="GT PNG values per pixel of disparity (Tsukuba 16, Cones 2003 4, Reindeer 2005 half size 2, "
                   "KITTI 256). Not needed for PFM or when an info.txt sits beside the PNG.")
@click.option("--disp-scale", type=click.FloatRange(min=0, min_open=True), default=None,
              help="The same for a DISP PNG (16 for disparity x 16 in 16 bits, OpenCV's fixed point), or a divisor "
                   "for a .pfm/.npy DISP.")
@click.option("--thresholds", default="1,2,4", show_default=True, callback=_parse_thresholds,
              help="Error thresholds in pixels, separated by commas.")
@click.option("--json", "as_json", is_flag=True, help="Print the scores as JSON instead of the table.")
@QUIET
def eval_disparity(disp: str, gt: str, mask_path: str | None, gt_scale: float | None, disp_scale: float | None,
                   thresholds: tuple[float, ...], as_json: bool, quiet: bool) -> int:
    """Score the disparity map DISP against the ground truth GT.

    DISP and GT are .pfm (float; inf or NaN = no value), .npy (float array) or .png
    (integers = disparity x scale, 0 = no value; give the scale). A pixel is bad at a
    threshold t when its error is more than t pixels. bad is given over all pixels with
    ground truth (a pixel without an estimate counts as bad) and over the pixels with an
    estimate; mean and RMS error are over the pixels with an estimate.

    \b
    Examples:
      epipolar eval-disparity disp.pfm Adirondack/disp0GT.pfm --mask Adirondack/mask0nocc.png
      epipolar eval-disparity disp.pfm tsukuba/groundtruth.png --mask tsukuba/nonocc.png   (scale from info.txt)
      epipolar eval-disparity disp.pfm cones/disp2.png --gt-scale 4 --thresholds 0.5,1,2,4
      epipolar eval-disparity disp16.png kitti/disp_occ_0/000000_10.png --disp-scale 16 --gt-scale 256 --json
    """
    disparity = read_disparity(disp, scale=disp_scale)
    truth = read_disparity(gt, scale=gt_scale)
    mask = read_mask(mask_path) if mask_path is not None else None
    for name, shape in ((disp, disparity.shape), (mask_path, None if mask is None else mask.shape)):
        if shape is not None and shape != truth.shape:
            raise InputError(f"{name!r} is {shape[1]}x{shape[0]} but the ground truth {gt!r} is "
                             f"{truth.shape[1]}x{truth.shape[0]}; they must be the same size")
    scores = evaluate_disparity(disparity, truth, mask=mask, thresholds_px=thresholds)
    if as_json:
        click.echo(json.dumps(scores.to_dict(), indent=2))
    else:
        print_scores(scores, Path(disp), Path(gt), Path(mask_path) if mask_path else None)
    return 0


COMMANDS = [eval_disparity]
