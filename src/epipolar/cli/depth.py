"""``epipolar depth``: disparity, depth and a point cloud of one stereo pair, in metres."""

from __future__ import annotations

import json
import math
from pathlib import Path

import click
import cv2
import numpy as np

from epipolar.cli._common import LENGTH, RANGE, guard_outputs, read_pair
from epipolar.core.errors import InputError
from epipolar.depth.disparity import (
    DisparityOptions,
    LRCheck,
    Matcher,
    Preset,
    SgbmMode,
)
from epipolar.depth.search_range import choose_range
from epipolar.depth.stereo_depth import StereoDepth
from epipolar.io.depth_outputs import DEPTH_OUTPUT_NAMES, write_depth_outputs
from epipolar.io.rig_file import load_rig_file
from epipolar.stereo.rectification import rectify_calibrated

DEFAULT_RANGE = (0.5, 20.0)


@click.command()
@click.option("--rig", "rig_path", type=click.Path(dir_okay=False), required=True,
              help="Rig file from 'epipolar calibrate-stereo' or 'epipolar import-rig'.")
@click.argument("left")
@click.argument("right", required=False)
@click.option("-o", "--out", "out_dir", type=click.Path(file_okay=False), required=True,
              help="Folder for the outputs (created if missing).")
@click.option("--range", "depth_range", type=RANGE, default=None,
              help="Working range, e.g. 1m..10m: sets the disparity search range from the rig.  [default: the "
                   "data set's own range for an imported rig, else the scene's, found by a coarse pass within "
                   "0.5m..20m]")
@click.option("--preset", type=click.Choice([p.value for p in Preset]), default=Preset.BALANCED.value,
              show_default=True, help="Matcher settings; the options below override single knobs.")
@click.option("--matcher", type=click.Choice([m.value for m in Matcher]), default=None,
              help="sgbm (default), bm, or mccnn: a learned matching cost (MC-CNN, weights shipped with epipolar) "
                   "with semi-global matching, tens of times SGBM's time; docs/learned-depth.md says where it "
                   "beats SGBM and which scenes its weights have seen.")
@click.option("--mode", type=click.Choice([m.value for m in SgbmMode]), default=None, help="SGBM path mode.")
@click.option("--block", "block_size", type=click.IntRange(1, 255), default=None, help="Matching window, odd, pixels.")
@click.option("--disparities", "disparities", default=None, metavar="MIN..MAX",
              help="Disparity search range in pixels instead of --range (needed for a rig without metric Q).")
@click.option("--uniqueness", "uniqueness_ratio", type=click.IntRange(0, 100), default=None,
              help="Percent by which the best match must beat the second.")
@click.option("--speckle", "speckle", default=None, metavar="WINDOW/RANGE",
              help="Speckle filter: regions under WINDOW pixels varying by more than RANGE px are removed (0/0: off).")
@click.option("--p1", type=click.IntRange(0), default=None, help="SGBM smoothness penalty for 1 px steps.")
@click.option("--p2", type=click.IntRange(0), default=None, help="SGBM smoothness penalty for larger steps.")
@click.option("--disp12", "disp12_max_diff", type=click.IntRange(-1), default=None,
              help="Tolerance of SGBM's own left-right check, pixels (-1: off).")
@click.option("--prefilter-cap", "pre_filter_cap", type=click.IntRange(1, 63), default=None,
              help="Clip of the matchers' x-derivative pre-filter.")
@click.option("--texture", "texture_threshold", type=click.IntRange(0), default=None,
              help="BM only: minimum texture in the window.")
@click.option("--lr-check", type=click.Choice([c.value for c in LRCheck]), default=None,
              help="Left-right consistency: internal (SGBM's own), full (a right-to-left run), off.")
@click.option("--refine", "refine_iterations", type=click.IntRange(0, 10), default=None,
              help="Sub-pixel refinement steps (0: off).")
@click.option("--fill/--no-fill", default=None, help="Fill holes in disparity.pfm (never in depth or the cloud).")
@click.option("--wls", is_flag=True, default=None, help="WLS filter (cv2.ximgproc); writes confidence.png.")
@click.option("--voxel", "voxel_m", type=LENGTH, default=None, help="Voxel size for cloud.ply, e.g. 1cm.")
@click.option("--color/--grey", "color", default=True, show_default=True, help="Match in colour or in grey.")
@click.option("--split", type=click.Choice(["sbs"]), default=None,
              help="sbs: LEFT is one side-by-side image holding both views; omit RIGHT.")
