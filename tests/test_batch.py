"""``epipolar batch``: whole recordings in parallel, the same results as the single-pair commands.

One short synthetic drive (the depth strip scene swaying past a 320x240 rig, the right
camera pitched by 0.4 degrees from frame 4 on) is rendered once for the module; the
several-hundred-frame drive is in ``bench/batch.py``.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import socket

import numpy as np
import pytest
from numpy.testing import assert_allclose

from conftest import data_dir
from epipolar.apps.batch import BatchProgress, run_batch
from epipolar.apps.batch_exec import DaskExecutor, LocalExecutor
from epipolar.apps.batch_jobs import BatchJob, BatchSpec, SaveMode
from epipolar.calibration.health import HealthState
from epipolar.calibration.health_timeline import health_changes
from epipolar.cli import main
from epipolar.core.camera import ImageSize
from epipolar.core.errors import InputError
from epipolar.depth.disparity import DisparityOptions
from epipolar.depth.search_range import choose_range
from epipolar.depth.sectors import sector_distances
from epipolar.depth.stereo_depth import StereoDepth
from epipolar.io.frames_table import read_frames_columns, read_frames_table, read_manifest
from epipolar.io.rig_file import open_rig, save_rig
from epipolar.sources.images import read_image
from epipolar.sources.recording import open_recording
from epipolar.stereo.rectification import rectify_calibrated
from epipolar.synth.ball import render_ball_sequence
from epipolar.synth.cameras import demo_rig
from epipolar.synth.drive import render_drive

N_FRAMES = 8
KNOCK = 4
T0_NS, STEP_NS = 1_700_000_000 * 10**9, 100_000_000  # the files' modification times: 10 Hz


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    root = tmp_path_factory.mktemp("batch")
    rig = demo_rig(image_size=ImageSize(320, 240))
    save_rig(root / "rig.json", rig)
    drive = render_drive(rig, root / "drive", n_frames=N_FRAMES, knock_frame=KNOCK, knock_deg=0.4)
    for folder in (drive.left_dir, drive.right_dir):  # a 10 Hz camera's files: their times are the recording's
        for k, path in enumerate(sorted(folder.iterdir())):
            os.utime(path, ns=(T0_NS + k * STEP_NS, T0_NS + k * STEP_NS))
    return root, rig, drive


def _batch(args: list[str], capsys) -> tuple[int, dict]:
    code = main(["batch", *args, "--json"])
    out = capsys.readouterr()
    try:
        return code, json.loads(out.out)
    except json.JSONDecodeError:
        return code, {"err": out.err, "out": out.out}


def _args(world, out, job="depth", *extra):
    root, _rig, drive = world
    return [job, "--rig", str(root / "rig.json"), "--left", str(drive.left_dir), "--right", str(drive.right_dir),
            "-o", str(out), *extra]


@pytest.fixture(scope="module")
def local_run(world, tmp_path_factory):
    """The whole drive, local worker processes (the default executor), every file, a health check per pair."""
    out = tmp_path_factory.mktemp("local") / "out"
    assert main(["batch", *_args(world, out, "depth", "--save", "all", "--health-every", "1", "--workers", "2", "-q")]) == 0
    return out


@pytest.fixture(scope="module")
def cluster():
    """A Dask LocalCluster with two workers, in this process (threads), started and closed here."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, protocol="tcp",
                                  dashboard_address=":0") as c:
        yield c.scheduler_address


def _rows(out) -> list[dict]:
    return list(read_frames_table(out / "frames.csv"))


def _assert_same(a: dict, b: dict, *, skip=("compute_s",)) -> None:
    """Two rows hold the same words and exactly the same numbers (NaN for NaN)."""
    assert a.keys() == b.keys()
    for k in a:
        if k in skip:
            continue
        if isinstance(a[k], float) or isinstance(b[k], float):
            assert_allclose(a[k], b[k], rtol=0, atol=0, equal_nan=True, err_msg=k)
        else:
            assert a[k] == b[k], k


