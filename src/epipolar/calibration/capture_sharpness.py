"""How sharp a board view is, along each of the board's two directions, from the image alone.

A photo judged on its own (a folder of stills) has no previous frame to say whether the board
moved, so the blur itself must say it. The edge width here is the 10-90 % rise of the
intensity profile across the board's square edges, measured at the midpoints of neighbouring
corners (where the edge between a black and a white square runs), separately for the edges
along the board's rows and along its columns:

- a defocused or soft lens widens both alike; its point spread is symmetric, so it moves no
  corner (the calibration's noise figure carries the loss of precision);
- a board that moved during the exposure widens the edges across the motion and not those
  along it; ``motion_px = sqrt(worse² - better²)`` is that directional part.

ChArUco boards are measured the same way: the white side of an edge is only the margin between
the square's edge and its marker, so the rise must complete within it (a wider blur is
reported as unmeasurable, ``inf``). Circle grids have no straight edges: no figure.

The keep rule's limits (:class:`~epipolar.calibration.capture_rules.KeepRule`) are pixels at an
800 px image diagonal (640x480), scaled with the diagonal: the same hand shake blurs a 6 MP
photo by five times the pixels of a VGA frame, and its sharp edges are wider in pixels too.
Fitted on the real sets (docs/capture.md, "The blur rule").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from epipolar.core.camera import ImageSize
from epipolar.detection.types import Detection
from epipolar.targets.board import Board, BoardKind

__all__ = ["EdgeWidths", "REFERENCE_DIAGONAL_PX", "edge_widths", "resolution_scale"]

#: Image diagonal (640x480) at which the blur limits are stated.
REFERENCE_DIAGONAL_PX = 800.0

_MAX_PAIRS = 160  # neighbouring corner pairs sampled per direction (evenly spread)
_SAMPLES = 240  # samples per profile


@dataclass(frozen=True)
class EdgeWidths:
    """Edge widths of one board view, pixels (10-90 % rise).

    Attributes
    ----------
    rows_px : float
        Median width of the edges that run along the board's rows (blur along its columns).
    columns_px : float
        Median width of the edges that run along the board's columns (blur along its rows).
    n_edges : int
        Profiles measured, both directions together.
    """

    rows_px: float
    columns_px: float
    n_edges: int

    @property
    def worst_px(self) -> float:
        """The wider of the two widths."""
        return max(self.rows_px, self.columns_px)

    @property
    def motion_px(self) -> float:
        """The directional part of the blur, ``sqrt(worse² - better²)``: the length of a smear along one direction."""
        hi, lo = self.worst_px, min(self.rows_px, self.columns_px)
        if not math.isfinite(hi):
            return math.inf
        return math.sqrt(max(hi * hi - lo * lo, 0.0))

    def to_dict(self) -> dict:
        return {"rows_px": _num(self.rows_px), "columns_px": _num(self.columns_px), "n_edges": self.n_edges,
                "motion_px": _num(self.motion_px)}


def _num(x: float) -> float | None:
    return round(float(x), 3) if math.isfinite(x) else None


def resolution_scale(size: ImageSize) -> float:
    """The image diagonal over :data:`REFERENCE_DIAGONAL_PX`: what the blur limits are multiplied by."""
    return math.hypot(size.width, size.height) / REFERENCE_DIAGONAL_PX


def _grid(board: Board) -> tuple[int, int] | None:
    if board.kind is BoardKind.CHARUCO:
        return board.cols - 1, board.rows - 1
    if board.kind is BoardKind.CHESSBOARD:
        return board.cols, board.rows
    return None


def _pairs(det: Detection, cols: int, rows: int) -> tuple[list, list]:
    """Neighbouring corner pairs along the rows and along the columns of the grid."""
    pos = {int(i): p for i, p in zip(det.ids, det.corners_px)}
    along_rows, along_cols = [], []
    for i, p in pos.items():
        r, c = divmod(i, cols)
        if c + 1 < cols and i + 1 in pos:
            along_rows.append((p, pos[i + 1]))
        if r + 1 < rows and i + cols in pos:
            along_cols.append((p, pos[i + cols]))
    return along_rows, along_cols


def _spread(pairs: list, n: int) -> list:
    if len(pairs) <= n:
        return pairs
    return [pairs[k] for k in np.linspace(0, len(pairs) - 1, n).round().astype(int)]


def _widths(gray: np.ndarray, pairs: list, margin: float | None) -> list[float]:
    """Rise widths of the profiles across the edge each pair lies on (``margin``: the white side's width
    as a fraction of the corner spacing, ChArUco; None: a whole square)."""
    if not pairs:
        return []
    a = np.array([p for p, _ in pairs], dtype=np.float64)
    b = np.array([q for _, q in pairs], dtype=np.float64)
    d = b - a
    length = np.linalg.norm(d, axis=1)
    ok = length > 4.0
    a, d, length = a[ok], d[ok], length[ok]
    if not len(a):
        return []
    u = d / length[:, None]
    normal = np.column_stack([-u[:, 1], u[:, 0]])
    half = 0.45 * float(np.median(length))
    step = max(0.2, 2 * half / _SAMPLES)
    t = np.arange(-half, half + 1e-9, step)
    profiles = []
    for s in (0.35, 0.5, 0.65):  # three profiles along each edge, averaged
        xy = (a + s * d)[:, None, :] + t[None, :, None] * normal[:, None, :]
        profiles.append(cv2.remap(gray, xy[..., 0].astype(np.float32), xy[..., 1].astype(np.float32),
                                  cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan))
    prof = np.mean(np.stack(profiles), axis=0)
    finite = np.all(np.isfinite(prof), axis=1)
    prof, length = prof[finite], length[finite]
    if not len(prof):
        return []
    flip = prof[:, t < 0].mean(axis=1) > prof[:, t > 0].mean(axis=1)  # dark side first
    prof[flip] = prof[flip, ::-1]
    far = t[None, :] < -0.25 * length[:, None]
    lo = np.array([np.median(p[f]) if f.any() else np.nan for p, f in zip(prof, far)])
    if margin is None:
        white = t[None, :] > 0.25 * length[:, None]
        hi = np.array([np.median(p[w]) if w.any() else np.nan for p, w in zip(prof, white)])
        reach = np.full(len(prof), np.inf)
    else:
        reach = margin * length
        white = (t[None, :] > 0) & (t[None, :] <= reach[:, None])
        hi = np.array([p[w].max() if w.sum() >= 3 else np.nan for p, w in zip(prof, white)])
    contrast = hi - lo
    full = np.nanmax(prof, axis=1) - np.nanmin(prof, axis=1)  # what the profile spans, plateau or not
    good = np.isfinite(contrast) & (full >= 20.0)
    if not good.any():
        return []
    prof, lo, contrast, reach, full = prof[good], lo[good], contrast[good], reach[good], full[good]
    # an edge whose plateaus sit well inside its profile's own range is still rising where they were read:
    # blurred beyond the profile (a long smear flattens a whole family of edges this way)
    out = [math.inf] * int(np.count_nonzero(contrast < 0.6 * full))
    keep = contrast >= 0.6 * full
    prof, lo, contrast, reach = prof[keep], lo[keep], contrast[keep], reach[keep]
    level = (prof - lo[:, None]) / contrast[:, None]
    centre = len(t) // 2
    for row, limit in zip(level, reach):
        above = row >= 0.5
        cross = np.flatnonzero(above[1:] != above[:-1])
        if not len(cross):
            continue
        j = int(cross[np.argmin(np.abs(cross - centre))])
        below10 = np.flatnonzero(row[: j + 1] <= 0.1)
        above90 = np.flatnonzero(row[j + 1 :] >= 0.9)
        if not len(below10) or not len(above90):
            out.append(math.inf)  # the rise never completes inside the profile: blurred beyond measure
            continue
        i10, i90 = int(below10[-1]), j + 1 + int(above90[0])
        x10 = t[i10] + (0.1 - row[i10]) / max(row[i10 + 1] - row[i10], 1e-9) * step
        x90 = t[i90 - 1] + (0.9 - row[i90 - 1]) / max(row[i90] - row[i90 - 1], 1e-9) * step
        out.append(math.inf if x90 > 0.8 * limit else float(x90 - x10))
    return out


def edge_widths(image: np.ndarray, det: Detection, board: Board) -> EdgeWidths | None:
    """The edge widths of a found board, along its rows and along its columns.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) uint8 ndarray
        The image the detection was made in.
    det : Detection
    board : Board

    Returns
    -------
    EdgeWidths or None
        None for a circle grid, a board not found, or fewer than three measurable edges in
        either direction.
    """
    grid = _grid(board)
    if grid is None or not det.found or len(det.ids) < 4:
        return None
    # only the board's neighbourhood is read (a 6 MP photo is not converted whole)
    h, w = image.shape[:2]
    lo = np.floor(det.corners_px.min(axis=0)).astype(int)
    hi = np.ceil(det.corners_px.max(axis=0)).astype(int)
    pad = int(np.ceil(0.5 * (hi - lo).max())) + 2
    x0, y0 = max(0, lo[0] - pad), max(0, lo[1] - pad)
    x1, y1 = min(w, hi[0] + pad + 1), min(h, hi[1] + pad + 1)
    crop = image[y0:y1, x0:x1]
    gray = (crop if crop.ndim == 2 else cv2.cvtColor(crop, cv2.COLOR_BGR2GRAY)).astype(np.float32)
    margin = None
    if board.kind is BoardKind.CHARUCO and board.marker_m is not None:
        margin = (board.pitch_m - board.marker_m) / 2 / board.pitch_m
    along_rows, along_cols = _pairs(det.replace(corners_px=det.corners_px - np.array([x0, y0])), *grid)
    w_rows = _widths(gray, _spread(along_rows, _MAX_PAIRS), margin)
    w_cols = _widths(gray, _spread(along_cols, _MAX_PAIRS), margin)
    if len(w_rows) < 3 or len(w_cols) < 3:
        return None
    return EdgeWidths(float(np.median(w_rows)), float(np.median(w_cols)), len(w_rows) + len(w_cols))
