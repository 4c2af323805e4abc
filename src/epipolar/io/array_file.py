"""The camera array file (``epipolar.array/1``): every camera as the camera file holds it, each camera's
pose ``<camera>_from_<reference>`` with its standard deviations, the pairs of cameras with their
errors, the frames, and the verdict.

Layout (metres, pixels; NaN and infinity written as ``null``)::

    {
      "format": "epipolar.array/1", "software": {...}, "created": "...",
      "reference": "c1",
      "board": "charuco:20x20:4mm:3.2mm:DICT_4X4_1000",
      "rms_px": 0.61,                       # the joint solve, every corner of every camera
      "view_fit_ratio": 1.02,               # a view's RMS under the shared board pose / under its own
      "cameras": {
        "c1": {...camera file fields (K, dist, K_std, rms_px, views, ...)...,
               "array": {"mono_rms_px": 0.58, "n_views": 19, "n_shared_views": 17}},
        ...
      },
      "poses": {
        "c2_from_c1": {"R": 3x3, "t": [x, y, z], "R_std_deg": [3], "t_std_m": [3],
                       "rotation_std_deg": s, "translation_std_m": s, "covariance": 6x6},
        ...
      },
      "pairs": [{"cameras": ["c1", "c2"], "pose": "c2_from_c1", "b_from_a": {"R", "t"},
                 "n_shared_views", "rms_px", "epipolar_error_px": {"mean", "median", "p95", "max"},
                 "baseline_m", "baseline_std_m", "rotation_std_deg", "pose_spread_deg", "pose_spread_m",
                 "pose_spread_ratio"}, ...],
      "frames": [{"index": 0, "files": {"c1": "...", ...}, "ref_from_board": {"R", "t"} | null,
                  "used_by": ["c1", "c2"]}, ...],
      "verdict": "good" | "usable" | "poor", "reasons": [...], "std_method": "...", "solver": "..."
    }

Pose covariances are of (rotation applied on the left, radians; translation, metres):
``R_true ≈ exp([ω]x) R``. Readers accept any ``1.x`` file and ignore fields they do not know.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from epipolar.calibration.array_types import (
    ArrayCalibration,
    ArrayCamera,
    ArrayFrame,
    ArrayPair,
    check_camera_name,
    pose_name,
)
from epipolar.calibration.setups import ArraySetup, array_calibration
from epipolar.calibration.stereo_types import ErrorStats
from epipolar.core.checks import describe_value
from epipolar.core.errors import EpipolarError, FileFormatError, InputError
from epipolar.core.files import PathLike, atomic_write_text, read_text_file
from epipolar.core.geometry import Pose
from epipolar.core.quality import Verdict
from epipolar.core.version import __version__
from epipolar.io.camera_file import calibration_from_dict, camera_to_dict, field_pose, reason_from_dict
from epipolar.io.fields import (
    ARRAY_KIND,
    ARRAY_MAJOR,
    bad_field,
    check_format,
    dumps,
    field_array,
    field_enum,
    field_integer,
    field_list,
    field_number,
    field_object,
    field_string,
    fields_object,
    jsonable,
    member_number,
    now_utc,
    require_field,
)
from epipolar.targets.board import parse_board

__all__ = [
    "ARRAY_FORMAT", "array_from_dict", "array_to_dict", "load_array", "MAX_ARRAY_CAMERAS", "open_array", "save_array",
]


ARRAY_FORMAT = "epipolar.array/1"

#: Cameras an array file may hold: a bound on what a hostile file can make a reader build.
MAX_ARRAY_CAMERAS = 256


def _camera_to_dict(cam: ArrayCamera) -> dict[str, Any]:
    data = camera_to_dict(cam.calibration)
    del data["software"], data["created"]
    data["array"] = {"mono_rms_px": cam.mono_rms_px, "n_views": cam.n_views, "n_shared_views": cam.n_shared_views}
    return data


def _pose_to_dict(cam: ArrayCamera) -> dict[str, Any]:
    return {**cam.cam_from_ref.to_dict(), "R_std_deg": cam.R_std_deg, "t_std_m": cam.t_std_m,
            "rotation_std_deg": cam.rotation_std_deg, "translation_std_m": cam.translation_std_m,
            "covariance": cam.pose_covariance}


def _pair_to_dict(p: ArrayPair) -> dict[str, Any]:
    return {"cameras": [p.a, p.b], "pose": p.name, "b_from_a": p.b_from_a.to_dict(), "n_shared_views": p.n_shared_views,
            "rms_px": p.rms_px, "epipolar_error_px": p.epipolar_error_px.to_dict(), "baseline_m": p.baseline_m,
            "baseline_std_m": p.baseline_std_m, "rotation_std_deg": p.rotation_std_deg,
            "pose_spread_deg": p.pose_spread_deg, "pose_spread_m": p.pose_spread_m,
            "pose_spread_ratio": p.pose_spread_ratio, "corner_offset_px": p.corner_offset_px,
            "parallax_px": p.parallax_px, "covariance": p.pose_covariance}


def array_to_dict(calib: ArrayCalibration | ArraySetup) -> dict[str, Any]:
    """The array file's content as plain JSON values.

    Raises
    ------
    InputError
        If ``calib`` is not an ArrayCalibration.
    """
    calib = array_calibration(calib, "an array file")
    ref = calib.reference
    data = {
        "format": ARRAY_FORMAT, "software": {"name": "epipolar", "version": __version__}, "created": now_utc(),
        "reference": ref, "board": calib.board.spec, "rms_px": calib.rms_px,
        "cameras": {c.name: _camera_to_dict(c) for c in calib.cameras},
        "poses": {pose_name(c.name, ref): _pose_to_dict(c) for c in calib.cameras if c.name != ref},
        "pairs": [_pair_to_dict(p) for p in calib.pairs],
        "frames": [{"index": f.index, "files": dict(f.files),
                    "ref_from_board": f.ref_from_board.to_dict() if f.ref_from_board is not None else None,
                    "used_by": list(f.used_by)} for f in calib.frames],
        "view_fit_ratio": calib.view_fit_ratio,
        "verdict": calib.verdict, "reasons": [r.to_dict() for r in calib.reasons], "std_method": calib.std_method,
        "solver": calib.solver,
    }
    return jsonable(data)


def save_array(path: PathLike, calib: ArrayCalibration | ArraySetup) -> Path:
    """Write an array file (atomically; parent folders are created).

    Raises
    ------
    InputError
        If ``calib`` is not an ArrayCalibration, or the file cannot be written.
    """
    return atomic_write_text(path, dumps(array_to_dict(calib)) + "\n")


def _names(value: Any, field: str, where: str, known: set[str]) -> list[str]:
    names = field_list(value, field, where)
    out = []
    for i, n in enumerate(names):
        n = field_string(n, f"{field}[{i}]", where)
        if n not in known:
            raise bad_field(where, f"{field}[{i}]", f"{n!r} is not one of the cameras ({', '.join(sorted(known))})")
        out.append(n)
    return out


def _pair_from_dict(value: Any, field: str, where: str, known: set[str]) -> ArrayPair:
    value = field_object(value, field, where, "an object describing one pair of cameras")
    names = _names(require_field(value, "cameras", where, f"{field}."), f"{field}.cameras", where, known)
    if len(names) != 2 or names[0] == names[1]:
        raise bad_field(where, f"{field}.cameras", f"expected two different camera names, got {names!r}")
    a, b = names
    e = field_object(require_field(value, "epipolar_error_px", where, f"{field}."), f"{field}.epipolar_error_px", where,
                     "{'mean', 'median', 'p95', 'max'}")

    def num(key: str) -> float:
        return member_number(value, key, field, where)

    def optional(key: str) -> float:
        return field_number(value.get(key), f"{field}.{key}", where, null_is_nan=True) if key in value else math.nan

    pose = field_pose(require_field(value, "b_from_a", where, f"{field}."), f"{field}.b_from_a", where)
    if pose is None:
        raise bad_field(where, f"{field}.b_from_a", "expected {'R': 3x3, 't': [x, y, z]}, got null")
    return ArrayPair(
        a=a, b=b, n_shared_views=field_integer(require_field(value, "n_shared_views", where, f"{field}."),
                                               f"{field}.n_shared_views", where),
        b_from_a=pose, baseline_m=num("baseline_m"), baseline_std_m=num("baseline_std_m"),
        rotation_std_deg=num("rotation_std_deg"), rms_px=num("rms_px"),
        epipolar_error_px=ErrorStats(**{k: member_number(e, k, f"{field}.epipolar_error_px", where)
                                        for k in ("mean", "median", "p95", "max")}),
        pose_spread_deg=num("pose_spread_deg"), pose_spread_m=num("pose_spread_m"),
        pose_spread_ratio=num("pose_spread_ratio"),
        # written since the pairs' information floor (older files: unknown)
        corner_offset_px=optional("corner_offset_px"), parallax_px=optional("parallax_px"),
        pose_covariance=None if value.get("covariance") is None else
        field_array(value["covariance"], f"{field}.covariance", where, shape=(6, 6)))


def array_from_dict(data: Any, *, where: str) -> ArrayCalibration:
    """An array calibration from an array file's content, every field checked.

    Raises
    ------
    FileFormatError
        Naming the field that is missing or wrong.
    """
    data = fields_object(data, where, "array")
    check_format(data, where, required=True, kind=ARRAY_KIND, major=ARRAY_MAJOR)
    cams = field_object(require_field(data, "cameras", where), "cameras", where, "an object of cameras by name")
    if not 2 <= len(cams) <= MAX_ARRAY_CAMERAS:
        raise bad_field(where, "cameras", f"expected 2 to {MAX_ARRAY_CAMERAS} cameras, got {len(cams)}")
    for name in cams:
        try:
            check_camera_name(name, "camera name")
        except InputError as exc:
            raise bad_field(where, "cameras", str(exc)) from None
    known = set(cams)
    ref = field_string(require_field(data, "reference", where), "reference", where)
    if ref not in known:
        raise bad_field(where, "reference", f"{describe_value(ref)} is not one of the cameras "
                                            f"({describe_value(', '.join(sorted(known)))})")
    try:
        board = parse_board(field_string(require_field(data, "board", where), "board", where))
    except EpipolarError as exc:
        raise bad_field(where, "board", str(exc)) from None
    poses = field_object(require_field(data, "poses", where), "poses", where, "an object of poses by name")
    cameras = []
    for name, value in cams.items():
        value = field_object(value, f"cameras.{name}", where, "a camera as a camera file holds it")
        calib = calibration_from_dict(value, where=f"{where}, camera {name!r}")
        extra = field_object(value.get("array", {}), f"cameras.{name}.array", where, "an object")
        if name == ref:
            pose, cov = Pose.identity(), np.zeros((6, 6))
        else:
            key = pose_name(name, ref)
            p = field_object(require_field(poses, key, where, "poses."), f"poses.{key}", where, "{'R', 't', ...}")
            read = field_pose(p, f"poses.{key}", where)
            if read is None:
                raise bad_field(where, f"poses.{key}", "expected {'R': 3x3, 't': [x, y, z]}, got null")
            pose = read
            cov = field_array(require_field(p, "covariance", where, f"poses.{key}."), f"poses.{key}.covariance",
                              where, shape=(6, 6), null_is_nan=True)
        cameras.append(ArrayCamera(
            name=name, calibration=calib, mono=None,
            mono_rms_px=field_number(extra.get("mono_rms_px"), f"cameras.{name}.array.mono_rms_px", where,
                                     null_is_nan=True),
            cam_from_ref=pose, pose_covariance=cov,
            n_views=field_integer(extra.get("n_views", 0), f"cameras.{name}.array.n_views", where),
            n_shared_views=field_integer(extra.get("n_shared_views", 0), f"cameras.{name}.array.n_shared_views",
                                         where)))
    pairs = [_pair_from_dict(p, f"pairs[{i}]", where, known)
             for i, p in enumerate(field_list(require_field(data, "pairs", where), "pairs", where))]
    frames = []
    for i, f in enumerate(field_list(require_field(data, "frames", where), "frames", where)):
        f = field_object(f, f"frames[{i}]", where, "an object describing one frame")
        files = field_object(require_field(f, "files", where, f"frames[{i}]."), f"frames[{i}].files", where,
                             "an object of image files by camera")
        frames.append(ArrayFrame(
            index=field_integer(require_field(f, "index", where, f"frames[{i}]."), f"frames[{i}].index", where),
            files={str(k): field_string(v, f"frames[{i}].files.{k}", where) for k, v in files.items()},
            ref_from_board=field_pose(f.get("ref_from_board"), f"frames[{i}].ref_from_board", where),
            used_by=tuple(_names(f.get("used_by", []), f"frames[{i}].used_by", where, known))))
    verdict = field_enum(require_field(data, "verdict", where), "verdict", where, Verdict, "verdict")
    reasons = field_list(require_field(data, "reasons", where), "reasons", where)
    return ArrayCalibration(
        cameras=tuple(cameras), reference=ref, board=board, frames=tuple(frames), pairs=tuple(pairs),
        rms_px=field_number(require_field(data, "rms_px", where), "rms_px", where, null_is_nan=True),
        verdict=verdict, reasons=tuple(reason_from_dict(r, f"reasons[{i}]", where) for i, r in enumerate(reasons)),
        std_method=field_string(data.get("std_method", "formal"), "std_method", where),
        solver=field_string(data.get("solver", "least-squares"), "solver", where),
        view_fit_ratio=field_number(data.get("view_fit_ratio"), "view_fit_ratio", where, null_is_nan=True))


def load_array(path: PathLike) -> ArrayCalibration:
    """Read an array file.

    Raises
    ------
    InputError
        If the file does not exist.
    FileFormatError
        If it is not an array file, or naming the field that is missing or wrong.
    """
    where = f"array file {str(path)!r}"
    text = read_text_file(path, "array file")
    if not text.strip():
        raise FileFormatError(f"{where}: the file is empty")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise FileFormatError(f"{where}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from None
    except RecursionError:
        raise FileFormatError(f"{where}: nested too deeply to be an array file") from None
    return array_from_dict(data, where=where)


def open_array(path: PathLike) -> ArraySetup:
    """An array file as an :class:`~epipolar.calibration.setups.ArraySetup`: each camera with its
    record, and the rig of any two (:meth:`~epipolar.calibration.setups.ArraySetup.rig`). Raises as
    :func:`load_array` does."""
    return ArraySetup(calibration=load_array(path), source=str(path))