def _depth_engine(rig, rect, calibration) -> StereoDepth:
    """The engine of 'epipolar depth' without a range: a coarse pass per pair within 0.5..20 m."""
    rect = rectify_calibrated(rig) if rect is None else rect
    choice = choose_range(rect, DisparityOptions.preset(), default_m=(0.5, 20.0))
    near_m, far_m = choice.engine_range()
    return StereoDepth(rig, rect, options=choice.options, near_m=near_m, far_m=far_m, auto_range=choice.auto,
                       calibration=calibration)


def test_the_table_has_one_row_per_pair_with_units_in_the_column_names(local_run):
    rows = _rows(local_run)
    assert [r["frame"] for r in rows] == list(range(N_FRAMES))
    assert all(r["status"] == "ok" and r["reason"] == "" for r in rows)
    columns = set(rows[0])
    assert {"time_s", "measured_fraction", "nearest_m", "nearest_sigma_m", "sector3_m", "sector3_sigma_m",
            "vertical_px", "vertical_worst_px", "matches", "health_state", "rig_state"} <= columns
    # the recording's own times: these files hold no other than their modification times, 0.1 s apart
    assert_allclose([r["time_s"] for r in rows], np.arange(N_FRAMES) * 0.1, rtol=0, atol=1e-9)
    manifest = read_manifest(local_run / "batch.json")
    assert "modification times" in manifest["time_from"] and manifest["time_origin_unix_s"] == 1_700_000_000
    # The strips are at 1, 2, 4 and 8 m; the nearest obstacle is the 1 m strip (its horizontal range a little more).
    nearest = np.array([r["nearest_m"] for r in rows])
    assert np.all((nearest > 0.98) & (nearest < 1.1)) and np.all(np.array([r["nearest_sigma_m"] for r in rows]) > 0)
    manifest = read_manifest(local_run / "batch.json")
    assert manifest["state"] == "complete" and manifest["job"] == "depth" and manifest["computed"] == N_FRAMES


def test_per_pair_results_are_those_of_epipolar_depth_and_check(world, local_run, tmp_path, capsys):
    root, _rig, drive = world
    rows = _rows(local_run)
    setup = open_rig(root / "rig.json")
    rig, rect, calibration = setup.rig, setup.stored_rectification, setup.calibration
    engine = _depth_engine(rig, rect, calibration)
    for k in (0, 6):
        single = tmp_path / f"single{k}"
        assert main(["depth", "--rig", str(root / "rig.json"), str(drive.left_path(k)), str(drive.right_path(k)),
                     "-o", str(single)]) == 0
        batch = local_run / "frames" / f"{k:06d}"
        for name in ("depth.npy", "disparity.pfm", "measured.png", "depth.png", "cloud.ply", "disparity_color.png",
                     "depth_color.png"):
            assert (batch / name).read_bytes() == (single / name).read_bytes(), name
        a, b = (json.loads((f / "summary.json").read_text()) for f in (batch, single))
        assert {k_: v for k_, v in a.items() if k_ != "time_s"} == {k_: v for k_, v in b.items() if k_ != "time_s"}
        row = rows[k]
        assert round(row["measured_fraction"], 4) == b["measured_fraction"]
        assert round(row["depth_median_m"], 4) == b["depth_m"]["median"]
        depth = np.load(single / "depth.npy")
        assert_allclose(row["depth_median_m"], np.nanmedian(depth), rtol=0, atol=0)
        sectors = sector_distances(engine(read_image(drive.left_path(k), color=True).image,
                                          read_image(drive.right_path(k), color=True).image), sigma_fn=engine.sigma_at)
        for s in sectors:
            assert_allclose([row[f"sector{s.index}_m"], row[f"sector{s.index}_sigma_m"]], [s.distance_m, s.sigma_m],
                            rtol=0, atol=0, equal_nan=True)
        capsys.readouterr()
        main(["check", "--rig", str(root / "rig.json"), str(drive.left_path(k)), str(drive.right_path(k)), "--json"])
        check = json.loads(capsys.readouterr().out)
        assert row["health_state"] == check["status"]
        assert [round(row[c], 4) for c in ("vertical_px", "vertical_worst_px", "vertical_signed_px")] == [
            check["vertical_px"], check["worst_px"], check["signed_px"]]
        assert (row["matches"], row["matched_features"]) == (check["n_matches"], check["n_matched"])


