"""File formats, all in one place: the epipolar camera and rig files, OpenCV, ROS and Kalibr YAML,
Middlebury and KITTI calibrations, atomic writes.

The camera file (``camera.json``) is versioned JSON in metres and pixels::

    {
      "format": "epipolar.camera/1",
      "software": {"name": "epipolar", "version": "0.1.0"},
      "created": "2026-01-31T12:00:00Z",
      "image_size": [1280, 720],
      "model": "standard",
      "dist_names": ["k1", "k2", "p1", "p2", "k3"],
      "K": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]],
      "dist": [k1, k2, p1, p2, k3],
      ... and, when the file comes from a calibration, its record:
      "K_std", "dist_std", "rms_px", "holdout_rms_px", "coverage", "tilt_spread_deg",
      "std_method", "verdict", "reasons", "board", "views"
    }

Floats that are NaN or infinite are written as ``null``. Readers accept any ``1.x`` file and
ignore fields they do not know; a new major version means a reader must not guess.

Every reader validates what it reads and names the field that is wrong, so a damaged or
hand-edited file gives "field 'K': has 2 rows, expected 3" rather than a traceback.
Reading errors are :class:`~epipolar.errors.FileFormatError`; a missing file is an
:class:`~epipolar.errors.InputError`.

:func:`camera_to_dict`, :func:`camera_from_dict` and :func:`calibration_from_dict` are the
building blocks for other files that embed a camera as the camera file does (the stereo rig
file).

The rig file (``rig.json``, ``"format": "epipolar.rig/1"``) holds both cameras as the camera
file does (``left``, ``right``, each with its mono calibration record when it has one),
``right_from_left`` ``{R, t}`` in metres, ``baseline_m``, ``E``, ``F`` and, when there is
one, the ``rectification`` ``{method, image_size, R1, R2, P1, P2, Q, alpha, vertical,
roi_left, roi_right, H1, H2, ...}``. A stereo calibration adds its record: ``rms_px``,
``epipolar_error_px`` and ``vertical_error_px`` ``{mean, median, p95, max}``, ``pairs``,
``baseline_std_m``, ``rotation_std_deg`` (and how: ``std_method``, ``pose_spread_deg``,
``pose_spread_m``, ``pose_spread_ratio``), ``intrinsics_mode``, ``disparity_sigma_px``, ``depth_uncertainty``
(rows of ``{range_m, sigma_m, sigma_disparity_m, sigma_calibration_m, disparity_px}``),
``verdict`` and ``reasons``. An imported rig (OpenCV, Middlebury, KITTI) has no record.
"""

from __future__ import annotations

import contextlib
import enum
import json
import math
import os
import secrets
import stat
from datetime import UTC, datetime
from pathlib import Path

import cv2
import numpy as np
import yaml

from . import __version__
from .board import Board, parse_board
from .calibration import MonoCalibration, ViewResult
from .camera import CameraModel, ImageSize, LensModel
from .errors import EpipolarError, FileFormatError, InputError
from .geometry import Pose
from .quality import Reason, Severity, Verdict
from .rectification import Rectification, RectifyMethod, rectify_calibrated
from .stereo import (
    DepthUncertainty,
    ErrorStats,
    PairResult,
    StereoCalibration,
    StereoRig,
)
from .units import parse_length

__all__ = [
    "CAMERA_FORMAT", "RIG_FORMAT", "atomic_write_bytes", "atomic_write_text", "calibration_from_dict",
    "camera_from_dict", "camera_to_dict", "export_kalibr_camchain", "export_opencv_stereo", "export_opencv_yaml",
    "export_ros_stereo", "export_ros_yaml", "has_calibration_record", "has_stereo_record", "import_kitti",
    "import_middlebury", "import_opencv_stereo", "import_opencv_yaml", "import_ros_yaml", "load_calibration",
    "load_camera", "load_camera_file", "load_rig", "load_rig_file", "load_stereo_calibration", "rig_from_dict",
    "rig_to_dict", "save_camera", "save_rig", "stereo_calibration_from_dict",
]

CAMERA_FORMAT = "epipolar.camera/1"
_CAMERA_KIND, _CAMERA_MAJOR = "epipolar.camera", 1
RIG_FORMAT = "epipolar.rig/1"
_RIG_KIND, _RIG_MAJOR = "epipolar.rig", 1
_FORMAT_NOUNS = {_CAMERA_KIND: "camera file", _RIG_KIND: "stereo rig file"}

#: What other epipolar formats are, for "this is a ..., not a camera file".
_OTHER_FORMATS = {"epipolar.camera": "a camera file", "epipolar.rig": "a stereo rig file",
                  "epipolar.stereo": "a stereo rig file"}

#: Fields of the calibration record; a camera file holds all of them or none.
_CALIBRATION_FIELDS = (
    "K_std", "dist_std", "rms_px", "holdout_rms_px", "coverage", "tilt_spread_deg", "verdict", "reasons",
    "board", "views",
)

PathLike = str | os.PathLike


