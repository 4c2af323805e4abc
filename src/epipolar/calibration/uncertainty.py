"""Projection uncertainty: how far off the projection of a world point may be, pixel by pixel,
from the calibration's own noise (intrinsics and board poses together), for every lens model.

The calibration estimates the intrinsics θ and the pose of every board view. Corner noise
moves all of them together, and it moves the camera frame with them: a calibration whose
principal point shifts right while every board turns a little left projects the world much
as before. So the world point that matters is one fixed to the boards, and the uncertainty
is that of ``q⁺ = project(θ⁺, p + ω̄ × p + τ̄)``, where ``p`` is the point seen at pixel ``q``
and ``(ω̄, τ̄)`` the rigid motion of the boards' frame implied by the perturbed board poses
(``FrameMethod``). Linearised at the solution, with ``Cov(b) = σ² (JᵀJ)⁻¹`` over all the
parameters ``b`` (intrinsics and board poses, the poses eliminated by their Schur
complement), this needs only the joint covariance of ``(θ, ω̄, τ̄)``: a small matrix
(:class:`~epipolar.core.camera.ProjectionCovariance`) that a camera carries and its file
stores. See "Projection uncertainty" in docs/conventions.md.

References
----------
.. [1] D. Kogan, mrcal: "Projection uncertainty", doc/uncertainty.org, and its
       cross-reprojection and mean-pcam pages (mrcal.secretsauce.net).
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
from numpy.typing import ArrayLike

from epipolar.calibration.lens_field import forward_with_jacobian, unproject_in_field
from epipolar.calibration.setups import CameraLike, camera_model, camera_setup
from epipolar.calibration.types import MonoCalibration, ViewResult
from epipolar.calibration.uncertainty_types import (
    CORNER_NAMES,
    DEFAULT_CELLS,
    FrameMethod,
    UncertaintyMap,
    UseRegion,
    cell_centres,
)
from epipolar.core.camera import CameraModel, ImageCircle, LensModel, ProjectionCovariance
from epipolar.core.checks import check_int, check_real
from epipolar.core.errors import CalibrationError, InputError
from epipolar.core.geometry import Pose, as_points
from epipolar.targets.board import Board
from epipolar.targets.points3d import PointTarget

__all__ = [
    "board_frame_motion", "covariance_after_rotation", "covariance_from_points", "covariance_of",
    "free_parameters", "parameter_names",
    "view_jacobian",
    "projection_covariance", "projection_jacobian", "projection_uncertainty", "uncertainty_map",
    "worst_direction",
]

_CHUNK = 65536  # pixels per block of the Jacobian (bounded memory for whole-image maps)



def parameter_names(model: LensModel) -> tuple[str, ...]:
    """Names of the rows of a :class:`ProjectionCovariance` for ``model``."""
    return ("fx", "fy", "cx", "cy", *LensModel(model).dist_names, "wx", "wy", "wz", "tx", "ty", "tz")


def free_parameters(calibration: MonoCalibration) -> tuple[np.ndarray, bool]:
    """Which intrinsics a calibration estimated, read off its standard deviations.

    Returns
    -------
    free : (4 + n_dist,) bool ndarray
        False where the std is 0 (held fixed).
    fix_aspect : bool
        Whether fx was tied to fy (their stds in the ratio of fx to fy, as a fixed aspect
        ratio makes them).
    """
    K_std = np.nan_to_num(np.asarray(calibration.K_std, dtype=np.float64), nan=np.inf)
    stds = np.concatenate([[K_std[0, 0], K_std[1, 1], K_std[0, 2], K_std[1, 2]],
                           np.nan_to_num(np.asarray(calibration.dist_std, dtype=np.float64), nan=np.inf)])
    free = stds > 0
    cam = calibration.camera
    fix_aspect = bool(free[0] and free[1] and np.isfinite(stds[0]) and np.isfinite(stds[1])
                      and abs(stds[0] / stds[1] - cam.fx / cam.fy) <= 1e-9 * cam.fx / cam.fy)
    return free, fix_aspect


def _skew(p: np.ndarray) -> np.ndarray:
    """(N, 3, 3) cross-product matrices [p]x."""
    out = np.zeros((len(p), 3, 3))
    out[:, 0, 1], out[:, 0, 2], out[:, 1, 2] = -p[:, 2], p[:, 1], -p[:, 0]
    out[:, 1, 0], out[:, 2, 0], out[:, 2, 1] = p[:, 2], -p[:, 1], p[:, 0]
    return out


def view_jacobian(camera: CameraModel, points: np.ndarray, pose: Pose) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixels (N, 2), d pixels / d intrinsics (2N, n_int) and d pixels / d (ω, τ) (2N, 6).

    (ω, τ) is a small motion applied on the left, in the camera frame: ``p_cam + ω × p_cam + τ``.
    """
    n_int = 4 + camera.model.n_dist
    rvec, tvec = pose.rvec.reshape(3, 1), pose.t.reshape(3, 1)
    pts = points.reshape(-1, 1, 3).astype(np.float64)
    if camera.is_fisheye:
        px, J = cv2.fisheye.projectPoints(pts, rvec, tvec, camera.K, camera.dist.reshape(4, 1))
        J_int, J_t = J[:, :8], J[:, 11:14]
    else:
        px, J = cv2.projectPoints(pts, rvec, tvec, camera.K, camera.dist)
        J_int, J_t = J[:, 6 : 6 + n_int], J[:, 3:6]
    n = len(points)
    p_cam = pose.apply(points.reshape(-1, 3))
    dq_dp = J_t.reshape(n, 2, 3)  # p_cam = R p + t, so d q / d t is d q / d p_cam
    J_w = np.matmul(dq_dp, -_skew(p_cam)).reshape(2 * n, 3)
    return px.reshape(-1, 2), np.asarray(J_int, dtype=np.float64), np.hstack([J_w, J_t])


