"""Single-camera calibration: Zhang's method through OpenCV (``calibrateCamera``,
``cv2.fisheye.calibrate``), outlier views and corners dropped and the solve repeated, the
covariance of the parameters, k-fold held-out residuals and the verdict.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Literal, overload

import cv2
import numpy as np

from epipolar.calibration.grading import GradeOptions, grade_camera, judge_richness, uncovered_corners
from epipolar.calibration.image_circle import image_circle_of
from epipolar.calibration.mono_verdict import (
    corner_coverage,
    judge_camera,
    judge_smear,
    judge_smear_shift,
    smeared_views,
    smooth_residuals,
)
from epipolar.calibration.types import CalibrationOptions, MonoCalibration, SimplerModel, ViewResult
from epipolar.calibration.uncertainty import covariance_from_points, uncertainty_map
from epipolar.calibration.uncertainty_types import UncertaintyMap
from epipolar.calibration.view_groups import same_pose_groups
from epipolar.core.camera import CameraModel, ImageSize, LensModel
from epipolar.core.errors import CalibrationError, InputError
from epipolar.core.geometry import Pose, tilt_angle
from epipolar.core.quality import Reason, verdict_of
from epipolar.detection.types import Detection
from epipolar.targets.board import Board

__all__ = ["calibrate_camera", "estimated_intrinsics", "fisheye_flags", "pinhole_flags"]


@dataclass
class _Fit:
    K: np.ndarray
    dist: np.ndarray
    poses: list[Pose]
    rms_px: float


_MIN_POINTS = {"chessboard": 4, "charuco": 6, "circles": 4}

_MAX_ROUNDS = 8  # solve / drop-outliers rounds


def _criteria() -> tuple[int, int, float]:
    return (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)


def pinhole_flags(options: CalibrationOptions) -> int:
    flags = options.model.cv_flags
    if options.fix_aspect_ratio:
        flags |= cv2.CALIB_FIX_ASPECT_RATIO
    if options.fix_principal_point:
        flags |= cv2.CALIB_FIX_PRINCIPAL_POINT
    if options.zero_tangent_dist:
        flags |= cv2.CALIB_ZERO_TANGENT_DIST
    if options.fix_k3:
        flags |= cv2.CALIB_FIX_K3
    return flags


def estimated_intrinsics(options: CalibrationOptions, model: LensModel | None = None) -> np.ndarray:
    """Mask over [fx, fy, cx, cy, dist...] of the parameters the solver estimates, for a camera of ``model``
    (default: the options'; an array's cameras may differ)."""
    model = options.model if model is None else model
    free = np.ones(4 + model.n_dist, dtype=bool)
    if options.fix_principal_point:
        free[2:4] = False
    if options.zero_tangent_dist and model is not LensModel.FISHEYE:
        free[4 + 2 : 4 + 4] = False
    if options.fix_k3 and model is not LensModel.FISHEYE:
        free[4 + 4] = False
    if model is LensModel.FISHEYE:
        free[4 + options.fisheye_terms :] = False
    return free


def fisheye_flags(terms: int) -> int:
    """cv2.fisheye's flags that fit the first ``terms`` Kannala-Brandt terms and hold the rest (at their guesses)."""
    fix = (cv2.fisheye.CALIB_FIX_K2, cv2.fisheye.CALIB_FIX_K3, cv2.fisheye.CALIB_FIX_K4)
    return sum(fix[max(terms, 1) - 1 :])


@overload
def _project(model: LensModel, obj: np.ndarray, pose: Pose, K: np.ndarray, dist: np.ndarray, *,
             jacobian: Literal[False] = False) -> np.ndarray: ...
@overload
def _project(model: LensModel, obj: np.ndarray, pose: Pose, K: np.ndarray, dist: np.ndarray, *,
             jacobian: Literal[True]) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...
def _project(model: LensModel, obj: np.ndarray, pose: Pose, K: np.ndarray, dist: np.ndarray, *,
             jacobian: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray, np.ndarray]:
    pts = obj.reshape(-1, 1, 3)
    if model is LensModel.FISHEYE:
        px, J = cv2.fisheye.projectPoints(pts, pose.rvec.reshape(3, 1), pose.t.reshape(3, 1), K, dist.reshape(4, 1))
        if not jacobian:
            return px.reshape(-1, 2)
        # fisheye columns: f(2) c(2) k(4) rvec(3) t(3) alpha(1) -> ours: intrinsics(8), pose(6)
        return px.reshape(-1, 2), J[:, :8], J[:, 8:14]
    px, J = cv2.projectPoints(pts, pose.rvec, pose.t, K, dist)
    if not jacobian:
        return px.reshape(-1, 2)
    return px.reshape(-1, 2), J[:, 6 : 10 + len(dist)], J[:, :6]


