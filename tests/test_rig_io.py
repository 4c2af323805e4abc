"""Rig files (epipolar.rig/1), OpenCV/ROS/Kalibr stereo exports, OpenCV/Middlebury/KITTI imports, and their CLI."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from numpy.testing import assert_allclose

from conftest import DELETE, assert_optional_equal, data_dir, edited, refusal, write_file
from epipolar.calibration.stereo_types import (
    DepthUncertainty,
    ErrorStats,
    PairResult,
    StereoCalibration,
)
from epipolar.calibration.types import MonoCalibration, ViewResult
from epipolar.cli import main
from epipolar.core.camera import CameraModel, ImageSize, LensModel
from epipolar.core.errors import FileFormatError, InputError
from epipolar.core.geometry import Pose, rotation_about
from epipolar.core.quality import Reason, Severity, Verdict
from epipolar.io.camera_file import load_camera, save_camera
from epipolar.io.kalibr import export_kalibr_camchain
from epipolar.io.kitti import import_kitti
from epipolar.io.middlebury import import_middlebury
from epipolar.io.opencv import export_opencv_stereo, import_opencv_stereo
from epipolar.io.rig_file import (
    RIG_FORMAT,
    has_stereo_record,
    load_rig,
    load_stereo_calibration,
    open_rig,
    rig_from_dict,
    rig_to_dict,
    save_rig,
    stereo_calibration_from_dict,
)
from epipolar.io.ros import export_ros_stereo, import_ros_yaml
from epipolar.stereo.rectification import (
    Rectification,
    RectifyMethod,
    rectify_calibrated,
    rectify_points,
)
from epipolar.stereo.rig import StereoRig
from epipolar.targets.board import parse_board

# JSON floats are written with repr(), OpenCV's with %.17g and PyYAML's with repr(): all read
# back bit for bit, so round trips are checked exactly.
EXACT = {"rtol": 0, "atol": 0}
# Arithmetic on a handful of float64 values (Q @ [x, y, d, 1], unit scaling): a few ulps.
ULPS = {"rtol": 1e-12, "atol": 1e-12}

SIZE = ImageSize(1280, 720)
K_LEFT = [[1050.25, 0.0, 641.5], [0.0, 1049.75, 358.25], [0.0, 0.0, 1.0]]
K_RIGHT = [[1061.5, 0.0, 633.75], [0.0, 1060.125, 364.5], [0.0, 0.0, 1.0]]
DIST = {
    LensModel.STANDARD: ([-0.2816, 0.0901, 0.00031, -0.00047, -0.0132], [-0.2702, 0.0811, -0.00022, 0.00015, -0.0101]),
    LensModel.RATIONAL: ([0.412, -0.113, 0.00031, -0.00047, 0.0071, 0.693, -0.0521, 0.0123],
                         [0.398, -0.101, -0.00022, 0.00015, 0.0064, 0.681, -0.0497, 0.0118]),
    LensModel.TILTED: ([0.412, -0.113, 0.00031, -0.00047, 0.0071, 0.693, -0.0521, 0.0123,
                        0.0011, -0.0002, 0.0007, 0.00003, 0.0012, -0.0009],) * 2,
    LensModel.FISHEYE: ([0.0312, -0.0107, 0.0021, -0.00043], [0.0297, -0.0098, 0.0017, -0.00037]),
}
# A 12 cm rig whose right camera is turned by about a degree, a little off the x axis.
T_RIGHT_FROM_LEFT = [-0.1203, 0.0021, -0.0014]


def make_rig(model: LensModel = LensModel.STANDARD, *, vertical: bool = False) -> StereoRig:
    left = CameraModel(SIZE, model, np.array(K_LEFT), np.array(DIST[model][0]))
    right = CameraModel(SIZE, model, np.array(K_RIGHT), np.array(DIST[model][1]))
    t = [0.0021, -0.1203, -0.0014] if vertical else T_RIGHT_FROM_LEFT
    return StereoRig(left, right, Pose(rotation_about([0.1, 1.0, 0.2], math.radians(1.1)), t))


def mono_calibration(camera: CameraModel, rng) -> MonoCalibration:
    board = parse_board("chessboard:9x6:25mm")
    pose = Pose.from_rvec_tvec([0.21, -0.32, 0.05], [-0.08, -0.05, 0.55])
    truth = camera.project_from(board.points_board, pose)
    corners = truth + rng.normal(0.0, 0.2, truth.shape)
    views = (ViewResult(name="left/img_000.png", used=True, reason=None, rms_px=0.2, n_corners=len(corners),
                        n_outliers=0, cam_from_board=pose, tilt_deg=21.5, detector="findChessboardCornersSB",
                        sharpness_px=1.7, corners_px=corners, ids=np.arange(len(corners), dtype=np.int32),
                        residuals_px=corners - truth, inlier=np.ones(len(corners), dtype=bool)),
             ViewResult(name="left/img_001.png", used=False, reason="board not found (no chessboard corners)"))
    return MonoCalibration(
        camera=camera, board=board, K_std=np.array([[1.91, 0.0, 0.83], [0.0, 1.88, 0.77], [0.0, 0.0, 0.0]]),
        dist_std=np.full(camera.model.n_dist, 0.001), rms_px=0.2013, holdout_rms_px=None, views=views,
        coverage=0.61, tilt_spread_deg=23.4, verdict=Verdict.USABLE,
        reasons=(Reason("few-views", Severity.WARNING, "only 1 view was used; take at least 10"),),
    )


def make_calibration(rng, rig: StereoRig | None = None, *, refined: bool = False) -> StereoCalibration:
    """A stereo calibration as the solver would return it: the left camera from a mono calibration
    (its intrinsics refined by the stereo solve when ``refined``), the right one given fixed."""
    rig = rig or make_rig()
    left_mono = mono_calibration(rig.left, rng)
    if refined:
        K = rig.left.K.copy()
        K[0, 0] += 0.75
        rig = dataclasses.replace(rig, left=CameraModel(SIZE, rig.left.model, K, rig.left.dist))
    pair_pose = Pose(rig.right_from_left.R, rig.right_from_left.t + [0.0004, -0.0002, 0.0001])
    pairs = (
        PairResult(left_name="left/img_000.png", right_name="right/img_000.png", used=True, reason=None, rms_px=0.214,
                   epipolar_error_px=0.081, vertical_error_px=0.052, right_from_left=pair_pose, n_points=54),
        PairResult(left_name="left/img_001.png", right_name="right/img_001.png", used=True, reason=None, rms_px=0.197,
                   epipolar_error_px=0.075, vertical_error_px=0.048, right_from_left=rig.right_from_left, n_points=54),
        PairResult(left_name="left/img_002.png", right_name="right/img_002.png", used=False,
                   reason="board found in the left view only"),
    )
    depth = tuple(DepthUncertainty(range_m=r, sigma_m=0.002 * r * r, sigma_disparity_m=0.0018 * r * r,
                                   sigma_calibration_m=0.0008 * r * r, disparity_px=126.3 / r)
                  for r in (1.0, 2.0, 5.0, 10.0))
    return StereoCalibration(
        rig=rig, left_calibration=left_mono, right_calibration=None, rms_px=0.2061,
        epipolar_error_px=ErrorStats(mean=0.078, median=0.061, p95=0.19, max=0.31),
        vertical_error_px=ErrorStats(mean=0.05, median=0.043, p95=0.12, max=float("nan")),
        rectification=rectify_calibrated(rig), pairs=pairs, baseline_std_m=0.00021, rotation_std_deg=0.012,
        depth_uncertainty=depth, disparity_sigma_px=0.25, verdict=Verdict.GOOD,
        reasons=(Reason("pairs", Severity.INFO, "2 of 3 pairs used; 1 had the board in one view only"),),
        intrinsics_mode="refine" if refined else "fixed", std_method="pair-spread", pose_spread_deg=0.017,
        pose_spread_m=0.00031, pose_spread_ratio=1.4,
    )


@pytest.fixture
def calibration(rng) -> StereoCalibration:
    return make_calibration(rng)


# --- equality helpers ------------------------------------------------------------------------
def assert_camera_equal(a: CameraModel, b: CameraModel) -> None:
    assert (a.image_size, a.model) == (b.image_size, b.model)
    assert_allclose(a.K, b.K, **EXACT)
    assert_allclose(a.dist, b.dist, **EXACT)


def assert_pose_equal(a: Pose | None, b: Pose | None) -> None:
    assert (a is None) == (b is None)
    if a is not None:
        assert_allclose(a.R, b.R, **EXACT)
        assert_allclose(a.t, b.t, **EXACT)


def assert_rig_equal(a: StereoRig, b: StereoRig) -> None:
    assert_camera_equal(a.left, b.left)
    assert_camera_equal(a.right, b.right)
    assert_pose_equal(a.right_from_left, b.right_from_left)


def assert_rectification_equal(a: Rectification, b: Rectification) -> None:
    for f in dataclasses.fields(Rectification):
        va, vb = getattr(a, f.name), getattr(b, f.name)
        if isinstance(va, np.ndarray) or isinstance(vb, np.ndarray):
            assert (va is None) == (vb is None), f.name
            assert_allclose(va, vb, equal_nan=True, err_msg=f.name, **EXACT)
        elif isinstance(va, float):
            assert_allclose(va, vb, equal_nan=True, err_msg=f.name, **EXACT)
        else:
            assert va == vb, f.name


def assert_mono_equal(a: MonoCalibration | None, b: MonoCalibration | None) -> None:
    assert (a is None) == (b is None)
    if a is None:
        return
    assert_camera_equal(a.camera, b.camera)
    assert (a.board, a.verdict, a.reasons, a.std_method, len(a.views)) == \
           (b.board, b.verdict, b.reasons, b.std_method, len(b.views))
    assert_allclose(a.K_std, b.K_std, **EXACT)
    assert_allclose(a.views[0].corners_px, b.views[0].corners_px, **EXACT)


def assert_calibration_equal(a: StereoCalibration, b: StereoCalibration) -> None:
    assert_rig_equal(a.rig, b.rig)
    assert_mono_equal(a.left_calibration, b.left_calibration)
    assert_mono_equal(a.right_calibration, b.right_calibration)
    assert_rectification_equal(a.rectification, b.rectification)
    for name in ("rms_px", "baseline_std_m", "rotation_std_deg", "disparity_sigma_px", "pose_spread_deg",
                 "pose_spread_m", "pose_spread_ratio"):
        assert_allclose(getattr(a, name), getattr(b, name), equal_nan=True, **EXACT)
    assert (a.intrinsics_mode, a.std_method) == (b.intrinsics_mode, b.std_method)
    for name in ("epipolar_error_px", "vertical_error_px"):
        assert_allclose(list(getattr(a, name).to_dict().values()), list(getattr(b, name).to_dict().values()),
                        equal_nan=True, **EXACT)
    assert len(a.pairs) == len(b.pairs)
    for pa, pb in zip(a.pairs, b.pairs, strict=True):
        assert (pa.left_name, pa.right_name, pa.used, pa.reason, pa.n_points) == \
               (pb.left_name, pb.right_name, pb.used, pb.reason, pb.n_points)
        for name in ("rms_px", "epipolar_error_px", "vertical_error_px"):
            assert_optional_equal(getattr(pa, name), getattr(pb, name))
        assert_pose_equal(pa.right_from_left, pb.right_from_left)
    assert_allclose([dataclasses.astuple(d) for d in a.depth_uncertainty],
                    [dataclasses.astuple(d) for d in b.depth_uncertainty], **EXACT)
    assert (a.verdict, a.reasons) == (b.verdict, b.reasons)


# --- rig file round trips -------------------------------------------------------------------------
def test_stereo_calibration_round_trip(tmp_path, calibration):
    path = save_rig(tmp_path / "rig.json", calibration)
    assert_calibration_equal(load_stereo_calibration(path), calibration)
    setup = open_rig(path)
    rig, rect, loaded = setup.rig, setup.stored_rectification, setup.calibration
    assert_calibration_equal(loaded, calibration)
    assert rect is loaded.rectification and rig is loaded.rig
    assert_rig_equal(load_rig(path), calibration.rig)


def test_stereo_calibration_round_trip_through_dicts(calibration):
    data = json.loads(json.dumps(rig_to_dict(calibration)))
    assert_calibration_equal(stereo_calibration_from_dict(data, where="test"), calibration)


def test_fields_added_later_are_optional(tmp_path, calibration):
    data = rig_to_dict(calibration)
    later = ("intrinsics_mode", "std_method", "pose_spread_deg", "pose_spread_m", "pose_spread_ratio")
    for key in later:
        del data[key]
    loaded = stereo_calibration_from_dict(data, where="test")
    defaults = {f.name: f.default for f in dataclasses.fields(StereoCalibration)}
    assert (loaded.intrinsics_mode, loaded.std_method) == (defaults["intrinsics_mode"], defaults["std_method"])
    for key in later[2:]:
        assert_allclose(getattr(loaded, key), defaults[key], equal_nan=True, err_msg=key, **EXACT)


def test_refined_intrinsics_keep_the_mono_calibration_apart(tmp_path, rng):
    """When the stereo solve moved fx, 'left' is the rig's camera and the mono record is kept beside it."""
    calibration = make_calibration(rng, refined=True)
    path = save_rig(tmp_path / "rig.json", calibration)
    data = json.loads(path.read_text())
    assert "views" not in data["left"] and "views" in data["left_mono_calibration"]
    assert data["left"]["K"][0][0] == calibration.rig.left.fx != data["left_mono_calibration"]["K"][0][0]
    assert_calibration_equal(load_stereo_calibration(path), calibration)

    data["left_mono_calibration"]["K"] = data["left"]["K"]
    path.write_text(json.dumps(data))
    with pytest.raises(FileFormatError, match=r"field 'left_mono_calibration': holds the same camera as 'left'"):
        load_stereo_calibration(path)


