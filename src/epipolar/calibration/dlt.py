"""Calibration from a 3-D object or surveyed points: the normalised Direct Linear Transformation gives
each view's projection matrix, decomposed into K, R, t; then one Levenberg–Marquardt solve over the
intrinsics, the distortion and every view's pose refines it. Also the pose of a known object (PnP)
with its uncertainty.

References
----------
Hartley & Zisserman, *Multiple View Geometry*, 2nd ed., §4.4 (normalised DLT) and §7.1–7.2
(camera resectioning, decomposition of P into K[R | t]).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence

import cv2
import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike

from epipolar.calibration.array import free_intrinsics
from epipolar.calibration.bundle import BundleResult, Observation, bundle_adjust
from epipolar.calibration.dlt_types import ObjectPose
from epipolar.calibration.mono_verdict import corner_coverage, rms_reasons
from epipolar.calibration.stereo_poses import pose_from_points
from epipolar.calibration.types import CalibrationOptions, MonoCalibration, ViewResult
from epipolar.core.camera import CameraModel, ImageSize, LensModel
from epipolar.core.errors import CalibrationError, InputError
from epipolar.core.geometry import Pose, as_points, tilt_angle
from epipolar.core.quality import Reason, Severity, verdict_of
from epipolar.detection.types import Detection
from epipolar.targets.points3d import MIN_POINTS3D, PointTarget

__all__ = [
    "calibrate_object", "COPLANAR_RATIO", "decompose_projection", "dlt_projection", "flatness", "pose_from_points3d",
]

#: Points whose thickness (smallest spread across their best plane) is below this fraction of
#: their largest spread are one plane to DLT.
COPLANAR_RATIO = 0.01

#: Below this, the points are called nearly flat: the focal length rests on little depth.
FLAT_RATIO = 0.05


def flatness(points_m: ArrayLike) -> tuple[float, float]:
    """``(thickness, spread)`` of (N, 3) points, metres: the RMS distance from their best plane and along
    their main axis."""
    p = as_points(points_m, dim=3, name="points_m")
    s = np.linalg.svd(p - p.mean(axis=0), compute_uv=False) / math.sqrt(max(len(p), 1))
    s = np.concatenate([s, np.zeros(3 - len(s))])
    return float(s[2]), float(s[0])


def _coplanar_message(thickness: float, spread: float, n: int, where: str) -> str:
    return (f"{where}: the {n} points lie in one plane ({1000 * thickness:.3g} mm off it across a "
            f"{1000 * spread:.3g} mm spread): the Direct Linear Transformation needs points off a plane, a 3-D "
            "object. For a flat target use the planar method (Zhang's), with a board: "
            "`epipolar calibrate --board chessboard:COLSxROWS:SQUARE ...`")


def _normaliser(points: np.ndarray) -> np.ndarray:
    """Similarity moving the points' centroid to 0 and their mean distance from it to sqrt(dim)."""
    dim = points.shape[1]
    c = points.mean(axis=0)
    d = float(np.mean(np.linalg.norm(points - c, axis=1)))
    s = math.sqrt(dim) / d if d > 0 else 1.0
    T = np.eye(dim + 1)
    T[:dim, :dim] *= s
    T[:dim, dim] = -s * c
    return T


def dlt_projection(points_m: ArrayLike, pixels: ArrayLike) -> np.ndarray:
    """The 3x4 projection matrix ``P`` with ``pixels ~ P [X; 1]``, by the normalised DLT.

    Parameters
    ----------
    points_m : (N, 3) array_like
        Object points, metres; at least 6, not all in one plane.
    pixels : (N, 2) array_like
        Their undistorted (or raw, when distortion is small) image positions, pixels.

    Returns
    -------
    (3, 3+1) ndarray
        ``P`` scaled to unit Frobenius norm, with ``det(P[:, :3]) > 0``.

    Raises
    ------
    InputError
        Fewer than 6 points, shapes that differ, or points in one plane (the message
        points to the planar method).

    Examples
    --------
    >>> P = dlt_projection(object_points, image_points)  # doctest: +SKIP
    >>> K, cam_from_object = decompose_projection(P)      # doctest: +SKIP
    """
    X = as_points(points_m, dim=3, name="points_m")
    x = as_points(pixels, dim=2, name="pixels")
    if len(X) != len(x):
        raise InputError(f"points_m and pixels must hold the same points, got {len(X)} and {len(x)}")
    if len(X) < MIN_POINTS3D:
        raise InputError(f"the DLT needs at least {MIN_POINTS3D} points (11 unknowns), got {len(X)}")
    thickness, spread = flatness(X)
    if spread <= 0 or thickness < COPLANAR_RATIO * spread:
        raise InputError(_coplanar_message(thickness, spread, len(X), "points_m"))
    T3, T2 = _normaliser(X), _normaliser(x)
    Xn = (np.column_stack([X, np.ones(len(X))]) @ T3.T)
    xn = (np.column_stack([x, np.ones(len(x))]) @ T2.T)
    A = np.zeros((2 * len(X), 12))
    A[0::2, 0:4] = Xn
    A[0::2, 8:12] = -xn[:, 0:1] * Xn
    A[1::2, 4:8] = Xn
    A[1::2, 8:12] = -xn[:, 1:2] * Xn
    P = np.linalg.inv(T2) @ np.linalg.svd(A)[2][-1].reshape(3, 4) @ T3
    if np.linalg.det(P[:, :3]) < 0:
        P = -P
    return P / np.linalg.norm(P)


