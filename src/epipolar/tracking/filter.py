"""A constant-velocity Kalman filter for a 3-D position.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from epipolar.core.errors import InputError

__all__ = ["ConstantVelocityFilter"]


# Filter
class ConstantVelocityFilter:
    """A Kalman filter of position and velocity in 3-D with white (piecewise constant) acceleration.

    Parameters
    ----------
    accel_sigma_m_s2 : float
        Standard deviation of the acceleration per step, m/s²: how much the object may
        change its velocity (a thrown ball ~ 5, a swung bat more).
    initial_speed_sigma_m_s : float
        Standard deviation of the velocity when a track starts, m/s.
    """

    def __init__(self, *, accel_sigma_m_s2: float = 6.0, initial_speed_sigma_m_s: float = 2.0) -> None:
        self.accel_sigma_m_s2 = float(accel_sigma_m_s2)
        self.initial_speed_sigma_m_s = float(initial_speed_sigma_m_s)
        self.x = np.zeros(6)
        self.P = np.eye(6)
        self.time_s: float | None = None

    @property
    def active(self) -> bool:
        return self.time_s is not None

    def reset(self) -> None:
        self.time_s = None

    def start(self, position_m: ArrayLike, covariance_m2: ArrayLike, time_s: float) -> None:
        """Start a track at a measured position (velocity zero, uncertain)."""
        self.x = np.concatenate([np.asarray(position_m, dtype=np.float64), np.zeros(3)])
        self.P = np.zeros((6, 6))
        self.P[:3, :3] = covariance_m2
        self.P[3:, 3:] = np.eye(3) * self.initial_speed_sigma_m_s**2
        self.time_s = float(time_s)

    def _transition(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        F = np.eye(6)
        F[:3, 3:] = np.eye(3) * dt
        g = np.concatenate([np.full(3, 0.5 * dt * dt), np.full(3, dt)])
        Q = np.zeros((6, 6))
        for k in range(3):
            idx = [k, k + 3]
            Q[np.ix_(idx, idx)] = np.outer(g[idx], g[idx]) * self.accel_sigma_m_s2**2
        return F, Q

    def predict(self, time_s: float) -> tuple[np.ndarray, np.ndarray]:
        """The predicted state and covariance at ``time_s`` (the filter is not changed)."""
        if self.time_s is None:
            raise InputError("ConstantVelocityFilter.predict: the filter has not been started")
        F, Q = self._transition(max(0.0, float(time_s) - self.time_s))
        return F @ self.x, F @ self.P @ F.T + Q

    def update(self, position_m: ArrayLike, covariance_m2: ArrayLike, time_s: float) -> None:
        """Predict to ``time_s`` and take in a position measurement with its covariance."""
        x, P = self.predict(time_s)
        Hm = np.zeros((3, 6))
        Hm[:, :3] = np.eye(3)
        S = P[:3, :3] + covariance_m2
        K = P[:, :3] @ np.linalg.inv(S)
        self.x = x + K @ (np.asarray(position_m) - x[:3])
        I_KH = np.eye(6) - K @ Hm
        self.P = I_KH @ P @ I_KH.T + K @ covariance_m2 @ K.T  # Joseph form: stays symmetric, positive
        self.time_s = float(time_s)

    def coast(self, time_s: float) -> None:
        """Move to ``time_s`` without a measurement."""
        self.x, self.P = self.predict(time_s)
        self.time_s = float(time_s)
