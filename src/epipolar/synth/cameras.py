"""The demo camera and rig: realistic intrinsics and distortion for every lens model, known exactly.
"""

from __future__ import annotations

import math

import numpy as np

from epipolar.core.camera import CameraModel, ImageSize, LensModel
from epipolar.core.geometry import Pose, rotation_about
from epipolar.stereo.rig import StereoRig
from epipolar.synth.options import check_number, check_type

__all__ = ["demo_camera", "demo_rig"]


def demo_camera(model: LensModel | str = LensModel.STANDARD, *,
                image_size: ImageSize = ImageSize(1280, 960)) -> CameraModel:
    """A realistic camera of the given lens model, for demos and tests.

    Parameters
    ----------
    model : LensModel or str
        ``standard`` (a typical machine-vision lens with barrel distortion), ``rational``,
        ``thin-prism`` and ``tilted`` (the same lens with those models' extra terms),
        ``fisheye`` (Kannala-Brandt, about 170 degrees across the image width; the image
        corners lie outside its field).
    image_size : ImageSize
        Image size; focal lengths and principal point scale with the width.

    Returns
    -------
    CameraModel

    Raises
    ------
    InputError
        If ``model`` or ``image_size`` is not valid.
    """
    model = LensModel.parse(model) if not isinstance(model, LensModel) else model
    check_type(image_size, ImageSize, "image_size")
    w, h = image_size.cv
    scale = w / 1280
    if model is LensModel.FISHEYE:
        f = 1.05 * w / np.pi  # r = f * theta_d: theta_d = pi/2 about 15 px inside the side edges
        K = np.array([[f, 0.0, (w - 1) / 2 + 2.0 * scale], [0.0, f * 1.001, (h - 1) / 2 - 1.5 * scale], [0, 0, 1]])
        return CameraModel(image_size, model, K, np.array([0.02, -0.01, 0.003, -0.0005]))
    K = np.array([[1000.0 * scale, 0.0, (w - 1) / 2 + 7.0 * scale],
                  [0.0, 999.0 * scale, (h - 1) / 2 - 5.0 * scale], [0, 0, 1]])
    dist = {
        LensModel.STANDARD: [-0.28, 0.09, 4e-4, -3e-4, -0.012],
        # (1 + k1 r^2 + k2 r^4 + k3 r^6) / (1 + k4 r^2 + k5 r^4 + k6 r^6): barrel, like the above
        LensModel.RATIONAL: [0.45, -0.08, 4e-4, -3e-4, 0.005, 0.74, 0.02, 0.004],
        LensModel.THIN_PRISM: [0.45, -0.08, 4e-4, -3e-4, 0.005, 0.74, 0.02, 0.004, 1e-3, -2e-4, -6e-4, 1e-4],
        LensModel.TILTED: [0.45, -0.08, 4e-4, -3e-4, 0.005, 0.74, 0.02, 0.004, 1e-3, -2e-4, -6e-4, 1e-4,
                           0.004, -0.003],
    }[model]
    return CameraModel(image_size, model, K, np.array(dist))


# The demo rig's right camera: a lens of the same make with its own small differences.
_RIGHT_FOCAL_FACTOR = (1.006, 1.0055)  # fx, fy relative to the left camera

_RIGHT_CENTRE_SHIFT_PX = (-6.0, 4.0)  # cx, cy shift at 1280 px width

_RIGHT_DIST = {
    LensModel.STANDARD: [-0.27, 0.085, -2e-4, 5e-4, -0.010],
    LensModel.FISHEYE: [0.018, -0.008, 0.0025, -0.0004],
}

_RIG_ROTATION_AXIS = (0.3, -0.8, 0.5)  # right_from_left rotation axis (normalised), a mix of all three

_RIG_ROTATION_DEG = 1.0

_RIG_CENTRE_DIRECTION = (1.0, 0.015, -0.01)  # right camera centre in the left frame (normalised)


def demo_rig(model: LensModel | str = LensModel.STANDARD, *, image_size: ImageSize = ImageSize(1280, 960),
             baseline_m: float = 0.12) -> StereoRig:
    """A realistic stereo rig of two different cameras, for demos and tests.

    The left camera is :func:`demo_camera`. The right one has focal lengths 0.6 % and
    0.55 % longer, a principal point moved by (-6, +4) px (at 1280 px width) and its own
    distortion coefficients. It sits ``baseline_m`` to the right of the left camera (with
    a slight drop and step back: 1.5 % and 1 % of the baseline), rotated by 1.0° about an
    axis mixing x, y and z, so ``right_from_left.t`` has a negative x component
    (``docs/conventions.md``) and rectification has real work to do.

    Parameters
    ----------
    model : LensModel or str
        Lens model of both cameras.
    image_size : ImageSize
        Image size of both cameras.
    baseline_m : float
        Distance between the optical centres, metres.

    Returns
    -------
    StereoRig

    Raises
    ------
    InputError
        If ``model``, ``image_size`` or ``baseline_m`` is not valid.
    """
    left = demo_camera(model, image_size=image_size)
    baseline_m = check_number(baseline_m, "baseline_m", low=0.0, low_open=True)
    scale = image_size.width / 1280
    K = left.K.copy()
    K[0, 0] *= _RIGHT_FOCAL_FACTOR[0]
    K[1, 1] *= _RIGHT_FOCAL_FACTOR[1]
    K[0, 2] += _RIGHT_CENTRE_SHIFT_PX[0] * scale
    K[1, 2] += _RIGHT_CENTRE_SHIFT_PX[1] * scale
    if left.model in _RIGHT_DIST:
        dist = np.array(_RIGHT_DIST[left.model])
    else:  # the rational family: each coefficient a few per cent off, its own decentring
        factors = 1.0 + 0.03 * (-1.0) ** np.arange(left.dist.size)
        dist = left.dist * factors
        dist[2:4] = [-2e-4, 5e-4]
    right = CameraModel(image_size, left.model, K, dist)
    R = rotation_about(_RIG_ROTATION_AXIS, math.radians(_RIG_ROTATION_DEG))
    direction = np.asarray(_RIG_CENTRE_DIRECTION) / np.linalg.norm(_RIG_CENTRE_DIRECTION)
    centre_right_in_left = baseline_m * direction
    return StereoRig(left, right, Pose(R, -R @ centre_right_in_left))
