"""Guided capture's pieces: edge widths and the blur rule, the calibration's information view by view, holdable
poses and the next best pose, the simulation (small: 320x240, few frames)."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
from numpy.testing import assert_allclose

from epipolar.apps.capture_sim import SimulationOptions, simulate_capture, simulate_rig_capture
from epipolar.calibration.capture_guide import Guide, ghost_distance, quick_solve
from epipolar.calibration.capture_poses import (
    board_quad,
    describe_move,
    holdable_poses,
    in_view,
    place_board,
    quad_px,
    start_sequence,
)
from epipolar.calibration.capture_rules import KeepRule, Target, blur_reason
from epipolar.calibration.capture_sharpness import edge_widths, resolution_scale
from epipolar.calibration.information import CalibrationInformation, view_influence
from epipolar.calibration.mono import calibrate_camera
from epipolar.calibration.rig_information import quick_rig_solve, triangulated_depth_m
from epipolar.calibration.types import CalibrationOptions
from epipolar.calibration.uncertainty import view_jacobian
from epipolar.calibration.uncertainty_types import UseRegion
from epipolar.cli import main
from epipolar.core.camera import CameraModel, ImageSize, LensModel
from epipolar.core.errors import InputError
from epipolar.core.geometry import Pose
from epipolar.detection.detect import detect_board
from epipolar.detection.types import Detection, DetectionStatus
from epipolar.io.camera_file import load_camera, save_camera
from epipolar.io.rig_file import load_rig, save_rig
from epipolar.synth.boards import board_corners_px, random_board_poses, render_board
from epipolar.synth.cameras import demo_camera, demo_rig
from epipolar.synth.options import RenderOptions
from epipolar.targets.board import parse_board

BOARD = parse_board("chessboard:9x6:25mm")
SIZE = ImageSize(640, 480)


def _observed(camera, poses, rng, noise=0.1):
    out = []
    for k, p in enumerate(poses):
        ids, px = board_corners_px(camera, BOARD, p)
        out.append(Detection(name=f"view{k}", status=DetectionStatus.FOUND, image_size=camera.image_size,
                             corners_px=px + rng.normal(0, noise, px.shape), ids=ids))
    return out


@pytest.fixture(scope="module")
def camera():
    return demo_camera(image_size=SIZE)


@pytest.fixture(scope="module")
def calibrated(camera):
    rng = np.random.default_rng(7)
    poses = random_board_poses(camera, BOARD, 8, rng=rng)
    dets = _observed(camera, poses, rng)
    return calibrate_camera(dets, BOARD), dets


# --- sharpness -------------------------------------------------------------------------------

def _smear(img: np.ndarray, length: int, angle_deg: float) -> np.ndarray:
    k = np.zeros((length, length), np.float32)
    c, a = (length - 1) / 2, math.radians(angle_deg)
    for t in np.linspace(-c, c, 4 * length):
        k[round(c + t * math.sin(a)), round(c + t * math.cos(a))] = 1.0
    return cv2.filter2D(img, -1, k / k.sum())


def test_edge_widths_tell_a_smear_from_a_soft_lens(camera):
    pose = place_board(camera, BOARD, (0.5, 0.5), 0.55, 0.0, 0.0).cam_from_board
    sharp = render_board(camera, BOARD, pose)
    soft = render_board(camera, BOARD, pose, options=RenderOptions(blur_sigma_px=1.5))
    det = detect_board(sharp, BOARD)
    w_sharp, w_soft = edge_widths(sharp, det, BOARD), edge_widths(soft, det, BOARD)
    w_moved = edge_widths(_smear(sharp, 9, 0.0), det, BOARD)  # 9 px along the image x (the board's rows)
    # anti-aliased render: about 1.3 px; a Gaussian of 1.5 px adds 2.56 σ = 3.8 px in quadrature, both ways
    assert w_sharp.worst_px < 2.0 and w_sharp.motion_px < 1.0
    assert_allclose([w_soft.rows_px, w_soft.columns_px], math.hypot(1.3, 2.563 * 1.5), rtol=0.25)
    assert w_soft.motion_px < 1.5
    # the smear widens the edges across it (along the columns) and leaves the others: 0.8 L of rise
    assert w_moved.columns_px > 6.0 and w_moved.rows_px < 2.5 and w_moved.motion_px > 6.0
    rule = KeepRule()
    assert blur_reason(w_sharp, SIZE, rule) is None and blur_reason(w_soft, SIZE, rule) is None
    why = blur_reason(w_moved, SIZE, rule)
    assert why is not None and why.startswith("smeared") and "along its rows" in why and "moved" in why
    # the limits scale with the image diagonal: the same smear at 4x the resolution is a small one
    assert resolution_scale(SIZE) == pytest.approx(1.0) and resolution_scale(ImageSize(2560, 1920)) == pytest.approx(4)
    assert blur_reason(w_moved, ImageSize(2560, 1920), rule) is None


def test_edge_widths_of_a_charuco_board_and_none_for_circles():
    cam = demo_camera(image_size=ImageSize(800, 600))
    board = parse_board("charuco:7x5:30mm:22mm:DICT_4X4_50")
    pose = place_board(cam, board, (0.5, 0.5), 0.6, 20.0, 0.0).cam_from_board
    img = render_board(cam, board, pose)
    det = detect_board(img, board)
    w = edge_widths(img, det, board)
    assert w is not None and w.worst_px < 2.5 and math.isfinite(w.motion_px)
    smeared = edge_widths(_smear(img, 11, 90.0), det, board)
    assert smeared is not None and smeared.motion_px > 4.0  # along the image y: the board's columns
    circles = parse_board("circles:4x11:20mm:asym")
    assert edge_widths(img, det.replace(ids=det.ids[:0], corners_px=det.corners_px[:0]), circles) is None


# --- information -----------------------------------------------------------------------------

def test_information_reproduces_the_calibrations_map_and_adds_views_in_closed_form(calibrated, camera):
    calib, _ = calibrated
    info = CalibrationInformation.of(calib)
    mj = info.map_jacobian()
    std, sig = info.figures(mj=mj)
    assert_allclose(sig, calib.uncertainty.sigma_px.ravel()[mj.cells], rtol=1e-6)
    cand = holdable_poses(calib.camera, BOARD)[:20]
    _, scored = info.score_poses(BOARD.points_board, [c.cam_from_board for c in cand], mj=mj)
    _, again = info.with_views(BOARD.points_board, [cand[3].cam_from_board]).figures(mj=mj)
    assert_allclose(scored[3], again, rtol=1e-9)
    assert np.all(scored.max(axis=1) <= sig.max() * (1 + 1e-9))  # a view never adds uncertainty at the worst cell
    with pytest.raises(InputError, match="noise_px"):
        CalibrationInformation(calib.camera, [], [], noise_px=0.0)


def test_view_influence_names_the_view_that_matters(camera):
    rng = np.random.default_rng(3)
    poses = [place_board(camera, BOARD, (0.5, 0.5), 0.5, t, a).cam_from_board
             for t, a in ((0, 0), (35, 0), (35, 90), (35, 180), (35, 270))]
    corner = place_board(camera, BOARD, (0.2, 0.2), 0.3, 30, 225).cam_from_board  # the only view at a corner
    dets = _observed(camera, [*poses, corner], rng)
    dets.append(dets[1].replace(name="copy-of-view1"))  # the same photo twice counts once
    calib = calibrate_camera(dets, BOARD)
    rows = {r.name: r for r in view_influence(calib)}
    assert rows["view5"].growth > max(rows[f"view{k}"].growth for k in (0, 2, 3, 4))
    assert rows["view1"].growth == pytest.approx(1.0) and rows["copy-of-view1"].growth == pytest.approx(1.0)
    assert all(r.worst_px == pytest.approx(calib.uncertainty.worst_px, rel=1e-6) for r in rows.values())
    # the worst σ is the one the verdict judges: over a use region, its corners included, at a working distance
    region = UseRegion(80.0, 60.0, 559.0, 419.0)
    calib = calibrate_camera(dets, BOARD, options=CalibrationOptions(use_region=region, distance_m=0.6))
    assert calib.uncertainty.region == region and calib.uncertainty.distance_m == 0.6
    rows = {r.name: r for r in view_influence(calib)}
    assert all(r.worst_px == pytest.approx(calib.uncertainty.worst_px, rel=1e-6) for r in rows.values())


# --- poses and the guide -------------------------------------------------------------------------

def test_holdable_poses_stay_in_view_and_read_as_words(camera):
    poses = holdable_poses(camera, BOARD)
    assert len(poses) > 100 and all(in_view(camera, BOARD, p.cam_from_board) for p in poses[::7])
    assert max(p.tilt_deg for p in poses) == pytest.approx(45.0)
    centres = np.array([p.centre for p in poses])
    assert centres.min() < 0.2 and centres.max() > 0.8  # the whole image
    hp = place_board(camera, BOARD, (0.2, 0.8), 0.4, 30.0, 270.0)
    assert describe_move(hp, camera, BOARD) == ("hold the board at the lower left of the view, about a third of the "
                                               "view wide, and turn its top edge away about 30°")
    live = detect_board(render_board(camera, BOARD, place_board(camera, BOARD, (0.7, 0.3), 0.4, 0, 0).cam_from_board),
                        BOARD)
    assert describe_move(hp, camera, BOARD, live).startswith("move the board to the lower left")
    quad = board_quad(live, BOARD)
    assert quad.shape == (4, 2) and np.all(quad[:, 0] > 0.4 * 640)
    assert len(start_sequence(camera, BOARD)) == 5


def test_guide_starts_then_plans_the_pose_that_lowers_the_target(calibrated):
    calib, _ = calibrated
    target = Target.parse("0.3px@95%")
    guide = Guide(BOARD, SIZE, target=target)
    first = guide.plan(None, 0)
    assert first.pose.label.startswith("start: facing") and first.figure_now is None
    nxt = guide.plan(calib, len(calib.used_views))
    assert nxt.pose.label == "next best" and nxt.figure_after < nxt.figure_now
    assert nxt.figure_now == pytest.approx(target.measure(calib), rel=1e-6)
    # better than any other holdable pose, by the same figure
    info = CalibrationInformation.of(calib)
    cand = holdable_poses(calib.camera, BOARD)
    std, sig = info.score_poses(BOARD.points_board, [c.cam_from_board for c in cand], mj=info.map_jacobian())
    assert nxt.figure_after <= float(np.min(target.predict(std, sig, calib.camera.K))) + 1e-12
    # the live board at the suggested pose matches its ghost, one elsewhere does not
    at = detect_board(render_board(calib.camera, BOARD, nxt.pose.cam_from_board), BOARD)
    assert ghost_distance(at, nxt, BOARD) < 0.01
    away = guide.plan(calib, len(calib.used_views), avoid=[nxt.pose.centre])
    assert math.hypot(away.pose.centre[0] - nxt.pose.centre[0], away.pose.centre[1] - nxt.pose.centre[1]) >= 0.15


def test_target_figures_and_their_cells():
    t = Target.parse("0.3px@95%", distance_m=2.0)
    assert t.distance_m == 2.0 and "at 2 m" in t.describe()
    with pytest.raises(InputError, match="--distance goes with a projection target"):
        Target.parse("0.2px", distance_m=2.0)
    cells = np.array([[0.1] * 18 + [np.nan, np.nan] + [0.5, 0.4]])  # the lens sees 20 cells
    # numpy's "higher" quantile over the 20 cells seen (the blind ones do not count): index ceil(0.9 * 19)
    assert Target.parse("0.3px@90%").share_of(cells)[0] == pytest.approx(0.4)
    assert t.share_of(np.full((1, 4), np.nan))[0] == math.inf
    assert Target.parse("1cm@2m").predict(np.array([[10.0, 10.0, 1, 1, 0, 0, 0, 0, 0]]), None,
                                          np.diag([1000.0, 1000.0, 1.0]))[0] == pytest.approx(0.02)


def test_quick_solve_agrees_with_the_calibration(calibrated):
    calib, dets = calibrated
    solve = quick_solve(dets, BOARD, calib.camera)
    assert_allclose(solve.camera.K, calib.camera.K, rtol=1e-4)  # the same views, the same optimum
    assert solve.information.noise_px == pytest.approx(calib.camera.covariance.noise_px, rel=0.05)
    with pytest.raises(InputError, match="at least 3 views"):
        quick_solve(dets[:2], BOARD, calib.camera)


# --- the rig ---------------------------------------------------------------------------------

def test_rig_pair_jacobian_moves_the_board_in_the_left_frame(rng):
    """The rig's information moves each pair's board in the left camera's frame; the right camera sees that motion
    through ``right_from_left.adjoint()``: the same as the point-by-point chain rule, and as a finite difference."""
    rig = demo_rig(image_size=SIZE)
    rl = rig.right_from_left
    obj = BOARD.points_board
    for pose in random_board_poses(rig.left, BOARD, 3, rng=rng):
        _, _, J_right = view_jacobian(rig.right, obj, rl @ pose)
        J = J_right @ rl.adjoint()
        # the chain rule point by point: a motion (ω, τ) moves p_left by ω × p_left + τ, p_right by R of that
        p_left = pose.apply(obj)
        dq_dp = J_right[:, 3:].reshape(-1, 2, 3)
        skew = np.zeros((len(p_left), 3, 3))  # [p_left]×, as the rig's information wrote it before the adjoint
        skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -p_left[:, 2], p_left[:, 1], -p_left[:, 0]
        skew[:, 1, 0], skew[:, 2, 0], skew[:, 2, 1] = p_left[:, 2], -p_left[:, 1], p_left[:, 0]
        chain = np.concatenate([dq_dp @ rl.R @ -skew, dq_dp @ rl.R], axis=2).reshape(-1, 6)
        assert_allclose(J, chain, rtol=1e-10, atol=1e-9)
        # central differences of the right pixels under a small motion of the board in the left frame
        fd = np.zeros_like(J)
        for k in range(6):
            e = np.zeros(6)
            e[k] = 1e-6
            moved = [Pose(cv2.Rodrigues(m[:3].reshape(3, 1))[0], m[3:]) @ pose for m in (e, -e)]
            px = [rig.right.project((rl @ m).apply(obj)) for m in moved]
            fd[:, k] = (px[0] - px[1]).reshape(-1) / 2e-6
        # entries up to ~600 px per unit, step 1e-6: central differences good to ~1e-7; leaving out the
        # t × Rω term (a 12 cm baseline) is off by ~70
        assert_allclose(J, fd, rtol=0, atol=1e-5)


def test_rig_information_predicts_the_depth_error(tmp_path):
    rig = demo_rig(image_size=SIZE)
    cands = [c for c in holdable_poses(rig.left, BOARD) if in_view(rig.right, BOARD, rig.right_from_left @ c.cam_from_board)]
    sel = [cands[k] for k in np.random.default_rng(0).choice(len(cands), 10, replace=False)]
    ray = rig.left.unproject(np.array([[rig.left.cx, rig.left.cy]]))[0]
    point = ray / ray[2] * 3.0
    ql, qr = rig.left.project(point[None]), rig.right.project(rig.right_from_left.apply(point[None]))
    errors, sigmas = [], []
    for seed in range(6):
        rng = np.random.default_rng(seed)
        left = _observed(rig.left, [c.cam_from_board for c in sel], rng)
        right = _observed(rig.right, [rig.right_from_left @ c.cam_from_board for c in sel], rng)
        solve = quick_rig_solve(left, right, BOARD, rig.left, rig.right, rig.right_from_left)
        errors.append(float(triangulated_depth_m(solve.left, solve.right, solve.right_from_left, ql, qr)[0]) - 3.0)
        sigmas.append(solve.information.depth_sigma_m(3.0))
    # six seeds: the RMS error within a factor 2 of the predicted σ (the RMS of 6 draws spreads by ±30 %)
    assert 0.5 < math.sqrt(np.mean(np.square(errors))) / np.mean(sigmas) < 2.0
    better = solve.information.score_poses(BOARD.points_board, [c.cam_from_board for c in cands[:30]], 3.0)
    assert np.all(better <= sigmas[-1] * (1 + 1e-9))


# --- the simulation --------------------------------------------------------------------------

def test_simulated_capture_meets_a_loose_target_and_checks_itself(camera):
    options = SimulationOptions(target=Target.parse("1px@90%"), max_frames=20, seed=1)
    guided = simulate_capture(camera, BOARD, options=options)
    assert guided.target_met and 3 <= guided.views <= 12 and guided.frames <= 20
    assert guided.calibration is not None and guided.figure <= 1.0
    assert guided.figure == pytest.approx(Target.parse("1px@90%").measure(guided.calibration))
    # the written camera's actual error against the truth is what its predicted σ says, within 2x at the worst
    assert 0.2 < guided.actual_worst_px / guided.predicted_worst_px < 2.0
    d = guided.to_dict()
    assert {"views", "target_met", "predicted_worst_px", "actual_worst_px"} <= set(d)
    # beside it, what the covariance predicts for the worst of the same cells, and where the actual one falls
    assert 0.0 <= d["actual_worst_percentile"] <= 1.0 and d["predicted_worst_median_px"] > 0
    assert len(guided.true_poses) == guided.views
    unguided = simulate_capture(camera, BOARD, options=SimulationOptions(target=Target.parse("1px@90%"), max_frames=20,
                                                                         seed=1, guide=False))
    assert unguided.frames <= 20 and unguided.views >= 3


def test_a_simulated_target_at_a_distance_grades_the_written_camera_there(camera):
    target = Target.parse("1px@90%", distance_m=2.0)
    r = simulate_capture(camera, BOARD, options=SimulationOptions(target=target, max_frames=20, seed=1))
    assert r.calibration is not None and r.calibration.uncertainty is not None
    assert r.calibration.uncertainty.distance_m == 2.0


def test_cli_simulate_prints_one_json_line_and_writes_the_camera(tmp_path, capsys, camera):
    truth = tmp_path / "truth.json"
    save_camera(truth, camera)
    out = tmp_path / "cam.json"
    code = main(["capture", "--simulate", str(truth), "--board", BOARD.spec, "--guide", "on", "--target", "1px@90%",
                 "--max-frames", "15", "--seed", "2", "-o", str(out), "--json"])
    lines = capsys.readouterr().out.strip().splitlines()
    assert code == 0 and len(lines) == 1
    d = json.loads(lines[0])
    assert d["target_met"] is True and d["guide"] is True and d["seed"] == 2 and d["views"] >= 3
    assert d["predicted_worst_px"] > 0 and d["actual_worst_px"] > 0 and d["output"] == str(out)
    assert load_camera(out).image_size == SIZE
    assert main(["capture", "--simulate", str(truth), "--board", BOARD.spec, "-o", str(out), "0"]) == 2
    assert main(["capture", "--simulate", str(truth), "--board", BOARD.spec]) == 2


def test_rig_simulation_towards_a_depth_target(tmp_path, capsys):
    rig = demo_rig(image_size=SIZE)
    truth = tmp_path / "rig.json"
    save_rig(truth, rig)
    out = tmp_path / "out.json"
    code = main(["capture", "--simulate", str(truth), "--board", BOARD.spec, "--target", "2cm@3m", "--max-frames", "12",
                 "--seed", "0", "-o", str(out), "--json"])
    d = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert code == 0 and d["views"] >= 3 and d["predicted_depth_sigma_m"] > 0 and d["actual_depth_error_m"] >= 0
    # met: the figure, by a rig whose verdict is not poor and asks for no more views (10 at least)
    assert d["target_met"] == (d["figure_m"] <= 0.02 and d["verdict"] != "poor" and d["views"] >= 10)
    assert load_rig(out).baseline_m == pytest.approx(rig.baseline_m, rel=0.05)
    with pytest.raises(InputError, match="depth target"):
        simulate_rig_capture(rig, BOARD, options=SimulationOptions(target=Target.parse("0.3px@95%")))
    assert main(["capture", "--simulate", str(truth), "--board", BOARD.spec, "-o", str(out)]) == 2


def test_simulation_of_a_fisheye_keeps_to_what_its_lens_sees():
    fish = demo_camera(LensModel.FISHEYE, image_size=ImageSize(640, 480))
    r = simulate_capture(fish, BOARD, options=SimulationOptions(target=Target.parse("1px@90%"), max_frames=12, seed=0))
    assert r.calibration is not None and r.calibration.camera.is_fisheye and r.views >= 3
    assert math.isfinite(r.actual_worst_px) and math.isfinite(r.predicted_worst_px)
    assert quad_px(fish, BOARD, place_board(fish, BOARD, (0.5, 0.5), 0.5, 0, 0).cam_from_board).shape == (4, 2)
    # the truth's lens is taken whole: a fisheye with two Kannala-Brandt terms is calibrated with two
    from epipolar.apps.capture_sim import truth_lens

    two = CameraModel(fish.image_size, LensModel.FISHEYE, fish.K, np.array([fish.dist[0], fish.dist[1], 0.0, 0.0]))
    assert truth_lens(two) == (LensModel.FISHEYE, 2) and truth_lens(fish) == (LensModel.FISHEYE, 4)
    assert truth_lens(demo_camera(image_size=SIZE)) == (LensModel.STANDARD, 4)
    r2 = simulate_capture(two, BOARD, options=SimulationOptions(target=Target.parse("1px@90%"), max_frames=12, seed=0))
    assert r2.calibration is not None and np.all(r2.calibration.camera.dist[2:] == 0.0)
    assert np.all(r2.calibration.camera.dist[:2] != 0.0)


def test_the_fixed_plan_puts_the_board_into_corners_and_edges_and_is_for_simulation_only(tmp_path, camera):
    from epipolar.apps.capture_sim import FIXED_PLAN

    options = SimulationOptions(guide=False, fixed_plan=True, target=Target.parse("1px@90%"), max_frames=12, seed=0)
    r = simulate_capture(camera, BOARD, options=options)
    assert r.views >= 9 and r.frames <= 12 and r.calibration is not None
    # the first nine views go where the plan says: their board centres spread over the whole image
    centres = np.array([np.mean(p, axis=0) for p in (camera.project(pose.apply(BOARD.points_board))
                                                     for pose in r.true_poses[:len(FIXED_PLAN)])])
    w, h = camera.image_size.cv
    assert centres[:, 0].min() < 0.35 * w and centres[:, 0].max() > 0.65 * w
    assert centres[:, 1].min() < 0.35 * h and centres[:, 1].max() > 0.65 * h
    with pytest.raises(InputError, match="fixed plan"):
        SimulationOptions(guide=True, fixed_plan=True)
    truth = tmp_path / "truth.json"
    save_camera(truth, camera)
    assert main(["capture", "--board", BOARD.spec, "--guide", "fixed", str(tmp_path), "-o", str(tmp_path / "s")]) == 2
