"""Kalibr's ``camchain.yaml``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from epipolar.calibration.stereo_types import StereoCalibration
from epipolar.core.camera import CameraModel, LensModel
from epipolar.core.errors import InputError
from epipolar.core.files import PathLike, atomic_write_text
from epipolar.core.version import __version__
from epipolar.io.rig_file import split_rig
from epipolar.stereo.rig import StereoRig

__all__ = ["export_kalibr_camchain"]


def _k3_shift_px(camera: CameraModel) -> float:
    """How far (pixels) dropping k3 moves points along the image border."""
    w, h = camera.image_size.cv
    s = np.linspace(0.0, 1.0, 33)
    border = np.concatenate([
        np.column_stack([s * (w - 1), np.zeros_like(s)]), np.column_stack([s * (w - 1), np.full_like(s, h - 1)]),
        np.column_stack([np.zeros_like(s), s * (h - 1)]), np.column_stack([np.full_like(s, w - 1), s * (h - 1)]),
    ])
    rays = camera.unproject(border)
    dist = camera.dist.copy()
    dist[4] = 0.0
    without = CameraModel(camera.image_size, camera.model, camera.K, dist).project(rays)
    return float(np.max(np.linalg.norm(without - border, axis=1)))


def export_kalibr_camchain(path: PathLike, obj: StereoRig | StereoCalibration, *, drop_k3: bool = False,
                           rostopics: tuple[str, str] = ("/cam0/image_raw", "/cam1/image_raw")) -> Path:
    """Write a rig as a Kalibr ``camchain.yaml`` (cam0 = left, cam1 = right).

    Each camera gets ``camera_model: pinhole``, ``intrinsics: [fu, fv, pu, pv]``,
    ``distortion_model`` and ``distortion_coeffs``, ``resolution: [w, h]``,
    ``cam_overlaps`` and ``rostopic``; cam1 also ``T_cn_cnm1``, the 4x4 of
    ``right_from_left`` (cam1_from_cam0, metres). Standard lenses become ``radtan``
    (k1 k2 p1 p2), fisheye lenses ``equidistant`` (k1..k4, the same Kannala–Brandt model).

    Parameters
    ----------
    path : str or os.PathLike
    obj : StereoRig or StereoCalibration
    drop_k3 : bool
        Kalibr's radtan has no k3. A camera with k3 != 0 is refused (the message says how
        many pixels it moves the image border) unless this is True.
    rostopics : (str, str)
        Image topics of cam0 and cam1.

    Raises
    ------
    InputError
        If a camera's model has no Kalibr counterpart (rational, thin-prism, tilted), has
        skew, has k3 != 0 without ``drop_k3``, or the file cannot be written.
    """
    caller = "export_kalibr_camchain"
    rig, _ = split_rig(obj, caller)
    if len(rostopics) != 2 or not all(isinstance(t, str) and t.strip() for t in rostopics):
        raise InputError(f"{caller}: rostopics must be two non-empty topic names, got {rostopics!r}")
    doc = {}
    for i, (side, camera) in enumerate((("left", rig.left), ("right", rig.right))):
        if camera.model is LensModel.FISHEYE:
            model, coeffs = "equidistant", camera.dist
        elif camera.model is LensModel.STANDARD:
            k3 = float(camera.dist[4])
            if k3 != 0 and not drop_k3:
                raise InputError(
                    f"{caller}: Kalibr's radtan model has 4 coefficients (k1 k2 p1 p2) but the {side} camera has "
                    f"k3 = {k3:.6g}; leaving it out moves the image border by up to {_k3_shift_px(camera):.3g} px. "
                    "Pass --drop-k3 to export without it, or calibrate with k3 fixed at 0 (OpenCV's CALIB_FIX_K3)")
            model, coeffs = "radtan", camera.dist[:4]
        else:
            raise InputError(f"{caller}: Kalibr has no distortion model for the {side} camera's {camera.model} model "
                             "(it knows radtan = standard without k3, and equidistant = fisheye); export with "
                             "--format opencv")
        if camera.skew != 0:
            raise InputError(f"{caller}: the {side} camera has skew {camera.skew:g}, which Kalibr's pinhole "
                             "intrinsics [fu, fv, pu, pv] cannot hold")
        cam: dict[str, object] = {}
        if i == 1:
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = rig.right_from_left.R, rig.right_from_left.t
            cam["T_cn_cnm1"] = [[float(v) for v in row] for row in T]
        cam.update({
            "camera_model": "pinhole",
            "intrinsics": [camera.fx, camera.fy, camera.cx, camera.cy],
            "distortion_model": model,
            "distortion_coeffs": [float(v) for v in coeffs],
            "resolution": [camera.image_size.width, camera.image_size.height],
            "cam_overlaps": [1 - i],
            "rostopic": rostopics[i],
        })
        doc[f"cam{i}"] = cam
    header = (f"# written by epipolar {__version__}: cam0 = left, cam1 = right; "
              "T_cn_cnm1 = cam1_from_cam0 (right_from_left), metres\n")
    return atomic_write_text(path, header + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))
