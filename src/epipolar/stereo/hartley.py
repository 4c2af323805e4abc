"""Uncalibrated rectification (Hartley's): a fundamental matrix from matches, refined, and the two
homographies fitted to the image, stored in the same fields as a calibrated rectification.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import ArrayLike

from epipolar.core.camera import CameraModel, ImageSize
from epipolar.core.errors import CalibrationError, InputError
from epipolar.core.geometry import as_points
from epipolar.stereo.rectification import (
    MIN_MATCHES,
    Rectification,
    RectifyMethod,
    check_alpha,
    check_image_size,
)

__all__ = ["estimate_fundamental", "fit_rectified_window", "pinhole_pixels", "rectify_uncalibrated"]


# Uncalibrated (Hartley) rectification
def pinhole_pixels(camera: CameraModel | None, px: np.ndarray) -> np.ndarray:
    """Undistorted pixels of ``camera`` with its own K (raw pixels when camera is None)."""
    if camera is None or len(px) == 0:
        return px
    return camera.normalize(px) @ camera.K[:2, :2].T + camera.K[:2, 2]


def _hartley_normaliser(px: np.ndarray) -> np.ndarray:
    """Hartley's conditioning: centroid to the origin, mean distance sqrt(2)."""
    c = px.mean(axis=0)
    s = np.sqrt(2.0) / max(float(np.mean(np.linalg.norm(px - c, axis=1))), 1e-12)
    return np.array([[s, 0.0, -s * c[0]], [0.0, s, -s * c[1]], [0.0, 0.0, 1.0]])


