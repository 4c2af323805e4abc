"""Single-camera calibration: result types (the solver follows in this module)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from .board import Board
from .camera import CameraModel, LensModel
from .errors import InputError
from .geometry import Pose
from .quality import Reason, Verdict


@dataclass(frozen=True)
class ViewResult:
    """What happened to one input image in a calibration.

    Attributes
    ----------
    name : str
        The image's path as given.
    used : bool
        Whether the view took part in the final solve.
    reason : str or None
        Why it was not used (not found, dropped as an outlier, ...), or a note.
    rms_px : float or None
        Reprojection RMS of this view's corners under the final model.
    n_corners : int
        Corners detected; ``n_outliers`` of them were dropped.
    cam_from_board : Pose or None
        The board's pose (metres) when the view was used.
    tilt_deg : float or None
        Angle between board normal and optical axis.
    detector : str or None
        Which detector found the board.
    sharpness_px : float or None
        Edge width of the board's edges (10-90 % rise), pixels: large means blurred.
    corners_px : (N, 2) ndarray or None
        The detected corners; ``ids`` gives each one's board point index.
    ids : (N,) ndarray or None
    residuals_px : (N, 2) ndarray or None
        Detected minus reprojected, for used views.
    inlier : (N,) bool ndarray or None
        False for corners dropped as outliers.
    """

    name: str
    used: bool
    reason: str | None = None
    rms_px: float | None = None
    n_corners: int = 0
    n_outliers: int = 0
    cam_from_board: Pose | None = None
    tilt_deg: float | None = None
    detector: str | None = None
    sharpness_px: float | None = None
    corners_px: np.ndarray | None = field(default=None, repr=False)
    ids: np.ndarray | None = field(default=None, repr=False)
    residuals_px: np.ndarray | None = field(default=None, repr=False)
    inlier: np.ndarray | None = field(default=None, repr=False)


@dataclass(frozen=True)
class MonoCalibration:
    """A calibrated camera with the evidence for trusting it.

    Attributes
    ----------
    camera : CameraModel
    board : Board
    K_std : (3, 3) ndarray
        One standard deviation of each entry of ``K`` (0 where fixed).
    dist_std : (n,) ndarray
        One standard deviation of each distortion coefficient (0 where fixed).
    rms_px : float
        Reprojection RMS over the corners used.
    holdout_rms_px : float or None
        RMS on views held out of the fit (k-fold), None when too few views.
    views : tuple of ViewResult
        Every input image, used or not.
    coverage : float
        Fraction of the cells of a 10x10 grid over the image that corners of the used views reached.
    tilt_spread_deg : float
        Spread of the board tilt angles over the used views.
    verdict : Verdict
    reasons : tuple of Reason
    std_method : str
        How ``K_std``/``dist_std`` were obtained (``"formal"``, ``"jackknife"``, or ``"max(formal, jackknife)"``).
    """

    camera: CameraModel
    board: Board
    K_std: np.ndarray
    dist_std: np.ndarray
    rms_px: float
    holdout_rms_px: float | None
    views: tuple[ViewResult, ...]
    coverage: float
    tilt_spread_deg: float
    verdict: Verdict
    reasons: tuple[Reason, ...]
    std_method: str = "formal"

    @property
    def used_views(self) -> tuple[ViewResult, ...]:
        return tuple(v for v in self.views if v.used)

    @property
    def n_used(self) -> int:
        return sum(v.used for v in self.views)


# =========================================================================================
# The solver
# =========================================================================================

import logging  # noqa: E402
import os  # noqa: E402
from collections.abc import Callable, Sequence  # noqa: E402

import cv2  # noqa: E402

from .camera import ImageSize  # noqa: E402
from .detection import Detection  # noqa: E402
from .errors import CalibrationError  # noqa: E402
from .geometry import tilt_angle  # noqa: E402
from .quality import Severity, verdict_of  # noqa: E402

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class VerdictThresholds:
    """The numbers behind the verdict words (pixels, degrees, fractions).

    ``rms_good_px`` / ``rms_usable_px``: fit RMS limits for good and usable (raise them for
    4K images, where the same angular error spans more pixels). ``recommended_views``: fewer
    is a warning. ``min_tilt_deg``: 90th-percentile board tilt below which the set is called
    frontoparallel. ``holdout_ratio``: held-out RMS over fit RMS above which the model is
    over-fitted. ``max_focal_rel_std``: relative std of fx above which the focal length is
    called undetermined. ``corner_region``: size of each image-corner region, as a fraction
    of width and height, that should hold corners.
    """

    rms_good_px: float = 0.5
    rms_usable_px: float = 1.0
    recommended_views: int = 10
    min_tilt_deg: float = 15.0
    holdout_ratio: float = 1.5
    max_focal_rel_std: float = 0.01
    blur_limit_px: float = 4.0
    corner_region: float = 0.2


@dataclass(frozen=True)
class CalibrationOptions:
    """How to calibrate one camera.

    Attributes
    ----------
    model : LensModel
    holdout_folds : int
        k of the k-fold cross-validation (k = number of views when there are fewer).
    corner_outlier_sigma : float
        A corner whose residual exceeds this many robust sigmas is dropped.
    view_outlier_factor : float
        A view whose RMS exceeds this multiple of the median view RMS is dropped.
    fix_aspect_ratio, fix_principal_point, zero_tangent_dist : bool
        OpenCV's constraints, in words. ``fix_aspect_ratio`` keeps fx/fy at 1 (OpenCV's
        default ratio when no guess is given); the fisheye model cannot fix it, and has no
        tangential terms for ``zero_tangent_dist`` to fix.
    thresholds : VerdictThresholds

    Raises
    ------
    InputError
        On an unknown model, fewer than 2 folds, non-positive outlier factors, or
        ``fix_aspect_ratio`` with the fisheye model.
    """

    model: LensModel = LensModel.STANDARD
    holdout_folds: int = 10
    corner_outlier_sigma: float = 5.0
    view_outlier_factor: float = 3.0
    fix_aspect_ratio: bool = False
    fix_principal_point: bool = False
    zero_tangent_dist: bool = False
    thresholds: VerdictThresholds = field(default_factory=VerdictThresholds)

    def __post_init__(self) -> None:
        model = self.model if isinstance(self.model, LensModel) else LensModel.parse(self.model)
        object.__setattr__(self, "model", model)
        folds = self.holdout_folds
        if isinstance(folds, bool) or not isinstance(folds, (int, np.integer)) or folds < 2:
            raise InputError(f"holdout_folds: expected an integer of at least 2, got {self.holdout_folds!r}")
        for name in ("corner_outlier_sigma", "view_outlier_factor"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InputError(f"{name}: expected a positive number, got {value!r}")
        if self.fix_aspect_ratio and model is LensModel.FISHEYE:
            raise InputError("fix_aspect_ratio: the fisheye model (cv2.fisheye) cannot fix the aspect ratio; "
                             "leave it free or use a pinhole model")


@dataclass
class _Fit:
    K: np.ndarray
    dist: np.ndarray
    poses: list[Pose]
    rms_px: float


_MIN_POINTS = {"chessboard": 4, "charuco": 6, "circles": 4}
_MAX_ROUNDS = 8  # solve / drop-outliers rounds


def _criteria():
    return (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)


def _pinhole_flags(options: CalibrationOptions) -> int:
    flags = options.model.cv_flags
    if options.fix_aspect_ratio:
        flags |= cv2.CALIB_FIX_ASPECT_RATIO
    if options.fix_principal_point:
        flags |= cv2.CALIB_FIX_PRINCIPAL_POINT
    if options.zero_tangent_dist:
        flags |= cv2.CALIB_ZERO_TANGENT_DIST
    return flags


def _free_intrinsics(options: CalibrationOptions) -> np.ndarray:
    """Mask over [fx, fy, cx, cy, dist...] of the parameters the solver estimates."""
    model = options.model
    free = np.ones(4 + model.n_dist, dtype=bool)
    if options.fix_principal_point:
        free[2:4] = False
    if options.zero_tangent_dist and model is not LensModel.FISHEYE:
        free[4 + 2 : 4 + 4] = False
    return free


def _project(model: LensModel, obj: np.ndarray, pose: Pose, K: np.ndarray, dist: np.ndarray, *, jacobian=False):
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


def _solve(model, objs, imgs, size: ImageSize, options: CalibrationOptions, init: _Fit | None = None) -> _Fit:
    """One nonlinear least-squares calibration (OpenCV), from ``init`` when given.

    Without ``init``, OpenCV's own start (poses from homographies that ignore distortion)
    can leave a strongly distorted lens in a local minimum with an RMS several times the
    noise, which the outlier rejection would then misread as bad views. So each solve is
    restarted from its own result until the RMS stops falling (the restart re-poses every
    view with the distortion found), and the rational, thin-prism and tilted models are
    also started from the standard model's solution; the best fit is kept.
    """
    if model is LensModel.FISHEYE:
        return _solve_fisheye(objs, imgs, size, init, fix_principal_point=options.fix_principal_point)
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


def _solve_pinhole(model, objs, imgs, size: ImageSize, options: CalibrationOptions, init: _Fit | None) -> _Fit:
    flags = _pinhole_flags(options)
    K0 = dist0 = None
    if init is not None:
        flags |= cv2.CALIB_USE_INTRINSIC_GUESS
        K0, dist0 = init.K.copy(), init.dist.copy()
    try:
        rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(
            [o.astype(np.float32) for o in objs], [i.astype(np.float32) for i in imgs], size.cv, K0, dist0,
            flags=flags, criteria=_criteria())
    except cv2.error as exc:
        raise CalibrationError(f"OpenCV could not calibrate these views: {exc.err}") from None
    dist = np.asarray(dist, dtype=np.float64).reshape(-1)[: model.n_dist]
    poses = [Pose.from_rvec_tvec(r, t) for r, t in zip(rvecs, tvecs)]
    return _Fit(np.asarray(K, dtype=np.float64), dist, poses, float(rms))


def _fisheye_once(objs, imgs, size, K0, D0, flags):
    rms, K, D, rvecs, tvecs = cv2.fisheye.calibrate(
        [o.reshape(-1, 1, 3).astype(np.float64) for o in objs], [i.reshape(-1, 1, 2).astype(np.float64) for i in imgs],
        size.cv, K0, D0, flags=flags, criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12))
    poses = [Pose.from_rvec_tvec(r, t) for r, t in zip(rvecs, tvecs)]
    return _Fit(np.asarray(K, dtype=np.float64), np.asarray(D, dtype=np.float64).reshape(4), poses, float(rms))


def _solve_fisheye(objs, imgs, size: ImageSize, init: _Fit | None, *, fix_principal_point: bool = False) -> _Fit:
    """``cv2.fisheye.calibrate`` with the starting guesses it needs and will not make itself.

    Without a guess it fails in its extrinsic initialisation on real lenses. We start from
    the principal point at the image centre and several focal lengths (equidistant lenses
    of 90° to 220° across the diagonal) and keep the best converged solution.
    """
    flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW | cv2.fisheye.CALIB_USE_INTRINSIC_GUESS
    if fix_principal_point:  # at the image centre, as OpenCV's pinhole solver does
        flags |= cv2.fisheye.CALIB_FIX_PRINCIPAL_POINT
    if init is not None:
        try:
            return _fisheye_once(objs, imgs, size, init.K.copy(), init.dist.copy().reshape(4, 1), flags)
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
    if best is None:
        raise CalibrationError(
            "the fisheye solver did not converge from any starting focal length "
            f"(OpenCV: {getattr(last_error, 'err', last_error)}); check that the views show a flat board "
            "and that the lens is really a fisheye (else use --model standard or rational)")
    return best


def _residuals(model, objs, imgs, fit: _Fit) -> list[np.ndarray]:
    return [img - _project(model, obj, pose, fit.K, fit.dist) for obj, img, pose in zip(objs, imgs, fit.poses)]


def _covariance(model, objs, fit: _Fit, residuals, free: np.ndarray, *, fix_aspect: bool) -> np.ndarray:
    """Covariance of [fx, fy, cx, cy, dist...] from the Gauss-Newton normal equations.

    The poses are eliminated with the Schur complement; sigma² is the residual variance
    with the degrees of freedom of the fit (2N - parameters). Fixed parameters get 0.
    """
    n_int = 4 + model.n_dist
    idx = np.nonzero(free)[0]
    A = np.zeros((len(idx), len(idx)))
    ssr = 0.0
    n_obs = 0
    for obj, pose, res in zip(objs, fit.poses, residuals):
        _, J_int, J_pose = _project(model, obj, pose, fit.K, fit.dist, jacobian=True)
        J_int = J_int[:, :n_int].copy()
        if fix_aspect:  # fx = a * fy: one focal parameter
            J_int[:, 1] += J_int[:, 0] * fit.K[0, 0] / fit.K[1, 1]
            J_int[:, 0] = 0.0
        Ji = J_int[:, idx]
        C = J_pose.T @ J_pose
        B = Ji.T @ J_pose
        try:
            A += Ji.T @ Ji - B @ np.linalg.solve(C, B.T)
        except np.linalg.LinAlgError:
            A += Ji.T @ Ji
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


def _pose_view(model, K, dist, obj, img) -> Pose | None:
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


def _refine_pose(model, K, dist, obj, img, pose: Pose) -> tuple[Pose, float]:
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


def _folds(n: int, k: int) -> list[np.ndarray]:
    k = max(2, min(k, n))
    return [np.arange(i, n, k) for i in range(k)]


def _crossvalidate(model, objs, imgs, size, options, full: _Fit):
    """k-fold: intrinsics from the other folds, each held-out view posed with them (:func:`_pose_view`).

    Each fold starts from the full solution. OpenCV re-poses every view from that start, and
    with a strongly distorted lens this can end in a worse minimum than the start itself
    (the full solution's own sum of squares over the training views bounds the fold's
    optimum); such a fold is solved again from scratch and the better fit kept.
    """
    n = len(objs)
    if n < 4:
        return None, None
    full_ssr = [float(np.sum(r**2)) for r in _residuals(model, objs, imgs, full)]
    sq, cnt, thetas = 0.0, 0, []
    for hold in _folds(n, options.holdout_folds):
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


def _coverage(points: np.ndarray, size: ImageSize, *, cells=(10, 10)) -> float:
    if len(points) == 0:
        return 0.0
    gx = np.clip((points[:, 0] + 0.5) / size.width * cells[0], 0, cells[0] - 1).astype(int)
    gy = np.clip((points[:, 1] + 0.5) / size.height * cells[1], 0, cells[1] - 1).astype(int)
    return len(set(zip(gx.tolist(), gy.tolist()))) / (cells[0] * cells[1])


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
    size = usable[0].image_size
    objs_all = [board.points_board[d.ids] for d in usable]
    imgs_all = [d.corners_px.astype(np.float64) for d in usable]
    inlier = [np.ones(len(d.ids), dtype=bool) for d in usable]
    view_used = np.ones(len(usable), dtype=bool)
    drop_reason: dict[int, str] = {}

    # Never drop more than 20 % of the views, nor below 3: with fewer views the "outlier" may be the truth.
    max_dropped = min(len(usable) // 5, len(usable) - 3)

    def solve_selection() -> _Fit:
        sel = np.nonzero(view_used)[0]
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
        sel = np.nonzero(view_used)[0]
        fit = solve_selection()
        # residuals of every corner of the used views (outliers included) under this fit
        res = {i: imgs_all[i] - _project(model, objs_all[i], fit.poses[k], fit.K, fit.dist) for k, i in enumerate(sel)}
        inl_sq = np.concatenate([np.sum(res[i][inlier[i]] ** 2, axis=1) for i in sel])
        sigma = math.sqrt(float(np.median(inl_sq)) / math.log(4.0))  # per-axis sigma of a 2-D Gaussian
        limit = max(options.corner_outlier_sigma * sigma, 0.3)
        changed = False
        n_far = {}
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
            for i in np.nonzero(~view_used)[0]:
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
    sel = np.nonzero(view_used)[0]
    objs = [objs_all[i][inlier[i]] for i in sel]
    imgs = [imgs_all[i][inlier[i]] for i in sel]
    residuals = _residuals(model, objs, imgs, fit)
    all_res = np.concatenate(residuals)
    rms = math.sqrt(float(np.mean(np.sum(all_res**2, axis=1))))

    say("estimating uncertainty")
    free = _free_intrinsics(options)
    cov = _covariance(model, objs, fit, residuals, free, fix_aspect=options.fix_aspect_ratio)
    formal_std = np.sqrt(np.clip(np.diag(cov), 0, None))
    say("cross-validating")
    holdout_rms, jack_std = _crossvalidate(model, objs, imgs, size, options, fit)
    if jack_std is not None:
        std = np.maximum(formal_std, np.where(np.concatenate([free[:4], free[4:]]), jack_std, 0.0))
        std_method = "max(formal, jackknife)"
    else:
        std, std_method = formal_std, "formal"
    K_std = np.zeros((3, 3))
    K_std[0, 0], K_std[1, 1], K_std[0, 2], K_std[1, 2] = std[:4]
    dist_std = std[4:]

    camera = CameraModel(size, model, fit.K, fit.dist)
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
            views.append(ViewResult(d.name, False, why, n_corners=len(d.ids),
                                    detector=d.detector, sharpness_px=d.sharpness_px,
                                    corners_px=d.corners_px if len(d.ids) else None, ids=d.ids if len(d.ids) else None))
            continue
        i = slot[j]
        if not view_used[i]:
            views.append(ViewResult(d.name, False, drop_reason.get(i), n_corners=len(d.ids), detector=d.detector,
                                    sharpness_px=d.sharpness_px, corners_px=d.corners_px, ids=d.ids,
                                    inlier=inlier[i]))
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
            extra = f"{n_out} corner(s) dropped as outliers (residual > {limit:.2f} px)"
            note = extra if note is None else f"{note}; {extra}"
        views.append(ViewResult(d.name, True, note, math.sqrt(float(np.mean(np.sum(r_in**2, axis=1)))),
                                len(d.ids), n_out, pose, tilt, d.detector, d.sharpness_px, d.corners_px, d.ids,
                                r_all, inlier[i]))
    pts = np.concatenate(used_points)
    coverage = _coverage(pts, size)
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
    smooth = _smooth_residuals(objs, residuals, board.min_spacing_m)
    reasons = _judge(camera, views, pts, all_res, rms, holdout_rms, K_std, tilts_arr, th, model, size,
                     n_images=len(detections), rejected=rejected, smooth=smooth)
    verdict = verdict_of(reasons)
    return MonoCalibration(camera, board, K_std, dist_std, rms, holdout_rms, tuple(views), coverage, tilt_spread,
                           verdict, tuple(reasons), std_method)


def _smooth_residuals(objs, residuals, spacing_m: float) -> tuple[float, float] | None:
    """(smooth, noise): RMS of the part of the residuals that is smooth across the board, and of the rest, px.

    Independent corner noise of variance s² per axis gives second differences along a row
    of board points, ``r_a - 2 r_b + r_c``, a variance of 6 s²; a smooth residual field (a
    lens model too weak, a board that is not flat) nearly cancels in them. So
    E|r_a - 2 r_b + r_c|² / 6 estimates the noise variance, and what is left of E|r|² the
    smooth part's. None when no three neighbouring points lie in a row.
    """
    second_sq = 0.0
    n_triples = 0
    total_sq = 0.0
    n_points = 0
    quantum = spacing_m / 1000
    for obj, res in zip(objs, residuals):
        xy = obj[:, :2]
        where = {tuple(k): j for j, k in enumerate(np.round(xy / quantum).astype(np.int64).tolist())}
        gap = np.linalg.norm(xy[:, None] - xy[None, :], axis=2)
        for a, b in zip(*np.nonzero(np.abs(gap - spacing_m) <= 0.01 * spacing_m)):
            c = where.get(tuple(np.round((2 * xy[b] - xy[a]) / quantum).astype(np.int64).tolist()))
            if c is not None and a < c:
                second_sq += float(np.sum((res[a] - 2 * res[b] + res[c]) ** 2))
                n_triples += 1
        total_sq += float(np.sum(res**2))
        n_points += len(res)
    if n_triples == 0:
        return None
    noise_sq = second_sq / (6 * n_triples)
    return math.sqrt(max(total_sq / n_points - noise_sq, 0.0)), math.sqrt(noise_sq)


def _judge(camera: CameraModel, views, pts, all_res, rms, holdout_rms, K_std, tilts, th: VerdictThresholds,
           model: LensModel, size: ImageSize, *, n_images: int,
           rejected: Sequence[tuple[np.ndarray, np.ndarray]] = (),
           smooth: tuple[float, float] | None = None) -> list[Reason]:
    """The plain-language findings behind the verdict.

    ``rejected`` holds, per view, its (N, 2) corners and an (N,) mask of those farther from
    the final model than the outlier limit (dropped views included); ``smooth`` is
    :func:`_smooth_residuals`' (smooth, noise) RMS pair.
    """
    R: list[Reason] = []
    used = [v for v in views if v.used]
    n = len(used)
    # 1. fit quality
    if rms > th.rms_usable_px:
        R.append(Reason("rms-high", Severity.PROBLEM,
                        f"reprojection RMS {rms:.2f} px is above {th.rms_usable_px:g} px: corners are not where the model "
                        "puts them (blur, a bent or badly printed board, wrong board spec, or a model too weak for the lens)"))
    elif rms > th.rms_good_px:
        R.append(Reason("rms-fair", Severity.WARNING,
                        f"reprojection RMS {rms:.2f} px is above {th.rms_good_px:g} px (acceptable up to "
                        f"{th.rms_usable_px:g} px; at 4K you may accept more with --rms-good/--rms-usable)"))
    # 2. number of views
    if n < th.recommended_views:
        R.append(Reason("few-views", Severity.WARNING,
                        f"only {n} views were usable; 10–20 views with the board at varied angles, distances and "
                        "positions are needed before the intrinsics can be trusted"))
    # 3. frontoparallel
    fx_rel = K_std[0, 0] / camera.fx
    p90 = float(np.percentile(tilts, 90)) if len(tilts) else 0.0
    if p90 < th.min_tilt_deg:
        sev = Severity.PROBLEM if fx_rel > th.max_focal_rel_std else Severity.WARNING
        R.append(Reason("frontoparallel", sev,
                        f"the board was nearly facing the camera in every view (90 % of views tilted less than "
                        f"{p90:.0f}°): the focal length is then poorly determined (fx ± {K_std[0, 0]:.1f} px, "
                        f"{100 * fx_rel:.1f} %); add views with the board tilted 30–45° left, right, up and down"))
    elif fx_rel > th.max_focal_rel_std:
        sev = Severity.PROBLEM if fx_rel > 5 * th.max_focal_rel_std else Severity.WARNING
        R.append(Reason("focal-uncertain", sev,
                        f"the focal length is uncertain: fx = {camera.fx:.1f} ± {K_std[0, 0]:.1f} px "
                        f"({100 * fx_rel:.1f} %); add views at other angles and distances"))
    # 4. coverage of the image corners
    c = th.corner_region
    w, h = size.cv
    regions = {"top-left": (0, 0), "top-right": (1, 0), "bottom-left": (0, 1), "bottom-right": (1, 1)}
    empty = []
    for name, (rx, ry) in regions.items():
        inx = pts[:, 0] < c * w if rx == 0 else pts[:, 0] > (1 - c) * w
        iny = pts[:, 1] < c * h if ry == 0 else pts[:, 1] > (1 - c) * h
        if not np.any(inx & iny):
            empty.append(name)
    if empty:
        R.append(Reason("corners-uncovered", Severity.WARNING,
                        f"no board corners reached the {', '.join(empty)} of the image: the distortion there is "
                        "extrapolated; add views with the board near those corners"))
    # 5. structured residuals
    # radii relative to the farthest corner from the principal point (at most the half diagonal):
    # a barrel or fisheye lens may never put a corner in the image corners
    cxy = np.array([camera.cx, camera.cy])
    rad_px = np.linalg.norm(pts - cxy, axis=1)
    r_ref = max(min(float(rad_px.max()), 0.5 * math.hypot(w, h)), 1.0)
    rad = rad_px / r_ref
    norms2 = np.sum(all_res**2, axis=1)
    inner, outer = rad < 0.5, rad > 0.75
    finding = None
    if outer.sum() >= 20 and inner.sum() >= 20:
        rin, rout = math.sqrt(float(norms2[inner].mean())), math.sqrt(float(norms2[outer].mean()))
        radial = np.sum(all_res[outer] * (pts[outer] - cxy), axis=1) / np.maximum(
            np.linalg.norm(pts[outer] - cxy, axis=1), 1e-9)
        t_stat = abs(radial.mean()) / (radial.std(ddof=1) / math.sqrt(len(radial)) + 1e-12)
        if (rout > 2.0 * rin and rout > 0.3) or (t_stat > 6 and abs(radial.mean()) > 0.15):
            finding = (f"residuals grow towards the edge of the image ({rout:.2f} px RMS beyond 75 % of the radius "
                       f"the corners reach, against {rin:.2f} px in the centre, mean radial {radial.mean():+.2f} px)")
    # the same misfit after the outlier rejection dropped it: the rejected corners are the ones
    # farthest from the principal point (a bad view near the edge looks alike; the advice is the same)
    n_in = n_in_far = n_out = n_out_far = 0
    for corners, far in rejected:
        r = np.linalg.norm(corners - cxy, axis=1) / r_ref
        n_in, n_in_far = n_in + int((r < 0.5).sum()), n_in_far + int((far & (r < 0.5)).sum())
        n_out, n_out_far = n_out + int((r > 0.75).sum()), n_out_far + int((far & (r > 0.75)).sum())
    n_far = sum(int(far.sum()) for _, far in rejected)
    rate_in, rate_out = n_in_far / max(n_in, 1), n_out_far / max(n_out, 1)
    if finding is None and n_far >= 10 and n_out_far >= 0.8 * n_far and rate_out > 5 * rate_in:
        finding = (f"{n_out_far} of the {n_far} corners that do not fit the model lie beyond 75 % of the radius the "
                   f"corners reach ({100 * rate_out:.0f} % of the corners there, {100 * rate_in:.0f} % in the centre) "
                   "and were dropped as outliers")
    if finding is None and smooth is not None and smooth[0] > max(0.2, smooth[1]):
        finding = (f"the residuals vary smoothly across the board: {smooth[0]:.2f} px RMS of them is shared by "
                   f"neighbouring corners, against {smooth[1]:.2f} px of corner noise (a board that is not flat "
                   "does this too)")
    if finding is not None:
        better = {"standard": "rational", "rational": "thin-prism", "thin-prism": "tilted"}.get(model.value)
        hint = f"; try --model {better}" if better else ""
        R.append(Reason("residuals-structured", Severity.WARNING,
                        f"{finding}: the distortion model is too weak for this lens{hint}"))
    # 6. blur
    blurred = [v for v in used if v.sharpness_px is not None and v.sharpness_px > th.blur_limit_px]
    if blurred:
        names = ", ".join(_basename(v.name) for v in blurred[:5]) + (" …" if len(blurred) > 5 else "")
        R.append(Reason("blurred-views", Severity.WARNING,
                        f"{len(blurred)} view(s) are blurred (edge width above {th.blur_limit_px:g} px): {names}; "
                        "hold the board still, use more light or a shorter exposure"))
    # 7. over-fitting
    if holdout_rms is not None and holdout_rms > th.holdout_ratio * rms and holdout_rms - rms > 0.05:
        sev = Severity.PROBLEM if holdout_rms > 3 * rms else Severity.WARNING
        R.append(Reason("overfit", sev,
                        f"on views left out of the fit the RMS is {holdout_rms:.2f} px against {rms:.2f} px on the views "
                        "fitted: the model is over-fitted to too few views; add views or use a simpler model"))
    if holdout_rms is None:
        R.append(Reason("no-holdout", Severity.WARNING,
                        "too few views to cross-validate: nothing checks the intrinsics on views they were not fitted to"))
    # 8. dropped material (information)
    dropped = [v for v in views if not v.used]
    if dropped:
        R.append(Reason("views-skipped", Severity.INFO,
                        f"{len(dropped)} of {n_images} images were not used (see views for each reason)"))
    n_out = sum(v.n_outliers for v in used)
    if n_out:
        R.append(Reason("corners-dropped", Severity.INFO, f"{n_out} corner(s) were dropped as outliers"))
    exif = [v for v in views if v.reason and "EXIF" in v.reason]
    if exif:
        R.append(Reason("exif-orientation", Severity.INFO,
                        f"{len(exif)} image(s) carry an EXIF rotation that was not applied: the calibration is for the "
                        "pixels as stored; rotate images the same way before using this camera file on them"))
    if not R or all(r.severity is Severity.INFO for r in R):
        R.insert(0, Reason("ok", Severity.INFO,
                           f"RMS {rms:.2f} px" + (f", held-out {holdout_rms:.2f} px" if holdout_rms else "")
                           + f" over {n} views covering {100 * _coverage(pts, size):.0f} % of the image"))
    return R


def _basename(name: str) -> str:
    return os.path.basename(name)