def decompose_projection(P: ArrayLike) -> tuple[np.ndarray, Pose]:
    """``K`` and ``cam_from_object`` of a projection matrix ``P ~ K [R | t]`` (RQ decomposition).

    Returns
    -------
    K : (3, 3) ndarray
        Upper triangular, positive diagonal, ``K[2, 2] = 1`` (the skew is kept as found).
    cam_from_object : Pose

    Raises
    ------
    InputError
        If ``P`` is not 3x4 or its left 3x3 block is singular.
    """
    P = np.asarray(P, dtype=np.float64)
    if P.shape != (3, 4) or not np.all(np.isfinite(P)):
        raise InputError(f"P: expected a finite 3x4 matrix, got shape {P.shape}")
    M = P[:, :3]
    if abs(np.linalg.det(M)) < 1e-300:
        raise InputError("P: its left 3x3 block is singular; it is not a camera's projection")
    if np.linalg.det(M) < 0:
        P, M = -P, -M
    K, R = scipy.linalg.rq(M)
    D = np.diag(np.sign(np.diag(K)))
    K, R = K @ D, D @ R
    scale = K[2, 2]
    t = np.linalg.solve(K, P[:, 3])
    K = K / scale
    return K, Pose(R, t)


def pose_from_points3d(camera: CameraModel, target: PointTarget, detection: Detection, *,
                       corner_sigma_px: float = 0.2) -> ObjectPose:
    """The object's pose in the camera from its detected points (PnP, refined on the pixel error).

    Parameters
    ----------
    camera : CameraModel
    target : PointTarget
    detection : Detection
        Its ``ids`` are rows of ``target.points_m``.
    corner_sigma_px : float
        Prior noise of a detected point per axis, pixels; raised to what the residuals show.

    Returns
    -------
    ObjectPose

    Raises
    ------
    InputError
        Fewer than 4 points, or a bad argument.
    CalibrationError
        If no pose fits the points.
    """
    if not (isinstance(corner_sigma_px, (int, float)) and math.isfinite(corner_sigma_px) and corner_sigma_px > 0):
        raise InputError(f"corner_sigma_px: expected a positive number of pixels, got {corner_sigma_px!r}")
    ids = np.asarray(detection.ids, dtype=np.int64)
    if len(ids) < 4:
        raise InputError(f"{detection.name}: {len(ids)} point(s) of the target seen; a pose needs at least 4")
    obj = np.ascontiguousarray(target.points_m[ids])
    px = np.ascontiguousarray(detection.corners_px, dtype=np.float64)
    candidates = [pose_from_points(camera, obj, px)]
    thickness, spread = flatness(obj)
    if thickness < COPLANAR_RATIO * spread:  # a plane: IPPE on undistorted points is exact there
        try:
            ok, rvec, tvec = cv2.solvePnP(obj, camera.normalize(px), np.eye(3), None, flags=cv2.SOLVEPNP_IPPE)
            candidates.append(Pose.from_rvec_tvec(rvec, tvec) if ok else None)
        except cv2.error:
            pass
    found = [p for p in candidates if p is not None and np.all(np.isfinite(p.t))]
    start = min(found, key=lambda p: _rms(camera, obj, px, p)) if found else None
    if start is None:
        raise CalibrationError(f"{detection.name}: no pose of the object fits its {len(ids)} points")
    res = bundle_adjust([camera], [Observation(0, 0, obj, px)], [Pose.identity()], [start],
                        free_intrinsics=[np.zeros(4 + camera.model.n_dist, bool)], pose_free=[False],
                        max_iterations=20)
    pose = res.ref_from_frame[0] or start
    rms = res.rms_px
    sigma = max(float(corner_sigma_px), res.sigma_px)
    cov = res.frame_covariance(0) * (sigma / res.sigma_px) ** 2 if res.sigma_px > 0 else np.full((6, 6), np.nan)
    return ObjectPose(cam_from_object=pose, covariance=cov, reprojection_px=rms, n_points=len(ids), sigma_px=sigma)


