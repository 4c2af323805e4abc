"""Benchmark part for guided capture (issue 21): stills kept from the real sets, the simulated sessions with and
without guidance (a camera, a fisheye, a rig), and what a suggestion costs."""

from __future__ import annotations

import math
import os
import statistics
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
from scipy import stats

from common import images, skipped
from epipolar.apps.capture_sim import (
    SimulationOptions,
    actual_projection_vectors,
    predicted_worst_draws,
    simulate_capture,
    simulate_rig_capture,
    truth_lens,
)
from epipolar.calibration.capture import Capture, CaptureOptions, run_capture
from epipolar.calibration.capture_guide import Guide
from epipolar.calibration.capture_rules import Target
from epipolar.calibration.model_choice import calibrate_auto
from epipolar.calibration.mono import calibrate_camera
from epipolar.calibration.session import Session
from epipolar.calibration.stereo import calibrate_stereo
from epipolar.calibration.stereo_types import StereoOptions
from epipolar.calibration.types import CalibrationOptions
from epipolar.calibration.uncertainty import (
    board_frame_motion,
    projection_covariance,
    projection_jacobian,
    worst_direction,
)
from epipolar.calibration.uncertainty_types import DEFAULT_CELLS, cell_centres
from epipolar.core.camera import ImageSize, LensModel
from epipolar.detection.detect import detect_images
from epipolar.detection.types import Detection, DetectionStatus
from epipolar.sources.frames import VideoSource, open_source
from epipolar.sources.live import single_reader
from epipolar.synth.boards import board_corners_px, random_board_poses
from epipolar.synth.cameras import demo_camera
from epipolar.synth.sweeps import render_sweep_video
from epipolar.targets.board import parse_board

SEEDS = (0, 1, 2, 3, 4)
NEVER = 80  # an unguided session that never meets the target counts as this many views

STILL_SETS = [
    ("OpenCV sample, left", "opencv_stereo_sample", "left*.jpg", "chessboard:9x6:25mm"),
    ("OpenCV sample, right", "opencv_stereo_sample", "right*.jpg", "chessboard:9x6:25mm"),
    ("6 MP phone set", "chessboard_6mp_visual_servoing", "I*.jpg", "chessboard:8x6:25mm"),
    ("ChArUco 4K", "charuco_mono3d", "Calibration_Day5_Fyra-*.jpg", "charuco:5x10:55mm:43mm:DICT_4X4_50:legacy"),
    ("ChArUco pyCamSet cam 1", "charuco_multicam_pycamset/1", "cal*.jpg", "charuco:20x20:4mm:3.2mm:DICT_4X4_1000"),
    ("ChArUco pyCamSet cam 2", "charuco_multicam_pycamset/2", "cal*.jpg", "charuco:20x20:4mm:3.2mm:DICT_4X4_1000"),
    ("ChArUco pyCamSet cam 3", "charuco_multicam_pycamset/3", "cal*.jpg", "charuco:20x20:4mm:3.2mm:DICT_4X4_1000"),
    ("fisheye set, left (extra)", "fisheye_stereo_sourishg", "left*.jpg", "chessboard:9x6:24.23mm"),
    ("webcam rig, left (extra: motion-blurred)", "stereo_webcam_1280x720_bakaaayush", "left_*.png",
     "chessboard:7x10:23mm"),
]


def _judge_stills(paths, board, tmp: Path) -> tuple[Capture, list[str]]:
    cap = Capture(Session.create(tmp, board, ["cam"]), options=CaptureOptions(stills=True))
    with open_source([str(p) for p in paths]) as src:
        run_capture(cap, single_reader(src), stop_when_done=False)
    cap.close()
    return cap, [str(p) for p in paths]


