"""Benchmarks: epipolar against the plain-OpenCV tutorial pipeline, on the same images, in the same run.

Usage::

    .venv/bin/python bench/run.py --out BENCHMARKS.md            # everything (what `make bench` runs)
    .venv/bin/python bench/run.py --only mono.stereo             # one part, printed to stdout
    .venv/bin/python bench/run.py --only detect,synth --out /tmp/b.md
    .venv/bin/python bench/run.py --only stereo --out /tmp/stereo.md

Machines are shared and noisy, so every comparison is a ratio against the OpenCV baseline
measured in the same run. Every table row names the command that reproduces it. Real data
comes from ``../shared/data`` relative to the repository (``--data`` to change); a part
whose data set is absent is skipped with a line saying so.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import datetime as dt
import math
import os
import platform
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import capture as capture_bench
import cv2
import depth as depth_bench
import guarded
import numpy as np
import tracking as tracking_bench
import tutorial

from epipolar import synth
from epipolar.calibration.mono import calibrate_camera
from epipolar.calibration.stereo import calibrate_stereo
from epipolar.calibration.stereo_types import StereoCalibration, StereoOptions
from epipolar.calibration.stereo_verdict import check_stereo
from epipolar.calibration.types import CalibrationOptions, MonoCalibration
from epipolar.core.camera import CameraModel, ImageSize, LensModel
from epipolar.core.errors import EpipolarError
from epipolar.core.geometry import Pose
from epipolar.core.quality import Severity, Verdict
from epipolar.detection.common import grid_spacing, half_windows, subpix
from epipolar.detection.detect import detect_board, detect_images
from epipolar.detection.types import Detection, DetectionStatus, DetectOptions
from epipolar.sources.images import natural_key, read_image
from epipolar.sources.pairs import StereoPair, pair_files
from epipolar.stereo.rectification import rectify_points
from epipolar.stereo.rig import StereoRig
from epipolar.targets.board import Board, parse_board

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DATA = REPO.parent / "shared" / "data"
RUNNER = "bench/run.py"


# --- small helpers ------------------------------------------------------------------------

@dataclass
class Context:
    data: Path
    reps: int
    cap_s: float
    tmp: Path
    # detections made by one part and reused by a later one (mono and stereo share two data sets):
    # {("epipolar" | "tutorial", board spec, resolved paths): list[Detection] | TutorialDetections}
    detections: dict = dataclasses.field(default_factory=dict)


def _key(kind: str, board: Board, paths) -> tuple:
    return (kind, board.spec, tuple(str(Path(p).resolve()) for p in paths))


def detect_cached(ctx: Context, paths, board: Board) -> list[Detection]:
    """``detect_images``, reusing an earlier part's result on the same files."""
    key = _key("epipolar", board, paths)
    if key not in ctx.detections:
        ctx.detections[key] = detect_images([str(p) for p in paths], board)
    return ctx.detections[key]


def tutorial_detect_cached(ctx: Context, paths, board: Board) -> tutorial.TutorialDetections:
    """``tutorial.detect_chessboards``, reusing an earlier part's result on the same files."""
    key = _key("tutorial", board, paths)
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


# --- 1. mono calibration ------------------------------------------------------------------

MONO_HEADER = ["camera", "pipeline", "boards found", "fit RMS px", "held-out RMS px", "held-out by",
               "held-out ÷ tutorial (11,11) / (5,5)", "verdict", "target", "met?", "command"]


def ratio_x(value: float | None, base: float | None) -> str:
    if value is None or not base:
        return "–"
    r = value / base
    if r >= 10:
        return f"{r:.0f}×"
    return f"{r:.2g}×" if r < 0.1 else f"{r:.2f}×"


def _short_error(message: str) -> str:
    """OpenCV's error text without its leading '>' and its '(expected: ...)' tail."""
    return message.lstrip("> ").split(" (expected")[0].strip()[:90]


def _mono_rows(ctx: Context, key: str, label: str, paths: list[Path], board: Board, model: LensModel,
               target_holdout_px: float | None, fisheye_guess_px: float | None = None) -> tuple[list[list[str]], dict]:
    """Tutorial (11,11) and (5,5), epipolar, and epipolar's corners through the tutorial's leave-one-out."""
    n = len(paths)
    tut = tutorial.detect_chessboards([str(p) for p in paths], board.pattern_size)
    ctx.detections[_key("tutorial", board, paths)] = tut
    objp = tutorial.chessboard_points(board.cols, board.rows, board.pitch_m)
    fisheye = model is LensModel.FISHEYE
    facts: dict = {"n": n, "tut_found": tut.n_found}

    def fit(objs, imgs, size, guess):
        if fisheye:
            return tutorial.calibrate_fisheye(objs, imgs, size, f_guess_px=guess)
        return tutorial.calibrate_pinhole(objs, imgs, size)

    variants = [("tut11", 11, fisheye_guess_px), ("tut5", 5, fisheye_guess_px)]
    if fisheye:
        variants.append(("tut11_noguess", 11, None))
    for name, hw, guess in variants:
        imgs = tut.refined(hw)
        facts[name] = fit([objp] * len(imgs), imgs, tut.size, guess)
    b11, b5 = facts["tut11"].holdout_rms_px, facts["tut5"].holdout_rms_px

    def ratios(value):
        return f"{ratio_x(value, b11)} / {ratio_x(value, b5)}"

    rows = []
    for name, hw, guess in variants:
        res = facts[name]
        if fisheye:
            what = (f"tutorial: findChessboardCorners + cornerSubPix ({hw},{hw}) + fisheye.calibrate, "
                    + (f"K guess fx={guess:g}" if guess else "no K guess"))
        else:
            what = f"tutorial: findChessboardCorners + cornerSubPix ({hw},{hw}) + calibrateCamera"
        if res.error:
            failure = "fails: " + _short_error(res.error)
            rows.append([label, what, f"{tut.n_found}/{n}", failure] + ["–"] * 6 + [cmd(key)])
            continue
        loo = "leave-one-out" + (f" ({res.holdout_failed} folds failed)" if res.holdout_failed else "")
        rows.append([label, what, f"{tut.n_found}/{n}", num(res.rms_px), num(res.holdout_rms_px), loo,
                     ratios(res.holdout_rms_px), "–", "–", "–", cmd(key)])

    options = CalibrationOptions(model=model)
    t0 = time.perf_counter()
    dets = detect_images([str(p) for p in paths], board)
    cal = calibrate_camera(dets, board, options=options)
    facts["epipolar_s"] = time.perf_counter() - t0
    ctx.detections[_key("epipolar", board, paths)] = dets
    facts["cal"] = cal
    ok, target = None, "–"
    if target_holdout_px is not None:
        ok = cal.n_used == n and cal.holdout_rms_px is not None and cal.holdout_rms_px <= target_holdout_px
        target = f"{n}/{n}, held-out ≤ {target_holdout_px:g} px" + (", no user guess" if fisheye else "")
    rows.append([label, f"**epipolar**: detect_images + calibrate_camera (model {model})", f"{cal.n_used}/{n} used",
                 num(cal.rms_px), num(cal.holdout_rms_px), folds_label(cal, options), ratios(cal.holdout_rms_px),
                 str(cal.verdict), target, met(ok), cmd(key)])
    # epipolar's corners through exactly the tutorial's solver and leave-one-out
    objs, imgs = epipolar_objs_imgs(dets, board)
    size = next(d.image_size for d in dets if d.found).cv
    res = fit(objs, imgs, size, fisheye_guess_px)
    solver = f"fisheye.calibrate (K guess fx={fisheye_guess_px:g})" if fisheye else "calibrateCamera"
    rows.append([label, f"epipolar corners + tutorial {solver}", f"{len(objs)}/{n}", num(res.rms_px),
                 num(res.holdout_rms_px), "leave-one-out", ratios(res.holdout_rms_px), "–", "–", "–", cmd(key)])
    facts["epi_corners_tut"] = res
    return rows, facts


def section_mono_stereo(ctx: Context, key: str) -> list[str]:
    folder = ctx.data / "opencv_stereo_sample"
    out = ["### 1a. OpenCV sample stereo set (640x480, 9x6, 13 views per camera)", ""]
    if not folder.is_dir():
        return out + skipped("opencv_stereo_sample", folder)
    board = parse_board("chessboard:9x6:25mm")  # the square size is arbitrary: pixel errors do not depend on it
    rows, facts = [], {}
    for side in ("left", "right"):
        r, facts[side] = _mono_rows(ctx, key, side, images(folder, f"{side}*.jpg"), board, LensModel.STANDARD, 0.20)
        rows += r
    out += table(MONO_HEADER, rows) + [""]
    L, R = facts["left"], facts["right"]
    out.append(
        f"What this shows: the tutorial's (11,11) window gives held-out {num(L['tut11'].holdout_rms_px, 2)}/"
        f"{num(R['tut11'].holdout_rms_px, 2)} px (left/right); a (5,5) window gives "
        f"{num(L['tut5'].holdout_rms_px, 2)}/{num(R['tut5'].holdout_rms_px, 2)} px; epipolar, with no window to choose, "
        f"gives {num(L['cal'].holdout_rms_px, 2)}/{num(R['cal'].holdout_rms_px, 2)} px held-out with "
        f"{L['cal'].n_used}/{L['n']} and {R['cal'].n_used}/{R['n']} views used. Its corners through the tutorial's own "
        f"solver and leave-one-out give {num(L['epi_corners_tut'].holdout_rms_px, 2)}/"
        f"{num(R['epi_corners_tut'].holdout_rms_px, 2)} px"
        + (", so the gain comes from the corners, not from the error measure."
           if all(abs(x['epi_corners_tut'].holdout_rms_px - x['cal'].holdout_rms_px) < 0.02 for x in (L, R))
           else " (the two error measures differ here by more than 0.02 px)."))
    return out + [""]


