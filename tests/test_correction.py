"""A rig that corrects its own rectification: pitch and roll from natural features, every refusal,
the rig file's record, ``epipolar check --fix`` and run mode's ``--auto-correct``, on a 320x240 rig."""

from __future__ import annotations

import json
import math
import os
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from conftest import data_dir
from epipolar.apps.pipeline import PairWork
from epipolar.apps.runmode import RunMode, RunOptions
from epipolar.apps.triggers import lines_trigger
from epipolar.calibration.correction import (
    CorrectionOptions,
    CorrectionRefusal,
    correct_rig,
    correction_matches,
    rotate_right_camera,
    target_disparity_offset,
)
from epipolar.calibration.health import HealthMonitor
from epipolar.cli import main
from epipolar.core.camera import CameraModel, ImageSize
from epipolar.core.errors import FileFormatError, InputError
from epipolar.core.geometry import Pose
from epipolar.depth.stereo_depth import StereoDepth
from epipolar.io.distances import read_distances
from epipolar.io.middlebury import import_middlebury, load_middlebury_scene
from epipolar.io.rig_file import load_rig_corrections, open_rig, rig_to_dict, save_rig
from epipolar.sources.stereo import ArrayPairSource, FramePair
from epipolar.stereo.hartley import rectify_uncalibrated
from epipolar.stereo.rectification import rectified_offsets, rectify_calibrated
from epipolar.stereo.rig import StereoRig
from epipolar.synth.boards import render_board
from epipolar.synth.cameras import demo_rig
from epipolar.synth.scenes import depth_scene, plane_scene
from epipolar.synth.trace import rectified_depth, rectified_panel_index, render_scene
from epipolar.targets.board import parse_board

SIZE = ImageSize(320, 240)


def _render(rig: StereoRig, scene) -> tuple[np.ndarray, np.ndarray]:
    return render_scene(rig.left, scene), render_scene(rig.right, scene, camera_from_scene=rig.right_from_left)


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """The true rig, the depth-strip scene (1..10 m) rendered through it, and its matches."""
    rig = demo_rig(image_size=SIZE)
    rect = rectify_calibrated(rig)
    scene = depth_scene(rig, rect=rect)
    left, right = _render(rig, scene)
    matches = correction_matches(rig, [(left, right)])
    root = tmp_path_factory.mktemp("correction")
    cv2.imwrite(str(root / "left.png"), left)
    cv2.imwrite(str(root / "right.png"), right)
    save_rig(root / "rig.json", rig)
    return SimpleNamespace(rig=rig, rect=rect, scene=scene, left=left, right=right, matches=matches, root=root)


def _believed(world, pitch_deg: float, roll_deg: float) -> tuple[StereoRig, object]:
    """The rig file's belief when the right camera turned by the opposite since calibration."""
    rig = rotate_right_camera(world.rig, world.rect, pitch_deg, roll_deg)
    return rig, rectify_calibrated(rig)


def _true_median_px(world, rig: StereoRig, rect) -> float:
    a, b = world.matches[0]
    return float(np.median(np.abs(rectified_offsets(rig, rect, a, b))))


# =========================================================================================
# The solver
# =========================================================================================
@pytest.mark.parametrize(("pitch", "roll"), [(0.5, 0.0), (0.0, -1.0), (-0.31, 0.12)])
def test_pitch_and_roll_come_back(world, pitch, roll):
    bad, bad_rect = _believed(world, pitch, roll)
    fix = correct_rig(bad, bad_rect, world.matches)
    assert fix.applied and fix.refusal is None and fix.reason == ""
    # ~850 matches with ~0.05 px noise: sigma of the angles about 0.001 deg; the perturbation is
    # defined in the true rig's rectified frame, the fit in the believed one (they differ by
    # half the turn): 0.01 deg covers both
    assert fix.pitch_deg == pytest.approx(-pitch, abs=0.01) and fix.roll_deg == pytest.approx(-roll, abs=0.01)
    assert 0 < fix.pitch_std_deg < 0.005 and 0 < fix.roll_std_deg < 0.005
    assert fix.before.worst_px > 0.5 and fix.after.worst_px < 0.1
    # the vertical error after, on the same matches, within 0.05 px of the true rig's own
    assert fix.after.median_px == pytest.approx(_true_median_px(world, world.rig, world.rect), abs=0.05)
    # the right camera turned about its centre: baseline length and intrinsics kept
    assert fix.rig.baseline_m == pytest.approx(bad.baseline_m, rel=1e-12)
    assert fix.rig.left is bad.left and fix.rig.right is bad.right
    centre = -fix.rig.right_from_left.R.T @ fix.rig.right_from_left.t
    assert np.allclose(centre, -bad.right_from_left.R.T @ bad.right_from_left.t, atol=1e-12)
    assert fix.marker == f"corrected pitch {fix.pitch_deg:+.2f}° roll {fix.roll_deg:+.2f}°"
    assert fix.summary.startswith(fix.marker) and "before" in fix.summary and "after" in fix.summary


