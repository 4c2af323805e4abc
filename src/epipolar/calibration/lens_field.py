"""Where a lens model maps rays at all, and its projection there: the field of a fitted model.

OpenCV's undistortion iterates a fixed number of times and stops off the ray near the image
corners of a strongly distorted lens, and its fisheye projection folds points beyond 90° from
the axis back in front; a fitted rational model may fold over (beyond some radius two rays
share a pixel) or end before the image does. The projection uncertainty needs the ray of every
pixel the model maps one to, and to know where it maps none ("outside the model's field").
"""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING

import cv2
import numpy as np
from numpy.typing import ArrayLike

from epipolar.core.camera import CameraModel
from epipolar.core.errors import InputError
from epipolar.core.geometry import as_points

if TYPE_CHECKING:
    from epipolar.calibration.types import MonoCalibration

__all__ = ["field_limit", "field_radius_px", "forward_with_jacobian", "project_in_field", "unproject_in_field"]

_ROUND_TRIP_PX = 0.01  # a ray must project back onto its pixel within this

_NEWTON_STEPS = 30  # Gauss-Newton steps of the unprojection of a pixel the OpenCV iteration left off its ray


def _camera(camera: object) -> CameraModel:
    camera = getattr(camera, "camera", camera)  # a calibration carries its camera
    if not isinstance(camera, CameraModel):
        raise InputError(f"camera: expected a CameraModel or a calibration, got {type(camera).__name__}")
    return camera


def field_limit(camera: CameraModel) -> float:
    """Where the lens model's field ends: the largest distance from the axis to which it maps rays one to one.

    For the pinhole models, the normalised radius ``r = |(x/z, y/z)|`` at which the radial
    mapping ``r·(1 + k1 r² + k2 r⁴ + k3 r⁶) / (1 + k4 r² + k5 r⁴ + k6 r⁶)`` first stops
    growing (a fold-over: beyond it two rays would share a pixel) or its denominator reaches
    zero; for the fisheye model, the angle θ from the axis at which ``θ(1 + k1 θ² + … + k4 θ⁸)``
    stops growing (at most π). Tangential and prism terms are left out of this bound; a
    local fold they make shows in the determinant of the mapping (:func:`unproject_in_field`).

    Returns
    -------
    float
        Normalised radius (pinhole models, at most 20, 87° from the axis) or angle in radians (fisheye).
    """
    return _field_limit(bool(camera.is_fisheye), tuple(float(v) for v in camera.dist), max(camera.fx, camera.fy))


def field_radius_px(camera: CameraModel) -> float:
    """How far from the principal point a fisheye model's field reaches, pixels: θ(1 + k1 θ² + … + k4 θ⁸) at
    :func:`field_limit`, times the smaller focal length.

    Raises
    ------
    InputError
        For a pinhole model (its field is a normalised radius, :func:`field_limit`).
    """
    if not camera.is_fisheye:
        raise InputError(f"only a fisheye's field ends at a radius in pixels; the {camera.model} model's field is "
                         "a normalised radius")
    t = field_limit(camera)
    t2, k = t * t, camera.dist
    return float(min(camera.fx, camera.fy) * t * (1 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3])))))


@functools.lru_cache(maxsize=64)
def _field_limit(fisheye: bool, dist: tuple[float, ...], focal_px: float) -> float:
    k = np.asarray(dist)
    tol = 0.5 / focal_px  # a fold of less than half a pixel is no fold
    if fisheye:
        t = np.linspace(0.0, math.pi, 20001)[1:]
        t2 = t * t
        return float(_first_fold(t, t * (1 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3])))), tol, math.pi))
    r = np.linspace(0.0, 20.0, 40001)[1:]
    r2 = r * r
    kk = np.zeros(8)
    kk[: min(8, len(k))] = k[:8]
    num = 1 + r2 * (kk[0] + r2 * (kk[1] + r2 * kk[4]))
    den = 1 + r2 * (kk[5] + r2 * (kk[6] + r2 * kk[7]))
    keep = np.ones(len(r), dtype=bool)
    end = 20.0
    # a zero of the denominator ends the field, unless the numerator has the same zero (the two cancel:
    # fitted rational coefficients often do, and the mapping is smooth through it)
    for i in np.flatnonzero(np.diff(np.sign(den)) != 0):
        near = slice(max(i - 10, 0), i + 12)
        if np.any(np.diff(np.sign(num[near])) != 0):
            keep[near] = False
        else:
            end = float(r[i])
            break
    g = r * num / np.where(den != 0, den, np.nan)
    inside = keep & (r < end)
    return float(min(end, _first_fold(r[inside], g[inside], tol, end)))