def section_mono_fisheye(ctx: Context, key: str) -> list[str]:
    folder = ctx.data / "fisheye_stereo_sourishg"
    out = ["### 1b. Fisheye stereo set (960x600, 9x6, 24.23 mm, 29 views per camera), fisheye model", ""]
    if not folder.is_dir():
        return out + skipped("fisheye_stereo_sourishg", folder)
    board = parse_board("chessboard:9x6:24.23mm")
    rows, facts = [], {}
    for side in ("left", "right"):
        r, facts[side] = _mono_rows(ctx, key, side, images(folder, f"{side}*.jpg"), board, LensModel.FISHEYE, 0.25,
                                    fisheye_guess_px=250.0)
        rows += r
    out += table(MONO_HEADER, rows) + [""]
    L, R = facts["left"], facts["right"]
    noguess = L["tut11_noguess"].error or R["tut11_noguess"].error
    out.append(
        f"What this shows: the tutorial finds {L['tut_found']}/{L['n']} and {R['tut_found']}/{R['n']} boards "
        "(left/right). "
        f"Given fx = 250 px it reaches held-out {num(L['tut11'].holdout_rms_px, 2)}/{num(R['tut11'].holdout_rms_px, 2)} px "
        f"with the (11,11) window and {num(L['tut5'].holdout_rms_px, 2)}/{num(R['tut5'].holdout_rms_px, 2)} px with (5,5)"
        + (f"; without the guess fisheye.calibrate fails ({_short_error(noguess)})" if noguess else
           "; without the guess it also converged in this run")
        + f". epipolar, with no guess and no window to choose, uses {L['cal'].n_used}/{L['n']} and "
        f"{R['cal'].n_used}/{R['n']} views at held-out {num(L['cal'].holdout_rms_px, 2)}/"
        f"{num(R['cal'].holdout_rms_px, 2)} px (detection + calibration {L['epipolar_s']:.0f}/{R['epipolar_s']:.0f} s).")
    return out + [""]


# published / checked solutions for the 6 MP set (SOURCES.md section 3)
BOUGUET_6MP = {"fx": 2603.90, "fy": 2603.64, "cx": 1594.22, "cy": 949.73, "rms": None,
               "note": "Bouguet toolbox, 16 images (7 not in the data set); pixel error [1.169, 1.215]"}
OPENCV_SB_6MP = {"fx": 2588.8, "fy": 2589.3, "cx": 1597.9, "cy": 931.8, "rms": 1.57,
                 "note": "SOURCES.md check: findChessboardCornersSB + calibrateCamera, same 9 images"}


def section_mono_6mp(ctx: Context, key: str) -> list[str]:
    folder = ctx.data / "chessboard_6mp_visual_servoing"
    out = ["### 1c. 6 MP phone set (3264x1836, 8x6, 9 views), standard model", ""]
    if not folder.is_dir():
        return out + skipped("chessboard_6mp_visual_servoing", folder)
    board = parse_board("chessboard:8x6:25mm")  # square size not stated; pixel quantities do not depend on it
    paths = images(folder, "*.jpg")
    n = len(paths)
    tut = tutorial.detect_chessboards([str(p) for p in paths], board.pattern_size)
    objp = tutorial.chessboard_points(board.cols, board.rows, board.pitch_m)
    imgs = tut.refined(11)
    t11 = tutorial.calibrate_pinhole([objp] * len(imgs), imgs, tut.size)
    options = CalibrationOptions()
    dets = detect_images([str(p) for p in paths], board)
    cal = calibrate_camera(dets, board, options=options)
    c, s = cal.camera, cal.K_std
    header = ["solution", "views", "fx px", "fy px", "cx px", "cy px", "fit RMS px", "held-out RMS px",
              "command / source"]
    rows = [
        ["**epipolar** (± 1 std, " + cal.std_method + ")", f"{cal.n_used}/{n} used",
         f"{c.fx:.1f} ± {s[0, 0]:.1f}", f"{c.fy:.1f} ± {s[1, 1]:.1f}", f"{c.cx:.1f} ± {s[0, 2]:.1f}",
         f"{c.cy:.1f} ± {s[1, 2]:.1f}", num(cal.rms_px), num(cal.holdout_rms_px) + f" ({folds_label(cal, options)})",
         cmd(key)],
        ["tutorial: findChessboardCorners + cornerSubPix (11,11) + calibrateCamera", f"{tut.n_found}/{n}",
         f"{t11.K[0, 0]:.1f}", f"{t11.K[1, 1]:.1f}", f"{t11.K[0, 2]:.1f}", f"{t11.K[1, 2]:.1f}", num(t11.rms_px),
         num(t11.holdout_rms_px) + " (leave-one-out)", cmd(key)],
        ["Bouguet (published in the source repo)", "16", f"{BOUGUET_6MP['fx']:.2f}", f"{BOUGUET_6MP['fy']:.2f}",
         f"{BOUGUET_6MP['cx']:.2f}", f"{BOUGUET_6MP['cy']:.2f}", "1.17 / 1.22 (per axis)", "–", BOUGUET_6MP["note"]],
        ["OpenCV SB (checked when the data was collected)", "9", f"{OPENCV_SB_6MP['fx']:.1f}",
         f"{OPENCV_SB_6MP['fy']:.1f}", f"{OPENCV_SB_6MP['cx']:.1f}", f"{OPENCV_SB_6MP['cy']:.1f}", "1.57", "–",
         OPENCV_SB_6MP["note"]],
    ]
    out += table(header, rows) + [""]
    out.append(f"epipolar verdict: **{cal.verdict}**. Reasons:")
    out += [f"- [{r.severity}] `{r.code}`: {r.message}" for r in cal.reasons]
    out.append("")
    dfx = c.fx - BOUGUET_6MP["fx"]
    dcx = c.cx - BOUGUET_6MP["cx"]
    out.append(
        f"What this shows: on {cal.n_used} views epipolar's fx is {dfx:+.1f} px ({dfx / s[0, 0]:+.1f} std) and cx {dcx:+.1f} px "
        f"({dcx / s[0, 2]:+.1f} std) from the 16-view Bouguet solution, and its std (fx ± {s[0, 0]:.1f} px, "
        f"{100 * s[0, 0] / c.fx:.1f} %) says how little {cal.n_used} views pin down; the verdict is {cal.verdict}, with the "
        f"reasons above. The tutorial pipeline on the same images: fit {num(t11.rms_px, 2)} px, held-out "
        f"{num(t11.holdout_rms_px, 2)} px, against epipolar's {num(cal.rms_px, 2)} / {num(cal.holdout_rms_px, 2)} px.")
    return out + [""]


def section_mono_charuco(ctx: Context, key: str) -> list[str]:
    folder = ctx.data / "charuco_mono3d"
    out = ["### 1d. ChArUco 4K set (3840x2160, charuco:5x10:55mm:43mm:DICT_4X4_50:legacy, 13 views)", ""]
    if not folder.is_dir():
        return out + skipped("charuco_mono3d", folder)
    board = parse_board("charuco:5x10:55mm:43mm:DICT_4X4_50:legacy")
    # in-process timing works on a copy: Board caches OpenCV objects that cannot be pickled,
    # and detect_images must send the board to its worker processes
    timed_board = dataclasses.replace(board)
    paths = images(folder, "Calibration_*.jpg")
    n = len(paths)
    cv_board = tutorial.charuco_board((5, 10), 0.055, 0.043, cv2.aruco.DICT_4X4_50, legacy=True)
    cv_det = cv2.aruco.CharucoDetector(cv_board)
    grays = [read_image(p).image for p in paths]
    image_shape = grays[0].shape
    t_cv = [[] for _ in paths]
    t_epi = [[] for _ in paths]
    cv_found: list[tuple | None] = [None] * n
    with single_threaded():
        for _ in range(ctx.reps):
            for i, gray in enumerate(grays):
                t0 = time.perf_counter()
                corners, ids = tutorial.detect_charuco_one(cv_det, gray)
                t_cv[i].append(time.perf_counter() - t0)
                cv_found[i] = (corners, ids) if ids is not None else None
                t0 = time.perf_counter()
                detect_board(gray, timed_board)
                t_epi[i].append(time.perf_counter() - t0)
    del grays
    objs, imgs = [], []
    for item in cv_found:
        if item is None:
            continue
        o, p = cv_board.matchImagePoints(*item)
        objs.append(o.astype(np.float32))
        imgs.append(p.astype(np.float32))
    size = (int(image_shape[1]), int(image_shape[0]))
    cvfit = tutorial.calibrate_pinhole(objs, imgs, size)
    options = CalibrationOptions()
    dets = detect_images([str(p) for p in paths], board)
    cal = calibrate_camera(dets, board, options=options)
    cv_med, cv_max = median_max([min(t) for t in t_cv])
    ep_med, ep_max = median_max([min(t) for t in t_epi])
    n_cv_corners = sum(len(p) for p in imgs)
    n_ep_corners = sum(int(v.inlier.sum()) if v.inlier is not None else 0 for v in cal.used_views)
    header = ["pipeline", "boards found", "corners used", "fit RMS px", "held-out RMS px", "detection ms median / max",
              "epipolar faster by (median)", "target", "met?", "command"]
    ok = cal.n_used == n and ep_med <= 0.040
    e_objs, e_imgs = epipolar_objs_imgs(dets, board)
    e_fit = tutorial.calibrate_pinhole(e_objs, e_imgs, size)
    rows = [
        ["OpenCV: CharucoDetector.detectBoard (full res) + calibrateCamera", f"{len(objs)}/{n}", str(n_cv_corners),
         num(cvfit.rms_px), num(cvfit.holdout_rms_px) + " (leave-one-out)",
         f"{ms(cv_med, 0)} / {ms(cv_max, 0)}", "–", "–", "–", cmd(key)],
        ["**epipolar**: detect_images + calibrate_camera", f"{cal.n_used}/{n} used", str(n_ep_corners), num(cal.rms_px),
         num(cal.holdout_rms_px) + f" ({folds_label(cal, options)})", f"{ms(ep_med, 0)} / {ms(ep_max, 0)}",
         times_x(cv_med / ep_med), f"{n}/{n}, median ≤ 40 ms", met(ok), cmd(key)],
        ["epipolar corners + OpenCV calibrateCamera", f"{len(e_objs)}/{n}", str(sum(len(p) for p in e_imgs)),
         num(e_fit.rms_px), num(e_fit.holdout_rms_px) + " (leave-one-out)", "–", "–", "–", "–", cmd(key)],
    ]
    out += table(header, rows) + [""]
    out.append(
        f"Detection times: single-threaded (`cv2.setNumThreads(1)`), decode excluded, fastest of {ctx.reps} runs per "
        f"image, then median / max over the {n} images. epipolar verdict: {cal.verdict} "
        f"({'; '.join(r.code for r in cal.reasons)}).")
    out.append("")
    out.append(
        f"What this shows: both find {len(objs)}/{n} (OpenCV) and {cal.n_used}/{n} (epipolar) boards; epipolar's "
        f"median detection is {times_x(cv_med / ep_med)} faster than OpenCV's at full resolution "
        f"({ms(ep_med, 0)} against "
        f"{ms(cv_med, 0)} ms), {'within' if ep_med <= 0.040 else 'above'} the 40 ms target (max {ms(ep_max, 0)} ms). "
        f"Held-out RMS: epipolar {num(cal.holdout_rms_px, 2)} px, OpenCV {num(cvfit.holdout_rms_px, 2)} px; epipolar's "
        f"corners through OpenCV's solver and leave-one-out give {num(e_fit.holdout_rms_px, 2)} px.")
    return out + [""]


