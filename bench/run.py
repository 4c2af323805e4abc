"""Benchmarks: epipolar against the plain-OpenCV tutorial pipeline, on the same images, in the same run.

Usage::

    .venv/bin/python bench/run.py --out BENCHMARKS.md            # everything (what `make bench` runs)
    .venv/bin/python bench/run.py --only mono.stereo             # one part, printed to stdout
    .venv/bin/python bench/run.py --only detect,synth --out /tmp/b.md
    .venv/bin/python bench/run.py --only stereo --out /tmp/stereo.md

Machines are shared and noisy, so every comparison is a ratio against the OpenCV baseline
measured in the same run. Every table row names the command that reproduces it. Real data
comes from ``$EPIPOLAR_DATA`` when set, else ``../shared/data`` relative to the repository
(``--data`` to change; docs/data.md lists the sets); a part whose data set is absent is
skipped with a line saying so.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as dt
import os
import platform
import shlex
import subprocess
import sys
import tempfile
import time
import traceback
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

import arrays as array_bench
import batch as batch_bench
import capture as capture_bench
import capture_guided as guided_bench
import correction as correction_bench
import cycles as cycles_bench
import depth as depth_bench
import grading as grading_bench
import learned as learned_bench
import tracking as tracking_bench
import uncertainty as uncertainty_bench
from common import DEFAULT_DATA, REPO, RUNNER, Context, cmd, data_label, met, num, skipped, table
from detect import section_detect_12mp, section_detect_accuracy, section_detect_board, section_detect_noboard
from mono import section_mono_6mp, section_mono_charuco, section_mono_fisheye, section_mono_stereo
from package import section_cli, section_import
from stereo import (
    section_stereo_fisheye,
    section_stereo_rendered,
    section_stereo_sample,
    section_stereo_synth,
    section_stereo_webcam,
)
from synthetic import section_synth_projected, section_synth_rendered


def _given_helpers(fn: Callable[..., list[str]], *, with_skipped: bool = False) -> Callable[[Context, str], list[str]]:
    """A section of a module that takes common's helpers as keywords (cmd, num, table, met, and skipped)."""
    extra = {"skipped": skipped} if with_skipped else {}
    return lambda ctx, key: fn(ctx, key, cmd=cmd, num=num, table=table, met=met, **extra)


