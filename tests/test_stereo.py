"""Tests of epipolar.stereo: synthetic rigs with known truth, perturbed rigs, bad input, real sets.

The synthetic world: two different 960x720 cameras 0.30 m apart with a 1.5° rotation
between them, 15 board poses seen whole by both, true corners plus 0.15 px Gaussian noise.
Monte Carlo over 12 seeds of this world (refine mode) gave baseline errors with a standard
deviation of 0.17 mm (largest 0.40 mm) and rotation errors of 0.036° RMS (largest 0.067°);
the tolerances below are set from those numbers.
"""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from numpy.testing import assert_allclose

from conftest import data_dir
from epipolar.calibration.grading import GradeOptions, grade_calibration
from epipolar.calibration.mono import calibrate_camera
from epipolar.calibration.stereo import calibrate_stereo
from epipolar.calibration.stereo_types import (
    IntrinsicsMode,
    StereoCalibration,
    StereoOptions,
)
from epipolar.calibration.stereo_verdict import check_rectification, check_stereo
from epipolar.calibration.types import CalibrationOptions
from epipolar.calibration.uncertainty_types import UseRegion
from epipolar.core.camera import CameraModel, ImageSize, LensModel
from epipolar.core.errors import CalibrationError, InputError
from epipolar.core.geometry import Pose, rotation_about
from epipolar.core.quality import Severity, Verdict
from epipolar.depth.stereo_depth import StereoDepth
from epipolar.detection.detect import detect_images
from epipolar.detection.types import Detection, DetectionStatus
from epipolar.sources.images import natural_key
from epipolar.stereo.rig import StereoRig
from epipolar.synth.boards import board_corners_px, random_board_poses
from epipolar.synth.cameras import demo_camera
from epipolar.targets.board import parse_board

SIZE = ImageSize(960, 720)
BOARD = parse_board("chessboard:9x6:40mm")
NOISE_PX = 0.15
N_PAIRS = 15
def _covered(*sets) -> UseRegion:
    """The part of the image the boards covered well: from the 20th to the 80th percentile of the corners'
    positions, over every view of both cameras (what a user would crop to)."""
    pts = np.concatenate([d.corners_px for dets in sets for d in dets])
    x0, y0 = np.ceil(np.percentile(pts, 20, axis=0))
    x1, y1 = np.floor(np.percentile(pts, 80, axis=0))
    return UseRegion(x0, y0, x1, y1)


# --- the synthetic stereo world -------------------------------------------------------------

def _world(model: LensModel = LensModel.STANDARD) -> tuple[CameraModel, CameraModel, Pose]:
    """Two different cameras and ``right_from_left``: right camera 0.30 m to the right, 1.5° turned."""
    left = demo_camera(model, image_size=SIZE)
    K = left.K.copy()
    K[0, 0] *= 1.012
    K[1, 1] *= 1.011
    K[0, 2] += 6.0
    K[1, 2] -= 4.0
    right = CameraModel(SIZE, model, K, left.dist * (1.06 if model is LensModel.STANDARD else 0.9))
    R = rotation_about([0.3, 1.0, 0.2], math.radians(1.5))
    centre_right_in_left = np.array([0.30, 0.004, -0.003])
    return left, right, Pose(R, -R @ centre_right_in_left)


def _detection(name: str, ids: np.ndarray, px: np.ndarray) -> Detection:
    return Detection(name=name, status=DetectionStatus.FOUND, reason=None, image_size=SIZE, corners_px=px, ids=ids,
                     detector="classic", sharpness_px=2.0)


def _pairs(left: CameraModel, right: CameraModel, right_from_left: Pose, rng: np.random.Generator, *,
           n: int = N_PAIRS, distance_m=(0.8, 1.6), moved: dict[int, Pose] | None = None):
    """Noisy detections of ``n`` board poses that both cameras see whole.

    ``moved[k]``: for pair k the board moves by this pose (in the left camera frame) between
    the left and the right exposure, as with unsynchronised cameras.
    """
    moved = moved or {}
    lefts, rights, poses = [], [], []
    while len(poses) < n:
        for pose in random_board_poses(left, BOARD, 20, rng=rng, distance_m=distance_m, max_tilt_deg=40):
            k = len(poses)
            if k >= n:
                break
            seen_by_right = right_from_left @ moved.get(k, Pose.identity()) @ pose
            ids_r, px_r = board_corners_px(right, BOARD, seen_by_right, margin_px=10)
            if len(ids_r) < BOARD.n_points:
                continue
            ids_l, px_l = board_corners_px(left, BOARD, pose)
            lefts.append(_detection(f"left{k:02d}.png", ids_l, px_l + rng.normal(0, NOISE_PX, px_l.shape)))
            rights.append(_detection(f"right{k:02d}.png", ids_r, px_r + rng.normal(0, NOISE_PX, px_r.shape)))
            poses.append(pose)
    return lefts, rights, poses