# --- 2. detection time --------------------------------------------------------------------

def _time(fn: Callable[..., object], *args) -> tuple[float, object]:
    t0 = time.perf_counter()
    r = fn(*args)
    return time.perf_counter() - t0, r


def section_detect_board(ctx: Context, key: str) -> list[str]:
    folder = ctx.data / "chessboard_6mp_visual_servoing"
    out = ["### 2a. Detection time per image, 6 MP with a board (3264x1836, 8x6, 9 images)", ""]
    if not folder.is_dir():
        return out + skipped("chessboard_6mp_visual_servoing", folder)
    board = parse_board("chessboard:8x6:25mm")
    grays = [read_image(p).image for p in images(folder, "*.jpg")]
    methods = {
        "classic findChessboardCorners, full res, default flags":
            lambda g: cv2.findChessboardCorners(g, board.pattern_size, None)[0],
        "findChessboardCornersSB, full res, default flags":
            lambda g: cv2.findChessboardCornersSB(g, board.pattern_size)[0],
        "**epipolar** detect_board": lambda g: detect_board(g, board).found,
    }
    times = {m: [[] for _ in grays] for m in methods}
    found = {m: [False] * len(grays) for m in methods}
    with single_threaded():
        for _ in range(ctx.reps):
            for i, g in enumerate(grays):
                for m, fn in methods.items():
                    t, ok = _time(fn, g)
                    times[m][i].append(t)
                    found[m][i] = bool(ok)
    stats = {m: median_max([min(t) for t in times[m]]) for m in methods}
    epi = "**epipolar** detect_board"
    header = ["method", "found", "median ms", "max ms", "epipolar faster by (median)", "target", "met?", "command"]
    rows = []
    for m in methods:
        med, mx = stats[m]
        is_epi = m == epi
        rows.append([m, f"{sum(found[m])}/{len(grays)}", ms(med, 0), ms(mx, 0),
                     "–" if is_epi else times_x(med / stats[epi][0]),
                     "median ≤ 50 ms" if is_epi else "–", met(med <= 0.050) if is_epi else "–", cmd(key)])
    out += table(header, rows) + [""]
    out.append(f"Single-threaded, decode excluded; per image the fastest of {ctx.reps} runs (the least disturbed by "
               "other load on the machine), then median and max over images.")
    out.append("")
    out.append(
        f"What this shows: epipolar's median is {ms(stats[epi][0], 0)} ms (max {ms(stats[epi][1], 0)} ms), "
        f"{times_x(stats[next(iter(methods))][0] / stats[epi][0])} the speed of the classic detector and "
        f"{times_x(list(stats.values())[1][0] / stats[epi][0])} that of SB at full resolution on the same images.")
    return out + [""]


def _noboard_images(ctx: Context, size: tuple[int, int]) -> tuple[list[tuple[str, np.ndarray]], list[str]]:
    """No-board grey images resized to ``size`` (w, h) from KITTI and Middlebury, and one of noise."""
    picks = [("kitti_odometry_stereo_chenjiahao", "image_2/000000.png"),
             ("kitti_odometry_stereo_chenjiahao", "image_2/000005.png"),
             ("middlebury", "Adirondack-2014Q/im0.png"),
             ("middlebury", "Pipes-2014Q/im0.png")]
    out, missing = [], []
    for folder, rel in picks:
        p = ctx.data / folder / rel
        if not p.is_file():
            missing.append(f"`{p}`")
            continue
        g = read_image(p).image
        out.append((f"{folder.split('_')[0]}/{rel}", cv2.resize(g, size, interpolation=cv2.INTER_CUBIC)))
    rng = np.random.default_rng(12345)
    out.append(("uniform random noise", rng.integers(0, 256, (size[1], size[0]), dtype=np.uint8)))
    notes = [f"_Skipped images (not found): {', '.join(missing)}._", ""] if missing else []
    return out, notes


def _time_noboard(ctx: Context, imgs: list[tuple[str, np.ndarray]], board: Board, *, baselines: bool):
    """Per image: {method: (seconds or inf, found)}."""
    per_image = []
    for name, g in imgs:
        res = {}
        npy = ctx.tmp / "noboard.npy"
        np.save(npy, g)
        if baselines:
            for method in ("classic", "sb"):
                t, ok, _capped = guarded.time_guarded(method, npy, board.pattern_size, reps=ctx.reps, cap_s=ctx.cap_s)
                res[method] = (min(t) if t else math.inf, ok)
        with single_threaded():
            ts, det = [], None
            for _ in range(ctx.reps):
                t, det = _time(detect_board, g, board)
                ts.append(t)
        res["epipolar"] = (min(ts), det)
        per_image.append((name, g.shape, res))
    return per_image


def section_detect_noboard(ctx: Context, key: str) -> list[str]:
    out = ["### 2b. Detection time per image, 6 MP with NO board (3264x1836, looking for 8x6)", ""]
    board = parse_board("chessboard:8x6:25mm")
    imgs, notes = _noboard_images(ctx, (3264, 1836))
    out += notes
    per_image = _time_noboard(ctx, imgs, board, baselines=True)
    header = ["image (resized to 3264x1836)", "classic full res ms", "SB full res ms", "epipolar ms",
              "epipolar outcome", "command"]
    rows = []
    for name, _, res in per_image:
        det = res["epipolar"][1]
        fp = [m for m in ("classic", "sb") if res[m][1]]
        rows.append([name, ms(res["classic"][0], ctx.cap_s) + (" (found!)" if "classic" in fp else ""),
                     ms(res["sb"][0], ctx.cap_s) + (" (found!)" if "sb" in fp else ""),
                     ms(res["epipolar"][0], 0), f"{det.status}" if not det.found else "**found (false)**", cmd(key)])
    out += table(header, rows) + [""]
    summary = []
    stats = {}
    labels = {"classic": "classic findChessboardCorners, full res", "sb": "findChessboardCornersSB, full res",
              "epipolar": "**epipolar** detect_board"}
    for m in labels:
        stats[m] = median_max([r[m][0] for _, _, r in per_image])
    for m, label in labels.items():
        med, mx = stats[m]
        is_epi = m == "epipolar"
        summary.append([label, ms(med, ctx.cap_s), ms(mx, ctx.cap_s),
                        "–" if is_epi else (times_x(med / stats['epipolar'][0]) if math.isfinite(med)
                                            else "> " + times_x(ctx.cap_s / stats['epipolar'][0])),
                        "max ≤ 150 ms" if is_epi else "–", met(mx <= 0.150) if is_epi else "–", cmd(key)])
    out += table(["method", "median ms", "max ms", "epipolar faster by (median)", "target", "met?", "command"], summary)
    out.append("")
    out.append(f"Baselines run in a subprocess per image and method, single-threaded, stopped at a {ctx.cap_s:g} s cap "
               f"('> {ctx.cap_s:g} s'); up to {ctx.reps} runs each, fastest per image. epipolar: in-process, "
               f"single-threaded, fastest of {ctx.reps} runs, right after the baselines on the same image.")
    out.append("")
    n_capped = sum(math.isinf(r["classic"][0]) for _, _, r in per_image)
    out.append(
        f"What this shows: with no board in view epipolar answers in at most {ms(stats['epipolar'][1], 0)} ms "
        f"(median {ms(stats['epipolar'][0], 0)} ms); SB at full resolution takes {ms(stats['sb'][0], ctx.cap_s)} ms "
        f"(median) and the classic detector {ms(stats['classic'][0], ctx.cap_s)} ms, with {n_capped} of "
        f"{len(per_image)} images stopped at the {ctx.cap_s:g} s cap.")
    return out + [""]


def section_detect_12mp(ctx: Context, key: str) -> list[str]:
    out = ["### 2c. Detection time, 12 MP with NO board (4000x3000, looking for 8x6)", ""]
    board = parse_board("chessboard:8x6:25mm")
    imgs, notes = _noboard_images(ctx, (4000, 3000))
    photos = [im for im in imgs[:-1] if im[0].startswith("middlebury")] or imgs[:-1]
    imgs = photos[:1] + imgs[-1:]  # one photograph (when there is one), one noise image
    out += notes
    per_image = _time_noboard(ctx, imgs, board, baselines=True)
    header = ["image (resized to 4000x3000)", "classic full res ms", "SB full res ms", "epipolar ms",
              "epipolar outcome", "epipolar faster than SB by", "target", "met?", "command"]
    rows = []
    for name, _, res in per_image:
        det = res["epipolar"][1]
        e = res["epipolar"][0]
        rows.append([name, ms(res["classic"][0], ctx.cap_s), ms(res["sb"][0], ctx.cap_s), ms(e, 0),
                     f"{det.status}" if not det.found else "**found (false)**",
                     times_x(res["sb"][0] / e) if math.isfinite(res["sb"][0]) else "> " + times_x(ctx.cap_s / e),
                     "≤ ~1 s", met(e <= 1.0), cmd(key)])
    out += table(header, rows) + [""]
    worst = max(r["epipolar"][0] for _, _, r in per_image)
    out.append(f"Same method as 2b (baselines capped at {ctx.cap_s:g} s). What this shows: at 12 MP epipolar needs at "
               f"most {ms(worst, 0)} ms to say there is no board.")
    return out + [""]


