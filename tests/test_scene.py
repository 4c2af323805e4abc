"""Tests of the synthetic depth scenes: exact depth, rectified truth, rendering, files.

The truth is checked three ways: by hand (ray-plane intersections written out here), by
consistency (the rendered right image, shifted by the true disparity, is the left image),
and by use (OpenCV's SGBM on the rectified pair finds the true disparity at every range).
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import json
import math

import cv2
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from epipolar import (
    CameraModel,
    FileFormatError,
    ImageSize,
    InputError,
    LensModel,
    Pose,
)
from epipolar.core.geometry import rotation_about
from epipolar.stereo.rectification import (
    Rectification,
    RectifyMethod,
    rectify_calibrated,
)
from epipolar.stereo.rectifier import Rectifier
from epipolar.stereo.rig import StereoRig
from epipolar.synth.cameras import demo_camera, demo_rig
from epipolar.synth.depth_sets import (
    SyntheticDepthPair,
    load_depth_scene,
    render_stereo_scene,
)
from epipolar.synth.options import RenderOptions
from epipolar.synth.rays import ray_map
from epipolar.synth.scenes import (
    SCENE_FORMAT,
    DepthScene,
    Panel,
    depth_scene,
    feature_for,
    plane_scene,
)
from epipolar.synth.trace import (
    rectified_depth,
    rectified_disparity,
    rectified_panel_index,
    render_scene,
    scene_depth,
    scene_panel_index,
)

SMALL = ImageSize(640, 480)
TINY = ImageSize(320, 240)
RANGES = (1, 2, 3, 4, 5, 6, 7, 8, 9, 10)
NOISY = RenderOptions(supersample=2, noise_sigma=1.0)


@functools.cache
def rig(model: str = "standard", size: ImageSize = SMALL) -> StereoRig:
    return demo_rig(LensModel(model), image_size=size)


@functools.cache
def rect(model: str = "standard", size: ImageSize = SMALL) -> Rectification:
    return rectify_calibrated(rig(model, size))


@functools.cache
def scene(model: str = "standard", size: ImageSize = SMALL) -> DepthScene:
    return depth_scene(rig(model, size))


@functools.cache
def truth(model: str = "standard", size: ImageSize = SMALL) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rectified depth, disparity and panel index of the default scene."""
    return (rectified_depth(rect(model, size), scene(model, size)),
            rectified_disparity(rect(model, size), scene(model, size)),
            rectified_panel_index(rect(model, size), scene(model, size)))


def pinhole(size: ImageSize = TINY) -> CameraModel:
    K = np.array([[300.0, 0.0, (size.width - 1) / 2], [0.0, 300.0, (size.height - 1) / 2], [0.0, 0.0, 1.0]])
    return CameraModel(size, LensModel.STANDARD, K, np.zeros(5))


@pytest.fixture(scope="module")
def rectified_pair() -> tuple[np.ndarray, np.ndarray]:
    """The default scene through the 640x480 demo rig, a little noise, rectified."""
    r = rig()
    left = render_scene(r.left, scene(), options=NOISY, rng=np.random.default_rng(1))
    right = render_scene(r.right, scene(), camera_from_scene=r.right_from_left, options=NOISY,
                         rng=np.random.default_rng(2))
    return Rectifier.from_rig(r, rect())(left, right)


def _panel_masks(index: np.ndarray, n: int, erode_px: int) -> list[np.ndarray]:
    """Each panel's pixels, shrunk by ``erode_px`` on every side (away from its edges)."""
    kernel = np.ones((2 * erode_px + 1, 2 * erode_px + 1), np.uint8)
    return [cv2.erode((index == i).astype(np.uint8), kernel).astype(bool) for i in range(n)]


def _intersect(origin, ray, panel: Panel) -> float:
    """By hand: the ray parameter where origin + lam * ray meets the panel's plane."""
    return float((panel.centre - origin) @ panel.normal / (ray @ panel.normal))


# --- exact depth ------------------------------------------------------------------------------
@pytest.mark.parametrize("z", [0.5, 3.7, 10.0])
def test_plane_depth_through_a_pinhole_camera_is_the_plane_depth(z):
    cam = pinhole()
    depth = scene_depth(cam, plane_scene(cam, z))
    assert depth.shape == TINY.shape and depth.dtype == np.float32
    assert_allclose(depth, z, rtol=1e-6)


