"""The package itself: how long ``import epipolar`` takes, against the libraries it stands on."""

from __future__ import annotations

import subprocess
import sys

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
        target = "< 0.3 s" if label == "import epipolar" else ""
        ok = (t < 0.3) if target else None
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