def _rotation_error_deg(a: Pose, b: Pose) -> float:
    return math.degrees(Pose(a.R @ b.R.T, np.zeros(3)).angle)


def _codes(result: StereoCalibration) -> set[str]:
    return {r.code for r in result.reasons}


@pytest.fixture(scope="module")
def world():
    left, right, truth = _world()
    lefts, rights, poses = _pairs(left, right, truth, np.random.default_rng(7))
    return left, right, truth, lefts, rights, poses


@pytest.fixture(scope="module")
def calibrated(world) -> StereoCalibration:
    _, _, _, lefts, rights, _ = world
    return calibrate_stereo(lefts, rights, BOARD)


# --- synthetic round trips ---------------------------------------------------------------------

def test_synthetic_round_trip(world, calibrated):
    left, right, truth, lefts, rights, poses = world
    r = calibrated
    assert r.intrinsics_mode == IntrinsicsMode.REFINE == StereoOptions().intrinsics
    assert r.n_used == N_PAIRS and all(p.used for p in r.pairs)
    # 0.15 px noise: baseline error std 0.17 mm (Monte Carlo); the jackknife baseline_std_m is
    # honest (error/std 0.86 RMS over 10 seeds, bench stereo.synth): 4 reported sigmas, at most 1 mm
    error_m = abs(r.rig.baseline_m - np.linalg.norm(truth.t))
    assert r.std_method == "jackknife"
    assert error_m < min(4 * r.baseline_std_m, 1e-3)
    # and it is not the 4-9x inflated per-pair scatter: well under a millimetre for this rig
    assert r.baseline_std_m < 0.5e-3
    assert_allclose(r.rig.right_from_left.t, truth.t, atol=1.5e-3)
    # rotation errors were 0.036° RMS, 0.067° at worst: 0.15° is above 4 sigma
    assert _rotation_error_deg(r.rig.right_from_left, truth) < 0.15
    # stereo RMS of 0.15 px/axis noise is about 0.15 * sqrt(2) = 0.21 px
    assert 0.17 < r.rms_px < 0.25
    # on the noisy corners the median |Δy| is that of the noise, 0.6745 * sqrt(2) * 0.15 = 0.143 px;
    # on the true corners it is the rig's own error
    assert r.vertical_error_px.median == pytest.approx(0.6745 * math.sqrt(2) * NOISE_PX, rel=0.15)
    true_left = np.concatenate([board_corners_px(left, BOARD, p)[1] for p in poses])
    true_right = np.concatenate([board_corners_px(right, BOARD, truth @ p)[1] for p in poses])
    assert check_rectification(r.rig, true_left, true_right).median < 0.1
    assert r.epipolar_error_px.mean < 0.2
    assert r.pose_spread_ratio < 2.0  # about 1 for ideal corners
    # the boards (whole in both views, 0.8-1.6 m) never reach the image corners: over the whole image each
    # camera alone is usable (its corners extrapolated), and so is the rig, with the cameras' findings at
    # their own severity; over the part of the image the boards covered, it is good
    assert r.verdict is Verdict.USABLE and r.verdict is r.left_calibration.verdict.worst(r.right_calibration.verdict)
    side = [x for x in r.reasons if x.code.startswith(("left-", "right-"))]
    assert side and all(x.severity is Severity.WARNING for x in side), [str(x) for x in r.reasons]
    assert r.reasons[0].severity is Severity.WARNING  # the reasons that set the grade come first
    inner = grade_calibration(r, GradeOptions(use_region=_covered(lefts, rights)))
    assert inner.verdict is Verdict.GOOD, [str(x) for x in inner.reasons]
    assert _codes(inner) == {"ok"}
    assert r.rig.right_from_left.t[0] < 0  # right camera to the right: negative x (conventions)
    # the refined intrinsics are no worse than 0.5 % / 3 px off (mono std about 1 px)
    for cam, true in ((r.rig.left, left), (r.rig.right, right)):
        assert_allclose([cam.fx, cam.fy], [true.fx, true.fy], rtol=5e-3)
        assert_allclose([cam.cx, cam.cy], [true.cx, true.cy], atol=3.0)
    # the per-pair results carry their own figures
    p = r.pairs[0]
    assert p.n_points == BOARD.n_points and p.rms_px < 0.4 and p.vertical_error_px < 0.3
    assert p.right_from_left is not None and _rotation_error_deg(p.right_from_left, truth) < 0.5


