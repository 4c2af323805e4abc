"""The package itself: how long ``import epipolar`` takes, against the libraries it stands on, and how
long ``epipolar --help`` takes against ``python -c "import click"`` (the CLI's floor)."""

from __future__ import annotations

import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

from common import Context, cmd, met, table

_SNIPPETS = {
    "import numpy": "import numpy",
    "import cv2": "import cv2",
    "import epipolar": "import epipolar",
    "from epipolar import CameraModel, StereoRig, parse_board (value types)":
        "from epipolar import CameraModel, StereoRig, parse_board",
    "from epipolar import calibrate_camera (the mono solver)": "from epipolar import calibrate_camera",
}


def _best_s(code: str, reps: int) -> float:
    """Best over ``reps`` runs of the cumulative time of the top-level imports, seconds."""
    best = float("inf")
    for _ in range(reps):
        done = subprocess.run([sys.executable, "-X", "importtime", "-c", code], capture_output=True, text=True,
                              check=True)
        total_us = 0
        for line in done.stderr.splitlines():
            parts = line.split("|")
            if not line.startswith("import time:") or len(parts) != 3 or not parts[1].strip().isdigit():
                continue
            if len(parts[2]) - len(parts[2].lstrip()) == 1:  # a top-level import, not a nested one
                total_us += int(parts[1])
        best = min(best, total_us / 1e6)
    return best


def section_import(ctx: Context, key: str) -> list[str]:
    out = ["### 8a. Import time (best of 5, `python -X importtime`, what the interpreter imports at start subtracted)", ""]
    reps = max(5, ctx.reps)
    rows = []
    base = _best_s("pass", reps)  # what the interpreter imports at start (site, encodings)
    times = {label: max(_best_s(code, reps) - base, 0.0) for label, code in _SNIPPETS.items() if code != "pass"}
    for label, t in times.items():
        target = "≤ 15 ms" if label == "import epipolar" else ""
        ok = (t <= 0.015) if target else None
        rows.append([label, f"{1000 * t:.0f}", target, met(ok) if target else "", cmd(key)])
    out += table(["what is imported", "ms", "target", "met?", "command"], rows)
    t_pkg = times["import epipolar"]
    t_types = times["from epipolar import CameraModel, StereoRig, parse_board (value types)"]
    out.append("")
    out.append(
        f"What this shows: `import epipolar` costs {1000 * t_pkg:.0f} ms (every subpackage loads lazily through "
        f"lazy_loader stubs); the value types cost {1000 * t_types:.0f} ms, most of it OpenCV and NumPy, which "
        "they need; the solvers load SciPy only when first used.")
    return out + [""]


#: The CLI's start-up: what a user types, and the floor it stands on.
_CLI_RUNS = {
    "python -c 'import click'": [sys.executable, "-c", "import click"],
    "epipolar --help": [str(Path(sys.executable).with_name("epipolar")), "--help"],
    "epipolar depth --help": [str(Path(sys.executable).with_name("epipolar")), "depth", "--help"],
    "epipolar batch depth --help": [str(Path(sys.executable).with_name("epipolar")), "batch", "depth", "--help"],
}

_HEAVY = ("scipy", "matplotlib", "dask", "distributed", "aiohttp")


def _timed(argv: list[str]) -> tuple[float, float]:
    """Wall and CPU (user + system of the child) seconds of one run."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(argv, capture_output=True, check=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def _loaded_after(argv: list[str]) -> tuple[int, list[str]]:
    """Modules in ``sys.modules`` after ``epipolar ARGV`` (in-process, as the console script runs it)."""
    code = ("import contextlib, io, sys\nfrom epipolar.cli import main\n"
            f"with contextlib.redirect_stdout(io.StringIO()):\n    main({argv!r})\n"
            f"print(len(sys.modules), ','.join(m for m in {_HEAVY!r} if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    n, _, heavy = done.stdout.strip().partition(" ")
    return int(n), [m for m in heavy.split(",") if m]


def section_cli(ctx: Context, key: str) -> list[str]:
    rounds = max(15, 5 * ctx.reps)
    out = [f"### 8b. CLI start-up: `epipolar --help` against `python -c 'import click'` ({rounds} alternating rounds, "
           "the same run)", ""]
    load = os.getloadavg()[0]
    times: dict[str, list[tuple[float, float]]] = {label: [] for label in _CLI_RUNS}
    for _ in range(rounds):  # alternating, so that a busy moment hits every row alike
        for label, argv in _CLI_RUNS.items():
            times[label].append(_timed(argv))
    floor = min(w for w, _ in times["python -c 'import click'"])
    rows = []
    for label, runs in times.items():
        walls, cpus = [w for w, _ in runs], [c for _, c in runs]
        best, median = min(walls), statistics.median(walls)
        target, ok = ("≤ 0.3 s", best <= 0.3) if label == "epipolar --help" else ("", None)
        if label.startswith("epipolar"):
            n, heavy = _loaded_after(label.split()[1:])
            loaded = f"{n} modules; " + (", ".join(heavy) if heavy else "none of " + "/".join(_HEAVY))
        else:
            loaded = ""
        rows.append([label, f"{1000 * best:.0f}", f"{1000 * median:.0f}", f"{1000 * min(cpus):.0f}",
                     f"{best / floor:.2f}×", loaded, target, met(ok) if target else "", cmd(key)])
    out += table(["command", "best ms", "median ms", "best CPU ms", "÷ import click", "loaded after it", "target",
                  "met?", "command"], rows)
    best_help = min(w for w, _ in times["epipolar --help"])
    out.append("")
    out.append(
        f"What this shows: `epipolar --help` takes {1000 * best_help:.0f} ms at best, "
        f"{best_help / floor:.1f}× the {1000 * floor:.0f} ms of starting Python and importing click, under a 1-minute "
        f"load average of {load:.1f} on {os.cpu_count()} cores: the group lists its commands from its registry "
        "without importing them, and a command's module loads only when it runs or shows its own help.")
    return out + [""]
