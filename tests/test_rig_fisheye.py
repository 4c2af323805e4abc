"""A rig of two fisheyes in the running solve and the depth information that plans its next pair."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import truth_detections
from epipolar.calibration.rig_information import RigInformation, quick_rig_solve
from epipolar.core.camera import ImageSize
from epipolar.core.errors import InputError
from epipolar.core.geometry import Pose
from epipolar.synth.boards import random_board_poses
from epipolar.synth.cameras import demo_camera, demo_rig
from epipolar.targets.board import parse_board

SIZE = ImageSize(640, 480)
BOARD = parse_board("chessboard:9x6:40mm")


def _pairs(rig, n: int, seed: int):
    rng = np.random.default_rng(seed)
    poses = random_board_poses(rig.left, BOARD, n, rng=rng, distance_m=(0.5, 1.2), max_tilt_deg=40)
    poses = [p for p in poses if len(truth_detections(rig.right, BOARD, [rig.right_from_left @ p], rng, 0.0)[0].ids)
             == BOARD.n_points][:n]
    left = truth_detections(rig.left, BOARD, poses, rng, 0.1)
    right = truth_detections(rig.right, BOARD, [rig.right_from_left @ p for p in poses], rng, 0.1)
    return poses, left, right


def test_the_running_rig_solve_takes_two_fisheyes_and_finds_the_rig():
    rig = demo_rig("fisheye", image_size=SIZE)
    poses, left, right = _pairs(rig, 10, 4)
    start_l = rig.left.scaled(1.0)
    K = start_l.K.copy()
    K[0, 0] *= 1.03
    K[1, 1] *= 1.03
    from dataclasses import replace

    start = replace(start_l, K=K, covariance=None)
    nudge = Pose.from_rvec_tvec(np.array([0.01, -0.005, 0.0]), np.array([0.004, 0.0, 0.002])) @ rig.right_from_left
    solve = quick_rig_solve(left, right, BOARD, start, replace(rig.right, covariance=None), nudge)
    assert solve.left.is_fisheye and solve.right.is_fisheye
    assert solve.left.fx == pytest.approx(rig.left.fx, rel=0.005)
    assert np.linalg.norm(solve.right_from_left.t) == pytest.approx(rig.baseline_m, rel=0.01)
    assert 0.05 < solve.rms_px < 0.2  # the corners' 0.1 px noise
    sigma = solve.information.depth_sigma_m(2.0)
    assert np.isfinite(sigma) and sigma > 0
    # one more pair can only add information
    more = solve.information.score_poses(BOARD.points_board, poses[:3], 2.0)
    assert np.all(more <= sigma * (1 + 1e-9))


def test_the_running_rig_solve_holds_the_fisheye_terms_past_those_asked_for():
    from dataclasses import replace

    rig = demo_rig("fisheye", image_size=SIZE)
    two = [replace(c, dist=np.array([c.dist[0], c.dist[1], 0.0, 0.0]), covariance=None) for c in (rig.left, rig.right)]
    truth = replace(rig, left=two[0], right=two[1])
    poses, left, right = _pairs(truth, 10, 5)
    solve = quick_rig_solve(left, right, BOARD, *two, truth.right_from_left, fisheye_terms=2)
    assert np.all(solve.left.dist[2:] == 0.0) and np.all(solve.right.dist[2:] == 0.0)
    assert solve.information.n_left == 6 and solve.information.n_right == 6
    free = quick_rig_solve(left, right, BOARD, *two, truth.right_from_left)
    assert free.information.n_left == 8 and np.any(free.left.dist[2:] != 0.0)
    # two terms fewer to estimate: the same pairs pin the depth down at least as well
    assert solve.information.depth_sigma_m(2.0) <= free.information.depth_sigma_m(2.0) * (1 + 1e-6)


def test_each_camera_of_a_fisheye_rig_keeps_the_terms_its_own_views_choose():
    from dataclasses import replace

    from epipolar.calibration.stereo import calibrate_stereo
    from epipolar.calibration.stereo_types import StereoOptions
    from epipolar.calibration.types import CalibrationOptions

    rig = demo_rig("fisheye", image_size=SIZE)
    two = replace(rig, left=replace(rig.left, dist=np.array([rig.left.dist[0], rig.left.dist[1], 0.0, 0.0])),
                  right=replace(rig.right, dist=np.array([rig.right.dist[0], 0.0, 0.0, 0.0])))
    _, left, right = _pairs(two, 14, 6)
    options = StereoOptions(model="fisheye", mono=CalibrationOptions(model="fisheye", holdout_folds=3),
                            choose_fisheye_terms=True)
    calib = calibrate_stereo(left, right, BOARD, options=options)
    for side, mono, cam in (("left", calib.left_calibration, calib.rig.left),
                            ("right", calib.right_calibration, calib.rig.right)):
        note = next(r for r in mono.reasons if r.code == "model-auto")
        assert note.message.startswith("--fisheye-terms auto chose the fisheye model"), side
        n = mono.camera.fisheye_terms
        assert cam.fisheye_terms <= n and np.all(cam.dist[n:] == 0.0), side  # the rig solve held the rest
    with pytest.raises(InputError, match="choose_fisheye_terms"):
        StereoOptions(choose_fisheye_terms=True)
    assert two.left.fisheye_terms == 2 and two.right.fisheye_terms == 1 and demo_camera().fisheye_terms == 4


def test_a_rig_of_a_fisheye_and_a_pinhole_is_refused_in_words():
    fish = demo_camera("fisheye", image_size=SIZE)
    pin = demo_camera("standard", image_size=SIZE)
    with pytest.raises(InputError, match="both cameras fisheye, or both pinhole"):
        RigInformation(fish, pin, Pose.identity(), [BOARD.points_board], [Pose.identity()], noise_px=0.1)


def test_a_fisheye_rig_is_simulated_and_guided_towards_a_depth_target():
    from epipolar.apps.capture_sim import SimulationOptions, simulate_rig_capture
    from epipolar.calibration.capture_rules import Target

    rig = demo_rig("fisheye", image_size=SIZE)
    r = simulate_rig_capture(rig, BOARD, options=SimulationOptions(target=Target.parse("2cm@2m"), max_frames=12, seed=0))
    assert r.calibration is not None and r.calibration.rig.left.is_fisheye and r.views >= 6
    assert r.frames <= 12 and np.isfinite(r.predicted_m) and np.isfinite(r.actual_m)
    mixed = replace_right(rig, demo_camera("standard", image_size=SIZE))
    with pytest.raises(InputError, match="both cameras fisheye, or both pinhole"):
        simulate_rig_capture(mixed, BOARD, options=SimulationOptions(target=Target.parse("2cm@2m")))


def replace_right(rig, right):
    from dataclasses import replace

    return replace(rig, right=right)
