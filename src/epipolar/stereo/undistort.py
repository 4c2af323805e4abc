"""Undistorting images with a calibrated camera (maps computed once, then reused).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from epipolar.core.camera import CameraModel, ImageSize, LensModel
from epipolar.core.errors import InputError
from epipolar.sources.images import ImageLike, as_image

__all__ = ["Undistorter"]


@dataclass(frozen=True)
class Undistorter:
    """Remaps images of ``camera`` to a distortion-free pinhole camera.

    Parameters
    ----------
    camera : CameraModel
    alpha : float
        0 keeps only valid pixels (no black borders), 1 keeps every source pixel
        (OpenCV's ``getOptimalNewCameraMatrix`` alpha; fisheye: its ``balance``).

    Attributes
    ----------
    camera_out : CameraModel
        The undistorted camera: a ``standard`` model with zero distortion.

    Examples
    --------
    >>> und = Undistorter(camera, alpha=0.0)          # doctest: +SKIP
    >>> straight = und(image)                          # doctest: +SKIP
    """

    camera: CameraModel
    alpha: float = 0.0
    camera_out: CameraModel = field(init=False)
    _maps: tuple = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not 0.0 <= self.alpha <= 1.0:
            raise InputError(f"alpha: must be between 0 and 1, got {self.alpha}")
        cam = self.camera
        size = cam.image_size.cv
        if cam.is_fisheye:
            K_new = cv2.fisheye.estimateNewCameraMatrixForUndistortRectify(
                cam.K, cam.dist.reshape(4, 1), size, np.eye(3), balance=self.alpha)
        else:
            K_new, _ = cv2.getOptimalNewCameraMatrix(cam.K, cam.dist, size, self.alpha, size)
        K_new = np.asarray(K_new, dtype=np.float64)
        K_new[0, 1] = 0.0
        if not np.all(np.isfinite(K_new)) or K_new[0, 0] <= 0 or K_new[1, 1] <= 0:
            raise InputError(f"the camera's distortion leaves no usable undistorted image (new focal length "
                             f"{K_new[0, 0]:.6g} px); check the camera file")
        object.__setattr__(self, "camera_out", CameraModel(cam.image_size, LensModel.STANDARD, K_new, np.zeros(5)))
        object.__setattr__(self, "_maps", None)  # built on the first image, once its size is checked

    def _build_maps(self) -> tuple:
        cam, size, K_new = self.camera, self.camera.image_size.cv, self.camera_out.K
        if cam.is_fisheye:
            return cv2.fisheye.initUndistortRectifyMap(cam.K, cam.dist.reshape(4, 1), np.eye(3), K_new, size,
                                                       cv2.CV_16SC2)
        return cv2.initUndistortRectifyMap(cam.K, cam.dist, None, K_new, size, cv2.CV_16SC2)

    def __call__(self, image: ImageLike) -> np.ndarray:
        """Undistort one image of the camera's size (an array, an image file's path or an ImageRead).

        Raises
        ------
        InputError
            If the image size differs from the camera's.
        """
        image = as_image(image)
        got = ImageSize.of(image)
        if got != self.camera.image_size:
            raise InputError(f"image is {got} but the camera was calibrated at {self.camera.image_size}")
        if self._maps is None:
            object.__setattr__(self, "_maps", self._build_maps())
        return cv2.remap(image, self._maps[0], self._maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