def section_stills(ctx, key: str, *, cmd, num, table, met) -> list[str]:
    """Each real set as a folder of stills: what capture keeps against what calibrate uses."""
    lines = ["### 7b. Stills judged photo by photo: the real sets as folders", ""]
    rows, targets = [], []
    with tempfile.TemporaryDirectory(dir=ctx.tmp) as tmp:
        for k, (label, folder, pattern, spec) in enumerate(STILL_SETS):
            path = ctx.data / folder
            if not path.is_dir():
                lines += skipped(folder, path)
                continue
            board = parse_board(spec)
            paths = images(path, pattern)
            t0 = time.perf_counter()
            cap, names = _judge_stills(paths, board, Path(tmp) / f"s{k}")
            dt = time.perf_counter() - t0
            kept = {names[o.index] for o in cap.outcomes if o.kept}
            calib = calibrate_camera(detect_images(names, board, workers=1), board,
                                     options=CalibrationOptions(model=LensModel.FISHEYE if "fisheye" in folder
                                                                else LensModel.STANDARD))
            used = {v.name for v in calib.views if v.used}
            missing = sorted(os.path.basename(n) for n in used - kept)
            refused = [f"{os.path.basename(names[o.index])}: {o.reason}" for o in cap.outcomes
                       if not o.kept and names[o.index] in used]
            if label.startswith("OpenCV sample, left"):
                targets.append(("OpenCV sample's 13 left stills: at least 12 kept", len(kept) >= 12))
            if label.startswith(("6 MP", "ChArUco")):
                targets.append((f"{label}: every image calibrate uses is kept", not missing))
            rows.append([label, str(len(paths)), str(len(kept)), str(len(used)), ", ".join(missing) or "–",
                         "; ".join(refused[:2]) or "–", num(dt / max(len(paths), 1) * 1000, 0), cmd(key)])
    lines += table(["set", "photos", "kept by capture", "used by calibrate", "used but not kept", "why not kept",
                    "ms per photo", "command"], rows)
    lines += ["", "Capture judges each photo on its own (`capture SRC` with a folder or a glob): the board found "
              "(ChArUco: 12 corners or more), sharp (edge widths along the board's two directions: a smear along "
              "one direction over 2.3 px, or edges over 8 px, at an 800 px diagonal, scaled with the diagonal), and "
              "not a copy of a kept photo's board pose (corners within 1 px RMS, the rule calibrate counts copies "
              "by). The fisheye set's left1/left2 are one pose on a tripod (0.3 px apart): calibrate counts them "
              "once, capture keeps one. The webcam set's refused views are the motion-blurred ones its verdict "
              "calls smeared."]
    sweep = _sweep_as_stills(ctx)
    lines += ["", sweep]
    for what, ok in targets:
        lines.append(f"Target — {what}: {met(ok)}.")
    return lines + [""]


def _sweep_as_stills(ctx) -> str:
    """The capture bench's sweep video (the motion-blurred frames behind the biased fixed-interval sets) as stills."""
    board = parse_board("chessboard:9x6:25mm")
    out = []
    with tempfile.TemporaryDirectory(dir=ctx.tmp) as tmp:
        for seed in (0, 1, 2):
            sweep = render_sweep_video(demo_camera(image_size=ImageSize(640, 480)), board, Path(tmp) / f"v{seed}.avi",
                                       n_stops=16, seed=seed)
            folder = Path(tmp) / f"f{seed}"
            folder.mkdir()
            with VideoSource(str(sweep.path)) as src:
                for f in src:
                    cv2.imwrite(str(folder / f"frame{f.index:04d}.png"), f.image)
            cap, names = _judge_stills(images(folder, "*.png"), board, Path(tmp) / f"s{seed}")
            moving = [o for o in cap.outcomes if sweep.motion_px[o.index] > 1.5 and o.code not in ("no-board", "partial")]
            kept = [o for o in moving if o.kept]
            out.append(f"seed {seed}: {len(moving)} moving frames with the board whole, {len(kept)} kept"
                       + (" (" + ", ".join(f"{sweep.motion_px[o.index]:.1f} px" for o in kept) + " of motion)"
                          if kept else ""))
    return ("The synthetic sweep videos (`render_sweep_video(demo_camera(640x480), chessboard:9x6:25mm, n_stops=16)`) "
            "as folders of stills: " + "; ".join(out) + ". Seed 0 is the video behind section 7a's fixed-interval "
            "sets, whose moving frames bias the calibration; every one of them is refused. The ones kept on other "
            "seeds moved along a diagonal of the board, which widens both of its edge directions alike and so "
            "reads as a soft lens (a limit of measuring along the board's two directions).")


