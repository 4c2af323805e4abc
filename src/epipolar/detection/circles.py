"""Circle-grid detection (symmetric and asymmetric) with the grid ordered as the board's points.
"""

from __future__ import annotations

import cv2
import numpy as np

from epipolar.core.camera import ImageSize
from epipolar.detection.common import reduced_copy_of
from epipolar.detection.types import Detection, DetectionStatus, DetectOptions
from epipolar.targets.board import Board

__all__ = ["detect_circles"]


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


def detect_circles(gray: np.ndarray, board: Board, options: DetectOptions) -> Detection:
    size = ImageSize.of(gray)
    copy = reduced_copy_of(gray, max(options.coarse_side_px, 1280))
    small = copy.image
    flags = cv2.CALIB_CB_ASYMMETRIC_GRID if board.asymmetric else cv2.CALIB_CB_SYMMETRIC_GRID
    params = cv2.SimpleBlobDetector_Params()  # type: ignore[attr-defined]
    params.minArea = 9
    params.maxArea = float(small.shape[0] * small.shape[1]) / 50
    params.minDistBetweenBlobs = 3
    blob = cv2.SimpleBlobDetector_create(params)  # type: ignore[attr-defined]
    ok, centres = cv2.findCirclesGrid(small, board.pattern_size, flags=flags | cv2.CALIB_CB_CLUSTERING, blobDetector=blob)
    if not ok:
        ok, centres = cv2.findCirclesGrid(small, board.pattern_size, flags=flags, blobDetector=blob)
    if not ok:
        return Detection(name="", status=DetectionStatus.NO_BOARD, reason=f"no {board.cols}x{board.rows} circle grid found",
                         image_size=size)
    pts = copy.to_full(centres.reshape(-1, 2).astype(np.float64))
    if copy.reduced:
        pts = _refine_circles(gray, pts, board)
    pts = _circle_grid_order(pts, board)
    return Detection(name="", status=DetectionStatus.FOUND, reason=None, image_size=size, corners_px=pts,
                     ids=np.arange(board.n_points), detector="circles", sharpness_px=None)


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
