"""The disparity range to search: the data set's own, or the scene's, found by a coarse pass.

A working range in metres is the right knob for a rig on a vehicle; for a single pair it is
often a guess, and a wide guess costs twice. ``0.5 m .. 20 m`` through an imported Middlebury
rig (f = 1000 px, B = 0.18 m) is a search of 370 disparities: SGBM takes four times as long,
and its cost volume is mostly noise that the smoothness term spreads into the true range.
Without a range, :func:`scene_disparity_range` finds the scene's own from a match at a
quarter of the resolution (a sixteenth of the pixels, a quarter of the disparities: under a
tenth of the full match), inside a bound such as :func:`search_bound` gives. An imported
rectified data set carries its range (:attr:`Rectification.disparity_range_px
<epipolar.stereo.rectification.Rectification.disparity_range_px>`): :func:`given_range`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from epipolar.core.checks import check_int
from epipolar.core.errors import InputError
from epipolar.depth.disparity import DisparityMatcher, DisparityOptions, disparity_for_depth
from epipolar.stereo.rectification import Rectification

__all__ = [
    "choose_range", "COARSE_FACTOR", "depth_span_m", "given_range", "RangeChoice", "scene_disparity_range",
    "search_bound", "to_search",
]


#: ``RangeChoice.source`` of the range an imported data set carries.
GIVEN_SOURCE = "the data set's own range (rig file)"

#: The coarse pass matches at 1/COARSE_FACTOR of the resolution (fewer for images under 320 px).
COARSE_FACTOR = 4

#: Fraction of the coarse pixels below the lowest and above the highest disparity kept, percent:
#: a few mismatches never widen the range, a near object of a few hundred pixels always does.
_TAIL_PERCENT = 0.5

#: The coarse pass says nothing when it measured fewer of its pixels than this (with texture).
_MIN_MEASURED = 0.02

#: Mean |x-derivative| (3x3 Sobel, grey levels) over a 5x5 window below which a pixel has no texture.
_MIN_TEXTURE = 8.0


def to_search(lowest_px: float, highest_px: float, *, margin_px: int = 2) -> tuple[int, int]:
    """``(min_disparity, num_disparities)`` covering ``lowest_px .. highest_px`` and a margin,
    ``num`` a multiple of 16 as the matchers need."""
    lo = math.floor(lowest_px) - int(margin_px)
    num = max(16, math.ceil((math.ceil(highest_px) + int(margin_px) - lo + 1) / 16.0) * 16)
    return lo, num


def given_range(rect: Rectification) -> tuple[int, int] | None:
    """The search range an imported data set carries (``rect.disparity_range_px``), or None.

    Examples
    --------
    >>> rig, rect = import_middlebury("Adirondack/calib.txt")   # ndisp=73   # doctest: +SKIP
    >>> given_range(rect)                                                     # doctest: +SKIP
    (-2, 80)
    """
    if rect.disparity_range_px is None:
        return None
    return to_search(*rect.disparity_range_px)


def depth_span_m(rect: Rectification, lowest_px: float, highest_px: float) -> tuple[float, float]:
    """The depths, metres, that disparities ``lowest_px .. highest_px`` span: ``(near_m, far_m)``.

    From ``Q`` (``Z = Q[2,3] / (Q[3,2]·d + Q[3,3])``); ``far_m`` is ``inf`` where the lowest
    disparity lies at or beyond infinity (``d + doffs <= 0``).

    Raises
    ------
    InputError
        If the rectification has no metric ``Q`` or the span is not ordered.
    """
    if not rect.has_metric_depth:
        raise InputError("the rectification has no metric Q, so disparities have no depth in metres")
    if not (math.isfinite(lowest_px) and math.isfinite(highest_px) and lowest_px < highest_px):
        raise InputError(f"disparity span: need lowest < highest, got {lowest_px!r} .. {highest_px!r} px")
    Q = rect.Q

    def depth(d: float) -> float:
        w = Q[3, 2] * d + Q[3, 3]
        return float(Q[2, 3] / w) if w * np.sign(Q[2, 3]) > 0 else math.inf

    near_m, far_m = depth(highest_px), depth(lowest_px)
    if not near_m < far_m:
        raise InputError(f"disparities {lowest_px:g} .. {highest_px:g} px hold no positive depths for this rig")
    return near_m, far_m


@dataclass(frozen=True, kw_only=True)
class RangeChoice:
    """Where a depth job searches, and why (:func:`choose_range`).

    Attributes
    ----------
    options : DisparityOptions
        The matcher's options with the range to search (the bound of the coarse pass when
        ``auto``).
    near_m, far_m : float or None
        The working range in metres (the user's, or the coarse pass's bound); None when the
        range is in pixels or the data set's. With ``auto`` it bounds the outputs (the cloud)
        but not the engine (see :meth:`engine_range`).
    auto : bool
        Each pair's range is found by a coarse pass inside ``options``' range.
    source : str
        In words, for the user and the summary (``disparity_range_from``).
    """

    options: DisparityOptions
    near_m: float | None
    far_m: float | None
    auto: bool
    source: str

    def engine_range(self) -> tuple[float | None, float | None]:
        """``near_m, far_m`` for :class:`~epipolar.depth.stereo_depth.StereoDepth` (None, None with ``auto``)."""
        return (None, None) if self.auto else (self.near_m, self.far_m)

    def span_m(self, rect: Rectification) -> tuple[float, float]:
        """The working range in metres: the given one, else the depths the searched disparities span."""
        if self.near_m is not None and self.far_m is not None:
            return self.near_m, self.far_m
        if rect.disparity_range_px is not None and self.source == GIVEN_SOURCE:
            return depth_span_m(rect, *rect.disparity_range_px)
        lo = self.options.min_disparity
        return depth_span_m(rect, lo, lo + self.options.num_disparities - 1)


def choose_range(rect: Rectification, options: DisparityOptions, *, near_m: float | None = None,
                 far_m: float | None = None, pixels: bool = False,
                 default_m: tuple[float, float] = (0.5, 20.0), auto: bool = True) -> RangeChoice:
    """The range a depth job searches: the user's, else the data set's, else the scene's.

    ``pixels``: ``options`` already holds the user's range in pixels. A working range
    ``near_m .. far_m`` is used as given. Without either, a rectification that carries its
    data set's range (:func:`given_range`) is searched over that; otherwise each pair is
    searched over what a coarse pass finds inside ``default_m`` (:func:`search_bound`), or,
    with ``auto=False`` (run mode: no coarse pass per cycle), over ``default_m`` itself.
    """
    if pixels:
        return RangeChoice(options=options, near_m=None, far_m=None, auto=False, source="--disparities")
    if near_m is not None and far_m is not None:
        return RangeChoice(options=options, near_m=near_m, far_m=far_m, auto=False,
                           source=f"--range {near_m:g}..{far_m:g} m")
    given = given_range(rect)
    if given is not None:
        return RangeChoice(options=options.with_range(*given), near_m=None, far_m=None, auto=False,
                           source=GIVEN_SOURCE)
    lo_m, hi_m = default_m
    if not auto:
        return RangeChoice(options=options, near_m=lo_m, far_m=hi_m, auto=False,
                           source=f"the default range {lo_m:g}..{hi_m:g} m")
    return RangeChoice(options=options.with_range(*search_bound(rect, lo_m, hi_m)), near_m=lo_m, far_m=hi_m,
                       auto=True, source=f"a coarse pass within {lo_m:g}..{hi_m:g} m")


def search_bound(rect: Rectification, near_m: float, far_m: float) -> tuple[int, int]:
    """The search that covers ``near_m .. far_m`` as far as the images allow: the bound of a
    coarse pass. Unlike :func:`~epipolar.depth.disparity.disparity_range` a near limit whose
    disparity is wider than the image is not refused but clipped (what is nearer than that is
    not in both images anyway).

    Raises
    ------
    InputError
        If the range is not ordered and positive or the rectification has no metric ``Q``.
    """
    if not 0 < near_m < far_m:
        raise InputError(f"working range: need 0 < near < far, got {near_m} m .. {far_m} m")
    width = rect.image_size.height if rect.vertical else rect.image_size.width
    d_near = float(disparity_for_depth(rect, near_m))
    d_far = -rect.Q[3, 3] / rect.Q[3, 2] if math.isinf(far_m) else float(disparity_for_depth(rect, far_m))
    lo, hi = sorted((d_far, d_near))
    lo, num = to_search(lo, min(hi, width - 1.0))
    while num > 16 and lo + num >= width:
        num -= 16
    if lo + num >= width:
        raise InputError(f"working range {near_m:g} m .. {far_m:g} m: its far end alone needs disparities up to "
                         f"{lo + num} px, wider than the images ({width} px)")
    return lo, num


def scene_disparity_range(left: np.ndarray, right: np.ndarray, *, bound: tuple[int, int],
                          vertical: bool = False, factor: int = COARSE_FACTOR) -> tuple[int, int]:
    """The disparities a rectified pair holds, from a coarse match: ``(min_disparity, num_disparities)``.

    Both images are reduced by ``factor`` (area averaging), matched over ``bound`` scaled
    down (the ``fast`` preset, no refinement, no filling), and the range between the 0.5th
    and the 99.5th percentile of the measured coarse disparities (where the image has
    texture: SGBM "matches" a flat region at any disparity), scaled up and widened by two
    coarse pixels each way, is the search, clipped to ``bound``. When the coarse pass
    measures less than 2 % of its pixels, or the images are too small to reduce, ``bound``
    itself comes back.

    On the six Middlebury scenes of the test data, searched within ``0 .. W/2``, the range
    found holds every non-occluded pixel of the ground truth and is 30 to 83 px wide
    (``ndisp``: 15 to 101).

    Parameters
    ----------
    left, right : (H, W) or (H, W, 3) uint8 ndarray
        The rectified pair.
    bound : (int, int)
        ``(min_disparity, num_disparities)`` that the scene is known to lie in.
    vertical : bool
        A vertical rig (matched along columns).
    factor : int
        Reduction of the coarse pass, 2 or more (fewer for images under ``80 * factor`` px
        across).

    Returns
    -------
    (int, int)
        ``(min_disparity, num_disparities)``, ``num`` a multiple of 16, inside ``bound``.

    Raises
    ------
    InputError
        If the images are not an 8-bit pair of one size, or ``bound`` is not a search range
        that fits them.
    """
    lo_b, num_b = (check_int(v, name) for v, name in zip(bound, ("bound min_disparity", "bound num_disparities")))
    check_int(factor, "factor", low=2)
    if num_b <= 0 or num_b % 16:
        raise InputError(f"bound: num_disparities must be a positive multiple of 16, got {num_b}")
    if not (isinstance(left, np.ndarray) and isinstance(right, np.ndarray) and left.shape == right.shape
            and left.ndim in (2, 3) and left.dtype == np.uint8 == right.dtype):
        raise InputError("left, right: expected two 8-bit images of one size")
    if vertical:
        left, right = (np.ascontiguousarray(np.swapaxes(im, 0, 1)) for im in (left, right))
    h, w = left.shape[:2]
    if lo_b + num_b >= w or lo_b <= -w:
        raise InputError(f"bound: disparities {lo_b}..{lo_b + num_b} px do not fit images {w} px across")
    s = min(int(factor), w // 80)
    if s < 2:
        return lo_b, num_b
    small = [cv2.resize(im, (w // s, h // s), interpolation=cv2.INTER_AREA) for im in (left, right)]
    w_c = w // s
    lo_c = math.floor(lo_b / s)
    num_c = max(16, math.ceil((math.ceil((lo_b + num_b) / s) - lo_c) / 16) * 16)
    while num_c > 16 and lo_c + num_c >= w_c:
        num_c -= 16
    if lo_c + num_c >= w_c:
        return lo_b, num_b
    options = DisparityOptions.preset("fast", refine_iterations=0, fill=False).with_range(lo_c, num_c)
    coarse = DisparityMatcher(options)(small[0], small[1])
    # SGBM "matches" a flat region at any disparity: count only pixels with texture in their window
    grey = small[0] if small[0].ndim == 2 else cv2.cvtColor(small[0], cv2.COLOR_BGR2GRAY)
    texture = cv2.boxFilter(np.abs(cv2.Sobel(grey, cv2.CV_32F, 1, 0)), -1, (5, 5)) >= _MIN_TEXTURE
    values = coarse.disparity[coarse.measured & texture]
    if values.size < _MIN_MEASURED * coarse.disparity.size:
        return lo_b, num_b
    low, high = np.percentile(values, [_TAIL_PERCENT, 100.0 - _TAIL_PERCENT])
    lo = max(math.floor(low * s) - 2 * s, lo_b)
    hi = min(math.ceil(high * s) + 2 * s + 1, lo_b + num_b)
    num = max(16, math.ceil((hi - lo) / 16) * 16)
    if lo + num > lo_b + num_b:  # rounded up past the bound: keep its top, move the bottom down
        lo = lo_b + num_b - num
    return lo, num
