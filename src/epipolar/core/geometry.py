"""Poses, rotations and small geometric helpers (pure NumPy + OpenCV's Rodrigues).

Poses follow ``docs/conventions.md``: ``cam_from_board`` maps board points into the camera.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike

from epipolar.core.errors import InputError

__all__ = ["as_points", "cross_matrix", "is_rotation", "look_at", "Pose", "relative_pose_jacobian", "rotation_about",
           "rotation_to", "tilt_angle"]


def as_points(points: ArrayLike, *, dim: int, name: str) -> np.ndarray:
    """Coerce ``points`` to a float64 ``(N, dim)`` array or raise an InputError naming it."""
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim == 1 and arr.size == dim:
        arr = arr.reshape(1, dim)
    if arr.ndim == 3 and arr.shape[1] == 1:  # OpenCV's (N, 1, dim)
        arr = arr.reshape(-1, arr.shape[2])
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise InputError(f"{name}: expected an (N, {dim}) array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: contains NaN or infinite values")
    return arr


def is_rotation(R: np.ndarray, *, atol: float = 1e-6) -> bool:
    """Whether ``R`` is a 3x3 rotation matrix: finite, ``R @ R.T = I`` within ``atol``, ``det(R) > 0``.

    Entries beyond ±1 are refused before any product, so a hostile 1e300 overflows nothing.
    """
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)) or np.max(np.abs(R)) > 1.0 + atol:
        return False
    return bool(np.allclose(R @ R.T, np.eye(3), atol=atol) and np.linalg.det(R) > 0)


@dataclass(frozen=True)
class Pose:
    """A rigid transform ``a_from_b``: ``p_a = R @ p_b + t``.

    Attributes
    ----------
    R : (3, 3) ndarray
        Rotation matrix.
    t : (3,) ndarray
        Translation, metres.
    """

    R: np.ndarray
    t: np.ndarray

    def __post_init__(self) -> None:
        R = np.asarray(self.R, dtype=np.float64).reshape(3, 3)
        t = np.asarray(self.t, dtype=np.float64).reshape(3)
        if not is_rotation(R):
            raise InputError("Pose.R: not a rotation matrix (R @ R.T != I or det(R) < 0)")
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "t", t)

    @classmethod
    def identity(cls) -> Pose:
        return cls(np.eye(3), np.zeros(3))

    @classmethod
    def from_rvec_tvec(cls, rvec: ArrayLike, tvec: ArrayLike) -> Pose:
        """From OpenCV's Rodrigues vector and translation."""
        R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))
        return cls(R, np.asarray(tvec, dtype=np.float64).reshape(3))

    @property
    def rvec(self) -> np.ndarray:
        """The rotation as a Rodrigues vector, (3,), radians."""
        return np.asarray(cv2.Rodrigues(self.R)[0]).reshape(3)

    @property
    def angle(self) -> float:
        """Rotation angle, radians."""
        return float(np.linalg.norm(self.rvec))

    def inverse(self) -> Pose:
        """``b_from_a`` from ``a_from_b``."""
        return Pose(self.R.T, -self.R.T @ self.t)

    def __matmul__(self, other: Pose) -> Pose:
        """Compose: ``(a_from_b @ b_from_c) == a_from_c``."""
        return Pose(self.R @ other.R, self.R @ other.t + self.t)

    def adjoint(self) -> np.ndarray:
        """(6, 6): a small motion ``(ω, τ)`` of frame ``b`` (``p_b + ω × p_b + τ``) as the same motion seen in
        frame ``a``: ``(R ω, R τ + t × R ω)``, for ``a_from_b = (R, t)``.

        A point that moves by ``ω × p_b + τ`` in ``b`` moves by ``R (ω × p_b + τ)`` in ``a``, which is
        ``R ω × p_a + R τ + t × R ω`` with ``p_a = R p_b + t``.
        """
        out = np.zeros((6, 6))
        out[:3, :3] = out[3:, 3:] = self.R
        out[3:, :3] = cross_matrix(self.t) @ self.R
        return out

    def apply(self, points_b: ArrayLike) -> np.ndarray:
        """Map (N, 3) points from frame b to frame a."""
        pts = as_points(points_b, dim=3, name="points_b")
        return np.asarray(pts @ self.R.T + self.t)

    def to_dict(self) -> dict[str, list[Any]]:
        return {"R": self.R.tolist(), "t": self.t.tolist()}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Pose:
        return cls(np.asarray(data["R"], dtype=np.float64), np.asarray(data["t"], dtype=np.float64))