def test_modes_and_given_cameras(world, calibrated):
    left, right, truth, lefts, rights, _ = world
    given = calibrate_stereo(lefts, rights, BOARD, left_camera=left, right_camera=right)
    assert given.intrinsics_mode == "fixed" and given.left_calibration is None
    assert "intrinsics-given" in _codes(given)
    assert np.array_equal(given.rig.left.K, left.K)
    # with the true intrinsics fixed the pose is at least as good as the refined one
    assert _rotation_error_deg(given.rig.right_from_left, truth) < 0.15
    assert abs(given.rig.baseline_m - np.linalg.norm(truth.t)) < 1e-3
    same = calibrate_stereo(lefts, rights, BOARD, options=StereoOptions(intrinsics="same-focal"))
    assert same.rig.left.fx == same.rig.right.fx
    # the cameras' focal lengths differ by 1.2 %: sharing one is wrong and the fit says so
    assert same.rms_px > calibrated.rms_px + 0.05


def test_fix_k3_holds_in_the_joint_solve(world):
    _, _, _, lefts, rights, _ = world
    fixed = calibrate_stereo(lefts, rights, BOARD, options=StereoOptions(mono=CalibrationOptions(fix_k3=True)))
    for cam in (fixed.rig.left, fixed.rig.right, fixed.left_calibration.camera, fixed.right_calibration.camera):
        assert cam.dist[4] == 0.0  # CALIB_FIX_K3 in the mono solves and in stereoCalibrate's refinement
    assert fixed.left_calibration.dist_std[4] == 0.0


def test_opencv_and_own_solver_agree_on_pinhole(world):
    """The fisheye path's joint LM, run on a pinhole rig, reaches OpenCV's stereoCalibrate optimum."""
    from epipolar.calibration.stereo_bundle import bundle_adjust_rig
    from epipolar.calibration.stereo_pairs import collect_pairs
    from epipolar.calibration.stereo_poses import pose_from_points, solve_stereo

    left, right, truth, lefts, rights, _ = world
    pairs, _ = collect_pairs(lefts, rights, BOARD, None, None, None, None)
    poses = [pose_from_points(left, o, p) for o, p in zip(pairs.objs, pairs.left_px)]
    mono = CalibrationOptions()
    ocv = solve_stereo(pairs, left, right, IntrinsicsMode.REFINE, mono, truth, poses)
    free = np.ones(9, dtype=bool)
    own = bundle_adjust_rig(LensModel.STANDARD, pairs.objs, pairs.left_px, pairs.right_px, left, right, truth, poses,
                    free_left=free, free_right=free, same_focal=False)
    assert_allclose(own.right_from_left.t, ocv.right_from_left.t, atol=1e-6)
    assert_allclose(own.left.K, ocv.left.K, atol=1e-3)


def test_fisheye_round_trip():
    left, right, truth = _world(LensModel.FISHEYE)
    lefts, rights, _ = _pairs(left, right, truth, np.random.default_rng(1), distance_m=(0.5, 1.2))
    r = calibrate_stereo(lefts, rights, BOARD, options=StereoOptions(model=LensModel.FISHEYE))
    assert r.rig.left.is_fisheye and r.n_used == N_PAIRS
    # 3 seeds of this world: baseline errors 0.01-0.19 mm, rotation errors 0.02-0.03°
    assert abs(r.rig.baseline_m - np.linalg.norm(truth.t)) < 1e-3
    assert _rotation_error_deg(r.rig.right_from_left, truth) < 0.15
    assert 0.17 < r.rms_px < 0.25
    assert r.vertical_error_px.median < 0.2
    # the image corners lie beyond what the boards covered: good over the part they covered
    inner = grade_calibration(r, GradeOptions(use_region=_covered(lefts, rights)))
    assert inner.verdict is Verdict.GOOD, [str(x) for x in inner.reasons]


