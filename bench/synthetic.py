"""Calibration on synthetic truth: projected corners over seeds, and rendered images end to end.
"""

from __future__ import annotations

import numpy as np

import tutorial
from common import Context, cmd, epipolar_objs_imgs, met, num, table
from epipolar import synth
from epipolar.calibration.mono import calibrate_camera
from epipolar.core.camera import LensModel
from epipolar.detection.detect import detect_images
from epipolar.detection.types import Detection, DetectionStatus
from epipolar.targets.board import parse_board

PARAMS = ("fx", "fy", "cx", "cy")



def _k4(K: np.ndarray) -> np.ndarray:
    return np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2]])



def section_synth_projected(ctx: Context, key: str, *, n_seeds: int = 20, n_views: int = 20,
                            noise_px: float = 0.2) -> list[str]:
    out = [f"### 3a. Are the reported std honest? {n_seeds} seeds, {n_views} projected views, {noise_px} px noise", ""]
    camera = synth.demo_camera(LensModel.STANDARD)
    board = parse_board("chessboard:9x6:25mm")
    truth = _k4(camera.K)
    z_epi, z_cv, e_epi, e_cv, methods = [], [], [], [], set()
    for seed in range(n_seeds):
        rng = np.random.default_rng(seed)
        poses = synth.random_board_poses(camera, board, n_views, rng=rng)
        dets = []
        for k, pose in enumerate(poses):
            ids, px = synth.board_corners_px(camera, board, pose)
            dets.append(Detection(name=f"view_{k:03d}", status=DetectionStatus.FOUND, reason=None, image_size=camera.image_size,
                                  corners_px=px + rng.normal(0.0, noise_px, px.shape), ids=ids, detector="synthetic"))
        cal = calibrate_camera(dets, board)
        methods.add(cal.std_method)
        est = _k4(cal.camera.K)
        std = _k4(cal.K_std)
        z_epi.append((est - truth) / std)
        e_epi.append(est - truth)
        objs, imgs = epipolar_objs_imgs(dets, board)
        K, _, std_cv, _ = tutorial.calibrate_pinhole_extended(objs, imgs, camera.image_size.cv)
        z_cv.append((_k4(K) - truth) / std_cv[:4])
        e_cv.append(_k4(K) - truth)
    z_epi, z_cv = np.array(z_epi), np.array(z_cv)
    e_epi, e_cv = np.array(e_epi), np.array(e_cv)
    rms_z = np.sqrt(np.mean(z_epi**2, axis=0))
    rms_zcv = np.sqrt(np.mean(z_cv**2, axis=0))
    rows = []
    for j, p in enumerate(PARAMS):
        ok = 0.7 <= rms_z[j] <= 1.5
        rows.append([p, f"{truth[j]:.2f}", num(float(np.sqrt(np.mean(e_epi[:, j] ** 2))), 2),
                     num(float(np.sqrt(np.mean((e_epi[:, j] / z_epi[:, j]) ** 2))), 2), f"**{rms_z[j]:.2f}**",
                     num(float(np.sqrt(np.mean(e_cv[:, j] ** 2))), 2),
                     num(float(np.sqrt(np.mean((e_cv[:, j] / z_cv[:, j]) ** 2))), 2), f"{rms_zcv[j]:.2f}",
                     "0.7–1.5", met(ok), cmd(key)])
    header = ["parameter", "truth px", "epipolar RMS error px", "epipolar RMS std px", "epipolar RMS z",
              "OpenCV RMS error px", "OpenCV RMS std px", "OpenCV RMS z", "target (epipolar z)", "met?", "command"]
    out += table(header, rows) + [""]
    out.append(
        f"z = (estimate − truth) / reported std, RMS over {n_seeds} seeds; camera `synth.demo_camera('standard')` "
        f"(1280x960), chessboard 9x6, poses `synth.random_board_poses`, projected truth + {noise_px} px Gaussian "
        f"noise. epipolar: `calibrate_camera` (std: {', '.join(sorted(methods))}). OpenCV: `calibrateCameraExtended` "
        "on the same points (its stdDeviationsIntrinsics).")
    out.append("")
    out.append(
        f"What this shows: an honest std gives RMS z ≈ 1. epipolar's RMS z is "
        f"{', '.join(f'{p} {rms_z[j]:.2f}' for j, p in enumerate(PARAMS))}; OpenCV's own std gives "
        f"{', '.join(f'{p} {rms_zcv[j]:.2f}' for j, p in enumerate(PARAMS))} on the same data.")
    return out + [""]



def _nearest_error(found: np.ndarray, truth: np.ndarray) -> np.ndarray:
    return np.linalg.norm(found[:, None, :] - truth[None, :, :], axis=2).min(axis=1)



