"""The camera file (``epipolar.camera/1``): a camera and, from a calibration, its record.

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
      "std_method", "verdict", "reasons", "board", "views",
      ... and the projection uncertainty (optional; see :mod:`epipolar.io.uncertainty_fields`):
      "projection_covariance" (what ``projection_uncertainty`` needs), "uncertainty" (the
      16x12 map with the figures of the use region: median, 95th percentile, the worst with the exact
      corners, the share outside the model's field)
    }

Floats that are NaN or infinite are written as ``null``. Readers accept any ``1.x`` file and
ignore fields they do not know; a new major version means a reader must not guess.

Every reader validates what it reads and names the field that is wrong, so a damaged or
hand-edited file gives "field 'K': has 2 rows, expected 3" rather than a traceback.
Reading errors are :class:`~epipolar.core.errors.FileFormatError`; a missing file is an
:class:`~epipolar.core.errors.InputError`.

:func:`camera_to_dict`, :func:`camera_from_dict` and :func:`calibration_from_dict` are the
building blocks for other files that embed a camera as the camera file does (the stereo rig
file).

The rig file is :mod:`epipolar.io.rig_file`; foreign formats are :mod:`epipolar.io.opencv`,
:mod:`epipolar.io.ros`, :mod:`epipolar.io.kalibr`, :mod:`epipolar.io.middlebury` and :mod:`epipolar.io.kitti`.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from epipolar.calibration.setups import CameraLike, CameraSetup, camera_setup
from epipolar.calibration.types import MonoCalibration, ViewResult
from epipolar.calibration.uncertainty import covariance_of, uncertainty_map
from epipolar.core.camera import CameraModel, ImageCircle, ImageSize, LensModel
from epipolar.core.checks import describe_value
from epipolar.core.errors import CalibrationError, EpipolarError, FileFormatError, InputError
from epipolar.core.files import PathLike, atomic_write_text
from epipolar.core.geometry import Pose
from epipolar.core.quality import Reason, Severity, Verdict
from epipolar.core.version import __version__
from epipolar.io.fields import (
    MAX_INTRINSIC_PX,
    MAX_TRANSLATION_M,
    bad_field,
    check_distortion,
    check_format,
    check_image_size,
    check_intrinsics,
    dumps,
    field_array,
    field_bool,
    field_enum,
    field_integer,
    field_list,
    field_number,
    field_object,
    field_string,
    fields_object,
    jsonable,
    now_utc,
    read_json_object,
    require_field,
)
from epipolar.io.uncertainty_fields import (
    COVARIANCE_FIELD,
    MAP_FIELD,
    covariance_from_dict,
    covariance_to_dict,
    map_from_dict,
    map_to_dict,
)
from epipolar.targets.board import Board, parse_board
from epipolar.targets.points3d import PointTarget

__all__ = [
    "CALIBRATION_FIELDS", "calibration_from_dict", "CAMERA_FORMAT", "camera_from_dict", "camera_to_dict",
    "field_pose", "has_calibration_record", "load_calibration", "load_camera", "load_camera_file", "open_camera_file",
    "reason_from_dict", "save_camera", "split_calibration", "with_recomputed_covariance",
]


CAMERA_FORMAT = "epipolar.camera/1"

#: Fields of the calibration record; a camera file holds all of them or none.
CALIBRATION_FIELDS = (
    "K_std", "dist_std", "rms_px", "holdout_rms_px", "coverage", "tilt_spread_deg", "verdict", "reasons",
    "board", "views",
)


def split_calibration(obj: CameraLike, what: str = "camera") -> tuple[CameraModel, MonoCalibration | None]:
    """The camera and its calibration record (None for a bare CameraModel); ``what`` names the argument."""
    setup = camera_setup(obj, what)
    return setup.camera, setup.calibration


def _points_or_none(a: ArrayLike | None) -> np.ndarray | None:
    return None if a is None else np.asarray(a, dtype=np.float64).reshape(-1, 2)


def _view_to_dict(view: ViewResult) -> dict[str, Any]:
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
        "board_continues": bool(view.board_continues),
    }


def camera_to_dict(obj: CameraLike) -> dict[str, Any]:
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
    camera, calibration = split_calibration(obj)
    data: dict[str, Any] = {
        "format": CAMERA_FORMAT,
        "software": {"name": "epipolar", "version": __version__},
        "created": now_utc(),
        "image_size": [camera.image_size.width, camera.image_size.height],
        "model": camera.model,
        "dist_names": list(camera.model.dist_names),
        "K": camera.K,
        "dist": camera.dist,
    }
    if camera.covariance is not None:
        data[COVARIANCE_FIELD] = covariance_to_dict(camera.covariance, camera.model)
    if camera.image_circle is not None:
        data[CIRCLE_FIELD] = {"centre_px": camera.image_circle.centre_px, "radius_px": camera.image_circle.radius_px}
    if calibration is not None and calibration.uncertainty is not None:
        data[MAP_FIELD] = map_to_dict(calibration.uncertainty)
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
        if isinstance(c.board, PointTarget):  # a 3-D object: its points travel with the file
            data["points3d"] = c.board.to_dict()
    return jsonable(data)


def save_camera(path: PathLike, obj: CameraLike) -> Path:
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
    return atomic_write_text(path, dumps(camera_to_dict(obj)) + "\n")


def camera_from_dict(data: Any, *, where: str) -> CameraModel:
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
    data = fields_object(data, where, "camera")
    check_format(data, where, required=False)

    size = require_field(data, "image_size", where)
    if not isinstance(size, list) or len(size) != 2:
        raise bad_field(where, "image_size", f"expected [width, height] in pixels, got {describe_value(size)}")
    w = field_integer(size[0], "image_size", where, minimum=1)
    h = field_integer(size[1], "image_size", where, minimum=1)
    check_image_size(w, h, "image_size", where)

    model_name = require_field(data, "model", where)
    try:
        model = LensModel.parse(field_string(model_name, "model", where))
    except InputError:
        raise bad_field(where, "model", f"unknown lens model {describe_value(model_name)}; expected one of "
                   + ", ".join(m.value for m in LensModel)) from None

    K = field_array(require_field(data, "K", where), "K", where, shape=(3, 3))
    check_intrinsics(K, "K", where)

    dist = field_array(require_field(data, "dist", where), "dist", where, shape=(None,))
    if dist.size != model.n_dist:
        raise bad_field(where, "dist", f"has {dist.size} coefficients but the {model} model has {model.n_dist} "
                   f"({', '.join(model.dist_names)})")
    check_distortion(dist, model.dist_names, "dist", where)

    if "dist_names" in data and data["dist_names"] != list(model.dist_names):
        raise bad_field(where, "dist_names", f"{describe_value(data['dist_names'])} does not match the {model} model's "
                   f"{list(model.dist_names)!r}")
    cov = covariance_from_dict(data[COVARIANCE_FIELD], model, where) if data.get(COVARIANCE_FIELD) is not None else None
    circle = _circle_from(data[CIRCLE_FIELD], where) if data.get(CIRCLE_FIELD) is not None else None
    return CameraModel(ImageSize(w, h), model, K, dist, covariance=cov, image_circle=circle)


#: The disc a circular fisheye lights (``CameraModel.image_circle``); absent: the whole image.
CIRCLE_FIELD = "image_circle"


def _circle_from(value: Any, where: str) -> ImageCircle:
    block = field_object(value, CIRCLE_FIELD, where, "the lens's image circle")
    centre = field_array(require_field(block, "centre_px", where, f"{CIRCLE_FIELD}."), f"{CIRCLE_FIELD}.centre_px",
                         where, shape=(2,))
    radius = field_number(require_field(block, "radius_px", where, f"{CIRCLE_FIELD}."), f"{CIRCLE_FIELD}.radius_px",
                          where)
    if not (math.isfinite(radius) and radius > 0) or not np.all(np.isfinite(centre)):
        raise bad_field(where, CIRCLE_FIELD, f"expected a finite centre and a positive radius in pixels, got "
                        f"centre {centre.tolist()} and radius {radius!r}")
    return ImageCircle(centre, radius)


def has_calibration_record(data: Any) -> bool:
    """Whether a camera file's content holds a calibration record (not only the model)."""
    return isinstance(data, dict) and any(key in data for key in CALIBRATION_FIELDS)