def test_depth_after_the_correction_is_back_within_half_a_percent(world):
    bad, bad_rect = _believed(world, 0.5, -0.3)
    fix = correct_rig(bad, bad_rect, world.matches)
    frame = StereoDepth(fix.rig, fix.rectification, near_m=0.8, far_m=12.0)(world.left, world.right)
    truth = rectified_depth(fix.rectification, world.scene)
    panel = rectified_panel_index(fix.rectification, world.scene)
    for i, strip in enumerate(world.scene.panels[:-1]):  # the strips at 1..10 m (the wall is last)
        inside = (panel == i) & np.isfinite(frame.depth_m)
        assert inside.sum() > 200, strip.name
        rel = np.median((frame.depth_m[inside] - truth[inside]) / truth[inside])
        assert abs(rel) < 0.005, f"{strip.name}: {100 * rel:.2f} %"


def test_a_good_rig_is_not_corrected(world):
    fix = correct_rig(world.rig, world.rect, world.matches)
    assert not fix.applied and fix.refusal is CorrectionRefusal.NOT_NEEDED
    assert "needs no correction" in fix.reason and fix.rig is world.rig and fix.rectification is world.rect
    assert abs(fix.pitch_deg) < 0.01 and abs(fix.roll_deg) < 0.01  # fitted, but not applied
    with pytest.raises(InputError, match="not applied"):
        fix.record()


def test_refused_with_too_few_matches(world):
    a, b = world.matches[0]
    bad, bad_rect = _believed(world, 0.5, 0.0)
    fix = correct_rig(bad, bad_rect, [(a[:30], b[:30])])
    assert not fix.applied and fix.refusal is CorrectionRefusal.TOO_FEW and "only 30" in fix.reason
    blank = np.full(SIZE.shape, 128, np.uint8)
    fix = correct_rig(bad, bad_rect, correction_matches(bad, [(blank, blank)]))
    assert fix.refusal is CorrectionRefusal.TOO_FEW and "only 0" in fix.reason


def test_refused_when_the_matches_lie_in_one_image_region(world):
    a, b = world.matches[0]
    keep = a[:, 0] < 90  # one side of the image
    bad, bad_rect = _believed(world, 0.0, 0.5)
    fix = correct_rig(bad, bad_rect, [(a[keep], b[keep])])
    assert fix.refusal is CorrectionRefusal.ONE_REGION and "one region" in fix.reason and "roll" in fix.reason


def test_refused_on_one_far_plane(world):
    far = plane_scene(world.rig, 10.0)
    matches = correction_matches(world.rig, [_render(world.rig, far)])
    bad, bad_rect = _believed(world, 0.5, 0.0)
    fix = correct_rig(bad, bad_rect, matches)
    assert len(matches[0][0]) > 100  # plenty of matches: the distance, not their number, refuses
    assert fix.refusal is CorrectionRefusal.ONE_DISTANCE
    assert "one distance" in fix.reason and "10.0 m" in fix.reason and "shift" in fix.reason


def test_refused_when_the_matches_do_not_pin_it_down(world, rng):
    a, b = world.matches[0]
    idx = rng.choice(len(a), 60, replace=False)
    noisy = b[idx] + rng.normal(0, 3.0, (60, 2))  # 3 px noise on 60 matches: ±0.07° of roll
    bad, bad_rect = _believed(world, 0.5, 0.0)
    fix = correct_rig(bad, bad_rect, [(a[idx], noisy)], options=CorrectionOptions(loss_scale_px=5.0))
    assert fix.refusal is CorrectionRefusal.UNCERTAIN and "pin the correction down" in fix.reason
    assert math.isfinite(fix.pitch_deg) and fix.roll_std_deg > 0.02