def section_synth_rendered(ctx: Context, key: str, *, n_views: int = 20, noise_grey: float = 1.0) -> list[str]:
    out = [f"### 3b. One rendered set end to end: {n_views} views 1280x960, noise {noise_grey} grey level", ""]
    camera = synth.demo_camera(LensModel.STANDARD)
    board = parse_board("chessboard:9x6:25mm")
    folder = ctx.tmp / "rendered"
    sset = synth.render_calibration_set(camera, board, folder, n_views=n_views, seed=0,
                                        options=synth.RenderOptions(noise_sigma=noise_grey))
    paths = [str(p) for p in sset.image_paths]
    truth_px = {str(folder / v.name): v.corners_px for v in sset.views}
    truth = _k4(camera.K)
    # epipolar
    dets = detect_images(paths, board)
    cal = calibrate_camera(dets, board)
    est, std = _k4(cal.camera.K), _k4(cal.K_std)
    err_epi = np.concatenate([_nearest_error(d.corners_px, truth_px[d.name]) for d in dets if d.found])
    # tutorial
    tut = tutorial.detect_chessboards(paths, board.pattern_size)
    imgs = tut.refined(11)
    objp = tutorial.chessboard_points(board.cols, board.rows, board.pitch_m)
    K, dist_cv, std_cv, rms_cv = tutorial.calibrate_pinhole_extended([objp] * len(imgs), imgs, tut.size)
    found_names = [n for n, r in zip(tut.names, tut.raw) if r is not None]
    err_tut = np.concatenate([_nearest_error(p.reshape(-1, 2), truth_px[n]) for n, p in zip(found_names, imgs)])
    est_cv, std_cv4 = _k4(K), std_cv[:4]
    rows = []
    for j, p in enumerate(PARAMS):
        rows.append([p, f"{truth[j]:.2f}", f"{est[j]:.2f} ± {std[j]:.2f}", f"{est[j] - truth[j]:+.2f}",
                     f"{(est[j] - truth[j]) / std[j]:+.2f}", f"{est_cv[j]:.2f} ± {std_cv4[j]:.2f}",
                     f"{est_cv[j] - truth[j]:+.2f}", f"{(est_cv[j] - truth[j]) / std_cv4[j]:+.2f}", cmd(key)])
    for j, name in enumerate(("k1", "k2")):
        t = camera.dist[j]
        rows.append([name, f"{t:.4f}", f"{cal.camera.dist[j]:.4f} ± {cal.dist_std[j]:.4f}",
                     f"{cal.camera.dist[j] - t:+.4f}", f"{(cal.camera.dist[j] - t) / cal.dist_std[j]:+.2f}",
                     f"{dist_cv[j]:.4f} ± {std_cv[4 + j]:.4f}", f"{dist_cv[j] - t:+.4f}",
                     f"{(dist_cv[j] - t) / std_cv[4 + j]:+.2f}", cmd(key)])
    header = ["parameter", "truth", "epipolar est ± std", "error", "error / std", "tutorial est ± std (OpenCV)",
              "error", "error / std", "command"]
    out += table(header, rows) + [""]
    summary = [
        ["**epipolar** detect_images + calibrate_camera", f"{cal.n_used}/{n_views}", num(cal.rms_px),
         num(float(np.sqrt(np.mean(err_epi**2)))), num(float(err_epi.max())),
         f"{cal.verdict} ({', '.join(r.code for r in cal.reasons)})", cmd(key)],
        ["tutorial: findChessboardCorners + cornerSubPix (11,11) + calibrateCameraExtended", f"{tut.n_found}/{n_views}",
         num(rms_cv), num(float(np.sqrt(np.mean(err_tut**2)))), num(float(err_tut.max())), "–", cmd(key)],
    ]
    out += table(["pipeline", "boards", "fit RMS px", "corner error vs truth RMS px", "max px", "verdict", "command"],
                 summary) + [""]
    worst_z = max(abs((est[j] - truth[j]) / std[j]) for j in range(4))
    out.append(
        "Rendered by `synth.render_calibration_set(demo_camera('standard'), chessboard 9x6, "
        f"n_views={n_views}, seed=0, "
        f"RenderOptions(noise_sigma={noise_grey}))`. What this shows: end to end on rendered pixels, epipolar's "
        f"corners are {num(float(np.sqrt(np.mean(err_epi**2))))} px RMS from the truth (tutorial "
        f"{num(float(np.sqrt(np.mean(err_tut**2))))} px), and its fx, fy, cx, cy errors are within "
        f"{worst_z:.1f} reported std of the truth.")
    return out + [""]