@pytest.mark.parametrize("model", ["standard", "rational", "fisheye"])
def test_fronto_parallel_plane_depth_through_distorted_cameras(model):
    cam = demo_camera(model, image_size=TINY)
    depth = scene_depth(cam, plane_scene(cam, 2.5))
    seen = np.isfinite(depth)
    if model == "fisheye":  # outside the image circle, and beyond 80 degrees, nothing
        assert 0.7 < seen.mean() < 0.95
        _, valid = ray_map(cam)
        assert not np.any(seen & ~valid[:-1, :-1] & ~valid[1:, 1:])
    else:
        assert seen.all()
    assert_allclose(depth[seen], 2.5, rtol=1e-6)


def test_depth_of_tilted_plane_and_moved_camera_by_hand(rng):
    cam = demo_camera(image_size=TINY)
    s = plane_scene(cam, 3.0, tilt_deg=30.0, tilt_axis=(0.2, 1.0, 0.1))
    panel = s.panels[0]
    # The camera moved and turned a little: the scene frame is no longer the camera's.
    cam_from_scene = Pose(rotation_about((0.3, -1.0, 0.2), math.radians(4.0)), [0.1, -0.05, 0.3])
    depth = scene_depth(cam, s, camera_from_scene=cam_from_scene)
    px = rng.uniform([0, 0], [TINY.width - 1, TINY.height - 1], size=(25, 2)).round()
    rays_cam = cam.unproject(px)
    origin = cam_from_scene.inverse().t
    for (x, y), ray in zip(px.astype(int), rays_cam, strict=True):
        lam = _intersect(origin, cam_from_scene.R.T @ ray, panel)
        assert_allclose(depth[y, x], lam * ray[2], rtol=2e-6)
    assert np.nanmax(depth) > 1.3 * np.nanmin(depth)  # it is tilted