def _solve(model: LensModel, objs: Sequence[np.ndarray], imgs: Sequence[np.ndarray], size: ImageSize,
           options: CalibrationOptions, init: _Fit | None = None) -> _Fit:
    """One nonlinear least-squares calibration (OpenCV), from ``init`` when given.

    Without ``init``, OpenCV's own start (poses from homographies that ignore distortion)
    can leave a strongly distorted lens in a local minimum with an RMS several times the
    noise, which the outlier rejection would then misread as bad views. So each solve is
    restarted from its own result until the RMS stops falling (the restart re-poses every
    view with the distortion found), and the rational, thin-prism and tilted models are
    also started from the standard model's solution; the best fit is kept.
    """
    if model is LensModel.FISHEYE:
        return _solve_fisheye(objs, imgs, size, init, fix_principal_point=options.fix_principal_point,
                              terms=options.fisheye_terms)
    if init is not None:
        return _solve_pinhole(model, objs, imgs, size, options, init)
    fits, error = [], None
    for start in ("opencv", "standard") if model is not LensModel.STANDARD else ("opencv",):
        try:
            if start == "opencv":
                fit = _solve_pinhole(model, objs, imgs, size, options, None)
            else:
                simple = _solve(LensModel.STANDARD, objs, imgs, size, replace(options, model=LensModel.STANDARD))
                dist0 = np.zeros(model.n_dist)
                dist0[:5] = simple.dist
                fit = _solve_pinhole(model, objs, imgs, size, options,
                                     _Fit(simple.K, dist0, simple.poses, simple.rms_px))
            for _ in range(3):
                try:
                    again = _solve_pinhole(model, objs, imgs, size, options, fit)
                except CalibrationError:  # e.g. a principal point outside the image: keep the fit
                    break
                if not again.rms_px < fit.rms_px * (1 - 1e-4):
                    break
                fit = again
            fits.append(fit)
        except CalibrationError as exc:
            error = exc
    if not fits:
        assert error is not None
        raise error
    return min(fits, key=lambda f: f.rms_px if np.isfinite(f.rms_px) else np.inf)


def _solve_pinhole(model: LensModel, objs: Sequence[np.ndarray], imgs: Sequence[np.ndarray], size: ImageSize,
                   options: CalibrationOptions, init: _Fit | None) -> _Fit:
    flags = pinhole_flags(options)
    K0 = dist0 = None
    if init is not None:
        flags |= cv2.CALIB_USE_INTRINSIC_GUESS
        K0, dist0 = init.K.copy(), init.dist.copy()
        if options.fix_k3:
            dist0[4] = 0.0  # CALIB_FIX_K3 keeps the guess's k3
    try:
        rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(
            [o.astype(np.float32) for o in objs], [i.astype(np.float32) for i in imgs], size.cv, K0, dist0,
            flags=flags, criteria=_criteria())
    except cv2.error as exc:
        raise CalibrationError(f"OpenCV could not calibrate these views: {exc.err}") from None
    dist = np.asarray(dist, dtype=np.float64).reshape(-1)[: model.n_dist]
    poses = [Pose.from_rvec_tvec(r, t) for r, t in zip(rvecs, tvecs)]
    return _Fit(np.asarray(K, dtype=np.float64), dist, poses, float(rms))


def _fisheye_once(objs: Sequence[np.ndarray], imgs: Sequence[np.ndarray], size: ImageSize, K0: np.ndarray,
                  D0: np.ndarray, flags: int) -> _Fit:
    rms, K, D, rvecs, tvecs = cv2.fisheye.calibrate(
        [o.reshape(-1, 1, 3).astype(np.float64) for o in objs], [i.reshape(-1, 1, 2).astype(np.float64) for i in imgs],
        size.cv, K0, D0, flags=flags, criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12))
    if not (np.all(np.isfinite(K)) and K[0, 0] > 0 and K[1, 1] > 0):  # diverged (seen with 3 views): no solution
        raise cv2.error("the fisheye solver diverged to a focal length of "
                        f"{float(K[0, 0]):.4g} x {float(K[1, 1]):.4g} px")
    poses = [Pose.from_rvec_tvec(r, t) for r, t in zip(rvecs, tvecs)]
    return _Fit(np.asarray(K, dtype=np.float64), np.asarray(D, dtype=np.float64).reshape(4), poses, float(rms))


