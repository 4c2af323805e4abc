"""Calibration differencing: how differently two calibrations of one camera project the world, after
fitting the motion between their camera frames, and whether that is within their noise.

Two calibrations of the same camera never share a camera frame exactly: each fixed its
frame through its own board poses. Comparing their intrinsics number by number says little
(a principal point 3 px apart may be a frame turned by 0.2°). As mrcal's
``projection_diff`` does, we take a grid of pixels, unproject each through camera A (at a
distance, or at infinity), fit the rigid motion (a rotation at infinity) that best carries
A's rays onto B's, weighing each pixel by the two calibrations' combined projection
uncertainty there (or, without uncertainties, using the pixels near the image centre), and
project through B. What is left is the difference of the two models; compared with the two
projection covariances it says "the same camera within its noise" or "they disagree".

References
----------
.. [1] D. Kogan, mrcal: "Differencing", doc/differencing.org (mrcal.secretsauce.net).
"""

from __future__ import annotations

import math

import numpy as np

from epipolar.calibration.setups import CameraLike, camera_model
from epipolar.calibration.uncertainty import projection_covariance, projection_jacobian
from epipolar.calibration.uncertainty_types import CalibrationDiff, cell_centres
from epipolar.core.camera import CameraModel
from epipolar.core.checks import check_int, check_real
from epipolar.core.errors import InputError
from epipolar.core.geometry import Pose

__all__ = ["DIFF_CELLS", "WITHIN_NOISE_RATIO", "diff_calibrations"]

#: Grid of the comparison (columns, rows).
DIFF_CELLS = (40, 30)

#: The difference is "within noise" when 95 % of the grid has a Mahalanobis length under this
#: (under the covariance the two calibrations' noise leaves after the same motion fit): the
#: square root of chi-square with 2 degrees of freedom at 99.5 %, a 1-in-200 chance for one
#: pixel's 2-D difference. The grid's pixels are strongly correlated (the difference is driven
#: by the few parameters of the two models), so its 95th percentile behaves much like one
#: pixel; bench/uncertainty.py (section uncertainty.diff) measures the rate over seeds.
WITHIN_NOISE_RATIO = math.sqrt(-2.0 * math.log(0.005))

_ROUND_TRIP_PX = 0.01