def test_nearest_panel_wins():
    cam = pinhole()
    far = Panel(centre=(0.0, 0.0, 6.0), width_m=40.0, height_m=40.0, feature_m=0.08, seed=1)
    near = Panel(centre=(0.5, 0.0, 2.0), width_m=1.0, height_m=1.0, feature_m=0.03, seed=2)
    for panels in ((far, near), (near, far)):  # order does not matter
        s = DepthScene(panels)
        depth = scene_depth(cam, s)
        index = scene_panel_index(cam, s)
        # the near panel spans x = 0..1 m at 2 m: columns cx .. cx + 150, rows cy -+ 75
        cx, cy = (TINY.width - 1) / 2, (TINY.height - 1) / 2
        assert depth[round(cy), round(cx) + 75] == pytest.approx(2.0)
        assert depth[round(cy), round(cx) - 10] == pytest.approx(6.0)
        assert depth[5, 5] == pytest.approx(6.0)
        assert panels[int(index[round(cy), round(cx) + 75])] is near
    # The near panel's pixels show its own texture: the same as when rendered alone.
    both = render_scene(cam, DepthScene((far, near)))
    alone = render_scene(cam, DepthScene((near,)))
    inside = cv2.erode((index == 0).astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    assert_array_equal(both[inside], alone[inside])


def test_panels_that_nothing_hits_leave_nan():
    cam = pinhole()
    behind = Panel(centre=(0.0, 0.0, -3.0), width_m=10.0, height_m=10.0, feature_m=0.05)
    aside = Panel(centre=(50.0, 0.0, 1.0), width_m=1.0, height_m=1.0, feature_m=0.05)
    depth = scene_depth(cam, DepthScene((behind, aside)))
    assert np.isnan(depth).all()
    image = render_scene(cam, DepthScene((behind, aside)))
    assert np.all(image == round(RenderOptions().black_level))


# --- rectified truth --------------------------------------------------------------------------
def test_rectified_depth_and_disparity_of_a_plane_by_hand(rng):
    r, rc = rig("standard", TINY), rect("standard", TINY)
    z0 = 4.0
    s = plane_scene(r, z0)  # fronto-parallel to the (raw) left camera
    depth = rectified_depth(rc, s)
    disparity = rectified_disparity(rc, s)
    assert depth.shape == disparity.shape == rc.image_size.shape
    K1_inv = np.linalg.inv(rc.P1[:, :3])
    for x, y in rng.uniform([0, 0], [TINY.width - 1, TINY.height - 1], size=(20, 2)).round().astype(int):
        ray_rect = K1_inv @ [x, y, 1.0]  # z = 1 in the rectified frame
        ray_left = rc.R1.T @ ray_rect
        lam = z0 / ray_left[2]  # the plane z = z0 of the left frame
        assert_allclose(depth[y, x], lam * ray_rect[2], rtol=1e-6)
    # The plane faces the left camera, not the rectified one: depth varies a little.
    assert 0 < np.ptp(depth) < 0.05 * z0
    f_b = rc.focal_px * rc.baseline_m
    assert_allclose(disparity * depth.astype(np.float64), f_b, rtol=1e-6)
    # d = x_left - x_right: positive, and Q turns it back into the same depth.
    y, x = 100, 150
    X = rc.Q @ [x, y, disparity[y, x], 1.0]
    assert_allclose(X[2] / X[3], depth[y, x], rtol=1e-6)


def test_rectified_truth_with_a_scene_pose():
    r, rc = rig("standard", TINY), rect("standard", TINY)
    s = plane_scene(r, 3.0)
    left_from_scene = Pose(np.eye(3), [0.0, 0.0, 1.5])  # the plane 1.5 m farther
    moved = rectified_depth(rc, s, left_from_scene=left_from_scene)
    direct = rectified_depth(rc, plane_scene(r, 4.5))
    seen = np.isfinite(moved)  # the plane, sized for 3 m, no longer fills the view
    assert 0.3 < seen.mean() < 1.0 and seen[120, 160]
    assert_allclose(moved[seen], direct[seen], rtol=1e-6)


def test_rectified_truth_needs_a_metric_rectification():
    hartley = dataclasses.replace(rect(), method=RectifyMethod.HARTLEY)
    for fn in (rectified_depth, rectified_disparity, rectified_panel_index):
        with pytest.raises(InputError, match="Bouguet"):
            fn(hartley, scene())
        with pytest.raises(InputError, match="rect: expected a Rectification"):
            fn(rig(), scene())


# --- the default scene ------------------------------------------------------------------------
def test_depth_scene_layout():
    r, rc, s = rig(), rect(), scene()
    assert [p.name for p in s.panels] == [f"range {z} m" for z in RANGES] + ["back wall"]
    depth, disparity, index = truth()
    h, w = SMALL.shape
    # Every pixel of the rectified and both raw views sees something.
    assert np.isfinite(depth).all()
    assert np.isfinite(scene_depth(r.left, s)).all()
    assert np.isfinite(scene_depth(r.right, s, camera_from_scene=r.right_from_left)).all()
    # In the rectified frame each strip is at exactly its range, with one disparity.
    f_b = rc.focal_px * rc.baseline_m
    for i, z in enumerate(RANGES):
        assert_allclose(depth[index == i], z, rtol=1e-6)
        assert_allclose(disparity[index == i], f_b / z, rtol=1e-6)
    # Vertical strips, left to right from near to far, full height, equal widths, disjoint.
    bounds = []
    for i in range(len(RANGES)):
        cols = np.flatnonzero(np.any(index == i, axis=0))
        assert_array_equal(cols, np.arange(cols[0], cols[-1] + 1))
        assert np.all(index[[0, h - 1], cols[len(cols) // 2]] == i)
        bounds.append((cols[0], cols[-1]))
    starts = [b[0] for b in bounds]
    assert starts == sorted(starts)
    assert all(b[1] < nxt[0] + 2 for b, nxt in itertools.pairwise(bounds))  # at most a pixel shared
    widths = [b[1] - b[0] + 1 for b in bounds]
    assert max(widths) - min(widths) <= 3 and min(widths) > 50
    # The nearest strip starts after its disparity rounded up to 16, plus the margin;
    # the right camera sees all of it.
    assert bounds[0][0] >= 16 * math.ceil(f_b / 1.0 / 16) + 8 - 1
    assert bounds[-1][1] <= w - 1 - 7
    assert bounds[0][0] - f_b / 1.0 > 0
    # The texture is scaled to each depth: 4 px features in the rectified image (which has
    # the shorter focal length).
    f = rc.focal_px
    assert f < 0.5 * (r.left.fx + r.left.fy)
    for p, z in zip(s.panels, RANGES, strict=False):
        assert_allclose(p.feature_m * f / z, 4.0, rtol=1e-12)


def test_depth_scene_options_and_order():
    s = depth_scene(rig(), ranges_m=[6.0, 2.0, 4.0], back_wall=None, seed=3)
    assert len(s) == 3 and [p.centre[2] for p in s.panels] == pytest.approx([6.0, 2.0, 4.0], rel=1e-2)
    index = rectified_panel_index(rect(), s)
    # laid out nearest first: 2 m, then 4 m, then 6 m
    first_col = [np.flatnonzero(np.any(index == i, axis=0))[0] for i in range(3)]
    assert first_col[1] < first_col[2] < first_col[0]
    assert np.any(index == -1)  # no wall: the margins see nothing
    other = depth_scene(rig(), ranges_m=[6.0, 2.0, 4.0], back_wall=None, seed=4)
    assert [p.seed for p in s.panels] != [p.seed for p in other.panels]


def test_depth_scene_for_a_vertical_rig():
    left = rig().left
    right_from_left = Pose(rotation_about((1.0, 0.2, 0.1), math.radians(0.5)), [0.002, -0.10, 0.001])
    vertical = StereoRig(left, rig().right, right_from_left)
    rc = rectify_calibrated(vertical)
    assert rc.vertical
    s = depth_scene(vertical, ranges_m=(2, 4, 8))
    index = rectified_panel_index(rc, s)
    disparity = rectified_disparity(rc, s)
    rows = [np.flatnonzero(np.any(index == i, axis=1)) for i in range(3)]
    assert rows[0][0] < rows[1][0] < rows[2][0]  # stacked, nearest on top
    f_b = rc.focal_px * rc.baseline_m
    for i, z in enumerate((2, 4, 8)):
        assert_allclose(np.abs(disparity[index == i]), f_b / z, rtol=1e-6)


# --- rendering --------------------------------------------------------------------------------
def test_images_agree_with_the_true_disparity(rectified_pair):
    """The rectified right image sampled at x - d is the rectified left image."""
    left, right = rectified_pair
    _, disparity, index = truth()
    h, w = SMALL.shape
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    warped = cv2.remap(right, xs - disparity, ys, cv2.INTER_CUBIC, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    masks = _panel_masks(index, len(scene()), 3)
    # The right camera sees every strip whole, and the wall right of the last one (the wall
    # left of the first is hidden behind it).
    masks[-1] &= xs > np.flatnonzero(np.any(index == len(RANGES) - 1, axis=0)).max() + 3
    for i, mask in enumerate(masks):
        mask &= (xs - disparity > 3) & (ys > 3) & (ys < h - 4)
        a, b = left[mask].astype(np.float64), warped[mask].astype(np.float64)
        ncc = np.mean((a - a.mean()) * (b - b.mean())) / (a.std() * b.std())
        assert mask.sum() > 1000
        assert ncc > 0.97, (scene().panels[i].name, ncc)
        assert a.std() > 25  # textured


@pytest.mark.parametrize(("tilt_deg", "axis"), [(40.0, (0.0, 1.0, 0.0)), (-45.0, (1.0, 0.0, 0.2))])
def test_images_of_a_slanted_plane_agree_with_the_true_disparity(tilt_deg, axis):
    r, rc = rig("standard", TINY), rect("standard", TINY)
    s = plane_scene(r, 3.0, tilt_deg=tilt_deg, tilt_axis=axis)
    left = render_scene(r.left, s, options=NOISY, rng=np.random.default_rng(1))
    right = render_scene(r.right, s, camera_from_scene=r.right_from_left, options=NOISY, rng=np.random.default_rng(2))
    left, right = Rectifier.from_rig(r, rc)(left, right)
    disparity = rectified_disparity(rc, s)
    assert np.nanmax(disparity) > 2.5 * np.nanmin(disparity)  # slanted: disparity changes across the view
    h, w = TINY.shape
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    warped = cv2.remap(right, xs - disparity, ys, cv2.INTER_CUBIC, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    mask = (xs - disparity > 3) & (ys > 3) & (ys < h - 4) & (xs < w - 4)
    a, b = left[mask].astype(np.float64), warped[mask].astype(np.float64)
    assert np.mean((a - a.mean()) * (b - b.mean())) / (a.std() * b.std()) > 0.99


def test_sgbm_finds_the_true_disparity_at_every_range(rectified_pair):
    left, right = rectified_pair
    _, true_disparity, index = truth()
    block = 5
    sgbm = cv2.StereoSGBM_create(minDisparity=0, numDisparities=64, blockSize=block, P1=8 * block**2,
                                 P2=32 * block**2, uniquenessRatio=10, speckleWindowSize=100, speckleRange=2)
    disparity = sgbm.compute(left, right).astype(np.float32) / 16.0
    for i, z in enumerate(RANGES):
        strip = _panel_masks(index, len(RANGES), block)[i]
        valid = strip & (disparity >= 0)
        assert valid.sum() > 0.95 * strip.sum(), f"{z} m: SGBM matched only {valid.sum()} of {strip.sum()} pixels"
        error = np.abs(disparity - true_disparity)[valid]
        assert np.median(error) < 0.5, f"{z} m: median |d - truth| {np.median(error):.3f} px"
        assert np.mean(error > 1.0) < 0.02


def test_texture_contrast_and_no_aliasing():
    cam = rig("standard", TINY).left
    far = plane_scene(cam, 10.0)
    image = render_scene(cam, far).astype(np.float64)
    lo, hi = np.percentile(image, [0.5, 99.5])
    assert 38 <= lo < 70 and 180 < hi <= 212 and image.std() > 28
    # Band-limited: almost no energy near the sampling limit (an aliased texture has most
    # of it there), and more samples per pixel change little.
    win = np.outer(np.hanning(TINY.height), np.hanning(TINY.width))
    power = np.abs(np.fft.fft2((image - image.mean()) * win)) ** 2
    fy, fx = np.meshgrid(np.fft.fftfreq(TINY.height), np.fft.fftfreq(TINY.width), indexing="ij")
    high = np.hypot(fx, fy) > 0.3  # cycles per pixel
    assert power[high].sum() < 1e-3 * power.sum()
    finer = render_scene(cam, far, options=RenderOptions(supersample=6)).astype(np.float64)
    assert np.sqrt(np.mean((finer - image) ** 2)) < 1.0
    p = far.panels[0]
    aliased = DepthScene((dataclasses.replace(p, feature_m=feature_for(cam, 10.0, feature_px=0.7)),))
    bad = render_scene(cam, aliased, options=RenderOptions(supersample=1)).astype(np.float64)
    power = np.abs(np.fft.fft2((bad - bad.mean()) * win)) ** 2
    assert power[high].sum() > 0.3 * power.sum()  # the measure does see aliasing


def test_adaptive_rendering_matches_full_search():
    r, s = rig("standard", TINY), scene("standard", TINY)
    adaptive = render_scene(r.left, s).astype(int)
    full = render_scene(r.left, s, options=RenderOptions(supersample=2, adaptive=False)).astype(int)
    assert np.abs(adaptive - full).max() <= 1


def test_render_options_rng_and_colour():
    r, s = rig("standard", TINY), scene("standard", TINY)
    a = render_scene(r.left, s, options=NOISY, rng=np.random.default_rng(5))
    b = render_scene(r.left, s, options=NOISY, rng=np.random.default_rng(5))
    c = render_scene(r.left, s, options=NOISY, rng=np.random.default_rng(6))
    assert_array_equal(a, b)
    assert 0.5 < np.abs(a.astype(int) - c).mean() < 2  # only the noise differs
    assert_array_equal(render_scene(r.left, s), render_scene(r.left, s))  # rng None: seeded
    colour = render_scene(r.left, s, color=True)
    assert colour.shape == (*TINY.shape, 3) and colour.dtype == np.uint8
    # Each strip's channels carry its tint; the grey render is the untinted texture.
    index = scene_panel_index(r.left, s)
    grey = render_scene(r.left, s).astype(np.float64) - 25.0
    for i, p in enumerate(s.panels):
        m = _panel_masks(index, len(s), 2)[i]
        for ch in range(3):
            assert_allclose((colour[..., ch][m] - 25.0).mean(), p.tint[ch] * grey[m].mean(), rtol=0.02, atol=0.5)


def test_fisheye_pixels_outside_the_field_are_black():
    cam = demo_camera("fisheye", image_size=TINY)
    s = plane_scene(cam, 3.0)
    image = render_scene(cam, s)
    _, valid = ray_map(cam)
    outside = ~(valid[:-1, :-1] & valid[1:, :-1] & valid[:-1, 1:] & valid[1:, 1:])
    assert outside.any() and np.all(image[outside] == 0)
    assert np.all(np.isnan(scene_depth(cam, s)[outside & ~valid[:-1, :-1]]))


# --- panels, scenes, helpers ------------------------------------------------------------------
def test_panel_frame_and_texture():
    p = Panel(centre=(1.0, 2.0, 5.0), width_m=2.0, height_m=1.0, feature_m=0.02, seed=7)
    assert_allclose(p.normal, [0, 0, 1])
    assert_allclose(p.x_axis, [1, 0, 0])
    assert_allclose(p.y_axis, [0, 1, 0])  # down, as an image's y
    assert_allclose(p.corners()[0], [0.0, 1.5, 5.0])
    assert_allclose(p.scene_from_panel.apply([[1.0, 0.5, 0.0]]), [p.corners()[2]])
    ground = Panel(centre=(0.0, 1.5, 5.0), width_m=4.0, height_m=10.0, feature_m=0.02, normal=(0.0, 1.0, 0.0))
    assert abs(ground.x_axis @ ground.normal) < 1e-12 and abs(ground.x_axis[0]) == pytest.approx(1.0)
    u = np.linspace(-1, 1, 1001)
    t = p.texture(u, np.zeros_like(u))
    assert t.dtype == np.float32 and t.min() >= 0.075 and t.max() <= 0.925
    # smooth: neighbouring 2 mm steps (a tenth of a feature) change it little
    assert np.abs(np.diff(t)).max() < 0.15
    assert_array_equal(t, dataclasses.replace(p, centre=(9.0, 9.0, 9.0)).texture(u, np.zeros_like(u)))
    assert not np.array_equal(t, dataclasses.replace(p, seed=8).texture(u, np.zeros_like(u)))


def test_feature_for():
    cam = rig().left
    assert feature_for(cam, 5.0) == pytest.approx(4.0 * 5.0 / (0.5 * (cam.fx + cam.fy)))
    assert feature_for(rig(), 5.0, feature_px=3.0) == pytest.approx(0.75 * feature_for(cam, 5.0))
    with pytest.raises(InputError, match="depth_m"):
        feature_for(cam, -1.0)
    with pytest.raises(InputError, match="camera"):
        feature_for("camera", 1.0)


def test_scene_dict_round_trip():
    s = scene()
    again = DepthScene.from_dict(json.loads(json.dumps(s.to_dict())))
    assert again.to_dict() == s.to_dict()
    assert_array_equal(render_scene(rig("standard", TINY).left, again), render_scene(rig("standard", TINY).left, s))


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"centre": (0.0, 0.0)}, "Panel.centre"),
    ({"centre": (0.0, np.nan, 1.0)}, "Panel.centre"),
    ({"centre": "here"}, "Panel.centre"),
    ({"width_m": 0.0}, "Panel.width_m"),
    ({"height_m": -1.0}, "Panel.height_m"),
    ({"feature_m": "5mm"}, "Panel.feature_m"),
    ({"seed": -1}, "Panel.seed"),
    ({"seed": True}, "Panel.seed"),
    ({"normal": (0.0, 0.0, 0.0)}, "Panel.normal"),
    ({"x_axis": (0.0, 0.5, 1.0)}, "Panel.x_axis: must lie in the panel's plane"),
    ({"tint": (1.0, 2.0, 0.0)}, "Panel.tint"),
    ({"tint": 1.0}, "Panel.tint"),
    ({"name": 3}, "Panel.name"),
])
def test_panel_rejects_bad_values(kwargs, match):
    args = {"centre": (0.0, 0.0, 2.0), "width_m": 1.0, "height_m": 1.0, "feature_m": 0.01} | kwargs
    with pytest.raises(InputError, match=match):
        Panel(**args)


def test_scene_rejects_bad_values():
    p = Panel(centre=(0.0, 0.0, 2.0), width_m=1.0, height_m=1.0, feature_m=0.01)
    with pytest.raises(InputError, match="at least one panel"):
        DepthScene(())
    with pytest.raises(InputError, match="single Panel"):
        DepthScene(p)
    with pytest.raises(InputError, match=r"panels\[1\]: expected a Panel, got str"):
        DepthScene((p, "wall"))
    with pytest.raises(InputError, match="expected a sequence"):
        DepthScene(5)
    with pytest.raises(InputError, match="at most"):
        DepthScene((p,) * 300)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"ranges_m": ()}, "at least one depth"),
    ({"ranges_m": (1.0, -2.0)}, r"ranges_m\[1\]"),
    ({"ranges_m": (1.0, float("nan"))}, r"ranges_m\[1\]"),
    ({"ranges_m": "1,2,3"}, "sequence of depths"),
    ({"ranges_m": 5.0}, "sequence of depths"),
    ({"ranges_m": (0.08, 1.0)}, "do not fit"),
    ({"ranges_m": tuple(range(2, 80))}, "do not fit"),
    ({"back_wall": 1.0}, "back_wall"),
    ({"feature_px": 0}, "feature_px"),
    ({"margin_px": -1}, "margin_px"),
    ({"seed": 1.5}, "seed"),
])
def test_depth_scene_rejects_bad_arguments(kwargs, match):
    with pytest.raises(InputError, match=match):
        depth_scene(rig(), **kwargs)