def _rms(camera: CameraModel, obj: np.ndarray, px: np.ndarray, pose: Pose) -> float:
    return float(np.sqrt(np.mean(np.sum((camera.project_from(obj, pose) - px) ** 2, axis=1))))


def _free_mask(model: LensModel, options: CalibrationOptions, n_res: int, n_views: int) -> tuple[np.ndarray, str | None]:
    """What the refinement may estimate with this many pixel coordinates; and a note when it had to hold back."""
    free = free_intrinsics(model, options)
    n_poses = 6 * n_views
    if n_res >= 3 * (int(free.sum()) + n_poses):
        return free, None
    if model is LensModel.FISHEYE:
        keep = np.zeros_like(free)
        keep[:4] = free[:4]
        keep[4] = True
        names = "k1"
    else:
        keep = np.zeros_like(free)
        keep[:4] = free[:4]
        keep[4:6] = True
        names = "k1 and k2"
    if n_res >= 3 * (int(keep.sum()) + n_poses):
        return keep, f"only {n_res // 2} points: the distortion was limited to {names}; add views for the full model"
    keep[4:] = False
    return keep, f"only {n_res // 2} points: no distortion was estimated; add points or views"


def _corner_regions_empty(pts: np.ndarray, size: ImageSize, c: float) -> list[str]:
    w, h = size.cv
    out = []
    for name, (rx, ry) in {"top-left": (0, 0), "top-right": (1, 0), "bottom-left": (0, 1),
                           "bottom-right": (1, 1)}.items():
        inx = pts[:, 0] < c * w if rx == 0 else pts[:, 0] > (1 - c) * w
        iny = pts[:, 1] < c * h if ry == 0 else pts[:, 1] > (1 - c) * h
        if not np.any(inx & iny):
            out.append(name)
    return out


