"""File formats, all in one place: the epipolar camera file, OpenCV and ROS YAML, atomic writes.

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

__all__ = [
    "CAMERA_FORMAT", "atomic_write_bytes", "atomic_write_text", "calibration_from_dict", "camera_from_dict",
    "camera_to_dict", "export_opencv_yaml", "export_ros_yaml", "has_calibration_record", "import_opencv_yaml",
    "import_ros_yaml", "load_calibration", "load_camera", "load_camera_file", "save_camera",
]

CAMERA_FORMAT = "epipolar.camera/1"
_CAMERA_KIND, _CAMERA_MAJOR = "epipolar.camera", 1

#: What other epipolar formats are, for "this is a ..., not a camera file".
_OTHER_FORMATS = {"epipolar.rig": "a stereo rig file", "epipolar.stereo": "a stereo rig file"}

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


def _check_format(data: dict, where: str, *, required: bool) -> None:
    """Check ``format``: an epipolar camera file of a major version this reader knows."""
    if "format" not in data:
        if not required:
            return
        hint = ""
        if {"camera_matrix", "cameraMatrix", "image_width"} & set(data):
            hint = "; it looks like an OpenCV or ROS calibration: import it with `epipolar import-camera`"
        raise FileFormatError(f"{where}: not an epipolar camera file: no 'format' field "
                              f"(expected {CAMERA_FORMAT!r}){hint}")
    fmt = data["format"]
    kind, _, version = str(fmt).partition("/")
    if not isinstance(fmt, str) or kind != _CAMERA_KIND:
        raise FileFormatError(f"{where}: this is {_describe_format(fmt)} (format {fmt!r}), not a camera file; "
                              f"expected format {CAMERA_FORMAT!r}")
    major = version.split(".")[0]
    if not major.isdigit():
        raise _bad(where, "format", f"cannot read the version in {fmt!r}; expected {CAMERA_FORMAT!r}")
    if int(major) > _CAMERA_MAJOR:
        raise FileFormatError(f"{where}: format {fmt!r} is newer than this epipolar ({__version__}) reads "
                              f"({CAMERA_FORMAT!r}); upgrade epipolar to read it")
    if int(major) < _CAMERA_MAJOR:
        raise FileFormatError(f"{where}: format {fmt!r} is older than any epipolar release; expected {CAMERA_FORMAT!r}")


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
        raise FileFormatError(f"{where}: this is already an epipolar file (format {fmt!r}), nothing to import; "
                              "use it as it is, or export it with `epipolar export-camera`")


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


def _model_hint(fs, where: str) -> LensModel | None:
    """The model a file names: ``distortion_model`` (ours, ROS's or 'fisheye') or ``fisheye_model: 1``."""
    present = set(fs.root().keys())
    if "fisheye_model" in present and (_cv_number(fs.getNode("fisheye_model")) or 0) != 0:
        return LensModel.FISHEYE
    if "distortion_model" not in present:
        return None
    name = fs.getNode("distortion_model").string().strip().lower()
    if name in _FISHEYE_NAMES:
        return LensModel.FISHEYE
    ros = {v: k for k, v in _ROS_MODELS.items()}
    if name in ros:
        return ros[name]
    try:
        return LensModel.parse(name)
    except InputError:
        raise FileFormatError(f"{where}: 'distortion_model' is {name!r}, which epipolar does not know; expected "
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
    P = np.hstack([cam.K, np.zeros((3, 1))])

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
        "rectification_matrix": matrix(np.eye(3)),
        "projection_matrix": matrix(P),
    }
    return atomic_write_text(path, yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))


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