def _reference_corners(gray: np.ndarray, board: Board,
                       options: DetectOptions) -> tuple[np.ndarray, np.ndarray] | None:
    """Full-res findChessboardCorners + cornerSubPix with epipolar's per-corner window rule."""
    ok, c = cv2.findChessboardCorners(gray, board.pattern_size, None)
    if not ok:
        return None
    pts = c.reshape(-1, 2).astype(np.float64)
    cols, rows = board.pattern_size
    half = half_windows(grid_spacing(pts, cols, rows), options.window_fraction, options)
    return subpix(gray, pts, half), half


def section_detect_accuracy(ctx: Context, key: str) -> list[str]:
    folder = ctx.data / "chessboard_6mp_visual_servoing"
    title = "### 2d. Corner accuracy at 6 MP: epipolar (coarse find + full-res refinement) against a full-res reference"
    out = [title, ""]
    if not folder.is_dir():
        return out + skipped("chessboard_6mp_visual_servoing", folder)
    board = parse_board("chessboard:8x6:25mm")
    options = DetectOptions()
    rows, all_d, windows = [], [], []
    for p in images(folder, "*.jpg"):
        gray = read_image(p).image
        det = detect_board(gray, board, options=options)
        ref = _reference_corners(gray, board, options)
        if ref is None or not det.found:
            note = "reference not found" if ref is None else str(det.status)
            rows.append([p.name, "–", "–", "–", "–", note, cmd(key)])
            continue
        ref_pts, half = ref
        windows += [int(half.min()), int(half.max())]
        dist = np.linalg.norm(det.corners_px[:, None, :] - ref_pts[None, :, :], axis=2).min(axis=1)
        all_d.append(dist)
        rows.append([p.name, f"{len(dist)}/{board.n_points}", f"{half.min()}–{half.max()}", num(float(np.median(dist))),
                     num(float(dist.max())), det.detector, cmd(key)])
    all_at_cap = bool(windows) and min(windows) == max(windows) == options.max_half_window_px
    if all_d:
        d = np.concatenate(all_d)
        rows.append(["**all images**", f"{len(d)}", "–", num(float(np.median(d))), f"**{num(float(d.max()))}**",
                     f"target max ≤ 0.05 px: {met(float(d.max()) <= 0.05)}", cmd(key)])
    out += table(["image", "corners compared", "half-window px", "median distance px", "max distance px",
                  "epipolar detector / note", "command"], rows) + [""]
    if all_d:
        out.append(
            f"Reference: `findChessboardCorners` (default flags) at full resolution + `cornerSubPix` with the same "
            f"per-corner half-window (round({options.window_fraction:g} × local square side), clipped to "
            f"2–{options.max_half_window_px} px; EPS+COUNT 50, 1e-3). Corners matched to the nearest reference "
            + (f"corner. Every corner here got the {options.max_half_window_px}-px cap as its half-window. "
               if all_at_cap else "corner. ")
            + "What this shows: epipolar's corners (found on a reduced copy, refined at full resolution) lie "
            f"within {num(float(d.max()))} px (median {num(float(np.median(d)))} px) of the full-resolution refinement, "
            f"over {len(d)} corners.")
    return out + [""]


# --- 3. synthetic consistency -------------------------------------------------------------

PARAMS = ("fx", "fy", "cx", "cy")


def _k4(K: np.ndarray) -> np.ndarray:
    return np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2]])


def section_synth_projected(ctx: Context, key: str, *, n_seeds: int = 20, n_views: int = 20,
                            noise_px: float = 0.2) -> list[str]:
    out = [f"### 3a. Are the reported std honest? {n_seeds} seeds, {n_views} projected views, {noise_px} px noise", ""]
    camera = synth.demo_camera(LensModel.STANDARD)
    board = parse_board("chessboard:9x6:25mm")
    truth = _k4(camera.K)
    z_epi, z_cv, e_epi, e_cv, methods = [], [], [], [], set()
    for seed in range(n_seeds):
        rng = np.random.default_rng(seed)
        poses = synth.random_board_poses(camera, board, n_views, rng=rng)
        dets = []
        for k, pose in enumerate(poses):
            ids, px = synth.board_corners_px(camera, board, pose)
            dets.append(Detection(f"view_{k:03d}", DetectionStatus.FOUND, None, camera.image_size,
                                  px + rng.normal(0.0, noise_px, px.shape), ids, "synthetic"))
        cal = calibrate_camera(dets, board)
        methods.add(cal.std_method)
        est = _k4(cal.camera.K)
        std = _k4(cal.K_std)
        z_epi.append((est - truth) / std)
        e_epi.append(est - truth)
        objs, imgs = epipolar_objs_imgs(dets, board)
        K, _, std_cv, _ = tutorial.calibrate_pinhole_extended(objs, imgs, camera.image_size.cv)
        z_cv.append((_k4(K) - truth) / std_cv[:4])
        e_cv.append(_k4(K) - truth)
    z_epi, z_cv = np.array(z_epi), np.array(z_cv)
    e_epi, e_cv = np.array(e_epi), np.array(e_cv)
    rms_z = np.sqrt(np.mean(z_epi**2, axis=0))
    rms_zcv = np.sqrt(np.mean(z_cv**2, axis=0))
    rows = []
    for j, p in enumerate(PARAMS):
        ok = 0.7 <= rms_z[j] <= 1.5
        rows.append([p, f"{truth[j]:.2f}", num(float(np.sqrt(np.mean(e_epi[:, j] ** 2))), 2),
                     num(float(np.sqrt(np.mean((e_epi[:, j] / z_epi[:, j]) ** 2))), 2), f"**{rms_z[j]:.2f}**",
                     num(float(np.sqrt(np.mean(e_cv[:, j] ** 2))), 2),
                     num(float(np.sqrt(np.mean((e_cv[:, j] / z_cv[:, j]) ** 2))), 2), f"{rms_zcv[j]:.2f}",
                     "0.7–1.5", met(ok), cmd(key)])
    header = ["parameter", "truth px", "epipolar RMS error px", "epipolar RMS std px", "epipolar RMS z",
              "OpenCV RMS error px", "OpenCV RMS std px", "OpenCV RMS z", "target (epipolar z)", "met?", "command"]
    out += table(header, rows) + [""]
    out.append(
        f"z = (estimate − truth) / reported std, RMS over {n_seeds} seeds; camera `synth.demo_camera('standard')` "
        f"(1280x960), chessboard 9x6, poses `synth.random_board_poses`, projected truth + {noise_px} px Gaussian "
        f"noise. epipolar: `calibrate_camera` (std: {', '.join(sorted(methods))}). OpenCV: `calibrateCameraExtended` "
        "on the same points (its stdDeviationsIntrinsics).")
    out.append("")
    out.append(
        f"What this shows: an honest std gives RMS z ≈ 1. epipolar's RMS z is "
        f"{', '.join(f'{p} {rms_z[j]:.2f}' for j, p in enumerate(PARAMS))}; OpenCV's own std gives "
        f"{', '.join(f'{p} {rms_zcv[j]:.2f}' for j, p in enumerate(PARAMS))} on the same data.")
    return out + [""]


def _nearest_error(found: np.ndarray, truth: np.ndarray) -> np.ndarray:
    return np.linalg.norm(found[:, None, :] - truth[None, :, :], axis=2).min(axis=1)


