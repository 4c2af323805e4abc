"""Reading and writing the project's JSON files: compact JSON, and field checks that name the file,
the field, what was expected and what came.
"""

from __future__ import annotations

import enum
import json
import math
import sys
from collections.abc import Callable, Iterable, Mapping
from datetime import UTC, datetime
from typing import Any, Literal, TypeVar, overload

import numpy as np
from numpy.typing import ArrayLike

from epipolar.core.camera import ImageSize
from epipolar.core.checks import describe_value
from epipolar.core.documents import parse_json
from epipolar.core.errors import FileFormatError, InputError
from epipolar.core.files import PathLike, read_text_file
from epipolar.core.version import __version__

__all__ = [
    "bad_field", "check_distortion", "check_format", "check_image_size", "check_intrinsics", "describe_format",
    "dumps", "field_array", "field_bool", "field_enum", "field_integer", "field_list", "field_matrix_or_null", "field_number",
    "field_object", "fields_object", "field_string", "file_or_given_size", "FORMAT_NOUNS", "is_number", "jsonable",
    "MAX_DIST_COEFFICIENT",
    "MAX_FIELD_INTEGER", "MAX_IMAGE_SIDE_PX", "MAX_INTRINSIC_PX", "MAX_TRANSLATION_M", "member_number",
    "now_utc", "OTHER_FORMATS", "read_json_object", "require_field", "shape_text",
]


CAMERA_KIND, CAMERA_MAJOR = "epipolar.camera", 1

RIG_KIND, RIG_MAJOR = "epipolar.rig", 1

ARRAY_KIND, ARRAY_MAJOR = "epipolar.array", 1

FORMAT_NOUNS = {CAMERA_KIND: "camera file", RIG_KIND: "stereo rig file", ARRAY_KIND: "camera array file"}

#: What other epipolar formats are, for "this is a ..., not a camera file".
OTHER_FORMATS = {"epipolar.camera": "a camera file", "epipolar.rig": "a stereo rig file",
                  "epipolar.stereo": "a stereo rig file", "epipolar.array": "a camera array file"}


@overload
def jsonable(obj: dict[Any, Any]) -> dict[str, Any]: ...
@overload
def jsonable(obj: list[Any] | tuple[Any, ...]) -> list[Any]: ...
@overload
def jsonable(obj: np.ndarray | np.generic | enum.Enum | str | float | None) -> Any: ...
def jsonable(obj: object) -> Any:
    """Plain JSON values from numpy arrays, enums and floats (NaN and inf become None).

    A dict comes back a dict (keys as strings), a list or tuple a list, anything else the JSON value
    it stands for (None, bool, int, float or str; a list for an array); another type is a TypeError.
    """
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
        return jsonable(obj.tolist())
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    raise TypeError(f"cannot write a value of type {type(obj).__name__!r} to JSON")


def dumps(obj: Any, level: int = 0) -> str:
    """JSON with objects and nested lists indented, and lists of plain values on one line."""
    pad, inner = "  " * level, "  " * (level + 1)
    if isinstance(obj, dict):
        if not obj:
            return "{}"
        items = (f"{inner}{json.dumps(k, ensure_ascii=False)}: {dumps(v, level + 1)}" for k, v in obj.items())
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(obj, list) and any(isinstance(v, (dict, list)) for v in obj):
        return "[\n" + ",\n".join(inner + dumps(v, level + 1) for v in obj) + "\n" + pad + "]"
    return json.dumps(obj, ensure_ascii=False, allow_nan=False)


def now_utc() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds").replace("+00:00", "Z")


def read_json_object(path: PathLike, kind: str, noun: str, hint: Callable[[str], str]) -> tuple[dict[str, Any], str]:
    """The JSON object a ``kind`` file holds (``"camera file"``), and how messages name the file.

    ``hint(text)`` is added to the message when the text is not JSON (what it looks like instead, and
    how to import it); ``noun`` names the object ("camera": "a JSON object with the camera's fields").

    Raises
    ------
    InputError
        If the file cannot be read.
    FileFormatError
        If it is empty, not JSON, or not a JSON object.
    """
    where = f"{kind} {str(path)!r}"
    text = read_text_file(path, kind)
    if not text.strip():
        raise FileFormatError(f"{where}: the file is empty")
    try:
        data = parse_json(text, where)
    except json.JSONDecodeError as exc:
        raise FileFormatError(f"{where}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg}){hint(text)}") \
            from None
    if not isinstance(data, dict):
        raise FileFormatError(f"{where}: expected a JSON object with the {noun}'s fields, got a {type(data).__name__}")
    return data, where


