"""Run mode: sectors, the distances file, the cycle loop and ``epipolar run``, on a rendered 320x240 rig."""

from __future__ import annotations

import io as _io
import json
import math
import os
import sys
import threading
import time
from dataclasses import replace
from datetime import UTC, datetime, timedelta
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from epipolar.apps.run_options import parse_period, parse_rows
from epipolar.apps.runmode import RunMode, RunOptions, time_cycles
from epipolar.apps.triggers import lines_trigger, period_trigger
from epipolar.cli import main
from epipolar.core.camera import ImageSize
from epipolar.core.errors import FileFormatError, InputError
from epipolar.core.geometry import Pose, rotation_about
from epipolar.core.units import parse_range
from epipolar.depth.sectors import (
    SectorDistance,
    empty_sectors,
    sector_distances,
    sector_edges_deg,
)
from epipolar.io.distances import (
    DistancesReport,
    Status,
    read_distances,
    write_distances,
)
from epipolar.io.rig_file import save_rig
from epipolar.sources.stereo import ArrayPairSource
from epipolar.stereo.rectification import rectify_calibrated
from epipolar.stereo.rig import StereoRig
from epipolar.synth.cameras import demo_rig

SIZE = ImageSize(320, 240)
PLANE_M = 3.0


def _texture(x: np.ndarray, y: np.ndarray, feature_m: float) -> np.ndarray:
    """A smooth random texture on a plane, reflectance 0.075 .. 0.925: 32 sinusoids of
    wavelengths 2 to 6 feature sizes, in every direction (band-limited: no aliasing at 4 px)."""
    rng = np.random.default_rng(7)
    n = 32
    wavelength = 2 * feature_m * np.exp(rng.uniform(0, np.log(3.0), n))
    angle, phase = rng.uniform(0, np.pi, n), rng.uniform(0, 2 * np.pi, n)
    k = 2 * np.pi / wavelength
    s = sum(np.cos(k[i] * (np.cos(angle[i]) * x + np.sin(angle[i]) * y) + phase[i]) for i in range(n))
    return 0.5 + 0.425 * np.tanh(0.5 * s / np.sqrt(n / 2))


def _render_plane(camera, camera_from_left: Pose, depth_m: float, feature_m: float) -> np.ndarray:
    """What ``camera`` (any distortion) sees of a textured plane z = depth_m of the left camera frame
    (2x2 samples per pixel)."""
    h, w = camera.image_size.shape
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    R, t = camera_from_left.R, camera_from_left.t
    origin = -R.T @ t  # the camera's centre in the left frame
    total = np.zeros((h, w))
    for dx, dy in ((-0.25, -0.25), (0.25, -0.25), (-0.25, 0.25), (0.25, 0.25)):
        xy = camera.normalize(np.column_stack([xs.ravel() + dx, ys.ravel() + dy]))
        rays = np.column_stack([xy, np.ones(len(xy))]) @ R  # R.T @ ray, row-wise: left frame
        lam = (depth_m - origin[2]) / rays[:, 2]
        hit = origin + lam[:, None] * rays
        total += _texture(hit[:, 0], hit[:, 1], feature_m).reshape(h, w)
    return np.clip(np.rint(40 + 170 * (total / 4 - 0.075) / 0.85), 0, 255).astype(np.uint8)


