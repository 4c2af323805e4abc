"""A camera, a rig and an array as values (epipolar.open_camera, open_rig, open_array), and the entry
points that take them: images as arrays, paths or ImageReads, and the 3-D point at a raw pixel."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest
from numpy.testing import assert_allclose

import epipolar
from epipolar.calibration.health import HealthMonitor
from epipolar.calibration.setups import (
    CameraSetup,
    StereoSetup,
    array_calibration,
    camera_model,
    camera_setup,
    mono_calibration,
    stereo_setup,
)
from epipolar.core.camera import ImageSize
from epipolar.core.errors import FileFormatError, InputError
from epipolar.depth.disparity import DisparityOptions
from epipolar.depth.settings import DepthSettings, parse_disparities, parse_speckle
from epipolar.depth.stereo_depth import StereoDepth
from epipolar.io.camera_file import save_camera
from epipolar.io.rig_file import load_rig_file, open_rig, same_camera, save_rig
from epipolar.sources.images import ImageRead, as_image, read_image
from epipolar.sources.pairs import read_pair
from epipolar.stereo.hartley import rectify_uncalibrated
from epipolar.stereo.rectification import rectify_calibrated
from epipolar.synth.cameras import demo_rig
from epipolar.synth.scenes import plane_scene
from epipolar.synth.trace import render_scene
from epipolar.tracking.tracker import Tracker

SIZE = ImageSize(320, 240)
PLANE_M = 3.0


@pytest.fixture(scope="module")
def rig():
    return demo_rig(image_size=SIZE)


@pytest.fixture(scope="module")
def plane_pair(rig):
    scene = plane_scene(rig, PLANE_M, feature_px=3.0)
    left = render_scene(rig.left, scene, color=True)
    right = render_scene(rig.right, scene, camera_from_scene=rig.right_from_left, color=True)
    return left, right


# --- the values ---------------------------------------------------------------------------------
def test_a_bare_rig_file_computes_its_rectification_once_when_first_asked(tmp_path, rig):
    path = save_rig(tmp_path / "rig.json", rig)
    setup = open_rig(path)
    assert setup.stored_rectification is None and setup.calibration is None and setup.corrections == ()
    assert "rectification" not in setup.__dict__  # not computed until asked for
    rect = setup.rectification
    assert setup.rectification is rect and rect.has_metric_depth
    assert_allclose(rect.Q, rectify_calibrated(rig).Q)
    assert setup.require_metric() is rect
    assert setup.source == str(path) and setup.image_size == SIZE and setup.baseline_m == rig.baseline_m


def test_a_rig_file_with_its_rectification_keeps_it(tmp_path, rig):
    rect = rectify_calibrated(rig, alpha=1.0)
    setup = open_rig(save_rig(tmp_path / "rig.json", rig, rectification=rect))
    assert setup.stored_rectification is not None and setup.rectification.alpha == 1.0
    left = setup.camera("left")
    assert same_camera(left.camera, rig.left) and left.calibration is None and "left" in left.source


def test_the_metric_check_names_the_file(tmp_path, rig, rng):
    pts = rng.uniform(0, 300, (40, 2))
    hartley = rectify_uncalibrated(pts, pts + [[20.0, 0.0]] + rng.normal(0, 0.1, pts.shape), SIZE)
    path = save_rig(tmp_path / "hartley.json", rig, rectification=hartley)
    setup = open_rig(path)
    assert not setup.has_metric_depth
    with pytest.raises(InputError, match=rf"^{path}: its rectification has no metric Q .* calibrate the rig"):
        setup.require_metric()
    with pytest.raises(InputError, match="no metric Q"):
        StereoDepth(setup)


def test_the_tuple_loader_still_works_with_a_deprecation_warning(tmp_path, rig):
    path = save_rig(tmp_path / "rig.json", rig)
    with pytest.warns(DeprecationWarning, match=r"epipolar\.open_rig"):
        loaded, rect, calibration = load_rig_file(path)
    assert same_camera(loaded.right, rig.right) and rect is None and calibration is None


def test_coercions_take_what_callers_hold_and_refuse_the_rest(rig):
    setup = stereo_setup(rig)
    assert isinstance(setup, StereoSetup) and stereo_setup(setup) is setup
    cam = camera_setup(rig.left)
    assert isinstance(cam, CameraSetup) and camera_setup(cam) is cam and camera_model(cam) is rig.left
    assert mono_calibration(rig.left) is None
    with pytest.raises(InputError, match="rig: expected a StereoRig or a StereoCalibration, got CameraModel"):
        stereo_setup(rig.left)
    with pytest.raises(InputError, match="a: expected a CameraModel or a MonoCalibration, got StereoRig"):
        camera_setup(rig, "a")
    with pytest.raises(InputError, match="array: expected an ArrayCalibration, got str"):
        array_calibration("array.json")
    with pytest.raises(InputError, match="rig: expected a StereoRig, got str"):
        StereoSetup(rig="rig.json")
    with pytest.raises(InputError, match="side: expected 'left' or 'right', got 'middle'"):
        setup.camera("middle")


def test_open_camera_reads_a_camera_file_or_one_side_of_a_rig(tmp_path, rig):
    cam_path = save_camera(tmp_path / "camera.json", rig.left)
    rig_path = save_rig(tmp_path / "rig.json", rig)
    assert same_camera(epipolar.open_camera(cam_path).camera, rig.left)
    assert same_camera(epipolar.open_camera(rig_path, side="right").camera, rig.right)
    with pytest.raises(InputError, match="is a rig file .* left or right"):
        epipolar.open_camera(rig_path)
    with pytest.raises(InputError, match="is a camera file .* leave it out"):
        epipolar.open_camera(cam_path, side="left")
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(FileFormatError):
        epipolar.open_camera(tmp_path / "bad.json")


# --- images as arrays, paths or ImageReads ------------------------------------------------------------
def test_images_come_as_arrays_paths_or_image_reads(tmp_path, plane_pair):
    left, right = plane_pair
    path = tmp_path / "left.png"
    cv2.imwrite(str(path), left)
    assert as_image(left) is left
    assert_allclose(as_image(path), left)
    assert_allclose(as_image(read_image(path, color=True)), left)
    with pytest.raises(InputError, match=r"left image '.*nothing.png': cannot read the file"):
        as_image(str(tmp_path / "nothing.png"), "left image")
    with pytest.raises(InputError, match="image 'x.png': broken"):
        as_image(ImageRead("x.png", None, "broken"))
    with pytest.raises(InputError, match="image: expected an image array, an image file's path or an ImageRead, got int"):
        as_image(3)
    sbs = tmp_path / "sbs.png"
    cv2.imwrite(str(sbs), np.hstack([left, right]))
    a, b = read_pair(sbs, sbs=True)
    assert_allclose(a, left) and assert_allclose(b, right)
    with pytest.raises(InputError, match="give one image"):
        read_pair(sbs, sbs, sbs=True)
    with pytest.raises(InputError, match="give the left and the right image"):
        read_pair(sbs)


def test_depth_takes_a_setup_and_images_as_paths_or_reads(tmp_path, rig, plane_pair):
    left, right = plane_pair
    for name, image in (("l.png", left), ("r.png", right)):
        cv2.imwrite(str(tmp_path / name), image)
    setup = open_rig(save_rig(tmp_path / "rig.json", rig))
    engine = StereoDepth(setup, near_m=1.0, far_m=10.0)
    from_arrays = engine(left, right)
    from_paths = engine(tmp_path / "l.png", str(tmp_path / "r.png"))
    from_reads = engine(read_image(tmp_path / "l.png", color=True), read_image(tmp_path / "r.png", color=True))
    for frame in (from_paths, from_reads):
        assert_allclose(frame.depth_m, from_arrays.depth_m, equal_nan=True)
    monitor = HealthMonitor(setup)
    assert monitor.update(tmp_path / "l.png", tmp_path / "r.png").status in ("ok", "unknown")
    tracker = Tracker(setup)
    assert tracker.update(tmp_path / "l.png", tmp_path / "r.png", 0.0).frame == 0


def test_point_at_a_raw_left_pixel_is_where_the_plane_is(rig, plane_pair):
    left, right = plane_pair
    engine = StereoDepth(rig, near_m=1.0, far_m=10.0)
    frame = engine(left, right)
    rect = engine.rectification
    for u, v in ((160.0, 120.0), (60.5, 200.25), (280.0, 30.0)):
        p = frame.point_at(u, v)
        assert p.measured, p.reason
        ray = rig.left.unproject(np.array([[u, v]]))[0]
        truth = rect.R1 @ (ray * PLANE_M / ray[2])  # the plane at 3 m in the raw left frame, in rect_left
        # SGBM + two refinement steps leave well under 0.5 % of depth on a textured plane at 3 m
        assert_allclose(p.position_m, truth, rtol=5e-3, atol=5e-3)
        assert 0 < p.depth_sigma_m < 0.05 * PLANE_M and p.sigma_m >= p.depth_sigma_m
        assert_allclose(p.sigma_m, np.linalg.norm(p.position_m) / p.z_m * p.depth_sigma_m)
    centre = frame.point_at(159.5, 119.5)
    assert (centre.x_m, centre.y_m, centre.z_m) == tuple(float(c) for c in centre.position_m)


def test_point_at_says_why_there_is_no_point(rig, plane_pair):
    left, right = plane_pair
    frame = StereoDepth(rig, near_m=1.0, far_m=10.0)(left, right)
    outside = frame.point_at(-40.0, -40.0, rectified=True)
    assert not outside.measured and "outside the rectified image" in outside.reason
    assert np.isnan(outside.position_m).all() and np.isnan(outside.sigma_m)
    none = dataclasses.replace(frame, disparity=dataclasses.replace(
        frame.disparity, measured=np.zeros_like(frame.disparity.measured)))
    missing = none.point_at(160, 120)
    assert not missing.measured and "no disparity was measured" in missing.reason
    with pytest.raises(InputError, match="pixel: expected finite coordinates"):
        frame.point_at(float("nan"), 3)


# --- the depth settings, built once -------------------------------------------------------------------
def test_depth_settings_from_keywords(rig):
    s = DepthSettings.from_knobs(preset="fast", range_m=(1.0, 10.0), block_size=7, speckle=(50, 1))
    assert s.disparity.block_size == 7 and s.disparity.speckle_window == 50 and (s.near_m, s.far_m) == (1.0, 10.0)
    assert s.disparity == DisparityOptions.preset("fast", block_size=7, speckle_window=50, speckle_range=1)
    px = DepthSettings.from_knobs(disparities_px=(0, 40))
    assert px.pixels and (px.disparity.min_disparity, px.disparity.num_disparities) == (0, 48)
    engine, choice = DepthSettings().engine(rig)
    assert choice.auto and engine.auto_range and "coarse pass" in choice.source
    with pytest.raises(InputError, match="not both"):
        DepthSettings.from_knobs(range_m=(1.0, 2.0), disparities_px=(0, 16))
    with pytest.raises(InputError, match="unknown matcher settings: colour"):
        DepthSettings.from_knobs(colour=True)
    assert parse_disparities(" 4 .. 80 ") == (4, 80) and parse_speckle("100/2") == (100, 2)
    with pytest.raises(InputError, match="MAX must exceed MIN"):
        parse_disparities("9..3")
    with pytest.raises(InputError, match="expected WINDOW/RANGE"):
        parse_speckle("100")


def test_the_other_image_entry_points_take_paths_and_reads_too(tmp_path, rig, plane_pair):
    from epipolar.depth.disparity import compute_disparity
    from epipolar.detection.detect import detect_board
    from epipolar.detection.types import DetectionStatus
    from epipolar.stereo.rectifier import Rectifier
    from epipolar.stereo.undistort import Undistorter
    from epipolar.targets.board import parse_board

    left, right = plane_pair
    lp, rp = tmp_path / "l.png", tmp_path / "r.png"
    cv2.imwrite(str(lp), left)
    cv2.imwrite(str(rp), right)
    rectifier = Rectifier(rectify_calibrated(rig), rig.left, rig.right)
    for a, b in zip(rectifier(lp, read_image(rp, color=True)), rectifier(left, right), strict=True):
        np.testing.assert_array_equal(a, b)
    options = DisparityOptions.preset("fast")
    np.testing.assert_array_equal(compute_disparity(lp, str(rp), options).disparity,
                                  compute_disparity(left, right, options).disparity)
    np.testing.assert_array_equal(Undistorter(rig.left)(lp), Undistorter(rig.left)(left))
    board = parse_board("chessboard:9x6:25mm")
    found = detect_board(lp, board)
    assert not found.found and found.name == str(lp)  # a plane of texture: no board, said as an outcome
    (tmp_path / "broken.png").write_bytes(b"")
    broken = detect_board(tmp_path / "broken.png", board)
    assert broken.status is DetectionStatus.UNREADABLE and "empty" in broken.reason
