"""A detection drawn over its image: corners, numbering and the board outline.
"""

from __future__ import annotations

import cv2
import numpy as np

from epipolar.detection.types import Detection
from epipolar.targets.board import Board

__all__ = ["draw_detection"]


def draw_detection(image: np.ndarray, det: Detection, board: Board, *, width_px: int | None = None) -> np.ndarray:
    """A colour copy of ``image`` with the detected corners drawn (green found, red not)."""
    out = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image.copy()
    if det.found:
        cols, rows = board.pattern_size
        if len(det.ids) == cols * rows and board.kind.value == "chessboard":
            cv2.drawChessboardCorners(out, (cols, rows), det.corners_px.astype(np.float32).reshape(-1, 1, 2), True)
        else:
            for p in det.corners_px:
                cv2.circle(out, (round(p[0]), round(p[1])), 3, (0, 255, 0), -1)
    if width_px is not None and out.shape[1] > width_px:
        s = width_px / out.shape[1]
        out = cv2.resize(out, (width_px, max(1, round(out.shape[0] * s))), interpolation=cv2.INTER_AREA)
    return out
