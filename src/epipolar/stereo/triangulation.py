"""Triangulation of matched points with propagated covariance, for every lens model.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from epipolar.core.camera import CameraModel
from epipolar.core.errors import InputError
from epipolar.stereo.rig import StereoRig

__all__ = ["normalize_with_jacobian", "triangulate_normalized", "triangulate_points"]


# Triangulation
_DIFF_PX = 0.5  # step of the undistortion's numerical Jacobian, pixels


def normalize_with_jacobian(camera: CameraModel, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 2) normalised coordinates of (N, 2) pixels and (N, 2, 2) d(normalised)/d(pixel)."""
    n = len(pixels)
    h = _DIFF_PX
    probe = np.concatenate([pixels, pixels + [h, 0.0], pixels + [0.0, h], pixels - [h, 0.0], pixels - [0.0, h]])
    xy = camera.normalize(probe)
    centre = xy[:n]
    dx = (xy[n : 2 * n] - xy[3 * n : 4 * n]) / (2 * h)
    dy = (xy[2 * n : 3 * n] - xy[4 * n :]) / (2 * h)
    return centre, np.stack([dx, dy], axis=2)  # J[:, i, j] = d xy_i / d px_j


def _project_n(points: np.ndarray) -> np.ndarray:
    return points[:, :2] / points[:, 2:3]


def _linear_triangulation(R: np.ndarray, t: np.ndarray, xy_l: np.ndarray, xy_r: np.ndarray) -> np.ndarray:
    """DLT in normalised coordinates with P_left = [I | 0], P_right = [R | t]: (N, 3)."""
    P1 = np.hstack([np.eye(3), np.zeros((3, 1))])
    P2 = np.hstack([R, t.reshape(3, 1)])
    A = np.stack([
        xy_l[:, 0:1] * P1[2] - P1[0], xy_l[:, 1:2] * P1[2] - P1[1],
        xy_r[:, 0:1] * P2[2] - P2[0], xy_r[:, 1:2] * P2[2] - P2[1],
    ], axis=1)  # (N, 4, 4)
    _, _, vt = np.linalg.svd(A)
    X = vt[:, -1, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        return X[:, :3] / X[:, 3:4]


def _projection_jacobian(p: np.ndarray) -> np.ndarray:
    """(N, 2, 3) d(x/z, y/z)/d(x, y, z)."""
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    zero = np.zeros_like(z)
    return np.stack([np.stack([1 / z, zero, -x / z**2], axis=1), np.stack([zero, 1 / z, -y / z**2], axis=1)], axis=1)


def triangulate_points(rig: StereoRig, left_px: ArrayLike, right_px: ArrayLike, *, left_sigma_px: ArrayLike = 0.1,
                       right_sigma_px: ArrayLike = 0.1, iterations: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Triangulate matching raw pixels of a rig, with the covariance of each point.

    Parameters
    ----------
    rig : StereoRig
    left_px, right_px : (N, 2) array_like
        Raw (distorted) pixels of the same points in the left and the right image.
    left_sigma_px, right_sigma_px : float or (N,) array_like
        One standard deviation of each pixel position along each axis, pixels.
    iterations : int
        Gauss–Newton steps after the linear solution.

    Returns
    -------
    points_left : (N, 3) ndarray
        In the **left camera frame**, metres (NaN where the rays do not meet in front).
    covariance : (N, 3, 3) ndarray
        First-order covariance of each point, m².

    Raises
    ------
    InputError
        If the arrays do not match in shape.
    """
    from epipolar.core.geometry import as_points

    pl = as_points(left_px, dim=2, name="left_px")
    pr = as_points(right_px, dim=2, name="right_px")
    if len(pl) != len(pr):
        raise InputError(f"left_px and right_px: need the same number of points, got {len(pl)} and {len(pr)}")
    n = len(pl)
    if n == 0:
        return np.zeros((0, 3)), np.zeros((0, 3, 3))
    sl = np.broadcast_to(np.asarray(left_sigma_px, dtype=np.float64), (n,))
    sr = np.broadcast_to(np.asarray(right_sigma_px, dtype=np.float64), (n,))
    if np.any(~np.isfinite(sl) | (sl <= 0)) or np.any(~np.isfinite(sr) | (sr <= 0)):
        raise InputError("left_sigma_px, right_sigma_px: expected positive pixel standard deviations")
    xy_l, J_l = normalize_with_jacobian(rig.left, pl)
    xy_r, J_r = normalize_with_jacobian(rig.right, pr)
    return triangulate_normalized(rig, xy_l, J_l, sl, xy_r, J_r, sr, iterations)


def triangulate_normalized(rig: StereoRig, xy_l: np.ndarray, J_l: np.ndarray, sl: np.ndarray, xy_r: np.ndarray,
                           J_r: np.ndarray, sr: np.ndarray, iterations: int = 3) -> tuple[np.ndarray, np.ndarray]:
    R, t = rig.right_from_left.R, rig.right_from_left.t
    n = len(xy_l)
    # Measurement covariance in normalised coordinates: J diag(σ²) Jᵀ per camera.
    S = np.zeros((n, 4, 4))
    S[:, :2, :2] = np.einsum("nij,nkj->nik", J_l, J_l) * (sl**2)[:, None, None]
    S[:, 2:, 2:] = np.einsum("nij,nkj->nik", J_r, J_r) * (sr**2)[:, None, None]
    W = np.linalg.inv(S)
    m = np.concatenate([xy_l, xy_r], axis=1)  # (N, 4)
    X = _linear_triangulation(R, t, xy_l, xy_r)
    ok = np.all(np.isfinite(X), axis=1)
    X = np.where(ok[:, None], X, np.array([0.0, 0.0, 1.0]))
    for _ in range(max(0, int(iterations)) + 1):
        Xr = X @ R.T + t
        z_ok = (X[:, 2] > 1e-9) & (Xr[:, 2] > 1e-9)
        Xs = np.where(z_ok[:, None], X, np.array([0.0, 0.0, 1.0]))
        Xrs = np.where(z_ok[:, None], Xr, np.array([0.0, 0.0, 1.0]))
        pred = np.concatenate([_project_n(Xs), _project_n(Xrs)], axis=1)
        J = np.concatenate([_projection_jacobian(Xs), _projection_jacobian(Xrs) @ R], axis=1)  # (N, 4, 3)
        JtW = np.einsum("nki,nkl->nil", J, W)
        H = JtW @ J
        step = np.linalg.solve(H, np.einsum("nil,nl->ni", JtW, m - pred)[..., None])[..., 0]
        X = X + np.where(z_ok[:, None], step, 0.0)
    cov = np.linalg.inv(H)
    Xr = X @ R.T + t
    bad = ~ok | (X[:, 2] <= 0) | (Xr[:, 2] <= 0)
    X[bad] = np.nan
    cov[bad] = np.nan
    return X, cov
