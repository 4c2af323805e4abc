"""Disparity: options, the range from the rig, refinement, hole filling, the matcher."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

from conftest import data_dir
from epipolar.core.camera import ImageSize
from epipolar.core.errors import InputError
from epipolar.depth.disparity import (
    DisparityMatcher,
    DisparityOptions,
    LRCheck,
    Matcher,
    Preset,
    SgbmMode,
    compute_disparity,
    disparity_for_depth,
    disparity_range,
)
from epipolar.depth.refine import fill_holes, refine_disparity
from epipolar.stereo.hartley import rectify_uncalibrated
from epipolar.stereo.rectification import rectify_calibrated
from epipolar.synth.cameras import demo_rig


def _texture(shape, rng, *, n_waves=40):
    """A band-limited random texture as a function: exact values at any (x, y)."""
    freq = rng.uniform(0.02, 0.22, (n_waves, 2)) * rng.choice([-1, 1], (n_waves, 2))
    phase = rng.uniform(0, 2 * np.pi, n_waves)
    amp = rng.uniform(0.5, 1.0, n_waves)

    def tex(x, y):
        v = np.zeros(np.broadcast(x, y).shape)
        for k in range(n_waves):
            v += amp[k] * np.cos(2 * np.pi * (freq[k, 0] * x + freq[k, 1] * y) + phase[k])
        return v

    return tex


def _shifted_pair(d, rng, shape=(120, 200), noise=0.5):
    """A rectified pair whose true disparity is ``d`` everywhere (right(x) = left(x + d))."""
    tex = _texture(shape, rng)
    ys, xs = np.mgrid[0 : shape[0], 0 : shape[1]].astype(np.float64)
    left, right = tex(xs, ys), tex(xs + d, ys)
    scale = 40.0 / left.std()
    out = []
    for im in (left, right):
        out.append(np.clip(128 + scale * im + rng.normal(0, noise, im.shape), 0, 255).astype(np.uint8))
    return out[0], out[1]


@pytest.fixture(scope="module")
def rect():
    return rectify_calibrated(demo_rig(image_size=ImageSize(640, 480)))


# --- options --------------------------------------------------------------------------------
def test_presets_differ_and_overrides_apply():
    fast, balanced, quality = (DisparityOptions.preset(p) for p in Preset)
    assert fast.refine_iterations < balanced.refine_iterations < quality.refine_iterations
    assert not fast.fill and balanced.fill
    assert quality.mode is SgbmMode.HH
    o = DisparityOptions.preset("balanced", block_size=7, matcher="bm")
    assert o.block_size == 7 and o.matcher is Matcher.BM
    assert o.to_dict()["matcher"] == "bm"


@pytest.mark.parametrize("kwargs, words", [
    ({"num_disparities": 40}, "multiple of 16"),
    ({"block_size": 4}, "odd"),
    ({"matcher": "bm", "block_size": 3}, "5..255"),
    ({"mode": "fastest"}, "not one of"),
    ({"p1": 100, "p2": 50}, "larger than p1"),
    ({"refine_window": 2}, "refine_window"),
    ({"lr_tolerance_px": 0}, "positive"),
    ({"block_size": 5.0}, "whole number"),
])
def test_bad_options_are_refused(kwargs, words):
    with pytest.raises(InputError, match=words):
        DisparityOptions(**kwargs)


def test_unknown_preset_or_field_is_refused():
    with pytest.raises(InputError, match="not one of"):
        DisparityOptions.preset("best")
    with pytest.raises(InputError, match="unknown disparity option"):
        DisparityOptions.preset("fast", num_disparity=64)


# --- the range ------------------------------------------------------------------------------
def test_disparity_for_depth_is_f_times_b_over_z(rect):
    fb = rect.focal_px * rect.baseline_m
    z = np.array([0.7, 1.0, 3.3, 10.0])
    np.testing.assert_allclose(disparity_for_depth(rect, z), fb / z, rtol=1e-12)


def test_range_covers_the_working_range(rect):
    lo, num = disparity_range(rect, 1.0, 10.0)
    fb = rect.focal_px * rect.baseline_m
    assert num % 16 == 0
    assert lo <= fb / 10.0 - 1 and lo + num >= fb / 1.0 + 1
    assert num - 16 < fb / 1.0 - fb / 10.0 + 2 * 2 + 2  # not wider than needed (margins of 2 px)
    lo_inf, num_inf = disparity_range(rect, 2.0, math.inf)
    assert lo_inf <= 0 < fb / 2.0 < lo_inf + num_inf


def test_range_errors(rect):
    with pytest.raises(InputError, match="near < far"):
        disparity_range(rect, 5.0, 2.0)
    with pytest.raises(InputError, match="near < far"):
        disparity_range(rect, 0.0, 2.0)
    with pytest.raises(InputError, match="move the near limit"):
        disparity_range(rect, 0.05, 10.0)
    with pytest.raises(InputError, match="number of metres"):
        disparity_range(rect, "1m", 10.0)


def test_range_needs_a_metric_q(rng):
    pts = rng.uniform(0, 600, (40, 2))
    hartley = rectify_uncalibrated(pts, pts + [[20.0, 0.0]] + rng.normal(0, 0.1, pts.shape), ImageSize(640, 480))
    with pytest.raises(InputError, match="no metric Q"):
        disparity_range(hartley, 1.0, 10.0)


# --- refinement -----------------------------------------------------------------------------
@pytest.mark.parametrize("d", [3.25, 7.4, 12.5, 20.8])
def test_refinement_removes_pixel_locking(d, rng):
    left, right = _shifted_pair(d, rng)
    plain = compute_disparity(left, right, DisparityOptions(refine_iterations=0, fill=False))
    refined = compute_disparity(left, right, DisparityOptions(refine_iterations=2, fill=False))
    inner = (slice(10, -10), slice(40, -10))  # away from the borders and SGBM's left strip
    err_plain = np.nanmedian(plain.disparity[inner]) - d
    err_refined = np.nanmedian(refined.disparity[inner]) - d
    assert abs(err_refined) < 0.01
    assert np.nanmedian(np.abs(refined.disparity[inner] - d)) < 0.02
    if d in (3.25, 7.4, 20.8):  # not at a half pixel, where SGBM's parabola happens to be unbiased
        assert abs(err_plain) > 0.05, "the test would not show the bias"


def test_refinement_ignores_gain_and_offset_between_cameras(rng):
    left, right = _shifted_pair(7.3, rng)
    right = np.clip(right.astype(float) * 0.8 + 25, 0, 255).astype(np.uint8)
    d = compute_disparity(left, right, DisparityOptions(fill=False)).disparity[10:-10, 40:-10]
    assert abs(np.nanmedian(d) - 7.3) < 0.02


def test_refinement_leaves_holes_and_far_moves_alone(rng):
    left, right = _shifted_pair(5.0, rng)
    start = np.full(left.shape, 5.0, np.float32)
    start[50:60, 100:110] = np.nan
    start[20, 150] = 9.0  # a wrong value the window cannot fix within 0.5 px: kept as is
    out = refine_disparity(left, right, start, iterations=3)
    assert np.isnan(out[50:60, 100:110]).all()
    assert out[20, 150] == 9.0
    assert np.nanmedian(np.abs(out[10:-10, 20:-20] - 5.0)) < 0.02
    np.testing.assert_array_equal(refine_disparity(left, right, start, iterations=0), start)


# --- holes ----------------------------------------------------------------------------------
def test_fill_takes_the_farther_neighbour():
    d = np.array([[5.0, np.nan, np.nan, 3.0, np.nan],
                  [np.nan, 2.0, np.nan, np.nan, 7.0],
                  [np.nan] * 5], dtype=np.float32)
    out = fill_holes(d)
    np.testing.assert_array_equal(out[0], [5, 3, 3, 3, 3])
    np.testing.assert_array_equal(out[1], [2, 2, 2, 2, 7])
    assert np.isnan(out[2]).all()
    assert np.isnan(d[0, 1]), "the input is not changed"


# --- the matcher ----------------------------------------------------------------------------
def test_matcher_output_is_float_pixels_with_marked_holes(rng):
    left, right = _shifted_pair(6.0, rng)
    result = DisparityMatcher(DisparityOptions())(left, right)
    assert result.disparity.dtype == np.float32 and result.shape == left.shape
    assert not result.measured[:, :6].any(), "columns 0-5 match left of the right image: unseen, unmeasured"
    assert result.valid[:, :6].all(), "... but filled"
    assert result.filled[:, :6].all() and not result.filled[result.measured].any()
    assert 0.9 < result.measured_fraction < 1.0 and result.valid_fraction == 1.0
    assert np.isnan(result.measured_only()[:, :6]).all()
    assert set(result.time_s) >= {"match", "refine", "fill", "total"}


def test_the_left_strip_is_measured_where_the_right_camera_saw_it(rng):
    """OpenCV's matchers leave the first min + num columns unmeasured (here 64 of 200); padded,
    only the columns whose match lies left of the right image (x < d = 6), or whose refinement
    window would reach past its edge (4 px more), stay so."""
    left, right = _shifted_pair(6.0, rng)
    options = DisparityOptions(fill=False)
    padded = DisparityMatcher(options)(left, right)
    plain = DisparityMatcher(dataclasses.replace(options, edge_padding=False))(left, right)
    assert not plain.measured[:, :64].any()  # OpenCV's own blind strip
    assert not padded.measured[:, :10].any() and padded.measured[:, 10:64].mean() > 0.97
    assert abs(float(np.nanmedian(padded.measured_only()[:, 10:64])) - 6.0) < 0.02
    both = padded.measured & plain.measured
    # the rest is unchanged but for the few columns where the plain matcher's own edge begins
    assert np.percentile(np.abs(padded.disparity[both] - plain.disparity[both]), 99) < 0.1
    # negative disparities: the right strip is the blind one, and is padded alike
    neg = DisparityMatcher(DisparityOptions(fill=False, min_disparity=-32, num_disparities=32))(right, left)
    assert neg.measured[:, -60:-10].mean() > 0.97 and not neg.measured[:, -10:].any()
    bm = DisparityMatcher(DisparityOptions(matcher="bm", block_size=9, fill=False, texture_threshold=0))(left, right)
    assert bm.measured[:, 12:64].mean() > 0.9


def test_min_disparity_is_honoured(rng):
    left, right = _shifted_pair(20.4, rng)
    d = compute_disparity(left, right, DisparityOptions(min_disparity=16, num_disparities=16)).measured_only()
    assert abs(np.nanmedian(d) - 20.4) < 0.02
    assert np.nanmin(d) >= 15.5


def test_vertical_rig_is_matched_along_columns(rng):
    left, right = _shifted_pair(6.5, rng, shape=(200, 120))
    horizontal = compute_disparity(left, right, DisparityOptions(fill=False))
    vertical = compute_disparity(left.T.copy(), right.T.copy(), DisparityOptions(fill=False), vertical=True)
    np.testing.assert_array_equal(vertical.measured, horizontal.measured.T)
    np.testing.assert_allclose(vertical.disparity, horizontal.disparity.T, equal_nan=True)


def test_bm_takes_colour_and_full_lr_check_removes_inconsistent_pixels(rng):
    left, right = _shifted_pair(8.2, rng)
    colour = [cv2.cvtColor(im, cv2.COLOR_GRAY2BGR) for im in (left, right)]
    bm = compute_disparity(*colour, DisparityOptions(matcher="bm", block_size=9, fill=False))
    assert abs(np.nanmedian(bm.disparity) - 8.2) < 0.05
    # A full check keeps a consistent pair and removes most of a pair that does not correspond.
    loose = {"fill": False, "uniqueness_ratio": 0, "speckle_window": 0}
    kept = compute_disparity(left, right, DisparityOptions(lr_check=LRCheck.FULL, **loose)).measured_fraction
    off = compute_disparity(left, right, DisparityOptions(lr_check=LRCheck.OFF, **loose)).measured_fraction
    assert kept > 0.9 * off
    left, _ = _shifted_pair(0.0, rng, shape=(120, 400))
    other, _ = _shifted_pair(0.0, np.random.default_rng(99), shape=(120, 400))
    off = compute_disparity(left, other, DisparityOptions(lr_check=LRCheck.OFF, **loose)).measured_fraction
    full = compute_disparity(left, other, DisparityOptions(lr_check=LRCheck.FULL, **loose)).measured_fraction
    assert off > 0.5 and full < 0.6 * off


def test_wls_gives_a_confidence_map(rng):
    left, right = _shifted_pair(6.0, rng)
    result = compute_disparity(left, right, DisparityOptions(wls=True))
    assert result.confidence is not None and result.confidence.shape == left.shape
    assert result.confidence.min() >= 0.0 and result.confidence.max() <= 1.0
    assert abs(np.nanmedian(result.measured_only()) - 6.0) < 0.02


@pytest.mark.parametrize("left, right, words", [
    (np.zeros((50, 80), np.uint16), np.zeros((50, 80), np.uint16), "8-bit"),
    (np.zeros((50, 80), np.uint8), np.zeros((50, 90), np.uint8), "differ in size"),
    (np.zeros((50, 80, 4), np.uint8), np.zeros((50, 80, 4), np.uint8), "image"),
    ("left.png", np.zeros((50, 80), np.uint8), "image"),
    (np.zeros((50, 60), np.uint8), np.zeros((50, 60), np.uint8), "does not fit"),
])
def test_bad_images_are_refused(left, right, words):
    with pytest.raises(InputError, match=words):
        compute_disparity(left, right)


def test_options_must_be_options():
    with pytest.raises(InputError, match="DisparityOptions"):
        DisparityMatcher({"block_size": 5})


# --- real data ------------------------------------------------------------------------------
@pytest.mark.realdata
def test_middlebury_beats_plain_sgbm_by_filling_its_holes():
    from epipolar.depth.evaluation import evaluate_disparity
    from epipolar.io.middlebury import middlebury_scenes

    scenes = middlebury_scenes(data_dir("middlebury"))
    ours, plain = [], []
    for scene in scenes:
        num = int(math.ceil(scene.ndisp / 16) * 16)
        result = compute_disparity(scene.left, scene.right, DisparityOptions.preset("balanced").with_range(0, num))
        ours.append(evaluate_disparity(result.disparity, scene.disparity, mask=scene.mask).bad_at(2.0))
        sgbm = cv2.StereoSGBM_create(0, num, 5, P1=8 * 3 * 25, P2=32 * 3 * 25, disp12MaxDiff=1, uniquenessRatio=10,
                                     speckleWindowSize=100, speckleRange=2, mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)
        raw = sgbm.compute(scene.left, scene.right).astype(np.float32) / 16
        raw[raw < 0] = np.nan
        plain.append(evaluate_disparity(raw, scene.disparity, mask=scene.mask).bad_at(2.0))
    assert len(scenes) == 6
    assert np.mean(ours) <= 0.125
    assert all(o <= p for o, p in zip(ours, plain)), list(zip(ours, plain))