def _truths(ctx):
    """(label, truth camera, board) of the real sets the simulation takes as truth: the OpenCV sample's left
    camera; the fisheye set's left camera with the default 4 terms (the lens's 389-px disc, where that model folds
    at 338 px: the simulated lens lights only that much); and the same camera with the terms
    `--fisheye-terms auto` chooses (2 on this set), whose field covers the whole disc."""
    out = []
    for label, folder, pattern, spec, model in (
            ("OpenCV sample, left camera", "opencv_stereo_sample", "left*.jpg", "chessboard:9x6:25mm", LensModel.STANDARD),
            ("fisheye set, left camera", "fisheye_stereo_sourishg", "left*.jpg", "chessboard:9x6:24.23mm",
             LensModel.FISHEYE)):
        path = ctx.data / folder
        if not path.is_dir():
            continue
        board = parse_board(spec)
        dets = detect_images([str(p) for p in images(path, pattern)], board, workers=1)
        calib = calibrate_camera(dets, board, options=CalibrationOptions(model=model))
        out.append((label, calib.camera, board))
        if model is LensModel.FISHEYE:
            auto = calibrate_auto(dets, board, options=CalibrationOptions(model=model))
            terms = truth_lens(auto.camera)[1]
            out.append((f"{label}, {terms} terms (`--fisheye-terms auto`)", auto.camera, board))
    return out


#: The simulation's arms: guided, unguided, and the fixed corners-and-edges plan.
ARMS = ("on", "off", "fixed")


