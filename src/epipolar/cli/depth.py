"""``epipolar depth``: disparity, depth and a point cloud of one stereo pair, in metres."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import click
import cv2
import numpy as np

from epipolar.cli._common import guard_outputs
from epipolar.cli._options import depth_settings, disparity_options, pair_image_options, range_options
from epipolar.cli._vocabulary import JSON, QUIET, Command, output_option, stereo_inputs, stereo_sources
from epipolar.io.depth_outputs import DEPTH_OUTPUT_NAMES, write_depth_outputs
from epipolar.io.rig_file import open_rig
from epipolar.sources.pairs import read_pair


@click.command(cls=Command, renamed={"--out": "--output"}, flags={"--split": ("sbs", "--sbs")})
@click.option("--rig", "rig_path", type=click.Path(dir_okay=False), required=True,
              help="Rig file from 'epipolar calibrate-stereo' or 'epipolar import-rig'.")
@stereo_inputs(sbs_help="The one input is a side-by-side image holding both views (left view in the left half).")
@output_option("Folder for the outputs (created if missing).", required=True, dir_okay=True, file_okay=False,
               dest="out_dir")
@range_options()
@disparity_options()
@pair_image_options()
@JSON
@click.option("--report", "report_path", type=click.Path(dir_okay=False), default=None,
              help="Also write an HTML report (one self-contained file): maps, valid pixels, sector distances, "
                   "a point-cloud preview.")
@QUIET
def depth(rig_path: str, inputs: tuple[str, ...], sbs: bool, out_dir: str, voxel_m: float | None, color: bool,
          rectified: bool, as_json: bool, report_path: str | None, quiet: bool, **knobs: Any) -> int:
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
      epipolar depth --rig rig.json --sbs pair.jpg -o out/
      epipolar depth --rig middlebury.json im0.png im1.png -o out/ --disparities 0..80 --rectified
      epipolar depth --rig rig.json l.png r.png -o out/ --preset quality --voxel 1cm --json

    Depth, depth.png and the cloud only hold measured pixels: a filled hole is a guess.
    """
    left, right = stereo_sources(inputs, sbs)
    guard_outputs(outputs=[*(Path(out_dir) / name for name in DEPTH_OUTPUT_NAMES), report_path], folders=[out_dir],
                  inputs=[rig_path, left, right])
    settings = depth_settings(knobs)
    setup = open_rig(rig_path)
    setup.require_metric()
    left_img, right_img = read_pair(left, right, sbs=sbs)
    if not color:
        left_img, right_img = (cv2.cvtColor(im, cv2.COLOR_BGR2GRAY) if im.ndim == 3 else im
                               for im in (left_img, right_img))
    engine, choice = settings.engine(setup)
    frame = engine(left_img, right_img, rectified=rectified)
    range_from = choice.source
    outputs = write_depth_outputs(out_dir, frame, engine, near_m=choice.near_m, far_m=choice.far_m, voxel_m=voxel_m,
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
                                                                calibration=setup.calibration,
                                                                title=f"Depth report: {Path(left).name}"))
        if not as_json and not quiet:
            click.echo(f"wrote report {written_report}")
    if as_json:
        click.echo(json.dumps(summary, indent=2))
        return 0
    if quiet:
        if not z.size:
            click.echo("warning: no pixel was measured; check the rig file and the range", err=True)
        click.echo(f"wrote {len(outputs.files)} files to {out}")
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


COMMANDS = [depth]