def rotation_about(axis: ArrayLike, angle: float) -> np.ndarray:
    """Rotation matrix of ``angle`` radians about ``axis`` (3,)."""
    axis = np.asarray(axis, dtype=np.float64).reshape(3)
    axis = axis / np.linalg.norm(axis)
    return np.asarray(cv2.Rodrigues(axis * angle)[0])


def rotation_to(direction: ArrayLike) -> np.ndarray:
    """The smallest rotation taking +z to ``direction`` (3,), any non-zero length.

    For ``direction`` along -z every axis in the x-y plane is as short; the half turn about x is taken.

    Raises
    ------
    InputError
        A direction that is zero or not finite.

    Examples
    --------
    >>> bool(np.allclose(rotation_to([0.0, 0.0, -2.0]) @ [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]))
    True
    """
    d = np.asarray(direction, dtype=np.float64).reshape(3)
    norm = float(np.linalg.norm(d))
    if not (math.isfinite(norm) and norm > 0):
        raise InputError(f"direction: expected a non-zero finite vector, got {d.tolist()}")
    d = d / norm
    axis = np.cross([0.0, 0.0, 1.0], d)
    s = float(np.linalg.norm(axis))
    if s < 1e-12:
        return np.eye(3) if d[2] > 0 else np.diag([1.0, -1.0, -1.0])
    return rotation_about(axis, math.atan2(s, float(d[2])))


def look_at(eye: ArrayLike, target: ArrayLike, *, up: ArrayLike = (0.0, -1.0, 0.0)) -> Pose:
    """``world_from_cam`` for a camera at ``eye`` looking at ``target`` (z forward, y down).

    ``up`` is the world direction that should appear up in the image.
    """
    centre = np.asarray(eye, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - centre
    z /= np.linalg.norm(z)
    x = np.cross(-np.asarray(up, dtype=np.float64), z)
    if np.linalg.norm(x) < 1e-9:
        raise InputError("up: the view direction is parallel to 'up'; give another up vector")
    x /= np.linalg.norm(x)
    y = np.asarray(np.cross(z, x))
    return Pose(np.column_stack([x, y, z]), centre)


def tilt_angle(cam_from_board: Pose) -> float:
    """Angle between the board normal and the camera's optical axis, radians (0 = frontoparallel)."""
    normal_cam = cam_from_board.R[:, 2]
    return float(np.arccos(np.clip(abs(normal_cam[2]), 0.0, 1.0)))


def cross_matrix(v: np.ndarray) -> np.ndarray:
    """``[v]×``, the 3x3 matrix of the cross product with ``v``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def relative_pose_jacobian(a_from_ref: Pose, b_from_ref: Pose) -> np.ndarray:
    """d (b_from_a) / d (a_from_ref, b_from_ref), analytically: (6, 12).

    Each pose is perturbed as the bundle adjustment perturbs it, a rotation ``ω`` applied on
    the left and the translation added: ``(exp(ω) R, t + τ)``; the relative pose
    ``b_from_a = b_from_ref · a_from_ref⁻¹`` (``R = R_b R_aᵀ``, ``t = t_b − R t_a``) moves by

    - ``ω_ba = ω_b − R ω_a``
    - ``τ_ba = τ_b − R τ_a + [R t_a]× ω_b − R [t_a]× ω_a``

    to first order, in the same parametrisation (rows: ω, τ of ``b_from_a``; columns: ω_a,
    τ_a, ω_b, τ_b). A finite difference through ``cv2.Rodrigues`` cannot stand in for it: a
    rotation below 1e-5 rad comes back from OpenCV as exactly zero, and every rotation σ
    came out 0.
    """
    R = b_from_ref.R @ a_from_ref.R.T
    t_a = a_from_ref.t
    cross = cross_matrix
    J = np.zeros((6, 12))
    J[0:3, 0:3] = -R
    J[0:3, 6:9] = np.eye(3)
    J[3:6, 0:3] = -R @ cross(t_a)
    J[3:6, 3:6] = -R
    J[3:6, 6:9] = cross(R @ t_a)
    J[3:6, 9:12] = np.eye(3)
    return J