def section_simulate(ctx, key: str, *, cmd, num, table, met) -> list[str]:
    """Guided against unguided sessions (and a fixed corners-and-edges plan) in simulation, 5 seeds, the target
    0.3px@95%, 80 frames at most."""
    lines = ["### 7c. Guided capture in simulation: views to reach 0.3 px over 95 % of the image (and the fisheye at "
             "0.1 px)", ""]
    truths = _truths(ctx)
    if not truths:
        return lines + skipped("opencv_stereo_sample", ctx.data / "opencv_stereo_sample")
    # the fisheye meets 0.3 px at the 10-view floor in every arm: it is run again at 0.1 px, where the arms differ
    runs = [(label, truth, board, "0.3px@95%") for label, truth, board in truths]
    runs += [(f"{label}, at 0.1 px", truth, board, "0.1px@95%") for label, truth, board in truths if truth.is_fisheye]
    rows, verdicts = [], []
    for label, truth, board, target_text in runs:
        target = Target.parse(target_text)
        counted: dict[str, list[int]] = {arm: [] for arm in ARMS}
        ratios = []
        honesty: list[tuple[float, float]] = []
        t_arm = dict.fromkeys(ARMS, 0.0)
        for arm in ARMS:
            guide = arm == "on"
            for seed in SEEDS:
                t0 = time.perf_counter()
                r = simulate_capture(truth, board, options=SimulationOptions(guide=guide, fixed_plan=arm == "fixed",
                                                                             seed=seed, target=target, max_frames=80))
                t_arm[arm] += time.perf_counter() - t0
                counted[arm].append(r.views if r.target_met else NEVER)
                ratio = r.actual_worst_px / r.predicted_worst_px if r.predicted_worst_px > 0 else math.nan
                honest = (r.actual_worst_px / r.predicted_worst_median_px if r.predicted_worst_median_px > 0
                          else math.nan)
                ratios.append((guide, ratio))
                if guide:
                    honesty.append((honest, r.actual_worst_percentile))
                rows.append([label, arm, str(seed), str(r.views), str(r.frames),
                             met(r.target_met), num(r.figure, 3), num(r.predicted_worst_px, 3), num(r.actual_worst_px, 3),
                             num(ratio, 2), num(r.predicted_worst_median_px, 3), num(honest, 2),
                             num(100 * r.actual_worst_percentile, 0),
                             r.calibration.verdict.value if r.calibration else "–",
                             f"`epipolar capture --simulate TRUTH.json --board {board.spec} --guide {arm} "
                             f"--target {target_text} --max-frames 80 --seed {seed} -o cam.json --json`"])
        g, u, f = (statistics.median(counted[arm]) for arm in ARMS)
        guided_ratios = [x for gd, x in ratios if gd and math.isfinite(x)]
        verdicts.append((label, g, u, f, guided_ratios, t_arm, honesty))
    lines += table(["truth", "guide", "seed", "views kept", "frames", "target met", "target figure px",
                    "predicted worst px", "actual worst px", "actual / predicted", "predicted median worst px (draws)",
                    "actual / median worst", "actual worst's percentile %", "verdict", "command"], rows)
    lines.append("")
    for label, g, u, f, gr, t_arm, hon in verdicts:
        ratio = g / u
        within = sum(x <= 1.5 for x in gr)
        med_ratio = statistics.median(gr)
        pct = ", ".join(f"{100 * p:.0f}" for _, p in hon)
        lines.append(f"{label}: guided {g:g} views (median of {len(SEEDS)} seeds), unguided {u:g} (never met counts "
                     f"{NEVER}); ratio {ratio:.2f} — target at most 0.6x: {met(ratio <= 0.6)}; the fixed plan {f:g} "
                     f"(guided ÷ fixed {g / f:.2f}: guidance beats the fixed plan: {met(g < f)}). Guided sessions' actual "
                     f"worst projection error against the truth within 1.5x of the predicted worst σ: {within} of "
                     f"{len(gr)} seeds (median {med_ratio:.2f}x) — target as the issue states it: "
                     f"{met(within == len(gr))} on every seed, {met(med_ratio <= 1.5)} by the median. Against what "
                     f"each camera's covariance predicts for the same figure (the worst of the same cells, 200 draws): "
                     f"actual / predicted median worst {statistics.median(h for h, _ in hon):.2f}x (median of the "
                     f"guided seeds); the actual worst's percentile among the draws {pct} (honest: uniform over "
                     f"0-100). Time: guided {t_arm['on']:.0f} s, unguided {t_arm['off']:.0f} s, fixed plan "
                     f"{t_arm['fixed']:.0f} s for the {len(SEEDS)} seeds.")
    lines += ["", "The truths are the calibrations of the real sets (`calibrate` on the OpenCV sample's left images; on "
              "the fisheye set's left images with `--model fisheye`, whose 4-term polynomial folds at 338 px inside "
              "the lens's 389-px disc, so that its simulated lens lights only 338 px; and with `--model fisheye "
              "--fisheye-terms auto`, whose field covers the whole disc). Every calibration of a session fits the "
              "truth's model, a fisheye's with the truth's number of terms. Corners: the synthetic world's projection "
              "through the truth plus 0.1 px of Gaussian noise per coordinate. Guided: the person holds the pose "
              "whose true image is the ghost, off by 5 % of the field of view in direction, 5 % in distance and 5° "
              "of tilt, and holds it again (a frame spent) until it matches; a pose not matched in three holds is "
              "skipped. Unguided: the whole board in view, its centre anywhere it can be, tilted up to 45° in any "
              "direction, kept by ROS's novelty rule. Fixed (the issue's 'for scale' plan, `--guide fixed`): the "
              "board into each corner, each edge and the centre (at 20 %, 50 % and 80 % of the image), tilted 30°, "
              "45°, 15°, 40°, 10°, 25° in turn rounds with its outer edge away, held with the same hand's error, every "
              "shot kept. Every arm stops by capture's rule: the figure met by a calibration whose verdict is not poor "
              "and asks for no more views (10 at least). The figure and the verdict are `calibrate`'s on the kept "
              "views; 'actual worst' is the written camera's largest error over its 16x12 map cells against the "
              "truth (after the rigid motion its board poses imply, at infinity), 'predicted worst' its map's worst "
              "cell. 'Predicted median worst' is the median, over 200 parameter errors drawn from the written camera's "
              "full covariance (intrinsics and boards' frame, linearised, at infinity: "
              "`capture_sim.predicted_worst_draws`), of the longest error over the same cells, and the percentile is "
              "the share of those draws below the actual worst: that is the like-for-like prediction of a maximum "
              "of correlated 2-D error lengths, which the largest worst-direction σ is not. Whether the covariance "
              "itself is honest, measured over many seeds of fixed views and of whole sessions: section 7f "
              "(`bench/run.py --only capture.honesty`)."]
    return lines + [""]


