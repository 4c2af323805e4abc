"""Camera arrays: the joint solve against synthetic truth, the view graph, the array file, rigs and Kalibr
camchains drawn from it, the CLI, every error path, and the OpenCV sample as an array of two."""

from __future__ import annotations

import json
import math
import os
import re

import numpy as np
import pytest
import yaml
from numpy.testing import assert_allclose

import epipolar
from conftest import data_dir, rotation_between_deg
from epipolar.calibration.array import calibrate_array
from epipolar.calibration.array_types import ArrayOptions, ArraySolver, check_camera_name, pose_name
from epipolar.calibration.types import CalibrationOptions
from epipolar.cli import main
from epipolar.core.camera import ImageSize, LensModel
from epipolar.core.errors import CalibrationError, FileFormatError, InputError
from epipolar.core.geometry import Pose
from epipolar.detection.types import Detection, DetectionStatus
from epipolar.io.array_file import array_to_dict, load_array, save_array
from epipolar.io.kalibr import export_kalibr_array
from epipolar.io.rig_file import open_rig
from epipolar.sources.arrays import match_array_files
from epipolar.synth.array_sets import (
    array_detections,
    bar_array,
    load_array_truth,
    render_array_set,
    ring_array,
)
from epipolar.targets.board import parse_board

BOARD = parse_board("chessboard:7x5:30mm")
NOISE_PX = 0.1
FAST = CalibrationOptions(holdout_folds=3)


@pytest.fixture(scope="module")
def bar():
    """Three cameras on a bar, 12 frames, true corners with 0.1 px noise, and their joint calibration."""
    world = render_array_set(bar_array(image_size=ImageSize(640, 480)), BOARD, None, n_frames=12, seed=5)
    dets = array_detections(world, noise_px=NOISE_PX, rng=np.random.default_rng(5))
    calib = calibrate_array(dets, BOARD, options=ArrayOptions(mono=FAST, jackknife_groups=3))
    return world, dets, calib


def test_joint_solve_recovers_the_true_poses(bar):
    world, _, calib = bar
    assert calib.names == ["c1", "c2", "c3"] and calib.reference == "c1"
    # 0.1 px corner noise gives a joint RMS of sqrt(2) * 0.1 = 0.14 px (both axes together)
    assert 0.12 < calib.rms_px < 0.16
    for c in calib.cameras[1:]:
        truth = world.cam_from_ref(c.name)
        err_t = float(np.linalg.norm(c.cam_from_ref.t - truth.t))
        err_r = rotation_between_deg(c.cam_from_ref, truth)
        # the reported std is honest: errors within 4 of its sqrt(trace) (a 4-sigma band for a 3-D error)
        assert err_t < 4 * c.translation_std_m and err_r < 4 * c.rotation_std_deg
        # and the std is of the size 0.1 px noise allows on 14 views at 640x480 (about 1 mm and 0.1-0.3°, the
        # intrinsics' uncertainty carried into the poses; the 4-group jackknife may raise it)
        assert c.translation_std_m < 3e-3 and c.rotation_std_deg < 0.6
        assert c.n_shared_views >= 8
    assert_allclose(calib.camera("c1").cam_from_ref.t, 0.0, atol=0)
    assert calib.std_method == "max(formal, jackknife)"


def test_joint_solve_fits_each_camera_as_well_as_alone(bar):
    _, _, calib = bar
    for c in calib.cameras:
        assert c.rms_px < 1.15 * c.mono_rms_px  # consistent data: the joint fit costs each camera nothing
        assert c.calibration.K_std[0, 0] > 0 and c.calibration.n_used == c.n_views


