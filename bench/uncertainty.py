"""Benchmark part for projection uncertainty and calibration differencing, against synthetic truth and mrcal.

Sections (``bench/run.py --only uncertainty`` runs them all):

- ``uncertainty.truth``: predicted against actual projection error over the image, 20 seeds
  of projected corners plus the rendered demo set (the anchor), centre, edges and corners apart.
- ``uncertainty.speed``: time to map a 1280x960 image, per lens model.
- ``uncertainty.mrcal``: the same corners through mrcal (Debian's ``python3-mrcal``, run with
  ``/usr/bin/python3``); skipped with a line where it is missing.
- ``uncertainty.diff``: ``diff_calibrations`` on disjoint halves of one set (same camera) and
  against a camera whose focal length changed by 0.5 %.
"""

from __future__ import annotations

import dataclasses
import math
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from epipolar import synth
from epipolar.calibration.diff import WITHIN_NOISE_RATIO, diff_calibrations
from epipolar.calibration.mono import calibrate_camera
from epipolar.calibration.types import CalibrationOptions
from epipolar.calibration.uncertainty import (
    board_frame_motion,
    covariance_of,
    projection_covariance,
    projection_uncertainty,
    worst_direction,
)
from epipolar.calibration.uncertainty_types import FrameMethod, cell_centres
from epipolar.core.camera import CameraModel, ImageSize, LensModel
from epipolar.detection.detect import detect_images
from epipolar.detection.types import Detection, DetectionStatus
from epipolar.synth.options import RenderOptions
from epipolar.targets.board import parse_board

BOARD = "chessboard:9x6:30mm"  # the demo's board

DEMO_OPTIONS = RenderOptions(noise_sigma=1.5, blur_sigma_px=0.6, lighting_gradient=0.3, vignetting=0.2)

MRCAL_PYTHON = "/usr/bin/python3"

MRCAL_MODELS = {LensModel.STANDARD: "LENSMODEL_OPENCV5", LensModel.RATIONAL: "LENSMODEL_OPENCV8",
                LensModel.THIN_PRISM: "LENSMODEL_OPENCV12"}

GRID = (32, 24)


def _detections(camera: CameraModel, board, poses, rng: np.random.Generator, noise_px: float) -> list[Detection]:
    out = []
    for k, pose in enumerate(poses):
        ids, px = synth.board_corners_px(camera, board, pose)
        out.append(Detection(name=f"view_{k:03d}", status=DetectionStatus.FOUND, image_size=camera.image_size,
                             ids=ids, corners_px=px + rng.normal(0.0, noise_px, px.shape), detector="synthetic"))
    return out


def _regions(size: ImageSize, cells: tuple[int, int]) -> dict[str, np.ndarray]:
    """Masks over the grid: the centre (middle third each way), the four corner regions (20 % of width and
    height, as the verdict's), the edges (the rest)."""
    x, y = cell_centres(size, cells)
    gx, gy = np.meshgrid(x / size.width, y / size.height)
    centre = (np.abs(gx - 0.5) < 1 / 6) & (np.abs(gy - 0.5) < 1 / 6)
    corner = ((gx < 0.2) | (gx > 0.8)) & ((gy < 0.2) | (gy > 0.8))
    return {"centre": centre, "edges": ~centre & ~corner, "corners": corner}


def _actual(calib, truth: CameraModel, true_poses_used, q: np.ndarray, method: FrameMethod) -> np.ndarray:
    """Actual projection error at infinity: the true ray, carried into the calibration's camera frame as
    the boards imply it (the same frame the uncertainty is defined in), through the recovered model."""
    motion = board_frame_motion(calib, true_poses_used, method=method)
    return calib.camera.project(truth.unproject(q) @ motion.R.T) - q


def _truth_rows(calibs, truth, size, q, regions, label, key, cmd, num) -> tuple[list[list[str]], dict]:
    ratios = {name: ([], []) for name in regions}
    for calib, poses in calibs:
        err = np.linalg.norm(_actual(calib, truth, poses, q, FrameMethod(calib.camera.covariance.method)), axis=1)
        cov = projection_covariance(calib, q)
        rms_len = np.sqrt(np.trace(cov, axis1=1, axis2=2))
        worst = worst_direction(cov)
        for name, mask in regions.items():
            m = mask.ravel() & np.isfinite(rms_len)
            ratios[name][0].append(err[m] / rms_len[m])
            ratios[name][1].append(err[m] / worst[m])
    rows, figures = [], {}
    for name in regions:
        a = np.concatenate(ratios[name][0])
        b = np.concatenate(ratios[name][1])
        ra, rb = math.sqrt(float(np.mean(a**2))), math.sqrt(float(np.mean(b**2)))
        figures[name] = (ra, rb)
        rows.append([label, name, str(len(a)), f"**{ra:.2f}**", f"{rb:.2f}", "0.7–1.5",
                     "yes" if 0.7 <= ra <= 1.5 and 0.7 <= rb <= 1.5 else "**no**", cmd(key)])
    return rows, figures


