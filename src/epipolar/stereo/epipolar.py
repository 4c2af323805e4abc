"""Epipolar distances: how far each point lies from the epipolar line (or plane) of its partner.

One definition serves the stereo calibration's figures, the report's histograms and the
tracker's gate, for every lens model:

- pinhole models: the distance, in undistorted pixels, of a point from the epipolar line
  ``F @ u`` of its partner;
- fisheye: the angle between a point's ray and the epipolar plane of its partner, times
  the focal length (undistorted pixels of a fisheye grow without bound towards 90°, so a
  line distance there would mean nothing).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from epipolar.stereo.rig import StereoRig

__all__ = ["epipolar_distances", "epipolar_distances_normalized"]


def epipolar_distances_normalized(rig: StereoRig, left_xy_n: ArrayLike, right_xy_n: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Epipolar distances of matched points given in normalised coordinates, pixels.

    Parameters
    ----------
    rig : StereoRig
    left_xy_n, right_xy_n : (N, 2) array_like
        Normalised (undistorted) coordinates of the same N points in the two cameras
        (:meth:`CameraModel.normalize`).

    Returns
    -------
    right_px : (N,) ndarray
        Distance of each right point from the epipolar line (plane) of its left partner,
        in the right camera's pixels.
    left_px : (N,) ndarray
        Distance of each left point from the epipolar line (plane) of its right partner,
        in the left camera's pixels.
    """
    xl = np.asarray(left_xy_n, dtype=np.float64).reshape(-1, 2)
    xr = np.asarray(right_xy_n, dtype=np.float64).reshape(-1, 2)
    hl = np.column_stack([xl, np.ones(len(xl))])
    hr = np.column_stack([xr, np.ones(len(xr))])
    if rig.left.is_fisheye:
        E = rig.E
        rl = hl / np.linalg.norm(hl, axis=1, keepdims=True)
        rr = hr / np.linalg.norm(hr, axis=1, keepdims=True)
        n_r = rl @ E.T
        n_l = rr @ E
        ang_r = np.arcsin(np.clip(np.abs(np.sum(rr * n_r, axis=1)) / np.linalg.norm(n_r, axis=1), 0, 1))
        ang_l = np.arcsin(np.clip(np.abs(np.sum(rl * n_l, axis=1)) / np.linalg.norm(n_l, axis=1), 0, 1))
        f_l = math.sqrt(rig.left.fx * rig.left.fy)
        f_r = math.sqrt(rig.right.fx * rig.right.fy)
        return ang_r * f_r, ang_l * f_l
    F = rig.F
    ul, ur = hl @ rig.left.K.T, hr @ rig.right.K.T
    line_r = ul @ F.T
    line_l = ur @ F
    d_r = np.abs(np.sum(ur * line_r, axis=1)) / np.hypot(line_r[:, 0], line_r[:, 1])
    d_l = np.abs(np.sum(ul * line_l, axis=1)) / np.hypot(line_l[:, 0], line_l[:, 1])
    return d_r, d_l


def epipolar_distances(rig: StereoRig, left_px: ArrayLike, right_px: ArrayLike) -> np.ndarray:
    """Distances (2N,) of each point to its partner's epipolar line, both images, pixels.

    Parameters
    ----------
    rig : StereoRig
    left_px, right_px : (N, 2) array_like
        Raw (distorted) pixels of the same N points in the left and right images.

    Returns
    -------
    (2N,) ndarray
        The N right-image distances, then the N left-image distances
        (see :func:`epipolar_distances_normalized`).
    """
    d_r, d_l = epipolar_distances_normalized(rig, rig.left.normalize(left_px), rig.right.normalize(right_px))
    return np.concatenate([d_r, d_l])
