"""The calibration health check: flags a rig that moved, leaves a true one alone."""

from __future__ import annotations

import math

import numpy as np
import pytest

from epipolar.calibration.health import (
    HealthMonitor,
    HealthOptions,
    HealthState,
    check_pair,
    health_check,
)
from epipolar.core.camera import ImageSize
from epipolar.core.errors import InputError
from epipolar.core.geometry import Pose, rotation_about
from epipolar.stereo.rectification import rectify_calibrated
from epipolar.stereo.rig import StereoRig
from epipolar.synth.cameras import demo_rig
from epipolar.synth.scenes import depth_scene
from epipolar.synth.trace import render_scene


@pytest.fixture(scope="module")
def rig():
    return demo_rig(image_size=ImageSize(640, 480))


@pytest.fixture(scope="module")
def pair(rig):
    scene = depth_scene(rig)
    return (render_scene(rig.left, scene),
            render_scene(rig.right, scene, camera_from_scene=rig.right_from_left))


def _perturbed(rig: StereoRig, axis, deg: float) -> StereoRig:
    """The rig file's belief after the right camera turned by ``deg`` about ``axis``... seen the other way:
    the images stay, the file's right_from_left is off by the rotation."""
    R = rotation_about(np.asarray(axis, float), math.radians(deg))
    return StereoRig(rig.left, rig.right, Pose(R @ rig.right_from_left.R, rig.right_from_left.t))


def test_true_rig_is_ok(rig, pair):
    status, check = check_pair(rig, *pair)
    assert status.state is HealthState.OK and status.status == "ok"
    assert check.n_consistent >= 100 and status.vertical_px < 0.2 and status.worst_px < 0.3
    assert "vertical disparity" in status.summary


@pytest.mark.parametrize("axis", [(1, 0, 0), (0, 0, 1)], ids=["pitch", "roll"])
def test_rig_off_by_0_3_degrees_is_suspect(rig, pair, axis):
    status, _ = check_pair(_perturbed(rig, axis, 0.3), *pair)
    assert status.state is HealthState.SUSPECT
    assert status.worst_px > 1.0
    assert "recalibrate" in status.summary and f"{status.worst_px:.2f} px" in status.summary


def test_a_yaw_changes_depth_not_rows_and_is_not_flagged(rig, pair):
    """A turn about the vertical axis moves matches along their rows: not visible to this check."""
    status, _ = check_pair(_perturbed(rig, (0, 1, 0), 0.3), *pair)
    assert status.state is HealthState.OK


def test_threshold_and_history(rig, pair):
    bad = _perturbed(rig, (1, 0, 0), 0.3)
    lenient, _ = check_pair(bad, *pair, options=HealthOptions(threshold_px=5.0))
    assert lenient.state is HealthState.OK
    monitor = HealthMonitor(rig, rectify_calibrated(rig), HealthOptions(history=3))
    assert monitor.status.state is HealthState.UNKNOWN
    for _ in range(4):
        status = monitor.update(*pair)
    assert status.n_checks == 3 and status.state is HealthState.OK
    assert math.isfinite(status.trend_px_per_check) and abs(status.trend_px_per_check) < 0.05
    d = status.to_dict()
    assert d["status"] == "ok" and d["n_checks"] == 3 and "summary" in d


def test_blank_images_give_unknown(rig):
    blank = np.full((480, 640), 128, np.uint8)
    status, check = check_pair(rig, blank, blank)
    assert status.state is HealthState.UNKNOWN and check.n_matches == 0
    assert "not enough" in status.summary


def test_calibration_figure_is_quoted(rig, pair):
    from epipolar.calibration.stereo_types import ErrorStats, StereoCalibration
    from epipolar.core.quality import Verdict
    from epipolar.stereo.rectification import rectify_calibrated

    stats = ErrorStats(mean=0.05, median=0.05, p95=0.1, max=0.2)
    record = StereoCalibration(rig=rig, left_calibration=None, right_calibration=None, rms_px=0.2,
                               epipolar_error_px=stats, vertical_error_px=stats, rectification=rectify_calibrated(rig),
                               pairs=(), baseline_std_m=1e-4, rotation_std_deg=0.01, depth_uncertainty=(),
                               disparity_sigma_px=0.25, verdict=Verdict.GOOD)
    for status, _ in (check_pair(rig, *pair, calibration=record), check_pair(record, *pair)):
        assert status.calibration_vertical_px == 0.05 and "at calibration" in status.summary


def test_bad_inputs_are_refused(rig, pair):
    with pytest.raises(InputError, match="640x480"):
        check_pair(rig, pair[0][:240, :320], pair[1])
    with pytest.raises(InputError, match="threshold_px"):
        HealthOptions(threshold_px=0)
    with pytest.raises(InputError, match="threshold_px"):
        HealthOptions(threshold_px=-1.0)
    with pytest.raises(InputError, match="min_matches"):
        HealthOptions(min_matches=2)
    with pytest.raises(InputError, match="HealthOptions"):
        HealthMonitor(rig, options={"threshold_px": 1})


def test_the_threshold_is_an_angle_the_same_at_every_size(rig, pair):
    """A 0.3° roll: about 0.8 px at worst at 320x240 and 1.7 px at 640x480; flagged at both (0.1°).

    (With the old 1 px threshold the small rig passed.) The pixel figure is still reported."""
    small = demo_rig(image_size=ImageSize(320, 240))
    scene = depth_scene(small)
    small_pair = (render_scene(small.left, scene), render_scene(small.right, scene, camera_from_scene=small.right_from_left))
    worst = []
    for r, p in ((small, small_pair), (rig, pair)):
        status, _ = check_pair(_perturbed(r, (0, 0, 1), 0.3), *p)
        assert status.state is HealthState.SUSPECT, status.summary
        assert f"{status.worst_px:.2f} px ({status.worst_deg:.3f}°)" in status.summary
        assert "threshold 0.1° = " in status.summary and status.threshold_deg == 0.1
        assert status.threshold_px == pytest.approx(status.focal_px * math.tan(math.radians(0.1)))
        worst.append((status.worst_px, status.worst_deg))
        good, _ = check_pair(r, *p)
        assert good.state is HealthState.OK and good.worst_deg < 0.05
    (px_small, deg_small), (px_large, deg_large) = worst
    assert px_small < 1.0 < px_large and px_large == pytest.approx(2 * px_small, rel=0.15)  # pixels double ...
    assert deg_large == pytest.approx(deg_small, rel=0.15)                                  # ... the angle does not
    d = status.to_dict()
    assert d["threshold_deg"] == 0.1 and d["worst_deg"] == pytest.approx(deg_large, abs=1e-3)


def test_a_threshold_in_pixels_still_works(rig, pair):
    status, _ = check_pair(_perturbed(rig, (1, 0, 0), 0.3), *pair, options=HealthOptions(threshold_px=5.0))
    assert status.state is HealthState.OK and status.threshold_px == 5.0 and status.threshold_in_px
    assert "threshold 5 px = " in status.summary
    with pytest.raises(InputError, match="threshold_deg"):
        HealthOptions(threshold_deg=0)
    with pytest.raises(InputError, match="threshold_deg"):
        HealthOptions(threshold_deg=45)


def test_the_health_figures_keep_the_raw_matches(rig, pair):
    check = health_check(rig, rectify_calibrated(rig), *pair)
    assert check.left_px.shape == check.right_px.shape == (check.n_consistent, 2)
    assert check.positions_px.shape == (check.n_consistent, 2) and check.n_consistent > 100
