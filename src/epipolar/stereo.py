"""Stereo rigs: the rig value type and stereo calibration results (the solver follows).

A :class:`StereoRig` is two cameras and ``right_from_left``. A :class:`StereoCalibration`
is a rig with the evidence for trusting it: RMS, epipolar error, rectified vertical
error, per-pair results, depth uncertainty versus range, a verdict and its reasons.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .calibration import MonoCalibration
from .camera import CameraModel
from .geometry import Pose
from .quality import Reason, Verdict
from .rectification import Rectification


def skew(v) -> np.ndarray:
    """The cross-product matrix ``[v]x`` of a 3-vector."""
    x, y, z = np.asarray(v, dtype=np.float64).reshape(3)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


@dataclass(frozen=True)
class StereoRig:
    """Two calibrated cameras and the pose between them.

    Attributes
    ----------
    left, right : CameraModel
    right_from_left : Pose
        Maps points in the left camera frame to the right camera frame (OpenCV's R, T
        from ``stereoCalibrate``), metres.
    """

    left: CameraModel
    right: CameraModel
    right_from_left: Pose

    @property
    def baseline_m(self) -> float:
        """Distance between the optical centres, metres."""
        return float(np.linalg.norm(self.right_from_left.t))

    @property
    def E(self) -> np.ndarray:
        """Essential matrix: ``x_right^T E x_left = 0`` for normalised coordinates."""
        return skew(self.right_from_left.t) @ self.right_from_left.R

    @property
    def F(self) -> np.ndarray:
        """Fundamental matrix for undistorted pixel coordinates: ``u_right^T F u_left = 0``."""
        F = np.linalg.inv(self.right.K).T @ self.E @ np.linalg.inv(self.left.K)
        return F / np.linalg.norm(F)


@dataclass(frozen=True)
class ErrorStats:
    """Summary of an error distribution, pixels."""

    mean: float
    median: float
    p95: float
    max: float

    @classmethod
    def of(cls, values) -> ErrorStats:
        v = np.abs(np.asarray(values, dtype=np.float64).ravel())
        if v.size == 0:
            return cls(float("nan"), float("nan"), float("nan"), float("nan"))
        return cls(float(v.mean()), float(np.median(v)), float(np.percentile(v, 95)), float(v.max()))

    def to_dict(self) -> dict:
        return {"mean": self.mean, "median": self.median, "p95": self.p95, "max": self.max}


@dataclass(frozen=True)
class PairResult:
    """What happened to one image pair in a stereo calibration.

    Attributes
    ----------
    left_name, right_name : str
    used : bool
    reason : str or None
        Why it was not used (board missing in one view, pose disagrees with the rest, ...).
    rms_px : float or None
        Stereo reprojection RMS of this pair (both views).
    epipolar_error_px : float or None
        Mean distance of this pair's corners to their partners' epipolar lines.
    vertical_error_px : float or None
        Median |Δy| of this pair's corners after rectification.
    right_from_left : Pose or None
        The relative pose implied by this pair alone (from its two board poses).
    n_points : int
        Board points seen in both views.
    """

    left_name: str
    right_name: str
    used: bool
    reason: str | None = None
    rms_px: float | None = None
    epipolar_error_px: float | None = None
    vertical_error_px: float | None = None
    right_from_left: Pose | None = None
    n_points: int = 0


@dataclass(frozen=True)
class DepthUncertainty:
    """One standard deviation of depth at a range, metres.

    ``sigma_m`` combines the disparity noise (``disparity_sigma_px``) with the calibration's
    own uncertainty in focal length and baseline.
    """

    range_m: float
    sigma_m: float
    sigma_disparity_m: float
    sigma_calibration_m: float
    disparity_px: float


@dataclass(frozen=True)
class StereoCalibration:
    """A calibrated stereo rig with the evidence for trusting it.

    Attributes
    ----------
    rig : StereoRig
    left_calibration, right_calibration : MonoCalibration or None
        The mono calibrations that started the solve (None when given as fixed files).
    rms_px : float
        Stereo reprojection RMS over both views of the pairs used.
    epipolar_error_px : ErrorStats
        Distance of each undistorted corner to the epipolar line of its partner.
    vertical_error_px : ErrorStats
        |Δy| (|Δx| for vertical rigs) between matching corners after rectification.
    rectification : Rectification
    pairs : tuple of PairResult
    baseline_std_m : float
        One standard deviation of the baseline length.
    rotation_std_deg : float
        One standard deviation of the relative rotation angle.
    depth_uncertainty : tuple of DepthUncertainty
    disparity_sigma_px : float
        Disparity noise assumed in ``depth_uncertainty``.
    verdict : Verdict
    reasons : tuple of Reason
    intrinsics_mode : str
        The :class:`IntrinsicsMode` the solve used (``fixed`` for given cameras).
    std_method : str
        How ``baseline_std_m``/``rotation_std_deg`` (and the calibration part of
        ``depth_uncertainty``) were obtained: ``jackknife`` re-solves the rig with groups of
        pairs left out (up to 10 groups) and takes the delete-a-group jackknife spread;
        ``pair-spread`` (fallback, fewer than 4 pairs) is the scatter of the per-pair relative
        poses divided by sqrt(n).
    pose_spread_deg, pose_spread_m : float
        That scatter itself (RMS over the pairs used): rotation, degrees; translation, metres.
    pose_spread_ratio : float
        The same scatter against the per-pair formal (PnP) noise: the robust RMS of the
        Mahalanobis distances per degree of freedom; about 1 for ideal data.
    """

    rig: StereoRig
    left_calibration: MonoCalibration | None
    right_calibration: MonoCalibration | None
    rms_px: float
    epipolar_error_px: ErrorStats
    vertical_error_px: ErrorStats
    rectification: Rectification
    pairs: tuple[PairResult, ...]
    baseline_std_m: float
    rotation_std_deg: float
    depth_uncertainty: tuple[DepthUncertainty, ...]
    disparity_sigma_px: float
    verdict: Verdict
    reasons: tuple[Reason, ...] = field(default_factory=tuple)
    intrinsics_mode: str = "fixed"
    std_method: str = "pair-spread"
    pose_spread_deg: float = 0.0
    pose_spread_m: float = 0.0
    pose_spread_ratio: float = float("nan")

    @property
    def E(self) -> np.ndarray:
        return self.rig.E

    @property
    def F(self) -> np.ndarray:
        return self.rig.F

    @property
    def n_used(self) -> int:
        return sum(p.used for p in self.pairs)


# =========================================================================================
# The solver
# =========================================================================================

import enum
import logging
import math
from collections.abc import Callable, Sequence

import cv2
from scipy.optimize import least_squares

from .board import Board
from .calibration import CalibrationOptions, calibrate_camera
from .calibration import _pinhole_flags as mono_flags
from .camera import ImageSize, LensModel
from .detection import Detection
from .errors import CalibrationError, InputError
from .geometry import as_points
from .quality import Severity, verdict_of
from .rectification import rectified_offsets, rectify_calibrated, rectify_points

log = logging.getLogger(__name__)


class IntrinsicsMode(enum.StrEnum):
    """What the stereo solve may do to the two cameras' intrinsics.

    ``fixed``: keep the mono (or given) cameras; only the rig pose and the board poses are
    estimated (OpenCV's ``CALIB_FIX_INTRINSIC``). ``refine``: start from the mono cameras and
    refine both with everything else in one joint solve (``CALIB_USE_INTRINSIC_GUESS``).
    ``same-focal``: like ``refine``, with one focal length shared by both cameras
    (``CALIB_SAME_FOCAL_LENGTH``; only for two copies of the same camera and lens).
    """

    FIXED = "fixed"
    REFINE = "refine"
    SAME_FOCAL = "same-focal"


@dataclass(frozen=True)
class StereoThresholds:
    """The numbers behind the stereo verdict (pixels, degrees, fractions).

    ``rms_good_px``/``rms_usable_px``: stereo reprojection RMS over both views.
    ``epipolar_good_px``/``epipolar_usable_px``: mean distance of corners to their epipolar
    lines. ``vertical_good_px``/``vertical_usable_px``: median rectified |Δy|; the 95th
    percentile may be ``vertical_p95_factor`` times larger (0.15 px corner noise gives a
    95th percentile of about 0.45 px on pinhole rigs and 0.75 px on fisheye rigs, whose
    rectification stretches the periphery). ``recommended_pairs``: fewer is
    a warning. ``pose_spread_ratio``/``pose_spread_ratio_poor``: scatter of the per-pair
    relative poses against their formal noise (1 for perfect corners; the OpenCV sample,
    a good rig, gives 2.3 because real corner errors are not independent) above which the
    rig is called not rigid (warning) or broken (problem). ``intrinsics_moved_sigma``:
    how many mono standard deviations the stereo solve may move fx, cx or cy.
    """

    rms_good_px: float = 0.5
    rms_usable_px: float = 1.0
    epipolar_good_px: float = 0.5
    epipolar_usable_px: float = 1.0
    vertical_good_px: float = 0.25
    vertical_usable_px: float = 1.0
    vertical_p95_factor: float = 4.0
    recommended_pairs: int = 10
    pose_spread_ratio: float = 5.0
    pose_spread_ratio_poor: float = 25.0
    intrinsics_moved_sigma: float = 3.0


def _positive(value, name: str, *, allow_zero: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        raise InputError(f"{name}: expected a {'non-negative' if allow_zero else 'positive'} number, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class StereoOptions:
    """How to calibrate a stereo rig.

    Attributes
    ----------
    model : LensModel
        Lens model of both cameras (``fisheye`` uses ``cv2.fisheye`` throughout).
    intrinsics : IntrinsicsMode
        ``refine`` by default, chosen by measurement. On synthetic rigs (0.15 px noise, 12
        seeds) it recovers the rotation to 0.036° RMS and the baseline to 0.17 mm (std)
        where ``fixed`` gives 0.31° and 0.89 mm: with fixed intrinsics the mono errors go
        straight into R and t. On the OpenCV sample it gives a stereo RMS of 0.193 px
        against 0.194 px (13 pairs each), on the fisheye set 0.338 px on 26 pairs against
        0.407 px on 27. ``intrinsics-moved`` reports when it moves a camera beyond its mono
        uncertainty (on a broken set, such as unsynchronised webcams, it can wander far).
        ``same-focal`` raised the sample's RMS to 0.26 px (its cameras differ by 4 px in
        focal length): use it only for matched cameras. Given cameras
        (``left_camera``/``right_camera``) are always kept fixed.
    alpha : float
        Rectification's free scaling, 0 (valid pixels only) to 1 (all source pixels).
    expect_baseline_m : float or None
        The baseline you built, metres; a solved baseline off by more than
        ``baseline_tolerance`` (a fraction) is a problem.
    pair_outlier_factor : float
        Each pair's own relative pose (from its two board poses) is compared with the
        median pose of all pairs, as a Mahalanobis distance under the pair's formal PnP
        noise (so that a pair whose board was far or frontoparallel is not blamed for its
        larger noise). A pair further than this multiple of the median pair's distance is
        dropped and the solve repeats. For ideal corners 3x the median is already beyond
        the 1e-8 tail; real corners have heavier tails: the worst pair of the OpenCV
        sample, a good set, sits at 3.4x, as do the worst of the fisheye and webcam sets,
        so the limit is 4x and the pair-RMS rule below catches the rest.
    pair_rotation_floor_deg, pair_translation_floor : float
        A pair whose deviation is below both floors is never dropped for its pose:
        rotation in degrees, translation as a fraction of the baseline.
    pair_rms_factor : float
        A pair whose stereo RMS exceeds this multiple of the median pair (and 0.5 px) is
        dropped.
    max_dropped_fraction : float
        Never drop more than this fraction of the pairs, nor below 3.
    disparity_sigma_px : float
        Disparity noise assumed by the depth-uncertainty table: 0.25 px, a typical
        sub-pixel block matcher on a textured scene (an assumption, not a measurement).
    ranges_m : tuple of float
        Ranges of the depth-uncertainty table, metres.
    thresholds : StereoThresholds
    mono : CalibrationOptions or None
        Options of the two mono calibrations that start the solve (default:
        ``CalibrationOptions(model=model)``); their model must be ``model``.

    Raises
    ------
    InputError
        On an out-of-range number, an empty range table or a mono model that differs.
    """

    model: LensModel = LensModel.STANDARD
    intrinsics: IntrinsicsMode = IntrinsicsMode.REFINE
    alpha: float = 0.0
    expect_baseline_m: float | None = None
    baseline_tolerance: float = 0.05
    pair_outlier_factor: float = 4.0
    pair_rotation_floor_deg: float = 0.1
    pair_translation_floor: float = 0.01
    pair_rms_factor: float = 3.0
    max_dropped_fraction: float = 0.2
    disparity_sigma_px: float = 0.25
    ranges_m: tuple[float, ...] = (1.0, 2.0, 3.0, 5.0, 10.0)
    thresholds: StereoThresholds = field(default_factory=StereoThresholds)
    mono: CalibrationOptions | None = None

    def __post_init__(self) -> None:
        model = self.model if isinstance(self.model, LensModel) else LensModel.parse(self.model)
        object.__setattr__(self, "model", model)
        try:
            object.__setattr__(self, "intrinsics", IntrinsicsMode(self.intrinsics))
        except ValueError:
            raise InputError(f"intrinsics: expected one of {', '.join(m.value for m in IntrinsicsMode)}, "
                             f"got {self.intrinsics!r}") from None
        if not (isinstance(self.alpha, (int, float)) and 0.0 <= self.alpha <= 1.0):
            raise InputError(f"alpha: must be between 0 and 1, got {self.alpha!r}")
        if self.expect_baseline_m is not None:
            _positive(self.expect_baseline_m, "expect_baseline_m")
        for name in ("baseline_tolerance", "pair_outlier_factor", "pair_rms_factor", "disparity_sigma_px"):
            _positive(getattr(self, name), name)
        for name in ("pair_rotation_floor_deg", "pair_translation_floor"):
            _positive(getattr(self, name), name, allow_zero=True)
        if not 0.0 <= self.max_dropped_fraction < 1.0:
            raise InputError(f"max_dropped_fraction: must be in [0, 1), got {self.max_dropped_fraction!r}")
        ranges = tuple(_positive(r, "ranges_m") for r in np.atleast_1d(np.asarray(self.ranges_m, dtype=object)))
        if not ranges:
            raise InputError("ranges_m: give at least one range, metres")
        object.__setattr__(self, "ranges_m", ranges)
        mono = self.mono if self.mono is not None else CalibrationOptions(model=model)
        if mono.model is not model:
            raise InputError(f"mono: its model is {mono.model}, the stereo model is {model}; use the same model")
        object.__setattr__(self, "mono", mono)


# --- projection with Jacobians -----------------------------------------------------------

def _n_intr(model: LensModel) -> int:
    return 4 + model.n_dist


def _project_jac(model: LensModel, obj: np.ndarray, rvec: np.ndarray, tvec: np.ndarray, intr: np.ndarray):
    """Pixels (N, 2) and Jacobians: (2N, 6) wrt [rvec, tvec] and (2N, 4+n) wrt [fx fy cx cy dist]."""
    K = np.array([[intr[0], 0.0, intr[2]], [0.0, intr[1], intr[3]], [0.0, 0.0, 1.0]])
    dist = intr[4:]
    if model is LensModel.FISHEYE:
        px, J = cv2.fisheye.projectPoints(obj.reshape(-1, 1, 3), rvec.reshape(3, 1), tvec.reshape(3, 1), K,
                                          dist.reshape(4, 1))
        return px.reshape(-1, 2), J[:, 8:14], J[:, :8]  # columns f(2) c(2) k(4) om(3) T(3) alpha
    px, J = cv2.projectPoints(obj.reshape(-1, 1, 3), rvec.reshape(3, 1), tvec.reshape(3, 1), K, dist)
    return px.reshape(-1, 2), J[:, :6], J[:, 6:10 + len(dist)]


def _intr_of(camera: CameraModel) -> np.ndarray:
    return np.concatenate([[camera.fx, camera.fy, camera.cx, camera.cy], camera.dist])


def _camera_of(template: CameraModel, intr: np.ndarray) -> CameraModel:
    K = np.array([[intr[0], 0.0, intr[2]], [0.0, intr[1], intr[3]], [0.0, 0.0, 1.0]])
    return CameraModel(template.image_size, template.model, K, intr[4:].copy())


def _pose_vec(pose: Pose) -> np.ndarray:
    return np.concatenate([pose.rvec, pose.t])


def _vec_pose(v: np.ndarray) -> Pose:
    return Pose.from_rvec_tvec(v[:3], v[3:6])


def _compose_jac(board_vec: np.ndarray, rig_vec: np.ndarray):
    """``right_from_board = rig @ left_from_board`` as a 6-vector, and its 6x6 Jacobians."""
    r3, t3, dr3dr1, dr3dt1, dr3dr2, dr3dt2, dt3dr1, dt3dt1, dt3dr2, dt3dt2 = cv2.composeRT(
        board_vec[:3].reshape(3, 1), board_vec[3:].reshape(3, 1), rig_vec[:3].reshape(3, 1), rig_vec[3:].reshape(3, 1))
    d_board = np.block([[dr3dr1, dr3dt1], [dt3dr1, dt3dt1]])
    d_rig = np.block([[dr3dr2, dr3dt2], [dt3dr2, dt3dt2]])
    return np.concatenate([r3.ravel(), t3.ravel()]), d_board, d_rig


@dataclass
class _Pairs:
    """The board points of the usable pairs, in both views."""

    index: list[int]            # position of each pair in the input sequences
    objs: list[np.ndarray]      # (N, 3) board points seen in both views
    left_px: list[np.ndarray]   # (N, 2)
    right_px: list[np.ndarray]  # (N, 2)


@dataclass
class _Solve:
    left: CameraModel
    right: CameraModel
    right_from_left: Pose
    left_from_board: list[Pose]


def _bundle(model: LensModel, objs, lpx, rpx, left: CameraModel, right: CameraModel, rig: Pose,
            poses: list[Pose], *, free_left: np.ndarray, free_right: np.ndarray, same_focal: bool,
            solve_rig: bool = True) -> _Solve:
    """Joint Levenberg–Marquardt over intrinsics, rig pose and board poses (pixel residuals).

    Used for fisheye rigs, where ``cv2.fisheye.stereoCalibrate`` (OpenCV 5.1) needs the same
    number of points in every pair, asserts on any residual above 50 px, and fails on the
    fisheye test set ("total number of matrix elements is not divisible by the new number
    of rows") as soon as its pair 20 is included; also used to pose boards with a fixed rig.
    The board poses are eliminated with the Schur complement, so each iteration costs a
    few small solves. ``free_left``/``free_right`` mask [fx fy cx cy dist...];
    ``same_focal`` ties the right camera's fx, fy to the left's.
    """
    n_int = _n_intr(model)
    n = len(objs)
    # column of each global parameter (intrinsics, then rig), -1 where fixed
    col_left = np.full(n_int, -1)
    col_left[free_left] = np.arange(int(free_left.sum()))
    k = int(free_left.sum())
    fr = free_right.copy()
    if same_focal:
        fr[:2] = False
    col_right = np.full(n_int, -1)
    col_right[fr] = k + np.arange(int(fr.sum()))
    if same_focal:
        col_right[:2] = col_left[:2]
    k += int(fr.sum())
    col_rig = k
    n_glob = k + (6 if solve_rig else 0)
    il0, ir0 = _intr_of(left), _intr_of(right)
    if same_focal:
        ir0[:2] = il0[:2]
    rig0 = _pose_vec(rig)
    g = np.zeros(n_glob)
    g[col_left[col_left >= 0]] = il0[col_left >= 0]
    g[col_right[fr]] = ir0[fr]
    if solve_rig:
        g[col_rig:col_rig + 6] = rig0
    p = np.array([_pose_vec(q) for q in poses]).reshape(n, 6)

    def unpack(g):
        il, ir = il0.copy(), ir0.copy()
        il[col_left >= 0] = g[col_left[col_left >= 0]]
        ir[col_right >= 0] = g[col_right[col_right >= 0]]
        return il, ir, (g[col_rig:col_rig + 6] if solve_rig else rig0)

    def pair(i, il, ir, rv, pv, jac):
        px_l, Jp_l, Ji_l = _project_jac(model, objs[i], pv[:3], pv[3:], il)
        rvec_r, d_board, d_rig = _compose_jac(pv, rv)
        px_r, Jp_r, Ji_r = _project_jac(model, objs[i], rvec_r[:3], rvec_r[3:], ir)
        r = np.concatenate([(px_l - lpx[i]).ravel(), (px_r - rpx[i]).ravel()])
        if not jac:
            return r
        m = 2 * len(objs[i])
        Jg = np.zeros((2 * m, n_glob))
        for j in range(n_int):
            if col_left[j] >= 0:
                Jg[:m, col_left[j]] += Ji_l[:, j]
            if col_right[j] >= 0:
                Jg[m:, col_right[j]] += Ji_r[:, j]
        if solve_rig:
            Jg[m:, col_rig:col_rig + 6] = Jp_r @ d_rig
        Jl = np.vstack([Jp_l, Jp_r @ d_board])
        return r, Jg, Jl

    def cost(g, p):
        il, ir, rv = unpack(g)
        return sum(float(np.sum(pair(i, il, ir, rv, p[i], False) ** 2)) for i in range(n))

    lam = 1e-3
    current = cost(g, p)
    for _ in range(200):
        il, ir, rv = unpack(g)
        A = np.zeros((n_glob, n_glob))
        a = np.zeros(n_glob)
        Bs, Cs, cs = [], [], []
        for i in range(n):
            r, Jg, Jl = pair(i, il, ir, rv, p[i], True)
            A += Jg.T @ Jg
            a -= Jg.T @ r
            Bs.append(Jg.T @ Jl)
            Cs.append(Jl.T @ Jl)
            cs.append(-Jl.T @ r)
        improved = False
        while lam < 1e12:
            damp_A = A + lam * np.diag(np.maximum(np.diag(A), 1e-12))
            S, s = damp_A.copy(), a.copy()
            Cinv = []
            for B, C, c in zip(Bs, Cs, cs):
                Ci = np.linalg.inv(C + lam * np.diag(np.maximum(np.diag(C), 1e-12)))
                Cinv.append(Ci)
                S -= B @ Ci @ B.T
                s -= B @ Ci @ c
            try:
                dg = np.linalg.solve(S, s) if n_glob else np.zeros(0)
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            dp = np.array([Ci @ (c - B.T @ dg) for B, Ci, c in zip(Bs, Cinv, cs)]).reshape(n, 6)
            trial = cost(g + dg, p + dp)
            if np.isfinite(trial) and trial < current:
                gain = current - trial
                g, p, current = g + dg, p + dp, trial
                lam = max(lam / 10, 1e-12)
                improved = True
                break
            lam *= 10
        if not improved or gain <= 1e-12 * max(current, 1e-300):
            break
    il, ir, rv = unpack(g)
    return _Solve(_camera_of(left, il), _camera_of(right, ir), _vec_pose(rv), [_vec_pose(q) for q in p])


# --- board poses ---------------------------------------------------------------------------

def _pnp(camera: CameraModel, obj: np.ndarray, px: np.ndarray) -> Pose | None:
    """``cam_from_board`` of one view with fixed intrinsics, minimising the pixel error."""
    try:
        if camera.is_fisheye:
            ok, rvec, tvec = cv2.fisheye.solvePnP(obj.reshape(-1, 1, 3), px.reshape(-1, 1, 2), camera.K,
                                                  camera.dist.reshape(4, 1))
        else:
            ok, rvec, tvec = cv2.solvePnP(obj, px, camera.K, camera.dist, flags=cv2.SOLVEPNP_ITERATIVE)
    except cv2.error:
        return None
    if not ok or not np.all(np.isfinite(rvec)) or not np.all(np.isfinite(tvec)):
        return None
    if not camera.is_fisheye:
        rvec, tvec = cv2.solvePnPRefineLM(obj, px, camera.K, camera.dist, rvec.copy(), tvec.copy())
        return Pose.from_rvec_tvec(rvec, tvec)
    # cv2.fisheye.solvePnP minimises the error of normalised points; finish on the pixel error
    model = camera.model
    intr = _intr_of(camera)

    def fun(v):
        return (_project_jac(model, obj, v[:3], v[3:], intr)[0] - px).ravel()

    def jac(v):
        return _project_jac(model, obj, v[:3], v[3:], intr)[1]

    sol = least_squares(fun, np.concatenate([rvec.ravel(), tvec.ravel()]), jac=jac, method="lm", xtol=1e-12,
                        ftol=1e-12, gtol=1e-12, max_nfev=100)
    return _vec_pose(sol.x)


def _residuals(camera: CameraModel, obj: np.ndarray, px: np.ndarray, cam_from_board: Pose) -> np.ndarray:
    return px - camera.project_from(obj, cam_from_board)


# --- the OpenCV pinhole solve ----------------------------------------------------------------

def _pinhole_flags(mode: IntrinsicsMode, mono: CalibrationOptions) -> int:
    if mode is IntrinsicsMode.FIXED:
        return cv2.CALIB_FIX_INTRINSIC | mono.model.cv_flags
    flags = cv2.CALIB_USE_INTRINSIC_GUESS | mono_flags(mono)  # the mono constraints hold in the joint solve
    if mode is IntrinsicsMode.SAME_FOCAL:
        flags |= cv2.CALIB_SAME_FOCAL_LENGTH
    return flags


def _free_mask(model: LensModel, mode: IntrinsicsMode, mono: CalibrationOptions) -> np.ndarray:
    free = np.full(_n_intr(model), mode is not IntrinsicsMode.FIXED)
    if mode is not IntrinsicsMode.FIXED and mono.fix_principal_point:
        free[2:4] = False
    return free


def _solve_stereo(pairs: _Pairs, left: CameraModel, right: CameraModel, mode: IntrinsicsMode,
                  mono: CalibrationOptions, rig0: Pose, poses0: list[Pose]) -> _Solve:
    model = left.model
    if model is LensModel.FISHEYE:
        free = _free_mask(model, mode, mono)
        return _bundle(model, pairs.objs, pairs.left_px, pairs.right_px, left, right, rig0, poses0,
                       free_left=free, free_right=free.copy(), same_focal=mode is IntrinsicsMode.SAME_FOCAL)
    flags = _pinhole_flags(mode, mono)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    try:
        out = cv2.stereoCalibrateExtended(
            [o.astype(np.float32) for o in pairs.objs], [p.astype(np.float32) for p in pairs.left_px],
            [p.astype(np.float32) for p in pairs.right_px], left.K.copy(), left.dist.copy(), right.K.copy(),
            right.dist.copy(), left.image_size.cv, None, None, flags=flags, criteria=crit)
    except cv2.error as exc:
        raise CalibrationError(f"OpenCV's stereo calibration failed: {exc.err}") from None
    _, K1, D1, K2, D2, R, T, _, _, rvecs, tvecs, _ = out
    n = left.model.n_dist
    cam_l = CameraModel(left.image_size, model, K1, np.asarray(D1).ravel()[:n])
    cam_r = CameraModel(right.image_size, model, K2, np.asarray(D2).ravel()[:n])
    return _Solve(cam_l, cam_r, Pose(R, T), [Pose.from_rvec_tvec(r, t) for r, t in zip(rvecs, tvecs)])


# --- per-pair relative poses and their consensus ---------------------------------------------

def _relative_poses(pairs: _Pairs, left: CameraModel, right: CameraModel, *, with_cov: bool = False):
    """Each pair's own ``right_from_left`` (from its two PnP board poses), None where PnP fails.

    With ``with_cov``, also the formal 6x6 covariance of each (or None).
    """
    out, covs = [], []
    for o, a, b in zip(pairs.objs, pairs.left_px, pairs.right_px):
        pl, pr = _pnp(left, o, a), _pnp(right, o, b)
        if pl is None or pr is None:
            out.append(None)
            covs.append(None)
            continue
        out.append(pr @ pl.inverse())
        if with_cov:
            covs.append(_relative_pose_cov(pl, pr, _pose_cov(left, o, a, pl), _pose_cov(right, o, b, pr)))
    return (out, covs) if with_cov else out


def _median_pose(poses: Sequence[Pose]) -> Pose:
    """Component-wise median of rotation vectors and translations (as OpenCV initialises R, T)."""
    rv = np.median(np.array([p.rvec for p in poses]), axis=0)
    t = np.median(np.array([p.t for p in poses]), axis=0)
    return Pose.from_rvec_tvec(rv, t)


def _deviation(pose: Pose, centre: Pose) -> tuple[float, float]:
    """Rotation angle (degrees) and translation distance (metres) between two relative poses."""
    return math.degrees(Pose(pose.R @ centre.R.T, np.zeros(3)).angle), float(np.linalg.norm(pose.t - centre.t))


def _mahalanobis(pose: Pose | None, centre: Pose, cov: np.ndarray | None) -> float:
    """Distance of a pair's relative pose from the consensus in units of its own formal noise."""
    if pose is None or cov is None:
        return float("inf")
    v = np.concatenate([Pose(pose.R @ centre.R.T, np.zeros(3)).rvec, pose.t - centre.t])
    try:
        return math.sqrt(max(float(v @ np.linalg.solve(cov, v)), 0.0))
    except np.linalg.LinAlgError:
        return float("inf")


def _pose_cov(camera: CameraModel, obj: np.ndarray, px: np.ndarray, cam_from_board: Pose) -> np.ndarray:
    """Formal 6x6 covariance of a PnP pose, as (rotation applied on the left, translation).

    sigma² is the view's residual variance (2N - 6 degrees of freedom).
    """
    pred, Jp, _ = _project_jac(camera.model, obj, cam_from_board.rvec, cam_from_board.t, _intr_of(camera))
    r = (px - pred).ravel()
    zero = np.zeros((3, 1))
    d_left = cv2.composeRT(cam_from_board.rvec.reshape(3, 1), zero, zero, zero)[4]  # d rvec / d omega
    J = np.hstack([Jp[:, :3] @ d_left, Jp[:, 3:]])
    sigma2 = float(r @ r) / max(len(r) - 6, 1)
    try:
        return sigma2 * np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        return np.full((6, 6), np.inf)


def _relative_pose_cov(left_from_board: Pose, right_from_board: Pose, cov_left: np.ndarray,
                       cov_right: np.ndarray) -> np.ndarray:
    """First-order covariance of ``right_from_board @ inverse(left_from_board)``.

    With left perturbations (omega, tau) of both board poses, the relative pose moves by
    omega_rel = omega_r - R omega_l and tau_rel = tau_r - R tau_l + [R t_l]x omega_rel.
    """
    R = right_from_board.R @ left_from_board.R.T
    a = skew(R @ left_from_board.t)
    M_l = np.zeros((6, 6))
    M_l[:3, :3] = -R
    M_l[3:, :3] = -a @ R
    M_l[3:, 3:] = -R
    M_r = np.eye(6)
    M_r[3:, :3] = a
    return M_l @ cov_left @ M_l.T + M_r @ cov_right @ M_r.T


_CHI2_6_MEDIAN = 5.348  # median of the chi-square distribution with 6 degrees of freedom


# --- quality figures ------------------------------------------------------------------------

def _epipolar_distances(rig: StereoRig, left_px: np.ndarray, right_px: np.ndarray) -> np.ndarray:
    """Distances (2N,) of each corner to its partner's epipolar line, both images, pixels.

    Pinhole: point-to-line distance in undistorted pixels (``F``). Fisheye: the angle between
    a corner's ray and its partner's epipolar plane, times the focal length (undistorted
    pixels of a fisheye grow without bound towards 90°).
    """
    xl, xr = rig.left.normalize(left_px), rig.right.normalize(right_px)
    hl = np.column_stack([xl, np.ones(len(xl))])
    hr = np.column_stack([xr, np.ones(len(xr))])
    if rig.left.is_fisheye:
        E = rig.E
        rl = hl / np.linalg.norm(hl, axis=1, keepdims=True)
        rr = hr / np.linalg.norm(hr, axis=1, keepdims=True)
        n_r = rl @ E.T
        n_l = rr @ E
        ang_r = np.arcsin(np.clip(np.abs(np.sum(rr * n_r, axis=1)) / np.linalg.norm(n_r, axis=1), 0, 1))
        ang_l = np.arcsin(np.clip(np.abs(np.sum(rl * n_l, axis=1)) / np.linalg.norm(n_l, axis=1), 0, 1))
        f_l = math.sqrt(rig.left.fx * rig.left.fy)
        f_r = math.sqrt(rig.right.fx * rig.right.fy)
        return np.concatenate([ang_r * f_r, ang_l * f_l])
    F = rig.F
    ul, ur = hl @ rig.left.K.T, hr @ rig.right.K.T
    line_r = ul @ F.T
    line_l = ur @ F
    d_r = np.abs(np.sum(ur * line_r, axis=1)) / np.hypot(line_r[:, 0], line_r[:, 1])
    d_l = np.abs(np.sum(ul * line_l, axis=1)) / np.hypot(line_l[:, 0], line_l[:, 1])
    return np.concatenate([d_r, d_l])


def check_rectification(rig: StereoRig, left_px, right_px, *, rect: Rectification | None = None) -> ErrorStats:
    """Rectified vertical error of matching points: the direct test of a rig's rectification.

    Parameters
    ----------
    rig : StereoRig
    left_px, right_px : (N, 2) array_like
        Raw (distorted) pixels of the same N scene points in the left and right images,
        e.g. board corners of a new pair.
    rect : Rectification, optional
        The rectification to test (default: ``rectify_calibrated(rig)``).

    Returns
    -------
    ErrorStats
        Of |Δy| (|Δx| for vertical rigs) after rectification, pixels. A rig that has moved
        since calibration (a camera knocked by half a degree) shows several pixels.

    Raises
    ------
    InputError
        If the two point sets differ in shape or are empty.

    Examples
    --------
    >>> stats = check_rectification(rig, corners_left, corners_right)  # doctest: +SKIP
    >>> stats.median < 0.25  # doctest: +SKIP
    True
    """
    a = as_points(left_px, dim=2, name="left_px")
    b = as_points(right_px, dim=2, name="right_px")
    if len(a) != len(b):
        raise InputError(f"left_px and right_px must hold the same points, got {len(a)} and {len(b)}")
    if len(a) == 0:
        raise InputError("left_px: no points given")
    rect = rect if rect is not None else rectify_calibrated(rig)
    return ErrorStats.of(rectified_offsets(rig, rect, a, b))


def _depth_table(focal_px: float, baseline_m: float, f_rel_std: float, baseline_std_m: float,
                 sigma_d_px: float, ranges_m) -> tuple[DepthUncertainty, ...]:
    rows = []
    b_rel = baseline_std_m / baseline_m if baseline_m > 0 else float("inf")
    for z in ranges_m:
        d = focal_px * baseline_m / z
        s_disp = z * z / (focal_px * baseline_m) * sigma_d_px
        s_cal = z * math.sqrt(f_rel_std**2 + b_rel**2)
        rows.append(DepthUncertainty(float(z), math.hypot(s_disp, s_cal), s_disp, s_cal, d))
    return tuple(rows)


def _basename(name: str) -> str:
    import os

    return os.path.basename(name)


# --- pairs ---------------------------------------------------------------------------------

_MIN_PAIR_POINTS = 6


def _collect_pairs(left: Sequence[Detection], right: Sequence[Detection], board: Board, inlier_left, inlier_right,
                   views_left, views_right) -> tuple[_Pairs, dict[int, str]]:
    """The usable pairs (board seen in both views, used by both mono fits) and why the others are not."""
    pairs = _Pairs([], [], [], [])
    why: dict[int, str] = {}
    for i, (a, b) in enumerate(zip(left, right)):
        if not a.found and not b.found:
            why[i] = f"board in neither view (left: {a.reason or a.status.value}; right: {b.reason or b.status.value})"
            continue
        if not a.found:
            why[i] = f"board in the right view only (left: {a.reason or a.status.value})"
            continue
        if not b.found:
            why[i] = f"board in the left view only (right: {b.reason or b.status.value})"
            continue
        for side, views in (("left", views_left), ("right", views_right)):
            if views is not None and not views[i].used:
                why[i] = f"the {side} view was not used by the {side} camera's calibration: {views[i].reason}"
        if i in why:
            continue
        ia_mask = inlier_left[i] if inlier_left is not None and inlier_left[i] is not None else np.ones(len(a.ids), bool)
        ib_mask = inlier_right[i] if inlier_right is not None and inlier_right[i] is not None else np.ones(len(b.ids), bool)
        ids_a, ids_b = np.asarray(a.ids)[ia_mask], np.asarray(b.ids)[ib_mask]
        common, ja, jb = np.intersect1d(ids_a, ids_b, return_indices=True)
        if len(common) < _MIN_PAIR_POINTS:
            why[i] = (f"only {len(common)} board point(s) seen in both views, fewer than the "
                      f"{_MIN_PAIR_POINTS} a pair needs")
            continue
        pairs.index.append(i)
        pairs.objs.append(board.points_board[common].astype(np.float64))
        pairs.left_px.append(np.asarray(a.corners_px, dtype=np.float64)[ia_mask][ja])
        pairs.right_px.append(np.asarray(b.corners_px, dtype=np.float64)[ib_mask][jb])
    return pairs, why


def _subset(pairs: _Pairs, keep: Sequence[int]) -> _Pairs:
    return _Pairs([pairs.index[k] for k in keep], [pairs.objs[k] for k in keep], [pairs.left_px[k] for k in keep],
                  [pairs.right_px[k] for k in keep])


def _image_size(detections: Sequence[Detection], side: str) -> ImageSize:
    sizes = {d.image_size for d in detections if d.found and d.image_size is not None}
    if len(sizes) != 1:
        raise InputError(f"the {side} images come in different sizes: {', '.join(sorted(map(str, sizes)))}")
    return sizes.pop()


# --- the public solver -----------------------------------------------------------------------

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
    given = left_camera is not None
    mono_opts = options.mono
    if given and left_camera.model is not right_camera.model:
        raise InputError(f"the given cameras use different lens models: left {left_camera.model}, "
                         f"right {right_camera.model}")
    # pairs first, so that too few pairs is reported as such, whatever the mono solves would say
    pre, why = _collect_pairs(left, right, board, None, None, None, None)
    if len(pre.index) < 3:
        raise CalibrationError(_few_pairs_message(len(pre.index), len(left), why))
    size_l, size_r = _image_size([left[i] for i in pre.index], "left"), _image_size([right[i] for i in pre.index], "right")
    if size_l != size_r:
        raise InputError(f"the left images are {size_l} and the right images {size_r}: a stereo pair needs two "
                         "images of the same size")
    mono_l = mono_r = None
    if given:
        for side, cam, size in (("left", left_camera, size_l), ("right", right_camera, size_r)):
            if cam.image_size != size:
                raise InputError(f"the {side} camera is calibrated for {cam.image_size} images, the {side} images "
                                 f"are {size}")
        cam_l, cam_r = left_camera, right_camera
        mode = IntrinsicsMode.FIXED
        pairs = pre
    else:
        say("calibrating the left camera")
        mono_l = calibrate_camera(left, board, options=mono_opts, progress=lambda m: say(f"left: {m}"))
        say("calibrating the right camera")
        mono_r = calibrate_camera(right, board, options=mono_opts, progress=lambda m: say(f"right: {m}"))
        cam_l, cam_r = mono_l.camera, mono_r.camera
        if cam_l.image_size != cam_r.image_size:
            raise InputError(f"the left images are {cam_l.image_size} and the right images {cam_r.image_size}: "
                             "a stereo pair needs two images of the same size")
        mode = options.intrinsics
        pairs, why = _collect_pairs(left, right, board, [v.inlier for v in mono_l.views],
                                    [v.inlier for v in mono_r.views], mono_l.views, mono_r.views)
        if len(pairs.index) < 3:
            raise CalibrationError(_few_pairs_message(len(pairs.index), len(left), why))

    # --- solve, drop disagreeing pairs, solve again ---------------------------------------
    n_all = len(pairs.index)
    max_dropped = min(int(options.max_dropped_fraction * n_all), n_all - 3)
    keep = list(range(n_all))
    dropped: dict[int, str] = {}
    rel0, cov0 = _relative_poses(pairs, cam_l, cam_r, with_cov=True)
    bad_pnp = [k for k in keep if rel0[k] is None]
    for k in bad_pnp:
        dropped[k] = "its board pose could not be found in one of the views (solvePnP failed)"
    keep = [k for k in keep if rel0[k] is not None]
    if len(keep) < 3:
        raise CalibrationError(_few_pairs_message(len(keep), len(left),
                                                  {**why, **{pairs.index[k]: v for k, v in dropped.items()}}))
    solve = None
    rel, cov = rel0, cov0
    for _round in range(n_all + 1):
        sub = _subset(pairs, keep)
        poses0 = [_pnp(cam_l, o, p) for o, p in zip(sub.objs, sub.left_px)]
        say(f"stereo solve on {len(keep)} pairs")
        solve = _solve_stereo(sub, cam_l, cam_r, mode, mono_opts,
                              solve.right_from_left if solve else _median_pose([rel0[k] for k in keep]), poses0)
        if mode is not IntrinsicsMode.FIXED:
            rel, cov = _relative_poses(pairs, solve.left, solve.right, with_cov=True)
        # each kept pair's own relative pose against the consensus, in its own noise units
        centre = _median_pose([rel[k] for k in keep if rel[k] is not None])
        dev = np.array([_deviation(rel[k], centre) if rel[k] is not None else (np.inf, np.inf) for k in keep])
        dist = np.array([_mahalanobis(rel[k], centre, cov[k]) for k in keep])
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
    rig = StereoRig(solve.left, solve.right, solve.right_from_left)
    say("checking the rig")
    calib = _evaluate(rig, pairs, keep, solve.left_from_board, dropped, why, left, right, options,
                      mono_l, mono_r, mode, given=given)
    say("estimating the rig's uncertainty")
    return _jackknife(calib, pairs, keep, cam_l, cam_r, mode, mono_opts, solve, options)


def _jackknife(calib: StereoCalibration, pairs: _Pairs, keep: list[int], cam_l: CameraModel, cam_r: CameraModel,
               mode: IntrinsicsMode, mono_opts: CalibrationOptions, solve: _Solve, options: StereoOptions,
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
        sub = _subset(pairs, rest)
        poses0 = [_pnp(cam_l, o, p) for o, p in zip(sub.objs, sub.left_px)]
        if any(p is None for p in poses0):
            continue
        try:
            fold = _solve_stereo(sub, cam_l, cam_r, mode, mono_opts, solve.right_from_left, poses0)
            fold_rig = StereoRig(fold.left, fold.right, fold.right_from_left)
            depths.append(_triangulated_depth(fold_rig, left_px, right_px, options.alpha))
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


def _triangulated_depth(rig: StereoRig, left_px: np.ndarray, right_px: np.ndarray, alpha: float) -> np.ndarray:
    """Depth (metres, left camera z) of matched raw pixels through ``rig``'s own rectification and Q."""
    rect = rectify_calibrated(rig, alpha=alpha)
    a = rectify_points(rig.left, rect.R1, rect.P1, left_px)
    b = rectify_points(rig.right, rect.R2, rect.P2, right_px)
    k = 1 if rect.vertical else 0
    d = a[:, k] - b[:, k]
    h = np.column_stack([a[:, 0], a[:, 1], d, np.ones(len(d))]) @ rect.Q.T
    pts_rect = h[:, :3] / h[:, 3:4]
    return (pts_rect @ rect.R1)[:, 2]  # back to the left camera frame: R1 is rect_left_from_left


def _few_pairs_message(n: int, n_input: int, why: dict[int, str]) -> str:
    counts: dict[str, int] = {}
    for reason in why.values():
        key = reason.split(" (")[0].split(":")[0]
        counts[key] = counts.get(key, 0) + 1
    detail = "; ".join(f"{v} x {k}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1]))
    return (f"need at least 3 pairs with the board in both views, got {n} of {n_input} pairs"
            + (f" ({detail})" if detail else ""))


def _pair_rms(solve: _Solve, sub: _Pairs, j: int) -> float:
    pose = solve.left_from_board[j]
    rl = _residuals(solve.left, sub.objs[j], sub.left_px[j], pose)
    rr = _residuals(solve.right, sub.objs[j], sub.right_px[j], solve.right_from_left @ pose)
    return math.sqrt(float(np.mean(np.concatenate([np.sum(rl**2, axis=1), np.sum(rr**2, axis=1)]))))


def check_stereo(
    rig: StereoRig,
    left: Sequence[Detection],
    right: Sequence[Detection],
    board: Board,
    *,
    options: StereoOptions = StereoOptions(),
) -> StereoCalibration:
    """Judge a rig you already have on new board pairs, without re-solving it.

    The board of each pair is posed with both views and the rig held fixed; then the same
    figures and verdict as :func:`calibrate_stereo` follow. A rig that has been knocked
    since its calibration shows a rectified vertical error and an epipolar error here.

    Parameters
    ----------
    rig : StereoRig
    left, right : sequence of Detection
        ``left[i]``, ``right[i]``: the two views of pair i.
    board : Board
    options : StereoOptions
        Thresholds, rectification alpha, depth table; the solver knobs are not used.

    Returns
    -------
    StereoCalibration
        With ``left_calibration``/``right_calibration`` None and no pair dropped.

    Raises
    ------
    InputError
        Unequal numbers of detections, or images of another size than the rig's cameras.
    CalibrationError
        Fewer than 3 pairs with the board in both views.
    """
    if len(left) != len(right):
        raise InputError(f"left and right must hold the two views of each pair: got {len(left)} left and "
                         f"{len(right)} right detections")
    pairs, why = _collect_pairs(left, right, board, None, None, None, None)
    if len(pairs.index) < 3:
        raise CalibrationError(_few_pairs_message(len(pairs.index), len(left), why))
    for side, cam, dets in (("left", rig.left, left), ("right", rig.right, right)):
        size = _image_size([dets[i] for i in pairs.index], side)
        if cam.image_size != size:
            raise InputError(f"the rig's {side} camera is calibrated for {cam.image_size} images, the {side} images "
                             f"are {size}")
    rel = _relative_poses(pairs, rig.left, rig.right)
    keep = [k for k in range(len(pairs.index)) if rel[k] is not None]
    dropped = {k: "its board pose could not be found in one of the views (solvePnP failed)"
               for k in range(len(pairs.index)) if rel[k] is None}
    if len(keep) < 3:
        raise CalibrationError(_few_pairs_message(len(keep), len(left), why))
    sub = _subset(pairs, keep)
    poses0 = [_pnp(rig.left, o, p) for o, p in zip(sub.objs, sub.left_px)]
    none = np.zeros(_n_intr(rig.left.model), dtype=bool)
    posed = _bundle(rig.left.model, sub.objs, sub.left_px, sub.right_px, rig.left, rig.right, rig.right_from_left,
                    poses0, free_left=none, free_right=none, same_focal=False, solve_rig=False)
    return _evaluate(rig, pairs, keep, posed.left_from_board, dropped, why, left, right, options, None, None,
                     IntrinsicsMode.FIXED, given=True, checking=True)


def _offsets(rig: StereoRig, rect: Rectification, left_px: np.ndarray, right_px: np.ndarray, degenerate: bool):
    """Signed rectified offsets across the rows, pixels (see ``rectified_offsets``).

    When the rectification is degenerate (OpenCV's fisheye rectification can choose a
    focal length near 0 for lenses whose image reaches past 90°), the offsets are measured
    on the rays rotated into the rectified frames, at the smaller camera focal length.
    """
    if not degenerate:
        return rectified_offsets(rig, rect, left_px, right_px)
    a = rig.left.unproject(left_px) @ rect.R1.T
    b = rig.right.unproject(right_px) @ rect.R2.T
    k = 0 if rect.vertical else 1
    f = min(rig.left.fx, rig.right.fx)
    za, zb = np.maximum(a[:, 2], 1e-6), np.maximum(b[:, 2], 1e-6)
    return f * (b[:, k] / zb - a[:, k] / za)


def _evaluate(rig: StereoRig, pairs: _Pairs, keep: list[int], left_from_board: list[Pose],
              dropped: dict[int, str], why: dict[int, str], left, right, options: StereoOptions,
              mono_l: MonoCalibration | None, mono_r: MonoCalibration | None, mode: IntrinsicsMode, *,
              given: bool, checking: bool = False) -> StereoCalibration:
    """Quality figures, rectification, depth table and verdict of a solved (or given) rig."""
    rect = rectify_calibrated(rig, alpha=options.alpha)
    f_cam = min(rig.left.fx, rig.right.fx)
    degenerate = not (math.isfinite(rect.focal_px) and rect.focal_px > 0.05 * f_cam)
    rel, covs = _relative_poses(pairs, rig.left, rig.right, with_cov=True)
    pose_of = dict(zip(keep, left_from_board))
    slot = {i: k for k, i in enumerate(pairs.index)}
    sq_sum, n_obs = 0.0, 0
    epi_all, vert_all = [], []
    results: list[PairResult] = []
    for i, (a, b) in enumerate(zip(left, right)):
        if i in why:
            results.append(PairResult(a.name, b.name, False, why[i]))
            continue
        k = slot[i]
        obj, lp, rp = pairs.objs[k], pairs.left_px[k], pairs.right_px[k]
        pose = pose_of.get(k)
        if pose is None:  # a dropped pair: pose its board in the left view alone
            pose = _pnp(rig.left, obj, lp)
        rms = None
        if pose is not None:
            rl = _residuals(rig.left, obj, lp, pose)
            rr = _residuals(rig.right, obj, rp, rig.right_from_left @ pose)
            sq = np.concatenate([np.sum(rl**2, axis=1), np.sum(rr**2, axis=1)])
            rms = math.sqrt(float(np.mean(sq)))
        epi = _epipolar_distances(rig, lp, rp)
        vert = np.abs(_offsets(rig, rect, lp, rp, degenerate))
        used = k in pose_of
        if used:
            sq_sum += float(np.sum(sq))
            n_obs += len(sq)
            epi_all.append(epi)
            vert_all.append(vert)
        results.append(PairResult(a.name, b.name, used, None if used else dropped.get(k), rms, float(np.mean(epi)),
                                  float(np.median(vert)), rel[k], len(obj)))
    rms_px = math.sqrt(sq_sum / max(n_obs, 1))
    epi_stats = ErrorStats.of(np.concatenate(epi_all))
    vert_stats = ErrorStats.of(np.concatenate(vert_all))

    # spread of the per-pair relative poses: absolute, and against their own formal noise
    used_k = [k for k in keep if rel[k] is not None]
    n = len(used_k)
    dev_rot = np.array([Pose(rel[k].R @ rig.right_from_left.R.T, np.zeros(3)).rvec for k in used_k]).reshape(-1, 3)
    dev_t = np.array([rel[k].t - rig.right_from_left.t for k in used_k]).reshape(-1, 3)
    d2 = [_mahalanobis(rel[k], rig.right_from_left, covs[k]) ** 2 for k in used_k]
    d2 = [v for v in d2 if math.isfinite(v)]
    spread_ratio = math.sqrt(float(np.median(d2)) / _CHI2_6_MEDIAN) if d2 else float("nan")
    if n > 1:
        rot_spread_deg = math.degrees(math.sqrt(float(np.sum(np.var(dev_rot, axis=0, ddof=1)))))
        t_spread_m = math.sqrt(float(np.sum(np.var(dev_t, axis=0, ddof=1))))
        baselines = np.array([np.linalg.norm(rel[k].t) for k in used_k])
        baseline_std = float(np.std(baselines, ddof=1) / math.sqrt(n))
        rotation_std = rot_spread_deg / math.sqrt(n)
    else:
        rot_spread_deg = t_spread_m = 0.0
        baseline_std = rotation_std = float("nan")

    rel_f = [float(m.K_std[0, 0]) / m.camera.fx for m in (mono_l, mono_r) if m is not None]
    f_rel_std = math.sqrt(float(np.mean(np.square(rel_f)))) if rel_f else 0.0
    depth = _depth_table(f_cam if degenerate else rect.focal_px, rig.baseline_m, f_rel_std,
                         baseline_std if math.isfinite(baseline_std) else 0.0, options.disparity_sigma_px,
                         options.ranges_m)

    reasons = _judge(rig, rect, degenerate, rms_px, epi_stats, vert_stats, results, rot_spread_deg, t_spread_m,
                     spread_ratio, mono_l, mono_r, mode, options, given=given, checking=checking)
    return StereoCalibration(rig, mono_l, mono_r, rms_px, epi_stats, vert_stats, rect, tuple(results), baseline_std,
                             rotation_std, depth, options.disparity_sigma_px, verdict_of(reasons), tuple(reasons),
                             intrinsics_mode=mode.value, pose_spread_deg=rot_spread_deg, pose_spread_m=t_spread_m,
                             pose_spread_ratio=spread_ratio)


def _judge(rig: StereoRig, rect: Rectification, degenerate: bool, rms_px: float, epi: ErrorStats, vert: ErrorStats,
           results: list[PairResult], rot_spread_deg: float, t_spread_m: float, spread_ratio: float, mono_l, mono_r,
           mode: IntrinsicsMode, options: StereoOptions, *, given: bool, checking: bool) -> list[Reason]:
    """The plain-language findings behind the stereo verdict."""
    th = options.thresholds
    R: list[Reason] = []
    monos = [m for m in (mono_l, mono_r) if m is not None]
    mono_fine = len(monos) == 2 and all(m.rms_px <= m_th.rms_good_px for m, m_th in
                                         ((m, options.mono.thresholds) for m in monos))
    # 1. fit
    if rms_px > th.rms_good_px:
        sev = Severity.PROBLEM if rms_px > th.rms_usable_px else Severity.WARNING
        limit = th.rms_usable_px if sev is Severity.PROBLEM else th.rms_good_px
        if mono_fine or (len(monos) == 2 and rms_px > 3 * max(m.rms_px for m in monos)):
            hint = (f"each camera alone fits {'well' if mono_fine else 'far better'} (RMS {mono_l.rms_px:.2f} and "
                    f"{mono_r.rms_px:.2f} px), so the two cameras are probably not synchronised, or the board moved "
                    "between them; hold the board still for each pair, or trigger both cameras together")
        else:
            hint = "the corners of the two views do not agree with one rigid rig"
        R.append(Reason("stereo-rms", sev, f"stereo reprojection RMS {rms_px:.2f} px is above {limit:g} px: {hint}"))
    # 2. epipolar error
    if epi.mean > th.epipolar_good_px:
        sev = Severity.PROBLEM if epi.mean > th.epipolar_usable_px else Severity.WARNING
        limit = th.epipolar_usable_px if sev is Severity.PROBLEM else th.epipolar_good_px
        R.append(Reason("epipolar-error", sev,
                        f"corners lie on average {epi.mean:.2f} px from their partners' epipolar lines (95 % within "
                        f"{epi.p95:.2f} px), above {limit:g} px: the rig's R and t do not match the images"))
    # 3. rectified vertical error
    p95_lim = th.vertical_p95_factor
    if vert.median > th.vertical_usable_px or vert.p95 > p95_lim * th.vertical_usable_px:
        sev = Severity.PROBLEM
    elif vert.median > th.vertical_good_px or vert.p95 > p95_lim * th.vertical_good_px:
        sev = Severity.WARNING
    else:
        sev = None
    if sev is not None:
        lim = th.vertical_usable_px if sev is Severity.PROBLEM else th.vertical_good_px
        R.append(Reason("vertical-error", sev,
                        f"after rectification matching points are {vert.median:.2f} px apart across the rows (median; "
                        f"95 % within {vert.p95:.2f} px; limit {lim:g} px median, {p95_lim * lim:g} px at the 95th "
                        "percentile): stereo matching searches along one row, so depth from this rig will be wrong or "
                        "missing. This is the failure of the vehicle project whose rectification had vertical offsets "
                        + ("; the rig has probably moved since it was calibrated: recalibrate" if checking else
                           "; recalibrate with more, sharper pairs")))
    # 4. baseline
    b = rig.baseline_m
    if options.expect_baseline_m is not None:
        exp = options.expect_baseline_m
        if abs(b - exp) > options.baseline_tolerance * exp:
            R.append(Reason("baseline-mismatch", Severity.PROBLEM,
                            f"the baseline comes out {1000 * b:.1f} mm, the expected one is {1000 * exp:.1f} mm "
                            f"({100 * (b - exp) / exp:+.1f} %, tolerance {100 * options.baseline_tolerance:g} %): check "
                            "the board's square size and the expected baseline"))
    # 5. swapped
    t = rig.right_from_left.t
    if abs(t[0]) >= abs(t[1]) and t[0] > 0:
        R.append(Reason("swapped", Severity.PROBLEM,
                        f"left and right look swapped: the camera given as left sits {1000 * t[0]:.0f} mm to the right "
                        "of the one given as right (t_right_from_left x is positive); swap the left and right images "
                        "(or the cameras) and calibrate again"))
    # 6. rigidity of the rig: the per-pair relative poses against their own formal noise
    if math.isfinite(spread_ratio) and spread_ratio > th.pose_spread_ratio:
        sev = Severity.PROBLEM if spread_ratio > th.pose_spread_ratio_poor else Severity.WARNING
        R.append(Reason("pose-spread", sev,
                        f"the relative poses of the single pairs scatter by {rot_spread_deg:.2f}° and "
                        f"{1000 * t_spread_m:.1f} mm ({100 * t_spread_m / max(b, 1e-12):.1f} % of the baseline), "
                        f"{spread_ratio:.1f} times what their corner noise explains (limit {th.pose_spread_ratio:g}): "
                        "the rig is not rigid, or the cameras are not synchronised and the board moved between "
                        "their exposures"))
    if degenerate:
        R.append(Reason("rectification-degenerate", Severity.PROBLEM,
                        f"the rectification chose a focal length of {rect.focal_px:.3g} px (the cameras have "
                        f"{min(rig.left.fx, rig.right.fx):.0f} px), so the rectified images would be empty; this happens "
                        "with OpenCV's fisheye rectification when the images reach past 90° from the axis. The rig "
                        "itself may be fine: the vertical error is measured on rectified rays at the cameras' focal "
                        "length instead; do not use this rectification for depth"))
    # 7. intrinsics moved by the joint solve
    if mode is not IntrinsicsMode.FIXED:
        for side, mono, cam in (("left", mono_l, rig.left), ("right", mono_r, rig.right)):
            if mono is None:
                continue
            moved = []
            for name, new, old, std in (("fx", cam.fx, mono.camera.fx, mono.K_std[0, 0]),
                                        ("cx", cam.cx, mono.camera.cx, mono.K_std[0, 2]),
                                        ("cy", cam.cy, mono.camera.cy, mono.K_std[1, 2])):
                if std > 0 and abs(new - old) > th.intrinsics_moved_sigma * std:
                    moved.append(f"{name} {old:.1f} -> {new:.1f} px ({abs(new - old) / std:.1f} sigma)")
            if moved:
                R.append(Reason("intrinsics-moved", Severity.WARNING,
                                f"the stereo solve moved the {side} camera's intrinsics beyond their mono uncertainty: "
                                + ", ".join(moved) + "; the two views disagree about this camera (unsynchronised "
                                "pairs, or too few views); try intrinsics 'fixed' and compare"))
    # 8. pairs
    used = [p for p in results if p.used]
    if len(used) < th.recommended_pairs:
        R.append(Reason("few-pairs", Severity.WARNING,
                        f"only {len(used)} pairs were used; 10-20 pairs with the board at varied angles, distances and "
                        "positions seen by both cameras are needed before the rig can be trusted"))
    skipped = [p for p in results if not p.used]
    if skipped:
        R.append(Reason("pairs-skipped", Severity.INFO,
                        f"{len(skipped)} of {len(results)} pairs were not used: "
                        + "; ".join(f"{_basename(p.left_name)}: {p.reason}" for p in skipped[:3])
                        + (" …" if len(skipped) > 3 else "")))
    if given:
        R.append(Reason("intrinsics-given", Severity.INFO,
                        "the cameras were given and kept fixed" + ("" if checking else "; only the rig pose was solved")))
    # 9. the mono calibrations: a poor camera makes a poor rig; their warnings are passed on as
    # notes, because the stereo figures above measure what the rig needs directly
    for side, mono in (("left", mono_l), ("right", mono_r)):
        if mono is None:
            continue
        for r in mono.reasons:
            if r.severity is Severity.INFO:
                continue
            sev = Severity.PROBLEM if r.severity is Severity.PROBLEM else Severity.INFO
            R.append(Reason(f"{side}-{r.code}", sev, f"{side} camera: {r.message}"))
    if all(r.severity is Severity.INFO for r in R):
        R.insert(0, Reason("ok", Severity.INFO,
                           f"stereo RMS {rms_px:.2f} px over {len(used)} pairs, epipolar error {epi.mean:.2f} px, "
                           f"rectified vertical error {vert.median:.2f} px (95 % within {vert.p95:.2f} px), baseline "
                           f"{1000 * b:.1f} mm"))
    return R