def test_rig_file_fields(tmp_path, calibration):
    data = json.loads(save_rig(tmp_path / "rig.json", calibration).read_text())
    assert data["format"] == RIG_FORMAT == "epipolar.rig/1"
    assert data["software"]["name"] == "epipolar" and data["created"].endswith("Z")
    for key in ("left", "right", "right_from_left", "baseline_m", "E", "F", "rms_px", "epipolar_error_px",
                "vertical_error_px", "rectification", "pairs", "baseline_std_m", "rotation_std_deg",
                "depth_uncertainty", "disparity_sigma_px", "verdict", "reasons"):
        assert key in data, key
    assert data["left"]["format"] == "epipolar.camera/1" and "views" in data["left"]  # with its mono record
    assert "views" not in data["right"]  # given fixed: camera only
    assert_allclose(data["right_from_left"]["t"], T_RIGHT_FROM_LEFT, **EXACT)
    assert_allclose(data["baseline_m"], np.linalg.norm(T_RIGHT_FROM_LEFT), **ULPS)
    assert_allclose(data["E"], calibration.E, **EXACT)
    assert set(data["epipolar_error_px"]) == {"mean", "median", "p95", "max"}
    assert data["vertical_error_px"]["max"] is None  # NaN is written as null
    assert set(data["rectification"]) >= {"method", "image_size", "R1", "R2", "P1", "P2", "Q", "alpha", "vertical",
                                          "roi_left", "roi_right", "H1", "H2"}
    assert set(data["pairs"][0]) == {"left", "right", "used", "reason", "rms_px", "epipolar_error_px",
                                     "vertical_error_px", "right_from_left", "n_points"}
    assert data["pairs"][2] == {"left": "left/img_002.png", "right": "right/img_002.png", "used": False,
                                "reason": "board found in the left view only", "rms_px": None,
                                "epipolar_error_px": None, "vertical_error_px": None, "right_from_left": None,
                                "n_points": 0}
    assert set(data["depth_uncertainty"][0]) == {"range_m", "sigma_m", "sigma_disparity_m", "sigma_calibration_m",
                                                 "disparity_px", "sigma_projection_m"}
    assert has_stereo_record(data)


@pytest.mark.parametrize("model", [LensModel.STANDARD, LensModel.RATIONAL, LensModel.TILTED, LensModel.FISHEYE])
@pytest.mark.parametrize("with_rectification", [True, False])
def test_rig_only_round_trip(tmp_path, model, with_rectification):
    rig = make_rig(model)
    rect = rectify_calibrated(rig, alpha=0.5) if with_rectification else None
    path = save_rig(tmp_path / "rig.json", rig, rectification=rect)
    data = json.loads(path.read_text())
    assert not has_stereo_record(data) and ("rectification" in data) == with_rectification
    setup = open_rig(path)
    loaded_rig, loaded_rect, loaded_calibration = setup.rig, setup.stored_rectification, setup.calibration
    assert_rig_equal(loaded_rig, rig)
    assert loaded_calibration is None
    if with_rectification:
        assert_rectification_equal(loaded_rect, rect)
    else:
        assert loaded_rect is None
    with pytest.raises(FileFormatError, match=r"holds only a rig .* no stereo calibration record .* load_rig"):
        load_stereo_calibration(path)


def test_vertical_rig_round_trip(tmp_path):
    rig = make_rig(vertical=True)
    rect = rectify_calibrated(rig)
    assert rect.vertical
    loaded = open_rig(save_rig(tmp_path / "rig.json", rig, rectification=rect)).stored_rectification
    assert_rectification_equal(loaded, rect)


def hartley_of(rig, **fields):
    """A rectification of ``rig`` in Hartley's form (no scale: Q all NaN; homographies H1, H2), with ``fields``."""
    bouguet = rectify_calibrated(rig)
    H = np.array([[1.01, 0.002, -3.5], [-0.001, 0.99, 2.25], [1e-6, -2e-6, 1.0]])
    return dataclasses.replace(bouguet, method=RectifyMethod.HARTLEY, P2=bouguet.P1.copy(), Q=np.full((4, 4), np.nan),
                               H1=H, H2=H.T, **fields)


def test_hartley_rectification_round_trip(tmp_path):
    """Hartley's rectification has no scale: Q is all NaN (written as nulls) and H1, H2, F are kept."""
    rig = make_rig()
    rect = hartley_of(rig, F=rig.F, n_matches=412, n_inliers=398, offset_median_px=0.21)
    path = save_rig(tmp_path / "rig.json", rig, rectification=rect)
    assert json.loads(path.read_text())["rectification"]["Q"][0] == [None] * 4
    loaded = open_rig(path).stored_rectification
    assert_rectification_equal(loaded, rect)


def test_hartley_rectification_through_opencv_yaml(tmp_path):
    rig = make_rig()
    rect = hartley_of(rig)
    _, loaded = import_opencv_stereo(export_opencv_stereo(tmp_path / "s.yaml", rig, rectification=rect))
    assert loaded.method is RectifyMethod.HARTLEY and np.all(np.isnan(loaded.Q))
    for name in ("R1", "R2", "P1", "P2", "H1", "H2"):
        assert_allclose(getattr(loaded, name), getattr(rect, name), err_msg=name, **EXACT)


def test_rig_to_dict_refuses_what_it_cannot_write(calibration):
    with pytest.raises(InputError, match=r"rig: expected a StereoRig or a StereoCalibration, got CameraModel"):
        rig_to_dict(calibration.rig.left)
    with pytest.raises(InputError, match=r"rectification: a StereoCalibration carries its own rectification"):
        rig_to_dict(calibration, rectification=rectify_calibrated(calibration.rig, alpha=1.0))
    with pytest.raises(InputError, match=r"rectification: expected a Rectification, got dict"):
        rig_to_dict(calibration.rig, rectification={"Q": np.eye(4)})
    # its own rectification, passed again, is fine
    assert rig_to_dict(calibration, rectification=calibration.rectification)["rms_px"] == calibration.rms_px


