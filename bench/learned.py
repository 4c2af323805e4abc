"""Benchmark parts for the learned matcher (``--matcher mccnn``) beside plain SGBM and today's epipolar.

Every figure of the learned matcher says which weights gave it and whether they saw the scene
in training. The Middlebury weights ("mb") were trained by CNES on every Middlebury scene with
ground truth except the test split of its script (2014 Adirondack, Backpack; 2006 Aloe, Baby1;
2005 Art; 2003 Cones; 2001 Barn1) and Tsukuba (not used at all): of ../shared/data's scenes
Adirondack and Tsukuba are **unseen**; Cones sits in the script's test split (not trained on,
but used to follow the training, and the issue counts it as seen: it is reported apart);
Motorcycle, Pipes and Reindeer were **trained on**. The "dfc" weights were trained on satellite
images only and have seen no Middlebury scene. The synthetic scenes and the KITTI frames were
seen by no weights. Parameters (penalties 0.6 / 4.8, divided by 4 at intensity edges of 20 grey
levels, 8 paths) and the left-right check's form (sub-pixel values on both sides, either right
pixel beside the match) were chosen on the trained-on scenes only.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from depth import baseline_disparity, baseline_sgbm
from epipolar.core.camera import ImageSize
from epipolar.depth.disparity import DisparityMatcher, DisparityOptions
from epipolar.depth.evaluation import evaluate_disparity
from epipolar.io.middlebury import middlebury_scenes
from epipolar.stereo.rectification import rectify_calibrated
from epipolar.synth.cameras import demo_rig
from epipolar.synth.scenes import depth_scene, plane_scene
from epipolar.synth.trace import rectified_depth, render_scene

#: What the Middlebury ("mb") weights saw of each scene here.
SEEN = {"Adirondack": "unseen", "Tsukuba": "unseen", "Cones": "test split", "Motorcycle": "trained on",
        "Pipes": "trained on", "Reindeer": "trained on"}


def _timed(fn, reps: int):
    """Median wall and CPU seconds over ``reps`` calls after one warm-up, and the last result."""
    out = fn()
    wall, cpu = [], []
    for _ in range(reps):
        t, c = time.perf_counter(), time.process_time()
        out = fn()
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return statistics.median(wall), statistics.median(cpu), out


def _learned(n: int, lo: int = 0, **kw) -> DisparityMatcher:
    return DisparityMatcher(DisparityOptions.preset("balanced", matcher="mccnn", **kw).with_range(lo, n))


def section_middlebury(ctx, key: str, *, cmd, num, table, skipped, met) -> list[str]:
    folder = ctx.data / "middlebury"
    if not folder.is_dir():
        return skipped("Middlebury scenes", folder)
    lines = ["### 5g. The learned matcher on Middlebury: unseen and seen scenes apart, same images, same run", ""]
    rows, per = [], {}
    for scene in middlebury_scenes(folder):
        name = scene.name.split("-")[0]
        n = int(math.ceil(scene.ndisp / 16) * 16)
        sgbm = baseline_sgbm(n)
        ours = DisparityMatcher(DisparityOptions.preset("balanced").with_range(0, n))
        mb, dfc = _learned(n), _learned(n, weights="dfc")
        tb, cb, db = _timed(lambda s=sgbm, sc=scene: baseline_disparity(s, sc.left, sc.right), ctx.reps)
        to, co, do = _timed(lambda m=ours, sc=scene: m(sc.left, sc.right), ctx.reps)
        tl, cl, dl = _timed(lambda m=mb, sc=scene: m(sc.left, sc.right), ctx.reps)
        df = dfc(scene.left, scene.right)
        sb = evaluate_disparity(db, scene.disparity, mask=scene.mask)
        so = evaluate_disparity(do.disparity, scene.disparity, mask=scene.mask)
        sl = evaluate_disparity(dl.disparity, scene.disparity, mask=scene.mask)
        slm = evaluate_disparity(dl.measured_only(), scene.disparity, mask=scene.mask)
        sf = evaluate_disparity(df.disparity, scene.disparity, mask=scene.mask)
        sfm = evaluate_disparity(df.measured_only(), scene.disparity, mask=scene.mask)
        per[name] = {"sgbm": sb.bad_at(2.0), "sgbm_meas": sb.bad_at(2.0, estimated=True), "sgbm_density": sb.density,
                         "ours": so.bad_at(2.0), "mb": sl.bad_at(2.0), "mb_meas": slm.bad_at(2.0, estimated=True),
                         "mb_density": slm.density, "dfc": sf.bad_at(2.0), "tl": tl, "tb": tb}
        h, w = scene.left.shape[:2]
        rows.append([name, SEEN[name], f"{w}x{h}", str(n), num(100 * sb.bad_at(2.0), 1),
                     num(100 * sb.bad_at(2.0, estimated=True), 1), num(100 * sb.density, 1),
                     num(100 * so.bad_at(2.0), 1), f"**{num(100 * sl.bad_at(2.0), 1)}**",
                     num(100 * slm.bad_at(2.0, estimated=True), 1), num(100 * slm.density, 1),
                     num(100 * sf.bad_at(2.0), 1), num(100 * sfm.bad_at(2.0, estimated=True), 1),
                     num(100 * sfm.density, 1), num(1000 * tb, 0), num(1000 * to, 0), num(1000 * tl, 0),
                     num(1000 * cl, 0), f"{tl / tb:.0f}×", cmd(key)])

    def mean(names, field):
        return 100 * float(np.mean([per[k][field] for k in names if k in per]))

    groups = [("unseen by mb (Adirondack, Tsukuba)", ["Adirondack", "Tsukuba"]), ("test split (Cones)", ["Cones"]),
              ("trained on by mb (Motorcycle, Pipes, Reindeer)", ["Motorcycle", "Pipes", "Reindeer"])]
    for label, names in groups:
        if not any(k in per for k in names):
            continue
        rows.append([f"**mean, {label}**", "", "", "", num(mean(names, "sgbm"), 1), num(mean(names, "sgbm_meas"), 1),
                     num(mean(names, "sgbm_density"), 1), num(mean(names, "ours"), 1),
                     f"**{num(mean(names, 'mb'), 1)}**", num(mean(names, "mb_meas"), 1),
                     num(mean(names, "mb_density"), 1), num(mean(names, "dfc"), 1), "", "", "", "", "", "", "",
                     cmd(key)])
    lines += table(["scene", "mb weights", "size", "ndisp", "SGBM bad-2 %", "SGBM bad-2 % of estimated",
                    "SGBM density %", "epipolar (SGBM) bad-2 %", "mccnn mb bad-2 %", "mccnn mb bad-2 % of measured",
                    "mccnn mb measured %", "mccnn dfc bad-2 %", "mccnn dfc bad-2 % of measured",
                    "mccnn dfc measured %", "SGBM ms", "epipolar ms", "mccnn ms", "mccnn CPU ms",
                    "mccnn ÷ SGBM time", "command"], rows)
    unseen = [k for k in ("Adirondack", "Tsukuba") if k in per]
    if unseen:
        r_sgbm = mean(unseen, "mb") / mean(unseen, "sgbm")
        r_ours = mean(unseen, "mb") / mean(unseen, "ours")
        r_meas = mean(unseen, "mb_meas") / mean(unseen, "sgbm_meas")
        dens_ok = all(per[k]["mb_density"] >= per[k]["sgbm_density"] for k in unseen)
        lines += ["", "Targets on the scenes the mb weights never saw (Adirondack, Tsukuba; mean bad-2 counting "
                  "missing pixels as bad):", ""]
        lines += table(["target", "measured", "met?", "command"], [
            ["≤ 0.4× plain SGBM", f"{r_sgbm:.2f}×", met(r_sgbm <= 0.4), cmd(key)],
            ["≤ 0.7× today's epipolar", f"{r_ours:.2f}×", met(r_ours <= 0.7), cmd(key)],
            ["measured pixels ≤ 0.7× SGBM's, at no lower density", f"{r_meas:.2f}× (density "
             + ", ".join(f"{k} {100 * per[k]['mb_density']:.1f} % vs {100 * per[k]['sgbm_density']:.1f} %"
                         for k in unseen) + ")", met(r_meas <= 0.7 and dens_ok), cmd(key)]])
    lines += ["", ("`mccnn` is `--matcher mccnn` with the `balanced` preset: MC-CNN's fast network (CNES's "
                   "weights) gives each pixel 64 features, the cost is one minus their cosine, 8-path semi-global "
                   "matching (penalties 0.6 and 4.8, divided by 4 where the left image steps by 20 grey levels or "
                   "more along a path; chosen on the trained-on scenes only), arg-min and parabola, the "
                   "left-right check from the same aggregated volume, speckle filter, two Gauss–Newton sub-pixel "
                   "steps and hole filling, as for SGBM. The left-right check compares sub-pixel values on both "
                   "sides (the right image's winner gets the same parabola) and keeps a pixel when either right "
                   "pixel beside its match x − d agrees within 1 px, as OpenCV's own check tries both; until "
                   "2026-12-25 it compared the left value with the whole-pixel winner of the nearest right pixel "
                   "only (Tsukuba then: 98.6 % measured against SGBM's 98.8 %). The change was chosen on the "
                   "trained-on scenes only (Motorcycle, Pipes, Reindeer: 11 variants of the check, scored by right "
                   "minus wrong measured pixels; measured 90.1 → 91.2 %, bad-2 of measured 4.67 → 5.12 %) and "
                   "then measured here on the unseen ones. `mb`: the depthwise-separable fast network trained on "
                   "Middlebury; `dfc`: the paper's fast network trained on satellite images (Data Fusion Contest "
                   "2019), which has seen no Middlebury scene. A figure on a trained-on scene says nothing about "
                   "a new scene. Missing pixels count as bad; non-occluded pixels where the scene has a mask; "
                   "every density and measured share is over those same pixels (until 2026-12-25 the mccnn columns "
                   "counted the whole image, occluded borders included, against SGBM's non-occluded pixels). "
                   f"Times: medians of {ctx.reps} runs after a warm-up, one process, the three matchers "
                   "interleaved per scene; mccnn uses two threads (features, and the SGM's horizontal and "
                   "vertical paths), OpenCV its own pool. 1-minute load average when this part ended: "
                   f"{_load():.1f} on {os.cpu_count()} cores."), ""]
    return lines


def _load() -> float:
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")


def _low_texture(image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A weak texture: contrast cut to 12 % around mid-grey, then sensor noise of 1.5 grey levels."""
    out = 128.0 + 0.12 * (image.astype(np.float32) - 128.0) + rng.normal(0.0, 1.5, image.shape)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def section_synthetic(ctx, key: str, *, cmd, num, table, met) -> list[str]:
    """Synthetic scenes with exact truth, seen by no weights: planes, the textured world, low texture."""
    size = ImageSize(640, 480)
    rig = demo_rig(image_size=size)
    rect = rectify_calibrated(rig)
    fb = rect.focal_px * rect.baseline_m
    rng = np.random.default_rng(20)
    cases = []
    for z in (1.5, 3.0, 6.0):
        cases.append((f"plane {z:g} m", plane_scene(rig, z), False))
    cases.append(("tilted plane 3 m (40°)", plane_scene(rig, 3.0, tilt_deg=40.0), False))
    cases.append(("textured world (strips 1-10 m, wall)", depth_scene(rig, rect=rect), False))
    for z in (1.5, 3.0):
        cases.append((f"low texture: plane {z:g} m, coarse weak texture", plane_scene(rig, z, feature_px=12.0), True))
    cases.append(("low texture: textured world, weak", depth_scene(rig, rect=rect, feature_px=8.0), True))
    lines = ["### 5h. The learned matcher on synthetic scenes with exact truth (seen by no weights)", ""]
    rows, worse, low_better, sigma_rows = [], [], [], []
    lo, num_d = 0, 80
    for label, scene, low in cases:
        left = render_scene(rig.left, scene)
        right = render_scene(rig.right, scene, camera_from_scene=rig.right_from_left)
        from epipolar.stereo.rectifier import Rectifier

        left_r, right_r = Rectifier(rect, rig.left, rig.right)(left, right)
        if low:
            left_r, right_r = _low_texture(left_r, rng), _low_texture(right_r, rng)
        truth_d = fb / rectified_depth(rect, scene)
        truth_d[~np.isfinite(truth_d)] = 0
        sgbm = baseline_disparity(baseline_sgbm(num_d, lo, channels=1), left_r, right_r, lo)
        ours = DisparityMatcher(DisparityOptions.preset("balanced").with_range(lo, num_d))(left_r, right_r)
        mc = _learned(num_d, lo)(left_r, right_r)
        scores = [evaluate_disparity(d, truth_d) for d in (sgbm, ours.disparity, mc.disparity)]
        meas = evaluate_disparity(mc.measured_only(), truth_d)
        bad = [s.bad_at(1.0) for s in scores]
        worse.append(bad[2] <= bad[0] + 1e-9)
        if low:
            low_better.append(bad[2] < bad[0])
        err_o = ours.measured_only() - truth_d
        err_m = mc.measured_only() - truth_d
        ok_o, ok_m = np.abs(err_o) < 1.0, np.abs(err_m) < 1.0  # inliers: the σ model is about them
        rms_o = float(np.sqrt(np.mean(err_o[ok_o] ** 2))) if ok_o.any() else float("nan")
        rms_m = float(np.sqrt(np.mean(err_m[ok_m] ** 2))) if ok_m.any() else float("nan")
        rows.append([label, num(100 * bad[0], 2), num(100 * scores[0].density, 1), num(100 * bad[1], 2),
                     num(100 * ours.measured_fraction, 1), f"**{num(100 * bad[2], 2)}**",
                     num(100 * meas.bad_at(1.0, estimated=True), 2), num(100 * mc.measured_fraction, 1),
                     num(rms_o, 3), num(rms_m, 3), met(bad[2] <= bad[0] + 1e-9), cmd(key)])
        if label.startswith("plane") or label.startswith("tilted"):
            sigma_rows.append((label, rms_m))
    lines += table(["scene (640x480, demo rig, rectified)", "SGBM bad-1 %", "SGBM density %", "epipolar bad-1 %",
                    "epipolar measured %", "mccnn bad-1 %", "mccnn bad-1 % of measured", "mccnn measured %",
                    "epipolar disparity RMS px (inliers)", "mccnn disparity RMS px (inliers)",
                    "mccnn no worse than SGBM?", "command"], rows)
    worst = max(r for _, r in sigma_rows)
    lines += ["", "Targets:", ""]
    lines += table(["target", "measured", "met?", "command"], [
        ["no worse than SGBM anywhere (bad-1, missing counted)", f"{sum(worse)} of {len(worse)} scenes",
         met(all(worse)), cmd(key)],
        ["better than SGBM on low texture", f"{sum(low_better)} of {len(low_better)} scenes", met(all(low_better)),
         cmd(key)],
        ["σ model: observed disparity RMS on the planes ÷ predicted σ_d (0.25 px) ≤ 1.5",
         f"{worst / 0.25:.2f} (worst plane: {worst:.3f} px)", met(worst / 0.25 <= 1.5), cmd(key)]])
    lines += ["", ("Rendered exactly (supersampled) through the distorted demo rig, rectified once, all three "
                   "matchers on the same grey rectified pair, searching 0..80 px; truth from ray casting. "
                   "Bad-1: pixels more than 1 px off or missing, over every pixel with truth. Low texture: the "
                   "texture's contrast cut to 12 % around mid-grey plus Gaussian noise of 1.5 grey levels "
                   "(seeded), coarse features (12 px on the planes, 8 px in the world). The RMS columns are over "
                   "inliers (within 1 px): the spread the σ model describes, which StereoDepth reports with "
                   "σ_d = 0.25 px unless a rig file says otherwise; both matchers share the sub-pixel refinement. "
                   "mccnn's left-right check is 5g's (since 2026-12-25: sub-pixel values on both sides, either "
                   "right pixel beside the match; before it, mccnn measured 83.1 %, 86.2 % and 85.9 % of the three "
                   "low-texture scenes at bad-1 35.30 %, 34.86 % and 21.24 %, and the textured world 90.1 % at "
                   "5.12 %)."),
              ""]
    return lines


