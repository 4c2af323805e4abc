"""Tests of the synthetic stereo world: the demo rig, stereo poses, rendered pairs and their truth."""

from __future__ import annotations

import functools
import json
import math

import cv2
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from conftest import assert_refuses_writes, set_argument_cases
from epipolar import (
    FileFormatError,
    ImageSize,
    InputError,
    LensModel,
    Pose,
    parse_board,
)
from epipolar.cli import main
from epipolar.detection.detect import detect_board
from epipolar.stereo.rig import StereoRig
from epipolar.synth.boards import board_corners_px
from epipolar.synth.calibration_sets import render_calibration_set
from epipolar.synth.cameras import demo_camera, demo_rig
from epipolar.synth.options import STEREO_TRUTH_FORMAT, RenderOptions
from epipolar.synth.stereo_sets import (
    SyntheticStereoSet,
    load_stereo_truth,
    random_stereo_board_poses,
    render_stereo_set,
)

SMALL = ImageSize(640, 480)
TINY = ImageSize(320, 240)
CHESS = parse_board("chessboard:9x6:20mm")
# A little blur and noise, as a real camera gives; cornerSubPix is then unbiased to ~0.05 px.
OPTIONS = RenderOptions(noise_sigma=1.0, blur_sigma_px=0.8)


@functools.cache
def rig(model: str = "standard", size: ImageSize = SMALL, baseline_m: float = 0.12) -> StereoRig:
    return demo_rig(LensModel(model), image_size=size, baseline_m=baseline_m)


@pytest.fixture(scope="module", params=["standard", "fisheye"])
def rendered(request, tmp_path_factory) -> SyntheticStereoSet:
    out = tmp_path_factory.mktemp(f"stereo-{request.param}")
    return render_stereo_set(rig(request.param), CHESS, out, n_pairs=3, seed=0, options=OPTIONS)


def _detect(path, board=CHESS) -> tuple[np.ndarray, np.ndarray]:
    """(ids, corners_px) detected by the project's detector, in id order."""
    det = detect_board(cv2.imread(str(path), cv2.IMREAD_GRAYSCALE), board)
    assert det.found, det.reason
    order = np.argsort(det.ids)
    return det.ids[order], det.corners_px[order]


# --- the demo rig ------------------------------------------------------------------------------
@pytest.mark.parametrize("model", [m.value for m in LensModel])
def test_demo_rig_geometry(model):
    r = rig(model)
    assert r.left.model is r.right.model is LensModel(model)
    assert r.left.image_size == r.right.image_size == SMALL
    assert_allclose(r.baseline_m, 0.12, rtol=1e-12)
    assert_allclose(math.degrees(r.right_from_left.angle), 1.0, rtol=1e-9)
    # About a mixed axis: every component plays a part.
    axis = r.right_from_left.rvec / r.right_from_left.angle
    assert np.all(np.abs(axis) > 0.2)
    # Right camera to the right: t_right_from_left has a negative x (conventions), and the
    # right camera's centre, seen from the left one, lies along +x.
    t = r.right_from_left.t
    assert t[0] < -0.99 * r.baseline_m
    centre_right_in_left = r.right_from_left.inverse().t
    assert centre_right_in_left[0] > 0.99 * r.baseline_m
    assert_allclose(np.linalg.norm(centre_right_in_left), 0.12, rtol=1e-12)


def test_demo_rig_cameras_differ():
    r = rig()
    assert_allclose(r.right.fx / r.left.fx, 1.006, rtol=1e-12)
    assert_allclose(r.right.fy / r.left.fy, 1.0055, rtol=1e-12)
    # (-6, +4) px at 1280 px width is (-3, +2) px at 640.
    assert_allclose([r.right.cx - r.left.cx, r.right.cy - r.left.cy], [-3.0, 2.0], rtol=0, atol=1e-12)
    assert not np.allclose(r.right.dist, r.left.dist)
    left = demo_camera(image_size=SMALL)  # the left camera is the mono demo camera
    assert_allclose(r.left.K, left.K, rtol=0, atol=0)
    assert_allclose(r.left.dist, left.dist, rtol=0, atol=0)
    for model in LensModel:
        other = rig(model.value)
        assert other.right.dist.shape == other.left.dist.shape and not np.allclose(other.right.dist, other.left.dist)


