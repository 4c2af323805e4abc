"""Stereo calibration's value types: options, thresholds and the result with its evidence
(RMS, epipolar and rectified vertical errors, per-pair results, depth uncertainty, verdict).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from epipolar.calibration.types import CalibrationOptions, MonoCalibration
from epipolar.calibration.uncertainty_types import UncertaintyMap
from epipolar.core.camera import LensModel
from epipolar.core.checks import check_real
from epipolar.core.errors import InputError
from epipolar.core.geometry import Pose
from epipolar.core.quality import Reason, Verdict
from epipolar.stereo.rectification import Rectification
from epipolar.stereo.rig import StereoRig

__all__ = [
    "DepthUncertainty", "ErrorStats", "IntrinsicsMode", "PairResult", "positive_number", "RigPoseUncertainty",
    "StereoCalibration", "StereoOptions", "StereoThresholds",
]


@dataclass(frozen=True, kw_only=True)
class RigPoseUncertainty:
    """One standard deviation of a rig's ``right_from_left`` that another solve measured (an array's pair).

    Attributes
    ----------
    baseline_std_m : float
        Of the baseline length, metres.
    rotation_std_deg : float
        RMS size of the relative rotation's error (square root of the trace of its covariance), degrees.
    covariance : (6, 6) ndarray or None
        Of ``right_from_left`` as (rotation applied on the left, radians; translation, metres).
    source : str
        Where it comes from, in words (``"array.json, pair c1-c2 (joint solve)"``).
    """

    baseline_std_m: float
    rotation_std_deg: float
    covariance: np.ndarray | None = field(default=None, repr=False)
    source: str = ""

    def to_dict(self) -> dict:
        return {"baseline_std_m": self.baseline_std_m, "rotation_std_deg": self.rotation_std_deg,
                "covariance": self.covariance, "source": self.source}


@dataclass(frozen=True, kw_only=True)
class ErrorStats:
    """Summary of an error distribution, pixels."""

    mean: float
    median: float
    p95: float
    max: float

    @classmethod
    def of(cls, values: ArrayLike) -> ErrorStats:
        v = np.abs(np.asarray(values, dtype=np.float64).ravel())
        if v.size == 0:
            return cls(mean=float("nan"), median=float("nan"), p95=float("nan"), max=float("nan"))
        return cls(mean=float(v.mean()), median=float(np.median(v)), p95=float(np.percentile(v, 95)), max=float(v.max()))

    def to_dict(self) -> dict:
        return {"mean": self.mean, "median": self.median, "p95": self.p95, "max": self.max}


@dataclass(frozen=True, kw_only=True)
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


@dataclass(frozen=True, kw_only=True)
class DepthUncertainty:
    """One standard deviation of depth at a range, metres.

    ``sigma_m`` combines the disparity noise (``disparity_sigma_px``) with the calibration's
    own uncertainty in focal length and baseline. ``sigma_projection_m`` is the part the two
    cameras' projection uncertainty makes alone (``calibration.stereo_uncertainty``; NaN when
    unknown): it is part of the calibration's effect, shown apart, not added again.
    """

    range_m: float
    sigma_m: float
    sigma_disparity_m: float
    sigma_calibration_m: float
    disparity_px: float
    sigma_projection_m: float = float("nan")


@dataclass(frozen=True, kw_only=True)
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
    left_uncertainty, right_uncertainty : UncertaintyMap or None
        Each camera's projection uncertainty over its image (``calibration.stereo_uncertainty``).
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
    left_uncertainty: UncertaintyMap | None = None
    right_uncertainty: UncertaintyMap | None = None

    @property
    def E(self) -> np.ndarray:
        return self.rig.E

    @property
    def F(self) -> np.ndarray:
        return self.rig.F

    @property
    def n_used(self) -> int:
        return sum(p.used for p in self.pairs)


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


@dataclass(frozen=True, kw_only=True)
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
    ``mono_rms_factor``: a stereo RMS this many times the worse mono RMS (or above the limit
    while both cameras fit well alone) is blamed on unsynchronised cameras or a moving board.

    No parallax (a problem, and no depth table): the corners of the two views lie within
    ``same_views_px`` of each other (median; a real rig puts them tens of pixels apart, a
    copied image within JPEG noise of 0.05 px), or the baseline is below
    ``baseline_min_sigma`` standard errors of the per-pair translations, or it gives less
    than ``min_parallax_px`` of disparity at the boards' median distance (then the depth
    error at the boards' own distance is above 25 % with 0.25 px matching noise).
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
    mono_rms_factor: float = 3.0
    same_views_px: float = 0.5
    baseline_min_sigma: float = 3.0
    min_parallax_px: float = 1.0


def positive_number(value: Any, name: str, *, allow_zero: bool = False) -> float:
    return check_real(value, name, low=0.0, low_open=not allow_zero)


@dataclass(frozen=True, kw_only=True)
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
    choose_fisheye_terms : bool
        Two fisheyes: each camera's Kannala-Brandt terms are those its own views determine
        (``calibrate --fisheye-terms auto``: :func:`~epipolar.calibration.model_choice.calibrate_auto`
        from ``mono``'s), and the rig solve holds each camera's others at 0.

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
    choose_fisheye_terms: bool = False

    @property
    def mono_options(self) -> CalibrationOptions:
        """The mono calibrations' options (``mono``, or the defaults for ``model``)."""
        assert self.mono is not None  # set by __post_init__
        return self.mono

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
            positive_number(self.expect_baseline_m, "expect_baseline_m")
        for name in ("baseline_tolerance", "pair_outlier_factor", "pair_rms_factor", "disparity_sigma_px"):
            positive_number(getattr(self, name), name)
        for name in ("pair_rotation_floor_deg", "pair_translation_floor"):
            positive_number(getattr(self, name), name, allow_zero=True)
        if not 0.0 <= self.max_dropped_fraction < 1.0:
            raise InputError(f"max_dropped_fraction: must be in [0, 1), got {self.max_dropped_fraction!r}")
        ranges = tuple(positive_number(r, "ranges_m") for r in np.atleast_1d(np.asarray(self.ranges_m, dtype=object)))
        if not ranges:
            raise InputError("ranges_m: give at least one range, metres")
        object.__setattr__(self, "ranges_m", ranges)
        mono = self.mono if self.mono is not None else CalibrationOptions(model=model)
        if mono.model is not model:
            raise InputError(f"mono: its model is {mono.model}, the stereo model is {model}; use the same model")
        if self.choose_fisheye_terms and model is not LensModel.FISHEYE:
            raise InputError(f"choose_fisheye_terms: the terms of a fisheye's model; the {model} model has none")
        object.__setattr__(self, "mono", mono)
