"""Sector distances: the nearest obstacle per angular sector of a depth map (a robust percentile of
the horizontal range), with its uncertainty and the fraction of valid pixels.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from epipolar.core.checks import check_int, check_real
from epipolar.core.errors import InputError
from epipolar.depth.stereo_depth import DepthFrame
from epipolar.stereo.rectification import Rectification

__all__ = [
    "check_n_sectors", "empty_sectors", "focal_centre", "MIN_VALID_PIXELS", "row_band", "sector_distances",
    "sector_edges_deg", "SectorDistance",
]


#: A sector's distance is never taken from fewer measured pixels than this.
MIN_VALID_PIXELS = 10

#: The percentile's rank is at least this (0-based): two wrong pixels can never set a distance.
_MIN_RANK = 2.0

#: Pixels per independent sample of depth (the matching window): widens the percentile's spread.
_PIXELS_PER_SAMPLE = 25.0

_MAX_SECTORS = 360


# Sectors
@dataclass(frozen=True)
class SectorDistance:
    """The distance of the nearest obstacle in one horizontal sector.

    Attributes
    ----------
    index : int
        0 for the leftmost sector.
    angle_from_deg, angle_to_deg : float
        The sector's horizontal angles in the rectified left camera, degrees, negative to
        the left of the optical axis; ``angle_from_deg < angle_to_deg``.
    distance_m : float
        Horizontal range ``sqrt(X² + Z²)`` at the chosen low percentile of the sector's
        measured pixels, metres; NaN when unknown (too few measured pixels), never 0 or inf.
    sigma_m : float
        One standard deviation of ``distance_m``, metres (NaN when it is unknown).
    valid_fraction : float
        Fraction of the sector's pixels (in the row band) with a measured depth, 0..1.
    """

    index: int
    angle_from_deg: float
    angle_to_deg: float
    distance_m: float
    sigma_m: float
    valid_fraction: float

    @property
    def known(self) -> bool:
        """True when the sector has a distance."""
        return math.isfinite(self.distance_m)

    @property
    def angle_deg(self) -> float:
        """The sector's middle angle, degrees."""
        return 0.5 * (self.angle_from_deg + self.angle_to_deg)

    def to_dict(self) -> dict:
        """Plain JSON values; NaN as None."""
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in dataclasses.asdict(self).items()}


def focal_centre(rect: Rectification) -> tuple[float, float]:
    if not isinstance(rect, Rectification):
        raise InputError(f"rect: expected a Rectification, got {type(rect).__name__}")
    P1 = np.asarray(rect.P1, dtype=np.float64)
    f, cx = float(P1[0, 0]), float(P1[0, 2])
    if not (math.isfinite(f) and f > 0 and math.isfinite(cx)):
        raise InputError(f"rect: P1 has no usable focal length and centre (f = {f!r}, cx = {cx!r})")
    return f, cx


def check_n_sectors(n_sectors: Any) -> int:
    return check_int(n_sectors, "sectors", low=1, high=_MAX_SECTORS, what=f"a whole number from 1 to {_MAX_SECTORS}")


def sector_edges_deg(rect: Rectification, n_sectors: int = 9, *, width: int | None = None) -> np.ndarray:
    """The angles that bound the sectors: ``n_sectors + 1`` values, degrees, left to right.

    The first is the angle of the left edge of the image (``x = -0.5``), the last that of
    the right edge (``x = W - 0.5``), and the sectors between them are equal angles.

    Parameters
    ----------
    rect : Rectification
        Gives ``f = P1[0, 0]``, ``cx = P1[0, 2]`` and the width.
    n_sectors : int
    width : int, optional
        Image width, pixels; default the rectification's.

    Returns
    -------
    (n_sectors + 1,) float64 ndarray
    """
    f, cx = focal_centre(rect)
    n = check_n_sectors(n_sectors)
    w = rect.image_size.width if width is None else int(width)
    lo = math.degrees(math.atan((-0.5 - cx) / f))
    hi = math.degrees(math.atan((w - 0.5 - cx) / f))
    return np.linspace(lo, hi, n + 1)


