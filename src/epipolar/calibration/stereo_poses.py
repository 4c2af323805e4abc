"""Board poses and per-pair relative poses of a stereo set: PnP, OpenCV's pinhole stereo solve,
and the consensus of the pairs' own relative poses in their own noise units.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from typing import Literal, overload

import cv2
import numpy as np

from epipolar.calibration.mono import estimated_intrinsics
from epipolar.calibration.mono import pinhole_flags as mono_flags
from epipolar.calibration.stereo_bundle import (
    StereoSolve,
    bundle_adjust_rig,
    intrinsics_vector,
    n_intrinsics,
    project_with_jacobian,
    vector_pose,
)
from epipolar.calibration.stereo_pairs import StereoPairs
from epipolar.calibration.stereo_types import IntrinsicsMode
from epipolar.calibration.types import CalibrationOptions
from epipolar.core.camera import CameraModel, LensModel
from epipolar.core.errors import CalibrationError
from epipolar.core.geometry import Pose
from epipolar.stereo.rig import skew

__all__ = [
    "CHI2_6_MEDIAN", "free_intrinsics_mask", "median_pose", "pose_covariance", "pose_deviation",
    "pose_from_points", "pose_mahalanobis", "pose_residuals", "relative_pose_covariance", "relative_poses",
    "solve_stereo", "stereo_pinhole_flags",
]


def pose_from_points(camera: CameraModel, obj: np.ndarray, px: np.ndarray) -> Pose | None:
    """``cam_from_board`` of one view with fixed intrinsics, minimising the pixel error."""
    try:
        if camera.is_fisheye:
            ok, rvec, tvec = cv2.fisheye.solvePnP(obj.reshape(-1, 1, 3), px.reshape(-1, 1, 2), camera.K,
                                                  camera.dist.reshape(4, 1))
        else:
            ok, rvec, tvec = cv2.solvePnP(obj, px, camera.K, camera.dist, flags=cv2.SOLVEPNP_ITERATIVE)
    except cv2.error:
        return None
    if not ok or not np.all(np.isfinite(rvec)) or not np.all(np.isfinite(tvec)):
        return None
    if not camera.is_fisheye:
        rvec, tvec = cv2.solvePnPRefineLM(obj, px, camera.K, camera.dist, rvec.copy(), tvec.copy())
        return Pose.from_rvec_tvec(rvec, tvec)
    # cv2.fisheye.solvePnP minimises the error of normalised points; finish on the pixel error
    model = camera.model
    intr = intrinsics_vector(camera)

    def fun(v: np.ndarray) -> np.ndarray:
        return (project_with_jacobian(model, obj, v[:3], v[3:], intr)[0] - px).ravel()

    def jac(v: np.ndarray) -> np.ndarray:
        return project_with_jacobian(model, obj, v[:3], v[3:], intr)[1]

    from scipy.optimize import least_squares  # SciPy loads when a fit runs, not with the module

    sol = least_squares(fun, np.concatenate([rvec.ravel(), tvec.ravel()]), jac=jac, method="lm", xtol=1e-12,
                        ftol=1e-12, gtol=1e-12, max_nfev=100)
    return vector_pose(sol.x)


def pose_residuals(camera: CameraModel, obj: np.ndarray, px: np.ndarray, cam_from_board: Pose) -> np.ndarray:
    return px - camera.project_from(obj, cam_from_board)


def stereo_pinhole_flags(mode: IntrinsicsMode, mono: CalibrationOptions) -> int:
    if mode is IntrinsicsMode.FIXED:
        return cv2.CALIB_FIX_INTRINSIC | mono.model.cv_flags
    flags = cv2.CALIB_USE_INTRINSIC_GUESS | mono_flags(mono)  # the mono constraints hold in the joint solve
    if mode is IntrinsicsMode.SAME_FOCAL:
        flags |= cv2.CALIB_SAME_FOCAL_LENGTH
    return flags


def free_intrinsics_mask(model: LensModel, mode: IntrinsicsMode, mono: CalibrationOptions) -> np.ndarray:
    """What the joint rig solve may change of a camera of ``model``: nothing with fixed intrinsics, else what
    the mono solve estimates (``mono.estimated_intrinsics``; a fisheye's terms past ``fisheye_terms`` held at
    0, as the mono solves left them)."""
    if mode is IntrinsicsMode.FIXED:
        return np.zeros(n_intrinsics(model), dtype=bool)
    return estimated_intrinsics(mono, model)


def solve_stereo(pairs: StereoPairs, left: CameraModel, right: CameraModel, mode: IntrinsicsMode,
                  mono: CalibrationOptions, rig0: Pose, poses0: list[Pose | None]) -> StereoSolve:
    model = left.model
    if model is LensModel.FISHEYE:  # each camera's terms past those it uses held at 0, as its mono solve left them
        free_l, free_r = (free_intrinsics_mask(model, mode, replace(mono, fisheye_terms=min(mono.fisheye_terms,
                                                                                          c.fisheye_terms)))
                          for c in (left, right))
        return bundle_adjust_rig(model, pairs.objs, pairs.left_px, pairs.right_px, left, right, rig0, poses0,
                       free_left=free_l, free_right=free_r, same_focal=mode is IntrinsicsMode.SAME_FOCAL)
    flags = stereo_pinhole_flags(mode, mono)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    try:
        out = cv2.stereoCalibrateExtended(  # type: ignore[call-overload]
            [o.astype(np.float32) for o in pairs.objs], [p.astype(np.float32) for p in pairs.left_px],
            [p.astype(np.float32) for p in pairs.right_px], left.K.copy(), left.dist.copy(), right.K.copy(),
            right.dist.copy(), left.image_size.cv, None, None, flags=flags, criteria=crit)
    except cv2.error as exc:
        raise CalibrationError(f"OpenCV's stereo calibration failed: {exc.err}") from None
    _, K1, D1, K2, D2, R, T, _, _, rvecs, tvecs, _ = out
    n = left.model.n_dist
    cam_l = CameraModel(left.image_size, model, K1, np.asarray(D1).ravel()[:n], image_circle=left.image_circle)
    cam_r = CameraModel(right.image_size, model, K2, np.asarray(D2).ravel()[:n], image_circle=right.image_circle)
    return StereoSolve(cam_l, cam_r, Pose(R, T), [Pose.from_rvec_tvec(r, t) for r, t in zip(rvecs, tvecs)])


@overload
def relative_poses(pairs: StereoPairs, left: CameraModel, right: CameraModel, *,
                   with_cov: Literal[False] = False) -> list[Pose | None]: ...
@overload
def relative_poses(pairs: StereoPairs, left: CameraModel, right: CameraModel, *,
                   with_cov: Literal[True]) -> tuple[list[Pose | None], list[np.ndarray | None]]: ...
def relative_poses(pairs: StereoPairs, left: CameraModel, right: CameraModel, *, with_cov: bool = False
                   ) -> list[Pose | None] | tuple[list[Pose | None], list[np.ndarray | None]]:
    """Each pair's own ``right_from_left`` (from its two PnP board poses), None where PnP fails.

    With ``with_cov``, also the formal 6x6 covariance of each (or None).
    """
    out: list[Pose | None] = []
    covs: list[np.ndarray | None] = []
    for o, a, b in zip(pairs.objs, pairs.left_px, pairs.right_px):
        pl, pr = pose_from_points(left, o, a), pose_from_points(right, o, b)
        if pl is None or pr is None:
            out.append(None)
            covs.append(None)
            continue
        out.append(pr @ pl.inverse())
        if with_cov:
            covs.append(relative_pose_covariance(pl, pr, pose_covariance(left, o, a, pl), pose_covariance(right, o, b, pr)))
    return (out, covs) if with_cov else out


def median_pose(poses: Sequence[Pose]) -> Pose:
    """Component-wise median of rotation vectors and translations (as OpenCV initialises R, T)."""
    rv = np.median(np.array([p.rvec for p in poses]), axis=0)
    t = np.median(np.array([p.t for p in poses]), axis=0)
    return Pose.from_rvec_tvec(rv, t)


def pose_deviation(pose: Pose, centre: Pose) -> tuple[float, float]:
    """Rotation angle (degrees) and translation distance (metres) between two relative poses."""
    return math.degrees(Pose(pose.R @ centre.R.T, np.zeros(3)).angle), float(np.linalg.norm(pose.t - centre.t))


def pose_mahalanobis(pose: Pose | None, centre: Pose, cov: np.ndarray | None) -> float:
    """Distance of a pair's relative pose from the consensus in units of its own formal noise."""
    if pose is None or cov is None:
        return float("inf")
    v = np.concatenate([Pose(pose.R @ centre.R.T, np.zeros(3)).rvec, pose.t - centre.t])
    try:
        return math.sqrt(max(float(v @ np.linalg.solve(cov, v)), 0.0))
    except np.linalg.LinAlgError:
        return float("inf")


