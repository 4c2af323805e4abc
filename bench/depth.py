"""Benchmark parts for depth: Middlebury disparity, synthetic planes, run-mode cycle rate.

Each part measures plain OpenCV SGBM with the issue's baseline settings in the same run:
``STEREO_SGBM_MODE_SGBM_3WAY``, block 5, P1 = 8·3·25, P2 = 32·3·25, uniquenessRatio 10,
speckle 100/2, disp12MaxDiff 1, numDisparities from the scene's ndisp rounded up to 16;
its raw output / 16 with negative values as "no estimate".
"""

from __future__ import annotations

import math
import statistics
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from common import depth_scene_pair, write_frames
from epipolar.core.camera import ImageSize
from epipolar.depth.disparity import DisparityMatcher, DisparityOptions
from epipolar.depth.evaluation import evaluate_disparity
from epipolar.depth.stereo_depth import StereoDepth, depth_from_disparity
from epipolar.io.middlebury import middlebury_scenes
from epipolar.stereo.rectification import rectify_calibrated
from epipolar.synth.cameras import demo_rig
from epipolar.synth.scenes import depth_scene, plane_scene
from epipolar.synth.trace import rectified_depth, render_scene


def baseline_sgbm(num_disparities: int, min_disparity: int = 0, channels: int = 3):
    area = channels * 25
    return cv2.StereoSGBM_create(minDisparity=min_disparity, numDisparities=num_disparities, blockSize=5,
                                 P1=8 * area, P2=32 * area, disp12MaxDiff=1, uniquenessRatio=10,
                                 speckleWindowSize=100, speckleRange=2, mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)


def baseline_disparity(matcher, left, right, min_disparity: int = 0) -> np.ndarray:
    d = matcher.compute(left, right).astype(np.float32) / 16.0
    d[d < min_disparity] = np.nan
    return d


