"""Rectification: Bouguet and Hartley against known rigs, maps, the visual check, the CLI.

The rigs are built in code from the 640x480 demo cameras and a known ``right_from_left``;
random 3-D points projected through both cameras are exact matches, so every offset
measured here comes from the method under test, the injected noise, or a rig that was
deliberately moved.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from epipolar import io as eio
from epipolar.cli import main
from epipolar.core.camera import CameraModel, ImageSize, LensModel
from epipolar.core.errors import CalibrationError, FileFormatError, InputError
from epipolar.core.geometry import Pose, rotation_about
from epipolar.detection.detect import detect_board
from epipolar.stereo.features import (
    match_features,
    mutual_ratio_matches,
    rectified_feature_offsets,
)
from epipolar.stereo.hartley import fit_rectified_window, rectify_uncalibrated
from epipolar.stereo.rectification import (
    RectifyMethod,
    rectified_offsets,
    rectify_calibrated,
    rectify_points,
)
from epipolar.stereo.rectifier import MAPS_FORMAT, Rectifier, draw_rectified_pair
from epipolar.stereo.rig import StereoRig
from epipolar.synth.boards import render_board
from epipolar.synth.cameras import demo_camera
from epipolar.synth.options import RenderOptions
from epipolar.targets.board import parse_board

SIZE = ImageSize(640, 480)
THETA = np.radians(0.5)  # the right camera knocked by 0.5° after calibration


# --- rigs and matches ------------------------------------------------------------------------
def _cameras(model: str = "standard") -> tuple[CameraModel, CameraModel]:
    left = demo_camera(model, image_size=SIZE)
    K = left.K.copy()
    K[0, 0] *= 1.01  # a slightly different right camera: 1 % longer focal length,
    K[1, 1] *= 1.01
    K[0, 2] += 3.0  # principal point 3 px to the right
    dist = left.dist * (0.9 if model == "fisheye" else 1.05)
    return left, CameraModel(SIZE, left.model, K, dist)


@functools.cache
def horizontal_rig(model: str = "standard") -> StereoRig:
    """Right camera 12 cm to the right of the left one, turned by 1.5°."""
    left, right = _cameras(model)
    return StereoRig(left, right, Pose(rotation_about([0.1, 1.0, 0.05], np.radians(1.5)), [-0.12, 0.003, -0.002]))


@functools.cache
def vertical_rig() -> StereoRig:
    """Right camera 12 cm below the left one (y down), turned by 1.5°."""
    left, right = _cameras()
    return StereoRig(left, right, Pose(rotation_about([1.0, 0.1, 0.05], np.radians(1.5)), [0.003, -0.12, 0.002]))


def knocked(rig: StereoRig, angle: float = THETA, axis=(1.0, 0.0, 0.0)) -> StereoRig:
    """The rig after its right camera turned by ``angle`` about its own ``axis``."""
    return StereoRig(rig.left, rig.right, Pose(rotation_about(axis, angle), np.zeros(3)) @ rig.right_from_left)


def matches(rig: StereoRig, rng: np.random.Generator, n: int = 300, *, margin_px: float = 10.0,
            max_angle_deg: float = 90.0):
    """``n`` random points 1.5-8 m away, seen by both cameras; (left_px, right_px, points_left)."""
    m = 20 * n
    z = rng.uniform(1.5, 8.0, m)
    pts = np.column_stack([rng.uniform(-0.8, 0.8, m) * z, rng.uniform(-0.6, 0.6, m) * z, z])
    pts = pts[np.degrees(np.arccos(pts[:, 2] / np.linalg.norm(pts, axis=1))) < max_angle_deg]
    left = rig.left.project(pts)
    right = rig.right.project_from(pts, rig.right_from_left)
    lo, hi = margin_px, np.array(SIZE.cv) - 1 - margin_px
    ok = np.all((left > lo) & (left < hi) & (right > lo) & (right < hi), axis=1)
    assert ok.sum() >= n
    return left[ok][:n], right[ok][:n], pts[ok][:n]


# --- a textured scene, for feature matching -----------------------------------------------
@functools.cache
def _texture(seed: int, side: int) -> np.ndarray:
    g = np.random.default_rng(seed)
    tex = np.zeros((side, side), np.float32)
    for sigma in (1.5, 4.0, 12.0):  # detail at several scales, so SIFT finds features at each
        n = cv2.GaussianBlur(g.normal(size=(side, side)).astype(np.float32), (0, 0), sigma)
        tex += n / n.std()
    return cv2.normalize(tex, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


# (left_from_plane, side in metres, texture seed, texels): a back wall and a panel turned 35°,
# with texels about the size of the pixels that see them at 320x240
_PLANES = ((Pose(np.eye(3), [0.0, 0.0, 6.0]), 10.0, 1, 512),
           (Pose(rotation_about([0.0, 1.0, 0.0], 0.6), [-0.3, 0.1, 2.5]), 1.4, 2, 256))
SCENE = ImageSize(320, 240)  # the vehicle job's size, and SIFT is 4x faster than at 640x480


def render_scene(camera: CameraModel, cam_from_left: Pose) -> np.ndarray:
    """Grey image of the two textured planes (given in the left camera frame) through ``camera``."""
    h, w = camera.image_size.shape
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    rays = camera.unproject(np.column_stack([u.ravel(), v.ravel()]))
    left_from_cam = cam_from_left.inverse()
    d, c = rays @ left_from_cam.R.T, left_from_cam.t
    depth = np.full(len(d), np.inf)
    image = np.zeros(len(d), np.uint8)
    for pose, side, seed, texels in _PLANES:
        n = pose.R[:, 2]
        t = ((pose.t - c) @ n) / (d @ n)
        local = (c + t[:, None] * d - pose.t) @ pose.R
        px = ((local[:, :2] / side + 0.5) * (texels - 1)).astype(np.float32)
        values = cv2.remap(_texture(seed, texels), px[:, 0].reshape(h, w), px[:, 1].reshape(h, w),
                           cv2.INTER_LINEAR).ravel()
        hit = (t > 0) & np.all(np.abs(local[:, :2]) < side / 2, axis=1) & (t < depth)
        image[hit], depth[hit] = values[hit], t[hit]
    return image.reshape(h, w)


@functools.cache
def scene_rig(which: str = "true") -> StereoRig:
    """The horizontal rig at 320x240, as calibrated (``"true"``) or after its right camera was ``"knocked"``."""
    rig = horizontal_rig() if which == "true" else knocked(horizontal_rig())
    return StereoRig(rig.left.scaled(0.5), rig.right.scaled(0.5), rig.right_from_left)


@functools.cache
def scene_pair(which: str = "true") -> tuple[np.ndarray, np.ndarray]:
    """The scene through :func:`scene_rig`."""
    rig = scene_rig(which)
    return render_scene(rig.left, Pose.identity()), render_scene(rig.right, rig.right_from_left)


def sample_map(rectifier: Rectifier, side: int, rect_px: np.ndarray) -> np.ndarray:
    """The source pixel the maps of one side hold at rectified positions (bilinear)."""
    m1, m2 = rectifier.maps[2 * side: 2 * side + 2]
    mx, my = cv2.convertMaps(m1, m2, cv2.CV_32FC1)
    x = rect_px[:, 0].astype(np.float32).reshape(-1, 1)
    y = rect_px[:, 1].astype(np.float32).reshape(-1, 1)
    return np.column_stack([cv2.remap(mx, x, y, cv2.INTER_LINEAR).ravel(),
                            cv2.remap(my, x, y, cv2.INTER_LINEAR).ravel()])


# =========================================================================================
# Bouguet
# =========================================================================================
def test_bouguet_of_the_true_rig_leaves_no_offset(rng):
    rig = horizontal_rig()
    left, right, pts = matches(rig, rng)
    rect = rectify_calibrated(rig)
    assert rect.method is RectifyMethod.BOUGUET and not rect.vertical
    assert rect.has_metric_depth and rect.metric
    # exact projections, undistorted to 1e-12 by 100 iterations: nothing but rounding is left
    assert np.abs(rectified_offsets(rig, rect, left, right)).max() < 1e-6
    assert_allclose(rect.baseline_m, rig.baseline_m, rtol=1e-9)
    # Q turns (x, y, disparity) back into the point in the rectified left frame, metres
    a = rectify_points(rig.left, rect.R1, rect.P1, left)
    b = rectify_points(rig.right, rect.R2, rect.P2, right)
    disparity = a[:, 0] - b[:, 0]
    assert np.all(disparity > 0)  # the right camera sits to the right
    xyzw = np.column_stack([a, disparity, np.ones(len(a))]) @ rect.Q.T
    assert_allclose(xyzw[:, :3] / xyzw[:, 3:], pts @ rect.R1.T, rtol=1e-9, atol=1e-9)


def test_bouguet_shows_a_knocked_camera_as_offsets(rng):
    rig = horizontal_rig()
    left, right, _ = matches(knocked(rig), rng)
    rect = rectify_calibrated(rig)  # the rectification of the rig as calibrated
    offsets = rectified_offsets(rig, rect, left, right)
    # A turn θ about x moves every rectified point by about f·θ along y (f = 468 px:
    # 4.1 px), times 1 + y_n² for a point at normalised height y_n (|y_n| <= 0.6 here).
    expected = rect.focal_px * THETA
    assert 3.5 < expected < 4.5
    assert_allclose(np.median(np.abs(offsets)), expected, rtol=0.15)
    assert np.abs(offsets).min() > 0.8 * expected


def test_bouguet_alpha_and_size_checks():
    rig = horizontal_rig()
    r0, r1 = rectify_calibrated(rig, alpha=0.0), rectify_calibrated(rig, alpha=1.0)
    assert r1.focal_px < r0.focal_px  # showing every source pixel needs a wider view
    half = rectify_calibrated(rig, image_size=ImageSize(320, 240))
    assert half.image_size == ImageSize(320, 240)
    with pytest.raises(InputError, match="alpha: must be between 0 and 1, got 1.5"):
        rectify_calibrated(rig, alpha=1.5)
    with pytest.raises(InputError, match="image_size: expected an ImageSize"):
        rectify_calibrated(rig, image_size=(320, 240))
    big = CameraModel(ImageSize(800, 600), LensModel.STANDARD, rig.right.K, rig.right.dist)
    with pytest.raises(InputError, match="different image sizes: left 640x480, right 800x600"):
        rectify_calibrated(StereoRig(rig.left, big, rig.right_from_left))
    fish = demo_camera("fisheye", image_size=SIZE)
    with pytest.raises(InputError, match="mixes a fisheye and a pinhole"):
        rectify_calibrated(StereoRig(rig.left, fish, rig.right_from_left))


def test_vertical_rig_shares_columns(rng):
    rig = vertical_rig()
    left, right, _ = matches(rig, rng)
    rect = rectify_calibrated(rig)
    assert rect.vertical
    offsets = rectified_offsets(rig, rect, left, right)  # measured along x
    assert np.abs(offsets).max() < 1e-6
    a = rectify_points(rig.left, rect.R1, rect.P1, left)
    b = rectify_points(rig.right, rect.R2, rect.P2, right)
    assert np.median(np.abs(a[:, 1] - b[:, 1])) > 5.0  # the disparity runs down the columns
    assert_allclose(rect.baseline_m, rig.baseline_m, rtol=1e-9)
    # knocked about y, the camera's columns move: f·θ along x again
    moved = rectified_offsets(rig, rect, *matches(knocked(rig, axis=(0, 1, 0)), rng)[:2])
    assert_allclose(np.median(np.abs(moved)), rect.focal_px * THETA, rtol=0.15)


def test_fisheye_rig(rng):
    rig = horizontal_rig("fisheye")
    # within 60° of the axis the fisheye model inverts to 1e-12 as well
    left, right, _ = matches(rig, rng, max_angle_deg=60.0)
    rect = rectify_calibrated(rig, alpha=0.0)
    assert not rect.vertical and rect.has_metric_depth
    assert np.abs(rectified_offsets(rig, rect, left, right)).max() < 1e-6
    rectifier = Rectifier.from_rig(rig, rect)
    a = rectify_points(rig.left, rect.R1, rect.P1, left)
    inside = np.all((a > 1) & (a < np.array(SIZE.cv) - 2), axis=1)
    assert inside.sum() > 50
    # fixed-point maps store 1/32 px: 0.022 px worst case per axis, plus interpolation
    assert np.abs(sample_map(rectifier, 0, a[inside]) - left[inside]).max() < 0.05


# =========================================================================================
# Hartley
# =========================================================================================
def test_hartley_from_noisy_matches(rng):
    rig = horizontal_rig()
    left, right, _ = matches(rig, rng, n=400)
    sigma = 0.2
    noisy_l = left + rng.normal(0, sigma, left.shape)
    noisy_r = right + rng.normal(0, sigma, right.shape)
    rect = rectify_uncalibrated(noisy_l, noisy_r, SIZE, left_camera=rig.left, right_camera=rig.right)
    assert rect.method is RectifyMethod.HARTLEY and not rect.vertical and not rect.raw_pixels
    assert not rect.has_metric_depth and not rect.metric
    assert np.all(np.isnan(rect.Q)) and np.isnan(rect.baseline_m)
    assert rect.n_matches == 400 and rect.n_inliers >= 390  # a 1 px threshold keeps all of 0.2 px noise
    # Each offset carries the noise of two points across the line: σ√2 = 0.28 px, whose
    # median |.| is 0.67σ√2 = 0.19 px; the requirement is < 0.3 px.
    noisy = np.abs(rectified_offsets(rig, rect, noisy_l, noisy_r))
    assert np.median(noisy) < 0.3
    assert_allclose(rect.offset_median_px, np.median(noisy), rtol=0.1)
    # On the exact points only the estimate's own error remains (0.02-0.04 px observed).
    exact = np.abs(rectified_offsets(rig, rect, left, right))
    assert np.median(exact) < 0.1 and np.percentile(exact, 95) < 0.3
    # upright images with disparities that start at 0
    a = rectify_points(rig.left, rect.R1, rect.P1, left)
    b = rectify_points(rig.right, rect.R2, rect.P2, right)
    assert np.mean(a[:, 0] - b[:, 0] >= 0) > 0.95
    J = rect.H1[:2, :2] / np.linalg.norm(rect.H1[:2, :2])
    assert J[0, 0] > 0.6 and J[1, 1] > 0.6
    # P[:, :3] @ R is H @ K: the rectified-camera split of Hartley's homography
    assert_allclose(rect.R1 @ rect.R1.T, np.eye(3), atol=1e-12)
    M = rect.P1[:, :3] @ rect.R1
    assert_allclose(M / M[2, 2], rect.H1 @ rig.left.K / (rect.H1 @ rig.left.K)[2, 2], rtol=1e-9, atol=1e-12)


def test_hartley_repairs_a_knocked_camera_and_ignores_outliers(rng):
    rig = knocked(horizontal_rig())
    left, right, _ = matches(rig, rng, n=400)
    right_bad = right.copy()
    right_bad[:80] = rng.uniform([0, 0], SIZE.cv, (80, 2))  # 20 % wrong matches
    rect = rectify_uncalibrated(left, right_bad, SIZE, left_camera=rig.left, right_camera=rig.right)
    assert 315 <= rect.n_inliers <= 330  # the 320 right ones, and the odd wrong one near its line
    exact = np.abs(rectified_offsets(rig, rect, left[80:], right[80:]))
    assert np.median(exact) < 0.05  # exact matches: Hartley follows the rig as it is now


def test_hartley_on_raw_pixels(rng):
    left_cam, right_cam = (CameraModel(SIZE, LensModel.STANDARD, c.K, np.zeros(5)) for c in _cameras())
    rig = StereoRig(left_cam, right_cam, horizontal_rig().right_from_left)
    left, right, _ = matches(rig, rng)
    rect = rectify_uncalibrated(left, right, SIZE)
    assert rect.raw_pixels and rect.image_size == SIZE
    assert np.median(np.abs(rectified_offsets(None, rect, left, right))) < 0.05
    with pytest.raises(InputError, match="made on raw pixels, without cameras"):
        rectified_offsets(rig, rect, left, right)
    with pytest.raises(InputError, match="made for a rig's cameras"):
        rectified_offsets(None, rectify_calibrated(rig), left, right)
    # and its maps send each rectified position back to the raw pixel
    rectifier = Rectifier(rect)
    a = rectify_points(None, rect.R1, rect.P1, left)
    inside = np.all((a > 1) & (a < np.array(SIZE.cv) - 2), axis=1)
    assert np.abs(sample_map(rectifier, 0, a[inside]) - left[inside]).max() < 0.05


def test_hartley_vertical_rig(rng):
    rig = vertical_rig()
    left, right, _ = matches(rig, rng)
    rect = rectify_uncalibrated(left, right, SIZE, left_camera=rig.left, right_camera=rig.right)
    assert rect.vertical
    assert np.median(np.abs(rectified_offsets(rig, rect, left, right))) < 0.05
    J = rect.H1[:2, :2] / np.linalg.norm(rect.H1[:2, :2])
    assert J[0, 0] > 0.6 and J[1, 1] > 0.6  # upright, not turned by 90°
    a = rectify_points(rig.left, rect.R1, rect.P1, left)
    b = rectify_points(rig.right, rect.R2, rect.P2, right)
    assert np.mean(a[:, 1] - b[:, 1] >= 0) > 0.95  # disparity down the columns, from 0


def test_hartley_alpha_keeps_more_of_the_image(rng):
    rig = horizontal_rig()
    left, right, _ = matches(rig, rng)
    kw = {"left_camera": rig.left, "right_camera": rig.right}
    r0 = rectify_uncalibrated(left, right, SIZE, alpha=0.0, **kw)
    r1 = rectify_uncalibrated(left, right, SIZE, alpha=1.0, **kw)
    assert r1.focal_px < r0.focal_px
    assert r0.roi_left == (0, 0, 640, 480)  # alpha 0: every pixel valid
    assert r1.roi_left[2] < 640 or r1.roi_left[3] < 480


def test_hartley_input_errors(rng, monkeypatch):
    rig = horizontal_rig()
    left, right, _ = matches(rig, rng, n=50)
    with pytest.raises(InputError, match="same number of points, got 50 and 49"):
        rectify_uncalibrated(left, right[:49], SIZE)
    with pytest.raises(InputError, match="need at least 8 matched points, got 7"):
        rectify_uncalibrated(left[:7], right[:7], SIZE)
    with pytest.raises(InputError, match="left_px: expected an"):
        rectify_uncalibrated(left[:, :1], right, SIZE)
    with pytest.raises(InputError, match="image_size: expected an ImageSize"):
        rectify_uncalibrated(left, right, (640, 480))
    with pytest.raises(InputError, match="threshold_px: must be a positive"):
        rectify_uncalibrated(left, right, SIZE, threshold_px=0)
    with pytest.raises(InputError, match="alpha: must be between 0 and 1"):
        rectify_uncalibrated(left, right, SIZE, alpha=-0.1)
    with pytest.raises(InputError, match="give both or neither"):
        rectify_uncalibrated(left, right, SIZE, left_camera=rig.left)
    with pytest.raises(InputError, match="left camera is calibrated for 640x480 but image_size is 320x240"):
        rectify_uncalibrated(left, right, ImageSize(320, 240), left_camera=rig.left, right_camera=rig.right)
    with pytest.raises(InputError, match="same number of points, got 50 and 49"):
        rectified_offsets(rig, rectify_calibrated(rig), left, right[:49])
    # matches that share no epipolar geometry
    junk = rng.uniform([0, 0], SIZE.cv, (60, 2)), rng.uniform([0, 0], SIZE.cv, (60, 2))
    with pytest.raises(CalibrationError, match="of 60 matches agree on one epipolar geometry; need at least 8"):
        rectify_uncalibrated(*junk, SIZE, threshold_px=0.05)
    # and the check of a rectification says nothing rather than something wrong
    rect = rectify_calibrated(rig)
    assert rectified_feature_offsets(None, None, rect, left_camera=rig.left, right_camera=rig.right,
                                     matches=junk, threshold_px=0.05).shape == (0,)
    with monkeypatch.context() as m:
        m.setattr(cv2, "findFundamentalMat", lambda *a, **k: (None, None))
        with pytest.raises(CalibrationError, match="could not estimate the fundamental matrix from 50 matches"):
            rectify_uncalibrated(left, right, SIZE)
    monkeypatch.setattr(cv2, "stereoRectifyUncalibrated", lambda *a, **k: (False, None, None))
    with pytest.raises(CalibrationError, match="found no rectifying homographies"):
        rectify_uncalibrated(left, right, SIZE)


def test_fit_refuses_homographies_without_a_common_area():
    with pytest.raises(CalibrationError, match="no area that both images cover"):
        fit_rectified_window(np.array([10.0, 0, 5, 100]), np.array([0.0, 0, 100, 100]), SIZE, 0.0)


# =========================================================================================
# Features
# =========================================================================================
def test_match_features_finds_true_matches():
    rig = scene_rig()
    left_img, right_img = scene_pair()
    left, right = match_features(left_img, right_img)
    assert len(left) > 200
    offsets = np.abs(rectified_offsets(rig, rectify_calibrated(rig), left, right))
    assert np.mean(offsets < 1.0) > 0.9  # SIFT positions are good to a few tenths of a pixel
    empty = match_features(np.zeros((100, 100), np.uint8), np.zeros((100, 100), np.uint8))
    assert empty[0].shape == (0, 2) and empty[1].shape == (0, 2)
    with pytest.raises(InputError, match="left_image: expected an 8-bit grey or colour image, got float64"):
        match_features(left_img.astype(float), right_img)
    with pytest.raises(InputError, match="max_features: expected an integer of at least 8"):
        match_features(left_img, right_img, max_features=3)
    with pytest.raises(InputError, match="ratio: must be between 0 and 1"):
        match_features(left_img, right_img, ratio=1.5)


def test_mutual_ratio_matching_agrees_with_opencv(rng):
    # Descriptors near a shared set, so some pass the ratio test and some do not; chunks
    # of 7 rows exercise the merge of the column-wise best two across chunks.
    base = rng.normal(0, 1, (60, 16)).astype(np.float32)
    d1 = base[rng.permutation(60)[:50]] + rng.normal(0, 0.3, (50, 16)).astype(np.float32)
    d2 = base[rng.permutation(60)[:45]] + rng.normal(0, 0.3, (45, 16)).astype(np.float32)
    i, j = mutual_ratio_matches(d1, d2, 0.75, rows_per_chunk=7)
    bf = cv2.BFMatcher(cv2.NORM_L2)
    fwd = {p[0].queryIdx: p[0].trainIdx for p in bf.knnMatch(d1, d2, k=2) if p[0].distance < 0.75 * p[1].distance}
    bwd = {p[0].queryIdx: p[0].trainIdx for p in bf.knnMatch(d2, d1, k=2) if p[0].distance < 0.75 * p[1].distance}
    want = sorted((a, b) for a, b in fwd.items() if bwd.get(b) == a)
    assert 10 < len(want) < 45
    assert list(zip(i.tolist(), j.tolist(), strict=True)) == want


def test_feature_offsets_catch_a_knocked_camera():
    rig = scene_rig()
    rect = rectify_calibrated(rig)
    cams = {"left_camera": rig.left, "right_camera": rig.right}
    good = rectified_feature_offsets(*scene_pair(), rect, **cams)
    assert len(good) > 200 and np.median(np.abs(good)) < 0.3  # SIFT noise only
    knocked_pair = scene_pair("knocked")
    moved = rectified_feature_offsets(*knocked_pair, rect, **cams)
    # f·θ = 2.1 px at 320x240, as with exact points; SIFT noise on top
    assert_allclose(np.median(np.abs(moved)), rect.focal_px * THETA, rtol=0.2)
    # given the matches, it skips matching and gives the same
    given = rectified_feature_offsets(*knocked_pair, rect, matches=match_features(*knocked_pair), **cams)
    assert_allclose(given, moved, rtol=0, atol=1e-12)
    blank = np.zeros(SCENE.shape, np.uint8)
    assert rectified_feature_offsets(blank, blank, rect, **cams).shape == (0,)
    with pytest.raises(InputError, match="give both cameras or neither"):
        rectified_feature_offsets(blank, blank, rect, left_camera=rig.left)
    with pytest.raises(InputError, match="matches: need the same number of points, got 9 and 8"):
        rectified_feature_offsets(blank, blank, rect, matches=(np.zeros((9, 2)), np.zeros((8, 2))), **cams)


# =========================================================================================
# Maps
# =========================================================================================
@pytest.mark.parametrize("kind", ["bouguet", "bouguet-alpha1", "hartley", "vertical"])
def test_maps_send_rectified_pixels_to_their_source(kind, rng):
    rig = vertical_rig() if kind == "vertical" else horizontal_rig()
    left, right, _ = matches(rig, rng)
    if kind == "hartley":
        rect = rectify_uncalibrated(left, right, SIZE, left_camera=rig.left, right_camera=rig.right)
    else:
        rect = rectify_calibrated(rig, alpha=1.0 if kind.endswith("alpha1") else 0.0)
    rectifier = Rectifier.from_rig(rig, rect)
    for side, (cam, R, P, px) in enumerate(((rig.left, rect.R1, rect.P1, left), (rig.right, rect.R2, rect.P2, right))):
        a = rectify_points(cam, R, P, px)
        inside = np.all((a > 1) & (a < np.array(SIZE.cv) - 2), axis=1)
        assert inside.sum() > 100
        # fixed-point maps store 1/32 px: 0.022 px worst case per axis, plus interpolation
        assert np.abs(sample_map(rectifier, side, a[inside]) - px[inside]).max() < 0.05


BOARD = parse_board("chessboard:9x6:40mm")


@pytest.mark.parametrize("method", ["bouguet", "hartley"])
def test_rectified_images_put_a_board_corner_on_one_row(method, rng):
    rig = horizontal_rig()
    left_from_board = Pose(rotation_about([0.3, 1.0, 0.0], 0.4), [-0.12, -0.08, 1.1])
    options = RenderOptions(supersample=3)
    left_img = render_board(rig.left, BOARD, left_from_board, options=options, rng=np.random.default_rng(1))
    right_img = render_board(rig.right, BOARD, rig.right_from_left @ left_from_board, options=options,
                             rng=np.random.default_rng(2))
    if method == "hartley":
        rect = rectify_uncalibrated(*matches(rig, rng)[:2], SIZE, left_camera=rig.left, right_camera=rig.right)
    else:
        rect = rectify_calibrated(rig)
    rectifier = Rectifier.from_rig(rig, rect)
    left_rect, right_rect = rectifier(left_img, right_img)
    found_l, found_r = detect_board(left_rect, BOARD), detect_board(right_rect, BOARD)
    assert found_l.found and found_r.found
    assert_array_equal(found_l.ids, found_r.ids)
    # the board's corners, known in 3-D, where the rectification puts them
    pts = left_from_board.apply(BOARD.points_board[found_l.ids])
    want_l = rectify_points(rig.left, rect.R1, rect.P1, rig.left.project(pts))
    want_r = rectify_points(rig.right, rect.R2, rect.P2, rig.right.project_from(pts, rig.right_from_left))
    # Rendered, remapped and detected: corner detection on a sharp synthetic board is good to
    # ~0.05 px and the remap (bilinear, 1/32 px maps) blurs but does not move edges; 0.5 px
    # is the requirement and far below the 4 px of a knocked camera.
    assert np.abs(found_l.corners_px - want_l).max() < 0.5
    assert np.abs(found_r.corners_px - want_r).max() < 0.5
    assert np.abs(found_l.corners_px[:, 1] - found_r.corners_px[:, 1]).max() < 0.5


def test_map_cache_returns_the_same_maps():
    rig = horizontal_rig()
    rect = rectify_calibrated(rig)
    a, b = Rectifier.from_rig(rig, rect), Rectifier.from_rig(rig, rectify_calibrated(rig))
    assert b.maps is a.maps and a.key == b.key
    assert not a.maps[0].flags.writeable  # shared, so read-only
    c = Rectifier.from_rig(rig, alpha=1.0)
    assert c.maps is not a.maps and c.key != a.key


def test_rectifier_checks_images_and_cameras():
    rig = horizontal_rig()
    rect = rectify_calibrated(rig)
    rectifier = Rectifier.from_rig(rig, rect)
    img = np.zeros(SIZE.shape + (3,), np.uint8)
    left_rect, right_rect = rectifier(img, img)
    assert left_rect.shape == (480, 640, 3) and right_rect.shape == (480, 640, 3)
    with pytest.raises(InputError, match="right image is 320x240 but the rig's right camera is 640x480"):
        rectifier(img, np.zeros((240, 320), np.uint8))
    with pytest.raises(InputError, match="left image: expected an"):
        rectifier([[0]], img)
    with pytest.raises(InputError, match="rect: expected a Rectification, got StereoRig"):
        Rectifier(rig)
    with pytest.raises(InputError, match="give both cameras or neither"):
        Rectifier(rect, rig.left)
    with pytest.raises(InputError, match="made for a rig's cameras"):
        Rectifier(rect)


def test_save_and_load_maps(tmp_path):
    rig = horizontal_rig()
    rect = rectify_calibrated(rig, alpha=0.5)
    rectifier = Rectifier.from_rig(rig, rect)
    path = rectifier.save_maps(tmp_path / "maps.npz")
    loaded = Rectifier.load_maps(path, rect, rig.left, rig.right)
    for m0, m1 in zip(rectifier.maps, loaded.maps, strict=True):
        assert_array_equal(m0, m1)
    img = render_board(rig.left, BOARD, Pose(np.eye(3), [-0.2, -0.1, 1.0]), options=RenderOptions(supersample=1))
    assert_array_equal(loaded(img, img)[0], rectifier(img, img)[0])

    with pytest.raises(InputError, match="made for a different rectification or cameras"):
        Rectifier.load_maps(path, rectify_calibrated(rig), rig.left, rig.right)
    with pytest.raises(InputError, match="no such file"):
        Rectifier.load_maps(tmp_path / "none.npz", rect, rig.left, rig.right)
    (tmp_path / "junk.npz").write_bytes(b"not a zip file")
    with pytest.raises(FileFormatError, match="not a rectification maps file"):
        Rectifier.load_maps(tmp_path / "junk.npz", rect, rig.left, rig.right)
    with np.load(path) as z:
        fields = dict(z)
    np.savez(tmp_path / "other.npz", **{**fields, "format": np.array("something/9")})
    with pytest.raises(FileFormatError, match="format is 'something/9'"):
        Rectifier.load_maps(tmp_path / "other.npz", rect, rig.left, rig.right)
    small = {k: (v[:10, :10] if k.endswith(("map1", "map2")) else v) for k, v in fields.items()}
    np.savez(tmp_path / "small.npz", **small)
    with pytest.raises(FileFormatError, match="maps are not 640x480"):
        Rectifier.load_maps(tmp_path / "small.npz", rect, rig.left, rig.right)
    assert str(fields["format"]) == MAPS_FORMAT


# =========================================================================================
# The visual check
# =========================================================================================
def test_draw_rectified_pair():
    a = np.full((48, 64), 100, np.uint8)
    b = np.full((48, 64, 3), 50, np.uint8)
    out = draw_rectified_pair(a, b)
    assert out.shape == (48, 128, 3) and out.dtype == np.uint8
    assert_array_equal(out[16, 0], [0, 0, 255])  # BGR red, across both halves
    assert_array_equal(out[16, 127], [0, 0, 255])
    assert_array_equal(out[32, 100], [0, 200, 0])  # the next line in the next colour
    assert_array_equal(out[17, 10], [100, 100, 100])  # grey turned BGR, untouched between lines
    assert_array_equal(out[17, 70], [50, 50, 50])
    stacked = draw_rectified_pair(a, b, step_px=8, vertical=True)
    assert stacked.shape == (96, 64, 3)
    assert_array_equal(stacked[:, 8], np.tile([0, 0, 255], (96, 1)))
    assert_array_equal(stacked[5, 9], [100, 100, 100])
    with pytest.raises(InputError, match="left_rect is 64x48 but right_rect is 32x48"):
        draw_rectified_pair(a, b[:, :32])
    with pytest.raises(InputError, match="step_px: expected an integer of at least 2, got 1"):
        draw_rectified_pair(a, b, step_px=1)
    with pytest.raises(InputError, match="right_rect: expected an 8-bit image, got float32"):
        draw_rectified_pair(a, b.astype(np.float32))
    with pytest.raises(InputError, match="left_rect: expected an"):
        draw_rectified_pair(None, b)


# =========================================================================================
# CLI
# =========================================================================================
def _write(path, image) -> str:
    cv2.imwrite(str(path), image)
    return str(path)


@pytest.fixture
def scene_files(tmp_path):
    rig = scene_rig()
    left, right = scene_pair()
    return rig, _write(tmp_path / "left.png", left), _write(tmp_path / "right.png", right)


def test_cli_hartley_without_a_rig(scene_files, tmp_path, capsys):
    _rig, left, right = scene_files
    out = tmp_path / "out"
    assert main(["rectify", left, right, "-o", str(out), "--method", "hartley"]) == 0
    text = capsys.readouterr().out
    assert "rectified size 320x240 (hartley, from" in text and "baseline unknown" in text
    assert "check:" in text
    for name, shape in (("left_rect.png", (240, 320, 3)), ("right_rect.png", (240, 320, 3)),
                        ("pair_lines.png", (240, 640, 3))):
        image = cv2.imread(str(out / name))
        assert image is not None and image.shape == shape

    # the same pair as one side-by-side file gives the same result
    sbs = _write(tmp_path / "sbs.png", np.hstack([cv2.imread(left), cv2.imread(right)]))
    assert main(["rectify", sbs, "--sbs", "-o", str(tmp_path / "sbs"), "--method", "hartley"]) == 0
    assert_array_equal(cv2.imread(str(tmp_path / "sbs" / "left_rect.png")), cv2.imread(str(out / "left_rect.png")))


@pytest.fixture
def fake_rig_file(monkeypatch):
    """Stands in for io.open_rig: the CLI gets the rig and its rectification as a rig file would hold them."""
    from epipolar.calibration.setups import StereoSetup
    from epipolar.cli import rectify as cli_rectify

    holder = {"rig": scene_rig(), "rect": None}
    monkeypatch.setattr(cli_rectify, "open_rig", lambda path: StereoSetup(rig=holder["rig"],
                                                                          stored_rectification=holder["rect"]))
    return holder


def test_cli_bouguet_with_a_rig(scene_files, fake_rig_file, tmp_path, capsys):
    rig, left, right = scene_files
    out = tmp_path / "out"
    assert main(["rectify", "--rig", "rig.json", left, right, "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "rectified size 320x240 (bouguet, alpha 0" in text and f"baseline {rig.baseline_m:.4f} m" in text
    assert "horizontal rig: matching points share a row" in text
    assert (out / "pair_lines.png").is_file()

    # the rig file's own rectification is used as it is...
    fake_rig_file["rect"] = rectify_calibrated(rig, alpha=1.0)
    assert main(["rectify", "--rig", "rig.json", left, right, "-o", str(out)]) == 0
    assert "from rig.json" in capsys.readouterr().out
    # ...unless --alpha or --method asks for another
    assert main(["rectify", "--rig", "rig.json", left, right, "-o", str(out), "--alpha", "0"]) == 0
    assert "bouguet, alpha 0;" in capsys.readouterr().out
    assert main(["rectify", "--rig", "rig.json", left, right, "-o", str(out), "--method", "hartley"]) == 0
    assert "hartley, from" in capsys.readouterr().out


def test_cli_fails_a_knocked_rig(fake_rig_file, tmp_path, capsys):
    left, right = scene_pair("knocked")  # the images of the moved rig, the file of the old one
    lp, rp = _write(tmp_path / "l.png", left), _write(tmp_path / "r.png", right)
    code = main(["rectify", "--rig", "rig.json", lp, rp, "-o", str(tmp_path / "o"), "--max-offset", "1"])
    captured = capsys.readouterr()
    assert code == 3
    assert "warning: matching points do not share their row" in captured.err
    assert "exceeds --max-offset 1 px" in captured.err
    # the same images rectified by Hartley's method from their own features pass
    code = main(["rectify", "--rig", "rig.json", lp, rp, "-o", str(tmp_path / "h"), "--method", "hartley",
                 "--max-offset", "0.5"])
    assert code == 0


def test_cli_errors(scene_files, fake_rig_file, tmp_path, capsys):
    _rig, left, right = scene_files
    out = str(tmp_path / "out")

    def run(*args) -> tuple[int, str]:
        code = main(["rectify", *args, "-o", out])
        return code, capsys.readouterr().err

    code, err = run("--rig", "rig.json", left)
    assert code == 2 and "give LEFT RIGHT (two sources)" in err
    code, err = run("--rig", "rig.json", left, right, "--sbs")
    assert code == 2 and "no RIGHT" in err
    code, err = run(left, right)
    assert code == 2 and "give --rig rig.json" in err
    odd = _write(tmp_path / "odd.png", np.zeros((10, 21), np.uint8))
    code, err = run("--rig", "rig.json", odd, "--sbs")
    assert code == 1 and err.strip() == (f"error: {odd}: a side-by-side image needs an even width (two equal "
                                         "halves), got 21 px")
    small = _write(tmp_path / "small.png", np.zeros((120, 160), np.uint8))
    code, err = run("--rig", "rig.json", left, small)
    assert code == 1 and err.strip() == "error: right image is 160x120 but the rig's right camera is 320x240"
    code, err = run(left, small, "--method", "hartley")
    assert code == 1 and err.strip() == "error: left image is 320x240 but right image is 160x120"
    (tmp_path / "broken.png").write_bytes(b"")
    code, err = run("--rig", "rig.json", str(tmp_path / "broken.png"), right)
    assert code == 1 and err.startswith("error: left image") and "empty" in err and err.count("\n") == 1
    blank = _write(tmp_path / "blank.png", np.zeros((240, 320), np.uint8))
    code, err = run(blank, blank, "--method", "hartley")
    assert code == 1 and err.strip() == "error: need at least 8 matched points, got 0"


def test_cli_with_real_rig_files(scene_files, tmp_path, capsys):
    rig, left, right = scene_files
    plain = eio.save_rig(tmp_path / "rig.json", rig)
    assert main(["rectify", "--rig", str(plain), left, right, "-o", str(tmp_path / "out")]) == 0
    text = capsys.readouterr().out
    assert f"baseline {rig.baseline_m:.4f} m" in text and "bouguet, alpha 0;" in text

    # a rig file that holds a rectification: it is used as it is
    found = match_features(*scene_pair())
    for n, rect in enumerate((rectify_calibrated(rig, alpha=1.0),
                              rectify_uncalibrated(*found, SCENE, left_camera=rig.left, right_camera=rig.right),
                              rectify_uncalibrated(*found, SCENE))):
        path = eio.save_rig(tmp_path / f"rig_{n}.json", rig, rectification=rect)
        out = tmp_path / f"out_{n}"
        assert main(["rectify", "--rig", str(path), left, right, "-o", str(out)]) == 0
        text = capsys.readouterr().out
        assert f"from {path}" in text and f"focal length {rect.focal_px:.2f} px" in text
        assert ("baseline unknown" in text) == (rect.method is RectifyMethod.HARTLEY)
        cams = (None, None) if rect.raw_pixels else (rig.left, rig.right)
        want = Rectifier(rect, *cams)(*scene_pair())[0]
        assert_array_equal(cv2.imread(str(out / "left_rect.png"), cv2.IMREAD_GRAYSCALE), want)

    (tmp_path / "bad.json").write_text("{}")
    assert main(["rectify", "--rig", str(tmp_path / "bad.json"), left, right, "-o", str(tmp_path / "x")]) == 1
    assert capsys.readouterr().err.startswith("error: ")


def test_fundamental_falls_back_when_magsac_asserts(monkeypatch, rng):
    """OpenCV's USAC MAGSAC++ asserts (cv2.error, an empty model) on some degenerate match sets
    (seen on a Middlebury pair in the check --fix benchmark): RANSAC takes over, and when that
    fails too the caller gets a CalibrationError, never an OpenCV traceback."""
    import cv2

    from epipolar.core.errors import CalibrationError
    from epipolar.stereo.hartley import estimate_fundamental

    a = rng.uniform(0, 640, (200, 2))
    b = a + np.array([-20.0, 0.0]) + rng.normal(0, 0.2, a.shape)  # a pure horizontal shift, 3-D enough below
    b[:, 0] -= 0.05 * a[:, 1]
    real = cv2.findFundamentalMat
    calls = []

    def magsac_asserts(p1, p2, method, *args):
        calls.append(method)
        if method == cv2.USAC_MAGSAC:
            raise cv2.error("(-215:Assertion failed) !model.empty() in function 'setModelParameters'")
        return real(p1, p2, method, *args)

    monkeypatch.setattr(cv2, "findFundamentalMat", magsac_asserts)
    F, inliers = estimate_fundamental(a, b, 1.0, refine=False)
    assert calls[:2] == [cv2.USAC_MAGSAC, cv2.FM_RANSAC] and F.shape == (3, 3) and inliers.sum() > 100

    def always_asserts(*args):
        raise cv2.error("assertion")

    monkeypatch.setattr(cv2, "findFundamentalMat", always_asserts)
    with pytest.raises(CalibrationError, match="could not estimate the fundamental matrix"):
        estimate_fundamental(a, b, 1.0, refine=False)
