"""Camera arrays and 3-D calibration objects against known truth: the synthetic ring and bar (joint solve,
chained pairwise stereo, OpenCV's calibrateMultiview), the pyCamSet three-camera set, the OpenCV sample as an
array of two, and the marker cube (DLT alone, then refined).
"""

from __future__ import annotations

import math
import time

import numpy as np

from common import Context, cmd, met, skipped, table
from epipolar.calibration.array import calibrate_array
from epipolar.calibration.array_types import ArrayOptions, ArraySolver
from epipolar.calibration.dlt import calibrate_object, decompose_projection, dlt_projection
from epipolar.calibration.stereo import calibrate_stereo
from epipolar.core.camera import CameraModel, ImageSize, LensModel
from epipolar.core.errors import EpipolarError
from epipolar.core.geometry import Pose
from epipolar.detection.detect import detect_images
from epipolar.detection.points3d import detect_points3d_images
from epipolar.sources.arrays import match_array_files
from epipolar.synth.array_sets import array_detections, bar_array, render_array_set, ring_array
from epipolar.synth.cameras import demo_camera
from epipolar.synth.cube import MarkerCube, cube_detections, render_cube_set
from epipolar.targets.board import parse_board

RING_BOARD = "chessboard:11x8:30mm"
RING_SIZE = ImageSize(1280, 960)
RING_FRAMES = 96
#: Corner noise of the synthetic ring: what the renderer and the detector give on this world
#: (measured by `array.synth`'s rendered bar row and by `detect.accuracy`: 0.04 px per axis at 1280x960).
RING_NOISE_PX = 0.05


def _err(est: Pose, truth: Pose) -> tuple[float, float]:
    """Translation error (m) and rotation error (deg) of a pose."""
    return float(np.linalg.norm(est.t - truth.t)), math.degrees(Pose(est.R @ truth.R.T, np.zeros(3)).angle)


def _rms(values) -> float:
    v = np.asarray(values, dtype=np.float64)
    return float(np.sqrt(np.mean(v**2))) if v.size else math.nan


def _chained(dets, names, links, board) -> dict[str, Pose]:
    """``cam_from_c1`` of every camera by pairwise calibrate_stereo, chained along ``links`` [(a, b), ...]."""
    out = {names[0]: Pose.identity()}
    for a, b in links:
        st = calibrate_stereo(dets[a], dets[b], board)
        out[b] = st.rig.right_from_left @ out[a]
    return out