def test_rig_file_knows_every_field():
    """A field added to these types must be added to the rig file too (rig_to_dict and its readers)."""
    written = {
        StereoCalibration: {"rig", "left_calibration", "right_calibration", "rms_px", "epipolar_error_px",
                            "vertical_error_px", "rectification", "pairs", "baseline_std_m", "rotation_std_deg",
                            "depth_uncertainty", "disparity_sigma_px", "verdict", "reasons", "intrinsics_mode",
                            "std_method", "pose_spread_deg", "pose_spread_m", "pose_spread_ratio", "left_uncertainty",
                            "right_uncertainty"},
        StereoRig: {"left", "right", "right_from_left"},
        PairResult: {"left_name", "right_name", "used", "reason", "rms_px", "epipolar_error_px", "vertical_error_px",
                     "right_from_left", "n_points"},
        DepthUncertainty: {"range_m", "sigma_m", "sigma_disparity_m", "sigma_calibration_m", "disparity_px",
                           "sigma_projection_m"},
        ErrorStats: {"mean", "median", "p95", "max"},
        Rectification: {"method", "image_size", "R1", "R2", "P1", "P2", "Q", "alpha", "vertical", "roi_left",
                        "roi_right", "H1", "H2", "F", "n_matches", "n_inliers", "offset_median_px", "raw_pixels",
                        "given", "disparity_range_px"},
    }
    for cls, names in written.items():
        assert {f.name for f in dataclasses.fields(cls)} == names, cls.__name__


def test_save_rig_creates_folders(tmp_path, calibration):
    path = save_rig(tmp_path / "a" / "b" / "rig.json", calibration.rig)
    assert path.is_file() and load_rig(path).baseline_m == calibration.rig.baseline_m


# --- rig file errors: each names the field ---------------------------------------------------------
def scaled_last_column(factor):
    return lambda P: [row[:3] + [row[3] * factor] for row in P]


RIG_ERRORS = [
    (("format",), DELETE, r"not an epipolar stereo rig file: no 'format' field \(expected 'epipolar\.rig/1'\)"),
    (("format",), "epipolar.camera/1", (r"this is a camera file \(format 'epipolar\.camera/1'\), not a stereo rig "
                                       r"file; expected format 'epipolar\.rig/1' \(a rig file holds two cameras")),
    (("format",), "epipolar.rig/2", r"format 'epipolar\.rig/2' is newer than this epipolar"),
    (("format",), "epipolar.rig/0", r"older than any epipolar release"),
    (("format",), "epipolar.rig", r"field 'format': cannot read the version"),
    (("left",), DELETE, r"missing field 'left'"),
    (("right",), "camera.json", r"rig file '.*', right camera: expected a JSON object with the camera's fields"),
    (("left", "K"), [[1.0, 0, 0], [0, 1.0, 0]], r"rig file '.*', left camera: field 'K': has 2 rows, expected 3"),
    (("right", "dist"), [0.1], r"right camera: field 'dist': has 1 coefficients but the standard model has 5"),
    (("left", "views", 0, "used"), "yes", r"left camera: field 'views\[0\]\.used': expected true or false"),
    (("right_from_left",), DELETE, r"missing field 'right_from_left'"),
    (("right_from_left",), None, (r"field 'right_from_left': expected \{'R': 3x3, 't': \[x, y, z\]\} in metres, "
                                 r"got null")),
    (("right_from_left", "R"), [[1.0, 0, 0], [0, 1.0, 0]], r"field 'right_from_left\.R': has 2 rows, expected 3"),
    (("right_from_left", "R"), [[2.0, 0, 0], [0, 2.0, 0], [0, 0, 2.0]],
     r"field 'right_from_left\.R': not a rotation matrix"),
    (("right_from_left", "t"), DELETE, r"missing field 'right_from_left\.t'"),
    (("right_from_left", "t"), [0.0, 0.0, 0.0], r"field 'right_from_left\.t': is zero"),
    (("baseline_m",), 0.5, r"field 'baseline_m': is 0\.5 but \|right_from_left\.t\| is 0\.120"),
    (("baseline_m",), "12cm", r"field 'baseline_m': expected a number, got '12cm'"),
    (("E",), [[0.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]], r"field 'E': does not match right_from_left"),
    (("F",), [[1.0, 0, 0], [0, 1.0, 0]], r"field 'F': has 2 rows"),
    (("rectification",), None, r"field 'rectification': a stereo calibration record needs its rectification"),
    (("rectification",), DELETE, r"missing field 'rectification'"),
    (("rectification",), [1, 2], r"field 'rectification': expected an object with method, image_size"),
    (("rectification", "method"), "magic", (r"field 'rectification\.method': unknown method 'magic'; expected one "
                                           r"of bouguet, hartley")),
    (("rectification", "method"), DELETE, r"missing field 'rectification\.method'"),
    (("rectification", "image_size"), [1280], r"field 'rectification\.image_size': expected \[width, height\]"),
    (("rectification", "Q"), [[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]], (r"field 'rectification\.Q': has 3 rows, "
                                                                       r"expected 4")),
    (("rectification", "Q", 3, 2), lambda q: q * 10, (r"field 'rectification\.Q': gives a baseline of 0\.0120.* but "
                                                    r"P2 gives 0\.120")),
    (("rectification", "P1"), DELETE, r"missing field 'rectification\.P1'"),
    (("rectification", "P2", 0, 3), 0.0, r"field 'rectification\.P2': has no baseline"),
    (("rectification", "R1"), [[2.0, 0, 0], [0, 2.0, 0], [0, 0, 2.0]], r"field 'rectification\.R1': not a rotation"),
    (("rectification", "roi_left"), [0, 0], r"field 'rectification\.roi_left': expected \[x, y, width, height\]"),
    (("rectification", "roi_right", 0), -1, r"field 'rectification\.roi_right': must be at least 0"),
    (("rectification", "vertical"), "no", r"field 'rectification\.vertical': expected true or false, got 'no'"),
    (("rectification", "alpha"), "all", r"field 'rectification\.alpha': expected a number"),
    (("rectification", "H1"), [[1.0]], r"field 'rectification\.H1': has 1 rows, expected 3"),
    (("rectification", "n_matches"), 1.5, r"field 'rectification\.n_matches': expected an integer"),
    (("rectification", "raw_pixels"), 1, r"field 'rectification\.raw_pixels': expected true or false"),
    (("rms_px",), "small", r"field 'rms_px': expected a number, got 'small'"),
    (("rms_px",), DELETE, r"missing field 'rms_px'"),
    (("epipolar_error_px",), 0.1, r"field 'epipolar_error_px': expected \{'mean', 'median', 'p95', 'max'\}"),
    (("vertical_error_px", "p95"), DELETE, r"missing field 'vertical_error_px\.p95'"),
    (("vertical_error_px", "median"), "0.1", r"field 'vertical_error_px\.median': expected a number"),
    (("pairs",), {"0": {}}, r"field 'pairs': expected a list"),
    (("pairs", 0), "left.png", r"field 'pairs\[0\]': expected an object describing one image pair"),
    (("pairs", 0, "left"), DELETE, r"missing field 'pairs\[0\]\.left'"),
    (("pairs", 1, "right"), 7, r"field 'pairs\[1\]\.right': expected a string, got 7"),
    (("pairs", 0, "used"), "yes", r"field 'pairs\[0\]\.used': expected true or false"),
    (("pairs", 0, "rms_px"), "0.2", r"field 'pairs\[0\]\.rms_px': expected a number"),
    (("pairs", 0, "right_from_left", "t"), [1.0, 2.0], r"field 'pairs\[0\]\.right_from_left\.t': has 2 entries"),
    (("pairs", 0, "n_points"), -3, r"field 'pairs\[0\]\.n_points': must be at least 0"),
    (("depth_uncertainty",), None, r"field 'depth_uncertainty': expected a list"),
    (("depth_uncertainty", 1), [2.0, 0.01], r"field 'depth_uncertainty\[1\]': expected \{'range_m'"),
    (("depth_uncertainty", 0, "sigma_m"), DELETE, r"missing field 'depth_uncertainty\[0\]\.sigma_m'"),
    (("depth_uncertainty", 0, "range_m"), "2m", r"field 'depth_uncertainty\[0\]\.range_m': expected a number"),
    (("baseline_std_m",), DELETE, r"missing field 'baseline_std_m'"),
    (("disparity_sigma_px",), [0.25], r"field 'disparity_sigma_px': expected a number"),
    (("verdict",), "excellent", r"field 'verdict': unknown verdict 'excellent'; expected one of good, usable, poor"),
    (("verdict",), 1, r"field 'verdict': expected a string, got 1"),
    (("reasons",), "none", r"field 'reasons': expected a list"),
    (("reasons", 0, "severity"), "fatal", r"field 'reasons\[0\]\.severity': unknown severity 'fatal'"),
    (("intrinsics_mode",), 3, r"field 'intrinsics_mode': expected a string, got 3"),
    (("pose_spread_m",), "1mm", r"field 'pose_spread_m': expected a number"),
]


@pytest.mark.parametrize(("keys", "value", "match"), RIG_ERRORS)
def test_load_rig_file_names_what_is_wrong(tmp_path, calibration, keys, value, match):
    text = json.dumps(edited(rig_to_dict(calibration), keys, value))
    message = refusal(open_rig, tmp_path / "broken_rig.json", text, match)
    assert message.startswith("rig file ") and "broken_rig.json" in message


def test_rectification_of_another_rig_is_refused(tmp_path, calibration):
    """P2 and Q agree with each other but give a different baseline from right_from_left (mm, not m)."""
    data = edited(rig_to_dict(calibration), ("rectification", "P2"), scaled_last_column(1000.0))
    data = edited(data, ("rectification", "Q", 3), lambda row: [v / 1000.0 for v in row])
    path = tmp_path / "rig.json"
    path.write_text(json.dumps(data))
    with pytest.raises(FileFormatError, match=r"field 'rectification\.P2': gives a baseline of 120\.3.* m but "
                                              r"\|right_from_left\.t\| is 0\.120.* m; the rectification belongs"):
        open_rig(path)
