"""``epipolar demo``: the whole job on the built-in synthetic world, against known truth."""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import click
import numpy as np

from epipolar.calibration.mono import calibrate_camera
from epipolar.calibration.stereo import calibrate_stereo
from epipolar.calibration.stereo_types import StereoCalibration, StereoOptions
from epipolar.calibration.types import CalibrationOptions
from epipolar.cli._common import IMAGE_SIZE, Table, console, guard_outputs, progress_bar, status
from epipolar.cli._vocabulary import QUIET, Command, output_option
from epipolar.cli.calibrate import print_summary
from epipolar.cli.calibrate_stereo import print_stereo_summary
from epipolar.core.camera import ImageSize, LensModel
from epipolar.depth.stereo_depth import StereoDepth
from epipolar.detection.detect import detect_images
from epipolar.io.camera_file import save_camera
from epipolar.io.rig_file import save_rig
from epipolar.stereo.rectification import rectify_calibrated
from epipolar.synth.ball import render_ball_sequence
from epipolar.synth.calibration_sets import render_calibration_set
from epipolar.synth.cameras import demo_camera, demo_rig
from epipolar.synth.depth_sets import render_stereo_scene
from epipolar.synth.options import RenderOptions
from epipolar.synth.scenes import depth_scene
from epipolar.synth.stereo_sets import render_stereo_set
from epipolar.synth.trace import rectified_depth, rectified_panel_index
from epipolar.targets.board import parse_board

_SHOW_PROGRESS = [True]  # -q turns the progress bars and spinners off


def _bar(description: str, total: int):
    return progress_bar(description, total, enabled=_SHOW_PROGRESS[0])


def _spin(message: str):
    return status(message, enabled=_SHOW_PROGRESS[0])


@click.command(cls=Command, renamed={"--out": "--output"})
@output_option("Folder for the rendered images and the results.", dir_okay=True, file_okay=False, dest="out_dir",
               default="demo-output")
@click.option("--model", type=click.Choice([m.value for m in LensModel]), default="standard", show_default=True,
              help="Lens model of the synthetic camera (and of the calibration).")
@click.option("--size", "image_size", type=IMAGE_SIZE, default="1280x960", show_default=True,
              help="Image size of the synthetic camera and rig, WxH.")
@click.option("--views", type=click.IntRange(min=3), default=20, show_default=True)
@click.option("--seed", type=click.IntRange(min=0), default=1, show_default=True)
@click.option("--pairs", type=click.IntRange(min=0), default=12, show_default=True,
              help="Stereo pairs for the rig part (0 skips it).")