def test_the_threshold_is_an_angle_or_pixels_as_in_epipolar_check(world, local_run, tmp_path, capsys):
    manifest = read_manifest(local_run / "batch.json")
    setup = open_rig(world[0] / "rig.json")
    rig, rect = setup.rig, setup.stored_rectification
    rect = rectify_calibrated(rig) if rect is None else rect
    assert manifest["threshold_deg"] == 0.1
    assert_allclose(manifest["threshold_px"], abs(rect.P1[1, 1]) * np.tan(np.radians(0.1)), rtol=1e-9)
    code, summary = _batch([*_args(world, tmp_path / "px", "check", "--max-frames", "2", "--threshold", "2px")],
                           capsys)
    assert code == 0
    manifest = read_manifest(tmp_path / "px" / "batch.json")
    assert manifest["threshold_px"] == 2.0 and manifest["threshold_deg"] is None
    code, summary = _batch([*_args(world, tmp_path / "bare", "check", "--threshold", "2")], capsys)
    assert code == 2 and "unit" in summary["err"]


def test_the_timeline_flags_the_knock_within_five_frames_and_never_before(local_run):
    c = read_frames_columns(local_run / "frames.csv", ["frame", "time_s", "health_state", "rig_state"])
    # Per pair: a 0.4 degree pitch at f = 250 px moves the rows by about 1.7 px, over the default
    # 0.1 degree threshold (0.44 px at that focal length).
    assert list(c["health_state"][:KNOCK]) == ["ok"] * KNOCK
    changes = health_changes(c["frame"].astype(int), c["time_s"], c["health_state"])
    assert len(changes) == 1
    change = changes[0]
    assert change.after is HealthState.SUSPECT and KNOCK <= change.frame <= KNOCK + 5
    assert change.confirmed_frame <= KNOCK + 5
    assert "calibration-suspect" not in set(c["rig_state"][:KNOCK])
    assert c["rig_state"][-1] == "calibration-suspect"
    page = (local_run / "timeline.html").read_text()
    assert "data:image/png;base64," in page and f"<td>{change.frame}</td>" in page
    manifest = read_manifest(local_run / "batch.json")
    assert manifest["health_changes"][0]["frame"] == change.frame


def test_a_dask_local_cluster_gives_the_same_rows(world, local_run, cluster, tmp_path, capsys):
    out = tmp_path / "dask"
    code, summary = _batch(_args(world, out, "depth", "--save", "all", "--health-every", "1", "--max-frames", "3",
                                 "--scheduler", cluster), capsys)
    assert code == 0, summary
    assert summary["executor"] == f"Dask scheduler {cluster}" and summary["workers"] == 2
    local = _rows(local_run)[:3]
    for a, b in zip(_rows(out), local, strict=True):
        _assert_same(a, b)
    assert (out / "frames" / "000002" / "depth.npy").read_bytes() == (
        local_run / "frames" / "000002" / "depth.npy").read_bytes()