def test_load_rig_reads_only_the_rig(tmp_path, calibration):
    """A record a newer release wrote differently does not stop the rig from loading."""
    path = tmp_path / "rig.json"
    path.write_text(json.dumps(edited(rig_to_dict(calibration), ("verdict",), "excellent")))
    assert_rig_equal(load_rig(path), calibration.rig)
    with pytest.raises(FileFormatError, match="unknown verdict"):
        load_stereo_calibration(path)


def test_rig_from_dict_refuses_non_objects():
    with pytest.raises(FileFormatError, match=r"^test: expected a JSON object with the rig's fields, got list"):
        rig_from_dict([1, 2], where="test")


def test_camera_file_and_rig_file_say_which_they_are(tmp_path, calibration):
    camera_json = save_camera(tmp_path / "camera.json", calibration.rig.left)
    rig_json = save_rig(tmp_path / "rig.json", calibration)
    with pytest.raises(FileFormatError, match=r"this is a camera file .* not a stereo rig file.*"
                                              r"`epipolar calibrate-stereo` or `epipolar import-rig` makes one"):
        load_rig(camera_json)
    with pytest.raises(FileFormatError, match=r"this is a stereo rig file .* not a camera file.* under 'left' "
                                              r"and 'right'"):
        load_camera(rig_json)


@pytest.mark.parametrize(("text", "match"), [
    ("", r"the file is empty"),
    ("[1, 2]", r"expected a JSON object with the rig's fields, got a list"),
    ('{"format": "epipolar.rig/1", "left": ', r"not valid JSON \(line 1"),
    ("%YAML:1.0\n---\nM1: !!opencv-matrix\n", r"not valid JSON .* `epipolar import-rig --format opencv`"),
    ("cam0=[1 0 1; 0 1 1; 0 0 1]\n", r"not valid JSON .* Middlebury calib\.txt: .*--format middlebury`"),
    ("P0: 1 0 0 0 0 1 0 0 0 0 1 0\n", r"not valid JSON .* KITTI calib\.txt: .*--format kitti`"),
    ('{"M1": [1, 0, 0]}', (r"no 'format' field .* looks like an OpenCV or ROS calibration: import it with "
                          r"`epipolar import-rig`")),
])
def test_load_rig_refuses_files_that_are_not_rig_files(tmp_path, text, match):
    path = tmp_path / "rig.json"
    path.write_text(text)
    with pytest.raises(FileFormatError, match=match):
        open_rig(path)
def test_missing_rig_file_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match=r"rig file '.*nope\.json': no such file"):
        load_rig(tmp_path / "nope.json")


# --- OpenCV stereo YAML ---------------------------------------------------------------------------------
def test_opencv_stereo_export_reads_in_opencv(tmp_path, calibration):
    path = export_opencv_stereo(tmp_path / "stereo.yaml", calibration)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        rig, rect = calibration.rig, calibration.rectification
        expected = {"M1": rig.left.K, "D1": rig.left.dist.reshape(1, -1), "M2": rig.right.K,
                    "D2": rig.right.dist.reshape(1, -1), "R": rig.right_from_left.R,
                    "T": rig.right_from_left.t.reshape(3, 1), "E": rig.E, "F": rig.F, "R1": rect.R1, "R2": rect.R2,
                    "P1": rect.P1, "P2": rect.P2, "Q": rect.Q}
        for key, value in expected.items():
            assert_allclose(fs.getNode(key).mat(), value, err_msg=key, **EXACT)
        assert fs.getNode("T_unit").string() == "m"
        assert (int(fs.getNode("image_width").real()), int(fs.getNode("image_height").real())) == SIZE.cv
        assert fs.getNode("distortion_model1").string() == "standard"
        assert_allclose(fs.getNode("rms_px").real(), calibration.rms_px, **EXACT)
    finally:
        fs.release()
    assert "# T, the translations in P1/P2 and Q are in metres (T_unit)" in path.read_text()


@pytest.mark.parametrize("model", [LensModel.STANDARD, LensModel.RATIONAL, LensModel.TILTED, LensModel.FISHEYE])
@pytest.mark.parametrize("vertical", [False, True])
def test_opencv_stereo_round_trip(tmp_path, model, vertical):
    rig = make_rig(model, vertical=vertical)
    rect = rectify_calibrated(rig, alpha=0.25)
    loaded_rig, loaded_rect = import_opencv_stereo(export_opencv_stereo(tmp_path / "s.yaml", rig, rectification=rect))
    assert_rig_equal(loaded_rig, rig)
    assert_rectification_equal(loaded_rect, rect)


def test_opencv_stereo_export_of_a_rig_without_rectification_computes_bouguet(tmp_path):
    rig = make_rig()
    _, rect = import_opencv_stereo(export_opencv_stereo(tmp_path / "s.yaml", rig))
    assert_rectification_equal(rect, rectify_calibrated(rig))


def test_opencv_export_then_import_through_the_rig_file_is_unchanged(tmp_path, calibration):
    rig, rect = import_opencv_stereo(export_opencv_stereo(tmp_path / "s.yaml", calibration))
    setup = open_rig(save_rig(tmp_path / "rig.json", rig, rectification=rect))
    rig2, rect2 = setup.rig, setup.stored_rectification
    assert_rig_equal(rig2, calibration.rig)
    assert_rectification_equal(rect2, calibration.rectification)


def cv_number(v: float) -> str:
    if math.isnan(v):
        return ".Nan"
    return repr(v) if math.isfinite(v) else ("-.Inf" if v < 0 else ".Inf")  # OpenCV's spelling


def cv_matrix(a) -> str:
    a = np.atleast_2d(np.asarray(a, dtype=np.float64))
    data = ", ".join(cv_number(float(v)) for v in a.ravel())
    return f"!!opencv-matrix\n   rows: {a.shape[0]}\n   cols: {a.shape[1]}\n   dt: d\n   data: [ {data} ]\n"


def cv_text(parts: dict) -> str:
    """FileStorage YAML from {key: array or scalar}, in the layout of OpenCV's stereo_calib sample."""
    lines = ["%YAML:1.0", "---"]
    for key, value in parts.items():
        lines.append(f"{key}: {cv_matrix(value).rstrip()}" if isinstance(value, np.ndarray) else f"{key}: {value}")
    return "\n".join(lines) + "\n"


MM_RIG = make_rig()
MM_T = MM_RIG.right_from_left.t * 1000.0  # the same rig, calibrated with the square size in millimetres
_MM_RECT = rectify_calibrated(dataclasses.replace(MM_RIG, right_from_left=Pose(MM_RIG.right_from_left.R, MM_T)))
MM_PARTS = {
    "M1": MM_RIG.left.K, "D1": MM_RIG.left.dist.reshape(1, 5), "M2": MM_RIG.right.K,
    "D2": MM_RIG.right.dist.reshape(1, 5), "R": MM_RIG.right_from_left.R, "T": MM_T.reshape(3, 1),
    "R1": _MM_RECT.R1, "R2": _MM_RECT.R2, "P1": _MM_RECT.P1, "P2": _MM_RECT.P2, "Q": _MM_RECT.Q,
}


def test_opencv_import_scales_t_p2_and_q_to_metres(tmp_path):
    """T in mm with --unit mm gives the metre rig; P2's translation and Q's depth come out in metres."""
    path = write_file(tmp_path, "stereo.yml", cv_text(MM_PARTS))
    rig, rect = import_opencv_stereo(path, image_size=SIZE, unit_m=0.001)
    assert_allclose(rig.right_from_left.t, MM_RIG.right_from_left.t, **ULPS)
    metres = rectify_calibrated(MM_RIG)
    # stereoRectify on T in mm and on T in m differ by rounding only
    assert_allclose(rect.P2, metres.P2, rtol=1e-12, atol=1e-9)
    assert_allclose(rect.Q, metres.Q, rtol=1e-12, atol=1e-9)
    assert_allclose(rect.baseline_m, rig.baseline_m, rtol=1e-12)
    _, _, Z, W = rect.Q @ [700.0, 400.0, 50.0, 1.0]
    assert_allclose(Z / W, rect.focal_px * rig.baseline_m / 50.0, rtol=1e-12)
    # no ROI, alpha or method in the file: the whole image, alpha unknown, Bouguet
    assert rect.roi_left == rect.roi_right == (0, 0, *SIZE.cv)
    assert math.isnan(rect.alpha) and rect.method is RectifyMethod.BOUGUET and not rect.vertical


def test_opencv_import_without_rectification(tmp_path):
    parts = {k: v for k, v in MM_PARTS.items() if k not in ("R1", "R2", "P1", "P2", "Q")}
    rig, rect = import_opencv_stereo(write_file(tmp_path, "s.yml", cv_text(parts)), image_size=SIZE, unit_m=0.001)
    assert rect is None and rig.left.model is LensModel.STANDARD


def test_opencv_import_trims_zero_coefficients_to_the_smallest_model(tmp_path):
    """OpenCV's stereo_calib writes a rational model as 14 coefficients whose s1..tau_y are 0."""
    rational = np.array(DIST[LensModel.RATIONAL][0])
    parts = MM_PARTS | {"D1": np.concatenate([rational, np.zeros(6)]).reshape(1, 14),
                        "D2": np.concatenate([rational[:5], np.zeros(9)]).reshape(1, 14)}
    rig, _ = import_opencv_stereo(write_file(tmp_path, "s.yml", cv_text(parts)), image_size=SIZE, unit_m=0.001)
    assert rig.left.model is LensModel.RATIONAL and rig.right.model is LensModel.STANDARD
    assert_allclose(rig.left.dist, rational, **EXACT)


def test_opencv_import_two_files_and_model(tmp_path):
    intrinsics = {k: MM_PARTS[k] for k in ("M1", "D1", "M2", "D2")}
    intrinsics |= {"D1": np.array(DIST[LensModel.FISHEYE][0]).reshape(1, 4),
                   "D2": np.array(DIST[LensModel.FISHEYE][1]).reshape(1, 4)}
    extrinsics = {k: MM_PARTS[k] for k in ("R", "T")}
    intr = write_file(tmp_path, "intrinsics.yml", cv_text(intrinsics | {"image_width": 1280, "image_height": 720}))
    extr = write_file(tmp_path, "extrinsics.yml", cv_text(extrinsics))
    rig, rect = import_opencv_stereo(extr, intrinsics=intr, unit_m=0.001, model=LensModel.FISHEYE)
    assert rig.left.model is rig.right.model is LensModel.FISHEYE and rig.left.image_size == SIZE
    assert rect is None
    with pytest.raises(InputError, match=r"'D1' has 4 distortion coefficients, either a fisheye .* --model fisheye"):
        import_opencv_stereo(extr, intrinsics=intr, unit_m=0.001)


