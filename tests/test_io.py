"""File formats: the camera file (JSON), OpenCV and ROS YAML, atomic writes, and their CLI."""

from __future__ import annotations

import dataclasses
import json
import os
import stat
from datetime import UTC, datetime
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from numpy.testing import assert_allclose, assert_array_equal

import epipolar
from conftest import DELETE, assert_optional_equal, edited, refusal, write_file
from epipolar.calibration.types import MonoCalibration, ViewResult
from epipolar.cli import main
from epipolar.core.camera import CameraModel, ImageSize, LensModel
from epipolar.core.errors import FileFormatError, InputError
from epipolar.core.files import atomic_write_bytes, atomic_write_text
from epipolar.core.geometry import Pose, tilt_angle
from epipolar.core.quality import Reason, Severity, Verdict
from epipolar.io.camera_file import (
    CAMERA_FORMAT,
    calibration_from_dict,
    camera_from_dict,
    camera_to_dict,
    has_calibration_record,
    load_calibration,
    load_camera,
    load_camera_file,
    open_camera_file,
    save_camera,
)
from epipolar.io.opencv import export_opencv_yaml, import_opencv_yaml
from epipolar.io.ros import export_ros_yaml, import_ros_yaml
from epipolar.targets.board import parse_board

# JSON floats are written with repr() and OpenCV's with %.17g; both read back bit for bit,
# so the round trips are checked exactly.
EXACT = {"rtol": 0, "atol": 0}

# A 1920x1080 camera with a ~70° horizontal field of view and moderate barrel distortion.
K_TRUE = [[1402.718, 0.0, 962.351], [0.0, 1401.905, 541.127], [0.0, 0.0, 1.0]]
DIST_TRUE = {
    LensModel.STANDARD: [-0.2816, 0.0901, 0.00031, -0.00047, -0.0132],
    LensModel.RATIONAL: [0.412, -0.113, 0.00031, -0.00047, 0.0071, 0.693, -0.0521, 0.0123],
    LensModel.THIN_PRISM: [0.412, -0.113, 0.00031, -0.00047, 0.0071, 0.693, -0.0521, 0.0123,
                           0.0011, -0.0002, 0.0007, 0.00003],
    LensModel.TILTED: [0.412, -0.113, 0.00031, -0.00047, 0.0071, 0.693, -0.0521, 0.0123,
                       0.0011, -0.0002, 0.0007, 0.00003, 0.0012, -0.0009],
    LensModel.FISHEYE: [0.0312, -0.0107, 0.0021, -0.00043],
}


def make_camera(model: LensModel = LensModel.STANDARD) -> CameraModel:
    return CameraModel(ImageSize(1920, 1080), model, np.array(K_TRUE), np.array(DIST_TRUE[model]))


@pytest.fixture
def calibration(rng) -> MonoCalibration:
    """A calibration as the solver would return it: two used views, one where the board was not found."""
    board = parse_board("chessboard:9x6:25mm")
    camera = make_camera()
    views = []
    for i, (rvec, tvec) in enumerate([([0.21, -0.32, 0.05], [-0.08, -0.05, 0.55]),
                                      ([-0.35, 0.18, -0.10], [-0.10, -0.06, 0.70])]):
        pose = Pose.from_rvec_tvec(rvec, tvec)
        truth = camera.project_from(board.points_board, pose)
        corners = truth + rng.normal(0.0, 0.2, truth.shape)
        inlier = np.ones(len(corners), dtype=bool)
        inlier[[3, 17]] = False
        residuals = corners - truth
        views.append(ViewResult(
            name=f"photos/img_{i:03d}.jpg", used=True, reason=None,
            rms_px=float(np.sqrt(np.mean(np.sum(residuals[inlier] ** 2, axis=1)))),
            n_corners=len(corners), n_outliers=2, cam_from_board=pose,
            tilt_deg=float(np.degrees(tilt_angle(pose))), detector="findChessboardCornersSB",
            sharpness_px=1.7 + 0.3 * i, corners_px=corners, ids=np.arange(len(corners), dtype=np.int32),
            residuals_px=residuals, inlier=inlier,
        ))
    views.append(ViewResult(name="photos/img_002.jpg", used=False, reason="board not found (no chessboard corners)"))
    return MonoCalibration(
        camera=camera, board=board,
        K_std=np.array([[1.91, 0.0, 0.83], [0.0, 1.88, 0.77], [0.0, 0.0, 0.0]]),
        dist_std=np.array([0.0021, 0.0064, 0.00011, 0.00012, 0.0071]),
        rms_px=0.2013, holdout_rms_px=0.2342, views=tuple(views), coverage=0.61, tilt_spread_deg=23.4,
        verdict=Verdict.USABLE,
        reasons=(Reason("few-views", Severity.WARNING, "only 2 views were used; take at least 10"),
                 Reason("coverage", Severity.INFO, "corners reached 61 % of the image")),
        std_method="max(formal, jackknife)",
    )


def assert_camera_equal(a: CameraModel, b: CameraModel) -> None:
    assert a.image_size == b.image_size
    assert a.model is b.model
    assert_allclose(a.K, b.K, **EXACT)
    assert_allclose(a.dist, b.dist, **EXACT)


def assert_calibration_equal(a: MonoCalibration, b: MonoCalibration) -> None:
    assert_camera_equal(a.camera, b.camera)
    assert a.board == b.board
    assert_allclose(a.K_std, b.K_std, **EXACT)
    assert_allclose(a.dist_std, b.dist_std, **EXACT)
    for name in ("rms_px", "holdout_rms_px", "coverage", "tilt_spread_deg"):
        assert_optional_equal(getattr(a, name), getattr(b, name))
    assert (a.verdict, a.reasons, a.std_method) == (b.verdict, b.reasons, b.std_method)
    assert len(a.views) == len(b.views)
    for va, vb in zip(a.views, b.views, strict=True):
        assert (va.name, va.used, va.reason, va.n_corners, va.n_outliers, va.detector) == \
               (vb.name, vb.used, vb.reason, vb.n_corners, vb.n_outliers, vb.detector)
        for name in ("rms_px", "tilt_deg", "sharpness_px"):
            assert_optional_equal(getattr(va, name), getattr(vb, name))
        assert (va.cam_from_board is None) == (vb.cam_from_board is None)
        if va.cam_from_board is not None:
            assert_allclose(va.cam_from_board.R, vb.cam_from_board.R, **EXACT)
            assert_allclose(va.cam_from_board.t, vb.cam_from_board.t, **EXACT)
        for name in ("corners_px", "residuals_px"):
            assert (getattr(va, name) is None) == (getattr(vb, name) is None)
            if getattr(va, name) is not None:
                assert_allclose(getattr(va, name), getattr(vb, name), **EXACT)
        for name in ("ids", "inlier"):
            assert (getattr(va, name) is None) == (getattr(vb, name) is None)
            if getattr(va, name) is not None:
                assert_array_equal(getattr(va, name), getattr(vb, name))


