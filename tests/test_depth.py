"""Depth from Q, 3-D points, uncertainty, and the StereoDepth engine against exact synthetic depth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from epipolar.core.camera import ImageSize
from epipolar.core.errors import InputError
from epipolar.core.geometry import Pose
from epipolar.depth.disparity import DisparityOptions, disparity_range
from epipolar.depth.stereo_depth import (
    StereoDepth,
    depth_from_disparity,
    depth_sigma,
    point_cloud,
    points_from_disparity,
)
from epipolar.stereo.hartley import rectify_uncalibrated
from epipolar.stereo.rectification import rectify_calibrated
from epipolar.stereo.rig import StereoRig
from epipolar.synth.cameras import demo_rig
from epipolar.synth.scenes import depth_scene, plane_scene
from epipolar.synth.trace import rectified_depth, rectified_panel_index, render_scene

SIZE = ImageSize(640, 480)


@pytest.fixture(scope="module")
def rig():
    return demo_rig(image_size=SIZE)


@pytest.fixture(scope="module")
def rect(rig):
    return rectify_calibrated(rig)


@pytest.fixture(scope="module")
def scene_pair(rig, rect):
    scene = depth_scene(rig, rect=rect)
    left = render_scene(rig.left, scene, color=True)
    right = render_scene(rig.right, scene, camera_from_scene=rig.right_from_left, color=True)
    return scene, left, right


# --- Q ----------------------------------------------------------------------------------------
def test_q_depth_equals_f_b_over_d(rect, rng):
    d = rng.uniform(2.0, 60.0, (SIZE.height, SIZE.width)).astype(np.float32)
    d[::7, ::5] = np.nan
    z = depth_from_disparity(d, rect)
    expected = rect.focal_px * rect.baseline_m / d
    np.testing.assert_allclose(z, expected, rtol=1e-5, equal_nan=True)
    assert z.dtype == np.float32


def test_points_project_back_to_their_pixels(rect, rng):
    d = np.full((SIZE.height, SIZE.width), np.nan, np.float32)
    ys, xs = rng.integers(0, SIZE.height, 50), rng.integers(0, SIZE.width, 50)
    d[ys, xs] = rng.uniform(3, 50, 50)
    pts = points_from_disparity(d, rect)
    p = pts[ys, xs].astype(np.float64)
    px = (rect.P1 @ np.column_stack([p, np.ones(len(p))]).T).T
    np.testing.assert_allclose(px[:, :2] / px[:, 2:], np.column_stack([xs, ys]), atol=1e-3)
    # ... and through the right camera, at x - d
    pr = (rect.P2 @ np.column_stack([p, np.ones(len(p))]).T).T
    np.testing.assert_allclose(pr[:, 0] / pr[:, 2], xs - d[ys, xs], atol=1e-3)
    assert np.isnan(pts[~np.isfinite(d)]).all()


def test_negative_or_zero_disparity_has_no_depth(rect):
    d = np.zeros((SIZE.height, SIZE.width), np.float32)
    d[0, :3] = [-1.0, 0.0, 2.0]
    z = depth_from_disparity(d, rect)
    assert np.isnan(z[0, 0]) and np.isnan(z[0, 1]) and np.isfinite(z[0, 2])


def test_middlebury_style_q_uses_doffs():
    from epipolar.core.camera import CameraModel
    from epipolar.core.geometry import Pose
    from epipolar.io.rig_file import rig_from_dict, rig_to_dict  # noqa: F401  (the import path is part of the API)
    from epipolar.stereo.rectification import Rectification, RectifyMethod
    from epipolar.stereo.rig import StereoRig

    f, cx0, cx1, cy, doffs, b = 1000.0, 300.0, 340.0, 200.0, 40.0, 0.2
    size = ImageSize(640, 400)
    K0 = np.array([[f, 0, cx0], [0, f, cy], [0, 0, 1.0]])
    K1 = np.array([[f, 0, cx1], [0, f, cy], [0, 0, 1.0]])
    rig = StereoRig(CameraModel(size, "standard", K0, np.zeros(5)), CameraModel(size, "standard", K1, np.zeros(5)),
                    Pose(np.eye(3), np.array([-b, 0, 0])))
    Q = np.array([[1, 0, 0, -cx0], [0, 1, 0, -cy], [0, 0, 0, f], [0, 0, 1 / b, doffs / b]])
    P1 = np.column_stack([K0, np.zeros(3)])
    P2 = np.column_stack([K1, [-f * b, 0, 0]])
    rect = Rectification(method=RectifyMethod.BOUGUET, image_size=size, R1=np.eye(3), R2=np.eye(3), P1=P1, P2=P2, Q=Q)
    d = np.full((400, 640), 10.0, np.float32)
    np.testing.assert_allclose(depth_from_disparity(d, rect), f * b / (10.0 + doffs), rtol=1e-6)
    engine = StereoDepth(rig, rect, options=DisparityOptions(num_disparities=16))
    assert engine.passthrough, "an imported rectified set is not warped again"


def test_depth_refuses_hartley_and_wrong_sizes(rect, rng):
    pts = rng.uniform(0, 600, (40, 2))
    hartley = rectify_uncalibrated(pts, pts + [[20.0, 0.0]] + rng.normal(0, 0.1, pts.shape), SIZE)
    d = np.ones((SIZE.height, SIZE.width), np.float32)
    with pytest.raises(InputError, match="no metric Q"):
        depth_from_disparity(d, hartley)
    with pytest.raises(InputError, match="640x480"):
        depth_from_disparity(np.ones((10, 10), np.float32), rect)
    with pytest.raises(InputError, match="float"):
        depth_from_disparity(np.ones((SIZE.height, SIZE.width), np.int16), rect)


def test_depth_sigma_grows_with_the_square_of_range(rect):
    s1, s10 = depth_sigma(rect, 1.0), depth_sigma(rect, 10.0)
    assert s10 / s1 == pytest.approx(100.0, rel=1e-6)
    assert s1 == pytest.approx(0.25 / (rect.focal_px * rect.baseline_m), rel=1e-6)
    with_cal = depth_sigma(rect, 10.0, calibration_rel_sigma=0.01)
    assert with_cal == pytest.approx(math.hypot(s10, 0.1), rel=1e-6)
    with pytest.raises(InputError, match="non-negative"):
        depth_sigma(rect, 1.0, disparity_sigma_px=-1)


# --- the engine against exact depth ------------------------------------------------------------
def test_depth_per_range_is_within_its_predicted_uncertainty(rig, rect, scene_pair):
    """Each strip of the scene (1..10 m): the median relative error is a small fraction of the
    predicted depth sigma (the bias the refinement removes would be up to 5 % at 10 m),
    and the spread is inside it."""
    scene, left, right = scene_pair
    engine = StereoDepth(rig, rect, near_m=0.8, far_m=20.0)
    frame = engine(left, right)
    truth = rectified_depth(rect, scene)
    panel = rectified_panel_index(rect, scene)
    for i, z in enumerate((1, 2, 3, 4, 5, 6, 7, 8, 9, 10)):
        region = (panel == i) & frame.valid & np.isfinite(truth)
        # keep away from the strip edges (occlusion and window effects)
        region &= np.roll(panel == i, 6, axis=1) & np.roll(panel == i, -6, axis=1)
        assert region.sum() > 1000, f"{z} m: too few measured pixels"
        err = frame.depth_m[region] - truth[region]
        sigma = float(engine.sigma_at(z))
        assert abs(np.median(err)) / z < 0.005, f"{z} m: median relative error {np.median(err) / z:.4%}"
        assert np.sqrt(np.mean(err**2)) < sigma, f"{z} m: RMS error above the predicted {sigma:.3f} m"
    assert frame.depth_m.dtype == np.float32 and frame.sigma_m.shape == frame.depth_m.shape
    assert not frame.valid[~frame.disparity.measured].any(), "filled pixels carry no depth"


def test_plain_sgbm_is_biased_where_ours_is_not(rig, rect):
    """The same plane at 10 m with the refinement off: SGBM's pixel locking shows."""
    scene = plane_scene(rig, 10.0)
    left = render_scene(rig.left, scene)
    right = render_scene(rig.right, scene, camera_from_scene=rig.right_from_left)
    truth = rectified_depth(rect, scene)
    ours = StereoDepth(rig, rect, near_m=5.0, far_m=20.0)(left, right)
    plain = StereoDepth(rig, rect, near_m=5.0, far_m=20.0,
                        options=DisparityOptions.preset("balanced", refine_iterations=0))(left, right)
    rel_ours = np.nanmedian((ours.depth_m - truth) / truth)
    rel_plain = np.nanmedian((plain.depth_m - truth) / truth)
    assert abs(rel_ours) < 0.002 < abs(rel_plain)