def _rig_truths(ctx):
    """(label, folder, board, truth rig, model) of the real rigs the simulation takes as truth."""
    out = []
    for label, folder, spec, model in (("OpenCV sample rig", "opencv_stereo_sample", "chessboard:9x6:25mm",
                                        LensModel.STANDARD),
                                       ("fisheye set rig", "fisheye_stereo_sourishg", "chessboard:9x6:24.23mm",
                                        LensModel.FISHEYE)):
        path = ctx.data / folder
        if not path.is_dir():
            continue
        board = parse_board(spec)
        lefts = images(path, "left*.jpg")
        rights = [p.with_name(p.name.replace("left", "right")) for p in lefts]
        left = detect_images([str(p) for p in lefts], board, workers=1)
        right = detect_images([str(p) for p in rights], board, workers=1)
        truth = calibrate_stereo(left, right, board, options=StereoOptions(model=model)).rig
        out.append((label, folder, board, truth))
    return out


def section_rig(ctx, key: str, *, cmd, num, table, met) -> list[str]:
    """Stereo rigs in simulation with the depth-σ target: a pinhole rig and a fisheye rig."""
    lines = ["### 7d. Guided rig capture in simulation: pairs to reach a depth σ of 2 mm at 2 m", ""]
    truths = _rig_truths(ctx)
    if not truths:
        return lines + skipped("opencv_stereo_sample", ctx.data / "opencv_stereo_sample")
    target = Target.parse("2mm@2m")
    rows, words = [], []
    for label, folder, board, truth in truths:
        counted, ratios = {True: [], False: []}, []
        for guide in (True, False):
            for seed in SEEDS:
                r = simulate_rig_capture(truth, board, options=SimulationOptions(guide=guide, seed=seed, target=target,
                                                                                 max_frames=80))
                counted[guide].append(r.views if r.target_met else NEVER)
                ratio = r.actual_m / r.predicted_m if r.predicted_m > 0 else math.nan
                if guide:
                    ratios.append(ratio)
                rows.append([label, "on" if guide else "off", str(seed), str(r.views), str(r.frames), met(r.target_met),
                             num(1000 * r.figure, 2), num(1000 * r.actual_m, 2), num(ratio, 2),
                             r.calibration.verdict.value if r.calibration else "–",
                             f"`epipolar capture --simulate RIG.json --board {board.spec} --guide "
                             f"{'on' if guide else 'off'} --target 2mm@2m --max-frames 80 --seed {seed} -o rig.json "
                             f"--json`"])
        g, u = statistics.median(counted[True]), statistics.median(counted[False])
        finite = [x for x in ratios if math.isfinite(x)]
        words.append(f"{label} (`calibrate-stereo{' --model fisheye' if truth.left.is_fisheye else ''}` on "
                     f"{folder}, baseline {1000 * truth.baseline_m:.1f} mm): guided {g:g} pairs (median of "
                     f"{len(SEEDS)} seeds), unguided {u:g}: ratio {g / u:.2f} — target at most 0.6x: "
                     f"{met(g / u <= 0.6)}; {sum(x <= 1.5 for x in finite)} of {len(finite)} guided seeds' actual error "
                     "within 1.5x of the predicted σ.")
    lines += table(["truth", "guide", "seed", "pairs kept", "frames", "target met",
                    "depth σ at 2 m mm (calibration part)", "actual depth error mm", "actual / predicted", "verdict",
                    "command"], rows)
    lines += [""] + words + ["", "The figure is the written rig file's own: the calibration part of its depth table "
              "at 2 m (`sigma_calibration_m`, the jackknife of `calibrate-stereo`); the guidance aims at its linearised "
              "form (`rig_information`; for two fisheyes its running solve is `cv2.fisheye.stereoCalibrate`). A session "
              "stops when the figure is met by a rig whose verdict is not poor and asks for no more views (10 pairs at "
              "least). Actual: a point on the true left optical axis at 2 m, seen at its true pixels, triangulated with "
              "the written rig; one point's error against its σ scatters as |N(0,1)| (above 1.5 about 13 % of the "
              "time). The fisheye world lights each camera's image circle as the real set's images do (its thumbnails "
              "are discs), and the written rig is graded over those discs."]
    return lines + [""]