def _reparametrisation(camera: CameraModel, free: np.ndarray | None, fix_aspect: bool) -> np.ndarray:
    """(n_int, n_free): the intrinsics as a linear function of the parameters the solver moved."""
    n_int = 4 + camera.model.n_dist
    free = np.ones(n_int, dtype=bool) if free is None else np.asarray(free, dtype=bool).reshape(-1)
    if free.shape != (n_int,):
        raise InputError(f"free: expected {n_int} flags for the {camera.model} model, got {free.size}")
    if fix_aspect:
        free = free.copy()
        free[0] = False
    cols = np.nonzero(free)[0]
    P = np.zeros((n_int, len(cols)))
    P[cols, np.arange(len(cols))] = 1.0
    if fix_aspect:  # fx = (fx/fy) fy
        P[0] = P[1] * camera.fx / camera.fy
    return P


def _inverse(M: np.ndarray) -> np.ndarray:
    """Inverse of a symmetric positive definite matrix, with its scales equilibrated first."""
    d = np.sqrt(np.clip(np.diag(M), 1e-300, None))
    Mn = M / np.outer(d, d)
    try:
        inv = np.linalg.inv(Mn)
    except np.linalg.LinAlgError:
        raise CalibrationError("the calibration's normal equations are singular: the views do not determine "
                               "every parameter (too few views, or all at one pose)") from None
    return inv / np.outer(d, d)


def _schur_inverse(J: np.ndarray) -> np.ndarray:
    """(JᵀJ)⁻¹ from an SVD of J with its columns scaled to unit length."""
    d = np.linalg.norm(J, axis=0)
    if np.any(d <= 0):
        raise CalibrationError("the calibration's views do not move some intrinsic parameter at all: the views do "
                               "not determine it")
    _, sv, Vt = np.linalg.svd(J / d, full_matrices=False)
    if sv[-1] <= 1e-12 * sv[0]:
        raise CalibrationError("the calibration's normal equations are singular: the views do not determine every "
                               "parameter (too few views, or all at one pose)")
    V = Vt.T / sv
    return (V @ V.T) / np.outer(d, d)


