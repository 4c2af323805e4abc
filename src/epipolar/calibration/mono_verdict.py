"""The findings of a camera calibration's own figures: too few or too similar views, frontoparallel sets,
residuals that grow towards the edge, blur and over-fitting, in plain words. What the projection over
the use region says (uncovered corners, uncertainty, the model's field) is judged in
:mod:`epipolar.calibration.grading`, which makes the verdict of both.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence

import numpy as np

from epipolar.calibration.types import VerdictThresholds, ViewResult
from epipolar.core.camera import CameraModel, ImageSize, LensModel
from epipolar.core.quality import Reason, Severity

__all__ = [
    "corner_coverage", "judge_camera", "judge_smear", "judge_smear_shift", "larger_board", "pose_diversity",
    "rms_reasons", "smeared_views", "smooth_residuals", "view_stretch",
]

def corner_coverage(points: np.ndarray, size: ImageSize, *, cells: tuple[int, int] = (10, 10)) -> float:
    if len(points) == 0:
        return 0.0
    gx = np.clip((points[:, 0] + 0.5) / size.width * cells[0], 0, cells[0] - 1).astype(int)
    gy = np.clip((points[:, 1] + 0.5) / size.height * cells[1], 0, cells[1] - 1).astype(int)
    return len(set(zip(gx.tolist(), gy.tolist()))) / (cells[0] * cells[1])


def smooth_residuals(objs: Sequence[np.ndarray], residuals: Sequence[np.ndarray], spacing_m: float) -> tuple[float, float] | None:
    """(smooth, noise): RMS of the part of the residuals that is smooth across the board, and of the rest, px.

    Independent corner noise of variance s² per axis gives second differences along a row
    of board points, ``r_a - 2 r_b + r_c``, a variance of 6 s²; a smooth residual field (a
    lens model too weak, a board that is not flat) nearly cancels in them. So
    E|r_a - 2 r_b + r_c|² / 6 estimates the noise variance, and what is left of E|r|² the
    smooth part's. None when no three neighbouring points lie in a row.
    """
    second_sq = 0.0
    n_triples = 0
    total_sq = 0.0
    n_points = 0
    quantum = spacing_m / 1000
    for obj, res in zip(objs, residuals):
        xy = obj[:, :2]
        where = {tuple(k): j for j, k in enumerate(np.round(xy / quantum).astype(np.int64).tolist())}
        gap = np.linalg.norm(xy[:, None] - xy[None, :], axis=2)
        for a, b in zip(*np.nonzero(np.abs(gap - spacing_m) <= 0.01 * spacing_m)):
            c = where.get(tuple(np.round((2 * xy[b] - xy[a]) / quantum).astype(np.int64).tolist()))
            if c is not None and a < c:
                second_sq += float(np.sum((res[a] - 2 * res[b] + res[c]) ** 2))
                n_triples += 1
        total_sq += float(np.sum(res**2))
        n_points += len(res)
    if n_triples == 0:
        return None
    noise_sq = second_sq / (6 * n_triples)
    return math.sqrt(max(total_sq / n_points - noise_sq, 0.0)), math.sqrt(noise_sq)


def pose_diversity(pose_groups: np.ndarray, th: VerdictThresholds) -> list[Reason]:
    """The finding on views that repeat a board pose (``same-poses``).

    ``pose_groups`` labels each used view with its board pose (:func:`same_pose_groups`).
    Fewer than ``min_distinct_poses`` poses is a problem whatever the number of files (one
    photo saved again and again determines no focal length); fewer than
    ``recommended_views`` poses among at least that many views is a warning; a few repeats
    among enough poses are a note.
    """
    labels = np.asarray(pose_groups, dtype=int).reshape(-1)
    n_views, n_poses = len(labels), len(set(labels.tolist()))
    if n_views == n_poses:
        return []
    tol = f"their corners within {th.same_pose_px:g} px of each other"
    if n_poses < th.min_distinct_poses:
        return [Reason("same-poses", Severity.PROBLEM,
                       f"the {n_views} views show the board in only {n_poses} pose{'s' if n_poses > 1 else ''} "
                       f"({tol}): copies of one photo, or a board that never moved; the intrinsics need at least "
                       f"{th.min_distinct_poses} different poses (10-20 for a trustworthy result), so move or turn "
                       "the board between shots")]
    if n_poses < th.recommended_views <= n_views:
        return [Reason("same-poses", Severity.WARNING,
                       f"the {n_views} views show only {n_poses} different board poses ({tol}); repeated poses add "
                       f"no information and are counted once in the uncertainty; take {th.recommended_views}-20 "
                       "views with the board at varied angles, distances and positions")]
    return [Reason("same-poses", Severity.INFO,
                   f"{n_views - n_poses} view(s) repeat the board pose of another ({tol}): counted once in the "
                   "uncertainty and kept together in the cross-validation")]


def larger_board(views: Sequence[ViewResult]) -> list[Reason]:
    """The finding on views in which the chessboard goes on beyond the corners found (``board-larger``).

    ``--board chessboard:8x6`` on photos of a 9x6 board finds an 8x6 part of it in most
    views: each part is a good grid, so the fit passes, but which part was found may change
    from view to view (and between the two cameras of a rig), and the board's origin with
    it. A warning, naming the views.
    """
    seen = [v for v in views if v.board_continues]
    if not seen:
        return []
    names = ", ".join(_basename(v.name) for v in seen[:5]) + (" …" if len(seen) > 5 else "")
    return [Reason("board-larger", Severity.WARNING,
                   f"a larger chessboard is visible in {len(seen)} of {len(views)} views ({names}): the board goes "
                   "on beyond the corners found, so --board names a smaller board than the one photographed, and "
                   "each view may have found another part of it; count the inner corners (where four squares "
                   "meet) along each side and give that --board")]


def rms_reasons(rms: float, good_px: float, usable_px: float, what: str, causes: str, *,
                fair_note: str = "") -> list[Reason]:
    """The fit-quality rule of the camera, the DLT and the array verdicts: ``rms-high`` (a problem)
    above ``usable_px``, ``rms-fair`` (a warning) above ``good_px``, nothing otherwise (or for NaN).
    ``what`` names the RMS, ``causes`` says what a high one means, ``fair_note`` ends the fair one's
    parenthesis."""
    if rms > usable_px:
        return [Reason("rms-high", Severity.PROBLEM, f"{what} {rms:.2f} px is above {usable_px:g} px: {causes}")]
    if rms > good_px:
        return [Reason("rms-fair", Severity.WARNING,
                       f"{what} {rms:.2f} px is above {good_px:g} px (acceptable up to {usable_px:g} px{fair_note})")]
    return []


def judge_camera(camera: CameraModel, views: Sequence[ViewResult], pts: np.ndarray, all_res: np.ndarray, rms: float,
           holdout_rms: float | None, K_std: np.ndarray, tilts: np.ndarray, th: VerdictThresholds, model: LensModel,
           size: ImageSize, *, n_images: int,
           rejected: Sequence[tuple[np.ndarray, np.ndarray]] = (),
           smooth: tuple[float, float] | None = None, extra: Sequence[Reason] = (),
           pose_groups: np.ndarray | None = None) -> list[Reason]:
    """The plain-language findings of the calibration's own figures (the grading adds those of the
    projection over the use region, and makes the verdict).

    ``rejected`` holds, per view, its (N, 2) corners and an (N,) mask of those farther from
    the final model than the outlier limit (dropped views included); ``smooth`` is
    :func:`_smooth_residuals`' (smooth, noise) RMS pair; ``extra`` are findings made
    elsewhere (projection uncertainty, smeared views) that take part in the verdict;
    ``pose_groups`` labels the used views by board pose (see :func:`pose_diversity`).
    """
    R: list[Reason] = []
    used = [v for v in views if v.used]
    n = len(used)
    # 1. fit quality
    R += rms_reasons(rms, th.rms_good_px, th.rms_usable_px, "reprojection RMS",
                     "corners are not where the model puts them (blur, a bent or badly printed board, wrong board spec, "
                     "or a model too weak for the lens)",
                     fair_note="; at 4K you may accept more with --rms-good/--rms-usable")
    # 2. number of views
    if n < th.recommended_views:
        R.append(Reason("few-views", Severity.WARNING,
                        f"only {n} views were usable; 10–20 views with the board at varied angles, distances and "
                        "positions are needed before the intrinsics can be trusted"))
    # 3. frontoparallel
    fx_rel = K_std[0, 0] / camera.fx
    p90 = float(np.percentile(tilts, 90)) if len(tilts) else 0.0
    if p90 < th.min_tilt_deg:
        sev = Severity.PROBLEM if fx_rel > th.max_focal_rel_std else Severity.WARNING
        R.append(Reason("frontoparallel", sev,
                        f"the board was nearly facing the camera in every view (90 % of views tilted less than "
                        f"{p90:.0f}°): the focal length is then poorly determined (fx ± {K_std[0, 0]:.1f} px, "
                        f"{100 * fx_rel:.1f} %); add views with the board tilted 30–45° left, right, up and down"))
    elif fx_rel > th.max_focal_rel_std:
        sev = Severity.PROBLEM if fx_rel > th.focal_poor_factor * th.max_focal_rel_std else Severity.WARNING
        R.append(Reason("focal-uncertain", sev,
                        f"the focal length is uncertain: fx = {camera.fx:.1f} ± {K_std[0, 0]:.1f} px "
                        f"({100 * fx_rel:.1f} %); add views at other angles and distances"))
    # 4. coverage of the image corners: judged with the projection over the use region (calibration.grading)
    w, h = size.cv
    # 5. structured residuals
    # radii relative to the farthest corner from the principal point (at most the half diagonal):
    # a barrel or fisheye lens may never put a corner in the image corners
    cxy = np.array([camera.cx, camera.cy])
    rad_px = np.linalg.norm(pts - cxy, axis=1)
    r_ref = max(min(float(rad_px.max()), 0.5 * math.hypot(w, h)), 1.0)
    rad = rad_px / r_ref
    norms2 = np.sum(all_res**2, axis=1)
    inner, outer = rad < th.edge_inner_radius, rad > th.edge_outer_radius
    finding = None
    if outer.sum() >= th.edge_min_corners and inner.sum() >= th.edge_min_corners:
        rin, rout = math.sqrt(float(norms2[inner].mean())), math.sqrt(float(norms2[outer].mean()))
        radial = np.sum(all_res[outer] * (pts[outer] - cxy), axis=1) / np.maximum(
            np.linalg.norm(pts[outer] - cxy, axis=1), 1e-9)
        t_stat = abs(radial.mean()) / (radial.std(ddof=1) / math.sqrt(len(radial)) + 1e-12)
        if (rout > th.edge_rms_ratio * rin and rout > th.edge_rms_min_px) or (
                t_stat > th.edge_radial_t and abs(radial.mean()) > th.edge_radial_min_px):
            finding = (f"residuals grow towards the edge of the image ({rout:.2f} px RMS beyond "
                       f"{100 * th.edge_outer_radius:.0f} % of the radius "
                       f"the corners reach, against {rin:.2f} px in the centre, mean radial {radial.mean():+.2f} px)")
    # the same misfit after the outlier rejection dropped it: the rejected corners are the ones
    # farthest from the principal point (a bad view near the edge looks alike; the advice is the same)
    n_in = n_in_far = n_out = n_out_far = 0
    for corners, far in rejected:
        r = np.linalg.norm(corners - cxy, axis=1) / r_ref
        inside, outside = r < th.edge_inner_radius, r > th.edge_outer_radius
        n_in, n_in_far = n_in + int(inside.sum()), n_in_far + int((far & inside).sum())
        n_out, n_out_far = n_out + int(outside.sum()), n_out_far + int((far & outside).sum())
    n_far = sum(int(far.sum()) for _, far in rejected)
    rate_in, rate_out = n_in_far / max(n_in, 1), n_out_far / max(n_out, 1)
    if (finding is None and n_far >= th.edge_outliers_min and n_out_far >= th.edge_outliers_share * n_far
            and rate_out > th.edge_outlier_rate_ratio * rate_in):
        finding = (f"{n_out_far} of the {n_far} corners that do not fit the model lie beyond "
                   f"{100 * th.edge_outer_radius:.0f} % of the radius the "
                   f"corners reach ({100 * rate_out:.0f} % of the corners there, {100 * rate_in:.0f} % in the centre) "
                   "and were dropped as outliers")
    if finding is None and smooth is not None and smooth[0] > max(th.smooth_min_px, smooth[1]):
        finding = (f"the residuals vary smoothly across the board: {smooth[0]:.2f} px RMS of them is shared by "
                   f"neighbouring corners, against {smooth[1]:.2f} px of corner noise (a board that is not flat "
                   "does this too)")
    if finding is not None:
        better = {"standard": "rational", "rational": "thin-prism", "thin-prism": "tilted"}.get(model.value)
        hint = f"; try --model {better}" if better else ""
        R.append(Reason("residuals-structured", Severity.WARNING,
                        f"{finding}: the distortion model is too weak for this lens{hint}"))
    # 6. blur
    blurred = [v for v in used if v.sharpness_px is not None and v.sharpness_px > th.blur_limit_px]
    if blurred:
        names = ", ".join(_basename(v.name) for v in blurred[:5]) + (" …" if len(blurred) > 5 else "")
        R.append(Reason("blurred-views", Severity.WARNING,
                        f"{len(blurred)} view(s) are blurred (edge width above {th.blur_limit_px:g} px): {names}; "
                        "hold the board still, use more light or a shorter exposure"))
    # 7. over-fitting
    if (holdout_rms is not None and holdout_rms > th.holdout_ratio * rms
            and holdout_rms - rms > th.holdout_min_excess_px):
        sev = Severity.PROBLEM if holdout_rms > th.holdout_ratio_poor * rms else Severity.WARNING
        R.append(Reason("overfit", sev,
                        f"on views left out of the fit the RMS is {holdout_rms:.2f} px against {rms:.2f} px on the views "
                        "fitted: the model is over-fitted to too few views; add views or use a simpler model"))
    if holdout_rms is None:
        R.append(Reason("no-holdout", Severity.WARNING,
                        "too few views to cross-validate: nothing checks the intrinsics on views they were not fitted to"))
    if pose_groups is not None:
        R += pose_diversity(pose_groups, th)
    R += larger_board(views)
    # 8. dropped material (information)
    dropped = [v for v in views if not v.used]
    if dropped:
        R.append(Reason("views-skipped", Severity.INFO,
                        f"{len(dropped)} of {n_images} images were not used (see views for each reason)"))
    n_out = sum(v.n_outliers for v in used)
    if n_out:
        R.append(Reason("corners-dropped", Severity.INFO, f"{n_out} corner(s) were dropped as outliers"))
    exif = [v for v in views if v.reason and "EXIF" in v.reason]
    if exif:
        R.append(Reason("exif-orientation", Severity.INFO,
                        f"{len(exif)} image(s) carry an EXIF rotation that was not applied: the calibration is for the "
                        "pixels as stored; rotate images the same way before using this camera file on them"))
    R.extend(extra)
    return R


def _basename(name: str) -> str:
    return os.path.basename(name)


# --- smeared views: motion blur, rolling-shutter-like smear ---------------------------
def view_stretch(view: ViewResult, th: VerdictThresholds) -> float | None:
    """How far a view's residuals are stretched along one direction: sqrt(λmax / λmin) of their 2x2
    scatter (1 for round noise); None for fewer than ``smear_min_corners`` corners."""
    if view.residuals_px is None:
        return None
    r = np.asarray(view.residuals_px, dtype=np.float64)
    if view.inlier is not None:
        r = r[np.asarray(view.inlier, dtype=bool)]
    if len(r) < th.smear_min_corners:
        return None
    ev = np.linalg.eigvalsh(r.T @ r / len(r))
    return math.sqrt(ev[1] / ev[0]) if ev[0] > 0 else float("inf")


def smeared_views(views: Sequence[ViewResult], th: VerdictThresholds) -> tuple[list[ViewResult], int, int]:
    """The used views that are blurred or whose residuals are stretched, with the count of each kind."""
    out, n_blur, n_stretch = [], 0, 0
    for v in views:
        if not v.used:
            continue
        blurred = v.sharpness_px is not None and v.sharpness_px > th.blur_limit_px
        stretch = view_stretch(v, th)
        stretched = stretch is not None and stretch > th.smear_ratio
        n_blur += blurred
        n_stretch += stretched
        if blurred or stretched:
            out.append(v)
    return out, n_blur, n_stretch


def judge_smear(views: Sequence[ViewResult], th: VerdictThresholds) -> list[Reason]:
    """A set made mostly of smeared views: their corners are biased along the motion, and the fit takes
    that bias into the intrinsics while the residuals stay small."""
    smeared, n_blur, n_stretch = smeared_views(views, th)
    n = sum(v.used for v in views)
    if len(smeared) < th.smear_min_views or len(smeared) <= th.smear_share_poor * n:
        return []
    names = ", ".join(_basename(v.name) for v in smeared[:5]) + (" …" if len(smeared) > 5 else "")
    return [Reason("smeared-views", Severity.PROBLEM,
                   f"{len(smeared)} of the {n} views are smeared along the board's motion ({n_blur} blurred, "
                   f"{n_stretch} with residuals stretched along one direction): {names}. Motion blur and "
                   "rolling-shutter smear move corners along the motion; the fit absorbs that into the intrinsics "
                   f"while the residuals stay small, and the {n - len(smeared)} clean views are too few to check "
                   "it. Hold the board still for each view (guided capture keeps only still views)")]


def judge_smear_shift(shifts: Sequence[tuple[str, float, float, float]], n_clean: int, n_smeared: int,
                      th: VerdictThresholds) -> list[Reason]:
    """Findings from the calibration repeated on the clean views alone.

    ``shifts`` holds, per intrinsic, (name, value with all views, value with the clean views,
    std of the clean solution); a shift beyond ``smear_shift_sigma`` stds is a problem.
    """
    moved = [(name, a, b, s) for name, a, b, s in shifts if s > 0 and abs(a - b) > th.smear_shift_sigma * s]
    if not moved:
        return []
    name, a, b, s = max(moved, key=lambda m: abs(m[1] - m[2]) / m[3])
    more = f" (and {', '.join(m[0] for m in moved if m[0] != name)})" if len(moved) > 1 else ""
    return [Reason("smeared-views-pull", Severity.PROBLEM,
                   f"the {n_smeared} smeared views pull the calibration: on the {n_clean} clean views alone {name} is "
                   f"{b:.2f} ± {s:.2f} against {a:.2f} with all views ({abs(a - b) / s:.1f} σ){more}; the standard "
                   "deviations now cover that shift. Leave the smeared views out or recapture them with the board "
                   "held still")]
