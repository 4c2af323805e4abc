"""Calibration differencing: a camera against itself, two halves of one set, a changed focal length,
the command line on camera and rig files, and the error paths."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

import epipolar
from epipolar.calibration.diff import WITHIN_NOISE_RATIO, diff_calibrations
from epipolar.calibration.mono import calibrate_camera
from epipolar.cli import main
from epipolar.core.camera import CameraModel, ImageSize, LensModel
from epipolar.core.errors import InputError
from epipolar.core.geometry import Pose
from epipolar.detection.types import Detection, DetectionStatus
from epipolar.io.camera_file import save_camera
from epipolar.io.camera_source import load_camera_from
from epipolar.io.rig_file import save_rig
from epipolar.stereo.rig import StereoRig
from epipolar.synth.boards import board_corners_px, random_board_poses
from epipolar.synth.cameras import demo_camera
from epipolar.targets.board import parse_board

SIZE = ImageSize(640, 480)
BOARD = parse_board("chessboard:9x6:30mm")


def _calibrate(camera, poses, seed, sigma_px=0.1):
    rng = np.random.default_rng(seed)
    dets = []
    for k, pose in enumerate(poses):
        ids, px = board_corners_px(camera, BOARD, pose)
        dets.append(Detection(name=f"view_{k:02d}.png", status=DetectionStatus.FOUND, image_size=camera.image_size,
                              ids=ids, corners_px=px + rng.normal(0.0, sigma_px, px.shape), detector="classic",
                              sharpness_px=2.0))
    return calibrate_camera(dets, BOARD)


@pytest.fixture(scope="module")
def halves():
    """Two calibrations of one camera from disjoint halves of one set, and one of the camera with its
    focal length 1 % longer (5 px at f = 500: 1.6 px at the image edge, far beyond 0.1 px corner noise)."""
    truth = demo_camera(LensModel.STANDARD, image_size=SIZE)
    poses = random_board_poses(truth, BOARD, 24, rng=np.random.default_rng(21))
    K = truth.K.copy()
    K[:2, :2] *= 1.01
    zoomed = CameraModel(SIZE, truth.model, K, truth.dist)
    return _calibrate(truth, poses[:12], 1), _calibrate(truth, poses[12:], 2), _calibrate(zoomed, poses[12:], 3)


def test_a_camera_against_itself(halves):
    a, _, _ = halves
    d = diff_calibrations(a, a)
    assert d.worst_px < 1e-6 and d.rotation_deg < 1e-6
    assert d.within_noise is True and "within its noise" in d.message


def test_two_halves_of_one_set_are_the_same_camera(halves):
    a, b, _ = halves
    d = epipolar.diff_calibrations(a.camera, b.camera)
    assert d.within_noise is True, d.message
    assert d.p95_ratio <= WITHIN_NOISE_RATIO
    assert d.difference_px.shape == (30, 40) and d.combined_sigma_px.shape == (30, 40)


def test_a_changed_focal_length_is_flagged(halves):
    a, _, c = halves
    d = diff_calibrations(a, c, distance_m=2.0)
    assert d.within_noise is False, d.message
    assert "disagree" in d.message and d.worst_px > 0.5


def test_the_fitted_rotation_absorbs_a_turned_frame(halves):
    """A camera frame turned by 0.3° is the same camera: the diff fits the rotation away."""
    a, _, _ = halves
    cam = a.camera
    turned = Pose.from_rvec_tvec([0.0, np.radians(0.3), 0.0], [0.0, 0.0, 0.0])
    # the pixel the turned camera sees a ray at is the original's pixel of the turned-back ray: a shifted cx
    # approximates it only near the centre, so fit on the centre
    shifted = dataclasses.replace(cam, K=cam.K + np.array([[0, 0, cam.fx * np.tan(turned.angle)], [0, 0, 0],
                                                           [0, 0, 0]]))
    d = diff_calibrations(cam, shifted, focus_radius_px=80)
    assert d.rotation_deg == pytest.approx(0.3, rel=0.05)
    assert d.median_px < 0.3


def test_without_records_the_noise_is_unknown(halves):
    a, _, _ = halves
    bare = CameraModel(SIZE, LensModel.STANDARD, a.camera.K, a.camera.dist)
    d = diff_calibrations(bare, bare)
    assert d.within_noise is None and d.ratio is None and "unknown" in d.message
    assert d.fit_radius_px == pytest.approx(min(SIZE.cv) / 6)


@pytest.mark.parametrize(("kw", "match"), [({"distance_m": 0.0}, "distance_m"), ({"cells": (1, 5)}, "cells"),
                                           ({"focus_radius_px": 1.0}, "focus_radius_px")])
def test_bad_arguments(halves, kw, match):
    a, b, _ = halves
    with pytest.raises(InputError, match=match):
        diff_calibrations(a, b, **kw)


def test_mismatched_image_sizes(halves):
    a, _, _ = halves
    with pytest.raises(InputError, match="different sizes"):
        diff_calibrations(a, a.camera.scaled(0.5))


def test_not_a_camera(halves):
    with pytest.raises(InputError, match="expected a CameraModel"):
        diff_calibrations(halves[0], "b.json")


# --- the command ----------------------------------------------------------------------
def test_cli_on_camera_files(halves, tmp_path, capsys):
    a, b, c = halves
    pa, pb, pc = (save_camera(tmp_path / f"{n}.json", x) for n, x in (("a", a), ("b", b), ("c", c)))
    assert main(["diff", str(pa), str(pb)]) == 0
    assert "the same camera within its noise" in capsys.readouterr().out
    plot = tmp_path / "diff.png"
    assert main(["diff", str(pa), str(pc), "--distance", "2m", "-o", str(plot)]) == 3
    assert "disagree" in capsys.readouterr().out
    assert plot.read_bytes()[:4] == b"\x89PNG"
    assert main(["diff", str(pa), str(pb), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["within_noise"] is True and len(out["difference_px"]) == 30


def test_cli_on_either_camera_of_a_rig_file(halves, tmp_path, capsys):
    a, b, _ = halves
    rig = StereoRig(a.camera, b.camera, Pose.from_rvec_tvec([0, 0, 0], [-0.1, 0, 0]))
    path = save_rig(tmp_path / "rig.json", rig)
    left, right = load_camera_from(path, side="left"), load_camera_from(path, side="right")
    assert left.covariance is not None and right.covariance is not None
    cam = save_camera(tmp_path / "a.json", a)
    assert main(["diff", str(cam), str(path), "--side", "right"]) == 0
    assert "within its noise" in capsys.readouterr().out
    assert main(["diff", str(path), str(path), "--side", "left"]) == 0
    capsys.readouterr()
    assert main(["diff", str(cam), str(path)]) == 1
    assert "--side left or --side right" in capsys.readouterr().err


def test_cli_errors(halves, tmp_path, capsys):
    a, _, _ = halves
    cam = save_camera(tmp_path / "a.json", a)
    small = save_camera(tmp_path / "small.json", a.camera.scaled(0.5))
    assert main(["diff", str(cam), str(small)]) == 1
    assert "different sizes" in capsys.readouterr().err
    assert main(["diff", str(cam), str(tmp_path / "missing.json")]) == 1
    assert "no such file" in capsys.readouterr().err
    assert main(["diff", str(cam), str(cam), "--side", "middle"]) == 2
    with pytest.raises(InputError, match="camera file"):
        load_camera_from(cam, side="left")