def covariance_from_points(
    camera: CameraModel,
    objs: Sequence[np.ndarray],
    imgs: Sequence[np.ndarray],
    poses: Sequence[Pose],
    *,
    free: np.ndarray | None = None,
    fix_aspect: bool = False,
    method: FrameMethod | str = FrameMethod.MEAN_FRAMES,
    noise_px: float | None = None,
) -> ProjectionCovariance:
    """The joint covariance of a camera's intrinsics and its boards' frame, from the corners of its views.

    Parameters
    ----------
    camera : CameraModel
        The solution (intrinsics at the optimum of the views below).
    objs : sequence of (N_i, 3) ndarray
        Board points of each view, metres (board frame).
    imgs : sequence of (N_i, 2) ndarray
        The corners the solve used, pixels.
    poses : sequence of Pose
        ``cam_from_board`` of each view at the solution.
    free : (4 + n_dist,) bool array_like, optional
        Intrinsics the solver estimated (default: all).
    fix_aspect : bool
        fx was tied to fy.
    method : FrameMethod
    noise_px : float, optional
        Corner noise per axis; default: from the residuals, ``sqrt(SSR / (2N - parameters))``.

    Returns
    -------
    ProjectionCovariance

    Raises
    ------
    InputError
        Mismatched lengths, or fewer than 3 views.
    CalibrationError
        When the views do not determine the parameters (singular normal equations).
    """
    method = FrameMethod(method)
    if not (len(objs) == len(imgs) == len(poses)):
        raise InputError(f"objs, imgs and poses: expected one of each per view, got {len(objs)}, {len(imgs)} and "
                         f"{len(poses)}")
    if len(objs) < 3:
        raise InputError(f"need at least 3 views to estimate a covariance, got {len(objs)}")
    P = _reparametrisation(camera, free, fix_aspect)
    nf = P.shape[1]
    reduced, Bs, Cs = [], [], []
    ssr, n_obs = 0.0, 0
    for obj, img, pose in zip(objs, imgs, poses):
        obj = np.asarray(obj, dtype=np.float64).reshape(-1, 3)
        img = np.asarray(img, dtype=np.float64).reshape(-1, 2)
        px, J_int, J_left = view_jacobian(camera, obj, pose)
        Jf = J_int @ P
        # the intrinsics' columns less what the view's own pose explains: stacked, their normal
        # matrix is the Schur complement of the poses, and its inverse from an SVD stays
        # positive for the strongly correlated rational-family coefficients
        reduced.append(Jf - J_left @ np.linalg.lstsq(J_left, Jf, rcond=None)[0])
        Bs.append(Jf.T @ J_left)
        Cs.append(J_left.T @ J_left)
        ssr += float(np.sum((img - px) ** 2))
        n_obs += img.size
    n = len(Cs)
    C_inv = [_inverse(C) for C in Cs]
    if noise_px is None:
        dof = max(n_obs - nf - 6 * n, 1)
        sigma2 = ssr / dof
    else:
        sigma2 = check_real(noise_px, "noise_px", low=0.0, low_open=True) ** 2
    S_inv = _schur_inverse(np.vstack(reduced)) if nf else np.zeros((0, 0))
    if method is FrameMethod.CROSS_REPROJECTION:
        H_inv = _inverse(np.sum(Cs, axis=0))
        Q = np.sum(Bs, axis=0) @ H_inv
        E = H_inv
    else:
        Q = np.sum([B @ Ci for B, Ci in zip(Bs, C_inv)], axis=0) / n
        E = np.sum(C_inv, axis=0) / (n * n)
    tt = sigma2 * S_inv
    te = -tt @ Q
    ee = sigma2 * E + Q.T @ tt @ Q
    n_int = P.shape[0]
    full = np.zeros((n_int + 6, n_int + 6))
    full[:n_int, :n_int] = P @ tt @ P.T
    full[:n_int, n_int:] = P @ te
    full[n_int:, :n_int] = (P @ te).T
    full[n_int:, n_int:] = ee
    return ProjectionCovariance(matrix=0.5 * (full + full.T), method=method.value, noise_px=float(np.sqrt(sigma2)),
                                n_views=n)


def _used_points(board: Board | PointTarget, views: Sequence[ViewResult]) -> tuple[list, list, list]:
    objs, imgs, poses = [], [], []
    for v in views:
        if not v.used or v.cam_from_board is None or v.corners_px is None or v.ids is None:
            continue
        keep = np.ones(len(v.ids), dtype=bool) if v.inlier is None else np.asarray(v.inlier, dtype=bool)
        ids = np.asarray(v.ids)[keep]
        rows = board.rows_of(ids) if isinstance(board, PointTarget) else ids  # a 3-D object's ids are its own
        objs.append(board.points_board[rows])
        imgs.append(np.asarray(v.corners_px, dtype=np.float64)[keep])
        poses.append(v.cam_from_board)
    return objs, imgs, poses


