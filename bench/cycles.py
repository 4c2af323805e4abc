"""Benchmark part: run mode at the matcher's own rate (issue 14).

Cycles per second of ``epipolar run`` from image files (continuous: consecutive pairs
overlapped on the cores; refinement on; the health check every 10th cycle, in the
background) against plain SGBM matching alone on the same rectified pair with the same
disparity range, in the same run, interleaved round by round; the cycle time (acquisition
to the distances file replaced) with and without the health check; the latency of a
triggered cycle (the trigger to the file replaced).
"""

from __future__ import annotations

import statistics
import tempfile
import threading
import time
from pathlib import Path

import cv2
import numpy as np

from common import depth_scene_pair, write_frames
from epipolar.apps.runmode import RunMode, RunOptions
from epipolar.apps.triggers import lines_trigger
from epipolar.calibration.health import HealthMonitor
from epipolar.core.camera import ImageSize
from epipolar.depth.disparity import DisparityOptions
from epipolar.depth.stereo_depth import StereoDepth
from epipolar.sources.stereo import open_pairs

ROUNDS = 3


def _plain_fps(left_r: np.ndarray, right_r: np.ndarray, min_disparity: int, num_disparities: int, n: int) -> float:
    """Plain SGBM 3-way (the issue's baseline settings, grey) on one rectified pair, back to back."""
    area = 25
    sgbm = cv2.StereoSGBM_create(minDisparity=min_disparity, numDisparities=num_disparities, blockSize=5,
                                 P1=8 * area, P2=32 * area, disp12MaxDiff=1, uniquenessRatio=10,
                                 speckleWindowSize=100, speckleRange=2, mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)
    sgbm.compute(left_r, right_r)
    t, c = time.perf_counter(), time.process_time()
    for _ in range(n):
        sgbm.compute(left_r, right_r)
    return n / (time.perf_counter() - t), 1e3 * (time.process_time() - c) / n


def _run(rig, rect, folder: Path, n: int, *, health: bool, depth: int = 2) -> dict:
    """``epipolar run --preset fast --range 1m..10m`` continuously over ``n`` pairs of files."""
    options = RunOptions(near_m=1.0, far_m=10.0, preset="fast", max_cycles=n, health_every=10,
                         pipeline_depth=depth)
    monitor = HealthMonitor(rig, rect) if health else None
    mode = RunMode(rig, folder / "d.txt", open_pairs(left=str(folder / "left"), right=str(folder / "right"),
                                                    read_ahead=True),
                   rect=rect, options=options, monitor=monitor, rig_path="bench")
    ends, cycle_ms = [], []

    def on_cycle(result) -> None:
        ends.append(time.perf_counter())
        if result.ok:
            cycle_ms.append(result.timings_ms["cycle"])

    c = time.process_time()
    summary = mode.run(on_cycle=on_cycle)
    cpu_ms = 1e3 * (time.process_time() - c) / n
    if summary.good_cycles < n:
        raise RuntimeError(f"run mode: {summary.message}")
    cycle_ms = cycle_ms[2:]  # the first cycles build the maps and the matchers
    checks = mode.health_checks
    return {"fps": (len(ends) - 3) / (ends[-1] - ends[2]), "median_ms": statistics.median(cycle_ms),
            "p99_ms": float(np.percentile(cycle_ms, 99)), "checks": checks, "cpu_ms": cpu_ms}


def _triggered(rig, rect, folder: Path, n: int, period_s: float) -> dict:
    """One cycle per line on a pipe, a line every ``period_s``: the trigger to the file replaced."""
    import os

    r, w = os.pipe()
    reader = os.fdopen(r, "r")
    writer = os.fdopen(w, "w")

    def feed() -> None:
        for _ in range(n):
            writer.write("go\n")
            writer.flush()
            time.sleep(period_s)
        writer.close()

    options = RunOptions(near_m=1.0, far_m=10.0, preset="fast", health_every=10)
    mode = RunMode(rig, folder / "t.txt", lambda: open_pairs(left=str(folder / "left"), right=str(folder / "right")),
                   rect=rect, options=options, monitor=HealthMonitor(rig, rect), rig_path="bench")
    latency, cycle = [], []

    def on_cycle(result) -> None:
        latency.append(result.timings_ms["latency"])
        cycle.append(result.timings_ms["cycle"])

    thread = threading.Thread(target=feed, daemon=True)
    thread.start()
    mode.run(lines_trigger(reader), on_cycle=on_cycle)
    thread.join()
    reader.close()
    latency, cycle = latency[2:], cycle[2:]
    return {"median_ms": statistics.median(latency), "p99_ms": float(np.percentile(latency, 99)),
            "cycle_ms": statistics.median(cycle)}