def fields_object(data: Any, where: str, noun: str) -> dict[str, Any]:
    """``data`` when it is a JSON object (the fields of a camera, rig or array file), else a FileFormatError."""
    if not isinstance(data, dict):
        raise FileFormatError(f"{where}: expected a JSON object with the {noun}'s fields, got {type(data).__name__}")
    return data


def bad_field(where: str, field: str, message: str) -> FileFormatError:
    return FileFormatError(f"{where}: field {field!r}: {message}")


def require_field(data: Mapping[str, Any], key: str, where: str, prefix: str = "") -> Any:
    if key not in data:
        raise FileFormatError(f"{where}: missing field {prefix + key!r}")
    return data[key]


def member_number(obj: Mapping[str, Any], key: str, field: str, where: str) -> float:
    """The number under ``key`` of the object at ``field`` (required; null is NaN), named ``field.key``."""
    return field_number(require_field(obj, key, where, f"{field}."), f"{field}.{key}", where, null_is_nan=True)


def is_number(value: Any) -> bool:
    """A JSON number a float can hold (an integer of 400 digits is not: ``float()`` would overflow)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    return isinstance(value, float) or abs(value) <= sys.float_info.max


@overload
def field_number(value: Any, field: str, where: str, *, nullable: Literal[False] = ...,
                 null_is_nan: bool = ...) -> float: ...
@overload
def field_number(value: Any, field: str, where: str, *, nullable: bool, null_is_nan: bool = ...) -> float | None: ...
def field_number(value: Any, field: str, where: str, *, nullable: bool = False, null_is_nan: bool = False) -> float | None:
    """A float from a JSON number; ``null`` -> None (``nullable``) or NaN (``null_is_nan``)."""
    if value is None and (nullable or null_is_nan):
        return math.nan if null_is_nan else None
    if not is_number(value):
        raise bad_field(where, field, f"expected a number, got {describe_value(value)}")
    return float(value)


#: The largest integer a field holds (counts, sizes, ids, indices: all 32-bit in OpenCV and numpy).
MAX_FIELD_INTEGER = 2**31 - 1


def field_integer(value: Any, field: str, where: str, *, minimum: int = 0) -> int:
    if not is_number(value) or not math.isfinite(value) or int(value) != value:
        raise bad_field(where, field, f"expected an integer, got {describe_value(value)}")
    if value < minimum:
        raise bad_field(where, field, f"must be at least {minimum}, got {describe_value(value)}")
    if value > MAX_FIELD_INTEGER:
        raise bad_field(where, field, f"must be at most {MAX_FIELD_INTEGER}, got {describe_value(value)}")
    return int(value)


@overload
def field_string(value: Any, field: str, where: str, *, nullable: Literal[False] = ...) -> str: ...
@overload
def field_string(value: Any, field: str, where: str, *, nullable: bool) -> str | None: ...
def field_string(value: Any, field: str, where: str, *, nullable: bool = False) -> str | None:
    if value is None and nullable:
        return None
    if not isinstance(value, str):
        raise bad_field(where, field, f"expected a string, got {describe_value(value)}")
    return value


_Choice = TypeVar("_Choice", bound=enum.Enum)


def field_enum(value: Any, field: str, where: str, choices: type[_Choice], noun: str) -> _Choice:
    """The member of ``choices`` a JSON string names: ``"unknown {noun} 'x'; expected one of ..."`` otherwise."""
    text = field_string(value, field, where)
    if text not in {c.value for c in choices}:
        raise bad_field(where, field, f"unknown {noun} {describe_value(text)}; expected one of "
                        + ", ".join(str(c.value) for c in choices))
    return choices(text)


def shape_text(shape: tuple[int | None, ...]) -> str:
    return "x".join("N" if n is None else str(n) for n in shape)


def field_array(value: Any, field: str, where: str, *, shape: tuple[int | None, ...], null_is_nan: bool = False,
                max_abs: float | None = None) -> np.ndarray:
    """A float64 array of ``shape`` (None = any length) from nested JSON lists.

    ``null`` entries are NaN when ``null_is_nan``, else an error (they stand for NaN or
    inf, which a matrix such as K cannot hold). ``max_abs``: the largest magnitude an entry
    may have (pixels, metres: a value no camera or rig has is the file's error, not a
    figure to compute with).
    """
    what = f"a {shape_text(shape)} array" if len(shape) > 1 else f"a list of {shape_text(shape)} numbers"

    def walk(v: Any, depth: int, index: str) -> float | list[Any]:
        if depth == len(shape):
            if v is None and null_is_nan:
                return math.nan
            if not is_number(v):
                found = "null (NaN or infinite when written)" if v is None else repr(v)
                raise bad_field(where, field, f"entry {index} is {found}, not a number")
            if not math.isfinite(v) and not null_is_nan:
                raise bad_field(where, field, f"entry {index} is {describe_value(v)}, not a finite number")
            if max_abs is not None and abs(v) > max_abs:
                raise bad_field(where, field, f"entry {index} is {describe_value(v)}, beyond ±{max_abs:g}")
            return float(v)
        if not isinstance(v, list):
            raise bad_field(where, field, f"expected {what}, got {describe_value(v)}" if depth == 0 else
                       f"entry {index} is {describe_value(v)}, expected a list ({what})")
        n = shape[depth]
        if n is not None and len(v) != n:
            unit = "rows" if depth == 0 and len(shape) > 1 else "entries"
            at = "" if depth == 0 else f"entry {index} "
            raise bad_field(where, field, f"{at}has {len(v)} {unit}, expected {n} ({what})")
        return [walk(x, depth + 1, f"{index}[{i}]") for i, x in enumerate(v)]

    out = np.asarray(walk(value, 0, ""), dtype=np.float64)
    if out.size == 0:
        out = out.reshape(tuple(0 if n is None else n for n in shape))
    return out


#: Largest image side read from a file, pixels: OpenCV's image maps address at most 32767
#: (SHRT_MAX) pixels along a side, and no calibration camera comes near it.
MAX_IMAGE_SIDE_PX = 32767

#: Largest focal length or principal point coordinate read, pixels (a 10 m lens on 1 µm pixels).
MAX_INTRINSIC_PX = 1e7

#: Largest translation read, metres (a board pose, a baseline): 1000 km.
MAX_TRANSLATION_M = 1e6

#: Largest distortion coefficient read, in absolute value. Real lenses stay far inside: a
#: fisheye's Kannala-Brandt k1..k4 within ±2, a rational fit of a real lens within tens
#: (the OpenCV stereo sample: ±19; tilted: ±15). Beyond this no image comes out of the model.
MAX_DIST_COEFFICIENT = 1e4


def file_or_given_size(in_file: ImageSize | None, given: ImageSize | None, *, missing: str,
                       differs: str) -> ImageSize:
    """The image size a foreign file gives, else the one the user gave (``--image-size``).

    Raises
    ------
    InputError
        With ``missing`` when neither gives one, with ``differs`` when both do and they disagree.
    """
    if in_file is None and given is None:
        raise InputError(missing)
    if in_file is not None and given is not None and in_file != given:
        raise InputError(differs)
    size = in_file or given
    assert size is not None  # one of the two, checked above
    return size


def check_image_size(width: int, height: int, field: str, where: str) -> None:
    """1 <= width, height <= MAX_IMAGE_SIDE_PX, naming the field."""
    for name, value in (("width", width), ("height", height)):
        if not 1 <= value <= MAX_IMAGE_SIDE_PX:
            raise bad_field(where, field, f"the {name} {value} px is outside 1..{MAX_IMAGE_SIDE_PX} px; no camera "
                            "calibration has images of that size")


def check_distortion(dist: ArrayLike, names: Iterable[str], field: str, where: str) -> None:
    """Finite coefficients within ±MAX_DIST_COEFFICIENT (tilts τx, τy within ±90°), naming the coefficient."""
    for name, value in zip(names, np.asarray(dist, dtype=np.float64).reshape(-1), strict=False):
        if not math.isfinite(value):
            raise bad_field(where, field, f"{name} is {value}, not a finite number")
        limit = math.pi / 2 if name.startswith("tau") else MAX_DIST_COEFFICIENT
        if abs(value) > limit:
            what = "radians (a tilt beyond 90°)" if name.startswith("tau") else "(no real lens comes near it)"
            raise bad_field(where, field, f"{name} = {value:.6g} is beyond ±{limit:.6g} {what}; this is not a lens "
                            "calibration: check the file")


def check_intrinsics(K: np.ndarray, field: str, where: str) -> None:
    """fx, fy > 0 and the [[fx, s, cx], [0, fy, cy], [0, 0, 1]] layout, naming the field."""
    if not np.all(np.isfinite(K)):
        raise bad_field(where, field, "contains NaN or infinite values")
    for name, value in (("fx", K[0, 0]), ("fy", K[1, 1])):
        if value <= 0:
            raise bad_field(where, field, f"the focal length {name} must be positive, got {value:g}")
    for name, value in (("fx", K[0, 0]), ("fy", K[1, 1]), ("skew", K[0, 1]), ("cx", K[0, 2]), ("cy", K[1, 2])):
        if abs(value) > MAX_INTRINSIC_PX:
            raise bad_field(where, field, f"{name} = {value:.6g} px is beyond ±{MAX_INTRINSIC_PX:g} px; this is not "
                            "a camera calibration: check the file")
    if K[1, 0] != 0 or not np.allclose(K[2], [0.0, 0.0, 1.0]):
        raise bad_field(where, field, "not an intrinsic matrix [[fx, skew, cx], [0, fy, cy], [0, 0, 1]]: "
                   f"{K.tolist()}")


def describe_format(fmt: object) -> str:
    kind = str(fmt).split("/")[0]
    if kind in OTHER_FORMATS:
        return OTHER_FORMATS[kind]
    if kind.startswith("epipolar."):
        return f"an epipolar {kind[len('epipolar.'):]!r} file"
    return "some other file"


def check_format(data: Mapping[str, Any], where: str, *, required: bool, kind: str = CAMERA_KIND,
                  major: int = CAMERA_MAJOR) -> None:
    """Check ``format``: an epipolar file of ``kind`` (camera or rig) and a major version this reader knows."""
    expected, noun = f"{kind}/{major}", FORMAT_NOUNS[kind]
    if "format" not in data:
        if not required:
            return
        hint = ""
        if {"camera_matrix", "cameraMatrix", "image_width", "M1", "R", "T"} & set(data):
            command = "import-camera" if kind == CAMERA_KIND else "import-rig"
            hint = f"; it looks like an OpenCV or ROS calibration: import it with `epipolar {command}`"
        raise FileFormatError(f"{where}: not an epipolar {noun}: no 'format' field "
                              f"(expected {expected!r}){hint}")
    fmt = data["format"]
    found, _, version = str(fmt).partition("/")
    if not isinstance(fmt, str) or found != kind:
        hint = ""
        if kind == CAMERA_KIND and found in ("epipolar.rig", "epipolar.stereo"):
            hint = (" (it holds two cameras, under 'left' and 'right': pass it where a rig is expected, "
                    "or read it with load_rig)")
        elif kind == RIG_KIND and found == CAMERA_KIND:
            hint = (" (a rig file holds two cameras and right_from_left: `epipolar calibrate-stereo` "
                    "or `epipolar import-rig` makes one)")
        raise FileFormatError(f"{where}: this is {describe_format(fmt)} (format {describe_value(fmt)}), not a {noun}; "
                              f"expected format {expected!r}{hint}")
    found_major = version.split(".")[0]
    if not found_major.isdigit():
        raise bad_field(where, "format", f"cannot read the version in {describe_value(fmt)}; expected {expected!r}")
    if int(found_major) > major:
        raise FileFormatError(f"{where}: format {describe_value(fmt)} is newer than this epipolar ({__version__}) reads "
                              f"({expected!r}); upgrade epipolar to read it")
    if int(found_major) < major:
        raise FileFormatError(f"{where}: format {describe_value(fmt)} is older than any epipolar release; expected {expected!r}")


def field_bool(value: Any, field: str, where: str) -> bool:
    if not isinstance(value, bool):
        raise bad_field(where, field, f"expected true or false, got {describe_value(value)}")
    return value


def field_object(value: Any, field: str, where: str, what: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise bad_field(where, field, f"expected {what}, got {describe_value(value)}")
    return value


def field_list(value: Any, field: str, where: str) -> list[Any]:
    if not isinstance(value, list):
        raise bad_field(where, field, f"expected a list, got {describe_value(value)}")
    return value


def field_matrix_or_null(value: Any, field: str, where: str, shape: tuple[int, int]) -> np.ndarray | None:
    return None if value is None else field_array(value, field, where, shape=shape)