# --- perturbed and broken rigs ----------------------------------------------------------------

def _corners(lefts, rights):
    return (np.concatenate([d.corners_px for d in lefts]), np.concatenate([d.corners_px for d in rights]))


def test_perturbed_rig_is_caught(world, calibrated):
    _, _, _, lefts, rights, _ = world
    rig = calibrated.rig
    left_px, right_px = _corners(lefts, rights)
    # the noise alone gives a median |Δy| of 0.143 px (see the round trip)
    assert check_rectification(rig, left_px, right_px).median < 0.2
    # the right camera is knocked by 0.5° about its x axis after calibration: f * 0.5° = 6.5 px of row offset
    knocked = StereoRig(rig.left, rig.right,
                        Pose(rotation_about([1.0, 0.0, 0.0], math.radians(0.5)), np.zeros(3)) @ rig.right_from_left)
    stats = check_rectification(knocked, left_px, right_px)
    expected_px = rig.right.fy * math.radians(0.5)
    assert stats.median == pytest.approx(expected_px, rel=0.25)
    assert stats.p95 > 5.0
    judged = check_stereo(knocked, lefts, rights, BOARD)
    assert judged.verdict is Verdict.POOR
    assert {"vertical-error", "epipolar-error", "stereo-rms"} <= _codes(judged)
    vertical = next(r for r in judged.reasons if r.code == "vertical-error")
    assert vertical.severity is Severity.PROBLEM and "depth from this rig will be wrong" in vertical.message
    assert "project" not in vertical.message  # the user's files and next step only (issue 16)
    assert "moved since it was calibrated" in vertical.message
    # the rig as calibrated passes the same check, graded over the part of the image the boards covered
    inner = StereoOptions(mono=CalibrationOptions(use_region=_covered(lefts, rights)))
    assert check_stereo(rig, lefts, rights, BOARD, options=inner).verdict is Verdict.GOOD


def test_unsynchronised_pairs_are_dropped():
    left, right, truth = _world()
    # in pairs 2, 6 and 11 the board turns 1.5° and moves 1 cm between the two exposures
    motion = Pose(rotation_about([0.0, 1.0, 0.3], math.radians(1.5)), np.array([0.01, 0.0, 0.0]))
    moved = {2: motion, 6: motion, 11: motion}
    lefts, rights, _ = _pairs(left, right, truth, np.random.default_rng(11), moved=moved)
    r = calibrate_stereo(lefts, rights, BOARD, left_camera=left, right_camera=right)
    dropped = {i for i, p in enumerate(r.pairs) if not p.used}
    assert dropped == set(moved)
    for i in moved:
        assert r.pairs[i].reason.startswith("dropped:")
        assert "moved between the two exposures" in r.pairs[i].reason
    assert "pairs-skipped" in _codes(r)
    assert r.rms_px < 0.25 and _rotation_error_deg(r.rig.right_from_left, truth) < 0.15
    # without dropping, the same set is judged poor for what it is
    kept = calibrate_stereo(lefts, rights, BOARD, left_camera=left, right_camera=right,
                            options=StereoOptions(max_dropped_fraction=0.0))
    assert kept.n_used == N_PAIRS and kept.verdict is Verdict.POOR
    assert {"stereo-rms", "pose-spread"} <= _codes(kept)


def test_swapped_cameras(world):
    left, right, _, lefts, rights, _ = world
    r = calibrate_stereo(rights, lefts, BOARD, left_camera=right, right_camera=left)
    assert r.rig.right_from_left.t[0] > 0
    swapped = next(x for x in r.reasons if x.code == "swapped")
    assert swapped.severity is Severity.PROBLEM and "left and right look swapped" in swapped.message
    assert r.verdict is Verdict.POOR