# --- camera file round trips ----------------------------------------------------------------
def test_calibration_round_trip(tmp_path, calibration):
    path = save_camera(tmp_path / "camera.json", calibration)
    assert path == tmp_path / "camera.json"
    back = load_calibration(path)
    assert_calibration_equal(calibration, back)
    assert back.views[0].ids.dtype == np.int32 and back.views[0].inlier.dtype == bool
    assert_camera_equal(load_camera(path), calibration.camera)
    setup = open_camera_file(path)
    assert_calibration_equal(setup.calibration, calibration)
    assert setup.camera is setup.calibration.camera and setup.source == str(path)
    with pytest.warns(DeprecationWarning, match="open_camera"):
        assert isinstance(load_camera_file(path), MonoCalibration)


def test_calibration_round_trip_through_dicts(calibration):
    data = json.loads(json.dumps(camera_to_dict(calibration), allow_nan=False))
    assert has_calibration_record(data)
    assert_calibration_equal(calibration, calibration_from_dict(data, where="test"))


@pytest.mark.parametrize("model", list(LensModel))
def test_camera_only_round_trip(tmp_path, model):
    camera = make_camera(model)
    path = save_camera(tmp_path / "camera.json", camera)
    assert_camera_equal(load_camera(path), camera)
    setup = open_camera_file(path)
    assert setup.calibration is None
    assert_camera_equal(setup.camera, camera)
    with pytest.raises(InputError, match=r"camera\.json: holds a camera model without its calibration record"):
        setup.require_calibration()
    data = json.loads(path.read_text())
    assert not has_calibration_record(data)
    assert data["dist_names"] == list(model.dist_names)


def test_camera_only_file_has_no_calibration_record(tmp_path):
    path = save_camera(tmp_path / "imported.json", make_camera())
    with pytest.raises(FileFormatError, match=r"imported\.json.*only a camera model, no calibration record"):
        load_calibration(path)


def test_camera_file_fields(tmp_path, calibration):
    path = save_camera(tmp_path / "camera.json", calibration)
    data = json.loads(path.read_text())
    assert data["format"] == CAMERA_FORMAT == "epipolar.camera/1"
    assert data["software"] == {"name": "epipolar", "version": epipolar.__version__}
    created = datetime.fromisoformat(data["created"].replace("Z", "+00:00"))
    assert created.utcoffset().total_seconds() == 0
    assert abs((datetime.now(UTC) - created).total_seconds()) < 3600
    assert data["image_size"] == [1920, 1080]
    assert (data["model"], data["dist_names"]) == ("standard", ["k1", "k2", "p1", "p2", "k3"])
    assert data["K"] == K_TRUE and data["dist"] == DIST_TRUE[LensModel.STANDARD]
    assert data["board"] == "chessboard:9x6:25mm"
    assert data["verdict"] == "usable"
    assert data["reasons"][0] == {"code": "few-views", "severity": "warning",
                                  "message": "only 2 views were used; take at least 10"}
    assert set(data["views"][0]) == {"file", "used", "reason", "rms_px", "n_corners", "n_outliers",
                                     "cam_from_board", "tilt_deg", "detector", "sharpness_px", "corners_px",
                                     "ids", "residuals_px", "inlier", "board_continues"}
    assert set(data["views"][0]["cam_from_board"]) == {"R", "t"}
    assert len(data["views"][0]["corners_px"]) == 54 and len(data["views"][0]["corners_px"][0]) == 2
    not_found = data["views"][2]
    assert not_found["used"] is False and not_found["cam_from_board"] is None and not_found["corners_px"] is None


def test_nan_and_inf_are_written_as_null(tmp_path, calibration):
    views = (dataclasses.replace(calibration.views[0], sharpness_px=float("nan"), tilt_deg=float("inf")),
             *calibration.views[1:])
    odd = dataclasses.replace(calibration, rms_px=float("nan"), holdout_rms_px=None, views=views)
    path = save_camera(tmp_path / "camera.json", odd)
    data = json.loads(path.read_text())  # strict JSON: no NaN literal
    assert (data["rms_px"], data["holdout_rms_px"]) == (None, None)
    assert (data["views"][0]["sharpness_px"], data["views"][0]["tilt_deg"]) == (None, None)
    back = load_calibration(path)
    assert np.isnan(back.rms_px)  # a required float reads null as NaN
    assert back.holdout_rms_px is None and back.views[0].sharpness_px is None and back.views[0].tilt_deg is None


def test_save_creates_folders_and_replaces(tmp_path, calibration):
    path = tmp_path / "a" / "b" / "camera.json"
    save_camera(path, calibration)
    save_camera(path, calibration.camera)
    assert not has_calibration_record(json.loads(path.read_text()))
    assert sorted(p.name for p in path.parent.iterdir()) == ["camera.json"]  # no temporary file left


def test_view_names_may_be_paths(calibration):
    views = (dataclasses.replace(calibration.views[0], name=Path("photos") / "img_000.jpg"), *calibration.views[1:])
    data = camera_to_dict(dataclasses.replace(calibration, views=views))
    assert data["views"][0]["file"] == str(Path("photos") / "img_000.jpg")


def test_camera_to_dict_refuses_values_json_cannot_hold(calibration):
    """A field of a type the format does not know is a bug in the caller, not a user error."""
    views = (dataclasses.replace(calibration.views[0], detector=object()), *calibration.views[1:])
    with pytest.raises(TypeError, match="cannot write a value of type .object. to JSON"):
        camera_to_dict(dataclasses.replace(calibration, views=views))


def test_camera_to_dict_refuses_other_types():
    with pytest.raises(InputError, match="camera: expected a CameraModel or a MonoCalibration, got dict"):
        camera_to_dict({"K": K_TRUE})


def test_camera_from_dict_refuses_non_objects():
    with pytest.raises(FileFormatError, match=r"rig file 'r\.json', left camera: expected a JSON object"):
        camera_from_dict([1, 2], where="rig file 'r.json', left camera")


def test_embedded_camera_needs_no_format():
    data = camera_to_dict(make_camera())
    del data["format"]
    assert_camera_equal(camera_from_dict(data, where="embedded"), make_camera())