def _world_rows(ctx: Context, key: str, label: str, cams, links, n_seeds: int, n_frames: int, noise: float,
                board) -> tuple[list[list[str]], dict]:
    rec = {k: [] for k in ("t", "r", "t_std", "r_std", "ratio", "t_ch", "r_ch", "t_cv", "r_cv",
                           "time", "time_cv", "time_ch", "rms")}
    for seed in range(n_seeds):
        world = render_array_set(cams, board, None, n_frames=n_frames, seed=seed)
        dets = array_detections(world, noise_px=noise, rng=np.random.default_rng([seed, 12]))
        t0 = time.perf_counter()
        cal = calibrate_array(dets, board)
        rec["time"].append(time.perf_counter() - t0)
        rec["rms"].append(cal.rms_px)
        for c in cal.cameras[1:]:
            et, er = _err(c.cam_from_ref, world.cam_from_ref(c.name))
            rec["t"].append(et)
            rec["r"].append(er)
            rec["t_std"].append(c.translation_std_m)
            rec["r_std"].append(c.rotation_std_deg)
            rec["ratio"] += [et / c.translation_std_m, er / c.rotation_std_deg]
        try:
            t0 = time.perf_counter()
            cv = calibrate_array(dets, board, options=ArrayOptions(solver=ArraySolver.OPENCV, jackknife_groups=0))
            rec["time_cv"].append(time.perf_counter() - t0)
            for c in cv.cameras[1:]:
                et, er = _err(c.cam_from_ref, world.cam_from_ref(c.name))
                rec["t_cv"].append(et)
                rec["r_cv"].append(er)
        except EpipolarError:
            pass
        t0 = time.perf_counter()
        chained = _chained(dets, world.names, links, board)
        rec["time_ch"].append(time.perf_counter() - t0)
        for n in world.names[1:]:
            et, er = _err(chained[n], world.cam_from_ref(n))
            rec["t_ch"].append(et)
            rec["r_ch"].append(er)
    t_rms, r_rms = _rms(rec["t"]), _rms(rec["r"])
    t_max, r_max = max(rec["t"]), max(rec["r"])
    ratio = _rms(rec["ratio"])
    rows = [
        [f"{label}: joint (least-squares)", f"{1000 * t_rms:.3f} / {1000 * t_max:.3f}", f"{r_rms:.4f} / {r_max:.4f}",
         f"{1000 * _rms(rec['t_std']):.3f} mm, {_rms(rec['r_std']):.4f}°", f"**{ratio:.2f}**",
         f"{np.median(rec['time']):.1f}",
         "≤ 0.5 mm, ≤ 0.02°; ratio 0.5–2",
         f"RMS {met(t_rms <= 5e-4 and r_rms <= 0.02)}, max {met(t_max <= 5e-4 and r_max <= 0.02)}; ratio "
         f"{met(0.5 <= ratio <= 2)}", cmd(key)],
        [f"{label}: chained pairwise calibrate-stereo", f"{1000 * _rms(rec['t_ch']):.3f} / {1000 * max(rec['t_ch']):.3f}",
         f"{_rms(rec['r_ch']):.4f} / {max(rec['r_ch']):.4f}", "–",
         f"chained ÷ joint RMS error: **{_rms(rec['t_ch']) / t_rms:.2f}×** (t), **{_rms(rec['r_ch']) / r_rms:.2f}×** (R)",
         f"{np.median(rec['time_ch']):.1f}", "joint at least as accurate",
         met(_rms(rec["t_ch"]) >= t_rms and _rms(rec["r_ch"]) >= r_rms), cmd(key)],
    ]
    if rec["t_cv"]:
        rows.append([f"{label}: OpenCV calibrateMultiview", f"{1000 * _rms(rec['t_cv']):.3f} / "
                     f"{1000 * max(rec['t_cv']):.3f}", f"{_rms(rec['r_cv']):.4f} / {max(rec['r_cv']):.4f}", "–",
                     f"OpenCV ÷ joint RMS error: {_rms(rec['t_cv']) / t_rms:.2f}× (t), {_rms(rec['r_cv']) / r_rms:.2f}× (R)",
                     f"{np.median(rec['time_cv']):.1f}", "compare", "–", cmd(key)])
    return rows, rec


def section_array_synth(ctx: Context, key: str, *, n_seeds: int = 10) -> list[str]:
    board = parse_board(RING_BOARD)
    out = [f"### 9a. Synthetic arrays, known truth: a ring of 4 cameras ({RING_SIZE}, neighbours 90° apart, opposite "
           f"cameras never share a view) and a bar of 3; {RING_FRAMES} frames of `{RING_BOARD}`, projected corners "
           f"with {RING_NOISE_PX} px noise, {n_seeds} seeds", "",
           "Errors are over every pose `c<k>_from_c1` of every seed (RMS / max); the std is sqrt(trace) of the reported "
           "covariance; error ÷ std is the RMS of (error ÷ std) over poses, translation and rotation together "
           "(1 for an honest std). Chained: `calibrate_stereo` per neighbouring pair, composed from c1.", ""]
    header = ["solve", "translation error RMS / max mm", "rotation error RMS / max deg", "reported std RMS",
              "error ÷ std / ratio", "time per array s", "target", "met?", "command"]
    rows, _ = _world_rows(ctx, key, "ring", ring_array(image_size=RING_SIZE, radius_m=0.6),
                          [("c1", "c2"), ("c2", "c3"), ("c1", "c4")], n_seeds, RING_FRAMES, RING_NOISE_PX, board)
    rows_bar, _ = _world_rows(ctx, key, "bar", bar_array(image_size=RING_SIZE), [("c1", "c2"), ("c2", "c3")],
                              3, 32, RING_NOISE_PX, board)
    out += table(header, rows + rows_bar) + [""]
    out += _rendered_bar(key)
    return out


