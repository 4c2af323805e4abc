"""Natural-feature matches between the two images of a pair (mutual ratio test), and their offsets
across rectified rows: the evidence of a rig's health.
"""

from __future__ import annotations

import cv2
import numpy as np

from epipolar.core.camera import CameraModel
from epipolar.core.errors import CalibrationError, InputError
from epipolar.core.geometry import as_points
from epipolar.stereo.hartley import estimate_fundamental, pinhole_pixels
from epipolar.stereo.rectification import (
    MIN_MATCHES,
    Rectification,
    rectification_cameras,
    rectify_points,
)

__all__ = [
    "consistent_matches", "consistent_rectified_matches", "grey_image", "match_features", "mutual_ratio_matches",
    "rectified_feature_offsets",
]


# Feature matches, for Hartley's method and for checking any rectification
def grey_image(image: np.ndarray, name: str) -> np.ndarray:
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim not in (2, 3) or (
            image.ndim == 3 and image.shape[2] not in (1, 3, 4)):
        got = f"{image.dtype} array of shape {image.shape}" if isinstance(image, np.ndarray) else type(image).__name__
        raise InputError(f"{name}: expected an 8-bit grey or colour image, got {got}")
    if image.ndim == 2:
        return image
    if image.shape[2] == 1:
        return image[:, :, 0]
    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY if image.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)


