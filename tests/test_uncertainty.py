"""Projection uncertainty: the covariance a calibration carries, its file round trip, its honesty against
truth on a small case, the verdicts built on it, the capture target, and the error paths."""

from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import pytest

import epipolar
from epipolar.calibration.capture_rules import Target
from epipolar.calibration.mono import calibrate_camera
from epipolar.calibration.types import CalibrationOptions
from epipolar.calibration.uncertainty import (
    covariance_from_points,
    covariance_of,
    projection_covariance,
    projection_uncertainty,
    uncertainty_map,
)
from epipolar.calibration.uncertainty_types import FrameMethod
from epipolar.core.camera import CameraModel, ImageSize, LensModel, ProjectionCovariance
from epipolar.core.errors import FileFormatError, InputError
from epipolar.core.geometry import Pose
from epipolar.core.quality import Severity, Verdict
from epipolar.detection.types import Detection, DetectionStatus
from epipolar.io.camera_file import camera_to_dict, load_calibration, load_camera, save_camera
from epipolar.synth.boards import board_corners_px, random_board_poses
from epipolar.synth.cameras import demo_camera
from epipolar.targets.board import parse_board

SIZE = ImageSize(640, 480)
BOARD = parse_board("chessboard:9x6:30mm")
PIXELS = np.array([[319.5, 239.5], [20.0, 20.0], [620.0, 460.0], [600.0, 240.0]])


def _detections(camera, poses, rng, sigma_px, *, sharpness_px=2.0, smear=None):
    """True corners plus N(0, sigma_px²) per axis; ``smear`` (view index -> (along_px, direction)) adds
    noise along one direction to those views, as motion blur spreads a corner along the motion."""
    out = []
    for k, pose in enumerate(poses):
        ids, px = board_corners_px(camera, BOARD, pose)
        px = px + rng.normal(0.0, sigma_px, px.shape)
        sharp = sharpness_px
        if smear and k in smear:
            along, angle = smear[k]
            u = np.array([np.cos(angle), np.sin(angle)])
            px = px + rng.normal(0.0, along, (len(px), 1)) * u
            sharp = 6.0
        out.append(Detection(name=f"view_{k:02d}.png", status=DetectionStatus.FOUND, image_size=camera.image_size,
                             ids=ids, corners_px=px, detector="classic", sharpness_px=sharp))
    return out


@pytest.fixture(scope="module")
def truth() -> CameraModel:
    return demo_camera(LensModel.STANDARD, image_size=SIZE)


@pytest.fixture(scope="module")
def calib(truth):
    rng = np.random.default_rng(13)
    poses = random_board_poses(truth, BOARD, 12, rng=rng, fully_visible=False)
    return calibrate_camera(_detections(truth, poses, rng, 0.2), BOARD)


def test_a_calibration_carries_its_covariance_and_map(calib):
    cov = calib.camera.covariance
    assert isinstance(cov, ProjectionCovariance)
    assert cov.matrix.shape == (4 + 5 + 6, 4 + 5 + 6)
    assert cov.method == "mean-frames" and cov.n_views == calib.n_used
    # the noise estimate is the injected 0.2 px, less nothing (dof-corrected); 12 views x ~50 corners
    assert cov.noise_px == pytest.approx(0.2, rel=0.1)
    # the intrinsic block is the formal covariance: never above the reported std (max(formal, jackknife))
    formal = np.sqrt(np.diag(cov.matrix)[:4])
    reported = np.array([calib.K_std[0, 0], calib.K_std[1, 1], calib.K_std[0, 2], calib.K_std[1, 2]])
    assert np.all(formal <= reported * (1 + 1e-9))
    u = calib.uncertainty
    assert u.sigma_px.shape == (12, 16)
    assert 0 < u.centre_px <= u.median_px <= u.p95_px <= u.worst_px


def test_load_camera_gives_what_projection_uncertainty_needs(calib, tmp_path):
    path = save_camera(tmp_path / "camera.json", calib)
    sigma = epipolar.projection_uncertainty(epipolar.load_camera(path), PIXELS)
    np.testing.assert_allclose(sigma, projection_uncertainty(calib, PIXELS), rtol=1e-9)
    back = load_calibration(path)
    np.testing.assert_allclose(back.uncertainty.sigma_px, calib.uncertainty.sigma_px, rtol=1e-12)
    assert back.uncertainty.worst_px == pytest.approx(calib.uncertainty.worst_px)


def test_a_file_written_before_the_covariance_still_loads_and_gets_it_back(calib, tmp_path):
    data = camera_to_dict(calib)
    del data["projection_covariance"], data["uncertainty"]
    path = tmp_path / "old.json"
    path.write_text(json.dumps(data))
    # recomputed from the record's corners and poses: the same numbers up to JSON rounding
    np.testing.assert_allclose(projection_uncertainty(load_camera(path), PIXELS),
                               projection_uncertainty(calib, PIXELS), rtol=1e-6)
    assert load_calibration(path).uncertainty is not None


