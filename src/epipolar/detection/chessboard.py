"""Chessboard detection: OpenCV's classic and sector-based detectors on a reduced copy, refined at
full size, numbered from the board's own colouring, with a diagnosis when the board is not found.
"""

from __future__ import annotations

import cv2
import numpy as np

from epipolar.core.camera import ImageSize
from epipolar.detection.common import (
    ReducedCopy,
    blur_figure,
    chessboard_numbering,
    corner_profile,
    corner_sharpness,
    grid_outliers,
    grid_spacing,
    half_windows,
    near_edge,
    noise_dominated,
    predict_from_neighbours,
    reduced_again,
    reduced_copy_of,
    subpix,
    x_junction,
)
from epipolar.detection.types import Detection, DetectionStatus, DetectOptions
from epipolar.targets.board import Board

__all__ = ["detect_chessboard"]


_CLASSIC_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK


def _classic(copy: ReducedCopy, cols: int, rows: int) -> np.ndarray | None:
    """The classic detector on a copy; (cols*rows, 2) full-resolution corners or None."""
    ok, c = cv2.findChessboardCorners(copy.image, (cols, rows), _CLASSIC_FLAGS)  # type: ignore[call-overload]
    return copy.to_full(c.reshape(-1, 2)) if ok else None


def _sb(copy: ReducedCopy, cols: int, rows: int, *, larger: bool) -> tuple[np.ndarray, int, int] | None:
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


def detect_chessboard(gray: np.ndarray, board: Board, options: DetectOptions) -> Detection:
    """The cascade of the module docstring: cheapest detector and copy first."""
    cols, rows = board.pattern_size
    coarse = reduced_copy_of(gray, options.coarse_side_px)
    large = max(gray.shape) > 2 * options.coarse_side_px
    quick = reduced_again(coarse, options.quick_side_px) if large else coarse

    def attempt(copy: ReducedCopy, detector: str,
                corners: np.ndarray | None) -> tuple[np.ndarray, str, ReducedCopy] | None:
        return None if corners is None else (corners, detector, copy)

    # the classic detector's thresholding makes thousands of false quads out of pixel noise
    hit = None if noise_dominated(quick.image) else attempt(quick, "classic", _classic(quick, cols, rows))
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
        tries.append(reduced_copy_of(gray, round(0.75 * max(coarse.image.shape)), whole_factor=False))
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
    spacing = grid_spacing(corners, cols, rows)
    if reduced:  # a first pass with a wide window pulls coarse corners into the basin of the corner
        corners = subpix(gray, corners, half_windows(spacing, 0.4, options))
        spacing = grid_spacing(corners, cols, rows)
    half = half_windows(spacing, options.window_fraction, options)
    corners = subpix(gray, corners, half)
    spacing = grid_spacing(corners, cols, rows)

    # A corner that is not an X-junction (a point on an edge or inside a square: the coarse
    # corner was too far off for the window) is re-seeded from its neighbours and refined
    # again; then so is a corner out of line with its neighbours. The X-junction test alone
    # drops nothing: on blurred or bent boards a correct corner can look lopsided.
    for stage in ("x-junction", "in line"):
        if stage == "x-junction":
            suspect = ~x_junction(gray, corners, np.clip(0.3 * spacing, 2.0, 15.0))
        else:
            suspect = grid_outliers(corners, cols, rows, spacing)
        if not np.any(suspect):
            continue
        g = corners.reshape(rows, cols, 2).copy()
        good = ~suspect.reshape(rows, cols)
        for k in np.nonzero(suspect)[0]:
            j, i = divmod(int(k), cols)
            guess = predict_from_neighbours(g, good, j, i)
            if guess is not None:
                g[j, i] = guess
        corners = g.reshape(-1, 2)
        corners[suspect] = subpix(gray, corners[suspect], half_windows(spacing[suspect], 0.4, options))
        corners[suspect] = subpix(gray, corners[suspect], half[suspect])
        spacing = grid_spacing(corners, cols, rows)
    # dropped: corners still out of line, and corners with nothing of a corner around them
    # (a quarter of the board's typical contrast: covered, or lost in glare)
    contrast = corner_profile(gray, corners, np.clip(0.3 * spacing, 2.0, 15.0))[0]
    bad = grid_outliers(corners, cols, rows, spacing) | (contrast < 0.25 * np.median(contrast))
    ids = np.arange(board.n_points)
    perm = chessboard_numbering(gray, corners, cols, rows)  # the flags follow the corners
    corners, keep = corners[perm], ~bad[perm]
    sharp = corner_sharpness(gray, board, corners)
    larger = _board_continues(gray, corners, cols, rows)
    notes = []
    if larger:
        notes.append(f"a larger chessboard is visible: the board goes on beyond the {cols}x{rows} corners found, so "
                     f"they are only part of it; check --board (it counts inner corners, where four squares meet)")
    if not np.all(keep):
        notes.append(f"{int((~keep).sum())} corner(s) were dropped: out of line with their neighbours after "
                     "refinement, or without contrast (covered or in glare)")
    return Detection(name="", status=DetectionStatus.FOUND, reason="; ".join(notes) or None, image_size=size,
                     corners_px=corners[keep], ids=ids[keep], detector=detector, sharpness_px=sharp,
                     board_continues=larger)