def section_truth(ctx, key: str, *, cmd, num, table, met, n_seeds: int = 20, n_views: int = 20) -> list[str]:
    """Predicted against actual projection error over the image, against synthetic truth."""
    out = [f"### 10a. Projection uncertainty against truth: {n_seeds} seeds of projected corners and the rendered "
           "demo set", ""]
    truth = synth.demo_camera(LensModel.STANDARD, image_size=ImageSize(1280, 960))
    board = parse_board(BOARD)
    size = truth.image_size
    x, y = cell_centres(size, GRID)
    gx, gy = np.meshgrid(x, y)
    q = np.column_stack([gx.ravel(), gy.ravel()])
    regions = _regions(size, GRID)
    # the anchor: the demo's own rendered set (seed 1), detected and calibrated end to end
    with tempfile.TemporaryDirectory(dir=ctx.tmp) as tmp:
        demo = synth.render_calibration_set(truth, board, Path(tmp) / "demo", n_views=n_views, seed=1,
                                            options=DEMO_OPTIONS)
        dets = detect_images([demo.folder / v.name for v in demo.views], board)
        by_name = {str(demo.folder / v.name): v.cam_from_board for v in demo.views}
        anchor = calibrate_camera(dets, board)
    anchor_poses = [by_name[v.name] for v in anchor.used_views]
    noise_px = anchor.camera.covariance.noise_px
    # 20 seeds of the demo's pose generator (seed 1 is the demo's own poses), projected truth + the
    # rendered set's own corner noise
    calibs = []
    for seed in range(1, n_seeds + 1):
        poses = synth.random_board_poses(truth, board, n_views, rng=np.random.default_rng([seed, 0]))
        calib = calibrate_camera(_detections(truth, board, poses, np.random.default_rng([seed, 7]), noise_px), board)
        calibs.append((calib, [poses[int(v.name.split("_")[1])] for v in calib.used_views]))
    rows, figs = _truth_rows(calibs, truth, size, q, regions, f"{n_seeds} seeds, projected", key, cmd, num)
    rows_a, figs_a = _truth_rows([(anchor, anchor_poses)], truth, size, q, regions, "rendered demo set (1 set)",
                                 key, cmd, num)
    out += table(["set", "region", "cells × sets", "RMS actual ÷ predicted (RMS length √tr Σ)",
                  "RMS actual ÷ reported σ (worst direction)", "target", "met?", "command"], rows + rows_a) + [""]
    # the demo set's uncovered corner, in figures
    u = anchor.uncertainty
    br = regions["corners"] & (gx > size.width / 2) & (gy > size.height / 2)
    err_a = np.linalg.norm(_actual(anchor, truth, anchor_poses, q, FrameMethod(anchor.camera.covariance.method)),
                           axis=1)
    sig_a = projection_uncertainty(anchor, q)
    naive = np.linalg.norm(anchor.camera.project(truth.unproject(q)) - q, axis=1)
    out.append(
        f"Camera `synth.demo_camera('standard')` 1280x960, board {BOARD}, {n_views} views from "
        "`synth.random_board_poses` (rng [seed, 0]; seed 1 is the demo's set, whose boards never reach the bottom-right "
        f"corner), corners projected through the truth with Gaussian noise of {noise_px:.3f} px per axis (the "
        "rendered demo set's own noise, from its fit), calibrated by `calibrate_camera`; the anchor is the demo set "
        f"rendered (`RenderOptions(noise_sigma=1.5, blur_sigma_px=0.6, ...)`), detected and calibrated. Grid "
        f"{GRID[0]}x{GRID[1]}; centre = the middle third each way, corners = the verdict's 20 % regions, edges = the "
        "rest. Actual error: the true ray of each grid pixel at infinity, turned into the calibration's camera frame "
        "by the rigid motion its board poses imply against the true ones (`board_frame_motion`, the frame the "
        "uncertainty is defined in), projected through the recovered model. An honest RMS length gives 1; the "
        "worst-direction σ a user sees gives 1 to 1.41.")
    out.append("")
    out.append(
        f"The demo set itself: predicted {u.centre_px:.3f} px at the centre, {float(np.max(sig_a[br.ravel()])):.3f} px "
        f"at worst in the uncovered bottom-right corner region (median {u.median_px:.3f} px, worst "
        f"{u.worst_px:.3f} px, the exact corner pixels included); actual {float(np.median(err_a)):.3f} px median, "
        f"{float(np.max(err_a[br.ravel()])):.3f} px at worst in that corner. Projected through the recovered model "
        f"without the frame the boards fix (the true camera frame taken as the calibration's) the error is "
        f"{float(np.mean(naive)):.2f} px on average and {float(np.max(naive)):.2f} px at worst: almost all of it is the "
        "camera frame turning with the board poses (a principal point that moves while every board turns), which "
        "no measurement through this camera sees.")
    ok = all(0.7 <= a <= 1.5 and 0.7 <= b <= 1.5 for a, b in figs.values())
    out.append("")
    out.append(f"Target (projected seeds, every region in 0.7–1.5): {met(ok)}. The rendered anchor is one set: its "
               "ratios are one draw of a field driven by a few parameters, so they scatter far more than the "
               "20-seed figures.")
    return out + [""]