def test_refused_when_a_turn_does_not_explain_the_error(world):
    """A right camera whose focal length changed by 1.5 %: rows drift with y, which no turn undoes."""
    K = world.rig.right.K.copy()
    K[1, 1] *= 1.015
    right = CameraModel(SIZE, world.rig.right.model, K, world.rig.right.dist)
    believed = StereoRig(world.rig.left, right, world.rig.right_from_left)
    fix = correct_rig(believed, rectify_calibrated(believed), correction_matches(believed, [(world.left, world.right)]))
    assert fix.refusal is CorrectionRefusal.NO_GAIN and "does not explain" in fix.reason
    assert fix.before.worst_px > 1.0


def test_refused_for_an_uncalibrated_rectification(world):
    a, b = world.matches[0]
    hartley = rectify_uncalibrated(a, b, SIZE, left_camera=world.rig.left, right_camera=world.rig.right)
    fix = correct_rig(world.rig, hartley, world.matches)
    assert fix.refusal is CorrectionRefusal.UNCALIBRATED and "calibrate" in fix.reason


def test_bad_inputs_are_refused(world):
    a, b = world.matches[0]
    with pytest.raises(InputError, match="differ in length"):
        correct_rig(world.rig, world.rect, [(a, b[:-1])])
    with pytest.raises(InputError, match="left_px, right_px"):
        correct_rig(world.rig, world.rect, [a])
    with pytest.raises(InputError, match="CorrectionOptions"):
        correct_rig(world.rig, world.rect, world.matches, options={"min_matches": 10})
    with pytest.raises(InputError, match="min_matches"):
        CorrectionOptions(min_matches=2)
    with pytest.raises(InputError, match="min_spread_fraction"):
        CorrectionOptions(min_spread_fraction=1.5)


def test_a_board_detects_a_yaw_that_rows_cannot_see(world):
    """The right camera turned by 0.2° about the vertical axis: rows are fine, the disparity is
    off by f·tan(0.2°); a board of known size in view shows it."""
    board = parse_board("chessboard:9x6:40mm")
    pose = Pose(cv2.Rodrigues(np.array([0.3, -0.2, 0.05]))[0], [-0.16, -0.1, 1.1])
    right_pose = Pose(world.rig.right_from_left.R @ pose.R, world.rig.right_from_left.R @ pose.t
                      + world.rig.right_from_left.t)
    pair = (render_board(world.rig.left, board, pose), render_board(world.rig.right, board, right_pose))
    good = target_disparity_offset(world.rig, world.rect, [pair], board)
    assert good is not None and good.n_points == 54 and abs(good.offset_px) < 3 * good.offset_std_px + 0.05
    assert "no disparity offset" in good.summary
    R2 = world.rect.R2
    yaw = R2.T @ cv2.Rodrigues(np.array([0.0, math.radians(0.2), 0.0]))[0] @ R2
    turned = StereoRig(world.rig.left, world.rig.right,
                       Pose(yaw @ world.rig.right_from_left.R, yaw @ world.rig.right_from_left.t))
    found = target_disparity_offset(turned, rectify_calibrated(turned), [pair], board)
    f = rectify_calibrated(turned).P1[0, 0]
    assert abs(found.offset_px) == pytest.approx(f * math.tan(math.radians(0.2)), rel=0.15)
    assert abs(found.yaw_deg) == pytest.approx(0.2, rel=0.15) and "not corrected" in found.summary
    blank = np.full(SIZE.shape, 200, np.uint8)
    assert target_disparity_offset(world.rig, world.rect, [(blank, blank)], board) is None


