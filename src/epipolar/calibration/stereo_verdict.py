"""How far to trust a stereo rig: the quality figures of a solve, the check of a rig on new
points, and the verdict with its reasons.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence

import numpy as np

from epipolar.calibration.grading import GradeOptions, grade_calibration
from epipolar.calibration.stereo_bundle import bundle_adjust_rig, n_intrinsics
from epipolar.calibration.stereo_pairs import (
    StereoPairs,
    collect_pairs,
    few_pairs_message,
    pairs_image_size,
    subset_pairs,
)
from epipolar.calibration.stereo_poses import (
    CHI2_6_MEDIAN,
    pose_from_points,
    pose_mahalanobis,
    pose_residuals,
    relative_poses,
)
from epipolar.calibration.stereo_types import (
    DepthUncertainty,
    ErrorStats,
    IntrinsicsMode,
    PairResult,
    StereoCalibration,
    StereoOptions,
    StereoThresholds,
)
from epipolar.calibration.types import MonoCalibration
from epipolar.core.errors import CalibrationError, InputError
from epipolar.core.geometry import Pose, as_points
from epipolar.core.quality import Reason, Severity, verdict_of
from epipolar.detection.types import Detection
from epipolar.stereo.epipolar import epipolar_distances
from epipolar.stereo.rectification import (
    Rectification,
    rectified_offsets,
    rectify_calibrated,
)
from epipolar.stereo.rig import StereoRig
from epipolar.targets.board import Board

__all__ = ["check_rectification", "check_stereo", "depth_table", "evaluate_rig", "grade_options"]


def grade_options(options: StereoOptions) -> GradeOptions:
    """How a rig is graded: the use region, working distance and thresholds of its cameras' options."""
    mono = options.mono_options
    return GradeOptions(use_region=mono.use_region, distance_m=mono.distance_m, thresholds=mono.thresholds)


def check_rectification(rig: StereoRig, left_px, right_px, *, rect: Rectification | None = None) -> ErrorStats:
    """Rectified vertical error of matching points: the direct test of a rig's rectification.

    Parameters
    ----------
    rig : StereoRig
    left_px, right_px : (N, 2) array_like
        Raw (distorted) pixels of the same N scene points in the left and right images,
        e.g. board corners of a new pair.
    rect : Rectification, optional
        The rectification to test (default: ``rectify_calibrated(rig)``).

    Returns
    -------
    ErrorStats
        Of |Δy| (|Δx| for vertical rigs) after rectification, pixels. A rig that has moved
        since calibration (a camera knocked by half a degree) shows several pixels.

    Raises
    ------
    InputError
        If the two point sets differ in shape or are empty.

    Examples
    --------
    >>> stats = check_rectification(rig, corners_left, corners_right)  # doctest: +SKIP
    >>> stats.median < 0.25  # doctest: +SKIP
    True
    """
    a = as_points(left_px, dim=2, name="left_px")
    b = as_points(right_px, dim=2, name="right_px")
    if len(a) != len(b):
        raise InputError(f"left_px and right_px must hold the same points, got {len(a)} and {len(b)}")
    if len(a) == 0:
        raise InputError("left_px: no points given")
    rect = rect if rect is not None else rectify_calibrated(rig)
    return ErrorStats.of(rectified_offsets(rig, rect, a, b))


def depth_table(focal_px: float, baseline_m: float, f_rel_std: float, baseline_std_m: float,
                 sigma_d_px: float, ranges_m) -> tuple[DepthUncertainty, ...]:
    rows = []
    b_rel = baseline_std_m / baseline_m if baseline_m > 0 else float("inf")
    for z in ranges_m:
        d = focal_px * baseline_m / z
        s_disp = z * z / (focal_px * baseline_m) * sigma_d_px
        s_cal = z * math.sqrt(f_rel_std**2 + b_rel**2)
        rows.append(DepthUncertainty(range_m=float(z), sigma_m=math.hypot(s_disp, s_cal), sigma_disparity_m=s_disp,
                                     sigma_calibration_m=s_cal, disparity_px=d))
    return tuple(rows)


