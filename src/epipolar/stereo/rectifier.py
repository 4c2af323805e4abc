"""Rectifying images: remap tables built once per rig (cached in memory and on disk), and a
rectified pair drawn with lines across it.
"""

from __future__ import annotations

import hashlib
import io as _io
import os
import threading
import zipfile
from collections import OrderedDict
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from epipolar.core.camera import CameraModel, ImageSize
from epipolar.core.errors import FileFormatError, InputError
from epipolar.sources.images import ImageLike, as_image
from epipolar.stereo.rectification import (
    Rectification,
    rectification_cameras,
    rectify_calibrated,
)

if TYPE_CHECKING:
    from epipolar.stereo.rig import StereoRig

__all__ = ["draw_rectified_pair", "MAPS_FORMAT", "Rectifier"]


MAPS_FORMAT = "epipolar.rectify-maps/1"

_MAPS_VERSION = 1  # bump when the maps computed for the same input would change

_MAP_CACHE_SIZE = 4  # rectifier map sets kept in memory (about 110 MB each at 3840x2160)

# Maps: computed once, cached by content, saved and loaded
_map_cache: OrderedDict[str, tuple[np.ndarray, ...]] = OrderedDict()

_map_lock = threading.Lock()


def _content_key(rect: Rectification, left: CameraModel | None, right: CameraModel | None) -> str:
    h = hashlib.sha256(f"maps/{_MAPS_VERSION}/{rect.method.value}/{rect.image_size}/{rect.raw_pixels}".encode())
    for m in (rect.R1, rect.R2, rect.P1, rect.P2):
        h.update(np.ascontiguousarray(m, dtype=np.float64).tobytes())
    for cam in (left, right):
        if cam is not None:
            h.update(f"{cam.model.value}/{cam.image_size}".encode())
            h.update(cam.K.tobytes())
            h.update(cam.dist.tobytes())
    return h.hexdigest()


def _build_map(camera: CameraModel | None, R: np.ndarray, P: np.ndarray, size: ImageSize):
    """For each rectified pixel, the source pixel (fixed-point maps, 1/32 px)."""
    if camera is None:
        m1, m2 = cv2.initUndistortRectifyMap(np.eye(3), None, R, P, size.cv, cv2.CV_16SC2)
    elif camera.is_fisheye:
        m1, m2 = cv2.fisheye.initUndistortRectifyMap(camera.K, camera.dist.reshape(4, 1), R, P, size.cv,
                                                     cv2.CV_16SC2)
    else:
        m1, m2 = cv2.initUndistortRectifyMap(camera.K, camera.dist, R, P, size.cv, cv2.CV_16SC2)
    return m1, m2