def _board_continues(gray: np.ndarray, pts: np.ndarray, gc: int, gr: int) -> bool:
    """Whether the chessboard goes on beyond a grid of corners found: half or more of the
    points one step outside one of its four sides are corners like the board's own.

    Each point is extrapolated one step straight out (which follows lens distortion better
    than a homography), refined with ``cornerSubPix`` and kept when it stayed within a
    quarter of a square and is an X-junction as sharp as the grid's own corners: four
    sectors, at least half their median contrast, and an asymmetry below 0.12 or 2.5 times
    theirs. The looser test of :func:`x_junction` alone is fooled by the edge of a board
    whose outer squares are cut narrow against a dark background (the OpenCV sample: 0.17 to
    0.25 there, against 0.02 to 0.06 at real corners one step beyond a sub-grid). On the real
    chessboard sets this flags 73 of the 75 detections of a sub-grid (8x6 and 9x5 of the 9x6
    boards, 7x6 and 8x5 of the 8x6, 7x9 and 6x10 of the 7x10) and none of the 116
    detections of the whole boards (at most 0.14 of a side's points pass there).
    """
    g = pts.reshape(gr, gc, 2)
    spacing = float(np.median(grid_spacing(pts, gc, gr)))
    radius = max(2.0, 0.2 * spacing)
    contrast, asymmetry, _ = corner_profile(gray, pts, np.full(len(pts), radius))
    min_contrast = 0.5 * float(np.median(contrast))
    max_asymmetry = max(0.12, 2.5 * float(np.median(asymmetry)))
    h, w = gray.shape
    for side in (2 * g[0] - g[1], 2 * g[-1] - g[-2], 2 * g[:, 0] - g[:, 1], 2 * g[:, -1] - g[:, -2]):
        inside = ((side[:, 0] >= radius) & (side[:, 0] <= w - 1 - radius) & (side[:, 1] >= radius)
                  & (side[:, 1] <= h - 1 - radius))
        if inside.sum() < 2:
            continue
        guess = side[inside]
        found = subpix(gray, guess, np.full(len(guess), max(2, round(radius))))
        c, a, sectors = corner_profile(gray, found, np.full(len(found), radius))
        corner = ((np.linalg.norm(found - guess, axis=1) <= 0.25 * spacing) & (sectors == 4)
                  & (c >= min_contrast) & (a < max_asymmetry))
        if corner.mean() >= 0.5:
            return True
    return False


def _diagnose_chessboard(gray: np.ndarray, coarse: ReducedCopy, grid: tuple[np.ndarray, int, int] | None, board: Board,
                         options: DetectOptions) -> Detection:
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
        spacing = float(np.median(grid_spacing(pts, gc, gr)))
        at_edge = near_edge(pts, size, 1.5 * spacing)
        whole = not at_edge and not _board_continues(gray, pts, gc, gr)
        if (c, r) == (cols - 1, rows - 1) and whole:
            hint = (f"--board counts inner corners (where four squares meet), so a board of {cols}x{rows} "
                    f"squares is chessboard:{cols - 1}x{rows - 1}:...; did you count squares?")
            return Detection(name="", status=DetectionStatus.WRONG_BOARD,
                             reason=f"no {cols}x{rows} board, but a {c}x{r} one was found: {hint}", image_size=size)
        if c <= cols and r <= rows and not whole:
            where = ("at the image edge: keep the whole board inside the frame" if at_edge else
                     "and the board goes on beyond it: the rest is hidden, in shadow or too blurred")
            return Detection(name="", status=DetectionStatus.PARTIAL,
                             reason=f"board partly out of view: only {c}x{r} of its {cols}x{rows} corners were found, "
                             f"{where}", image_size=size)
        return Detection(name="", status=DetectionStatus.WRONG_BOARD,
                         reason=f"no {cols}x{rows} board, but a whole {c}x{r} one was found: use --board "
                         f"chessboard:{c}x{r}:... (--board counts inner corners, where four squares meet: "
                         f"a board of {c + 1}x{r + 1} squares is chessboard:{c}x{r})", image_size=size)
    lap = blur_figure(coarse.image)
    if lap < 15.0:
        return Detection(name="", status=DetectionStatus.BLURRED,
                         reason=f"no board found and the image has almost no sharp edges (Laplacian variance {lap:.1f}): "
                         "too blurred or out of focus", image_size=size)
    return Detection(name="", status=DetectionStatus.NO_BOARD, reason=f"no {cols}x{rows} chessboard found in the image",
                     image_size=size)