def field_pose(value: Any, field: str, where: str) -> Pose | None:
    if value is None:
        return None
    if not isinstance(value, dict):
        raise bad_field(where, field, f"expected {{'R': 3x3, 't': [x, y, z]}} or null, got {describe_value(value)}")
    R = field_array(require_field(value, "R", where, f"{field}."), f"{field}.R", where, shape=(3, 3), max_abs=2.0)
    t = field_array(require_field(value, "t", where, f"{field}."), f"{field}.t", where, shape=(3,),
                    max_abs=MAX_TRANSLATION_M)
    try:
        return Pose(R, t)
    except InputError:
        raise bad_field(where, f"{field}.R", "not a rotation matrix (R @ R.T != I or det(R) < 0)") from None


def _view_from_dict(value: Any, field: str, where: str) -> ViewResult:
    if not isinstance(value, dict):
        raise bad_field(where, field, f"expected an object describing one view, got {describe_value(value)}")
    name = field_string(require_field(value, "file", where, f"{field}."), f"{field}.file", where)
    used = require_field(value, "used", where, f"{field}.")
    if not isinstance(used, bool):
        raise bad_field(where, f"{field}.used", f"expected true or false, got {describe_value(used)}")

    def optional_number(key: str) -> float | None:
        return field_number(value.get(key), f"{field}.{key}", where, nullable=True)

    corners = value.get("corners_px")
    corners = None if corners is None else field_array(corners, f"{field}.corners_px", where, shape=(None, 2),
                                                 null_is_nan=True, max_abs=MAX_INTRINSIC_PX)
    residuals = value.get("residuals_px")
    residuals = None if residuals is None else field_array(residuals, f"{field}.residuals_px", where,
                                                     shape=(None, 2), null_is_nan=True, max_abs=MAX_INTRINSIC_PX)
    ids = value.get("ids")
    if ids is not None:
        if not isinstance(ids, list):
            raise bad_field(where, f"{field}.ids", f"expected a list of integers or null, got {describe_value(ids)}")
        ids = np.array([field_integer(i, f"{field}.ids", where) for i in ids], dtype=np.int32)
    inlier = value.get("inlier")
    if inlier is not None:
        if not isinstance(inlier, list) or not all(isinstance(b, bool) for b in inlier):
            raise bad_field(where, f"{field}.inlier", f"expected a list of true/false or null, got {describe_value(inlier)}")
        inlier = np.array(inlier, dtype=bool)
    if corners is not None:
        for key, arr in (("ids", ids), ("residuals_px", residuals), ("inlier", inlier)):
            if arr is not None and len(arr) != len(corners):
                raise bad_field(where, f"{field}.{key}", f"has {len(arr)} entries but corners_px has {len(corners)}")
    return ViewResult(
        name=name,
        used=used,
        reason=field_string(value.get("reason"), f"{field}.reason", where, nullable=True),
        rms_px=optional_number("rms_px"),
        n_corners=field_integer(value.get("n_corners", 0), f"{field}.n_corners", where),
        n_outliers=field_integer(value.get("n_outliers", 0), f"{field}.n_outliers", where),
        cam_from_board=field_pose(value.get("cam_from_board"), f"{field}.cam_from_board", where),
        tilt_deg=optional_number("tilt_deg"),
        detector=field_string(value.get("detector"), f"{field}.detector", where, nullable=True),
        sharpness_px=optional_number("sharpness_px"),
        corners_px=corners,
        ids=ids,
        residuals_px=residuals,
        inlier=inlier,
        # added after the first files: optional
        board_continues=field_bool(value.get("board_continues", False), f"{field}.board_continues", where),
    )