def check_stereo(
    rig: StereoRig,
    left: Sequence[Detection],
    right: Sequence[Detection],
    board: Board,
    *,
    options: StereoOptions = StereoOptions(),
) -> StereoCalibration:
    """Judge a rig you already have on new board pairs, without re-solving it.

    The board of each pair is posed with both views and the rig held fixed; then the same
    figures and verdict as :func:`calibrate_stereo` follow. A rig that has been knocked
    since its calibration shows a rectified vertical error and an epipolar error here.

    Parameters
    ----------
    rig : StereoRig
    left, right : sequence of Detection
        ``left[i]``, ``right[i]``: the two views of pair i.
    board : Board
    options : StereoOptions
        Thresholds, rectification alpha, depth table; the solver knobs are not used.

    Returns
    -------
    StereoCalibration
        With ``left_calibration``/``right_calibration`` None and no pair dropped.

    Raises
    ------
    InputError
        Unequal numbers of detections, or images of another size than the rig's cameras.
    CalibrationError
        Fewer than 3 pairs with the board in both views.
    """
    if len(left) != len(right):
        raise InputError(f"left and right must hold the two views of each pair: got {len(left)} left and "
                         f"{len(right)} right detections")
    pairs, why = collect_pairs(left, right, board, None, None, None, None)
    if len(pairs.index) < 3:
        raise CalibrationError(few_pairs_message(len(pairs.index), len(left), why))
    for side, cam, dets in (("left", rig.left, left), ("right", rig.right, right)):
        size = pairs_image_size([dets[i] for i in pairs.index], side)
        if cam.image_size != size:
            raise InputError(f"the rig's {side} camera is calibrated for {cam.image_size} images, the {side} images "
                             f"are {size}")
    rel = relative_poses(pairs, rig.left, rig.right)
    keep = [k for k in range(len(pairs.index)) if rel[k] is not None]
    dropped = {k: "its board pose could not be found in one of the views (solvePnP failed)"
               for k in range(len(pairs.index)) if rel[k] is None}
    if len(keep) < 3:
        raise CalibrationError(few_pairs_message(len(keep), len(left), why))
    sub = subset_pairs(pairs, keep)
    poses0 = [pose_from_points(rig.left, o, p) for o, p in zip(sub.objs, sub.left_px)]
    none = np.zeros(n_intrinsics(rig.left.model), dtype=bool)
    posed = bundle_adjust_rig(rig.left.model, sub.objs, sub.left_px, sub.right_px, rig.left, rig.right, rig.right_from_left,
                    poses0, free_left=none, free_right=none, same_focal=False, solve_rig=False)
    calib = evaluate_rig(rig, pairs, keep, posed.left_from_board, dropped, why, left, right, options, None, None,
                         IntrinsicsMode.FIXED, given=True, checking=True)
    return grade_calibration(calib, grade_options(options))


def _offsets(rig: StereoRig, rect: Rectification, left_px: np.ndarray, right_px: np.ndarray, degenerate: bool):
    """Signed rectified offsets across the rows, pixels (see ``rectified_offsets``).

    When the rectification is degenerate (OpenCV's fisheye rectification can choose a
    focal length near 0 for lenses whose image reaches past 90°), the offsets are measured
    on the rays rotated into the rectified frames, at the smaller camera focal length.
    """
    if not degenerate:
        return rectified_offsets(rig, rect, left_px, right_px)
    a = rig.left.unproject(left_px) @ rect.R1.T
    b = rig.right.unproject(right_px) @ rect.R2.T
    k = 0 if rect.vertical else 1
    f = min(rig.left.fx, rig.right.fx)
    za, zb = np.maximum(a[:, 2], 1e-6), np.maximum(b[:, 2], 1e-6)
    return f * (b[:, k] / zb - a[:, k] / za)


