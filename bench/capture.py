"""Benchmark part for guided capture: the keep rule against fixed-interval capture, same synthetic video."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from epipolar.calibration.capture import Capture, run_capture
from epipolar.calibration.mono import calibrate_camera
from epipolar.calibration.session import Session
from epipolar.core.camera import ImageSize
from epipolar.core.errors import CalibrationError
from epipolar.detection.detect import detect_board
from epipolar.sources.frames import VideoSource
from epipolar.sources.live import single_reader
from epipolar.synth.cameras import demo_camera
from epipolar.synth.sweeps import render_sweep_video
from epipolar.targets.board import parse_board

SWEEP_BOARD = "chessboard:9x6:25mm"


def _errors(camera, truth) -> list[float]:
    return [camera.fx - truth.fx, camera.fy - truth.fy, camera.cx - truth.cx, camera.cy - truth.cy]


def _z(calib, truth) -> float:
    """The largest |error| / reported std over fx, fy, cx, cy."""
    S = calib.K_std
    std = [S[0, 0], S[1, 1], S[0, 2], S[1, 2]]
    return max(abs(e) / s if s > 0 else float("inf") for e, s in zip(_errors(calib.camera, truth), std))


def _honest(calib, truth) -> bool:
    """The target: within 3 reported std in every intrinsic, or a verdict of poor."""
    return _z(calib, truth) <= 3.0 or calib.verdict.value == "poor"


def section_sweep(ctx, key: str, *, cmd, num, table, met) -> list[str]:
    """Views kept and intrinsics error against truth: the keep rule vs every k-th frame."""
    lines = ["### 7a. Guided capture: keep rule vs fixed-interval capture, same synthetic sweep video", ""]
    board = parse_board(SWEEP_BOARD)
    truth = demo_camera(image_size=ImageSize(640, 480))
    with tempfile.TemporaryDirectory(dir=ctx.tmp) as tmp:
        sweep = render_sweep_video(truth, board, Path(tmp) / "sweep.avi", n_stops=16, seed=0)
        cap = Capture(Session.create(Path(tmp) / "session", board, ["cam"]))
        with VideoSource(str(sweep.path)) as src:
            run_capture(cap, single_reader(src))
        ours = cap.calibrate_now()
        with VideoSource(str(sweep.path)) as src:
            dets = [detect_board(f.image, board).replace(name=f"frame{f.index}") for f in src]
    n_frames = len(dets)
    rows = []
    e_ours = _errors(ours.camera, truth)
    worst_ours = max(abs(e) for e in e_ours)
    rows.append(["keep rule", f"{cap.session.__len__()}", *[num(e, 2) for e in e_ours], num(worst_ours, 2),
                 num(_z(ours, truth), 1), ours.verdict.value, met(_honest(ours, truth)), cmd(key)])
    honest = [_honest(ours, truth)]
    needed = None
    for k in (1, 2, 3, 4, 6, 8, 12):
        picked = [d for i, d in enumerate(dets) if i % k == 0]
        try:
            c = calibrate_camera(picked, board)
        except CalibrationError:
            rows.append([("every frame" if k == 1 else f"1 frame in {k}"), f"0 of {len(picked)}",
                         "–", "–", "–", "–", "–", "–", "not calibrated", "–", cmd(key)])
            continue
        e = _errors(c.camera, truth)
        worst = max(abs(x) for x in e)
        if worst <= worst_ours and (needed is None or c.n_used < needed[1]):
            needed = (k, c.n_used)
        honest.append(_honest(c, truth))
        rows.append([("every frame" if k == 1 else f"1 frame in {k}"), f"{c.n_used} of {len(picked)}",
                     *[num(x, 2) for x in e], num(worst, 2), num(_z(c, truth), 1), c.verdict.value,
                     met(honest[-1]), cmd(key)])
    lines += table(["capture", "views used", "fx err px", "fy err px", "cx err px", "cy err px", "worst px",
                    "worst |error| / std", "verdict", "within 3 std or poor?", "command"], rows)
    still = int(np.sum(sweep.still))
    lines += ["", (f"Video: `capture.render_sweep_video(demo_camera(640x480), {SWEEP_BOARD}, n_stops=16, seed=0)`, "
                   f"{n_frames} frames ({still} still, the rest moving with motion blur), 2 grey levels of noise. "
                   "Fixed-interval capture uses every detection found in its frames (moving, blurred or partial "
                   "ones included, as a timer would); the keep rule's views are all still, sharp, whole and new.")]
    lines.append(f"Target: no set more than 3 reported std from the truth in any intrinsic without a verdict of poor: "
                 f"{met(all(honest))}.")
    if needed is None:
        lines.append(f"No fixed interval reached the keep rule's worst error ({worst_ours:.2f} px) on this video.")
    else:
        lines.append(f"Fixed-interval capture needs {needed[1]} views (1 frame in {needed[0]}) to reach the keep "
                     f"rule's worst error of {worst_ours:.2f} px with {len(cap.session)} views "
                     f"({met(needed[1] > len(cap.session))} fewer views).")
    return lines + [""]