def calibrate_object(
    detections: Sequence[Detection],
    target: PointTarget,
    *,
    options: CalibrationOptions = CalibrationOptions(),
    progress: Callable[[str], None] | None = None,
) -> MonoCalibration:
    """Calibrate one camera from views of a 3-D object (or surveyed points): DLT, then LM with distortion.

    Each view whose points are not all in one plane gives a projection matrix by the
    normalised DLT, decomposed into K, R, t; the median of the views' focal lengths and
    principal points starts one joint Levenberg–Marquardt solve of the intrinsics, the
    distortion (as much of the model as the points can carry) and every view's pose.
    Corners far from the fit are dropped and the solve repeats once. One view of a 3-D
    object is enough; more views refine it.

    Parameters
    ----------
    detections : sequence of Detection
        One per image; ``ids`` are rows of ``target.points_m``.
    target : PointTarget
    options : CalibrationOptions
        The lens model, constraints and verdict thresholds (the outlier and fold settings
        of board calibration do not apply).
    progress : callable, optional

    Returns
    -------
    MonoCalibration
        ``board`` is the target; ``std_method`` is ``formal``; ``holdout_rms_px`` is None.

    Raises
    ------
    InputError
        The target's points lie in one plane (the message points to the planar method), no
        view sees at least 6 points off a plane, or views of different image sizes.
    CalibrationError
        No view with at least 6 points, or the solver fails.
    """
    say = progress or (lambda msg: None)
    if not isinstance(target, PointTarget):
        raise InputError(f"target: expected a PointTarget, got {type(target).__name__}")
    thickness, spread = flatness(target.points_m)
    if thickness < COPLANAR_RATIO * spread:
        raise InputError(_coplanar_message(thickness, spread, target.n_points, target.source or "the target"))
    usable = [j for j, d in enumerate(detections) if d.found and len(d.ids) >= MIN_POINTS3D]
    if not usable:
        reasons = [d.reason for d in detections if d.reason]
        raise CalibrationError(f"need a view with at least {MIN_POINTS3D} of the target's points, got none of "
                               f"{len(detections)} images" + (f"; first reason: {reasons[0]}" if reasons else ""))
    sizes = {detections[j].image_size for j in usable}
    if len(sizes) != 1:
        raise InputError(f"detections come from images of different sizes: {', '.join(sorted(map(str, sizes)))}")
    size = sizes.pop()
    if size is None:
        raise InputError("detections: a view with points has no image size; detections must say their image's size")
    model = LensModel(options.model)
    objs = {j: np.ascontiguousarray(target.points_m[np.asarray(detections[j].ids, dtype=np.int64)]) for j in usable}
    pixels = {j: np.ascontiguousarray(detections[j].corners_px, dtype=np.float64) for j in usable}
    say("direct linear transformation")
    starts = []
    for j in usable:
        t, s = flatness(objs[j])
        if t >= COPLANAR_RATIO * s:
            K, _ = decompose_projection(dlt_projection(objs[j], pixels[j]))
            starts.append(K)
    if not starts:
        raise InputError(f"{target.source or 'the target'}: in no view are 6 or more of its points seen off one "
                         "plane (each view shows one face only); the DLT needs views of the object's depth, e.g. "
                         "three faces of a cube at once")
    Ks = np.array(starts)
    fx, fy = float(np.median(Ks[:, 0, 0])), float(np.median(Ks[:, 1, 1]))
    if options.fix_aspect_ratio:
        fx = fy = math.sqrt(fx * fy)
    cx, cy = float(np.median(Ks[:, 0, 2])), float(np.median(Ks[:, 1, 2]))
    if options.fix_principal_point:
        cx, cy = (size.width - 1) / 2, (size.height - 1) / 2
    camera0 = CameraModel(size, model, np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]]), np.zeros(model.n_dist))
    poses = {}
    for j in usable:
        p = pose_from_points(camera0, objs[j], pixels[j])
        if p is not None:
            poses[j] = p
    if not poses:
        raise CalibrationError("no view could be posed with the intrinsics the DLT found; check the point ids")
    views = sorted(poses)
    keep = {j: np.ones(len(objs[j]), bool) for j in views}
    n_res = 2 * sum(len(objs[j]) for j in views)
    free, note = _free_mask(model, options, n_res, len(views))
    res = None
    limit = math.inf
    for _round in range(2):
        say(f"refining on {len(views)} view(s)")
        frame_of = {j: k for k, j in enumerate(views)}
        obs = [Observation(0, frame_of[j], objs[j][keep[j]], pixels[j][keep[j]]) for j in views]
        res = bundle_adjust([camera0], obs, [Pose.identity()], [poses[j] for j in views], free_intrinsics=[free],
                            fixed_aspect=[options.fix_aspect_ratio], pose_free=[False])
        camera0 = res.cameras[0]
        poses = {j: p for j in views if (p := res.ref_from_frame[frame_of[j]]) is not None}
        sq = np.concatenate([np.sum(r**2, axis=1) for r in res.residuals_px])
        limit = max(options.corner_outlier_sigma * math.sqrt(float(np.median(sq)) / math.log(4.0)), 0.3)
        changed = False
        for j in views:
            d = np.linalg.norm(pixels[j] - camera0.project_from(objs[j], poses[j]), axis=1)
            new = d <= limit
            if new.sum() >= MIN_POINTS3D and not np.array_equal(new, keep[j]):
                keep[j], changed = new, True
        if not changed:
            break
    assert res is not None
    return _result(detections, target, camera0, res, views, poses, keep, objs, pixels, free, note, options, limit)