def _timed(fn, reps: int) -> tuple[float, object]:
    """Median seconds over ``reps`` calls after one warm-up, and the last result."""
    out = fn()
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def section_middlebury(ctx, key: str, *, cmd, num, table, skipped, met) -> list[str]:
    folder = ctx.data / "middlebury"
    if not folder.is_dir():
        return skipped("Middlebury scenes", folder)
    lines = ["### 5a. Middlebury: bad-2.0 against ground truth, plain SGBM vs epipolar, same images", ""]
    rows = []
    ours_bad, base_bad, ours_t, base_t, wls_bad, wls_t = [], [], [], [], [], []
    for scene in middlebury_scenes(folder):
        n = int(math.ceil(scene.ndisp / 16) * 16)
        sgbm = baseline_sgbm(n)
        matcher = DisparityMatcher(DisparityOptions.preset("balanced").with_range(0, n))
        # The plain WLS recipe (OpenCV's sample) on a matcher of its own: createDisparityWLSFilter
        # switches off the matcher's disp12MaxDiff and speckle filter.
        sgbm_wls = baseline_sgbm(n)
        wls_matcher = cv2.ximgproc.createDisparityWLSFilter(sgbm_wls)
        right_matcher = cv2.ximgproc.createRightMatcher(sgbm_wls)

        def plain_wls(sgbm=sgbm_wls, wls_matcher=wls_matcher, right_matcher=right_matcher, scene=scene):
            dl = sgbm.compute(scene.left, scene.right)
            dr = right_matcher.compute(scene.right, scene.left)
            d = wls_matcher.filter(dl, scene.left, disparity_map_right=dr).astype(np.float32) / 16.0
            d[d < 0] = np.nan
            return d

        # Interleave the timings so that load changes hit both alike.
        tb, db = _timed(lambda: baseline_disparity(sgbm, scene.left, scene.right), ctx.reps)  # noqa: B023 (called here)
        to, do = _timed(lambda: matcher(scene.left, scene.right), ctx.reps)  # noqa: B023 (called here)
        tw, dw = _timed(plain_wls, ctx.reps)
        sb = evaluate_disparity(db, scene.disparity, mask=scene.mask)
        so = evaluate_disparity(do.disparity, scene.disparity, mask=scene.mask)
        sw = evaluate_disparity(dw, scene.disparity, mask=scene.mask)
        som = evaluate_disparity(do.measured_only(), scene.disparity, mask=scene.mask)
        base_bad.append(sb.bad_at(2.0))
        ours_bad.append(so.bad_at(2.0))
        wls_bad.append(sw.bad_at(2.0))
        base_t.append(tb)
        ours_t.append(to)
        wls_t.append(tw)
        h, w = scene.left.shape[:2]
        rows.append([scene.name, f"{w}x{h}", str(n), num(100 * sb.bad_at(2.0), 1),
                     num(100 * sb.bad_at(2.0, estimated=True), 1), num(100 * sb.density, 1),
                     num(100 * sw.bad_at(2.0), 1), f"**{num(100 * so.bad_at(2.0), 1)}**",
                     num(100 * som.bad_at(2.0, estimated=True), 1), num(100 * do.measured_fraction, 1),
                     num(so.mean_abs_error_px, 2), num(1000 * tb, 0), num(1000 * to, 0), f"{to / tb:.2f}×",
                     f"{tw / tb:.2f}×", met(so.bad_at(2.0) <= sb.bad_at(2.0)), cmd(key)])
    mean_o, mean_b, mean_w = (100 * float(np.mean(v)) for v in (ours_bad, base_bad, wls_bad))
    ratio_total = sum(ours_t) / sum(base_t)
    ratio_max = max(o / b for o, b in zip(ours_t, base_t))
    rows.append(["**mean**", "", "", num(mean_b, 1), "", "", num(mean_w, 1), f"**{num(mean_o, 1)}**", "", "", "",
                 num(1000 * float(np.mean(base_t)), 0), num(1000 * float(np.mean(ours_t)), 0),
                 f"{ratio_total:.2f}× (all six)", f"{sum(wls_t) / sum(base_t):.2f}×",
                 met(mean_o <= 12.5 and ratio_total <= 2.0), cmd(key)])
    lines += table(["scene", "size", "ndisp", "SGBM bad-2 %", "SGBM bad-2 % of estimated", "SGBM density %",
                    "SGBM+WLS bad-2 %", "epipolar bad-2 %", "epipolar bad-2 % of measured", "epipolar measured %",
                    "epipolar MAE px", "SGBM ms", "epipolar ms", "time ÷ SGBM", "WLS time ÷ SGBM",
                    "no worse than SGBM (mean: ≤ 12.5 %, ≤ 2×)?", "command"], rows)
    lines += ["", (f"Pixels without an estimate count as bad; thresholds in pixels of the images as given; "
                   "non-occluded pixels where the scene has a mask, else every pixel with ground truth. epipolar is "
                   "the `balanced` preset: SGBM 3-way with the same settings, then two Gauss–Newton sub-pixel steps "
                   "and row-wise hole filling from the farther neighbour (filled pixels stay marked; the 'of measured'"
                   f" column scores only what was matched). Mean bad-2.0: SGBM {mean_b:.1f} %, SGBM + WLS "
                   f"(cv2.ximgproc, default λ 8000, σ 1.5) {mean_w:.1f} %, epipolar {mean_o:.1f} %; epipolar's time "
                   f"is {ratio_total:.2f}× SGBM's over the six scenes (at most {ratio_max:.2f}× on one: the small "
                   "scenes pay most for the fixed per-image work). Timings are medians of "
                   f"{ctx.reps} runs after a warm-up, single process, interleaved with the baseline."), ""]
    return lines