def test_opencv_import_of_opencv_stereo_calib_output(tmp_path):
    """The OpenCV sample's own stereo_calib output: T counted in 1.0 'squares'."""
    ref = data_dir("opencv_stereo_sample") / "reference_outputs_dparksports"
    # say the squares were 25 mm
    rig, rect = import_opencv_stereo(ref / "extrinsics.yml", intrinsics=ref / "intrinsics.yml",
                                     image_size=ImageSize(640, 480), unit_m=0.025)
    # SOURCES.md: T = [-3.34271, 0.04683, 0.00365] squares; M1 fx = 533.988
    assert_allclose(rig.right_from_left.t, np.array([-3.34271, 0.04683, 0.00365]) * 0.025, rtol=1e-4, atol=1e-7)
    assert_allclose(rig.left.fx, 533.988, atol=1e-3)
    assert rig.left.model is rig.right.model is LensModel.RATIONAL
    assert_allclose(rect.baseline_m, rig.baseline_m, rtol=1e-9)
    _, _, Z, W = rect.Q @ [320.0, 240.0, 20.0, 1.0]
    assert_allclose(Z / W, rect.focal_px * rig.baseline_m / 20.0, rtol=1e-9)


def replaced(**changes) -> str:
    parts = dict(MM_PARTS)
    for key, value in changes.items():
        if value is DELETE:
            del parts[key]
        else:
            parts[key] = value
    return cv_text(parts)


SIZE_LINES = {"image_width": 1280, "image_height": 720}
OPENCV_ERRORS = [
    (replaced(R=DELETE), {}, FileFormatError, r"no 'R'; a stereo file holds R and T \(right_from_left\)"),
    ("%YAML:1.0\n---\ncamera_matrix: " + cv_matrix(np.array(K_LEFT)), {}, FileFormatError,
     r"no 'R'.* this looks like a single camera: import it with `epipolar import-camera`"),
    (replaced(R=2 * np.eye(3)), {}, FileFormatError, r"'R' is not a rotation matrix"),
    (replaced(T=np.zeros((3, 1))), {}, FileFormatError, r"'T' is zero"),
    (replaced(T=np.ones((1, 2))), {}, FileFormatError, r"'T' must be 3x1, got 2 numbers"),
    (replaced(T=np.array([[1.0], [np.inf], [0.0]])), {}, FileFormatError, r"'T' contains NaN or infinite"),
    (replaced(M1=DELETE), {}, FileFormatError, (r"no M1; looked for M1, K1, cameraMatrix1.* pass the intrinsics "
                                               r"file with --intrinsics")),
    (replaced(D2=DELETE), {}, FileFormatError, r"no D2; looked for D2, distCoeffs2, dist2"),
    (replaced(M2=np.array([[-1.0, 0, 1], [0, 1.0, 1], [0, 0, 1.0]])), {}, FileFormatError,
     r"field 'M2': the focal length fx must be positive"),
    (replaced(D1=np.ones((1, 6))), {}, FileFormatError, r"'D1' has 6 coefficients; OpenCV's models have 4"),
    (replaced(D1=np.array([[0.1, np.nan, 0, 0, 0]])), {}, FileFormatError, r"'D1' contains NaN or infinite"),
    (replaced(), {"model": LensModel.FISHEYE}, InputError, (r"you asked for the fisheye model, which has 4 "
                                                           r"distortion coefficients .* but the file has 5")),
    (replaced(R2=DELETE, Q=DELETE), {}, FileFormatError, (r"has R1, P1, P2 but not R2, Q; a rectification needs "
                                                         r"all of R1 R2 P1 P2 Q")),
    (replaced(R1=2 * np.eye(3)), {}, FileFormatError, r"'R1' is not a rotation matrix"),
    (replaced(P2=np.eye(3)), {}, FileFormatError, r"'P2' must be 3x4, got 9 numbers"),
    (replaced(Q=_MM_RECT.Q * [[1], [1], [1], [2]]), {}, FileFormatError, (r"field 'Q': gives a baseline of 60\.1.* "
                                                                         r"\(1/Q\[3, 2\]\) but P2 gives 120\.3")),
    (replaced(P2=_MM_RECT.P2 * [1, 1, 1, 1e-3], Q=_MM_RECT.Q * [[1], [1], [1], [1e3]]), {}, FileFormatError,
     r"field 'P2': gives a baseline of 0\.120.* m but \|T\| is 120\.3.* m"),
    (replaced(rectification_method="magic"), {}, FileFormatError, r"'rectification_method' is 'magic'"),
    (replaced(roi1=np.array([[0.0, 0.0, 10.5, 4.0]])), {}, FileFormatError, (r"'roi1' must be 4 non-negative "
                                                                             r"integers")),
    (replaced(vertical=0.5), {}, FileFormatError, r"'vertical' must be an integer"),
    (replaced(rectification_alpha="all"), {}, FileFormatError, r"'rectification_alpha' must be a number"),
    (replaced(rectified_image_width=0), {}, FileFormatError, r"'rectified_image_width/height': .* positive"),
    (replaced(), {"image_size": None}, InputError, r"the file gives no image size .* pass it with --image-size WxH"),
    (replaced(**SIZE_LINES), {"image_size": ImageSize(640, 480)}, InputError,
     r"the file says the image size is 1280x720 but 640x480 was given; .* \(leave --image-size out\)"),
    (replaced(T_unit="parsec"), {}, FileFormatError, r"'T_unit' is 'parsec'; expected m, cm, mm"),
    (replaced(T_unit="m"), {}, InputError, (r"the file says T is in m \(1 m\) but a unit of 0\.001 m was given; "
                                           r"leave --unit out")),
    (replaced(), {"unit_m": 0}, InputError, r"unit_m: expected a positive number of metres"),
    (replaced(), {"unit_m": "mm"}, InputError, r"unit_m: expected a positive number of metres .* got 'mm'"),
    (replaced(format="epipolar.rig/1"), {}, FileFormatError, (r"this is already an epipolar file .* export it with "
                                                             r"`epipolar export-rig`")),
    ("{ not: [ yaml", {}, FileFormatError, r"OpenCV cannot read it as FileStorage"),
]


@pytest.mark.parametrize(("text", "kwargs", "error", "match"), OPENCV_ERRORS)
def test_opencv_import_errors(tmp_path, text, kwargs, error, match):
    path = write_file(tmp_path, "stereo.yml", text)
    with pytest.raises(error, match=match) as info:
        import_opencv_stereo(path, **({"image_size": SIZE, "unit_m": 0.001} | kwargs))
    if error is FileFormatError and "unit_m" not in kwargs:
        assert "stereo.yml" in str(info.value)


def test_opencv_import_intrinsics_file_disagrees_on_size(tmp_path):
    intr = write_file(tmp_path, "intrinsics.yml", cv_text({k: MM_PARTS[k] for k in ("M1", "D1", "M2", "D2")}
                                                     | {"image_width": 640, "image_height": 480}))
    extr = write_file(tmp_path, "extrinsics.yml", cv_text({"R": MM_PARTS["R"], "T": MM_PARTS["T"]} | SIZE_LINES))
    with pytest.raises(FileFormatError, match=r"extrinsics\.yml'.* says the image size is 1280x720 but OpenCV "
                                              r"intrinsics file '.*intrinsics\.yml' says 640x480"):
        import_opencv_stereo(extr, intrinsics=intr, unit_m=0.001)


def test_opencv_import_missing_files(tmp_path):
    with pytest.raises(InputError, match=r"OpenCV stereo file '.*nope\.yml': no such file"):
        import_opencv_stereo(tmp_path / "nope.yml", image_size=SIZE)
    extr = write_file(tmp_path, "extrinsics.yml", cv_text({"R": MM_PARTS["R"], "T": MM_PARTS["T"]}))
    with pytest.raises(InputError, match=r"OpenCV intrinsics file '.*intr\.yml': no such file"):
        import_opencv_stereo(extr, intrinsics=tmp_path / "intr.yml", image_size=SIZE)


def test_stereo_exports_refuse_cameras_of_different_sizes(tmp_path):
    rig = make_rig()
    rig = dataclasses.replace(rig, right=CameraModel(ImageSize(640, 360), rig.right.model, rig.right.K, rig.right.dist))
    with pytest.raises(InputError, match=r"the rig's cameras have different image sizes "
                                         r"\(left 1280x720, right 640x360\)"):
        export_opencv_stereo(tmp_path / "s.yaml", rig)
    with pytest.raises(InputError, match=r"rig: expected a StereoRig or a StereoCalibration"):
        export_ros_stereo(tmp_path / "ros", rig.left)


# --- ROS camera_info pair ---------------------------------------------------------------------------
def test_ros_stereo_export(tmp_path, calibration):
    left_path, right_path = export_ros_stereo(tmp_path / "ros", calibration)
    assert (left_path, right_path) == (tmp_path / "ros" / "left.yaml", tmp_path / "ros" / "right.yaml")
    rig, rect = calibration.rig, calibration.rectification
    for path, camera, R, P, name in ((left_path, rig.left, rect.R1, rect.P1, "left"),
                                     (right_path, rig.right, rect.R2, rect.P2, "right")):
        data = yaml.safe_load(path.read_text())
        assert data["camera_name"] == name and data["distortion_model"] == "plumb_bob"
        assert (data["image_width"], data["image_height"]) == SIZE.cv
        assert_allclose(np.reshape(data["camera_matrix"]["data"], (3, 3)), camera.K, **EXACT)
        assert_allclose(np.reshape(data["rectification_matrix"]["data"], (3, 3)), R, **EXACT)
        assert (data["projection_matrix"]["rows"], data["projection_matrix"]["cols"]) == (3, 4)
        assert_allclose(np.reshape(data["projection_matrix"]["data"], (3, 4)), P, **EXACT)
        assert_camera_equal(import_ros_yaml(path), camera)  # the raw camera comes back
    P2 = np.reshape(yaml.safe_load(right_path.read_text())["projection_matrix"]["data"], (3, 4))
    # ROS: Tx = P[0, 3] = -fx' * B, B in metres
    assert_allclose(P2[0, 3], -P2[0, 0] * rig.baseline_m, rtol=1e-12)