# =========================================================================================
# The rig file's record
# =========================================================================================
def test_the_correction_record_round_trips_and_old_files_load(world, tmp_path):
    bad, bad_rect = _believed(world, 0.4, 0.2)
    fix = correct_rig(bad, bad_rect, world.matches)
    record = fix.record(source="bad.json", created="2026-02-01T10:00:00Z")
    save_rig(tmp_path / "fixed.json", fix.rig, rectification=fix.rectification, corrections=[record, record])
    back = load_rig_corrections(tmp_path / "fixed.json")
    assert len(back) == 2 and back[0].marker == record.marker
    assert back[0].pitch_deg == pytest.approx(record.pitch_deg, abs=1e-5)
    assert back[0].after.worst_px == pytest.approx(record.after.worst_px, abs=1e-4)
    assert back[0].source == "bad.json" and back[0].n_matches == record.n_matches
    setup = open_rig(tmp_path / "fixed.json")
    rig, rect = setup.rig, setup.stored_rectification
    assert np.allclose(rig.right_from_left.R, fix.rig.right_from_left.R) and np.allclose(rect.R2, fix.rectification.R2)
    assert load_rig_corrections(world.root / "rig.json") == ()  # a file from before corrections existed
    data = rig_to_dict(fix.rig, rectification=fix.rectification, corrections=[record])
    data["corrections"][0]["pitch_deg"] = "a lot"
    (tmp_path / "edited.json").write_text(json.dumps(data))
    with pytest.raises(FileFormatError, match=r"corrections\[0\]\.pitch_deg"):
        load_rig_corrections(tmp_path / "edited.json")
    with pytest.raises(InputError, match="CorrectionRecord"):
        rig_to_dict(fix.rig, corrections=[{"pitch_deg": 1}])


# =========================================================================================
# epipolar check --fix
# =========================================================================================
def _check(world, rig_path, *args) -> int:
    return main(["check", "--rig", str(rig_path), str(world.root / "left.png"), str(world.root / "right.png"), *args])


def test_cli_fix_writes_a_corrected_rig_and_leaves_the_input_alone(world, tmp_path, capsys):
    bad, _ = _believed(world, -0.3, 0.15)
    save_rig(tmp_path / "bad.json", bad)
    before = (tmp_path / "bad.json").read_bytes()
    assert _check(world, tmp_path / "bad.json", "--fix", "-o", str(tmp_path / "fixed.json")) == 0
    out = capsys.readouterr().out
    assert "corrected pitch +0.30° roll -0.15°" in out and "not corrected: a turn about the third axis (yaw)" in out
    assert f"wrote {tmp_path / 'fixed.json'}" in out
    assert (tmp_path / "bad.json").read_bytes() == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary file left behind
    (record,) = load_rig_corrections(tmp_path / "fixed.json")
    assert record.source == str(tmp_path / "bad.json") and record.after.worst_px < 0.1 < record.before.worst_px
    assert _check(world, tmp_path / "fixed.json") == 0  # the corrected rig passes the check
    capsys.readouterr()
    # corrected again: the record keeps the history
    again, _ = _believed(world, 0.2, 0.0)
    save_rig(tmp_path / "again.json", again, corrections=[record])
    assert _check(world, tmp_path / "again.json", "--fix", "-o", str(tmp_path / "fixed2.json"), "--json") == 0
    result = json.loads(capsys.readouterr().out)
    assert result["correction"]["applied"] and result["correction"]["written"] == str(tmp_path / "fixed2.json")
    assert len(load_rig_corrections(tmp_path / "fixed2.json")) == 2


def test_cli_fix_refusals_write_nothing(world, tmp_path, capsys):
    assert _check(world, world.root / "rig.json", "--fix", "-o", str(tmp_path / "x.json")) == 5
    assert "needs no correction" in capsys.readouterr().out and not (tmp_path / "x.json").exists()
    far = plane_scene(world.rig, 10.0)
    left, right = _render(world.rig, far)
    cv2.imwrite(str(tmp_path / "far_l.png"), left)
    cv2.imwrite(str(tmp_path / "far_r.png"), right)
    bad, _ = _believed(world, 0.5, 0.0)
    save_rig(tmp_path / "bad.json", bad)
    code = main(["check", "--rig", str(tmp_path / "bad.json"), str(tmp_path / "far_l.png"), str(tmp_path / "far_r.png"),
                 "--fix", "-o", str(tmp_path / "x.json")])
    out = capsys.readouterr().out
    assert code == 5 and "calibration-suspect" in out and "one distance" in out and "nothing written" in out
    assert not (tmp_path / "x.json").exists()