def section_planes(ctx, key: str, *, cmd, num, table, met) -> list[str]:
    size = ImageSize(640, 480)
    rig = demo_rig(image_size=size)
    rect = rectify_calibrated(rig)
    fb = rect.focal_px * rect.baseline_m
    lines = ["### 5b. Synthetic planes at 1–10 m: depth error, plain SGBM vs epipolar, same rectified images", ""]
    rows = []
    worst = 0.0
    for z in (1, 2, 3, 4, 5, 6, 7, 8, 9, 10):
        scene = plane_scene(rig, float(z))
        left = render_scene(rig.left, scene, color=True)
        right = render_scene(rig.right, scene, camera_from_scene=rig.right_from_left, color=True)
        truth = rectified_depth(rect, scene)
        engine = StereoDepth(rig, rect, near_m=0.8, far_m=12.0)
        left_r, right_r = engine.rectify(left, right)
        o = engine.options
        plain = baseline_disparity(baseline_sgbm(o.num_disparities, o.min_disparity), left_r, right_r, o.min_disparity)
        z_plain = depth_from_disparity(plain, rect)
        frame = engine(left_r, right_r, rectified=True)
        rel_p = (z_plain - truth) / truth
        rel_o = (frame.depth_m - truth) / truth
        d_true = fb / truth
        err_d = frame.disparity.measured_only() - d_true
        worst = max(worst, abs(float(np.nanmedian(rel_o))))
        rows.append([f"{z}", num(fb / z, 2), num(100 * float(np.nanmedian(rel_p)), 3),
                     num(100 * float(np.nanmedian(np.abs(rel_p))), 3),
                     f"**{num(100 * float(np.nanmedian(rel_o)), 3)}**", num(100 * float(np.nanmedian(np.abs(rel_o))), 3),
                     num(float(np.sqrt(np.nanmean(err_d**2))), 3), num(100 * float(np.isfinite(z_plain).mean()), 1),
                     num(100 * frame.valid_fraction, 1), num(float(engine.sigma_at(float(z))) / z * 100, 2),
                     met(abs(float(np.nanmedian(rel_o))) <= 0.005), cmd(key)])
    lines += table(["range m", "disparity px", "SGBM median rel. error %", "SGBM median |rel. error| %",
                    "epipolar median rel. error %", "epipolar median |rel. error| %", "epipolar disparity RMS px",
                    "SGBM valid %", "epipolar measured %", "predicted σ % (σ_d 0.25 px)", "≤ 0.5 %?", "command"], rows)
    lines += ["", (f"A textured fronto-parallel plane filling the view, rendered exactly (supersampled) through the "
                   f"distorted demo rig ({size}, f {rect.focal_px:.1f} px, baseline {rect.baseline_m:.3f} m), "
                   "rectified once and matched by both on the same rectified pair; depth from Q for both; truth from "
                   "ray casting through the rectified left camera. SGBM's sub-pixel parabola pulls towards whole "
                   "pixels (pixel locking), so its error swings with the fractional part of the disparity; epipolar's "
                   f"refinement removes that (worst median {100 * worst:.3f} %). The predicted σ column is what "
                   "`StereoDepth` reports with its default matching noise of 0.25 px: the measured disparity RMS "
                   "shows that on clean texture it is pessimistic, on purpose (real images are not this clean)."), ""]
    return lines


def run_cycles(rig, rect, folder: Path, n_frames: int, matcher: str = "sgbm") -> dict:
    """``epipolar run`` as the vehicle runs it, from two image folders: per-cycle seconds."""
    from epipolar.apps.runmode import RunMode, RunOptions
    from epipolar.sources.stereo import open_pairs

    times = []
    from epipolar.depth.disparity import DisparityOptions

    options = RunOptions(near_m=1.0, far_m=10.0, preset="fast", disparity=DisparityOptions.preset("fast", matcher=matcher),
                         max_cycles=n_frames)
    run = RunMode(rig, folder / "distances.txt", open_pairs(left=str(folder / "left"), right=str(folder / "right"),
                                                           read_ahead=True),
                  rect=rect, options=options, monitor=None, rig_path="bench")
    ends = []

    def on_cycle(result) -> None:
        ends.append(time.perf_counter())
        if result.ok:
            times.append(result.timings_ms["cycle"] / 1000.0)

    summary = run.run(on_cycle=on_cycle)
    if summary.good_cycles < n_frames:
        raise RuntimeError(f"run mode: {summary.message}")
    times = times[1:]  # the first cycle builds the maps and the matcher
    return {"median_s": statistics.median(times), "p95_s": float(np.percentile(times, 95)), "n": len(times),
            "throughput": (len(ends) - 1) / (ends[-1] - ends[0])}