def test_ros_stereo_export_of_a_fisheye_rig_with_names(tmp_path):
    rig = make_rig(LensModel.FISHEYE)
    left_path, right_path = export_ros_stereo(tmp_path, rig, camera_names=("cam_l", "cam_r"))
    assert left_path.name == "cam_l.yaml" and yaml.safe_load(right_path.read_text())["camera_name"] == "cam_r"
    assert yaml.safe_load(left_path.read_text())["distortion_model"] == "equidistant"


def test_ros_stereo_export_errors(tmp_path):
    with pytest.raises(InputError, match=r"ROS camera_info has no distortion model for the left camera's tilted "
                                         r"model .* --format opencv"):
        export_ros_stereo(tmp_path, make_rig(LensModel.TILTED))
    with pytest.raises(InputError, match=r"this rig is vertical, and ROS stereo .* only describes horizontal rigs"):
        export_ros_stereo(tmp_path, make_rig(vertical=True))
    rig = make_rig()
    with pytest.raises(InputError, match=r"the rectified images are 640x360 but the cameras' are 1280x720; ROS "
                                         r"rectifies to the raw image size"):
        export_ros_stereo(tmp_path, rig, rectification=rectify_calibrated(rig, image_size=ImageSize(640, 360)))
    hartley = dataclasses.replace(rectify_calibrated(rig), method=RectifyMethod.HARTLEY, Q=np.full((4, 4), np.nan))
    with pytest.raises(InputError, match=r"the rectification is hartley's, which has no metric baseline"):
        export_ros_stereo(tmp_path, rig, rectification=hartley)
    for names in (("left", "left"), ("left",), ("", "right"), ("a/b", "c"), "left,right"):
        with pytest.raises(InputError, match=r"camera_names must be two different non-empty names without '/'"):
            export_ros_stereo(tmp_path, rig, camera_names=names)
    a_file = write_file(tmp_path, "ros", "")
    with pytest.raises(InputError, match=r"'.*ros' is a file; give a folder for left\.yaml and right\.yaml"):
        export_ros_stereo(a_file, rig)


# --- Kalibr camchain ---------------------------------------------------------------------------------
def test_kalibr_camchain_fields(tmp_path):
    rig = make_rig()
    path = export_kalibr_camchain(tmp_path / "camchain.yaml", rig, drop_k3=True)
    data = yaml.safe_load(path.read_text())
    assert list(data) == ["cam0", "cam1"] and "T_cn_cnm1" not in data["cam0"]
    for key, camera in (("cam0", rig.left), ("cam1", rig.right)):
        cam = data[key]
        assert cam["camera_model"] == "pinhole" and cam["distortion_model"] == "radtan"
        assert_allclose(cam["intrinsics"], [camera.fx, camera.fy, camera.cx, camera.cy], **EXACT)
        assert_allclose(cam["distortion_coeffs"], camera.dist[:4], **EXACT)
        assert cam["resolution"] == [1280, 720]
    assert data["cam0"]["rostopic"] == "/cam0/image_raw" and data["cam1"]["cam_overlaps"] == [0]
    T = np.array(data["cam1"]["T_cn_cnm1"])
    assert T.shape == (4, 4)
    assert_allclose(T[:3, :3], rig.right_from_left.R, **EXACT)
    assert_allclose(T[:3, 3], rig.right_from_left.t, **EXACT)  # metres
    assert_allclose(T[3], [0, 0, 0, 1], **EXACT)


def test_kalibr_fisheye_is_equidistant(tmp_path):
    rig = make_rig(LensModel.FISHEYE)
    data = yaml.safe_load(export_kalibr_camchain(tmp_path / "c.yaml", rig).read_text())
    assert data["cam1"]["distortion_model"] == "equidistant"
    assert_allclose(data["cam1"]["distortion_coeffs"], rig.right.dist, **EXACT)


def test_kalibr_standard_without_k3_needs_no_flag(tmp_path):
    rig = make_rig()
    left = CameraModel(SIZE, LensModel.STANDARD, rig.left.K, [*rig.left.dist[:4], 0.0])
    right = CameraModel(SIZE, LensModel.STANDARD, rig.right.K, [*rig.right.dist[:4], 0.0])
    path = export_kalibr_camchain(tmp_path / "c.yaml", dataclasses.replace(rig, left=left, right=right))
    assert len(yaml.safe_load(path.read_text())["cam0"]["distortion_coeffs"]) == 4


def test_kalibr_errors(tmp_path):
    with pytest.raises(InputError, match=r"Kalibr's radtan model has 4 coefficients \(k1 k2 p1 p2\) but the left "
                                         r"camera has k3 = -0\.0132; leaving it out moves the image border by up to "
                                         r"[0-9.]+ px\. Pass --drop-k3"):
        export_kalibr_camchain(tmp_path / "c.yaml", make_rig())
    assert not (tmp_path / "c.yaml").exists()
    with pytest.raises(InputError, match=r"Kalibr has no distortion model for the left camera's rational model"):
        export_kalibr_camchain(tmp_path / "c.yaml", make_rig(LensModel.RATIONAL))
    rig = make_rig(LensModel.FISHEYE)
    K = rig.right.K.copy()
    K[0, 1] = 0.5
    with pytest.raises(InputError, match=r"the right camera has skew 0\.5, which Kalibr's pinhole intrinsics"):
        export_kalibr_camchain(tmp_path / "c.yaml", dataclasses.replace(rig, right=CameraModel(SIZE, "fisheye", K,
                                                                                                rig.right.dist)))
    with pytest.raises(InputError, match=r"Kalibr topics: expected 2 non-empty topic names"):
        export_kalibr_camchain(tmp_path / "c.yaml", rig, rostopics=("/cam0", ""))
    with pytest.raises(InputError, match=r"rig: expected a StereoRig"):
        export_kalibr_camchain(tmp_path / "c.yaml", "rig.json")


# --- Middlebury --------------------------------------------------------------------------------------
MIDDLEBURY = {  # SOURCES.md: f, baseline (mm), doffs of the quarter-resolution 2014 scenes
    "Adirondack-2014Q": (1038.018, 176.252, 53.271, ImageSize(718, 496)),
    "Motorcycle-2014Q": (999.421, 193.001, 32.778, ImageSize(741, 497)),
    "Pipes-2014Q": (989.886, 236.922, 19.331, ImageSize(735, 485)),
}


def assert_depth_is_middlebury_formula(rect: Rectification, f: float, baseline_m: float, doffs: float) -> None:
    """Q·[x, y, d, 1] gives Z = f·B/(d + doffs), and X, Y by the pinhole of the left image."""
    cx, cy = rect.P1[0, 2], rect.P1[1, 2]
    for x, y, d in ((100.0, 50.0, 10.0), (400.5, 300.25, 37.5), (cx, cy, 64.0)):
        X, Y, Z, W = rect.Q @ [x, y, d, 1.0]
        Z_expected = f * baseline_m / (d + doffs)
        assert_allclose(Z / W, Z_expected, **ULPS)
        assert_allclose([X / W, Y / W], [(x - cx) * Z_expected / f, (y - cy) * Z_expected / f], **ULPS)


@pytest.mark.parametrize("scene", list(MIDDLEBURY))
def test_middlebury_import_of_the_real_calib(scene):
    path = data_dir("middlebury") / scene / "calib.txt"
    if not path.is_file():
        pytest.skip(f"{path} not present")
    f, baseline_mm, doffs, size = MIDDLEBURY[scene]
    rig, rect = import_middlebury(path)
    assert rig.left.image_size == rig.right.image_size == rect.image_size == size
    assert_allclose([rig.left.fx, rig.right.fy], [f, f], **EXACT)
    assert_allclose(rig.right.cx - rig.left.cx, doffs, atol=0.0015)  # three numbers rounded to 3 decimals
    assert_allclose(rig.baseline_m, baseline_mm / 1000, **ULPS)
    assert_allclose(rect.baseline_m, baseline_mm / 1000, **ULPS)
    assert_depth_is_middlebury_formula(rect, f, baseline_mm / 1000, doffs)


SYNTHETIC_MIDDLEBURY = """cam0=[1500.5 0 610.25; 0 1500.5 480.75; 0 0 1]
cam1=[1500.5 0 650.5; 0 1500.5 480.75; 0 0 1]
doffs=40.25
baseline=120.5
width=1280
height=960
ndisp=200
isint=0
vmin=20
vmax=180
"""


def test_middlebury_import_of_a_synthetic_calib(tmp_path):
    rig, rect = import_middlebury(write_file(tmp_path, "calib.txt", SYNTHETIC_MIDDLEBURY))
    assert rig.left.model is LensModel.STANDARD and not np.any(rig.left.dist) and not np.any(rig.right.dist)
    assert_allclose(rig.right_from_left.R, np.eye(3), **EXACT)
    assert_allclose(rig.right_from_left.t, [-0.1205, 0.0, 0.0], **EXACT)
    assert_depth_is_middlebury_formula(rect, 1500.5, 0.1205, 40.25)
    # a point seen by both cameras comes back from its disparity
    point = np.array([[0.31, -0.12, 2.75]])
    left_px = rig.left.project(point)[0]
    right_px = rig.right.project_from(point, rig.right_from_left)[0]
    assert_allclose(left_px[1], right_px[1], **ULPS)  # same row: rectified
    X, Y, Z, W = rect.Q @ [*left_px, left_px[0] - right_px[0], 1.0]
    assert_allclose(np.array([X, Y, Z]) / W, point[0], rtol=1e-12, atol=1e-12)
    # the images are already rectified: rectifying maps every pixel to itself
    px = np.array([[0.0, 0.0], [640.25, 480.5], [1279.0, 959.0]])
    assert_allclose(rectify_points(rig.left, rect.R1, rect.P1, px), px, atol=1e-9)
    assert_allclose(rectify_points(rig.right, rect.R2, rect.P2, px), px, atol=1e-9)
    # and the rig file keeps all of it
    setup = open_rig(save_rig(tmp_path / "rig.json", rig, rectification=rect))
    rig2, rect2 = setup.rig, setup.stored_rectification
    assert_rig_equal(rig2, rig)
    assert_rectification_equal(rect2, rect)


