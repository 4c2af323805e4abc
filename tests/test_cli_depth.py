"""``epipolar depth``, ``epipolar check``: outputs other tools open, and every error path."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from epipolar.cli import main
from epipolar.core.camera import ImageSize
from epipolar.core.geometry import Pose, rotation_about
from epipolar.io import depth_files as depthio
from epipolar.io.rig_file import save_rig
from epipolar.stereo.hartley import rectify_uncalibrated
from epipolar.stereo.rectification import rectify_calibrated
from epipolar.stereo.rig import StereoRig
from epipolar.synth.cameras import demo_rig
from epipolar.synth.scenes import depth_scene
from epipolar.synth.trace import rectified_depth, render_scene


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    folder = tmp_path_factory.mktemp("depth")
    rig = demo_rig(image_size=ImageSize(320, 240))
    scene = depth_scene(rig, ranges_m=(1, 2, 4, 8))
    left = render_scene(rig.left, scene, color=True)
    right = render_scene(rig.right, scene, camera_from_scene=rig.right_from_left, color=True)
    cv2.imwrite(str(folder / "left.png"), left)
    cv2.imwrite(str(folder / "right.png"), right)
    cv2.imwrite(str(folder / "sbs.png"), np.hstack([left, right]))
    save_rig(folder / "rig.json", rig)
    R = rotation_about(np.array([1.0, 0, 0]), math.radians(0.5))
    save_rig(folder / "moved.json", StereoRig(rig.left, rig.right, Pose(R @ rig.right_from_left.R,
                                                                        rig.right_from_left.t)))
    return folder, rig, scene


def test_depth_writes_every_output(world, tmp_path, capsys):
    folder, rig, scene = world
    out = tmp_path / "out"
    assert main(["depth", "--rig", str(folder / "rig.json"), str(folder / "left.png"), str(folder / "right.png"),
                 "-o", str(out), "--range", "80cm..12m", "--voxel", "1cm"]) == 0
    printed = capsys.readouterr().out
    assert "measured" in printed and "cloud.ply" in printed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frame"].startswith("rectified left camera")
    names = set(summary["files"])
    assert names >= {"disparity.pfm", "measured.png", "depth.npy", "depth.png", "cloud.ply",
                     "disparity_color.png", "depth_color.png", "summary.json"}
    for name in names:
        assert (out / name).is_file()

    disparity = depthio.read_pfm(out / "disparity.pfm")
    depth = np.load(out / "depth.npy")
    assert disparity.shape == depth.shape == (240, 320) and depth.dtype == np.float32
    measured = cv2.imread(str(out / "measured.png"), cv2.IMREAD_UNCHANGED)
    assert set(np.unique(measured)) <= {0, 128, 255}
    assert np.isnan(depth[measured != 255]).all(), "only measured pixels have depth"
    assert np.isfinite(depth[measured == 255]).mean() > 0.99  # (a disparity <= 0 has none)
    mm = depthio.read_depth_png(out / "depth.png")
    np.testing.assert_allclose(mm, depth, atol=6e-4, equal_nan=True)
    points, colors = depthio.read_ply(out / "cloud.ply")
    assert summary["cloud_points"] == len(points) and colors is not None and len(points) > 1000
    assert points[:, 2].min() >= 0.8 and points[:, 2].max() <= 12.0
    for name in ("disparity_color.png", "depth_color.png"):
        image = cv2.imread(str(out / name))
        assert image is not None and image.shape[0] == 240 and image.shape[1] > 320  # with the scale bar

    truth = rectified_depth(rectify_calibrated(rig), scene)
    rel = (depth - truth) / truth
    assert abs(np.nanmedian(rel)) < 0.005


def test_depth_json_side_by_side_and_knobs(world, tmp_path, capsys):
    folder, _rig, _scene = world
    out = tmp_path / "sbs"
    assert main(["depth", "--rig", str(folder / "rig.json"), str(folder / "sbs.png"), "--sbs", "-o", str(out),
                 "--json", "--preset", "fast", "--block", "7", "--speckle", "50/1", "--no-fill", "--grey", "--wls",
                 "--disp12", "2", "--prefilter-cap", "31"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["options"]["disp12_max_diff"] == 2 and summary["options"]["pre_filter_cap"] == 31
    assert summary["options"]["block_size"] == 7 and summary["options"]["speckle_window"] == 50
    assert summary["options"]["wls"] and (out / "confidence.png").is_file()
    assert summary["range_m"] == [0.5, 20.0]


@pytest.mark.parametrize("extra, code, words", [
    (["--range", "1m..10m", "--disparities", "0..64"], 2, "not both"),
    (["--range", "10..20"], 2, "unit"),
    (["--range", "5m..1m"], 2, "near < far"),
    (["--disparities", "a..b"], 2, "MIN..MAX"),
    (["--disparities", "40..20"], 2, "MAX must exceed"),
    (["--speckle", "100"], 2, "WINDOW/RANGE"),
    (["--range", "1cm..10m"], 1, "move the near limit"),
])
def test_depth_errors(world, tmp_path, capsys, extra, code, words):
    folder, _rig, _scene = world
    args = ["depth", "--rig", str(folder / "rig.json"), str(folder / "left.png"), str(folder / "right.png"),
            "-o", str(tmp_path / "x"), *extra]
    assert main(args) == code
    assert words in capsys.readouterr().err


def test_depth_refuses_missing_files_wrong_sizes_and_uncalibrated_rigs(world, tmp_path, capsys, rng):
    folder, rig, _scene = world
    assert main(["depth", "--rig", str(tmp_path / "none.json"), str(folder / "left.png"), str(folder / "right.png"),
                 "-o", str(tmp_path / "x")]) == 1
    assert "no such file" in capsys.readouterr().err
    assert main(["depth", "--rig", str(folder / "rig.json"), str(folder / "left.png"), str(tmp_path / "r.png"),
                 "-o", str(tmp_path / "x")]) == 1
    assert "right image" in capsys.readouterr().err
    cv2.imwrite(str(tmp_path / "small.png"), np.zeros((100, 100), np.uint8))
    assert main(["depth", "--rig", str(folder / "rig.json"), str(folder / "left.png"), str(tmp_path / "small.png"),
                 "-o", str(tmp_path / "x")]) == 1
    assert "100x100" in capsys.readouterr().err
    pts = rng.uniform(0, 300, (40, 2))
    hartley = rectify_uncalibrated(pts, pts + [[10.0, 0.0]] + rng.normal(0, 0.1, pts.shape), ImageSize(320, 240),
                                   left_camera=rig.left, right_camera=rig.right)
    save_rig(tmp_path / "hartley.json", rig, rectification=hartley)
    assert main(["depth", "--rig", str(tmp_path / "hartley.json"), str(folder / "left.png"),
                 str(folder / "right.png"), "-o", str(tmp_path / "x")]) == 1
    assert "no metric Q" in capsys.readouterr().err


def test_check_exit_codes(world, capsys, tmp_path):
    folder, _rig, _scene = world
    pair = [str(folder / "left.png"), str(folder / "right.png")]
    assert main(["check", "--rig", str(folder / "rig.json"), *pair]) == 0
    assert capsys.readouterr().out.count("ok:") == 1
    assert main(["check", "--rig", str(folder / "moved.json"), *pair, "--json"]) == 3
    result = json.loads(capsys.readouterr().out)
    assert result["status"] == "calibration-suspect" and result["worst_px"] > 1.0
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((240, 320), 128, np.uint8))
    assert main(["check", "--rig", str(folder / "rig.json"), str(blank), str(blank)]) == 4
    assert "not enough" in capsys.readouterr().out
    assert main(["check", "--rig", str(folder / "rig.json"), str(folder / "sbs.png"), "--sbs"]) == 0


def test_check_with_patterns_the_shell_expanded(world, capsys):
    """`check --rig rig.json left*.png right*.png` unquoted got click's 'Got unexpected extra arguments'."""
    folder, _rig, _scene = world
    files = [str(folder / "left.png"), str(folder / "right.png"), str(folder / "left.png"), str(folder / "right.png")]
    assert main(["check", "--rig", str(folder / "rig.json"), *files]) == 2
    err = capsys.readouterr().err
    assert "give LEFT RIGHT: two sources, got 4" in err and "quote it" in err and "'left/*.png'" in err
    assert "unexpected extra" not in err
    assert main(["check", "--rig", str(folder / "rig.json")]) == 2
    assert "give LEFT RIGHT (two sources)" in capsys.readouterr().err