def _rays(camera: CameraModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit rays of pixels and whether each projects back onto its pixel."""
    rays = camera.unproject(q)
    back = camera.project(rays)
    ok = np.all(np.isfinite(rays), axis=1) & np.all(np.isfinite(back), axis=1) & (
        np.linalg.norm(back - q, axis=1) <= _ROUND_TRIP_PX)
    return rays, ok


def _fit_motion(a: np.ndarray, b: np.ndarray, w: np.ndarray, *, translation: bool) -> Pose:
    """Weighted least-squares rigid motion carrying points ``a`` onto ``b`` (Kabsch)."""
    w = w / w.sum()
    ca = w @ a if translation else np.zeros(3)
    cb = w @ b if translation else np.zeros(3)
    H = (a - ca).T @ ((b - cb) * w[:, None])
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return Pose(R, cb - R @ ca)


def _where(q: np.ndarray, size) -> str:
    """Where in the image a pixel lies, in words."""
    w, h = size.cv
    fx, fy = (q[0] + 0.5) / w, (q[1] + 0.5) / h
    horiz = "left" if fx < 1 / 3 else ("right" if fx > 2 / 3 else "")
    vert = "top" if fy < 1 / 3 else ("bottom" if fy > 2 / 3 else "")
    if horiz and vert:
        return f"the {vert}-{horiz} corner"
    if horiz or vert:
        return f"the {horiz or vert} edge"
    return "the centre"


def _after_the_fit(cam_a: CameraModel, cam_b: CameraModel, q: np.ndarray, w: np.ndarray,
                   distance_m: float | None) -> np.ndarray:
    """(N, 2, 2) covariance of the difference left after the motion fit, per pixel.

    The fit removes from the difference field its part along the fitted motion's own field
    ``G`` (d pixels / d (ω[, τ])): what is left is ``M δq`` with ``M = I - G (GᵀWG)⁻¹ GᵀW``, so
    each calibration's field covariance ``J C Jᵀ`` becomes ``(MJ) C (MJ)ᵀ``. The boards' frame
    (whose columns of ``J`` are ``G`` itself) drops out entirely, as it should: the fit is
    what fixes the frame here.
    """
    cov_a, cov_b = cam_a.covariance, cam_b.covariance
    assert cov_a is not None and cov_b is not None  # the caller checked
    J_a, _ = projection_jacobian(cam_a, q, distance_m=distance_m)
    J_b, _ = projection_jacobian(cam_b, q, distance_m=distance_m)
    n = len(q)
    k = 3 if distance_m is None else 6
    n_a = cov_a.n_intrinsics
    G = J_a[:, :, n_a : n_a + k].reshape(2 * n, k)
    GtW = G.T * np.repeat(w, 2)
    fit = np.linalg.lstsq(GtW @ G, GtW, rcond=None)[0]  # (k, 2n)
    out = np.zeros((n, 2, 2))
    for J, cov in ((J_a, cov_a), (J_b, cov_b)):
        Jf = J.reshape(2 * n, -1)
        MJ = (Jf - G @ (fit @ Jf)).reshape(n, 2, -1)
        out += np.einsum("nip,pq,njq->nij", MJ, cov.matrix, MJ)
    return out


def diff_calibrations(a: CameraLike, b: CameraLike, *, distance_m: float | None = None, cells: tuple[int, int] = DIFF_CELLS,
                      focus_radius_px: float | None = None) -> CalibrationDiff:
    """The projection difference between two calibrations of the same camera.

    Parameters
    ----------
    a, b : CameraModel or MonoCalibration
        The two calibrations (what :func:`epipolar.load_camera` returns, or either camera
        of a rig). They must share the image size and need not share the lens model.
    distance_m : float, optional
        Distance of the world points compared, metres: the motion fitted is then a rotation
        and a translation. Default: at infinity (a rotation only).
    cells : (int, int)
        Columns and rows of the comparison grid.
    focus_radius_px : float, optional
        Fit the motion on the pixels within this radius of the image centre only (uniform
        weights). Default: the whole image weighed by the inverse combined variance when
        both cameras carry their calibration's covariance, else ``min(W, H) / 6`` (mrcal's
        choice).

    Returns
    -------
    CalibrationDiff

    Raises
    ------
    InputError
        Cameras of different image sizes, bad cells or distance, or too few pixels seen by
        both cameras.

    Examples
    --------
    >>> d = diff_calibrations(load_camera("monday.json"), load_camera("friday.json"))  # doctest: +SKIP
    >>> d.within_noise, round(d.worst_px, 2)  # doctest: +SKIP
    (True, 0.12)
    """
    cam_a, cam_b = camera_model(a, "a"), camera_model(b, "b")
    if cam_a.image_size != cam_b.image_size:
        raise InputError(f"the two cameras are for images of different sizes ({cam_a.image_size} and "
                         f"{cam_b.image_size}): a difference of projections needs the same image; for images "
                         "resized since, compare with the camera scaled (CameraModel.scaled)")
    d = None if distance_m is None else check_real(distance_m, "distance_m", low=0.0, low_open=True)
    if not (isinstance(cells, (tuple, list)) and len(cells) == 2):
        raise InputError(f"cells: expected (columns, rows), got {cells!r}")
    cols, rows = check_int(cells[0], "cells", low=2, high=1024), check_int(cells[1], "cells", low=2, high=1024)
    if focus_radius_px is not None:
        focus_radius_px = check_real(focus_radius_px, "focus_radius_px", low=0.0, low_open=True)
    size = cam_a.image_size
    x, y = cell_centres(size, (cols, rows))
    gx, gy = np.meshgrid(x, y)
    q = np.column_stack([gx.ravel(), gy.ravel()])
    ray_a, ok_a = _rays(cam_a, q)
    ray_b, ok_b = _rays(cam_b, q)
    ok = ok_a & ok_b
    if ok.sum() < 3:
        raise InputError("fewer than 3 pixels of the grid are seen by both cameras: are they the same camera?")
    scale = d if d is not None else 1.0
    have_cov = cam_a.covariance is not None and cam_b.covariance is not None
    cov = None
    if have_cov:
        cov = np.full((len(q), 2, 2), np.nan)
        cov[ok] = (projection_covariance(cam_a, q[ok], distance_m=d)
                   + projection_covariance(cam_b, q[ok], distance_m=d))
    centre = np.array([(size.width - 1) / 2, (size.height - 1) / 2])
    if focus_radius_px is None and not have_cov:
        focus_radius_px = min(size.width, size.height) / 6
    if focus_radius_px is not None:
        w = (np.linalg.norm(q - centre, axis=1) <= focus_radius_px).astype(np.float64)
        if (w[ok] > 0).sum() < 3:
            raise InputError(f"focus_radius_px: {focus_radius_px:g} px holds fewer than 3 grid pixels; give a larger "
                             "radius")
        fit_radius = focus_radius_px
    else:
        assert cov is not None
        var = np.trace(cov, axis1=1, axis2=2)
        w = np.where(np.isfinite(var) & (var > 0), 1.0 / np.where(var > 0, var, 1.0), 0.0)
        fit_radius = None
    w = np.where(ok, w, 0.0)
    # The motion b_cam_from_a_cam; rays compared at unit length are angles, at distance points.
    pa, pb = ray_a * scale, ray_b * scale
    motion = _fit_motion(pa[ok], pb[ok], w[ok], translation=d is not None)
    diff = np.full(len(q), np.nan)
    delta = np.full((len(q), 2), np.nan)
    moved = cam_b.project(motion.apply(pa[ok]))
    delta[ok] = moved - q[ok]
    diff[ok] = np.linalg.norm(delta[ok], axis=1)
    ratio = combined = None
    p95_ratio = None
    within = None
    if cov is not None:
        post = _after_the_fit(cam_a, cam_b, q[ok], w[ok], d)
        combined = np.full(len(q), np.nan)
        ratio = np.full(len(q), np.nan)
        a_, b_, c_ = post[:, 0, 0], post[:, 0, 1], post[:, 1, 1]
        combined[ok] = np.sqrt(np.clip((a_ + c_) / 2 + np.sqrt((a_ - c_) ** 2 / 4 + b_ * b_), 0, None))
        det = a_ * c_ - b_ * b_
        dx, dy = delta[ok, 0], delta[ok, 1]
        m2 = np.where(det > 0, (c_ * dx * dx - 2 * b_ * dx * dy + a_ * dy * dy) / np.where(det > 0, det, 1.0), np.inf)
        ratio[ok] = np.sqrt(m2)
        p95_ratio = float(np.percentile(ratio[ok], 95))
        within = bool(p95_ratio <= WITHIN_NOISE_RATIO)
    good = diff[ok]
    k = int(np.nanargmax(diff))
    worst_at = q[k]
    med, p95, worst = float(np.median(good)), float(np.percentile(good, 95)), float(diff[k])
    where = _where(worst_at, size)
    at = "at infinity" if d is None else f"at {d:g} m"
    if within is None:
        message = (f"the two calibrations project the world {at} {med:.2f} px apart at the median pixel and "
                   f"{worst:.2f} px at worst ({where}); one of them carries no calibration record, so whether that "
                   "is within their noise is unknown")
    elif within:
        message = (f"the same camera within its noise: the two calibrations differ by {med:.2f} px at the median "
                   f"pixel and {worst:.2f} px at worst ({where}), and 95 % of the image lies within "
                   f"{p95_ratio:.1f} combined σ (limit {WITHIN_NOISE_RATIO:.2f})")
    else:
        assert ratio is not None
        message = (f"they disagree by {worst:.2f} px at {where} ({float(ratio[k]):.1f} combined σ there) and "
                   f"{med:.2f} px at the median pixel, beyond their noise (95 % of the image within {p95_ratio:.1f} σ, "
                   f"limit {WITHIN_NOISE_RATIO:.2f}): one of them is wrong or the lens moved (focus, zoom, a knock) "
                   "between them")

    def grid(v: np.ndarray) -> np.ndarray:
        return v.reshape(rows, cols)

    return CalibrationDiff(
        image_size=size, distance_m=d, grid_x_px=x, grid_y_px=y, difference_px=grid(diff),
        combined_sigma_px=None if combined is None else grid(combined), ratio=None if ratio is None else grid(ratio),
        median_px=med, p95_px=p95, worst_px=worst,
        worst_at_px=worst_at, within_noise=within, p95_ratio=p95_ratio,
        rotation_deg=math.degrees(motion.angle), translation_m=float(np.linalg.norm(motion.t)),
        fit_radius_px=fit_radius, message=message)