def _result(detections: Sequence[Detection], target: PointTarget, camera: CameraModel, res: BundleResult,
            views: list[int], poses: Mapping[int, Pose], keep: Mapping[int, np.ndarray], objs: Mapping[int, np.ndarray],
            pixels: Mapping[int, np.ndarray], free: np.ndarray, note: str | None, options: CalibrationOptions,
            limit: float) -> MonoCalibration:
    std = res.intrinsics_std(0)
    K_std = np.zeros((3, 3))
    K_std[0, 0], K_std[1, 1], K_std[0, 2], K_std[1, 2] = std[:4]
    if options.fix_aspect_ratio:
        K_std[0, 0] = std[1] * camera.fx / camera.fy
    out_views, pts, res_all = [], [], []
    for j, d in enumerate(detections):
        if j not in poses:
            why = d.reason or d.status.value
            if d.found:
                why = f"only {len(d.ids)} of the target's points seen" if len(d.ids) < MIN_POINTS3D else \
                    "could not be posed with the DLT's intrinsics"
            out_views.append(ViewResult(name=d.name, used=False, reason=why, n_corners=len(d.ids), detector=d.detector,
                                        corners_px=d.corners_px if len(d.ids) else None,
                                        ids=d.ids if len(d.ids) else None))
            continue
        r = pixels[j] - camera.project_from(objs[j], poses[j])
        k = keep[j]
        n_out = int((~k).sum())
        note_j = f"{n_out} point(s) dropped as outliers (residual > {limit:.2f} px)" if n_out else d.reason
        out_views.append(ViewResult(name=d.name, used=True, reason=note_j,
                                    rms_px=math.sqrt(float(np.mean(np.sum(r[k] ** 2, axis=1)))), n_corners=len(d.ids),
                                    n_outliers=n_out, cam_from_board=poses[j],
                                    tilt_deg=math.degrees(tilt_angle(poses[j])), detector=d.detector,
                                    sharpness_px=d.sharpness_px, corners_px=d.corners_px, ids=d.ids, residuals_px=r,
                                    inlier=k))
        pts.append(pixels[j][k])
        res_all.append(r[k])
    pts_cat, res_cat = np.concatenate(pts), np.concatenate(res_all)
    rms = math.sqrt(float(np.mean(np.sum(res_cat**2, axis=1))))
    th = options.thresholds
    R: list[Reason] = rms_reasons(rms, th.rms_good_px, th.rms_usable_px, "reprojection RMS",
                                  "the points are not where the model puts them (wrong coordinates or ids in the 3-D "
                                  "file, a wrong unit, a bent object)")
    fx_rel = K_std[0, 0] / camera.fx
    if fx_rel > th.max_focal_rel_std:
        sev = Severity.PROBLEM if fx_rel > 5 * th.max_focal_rel_std else Severity.WARNING
        R.append(Reason("focal-uncertain", sev,
                        f"the focal length is uncertain: fx = {camera.fx:.1f} ± {K_std[0, 0]:.1f} px "
                        f"({100 * fx_rel:.1f} %); add views, or views where the object fills more of the image"))
    seen = np.unique(np.concatenate([np.asarray(detections[j].ids)[keep[j]] for j in views]))
    t, s = flatness(target.points_m[seen])
    if t < FLAT_RATIO * s:
        R.append(Reason("nearly-flat", Severity.WARNING,
                        f"the points seen are nearly flat ({1000 * t:.1f} mm off their plane across {1000 * s:.0f} mm): "
                        "the focal length rests on little depth; show more of the object's depth"))
    empty = _corner_regions_empty(pts_cat, camera.image_size, th.corner_region)
    if empty:
        R.append(Reason("corners-uncovered", Severity.WARNING,
                        f"no points reached the {', '.join(empty)} of the image: the distortion there is extrapolated; "
                        "add views with the object near those corners"))
    if note is not None:
        R.append(Reason("distortion-limited", Severity.WARNING, note))
    if len(views) == 1:
        R.append(Reason("one-view", Severity.INFO,
                        f"one view of {len(pts_cat)} points: enough for a first camera (the DLT needs one view of a "
                        "3-D object); more views at other positions refine the distortion"))
    dropped = [v for v in out_views if not v.used]
    if dropped:
        R.append(Reason("views-skipped", Severity.INFO,
                        f"{len(dropped)} of {len(detections)} images were not used (see views for each reason)"))
    if not R or all(r.severity is Severity.INFO for r in R):
        R.insert(0, Reason("ok", Severity.INFO, f"RMS {rms:.2f} px over {len(views)} view(s) of {target.describe()}, "
                                                f"covering {100 * corner_coverage(pts_cat, camera.image_size):.0f} % "
                                                "of the image"))
    tilts = [v.tilt_deg for v in out_views if v.used and v.tilt_deg is not None]
    return MonoCalibration(camera=camera, board=target, K_std=K_std, dist_std=std[4:], rms_px=rms, holdout_rms_px=None,
                           views=tuple(out_views), coverage=corner_coverage(pts_cat, camera.image_size),
                           tilt_spread_deg=float(max(tilts) - min(tilts)) if tilts else 0.0, verdict=verdict_of(R),
                           reasons=tuple(R), std_method="formal")

