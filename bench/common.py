"""What every benchmark section shares: the run's context, detection caches, table formatting, and the
synthetic depth scene's pair.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import statistics
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

import tutorial
from epipolar.calibration.types import CalibrationOptions, MonoCalibration
from epipolar.core.camera import ImageSize
from epipolar.detection.detect import detect_images
from epipolar.detection.types import Detection
from epipolar.sources.images import natural_key
from epipolar.stereo.rectification import rectify_calibrated
from epipolar.synth.cameras import demo_rig
from epipolar.synth.scenes import depth_scene
from epipolar.synth.trace import render_scene
from epipolar.targets.board import Board

REPO = Path(__file__).resolve().parents[1]

#: The real data sets: ``$EPIPOLAR_DATA`` when set (the tests read it too), else ``../shared/data``.
DEFAULT_DATA = Path(os.environ.get("EPIPOLAR_DATA") or REPO.parent / "shared" / "data")

RUNNER = "bench/run.py"


def data_label(path: Path) -> str:
    """The data folder as a path relative to the repository, never this machine's absolute path."""
    try:
        return os.path.relpath(path.resolve(), REPO)
    except ValueError:  # another drive (Windows)
        return path.name



@dataclass
class Context:
    data: Path
    reps: int
    cap_s: float
    tmp: Path
    # detections made by one part and reused by a later one (mono and stereo share two data sets):
    # {("epipolar" | "tutorial", board spec, resolved paths): list[Detection] | TutorialDetections}
    detections: dict = dataclasses.field(default_factory=dict)



def cache_key(kind: str, board: Board, paths) -> tuple:
    return (kind, board.spec, tuple(str(Path(p).resolve()) for p in paths))



def detect_cached(ctx: Context, paths, board: Board) -> list[Detection]:
    """``detect_images``, reusing an earlier part's result on the same files."""
    key = cache_key("epipolar", board, paths)
    if key not in ctx.detections:
        ctx.detections[key] = detect_images([str(p) for p in paths], board)
    return ctx.detections[key]



def tutorial_detect_cached(ctx: Context, paths, board: Board) -> tutorial.TutorialDetections:
    """``tutorial.detect_chessboards``, reusing an earlier part's result on the same files."""
    key = cache_key("tutorial", board, paths)
    if key not in ctx.detections:
        ctx.detections[key] = tutorial.detect_chessboards([str(p) for p in paths], board.pattern_size)
    return ctx.detections[key]



def cmd(key: str) -> str:
    return f"`{RUNNER} --only {key}`"



def num(x: float | None, nd: int = 3) -> str:
    """A number with ``nd`` decimals, "–" when missing."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    if math.isinf(x):
        return "∞"
    return f"{x:.{nd}f}"



def ms(seconds: float, cap_s: float) -> str:
    if math.isinf(seconds):
        return f"> {cap_s:g} s"
    return f"{1000 * seconds:.0f}"



def times_x(ratio: float) -> str:
    """A ratio as "12×" / "1.3×"."""
    if not math.isfinite(ratio):
        return "–"
    return f"{ratio:.0f}×" if ratio >= 10 else f"{ratio:.1f}×"



def met(ok: bool | None) -> str:
    return "–" if ok is None else ("yes" if ok else "**no**")



def table(header: list[str], rows: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return out



def images(folder: Path, pattern: str) -> list[Path]:
    return sorted(folder.glob(pattern), key=natural_key)



def skipped(what: str, path: Path) -> list[str]:
    return [f"_Skipped: data set `{what}` not found at `{path}`._", ""]



@contextlib.contextmanager
def single_threaded():
    before = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        yield
    finally:
        cv2.setNumThreads(before)



def median_max(values: list[float]) -> tuple[float, float]:
    """Median and max, where ``inf`` stands for a run stopped at the cap."""
    v = sorted(values)
    return (statistics.median(v) if v else math.nan), (v[-1] if v else math.nan)



def epipolar_objs_imgs(dets: list[Detection], board: Board) -> tuple[list[np.ndarray], list[np.ndarray]]:
    found = [d for d in dets if d.found]
    objs = [board.points_board[d.ids].astype(np.float32) for d in found]
    imgs = [d.corners_px.astype(np.float32).reshape(-1, 1, 2) for d in found]
    return objs, imgs



def folds_label(cal: MonoCalibration, options: CalibrationOptions) -> str:
    k = max(2, min(options.holdout_folds, cal.n_used))
    return "leave-one-out" if k == cal.n_used else f"{k}-fold"



def ratio_x(value: float | None, base: float | None) -> str:
    if value is None or not base:
        return "–"
    r = value / base
    if r >= 10:
        return f"{r:.0f}×"
    return f"{r:.2g}×" if r < 0.1 else f"{r:.2f}×"



def short_error(message: str) -> str:
    """OpenCV's error text without its leading '>' and its '(expected: ...)' tail."""
    return message.lstrip("> ").split(" (expected")[0].strip()[:90]


def depth_scene_pair(size: ImageSize):
    """The demo rig at ``size``, its rectification, and a grey rendered pair of the synthetic depth scene."""
    rig = demo_rig(image_size=size)
    rect = rectify_calibrated(rig)
    scene = depth_scene(rig, rect=rect)
    left = render_scene(rig.left, scene)
    return rig, rect, left, render_scene(rig.right, scene, camera_from_scene=rig.right_from_left)


def write_frames(folder: Path, left, right, n_frames: int) -> Path:
    """``folder/left/left_000.png ..`` and ``folder/right/..``: one pair ``n_frames`` times, for run mode."""
    for side, image in (("left", left), ("right", right)):
        (folder / side).mkdir()
        for i in range(n_frames):
            cv2.imwrite(str(folder / side / f"{side}_{i:03d}.png"), image)
    return folder