def covariance_of(calibration: MonoCalibration, *, method: FrameMethod | str = FrameMethod.MEAN_FRAMES,
                  noise_px: float | None = None) -> ProjectionCovariance:
    """:func:`covariance_from_points` from a calibration's record (its used views, corners and poses).

    Raises
    ------
    InputError
        If the record holds fewer than 3 used views with their corners and poses.
    CalibrationError
        When the views do not determine the parameters.
    """
    calibration = camera_setup(calibration, "calibration").require_calibration()
    objs, imgs, poses = _used_points(calibration.board, calibration.views)
    if len(objs) < 3:
        raise InputError(f"the calibration record holds {len(objs)} used views with corners and poses; the "
                         "projection uncertainty needs at least 3")
    free, fix_aspect = free_parameters(calibration)
    return covariance_from_points(calibration.camera, objs, imgs, poses, free=free, fix_aspect=fix_aspect,
                                  method=method, noise_px=noise_px)


def _covariance_required(camera: CameraModel, name: str) -> ProjectionCovariance:
    if camera.covariance is None:
        raise InputError(
            f"{name}: this camera carries no calibration record, so its projection uncertainty is unknown (it was "
            "imported, typed in or changed after calibration); calibrate it with `epipolar calibrate` and load that "
            "camera file")
    return camera.covariance


def _distance(distance_m: float | None) -> float | None:
    return None if distance_m is None else check_real(distance_m, "distance_m", low=0.0, low_open=True)