def empty_sectors(rect: Rectification, n_sectors: int = 9) -> tuple[SectorDistance, ...]:
    """The sectors of a rig with nothing measured: every distance unknown (NaN)."""
    edges = sector_edges_deg(rect, n_sectors)
    return tuple(SectorDistance(i, float(edges[i]), float(edges[i + 1]), math.nan, math.nan, 0.0)
                 for i in range(len(edges) - 1))


def row_band(rows: tuple[float, float], height: int) -> tuple[int, int]:
    """First and one-past-last pixel rows whose centres lie in the band of fractions ``rows``."""
    try:
        a, b = (float(v) for v in rows)
    except (TypeError, ValueError):
        raise InputError(f"rows: expected two fractions of the image height (top, bottom), got {rows!r}") from None
    if not (0.0 <= a < b <= 1.0):
        raise InputError(f"rows: need 0 <= top < bottom <= 1 (fractions of the image height from the top), "
                         f"got {a:g} .. {b:g}")
    first = max(0, math.ceil(a * height - 0.5))
    stop = min(height, math.floor(b * height - 0.5) + 1)
    if stop <= first:
        raise InputError(f"rows: the band {a:g} .. {b:g} holds no row of a {height} px high image")
    return first, stop


def _at_rank(values: dict[int, float], position: float) -> float:
    """Linear interpolation between the order statistics at ``floor(position)`` and the next one."""
    i = math.floor(position)
    j = i + 1 if i + 1 in values else i
    return values[i] + (position - i) * (values[j] - values[i])


