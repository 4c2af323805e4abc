"""3-D tracking of a coloured object with a calibrated stereo rig, with honest uncertainty.

Per frame (:class:`Tracker`):

1. **Segmentation** (:func:`detect_blobs`): threshold in HSV (:class:`ColorRange`, hue may
   wrap around red), a morphological opening and closing, connected components; each
   blob's centroid (image moments, sub-pixel) and the centroid's standard deviation
   (:func:`centroid_sigma_px`).
2. **Pairing** under the **epipolar gate**: every left blob is paired with every right
   blob (the largest few of each); a pair whose right centroid lies farther than the
   gate from the epipolar line of the left one (undistorted pixels), or whose
   triangulated point is not in front of both cameras, is rejected, and the count of
   rejected pairs is reported. Of the pairs left, the one nearest the filter's
   prediction (Mahalanobis distance) wins once tracking, the largest before.
3. **Triangulation** (:func:`triangulate_points`): both centroids are undistorted to
   normalised coordinates with each camera's own model and triangulated in the **left
   camera frame** (x right, y down, z forward, metres): a linear solution refined by
   Gauss–Newton on the reprojection error weighted by each centroid's σ. The 3x3
   covariance is the Gauss–Newton one, ``(Jᵀ Σ⁻¹ J)⁻¹``, with the centroid σ carried
   through the undistortion's own Jacobian.
4. **Filtering** (:class:`ConstantVelocityFilter`): a constant-velocity Kalman filter
   with white acceleration noise smooths and predicts. When the object is missing in
   either view the output says ``lost``; tracking resumes when it returns, and after a
   gap longer than ``max_gap_s`` the filter starts afresh.

``sigma_m`` is everywhere ``sqrt(trace(C))`` of a 3x3 position covariance ``C``: the RMS
length of the 3-D error vector (for a well-modelled error, the RMS of |error| / sigma_m
is 1). Outputs (CSV, JSON lines, UDP datagrams) are described in ``docs/tracking.md``.
"""

from __future__ import annotations

import enum
import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from epipolar.calibration.setups import RigLike, stereo_setup
from epipolar.core.camera import CameraModel, ImageSize
from epipolar.core.checks import check_int, check_real
from epipolar.core.errors import InputError
from epipolar.sources.images import ImageLike, as_image
from epipolar.stereo.epipolar import epipolar_distances_normalized
from epipolar.stereo.rectification import Rectification
from epipolar.stereo.triangulation import (
    normalize_with_jacobian,
    triangulate_normalized,
)
from epipolar.tracking.blobs import Blob, detect_blobs
from epipolar.tracking.color import COLORS, ColorRange, check_color_image, parse_color
from epipolar.tracking.filter import ConstantVelocityFilter

__all__ = [
    "DenseStats", "draw_track", "TRACK_FORMAT", "track_pairs", "Tracker", "TrackOptions", "TrackPoint",
    "TrackState",
]


TRACK_FORMAT = "epipolar.track/1"


# The tracker
class TrackState(enum.StrEnum):
    """``tracked``: measured in both views this frame; ``lost``: not (no position given)."""

    TRACKED = "tracked"
    LOST = "lost"


@dataclass(frozen=True, kw_only=True)
class TrackOptions:
    """How :class:`Tracker` finds, pairs and filters the object.

    Attributes
    ----------
    color : ColorRange
        The object's colour (:func:`parse_color`).
    min_area_px : int
        Smallest blob, pixels.
    max_candidates : int
        Largest blobs per view considered for pairing.
    clean_px : int
        Morphological opening/closing size, pixels.
    gate_px : float
        Epipolar gate: a pair is rejected when the right centroid is farther than
        ``max(gate_px, gate_sigmas * σ)`` from the epipolar line of the left one
        (σ combines both centroids' σ).
    gate_sigmas : float
    accel_sigma_m_s2 : float
        The filter's acceleration noise, m/s².
    max_gap_s : float
        After a loss longer than this the filter starts afresh when the object returns.
    floor_sigma_px : float
        Lower bound of a centroid's σ, pixels.
    filter : bool
        False: report the raw triangulated positions (no smoothing, no prediction).
    dense : bool
        Also compute disparity over the object (rectify + SGBM + reproject) and report its
        pixels' min, max and mean X, Y, Z (the source's way).
    near_m, far_m : float
        Working range for the dense mode's disparity search, metres.
    """

    color: ColorRange = COLORS["red"]
    min_area_px: int = 6
    max_candidates: int = 4
    clean_px: int = 3
    gate_px: float = 2.0
    gate_sigmas: float = 4.0
    accel_sigma_m_s2: float = 6.0
    max_gap_s: float = 0.5
    floor_sigma_px: float = 0.02
    filter: bool = True
    dense: bool = False
    near_m: float = 0.5
    far_m: float = 10.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "color", parse_color(self.color))
        for name, low in (("min_area_px", 1), ("max_candidates", 1), ("clean_px", 0)):
            v = getattr(self, name)
            check_int(v, f"TrackOptions.{name}", low=low)
        for name in ("gate_px", "gate_sigmas", "accel_sigma_m_s2", "max_gap_s", "floor_sigma_px", "near_m", "far_m"):
            v = getattr(self, name)
            object.__setattr__(self, name, check_real(v, f"TrackOptions.{name}", low=0.0, low_open=True))
        if self.far_m <= self.near_m:
            raise InputError(f"TrackOptions: far_m ({self.far_m:g}) must be beyond near_m ({self.near_m:g})")