def test_demo_rig_baseline_and_errors():
    assert_allclose(demo_rig(baseline_m=0.4).baseline_m, 0.4, rtol=1e-12)
    with pytest.raises(InputError, match=r"baseline_m: expected a number > 0, got 0"):
        demo_rig(baseline_m=0)
    with pytest.raises(InputError, match="baseline_m: expected a number > 0, got nan"):
        demo_rig(baseline_m=float("nan"))
    with pytest.raises(InputError, match="unknown lens model 'pinhole'"):
        demo_rig("pinhole")
    with pytest.raises(InputError, match="image_size: expected a ImageSize, got tuple"):
        demo_rig(image_size=(640, 480))


# --- poses seen by both cameras ----------------------------------------------------------------------
@pytest.mark.parametrize("model", ["standard", "fisheye"])
def test_stereo_poses_show_the_whole_board_in_both_cameras(model, rng):
    r = rig(model)
    poses = random_stereo_board_poses(r, CHESS, 8, rng=rng)
    assert len(poses) == 8
    for left_from_board in poses:
        for camera, pose in ((r.left, left_from_board), (r.right, r.right_from_left @ left_from_board)):
            ids, _ = board_corners_px(camera, CHESS, pose, margin_px=20.0)
            assert len(ids) == CHESS.n_points
    # Varied: centres spread over the left image, distances over a range.
    centres = np.array([r.left.project(p.t.reshape(1, 3))[0] for p in poses])
    assert np.ptp(centres[:, 0]) > 0.3 * SMALL.width and np.ptp(centres[:, 1]) > 0.3 * SMALL.height
    distances = [np.linalg.norm(p.t) for p in poses]
    assert max(distances) > 1.3 * min(distances)


def test_stereo_poses_partly_visible(rng):
    r = rig()
    for left_from_board in random_stereo_board_poses(r, CHESS, 6, rng=rng, fully_visible=False):
        for camera, pose in ((r.left, left_from_board), (r.right, r.right_from_left @ left_from_board)):
            assert len(board_corners_px(camera, CHESS, pose, margin_px=20.0)[0]) >= math.ceil(0.25 * CHESS.n_points)


def test_stereo_poses_errors(rng):
    # A 1 m baseline with the board at 0.5 m: the left camera sees it, the right one never.
    with pytest.raises(InputError, match="found no pose in which both cameras see the board .*baseline 1 m"):
        random_stereo_board_poses(rig(baseline_m=1.0), CHESS, 1, rng=rng, distance_m=0.5)
    with pytest.raises(InputError, match="n: expected a positive number of poses, got 0"):
        random_stereo_board_poses(rig(), CHESS, 0, rng=rng)
    with pytest.raises(InputError, match="rig: expected a StereoRig, got CameraModel"):
        random_stereo_board_poses(rig().left, CHESS, 1, rng=rng)
    with pytest.raises(InputError, match="margin_px: expected a number >= 0, got -1"):
        random_stereo_board_poses(rig(), CHESS, 1, rng=rng, margin_px=-1)


# --- rendered pairs against their truth ---------------------------------------------------------------
def test_rendered_corners_agree_with_detection(rendered):
    errors = {"left": [], "right": []}
    for pair in rendered.pairs:
        for side, view in (("left", pair.left), ("right", pair.right)):
            ids, corners = _detect(rendered.folder / view.name)
            assert_array_equal(ids, view.ids)
            errors[side].append(np.linalg.norm(corners - view.corners_px, axis=1))
    for side, e in errors.items():
        e = np.concatenate(e)
        # Measured 0.04-0.09 px mean per view (cornerSubPix on 0.8 px blur, 1 grey level noise);
        # a truth off by a pixel convention or a wrong right pose would be 0.5 px or more.
        assert e.mean() <= 0.1, side
        assert e.max() <= 0.4, side


