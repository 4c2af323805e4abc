"""Marker poses: one camera by OpenCV's square-marker solver (with its two-fold ambiguity), or a
rig by triangulated corners, each with its uncertainty.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from epipolar.core.camera import CameraModel
from epipolar.core.documents import json_number
from epipolar.core.errors import InputError
from epipolar.core.geometry import Pose
from epipolar.detection.markers import MarkerDetection, marker_corners_m
from epipolar.stereo.rig import StereoRig
from epipolar.stereo.triangulation import triangulate_points

__all__ = ["estimate_marker_pose", "MarkerPose", "triangulate_marker"]


# OpenCV's marker frame (y up, z out of the marker) to ours (y down, z into it).
_CV_FROM_OURS = Pose(np.diag([1.0, -1.0, -1.0]), np.zeros(3))


@dataclass(frozen=True, eq=False, kw_only=True)
class MarkerPose:
    """A marker's pose in a camera's frame, with its uncertainty.

    Attributes
    ----------
    id : int
    cam_from_marker : Pose
        Metres; in the **left** camera frame for a stereo pose.
    covariance_m2 : (3, 3) ndarray
        Covariance of the position ``cam_from_marker.t``, m².
    sigma_m : float
        ``sqrt(trace(covariance_m2))``.
    rotation_sigma_deg : float
        RMS of the rotation's standard deviations about the three axes, degrees (NaN when
        not computed).
    reprojection_px : float
        RMS reprojection error of the four corners at this pose (stereo: over both views).
    alternative_px : float
        Mono: the RMS of IPPE's other solution (NaN for stereo).
    ambiguity : float
        ``reprojection_px / alternative_px`` (0..1; above ~0.6 the two poses are hard to
        tell apart). NaN for stereo.
    method : str
        ``mono`` or ``stereo``.
    """

    id: int
    cam_from_marker: Pose
    covariance_m2: np.ndarray
    sigma_m: float
    rotation_sigma_deg: float
    reprojection_px: float
    alternative_px: float
    ambiguity: float
    method: str

    @property
    def position_m(self) -> np.ndarray:
        return self.cam_from_marker.t

    def to_dict(self) -> dict:
        return {"id": self.id, "cam_from_marker": self.cam_from_marker.to_dict(),
                "x_m": json_number(self.position_m[0]), "y_m": json_number(self.position_m[1]),
                "z_m": json_number(self.position_m[2]),
                "sigma_m": json_number(self.sigma_m), "rotation_sigma_deg": json_number(self.rotation_sigma_deg),
                "reprojection_px": json_number(self.reprojection_px), "alternative_px": json_number(self.alternative_px),
                "ambiguity": json_number(self.ambiguity), "method": self.method}


def _check_size(size_m: float) -> float:
    try:
        s = float(size_m)
    except (TypeError, ValueError):
        s = math.nan
    if not math.isfinite(s) or s <= 0:
        raise InputError(f"marker size: expected a positive length in metres, got {size_m!r}")
    return s


def _rms(camera: CameraModel, pose: Pose, points_m: np.ndarray, corners_px: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((camera.project_from(points_m, pose) - corners_px) ** 2, axis=1))))


def estimate_marker_pose(detection: MarkerDetection, camera: CameraModel, size_m: float, *,
                         corner_sigma_px: float = 0.2) -> MarkerPose:
    """A marker's pose from one calibrated camera (IPPE for squares), with both solutions' errors.

    Parameters
    ----------
    detection : MarkerDetection
    camera : CameraModel
        Any lens model (the corners are undistorted with it first).
    size_m : float
        Side of the marker's black square, metres.
    corner_sigma_px : float
        Prior standard deviation of a detected corner along each axis, pixels; raised to
        what the fit's residuals show when they show more. Sets the covariance.

    Returns
    -------
    MarkerPose

    Raises
    ------
    InputError
        On a bad size or σ, or when IPPE finds no pose.
    """
    size_m = _check_size(size_m)
    if not corner_sigma_px > 0:
        raise InputError(f"corner_sigma_px: expected a positive number of pixels, got {corner_sigma_px!r}")
    corners = np.asarray(detection.corners_px, dtype=np.float64).reshape(4, 2)
    ours = marker_corners_m(size_m)
    obj_cv = _CV_FROM_OURS.apply(ours)  # IPPE_SQUARE's own corner layout
    xy = camera.normalize(corners)
    n, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj_cv.reshape(-1, 1, 3), xy.reshape(-1, 1, 2), np.eye(3), None,
                                              flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if n < 1:
        raise InputError(f"marker {detection.id}: no pose fits its corners")
    poses = [Pose.from_rvec_tvec(r, t) @ _CV_FROM_OURS for r, t in zip(rvecs, tvecs)]
    errors = [_rms(camera, p, ours, corners) for p in poses]
    order = np.argsort(errors)
    best = poses[int(order[0])]
    best_px = errors[int(order[0])]
    alt_px = errors[int(order[1])] if n > 1 else math.nan
    # Covariance from the Jacobian of the 8 residuals in the 6 parameters (rvec, t), numerically.
    rvec, t = best.rvec, best.t
    base = camera.project_from(ours, best).ravel()
    J = np.zeros((8, 6))
    for k in range(6):
        step = 1e-6 if k < 3 else 1e-6 * max(1.0, float(np.linalg.norm(t)))
        dp = np.zeros(6)
        dp[k] = step
        moved = Pose.from_rvec_tvec(rvec + dp[:3], t + dp[3:])
        J[:, k] = (camera.project_from(ours, moved).ravel() - base) / step
    # The corner noise: the given prior, or what the fit's own residuals say (8 residuals, 6
    # parameters) when that is larger; small, far markers have much worse corners.
    sigma = max(float(corner_sigma_px), best_px * math.sqrt(8 / 2) / math.sqrt(2))
    cov6 = sigma**2 * np.linalg.pinv(J.T @ J)
    cov_t = cov6[3:, 3:]
    rot_sigma = math.degrees(math.sqrt(max(float(np.trace(cov6[:3, :3])) / 3.0, 0.0)))
    return MarkerPose(id=detection.id, cam_from_marker=best, covariance_m2=cov_t, sigma_m=float(np.sqrt(np.trace(cov_t))),
                      rotation_sigma_deg=rot_sigma, reprojection_px=best_px, alternative_px=alt_px,
                      ambiguity=best_px / alt_px if alt_px > 0 else math.nan, method="mono")


def _kabsch(model: np.ndarray, measured: np.ndarray) -> Pose:
    """The rigid ``measured_from_model`` that best maps ``model`` (N, 3) onto ``measured`` (N, 3)."""
    cm, cs = model.mean(axis=0), measured.mean(axis=0)
    H = (model - cm).T @ (measured - cs)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return Pose(R, cs - R @ cm)


def triangulate_marker(left: MarkerDetection, right: MarkerDetection, rig: StereoRig, size_m: float, *,
                       corner_sigma_px: float = 0.2) -> MarkerPose:
    """A marker's pose from a stereo rig: its corners triangulated, then the square fitted rigidly.

    Parameters
    ----------
    left, right : MarkerDetection
        The same marker in the left and the right image.
    rig : StereoRig
    size_m : float
        Side of the black square, metres (sets the model the corners are fitted to).
    corner_sigma_px : float
        Prior standard deviation of a detected corner along each axis, pixels; raised to
        what the fit's residuals show when they show more.

    Returns
    -------
    MarkerPose
        ``cam_from_marker`` is in the **left** camera frame.

    Raises
    ------
    InputError
        If the detections are of different markers, or a corner does not triangulate.
    """
    size_m = _check_size(size_m)
    if left.id != right.id:
        raise InputError(f"the left detection is marker {left.id}, the right one {right.id}")
    ours = marker_corners_m(size_m)
    sigma = float(corner_sigma_px)
    for _ in range(2):  # the second pass with the corner noise the first fit's residuals show
        points, covs = triangulate_points(rig, left.corners_px, right.corners_px, left_sigma_px=sigma,
                                          right_sigma_px=sigma)
        if not np.all(np.isfinite(points)):
            raise InputError(f"marker {left.id}: its corners do not triangulate in front of both cameras")
        pose = _kabsch(ours, points)
        rms = math.sqrt((_rms(rig.left, pose, ours, left.corners_px) ** 2
                         + _rms(rig.right, rig.right_from_left @ pose, ours, right.corners_px) ** 2) / 2)
        # 16 residuals, 6 pose parameters; rms is per corner (two axes).
        sigma = max(float(corner_sigma_px), rms * math.sqrt(16 / 10) / math.sqrt(2))
    cov_t = covs.sum(axis=0) / 16.0  # t = mean of the corners (the model is centred)
    # Rotation spread: a corner's lateral error over its distance from the centre.
    lateral = float(np.sqrt(np.mean([np.trace(c) for c in covs]))) / (size_m / math.sqrt(2))
    return MarkerPose(id=left.id, cam_from_marker=pose, covariance_m2=cov_t, sigma_m=float(np.sqrt(np.trace(cov_t))),
                      rotation_sigma_deg=math.degrees(lateral / 2), reprojection_px=rms,
                      alternative_px=math.nan, ambiguity=math.nan, method="stereo")