@QUIET
def demo(out_dir: str, model: str, image_size: ImageSize, views: int, seed: int, pairs: int, quiet: bool) -> int:
    """Render a synthetic calibration set, calibrate it, and compare with the truth.

    Nothing outside this package is needed: the images come from epipolar's own
    renderer (anti-aliased, with noise, blur and uneven light), through a camera whose
    parameters are known exactly.

    \b
    Examples:
      epipolar demo
      epipolar demo --model fisheye -o demo-fisheye
    """
    out = Path(out_dir)
    guard_outputs(outputs=[out / n for n in ("camera.json", "rig.json", "distances.txt", "track.csv")], folders=[out])
    _SHOW_PROGRESS[0] = not quiet
    lens = LensModel(model)
    camera = demo_camera(lens, image_size=image_size)
    board = parse_board("chessboard:9x6:30mm")
    options = RenderOptions(noise_sigma=1.5, blur_sigma_px=0.6, lighting_gradient=0.3, vignetting=0.2)
    t0 = time.perf_counter()
    with _bar("rendering", views) as advance:
        synthetic = render_calibration_set(camera, board, out / "mono", n_views=views, seed=seed, options=options,
                                           progress=lambda v: advance())
    t_render = time.perf_counter() - t0
    paths = [synthetic.folder / v.name for v in synthetic.views]
    t0 = time.perf_counter()
    with _bar("detecting", len(paths)) as advance:
        detections = detect_images(paths, board, cache=out / "camera.detections.jsonl", progress=lambda d: advance())
    with _spin("calibrating"):
        calib = calibrate_camera(detections, board, options=CalibrationOptions(model=lens))
    t_cal = time.perf_counter() - t0
    save_camera(out / "camera.json", calib)
    console.print(f"[bold]1. Single camera[/]: {views} synthetic views of {board.describe()} through a known "
                  f"{lens} {camera.image_size} camera (rendered in {t_render:.1f} s, detected and calibrated in "
                  f"{t_cal:.1f} s)")
    print_summary(calib, out / "camera.json")

    est = calib.camera
    t = Table(title="recovered against truth", show_edge=False)
    for col in ("parameter", "truth", "recovered", "± 1 std", "error", "error / std"):
        t.add_column(col, justify="right" if col != "parameter" else "left")
    rows = [("fx", camera.fx, est.fx, calib.K_std[0, 0]), ("fy", camera.fy, est.fy, calib.K_std[1, 1]),
            ("cx", camera.cx, est.cx, calib.K_std[0, 2]), ("cy", camera.cy, est.cy, calib.K_std[1, 2])]
    rows += [(n, a, b, s) for n, a, b, s in zip(lens.dist_names, camera.dist, est.dist, calib.dist_std)]
    for name, truth, value, std in rows:
        ratio = (value - truth) / std if std > 0 else math.nan
        fmt = ".2f" if name in ("fx", "fy", "cx", "cy") else "+.5f"
        t.add_row(name, f"{truth:{fmt}}", f"{value:{fmt}}", f"{std:.5f}" if fmt != ".2f" else f"{std:.2f}",
                  f"{value - truth:+.4f}", f"{ratio:+.1f}")
    console.print(t)
    # what matters in the end: where the calibrated model puts rays, against the true model
    w, h = camera.image_size.cv
    grid = np.stack(np.meshgrid(np.linspace(0, w - 1, 33), np.linspace(0, h - 1, 25)), axis=-1).reshape(-1, 2)
    rays = camera.unproject(grid)
    ok = rays[:, 2] > 0.2
    err = np.linalg.norm(est.project(rays[ok]) - grid[ok], axis=1)
    console.print(f"re-projection of true rays through the recovered model: mean {err.mean():.3f} px, "
                  f"max {err.max():.3f} px over the image")
    rig_true = demo_rig(lens, image_size=image_size, baseline_m=0.12)
    calib_rig = None
    if pairs:
        calib_rig = _demo_stereo(out, lens, rig_true, board, options, pairs, seed)
    _demo_depth(out, rig_true, calib_rig, options, seed)
    _demo_tracking(out, lens, seed)
    return 0


def _demo_stereo(out: Path, lens: LensModel, rig_true, board, options: RenderOptions, n_pairs: int,
                 seed: int) -> StereoCalibration:
    """Part 2: a synthetic rig of two different cameras, calibrated and compared with the truth."""
    t0 = time.perf_counter()
    with _bar("rendering pairs", n_pairs) as advance:
        stereo_set = render_stereo_set(rig_true, board, out / "stereo", n_pairs=n_pairs, seed=seed + 100,
                                       options=options, progress=lambda p: advance())
    t_render = time.perf_counter() - t0
    t0 = time.perf_counter()
    dets = {}
    for side in ("left", "right"):
        paths = [stereo_set.folder / getattr(p, side).name for p in stereo_set.pairs]
        dets[side] = detect_images(paths, board, cache=out / f"rig.{side}.detections.jsonl")
    with _spin("calibrating the rig"):
        calib = calibrate_stereo(dets["left"], dets["right"], board, options=StereoOptions(model=lens))
    t_cal = time.perf_counter() - t0
    save_rig(out / "rig.json", calib)
    console.print()
    console.print(f"[bold]2. Stereo rig[/]: {n_pairs} synthetic pairs through two different {lens} cameras "
                  f"(rendered in {t_render:.1f} s, detected and calibrated in {t_cal:.1f} s)")
    print_stereo_summary(calib, out / "rig.json")
    est = calib.rig.right_from_left
    true = rig_true.right_from_left
    rot_err_deg = math.degrees((est @ true.inverse()).angle)
    t = Table(title="rig recovered against truth", show_edge=False)
    for col in ("figure", "truth", "recovered", "± 1 std", "error"):
        t.add_column(col, justify="right" if col != "figure" else "left")
    t.add_row("baseline", f"{1000 * rig_true.baseline_m:.3f} mm", f"{1000 * calib.rig.baseline_m:.3f} mm",
              f"{1000 * calib.baseline_std_m:.3f} mm", f"{1000 * (calib.rig.baseline_m - rig_true.baseline_m):+.3f} mm")
    t.add_row("rotation", f"{math.degrees(true.angle):.4f}°", f"{math.degrees(est.angle):.4f}°",
              f"{calib.rotation_std_deg:.4f}°", f"{rot_err_deg:.4f}° (angle of est · true⁻¹)")
    console.print(t)
    return calib