def test_expected_baseline(world):
    left, right, _, lefts, rights, _ = world
    ok = calibrate_stereo(lefts, rights, BOARD, left_camera=left, right_camera=right,
                          options=StereoOptions(expect_baseline_m=0.30))
    assert "baseline-mismatch" not in _codes(ok)
    off = calibrate_stereo(lefts, rights, BOARD, left_camera=left, right_camera=right,
                           options=StereoOptions(expect_baseline_m=0.40))  # 25 % off, tolerance 5 %
    mismatch = next(x for x in off.reasons if x.code == "baseline-mismatch")
    assert mismatch.severity is Severity.PROBLEM
    assert re.search(r"comes out 30\d\.\d mm, the expected one is 400\.0 mm \(-2\d\.\d %", mismatch.message)
    assert off.verdict is Verdict.POOR


def test_board_in_one_view_only(world):
    left, right, _, lefts, rights, _ = world
    rights = list(rights)
    rights[3] = Detection(name=rights[3].name, status=DetectionStatus.NO_BOARD, reason="no chessboard found", image_size=SIZE)
    lefts = list(lefts)
    lefts[5] = Detection(name=lefts[5].name, status=DetectionStatus.BLURRED, reason="too blurred", image_size=SIZE)
    r = calibrate_stereo(lefts, rights, BOARD, left_camera=left, right_camera=right)
    assert not r.pairs[3].used and r.pairs[3].reason.startswith("board in the left view only")
    assert not r.pairs[5].used and r.pairs[5].reason.startswith("board in the right view only")
    assert r.n_used == N_PAIRS - 2
    info = next(x for x in r.reasons if x.code == "pairs-skipped")
    assert info.severity is Severity.INFO and "2 of 15 pairs" in info.message


def test_few_pairs_warning(world):
    left, right, _, lefts, rights, _ = world
    r = calibrate_stereo(lefts[:5], rights[:5], BOARD, left_camera=left, right_camera=right)
    assert r.n_used == 5 and "few-pairs" in _codes(r) and r.verdict is Verdict.USABLE


# --- no parallax ---------------------------------------------------------------------------------

def test_same_views_on_both_sides_have_no_parallax(world):
    """The left detections given again as the right ones (a folder of left images copied as right
    images): every corner fits, the epipolar error is 0, and yet the rig measures nothing."""
    _, _, _, lefts, _, _ = world
    r = calibrate_stereo(lefts, [d.replace(name=d.name.replace("left", "right")) for d in lefts], BOARD)
    reason = next(x for x in r.reasons if x.code == "no-parallax")
    assert reason.severity is Severity.PROBLEM and "same views" in reason.message
    assert r.verdict is Verdict.POOR
    assert r.depth_uncertainty == ()  # no depth table from a rig without parallax
    assert "swapped" not in _codes(r) and "ok" not in _codes(r)
    with pytest.raises(InputError, match=r"cannot measure depth: its calibration found no parallax \(the left and"):
        StereoDepth(r.rig, r.rectification, calibration=r)


def test_cameras_at_one_place_have_no_parallax(world):
    """Two cameras at the same centre, 4° apart (a turned camera, not a rig): the views differ, the
    baseline is noise."""
    left, right, _, _, _, _ = world
    turned = Pose(rotation_about([0.0, 1.0, 0.0], math.radians(4.0)), np.zeros(3))
    lefts, rights, _ = _pairs(left, right, turned, np.random.default_rng(11), n=12)
    r = calibrate_stereo(lefts, rights, BOARD, left_camera=left, right_camera=right)
    reason = next(x for x in r.reasons if x.code == "no-parallax")
    assert reason.severity is Severity.PROBLEM and "same views" not in reason.message
    assert re.search(r"zero within its uncertainty|px of disparity at the boards' own distance", reason.message)
    assert r.verdict is Verdict.POOR and r.depth_uncertainty == ()


def test_a_real_rig_has_parallax(calibrated):
    assert "no-parallax" not in _codes(calibrated) and len(calibrated.depth_uncertainty) == 5


# --- depth uncertainty ---------------------------------------------------------------------------