def section_speed(ctx, key: str, *, cmd, num, table, met) -> list[str]:
    """What one suggestion costs: 1280x720, 30 views, against the running calibration it follows."""
    lines = ["### 7e. The cost of a suggestion: 1280x720, 30 kept views", ""]
    board = parse_board("chessboard:9x6:25mm")
    cam = demo_camera(image_size=ImageSize(1280, 720))
    rng = np.random.default_rng(0)
    dets = []
    for k, pose in enumerate(random_board_poses(cam, board, 30, rng=rng)):
        ids, px = board_corners_px(cam, board, pose)
        dets.append(Detection(name=f"view{k}", status=DetectionStatus.FOUND, image_size=cam.image_size,
                              corners_px=px + rng.normal(0, 0.1, px.shape), ids=ids))
    load0 = os.getloadavg()[0]
    t0, c0 = time.perf_counter(), time.process_time()
    calib = calibrate_camera(dets, board, options=CalibrationOptions(holdout_folds=5))
    t_cal, c_cal = time.perf_counter() - t0, time.process_time() - c0
    guide = Guide(board, cam.image_size, target=Target.parse("0.3px@95%"))
    walls, cpus = [], []
    for _ in range(max(ctx.reps, 5)):
        t0, c0 = time.perf_counter(), time.process_time()
        s = guide.plan(calib, 30)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    load1 = os.getloadavg()[0]
    wall, cpu = statistics.median(walls), statistics.median(cpus)
    lines += table(["step", "wall ms (median)", "CPU ms (median)", "command"],
                   [["the suggestion (holdable poses scored by the target's figure)", num(1000 * wall, 0),
                     num(1000 * cpu, 0), cmd(key)],
                    ["the running calibration it follows (calibrate_camera, 5 folds)", num(1000 * t_cal, 0),
                     num(1000 * c_cal, 0), cmd(key)]])
    lines += ["", f"Machine load (1-minute average) {load0:.1f} at the start, {load1:.1f} at the end, on "
              f"{os.cpu_count()} cores shared with other work: wall time includes waiting for a core, CPU time does "
              f"not. Suggested: {s.pose.label}, predicted {s.figure_after:.3f} px from {s.figure_now:.3f} px. Target: "
              f"under 200 ms per kept view — wall {met(wall < 0.2)}, CPU {met(cpu < 0.2)}."]
    return lines + [""]


HONESTY_TRIALS = 100  # fresh noise on one fixed set of views
HONESTY_SESSIONS = 60  # guided sessions, seeds 0..59 (the first five are 7c's)
HONESTY_SESSIONS_FISHEYE = 30  # a fisheye's guided sessions


def _cells(size: ImageSize) -> np.ndarray:
    x, y = cell_centres(size, DEFAULT_CELLS)
    gx, gy = np.meshgrid(x, y)
    return np.column_stack([gx.ravel(), gy.ravel()])