SECTIONS: dict[str, tuple[str, Callable[[Context, str], list[str]]]] = {
    "mono.stereo": ("mono", section_mono_stereo),
    "mono.fisheye": ("mono", section_mono_fisheye),
    "mono.6mp": ("mono", section_mono_6mp),
    "mono.charuco": ("mono", section_mono_charuco),
    "detect.board": ("detect", section_detect_board),
    "detect.noboard": ("detect", section_detect_noboard),
    "detect.12mp": ("detect", section_detect_12mp),
    "detect.accuracy": ("detect", section_detect_accuracy),
    "synth.projected": ("synth", section_synth_projected),
    "synth.rendered": ("synth", section_synth_rendered),
    "stereo.sample": ("stereo", section_stereo_sample),
    "stereo.fisheye": ("stereo", section_stereo_fisheye),
    "stereo.webcam": ("stereo", section_stereo_webcam),
    "stereo.synth": ("stereo", section_stereo_synth),
    "stereo.rendered": ("stereo", section_stereo_rendered),
    "stereo.correction": ("stereo", _given_helpers(correction_bench.section_correction, with_skipped=True)),
    "depth.middlebury": ("depth", _given_helpers(depth_bench.section_middlebury, with_skipped=True)),
    "depth.planes": ("depth", _given_helpers(depth_bench.section_planes)),
    "depth.runmode": ("depth", _given_helpers(depth_bench.section_runmode)),
    "depth.health": ("depth", _given_helpers(depth_bench.section_health)),
    "depth.defaults": ("depth", _given_helpers(depth_bench.section_defaults, with_skipped=True)),
    "depth.cycles": ("depth", _given_helpers(cycles_bench.section_cycles)),
    "depth.learned": ("depth", _given_helpers(learned_bench.section_middlebury, with_skipped=True)),
    "depth.learned-synthetic": ("depth", _given_helpers(learned_bench.section_synthetic)),
    "depth.learned-kitti": ("depth", _given_helpers(learned_bench.section_kitti)),
    "depth.learned-speed": ("depth", _given_helpers(learned_bench.section_speed)),
    "tracking.ball": ("tracking", _given_helpers(tracking_bench.section_ball)),
    "tracking.markers": ("tracking", _given_helpers(tracking_bench.section_markers)),
    "capture.sweep": ("capture", _given_helpers(capture_bench.section_sweep)),
    **{f"capture.{name}": ("capture", _given_helpers(fn))
       for name, fn in (("stills", guided_bench.section_stills), ("simulate", guided_bench.section_simulate),
                        ("rig", guided_bench.section_rig), ("speed", guided_bench.section_speed),
                        ("honesty", guided_bench.section_honesty))},
    "package.import": ("package", section_import),
    "package.cli": ("package", section_cli),
    "array.synth": ("array", array_bench.section_array_synth),
    "array.pycamset": ("array", array_bench.section_array_pycamset),
    "array.sample": ("array", array_bench.section_array_sample),
    "dlt.cube": ("array", array_bench.section_dlt_cube),
    **{f"uncertainty.{name}": ("uncertainty", _given_helpers(fn))
       for name, fn in (("truth", uncertainty_bench.section_truth), ("speed", uncertainty_bench.section_speed),
                        ("mrcal", uncertainty_bench.section_mrcal), ("diff", uncertainty_bench.section_diff))},
    **{f"grading.{name}": ("grading", _given_helpers(fn))
       for name, fn in (("honesty", grading_bench.section_honesty), ("sample", grading_bench.section_sample),
                        ("array", grading_bench.section_array))},
    **{f"batch.{name}": ("batch", _given_helpers(fn))
       for name, fn in (("scaling", batch_bench.section_scaling), ("cluster", batch_bench.section_cluster),
                        ("drive", batch_bench.section_drive), ("memory", batch_bench.section_memory),
                        ("video", batch_bench.section_video), ("kitti", batch_bench.section_kitti))},
}

GROUP_TITLES = {
    "mono": "## 1. Mono calibration accuracy: tutorial pipeline vs epipolar, same images",
    "detect": "## 2. Detection time and corner accuracy",
    "synth": "## 3. Synthetic consistency (known truth)",
    "stereo": "## 4. Stereo calibration: plain OpenCV (mono calibrateCamera, then stereoCalibrate with "
              "CALIB_FIX_INTRINSIC) vs epipolar, same images",
    "depth": "## 5. Depth: plain OpenCV SGBM vs epipolar, same images",
    "tracking": "## 6. Tracking: a coloured ball and fiducial markers against known truth",
    "capture": "## 7. Capture: what is kept, and how many views guidance needs",
    "package": "## 8. The package",
    "array": "## 9. Camera arrays (one joint solve) and 3-D calibration objects (DLT), against known truth",
    "uncertainty": "## 10. Projection uncertainty and calibration differencing: against truth and mrcal",
    "batch": "## 11. Whole recordings: `epipolar batch` on worker processes and on a Dask cluster",
    "grading": "## 12. One grade from one rule: cameras, rigs and arrays, and the σ it rests on (issue 22)",
}



def _select(only: str | None) -> list[str]:
    if not only:
        return list(SECTIONS)
    keys = []
    for item in (s.strip() for s in only.split(",") if s.strip()):
        match = [k for k in SECTIONS if k == item or SECTIONS[k][0] == item]
        if not match:
            raise ValueError(f"--only: unknown part {item!r}; choose from "
                             + ", ".join(list(GROUP_TITLES) + list(SECTIONS)))
        keys += [k for k in match if k not in keys]
    return keys



def _machine() -> str:
    cpu = platform.processor() or platform.machine()
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    return f"{platform.system()} {platform.release()}, {cpu}, {os.cpu_count()} cores"



def _load() -> str:
    try:
        return f"{os.getloadavg()[0]:.1f}"
    except OSError:
        return "unknown"