@click.option("--rectified", is_flag=True,
              help="The images are already rectified for this rig (never needed for an imported data set).")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON on standard output.")
@click.option("--report", "report_path", type=click.Path(dir_okay=False), default=None,
              help="Also write an HTML report (one self-contained file): maps, valid pixels, sector distances, "
                   "a point-cloud preview.")
def depth(rig_path, left, right, out_dir, depth_range, preset, matcher, mode, block_size, disparities,
          uniqueness_ratio, speckle, p1, p2, disp12_max_diff, pre_filter_cap, texture_threshold, lr_check,
          refine_iterations, fill, wls, voxel_m, color, split, rectified, as_json, report_path) -> int:
    """Disparity, depth and a coloured point cloud of one stereo pair, in metres.

    The pair is rectified with the rig, matched (SGBM by default), refined to sub-pixel
    and turned into depth with the rectification's Q. Everything is in the rectified left
    camera's frame (x right, y down, z forward, metres).

    \b
    Writes to OUT:
      disparity.pfm        float32 pixels, Middlebury's layout, inf = no value (holes filled
                           unless --no-fill; measured.png says which)
      measured.png         255 measured, 128 filled, 0 none
      depth.npy            float32 metres, NaN = no measurement
      depth.png            16-bit millimetres, 0 = no measurement
      cloud.ply            binary, coloured, metres, within --range
      disparity_color.png  depth_color.png   colour maps with a scale bar
      summary.json         what was done and what came out
      confidence.png       with --wls

    \b
    Examples:
      epipolar depth --rig rig.json left.png right.png -o out/ --range 1m..10m
      epipolar depth --rig rig.json pair.jpg --split sbs -o out/
      epipolar depth --rig middlebury.json im0.png im1.png -o out/ --disparities 0..80 --rectified
      epipolar depth --rig rig.json l.png r.png -o out/ --preset quality --voxel 1cm --json

    Depth, depth.png and the cloud only hold measured pixels: a filled hole is a guess.
    """
    guard_outputs(outputs=[*(Path(out_dir) / name for name in DEPTH_OUTPUT_NAMES), report_path], folders=[out_dir],
                  inputs=[rig_path, left, right])
    rig, rect, calibration = load_rig_file(rig_path)
    rect = rectify_calibrated(rig) if rect is None else rect
    if not rect.has_metric_depth:
        raise InputError(f"{rig_path}: its rectification has no metric Q (uncalibrated), so there is no depth in "
                         "metres; calibrate the rig with 'epipolar calibrate-stereo'")
    left_img, right_img = read_pair(left, right, split)
    if not color:
        left_img, right_img = (cv2.cvtColor(im, cv2.COLOR_BGR2GRAY) if im.ndim == 3 else im
                               for im in (left_img, right_img))

    options, near_m, far_m = depth_settings(
        depth_range=depth_range, preset=preset, matcher=matcher, mode=mode, block_size=block_size,
        disparities=disparities, uniqueness_ratio=uniqueness_ratio, speckle=speckle, p1=p1, p2=p2,
        disp12_max_diff=disp12_max_diff, pre_filter_cap=pre_filter_cap, texture_threshold=texture_threshold,
        lr_check=lr_check, refine_iterations=refine_iterations, fill=fill, wls=wls)
    choice = choose_range(rect, options, near_m=near_m, far_m=far_m, pixels=disparities is not None,
                          default_m=DEFAULT_RANGE)
    near_m, far_m, range_from = choice.near_m, choice.far_m, choice.source
    engine_near, engine_far = choice.engine_range()
    engine = StereoDepth(rig, rect, options=choice.options, near_m=engine_near, far_m=engine_far,
                         auto_range=choice.auto, calibration=calibration)
    frame = engine(left_img, right_img, rectified=rectified)

    outputs = write_depth_outputs(out_dir, frame, engine, near_m=near_m, far_m=far_m, voxel_m=voxel_m,
                                  rig_name=str(rig_path), range_from=range_from)
    summary, out, dmap = outputs.summary, outputs.folder, frame.disparity
    d_lo, d_hi = summary["disparity_range_px"]
    z = frame.depth_m[np.isfinite(frame.depth_m)]
    if report_path is not None:
        from epipolar.depth.sectors import sector_distances
        from epipolar.report.depth import depth_report
        from epipolar.report.html import (
            write_report,  # matplotlib loads only when a report is asked for
        )

        sectors = sector_distances(frame, sigma_fn=engine.sigma_at)
        written_report = write_report(report_path, depth_report(frame, summary, sectors=sectors,
                                                                calibration=calibration,
                                                                title=f"Depth report: {Path(left).name}"))
        if not as_json:
            click.echo(f"wrote report {written_report}")
    if as_json:
        click.echo(json.dumps(summary, indent=2))
        return 0
    click.echo(f"disparity {d_lo}..{d_hi} px (from {range_from}), {100 * dmap.measured_fraction:.1f}% of pixels "
               f"measured, {100 * float(dmap.filled.mean()):.1f}% filled")
    if z.size:
        st = summary["depth_m"]
        click.echo(f"depth {st['p5']:.3f} .. {st['p95']:.3f} m (5-95 %), median {st['median']:.3f} m "
                   f"± {summary['depth_sigma_m_at_median']:.3f} m")
    else:
        click.echo("warning: no pixel was measured; check the rig file and the range", err=True)
    click.echo(f"{summary['cloud_points']} points in cloud.ply; {1000 * frame.time_s['total']:.0f} ms")
    click.echo(f"wrote {len(outputs.files)} files to {out}")
    return 0