def reason_from_dict(value: Any, field: str, where: str) -> Reason:
    if not isinstance(value, dict):
        raise bad_field(where, field, f"expected {{'code', 'severity', 'message'}}, got {describe_value(value)}")
    code = field_string(require_field(value, "code", where, f"{field}."), f"{field}.code", where)
    severity = field_enum(require_field(value, "severity", where, f"{field}."), f"{field}.severity", where, Severity,
                          "severity")
    message = field_string(require_field(value, "message", where, f"{field}."), f"{field}.message", where)
    return Reason(code, severity, message)


def _board(value: Any, where: str) -> Board:
    spec = field_string(value, "board", where)
    if spec.strip().lower().endswith((".yaml", ".yml", ".json")):
        raise bad_field(where, "board", "expected a board spec such as 'chessboard:9x6:25mm', got a file name "
                        f"{describe_value(spec)}")
    try:
        return parse_board(spec)
    except EpipolarError as exc:
        raise bad_field(where, "board", str(exc)) from None


def _target(data: dict[str, Any], where: str) -> Board | PointTarget:
    spec = require_field(data, "board", where)
    if isinstance(spec, str) and spec.strip().lower().startswith("points3d:"):
        return PointTarget.from_dict(require_field(data, "points3d", where), where=f"{where}: field 'points3d'")
    return _board(spec, where)


