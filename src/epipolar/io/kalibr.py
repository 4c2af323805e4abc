"""Kalibr's ``camchain.yaml``: a rig (cam0, cam1), one camera (cam0) or a camera array (cam0 .. camN-1).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml

from epipolar.calibration.array_types import ArrayCalibration
from epipolar.calibration.setups import ArraySetup, CameraLike, RigLike, array_calibration
from epipolar.core.camera import CameraModel, LensModel
from epipolar.core.checks import describe_value
from epipolar.core.errors import InputError
from epipolar.core.files import PathLike, atomic_write_text
from epipolar.core.geometry import Pose
from epipolar.core.version import __version__
from epipolar.io.camera_file import split_calibration
from epipolar.io.rig_file import split_rig

__all__ = ["export_kalibr_array", "export_kalibr_camchain", "export_kalibr_camera"]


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


def _kalibr_camera(camera: CameraModel, side: str, *, drop_k3: bool, rostopic: str) -> dict[str, Any]:
    """One camera as Kalibr writes it in a camchain (no T_cn_cnm1)."""
    if camera.model is LensModel.FISHEYE:
        model, coeffs = "equidistant", camera.dist
    elif camera.model is LensModel.STANDARD:
        k3 = float(camera.dist[4])
        if k3 != 0 and not drop_k3:
            raise InputError(
                f"Kalibr's radtan model has 4 coefficients (k1 k2 p1 p2) but the {side} has k3 = {k3:.6g}; "
                f"leaving it out moves the image border by up to {_k3_shift_px(camera):.3g} px. Pass --drop-k3 to "
                "export without it, or calibrate again with --fix-k3 (k3 kept at 0)")
        model, coeffs = "radtan", camera.dist[:4]
    else:
        raise InputError(f"Kalibr has no distortion model for the {side}'s {camera.model} model (it knows radtan = "
                         "standard without k3, and equidistant = fisheye); export with --format opencv")
    if camera.skew != 0:
        raise InputError(f"the {side} has skew {camera.skew:g}, which Kalibr's pinhole intrinsics [fu, fv, pu, pv] "
                         "cannot hold; export with --format opencv")
    return {
        "camera_model": "pinhole",
        "intrinsics": [camera.fx, camera.fy, camera.cx, camera.cy],
        "distortion_model": model,
        "distortion_coeffs": [float(v) for v in coeffs],
        "resolution": [camera.image_size.width, camera.image_size.height],
        "rostopic": rostopic,
    }


def _check_topics(rostopics: tuple[str, ...], n: int) -> None:
    if len(rostopics) != n or not all(isinstance(t, str) and t.strip() for t in rostopics):
        raise InputError(f"Kalibr topics: expected {n} non-empty topic names, got {describe_value(rostopics)}")


def export_kalibr_camera(path: PathLike, camera: CameraLike, *, drop_k3: bool = False,
                         rostopic: str = "/cam0/image_raw") -> Path:
    """Write one camera as a Kalibr camchain with ``cam0`` only (what ``kalibr_calibrate_cameras`` writes).

    ``camera_model: pinhole``, ``intrinsics: [fu, fv, pu, pv]``, ``distortion_model``
    (``radtan`` for standard lenses, ``equidistant`` for fisheye) and ``distortion_coeffs``,
    ``resolution: [w, h]`` and ``rostopic``.

    Parameters
    ----------
    path : str or os.PathLike
    camera : CameraModel or MonoCalibration
    drop_k3 : bool
        As in :func:`export_kalibr_camchain`.
    rostopic : str

    Raises
    ------
    InputError
        If the model has no Kalibr counterpart (rational, thin-prism, tilted), the camera has
        skew, k3 != 0 without ``drop_k3``, or the file cannot be written.
    """
    cam, _ = split_calibration(camera)
    _check_topics((rostopic,), 1)
    doc = {"cam0": _kalibr_camera(cam, "camera", drop_k3=drop_k3, rostopic=rostopic)}
    header = f"# written by epipolar {__version__}: one camera (cam0)\n"
    return atomic_write_text(path, header + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))


def export_kalibr_camchain(path: PathLike, obj: RigLike, *, drop_k3: bool = False,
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
    rig, _ = split_rig(obj)
    _check_topics(tuple(rostopics), 2)
    doc = {}
    for i, (side, camera) in enumerate((("left", rig.left), ("right", rig.right))):
        cam: dict[str, object] = {}
        if i == 1:
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = rig.right_from_left.R, rig.right_from_left.t
            cam["T_cn_cnm1"] = [[float(v) for v in row] for row in T]
        fields = _kalibr_camera(camera, f"{side} camera", drop_k3=drop_k3, rostopic=rostopics[i])
        topic = fields.pop("rostopic")
        cam.update(fields)
        cam.update({"cam_overlaps": [1 - i], "rostopic": topic})
        doc[f"cam{i}"] = cam
    header = (f"# written by epipolar {__version__}: cam0 = left, cam1 = right; "
              "T_cn_cnm1 = cam1_from_cam0 (right_from_left), metres\n")
    return atomic_write_text(path, header + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))


def _matrix4(pose: Pose) -> list[list[float]]:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = pose.R, pose.t
    return [[float(v) for v in row] for row in T]


def export_kalibr_array(path: PathLike, calib: ArrayCalibration | ArraySetup, *, drop_k3: bool = False) -> Path:
    """Write a camera array as a Kalibr ``camchain.yaml``: ``cam0`` .. ``camN-1`` in the array's order.

    Each ``cam<i>`` (i >= 1) gets ``T_cn_cnm1``, the 4x4 of ``cam<i>_from_cam<i-1>`` (metres),
    as Kalibr chains them; ``cam_overlaps`` lists the cameras it shared views with; the
    ``rostopic`` is ``/<name>/image_raw``. A header comment maps Kalibr's names to the array's.

    Parameters
    ----------
    path : str or os.PathLike
    calib : ArrayCalibration
    drop_k3 : bool
        As for :func:`export_kalibr_camchain`.

    Raises
    ------
    InputError
        As for :func:`export_kalibr_camchain`, for any camera (naming it), or if the file cannot be written.
    """
    calib = array_calibration(calib, "a Kalibr camchain of an array")
    names = calib.names
    doc = {}
    for i, name in enumerate(names):
        cam: dict[str, object] = {}
        if i > 0:
            cam["T_cn_cnm1"] = _matrix4(calib.pose(name, names[i - 1]))
        fields = _kalibr_camera(calib.camera(name).camera, f"camera {name}", drop_k3=drop_k3,
                                rostopic=f"/{name}/image_raw")
        topic = fields.pop("rostopic")
        cam.update(fields)
        overlaps = sorted(names.index(p.b if p.a == name else p.a) for p in calib.pairs if name in (p.a, p.b))
        cam.update({"cam_overlaps": overlaps, "rostopic": topic})
        doc[f"cam{i}"] = cam
    mapping = ", ".join(f"cam{i} = {n}" for i, n in enumerate(names))
    header = f"# written by epipolar {__version__}: {mapping}; T_cn_cnm1 = cam<n>_from_cam<n-1>, metres\n"
    return atomic_write_text(path, header + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))
