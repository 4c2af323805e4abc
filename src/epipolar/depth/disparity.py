"""Disparity from a rectified pair: OpenCV's matchers, and what they leave undone.

OpenCV's SGBM and BM do the matching. Around them this module adds what a caller would
otherwise get wrong or do by hand:

- **The range from the rig**: :func:`disparity_range` turns a working range in metres
  (``1m..10m``) into ``minDisparity`` / ``numDisparities`` through the rectification's
  ``Q``, instead of a guessed ``numDisparities``.
- **No fixed point outside**: OpenCV's 1/16-pixel ``int16`` output stays inside; callers
  get float32 pixels with NaN where there is no estimate. There is no 8-bit disparity.
- **Sub-pixel refinement** (:func:`refine_disparity`): SGBM's parabola fit on its matching
  cost pulls values towards whole pixels ("pixel locking"; up to 0.2 px on a plane, which
  is 1–2 % of depth at the far end of a range). A few Gauss–Newton steps of the
  brightness-constancy error over a small window, from SGBM's value, remove that bias.
- **No blind strip**: SGBM and BM leave the first ``min + num`` columns of the left image
  unmeasured (the matcher never looks left of the right image's edge), a third of a
  640-px image with a near working range. Both images are padded on the left by the search
  width (and on the right for a negative minimum) before matching, so every pixel whose
  match lies inside the right image is measured; those whose match would fall outside it
  (truly unseen by the right camera) stay unmeasured.
- **Left–right consistency**: SGBM's own check (``disp12MaxDiff``, computed from its cost
  volume, no extra cost), or a full check against a second matcher run right-to-left.
- **Holes**: pixels the matcher refuses (occlusions, no texture, its left strip) are
  filled along the row from the farther of their two valid neighbours, the usual choice
  for occlusions, which are background. Filled pixels stay marked: :attr:`DisparityMap.measured`
  is False there, and depth, point clouds and distances use measured pixels only.
- **WLS filtering** (``cv2.ximgproc``) on request, with its confidence map.

Disparity is ``d = x_left - x_right`` in rectified pixels (``docs/conventions.md``); for a
vertical rig the images are transposed before matching, so ``d = y_left - y_right``.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
from numpy.typing import ArrayLike

from epipolar.core.checks import check_int, describe_value, is_real
from epipolar.core.errors import InputError
from epipolar.depth.learned import LearnedCost, LearnedWeights
from epipolar.depth.refine import fill_holes, refine_disparity
from epipolar.sources.images import ImageLike, as_image

if TYPE_CHECKING:
    from epipolar.stereo.rectification import Rectification

__all__ = [
    "compute_disparity", "disparity_for_depth", "disparity_range", "DisparityMap", "DisparityMatcher",
    "DisparityOptions", "LRCheck", "Matcher", "MIN_RANGE_SPAN_PX", "Preset", "SgbmMode",
]


_FIXED = 16.0  # OpenCV's disparity fixed point: 1/16 pixel

#: A working range whose near and far limits differ by less than this disparity, pixels, is refused.
MIN_RANGE_SPAN_PX = 1.0

#: Window of the block matching that checks the recovered left strip, pixels.
_STRIP_BLOCK = 9


class Matcher(enum.StrEnum):
    """``sgbm``: semi-global matching (default). ``bm``: block matching (faster, grey only, more holes).
    ``mccnn``: a learned matching cost (MC-CNN) aggregated by semi-global matching
    (:mod:`epipolar.depth.learned`; tens of times slower; docs/learned-depth.md says where it wins)."""

    SGBM = "sgbm"
    BM = "bm"
    MCCNN = "mccnn"


class SgbmMode(enum.StrEnum):
    """SGBM's path count: ``3way`` (fastest, default), ``sgbm`` (5 paths), ``hh`` (8 paths, most memory), ``hh4``."""

    THREE_WAY = "3way"
    SGBM = "sgbm"
    HH = "hh"
    HH4 = "hh4"

    @property
    def cv(self) -> int:
        return {SgbmMode.THREE_WAY: cv2.STEREO_SGBM_MODE_SGBM_3WAY, SgbmMode.SGBM: cv2.STEREO_SGBM_MODE_SGBM,
                SgbmMode.HH: cv2.STEREO_SGBM_MODE_HH, SgbmMode.HH4: cv2.STEREO_SGBM_MODE_HH4}[self]


class LRCheck(enum.StrEnum):
    """Left–right consistency: ``internal`` (SGBM's ``disp12MaxDiff``), ``full`` (a right-to-left run), ``off``."""

    INTERNAL = "internal"
    FULL = "full"
    OFF = "off"


class Preset(enum.StrEnum):
    """Named settings: ``fast`` (run mode), ``balanced`` (default), ``quality`` (offline)."""

    FAST = "fast"
    BALANCED = "balanced"
    QUALITY = "quality"


