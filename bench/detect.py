"""Board detection: speed with and without a board, at 12 MP, and corner accuracy against OpenCV's own.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import cv2
import numpy as np

import guarded
from common import Context, cmd, images, median_max, met, ms, num, single_threaded, skipped, table, times_x
from epipolar.detection.common import grid_spacing, half_windows, subpix
from epipolar.detection.detect import detect_board
from epipolar.detection.types import DetectOptions
from epipolar.sources.images import read_image
from epipolar.targets.board import Board, parse_board


def timed_call(fn: Callable[..., object], *args) -> tuple[float, object]:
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
                    t, ok = timed_call(fn, g)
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
                t, det = timed_call(detect_board, g, board)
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
