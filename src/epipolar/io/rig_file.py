"""The stereo rig file (``epipolar.rig/1``): both cameras, ``right_from_left``, the rectification and
the calibration record, written and read back with every field checked.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from epipolar.calibration.correction import CorrectionRecord, VerticalError
from epipolar.calibration.setups import RigLike, StereoSetup, stereo_setup
from epipolar.calibration.stereo_types import (
    DepthUncertainty,
    ErrorStats,
    PairResult,
    RigPoseUncertainty,
    StereoCalibration,
)
from epipolar.calibration.types import MonoCalibration
from epipolar.calibration.uncertainty_types import UncertaintyMap
from epipolar.core.camera import CameraModel, ImageSize
from epipolar.core.checks import describe_value
from epipolar.core.errors import FileFormatError, InputError
from epipolar.core.files import PathLike, atomic_write_text
from epipolar.core.geometry import is_rotation
from epipolar.core.quality import Verdict
from epipolar.core.version import __version__
from epipolar.io.camera_file import (
    calibration_from_dict,
    camera_from_dict,
    camera_to_dict,
    field_pose,
    has_calibration_record,
    reason_from_dict,
)
from epipolar.io.fields import (
    MAX_IMAGE_SIDE_PX,
    RIG_KIND,
    RIG_MAJOR,
    bad_field,
    check_format,
    check_image_size,
    dumps,
    field_array,
    field_bool,
    field_enum,
    field_integer,
    field_list,
    field_matrix_or_null,
    field_number,
    field_object,
    field_string,
    fields_object,
    jsonable,
    member_number,
    now_utc,
    read_json_object,
    require_field,
)
from epipolar.io.uncertainty_fields import MAP_FIELD, map_from_dict, map_to_dict
from epipolar.stereo.rectification import (
    Rectification,
    RectifyMethod,
    rectify_calibrated,
)
from epipolar.stereo.rig import StereoRig

__all__ = [
    "check_rectification_fields", "correction_from_dict", "export_parts", "has_stereo_record", "load_rig",
    "load_rig_corrections", "load_rig_file", "load_stereo_calibration", "open_rig", "rectification_from_dict",
    "rectified_baseline_axis", "RIG_FORMAT", "rig_corrections_from_dict", "rig_from_dict",
    "rig_pose_uncertainty_from_dict", "rig_rectification", "rig_to_dict", "same_camera", "save_rig", "split_rig",
    "stereo_calibration_from_dict",
]


RIG_FORMAT = "epipolar.rig/1"

# The stereo rig file (epipolar.rig/1)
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


def split_rig(obj: RigLike, what: str = "rig") -> tuple[StereoRig, StereoCalibration | None]:
    """The rig and its calibration record (None for a bare StereoRig); ``what`` names the argument."""
    setup = stereo_setup(obj, what=what)
    return setup.rig, setup.calibration


def rig_rectification(obj: RigLike, rectification: Rectification | None,
                      what: str = "rig") -> tuple[StereoRig, StereoCalibration | None, Rectification | None]:
    """The rig, its calibration record and the rectification to write (given or carried)."""
    setup = stereo_setup(obj, what=what)
    rig, calibration = setup.rig, setup.calibration
    if rectification is None and calibration is None:
        rectification = setup.stored_rectification
    if rectification is not None:
        if not isinstance(rectification, Rectification):
            raise InputError(f"rectification: expected a Rectification, got {type(rectification).__name__}")
        if calibration is not None and rectification is not calibration.rectification:
            raise InputError("rectification: a StereoCalibration carries its own rectification; to write another "
                             "one, replace it: dataclasses.replace(calibration, rectification=...)")
    return rig, calibration, rectification if rectification is not None else (
        calibration.rectification if calibration is not None else None)


def same_camera(a: CameraModel, b: CameraModel) -> bool:
    return (a.image_size == b.image_size and a.model is b.model and np.array_equal(a.K, b.K)
            and np.array_equal(a.dist, b.dist))


def _embedded_camera(camera: CameraModel | MonoCalibration) -> dict[str, Any]:
    """camera_to_dict without the file-level ``software`` and ``created`` (the rig file has them)."""
    data = camera_to_dict(camera)
    del data["software"], data["created"]
    return data


def _rectification_to_dict(rect: Rectification) -> dict[str, Any]:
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
        "given": bool(rect.given),
        "disparity_range_px": None if rect.disparity_range_px is None else list(rect.disparity_range_px),
    }


def _pair_to_dict(pair: PairResult) -> dict[str, Any]:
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


def _depth_to_dict(row: DepthUncertainty) -> dict[str, Any]:
    return {"range_m": row.range_m, "sigma_m": row.sigma_m, "sigma_disparity_m": row.sigma_disparity_m,
            "sigma_calibration_m": row.sigma_calibration_m, "disparity_px": row.disparity_px,
            "sigma_projection_m": row.sigma_projection_m}


def rig_to_dict(obj: RigLike, *, rectification: Rectification | None = None,
                corrections: tuple[CorrectionRecord, ...] | list[CorrectionRecord] = (),
                pose_uncertainty: RigPoseUncertainty | None = None) -> dict[str, Any]:
    """The rig file's content as plain JSON values.

    Parameters
    ----------
    obj : StereoRig or StereoCalibration
        A calibration also writes its record (errors, pairs, depth uncertainty, verdict) and
        each camera's mono calibration record when it has one.
    rectification : Rectification, optional
        For a StereoRig: the rectification to keep with it (an imported rectified data set
        needs it). A StereoCalibration carries its own.
    corrections : sequence of CorrectionRecord
        The corrections made to the rig since it was calibrated or imported, oldest first
        (``epipolar check --fix``, run mode's ``--auto-correct``).
    pose_uncertainty : RigPoseUncertainty, optional
        For a rig from another solve (``epipolar extract-rig``): the standard deviations of its
        pose, written as ``pose_uncertainty`` (``open_rig(path).pose_uncertainty`` reads it);
        default: the setup's own.

    Returns
    -------
    dict
        Ready for ``json.dumps``: ``format``, ``software``, ``created``, ``left``, ``right``
        (as camera files hold them), ``right_from_left``, ``baseline_m``, ``E``, ``F``,
        ``rectification`` (when there is one), ``corrections`` (when there are some) and the
        calibration record. When the stereo
        solve refined a camera's intrinsics, ``left``/``right`` hold the refined camera and
        the mono calibration that started the solve goes to ``left_mono_calibration`` /
        ``right_mono_calibration``.

    Raises
    ------
    InputError
        If ``obj`` is not a rig or a calibration, or ``rectification`` is not a
        Rectification or is given with a StereoCalibration.
    """
    rig, calibration, rect = rig_rectification(obj, rectification)
    data: dict[str, Any] = {"format": RIG_FORMAT, "software": {"name": "epipolar", "version": __version__},
                  "created": now_utc()}
    monos = {}
    for side, camera in (("left", rig.left), ("right", rig.right)):
        mono = getattr(calibration, f"{side}_calibration") if calibration is not None else None
        if mono is not None and same_camera(mono.camera, camera):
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
    records = list(corrections)
    for i, record in enumerate(records):
        if not isinstance(record, CorrectionRecord):
            raise InputError(f"corrections[{i}]: expected a CorrectionRecord, got {type(record).__name__}")
    if records:
        data["corrections"] = [record.to_dict() for record in records]
    if pose_uncertainty is None and isinstance(obj, StereoSetup) and calibration is None:
        pose_uncertainty = obj.pose_uncertainty
    if pose_uncertainty is not None:
        if not isinstance(pose_uncertainty, RigPoseUncertainty):
            raise InputError(f"pose_uncertainty: expected a RigPoseUncertainty, got {type(pose_uncertainty).__name__}")
        data["pose_uncertainty"] = pose_uncertainty.to_dict()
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
        for side in ("left", "right"):  # each camera's projection uncertainty map, as camera files hold it
            umap = getattr(c, f"{side}_uncertainty")
            if umap is not None:
                data[side][MAP_FIELD] = map_to_dict(umap)
    return jsonable(data)


def save_rig(path: PathLike, obj: RigLike, *,
             rectification: Rectification | None = None,
             corrections: tuple[CorrectionRecord, ...] | list[CorrectionRecord] = (),
             pose_uncertainty: RigPoseUncertainty | None = None) -> Path:
    """Write a rig file (atomically; parent folders are created).

    Parameters
    ----------
    path : str or os.PathLike
        Usually ``rig.json``.
    obj : StereoRig or StereoCalibration
    rectification : Rectification, optional
        As in :func:`rig_to_dict`.
    corrections : sequence of CorrectionRecord
        As in :func:`rig_to_dict`.
    pose_uncertainty : RigPoseUncertainty, optional
        As in :func:`rig_to_dict`.

    Returns
    -------
    Path

    Raises
    ------
    InputError
        As :func:`rig_to_dict`, or if the file cannot be written.
    """
    return atomic_write_text(path, dumps(rig_to_dict(obj, rectification=rectification, corrections=corrections,
                                                     pose_uncertainty=pose_uncertainty)) + "\n")


def has_stereo_record(data: Any) -> bool:
    """Whether a rig file's content holds a stereo calibration record (not only the rig)."""
    return isinstance(data, dict) and any(key in data for key in _STEREO_RECORD_FIELDS)


def rectified_baseline_axis(P2: np.ndarray) -> int:
    """0 when P2 carries the baseline in x (horizontal rig), 1 when in y (vertical)."""
    return 1 if abs(P2[1, 3]) > abs(P2[0, 3]) else 0


def check_rectification_fields(P2: np.ndarray, Q: np.ndarray, where: str, field: str, *,
                         baseline_m: float | None, baseline_field: str) -> None:
    """P2 and Q describe the same baseline (and ``baseline_m``'s when given), naming the field."""
    k = rectified_baseline_axis(P2)
    f, p23, q32 = float(P2[k, k]), float(P2[k, 3]), float(Q[3, 2])  # Python floats: a hostile 1e308 gives inf, no warning
    if not (math.isfinite(f) and f > 0):
        raise bad_field(where, f"{field}P2", f"has a focal length of {f:g} px (P2[{k}, {k}]); expected a positive one")
    b_p2 = abs(p23 / f)
    if not math.isfinite(b_p2) or b_p2 == 0:
        raise bad_field(where, f"{field}P2", f"has no baseline: P2[0, 3] and P2[1, 3] are both 0 ({P2.tolist()}); "
                   "expected -f·baseline in one of them")
    if not math.isclose(-q32 * p23 / f, 1.0, rel_tol=_BASELINE_RTOL):
        b_q = abs(1.0 / q32) if q32 != 0 else math.inf
        raise bad_field(where, f"{field}Q", f"gives a baseline of {b_q:.6g} (1/Q[3, 2]) but P2 gives {b_p2:.6g} "
                   f"(-P2[{k}, 3]/P2[{k}, {k}]); they belong to different rigs or units")
    if baseline_m is not None and not math.isclose(b_p2, baseline_m, rel_tol=_BASELINE_RTOL):
        raise bad_field(where, f"{field}P2", f"gives a baseline of {b_p2:.6g} m but {baseline_field} is "
                   f"{baseline_m:.6g} m; the rectification belongs to another rig, or the units differ")


def rectification_from_dict(value: Any, where: str, *, rig: StereoRig | None,
                             field: str = "rectification") -> Rectification | None:
    if value is None:
        return None
    value = field_object(value, field, where, "an object with method, image_size, R1, R2, P1, P2, Q, ...")
    f = f"{field}."
    method = field_enum(require_field(value, "method", where, f), f"{f}method", where, RectifyMethod, "method")
    size = require_field(value, "image_size", where, f)
    if not isinstance(size, list) or len(size) != 2:
        raise bad_field(where, f"{f}image_size", f"expected [width, height] in pixels, got {describe_value(size)}")
    size = ImageSize(*(field_integer(v, f"{f}image_size", where, minimum=1) for v in size))
    check_image_size(size.width, size.height, f"{f}image_size", where)
    uncalibrated = method is RectifyMethod.HARTLEY  # its Q is all NaN (no scale), written as nulls
    mats = {}
    for key, shape in (("R1", (3, 3)), ("R2", (3, 3)), ("P1", (3, 4)), ("P2", (3, 4)), ("Q", (4, 4))):
        mats[key] = field_array(require_field(value, key, where, f), f"{f}{key}", where, shape=shape,
                           null_is_nan=uncalibrated and key == "Q")
    rois = []
    for key in ("roi_left", "roi_right"):
        roi = value.get(key, [0, 0, 0, 0])
        if not isinstance(roi, list) or len(roi) != 4:
            raise bad_field(where, f"{f}{key}", f"expected [x, y, width, height] in pixels, got {describe_value(roi)}")
        x0, y0, rw, rh = (field_integer(v, f"{f}{key}", where) for v in roi)
        rois.append((x0, y0, rw, rh))
    if not uncalibrated:
        for key in ("R1", "R2"):
            R = mats[key]
            if not is_rotation(R):
                raise bad_field(where, f"{f}{key}", "not a rotation matrix (R @ R.T != I or det(R) < 0)")
        check_rectification_fields(mats["P2"], mats["Q"], where, f, baseline_m=None if rig is None else rig.baseline_m,
                             baseline_field="|right_from_left.t|")
    return Rectification(
        method=method, image_size=size, **mats,
        alpha=field_number(value.get("alpha"), f"{f}alpha", where, null_is_nan=True),
        vertical=field_bool(value.get("vertical", False), f"{f}vertical", where),
        roi_left=rois[0], roi_right=rois[1],
        H1=field_matrix_or_null(value.get("H1"), f"{f}H1", where, (3, 3)),
        H2=field_matrix_or_null(value.get("H2"), f"{f}H2", where, (3, 3)),
        F=field_matrix_or_null(value.get("F"), f"{f}F", where, (3, 3)),
        n_matches=field_integer(value.get("n_matches", 0), f"{f}n_matches", where),
        n_inliers=field_integer(value.get("n_inliers", 0), f"{f}n_inliers", where),
        offset_median_px=field_number(value.get("offset_median_px"), f"{f}offset_median_px", where, null_is_nan=True),
        raw_pixels=field_bool(value.get("raw_pixels", False), f"{f}raw_pixels", where),
        # added after the first files: optional
        given=field_bool(value.get("given", False), f"{f}given", where),
        disparity_range_px=_disparity_range(value.get("disparity_range_px"), f"{f}disparity_range_px", where),
    )


def _disparity_range(value: Any, field: str, where: str) -> tuple[float, float] | None:
    """A data set's ``[lowest, highest]`` disparity, pixels, or None."""
    if value is None:
        return None
    lo, hi = field_array(value, field, where, shape=(2,), max_abs=MAX_IMAGE_SIDE_PX)
    if not lo < hi:
        raise bad_field(where, field, f"needs lowest < highest disparity, got {lo:g} .. {hi:g} px")
    return float(lo), float(hi)


def _matches(stored: ArrayLike, computed: np.ndarray) -> bool:
    """Whether a stored E or F is the one ``computed`` from right_from_left (both scaled to unit norm;
    ``computed`` is not zero, as t is not)."""
    stored = np.asarray(stored, dtype=np.float64)
    scale = float(np.max(np.abs(stored))) if stored.size else 0.0
    if not (math.isfinite(scale) and scale > 0):
        return False
    stored = stored / scale  # before the norm: entries of 1e300 must not overflow its squares
    norm_s = np.linalg.norm(stored)
    return bool(np.allclose(stored / norm_s, computed / np.linalg.norm(computed), rtol=0, atol=1e-6))


def rig_from_dict(data: Any, *, where: str) -> StereoRig:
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
    data = fields_object(data, where, "rig")
    check_format(data, where, required=False, kind=RIG_KIND, major=RIG_MAJOR)
    left = camera_from_dict(require_field(data, "left", where), where=f"{where}, left camera")
    right = camera_from_dict(require_field(data, "right", where), where=f"{where}, right camera")
    pose = field_pose(require_field(data, "right_from_left", where), "right_from_left", where)
    if pose is None:
        raise bad_field(where, "right_from_left", "expected {'R': 3x3, 't': [x, y, z]} in metres, got null")
    if not np.linalg.norm(pose.t) > 0:
        raise bad_field(where, "right_from_left.t", "is zero: the two cameras would sit at the same place")
    rig = StereoRig(left, right, pose)
    if data.get("baseline_m") is not None:
        stored = field_number(data["baseline_m"], "baseline_m", where)
        if not math.isclose(stored, rig.baseline_m, rel_tol=1e-9):
            raise bad_field(where, "baseline_m", f"is {describe_value(stored)} but |right_from_left.t| is {rig.baseline_m!r}; "
                       "the file was edited: fix right_from_left.t (metres), or delete baseline_m, E and F")
    for key, computed in (("E", rig.E), ("F", rig.F)):
        if data.get(key) is not None and not _matches(field_array(data[key], key, where, shape=(3, 3)), computed):
            raise bad_field(where, key, f"does not match right_from_left ({key} follows from R, t and the cameras); "
                       "the file was edited: delete E and F, they are recomputed")
    return rig


def _error_stats_from_dict(value: Any, field: str, where: str) -> ErrorStats:
    value = field_object(value, field, where, "{'mean', 'median', 'p95', 'max'}")
    return ErrorStats(**{key: member_number(value, key, field, where) for key in ("mean", "median", "p95", "max")})


def _pair_from_dict(value: Any, field: str, where: str) -> PairResult:
    value = field_object(value, field, where, "an object describing one image pair")

    def optional_number(key: str) -> float | None:
        return field_number(value.get(key), f"{field}.{key}", where, nullable=True)

    return PairResult(
        left_name=field_string(require_field(value, "left", where, f"{field}."), f"{field}.left", where),
        right_name=field_string(require_field(value, "right", where, f"{field}."), f"{field}.right", where),
        used=field_bool(require_field(value, "used", where, f"{field}."), f"{field}.used", where),
        reason=field_string(value.get("reason"), f"{field}.reason", where, nullable=True),
        rms_px=optional_number("rms_px"),
        epipolar_error_px=optional_number("epipolar_error_px"),
        vertical_error_px=optional_number("vertical_error_px"),
        right_from_left=field_pose(value.get("right_from_left"), f"{field}.right_from_left", where),
        n_points=field_integer(value.get("n_points", 0), f"{field}.n_points", where),
    )


def _depth_from_dict(value: Any, field: str, where: str) -> DepthUncertainty:
    value = field_object(value, field, where, "{'range_m', 'sigma_m', 'sigma_disparity_m', 'sigma_calibration_m', "
                    "'disparity_px'}")
    keys = ("range_m", "sigma_m", "sigma_disparity_m", "sigma_calibration_m", "disparity_px")
    later = {k: field_number(value[k], f"{field}.{k}", where, null_is_nan=True)  # optional: newer files
             for k in ("sigma_projection_m",) if k in value}
    return DepthUncertainty(**{k: member_number(value, k, field, where) for k in keys}, **later)


def _mono_from_rig_dict(data: dict[str, Any], side: str, camera: CameraModel, where: str) -> MonoCalibration | None:
    """The mono calibration of one side: in ``left`` itself, or in ``left_mono_calibration``."""
    if has_calibration_record(data[side]):
        return calibration_from_dict(data[side], where=f"{where}, {side} camera")
    key = f"{side}_mono_calibration"
    if data.get(key) is None:
        return None
    mono = calibration_from_dict(data[key], where=f"{where}, {key}")
    if same_camera(mono.camera, camera):
        raise bad_field(where, key, f"holds the same camera as {side!r}; its record belongs in {side!r} itself")
    return mono


def stereo_calibration_from_dict(data: Any, *, where: str) -> StereoCalibration:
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
            "(no rms_px, pairs, ...); it was imported or saved from a StereoRig. Use load_rig or epipolar.open_rig, "
            "or run `epipolar calibrate-stereo` to get the record"
        )
    rect = rectification_from_dict(require_field(data, "rectification", where), where, rig=rig)
    if rect is None:
        raise bad_field(where, "rectification", "a stereo calibration record needs its rectification, got null")
    verdict = field_enum(require_field(data, "verdict", where), "verdict", where, Verdict, "verdict")
    reasons = field_list(require_field(data, "reasons", where), "reasons", where)
    pairs = field_list(require_field(data, "pairs", where), "pairs", where)
    depth = field_list(require_field(data, "depth_uncertainty", where), "depth_uncertainty", where)

    def number(key: str) -> float:
        return field_number(require_field(data, key, where), key, where, null_is_nan=True)

    return StereoCalibration(
        rig=rig,
        left_calibration=_mono_from_rig_dict(data, "left", rig.left, where),
        right_calibration=_mono_from_rig_dict(data, "right", rig.right, where),
        rms_px=number("rms_px"),
        epipolar_error_px=_error_stats_from_dict(require_field(data, "epipolar_error_px", where), "epipolar_error_px",
                                                 where),
        vertical_error_px=_error_stats_from_dict(require_field(data, "vertical_error_px", where), "vertical_error_px",
                                                 where),
        rectification=rect,
        pairs=tuple(_pair_from_dict(p, f"pairs[{i}]", where) for i, p in enumerate(pairs)),
        baseline_std_m=number("baseline_std_m"),
        rotation_std_deg=number("rotation_std_deg"),
        depth_uncertainty=tuple(_depth_from_dict(d, f"depth_uncertainty[{i}]", where) for i, d in enumerate(depth)),
        disparity_sigma_px=number("disparity_sigma_px"),
        verdict=verdict,
        reasons=tuple(reason_from_dict(r, f"reasons[{i}]", where) for i, r in enumerate(reasons)),
        # added after the first files were written: optional, with the dataclass's defaults
        **{key: field_string(data[key], key, where) for key in _STEREO_LATER_STRINGS if key in data},  # type: ignore[arg-type]
        **{key: field_number(data[key], key, where, null_is_nan=True)  # type: ignore[arg-type]
           for key in _STEREO_LATER_NUMBERS if key in data},
        left_uncertainty=_camera_map(data, "left", rig.left, where),
        right_uncertainty=_camera_map(data, "right", rig.right, where),
    )