def test_an_imported_camera_has_no_uncertainty(calib, tmp_path):
    path = save_camera(tmp_path / "bare.json", CameraModel(SIZE, LensModel.STANDARD, calib.camera.K, calib.camera.dist))
    with pytest.raises(InputError, match="no calibration record"):
        epipolar.projection_uncertainty(epipolar.load_camera(path), PIXELS)


@pytest.mark.parametrize(("change", "match"), [
    (lambda b: b.update(parameters=["fx"]), "projection_covariance.parameters"),
    (lambda b: b.update(matrix=[[1.0]]), "projection_covariance.matrix"),
    (lambda b: b["matrix"][0].__setitem__(1, 5.0), "symmetric"),
    (lambda b: b.update(method="guess"), "unknown method"),
])
def test_a_damaged_covariance_block_is_named(calib, tmp_path, change, match):
    data = camera_to_dict(calib)
    change(data["projection_covariance"])
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(FileFormatError, match=match):
        load_camera(path)


def test_a_damaged_map_is_named(calib, tmp_path):
    data = camera_to_dict(calib)
    data["uncertainty"]["cells"] = [100000, 12]
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(FileFormatError, match="uncertainty.cells"):
        load_calibration(path)


@pytest.mark.parametrize(("pixels", "kw", "match"), [
    (np.zeros((3, 3)), {}, "pixels"),
    (PIXELS, {"distance_m": -1.0}, "distance_m"),
    (PIXELS, {"distance_m": float("nan")}, "distance_m"),
])
def test_bad_arguments(calib, pixels, kw, match):
    with pytest.raises(InputError, match=match):
        projection_uncertainty(calib, pixels, **kw)


def test_not_a_camera():
    with pytest.raises(InputError, match="expected a CameraModel"):
        projection_uncertainty("camera.json", PIXELS)


def test_far_points_approach_infinity_and_near_ones_grow(calib):
    far = projection_uncertainty(calib, PIXELS, distance_m=1e6)
    np.testing.assert_allclose(far, projection_uncertainty(calib, PIXELS), rtol=1e-3)
    # close to the camera its own position's uncertainty dominates (mrcal's "effect of range")
    assert np.all(projection_uncertainty(calib, PIXELS, distance_m=0.02) > far)


@pytest.mark.parametrize("model", list(LensModel))
def test_every_lens_model(model):
    truth = demo_camera(model, image_size=SIZE)
    rng = np.random.default_rng(3)
    poses = random_board_poses(truth, BOARD, 6, rng=rng, fully_visible=False)
    objs, imgs = [], []
    for p in poses:
        ids, px = board_corners_px(truth, BOARD, p)
        objs.append(BOARD.points_board[ids])
        imgs.append(px)
    # at the truth itself, with the noise given: the map exists, is finite where the lens sees
    cov = covariance_from_points(truth, objs, imgs, poses, noise_px=0.1)
    cam = dataclasses.replace(truth, covariance=cov)
    sigma = projection_uncertainty(cam, PIXELS[:1])
    assert np.all(np.isfinite(sigma)) and np.all(sigma > 0)
    u = uncertainty_map(cam)
    assert np.isfinite(u.centre_px) and u.worst_px >= u.median_px


def test_predicted_against_actual_on_a_small_case(truth):
    """Monte Carlo: recalibrate one pose set under fresh noise and compare the spread of the actual
    projection error with the prediction. 60 trials give a variance to sqrt(2/60) = 18 %, so the RMS
    length to 9 %: a band of ±30 % is three of those."""
    rng = np.random.default_rng(5)
    poses = random_board_poses(truth, BOARD, 10, rng=rng)
    objs, clean = [], []
    for p in poses:
        ids, px = board_corners_px(truth, BOARD, p)
        objs.append(BOARD.points_board[ids])
        clean.append(px)
    q = np.array([[319.5, 239.5], [100.0, 80.0], [540.0, 400.0]])
    rays = truth.unproject(q)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    errors, predicted = [], []
    for _ in range(60):
        imgs = [c + rng.normal(0.0, 0.3, c.shape) for c in clean]
        _, K, dist, rvecs, tvecs = cv2.calibrateCamera(
            [o.astype(np.float32) for o in objs], [i.astype(np.float32) for i in imgs], SIZE.cv, truth.K.copy(),
            truth.dist.copy(), flags=cv2.CALIB_USE_INTRINSIC_GUESS, criteria=crit)
        est = CameraModel(SIZE, LensModel.STANDARD, K, dist.ravel())
        est_poses = [Pose.from_rvec_tvec(r, t) for r, t in zip(rvecs, tvecs)]
        est = dataclasses.replace(est, covariance=covariance_from_points(est, objs, imgs, est_poses,
                                                                         method=FrameMethod.MEAN_FRAMES))
        # the true camera frame carried into the estimate's by the mean of the boards' pose errors
        motion = np.mean([np.concatenate([(e @ t.inverse()).rvec.ravel(), (e @ t.inverse()).t])
                          for e, t in zip(est_poses, poses)], axis=0)
        R = Pose.from_rvec_tvec(motion[:3], np.zeros(3)).R
        errors.append(est.project(rays @ R.T) - q)
        predicted.append(projection_covariance(est, q))
    errors = np.array(errors)
    actual = np.sqrt(np.mean(np.sum(errors**2, axis=2), axis=0))
    predicted = np.sqrt(np.mean(np.trace(np.array(predicted), axis1=2, axis2=3), axis=0))
    np.testing.assert_allclose(actual / predicted, 1.0, atol=0.3)


