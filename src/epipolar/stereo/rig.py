"""The stereo rig value type: two cameras and ``right_from_left``, with E, F and the baseline.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from epipolar.core.camera import CameraModel
from epipolar.core.geometry import Pose

__all__ = ["skew", "StereoRig"]


def skew(v: ArrayLike) -> np.ndarray:
    """The cross-product matrix ``[v]x`` of a 3-vector."""
    x, y, z = np.asarray(v, dtype=np.float64).reshape(3)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


@dataclass(frozen=True)
class StereoRig:
    """Two calibrated cameras and the pose between them.

    Attributes
    ----------
    left, right : CameraModel
    right_from_left : Pose
        Maps points in the left camera frame to the right camera frame (OpenCV's R, T
        from ``stereoCalibrate``), metres.
    """

    left: CameraModel
    right: CameraModel
    right_from_left: Pose

    @property
    def baseline_m(self) -> float:
        """Distance between the optical centres, metres."""
        return float(np.linalg.norm(self.right_from_left.t))

    @property
    def E(self) -> np.ndarray:
        """Essential matrix: ``x_right^T E x_left = 0`` for normalised coordinates."""
        return skew(self.right_from_left.t) @ self.right_from_left.R

    @property
    def F(self) -> np.ndarray:
        """Fundamental matrix for undistorted pixel coordinates: ``u_right^T F u_left = 0``."""
        F = np.linalg.inv(self.right.K).T @ self.E @ np.linalg.inv(self.left.K)
        return F / np.linalg.norm(F)