def _normalised(calib, truth, true_poses, rng: np.random.Generator) -> dict:
    """One calibration's actual error against its own covariance: the parameter error's chi-square, each cell's
    2-D error's chi-square (and the model variance of their mean), the worst over the cells against the
    covariance's draws, and the issue's ratio."""
    cam = calib.camera
    q = _cells(truth.image_size)
    e = actual_projection_vectors(calib, truth, true_poses, q)
    C = cam.covariance.matrix
    motion = board_frame_motion(calib, true_poses)
    b = np.concatenate([[cam.fx - truth.fx, cam.fy - truth.fy, cam.cx - truth.cx, cam.cy - truth.cy],
                        cam.dist - truth.dist, motion.rvec.reshape(3), motion.t])
    free = np.diag(C) > 0
    Cf = C[np.ix_(free, free)]
    J, ok = projection_jacobian(cam, q)
    ok &= np.all(np.isfinite(e), axis=1)
    S = projection_covariance(cam, q[ok])
    S_inv = np.linalg.inv(S)
    Jf = J[ok][:, :, free]
    A = np.einsum("nji,njk,nkl->il", Jf, S_inv, Jf) / ok.sum()
    AC = A @ Cf
    err = np.linalg.norm(e[ok], axis=1)
    draws = predicted_worst_draws(cam, q[ok], rng=rng)
    worst = float(err.max())
    return {"k": int(free.sum()), "chi_par": float(b[free] @ np.linalg.solve(Cf, b[free])),
            "d2": np.einsum("ni,nij,nj->n", e[ok], S_inv, e[ok]), "var_d2": 2.0 * float(np.trace(AC @ AC)),
            "pct": float(np.mean(draws < worst)), "pct_small": float(np.mean(draws / 1.5 < worst)),
            "pct_large": float(np.mean(draws * 1.5 < worst)), "stated": worst / float(worst_direction(S).max()),
            "honest": worst / float(np.median(draws)), "median_over_sigma": float(np.median(draws)) /
            float(worst_direction(S).max()), "noise": cam.covariance.noise_px}


def _fixed_views(truth, board, poses, lens, trials: int) -> list[dict]:
    out = []
    for trial in range(trials):
        rng = np.random.default_rng([trial, 21])
        dets = []
        for k, pose in enumerate(poses):
            ids, px = board_corners_px(truth, board, pose)
            dets.append(Detection(name=f"v{k:03d}", status=DetectionStatus.FOUND, image_size=truth.image_size,
                                  ids=ids, corners_px=px + rng.normal(0.0, 0.1, px.shape)))
        model, terms = truth_lens(lens)  # the truth's model and terms
        calib = calibrate_camera(dets, board, options=CalibrationOptions(model=model, fisheye_terms=terms,
                                                                         holdout_folds=2))
        if calib.camera.covariance is None:
            continue
        used = [poses[int(v.name[1:])] for v in calib.used_views]
        out.append(_normalised(calib, truth, used, rng))
    return out


def _honesty_row(label: str, what: str, runs: list[dict], cmd_text: str) -> list[str]:
    n = len(runs)
    k = runs[0]["k"]
    chi = np.array([r["chi_par"] for r in runs])
    d2 = np.concatenate([r["d2"] for r in runs])
    d2_mean = float(np.mean([np.mean(r["d2"]) for r in runs]))
    d2_sd = math.sqrt(sum(r["var_d2"] for r in runs)) / n
    pct = np.array([r["pct"] for r in runs])
    stated = np.array([r["stated"] for r in runs])
    honest = np.array([r["honest"] for r in runs])
    noise = np.array([r["noise"] for r in runs])
    chi_p = stats.kstest(chi, "chi2", args=(k,)).pvalue
    return [label, what, str(n), f"{np.mean(noise):.4f}", f"{np.mean(chi) / k:.3f} (k {k}; p {chi_p:.2f})",
            f"{d2_mean:.2f} ± {d2_sd:.2f}", f"{100 * np.mean(d2 > 5.991):.1f}",
            f"{np.mean(pct):.2f} (p {stats.kstest(pct, 'uniform').pvalue:.2f})",
            f"{np.median([r['median_over_sigma'] for r in runs]):.2f}", f"{np.median(honest):.2f}",
            f"{np.median(stated):.2f}", f"{100 * np.mean(stated <= 1.5):.0f}",
            f"{np.mean([r['pct_small'] for r in runs]):.2f} / {np.mean([r['pct_large'] for r in runs]):.2f}", cmd_text]


