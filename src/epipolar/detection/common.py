"""Shared steps of every board detector: reduced copies for speed, corner refinement with
windows sized from the grid, X-junction and grid checks, sharpness and blur figures.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from epipolar.core.camera import ImageSize
from epipolar.detection.types import DetectOptions
from epipolar.targets.board import Board

__all__ = [
    "blur_figure", "chessboard_numbering", "corner_profile", "corner_sharpness", "grid_outliers",
    "grid_spacing", "half_windows", "near_edge", "noise_dominated", "orientation_sign",
    "predict_from_neighbours", "reduced_again", "reduced_copy_of", "ReducedCopy", "subpix",
    "SUBPIX_CRITERIA", "x_junction",
]


@dataclass(frozen=True)
class ReducedCopy:
    """A reduced copy of the image and how its pixels map back to full resolution."""

    image: np.ndarray
    scale: np.ndarray  # (2,) copy pixels per full-resolution pixel, x and y

    def to_full(self, points: np.ndarray) -> np.ndarray:
        """Points on the copy at full resolution (pixel-centre convention)."""
        return (np.asarray(points, dtype=np.float64) + 0.5) / self.scale - 0.5

    @property
    def reduced(self) -> bool:
        return bool(self.scale[0] < 1.0)


def reduced_copy_of(gray: np.ndarray, side_px: int, *, whole_factor: bool = True) -> ReducedCopy:
    """A copy whose long side is about ``side_px`` (the image itself when it is not larger).

    From twice the size on, the reduction is by a whole factor (the image cropped by less
    than the factor at the right and bottom), which OpenCV's area averaging does several
    times faster than a fractional one (and factors of two faster still).
    """
    long_side = max(gray.shape)
    ratio = long_side / side_px
    if ratio <= 1.0:
        return ReducedCopy(gray, np.ones(2))
    if ratio >= 2.0 and whole_factor:
        f = round(ratio)
        h, w = gray.shape[0] // f * f, gray.shape[1] // f * f
        small, left = gray[:h, :w], f
        while left % 2 == 0:  # halving has its own fast path: two halvings cost a tenth of one quartering
            small = cv2.resize(small, (small.shape[1] // 2, small.shape[0] // 2), interpolation=cv2.INTER_AREA)
            left //= 2
        if left > 1:
            small = cv2.resize(small, (small.shape[1] // left, small.shape[0] // left), interpolation=cv2.INTER_AREA)
        return ReducedCopy(small, np.full(2, 1.0 / f))
    dsize = (max(1, round(gray.shape[1] / ratio)), max(1, round(gray.shape[0] / ratio)))
    small = cv2.resize(gray, dsize, interpolation=cv2.INTER_AREA)
    return ReducedCopy(small, np.array([dsize[0] / gray.shape[1], dsize[1] / gray.shape[0]]))


def reduced_again(copy: ReducedCopy, side_px: int) -> ReducedCopy:
    """A reduced copy of a copy (the scales compose)."""
    sub = reduced_copy_of(copy.image, side_px)
    return ReducedCopy(sub.image, sub.scale * copy.scale)


def noise_dominated(image: np.ndarray) -> bool:
    """True when neighbouring pixels are nearly uncorrelated: the copy is mostly pixel noise.

    For white noise the variance of the difference of neighbours is twice the variance;
    any picture with structure (a board included, even under heavy noise) is far below.
    """
    img = image.astype(np.float32)
    var = float(img.var())
    if var <= 1e-6:
        return False
    return float(np.diff(img, axis=1).var()) > 1.0 * var  # ratio > 0.5 of the white-noise value


def grid_spacing(corners: np.ndarray, cols: int, rows: int) -> np.ndarray:
    """Distance from each grid corner to its nearest grid neighbour, (N,) pixels."""
    g = corners.reshape(rows, cols, 2)
    d = np.full((rows, cols), np.inf)
    dx = np.linalg.norm(np.diff(g, axis=1), axis=2)
    dy = np.linalg.norm(np.diff(g, axis=0), axis=2)
    d[:, :-1] = np.minimum(d[:, :-1], dx)
    d[:, 1:] = np.minimum(d[:, 1:], dx)
    d[:-1, :] = np.minimum(d[:-1, :], dy)
    d[1:, :] = np.minimum(d[1:, :], dy)
    return d.ravel()


SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-3)


def subpix(gray: np.ndarray, corners: np.ndarray, half_px: np.ndarray) -> np.ndarray:
    """cornerSubPix with a per-corner half-window (pixels), grouped by window size."""
    out = corners.astype(np.float32).copy()
    h, w_img = gray.shape[:2]
    out[:, 0] = np.clip(out[:, 0], 0, w_img - 1)  # cornerSubPix refuses a start outside the image
    out[:, 1] = np.clip(out[:, 1], 0, h - 1)
    for w in np.unique(half_px):
        sel = np.nonzero(half_px == w)[0]
        pts = out[sel].reshape(-1, 1, 2)
        cv2.cornerSubPix(gray, pts, (int(w), int(w)), (-1, -1), SUBPIX_CRITERIA)
        out[sel] = pts.reshape(-1, 2)
    return out.astype(np.float64)


def half_windows(spacing: np.ndarray, fraction: float, options: DetectOptions) -> np.ndarray:
    return np.clip(np.round(fraction * spacing), 2, options.max_half_window_px).astype(int)


def corner_profile(gray: np.ndarray, corners: np.ndarray,
                   radius_px: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The image on a circle around each point: (contrast, asymmetry, sectors), each (N,).

    On a circle around a chessboard corner the image is point-symmetric (the same at
    opposite angles: two dark and two bright sectors). A point on an edge or inside a
    square is not: opposite samples differ, or there are not four sectors. Contrast is
    the grey-level range on the circle; asymmetry the mean difference of opposite samples
    over that range.
    """
    ang = np.linspace(0.0, 2 * np.pi, 24, endpoint=False)
    r = np.asarray(radius_px, dtype=np.float64)[:, None]
    mx = (corners[:, 0:1] + r * np.cos(ang)).astype(np.float32)
    my = (corners[:, 1:2] + r * np.sin(ang)).astype(np.float32)
    vals = cv2.remap(gray, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float64)
    contrast = vals.max(axis=1) - vals.min(axis=1)
    asym = np.abs(vals - np.roll(vals, 12, axis=1)).mean(axis=1) / np.maximum(contrast, 1e-9)
    bright = vals > 0.5 * (vals.max(axis=1, keepdims=True) + vals.min(axis=1, keepdims=True))
    sectors = (bright != np.roll(bright, 1, axis=1)).sum(axis=1)
    return contrast, asym, sectors