# --- atomic writes ---------------------------------------------------------------------
def atomic_write_bytes(path: PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` so that readers see the old file or the new one, never half.

    The bytes go to a temporary file in the same folder, are flushed to disk, and replace
    ``path`` with :func:`os.replace`. Missing parent folders are created. An existing file's
    permissions are kept; a new file gets the usual ones (``0o666`` less the umask).

    Parameters
    ----------
    path : str or os.PathLike
    data : bytes

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    InputError
        If the folder cannot be created or the file cannot be written (the message names
        the path and says why); the old file, if any, is then left untouched.
    """
    path = Path(path)
    if path.is_dir():
        raise InputError(f"cannot write {str(path)!r}: it is a folder")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot write {str(path)!r}: cannot create its folder ({exc.strerror or exc})") from None
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    created = False
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666)
        created = True
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        with contextlib.suppress(OSError):
            os.chmod(tmp, stat.S_IMODE(path.stat().st_mode))  # keep an existing file's permissions
        os.replace(tmp, path)
    except BaseException as exc:
        if created:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        if isinstance(exc, OSError):
            raise InputError(f"cannot write {str(path)!r}: {exc.strerror or exc}") from None
        raise
    return path


def atomic_write_text(path: PathLike, text: str, *, encoding: str = "utf-8") -> Path:
    """:func:`atomic_write_bytes` for text (no newline translation)."""
    return atomic_write_bytes(path, text.encode(encoding))


def _read_text(path: PathLike, what: str) -> str:
    """The text of a file, or an InputError (missing, a folder) / FileFormatError (not text)."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{what} {str(path)!r}: no such file")
    if path.is_dir():
        raise InputError(f"{what} {str(path)!r}: is a folder, not a file")
    try:
        return path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise FileFormatError(f"{what} {str(path)!r}: not a text file (it is not UTF-8)") from None
    except OSError as exc:
        raise InputError(f"{what} {str(path)!r}: cannot read it ({exc.strerror or exc})") from None


# --- JSON writing ----------------------------------------------------------------------
def _jsonable(obj):
    """Plain JSON values from numpy arrays, enums and floats (NaN and inf become None)."""
    if obj is None or isinstance(obj, bool):
        return obj
    if isinstance(obj, enum.Enum):
        return obj.value
    if isinstance(obj, str):
        return str(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        value = float(obj)
        return value if math.isfinite(value) else None
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    raise TypeError(f"cannot write a value of type {type(obj).__name__!r} to JSON")


def _dumps(obj, level: int = 0) -> str:
    """JSON with objects and nested lists indented, and lists of plain values on one line."""
    pad, inner = "  " * level, "  " * (level + 1)
    if isinstance(obj, dict):
        if not obj:
            return "{}"
        items = (f"{inner}{json.dumps(k, ensure_ascii=False)}: {_dumps(v, level + 1)}" for k, v in obj.items())
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(obj, list) and any(isinstance(v, (dict, list)) for v in obj):
        return "[\n" + ",\n".join(inner + _dumps(v, level + 1) for v in obj) + "\n" + pad + "]"
    return json.dumps(obj, ensure_ascii=False, allow_nan=False)


def _now_utc() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds").replace("+00:00", "Z")


def _split(obj, caller: str) -> tuple[CameraModel, MonoCalibration | None]:
    if isinstance(obj, MonoCalibration):
        return obj.camera, obj
    if isinstance(obj, CameraModel):
        return obj, None
    raise InputError(f"{caller}: expected a CameraModel or a MonoCalibration, got {type(obj).__name__}")


def _points_or_none(a) -> np.ndarray | None:
    return None if a is None else np.asarray(a, dtype=np.float64).reshape(-1, 2)


def _view_to_dict(view: ViewResult) -> dict:
    pose = view.cam_from_board
    return {
        "file": str(view.name),  # a Path is welcome too
        "used": view.used,
        "reason": view.reason,
        "rms_px": view.rms_px,
        "n_corners": view.n_corners,
        "n_outliers": view.n_outliers,
        "cam_from_board": pose.to_dict() if pose is not None else None,
        "tilt_deg": view.tilt_deg,
        "detector": view.detector,
        "sharpness_px": view.sharpness_px,
        "corners_px": _points_or_none(view.corners_px),
        "ids": None if view.ids is None else np.asarray(view.ids).reshape(-1),
        "residuals_px": _points_or_none(view.residuals_px),
        "inlier": None if view.inlier is None else np.asarray(view.inlier, dtype=bool).reshape(-1),
    }


def camera_to_dict(obj: CameraModel | MonoCalibration) -> dict:
    """The camera file's content as plain JSON values.

    Parameters
    ----------
    obj : CameraModel or MonoCalibration
        A calibration also writes its record (uncertainties, quality figures, every view).

    Returns
    -------
    dict
        Ready for ``json.dumps``: lists, not arrays; NaN and inf as None.

    Raises
    ------
    InputError
        If ``obj`` is neither a CameraModel nor a MonoCalibration.
    """
    camera, calibration = _split(obj, "camera_to_dict")
    data: dict = {
        "format": CAMERA_FORMAT,
        "software": {"name": "epipolar", "version": __version__},
        "created": _now_utc(),
        "image_size": [camera.image_size.width, camera.image_size.height],
        "model": camera.model,
        "dist_names": list(camera.model.dist_names),
        "K": camera.K,
        "dist": camera.dist,
    }
    if calibration is not None:
        c = calibration
        data.update({
            "K_std": np.asarray(c.K_std, dtype=np.float64).reshape(3, 3),
            "dist_std": np.asarray(c.dist_std, dtype=np.float64).reshape(-1),
            "rms_px": c.rms_px,
            "holdout_rms_px": c.holdout_rms_px,
            "coverage": c.coverage,
            "tilt_spread_deg": c.tilt_spread_deg,
            "std_method": c.std_method,
            "verdict": c.verdict,
            "reasons": [r.to_dict() for r in c.reasons],
            "board": c.board.spec,
            "views": [_view_to_dict(v) for v in c.views],
        })
    return _jsonable(data)


def save_camera(path: PathLike, obj: CameraModel | MonoCalibration) -> Path:
    """Write a camera file (atomically; parent folders are created).

    Parameters
    ----------
    path : str or os.PathLike
        Usually ``camera.json``.
    obj : CameraModel or MonoCalibration

    Returns
    -------
    Path

    Raises
    ------
    InputError
        If ``obj`` is not a camera or the file cannot be written.
    """
    return atomic_write_text(path, _dumps(camera_to_dict(obj)) + "\n")


# --- JSON reading: field checks ----------------------------------------------------------
def _bad(where: str, field: str, message: str) -> FileFormatError:
    return FileFormatError(f"{where}: field {field!r}: {message}")


def _require(data: dict, key: str, where: str, prefix: str = ""):
    if key not in data:
        raise FileFormatError(f"{where}: missing field {prefix + key!r}")
    return data[key]


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _number(value, field: str, where: str, *, nullable: bool = False, null_is_nan: bool = False) -> float | None:
    """A float from a JSON number; ``null`` -> None (``nullable``) or NaN (``null_is_nan``)."""
    if value is None and (nullable or null_is_nan):
        return math.nan if null_is_nan else None
    if not _is_number(value):
        raise _bad(where, field, f"expected a number, got {value!r}")
    return float(value)


def _integer(value, field: str, where: str, *, minimum: int = 0) -> int:
    if not _is_number(value) or not math.isfinite(value) or int(value) != value:
        raise _bad(where, field, f"expected an integer, got {value!r}")
    if value < minimum:
        raise _bad(where, field, f"must be at least {minimum}, got {value!r}")
    return int(value)


def _string(value, field: str, where: str, *, nullable: bool = False) -> str | None:
    if value is None and nullable:
        return None
    if not isinstance(value, str):
        raise _bad(where, field, f"expected a string, got {value!r}")
    return value


def _shape_text(shape: tuple[int | None, ...]) -> str:
    return "x".join("N" if n is None else str(n) for n in shape)


def _array(value, field: str, where: str, *, shape: tuple[int | None, ...], null_is_nan: bool = False) -> np.ndarray:
    """A float64 array of ``shape`` (None = any length) from nested JSON lists.

    ``null`` entries are NaN when ``null_is_nan``, else an error (they stand for NaN or
    inf, which a matrix such as K cannot hold).
    """
    what = f"a {_shape_text(shape)} array" if len(shape) > 1 else f"a list of {_shape_text(shape)} numbers"

    def walk(v, depth: int, index: str):
        if depth == len(shape):
            if v is None and null_is_nan:
                return math.nan
            if not _is_number(v):
                found = "null (NaN or infinite when written)" if v is None else repr(v)
                raise _bad(where, field, f"entry {index} is {found}, not a number")
            if not math.isfinite(v) and not null_is_nan:
                raise _bad(where, field, f"entry {index} is {v!r}, not a finite number")
            return float(v)
        if not isinstance(v, list):
            raise _bad(where, field, f"expected {what}, got {v!r}" if depth == 0 else
                       f"entry {index} is {v!r}, expected a list ({what})")
        n = shape[depth]
        if n is not None and len(v) != n:
            unit = "rows" if depth == 0 and len(shape) > 1 else "entries"
            at = "" if depth == 0 else f"entry {index} "
            raise _bad(where, field, f"{at}has {len(v)} {unit}, expected {n} ({what})")
        return [walk(x, depth + 1, f"{index}[{i}]") for i, x in enumerate(v)]

    out = np.asarray(walk(value, 0, ""), dtype=np.float64)
    if out.size == 0:
        out = out.reshape(tuple(0 if n is None else n for n in shape))
    return out


def _check_intrinsics(K: np.ndarray, field: str, where: str) -> None:
    """fx, fy > 0 and the [[fx, s, cx], [0, fy, cy], [0, 0, 1]] layout, naming the field."""
    if not np.all(np.isfinite(K)):
        raise _bad(where, field, "contains NaN or infinite values")
    for name, value in (("fx", K[0, 0]), ("fy", K[1, 1])):
        if value <= 0:
            raise _bad(where, field, f"the focal length {name} must be positive, got {value:g}")
    if K[1, 0] != 0 or not np.allclose(K[2], [0.0, 0.0, 1.0]):
        raise _bad(where, field, "not an intrinsic matrix [[fx, skew, cx], [0, fy, cy], [0, 0, 1]]: "
                   f"{K.tolist()}")


def _describe_format(fmt) -> str:
    kind = str(fmt).split("/")[0]
    if kind in _OTHER_FORMATS:
        return _OTHER_FORMATS[kind]
    if kind.startswith("epipolar."):
        return f"an epipolar {kind[len('epipolar.'):]!r} file"
    return "some other file"


def _check_format(data: dict, where: str, *, required: bool, kind: str = _CAMERA_KIND,
                  major: int = _CAMERA_MAJOR) -> None:
    """Check ``format``: an epipolar file of ``kind`` (camera or rig) and a major version this reader knows."""
    expected, noun = f"{kind}/{major}", _FORMAT_NOUNS[kind]
    if "format" not in data:
        if not required:
            return
        hint = ""
        if {"camera_matrix", "cameraMatrix", "image_width", "M1", "R", "T"} & set(data):
            command = "import-camera" if kind == _CAMERA_KIND else "import-rig"
            hint = f"; it looks like an OpenCV or ROS calibration: import it with `epipolar {command}`"
        raise FileFormatError(f"{where}: not an epipolar {noun}: no 'format' field "
                              f"(expected {expected!r}){hint}")
    fmt = data["format"]
    found, _, version = str(fmt).partition("/")
    if not isinstance(fmt, str) or found != kind:
        hint = ""
        if kind == _CAMERA_KIND and found in ("epipolar.rig", "epipolar.stereo"):
            hint = (" (it holds two cameras, under 'left' and 'right': pass it where a rig is expected, "
                    "or read it with load_rig)")
        elif kind == _RIG_KIND and found == _CAMERA_KIND:
            hint = (" (a rig file holds two cameras and right_from_left: `epipolar calibrate-stereo` "
                    "or `epipolar import-rig` makes one)")
        raise FileFormatError(f"{where}: this is {_describe_format(fmt)} (format {fmt!r}), not a {noun}; "
                              f"expected format {expected!r}{hint}")
    found_major = version.split(".")[0]
    if not found_major.isdigit():
        raise _bad(where, "format", f"cannot read the version in {fmt!r}; expected {expected!r}")
    if int(found_major) > major:
        raise FileFormatError(f"{where}: format {fmt!r} is newer than this epipolar ({__version__}) reads "
                              f"({expected!r}); upgrade epipolar to read it")
    if int(found_major) < major:
        raise FileFormatError(f"{where}: format {fmt!r} is older than any epipolar release; expected {expected!r}")


def camera_from_dict(data, *, where: str) -> CameraModel:
    """The camera model from a camera file's content (the calibration record is not read).

    Parameters
    ----------
    data : dict
        As :func:`camera_to_dict` makes it. ``format`` is checked when present (files must
        carry it; embedded cameras may leave it out).
    where : str
        What is being read, for messages, e.g. ``"camera file 'camera.json'"``.

    Returns
    -------
    CameraModel

    Raises
    ------
    FileFormatError
        Naming the field that is missing or wrong.
    """
    if not isinstance(data, dict):
        raise FileFormatError(f"{where}: expected a JSON object with the camera's fields, got {type(data).__name__}")
    _check_format(data, where, required=False)

    size = _require(data, "image_size", where)
    if not isinstance(size, list) or len(size) != 2:
        raise _bad(where, "image_size", f"expected [width, height] in pixels, got {size!r}")
    w = _integer(size[0], "image_size", where, minimum=1)
    h = _integer(size[1], "image_size", where, minimum=1)

    model_name = _require(data, "model", where)
    try:
        model = LensModel.parse(_string(model_name, "model", where))
    except InputError:
        raise _bad(where, "model", f"unknown lens model {model_name!r}; expected one of "
                   + ", ".join(m.value for m in LensModel)) from None

    K = _array(_require(data, "K", where), "K", where, shape=(3, 3))
    _check_intrinsics(K, "K", where)

    dist = _array(_require(data, "dist", where), "dist", where, shape=(None,))
    if dist.size != model.n_dist:
        raise _bad(where, "dist", f"has {dist.size} coefficients but the {model} model has {model.n_dist} "
                   f"({', '.join(model.dist_names)})")

    if "dist_names" in data and data["dist_names"] != list(model.dist_names):
        raise _bad(where, "dist_names", f"{data['dist_names']!r} does not match the {model} model's "
                   f"{list(model.dist_names)!r}")
    return CameraModel(ImageSize(w, h), model, K, dist)


def has_calibration_record(data: dict) -> bool:
    """Whether a camera file's content holds a calibration record (not only the model)."""
    return isinstance(data, dict) and any(key in data for key in _CALIBRATION_FIELDS)


def _pose(value, field: str, where: str) -> Pose | None:
    if value is None:
        return None
    if not isinstance(value, dict):
        raise _bad(where, field, f"expected {{'R': 3x3, 't': [x, y, z]}} or null, got {value!r}")
    R = _array(_require(value, "R", where, f"{field}."), f"{field}.R", where, shape=(3, 3))
    t = _array(_require(value, "t", where, f"{field}."), f"{field}.t", where, shape=(3,))
    try:
        return Pose(R, t)
    except InputError:
        raise _bad(where, f"{field}.R", "not a rotation matrix (R @ R.T != I or det(R) < 0)") from None


def _view_from_dict(value, field: str, where: str) -> ViewResult:
    if not isinstance(value, dict):
        raise _bad(where, field, f"expected an object describing one view, got {value!r}")
    name = _string(_require(value, "file", where, f"{field}."), f"{field}.file", where)
    used = _require(value, "used", where, f"{field}.")
    if not isinstance(used, bool):
        raise _bad(where, f"{field}.used", f"expected true or false, got {used!r}")

    def optional_number(key: str) -> float | None:
        return _number(value.get(key), f"{field}.{key}", where, nullable=True)

    corners = value.get("corners_px")
    corners = None if corners is None else _array(corners, f"{field}.corners_px", where, shape=(None, 2),
                                                 null_is_nan=True)
    residuals = value.get("residuals_px")
    residuals = None if residuals is None else _array(residuals, f"{field}.residuals_px", where,
                                                     shape=(None, 2), null_is_nan=True)
    ids = value.get("ids")
    if ids is not None:
        if not isinstance(ids, list):
            raise _bad(where, f"{field}.ids", f"expected a list of integers or null, got {ids!r}")
        ids = np.array([_integer(i, f"{field}.ids", where) for i in ids], dtype=np.int32)
    inlier = value.get("inlier")
    if inlier is not None:
        if not isinstance(inlier, list) or not all(isinstance(b, bool) for b in inlier):
            raise _bad(where, f"{field}.inlier", f"expected a list of true/false or null, got {inlier!r}")
        inlier = np.array(inlier, dtype=bool)
    if corners is not None:
        for key, arr in (("ids", ids), ("residuals_px", residuals), ("inlier", inlier)):
            if arr is not None and len(arr) != len(corners):
                raise _bad(where, f"{field}.{key}", f"has {len(arr)} entries but corners_px has {len(corners)}")
    return ViewResult(
        name=name,
        used=used,
        reason=_string(value.get("reason"), f"{field}.reason", where, nullable=True),
        rms_px=optional_number("rms_px"),
        n_corners=_integer(value.get("n_corners", 0), f"{field}.n_corners", where),
        n_outliers=_integer(value.get("n_outliers", 0), f"{field}.n_outliers", where),
        cam_from_board=_pose(value.get("cam_from_board"), f"{field}.cam_from_board", where),
        tilt_deg=optional_number("tilt_deg"),
        detector=_string(value.get("detector"), f"{field}.detector", where, nullable=True),
        sharpness_px=optional_number("sharpness_px"),
        corners_px=corners,
        ids=ids,
        residuals_px=residuals,
        inlier=inlier,
    )


def _reason_from_dict(value, field: str, where: str) -> Reason:
    if not isinstance(value, dict):
        raise _bad(where, field, f"expected {{'code', 'severity', 'message'}}, got {value!r}")
    code = _string(_require(value, "code", where, f"{field}."), f"{field}.code", where)
    severity = _string(_require(value, "severity", where, f"{field}."), f"{field}.severity", where)
    message = _string(_require(value, "message", where, f"{field}."), f"{field}.message", where)
    if severity not in {s.value for s in Severity}:
        raise _bad(where, f"{field}.severity", f"unknown severity {severity!r}; expected one of "
                   + ", ".join(s.value for s in Severity))
    return Reason(code, Severity(severity), message)


def _board(value, where: str) -> Board:
    spec = _string(value, "board", where)
    if spec.strip().lower().endswith((".yaml", ".yml", ".json")):
        raise _bad(where, "board", f"expected a board spec such as 'chessboard:9x6:25mm', got a file name {spec!r}")
    try:
        return parse_board(spec)
    except EpipolarError as exc:
        raise _bad(where, "board", str(exc)) from None


def calibration_from_dict(data, *, where: str) -> MonoCalibration:
    """A calibration from a camera file's content: the model and its calibration record.

    Parameters
    ----------
    data : dict
        As :func:`camera_to_dict` makes it from a MonoCalibration.
    where : str
        What is being read, for messages.

    Returns
    -------
    MonoCalibration

    Raises
    ------
    FileFormatError
        If the content holds no calibration record (only a camera model, e.g. imported
        from OpenCV or ROS), or naming the field that is missing or wrong.
    """
    camera = camera_from_dict(data, where=where)
    if not has_calibration_record(data):
        raise FileFormatError(
            f"{where}: holds only a camera model, no calibration record (no rms_px, views, ...); it was "
            "imported or saved from a CameraModel. Use load_camera, or calibrate to get the record"
        )
    n = camera.model.n_dist
    K_std = _array(_require(data, "K_std", where), "K_std", where, shape=(3, 3), null_is_nan=True)
    dist_std = _array(_require(data, "dist_std", where), "dist_std", where, shape=(n,), null_is_nan=True)
    verdict = _string(_require(data, "verdict", where), "verdict", where)
    if verdict not in {v.value for v in Verdict}:
        raise _bad(where, "verdict", f"unknown verdict {verdict!r}; expected one of "
                   + ", ".join(v.value for v in Verdict))
    reasons = _require(data, "reasons", where)
    if not isinstance(reasons, list):
        raise _bad(where, "reasons", f"expected a list, got {reasons!r}")
    views = _require(data, "views", where)
    if not isinstance(views, list):
        raise _bad(where, "views", f"expected a list, got {views!r}")
    return MonoCalibration(
        camera=camera,
        board=_board(_require(data, "board", where), where),
        K_std=K_std,
        dist_std=dist_std,
        rms_px=_number(_require(data, "rms_px", where), "rms_px", where, null_is_nan=True),
        holdout_rms_px=_number(_require(data, "holdout_rms_px", where), "holdout_rms_px", where, nullable=True),
        views=tuple(_view_from_dict(v, f"views[{i}]", where) for i, v in enumerate(views)),
        coverage=_number(_require(data, "coverage", where), "coverage", where, null_is_nan=True),
        tilt_spread_deg=_number(_require(data, "tilt_spread_deg", where), "tilt_spread_deg", where, null_is_nan=True),
        verdict=Verdict(verdict),
        reasons=tuple(_reason_from_dict(r, f"reasons[{i}]", where) for i, r in enumerate(reasons)),
        std_method=_string(data.get("std_method", "formal"), "std_method", where),
    )


def _read_camera_json(path: PathLike) -> tuple[dict, str]:
    where = f"camera file {str(path)!r}"
    text = _read_text(path, "camera file")
    if not text.strip():
        raise FileFormatError(f"{where}: the file is empty")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        hint = ""
        if text.lstrip().startswith("%YAML") or "camera_matrix" in text:
            hint = "; if it is an OpenCV or ROS YAML file, import it with `epipolar import-camera`"
        raise FileFormatError(f"{where}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg}){hint}") \
            from None
    if not isinstance(data, dict):
        raise FileFormatError(f"{where}: expected a JSON object with the camera's fields, got a {type(data).__name__}")
    _check_format(data, where, required=True)
    return data, where


def load_camera(path: PathLike) -> CameraModel:
    """Read the camera model from a camera file (with or without a calibration record).

    Only the model's fields are read: a calibration record a newer release wrote
    differently does not stop the camera from loading.

    Raises
    ------
    InputError
        If the file does not exist.
    FileFormatError
        If it is not a camera file, or naming the field that is missing or wrong.
    """
    data, where = _read_camera_json(path)
    return camera_from_dict(data, where=where)


def load_calibration(path: PathLike) -> MonoCalibration:
    """Read a calibration (the camera model and its record) from a camera file.

    Raises
    ------
    InputError
        If the file does not exist.
    FileFormatError
        If the file holds no calibration record (an imported camera), is not a camera
        file, or naming the field that is missing or wrong.
    """
    data, where = _read_camera_json(path)
    return calibration_from_dict(data, where=where)


def load_camera_file(path: PathLike) -> CameraModel | MonoCalibration:
    """Whatever a camera file holds: a MonoCalibration if it has a calibration record, else a CameraModel."""
    data, where = _read_camera_json(path)
    if has_calibration_record(data):
        return calibration_from_dict(data, where=where)
    return camera_from_dict(data, where=where)


# --- OpenCV FileStorage YAML -------------------------------------------------------------
_CV_K_KEYS = ("camera_matrix", "cameraMatrix", "K", "M1", "M")
_CV_DIST_KEYS = ("distortion_coefficients", "dist_coeffs", "distCoeffs", "D", "D1")
_CV_SIZE_KEYS = ("image_size", "imageSize")
_FISHEYE_NAMES = ("fisheye", "equidistant", "kannala-brandt", "kannala_brandt")
_ROS_MODELS = {LensModel.STANDARD: "plumb_bob", LensModel.RATIONAL: "rational_polynomial",
               LensModel.FISHEYE: "equidistant"}
_MODEL_BY_COUNT = {5: LensModel.STANDARD, 8: LensModel.RATIONAL, 12: LensModel.THIN_PRISM, 14: LensModel.TILTED}


def export_opencv_yaml(path: PathLike, obj: CameraModel | MonoCalibration) -> Path:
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
    camera, calibration = _split(obj, "export_opencv_yaml")
    flags = cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY | getattr(cv2, "FILE_STORAGE_FORMAT_YAML_1_0", 0)
    fs = cv2.FileStorage("camera.yaml", flags)
    fs.writeComment(f"written by epipolar {__version__}; pixel (0, 0) is the centre of the top-left pixel")
    fs.write("calibration_time", _now_utc())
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


def _open_filestorage(text: str, where: str):
    try:
        fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    except (cv2.error, SystemError) as exc:  # the binding wraps cv2.error in a SystemError
        cause = exc.__cause__ if isinstance(exc.__cause__, cv2.error) else exc
        detail = str(cause).strip().splitlines()[-1] if str(cause).strip() else type(cause).__name__
        raise FileFormatError(f"{where}: OpenCV cannot read it as FileStorage YAML/XML/JSON ({detail})") from None
    if not fs.isOpened() or not fs.root().isMap():
        raise FileFormatError(f"{where}: expected named values (camera_matrix: ..., ...) at the top level")
    return fs


def _refuse_epipolar_file(fmt, where: str) -> None:
    if isinstance(fmt, str) and fmt.startswith("epipolar."):
        command = "export-rig" if fmt.startswith(("epipolar.rig", "epipolar.stereo")) else "export-camera"
        raise FileFormatError(f"{where}: this is already an epipolar file (format {fmt!r}), nothing to import; "
                              f"use it as it is, or export it with `epipolar {command}`")


def _cv_number(node) -> float | None:
    if node.isInt() or node.isReal():
        return float(node.real())
    return None


def _cv_matrix(fs, key: str, where: str) -> np.ndarray:
    """A matrix node (``!!opencv-matrix``) or a plain list of numbers, as float64."""
    node = fs.getNode(key)
    if node.isMap() and "dt" not in node.keys() and "data" in node.keys():
        raise FileFormatError(f"{where}: {key!r} is a ROS-style matrix (rows, cols, data without dt); "
                              "this looks like a ROS camera_info file: import it with --format ros")
    if node.isSeq():
        rows = [node.at(i) for i in range(node.size())]
        if rows and all(r.isSeq() for r in rows):  # nested lists, [[fx, 0, cx], ...]
            values = [[_cv_number(r.at(j)) for j in range(r.size())] for r in rows]
            if len({len(v) for v in values}) != 1:
                raise FileFormatError(f"{where}: {key!r} has rows of different lengths")
        else:
            values = [_cv_number(r) for r in rows]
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


def _first_key(fs, keys: tuple[str, ...]) -> str | None:
    present = set(fs.root().keys())
    return next((k for k in keys if k in present), None)


def _cv_image_size(fs, where: str) -> ImageSize | None:
    present = set(fs.root().keys())
    if "image_width" in present or "image_height" in present:
        w, h = (_cv_number(fs.getNode(k)) for k in ("image_width", "image_height"))
        if w is None or h is None:
            raise FileFormatError(f"{where}: 'image_width' and 'image_height' must both be numbers")
        values, key = [w, h], "image_width/image_height"
    else:
        key = _first_key(fs, _CV_SIZE_KEYS)
        if key is None:
            return None
        values = _cv_matrix(fs, key, where).reshape(-1).tolist()
        if len(values) != 2:
            raise FileFormatError(f"{where}: {key!r} must be [width, height], got {len(values)} numbers")
    try:
        return ImageSize(*values)
    except InputError as exc:
        raise FileFormatError(f"{where}: {key!r}: {exc}") from None


def _model_hint(fs, where: str, key: str = "distortion_model") -> LensModel | None:
    """The model a file names: ``key`` (ours, ROS's or 'fisheye') or ``fisheye_model: 1``."""
    present = set(fs.root().keys())
    if "fisheye_model" in present and (_cv_number(fs.getNode("fisheye_model")) or 0) != 0:
        return LensModel.FISHEYE
    if key not in present:
        return None
    name = fs.getNode(key).string().strip().lower()
    if name in _FISHEYE_NAMES:
        return LensModel.FISHEYE
    ros = {v: k for k, v in _ROS_MODELS.items()}
    if name in ros:
        return ros[name]
    try:
        return LensModel.parse(name)
    except InputError:
        raise FileFormatError(f"{where}: {key!r} is {name!r}, which epipolar does not know; expected "
                              + ", ".join(m.value for m in LensModel)
                              + " (or plumb_bob, rational_polynomial, equidistant)") from None


def _check_count(model: LensModel, n: int, where: str, source: str, error: type[EpipolarError]) -> None:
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
    text = _read_text(path, "OpenCV file")
    fs = _open_filestorage(text, where)
    try:
        _refuse_epipolar_file(fs.getNode("format").string() if "format" in fs.root().keys() else None, where)
        k_key = _first_key(fs, _CV_K_KEYS)
        if k_key is None:
            raise FileFormatError(f"{where}: no camera matrix; looked for " + ", ".join(_CV_K_KEYS))
        K = _cv_matrix(fs, k_key, where)
        if K.size != 9:
            raise FileFormatError(f"{where}: {k_key!r} must be 3x3, got {K.shape[0]}x{K.shape[1] if K.ndim > 1 else 1}")
        K = K.reshape(3, 3)
        _check_intrinsics(K, k_key, where)

        d_key = _first_key(fs, _CV_DIST_KEYS)
        if d_key is None:
            raise FileFormatError(f"{where}: no distortion coefficients; looked for " + ", ".join(_CV_DIST_KEYS))
        dist = _cv_matrix(fs, d_key, where).reshape(-1)
        if not np.all(np.isfinite(dist)):
            raise FileFormatError(f"{where}: {d_key!r} contains NaN or infinite values")

        if model is not None:
            _check_count(model, dist.size, where, "you asked for", InputError)
        else:
            model = _model_hint(fs, where)
            if model is not None:
                _check_count(model, dist.size, where, "'distortion_model'/'fisheye_model' in the file names",
                             FileFormatError)
            elif dist.size == 4:
                raise InputError(f"{where}: 4 distortion coefficients are either a fisheye lens (k1..k4) or a "
                                 "pinhole one without k3 (k1 k2 p1 p2); say which with --model fisheye or "
                                 "--model standard")
            elif dist.size in _MODEL_BY_COUNT:
                model = _MODEL_BY_COUNT[dist.size]
            else:
                raise FileFormatError(f"{where}: {d_key!r} has {dist.size} coefficients; OpenCV's models have "
                                      "4 (fisheye), 5, 8, 12 or 14")

        size = _cv_image_size(fs, where)
    finally:
        fs.release()
    if size is None and image_size is None:
        raise InputError(f"{where}: the file gives no image size (image_width/image_height or image_size), and "
                         "K is only valid for the size it was calibrated at; pass it with --image-size WxH")
    if size is not None and image_size is not None and image_size != size:
        raise InputError(f"{where}: the file says the image size is {size} but {image_size} was given; "
                         "K is only valid for the size it was calibrated at (leave --image-size out)")
    size = size if size is not None else image_size
    return CameraModel(size, model, K, dist)


# --- ROS camera_info YAML ---------------------------------------------------------------------
def export_ros_yaml(path: PathLike, camera: CameraModel | MonoCalibration, *, camera_name: str = "camera") -> Path:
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
    cam, _ = _split(camera, "export_ros_yaml")
    if cam.model not in _ROS_MODELS:
        raise InputError(
            f"export_ros_yaml: ROS camera_info has no distortion model for the {cam.model} model (it knows "
            "plumb_bob, rational_polynomial and equidistant); calibrate with --model rational, or export "
            f"with --format opencv, which keeps all {cam.model.n_dist} coefficients"
        )
    if not isinstance(camera_name, str) or not camera_name.strip():
        raise InputError(f"export_ros_yaml: camera_name must be a non-empty string, got {camera_name!r}")
    return atomic_write_text(path, _ros_text(cam, camera_name, np.eye(3), np.hstack([cam.K, np.zeros((3, 1))])))


def _ros_text(cam: CameraModel, camera_name: str, R: np.ndarray, P: np.ndarray) -> str:
    """camera_info YAML of ``cam`` with rectification ``R`` and projection ``P``."""

    def matrix(a: np.ndarray) -> dict:
        a = np.atleast_2d(a)
        return {"rows": int(a.shape[0]), "cols": int(a.shape[1]), "data": [float(v) for v in a.ravel()]}

    doc = {
        "image_width": cam.image_size.width,
        "image_height": cam.image_size.height,
        "camera_name": camera_name,
        "camera_matrix": matrix(cam.K),
        "distortion_model": _ROS_MODELS[cam.model],
        "distortion_coefficients": matrix(cam.dist.reshape(1, -1)),
        "rectification_matrix": matrix(R),
        "projection_matrix": matrix(P),
    }
    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)


def _ros_matrix(data: dict, key: str, where: str, *, rows: int | None, cols: int | None) -> np.ndarray:
    value = _require(data, key, where)
    if not isinstance(value, dict):
        raise _bad(where, key, f"expected {{rows, cols, data}}, got {value!r}")
    r = _integer(_require(value, "rows", where, f"{key}."), f"{key}.rows", where)
    c = _integer(_require(value, "cols", where, f"{key}."), f"{key}.cols", where)
    if (rows is not None and r != rows) or (cols is not None and c != cols):
        raise _bad(where, key, f"is {r}x{c}, expected {_shape_text((rows, cols))}")
    values = _array(_require(value, "data", where, f"{key}."), f"{key}.data", where, shape=(r * c,))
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
    text = _read_text(path, "ROS camera_info file")
    if text.lstrip().startswith("%YAML:") or "!!opencv-matrix" in text:
        raise FileFormatError(f"{where}: this is an OpenCV FileStorage file, not ROS camera_info; "
                              "import it with --format opencv")
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise FileFormatError(f"{where}: not valid YAML{at}: {problem}") from None
    if not isinstance(data, dict):
        raise FileFormatError(f"{where}: expected a mapping with image_width, camera_matrix, ..., "
                              f"got {type(data).__name__}")
    _refuse_epipolar_file(data.get("format"), where)
    w = _integer(_require(data, "image_width", where), "image_width", where, minimum=1)
    h = _integer(_require(data, "image_height", where), "image_height", where, minimum=1)
    K = _ros_matrix(data, "camera_matrix", where, rows=3, cols=3)
    _check_intrinsics(K, "camera_matrix", where)
    name = _string(_require(data, "distortion_model", where), "distortion_model", where)
    models = {v: k for k, v in _ROS_MODELS.items()} | {"fisheye": LensModel.FISHEYE}
    if name not in models:
        raise _bad(where, "distortion_model", f"unknown model {name!r}; epipolar reads "
                   + ", ".join(_ROS_MODELS.values()))
    model = models[name]
    dist = _ros_matrix(data, "distortion_coefficients", where, rows=None, cols=None).reshape(-1)
    if dist.size != model.n_dist and not (model is LensModel.STANDARD and dist.size == 4):
        raise _bad(where, "distortion_coefficients", f"has {dist.size} coefficients but {name} has "
                   f"{model.n_dist} ({', '.join(model.dist_names)})")
    return CameraModel(ImageSize(w, h), model, K, dist)


# =========================================================================================
# The stereo rig file (epipolar.rig/1)
# =========================================================================================
#: Fields of the stereo calibration record; a rig file holds all of them or none.
_STEREO_RECORD_FIELDS = (
    "rms_px", "epipolar_error_px", "vertical_error_px", "pairs", "baseline_std_m", "rotation_std_deg",
    "depth_uncertainty", "disparity_sigma_px", "verdict", "reasons",
)
#: Record fields added after the first files: optional when reading (the dataclass has defaults).
_STEREO_LATER_STRINGS = ("intrinsics_mode", "std_method")
_STEREO_LATER_NUMBERS = ("pose_spread_deg", "pose_spread_m", "pose_spread_ratio")
#: Relative agreement asked of a rectification's baseline (from P2, Q) with the rig's.
_BASELINE_RTOL = 1e-3


def _split_rig(obj, caller: str) -> tuple[StereoRig, StereoCalibration | None]:
    if isinstance(obj, StereoCalibration):
        return obj.rig, obj
    if isinstance(obj, StereoRig):
        return obj, None
    raise InputError(f"{caller}: expected a StereoRig or a StereoCalibration, got {type(obj).__name__}")


def _rig_rectification(obj, rectification, caller: str) -> tuple[StereoRig, StereoCalibration | None,
                                                                   Rectification | None]:
    """The rig, its calibration record and the rectification to write (given or carried)."""
    rig, calibration = _split_rig(obj, caller)
    if rectification is not None:
        if not isinstance(rectification, Rectification):
            raise InputError(f"{caller}: rectification must be a Rectification, got {type(rectification).__name__}")
        if calibration is not None and rectification is not calibration.rectification:
            raise InputError(f"{caller}: a StereoCalibration carries its own rectification; to write another "
                             "one, replace it: dataclasses.replace(calibration, rectification=...)")
    return rig, calibration, rectification if rectification is not None else (
        calibration.rectification if calibration is not None else None)


def _same_camera(a: CameraModel, b: CameraModel) -> bool:
    return (a.image_size == b.image_size and a.model is b.model and np.array_equal(a.K, b.K)
            and np.array_equal(a.dist, b.dist))


def _embedded_camera(camera: CameraModel | MonoCalibration) -> dict:
    """camera_to_dict without the file-level ``software`` and ``created`` (the rig file has them)."""
    data = camera_to_dict(camera)
    del data["software"], data["created"]
    return data


def _rectification_to_dict(rect: Rectification) -> dict:
    return {
        "method": rect.method,
        "image_size": [rect.image_size.width, rect.image_size.height],
        "R1": rect.R1, "R2": rect.R2, "P1": rect.P1, "P2": rect.P2, "Q": rect.Q,
        "alpha": rect.alpha,
        "vertical": bool(rect.vertical),
        "roi_left": list(rect.roi_left),
        "roi_right": list(rect.roi_right),
        "H1": rect.H1,
        "H2": rect.H2,
        "F": rect.F,
        "n_matches": rect.n_matches,
        "n_inliers": rect.n_inliers,
        "offset_median_px": rect.offset_median_px,
        "raw_pixels": bool(rect.raw_pixels),
    }


def _pair_to_dict(pair: PairResult) -> dict:
    return {
        "left": str(pair.left_name),
        "right": str(pair.right_name),
        "used": pair.used,
        "reason": pair.reason,
        "rms_px": pair.rms_px,
        "epipolar_error_px": pair.epipolar_error_px,
        "vertical_error_px": pair.vertical_error_px,
        "right_from_left": pair.right_from_left.to_dict() if pair.right_from_left is not None else None,
        "n_points": pair.n_points,
    }


def _depth_to_dict(row: DepthUncertainty) -> dict:
    return {"range_m": row.range_m, "sigma_m": row.sigma_m, "sigma_disparity_m": row.sigma_disparity_m,
            "sigma_calibration_m": row.sigma_calibration_m, "disparity_px": row.disparity_px}


def rig_to_dict(obj: StereoRig | StereoCalibration, *, rectification: Rectification | None = None) -> dict:
    """The rig file's content as plain JSON values.

    Parameters
    ----------
    obj : StereoRig or StereoCalibration
        A calibration also writes its record (errors, pairs, depth uncertainty, verdict) and
        each camera's mono calibration record when it has one.
    rectification : Rectification, optional
        For a StereoRig: the rectification to keep with it (an imported rectified data set
        needs it). A StereoCalibration carries its own.

    Returns
    -------
    dict
        Ready for ``json.dumps``: ``format``, ``software``, ``created``, ``left``, ``right``
        (as camera files hold them), ``right_from_left``, ``baseline_m``, ``E``, ``F``,
        ``rectification`` (when there is one) and the calibration record. When the stereo
        solve refined a camera's intrinsics, ``left``/``right`` hold the refined camera and
        the mono calibration that started the solve goes to ``left_mono_calibration`` /
        ``right_mono_calibration``.

    Raises
    ------
    InputError
        If ``obj`` is not a rig or a calibration, or ``rectification`` is not a
        Rectification or is given with a StereoCalibration.
    """
    rig, calibration, rect = _rig_rectification(obj, rectification, "rig_to_dict")
    data: dict = {"format": RIG_FORMAT, "software": {"name": "epipolar", "version": __version__},
                  "created": _now_utc()}
    monos = {}
    for side, camera in (("left", rig.left), ("right", rig.right)):
        mono = getattr(calibration, f"{side}_calibration") if calibration is not None else None
        if mono is not None and _same_camera(mono.camera, camera):
            data[side] = _embedded_camera(mono)
        else:
            data[side] = _embedded_camera(camera)
            if mono is not None:
                monos[f"{side}_mono_calibration"] = _embedded_camera(mono)
    data.update(monos)
    data.update({
        "right_from_left": rig.right_from_left.to_dict(),
        "baseline_m": rig.baseline_m,
        "E": rig.E,
        "F": rig.F,
    })
    if rect is not None:
        data["rectification"] = _rectification_to_dict(rect)
    if calibration is not None:
        c = calibration
        data.update({
            "rms_px": c.rms_px,
            "epipolar_error_px": c.epipolar_error_px.to_dict(),
            "vertical_error_px": c.vertical_error_px.to_dict(),
            "baseline_std_m": c.baseline_std_m,
            "rotation_std_deg": c.rotation_std_deg,
            **{key: getattr(c, key) for key in _STEREO_LATER_STRINGS + _STEREO_LATER_NUMBERS},
            "disparity_sigma_px": c.disparity_sigma_px,
            "depth_uncertainty": [_depth_to_dict(row) for row in c.depth_uncertainty],
            "verdict": c.verdict,
            "reasons": [r.to_dict() for r in c.reasons],
            "pairs": [_pair_to_dict(p) for p in c.pairs],
        })
    return _jsonable(data)


def save_rig(path: PathLike, obj: StereoRig | StereoCalibration, *,
             rectification: Rectification | None = None) -> Path:
    """Write a rig file (atomically; parent folders are created).

    Parameters
    ----------
    path : str or os.PathLike
        Usually ``rig.json``.
    obj : StereoRig or StereoCalibration
    rectification : Rectification, optional
        As in :func:`rig_to_dict`.

    Returns
    -------
    Path

    Raises
    ------
    InputError
        As :func:`rig_to_dict`, or if the file cannot be written.
    """
    return atomic_write_text(path, _dumps(rig_to_dict(obj, rectification=rectification)) + "\n")


# --- rig file reading ------------------------------------------------------------------------
def has_stereo_record(data: dict) -> bool:
    """Whether a rig file's content holds a stereo calibration record (not only the rig)."""
    return isinstance(data, dict) and any(key in data for key in _STEREO_RECORD_FIELDS)


def _boolean(value, field: str, where: str) -> bool:
    if not isinstance(value, bool):
        raise _bad(where, field, f"expected true or false, got {value!r}")
    return value


def _object(value, field: str, where: str, what: str) -> dict:
    if not isinstance(value, dict):
        raise _bad(where, field, f"expected {what}, got {value!r}")
    return value


def _list(value, field: str, where: str) -> list:
    if not isinstance(value, list):
        raise _bad(where, field, f"expected a list, got {value!r}")
    return value


def _matrix_or_null(value, field: str, where: str, shape: tuple[int, int]) -> np.ndarray | None:
    return None if value is None else _array(value, field, where, shape=shape)


def _rectified_baseline_axis(P2: np.ndarray) -> int:
    """0 when P2 carries the baseline in x (horizontal rig), 1 when in y (vertical)."""
    return 1 if abs(P2[1, 3]) > abs(P2[0, 3]) else 0


def _check_rectification(P2: np.ndarray, Q: np.ndarray, where: str, field: str, *,
                         baseline_m: float | None, baseline_field: str) -> None:
    """P2 and Q describe the same baseline (and ``baseline_m``'s when given), naming the field."""
    k = _rectified_baseline_axis(P2)
    b_p2 = abs(P2[k, 3] / P2[k, k])
    if not math.isfinite(b_p2) or b_p2 == 0:
        raise _bad(where, f"{field}P2", f"has no baseline: P2[0, 3] and P2[1, 3] are both 0 ({P2.tolist()}); "
                   "expected -f·baseline in one of them")
    if not math.isclose(-Q[3, 2] * P2[k, 3] / P2[k, k], 1.0, rel_tol=_BASELINE_RTOL):
        b_q = abs(1.0 / Q[3, 2]) if Q[3, 2] != 0 else math.inf
        raise _bad(where, f"{field}Q", f"gives a baseline of {b_q:.6g} (1/Q[3, 2]) but P2 gives {b_p2:.6g} "
                   f"(-P2[{k}, 3]/P2[{k}, {k}]); they belong to different rigs or units")
    if baseline_m is not None and not math.isclose(b_p2, baseline_m, rel_tol=_BASELINE_RTOL):
        raise _bad(where, f"{field}P2", f"gives a baseline of {b_p2:.6g} m but {baseline_field} is "
                   f"{baseline_m:.6g} m; the rectification belongs to another rig, or the units differ")


def _rectification_from_dict(value, where: str, *, rig: StereoRig | None,
                             field: str = "rectification") -> Rectification | None:
    if value is None:
        return None
    value = _object(value, field, where, "an object with method, image_size, R1, R2, P1, P2, Q, ...")
    f = f"{field}."
    method = _string(_require(value, "method", where, f), f"{f}method", where)
    if method not in {m.value for m in RectifyMethod}:
        raise _bad(where, f"{f}method", f"unknown method {method!r}; expected one of "
                   + ", ".join(m.value for m in RectifyMethod))
    method = RectifyMethod(method)
    size = _require(value, "image_size", where, f)
    if not isinstance(size, list) or len(size) != 2:
        raise _bad(where, f"{f}image_size", f"expected [width, height] in pixels, got {size!r}")
    size = ImageSize(*(_integer(v, f"{f}image_size", where, minimum=1) for v in size))
    uncalibrated = method is RectifyMethod.HARTLEY  # its Q is all NaN (no scale), written as nulls
    mats = {}
    for key, shape in (("R1", (3, 3)), ("R2", (3, 3)), ("P1", (3, 4)), ("P2", (3, 4)), ("Q", (4, 4))):
        mats[key] = _array(_require(value, key, where, f), f"{f}{key}", where, shape=shape,
                           null_is_nan=uncalibrated and key == "Q")
    rois = []
    for key in ("roi_left", "roi_right"):
        roi = value.get(key, [0, 0, 0, 0])
        if not isinstance(roi, list) or len(roi) != 4:
            raise _bad(where, f"{f}{key}", f"expected [x, y, width, height] in pixels, got {roi!r}")
        rois.append(tuple(_integer(v, f"{f}{key}", where) for v in roi))
    if not uncalibrated:
        for key in ("R1", "R2"):
            R = mats[key]
            if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
                raise _bad(where, f"{f}{key}", "not a rotation matrix (R @ R.T != I or det(R) < 0)")
        _check_rectification(mats["P2"], mats["Q"], where, f, baseline_m=None if rig is None else rig.baseline_m,
                             baseline_field="|right_from_left.t|")
    return Rectification(
        method=method, image_size=size, **mats,
        alpha=_number(value.get("alpha"), f"{f}alpha", where, null_is_nan=True),
        vertical=_boolean(value.get("vertical", False), f"{f}vertical", where),
        roi_left=rois[0], roi_right=rois[1],
        H1=_matrix_or_null(value.get("H1"), f"{f}H1", where, (3, 3)),
        H2=_matrix_or_null(value.get("H2"), f"{f}H2", where, (3, 3)),
        F=_matrix_or_null(value.get("F"), f"{f}F", where, (3, 3)),
        n_matches=_integer(value.get("n_matches", 0), f"{f}n_matches", where),
        n_inliers=_integer(value.get("n_inliers", 0), f"{f}n_inliers", where),
        offset_median_px=_number(value.get("offset_median_px"), f"{f}offset_median_px", where, null_is_nan=True),
        raw_pixels=_boolean(value.get("raw_pixels", False), f"{f}raw_pixels", where),
    )


def _matches(stored, computed: np.ndarray) -> bool:
    """Whether a stored E or F is the one ``computed`` from right_from_left (both scaled to unit norm;
    ``computed`` is not zero, as t is not)."""
    norm_s = np.linalg.norm(stored)
    return norm_s > 0 and np.allclose(stored / norm_s, computed / np.linalg.norm(computed), rtol=0, atol=1e-6)


def rig_from_dict(data, *, where: str) -> StereoRig:
    """The rig (two cameras and right_from_left) from a rig file's content.

    Parameters
    ----------
    data : dict
        As :func:`rig_to_dict` makes it. ``format`` is checked when present.
    where : str
        What is being read, for messages, e.g. ``"rig file 'rig.json'"``.

    Returns
    -------
    StereoRig

    Raises
    ------
    FileFormatError
        Naming the field that is missing or wrong (``left``'s fields as
        ``"..., left camera: field 'K'"``, ``right_from_left.R``, ``baseline_m``, ``E``, ...).
    """
    if not isinstance(data, dict):
        raise FileFormatError(f"{where}: expected a JSON object with the rig's fields, got {type(data).__name__}")
    _check_format(data, where, required=False, kind=_RIG_KIND, major=_RIG_MAJOR)
    left = camera_from_dict(_require(data, "left", where), where=f"{where}, left camera")
    right = camera_from_dict(_require(data, "right", where), where=f"{where}, right camera")
    pose = _pose(_require(data, "right_from_left", where), "right_from_left", where)
    if pose is None:
        raise _bad(where, "right_from_left", "expected {'R': 3x3, 't': [x, y, z]} in metres, got null")
    if not np.linalg.norm(pose.t) > 0:
        raise _bad(where, "right_from_left.t", "is zero: the two cameras would sit at the same place")
    rig = StereoRig(left, right, pose)
    if data.get("baseline_m") is not None:
        stored = _number(data["baseline_m"], "baseline_m", where)
        if not math.isclose(stored, rig.baseline_m, rel_tol=1e-9):
            raise _bad(where, "baseline_m", f"is {stored!r} but |right_from_left.t| is {rig.baseline_m!r}; "
                       "the file was edited: fix right_from_left.t (metres), or delete baseline_m, E and F")
    for key, computed in (("E", rig.E), ("F", rig.F)):
        if data.get(key) is not None and not _matches(_array(data[key], key, where, shape=(3, 3)), computed):
            raise _bad(where, key, f"does not match right_from_left ({key} follows from R, t and the cameras); "
                       "the file was edited: delete E and F, they are recomputed")
    return rig


def _error_stats_from_dict(value, field: str, where: str) -> ErrorStats:
    value = _object(value, field, where, "{'mean', 'median', 'p95', 'max'}")
    return ErrorStats(**{key: _number(_require(value, key, where, f"{field}."), f"{field}.{key}", where,
                                      null_is_nan=True) for key in ("mean", "median", "p95", "max")})


def _pair_from_dict(value, field: str, where: str) -> PairResult:
    value = _object(value, field, where, "an object describing one image pair")

    def optional_number(key: str) -> float | None:
        return _number(value.get(key), f"{field}.{key}", where, nullable=True)

    return PairResult(
        left_name=_string(_require(value, "left", where, f"{field}."), f"{field}.left", where),
        right_name=_string(_require(value, "right", where, f"{field}."), f"{field}.right", where),
        used=_boolean(_require(value, "used", where, f"{field}."), f"{field}.used", where),
        reason=_string(value.get("reason"), f"{field}.reason", where, nullable=True),
        rms_px=optional_number("rms_px"),
        epipolar_error_px=optional_number("epipolar_error_px"),
        vertical_error_px=optional_number("vertical_error_px"),
        right_from_left=_pose(value.get("right_from_left"), f"{field}.right_from_left", where),
        n_points=_integer(value.get("n_points", 0), f"{field}.n_points", where),
    )


def _depth_from_dict(value, field: str, where: str) -> DepthUncertainty:
    value = _object(value, field, where, "{'range_m', 'sigma_m', 'sigma_disparity_m', 'sigma_calibration_m', "
                    "'disparity_px'}")
    keys = ("range_m", "sigma_m", "sigma_disparity_m", "sigma_calibration_m", "disparity_px")
    return DepthUncertainty(**{k: _number(_require(value, k, where, f"{field}."), f"{field}.{k}", where,
                                          null_is_nan=True) for k in keys})


def _mono_from_rig_dict(data: dict, side: str, camera: CameraModel, where: str) -> MonoCalibration | None:
    """The mono calibration of one side: in ``left`` itself, or in ``left_mono_calibration``."""
    if has_calibration_record(data[side]):
        return calibration_from_dict(data[side], where=f"{where}, {side} camera")
    key = f"{side}_mono_calibration"
    if data.get(key) is None:
        return None
    mono = calibration_from_dict(data[key], where=f"{where}, {key}")
    if _same_camera(mono.camera, camera):
        raise _bad(where, key, f"holds the same camera as {side!r}; its record belongs in {side!r} itself")
    return mono


def stereo_calibration_from_dict(data, *, where: str) -> StereoCalibration:
    """A stereo calibration from a rig file's content: the rig, its rectification and record.

    Parameters
    ----------
    data : dict
        As :func:`rig_to_dict` makes it from a StereoCalibration.
    where : str
        What is being read, for messages.

    Returns
    -------
    StereoCalibration

    Raises
    ------
    FileFormatError
        If the content holds no calibration record (an imported rig), or naming the field
        that is missing or wrong.
    """
    rig = rig_from_dict(data, where=where)
    if not has_stereo_record(data):
        raise FileFormatError(
            f"{where}: holds only a rig (cameras, right_from_left, rectification), no stereo calibration record "
            "(no rms_px, pairs, ...); it was imported or saved from a StereoRig. Use load_rig or load_rig_file, "
            "or run `epipolar calibrate-stereo` to get the record"
        )
    rect = _rectification_from_dict(_require(data, "rectification", where), where, rig=rig)
    if rect is None:
        raise _bad(where, "rectification", "a stereo calibration record needs its rectification, got null")
    verdict = _string(_require(data, "verdict", where), "verdict", where)
    if verdict not in {v.value for v in Verdict}:
        raise _bad(where, "verdict", f"unknown verdict {verdict!r}; expected one of "
                   + ", ".join(v.value for v in Verdict))
    reasons = _list(_require(data, "reasons", where), "reasons", where)
    pairs = _list(_require(data, "pairs", where), "pairs", where)
    depth = _list(_require(data, "depth_uncertainty", where), "depth_uncertainty", where)

    def number(key: str) -> float:
        return _number(_require(data, key, where), key, where, null_is_nan=True)

    return StereoCalibration(
        rig=rig,
        left_calibration=_mono_from_rig_dict(data, "left", rig.left, where),
        right_calibration=_mono_from_rig_dict(data, "right", rig.right, where),
        rms_px=number("rms_px"),
        epipolar_error_px=_error_stats_from_dict(_require(data, "epipolar_error_px", where), "epipolar_error_px",
                                                 where),
        vertical_error_px=_error_stats_from_dict(_require(data, "vertical_error_px", where), "vertical_error_px",
                                                 where),
        rectification=rect,
        pairs=tuple(_pair_from_dict(p, f"pairs[{i}]", where) for i, p in enumerate(pairs)),
        baseline_std_m=number("baseline_std_m"),
        rotation_std_deg=number("rotation_std_deg"),
        depth_uncertainty=tuple(_depth_from_dict(d, f"depth_uncertainty[{i}]", where) for i, d in enumerate(depth)),
        disparity_sigma_px=number("disparity_sigma_px"),
        verdict=Verdict(verdict),
        reasons=tuple(_reason_from_dict(r, f"reasons[{i}]", where) for i, r in enumerate(reasons)),
        # added after the first files were written: optional, with the dataclass's defaults
        **{key: _string(data[key], key, where) for key in _STEREO_LATER_STRINGS if key in data},
        **{key: _number(data[key], key, where, null_is_nan=True) for key in _STEREO_LATER_NUMBERS if key in data},
    )


def _read_rig_json(path: PathLike) -> tuple[dict, str]:
    where = f"rig file {str(path)!r}"
    text = _read_text(path, "rig file")
    if not text.strip():
        raise FileFormatError(f"{where}: the file is empty")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        hint = ""
        if text.lstrip().startswith("%YAML") or "!!opencv-matrix" in text:
            hint = "; if it is an OpenCV stereo YAML file, import it with `epipolar import-rig --format opencv`"
        elif "cam0=" in text:
            hint = "; it looks like a Middlebury calib.txt: import it with `epipolar import-rig --format middlebury`"
        elif text.lstrip().startswith(("P0:", "P_rect_")):
            hint = "; it looks like a KITTI calib.txt: import it with `epipolar import-rig --format kitti`"
        raise FileFormatError(f"{where}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg}){hint}") \
            from None
    if not isinstance(data, dict):
        raise FileFormatError(f"{where}: expected a JSON object with the rig's fields, got a {type(data).__name__}")
    _check_format(data, where, required=True, kind=_RIG_KIND, major=_RIG_MAJOR)
    return data, where


def load_rig(path: PathLike) -> StereoRig:
    """Read the rig (two cameras and right_from_left) from a rig file, with or without a record.

    Raises
    ------
    InputError
        If the file does not exist.
    FileFormatError
        If it is not a rig file (a camera file, say), or naming the field that is missing
        or wrong.
    """
    data, where = _read_rig_json(path)
    return rig_from_dict(data, where=where)


def load_stereo_calibration(path: PathLike) -> StereoCalibration:
    """Read a stereo calibration (rig, rectification and record) from a rig file.

    Raises
    ------
    InputError
        If the file does not exist.
    FileFormatError
        If the file holds no calibration record (an imported rig), is not a rig file, or
        naming the field that is missing or wrong.
    """
    data, where = _read_rig_json(path)
    return stereo_calibration_from_dict(data, where=where)


def load_rig_file(path: PathLike) -> tuple[StereoRig, Rectification | None, StereoCalibration | None]:
    """Whatever a rig file holds: the rig, its rectification (or None) and its calibration record (or None).

    An imported rectified data set (Middlebury, KITTI) has a rectification and no record; a
    calibration has both (the rectification is then the calibration's).

    Raises
    ------
    InputError
        If the file does not exist.
    FileFormatError
        If it is not a rig file, or naming the field that is missing or wrong.
    """
    data, where = _read_rig_json(path)
    if has_stereo_record(data):
        calibration = stereo_calibration_from_dict(data, where=where)
        return calibration.rig, calibration.rectification, calibration
    rig = rig_from_dict(data, where=where)
    return rig, _rectification_from_dict(data.get("rectification"), where, rig=rig), None


# =========================================================================================
# Stereo exports: OpenCV stereo YAML, ROS camera_info pair, Kalibr camchain
# =========================================================================================
def _export_parts(obj, rectification, caller: str) -> tuple[StereoRig, StereoCalibration | None, Rectification]:
    """The rig, its record, and the rectification to export (given, carried, else Bouguet with alpha 0)."""
    rig, calibration, rect = _rig_rectification(obj, rectification, caller)
    if rig.left.image_size != rig.right.image_size:
        raise InputError(f"{caller}: the rig's cameras have different image sizes (left {rig.left.image_size}, "
                         f"right {rig.right.image_size}); stereo formats take one size for both")
    if rect is None:
        rect = rectify_calibrated(rig)
    return rig, calibration, rect


def export_opencv_stereo(path: PathLike, obj: StereoRig | StereoCalibration, *,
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
        (:func:`~epipolar.rectification.rectify_calibrated`, alpha 0).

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
    rig, calibration, rect = _export_parts(obj, rectification, "export_opencv_stereo")
    flags = cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY | getattr(cv2, "FILE_STORAGE_FORMAT_YAML_1_0", 0)
    fs = cv2.FileStorage("stereo.yaml", flags)
    fs.writeComment(f"written by epipolar {__version__}; pixel (0, 0) is the centre of the top-left pixel")
    fs.writeComment("R, T map left-camera points to the right camera (right_from_left, as from stereoCalibrate)")
    fs.writeComment("T, the translations in P1/P2 and Q are in metres (T_unit)")
    fs.write("calibration_time", _now_utc())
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


def export_ros_stereo(folder: PathLike, obj: StereoRig | StereoCalibration, *,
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
    caller = "export_ros_stereo"
    rig, _, rect = _export_parts(obj, rectification, caller)
    names = tuple(camera_names) if isinstance(camera_names, (tuple, list)) else ()
    if (len(names) != 2 or not all(isinstance(n, str) and n.strip() and "/" not in n and "\\" not in n
                                   for n in names) or names[0] == names[1]):
        raise InputError(f"{caller}: camera_names must be two different non-empty names without '/', "
                         f"got {camera_names!r}")
    for side, camera in (("left", rig.left), ("right", rig.right)):
        if camera.model not in _ROS_MODELS:
            raise InputError(f"{caller}: ROS camera_info has no distortion model for the {side} camera's "
                             f"{camera.model} model (it knows plumb_bob, rational_polynomial and equidistant); "
                             "export with --format opencv, which keeps every coefficient")
    if rect.method is not RectifyMethod.BOUGUET or not np.all(np.isfinite(rect.Q)):
        raise InputError(f"{caller}: the rectification is {rect.method}'s, which has no metric baseline, and ROS "
                         "stereo needs one (P's Tx = -fx'·B); rectify with the calibrated (bouguet) method")
    if rect.vertical or _rectified_baseline_axis(rect.P2) == 1:
        raise InputError(f"{caller}: this rig is vertical, and ROS stereo (camera_info's P with Tx = -fx'·B) "
                         "only describes horizontal rigs; export with --format opencv")
    if rect.image_size != rig.left.image_size:
        raise InputError(f"{caller}: the rectified images are {rect.image_size} but the cameras' are "
                         f"{rig.left.image_size}; ROS rectifies to the raw image size")
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"{caller}: {str(folder)!r} is a file; give a folder for {names[0]}.yaml and "
                         f"{names[1]}.yaml")
    paths = (folder / f"{names[0]}.yaml", folder / f"{names[1]}.yaml")
    texts = (_ros_text(rig.left, names[0], rect.R1, rect.P1), _ros_text(rig.right, names[1], rect.R2, rect.P2))
    for p, text in zip(paths, texts, strict=True):
        atomic_write_text(p, text)
    return paths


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
    rig, _ = _split_rig(obj, caller)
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
        cam = {}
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


# =========================================================================================
# Stereo imports: OpenCV stereo YAML, Middlebury and KITTI calib.txt
# =========================================================================================
_CV_STEREO_KEYS = {
    "M1": ("M1", "K1", "cameraMatrix1"), "D1": ("D1", "distCoeffs1", "dist1"),
    "M2": ("M2", "K2", "cameraMatrix2"), "D2": ("D2", "distCoeffs2", "dist2"),
}
_RECTIFICATION_KEYS = ("R1", "R2", "P1", "P2", "Q")


def _cv_keys(fs) -> set[str]:
    """The top-level names of a FileStorage."""
    return set(fs.root().keys())


def _check_unit(unit_m, caller: str) -> float | None:
    if unit_m is None:
        return None
    if not _is_number(unit_m) or not math.isfinite(unit_m) or unit_m <= 0:
        raise InputError(f"{caller}: unit_m must be a positive number of metres (0.001 for millimetres), "
                         f"got {unit_m!r}")
    return float(unit_m)


def _cv_fixed(fs, key: str, where: str, shape: tuple[int, int], *, allow_nan: bool = False) -> np.ndarray:
    mat = _cv_matrix(fs, key, where)
    if mat.size != shape[0] * shape[1]:
        raise FileFormatError(f"{where}: {key!r} must be {shape[0]}x{shape[1]}, got {mat.size} numbers")
    mat = mat.reshape(shape)
    if not np.all(np.isfinite(mat)) and not (allow_nan and np.all(np.isnan(mat))):
        raise FileFormatError(f"{where}: {key!r} contains NaN or infinite values")
    return mat


def _cv_stereo_camera(fs, index: int, where: str, model: LensModel | None, size: ImageSize) -> CameraModel:
    k_key = _first_key(fs, _CV_STEREO_KEYS[f"M{index}"])
    d_key = _first_key(fs, _CV_STEREO_KEYS[f"D{index}"])
    for key, names in ((k_key, f"M{index}"), (d_key, f"D{index}")):
        if key is None:
            raise FileFormatError(f"{where}: no {names}; looked for " + ", ".join(_CV_STEREO_KEYS[names])
                                  + ("; if R, T and the intrinsics are in two files (as OpenCV's stereo_calib "
                                     "sample writes them), pass the intrinsics file with --intrinsics"))
    K = _cv_fixed(fs, k_key, where, (3, 3))
    _check_intrinsics(K, k_key, where)
    dist = _cv_matrix(fs, d_key, where).reshape(-1)
    if not np.all(np.isfinite(dist)):
        raise FileFormatError(f"{where}: {d_key!r} contains NaN or infinite values")
    if model is not None:
        _check_count(model, dist.size, where, "you asked for", InputError)
    else:
        model = _model_hint(fs, where, f"distortion_model{index}") or _model_hint(fs, where)
        if model is not None:
            _check_count(model, dist.size, where, f"the file's distortion_model{index}/fisheye_model names",
                         FileFormatError)
        elif dist.size == 4:
            raise InputError(f"{where}: {d_key!r} has 4 distortion coefficients, either a fisheye lens (k1..k4) or "
                             "a pinhole one without k3 (k1 k2 p1 p2); say which with --model fisheye or "
                             "--model standard")
        elif dist.size in _MODEL_BY_COUNT:
            # The smallest model that holds every non-zero coefficient: OpenCV's stereo_calib sample
            # writes 14 coefficients for a rational model, with s1..tau_y all exactly 0.
            n = next(n for n in sorted(_MODEL_BY_COUNT) if n >= dist.size or not np.any(dist[n:]))
            model, dist = _MODEL_BY_COUNT[n], dist[:n]
        else:
            raise FileFormatError(f"{where}: {d_key!r} has {dist.size} coefficients; OpenCV's models have "
                                  "4 (fisheye), 5, 8, 12 or 14")
    return CameraModel(size, model, K, dist)


def _cv_int(fs, key: str, where: str, default: int | None = None) -> int | None:
    if key not in _cv_keys(fs):
        return default
    value = _cv_number(fs.getNode(key))
    if value is None or not math.isfinite(value) or value != int(value):
        raise FileFormatError(f"{where}: {key!r} must be an integer")
    return int(value)


def _cv_rectification(fs, where: str, size: ImageSize, unit_m: float, baseline_units: float) -> Rectification | None:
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
        raise FileFormatError(f"{where}: 'rectification_method' is {method_name!r}; expected one of "
                              + ", ".join(m.value for m in RectifyMethod))
    method = RectifyMethod(method_name)
    R1, R2 = (_cv_fixed(fs, k, where, (3, 3)) for k in ("R1", "R2"))
    P1, P2 = (_cv_fixed(fs, k, where, (3, 4)) for k in ("P1", "P2"))
    Q = _cv_fixed(fs, "Q", where, (4, 4), allow_nan=method is RectifyMethod.HARTLEY)  # Hartley: all NaN
    if method is RectifyMethod.BOUGUET:
        for key, R in (("R1", R1), ("R2", R2)):
            if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
                raise FileFormatError(f"{where}: {key!r} is not a rotation matrix (R @ R.T != I or det(R) < 0)")
        # In T's unit, before scaling: a mismatch is the file's, not --unit's.
        _check_rectification(P2, Q, where, "", baseline_m=baseline_units, baseline_field="|T|")
    P1, P2, Q = P1.copy(), P2.copy(), Q.copy()
    P1[:, 3] *= unit_m
    P2[:, 3] *= unit_m
    Q[3, :] /= unit_m
    w = _cv_int(fs, "rectified_image_width", where, size.width)
    h = _cv_int(fs, "rectified_image_height", where, size.height)
    try:
        rect_size = ImageSize(w, h)
    except InputError as exc:
        raise FileFormatError(f"{where}: 'rectified_image_width/height': {exc}") from None
    rois = []
    for keys in (("roi1", "validPixROI1"), ("roi2", "validPixROI2")):
        key = _first_key(fs, keys)
        if key is None:  # not recorded: the whole rectified image
            rois.append((0, 0, rect_size.width, rect_size.height))
            continue
        roi = _cv_matrix(fs, key, where).reshape(-1)
        if roi.size != 4 or not np.all(roi == np.round(roi)) or np.any(roi < 0):
            raise FileFormatError(f"{where}: {key!r} must be 4 non-negative integers (x, y, width, height)")
        rois.append(tuple(int(v) for v in roi))
    alpha = _cv_number(fs.getNode("rectification_alpha")) if "rectification_alpha" in present else math.nan
    if alpha is None:
        raise FileFormatError(f"{where}: 'rectification_alpha' must be a number")
    vertical = _cv_int(fs, "vertical", where)
    H = [_cv_fixed(fs, k, where, (3, 3)) if k in present else None for k in ("H1", "H2")]
    return Rectification(method, rect_size, R1, R2, P1, P2, Q, alpha,
                         bool(vertical) if vertical is not None else _rectified_baseline_axis(P2) == 1,
                         rois[0], rois[1], H[0], H[1])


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
    caller = "import_opencv_stereo"
    unit_m = _check_unit(unit_m, caller)
    if model is not None:
        model = LensModel.parse(model)
    if image_size is not None and not isinstance(image_size, ImageSize):
        image_size = ImageSize(*image_size)
    where = f"OpenCV stereo file {str(path)!r}"
    fs = _open_filestorage(_read_text(path, "OpenCV stereo file"), where)
    fs_k, where_k = fs, where
    try:
        _refuse_epipolar_file(fs.getNode("format").string() if "format" in _cv_keys(fs) else None, where)
        if intrinsics is not None:
            where_k = f"OpenCV intrinsics file {str(intrinsics)!r}"
            fs_k = _open_filestorage(_read_text(intrinsics, "OpenCV intrinsics file"), where_k)
        for key in ("R", "T"):
            if key not in _cv_keys(fs):
                single = _first_key(fs, ("camera_matrix", "cameraMatrix", "K")) is not None
                hint = "; this looks like a single camera: import it with `epipolar import-camera`" if single else ""
                raise FileFormatError(f"{where}: no {key!r}; a stereo file holds R and T (right_from_left) as "
                                      f"stereoCalibrate returns them{hint}")
        R = _cv_fixed(fs, "R", where, (3, 3))
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise FileFormatError(f"{where}: 'R' is not a rotation matrix (R @ R.T != I or det(R) < 0)")
        T = _cv_fixed(fs, "T", where, (3, 1)).reshape(3)
        if not np.linalg.norm(T) > 0:
            raise FileFormatError(f"{where}: 'T' is zero: the two cameras would sit at the same place")

        file_unit = None
        if "T_unit" in _cv_keys(fs):
            name = fs.getNode("T_unit").string().strip()
            try:
                file_unit = parse_length(f"1{name}", name="T_unit")
            except InputError:
                raise FileFormatError(f"{where}: 'T_unit' is {name!r}; expected m, cm, mm, um, in or ft") from None
            if unit_m is not None and not math.isclose(unit_m, file_unit, rel_tol=1e-12):
                raise InputError(f"{where}: the file says T is in {name} ({file_unit:g} m) but a unit of "
                                 f"{unit_m:g} m was given; leave --unit out")
        unit = unit_m if unit_m is not None else (file_unit if file_unit is not None else 1.0)

        sizes = [s for s in (_cv_image_size(fs, where), _cv_image_size(fs_k, where_k) if fs_k is not fs else None)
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
        left = _cv_stereo_camera(fs_k, 1, where_k, model, size)
        right = _cv_stereo_camera(fs_k, 2, where_k, model, size)
        rect = _cv_rectification(fs, where, size, unit, float(np.linalg.norm(T)))
    finally:
        fs.release()
        if fs_k is not fs:
            fs_k.release()
    return StereoRig(left, right, Pose(R, T * unit)), rect


def _rectified_pair(size: ImageSize, K_left: np.ndarray, K_right: np.ndarray, baseline_m: float, *,
                    doffs_px: float | None = None) -> tuple[StereoRig, Rectification]:
    """An ideal rectified horizontal rig: no distortion, R = I, the right camera baseline_m along +x.

    ``Q`` follows OpenCV's ``stereoRectify``: ``W = (d + doffs) / B``, so that depth =
    f·B / (d + doffs), where ``doffs = cx_right - cx_left`` unless given (Middlebury's).
    """
    left = CameraModel(size, LensModel.STANDARD, K_left, np.zeros(5))
    right = CameraModel(size, LensModel.STANDARD, K_right, np.zeros(5))
    rig = StereoRig(left, right, Pose(np.eye(3), [-baseline_m, 0.0, 0.0]))
    f, cx, cy = K_left[0, 0], K_left[0, 2], K_left[1, 2]
    doffs = K_right[0, 2] - cx if doffs_px is None else doffs_px
    P1 = np.hstack([K_left, np.zeros((3, 1))])
    P2 = np.hstack([K_right, [[-f * baseline_m], [0.0], [0.0]]])
    Q = np.array([[1.0, 0.0, 0.0, -cx], [0.0, 1.0, 0.0, -cy], [0.0, 0.0, 0.0, f],
                  [0.0, 0.0, 1.0 / baseline_m, doffs / baseline_m]])
    full = (0, 0, size.width, size.height)
    rect = Rectification(RectifyMethod.BOUGUET, size, np.eye(3), np.eye(3), P1, P2, Q, math.nan, False, full, full)
    return rig, rect


def _middlebury_matrix(text: str, key: str, where: str) -> np.ndarray:
    body = text.strip()
    if not (body.startswith("[") and body.endswith("]")):
        raise FileFormatError(f"{where}: {key!r} must be a matrix [f 0 cx; 0 f cy; 0 0 1], got {text!r}")
    try:
        rows = [[float(v) for v in row.split()] for row in body[1:-1].split(";")]
    except ValueError:
        raise FileFormatError(f"{where}: {key!r} holds something that is not a number: {text!r}") from None
    if len(rows) != 3 or any(len(r) != 3 for r in rows):
        raise FileFormatError(f"{where}: {key!r} must be 3x3 ([f 0 cx; 0 f cy; 0 0 1]), got {text!r}")
    K = np.array(rows)
    _check_intrinsics(K, key, where)
    return K


def import_middlebury(path: PathLike) -> tuple[StereoRig, Rectification]:
    """Read a Middlebury 2014 ``calib.txt``: an already-rectified rig without distortion.

    The file gives ``cam0``, ``cam1`` (``[f 0 cx; 0 f cy; 0 0 1]``), ``doffs`` (``cx1 - cx0``,
    pixels), ``baseline`` (millimetres), ``width`` and ``height``; other lines (``ndisp``,
    ``vmin``, ...) are not needed. The rectification is the identity on both images and
    ``Q`` gives depth = f·baseline / (d + doffs) in metres, Middlebury's own formula (with
    ``doffs`` as written, which may differ from ``cx1 - cx0`` by the files' rounding).

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    (StereoRig, Rectification)

    Raises
    ------
    InputError
        If the file does not exist.
    FileFormatError
        If a field is missing or malformed, the cameras are not rectified (different f or
        cy), or ``doffs`` disagrees with ``cx1 - cx0``.

    References
    ----------
    Scharstein et al., "High-resolution stereo datasets with subpixel-accurate ground
    truth", GCPR 2014; https://vision.middlebury.edu/stereo/data/scenes2014/
    """
    where = f"Middlebury calib file {str(path)!r}"
    text = _read_text(path, "Middlebury calib file")
    fields: dict[str, str] = {}
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        key, sep, value = line.partition("=")
        if not sep:
            hint = "; it looks like a KITTI calib.txt: use --format kitti" if ":" in line else ""
            raise FileFormatError(f"{where}: line {n} is not 'name=value': {line.strip()!r}{hint}")
        fields[key.strip()] = value.strip()
    for key in ("cam0", "cam1", "doffs", "baseline", "width", "height"):
        if key not in fields:
            raise FileFormatError(f"{where}: missing {key!r} (a Middlebury 2014 calib.txt has cam0, cam1, doffs, "
                                  "baseline, width, height)")
    K0, K1 = (_middlebury_matrix(fields[k], k, where) for k in ("cam0", "cam1"))

    def number(key: str) -> float:
        try:
            value = float(fields[key])
        except ValueError:
            raise FileFormatError(f"{where}: {key!r} is {fields[key]!r}, not a number") from None
        if not math.isfinite(value):
            raise FileFormatError(f"{where}: {key!r} is {fields[key]!r}, not a finite number")
        return value

    doffs, baseline_mm, width, height = (number(k) for k in ("doffs", "baseline", "width", "height"))
    if baseline_mm <= 0:
        raise FileFormatError(f"{where}: 'baseline' must be a positive length in millimetres, got {baseline_mm:g}")
    try:
        size = ImageSize(width, height)
    except InputError as exc:
        raise FileFormatError(f"{where}: 'width'/'height': {exc}") from None
    for name, i, j in (("fx", 0, 0), ("fy", 1, 1), ("cy", 1, 2)):
        if not math.isclose(K0[i, j], K1[i, j], rel_tol=1e-9):
            raise FileFormatError(f"{where}: cam0 and cam1 differ in {name} ({K0[i, j]:g} and {K1[i, j]:g}): "
                                  "the images are not rectified")
    if K0[0, 1] != 0 or K1[0, 1] != 0:
        raise FileFormatError(f"{where}: cam0 or cam1 has skew; a rectified Middlebury camera has none")
    # The three numbers are written with 3 decimals: they may disagree by 0.0015 px (Pipes: 0.001).
    if not math.isclose(K1[0, 2] - K0[0, 2], doffs, abs_tol=0.002):
        raise FileFormatError(f"{where}: 'doffs' is {doffs:g} but cam1's cx - cam0's cx is "
                              f"{K1[0, 2] - K0[0, 2]:g}; they must agree (doffs is that difference)")
    return _rectified_pair(size, K0, K1, baseline_mm * 1e-3, doffs_px=doffs)


def _kitti_cameras(cameras) -> tuple[int, int]:
    if isinstance(cameras, str):
        parts = [p.strip() for p in cameras.split(",")]
    elif isinstance(cameras, (tuple, list)):
        parts = list(cameras)
    else:
        parts = []
    try:
        pair = tuple(int(p) for p in parts)
    except (TypeError, ValueError):
        pair = ()
    if len(pair) != 2 or not all(0 <= c <= 3 for c in pair) or pair[0] == pair[1]:
        raise InputError(f"cameras: expected two different KITTI cameras LEFT,RIGHT from 0-3, such as '2,3' "
                         f"(colour) or '0,1' (grey), got {cameras!r}")
    return pair


def import_kitti(path: PathLike, *, cameras: str | tuple[int, int] = "2,3",
                 image_size: ImageSize | None = None) -> tuple[StereoRig, Rectification]:
    """Read a KITTI ``calib.txt``: an already-rectified rig without distortion.

    KITTI gives each camera's rectified projection ``P0 .. P3`` (odometry ``calib.txt``;
    ``P_rect_00 .. P_rect_03`` in the raw data's ``calib_cam_to_cam.txt``, with ``S_rect``
    the image size). The two cameras chosen must share K; the baseline is
    ``(P_left[0, 3] - P_right[0, 3]) / fx`` (0.532 m for the colour pair 2,3 of the
    odometry set with fx = 718.856). The few millimetres of y and z offset KITTI's
    matrices also hold are left out: the images are used as rectified.

    Parameters
    ----------
    path : str or os.PathLike
    cameras : str or (int, int)
        ``"LEFT,RIGHT"``: ``"2,3"`` (colour, default) or ``"0,1"`` (grey).
    image_size : ImageSize, optional
        Required when the file has no ``S_rect`` (odometry's calib.txt does not: its images
        are 1241x376 in sequences 00-02; look at any image of the sequence).

    Returns
    -------
    (StereoRig, Rectification)

    Raises
    ------
    InputError
        If the file does not exist, ``cameras`` is not two of 0-3, the right camera is left
        of the left one, or the image size is missing or disagrees with ``S_rect``.
    FileFormatError
        If a projection matrix is missing or malformed, or the two do not share K.

    References
    ----------
    Geiger, Lenz, Urtasun, "Are we ready for autonomous driving? The KITTI vision benchmark
    suite", CVPR 2012.
    """
    pair = _kitti_cameras(cameras)
    if image_size is not None and not isinstance(image_size, ImageSize):
        image_size = ImageSize(*image_size)
    where = f"KITTI calib file {str(path)!r}"
    text = _read_text(path, "KITTI calib file")
    values: dict[str, list[str]] = {}
    for line in text.splitlines():
        key, sep, rest = line.partition(":")
        if sep:
            values[key.strip()] = rest.split()

    def numbers(key: str, n: int) -> np.ndarray:
        try:
            out = np.array([float(v) for v in values[key]])
        except ValueError:
            raise FileFormatError(f"{where}: {key!r} holds something that is not a number") from None
        if out.size != n or not np.all(np.isfinite(out)):
            raise FileFormatError(f"{where}: {key!r} must hold {n} finite numbers, got {len(values[key])}")
        return out

    P = []
    for c in pair:
        key = next((k for k in (f"P{c}", f"P_rect_0{c}") if k in values), None)
        if key is None:
            hint = "; it looks like a Middlebury calib.txt: use --format middlebury" if "cam0=" in text else ""
            raise FileFormatError(f"{where}: no P{c} (or P_rect_0{c}) for camera {c}; a KITTI calib.txt has "
                                  f"lines 'P0: 12 numbers' .. 'P3: ...'{hint}")
        Pc = numbers(key, 12).reshape(3, 4)
        _check_intrinsics(Pc[:, :3], key, where)
        P.append((key, Pc))
    (key_l, P_l), (key_r, P_r) = P
    if not np.allclose(P_l[:, :3], P_r[:, :3], rtol=1e-9, atol=0):
        raise FileFormatError(f"{where}: {key_l} and {key_r} have different K (their left 3x3); the cameras of a "
                              "rectified KITTI pair share it")
    K = P_l[:, :3].copy()
    baseline_m = (P_l[0, 3] - P_r[0, 3]) / K[0, 0]
    if baseline_m <= 0:
        raise InputError(f"{where}: camera {pair[1]} is to the left of camera {pair[0]} (baseline "
                         f"{baseline_m:.4g} m); swap them: cameras '{pair[1]},{pair[0]}'")
    size = None
    s_key = f"S_rect_0{pair[0]}"
    if s_key in values:
        w, h = numbers(s_key, 2)
        try:
            size = ImageSize(w, h)
        except InputError as exc:
            raise FileFormatError(f"{where}: {s_key!r}: {exc}") from None
    if size is None and image_size is None:
        raise InputError(f"{where}: the file gives no image size (KITTI odometry's calib.txt does not); pass it with "
                         "--image-size WxH (1241x376 for odometry sequences 00-02; any image of the sequence "
                         "tells)")
    if size is not None and image_size is not None and size != image_size:
        raise InputError(f"{where}: {s_key} says the image size is {size} but {image_size} was given "
                         "(leave --image-size out)")
    return _rectified_pair(size or image_size, K, K.copy(), float(baseline_m))