def test_pairs_have_their_errors(bar):
    world, _, calib = bar
    assert {(p.a, p.b) for p in calib.pairs} == {("c1", "c2"), ("c1", "c3"), ("c2", "c3")}
    for p in calib.pairs:
        truth = world.cam_from_ref(p.b) @ world.cam_from_ref(p.a).inverse()
        assert abs(p.baseline_m - np.linalg.norm(truth.t)) < 4 * p.baseline_std_m
        assert p.epipolar_error_px.mean < 0.2  # 0.1 px noise: epipolar distances of about 0.1 px
        assert 0.3 < p.pose_spread_ratio < 3  # ideal corners: the per-view poses scatter as their noise says
        assert p.name == pose_name(p.b, p.a)
    assert calib.verdict.value in ("good", "usable")
    assert any(r.code == "limits" for r in calib.reasons)
    # each pair's rotation σ from both poses' joint covariance (issue 22: a 1e-7 step through cv2.Rodrigues
    # gave 0.0 for every pair): for a pair with the reference it is that camera's own pose σ
    from epipolar.calibration.array import relative_pose_jacobian

    cams = {c.name: c for c in calib.cameras}
    for p in calib.pairs:
        a, b = cams[p.a], cams[p.b]
        C = np.zeros((12, 12))
        C[:6, :6], C[6:, 6:] = a.pose_covariance, b.pose_covariance
        J = relative_pose_jacobian(a.cam_from_ref, b.cam_from_ref)
        implied = math.degrees(math.sqrt(np.trace((J @ C @ J.T)[:3, :3])))
        assert 0.5 * implied <= p.rotation_std_deg <= 2 * implied, (p.name, p.rotation_std_deg, implied)
        assert p.pose_covariance is not None and p.n_shared_views == sum(
            1 for f in calib.frames if p.a in f.used_by and p.b in f.used_by)
    # the verdict counts the views a pose rests on directly: those shared with the reference
    limits = next(r.message for r in calib.reasons if r.code == "limits")
    weakest = re.search(r"least certain pose is (c\d)_from_c1", limits).group(1)
    assert f"from {calib.pair('c1', weakest).n_shared_views} view(s) shared with c1" in limits
    # every camera is graded with the joint solve's projection covariance, tighter than alone
    for c in calib.cameras:
        assert c.camera.covariance is not None and c.calibration.uncertainty is not None
        assert c.calibration.uncertainty.centre_px < c.mono.uncertainty.centre_px
    # ideal corners: a view fits its frame's shared pose about as well as a pose of its own (6 more unknowns of ~70)
    assert 0.95 < calib.view_fit_ratio < 1.15 and "views-disagree" not in {r.code for r in calib.reasons}


def test_array_file_round_trip(tmp_path, bar):
    _, _, calib = bar
    path = save_array(tmp_path / "array.json", calib)
    data = json.loads(path.read_text())
    assert data["format"] == "epipolar.array/1" and set(data["poses"]) == {"c2_from_c1", "c3_from_c1"}
    assert data["cameras"]["c2"]["format"] == "epipolar.camera/1" and "K_std" in data["cameras"]["c2"]
    back = load_array(path)
    assert back.names == calib.names and back.verdict is calib.verdict
    for a, b in zip(calib.cameras, back.cameras):
        assert_allclose(b.cam_from_ref.R, a.cam_from_ref.R, rtol=0, atol=0)  # JSON floats read back bit for bit
        assert_allclose(b.pose_covariance, a.pose_covariance, rtol=0, atol=0)
        assert_allclose(b.camera.K, a.camera.K, rtol=0, atol=0)
        assert b.rms_px == a.rms_px and b.mono_rms_px == a.mono_rms_px
    assert back.view_fit_ratio == calib.view_fit_ratio
    assert [p.name for p in back.pairs] == [p.name for p in calib.pairs]
    assert back.pairs[0].epipolar_error_px.mean == calib.pairs[0].epipolar_error_px.mean