# --- atomic writes -------------------------------------------------------------------------
def test_atomic_write_text_and_bytes(tmp_path):
    path = atomic_write_text(tmp_path / "new" / "note.txt", "héllo\n")
    assert path.read_bytes() == "héllo\n".encode()
    atomic_write_bytes(path, b"\x00\x01")
    assert path.read_bytes() == b"\x00\x01"
    assert sorted(p.name for p in path.parent.iterdir()) == ["note.txt"]


def test_atomic_write_keeps_old_file_when_replace_fails(tmp_path, monkeypatch):
    path = tmp_path / "camera.json"
    path.write_text("old")

    def refuse(src, dst):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr("epipolar.core.files.os.replace", refuse)
    with pytest.raises(InputError, match=r"cannot write '.*camera\.json': Permission denied"):
        atomic_write_text(path, "new")
    assert path.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["camera.json"]


def test_atomic_write_refuses_a_folder(tmp_path):
    with pytest.raises(InputError, match="it is a folder"):
        atomic_write_text(tmp_path, "x")


def test_atomic_write_reports_uncreatable_folder(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match="cannot create its folder"):
        atomic_write_text(tmp_path / "file" / "camera.json", "x")


@pytest.mark.skipif(os.name != "posix", reason="file modes are POSIX")
def test_atomic_write_keeps_permissions(tmp_path):
    path = tmp_path / "secret.json"
    path.write_text("old")
    path.chmod(0o600)
    atomic_write_text(path, "new")
    assert stat.S_IMODE(path.stat().st_mode) == 0o600


# --- camera file errors: each names the field --------------------------------------------
CAMERA_ERRORS = [
    (("format",), DELETE, r"not an epipolar camera file: no 'format' field \(expected 'epipolar\.camera/1'\)"),
    (("format",), "epipolar.rig/1", r"this is a stereo rig file \(format 'epipolar\.rig/1'\), not a camera file; "
                                    r"expected format 'epipolar\.camera/1'"),
    (("format",), "epipolar.track/1", r"this is an epipolar 'track' file"),
    (("format",), "vendor.calib/3", r"this is some other file \(format 'vendor\.calib/3'\)"),
    (("format",), 7, r"this is some other file \(format 7\)"),
    (("format",), "epipolar.camera/2", r"format 'epipolar\.camera/2' is newer than this epipolar .* upgrade"),
    (("format",), "epipolar.camera/0", r"older than any epipolar release"),
    (("format",), "epipolar.camera", r"field 'format': cannot read the version"),
    (("image_size",), DELETE, r"missing field 'image_size'"),
    (("image_size",), [1920], r"field 'image_size': expected \[width, height\] in pixels, got \[1920\]"),
    (("image_size",), [1920, -1080], r"field 'image_size': must be at least 1, got -1080"),
    (("image_size",), [1920.5, 1080], r"field 'image_size': expected an integer, got 1920\.5"),
    (("image_size",), [float("inf"), 1080], r"field 'image_size': expected an integer, got inf"),
    (("model",), DELETE, r"missing field 'model'"),
    (("model",), "pinhole", r"field 'model': unknown lens model 'pinhole'; expected one of standard, rational"),
    (("model",), 5, r"field 'model': expected a string, got 5"),
    (("model",), "fisheye", r"field 'dist': has 5 coefficients but the fisheye model has 4 \(k1, k2, k3, k4\)"),
    (("K",), DELETE, r"missing field 'K'"),
    (("K",), "eye(3)", r"field 'K': expected a 3x3 array, got 'eye\(3\)'"),
    (("K",), [[1.0, 0, 0], [0, 1.0, 0]], r"field 'K': has 2 rows, expected 3 \(a 3x3 array\)"),
    (("K", 1), [0, 1401.9], r"field 'K': entry \[1\] has 2 entries, expected 3"),
    (("K", 1), 1401.9, r"field 'K': entry \[1\] is 1401\.9, expected a list"),
    (("K", 0, 2), "962.35", r"field 'K': entry \[0\]\[2\] is '962\.35', not a number"),
    (("K", 0, 2), True, r"field 'K': entry \[0\]\[2\] is True, not a number"),
    (("K", 0, 0), None, r"field 'K': entry \[0\]\[0\] is null \(NaN or infinite when written\)"),
    (("K", 0, 0), -1402.718, r"field 'K': the focal length fx must be positive, got -1402\.72"),
    (("K", 1, 1), 0, r"field 'K': the focal length fy must be positive, got 0"),
    (("K", 2), [0, 0, 2], r"field 'K': not an intrinsic matrix \[\[fx, skew, cx\], \[0, fy, cy\], \[0, 0, 1\]\]"),
    (("dist",), DELETE, r"missing field 'dist'"),
    (("dist",), [-0.28, 0.09, 0.0, 0.0], r"field 'dist': has 4 coefficients but the standard model has 5 "
                                         r"\(k1, k2, p1, p2, k3\)"),
    (("dist", 1), "x", r"field 'dist': entry \[1\] is 'x', not a number"),
    (("dist", 1), float("nan"), r"field 'dist': entry \[1\] is nan, not a finite number"),  # a NaN literal
    (("dist",), {"k1": 0.1}, r"field 'dist': expected a list of N numbers"),
    (("dist_names",), ["k1", "k2", "k3", "k4", "k5"], r"field 'dist_names': .* does not match the standard model"),
]


@pytest.mark.parametrize(("keys", "value", "match"), CAMERA_ERRORS)
def test_load_camera_names_what_is_wrong(tmp_path, keys, value, match):
    path = tmp_path / "broken.json"
    text = json.dumps(edited(camera_to_dict(make_camera()), keys, value))
    assert f"camera file {str(path)!r}" in refusal(load_camera, path, text, match)