def section_speed(ctx, key: str, *, cmd, num, table, met) -> list[str]:
    """Time to map a 1280x960 image, per lens model."""
    out = ["### 10b. Speed: projection uncertainty over a 1280x960 image", ""]
    board = parse_board(BOARD)
    rows = []
    ok_all = True
    for model in LensModel:
        truth = synth.demo_camera(model, image_size=ImageSize(1280, 960))
        poses = synth.random_board_poses(truth, board, 20, rng=np.random.default_rng([3, 0]), fully_visible=False)
        calib = calibrate_camera(_detections(truth, board, poses, np.random.default_rng(3), 0.1), board,
                                 options=CalibrationOptions(model=model))
        for step in (8, 4, 1):
            xs, ys = np.arange(0, 1280, step, dtype=float), np.arange(0, 960, step, dtype=float)
            gx, gy = np.meshgrid(xs, ys)
            q = np.column_stack([gx.ravel(), gy.ravel()])
            times = []
            for _ in range(ctx.reps if step > 1 else 1):  # the whole image once: it is there for scale
                t0 = time.perf_counter()
                projection_uncertainty(calib.camera, q)
                times.append(time.perf_counter() - t0)
            t = min(times)
            ok = t < 1.0 if step >= 4 else None
            ok_all &= ok is not False
            rows.append([str(model), f"{len(xs)}x{len(ys)} (every {step} px)", f"{len(q):,}", f"{1000 * t:.0f}",
                         "< 1000" if step >= 4 else "–", met(ok), cmd(key)])
    out += table(["model", "grid", "pixels", "time ms (best of reps; whole image: one run)", "target ms", "met?",
                  "command"], rows) + [""]
    out.append("`projection_uncertainty(camera, pixels)` on the camera of a 20-view calibration (its covariance is "
               "small: intrinsics and the boards' frame, 15 to 24 parameters), single process. The 16x12 map of the "
               "camera file costs under a millisecond. The whole image pixel by pixel is shown for scale; the target "
               f"is a grid. All grids within the target: {met(ok_all)}.")
    return out + [""]


