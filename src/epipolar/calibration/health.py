"""Calibration health: is the rig still the one its file describes? Checked on ordinary images.

A stereo rig drifts: a camera is knocked, a mount flexes with heat. Its calibration file
does not know, and the depth quietly goes wrong: matching searches along rows that no longer
hold the same points, and nothing looks broken. The check needs no board: features are
matched between the raw left and right images, wrong matches are removed with a
fundamental matrix fitted to these images alone (so the check does not trust the rig it
checks), and the rest are mapped through the rig's rectification. On a healthy rig the
survivors lie on the same rectified row, a few tenths of a pixel apart; on a rig that
moved since calibration they are pixels apart.

:class:`HealthMonitor` keeps a short history of such checks in run mode and says
``calibration-suspect`` when the vertical offset over its recent checks exceeds a threshold
anywhere in the image, with the figures (median, worst, trend); :func:`check_pair` is the same
check on one pair (``epipolar check``). The threshold is an **angle** (default 0.1°: the offset
divided by the rectified focal length), so it means the same at every image size: a roll of
0.3° is suspect at 320x240 as at 640x480; the figures are given in pixels and in degrees.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from epipolar.calibration.setups import RigLike, stereo_setup
from epipolar.core.checks import check_int, check_real
from epipolar.core.errors import InputError
from epipolar.sources.images import ImageLike, as_image
from epipolar.stereo.features import consistent_matches, match_features
from epipolar.stereo.rectification import Rectification, rectify_points

if TYPE_CHECKING:
    from epipolar.calibration.stereo_types import StereoCalibration
    from epipolar.stereo.rig import StereoRig

__all__ = [
    "check_pair", "DEFAULT_THRESHOLD_DEG", "HealthCheck", "health_check", "HealthMonitor", "HealthOptions", "HealthState",
    "HealthStatus", "offset_deg", "offset_focal_px", "vertical_field_px",
]


#: Largest vertical offset of a healthy rig, as an angle: 0.1° is 1 px at a focal length of 573 px
#: (640x480 with a 58° field of view) and 0.5 px at 320x240.
DEFAULT_THRESHOLD_DEG = 0.1


class HealthState(enum.StrEnum):
    """``ok``, ``calibration-suspect``, or ``unknown`` (too few matches to tell)."""

    OK = "ok"
    SUSPECT = "calibration-suspect"
    UNKNOWN = "unknown"


@dataclass(frozen=True)
class HealthOptions:
    """Knobs of the health check.

    Attributes
    ----------
    threshold_deg : float
        Vertical offset above which the rig is suspect, as an angle: the offset in
        rectified pixels over the rectified focal length, degrees. The same at every image
        size.
    threshold_px : float or None
        A fixed threshold in rectified pixels instead (None: from ``threshold_deg``).
    match_threshold_px : float
        Largest distance of a match from the epipolar line of the fundamental matrix fitted
        to the images themselves (removes wrong matches).
    min_matches : int
        Fewest surviving matches for a verdict (fewer: ``unknown``).
    history : int
        Checks kept for the median and the trend.
    max_features : int
        SIFT features per image.
    """

    threshold_deg: float = DEFAULT_THRESHOLD_DEG
    threshold_px: float | None = None
    match_threshold_px: float = 1.0
    min_matches: int = 20
    history: int = 20
    max_features: int = 1500

    def __post_init__(self) -> None:
        check_real(self.threshold_deg, "threshold_deg", low=0.0, low_open=True, high=10.0,
                   what="a positive angle in degrees, at most 10")
        for name in ("threshold_px", "match_threshold_px"):
            value = getattr(self, name)
            if value is not None or name == "match_threshold_px":
                check_real(value, name, low=0.0, low_open=True, what="a positive number of pixels")
        for name, low in (("min_matches", 8), ("history", 1), ("max_features", 8)):
            value = getattr(self, name)
            check_int(value, name, low=low, what=f"a whole number of at least {low}")

    def threshold_for(self, focal_px: float) -> float:
        """The threshold in rectified pixels for a rectified focal length of ``focal_px``."""
        if self.threshold_px is not None:
            return float(self.threshold_px)
        return float(focal_px) * math.tan(math.radians(self.threshold_deg))


def offset_focal_px(rect: Rectification) -> float:
    """The rectified focal length across the epipolar lines (pixels): ``P1[1, 1]``, or ``P1[0, 0]``
    for a vertical rig, whose offsets are along x."""
    k = 0 if rect.vertical else 1
    return float(abs(rect.P1[k, k]))


def offset_deg(px: float, focal_px: float) -> float:
    """An offset of ``px`` pixels at a focal length of ``focal_px`` as an angle, degrees (NaN without a focal length)."""
    return math.degrees(math.atan(px / focal_px)) if focal_px > 0 else math.nan


@dataclass(frozen=True)
class HealthCheck:
    """One pair checked.

    Attributes
    ----------
    n_matches : int
        Features matched between the raw images.
    n_consistent : int
        Of those, consistent with a fundamental matrix of these images (the matches used).
    offsets_px : (N,) ndarray
        Signed rectified vertical offsets of the matches used (``y_right - y_left``; x for a
        vertical rig).
    positions_px : (N, 2) ndarray
        Where those matches are in the rectified left image.
    left_px, right_px : (N, 2) ndarray
        The raw pixels of the matches used (what a correction of the rig is fitted to).
    """

    n_matches: int
    n_consistent: int
    offsets_px: np.ndarray = field(repr=False)
    positions_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)), repr=False)
    left_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)), repr=False)
    right_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)), repr=False)

    @property
    def median_abs_px(self) -> float:
        return float(np.median(np.abs(self.offsets_px))) if len(self.offsets_px) else float("nan")

    @property
    def median_px(self) -> float:
        return float(np.median(self.offsets_px)) if len(self.offsets_px) else float("nan")

    @property
    def survived_fraction(self) -> float:
        return self.n_consistent / self.n_matches if self.n_matches else 0.0


@dataclass(frozen=True, kw_only=True)
class HealthStatus:
    """The verdict over the recent checks.

    Attributes
    ----------
    state : HealthState
    vertical_px : float
        Median |vertical offset| over the matches of the recent checks, rectified pixels
        (NaN when unknown).
    worst_px : float
        The largest |vertical offset| anywhere over the part of the image the matches cover,
        from a fit of ``a + b·x + c·y`` to them (a pitch shows as ``a``, a roll as ``b``, a
        focal-length change of one camera as ``c``). This is what the threshold is applied
        to: a roll of 0.3° leaves a median of 0.8 px at 640 px width but 1.7 px at the sides.
    signed_px : float
        Median signed offset (a constant shift, as from a pitch of one camera).
    trend_px_per_check : float
        Slope of the per-check median |offset| over the recent checks (NaN with fewer than 3).
    survived_fraction : float
        Fraction of matches consistent with the images' own epipolar geometry, recent checks.
    n_matches : int
        Matches used over the recent checks.
    n_checks : int
    threshold_px : float
        The threshold in rectified pixels at this rig's focal length.
    calibration_vertical_px : float
        The rig file's own median vertical error at calibration (NaN if it holds no record).
    focal_px : float
        The rectified focal length across the epipolar lines, pixels: an offset of ``o``
        pixels is an angle of ``atan(o / focal_px)`` (NaN when not known).
    threshold_deg : float
        The threshold as an angle, degrees.
    threshold_in_px : bool
        The threshold was given in pixels (``HealthOptions.threshold_px``), not as an angle.
    """

    state: HealthState
    vertical_px: float
    worst_px: float
    signed_px: float
    trend_px_per_check: float
    survived_fraction: float
    n_matches: int
    n_checks: int
    threshold_px: float
    calibration_vertical_px: float = float("nan")
    focal_px: float = float("nan")
    threshold_deg: float = float("nan")
    threshold_in_px: bool = False

    @property
    def vertical_deg(self) -> float:
        """:attr:`vertical_px` as an angle, degrees."""
        return offset_deg(self.vertical_px, self.focal_px)

    @property
    def worst_deg(self) -> float:
        """:attr:`worst_px` as an angle, degrees."""
        return offset_deg(self.worst_px, self.focal_px)

    @property
    def status(self) -> str:
        """The state as the word written in distances files: ``ok``, ``calibration-suspect``, ``unknown``."""
        return self.state.value

    @property
    def suspect(self) -> bool:
        return self.state is HealthState.SUSPECT

    @property
    def summary(self) -> str:
        """One line with the figures, in plain words."""
        if self.state is HealthState.UNKNOWN:
            return (f"not enough matched features to check the calibration ({self.n_matches} over "
                    f"{self.n_checks} check{'s' if self.n_checks != 1 else ''})")
        angles = math.isfinite(self.focal_px) and self.focal_px > 0
        worst = f"{self.worst_px:.2f} px" + (f" ({self.worst_deg:.3f}°)" if angles else "")
        if self.threshold_in_px or not math.isfinite(self.threshold_deg):
            threshold = f"{self.threshold_px:g} px" + (f" = {self.threshold_deg:.3f}°" if angles else "")
        else:
            threshold = f"{self.threshold_deg:g}° = {self.threshold_px:.2f} px"
        parts = [f"vertical disparity {self.vertical_px:.2f} px median per match, the offset field fitted across "
                 f"the image reaching {worst} ({self.n_matches} matches in {self.n_checks} "
                 f"check{'s' if self.n_checks != 1 else ''}, threshold {threshold}"]
        if math.isfinite(self.calibration_vertical_px) and self.calibration_vertical_px > 0:
            parts.append(f"; median {self.vertical_px / self.calibration_vertical_px:.1f}x the "
                         f"{self.calibration_vertical_px:.2f} px at calibration")
        parts.append(")")
        if math.isfinite(self.trend_px_per_check):
            parts.append(f", trend {self.trend_px_per_check:+.3f} px per check")
        parts.append(f", {100 * self.survived_fraction:.0f}% of matches consistent")
        if self.state is HealthState.SUSPECT:
            parts.append(": the rig has probably moved since it was calibrated; recalibrate")
        return "".join(parts)

    def to_dict(self) -> dict:
        def num(x: float) -> float | None:
            return None if not math.isfinite(x) else round(float(x), 4)

        return {"status": self.status, "vertical_px": num(self.vertical_px), "worst_px": num(self.worst_px),
                "signed_px": num(self.signed_px),
                "trend_px_per_check": num(self.trend_px_per_check),
                "survived_fraction": num(self.survived_fraction), "n_matches": self.n_matches,
                "n_checks": self.n_checks, "threshold_px": num(self.threshold_px),
                "threshold_deg": num(self.threshold_deg), "focal_px": num(self.focal_px),
                "vertical_deg": num(self.vertical_deg), "worst_deg": num(self.worst_deg),
                "calibration_vertical_px": num(self.calibration_vertical_px), "summary": self.summary}


def health_check(rig: StereoRig, rect: Rectification, left: np.ndarray, right: np.ndarray, *,
                 options: HealthOptions | None = None) -> HealthCheck:
    """The figures of one raw pair, without a verdict: matches, their rectified offsets, positions.

    Features are matched between the raw images, wrong matches removed with a fundamental
    matrix fitted to these images alone, and the rest mapped through ``rect``.

    Parameters
    ----------
    rig : StereoRig
    rect : Rectification
    left, right : (H, W) or (H, W, 3) uint8 ndarray
        The raw pair.
    options : HealthOptions, optional

    Returns
    -------
    HealthCheck
    """
    o = HealthOptions() if options is None else options
    a, b = match_features(left, right, max_features=o.max_features)
    la, lb = consistent_matches(a, b, rig.left, rig.right, threshold_px=o.match_threshold_px)
    ra = rectify_points(rig.left, rect.R1, rect.P1, la)
    rb = rectify_points(rig.right, rect.R2, rect.P2, lb)
    k = 0 if rect.vertical else 1
    return HealthCheck(len(a), len(ra), rb[:, k] - ra[:, k], ra, la, lb)


def vertical_field_px(offsets_px: np.ndarray, positions_px: np.ndarray) -> tuple[float, float]:
    """The largest and the RMS |offset| over the box the matches cover, from a robust fit of
    ``offset = a + b·x + c·y`` (a pitch, a roll, a focal-length change of one camera).

    Parameters
    ----------
    offsets_px : (N,) ndarray
        Signed rectified offsets.
    positions_px : (N, 2) ndarray
        Where the matches are in the rectified left image.

    Returns
    -------
    (float, float)
        NaN, NaN with fewer than 8 matches (or 8 that fit).
    """
    offsets = np.asarray(offsets_px, dtype=np.float64)
    if len(offsets) < 8:
        return float("nan"), float("nan")
    xy = np.asarray(positions_px, dtype=np.float64)
    A = np.column_stack([np.ones(len(xy)), xy])
    # Start without the matches far from the median (wrong matches that passed the F test, as on
    # repetitive texture): a turn spreads the offsets too, so the bound is wide (5 MADs, 0.5 px at least).
    spread = 1.4826 * np.median(np.abs(offsets - np.median(offsets)))
    keep = np.abs(offsets - np.median(offsets)) <= max(5.0 * spread, 0.5)
    if keep.sum() < 8:
        return float("nan"), float("nan")
    for _ in range(3):
        coef, *_ = np.linalg.lstsq(A[keep], offsets[keep], rcond=None)
        r = offsets - A @ coef
        mad = 1.4826 * np.median(np.abs(r[keep] - np.median(r[keep]))) + 1e-3
        keep = np.abs(r) < 4 * mad
        if keep.sum() < 8:
            return float("nan"), float("nan")
    lo, hi = np.percentile(xy[keep], 2, axis=0), np.percentile(xy[keep], 98, axis=0)
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], 9), np.linspace(lo[1], hi[1], 9))
    fitted = coef[0] + coef[1] * gx + coef[2] * gy
    return float(np.max(np.abs(fitted))), float(np.sqrt(np.mean(fitted**2)))


def _field_fit(checks: list[HealthCheck]) -> tuple[float, float]:
    if not checks:
        return float("nan"), float("nan")
    return vertical_field_px(np.concatenate([c.offsets_px for c in checks]),
                             np.concatenate([c.positions_px for c in checks]))


class HealthMonitor:
    """Watches a rig's rectification on the images it is used on.

    Parameters
    ----------
    rig : StereoSetup, StereoRig or StereoCalibration
        A setup (``epipolar.open_rig``) carries the rectification (else Bouguet's, ``alpha`` 0) and
        the record whose vertical error at calibration is quoted beside the figure; ``rect`` and
        ``calibration`` complete a bare rig.
    rect : Rectification, optional
    options : HealthOptions, optional
    calibration : StereoCalibration, optional

    Examples
    --------
    >>> monitor = HealthMonitor(epipolar.open_rig("rig.json"))  # doctest: +SKIP
    >>> status = monitor.update("left.png", "right.png")          # doctest: +SKIP
    >>> status.status, status.summary                            # doctest: +SKIP
    """

    def __init__(self, rig: RigLike, rect: Rectification | None = None, options: HealthOptions | None = None, *,
                 calibration: StereoCalibration | None = None) -> None:
        if rect is not None and not isinstance(rect, Rectification):
            raise InputError(f"rect: expected a Rectification, got {type(rect).__name__}")
        setup = stereo_setup(rig, rectification=rect, calibration=calibration)
        self.rig = setup.rig
        self.rectification = setup.rectification
        calibration = setup.calibration
        self.options = HealthOptions() if options is None else options
        if not isinstance(self.options, HealthOptions):
            raise InputError(f"options: expected HealthOptions, got {type(options).__name__}")
        self.calibration_vertical_px = (float(calibration.vertical_error_px.median)
                                        if calibration is not None else float("nan"))
        self.checks: deque[HealthCheck] = deque(maxlen=self.options.history)
        self.n_updates = 0

    def for_rig(self, rig: StereoRig, rect: Rectification) -> HealthMonitor:
        """A new monitor with the same options for another rig (a corrected one), history empty."""
        monitor = HealthMonitor(rig, rect, self.options)
        monitor.calibration_vertical_px = self.calibration_vertical_px
        return monitor

    def check_images(self, left: np.ndarray, right: np.ndarray) -> None:
        """Refuse a pair that is not two images of the rig's size.

        Raises
        ------
        InputError
        """
        for name, image, cam in (("left", left, self.rig.left), ("right", right, self.rig.right)):
            if not isinstance(image, np.ndarray) or image.ndim not in (2, 3):
                raise InputError(f"{name} image: expected an image array, got {type(image).__name__}")
            if (image.shape[1], image.shape[0]) != cam.image_size.cv:
                raise InputError(f"{name} image is {image.shape[1]}x{image.shape[0]} but the rig's {name} camera is "
                                 f"{cam.image_size}")

    def add(self, check: HealthCheck) -> HealthStatus:
        """Add the figures of one pair (:func:`health_check` of this rig, made elsewhere) and return the verdict."""
        if not isinstance(check, HealthCheck):
            raise InputError(f"check: expected a HealthCheck, got {type(check).__name__}")
        self.checks.append(check)
        self.n_updates += 1
        return self.status

    def update(self, left: ImageLike, right: ImageLike) -> HealthStatus:
        """Check one raw pair (arrays, image files' paths or ImageReads), add it to the history, and
        return the verdict.

        Raises
        ------
        InputError
            If an image cannot be read, is not 8-bit or not the rig's size.
        """
        left, right = as_image(left, "left image"), as_image(right, "right image")
        self.check_images(left, right)
        return self.add(health_check(self.rig, self.rectification, left, right, options=self.options))

    @property
    def status(self) -> HealthStatus:
        """The verdict over the checks so far (``unknown`` before any)."""
        o = self.options
        checks = list(self.checks)
        offsets = np.concatenate([c.offsets_px for c in checks]) if checks else np.zeros(0)
        n_matched = sum(c.n_matches for c in checks)
        survived = sum(c.n_consistent for c in checks) / n_matched if n_matched else 0.0
        per_check = np.array([c.median_abs_px for c in checks if c.n_consistent >= max(8, o.min_matches // 4)])
        trend = float("nan")
        if len(per_check) >= 3:
            trend = float(np.polyfit(np.arange(len(per_check), dtype=float), per_check, 1)[0])
        worst, _rms = _field_fit(checks)
        focal = offset_focal_px(self.rectification)
        threshold_px = o.threshold_for(focal)
        threshold_deg = o.threshold_deg if o.threshold_px is None else offset_deg(o.threshold_px, focal)
        common: dict[str, Any] = {"trend_px_per_check": trend, "survived_fraction": survived, "n_matches": len(offsets),
                  "n_checks": len(checks), "threshold_px": threshold_px, "threshold_deg": threshold_deg,
                  "focal_px": focal, "calibration_vertical_px": self.calibration_vertical_px,
                  "threshold_in_px": o.threshold_px is not None}
        if len(offsets) < o.min_matches or not math.isfinite(worst):
            return HealthStatus(state=HealthState.UNKNOWN, vertical_px=float("nan"), worst_px=float("nan"),
                                signed_px=float("nan"), **common)
        vertical = float(np.median(np.abs(offsets)))
        state = HealthState.SUSPECT if max(worst, vertical) > threshold_px else HealthState.OK
        return HealthStatus(state=state, vertical_px=vertical, worst_px=worst, signed_px=float(np.median(offsets)),
                            **common)


def check_pair(rig: RigLike, left: ImageLike, right: ImageLike, *, rect: Rectification | None = None,
               options: HealthOptions | None = None,
               calibration: StereoCalibration | None = None) -> tuple[HealthStatus, HealthCheck]:
    """The health check on one raw pair: ``(status, check)``.

    Raises
    ------
    InputError
        If an image is not 8-bit or not the rig's size.
    """
    monitor = HealthMonitor(rig, rect, options, calibration=calibration)
    status = monitor.update(left, right)
    return status, monitor.checks[-1]