def section_synth_rendered(ctx: Context, key: str, *, n_views: int = 20, noise_grey: float = 1.0) -> list[str]:
    out = [f"### 3b. One rendered set end to end: {n_views} views 1280x960, noise {noise_grey} grey level", ""]
    camera = synth.demo_camera(LensModel.STANDARD)
    board = parse_board("chessboard:9x6:25mm")
    folder = ctx.tmp / "rendered"
    sset = synth.render_calibration_set(camera, board, folder, n_views=n_views, seed=0,
                                        options=synth.RenderOptions(noise_sigma=noise_grey))
    paths = [str(p) for p in sset.image_paths]
    truth_px = {str(folder / v.name): v.corners_px for v in sset.views}
    truth = _k4(camera.K)
    # epipolar
    dets = detect_images(paths, board)
    cal = calibrate_camera(dets, board)
    est, std = _k4(cal.camera.K), _k4(cal.K_std)
    err_epi = np.concatenate([_nearest_error(d.corners_px, truth_px[d.name]) for d in dets if d.found])
    # tutorial
    tut = tutorial.detect_chessboards(paths, board.pattern_size)
    imgs = tut.refined(11)
    objp = tutorial.chessboard_points(board.cols, board.rows, board.pitch_m)
    K, dist_cv, std_cv, rms_cv = tutorial.calibrate_pinhole_extended([objp] * len(imgs), imgs, tut.size)
    found_names = [n for n, r in zip(tut.names, tut.raw) if r is not None]
    err_tut = np.concatenate([_nearest_error(p.reshape(-1, 2), truth_px[n]) for n, p in zip(found_names, imgs)])
    est_cv, std_cv4 = _k4(K), std_cv[:4]
    rows = []
    for j, p in enumerate(PARAMS):
        rows.append([p, f"{truth[j]:.2f}", f"{est[j]:.2f} ± {std[j]:.2f}", f"{est[j] - truth[j]:+.2f}",
                     f"{(est[j] - truth[j]) / std[j]:+.2f}", f"{est_cv[j]:.2f} ± {std_cv4[j]:.2f}",
                     f"{est_cv[j] - truth[j]:+.2f}", f"{(est_cv[j] - truth[j]) / std_cv4[j]:+.2f}", cmd(key)])
    for j, name in enumerate(("k1", "k2")):
        t = camera.dist[j]
        rows.append([name, f"{t:.4f}", f"{cal.camera.dist[j]:.4f} ± {cal.dist_std[j]:.4f}",
                     f"{cal.camera.dist[j] - t:+.4f}", f"{(cal.camera.dist[j] - t) / cal.dist_std[j]:+.2f}",
                     f"{dist_cv[j]:.4f} ± {std_cv[4 + j]:.4f}", f"{dist_cv[j] - t:+.4f}",
                     f"{(dist_cv[j] - t) / std_cv[4 + j]:+.2f}", cmd(key)])
    header = ["parameter", "truth", "epipolar est ± std", "error", "error / std", "tutorial est ± std (OpenCV)",
              "error", "error / std", "command"]
    out += table(header, rows) + [""]
    summary = [
        ["**epipolar** detect_images + calibrate_camera", f"{cal.n_used}/{n_views}", num(cal.rms_px),
         num(float(np.sqrt(np.mean(err_epi**2)))), num(float(err_epi.max())),
         f"{cal.verdict} ({', '.join(r.code for r in cal.reasons)})", cmd(key)],
        ["tutorial: findChessboardCorners + cornerSubPix (11,11) + calibrateCameraExtended", f"{tut.n_found}/{n_views}",
         num(rms_cv), num(float(np.sqrt(np.mean(err_tut**2)))), num(float(err_tut.max())), "–", cmd(key)],
    ]
    out += table(["pipeline", "boards", "fit RMS px", "corner error vs truth RMS px", "max px", "verdict", "command"],
                 summary) + [""]
    worst_z = max(abs((est[j] - truth[j]) / std[j]) for j in range(4))
    out.append(
        "Rendered by `synth.render_calibration_set(demo_camera('standard'), chessboard 9x6, "
        f"n_views={n_views}, seed=0, "
        f"RenderOptions(noise_sigma={noise_grey}))`. What this shows: end to end on rendered pixels, epipolar's "
        f"corners are {num(float(np.sqrt(np.mean(err_epi**2))))} px RMS from the truth (tutorial "
        f"{num(float(np.sqrt(np.mean(err_tut**2))))} px), and its fx, fy, cx, cy errors are within "
        f"{worst_z:.1f} reported std of the truth.")
    return out + [""]


# --- 4. stereo calibration ----------------------------------------------------------------

STEREO_HEADER = ["pipeline", "corners", "pairs used", "stereo RMS px", "epipolar error mean px",
                 "rectified vertical error median / p95 px", "baseline", "verdict", "target", "met?", "command"]


@dataclass
class StereoInputs:
    """One real stereo set as both pipelines see it: the pairs, OpenCV's raw corners, epipolar's detections."""

    pairs: list[StereoPair]
    board: Board
    tut_left: tutorial.TutorialDetections
    tut_right: tutorial.TutorialDetections
    dets_left: list[Detection]
    dets_right: list[Detection]

    @property
    def n(self) -> int:
        return len(self.pairs)

    @property
    def size(self) -> tuple[int, int]:
        return self.tut_left.size


def _stereo_inputs(ctx: Context, folder: Path, board: Board) -> StereoInputs:
    """Pairs by file number, and both pipelines' detections (reused from the mono part when it ran)."""
    pairs = pair_files(str(folder / "left*"), str(folder / "right*"))
    left = [p.left_path for p in pairs]
    right = [p.right_path for p in pairs]
    return StereoInputs(pairs, board, tutorial_detect_cached(ctx, left, board),
                        tutorial_detect_cached(ctx, right, board), detect_cached(ctx, left, board),
                        detect_cached(ctx, right, board))


@dataclass
class PlainStereo:
    """The plain-OpenCV stereo pipeline on one set of corners, and the rig's figures measured by epipolar."""

    fit: tutorial.TutorialStereo
    rig: StereoRig | None
    check: StereoCalibration | None
    check_error: str | None = None


def _as_detections(names: list[str], corners: list[np.ndarray | None], size: tuple[int, int]) -> list[Detection]:
    """Corners in board order (or None) as Detections, so that epipolar's checks can measure any rig."""
    out = []
    for name, c in zip(names, corners):
        if c is None:
            out.append(Detection(name, DetectionStatus.NO_BOARD, "not found", ImageSize(*size)))
        else:
            px = np.asarray(c, dtype=np.float64).reshape(-1, 2)
            out.append(Detection(name, DetectionStatus.FOUND, None, ImageSize(*size), px, np.arange(len(px)),
                                 "classic"))
    return out


def _plain_stereo(inp: StereoInputs, left: list[np.ndarray | None], right: list[np.ndarray | None], *,
                  model: LensModel, f_guess_px: float | None = None) -> PlainStereo:
    """Mono calibrations on each camera's found views, stereoCalibrate(FIX_INTRINSIC) on the pairs found in both.

    ``left``/``right``: per pair, full-board corners in board order, or None.
    """
    objp = inp.board.points_board.astype(np.float32)
    found_l = [c for c in left if c is not None]
    found_r = [c for c in right if c is not None]
    slot_l = {k: j for j, k in enumerate(k for k, c in enumerate(left) if c is not None)}
    slot_r = {k: j for j, k in enumerate(k for k, c in enumerate(right) if c is not None)}
    pairs = [(slot_l[k], slot_r[k]) for k in range(inp.n) if k in slot_l and k in slot_r]
    if model is LensModel.FISHEYE:
        fit = tutorial.calibrate_stereo_fisheye(objp, found_l, found_r, pairs, inp.size, f_guess_px=f_guess_px)
    else:
        fit = tutorial.calibrate_stereo_pinhole(objp, found_l, found_r, pairs, inp.size)
    if fit.error:
        return PlainStereo(fit, None, None)
    size = ImageSize(*inp.size)
    rig = StereoRig(CameraModel(size, model, fit.left.K, fit.left.dist),
                    CameraModel(size, model, fit.right.K, fit.right.dist), Pose(fit.R, fit.T))
    try:
        check = check_stereo(rig, _as_detections([str(p.left_path) for p in inp.pairs], left, inp.size),
                             _as_detections([str(p.right_path) for p in inp.pairs], right, inp.size), inp.board)
    except EpipolarError as exc:
        return PlainStereo(fit, rig, None, str(exc))
    return PlainStereo(fit, rig, check)


def _tutorial_corners(tut: tutorial.TutorialDetections, half_window: int) -> list[np.ndarray | None]:
    refined = iter(tut.refined(half_window))
    return [next(refined) if r is not None else None for r in tut.raw]


def _epipolar_corners(dets: list[Detection], board: Board) -> list[np.ndarray | None]:
    """epipolar's corners in board order, for full boards (others None)."""
    out = []
    for d in dets:
        if not d.found or len(d.ids) != board.n_points:
            out.append(None)
            continue
        px = np.empty((board.n_points, 2))
        px[np.asarray(d.ids)] = d.corners_px
        out.append(px.astype(np.float32).reshape(-1, 1, 2))
    return out


def _baseline_text(baseline_m: float | None, board: Board, squares: bool) -> str:
    if baseline_m is None or not math.isfinite(baseline_m):
        return "–"
    text = f"{1000 * baseline_m:.1f} mm"
    return f"{baseline_m / board.pitch_m:.3f} squares ({text} at {1000 * board.pitch_m:g} mm)" if squares else text


def _plain_row(label: str, corners: str, res: PlainStereo, inp: StereoInputs, *, squares: bool, key: str) -> list[str]:
    fit = res.fit
    if fit.error:
        return [label, corners, f"{fit.n_pairs}/{inp.n}", "fails: " + _short_error(fit.error)] + ["–"] * 6 + [cmd(key)]
    if res.check is None:
        epi, vert = "–", f"– ({res.check_error})"
    else:
        epi = num(res.check.epipolar_error_px.mean)
        vert = f"{num(res.check.vertical_error_px.median)} / {num(res.check.vertical_error_px.p95)}"
    return [label, corners, f"{fit.n_pairs}/{inp.n}", num(fit.rms_px), epi, vert,
            _baseline_text(float(np.linalg.norm(fit.T)), inp.board, squares), "–", "–", "–", cmd(key)]


def _epipolar_row(res: StereoCalibration, inp: StereoInputs, model: LensModel, *, squares: bool, target: str,
                  ok: bool | None, key: str) -> list[str]:
    v = res.vertical_error_px
    return [f"**epipolar**: detect_images + calibrate_stereo (model {model}, defaults)", "epipolar's",
            f"{res.n_used}/{inp.n}", num(res.rms_px), num(res.epipolar_error_px.mean),
            f"{num(v.median)} / {num(v.p95)}", _baseline_text(res.rig.baseline_m, inp.board, squares),
            f"{res.verdict}", target, met(ok), cmd(key)]


def _reason_lines(res: StereoCalibration) -> list[str]:
    return [f"- [{r.severity}] `{r.code}`: {r.message}" for r in res.reasons]


def _codes(res: StereoCalibration, *, with_info: bool = False) -> list[str]:
    """Reason codes in order, each once (info ones only when asked)."""
    codes = [r.code for r in res.reasons if with_info or r.severity is not Severity.INFO]
    return list(dict.fromkeys(codes))


def _mono_rms(res: PlainStereo) -> str:
    f = res.fit
    return f"{num(f.left.rms_px, 2)}/{num(f.right.rms_px, 2)} px"