def pose_covariance(camera: CameraModel, obj: np.ndarray, px: np.ndarray, cam_from_board: Pose) -> np.ndarray:
    """Formal 6x6 covariance of a PnP pose, as (rotation applied on the left, translation).

    sigma² is the view's residual variance (2N - 6 degrees of freedom).
    """
    pred, Jp, _ = project_with_jacobian(camera.model, obj, cam_from_board.rvec, cam_from_board.t, intrinsics_vector(camera))
    r = (px - pred).ravel()
    zero = np.zeros((3, 1))
    d_left = cv2.composeRT(cam_from_board.rvec.reshape(3, 1), zero, zero, zero)[4]  # d rvec / d omega
    J = np.hstack([Jp[:, :3] @ d_left, Jp[:, 3:]])
    sigma2 = float(r @ r) / max(len(r) - 6, 1)
    try:
        return sigma2 * np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        return np.full((6, 6), np.inf)


def relative_pose_covariance(left_from_board: Pose, right_from_board: Pose, cov_left: np.ndarray,
                       cov_right: np.ndarray) -> np.ndarray:
    """First-order covariance of ``right_from_board @ inverse(left_from_board)``.

    With left perturbations (omega, tau) of both board poses, the relative pose moves by
    omega_rel = omega_r - R omega_l and tau_rel = tau_r - R tau_l + [R t_l]x omega_rel.
    """
    R = right_from_board.R @ left_from_board.R.T
    a = skew(R @ left_from_board.t)
    M_l = np.zeros((6, 6))
    M_l[:3, :3] = -R
    M_l[3:, :3] = -a @ R
    M_l[3:, 3:] = -R
    M_r = np.eye(6)
    M_r[3:, :3] = a
    return M_l @ cov_left @ M_l.T + M_r @ cov_right @ M_r.T


CHI2_6_MEDIAN = 5.348  # median of the chi-square distribution with 6 degrees of freedom