def test_cli_fix_never_writes_over_an_input(world, tmp_path, capsys):
    bad, _ = _believed(world, 0.5, 0.0)
    save_rig(tmp_path / "bad.json", bad)
    before = (tmp_path / "bad.json").read_bytes()
    assert _check(world, tmp_path / "bad.json", "--fix", "-o", str(tmp_path / "bad.json")) == 1
    assert "one of this command's inputs" in capsys.readouterr().err
    assert (tmp_path / "bad.json").read_bytes() == before
    os.symlink(tmp_path / "bad.json", tmp_path / "link.json")  # the input under another name
    assert _check(world, tmp_path / "bad.json", "--fix", "-o", str(tmp_path / "link.json")) == 1
    assert "the same file" in capsys.readouterr().err and (tmp_path / "bad.json").read_bytes() == before
    (tmp_path / "folder.json").mkdir()
    assert _check(world, tmp_path / "bad.json", "--fix", "-o", str(tmp_path / "folder.json")) == 2  # a folder
    capsys.readouterr()
    assert _check(world, tmp_path / "bad.json", "--fix", "-o", str(world.root / "left.png")) == 1
    assert "one of this command's inputs" in capsys.readouterr().err
    assert _check(world, tmp_path / "bad.json", "--fix") == 2
    assert "needs -o" in capsys.readouterr().err
    assert _check(world, tmp_path / "bad.json", "-o", str(tmp_path / "y.json")) == 2
    assert _check(world, tmp_path / "bad.json", "--board", "chessboard:9x6:25mm") == 2
    capsys.readouterr()


def test_cli_threshold_is_an_angle_or_pixels_with_a_unit(world, tmp_path, capsys):
    bad, _ = _believed(world, 0.0, 0.15)
    save_rig(tmp_path / "bad.json", bad)
    assert _check(world, tmp_path / "bad.json", "--threshold", "0.1deg") == 3
    assert _check(world, tmp_path / "bad.json", "--threshold", "0.5deg") == 0
    assert _check(world, tmp_path / "bad.json", "--threshold", "5px") == 0
    assert "threshold 5 px = " in capsys.readouterr().out
    assert _check(world, tmp_path / "bad.json", "--threshold", "1") == 2
    assert "with its unit" in capsys.readouterr().err


# =========================================================================================
# Run mode: --auto-correct
# =========================================================================================
def _auto_run(world, tmp_path, rig: StereoRig, rect, *, n: int = 4, **options) -> tuple[RunMode, list]:
    rig_path = tmp_path / "bad.json"
    save_rig(rig_path, rig)
    input_bytes = rig_path.read_bytes()
    mode = RunMode(rig, tmp_path / "d.txt", ArrayPairSource([(world.left, world.right)], repeat=True), rect=rect,
                   options=RunOptions(health_every=1, max_cycles=n, auto_correct=True, near_m=0.8, far_m=12.0,
                                      **options),
                   monitor=HealthMonitor(rig, rect), rig_path=str(rig_path), sleep=lambda s: None)
    reports = []

    def keep(r):
        reports.append(r.report)
        assert mode.wait_for_health(60.0)

    mode.run(lines_trigger(["\n"] * n), on_cycle=keep)
    mode.input_rig_bytes = input_bytes
    return mode, reports


def test_auto_correct_applies_a_determined_correction_and_says_so(world, tmp_path):
    bad, bad_rect = _believed(world, 0.31, -0.12)
    mode, reports = _auto_run(world, tmp_path, bad, bad_rect)
    assert str(reports[0].status) == "ok" and reports[0].health == "not checked yet"
    # cycle 1's pair was checked (suspect) and corrected before cycle 2
    assert len(mode.corrections_applied) == 1
    for r in reports[1:]:
        assert r.health.startswith("corrected pitch -0.31° roll +0.12° (rig d.corrected-rig.json)"), r.health
        assert str(r.status) == "ok"
    written = tmp_path / "d.corrected-rig.json"
    (record,) = load_rig_corrections(written)
    assert record.source == str(tmp_path / "bad.json") and record.marker == "corrected pitch -0.31° roll +0.12°"
    assert (tmp_path / "bad.json").read_bytes() == mode.input_rig_bytes  # never written over
    assert read_distances(tmp_path / "d.txt").health.startswith("corrected pitch")
    # the distances measured with the corrected rig are those of the true rig (within 1 %)
    true = PairWork(world.rig, world.rect, near_m=0.8, far_m=12.0)(FramePair.of(world.left, world.right, index=0,
                                                                                name="true"))
    for got, want in zip(reports[-1].sectors, true.sectors, strict=True):
        assert got.distance_m == pytest.approx(want.distance_m, rel=0.01, nan_ok=True)