def test_an_imported_data_set_knows_it_is_rectified_and_its_disparity_range(tmp_path):
    """ndisp=200 gives the search 0..199 (Middlebury's allowed bound); without ndisp the tight
    vmin..vmax; without either none. The rig file keeps it, and an old file without it loads."""
    _, rect = import_middlebury(write_file(tmp_path, "calib.txt", SYNTHETIC_MIDDLEBURY))
    assert rect.given and rect.disparity_range_px == (0.0, 199.0)
    _, tight = import_middlebury(write_file(tmp_path, "tight.txt", middlebury_with(ndisp=DELETE)))
    assert tight.disparity_range_px == (20.0, 180.0)
    _, none = import_middlebury(write_file(tmp_path, "none.txt", middlebury_with(ndisp=DELETE, vmin=DELETE)))
    assert none.given and none.disparity_range_px is None
    rig, _ = import_middlebury(tmp_path / "calib.txt")
    path = save_rig(tmp_path / "rig.json", rig, rectification=rect)
    data = json.loads(path.read_text())
    assert data["rectification"]["given"] is True and data["rectification"]["disparity_range_px"] == [0.0, 199.0]
    assert open_rig(path).stored_rectification.disparity_range_px == (0.0, 199.0)
    for key in ("given", "disparity_range_px"):  # a rig file written before these fields
        del data["rectification"][key]
    old = write_file(tmp_path, "old.json", json.dumps(data))
    back = open_rig(old).stored_rectification
    assert not back.given and back.disparity_range_px is None
    data["rectification"]["disparity_range_px"] = [50.0, 10.0]
    with pytest.raises(FileFormatError, match=r"rectification\.disparity_range_px.*needs lowest < highest"):
        open_rig(write_file(tmp_path, "bad.json", json.dumps(data)))
    with pytest.raises(InputError, match=r"disparity_range_px: need finite lowest < highest, got 5 .. 5 px"):
        dataclasses.replace(rect, disparity_range_px=(5, 5))


def lines_with(text: str, separator: str, changes: dict) -> str:
    """``text`` of ``key<separator>value`` lines with some values changed (or, given DELETE, the line removed)."""
    lines = dict(line.split(separator, 1) for line in text.splitlines())
    for key, value in changes.items():
        if value is DELETE:
            del lines[key]
        else:
            lines[key] = value
    return "\n".join(f"{k}{separator}{v}" for k, v in lines.items()) + "\n"


def middlebury_with(**changes) -> str:
    return lines_with(SYNTHETIC_MIDDLEBURY, "=", changes)


@pytest.mark.parametrize(("text", "match"), [
    (middlebury_with(doffs=DELETE), r"missing 'doffs' \(a Middlebury 2014 calib\.txt has cam0, cam1, doffs"),
    (middlebury_with(cam0="1500 0 610; 0 1500 480; 0 0 1"), r"'cam0' must be a matrix \[f 0 cx; 0 f cy; 0 0 1\]"),
    (middlebury_with(cam1="[1500 0 610; 0 1500 480]"), r"'cam1' must be 3x3"),
    (middlebury_with(cam1="[1500 0 610; 0 f 480; 0 0 1]"), r"'cam1' holds something that is not a number"),
    (middlebury_with(cam0="[-1500 0 610; 0 1500 480; 0 0 1]"), r"field 'cam0': the focal length fx must be positive"),
    (middlebury_with(cam1="[1500.5 0 650.5; 0 1500.5 481.75; 0 0 1]"), (r"cam0 and cam1 differ in cy \(480\.75 and "
                                                                      r"481\.75\): the images are not rectified")),
    (middlebury_with(cam0="[1500.5 0.5 610.25; 0 1500.5 480.75; 0 0 1]",
                     cam1="[1500.5 0.5 650.5; 0 1500.5 480.75; 0 0 1]"), r"cam0 or cam1 has skew"),
    (middlebury_with(doffs="41.25"), r"'doffs' is 41\.25 but cam1's cx - cam0's cx is 40\.25"),
    (middlebury_with(baseline="-120.5"), r"'baseline' must be a positive length in millimetres, got -120\.5"),
    (middlebury_with(baseline="12cm"), r"'baseline' is '12cm', not a number"),
    (middlebury_with(baseline="inf"), r"'baseline' is 'inf', not a finite number"),
    (middlebury_with(width="1280.5"), r"'width'/'height': ImageSize\.width: must be a positive integer"),
    (middlebury_with(ndisp="73.5"), r"'ndisp' must be a whole number of disparities, 2 or more, got '73\.5'"),
    (middlebury_with(ndisp="many"), r"'ndisp' is 'many', not a number"),
    (middlebury_with(ndisp=DELETE, vmin="190"), r"'vmin' \(190\) must be below 'vmax' \(180\) disparity"),
    ("P0: 1 0 0 0 0 1 0 0 0 0 1 0\n", r"line 1 is not 'name=value'.*looks like a KITTI calib\.txt: use --format kitti"),
])
def test_middlebury_import_errors(tmp_path, text, match):
    message = refusal(import_middlebury, tmp_path / "calib.txt", text, match)
    assert message.startswith("Middlebury calib file ") and "calib.txt" in message


def test_middlebury_missing_file(tmp_path):
    with pytest.raises(InputError, match=r"Middlebury calib file '.*calib\.txt': no such file"):
        import_middlebury(tmp_path / "calib.txt")


# --- KITTI ----------------------------------------------------------------------------------------------
def kitti_calib() -> Path:
    path = data_dir("kitti_odometry_stereo_chenjiahao") / "calib.txt"
    if not path.is_file():
        pytest.skip(f"{path} not present")
    return path


def test_kitti_import_of_the_real_calib():
    rig, rect = import_kitti(kitti_calib(), image_size=ImageSize(1241, 376))
    # SOURCES.md: colour baseline (P2[0,3] - P3[0,3]) / fx = (45.38225 + 337.2877) / 718.856 ≈ 0.532 m
    assert_allclose(rig.baseline_m, (45.38225 + 337.2877) / 718.856, **ULPS)
    assert abs(rig.baseline_m - 0.532) < 0.0005
    assert_allclose([rig.left.fx, rig.left.fy, rig.left.cx, rig.left.cy], [718.856, 718.856, 607.1928, 185.2157],
                    **EXACT)
    assert_allclose(rect.baseline_m, rig.baseline_m, **ULPS)
    X, Y, Z, W = rect.Q @ [607.1928, 185.2157, 35.9428, 1.0]
    assert_allclose(Z / W, 718.856 * rig.baseline_m / 35.9428, **ULPS)  # about 10.6 m
    assert_allclose([X / W, Y / W], [0.0, 0.0], atol=1e-12)
    assert rect.given and rect.disparity_range_px == (0.0, 192.0)  # KITTI's practical range
    grey, _ = import_kitti(kitti_calib(), cameras="0,1", image_size=ImageSize(1241, 376))
    assert_allclose(grey.baseline_m, 386.1448 / 718.856, **ULPS)  # ≈ 0.537 m


def test_kitti_import_needs_the_image_size():
    with pytest.raises(InputError, match=r"the file gives no image size .* pass it with --image-size WxH "
                                         r"\(1241x376 for odometry sequences 00-02"):
        import_kitti(kitti_calib())


# The layout of KITTI raw's calib_cam_to_cam.txt (drive 2011_09_26), rectified cameras 2 and 3 only.
SYNTHETIC_KITTI_RAW = (
    "calib_time: 09-Jan-2012 13:57:47\n"
    "S_rect_02: 1.242000e+03 3.750000e+02\n"
    "P_rect_02: 7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 1.728540e+02 "
    "2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03\n"
    "S_rect_03: 1.242000e+03 3.750000e+02\n"
    "P_rect_03: 7.215377e+02 0.000000e+00 6.095593e+02 -3.395242e+02 0.000000e+00 7.215377e+02 1.728540e+02 "
    "2.199936e+00 0.000000e+00 0.000000e+00 1.000000e+00 2.729905e-03\n"
)


def test_kitti_import_of_a_raw_cam_to_cam_file(tmp_path):
    """The raw data's calib_cam_to_cam.txt: P_rect_02/03 and the size in S_rect_02."""
    rig, rect = import_kitti(write_file(tmp_path, "calib_cam_to_cam.txt", SYNTHETIC_KITTI_RAW))
    assert rig.left.image_size == rect.image_size == ImageSize(1242, 375)
    assert rect.given and rect.disparity_range_px == (0.0, 192.0)
    assert_allclose(rig.baseline_m, (44.85728 + 339.5242) / 721.5377, **ULPS)
    assert_allclose(rig.right_from_left.t[1:], [0.0, 0.0], **EXACT)  # KITTI's mm of y, z offset are left out
    with pytest.raises(InputError, match=r"S_rect_02 says the image size is 1242x375 but 1241x376 was given"):
        import_kitti(tmp_path / "calib_cam_to_cam.txt", image_size=ImageSize(1241, 376))


def kitti_with(**changes) -> str:
    return lines_with(SYNTHETIC_KITTI_RAW, ": ", changes)