def _solve_fisheye(objs: Sequence[np.ndarray], imgs: Sequence[np.ndarray], size: ImageSize, init: _Fit | None, *,
                   fix_principal_point: bool = False, terms: int = 4) -> _Fit:
    """``cv2.fisheye.calibrate`` with the starting guesses it needs and will not make itself.

    Without a guess it fails in its extrinsic initialisation on real lenses. We start from
    the principal point at the image centre and several focal lengths (equidistant lenses
    of 90° to 220° across the diagonal) and keep the best converged solution.
    """
    flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW | cv2.fisheye.CALIB_USE_INTRINSIC_GUESS
    if fix_principal_point:  # at the image centre, as OpenCV's pinhole solver does
        flags |= cv2.fisheye.CALIB_FIX_PRINCIPAL_POINT
    flags |= fisheye_flags(terms)
    if init is not None:
        D0 = init.dist.copy().reshape(4, 1)
        D0[terms:] = 0.0  # the terms held keep their guess
        try:
            return _fisheye_once(objs, imgs, size, init.K.copy(), D0, flags)
        except cv2.error:
            pass
    half_diag = 0.5 * math.hypot(*size.cv)
    best: _Fit | None = None
    last_error = None
    for fov_deg in (180.0, 120.0, 220.0, 90.0, 150.0):
        f = half_diag / math.radians(fov_deg / 2)
        K0 = np.array([[f, 0, (size.width - 1) / 2], [0, f, (size.height - 1) / 2], [0, 0, 1]])
        try:
            fit = _fisheye_once(objs, imgs, size, K0, np.zeros((4, 1)), flags)
        except cv2.error as exc:
            last_error = exc
            continue
        if np.isfinite(fit.rms_px) and (best is None or fit.rms_px < best.rms_px - 1e-9):
            best = fit
        if best is not None and best.rms_px < 1.0:
            break
    if (best is None or best.rms_px >= 1.0) and len(objs) > 3 and init is None:
        # Boards near the rim of a wide fisheye make OpenCV's per-iteration re-posing (its homography
        # start) fail from every guess: solve the views nearest the image centre first, then all of
        # them from that solution with the poses started once.
        centre = np.array([(size.width - 1) / 2, (size.height - 1) / 2])
        reach = [float(np.max(np.linalg.norm(i.reshape(-1, 2) - centre, axis=1))) for i in imgs]
        near = np.argsort(reach)[: max(3, len(objs) // 2)]
        try:
            inner = _solve_fisheye([objs[k] for k in near], [imgs[k] for k in near], size, None,
                                   fix_principal_point=fix_principal_point, terms=terms)
            fit = _fisheye_once(objs, imgs, size, inner.K.copy(), inner.dist.copy().reshape(4, 1),
                                flags & ~cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC)
            if np.isfinite(fit.rms_px) and (best is None or fit.rms_px < best.rms_px):
                best = fit
        except (cv2.error, CalibrationError) as exc:
            last_error = exc  # type: ignore[assignment]  # reported below as OpenCV's or ours
    if best is None:
        raise CalibrationError(
            "the fisheye solver did not converge from any starting focal length "
            f"(OpenCV: {getattr(last_error, 'err', last_error)}); check that the views show a flat board "
            "and that the lens is really a fisheye (else use --model standard or rational)")
    return best


def _residuals(model: LensModel, objs: Sequence[np.ndarray], imgs: Sequence[np.ndarray], fit: _Fit) -> list[np.ndarray]:
    return [img - _project(model, obj, pose, fit.K, fit.dist) for obj, img, pose in zip(objs, imgs, fit.poses)]


def _covariance(model: LensModel, objs: Sequence[np.ndarray], fit: _Fit, residuals: Sequence[np.ndarray], free: np.ndarray,
                *, fix_aspect: bool, weights: np.ndarray | None = None) -> np.ndarray:
    """Covariance of [fx, fy, cx, cy, dist...] from the Gauss-Newton normal equations.

    The poses are eliminated with the Schur complement; sigma² is the residual variance
    with the degrees of freedom of the fit (2N - parameters). Fixed parameters get 0.
    ``weights`` scales each view's information: ``1/k`` for each of ``k`` views of one board
    pose, so that a pose seen k times counts once (its copies repeat the same corners, not
    independent ones).
    """
    n_int = 4 + model.n_dist
    idx = np.nonzero(free)[0]
    A = np.zeros((len(idx), len(idx)))
    ssr = 0.0
    n_obs = 0
    weights = np.ones(len(objs)) if weights is None else weights
    for obj, pose, res, weight in zip(objs, fit.poses, residuals, weights):
        _, J_int, J_pose = _project(model, obj, pose, fit.K, fit.dist, jacobian=True)
        J_int = J_int[:, :n_int].copy()
        if fix_aspect:  # fx = a * fy: one focal parameter
            J_int[:, 1] += J_int[:, 0] * fit.K[0, 0] / fit.K[1, 1]
            J_int[:, 0] = 0.0
        Ji = J_int[:, idx]
        C = J_pose.T @ J_pose
        B = Ji.T @ J_pose
        try:
            A += weight * (Ji.T @ Ji - B @ np.linalg.solve(C, B.T))
        except np.linalg.LinAlgError:
            A += weight * (Ji.T @ Ji)
        ssr += float(np.sum(res**2))
        n_obs += res.size
    n_params = len(idx) + 6 * len(objs) - (1 if fix_aspect else 0)
    dof = max(n_obs - n_params, 1)
    sigma2 = ssr / dof
    cov = np.zeros((n_int, n_int))
    keep = np.ones(len(idx), dtype=bool)
    if fix_aspect:
        keep[np.nonzero(idx == 0)[0]] = False
    sub = A[np.ix_(keep, keep)]
    try:
        inv = np.linalg.inv(sub) * sigma2
    except np.linalg.LinAlgError:
        inv = np.full(sub.shape, np.inf)
    cov_idx = idx[keep]
    cov[np.ix_(cov_idx, cov_idx)] = inv
    if fix_aspect:  # fx = (fx/fy) * fy
        r = fit.K[0, 0] / fit.K[1, 1]
        cov[0, 0] = r * r * cov[1, 1]
    return cov


def _pose_view(model: LensModel, K: np.ndarray, dist: np.ndarray, obj: np.ndarray, img: np.ndarray) -> Pose | None:
    """Pose of a view with fixed intrinsics, refined on the pixel error (None if none is found).

    Two starts: OpenCV's solvePnP, and IPPE (exact for a flat board) on the points
    undistorted to convergence. solvePnP alone undistorts with a few fixed iterations, which
    near the rim of a strongly distorted image can start it in a wrong minimum; a held-out
    view posed there would make a sound model look over-fitted.
    """
    pts = img.reshape(-1, 1, 2).astype(np.float64)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    starts = []
    for start in ("opencv", "ippe"):
        try:
            if start == "opencv" and model is LensModel.FISHEYE:
                ok, rvec, tvec = cv2.fisheye.solvePnP(obj.reshape(-1, 1, 3), pts, K, dist.reshape(4, 1))
            elif start == "opencv":
                ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
            else:
                xy = (cv2.fisheye.undistortPoints(pts, K, dist.reshape(4, 1), criteria=crit)
                      if model is LensModel.FISHEYE else cv2.undistortPoints(pts, K, dist, criteria=crit))
                ok, rvec, tvec = cv2.solvePnP(obj, xy, np.eye(3), None, flags=cv2.SOLVEPNP_IPPE)
        except cv2.error:
            continue
        if ok and np.all(np.isfinite(rvec)) and np.all(np.isfinite(tvec)):
            starts.append(Pose.from_rvec_tvec(rvec, tvec))
    best, best_ssr = None, np.inf
    for pose in starts:
        pose, ssr = _refine_pose(model, K, dist, obj, img, pose)
        if ssr < best_ssr:
            best, best_ssr = pose, ssr
    return best


def _refine_pose(model: LensModel, K: np.ndarray, dist: np.ndarray, obj: np.ndarray, img: np.ndarray,
                 pose: Pose) -> tuple[Pose, float]:
    """Gauss-Newton on the pixel error over the pose alone; returns the pose and its sum of squares."""
    best = pose
    best_ssr = float(np.sum((img - _project(model, obj, best, K, dist)) ** 2))
    for _ in range(20):
        px, _, J_pose = _project(model, obj, best, K, dist, jacobian=True)
        step = np.linalg.lstsq(J_pose, (img - px).reshape(-1), rcond=None)[0]
        trial = Pose.from_rvec_tvec(best.rvec.reshape(3) + step[:3], best.t + step[3:])
        ssr = float(np.sum((img - _project(model, obj, trial, K, dist)) ** 2))
        if not ssr < best_ssr:
            break
        converged = best_ssr - ssr <= 1e-10 * best_ssr
        best, best_ssr = trial, ssr
        if converged:
            break
    return best, (best_ssr if np.isfinite(best_ssr) else np.inf)


def _folds(groups: np.ndarray, k: int) -> list[np.ndarray]:
    """k folds of view indices; the views of one board pose (one ``groups`` label) stay together."""
    n_groups = int(groups.max()) + 1
    k = max(2, min(k, n_groups))
    return [np.flatnonzero(groups % k == i) for i in range(k)]


def _crossvalidate(model: LensModel, objs: Sequence[np.ndarray], imgs: Sequence[np.ndarray], size: ImageSize,
                   options: CalibrationOptions, full: _Fit,
                   groups: np.ndarray) -> tuple[float, np.ndarray] | tuple[None, None]:
    """k-fold: intrinsics from the other folds, each held-out view posed with them (:func:`_pose_view`).

    Folds are made of board poses (``groups``, see :func:`same_pose_groups`), never of single
    views: a held-out copy of a view that was trained on would pass for a prediction.

    Each fold starts from the full solution. OpenCV re-poses every view from that start, and
    with a strongly distorted lens this can end in a worse minimum than the start itself
    (the full solution's own sum of squares over the training views bounds the fold's
    optimum); such a fold is solved again from scratch and the better fit kept.
    """
    n = len(objs)
    if int(groups.max()) + 1 < 4:
        return None, None
    full_ssr = [float(np.sum(r**2)) for r in _residuals(model, objs, imgs, full)]
    sq, cnt, thetas = 0.0, 0, []
    for hold in _folds(groups, options.holdout_folds):
        train = [i for i in range(n) if i not in set(hold.tolist())]
        train_objs, train_imgs = [objs[i] for i in train], [imgs[i] for i in train]
        bound_rms = math.sqrt(sum(full_ssr[i] for i in train) / sum(len(objs[i]) for i in train))
        fits = []
        for init in (full, None):
            try:
                fits.append(_solve(model, train_objs, train_imgs, size, options, init=init))
            except CalibrationError:
                continue
            if fits[-1].rms_px <= bound_rms * (1 + 1e-3):
                break
        if not fits:
            continue
        fit = min(fits, key=lambda f: f.rms_px if np.isfinite(f.rms_px) else np.inf)
        thetas.append(np.concatenate([[fit.K[0, 0], fit.K[1, 1], fit.K[0, 2], fit.K[1, 2]], fit.dist]))
        for i in hold:
            pose = _pose_view(model, fit.K, fit.dist, objs[i], imgs[i])
            if pose is None:
                continue
            r = imgs[i] - _project(model, objs[i], pose, fit.K, fit.dist)
            sq += float(np.sum(r**2))
            cnt += len(r)
    if cnt == 0 or len(thetas) < 2:
        return None, None
    T = np.array(thetas)
    k = len(T)
    jack_std = np.sqrt((k - 1) / k * np.sum((T - T.mean(axis=0)) ** 2, axis=0))
    return math.sqrt(sq / cnt), jack_std


def calibrate_camera(
    detections: Sequence[Detection],
    board: Board,
    *,
    options: CalibrationOptions = CalibrationOptions(),
    progress: Callable[[str], None] | None = None,
) -> MonoCalibration:
    """Calibrate one camera from board detections (Zhang's method, OpenCV's LM solver).

    Views and corners whose residuals are outliers are dropped and reported, then the
    solve repeats. Quality travels with the result: RMS, per-view RMS, parameter standard
    deviations (the larger of the formal Gauss–Newton estimate and the jackknife over the
    cross-validation folds, so a set whose views disagree cannot claim a precision it
    lacks), held-out RMS, coverage, tilt spread, a verdict and its reasons.

    Parameters
    ----------
    detections : sequence of Detection
        One per input image, found or not (those not found are listed with their reason).
    board : Board
    options : CalibrationOptions
    progress : callable, optional
        Called with a short description of each stage.

    Returns
    -------
    MonoCalibration

    Raises
    ------
    CalibrationError
        Fewer than 3 views with a detected board, or the solver fails.
    InputError
        Detections of different image sizes.
    """
    say = progress or (lambda msg: None)
    model = LensModel(options.model)
    th = options.thresholds
    min_points = _MIN_POINTS[board.kind.value]
    # indices, not Detections: two of them may compare equal (same file given twice), and their
    # dataclass equality compares arrays
    usable_at = [j for j, d in enumerate(detections) if d.found and len(d.ids) >= min_points]
    usable = [detections[j] for j in usable_at]
    slot = {j: i for i, j in enumerate(usable_at)}
    if len(usable) < 3:
        counts: dict[str, int] = {}
        for d in detections:
            if not d.found:
                counts[d.status.value] = counts.get(d.status.value, 0) + 1
        detail = ", ".join(f"{v} {k}" for k, v in sorted(counts.items()))
        raise CalibrationError(
            f"need at least 3 views with a detected board, got {len(usable)} of {len(detections)} images"
            + (f" ({detail})" if detail else "")
            + (f"; first reason: {next(d.reason for d in detections if not d.found and d.reason)}"
               if any(not d.found and d.reason for d in detections) else ""))
    sizes = {d.image_size for d in usable}
    if len(sizes) != 1:
        raise InputError(f"detections come from images of different sizes: {', '.join(sorted(map(str, sizes)))}")
    size_or_none = usable[0].image_size
    if size_or_none is None:  # pragma: no cover - a found board always has its image size
        raise InputError(f"{usable[0].name}: the detection does not record the image size")
    size: ImageSize = size_or_none
    grading = GradeOptions(use_region=options.use_region, distance_m=options.distance_m, thresholds=th)
    region = grading.region(size)  # a region outside the images is refused before any work
    objs_all = [board.points_board[d.ids] for d in usable]
    imgs_all = [d.corners_px.astype(np.float64) for d in usable]
    inlier = [np.ones(len(d.ids), dtype=bool) for d in usable]
    view_used = np.ones(len(usable), dtype=bool)
    drop_reason: dict[int, str] = {}

    # Never drop more than 20 % of the views, nor below 3: with fewer views the "outlier" may be the truth.
    max_dropped = min(len(usable) // 5, len(usable) - 3)

    def solve_selection() -> _Fit:
        sel = [int(i) for i in np.nonzero(view_used)[0]]
        say(f"solving with {len(sel)} views")
        return _solve(model, [objs_all[i][inlier[i]] for i in sel], [imgs_all[i][inlier[i]] for i in sel], size,
                      options, init=None)

    def is_bad(rms_inliers: float, n_far: int, n: int, median_rms: float) -> bool:
        # a view is an outlier when its inlier corners fit much worse than the others', or when most
        # of its corners are outliers (then what is left of it is a few points that happen to fit)
        return (rms_inliers > options.view_outlier_factor * median_rms and rms_inliers > 0.3) or n_far > 0.5 * n

    limit = 0.0
    changed = readmitted = False
    for _ in range(_MAX_ROUNDS):
        sel = [int(i) for i in np.nonzero(view_used)[0]]
        fit = solve_selection()
        # residuals of every corner of the used views (outliers included) under this fit
        res = {i: imgs_all[i] - _project(model, objs_all[i], fit.poses[k], fit.K, fit.dist) for k, i in enumerate(sel)}
        inl_sq = np.concatenate([np.sum(res[i][inlier[i]] ** 2, axis=1) for i in sel])
        sigma = math.sqrt(float(np.median(inl_sq)) / math.log(4.0))  # per-axis sigma of a 2-D Gaussian
        limit = max(options.corner_outlier_sigma * sigma, 0.3)
        changed = False
        n_far: dict[int, int] = {}
        for i in sel:
            dist_px = np.linalg.norm(res[i], axis=1)
            n_far[i] = int((dist_px > limit).sum())
            # a dropped corner comes back only well inside the limit, so that corners near it
            # do not flip in and out from one round to the next
            new = np.where(inlier[i], dist_px <= limit, dist_px <= 0.8 * limit)
            if new.sum() >= min_points and not np.array_equal(new, inlier[i]):
                inlier[i] = new
                changed = True
        view_rms = {i: math.sqrt(float(np.mean(np.sum(res[i][inlier[i]] ** 2, axis=1)))) for i in sel}
        all_rms = {i: math.sqrt(float(np.mean(np.sum(res[i] ** 2, axis=1)))) for i in sel}
        med = float(np.median(list(view_rms.values())))
        bad = [i for i in sel if is_bad(view_rms[i], n_far[i], len(res[i]), med)]
        if bad and (~view_used).sum() < max_dropped:
            worst = max(bad, key=lambda i: all_rms[i])
            view_used[worst] = False
            if n_far[worst] > 0.5 * len(res[worst]):
                drop_reason[worst] = (
                    f"dropped as an outlier: {n_far[worst]} of its {len(res[worst])} corners are more than "
                    f"{limit:.2f} px from where the model puts them (RMS {all_rms[worst]:.2f} px); the corners may "
                    "not belong to this board or camera, or the board moved or bent")
            else:
                drop_reason[worst] = (
                    f"dropped as an outlier: its RMS {view_rms[worst]:.2f} px is {view_rms[worst] / med:.1f}x the "
                    f"median view ({med:.2f} px); the board may have moved or bent, or the view is blurred")
            changed = True
        if not changed and not readmitted:
            # a view dropped while the fit was still pulled by worse ones may fit the final model:
            # pose it with these intrinsics and take it back if it passes the same test (once)
            readmitted = True
            for i in (int(k) for k in np.nonzero(~view_used)[0]):
                pose = _pose_view(model, fit.K, fit.dist, objs_all[i], imgs_all[i])
                if pose is None:
                    continue
                r = np.linalg.norm(imgs_all[i] - _project(model, objs_all[i], pose, fit.K, fit.dist), axis=1)
                near = r <= limit if (r <= limit).sum() >= min_points else np.ones(len(r), dtype=bool)
                if not is_bad(math.sqrt(float(np.mean(r[near] ** 2))), int((r > limit).sum()), len(r), med):
                    view_used[i], inlier[i] = True, near
                    del drop_reason[i]
                    changed = True
        if not changed:
            break
    if changed:  # the rounds ran out: the last fit predates the last change of selection
        fit = solve_selection()
    sel = [int(i) for i in np.nonzero(view_used)[0]]
    objs = [objs_all[i][inlier[i]] for i in sel]
    imgs = [imgs_all[i][inlier[i]] for i in sel]
    residuals = _residuals(model, objs, imgs, fit)
    all_res = np.concatenate(residuals)
    rms = math.sqrt(float(np.mean(np.sum(all_res**2, axis=1))))

    say("estimating uncertainty")
    free = estimated_intrinsics(options)
    # views of one board pose count once (a photo saved 13 times is one view)
    groups = same_pose_groups([imgs_all[i] for i in sel], [usable[i].ids for i in sel],
                              tolerance_px=th.same_pose_px)
    weights = 1.0 / np.bincount(groups)[groups]
    cov = _covariance(model, objs, fit, residuals, free, fix_aspect=options.fix_aspect_ratio, weights=weights)
    formal_std = np.sqrt(np.clip(np.diag(cov), 0, None))
    say("cross-validating")
    holdout_rms, jack_std = _crossvalidate(model, objs, imgs, size, options, fit, groups)
    if jack_std is not None:
        std = np.maximum(formal_std, np.where(np.concatenate([free[:4], free[4:]]), jack_std, 0.0))
        std_method = "max(formal, jackknife)"
    else:
        std, std_method = formal_std, "formal"
    n_poses = int(groups.max()) + 1
    if n_poses < th.min_distinct_poses:
        # Zhang's method needs 3 poses. Measured on the OpenCV sample (13 views, one or two of its
        # poses repeated, fx 533.2 px from all 13): one pose is off by 96-286 px against a
        # per-pose formal std of 31-56 px, two poses by up to 17 px against 1.5-6.9 px; the
        # linear estimate does not hold there, so the intrinsics are reported undetermined.
        std = np.where(free, np.inf, 0.0)
        std_method = f"undetermined ({n_poses} board pose{'s' if n_poses > 1 else ''})"
    K_std = np.zeros((3, 3))
    K_std[0, 0], K_std[1, 1], K_std[0, 2], K_std[1, 2] = std[:4]
    dist_std = std[4:]

    circle = options.image_circle if options.image_circle is not None else image_circle_of(
        [d.thumbnail for d in usable], size)
    camera = CameraModel(size, model, fit.K, fit.dist, image_circle=circle)
    if n_poses >= th.min_distinct_poses:
        # one view per board pose: its copies repeat the same corners, not independent ones
        first = np.unique(groups, return_index=True)[1]
        camera = _with_covariance(camera, [objs[k] for k in first], [imgs[k] for k in first],
                                  [fit.poses[k] for k in first], free, options)
    umap = uncertainty_map(camera, distance_m=options.distance_m,
                           region=None if region.is_whole(size) else region) if camera.covariance is not None else None
    # --- per-view results -------------------------------------------------------------
    views: list[ViewResult] = []
    pose_of = {i: fit.poses[k] for k, i in enumerate(sel)}
    tilts = []
    used_points = []
    k_of = {i: k for k, i in enumerate(sel)}
    for j, d in enumerate(detections):
        if j not in slot:
            if d.found:
                why = f"only {len(d.ids)} board point(s) detected, fewer than the {min_points} a view needs"
                why = why if d.reason is None else f"{d.reason}; {why}"
            else:
                why = d.reason or d.status.value
            views.append(ViewResult(name=d.name, used=False, reason=why, n_corners=len(d.ids),
                                    detector=d.detector, sharpness_px=d.sharpness_px,
                                    corners_px=d.corners_px if len(d.ids) else None, ids=d.ids if len(d.ids) else None,
                                    board_continues=d.board_continues))
            continue
        i = slot[j]
        if not view_used[i]:
            views.append(ViewResult(name=d.name, used=False, reason=drop_reason.get(i), n_corners=len(d.ids), detector=d.detector,
                                    sharpness_px=d.sharpness_px, corners_px=d.corners_px, ids=d.ids,
                                    inlier=inlier[i], board_continues=d.board_continues))
            continue
        pose = pose_of[i]
        r_all = imgs_all[i] - _project(model, objs_all[i], pose, fit.K, fit.dist)
        r_in = residuals[k_of[i]]
        tilt = math.degrees(tilt_angle(pose))
        tilts.append(tilt)
        used_points.append(imgs_all[i][inlier[i]])
        n_out = int((~inlier[i]).sum())
        note = d.reason
        if n_out:
            dropped_text = f"{n_out} corner(s) dropped as outliers (residual > {limit:.2f} px)"
            note = dropped_text if note is None else f"{note}; {dropped_text}"
        views.append(ViewResult(name=d.name, used=True, reason=note, rms_px=math.sqrt(float(np.mean(np.sum(r_in**2, axis=1)))),
                                n_corners=len(d.ids), n_outliers=n_out, cam_from_board=pose, tilt_deg=tilt, detector=d.detector,
                                sharpness_px=d.sharpness_px, corners_px=d.corners_px, ids=d.ids,
                                residuals_px=r_all, inlier=inlier[i], board_continues=d.board_continues))
    pts = np.concatenate(used_points)
    coverage = corner_coverage(pts, size)
    tilts_arr = np.array(tilts)
    tilt_spread = float(tilts_arr.max() - tilts_arr.min()) if len(tilts_arr) else 0.0

    # Where the rejected material lies: a model too weak for the lens leaves its largest residuals
    # towards the image edge, where the outlier rejection would drop them and hide the misfit.
    # Dropped views are posed with the final intrinsics so that their corners count too.
    rejected = []
    for i in range(len(usable)):
        pose = pose_of[i] if view_used[i] else _pose_view(model, fit.K, fit.dist, objs_all[i], imgs_all[i])
        if pose is not None:
            far = np.linalg.norm(imgs_all[i] - _project(model, objs_all[i], pose, fit.K, fit.dist), axis=1) > limit
            rejected.append((imgs_all[i], far))
    smooth = smooth_residuals(objs, residuals, board.min_spacing_m)
    extra, K_std, dist_std, std_method = _smear_check(camera, objs, imgs, views, free, options, K_std, dist_std,
                                                      std_method)
    say("comparing with the simpler lens model")
    simpler = _simpler(camera, umap, fit, objs, imgs, groups, size, options, holdout_rms, dist_std,
                       uncovered_corners(pts, region, th, camera.image_circle))
    reasons = judge_camera(camera, views, pts, all_res, rms, holdout_rms, K_std, tilts_arr, th, model, size,
                     n_images=len(detections), rejected=rejected, smooth=smooth, extra=extra, pose_groups=groups)
    calib = MonoCalibration(camera=camera, board=board, K_std=K_std, dist_std=dist_std, rms_px=rms,
                            holdout_rms_px=holdout_rms, views=tuple(views), coverage=coverage,
                            tilt_spread_deg=tilt_spread, verdict=verdict_of(reasons), reasons=tuple(reasons),
                            std_method=std_method, uncertainty=umap, simpler_model=simpler)
    verdict, graded, umap = grade_camera(calib, grading)
    return replace(calib, verdict=verdict, reasons=graded, uncertainty=umap)


#: The nested model a richer one is compared with, and how to ask for it.
_SIMPLER = {LensModel.RATIONAL: (LensModel.STANDARD, "5-parameter", "--model standard"),
            LensModel.THIN_PRISM: (LensModel.RATIONAL, "rational", "--model rational"),
            LensModel.TILTED: (LensModel.THIN_PRISM, "thin-prism", "--model thin-prism")}


def _simpler(camera: CameraModel, umap: UncertaintyMap | None, fit: _Fit, objs: Sequence[np.ndarray],
             imgs: Sequence[np.ndarray], groups: np.ndarray, size: ImageSize,
             options: CalibrationOptions, holdout_rms: float | None, dist_std: np.ndarray,
             uncovered: list[str]) -> SimplerModel | None:
    """The nested simpler model on the same corners, for ``model-too-rich`` (``grading.judge_richness``).

    The simpler model (the 5-parameter one with k3 held at 0 for the standard model, the
    standard for the rational, ...) is solved on the same corners from this solution (else
    from OpenCV's own start) and given its covariance; only when the richer model costs
    precision over the use region is it cross-validated too (the same folds), to see whether
    the extra terms predict anything it does not.
    """
    model, th = options.model, options.thresholds
    if umap is None or holdout_rms is None or camera.covariance is None:
        return None
    if model is LensModel.STANDARD and not options.fix_k3:
        simpler, label, how, terms = LensModel.STANDARD, "4-parameter (k3 held at 0)", "--fix-k3", "k3 term is"
        simple_opts = replace(options, fix_k3=True)
    elif model is LensModel.FISHEYE and options.fisheye_terms > 1:
        n = options.fisheye_terms - 1
        simpler, label, how, terms = LensModel.FISHEYE, f"{n}-term fisheye", f"--fisheye-terms {n}", f"k{n + 1} term is"
        simple_opts = replace(options, fisheye_terms=n)
    elif model in _SIMPLER:
        simpler, label, how = _SIMPLER[model]
        terms = "extra terms are"
        simple_opts = replace(options, model=simpler)
    else:
        return None
    dist0 = fit.dist[: simpler.n_dist].copy()
    if simple_opts.fix_k3:
        dist0[4] = 0.0
    if simpler is LensModel.FISHEYE:
        dist0[simple_opts.fisheye_terms :] = 0.0
    fits = []
    for init in (_Fit(fit.K, dist0, fit.poses, fit.rms_px), None):  # from this solution, else OpenCV's own start
        try:
            trial = _solve(simpler, objs, imgs, size, simple_opts, init=init)
            trial_cam = CameraModel(size, simpler, trial.K, trial.dist, image_circle=camera.image_circle)
        except (CalibrationError, InputError):
            continue
        fits.append((trial, trial_cam))
        if trial.rms_px < 1.5 * fit.rms_px:
            break
    if not fits:
        return None
    simple, simple_cam = min(fits, key=lambda f: f[0].rms_px if np.isfinite(f[0].rms_px) else np.inf)
    first = np.unique(groups, return_index=True)[1]
    simple_cam = _with_covariance(simple_cam, [objs[k] for k in first], [imgs[k] for k in first],
                                  [simple.poses[k] for k in first], estimated_intrinsics(simple_opts), simple_opts)
    if simple_cam.covariance is None:
        return None
    record = SimplerModel(camera=simple_cam, label=label, how=how, terms=terms, holdout_rms_px=math.nan,
                          evidence=_trade_evidence(camera, dist_std))
    simple_map = uncertainty_map(simple_cam, distance_m=options.distance_m, region=umap.region)
    # the held-out error only where the richer model costs precision (as if it predicted no better)
    if judge_richness(str(model), record, rich=umap, simple=simple_map, rich_holdout_px=holdout_rms,
                      simple_holdout_px=holdout_rms, uncovered=uncovered, th=th):
        simple_holdout, _ = _crossvalidate(simpler, objs, imgs, size, simple_opts, simple, groups)
        record = replace(record, holdout_rms_px=math.nan if simple_holdout is None else simple_holdout)
    return record


def _trade_evidence(camera: CameraModel, dist_std: np.ndarray) -> str:
    """The leading radial coefficient when it is smaller than its own std (else the radial coefficient
    least determined relative to its value), and the coefficient it trades with most, in words."""
    names = camera.model.dist_names
    radial = [i for i, n in enumerate(names) if n.startswith("k")]
    ratio = [float(dist_std[i]) / max(abs(float(camera.dist[i])), 1e-300) for i in radial]
    i = radial[0] if ratio[0] > 1 else radial[int(np.argmax(ratio))]
    C = camera.covariance.matrix if camera.covariance is not None else None
    text = f"{names[i]} = {camera.dist[i]:+.3g} ± {dist_std[i]:.2g}"
    if C is not None:
        d = np.sqrt(np.clip(np.diag(C)[4 : 4 + len(names)], 1e-300, None))
        rho = C[4 : 4 + len(names), 4 : 4 + len(names)] / np.outer(d, d)
        rho[i, i] = 0.0
        j = int(np.argmax(np.abs(rho[i])))
        text += f", trading with {names[j]} at a correlation of {rho[i, j]:+.3f}"
    return text


def _smear_check(camera: CameraModel, objs: Sequence[np.ndarray], imgs: Sequence[np.ndarray],
                 views: Sequence[ViewResult], free: np.ndarray, options: CalibrationOptions,
                 K_std: np.ndarray, dist_std: np.ndarray,
                 std_method: str) -> tuple[list[Reason], np.ndarray, np.ndarray, str]:
    """Smeared views (blurred, or residuals stretched along the motion): a set made mostly of them is
    judged as such; with enough clean views the calibration is repeated on those alone, and an
    intrinsic that moves beyond their noise is a problem whose shift the stds then cover.

    Returns the findings and the (possibly widened) ``K_std``, ``dist_std`` and ``std_method``.
    """
    th = options.thresholds
    reasons = judge_smear(views, th)
    smeared, _, _ = smeared_views(views, th)
    used = [v for v in views if v.used]
    smeared_ids = {id(v) for v in smeared}
    clean = [k for k, v in enumerate(used) if id(v) not in smeared_ids]
    if reasons or len(smeared) < th.smear_min_views or len(clean) < th.smear_check_min_views:
        return reasons, K_std, dist_std, std_method
    model, size = camera.model, camera.image_size
    try:
        fit = _solve(model, [objs[k] for k in clean], [imgs[k] for k in clean], size, options, init=None)
        cov = covariance_from_points(CameraModel(size, model, fit.K, fit.dist), [objs[k] for k in clean],
                                     [imgs[k] for k in clean], fit.poses, free=free,
                                     fix_aspect=options.fix_aspect_ratio)
    except CalibrationError:
        return reasons, K_std, dist_std, std_method
    std_clean = np.sqrt(np.clip(np.diag(cov.matrix), 0, None))
    values = np.concatenate([[camera.fx, camera.fy, camera.cx, camera.cy], camera.dist])
    values_clean = np.concatenate([[fit.K[0, 0], fit.K[1, 1], fit.K[0, 2], fit.K[1, 2]], fit.dist])
    shifts = [(name, float(values[i]), float(values_clean[i]), float(std_clean[i]))
              for i, name in enumerate(("fx", "fy", "cx", "cy"))]
    reasons = judge_smear_shift(shifts, len(clean), len(smeared), th)
    if reasons:  # the stds cover the shift the smeared views cause
        gap = np.abs(values - values_clean)
        K_std = K_std.copy()
        for (r, c), i in (((0, 0), 0), ((1, 1), 1), ((0, 2), 2), ((1, 2), 3)):
            K_std[r, c] = max(K_std[r, c], gap[i]) if free[i] else K_std[r, c]
        dist_std = np.where(free[4:], np.maximum(dist_std, gap[4:]), dist_std)
        std_method = f"{std_method}, widened by the smeared views' shift"
    return reasons, K_std, dist_std, std_method


def _with_covariance(camera: CameraModel, objs: Sequence[np.ndarray], imgs: Sequence[np.ndarray],
                     poses: Sequence[Pose], free: np.ndarray, options: CalibrationOptions) -> CameraModel:
    """The camera carrying its projection covariance (``calibration.uncertainty``); unchanged when singular."""
    try:
        cov = covariance_from_points(camera, objs, imgs, poses, free=free, fix_aspect=options.fix_aspect_ratio)
    except (CalibrationError, InputError):  # singular, or not positive in floating point
        return camera
    return replace(camera, covariance=cov)