@pytest.mark.parametrize(("edit", "match"), [
    (lambda d: d.update(format="epipolar.rig/1"), r"this is a stereo rig file .* not a camera array file"),
    (lambda d: d["poses"].pop("c3_from_c1"), r"missing field 'poses.c3_from_c1'"),
    (lambda d: d.update(reference="c9"), r"field 'reference': 'c9' is not one of the cameras"),
    (lambda d: d["cameras"].update({"bad name": d["cameras"]["c1"]}), r"field 'cameras': camera name"),
    (lambda d: d["pairs"][0].update(cameras=["c1", "c1"]), r"expected two different camera names"),
    (lambda d: d["poses"]["c2_from_c1"].update(covariance=[[0]]), r"field 'poses.c2_from_c1.covariance'"),
    (lambda d: d.update(verdict="great"), r"unknown verdict 'great'"),
    (lambda d: d["cameras"]["c2"].pop("K"), r"camera 'c2'.*missing field 'K'"),
])
def test_array_file_errors(tmp_path, bar, edit, match):
    data = array_to_dict(bar[2])
    edit(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(FileFormatError, match=match):
        load_array(path)


def test_array_file_hostile(tmp_path):
    for text, match in (("", "the file is empty"), ("[1, 2]", "expected a JSON object"),
                        ("{" * 100000, "nested too deeply|not valid JSON")):
        path = tmp_path / "h.json"
        path.write_text(text)
        with pytest.raises(FileFormatError, match=match):
            load_array(path)
    with pytest.raises(InputError, match="no such file"):
        load_array(tmp_path / "missing.json")
    with pytest.raises(InputError, match="expected an ArrayCalibration"):
        save_array(tmp_path / "x.json", object())
    assert not (tmp_path / "x.json").exists()


def test_the_joint_solve_holds_what_the_mono_options_hold(bar):
    from dataclasses import replace

    from epipolar.calibration.array import free_intrinsics

    _, dets, _ = bar
    held = calibrate_array(dets, BOARD, options=ArrayOptions(mono=replace(FAST, fix_k3=True), jackknife_groups=0))
    for cam in held.cameras:
        assert cam.camera.dist[4] == 0.0
    assert list(free_intrinsics(LensModel.STANDARD, CalibrationOptions(fix_k3=True))) == [True] * 8 + [False]
    fish = CalibrationOptions(model=LensModel.FISHEYE, fisheye_terms=2, fix_principal_point=True)
    assert list(free_intrinsics(LensModel.FISHEYE, fish)) == [True, True, False, False, True, True, False, False]
    # a pinhole camera in an array whose mono options are a fisheye's keeps its own terms free
    assert free_intrinsics(LensModel.STANDARD, fish).sum() == 7


def test_rig_from_two_cameras(bar):
    world, _, calib = bar
    rig = calib.rig("c1", "c3")
    assert_allclose(rig.right_from_left.t, calib.pose("c3", "c1").t, rtol=0, atol=1e-15)
    truth = world.cam_from_ref("c3")
    assert abs(rig.baseline_m - np.linalg.norm(truth.t)) < 1e-3
    with pytest.raises(InputError, match="left and right are both 'c1'"):
        calib.rig("c1", "c1")
    with pytest.raises(InputError, match=r"camera 'c7': the array has c1, c2, c3"):
        calib.rig("c1", "c7")


def test_open_array_gives_each_camera_and_the_rig_of_any_two(tmp_path, bar):
    path = save_array(tmp_path / "array.json", bar[2])
    array = epipolar.open_array(path)
    assert array.names == ["c1", "c2", "c3"] and array.source == str(path)
    pair = array.rig("c1", "c2")
    assert pair is array.rig("c1", "c2") and pair.stored_rectification is not None
    assert_allclose(pair.rig.left.K, array.camera("c1").camera.K, rtol=0, atol=0)
    assert array.camera("c2").calibration is not None
    assert array_to_dict(array)["reference"] == "c1"  # the writers take the setup too
    with pytest.raises(InputError, match="camera 'c9': the array has c1, c2, c3"):
        array.camera("c9")


def test_kalibr_camchain_of_an_array(tmp_path, bar):
    _, _, calib = bar
    path = export_kalibr_array(tmp_path / "camchain.yaml", calib, drop_k3=True)
    text = path.read_text()
    assert "cam0 = c1, cam1 = c2, cam2 = c3" in text.splitlines()[0]
    data = yaml.safe_load(text)
    assert list(data) == ["cam0", "cam1", "cam2"] and "T_cn_cnm1" not in data["cam0"]
    T2 = np.array(data["cam2"]["T_cn_cnm1"])
    assert_allclose(T2[:3, 3], calib.pose("c3", "c2").t, rtol=0, atol=1e-15)  # cam2_from_cam1, metres
    assert data["cam1"]["cam_overlaps"] == [0, 2] and data["cam2"]["rostopic"] == "/c3/image_raw"
    with pytest.raises(InputError, match=r"camera c1 has k3 = .*Pass --drop-k3"):
        export_kalibr_array(tmp_path / "k.yaml", calib)
    assert not (tmp_path / "k.yaml").exists()


def test_opencv_multiview_solver_runs(bar):
    world, dets, _ = bar
    cv = calibrate_array(dets, BOARD, options=ArrayOptions(mono=FAST, solver=ArraySolver.OPENCV))
    assert cv.solver == "opencv" and cv.std_method == "formal"
    # OpenCV's solve lands near the truth, but less close than ours (bench/array.py measures by how much):
    # a bound of 2 cm, not the 4-sigma band of the least-squares solve
    for c in cv.cameras[1:]:
        assert np.linalg.norm(c.cam_from_ref.t - world.cam_from_ref(c.name).t) < 0.02
    assert cv.rms_px < 0.3


def test_unconnected_cameras_are_named_with_the_views_that_would_connect_them():
    world = render_array_set(ring_array(image_size=ImageSize(640, 480)), BOARD, None, n_frames=28, seed=2)
    dets = array_detections(world, noise_px=NOISE_PX, rng=np.random.default_rng(2))
    # cut the ring between {c1, c2} and {c3, c4}: drop c3's view wherever c2 saw it too, and c4's where c1 did
    for j, f in enumerate(world.frames):
        seen = f.seen_by()
        for mine, other in (("c3", "c2"), ("c4", "c1")):
            if mine in seen and other in seen:
                d = dets[mine][j]
                dets[mine][j] = Detection(name=d.name, status=DetectionStatus.NO_BOARD, reason="cut", image_size=d.image_size)
    with pytest.raises(CalibrationError, match=r"cameras not connected to the reference camera c1: c3, c4; .*"
                                               r"\{c1, c2\}; \{c3, c4\}\. To connect them, add views in which the "
                                               r"board is seen at once by one of c1, c2 and one of c3, c4"):
        calibrate_array(dets, BOARD, options=ArrayOptions(mono=FAST, jackknife_groups=0))


def test_input_errors(bar):
    _, dets, _ = bar
    with pytest.raises(InputError, match="an array needs two or more cameras, got 1: c1"):
        calibrate_array({"c1": dets["c1"]}, BOARD)
    with pytest.raises(InputError, match=r"the counts differ: c1 12, c2 11"):
        calibrate_array({"c1": dets["c1"], "c2": dets["c2"][:-1]}, BOARD)
    with pytest.raises(InputError, match=r"reference: 'c9' is not one of the cameras \(c1, c2\)"):
        calibrate_array({"c1": dets["c1"], "c2": dets["c2"]}, BOARD, options=ArrayOptions(reference="c9"))
    with pytest.raises(InputError, match=r"models: c5 is not one of the cameras"):
        calibrate_array({"c1": dets["c1"], "c2": dets["c2"]}, BOARD, options=ArrayOptions(models={"c5": "fisheye"}))
    blank = [Detection(name=d.name, status=DetectionStatus.NO_BOARD, reason="nothing", image_size=d.image_size)
             for d in dets["c2"]]
    with pytest.raises(CalibrationError, match=r"camera c2: need at least 3 views with a detected board, got 0"):
        calibrate_array({"c1": dets["c1"], "c2": blank}, BOARD)
    for bad in ("", "1abc", "a b", "c1_from_c2", "x" * 40, 3):
        with pytest.raises(InputError, match="expected a name such as c1 or left"):
            check_camera_name(bad)
    with pytest.raises(InputError, match="solver: expected one of least-squares, opencv"):
        ArrayOptions(solver="magic")
    with pytest.raises(InputError, match="min_shared_views"):
        ArrayOptions(min_shared_views=0)


def test_matching_files_across_cameras(tmp_path):
    for cam, numbers in (("a", (1, 2, 3)), ("b", (1, 2, 3)), ("c", (1, 3))):
        (tmp_path / cam).mkdir()
        for n in numbers:
            (tmp_path / cam / f"img{n:02d}.png").write_bytes(b"x")
    frames = match_array_files({"a": str(tmp_path / "a/*.png"), "b": str(tmp_path / "b/*.png")})
    assert [f["a"].name for f in frames] == ["img01.png", "img02.png", "img03.png"]
    assert all(f["a"].name == f["b"].name for f in frames)
    with pytest.raises(InputError, match=r"camera c has no image for number 02"):
        match_array_files({"a": str(tmp_path / "a/*.png"), "c": str(tmp_path / "c/*.png")})
    with pytest.raises(InputError, match=r"camera b: .*nothing\*\.png: the pattern matches no files"):
        match_array_files({"a": str(tmp_path / "a/*.png"), "b": str(tmp_path / "b/nothing*.png")})
    with pytest.raises(InputError, match=r"is given to both camera a and camera b"):
        match_array_files({"a": str(tmp_path / "a/*.png"), "b": str(tmp_path / "a/img01.png")})
    (tmp_path / "d").mkdir()
    for name in ("x.png", "y.png"):
        (tmp_path / "d" / name).write_bytes(b"x")
    with pytest.raises(InputError, match=r"the counts differ \(a 3, d 2\)"):
        match_array_files({"a": str(tmp_path / "a/*.png"), "d": str(tmp_path / "d/*.png")})


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """A rendered 3-camera bar at 320x240 (the CLI's whole path: detection, joint solve, file, report)."""
    folder = tmp_path_factory.mktemp("bar")
    world = render_array_set(bar_array(image_size=ImageSize(320, 240)), BOARD, folder, n_frames=7, seed=2)
    return world


def test_cli_calibrate_array_extract_export(tmp_path, rendered, capsys):
    folder = rendered.folder
    out = tmp_path / "array.json"
    args = ["calibrate-array", "--board", BOARD.spec, "-o", str(out), "--workers", "1", "--json", "--folds", "2",
            "--jackknife", "0",
            "--camera", f"c1={folder}/c1/*.png", "--camera", f"c2={folder}/c2/*.png", "--camera", f"c3={folder}/c3/*.png"]
    assert main(args) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["reference"] == "c1" and [c["name"] for c in summary["cameras"]] == ["c1", "c2", "c3"]
    array = load_array(out)
    assert load_array_truth(folder).names == array.names
    for c in array.cameras[1:]:
        truth = rendered.cam_from_ref(c.name)
        # rendered and detected corners (about 0.05 px at 320x240) on 7 frames: within 5 mm and 4 reported stds
        assert np.linalg.norm(c.cam_from_ref.t - truth.t) < max(4 * c.translation_std_m, 1e-4) + 5e-3
    rig_path = tmp_path / "rig.json"
    capsys.readouterr()
    assert main(["extract-rig", str(out), "--left", "c1", "--right", "c2", "-o", str(rig_path)]) == 0
    printed = capsys.readouterr().out
    setup = open_rig(rig_path)
    rig, rect, record = setup.rig, setup.stored_rectification, setup.calibration
    pair = array.pair("c1", "c2")
    assert rect is not None and record is None and abs(rig.baseline_m - pair.baseline_m) < 1e-12
    # it writes the σ it prints (issue 22: it printed them and saved none)
    std = setup.pose_uncertainty
    assert std is not None and std.rotation_std_deg == pair.rotation_std_deg > 0
    assert std.baseline_std_m == pair.baseline_std_m
    assert f"± {1000 * std.baseline_std_m:.2f} mm, rotation ± {std.rotation_std_deg:.4f}°" in printed
    assert_allclose(std.covariance, pair.pose_covariance, rtol=0, atol=0)
    # the other way round the covariance is that of the inverse pose: the same rotation size
    back_path = tmp_path / "rig_back.json"
    assert main(["extract-rig", str(out), "--left", "c2", "--right", "c1", "-o", str(back_path)]) == 0
    back_std = open_rig(back_path).pose_uncertainty
    assert math.degrees(math.sqrt(np.trace(back_std.covariance[:3, :3]))) == pytest.approx(std.rotation_std_deg,
                                                                                            rel=1e-9)
    hostile = json.loads(rig_path.read_text())
    hostile["pose_uncertainty"]["rotation_std_deg"] = -1
    rig_path.write_text(json.dumps(hostile))
    with pytest.raises(FileFormatError, match="'pose_uncertainty.rotation_std_deg': expected a standard deviation"):
        open_rig(rig_path)
    cam = tmp_path / "camchain.yaml"
    assert main(["export-rig", str(out), "--format", "kalibr", "--drop-k3", "-o", str(cam)]) == 0
    assert list(yaml.safe_load(cam.read_text())) == ["cam0", "cam1", "cam2"]
    assert main(["export-rig", str(out), "--format", "opencv", "-o", str(tmp_path / "x.yaml")]) == 2
    bad = tmp_path / "bad.json"
    bad.write_text(out.read_text().replace('"reference": "c1"', '"reference": "c7"'))
    assert main(["report", str(bad), "-o", str(tmp_path / "r.html")]) == 1  # the report reads it as an array file
    assert "field 'reference': 'c7' is not one of the cameras" in capsys.readouterr().err
    assert not (tmp_path / "r.html").exists()


def test_array_report(bar):
    from epipolar.report.array import array_report

    text = array_report(bar[2], title="Camera array report: test", camera_sections=False)
    assert text.startswith("<!DOCTYPE html>") and "Camera array report: test" in text
    for part in ("c3_from_c1", "Pairs of cameras", "The array in 3-D", "Coverage per camera", "c1–c2"):
        assert part in text
    with pytest.raises(InputError, match="expected an ArrayCalibration"):
        array_report(object())


def test_cli_errors(tmp_path, rendered, capsys):
    folder = rendered.folder
    base = ["calibrate-array", "--board", BOARD.spec, "-o", str(tmp_path / "a.json"), "--workers", "1"]
    cases = [
        (["--camera", f"c1={folder}/c1/*.png", "--camera", f"c1={folder}/c2/*.png"], 2, "the camera name 'c1' is used twice"),
        (["--camera", f"c1={folder}/c1/*.png", "--camera", f"c2={folder}/none*.png"], 1,
         "camera c2: .*the pattern matches no files"),
        (["--camera", f"c1={folder}/c1/*.png"], 2, "give two or more cameras"),
        (["--camera", f"c1={folder}/c1/*.png", "--camera", "c2"], 2, "expected NAME=VALUE"),
        (["--camera", f"c1={folder}/c1/*.png", "--camera", f"c2={folder}/c2/frame_00[0-5].png"], 1,
         "camera c2 has no image for number 006"),
    ]
    for extra, code, match in cases:
        assert main(base + extra) == code
        err = capsys.readouterr().err
        assert re.search(match, err), err
        assert not (tmp_path / "a.json").exists()  # nothing written half
    victim = folder / "c1" / "frame_000.png"
    before = victim.read_bytes()
    assert main(["calibrate-array", "--board", BOARD.spec, "-o", str(victim), "--camera", f"c1={folder}/c1/*.png",
                 "--camera", f"c2={folder}/c2/*.png"]) == 1
    assert "is one of this command's inputs" in capsys.readouterr().err and victim.read_bytes() == before
    link = tmp_path / "link.json"
    os.symlink(tmp_path / "elsewhere.json", link)
    assert main(["calibrate-array", "--board", BOARD.spec, "-o", str(link), "--camera", f"c1={folder}/c1/*.png",
                 "--camera", f"c2={folder}/c2/*.png"]) == 0
    capsys.readouterr()
    # a link is written through: the link stays, its target gets the array file
    assert link.is_symlink() and (tmp_path / "elsewhere.json").is_file()


def test_opencv_sample_as_an_array_of_two():
    from epipolar.calibration.stereo import calibrate_stereo
    from epipolar.detection.detect import detect_images

    folder = data_dir("opencv_stereo_sample")
    board = parse_board("chessboard:9x6:25mm")  # the square size is not known: lengths are in 25 mm squares
    frames = match_array_files({"left": str(folder / "left*.jpg"), "right": str(folder / "right*.jpg")})
    assert len(frames) == 13
    dets = {n: detect_images([str(f[n]) for f in frames], board, workers=1) for n in ("left", "right")}
    array = calibrate_array(dets, board, options=ArrayOptions(jackknife_groups=0))
    stereo = calibrate_stereo(dets["left"], dets["right"], board)
    assert array.pair("left", "right").name == "right_from_left"
    assert abs(array.pair("left", "right").baseline_m - stereo.rig.baseline_m) < 0.5e-3  # the 0.5 mm
    assert array.rms_px < 0.25


def test_cli_render_an_array(tmp_path, capsys):
    out = tmp_path / "ring"
    assert main(["render", "--board", BOARD.spec, "-o", str(out), "--array", "ring", "--views", "2", "--size",
                 "160x120", "--supersample", "1", "--noise", "0"]) == 0
    world = load_array_truth(out)
    assert world.names == ["c1", "c2", "c3", "c4"] and len(world.frames) == 2
    assert all((out / f.files[n]).is_file() for f in world.frames for n in world.names)
    truth = json.loads((out / "truth.json").read_text())
    assert set(truth["poses"]) == {"c2_from_c1", "c3_from_c1", "c4_from_c1"}
    # opposite cameras of the ring (c1, c3) never see the board's printed side together
    assert not any({"c1", "c3"} <= set(f.seen_by()) or {"c2", "c4"} <= set(f.seen_by()) for f in world.frames)
    assert main(["render", "--board", BOARD.spec, "-o", str(tmp_path / "x"), "--array", "bar", "--stereo"]) == 2
    capsys.readouterr()


def test_a_board_that_moved_between_exposures_is_said(bar):
    world, dets, _ = bar
    rng = np.random.default_rng(9)
    moved = dict(dets)
    c2 = world.camera("c2")
    out = []
    for f, d in zip(world.frames, dets["c2"]):
        if not d.found:
            out.append(d)
            continue
        # camera c2 exposes a little later: the board has moved by about 3 mm and 0.3° by then
        shift = Pose.from_rvec_tvec(rng.normal(0, np.radians(0.3), 3), rng.normal(0, 3e-3, 3))
        px = c2.camera.project_from(BOARD.points_board[d.ids], c2.cam_from_world @ f.world_from_board @ shift)
        out.append(Detection(name=d.name, status=DetectionStatus.FOUND, image_size=d.image_size,
                             corners_px=px + rng.normal(0, NOISE_PX, px.shape), ids=d.ids))
    moved["c2"] = out
    calib = calibrate_array(moved, BOARD, options=ArrayOptions(mono=FAST, jackknife_groups=0))
    codes = {r.code for r in calib.reasons}
    assert calib.view_fit_ratio > 1.3 and "views-disagree" in codes and "pair-pose-disagrees" in codes
    assert calib.verdict.value == "poor"


def test_cli_calibrate_array_from_a_capture_session(tmp_path, rendered, capsys):
    import cv2

    from epipolar.calibration.session import Session

    session = Session.create(tmp_path / "session", BOARD, ["c1", "c2", "c3"])
    for j in range(len(rendered.frames)):
        images = {n: cv2.imread(str(rendered.image_paths(n)[j]), cv2.IMREAD_GRAYSCALE) for n in rendered.names}
        session.add(images, frame=j, time_s=float(j), reason="test", features=())
    out = tmp_path / "array.json"
    assert main(["calibrate-array", str(tmp_path / "session"), "--board", BOARD.spec, "-o", str(out), "--workers",
                 "1", "--folds", "2", "--jackknife", "0", "--json"]) == 0
    assert load_array(out).names == ["c1", "c2", "c3"]
    assert main(["calibrate-array", str(tmp_path / "session"), "--board", BOARD.spec, "-o", str(out),
                 "--camera", "c1=x.png"]) == 2
    assert "not both" in capsys.readouterr().err


def test_verdict_names_a_camera_with_few_shared_views_and_a_bad_fit(bar):
    from epipolar.calibration.array_types import ArrayThresholds
    from epipolar.calibration.array_verdict import judge_array

    _, _, calib = bar
    strict = ArrayOptions(thresholds=ArrayThresholds(recommended_shared_views=50, rms_usable_px=0.1))
    reasons = judge_array(calib.cameras, calib.pairs, "c1", calib.rms_px, {}, strict, fit_ratio=2.5)
    few = [r.message for r in reasons if r.code == "few-shared-views"]
    assert len(few) == 2 and "camera c2 shares only" in few[0] and "c2_from_c1 ±" in few[0]  # not the reference
    text = {r.code: r.message for r in reasons}
    assert "fits badly: RMS 0.1" in text["camera-fits-badly"] and "views-disagree" in text
    assert reasons[0].severity.value == "problem"  # worst first
