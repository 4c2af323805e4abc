"""When the pairs of a recording were taken (`epipolar.sources.times`): a KITTI times.txt, times in
the file names, the files' own times as the last resort, and an assumed 30 fps said as such."""

from __future__ import annotations

import os

import numpy as np
import pytest
from numpy.testing import assert_allclose

from conftest import data_dir
from epipolar.sources.pairs import pair_files
from epipolar.sources.stereo import FilePairSource
from epipolar.sources.times import file_pair_times, name_time_ns

T0_NS = 1_700_000_000 * 10**9


def _files(folder, names, *, step_ns=0):
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for k, name in enumerate(names):
        p = folder / name
        p.write_bytes(b"x")
        os.utime(p, ns=(T0_NS + k * step_ns,) * 2)
        paths.append(p)
    return paths


@pytest.mark.parametrize(("name", "seconds"), [
    ("left_001772846782141.png", 1772846782.141),  # milliseconds, zero-padded (the webcam set's names)
    ("1617000000.123456.png", 1617000000.123456),  # seconds with a fraction (ROS exports)
    ("1403636579763555584.png", 1403636579.763555584),  # nanoseconds (EuRoC)
    ("img_1617000000.png", 1617000000.0),  # seconds
])
def test_times_in_file_names(name, seconds):
    assert name_time_ns(name) / 1e9 == pytest.approx(seconds, abs=1e-6)


@pytest.mark.parametrize("name", ["000017.png", "frame12.png", "cam_1234567890123456789012.png", "99999999999999.png"])
def test_a_frame_number_is_no_time(name):
    assert name_time_ns(name) is None


def test_a_kitti_times_file_one_folder_up_is_indexed_by_the_frame_number(tmp_path):
    (tmp_path / "times.txt").write_text("0.0\n1.0e-01\n2.0e-01\n3.1e-01\n4.0e-01\n")
    paths = _files(tmp_path / "image_2", ["000001.png", "000003.png", "000004.png"])
    times = file_pair_times(paths)
    assert times.source.startswith("KITTI times.txt") and not times.assumed
    assert_allclose(times.times_s, [0.0, 0.21, 0.3], atol=1e-12)  # lines 1, 3, 4, from the first pair


def test_a_times_file_of_one_line_per_pair(tmp_path):
    paths = _files(tmp_path / "left", ["a.png", "b.png", "c.png"])
    (tmp_path / "left" / "times.txt").write_text("# seconds\n10.0\n10.5\n11.25\n")
    times = file_pair_times(paths)
    assert "one line per pair" in times.source
    assert_allclose(times.times_s, [0.0, 0.5, 1.25])


def test_names_then_file_times_then_an_assumed_rate(tmp_path):
    named = _files(tmp_path / "named", [f"left_{1772846782141 + 100 * k:015d}.png" for k in range(4)])
    times = file_pair_times(named)
    assert times.source == "time stamps in the file names" and times.origin_unix_s == pytest.approx(1772846782.141)
    assert_allclose(times.times_s, [0.0, 0.1, 0.2, 0.3], atol=1e-9)

    recorded = _files(tmp_path / "recorded", [f"{k:03d}.png" for k in range(4)], step_ns=50_000_000)
    times = file_pair_times(recorded)
    assert "modification times" in times.source
    assert_allclose(times.times_s, [0.0, 0.05, 0.1, 0.15], atol=1e-12)

    # a copy or a checkout: one time, or files a fraction of a millisecond apart, is no recording's
    for step_ns in (0, 100_000):
        copied = _files(tmp_path / f"copied{step_ns}", [f"{k:03d}.png" for k in range(4)], step_ns=step_ns)
        times = file_pair_times(copied)
        assert times.assumed and "assumed 30 fps" in times.source and "--fps" in times.source
        assert_allclose(times.times_s, np.arange(4) / 30.0)

    times = file_pair_times(recorded, fps=10.0)  # the user's rate wins
    assert times.source.startswith("--fps 10")
    assert_allclose(times.times_s, np.arange(4) / 10.0)


def test_a_times_file_that_cannot_be_these_times_is_passed_over(tmp_path):
    paths = _files(tmp_path / "left", ["000000.png", "000001.png", "000002.png"], step_ns=100_000_000)
    for text in ("0.0\n0.2\n0.1\n", "0.0\nabc\n0.2\n", "0.0\n0.1\n", "\x00\xff\xfe", "nan\nnan\nnan\n", "1e308\n-1e308\n0\n"):
        (tmp_path / "times.txt").write_text(text)
        times = file_pair_times(paths)
        assert "modification times" in times.source, text


def test_a_file_pair_source_carries_the_recordings_time(tmp_path):
    left = _files(tmp_path / "l", ["left_1617000000.000.png", "left_1617000000.250.png"])
    right = _files(tmp_path / "r", ["right_1617000000.000.png", "right_1617000000.250.png"])
    source = FilePairSource(pair_files([str(p) for p in left], [str(p) for p in right]))
    assert source.time_from == "time stamps in the file names"
    assert source.times.at(1) == pytest.approx(0.25)


@pytest.mark.realdata
def test_the_kitti_frames_are_10_hz():
    kitti = data_dir("kitti_odometry_stereo_chenjiahao")
    times = file_pair_times(sorted((kitti / "image_2").glob("*.png")))
    assert times.source.startswith("KITTI times.txt")
    step = np.diff(times.times_s)
    assert len(step) == 9 and np.all((step > 0.10) & (step < 0.106))  # 10 Hz, as the data set's times.txt says
