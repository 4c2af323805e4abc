"""Tests of epipolar.calibration: known cameras come back, with honest uncertainties and verdicts.

Most tests build detections directly from the true projection of the board plus Gaussian
noise (fast, exact truth); one renders images, so that detection noise is real; the last
ones run on the real data sets in ../shared/data and skip when they are absent.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from conftest import data_dir
from epipolar import (
    CalibrationError,
    CameraModel,
    ImageSize,
    InputError,
    LensModel,
    Pose,
    parse_board,
)
from epipolar.calibration.grading import GradeOptions, grade_calibration
from epipolar.calibration.mono import calibrate_camera
from epipolar.calibration.types import CalibrationOptions, MonoCalibration
from epipolar.calibration.uncertainty_types import UseRegion
from epipolar.calibration.view_groups import same_pose_groups
from epipolar.core.geometry import rotation_about, tilt_angle
from epipolar.core.quality import Severity, Verdict
from epipolar.detection.detect import detect_board, detect_images
from epipolar.detection.types import Detection, DetectionStatus
from epipolar.io.camera_file import calibration_from_dict, camera_to_dict
from epipolar.io.fields import jsonable
from epipolar.synth.boards import board_corners_px, random_board_poses, render_board
from epipolar.synth.calibration_sets import render_calibration_set
from epipolar.synth.cameras import demo_camera
from epipolar.synth.options import RenderOptions
from epipolar.targets.board import Board

SIZE = ImageSize(640, 480)
CHESS = parse_board("chessboard:9x6:20mm")


# --- helpers -------------------------------------------------------------------------------
def synthetic_detections(camera: CameraModel, poses, sigma_px: float, rng: np.random.Generator, *,
                         board: Board = CHESS, sharpness_px: float = 2.0) -> list[Detection]:
    """What a detector would report: the true corners plus N(0, sigma_px²) on each axis."""
    out = []
    for k, pose in enumerate(poses):
        ids, corners_px = board_corners_px(camera, board, pose)
        corners_px = corners_px + rng.normal(0.0, sigma_px, corners_px.shape)
        out.append(Detection(name=f"view_{k:02d}.png", status=DetectionStatus.FOUND, reason=None, image_size=camera.image_size,
                             corners_px=corners_px, ids=ids,
                             detector="classic", sharpness_px=sharpness_px))
    return out


def intrinsics_error(calib: MonoCalibration, truth: CameraModel) -> np.ndarray:
    """(4,) estimated minus true fx, fy, cx, cy, px."""
    return np.array([calib.camera.fx - truth.fx, calib.camera.fy - truth.fy,
                     calib.camera.cx - truth.cx, calib.camera.cy - truth.cy])


def intrinsics_std(calib: MonoCalibration) -> np.ndarray:
    """(4,) reported std of fx, fy, cx, cy, px."""
    return np.array([calib.K_std[0, 0], calib.K_std[1, 1], calib.K_std[0, 2], calib.K_std[1, 2]])


def expected_rms_px(sigma_px: float, n_corners: int, n_params: int) -> float:
    """E[rms] of a least-squares fit: SSR ~ sigma² chi²(2N - p), and rms² = SSR / N."""
    return sigma_px * math.sqrt((2 * n_corners - n_params) / n_corners)


def refit_pose(camera: CameraModel, points_b: np.ndarray, corners_px: np.ndarray, pose: Pose) -> Pose:
    """Gauss-Newton on the pixel error over the 6 pose parameters (numerical Jacobian)."""
    x = np.concatenate([pose.rvec, pose.t])
    for _ in range(10):
        here = camera.project_from(points_b, Pose.from_rvec_tvec(x[:3], x[3:]))
        J = np.empty((here.size, 6))
        for j in range(6):
            dx = np.zeros(6)
            dx[j] = 1e-7
            J[:, j] = ((camera.project_from(points_b, Pose.from_rvec_tvec(x[:3] + dx[:3], x[3:] + dx[3:])) - here)
                       .reshape(-1) / 1e-7)
        x = x + np.linalg.lstsq(J, (corners_px - here).reshape(-1), rcond=None)[0]
    return Pose.from_rvec_tvec(x[:3], x[3:])


def projection_error_px(estimated: CameraModel, truth: CameraModel, rng: np.random.Generator) -> np.ndarray:
    """|estimated - true| pixel position of board corners in fresh views (pose refitted to the estimate).

    Individual high-order coefficients are ill-determined (they trade against each other
    and against K), so the model is judged by what it is used for: where it puts points.
    """
    errors = []
    for pose in random_board_poses(truth, CHESS, 12, rng=rng):
        ids, corners_px = board_corners_px(truth, CHESS, pose)
        points_b = CHESS.points_board[ids]
        fitted = refit_pose(estimated, points_b, corners_px, pose)
        errors.append(np.linalg.norm(estimated.project_from(points_b, fitted) - corners_px, axis=1))
    return np.concatenate(errors)


def codes(calib: MonoCalibration) -> list[str]:
    return [r.code for r in calib.reasons]


def reason(calib: MonoCalibration, code: str):
    found = [r for r in calib.reasons if r.code == code]
    assert found, f"no {code!r} among {codes(calib)}"
    return found[0]


def facing_pose(camera: CameraModel, target_px, distance_m: float, tilt_deg: float, tilt_axis: float,
                roll: float = 0.0) -> Pose:
    """The board's centre on the ray through ``target_px`` at ``distance_m`` (along z), its normal
    tilted ``tilt_deg`` from the optical axis."""
    x0, y0, x1, y1 = CHESS.extent_m()
    centre_b = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    ray = camera.unproject(np.array([target_px], dtype=float))[0]
    R = (rotation_about([math.cos(tilt_axis), math.sin(tilt_axis), 0.0], math.radians(tilt_deg))
         @ rotation_about([0.0, 0.0, 1.0], roll))
    return Pose(R, distance_m * ray / ray[2] - R @ centre_b)


# --- round trips ---------------------------------------------------------------------------
# Per model: corner noise, number of views and tolerances on (fx, fy, cx, cy) in px. The
# tolerances are about 4x the spread of the estimates over seeds at that noise (measured
# with 20 views of 9x6 corners at 640x480, fx = 500 px, fisheye fx = 214 px), so a correct
# solver passes whatever the seed, and a bias of a few std fails.
ROUND_TRIPS = {
    # 0.15 px noise: fx, fy std about 1 px, cx, cy about 1.5 px
    "standard": (0.15, 20, (4.0, 4.0, 6.0, 6.0)),
    # the extra coefficients cost little: fx, fy std 1-1.3 px, cx, cy 1.3-2 px
    "rational": (0.15, 20, (5.0, 5.0, 8.0, 8.0)),
    # s1..s4 trade against the principal point: cx, cy std 2-2.7 px. With 20 views some pose
    # sets leave fx free by ±20 px (chi² changes by less than 1 over 490-540 px); 30 make it
    # well posed (fx std about 1 px)
    "thin-prism": (0.15, 30, (5.0, 5.0, 10.0, 10.0)),
    # tau_x, tau_y trade against the principal point so much (cx, cy std 1-30 px depending on
    # the poses) that only fx, fy (std about 1 px at 0.1 px noise, 25 views) get a noise tolerance;
    # cx, cy are held to their reported std alone
    "tilted": (0.1, 25, (4.0, 4.0, math.inf, math.inf)),
    # fx = 214 px: fx, fy std 0.2-0.3 px, cx, cy 0.15-0.3 px
    "fisheye": (0.15, 20, (1.2, 1.2, 1.2, 1.2)),
}


@pytest.mark.parametrize("model", list(ROUND_TRIPS))
def test_round_trip_recovers_the_camera(model, rng):
    sigma_px, n_views, tolerance_px = ROUND_TRIPS[model]
    truth = demo_camera(model, image_size=SIZE)
    # partly visible boards reach the image corners, so the set is well posed
    poses = random_board_poses(truth, CHESS, n_views, rng=rng, fully_visible=False)
    detections = synthetic_detections(truth, poses, sigma_px, rng)
    calib = calibrate_camera(detections, CHESS, options=CalibrationOptions(model=LensModel(model)))

    assert calib.n_used == n_views
    assert calib.camera.model is LensModel(model)
    error, std = intrinsics_error(calib, truth), intrinsics_std(calib)
    assert np.all(np.abs(error) <= tolerance_px), (error, std)
    assert np.all(np.abs(error) <= 3 * std), (error, std)
    # the fit's RMS is the injected noise, less the share the parameters absorb (5 % = 3 sampling std)
    n_corners = sum(len(d.ids) for d in detections)
    expected = expected_rms_px(sigma_px, n_corners, 4 + truth.model.n_dist + 6 * n_views)
    assert calib.rms_px == pytest.approx(expected, rel=0.05)
    assert calib.holdout_rms_px == pytest.approx(expected, rel=0.10)
    # over the part of the image the partly visible boards cover (a tenth of margin) every model is good
    inner = grade_calibration(calib, GradeOptions(use_region=UseRegion(64, 48, 575, 431)))
    assert inner.verdict is Verdict.GOOD, inner.reasons
    assert codes(inner) == ["ok"]
    # over the whole image the four exact corners count (no board reaches the very corner pixel): the
    # verdict is good exactly when the worst figure is within the corner limit and no richer model costs it
    u = calib.uncertainty
    th = CalibrationOptions().thresholds
    within = u.worst_px <= max(th.projection_warn_px, th.projection_corner_ratio * u.centre_px)
    assert (calib.verdict is Verdict.GOOD) == (within and "model-too-rich" not in codes(calib)), calib.reasons
    assert calib.verdict is Verdict.GOOD or any(f"{u.worst_px:.2f} px" in r.message for r in calib.reasons)
    # the model averages the noise of about 1000 corners: it puts points within a fraction of
    # one corner's noise of the truth (measured: max 0.05-0.11 px, RMS 0.01-0.02 px at 0.15 px)
    error_px = projection_error_px(calib.camera, truth, np.random.default_rng(7))
    assert error_px.max() <= sigma_px
    assert math.sqrt(np.mean(error_px**2)) <= sigma_px / 4


def test_reported_uncertainty_is_honest():
    """Over seeds, (estimate - truth) / reported std of fx, fy, cx, cy has an RMS near 1.

    20 seeds give 80 ratios (fx and fy are strongly correlated, so fewer independent ones):
    the RMS of a well-calibrated std then lies within about ±20 % of 1. Measured over 100
    seeds: 0.93 for the reported max(formal, jackknife), 1.08 for the formal std alone and
    1.12 for the jackknife alone.
    """
    truth = demo_camera("standard", image_size=SIZE)
    ratios = []
    for seed in range(20):
        rng = np.random.default_rng([seed, 7])
        poses = random_board_poses(truth, CHESS, 20, rng=rng)
        calib = calibrate_camera(synthetic_detections(truth, poses, 0.15, rng), CHESS)
        assert calib.std_method == "max(formal, jackknife)"
        ratios.append(intrinsics_error(calib, truth) / intrinsics_std(calib))
    rms_ratio = math.sqrt(float(np.mean(np.square(ratios))))
    assert 0.7 <= rms_ratio <= 1.5


def test_formal_std_alone_when_too_few_views_to_crossvalidate(rng):
    truth = demo_camera("standard", image_size=SIZE)
    poses = random_board_poses(truth, CHESS, 3, rng=rng)
    calib = calibrate_camera(synthetic_detections(truth, poses, 0.15, rng), CHESS)
    assert calib.std_method == "formal"
    assert calib.holdout_rms_px is None
    assert "no-holdout" in codes(calib)
    assert np.all(intrinsics_std(calib) > 0)


def test_fixed_parameters_have_zero_std(rng):
    truth = demo_camera("standard", image_size=SIZE)
    detections = synthetic_detections(truth, random_board_poses(truth, CHESS, 12, rng=rng, fully_visible=False),
                                      0.15, rng)
    calib = calibrate_camera(detections, CHESS, options=CalibrationOptions(fix_principal_point=True,
                                                                           zero_tangent_dist=True))
    # OpenCV fixes the principal point at the image centre, (w - 1) / 2, (h - 1) / 2
    assert calib.camera.cx == pytest.approx((SIZE.width - 1) / 2, abs=1e-9)
    assert calib.camera.cy == pytest.approx((SIZE.height - 1) / 2, abs=1e-9)
    assert calib.K_std[0, 2] == 0 and calib.K_std[1, 2] == 0
    assert_array_equal(calib.camera.dist[2:4], [0.0, 0.0])
    assert_array_equal(calib.dist_std[2:4], [0.0, 0.0])
    assert np.all(calib.dist_std[[0, 1, 4]] > 0)


def test_fix_k3_keeps_k3_at_zero_with_zero_std(rng):
    truth = demo_camera("standard", image_size=SIZE)
    truth = CameraModel(SIZE, LensModel.STANDARD, truth.K, np.r_[truth.dist[:4], 0.0])  # a lens without k3
    detections = synthetic_detections(truth, random_board_poses(truth, CHESS, 12, rng=rng, fully_visible=False),
                                      0.15, rng)
    calib = calibrate_camera(detections, CHESS, options=CalibrationOptions(fix_k3=True))
    assert calib.camera.dist[4] == 0.0 and calib.dist_std[4] == 0.0  # CALIB_FIX_K3, as Bouguet's toolbox
    assert np.all(calib.dist_std[:4] > 0)
    error = intrinsics_error(calib, truth)
    assert np.all(np.abs(error) <= [4.0, 4.0, 6.0, 6.0])  # the standard round trip's tolerances
    with pytest.raises(InputError, match="fix_k3: the fisheye model's k1..k4 are Kannala-Brandt terms"):
        CalibrationOptions(model="fisheye", fix_k3=True)


def test_fixed_aspect_ratio_round_trip(rng):
    demo = demo_camera("standard", image_size=SIZE)
    K = demo.K.copy()
    K[1, 1] = K[0, 0]  # square pixels, as the constraint assumes
    truth = CameraModel(SIZE, LensModel.STANDARD, K, demo.dist)
    detections = synthetic_detections(truth, random_board_poses(truth, CHESS, 15, rng=rng, fully_visible=False),
                                      0.15, rng)
    calib = calibrate_camera(detections, CHESS, options=CalibrationOptions(fix_aspect_ratio=True))
    # without a starting K, OpenCV keeps fx / fy = 1; fx and fy are one parameter with one std
    assert calib.camera.fx == pytest.approx(calib.camera.fy, rel=1e-12)
    assert calib.K_std[0, 0] == pytest.approx(calib.K_std[1, 1], rel=1e-9)
    error, std = intrinsics_error(calib, truth), intrinsics_std(calib)
    assert np.all(np.abs(error) <= [4.0, 4.0, 6.0, 6.0])  # the standard round trip's tolerances
    assert np.all(np.abs(error) <= 3 * std)
    assert np.all(std > 0)


def test_fisheye_honours_a_fixed_principal_point(rng):
    truth = demo_camera("fisheye", image_size=SIZE)
    detections = synthetic_detections(truth, random_board_poses(truth, CHESS, 8, rng=rng), 0.15, rng)
    calib = calibrate_camera(detections, CHESS, options=CalibrationOptions(model=LensModel.FISHEYE,
                                                                           fix_principal_point=True))
    assert calib.camera.cx == pytest.approx((SIZE.width - 1) / 2, abs=1e-9)
    assert calib.camera.cy == pytest.approx((SIZE.height - 1) / 2, abs=1e-9)
    assert calib.K_std[0, 2] == 0 and calib.K_std[1, 2] == 0


# --- outliers ------------------------------------------------------------------------------
def _outlier_set(rng):
    truth = demo_camera("standard", image_size=SIZE)
    poses = random_board_poses(truth, CHESS, 20, rng=rng, fully_visible=False)
    return truth, poses, synthetic_detections(truth, poses, 0.15, rng)


def test_clean_data_drops_nothing(rng):
    _, _, detections = _outlier_set(rng)
    calib = calibrate_camera(detections, CHESS)
    assert all(v.used and v.n_outliers == 0 and v.inlier.all() for v in calib.views)
    assert not {"views-skipped", "corners-dropped"} & set(codes(calib))


def test_displaced_corners_are_dropped(rng):
    truth, _, detections = _outlier_set(rng)
    bad = [0, 10, 20, 30]
    corners = detections[3].corners_px.copy()
    corners[bad] += [[5.0, -4.0], [-6.0, 3.0], [4.0, 5.0], [-5.0, -5.0]]  # 6-8 px, 40-50 noise sigmas
    detections[3] = detections[3].replace(corners_px=corners)
    calib = calibrate_camera(detections, CHESS)

    view = calib.views[3]
    assert view.used and view.n_outliers == len(bad)
    assert_array_equal(np.flatnonzero(~view.inlier), bad)
    assert "dropped as outliers" in view.reason
    assert sum(v.n_outliers for v in calib.views) == len(bad)
    assert "corners-dropped" in codes(calib)
    error = intrinsics_error(calib, truth)
    assert np.all(np.abs(error) <= [4.0, 4.0, 6.0, 6.0])  # the standard round trip's tolerances
    assert np.all(np.abs(error) <= 3 * intrinsics_std(calib))


def _another_camera(d: Detection, truth: CameraModel, pose: Pose, rng) -> Detection:
    """The board seen through another lens (30 % longer focal length, other distortion)."""
    other = CameraModel(SIZE, LensModel.STANDARD, truth.K * [[1.3], [1.3], [1.0]], [0.3, 0, 0, 0, 0])
    corners = other.project_from(CHESS.points_board[d.ids], pose)
    return d.replace(corners_px=corners + rng.normal(0.0, 0.15, corners.shape))


def _shuffled(d: Detection, truth: CameraModel, pose: Pose, rng) -> Detection:
    """Corners matched to the wrong board points."""
    return d.replace(corners_px=d.corners_px[rng.permutation(len(d.ids))])


def _bent(d: Detection, truth: CameraModel, pose: Pose, rng) -> Detection:
    """A sheet curling off its backing: bowed by about 5 cm at the corners of a 20 cm board."""
    points_b = CHESS.points_board[d.ids].copy()
    centre = CHESS.points_board[:, :2].mean(axis=0)
    points_b[:, 2] = -5.0 * np.sum((points_b[:, :2] - centre) ** 2, axis=1)
    return d.replace(corners_px=truth.project_from(points_b, pose))


# Corners of another pose of the same board are no outlier: they are a view like any other.
@pytest.mark.parametrize("corrupt", [_another_camera, _shuffled, _bent])
def test_a_wrong_view_is_dropped(corrupt, rng):
    truth, poses, detections = _outlier_set(rng)
    detections[3] = corrupt(detections[3], truth, poses[3], rng)
    calib = calibrate_camera(detections, CHESS)

    assert not calib.views[3].used
    assert "outlier" in calib.views[3].reason
    assert calib.n_used == 19
    assert all(v.n_outliers == 0 for v in calib.used_views)
    assert "views-skipped" in codes(calib)
    error = intrinsics_error(calib, truth)
    assert np.all(np.abs(error) <= [4.0, 4.0, 6.0, 6.0])
    assert np.all(np.abs(error) <= 3 * intrinsics_std(calib))


@pytest.mark.parametrize(("n_views", "n_bad", "max_dropped"), [(4, 1, 0), (10, 3, 2)])
def test_views_dropped_are_at_most_a_fifth(n_views, n_bad, max_dropped, rng):
    truth = demo_camera("standard", image_size=SIZE)
    poses = random_board_poses(truth, CHESS, n_views, rng=rng)
    detections = synthetic_detections(truth, poses, 0.15, rng)
    for k in range(n_bad):
        detections[k] = _shuffled(detections[k], truth, poses[k], rng)
    calib = calibrate_camera(detections, CHESS)
    dropped = [v for v in calib.views if not v.used]
    assert len(dropped) == max_dropped
    assert calib.n_used >= 3
    assert all("outlier" in v.reason for v in dropped)


# --- verdicts ------------------------------------------------------------------------------
def test_few_views_is_a_warning(rng):
    truth = demo_camera("standard", image_size=SIZE)
    detections = synthetic_detections(truth, random_board_poses(truth, CHESS, 8, rng=rng, fully_visible=False),
                                      0.15, rng)
    calib = calibrate_camera(detections, CHESS)
    assert reason(calib, "few-views").severity is Severity.WARNING
    assert "only 8 views" in reason(calib, "few-views").message
    assert calib.verdict is Verdict.USABLE


def test_fewer_than_three_views_raise(rng):
    truth = demo_camera("standard", image_size=SIZE)
    detections = synthetic_detections(truth, random_board_poses(truth, CHESS, 2, rng=rng), 0.15, rng)
    detections.append(Detection(name="empty.png", status=DetectionStatus.NO_BOARD,
                                reason="no chessboard of 9x6 inner corners found",
                                image_size=SIZE))
    with pytest.raises(CalibrationError, match=r"need at least 3 views with a detected board, got 2 of 3 images "
                                               r"\(1 no-board\); first reason: no chessboard"):
        calibrate_camera(detections, CHESS)


def test_frontoparallel_views(rng):
    truth = demo_camera("standard", image_size=SIZE)
    poses = [facing_pose(truth, (u * SIZE.width, v * SIZE.height), d, tilt_deg=rng.uniform(0, 8),
                         tilt_axis=rng.uniform(0, 2 * np.pi), roll=rng.uniform(-0.3, 0.3))
             for u in (0.3, 0.5, 0.7) for v in (0.35, 0.5, 0.65) for d in (0.4, 0.55)]
    assert all(math.degrees(tilt_angle(p)) < 10 for p in poses)
    calib = calibrate_camera(synthetic_detections(truth, poses, 0.15, rng), CHESS)
    assert all(v.tilt_deg < 10 for v in calib.used_views)
    found = reason(calib, "frontoparallel")
    # without tilt the focal length is undetermined: its std is a large share of it
    assert found.severity is Severity.PROBLEM
    assert calib.K_std[0, 0] / calib.camera.fx > CalibrationOptions().thresholds.max_focal_rel_std
    assert calib.verdict is Verdict.POOR


def test_image_corners_not_covered(rng):
    truth = demo_camera("standard", image_size=SIZE)
    centre = (SIZE.width / 2, SIZE.height / 2)
    poses = [facing_pose(truth, centre, rng.uniform(0.4, 0.6), tilt_deg=rng.uniform(20, 45),
                         tilt_axis=rng.uniform(0, 2 * np.pi), roll=rng.uniform(-0.3, 0.3)) for _ in range(15)]
    calib = calibrate_camera(synthetic_detections(truth, poses, 0.15, rng), CHESS)
    found = reason(calib, "corners-uncovered")
    assert found.severity is Severity.WARNING
    assert all(corner in found.message for corner in ("top-left", "top-right", "bottom-left", "bottom-right"))


def test_a_model_too_weak_for_the_lens_leaves_structured_residuals(rng):
    # a wide lens (fx = 380 px at 640 px, 80° across) with a strong rational distortion that the
    # standard model cannot follow anywhere in the image
    K = [[380.0, 0.0, 323.0], [0.0, 379.6, 237.0], [0.0, 0.0, 1.0]]
    dist = [2.0, 0.5, 0.0, 0.0, 0.0, 2.6, 1.2, 0.1]
    camera = CameraModel(SIZE, LensModel.RATIONAL, K, dist)
    detections = synthetic_detections(camera, random_board_poses(camera, CHESS, 12, rng=rng, fully_visible=False),
                                      0.15, rng)
    weak = calibrate_camera(detections, CHESS)
    found = reason(weak, "residuals-structured")
    assert found.severity is Severity.WARNING
    assert "try --model rational" in found.message
    right = calibrate_camera(detections, CHESS, options=CalibrationOptions(model=LensModel.RATIONAL))
    assert "residuals-structured" not in codes(right)
    assert right.rms_px < 0.5 * weak.rms_px  # measured 0.21 against 0.70 px
    # the right model fits to the noise: rms about sqrt(2) * 0.15 px (10 % covers the parameters)
    assert right.rms_px == pytest.approx(math.sqrt(2) * 0.15, rel=0.1)


def test_misfit_at_the_rim_is_reported_though_its_corners_were_dropped(rng):
    """A lens whose distortion turns up at the rim only: the outlier rejection drops those corners,
    and the verdict must still say that the model does not fit there."""
    truth = demo_camera("standard", image_size=SIZE)
    detections = synthetic_detections(truth, random_board_poses(truth, CHESS, 20, rng=rng, fully_visible=False),
                                      0.15, rng)
    centre = np.array([truth.cx, truth.cy])
    rim_px = 0.9 * max(np.linalg.norm(d.corners_px - centre, axis=1).max() for d in detections)
    n_moved = 0
    for k, d in enumerate(detections):
        offset = d.corners_px - centre
        radius = np.linalg.norm(offset, axis=1, keepdims=True)
        at_rim = radius[:, 0] > rim_px
        # 2 px outwards, 13 noise sigmas: far beyond the outlier limit
        detections[k] = d.replace(corners_px=d.corners_px + np.where(at_rim[:, None], 2.0 * offset / radius, 0.0))
        n_moved += int(at_rim.sum())
    assert n_moved >= 10
    calib = calibrate_camera(detections, CHESS)
    assert sum(v.n_outliers for v in calib.views) >= 10
    found = reason(calib, "residuals-structured")
    assert "dropped as outliers" in found.message and "try --model rational" in found.message
    assert calib.verdict is Verdict.USABLE


def test_blurred_views_are_named(rng):
    truth = demo_camera("standard", image_size=SIZE)
    detections = synthetic_detections(truth, random_board_poses(truth, CHESS, 15, rng=rng, fully_visible=False),
                                      0.15, rng)
    limit = CalibrationOptions().thresholds.blur_limit_px
    detections[2] = detections[2].replace(sharpness_px=limit + 2.5)
    detections[9] = detections[9].replace(sharpness_px=limit + 0.1)
    detections[5] = detections[5].replace(sharpness_px=limit - 0.1)
    calib = calibrate_camera(detections, CHESS)
    found = reason(calib, "blurred-views")
    assert found.severity is Severity.WARNING
    assert found.message.startswith("2 view(s) are blurred")
    assert "view_02.png" in found.message and "view_09.png" in found.message and "view_05.png" not in found.message


def test_high_rms_is_a_problem(rng):
    truth = demo_camera("standard", image_size=SIZE)
    detections = synthetic_detections(truth, random_board_poses(truth, CHESS, 15, rng=rng, fully_visible=False),
                                      1.0, rng)
    calib = calibrate_camera(detections, CHESS)
    # 1 px per axis: rms about sqrt(2) px, above the 1 px limit for usable
    assert calib.rms_px == pytest.approx(math.sqrt(2), rel=0.1)
    assert reason(calib, "rms-high").severity is Severity.PROBLEM
    assert calib.verdict is Verdict.POOR


def test_overfitting_a_rich_model_to_few_views():
    """The rational model (12 intrinsics) on 4 views of a 4x3 board: the held-out views show it.

    Whether one such set shows it is a matter of chance; measured, 7 of 10 seeds. So several
    seeds are run, and most must be flagged.
    """
    board = parse_board("chessboard:4x3:40mm")
    truth = demo_camera("rational", image_size=SIZE)
    flagged = 0
    for seed in range(10):
        rng = np.random.default_rng([seed, 9])
        detections = synthetic_detections(truth, random_board_poses(truth, board, 4, rng=rng), 0.2, rng, board=board)
        calib = calibrate_camera(detections, board, options=CalibrationOptions(model=LensModel.RATIONAL))
        if "overfit" in codes(calib):
            flagged += 1
            assert calib.holdout_rms_px > CalibrationOptions().thresholds.holdout_ratio * calib.rms_px
    assert flagged >= 5


def test_mixed_image_sizes_raise(rng):
    truth = demo_camera("standard", image_size=SIZE)
    detections = synthetic_detections(truth, random_board_poses(truth, CHESS, 5, rng=rng), 0.15, rng)
    detections[1] = detections[1].replace(image_size=ImageSize(480, 640))
    with pytest.raises(InputError, match=r"different sizes: 480x640, 640x480"):
        calibrate_camera(detections, CHESS)


# --- bookkeeping ---------------------------------------------------------------------------
def test_views_keep_input_order_and_reasons(rng):
    truth = demo_camera("standard", image_size=SIZE)
    found = synthetic_detections(truth, random_board_poses(truth, CHESS, 6, rng=rng), 0.15, rng)
    missing = Detection(name="blank.png", status=DetectionStatus.NO_BOARD, reason="no chessboard of 9x6 inner corners found",
                        image_size=SIZE)
    unreadable = Detection(name="broken.png", status=DetectionStatus.UNREADABLE, reason="not an image file")
    two_points = found[0].replace(name="edge.png", corners_px=found[0].corners_px[:2], ids=found[0].ids[:2])
    detections = [missing, *found[:3], unreadable, two_points, *found[3:]]
    calib = calibrate_camera(detections, CHESS)

    assert [v.name for v in calib.views] == [d.name for d in detections]
    assert [v.used for v in calib.views] == [False, True, True, True, False, False, True, True, True]
    assert calib.views[0].reason == missing.reason
    assert calib.views[4].reason == unreadable.reason
    assert "only 2 board point(s)" in calib.views[5].reason
    assert calib.n_used == 6
    assert "3 of 9 images were not used" in reason(calib, "views-skipped").message
    for view, det in zip(calib.views, detections):
        if view.used:
            assert_array_equal(view.ids, det.ids)
            assert view.residuals_px.shape == det.corners_px.shape
            assert view.cam_from_board is not None and view.rms_px < 0.5


def test_the_same_image_twice(rng):
    """Two equal Detections (a file given twice) are two views; equality of their arrays is never asked."""
    truth = demo_camera("standard", image_size=SIZE)
    detections = synthetic_detections(truth, random_board_poses(truth, CHESS, 5, rng=rng), 0.15, rng)
    calib = calibrate_camera([*detections, detections[0]], CHESS)
    assert calib.n_used == 6
    assert calib.views[5].name == calib.views[0].name


def test_options_are_checked():
    assert CalibrationOptions(model="rational").model is LensModel.RATIONAL
    with pytest.raises(InputError, match=r"model: unknown lens model 'pinhole'"):
        CalibrationOptions(model="pinhole")
    with pytest.raises(InputError, match=r"holdout_folds: expected an integer of at least 2, got 1"):
        CalibrationOptions(holdout_folds=1)
    with pytest.raises(InputError, match=r"corner_outlier_sigma: expected a positive number, got 0"):
        CalibrationOptions(corner_outlier_sigma=0)
    with pytest.raises(InputError, match=r"view_outlier_factor: expected a positive number, got nan"):
        CalibrationOptions(view_outlier_factor=math.nan)
    with pytest.raises(InputError, match=r"fix_aspect_ratio: the fisheye model .* cannot fix the aspect ratio"):
        CalibrationOptions(model=LensModel.FISHEYE, fix_aspect_ratio=True)
    assert dataclasses.replace(CalibrationOptions(), holdout_folds=5).holdout_folds == 5


# --- pose diversity ------------------------------------------------------------------------
def test_repeated_poses_count_once_in_the_uncertainty(rng):
    """12 views, each saved three times (a copy differs from its original by 0.005 px of
    re-encoding noise): 36 files hold the information of 12, so the std must be the 12 views'
    (it was 0.24-0.40 of it: copies counted as independent views, and leaked into the held-out folds)."""
    truth = demo_camera("standard", image_size=SIZE)
    detections = synthetic_detections(truth, random_board_poses(truth, CHESS, 12, rng=rng), 0.15, rng)
    once = calibrate_camera(detections, CHESS)
    thrice = [d.replace(name=f"{d.name}.{k}", corners_px=d.corners_px + rng.normal(0.0, 0.005, d.corners_px.shape))
              for d in detections for k in range(3)]
    calib = calibrate_camera(thrice, CHESS)
    note = reason(calib, "same-poses")
    assert note.severity is Severity.INFO and "24 view(s) repeat the board pose of another" in note.message
    # the same corners to 0.005 px, against 0.15 px of noise: the same std, within the
    # jackknife's own scatter between fold assignments (10 folds of 12 poses either way)
    assert_allclose(intrinsics_std(calib), intrinsics_std(once), rtol=0.25)
    assert "same-poses" not in codes(once)
    # and so is the projection uncertainty over the image (one view per pose goes into it)
    assert_allclose(calib.uncertainty.median_px, once.uncertainty.median_px, rtol=0.05)


def test_few_distinct_poses_among_many_views_is_a_warning(rng):
    truth = demo_camera("standard", image_size=SIZE)
    poses = random_board_poses(truth, CHESS, 6, rng=rng)
    calib = calibrate_camera(synthetic_detections(truth, [*poses, *poses], 0.15, rng), CHESS)
    warning = reason(calib, "same-poses")
    assert warning.severity is Severity.WARNING and "12 views show only 6 different board poses" in warning.message
    assert calib.verdict is not Verdict.GOOD and "few-views" not in codes(calib)
    # the repeats are no problem of their own; what 6 poses leave uncertain may be (the
    # projection uncertainty of 6 poses, not of 12 views)
    once = calibrate_camera(synthetic_detections(truth, poses, 0.15, rng), CHESS)
    assert {r.code for r in calib.reasons if r.severity is Severity.PROBLEM} <= {"projection-uncertain"}
    assert_allclose(calib.uncertainty.median_px, once.uncertainty.median_px, rtol=0.25)


def test_one_photo_saved_many_times_is_not_a_calibration():
    """One rendered view saved as JPEG at 12 qualities: 12 files, one pose. The fit is perfect,
    the tilt spread 0°; the intrinsics are not determined, and the verdict says why."""
    truth = demo_camera("standard", image_size=SIZE)
    pose = Pose(rotation_about([1.0, 0.3, 0.0], math.radians(25.0)), [0.02, -0.01, 0.45])
    image = render_board(truth, CHESS, pose)
    detections = []
    for k, quality in enumerate(range(85, 97)):
        ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
        assert ok
        detections.append(detect_board(cv2.imdecode(data, cv2.IMREAD_GRAYSCALE), CHESS).replace(name=f"copy{k}.jpg"))
    assert all(d.found for d in detections)
    calib = calibrate_camera(detections, CHESS)
    problem = reason(calib, "same-poses")
    assert problem.severity is Severity.PROBLEM and "the 12 views show the board in only 1 pose" in problem.message
    assert calib.verdict is Verdict.POOR
    assert np.isinf(calib.K_std[0, 0]) and np.isinf(calib.dist_std).all()  # not "± 12 px"
    assert calib.std_method == "undetermined (1 board pose)" and calib.holdout_rms_px is None
    assert calib.tilt_spread_deg < 0.1


def test_a_larger_board_seen_is_a_warning(rng):
    """Views whose detector saw the chessboard go on beyond the corners found (a --board smaller
    than the printed one): the fit is fine, the verdict says what is wrong, the file keeps it."""
    truth = demo_camera("standard", image_size=SIZE)
    detections = synthetic_detections(truth, random_board_poses(truth, CHESS, 12, rng=rng), 0.15, rng)
    detections = [d.replace(board_continues=k % 4 == 0) for k, d in enumerate(detections)]
    calib = calibrate_camera(detections, CHESS)
    warning = reason(calib, "board-larger")
    assert warning.severity is Severity.WARNING and calib.verdict is not Verdict.GOOD
    assert warning.message.startswith("a larger chessboard is visible in 3 of 12 views (view_00.png, view_04.png, "
                                      "view_08.png)")
    assert [v.board_continues for v in calib.views] == [k % 4 == 0 for k in range(12)]
    back = calibration_from_dict(json.loads(json.dumps(jsonable(camera_to_dict(calib)))), where="test")
    assert [v.board_continues for v in back.views] == [k % 4 == 0 for k in range(12)]
    assert "board-larger" not in codes(calibrate_camera([d.replace(board_continues=False) for d in detections], CHESS))


def test_same_pose_groups():
    rng = np.random.default_rng(3)
    base = rng.uniform(0, 600, (20, 2))
    ids = np.arange(20)
    views = [base, base + 0.3, base + 5.0, base[:12] + 0.2, base[:3]]
    labels = same_pose_groups(views, [ids, ids, ids, ids[:12], ids[:3]], tolerance_px=1.0)
    # 0.3 and 0.2 px apart: one pose; 5 px: another; 3 common points are too few to tell
    assert_array_equal(labels, [0, 0, 1, 0, 2])
    assert_array_equal(same_pose_groups([], []), np.zeros(0, dtype=int))
    with pytest.raises(InputError, match="corners_px and ids must describe the same views, got 2 and 1"):
        same_pose_groups([base, base], [ids])
    with pytest.raises(InputError, match="view 0: 20 corners but 3 ids"):
        same_pose_groups([base], [ids[:3]])
    with pytest.raises(InputError, match="tolerance_px"):
        same_pose_groups([base], [ids], tolerance_px=-1.0)


# --- rendered images -----------------------------------------------------------------------
def test_rendered_set_round_trip(tmp_path):
    """Detection on rendered pixels, blurred views included: the camera comes back, blur is reported."""
    truth = demo_camera("standard", image_size=SIZE)
    sharp = render_calibration_set(truth, CHESS, tmp_path / "sharp", n_views=10, seed=1,
                                   options=RenderOptions(noise_sigma=2.0))
    blurred = render_calibration_set(truth, CHESS, tmp_path / "blurred", n_views=2, seed=2,
                                     options=RenderOptions(noise_sigma=2.0, blur_sigma_px=2.5))
    detections = detect_images(sharp.image_paths + blurred.image_paths, CHESS, workers=2)
    assert all(d.found for d in detections)
    calib = calibrate_camera(detections, CHESS)

    limit = CalibrationOptions().thresholds.blur_limit_px
    assert all(v.sharpness_px < limit for v in calib.views[:10])
    assert all(v.sharpness_px > limit for v in calib.views[10:])
    assert all(v.used for v in calib.views[:10])
    # a blurred view is either named as blurred or was not used (its corners are biased)
    named = reason(calib, "blurred-views").message if "blurred-views" in codes(calib) else ""
    assert all(Path(v.name).name in named or not v.used for v in calib.views[10:])
    # rendered corners are found to about 0.05-0.1 px: fx, fy std about 1 px with 10-12 views
    error = intrinsics_error(calib, truth)
    assert np.all(np.abs(error) <= [4.0, 4.0, 6.0, 6.0])
    assert np.all(np.abs(error) <= 3 * intrinsics_std(calib))
    assert calib.rms_px < 0.15


# --- real data -----------------------------------------------------------------------------
def _real_calibration(folder: str, pattern: str, spec: str, model: str = "standard") -> MonoCalibration:
    paths = sorted(data_dir(folder).glob(pattern))
    board = parse_board(spec)
    return calibrate_camera(detect_images(paths, board, workers=2), board,
                            options=CalibrationOptions(model=LensModel(model)))


@pytest.mark.realdata
@pytest.mark.parametrize("side", ["left", "right"])
def test_opencv_stereo_sample(side):
    calib = _real_calibration("opencv_stereo_sample", f"{side}*.jpg", "chessboard:9x6:25mm")
    assert calib.n_used == 13 == len(calib.views)
    # measured 0.181 (left), 0.187 (right) px
    assert calib.holdout_rms_px <= 0.20
    # the fit RMS is below the held-out one, but not by much: no over-fitting
    assert calib.rms_px <= calib.holdout_rms_px <= 1.2 * calib.rms_px


@pytest.mark.realdata
@pytest.mark.slow
def test_fisheye_stereo_left():
    calib = _real_calibration("fisheye_stereo_sourishg", "left*.jpg", "chessboard:9x6:24.23mm", "fisheye")
    assert calib.n_used == 29 == len(calib.views)
    assert calib.holdout_rms_px <= 0.25  # measured 0.180 px
    # SOURCES.md: cv2.fisheye.calibrate gives fx, fy, cx, cy = 227.4, 226.6, 471.4, 305.8
    assert np.all(np.abs(intrinsics_error(calib, CameraModel(calib.camera.image_size, LensModel.FISHEYE,
                                                             [[227.4, 0, 471.4], [0, 226.6, 305.8], [0, 0, 1]],
                                                             [0.0254, -0.0255, 0.0223, -0.0080])))
                  <= np.maximum(3 * intrinsics_std(calib), 0.5))


@pytest.mark.realdata
def test_six_megapixel_set_of_nine_views():
    """9 phone views: too few to trust, and the std must say so.

    Two published solutions for this camera differ by 15 px in fx (Bouguet on 16 images:
    2603.9; OpenCV with SB corners on these 9: 2588.8); ours must not claim a precision that
    excludes either.
    """
    calib = _real_calibration("chessboard_6mp_visual_servoing", "*.jpg", "chessboard:8x6:25mm")
    assert calib.n_used == 9
    assert calib.verdict in (Verdict.POOR, Verdict.USABLE)
    assert "few-views" in codes(calib)
    assert "exif-orientation" in codes(calib)
    for published_fx in (2603.9, 2588.8):
        assert abs(calib.camera.fx - published_fx) <= 3 * calib.K_std[0, 0]
