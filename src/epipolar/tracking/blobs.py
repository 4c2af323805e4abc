"""Coloured blobs in an image: the object's candidates with their centroids and centroid noise.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike

from epipolar.tracking.color import ColorRange, check_color_image, parse_color

__all__ = ["Blob", "centroid_sigma_px", "detect_blobs"]


# Segmentation
@dataclass(frozen=True, eq=False)
class Blob:
    """One connected region of the colour mask.

    Attributes
    ----------
    centroid_px : (2,) ndarray
        Sub-pixel centroid (image moments of the cleaned mask), pixels.
    area_px : int
        Pixels in the region.
    sigma_px : float
        One standard deviation of the centroid along each axis (:func:`centroid_sigma_px`).
    bbox : (4,) tuple of int
        ``x, y, width, height``.
    label : int
        The region's label in the component image (for the dense mode's mask).
    """

    centroid_px: np.ndarray
    area_px: int
    sigma_px: float
    bbox: tuple[int, int, int, int]
    label: int = 0


def centroid_sigma_px(area_px: ArrayLike, *, floor_px: float = 0.02) -> np.ndarray:
    """One standard deviation of a thresholded blob's centroid along each axis, pixels.

    Only the pixels on the outline are in doubt: each is in or out by where the threshold
    cuts its partial coverage, an error of about ``1/sqrt(12)`` of a pixel. For a round
    blob of radius ``R = sqrt(area/π)`` the ``2πR`` outline pixels at distance ``R`` move
    the centroid by ``sqrt(2πR · R²/2 / 12) / (πR²) = 1 / sqrt(12πR)`` along each axis
    (0.08 px for a blob 8 px across). ``floor_px`` keeps large blobs from claiming more
    than the image noise and the model allow.

    Parameters
    ----------
    area_px : float or ndarray
    floor_px : float

    Returns
    -------
    ndarray
        Same shape as ``area_px``.
    """
    radius = np.sqrt(np.maximum(np.asarray(area_px, dtype=np.float64), 1.0) / np.pi)
    return np.maximum(1.0 / np.sqrt(12.0 * np.pi * radius), floor_px)


_KERNEL = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))


def detect_blobs(image: np.ndarray, color: ColorRange | str, *, min_area_px: int = 6, max_blobs: int = 6,
                 clean_px: int = 3, floor_sigma_px: float = 0.02, roi: Sequence[int] | None = None,
                 labels_out: list | None = None) -> list[Blob]:
    """Regions of an object's colour in a BGR image, largest first.

    Parameters
    ----------
    image : (H, W, 3) uint8 ndarray
        BGR.
    color : ColorRange or str
        See :func:`parse_color`.
    min_area_px : int
        Smaller regions are noise.
    max_blobs : int
        At most this many (the largest) are returned.
    clean_px : int
        Size of the morphological opening then closing, pixels (0 or 1: none).
    floor_sigma_px : float
        Lower bound of a centroid's σ (:func:`centroid_sigma_px`).
    roi : (4,) sequence of int, optional
        Search only ``x, y, width, height`` (clipped to the image); centroids and boxes stay
        in full-image pixels.
    labels_out : list, optional
        When given, the (H, W) int32 component image is appended to it (the dense mode
        uses it as the object's mask).

    Returns
    -------
    list of Blob

    Raises
    ------
    InputError
        If the image is not an 8-bit colour image.
    """
    image = check_color_image(image, "image")
    color = parse_color(color)
    x0 = y0 = 0
    if roi is not None:
        h_img, w_img = image.shape[:2]
        rx, ry, rw, rh = (int(v) for v in roi)
        x0, y0 = max(0, rx), max(0, ry)
        x1, y1 = min(w_img, rx + rw), min(h_img, ry + rh)
        if x1 <= x0 or y1 <= y0:
            return []
        image = image[y0:y1, x0:x1]
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
    mask = color.mask(hsv)
    if clean_px > 1:
        kernel = _KERNEL if clean_px == 3 else cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (clean_px, clean_px))
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, kernel)
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, kernel)
    n, labels, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if labels_out is not None:
        labels_out.append(labels)
    if n <= 1:
        return []
    areas = stats[1:, cv2.CC_STAT_AREA]
    order = np.argsort(-areas, kind="stable")
    blobs = []
    for k in order[:max_blobs]:
        area = int(areas[k])
        if area < min_area_px:
            break
        x, y, w, h = (int(v) for v in stats[k + 1, :4])
        x, y = x + x0, y + y0
        blobs.append(Blob(centroids[k + 1].astype(np.float64) + [x0, y0], area,
                          float(centroid_sigma_px(area, floor_px=floor_sigma_px)), (x, y, w, h), int(k + 1)))
    return blobs