def test_the_scheduler_address_comes_from_the_environment(world, cluster, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", cluster)
    fast = ["--no-health", "--save", "none", "--max-frames", "2"]
    code, summary = _batch(_args(world, tmp_path / "env", "depth", *fast), capsys)
    assert code == 0 and summary["executor"].startswith("Dask scheduler")
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", "not-an-address")  # read only when no --scheduler is given
    code, summary = _batch(_args(world, tmp_path / "other", "depth", *fast, "--scheduler", cluster), capsys)
    assert code == 0 and summary["executor"] == f"Dask scheduler {cluster}"


def test_resume_computes_only_the_missing_pairs(world, cluster, tmp_path, capsys):
    out = tmp_path / "resume"
    fast = ["--no-health", "--scheduler", cluster]
    code, first = _batch(_args(world, out, "depth", *fast, "--max-frames", "4"), capsys)
    assert code == 0 and first["recordings"][0]["computed"] == 4 and first["recordings"][0]["rows"] == 4
    stamps = {k: (out / "frames" / f"{k:06d}" / "depth.png").stat().st_mtime_ns for k in range(4)}
    code, second = _batch(_args(world, out, "depth", *fast), capsys)
    assert code == 0
    assert (second["recordings"][0]["computed"], second["recordings"][0]["skipped"]) == (N_FRAMES - 4, 4)
    assert {k: (out / "frames" / f"{k:06d}" / "depth.png").stat().st_mtime_ns for k in range(4)} == stamps
    assert len(_rows(out)) == N_FRAMES
    (out / "frames" / "000002" / "depth.png").unlink()  # an output gone: that pair only
    code, third = _batch(_args(world, out, "depth", *fast), capsys)
    assert (third["recordings"][0]["computed"], third["recordings"][0]["skipped"]) == (1, N_FRAMES - 1)
    code, fourth = _batch(_args(world, out, "depth", *fast, "--range", "1m..12m"), capsys)  # other options: all
    assert fourth["recordings"][0]["computed"] == N_FRAMES


def test_an_interrupted_batch_continues(world, tmp_path):
    root, _rig, drive = world
    rec = open_recording(drive.left_dir, drive.right_dir)
    rig_path = root / "rig.json"
    spec = BatchSpec(job=BatchJob.DEPTH, rig_path=str(rig_path), rig_sha1=hashlib.sha1(rig_path.read_bytes()).hexdigest(),
                     health_every=0, save=SaveMode.NONE, near_m=0.5, far_m=20.0)
    seen: list[BatchProgress] = []

    def stop_after_two(progress: BatchProgress) -> None:
        seen.append(progress)
        if progress.computed >= 4:
            raise KeyboardInterrupt

    with LocalExecutor(1) as executor:
        with pytest.raises(KeyboardInterrupt):
            run_batch([rec], spec, tmp_path / "out", executor=executor, chunk_frames=2, max_in_flight=1,
                      on_progress=stop_after_two)
        assert seen[-1].computed == 4 and seen[-1].total == N_FRAMES and seen[-1].workers == 1
        assert seen[-1].frames_per_s > 0
        assert read_manifest(tmp_path / "out" / "batch.json")["state"] == "interrupted"
        assert not (tmp_path / "out" / "frames.csv").exists()
        result = run_batch([rec], spec, tmp_path / "out", executor=executor, chunk_frames=2)
    assert (result.computed, result.skipped, result.failed) == (N_FRAMES - 4, 4, 0)


def test_a_failing_pair_is_recorded_and_the_batch_goes_on(world, cluster, tmp_path, capsys):
    root, _rig, drive = world
    left, right = tmp_path / "left", tmp_path / "right"
    shutil.copytree(drive.left_dir, left)
    shutil.copytree(drive.right_dir, right)
    (right / "right_000003.png").write_bytes(b"not a png at all")
    args = ["depth", "--rig", str(root / "rig.json"), "--left", str(left), "--right", str(right), "-o",
            str(tmp_path / "out"), "--scheduler", cluster, "--max-frames", "5", "--no-health"]
    code, summary = _batch(args, capsys)
    assert code == 3
    rec = summary["recordings"][0]
    assert rec["failed"] == 1 and rec["failures"][0][0] == 3 and "not an image" in rec["failures"][0][1]
    rows = _rows(tmp_path / "out")
    assert [r["status"] for r in rows] == ["ok", "ok", "ok", "failed", "ok"]
    assert "right_000003.png" in rows[3]["reason"] and np.isnan(rows[3]["measured_fraction"])
    code, again = _batch(args, capsys)  # a failed pair is tried again, the others are not
    assert code == 3 and (again["recordings"][0]["computed"], again["recordings"][0]["skipped"]) == (1, 4)
    shutil.copy(drive.right_path(3), right / "right_000003.png")
    code, fixed = _batch(args, capsys)
    assert code == 0 and fixed["recordings"][0]["failed"] == 0 and fixed["recordings"][0]["computed"] == 1


def _video(path, frames, fourcc="MJPG"):
    import cv2

    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), 30, (w, h))
    assert writer.isOpened()
    for f in frames:
        writer.write(f)
    writer.release()
    return path