def section_cycles(ctx, key: str, *, cmd, num, table, met) -> list[str]:
    lines = ["### 5f. Run mode at the matcher's own rate: cycles per second, cycle time, latency", ""]
    rows, spread_rows = [], []
    for size, n in ((ImageSize(320, 240), 80), (ImageSize(640, 480), 40)):
        rig, rect, left, right = depth_scene_pair(size)
        engine = StereoDepth(rig, rect, options=DisparityOptions.preset("fast"), near_m=1.0, far_m=10.0)
        lo, num_d = engine.options.min_disparity, engine.options.num_disparities
        left_r, right_r = engine.rectify(left, right)
        with tempfile.TemporaryDirectory(dir=ctx.tmp) as tmp:
            folder = write_frames(Path(tmp), left, right, n)
            rounds = []
            for _ in range(ROUNDS):  # interleaved, so that the machine's load changes hit all alike
                plain, plain_cpu = _plain_fps(left_r, right_r, lo, num_d, n)
                plain64, _ = _plain_fps(left_r, right_r, 0, 64, n)
                on = _run(rig, rect, folder, n, health=True)
                off = _run(rig, rect, folder, n, health=False)
                one = _run(rig, rect, folder, n, health=False, depth=1)
                rounds.append({"plain": plain, "plain_cpu": plain_cpu, "plain64": plain64, "on": on, "off": off,
                               "one": one})
            trig = _triggered(rig, rect, folder, min(n, 30), period_s=max(0.05, 4e-3 * rounds[0]["one"]["median_ms"]))
        ratio = [r["on"]["fps"] / r["plain"] for r in rounds]
        ratio_one = [r["one"]["fps"] / r["plain"] for r in rounds]
        p99 = [r["on"]["p99_ms"] / r["off"]["median_ms"] for r in rounds]
        p99_off = [r["off"]["p99_ms"] / r["off"]["median_ms"] for r in rounds]
        cost = [r["one"]["cpu_ms"] / r["plain_cpu"] for r in rounds]
        best = sorted(range(ROUNDS), key=lambda i: ratio[i])[ROUNDS // 2]  # the median round
        r = rounds[best]
        rows.append([f"{size}", f"{lo}..{lo + num_d}", f"{r['plain']:.0f}", f"**{r['on']['fps']:.0f}**",
                     f"**{statistics.median(ratio):.2f}×**", f"{min(ratio):.2f}–{max(ratio):.2f}×",
                     f"{r['off']['fps']:.0f}", f"{r['one']['fps']:.0f} ({statistics.median(ratio_one):.2f}×)",
                     f"{r['plain64']:.0f}", f"{statistics.median(cost):.2f} ({min(cost):.2f}–{max(cost):.2f})",
                     str(r["on"]["checks"]), met(min(ratio) >= 0.75), cmd(key)])
        spread_rows.append([f"{size}", num(r["off"]["median_ms"], 1), num(r["on"]["median_ms"], 1),
                            num(r["on"]["p99_ms"], 1), f"**{statistics.median(p99):.2f}×**",
                            f"{min(p99):.2f}–{max(p99):.2f}×", f"{statistics.median(p99_off):.2f}×",
                            num(r["one"]["median_ms"], 1),
                            num(trig["median_ms"], 1), num(trig["p99_ms"], 1), num(trig["cycle_ms"], 1),
                            met(max(p99) <= 1.2), cmd(key)])
    lines += table(["size", "disparities searched", "plain SGBM alone, frames/s", "epipolar cycles/s (health on)",
                    "÷ plain SGBM (median of 3 rounds)", "spread over rounds", "cycles/s, health off",
                    "cycles/s one at a time (÷ plain)", "plain SGBM, 64 disparities, frames/s",
                    "CPU per cycle ÷ CPU per plain SGBM frame (one at a time; spread)", "health checks done",
                    "≥ 0.75× in every round?", "command"], rows)
    lines += [""]
    lines += table(["size", "cycle ms, health off (median)", "cycle ms, health on (median)",
                    "cycle ms, health on (p99)", "p99 with ÷ median without (median of 3)", "spread",
                    "p99 without ÷ median without (the machine's own noise)",
                    "cycle ms one at a time (median)", "triggered: trigger → file ms (median)",
                    "triggered: trigger → file ms (p99)", "triggered: cycle ms (median)",
                    "p99 ≤ 1.2× in every round?", "command"], spread_rows)
    lines += ["", ("A cycle as `epipolar run --preset fast --range 1m..10m` runs it from two image folders (the "
                   "synthetic depth scene, 1–10 m strips; the next pair decoded in a thread while this one is "
                   "measured): read, rectify (cached maps), SGBM 3-way + one sub-pixel refinement step, depth from Q, "
                   "9 sector distances, the distances file replaced atomically (with fsync). Continuous runs overlap "
                   "two consecutive pairs (`pipeline_depth` 2: OpenCV and NumPy release the GIL). The health check "
                   "(SIFT matches, every 10th good cycle) runs in a separate process at nice +10 on the latest pair, "
                   "never in a cycle; 'health checks done' counts those finished during the run (that process's CPU "
                   "is not in the CPU column). The CPU column is this process's CPU time per cycle of the "
                   "one-at-a-time run (the PNG decoding included) over plain SGBM's per frame: what a cycle costs in "
                   "plain matchings, whatever the machine's load. Plain SGBM is timed back to back on the same "
                   "rectified grey pair with the same disparity range as the run (and with 64, the earlier table's "
                   "baseline). Cycles per second = completed cycles over wall time, the first two (maps and matchers "
                   "built) left out; the cycle time is acquisition to the distances file replaced. Rounds interleave "
                   "plain SGBM and the runs; ratios are per round, each row shows the median round. Triggered: one "
                   "cycle per line on a pipe, a line every few cycle times; each cycle acquires after its trigger, so "
                   "the pipeline never makes a triggered answer older."), ""]
    return lines
