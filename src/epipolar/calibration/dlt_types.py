"""Value types of calibration from 3-D objects: the pose of a known object in a camera, with its
uncertainty.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from epipolar.core.documents import json_number
from epipolar.core.geometry import Pose

__all__ = ["ObjectPose"]


@dataclass(frozen=True, eq=False, kw_only=True)
class ObjectPose:
    """A 3-D object's pose in a camera's frame, from its known points (PnP), with its uncertainty.

    Attributes
    ----------
    cam_from_object : Pose
        Metres.
    covariance : (6, 6) ndarray
        Of (rotation applied on the left, radians; translation, metres).
    reprojection_px : float
        RMS of the points' residuals at this pose.
    n_points : int
        Points the pose rests on.
    sigma_px : float
        The corner noise the covariance assumes (the prior, or what the residuals show when larger).
    """

    cam_from_object: Pose
    covariance: np.ndarray = field(repr=False)
    reprojection_px: float = math.nan
    n_points: int = 0
    sigma_px: float = math.nan

    @property
    def position_m(self) -> np.ndarray:
        return self.cam_from_object.t

    @property
    def sigma_m(self) -> float:
        """sqrt(trace) of the position covariance, metres."""
        return math.sqrt(max(float(np.trace(self.covariance[3:, 3:])), 0.0))

    @property
    def rotation_sigma_deg(self) -> float:
        """sqrt(trace) of the rotation covariance, degrees."""
        return math.degrees(math.sqrt(max(float(np.trace(self.covariance[:3, :3])), 0.0)))

    def to_dict(self) -> dict:
        x, y, z = self.position_m
        return {"cam_from_object": self.cam_from_object.to_dict(),
                "x_m": json_number(x), "y_m": json_number(y), "z_m": json_number(z),
                "sigma_m": json_number(self.sigma_m), "rotation_sigma_deg": json_number(self.rotation_sigma_deg),
                "reprojection_px": json_number(self.reprojection_px), "n_points": int(self.n_points)}