def test_a_side_by_side_video_is_read_by_the_workers_in_chunks(world, cluster, tmp_path, capsys):
    root, _rig, drive = world
    frames = [np.hstack([read_image(drive.left_path(k), color=True).image,
                         read_image(drive.right_path(k), color=True).image]) for k in range(6)]
    video = _video(tmp_path / "sbs.avi", frames)
    out = tmp_path / "video"
    code, summary = _batch(["depth", "--rig", str(root / "rig.json"), "--sbs", str(video), "-o", str(out),
                            "--scheduler", cluster, "--no-health", "--chunk", "4", "--save", "none"], capsys)
    assert code == 0 and summary["recordings"][0]["rows"] == 6
    rows = _rows(out)
    assert rows[5]["left"] == f"{video}#5:left"
    # Frame 5 as sequential reading of the video gives it (the second chunk starts with a seek to frame 4).
    import cv2

    cap = cv2.VideoCapture(str(video))
    for _ in range(6):
        ok, image = cap.read()
    cap.release()
    setup = open_rig(root / "rig.json")
    rig, rect, calibration = setup.rig, setup.stored_rectification, setup.calibration
    engine = _depth_engine(rig, rect, calibration)
    frame = engine(image[:, :320], image[:, 320:])
    assert rows[5]["measured_fraction"] == frame.disparity.measured_fraction
    assert_allclose(rows[5]["time_s"], 5 / 30.0, rtol=1e-9)  # the video's 30 fps


def test_a_list_of_recordings_gets_a_folder_each(world, cluster, tmp_path, capsys):
    root, _rig, drive = world
    for name in ("day1", "day2"):
        (tmp_path / name).mkdir()
        shutil.copytree(drive.left_dir, tmp_path / name / "left")
        shutil.copytree(drive.right_dir, tmp_path / name / "right")
    listing = tmp_path / "drives.txt"
    listing.write_text("# two drives\nday1/left day1/right\n\n'day2/left' day2/right  # the second\n")
    code, summary = _batch(["depth", "--rig", str(root / "rig.json"), "--list", str(listing), "-o",
                            str(tmp_path / "all"), "--scheduler", cluster, "--max-frames", "2", "--no-health"], capsys)
    assert code == 0, summary
    assert [r["rows"] for r in summary["recordings"]] == [2, 2]
    assert (tmp_path / "all" / "day1" / "frames.csv").is_file() and (tmp_path / "all" / "day2" / "timeline.html").is_file()
    assert read_manifest(tmp_path / "all" / "batch.json")["job"] == "list"