@dataclass(frozen=True, kw_only=True)
class DisparityOptions:
    """Every knob of the matching, in one place. Start from :meth:`preset`.

    Attributes
    ----------
    matcher : Matcher
    mode : SgbmMode
        SGBM only.
    block_size : int
        Odd, matching window side, pixels (SGBM 1..11 typical; BM 5..51).
    min_disparity, num_disparities : int
        Searched range ``[min, min + num)`` pixels; ``num`` a positive multiple of 16. Use
        :func:`disparity_range` to get them from a working range in metres.
    p1, p2 : int or None
        SGBM smoothness penalties; None gives ``8·c·block²`` and ``32·c·block²`` (``c``
        channels), OpenCV's recommendation.
    uniqueness_ratio : int
        Percent by which the best cost must beat the second best.
    speckle_window, speckle_range : int
        Regions of fewer than ``speckle_window`` pixels whose disparity varies by more than
        ``speckle_range`` pixels are removed (0 window: off).
    disp12_max_diff : int
        Tolerance of SGBM's internal left–right check, pixels (used with ``lr_check=internal``).
    pre_filter_cap : int
        Clip of the x-derivative pre-filter.
    texture_threshold : int
        BM only: minimum texture in the window.
    lr_check : LRCheck
    lr_tolerance_px : float
        Tolerance of the full left–right check.
    refine_iterations : int
        Gauss–Newton steps of the sub-pixel refinement (0: off).
    refine_window : int
        Odd side of the refinement window, pixels.
    fill : bool
        Fill holes (marked, never counted as measured).
    edge_padding : bool
        Pad both images before matching so that the matcher's blind strip (the first
        ``min_disparity + num_disparities`` columns, OpenCV's behaviour) is measured too;
        pixels whose match falls outside the right image stay unmeasured. Costs the extra
        width: ``(W + num) / W`` of the matching time.
    wls : bool
        Filter with ``cv2.ximgproc``'s weighted-least-squares filter (needs a right-to-left
        run, so it costs about two matchings); gives a confidence map.
    wls_lambda, wls_sigma : float
        The WLS filter's smoothness and edge sensitivity.
    weights : str
        ``mccnn`` only: the network's weights (:class:`~epipolar.depth.learned.LearnedWeights`:
        ``mb``, ``mb-full``, ``dfc``; which scenes each was trained on is said there).
    sgm_paths : int
        ``mccnn`` only: 8 or 4 aggregation paths.
    cost_p1, cost_p2 : float
        ``mccnn`` only: SGM penalties for a disparity step of one pixel and of more, in units
        of the learned cost (one minus the cosine similarity of two pixels' features).
    cost_edge_step, cost_edge_divisor : float
        ``mccnn`` only: both penalties are divided by ``cost_edge_divisor`` where the left
        image changes by ``cost_edge_step`` grey levels or more along a path (1: off).
    """

    matcher: Matcher = Matcher.SGBM
    mode: SgbmMode = SgbmMode.THREE_WAY
    block_size: int = 5
    min_disparity: int = 0
    num_disparities: int = 64
    p1: int | None = None
    p2: int | None = None
    uniqueness_ratio: int = 10
    speckle_window: int = 100
    speckle_range: int = 2
    disp12_max_diff: int = 1
    pre_filter_cap: int = 15
    texture_threshold: int = 10
    lr_check: LRCheck = LRCheck.INTERNAL
    lr_tolerance_px: float = 1.0
    refine_iterations: int = 2
    refine_window: int = 9
    fill: bool = True
    edge_padding: bool = True
    wls: bool = False
    wls_lambda: float = 8000.0
    wls_sigma: float = 1.5
    weights: LearnedWeights = LearnedCost.weights
    sgm_paths: int = LearnedCost.paths
    cost_p1: float = LearnedCost.p1
    cost_p2: float = LearnedCost.p2
    cost_edge_step: float = LearnedCost.edge_step
    cost_edge_divisor: float = LearnedCost.edge_divisor

    def __post_init__(self) -> None:
        for name, enum_type in (("matcher", Matcher), ("mode", SgbmMode), ("lr_check", LRCheck),
                                ("weights", LearnedWeights)):
            value = getattr(self, name)
            try:
                object.__setattr__(self, name, enum_type(value))
            except ValueError:
                choices = ", ".join(m.value for m in enum_type)
                raise InputError(f"{name}: {value!r} is not one of {choices}") from None
        for name in ("block_size", "min_disparity", "num_disparities", "uniqueness_ratio", "speckle_window",
                     "speckle_range", "disp12_max_diff", "pre_filter_cap", "texture_threshold",
                     "refine_iterations", "refine_window"):
            value = getattr(self, name)
            check_int(value, name, what="a whole number")
        if self.block_size < 1 or self.block_size % 2 == 0:
            raise InputError(f"block_size: must be odd and positive, got {self.block_size}")
        if self.matcher is Matcher.BM and not 5 <= self.block_size <= 255:
            raise InputError(f"block_size: BM needs 5..255, got {self.block_size}")
        if self.num_disparities <= 0 or self.num_disparities % 16:
            raise InputError(f"num_disparities: must be a positive multiple of 16, got {self.num_disparities} "
                             f"(use disparity_range() to derive it from a working range)")
        if self.refine_window < 3 or self.refine_window % 2 == 0:
            raise InputError(f"refine_window: must be odd and at least 3, got {self.refine_window}")
        if not 1 <= self.pre_filter_cap <= 63:
            raise InputError(f"pre_filter_cap: must be 1..63, got {self.pre_filter_cap}")
        for name in ("p1", "p2"):
            value = getattr(self, name)
            if value is not None:
                check_int(value, name, low=0, what="a non-negative whole number or None")
        if self.p1 is not None and self.p2 is not None and self.p2 <= self.p1:
            raise InputError(f"p2 ({self.p2}) must be larger than p1 ({self.p1})")
        for name in ("lr_tolerance_px", "wls_lambda", "wls_sigma", "cost_p2", "cost_edge_step"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise InputError(f"{name}: expected a positive number, got {value!r}")
        if not is_real(self.cost_p1) or not 0 <= self.cost_p1 < self.cost_p2:
            raise InputError(f"cost_p1: expected a number from 0 to below cost_p2 ({self.cost_p2}), got {self.cost_p1!r}")
        if not is_real(self.cost_edge_divisor) or not 1 <= self.cost_edge_divisor < math.inf:
            raise InputError(f"cost_edge_divisor: expected a number >= 1, got {self.cost_edge_divisor!r}")
        if self.sgm_paths not in (4, 8):
            raise InputError(f"sgm_paths: expected 4 or 8, got {self.sgm_paths!r}")
        if self.matcher is Matcher.MCCNN and self.wls:
            raise InputError("wls: the WLS filter needs OpenCV's matchers (sgbm, bm), not mccnn")

    @classmethod
    def preset(cls, name: Preset | str = Preset.BALANCED, **overrides: Any) -> DisparityOptions:
        """Options of a named preset, with any field overridden.

        ``fast``: SGBM 3-way, one refinement step (0.01 px from converged on a plane), no
        hole filling (what run mode needs: distances use measured pixels only).
        ``balanced``: SGBM 3-way, two refinement steps, holes filled. ``quality``: SGBM
        with 8 paths (about twice the time and memory), three refinement steps, holes
        filled. With ``matcher="mccnn"`` ``fast`` aggregates 4 paths, the others 8.
        On the Middlebury scenes ``balanced`` and ``quality`` score alike (bad-2
        8.8 % and 8.9 %); a full left–right check or WLS make them worse after filling
        (9.8 % and 10.2 %), so neither is on by default.

        Raises
        ------
        InputError
            If ``name`` is not a preset or an override is not a field.
        """
        try:
            preset = Preset(name)
        except ValueError:
            raise InputError(f"preset: {name!r} is not one of {', '.join(p.value for p in Preset)}") from None
        base = {
            Preset.FAST: {"mode": SgbmMode.THREE_WAY, "refine_iterations": 1, "fill": False, "sgm_paths": 4},
            Preset.BALANCED: {"mode": SgbmMode.THREE_WAY, "refine_iterations": 2, "fill": True},
            Preset.QUALITY: {"mode": SgbmMode.HH, "refine_iterations": 3, "fill": True},
        }[preset]
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise InputError(f"unknown disparity option(s): {', '.join(unknown)}")
        return cls(**{**base, **overrides})

    def with_range(self, min_disparity: int, num_disparities: int) -> DisparityOptions:
        """The same options searching ``[min_disparity, min_disparity + num_disparities)``."""
        return dataclasses.replace(self, min_disparity=int(min_disparity), num_disparities=int(num_disparities))

    def to_dict(self) -> dict:
        """Plain JSON-ready values (enums as their names)."""
        return {f.name: (v.value if isinstance(v, enum.Enum) else v)
                for f in dataclasses.fields(self) for v in [getattr(self, f.name)]}


@dataclass(frozen=True, kw_only=True)
class DisparityMap:
    """A disparity image and how much of it to trust.

    Attributes
    ----------
    disparity : (H, W) float32 ndarray
        ``x_left - x_right`` in rectified pixels; NaN where there is no value.
    measured : (H, W) bool ndarray
        True where the value is the matcher's (refined) estimate that passed its checks;
        False where it was filled or is missing.
    confidence : (H, W) float32 ndarray or None
        WLS confidence in 0..1 (only with ``wls``).
    options : DisparityOptions
        The options used, with the range searched.
    time_s : dict of str to float
        Seconds per stage (``match``, ``lr``, ``refine``, ``fill``, ``wls``, ``total``).
    """

    disparity: np.ndarray = field(repr=False)
    measured: np.ndarray = field(repr=False)
    confidence: np.ndarray | None = field(default=None, repr=False)
    options: DisparityOptions = field(default_factory=DisparityOptions)
    time_s: dict = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int]:
        return self.disparity.shape

    @property
    def valid(self) -> np.ndarray:
        """(H, W) bool: a value is present (measured or filled)."""
        return np.isfinite(self.disparity)

    @property
    def filled(self) -> np.ndarray:
        """(H, W) bool: a value is present but was filled, not measured."""
        return self.valid & ~self.measured

    @property
    def measured_fraction(self) -> float:
        """Fraction of all pixels with a measured value."""
        return float(self.measured.mean()) if self.measured.size else 0.0

    @property
    def valid_fraction(self) -> float:
        """Fraction of all pixels with a value (measured or filled)."""
        return float(self.valid.mean()) if self.disparity.size else 0.0

    def measured_only(self) -> np.ndarray:
        """The disparity with NaN wherever it was not measured, (H, W) float32."""
        return np.where(self.measured, self.disparity, np.float32(np.nan)).astype(np.float32)