CALIBRATION_ERRORS = [
    (("rms_px",), DELETE, r"missing field 'rms_px'"),
    (("holdout_rms_px",), DELETE, r"missing field 'holdout_rms_px'"),
    (("rms_px",), "small", r"field 'rms_px': expected a number, got 'small'"),
    (("coverage",), [0.6], r"field 'coverage': expected a number"),
    (("K_std",), [[0.0] * 3] * 2, r"field 'K_std': has 2 rows, expected 3"),
    (("dist_std",), [0.1] * 4, r"field 'dist_std': has 4 entries, expected 5"),
    (("verdict",), "great", r"field 'verdict': unknown verdict 'great'; expected one of good, usable, poor"),
    (("std_method",), 1, r"field 'std_method': expected a string"),
    (("reasons",), {}, r"field 'reasons': expected a list"),
    (("reasons", 0), "few views", r"field 'reasons\[0\]': expected"),
    (("reasons", 0, "severity"), "fatal", r"field 'reasons\[0\]\.severity': unknown severity 'fatal'"),
    (("reasons", 0, "code"), DELETE, r"missing field 'reasons\[0\]\.code'"),
    (("board",), DELETE, r"missing field 'board'"),
    (("board",), "chessboard:9x6", r"field 'board': board 'chessboard:9x6': expected chessboard:COLSxROWS:SQUARE"),
    (("board",), "board.yaml", r"field 'board': expected a board spec .* got a file name 'board\.yaml'"),
    (("views",), DELETE, r"missing field 'views'"),
    (("views",), "all", r"field 'views': expected a list"),
    (("views", 0), 3, r"field 'views\[0\]': expected an object describing one view"),
    (("views", 0, "file"), DELETE, r"missing field 'views\[0\]\.file'"),
    (("views", 0, "used"), "yes", r"field 'views\[0\]\.used': expected true or false, got 'yes'"),
    (("views", 0, "reason"), 5, r"field 'views\[0\]\.reason': expected a string"),
    (("views", 0, "rms_px"), "0.2", r"field 'views\[0\]\.rms_px': expected a number"),
    (("views", 0, "n_corners"), -1, r"field 'views\[0\]\.n_corners': must be at least 0"),
    (("views", 1, "corners_px", 5), [1.0], r"field 'views\[1\]\.corners_px': entry \[5\] has 1 entries, expected 2"),
    (("views", 0, "residuals_px"), [[0.1, 0.2]], r"field 'views\[0\]\.residuals_px': has 1 entries but corners_px "
                                                 r"has 54"),
    (("views", 0, "ids"), [0, 1], r"field 'views\[0\]\.ids': has 2 entries but corners_px has 54"),
    (("views", 0, "ids"), 54, r"field 'views\[0\]\.ids': expected a list of integers"),
    (("views", 0, "ids", 0), 0.5, r"field 'views\[0\]\.ids': expected an integer, got 0\.5"),
    (("views", 0, "inlier", 0), 1, r"field 'views\[0\]\.inlier': expected a list of true/false"),
    (("views", 0, "cam_from_board"), "identity", r"field 'views\[0\]\.cam_from_board': expected"),
    (("views", 0, "cam_from_board", "t"), DELETE, r"missing field 'views\[0\]\.cam_from_board\.t'"),
    (("views", 0, "cam_from_board", "t"), [0.0, 0.0], r"field 'views\[0\]\.cam_from_board\.t': has 2 entries"),
    (("views", 0, "cam_from_board", "R"), [[2.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]],
     r"field 'views\[0\]\.cam_from_board\.R': not a rotation matrix"),
]


@pytest.mark.parametrize(("keys", "value", "match"), CALIBRATION_ERRORS)
def test_load_calibration_names_what_is_wrong(tmp_path, calibration, keys, value, match):
    path = tmp_path / "broken.json"
    text = json.dumps(edited(camera_to_dict(calibration), keys, value))
    assert f"camera file {str(path)!r}" in refusal(load_calibration, path, text, match)


def test_load_camera_ignores_the_calibration_record(tmp_path, calibration):
    """A record this release cannot read does not stop the camera model from loading."""
    path = tmp_path / "camera.json"
    path.write_text(json.dumps(edited(camera_to_dict(calibration), ("views",), "written differently")))
    assert_camera_equal(load_camera(path), calibration.camera)


@pytest.mark.parametrize(("text", "match"), [
    ('{\n  "format": "epipolar.camera/1",\n  "K": [1, 2\n}\n', r"not valid JSON \(line 4, column 1"),
    ("", r"the file is empty"),
    ("   \n", r"the file is empty"),
    ("%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n", r"not valid JSON .* import it with `epipolar import-camera`"),
    ("[1, 2, 3]", r"expected a JSON object with the camera's fields, got a list"),
    ('{"camera_matrix": [1, 0, 0], "image_width": 640}', r"no 'format' field .* looks like an OpenCV or ROS "
                                                         r"calibration: import it with `epipolar import-camera`"),
])
def test_load_camera_refuses_files_that_are_not_camera_files(tmp_path, text, match):
    assert "camera.json" in refusal(load_camera, tmp_path / "camera.json", text, match)


def test_load_camera_refuses_binary_files(tmp_path):
    path = tmp_path / "camera.json"
    path.write_bytes(b"\xff\xfe\x00\x81binary")
    with pytest.raises(FileFormatError, match=r"camera\.json.*not a text file"):
        load_camera(path)


def test_unreadable_camera_file_is_an_input_error(tmp_path, monkeypatch):
    path = save_camera(tmp_path / "camera.json", make_camera())

    def refuse(self, *args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(Path, "open", refuse)
    with pytest.raises(InputError, match=r"camera file '.*camera\.json': cannot read it \(Permission denied\)"):
        load_camera(path)


def test_missing_camera_file_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match=r"camera file '.*nowhere\.json': no such file"):
        load_camera(tmp_path / "nowhere.json")


def test_camera_file_that_is_a_folder_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match=r"is a folder, not a file"):
        load_calibration(tmp_path)


# --- OpenCV FileStorage YAML --------------------------------------------------------------
def test_opencv_export_reads_in_opencv(tmp_path, calibration):
    path = export_opencv_yaml(tmp_path / "out" / "camera.yaml", calibration)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    assert fs.isOpened()
    assert_allclose(fs.getNode("camera_matrix").mat(), calibration.camera.K, **EXACT)
    D = fs.getNode("distortion_coefficients").mat()
    assert D.shape == (5, 1)
    assert_allclose(D.ravel(), calibration.camera.dist, **EXACT)
    assert (int(fs.getNode("image_width").real()), int(fs.getNode("image_height").real())) == (1920, 1080)
    assert fs.getNode("distortion_model").string() == "standard"
    assert_allclose(fs.getNode("avg_reprojection_error").real(), calibration.rms_px, **EXACT)
    fs.release()
    assert path.read_text().startswith("%YAML:1.0")  # the header every OpenCV version reads


