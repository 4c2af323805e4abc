"""Finding calibration targets in images, in bounded time, with a reason when not found.

Chessboards are looked for on reduced copies of the image, cheapest first:

1. OpenCV's classic ``findChessboardCorners`` on a *quick* copy (~320 px for images larger
   than twice the coarse side, else the 640 px coarse copy). It takes a few milliseconds
   when a board is there; when none is, its cost grows with the pixels and the clutter of
   the copy, which is why large images get the small copy. On a copy that is mostly pixel
   noise it is skipped: its thresholding turns noise into thousands of false quads.
2. ``findChessboardCornersSB`` on the coarse copy, asked for a *smaller* square grid with
   ``CALIB_CB_LARGER``: it finds the board, and also tells what grid is there when it is
   not the one asked for (counted squares, another board, a partial view). Its cost is
   bounded on images without a board.
3. Only when step 2 saw a chessboard grid: the classic detector on the coarse copy (large
   images) and at a second scale, and SB for the exact size.

Every corner is then refined at full resolution with ``cornerSubPix`` and a window that
follows the local square size, and checked: a refined corner should be point-symmetric
(an X-junction) and in line with its grid neighbours; one that is not is re-seeded from
its neighbours and refined again. One still out of line, or with no contrast around it
(covered), is dropped with a note. Corner 0 is put where the board frame says
(``docs/conventions.md``).

ChArUco markers are found on a reduced copy of large images (marker corners refined there
and at full resolution), and OpenCV's ``CharucoDetector`` interpolates and refines the
ChArUco corners at full resolution, with its window that stays clear of the markers. A
corner that is then not an X-junction is re-seeded from its neighbours, or dropped.
Circle grids are found on a reduced copy and their centres refined at full resolution.

Every image gets a :class:`Detection`: found, or not found with a :class:`DetectionStatus`
and a reason in plain words.
"""

from __future__ import annotations

import enum
import json
import logging
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from .board import Board, BoardKind
from .camera import ImageSize
from .sources import EXIF_ROTATION, read_image

log = logging.getLogger(__name__)

#: Bump when detection results would change, so caches made by older code are not reused.
DETECTOR_VERSION = 4


class DetectionStatus(enum.StrEnum):
    FOUND = "found"
    UNREADABLE = "unreadable"
    SIZE_MISMATCH = "size-mismatch"
    DUPLICATE = "duplicate"
    NO_BOARD = "no-board"
    PARTIAL = "partial"
    BLURRED = "blurred"
    WRONG_BOARD = "wrong-board"
    WRONG_LAYOUT = "wrong-layout"
    TOO_FEW_POINTS = "too-few-points"


@dataclass(frozen=True)
class DetectOptions:
    """Knobs of the detectors.

    Attributes
    ----------
    coarse_side_px : int
        Long side of the reduced copy the board is looked for on. Boards whose squares are
        smaller than about 8 px on that copy are not found, which is what bounds the time
        on an image without a board.
    quick_side_px : int
        Long side of the copy the classic chessboard detector looks at first on images
        larger than twice ``coarse_side_px`` (boards with squares of 8 px or more there are
        found in a few milliseconds; the others are left to the coarse copy).
    marker_side_px : int
        Images whose long side is more than twice this are reduced to about this size
        (an integer factor) to find ChArUco markers.
    window_fraction : float
        ``cornerSubPix`` half-window as a fraction of the local square side (chessboards).
    max_half_window_px : int
    blur_limit_px : float
        Edge width (10–90 % rise, ``estimateChessboardSharpness``) above which a view is
        called blurred.
    diagnose : bool
        When no board is found, say why: another grid, a partial board, a ChArUco layout
        (costs time only on failures).
    min_charuco_corners : int
    """

    coarse_side_px: int = 640
    quick_side_px: int = 320
    marker_side_px: int = 960
    window_fraction: float = 0.3
    max_half_window_px: int = 30
    blur_limit_px: float = 4.0
    diagnose: bool = True
    min_charuco_corners: int = 6

    def key(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)


@dataclass(frozen=True)
class Detection:
    """The outcome of looking for a board in one image.

    Attributes
    ----------
    name : str
        The image (file path as given).
    status : DetectionStatus
    reason : str or None
        In plain words, why the board was not found (None when found); may hold a note.
    image_size : ImageSize or None
    corners_px : (N, 2) ndarray
        Detected board points (empty when not found), pixels.
    ids : (N,) ndarray of int
        Index of each point in ``board.points_board``.
    detector : str or None
        ``"classic"``, ``"sb"``, ``"charuco"`` or ``"circles"``.
    sharpness_px : float or None
        Edge width of the board's edges, pixels (sharp ≈ 1.5–3).
    exif_orientation : int or None
        The EXIF rotation the file asks for, which is not applied.
    sha1 : str or None
    elapsed_s : float
        Detection time (without reading the file).
    """

    name: str
    status: DetectionStatus
    reason: str | None = None
    image_size: ImageSize | None = None
    corners_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)), repr=False)
    ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int), repr=False)
    detector: str | None = None
    sharpness_px: float | None = None
    exif_orientation: int | None = None
    sha1: str | None = None
    elapsed_s: float = 0.0

    @property
    def found(self) -> bool:
        return self.status is DetectionStatus.FOUND

    def to_dict(self) -> dict:
        return {
            "name": self.name, "status": self.status.value, "reason": self.reason,
            "image_size": list(self.image_size.cv) if self.image_size else None,
            "corners_px": np.round(self.corners_px, 5).tolist(), "ids": self.ids.tolist(),
            "detector": self.detector, "sharpness_px": self.sharpness_px,
            "exif_orientation": self.exif_orientation, "sha1": self.sha1, "elapsed_s": self.elapsed_s,
        }

    @classmethod
    def from_dict(cls, d: dict) -> Detection:
        return cls(
            d["name"], DetectionStatus(d["status"]), d.get("reason"),
            ImageSize(*d["image_size"]) if d.get("image_size") else None,
            np.asarray(d.get("corners_px") or np.zeros((0, 2)), dtype=np.float64).reshape(-1, 2),
            np.asarray(d.get("ids") or [], dtype=int), d.get("detector"), d.get("sharpness_px"),
            d.get("exif_orientation"), d.get("sha1"), float(d.get("elapsed_s", 0.0)),
        )

    def replace(self, **changes) -> Detection:
        from dataclasses import replace

        return replace(self, **changes)