def section_stereo_sample(ctx: Context, key: str) -> list[str]:
    folder = ctx.data / "opencv_stereo_sample"
    out = ["### 4a. OpenCV sample stereo set (640x480, 9x6, 13 pairs), standard model", ""]
    if not folder.is_dir():
        return out + skipped("opencv_stereo_sample", folder)
    board = parse_board("chessboard:9x6:25mm")  # the square size is not known: the baseline is also given in squares
    inp = _stereo_inputs(ctx, folder, board)
    model = LensModel.STANDARD
    plain = {hw: _plain_stereo(inp, _tutorial_corners(inp.tut_left, hw), _tutorial_corners(inp.tut_right, hw),
                               model=model) for hw in (11, 5)}
    epi_corners = _plain_stereo(inp, _epipolar_corners(inp.dets_left, board), _epipolar_corners(inp.dets_right, board),
                                model=model)
    res = calibrate_stereo(inp.dets_left, inp.dets_right, board, options=StereoOptions(model=model))
    n = inp.n
    ok = (res.n_used == n and res.rms_px <= 0.20 and res.vertical_error_px.median <= 0.10
          and res.verdict is Verdict.GOOD)
    rows = [
        _plain_row(f"tutorial: findChessboardCorners + cornerSubPix ({hw},{hw}) + calibrateCamera ×2 + "
                   "stereoCalibrate(FIX_INTRINSIC)", f"OpenCV ({hw},{hw})", plain[hw], inp, squares=True, key=key)
        for hw in (11, 5)]
    rows.append(_plain_row("epipolar corners + the same calibrateCamera ×2 + stereoCalibrate(FIX_INTRINSIC)",
                           "epipolar's", epi_corners, inp, squares=True, key=key))
    rows.append(_epipolar_row(res, inp, model, squares=True, ok=ok, key=key,
                              target=f"{n}/{n}, RMS ≤ 0.20 px, vertical median ≤ 0.10 px, good"))
    rows.append(["mrcal joint solve (quoted in issue 3, not run here)", "mrcal's", "13/13", "0.21", "–", "–", "–", "–",
                 "–", "–", "issue 3"])
    out += table(STEREO_HEADER, rows) + [""]
    out.append(
        "Corners: the plain rows use OpenCV's own (findChessboardCorners + cornerSubPix with the window named), the "
        "epipolar rows `detect_images`'s; both are reused from part 1 when it ran in the same invocation (detection "
        "is not what this part measures). "
        f"Pairs by file number (`pair_files`). Quoted in issue 3 for the plain pipeline: 0.45 px with the (11,11) window, "
        f"0.22 px with (5,5). Epipolar error and rectified vertical error of the plain-OpenCV rows are measured by "
        f"`check_stereo` on that row's rig and corners (the same code as epipolar's own row; vertical error "
        f"through `rectify_calibrated`, i.e. `cv2.stereoRectify` + `cv2.undistortPoints`). The reference solution "
        f"(SOURCES.md: OpenCV's stereo_calib sample) has |T| = 3.343 squares. Mono RMS of the plain pipeline "
        f"(left/right): (11,11) {_mono_rms(plain[11])}, (5,5) {_mono_rms(plain[5])}.")
    out.append("")
    out.append(f"epipolar verdict: **{res.verdict}**. Reasons:")
    out += _reason_lines(res)
    out.append("")
    p11, p5, pe = plain[11].fit, plain[5].fit, epi_corners.fit
    out.append(
        f"What this shows: on the same {n} pairs the plain pipeline reaches a stereo RMS of {num(p11.rms_px, 2)} px "
        f"with the tutorial window and {num(p5.rms_px, 2)} px with (5,5) (vertical error median "
        f"{num(plain[11].check.vertical_error_px.median if plain[11].check else None, 3)} / "
        f"{num(plain[5].check.vertical_error_px.median if plain[5].check else None, 3)} px); epipolar, with no window "
        f"to choose, gives {num(res.rms_px, 3)} px on {res.n_used}/{n} pairs, a rectified vertical error of "
        f"{num(res.vertical_error_px.median, 3)} px (median) and the verdict {res.verdict}. Its corners through the "
        f"plain solver give {num(pe.rms_px, 3)} px: of the {num(p5.rms_px - res.rms_px, 3)} px it gains over the "
        f"(5,5) window, {num(p5.rms_px - pe.rms_px, 3)} px come from the corners and "
        f"{num(pe.rms_px - res.rms_px, 3)} px from the joint solve (intrinsics refined with the rig).")
    return out + [""]


def _dropped_lines(res: StereoCalibration) -> list[str]:
    return [f"- `{Path(p.left_name).name}` / `{Path(p.right_name).name}`: {p.reason}"
            + (f" (against the final rig, its board posed from the left view: {p.rms_px:.2f} px)"
               if p.rms_px is not None else "")
            for p in res.pairs if not p.used]


def section_stereo_fisheye(ctx: Context, key: str) -> list[str]:
    folder = ctx.data / "fisheye_stereo_sourishg"
    out = ["### 4b. Fisheye stereo set (960x600, 9x6, 24.23 mm, 29 pairs), fisheye model", ""]
    if not folder.is_dir():
        return out + skipped("fisheye_stereo_sourishg", folder)
    board = parse_board("chessboard:9x6:24.23mm")
    inp = _stereo_inputs(ctx, folder, board)
    model = LensModel.FISHEYE
    guess = 250.0
    plain = {hw: _plain_stereo(inp, _tutorial_corners(inp.tut_left, hw), _tutorial_corners(inp.tut_right, hw),
                               model=model, f_guess_px=guess) for hw in (5, 11)}
    epi_corners = _plain_stereo(inp, _epipolar_corners(inp.dets_left, board), _epipolar_corners(inp.dets_right, board),
                                model=model, f_guess_px=guess)
    res = calibrate_stereo(inp.dets_left, inp.dets_right, board, options=StereoOptions(model=model))
    n = inp.n
    ok = res.n_used == n and res.rms_px <= 0.40
    what = f"fisheye.calibrate ×2 (K guess fx={guess:g}, RECOMPUTE_EXTRINSIC\\|FIX_SKEW) + fisheye.stereoCalibrate(FIX_INTRINSIC)"
    rows = [_plain_row(f"tutorial: findChessboardCorners + cornerSubPix ({hw},{hw}) + {what}", f"OpenCV ({hw},{hw})",
                       plain[hw], inp, squares=False, key=key) for hw in (5, 11)]
    rows.append(_plain_row(f"epipolar corners + the same {what}", "epipolar's", epi_corners, inp, squares=False,
                           key=key))
    rows.append(_epipolar_row(res, inp, model, squares=False, ok=ok, key=key, target=f"{n}/{n}, RMS ≤ 0.40 px"))
    out += table(STEREO_HEADER, rows) + [""]
    out.append(
        "Corners and pairs as in 4a. Quoted in issue 3 for the plain pipeline: 0.53 px with (5,5), 3.0 px with the "
        "tutorial window. The plain rows' "
        "epipolar and vertical errors are measured by `check_stereo` on their rig and corners (fisheye: the epipolar "
        "error is the angle to the epipolar plane times the focal length; the rectification is epipolar's, because "
        "`cv2.fisheye.stereoRectify` picks a focal length near 0 px on this set). Mono RMS of the plain pipeline "
        f"(left/right): (5,5) {_mono_rms(plain[5])}, (11,11) {_mono_rms(plain[11])}. The source repo's README gives "
        "no baseline; epipolar's tests expect 110 mm ± 2 %.")
    out.append("")
    dropped = _dropped_lines(res)
    if dropped:
        out.append(f"Pairs epipolar did not use ({len(dropped)} of {n}):")
        out += dropped
        out.append("")
    out.append(f"epipolar verdict: **{res.verdict}**. Reasons:")
    out += _reason_lines(res)
    out.append("")
    p5, p11 = plain[5].fit, plain[11].fit
    plain11 = (f"fails ({_short_error(p11.error)})" if p11.error else f"gives {num(p11.rms_px, 2)} px")
    out.append(
        "What this shows: the plain fisheye pipeline needs a focal-length guess and a small window: with (5,5) it "
        + (f"fails ({_short_error(p5.error)})" if p5.error else f"gives {num(p5.rms_px, 2)} px on {p5.n_pairs} pairs")
        + f"; with the tutorial (11,11) window it {plain11}. epipolar, with no guess, uses {res.n_used}/{n} pairs at "
        f"{num(res.rms_px, 3)} px ({'meets' if ok else 'misses'} the target of all {n} pairs at ≤ 0.40 px"
        + ("" if ok else f": it drops {n - res.n_used} pair(s), listed above with the reason") + "); the same "
        f"{n} pairs with epipolar's corners through the plain solver give "
        + (f"{num(epi_corners.fit.rms_px, 3)} px" if not epi_corners.fit.error else "a failure")
        + f". Verdict {res.verdict} ({', '.join(_codes(res))}).")
    return out + [""]


