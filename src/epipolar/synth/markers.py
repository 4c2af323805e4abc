"""Fiducial markers rendered at known poses.
"""

from __future__ import annotations

import cv2
import numpy as np

from epipolar.core.camera import CameraModel
from epipolar.core.checks import describe_value, is_int
from epipolar.core.errors import InputError
from epipolar.core.geometry import Pose
from epipolar.synth.boards import plane_hits, render_reflectance
from epipolar.synth.options import RenderOptions, check_number, check_type

__all__ = ["render_marker"]


class _MarkerScene:
    """An ArUco/AprilTag marker on a white square sheet, seen along marker-frame rays.

    Marker frame (as a board's, ``docs/conventions.md``): origin at the marker's centre,
    x along its top edge (towards corner 1), y down its left edge, z into the marker.
    """

    def __init__(self, bits: np.ndarray, size_m: float, quiet_m: float, cam_from_marker: Pose) -> None:
        self.bits = bits  # (n, n) 0/1 reflectance per module, row 0 at the top
        self.size_m = size_m
        self.half_sheet = size_m / 2 + quiet_m
        self.board_from_cam_R = cam_from_marker.R.T
        self.origin_b = -cam_from_marker.R.T @ cam_from_marker.t
        self.front = self.origin_b[2] < 0

    def reflectance(self, rays_b: np.ndarray) -> np.ndarray:
        hit, x, y = plane_hits(self.origin_b, rays_b)
        hs = self.half_sheet
        hit &= (np.abs(x) < hs) & (np.abs(y) < hs)
        out = np.full(hit.shape, -1.0, dtype=np.float32)
        if not self.front:
            out[hit] = 1.0
            return out
        n = self.bits.shape[0]
        col = np.floor((x + self.size_m / 2) / self.size_m * n).astype(np.int64)
        row = np.floor((y + self.size_m / 2) / self.size_m * n).astype(np.int64)
        inside = hit & (col >= 0) & (col < n) & (row >= 0) & (row < n)
        out[hit] = 1.0
        out[inside] = self.bits[row[inside], col[inside]]
        return out


def render_marker(camera: CameraModel, dictionary: str, marker_id: int, size_m: float, cam_from_marker: Pose, *,
                  quiet_zone_modules: float = 2.0, options: RenderOptions = RenderOptions(),
                  rng: np.random.Generator | None = None) -> np.ndarray:
    """Render an ArUco or AprilTag marker at a known pose, exactly (as :func:`render_board`).

    The marker's bits come from ``cv2.aruco.generateImageMarker`` (one module per cell,
    border of one module) and are printed on a white square sheet reaching
    ``quiet_zone_modules`` modules beyond the black border.

    Parameters
    ----------
    camera : CameraModel
        Any lens model.
    dictionary : str
        OpenCV dictionary name (``DICT_4X4_50``, ``DICT_APRILTAG_36h11``, ...;
        see :func:`epipolar.detection.markers.parse_dictionary`).
    marker_id : int
        Marker id within the dictionary.
    size_m : float
        Side of the marker's black square (outer edge of its border), metres: what
        ``--marker-size`` means.
    cam_from_marker : Pose
        Marker pose, metres. Marker frame: origin at the centre, x along the top edge, y
        down, z into the marker (the board convention of ``docs/conventions.md``).
    quiet_zone_modules : float
        White margin around the marker, in modules (cells).
    options : RenderOptions
        As for :func:`render_board` (supersampling, blur, noise, levels, lighting, background).
    rng : numpy.random.Generator, optional
        Background texture, lighting and noise; None means seeded with 0.

    Returns
    -------
    (H, W) uint8 ndarray
        Grey image.

    Raises
    ------
    InputError
        On bad arguments (an unknown dictionary, an id it does not have).
    """
    from epipolar.detection.markers import parse_dictionary

    check_type(camera, CameraModel, "camera")
    check_type(cam_from_marker, Pose, "cam_from_marker")
    check_type(options, RenderOptions, "options")
    size_m = check_number(size_m, "size_m", low=0.0, low_open=True)
    quiet = check_number(quiet_zone_modules, "quiet_zone_modules", low=0.0)
    name, dic = parse_dictionary(dictionary)
    n_ids = int(dic.bytesList.shape[0])
    if not is_int(marker_id) or not 0 <= marker_id < n_ids:
        raise InputError(f"marker_id: {name} has ids 0 to {n_ids - 1}, got {describe_value(marker_id)}")
    n = int(dic.markerSize) + 2
    bits = (cv2.aruco.generateImageMarker(dic, int(marker_id), n, borderBits=1) > 127).astype(np.float32)
    if rng is None:
        rng = np.random.default_rng(0)
    check_type(rng, np.random.Generator, "rng")
    scene = _MarkerScene(bits, size_m, quiet * size_m / n, cam_from_marker)
    return render_reflectance(camera, scene, options, rng, what=f"{name} marker {int(marker_id)}")