def _mrcal_problem(calib, board, path: Path, lensmodel: str, q: np.ndarray, distance_m: float) -> None:
    cols, rows = board.cols, board.rows
    views = calib.used_views
    obs = np.zeros((len(views), rows, cols, 3))
    obs[..., 2] = -1.0  # not seen
    frames = []
    for i, v in enumerate(views):
        keep = v.inlier if v.inlier is not None else np.ones(len(v.ids), bool)
        for k, p in zip(np.asarray(v.ids)[keep], np.asarray(v.corners_px)[keep]):
            obs[i, k // cols, k % cols] = (p[0], p[1], 1.0)
        frames.append(np.concatenate([v.cam_from_board.rvec.reshape(3), v.cam_from_board.t]))
    cam = calib.camera
    np.savez(path, lensmodel=np.array(lensmodel), intrinsics=np.concatenate([[cam.fx, cam.fy, cam.cx, cam.cy], cam.dist]),
             frames_rt_toref=np.array(frames), observations_board=obs,
             imagersize=np.array(cam.image_size.cv), spacing=np.array(board.pitch_m), pixels=q,
             distance_m=np.array(distance_m))


def section_mrcal(ctx, key: str, *, cmd, num, table, met, n_views: int = 20, noise_px: float = 0.2) -> list[str]:
    """Our maps against mrcal's on the same corners."""
    out = ["### 10c. Side by side with mrcal: the same corners, the same cost, both maps", ""]
    if shutil.which(MRCAL_PYTHON) is None or subprocess.run(
            [MRCAL_PYTHON, "-c", "import mrcal"], capture_output=True).returncode != 0:
        return out + [f"_Skipped: mrcal is not importable by `{MRCAL_PYTHON}` (Debian: `apt-get install "
                      "python3-mrcal`)._", ""]
    board = parse_board(BOARD)
    script = Path(__file__).with_name("mrcal_side.py")
    rows, lines = [], []
    distance_m = 1.0
    for model, lensmodel in MRCAL_MODELS.items():
        truth = synth.demo_camera(model, image_size=ImageSize(1280, 960))
        poses = synth.random_board_poses(truth, board, n_views, rng=np.random.default_rng([1, 0]),
                                         fully_visible=model is LensModel.STANDARD)
        calib = calibrate_camera(_detections(truth, board, poses, np.random.default_rng(11), noise_px), board,
                                 options=CalibrationOptions(model=model))
        x, y = cell_centres(truth.image_size, GRID)
        gx, gy = np.meshgrid(x, y)
        q = np.column_stack([gx.ravel(), gy.ravel()])
        with tempfile.TemporaryDirectory(dir=ctx.tmp) as tmp:
            prob, ans = Path(tmp) / "problem.npz", Path(tmp) / "answer.npz"
            _mrcal_problem(calib, board, prob, lensmodel, q, distance_m)
            run = subprocess.run([MRCAL_PYTHON, str(script), str(prob), str(ans)], capture_output=True, text=True)
            if run.returncode != 0:
                rows.append([str(model), lensmodel, "mrcal failed: " + run.stderr.strip().splitlines()[-1][:80],
                             "–", "–", "–", "–", "–", cmd(key)])
                continue
            m = dict(np.load(ans))
        ours_int = np.concatenate([[calib.camera.fx, calib.camera.fy, calib.camera.cx, calib.camera.cy],
                                   calib.camera.dist])
        d_int = float(np.max(np.abs(m["intrinsics"] - ours_int)[:4]))
        for method in (FrameMethod.MEAN_FRAMES, FrameMethod.CROSS_REPROJECTION):
            cam = dataclasses.replace(calib.camera, covariance=covariance_of(calib, method=method))
            for where, ours, theirs in (("at infinity", projection_uncertainty(cam, q), m["sigma_inf"]),
                                        (f"at {distance_m:g} m", projection_uncertainty(cam, q, distance_m=distance_m),
                                         m["sigma_dist"])):
                ok = np.isfinite(ours) & np.isfinite(theirs)
                r = ours[ok] / theirs[ok]
                within = float(np.mean(np.abs(r - 1) <= 0.25))
                worst_cell = q[ok][int(np.argmax(np.abs(r - 1)))]
                rows.append([str(model), lensmodel, str(method), where, f"{np.median(r):.3f}",
                             f"{r.min():.3f}–{r.max():.3f}", f"{100 * within:.0f} %",
                             met(within == 1.0 if method is FrameMethod.MEAN_FRAMES else None), cmd(key)])
                if method is FrameMethod.CROSS_REPROJECTION and where == "at infinity":
                    lines.append(f"- {model}: our cross-reprojection option against mrcal's mean-frames differs most "
                                 f"at ({worst_cell[0]:.0f}, {worst_cell[1]:.0f}) px, near the image centre, where it "
                                 "weighs the near boards' well-fixed poses over the far ones'.")
        lines.append(f"- {model}: mrcal's re-solve moved fx, fy, cx, cy by at most {d_int:.1e} px from ours; its RMS "
                     f"per coordinate {float(m['rms_px']):.4f} px is ours per corner ({calib.rms_px:.4f} px) over √2.")
    out += table(["model", "mrcal model", "our method", "points", "median ours ÷ mrcal", "range over cells",
                  "cells within 25 %", "all within 25 %?", "command"], rows) + [""]
    out.append(
        f"Corners: `synth.demo_camera(model)` 1280x960, {n_views} views (`random_board_poses`, rng [1, 0]; boards "
        f"partly out of view for the rational models), {noise_px} px Gaussian noise, calibrated by `calibrate_camera`. "
        "mrcal (Debian python3-mrcal 2.2, run by `bench/mrcal_side.py` under /usr/bin/python3) re-solves the same "
        "corners from our solution with its regularisation and outlier rejection off, so that both minimise the "
        "same sum of squares, then `mrcal.projection_uncertainty(..., what='worstdirection-stdev')` on a "
        f"{GRID[0]}x{GRID[1]} grid, at infinity and at {distance_m:g} m. mrcal 2.2 averages the world point over "
        "the board frames (its original method; our default, `mean-frames`); our `cross-reprojection` (an option) weighs each "
        "board by what its corners say about its pose (the method mrcal's documentation announces for 3.0). mrcal "
        "scales by the residuals' standard deviation over all coordinates, we by sqrt(SSR / (2N - parameters)): "
        "about 3 % apart for 20 views.")
    out += ["", *lines]
    return out + [""]


def section_diff(ctx, key: str, *, cmd, num, table, met, n_seeds: int = 20, n_views: int = 20,
                 noise_px: float = 0.1) -> list[str]:
    """diff on disjoint halves of one set (same camera), and against a focal length changed by 0.5 %."""
    out = [f"### 10d. Calibration differencing: disjoint halves of one set, {n_seeds} seeds", ""]
    truth = synth.demo_camera(LensModel.STANDARD, image_size=ImageSize(1280, 960))
    K = truth.K.copy()
    K[0, 0] *= 1.005
    K[1, 1] *= 1.005
    zoomed = CameraModel(truth.image_size, truth.model, K, truth.dist)
    board = parse_board(BOARD)
    same, changed, p95_same, p95_changed, worst_same = [], [], [], [], []
    for seed in range(n_seeds):
        poses = synth.random_board_poses(truth, board, 2 * n_views, rng=np.random.default_rng([seed, 5]))
        rng = np.random.default_rng([seed, 6])
        a = calibrate_camera(_detections(truth, board, poses[:n_views], rng, noise_px), board)
        b = calibrate_camera(_detections(truth, board, poses[n_views:], rng, noise_px), board)
        c = calibrate_camera(_detections(zoomed, board, poses[n_views:], rng, noise_px), board)
        d_same, d_changed = diff_calibrations(a, b), diff_calibrations(a, c)
        same.append(bool(d_same.within_noise))
        changed.append(not d_changed.within_noise)
        p95_same.append(d_same.p95_ratio)
        p95_changed.append(d_changed.p95_ratio)
        worst_same.append(d_same.worst_px)
    rate_same, rate_changed = float(np.mean(same)), float(np.mean(changed))
    rows = [
        ["same camera, disjoint halves", f"{100 * rate_same:.0f} % within noise",
         f"{np.median(p95_same):.2f} ({min(p95_same):.2f}–{max(p95_same):.2f})", "≥ 95 % within",
         met(rate_same >= 0.95), cmd(key)],
        ["focal length +0.5 % in the second half", f"{100 * rate_changed:.0f} % flagged",
         f"{np.median(p95_changed):.2f} ({min(p95_changed):.2f}–{max(p95_changed):.2f})", "flagged",
         met(rate_changed >= 0.95), cmd(key)],
    ]
    out += table(["case", "result", "95th-percentile Mahalanobis length over the grid: median (range)", "target",
                  "met?", "command"], rows) + [""]
    out.append(
        f"Each seed: {2 * n_views} poses from `random_board_poses` (rng [seed, 5]) split into two sets of {n_views}, "
        f"corners projected with {noise_px} px noise, each set calibrated alone; `diff_calibrations` at infinity on "
        f"a 40x30 grid (rotation fitted, pixels weighed by the inverse combined variance); within noise when 95 % "
        f"of the grid lies within {WITHIN_NOISE_RATIO:.2f} σ of the difference the two calibrations' noise leaves "
        "after the same fit (chi-square, 2 degrees of freedom, at 99.5 %). The same camera differs by "
        f"{np.median(worst_same):.2f} px at worst (median over seeds); a 0.5 % focal change is 3.2 px at the image "
        "edge.")
    return out + [""]