@dataclass(frozen=True)
class DenseStats:
    """The object's pixels measured by dense disparity, left camera frame, metres.

    Attributes
    ----------
    mean_m, min_m, max_m : (3,) ndarray
        Mean, minimum and maximum of X, Y, Z over the object's pixels with a measured
        disparity. These are points on the object's **visible surface**: for a ball the
        mean lies about ``2/3`` of a radius nearer than its centre.
    n_pixels : int
    """

    mean_m: np.ndarray
    min_m: np.ndarray
    max_m: np.ndarray
    n_pixels: int


_NAN3 = np.full(3, np.nan)

# Half size of the search window around a prediction beyond its 4-sigma spread, pixels
# (room for the object itself).
_WINDOW_MARGIN_PX = 40.0


@dataclass(frozen=True, eq=False, kw_only=True)
class TrackPoint:
    """What the tracker says about one frame.

    Attributes
    ----------
    frame : int
        0, 1, 2, ...
    time_s : float
        Seconds since the first frame.
    state : TrackState
    position_m : (3,) ndarray
        The filtered position, **left camera frame** (x right, y down, z forward), metres;
        NaN when ``lost``.
    sigma_m : float
        ``sqrt(trace(covariance_m2))``, metres; NaN when lost.
    covariance_m2 : (3, 3) ndarray or None
        Covariance of ``position_m``, m² (None when read back from a CSV file).
    measured_m : (3,) ndarray
        This frame's triangulated position, before filtering (NaN when lost).
    measured_sigma_m : float
        Its ``sqrt(trace)`` from the centroid σ propagated through the triangulation.
    left_px, right_px : (2,) ndarray
        The chosen blobs' centroids, raw pixels (NaN when not found).
    epipolar_px : float
        Distance of the right centroid to the left one's epipolar line, pixels.
    candidates : (int, int)
        Blobs considered in the left and right view.
    rejected : int
        Blob pairs the epipolar gate (or the in-front check) rejected.
    detail : str
        Plain words: why the object is lost, or what was rejected; empty otherwise.
    dense : DenseStats or None
        With ``TrackOptions(dense=True)``, on frames where it is found.
    timings_ms : dict of str to float
        ``segment``, ``triangulate``, ``filter`` and (dense mode) ``dense``, milliseconds.
    """

    frame: int
    time_s: float
    state: TrackState
    position_m: np.ndarray = field(default_factory=lambda: _NAN3.copy())
    sigma_m: float = math.nan
    covariance_m2: np.ndarray | None = None
    measured_m: np.ndarray = field(default_factory=lambda: _NAN3.copy())
    measured_sigma_m: float = math.nan
    left_px: np.ndarray = field(default_factory=lambda: np.full(2, np.nan))
    right_px: np.ndarray = field(default_factory=lambda: np.full(2, np.nan))
    epipolar_px: float = math.nan
    candidates: tuple[int, int] = (0, 0)
    rejected: int = 0
    detail: str = ""
    dense: DenseStats | None = None
    timings_ms: dict = field(default_factory=dict)

    @property
    def tracked(self) -> bool:
        return self.state is TrackState.TRACKED

    def to_dict(self) -> dict:
        """The JSON form (``docs/tracking.md``); NaN becomes null."""
        def num(v):
            v = float(v)
            return v if math.isfinite(v) else None

        def vec(a):
            return [num(v) for v in np.asarray(a).ravel()]

        return {
            "format": TRACK_FORMAT, "frame": int(self.frame), "time_s": num(self.time_s),
            "state": self.state.value,
            "x_m": num(self.position_m[0]), "y_m": num(self.position_m[1]), "z_m": num(self.position_m[2]),
            "sigma_m": num(self.sigma_m),
            "covariance_m2": None if self.covariance_m2 is None or not self.tracked
            else [vec(row) for row in self.covariance_m2],
            "measured_m": vec(self.measured_m) if self.tracked else None,
            "measured_sigma_m": num(self.measured_sigma_m),
            "left_px": vec(self.left_px), "right_px": vec(self.right_px), "epipolar_px": num(self.epipolar_px),
            "candidates": list(self.candidates), "rejected": int(self.rejected), "detail": self.detail,
            "dense": None if self.dense is None else {
                "mean_m": vec(self.dense.mean_m), "min_m": vec(self.dense.min_m), "max_m": vec(self.dense.max_m),
                "n_pixels": int(self.dense.n_pixels)},
        }