class Rectifier:
    """Warps stereo pairs into a rectification; the maps are computed once and shared.

    Building a second Rectifier for the same rectification and cameras reuses the maps of
    the first (a small in-memory cache keyed by their content), and :meth:`save_maps` /
    :meth:`load_maps` keep them between runs.

    Parameters
    ----------
    rect : Rectification
    left_camera, right_camera : CameraModel, optional
        The rig's cameras; omit them only for a Hartley rectification with ``raw_pixels``.

    Attributes
    ----------
    rectification : Rectification
    left_camera, right_camera : CameraModel or None
    left_size, right_size : ImageSize
        Sizes of the source images.
    maps : tuple of 4 ndarray
        ``(left_map1, left_map2, right_map1, right_map2)``, OpenCV's fixed-point maps
        (``CV_16SC2`` + interpolation table, 1/32 pixel), read-only; built on first use
        (a call checks the images' sizes first, so a wrong rig file allocates nothing).
    key : str
        Digest of the rectification and cameras the maps belong to.

    Raises
    ------
    InputError
        If the cameras do not suit ``rect`` (one given, or given for a raw-pixel
        rectification, or missing for a calibrated one).

    Examples
    --------
    >>> rectifier = Rectifier.from_rig(rig, rectify_calibrated(rig))   # doctest: +SKIP
    >>> left_rect, right_rect = rectifier(left_image, right_image)      # doctest: +SKIP
    """

    def __init__(self, rect: Rectification, left_camera: CameraModel | None = None,
                 right_camera: CameraModel | None = None) -> None:
        if not isinstance(rect, Rectification):
            raise InputError(f"rect: expected a Rectification, got {type(rect).__name__}")
        self.left_camera, self.right_camera = rectification_cameras(rect, left_camera, right_camera)
        self.rectification = rect
        self.left_size = rect.image_size if left_camera is None else left_camera.image_size
        self.right_size = rect.image_size if right_camera is None else right_camera.image_size
        self.key = _content_key(rect, self.left_camera, self.right_camera)
        self._maps: tuple[np.ndarray, ...] | None = None  # built on first use, after the images' sizes are checked

    @property
    def maps(self) -> tuple[np.ndarray, ...]:
        """``(left_map1, left_map2, right_map1, right_map2)``, built (or taken from the cache) on first use."""
        if self._maps is None:
            with _map_lock:
                maps = _map_cache.get(self.key)
                if maps is not None:
                    _map_cache.move_to_end(self.key)
            if maps is None:
                rect = self.rectification
                maps = (*_build_map(self.left_camera, rect.R1, rect.P1, rect.image_size),
                        *_build_map(self.right_camera, rect.R2, rect.P2, rect.image_size))
                _cache_put(self.key, maps)
            self._maps = maps
        return self._maps

    @classmethod
    def from_rig(cls, rig: StereoRig, rect: Rectification | None = None, *, alpha: float = 0.0) -> Rectifier:
        """For a rig and its rectification (default: Bouguet's with ``alpha``)."""
        if rect is None:
            rect = rectify_calibrated(rig, alpha=alpha)
        return cls(rect, rig.left, rig.right)

    @property
    def image_size(self) -> ImageSize:
        """Size of the rectified images."""
        return self.rectification.image_size

    def __call__(self, left_image: ImageLike, right_image: ImageLike, *,
                 interpolation: int = cv2.INTER_LINEAR) -> tuple[np.ndarray, np.ndarray]:
        """Rectify one pair (grey or colour; arrays, image files' paths or ImageReads); returns
        ``(left_rect, right_rect)``.

        Raises
        ------
        InputError
            If an image is not an array or its size is not the one its camera was
            calibrated for (the message names both sizes).
        """
        left_image, right_image = as_image(left_image, "left image"), as_image(right_image, "right image")
        for name, image, size in (("left", left_image, self.left_size), ("right", right_image, self.right_size)):
            if not isinstance(image, np.ndarray) or image.ndim not in (2, 3):
                raise InputError(f"{name} image: expected an (H, W) or (H, W, C) array, got {type(image).__name__}")
            got = ImageSize.of(image)
            if got != size:
                raise InputError(f"{name} image is {got} but the rig's {name} camera is {size}")
        maps = self.maps  # only now: a rig file's image size is never allocated before the images agree with it
        return (cv2.remap(left_image, maps[0], maps[1], interpolation, borderMode=cv2.BORDER_CONSTANT),
                cv2.remap(right_image, maps[2], maps[3], interpolation, borderMode=cv2.BORDER_CONSTANT))

    def save_maps(self, path: str | os.PathLike) -> Path:
        """Write the maps to an ``.npz`` file (atomically), for :meth:`load_maps`."""
        # imported here: io reads rig files, which hold rectifications
        from epipolar.core.files import atomic_write_bytes

        buf = _io.BytesIO()
        np.savez(buf, format=np.array(MAPS_FORMAT), key=np.array(self.key),
                 sizes=np.array([*self.left_size.cv, *self.right_size.cv, *self.image_size.cv]),
                 left_map1=self.maps[0], left_map2=self.maps[1], right_map1=self.maps[2], right_map2=self.maps[3])
        return atomic_write_bytes(path, buf.getvalue())

    @classmethod
    def load_maps(cls, path: str | os.PathLike, rect: Rectification, left_camera: CameraModel | None = None,
                  right_camera: CameraModel | None = None) -> Rectifier:
        """A Rectifier for ``rect`` and the cameras, with the maps read from ``path``.

        Raises
        ------
        InputError
            If the file is missing, or its maps were made for another rectification or cameras.
        FileFormatError
            If the file is not a maps file of this format.
        """
        rectification_cameras(rect, left_camera, right_camera)
        path = Path(path)
        if not path.is_file():
            raise InputError(f"maps file {str(path)!r}: no such file")
        names = ("left_map1", "left_map2", "right_map1", "right_map2")
        try:
            with np.load(path, allow_pickle=False) as z:
                fmt, key = str(z["format"]), str(z["key"])
                maps = tuple(z[n] for n in names)
        except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError):
            raise FileFormatError(f"maps file {str(path)!r}: not a rectification maps file ({MAPS_FORMAT})") from None
        if fmt != MAPS_FORMAT:
            raise FileFormatError(f"maps file {str(path)!r}: format is {fmt!r}, expected {MAPS_FORMAT!r}")
        expected = _content_key(rect, left_camera, right_camera)
        if key != expected:
            raise InputError(f"maps file {str(path)!r} was made for a different rectification or cameras; "
                             "compute the maps again")
        shape = rect.image_size.shape
        if any(m.shape[:2] != shape for m in maps):
            raise FileFormatError(f"maps file {str(path)!r}: maps are not {rect.image_size}")
        _cache_put(key, maps)
        return cls(rect, left_camera, right_camera)