def projection_jacobian(camera: CameraModel, pixels: ArrayLike, *,
                        distance_m: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """d q⁺ / d (θ, ω, τ) at each pixel: the sensitivity of the projection of the world point seen there.

    Parameters
    ----------
    camera : CameraModel
    pixels : (N, 2) array_like
    distance_m : float, optional
        Distance of the world point along its ray, metres; None: at infinity (the
        translation then does not matter).

    Returns
    -------
    J : (N, 2, n) ndarray
        Columns in :func:`parameter_names` order; NaN rows where the model maps no ray to the pixel.
    ok : (N,) bool ndarray
        Pixels in the model's field (:func:`unproject_in_field`).
    """
    camera = camera_model(camera)
    px = as_points(pixels, dim=2, name="pixels")
    d = _distance(distance_m)
    n_int = 4 + camera.model.n_dist
    out = np.full((len(px), 2, n_int + 6), np.nan)
    ok = np.zeros(len(px), dtype=bool)
    for start in range(0, len(px), _CHUNK):
        q = px[start : start + _CHUNK]
        rays, good = unproject_in_field(camera, q)
        pts = np.where(good[:, None], rays, 0.0) * (d if d is not None else 1.0)
        pts[~good, 2] = 1.0
        back, J_int, J_p = forward_with_jacobian(camera, pts)
        n = len(q)
        J_w = np.matmul(J_p.reshape(n, 2, 3), -_skew(pts)).reshape(2 * n, 3)
        J = np.concatenate([J_int, J_w, J_p], axis=1).reshape(n, 2, n_int + 6)
        if d is None:
            J[:, :, n_int + 3 :] = 0.0
        J[~good] = np.nan
        out[start : start + len(q)] = J
        ok[start : start + len(q)] = good
    return out, ok


def projection_covariance(camera: CameraLike, pixels: ArrayLike, *, distance_m: float | None = None) -> np.ndarray:
    """The 2x2 covariance of the projection of the world point seen at each pixel.

    Parameters
    ----------
    camera : CameraModel or MonoCalibration
        What :func:`epipolar.load_camera` returns for a calibrated camera file.
    pixels : (N, 2) array_like
    distance_m : float, optional
        Distance of the world points along their rays, metres; default: at infinity.

    Returns
    -------
    (N, 2, 2) ndarray
        Pixels²; NaN where the lens does not see the pixel.

    Raises
    ------
    InputError
        A camera without a calibration record (imported, typed in), bad pixels or distance.
    """
    camera = camera_model(camera)
    C = _covariance_required(camera, "camera").matrix
    J, _ = projection_jacobian(camera, pixels, distance_m=distance_m)
    return _sandwich(J, C)


def _sandwich(J: np.ndarray, C: np.ndarray) -> np.ndarray:
    """J C Jᵀ for (N, 2, n) Jacobians: (N, 2, 2), by one matrix product and three row sums."""
    JC = (J.reshape(-1, J.shape[2]) @ C).reshape(J.shape)
    out = np.empty((len(J), 2, 2))
    out[:, 0, 0] = np.sum(JC[:, 0] * J[:, 0], axis=1)
    out[:, 1, 1] = np.sum(JC[:, 1] * J[:, 1], axis=1)
    out[:, 0, 1] = out[:, 1, 0] = np.sum(JC[:, 0] * J[:, 1], axis=1)
    return out


def worst_direction(cov: np.ndarray) -> np.ndarray:
    """Worst-direction standard deviation (square root of the larger eigenvalue) of (..., 2, 2) covariances."""
    a, b, c = cov[..., 0, 0], cov[..., 0, 1], cov[..., 1, 1]
    return np.sqrt(np.clip((a + c) / 2 + np.sqrt((a - c) ** 2 / 4 + b * b), 0.0, None))


def projection_uncertainty(camera: CameraLike, pixels: ArrayLike, *, distance_m: float | None = None) -> np.ndarray:
    """How far off the projection of the world point seen at each pixel may be: one standard deviation.

    The world point is the one seen at the pixel (at ``distance_m`` along its ray, or at
    infinity), held fixed to the calibration boards; its projection moves with the
    calibration's noise in the intrinsics and in the boards' poses (see the module text).
    The figure is the worst-direction standard deviation, pixels (mrcal's
    ``worstdirection-stdev``); :func:`projection_covariance` gives the whole 2x2 matrix.

    Parameters
    ----------
    camera : CameraModel or MonoCalibration
        What :func:`epipolar.load_camera` returns for a calibrated camera file.
    pixels : (N, 2) array_like
        Pixel coordinates (x, y).
    distance_m : float, optional
        Distance of the world points, metres; default: at infinity.

    Returns
    -------
    (N,) ndarray
        Pixels; NaN where the lens does not see the pixel.

    Raises
    ------
    InputError
        A camera without a calibration record (imported, typed in), bad pixels or distance.

    Examples
    --------
    >>> cam = epipolar.load_camera("camera.json")  # doctest: +SKIP
    >>> epipolar.projection_uncertainty(cam, [[640, 480], [20, 20]])  # doctest: +SKIP
    array([0.04, 0.61])
    """
    return worst_direction(projection_covariance(camera, pixels, distance_m=distance_m))


def covariance_after_rotation(camera: CameraLike, pixels: ArrayLike, *, fit_cells: tuple[int, int] = (32, 24)) -> np.ndarray:
    """The 2x2 covariance (at infinity) of the projection error that is left once the rotation that best
    explains the error over the whole image is taken out.

    A rotation of the camera against the world moves every pixel as a rotation field; where
    something downstream estimates that rotation itself (a stereo rig's relative rotation, a
    camera's pose), only the rest of the error matters. The rotation is the weighted least
    squares fit over a grid of ``fit_cells`` (weights: the inverse projection variance), so
    the boards' frame drops out entirely and what is left is the error of the lens model's
    shape.

    Parameters
    ----------
    camera : CameraModel or MonoCalibration
    pixels : (N, 2) array_like
    fit_cells : (int, int)

    Returns
    -------
    (N, 2, 2) ndarray
        Pixels².

    Raises
    ------
    InputError
        A camera without a calibration record, or bad pixels.
    """
    camera = camera_model(camera)
    covariance = _covariance_required(camera, "camera")
    C, n_int = covariance.matrix, covariance.n_intrinsics
    x, y = cell_centres(camera.image_size, fit_cells)
    gx, gy = np.meshgrid(x, y)
    J_g, ok = projection_jacobian(camera, np.column_stack([gx.ravel(), gy.ravel()]))
    J_g = J_g[ok]
    var = np.trace(_sandwich(J_g, C), axis1=1, axis2=2)
    w = np.repeat(1.0 / np.clip(var, 1e-300, None), 2)
    G = J_g[:, :, n_int : n_int + 3].reshape(-1, 3)
    GtW = G.T * w
    rotation = np.linalg.lstsq(GtW @ G, GtW @ J_g.reshape(-1, J_g.shape[2]), rcond=None)[0]  # d ω̂ / d b (3, n)
    J_q, _ = projection_jacobian(camera, pixels)
    M = J_q - np.einsum("nik,kp->nip", J_q[:, :, n_int : n_int + 3], rotation)
    return _sandwich(M, C)


def uncertainty_map(camera: CameraLike, *, cells: tuple[int, int] = DEFAULT_CELLS, distance_m: float | None = None,
                    region: UseRegion | None = None) -> UncertaintyMap:
    """Projection uncertainty at the centres of a grid of cells over the image, with its figures, computed once.

    The figures (median, 95th percentile, worst, centre, the four exact corners, the share
    outside the model's field) are those of ``region``: the whole image by default. Every
    verdict, report, plot title and summary reads them from the result.

    Parameters
    ----------
    camera : CameraModel or MonoCalibration
    cells : (int, int)
        Columns and rows (16x12 in camera files; finer for figures).
    distance_m : float, optional
        The working distance, metres; default: at infinity.
    region : UseRegion, optional
        The part of the image the camera will be used in (``--use-region``).

    Returns
    -------
    UncertaintyMap

    Raises
    ------
    InputError
        A camera without a calibration record, bad cells, or a region outside the image.
    """
    camera = camera_model(camera)
    _covariance_required(camera, "camera")
    if not (isinstance(cells, (tuple, list)) and len(cells) == 2):
        raise InputError(f"cells: expected (columns, rows), got {cells!r}")
    cols = check_int(cells[0], "cells", low=1, high=4096)
    rows = check_int(cells[1], "cells", low=1, high=4096)
    size = camera.image_size
    whole = UseRegion.whole(size)
    if region is not None and not isinstance(region, UseRegion):
        raise InputError(f"region: expected a UseRegion, got {type(region).__name__}")
    use = whole if region is None else region.check_inside(size)
    x, y = cell_centres(size, (cols, rows))
    gx, gy = np.meshgrid(x, y)
    image_cells = np.column_stack([gx.ravel(), gy.ravel()])
    if use == whole:
        rx, ry, region_cells = x, y, image_cells
    else:
        rx, ry = use.grid((cols, rows))
        mx, my = np.meshgrid(rx, ry)
        region_cells = np.column_stack([mx.ravel(), my.ravel()])
    corners, centre = use.corners_px, use.centre_px.reshape(1, 2)
    circle = camera.image_circle
    if circle is not None:  # a corner in the dark stands for the point of the lit disc nearest it
        corners = ImageCircle(circle.centre_px, max(circle.radius_px - 0.5, 0.5)).nearest_inside(corners)
    queries = [image_cells, corners, centre] + ([] if use == whole else [region_cells])
    sig = projection_uncertainty(camera, np.vstack(queries), distance_m=distance_m)
    if circle is not None:  # the lens lights no pixel outside its image circle: nothing to judge there
        sig = np.where(circle.contains(np.vstack(queries)), sig, np.nan)
    n_img = len(image_cells)
    grid = sig[:n_img].reshape(rows, cols)
    corner_sig = sig[n_img : n_img + 4]
    centre_sig = float(sig[n_img + 4])
    region_sig = grid.ravel() if use == whole else sig[n_img + 5 :]
    finite = region_sig[np.isfinite(region_sig)]
    candidates = np.concatenate([region_sig, corner_sig])
    where = np.vstack([region_cells, corners])
    if finite.size == 0:
        med = p95 = worst = float("nan")
        at = centre[0]
    else:
        med, p95 = float(np.median(finite)), float(np.percentile(finite, 95))
        k = int(np.nanargmax(candidates))
        worst, at = float(candidates[k]), where[k]
    outside, outside_where, dark = _outside(camera, use, (cols, rows))
    return UncertaintyMap(image_size=size, sigma_px=grid, distance_m=_distance(distance_m), median_px=med,
                          p95_px=p95, worst_px=worst, worst_at_px=at, centre_px=centre_sig,
                          region=None if use == whole else use, corner_sigma_px=corner_sig,
                          outside_fraction=outside, outside_where=outside_where, image_circle=circle,
                          dark_fraction=dark)


def _outside(camera: CameraModel, region: UseRegion, cells: tuple[int, int]) -> tuple[float, str, float]:
    """Share of ``region`` outside the model's field (a grid four times finer than ``cells``), where, in words,
    and the share of the region outside the lens's image circle (0 without one).

    With an image circle, the share outside the field is of the part of the region the lens lights."""
    fx, fy = region.grid((4 * cells[0], 4 * cells[1]))
    gx, gy = np.meshgrid(fx, fy)
    samples = np.column_stack([gx.ravel(), gy.ravel()])
    _, ok = unproject_in_field(camera, samples)
    _, corner_ok = unproject_in_field(camera, region.corners_px)
    circle = camera.image_circle
    lit = np.ones(len(samples), dtype=bool) if circle is None else circle.contains(samples)
    corner_lit = np.ones(4, dtype=bool) if circle is None else circle.contains(region.corners_px)
    dark = float(1.0 - np.mean(lit))
    if not lit.any():
        return 0.0, "", dark
    ok |= ~lit  # dark pixels: no fault of the model
    corner_ok |= ~corner_lit
    share = float(np.sum(~ok) / np.sum(lit))
    if share == 0.0 and corner_ok.all():
        return 0.0, "", dark
    # where: the corner regions (a fifth of width and height), else the edges, else the middle
    u = (gx.ravel() - region.x0) / max(region.x1 - region.x0, 1e-9)
    v = (gy.ravel() - region.y0) / max(region.y1 - region.y0, 1e-9)
    names = []
    for name, (cu, cv) in zip(CORNER_NAMES, ((0, 0), (1, 0), (0, 1), (1, 1))):
        inside = ((u < 0.2) if cu == 0 else (u > 0.8)) & ((v < 0.2) if cv == 0 else (v > 0.8))
        if np.any(~ok & inside) or not corner_ok[CORNER_NAMES.index(name)]:
            names.append(name)
    in_corners = ((u < 0.2) | (u > 0.8)) & ((v < 0.2) | (v > 0.8))
    rest = np.any(~ok & ~in_corners)
    if len(names) == 4:
        text = "all four corners"
    elif names:
        text = "the " + " and ".join([", ".join(names[:-1]), names[-1]] if len(names) > 1 else names) + \
            (" corner" if len(names) == 1 else " corners")
    else:
        text = ""
    if rest:
        text = (text + " and " if text else "") + "along the edges"
    # exact corners outside a grid that is all inside: the share is below one sample's
    return (share if share > 0 else 0.5 / gx.size), text, dark


def board_frame_motion(calibration: MonoCalibration, cam_from_board_other: Sequence[Pose], *,
                       method: FrameMethod | str = FrameMethod.MEAN_FRAMES) -> Pose:
    """The rigid motion from another estimate's camera frame to this calibration's, as the boards imply it.

    For each used view, ``cam_from_board (this) @ cam_from_board_other⁻¹`` is that view's
    idea of the motion; they are averaged as ``method`` weighs them. With the true board
    poses of a synthetic set this is how the calibration's camera frame sits against the
    true camera frame, so ``project(this, motion @ p_true)`` against the true pixel is the
    actual projection error that :func:`projection_uncertainty` predicts.

    Parameters
    ----------
    calibration : MonoCalibration
    cam_from_board_other : sequence of Pose
        One per used view of ``calibration`` (in the order of ``calibration.used_views``).
    method : FrameMethod

    Returns
    -------
    Pose
        ``this_cam_from_other_cam``.

    Raises
    ------
    InputError
        When the number of poses does not match the used views.
    """
    method = FrameMethod(method)
    objs, _, poses = _used_points(calibration.board, calibration.views)
    if len(cam_from_board_other) != len(poses):
        raise InputError(f"cam_from_board_other: expected one pose per used view ({len(poses)}), got "
                         f"{len(cam_from_board_other)}")
    eps, weights = [], []
    for obj, pose, other in zip(objs, poses, cam_from_board_other):
        rel = pose @ other.inverse()
        eps.append(np.concatenate([rel.rvec.reshape(3), rel.t]))
        if method is FrameMethod.CROSS_REPROJECTION:
            _, _, J_left = view_jacobian(calibration.camera, obj, pose)
            weights.append(J_left.T @ J_left)
        else:
            weights.append(np.eye(6))
    mean = np.linalg.solve(sum(weights), sum(W @ e for W, e in zip(weights, eps)))
    return Pose.from_rvec_tvec(mean[:3], mean[3:])