def _demo_depth(out: Path, rig_true, calib: StereoCalibration | None, options: RenderOptions, seed: int) -> None:
    """Part 3: a scene of textured strips at 1..10 m, through the true rig, measured with the calibrated one."""
    rig = calib.rig if calib is not None else rig_true
    rect = calib.rectification if calib is not None else rectify_calibrated(rig)
    ranges = (1, 2, 3, 4, 5, 6, 7, 8, 9, 10)
    scene = depth_scene(rig_true, ranges_m=ranges, rect=rect, seed=seed)
    t0 = time.perf_counter()
    with _spin("rendering the depth scene"):
        pair = render_stereo_scene(rig_true, scene, out / "depth-scene", seed=seed, color=True,
                                   options=dataclasses.replace(options, supersample=2))
    t_render = time.perf_counter() - t0
    engine = StereoDepth(rig, rect, near_m=0.8, far_m=20.0, calibration=calib)
    with _spin("measuring depth"):
        frame = engine(pair.left_image, pair.right_image)
        rect_true = rectify_calibrated(rig_true)
        frame_true = StereoDepth(rig_true, rect_true, near_m=0.8, far_m=20.0)(pair.left_image, pair.right_image)
    truth = rectified_depth(rect, scene)
    panel = rectified_panel_index(rect, scene)
    truth_t = rectified_depth(rect_true, scene)
    panel_t = rectified_panel_index(rect_true, scene)
    console.print()
    what = "the calibrated rig of part 2" if calib is not None else "the true rig"
    console.print(f"[bold]3. Depth[/]: textured strips at 1..10 m rendered through the true rig "
                  f"(in {t_render:.1f} s), measured with {what}: {1000 * frame.time_s['total']:.0f} ms, "
                  f"{100 * frame.valid_fraction:.0f}% of pixels measured")
    t = Table(title="depth error per range (median over each strip, rectified left camera)",
              show_edge=False)
    for col in ("range m", "error mm", "error %", "± 1σ mm", "σ calib. mm", "|error|/σ", "true rig %",
                "pixels"):
        t.add_column(col, justify="right")
    for i, z in enumerate(ranges):
        region = (panel == i) & frame.valid & np.isfinite(truth)
        region &= np.roll(panel == i, 8, axis=1) & np.roll(panel == i, -8, axis=1)  # away from strip edges
        if region.sum() < 50:
            t.add_row(f"{z}", "–", "–", "–", "–", "–", "–", str(int(region.sum())))
            continue
        err = float(np.median(frame.depth_m[region] - truth[region]))
        sigma = float(engine.sigma_at(float(z)))
        sigma_cal = math.hypot(engine.calibration_rel_sigma * z, engine.calibration_quad_sigma * z * z)
        region_t = (panel_t == i) & frame_true.valid & np.isfinite(truth_t)
        region_t &= np.roll(panel_t == i, 8, axis=1) & np.roll(panel_t == i, -8, axis=1)
        err_t = float(np.median(frame_true.depth_m[region_t] - truth_t[region_t])) if region_t.any() else math.nan
        t.add_row(f"{z}", f"{1000 * err:+.1f}", f"{100 * err / z:+.3f}", f"{1000 * sigma:.1f}",
                  f"{1000 * sigma_cal:.1f}", f"{abs(err) / sigma:.2f}", f"{100 * err_t / z:+.3f}",
                  str(int(region.sum())))
    console.print(t)
    console.print(f"predicted σ: an assumed matching noise of {engine.disparity_sigma_px:g} px through f·B = "
                  f"{rect.focal_px * rect.baseline_m:.1f} px·m, and the calibration's own uncertainty (its "
                  "jackknife). 'true rig': the same images measured with the true rig, which leaves only the "
                  "matcher's error; the rest is the calibration's")
    _demo_run_cycle(out, rig, rect, calib, pair, scene)