def _rendered_bar(key: str) -> list[str]:
    """One rendered bar of 3 cameras at 640x480: render, detect, calibrate; the corner error it gives."""
    import tempfile

    board = parse_board("chessboard:9x6:30mm")
    with tempfile.TemporaryDirectory() as tmp:
        world = render_array_set(bar_array(image_size=ImageSize(640, 480)), board, tmp, n_frames=20, seed=1)
        dets = {n: detect_images([str(p) for p in world.image_paths(n)], board, workers=1) for n in world.names}
    errs = []
    for n in world.names:
        for f, d in zip(world.frames, dets[n]):
            if d.found and len(f.ids[n]):
                pos = {int(i): k for k, i in enumerate(f.ids[n])}
                errs.append(d.corners_px - f.corners_px[n][[pos[int(i)] for i in d.ids]])
    e = np.concatenate(errs)
    cal = calibrate_array(dets, board)
    rows = []
    for c in cal.cameras[1:]:
        et, er = _err(c.cam_from_ref, world.cam_from_ref(c.name))
        rows.append([f"rendered bar, {c.name}_from_c1", f"{1000 * et:.3f}", f"{er:.4f}",
                     f"{1000 * c.translation_std_m:.3f} mm, {c.rotation_std_deg:.4f}°",
                     f"{et / c.translation_std_m:.2f} / {er / c.rotation_std_deg:.2f}", f"{cal.rms_px:.3f}",
                     str(cal.verdict), cmd(key)])
    return [f"Rendered bar (render → detect → joint solve, 640x480, 20 frames): detected corners are "
            f"{_rms(e[:, 0]):.3f} / {_rms(e[:, 1]):.3f} px (x / y RMS) from the truth.", ""] + table(
        ["pose", "translation error mm", "rotation error deg", "reported std", "error ÷ std (t / R)", "joint RMS px",
         "verdict", "command"], rows) + [""]