def evaluate_rig(rig: StereoRig, pairs: StereoPairs, keep: list[int], left_from_board: list[Pose],
              dropped: dict[int, str], why: dict[int, str], left, right, options: StereoOptions,
              mono_l: MonoCalibration | None, mono_r: MonoCalibration | None, mode: IntrinsicsMode, *,
              given: bool, checking: bool = False) -> StereoCalibration:
    """Quality figures, rectification, depth table and verdict of a solved (or given) rig."""
    rect = rectify_calibrated(rig, alpha=options.alpha)
    f_cam = min(rig.left.fx, rig.right.fx)
    degenerate = not (math.isfinite(rect.focal_px) and rect.focal_px > 0.05 * f_cam)
    rel, covs = relative_poses(pairs, rig.left, rig.right, with_cov=True)
    pose_of = dict(zip(keep, left_from_board))
    slot = {i: k for k, i in enumerate(pairs.index)}
    sq_sum, n_obs = 0.0, 0
    epi_all, vert_all = [], []
    results: list[PairResult] = []
    for i, (a, b) in enumerate(zip(left, right)):
        if i in why:
            results.append(PairResult(left_name=a.name, right_name=b.name, used=False, reason=why[i]))
            continue
        k = slot[i]
        obj, lp, rp = pairs.objs[k], pairs.left_px[k], pairs.right_px[k]
        pose = pose_of.get(k)
        if pose is None:  # a dropped pair: pose its board in the left view alone
            pose = pose_from_points(rig.left, obj, lp)
        rms = None
        if pose is not None:
            rl = pose_residuals(rig.left, obj, lp, pose)
            rr = pose_residuals(rig.right, obj, rp, rig.right_from_left @ pose)
            sq = np.concatenate([np.sum(rl**2, axis=1), np.sum(rr**2, axis=1)])
            rms = math.sqrt(float(np.mean(sq)))
        epi = epipolar_distances(rig, lp, rp)
        vert = np.abs(_offsets(rig, rect, lp, rp, degenerate))
        used = k in pose_of
        if used:
            sq_sum += float(np.sum(sq))
            n_obs += len(sq)
            epi_all.append(epi)
            vert_all.append(vert)
        results.append(PairResult(left_name=a.name, right_name=b.name, used=used, reason=None if used else dropped.get(k),
                                  rms_px=rms, epipolar_error_px=float(np.mean(epi)),
                                  vertical_error_px=float(np.median(vert)), right_from_left=rel[k], n_points=len(obj)))
    rms_px = math.sqrt(sq_sum / max(n_obs, 1))
    epi_stats = ErrorStats.of(np.concatenate(epi_all))
    vert_stats = ErrorStats.of(np.concatenate(vert_all))

    # spread of the per-pair relative poses: absolute, and against their own formal noise
    used_k = [k for k in keep if rel[k] is not None]
    n = len(used_k)
    dev_rot = np.array([Pose(rel[k].R @ rig.right_from_left.R.T, np.zeros(3)).rvec for k in used_k]).reshape(-1, 3)
    dev_t = np.array([rel[k].t - rig.right_from_left.t for k in used_k]).reshape(-1, 3)
    d2 = [pose_mahalanobis(rel[k], rig.right_from_left, covs[k]) ** 2 for k in used_k]
    d2 = [v for v in d2 if math.isfinite(v)]
    spread_ratio = math.sqrt(float(np.median(d2)) / CHI2_6_MEDIAN) if d2 else float("nan")
    if n > 1:
        rot_spread_deg = math.degrees(math.sqrt(float(np.sum(np.var(dev_rot, axis=0, ddof=1)))))
        t_spread_m = math.sqrt(float(np.sum(np.var(dev_t, axis=0, ddof=1))))
        baselines = np.array([np.linalg.norm(rel[k].t) for k in used_k])
        baseline_std = float(np.std(baselines, ddof=1) / math.sqrt(n))
        rotation_std = rot_spread_deg / math.sqrt(n)
    else:
        rot_spread_deg = t_spread_m = 0.0
        baseline_std = rotation_std = float("nan")

    rel_f = [float(m.K_std[0, 0]) / m.camera.fx for m in (mono_l, mono_r) if m is not None]
    f_rel_std = math.sqrt(float(np.mean(np.square(rel_f)))) if rel_f else 0.0

    # parallax: how far apart the views put the corners, and the baseline against its own noise
    used_slots = [k for k in keep if k in pose_of]
    offsets = [float(np.median(np.linalg.norm(pairs.left_px[k] - pairs.right_px[k], axis=1))) for k in used_slots]
    board_z = [float(pose_of[k].t[2]) for k in used_slots]
    t_se = math.sqrt(float(np.sum(np.var(dev_t, axis=0, ddof=1))) / n) if n > 1 else float("nan")
    no_parallax = _parallax_reason(rig, f_cam, offsets, board_z, t_se, spread_ratio, options.thresholds)

    reasons = _judge(rig, rect, degenerate, rms_px, epi_stats, vert_stats, results, rot_spread_deg, t_spread_m,
                     spread_ratio, mono_l, mono_r, mode, options, given=given, checking=checking,
                     no_parallax=no_parallax)
    # a rig without parallax measures no depth: no depth table is published from it
    depth = () if no_parallax is not None else depth_table(
        f_cam if degenerate else rect.focal_px, rig.baseline_m, f_rel_std,
        baseline_std if math.isfinite(baseline_std) else 0.0, options.disparity_sigma_px, options.ranges_m)
    return StereoCalibration(rig=rig, left_calibration=mono_l, right_calibration=mono_r, rms_px=rms_px,
                             epipolar_error_px=epi_stats, vertical_error_px=vert_stats, rectification=rect, pairs=tuple(results),
                             baseline_std_m=baseline_std,
                             rotation_std_deg=rotation_std, depth_uncertainty=depth,
                             disparity_sigma_px=options.disparity_sigma_px, verdict=verdict_of(reasons), reasons=tuple(reasons),
                             intrinsics_mode=mode.value, pose_spread_deg=rot_spread_deg, pose_spread_m=t_spread_m,
                             pose_spread_ratio=spread_ratio)