def test_depth_scene_and_plane_scene_reject_wrong_types():
    with pytest.raises(InputError, match="rig: expected a StereoRig"):
        depth_scene(rig().left)
    with pytest.raises(InputError, match="Bouguet"):
        depth_scene(rig(), rect=dataclasses.replace(rect(), method=RectifyMethod.HARTLEY))
    with pytest.raises(InputError, match="camera: expected a CameraModel or a StereoRig"):
        plane_scene("cam", 2.0)
    with pytest.raises(InputError, match="depth_m"):
        plane_scene(rig(), 0.0)
    with pytest.raises(InputError, match="horizon"):
        plane_scene(rig(), 2.0, tilt_deg=70.0)
    with pytest.raises(InputError, match="tilt_deg"):
        plane_scene(rig(), 2.0, tilt_deg=85.0)
    with pytest.raises(InputError, match="tilt_axis"):
        plane_scene(rig(), 2.0, tilt_deg=10.0, tilt_axis=(0, 0, 0))


def test_render_and_depth_reject_wrong_types():
    cam, s = pinhole(), plane_scene(pinhole(), 2.0)
    with pytest.raises(InputError, match="camera: expected a CameraModel"):
        render_scene(rig(), s)
    with pytest.raises(InputError, match="scene: expected a DepthScene"):
        render_scene(cam, s.panels[0])
    with pytest.raises(InputError, match="camera_from_scene: expected a Pose"):
        render_scene(cam, s, camera_from_scene=np.eye(4))
    with pytest.raises(InputError, match="options: expected a RenderOptions"):
        render_scene(cam, s, options={"supersample": 2})
    with pytest.raises(InputError, match="rng: expected a Generator"):
        render_scene(cam, s, rng=3)
    with pytest.raises(InputError, match="color"):
        render_scene(cam, s, color="yes")
    with pytest.raises(InputError, match="scene: expected a DepthScene"):
        scene_depth(cam, [s])
    with pytest.raises(InputError, match="camera: expected a CameraModel"):
        scene_depth(None, s)