def _two_smallest(D: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per row of D: index of the smallest value, the smallest and the second smallest (inf if none)."""
    if D.shape[1] == 1:
        return np.zeros(len(D), np.int64), D[:, 0], np.full(len(D), np.inf, D.dtype)
    part = np.argpartition(D, 1, axis=1)[:, :2]
    vals = np.take_along_axis(D, part, axis=1)
    swap = vals[:, 1] < vals[:, 0]
    best = np.where(swap, part[:, 1], part[:, 0])
    return best, np.minimum(vals[:, 0], vals[:, 1]), np.maximum(vals[:, 0], vals[:, 1])


def mutual_ratio_matches(d1: np.ndarray, d2: np.ndarray, ratio: float, *,
                          rows_per_chunk: int = 2048) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (i, j) that pass Lowe's ratio test both ways and are each other's best (L2).

    Distances come from one matrix product per chunk of rows (memory: chunk x len(d2)).
    """
    n1, n2 = len(d1), len(d2)
    sq2 = np.einsum("ij,ij->i", d2, d2)
    fwd_best = np.empty(n1, np.int64)
    fwd_ok = np.empty(n1, bool)
    col_best = np.full(n2, -1, np.int64)
    col_d = np.full((2, n2), np.inf, np.float32)  # smallest and second smallest per column
    for start in range(0, n1, rows_per_chunk):
        a = d1[start:start + rows_per_chunk]
        D = np.einsum("ij,ij->i", a, a)[:, None] + sq2[None, :] - 2.0 * (a @ d2.T)
        D = np.sqrt(np.maximum(D, 0.0))
        best, first, second = _two_smallest(D)
        fwd_best[start:start + len(a)] = best
        fwd_ok[start:start + len(a)] = first < ratio * second
        # merge this chunk's two best per column into the running two best
        bc, fc, sc = _two_smallest(D.T)
        better = fc < col_d[0]
        new_second = np.where(better, np.minimum(col_d[0], sc), np.minimum(col_d[1], fc))
        col_best = np.where(better, bc + start, col_best)
        col_d = np.vstack([np.where(better, fc, col_d[0]), new_second])
    bwd_ok = col_d[0] < ratio * col_d[1]
    i = np.flatnonzero(fwd_ok)
    j = fwd_best[i]
    keep = bwd_ok[j] & (col_best[j] == i)
    return i[keep], j[keep]


def match_features(left_image: np.ndarray, right_image: np.ndarray, *, max_features: int = 2000,
                   ratio: float = 0.75) -> tuple[np.ndarray, np.ndarray]:
    """Matched SIFT features of two images: Lowe's ratio test both ways, then mutual best.

    Parameters
    ----------
    left_image, right_image : (H, W) or (H, W, 3) uint8 ndarray
    max_features : int
        Features kept per image (the strongest).
    ratio : float
        Lowe's ratio: a match counts when its distance is below ``ratio`` times the second best.

    Returns
    -------
    left_px, right_px : (N, 2) ndarray
        Matched pixel positions (N may be 0 on textureless images). They include some
        wrong matches: fit them robustly (:func:`rectify_uncalibrated` does).

    Raises
    ------
    InputError
        If an image is not 8-bit grey or colour, or a knob is out of range.
    """
    g1, g2 = grey_image(left_image, "left_image"), grey_image(right_image, "right_image")
    if isinstance(max_features, bool) or int(max_features) != max_features or max_features < MIN_MATCHES:
        raise InputError(f"max_features: expected an integer of at least {MIN_MATCHES}, got {max_features!r}")
    if not 0.0 < ratio < 1.0:
        raise InputError(f"ratio: must be between 0 and 1, got {ratio}")
    sift = cv2.SIFT_create(nfeatures=int(max_features))  # type: ignore[attr-defined]
    k1, d1 = sift.detectAndCompute(g1, None)
    k2, d2 = sift.detectAndCompute(g2, None)
    if d1 is None or d2 is None or len(k1) < 2 or len(k2) < 2:
        return np.zeros((0, 2)), np.zeros((0, 2))
    i, j = mutual_ratio_matches(np.asarray(d1, np.float32), np.asarray(d2, np.float32), ratio)
    if len(i) == 0:
        return np.zeros((0, 2)), np.zeros((0, 2))
    left = np.array([k1[n].pt for n in i], dtype=np.float64)
    right = np.array([k2[n].pt for n in j], dtype=np.float64)
    return left, right


def rectified_feature_offsets(left_image: np.ndarray, right_image: np.ndarray, rect: Rectification, *,
                              left_camera: CameraModel | None = None, right_camera: CameraModel | None = None,
                              threshold_px: float = 1.0, max_features: int = 2000,
                              matches: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Offsets across the epipolar lines of features matched in a raw pair, (N,) pixels.

    The direct check of a rectification on real images, with no board: features are
    matched (:func:`match_features`), wrong matches are removed with a fundamental matrix
    fitted to these images alone (so the check does not trust the rig), and the rest are
    mapped through ``rect``. A good rectification gives offsets of a few tenths of a pixel;
    a rig that moved since calibration gives several pixels.

    Parameters
    ----------
    left_image, right_image : (H, W) or (H, W, 3) uint8 ndarray
        The raw pair.
    rect : Rectification
    left_camera, right_camera : CameraModel, optional
        The cameras ``rect`` was made for (none for a raw-pixel Hartley rectification).
    threshold_px : float
        Largest distance to its epipolar line of a match kept, pixels.
    max_features : int
        As in :func:`match_features`.
    matches : tuple of two (N, 2) ndarray, optional
        Features already matched in these images (:func:`match_features`); skips matching.

    Returns
    -------
    (N,) ndarray
        Signed offsets (``rectified_offsets``); empty when fewer than 8 features match.

    Raises
    ------
    InputError
        If an image is not 8-bit, or the cameras do not suit ``rect``.
    """
    left_camera, right_camera = rectification_cameras(rect, left_camera, right_camera)
    if matches is None:
        a, b = match_features(left_image, right_image, max_features=max_features)
    else:
        a, b = as_points(matches[0], dim=2, name="matches[0]"), as_points(matches[1], dim=2, name="matches[1]")
        if len(a) != len(b):
            raise InputError(f"matches: need the same number of points, got {len(a)} and {len(b)}")
    left_rect, right_rect = consistent_rectified_matches(a, b, rect, left_camera, right_camera,
                                                         threshold_px=threshold_px)
    k = 0 if rect.vertical else 1
    return right_rect[:, k] - left_rect[:, k]


def consistent_matches(left_px: np.ndarray, right_px: np.ndarray, left_camera: CameraModel | None,
                       right_camera: CameraModel | None, *,
                       threshold_px: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The raw matches consistent with a fundamental matrix fitted to these points alone.

    Wrong matches are removed with F fitted (MAGSAC++) to the matches themselves, on
    undistorted pixels of each camera (raw pixels without cameras), so a check or a
    correction built on them does not trust the rig it checks.

    Returns
    -------
    left_px, right_px : (M, 2) ndarray
        The raw pixels of the consistent matches (empty with fewer than 8 matches or when
        no F fits).
    """
    empty = np.zeros((0, 2))
    left_px, right_px = np.asarray(left_px, dtype=np.float64), np.asarray(right_px, dtype=np.float64)
    if len(left_px) < MIN_MATCHES:
        return empty, empty
    try:
        _F, inliers = estimate_fundamental(pinhole_pixels(left_camera, left_px), pinhole_pixels(right_camera, right_px),
                                            float(threshold_px), refine=False)
    except CalibrationError:
        return empty, empty
    return left_px[inliers], right_px[inliers]


def consistent_rectified_matches(left_px: np.ndarray, right_px: np.ndarray, rect: Rectification,
                                 left_camera: CameraModel | None, right_camera: CameraModel | None, *,
                                 threshold_px: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Raw matches consistent with a fundamental matrix of their own, mapped through ``rect``.

    Wrong matches are removed with F fitted to these points alone (:func:`consistent_matches`,
    so a check built on this does not trust the rig), then the rest are rectified.

    Returns
    -------
    left_rect, right_rect : (M, 2) ndarray
        Rectified positions of the consistent matches (empty with fewer than 8 matches or
        when no F fits).
    """
    a, b = consistent_matches(left_px, right_px, left_camera, right_camera, threshold_px=threshold_px)
    if len(a) == 0:
        return a, b
    return (rectify_points(left_camera, rect.R1, rect.P1, a),
            rectify_points(right_camera, rect.R2, rect.P2, b))