# --- helpers ------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Copy:
    """A reduced copy of the image and how its pixels map back to full resolution."""

    image: np.ndarray
    scale: np.ndarray  # (2,) copy pixels per full-resolution pixel, x and y

    def to_full(self, points: np.ndarray) -> np.ndarray:
        """Points on the copy at full resolution (pixel-centre convention)."""
        return (np.asarray(points, dtype=np.float64) + 0.5) / self.scale - 0.5

    @property
    def reduced(self) -> bool:
        return bool(self.scale[0] < 1.0)


def _reduced(gray: np.ndarray, side_px: int, *, whole_factor: bool = True) -> _Copy:
    """A copy whose long side is about ``side_px`` (the image itself when it is not larger).

    From twice the size on, the reduction is by a whole factor (the image cropped by less
    than the factor at the right and bottom), which OpenCV's area averaging does several
    times faster than a fractional one (and factors of two faster still).
    """
    long_side = max(gray.shape)
    ratio = long_side / side_px
    if ratio <= 1.0:
        return _Copy(gray, np.ones(2))
    if ratio >= 2.0 and whole_factor:
        f = round(ratio)
        h, w = gray.shape[0] // f * f, gray.shape[1] // f * f
        small, left = gray[:h, :w], f
        while left % 2 == 0:  # halving has its own fast path: two halvings cost a tenth of one quartering
            small = cv2.resize(small, (small.shape[1] // 2, small.shape[0] // 2), interpolation=cv2.INTER_AREA)
            left //= 2
        if left > 1:
            small = cv2.resize(small, (small.shape[1] // left, small.shape[0] // left), interpolation=cv2.INTER_AREA)
        return _Copy(small, np.full(2, 1.0 / f))
    dsize = (max(1, round(gray.shape[1] / ratio)), max(1, round(gray.shape[0] / ratio)))
    small = cv2.resize(gray, dsize, interpolation=cv2.INTER_AREA)
    return _Copy(small, np.array([dsize[0] / gray.shape[1], dsize[1] / gray.shape[0]]))


def _reduced_copy(copy: _Copy, side_px: int) -> _Copy:
    """A reduced copy of a copy (the scales compose)."""
    sub = _reduced(copy.image, side_px)
    return _Copy(sub.image, sub.scale * copy.scale)


def _noise_dominated(image: np.ndarray) -> bool:
    """True when neighbouring pixels are nearly uncorrelated: the copy is mostly pixel noise.

    For white noise the variance of the difference of neighbours is twice the variance;
    any picture with structure (a board included, even under heavy noise) is far below.
    """
    img = image.astype(np.float32)
    var = float(img.var())
    if var <= 1e-6:
        return False
    return float(np.diff(img, axis=1).var()) > 1.0 * var  # ratio > 0.5 of the white-noise value


def _grid_spacing(corners: np.ndarray, cols: int, rows: int) -> np.ndarray:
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


_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-3)


def _subpix(gray: np.ndarray, corners: np.ndarray, half_px: np.ndarray) -> np.ndarray:
    """cornerSubPix with a per-corner half-window (pixels), grouped by window size."""
    out = corners.astype(np.float32).copy()
    h, w_img = gray.shape[:2]
    out[:, 0] = np.clip(out[:, 0], 0, w_img - 1)  # cornerSubPix refuses a start outside the image
    out[:, 1] = np.clip(out[:, 1], 0, h - 1)
    for w in np.unique(half_px):
        sel = np.nonzero(half_px == w)[0]
        pts = out[sel].reshape(-1, 1, 2)
        cv2.cornerSubPix(gray, pts, (int(w), int(w)), (-1, -1), _SUBPIX_CRITERIA)
        out[sel] = pts.reshape(-1, 2)
    return out.astype(np.float64)


def _half_windows(spacing: np.ndarray, fraction: float, options: DetectOptions) -> np.ndarray:
    return np.clip(np.round(fraction * spacing), 2, options.max_half_window_px).astype(int)


def _corner_profile(gray: np.ndarray, corners: np.ndarray, radius_px: np.ndarray):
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


def _x_junction(gray: np.ndarray, corners: np.ndarray, radius_px: np.ndarray) -> np.ndarray:
    """Whether each point is the centre of an X-junction, (N,) bool (see _corner_profile)."""
    if len(corners) == 0:
        return np.zeros(0, dtype=bool)
    contrast, asym, sectors = _corner_profile(gray, corners, radius_px)
    return (contrast >= 6.0) & (asym < 0.25) & (sectors == 4)


def _grid_outliers(corners: np.ndarray, cols: int, rows: int, spacing: np.ndarray) -> np.ndarray:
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


def _predict_from_neighbours(g: np.ndarray, good: np.ndarray, j: int, i: int) -> np.ndarray | None:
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


def _orientation_sign(g: np.ndarray) -> float:
    """Sum over the grid of the cross product of the row and column steps (image y down):
    positive when the grid runs as the board frame does, seen from the front."""
    vx = g[:-1, 1:] - g[:-1, :-1]
    vy = g[1:, :-1] - g[:-1, :-1]
    return float(np.sum(vx[..., 0] * vy[..., 1] - vx[..., 1] * vy[..., 0]))


def _chessboard_numbering(gray: np.ndarray, corners: np.ndarray, cols: int, rows: int) -> np.ndarray:
    """The renumbering ``p`` (``corners[p]``) that runs the grid as the board frame says.

    The grid is first made right-handed (board x along a row, y down a column, seen from
    the front), then turned 180° if needed so that the square diagonally outside corner 0
    is black (``docs/conventions.md``). That colour test is possible only when cols + rows
    is odd; otherwise the board looks the same turned 180°, and corner 0 is the end nearer
    the image's top-left, so that two cameras seeing the board alike number it alike.
    """
    g = corners.reshape(rows, cols, 2)
    idx = np.arange(rows * cols).reshape(rows, cols)
    if _orientation_sign(g) < 0:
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


def _sharpness(gray: np.ndarray, board: Board, corners: np.ndarray) -> float | None:
    try:
        s = cv2.estimateChessboardSharpness(gray, board.pattern_size, corners.astype(np.float32).reshape(-1, 1, 2))
    except cv2.error:
        return None
    value = float(s[0][0])
    return value if np.isfinite(value) and value > 0 else None


def _blur_figure(image: np.ndarray) -> float:
    """Variance of the Laplacian on a copy of at most 640 px: < ~15 means no sharp edges at all."""
    small = _reduced(image, 640).image
    return float(cv2.Laplacian(small, cv2.CV_64F).var())


def _near_edge(points: np.ndarray, size: ImageSize, margin_px: float) -> bool:
    return bool(points[:, 0].min() < margin_px or points[:, 1].min() < margin_px
                or points[:, 0].max() > size.width - 1 - margin_px
                or points[:, 1].max() > size.height - 1 - margin_px)


# --- chessboard ---------------------------------------------------------------------------

_CLASSIC_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK


def _classic(copy: _Copy, cols: int, rows: int) -> np.ndarray | None:
    """The classic detector on a copy; (cols*rows, 2) full-resolution corners or None."""
    ok, c = cv2.findChessboardCorners(copy.image, (cols, rows), _CLASSIC_FLAGS)
    return copy.to_full(c.reshape(-1, 2)) if ok else None


def _sb(copy: _Copy, cols: int, rows: int, *, larger: bool) -> tuple[np.ndarray, int, int] | None:
    """The SB detector on a copy: (full-resolution corners, grid cols, grid rows) or None.

    With ``larger`` the grid found may be bigger than asked; the corners run row by row
    over the grid found, which may be the board's transpose.
    """
    flags = cv2.CALIB_CB_NORMALIZE_IMAGE | (cv2.CALIB_CB_LARGER if larger else 0)
    ok, c, meta = cv2.findChessboardCornersSBWithMeta(copy.image, (cols, rows), flags)
    if not ok:
        return None
    n_rows, n_cols = meta.shape[:2]
    return copy.to_full(c.reshape(-1, 2)), int(n_cols), int(n_rows)


def _as_board_grid(found: tuple[np.ndarray, int, int], cols: int, rows: int) -> np.ndarray | None:
    """SB's grid as the board's cols x rows corners (transposed if need be), or None."""
    pts, gc, gr = found
    if (gc, gr) == (cols, rows):
        return pts
    if (gr, gc) == (cols, rows):
        return pts.reshape(gr, gc, 2).transpose(1, 0, 2).reshape(-1, 2)
    return None


def _detect_chessboard(gray: np.ndarray, board: Board, options: DetectOptions) -> Detection:
    """The cascade of the module docstring: cheapest detector and copy first."""
    cols, rows = board.pattern_size
    coarse = _reduced(gray, options.coarse_side_px)
    large = max(gray.shape) > 2 * options.coarse_side_px
    quick = _reduced_copy(coarse, options.quick_side_px) if large else coarse

    def attempt(copy: _Copy, detector: str, corners: np.ndarray | None):
        return None if corners is None else (corners, detector, copy)

    # the classic detector's thresholding makes thousands of false quads out of pixel noise
    hit = None if _noise_dominated(quick.image) else attempt(quick, "classic", _classic(quick, cols, rows))
    grid = None
    if hit is None:
        # SB asked for a square grid a corner smaller than the board's short side, allowed
        # larger: finds the board, or tells what is there. (Asked for a non-square grid, SB
        # fails when it happens to lay out the grid it finds the other way round.)
        m = max(3, min(cols, rows) - 1)
        grid = _sb(coarse, m, m, larger=True)
        if grid is not None:
            hit = attempt(coarse, "sb", _as_board_grid(grid, cols, rows))
    if hit is None and grid is not None:
        # a chessboard is there but was not found whole: the more expensive tries
        tries = [coarse] if quick is not coarse else []
        tries.append(_reduced(gray, round(0.75 * max(coarse.image.shape)), whole_factor=False))
        for copy in tries:
            hit = attempt(copy, "classic", _classic(copy, cols, rows))
            if hit is not None:
                break
        if hit is None:
            found = _sb(coarse, cols, rows, larger=False)
            hit = attempt(coarse, "sb", None if found is None else found[0])
    if hit is None:
        return _diagnose_chessboard(gray, coarse, grid, board, options)
    corners, detector, copy = hit
    return _refine_chessboard(gray, corners, detector, bool(copy.scale.min() < 0.75), board, options)


def _refine_chessboard(gray: np.ndarray, corners: np.ndarray, detector: str, reduced: bool, board: Board,
                       options: DetectOptions) -> Detection:
    """Full-resolution refinement of coarse corners, checks, re-seeding, numbering."""
    cols, rows = board.pattern_size
    size = ImageSize.of(gray)
    spacing = _grid_spacing(corners, cols, rows)
    if reduced:  # a first pass with a wide window pulls coarse corners into the basin of the corner
        corners = _subpix(gray, corners, _half_windows(spacing, 0.4, options))
        spacing = _grid_spacing(corners, cols, rows)
    half = _half_windows(spacing, options.window_fraction, options)
    corners = _subpix(gray, corners, half)
    spacing = _grid_spacing(corners, cols, rows)

    # A corner that is not an X-junction (a point on an edge or inside a square: the coarse
    # corner was too far off for the window) is re-seeded from its neighbours and refined
    # again; then so is a corner out of line with its neighbours. The X-junction test alone
    # drops nothing: on blurred or bent boards a correct corner can look lopsided.
    for stage in ("x-junction", "in line"):
        if stage == "x-junction":
            suspect = ~_x_junction(gray, corners, np.clip(0.3 * spacing, 2.0, 15.0))
        else:
            suspect = _grid_outliers(corners, cols, rows, spacing)
        if not np.any(suspect):
            continue
        g = corners.reshape(rows, cols, 2).copy()
        good = ~suspect.reshape(rows, cols)
        for k in np.nonzero(suspect)[0]:
            j, i = divmod(int(k), cols)
            guess = _predict_from_neighbours(g, good, j, i)
            if guess is not None:
                g[j, i] = guess
        corners = g.reshape(-1, 2)
        corners[suspect] = _subpix(gray, corners[suspect], _half_windows(spacing[suspect], 0.4, options))
        corners[suspect] = _subpix(gray, corners[suspect], half[suspect])
        spacing = _grid_spacing(corners, cols, rows)
    # dropped: corners still out of line, and corners with nothing of a corner around them
    # (a quarter of the board's typical contrast: covered, or lost in glare)
    contrast = _corner_profile(gray, corners, np.clip(0.3 * spacing, 2.0, 15.0))[0]
    bad = _grid_outliers(corners, cols, rows, spacing) | (contrast < 0.25 * np.median(contrast))
    ids = np.arange(board.n_points)
    perm = _chessboard_numbering(gray, corners, cols, rows)  # the flags follow the corners
    corners, keep = corners[perm], ~bad[perm]
    sharp = _sharpness(gray, board, corners)
    if np.all(keep):
        return Detection("", DetectionStatus.FOUND, None, size, corners, ids, detector, sharp)
    note = (f"{int((~keep).sum())} corner(s) were dropped: out of line with their neighbours after refinement, "
            "or without contrast (covered or in glare)")
    return Detection("", DetectionStatus.FOUND, note, size, corners[keep], ids[keep], detector, sharp)


def _board_continues(gray: np.ndarray, pts: np.ndarray, gc: int, gr: int) -> bool:
    """Whether the chessboard goes on beyond a grid of corners found: half or more of the
    points one step outside one of its four sides are X-junctions too."""
    g = pts.reshape(gr, gc, 2)
    outside = [2 * g[0] - g[1], 2 * g[-1] - g[-2], 2 * g[:, 0] - g[:, 1], 2 * g[:, -1] - g[:, -2]]
    spacing = float(np.median(_grid_spacing(pts, gc, gr)))
    h, w = gray.shape
    for side in outside:
        inside = (side[:, 0] >= 0) & (side[:, 0] <= w - 1) & (side[:, 1] >= 0) & (side[:, 1] <= h - 1)
        if not inside.any():
            continue
        if _x_junction(gray, side[inside], np.full(int(inside.sum()), max(2.0, 0.3 * spacing))).mean() >= 0.5:
            return True
    return False


def _diagnose_chessboard(gray: np.ndarray, coarse: _Copy, grid, board: Board, options: DetectOptions) -> Detection:
    """Why no board was found, from the grid SB found instead (if any) and the image's edges.

    A grid one corner smaller each way, standing free: squares were counted. A grid that
    is the whole of another board (nothing of a chessboard beyond it): another size. A
    smaller part at the image edge, or of a board going on beyond it: a partial view.
    """
    size = ImageSize.of(gray)
    cols, rows = board.pattern_size
    if options.diagnose and grid is not None:
        pts, gc, gr = grid
        c, r = (gc, gr) if (gc >= gr) == (cols >= rows) else (gr, gc)  # in the board's orientation
        spacing = float(np.median(_grid_spacing(pts, gc, gr)))
        at_edge = _near_edge(pts, size, 1.5 * spacing)
        whole = not at_edge and not _board_continues(gray, pts, gc, gr)
        if (c, r) == (cols - 1, rows - 1) and whole:
            hint = (f"--board counts inner corners (where four squares meet), so a board of {cols}x{rows} "
                    f"squares is chessboard:{cols - 1}x{rows - 1}:...; did you count squares?")
            return Detection("", DetectionStatus.WRONG_BOARD,
                             f"no {cols}x{rows} board, but a {c}x{r} one was found: {hint}", size)
        if c <= cols and r <= rows and not whole:
            where = ("at the image edge: keep the whole board inside the frame" if at_edge else
                     "and the board goes on beyond it: the rest is hidden, in shadow or too blurred")
            return Detection("", DetectionStatus.PARTIAL,
                             f"board partly out of view: only {c}x{r} of its {cols}x{rows} corners were found, "
                             f"{where}", size)
        return Detection("", DetectionStatus.WRONG_BOARD,
                         f"no {cols}x{rows} board, but a whole {c}x{r} one was found: use --board "
                         f"chessboard:{c}x{r}:... (--board counts inner corners, where four squares meet: "
                         f"a board of {c + 1}x{r + 1} squares is chessboard:{c}x{r})", size)
    lap = _blur_figure(coarse.image)
    if lap < 15.0:
        return Detection("", DetectionStatus.BLURRED,
                         f"no board found and the image has almost no sharp edges (Laplacian variance {lap:.1f}): "
                         "too blurred or out of focus", size)
    return Detection("", DetectionStatus.NO_BOARD, f"no {cols}x{rows} chessboard found in the image", size)


# --- ChArUco ------------------------------------------------------------------------------

def _marker_params(reduced: bool):
    params = cv2.aruco.DetectorParameters()
    if reduced:
        # markers on a reduced copy are small: two threshold windows instead of three, and
        # the marker corners refined there before they are scaled up
        params.adaptiveThreshWinSizeMin = 5
        params.adaptiveThreshWinSizeMax = 15
        params.adaptiveThreshWinSizeStep = 10
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    return params


_SMALL_MARKER_PX = 20  # median marker side on the reduced copy below which it is looked for again


def _find_markers(gray: np.ndarray, board: Board, options: DetectOptions):
    """ArUco markers of the board's dictionary: (list of (1, 4, 2) full-res corners, (M, 1) ids).

    Large images are searched on a reduced copy. When the markers found there are small
    (some of the same size are then likely missed), the full image is searched instead;
    when none are found there, none are looked for at full resolution: markers smaller
    than about 10 px on the copy are not found, which bounds the time on other images.
    """
    big = max(gray.shape) > 2 * options.marker_side_px
    copy = _reduced(gray, options.marker_side_px) if big else _Copy(gray, np.ones(2))
    aruco = cv2.aruco.ArucoDetector(board.cv_dictionary(), _marker_params(copy.reduced))
    m_corners, m_ids, _ = aruco.detectMarkers(copy.image)
    if m_ids is None or len(m_ids) == 0:
        return [], None
    if copy.reduced:
        sides = [np.linalg.norm(np.diff(c.reshape(4, 2), axis=0, append=c.reshape(4, 2)[:1]), axis=1).mean()
                 for c in m_corners]
        if float(np.median(sides)) < _SMALL_MARKER_PX:
            copy = _Copy(gray, np.ones(2))
            aruco = cv2.aruco.ArucoDetector(board.cv_dictionary(), _marker_params(False))
            m_corners, m_ids, _ = aruco.detectMarkers(gray)
            if m_ids is None or len(m_ids) == 0:
                return [], None
    m_corners = [copy.to_full(c.reshape(-1, 2)).astype(np.float32).reshape(1, 4, 2) for c in m_corners]
    if copy.reduced:
        crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
        for c in m_corners:
            side = float(np.linalg.norm(c[0, 0] - c[0, 1]))
            w = int(np.clip(0.05 * side, 2, 15))
            cv2.cornerSubPix(gray, c.reshape(-1, 1, 2), (w, w), (-1, -1), crit)
    return m_corners, m_ids


def _charuco_corners(gray: np.ndarray, board: Board, legacy: bool, m_corners, m_ids):
    """ChArUco corners interpolated from the markers and refined by OpenCV at full resolution."""
    # OpenCV's default: a corner needs both of its neighbouring markers (with one, a marker
    # read with a wrong id or corner puts corners far off)
    cparams = cv2.aruco.CharucoParameters()
    cparams.minMarkers = 2
    detector = cv2.aruco.CharucoDetector(board.cv_charuco(legacy=legacy), cparams, cv2.aruco.DetectorParameters())
    ch_corners, ch_ids, _, _ = detector.detectBoard(gray, markerCorners=m_corners, markerIds=m_ids)
    if ch_ids is None or len(ch_ids) == 0:
        return np.zeros((0, 2)), np.zeros(0, dtype=int)
    return ch_corners.reshape(-1, 2).astype(np.float64), ch_ids.reshape(-1).astype(int)


def _charuco_spacing(board: Board, ids: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Local square side in pixels at each ChArUco corner, from a homography of all of them."""
    pts = board.points_board[ids, :2]
    H = cv2.findHomography(pts, corners, 0)[0] if len(ids) >= 4 else None
    if H is None:
        d = np.linalg.norm(corners[:, None] - corners[None], axis=2)
        np.fill_diagonal(d, np.inf)
        return np.full(len(ids), float(np.min(d)) if len(ids) > 1 else 10.0)
    step = np.array([[board.pitch_m, 0.0]])
    near = cv2.perspectiveTransform((pts + step).reshape(-1, 1, 2), H).reshape(-1, 2)
    return np.linalg.norm(near - corners, axis=1)


def _check_charuco(gray: np.ndarray, board: Board, ids: np.ndarray, corners: np.ndarray):
    """Fix or drop ChArUco corners that are not X-junctions.

    A marker read a little off on a reduced copy can put the interpolated start too far
    for OpenCV's refinement window, which then stops on an edge. The test circle stays
    inside the white margin between a corner and its markers. A suspicious corner is
    predicted from a homography of good corners around it (up to two squares away, else
    the whole board; not all on one line) and refined from there with a window inside
    that margin. The result replaces OpenCV's corner when it is an X-junction clearly
    nearer the prediction (a lopsided but correct corner moves by a pixel or two with the
    window, and stays as OpenCV put it); OpenCV's corner is dropped when it is more than a
    quarter square off the prediction and the refinement found no X-junction either.
    Returns the corners, ids and the number dropped.
    """
    spacing = _charuco_spacing(board, ids, corners)
    margin = spacing * (board.pitch_m - board.marker_m) / (2 * board.pitch_m)
    radius = np.clip(0.7 * margin, 2.0, 15.0)
    ok = _x_junction(gray, corners, radius)
    if np.all(ok):
        return corners, ids, 0
    cvb = board.cv_charuco()
    out = corners.copy()
    keep = np.ones(len(ids), dtype=bool)
    pts = board.points_board[ids, :2]
    for k in np.nonzero(~ok)[0]:
        guess = None
        for near in (ok & (np.abs(pts - pts[k]).max(axis=1) <= 2.01 * board.pitch_m), ok):
            if near.sum() >= 4 and not cvb.checkCharucoCornersCollinear(ids[near].reshape(-1, 1).astype(np.int32)):
                H = cv2.findHomography(pts[near], corners[near], 0)[0]
                if H is not None:
                    guess = cv2.perspectiveTransform(pts[k].reshape(1, 1, 2), H).reshape(2)
                    break
        d_old = np.inf if guess is None else float(np.linalg.norm(corners[k] - guess))
        if d_old > 0.5 * spacing[k]:
            continue  # no prediction to trust: OpenCV's corner stays
        w = int(np.clip(round(0.8 * margin[k]), 2, 30))
        refined = _subpix(gray, guess.reshape(1, 2), np.array([w]))
        good = bool(_x_junction(gray, refined, radius[k : k + 1])[0])
        d_new = float(np.linalg.norm(refined[0] - guess))
        if good and d_old > d_new + max(1.0, 0.02 * spacing[k]):
            out[k] = refined[0]
        elif not good and d_old > 0.25 * spacing[k]:
            keep[k] = False
    return out[keep], ids[keep], int((~keep).sum())


def _detect_charuco(gray: np.ndarray, board: Board, options: DetectOptions) -> Detection:
    size = ImageSize.of(gray)
    m_corners, m_ids = _find_markers(gray, board, options)
    n_markers = 0 if m_ids is None else len(m_ids)
    if n_markers == 0:
        return Detection("", DetectionStatus.NO_BOARD, f"no {board.dictionary} markers found in the image", size)
    corners, ids = _charuco_corners(gray, board, board.legacy, m_corners, m_ids)
    n_dropped = 0
    if len(ids):
        corners, ids, n_dropped = _check_charuco(gray, board, ids, corners)
    need = options.min_charuco_corners
    if len(ids) < need:
        if options.diagnose:
            _, other_ids = _charuco_corners(gray, board, not board.legacy, m_corners, m_ids)
            if len(other_ids) >= max(need, 2 * len(ids)):
                want = "legacy" if not board.legacy else "new (OpenCV ≥ 4.6)"
                fix = "add ':legacy' to the board spec" if not board.legacy else "remove ':legacy' from the board spec"
                return Detection("", DetectionStatus.WRONG_LAYOUT,
                                 f"{n_markers} markers found but {len(ids)} ChArUco corners with this layout; with "
                                 f"the {want} layout {len(other_ids)} corners are found: {fix}", size)
        return Detection("", DetectionStatus.TOO_FEW_POINTS,
                         f"{n_markers} markers but only {len(ids)} ChArUco corners found (need {need}); "
                         "the board is mostly hidden or too small", size)
    if board.cv_charuco().checkCharucoCornersCollinear(ids.reshape(-1, 1).astype(np.int32)):
        return Detection("", DetectionStatus.TOO_FEW_POINTS,
                         f"the {len(ids)} ChArUco corners found lie on one line of the board, from which no "
                         "pose can be computed; show more of the board", size)
    note = (f"{n_dropped} ChArUco corner(s) were not clean corners after refinement and were dropped"
            if n_dropped else None)
    return Detection("", DetectionStatus.FOUND, note, size, corners, ids, "charuco", None)


# --- circle grids -------------------------------------------------------------------------

def _circle_grid_order(pts: np.ndarray, board: Board) -> np.ndarray:
    """Renumber a circle grid so that it runs as the board frame does, seen from the front.

    findCirclesGrid can number a grid mirrored (e.g. an asymmetric grid with its rows
    reversed). Of the renumberings that reverse rows and/or columns, those that fit the
    board's layout as well as the best one are candidates; the right-handed one is kept
    (point 0 nearer the image's top-left when two are, as for a symmetric grid turned 180°).
    """
    cols, rows = board.pattern_size
    obj = board.points_board[:, :2]
    g = pts.reshape(rows, cols, 2)
    cands = []
    for flip_r in (False, True):
        for flip_c in (False, True):
            h = g[::-1] if flip_r else g
            h = h[:, ::-1] if flip_c else h
            cand = np.ascontiguousarray(h).reshape(-1, 2)
            H, _ = cv2.findHomography(obj, cand, 0)
            if H is None:
                continue
            proj = cv2.perspectiveTransform(obj.reshape(-1, 1, 2), H).reshape(-1, 2)
            rms = float(np.sqrt(np.mean(np.sum((proj - cand) ** 2, axis=1))))
            # orientation of the mapping at the board centre: sign of the Jacobian determinant
            c = obj.mean(axis=0)
            e = 1e-3 * board.pitch_m
            p0, px, py = (cv2.perspectiveTransform(np.array([[c, c + [e, 0], c + [0, e]]]), H)[0])
            (ax, ay), (bx, by) = px - p0, py - p0
            det = float(ax * by - ay * bx)
            cands.append((rms, det, cand))
    best = min(c[0] for c in cands)
    fits = [c for c in cands if c[0] <= 2.0 * best + 0.05]
    right = [c for c in fits if c[1] > 0] or fits
    return min(right, key=lambda c: float(c[2][0].sum()))[2]


def _detect_circles(gray: np.ndarray, board: Board, options: DetectOptions) -> Detection:
    size = ImageSize.of(gray)
    copy = _reduced(gray, max(options.coarse_side_px, 1280))
    small = copy.image
    flags = cv2.CALIB_CB_ASYMMETRIC_GRID if board.asymmetric else cv2.CALIB_CB_SYMMETRIC_GRID
    params = cv2.SimpleBlobDetector_Params()
    params.minArea = 9
    params.maxArea = float(small.shape[0] * small.shape[1]) / 50
    params.minDistBetweenBlobs = 3
    blob = cv2.SimpleBlobDetector_create(params)
    ok, centres = cv2.findCirclesGrid(small, board.pattern_size, flags=flags | cv2.CALIB_CB_CLUSTERING, blobDetector=blob)
    if not ok:
        ok, centres = cv2.findCirclesGrid(small, board.pattern_size, flags=flags, blobDetector=blob)
    if not ok:
        return Detection("", DetectionStatus.NO_BOARD, f"no {board.cols}x{board.rows} circle grid found", size)
    pts = copy.to_full(centres.reshape(-1, 2).astype(np.float64))
    if copy.reduced:
        pts = _refine_circles(gray, pts, board)
    pts = _circle_grid_order(pts, board)
    return Detection("", DetectionStatus.FOUND, None, size, pts, np.arange(board.n_points), "circles", None)


def _refine_circles(gray: np.ndarray, pts: np.ndarray, board: Board) -> np.ndarray:
    """Dark-blob centroid around each coarse centre at full resolution."""
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    np.fill_diagonal(d, np.inf)
    nearest = d.min(axis=1)
    out = pts.copy()
    ratio = board.circle_diameter_m / board.min_spacing_m
    for k, (x, y) in enumerate(pts):
        r = int(max(3, 0.5 * (ratio + 1) * 0.5 * nearest[k]))
        x0, y0 = round(float(x)) - r, round(float(y)) - r
        patch = gray[max(0, y0) : y0 + 2 * r + 1, max(0, x0) : x0 + 2 * r + 1].astype(np.float64)
        if patch.size == 0:
            continue
        thr = 0.5 * (patch.max() + patch.min())
        wgt = np.clip(thr - patch, 0, None)
        if wgt.sum() <= 0:
            continue
        yy, xx = np.mgrid[0 : patch.shape[0], 0 : patch.shape[1]]
        out[k] = (max(0, x0) + (wgt * xx).sum() / wgt.sum(), max(0, y0) + (wgt * yy).sum() / wgt.sum())
    return out


# --- public API ---------------------------------------------------------------------------

def detect_board(image: np.ndarray, board: Board, *, options: DetectOptions = DetectOptions()) -> Detection:
    """Look for ``board`` in one image.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) uint8 ndarray
    board : Board
    options : DetectOptions

    Returns
    -------
    Detection
        Found, or not found with the reason. Never raises for an image without a board.
    """
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if gray.dtype != np.uint8:
        gray = cv2.convertScaleAbs(gray)
    t0 = time.perf_counter()
    if board.kind is BoardKind.CHESSBOARD:
        det = _detect_chessboard(gray, board, options)
    elif board.kind is BoardKind.CHARUCO:
        det = _detect_charuco(gray, board, options)
    else:
        det = _detect_circles(gray, board, options)
    return det.replace(elapsed_s=time.perf_counter() - t0)


def _detect_file(path: str, board: Board, options: DetectOptions) -> Detection:
    r = read_image(path)
    if r.image is None:
        return Detection(path, DetectionStatus.UNREADABLE, r.error, sha1=r.sha1)
    det = detect_board(r.image, board, options=options).replace(name=path, sha1=r.sha1)
    if r.exif_orientation:
        note = (f"the file's EXIF tag says '{EXIF_ROTATION.get(r.exif_orientation, r.exif_orientation)}'; "
                "it was NOT applied (pixels used as stored)")
        det = det.replace(exif_orientation=r.exif_orientation,
                          reason=note if det.reason is None else f"{det.reason}; {note}")
    return det


def _worker_init() -> None:
    cv2.setNumThreads(1)


class DetectionCache:
    """Detections stored as JSON lines next to the output, so an interrupted run resumes.

    Each line is written and flushed as soon as an image is done. A key holds the file's
    path, size and modification time, the board spec and the detector version and options.
    """

    def __init__(self, path: str | os.PathLike, board: Board, options: DetectOptions) -> None:
        self.path = Path(path)
        self._salt = f"{DETECTOR_VERSION}|{board.spec}|{options.key()}"
        self._entries: dict[str, Detection] = {}
        self._cut_short = False  # the file ends inside a line: the next write starts a new one
        if self.path.is_file():
            text = self.path.read_text(errors="replace")
            self._cut_short = bool(text) and not text.endswith("\n")
            for line in text.splitlines():
                try:
                    rec = json.loads(line)
                    self._entries[rec["key"]] = Detection.from_dict(rec["detection"])
                except (ValueError, KeyError, TypeError):
                    continue  # a line cut short by an interruption: that image is redone

    def key(self, path: str) -> str:
        try:
            st = os.stat(path)
            return f"{os.path.abspath(path)}|{st.st_size}|{st.st_mtime_ns}|{self._salt}"
        except OSError:
            return f"{os.path.abspath(path)}|missing|{self._salt}"

    def get(self, path: str) -> Detection | None:
        det = self._entries.get(self.key(path))
        return det.replace(name=path) if det is not None else None

    def put(self, path: str, det: Detection) -> None:
        k = self.key(path)
        self._entries[k] = det
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path, "a") as fh:
            fh.write(("\n" if self._cut_short else "") + json.dumps({"key": k, "detection": det.to_dict()}) + "\n")
            fh.flush()
        self._cut_short = False

    def __len__(self) -> int:
        return len(self._entries)


def detect_images(
    paths: Sequence[str | os.PathLike],
    board: Board,
    *,
    options: DetectOptions = DetectOptions(),
    cache: str | os.PathLike | None = None,
    workers: int | None = None,
    progress: Callable[[Detection], None] | None = None,
) -> list[Detection]:
    """Detect ``board`` in every image file, on all cores, with a resumable cache.

    After detection the set is checked as a whole: images whose size differs from the
    most common size, and byte-identical duplicates, are marked as not usable, with the
    reason.

    Parameters
    ----------
    paths : sequence of paths
    board : Board
    options : DetectOptions
    cache : path, optional
        JSON-lines cache file; results already there are reused.
    workers : int, optional
        Processes to use (default: all cores).
    progress : callable, optional
        Called with each Detection as it completes (the CLI's progress bar).

    Returns
    -------
    list of Detection
        One per input path, in input order.
    """
    names = [str(p) for p in paths]
    store = DetectionCache(cache, board, options) if cache is not None else None
    results: dict[int, Detection] = {}
    todo = []
    for i, p in enumerate(names):
        hit = store.get(p) if store is not None else None
        if hit is not None:
            results[i] = hit
            if progress:
                progress(hit)
        else:
            todo.append(i)
    n_workers = workers or os.cpu_count() or 1
    if todo and (n_workers <= 1 or len(todo) <= 2):
        for i in todo:
            det = _detect_file(names[i], board, options)
            results[i] = det
            if store is not None:
                store.put(names[i], det)
            if progress:
                progress(det)
    elif todo:
        # never fork a process that has run OpenCV's threads: the child can inherit a held lock
        import multiprocessing

        method = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
        with ProcessPoolExecutor(max_workers=min(n_workers, len(todo)), initializer=_worker_init,
                                 mp_context=multiprocessing.get_context(method)) as pool:
            futures = {pool.submit(_detect_file, names[i], board, options): i for i in todo}
            for fut in as_completed(futures):
                i = futures[fut]
                det = fut.result()
                results[i] = det
                if store is not None:
                    store.put(names[i], det)
                if progress:
                    progress(det)
    return check_set([results[i] for i in range(len(names))])


def check_set(detections: Sequence[Detection]) -> list[Detection]:
    """Mark images whose size differs from the most common one, and duplicate files."""
    sizes = [d.image_size for d in detections if d.image_size is not None]
    out = list(detections)
    if sizes:
        values, counts = np.unique(np.array([s.cv for s in sizes]), axis=0, return_counts=True)
        common = ImageSize(*values[int(np.argmax(counts))])
        for k, d in enumerate(out):
            if d.image_size is not None and d.image_size != common:
                rot = " (it looks rotated: check EXIF orientation)" if d.image_size.cv == common.cv[::-1] else ""
                out[k] = d.replace(status=DetectionStatus.SIZE_MISMATCH,
                                   reason=f"image is {d.image_size}, the rest of the set is {common}{rot}")
    seen: dict[str, str] = {}
    for k, d in enumerate(out):
        if d.sha1 is None:
            continue
        if d.sha1 in seen and d.status is not DetectionStatus.UNREADABLE:
            out[k] = d.replace(status=DetectionStatus.DUPLICATE, reason=f"same file content as {seen[d.sha1]}")
        else:
            seen.setdefault(d.sha1, d.name)
    return out