# --- files ------------------------------------------------------------------------------------
def test_render_stereo_scene_round_trip(tmp_path):
    r = rig("standard", TINY)
    s = scene("standard", TINY)
    left_from_scene = Pose(rotation_about((0.0, 1.0, 0.0), math.radians(2.0)), [0.05, 0.0, 0.2])
    pair = render_stereo_scene(r, s, tmp_path / "set", left_from_scene=left_from_scene, options=NOISY, seed=4)
    assert isinstance(pair, SyntheticDepthPair)
    for path in (pair.left_path, pair.right_path, pair.depth_path, pair.scene_path):
        assert path.is_file()
    assert not list((tmp_path / "set").glob(".*"))  # no temporary files left
    assert_array_equal(cv2.imread(str(pair.left_path), cv2.IMREAD_GRAYSCALE), pair.left_image)
    assert_array_equal(pair.depth_left, scene_depth(r.left, s, camera_from_scene=left_from_scene))
    right = render_scene(r.right, s, camera_from_scene=r.right_from_left @ left_from_scene, options=NOISY,
                         rng=np.random.default_rng([4, 3, 1]))
    assert_array_equal(pair.right_image, right)
    data = json.loads(pair.scene_path.read_text())
    assert data["format"] == SCENE_FORMAT == "epipolar.depth-scene/1"
    assert data["rig"]["format"] == "epipolar.rig/1" and "created" not in data["rig"]

    back = load_depth_scene(tmp_path / "set")
    assert back.scene.to_dict() == s.to_dict()
    assert_allclose(back.rig.left.K, r.left.K)
    assert_allclose(back.rig.right.dist, r.right.dist)
    assert_allclose(back.rig.right_from_left.R, r.right_from_left.R)
    assert_allclose(back.left_from_scene.t, left_from_scene.t)
    assert back.options == NOISY and back.seed == 4 and back.color is False
    assert_array_equal(back.left_image, pair.left_image)
    assert_array_equal(back.right_image, pair.right_image)
    assert_array_equal(back.depth_left, pair.depth_left)
    assert load_depth_scene(pair.scene_path).folder == pair.folder
    # The same inputs give the same files.
    again = render_stereo_scene(r, s, tmp_path / "again", left_from_scene=left_from_scene, options=NOISY, seed=4)
    assert again.scene_path.read_bytes() == pair.scene_path.read_bytes()
    assert again.left_path.read_bytes() == pair.left_path.read_bytes()