def test_opencv_export_of_a_fisheye(tmp_path):
    path = export_opencv_yaml(tmp_path / "fisheye.yaml", make_camera(LensModel.FISHEYE))
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    D = fs.getNode("distortion_coefficients").mat()
    assert D.shape == (4, 1)
    assert_allclose(D.ravel(), DIST_TRUE[LensModel.FISHEYE], **EXACT)
    assert fs.getNode("fisheye_model").real() == 1
    assert fs.getNode("avg_reprojection_error").empty()  # a camera alone has no RMS
    fs.release()


@pytest.mark.parametrize("model", list(LensModel))
def test_opencv_round_trip(tmp_path, model):
    camera = make_camera(model)
    back = import_opencv_yaml(export_opencv_yaml(tmp_path / "camera.yaml", camera))
    assert_camera_equal(back, camera)


def cv_matrix(rows: int, cols: int, values) -> str:
    return f"!!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: [ {', '.join(map(str, values))} ]\n"


K_FLAT = [v for row in K_TRUE for v in row]


@pytest.mark.parametrize(("body", "image_size", "model"), [
    # OpenCV's tutorial camera_calibration.cpp (camelCase, image size as a sequence)
    (f"imageSize: [ 1920, 1080 ]\ncameraMatrix: {cv_matrix(3, 3, K_FLAT)}"
     f"distCoeffs: {cv_matrix(1, 5, DIST_TRUE[LensModel.STANDARD])}", None, LensModel.STANDARD),
    # a fisheye file with K / D and the tutorial's fisheye_model flag, no image size
    (f"fisheye_model: 1\nK: {cv_matrix(3, 3, K_FLAT)}D: {cv_matrix(4, 1, DIST_TRUE[LensModel.FISHEYE])}",
     ImageSize(1920, 1080), LensModel.FISHEYE),
    # a stereo file's left camera (M1 / D1), rational model by its 8 coefficients
    (f"image_size: [ 1920, 1080 ]\nM1: {cv_matrix(3, 3, K_FLAT)}D1: {cv_matrix(1, 8, DIST_TRUE[LensModel.RATIONAL])}",
     None, LensModel.RATIONAL),
    # distortion_model names the model; the size agrees with the one given
    ("image_width: 1920\nimage_height: 1080\ndistortion_model: equidistant\n"
     f"camera_matrix: {cv_matrix(3, 3, K_FLAT)}dist_coeffs: {cv_matrix(4, 1, DIST_TRUE[LensModel.FISHEYE])}",
     ImageSize(1920, 1080), LensModel.FISHEYE),
    # K as plain nested lists, 14 coefficients as a plain list
    (f"image_width: 1920\nimage_height: 1080\nK: [ {K_TRUE[0]}, {K_TRUE[1]}, {K_TRUE[2]} ]\n"
     f"D: {DIST_TRUE[LensModel.TILTED]}\n", None, LensModel.TILTED),
])
def test_opencv_import_accepts_common_key_names(tmp_path, body, image_size, model):
    path = write_file(tmp_path, "calib.yml", "%YAML:1.0\n---\n" + body)
    camera = import_opencv_yaml(path, image_size=image_size)
    assert_camera_equal(camera, make_camera(model))


def test_opencv_import_four_coefficients_as_pinhole(tmp_path):
    path = write_file(tmp_path, "calib.yml", f"%YAML:1.0\n---\nimage_width: 1920\nimage_height: 1080\n"
                 f"camera_matrix: {cv_matrix(3, 3, K_FLAT)}"
                 f"distortion_coefficients: {cv_matrix(1, 4, [0.1, 0.2, 0.3, 0.4])}")
    camera = import_opencv_yaml(path, model=LensModel.STANDARD)
    assert camera.model is LensModel.STANDARD
    assert_allclose(camera.dist, [0.1, 0.2, 0.3, 0.4, 0.0], **EXACT)  # k3 = 0, as OpenCV reads 4 coefficients


GOOD_SIZE = "image_width: 1920\nimage_height: 1080\n"
GOOD_K = f"camera_matrix: {cv_matrix(3, 3, K_FLAT)}"
GOOD_D = f"distortion_coefficients: {cv_matrix(5, 1, DIST_TRUE[LensModel.STANDARD])}"


