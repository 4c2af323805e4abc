"""Depth, 3-D points and their uncertainty, from a rectified rig and a disparity image.

Everything here is in the **rectified left camera frame** (``rect_left``, see
``docs/conventions.md``): x right, y down, z forward, metres. Depth is that frame's z.

Metric values come from the rectification's ``Q`` only: ``[X Y Z W]ᵀ = Q · [x y d 1]ᵀ``.
For a Bouguet rectification that is ``Z = f·B/d``; for an imported already-rectified data
set (Middlebury, KITTI) ``Q`` carries ``doffs`` and gives ``Z = f·B/(d + doffs)``. A
Hartley (uncalibrated) rectification has no metric ``Q`` and is refused: there is no
guessed Q.

:class:`StereoDepth` is the whole step for one raw pair — rectify, match, refine, depth,
uncertainty — set up once (maps, matcher) and called per pair, as run mode does.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, overload

import numpy as np
from numpy.typing import ArrayLike

from epipolar.calibration.setups import RigLike, StereoSetup, stereo_setup
from epipolar.core.errors import InputError
from epipolar.depth.disparity import (
    DisparityMap,
    DisparityMatcher,
    DisparityOptions,
    Matcher,
    disparity_range,
)
from epipolar.sources.images import ImageLike, as_image
from epipolar.stereo.rectification import Rectification, rectify_points
from epipolar.stereo.rectifier import Rectifier

if TYPE_CHECKING:
    from epipolar.calibration.stereo_types import StereoCalibration
    from epipolar.core.camera import CameraModel
    from epipolar.stereo.rig import StereoRig

__all__ = [
    "DEFAULT_DISPARITY_SIGMA_PX", "depth_from_disparity", "depth_sigma", "DepthFrame", "MIN_RESOLVED_DEPTH_M",
    "point_cloud", "PointAt", "points_from_disparity", "StereoDepth",
]


DEFAULT_DISPARITY_SIGMA_PX = 0.25  # assumed matching noise when nothing better is known

#: A rig whose farthest resolvable depth (at 1 px of disparity, ``f·B``) is nearer than this has
#: no usable baseline: every depth it gave would be a few micrometres (two copies of one camera).
MIN_RESOLVED_DEPTH_M = 0.01


def _metric_q(rect: Rectification) -> np.ndarray:
    if not isinstance(rect, Rectification):
        raise InputError(f"rect: expected a Rectification, got {type(rect).__name__}")
    return np.asarray(rect.require_metric().Q, dtype=np.float64)


def _check_disparity(disparity: ArrayLike | DisparityMap, rect: Rectification) -> np.ndarray:
    if isinstance(disparity, DisparityMap):
        disparity = disparity.disparity
    d = np.asarray(disparity)
    if d.ndim != 2 or not np.issubdtype(d.dtype, np.floating):
        raise InputError(f"disparity: expected an (H, W) float array, got {d.dtype} of shape {d.shape}")
    if (d.shape[1], d.shape[0]) != rect.image_size.cv:
        raise InputError(f"disparity is {d.shape[1]}x{d.shape[0]} but the rectification is {rect.image_size}")
    return d


def points_from_disparity(disparity: ArrayLike | DisparityMap, rect: Rectification) -> np.ndarray:
    """3-D points, (H, W, 3) float32, metres, rectified left frame; NaN where there is no disparity.

    ``[X Y Z W] = Q · [x y d 1]``, then divided by ``W``; points at or beyond infinity
    (``W <= 0``) are NaN.

    Parameters
    ----------
    disparity : (H, W) float ndarray or DisparityMap
        Pixels; NaN where missing. Pass :meth:`DisparityMap.measured_only` to leave filled
        holes out.
    rect : Rectification
        With a metric ``Q``.

    Raises
    ------
    InputError
        If the rectification has no metric ``Q`` or the sizes differ.
    """
    Q = _metric_q(rect)
    d = _check_disparity(disparity, rect).astype(np.float64)
    h, w = d.shape
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    hom = [Q[i, 0] * xs + Q[i, 1] * ys + Q[i, 2] * d + Q[i, 3] for i in range(4)]
    W = hom[3]
    with np.errstate(divide="ignore", invalid="ignore"):
        points = np.stack([hom[0] / W, hom[1] / W, hom[2] / W], axis=-1)
    bad = ~(np.isfinite(d) & (W > 0))
    points[bad] = np.nan
    return points.astype(np.float32)


def depth_from_disparity(disparity: ArrayLike | DisparityMap, rect: Rectification) -> np.ndarray:
    """Depth (z in the rectified left frame), (H, W) float32 metres; NaN where there is none.

    Raises
    ------
    InputError
        If the rectification has no metric ``Q`` or the sizes differ.

    Examples
    --------
    >>> depth = depth_from_disparity(result.measured_only(), rect)   # doctest: +SKIP
    """
    Q = _metric_q(rect)
    d = _check_disparity(disparity, rect)
    if not Q[2, :3].any() and not Q[3, :2].any():
        # Every rectification's Q: Z = Q23 / (Q32·d + Q33), no pixel position needed.
        W = d.astype(np.float32) * np.float32(Q[3, 2])
        W += np.float32(Q[3, 3])
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.float32(Q[2, 3]) / W
        z[~(W > 0)] = np.nan  # NaN disparity gives NaN W, which fails the test too
        return z
    d = d.astype(np.float64)
    h, w = d.shape
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    Z = Q[2, 0] * xs + Q[2, 1] * ys + Q[2, 2] * d + Q[2, 3]
    W = Q[3, 0] * xs + Q[3, 1] * ys + Q[3, 2] * d + Q[3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        z = Z / W
    z[~(np.isfinite(d) & (W > 0))] = np.nan
    return z.astype(np.float32)


def _focal_baseline(rect: Rectification) -> float:
    """``f·B`` (pixels · metres): ``Z = Q23 / (Q32·d + Q33)`` gives ``|dZ/dd| = Z²·|Q32 / Q23|``."""
    Q = _metric_q(rect)
    return float(abs(Q[2, 3] / Q[3, 2]))


@overload
def depth_sigma(rect: Rectification, depth_m: float, *, disparity_sigma_px: float = ...,
                calibration_rel_sigma: float = ..., calibration_quad_sigma: float = ...) -> float: ...
@overload
def depth_sigma(rect: Rectification, depth_m: ArrayLike, *, disparity_sigma_px: float = ...,
                calibration_rel_sigma: float = ..., calibration_quad_sigma: float = ...) -> np.ndarray | float: ...
def depth_sigma(rect: Rectification, depth_m: ArrayLike, *, disparity_sigma_px: float = DEFAULT_DISPARITY_SIGMA_PX,
                calibration_rel_sigma: float = 0.0, calibration_quad_sigma: float = 0.0) -> np.ndarray | float:
    """One standard deviation of depth at ``depth_m``, metres.

    ``σ_Z = hypot(Z²·σ_d / (f·B), σ_cal(Z))``: the matching noise ``σ_d`` (pixels) through the
    slope of ``Z(d)``, and the calibration's own uncertainty
    ``σ_cal(Z) = hypot(a·Z, b·Z²)``: ``a`` (relative) is what scales every depth alike (focal
    length, baseline length), ``b`` (per metre) what acts like a disparity offset (a small
    error in the cameras' relative yaw or principal points).

    Parameters
    ----------
    rect : Rectification
    depth_m : float or ndarray
        Depths, metres (NaN passes through).
    disparity_sigma_px : float
    calibration_rel_sigma : float
        ``a`` above.
    calibration_quad_sigma : float
        ``b`` above, 1/m. :class:`StereoDepth` fits ``a`` and ``b`` to a calibration's
        :attr:`~epipolar.calibration.stereo_types.StereoCalibration.depth_uncertainty` table.

    Returns
    -------
    ndarray or float, like ``depth_m``
    """
    fB = _focal_baseline(rect)
    for name, value in (("disparity_sigma_px", disparity_sigma_px), ("calibration_rel_sigma", calibration_rel_sigma),
                        ("calibration_quad_sigma", calibration_quad_sigma)):
        if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
            raise InputError(f"{name}: expected a non-negative number, got {value!r}")
    z = np.asarray(depth_m, dtype=np.float64)
    calibration = np.hypot(z * calibration_rel_sigma, z * z * calibration_quad_sigma)
    sigma = np.hypot(z * z * disparity_sigma_px / fB, calibration)
    return sigma.astype(np.float32) if sigma.ndim else float(sigma)


def _check_parallax(rect: Rectification, calibration: StereoCalibration | None) -> None:
    """Refuse a rig without parallax: its depth would be noise, written as if it were metres."""
    if calibration is not None:
        found = next((r for r in calibration.reasons if r.code == "no-parallax"), None)
        if found is not None:
            raise InputError(f"this rig cannot measure depth: its calibration found no parallax ({found.message})")
    fB = _focal_baseline(rect)
    if not fB >= MIN_RESOLVED_DEPTH_M:
        raise InputError(f"this rig cannot measure depth: its baseline times focal length is {fB:.3g} px·m, so even a "
                         f"disparity of 1 px means a depth of {fB:.3g} m (the baseline is "
                         f"{rect.baseline_m:.3g} m); the two cameras must sit apart: calibrate the rig again with "
                         "images from both cameras")


def _calibration_sigma(calibration: StereoCalibration | None) -> tuple[float, float]:
    """``(a, b)`` of ``σ_cal(Z) = hypot(a·Z, b·Z²)`` fitted (non-negative least squares on σ²)
    to a calibration's depth-uncertainty table; zeros without one."""
    if calibration is None or not calibration.depth_uncertainty:
        return 0.0, 0.0
    rows = [(row.range_m, row.sigma_calibration_m) for row in calibration.depth_uncertainty
            if row.range_m > 0 and math.isfinite(row.sigma_calibration_m) and row.sigma_calibration_m > 0]
    if not rows:
        return 0.0, 0.0
    z, s = np.array(rows).T
    from scipy.optimize import nnls

    # Relative residuals: each range counts alike, not just the farthest.
    coef, _ = nnls(np.column_stack([z**2, z**4]) / s[:, None] ** 2, np.ones(len(z)))
    return float(math.sqrt(coef[0])), float(math.sqrt(coef[1]))


@dataclass(frozen=True, kw_only=True)
class PointAt:
    """The 3-D point at one pixel of a depth frame (:meth:`DepthFrame.point_at`).

    Attributes
    ----------
    pixel_px : (float, float)
        The pixel asked for: of the original (raw) left image, unless it was given rectified.
    rectified_px : (float, float)
        Where it lies in the rectified left image.
    disparity_px : float
        The measured disparity there (NaN: none).
    position_m : (3,) ndarray
        ``X, Y, Z`` in the rectified left camera frame, metres (NaN without a measurement).
    depth_sigma_m : float
        One standard deviation of ``Z``, metres (matching noise and the calibration's own).
    sigma_m : float
        ``sqrt(trace(C))`` of the point's covariance: its error lies along the ray, so this is
        ``|p| / Z`` times ``depth_sigma_m`` (as ``sigma_m`` of a tracked point).
    reason : str
        Why there is no measurement (``""`` when there is).
    """

    pixel_px: tuple[float, float]
    rectified_px: tuple[float, float]
    disparity_px: float
    position_m: np.ndarray
    depth_sigma_m: float
    sigma_m: float
    reason: str = ""

    @property
    def measured(self) -> bool:
        return not self.reason

    @property
    def x_m(self) -> float:
        return float(self.position_m[0])

    @property
    def y_m(self) -> float:
        return float(self.position_m[1])

    @property
    def z_m(self) -> float:
        return float(self.position_m[2])


def _sample_disparity(d: np.ndarray, x: float, y: float) -> float:
    """Bilinear between four measured neighbours, else the nearest pixel's (NaN where unmeasured)."""
    h, w = d.shape
    x0, y0 = math.floor(x), math.floor(y)
    if x0 >= 0 and x0 + 1 < w and y0 >= 0 and y0 + 1 < h:
        block = d[y0:y0 + 2, x0:x0 + 2].astype(np.float64)
        if np.all(np.isfinite(block)):
            fx, fy = x - x0, y - y0
            top = block[0, 0] * (1 - fx) + block[0, 1] * fx
            bottom = block[1, 0] * (1 - fx) + block[1, 1] * fx
            return float(top * (1 - fy) + bottom * fy)
    xi, yi = int(round(x)), int(round(y))
    return float(d[yi, xi])


@dataclass(frozen=True, kw_only=True)
class DepthFrame:
    """One pair turned into depth.

    Attributes
    ----------
    left_rect, right_rect : ndarray
        The rectified images (as given when the input was already rectified).
    disparity : DisparityMap
    depth_m : (H, W) float32 ndarray
        Depth of the **measured** pixels, metres; NaN elsewhere (filled holes carry no depth).
    sigma_m : (H, W) float32 ndarray
        One standard deviation of ``depth_m`` (computed when first asked for).
    rectification : Rectification
    time_s : dict of str to float
        Seconds per stage: ``rectify``, ``match`` (the whole disparity step), ``depth``, ``total``.
    left_camera : CameraModel or None
        The raw left camera the pair was rectified from (None when the images are used as
        they come: an imported rectified data set), for :meth:`point_at`.
    """

    left_rect: np.ndarray = field(repr=False)
    right_rect: np.ndarray = field(repr=False)
    disparity: DisparityMap = field(repr=False)
    depth_m: np.ndarray = field(repr=False)
    sigma_fn: Callable[[ArrayLike], np.ndarray | float] = field(repr=False)
    rectification: Rectification = field(repr=False)
    time_s: dict = field(default_factory=dict)
    left_camera: CameraModel | None = field(default=None, repr=False)

    def point_at(self, u: float, v: float, *, rectified: bool = False) -> PointAt:
        """The 3-D point seen at pixel ``(u, v)`` of the original left image, with its uncertainty.

        The pixel is carried into the rectified image (undistorted, rotated by ``R1``,
        projected by ``P1``; as it is with ``rectified=True`` or for an imported rectified data
        set), the measured disparity is read there (bilinear between four measured
        neighbours, else the nearest pixel's) and ``Q`` gives X, Y, Z. Filled holes carry no
        depth: a pixel without a measurement comes back with NaN and the reason.

        Returns
        -------
        PointAt

        Examples
        --------
        >>> p = frame.point_at(320, 240)                       # doctest: +SKIP
        >>> p.position_m, p.sigma_m                            # doctest: +SKIP
        """
        u, v = float(u), float(v)
        if not (math.isfinite(u) and math.isfinite(v)):
            raise InputError(f"pixel: expected finite coordinates, got ({u}, {v})")
        rect = self.rectification
        if rectified or self.left_camera is None:
            x, y = u, v
        else:
            x, y = (float(c) for c in rectify_points(None if rect.raw_pixels else self.left_camera, rect.R1, rect.P1,
                                                     [[u, v]])[0])
        h, w = self.depth_m.shape
        nan3 = np.full(3, np.nan)
        if not (-0.5 <= x < w - 0.5 and -0.5 <= y < h - 0.5):
            return PointAt(pixel_px=(u, v), rectified_px=(x, y), disparity_px=math.nan, position_m=nan3,
                           depth_sigma_m=math.nan, sigma_m=math.nan,
                           reason=f"the pixel falls at ({x:.1f}, {y:.1f}), outside the rectified image ({w}x{h})")
        d = _sample_disparity(self.disparity.measured_only(), x, y)
        if not math.isfinite(d):
            return PointAt(pixel_px=(u, v), rectified_px=(x, y), disparity_px=math.nan, position_m=nan3,
                           depth_sigma_m=math.nan, sigma_m=math.nan,
                           reason="no disparity was measured there (an occlusion, no texture, or out of range)")
        X, Y, Z, W = _metric_q(rect) @ np.array([x, y, d, 1.0])
        if not W > 0:
            return PointAt(pixel_px=(u, v), rectified_px=(x, y), disparity_px=d, position_m=nan3,
                           depth_sigma_m=math.nan, sigma_m=math.nan, reason="the disparity there is at or beyond infinity")
        p = np.array([X, Y, Z]) / W
        sigma_z = float(np.asarray(self.sigma_fn(float(p[2]))))
        return PointAt(pixel_px=(u, v), rectified_px=(x, y), disparity_px=d, position_m=p, depth_sigma_m=sigma_z,
                       sigma_m=float(np.linalg.norm(p) / p[2] * sigma_z))

    @functools.cached_property
    def sigma_m(self) -> np.ndarray:
        return np.asarray(self.sigma_fn(self.depth_m))  # (H, W) depths: an array

    @property
    def valid(self) -> np.ndarray:
        """(H, W) bool: pixels with a measured depth."""
        return np.isfinite(self.depth_m)

    @property
    def valid_fraction(self) -> float:
        return float(self.valid.mean()) if self.depth_m.size else 0.0

    def points(self) -> np.ndarray:
        """(H, W, 3) float32 points of the measured pixels, metres, rectified left frame."""
        return points_from_disparity(self.disparity.measured_only(), self.rectification)


def point_cloud(frame: DepthFrame, *, colors: np.ndarray | None = None, near_m: float = 0.0,
                far_m: float = math.inf) -> tuple[np.ndarray, np.ndarray | None]:
    """The measured points of a frame within a range, as ``(points (N, 3), colors (N, 3) RGB or None)``.

    Parameters
    ----------
    frame : DepthFrame
    colors : (H, W, 3) BGR or (H, W) grey uint8 ndarray, optional
        Default: the rectified left image.
    near_m, far_m : float
        Keep points whose depth lies in ``[near_m, far_m]``.
    """
    if not 0 <= near_m < far_m:
        raise InputError(f"range: need 0 <= near < far, got {near_m} .. {far_m} m")
    points = frame.points()
    keep = np.isfinite(points[:, :, 2]) & (points[:, :, 2] >= near_m) & (points[:, :, 2] <= far_m)
    image = frame.left_rect if colors is None else colors
    rgb = None
    if image is not None:
        image = np.asarray(image)
        if image.shape[:2] != keep.shape:
            raise InputError(f"colors: image is {image.shape[1]}x{image.shape[0]}, the depth {keep.shape[1]}x{keep.shape[0]}")
        if image.ndim == 2:
            rgb = np.repeat(image[keep][:, None], 3, axis=1).astype(np.uint8)
        else:
            rgb = image[keep][:, 2::-1].astype(np.uint8)
    return points[keep].reshape(-1, 3), rgb


def _is_identity_rectification(rect: Rectification, rig: StereoRig) -> bool:
    """True for an imported rectified data set: the maps would copy the images unchanged."""
    for R, cam, P in ((rect.R1, rig.left, rect.P1), (rect.R2, rig.right, rect.P2)):
        if not np.allclose(R, np.eye(3), atol=1e-12) or np.any(cam.dist != 0) or cam.model.value == "fisheye":
            return False
        if not np.allclose(P[:3, :3], cam.K, atol=1e-9) or cam.image_size != rect.image_size:
            return False
    return True


class StereoDepth:
    """Raw pair in, depth out: rectification maps and matcher built once, reused per pair.

    Parameters
    ----------
    rig : StereoSetup, StereoRig or StereoCalibration
        A setup (``epipolar.open_rig``) carries its rectification and calibration record.
    rect : Rectification, optional
        Default: the setup's (a rig file's own, else Bouguet's, ``alpha`` 0). Must have a
        metric ``Q``.
    options : DisparityOptions, optional
        Default: the ``balanced`` preset. Its disparity range is replaced when a working
        range is given.
    near_m, far_m : float, optional
        Working range, metres: sets the disparity range (:func:`disparity_range`). Without
        it the options' own range is used.
    auto_range : bool
        Search, in each pair, only the disparities its scene holds, found by a coarse pass
        (:func:`~epipolar.depth.search_range.scene_disparity_range`) inside the range above,
        which becomes a bound.
    calibration : StereoCalibration, optional
        Its depth uncertainty's calibration part goes into ``sigma_m``; its
        ``disparity_sigma_px`` is the matching noise unless one is given. Default: the
        setup's.
    disparity_sigma_px : float, optional
    matcher : Matcher or str, optional
        Replaces the options' matcher: ``sgbm``, ``bm`` or ``mccnn`` (the learned cost,
        :mod:`epipolar.depth.learned`).

    Examples
    --------
    >>> engine = StereoDepth(epipolar.open_rig("rig.json"), near_m=1.0, far_m=10.0)   # doctest: +SKIP
    >>> frame = engine("left.png", "right.png")                   # arrays, paths or ImageReads  # doctest: +SKIP
    >>> np.nanmedian(frame.depth_m), frame.point_at(320, 240)     # doctest: +SKIP
    >>> learned = StereoDepth(epipolar.open_rig("rig.json"), near_m=1.0, far_m=10.0, matcher="mccnn")  # doctest: +SKIP
    """

    def __init__(self, rig: RigLike, rect: Rectification | None = None, *,
                 options: DisparityOptions | None = None, near_m: float | None = None, far_m: float | None = None,
                 auto_range: bool = False, calibration: StereoCalibration | None = None,
                 disparity_sigma_px: float | None = None, matcher: Matcher | str | None = None) -> None:
        setup = stereo_setup(rig, rectification=rect, calibration=calibration)
        rig, rect, calibration = setup.rig, setup.require_metric(), setup.calibration
        _check_parallax(rect, calibration)
        options = DisparityOptions.preset() if options is None else options
        if not isinstance(options, DisparityOptions):
            raise InputError(f"options: expected DisparityOptions, got {type(options).__name__}")
        if matcher is not None:
            try:
                options = dataclasses.replace(options, matcher=Matcher(matcher))
            except ValueError:
                raise InputError(f"matcher: {matcher!r} is not one of {', '.join(m.value for m in Matcher)}") from None
        if (near_m is None) != (far_m is None):
            raise InputError("working range: give both near_m and far_m, or neither")
        if near_m is not None and far_m is not None:
            options = options.with_range(*disparity_range(rect, near_m, far_m))
        self.setup: StereoSetup = setup
        self.rig = rig
        self.rectification = rect
        self.options = options
        self.near_m, self.far_m = near_m, far_m
        self.passthrough = rect.given or _is_identity_rectification(rect, rig)
        self.rectifier = None if self.passthrough else Rectifier(rect, rig.left, rig.right)
        self.matcher = DisparityMatcher(options, vertical=rect.vertical)
        self.auto_range = bool(auto_range)
        self._matchers: dict[tuple[int, int], DisparityMatcher] = {}
        if disparity_sigma_px is None:
            disparity_sigma_px = (calibration.disparity_sigma_px if calibration is not None
                                  else DEFAULT_DISPARITY_SIGMA_PX)
        self.disparity_sigma_px = float(disparity_sigma_px)
        self.calibration_rel_sigma, self.calibration_quad_sigma = _calibration_sigma(calibration)
        self.sigma_at(1.0 if near_m is None else near_m)  # checks the figures once
        self._focal_baseline = _focal_baseline(rect)

    def _matcher_for(self, left_rect: np.ndarray, right_rect: np.ndarray) -> DisparityMatcher:
        """A matcher for the disparities this pair's scene holds (kept for the next pairs)."""
        from epipolar.depth.search_range import scene_disparity_range

        for name, image in (("left", left_rect), ("right", right_rect)):
            if not (isinstance(image, np.ndarray) and image.ndim in (2, 3) and image.dtype == np.uint8):
                raise InputError(f"{name} image: expected an 8-bit (H, W) or (H, W, 3) image")
        o = self.options
        search = scene_disparity_range(left_rect, right_rect, bound=(o.min_disparity, o.num_disparities),
                                       vertical=self.rectification.vertical)
        if search not in self._matchers:
            if len(self._matchers) >= 8:
                self._matchers.clear()
            self._matchers[search] = DisparityMatcher(o.with_range(*search), vertical=self.rectification.vertical)
        return self._matchers[search]

    @overload
    def sigma_at(self, depth_m: float) -> float: ...
    @overload
    def sigma_at(self, depth_m: ArrayLike) -> np.ndarray | float: ...
    def sigma_at(self, depth_m: ArrayLike) -> np.ndarray | float:
        """One standard deviation of a depth measured by this engine, metres (see :func:`depth_sigma`)."""
        fb = getattr(self, "_focal_baseline", None)
        if fb is not None and isinstance(depth_m, float | int):  # one depth (a sector's): plain arithmetic
            z = float(depth_m)
            return math.hypot(z * z * self.disparity_sigma_px / fb,
                              math.hypot(z * self.calibration_rel_sigma, z * z * self.calibration_quad_sigma))
        return depth_sigma(self.rectification, depth_m, disparity_sigma_px=self.disparity_sigma_px,
                           calibration_rel_sigma=self.calibration_rel_sigma,
                           calibration_quad_sigma=self.calibration_quad_sigma)

    def rectify(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The rectified pair (unchanged for an imported rectified data set)."""
        if self.passthrough:
            for name, image in (("left", left), ("right", right)):
                size = (image.shape[1], image.shape[0]) if isinstance(image, np.ndarray) and image.ndim >= 2 else None
                if size != self.rectification.image_size.cv:
                    raise InputError(f"{name} image is {size[0]}x{size[1] if size else '?'} but the rig's images are "
                                     f"{self.rectification.image_size}" if size else
                                     f"{name} image: expected an image array, got {type(image).__name__}")
            return left, right
        assert self.rectifier is not None  # not a passthrough rig
        return self.rectifier(left, right)

    def __call__(self, left: ImageLike, right: ImageLike, *, rectified: bool = False) -> DepthFrame:
        """Depth of one raw pair (or an already rectified one, with ``rectified=True``).

        ``left`` and ``right`` are image arrays, image files' paths or what
        :func:`~epipolar.sources.images.read_image` gave (read in colour).

        Raises
        ------
        InputError
            If an image cannot be read, does not have the rig's size or is not 8-bit.
        """
        left, right = as_image(left, "left image"), as_image(right, "right image")
        t0 = time.perf_counter()
        if rectified:
            left_rect, right_rect = left, right
        else:
            left_rect, right_rect = self.rectify(left, right)
        t1 = time.perf_counter()
        matcher = self.matcher
        if self.auto_range:
            matcher = self._matcher_for(left_rect, right_rect)
        t_search = time.perf_counter()
        disparity = matcher(left_rect, right_rect)
        t2 = time.perf_counter()
        depth = depth_from_disparity(disparity.measured_only(), self.rectification)
        t3 = time.perf_counter()
        times = {"rectify": t1 - t0, "match": t2 - t1, "depth": t3 - t2, "total": t3 - t0}
        if self.auto_range:
            times["search"] = t_search - t1
        return DepthFrame(left_rect=left_rect, right_rect=right_rect, disparity=disparity, depth_m=depth, sigma_fn=self.sigma_at,
                          rectification=self.rectification, time_s=times,
                          left_camera=None if self.passthrough or rectified else self.rig.left)