def _demo_run_cycle(out: Path, rig, rect, calib, pair, scene) -> None:
    """Part 4: one run-mode cycle on the same pair: the distances file the vehicle would read."""
    from epipolar.apps.runmode import RunMode, RunOptions
    from epipolar.calibration.health import HealthMonitor
    from epipolar.depth.sectors import sector_distances
    from epipolar.sources.stereo import ArrayPairSource

    options = RunOptions(near_m=0.8, far_m=20.0)
    run = RunMode(rig, out / "distances.txt", ArrayPairSource([(pair.left_image, pair.right_image)], name="demo"),
                  rect=rect, calibration=calib, options=options, monitor=HealthMonitor(rig, rect, calibration=calib),
                  rig_path=str(out / "rig.json") if calib is not None else "true rig")
    result = run.cycle()
    truth = sector_distances(rectified_depth(rect, scene), rect, n_sectors=options.n_sectors,
                             percentile=options.percentile)
    console.print()
    console.print(f"[bold]4. Run mode[/]: one cycle of 'epipolar run' on the same pair "
                  f"({result.timings_ms['cycle']:.0f} ms with the health check) wrote {out / 'distances.txt'}: "
                  f"status {result.report.status}")
    console.print(f"health: {result.report.health}")
    t = Table(title="nearest obstacle per sector (5th percentile of horizontal range)", show_edge=False)
    for col in ("sector", "from°", "to°", "distance m", "± σ m", "truth m", "error %", "valid"):
        t.add_column(col, justify="right")
    for s, true in zip(result.report.sectors, truth):
        known = math.isfinite(s.distance_m) and math.isfinite(true.distance_m)
        t.add_row(str(s.index), f"{s.angle_from_deg:+.1f}", f"{s.angle_to_deg:+.1f}",
                  f"{s.distance_m:.3f}" if math.isfinite(s.distance_m) else "–",
                  f"{s.sigma_m:.3f}" if math.isfinite(s.sigma_m) else "–",
                  f"{true.distance_m:.3f}" if math.isfinite(true.distance_m) else "–",
                  f"{100 * (s.distance_m - true.distance_m) / true.distance_m:+.2f}" if known else "–",
                  f"{100 * s.valid_fraction:.0f}%")
    console.print(t)


def _demo_tracking(out: Path, lens: LensModel, seed: int, n_frames: int = 30) -> None:
    """Part 5: a red 4 cm ball moving from 2 to 3 m, tracked in 3-D, against its true path."""
    from epipolar.io.tracks import TrackCsvWriter
    from epipolar.tracking.tracker import Tracker, track_pairs

    rig = demo_rig(lens, image_size=ImageSize(640, 480), baseline_m=0.40)
    t0 = time.perf_counter()
    with _spin("rendering the ball"):
        seq = render_ball_sequence(rig, n_frames=n_frames, radius_m=0.02, seed=seed, out_dir=out / "ball")
    t_render = time.perf_counter() - t0
    save_rig(out / "ball" / "rig.json", rig)
    tracker = Tracker(rig)
    t0 = time.perf_counter()
    points = track_pairs(tracker, seq.pairs, list(seq.times_s))
    ms = 1000 * (time.perf_counter() - t0) / len(points)
    with TrackCsvWriter(out / "track.csv") as writer:
        for p in points:
            writer.write(p)
    console.print()
    console.print(f"[bold]5. Tracking[/]: a red 4 cm ball from 2 to 3 m, {n_frames} frames through a 640x480 rig with "
                  f"a 40 cm baseline (rendered in {t_render:.1f} s), tracked in {ms:.1f} ms per frame; wrote "
                  f"{out / 'track.csv'}")
    t = Table(title="3-D position against truth (left camera frame)", show_edge=False)
    for col in ("estimate", "frames", "RMS error mm", "max error mm", "mean σ mm", "RMS error/σ"):
        t.add_column(col, justify="right" if col != "estimate" else "left")
    for label, attr, sigma in (("triangulated centroids", "measured_m", "measured_sigma_m"),
                               ("Kalman filtered", "position_m", "sigma_m")):
        pos = np.array([getattr(p, attr) for p in points])
        sig = np.array([getattr(p, sigma) for p in points])
        err = np.linalg.norm(pos - seq.centres_m, axis=1)
        ok = np.isfinite(err)
        if not ok.any():
            t.add_row(label, "0", "–", "–", "–", "–")
            continue
        t.add_row(label, f"{int(ok.sum())}/{len(points)}", f"{1000 * math.sqrt(float(np.mean(err[ok] ** 2))):.2f}",
                  f"{1000 * float(err[ok].max()):.2f}", f"{1000 * float(sig[ok].mean()):.2f}",
                  f"{math.sqrt(float(np.mean((err[ok] / sig[ok]) ** 2))):.2f}")
    console.print(t)
    console.print("σ is sqrt(trace) of each position's covariance, propagated from the centroid noise through the "
                  "triangulation: an honest σ gives an RMS error/σ near 1. The same from the files: epipolar track "
                  f"--rig {out / 'ball' / 'rig.json'} '{out / 'ball' / 'left_*.png'}' "
                  f"'{out / 'ball' / 'right_*.png'}'")


COMMANDS = [demo]
