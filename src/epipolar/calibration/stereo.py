"""Stereo calibration: each camera alone, then the rig (``stereoCalibrate`` for pinhole
models, a joint LM for fisheye), pairs that disagree dropped and the solve repeated, then
the quality figures, the rectification and the jackknife of the rig's uncertainty.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from epipolar.calibration.grading import grade_calibration
from epipolar.calibration.model_choice import calibrate_auto
from epipolar.calibration.mono import calibrate_camera
from epipolar.calibration.stereo_bundle import StereoSolve
from epipolar.calibration.stereo_pairs import (
    StereoPairs,
    collect_pairs,
    few_pairs_message,
    pairs_image_size,
    subset_pairs,
)
from epipolar.calibration.stereo_poses import (
    median_pose,
    pose_deviation,
    pose_from_points,
    pose_mahalanobis,
    pose_residuals,
    relative_poses,
    solve_stereo,
)
from epipolar.calibration.stereo_types import (
    IntrinsicsMode,
    StereoCalibration,
    StereoOptions,
)
from epipolar.calibration.stereo_uncertainty import rig_cameras_with_covariance, with_projection_uncertainty
from epipolar.calibration.stereo_verdict import evaluate_rig, grade_options
from epipolar.calibration.types import CalibrationOptions
from epipolar.core.camera import CameraModel
from epipolar.core.errors import CalibrationError, InputError
from epipolar.core.geometry import Pose
from epipolar.detection.types import Detection
from epipolar.stereo.rectification import rectify_calibrated, rectify_points
from epipolar.stereo.rig import StereoRig
from epipolar.targets.board import Board

__all__ = ["calibrate_stereo", "triangulated_depth"]


def calibrate_stereo(
    left: Sequence[Detection],
    right: Sequence[Detection],
    board: Board,
    *,
    options: StereoOptions = StereoOptions(),
    left_camera: CameraModel | None = None,
    right_camera: CameraModel | None = None,
    progress: Callable[[str], None] | None = None,
) -> StereoCalibration:
    """Calibrate a stereo rig from board detections in image pairs, and say how far to trust it.

    Steps: a mono calibration of each camera (or the given cameras, kept fixed); the pairs
    with the board in both views, on the board points seen in both; the stereo solve
    (``cv2.stereoCalibrate`` for pinhole models; for fisheye a joint Levenberg–Marquardt
    over the same parameters, see ``_bundle``); pairs whose relative pose (from their own
    two board poses) or stereo RMS disagrees with the rest are dropped and the solve
    repeats; then the quality figures (stereo RMS, epipolar error, rectified vertical
    error, spread of the per-pair poses), the rectification, the depth-uncertainty table
    and a verdict with its reasons.

    Parameters
    ----------
    left, right : sequence of Detection
        ``left[i]`` and ``right[i]`` are the two views of pair i (found or not).
    board : Board
    options : StereoOptions
    left_camera, right_camera : CameraModel, optional
        Known cameras (both or neither): they are kept fixed and no mono calibration runs.
    progress : callable, optional
        Called with a short description of each stage.

    Returns
    -------
    StereoCalibration
        ``baseline_std_m``/``rotation_std_deg`` are the spread of the per-pair relative
        poses divided by sqrt(n) (``std_method = "pair-spread"``).

    Raises
    ------
    InputError
        Unequal numbers of left and right detections, only one camera given, cameras that
        do not match the images or each other, images of different sizes.
    CalibrationError
        Fewer than 3 pairs with the board in both views, or a solver failure.
    """
    say = progress or (lambda msg: None)
    if len(left) != len(right):
        raise InputError(f"left and right must hold the two views of each pair: got {len(left)} left and "
                         f"{len(right)} right detections")
    if (left_camera is None) != (right_camera is None):
        raise InputError("give both left_camera and right_camera, or neither (then both are calibrated here)")
    given = left_camera is not None and right_camera is not None
    mono_opts = options.mono_options
    if left_camera is not None and right_camera is not None and left_camera.model is not right_camera.model:
        raise InputError(f"the given cameras use different lens models: left {left_camera.model}, "
                         f"right {right_camera.model}")
    # pairs first, so that too few pairs is reported as such, whatever the mono solves would say
    pre, why = collect_pairs(left, right, board, None, None, None, None)
    if len(pre.index) < 3:
        raise CalibrationError(few_pairs_message(len(pre.index), len(left), why))
    size_l = pairs_image_size([left[i] for i in pre.index], "left")
    size_r = pairs_image_size([right[i] for i in pre.index], "right")
    if size_l != size_r:
        raise InputError(f"the left images are {size_l} and the right images {size_r}: a stereo pair needs two "
                         "images of the same size")
    mono_l = mono_r = None
    if left_camera is not None and right_camera is not None:
        for side, cam, size in (("left", left_camera, size_l), ("right", right_camera, size_r)):
            if cam.image_size != size:
                raise InputError(f"the {side} camera is calibrated for {cam.image_size} images, the {side} images "
                                 f"are {size}")
        cam_l, cam_r = left_camera, right_camera
        mode = IntrinsicsMode.FIXED
        pairs = pre
    else:
        solve_mono = calibrate_auto if options.choose_fisheye_terms else calibrate_camera  # each its own terms
        say("calibrating the left camera")
        mono_l = solve_mono(left, board, options=mono_opts, progress=lambda m: say(f"left: {m}"))
        say("calibrating the right camera")
        mono_r = solve_mono(right, board, options=mono_opts, progress=lambda m: say(f"right: {m}"))
        cam_l, cam_r = mono_l.camera, mono_r.camera
        if cam_l.image_size != cam_r.image_size:
            raise InputError(f"the left images are {cam_l.image_size} and the right images {cam_r.image_size}: "
                             "a stereo pair needs two images of the same size")
        mode = options.intrinsics
        pairs, why = collect_pairs(left, right, board, [v.inlier for v in mono_l.views],
                                    [v.inlier for v in mono_r.views], mono_l.views, mono_r.views)
        if len(pairs.index) < 3:
            raise CalibrationError(few_pairs_message(len(pairs.index), len(left), why))

    # --- solve, drop disagreeing pairs, solve again ---------------------------------------
    n_all = len(pairs.index)
    max_dropped = min(int(options.max_dropped_fraction * n_all), n_all - 3)
    keep = list(range(n_all))
    dropped: dict[int, str] = {}
    rel0, cov0 = relative_poses(pairs, cam_l, cam_r, with_cov=True)
    bad_pnp = [k for k in keep if rel0[k] is None]
    for k in bad_pnp:
        dropped[k] = "its board pose could not be found in one of the views (solvePnP failed)"
    keep = [k for k in keep if rel0[k] is not None]
    if len(keep) < 3:
        raise CalibrationError(few_pairs_message(len(keep), len(left),
                                                  {**why, **{pairs.index[k]: v for k, v in dropped.items()}}))
    solve: StereoSolve | None = None
    rel, cov = rel0, cov0
    for _round in range(n_all + 1):
        sub = subset_pairs(pairs, keep)
        poses0 = [pose_from_points(cam_l, o, p) for o, p in zip(sub.objs, sub.left_px)]
        say(f"stereo solve on {len(keep)} pairs")
        solve = solve_stereo(sub, cam_l, cam_r, mode, mono_opts,
                              solve.right_from_left if solve
                              else median_pose([p for k in keep if (p := rel0[k]) is not None]), poses0)
        if mode is not IntrinsicsMode.FIXED:
            rel, cov = relative_poses(pairs, solve.left, solve.right, with_cov=True)
        # each kept pair's own relative pose against the consensus, in its own noise units
        centre = median_pose([p for k in keep if (p := rel[k]) is not None])
        dev = np.array([pose_deviation(p, centre) if (p := rel[k]) is not None else (np.inf, np.inf) for k in keep])
        dist = np.array([pose_mahalanobis(rel[k], centre, cov[k]) for k in keep])
        baseline = max(float(np.linalg.norm(centre.t)), 1e-9)
        lim_dist = options.pair_outlier_factor * float(np.median(dist))
        beyond_floor = (dev[:, 0] > options.pair_rotation_floor_deg) | (
            dev[:, 1] > options.pair_translation_floor * baseline)
        pair_rms = np.array([_pair_rms(solve, sub, j) for j in range(len(keep))])
        med_rms = float(np.median(pair_rms))
        lim_rms = max(options.pair_rms_factor * med_rms, 0.5)
        pose_score = np.where(beyond_floor, dist / max(lim_dist, 1e-12), 0.0)
        score = np.maximum(pose_score, pair_rms / lim_rms)
        worst = int(np.argmax(score))
        if score[worst] <= 1.0 or len(dropped) - len(bad_pnp) >= max_dropped:
            break
        k = keep[worst]
        if pose_score[worst] > 1.0:
            dropped[k] = (f"dropped: its own relative pose is {dev[worst, 0]:.2f}° and {1000 * dev[worst, 1]:.1f} mm "
                          f"from the median of the pairs, {dist[worst] / np.median(dist):.1f} times the typical pair's "
                          f"deviation for its corner noise (limit {options.pair_outlier_factor:g}); the board may have "
                          "moved between the two exposures, or the cameras are not synchronised")
        else:
            dropped[k] = (f"dropped: its stereo RMS {pair_rms[worst]:.2f} px is {pair_rms[worst] / med_rms:.1f}x the "
                          f"median pair ({med_rms:.2f} px); the board may have moved between the two exposures")
        keep.pop(worst)
    assert solve is not None  # the loop runs at least once
    say("estimating each camera's projection uncertainty")
    rig = StereoRig(*rig_cameras_with_covariance(solve, subset_pairs(pairs, keep), cam_l, cam_r, mode, mono_l, mono_r),
                    solve.right_from_left)
    say("checking the rig")
    calib = evaluate_rig(rig, pairs, keep, solve.left_from_board, dropped, why, left, right, options,
                      mono_l, mono_r, mode, given=given)
    say("estimating the rig's uncertainty")
    calib = with_projection_uncertainty(_jackknife(calib, pairs, keep, cam_l, cam_r, mode, mono_opts, solve, options))
    say("grading the rig and each camera alone")
    return grade_calibration(calib, grade_options(options))


def _jackknife(calib: StereoCalibration, pairs: StereoPairs, keep: list[int], cam_l: CameraModel, cam_r: CameraModel,
               mode: IntrinsicsMode, mono_opts: CalibrationOptions, solve: StereoSolve, options: StereoOptions,
               *, max_groups: int = 10) -> StereoCalibration:
    """Baseline, rotation and depth uncertainty from re-solving without groups of pairs.

    The per-pair pose scatter overstates the uncertainty of the joint solve (each pair's own
    pose is much noisier than the rig fitted to all of them: 9x on synthetic rigs). Here the
    rig is re-solved k times, each time without one group of pairs, and the delete-a-group
    jackknife variance ``(k-1)/k · Σ(θ_g - θ̄)²`` is taken for the baseline, the rotation,
    and the depth of a point on the left optical axis at each range of the table, seen by
    the main rig and triangulated by each re-solved one. That last figure carries the
    calibration's whole effect on depth (focal length, baseline and the convergence angle,
    which shifts every disparity), not just the first two.
    """
    import dataclasses

    n = len(keep)
    k = min(n, max_groups)
    if n < 4:
        return calib
    ranges = np.asarray(options.ranges_m, dtype=np.float64)
    points = np.column_stack([np.zeros_like(ranges), np.zeros_like(ranges), ranges])
    rig = calib.rig
    left_px = rig.left.project(points)
    right_px = rig.right.project_from(points, rig.right_from_left)
    baselines, rvecs, depths = [], [], []
    for g in range(k):
        rest = [keep[i] for i in range(n) if i % k != g]
        sub = subset_pairs(pairs, rest)
        poses0 = [pose_from_points(cam_l, o, p) for o, p in zip(sub.objs, sub.left_px)]
        if any(p is None for p in poses0):
            continue
        try:
            fold = solve_stereo(sub, cam_l, cam_r, mode, mono_opts, solve.right_from_left, poses0)
            fold_rig = StereoRig(fold.left, fold.right, fold.right_from_left)
            depths.append(triangulated_depth(fold_rig, left_px, right_px, options.alpha))
        except (CalibrationError, InputError, np.linalg.LinAlgError):
            continue
        baselines.append(fold_rig.baseline_m)
        rvecs.append(Pose(fold.right_from_left.R @ rig.right_from_left.R.T, np.zeros(3)).rvec)
    if len(baselines) < 3:
        return calib
    m = len(baselines)
    c = (m - 1) / m

    def spread(values: np.ndarray) -> np.ndarray:
        return np.sqrt(c * np.sum((values - values.mean(axis=0)) ** 2, axis=0))

    b_std = float(spread(np.array(baselines)))
    r_std = math.degrees(math.sqrt(float(np.sum(spread(np.array(rvecs)) ** 2))))
    z_std = spread(np.array(depths))
    if mode is IntrinsicsMode.FIXED:  # the folds do not see the focal length's own uncertainty
        rel_f = [float(mc.K_std[0, 0]) / mc.camera.fx for mc in (calib.left_calibration, calib.right_calibration)
                 if mc is not None]
        f_rel = math.sqrt(float(np.mean(np.square(rel_f)))) if rel_f else 0.0
        z_std = np.hypot(z_std, ranges * f_rel)
    rows = tuple(dataclasses.replace(row, sigma_calibration_m=float(zs), sigma_m=math.hypot(row.sigma_disparity_m, zs))
                 for row, zs in zip(calib.depth_uncertainty, z_std))
    return dataclasses.replace(calib, baseline_std_m=b_std, rotation_std_deg=r_std, depth_uncertainty=rows,
                               std_method="jackknife")


def triangulated_depth(rig: StereoRig, left_px: np.ndarray, right_px: np.ndarray, alpha: float) -> np.ndarray:
    """Depth (metres, left camera z) of matched raw pixels through ``rig``'s own rectification and Q."""
    rect = rectify_calibrated(rig, alpha=alpha)
    a = rectify_points(rig.left, rect.R1, rect.P1, left_px)
    b = rectify_points(rig.right, rect.R2, rect.P2, right_px)
    k = 1 if rect.vertical else 0
    d = a[:, k] - b[:, k]
    h = np.column_stack([a[:, 0], a[:, 1], d, np.ones(len(d))]) @ rect.Q.T
    pts_rect = h[:, :3] / h[:, 3:4]
    return (pts_rect @ rect.R1)[:, 2]  # back to the left camera frame: R1 is rect_left_from_left


def _pair_rms(solve: StereoSolve, sub: StereoPairs, j: int) -> float:
    pose = solve.left_from_board[j]
    rl = pose_residuals(solve.left, sub.objs[j], sub.left_px[j], pose)
    rr = pose_residuals(solve.right, sub.objs[j], sub.right_px[j], solve.right_from_left @ pose)
    return math.sqrt(float(np.mean(np.concatenate([np.sum(rl**2, axis=1), np.sum(rr**2, axis=1)]))))
