"""How far to trust a camera array: the figures of each pair of cameras that shared views (epipolar
error, the scatter of their per-view poses), and the verdict with its reasons in plain words.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np

from epipolar.calibration.array_types import ArrayCamera, ArrayOptions, ArrayPair, ArrayThresholds, pose_name
from epipolar.calibration.mono_verdict import rms_reasons
from epipolar.calibration.stereo_poses import (
    CHI2_6_MEDIAN,
    pose_covariance,
    pose_deviation,
    pose_from_points,
    pose_mahalanobis,
    relative_pose_covariance,
)
from epipolar.calibration.stereo_types import ErrorStats
from epipolar.core.quality import Reason, Severity
from epipolar.stereo.epipolar import epipolar_distances
from epipolar.stereo.rig import StereoRig
from epipolar.targets.board import Board

if TYPE_CHECKING:
    from epipolar.calibration.bundle import BundleResult

__all__ = ["judge_array", "pair_figures", "view_fit_ratio"]

def pair_figures(names: Sequence[str], cameras: Sequence[ArrayCamera], obs: Sequence, res: BundleResult,
                 board: Board, covariance: Callable[[str, str], np.ndarray]) -> list[ArrayPair]:
    """The figures of every pair of cameras that used a frame together.

    ``obs`` are the joint solve's views (``camera``, ``frame``, ``ids``, ``pixels``, ``keep``)
    and ``res`` its :class:`~epipolar.calibration.bundle.BundleResult` (residuals in the
    same order); ``covariance(a, b)`` gives the 6x6 covariance of ``b_from_a``.
    """
    by: dict[str, dict[int, tuple]] = {n: {} for n in names}
    for o, r in zip(obs, res.residuals_px):
        by[o.camera][o.frame] = (o, r)
    cam = {c.name: c for c in cameras}
    out = []
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            frames = sorted(set(by[a]) & set(by[b]))
            if not frames:
                continue
            b_from_a = cam[b].cam_from_ref @ cam[a].cam_from_ref.inverse()
            cov = covariance(a, b)
            rig = StereoRig(cam[a].camera, cam[b].camera, b_from_a)
            sq, n_sq, epi = 0.0, 0, []
            devs, dists, offsets, depths = [], [], [], []
            for j in frames:
                (oa, ra), (ob, rb) = by[a][j], by[b][j]
                sq += float(np.sum(ra**2) + np.sum(rb**2))
                n_sq += len(ra) + len(rb)
                ia, ib = oa.ids[oa.keep], ob.ids[ob.keep]
                common, ja, jb = np.intersect1d(ia, ib, return_indices=True)
                if len(common) == 0:
                    continue
                pa, pb = oa.pixels[oa.keep][ja], ob.pixels[ob.keep][jb]
                epi.append(epipolar_distances(rig, pa, pb))
                offsets.append(float(np.median(np.linalg.norm(pa - pb, axis=1))))
                if len(common) < 6:
                    continue
                obj = board.points_board[common]
                la, lb = pose_from_points(rig.left, obj, pa), pose_from_points(rig.right, obj, pb)
                if la is None or lb is None:
                    continue
                rel = lb @ la.inverse()
                depths.append(float(la.t[2]))
                devs.append(pose_deviation(rel, b_from_a))
                c6 = relative_pose_covariance(la, lb, pose_covariance(rig.left, obj, pa, la),
                                              pose_covariance(rig.right, obj, pb, lb))
                dists.append(pose_mahalanobis(rel, b_from_a, c6))
            baseline = float(np.linalg.norm(b_from_a.t))
            u = b_from_a.t / max(baseline, 1e-12)
            spread_deg = spread_m = ratio = math.nan
            if len(devs) >= 2:
                d = np.array(devs)
                spread_deg = math.sqrt(float(np.mean(d[:, 0] ** 2)))
                spread_m = math.sqrt(float(np.mean(d[:, 1] ** 2)))
                finite = np.array([x for x in dists if math.isfinite(x)])
                if len(finite) >= 2:
                    ratio = math.sqrt(float(np.median(finite**2)) / CHI2_6_MEDIAN)
            out.append(ArrayPair(
                a=a, b=b, n_shared_views=len(frames), b_from_a=b_from_a, baseline_m=baseline,
                baseline_std_m=math.sqrt(max(float(u @ cov[3:, 3:] @ u), 0.0)),
                rotation_std_deg=math.degrees(math.sqrt(max(float(np.trace(cov[:3, :3])), 0.0))),
                rms_px=math.sqrt(sq / n_sq) if n_sq else math.nan,
                epipolar_error_px=ErrorStats.of(np.concatenate(epi) if epi else []),
                pose_spread_deg=spread_deg, pose_spread_m=spread_m, pose_spread_ratio=ratio,
                corner_offset_px=float(np.median(offsets)) if offsets else math.nan, pose_covariance=cov,
                parallax_px=cam[a].camera.fx * baseline / float(np.median(depths)) if depths and np.median(depths) > 0
                else math.nan))
    return out


def view_fit_ratio(cameras: Sequence[ArrayCamera], obs: Sequence, res: BundleResult, board: Board) -> float:
    """Median over views of (RMS under the frame's shared board pose) / (RMS under the view's own PnP pose).

    Both with the joint intrinsics; views of frames no other camera used are left out (their
    pose is their own anyway). NaN when no view qualifies.
    """
    cam = {c.name: c.camera for c in cameras}
    per_frame: dict[int, int] = {}
    for o in obs:
        per_frame[o.frame] = per_frame.get(o.frame, 0) + 1
    ratios = []
    for o, r in zip(obs, res.residuals_px):
        if per_frame[o.frame] < 2:
            continue
        obj, px = board.points_board[o.ids[o.keep]], np.ascontiguousarray(o.pixels[o.keep])
        own = pose_from_points(cam[o.camera], obj, px)
        if own is None:
            continue
        rms_own = math.sqrt(float(np.mean(np.sum((cam[o.camera].project_from(obj, own) - px) ** 2, axis=1))))
        rms_joint = math.sqrt(float(np.mean(np.sum(r**2, axis=1))))
        if rms_own > 0:
            ratios.append(rms_joint / rms_own)
    return float(np.median(ratios)) if ratios else math.nan


def _mm(m: float) -> str:
    return f"{1000 * m:.2f} mm"


def judge_array(cameras: Sequence[ArrayCamera], pairs: Sequence[ArrayPair], reference: str, rms_px: float,
                dropped: Mapping, options: ArrayOptions, *, fit_ratio: float = math.nan) -> list[Reason]:
    """The plain-language findings of an array's own figures and its pairs' (the grading adds each camera
    graded alone, and makes the verdict).

    ``fit_ratio`` is :func:`view_fit_ratio`'s figure.
    """
    th = options.thresholds
    R: list[Reason] = []
    if math.isfinite(fit_ratio) and fit_ratio > th.view_fit_ratio:
        sev = Severity.PROBLEM if fit_ratio > th.view_fit_ratio_poor else Severity.WARNING
        R.append(Reason("views-disagree", sev,
                        f"the cameras did not see the same board pose: a view fits {fit_ratio:.2f}x worse under its "
                        "frame's shared board pose than under a pose of its own (median over the views; about 1.0 "
                        "when they agree); the board moved between the cameras' exposures (unsynchronised or "
                        "rolling shutters, a hand-held board) or the cameras moved; this, not the cameras, limits "
                        "the joint fit"))
    R += rms_reasons(rms_px, th.rms_good_px, th.rms_usable_px, "the joint solve's RMS",
                     "corners are not where the array puts them (a camera that moved, unsynchronised cameras, a bent "
                     "board)")
    for c in cameras:
        if c.rms_px > th.rms_usable_px:
            R.append(Reason("camera-fits-badly", Severity.PROBLEM,
                            f"camera {c.name} fits badly: RMS {c.rms_px:.2f} px in the joint solve (alone "
                            f"{c.mono_rms_px:.2f} px), above {th.rms_usable_px:g} px; look at its views in the report "
                            "(blur, a wrong lens model, a board bent in its views)"))
        elif c.rms_px > th.camera_rms_ratio * c.mono_rms_px and c.rms_px > 0.3:
            R.append(Reason("camera-fits-worse", Severity.WARNING,
                            f"camera {c.name} fits the array worse than it fits alone: RMS {c.rms_px:.2f} px jointly, "
                            f"{c.mono_rms_px:.2f} px alone ({c.rms_px / c.mono_rms_px:.2f}x); its views disagree with "
                            "the other cameras' (unsynchronised shutters, or the camera moved during the capture)"))
        elif c.rms_px > th.rms_good_px:
            R.append(Reason("camera-rms-fair", Severity.WARNING,
                            f"camera {c.name}: RMS {c.rms_px:.2f} px in the joint solve (alone {c.mono_rms_px:.2f} px), "
                            f"above {th.rms_good_px:g} px"))
        if c.name != reference and c.n_shared_views < th.recommended_shared_views:
            R.append(Reason("few-shared-views", Severity.WARNING,
                            f"camera {c.name} shares only {c.n_shared_views} view(s) with other cameras (recommended "
                            f"{th.recommended_shared_views}); its pose rests on them: "
                            f"{pose_name(c.name, reference)} ± {_mm(c.translation_std_m)}, ± {c.rotation_std_deg:.3f}°"
                            f"{_with_reference(c.name, reference, pairs)}; add views where it and a neighbour see the "
                            "board at once"))
        # each camera graded alone by the camera rule: calibration.grading (grade_array)
    for p in pairs:
        R += _parallax_floor(p, th)
        e = p.epipolar_error_px.mean
        if math.isfinite(e) and e > th.epipolar_usable_px:
            R.append(Reason("epipolar-high", Severity.PROBLEM,
                            f"cameras {p.a} and {p.b}: mean epipolar error {e:.2f} px over their shared views, above "
                            f"{th.epipolar_usable_px:g} px: the pose between them does not fit what they saw"))
        elif math.isfinite(e) and e > th.epipolar_good_px:
            R.append(Reason("epipolar-fair", Severity.WARNING,
                            f"cameras {p.a} and {p.b}: mean epipolar error {e:.2f} px, above {th.epipolar_good_px:g} px"))
        ratio = p.pose_spread_ratio
        if math.isfinite(ratio) and ratio > th.pose_spread_ratio:
            sev = Severity.PROBLEM if ratio > th.pose_spread_ratio_poor else Severity.WARNING
            R.append(Reason("pair-pose-disagrees", sev,
                            f"cameras {p.a} and {p.b}: the pose between them disagrees across their {p.n_shared_views} "
                            f"shared views ({p.pose_spread_deg:.3f}°, {_mm(p.pose_spread_m)} RMS, {ratio:.1f}x their "
                            "corner noise): the board moved between the two exposures (cameras not synchronised) or "
                            "a camera moved during the capture"))
    if dropped:
        R.append(Reason("views-dropped", Severity.INFO,
                        f"{len(dropped)} view(s) dropped by the joint solve as outliers (listed per camera)"))
    posed = [c for c in cameras if c.name != reference]
    if posed:
        weakest = max(posed, key=lambda c: c.translation_std_m)
        worst = max(cameras, key=lambda c: c.rms_px)
        R.append(Reason("limits", Severity.INFO,
                        f"what limits the array: the least certain pose is {pose_name(weakest.name, reference)} "
                        f"(± {_mm(weakest.translation_std_m)}, ± {weakest.rotation_std_deg:.3f}°"
                        f"{_with_reference(weakest.name, reference, pairs)}, {weakest.n_shared_views} with any other "
                        f"camera); the worst fit is camera {worst.name} (RMS {worst.rms_px:.2f} px jointly, "
                        f"{worst.mono_rms_px:.2f} px alone)"))
    return R


def _parallax_floor(p: ArrayPair, th: ArrayThresholds) -> list[Reason]:
    """The information floor of a pair: the same views twice (a problem), or no parallax between them (a warning:
    their relative rotation is determined, as a panoramic array needs, but no depth can come from this pair)."""
    if math.isfinite(p.corner_offset_px) and p.corner_offset_px < th.same_views_px:
        return [Reason("same-views", Severity.PROBLEM,
                       f"cameras {p.a} and {p.b} show the board at the same pixels (shared corners "
                       f"{p.corner_offset_px:.3f} px apart, median over {p.n_shared_views} views; limit "
                       f"{th.same_views_px:g} px): they are one camera's images given twice, which carry no "
                       "information about a second camera; give each camera its own images")]
    zero = math.isfinite(p.baseline_std_m) and p.baseline_m < th.baseline_min_sigma * p.baseline_std_m
    if zero or (math.isfinite(p.parallax_px) and p.parallax_px < th.min_parallax_px):
        return [Reason("no-parallax", Severity.WARNING,
                       f"cameras {p.a} and {p.b} see the board from one place: baseline {1000 * p.baseline_m:.2f} "
                       f"± {1000 * p.baseline_std_m:.2f} mm, {p.parallax_px:.2g} px of disparity at the boards' "
                       f"distance (limit {th.min_parallax_px:g} px): their relative rotation is determined, but "
                       "no depth can be measured with this pair")]
    return []


def _with_reference(name: str, reference: str, pairs: Sequence[ArrayPair]) -> str:
    """How many views a camera shares with the reference, in words (its pose's own direct evidence)."""
    shared = next((p.n_shared_views for p in pairs if {p.a, p.b} == {name, reference}), 0)
    return (f"; from {shared} view(s) shared with {reference}" if shared else
            f"; it shares no view with {reference}: its pose comes through the other cameras")
