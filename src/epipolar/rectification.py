"""Stereo rectification: result type (the functions follow in this module).

Conventions (docs/conventions.md): ``R1`` is ``rect_left_from_left`` and ``R2`` is
``rect_right_from_right`` (rotations of the camera frames into the rectified frames),
``P1``/``P2`` are the 3x4 projections of the rectified frames, ``Q`` is the 4x4
disparity-to-depth matrix in metres. They are OpenCV's ``stereoRectify`` outputs, kept
under OpenCV's names because every tool that reads them uses those names.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from .camera import ImageSize


class RectifyMethod(enum.StrEnum):
    """``bouguet``: calibrated (from the rig's R, t). ``hartley``: uncalibrated, from F."""

    BOUGUET = "bouguet"
    HARTLEY = "hartley"


@dataclass(frozen=True)
class Rectification:
    """How to warp a stereo pair so that matching points share a row (or a column).

    Attributes
    ----------
    method : RectifyMethod
    image_size : ImageSize
        Size of the rectified images.
    R1, R2 : (3, 3) ndarray
        ``rect_left_from_left`` and ``rect_right_from_right``.
    P1, P2 : (3, 4) ndarray
        Projection matrices of the rectified cameras, pixels and metres
        (``P2[0, 3] = -f · baseline_m`` for a horizontal rig).
    Q : (4, 4) ndarray
        Disparity-to-depth matrix: ``[x y d 1] -> [X Y Z W]``, metres.
    alpha : float
        OpenCV's free scaling (0: only valid pixels, 1: all source pixels).
    vertical : bool
        True when the rig is stacked vertically (matching points share a column).
    roi_left, roi_right : tuple of int
        ``(x, y, w, h)`` of the all-valid region in each rectified image.
    H1, H2 : (3, 3) ndarray or None
        Hartley only: homographies applied to the undistorted images.
    """

    method: RectifyMethod
    image_size: ImageSize
    R1: np.ndarray
    R2: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    Q: np.ndarray
    alpha: float = 0.0
    vertical: bool = False
    roi_left: tuple[int, int, int, int] = (0, 0, 0, 0)
    roi_right: tuple[int, int, int, int] = (0, 0, 0, 0)
    H1: np.ndarray | None = None
    H2: np.ndarray | None = None

    @property
    def focal_px(self) -> float:
        """Focal length of the rectified cameras, pixels."""
        return float(self.P1[0, 0])

    @property
    def baseline_m(self) -> float:
        """Distance between the rectified optical centres, metres (from P2)."""
        k = 1 if self.vertical else 0
        return float(abs(self.P2[k, 3] / self.P2[k, k]))


# =========================================================================================
# Calibrated (Bouguet) rectification and point mapping
# =========================================================================================

import cv2  # noqa: E402

from .camera import CameraModel  # noqa: E402
from .errors import InputError  # noqa: E402
from .geometry import as_points  # noqa: E402


def rectify_calibrated(rig, *, alpha: float = 0.0, image_size: ImageSize | None = None) -> Rectification:
    """Bouguet's rectification of a calibrated rig (``cv2.stereoRectify``, fisheye included).

    Parameters
    ----------
    rig : StereoRig
    alpha : float
        0 keeps only valid pixels, 1 keeps every source pixel (fisheye: OpenCV's balance).
    image_size : ImageSize, optional
        Size of the rectified images (default: the left camera's).

    Returns
    -------
    Rectification
        With ``vertical`` set when the baseline is mostly along y.

    Raises
    ------
    InputError
        If alpha is outside [0, 1], or the two cameras differ in model family or size.
    """
    if not 0.0 <= alpha <= 1.0:
        raise InputError(f"alpha: must be between 0 and 1, got {alpha}")
    left, right = rig.left, rig.right
    if left.image_size != right.image_size:
        raise InputError(f"the rig's cameras have different image sizes: left {left.image_size}, right {right.image_size}")
    if left.is_fisheye != right.is_fisheye:
        raise InputError("the rig mixes a fisheye and a pinhole camera; rectify them with the same model family")
    size = image_size or left.image_size
    R, T = rig.right_from_left.R, rig.right_from_left.t.reshape(3, 1)
    if left.is_fisheye:
        R1, R2, P1, P2, Q = cv2.fisheye.stereoRectify(
            left.K, left.dist.reshape(4, 1), right.K, right.dist.reshape(4, 1), left.image_size.cv, R, T,
            flags=cv2.CALIB_ZERO_DISPARITY, newImageSize=size.cv, balance=alpha, fov_scale=1.0)
        roi1 = roi2 = (0, 0, size.width, size.height)
    else:
        R1, R2, P1, P2, Q, roi1, roi2 = cv2.stereoRectify(
            left.K, left.dist, right.K, right.dist, left.image_size.cv, R, T,
            flags=cv2.CALIB_ZERO_DISPARITY, alpha=alpha, newImageSize=size.cv)
    vertical = abs(float(T[1, 0])) > abs(float(T[0, 0]))
    return Rectification(RectifyMethod.BOUGUET, size, np.asarray(R1), np.asarray(R2), np.asarray(P1),
                         np.asarray(P2), np.asarray(Q), float(alpha), vertical, tuple(int(v) for v in roi1),
                         tuple(int(v) for v in roi2))


def rectify_points(camera: CameraModel, R: np.ndarray, P: np.ndarray, pixels) -> np.ndarray:
    """Map (N, 2) raw pixels of ``camera`` into its rectified image (``R1, P1`` or ``R2, P2``)."""
    px = as_points(pixels, dim=2, name="pixels").reshape(-1, 1, 2)
    if px.shape[0] == 0:
        return np.zeros((0, 2))
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    if camera.is_fisheye:
        out = cv2.fisheye.undistortPoints(px, camera.K, camera.dist.reshape(4, 1), R=R, P=P, criteria=crit)
    else:
        out = cv2.undistortPoints(px, camera.K, camera.dist, R=R, P=P, criteria=crit)
    return out.reshape(-1, 2)


def rectified_offsets(rig, rect: Rectification, left_px, right_px) -> np.ndarray:
    """Signed offset across the epipolar lines after rectification, (N,) pixels.

    For a horizontal rig the row difference ``y_right - y_left``; for a vertical rig the
    column difference. Zero for a perfect rig and perfect corners.
    """
    a = rectify_points(rig.left, rect.R1, rect.P1, left_px)
    b = rectify_points(rig.right, rect.R2, rect.P2, right_px)
    k = 0 if rect.vertical else 1
    return b[:, k] - a[:, k]