def test_render_stereo_scene_in_colour(tmp_path):
    r, s = rig("standard", TINY), scene("standard", TINY)
    pair = render_stereo_scene(r, s, tmp_path, color=True)
    assert pair.left_image.shape == (*TINY.shape, 3)
    back = load_depth_scene(pair.scene_path)
    assert back.color is True
    assert_array_equal(back.right_image, pair.right_image)


def test_render_stereo_scene_rejects_bad_arguments(tmp_path):
    r, s = rig("standard", TINY), scene("standard", TINY)
    with pytest.raises(InputError, match="rig"):
        render_stereo_scene(r.left, s, tmp_path)
    with pytest.raises(InputError, match="scene"):
        render_stereo_scene(r, s.panels, tmp_path)
    with pytest.raises(InputError, match="seed"):
        render_stereo_scene(r, s, tmp_path, seed=-2)
    with pytest.raises(InputError, match="left_from_scene"):
        render_stereo_scene(r, s, tmp_path, left_from_scene="identity")
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match="cannot write"):
        render_stereo_scene(r, s, tmp_path / "file" / "set")


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    folder = tmp_path_factory.mktemp("depth-scene")
    render_stereo_scene(rig("standard", TINY), scene("standard", TINY), folder)
    return folder


def _edited(written, tmp_path, edit) -> object:
    """A copy of the written set with scene.json edited by ``edit(data)``."""
    for f in written.iterdir():
        (tmp_path / f.name).write_bytes(f.read_bytes())
    data = json.loads((tmp_path / "scene.json").read_text())
    edit(data)
    (tmp_path / "scene.json").write_text(json.dumps(data))
    return tmp_path