def _sampson(F: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Signed Sampson distance of the matches (a, b) to F, pixels."""
    ah = np.column_stack([a, np.ones(len(a))])
    bh = np.column_stack([b, np.ones(len(b))])
    Fa, Ftb = ah @ F.T, bh @ F
    num = np.sum(bh * Fa, axis=1)
    return num / np.sqrt(Fa[:, 0] ** 2 + Fa[:, 1] ** 2 + Ftb[:, 0] ** 2 + Ftb[:, 1] ** 2)


def _epipolar_distance(F: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Larger of the two point-to-epipolar-line distances of each match, pixels."""
    ah = np.column_stack([a, np.ones(len(a))])
    bh = np.column_stack([b, np.ones(len(b))])
    Fa, Ftb = ah @ F.T, bh @ F
    num = np.abs(np.sum(bh * Fa, axis=1))
    return np.maximum(num / np.hypot(Fa[:, 0], Fa[:, 1]), num / np.hypot(Ftb[:, 0], Ftb[:, 1]))


def _refine_fundamental(F: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Levenberg-Marquardt on the Sampson distance, keeping rank 2 (F = U diag(1, s, 0) V^T)."""
    Ta, Tb = _hartley_normaliser(a), _hartley_normaliser(b)
    Fn = np.linalg.inv(Tb).T @ F @ np.linalg.inv(Ta)
    U, S, Vt = np.linalg.svd(Fn)
    if np.linalg.det(U) < 0:  # the third singular value is zero: flipping its vector changes nothing
        U[:, 2] *= -1
    if np.linalg.det(Vt) < 0:
        Vt[2] *= -1

    def build(x: np.ndarray) -> np.ndarray:
        Ux = U @ cv2.Rodrigues(x[:3])[0]
        Vx = Vt.T @ cv2.Rodrigues(x[3:6])[0]
        return Tb.T @ (Ux @ np.diag([1.0, x[6], 0.0]) @ Vx.T) @ Ta

    x0 = np.array([0, 0, 0, 0, 0, 0, S[1] / S[0]], dtype=np.float64)
    from scipy.optimize import least_squares  # SciPy loads when a fit runs, not with the module

    fit = least_squares(lambda x: _sampson(build(x), a, b), x0, method="lm", x_scale=1.0)
    F1 = build(fit.x)
    return F1 / np.linalg.norm(F1)


def estimate_fundamental(a: np.ndarray, b: np.ndarray, threshold_px: float, *, refine: bool) -> tuple[np.ndarray, np.ndarray]:
    """F and the inlier mask: MAGSAC++, then (``refine``) 8-point and LM on the inliers."""
    try:
        F, mask = cv2.findFundamentalMat(a.reshape(-1, 1, 2), b.reshape(-1, 1, 2), cv2.USAC_MAGSAC,
                                         threshold_px, 0.9999, 20000)
    except cv2.error:
        # MAGSAC++ asserts on some degenerate sets (an empty model inside USAC; seen on a
        # Middlebury pair whose matches lie near one plane): plain RANSAC says the same or fails
        try:
            F, mask = cv2.findFundamentalMat(a.reshape(-1, 1, 2), b.reshape(-1, 1, 2), cv2.FM_RANSAC,
                                             threshold_px, 0.9999, 20000)
        except cv2.error:
            F, mask = None, None
    if F is None or F.shape != (3, 3) or mask is None:
        raise CalibrationError(f"could not estimate the fundamental matrix from {len(a)} matches: "
                               "they do not agree on one epipolar geometry (wrong matches, or a flat scene)")
    inliers = mask.ravel().astype(bool)
    if inliers.sum() < MIN_MATCHES:
        raise CalibrationError(f"only {int(inliers.sum())} of {len(a)} matches agree on one epipolar geometry; "
                               f"need at least {MIN_MATCHES}")
    if refine:
        for _ in range(2):  # refit on the inliers, then take the inliers of the refined F
            F8, _m = cv2.findFundamentalMat(a[inliers], b[inliers], cv2.FM_8POINT)
            if F8 is None or F8.shape != (3, 3):
                break
            F = _refine_fundamental(F8, a[inliers], b[inliers])
            new = _epipolar_distance(F, a, b) < threshold_px
            if new.sum() < MIN_MATCHES or np.array_equal(new, inliers):
                break
            inliers = new
    return F / np.linalg.norm(F), inliers


def _outline(camera: CameraModel | None, size: ImageSize, *, per_side: int = 32) -> list[np.ndarray]:
    """The image border as four sides of undistorted pixels (raw pixels without a camera)."""
    w, h = size.width - 0.5, size.height - 0.5
    t = np.linspace(0.0, 1.0, per_side)
    sides = [np.column_stack([-0.5 + t * (w + 0.5), np.full_like(t, -0.5)]),  # top
             np.column_stack([np.full_like(t, w), -0.5 + t * (h + 0.5)]),  # right
             np.column_stack([-0.5 + t * (w + 0.5), np.full_like(t, h)]),  # bottom
             np.column_stack([np.full_like(t, -0.5), -0.5 + t * (h + 0.5)])]  # left
    out = []
    for side in sides:
        if camera is None:
            out.append(side)
            continue
        xy = camera.normalize(side)
        ok = np.all(np.isfinite(xy), axis=1) & (np.linalg.norm(xy, axis=1) < 10.0)  # drop rays past ~84°
        if camera.is_fisheye:  # outside the lens' field undistortPoints does not invert: check the round trip
            back = camera.project(np.column_stack([xy, np.ones(len(xy))]))
            ok &= np.linalg.norm(back - side, axis=1) < 0.5
        out.append(xy[ok] @ camera.K[:2, :2].T + camera.K[:2, 2])
    return out


def _warp(H: np.ndarray, px: np.ndarray) -> np.ndarray:
    if len(px) == 0:
        return px
    return cv2.perspectiveTransform(px.reshape(-1, 1, 2).astype(np.float64), H).reshape(-1, 2)


def _orientation(H: np.ndarray, centre: np.ndarray, vertical: bool) -> np.ndarray:
    """The axis flip (and, for vertical rigs, swap) after ``H`` closest to upright images.

    OpenCV's homographies make rows the epipolar lines; they may mirror or turn the image.
    A flip applied to both images keeps rows matched; a swap turns rows into columns.
    """
    p = np.array([centre, centre + [1.0, 0.0], centre + [0.0, 1.0]])
    q = _warp(H, p)
    J = np.column_stack([q[1] - q[0], q[2] - q[0]])  # d(rect)/d(source) at the centre
    best, best_score = np.eye(3), -np.inf
    for sx in (1.0, -1.0):
        for sy in (1.0, -1.0):
            C = np.array([[0.0, sx], [sy, 0.0]]) if vertical else np.diag([sx, sy])
            score = float(np.trace(C @ J))
            if score > best_score:
                best, best_score = C, score
    A = np.eye(3)
    A[:2, :2] = best
    return A


def _rect_bounds(sides: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Inner (all valid) and outer (bounding) boxes ``[x0, y0, x1, y1]`` of a warped outline."""
    allp = np.concatenate([s for s in sides if len(s)])
    outer = np.array([*allp.min(axis=0), *allp.max(axis=0)])
    centre = allp.mean(axis=0)
    inner = outer.copy()
    for s in sides:
        if len(s) == 0:
            continue
        d = s.mean(axis=0) - centre
        if abs(d[0]) > abs(d[1]):  # a left or right side
            inner[0 if d[0] < 0 else 2] = s[:, 0].max() if d[0] < 0 else s[:, 0].min()
        else:  # top or bottom
            inner[1 if d[1] < 0 else 3] = s[:, 1].max() if d[1] < 0 else s[:, 1].min()
    return inner, outer


def fit_rectified_window(inner: np.ndarray, outer: np.ndarray, size: ImageSize, alpha: float) -> np.ndarray:
    """Scale and shift, the same for both images, that fit the rectified images to ``size``."""
    w, h = float(size.width), float(size.height)
    iw, ih = inner[2] - inner[0], inner[3] - inner[1]
    ow, oh = outer[2] - outer[0], outer[3] - outer[1]
    if iw <= 0 or ih <= 0:
        raise CalibrationError("the rectifying homographies leave no area that both images cover; "
                               "the matches are probably wrong")
    s0, s1 = max(w / iw, h / ih), min(w / ow, h / oh)  # alpha 0: valid pixels only; 1: every pixel
    m0, m1 = (inner[:2] + inner[2:]) / 2, (outer[:2] + outer[2:]) / 2
    s = (1 - alpha) * s0 + alpha * s1
    m = (1 - alpha) * m0 + alpha * m1
    c = np.array([(w - 1) / 2, (h - 1) / 2])
    return np.array([[s, 0.0, c[0] - s * m[0]], [0.0, s, c[1] - s * m[1]], [0.0, 0.0, 1.0]])


def _roi(inner: np.ndarray, A: np.ndarray, size: ImageSize) -> tuple[int, int, int, int]:
    p = _warp(A, inner.reshape(2, 2))
    x0, y0 = np.ceil(np.clip(p[0], -0.5, None) + 0.5 - 1e-9).astype(int)
    x1 = int(np.floor(min(p[1, 0], size.width - 0.5) + 0.5 + 1e-9))
    y1 = int(np.floor(min(p[1, 1], size.height - 0.5) + 0.5 + 1e-9))
    return int(x0), int(y0), max(x1 - int(x0), 0), max(y1 - int(y0), 0)


def _rq(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``M = U @ Q`` up to scale: U upper triangular with a positive diagonal and U[2, 2] = 1, Q a rotation."""
    if np.linalg.det(M) < 0:  # a homography is defined up to scale; make the rotation proper
        M = -M
    J = np.flipud(np.eye(3))
    Qt, Rt = np.linalg.qr((J @ M).T)
    U, Q = J @ Rt.T @ J, J @ Qt.T
    D = np.diag(np.sign(np.diag(U)))
    U, Q = U @ D, D @ Q
    return U / U[2, 2], Q


def rectify_uncalibrated(left_px: ArrayLike, right_px: ArrayLike, image_size: ImageSize, *,
                         left_camera: CameraModel | None = None, right_camera: CameraModel | None = None,
                         threshold_px: float = 1.0,
                         alpha: float = 0.0) -> Rectification:
    """Hartley's rectification from matched points (``cv2.stereoRectifyUncalibrated``).

    The fundamental matrix is estimated robustly (MAGSAC++ with ``threshold_px``), refitted
    on the inliers (normalised eight-point, then Levenberg-Marquardt on the Sampson
    distance), and turned into two rectifying homographies. A flip (and for vertical rigs
    a swap of the axes), the same for both images, keeps the images upright; a common
    scale and shift fits them to ``image_size`` as ``alpha`` asks. The shift along the
    epipolar lines, which Hartley's method leaves free, is chosen so that the matches'
    disparities (left minus right) start at 0; the disparity of a point at infinity is
    not known without calibration.

    Parameters
    ----------
    left_px, right_px : (N, 2) ndarray
        Matched raw pixels (N >= 8), e.g. from :func:`match_features` or board corners.
    image_size : ImageSize
        Size of both source images; the rectified images have the same size.
    left_camera, right_camera : CameraModel, optional
        When given (both), the points are undistorted first and the homographies act on
        undistorted pixels; otherwise on raw pixels (``raw_pixels=True``).
    threshold_px : float
        Largest distance of an inlier to its epipolar line, pixels.
    alpha : float
        0 keeps only pixels both images cover, 1 keeps every source pixel.

    Returns
    -------
    Rectification
        ``method=HARTLEY``, ``Q`` all NaN (no metric depth without calibration), ``F``,
        ``n_inliers`` and ``offset_median_px`` filled.

    Raises
    ------
    InputError
        If the point arrays are malformed or of unequal length, fewer than 8, only one
        camera is given, a camera's size differs from ``image_size``, or a knob is out of range.
    CalibrationError
        If no epipolar geometry fits the matches.

    References
    ----------
    R. Hartley, "Theory and practice of projective rectification", IJCV 35(2), 1999.
    """
    a = as_points(left_px, dim=2, name="left_px")
    b = as_points(right_px, dim=2, name="right_px")
    if len(a) != len(b):
        raise InputError(f"left_px and right_px: need the same number of points, got {len(a)} and {len(b)}")
    if len(a) < MIN_MATCHES:
        raise InputError(f"need at least {MIN_MATCHES} matched points, got {len(a)}")
    size = check_image_size(image_size, "image_size")
    if not (np.isfinite(threshold_px) and threshold_px > 0):
        raise InputError(f"threshold_px: must be a positive number of pixels, got {threshold_px}")
    alpha = check_alpha(alpha)
    if (left_camera is None) != (right_camera is None):
        raise InputError("left_camera and right_camera: give both or neither")
    for name, cam in (("left", left_camera), ("right", right_camera)):
        if cam is not None and cam.image_size != size:
            raise InputError(f"the {name} camera is calibrated for {cam.image_size} but image_size is {size}")

    ua, ub = pinhole_pixels(left_camera, a), pinhole_pixels(right_camera, b)
    F, inliers = estimate_fundamental(ua, ub, float(threshold_px), refine=True)
    ok, H1, H2 = cv2.stereoRectifyUncalibrated(ua[inliers], ub[inliers], F, size.cv, threshold=0)
    if not ok:
        raise CalibrationError("cv2.stereoRectifyUncalibrated found no rectifying homographies for these matches")

    # Vertical rig: the epipole (F e = 0) lies above or below the image.
    e = np.linalg.svd(F)[2][-1]
    centre = np.array([(size.width - 1) / 2, (size.height - 1) / 2])
    d = e[:2] - e[2] * centre  # direction from the centre to the epipole, also at infinity
    vertical = abs(d[1]) > abs(d[0])
    A0 = _orientation(H1, centre, vertical)
    H1, H2 = A0 @ H1, A0 @ H2
    # The shift along the epipolar lines is free: shift the right image so that the matches'
    # disparities (left minus right) start at 0 (1st percentile), as block matchers expect.
    kd = 1 if vertical else 0
    disparity = _warp(H1, ua[inliers])[:, kd] - _warp(H2, ub[inliers])[:, kd]
    S = np.eye(3)
    S[kd, 2] = np.percentile(disparity, 1)
    H2 = S @ H2

    sides1 = [_warp(H1, s) for s in _outline(left_camera, size)]
    sides2 = [_warp(H2, s) for s in _outline(right_camera, size)]
    in1, out1 = _rect_bounds(sides1)
    in2, out2 = _rect_bounds(sides2)
    inner = np.array([*np.maximum(in1[:2], in2[:2]), *np.minimum(in1[2:], in2[2:])])
    outer = np.array([*np.minimum(out1[:2], out2[:2]), *np.maximum(out1[2:], out2[2:])])
    A = fit_rectified_window(inner, outer, size, alpha)
    H1, H2 = A @ H1, A @ H2
    H1, H2 = H1 / H1[2, 2], H2 / H2[2, 2]

    Ks = [np.eye(3) if c is None else c.K for c in (left_camera, right_camera)]
    U1, R1 = _rq(H1 @ Ks[0])
    U2, R2 = _rq(H2 @ Ks[1])
    P1, P2 = np.column_stack([U1, np.zeros(3)]), np.column_stack([U2, np.zeros(3)])
    ra, rb = _warp(H1, ua[inliers]), _warp(H2, ub[inliers])
    k = 0 if vertical else 1
    offset = float(np.median(np.abs(rb[:, k] - ra[:, k])))
    return Rectification(method=RectifyMethod.HARTLEY, image_size=size, R1=R1, R2=R2, P1=P1, P2=P2, Q=np.full((4, 4), np.nan),
                         alpha=alpha, vertical=vertical,
                         roi_left=_roi(in1, A, size), roi_right=_roi(in2, A, size), H1=H1, H2=H2, F=F, n_matches=len(a),
                         n_inliers=int(inliers.sum()), offset_median_px=offset,
                         raw_pixels=left_camera is None)