# The range: from metres to pixels, through Q
def _check_q(rect: Rectification) -> np.ndarray:
    Q = np.asarray(rect.Q, dtype=np.float64)
    if Q.shape != (4, 4) or not np.all(np.isfinite(Q)) or Q[3, 2] == 0:
        raise InputError("this rectification has no metric Q (Hartley's uncalibrated method knows no scale): "
                         "give the disparity range in pixels instead of a range in metres")
    return Q


def disparity_for_depth(rect: Rectification, depth_m: ArrayLike) -> np.ndarray:
    """The disparity, pixels, of points at depth ``depth_m`` (z in the rectified left frame).

    From ``Q``: ``Z = Q[2,3] / (Q[3,2]·d + Q[3,3])``, so ``d = (Q[2,3]/Z - Q[3,3]) / Q[3,2]``
    (``f·B/Z`` for a Bouguet rectification, ``f·B/Z - doffs`` for an imported Middlebury
    rig).

    Raises
    ------
    InputError
        If the rectification has no metric ``Q`` or a depth is not positive.
    """
    Q = _check_q(rect)
    z = np.asarray(depth_m, dtype=np.float64)
    if not np.all(np.isfinite(z)) or np.any(z <= 0):
        raise InputError(f"depth: must be positive and finite, got {depth_m!r}")
    return (Q[2, 3] / z - Q[3, 3]) / Q[3, 2]