def section_stereo_webcam(ctx: Context, key: str) -> list[str]:
    folder = ctx.data / "stereo_webcam_1280x720_bakaaayush"
    out = ["### 4c. Webcam rig (two HP w100, 1280x720, 7x10, 23 mm, 12 pairs): a bad rig must come out poor", ""]
    if not folder.is_dir():
        return out + skipped("stereo_webcam_1280x720_bakaaayush", folder)
    board = parse_board("chessboard:7x10:23mm")
    inp = _stereo_inputs(ctx, folder, board)
    model = LensModel.STANDARD
    plain = {hw: _plain_stereo(inp, _tutorial_corners(inp.tut_left, hw), _tutorial_corners(inp.tut_right, hw),
                               model=model) for hw in (11, 5)}
    res = calibrate_stereo(inp.dets_left, inp.dets_right, board, options=StereoOptions(model=model))
    codes = _codes(res)
    ok = res.verdict is Verdict.POOR
    rows = [
        _plain_row(f"tutorial: findChessboardCorners + cornerSubPix ({hw},{hw}) + calibrateCamera ×2 + "
                   "stereoCalibrate(FIX_INTRINSIC)", f"OpenCV ({hw},{hw})", plain[hw], inp, squares=False, key=key)
        for hw in (11, 5)]
    rows.append(_epipolar_row(res, inp, model, squares=False, ok=ok, key=key, target="verdict poor, with the cause"))
    out += table(STEREO_HEADER, rows) + [""]
    out.append(
        f"Pairs by the timestamp in the file names (`pair_files`). SOURCES.md quotes 15.2 px for the plain pipeline on "
        f"this subset; the source repo's own calibration has 21.5 px. Mono RMS of the plain pipeline (left/right): "
        f"(11,11) {_mono_rms(plain[11])}, (5,5) {_mono_rms(plain[5])}. The plain pipeline prints its RMS and nothing "
        "else.")
    out.append("")
    out.append(f"epipolar verdict: **{res.verdict}**. Reasons:")
    out += _reason_lines(res)
    out.append("")
    unsync = any(r.code == "stereo-rms" and "not synchronised" in r.message for r in res.reasons)
    out.append(
        f"What this shows: plain OpenCV returns a rig with a stereo RMS of {num(plain[11].fit.rms_px, 1)} px and no "
        f"judgement; epipolar calls the same images **{res.verdict}**, with the reason codes {', '.join(codes)}"
        + (" (the stereo-rms reason names the cause: each camera alone fits far better, so the cameras are probably "
           "not synchronised)." if unsync else ".")
        + f" Its own stereo RMS ({num(res.rms_px, 1)} px) is higher than the plain pipeline's: with intrinsics "
        "refined (the default) the joint solve wanders on inconsistent pairs, which `intrinsics-moved` reports."
        if "intrinsics-moved" in codes and res.rms_px > plain[11].fit.rms_px else
        f"What this shows: plain OpenCV returns a rig with a stereo RMS of {num(plain[11].fit.rms_px, 1)} px and no "
        f"judgement; epipolar calls the same images **{res.verdict}**, with the reason codes {', '.join(codes)}"
        + (" (the stereo-rms reason names the cause: each camera alone fits far better, so the cameras are probably "
           "not synchronised)." if unsync else "."))
    return out + [""]


SYNTH_STEREO_BOARD = "chessboard:9x6:30mm"  # the board of `epipolar demo`


def _rotation_error_deg(est: Pose, true: Pose) -> float:
    """Angle of est · true⁻¹, degrees."""
    return math.degrees((est @ true.inverse()).angle)


def _projected_stereo(rig: StereoRig, board: Board, poses: list[Pose], rng: np.random.Generator,
                      noise_px: float) -> tuple[list[Detection], list[Detection]]:
    """Projected true corners + Gaussian noise, as Detections of both views."""
    lefts, rights = [], []
    for k, pose in enumerate(poses):
        for side, cam, cam_from_board, out in (("left", rig.left, pose, lefts),
                                               ("right", rig.right, rig.right_from_left @ pose, rights)):
            ids, px = synth.board_corners_px(cam, board, cam_from_board)
            out.append(Detection(f"{side}_{k:03d}", DetectionStatus.FOUND, None, cam.image_size,
                                 px + rng.normal(0.0, noise_px, px.shape), ids, "classic", 2.0))
    return lefts, rights