def section_array_pycamset(ctx: Context, key: str) -> list[str]:
    folder = ctx.data / "charuco_multicam_pycamset"
    out = ["### 9b. pyCamSet: 3 cameras, ChArUco 20x20 squares of 4 mm (3.2 mm markers, DICT_4X4_1000), partial boards", ""]
    if not folder.is_dir():
        return out + skipped("charuco_multicam_pycamset", folder)
    board = parse_board("charuco:20x20:4mm:3.2mm:DICT_4X4_1000")
    frames = match_array_files({f"c{k}": str(folder / str(k) / "cal*.jpg") for k in (1, 2, 3)})
    dets = {n: detect_images([str(f[n]) for f in frames], board, workers=1) for n in ("c1", "c2", "c3")}
    t0 = time.perf_counter()
    cal = calibrate_array(dets, board)
    elapsed = time.perf_counter() - t0
    plain = {}
    for n in dets:  # plain OpenCV: calibrateCamera on every view with >= 6 corners, no outlier handling
        import cv2

        use = [d for d in dets[n] if d.found and len(d.ids) >= 6]
        rms, *_ = cv2.calibrateCamera([board.points_board[d.ids].astype(np.float32) for d in use],
                                      [d.corners_px.astype(np.float32) for d in use], use[0].image_size.cv, None, None)
        plain[n] = rms
    mean_euclid = float(np.mean(np.concatenate([np.linalg.norm(v.residuals_px[v.inlier], axis=1)
                                                for c in cal.cameras for v in c.calibration.views if v.used])))
    rows = [[c.name, f"{c.rms_px:.3f}", f"{c.mono_rms_px:.3f}", f"{c.rms_px / c.mono_rms_px:.2f}×", f"{plain[c.name]:.2f}",
             str(c.n_views), str(c.n_shared_views), met(c.rms_px <= 1.15 * c.mono_rms_px)] for c in cal.cameras]
    out += table(["camera", "RMS in the joint solve px", "RMS alone (epipolar) px", "joint ÷ alone",
                  "plain OpenCV alone px", "views", "shared views", "≤ 1.15×?"], rows) + [""]
    try:
        calibrate_array(dets, board, options=ArrayOptions(solver=ArraySolver.OPENCV, jackknife_groups=0))
        cv_note = "ran"
    except EpipolarError as exc:
        cv_note = f"fails: {str(exc)[:120]}"
    out += table(["figure", "value", "target", "met?", "command"], [
        ["cameras posed", f"{len(cal.cameras)} of 3", "every camera", met(len(cal.cameras) == 3), cmd(key)],
        ["joint RMS", f"{cal.rms_px:.3f} px (mean error {mean_euclid:.3f} px; pyCamSet's test: mean < 1.8 px)",
         "≤ 1.0 px", met(cal.rms_px <= 1.0), cmd(key)],
        ["verdict", f"{cal.verdict}: " + "; ".join(r.code for r in cal.reasons), "says what limits it", "–", cmd(key)],
        ["view fit ratio (a view under the shared board pose ÷ under its own, median)", f"{cal.view_fit_ratio:.2f}",
         "about 1.0 for cameras that saw one board pose", "–", cmd(key)],
        ["pair pose spread ÷ noise", ", ".join(f"{p.a}–{p.b} {p.pose_spread_ratio:.1f}" for p in cal.pairs), "about 1–3",
         "–", cmd(key)],
        ["OpenCV calibrateMultiview", cv_note, "compare", "–", cmd(key)],
        ["time of the joint solve", f"{elapsed:.0f} s (three mono calibrations, joint solve, 10-group jackknife)", "–",
         "–", cmd(key)],
    ]) + [""]
    return out


def section_array_sample(ctx: Context, key: str) -> list[str]:
    folder = ctx.data / "opencv_stereo_sample"
    out = ["### 9c. The OpenCV stereo sample as an array of two", ""]
    if not folder.is_dir():
        return out + skipped("opencv_stereo_sample", folder)
    board = parse_board("chessboard:9x6:25mm")  # square size unknown: lengths in 25 mm squares
    frames = match_array_files({"left": str(folder / "left*.jpg"), "right": str(folder / "right*.jpg")})
    dets = {n: detect_images([str(f[n]) for f in frames], board, workers=1) for n in ("left", "right")}
    cal = calibrate_array(dets, board)
    st = calibrate_stereo(dets["left"], dets["right"], board)
    p = cal.pair("left", "right")
    diff = abs(p.baseline_m - st.rig.baseline_m)
    out += table(["solve", "baseline mm", "± std mm", "RMS px", "verdict", "target", "met?", "command"], [
        ["calibrate-array (left, right)", f"{1000 * p.baseline_m:.3f}", f"{1000 * p.baseline_std_m:.3f}",
         f"{cal.rms_px:.3f}", str(cal.verdict), f"|difference| {1000 * diff:.3f} mm ≤ 0.5 mm", met(diff <= 5e-4),
         cmd(key)],
        ["calibrate-stereo", f"{1000 * st.rig.baseline_m:.3f}", f"{1000 * st.baseline_std_m:.3f}", f"{st.rms_px:.3f}",
         str(st.verdict), "", "", cmd(key)],
    ]) + [""]
    return out


def cube_camera(k1: float = -0.05) -> CameraModel:
    """The marker cube's camera: 640x480, a 44° lens with mild barrel distortion (k1 = -0.05)."""
    return CameraModel(ImageSize(640, 480), LensModel.STANDARD,
                       np.array([[800.0, 0, 322.0], [0, 799.2, 237.0], [0, 0, 1]]),
                       np.array([k1, -0.25 * k1, 3e-4, -2e-4, 0]))