def section_runmode(ctx, key: str, *, cmd, num, table, met) -> list[str]:
    """Cycles per second from files, against plain SGBM matching alone on the same rectified pairs."""
    lines = ["### 5c. Run mode: full cycles per second from image files", ""]
    rows = []
    for size, target in ((ImageSize(320, 240), 60.0), (ImageSize(640, 480), 20.0)):
        rig, rect, left, right = depth_scene_pair(size)
        with tempfile.TemporaryDirectory(dir=ctx.tmp) as tmp:
            folder = write_frames(Path(tmp), left, right, 40)
            result = run_cycles(rig, rect, folder, 40)
        engine = StereoDepth(rig, rect, options=DisparityOptions.preset("fast"), near_m=1.0, far_m=10.0)
        left_r, right_r = engine.rectify(left, right)
        sgbm = baseline_sgbm(64, 0, channels=1)
        t_plain, _ = _timed(lambda sgbm=sgbm, left_r=left_r, right_r=right_r: sgbm.compute(left_r, right_r), 20)
        cps = result["throughput"]
        rows.append([f"{size}", num(1000 * result["median_s"], 1), num(1000 * result["p95_s"], 1),
                     f"**{cps:.0f}**", f"{1 / t_plain:.0f}", f"{result['median_s'] / t_plain:.2f}×",
                     f"{target:.0f}", met(cps >= target), met(result["median_s"] < 5.0), cmd(key)])
    lines += table(["size", "cycle ms (median)", "cycle ms (p95)", "epipolar cycles/s",
                    "plain SGBM 3-way matching alone, frames/s (64 disparities)", "cycle ÷ plain matching",
                    "target cycles/s", "met?", "< 5 s per cycle?", "command"], rows)
    lines += ["", ("Cycles per second = cycles completed over wall time, the first cycle (which builds the maps "
                   "and the matcher) left out. A cycle, as `epipolar run --preset fast --range 1m..10m --no-health` "
                   "runs it: read both grey PNG files of the synthetic depth scene (40 frames; the next pair is "
                   "decoded in a second thread while this one is measured), rectify (cached maps), SGBM 3-way + one "
                   "sub-pixel refinement step, depth "
                   "from Q, 9 sector distances, the distances file replaced atomically. Plain SGBM is timed on the "
                   "same rectified grey pair, 20 runs after a warm-up. The calibration health check (SIFT matching, "
                   "every 10th cycle by default) is left out: it costs 0.2-0.6 s at 320x240 when it runs. "
                   "The vehicle needs < 5 s per cycle at 320x240."), ""]
    return lines


def section_health(ctx, key: str, *, cmd, num, table, met) -> list[str]:
    """The calibration health check on the synthetic depth scene: the true rig, and rig files off by 0.3°."""
    from epipolar.calibration.health import check_pair
    from epipolar.core.geometry import Pose, rotation_about
    from epipolar.stereo.rig import StereoRig

    lines = ["### 5d. Calibration health check: rig files off by 0.3°, same images", ""]
    rows = []
    for size in (ImageSize(320, 240), ImageSize(640, 480)):
        rig = demo_rig(image_size=size)
        scene = depth_scene(rig)
        left = render_scene(rig.left, scene)
        right = render_scene(rig.right, scene, camera_from_scene=rig.right_from_left)
        cases = [("true rig", None, False)] + [(f"{name} 0.3°", axis, flag) for name, axis, flag in
                                               (("pitch", (1, 0, 0), True), ("roll", (0, 0, 1), True),
                                                ("yaw", (0, 1, 0), False))]
        for label, axis, should_flag in cases:
            believed = rig
            if axis is not None:
                R = rotation_about(np.asarray(axis, float), math.radians(0.3))
                believed = StereoRig(rig.left, rig.right, Pose(R @ rig.right_from_left.R, rig.right_from_left.t))
            t = time.perf_counter()
            status, check = check_pair(believed, left, right)
            dt = time.perf_counter() - t
            expected = "calibration-suspect" if should_flag else "ok"
            rows.append([f"{size}", label, str(check.n_consistent), num(status.vertical_px, 2),
                         num(status.worst_px, 2), status.status, expected, num(1000 * dt, 0),
                         met(status.status == expected), cmd(key)])
    lines += table(["size", "rig file", "matches used", "median |Δy| px", "worst |Δy| px (fit)", "status",
                    "expected", "check ms", "as expected?", "command"], rows)
    lines += ["", ("The depth scene rendered through the demo rig; the rig file then has its right camera turned by "
                   "0.3° about x (pitch), z (roll) or y (yaw). `epipolar check` / run mode's monitor: SIFT matches, "
                   "an F fitted to the images alone, the survivors rectified with the rig file; threshold 1 px on the "
                   "larger of the median and the fitted worst case. A yaw moves matches along their rows: it is a "
                   "depth bias this check cannot see, hence 'ok' is the expected answer."), ""]
    return lines