def _rectified_plane_depth(rect, depth_m: float) -> np.ndarray:
    """Exact depth of the plane z = depth_m (left frame) at each rectified left pixel centre."""
    h, w = rect.image_size.shape
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    rays = np.stack([xs, ys, np.ones_like(xs)], axis=-1) @ np.linalg.inv(rect.P1[:, :3]).T  # rect frame, z = 1
    z_left = rays @ rect.R1[:, 2]  # (R1.T @ ray)_z: the ray's z in the left frame
    return (depth_m / z_left).astype(np.float32)  # the ray has z = 1 in the rectified frame


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A 320x240 rig, its rig file, and a rendered pair of a textured plane 3 m away (files in folders)."""
    rig = demo_rig(image_size=SIZE)
    rect = rectify_calibrated(rig)
    feature_m = 4.0 * PLANE_M / rig.left.fx  # 4 px
    left = _render_plane(rig.left, Pose(np.eye(3), np.zeros(3)), PLANE_M, feature_m)
    right = _render_plane(rig.right, rig.right_from_left, PLANE_M, feature_m)
    root = tmp_path_factory.mktemp("run")
    save_rig(root / "rig.json", rig)
    for side, image in (("left", left), ("right", right)):
        (root / side).mkdir()
        for i in range(3):
            cv2.imwrite(str(root / side / f"{i:03d}.png"), image)
    return SimpleNamespace(rig=rig, rect=rect, left=left, right=right, root=root, rig_path=root / "rig.json")


def _no_sleep(_s: float) -> None:
    pass


def _mode(world, out, pairs, **options) -> RunMode:
    return RunMode(world.rig, out, ArrayPairSource(pairs), rect=world.rect, options=RunOptions(**options),
                   rig_path="rig.json", sleep=_no_sleep)


def _run(world, tmp_path, *args) -> int:
    return main(["run", "--rig", str(world.rig_path), str(world.root / "left"), str(world.root / "right"), "-o",
                 str(tmp_path / "d.txt"), "--no-health", *args])


# =========================================================================================
# Sectors
# =========================================================================================
def test_sector_angles_cover_the_field_of_view_in_equal_parts(world):
    rect = world.rect
    f, cx = rect.P1[0, 0], rect.P1[0, 2]
    edges = sector_edges_deg(rect, 9)
    assert edges[0] == pytest.approx(math.degrees(math.atan((-0.5 - cx) / f)))
    assert edges[-1] == pytest.approx(math.degrees(math.atan((SIZE.width - 0.5 - cx) / f)))
    assert np.allclose(np.diff(edges), np.diff(edges)[0])
    assert edges[-1] - edges[0] > 45  # the mission's field of view
    sectors = sector_distances(np.full(SIZE.shape, 4.0, np.float32), rect, n_sectors=9)
    assert [s.index for s in sectors] == list(range(9))
    assert [s.angle_from_deg for s in sectors] == pytest.approx(edges[:-1])
    assert [s.angle_to_deg for s in sectors] == pytest.approx(edges[1:])
    assert all(s.valid_fraction == 1.0 and s.known for s in sectors)
    # a constant depth Z: the range of a column is Z / cos(angle), so the centre sector is the nearest
    centre = next(s for s in sectors if s.angle_from_deg < 0 < s.angle_to_deg)
    assert centre.distance_m == pytest.approx(4.0, rel=2e-3)
    assert sectors[0].distance_m == pytest.approx(4.0 / math.cos(math.radians(sectors[0].angle_to_deg)), rel=5e-3)
    assert len(sector_distances(np.full(SIZE.shape, 4.0, np.float32), rect, n_sectors=1)) == 1


def test_a_few_wrong_pixels_do_not_set_a_distance_but_an_obstacle_does(world):
    depth = np.full(SIZE.shape, 6.0, np.float32)
    centre_col = round(float(world.rect.P1[0, 2]))
    depth[100:102, centre_col] = 0.3  # two wild matches
    depth[50, centre_col + 3] = 0.5
    sectors = sector_distances(depth, world.rect)
    assert min(s.distance_m for s in sectors) == pytest.approx(6.0, rel=5e-3)
    # a real obstacle: a post 8 px wide, the whole band high, 1.5 m away
    depth[:, centre_col - 4:centre_col + 4] = 1.5
    sectors = sector_distances(depth, world.rect)
    nearest = min(sectors, key=lambda s: s.distance_m)
    assert nearest.distance_m == pytest.approx(1.5, rel=5e-3)
    assert nearest.angle_from_deg < 0 < nearest.angle_to_deg
    # a sector with only 20 measured pixels: still two wrong ones cannot set its distance
    sparse = np.full(SIZE.shape, np.nan, np.float32)
    sparse[120, centre_col - 10:centre_col + 10] = 6.0
    sparse[120, centre_col - 10:centre_col - 8] = 0.4
    centre = sector_distances(sparse, world.rect, min_valid_fraction=0.0)[4]
    assert centre.distance_m == pytest.approx(6.0, rel=5e-3)


def test_unknown_sectors_are_nan_never_zero_or_inf(world):
    depth = np.full(SIZE.shape, 5.0, np.float32)
    edges = sector_edges_deg(world.rect, 9)
    f, cx = world.rect.P1[0, 0], world.rect.P1[0, 2]
    x2, x3 = (cx + f * np.tan(np.radians(edges[i])) for i in (2, 3))
    depth[:, int(np.ceil(x2)):int(np.floor(x3)) + 1] = np.nan  # sector 2: nothing measured
    depth[:, :5] = 0.0  # not positive: not measured either
    sparse = depth.copy()
    sparse[:, int(np.ceil(x2)):int(np.floor(x3)) + 1][::40, ::40] = 5.0  # a few pixels, under 2 %
    for d in (depth, sparse):
        sectors = sector_distances(d, world.rect)
        s2 = sectors[2]
        assert math.isnan(s2.distance_m) and math.isnan(s2.sigma_m) and not s2.known
        assert s2.valid_fraction < 0.02
        finite = [s.distance_m for s in sectors if s.known]
        assert len(finite) == 8 and all(0 < x < math.inf for x in finite)
    assert all(math.isnan(s.distance_m) for s in sector_distances(np.full(SIZE.shape, np.nan, np.float32),
                                                                  world.rect))
    # more sectors than the edge columns can feed: empty ones are unknown, with fraction 0
    many = sector_distances(depth, world.rect, n_sectors=360)
    assert any(s.valid_fraction == 0 and math.isnan(s.distance_m) for s in many)


def test_the_row_band_leaves_out_the_rows_outside_it(world):
    depth = np.full(SIZE.shape, 7.0, np.float32)
    depth[:60] = 1.2  # something near in the top quarter (a branch, the sky mismatched)
    assert min(s.distance_m for s in sector_distances(depth, world.rect)) < 1.5
    banded = sector_distances(depth, world.rect, rows=(0.3, 0.9))
    assert min(s.distance_m for s in banded) == pytest.approx(7.0, rel=5e-3)
    with pytest.raises(InputError, match="rows"):
        sector_distances(depth, world.rect, rows=(0.9, 0.3))
    with pytest.raises(InputError, match="width|is 100x240"):
        sector_distances(depth[:, :100], world.rect)
    with pytest.raises(InputError, match="percentile"):
        sector_distances(depth, world.rect, percentile=150)
    with pytest.raises(InputError, match="sectors"):
        sector_distances(depth, world.rect, n_sectors=0)


def test_distances_on_a_plane_at_a_known_depth_within_their_uncertainty(world, tmp_path):
    from epipolar.depth.disparity import DisparityOptions
    from epipolar.depth.stereo_depth import StereoDepth

    engine = StereoDepth(world.rig, world.rect, options=DisparityOptions.preset("fast"), near_m=1.0, far_m=10.0)
    frame = engine(world.left, world.right)
    measured = sector_distances(frame, sigma_fn=engine.sigma_at)
    truth_depth = _rectified_plane_depth(world.rect, PLANE_M)
    truth_depth[~frame.valid] = np.nan  # the same pixels: what the percentile of the truth is
    truth = sector_distances(truth_depth, world.rect)
    for m, t in zip(measured, truth, strict=True):
        assert m.known and t.known
        assert 0 < m.sigma_m < 0.1 * m.distance_m
        assert abs(m.distance_m - t.distance_m) < 2 * m.sigma_m
        assert abs(m.distance_m - t.distance_m) < 0.05 * t.distance_m  # the mission's 5 %
    assert measured[4].distance_m == pytest.approx(PLANE_M, rel=0.02)
    # without sigma_fn a frame's own sigma_m gives the model part: the same figure
    own = sector_distances(frame)
    assert [s.sigma_m for s in own] == pytest.approx([s.sigma_m for s in measured], rel=0.05)


# =========================================================================================
# The distances file
# =========================================================================================
def _report(rect, *, status=Status.OK, cycle=7, data_cycle=7) -> DistancesReport:
    now = datetime(2026, 2, 1, 10, 15, 30, 123000, tzinfo=UTC)
    sectors = tuple(SectorDistance(s.index, round(s.angle_from_deg, 3), round(s.angle_to_deg, 3),
                                   math.nan if s.index == 2 else round(2.0 + 0.25 * s.index, 3),
                                   math.nan if s.index == 2 else 0.041, 0.0 if s.index == 2 else 0.875)
                    for s in empty_sectors(rect, 9))
    return DistancesReport(time=now, cycle=cycle, rig="rigs/my rig.json", status=status,
                           detail="" if status is Status.OK else "left camera gave no frame", health="",
                           data_cycle=data_cycle, data_time=now - timedelta(milliseconds=1250), cycle_ms=83.1,
                           near_m=1.0, far_m=10.0, rows=(0.3, 0.9), percentile=5.0, sectors=sectors)


def _same(a: DistancesReport, b: DistancesReport) -> bool:
    """Equal, with NaN equal to NaN."""
    def key(r):
        return r.to_text()

    return key(a) == key(b) and all(
        (x.distance_m == y.distance_m or (math.isnan(x.distance_m) and math.isnan(y.distance_m)))
        for x, y in zip(a.sectors, b.sectors, strict=True))


def test_distances_file_round_trip_and_format(world, tmp_path):
    path = tmp_path / "d.txt"
    for status in Status:
        report = _report(world.rect, status=status)
        write_distances(path, report)
        back = read_distances(path)
        assert _same(back, report)
        assert (back.time, back.cycle, back.rig, back.status, back.detail, back.data_cycle, back.data_time) == (
            report.time, report.cycle, report.rig, report.status, report.detail, report.data_cycle,
            report.data_time)
        assert back.rows == (0.3, 0.9) and (back.near_m, back.far_m) == (1.0, 10.0)
    text = path.read_text()
    lines = text.splitlines()
    assert lines[0] == "# format: epipolar.distances/1"
    assert "# time: 2026-02-01T10:15:30.123Z" in lines
    assert "# data_age_s: 1.250" in lines
    assert "# columns: index angle_from_deg angle_to_deg distance_m sigma_m valid_fraction" in lines
    rows = [line.split() for line in lines if not line.startswith("#")]  # what awk sees
    assert len(rows) == 9 and all(len(r) == 6 for r in rows)
    assert rows[2][3:5] == ["nan", "nan"] and rows[3][3] == "2.750"
    # a report with full-precision values is written with fixed decimals, and reads back as written
    fine = replace(_report(world.rect), cycle_ms=83.14159)
    assert read_distances(write_distances(path, fine)).to_text() == fine.to_text()
    assert [p.name for p in tmp_path.iterdir()] == ["d.txt"]  # no temporary file left
    # the JSON form holds the same values, NaN as null
    data = json.loads(json.dumps(_report(world.rect).to_dict(), allow_nan=False))
    assert data["sectors"][2]["distance_m"] is None and data["nearest_m"] == 2.0


def test_a_damaged_distances_file_is_a_file_format_error(world, tmp_path):
    path = tmp_path / "d.txt"
    good = _report(world.rect).to_text()
    lines = good.splitlines()
    damaged = {
        "truncated": "\n".join(lines[:-2]) + "\n",
        "half a line": good[: good.rindex("\n", 0, -1) + 8],
        "not ours": "hello\n",
        "empty": "",
        "a word for a number": good.replace("# cycle: 7", "# cycle: seven"),
        "bad status": good.replace("# status: ok", "# status: fine"),
        "other major": good.replace("epipolar.distances/1", "epipolar.distances/2"),
        "inf": good.replace(" 2.750 ", " inf "),
        "missing key": good.replace("# percentile: 5.0\n", ""),
    }
    for name, text in damaged.items():
        path.write_text(text)
        with pytest.raises(FileFormatError):
            read_distances(path)
            pytest.fail(name)
    with pytest.raises(InputError, match="no such file"):
        read_distances(tmp_path / "missing.txt")


def test_the_file_is_replaced_atomically(world, tmp_path, monkeypatch):
    path = tmp_path / "d.txt"
    write_distances(path, _report(world.rect))
    before = path.read_text()
    calls = []
    real_replace = os.replace

    def spy(src, dst):
        calls.append((os.path.dirname(src), os.path.dirname(dst)))
        return real_replace(src, dst)

    monkeypatch.setattr(os, "replace", spy)
    write_distances(path, _report(world.rect, cycle=8))
    assert calls == [(str(tmp_path), str(tmp_path))]  # a temporary file in the same folder, then os.replace

    def fail(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(InputError, match="No space left"):
        write_distances(path, _report(world.rect, cycle=9))
    monkeypatch.setattr(os, "replace", real_replace)
    assert read_distances(path).cycle == 8 and path.read_text() != before
    assert [p.name for p in tmp_path.iterdir()] == ["d.txt"]

    # a reader polling while cycles write always finds a whole file
    errors, stop = [], threading.Event()

    def poll():
        while not stop.is_set():
            try:
                read_distances(path)
            except (FileFormatError, InputError, OSError) as exc:  # pragma: no cover - what the test looks for
                errors.append(exc)

    reader = threading.Thread(target=poll)
    reader.start()
    try:
        for cycle in range(10, 60):
            write_distances(path, _report(world.rect, cycle=cycle))
    finally:
        stop.set()
        reader.join()
    assert errors == []


# =========================================================================================
# The loop, as a library
# =========================================================================================
def test_cycles_then_the_source_ends_the_distances_kept_as_stale(world, tmp_path):
    out = tmp_path / "d.txt"
    mode = _mode(world, out, [(world.left, world.right)] * 2, jsonl=tmp_path / "d.jsonl")
    seen = []
    summary = mode.run(on_cycle=seen.append)
    assert (summary.exit_code, summary.reason, summary.cycles, summary.good_cycles) == (0, "source-ended", 3, 2)
    assert summary.message == "source ended after 2 cycles"
    assert [r.report.status for r in seen] == [Status.OK, Status.OK, Status.STALE]
    report = read_distances(out)
    assert report.status is Status.STALE and report.cycle == 3 and report.data_cycle == 2
    assert "the source ended" in report.detail and "distances from cycle 2" in report.detail
    assert report.data_age_s >= 0
    good = seen[1].report
    assert [s.distance_m for s in report.sectors] == pytest.approx([s.distance_m for s in good.sectors], abs=5e-4)
    lines = [json.loads(line) for line in (tmp_path / "d.jsonl").read_text().splitlines()]
    assert [d["status"] for d in lines] == ["ok", "ok", "stale"] and [d["cycle"] for d in lines] == [1, 2, 3]
    assert lines[0]["nearest_m"] == pytest.approx(PLANE_M, rel=0.03)
    t = seen[0].timings_ms
    assert {"acquire", "rectify", "match", "depth", "sectors", "write", "cycle"} <= set(t)
    assert t["cycle"] >= t["match"] > 0


def test_a_failure_after_a_good_cycle_is_stale_and_stops_without_retries(world, tmp_path):
    out = tmp_path / "d.txt"
    bad = InputError("left image 'left/001.png': not an image OpenCV can decode (unknown format or corrupt)")
    summary = _mode(world, out, [(world.left, world.right), bad, (world.left, world.right)]).run()
    assert summary.exit_code == 3 and summary.reason == "source-failed" and summary.cycles == 2
    assert "cannot decode" not in summary.message and "not an image OpenCV can decode" in summary.message
    report = read_distances(out)
    assert report.status is Status.STALE and report.data_cycle == 1
    assert "not an image" in report.detail and "s old" in report.detail
    assert all(s.known for s in report.sectors[1:])
    # with a retry the run goes on, and a good cycle is fresh again
    summary = _mode(world, out, [(world.left, world.right), bad, (world.left, world.right)], retry=1).run()
    assert (summary.exit_code, summary.good_cycles, summary.failed_cycles) == (0, 2, 1)
    assert read_distances(out).status is Status.STALE  # the end of the list, after cycle 3
    assert read_distances(out).data_cycle == 3


def test_a_source_bad_from_the_start_gives_no_data(world, tmp_path):
    out = tmp_path / "d.txt"
    wrong = cv2.resize(world.left, (640, 480))
    summary = _mode(world, out, [(wrong, wrong)] * 3, retry=2).run()
    assert summary.exit_code == 3 and summary.cycles == 3 and summary.good_cycles == 0
    report = read_distances(out)
    assert report.status is Status.NO_DATA and report.data_cycle is None and report.data_time is None
    assert "640x480" in report.detail and "320x240" in report.detail
    assert all(math.isnan(s.distance_m) for s in report.sectors) and len(report.sectors) == 9
    assert math.isnan(report.data_age_s)
    # a source that is empty from the start: stopped with no-data, not a normal end
    summary = _mode(world, out, []).run()
    assert summary.exit_code == 3 and read_distances(out).status is Status.NO_DATA


def test_a_device_that_fails_is_opened_again(world, tmp_path):
    opened = []

    def open_camera():
        opened.append(1)
        if len(opened) == 2:
            raise InputError("camera 0: cannot be opened")
        items = [(world.left, world.right), InputError("camera 0 gave no frame")] if len(opened) == 1 else \
            [(world.left, world.right)] * 5
        return ArrayPairSource(items, name="camera 0", live=True)

    delays = []
    mode = RunMode(world.rig, tmp_path / "d.txt", open_camera, rect=world.rect,
                   options=RunOptions(retry=2, retry_delay_s=0.25, max_cycles=5), sleep=delays.append)
    statuses = []
    summary = mode.run(on_cycle=lambda r: statuses.append(str(r.report.status)))
    assert statuses == ["ok", "stale", "stale", "ok", "ok"]
    assert len(opened) == 3 and delays == [0.25, 0.25]
    assert summary.exit_code == 0 and summary.reason == "max-cycles"


class FakeMonitor:
    def __init__(self, words):
        self.words = list(words)
        self.calls = 0

    def update(self, left, right):
        self.calls += 1
        word = self.words[min(self.calls, len(self.words)) - 1]
        return SimpleNamespace(status=word, summary=f"vertical offset {1.8 if word != 'ok' else 0.1} px")


def test_calibration_health_every_n_cycles_and_suspect_status(world, tmp_path):
    """The check runs in the background; waiting for it after each cycle makes the order exact:
    a verdict reaches the file from the cycle after the one whose pair was checked."""
    out = tmp_path / "d.txt"
    monitor = FakeMonitor(["ok", "calibration-suspect", "ok"])
    mode = RunMode(world.rig, out, ArrayPairSource([(world.left, world.right)], repeat=True), rect=world.rect,
                   options=RunOptions(health_every=2, max_cycles=6), monitor=monitor, sleep=_no_sleep)
    statuses, details = [], []

    def keep(r):
        statuses.append(str(r.report.status))
        details.append(r.report.detail)
        assert mode.wait_for_health(30.0)

    assert mode.run(on_cycle=keep).exit_code == 0
    assert monitor.calls == 3  # the pairs of cycles 1, 3, 5
    assert statuses == ["ok", "ok", "ok", "calibration-suspect", "calibration-suspect", "ok"]
    assert details[3] == "vertical offset 1.8 px"
    assert read_distances(out).health == "vertical offset 0.1 px"


class BlockingMonitor:
    """A health check that takes as long as the test wants: it waits for ``release``."""

    def __init__(self, word):
        self.word = word
        self.started = threading.Event()
        self.release = threading.Event()
        self.calls = 0

    def update(self, left, right):
        self.calls += 1
        self.started.set()
        assert self.release.wait(30.0), "the test never released the check"
        return SimpleNamespace(status=self.word, summary=f"{self.word}: vertical offset 2.0 px")


@pytest.mark.parametrize("depth", [1, 2], ids=["one-at-a-time", "pipelined"])
def test_a_slow_health_check_never_stalls_a_cycle(world, tmp_path, depth):
    """Cycles 2..6 complete while the check of cycle 1's pair is still running; its verdict
    is written into the last file at the end of the run (same cycle, same distances)."""
    out = tmp_path / "d.txt"
    monitor = BlockingMonitor("calibration-suspect")
    mode = RunMode(world.rig, out, ArrayPairSource([(world.left, world.right)], repeat=True), rect=world.rect,
                   options=RunOptions(health_every=1, max_cycles=6, pipeline_depth=depth), monitor=monitor,
                   sleep=_no_sleep)
    seen = []

    def keep(r):
        assert monitor.started.wait(30.0)  # the check of cycle 1's pair has begun ...
        seen.append((r.cycle, str(r.report.status), monitor.release.is_set(), r.report.health))
        if r.cycle == 6:
            monitor.release.set()  # ... and ends only after the last cycle

    summary = mode.run(on_cycle=keep)
    assert summary.exit_code == 0 and summary.good_cycles == 6
    assert [c for c, *_ in seen] == [1, 2, 3, 4, 5, 6]
    assert all(status == "ok" and not released for _, status, released, _ in seen)
    assert all(health == "not checked yet" for *_, health in seen)
    # one check at a time: cycle 1's pair, then only the latest of the five offered meanwhile
    assert monitor.calls == 2
    final = read_distances(out)
    assert final.cycle == 6 and final.status is Status.CALIBRATION_SUSPECT and "2.0 px" in final.detail


def test_pipelined_cycles_keep_their_order_and_failures_their_place(world, tmp_path):
    good = (world.left, world.right)
    pairs = [good, good, InputError("camera 1 gave no frame"), good, good]
    mode = RunMode(world.rig, tmp_path / "d.txt", ArrayPairSource(pairs), rect=world.rect,
                   options=RunOptions(retry=1, retry_delay_s=0.0, pipeline_depth=3), sleep=_no_sleep)
    seen = []
    summary = mode.run(on_cycle=lambda r: seen.append((r.cycle, str(r.report.status), r.report.data_cycle)))
    assert seen == [(1, "ok", 1), (2, "ok", 2), (3, "stale", 2), (4, "ok", 4), (5, "ok", 5), (6, "stale", 5)]
    assert summary.reason == "source-ended" and summary.good_cycles == 4


def test_latency_is_trigger_to_file(world, tmp_path):
    mode = _mode(world, tmp_path / "d.txt", [(world.left, world.right)] * 3)
    results = []
    mode.run(lines_trigger(["\n"] * 3), on_cycle=results.append)
    for r in results:
        t = r.timings_ms
        assert t["latency"] >= t["cycle"] >= t["acquire"] + t["rectify"] + t["match"] + t["depth"] + t["sectors"]
        assert "health" not in t  # never in a cycle


def test_triggers(world, tmp_path):
    assert list(lines_trigger(["go\n", "\n", " QUIT \n", "never\n"])) == ["go", ""]
    assert list(lines_trigger(_io.StringIO("a\nb\n"))) == ["a", "b"]
    mode = _mode(world, tmp_path / "d.txt", [(world.left, world.right)] * 5)
    summary = mode.run(lines_trigger(["\n", "\n", "quit\n"]))
    assert summary.cycles == 2 and summary.reason == "trigger-ended" and summary.exit_code == 0

    class Clock:
        def __init__(self):
            self.t = 0.0

        def __call__(self):
            return self.t

        def sleep(self, s):
            self.t += s

    clock = Clock()
    ticks = period_trigger(1.0, clock=clock, sleep=clock.sleep)
    seen = []
    for work_s in (0.3, 0.3, 2.5, 0.2, 0.0):
        seen.append((next(ticks), round(clock.t, 9)))
        clock.t += work_s
    # on the grid, never drifting; the overrun of tick 2 skips ticks 3 and 4
    assert seen == [(0, 0.0), (1, 1.0), (2, 2.0), (5, 5.0), (6, 6.0)]


def test_ctrl_c_stops_cleanly_and_marks_the_file_stopped(world, tmp_path):
    out = tmp_path / "d.txt"
    summary = _mode(world, out, [(world.left, world.right), KeyboardInterrupt()], pipeline_depth=1).run()
    assert summary.exit_code == 130 and summary.reason == "interrupted" and "stopped by SIGINT" in summary.message
    report = read_distances(out)
    assert report.status is Status.STOPPED and "SIGINT" in report.detail
    assert report.data_cycle == 1 and any(s.known for s in report.sectors)  # the last distances, marked stopped
    # read ahead: the interrupt comes while cycle 1 is measured; the file says stopped either way
    summary = _mode(world, out, [(world.left, world.right), KeyboardInterrupt()]).run()
    report = read_distances(out)
    assert summary.exit_code == 130 and report.status is Status.STOPPED and report.data_cycle in (None, 1)


def test_time_cycles_for_benchmarks(world, tmp_path):
    timings = time_cycles(world.rig, [(world.left, world.right)], tmp_path / "d.txt", n_cycles=3, rect=world.rect)
    assert len(timings) == 3 and all(t["cycle"] > 0 for t in timings)
    assert all(t["cycle"] < 5000 for t in timings)  # the mission's 5 s at 320x240 (by far)
    with pytest.raises(InputError, match="no pairs"):
        time_cycles(world.rig, [], tmp_path / "d.txt")


def test_option_parsers():
    assert parse_range("1m..10m") == (1.0, 10.0)
    assert parse_range("50cm .. 8m") == pytest.approx((0.5, 8.0))
    assert parse_rows("0.3..0.9") == (0.3, 0.9)
    assert parse_period("0.5s") == 0.5 and parse_period("200ms") == pytest.approx(0.2)
    for bad in ("10m..1m", "1..10", "1m", "1m..", "a..b"):
        with pytest.raises(InputError):
            parse_range(bad)
    for bad in ("0.9..0.3", "0..1.5", "x..1"):
        with pytest.raises(InputError):
            parse_rows(bad)
    for bad in ("5", "0s", "1min", ""):
        with pytest.raises(InputError):
            parse_period(bad)


# =========================================================================================
# epipolar run
# =========================================================================================
def test_cli_once(world, tmp_path, capsys):
    assert _run(world, tmp_path, "--once", "--rows", "0.2..0.9", "--sectors", "5") == 0
    out = capsys.readouterr().out
    assert out.count("cycle ") == 1 and "cycle 1 " in out and " ok " in out and "nearest 3.0" in out
    assert "done: 1 cycle" in out
    report = read_distances(tmp_path / "d.txt")
    assert report.status is Status.OK and len(report.sectors) == 5 and report.rows == (0.2, 0.9)
    assert report.rig == str(world.rig_path) and report.health == "not checked"
    assert report.nearest.distance_m == pytest.approx(PLANE_M, rel=0.02)


def test_cli_folder_ends_normally_with_jsonl_and_pictures(world, tmp_path, capsys):
    show = tmp_path / "show"
    assert _run(world, tmp_path, "--jsonl", str(tmp_path / "d.jsonl"), "--show", "edges", "--show", "disparity",
                "--show", "distance", "--show-dir", str(show), "-q") == 0
    out = capsys.readouterr().out
    assert "cycle " not in out and "source ended after 3 cycles" in out
    assert read_distances(tmp_path / "d.txt").status is Status.STALE
    lines = [json.loads(line) for line in (tmp_path / "d.jsonl").read_text().splitlines()]
    assert [d["status"] for d in lines] == ["ok", "ok", "ok", "stale"]
    assert all(len(d["sectors"]) == 9 for d in lines)
    for name in ("edges", "disparity", "distance"):
        image = cv2.imread(str(show / f"{name}.png"))
        assert image is not None and image.shape[0] == SIZE.height
    assert sorted(p.name for p in show.iterdir()) == ["disparity.png", "distance.png", "edges.png"]


def test_cli_stdin_trigger(world, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(sys, "stdin", _io.StringIO("go\ngo\nquit\ngo\n"))
    assert _run(world, tmp_path, "--trigger", "stdin") == 0
    out = capsys.readouterr().out
    assert out.count("cycle ") == 2 and "the trigger ended after 2 cycles" in out
    monkeypatch.setattr(sys, "stdin", _io.StringIO(""))  # end of input at once: nothing measured, a clean end
    assert _run(world, tmp_path, "--trigger", "stdin") == 0
    assert read_distances(tmp_path / "d.txt").status is Status.NO_DATA


def test_cli_every_keeps_a_period(world, tmp_path, capsys, monkeypatch):
    # the CLI hands the period to the trigger, and the trigger waits on its grid: checked on a
    # clock of our own, not the wall clock (a busy machine must not make this pass or fail)
    import epipolar.cli.run as cli_run

    periods, slept = [], []
    clock = {"t": 0.0}

    def sleep(s):
        slept.append(s)
        clock["t"] += s

    def trigger(period_s):
        periods.append(period_s)
        return period_trigger(period_s, clock=lambda: clock["t"], sleep=sleep)

    monkeypatch.setattr(cli_run, "period_trigger", trigger)
    assert _run(world, tmp_path, "--every", "60ms", "--max-cycles", "3") == 0
    assert periods == [pytest.approx(0.06)]
    assert len(slept) == 2 and sum(slept) == pytest.approx(0.12)  # ticks 1 and 2 wait for the grid
    out = capsys.readouterr().out
    assert out.count("cycle ") == 3 and "done: 3 cycles" in out


def test_cli_side_by_side_and_video(world, tmp_path, capsys):
    sbs = tmp_path / "sbs"
    sbs.mkdir()
    cv2.imwrite(str(sbs / "pair_000.png"), np.hstack([world.left, world.right]))
    assert main(["run", "--rig", str(world.rig_path), "--sbs", str(sbs), "-o", str(tmp_path / "d.txt"), "--no-health",
                 "--once"]) == 0
    assert read_distances(tmp_path / "d.txt").nearest.distance_m == pytest.approx(PLANE_M, rel=0.03)
    videos = []
    for side, image in (("left", world.left), ("right", world.right)):
        path = tmp_path / f"{side}.avi"
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, SIZE.cv, False)
        if not writer.isOpened():
            pytest.skip("this OpenCV cannot write MJPG video")
        for _ in range(2):
            writer.write(image)
        writer.release()
        videos.append(str(path))
    capsys.readouterr()
    assert main(["run", "--rig", str(world.rig_path), videos[0], videos[1], "-o", str(tmp_path / "v.txt"), "--no-health"]) == 0
    out = capsys.readouterr().out
    assert out.count(" ok ") == 2 and "source ended after 2 cycles" in out
    assert read_distances(tmp_path / "v.txt").status is Status.STALE


def test_cli_unreadable_image_after_a_good_cycle(world, tmp_path, capsys):
    for side in ("left", "right"):
        (tmp_path / side).mkdir()
        cv2.imwrite(str(tmp_path / side / "000.png"), getattr(world, side))
        (tmp_path / side / "001.png").write_bytes(b"\x89PNG broken")
        cv2.imwrite(str(tmp_path / side / "002.png"), getattr(world, side))
    args = ["run", "--rig", str(world.rig_path), str(tmp_path / "left"), str(tmp_path / "right"), "-o",
            str(tmp_path / "d.txt"), "--no-health"]
    assert main(args) == 3
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err and "stopped after 2 cycles" in captured.err
    report = read_distances(tmp_path / "d.txt")
    assert report.status is Status.STALE and report.data_cycle == 1 and "001.png" in report.detail
    assert main([*args, "--retry", "1", "--retry-delay", "1ms"]) == 0  # skips the bad pair, measures the next
    assert read_distances(tmp_path / "d.txt").data_cycle == 3


def test_cli_bad_source_from_the_start(world, tmp_path, capsys):
    args = ["run", "--rig", str(world.rig_path), "-o", str(tmp_path / "d.txt"), "--no-health"]
    assert main([*args, "--left", str(tmp_path / "nothing"), "--right", str(tmp_path / "nothing2")]) == 3
    err = capsys.readouterr().err
    assert "no such file or folder" in err and "Traceback" not in err
    assert read_distances(tmp_path / "d.txt").status is Status.NO_DATA
    big = tmp_path / "big"
    big.mkdir()
    for side in ("left", "right"):
        cv2.imwrite(str(big / f"{side}_000.png"), cv2.resize(getattr(world, side), (640, 480)))
    assert main([*args, "--left", str(big / "left_*.png"), "--right", str(big / "right_*.png")]) == 3
    report = read_distances(tmp_path / "d.txt")
    assert report.status is Status.NO_DATA and "640x480 but the rig's left camera is 320x240" in report.detail


def test_cli_errors(world, tmp_path, capsys):
    base = ["run", "-o", str(tmp_path / "d.txt"), str(world.root / "left"), str(world.root / "right"), "--no-health"]
    assert main([*base, "--rig", str(tmp_path / "missing.json")]) == 1
    assert "error:" in capsys.readouterr().err
    rig = ["--rig", str(world.rig_path)]
    for extra, needle in (
        (["--range", "10m..1m"], "near < far"),
        (["--range", "1..10"], "no unit"),
        (["--rows", "0.9..0.3"], "rows"),
        (["--rows", "top..bottom"], "rows"),
        (["--interval", "5"], "unit"),
        (["--interval", "1s", "--trigger", "stdin"], "not both"),
        (["--once", "--max-cycles", "3"], "--once"),
        (["--show-dir", str(tmp_path)], "--show"),
        (["--sbs"], "with --sbs give one side-by-side source and no RIGHT"),
    ):
        assert main([*base, *rig, *extra]) == 2, extra
        assert needle in capsys.readouterr().err, extra
    assert main(["run", *rig, "-o", str(tmp_path / "d.txt"), str(world.root / "left")]) == 2
    assert "give LEFT RIGHT (two sources)" in capsys.readouterr().err
    # a near limit the image cannot search: an error before the run, in plain words
    assert main([*base, *rig, "--range", "5cm..10m"]) == 1
    assert "error:" in capsys.readouterr().err
    assert main(["run", "--help"]) == 0
    assert "Examples:" in capsys.readouterr().out


def test_a_rig_without_parallax_is_refused_before_the_run(world, tmp_path, capsys):
    """A rig of two copies of one camera (what calibrating the same images on both sides gives)
    wrote 0.000 m sectors with status ok; now the run does not start and no file is written."""
    twin = StereoRig(world.rig.left, world.rig.left, Pose(np.eye(3), [-2e-9, 0.0, 0.0]))
    save_rig(tmp_path / "twin.json", twin)
    with pytest.raises(InputError, match="cannot measure depth"):
        RunMode(twin, tmp_path / "d.txt", ArrayPairSource([(world.left, world.left)]), options=RunOptions(),
                rig_path="twin.json", sleep=_no_sleep)
    assert main(["run", "--rig", str(tmp_path / "twin.json"), str(world.root / "left"), str(world.root / "left"),
                 "-o", str(tmp_path / "d.txt"), "--no-health", "--once"]) == 1
    assert "cannot measure depth" in capsys.readouterr().err
    assert not (tmp_path / "d.txt").exists()


def test_cli_with_the_real_health_monitor(world, tmp_path, capsys):
    pytest.importorskip("epipolar.health")
    args = ["run", str(world.root / "left"), str(world.root / "right"), "-o", str(tmp_path / "d.txt"), "--once"]
    assert main([*args, "--rig", str(world.rig_path)]) == 0
    assert read_distances(tmp_path / "d.txt").status is Status.OK
    # the right camera pitched by 0.6 degrees since calibration: rows no longer match (about 2.5 px)
    rig = world.rig
    pitch = rotation_about((1.0, 0.0, 0.0), math.radians(0.6))
    moved = StereoRig(rig.left, rig.right, Pose(pitch @ rig.right_from_left.R, pitch @ rig.right_from_left.t))
    save_rig(tmp_path / "moved.json", moved)
    assert main([*args, "--rig", str(tmp_path / "moved.json")]) == 0
    report = read_distances(tmp_path / "d.txt")
    assert report.status is Status.CALIBRATION_SUSPECT and "vertical" in report.detail
    assert "calibration-suspect" in capsys.readouterr().err


def test_stream_pairs_come_from_the_capture_layer(tmp_path):
    """Two videos are read in step by the capture layer's StereoSource: offsets are recorded,
    and a camera index that does not exist says which ones do."""
    from epipolar.sources.stereo import StereoSource, open_pairs

    rng = np.random.default_rng(3)
    frames = [rng.integers(0, 255, (48, 64, 3), dtype=np.uint8) for _ in range(3)]
    for name in ("l", "r"):
        writer = cv2.VideoWriter(str(tmp_path / f"{name}.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
        for f in frames:
            writer.write(f)
        writer.release()
    reader = open_pairs(str(tmp_path / "l.avi"), str(tmp_path / "r.avi"))
    assert isinstance(reader, StereoSource)
    pairs = [reader.read() for _ in range(3)]
    assert all(p is not None and p.left.shape == (48, 64) for p in pairs)
    assert reader.read() is None and reader.offset_summary()["pairs"] == 3
    reader.close()
    with pytest.raises(InputError, match="cameras that open"):
        open_pairs("97", "98")


def test_pair_work_is_one_function_of_a_pair_and_pipelined_keeps_the_order(world, tmp_path):
    """What a batch run reuses: PairWork on one pair (with the health figures on request), and
    pipelined() over a recording, results in order, a bad pair in its place."""
    from epipolar.apps.pipeline import PairWork, pipelined
    from epipolar.sources.stereo import FramePair

    work = PairWork(world.rig, world.rect, near_m=1.0, far_m=10.0, n_sectors=5)
    m = work(FramePair.of(world.left, world.right, index=0, name="one"), health=True)
    assert len(m.sectors) == 5 and m.health.n_consistent > 50 and m.health.left_px.shape[1] == 2
    assert set(m.times_ms) >= {"rectify", "match", "depth", "sectors", "health", "total"}
    nearest = min(s.distance_m for s in m.sectors if s.known)
    assert nearest == pytest.approx(PLANE_M, rel=0.03)
    small = np.zeros((10, 10), np.uint8)
    pairs = [(world.left, world.right), (small, small), (world.left, world.right)]
    seen = [(pair.name if pair else None, result is not None, type(error).__name__ if error else None)
            for pair, result, error in pipelined(ArrayPairSource(pairs, name="rec"), work, depth=2)]
    assert seen == [("rec #1", True, None), ("rec #2", False, "InputError"), ("rec #3", True, None)]
    with pytest.raises(InputError, match="the left image is 10x10"):
        work(FramePair.of(small, small, index=0, name="bad"))


# =========================================================================================
# Signals: the file says stopped (issue 16)
# =========================================================================================
@pytest.mark.parametrize("name, code", [("SIGTERM", 143), ("SIGHUP", 129), ("SIGINT", 130)])
def test_a_signal_marks_the_file_stopped_with_its_name_and_time(world, tmp_path, name, code):
    import signal

    out = tmp_path / "d.txt"
    jsonl = tmp_path / "d.jsonl"
    sig = getattr(signal, name)

    def ticks():
        yield 1  # one good cycle
        os.kill(os.getpid(), sig)  # then the navigation host stops the service
        yield 2

    def not_handled(signum, frame):  # what runs when the run does not handle the signal itself
        raise AssertionError(f"{name} was not handled by the run")

    before = datetime.now(UTC)
    previous = signal.signal(sig, not_handled) if name != "SIGINT" else None
    try:
        summary = _mode(world, out, [(world.left, world.right)] * 3, jsonl=str(jsonl)).run(ticks())
        if previous is not None:
            assert signal.getsignal(sig) is not_handled  # the run put the handler it found back
    finally:
        if previous is not None:
            signal.signal(sig, previous)
    report = read_distances(out)
    assert summary.exit_code == code and f"stopped by {name}" in summary.message
    assert report.status is Status.STOPPED and f"stopped by {name}" in report.detail
    assert report.time >= before - timedelta(milliseconds=1) and report.data_cycle == 1
    assert json.loads(jsonl.read_text().splitlines()[-1])["status"] == "stopped"


def test_cli_run_stopped_by_sigterm_says_so_in_the_file(world, tmp_path):
    import signal
    import subprocess

    out = tmp_path / "d.txt"
    proc = subprocess.Popen(
        [sys.executable, "-c", "import sys; from epipolar.cli import main; sys.exit(main())", "run", "--rig",
         str(world.rig_path), "--left", str(world.root / "left"), "--right", str(world.root / "right"), "--out",
         str(out), "--no-health", "--trigger", "stdin", "-q"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        proc.stdin.write("\n")
        proc.stdin.flush()
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if out.exists() and read_distances(out).cycle == 1:
                break
            time.sleep(0.1)
        assert read_distances(out).status is Status.OK
        proc.send_signal(signal.SIGTERM)  # while it waits for the next line
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    report = read_distances(out)
    assert proc.returncode == 143 and "stopped by SIGTERM" in err
    assert report.status is Status.STOPPED and "stopped by SIGTERM" in report.detail and report.data_cycle == 1