def disparity_range(rect: Rectification, near_m: float, far_m: float, *, margin_px: int = 2) -> tuple[int, int]:
    """``(min_disparity, num_disparities)`` that cover depths from ``near_m`` to ``far_m``.

    ``num_disparities`` is rounded up to a multiple of 16, as the matchers require; the
    range gets ``margin_px`` on each side, so sub-pixel refinement has room at its ends.

    Parameters
    ----------
    rect : Rectification
        With a metric ``Q`` (calibrated, or an imported rectified data set).
    near_m, far_m : float
        Working range, metres, ``0 < near_m < far_m`` (``far_m`` may be ``inf``).

    Raises
    ------
    InputError
        If the range is not ordered and positive, the rectification has no metric ``Q``, or
        the range needs more disparities than the image is wide.

    Examples
    --------
    >>> disparity_range(rect, 1.0, 10.0)     # doctest: +SKIP
    (6, 80)
    """
    for name, value in (("near_m", near_m), ("far_m", far_m)):
        if not is_real(value) or math.isnan(value):
            raise InputError(f"{name}: expected a number of metres, got {describe_value(value)}")
    if not 0 < near_m < far_m:
        raise InputError(f"working range: need 0 < near < far, got {near_m} m .. {far_m} m")
    Q = _check_q(rect)
    d_near = float(disparity_for_depth(rect, near_m))
    d_far = -Q[3, 3] / Q[3, 2] if math.isinf(far_m) else float(disparity_for_depth(rect, far_m))
    lo, hi = sorted((d_near, d_far))
    if not hi - lo >= MIN_RANGE_SPAN_PX:
        raise InputError(f"working range {near_m:g} m .. {far_m:g} m spans only {hi - lo:.2g} px of disparity with "
                         f"this rig ({lo:.3g} .. {hi:.3g} px): depths in it cannot be told apart; bring the near "
                         "limit closer, or use cameras further apart")
    lo_px = math.floor(lo) - int(margin_px)
    num = max(16, int(math.ceil((math.ceil(hi) + int(margin_px) - lo_px + 1) / 16.0)) * 16)
    width = rect.image_size.height if rect.vertical else rect.image_size.width
    if num >= width:
        raise InputError(f"working range {near_m:g} m .. {far_m:g} m needs {num} disparities ({lo:.1f} .. "
                         f"{hi:.1f} px) but the images are only {width} px across: move the near limit out")
    return lo_px, num