def test_depth_uncertainty_matches_simulation(calibrated, rng):
    """Triangulate points at 2 m and 5 m from rectified disparities with the assumed noise."""
    r = calibrated
    rect = r.rectification
    f, cx, cy = rect.P1[0, 0], rect.P1[0, 2], rect.P1[1, 2]
    table = {round(d.range_m, 6): d for d in r.depth_uncertainty}
    assert set(table) == {1.0, 2.0, 3.0, 5.0, 10.0}
    n = 20000
    for z in (2.0, 5.0):
        row = table[z]
        assert row.sigma_m == pytest.approx(math.hypot(row.sigma_disparity_m, row.sigma_calibration_m), rel=1e-12)
        assert row.disparity_px == pytest.approx(f * r.rig.baseline_m / z, rel=1e-9)
        x = rng.uniform(-0.3, 0.3, n) * z
        y = rng.uniform(-0.2, 0.2, n) * z
        u, v = f * x / z + cx, f * y / z + cy
        d = f * rect.baseline_m / z + rng.normal(0.0, r.disparity_sigma_px, n)
        pts = cv2.perspectiveTransform(np.column_stack([u, v, d]).reshape(-1, 1, 3), rect.Q).reshape(-1, 3)
        assert_allclose(np.median(pts[:, 2]), z, rtol=1e-3)
        # 20000 samples: the std estimate is good to 0.5 %; the 1/d nonlinearity adds (sigma_d/d)^2 < 1e-4
        assert np.std(pts[:, 2]) == pytest.approx(row.sigma_disparity_m, rel=0.05)
    # depth error grows with the square of the range
    assert table[10.0].sigma_disparity_m == pytest.approx(25 * table[2.0].sigma_disparity_m, rel=1e-9)


def test_rig_cameras_carry_their_projection_uncertainty(calibrated, tmp_path):
    """Each camera's covariance and map, the depth table's projection part, and the rig file round trip
    (a file written before these fields still loads)."""
    import json

    from epipolar.calibration.uncertainty import projection_uncertainty
    from epipolar.io.camera_source import load_camera_from
    from epipolar.io.rig_file import load_stereo_calibration, save_rig

    r = calibrated
    assert r.rig.left.covariance is not None and r.rig.right.covariance is not None
    assert r.left_uncertainty is not None and r.right_uncertainty.sigma_px.shape == (12, 16)
    rows = {round(d.range_m, 6): d for d in r.depth_uncertainty}
    # the part grows with the square of the range (a disparity error)
    assert rows[10.0].sigma_projection_m == pytest.approx(25 * rows[2.0].sigma_projection_m, rel=1e-9)
    assert 0 < rows[2.0].sigma_projection_m < rows[2.0].sigma_m
    path = save_rig(tmp_path / "rig.json", r)
    back = load_stereo_calibration(path)
    assert_allclose(back.left_uncertainty.sigma_px, r.left_uncertainty.sigma_px, rtol=1e-12)
    assert back.depth_uncertainty[1].sigma_projection_m == pytest.approx(r.depth_uncertainty[1].sigma_projection_m)
    q = np.array([[320.0, 240.0], [20.0, 20.0]])
    assert_allclose(projection_uncertainty(load_camera_from(path, side="right"), q),
                    projection_uncertainty(r.rig.right, q), rtol=1e-9)
    data = json.loads(path.read_text())
    for side in ("left", "right"):
        data[side].pop("uncertainty")
        data[side].pop("projection_covariance")
    for row in data["depth_uncertainty"]:
        row.pop("sigma_projection_m")
    old = tmp_path / "old.json"
    old.write_text(json.dumps(data))
    before = load_stereo_calibration(old)
    assert before.right_uncertainty is None and math.isnan(before.depth_uncertainty[0].sigma_projection_m)


# --- bad input -----------------------------------------------------------------------------------

def test_unequal_counts(world):
    _, _, _, lefts, rights, _ = world
    with pytest.raises(InputError, match="got 15 left and 14 right detections"):
        calibrate_stereo(lefts, rights[:14], BOARD)
    with pytest.raises(InputError, match="got 15 left and 14 right detections"):
        check_stereo(StereoRig(*world[:3]), lefts, rights[:14], BOARD)


