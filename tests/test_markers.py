"""Fiducial markers rendered at known poses: detection, mono (IPPE) and stereo pose, the CLI."""

from __future__ import annotations

import csv
import json

import cv2
import numpy as np
import pytest
from numpy.testing import assert_allclose

from epipolar.cli import main
from epipolar.core.camera import ImageSize
from epipolar.core.errors import InputError
from epipolar.core.geometry import Pose, rotation_about
from epipolar.detection.markers import (
    MarkerDetection,
    detect_markers,
    marker_corners_m,
    parse_dictionary,
)
from epipolar.io.camera_file import save_camera
from epipolar.io.rig_file import save_rig
from epipolar.synth.cameras import demo_rig
from epipolar.synth.markers import render_marker
from epipolar.synth.options import RenderOptions
from epipolar.tracking.markers import estimate_marker_pose, triangulate_marker

SIZE_M = 0.10
DICT = "DICT_4X4_50"


@pytest.fixture(scope="module")
def rig():
    return demo_rig(image_size=ImageSize(640, 480), baseline_m=0.40)


@pytest.fixture(scope="module")
def pose_1m():
    return Pose(rotation_about([0.3, 1.0, 0.2], np.radians(25)), np.array([0.18, -0.04, 1.0]))


@pytest.fixture(scope="module")
def views(rig, pose_1m):
    options = RenderOptions(noise_sigma=2.0)
    left = render_marker(rig.left, DICT, 7, SIZE_M, pose_1m, options=options, rng=np.random.default_rng(1))
    right = render_marker(rig.right, DICT, 7, SIZE_M, rig.right_from_left @ pose_1m, options=options,
                          rng=np.random.default_rng(2))
    return left, right


def test_render_and_detect_corner_order(rig, pose_1m, views):
    found = detect_markers(views[0], DICT)
    assert [d.id for d in found] == [7]
    truth = rig.left.project_from(marker_corners_m(SIZE_M), pose_1m)
    # Rendered exactly with 2 grey levels of noise: corners within half a pixel, in the same order.
    assert_allclose(found[0].corners_px, truth, atol=0.5)


def test_mono_pose(rig, pose_1m, views):
    d = detect_markers(views[0], DICT)[0]
    p = estimate_marker_pose(d, rig.left, SIZE_M)
    err = np.linalg.norm(p.position_m - pose_1m.t)
    # ~0.2 px corner error on a 50 px marker at 1 m: range error ~ 1 m * 0.2/50*... a few mm.
    assert err < 0.02 and err < 4 * p.sigma_m
    assert np.degrees((p.cam_from_marker @ pose_1m.inverse()).angle) < 3.0
    assert 0 <= p.ambiguity <= 1 and p.alternative_px >= p.reprojection_px and p.method == "mono"


def test_stereo_pose_beats_mono(rig, pose_1m, views):
    dl, dr = detect_markers(views[0], DICT)[0], detect_markers(views[1], DICT)[0]
    s = triangulate_marker(dl, dr, rig, SIZE_M)
    m = estimate_marker_pose(dl, rig.left, SIZE_M)
    err_s = np.linalg.norm(s.position_m - pose_1m.t)
    assert err_s < 0.005 and err_s < 4 * s.sigma_m
    assert s.sigma_m < m.sigma_m
    assert np.degrees((s.cam_from_marker @ pose_1m.inverse()).angle) < 2.0


def test_bad_input(rig, views):
    with pytest.raises(InputError, match="unknown dictionary"):
        parse_dictionary("DICT_9X9_1")
    assert parse_dictionary("apriltag_36h11")[0] == "DICT_APRILTAG_36H11"
    d = detect_markers(views[0], DICT)[0]
    with pytest.raises(InputError, match="marker size: expected a positive length"):
        estimate_marker_pose(d, rig.left, 0.0)
    with pytest.raises(InputError, match="left detection is marker 7, the right one 8"):
        triangulate_marker(d, MarkerDetection(8, d.corners_px), rig, SIZE_M)
    with pytest.raises(InputError, match="marker_id: DICT_4X4_50 has ids 0 to 49"):
        render_marker(rig.left, DICT, 50, SIZE_M, Pose.identity())
    with pytest.raises(InputError, match="8-bit"):
        detect_markers(np.zeros((4, 4), np.float32), DICT)
    assert detect_markers(np.full((60, 80), 128, np.uint8), DICT) == []


def test_cli_pose_mono_and_stereo(rig, views, pose_1m, tmp_path, capsys):
    (tmp_path / "l").mkdir()
    (tmp_path / "r").mkdir()
    for i in range(2):
        cv2.imwrite(str(tmp_path / "l" / f"left_{i}.png"), views[0])
        cv2.imwrite(str(tmp_path / "r" / f"right_{i}.png"), views[1])
    save_camera(tmp_path / "camera.json", rig.left)
    save_rig(tmp_path / "rig.json", rig)
    code = main(["pose", "--camera", str(tmp_path / "camera.json"), "--markers", DICT, "--marker-size", "10cm",
                 str(tmp_path / "l"), "-o", str(tmp_path / "mono.csv"), "--jsonl", "-"])
    out = capsys.readouterr()
    assert code == 0, out.err
    lines = [json.loads(x) for x in out.out.splitlines()]
    assert len(lines) == 2 and lines[0]["id"] == 7 and lines[0]["method"] == "mono"
    rows = list(csv.DictReader((tmp_path / "mono.csv").read_text().splitlines()))
    assert len(rows) == 2 and abs(float(rows[0]["z_m"]) - pose_1m.t[2]) < 0.02
    code = main(["pose", "--rig", str(tmp_path / "rig.json"), str(tmp_path / "l"), str(tmp_path / "r"), "--markers",
                 DICT, "--marker-size", "10cm", "-o", str(tmp_path / "st.csv")])
    assert code == 0, capsys.readouterr().err
    rows = list(csv.DictReader((tmp_path / "st.csv").read_text().splitlines()))
    assert rows[0]["method"] == "stereo"
    assert_allclose([float(rows[0][k]) for k in ("x_m", "y_m", "z_m")], pose_1m.t, atol=0.005)
    assert main(["pose", "--markers", DICT, "--marker-size", "10cm", "x"]) == 2
    assert main(["pose", "--camera", "c.json", "--markers", DICT, "--marker-size", "10", "x"]) == 2
