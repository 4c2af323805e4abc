"""Time a plain-OpenCV chessboard detector in a subprocess that is killed after a time cap.

OpenCV's classic ``findChessboardCorners`` can run for minutes on a full-resolution image
without a board (pure noise is the worst case), and cannot be interrupted from Python. So
each baseline measurement runs here, in its own process, single-threaded, and the parent
stops waiting when the cap is reached and reports "> cap".

Run as ``python bench/guarded.py METHOD IMAGE.npy COLS ROWS REPS CAP_S``: it prints
``ready`` once the image is loaded (decode excluded from the timing), then one JSON line
per completed call, and stops after REPS calls or once CAP_S seconds have been used.
"""

from __future__ import annotations

import json
import os
import select
import subprocess
import sys
import time
from pathlib import Path


def _worker(argv: list[str]) -> None:
    import cv2
    import numpy as np

    method, image_path = argv[0], argv[1]
    cols, rows, reps, cap_s = int(argv[2]), int(argv[3]), int(argv[4]), float(argv[5])
    cv2.setNumThreads(1)
    gray = np.load(image_path)
    print("ready", flush=True)
    used = 0.0
    for _ in range(reps):
        t0 = time.perf_counter()
        if method == "classic":
            ok, _ = cv2.findChessboardCorners(gray, (cols, rows), None)
        elif method == "sb":
            ok, _ = cv2.findChessboardCornersSB(gray, (cols, rows))
        else:
            raise SystemExit(f"unknown method {method!r}")
        dt = time.perf_counter() - t0
        print(json.dumps({"s": dt, "found": bool(ok)}), flush=True)
        used += dt
        if used > cap_s:
            break


def time_guarded(method: str, image_npy: Path, pattern: tuple[int, int], *, reps: int, cap_s: float,
                 startup_timeout_s: float = 120.0) -> tuple[list[float], bool | None, bool]:
    """Run ``method`` on the saved image up to ``reps`` times within ``cap_s`` seconds.

    Returns
    -------
    times_s : list of float
        Durations of the calls that finished.
    found : bool or None
        Whether the last finished call found a board (None when none finished).
    capped : bool
        True when a call was still running at the cap (it was killed).
    """
    proc = subprocess.Popen([sys.executable, __file__, method, str(image_npy), str(pattern[0]), str(pattern[1]),
                             str(reps), str(cap_s)], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    fd = proc.stdout.fileno()
    buffer = b""
    times: list[float] = []
    found = None
    capped = False
    started = False
    deadline = time.monotonic() + startup_timeout_s
    try:
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                capped = True
                break
            ready, _, _ = select.select([fd], [], [], remaining)
            if not ready:
                capped = True
                break
            chunk = os.read(fd, 65536)
            if not chunk:
                break  # the worker finished
            buffer += chunk
            while b"\n" in buffer:
                line, buffer = buffer.split(b"\n", 1)
                if line.strip() == b"ready":
                    started = True
                    deadline = time.monotonic() + cap_s
                elif line.strip():
                    rec = json.loads(line)
                    times.append(float(rec["s"]))
                    found = bool(rec["found"])
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
        proc.stdout.close()
        err = proc.stderr.read().decode(errors="replace")
        proc.stderr.close()
    if not started:
        raise RuntimeError(f"guarded {method} worker did not start: {err.strip()[-500:]}")
    if not capped and len(times) < reps and sum(times) <= cap_s and proc.returncode != 0:
        raise RuntimeError(f"guarded {method} worker failed (exit {proc.returncode}): {err.strip()[-500:]}")
    return times, found, capped


if __name__ == "__main__":
    _worker(sys.argv[1:])