def _cache_put(key: str, maps: tuple[np.ndarray, ...]) -> None:
    for m in maps:
        m.setflags(write=False)
    with _map_lock:
        _map_cache[key] = maps
        _map_cache.move_to_end(key)
        while len(_map_cache) > _MAP_CACHE_SIZE:
            _map_cache.popitem(last=False)


# The visual check
_LINE_COLOURS = ((0, 0, 255), (0, 200, 0), (255, 0, 0), (0, 200, 255), (255, 0, 255), (255, 255, 0))  # BGR


def _bgr(image: np.ndarray, name: str) -> np.ndarray:
    if not isinstance(image, np.ndarray) or image.ndim not in (2, 3):
        raise InputError(f"{name}: expected an (H, W) or (H, W, 3) image, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise InputError(f"{name}: expected an 8-bit image, got {image.dtype}")
    if image.ndim == 2 or image.shape[2] == 1:
        return cv2.cvtColor(image.reshape(image.shape[:2]), cv2.COLOR_GRAY2BGR)
    if image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    return image.copy()


def draw_rectified_pair(left_rect: np.ndarray, right_rect: np.ndarray, *, step_px: int = 16,
                        vertical: bool = False) -> np.ndarray:
    """The visual check of a rectification: the pair side by side with epipolar lines.

    Horizontal rigs: left | right, with a horizontal line across both every ``step_px``
    rows. Vertical rigs: left above right, with vertical lines every ``step_px`` columns.
    Lines cycle through six colours so each can be followed across the pair.

    Parameters
    ----------
    left_rect, right_rect : (H, W) or (H, W, 3) uint8 ndarray
        Rectified images of the same size.
    step_px : int
        Distance between lines, pixels.
    vertical : bool
        Stack the images and draw columns (``Rectification.vertical``).

    Returns
    -------
    (H, 2W, 3) or (2H, W, 3) uint8 ndarray
        BGR image.

    Raises
    ------
    InputError
        If the images are not 8-bit or differ in size, or ``step_px`` is below 2.
    """
    a, b = _bgr(left_rect, "left_rect"), _bgr(right_rect, "right_rect")
    if a.shape[:2] != b.shape[:2]:
        raise InputError(f"left_rect is {ImageSize.of(a)} but right_rect is {ImageSize.of(b)}; they must match")
    if isinstance(step_px, bool) or int(step_px) != step_px or step_px < 2:
        raise InputError(f"step_px: expected an integer of at least 2, got {step_px!r}")
    step = int(step_px)
    out = np.vstack([a, b]) if vertical else np.hstack([a, b])
    h, w = out.shape[:2]
    for i, pos in enumerate(range(step, w if vertical else h, step)):
        colour = _LINE_COLOURS[i % len(_LINE_COLOURS)]
        if vertical:
            out[:, pos] = colour
        else:
            out[pos, :] = colour
    return out
