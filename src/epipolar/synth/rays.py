"""Rays of every pixel of a camera (cached), supersample weights: the renderer's core.
"""

from __future__ import annotations

import functools
import os
import threading
from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

import numpy as np

from epipolar.core.camera import CameraModel

__all__ = [
    "camera_key", "per_camera_cache", "RAY_CACHE_SIZE", "ray_map", "ROUND_TRIP_TOL_PX", "sample_weights",
    "unproject_checked", "unproject_in_threads",
]


# A ray is trusted when projecting it back lands within this distance of its pixel. Rays
# OpenCV un-projects properly come back within 1e-12 px; outside a fisheye's field (where
# undistortPoints clamps or gives up) they come back tens of pixels away.
ROUND_TRIP_TOL_PX = 1e-3

RAY_CACHE_SIZE = 8  # cameras; 15 MB each at 1280x960

_Arrays = TypeVar("_Arrays", bound=tuple[np.ndarray, ...])


def camera_key(camera: CameraModel) -> tuple[str, tuple[int, int], bytes, bytes]:
    return (camera.model.value, camera.image_size.cv, camera.K.tobytes(), camera.dist.tobytes())


def per_camera_cache(size: int) -> Callable[[Callable[[CameraModel], _Arrays]], Callable[[CameraModel], _Arrays]]:
    """Keep what a function of a camera returns (a tuple of arrays, made read-only) for the last ``size``
    cameras it was called with (:func:`camera_key`; least recently used dropped first; thread-safe)."""

    def decorate(fn: Callable[[CameraModel], _Arrays]) -> Callable[[CameraModel], _Arrays]:
        cache: OrderedDict[tuple[str, tuple[int, int], bytes, bytes], _Arrays] = OrderedDict()
        lock = threading.Lock()

        @functools.wraps(fn)
        def cached(camera: CameraModel) -> _Arrays:
            key = camera_key(camera)
            with lock:
                if key in cache:
                    cache.move_to_end(key)
                    return cache[key]
            result = fn(camera)
            for arr in result:
                arr.setflags(write=False)
            with lock:
                cache[key] = result
                while len(cache) > size:
                    cache.popitem(last=False)
            return result

        return cached

    return decorate


def unproject_in_threads(camera: CameraModel, pixels: np.ndarray) -> np.ndarray:
    """:func:`unproject_checked` of many pixels, in a few threads (OpenCV releases the GIL)."""
    n_jobs = max(1, min(8, os.cpu_count() or 1, len(pixels) // 50_000))
    if n_jobs == 1:
        return unproject_checked(camera, pixels)
    with ThreadPoolExecutor(n_jobs) as pool:
        return np.concatenate(list(pool.map(lambda part: unproject_checked(camera, part), np.array_split(pixels, n_jobs))))


@per_camera_cache(RAY_CACHE_SIZE)
def ray_map(camera: CameraModel) -> tuple[np.ndarray, np.ndarray]:
    """Unit rays through the pixel corners, and whether each is trustworthy (cached).

    Returns
    -------
    rays : (H+1, W+1, 3) float32 ndarray
        ``rays[i, j]`` is the unit ray, camera frame, through pixel position
        ``(j - 0.5, i - 0.5)``: the top-left corner of pixel ``(j, i)``.
    valid : (H+1, W+1) bool ndarray
        False where the lens model cannot un-project (outside a fisheye's field); those
        rays are zero.
    """
    w, h = camera.image_size.cv
    ys, xs = np.mgrid[0 : h + 1, 0 : w + 1].astype(np.float64) - 0.5
    rays = unproject_in_threads(camera, np.column_stack([xs.ravel(), ys.ravel()]))
    valid = rays[:, 2] > 0
    return rays.astype(np.float32).reshape(h + 1, w + 1, 3), valid.reshape(h + 1, w + 1)


def unproject_checked(camera: CameraModel, pixels: np.ndarray) -> np.ndarray:
    """(N, 3) unit rays through (N, 2) pixels; zero where the model cannot un-project."""
    xy = camera.normalize(pixels)
    valid = np.all(np.isfinite(xy), axis=1) & np.all(np.abs(xy) < 1e6, axis=1)
    # Keep only rays that project back onto their pixel: undistortPoints returns clamped or
    # unconverged values where the model has no inverse (fisheye beyond its field).
    back = camera.project(np.column_stack([xy[valid], np.ones(int(valid.sum()))]))
    valid[np.flatnonzero(valid)] = np.linalg.norm(back - pixels[valid], axis=1) < ROUND_TRIP_TOL_PX
    rays = np.zeros((len(xy), 3), dtype=np.float64)
    rays[valid, :2] = xy[valid]
    rays[valid, 2] = 1.0
    rays[valid] /= np.linalg.norm(rays[valid], axis=1, keepdims=True)
    return rays


def sample_weights(supersample: int) -> np.ndarray:
    """(s*s, 4) bilinear weights of the corners (top-left, top-right, bottom-left,
    bottom-right) for the supersample positions ``((k + 0.5)/s - 0.5)`` of a pixel."""
    u = (np.arange(supersample) + 0.5) / supersample  # from the pixel's top-left corner
    grid_y, grid_x = np.meshgrid(u, u, indexing="ij")
    ux, uy = grid_x.ravel(), grid_y.ravel()
    return np.column_stack([(1 - ux) * (1 - uy), ux * (1 - uy), (1 - ux) * uy, ux * uy])
