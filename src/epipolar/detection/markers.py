"""Fiducial markers (ArUco, AprilTag): dictionaries by name, marker corners in the marker frame,
and detection in an image.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from epipolar.core.errors import InputError

__all__ = ["detect_markers", "marker_corners_m", "MarkerDetection", "parse_dictionary"]


def parse_dictionary(name: str) -> tuple[str, cv2.aruco.Dictionary]:
    """An OpenCV marker dictionary by name: ``DICT_4X4_50``, ``4x4_50``, ``DICT_APRILTAG_36h11``, ``apriltag_36h11``.

    Returns
    -------
    (str, cv2.aruco.Dictionary)
        The canonical name and the dictionary.

    Raises
    ------
    InputError
        If there is no such dictionary.
    """
    text = str(name).strip().upper()
    if not text.startswith("DICT_"):
        text = "DICT_" + text
    if not hasattr(cv2.aruco, text) or not text.startswith("DICT_"):
        known = sorted(k for k in dir(cv2.aruco) if k.startswith("DICT_") and (k.upper() == k))
        raise InputError(f"markers: unknown dictionary {name!r}; choose one of {', '.join(known)}")
    return text, cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, text))


def marker_corners_m(size_m: float) -> np.ndarray:
    """(4, 3) corners of a marker in its own frame, metres, in OpenCV's detection order
    (top-left, top-right, bottom-right, bottom-left)."""
    h = float(size_m) / 2
    return np.array([[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]])


@dataclass(frozen=True, eq=False)
class MarkerDetection:
    """One detected marker.

    Attributes
    ----------
    id : int
    corners_px : (4, 2) ndarray
        Top-left, top-right, bottom-right, bottom-left corner of the black square (as the
        marker is printed), raw pixels, sub-pixel refined.
    """

    id: int
    corners_px: np.ndarray


def detect_markers(image: np.ndarray, dictionary: str) -> list[MarkerDetection]:
    """Markers of one dictionary in an image, sorted by id.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) uint8 ndarray
    dictionary : str
        See :func:`parse_dictionary`.

    Returns
    -------
    list of MarkerDetection

    Raises
    ------
    InputError
        If the image is not an 8-bit image or the dictionary is unknown.
    """
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim not in (2, 3):
        raise InputError("image: expected an 8-bit grey or colour image")
    _, dic = parse_dictionary(dictionary)
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    params.cornerRefinementWinSize = 3
    params.cornerRefinementMinAccuracy = 0.01
    params.cornerRefinementMaxIterations = 50
    corners, ids, _ = cv2.aruco.ArucoDetector(dic, params).detectMarkers(grey)
    if ids is None:
        return []
    out = [MarkerDetection(int(i), np.asarray(c, dtype=np.float64).reshape(4, 2)) for c, i in zip(corners, ids.ravel())]
    return sorted(out, key=lambda d: d.id)
