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

    @property
    def E(self) -> np.ndarray:
        return self.rig.E

    @property
    def F(self) -> np.ndarray:
        return self.rig.F

    @property
    def n_used(self) -> int:
        return sum(p.used for p in self.pairs)