def test_too_few_pairs(world):
    left, right, truth, lefts, rights, _ = world
    rights = [r if i < 2 else Detection(name=r.name, status=DetectionStatus.NO_BOARD, reason="no chessboard found",
                                        image_size=SIZE)
              for i, r in enumerate(rights)]
    with pytest.raises(CalibrationError, match=r"need at least 3 pairs .* got 2 of 15 pairs \(13 x board in the left "
                                               r"view only\)"):
        calibrate_stereo(lefts, rights, BOARD)
    with pytest.raises(CalibrationError, match="need at least 3 pairs"):
        check_stereo(StereoRig(left, right, truth), lefts, rights, BOARD)


def test_cameras_that_do_not_fit(world):
    left, right, truth, lefts, rights, _ = world
    with pytest.raises(InputError, match="give both left_camera and right_camera"):
        calibrate_stereo(lefts, rights, BOARD, left_camera=left)
    small = left.scaled(0.5)
    with pytest.raises(InputError, match="the left camera is calibrated for 480x360 images, the left images are 960x720"):
        calibrate_stereo(lefts, rights, BOARD, left_camera=small, right_camera=right)
    with pytest.raises(InputError, match="the rig's right camera is calibrated for 480x360"):
        check_stereo(StereoRig(left, right.scaled(0.5), truth), lefts, rights, BOARD)
    fish = demo_camera(LensModel.FISHEYE, image_size=SIZE)
    with pytest.raises(InputError, match="different lens models: left standard, right fisheye"):
        calibrate_stereo(lefts, rights, BOARD, left_camera=left, right_camera=fish)


def test_image_sizes_must_match(world):
    left, right, _, lefts, rights, _ = world
    other = ImageSize(1280, 720)
    resized = [dataclasses.replace(d, image_size=other) for d in rights]
    with pytest.raises(InputError, match="the left images are 960x720 and the right images 1280x720"):
        calibrate_stereo(lefts, resized, BOARD)
    mixed = list(lefts)
    mixed[4] = dataclasses.replace(mixed[4], image_size=other)
    with pytest.raises(InputError, match="the left images come in different sizes: 1280x720, 960x720"):
        calibrate_stereo(mixed, rights, BOARD, left_camera=left, right_camera=right)


def test_check_rectification_input(world, calibrated):
    with pytest.raises(InputError, match="left_px and right_px must hold the same points, got 3 and 2"):
        check_rectification(calibrated.rig, np.zeros((3, 2)), np.zeros((2, 2)))
    with pytest.raises(InputError, match="left_px: no points given"):
        check_rectification(calibrated.rig, np.zeros((0, 2)), np.zeros((0, 2)))
    with pytest.raises(InputError, match=re.escape("right_px: expected an (N, 2) array")):
        check_rectification(calibrated.rig, np.zeros((3, 2)), np.zeros((3, 3)))


@pytest.mark.parametrize("changes, message", [
    ({"alpha": 1.5}, "alpha: must be between 0 and 1"),
    ({"intrinsics": "loose"}, "intrinsics: expected one of fixed, refine, same-focal, got 'loose'"),
    ({"expect_baseline_m": -0.3}, "expect_baseline_m: expected a positive number"),
    ({"disparity_sigma_px": 0}, "disparity_sigma_px: expected a positive number"),
    ({"pair_rotation_floor_deg": -1.0}, "pair_rotation_floor_deg: expected a non-negative number"),
    ({"max_dropped_fraction": 1.0}, r"max_dropped_fraction: must be in \[0, 1\)"),
    ({"ranges_m": ()}, "ranges_m: give at least one range"),
    ({"ranges_m": (2.0, -1.0)}, "ranges_m: expected a positive number"),
    ({"model": "fisheye", "mono": CalibrationOptions()}, "mono: its model is standard, the stereo model is fisheye"),
    ({"model": "pinhole"}, "model: unknown lens model 'pinhole'"),
])
def test_options_validation(changes, message):
    with pytest.raises(InputError, match=message):
        StereoOptions(**changes)


def test_options_defaults():
    o = StereoOptions(model="fisheye", intrinsics="fixed", ranges_m=[3, 1])
    assert o.model is LensModel.FISHEYE and o.intrinsics is IntrinsicsMode.FIXED
    assert o.mono.model is LensModel.FISHEYE and o.ranges_m == (3.0, 1.0)