def _camera_map(data: dict[str, Any], side: str, camera: CameraModel, where: str) -> UncertaintyMap | None:
    """A camera's projection uncertainty map, as the rig file holds it beside the camera (None in older files)."""
    block = data[side].get(MAP_FIELD) if isinstance(data[side], dict) else None
    return None if block is None else map_from_dict(block, camera.image_size, f"{where}, {side} camera")


def _vertical_error_from_dict(value: Any, field: str, where: str) -> VerticalError:
    value = field_object(value, field, where, "{'median_px', 'worst_px', 'focal_px', 'n_matches'}")

    def number(key: str) -> float:
        return member_number(value, key, field, where)

    return VerticalError(median_px=number("median_px"), worst_px=number("worst_px"), focal_px=number("focal_px"),
                         n_matches=field_integer(value.get("n_matches", 0), f"{field}.n_matches", where))


def correction_from_dict(value: Any, field: str, where: str) -> CorrectionRecord:
    """One entry of a rig file's ``corrections``, every field checked."""
    value = field_object(value, field, where, "an object describing one correction of the rig")
    f = f"{field}."

    def number(key: str, *, required: bool = True) -> float:
        raw = require_field(value, key, where, f) if required else value.get(key)
        return field_number(raw, f"{f}{key}", where, null_is_nan=True)

    for key in ("pitch_deg", "roll_deg"):
        if not math.isfinite(number(key)):
            raise bad_field(where, f"{f}{key}", f"expected a number of degrees, got {value[key]!r}")
    offset = value.get("disparity_offset")
    if offset is not None:
        offset = field_object(offset, f"{f}disparity_offset", where, "an object or null")
    return CorrectionRecord(
        pitch_deg=number("pitch_deg"), roll_deg=number("roll_deg"),
        pitch_std_deg=number("pitch_std_deg", required=False), roll_std_deg=number("roll_std_deg", required=False),
        n_matches=field_integer(require_field(value, "n_matches", where, f), f"{f}n_matches", where),
        n_pairs=field_integer(value.get("n_pairs", 0), f"{f}n_pairs", where),
        before=_vertical_error_from_dict(require_field(value, "vertical_error_before", where, f),
                                         f"{f}vertical_error_before", where),
        after=_vertical_error_from_dict(require_field(value, "vertical_error_after", where, f),
                                        f"{f}vertical_error_after", where),
        vertical=field_bool(value.get("vertical", False), f"{f}vertical", where),
        source=field_string(value.get("source", ""), f"{f}source", where),
        created=field_string(value.get("created", ""), f"{f}created", where),
        summary=field_string(value.get("summary", ""), f"{f}summary", where),
        disparity_offset=offset,
    )