def test_methods_differ_where_they_should(calib):
    """mean-frames and cross-reprojection share the intrinsics' block; only the boards' frame differs."""
    a = covariance_of(calib, method=FrameMethod.MEAN_FRAMES).matrix
    b = covariance_of(calib, method=FrameMethod.CROSS_REPROJECTION).matrix
    np.testing.assert_allclose(a[:9, :9], b[:9, :9], rtol=1e-9)
    assert not np.allclose(a[9:, 9:], b[9:, 9:])


# --- verdicts --------------------------------------------------------------------------
def test_a_set_of_smeared_views_is_poor(truth):
    """Most views smeared along a direction (1 px along, 0.1 px across: a blurred, moving board):
    the residuals stretch, and nothing in the set can check the bias."""
    rng = np.random.default_rng(8)
    poses = random_board_poses(truth, BOARD, 10, rng=rng)
    smear = {k: (1.0, rng.uniform(0, np.pi)) for k in range(7)}
    calib = calibrate_camera(_detections(truth, poses, rng, 0.1, smear=smear), BOARD)
    found = [r for r in calib.reasons if r.code == "smeared-views"]
    assert found and found[0].severity is Severity.PROBLEM, calib.reasons
    assert "7 of the 10 views" in found[0].message
    assert calib.verdict is Verdict.POOR


def test_a_few_smeared_views_among_many_clean_ones_are_checked_not_condemned(truth):
    rng = np.random.default_rng(9)
    poses = random_board_poses(truth, BOARD, 12, rng=rng)
    smear = {k: (0.6, rng.uniform(0, np.pi)) for k in range(3)}
    calib = calibrate_camera(_detections(truth, poses, rng, 0.1, smear=smear), BOARD)
    codes = [r.code for r in calib.reasons]
    # three smeared views of twelve: re-solved on the nine clean ones, which agree within their noise
    assert "smeared-views" not in codes and "smeared-views-pull" not in codes, calib.reasons


def test_too_few_views_leave_the_projection_uncertain(truth):
    rng = np.random.default_rng(2)
    poses = random_board_poses(truth, BOARD, 4, rng=rng)
    calib = calibrate_camera(_detections(truth, poses, rng, 0.5), BOARD)
    found = [r for r in calib.reasons if r.code == "projection-uncertain"]
    assert found and found[0].severity is Severity.PROBLEM, (calib.uncertainty.median_px, calib.reasons)


def test_the_uncovered_corner_gets_its_figure(truth):
    """Boards kept to the top-left three quarters: the verdict names the corner and its uncertainty."""
    rng = np.random.default_rng(4)
    poses = [p for p in random_board_poses(truth, BOARD, 40, rng=rng)
             if np.all(board_corners_px(truth, BOARD, p)[1].max(axis=0) < [480, 360])][:12]
    assert len(poses) >= 8
    calib = calibrate_camera(_detections(truth, poses, rng, 0.15), BOARD)
    r = next(r for r in calib.reasons if r.code == "corners-uncovered")
    assert "bottom-right" in r.message and "the projection there is uncertain by" in r.message


def test_the_stop_rule_reads_a_projection_target(calib):
    t = Target.parse("0.2px@95%")
    assert t.projection_px == 0.2 and t.image_fraction == 0.95
    assert "95 % of the image" in t.describe()
    # the figure is the 95th percentile of the map's cells
    assert t.measure(calib) == pytest.approx(np.quantile(calib.uncertainty.sigma_px, 0.95, method="higher"))
    assert Target.parse("100px@50%").measure(calib) <= 100
    assert t.to_dict()["image_fraction"] == 0.95


@pytest.mark.parametrize("text", ["0.2px@0%", "0.2px@150%", "px@95%", "0.2@95%", "0.2px@95", "-0.2px@95%"])
def test_bad_target_text(text):
    with pytest.raises(InputError, match="--target"):
        Target.parse(text)


def test_a_projection_target_needs_its_share():
    with pytest.raises(InputError, match="image_fraction"):
        Target(projection_px=0.2)


def test_calibration_options_still_build():
    assert CalibrationOptions().thresholds.projection_corner_ratio == 5.0


def test_capture_command_refuses_a_bad_target(tmp_path, capsys):
    from epipolar.cli import main

    code = main(["capture", "--board", "chessboard:9x6:25mm", str(tmp_path), "-o", str(tmp_path / "s"), "--target", "0.2px@150%"])
    assert code == 2
    assert "share of the image" in capsys.readouterr().err