def test_load_depth_scene_errors(written, tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        load_depth_scene(tmp_path / "missing.json")
    with pytest.raises(InputError, match="cannot read"):
        load_depth_scene(tmp_path)  # a folder without scene.json
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(FileFormatError, match="not valid JSON"):
        load_depth_scene(bad)
    bad.write_text(json.dumps({"format": "epipolar.synth-truth/1"}))
    with pytest.raises(FileFormatError, match="expected format 'epipolar.depth-scene/1', got 'epipolar.synth-truth/1'"):
        load_depth_scene(bad)
    bad.write_text("[1, 2]")
    with pytest.raises(FileFormatError, match="got 'list'"):
        load_depth_scene(bad)
    cases = [
        (lambda d: d.pop("scene"), FileFormatError, "missing field 'scene'"),
        (lambda d: d["scene"]["panels"][0].pop("feature_m"), FileFormatError, "missing field 'feature_m'"),
        (lambda d: d["scene"]["panels"][0].update(width_m=-1), FileFormatError, "Panel.width_m"),
        (lambda d: d["scene"].update(panels=[]), FileFormatError, "at least one panel"),
        (lambda d: d["rig"]["left"].pop("K"), FileFormatError, "K"),
        (lambda d: d.update(color="no"), FileFormatError, "color"),
        (lambda d: d.update(seed=-1), FileFormatError, "seed"),
        (lambda d: d["files"].update(left="other.png"), FileFormatError, "files"),
    ]
    for i, (edit, error, match) in enumerate(cases):
        folder = tmp_path / f"case{i}"
        folder.mkdir()
        with pytest.raises(error, match=match):
            load_depth_scene(_edited(written, folder, edit))
    folder = tmp_path / "no-image"
    folder.mkdir()
    _edited(written, folder, lambda d: None)
    (folder / "right.png").unlink()
    with pytest.raises(InputError, match="right.png.*missing"):
        load_depth_scene(folder)
    folder = tmp_path / "bad-depth"
    folder.mkdir()
    _edited(written, folder, lambda d: None)
    np.save(folder / "depth_left.npy", np.zeros((3, 3), np.float32))
    with pytest.raises(FileFormatError, match="depth file"):
        load_depth_scene(folder)
    (folder / "depth_left.npy").unlink()
    with pytest.raises(InputError, match="depth file .* missing"):
        load_depth_scene(folder)