def rig_corrections_from_dict(data: Any, *, where: str) -> tuple[CorrectionRecord, ...]:
    """The corrections recorded in a rig file's content, oldest first (none in files without them)."""
    if not isinstance(data, dict) or data.get("corrections") is None:
        return ()
    items = field_list(data["corrections"], "corrections", where)
    return tuple(correction_from_dict(item, f"corrections[{i}]", where) for i, item in enumerate(items))


def _rig_hint(text: str) -> str:
    """What a rig file that is not JSON may be instead."""
    if text.lstrip().startswith("%YAML") or "!!opencv-matrix" in text:
        return "; if it is an OpenCV stereo YAML file, import it with `epipolar import-rig --format opencv`"
    if "cam0=" in text:
        return "; it looks like a Middlebury calib.txt: import it with `epipolar import-rig --format middlebury`"
    if text.lstrip().startswith(("P0:", "P_rect_")):
        return "; it looks like a KITTI calib.txt: import it with `epipolar import-rig --format kitti`"
    return ""


def _read_rig_json(path: PathLike) -> tuple[dict[str, Any], str]:
    data, where = read_json_object(path, "rig file", "rig", _rig_hint)
    check_format(data, where, required=True, kind=RIG_KIND, major=RIG_MAJOR)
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


def load_rig_corrections(path: PathLike) -> tuple[CorrectionRecord, ...]:
    """The corrections a rig file records (``epipolar check --fix``, ``--auto-correct``), oldest first.

    Raises
    ------
    InputError
        If the file does not exist.
    FileFormatError
        If it is not a rig file, or naming the correction field that is wrong.
    """
    data, where = _read_rig_json(path)
    return rig_corrections_from_dict(data, where=where)