def test_point_cloud_clips_and_colours(rig, rect, scene_pair):
    _scene, left, right = scene_pair
    frame = StereoDepth(rig, rect, near_m=0.8, far_m=20.0)(left, right)
    points, colors = point_cloud(frame, near_m=2.5, far_m=6.5)
    assert points.shape[1] == 3 and colors.shape == points.shape and colors.dtype == np.uint8
    assert points[:, 2].min() >= 2.5 and points[:, 2].max() <= 6.5
    # RGB order: the value at a kept pixel is the BGR image reversed
    keep = frame.valid & (frame.depth_m >= 2.5) & (frame.depth_m <= 6.5)
    np.testing.assert_array_equal(colors[0], frame.left_rect[keep][0][::-1])
    with pytest.raises(InputError, match="near < far"):
        point_cloud(frame, near_m=5.0, far_m=1.0)


def test_engine_checks_its_inputs(rig, rect):
    with pytest.raises(InputError, match="both near_m and far_m"):
        StereoDepth(rig, rect, near_m=1.0)
    engine = StereoDepth(rig, rect, near_m=1.0, far_m=10.0)
    with pytest.raises(InputError, match="640x480"):
        engine(np.zeros((240, 320), np.uint8), np.zeros((240, 320), np.uint8))


# --- rigs without parallax ---------------------------------------------------------------------
def test_a_rig_without_baseline_is_refused(rig):
    """Two copies of one camera 2 nm apart (what a calibration of the same images on both sides
    gives): every depth would be micrometres, so the engine refuses it, with or without a range."""
    twin = StereoRig(rig.left, rig.left, Pose(np.eye(3), [-2e-9, 0.0, 0.0]))
    for kwargs in ({}, {"near_m": 1.0, "far_m": 10.0}):
        with pytest.raises(InputError, match=r"cannot measure depth: its baseline times focal length is .* px·m"):
            StereoDepth(twin, **kwargs)


def test_a_range_without_disparity_is_refused(rect):
    # demo rig: f·B = 56 px·m, so 300 m .. 310 m spans 0.006 px
    with pytest.raises(InputError, match=r"working range 300 m .. 310 m spans only 0.006\d* px of disparity"):
        disparity_range(rect, 300.0, 310.0)
    assert disparity_range(rect, 20.0, 60.0)[1] == 16  # 2.8 .. 0.9 px: still a range