def calibration_from_dict(data: Any, *, where: str) -> MonoCalibration:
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
    K_std = field_array(require_field(data, "K_std", where), "K_std", where, shape=(3, 3), null_is_nan=True)
    dist_std = field_array(require_field(data, "dist_std", where), "dist_std", where, shape=(n,), null_is_nan=True)
    verdict = field_enum(require_field(data, "verdict", where), "verdict", where, Verdict, "verdict")
    reasons = field_list(require_field(data, "reasons", where), "reasons", where)
    views = field_list(require_field(data, "views", where), "views", where)
    umap = (replace(map_from_dict(data[MAP_FIELD], camera.image_size, where), image_circle=camera.image_circle)
            if data.get(MAP_FIELD) is not None else None)
    calibration = MonoCalibration(
        camera=camera,
        board=_target(data, where),
        K_std=K_std,
        dist_std=dist_std,
        rms_px=field_number(require_field(data, "rms_px", where), "rms_px", where, null_is_nan=True),
        holdout_rms_px=field_number(require_field(data, "holdout_rms_px", where), "holdout_rms_px", where, nullable=True),
        views=tuple(_view_from_dict(v, f"views[{i}]", where) for i, v in enumerate(views)),
        coverage=field_number(require_field(data, "coverage", where), "coverage", where, null_is_nan=True),
        tilt_spread_deg=field_number(require_field(data, "tilt_spread_deg", where), "tilt_spread_deg", where, null_is_nan=True),
        verdict=verdict,
        reasons=tuple(reason_from_dict(r, f"reasons[{i}]", where) for i, r in enumerate(reasons)),
        std_method=field_string(data.get("std_method", "formal"), "std_method", where),
        uncertainty=umap,
    )
    return with_recomputed_covariance(calibration)


def with_recomputed_covariance(calibration: MonoCalibration) -> MonoCalibration:
    """A calibration read from a file written before cameras carried their projection covariance
    gets it (and its map) back from its record (the views' corners and poses); others are
    returned as they are."""
    if calibration.camera.covariance is not None:
        return calibration
    try:
        cov = covariance_of(calibration)
    except (InputError, CalibrationError):
        return calibration
    camera = replace(calibration.camera, covariance=cov)
    umap = calibration.uncertainty if calibration.uncertainty is not None else uncertainty_map(camera)
    return replace(calibration, camera=camera, uncertainty=umap)


def _camera_hint(text: str) -> str:
    """What a camera file that is not JSON may be instead."""
    if text.lstrip().startswith("%YAML") or "camera_matrix" in text:
        return "; if it is an OpenCV or ROS YAML file, import it with `epipolar import-camera`"
    return ""


def _read_camera_json(path: PathLike) -> tuple[dict[str, Any], str]:
    data, where = read_json_object(path, "camera file", "camera", _camera_hint)
    check_format(data, where, required=True)
    return data, where


def load_camera(path: PathLike) -> CameraModel:
    """Read the camera model from a camera file (with or without a calibration record).

    Only the model's fields are read, and the projection covariance when the file has one
    (or, for a file written before it, its calibration record to recompute it from), so
    that ``projection_uncertainty(load_camera(path), pixels)`` works: a calibration record
    a newer release wrote differently does not stop the camera from loading.

    Raises
    ------
    InputError
        If the file does not exist.
    FileFormatError
        If it is not a camera file, or naming the field that is missing or wrong.
    """
    data, where = _read_camera_json(path)
    camera = camera_from_dict(data, where=where)
    if camera.covariance is None and has_calibration_record(data):
        try:  # a file from before the covariance block: its record has what it takes
            return calibration_from_dict(data, where=where).camera
        except FileFormatError:
            pass
    return camera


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


def open_camera_file(path: PathLike) -> CameraSetup:
    """Whatever a camera file holds, as a :class:`~epipolar.calibration.setups.CameraSetup`: the model,
    and its calibration record when the file has one. Raises as :func:`load_calibration` does, but for
    a file without a record."""
    data, where = _read_camera_json(path)
    if has_calibration_record(data):
        calibration = calibration_from_dict(data, where=where)
        return CameraSetup(camera=calibration.camera, calibration=calibration, source=str(path))
    return CameraSetup(camera=camera_from_dict(data, where=where), source=str(path))


def load_camera_file(path: PathLike) -> CameraModel | MonoCalibration:
    """Whatever a camera file holds: a MonoCalibration if it has a calibration record, else a CameraModel.

    Deprecated: :func:`epipolar.open_camera` gives one value for both.
    """
    warnings.warn("load_camera_file is deprecated: epipolar.open_camera(path) gives a CameraSetup "
                  "(.camera, .calibration)", DeprecationWarning, stacklevel=2)
    return open_camera_file(path).saved