def section_honesty(ctx, key: str, *, cmd, num, table, met) -> list[str]:
    """Is the projection uncertainty honest? Fixed views under fresh noise, and whole guided sessions."""
    lines = ["### 7f. Is the predicted uncertainty honest? Normalised errors against their reference distributions",
             ""]
    truths = _truths(ctx)
    if not truths:
        return lines + skipped("opencv_stereo_sample", ctx.data / "opencv_stereo_sample")
    target = Target.parse("0.3px@95%")
    rows = []
    t0 = time.perf_counter()
    for label, truth, board in truths:
        fisheye = truth.model is LensModel.FISHEYE
        if fisheye:  # fixed views of the whole board in view (guided sessions' poses reach the rim)
            poses = random_board_poses(truth, board, 20, rng=np.random.default_rng(1))
            what = "20 fixed views (`random_board_poses`, rng 1, the whole board in view)"
        else:
            r = simulate_capture(truth, board, options=SimulationOptions(guide=True, seed=1, target=target))
            poses = list(r.true_poses)
            what = f"{len(poses)} fixed views: guided session seed 1's kept poses (7c's 1.68x)"
        runs = _fixed_views(truth, board, poses, truth, HONESTY_TRIALS)
        rows.append(_honesty_row(label, what, runs, cmd(key)))
        n_sessions = HONESTY_SESSIONS_FISHEYE if fisheye else HONESTY_SESSIONS
        sessions = []
        for seed in range(n_sessions):
            r = simulate_capture(truth, board, options=SimulationOptions(guide=True, seed=seed, target=target))
            calib = r.calibration
            if calib is None or calib.camera.covariance is None:
                continue
            true_of = dict(zip((v.name for v in calib.views), r.true_poses))  # the views in the order kept
            sessions.append(_normalised(calib, truth, [true_of[v.name] for v in calib.used_views],
                                        np.random.default_rng([seed, 21])))
        rows.append(_honesty_row(label, f"{len(sessions)} guided sessions (seeds 0-{n_sessions - 1}, "
                                 "views chosen and stopped on the running estimate)", sessions, cmd(key)))
    dt = time.perf_counter() - t0
    lines += table(["truth", "views", "calibrations", "noise estimate px (truth 0.1)",
                    "parameter chi² ÷ k (KS p vs chi²_k)", "cells' mean d² (chi²₂: 2) ± model sd",
                    "cells with d² > 5.99 % (chi²₂: 5)", "actual worst's percentile: mean (uniform: 0.50; KS p)",
                    "predicted median worst ÷ largest σ", "actual worst ÷ predicted median worst (median)",
                    "actual worst ÷ largest σ (median; the issue's ratio)", "within 1.5x of largest σ %",
                    "mean percentile were σ 1.5x too small / too large", "command"], rows)
    lines += ["", f"Each calibration is `calibrate_camera` (the noise estimated from its residuals, "
              "`sqrt(SSR / (2N − parameters))`; holdout_folds=2, which the covariance does not depend on) on the "
              "true corners plus N(0, 0.1²) px per coordinate, at the 16x12 cells of the camera file's map, at "
              "infinity; the actual error is the true ray carried into the calibration's camera frame by the motion "
              "its board poses imply against the true ones (`board_frame_motion`, the frame the covariance is "
              "defined in), projected through the calibration, less the pixel. d² = eᵀ Σ⁻¹ e with Σ the cell's 2x2 "
              "covariance (`projection_covariance`), chi-square with 2 degrees of freedom for an honest Σ; the "
              "parameter error (intrinsics less the truth's, and the frame's motion) under the full covariance is "
              "chi-square with k (the free parameters). One calibration's cells are correlated (a few parameter "
              "directions carry the error everywhere at once), so the mean d² scatters by the model sd shown "
              "(`2 tr((A C)²)`, A the cells' mean JᵀΣ⁻¹J). The percentile is the share of 200 draws of the worst "
              "error over the cells (`capture_sim.predicted_worst_draws`) below the actual worst. A covariance off "
              "by 1.5x in σ would put the chi² ratios and the mean d² at 2.25x or 0.44x their values, and the mean "
              "percentile where the last column puts it (the same actual errors against draws scaled by 1/1.5 or "
              "1.5). "
              f"Whole section: {dt:.0f} s."]
    return lines + [""]