def _check_frame(image, side: str, camera: CameraModel) -> np.ndarray:
    image = check_color_image(image, f"{side} frame")
    size = ImageSize.of(image)
    if size != camera.image_size:
        raise InputError(f"the {side} frame is {size} but the rig's {side} camera is {camera.image_size}; "
                         "the rig must be calibrated at the size the cameras deliver")
    return image


class Tracker:
    """Track one coloured object through stereo frames: raw pair in, :class:`TrackPoint` out.

    Parameters
    ----------
    rig : StereoSetup, StereoRig or StereoCalibration
    options : TrackOptions
    rect : Rectification, optional
        For the dense mode (default: the setup's, else Bouguet's, built when first needed).

    Examples
    --------
    >>> tracker = Tracker(rig, TrackOptions(color=parse_color("red")))   # doctest: +SKIP
    >>> point = tracker.update(left_bgr, right_bgr, time_s=0.0)           # doctest: +SKIP
    >>> point.state, point.position_m, point.sigma_m                      # doctest: +SKIP
    """

    def __init__(self, rig: RigLike, options: TrackOptions = TrackOptions(), *,
                 rect: Rectification | None = None) -> None:
        setup = stereo_setup(rig, rectification=rect)
        if not isinstance(options, TrackOptions):
            raise InputError(f"options: expected TrackOptions, got {type(options).__name__}")
        self.rig = setup.rig
        rect = setup.stored_rectification
        self.options = options
        self.filter = ConstantVelocityFilter(accel_sigma_m_s2=options.accel_sigma_m_s2)
        self.frame = 0
        self._last_seen_s: float | None = None
        self._rect = rect
        self._dense = None

    def reset(self) -> None:
        self.filter.reset()
        self._last_seen_s = None

    def _dense_engine(self):
        if self._dense is None:
            from epipolar.depth.stereo_depth import StereoDepth

            self._dense = StereoDepth(self.rig, self._rect, near_m=self.options.near_m, far_m=self.options.far_m)
        return self._dense

    def update(self, left: ImageLike, right: ImageLike, time_s: float) -> TrackPoint:
        """Process one raw stereo pair (arrays, image files' paths or ImageReads) taken at ``time_s`` seconds.

        Raises
        ------
        InputError
            If a frame cannot be read or is not an 8-bit colour image of the rig's size.
        """
        left, right = as_image(left, "left frame"), as_image(right, "right frame")
        o = self.options
        left = _check_frame(left, "left", self.rig.left)
        right = _check_frame(right, "right", self.rig.right)
        frame = self.frame
        self.frame += 1
        time_s = float(time_s)
        # A long gap: forget the old track.
        if self.filter.active and self._last_seen_s is not None and time_s - self._last_seen_s > o.max_gap_s:
            self.filter.reset()
        predicted = self.filter.predict(time_s) if (o.filter and self.filter.active) else None
        labels: list = []
        kw: dict[str, Any] = {"min_area_px": o.min_area_px, "max_blobs": o.max_candidates, "clean_px": o.clean_px,
              "floor_sigma_px": o.floor_sigma_px}
        windows = self._windows(predicted) if predicted is not None and not o.dense else None
        timings = {"segment": 0.0, "triangulate": 0.0}
        pairing = None
        # Once tracking, look near the prediction first; the whole frames when that finds no good pair.
        for roi in ([windows, None] if windows is not None else [None]):
            t_a = time.perf_counter()
            if roi is None:
                labels.clear()
                blobs_l = detect_blobs(left, o.color, labels_out=labels, **kw)
                blobs_r = detect_blobs(right, o.color, **kw)
            else:
                blobs_l = detect_blobs(left, o.color, roi=roi[0], **kw)
                blobs_r = detect_blobs(right, o.color, roi=roi[1], **kw) if blobs_l else []
            t_b = time.perf_counter()
            timings["segment"] += 1000 * (t_b - t_a)
            pairing = self._pair(blobs_l, blobs_r) if blobs_l and blobs_r else None
            timings["triangulate"] += 1000 * (time.perf_counter() - t_b)
            if pairing is not None and pairing[-1].any():
                break
        candidates = (len(blobs_l), len(blobs_r))

        def lost(detail: str, rejected: int = 0, **kw) -> TrackPoint:
            t_c = time.perf_counter()
            if self.filter.active:
                self.filter.coast(time_s)
            timings["filter"] = 1000 * (time.perf_counter() - t_c)
            return TrackPoint(frame=frame, time_s=time_s, state=TrackState.LOST, candidates=candidates, rejected=rejected,
                              detail=detail, timings_ms=timings, **kw)

        if pairing is None:
            where = "either view" if not blobs_l and not blobs_r else ("the left view" if not blobs_l
                                                                       else "the right view")
            return lost(f"no {o.color} blob in {where}")
        pl, pr, il, ir, epi, gate, points, covs, ok = pairing
        rejected = int((~ok).sum())
        if not ok.any():
            k = int(np.argmin(epi))
            why = (f"{rejected} blob pair{'s' if rejected != 1 else ''} rejected by the epipolar gate (nearest "
                   f"{epi[k]:.1f} px from the epipolar line, gate {gate[k]:.1f} px)")
            if np.isfinite(points[k]).all() or epi[k] > gate[k]:
                return lost(why, rejected)
            return lost(f"{rejected} blob pair(s) rejected: the rays do not meet in front of both cameras", rejected)
        good = [int(k) for k in np.flatnonzero(ok)]
        if predicted is not None:
            x_pred, P_pred = predicted
            d2 = []
            for k in good:
                diff = points[k] - x_pred[:3]
                d2.append(float(diff @ np.linalg.solve(P_pred[:3, :3] + covs[k], diff)))
            k = int(good[int(np.argmin(d2))])
        else:
            area = np.array([blobs_l[i].area_px + blobs_r[j].area_px for i, j in zip(il[good], ir[good])])
            k = int(good[int(np.argmax(area))])
        point, cov = points[k], covs[k]
        t2 = time.perf_counter()
        if o.filter:
            if self.filter.active:
                self.filter.update(point, cov, time_s)
            else:
                self.filter.start(point, cov, time_s)
            position, P = self.filter.x[:3].copy(), self.filter.P[:3, :3].copy()
        else:
            position, P = point.copy(), cov.copy()
        self._last_seen_s = time_s
        timings["filter"] = 1000 * (time.perf_counter() - t2)
        dense = None
        if o.dense:
            t3 = time.perf_counter()
            dense = self._dense_stats(left, right, labels[0], blobs_l[il[k]].label)
            timings["dense"] = 1000 * (time.perf_counter() - t3)
        detail = ""
        if rejected:
            detail = f"{rejected} other blob pair{'s' if rejected != 1 else ''} rejected by the epipolar gate"
        elif len(good) > 1:
            detail = f"{len(good)} blob pairs passed the epipolar gate; chose the " + (
                "nearest to the prediction" if predicted is not None else "largest")
        return TrackPoint(frame=frame, time_s=time_s, state=TrackState.TRACKED, position_m=position,
                          sigma_m=float(np.sqrt(np.trace(P))), covariance_m2=P,
                          measured_m=point.copy(), measured_sigma_m=float(np.sqrt(np.trace(cov))), left_px=pl[il[k]].copy(),
                          right_px=pr[ir[k]].copy(),
                          epipolar_px=float(epi[k]), candidates=candidates, rejected=rejected, detail=detail, dense=dense,
                          timings_ms=timings)

    def _pair(self, blobs_l: list[Blob], blobs_r: list[Blob]):
        """Every left blob against every right blob: centroids, pair indices, epipolar distances,
        gates, triangulated points and covariances, and which pairs pass."""
        o = self.options
        pl = np.array([b.centroid_px for b in blobs_l])
        pr = np.array([b.centroid_px for b in blobs_r])
        xy_l, J_l = normalize_with_jacobian(self.rig.left, pl)
        xy_r, J_r = normalize_with_jacobian(self.rig.right, pr)
        grid_l, grid_r = np.meshgrid(np.arange(len(blobs_l)), np.arange(len(blobs_r)), indexing="ij")
        il, ir = grid_l.ravel(), grid_r.ravel()
        sl = np.array([b.sigma_px for b in blobs_l])[il]
        sr = np.array([b.sigma_px for b in blobs_r])[ir]
        epi = epipolar_distances_normalized(self.rig, xy_l[il], xy_r[ir])[0]
        gate = np.maximum(o.gate_px, o.gate_sigmas * np.hypot(sl, sr))
        points, covs = triangulate_normalized(self.rig, xy_l[il], J_l[il], sl, xy_r[ir], J_r[ir], sr)
        ok = (epi <= gate) & np.all(np.isfinite(points), axis=1)
        return pl, pr, il, ir, epi, gate, points, covs, ok

    def _windows(self, predicted) -> tuple[tuple[int, int, int, int], tuple[int, int, int, int]] | None:
        """Search windows around the predicted position in both views (None if it is not in front)."""
        x_pred, P_pred = predicted
        p = x_pred[:3]
        spread_m = 4.0 * math.sqrt(max(float(np.trace(P_pred[:3, :3])), 0.0))
        out = []
        for camera, q in ((self.rig.left, p), (self.rig.right, self.rig.right_from_left.apply(p)[0])):
            if q[2] <= 0.05 or not np.all(np.isfinite(q)):
                return None
            c = camera.project(q)[0]
            half = _WINDOW_MARGIN_PX + camera.fx * spread_m / q[2]
            if not np.all(np.isfinite(c)) or half > 0.5 * camera.image_size.width:
                return None
            out.append((int(c[0] - half), int(c[1] - half), int(2 * half) + 1, int(2 * half) + 1))
        return out[0], out[1]

    def _dense_stats(self, left, right, labels: np.ndarray, label: int) -> DenseStats | None:
        """Disparity over the object's pixels (the source's way), reprojected to the left frame."""
        engine = self._dense_engine()
        rect = engine.rectification
        frame = engine(left, right)
        # The object's mask, moved into the rectified left image (nearest-neighbour remap).
        mask = (labels == label).astype(np.uint8)
        if engine.rectifier is not None:
            mask = _remap_to_rectified(mask, engine)
        pts = frame.points()
        sel = (mask > 0) & np.all(np.isfinite(pts), axis=2)
        if not sel.any():
            return None
        p_rect = pts[sel].astype(np.float64)
        p_left = p_rect @ rect.R1  # rect_left_from_left = R1: left = R1ᵀ · rect
        return DenseStats(p_left.mean(axis=0), p_left.min(axis=0), p_left.max(axis=0), int(sel.sum()))