def x_junction(gray: np.ndarray, corners: np.ndarray, radius_px: np.ndarray) -> np.ndarray:
    """Whether each point is the centre of an X-junction, (N,) bool (see _corner_profile)."""
    if len(corners) == 0:
        return np.zeros(0, dtype=bool)
    contrast, asym, sectors = corner_profile(gray, corners, radius_px)
    return (contrast >= 6.0) & (asym < 0.25) & (sectors == 4)


def grid_outliers(corners: np.ndarray, cols: int, rows: int, spacing: np.ndarray) -> np.ndarray:
    """Corners out of line with their grid neighbours, (N,) bool.

    Inside the grid: farther than a quarter of the local spacing from the midpoint of the
    two neighbours on its row or column. On the border: farther than 0.35 spacings from
    the straight extrapolation of the next two (measured at most 0.18 on real lenses,
    fisheye included, for correct corners).
    """
    g = corners.reshape(rows, cols, 2)
    bad = np.zeros((rows, cols), dtype=bool)
    sp = spacing.reshape(rows, cols)
    for axis, n in ((1, cols), (0, rows)):
        if n < 3:
            continue
        h, s_ = np.moveaxis(g, axis, 0), np.moveaxis(sp, axis, 0)
        b_ = np.moveaxis(bad, axis, 0)  # a view: writes go to bad
        b_[1:-1] |= np.linalg.norm(h[1:-1] - 0.5 * (h[:-2] + h[2:]), axis=-1) > 0.25 * s_[1:-1]
        b_[0] |= np.linalg.norm(h[0] - (2 * h[1] - h[2]), axis=-1) > 0.35 * s_[0]
        b_[-1] |= np.linalg.norm(h[-1] - (2 * h[-2] - h[-3]), axis=-1) > 0.35 * s_[-1]
    return bad.ravel()