@pytest.mark.parametrize(("text", "kwargs", "error", "match"), [
    (f"%YAML:1.0\n---\n{GOOD_K}{GOOD_D}", {}, InputError,
     r"the file gives no image size .* pass it with --image-size WxH"),
    (f"%YAML:1.0\n---\n{GOOD_SIZE}{GOOD_K}{GOOD_D}", {"image_size": ImageSize(640, 480)}, InputError,
     r"the file says the image size is 1920x1080 but 640x480 was given"),
    (f"%YAML:1.0\n---\n{GOOD_SIZE}{GOOD_K}D: {cv_matrix(4, 1, [0.1, 0.2, 0.3, 0.4])}", {}, InputError,
     r"4 distortion coefficients are either a fisheye .* --model fisheye or --model standard"),
    (f"%YAML:1.0\n---\n{GOOD_SIZE}{GOOD_K}{GOOD_D}", {"model": LensModel.FISHEYE}, InputError,
     r"you asked for the fisheye model, which has 4 distortion coefficients .* but the file has 5"),
    (f"%YAML:1.0\n---\n{GOOD_SIZE}distortion_model: fisheye\n{GOOD_K}{GOOD_D}", {}, FileFormatError,
     r"'distortion_model'/'fisheye_model' in the file names the fisheye model, which has 4 .* but the file has 5"),
    (f"%YAML:1.0\n---\n{GOOD_SIZE}distortion_model: division\n{GOOD_K}{GOOD_D}", {}, FileFormatError,
     r"'distortion_model' is 'division', which epipolar does not know"),
    (f"%YAML:1.0\n---\n{GOOD_SIZE}{GOOD_K}D: {cv_matrix(1, 6, [0.1] * 6)}", {}, FileFormatError,
     r"'D' has 6 coefficients; OpenCV's models have 4 \(fisheye\), 5, 8, 12 or 14"),
    (f"%YAML:1.0\n---\n{GOOD_SIZE}{GOOD_D}", {}, FileFormatError,
     r"no camera matrix; looked for camera_matrix, cameraMatrix, K, M1, M"),
    (f"%YAML:1.0\n---\n{GOOD_SIZE}{GOOD_K}", {}, FileFormatError,
     r"no distortion coefficients; looked for distortion_coefficients, dist_coeffs, distCoeffs, D, D1"),
    (f"%YAML:1.0\n---\n{GOOD_SIZE}camera_matrix: {cv_matrix(2, 2, [1, 0, 0, 1])}{GOOD_D}", {}, FileFormatError,
     r"'camera_matrix' must be 3x3, got 2x2"),
    (f"%YAML:1.0\n---\n{GOOD_SIZE}camera_matrix: {cv_matrix(3, 3, [-900, 0, 960, 0, 900, 540, 0, 0, 1])}{GOOD_D}",
     {}, FileFormatError, r"field 'camera_matrix': the focal length fx must be positive, got -900"),
    (f"%YAML:1.0\n---\n{GOOD_SIZE}camera_matrix: {cv_matrix(3, 3, [900, 0, '.Nan', 0, 900, 540, 0, 0, 1])}{GOOD_D}",
     {}, FileFormatError, r"field 'camera_matrix': contains NaN or infinite values"),
    (f"%YAML:1.0\n---\n{GOOD_SIZE}{GOOD_K}D: {cv_matrix(5, 1, [0.1, '.Inf', 0, 0, 0])}", {}, FileFormatError,
     r"'D' contains NaN or infinite values"),
    (f"%YAML:1.0\n---\n{GOOD_SIZE}camera_matrix: [ 1, 0, a, 0, 1, 0, 0, 0, 1 ]\n{GOOD_D}", {}, FileFormatError,
     r"'camera_matrix' holds something that is not a number"),
    (f"%YAML:1.0\n---\n{GOOD_SIZE}K: [ [ 900, 0, 960 ], [ 0, 900 ], [ 0, 0, 1 ] ]\n{GOOD_D}", {}, FileFormatError,
     r"'K' has rows of different lengths"),
    (f"%YAML:1.0\n---\n{GOOD_SIZE}camera_matrix: 900\n{GOOD_D}", {}, FileFormatError,
     r"'camera_matrix' is not a matrix"),
    (f"%YAML:1.0\n---\nimage_width: wide\nimage_height: 1080\n{GOOD_K}{GOOD_D}", {}, FileFormatError,
     r"'image_width' and 'image_height' must both be numbers"),
    (f"%YAML:1.0\n---\nimage_width: 0\nimage_height: 1080\n{GOOD_K}{GOOD_D}", {}, FileFormatError,
     r"'image_width/image_height': ImageSize\.width: must be a positive integer"),
    (f"%YAML:1.0\n---\nimage_size: [ 1920, 1080, 3 ]\n{GOOD_K}{GOOD_D}", {}, FileFormatError,
     r"'image_size' must be \[width, height\], got 3 numbers"),
    ("image_width: 1920\nimage_height: 1080\ncamera_matrix:\n  rows: 3\n  cols: 3\n"
     "  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]\n",
     {}, FileFormatError, r"this looks like a ROS camera_info file: import it with --format ros"),
    ("%YAML:1.0\n---\ncamera_matrix: [ 1, 2\n   bad: indentation\n", {}, FileFormatError,
     r"OpenCV cannot read it as FileStorage"),
    ("%YAML:1.0\n---\n- 1\n- 2\n", {}, FileFormatError, r"expected named values .* at the top level"),
    ('{"format": "epipolar.camera/1", "K": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}', {}, FileFormatError,
     r"this is already an epipolar file \(format 'epipolar\.camera/1'\), nothing to import"),
])
def test_opencv_import_errors(tmp_path, text, kwargs, error, match):
    path = write_file(tmp_path, "calib.yml", text)
    with pytest.raises(error, match=match) as info:
        import_opencv_yaml(path, **kwargs)
    assert f"OpenCV file {str(path)!r}" in str(info.value)


def test_opencv_import_checks_its_arguments_first(tmp_path):
    with pytest.raises(InputError, match=r"^model: unknown lens model 'pinhole'"):
        import_opencv_yaml(tmp_path / "calib.yml", model="pinhole")
    with pytest.raises(InputError, match=r"^ImageSize\.width: must be a positive integer, got -640"):
        import_opencv_yaml(tmp_path / "calib.yml", image_size=(-640, 480))


def test_opencv_import_missing_file(tmp_path):
    with pytest.raises(InputError, match=r"OpenCV file '.*calib\.yml': no such file"):
        import_opencv_yaml(tmp_path / "calib.yml")


# --- ROS camera_info YAML -------------------------------------------------------------------------
def test_ros_export_has_the_camera_info_fields(tmp_path, calibration):
    path = export_ros_yaml(tmp_path / "left.yaml", calibration, camera_name="left")
    data = yaml.safe_load(path.read_text())
    assert (data["image_width"], data["image_height"], data["camera_name"]) == (1920, 1080, "left")
    assert (data["camera_matrix"]["rows"], data["camera_matrix"]["cols"]) == (3, 3)
    assert_allclose(data["camera_matrix"]["data"], np.ravel(K_TRUE), **EXACT)
    assert data["distortion_model"] == "plumb_bob"
    assert (data["distortion_coefficients"]["rows"], data["distortion_coefficients"]["cols"]) == (1, 5)
    assert_allclose(data["distortion_coefficients"]["data"], DIST_TRUE[LensModel.STANDARD], **EXACT)
    assert data["rectification_matrix"] == {"rows": 3, "cols": 3, "data": np.eye(3).ravel().tolist()}
    assert (data["projection_matrix"]["rows"], data["projection_matrix"]["cols"]) == (3, 4)
    assert_allclose(np.reshape(data["projection_matrix"]["data"], (3, 4)), np.hstack([K_TRUE, np.zeros((3, 1))]),
                    **EXACT)
    assert "data: [1402.718, 0.0, 962.351," in path.read_text()  # flow-style lists, as ROS writes them


@pytest.mark.parametrize(("model", "ros_name"), [(LensModel.STANDARD, "plumb_bob"),
                                                 (LensModel.RATIONAL, "rational_polynomial"),
                                                 (LensModel.FISHEYE, "equidistant")])
def test_ros_round_trip(tmp_path, model, ros_name):
    camera = make_camera(model)
    path = export_ros_yaml(tmp_path / "camera.yaml", camera)
    data = yaml.safe_load(path.read_text())
    assert (data["distortion_model"], data["distortion_coefficients"]["cols"]) == (ros_name, model.n_dist)
    assert data["camera_name"] == "camera"
    assert_camera_equal(import_ros_yaml(path), camera)


@pytest.mark.parametrize("model", [LensModel.THIN_PRISM, LensModel.TILTED])
def test_ros_export_refuses_models_ros_lacks(tmp_path, model):
    with pytest.raises(InputError, match=rf"ROS camera_info has no distortion model for the {model} model .* "
                                         r"calibrate with --model rational, or export with --format opencv"):
        export_ros_yaml(tmp_path / "camera.yaml", make_camera(model))
    assert not (tmp_path / "camera.yaml").exists()