def _remap_to_rectified(mask: np.ndarray, engine) -> np.ndarray:
    """A raw left-image mask in the rectified left image, through the engine's own maps."""
    rectified, _ = engine.rectify(cv2.merge([mask * 255] * 3), cv2.merge([mask * 0] * 3))
    grey = rectified[:, :, 0] if rectified.ndim == 3 else rectified
    return (grey > 127).astype(np.uint8)


def track_pairs(tracker: Tracker, pairs: Iterable[tuple[np.ndarray, np.ndarray]],
                times_s: Sequence[float] | None = None, *, fps: float = 30.0,
                on_point: Callable[[TrackPoint], None] | None = None) -> list[TrackPoint]:
    """Run a tracker over pairs in memory; frame ``i`` is at ``times_s[i]`` (default ``i / fps``)."""
    out = []
    for i, (left, right) in enumerate(pairs):
        t = float(times_s[i]) if times_s is not None else i / fps
        point = tracker.update(left, right, t)
        out.append(point)
        if on_point is not None:
            on_point(point)
    return out


def draw_track(image: np.ndarray, point: TrackPoint, *, side: str = "left") -> np.ndarray:
    """A copy of a frame with the tracked centroid and the position written on it, BGR."""
    out = image.copy() if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    px = point.left_px if side == "left" else point.right_px
    if point.tracked and np.all(np.isfinite(px)):
        c = (round(px[0] * 4), round(px[1] * 4))
        cv2.circle(out, c, 4 * 12, (0, 255, 0), 1, cv2.LINE_AA, shift=2)
        cv2.drawMarker(out, (round(px[0]), round(px[1])), (0, 255, 0), cv2.MARKER_CROSS, 8, 1)
        x, y, z = point.position_m
        text = f"{x:+.3f} {y:+.3f} {z:.3f} m  +-{1000 * point.sigma_m:.1f} mm"
    else:
        text = f"lost: {point.detail}"
    cv2.putText(out, f"#{point.frame} {text}", (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(out, f"#{point.frame} {text}", (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1,
                cv2.LINE_AA)
    return out
