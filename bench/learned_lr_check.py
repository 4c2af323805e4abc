"""How the learned matcher's left-right check was chosen (issue 20): its variants on the Middlebury scenes.

Run: ``OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/learned_lr_check.py`` (the scenes the mb
weights were trained on: Motorcycle, Pipes, Reindeer; the choice was made on these only), then
with ``--unseen`` (Adirondack, Tsukuba, Cones: measured after the choice, never chosen on).

Every variant starts from the same volume and left and right winners; only the check differs,
then the speckle filter, two Gauss–Newton steps and hole filling run as in ``balanced``.
Printed per scene and as a mean: measured % (non-occluded pixels), bad-2 of the measured
pixels, bad-2 of the filled map (missing counted as bad), and the score the choice used:
right minus wrong measured pixels, in points of the non-occluded pixels, against ``nearest``
(the check until 2026-12-25): a group of pixels is worth keeping when it is more often right
than wrong. The stage that drops each pixel is printed too (edge, check, speckle), with the
bad-2 of the dropped pixels' own values.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import cv2
import numpy as np

from epipolar.depth.disparity import DisparityMatcher, DisparityOptions
from epipolar.depth.evaluation import evaluate_disparity
from epipolar.depth.learned import LearnedCost, mccnn_features, sgm_aggregate
from epipolar.depth.refine import fill_holes, refine_disparity
from epipolar.io.middlebury import middlebury_scenes

_FIXED = 16.0  # OpenCV's fixed point, for its speckle filter

TRAINED = ("Motorcycle", "Pipes", "Reindeer")
UNSEEN = ("Adirondack", "Tsukuba", "Cones")


def _whole_right(left: np.ndarray, right: np.ndarray, n: int) -> np.ndarray:
    """The right winner without its parabola (whole pixels), as before 2026-12-25, from the
    same volume rebuilt with the public pieces (features, one minus the cosine, 8-path SGM with
    the matcher's penalties and edge rule): its left winners agree with the matcher's on
    99.6-100 % of the pixels (Motorcycle, Tsukuba; the rest mostly outside the right image)."""
    fl, fr = mccnn_features(left), mccnn_features(right)
    h, w, _ = fl.shape
    C = np.ones((h, n, w), np.float32)
    for d in range(n):
        C[:, d, d:] = 1 - np.einsum("ywc,ywc->yw", fl[:, d:], fr[:, :w - d])
    S = sgm_aggregate(C, p1=0.6, p2=4.8, paths=8, guide=cv2.cvtColor(left, cv2.COLOR_BGR2GRAY).astype(np.float32))
    nd = n
    best = np.full((h, w), np.inf, np.float32)
    arg = np.full((h, w), np.nan, np.float32)
    for k in range(nd):
        lo, hi = max(0, -k), min(w, w - k)
        col = S[:, k, lo + k:hi + k]
        b = col < best[:, lo:hi]
        best[:, lo:hi][b] = col[b]
        arg[:, lo:hi][b] = k
    return arg


def _partner(d_right: np.ndarray, xm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    h, w = d_right.shape
    rows = np.broadcast_to(np.arange(h)[:, None], (h, w))
    inside = (xm >= 0) & (xm < w)
    p = np.full((h, w), np.nan, np.float32)
    p[inside] = d_right[rows[inside], xm[inside]]
    return p, inside


def _check(variant: str, d: np.ndarray, whole: np.ndarray, sub: np.ndarray, chosen: np.ndarray) -> np.ndarray:
    xs = np.arange(d.shape[1])[None, :]
    fin, dz = np.isfinite(d), np.nan_to_num(d, nan=-1e6)
    if variant.startswith("nearest"):  # sub-pixel left against the whole-pixel right winner, tolerance as named
        p, inside = _partner(whole, np.rint(xs - dz).astype(np.int64))
        with np.errstate(invalid="ignore"):
            ok = fin & inside & (np.abs(p - d) <= float(variant.partition(" ")[2]))
    elif variant == "whole pixels":  # both winners in whole pixels, 1 px
        k = np.rint(dz).astype(np.int64)
        p, inside = _partner(whole, xs - k)
        with np.errstate(invalid="ignore"):
            ok = fin & inside & (np.abs(p - k) <= 1)
    elif variant == "opencv":  # OpenCV's disp12MaxDiff: floor and ceil of d, whole pixels, fails only if both do
        fail = np.ones(d.shape, bool)
        for k in (np.floor(dz), np.ceil(dz)):
            k = k.astype(np.int64)
            p, inside = _partner(whole, xs - k)
            with np.errstate(invalid="ignore"):
                fail &= inside & np.isfinite(p) & (np.abs(p - k) > 1)
        ok = fin & ~fail
    elif variant.startswith("sub-pixel nearest"):  # both sub-pixel, the nearest right pixel
        k = np.rint(dz).astype(np.int64)
        p, inside = _partner(sub, xs - k)
        with np.errstate(invalid="ignore"):
            ok = fin & inside & (np.abs(p - d) <= float(variant.rpartition(" ")[2]))
    elif variant == "sub-pixel interpolated":  # both sub-pixel, the right disparity interpolated at x - d
        x = xs - dz
        k0 = np.floor(x).astype(np.int64)
        t = (x - k0).astype(np.float32)
        p0, i0 = _partner(sub, k0)
        p1, i1 = _partner(sub, k0 + 1)
        with np.errstate(invalid="ignore"):
            ok = fin & i0 & i1 & (np.abs((1 - t) * p0 + t * p1 - d) <= 1)
    elif variant == "sub-pixel, either beside (chosen)":  # the matcher's own check, as shipped
        return chosen
    else:
        raise ValueError(variant)
    return np.where(ok, d, np.float32(np.nan)).astype(np.float32)


VARIANTS = ("nearest 1.0", "nearest 1.146", "nearest 1.5", "nearest 2.0", "whole pixels", "opencv",
            "sub-pixel nearest 1.0", "sub-pixel nearest 1.146", "sub-pixel nearest 1.5", "sub-pixel interpolated",
            "sub-pixel, either beside (chosen)")


def main() -> None:
    names = UNSEEN if "--unseen" in sys.argv else TRAINED
    data = Path(__file__).resolve().parents[2] / "shared" / "data" / "middlebury"
    res: dict[tuple[str, str], tuple[float, float, float]] = {}
    for scene in middlebury_scenes(data):
        name = scene.name.split("-")[0]
        if name not in names:
            continue
        n = int(math.ceil(scene.ndisp / 16) * 16)
        d0, sub = LearnedCost()(scene.left, scene.right, 0, n)
        whole = _whole_right(scene.left, scene.right, n)
        # the shipped check alone: the edge rule and the check, no speckle filter, refinement or filling
        chosen = DisparityMatcher(DisparityOptions.preset("balanced", matcher="mccnn", speckle_window=0,
                                                          refine_iterations=0, fill=False).with_range(0, n))(
            scene.left, scene.right).measured_only()
        w = d0.shape[1]
        xs = np.arange(w, dtype=np.float32)[None, :]
        base = d0.copy()
        with np.errstate(invalid="ignore"):
            base[(xs - base < 4.5) | (xs - base > w - 5.5)] = np.nan  # the edge rule of _match_learned
        mask = scene.mask & np.isfinite(scene.disparity)
        raw_err = np.abs(refine_disparity(scene.left, scene.right, d0, iterations=2, window=9) - scene.disparity)
        for v in VARIANTS:
            d = _check(v, base, whole, sub, chosen)
            checked = d.copy()
            fixed = np.where(np.isfinite(d), np.round(d * _FIXED), -_FIXED).astype(np.int16)
            cv2.filterSpeckles(fixed, -_FIXED, 100, 2 * _FIXED)
            d[fixed == -_FIXED] = np.nan
            d = refine_disparity(scene.left, scene.right, d, iterations=2, window=9)
            sm = evaluate_disparity(d, scene.disparity, mask=scene.mask)
            sf = evaluate_disparity(fill_holes(d), scene.disparity, mask=scene.mask)
            res[(name, v)] = (sm.density, sm.bad_at(2.0, estimated=True), sf.bad_at(2.0))
            if v in ("nearest 1.0", "sub-pixel, either beside (chosen)"):
                stages = [("edge", np.isfinite(d0) & np.isnan(base)), ("check", np.isfinite(base) & np.isnan(checked)),
                          ("speckle", np.isfinite(checked) & np.isnan(d))]
                print(f"{name:10s} {v:34s} dropped: " + "; ".join(
                    f"{lab} {100 * (s & mask).sum() / mask.sum():.2f} % (bad-2 of their values "
                    f"{100 * np.mean(raw_err[s & mask] > 2) if (s & mask).any() else float('nan'):.0f} %)"
                    for lab, s in stages))
    print()
    print(f"| variant | {' | '.join(f'{k} measured % / bad-2 of measured % / filled bad-2 %' for k in names)} | "
          "mean measured % | mean bad-2 of measured % | mean filled bad-2 % | right − wrong, points against "
          "`nearest 1.0` (mean; per scene) |")
    print("|" + "---|" * (len(names) + 5))
    for v in VARIANTS:
        per = [res[(k, v)] for k in names]
        gain = [d * (1 - 2 * b) - res[(k, "nearest 1.0")][0] * (1 - 2 * res[(k, "nearest 1.0")][1])
                for k, (d, b, _) in zip(names, per, strict=True)]
        m = np.mean(per, axis=0)
        print(f"| {v} | " + " | ".join(f"{100 * d:.2f} / {100 * b:.2f} / {100 * f:.2f}" for d, b, f in per)
              + f" | {100 * m[0]:.2f} | {100 * m[1]:.2f} | {100 * m[2]:.2f} | {100 * np.mean(gain):+.3f}; "
              + ", ".join(f"{100 * g:+.3f}" for g in gain) + " |")


if __name__ == "__main__":
    main()