# The matcher
def _as_pair(left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    for name, image in (("left", left), ("right", right)):
        if not isinstance(image, np.ndarray) or image.ndim not in (2, 3) or (
                image.ndim == 3 and image.shape[2] not in (1, 3)):
            got = f"array of shape {image.shape}" if isinstance(image, np.ndarray) else type(image).__name__
            raise InputError(f"{name} image: expected an (H, W) or (H, W, 3) image, got {got}")
        if image.dtype != np.uint8:
            raise InputError(f"{name} image: expected 8-bit pixels, got {image.dtype} (scale to uint8 first)")
    if left.shape != right.shape:
        raise InputError(f"left and right images differ in size: {left.shape[1]}x{left.shape[0]} and "
                         f"{right.shape[1]}x{right.shape[0]} (rectify them first)")
    if left.ndim == 3 and left.shape[2] == 1:
        left, right = left[:, :, 0], right[:, :, 0]
    return left, right


class DisparityMatcher:
    """A configured matcher, built once and reused for every pair (run mode calls it per cycle).

    Parameters
    ----------
    options : DisparityOptions, optional
        Default: the ``balanced`` preset.
    vertical : bool
        True for a vertically stacked rig: images are transposed before matching and the
        result transposed back, so disparity is ``y_left - y_right``.

    Examples
    --------
    >>> matcher = DisparityMatcher(DisparityOptions.preset("fast").with_range(0, 64))   # doctest: +SKIP
    >>> result = matcher(left_rect, right_rect)                                          # doctest: +SKIP
    >>> result.disparity.dtype
    dtype('float32')
    """

    def __init__(self, options: DisparityOptions | None = None, *, vertical: bool = False) -> None:
        if options is None:
            options = DisparityOptions.preset()
        if not isinstance(options, DisparityOptions):
            raise InputError(f"options: expected DisparityOptions, got {type(options).__name__}")
        self.options = options
        self.vertical = bool(vertical)
        self._channels: int | None = None
        self._left: Any = None  # cv2.StereoBM or cv2.StereoSGBM once built
        self._right: Any = None
        self._strip: Any = None  # the right matcher of the strip check
        self._learned: Any = None  # the learned cost (matcher mccnn)
        self._raw_right: Any = None  # the last right-to-left disparity (for WLS)
        self._workspace: dict = {}

    def _build(self, channels: int) -> None:
        o = self.options
        if o.matcher is Matcher.MCCNN:
            from epipolar.depth.learned import LearnedCost

            self._learned = LearnedCost(weights=o.weights, p1=float(o.cost_p1), p2=float(o.cost_p2), paths=o.sgm_paths,
                                        edge_step=float(o.cost_edge_step), edge_divisor=float(o.cost_edge_divisor))
            self._left = self._right = self._strip = None
            self._channels = channels
            return
        if o.matcher is Matcher.BM:
            m: Any = cv2.StereoBM_create(  # type: ignore[attr-defined]
                numDisparities=o.num_disparities, blockSize=o.block_size)
            m.setMinDisparity(o.min_disparity)
            m.setUniquenessRatio(o.uniqueness_ratio)
            m.setSpeckleWindowSize(o.speckle_window)
            m.setSpeckleRange(o.speckle_range)
            m.setTextureThreshold(o.texture_threshold)
            m.setPreFilterCap(o.pre_filter_cap)
            m.setDisp12MaxDiff(o.disp12_max_diff if o.lr_check is LRCheck.INTERNAL else -1)
        else:
            area = channels * o.block_size * o.block_size
            m = cv2.StereoSGBM_create(  # type: ignore[attr-defined]
                minDisparity=o.min_disparity, numDisparities=o.num_disparities, blockSize=o.block_size,
                P1=8 * area if o.p1 is None else o.p1, P2=32 * area if o.p2 is None else o.p2,
                disp12MaxDiff=o.disp12_max_diff if o.lr_check is LRCheck.INTERNAL else -1,
                preFilterCap=o.pre_filter_cap, uniquenessRatio=o.uniqueness_ratio,
                speckleWindowSize=o.speckle_window, speckleRange=o.speckle_range, mode=o.mode.cv)
        self._left = m
        self._right = cv2.ximgproc.createRightMatcher(m) if (o.lr_check is LRCheck.FULL or o.wls) else None
        # the strip check (see _check_strip) when no full right-to-left run is made anyway
        self._strip = None
        if o.edge_padding and self._right is None:
            bm: Any = cv2.StereoBM_create(  # type: ignore[attr-defined]
                numDisparities=o.num_disparities, blockSize=_STRIP_BLOCK)
            bm.setMinDisparity(o.min_disparity)
            bm.setUniquenessRatio(o.uniqueness_ratio)
            bm.setTextureThreshold(10)
            bm.setSpeckleWindowSize(0)
            bm.setDisp12MaxDiff(-1)
            bm.setPreFilterCap(31)
            self._strip = cv2.ximgproc.createRightMatcher(bm)
        self._channels = channels

    def __call__(self, left: np.ndarray, right: np.ndarray) -> DisparityMap:
        """Match one rectified pair.

        Raises
        ------
        InputError
            If the images are not 8-bit, differ in size, or are narrower than the range.
        """
        left, right = _as_pair(left, right)
        o = self.options
        if o.matcher is Matcher.BM and left.ndim == 3:
            left, right = (cv2.cvtColor(im, cv2.COLOR_BGR2GRAY) for im in (left, right))
        if self.vertical:
            left, right = (np.ascontiguousarray(np.swapaxes(im, 0, 1)) for im in (left, right))
        width = left.shape[1]
        if o.min_disparity + o.num_disparities >= width or o.min_disparity <= -width:
            raise InputError(f"disparity range {o.min_disparity}..{o.min_disparity + o.num_disparities} px does not "
                             f"fit images {width} px across")
        channels = 1 if left.ndim == 2 else left.shape[2]
        if self._channels != channels:
            self._build(channels)
        times: dict[str, float] = {}
        t0 = t = time.perf_counter()
        if self._learned is not None:
            d = self._match_learned(left, right, times)
        else:
            d = self._match_opencv(left, right, times)

        t = time.perf_counter()
        d = refine_disparity(left, right, d, iterations=o.refine_iterations, window=o.refine_window,
                             workspace=self._workspace)
        times["refine"] = time.perf_counter() - t
        measured = np.isfinite(d)

        confidence = None
        if o.wls:
            t = time.perf_counter()
            # Not createDisparityWLSFilter(matcher): that one also switches off the matcher's
            # own left-right check and speckle filter, for every later call.
            wls = cv2.ximgproc.createDisparityWLSFilterGeneric(True)
            wls.setDepthDiscontinuityRadius(int(math.ceil(0.33 * o.block_size)))
            wls.setLambda(float(o.wls_lambda))
            wls.setSigmaColor(float(o.wls_sigma))
            invalid_raw = (o.min_disparity - 1) * _FIXED
            fixed = np.where(measured, np.round(d * _FIXED), invalid_raw).astype(np.int16)
            filtered = wls.filter(fixed, left, disparity_map_right=self._raw_right).astype(np.float32) / np.float32(_FIXED)
            confidence = (wls.getConfidenceMap().astype(np.float32) / np.float32(255.0)).clip(0, 1)
            filtered[filtered <= o.min_disparity - 1] = np.nan
            # Keep the refined value where it was measured; WLS supplies the rest.
            d = np.where(measured, d, filtered).astype(np.float32)
            times["wls"] = time.perf_counter() - t

        if o.fill:
            t = time.perf_counter()
            d = fill_holes(d)
            times["fill"] = time.perf_counter() - t

        if self.vertical:
            d, measured = np.ascontiguousarray(d.T), np.ascontiguousarray(measured.T)
            if confidence is not None:
                confidence = np.ascontiguousarray(confidence.T)
        times["total"] = time.perf_counter() - t0
        return DisparityMap(disparity=d, measured=measured, confidence=confidence, options=o, time_s=times)

    def _match_learned(self, left: np.ndarray, right: np.ndarray, times: dict) -> np.ndarray:
        """The learned cost's disparity (before refinement), checked left against right and despeckled."""
        o = self.options
        t = time.perf_counter()
        d, d_right = self._learned(left, right, o.min_disparity, o.num_disparities)
        times["match"] = time.perf_counter() - t
        t = time.perf_counter()
        width = d.shape[1]
        # a match whose window reaches past the right image's edge is a guess (as with padding above)
        edge = max(5, o.refine_window // 2 if o.refine_iterations else 0)
        xs = np.arange(width, dtype=np.float32)[None, :]
        with np.errstate(invalid="ignore"):
            d[(xs - d < edge - 0.5) | (xs - d > width - 0.5 - edge)] = np.nan
        if o.lr_check is not LRCheck.OFF:  # internal and full alike: the right disparity comes from the same volume
            d = _lr_consistent_between(d, d_right, o.lr_tolerance_px)
        if o.speckle_window > 0:
            fixed = np.where(np.isfinite(d), np.round(d * _FIXED), (o.min_disparity - 1) * _FIXED).astype(np.int16)
            cv2.filterSpeckles(fixed, (o.min_disparity - 1) * _FIXED, o.speckle_window, o.speckle_range * _FIXED)
            d[fixed == (o.min_disparity - 1) * _FIXED] = np.nan
        times["lr"] = time.perf_counter() - t
        self._raw_right = None
        return d

    def _match_opencv(self, left: np.ndarray, right: np.ndarray, times: dict) -> np.ndarray:
        """OpenCV's matcher's disparity (before refinement), with the blind strip recovered."""
        o = self.options
        width = left.shape[1]
        t = time.perf_counter()
        pad_l, pad_r = _padding(o) if o.edge_padding else (0, 0)
        if pad_l or pad_r:
            left_p, right_p = (cv2.copyMakeBorder(im, 0, 0, pad_l, pad_r, cv2.BORDER_REPLICATE) for im in (left, right))
        else:
            left_p, right_p = left, right
        raw = self._left.compute(left_p, right_p)[:, pad_l:pad_l + width]
        times["match"] = time.perf_counter() - t
        invalid_raw = (o.min_disparity - 1) * _FIXED
        d = raw.astype(np.float32)
        d *= np.float32(1.0 / _FIXED)
        np.copyto(d, np.float32(np.nan), where=raw <= invalid_raw)
        if pad_l or pad_r:
            # a match in the padding is a pixel the right camera did not see; one whose window
            # reaches into it is a guess (on a plane: 0.2-0.5 px off within 4 px of the edge)
            edge = max(o.block_size // 2, o.refine_window // 2 if o.refine_iterations else 0)
            xs = np.arange(width, dtype=np.float32)[None, :]
            with np.errstate(invalid="ignore"):
                d[xs - d < edge - 0.5] = np.nan
                if o.min_disparity < 0:  # the right edge is padded too
                    d[xs - d > width - 0.5 - edge] = np.nan

        raw_right = None
        if self._right is not None:
            t = time.perf_counter()
            raw_right = self._right.compute(right_p, left_p)[:, pad_l:pad_l + width]
            if o.lr_check is LRCheck.FULL:
                d = _lr_consistent(d, raw_right, o.lr_tolerance_px, o.min_disparity + o.num_disparities)
            times["lr"] = time.perf_counter() - t
        elif self._strip is not None and pad_l:
            t = time.perf_counter()
            d = self._check_strip(d, left_p, right_p, pad_l)
            times["strip"] = time.perf_counter() - t
        self._raw_right = raw_right
        return d

    def _check_strip(self, d: np.ndarray, left_p: np.ndarray, right_p: np.ndarray, pad_l: int) -> np.ndarray:
        """The left–right check of the columns OpenCV would leave blind.

        Padded, a pixel there that the right camera did not see (its match lies left of the
        right image) can still find a wrong match inside it, and SGBM's own check lets such
        matches through (on a plane at 57 px of disparity: 113 of 115 pixels left of column
        57 off by more than 2 px). A right-to-left block matching (BM, 9 px, grey) over the
        right image's first columns (the strip plus the search width) confirms each value or
        drops it. On the Middlebury scenes it keeps nearly what an SGBM right-to-left run
        keeps (Adirondack: 56 % of its strip against 59 %), as accurately (bad-2 of the
        strip's values 0.5-3.8 % against 0.6-3.6 % over the six scenes), at a third of the
        time or less (Adirondack, one thread: 20-36 ms against 91 ms).
        """
        o = self.options
        max_d = o.min_disparity + o.num_disparities
        width = d.shape[1]
        strip = min(max(max_d, 0), width)
        if strip == 0:
            return d
        stop = min(left_p.shape[1], pad_l + strip + max(max_d, 0) + _STRIP_BLOCK)
        rows = _STRIP_BLOCK // 2  # BM leaves half its window unmatched at the top and bottom too
        crops = [cv2.copyMakeBorder(im[:, :stop] if im.ndim == 2 else cv2.cvtColor(im[:, :stop], cv2.COLOR_BGR2GRAY),
                                    rows, rows, 0, 0, cv2.BORDER_REPLICATE) for im in (right_p, left_p)]
        raw_right = self._strip.compute(crops[0], crops[1])[rows:rows + d.shape[0], pad_l:min(stop, pad_l + width)]
        return _strip_consistent(d, raw_right, strip, o.lr_tolerance_px, max_d)


def _strip_consistent(d: np.ndarray, raw_right: np.ndarray, strip: int, tolerance_px: float,
                      max_disparity: int) -> np.ndarray:
    """``d`` with its first ``strip`` columns kept only where the right-to-left disparity
    ``raw_right`` (OpenCV's right matcher for right columns ``0 ..``: fixed point, negated,
    ``-max_disparity`` for none) of the matched pixel agrees within ``tolerance_px``."""
    h = d.shape[0]
    part = d[:, :strip]
    d_right = -raw_right.astype(np.float32) / np.float32(_FIXED)
    d_right[raw_right <= -max_disparity * _FIXED] = np.nan
    xs = np.arange(strip, dtype=np.float32)[None, :]
    x_match = np.rint(xs - np.nan_to_num(part, nan=1e6)).astype(np.int64)
    inside = np.isfinite(part) & (x_match >= 0) & (x_match < raw_right.shape[1])
    rows = np.broadcast_to(np.arange(h)[:, None], part.shape)
    partner = np.full(part.shape, np.nan, np.float32)
    partner[inside] = d_right[rows[inside], x_match[inside]]
    with np.errstate(invalid="ignore"):
        ok = inside & (np.abs(partner - part) <= tolerance_px)
    out = d.copy()
    out[:, :strip] = np.where(ok, part, np.float32(np.nan))
    return out


def _padding(o: DisparityOptions) -> tuple[int, int]:
    """Columns to add on the left and right so that the matcher measures every column.

    SGBM computes columns ``max(min + num, 0) .. W + min(min, 0)`` only; BM loses half its
    window more (measured on OpenCV 5.1: first valid column 64 for SGBM and 67 for a 9-px BM
    window at ``0..64``). The right side is padded only for a negative minimum: two more
    columns there change SGBM's result far inside the image (4689 of Tsukuba's pixels).
    """
    half = max(o.block_size, _STRIP_BLOCK) // 2
    right = -o.min_disparity + half if o.min_disparity < 0 else 0
    return max(o.min_disparity + o.num_disparities, 0) + half, right


def _lr_consistent(d_left: np.ndarray, raw_right: np.ndarray, tolerance_px: float, max_disparity: int) -> np.ndarray:
    """NaN where the right-to-left disparity at the matched pixel disagrees with the left one.

    ``createRightMatcher`` searches ``-(max - 1) .. -min`` and returns the right image's
    disparities negated (fixed point), with ``-max`` as "no estimate"; a left pixel ``x``
    with disparity ``d`` matches right pixel ``x - d``, whose disparity must be ``d`` too.
    """
    d_right = -raw_right.astype(np.float32) / np.float32(_FIXED)
    d_right[raw_right <= -max_disparity * _FIXED] = np.nan
    # The right matcher cannot see the last ``max_disparity`` columns of the right image (its
    # partners would lie beyond the left image's edge): no verdict there, keep the value.
    return _lr_consistent_right(d_left, d_right, tolerance_px, blind_from=d_left.shape[1] - max_disparity)


def _lr_consistent_right(d_left: np.ndarray, d_right: np.ndarray, tolerance_px: float, *,
                         blind_from: int | None = None) -> np.ndarray:
    """NaN where the right image's disparity ``d_right`` at the matched pixel ``x - d`` (NaN for
    none) differs from the left one by more than ``tolerance_px``; right columns from
    ``blind_from`` on without a value give no verdict (the value is kept)."""
    h, w = d_left.shape
    xs = np.arange(w, dtype=np.float32)[None, :]
    x_match = np.rint(xs - np.nan_to_num(d_left, nan=-1e6)).astype(np.int64)
    inside = np.isfinite(d_left) & (x_match >= 0) & (x_match < w)
    rows = np.broadcast_to(np.arange(h)[:, None], (h, w))
    partner = np.full((h, w), np.nan, np.float32)
    partner[inside] = d_right[rows[inside], x_match[inside]]
    with np.errstate(invalid="ignore"):
        ok = inside & (np.abs(partner - d_left) <= tolerance_px)
    if blind_from is not None:
        ok |= inside & np.isnan(partner) & (x_match >= blind_from)
    return np.where(ok, d_left, np.float32(np.nan)).astype(np.float32)


def _lr_consistent_between(d_left: np.ndarray, d_right: np.ndarray, tolerance_px: float) -> np.ndarray:
    """NaN where neither right pixel beside the match ``x - d`` (``floor`` and ``ceil`` of it)
    has a disparity (NaN for none) within ``tolerance_px`` of the left one: OpenCV's own check
    (``disp12MaxDiff``) tries both, since the match lies between them; here both sides are
    sub-pixel values (the learned matcher's, each with its parabola).

    Comparing a sub-pixel left value with the right pixel nearest to the match, as
    :func:`_lr_consistent_right` does, drops pixels whose match lies near the middle of two
    right pixels when the nearer one belongs to the other side of an edge. Chosen on the
    scenes the mb weights were trained on (Motorcycle, Pipes, Reindeer): 1.08 points more
    measured pixels there at 0.45 points more bad-2 among them (of the pixels it adds, 52-70 %
    are right, by scene); see docs/learned-depth.md.
    """
    h, w = d_left.shape
    xs = np.arange(w, dtype=np.float32)[None, :]
    x_match = xs - np.nan_to_num(d_left, nan=-1e6)
    rows = np.broadcast_to(np.arange(h)[:, None], (h, w))
    ok = np.zeros((h, w), bool)
    for side in (np.floor(x_match), np.ceil(x_match)):
        xm = side.astype(np.int64)
        inside = np.isfinite(d_left) & (xm >= 0) & (xm < w)
        partner = np.full((h, w), np.nan, np.float32)
        partner[inside] = d_right[rows[inside], xm[inside]]
        with np.errstate(invalid="ignore"):
            ok |= inside & (np.abs(partner - d_left) <= tolerance_px)
    return np.where(ok, d_left, np.float32(np.nan)).astype(np.float32)


def compute_disparity(left: ImageLike, right: ImageLike, options: DisparityOptions | None = None, *,
                      vertical: bool = False) -> DisparityMap:
    """Disparity of one rectified pair, given as arrays, image files' paths or ImageReads (see
    :class:`DisparityMatcher`, which keeps the matcher between calls)."""
    left, right = as_image(left, "left image"), as_image(right, "right image")
    return DisparityMatcher(options, vertical=vertical)(left, right)