def test_batch_track_gives_what_epipolar_track_gives(tmp_path, cluster, capsys):
    rig = demo_rig(image_size=ImageSize(320, 240), baseline_m=0.4)
    seq = render_ball_sequence(rig, n_frames=12, seed=5, hidden_left=(5,), out_dir=tmp_path / "frames")
    for side in ("left", "right"):
        (tmp_path / side).mkdir()
        for p in seq.folder.glob(f"{side}_*.png"):
            p.rename(tmp_path / side / p.name)
    save_rig(tmp_path / "rig.json", rig)
    src = ["--rig", str(tmp_path / "rig.json"), "--left", str(tmp_path / "left"), "--right", str(tmp_path / "right")]
    assert main(["track", *src, "--color", "red", "--jsonl", str(tmp_path / "t.jsonl"), "-q"]) == 0
    single = [json.loads(line) for line in (tmp_path / "t.jsonl").read_text().splitlines()]
    code, _ = _batch(["track", *src, "--color", "red", "-o", str(tmp_path / "whole"), "--scheduler", cluster,
                      "--no-health"], capsys)
    assert code == 0
    rows = _rows(tmp_path / "whole")
    assert [r["track_state"] for r in rows] == [p["state"] for p in single]
    assert rows[5]["track_state"] == "lost"
    for r, p in zip(rows, single, strict=True):
        assert_allclose([r["x_m"], r["y_m"], r["z_m"], r["sigma_m"], r["epipolar_px"]],
                        [np.nan if p[k] is None else p[k] for k in ("x_m", "y_m", "z_m", "sigma_m", "epipolar_px")],
                        rtol=0, atol=0, equal_nan=True)
        assert r["track_detail"] == p["detail"] and r["time_s"] == p["time_s"]
    code, _ = _batch(["track", *src, "--color", "red", "-o", str(tmp_path / "segments"), "--scheduler", cluster,
                      "--no-health", "--segment", "6"], capsys)
    segmented = _rows(tmp_path / "segments")
    assert [r["track_segment"] for r in segmented] == [0] * 6 + [1] * 6
    assert [r["x_m"] for r in segmented[:5]] == [r["x_m"] for r in rows[:5]]  # the first segment is the same
    k = next(i for i in range(6, 12) if rows[i]["track_state"] == segmented[i]["track_state"] == "tracked")
    assert segmented[k]["sigma_m"] > rows[k]["sigma_m"]  # a fresh filter knows less than one that ran since frame 0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize(("case", "words"), [
    ("unequal", "left has 8 images, right 7"),
    ("not a video", "cannot be opened"),
    ("missing", "no such file or folder"),
    ("out is input", "is an input of the batch"),
    ("out inside input", "lies inside the input folder"),
    ("not a batch folder", "is not empty and no batch wrote it"),
    ("camera", "names a camera device, not a recording"),
    ("video and images", "is a video but"),
    ("bad address", "expected a Dask scheduler address such as tcp://HOST:PORT"),
    ("no scheduler", "cannot reach the Dask scheduler at tcp://127.0.0.1:"),
    ("bad list", "line 2: expected LEFT RIGHT or one side-by-side source, got 3 paths"),
])
def test_bad_input_is_one_clear_line(world, tmp_path, capsys, case, words):
    root, _rig, drive = world
    left, right, out, extra = str(drive.left_dir), str(drive.right_dir), str(tmp_path / "out"), []
    if case == "unequal":
        shutil.copytree(drive.right_dir, tmp_path / "r")
        (tmp_path / "r" / "right_000007.png").unlink()
        right = str(tmp_path / "r")
        words = "left has 8 images, right 7: no right image for number 000007"
    elif case == "not a video":
        (tmp_path / "a.mp4").write_bytes(b"\x00" * 100)
        (tmp_path / "b.mp4").write_bytes(b"\x00" * 100)
        left, right = str(tmp_path / "a.mp4"), str(tmp_path / "b.mp4")
    elif case == "missing":
        left = str(tmp_path / "nowhere")
    elif case == "out is input":
        out = left
    elif case == "out inside input":
        out = str(drive.left_dir / "out")
    elif case == "not a batch folder":
        (tmp_path / "out").mkdir()
        (tmp_path / "out" / "notes.txt").write_text("mine")
    elif case == "camera":
        left = "0"
    elif case == "video and images":
        _video(tmp_path / "l.avi", [np.zeros((240, 320, 3), np.uint8)])
        left = str(tmp_path / "l.avi")
    elif case == "bad address":
        extra = ["--scheduler", "localhost:8786"]
    elif case == "no scheduler":
        extra = ["--scheduler", f"tcp://127.0.0.1:{_free_port()}", "--timeout", "1"]
    if case == "bad list":
        (tmp_path / "list.txt").write_text("a b\na b c\n")
        args = ["check", "--rig", str(root / "rig.json"), "--list", str(tmp_path / "list.txt"), "-o", out]
    else:
        args = ["check", "--rig", str(root / "rig.json"), left, right, "-o", out, *extra]
    code = main(["batch", *args])
    err = capsys.readouterr().err
    assert code == 1, err
    assert err.startswith("error: ") and err.count("\n") == 1 and words in err, err
    if case == "not a batch folder":
        assert (tmp_path / "out" / "notes.txt").read_text() == "mine"