def _depth_errors(true: StereoRig, res: StereoCalibration, range_m: float, n_points: int,
                  rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Depth errors of points at ``range_m`` seen by the true rig, measured through the estimated rig's Q.

    Returns the calibration part (noise-free pixels) and the noise part (disparity noise of
    ``res.disparity_sigma_px`` added to the rectified right x), metres, per point.
    """
    w, h = true.left.image_size.cv
    px = rng.uniform([0.1 * w, 0.1 * h], [0.9 * w, 0.9 * h], (n_points, 2))
    rays = true.left.unproject(px)
    points_left = rays / rays[:, 2:3] * range_m
    pl = true.left.project(points_left)
    pr = true.right.project(true.right_from_left.apply(points_left))
    inside = np.all((pr >= 0) & (pr <= [w - 1, h - 1]), axis=1)
    points_left, pl, pr = points_left[inside], pl[inside], pr[inside]
    rect, est = res.rectification, res.rig
    a = rectify_points(est.left, rect.R1, rect.P1, pl)
    b = rectify_points(est.right, rect.R2, rect.P2, pr)
    z_true = (points_left @ rect.R1.T)[:, 2]  # depth in the estimated rectified left frame

    def depth(disparity: np.ndarray) -> np.ndarray:
        X = np.column_stack([a[:, 0], a[:, 1], disparity, np.ones(len(a))]) @ rect.Q.T
        return X[:, 2] / X[:, 3]

    d = a[:, 0] - b[:, 0]
    z_clean = depth(d)
    z_noisy = depth(d + rng.normal(0.0, res.disparity_sigma_px, d.shape))
    return z_clean - z_true, z_noisy - z_clean


def section_stereo_synth(ctx: Context, key: str, *, n_seeds: int = 10, n_pairs: int = 15,
                         noise_px: float = 0.15) -> list[str]:
    out = [f"### 4d. Synthetic rig, known truth: {n_seeds} seeds, {n_pairs} projected pairs, {noise_px} px noise", ""]
    rig = synth.demo_rig(LensModel.STANDARD)
    board = parse_board(SYNTH_STEREO_BOARD)
    true = rig.right_from_left
    ranges = (1.0, 2.0, 5.0, 10.0)
    options = StereoOptions()
    rec = {"b_err": [], "b_std": [], "r_err": [], "r_std": [], "b_cv": [], "r_cv": [], "used": [], "verdicts": []}
    depth = {z: {"cal": [], "noise": [], "pred": [], "pred_d": [], "pred_c": []} for z in ranges}
    objp = board.points_board.astype(np.float32)
    for seed in range(n_seeds):
        rng = np.random.default_rng([seed, 40])
        poses = synth.random_stereo_board_poses(rig, board, n_pairs, rng=rng)
        lefts, rights = _projected_stereo(rig, board, poses, rng, noise_px)
        res = calibrate_stereo(lefts, rights, board, options=options)
        rec["used"].append(res.n_used)
        rec["verdicts"].append(str(res.verdict))
        rec["b_err"].append(res.rig.baseline_m - rig.baseline_m)
        rec["b_std"].append(res.baseline_std_m)
        rec["r_err"].append(_rotation_error_deg(res.rig.right_from_left, true))
        rec["r_std"].append(res.rotation_std_deg)
        # plain OpenCV on the same points (all boards are whole here)
        pts_l = [d.corners_px.astype(np.float32).reshape(-1, 1, 2) for d in lefts]
        pts_r = [d.corners_px.astype(np.float32).reshape(-1, 1, 2) for d in rights]
        cv = tutorial.calibrate_stereo_pinhole(objp, pts_l, pts_r, [(k, k) for k in range(n_pairs)],
                                               rig.left.image_size.cv)
        rec["b_cv"].append(float(np.linalg.norm(cv.T)) - rig.baseline_m)
        rec["r_cv"].append(_rotation_error_deg(Pose(cv.R, cv.T), true))
        table_of = {round(u.range_m, 6): u for u in res.depth_uncertainty}
        drng = np.random.default_rng([seed, 41])
        for z in ranges:
            cal, noise = _depth_errors(rig, res, z, 2000, drng)
            u = table_of[round(z, 6)]
            depth[z]["cal"].append(cal)
            depth[z]["noise"].append(noise)
            depth[z]["pred"].append(u.sigma_m)
            depth[z]["pred_d"].append(u.sigma_disparity_m)
            depth[z]["pred_c"].append(u.sigma_calibration_m)

    def rms(v) -> float:
        return float(np.sqrt(np.mean(np.square(np.asarray(v, dtype=np.float64)))))

    b_err, b_std, r_err, r_std = (rms(rec[k]) for k in ("b_err", "b_std", "r_err", "r_std"))
    b_ratio, r_ratio = b_err / b_std, r_err / r_std
    header = ["figure", "epipolar RMS error", "epipolar RMS reported std", "error ÷ std", "plain OpenCV RMS error",
              "target (honest std, as in 3a)", "met?", "command"]
    rows = [
        ["baseline", f"{1000 * b_err:.3f} mm", f"{1000 * b_std:.3f} mm (`baseline_std_m`)", f"**{b_ratio:.2f}**",
         f"{1000 * rms(rec['b_cv']):.3f} mm", "0.7–1.5", met(0.7 <= b_ratio <= 1.5), cmd(key)],
        ["rotation (angle of est · true⁻¹)", f"{r_err:.4f}°", f"{r_std:.4f}° (`rotation_std_deg`)",
         f"**{r_ratio:.2f}**", f"{rms(rec['r_cv']):.4f}°", "0.7–1.5", met(0.7 <= r_ratio <= 1.5), cmd(key)],
    ]
    out += table(header, rows) + [""]
    verdicts = sorted(set(rec["verdicts"]))
    out.append(
        f"Rig `synth.demo_rig('standard')` (1280x960, baseline {1000 * rig.baseline_m:.0f} mm, rotation "
        f"{math.degrees(true.angle):.2f}°), board {SYNTH_STEREO_BOARD}, poses `synth.random_stereo_board_poses` "
        f"(seeds [s, 40]), projected true corners + {noise_px} px Gaussian noise. epipolar: `calibrate_stereo` "
        f"defaults ({_span(rec['used'])} of {n_pairs} pairs used; verdicts: {', '.join(verdicts)}). "
        "Plain OpenCV: calibrateCamera ×2 + stereoCalibrate(FIX_INTRINSIC) on the same points. RMS over the seeds.")
    out.append("")
    drows = []
    depth_cal: dict[float, tuple[float, float]] = {}
    for z in ranges:
        cal = np.concatenate(depth[z]["cal"])
        noise = np.concatenate(depth[z]["noise"])
        total = cal + noise
        pred, pred_d, pred_c = rms(depth[z]["pred"]), rms(depth[z]["pred_d"]), rms(depth[z]["pred_c"])
        ratio = rms(total) / pred
        depth_cal[z] = (rms(cal), pred_c)
        depth_noise_far = float(np.std(noise))
        drows.append([f"{z:g} m", _len(pred_d), _len(float(np.std(noise))), _len(pred_c), _len(rms(cal)),
                      _len(pred), _len(rms(total)), _len(float(np.mean(total)), signed=True), f"**{ratio:.2f}**",
                      "0.7–1.5", met(0.7 <= ratio <= 1.5), cmd(key)])
    out += table(["range", "predicted σ disparity part", "observed σ (noise)", "predicted σ calibration part",
                  "observed RMS (calibration)", "predicted σ total", "observed RMS total", "observed bias",
                  "observed ÷ predicted", "target", "met?", "command"], drows) + [""]
    out.append(
        f"Depth check: per seed, 2000 points at each range in front of the true left camera (pixels within the central "
        f"80 % of the image, seen by the right camera), projected through the true cameras, rectified through the "
        f"**estimated** rig's rectification and turned into depth with its Q. 'Calibration' is the depth error of the "
        f"noise-free projections (the estimated rig against the true one); 'noise' adds Gaussian noise of "
        f"σ = {options.disparity_sigma_px:g} px (`disparity_sigma_px`) to the rectified right x. Predicted: the rig's "
        f"`depth_uncertainty` table at the same ranges (RMS over the seeds). Observed figures pool all seeds.")
    out.append("")
    ratios = ", ".join(f"{r[0]} {r[8].strip('*')}" for r in drows)
    cal_near, cal_far = depth_cal[ranges[0]], depth_cal[ranges[-1]]
    out.append(
        f"What this shows: the actual baseline error is {b_ratio:.2f}× the reported `baseline_std_m` (so that std is "
        f"{_honest(b_ratio)}) and the actual rotation error {r_ratio:.2f}× `rotation_std_deg` ({_honest(r_ratio)}); "
        f"epipolar's rig is {rms(rec['b_cv']) / b_err:.1f}× closer in baseline and {rms(rec['r_cv']) / r_err:.1f}× "
        f"closer in rotation than plain OpenCV's (fixed intrinsics) on the same points. Depth: observed ÷ predicted "
        f"total σ is {ratios}. The table's calibration part is {_len(cal_near[1])} predicted against "
        f"{_len(cal_near[0])} observed at {ranges[0]:g} m and {_len(cal_far[1])} against {_len(cal_far[0])} at "
        f"{ranges[-1]:g} m (the table's part is the jackknife spread of the depth of an on-axis point "
        f"triangulated by rigs re-solved without groups of pairs: observed ÷ predicted "
        f"{cal_near[0] / cal_near[1]:.2f} near, {cal_far[0] / cal_far[1]:.2f} far)"
        + (f"; at {ranges[-1]:g} m the disparity noise dominates both." if depth_noise_far > max(cal_far) else "."))
    return out + [""]


def _honest(error_over_std: float) -> str:
    if 0.7 <= error_over_std <= 1.5:
        return "honest"
    return "too large" if error_over_std < 0.7 else "too small"


def _span(values: list[int]) -> str:
    lo, hi = min(values), max(values)
    return str(lo) if lo == hi else f"{lo}–{hi}"


def _len(metres: float, *, signed: bool = False) -> str:
    """A length in mm below 1 m, else in m."""
    sign = "+" if signed else ""
    if abs(metres) < 1.0:
        return f"{1000 * metres:{sign}.2f} mm"
    return f"{metres:{sign}.3f} m"


def section_stereo_rendered(ctx: Context, key: str, *, n_pairs: int = 12, noise_grey: float = 1.0) -> list[str]:
    out = [f"### 4e. One rendered rig end to end: {n_pairs} pairs 1280x960, noise {noise_grey} grey level", ""]
    rig = synth.demo_rig(LensModel.STANDARD)
    board = parse_board(SYNTH_STEREO_BOARD)
    sset = synth.render_stereo_set(rig, board, ctx.tmp / "stereo_rendered", n_pairs=n_pairs, seed=0,
                                   options=synth.RenderOptions(noise_sigma=noise_grey))
    left, right = [str(p) for p in sset.left_paths], [str(p) for p in sset.right_paths]
    res = calibrate_stereo(detect_images(left, board), detect_images(right, board), board)
    tl = tutorial.detect_chessboards(left, board.pattern_size)
    tr = tutorial.detect_chessboards(right, board.pattern_size)
    inp = StereoInputs([StereoPair(Path(a), Path(b)) for a, b in zip(left, right)], board, tl, tr, [], [])
    cv = _plain_stereo(inp, _tutorial_corners(tl, 11), _tutorial_corners(tr, 11), model=LensModel.STANDARD)
    true = rig.right_from_left
    rows = []
    b_err = res.rig.baseline_m - rig.baseline_m
    r_err = _rotation_error_deg(res.rig.right_from_left, true)
    rows.append(["**epipolar** detect_images + calibrate_stereo", f"{res.n_used}/{n_pairs}", num(res.rms_px),
                 f"{1000 * res.rig.baseline_m:.3f} ± {1000 * res.baseline_std_m:.3f} mm", f"{1000 * b_err:+.3f} mm",
                 f"{b_err / res.baseline_std_m:+.2f}", f"{r_err:.4f}° (std {res.rotation_std_deg:.4f}°)",
                 f"{r_err / res.rotation_std_deg:.2f}", f"{res.verdict}", cmd(key)])
    if cv.fit.error:
        rows.append(["tutorial (11,11) + calibrateCamera ×2 + stereoCalibrate(FIX_INTRINSIC)", f"{cv.fit.n_pairs}/{n_pairs}",
                     "fails: " + _short_error(cv.fit.error)] + ["–"] * 6 + [cmd(key)])
    else:
        cb = float(np.linalg.norm(cv.fit.T))
        label = ("tutorial: findChessboardCorners + cornerSubPix (11,11) + calibrateCamera ×2 + "
                 "stereoCalibrate(FIX_INTRINSIC)")
        rows.append([label, f"{cv.fit.n_pairs}/{n_pairs}", num(cv.fit.rms_px),
                     f"{1000 * cb:.3f} mm", f"{1000 * (cb - rig.baseline_m):+.3f} mm", "–",
                     f"{_rotation_error_deg(Pose(cv.fit.R, cv.fit.T), true):.4f}°", "–", "–", cmd(key)])
    out += table(["pipeline", "pairs used", "stereo RMS px", "baseline ± std", "baseline error", "error ÷ std",
                  "rotation error", "error ÷ std", "verdict", "command"], rows) + [""]
    out.append(
        f"Rendered by `synth.render_stereo_set(demo_rig('standard'), {SYNTH_STEREO_BOARD}, n_pairs={n_pairs}, seed=0, "
        f"RenderOptions(noise_sigma={noise_grey}))`; truth: baseline {1000 * rig.baseline_m:.3f} mm, rotation "
        f"{math.degrees(true.angle):.4f}°. epipolar reasons: {', '.join(r.code for r in res.reasons)}.")
    out.append("")
    out.append(
        f"What this shows: end to end on rendered pixels epipolar recovers the baseline to {1000 * abs(b_err):.3f} mm "
        f"({abs(b_err / res.baseline_std_m):.1f} reported std) and the rotation to {r_err:.4f}° "
        f"({r_err / res.rotation_std_deg:.1f} reported std).")
    return out + [""]


# --- driver -------------------------------------------------------------------------------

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
    "depth.middlebury": ("depth", lambda ctx, key: depth_bench.section_middlebury(
        ctx, key, cmd=cmd, num=num, table=table, skipped=skipped, met=met)),
    "depth.planes": ("depth", lambda ctx, key: depth_bench.section_planes(
        ctx, key, cmd=cmd, num=num, table=table, met=met)),
    "depth.runmode": ("depth", lambda ctx, key: depth_bench.section_runmode(
        ctx, key, cmd=cmd, num=num, table=table, met=met)),
    "depth.health": ("depth", lambda ctx, key: depth_bench.section_health(
        ctx, key, cmd=cmd, num=num, table=table, met=met)),
    "tracking.ball": ("tracking", lambda ctx, key: tracking_bench.section_ball(
        ctx, key, cmd=cmd, num=num, table=table, met=met)),
    "tracking.markers": ("tracking", lambda ctx, key: tracking_bench.section_markers(
        ctx, key, cmd=cmd, num=num, table=table, met=met)),
    "capture.sweep": ("capture", lambda ctx, key: capture_bench.section_sweep(
        ctx, key, cmd=cmd, num=num, table=table, met=met)),
}
GROUP_TITLES = {
    "mono": "## 1. Mono calibration accuracy: tutorial pipeline vs epipolar, same images",
    "detect": "## 2. Detection time and corner accuracy",
    "synth": "## 3. Synthetic consistency (known truth)",
    "stereo": "## 4. Stereo calibration: plain OpenCV (mono calibrateCamera, then stereoCalibrate with "
              "CALIB_FIX_INTRINSIC) vs epipolar, same images",
    "depth": "## 5. Depth: plain OpenCV SGBM vs epipolar, same images",
    "tracking": "## 6. Tracking: a coloured ball and fiducial markers against known truth",
    "capture": "## 7. Guided capture: views kept and accuracy against fixed-interval capture",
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
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA, help="data folder (default: ../shared/data)")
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
    with tempfile.TemporaryDirectory(prefix="epipolar-bench-") as tmp:
        ctx = Context(args.data, args.reps, args.cap_s, Path(tmp))
        group = None
        for key in keys:
            g, fn = SECTIONS[key]
            if g != group:
                body += [GROUP_TITLES[g], ""]
                if not ctx.data.is_dir() and g != "synth":
                    body += [f"_Data folder `{ctx.data}` not found: the parts below that need it are skipped._", ""]
                group = g
            print(f"[bench] {key} ...", file=sys.stderr, flush=True)
            t0 = time.perf_counter()
            body += fn(ctx, key)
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
        f"- Data: `{args.data}`; timing repetitions {args.reps}; baseline cap on no-board images {args.cap_s:g} s",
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
    return 0


if __name__ == "__main__":
    sys.exit(main())