@pytest.mark.parametrize(("text", "kwargs", "error", "match"), [
    (kitti_with(P_rect_03=DELETE), {}, FileFormatError, r"no P3 \(or P_rect_03\) for camera 3"),
    (SYNTHETIC_MIDDLEBURY, {}, FileFormatError, r"no P2 .* a Middlebury calib\.txt: use --format middlebury"),
    (kitti_with(P_rect_02="1 0 0 0 0 1 0 0 0 0 1"), {}, FileFormatError, (r"'P_rect_02' must hold 12 finite numbers, "
                                                                          r"got 11")),
    (kitti_with(P_rect_02="1 0 0 0 0 1 0 0 0 0 1 x"), {}, FileFormatError, r"'P_rect_02' holds something that is not"),
    (kitti_with(P_rect_03="7.2e+02 0 6.1e+02 -3.4e+02 0 7.2e+02 1.7e+02 0 0 0 1 0"), {}, FileFormatError,
     r"P_rect_02 and P_rect_03 have different K"),
    (kitti_with(P_rect_03="-7.2e+02 0 6.1e+02 -3.4e+02 0 7.2e+02 1.7e+02 0 0 0 1 0"), {}, FileFormatError,
     r"field 'P_rect_03': the focal length fx must be positive"),
    (kitti_with(S_rect_02="1242 375.5"), {}, FileFormatError, r"'S_rect_02': ImageSize\.height: must be a positive"),
    (kitti_with(S_rect_02="1242"), {}, FileFormatError, r"'S_rect_02' must hold 2 finite numbers"),
    (SYNTHETIC_KITTI_RAW, {"cameras": "3,2"}, InputError, (r"camera 2 is to the left of camera 3 \(baseline "
                                                          r"-0\.53.* m\); swap them: cameras '2,3'")),
])
def test_kitti_import_errors(tmp_path, text, kwargs, error, match):
    with pytest.raises(error, match=match) as info:
        import_kitti(write_file(tmp_path, "calib.txt", text), **kwargs)
    assert str(info.value).startswith("KITTI calib file ")


@pytest.mark.parametrize("cameras", ["2", "2,2", "4,5", "a,b", (2, 3, 1), 23])
def test_kitti_cameras_must_be_two_of_0_to_3(tmp_path, cameras):
    with pytest.raises(InputError, match=r"cameras: expected two different KITTI cameras LEFT,RIGHT from 0-3"):
        import_kitti(write_file(tmp_path, "calib.txt", SYNTHETIC_KITTI_RAW), cameras=cameras)


def test_kitti_missing_file(tmp_path):
    with pytest.raises(InputError, match=r"KITTI calib file '.*calib\.txt': no such file"):
        import_kitti(tmp_path / "calib.txt", image_size=ImageSize(1241, 376))


# --- CLI ------------------------------------------------------------------------------------------------
def test_cli_import_middlebury_then_export_everything(tmp_path, capsys):
    src = write_file(tmp_path, "calib.txt", SYNTHETIC_MIDDLEBURY)
    rig_json = tmp_path / "rig.json"
    assert main(["import-rig", "--format", "middlebury", str(src), "-o", str(rig_json)]) == 0
    assert f"wrote {rig_json}: baseline 0.1205 m" in capsys.readouterr().out
    setup = open_rig(rig_json)
    rig, rect, calibration = setup.rig, setup.stored_rectification, setup.calibration
    assert calibration is None and rect is not None
    assert_depth_is_middlebury_formula(rect, 1500.5, 0.1205, 40.25)

    assert main(["export-rig", str(rig_json), "--format", "opencv", "-o", str(tmp_path / "stereo.yaml")]) == 0
    rig2, rect2 = import_opencv_stereo(tmp_path / "stereo.yaml")
    assert_rig_equal(rig2, rig)
    # OpenCV's stereo YAML has no field for "the images come rectified" nor for a disparity range
    assert rect.given and rect.disparity_range_px == (0.0, 199.0)
    assert_rectification_equal(rect2, dataclasses.replace(rect, given=False, disparity_range_px=None))
    assert main(["export-rig", str(rig_json), "--format", "ros", "-o", str(tmp_path / "ros")]) == 0
    assert "left.yaml and" in capsys.readouterr().out
    assert_camera_equal(import_ros_yaml(tmp_path / "ros" / "right.yaml"), rig.right)
    assert main(["export-rig", str(rig_json), "--format", "kalibr", "-o", str(tmp_path / "camchain.yaml")]) == 0
    assert yaml.safe_load((tmp_path / "camchain.yaml").read_text())["cam1"]["intrinsics"][2] == 650.5


def test_cli_import_opencv_with_unit_and_image_size(tmp_path):
    src = write_file(tmp_path, "stereo.yml", cv_text(MM_PARTS))
    out = tmp_path / "rig.json"
    assert main(["import-rig", "--format", "opencv", str(src), "--image-size", "1280x720", "--unit", "mm",
                 "-o", str(out)]) == 0
    setup = open_rig(out)
    rig, rect = setup.rig, setup.stored_rectification
    assert_allclose(rig.right_from_left.t, T_RIGHT_FROM_LEFT, **ULPS)
    assert_allclose(rect.baseline_m, rig.baseline_m, rtol=1e-12)
    # a unit may be a length: T counted in 2 mm steps
    assert main(["import-rig", "--format", "opencv", str(src), "--image-size", "1280x720", "--unit", "2mm",
                 "-o", str(out)]) == 0
    assert_allclose(load_rig(out).right_from_left.t, np.array(T_RIGHT_FROM_LEFT) * 2, **ULPS)


def test_cli_import_kitti(tmp_path, capsys):
    src = write_file(tmp_path, "calib.txt", kitti_with(S_rect_02=DELETE, S_rect_03=DELETE))
    out = tmp_path / "rig.json"
    assert main(["import-rig", "--format", "kitti", str(src), "-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: KITTI calib file ") and "--image-size WxH" in err and not out.exists()
    assert main(["import-rig", "--format", "kitti", str(src), "--image-size", "1242x375", "--cameras", "2,3",
                 "-o", str(out)]) == 0
    assert load_rig(out).left.image_size == ImageSize(1242, 375)


def test_cli_export_a_calibration(tmp_path, calibration, capsys):
    rig_json = save_rig(tmp_path / "rig.json", calibration)
    out = tmp_path / "stereo.yaml"
    assert main(["export-rig", str(rig_json), "--format", "opencv", "-o", str(out)]) == 0
    assert "Bouguet's, alpha 0" not in capsys.readouterr().out
    fs = cv2.FileStorage(str(out), cv2.FILE_STORAGE_READ)
    assert_allclose(fs.getNode("rms_px").real(), calibration.rms_px, **EXACT)
    fs.release()
    assert main(["export-rig", str(rig_json), "--format", "kalibr", "-o", str(tmp_path / "c.yaml")]) == 1
    assert "--drop-k3" in capsys.readouterr().err and not (tmp_path / "c.yaml").exists()
    assert main(["export-rig", str(rig_json), "--format", "kalibr", "--drop-k3", "-o", str(tmp_path / "c.yaml")]) == 0


def test_cli_export_a_rig_without_rectification_says_so(tmp_path, capsys):
    rig_json = save_rig(tmp_path / "rig.json", make_rig())
    assert main(["export-rig", str(rig_json), "--format", "ros", "-o", str(tmp_path / "ros")]) == 0
    assert "no rectification in" in capsys.readouterr().out
    P = yaml.safe_load((tmp_path / "ros" / "right.yaml").read_text())["projection_matrix"]["data"]
    assert_allclose(P, rectify_calibrated(make_rig()).P2.ravel(), **EXACT)


def test_cli_errors_exit_1(tmp_path, capsys):
    camera_json = save_camera(tmp_path / "camera.json", make_rig().left)
    assert main(["export-rig", str(camera_json), "--format", "opencv", "-o", str(tmp_path / "s.yaml")]) == 1
    assert "error: rig file " in capsys.readouterr().err
    broken = write_file(tmp_path, "broken_rig.json", '{"format": "epipolar.rig/1", "left": ')
    assert main(["export-rig", str(broken), "--format", "opencv", "-o", str(tmp_path / "s.yaml")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "broken_rig.json" in err and "not valid JSON" in err
    rig_json = save_rig(tmp_path / "rig.json", make_rig(vertical=True))
    assert main(["export-rig", str(rig_json), "--format", "ros", "-o", str(tmp_path / "ros")]) == 1
    assert "only describes horizontal rigs" in capsys.readouterr().err
    assert not (tmp_path / "s.yaml").exists() and not (tmp_path / "ros").exists()


@pytest.mark.parametrize("args", [
    ["import-rig", "--format", "middlebury", "calib.txt", "--unit", "mm", "-o", "rig.json"],
    ["import-rig", "--format", "kitti", "calib.txt", "--intrinsics", "i.yml", "-o", "rig.json"],
    ["import-rig", "--format", "middlebury", "calib.txt", "--image-size", "640x480", "-o", "rig.json"],
    ["import-rig", "--format", "opencv", "calib.txt", "--cameras", "2,3", "-o", "rig.json"],
    ["import-rig", "--format", "opencv", "calib.txt", "--unit", "parsec", "-o", "rig.json"],
    ["import-rig", "--format", "opencv", "calib.txt", "--unit", "5", "-o", "rig.json"],
    ["import-rig", "--format", "matlab", "calib.txt", "-o", "rig.json"],
    ["import-rig", "--format", "middlebury", "calib.txt"],
    ["export-rig", "in_rig.json", "--format", "opencv", "--drop-k3", "-o", "out.yaml"],
    ["export-rig", "in_rig.json", "--format", "colmap", "-o", "out.yaml"],
    ["export-rig", "in_rig.json", "--format", "opencv"],
])
def test_cli_usage_errors(tmp_path, monkeypatch, args):
    monkeypatch.chdir(tmp_path)
    write_file(tmp_path, "calib.txt", SYNTHETIC_MIDDLEBURY)
    save_rig(tmp_path / "in_rig.json", make_rig())
    assert main(args) == 2
    assert not (tmp_path / "out.yaml").exists() and not (tmp_path / "rig.json").exists()


@pytest.mark.parametrize("command", ["import-rig", "export-rig"])
def test_cli_help_teaches_by_example(command, capsys):
    assert main([command, "--help"]) == 0
    out = capsys.readouterr().out
    assert "Examples:" in out and f"  epipolar {command} " in out