def sector_distances(frame_or_depth: DepthFrame | np.ndarray, rect: Rectification | None = None, *,
                     n_sectors: int = 9, percentile: float = 5.0, rows: tuple[float, float] = (0.0, 1.0),
                     min_valid_fraction: float = 0.02,
                     sigma_fn: Callable[[float], float] | None = None) -> tuple[SectorDistance, ...]:
    """The distance of the nearest obstacle in each horizontal sector of the view.

    See the module's notes for the sectors and the uncertainty.

    Parameters
    ----------
    frame_or_depth : DepthFrame or (H, W) float ndarray
        Depth of the rectified left image, metres, NaN (or not positive) where not measured.
    rect : Rectification, optional
        The rectification the depth belongs to (``P1`` gives ``f`` and ``cx``); default the
        frame's.
    n_sectors : int
        Number of equal angles across the view, 1 to 360.
    percentile : float
        The low percentile of the sector's ranges that is its distance, 0..100.
    rows : (float, float)
        The band of rows used, as fractions of the image height from the top
        (``(0.3, 0.9)`` leaves out the top 30 % and the bottom 10 %).
    min_valid_fraction : float
        A sector with a smaller fraction of measured pixels in the band (or fewer than 10)
        has distance NaN.
    sigma_fn : callable, optional
        Depth standard deviation at a depth, metres -> metres (``engine.sigma_at``).
        Default: the frame's ``sigma_m`` at the pixel, or no model part for a bare array.

    Returns
    -------
    tuple of SectorDistance
        ``n_sectors`` of them, left to right.

    Raises
    ------
    InputError
        If the depth is not 2-D, its width differs from the rectification's, or an
        argument is out of range.

    Examples
    --------
    >>> sectors = sector_distances(frame, sigma_fn=engine.sigma_at)          # doctest: +SKIP
    >>> [round(s.distance_m, 2) for s in sectors]                             # doctest: +SKIP
    [4.11, nan, 3.02, 2.98, 2.97, 3.01, 5.6, 7.2, 9.8]
    """
    frame = frame_or_depth if isinstance(frame_or_depth, DepthFrame) else None
    if frame is not None:
        depth = frame.depth_m
        rect = frame.rectification if rect is None else rect
    else:
        depth = np.asarray(frame_or_depth)
    if rect is None:
        raise InputError("rect: give the rectification with a bare depth array")
    if depth.ndim != 2 or not np.issubdtype(depth.dtype, np.floating) or depth.size == 0:
        raise InputError(f"depth: expected an (H, W) float array, got {depth.dtype} of shape {depth.shape}")
    h, w = depth.shape
    if w != rect.image_size.width or h != rect.image_size.height:
        raise InputError(f"depth is {w}x{h} but the rectification is {rect.image_size}")
    check_real(percentile, "percentile", low=0.0, high=100.0)
    check_real(min_valid_fraction, "min_valid_fraction", low=0.0, high=1.0, what="a fraction from 0 to 1")
    if sigma_fn is not None and not callable(sigma_fn):
        raise InputError(f"sigma_fn: expected a function of depth, got {type(sigma_fn).__name__}")
    f, cx = focal_centre(rect)
    edges = sector_edges_deg(rect, n_sectors)
    y0, y1 = row_band(rows, h)

    columns = np.arange(w, dtype=np.float64)
    tan_col = (columns - cx) / f
    sector_of_col = np.clip(np.searchsorted(edges, np.degrees(np.arctan(tan_col)), side="right") - 1,
                            0, len(edges) - 2)
    secant = np.sqrt(1.0 + tan_col * tan_col)  # range / depth of each column
    secant32 = secant.astype(np.float32)
    band = np.asarray(depth[y0:y1], dtype=np.float32)
    sigma_band = frame.sigma_m[y0:y1] if (frame is not None and sigma_fn is None) else None
    p = float(percentile) / 100.0
    bounds = np.searchsorted(sector_of_col, np.arange(len(edges)))  # a sector's columns are contiguous
    # Column-major, so that each sector's pixels are one contiguous block.
    band_range = np.multiply(band.T, secant32[:, None], order="C")  # (W, rows) ranges; NaN, 0, < 0: not measured
    with np.errstate(invalid="ignore"):
        measured_band = np.greater(band_range, 0.0)
        measured_band &= np.less(band_range, np.float32(np.inf))
    n_rows = y1 - y0
    out = []
    for i in range(len(edges) - 1):
        c0, c1 = int(bounds[i]), int(bounds[i + 1])
        n_pixels = (c1 - c0) * (y1 - y0)
        a0, a1 = float(edges[i]), float(edges[i + 1])
        if n_pixels == 0:
            out.append(SectorDistance(i, a0, a1, math.nan, math.nan, 0.0))
            continue
        block = band_range[c0:c1]
        ranges = block[measured_band[c0:c1]]
        n = len(ranges)
        fraction = n / n_pixels
        if n < MIN_VALID_PIXELS or fraction < min_valid_fraction:
            out.append(SectorDistance(i, a0, a1, math.nan, math.nan, fraction))
            continue
        pos = min(max(p * (n - 1), _MIN_RANK), n - 1.0)
        q = pos / (n - 1)
        spread = math.sqrt(n * q * (1.0 - q) * _PIXELS_PER_SAMPLE)
        lo, hi = max(0.0, pos - spread), min(n - 1.0, pos + spread)
        ranks = sorted({min(math.floor(t) + k, n - 1) for t in (pos, lo, hi) for k in (0, 1)})
        # One selection up to the highest rank needed, then a sort of that low end only.
        k_max = ranks[-1]
        if k_max < n - 1:
            ranges.partition(k_max)
        low = np.sort(ranges[: k_max + 1])
        at = dict(zip(ranks, low[ranks].astype(np.float64).tolist(), strict=True))
        distance = _at_rank(at, pos)
        sampling = (_at_rank(at, hi) - _at_rank(at, lo)) / (hi - lo) * spread if hi > lo else 0.0
        # the pixel that gives the distance (its column sets range / depth)
        col, row = divmod(int(np.argmax(block == np.float32(at[min(round(pos), n - 1)]))), n_rows)
        ratio = float(secant[c0 + col])
        if sigma_fn is not None:
            model = float(sigma_fn(float(band[row, c0 + col]))) * ratio
        elif sigma_band is not None:
            model = float(sigma_band[row, c0 + col]) * ratio
        else:
            model = 0.0
        sigma = math.hypot(model, sampling) if math.isfinite(model) else math.nan
        out.append(SectorDistance(i, a0, a1, distance, sigma, fraction))
    return tuple(out)