#: The options of 'epipolar depth' that set the matcher and the range (shared with 'epipolar batch depth').
DEPTH_KNOBS = ("depth_range", "preset", "matcher", "mode", "block_size", "disparities", "uniqueness_ratio", "speckle",
               "p1", "p2", "disp12_max_diff", "pre_filter_cap", "texture_threshold", "lr_check", "refine_iterations",
               "fill", "wls")


def depth_settings(*, depth_range, preset, matcher, mode, block_size, disparities, uniqueness_ratio, speckle, p1, p2,
                   disp12_max_diff, pre_filter_cap, texture_threshold, lr_check, refine_iterations, fill,
                   wls) -> tuple[DisparityOptions, float | None, float | None]:
    """The matcher's options and the user's working range (metres; None without --range) from the knobs.

    Without a range, :func:`~epipolar.depth.search_range.choose_range` picks the data set's or
    the scene's once the rig is known.
    """
    overrides = {k: v for k, v in dict(matcher=matcher, mode=mode, block_size=block_size,  # noqa: C408
                                       uniqueness_ratio=uniqueness_ratio, p1=p1, p2=p2, lr_check=lr_check,
                                       disp12_max_diff=disp12_max_diff, pre_filter_cap=pre_filter_cap,
                                       texture_threshold=texture_threshold,
                                       refine_iterations=refine_iterations, fill=fill, wls=wls).items()
                 if v is not None}
    if speckle is not None:
        try:
            window, _, spread = speckle.partition("/")
            overrides.update(speckle_window=int(window), speckle_range=int(spread))
        except ValueError:
            raise click.BadParameter(f"{speckle!r}: expected WINDOW/RANGE, e.g. 100/2", param_hint="--speckle") from None
    options = DisparityOptions.preset(preset, **overrides)
    near_m = far_m = None
    if disparities is not None:
        if depth_range is not None:
            raise click.UsageError("give --range (metres) or --disparities (pixels), not both")
        try:
            lo, _, hi = disparities.partition("..")
            lo_px, hi_px = int(lo), int(hi)
        except ValueError:
            raise click.BadParameter(f"{disparities!r}: expected MIN..MAX pixels, e.g. 0..64",
                                     param_hint="--disparities") from None
        if hi_px <= lo_px:
            raise click.BadParameter(f"{disparities!r}: MAX must exceed MIN", param_hint="--disparities")
        options = options.with_range(lo_px, int(math.ceil((hi_px - lo_px) / 16) * 16))
    elif depth_range is not None:
        near_m, far_m = depth_range
    return options, near_m, far_m


COMMANDS = [depth]