def section_dlt_cube(ctx: Context, key: str, *, n_seeds: int = 10, n_views: int = 8, noise_px: float = 0.2) -> list[str]:
    out = [f"### 9d. 3-D object: a cube with 12 ArUco markers on three faces (48 points), {n_seeds} seeds", ""]
    cube = MarkerCube()
    target = cube.target()
    rows = []
    for label, camera in (("pinhole (no distortion)", cube_camera(0.0)), ("cube camera (k1 = -0.05)", cube_camera()),
                          ("k1 = -0.10", cube_camera(-0.10)),
                          ("demo camera (k1 = -0.28, 640x480)", demo_camera(image_size=ImageSize(640, 480)))):
        dlt, err, std, ratio = [], [], [], []
        for seed in range(n_seeds):
            world = render_cube_set(camera, None, n_views=n_views, seed=seed)
            for d in cube_detections(world, target):
                K, _ = decompose_projection(dlt_projection(target.points_m[d.ids], d.corners_px))
                dlt.append(K[0, 0] / camera.fx - 1)
            cal = calibrate_object(cube_detections(world, target, noise_px=noise_px,
                                                   rng=np.random.default_rng([seed, 13])), target)
            e = cal.camera.fx / camera.fx - 1
            s = cal.K_std[0, 0] / camera.fx
            err.append(e)
            std.append(s)
            ratio.append(e / s)
        dmax, emax = max(abs(v) for v in dlt), max(abs(v) for v in err)
        covered = np.mean(np.abs(ratio) <= 2)
        rows.append([label, f"{100 * _rms(dlt):.2f} / {100 * dmax:.2f} % ({len(dlt)} views)",
                     f"{100 * _rms(err):.3f} / {100 * emax:.3f} %",
                     f"{100 * _rms(std):.3f} %", f"{_rms(ratio):.2f} ({100 * covered:.0f} % within 2 std)",
                     "DLT ≤ 1 %; fx ≤ 0.3 %, std covers", f"DLT {met(dmax <= 0.01)}, fx {met(emax <= 0.003)}, std "
                     f"{met(0.5 <= _rms(ratio) <= 2)}", cmd(key)])
    out += table(["camera", "DLT alone, one noise-free view: fx error RMS / max", f"refined ({n_views} views, {noise_px} px): fx "
                  "error RMS / max", "reported fx std RMS", "error ÷ std RMS", "target", "met?", "command"], rows)
    out += [""]
    pts = np.column_stack([np.random.default_rng(0).uniform(0, 0.1, (20, 2)), np.zeros(20)])
    try:
        dlt_projection(pts, cube_camera().project_from(pts, Pose(np.eye(3), [0, 0, 0.5])))
        refused = "**accepted**"
    except EpipolarError as exc:
        refused = f"refused: “{str(exc)[:140]}…”"
    out += [f"Coplanar input (20 points on z = 0): {refused}", ""]
    out += _rendered_cube(key)
    return out


def _rendered_cube(key: str) -> list[str]:
    import tempfile

    camera = cube_camera()
    with tempfile.TemporaryDirectory() as tmp:
        world = render_cube_set(camera, tmp, n_views=6, seed=3)
        target = MarkerCube().target(str(world.points3d_path))
        dets = detect_points3d_images(world.image_paths, target)
    cal = calibrate_object(dets, target)
    e = cal.camera.fx / camera.fx - 1
    return [f"Rendered cube (render → ArUco corners → DLT → LM, 6 views): fx error {100 * e:+.3f} % with std "
            f"{100 * cal.K_std[0, 0] / camera.fx:.3f} %, RMS {cal.rms_px:.3f} px (the marker corners' own error), "
            f"verdict {cal.verdict}. {cmd(key)}", ""]


__all__ = ["cube_camera", "section_array_pycamset", "section_array_sample", "section_array_synth", "section_dlt_cube"]
