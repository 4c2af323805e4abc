"""Projection uncertainty of a rig's two cameras, and the part of the depth uncertainty it makes.

Each camera of a solved rig gets the covariance of :mod:`epipolar.calibration.uncertainty`
from its own view of the pairs the rig was solved on (its corners, its intrinsics and its
board poses at the rig's solution: ``left_from_board`` for the left camera,
``right_from_left @ left_from_board`` for the right). That treats each camera as if it had
been calibrated alone on those views: it leaves out what the rig's shared board poses add
(so it errs on the large side) and the rig pose's own uncertainty (the jackknife of the
depth table carries that). With intrinsics held fixed the cameras keep the covariance of
the calibrations they came from.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from epipolar.calibration.stereo_bundle import StereoSolve
from epipolar.calibration.stereo_pairs import StereoPairs
from epipolar.calibration.stereo_types import DepthUncertainty, IntrinsicsMode, StereoCalibration
from epipolar.calibration.types import MonoCalibration
from epipolar.calibration.uncertainty import (
    covariance_after_rotation,
    covariance_from_points,
    free_parameters,
    uncertainty_map,
    worst_direction,
)
from epipolar.core.camera import CameraModel
from epipolar.core.errors import CalibrationError, InputError
from epipolar.core.geometry import Pose

__all__ = ["projection_depth_part", "rig_cameras_with_covariance", "with_projection_uncertainty"]


def _camera_with_covariance(camera: CameraModel, objs: Sequence[np.ndarray], imgs: Sequence[np.ndarray],
                            poses: Sequence[Pose], mono: MonoCalibration | None,
                            start: CameraModel) -> CameraModel:
    if camera.covariance is not None:
        return camera
    free, fix_aspect = free_parameters(mono) if mono is not None else (None, False)
    try:
        cov = covariance_from_points(camera, objs, imgs, poses, free=free, fix_aspect=fix_aspect)
    except (CalibrationError, InputError):
        return dataclasses.replace(camera, covariance=start.covariance) if start.covariance is not None and (
            np.array_equal(start.K, camera.K) and np.array_equal(start.dist, camera.dist)) else camera
    return dataclasses.replace(camera, covariance=cov)


def rig_cameras_with_covariance(solve: StereoSolve, sub: StereoPairs, cam_l: CameraModel, cam_r: CameraModel,
                                mode: IntrinsicsMode, mono_l: MonoCalibration | None,
                                mono_r: MonoCalibration | None) -> tuple[CameraModel, CameraModel]:
    """The solved rig's two cameras, each carrying its projection covariance.

    ``sub`` holds the pairs of the solve (``solve.left_from_board[i]`` is pair i's board).
    With intrinsics ``fixed`` a camera keeps the covariance of the camera it started from.
    """
    if mode is IntrinsicsMode.FIXED:
        left = solve.left if solve.left.covariance is not None or cam_l.covariance is None else \
            dataclasses.replace(solve.left, covariance=cam_l.covariance)
        right = solve.right if solve.right.covariance is not None or cam_r.covariance is None else \
            dataclasses.replace(solve.right, covariance=cam_r.covariance)
        return left, right
    if len(sub.objs) != len(solve.left_from_board):
        return solve.left, solve.right
    right_poses = [solve.right_from_left @ p for p in solve.left_from_board]
    left = _camera_with_covariance(solve.left, sub.objs, sub.left_px, solve.left_from_board, mono_l, cam_l)
    right = _camera_with_covariance(solve.right, sub.objs, sub.right_px, right_poses, mono_r, cam_r)
    return left, right


def projection_depth_part(calib: StereoCalibration) -> tuple[DepthUncertainty, ...]:
    """The depth table with the part the two cameras' lens-model uncertainty makes at each range.

    The rig's own rotation is estimated with the cameras, so it absorbs any part of a
    camera's projection error that is a rotation of the whole image; what is left
    (:func:`~epipolar.calibration.uncertainty.covariance_after_rotation`, at the principal
    point) shifts disparities. The two cameras' parts (worst direction) add in quadrature as
    a disparity error ``σ_d``, and ``σ_Z = Z² σ_d / (f B)`` with the rectified focal length
    ``f`` and the baseline ``B``. NaN where a camera carries no covariance.
    """
    rig, rect = calib.rig, calib.rectification
    if rig.left.covariance is None or rig.right.covariance is None:
        return calib.depth_uncertainty
    f = rect.focal_px if math.isfinite(getattr(rect, "focal_px", math.nan)) else rig.left.fx
    B = rig.baseline_m
    try:
        s_l = float(worst_direction(covariance_after_rotation(rig.left, [[rig.left.cx, rig.left.cy]]))[0])
        s_r = float(worst_direction(covariance_after_rotation(rig.right, [[rig.right.cx, rig.right.cy]]))[0])
    except InputError:
        return calib.depth_uncertainty
    s_d = math.hypot(s_l, s_r)
    return tuple(dataclasses.replace(row, sigma_projection_m=row.range_m ** 2 * s_d / (f * B) if f * B > 0
                                     else math.nan) for row in calib.depth_uncertainty)


def with_projection_uncertainty(calib: StereoCalibration) -> StereoCalibration:
    """The calibration with each camera's uncertainty map and the depth table's projection part."""
    left, right = calib.rig.left, calib.rig.right
    return dataclasses.replace(
        calib, depth_uncertainty=projection_depth_part(calib),
        left_uncertainty=uncertainty_map(left) if left.covariance is not None else None,
        right_uncertainty=uncertainty_map(right) if right.covariance is not None else None)
