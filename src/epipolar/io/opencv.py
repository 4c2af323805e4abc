"""OpenCV FileStorage YAML: camera files (``camera_matrix``, ``distortion_coefficients``) and stereo
files (``M1 D1 M2 D2 R T E F R1 R2 P1 P2 Q``), both ways.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from epipolar.calibration.setups import CameraLike, RigLike
from epipolar.core.camera import CameraModel, ImageSize, LensModel
from epipolar.core.checks import describe_value
from epipolar.core.errors import EpipolarError, FileFormatError, InputError
from epipolar.core.files import PathLike, atomic_write_text, read_text_file
from epipolar.core.geometry import Pose, is_rotation
from epipolar.core.units import parse_length
from epipolar.core.version import __version__
from epipolar.io.camera_file import split_calibration
from epipolar.io.fields import check_distortion, check_image_size, check_intrinsics, is_number, now_utc
from epipolar.io.rig_file import (
    check_rectification_fields,
    export_parts,
    rectified_baseline_axis,
)
from epipolar.stereo.rectification import Rectification, RectifyMethod
from epipolar.stereo.rig import StereoRig

__all__ = [
    "check_count", "cv_image_size", "cv_matrix", "cv_number", "export_opencv_stereo", "export_opencv_yaml",
    "first_key", "FISHEYE_NAMES", "import_opencv_stereo", "import_opencv_yaml", "MAX_OPENCV_BYTES", "MODEL_BY_COUNT",
    "model_hint", "open_filestorage", "refuse_epipolar_file", "ROS_MODELS",
]


_CV_K_KEYS = ("camera_matrix", "cameraMatrix", "K", "M1", "M")

_CV_DIST_KEYS = ("distortion_coefficients", "dist_coeffs", "distCoeffs", "D", "D1")

_CV_SIZE_KEYS = ("image_size", "imageSize")

FISHEYE_NAMES = ("fisheye", "equidistant", "kannala-brandt", "kannala_brandt")

ROS_MODELS = {LensModel.STANDARD: "plumb_bob", LensModel.RATIONAL: "rational_polynomial",
               LensModel.FISHEYE: "equidistant"}

#: Largest OpenCV FileStorage file read (a calibration with every view's corners is a few MB).
MAX_OPENCV_BYTES = 16 * 2**20

MODEL_BY_COUNT = {5: LensModel.STANDARD, 8: LensModel.RATIONAL, 12: LensModel.THIN_PRISM, 14: LensModel.TILTED}


def export_opencv_yaml(path: PathLike, obj: CameraLike) -> Path:
    """Write a camera as OpenCV ``cv::FileStorage`` YAML, as OpenCV's calibration sample does.

    Keys: ``calibration_time``, ``image_width``, ``image_height``, ``distortion_model``
    (epipolar's model name), ``camera_matrix`` (3x3), ``distortion_coefficients`` (n x 1,
    4 x 1 for fisheye, which also gets ``fisheye_model: 1`` as in OpenCV's tutorial) and,
    for a calibration, ``avg_reprojection_error`` (``rms_px``). The header is
    ``%YAML:1.0`` so that every OpenCV version reads it.

    Examples
    --------
    Reading it back in OpenCV::

        fs = cv2.FileStorage("camera.yaml", cv2.FILE_STORAGE_READ)
        K = fs.getNode("camera_matrix").mat()
        dist = fs.getNode("distortion_coefficients").mat()

    Raises
    ------
    InputError
        If ``obj`` is not a camera or the file cannot be written.
    """
    camera, calibration = split_calibration(obj)
    flags = cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY | getattr(cv2, "FILE_STORAGE_FORMAT_YAML_1_0", 0)
    fs = cv2.FileStorage("camera.yaml", flags)
    fs.writeComment(f"written by epipolar {__version__}; pixel (0, 0) is the centre of the top-left pixel")
    fs.write("calibration_time", now_utc())
    fs.write("image_width", camera.image_size.width)
    fs.write("image_height", camera.image_size.height)
    fs.write("distortion_model", camera.model.value)
    if camera.is_fisheye:
        fs.write("fisheye_model", 1)
    fs.write("camera_matrix", camera.K)
    fs.writeComment("distortion coefficients: " + " ".join(camera.model.dist_names))
    fs.write("distortion_coefficients", camera.dist.reshape(-1, 1))
    if calibration is not None and math.isfinite(calibration.rms_px):
        fs.write("avg_reprojection_error", float(calibration.rms_px))
    return atomic_write_text(path, fs.releaseAndGetString())


def open_filestorage(text: str, where: str) -> cv2.FileStorage:
    try:
        fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    except (cv2.error, SystemError) as exc:  # the binding wraps cv2.error in a SystemError
        cause = exc.__cause__ if isinstance(exc.__cause__, cv2.error) else exc
        detail = str(cause).strip().splitlines()[-1] if str(cause).strip() else type(cause).__name__
        # "OpenCV(5.1.0) /path/persistence_yml.cpp:455: error: (-212:Parsing error) what": keep "what"
        detail = re.sub(r"^OpenCV\([^)]*\)\s+\S+:\d+:\s*error:\s*\([^)]*\)\s*", "", detail)[:200]
        raise FileFormatError(f"{where}: OpenCV cannot read it as FileStorage YAML/XML/JSON ({detail})") from None
    if not fs.isOpened() or not fs.root().isMap():
        raise FileFormatError(f"{where}: expected named values (camera_matrix: ..., ...) at the top level")
    return fs


def refuse_epipolar_file(fmt: object, where: str) -> None:
    if isinstance(fmt, str) and fmt.startswith("epipolar."):
        command = "export-rig" if fmt.startswith(("epipolar.rig", "epipolar.stereo")) else "export-camera"
        raise FileFormatError(f"{where}: this is already an epipolar file (format {fmt!r}), nothing to import; "
                              f"use it as it is, or export it with `epipolar {command}`")


#: The largest entry of a stereo file's T, in its own unit (1000 km in millimetres).
_MAX_T = 1e9


def cv_number(node: cv2.FileNode) -> float | None:
    if node.isInt() or node.isReal():
        return float(node.real())
    return None


def cv_matrix(fs: cv2.FileStorage, key: str, where: str) -> np.ndarray:
    """A matrix node (``!!opencv-matrix``) or a plain list of numbers, as float64."""
    node = fs.getNode(key)
    if node.isMap() and "dt" not in node.keys() and "data" in node.keys():  # noqa: SIM118 (a cv2.FileNode)
        raise FileFormatError(f"{where}: {key!r} is a ROS-style matrix (rows, cols, data without dt); "
                              "this looks like a ROS camera_info file: import it with --format ros")
    if node.isSeq():
        rows = [node.at(i) for i in range(node.size())]
        if rows and all(r.isSeq() for r in rows):  # nested lists, [[fx, 0, cx], ...]
            values: list[Any] = [[cv_number(r.at(j)) for j in range(r.size())] for r in rows]
            if len({len(v) for v in values}) != 1:
                raise FileFormatError(f"{where}: {key!r} has rows of different lengths")
        else:
            values = [cv_number(r) for r in rows]
        if any(v is None for v in np.ravel(np.array(values, dtype=object))):
            raise FileFormatError(f"{where}: {key!r} holds something that is not a number")
        return np.array(values, dtype=np.float64)
    try:
        mat = node.mat()
    except cv2.error:
        mat = None
    if mat is None:
        raise FileFormatError(f"{where}: {key!r} is not a matrix (expected an !!opencv-matrix or a list of numbers)")
    return np.asarray(mat, dtype=np.float64)


def first_key(fs: cv2.FileStorage, keys: tuple[str, ...]) -> str | None:
    present = set(fs.root().keys())
    return next((k for k in keys if k in present), None)


def cv_image_size(fs: cv2.FileStorage, where: str) -> ImageSize | None:
    present = set(fs.root().keys())
    if "image_width" in present or "image_height" in present:
        w, h = (cv_number(fs.getNode(k)) for k in ("image_width", "image_height"))
        if w is None or h is None:
            raise FileFormatError(f"{where}: 'image_width' and 'image_height' must both be numbers")
        values: list[Any] = [w, h]
        key: str | None = "image_width/image_height"
    else:
        key = first_key(fs, _CV_SIZE_KEYS)
        if key is None:
            return None
        values = cv_matrix(fs, key, where).reshape(-1).tolist()
        if len(values) != 2:
            raise FileFormatError(f"{where}: {key!r} must be [width, height], got {len(values)} numbers")
    try:
        size = ImageSize(*values)
    except InputError as exc:
        raise FileFormatError(f"{where}: {key!r}: {exc}") from None
    check_image_size(size.width, size.height, str(key), where)
    return size


def model_hint(fs: cv2.FileStorage, where: str, key: str = "distortion_model") -> LensModel | None:
    """The model a file names: ``key`` (ours, ROS's or 'fisheye') or ``fisheye_model: 1``."""
    present = set(fs.root().keys())
    if "fisheye_model" in present and (cv_number(fs.getNode("fisheye_model")) or 0) != 0:
        return LensModel.FISHEYE
    if key not in present:
        return None
    name = fs.getNode(key).string().strip().lower()
    if name in FISHEYE_NAMES:
        return LensModel.FISHEYE
    ros = {v: k for k, v in ROS_MODELS.items()}
    if name in ros:
        return ros[name]
    try:
        return LensModel.parse(name)
    except InputError:
        raise FileFormatError(f"{where}: {key!r} is {describe_value(name)}, which epipolar does not know; expected "
                              + ", ".join(m.value for m in LensModel)
                              + " (or plumb_bob, rational_polynomial, equidistant)") from None


def check_count(model: LensModel, n: int, where: str, source: str, error: type[EpipolarError]) -> None:
    pinhole_ok = n in (4, 5, 8, 12, 14) and n <= model.n_dist
    if (model is LensModel.FISHEYE and n != 4) or (model is not LensModel.FISHEYE and not pinhole_ok):
        raise error(f"{where}: {source} the {model} model, which has {model.n_dist} distortion coefficients "
                         f"({', '.join(model.dist_names)}), but the file has {n}")


def import_opencv_yaml(path: PathLike, *, image_size: ImageSize | None = None,
                       model: LensModel | None = None) -> CameraModel:
    """Read a camera from an OpenCV ``cv::FileStorage`` file (YAML; XML and JSON also work).

    Accepted keys: the camera matrix as ``camera_matrix``, ``cameraMatrix``, ``K``, ``M1``
    or ``M``; the distortion as ``distortion_coefficients``, ``dist_coeffs``,
    ``distCoeffs``, ``D`` or ``D1``; the size as ``image_width`` + ``image_height``,
    ``image_size`` or ``imageSize``. The model comes from ``model``, else from
    ``distortion_model`` / ``fisheye_model`` in the file, else from the number of
    coefficients: 5 standard, 8 rational, 12 thin-prism, 14 tilted. Four coefficients are
    either a fisheye or a pinhole without k3, so they need a hint or ``model``.

    Parameters
    ----------
    path : str or os.PathLike
    image_size : ImageSize, optional
        Needed when the file has no image size; must agree with it when it has one.
    model : LensModel, optional
        Overrides what the file says.

    Returns
    -------
    CameraModel

    Raises
    ------
    InputError
        If the file does not exist, the image size is missing and not given (pass
        ``--image-size WxH``) or disagrees, or the model cannot be told from the file.
    FileFormatError
        If OpenCV cannot read the file or a matrix is missing or malformed.
    """
    if model is not None:
        model = LensModel.parse(model)
    if image_size is not None and not isinstance(image_size, ImageSize):
        image_size = ImageSize(*image_size)
    where = f"OpenCV file {str(path)!r}"
    text = read_text_file(path, "OpenCV file", max_bytes=MAX_OPENCV_BYTES)
    fs = open_filestorage(text, where)
    try:
        refuse_epipolar_file(fs.getNode("format").string() if "format" in fs.root().keys() else None,  # noqa: SIM118
                             where)
        k_key = first_key(fs, _CV_K_KEYS)
        if k_key is None:
            raise FileFormatError(f"{where}: no camera matrix; looked for " + ", ".join(_CV_K_KEYS))
        K = cv_matrix(fs, k_key, where)
        if K.size != 9:
            raise FileFormatError(f"{where}: {k_key!r} must be 3x3, got {K.shape[0]}x{K.shape[1] if K.ndim > 1 else 1}")
        K = K.reshape(3, 3)
        check_intrinsics(K, k_key, where)

        d_key = first_key(fs, _CV_DIST_KEYS)
        if d_key is None:
            raise FileFormatError(f"{where}: no distortion coefficients; looked for " + ", ".join(_CV_DIST_KEYS))
        dist = cv_matrix(fs, d_key, where).reshape(-1)
        if not np.all(np.isfinite(dist)):
            raise FileFormatError(f"{where}: {d_key!r} contains NaN or infinite values")

        if model is not None:
            check_count(model, dist.size, where, "you asked for", InputError)
        else:
            model = model_hint(fs, where)
            if model is not None:
                check_count(model, dist.size, where, "'distortion_model'/'fisheye_model' in the file names",
                             FileFormatError)
            elif dist.size == 4:
                raise InputError(f"{where}: 4 distortion coefficients are either a fisheye lens (k1..k4) or a "
                                 "pinhole one without k3 (k1 k2 p1 p2); say which with --model fisheye or "
                                 "--model standard")
            elif dist.size in MODEL_BY_COUNT:
                model = MODEL_BY_COUNT[dist.size]
            else:
                raise FileFormatError(f"{where}: {d_key!r} has {dist.size} coefficients; OpenCV's models have "
                                      "4 (fisheye), 5, 8, 12 or 14")

        size = cv_image_size(fs, where)
    finally:
        fs.release()
    if size is None and image_size is None:
        raise InputError(f"{where}: the file gives no image size (image_width/image_height or image_size), and "
                         "K is only valid for the size it was calibrated at; pass it with --image-size WxH")
    if size is not None and image_size is not None and image_size != size:
        raise InputError(f"{where}: the file says the image size is {size} but {image_size} was given; "
                         "K is only valid for the size it was calibrated at (leave --image-size out)")
    size = size if size is not None else image_size
    assert size is not None  # one of the two, checked above
    check_image_size(size.width, size.height, "--image-size", where)
    check_distortion(dist, model.dist_names, d_key, where)
    return CameraModel(size, model, K, dist)


def export_opencv_stereo(path: PathLike, obj: RigLike, *,
                         rectification: Rectification | None = None) -> Path:
    """Write a rig as OpenCV ``cv::FileStorage`` YAML with the names of OpenCV's stereo sample.

    Keys: ``image_width``, ``image_height``, ``distortion_model1``/``2`` (epipolar's model
    names; plus ``fisheye_model: 1`` for fisheye lenses), ``T_unit: m``, ``M1 D1 M2 D2``,
    ``R T`` (``right_from_left``, as ``stereoCalibrate`` returns them; T in metres),
    ``E F``, ``R1 R2 P1 P2 Q`` (``stereoRectify``'s; the translations in P2 and Q in
    metres), then ``rectification_method``, ``rectification_alpha``,
    ``rectified_image_width``/``height``, ``vertical``, ``roi1``/``roi2`` (``x y w h``),
    ``H1``/``H2`` (Hartley only) and ``rms_px`` (a calibration's).

    Parameters
    ----------
    path : str or os.PathLike
    obj : StereoRig or StereoCalibration
    rectification : Rectification, optional
        For a StereoRig. Default: the calibration's, else Bouguet's
        (:func:`~epipolar.stereo.rectification.rectify_calibrated`, alpha 0).

    Examples
    --------
    Reading it back in OpenCV::

        fs = cv2.FileStorage("stereo.yaml", cv2.FILE_STORAGE_READ)
        R, T, Q = (fs.getNode(k).mat() for k in ("R", "T", "Q"))

    Raises
    ------
    InputError
        If ``obj`` is not a rig, the cameras differ in image size, or the file cannot be
        written.
    """
    rig, calibration, rect = export_parts(obj, rectification)
    flags = cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY | getattr(cv2, "FILE_STORAGE_FORMAT_YAML_1_0", 0)
    fs = cv2.FileStorage("stereo.yaml", flags)
    fs.writeComment(f"written by epipolar {__version__}; pixel (0, 0) is the centre of the top-left pixel")
    fs.writeComment("R, T map left-camera points to the right camera (right_from_left, as from stereoCalibrate)")
    fs.writeComment("T, the translations in P1/P2 and Q are in metres (T_unit)")
    fs.write("calibration_time", now_utc())
    fs.write("image_width", rig.left.image_size.width)
    fs.write("image_height", rig.left.image_size.height)
    fs.write("distortion_model1", rig.left.model.value)
    fs.write("distortion_model2", rig.right.model.value)
    if rig.left.is_fisheye and rig.right.is_fisheye:
        fs.write("fisheye_model", 1)
    fs.write("T_unit", "m")
    fs.write("M1", rig.left.K)
    fs.write("D1", rig.left.dist.reshape(1, -1))
    fs.write("M2", rig.right.K)
    fs.write("D2", rig.right.dist.reshape(1, -1))
    fs.write("R", rig.right_from_left.R)
    fs.write("T", rig.right_from_left.t.reshape(3, 1))
    fs.write("E", rig.E)
    fs.write("F", rig.F)
    for key in ("R1", "R2", "P1", "P2", "Q"):
        fs.write(key, np.asarray(getattr(rect, key), dtype=np.float64))
    fs.write("rectification_method", rect.method.value)
    if math.isfinite(rect.alpha):
        fs.write("rectification_alpha", float(rect.alpha))
    fs.write("rectified_image_width", rect.image_size.width)
    fs.write("rectified_image_height", rect.image_size.height)
    fs.write("vertical", int(bool(rect.vertical)))
    fs.write("roi1", np.array(rect.roi_left, dtype=np.int32).reshape(1, 4))
    fs.write("roi2", np.array(rect.roi_right, dtype=np.int32).reshape(1, 4))
    for key in ("H1", "H2"):
        if getattr(rect, key) is not None:
            fs.write(key, np.asarray(getattr(rect, key), dtype=np.float64))
    if calibration is not None and math.isfinite(calibration.rms_px):
        fs.write("rms_px", float(calibration.rms_px))
    return atomic_write_text(path, fs.releaseAndGetString())


# Stereo imports: OpenCV stereo YAML, Middlebury and KITTI calib.txt
_CV_STEREO_KEYS = {
    "M1": ("M1", "K1", "cameraMatrix1"), "D1": ("D1", "distCoeffs1", "dist1"),
    "M2": ("M2", "K2", "cameraMatrix2"), "D2": ("D2", "distCoeffs2", "dist2"),
}

_RECTIFICATION_KEYS = ("R1", "R2", "P1", "P2", "Q")


def _cv_keys(fs: cv2.FileStorage) -> set[str]:
    """The top-level names of a FileStorage."""
    return set(fs.root().keys())


def _check_unit(unit_m: float | None) -> float | None:
    if unit_m is None:
        return None
    if not is_number(unit_m) or not math.isfinite(unit_m) or unit_m <= 0:
        raise InputError(f"unit_m: expected a positive number of metres (0.001 for millimetres), "
                         f"got {unit_m!r}")
    return float(unit_m)


def _cv_fixed(fs: cv2.FileStorage, key: str, where: str, shape: tuple[int, int], *, allow_nan: bool = False) -> np.ndarray:
    mat = cv_matrix(fs, key, where)
    if mat.size != shape[0] * shape[1]:
        raise FileFormatError(f"{where}: {key!r} must be {shape[0]}x{shape[1]}, got {mat.size} numbers")
    mat = mat.reshape(shape)
    if not np.all(np.isfinite(mat)) and not (allow_nan and np.all(np.isnan(mat))):
        raise FileFormatError(f"{where}: {key!r} contains NaN or infinite values")
    return mat


def _cv_stereo_camera(fs: cv2.FileStorage, index: int, where: str, model: LensModel | None, size: ImageSize) -> CameraModel:
    k_key = first_key(fs, _CV_STEREO_KEYS[f"M{index}"])
    d_key = first_key(fs, _CV_STEREO_KEYS[f"D{index}"])
    for key, names in ((k_key, f"M{index}"), (d_key, f"D{index}")):
        if key is None:
            raise FileFormatError(f"{where}: no {names}; looked for " + ", ".join(_CV_STEREO_KEYS[names])
                                  + ("; if R, T and the intrinsics are in two files (as OpenCV's stereo_calib "
                                     "sample writes them), pass the intrinsics file with --intrinsics"))
    assert k_key is not None and d_key is not None  # both found, checked above
    K = _cv_fixed(fs, k_key, where, (3, 3))
    check_intrinsics(K, k_key, where)
    dist = cv_matrix(fs, d_key, where).reshape(-1)
    if not np.all(np.isfinite(dist)):
        raise FileFormatError(f"{where}: {d_key!r} contains NaN or infinite values")
    if model is not None:
        check_count(model, dist.size, where, "you asked for", InputError)
    else:
        model = model_hint(fs, where, f"distortion_model{index}") or model_hint(fs, where)
        if model is not None:
            check_count(model, dist.size, where, f"the file's distortion_model{index}/fisheye_model names",
                         FileFormatError)
        elif dist.size == 4:
            raise InputError(f"{where}: {d_key!r} has 4 distortion coefficients, either a fisheye lens (k1..k4) or "
                             "a pinhole one without k3 (k1 k2 p1 p2); say which with --model fisheye or "
                             "--model standard")
        elif dist.size in MODEL_BY_COUNT:
            # The smallest model that holds every non-zero coefficient: OpenCV's stereo_calib sample
            # writes 14 coefficients for a rational model, with s1..tau_y all exactly 0.
            n = next(n for n in sorted(MODEL_BY_COUNT) if n >= dist.size or not np.any(dist[n:]))
            model, dist = MODEL_BY_COUNT[n], dist[:n]
        else:
            raise FileFormatError(f"{where}: {d_key!r} has {dist.size} coefficients; OpenCV's models have "
                                  "4 (fisheye), 5, 8, 12 or 14")
    check_distortion(dist, model.dist_names, d_key, where)
    return CameraModel(size, model, K, dist)


def _cv_int(fs: cv2.FileStorage, key: str, where: str, default: int | None = None) -> int | None:
    if key not in _cv_keys(fs):
        return default
    value = cv_number(fs.getNode(key))
    if value is None or not math.isfinite(value) or value != int(value):
        raise FileFormatError(f"{where}: {key!r} must be an integer")
    return int(value)


def _cv_rectification(fs: cv2.FileStorage, where: str, size: ImageSize, unit_m: float,
                      baseline_units: float) -> Rectification | None:
    """R1 R2 P1 P2 Q (all or none) with P's translations and Q's last row scaled from T's unit to metres."""
    present = set(_cv_keys(fs))
    have = [k for k in _RECTIFICATION_KEYS if k in present]
    if not have:
        return None
    if len(have) != len(_RECTIFICATION_KEYS):
        missing = [k for k in _RECTIFICATION_KEYS if k not in present]
        raise FileFormatError(f"{where}: has {', '.join(have)} but not {', '.join(missing)}; a rectification "
                              "needs all of R1 R2 P1 P2 Q (delete them to import the rig alone)")
    method_name = fs.getNode("rectification_method").string() if "rectification_method" in present else "bouguet"
    if method_name not in {m.value for m in RectifyMethod}:
        raise FileFormatError(f"{where}: 'rectification_method' is {describe_value(method_name)}; expected one of "
                              + ", ".join(m.value for m in RectifyMethod))
    method = RectifyMethod(method_name)
    R1, R2 = (_cv_fixed(fs, k, where, (3, 3)) for k in ("R1", "R2"))
    P1, P2 = (_cv_fixed(fs, k, where, (3, 4)) for k in ("P1", "P2"))
    Q = _cv_fixed(fs, "Q", where, (4, 4), allow_nan=method is RectifyMethod.HARTLEY)  # Hartley: all NaN
    if method is RectifyMethod.BOUGUET:
        for key, R in (("R1", R1), ("R2", R2)):
            if not is_rotation(R):
                raise FileFormatError(f"{where}: {key!r} is not a rotation matrix (R @ R.T != I or det(R) < 0)")
        # In T's unit, before scaling: a mismatch is the file's, not --unit's.
        check_rectification_fields(P2, Q, where, "", baseline_m=baseline_units, baseline_field="|T|")
    P1, P2, Q = P1.copy(), P2.copy(), Q.copy()
    P1[:, 3] *= unit_m
    P2[:, 3] *= unit_m
    Q[3, :] /= unit_m
    w = _cv_int(fs, "rectified_image_width", where, size.width)
    h = _cv_int(fs, "rectified_image_height", where, size.height)
    try:
        rect_size = ImageSize(w, h)  # type: ignore[arg-type]  # a default is given: never None
    except InputError as exc:
        raise FileFormatError(f"{where}: 'rectified_image_width/height': {exc}") from None
    check_image_size(rect_size.width, rect_size.height, "rectified_image_width/height", where)
    rois: list[tuple[int, int, int, int]] = []
    for keys in (("roi1", "validPixROI1"), ("roi2", "validPixROI2")):
        roi_key = first_key(fs, keys)
        if roi_key is None:  # not recorded: the whole rectified image
            rois.append((0, 0, rect_size.width, rect_size.height))
            continue
        roi = cv_matrix(fs, roi_key, where).reshape(-1)
        if roi.size != 4 or not np.all(roi == np.round(roi)) or np.any(roi < 0):
            raise FileFormatError(f"{where}: {roi_key!r} must be 4 non-negative integers (x, y, width, height)")
        x0, y0, rw, rh = (int(v) for v in roi)
        rois.append((x0, y0, rw, rh))
    alpha = cv_number(fs.getNode("rectification_alpha")) if "rectification_alpha" in present else math.nan
    if alpha is None:
        raise FileFormatError(f"{where}: 'rectification_alpha' must be a number")
    vertical = _cv_int(fs, "vertical", where)
    H = [_cv_fixed(fs, k, where, (3, 3)) if k in present else None for k in ("H1", "H2")]
    return Rectification(method=method, image_size=rect_size, R1=R1, R2=R2, P1=P1, P2=P2, Q=Q, alpha=alpha,
                         vertical=bool(vertical) if vertical is not None else rectified_baseline_axis(P2) == 1,
                         roi_left=rois[0], roi_right=rois[1], H1=H[0], H2=H[1])


def import_opencv_stereo(path: PathLike, *, intrinsics: PathLike | None = None, image_size: ImageSize | None = None,
                         unit_m: float | None = None,
                         model: LensModel | None = None) -> tuple[StereoRig, Rectification | None]:
    """Read a rig from OpenCV stereo ``cv::FileStorage`` YAML (``stereoCalibrate``'s M1 D1 M2 D2 R T).

    ``R, T`` are read as ``right_from_left`` (what ``stereoCalibrate`` returns). ``E`` and
    ``F`` are not read: they follow from R, T and the cameras. ``R1 R2 P1 P2 Q``, when
    present, become the rectification, with the translations of P1, P2 and Q scaled to
    metres as T is; they must agree with T (P2's baseline with |T|, Q's with P2's).

    Parameters
    ----------
    path : str or os.PathLike
        The file with R and T (and usually everything else).
    intrinsics : str or os.PathLike, optional
        A second file with M1 D1 M2 D2, as OpenCV's ``stereo_calib`` sample writes
        (``intrinsics.yml`` beside ``extrinsics.yml``).
    image_size : ImageSize, optional
        Needed when the files give no ``image_width``/``image_height`` (or ``image_size``);
        must agree with them when they do.
    unit_m : float, optional
        Metres per unit of T: 1 for metres, 0.001 for millimetres, 0.025 when T is counted
        in 25 mm squares. Default: the file's ``T_unit`` (which epipolar writes), else metres.
    model : LensModel, optional
        Both cameras' lens model, when ``distortion_model1``/``2`` (or ``distortion_model``,
        ``fisheye_model``) does not tell. Without any of them the model is the smallest
        that holds every non-zero coefficient (14 coefficients whose s1..τy are 0 are a
        rational model, as OpenCV's ``stereo_calib`` writes it); four coefficients are
        either fisheye or pinhole without k3, and need it.

    Returns
    -------
    (StereoRig, Rectification or None)

    Raises
    ------
    InputError
        If a file does not exist, the image size is missing (pass ``--image-size WxH``) or
        disagrees, ``unit_m`` is not positive or contradicts the file's ``T_unit``, or the
        model cannot be told.
    FileFormatError
        If OpenCV cannot read a file, or a matrix is missing, malformed or inconsistent.
    """
    unit_m = _check_unit(unit_m)
    if model is not None:
        model = LensModel.parse(model)
    if image_size is not None and not isinstance(image_size, ImageSize):
        image_size = ImageSize(*image_size)
    where = f"OpenCV stereo file {str(path)!r}"
    fs = open_filestorage(read_text_file(path, "OpenCV stereo file", max_bytes=MAX_OPENCV_BYTES), where)
    fs_k, where_k = fs, where
    try:
        refuse_epipolar_file(fs.getNode("format").string() if "format" in _cv_keys(fs) else None, where)
        if intrinsics is not None:
            where_k = f"OpenCV intrinsics file {str(intrinsics)!r}"
            fs_k = open_filestorage(read_text_file(intrinsics, "OpenCV intrinsics file", max_bytes=MAX_OPENCV_BYTES),
                                    where_k)
        for key in ("R", "T"):
            if key not in _cv_keys(fs):
                single = first_key(fs, ("camera_matrix", "cameraMatrix", "K")) is not None
                hint = "; this looks like a single camera: import it with `epipolar import-camera`" if single else ""
                raise FileFormatError(f"{where}: no {key!r}; a stereo file holds R and T (right_from_left) as "
                                      f"stereoCalibrate returns them{hint}")
        R = _cv_fixed(fs, "R", where, (3, 3))
        if not is_rotation(R):
            raise FileFormatError(f"{where}: 'R' is not a rotation matrix (R @ R.T != I or det(R) < 0)")
        T = _cv_fixed(fs, "T", where, (3, 1)).reshape(3)
        if np.max(np.abs(T)) > _MAX_T:  # before the norm: entries of 1e300 must not overflow its squares
            raise FileFormatError(f"{where}: 'T' is {describe_value(T.tolist())}: beyond {_MAX_T:g} in any unit, no rig's "
                                  "baseline")
        if not np.linalg.norm(T) > 0:
            raise FileFormatError(f"{where}: 'T' is zero: the two cameras would sit at the same place")

        file_unit = None
        if "T_unit" in _cv_keys(fs):
            name = fs.getNode("T_unit").string().strip()
            try:
                file_unit = parse_length(f"1{name}", name="T_unit")
            except InputError:
                raise FileFormatError(f"{where}: 'T_unit' is {describe_value(name)}; expected m, cm, mm, um, in or ft") \
                    from None
            if unit_m is not None and not math.isclose(unit_m, file_unit, rel_tol=1e-12):
                raise InputError(f"{where}: the file says T is in {name} ({file_unit:g} m) but a unit of "
                                 f"{unit_m:g} m was given; leave --unit out")
        unit = unit_m if unit_m is not None else (file_unit if file_unit is not None else 1.0)

        sizes = [s for s in (cv_image_size(fs, where), cv_image_size(fs_k, where_k) if fs_k is not fs else None)
                 if s is not None]
        if len(sizes) == 2 and sizes[0] != sizes[1]:
            raise FileFormatError(f"{where}: says the image size is {sizes[0]} but {where_k} says {sizes[1]}")
        size = sizes[0] if sizes else None
        if size is None and image_size is None:
            raise InputError(f"{where}: the file gives no image size (image_width/image_height or image_size), and "
                             "M1, M2 are only valid for the size they were calibrated at; pass it with "
                             "--image-size WxH")
        if size is not None and image_size is not None and size != image_size:
            raise InputError(f"{where}: the file says the image size is {size} but {image_size} was given; "
                             "M1, M2 are only valid for the size they were calibrated at (leave --image-size out)")
        size = size or image_size
        assert size is not None  # one of the two, checked above
        check_image_size(size.width, size.height, "--image-size", where)
        left = _cv_stereo_camera(fs_k, 1, where_k, model, size)
        right = _cv_stereo_camera(fs_k, 2, where_k, model, size)
        rect = _cv_rectification(fs, where, size, unit, float(np.linalg.norm(T)))
    finally:
        fs.release()
        if fs_k is not fs:
            fs_k.release()
    return StereoRig(left, right, Pose(R, T * unit)), rect