def test_ros_export_refuses_an_empty_name(tmp_path):
    with pytest.raises(InputError, match="camera_name must be a non-empty string"):
        export_ros_yaml(tmp_path / "camera.yaml", make_camera(), camera_name=" ")


ROS_FILE = """\
image_width: 640
image_height: 480
camera_name: narrow_stereo
camera_matrix:
  rows: 3
  cols: 3
  data: [430.15433, 0, 311.71339, 0, 430.60920, 221.06824, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.363528858080088, 0.16117037733986861, -8.1109585007538829e-05, -0.00044776712298447841, 0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [0.99975, -0.01606, 0.01587, 0.01598, 0.99986, 0.00524, -0.01596, -0.00499, 0.99986]
projection_matrix:
  rows: 3
  cols: 4
  data: [440.7, 0, 307.5, 0, 0, 440.7, 226.5, 0, 0, 0, 1, 0]
"""


def test_ros_import_of_a_camera_calibration_parsers_file(tmp_path):
    camera = import_ros_yaml(write_file(tmp_path, "narrow_stereo.yaml", ROS_FILE))
    assert camera.image_size == ImageSize(640, 480) and camera.model is LensModel.STANDARD
    assert_allclose(camera.K, [[430.15433, 0, 311.71339], [0, 430.60920, 221.06824], [0, 0, 1]], **EXACT)
    assert_allclose(camera.dist, [-0.363528858080088, 0.16117037733986861, -8.1109585007538829e-05,
                                  -0.00044776712298447841, 0], **EXACT)


def test_ros_import_of_plumb_bob_with_four_coefficients(tmp_path):
    text = ROS_FILE.replace("cols: 5", "cols: 4").replace(", -0.00044776712298447841, 0]", ", -0.00044776712298447841]")
    camera = import_ros_yaml(write_file(tmp_path, "camera_info.yaml", text))
    assert camera.model is LensModel.STANDARD
    assert_allclose(camera.dist[4], 0.0, **EXACT)  # k3 = 0, as ROS and OpenCV read four coefficients


def ros_edit(old: str, new: str) -> str:
    assert old in ROS_FILE
    return ROS_FILE.replace(old, new)


@pytest.mark.parametrize(("text", "match"), [
    (ros_edit("image_width: 640\n", ""), r"missing field 'image_width'"),
    (ros_edit("image_width: 640", "image_width: 0"), r"field 'image_width': must be at least 1, got 0"),
    (ros_edit("rows: 3\n  cols: 3\n  data: [430", "rows: 2\n  cols: 3\n  data: [430"),
     r"field 'camera_matrix': is 2x3, expected 3x3"),
    (ros_edit("0, 0, 1]\ndistortion_model", "0, 1]\ndistortion_model"),
     r"field 'camera_matrix\.data': has 8 entries, expected 9"),
    (ros_edit("data: [430.15433", "data: [fx"), r"field 'camera_matrix\.data': entry \[0\] is 'fx', not a number"),
    (ros_edit("camera_matrix:\n  rows: 3\n  cols: 3\n", "camera_matrix:\n  cols: 3\n"),
     r"missing field 'camera_matrix\.rows'"),
    (ros_edit("data: [430.15433, 0, 311.71339, 0, 430.60920, 221.06824, 0, 0, 1]", "data: [0, 0, 0, 0, 0, 0, 0, 0, 0]"),
     r"field 'camera_matrix': the focal length fx must be positive, got 0"),
    (ros_edit("distortion_model: plumb_bob", "distortion_model: fov"),
     r"field 'distortion_model': unknown model 'fov'; epipolar reads plumb_bob, rational_polynomial, equidistant"),
    (ros_edit("distortion_model: plumb_bob", "distortion_model: equidistant"),
     r"field 'distortion_coefficients': has 5 coefficients but equidistant has 4"),
    (ros_edit("distortion_model: plumb_bob\n", ""), r"missing field 'distortion_model'"),
    (ros_edit("camera_matrix:\n  rows: 3\n  cols: 3\n  data: [430.15433, 0, 311.71339, 0, 430.60920, 221.06824, 0, 0, 1]",
              "camera_matrix: [430.15433, 0, 311.71339, 0, 430.60920, 221.06824, 0, 0, 1]"),
     r"field 'camera_matrix': expected \{rows, cols, data\}"),
    (ros_edit("data: [-0.363528858080088", "data: [.nan"),
     r"field 'distortion_coefficients\.data': entry \[0\] is nan, not a finite number"),
    (ros_edit("image_height: 480\n", "image_height: [480\n"), r"not valid YAML \(line 3, column"),
    ("- 640\n- 480\n", r"expected a mapping with image_width, camera_matrix, \.\.\., got list"),
    ("%YAML:1.0\n---\nimage_width: 640\n", r"this is an OpenCV FileStorage file, not ROS camera_info; "
                                           r"import it with --format opencv"),
    ('{"format": "epipolar.camera/1"}', r"this is already an epipolar file"),
])
def test_ros_import_errors(tmp_path, text, match):
    path = tmp_path / "camera_info.yaml"
    assert f"ROS camera_info file {str(path)!r}" in refusal(import_ros_yaml, path, text, match)


def test_ros_import_missing_file(tmp_path):
    with pytest.raises(InputError, match=r"ROS camera_info file '.*left\.yaml': no such file"):
        import_ros_yaml(tmp_path / "left.yaml")


# --- CLI ---------------------------------------------------------------------------------------
def test_cli_export_opencv(tmp_path, calibration, capsys):
    camera_json = save_camera(tmp_path / "camera.json", calibration)
    out = tmp_path / "export" / "camera.yaml"
    assert main(["export-camera", str(camera_json), "--format", "opencv", "-o", str(out)]) == 0
    assert_camera_equal(import_opencv_yaml(out), calibration.camera)
    fs = cv2.FileStorage(str(out), cv2.FILE_STORAGE_READ)
    assert_allclose(fs.getNode("avg_reprojection_error").real(), calibration.rms_px, **EXACT)
    fs.release()
    assert f"wrote {out}" in capsys.readouterr().out


def test_cli_export_ros(tmp_path):
    camera_json = save_camera(tmp_path / "camera.json", make_camera(LensModel.RATIONAL))
    out = tmp_path / "left.yaml"
    assert main(["export-camera", str(camera_json), "--format", "ros", "--camera-name", "left", "-o", str(out)]) == 0
    assert yaml.safe_load(out.read_text())["camera_name"] == "left"
    assert_camera_equal(import_ros_yaml(out), make_camera(LensModel.RATIONAL))