# --- real data sets (skip when ../shared/data is absent) --------------------------------------

def _sorted(folder: Path, pattern: str) -> list[Path]:
    return sorted(folder.glob(pattern), key=natural_key)


@pytest.fixture(scope="module")
def opencv_sample():
    folder = data_dir("opencv_stereo_sample")
    board = parse_board("chessboard:9x6:25mm")  # square size unknown: only relative figures are checked
    return board, detect_images(_sorted(folder, "left*.jpg"), board), detect_images(_sorted(folder, "right*.jpg"), board)


@pytest.fixture(scope="module")
def fisheye_set():
    folder = data_dir("fisheye_stereo_sourishg")
    board = parse_board("chessboard:9x6:24.23mm")
    return board, detect_images(_sorted(folder, "left*.jpg"), board), detect_images(_sorted(folder, "right*.jpg"), board)


@pytest.fixture(scope="module")
def webcam_set():
    folder = data_dir("stereo_webcam_1280x720_bakaaayush")
    board = parse_board("chessboard:7x10:23mm")
    stamps = sorted(p.name[len("left_"):] for p in folder.glob("left_*.png"))
    assert stamps and all((folder / f"right_{s}").is_file() for s in stamps)
    return (board, detect_images([folder / f"left_{s}" for s in stamps], board),
            detect_images([folder / f"right_{s}" for s in stamps], board))


@pytest.mark.realdata
def test_opencv_sample(opencv_sample):
    board, lefts, rights = opencv_sample
    assert len(lefts) == len(rights) == 13
    r = calibrate_stereo(lefts, rights, board)
    assert r.n_used == 13
    assert r.rms_px <= 0.20  # measured 0.193 (plain OpenCV, fixed intrinsics, (5,5) window: 0.22)
    assert r.vertical_error_px.median <= 0.10  # measured 0.072
    assert r.epipolar_error_px.mean < 0.15  # measured 0.099
    # the reference (OpenCV's stereo_calib sample) gives |T| = 3.343 squares
    assert r.rig.baseline_m / 0.025 == pytest.approx(3.343, rel=0.01)
    # the rig's own figures are good, but no rig is better than its cameras: each camera alone is usable
    # (issue 22: this said good beside 6-7 px of projection σ at the image corners, shown as notes)
    left, right = (calibrate_camera(d, board) for d in (lefts, rights))
    assert left.verdict is Verdict.USABLE and right.verdict is Verdict.USABLE
    assert r.verdict is Verdict.USABLE
    assert not [x for x in r.reasons if x.code.startswith(("left-", "right-")) and x.severity is Severity.INFO]
    worst = max(left.uncertainty.worst_px, r.left_uncertainty.worst_px)
    assert worst > 5  # the bottom-left corner pixel, which no board reached: about 12 px
    assert any(f"{r.left_uncertainty.worst_px:.2f} px" in x.message for x in r.reasons if x.code.startswith("left-"))


@pytest.mark.realdata
def test_fisheye_set_calibrates_with_defaults(fisheye_set):
    board, lefts, rights = fisheye_set
    assert len(lefts) == 29
    r = calibrate_stereo(lefts, rights, board, options=StereoOptions(model=LensModel.FISHEYE))
    # 3 pairs (left11, left19, left23) fit at about 1 px while their single views fit at 0.15 px:
    # they are dropped; with all 29 the best rigid-rig fit is 0.47 px (plain OpenCV: 0.53)
    assert r.n_used >= 26
    assert r.rms_px <= 0.40  # measured 0.338
    assert r.rig.baseline_m == pytest.approx(0.110, rel=0.02)
    assert r.epipolar_error_px.mean < 0.4


@pytest.mark.realdata
def test_webcam_rig_is_poor(webcam_set):
    board, lefts, rights = webcam_set
    r = calibrate_stereo(lefts, rights, board)
    assert r.verdict is Verdict.POOR
    codes = _codes(r)
    assert {"stereo-rms", "vertical-error", "pose-spread"} <= codes
    stereo_rms = next(x for x in r.reasons if x.code == "stereo-rms")
    assert stereo_rms.severity is Severity.PROBLEM and "not synchronised" in stereo_rms.message
    assert r.rms_px > 5.0