def test_truth_right_corners_are_the_projection_through_right_from_left(rendered):
    r = rendered.rig
    for pair in rendered.pairs:
        right_from_board = r.right_from_left @ pair.left_from_board
        assert_allclose(pair.right.cam_from_board.R, right_from_board.R, rtol=0, atol=1e-15)
        assert_allclose(pair.right.cam_from_board.t, right_from_board.t, rtol=0, atol=1e-15)
        assert len(pair.left.ids) == len(pair.right.ids) == CHESS.n_points
        points_b = CHESS.points_board
        assert_allclose(pair.left.corners_px, r.left.project_from(points_b[pair.left.ids], pair.left_from_board),
                        rtol=0, atol=1e-9)
        assert_allclose(pair.right.corners_px, r.right.project_from(points_b[pair.right.ids], right_from_board),
                        rtol=0, atol=1e-9)
        # The same point seen by both: triangulating a corner from the left pose lands on the board.
        p_left = pair.left_from_board.apply(points_b[:1])
        assert_allclose(r.right.project(r.right_from_left.apply(p_left)), pair.right.corners_px[:1], rtol=0, atol=1e-9)


def test_stereo_calibrate_on_detected_corners_recovers_the_rig(rendered):
    """OpenCV's stereo solve with the true intrinsics fixed gets the true relative pose back."""
    r = rendered.rig
    obj, left, right = [], [], []
    for pair in rendered.pairs:
        ids_l, corners_l = _detect(rendered.folder / pair.left.name)
        ids_r, corners_r = _detect(rendered.folder / pair.right.name)
        assert_array_equal(ids_l, ids_r)
        obj.append(CHESS.points_board[ids_l].reshape(1, -1, 3))
        left.append(corners_l.reshape(1, -1, 2))
        right.append(corners_r.reshape(1, -1, 2))
    size = r.left.image_size.cv
    if r.left.is_fisheye:
        rms, *_, R, T = cv2.fisheye.stereoCalibrate(
            obj, left, right, r.left.K, r.left.dist, r.right.K, r.right.dist, size,
            flags=cv2.fisheye.CALIB_FIX_INTRINSIC)[:7]
    else:
        f32 = [[a.astype(np.float32).reshape(-1, 1, a.shape[2]) for a in arrays] for arrays in (obj, left, right)]
        rms, *_, R, T = cv2.stereoCalibrate(*f32, r.left.K, r.left.dist, r.right.K, r.right.dist, size,
                                            flags=cv2.CALIB_FIX_INTRINSIC)[:7]
    found = Pose(R, T.ravel())
    # 3 pairs, 0.07 px RMS corner error: measured 0.18 mm / 0.013 deg (standard) and
    # 0.01 mm / 0.007 deg (fisheye); bounds at about 5 times that.
    assert rms < 0.15
    assert np.linalg.norm(found.t - r.right_from_left.t) < 1e-3
    assert math.degrees((found @ r.right_from_left.inverse()).angle) < 0.06