def test_cli_export_kalibr_camera(tmp_path, capsys):
    k3_free = CameraModel(ImageSize(1920, 1080), LensModel.STANDARD, np.array(K_TRUE),
                          np.r_[np.array(DIST_TRUE[LensModel.STANDARD])[:4], 0.0])
    camera_json = save_camera(tmp_path / "camera.json", k3_free)
    out = tmp_path / "camchain.yaml"
    assert main(["export-camera", str(camera_json), "--format", "kalibr", "-o", str(out)]) == 0
    cam0 = yaml.safe_load(out.read_text())["cam0"]
    assert cam0["camera_model"] == "pinhole" and cam0["distortion_model"] == "radtan"
    assert_allclose(cam0["intrinsics"], [k3_free.fx, k3_free.fy, k3_free.cx, k3_free.cy], **EXACT)
    assert_allclose(cam0["distortion_coeffs"], k3_free.dist[:4], **EXACT)
    assert cam0["resolution"] == [1920, 1080] and "T_cn_cnm1" not in cam0
    # k3 != 0: refused with how far it matters, unless dropped; fisheye is equidistant; rational has no model
    with_k3 = save_camera(tmp_path / "k3.json", make_camera())
    assert main(["export-camera", str(with_k3), "--format", "kalibr", "-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: Kalibr's radtan model has 4 coefficients") and "--fix-k3" in err
    assert main(["export-camera", str(with_k3), "--format", "kalibr", "--drop-k3", "-o", str(out)]) == 0
    fisheye = save_camera(tmp_path / "f.json", make_camera(LensModel.FISHEYE))
    assert main(["export-camera", str(fisheye), "--format", "kalibr", "-o", str(out)]) == 0
    assert yaml.safe_load(out.read_text())["cam0"]["distortion_model"] == "equidistant"
    rational = save_camera(tmp_path / "r.json", make_camera(LensModel.RATIONAL))
    assert main(["export-camera", str(rational), "--format", "kalibr", "-o", str(out)]) == 1
    assert "Kalibr has no distortion model for the camera's rational model" in capsys.readouterr().err
    assert main(["export-camera", str(rational), "--format", "opencv", "--drop-k3", "-o", str(out)]) == 2


def test_cli_import_opencv_then_use_it(tmp_path):
    src = write_file(tmp_path, "calib.yml", f"%YAML:1.0\n---\n{GOOD_K}{GOOD_D}")
    out = tmp_path / "camera.json"
    assert main(["import-camera", str(src), "--format", "opencv", "--image-size", "1920x1080", "-o", str(out)]) == 0
    assert_camera_equal(load_camera(out), make_camera())
    data = json.loads(out.read_text())
    assert data["format"] == CAMERA_FORMAT and not has_calibration_record(data)
    with pytest.raises(FileFormatError, match="no calibration record"):
        load_calibration(out)
    # the imported camera exports again
    assert main(["export-camera", str(out), "--format", "ros", "-o", str(tmp_path / "ros.yaml")]) == 0


def test_cli_import_opencv_fisheye_with_model(tmp_path):
    src = write_file(tmp_path, "calib.yml", f"%YAML:1.0\n---\n{GOOD_SIZE}{GOOD_K}"
                                       f"D: {cv_matrix(4, 1, DIST_TRUE[LensModel.FISHEYE])}")
    out = tmp_path / "camera.json"
    assert main(["import-camera", str(src), "--format", "opencv", "--model", "fisheye", "-o", str(out)]) == 0
    assert_camera_equal(load_camera(out), make_camera(LensModel.FISHEYE))


def test_cli_import_ros(tmp_path):
    src = write_file(tmp_path, "narrow_stereo.yaml", ROS_FILE)
    out = tmp_path / "cams" / "narrow.json"
    assert main(["import-camera", str(src), "--format", "ros", "-o", str(out)]) == 0
    assert_camera_equal(load_camera(out), import_ros_yaml(src))


def test_cli_corrupt_camera_file(tmp_path, capsys):
    broken = write_file(tmp_path, "broken_camera.json", '{"format": "epipolar.camera/1", "K": [1, ')
    assert main(["export-camera", str(broken), "--format", "opencv", "-o", str(tmp_path / "out.yaml")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "broken_camera.json" in err and "not valid JSON" in err
    assert not (tmp_path / "out.yaml").exists()


def test_cli_missing_image_size(tmp_path, capsys):
    src = write_file(tmp_path, "calib.yml", f"%YAML:1.0\n---\n{GOOD_K}{GOOD_D}")
    assert main(["import-camera", str(src), "--format", "opencv", "-o", str(tmp_path / "camera.json")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "--image-size WxH" in err
    assert not (tmp_path / "camera.json").exists()


def test_cli_ros_refusal(tmp_path, capsys):
    camera_json = save_camera(tmp_path / "camera.json", make_camera(LensModel.TILTED))
    assert main(["export-camera", str(camera_json), "--format", "ros", "-o", str(tmp_path / "r.yaml")]) == 1
    assert "error: ROS camera_info has no distortion model for the tilted model" in \
        capsys.readouterr().err


@pytest.mark.parametrize("args", [
    ["export-camera", "camera.json", "--format", "opencv", "--camera-name", "left", "-o", "out.yaml"],
    ["export-camera", "camera.json", "-o", "out.yaml"],
    ["export-camera", "camera.json", "--format", "matlab", "-o", "out.yaml"],
    ["import-camera", "calib.yml", "--format", "ros", "--image-size", "640x480", "-o", "camera.json"],
    ["import-camera", "calib.yml", "--format", "opencv", "--image-size", "640by480", "-o", "camera.json"],
    ["import-camera", "calib.yml", "--format", "opencv"],
])
def test_cli_usage_errors(tmp_path, monkeypatch, args):
    monkeypatch.chdir(tmp_path)
    save_camera(tmp_path / "camera.json", make_camera())
    write_file(tmp_path, "calib.yml", f"%YAML:1.0\n---\n{GOOD_SIZE}{GOOD_K}{GOOD_D}")
    assert main(args) == 2
    assert not (tmp_path / "out.yaml").exists()


@pytest.mark.parametrize("command", ["export-camera", "import-camera"])
def test_cli_help_teaches_by_example(command, capsys):
    assert main([command, "--help"]) == 0
    out = capsys.readouterr().out
    assert "Examples:" in out and f"  epipolar {command} " in out