def test_usage_errors_and_a_folder_of_another_job(world, local_run, tmp_path, capsys):
    root, _rig, drive = world
    base = ["--rig", str(root / "rig.json"), "-o", str(tmp_path / "x")]
    assert main(["batch", "check", *base, "--left", str(drive.left_dir)]) == 2
    assert main(["batch", "check", *base, "--sbs", "a", "b", "c"]) == 2
    assert main(["batch", "check", *base, str(drive.left_dir), str(drive.right_dir), "--workers", "2", "--scheduler",
                 "tcp://127.0.0.1:1"]) == 2
    capsys.readouterr()
    code = main(["batch", "check", "--rig", str(root / "rig.json"), str(drive.left_dir), str(drive.right_dir), "-o",
                 str(local_run)])
    assert code == 1 and "holds a 'batch depth' run; give another folder for 'batch check'" in capsys.readouterr().err


def test_the_timeline_page_is_drawn_again_from_the_table(local_run, tmp_path, capsys):
    assert main(["report", str(local_run / "frames.csv"), "-o", str(tmp_path / "t.html")]) == 0
    page = (tmp_path / "t.html").read_text()
    assert "Health changes" in page and "calibration-suspect" in page and "data:image/png" in page


@pytest.mark.realdata
def test_the_kitti_frames_run_end_to_end(tmp_path, capsys):
    kitti = data_dir("kitti_odometry_stereo_chenjiahao")
    assert main(["import-rig", "--format", "kitti", str(kitti / "calib.txt"), "--image-size", "1241x376", "-o",
                 str(tmp_path / "rig.json")]) == 0
    capsys.readouterr()
    code, summary = _batch(["depth", "--rig", str(tmp_path / "rig.json"), "--left", str(kitti / "image_2"), "--right",
                            str(kitti / "image_3"), "-o", str(tmp_path / "out"), "--range", "3m..60m",
                            "--health-every", "1", "--max-frames", "2", "--workers", "2"], capsys)
    assert code == 0, summary
    rows = _rows(tmp_path / "out")
    assert len(rows) == 2 and all(r["status"] == "ok" for r in rows)
    # the data set's own times (times.txt, about 10 Hz), not an invented 1/30 s
    assert summary["recordings"][0]["time_from"].startswith("KITTI times.txt")
    assert rows[1]["time_s"] == pytest.approx(0.1036117, abs=1e-9)
    assert "times from" in (tmp_path / "out" / "timeline.html").read_text()
    # A street scene: parked cars and walls a few metres to tens of metres away, most pixels measured, and the
    # rectified (imported) rig healthy.
    assert all(0.3 < r["measured_fraction"] <= 1 and 2 < r["nearest_m"] < 30 for r in rows)
    assert all(r["health_state"] == "ok" and r["vertical_px"] < 0.5 for r in rows)


def test_the_dask_executor_refuses_a_scheduler_without_workers():
    distributed = pytest.importorskip("distributed")
    with (distributed.LocalCluster(n_workers=0, processes=False, protocol="tcp", dashboard_address=":0") as c,
          pytest.raises(InputError, match="has no worker")):
        DaskExecutor(c.scheduler_address, timeout_s=0.5)


def test_recordings_of_a_list_get_distinct_folder_names(tmp_path):
    import cv2

    from epipolar.apps.batch import recording_folder_names

    recs = []
    for parent in ("a/day1", "b/day1", "c/run 2"):
        for side in ("left", "right"):
            (tmp_path / parent / side).mkdir(parents=True)
            cv2.imwrite(str(tmp_path / parent / side / f"{side}0.png"), np.zeros((4, 4), np.uint8))
        recs.append(open_recording(tmp_path / parent / "left", tmp_path / parent / "right"))
    assert recording_folder_names(recs) == ["day1-1", "day1-2", "run-2"]


def test_the_progress_bar_shows_pairs_per_second_and_workers(world, cluster, tmp_path, capsys, monkeypatch):
    import io

    from rich.console import Console

    import epipolar.cli.batch as batch_cli

    screen = io.StringIO()
    monkeypatch.setattr(batch_cli, "err_console", Console(file=screen, force_terminal=True, width=160))
    assert main(["batch", *_args(world, tmp_path / "bar", "depth", "--no-health", "--save", "none", "--max-frames",
                                 "4", "--chunk", "1", "--scheduler", cluster)]) == 0
    shown = screen.getvalue()
    assert "pairs/s" in shown and "2 workers" in shown and "4/4" in shown
    assert "4 pairs computed" in capsys.readouterr().out