def _revision() -> str:
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "src"], cwd=REPO, capture_output=True, text=True,
                               check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown revision"
    return f"commit {head}" + (" with uncommitted changes in src/" if dirty else "")



def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bench/run.py", description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, help="markdown file to write (overwritten); default: stdout")
    parser.add_argument("--only", help="comma-separated parts: " + ", ".join(list(GROUP_TITLES) + list(SECTIONS)))
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA,
                        help="data folder (default: $EPIPOLAR_DATA, else ../shared/data; see docs/data.md)")
    parser.add_argument("--reps", type=int, default=3, help="timing repetitions per image (default 3)")
    parser.add_argument("--cap-s", type=float, default=10.0,
                        help="time cap for one baseline detector call on a no-board image, seconds (default 10)")
    args = parser.parse_args(argv)
    if args.reps < 1:
        parser.error("--reps: need at least 1")
    try:
        keys = _select(args.only)
    except ValueError as exc:
        parser.error(str(exc))
    load_start = _load()
    t_start = time.perf_counter()
    started = dt.datetime.now().astimezone()
    body: list[str] = []
    timings = []
    failed: list[str] = []
    with tempfile.TemporaryDirectory(prefix="epipolar-bench-") as tmp:
        ctx = Context(args.data, args.reps, args.cap_s, Path(tmp))
        group = None
        for key in keys:
            g, fn = SECTIONS[key]
            if g != group:
                body += [GROUP_TITLES[g], ""]
                if not ctx.data.is_dir() and g != "synth":
                    body += [f"_Data folder `{data_label(ctx.data)}` not found: the parts below that need it are "
                             "skipped._", ""]
                group = g
            print(f"[bench] {key} ...", file=sys.stderr, flush=True)
            t0 = time.perf_counter()
            try:
                body += fn(ctx, key)
            except Exception as exc:  # one section's failure is reported; the others still run
                traceback.print_exc()
                failed.append(key)
                body += [f"**Section `{key}` failed**: `{type(exc).__name__}: {str(exc)[:300]}` "
                         f"(rerun with `--only {key}` for the traceback).", ""]
            timings.append((key, time.perf_counter() - t0))
            print(f"[bench] {key} done in {timings[-1][1]:.1f} s", file=sys.stderr, flush=True)
    total = time.perf_counter() - t_start
    argv_used = sys.argv[1:] if argv is None else argv
    command = f"`.venv/bin/python {RUNNER} {shlex.join(argv_used)}`".replace(" `", "`")
    if argv_used == ["--out", "BENCHMARKS.md"]:
        command = f"`make bench` (= {command})"
    head = [
        "# Benchmarks",
        "",
        f"Generated {started:%Y-%m-%d %H:%M %Z} by {command}.",
        "",
        f"- Machine: {_machine()}",
        (f"- Python {platform.python_version()}, OpenCV {cv2.__version__}, numpy {np.__version__}; "
         f"epipolar {_revision()}"),
        (f"- Data: `{data_label(args.data)}` (relative to the repository; the sets and their checksums are in "
         f"docs/data.md); timing repetitions {args.reps}; baseline cap on no-board images {args.cap_s:g} s"),
        *([f"- **Failed sections**: {', '.join(failed)}"] if failed else []),
        f"- Total runtime: {total:.0f} s (" + ", ".join(f"{k} {t:.0f} s" for k, t in timings) + ")",
        f"- Machine load (1-minute load average) at start / end: {load_start} / {_load()} on {os.cpu_count()} cores",
        "",
        ("Every comparison runs the plain-OpenCV way (as the OpenCV tutorials write it) on the same images in the same "
         "run, so ratios hold on a shared, noisy machine even when absolute times drift. Each row names the command "
         f"that reproduces it (`{RUNNER} --only PART`, run as `.venv/bin/python {RUNNER} ...`). "
         "Images are used as stored (EXIF rotation ignored) by both sides."),
        "",
    ]
    text = "\n".join(head + body).rstrip() + "\n"
    if args.out:
        args.out.write_text(text)
        print(f"[bench] wrote {args.out} in {total:.0f} s", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 1 if failed else 0



if __name__ == "__main__":
    sys.exit(main())