def predict_from_neighbours(g: np.ndarray, good: np.ndarray, j: int, i: int) -> np.ndarray | None:
    """Where grid point (row j, col i) should be, from good neighbours on its row and column:
    midpoints of the two neighbours, or straight extrapolation from two on one side."""
    rows, cols = good.shape

    def ok(p: tuple[int, int]) -> bool:
        return 0 <= p[0] < rows and 0 <= p[1] < cols and bool(good[p])

    guesses = []
    for dj, di in ((0, 1), (1, 0)):
        a, b = (j - dj, i - di), (j + dj, i + di)
        if ok(a) and ok(b):
            guesses.append(0.5 * (g[a] + g[b]))
            continue
        for s in (-1, 1):
            p1, p2 = (j + s * dj, i + s * di), (j + 2 * s * dj, i + 2 * s * di)
            if ok(p1) and ok(p2):
                guesses.append(2 * g[p1] - g[p2])
    return np.mean(guesses, axis=0) if guesses else None


def orientation_sign(g: np.ndarray) -> float:
    """Sum over the grid of the cross product of the row and column steps (image y down):
    positive when the grid runs as the board frame does, seen from the front."""
    vx = g[:-1, 1:] - g[:-1, :-1]
    vy = g[1:, :-1] - g[:-1, :-1]
    return float(np.sum(vx[..., 0] * vy[..., 1] - vx[..., 1] * vy[..., 0]))


def chessboard_numbering(gray: np.ndarray, corners: np.ndarray, cols: int, rows: int) -> np.ndarray:
    """The renumbering ``p`` (``corners[p]``) that runs the grid as the board frame says.

    The grid is first made right-handed (board x along a row, y down a column, seen from
    the front), then turned 180° if needed so that the square diagonally outside corner 0
    is black (``docs/conventions.md``). That colour test is possible only when cols + rows
    is odd; otherwise the board looks the same turned 180°, and corner 0 is the end nearer
    the image's top-left, so that two cameras seeing the board alike number it alike.
    """
    g = corners.reshape(rows, cols, 2)
    idx = np.arange(rows * cols).reshape(rows, cols)
    if orientation_sign(g) < 0:
        g, idx = g[:, ::-1], idx[:, ::-1]
    if (cols + rows) % 2 == 0:
        if g[0, 0].sum() > g[-1, -1].sum():
            idx = idx[::-1, ::-1]
        return idx.ravel().copy()
    c0 = g[0, 0]
    ex, ey = g[0, 1] - c0, g[1, 0] - c0
    h, w = gray.shape
    outer = c0 - 0.5 * (ex + ey)  # the square diagonally outside corner 0: black
    if not (0 <= outer[0] <= w - 1 and 0 <= outer[1] <= h - 1):
        outer = c0 + 0.5 * (ex + ey)  # the square diagonally inside has the same colour
    other = c0 + 0.5 * (ex - ey)  # beside corner 0 along the first row, outside: white

    def mean_at(p: np.ndarray) -> float:
        x, y = round(float(np.clip(p[0], 0, w - 1))), round(float(np.clip(p[1], 0, h - 1)))
        return float(gray[max(0, y - 1) : y + 2, max(0, x - 1) : x + 2].mean())

    if mean_at(outer) > mean_at(other):
        idx = idx[::-1, ::-1]
    return idx.ravel().copy()


def corner_sharpness(gray: np.ndarray, board: Board, corners: np.ndarray) -> float | None:
    try:
        s = cv2.estimateChessboardSharpness(gray, board.pattern_size, corners.astype(np.float32).reshape(-1, 1, 2))
    except cv2.error:
        return None
    value = float(s[0][0])  # type: ignore[index]
    return value if np.isfinite(value) and value > 0 else None


def blur_figure(image: np.ndarray) -> float:
    """Variance of the Laplacian on a copy of at most 640 px: < ~15 means no sharp edges at all."""
    small = reduced_copy_of(image, 640).image
    return float(cv2.Laplacian(small, cv2.CV_64F).var())


def near_edge(points: np.ndarray, size: ImageSize, margin_px: float) -> bool:
    return bool(points[:, 0].min() < margin_px or points[:, 1].min() < margin_px
                or points[:, 0].max() > size.width - 1 - margin_px
                or points[:, 1].max() > size.height - 1 - margin_px)