def _first_fold(r: np.ndarray, g: np.ndarray, tol: float, end: float) -> float:
    """The first ``r`` where ``g`` falls more than ``tol`` below its running maximum (or stops being finite)."""
    bad = ~np.isfinite(g)
    running = np.maximum.accumulate(np.where(bad, -np.inf, g))
    fold = np.flatnonzero(bad | (g < running - tol))
    if not len(fold):
        return end
    i = int(fold[0])
    # the field ends where the mapping reached its top before the fold
    return float(r[int(np.argmax(g[: i + 1]))]) if i > 0 else float(r[0])


def _fisheye_forward(camera: CameraModel, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Kannala-Brandt projection of camera-frame points valid on the whole sphere (θ = atan2(ρ, z)).

    OpenCV's ``cv2.fisheye.projectPoints`` takes θ = atan(ρ / z) and so folds points beyond
    90° from the axis back in front; this is the same model (the same numbers in front) with
    θ up to 180°. Returns pixels (N, 2), d pixels / d (fx, fy, cx, cy, k1..k4) (2N, 8) and
    d pixels / d point (2N, 3).
    """
    fx, fy, cx, cy = camera.fx, camera.fy, camera.cx, camera.cy
    k = camera.dist
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    rho = np.hypot(x, y)
    tiny = 1e-12 * np.maximum(np.linalg.norm(p, axis=1), 1e-300)
    x = np.where(rho < tiny, x + tiny, x)  # on the axis the direction is any: take x
    rho = np.hypot(x, y)
    t = np.arctan2(rho, z)
    t2 = t * t
    td = t * (1 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3]))))
    dtd = 1 + t2 * (3 * k[0] + t2 * (5 * k[1] + t2 * (7 * k[2] + t2 * 9 * k[3])))
    s = td / rho
    xd, yd = s * x, s * y
    n = len(p)
    px = np.column_stack([fx * xd + cx, fy * yd + cy])
    J_int = np.zeros((n, 2, 8))
    J_int[:, 0, 0], J_int[:, 1, 1], J_int[:, 0, 2], J_int[:, 1, 3] = xd, yd, 1.0, 1.0
    for i in range(4):
        powered = t ** (2 * i + 3)
        J_int[:, 0, 4 + i], J_int[:, 1, 4 + i] = fx * powered * x / rho, fy * powered * y / rho
    r2 = rho * rho + z * z
    dt = np.column_stack([z * x / rho, z * y / rho, -rho]) / r2[:, None]          # d θ / d p
    drho = np.column_stack([x / rho, y / rho, np.zeros(n)])                       # d ρ / d p
    ds = (dtd / rho)[:, None] * dt - (td / rho**2)[:, None] * drho                # d s / d p
    J_p = np.zeros((n, 2, 3))
    J_p[:, 0] = fx * (x[:, None] * ds + np.column_stack([s, np.zeros(n), np.zeros(n)]))
    J_p[:, 1] = fy * (y[:, None] * ds + np.column_stack([np.zeros(n), s, np.zeros(n)]))
    return px, J_int.reshape(2 * n, 8), J_p.reshape(2 * n, 3)


def forward_with_jacobian(camera: CameraModel, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixels (N, 2), d pixels / d intrinsics (2N, 4 + n_dist) and d pixels / d point (2N, 3) of camera-frame points.

    The pinhole models through ``cv2.projectPoints``; the fisheye model on its whole field
    (:func:`project_in_field`).
    """
    if camera.is_fisheye:
        return _fisheye_forward(camera, points)
    n_int = 4 + camera.model.n_dist
    zero = np.zeros((3, 1))
    px, J = cv2.projectPoints(np.asarray(points, dtype=np.float64).reshape(-1, 1, 3), zero, zero, camera.K,
                              camera.dist)
    return px.reshape(-1, 2), np.asarray(J[:, 6 : 6 + n_int], dtype=np.float64), np.asarray(J[:, 3:6])


def project_in_field(camera: CameraModel, points_cam: ArrayLike) -> np.ndarray:
    """Project (N, 3) camera-frame points to (N, 2) pixels through the lens model, on its whole field.

    The same numbers as :meth:`CameraModel.project` in front of the camera; for the fisheye
    model also beyond 90° from the axis, where OpenCV's own projection folds points back.
    """
    pts = as_points(points_cam, dim=3, name="points_cam")
    if len(pts) == 0:
        return np.zeros((0, 2))
    return forward_with_jacobian(_camera(camera), pts)[0]


def unproject_in_field(camera: CameraModel | MonoCalibration, pixels: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Unit rays of pixels wherever the lens model maps one, and where it maps none.

    OpenCV's undistortion iterates a fixed number of times and can stop off the ray near the
    image corners of a strongly distorted lens; here its answer is refined by Gauss-Newton
    on the model's own projection (several starts), and a pixel counts as in the model's
    field when a ray projects back onto it within 0.01 px, inside :func:`field_limit` and
    where the mapping keeps its orientation (positive determinant: no fold-over). For the
    fisheye model the ray comes from θ_d by Newton's method on θ, up to 180° from the axis.

    Parameters
    ----------
    camera : CameraModel or MonoCalibration
    pixels : (N, 2) array_like

    Returns
    -------
    rays : (N, 3) ndarray
        Unit vectors in the camera frame; NaN where ``ok`` is False.
    ok : (N,) bool ndarray
        False where no ray of the model's field projects to the pixel ("outside the model's field").
    """
    camera = _camera(camera)
    q = as_points(pixels, dim=2, name="pixels")
    rays = np.full((len(q), 3), np.nan)
    ok = np.zeros(len(q), dtype=bool)
    if len(q) == 0:
        return rays, ok
    limit = field_limit(camera)
    if camera.is_fisheye:
        a = (q[:, 0] - camera.cx - camera.skew * (q[:, 1] - camera.cy) / camera.fy) / camera.fx
        b = (q[:, 1] - camera.cy) / camera.fy
        td, phi = np.hypot(a, b), np.arctan2(b, a)
        k = camera.dist
        t = np.minimum(td, 0.999 * limit)
        for _ in range(_NEWTON_STEPS):
            t2 = t * t
            g = t * (1 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3])))) - td
            dg = 1 + t2 * (3 * k[0] + t2 * (5 * k[1] + t2 * (7 * k[2] + t2 * 9 * k[3])))
            t = np.clip(t - g / np.where(dg > 0, dg, np.nan), 0.0, limit)
        rays = np.column_stack([np.sin(t) * np.cos(phi), np.sin(t) * np.sin(phi), np.cos(t)])
        back = forward_with_jacobian(camera, rays)[0]
        ok = np.all(np.isfinite(rays), axis=1) & (np.linalg.norm(back - q, axis=1) <= _ROUND_TRIP_PX) & (t < limit)
        rays[~ok] = np.nan
        return rays, ok
    best = np.full((len(q), 2), np.nan)
    pinhole = np.column_stack([(q[:, 0] - camera.cx) / camera.fx, (q[:, 1] - camera.cy) / camera.fy])
    starts = [camera.normalize(q), pinhole]
    r_pin = np.linalg.norm(pinhole, axis=1, keepdims=True)
    starts.append(pinhole * np.minimum(1.0, 0.5 * limit / np.maximum(r_pin, 1e-12)))
    todo = np.ones(len(q), dtype=bool)
    for start in starts:
        if not todo.any():
            break
        xy, good = _newton_unproject(camera, q[todo], np.asarray(start, dtype=np.float64)[todo], limit)
        idx = np.flatnonzero(todo)
        best[idx[good]] = xy[good]
        ok[idx[good]] = True
        todo[idx[good]] = False
    if todo.any():  # the last start: the best of a scan along the pixel's direction, polished
        idx = np.flatnonzero(todo)
        xy, good = _newton_unproject(camera, q[idx], _radial_scan(camera, q[idx], pinhole[idx], limit), limit)
        best[idx[good]] = xy[good]
        ok[idx[good]] = True
    rays = np.column_stack([best, np.ones(len(q))])
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    rays[~ok] = np.nan
    return rays, ok


def _radial_scan(camera: CameraModel, q: np.ndarray, pinhole: np.ndarray, limit: float, *,
                 samples: int = 400) -> np.ndarray:
    """For each pixel, the point on its pinhole direction, within the field, that projects nearest to it.

    A start for pixels OpenCV's iteration and Newton's method both miss: where the fitted
    numerator and denominator of a rational model nearly cancel, the mapping is smooth at
    the scale of a pixel but too steep in places for either iteration to cross.
    """
    out = np.empty((len(q), 2))
    direction = pinhole / np.maximum(np.linalg.norm(pinhole, axis=1, keepdims=True), 1e-300)
    r = np.linspace(0.0, limit, samples + 1)[1:] * (1 - 1e-9)
    step = max(1, 20000 // samples)  # pixels per block: bounded memory
    for start in range(0, len(q), step):
        d = direction[start : start + step]
        xy = (d[:, None, :] * r[None, :, None]).reshape(-1, 2)
        px = forward_with_jacobian(camera, np.column_stack([xy, np.ones(len(xy))]))[0].reshape(len(d), samples, 2)
        err = np.linalg.norm(px - q[start : start + step, None, :], axis=2)
        k = np.argmin(np.where(np.isfinite(err), err, np.inf), axis=1)
        out[start : start + step] = d * r[k][:, None]
    return out


def _newton_unproject(camera: CameraModel, q: np.ndarray, xy: np.ndarray, limit: float) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Newton on ``project(x, y, 1) = q`` from ``xy``; the points and whether each is a ray in the field.

    Only the points not yet on their pixel (1e-6 px) take further steps.
    """
    xy = np.where(np.isfinite(xy), xy, 0.0)
    active = np.ones(len(xy), dtype=bool)
    for _ in range(_NEWTON_STEPS):
        idx = np.flatnonzero(active)
        if not len(idx):
            break
        px, _, J_p = forward_with_jacobian(camera, np.column_stack([xy[idx], np.ones(len(idx))]))
        J = J_p.reshape(-1, 2, 3)[:, :, :2]
        err = px - q[idx]
        moving = np.linalg.norm(err, axis=1) > 1e-6
        active[idx[~moving]] = False
        idx, err, J = idx[moving], err[moving], J[moving]
        det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
        safe = np.abs(det) > 1e-300
        inv_det = np.where(safe, 1.0 / np.where(safe, det, 1.0), 0.0)
        step = np.column_stack([J[:, 1, 1] * err[:, 0] - J[:, 0, 1] * err[:, 1],
                                -J[:, 1, 0] * err[:, 0] + J[:, 0, 0] * err[:, 1]]) * inv_det[:, None]
        # at most a quarter of the way to the field's edge per step: Newton never jumps over a fold
        norm = np.linalg.norm(step, axis=1, keepdims=True)
        step *= np.minimum(1.0, 0.25 * limit / np.maximum(norm, 1e-300))
        moved = xy[idx] - step
        r = np.linalg.norm(moved, axis=1, keepdims=True)
        xy[idx] = np.where(r > limit, moved * limit / np.maximum(r, 1e-300), moved)
    px, _, J_p = forward_with_jacobian(camera, np.column_stack([xy, np.ones(len(xy))]))
    J = J_p.reshape(-1, 2, 3)[:, :, :2]
    det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
    good = (np.all(np.isfinite(px), axis=1) & (np.linalg.norm(px - q, axis=1) <= _ROUND_TRIP_PX)
            & (np.linalg.norm(xy, axis=1) < limit) & (det > 0))
    return xy, good