def test_stereo_set_files_round_trip(rendered):
    names = sorted(p.name for p in rendered.folder.iterdir())
    assert names == sorted(["truth.json", *(f"{s}_{k:03d}.png" for s in ("left", "right") for k in range(3))])
    assert [p.name for p in rendered.left_paths] == ["left_000.png", "left_001.png", "left_002.png"]
    assert [p.name for p in rendered.right_paths] == ["right_000.png", "right_001.png", "right_002.png"]
    data = json.loads(rendered.truth_path.read_text())
    assert data["format"] == STEREO_TRUTH_FORMAT
    assert set(data) >= {"left_camera", "right_camera", "right_from_left", "board", "options", "seed", "pairs"}
    assert set(data["pairs"][0]) == {"left_from_board", "left", "right"}
    assert set(data["pairs"][0]["right"]) == {"file", "ids", "corners_px"}
    loaded = load_stereo_truth(rendered.folder)
    assert loaded.folder == rendered.folder and loaded.board == CHESS and loaded.options == OPTIONS
    assert loaded.seed == 0
    for a, b in ((loaded.rig.left, rendered.rig.left), (loaded.rig.right, rendered.rig.right)):
        assert a.model is b.model and a.image_size == b.image_size
        assert_allclose(a.K, b.K, rtol=0, atol=0)
        assert_allclose(a.dist, b.dist, rtol=0, atol=0)
    assert_allclose(loaded.rig.right_from_left.R, rendered.rig.right_from_left.R, rtol=0, atol=1e-15)
    assert_allclose(loaded.rig.right_from_left.t, rendered.rig.right_from_left.t, rtol=0, atol=1e-15)
    for a, b in zip(loaded.pairs, rendered.pairs, strict=True):
        assert (a.left.name, a.right.name) == (b.left.name, b.right.name)
        assert_allclose(a.left_from_board.t, b.left_from_board.t, rtol=0, atol=1e-15)
        assert_allclose(a.right.cam_from_board.R, b.right.cam_from_board.R, rtol=0, atol=1e-15)
        for va, vb in ((a.left, b.left), (a.right, b.right)):
            assert_array_equal(va.ids, vb.ids)
            assert_allclose(va.corners_px, vb.corners_px, rtol=0, atol=1e-12)
    image = cv2.imread(str(rendered.right_paths[0]), cv2.IMREAD_UNCHANGED)
    assert image.shape == SMALL.shape and image.dtype == np.uint8