def test_auto_correct_leaves_a_good_rig_alone(world, tmp_path):
    mode, reports = _auto_run(world, tmp_path, world.rig, world.rect, n=3)
    assert mode.corrections_applied == [] and not (tmp_path / "d.corrected-rig.json").exists()
    assert all("corrected" not in r.health for r in reports)


def test_auto_correct_refuses_what_it_cannot_do(world, tmp_path):
    far = plane_scene(world.rig, 10.0)
    left, right = _render(world.rig, far)
    bad, bad_rect = _believed(world, 0.5, 0.0)
    mode = RunMode(bad, tmp_path / "d.txt", ArrayPairSource([(left, right)] * 3), rect=bad_rect,
                   options=RunOptions(health_every=1, auto_correct=True), monitor=HealthMonitor(bad, bad_rect),
                   sleep=lambda s: None)
    reports = []
    mode.run(lines_trigger(["\n"] * 3), on_cycle=lambda r: (reports.append(r.report), mode.wait_for_health(60.0)))
    assert mode.corrections_applied == [] and not (tmp_path / "d.corrected-rig.json").exists()
    assert str(reports[-1].status) == "calibration-suspect" and "not corrected" in reports[-1].health
    assert "one distance" in reports[-1].health
    with pytest.raises(InputError, match="needs the calibration health check"):
        RunMode(bad, tmp_path / "d.txt", ArrayPairSource([]), options=RunOptions(auto_correct=True))
    save_rig(tmp_path / "e.corrected-rig.json", bad)  # the input rig is where the corrected one would go
    with pytest.raises(InputError, match="one of this command's inputs"):
        RunMode(bad, tmp_path / "e.txt", ArrayPairSource([]), options=RunOptions(auto_correct=True),
                monitor=HealthMonitor(bad, bad_rect), rig_path=str(tmp_path / "e.corrected-rig.json"))
    (tmp_path / "g.corrected-rig.json").mkdir()
    with pytest.raises(InputError, match="not a regular file"):
        RunMode(bad, tmp_path / "g.txt", ArrayPairSource([]), options=RunOptions(auto_correct=True),
                monitor=HealthMonitor(bad, bad_rect))
    assert main(["run", "--rig", str(world.root / "rig.json"), "x", "y", "-o", str(tmp_path / "f.txt"),
                 "--auto-correct", "--no-health"]) == 2


def test_a_middlebury_scene_with_its_right_image_turned_is_repaired():
    """Real texture: Middlebury Motorcycle (2014, quarter size) and its calib.txt; the right image
    warped by K·ΔR·K⁻¹ (the camera turned 0.5° about the baseline); the good rig is left alone."""
    scene = load_middlebury_scene(data_dir("middlebury") / "Motorcycle-2014Q")
    rig, rect = import_middlebury(scene.calib_path)
    good = correct_rig(rig, rect, correction_matches(rig, [(scene.left, scene.right)]))
    assert not good.applied and good.refusal is CorrectionRefusal.NOT_NEEDED
    turn = cv2.Rodrigues(np.array([math.radians(0.5), 0.0, 0.0]))[0]
    h, w = scene.left.shape[:2]
    warped = cv2.warpPerspective(scene.right, rig.right.K @ turn @ np.linalg.inv(rig.right.K), (w, h),
                                 flags=cv2.INTER_CUBIC)
    fix = correct_rig(rig, rect, correction_matches(rig, [(scene.left, warped)]))
    assert fix.applied and fix.pitch_deg == pytest.approx(0.5, abs=0.03)  # the data set's own rig is off by ~0.015°
    assert fix.before.median_px > 5 and fix.after.median_px <= good.before.median_px + 0.1