def _parallax_reason(rig: StereoRig, focal_px: float, offsets_px: Sequence[float], board_z_m: Sequence[float],
                     t_se_m: float, spread_ratio: float, th: StereoThresholds) -> Reason | None:
    """A ``no-parallax`` problem when the two cameras do not see the boards from different places.

    Three measurements, any one of which is enough: the corners of the two views of each
    pair coincide (the right images are the left ones again, ``same_views_px``); the
    baseline is zero within its uncertainty (``baseline_min_sigma`` standard errors of the
    mean of the per-pair translations, when their scatter is corner noise: a rig whose pairs
    scatter by more than ``pose_spread_ratio_poor`` times that is broken, and its scatter
    says nothing about the baseline); the disparity the baseline gives at the boards' own
    median distance is below ``min_parallax_px``. Such a rig passes every other test (its
    corners fit, its epipolar error is 0), yet any depth from it is noise.

    Parameters
    ----------
    offsets_px : sequence of float
        Per used pair, the median distance between a corner in the left and in the right
        image, raw pixels.
    board_z_m : sequence of float
        Per used pair, the board's distance (z of ``left_from_board``), metres.
    t_se_m : float
        Standard error of the mean of the per-pair ``t_right_from_left``, metres (NaN with
        one pair).
    spread_ratio : float
        The per-pair poses' scatter against their formal noise (NaN when unknown).
    """
    b = rig.baseline_m
    offset = float(np.median(offsets_px)) if len(offsets_px) else float("nan")
    z = float(np.median(board_z_m)) if len(board_z_m) else float("nan")
    parallax = focal_px * b / z if z > 0 else float("nan")
    advice = ("the two cameras must look at the board from places some centimetres apart; check that the right "
              "images come from the right camera, then calibrate again")
    if offset < th.same_views_px:
        return Reason("no-parallax", Severity.PROBLEM,
                      f"the left and right images show the board at the same pixels (corners {offset:.3f} px apart, "
                      f"median over {len(offsets_px)} pairs; limit {th.same_views_px:g} px): they are the same views, "
                      f"so there is no parallax (baseline {b:.3g} m) and no depth can be measured; {advice}")
    noise_only = math.isfinite(spread_ratio) and spread_ratio <= th.pose_spread_ratio_poor
    if noise_only and math.isfinite(t_se_m) and b < th.baseline_min_sigma * t_se_m:
        return Reason("no-parallax", Severity.PROBLEM,
                      f"the baseline {b:.3g} m is zero within its uncertainty (± {t_se_m:.2g} m from the scatter of "
                      f"the pairs; below {th.baseline_min_sigma:g} sigma): there is no parallax, so no depth can be "
                      f"measured; {advice}")
    if parallax < th.min_parallax_px:
        return Reason("no-parallax", Severity.PROBLEM,
                      f"the baseline {1000 * b:.2f} mm gives only {parallax:.2g} px of disparity at the boards' own "
                      f"distance ({z:.2f} m; limit {th.min_parallax_px:g} px): there is no parallax to measure depth "
                      f"from; {advice}")
    return None