def _strip_stats(dmap, truth_d: np.ndarray | None = None, mask: np.ndarray | None = None) -> dict:
    """Measured fraction, the width of the unmeasured band on the left (median over rows, px)
    and, with ground truth, bad-2 (filled pixels counted as the matcher's) over the mask."""
    measured = dmap.measured
    first = np.where(measured.any(axis=1), measured.argmax(axis=1), measured.shape[1])
    out = {"measured": float(measured.mean()), "left_band": float(np.median(first))}
    if truth_d is not None:
        out["bad2"] = evaluate_disparity(dmap.disparity, truth_d, mask=mask).bad_at(2.0)
    return out


def section_defaults(ctx, key: str, *, cmd, num, table, skipped, met) -> list[str]:
    """`epipolar depth` with its defaults on imported rectified sets and a synthetic rig: before
    (0.5..20 m through Q, OpenCV's blind left strip) and after (the data set's own range, or a
    coarse pass, and the strip padded)."""
    import dataclasses

    from epipolar.depth.disparity import disparity_range
    from epipolar.depth.search_range import given_range, scene_disparity_range, search_bound
    from epipolar.io.middlebury import import_middlebury
    from epipolar.stereo.rectification import rectified_pair

    near_m, far_m = 0.5, 20.0
    base = DisparityOptions.preset("balanced")
    lines = ["### 5e. Depth with the defaults: imported rectified sets and a synthetic rig", ""]
    folder = ctx.data / "middlebury"

    def run(options, left, right, reps=ctx.reps):
        matcher = DisparityMatcher(options)
        return _timed(lambda: matcher(left, right), reps)

    rows = []
    if folder.is_dir():
        for scene in middlebury_scenes(folder):
            if scene.calib_path is None:
                continue
            _, rect = import_middlebury(scene.calib_path)
            left, right = scene.left, scene.right
            before_range = disparity_range(rect, near_m, far_m)
            tb, db = run(dataclasses.replace(base, edge_padding=False).with_range(*before_range), left, right)
            given = given_range(rect)
            tg, dg = run(base.with_range(*given), left, right)
            bound = search_bound(rect, near_m, far_m)
            tc, found = _timed(lambda bound=bound, left=left, right=right: scene_disparity_range(
                left, right, bound=bound), ctx.reps)
            ta, da = run(base.with_range(*found), left, right)
            sb, sg, sa = (_strip_stats(d, scene.disparity, scene.mask) for d in (db, dg, da))
            rows.append([scene.name, f"{before_range[0]}..{sum(before_range)}", num(100 * sb["measured"], 1),
                         num(sb["left_band"], 0), num(100 * sb["bad2"], 1), num(1000 * tb, 0),
                         f"{given[0]}..{sum(given)}", f"**{num(100 * sg['measured'], 1)}**", num(sg["left_band"], 0),
                         num(100 * sg["bad2"], 1), num(1000 * tg, 0),
                         f"{found[0]}..{sum(found)}", f"**{num(100 * sa['measured'], 1)}**", num(sa["left_band"], 0),
                         num(100 * sa["bad2"], 1), num(1000 * (tc + ta), 0),
                         met(sg["measured"] > sb["measured"] and sa["measured"] > sb["measured"]), cmd(key)])
        lines += table(["scene (import-rig, then depth)", "before: search px (0.5..20 m)", "measured %",
                        "unmeasured left band px", "bad-2 %", "ms", "after: data set's range px", "measured %",
                        "left band px", "bad-2 %", "ms", "after, old rig file: coarse pass px", "measured %",
                        "left band px", "bad-2 %", "ms (coarse pass + match)", "more measured?", "command"], rows)
        lines.append("")
        # the coarse pass on every scene, without a rig: the bound is half the image width
        rows = []
        for scene in middlebury_scenes(folder):
            w = scene.left.shape[1]
            bound = (0, (w // 2) // 16 * 16)
            tc, found = _timed(lambda bound=bound, scene=scene: scene_disparity_range(
                scene.left, scene.right, bound=bound), ctx.reps)
            truth = scene.disparity[scene.mask]
            outside = float(np.mean((truth < found[0]) | (truth > found[0] + found[1])))
            tf, _ = run(base.with_range(*found), scene.left, scene.right)
            rows.append([scene.name, f"{w}x{scene.left.shape[0]}", f"{float(truth.min()):.1f}..{float(truth.max()):.1f}",
                         str(scene.ndisp), f"{bound[0]}..{bound[1]}", f"{found[0]}..{sum(found)}",
                         f"**{num(100 * outside, 2)}**", num(1000 * tc, 0), num(1000 * tf, 0),
                         met(outside <= 0.001), cmd(key)])
        lines += table(["scene", "size", "true disparity px (non-occluded)", "ndisp", "bound px", "coarse pass found px",
                        "true disparities outside %", "coarse pass ms", "full match ms", "≤ 0.1 % outside?", "command"],
                       rows)
        lines.append("")
    else:
        lines += skipped("Middlebury scenes", folder)

    # the synthetic rig of the issue: 640 px, f 560 px, B 0.2 m, already rectified
    size = ImageSize(640, 480)
    K = np.array([[560.0, 0.0, 319.5], [0.0, 560.0, 239.5], [0.0, 0.0, 1.0]])
    rig, rect = rectified_pair(size, K, K.copy(), 0.2)
    rows = []
    for label, scene in (("plane at 2 m", plane_scene(rig, 2.0)), ("depth scene 1-10 m", depth_scene(rig, rect=rect))):
        left = render_scene(rig.left, scene, color=True)
        right = render_scene(rig.right, scene, camera_from_scene=rig.right_from_left, color=True)
        truth = rectified_depth(rect, scene)
        d_true = 560.0 * 0.2 / truth
        before_range = disparity_range(rect, near_m, far_m)
        tb, db = run(dataclasses.replace(base, edge_padding=False).with_range(*before_range), left, right)
        bound = search_bound(rect, near_m, far_m)
        tc, found = _timed(lambda bound=bound, left=left, right=right: scene_disparity_range(
            left, right, bound=bound), ctx.reps)
        ta, da = run(base.with_range(*found), left, right)
        sb, sa = _strip_stats(db), _strip_stats(da)

        def wrong(dmap, d_true=d_true) -> float:  # measured pixels more than 1 px off
            err = np.abs(dmap.measured_only() - d_true)
            return float(np.sum(err > 1.0) / max(np.sum(np.isfinite(err)), 1))

        # pixels the right camera sees: their match x - d lies inside the right image
        seen = (np.arange(size.width)[None, :] - d_true) >= 0
        rows.append([label, f"{before_range[0]}..{sum(before_range)}", num(100 * sb["measured"], 1),
                     num(sb["left_band"], 0), num(100 * wrong(db), 2), num(1000 * tb, 0), f"{found[0]}..{sum(found)}",
                     f"**{num(100 * sa['measured'], 1)}**", num(sa["left_band"], 0), num(100 * wrong(da), 2),
                     num(1000 * (tc + ta), 0), num(100 * float(seen.mean()), 1),
                     met(sa["measured"] > sb["measured"]), cmd(key)])
    lines += table(["synthetic pair (640x480, f 560 px, B 0.2 m)", "before: search px (0.5..20 m)", "measured %",
                    "unmeasured left band px", "measured > 1 px off %", "ms", "after: coarse pass px", "measured %",
                    "left band px", "measured > 1 px off %", "ms", "seen by both cameras %", "more measured?",
                    "command"], rows)
    lines += ["", ("`depth` without `--range` used to search 0.5..20 m through the rig's Q: for an imported Middlebury "
                   "rig (f ≈ 1000 px, B ≈ 0.2 m) that is hundreds of disparities, and OpenCV's matchers leave the "
                   "first min + num columns of the left image unmeasured. Now an imported set carries its own range "
                   "(Middlebury's `0 .. ndisp-1`), a rig without one gets the scene's range from a coarse pass at a "
                   "quarter of the resolution inside that bound (0.5 and 99.5 percentiles, widened by 8 px), and the "
                   "matcher pads both images on the left by the search width, keeping a recovered pixel only where "
                   "a right-to-left block matching of the strip agrees; the 'left band' is the median width of the unmeasured "
                   "band at the left edge. Bad-2 counts pixels without a value as bad, filled ones as measured, "
                   f"on the non-occluded ground truth. Timings: medians of {ctx.reps} runs after a warm-up."), ""]
    return lines