def _plane_fit_residual(points: np.ndarray) -> float:
    """Median |distance| to a plane fitted to the points by iteratively trimmed least squares, metres."""
    p = points
    for _ in range(4):
        c = p.mean(axis=0)
        _, _, vt = np.linalg.svd(p - c, full_matrices=False)
        dist = np.abs((points - c) @ vt[2])
        keep = dist <= np.percentile(dist, 80)
        p = points[keep]
    return float(np.median(dist))


def section_kitti(ctx, key: str, *, cmd, num, table, met) -> list[str]:
    """The KITTI frames (no ground truth, seen by no weights): left-right consistency and the road's flatness."""
    from epipolar.depth.stereo_depth import points_from_disparity
    from epipolar.io.kitti import import_kitti

    folder = ctx.data / "kitti_odometry_stereo_chenjiahao"
    if not folder.is_dir():
        return [f"_Skipped: data set `KITTI odometry` not found at `{folder}`._", ""]
    rig, rect = import_kitti(folder / "calib.txt", image_size=ImageSize(1241, 376))
    lo, n = 0, 128
    lines = ["### 5i. The learned matcher on the KITTI frames: left-right consistency and road flatness", ""]
    rows = []
    stats: dict[str, list] = {"sgbm": [], "ours": [], "mccnn": []}
    frames = sorted((folder / "image_2").glob("*.png"))[:10]
    matchers = {"ours": DisparityMatcher(DisparityOptions.preset("balanced", lr_check="off").with_range(lo, n)),
                "mccnn": _learned(n, lo, lr_check="off")}
    sgbm = baseline_sgbm(n, lo)
    for f in frames:
        left, right = cv2.imread(str(f)), cv2.imread(str(folder / "image_3" / f.name))
        flip = [np.ascontiguousarray(im[:, ::-1]) for im in (right, left)]
        for name in stats:
            if name == "sgbm":
                d = baseline_disparity(sgbm, left, right, lo)
                d_r = baseline_disparity(sgbm, flip[0], flip[1], lo)[:, ::-1]
            else:
                d = matchers[name](left, right).measured_only()
                d_r = matchers[name](flip[0], flip[1]).measured_only()[:, ::-1]
            h, w = d.shape
            xs = np.arange(w)[None, :]
            xm = np.rint(xs - np.nan_to_num(d, nan=1e6)).astype(int)
            inside = np.isfinite(d) & (xm >= 0) & (xm < w)
            partner = np.full(d.shape, np.nan)
            rr = np.broadcast_to(np.arange(h)[:, None], d.shape)
            partner[inside] = d_r[rr[inside], xm[inside]]
            consistent = inside & (np.abs(partner - d) <= 1.0)
            # the road: the bottom fifth of the image, the middle half of its width
            road = np.zeros(d.shape, bool)
            road[int(0.8 * h):, w // 4:3 * w // 4] = True
            pts = points_from_disparity(np.where(road, d, np.nan).astype(np.float32), rect).reshape(-1, 3)
            pts = pts[np.isfinite(pts).all(axis=1)]
            stats[name].append((float(consistent.sum() / max(np.isfinite(d).sum(), 1)), float(np.isfinite(d).mean()),
                                float(road[np.isfinite(d)].sum() / road.sum()),
                                _plane_fit_residual(pts.astype(np.float64)) if len(pts) > 100 else float("nan")))
    labels = {"sgbm": "plain SGBM", "ours": "epipolar (SGBM)", "mccnn": "mccnn mb"}
    for name, v in stats.items():
        a = np.array(v)
        rows.append([labels[name], num(100 * float(np.median(a[:, 0])), 1), num(100 * float(np.median(a[:, 1])), 1),
                     num(100 * float(np.median(a[:, 2])), 1), num(100 * float(np.nanmedian(a[:, 3])), 2), cmd(key)])
    lines += table(["matcher (no left-right check, so that the check measures)", "left-right consistent % of measured",
                    "measured %", "road measured %", "road: median distance to its plane cm", "command"], rows)
    lines += ["", (f"The {len(frames)} colour pairs (1241x376) of the KITTI odometry frames, searched 0..128 px. "
                   "Each matcher ran left-to-right and on the mirrored pair (right to left); a measured pixel is "
                   "consistent when the other view's disparity at its match agrees within 1 px. The road: the bottom "
                   "fifth of the image, the middle half of its width, turned into points through the rig's Q, a "
                   "plane fitted by trimmed least squares (80 %): the median distance of the measured points to it. "
                   "No ground truth here; no weights saw KITTI."), ""]
    return lines


_MEMORY_SCRIPT = r"""
import json, sys, time
import numpy as np
from epipolar.depth.disparity import DisparityMatcher, DisparityOptions
w, h, n = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
rng = np.random.default_rng(0)
base = rng.integers(0, 256, (h, w + n), dtype=np.uint8)
import cv2
base = cv2.GaussianBlur(base, (0, 0), 1.0)
left, right = base[:, :w].copy(), base[:, n // 2:n // 2 + w].copy()  # a plane at disparity n / 2
def hwm():  # peak resident memory of this process image, MiB (ru_maxrss would count the parent's from fork)
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
before = hwm()
t = time.perf_counter()
m = DisparityMatcher(DisparityOptions.preset("balanced", matcher="mccnn").with_range(0, n))
r = m(left, right)
d = r.measured_only()
print(json.dumps({"peak_mib": hwm(), "before_mib": before,
                  "wall_s": time.perf_counter() - t, "measured": float(r.measured_fraction),
                  "median_px": float(np.nanmedian(d))}))
"""


def section_speed(ctx, key: str, *, cmd, num, table, met) -> list[str]:
    """Time of a Middlebury quarter-size pair beside SGBM; memory at 6 MP; run mode's cycle at 320x240."""
    lines = ["### 5j. The learned matcher's time and memory", ""]
    rows = []
    folder = ctx.data / "middlebury"
    adirondack = next((s for s in middlebury_scenes(folder) if s.name.startswith("Adirondack")), None) \
        if folder.is_dir() else None
    if adirondack is not None:
        s = adirondack
        sgbm = baseline_sgbm(80)
        mb = _learned(80)
        tb, cb, _ = _timed(lambda: baseline_disparity(sgbm, s.left, s.right), ctx.reps)
        tl, cl, r = _timed(lambda: mb(s.left, s.right), ctx.reps)
        stages = ", ".join(f"{k} {1000 * v:.0f}" for k, v in r.time_s.items() if k != "total")
        rows.append(["Adirondack quarter size (718x496, 80 disparities), balanced", f"**{tl:.2f} s**",
                     f"{cl:.2f} s", f"{1000 * tb:.0f} ms ({1000 * cb:.0f} ms CPU)", f"{tl / tb:.0f}×",
                     f"≤ 1.5 s: {met(tl <= 1.5)}", f"stages ms: {stages}", cmd(key)])
    w, h, n = 3000, 2000, 192
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1] / "src")}
    out = subprocess.run([sys.executable, "-c", _MEMORY_SCRIPT, str(w), str(h), str(n)], capture_output=True, text=True,
                         env=env, check=True)
    mem = json.loads(out.stdout.strip().splitlines()[-1])
    rows.append([f"6 MP ({w}x{h}, {n} disparities), balanced, a textured plane at {n // 2} px",
                 f"{mem['wall_s']:.1f} s", "", "", "", f"peak memory {mem['peak_mib']:.0f} MiB (the process; "
                 f"{mem['before_mib']:.0f} before matching) ≤ 2048: {met(mem['peak_mib'] <= 2048)}",
                 f"median {mem['median_px']:.2f} px, {100 * mem['measured']:.1f} % measured", cmd(key)])
    import tempfile

    from common import depth_scene_pair, write_frames
    from depth import run_cycles

    rig, rect, left, right = depth_scene_pair(ImageSize(320, 240))
    with tempfile.TemporaryDirectory(dir=ctx.tmp) as tmp:
        folder_run = write_frames(Path(tmp), left, right, 8)
        result = run_cycles(rig, rect, folder_run, 8, matcher="mccnn")
    rows.append(["run mode, 320x240, `--preset fast --matcher mccnn --range 1m..10m`, 8 cycles",
                 f"{1000 * result['median_s']:.0f} ms per cycle (median), p95 {1000 * result['p95_s']:.0f} ms", "", "",
                 "", f"< 5 s per cycle: {met(result['p95_s'] < 5.0)}", "", cmd(key)])
    lines += table(["case", "mccnn wall", "mccnn CPU", "plain SGBM", "mccnn ÷ SGBM", "target", "notes", "command"],
                   rows)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    lines += ["", (f"Wall times are medians of {ctx.reps} runs after a warm-up (the buffers of the cost volume are "
                   "kept between pairs, as depth, batch and run do), SGBM timed in the same run; CPU is the "
                   "process's CPU time (both threads). The 6 MP run is a fresh process: its peak resident memory, "
                   f"everything included. 1-minute load average when this part ended: {load:.1f} on "
                   f"{os.cpu_count()} cores."), ""]
    return lines
