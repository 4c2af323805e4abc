"""ROS ``camera_info`` YAML: one camera, or a stereo pair as two files.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml

from epipolar.calibration.setups import CameraLike, RigLike
from epipolar.core.camera import CameraModel, ImageSize, LensModel
from epipolar.core.checks import describe_value
from epipolar.core.documents import parse_yaml
from epipolar.core.errors import FileFormatError, InputError
from epipolar.core.files import PathLike, atomic_write_text, read_text_file
from epipolar.io.camera_file import split_calibration
from epipolar.io.fields import (
    bad_field,
    check_distortion,
    check_image_size,
    check_intrinsics,
    field_array,
    field_integer,
    field_string,
    require_field,
    shape_text,
)
from epipolar.io.opencv import ROS_MODELS, refuse_epipolar_file
from epipolar.io.rig_file import export_parts, rectified_baseline_axis
from epipolar.stereo.rectification import Rectification, RectifyMethod

__all__ = ["export_ros_stereo", "export_ros_yaml", "import_ros_yaml", "ros_text"]


def export_ros_yaml(path: PathLike, camera: CameraLike, *, camera_name: str = "camera") -> Path:
    """Write a camera as a ROS ``camera_info`` YAML file (the format of camera_calibration_parsers).

    The distortion model is ``plumb_bob`` (standard), ``rational_polynomial`` (rational) or
    ``equidistant`` (fisheye); ``rectification_matrix`` is the identity and
    ``projection_matrix`` is ``[K | 0]``.

    Parameters
    ----------
    path : str or os.PathLike
    camera : CameraModel or MonoCalibration
    camera_name : str
        ROS's ``camera_name``.

    Raises
    ------
    InputError
        If the model has no ROS counterpart (thin-prism, tilted), the name is empty, or the
        file cannot be written.
    """
    cam, _ = split_calibration(camera)
    if cam.model not in ROS_MODELS:
        raise InputError(
            f"ROS camera_info has no distortion model for the {cam.model} model (it knows "
            "plumb_bob, rational_polynomial and equidistant); calibrate with --model rational, or export "
            f"with --format opencv, which keeps all {cam.model.n_dist} coefficients"
        )
    if not isinstance(camera_name, str) or not camera_name.strip():
        raise InputError(f"camera_name must be a non-empty string, got {camera_name!r}")
    return atomic_write_text(path, ros_text(cam, camera_name, np.eye(3), np.hstack([cam.K, np.zeros((3, 1))])))


def ros_text(cam: CameraModel, camera_name: str, R: np.ndarray, P: np.ndarray) -> str:
    """camera_info YAML of ``cam`` with rectification ``R`` and projection ``P``."""

    def matrix(a: np.ndarray) -> dict[str, Any]:
        a = np.atleast_2d(a)
        return {"rows": int(a.shape[0]), "cols": int(a.shape[1]), "data": [float(v) for v in a.ravel()]}

    doc = {
        "image_width": cam.image_size.width,
        "image_height": cam.image_size.height,
        "camera_name": camera_name,
        "camera_matrix": matrix(cam.K),
        "distortion_model": ROS_MODELS[cam.model],
        "distortion_coefficients": matrix(cam.dist.reshape(1, -1)),
        "rectification_matrix": matrix(R),
        "projection_matrix": matrix(P),
    }
    text: str = yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)
    return text


def _ros_matrix(data: dict[str, Any], key: str, where: str, *, rows: int | None, cols: int | None) -> np.ndarray:
    value = require_field(data, key, where)
    if not isinstance(value, dict):
        raise bad_field(where, key, f"expected {{rows, cols, data}}, got {describe_value(value)}")
    r = field_integer(require_field(value, "rows", where, f"{key}."), f"{key}.rows", where)
    c = field_integer(require_field(value, "cols", where, f"{key}."), f"{key}.cols", where)
    if (rows is not None and r != rows) or (cols is not None and c != cols):
        raise bad_field(where, key, f"is {r}x{c}, expected {shape_text((rows, cols))}")
    values = field_array(require_field(value, "data", where, f"{key}."), f"{key}.data", where, shape=(r * c,))
    return values.reshape(r, c)


def import_ros_yaml(path: PathLike) -> CameraModel:
    """Read a camera from a ROS ``camera_info`` YAML file.

    ``rectification_matrix`` and ``projection_matrix`` are not read: ``camera_matrix`` and
    ``distortion_coefficients`` describe the raw camera, which is what a CameraModel is.

    Raises
    ------
    InputError
        If the file does not exist.
    FileFormatError
        If it is not YAML, not a camera_info file, or naming the field that is wrong.
    """
    where = f"ROS camera_info file {str(path)!r}"
    text = read_text_file(path, "ROS camera_info file", max_bytes=2**20)
    if text.lstrip().startswith("%YAML:") or "!!opencv-matrix" in text:
        raise FileFormatError(f"{where}: this is an OpenCV FileStorage file, not ROS camera_info; "
                              "import it with --format opencv")
    data = parse_yaml(text, where)  # no aliases, no repeated keys, bounded nesting
    if not isinstance(data, dict):
        raise FileFormatError(f"{where}: expected a mapping with image_width, camera_matrix, ..., "
                              f"got {type(data).__name__}")
    refuse_epipolar_file(data.get("format"), where)
    w = field_integer(require_field(data, "image_width", where), "image_width", where, minimum=1)
    h = field_integer(require_field(data, "image_height", where), "image_height", where, minimum=1)
    check_image_size(w, h, "image_width/image_height", where)
    K = _ros_matrix(data, "camera_matrix", where, rows=3, cols=3)
    check_intrinsics(K, "camera_matrix", where)
    name = field_string(require_field(data, "distortion_model", where), "distortion_model", where)
    models = {v: k for k, v in ROS_MODELS.items()} | {"fisheye": LensModel.FISHEYE}
    if name not in models:
        raise bad_field(where, "distortion_model", f"unknown model {describe_value(name)}; epipolar reads "
                   + ", ".join(ROS_MODELS.values()))
    model = models[name]
    dist = _ros_matrix(data, "distortion_coefficients", where, rows=None, cols=None).reshape(-1)
    if dist.size != model.n_dist and not (model is LensModel.STANDARD and dist.size == 4):
        raise bad_field(where, "distortion_coefficients", f"has {dist.size} coefficients but {name} has "
                   f"{model.n_dist} ({', '.join(model.dist_names)})")
    check_distortion(dist, model.dist_names, "distortion_coefficients", where)
    return CameraModel(ImageSize(w, h), model, K, dist)


def export_ros_stereo(folder: PathLike, obj: RigLike, *,
                      rectification: Rectification | None = None,
                      camera_names: tuple[str, str] = ("left", "right")) -> tuple[Path, Path]:
    """Write a rig as two ROS ``camera_info`` YAML files, ``FOLDER/left.yaml`` and ``FOLDER/right.yaml``.

    Each holds its raw camera (``camera_matrix``, ``distortion_coefficients``) and the
    rectification as ROS stereo expects it: the left file ``R = R1``, ``P = P1``; the right
    ``R = R2``, ``P = P2``, whose ``P[0, 3] = -fx' · baseline_m`` (ROS's ``Tx``, metres).
    This is what ``stereo_image_proc`` reads from ``left/camera_info`` and
    ``right/camera_info``.

    Parameters
    ----------
    folder : str or os.PathLike
        Created when missing; the two files are named after ``camera_names``.
    obj : StereoRig or StereoCalibration
    rectification : Rectification, optional
        As in :func:`export_opencv_stereo`.
    camera_names : (str, str)
        ROS ``camera_name`` of each camera, also the file names.

    Returns
    -------
    (Path, Path)
        The left and right files.

    Raises
    ------
    InputError
        If a camera's model has no ROS counterpart (thin-prism, tilted), the rig is vertical
        (ROS stereo has no vertical rigs: its P has Tx only), the rectified size differs from
        the cameras' (ROS rectifies to the raw size), the names are not two distinct plain
        names, or a file cannot be written.
    """
    rig, _, rect = export_parts(obj, rectification)
    names = tuple(camera_names) if isinstance(camera_names, (tuple, list)) else ()
    if (len(names) != 2 or not all(isinstance(n, str) and n.strip() and "/" not in n and "\\" not in n
                                   for n in names) or names[0] == names[1]):
        raise InputError(f"camera_names must be two different non-empty names without '/', "
                         f"got {camera_names!r}")
    for side, camera in (("left", rig.left), ("right", rig.right)):
        if camera.model not in ROS_MODELS:
            raise InputError(f"ROS camera_info has no distortion model for the {side} camera's "
                             f"{camera.model} model (it knows plumb_bob, rational_polynomial and equidistant); "
                             "export with --format opencv, which keeps every coefficient")
    if rect.method is not RectifyMethod.BOUGUET or not np.all(np.isfinite(rect.Q)):
        raise InputError(f"the rectification is {rect.method}'s, which has no metric baseline, and ROS "
                         "stereo needs one (P's Tx = -fx'·B); rectify with the calibrated (bouguet) method")
    if rect.vertical or rectified_baseline_axis(rect.P2) == 1:
        raise InputError("this rig is vertical, and ROS stereo (camera_info's P with Tx = -fx'·B) "
                         "only describes horizontal rigs; export with --format opencv")
    if rect.image_size != rig.left.image_size:
        raise InputError(f"the rectified images are {rect.image_size} but the cameras' are "
                         f"{rig.left.image_size}; ROS rectifies to the raw image size")
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"{str(folder)!r} is a file; give a folder for {names[0]}.yaml and "
                         f"{names[1]}.yaml")
    paths = (folder / f"{names[0]}.yaml", folder / f"{names[1]}.yaml")
    texts = (ros_text(rig.left, names[0], rect.R1, rect.P1), ros_text(rig.right, names[1], rect.R2, rect.P2))
    for p, text in zip(paths, texts, strict=True):
        atomic_write_text(p, text)
    return paths
