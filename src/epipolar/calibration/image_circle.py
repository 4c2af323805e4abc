"""The disc a circular fisheye lights, measured from the views: what the grade leaves out.

A circular fisheye images the scene onto a disc and leaves the rest of the sensor dark. No
board and no scene is ever seen there, so a lens model that maps no ray to those pixels has
no fault there: the grade judges the model over the disc (``CameraModel.image_circle``).

The disc is found where every view is dark: the brightest value of each pixel over the views'
thumbnails (:attr:`Detection.thumbnail`), then, along rays from the lit region's centre, the
last lit sample before a dark run that reaches the image's edge, and a circle fitted to those
rim points with the strays trimmed. It is taken only when the dark part is a clean circle's
outside: a sharp rim (residuals of about a thumbnail pixel), rim points all around the part
of the disc inside the image, and the outside dark where it is inside the image. A set with
dark corners that are not such a rim (vignetting, a dark room) has no image circle.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np

from epipolar.core.camera import ImageCircle, ImageSize

__all__ = ["image_circle_of"]

_RAYS = 360
_DARK = 0.1            # dark: below black + this share of the way from black to lit
_MIN_CONTRAST = 40.0   # grey levels between black and lit, else no rim can be told
_MIN_DARK_SHARE = 0.01  # of the image: less, and there is no dark outside to leave out
_MAX_RIM_RESIDUAL = 1.5  # thumbnail pixels (median distance of the rim points to the circle)
_MIN_RIM_POINTS = 24
_MIN_OUTSIDE_DARK = 0.9  # share of the image outside the circle that is dark in every view
_MAX_INSIDE_DARK = 0.05  # share of the disc (in the image, off its rim) dark in every view


def image_circle_of(thumbnails: Sequence[np.ndarray | None], size: ImageSize) -> ImageCircle | None:
    """The lens's image circle from the views' thumbnails, in pixels of ``size``; None where there is none.

    Parameters
    ----------
    thumbnails : sequence of (h, w) uint8 ndarray or None
        One per view, all of one shape (those of another shape, and None, are left out).
    size : ImageSize
        The full images' size.

    Returns
    -------
    ImageCircle or None
        None when the views light the whole image, or their dark part is not the outside of a
        circle (see the module's notes), or there are no thumbnails.
    """
    thumbs = [t for t in thumbnails if t is not None and t.ndim == 2 and min(t.shape) >= 16]
    if not thumbs:
        return None
    shape = max({t.shape for t in thumbs}, key=lambda s: sum(t.shape == s for t in thumbs))
    brightest = np.max(np.stack([t for t in thumbs if t.shape == shape]), axis=0)
    brightest = cv2.medianBlur(np.ascontiguousarray(brightest, dtype=np.uint8), 3).astype(np.float32)
    h, w = brightest.shape
    black, lit = float(np.percentile(brightest, 0.5)), float(np.percentile(brightest, 95))
    if lit - black < _MIN_CONTRAST:
        return None
    dark = brightest < black + _DARK * (lit - black)
    if dark.mean() < _MIN_DARK_SHARE:
        return None
    ys, xs = np.nonzero(~dark)
    origin = np.array([xs.mean(), ys.mean()])
    rim = _rim_points(brightest, dark, origin)
    if len(rim) < _MIN_RIM_POINTS:
        return None
    fit = _trimmed_circle(rim)
    if fit is None:
        return None
    centre, radius, residual, kept = fit
    if residual > _MAX_RIM_RESIDUAL or len(kept) < _MIN_RIM_POINTS or not _surrounds(kept, centre, (w, h), radius):
        return None
    gx, gy = np.meshgrid(np.arange(w), np.arange(h))
    dist = np.hypot(gx - centre[0], gy - centre[1])
    outside = dist > radius + 1.5
    inside = dist < radius - 1.5
    if outside.sum() < _MIN_DARK_SHARE * w * h or dark[outside].mean() < _MIN_OUTSIDE_DARK:
        return None
    if inside.any() and dark[inside].mean() > _MAX_INSIDE_DARK:
        return None
    sx, sy = size.width / w, size.height / h
    return ImageCircle(np.array([(centre[0] + 0.5) * sx - 0.5, (centre[1] + 0.5) * sy - 0.5]), radius * math.sqrt(sx * sy))


def _rim_points(brightest: np.ndarray, dark: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Along each of :data:`_RAYS` rays from ``origin``: the last lit sample when dark samples follow it to the edge."""
    h, w = dark.shape
    phi = np.linspace(0.0, 2 * math.pi, _RAYS, endpoint=False)
    r = np.arange(0.0, math.hypot(w, h), 0.5)
    px = origin[0] + np.cos(phi)[:, None] * r[None, :]
    py = origin[1] + np.sin(phi)[:, None] * r[None, :]
    inside = (px >= 0) & (px <= w - 1) & (py >= 0) & (py <= h - 1)
    mask = cv2.remap(dark.astype(np.float32), px.astype(np.float32), py.astype(np.float32), cv2.INTER_NEAREST,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=1.0) > 0.5
    points = []
    for k in range(_RAYS):
        n = int(inside[k].sum())  # the ray is in the image from its origin to sample n - 1
        if n < 8:
            continue
        lit = np.flatnonzero(~mask[k, :n])
        if not len(lit) or n - 1 - lit[-1] < 4:
            continue  # lit up to the image edge, or no dark run worth the name
        points.append((px[k, lit[-1]], py[k, lit[-1]]))
    return np.asarray(points, dtype=np.float64).reshape(-1, 2)


def _trimmed_circle(points: np.ndarray) -> tuple[np.ndarray, float, float, np.ndarray] | None:
    """Algebraic circle fit, three times with the far points left out: centre, radius, median residual, points kept."""
    p = points
    for _ in range(3):
        A = np.column_stack([2 * p, np.ones(len(p))])
        sol, *_ = np.linalg.lstsq(A, (p**2).sum(axis=1), rcond=None)
        centre = sol[:2]
        r2 = float(sol[2] + centre @ centre)
        if not r2 > 0:
            return None
        radius = math.sqrt(r2)
        res = np.abs(np.hypot(p[:, 0] - centre[0], p[:, 1] - centre[1]) - radius)
        keep = res <= max(3 * float(np.median(res)), 1.0)
        if keep.sum() < 3:
            return None
        p = p[keep]
    res = np.abs(np.hypot(p[:, 0] - centre[0], p[:, 1] - centre[1]) - radius)
    return centre, radius, float(np.median(res)), p


def _surrounds(points: np.ndarray, centre: np.ndarray, size: tuple[int, int], radius: float) -> bool:
    """Whether the rim points cover the rim's part inside the image with no gap wider than 60°."""
    w, h = size
    ang = np.linspace(0.0, 2 * math.pi, 720, endpoint=False)
    rx, ry = centre[0] + radius * np.cos(ang), centre[1] + radius * np.sin(ang)
    visible = ang[(rx >= 0) & (rx <= w - 1) & (ry >= 0) & (ry <= h - 1)]
    if len(visible) < 0.25 * len(ang):  # less than a quarter of the rim in the image: no circle to speak of
        return False
    seen = np.arctan2(points[:, 1] - centre[1], points[:, 0] - centre[0]) % (2 * math.pi)
    gap = np.abs((visible[:, None] - seen[None, :] + math.pi) % (2 * math.pi) - math.pi).min(axis=1)
    return bool(gap.max() <= math.radians(30))
