"""Stereo rectification: result type (the functions follow in this module).

Conventions (docs/conventions.md): ``R1`` is ``rect_left_from_left`` and ``R2`` is
``rect_right_from_right`` (rotations of the camera frames into the rectified frames),
``P1``/``P2`` are the 3x4 projections of the rectified frames, ``Q`` is the 4x4
disparity-to-depth matrix in metres. They are OpenCV's ``stereoRectify`` outputs, kept
under OpenCV's names because every tool that reads them uses those names.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from .camera import ImageSize


class RectifyMethod(enum.StrEnum):
    """``bouguet``: calibrated (from the rig's R, t). ``hartley``: uncalibrated, from F."""

    BOUGUET = "bouguet"
    HARTLEY = "hartley"


@dataclass(frozen=True)
class Rectification:
    """How to warp a stereo pair so that matching points share a row (or a column).

    Attributes
    ----------
    method : RectifyMethod
    image_size : ImageSize
        Size of the rectified images.
    R1, R2 : (3, 3) ndarray
        ``rect_left_from_left`` and ``rect_right_from_right``.
    P1, P2 : (3, 4) ndarray
        Projection matrices of the rectified cameras, pixels and metres
        (``P2[0, 3] = -f · baseline_m`` for a horizontal rig).
    Q : (4, 4) ndarray
        Disparity-to-depth matrix: ``[x y d 1] -> [X Y Z W]``, metres.
    alpha : float
        OpenCV's free scaling (0: only valid pixels, 1: all source pixels).
    vertical : bool
        True when the rig is stacked vertically (matching points share a column).
    roi_left, roi_right : tuple of int
        ``(x, y, w, h)`` of the all-valid region in each rectified image.
    H1, H2 : (3, 3) ndarray or None
        Hartley only: homographies applied to the undistorted images.
    """

    method: RectifyMethod
    image_size: ImageSize
    R1: np.ndarray
    R2: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    Q: np.ndarray
    alpha: float = 0.0
    vertical: bool = False
    roi_left: tuple[int, int, int, int] = (0, 0, 0, 0)
    roi_right: tuple[int, int, int, int] = (0, 0, 0, 0)
    H1: np.ndarray | None = None
    H2: np.ndarray | None = None

    @property
    def focal_px(self) -> float:
        """Focal length of the rectified cameras, pixels."""
        return float(self.P1[0, 0])

    @property
    def baseline_m(self) -> float:
        """Distance between the rectified optical centres, metres (from P2)."""
        k = 1 if self.vertical else 0
        return float(abs(self.P2[k, 3] / self.P2[k, k]))