def _judge(rig: StereoRig, rect: Rectification, degenerate: bool, rms_px: float, epi: ErrorStats, vert: ErrorStats,
           results: list[PairResult], rot_spread_deg: float, t_spread_m: float, spread_ratio: float, mono_l, mono_r,
           mode: IntrinsicsMode, options: StereoOptions, *, given: bool, checking: bool,
           no_parallax: Reason | None = None) -> list[Reason]:
    """The plain-language findings of the rig's own figures (the grading adds its cameras', and the verdict)."""
    th = options.thresholds
    R: list[Reason] = [] if no_parallax is None else [no_parallax]
    monos = [m for m in (mono_l, mono_r) if m is not None]
    mono_fine = len(monos) == 2 and all(m.rms_px <= m_th.rms_good_px for m, m_th in
                                         ((m, options.mono_options.thresholds) for m in monos))
    # 1. fit
    if rms_px > th.rms_good_px:
        sev = Severity.PROBLEM if rms_px > th.rms_usable_px else Severity.WARNING
        limit = th.rms_usable_px if sev is Severity.PROBLEM else th.rms_good_px
        if mono_fine or (len(monos) == 2 and rms_px > th.mono_rms_factor * max(m.rms_px for m in monos)):
            hint = (f"each camera alone fits {'well' if mono_fine else 'far better'} (RMS {mono_l.rms_px:.2f} and "
                    f"{mono_r.rms_px:.2f} px), so the two cameras are probably not synchronised, or the board moved "
                    "between them; hold the board still for each pair, or trigger both cameras together")
        else:
            hint = "the corners of the two views do not agree with one rigid rig"
        R.append(Reason("stereo-rms", sev, f"stereo reprojection RMS {rms_px:.2f} px is above {limit:g} px: {hint}"))
    # 2. epipolar error
    if epi.mean > th.epipolar_good_px:
        sev = Severity.PROBLEM if epi.mean > th.epipolar_usable_px else Severity.WARNING
        limit = th.epipolar_usable_px if sev is Severity.PROBLEM else th.epipolar_good_px
        R.append(Reason("epipolar-error", sev,
                        f"corners lie on average {epi.mean:.2f} px from their partners' epipolar lines (95 % within "
                        f"{epi.p95:.2f} px), above {limit:g} px: the rig's R and t do not match the images"))
    # 3. rectified vertical error
    p95_lim = th.vertical_p95_factor
    if vert.median > th.vertical_usable_px or vert.p95 > p95_lim * th.vertical_usable_px:
        sev = Severity.PROBLEM
    elif vert.median > th.vertical_good_px or vert.p95 > p95_lim * th.vertical_good_px:
        sev = Severity.WARNING
    else:
        sev = None  # type: ignore[assignment]
    if sev is not None:
        lim = th.vertical_usable_px if sev is Severity.PROBLEM else th.vertical_good_px
        R.append(Reason("vertical-error", sev,
                        f"after rectification matching points are {vert.median:.2f} px apart across the rows (median; "
                        f"95 % within {vert.p95:.2f} px; limit {lim:g} px median, {p95_lim * lim:g} px at the 95th "
                        "percentile): stereo matching searches along one row, so depth from this rig will be wrong or "
                        "missing"
                        + ("; the rig has probably moved since it was calibrated: recalibrate" if checking else
                           "; recalibrate with more, sharper pairs")))
    # 4. baseline
    b = rig.baseline_m
    if options.expect_baseline_m is not None:
        exp = options.expect_baseline_m
        if abs(b - exp) > options.baseline_tolerance * exp:
            R.append(Reason("baseline-mismatch", Severity.PROBLEM,
                            f"the baseline comes out {1000 * b:.1f} mm, the expected one is {1000 * exp:.1f} mm "
                            f"({100 * (b - exp) / exp:+.1f} %, tolerance {100 * options.baseline_tolerance:g} %): check "
                            "the board's square size and the expected baseline"))
    # 5. swapped
    t = rig.right_from_left.t
    if no_parallax is None and abs(t[0]) >= abs(t[1]) and t[0] > 0:  # noise has no side
        R.append(Reason("swapped", Severity.PROBLEM,
                        f"left and right look swapped: the camera given as left sits {1000 * t[0]:.0f} mm to the right "
                        "of the one given as right (t_right_from_left x is positive); swap the left and right images "
                        "(or the cameras) and calibrate again"))
    # 6. rigidity of the rig: the per-pair relative poses against their own formal noise
    if math.isfinite(spread_ratio) and spread_ratio > th.pose_spread_ratio:
        sev = Severity.PROBLEM if spread_ratio > th.pose_spread_ratio_poor else Severity.WARNING
        R.append(Reason("pose-spread", sev,
                        f"the relative poses of the single pairs scatter by {rot_spread_deg:.2f}° and "
                        f"{1000 * t_spread_m:.1f} mm ({100 * t_spread_m / max(b, 1e-12):.1f} % of the baseline), "
                        f"{spread_ratio:.1f} times what their corner noise explains (limit {th.pose_spread_ratio:g}): "
                        "the rig is not rigid, or the cameras are not synchronised and the board moved between "
                        "their exposures"))
    if degenerate:
        R.append(Reason("rectification-degenerate", Severity.PROBLEM,
                        f"the rectification chose a focal length of {rect.focal_px:.3g} px (the cameras have "
                        f"{min(rig.left.fx, rig.right.fx):.0f} px), so the rectified images would be empty; this happens "
                        "with OpenCV's fisheye rectification when the images reach past 90° from the axis. The rig "
                        "itself may be fine: the vertical error is measured on rectified rays at the cameras' focal "
                        "length instead; do not use this rectification for depth"))
    # 7. intrinsics moved by the joint solve
    if mode is not IntrinsicsMode.FIXED:
        for side, mono, cam in (("left", mono_l, rig.left), ("right", mono_r, rig.right)):
            if mono is None:
                continue
            moved = []
            for name, new, old, std in (("fx", cam.fx, mono.camera.fx, mono.K_std[0, 0]),
                                        ("cx", cam.cx, mono.camera.cx, mono.K_std[0, 2]),
                                        ("cy", cam.cy, mono.camera.cy, mono.K_std[1, 2])):
                if std > 0 and abs(new - old) > th.intrinsics_moved_sigma * std:
                    moved.append(f"{name} {old:.1f} -> {new:.1f} px ({abs(new - old) / std:.1f} sigma)")
            if moved:
                R.append(Reason("intrinsics-moved", Severity.WARNING,
                                f"the stereo solve moved the {side} camera's intrinsics beyond their mono uncertainty: "
                                + ", ".join(moved) + "; the two views disagree about this camera (unsynchronised "
                                "pairs, or too few views); try intrinsics 'fixed' and compare"))
    # 8. pairs
    used = [p for p in results if p.used]
    if len(used) < th.recommended_pairs:
        R.append(Reason("few-pairs", Severity.WARNING,
                        f"only {len(used)} pairs were used; 10-20 pairs with the board at varied angles, distances and "
                        "positions seen by both cameras are needed before the rig can be trusted"))
    skipped = [p for p in results if not p.used]
    if skipped:
        R.append(Reason("pairs-skipped", Severity.INFO,
                        f"{len(skipped)} of {len(results)} pairs were not used: "
                        + "; ".join(f"{os.path.basename(p.left_name)}: {p.reason}" for p in skipped[:3])
                        + (" …" if len(skipped) > 3 else "")))
    if given:
        R.append(Reason("intrinsics-given", Severity.INFO,
                        "the cameras were given and kept fixed" + ("" if checking else "; only the rig pose was solved")))
    # 9. each camera graded alone by the camera rule, and the "ok" line: calibration.grading (grade_rig)
    return R
