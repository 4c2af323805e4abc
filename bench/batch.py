"""Benchmark parts for ``epipolar batch``: scaling with workers, local processes against a Dask
LocalCluster, the knock on a several-hundred-frame synthetic drive, peak memory for a recording ten
times longer, the cost of seeking in videos, and the KITTI frames end to end.

Every batch runs as the command a user types (``python -m epipolar batch ...`` in a child process), so
worker start-up is in the times and the whole process tree is in the memory figures (its resident
set, sampled every 0.1 s with psutil). The machine is shared: each row gives the 1-minute load
average before and after it.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from epipolar.core.camera import ImageSize
from epipolar.io.rig_file import save_rig
from epipolar.synth.cameras import demo_rig
from epipolar.synth.drive import render_drive

REPO = Path(__file__).resolve().parents[1]

CACHE = REPO / "bench" / "out" / "batch"

DRIVE_FRAMES = 300

KNOCK_FRAME = 150


def _load() -> float:
    try:
        return os.getloadavg()[0]
    except OSError:
        return float("nan")


def _drive(n: int, knock: int | None) -> tuple[Path, Path, Path]:
    """A rendered drive (cached under bench/out/batch): rig file, left folder, right folder."""
    folder = CACHE / f"drive-{n}-{knock}"
    rig_path = CACHE / "rig.json"
    rig = demo_rig(image_size=ImageSize(320, 240))
    if not rig_path.is_file():
        save_rig(rig_path, rig)
    meta = folder / "drive.json"
    if not (meta.is_file() and json.loads(meta.read_text()).get("n_frames") == n):
        print(f"[bench] rendering a {n}-frame drive (cached in {folder}) ...", file=sys.stderr, flush=True)
        render_drive(rig, folder, n_frames=n, knock_frame=knock, knock_deg=0.4)
    return rig_path, folder / "left", folder / "right"


def _batch(args: list[str], *, env: dict | None = None) -> dict:
    """Run ``epipolar batch ARGS --json -q``: its summary, wall time, the peak memory and the CPU time of its
    process tree (the command and its workers; sampled every 0.1 s), and the load average before and after."""
    import psutil

    load0 = _load()
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "epipolar", "batch", *args, "--json", "-q"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env={**os.environ, **(env or {})})
    parent = psutil.Process(proc.pid)
    peak_tree = peak_one = 0
    cpu: dict[int, float] = {}  # the last CPU time seen of each process of the tree, seconds
    while proc.poll() is None:
        with contextlib.suppress(psutil.Error):
            rss = []
            for p in [parent, *parent.children(recursive=True)]:
                with contextlib.suppress(psutil.Error):
                    t = p.cpu_times()
                    cpu[p.pid] = t.user + t.system
                    rss.append(p.memory_info().rss)
            peak_tree, peak_one = max(peak_tree, sum(rss)), max([peak_one, *rss])
        time.sleep(0.1)
    out, err = proc.communicate()
    wall = time.perf_counter() - t0
    if proc.returncode not in (0, 3):
        raise RuntimeError(f"epipolar batch {' '.join(args)} failed ({proc.returncode}): {err[-2000:]}")
    summary = json.loads(out)
    summary.update(wall_s=wall, peak_tree_mb=peak_tree / 2**20, peak_one_mb=peak_one / 2**20, load=(load0, _load()),
                   returncode=proc.returncode, cpu_s=sum(cpu.values()), command_cpu_s=cpu.get(proc.pid, 0.0))
    return summary


def _fresh(path: Path) -> str:
    import shutil

    if path.exists():
        shutil.rmtree(path)
    return str(path)


def _loads(s: dict, num) -> str:
    return f"{num(s['load'][0], 1)} / {num(s['load'][1], 1)}"


def section_scaling(ctx, key: str, *, cmd, num, table, met) -> list[str]:
    """Pairs per second of ``batch depth`` (default options) with 1 and 2 local worker processes.

    The two are run in alternation, ``ctx.reps`` rounds, and each keeps its best round: on a shared
    machine a burst of someone else's work then lands on one round, not on one side.
    """
    rig, left, right = _drive(DRIVE_FRAMES, None)
    best: dict[int, dict] = {}
    rounds = []
    for r in range(ctx.reps):
        pair = {}
        for workers in (1, 2):
            s = _batch(["depth", "--rig", str(rig), str(left), str(right), "-o",
                        _fresh(ctx.tmp / f"scale{workers}"), "--workers", str(workers)])
            s["rate"] = s["recordings"][0]["computed"] / s["wall_s"]
            pair[workers] = s
            if workers not in best or s["rate"] > best[workers]["rate"]:
                best[workers] = s
        rounds.append(f"round {r + 1}: {pair[2]['rate'] / pair[1]['rate']:.2f}x (load {num(pair[1]['load'][0], 1)})")
    rows = [[str(w), str(s["recordings"][0]["computed"]), num(s["wall_s"], 1), num(s["rate"], 2),
             num(s["frames_per_s"], 2), num(s["cpu_s"], 1), num(s["command_cpu_s"], 1), _loads(s, num), cmd(key)]
            for w, s in sorted(best.items())]
    speedup = best[2]["rate"] / best[1]["rate"]
    own = best[2]["frames_per_s"] / best[1]["frames_per_s"]
    # On free cores: the command's own CPU time runs once, the workers' share the cores.
    one, two = best[1], best[2]
    free = (one["command_cpu_s"] + (one["cpu_s"] - one["command_cpu_s"])) / (
        two["command_cpu_s"] + (two["cpu_s"] - two["command_cpu_s"]) / 2)
    lines = ["### 11a. Scaling: pairs per second with 1 and 2 local worker processes", ""]
    lines += table(["workers", "pairs", "wall s (command)", "pairs/s (command)", "pairs/s (batch's own clock)",
                    "CPU s (all processes)", "CPU s (the command itself)", "load before / after", "command"], rows)
    lines += ["", f"Speed-up with 2 workers, best round of each: **{speedup:.2f}x** on the command's wall time "
                  f"({own:.2f}x on the batch's own clock, which leaves out starting Python); "
                  f"from the CPU times, two free cores would give {free:.2f}x (the command's own CPU time once, the "
                  "workers' shared by two; an estimate, not a measurement); "
                  f"target at least 1.7x: {met(speedup >= 1.7)}, on {os.cpu_count()} cores. Rounds: "
                  f"{'; '.join(rounds)}. The drive: {DRIVE_FRAMES} pairs at 320x240 (the depth strip scene swaying "
                  "past the demo rig); `epipolar batch depth` with its defaults (SGBM balanced, each pair searched "
                  "over what a coarse pass finds within 0.5..20 m as `epipolar depth` does, 9 sectors, "
                  "the health check on every 10th pair, depth.png per pair). The wall time includes starting the "
                  "worker processes. A load average above the core count means other work shared the cores, and "
                  f"the speed-up then measures the share this batch got, not what two free cores give.{_autogroup()}",
              ""]
    return lines


def _autogroup() -> str:
    """A note when the kernel shares the CPU between sessions rather than between processes."""
    try:
        on = Path("/proc/sys/kernel/sched_autogroup_enabled").read_text().strip() == "1"
    except OSError:
        return ""
    return (" This kernel shares the CPU between sessions (`sched_autogroup_enabled` = 1): while other sessions "
            "keep the cores busy, a batch gets its session's share, however many workers it starts.") if on else ""


def section_cluster(ctx, key: str, *, cmd, num, table, met) -> list[str]:
    """The same batch on 2 local worker processes and on a Dask LocalCluster of 2 worker processes."""
    from distributed import LocalCluster

    from epipolar.io.frames_table import read_frames_columns

    rig, left, right = _drive(DRIVE_FRAMES, None)
    base = ["depth", "--rig", str(rig), str(left), str(right)]
    runs = [("local worker processes (default)", _batch([*base, "-o", _fresh(ctx.tmp / "local"), "--workers", "2"]))]
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster:
        runs.append(("Dask LocalCluster, 2 worker processes", _batch([*base, "-o", _fresh(ctx.tmp / "dask"),
                                                                        "--scheduler", cluster.scheduler_address])))
    local_rate = runs[0][1]["recordings"][0]["computed"] / runs[0][1]["wall_s"]
    rows = []
    for name, s in runs:
        rate = s["recordings"][0]["computed"] / s["wall_s"]
        median_s = float(np.median(read_frames_columns(s["recordings"][0]["table"], ["compute_s"])["compute_s"]))
        rows.append([name, str(s["recordings"][0]["computed"]), num(s["wall_s"], 1), num(rate, 2),
                     f"{rate / local_rate:.2f}x", num(1000 * median_s, 0), _loads(s, num), cmd(key)])
    tables = [read_frames_columns(s["recordings"][0]["table"], ["measured_fraction", "nearest_m", "sector4_m",
                                                                 "vertical_px"]) for _, s in runs]
    same = all(all(np.array_equal(t[c], tables[0][c], equal_nan=True) for c in t) for t in tables)
    lines = ["### 11b. Local worker processes against a Dask LocalCluster, same batch", ""]
    lines += table(["executor", "pairs", "wall s", "pairs/s", "against local", "median ms per pair (worker)",
                    "load before / after", "command"], rows)
    lines += ["", f"Every row's results the same on every executor: {met(same)}. Each "
                  "cluster is started before the command (its start-up is not in the Dask times; the local workers' "
                  "is in theirs). The per-pair time is a wall time inside the worker: a Dask worker runs the task in a "
                  "thread beside its event loop, its profiler and its nanny's settings; on a machine this loaded the "
                  "causes of the difference could not be told apart.", ""]
    return lines


def section_drive(ctx, key: str, *, cmd, num, table, met) -> list[str]:
    """The right camera pitched by 0.4° from frame k on: when does the timeline flag it?"""
    from epipolar.calibration.health_timeline import health_changes
    from epipolar.io.frames_table import read_frames_columns

    rig, left, right = _drive(DRIVE_FRAMES, KNOCK_FRAME)
    out = ctx.tmp / "drive"
    s = _batch(["check", "--rig", str(rig), str(left), str(right), "-o", _fresh(out),
                "--workers", "2"])
    c = read_frames_columns(out / "frames.csv", ["frame", "time_s", "health_state", "vertical_px", "vertical_worst_px"])
    changes = health_changes(c["frame"].astype(int), c["time_s"], c["health_state"])
    before = [ch for ch in changes if ch.frame < KNOCK_FRAME]
    first = next((ch for ch in changes if ch.frame >= KNOCK_FRAME), None)
    ok = not before and first is not None and first.frame - KNOCK_FRAME <= 5
    pre, post = slice(0, KNOCK_FRAME), slice(KNOCK_FRAME, None)
    rows = [[str(DRIVE_FRAMES), str(KNOCK_FRAME), str(first.frame) if first else "never",
             str(first.confirmed_frame) if first else "–", str(len(before)),
             f"{num(float(np.nanmax(c['vertical_worst_px'][pre])), 2)} / "
             f"{num(float(np.nanmin(c['vertical_worst_px'][post])), 2)}",
             str(int(np.sum(c["health_state"][pre] != "ok"))), num(s["frames_per_s"], 2), met(ok), cmd(key)]]
    lines = ["### 11c. A knock on a several-hundred-frame drive: the timeline flags it within 5 frames, never before", ""]
    lines += table(["pairs", "knock at frame k", "change flagged at", "confirmed at", "changes before k",
                    "worst px: largest before k / smallest from k", "pairs before k not ok", "pairs/s", "met?",
                    "command"], rows)
    lines += ["", "`epipolar batch check` over the drive (2 workers): the right camera turned by 0.4° about its x axis "
                  f"from frame {KNOCK_FRAME} on, the rig file unchanged. A change is dated at the first of the 3 checks in "
                  "a row that confirmed it.", ""]
    return lines


def _sbs_video(path: Path, left: Path, right: Path, n: int, fourcc: str = "MJPG") -> Path:
    import cv2

    from epipolar.sources.images import collect_images

    lefts, rights = collect_images([left]), collect_images([right])
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), 30, (640, 240))
    frames = {}
    for k in range(n):
        i = k % len(lefts)
        if i not in frames:
            frames[i] = np.hstack([cv2.imread(str(lefts[i])), cv2.imread(str(rights[i]))])
        writer.write(frames[i])
        if len(frames) > 64:
            frames.pop(next(iter(frames)))
    writer.release()
    return path


def section_memory(ctx, key: str, *, cmd, num, table, met) -> list[str]:
    """Peak memory of a batch over a recording and over one ten times longer."""
    rig, left, right = _drive(DRIVE_FRAMES, None)
    rows, peaks = [], {}
    for n in (60, 600):
        video = _sbs_video(ctx.tmp / f"sbs{n}.avi", left, right, n)
        s = _batch(["depth", "--rig", str(rig), "--sbs", str(video), "-o", _fresh(ctx.tmp / f"mem{n}"), "--workers",
                    "2", "--no-health", "--save", "none"])
        peaks[n] = s["peak_tree_mb"]
        rows.append([str(n), num(s["wall_s"], 1), num(s["peak_tree_mb"], 0), num(s["peak_one_mb"], 0),
                     num((ctx.tmp / f"mem{n}" / "frames.csv").stat().st_size / 1024, 0), _loads(s, num), cmd(key)])
    flat = peaks[600] <= 1.1 * peaks[60]
    lines = ["### 11d. Peak memory: a recording and one ten times longer", ""]
    lines += table(["pairs", "wall s", "peak RSS, whole process tree (MB)", "peak RSS, largest process (MB)",
                    "frames.csv (kB)", "load before / after", "command"], rows)
    lines += ["", f"Ten times longer: peak {peaks[600] / peaks[60]:.2f}x (flat, within 10 %: {met(flat)}). A side-by-side "
                  "MJPG video of the drive's frames at 320x240, `batch depth --no-health --save none`, 2 workers; "
                  "the tree is the command and its workers.", ""]
    return lines


def section_video(ctx, key: str, *, cmd, num, table, met) -> list[str]:
    """Reading pairs of a video: one seek per pair (tasks of one pair) against one seek per chunk of 16."""
    from epipolar.sources.recording import open_recording

    rig, left, right = _drive(DRIVE_FRAMES, None)
    rows = []
    for fourcc, suffix in (("MJPG", "avi"), ("mp4v", "mp4")):
        video = _sbs_video(ctx.tmp / f"seek.{suffix}", left, right, 160, fourcc)
        rec = open_recording(sbs=video)
        wanted = list(range(64, 128))
        times = {}
        for chunk in (1, 16):
            best = float("inf")
            for _ in range(ctx.reps):
                t = time.perf_counter()
                for start in range(0, len(wanted), chunk):
                    for _ref, pair in rec.chunk(wanted[start:start + chunk]).read():
                        assert not isinstance(pair, Exception)
                best = min(best, time.perf_counter() - t)
            times[chunk] = 1000 * best / len(wanted)
        rows.append([fourcc, num(times[1], 2), num(times[16], 2), f"{times[1] / times[16]:.1f}x", cmd(key)])
    lines = ["### 11e. Reading video pairs: a seek per pair or per chunk", ""]
    lines += table(["codec", "ms per pair, 1 pair per task (open + seek each)", "ms per pair, 16 per task (one seek)",
                    "ratio", "command"], rows)
    lines += ["", "64 pairs from the middle of a 160-frame side-by-side 640x240 video, best of the repetitions. MJPG "
                  "has every frame a key frame; OpenCV's mp4v a key frame every 12. The batch reads videos in chunks "
                  "of 16 pairs (one seek, then decoding on); against ~70 ms of depth per pair at 320x240 a seek per "
                  "pair would add the first column's cost to every pair.", ""]
    return lines


def section_kitti(ctx, key: str, *, cmd, num, table, met) -> list[str]:
    """The KITTI odometry frames of ../shared/data end to end: depth and a health check on every pair."""
    folder = ctx.data / "kitti_odometry_stereo_chenjiahao"
    if not folder.is_dir():
        return [f"_Skipped: data set `KITTI odometry` not found at `{folder}`._", ""]
    rig = ctx.tmp / "kitti-rig.json"
    subprocess.run([sys.executable, "-m", "epipolar", "import-rig", "--format", "kitti", str(folder / "calib.txt"),
                    "--image-size", "1241x376", "-o", str(rig)], check=True, capture_output=True)
    out = ctx.tmp / "kitti"
    s = _batch(["depth", "--rig", str(rig), str(folder / "image_2"), str(folder / "image_3"), "-o",
                _fresh(out), "--range", "3m..60m", "--health-every", "1", "--workers", "2"])
    from epipolar.io.frames_table import read_frames_columns

    c = read_frames_columns(out / "frames.csv", ["status", "measured_fraction", "nearest_m", "vertical_px",
                                                 "vertical_worst_px", "health_state"])
    r = s["recordings"][0]
    ok = r["failed"] == 0 and r["rows"] == 10 and all(c["health_state"] == "ok")
    rows = [[str(r["rows"]), str(r["failed"]), num(float(np.median(c["measured_fraction"])), 3),
             f"{num(float(np.min(c['nearest_m'])), 2)} .. {num(float(np.max(c['nearest_m'])), 2)}",
             num(float(np.median(c["vertical_px"])), 2), num(float(np.max(c["vertical_worst_px"])), 2),
             ", ".join(sorted(set(c["health_state"]))), num(s["wall_s"], 1), met(ok), cmd(key)]]
    lines = ["### 11f. KITTI odometry frames end to end", ""]
    lines += table(["pairs", "failed", "measured fraction (median)", "nearest obstacle m (min .. max)",
                    "vertical px (median)", "worst px (max)", "health", "wall s", "ran end to end?", "command"], rows)
    lines += ["", "`epipolar import-rig --format kitti calib.txt --image-size 1241x376`, then `epipolar batch depth "
                  "--range 3m..60m --health-every 1 --workers 2` over image_2 / image_3 (10 colour pairs, 1241x376).",
              ""]
    return lines
