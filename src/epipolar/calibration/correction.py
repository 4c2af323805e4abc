"""A rig that corrects its own rectification: pitch and roll of the right camera, from natural features.

A knock or a flexing mount turns a camera by a fraction of a degree. Features matched
between the two raw images of ordinary pairs show it (:mod:`epipolar.calibration.health`):
after rectification they no longer share a row. Two parts of such a turn can be measured
from the rows alone and repaired:

- **pitch**: a turn about the baseline (the rectified x axis of a side-by-side rig) moves
  every match up or down by about ``f·θ`` (a vertical shift of the rows);
- **roll**: a turn about the viewing axis (rectified z) moves them by ``θ·(x - cx)``, in
  opposite directions on the two sides of the image.

:func:`correct_rig` fits these two angles (a robust least-squares fit of the rectified
vertical offsets of the matches) with their uncertainty, turns the right camera by them
about its own centre (so the intrinsics and the baseline length stay as they were), and
rebuilds the rectification. It refuses, with the reason, when the matches do not determine
the correction: too few of them; all in one region of the image (a roll cannot be told from
a pitch); all at about one distance (a turn of the camera and a shift of it then move the
rows alike: the correction would hold at that distance only); an uncertainty too large; or a
correction that would not lower the vertical error.

A turn about the third axis (**yaw**, about rectified y) and a change of the **baseline
length** move matches *along* their rows, exactly as distance does: no image alone tells them
from depth. With a board of known size in view (:func:`target_disparity_offset`) the depth it
has from its own pose is compared with the depth from disparity, which detects a disparity
offset (a yaw of ``offset / f`` radians, or a baseline off by a fraction): said, not
corrected.

The angles are those of the rotation applied to the right camera, in the rectified right
frame of the rig that was corrected (x right along the baseline, y down, z forward; the
right-hand rule): a positive pitch turns the camera's view upward, a positive roll turns it
clockwise as seen from behind. For a vertical rig (baseline along y), the observable pair is
the turn about the baseline (rectified y) and the roll, and the offsets are along x; the
field names stay ``pitch``/``roll``, with ``vertical`` set.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import cv2
import numpy as np

from epipolar.calibration.health import DEFAULT_THRESHOLD_DEG, offset_deg, offset_focal_px, vertical_field_px
from epipolar.core.checks import check_int, check_real
from epipolar.core.errors import InputError
from epipolar.core.geometry import Pose, as_points
from epipolar.stereo.features import consistent_matches, match_features
from epipolar.stereo.rectification import Rectification, RectifyMethod, rectify_calibrated, rectify_points
from epipolar.stereo.rig import StereoRig

if TYPE_CHECKING:
    from epipolar.calibration.stereo_types import StereoCalibration
    from epipolar.targets.board import Board

__all__ = [
    "CORRECTION_KIND", "correct_rig", "corrected_calibration", "correction_matches", "CorrectionOptions",
    "CorrectionRecord", "CorrectionRefusal", "DisparityOffset", "NOT_OBSERVABLE", "RigCorrection", "rotate_right_camera",
    "target_disparity_offset", "VerticalError",
]


CORRECTION_KIND = "right camera turned about its centre (pitch, roll)"

#: What the correction cannot see, in plain words (written with every correction).
NOT_OBSERVABLE = (
    "a turn about the third axis (yaw) and a change of the baseline length move matches along their rows, as distance "
    "does: the images alone cannot tell them from depth, so neither was corrected; a board of known size in view "
    "detects the disparity offset they cause"
)


class CorrectionRefusal(enum.StrEnum):
    """Why a correction was not made."""

    UNCALIBRATED = "uncalibrated"
    TOO_FEW = "too-few-matches"
    ONE_REGION = "one-image-region"
    ONE_DISTANCE = "one-distance"
    UNCERTAIN = "not-determined"
    NOT_NEEDED = "not-needed"
    NO_GAIN = "no-improvement"


@dataclass(frozen=True, kw_only=True)
class CorrectionOptions:
    """When a correction counts as determined, and when it is worth applying.

    Attributes
    ----------
    min_matches : int
        Fewest matches (consistent with the images' own epipolar geometry) over all pairs.
    min_spread_fraction : float
        The matches must span at least this fraction of the image along the baseline
        (5th to 95th percentile): a roll is told from a pitch by how the offset changes
        across the image.
    min_parallax_spread : float
        The matches must span at least this much of ``disparity / f`` (= baseline / depth,
        5th to 95th percentile): near and far things, so that a turn is told from a shift.
    max_std_deg : float
        Largest standard deviation of either angle for the correction to count as determined.
    min_error_deg : float
        Below this vertical error (the worst over the image, as an angle) the rig needs no
        correction: half the health check's threshold (``check --fix``; run mode's
        auto-correct asks for the threshold itself: only a suspect rig).
    min_gain_deg : float
        A correction is applied only when it lowers the worst vertical error by this much
        (as an angle) ...
    min_gain_fraction : float
        ... and by at least this fraction of it: a turn must explain most of the error (a
        good rig's residual is not a turn, and a fitted one only trims it).
    loss_scale_px : float
        Scale of the robust loss, rectified pixels (offsets much larger count less).
    match_threshold_px : float
        Largest distance of a match from the epipolar line of the F fitted to its images.
    max_features : int
        SIFT features per image.
    """

    min_matches: int = 40
    min_spread_fraction: float = 0.35
    min_parallax_spread: float = 0.01
    max_std_deg: float = 0.02
    min_error_deg: float = 0.5 * DEFAULT_THRESHOLD_DEG
    min_gain_deg: float = 0.01
    min_gain_fraction: float = 0.5
    loss_scale_px: float = 0.5
    match_threshold_px: float = 1.0
    max_features: int = 2000

    def __post_init__(self) -> None:
        check_int(self.min_matches, "min_matches", low=8, what="a whole number of at least 8")
        check_int(self.max_features, "max_features", low=8, what="a whole number of at least 8")
        for name in ("min_spread_fraction", "min_gain_fraction"):
            check_real(getattr(self, name), name, low=0.0, high=1.0, what="a fraction from 0 to 1")
        for name in ("min_parallax_spread", "max_std_deg", "min_error_deg", "min_gain_deg"):
            check_real(getattr(self, name), name, low=0.0, what="a non-negative number")
        for name in ("loss_scale_px", "match_threshold_px"):
            check_real(getattr(self, name), name, low=0.0, low_open=True, what="a positive number of pixels")


@dataclass(frozen=True, kw_only=True)
class VerticalError:
    """The rectified vertical error of a set of matches under one rectification.

    Attributes
    ----------
    median_px : float
        Median |offset| across the epipolar lines, rectified pixels.
    worst_px : float
        The largest |offset| over the part of the image the matches cover, from a fit of
        ``a + b·x + c·y`` (:func:`~epipolar.calibration.health.vertical_field_px`).
    focal_px : float
        The rectified focal length across the lines: ``atan(px / focal_px)`` is the angle.
    n_matches : int
    """

    median_px: float
    worst_px: float
    focal_px: float
    n_matches: int

    @property
    def median_deg(self) -> float:
        return offset_deg(self.median_px, self.focal_px)

    @property
    def worst_deg(self) -> float:
        return offset_deg(self.worst_px, self.focal_px)

    @classmethod
    def of(cls, offsets_px: np.ndarray, positions_px: np.ndarray, focal_px: float) -> VerticalError:
        offsets = np.asarray(offsets_px, dtype=np.float64)
        median = float(np.median(np.abs(offsets))) if len(offsets) else math.nan
        worst, _ = vertical_field_px(offsets, positions_px)
        return cls(median_px=median, worst_px=worst, focal_px=float(focal_px), n_matches=len(offsets))

    def describe(self) -> str:
        """The median over the matches, and the largest offset of the field fitted across the image.

        The field (a pitch, a roll, a focal change) carries no matching noise, so after a good
        correction it may lie below the median of the single matches: it is named for what it
        is, never called the worst of them.
        """
        return (f"{self.median_px:.2f} px median per match, and the offset field fitted across the image reaches "
                f"{self.worst_px:.2f} px ({self.worst_deg:.3f}°)")

    def to_dict(self) -> dict:
        return {k: _num(v, 4) for k, v in (("median_px", self.median_px), ("worst_px", self.worst_px),
                                           ("median_deg", self.median_deg), ("worst_deg", self.worst_deg),
                                           ("focal_px", self.focal_px))} | {"n_matches": self.n_matches}


@dataclass(frozen=True, kw_only=True)
class DisparityOffset:
    """Disparity measured on a board of known size against the disparity its own pose gives.

    Attributes
    ----------
    offset_px : float
        Measured minus expected disparity, pixels (at the board's distance when ``scale`` is
        not determined; else the fit's constant).
    offset_std_px : float
    scale : float
        Measured over expected disparity, when the corners span distances enough to fit it
        (a baseline off by ``scale - 1``); NaN otherwise.
    scale_std : float
    distance_m : float
        Median distance of the corners (depth, rectified left frame).
    n_points : int
        Corners seen in both views, over all pairs.
    focal_px : float
        Rectified focal length along the baseline.
    """

    offset_px: float
    offset_std_px: float
    scale: float
    scale_std: float
    distance_m: float
    n_points: int
    focal_px: float

    @property
    def yaw_deg(self) -> float:
        """The yaw of the right camera that would cause :attr:`offset_px`, degrees."""
        return math.degrees(math.atan(self.offset_px / self.focal_px))

    @property
    def baseline_fraction(self) -> float:
        """The relative baseline error that would cause the offset at :attr:`distance_m` instead."""
        if math.isfinite(self.scale):
            return self.scale - 1.0
        expected = self.focal_px / max(self.distance_m, 1e-12)  # per metre of baseline
        return self.offset_px / expected if expected > 0 else math.nan

    @property
    def summary(self) -> str:
        significant = abs(self.offset_px) > 3 * self.offset_std_px
        head = (f"against the board ({self.n_points} corners, about {self.distance_m:.2f} m away) the disparity is "
                f"off by {self.offset_px:+.2f} ± {self.offset_std_px:.2f} px")
        if math.isfinite(self.scale):
            head += f" and scaled by {self.scale:.4f} ± {self.scale_std:.4f} (a baseline off by {100 * (self.scale - 1):+.2f} %)"
        if not significant:
            return head + ": no disparity offset detected (yaw and baseline agree with the board)"
        return (head + f": as a yaw of {self.yaw_deg:+.3f}° would cause, or a baseline off by "
                f"{100 * self.baseline_fraction:+.1f} % at that distance; not corrected (recalibrate with a board "
                "to tell which)")

    def to_dict(self) -> dict:
        return {"offset_px": _num(self.offset_px, 4), "offset_std_px": _num(self.offset_std_px, 4),
                "scale": _num(self.scale, 6), "scale_std": _num(self.scale_std, 6),
                "distance_m": _num(self.distance_m, 4), "n_points": self.n_points,
                "yaw_deg": _num(self.yaw_deg, 4), "summary": self.summary}


@dataclass(frozen=True, kw_only=True)
class CorrectionRecord:
    """What a rig file says was corrected (one entry of its ``corrections``, oldest first).

    Attributes
    ----------
    pitch_deg, roll_deg : float
        The turn applied to the right camera (see the module), degrees.
    pitch_std_deg, roll_std_deg : float
    n_matches, n_pairs : int
        The evidence: matched features, and pairs they came from.
    before, after : VerticalError
        The vertical error of those matches before and after.
    vertical : bool
    source : str
        The rig file that was corrected, as given.
    created : str
        When (UTC, ISO 8601).
    summary : str
        The correction in plain words.
    disparity_offset : dict or None
        What a board of known size said of yaw and baseline (:meth:`DisparityOffset.to_dict`).
    """

    pitch_deg: float
    roll_deg: float
    pitch_std_deg: float
    roll_std_deg: float
    n_matches: int
    n_pairs: int
    before: VerticalError
    after: VerticalError
    vertical: bool = False
    source: str = ""
    created: str = ""
    summary: str = ""
    disparity_offset: dict | None = None

    @property
    def marker(self) -> str:
        return f"corrected pitch {self.pitch_deg:+.2f}° roll {self.roll_deg:+.2f}°"

    def to_dict(self) -> dict:
        return {
            "kind": CORRECTION_KIND,
            "frame": "rect_right of the rig that was corrected (x along the baseline, y down, z forward)",
            "source": self.source, "created": self.created, "vertical": self.vertical,
            "pitch_deg": _num(self.pitch_deg, 5), "pitch_std_deg": _num(self.pitch_std_deg, 5),
            "roll_deg": _num(self.roll_deg, 5), "roll_std_deg": _num(self.roll_std_deg, 5),
            "n_matches": self.n_matches, "n_pairs": self.n_pairs,
            "vertical_error_before": self.before.to_dict(), "vertical_error_after": self.after.to_dict(),
            "not_observable": NOT_OBSERVABLE, "disparity_offset": self.disparity_offset, "summary": self.summary,
        }


@dataclass(frozen=True, kw_only=True)
class RigCorrection:
    """The outcome of :func:`correct_rig`: what was corrected and by how much, or why not.

    Attributes
    ----------
    applied : bool
        True when the correction is determined and lowers the vertical error: ``rig`` and
        ``rectification`` are then the corrected ones.
    refusal : CorrectionRefusal or None
        Why not (None when applied).
    reason : str
        The refusal in plain words ('' when applied).
    pitch_deg, roll_deg : float
        The turn of the right camera fitted (about the baseline and about the viewing axis,
        rectified right frame of the input rig), degrees; NaN when not fitted.
    pitch_std_deg, roll_std_deg : float
        Their standard deviations (from the scatter of the offsets about the fit).
    n_matches, n_pairs : int
        Matches used (consistent with their images' own epipolar geometry), and pairs.
    before, after : VerticalError
        The vertical error of those matches under the input rig's rectification and under
        the corrected one (``after`` is ``before`` when nothing was fitted).
    rig : StereoRig
        The corrected rig (the input rig when not applied).
    rectification : Rectification
        Its rectification, rebuilt (the input one when not applied).
    input_rig : StereoRig
    input_rectification : Rectification
    vertical : bool
        The rig is stacked vertically (offsets along x).
    disparity_offset : DisparityOffset or None
        Detected against a board of known size, when one was given and seen.
    """

    applied: bool
    refusal: CorrectionRefusal | None
    reason: str
    pitch_deg: float
    roll_deg: float
    pitch_std_deg: float
    roll_std_deg: float
    n_matches: int
    n_pairs: int
    before: VerticalError
    after: VerticalError
    rig: StereoRig = field(repr=False)
    rectification: Rectification = field(repr=False)
    input_rig: StereoRig = field(repr=False)
    input_rectification: Rectification = field(repr=False)
    vertical: bool = False
    disparity_offset: DisparityOffset | None = None

    @property
    def fitted(self) -> bool:
        return math.isfinite(self.pitch_deg) and math.isfinite(self.roll_deg)

    @property
    def marker(self) -> str:
        """``corrected pitch -0.31° roll +0.12°`` (what run mode writes in the file's health line)."""
        return f"corrected pitch {self.pitch_deg:+.2f}° roll {self.roll_deg:+.2f}°"

    @property
    def summary(self) -> str:
        """What was done, or why not, in plain words."""
        fit = ""
        if self.fitted:
            fit = (f"pitch {self.pitch_deg:+.3f} ± {self.pitch_std_deg:.4f}°, roll {self.roll_deg:+.3f} ± "
                   f"{self.roll_std_deg:.4f}° from {self.n_matches} matches in {self.n_pairs} "
                   f"pair{'s' * (self.n_pairs != 1)}")
        if self.applied:
            return (f"{self.marker}: {fit}; vertical error {self.before.describe()} before, "
                    f"{self.after.describe()} after")
        head = f"not corrected: {self.reason}"
        return head + (f" (fitted {fit})" if fit and self.refusal in (CorrectionRefusal.UNCERTAIN,
                                                                       CorrectionRefusal.NOT_NEEDED,
                                                                       CorrectionRefusal.NO_GAIN) else "")

    def record(self, *, source: str = "", created: str = "") -> CorrectionRecord:
        """The record a rig file keeps of this correction.

        Raises
        ------
        InputError
            If the correction was not applied (a refused one is not written into a rig).
        """
        if not self.applied:
            raise InputError(f"this correction was not applied ({self.reason}); there is nothing to record")
        return CorrectionRecord(pitch_deg=self.pitch_deg, roll_deg=self.roll_deg, pitch_std_deg=self.pitch_std_deg,
                                roll_std_deg=self.roll_std_deg, n_matches=self.n_matches, n_pairs=self.n_pairs,
                                before=self.before, after=self.after, vertical=self.vertical, source=source,
                                created=created, summary=self.summary,
                                disparity_offset=None if self.disparity_offset is None
                                else self.disparity_offset.to_dict())

    def to_dict(self) -> dict:
        """Plain JSON values (``epipolar check --fix --json``)."""
        return {
            "applied": self.applied, "refusal": None if self.refusal is None else self.refusal.value,
            "reason": self.reason, "vertical": self.vertical,
            "pitch_deg": _num(self.pitch_deg, 5), "pitch_std_deg": _num(self.pitch_std_deg, 5),
            "roll_deg": _num(self.roll_deg, 5), "roll_std_deg": _num(self.roll_std_deg, 5),
            "n_matches": self.n_matches, "n_pairs": self.n_pairs,
            "vertical_error_before": self.before.to_dict(), "vertical_error_after": self.after.to_dict(),
            "not_observable": NOT_OBSERVABLE,
            "disparity_offset": None if self.disparity_offset is None else self.disparity_offset.to_dict(),
            "summary": self.summary,
        }


def _num(x: float, nd: int) -> float | None:
    return round(float(x), nd) if math.isfinite(x) else None


# The rotation of the right camera
def _rotation(axis_angles: np.ndarray) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(axis_angles, dtype=np.float64).reshape(3, 1))[0]


def _axes(vertical: bool) -> tuple[int, int]:
    """(index of the observable tilt axis, index of the axis offsets are measured along)."""
    return (1, 0) if vertical else (0, 1)


def rotate_right_camera(rig: StereoRig, rect: Rectification, pitch_deg: float, roll_deg: float) -> StereoRig:
    """The rig with its right camera turned about its own centre by a pitch and a roll.

    The angles are about the baseline axis and the viewing axis of ``rect``'s rectified right
    frame (see the module). The right camera's centre stays where it was, so the baseline
    length is unchanged: ``R' = ΔR·R``, ``t' = ΔR·t`` with ``ΔR = R2ᵀ·Rot(ω)·R2``.
    """
    tilt, _ = _axes(rect.vertical)
    omega = np.zeros(3)
    omega[tilt], omega[2] = math.radians(pitch_deg), math.radians(roll_deg)
    R2 = np.asarray(rect.R2, dtype=np.float64)
    delta = R2.T @ _rotation(omega) @ R2
    pose = rig.right_from_left
    return StereoRig(rig.left, rig.right, Pose(delta @ pose.R, delta @ pose.t))


def _rebuilt_rectification(rig: StereoRig, rect: Rectification, corrected: StereoRig, omega: np.ndarray) -> Rectification:
    """A rectification of the corrected rig: Bouguet's again where ``rect`` was Bouguet's of the rig;
    for an imported rectified set (or any other), the same projections with the right camera's
    rotation turned back (``R2' = Rot(ω)ᵀ·R2``), which keeps its image geometry and ``doffs``."""
    if math.isfinite(rect.alpha):
        again = rectify_calibrated(rig, alpha=rect.alpha, image_size=rect.image_size)
        same = all(np.allclose(getattr(again, k), getattr(rect, k), atol=1e-9, rtol=1e-7)
                   for k in ("R1", "R2", "P1", "P2"))
        if same:
            return rectify_calibrated(corrected, alpha=rect.alpha, image_size=rect.image_size)
    return dataclasses.replace(rect, R2=_rotation(omega).T @ np.asarray(rect.R2, dtype=np.float64))


# The matches
def correction_matches(rig: StereoRig, pairs: Sequence[tuple[np.ndarray, np.ndarray]], *,
                       options: CorrectionOptions | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
    """Raw feature matches of each pair, consistent with a fundamental matrix of that pair alone.

    Parameters
    ----------
    rig : StereoRig
        Its cameras undistort the pixels for the F fit (the rig's pose is not used).
    pairs : sequence of (left, right) raw images

    Returns
    -------
    list of (left_px (N, 2), right_px (N, 2))
    """
    o = CorrectionOptions() if options is None else options
    out = []
    for left, right in pairs:
        a, b = match_features(left, right, max_features=o.max_features)
        out.append(consistent_matches(a, b, rig.left, rig.right, threshold_px=o.match_threshold_px))
    return out


class _Model:
    """Rectified offsets of the matches as a function of the turn ω of the right camera."""

    def __init__(self, rig: StereoRig, rect: Rectification, left_px: np.ndarray, right_px: np.ndarray) -> None:
        self.tilt, self.k = _axes(rect.vertical)
        self.j = 1 - self.k  # along the baseline
        nl = np.column_stack([rig.left.normalize(left_px), np.ones(len(left_px))])
        nr = np.column_stack([rig.right.normalize(right_px), np.ones(len(right_px))])
        self.ml = nl @ np.asarray(rect.R1, dtype=np.float64).T
        self.mr = nr @ np.asarray(rect.R2, dtype=np.float64).T
        P1, P2 = np.asarray(rect.P1, dtype=np.float64), np.asarray(rect.P2, dtype=np.float64)
        self.P2 = P2
        k, j = self.k, self.j
        self.ul = P1[k, k] * self.ml[:, k] / self.ml[:, 2] + P1[k, 2]
        self.positions = rectify_points(rig.left, rect.R1, rect.P1, left_px)
        xl = P1[j, j] * self.ml[:, j] / self.ml[:, 2] + P1[j, 2]
        xr = P2[j, j] * self.mr[:, j] / self.mr[:, 2] + P2[j, 2]
        self.disparity = xl - xr  # along the baseline, rectified pixels (sign as P2's)
        self.focal = float(abs(P1[k, k]))
        self.focal_baseline_axis = float(abs(P1[j, j]))

    def subset(self, keep: np.ndarray) -> _Model:
        """The same model over the matches in ``keep`` (offsets only)."""
        sub = object.__new__(_Model)
        sub.tilt, sub.k, sub.j, sub.P2, sub.focal = self.tilt, self.k, self.j, self.P2, self.focal
        sub.mr, sub.ul = self.mr[keep], self.ul[keep]
        return sub

    def omega(self, params: np.ndarray) -> np.ndarray:
        w = np.zeros(3)
        w[self.tilt], w[2] = params[0], params[1]
        return w

    def offsets(self, params: np.ndarray) -> np.ndarray:
        m = self.mr @ _rotation(self.omega(params))  # Rot(ω)ᵀ·m for each row m
        k = self.k
        return self.P2[k, k] * m[:, k] / m[:, 2] + self.P2[k, 2] - self.ul


def _fit(model: _Model, scale_px: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Robust fit of (tilt, roll), radians: the values, their covariance, and the inlier mask."""
    from scipy.optimize import least_squares

    x0 = np.zeros(2)
    sol = least_squares(model.offsets, x0, loss="soft_l1", f_scale=scale_px, x_scale=1e-3, method="trf")
    r = model.offsets(sol.x)
    mad = 1.4826 * float(np.median(np.abs(r - np.median(r))))
    inliers = np.abs(r) <= max(4.0 * mad, 0.05)
    # A plain least-squares step on the inliers, and its covariance from their scatter.
    sub = model.subset(inliers)
    sol = least_squares(sub.offsets, sol.x, x_scale=1e-3, method="lm")
    r = sub.offsets(sol.x)
    n = len(r)
    J = sol.jac
    s2 = float(r @ r) / max(n - 2, 1)
    try:
        cov = s2 * np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        cov = np.full((2, 2), np.inf)
    return sol.x, cov, inliers


def _spread(values: np.ndarray) -> tuple[float, float]:
    lo, hi = np.percentile(values, [5, 95])
    return float(lo), float(hi)


def correct_rig(rig: StereoRig, rect: Rectification, matches: Sequence[tuple[np.ndarray, np.ndarray]], *,
                options: CorrectionOptions | None = None, require_error_deg: float | None = None,
                disparity_offset: DisparityOffset | None = None) -> RigCorrection:
    """Re-estimate the pitch and roll of the right camera from natural-feature matches, and say why not.

    Parameters
    ----------
    rig : StereoRig
        The rig as its file describes it.
    rect : Rectification
        Its rectification (calibrated: Bouguet's, or an imported rectified set).
    matches : sequence of (left_px (N, 2), right_px (N, 2))
        Raw pixels of matched features, one item per pair, already consistent with each
        pair's own epipolar geometry (:func:`correction_matches`, or the health checks'
        ``left_px``/``right_px``).
    options : CorrectionOptions, optional
    require_error_deg : float, optional
        Apply only when the worst vertical error before is above this angle (run mode passes
        the health threshold: a correction only for a rig that is suspect). Default:
        ``options.min_error_deg``.
    disparity_offset : DisparityOffset, optional
        A board's verdict on yaw and baseline, carried into the result.

    Returns
    -------
    RigCorrection
        ``applied`` with the corrected rig and rectification, or the refusal and its reason.

    Raises
    ------
    InputError
        If a match array is not (N, 2) or the two sides of a pair differ in length.

    Examples
    --------
    >>> fix = correct_rig(rig, rect, correction_matches(rig, [(left, right)]))   # doctest: +SKIP
    >>> fix.applied, fix.summary                                                  # doctest: +SKIP
    (True, 'corrected pitch -0.31° roll +0.12°: ...')
    """
    o = CorrectionOptions() if options is None else options
    if not isinstance(o, CorrectionOptions):
        raise InputError(f"options: expected CorrectionOptions, got {type(o).__name__}")
    if not isinstance(rect, Rectification):
        raise InputError(f"rect: expected a Rectification, got {type(rect).__name__}")
    lefts, rights = [], []
    for i, pair in enumerate(matches):
        try:
            a, b = pair
        except (TypeError, ValueError):
            raise InputError(f"matches[{i}]: expected (left_px, right_px), got {type(pair).__name__}") from None
        a, b = as_points(a, dim=2, name=f"matches[{i}][0]"), as_points(b, dim=2, name=f"matches[{i}][1]")
        if len(a) != len(b):
            raise InputError(f"matches[{i}]: the two sides differ in length ({len(a)} and {len(b)})")
        lefts.append(a)
        rights.append(b)
    n_pairs = len(lefts)
    left_px = np.concatenate(lefts) if lefts else np.zeros((0, 2))
    right_px = np.concatenate(rights) if rights else np.zeros((0, 2))
    n = len(left_px)
    focal = offset_focal_px(rect)
    nan = math.nan

    def refuse(refusal: CorrectionRefusal, reason: str, before: VerticalError, *,
               fit: tuple[float, float, float, float] = (nan, nan, nan, nan),
               after: VerticalError | None = None) -> RigCorrection:
        return RigCorrection(applied=False, refusal=refusal, reason=reason, pitch_deg=fit[0], roll_deg=fit[1],
                             pitch_std_deg=fit[2], roll_std_deg=fit[3], n_matches=n, n_pairs=n_pairs, before=before,
                             after=before if after is None else after, rig=rig, rectification=rect, input_rig=rig,
                             input_rectification=rect, vertical=bool(rect.vertical),
                             disparity_offset=disparity_offset)

    empty = VerticalError(median_px=nan, worst_px=nan, focal_px=focal, n_matches=n)
    if not rect.has_metric_depth or rect.method is not RectifyMethod.BOUGUET or rect.raw_pixels:
        return refuse(CorrectionRefusal.UNCALIBRATED, "the rectification is not a calibrated one (Hartley's method "
                      "has no rig to correct): calibrate the rig with a board first", empty)
    pairs_text = f"{n_pairs} pair{'s' * (n_pairs != 1)}"
    if n < o.min_matches:
        return refuse(CorrectionRefusal.TOO_FEW, f"only {n} matched features consistent with their images' own "
                      f"epipolar geometry over {pairs_text} (at least {o.min_matches} needed): use more pairs, or "
                      "scenes with more texture", empty)
    model = _Model(rig, rect, left_px, right_px)
    zero = np.zeros(2)
    before = VerticalError.of(model.offsets(zero), model.positions, focal)
    j = model.j
    size = rect.image_size.cv[j]
    lo, hi = _spread(model.positions[:, j])
    if (hi - lo) < o.min_spread_fraction * size:
        axis = "x" if j == 0 else "y"
        return refuse(CorrectionRefusal.ONE_REGION, f"the {n} matches lie in one region of the image ({axis} "
                      f"{lo:.0f} to {hi:.0f} px of {size}, less than {100 * o.min_spread_fraction:.0f} % of it): a "
                      "roll cannot be told from a pitch; use scenes textured across the whole view", before)
    parallax = model.disparity / model.focal_baseline_axis  # baseline / depth, up to the sign
    plo, phi = _spread(parallax)
    if (phi - plo) < o.min_parallax_spread:
        d_lo, d_hi = _spread(model.disparity)
        Q = np.asarray(rect.Q, dtype=np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            z = float(Q[2, 3] / (Q[3, 2] * np.median(model.disparity) + Q[3, 3]))
        where = f"about {z:.1f} m away" if math.isfinite(z) and z > 0 else "far away"
        return refuse(CorrectionRefusal.ONE_DISTANCE, f"all {n} matches lie at about one distance ({where}: "
                      f"disparities {d_lo:.1f} to {d_hi:.1f} px), as on one plane: a turn of the right camera and a "
                      "shift of it move their rows alike, so the correction would hold at that distance only; use "
                      "scenes with near and far things", before)
    params, cov, inliers = _fit(model, o.loss_scale_px)
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    fit = (math.degrees(params[0]), math.degrees(params[1]), math.degrees(std[0]), math.degrees(std[1]))
    corrected = rotate_right_camera(rig, rect, fit[0], fit[1])
    new_rect = _rebuilt_rectification(rig, rect, corrected, model.omega(params))
    new_model = _Model(corrected, new_rect, left_px, right_px)
    after = VerticalError.of(new_model.offsets(zero), new_model.positions, offset_focal_px(new_rect))
    needed = o.min_error_deg if require_error_deg is None else float(require_error_deg)
    if not before.worst_deg > needed:
        return refuse(CorrectionRefusal.NOT_NEEDED, f"the rig needs no correction: its vertical error is "
                      f"{before.describe()}, within {needed:g}° (it would be {after.describe()})", before, fit=fit,
                      after=after)
    gain = before.worst_deg - after.worst_deg
    if not (gain >= o.min_gain_deg and gain >= o.min_gain_fraction * before.worst_deg):
        return refuse(CorrectionRefusal.NO_GAIN, f"a turn of the right camera does not explain the vertical error "
                      f"({before.describe()} before, {after.describe()} after the best one; a correction must remove "
                      f"at least {100 * o.min_gain_fraction:.0f} % of it): the error is something else (a lens that "
                      "moved, a changed focal length, a camera that shifted) or too small to tell from the scene",
                      before, fit=fit, after=after)
    if not np.all(np.isfinite(std)) or max(fit[2], fit[3]) > o.max_std_deg:
        return refuse(CorrectionRefusal.UNCERTAIN, f"the matches do not pin the correction down (± {fit[2]:.3f}° "
                      f"pitch, ± {fit[3]:.3f}° roll; at most ± {o.max_std_deg:g}° needed): use more pairs with "
                      "texture across the view", before, fit=fit)
    return RigCorrection(applied=True, refusal=None, reason="", pitch_deg=fit[0], roll_deg=fit[1],
                         pitch_std_deg=fit[2], roll_std_deg=fit[3], n_matches=n, n_pairs=n_pairs, before=before,
                         after=after, rig=corrected, rectification=new_rect, input_rig=rig, input_rectification=rect,
                         vertical=bool(rect.vertical), disparity_offset=disparity_offset)


def corrected_calibration(calibration: StereoCalibration, correction: RigCorrection) -> StereoCalibration:
    """The calibration record with the corrected rig and rectification in it (intrinsics, errors and
    pairs as calibrated: they describe the cameras, which the correction keeps)."""
    return dataclasses.replace(calibration, rig=correction.rig, rectification=correction.rectification)


# Yaw and baseline: what a board of known size tells
def target_disparity_offset(rig: StereoRig, rect: Rectification, pairs: Sequence[tuple[np.ndarray, np.ndarray]],
                            board: Board) -> DisparityOffset | None:
    """The disparity offset against a board of known size, over pairs that show it in both views.

    The board's pose in the left camera (``solvePnP`` with the left intrinsics only) gives
    each corner's depth without the stereo rig; the rig's rectification gives its disparity.
    A yaw of the right camera, or a wrong baseline length, shows as measured minus expected
    disparity. Detection only: nothing is corrected.

    Returns
    -------
    DisparityOffset or None
        None when no pair shows the board in both views.
    """
    from epipolar.detection.detect import detect_board

    Q = np.asarray(rect.Q, dtype=np.float64)
    j = 1 if rect.vertical else 0
    measured, expected, depths = [], [], []
    for left, right in pairs:
        dl, dr = detect_board(left, board), detect_board(right, board)
        if not (dl.found and dr.found):
            continue
        common, il, ir = np.intersect1d(np.asarray(dl.ids), np.asarray(dr.ids), return_indices=True)
        if len(common) < 6:
            continue
        obj = np.asarray(board.points_board, dtype=np.float64)[common]
        pl, pr = np.asarray(dl.corners_px, dtype=np.float64)[il], np.asarray(dr.corners_px, dtype=np.float64)[ir]
        if rig.left.is_fisheye:
            undist = rig.left.normalize(pl)
            ok, rvec, tvec = cv2.solvePnP(obj, undist, np.eye(3), None, flags=cv2.SOLVEPNP_ITERATIVE)
        else:
            ok, rvec, tvec = cv2.solvePnP(obj, pl, rig.left.K, rig.left.dist, flags=cv2.SOLVEPNP_ITERATIVE)
        if not ok:
            continue
        p_left = obj @ cv2.Rodrigues(rvec)[0].T + tvec.reshape(3)
        z = (p_left @ np.asarray(rect.R1, dtype=np.float64).T)[:, 2]
        rl = rectify_points(rig.left, rect.R1, rect.P1, pl)
        rr = rectify_points(rig.right, rect.R2, rect.P2, pr)
        measured.append(rl[:, j] - rr[:, j])
        expected.append((Q[2, 3] / z - Q[3, 3]) / Q[3, 2])
        depths.append(z)
    if not measured:
        return None
    dm, de, z = np.concatenate(measured), np.concatenate(expected), np.concatenate(depths)
    diff = dm - de
    n = len(diff)
    focal = float(abs(rect.P1[j, j]))
    lo, hi = _spread(de)
    scale = scale_std = math.nan
    if hi - lo > 0.2 * float(np.median(np.abs(de))):  # distances spread enough to tell a scale from an offset
        A = np.column_stack([np.ones(n), de])
        coef, *_ = np.linalg.lstsq(A, dm, rcond=None)
        r = dm - A @ coef
        cov = float(r @ r) / max(n - 2, 1) * np.linalg.inv(A.T @ A)
        offset, offset_std = float(coef[0]), float(math.sqrt(cov[0, 0]))
        scale, scale_std = float(coef[1]), float(math.sqrt(cov[1, 1]))
    else:
        offset = float(np.median(diff))
        offset_std = float(1.2533 * np.std(diff) / math.sqrt(n))  # the median's standard error
    return DisparityOffset(offset_px=offset, offset_std_px=offset_std, scale=scale, scale_std=scale_std,
                           distance_m=float(np.median(z)), n_points=n, focal_px=focal)