def rig_pose_uncertainty_from_dict(data: dict[str, Any], *, where: str) -> RigPoseUncertainty | None:
    """The ``pose_uncertainty`` block of a rig file (``epipolar extract-rig``), None when there is none."""
    value = data.get("pose_uncertainty")
    if value is None:
        return None
    f = "pose_uncertainty"
    block = field_object(value, f, where, "{'baseline_std_m', 'rotation_std_deg', 'covariance', 'source'}")

    def std(key: str) -> float:
        v = member_number(block, key, f, where)
        if v < 0:
            raise bad_field(where, f"{f}.{key}", f"expected a standard deviation (0 or more), got {v!r}")
        return v

    cov = None if block.get("covariance") is None else field_array(block["covariance"], f"{f}.covariance", where,
                                                                     shape=(6, 6))
    source = block.get("source", "")
    if not isinstance(source, str) or len(source) > 500:
        raise bad_field(where, f"{f}.source", "expected a short text")
    return RigPoseUncertainty(baseline_std_m=std("baseline_std_m"), rotation_std_deg=std("rotation_std_deg"),
                              covariance=cov, source=source)


def open_rig(path: PathLike) -> StereoSetup:
    """Whatever a rig file holds, read once, as a :class:`~epipolar.calibration.setups.StereoSetup`: the
    rig, its rectification (the file's, else Bouguet's when first needed), its calibration record
    and its corrections.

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
    corrections = rig_corrections_from_dict(data, where=where)
    if has_stereo_record(data):
        calibration = stereo_calibration_from_dict(data, where=where)
        return StereoSetup(rig=calibration.rig, calibration=calibration, corrections=corrections, source=str(path))
    rig = rig_from_dict(data, where=where)
    return StereoSetup(rig=rig, stored_rectification=rectification_from_dict(data.get("rectification"), where, rig=rig),
                       corrections=corrections, source=str(path),
                       pose_uncertainty=rig_pose_uncertainty_from_dict(data, where=where))


def load_rig_file(path: PathLike) -> tuple[StereoRig, Rectification | None, StereoCalibration | None]:
    """The rig, its rectification (or None) and its calibration record (or None) of a rig file.

    Deprecated: :func:`epipolar.open_rig` gives one value that answers for all three.
    """
    warnings.warn("load_rig_file is deprecated: epipolar.open_rig(path) gives a StereoSetup "
                  "(.rig, .rectification, .calibration)", DeprecationWarning, stacklevel=2)
    setup = open_rig(path)
    return setup.rig, setup.stored_rectification, setup.calibration


# Stereo exports: OpenCV stereo YAML, ROS camera_info pair, Kalibr camchain
def export_parts(obj: RigLike, rectification: Rectification | None,
                 what: str = "rig") -> tuple[StereoRig, StereoCalibration | None, Rectification]:
    """The rig, its record, and the rectification to export (given, carried, else Bouguet with alpha 0)."""
    rig, calibration, rect = rig_rectification(obj, rectification, what)
    if rig.left.image_size != rig.right.image_size:
        raise InputError(f"the rig's cameras have different image sizes (left {rig.left.image_size}, "
                         f"right {rig.right.image_size}); stereo formats take one size for both")
    if rect is None:
        rect = rectify_calibrated(rig)
    return rig, calibration, rect
