"""calibrate-stereo in-process, on a rendered synthetic rig."""

import json

import cv2
import numpy as np
import pytest

from epipolar.cli import main
from epipolar.core.camera import ImageSize
from epipolar.io.rig_file import load_rig, load_stereo_calibration
from epipolar.synth.cameras import demo_rig
from epipolar.synth.options import RenderOptions
from epipolar.synth.stereo_sets import render_stereo_set
from epipolar.targets.board import parse_board

BOARD = "chessboard:9x6:20mm"


@pytest.fixture(scope="module")
def stereo_set(tmp_path_factory):
    rig = demo_rig("standard", image_size=ImageSize(640, 480), baseline_m=0.12)
    return render_stereo_set(rig, parse_board(BOARD), tmp_path_factory.mktemp("stereo"), n_pairs=8, seed=5,
                             options=RenderOptions(noise_sigma=1.0))


def _args(stereo_set, out, *extra):
    folder = stereo_set.folder
    return ["calibrate-stereo", "--board", BOARD, "-o", str(out), "--left", str(folder / "left_*.png"),
            "--right", str(folder / "right_*.png"), *extra]


def test_calibrate_stereo_recovers_the_rig(stereo_set, tmp_path, capsys):
    out = tmp_path / "rig.json"
    assert main(_args(stereo_set, out, "--expect-baseline", "12cm")) == 0
    text = capsys.readouterr().out
    assert "rectified |Δy|" in text and "depth uncertainty" in text and "verdict:" in text
    calib = load_stereo_calibration(out)
    # 8 pairs with ~0.1 px corner noise at 640x480: the baseline within 1 mm of 120 mm
    assert calib.rig.baseline_m == pytest.approx(0.12, abs=1e-3)
    assert calib.vertical_error_px.median < 0.2
    assert load_rig(out).right_from_left.t[0] < 0  # right camera to the right: t_x negative
    assert (tmp_path / "rig.left.detections.jsonl").is_file()


def test_calibrate_stereo_json_and_fail_on(stereo_set, tmp_path, capsys):
    out = tmp_path / "rig.json"
    # a baseline 30 % off what was built is a problem, and --fail-on poor turns it into exit 3
    assert main(_args(stereo_set, out, "--json", "--expect-baseline", "17cm", "--fail-on", "poor")) == 3
    summary = json.loads(capsys.readouterr().out)
    assert summary["verdict"] == "poor"
    assert "baseline-mismatch" in [r["code"] for r in summary["reasons"]]
    assert summary["pairs_total"] == 8


def test_side_by_side_input(stereo_set, tmp_path, capsys):
    sbs = tmp_path / "sbs"
    sbs.mkdir()
    for pair in stereo_set.pairs:
        left = cv2.imread(str(stereo_set.folder / pair.left.name), cv2.IMREAD_GRAYSCALE)
        right = cv2.imread(str(stereo_set.folder / pair.right.name), cv2.IMREAD_GRAYSCALE)
        cv2.imwrite(str(sbs / pair.left.name.replace("left", "pair")), np.hstack([left, right]))
    out = tmp_path / "rig.json"
    assert main(["calibrate-stereo", "--board", BOARD, "-o", str(out), "--left", str(sbs), "--split", "sbs",
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["baseline_m"] == pytest.approx(0.12, abs=1e-3)
    assert (tmp_path / "rig.frames").is_dir()  # the split views are kept beside the output


def test_stereo_input_errors(stereo_set, tmp_path, capsys):
    out = tmp_path / "rig.json"
    folder = stereo_set.folder
    assert main(["calibrate-stereo", "--board", BOARD, "-o", str(out), str(folder / "left_*.png"),
                 str(folder / "right_00[0-5].png")]) == 1
    assert "left has 8 images, right 6" in capsys.readouterr().err
    assert main(["calibrate-stereo", "--board", BOARD, "-o", str(out), str(folder)]) == 2
    assert "give LEFT RIGHT (two sources)" in capsys.readouterr().err
    assert main(["calibrate-stereo", "--board", BOARD, "-o", str(out), "--left", str(folder), "--right",
                 str(folder), "--split", "sbs"]) == 2  # the old spelling: the same refusal
    assert "--sbs takes the side-by-side images alone" in capsys.readouterr().err
    assert main(["calibrate-stereo", "--board", BOARD, "-o", str(out), "--left", str(folder)]) == 2
    assert "give the left and the right images" in capsys.readouterr().err


def test_videos_to_standard_output_leave_no_frames_behind(stereo_set, tmp_path, capsys, monkeypatch):
    """`calibrate-stereo -o -` with two videos wrote the frames it took from them into ./rig.frames, the
    working folder; now they live in a temporary folder for as long as the command runs."""
    for side in ("left", "right"):
        writer = cv2.VideoWriter(str(tmp_path / f"{side}.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 5, (640, 480))
        for pair in stereo_set.pairs:
            writer.write(cv2.imread(str(stereo_set.folder / getattr(pair, side).name)))
        writer.release()
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    assert main(["calibrate-stereo", "--board", BOARD, "-o", "-", str(tmp_path / "left.avi"),
                 str(tmp_path / "right.avi"), "--every", "1", "-q"]) == 0
    out = capsys.readouterr()
    assert json.loads(out.out)["format"] == "epipolar.rig/1"
    assert list(work.iterdir()) == []  # no rig.frames, no detection caches


def test_calibrate_stereo_excludes_pairs_and_lists_their_influence(stereo_set, tmp_path, capsys):
    out = tmp_path / "rig.json"
    folder = stereo_set.folder
    right_names = sorted(p.name for p in folder.glob("right_*.png"))
    code = main(["calibrate-stereo", "--board", BOARD, "-o", str(out), str(folder / "left_*.png"),
                 str(folder / "right_*.png"), "--json", "--no-cache", "--exclude", "1", "--exclude", right_names[4]])
    summary = json.loads(capsys.readouterr().out)
    assert code == 0 and summary["pairs_used"] == 6 and summary["pairs_total"] == 8
    pairs = summary["pairs"]
    assert [p["index"] for p in pairs if not p["used"]] == [1, 4]
    assert "excluded with --exclude 1" in pairs[1]["reason"]
    assert all(p["influence_left"] is not None and p["influence_right"] is not None for p in pairs if p["used"])
    assert main(["calibrate-stereo", "--board", BOARD, "-o", str(out), str(folder / "left_*.png"),
                 str(folder / "right_*.png"), "--exclude", "9"]) == 1
    assert "there are 8 pairs, numbered 0 to 7" in capsys.readouterr().err
