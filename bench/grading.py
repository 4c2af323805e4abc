"""Benchmark part for the one grading rule and the honesty of the σ it rests on (issue 22).

Sections (``bench/run.py --only grading`` runs them all):

- ``grading.honesty``: actual projection error over predicted σ, centre / edges / corners (the four
  exact corner pixels among them), over 20 seeds each of the standard, rational and fisheye models,
  and mrcal's σ on the same corners beside ours, cell by cell, for the two pinhole models.
- ``grading.sample``: the OpenCV stereo sample: each camera's grade and the rig's, the rational model's
  verdict and what ``--model auto`` chose, σ at the four exact corners per model, the JSON's worst
  figure against the plot title's.
- ``grading.array``: the pyCamSet three-camera set: each pair's rotation σ against the σ the camera
  poses' covariance implies (and the finite-difference figure it replaces), the shared-view counts.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import tempfile
from pathlib import Path

import cv2
import numpy as np

import uncertainty as ubench
from common import Context, detect_cached, skipped
from epipolar import synth
from epipolar.calibration.array import calibrate_array, relative_pose_jacobian
from epipolar.calibration.lens_field import project_in_field, unproject_in_field
from epipolar.calibration.model_choice import calibrate_auto
from epipolar.calibration.mono import calibrate_camera
from epipolar.calibration.stereo import calibrate_stereo
from epipolar.calibration.types import CalibrationOptions
from epipolar.calibration.uncertainty import board_frame_motion, projection_covariance
from epipolar.calibration.uncertainty_types import CORNER_NAMES, FrameMethod, UseRegion, cell_centres
from epipolar.core.camera import ImageSize, LensModel
from epipolar.core.errors import EpipolarError
from epipolar.core.geometry import Pose
from epipolar.sources.arrays import match_array_files
from epipolar.targets.board import parse_board

SIZE = ImageSize(1280, 960)
GRID = (32, 24)
NOISE_PX = 0.15
N_VIEWS = 20
HONEST = (0.67, 1.5)
#: mrcal's lens models for ours (its fisheye family has no Kannala-Brandt model).
MRCAL = {LensModel.STANDARD: "LENSMODEL_OPENCV5", LensModel.RATIONAL: "LENSMODEL_OPENCV8"}


def _pixels(size: ImageSize) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The grid's cell centres and the four exact corner pixels, with the masks of the three regions."""
    x, y = cell_centres(size, GRID)
    gx, gy = np.meshgrid(x, y)
    q = np.vstack([np.column_stack([gx.ravel(), gy.ravel()]), UseRegion.whole(size).corners_px])
    u, v = q[:, 0] / size.width, q[:, 1] / size.height
    centre = (np.abs(u - 0.5) < 1 / 6) & (np.abs(v - 0.5) < 1 / 6)
    corner = ((u < 0.2) | (u > 0.8)) & ((v < 0.2) | (v > 0.8))
    return q, {"centre": centre, "edges": ~centre & ~corner, "corners": corner}