def test_stereo_set_is_deterministic(tmp_path):
    r = rig("standard", TINY, 0.06)
    seen = []
    render_stereo_set(r, CHESS, tmp_path / "a", n_pairs=2, seed=5, options=OPTIONS, progress=seen.append)
    assert [(p.left.name, p.right.name) for p in seen] == [("left_000.png", "right_000.png"),
                                                         ("left_001.png", "right_001.png")]
    render_stereo_set(r, CHESS, tmp_path / "b", n_pairs=2, seed=5, options=OPTIONS)
    other = render_stereo_set(r, CHESS, tmp_path / "c", n_pairs=2, seed=6, options=OPTIONS)
    for name in ("truth.json", "left_000.png", "right_001.png"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    assert (tmp_path / "a" / "left_000.png").read_bytes() != (tmp_path / "c" / "left_000.png").read_bytes()
    # The two views of a pair draw their own texture and noise.
    assert (tmp_path / "a" / "left_000.png").read_bytes() != (tmp_path / "a" / "right_000.png").read_bytes()
    # Given poses are rendered in order.
    again = render_stereo_set(r, CHESS, tmp_path / "d", poses=[other.pairs[1].left_from_board], seed=6,
                              options=OPTIONS)
    assert len(again.pairs) == 1
    assert_array_equal(again.pairs[0].right.corners_px, other.pairs[1].right.corners_px)


def test_render_stereo_set_errors(tmp_path, monkeypatch):
    r = rig("standard", TINY, 0.06)
    pose = random_stereo_board_poses(r, CHESS, 1, rng=np.random.default_rng(1))[0]
    cases = set_argument_cases(pose, "n_pairs", "pairs")
    for kwargs, match in cases:
        with pytest.raises(InputError, match=match):
            render_stereo_set(r, CHESS, tmp_path, **kwargs)
    with pytest.raises(InputError, match="rig: expected a StereoRig, got CameraModel"):
        render_stereo_set(r.left, CHESS, tmp_path, poses=[pose])
    with pytest.raises(InputError, match="board: expected a Board, got str"):
        render_stereo_set(r, CHESS.spec, tmp_path, poses=[pose])
    (tmp_path / "file").write_text("")
    with pytest.raises(InputError, match="cannot create it"):
        render_stereo_set(r, CHESS, tmp_path / "file" / "sub", poses=[pose])

    assert_refuses_writes(monkeypatch, ("left_000.png", "right_000.png", "truth.json"),
                          lambda: render_stereo_set(r, CHESS, tmp_path / "out", poses=[pose]))
    assert not list((tmp_path / "out").glob(".*.tmp"))


def test_load_stereo_truth_errors(tmp_path):
    with pytest.raises(InputError, match="cannot read it"):
        load_stereo_truth(tmp_path / "missing.json")
    r = rig("standard", TINY, 0.06)
    pose = random_stereo_board_poses(r, CHESS, 1, rng=np.random.default_rng(1))[0]
    mono = render_calibration_set(r.left, CHESS, tmp_path / "mono", poses=[pose])
    with pytest.raises(FileFormatError, match="expected format 'epipolar.synth-stereo-truth/1', "
                                              "got 'epipolar.synth-truth/1'"):
        load_stereo_truth(mono.truth_path)
    good = render_stereo_set(r, CHESS, tmp_path / "good", poses=[pose]).to_dict()
    path = tmp_path / "truth.json"
    no_right = json.loads(json.dumps(good))
    del no_right["pairs"][0]["right"]
    bad_pose = json.loads(json.dumps(good))
    bad_pose["right_from_left"]["R"] = [[2, 0, 0], [0, 1, 0], [0, 0, 1]]
    bad_camera = json.loads(json.dumps(good))
    bad_camera["right_camera"]["K"] = [[1, 0], [0, 1]]
    cases = [
        ("{not json", "not valid JSON"),
        (json.dumps({"format": STEREO_TRUTH_FORMAT}), "missing field 'left_camera'"),
        (json.dumps(no_right), "missing field 'right'"),
        (json.dumps(bad_pose), "Pose.R: not a rotation matrix"),
        (json.dumps(bad_camera), "CameraModel.K: expected a 3x3 matrix"),
    ]
    for text, match in cases:
        path.write_text(text)
        with pytest.raises(FileFormatError, match=match):
            load_stereo_truth(path)


# --- command line ----------------------------------------------------------------------------
def test_cli_render_stereo(tmp_path, capsys):
    assert main(["render", "--board", "chessboard:9x6:20mm", "-o", str(tmp_path), "--stereo", "--views", "2",
                 "--size", "320x240", "--baseline", "6cm", "--seed", "2"]) == 0
    out = capsys.readouterr().out
    assert "2 stereo pairs" in out and "baseline 60 mm" in out and "1.00°" in out
    assert "left_000.png right_000.png ... left_001.png right_001.png" in out and "truth.json" in out
    truth = load_stereo_truth(tmp_path)
    assert len(truth.pairs) == 2 and truth.seed == 2 and truth.options.noise_sigma == 1.0
    assert_allclose(truth.rig.baseline_m, 0.06, rtol=1e-12)
    assert truth.rig.left.image_size == TINY
    assert all(p.is_file() for p in truth.left_paths + truth.right_paths)


def test_cli_render_stereo_default_baseline_and_fisheye(tmp_path):
    assert main(["render", "--board", "chessboard:9x6:20mm", "-o", str(tmp_path), "--stereo", "--views", "1",
                 "--size", "320x240", "--model", "fisheye", "--supersample", "2"]) == 0
    truth = load_stereo_truth(tmp_path)
    assert truth.rig.left.model is LensModel.FISHEYE
    assert_allclose(truth.rig.baseline_m, 0.12, rtol=1e-12)


@pytest.mark.parametrize(("args", "message"), [
    (["--baseline", "6cm"], "--baseline needs --stereo"),
    (["--stereo", "--baseline", "6"], "has no unit"),
    (["--stereo", "--baseline", "-6cm"], "Invalid value for '--baseline'"),
])
def test_cli_render_stereo_usage_errors(tmp_path, args, message, capsys):
    assert main(["render", "--board", "chessboard:9x6:20mm", "-o", str(tmp_path), "--size", "320x240", *args]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "truth.json").exists()


def test_cli_render_help_shows_stereo(capsys):
    assert main(["render", "--help"]) == 0
    out = capsys.readouterr().out
    assert "--stereo --baseline 12cm" in out and "--baseline LENGTH" in out