def _actual(calib, truth, true_poses, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """|actual projection error| at infinity (the true ray carried into the calibration's frame as its board
    poses imply it, through the recovered model) and where both models map a ray."""
    motion = board_frame_motion(calib, true_poses, method=FrameMethod(calib.camera.covariance.method))
    rays, ok = unproject_in_field(truth, q)
    moved = np.where(ok[:, None], rays, [0.0, 0.0, 1.0]) @ motion.R.T
    err = np.linalg.norm(project_in_field(calib.camera, moved) - q, axis=1)
    _, ok_cal = unproject_in_field(calib.camera, q)
    return err, ok & ok_cal


def _detections(camera, board, poses, rng):
    return ubench._detections(camera, board, poses, rng, NOISE_PX)


def _mrcal_ok() -> bool:
    return shutil.which(ubench.MRCAL_PYTHON) is not None and subprocess.run(
        [ubench.MRCAL_PYTHON, "-c", "import mrcal"], capture_output=True).returncode == 0


def _mrcal_sigma(ctx: Context, calib, board, model: LensModel, q: np.ndarray) -> np.ndarray | None:
    """mrcal's worst-direction σ at infinity on the same corners (its re-solve from our solution)."""
    with tempfile.TemporaryDirectory(dir=ctx.tmp) as tmp:
        prob, ans = Path(tmp) / "problem.npz", Path(tmp) / "answer.npz"
        ubench._mrcal_problem(calib, board, prob, MRCAL[model], q, 1.0)
        run = subprocess.run([ubench.MRCAL_PYTHON, str(Path(ubench.__file__).with_name("mrcal_side.py")), str(prob),
                              str(ans)], capture_output=True, text=True)
        if run.returncode != 0:
            return None
        return np.asarray(np.load(ans)["sigma_inf"], dtype=np.float64)


def section_honesty(ctx, key: str, *, cmd, num, table, met, n_seeds: int = 20) -> list[str]:
    """Actual / predicted over 20 seeds per model, and mrcal beside ours on the same corners."""
    out = [f"### 12a. σ kept honest: actual error ÷ predicted σ over {n_seeds} seeds per model, and mrcal on the "
           "same corners", ""]
    board = parse_board(ubench.BOARD)
    q, regions = _pixels(SIZE)
    mrcal = _mrcal_ok()
    rows, mrows, notes = [], [], []
    all_ok = True
    for model in (LensModel.STANDARD, LensModel.RATIONAL, LensModel.FISHEYE):
        truth = synth.demo_camera(model, image_size=SIZE)
        ratios = {name: [] for name in regions}
        per_seed = {name: [] for name in regions}
        cells: list[np.ndarray] = []
        exact: list[np.ndarray] = []
        for seed in range(n_seeds):
            poses = synth.random_board_poses(truth, board, N_VIEWS, rng=np.random.default_rng([seed, 22]),
                                             fully_visible=False)
            calib = calibrate_camera(_detections(truth, board, poses, np.random.default_rng([seed, 23])), board,
                                     options=CalibrationOptions(model=model))
            used = [poses[int(v.name.split("_")[1])] for v in calib.used_views]
            err, ok = _actual(calib, truth, used, q)
            cov = projection_covariance(calib, q)
            rms_len = np.sqrt(np.trace(cov, axis1=1, axis2=2))
            good = ok & np.isfinite(rms_len) & (rms_len > 0)
            for name, mask in regions.items():
                r = err[good & mask] / rms_len[good & mask]
                ratios[name].append(r)
                per_seed[name].append(math.sqrt(float(np.mean(r**2))) if r.size else math.nan)
            exact.append(err[-4:] / rms_len[-4:])
            if mrcal and model in MRCAL:
                theirs = _mrcal_sigma(ctx, calib, board, model, q)
                if theirs is not None:
                    ours = np.sqrt(np.clip(np.linalg.eigvalsh(cov)[:, 1], 0, None))
                    m = np.isfinite(ours) & np.isfinite(theirs) & (theirs > 0)
                    cells.append(np.where(m, ours / np.where(m, theirs, 1.0), np.nan))
        for name in regions:
            a = np.concatenate(ratios[name])
            pooled = math.sqrt(float(np.mean(a**2)))
            seeds = np.array(per_seed[name])
            ok_region = HONEST[0] <= pooled <= HONEST[1]
            all_ok &= ok_region
            rows.append([str(model), name, str(a.size), f"**{pooled:.2f}**",
                         f"{np.nanmin(seeds):.2f}–{np.nanmax(seeds):.2f}", f"{HONEST[0]:g}–{HONEST[1]:g}",
                         met(ok_region), cmd(key)])
        e = np.concatenate(exact)
        notes.append(f"- {model}: at the four exact corner pixels alone, actual ÷ predicted is "
                     f"{math.sqrt(float(np.nanmean(e**2))):.2f} (RMS over {np.isfinite(e).sum()} corner-seeds).")
        if cells:
            c = np.vstack(cells)
            finite = c[np.isfinite(c)]
            within = float(np.mean(np.abs(finite - 1) <= 0.25))
            # beyond the constant noise scale: each seed's cells about that seed's own median ratio
            shape = np.abs(c / np.nanmedian(c, axis=1, keepdims=True) - 1)
            worst_k = np.unravel_index(int(np.nanargmax(shape)), shape.shape)[1]
            where = ("an exact corner pixel" if worst_k >= len(q) - 4 else
                     f"the cell at ({q[worst_k, 0]:.0f}, {q[worst_k, 1]:.0f}) px")
            mrows.append([str(model), MRCAL[model], str(len(cells)), f"{np.median(finite):.3f}",
                          f"{np.percentile(finite, 1):.3f}–{np.percentile(finite, 99):.3f}", f"{100 * within:.1f} %",
                          f"{100 * float(np.nanmax(shape)):.2f} % ({where})", met(within >= 0.95), cmd(key)])
    out += table(["model", "region", "cells × seeds", "RMS actual ÷ predicted (pooled)", "per seed (range)",
                  "target", "met?", "command"], rows) + [""]
    out.append(
        f"Each seed: `synth.demo_camera(model)` {SIZE}, {N_VIEWS} views from `synth.random_board_poses` (rng "
        f"[seed, 22], boards partly out of view so they reach the corners), corners projected through the truth "
        f"with {NOISE_PX} px Gaussian noise per axis, calibrated by `calibrate_camera` (its default frame, "
        "`mean-frames`: the world point is fixed to the boards as mrcal 2.x fixes it, through the mean of the "
        "board poses' errors). Pixels: a 32x24 grid and the image's four exact corner pixels; centre = the middle "
        "third each way, corners = the 20 % corner regions (the exact corners among them), edges = the rest. "
        "Actual error: the true ray of each pixel at infinity, carried into the calibration's camera frame by the "
        "motion its board poses imply against the true ones, projected through the recovered model "
        "(`project_in_field`: the fisheye model beyond 90° too). Predicted: the RMS length √tr Σ of the 2x2 "
        "projection covariance (the worst-direction σ a user reads is up to √2 smaller than an RMS length). One "
        "calibration's ratio is one draw of a field driven by a few parameters: the per-seed range shows how far "
        "a single calibration's error sits from its σ.")
    out += ["", *notes, ""]
    out.append(f"All regions of all three models within {HONEST[0]:g}–{HONEST[1]:g}: {met(all_ok)}.")
    out.append("")
    if not mrcal:
        out += [f"_mrcal skipped: `{ubench.MRCAL_PYTHON}` cannot import mrcal (Debian: `apt-get install "
                "python3-mrcal`)._", ""]
    else:
        out += table(["model", "mrcal model", "seeds", "median ours ÷ mrcal (cells × seeds)", "1st–99th percentile",
                      "cells within 25 %", "largest departure from the seed's own ratio (where)",
                      "≥ 95 % within 25 %?", "command"], mrows) + [""]
        out.append(
            "The same corners of the same seeds, re-solved by mrcal (Debian python3-mrcal, `bench/mrcal_side.py` under "
            "/usr/bin/python3, regularisation and outlier rejection off so both minimise one cost) from our "
            "solution; `mrcal.projection_uncertainty(..., atinfinity=True, what='worstdirection-stdev')` against "
            "ours (worst direction, mean-frames) cell by cell, the exact corner pixels included. mrcal scales by the "
            "residuals' standard deviation over all coordinates, we by sqrt(SSR / (2N − parameters)): "
            "sqrt(2N / (2N − parameters)), about 4 % for 20 partly visible views, the same at every pixel. That "
            "constant is where the two differ; the last column is what is left of the difference once it is "
            "taken out, cell by cell and seed by seed.")
        out.append("")
    return out


def _umap_title(calib) -> str:
    from epipolar.report.uncertainty_plots import uncertainty_title

    return uncertainty_title(calib.uncertainty)


def section_sample(ctx, key: str, *, cmd, num, table, met) -> list[str]:
    """The OpenCV sample: cameras, rig, models, exact corners, one worst figure."""
    out = ["### 12b. The OpenCV stereo sample graded by one rule", ""]
    folder = ctx.data / "opencv_stereo_sample"
    if not folder.is_dir():
        return out + skipped("opencv_stereo_sample", folder)
    from epipolar.cli.calibrate import calibration_summary
    from epipolar.sources.images import natural_key

    board = parse_board("chessboard:9x6:25mm")
    dets = {s: detect_cached(ctx, sorted(folder.glob(f"{s}*.jpg"), key=natural_key), board) for s in ("left", "right")}
    cams = {s: calibrate_camera(dets[s], board) for s in dets}
    rig = calibrate_stereo(dets["left"], dets["right"], board)
    worse = cams["left"].verdict.worst(cams["right"].verdict)
    side_notes = [r for r in rig.reasons if r.code.startswith(("left-", "right-")) and r.severity.value == "info"]
    rows = [
        ["left camera (`calibrate`)", cams["left"].verdict.value, "; ".join(r.code for r in cams["left"].reasons), "–",
         "–", cmd(key)],
        ["right camera (`calibrate`)", cams["right"].verdict.value, "; ".join(r.code for r in cams["right"].reasons),
         "–", "–", cmd(key)],
        ["rig (`calibrate-stereo`)", rig.verdict.value, "; ".join(r.code for r in rig.reasons),
         f"at most {worse.value}; no camera finding shown as a note",
         met(rig.verdict.rank >= worse.rank and not side_notes), cmd(key)],
    ]
    out += table(["result", "verdict", "reasons (grade-setting first)", "target", "met?", "command"], rows) + [""]
    # models: the rational one's verdict, --model auto, σ at the four exact corners
    rational = calibrate_camera(dets["left"], board, options=CalibrationOptions(model=LensModel.RATIONAL))
    auto = calibrate_auto(dets["left"], board)
    chosen = next((r for r in auto.reasons if r.code == "model-auto"), None)
    rich = next((r for r in rational.reasons if r.code == "model-too-rich"), None)
    out += table(["case", "result", "target", "met?", "command"], [
        ["rational model, left camera", f"{rational.verdict.value}: " + "; ".join(r.code for r in rational.reasons),
         "not usable unless the data determine it", met(rational.verdict.value == "poor" and rich is not None),
         cmd(key)],
        ["its words", rich.message if rich is not None else "(none)", "says so in words", met(rich is not None),
         cmd(key)],
        ["`--model auto`, left camera", (chosen.message if chosen is not None else "(no note)")
         + f" → verdict {auto.verdict.value}", "a model whose terms the views determine",
         met(chosen is not None and not any(r.code == "model-too-rich" for r in auto.reasons)), cmd(key)],
    ]) + [""]
    rows = []
    ok_all = True
    for model, fix_k3 in ((LensModel.STANDARD, True), (LensModel.STANDARD, False), (LensModel.RATIONAL, False),
                          (LensModel.THIN_PRISM, False), (LensModel.FISHEYE, False)):
        try:
            c = calibrate_camera(dets["left"], board, options=CalibrationOptions(model=model, fix_k3=fix_k3))
        except EpipolarError as exc:
            rows.append([str(model) + (" (k3 = 0)" if fix_k3 else ""), f"fails: {exc}", "", "", "", "", cmd(key)])
            continue
        u = c.uncertainty
        _, has_ray = unproject_in_field(c.camera, UseRegion.whole(c.camera.image_size).corners_px)
        finite = np.isfinite(u.corner_sigma_px)
        ok = bool(np.all(finite == has_ray)) and (u.worst_px >= np.nanmax(u.corner_sigma_px) if finite.any() else True)
        ok_all &= ok
        title = _umap_title(c)
        summary = calibration_summary(c)["uncertainty"]
        same = f"{summary['worst_px']:.2f} px" in title
        ok_all &= same
        rows.append([str(model) + (" (k3 = 0)" if fix_k3 else ""),
                     ", ".join(f"{n} {v:.2f}" if math.isfinite(v) else f"{n} no ray"
                               for n, v in zip(CORNER_NAMES, u.corner_sigma_px)),
                     f"{100 * u.outside_fraction:.1f} %" + (f" ({u.outside_where})" if u.outside_where else ""),
                     f"{summary['worst_px']:.3f} px at {summary['worst_where']}", title, met(ok and same), cmd(key)])
    out += table(["model (left camera)", "σ at the four exact corners px", "outside the model's field",
                  "JSON worst", "plot title", "finite where a ray maps, worst covers the corners, JSON = title?",
                  "command"], rows) + [""]
    out.append(
        f"`chessboard:9x6:25mm` (the square size is unknown; pixels do not depend on it), 13 views per camera. The "
        "exact corners are the corner pixels (0, 0), (639, 0), (0, 479), (639, 479). 'No ray': the fitted model maps "
        "no ray to that pixel (the rational fit's radial mapping peaks at 369 px from the principal point, before "
        "the corners 378-421 px out); the share of the image that is so is counted in the verdict. The JSON worst is "
        "`calibrate --json`'s `uncertainty.worst_px`; the plot title is the uncertainty figure's (the report's). "
        f"All rows as targeted: {met(ok_all)}.")
    return out + [""]


def _fd_rotation_std_deg(a: Pose, b: Pose, C: np.ndarray) -> float:
    """The figure the array used to give: a 1e-7 central difference through cv2.Rodrigues (0 for every pair)."""
    base = b @ a.inverse()

    def f(vec: np.ndarray) -> np.ndarray:
        qa = Pose(cv2.Rodrigues(vec[0:3].reshape(3, 1))[0] @ a.R, a.t + vec[3:6])
        qb = Pose(cv2.Rodrigues(vec[6:9].reshape(3, 1))[0] @ b.R, b.t + vec[9:12])
        q = qb @ qa.inverse()
        return np.concatenate([Pose(q.R @ base.R.T, np.zeros(3)).rvec, q.t - base.t])

    J = np.zeros((6, 12))
    for k in range(12):
        step = np.zeros(12)
        step[k] = 1e-7
        J[:, k] = (f(step) - f(-step)) / 2e-7
    return math.degrees(math.sqrt(max(float(np.trace((J @ C @ J.T)[:3, :3])), 0.0)))


def _shown(block: dict | None) -> dict | None:
    return None if block is None else {k: block[k] for k in ("baseline_std_m", "rotation_std_deg", "source")}


def section_array(ctx, key: str, *, cmd, num, table, met) -> list[str]:
    """pyCamSet: pair rotation σ against the pose covariance's, shared views, extract-rig."""
    out = ["### 12c. pyCamSet: each pair's rotation σ against the camera poses' covariance", ""]
    folder = ctx.data / "charuco_multicam_pycamset"
    if not folder.is_dir():
        return out + skipped("charuco_multicam_pycamset", folder)
    board = parse_board("charuco:20x20:4mm:3.2mm:DICT_4X4_1000")
    frames = match_array_files({f"c{k}": str(folder / str(k) / "cal*.jpg") for k in (1, 2, 3)})
    dets = {n: detect_cached(ctx, [f[n] for f in frames], board) for n in ("c1", "c2", "c3")}
    cal = calibrate_array(dets, board)
    cams = {c.name: c for c in cal.cameras}
    rows, ok_all = [], True
    for p in cal.pairs:
        a, b = cams[p.a], cams[p.b]
        # what the two poses' own covariances imply (independent: the file keeps no cross term)
        C = np.zeros((12, 12))
        C[:6, :6], C[6:, 6:] = a.pose_covariance, b.pose_covariance
        J = relative_pose_jacobian(a.cam_from_ref, b.cam_from_ref)
        implied = math.degrees(math.sqrt(max(float(np.trace((J @ C @ J.T)[:3, :3])), 0.0)))
        ratio = p.rotation_std_deg / implied if implied > 0 else math.nan
        ok = 0.5 <= ratio <= 2.0
        ok_all &= ok
        shared = sum(1 for f in cal.frames if p.a in f.used_by and p.b in f.used_by)
        rows.append([f"{p.a}–{p.b}", f"{p.rotation_std_deg:.4f}°", f"{implied:.4f}°", f"{ratio:.2f}",
                     f"{_fd_rotation_std_deg(a.cam_from_ref, b.cam_from_ref, C):.4f}°",
                     f"{p.n_shared_views} (frames both used: {shared})", met(ok and shared == p.n_shared_views),
                     cmd(key)])
    out += table(["pair", "rotation σ (joint covariance, analytic)", "implied by the two poses' covariances",
                  "ratio", "the old 1e-7 finite difference", "shared views", "0.5–2x and the count right?",
                  "command"], rows) + [""]
    limits = next((r.message for r in cal.reasons if r.code == "limits"), "")
    with tempfile.TemporaryDirectory(dir=ctx.tmp) as tmp:
        from epipolar.cli import main

        arr, rig = Path(tmp) / "array.json", Path(tmp) / "rig.json"
        from epipolar.io.array_file import save_array

        save_array(arr, cal)
        code = main(["extract-rig", str(arr), "--left", "c1", "--right", "c2", "-o", str(rig)])
        written = json.loads(rig.read_text()).get("pose_uncertainty") if code == 0 else None
    pair = cal.pair("c1", "c2")
    same = written is not None and pair is not None and math.isclose(written["rotation_std_deg"],
                                                                     pair.rotation_std_deg, rel_tol=1e-12)
    out += [f"The verdict's own words: \"{limits}\".", "",
            f"`extract-rig --left c1 --right c2` writes `pose_uncertainty` = {json.dumps(_shown(written))}: the σ it "
            f"prints ({met(same)}). All pairs as targeted: {met(ok_all)}.", "",
            "The implied σ treats the two poses as independent (the array file keeps each camera's 6x6 pose "
            "covariance, not their cross term); for pairs with the reference camera c1 it is that camera's pose σ "
            "itself. The pair's σ comes from the joint covariance of both poses through the analytic Jacobian of "
            "`b_from_a = b_from_ref · a_from_ref⁻¹`, raised to the pair's delete-a-group jackknife where larger. A "
            "1e-7 step through `cv2.Rodrigues` gave 0 for every pair: OpenCV returns a rotation below 1e-5 rad as "
            "exactly zero.", ""]
    return out

