"""Camera arrays: every camera calibrated alone, the view graph of the views they share, starting poses
along its best-connected paths, then one joint bundle adjustment of every intrinsic, every camera pose
and every board pose, with outliers dropped, uncertainties and the verdict.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace

import cv2
import numpy as np

from epipolar.calibration.array_graph import best_paths, check_connected, components, shared_frames, starting_poses
from epipolar.calibration.array_types import (
    ArrayCalibration,
    ArrayCamera,
    ArrayFrame,
    ArrayOptions,
    ArraySolver,
    check_camera_name,
)
from epipolar.calibration.array_verdict import judge_array, pair_figures, view_fit_ratio
from epipolar.calibration.bundle import BundleResult, Observation, bundle_adjust
from epipolar.calibration.grading import REGION_CODES, GradeOptions, grade_calibration
from epipolar.calibration.mono import calibrate_camera, estimated_intrinsics
from epipolar.calibration.types import CalibrationOptions, MonoCalibration, ViewResult
from epipolar.calibration.uncertainty import uncertainty_map
from epipolar.core.camera import CameraModel, LensModel, ProjectionCovariance
from epipolar.core.errors import CalibrationError, InputError
from epipolar.core.geometry import Pose, cross_matrix, relative_pose_jacobian, tilt_angle
from epipolar.core.quality import verdict_of
from epipolar.detection.types import Detection
from epipolar.targets.board import Board

__all__ = ["calibrate_array", "free_intrinsics", "joint_projection_covariance", "solve_opencv_multiview"]


@dataclass
class _Obs:
    """One camera's view of one frame in the joint solve."""

    camera: str
    frame: int
    ids: np.ndarray
    pixels: np.ndarray
    keep: np.ndarray  # corners the joint solve uses


def free_intrinsics(model: LensModel, mono: CalibrationOptions) -> np.ndarray:
    """Mask over [fx, fy, cx, cy, dist...] of what the joint solve may change: what the mono solve estimates
    (``mono.estimated_intrinsics``) for a camera of ``model``."""
    return estimated_intrinsics(mono, model)


def _check_inputs(detections: Mapping[str, Sequence[Detection]], options: ArrayOptions) -> tuple[list[str], str, int]:
    if not isinstance(detections, Mapping):
        raise InputError(f"detections: expected a mapping of camera names to detections, got {type(detections).__name__}")
    names = [check_camera_name(n) for n in detections]
    if len(names) < 2:
        raise InputError(f"an array needs two or more cameras, got {len(names)}: {', '.join(names) or 'none'}")
    counts = {n: len(detections[n]) for n in names}
    if len(set(counts.values())) != 1:
        listing = ", ".join(f"{n} {k}" for n, k in counts.items())
        raise InputError(f"every camera needs one image per frame, but the counts differ: {listing}; give each camera "
                         "the same frames (matched by file number, else by order)")
    reference = options.reference if options.reference is not None else names[0]
    if reference not in names:
        raise InputError(f"reference: {reference!r} is not one of the cameras ({', '.join(names)})")
    unknown = sorted(set(options.models) - set(names))
    if unknown:
        raise InputError(f"models: {', '.join(unknown)} is not one of the cameras ({', '.join(names)})")
    return names, reference, counts[names[0]]


def _mono(name: str, dets: Sequence[Detection], board: Board, options: ArrayOptions,
          say: Callable[[str], None]) -> MonoCalibration:
    mono_opts = replace(options.camera_options, model=options.model_of(name))
    try:
        return calibrate_camera(dets, board, options=mono_opts, progress=lambda m: say(f"{name}: {m}"))
    except (CalibrationError, InputError) as exc:
        raise type(exc)(f"camera {name}: {exc}") from None


def _observations(monos: Mapping[str, MonoCalibration]) -> dict[tuple[str, int], _Obs]:
    out = {}
    for name, mono in monos.items():
        for j, v in enumerate(mono.views):
            if not v.used or v.ids is None or v.corners_px is None:
                continue
            inl = np.ones(len(v.ids), bool) if v.inlier is None else np.asarray(v.inlier, bool)
            px = np.ascontiguousarray(np.asarray(v.corners_px, np.float64)[inl])
            out[(name, j)] = _Obs(name, j, np.asarray(v.ids)[inl], px, np.ones(int(inl.sum()), bool))
    return out


def _solve(names: Sequence[str], ref: str, cams: Mapping[str, CameraModel], poses: Mapping[str, Pose], frames: Mapping[int, Pose],
           obs: Sequence[_Obs], board: Board, options: ArrayOptions, n_frames: int, *, solve: bool = True,
           boards_only: bool = False, max_iterations: int = 10) -> BundleResult:
    """The bundle adjustment of these views; ``boards_only`` keeps every camera and camera pose fixed."""
    index = {n: k for k, n in enumerate(names)}
    ob = [Observation(index[o.camera], o.frame, board.points_board[o.ids[o.keep]], o.pixels[o.keep]) for o in obs]
    models = [cams[n].model for n in names]
    free = [free_intrinsics(m, options.camera_options) & (not boards_only) for m in models]
    return bundle_adjust(
        [cams[n] for n in names], ob, [poses[n] for n in names], [frames.get(j) for j in range(n_frames)],
        free_intrinsics=free,
        fixed_aspect=[options.camera_options.fix_aspect_ratio and m is not LensModel.FISHEYE and not boards_only for m in models],
        pose_free=[n != ref and not boards_only for n in names], solve=solve, max_iterations=max_iterations)


def _unpack(names: Sequence[str], res: BundleResult) -> tuple[dict[str, CameraModel], dict[str, Pose], dict[int, Pose]]:
    cams = dict(zip(names, res.cameras))
    poses = dict(zip(names, res.cam_from_ref))
    frames = {j: p for j, p in enumerate(res.ref_from_frame) if p is not None}
    return cams, poses, frames


def solve_opencv_multiview(names: Sequence[str], ref: str, cams: Mapping[str, CameraModel], obs: Sequence,
                           board: Board, n_frames: int) -> tuple[dict[str, CameraModel], dict[str, Pose]]:
    """OpenCV 5's ``calibrateMultiview`` on the same views, started from the given intrinsics.

    OpenCV wants the same board points in every view of a frame: each frame keeps the points
    seen by every camera that saw it (cameras with fewer than 6 of them leave the frame).
    Returns the cameras and their ``cam_from_ref``.

    Raises
    ------
    CalibrationError
        If this OpenCV has no ``calibrateMultiview``, a model it does not know is used, or it fails.
    """
    if not hasattr(cv2, "calibrateMultiview"):
        raise CalibrationError(f"OpenCV {cv2.__version__} has no calibrateMultiview (it came with OpenCV 5)")
    order = [ref] + [n for n in names if n != ref]
    bad = [n for n in order if cams[n].model not in (LensModel.STANDARD, LensModel.FISHEYE)]
    if bad:
        raise CalibrationError(f"OpenCV's multiview calibration knows the standard and fisheye models only, not "
                               f"{', '.join(f'{n} ({cams[n].model})' for n in bad)}")
    by_frame: dict[int, list] = {}
    for o in obs:
        by_frame.setdefault(o.frame, []).append(o)
    obj: list[np.ndarray] = []
    img: dict[str, list[np.ndarray]] = {n: [] for n in order}
    mask = []
    for j in sorted(by_frame):
        views = by_frame[j]
        common = views[0].ids[views[0].keep]
        for o in views[1:]:
            common = np.intersect1d(common, o.ids[o.keep])
        if len(common) < 6:
            views = [max(views, key=lambda o: int(o.keep.sum()))]
            common = views[0].ids[views[0].keep]
        obj.append(board.points_board[common].astype(np.float32))
        seen = {o.camera: o for o in views}
        row = []
        for n in order:
            o = seen.get(n)
            if o is None:
                img[n].append(np.zeros((len(common), 1, 2), np.float32))
                row.append(0)
                continue
            ids = o.ids[o.keep]
            pos = {int(i): k for k, i in enumerate(ids)}
            img[n].append(o.pixels[o.keep][[pos[int(i)] for i in common]].astype(np.float32).reshape(-1, 1, 2))
            row.append(1)
        mask.append(row)
    models = np.array([1 if cams[n].model is LensModel.FISHEYE else 0 for n in order], np.uint8)
    try:
        _, Ks, dists, Rs, Ts = cv2.calibrateMultiview(  # type: ignore[call-overload]
            obj, [img[n] for n in order], [cams[n].image_size.cv for n in order], np.array(mask, np.uint8).T.copy(),
            models, [cams[n].K.copy() for n in order], [cams[n].dist.copy().reshape(1, -1) for n in order], None, None,
            flags=cv2.CALIB_USE_INTRINSIC_GUESS)
    except cv2.error as exc:
        raise CalibrationError(f"OpenCV's multiview calibration failed: {exc.err}") from None
    out_c, out_p = {}, {}
    for k, n in enumerate(order):
        dist = np.asarray(dists[k], np.float64).ravel()[:cams[n].model.n_dist]
        out_c[n] = CameraModel(cams[n].image_size, cams[n].model, np.asarray(Ks[k], np.float64), dist,
                               image_circle=cams[n].image_circle)
        out_p[n] = Pose.from_rvec_tvec(np.asarray(Rs[k], np.float64).ravel(), np.asarray(Ts[k], np.float64).ravel())
    return out_c, out_p


def _drop_outliers(obs: list[_Obs], res: BundleResult, options: ArrayOptions, dropped: dict, n_total: int) -> bool:
    """Drop far corners and the worst view when it fits far worse than the rest; True when anything changed."""
    changed = False
    sq = np.concatenate([np.sum(r**2, axis=1) for r in res.residuals_px])
    sigma = math.sqrt(float(np.median(sq)) / math.log(4.0))
    limit = max(options.corner_outlier_sigma * sigma, 0.3)
    rms = []
    for o, r in zip(obs, res.residuals_px):
        d = np.linalg.norm(r, axis=1)
        rms.append(math.sqrt(float(np.mean(d**2))))
        far = d > limit
        if far.any() and (~far).sum() >= 6:
            kept = np.nonzero(o.keep)[0]
            o.keep[kept[far]] = False
            changed = True
    med = float(np.median(rms))
    worst = int(np.argmax(rms))
    if rms[worst] > max(options.view_outlier_factor * med, 0.5) and len(dropped) < int(options.max_dropped_fraction
                                                                                        * n_total):
        o = obs[worst]
        dropped[(o.camera, o.frame)] = (f"dropped by the joint solve: its RMS {rms[worst]:.2f} px is "
                                        f"{rms[worst] / med:.1f}x the median view's ({med:.2f} px); the board may "
                                        "have moved between the cameras' exposures")
        obs.pop(worst)
        changed = True
    return changed


def _jackknife(names: Sequence[str], ref: str, obs: list[_Obs], res: BundleResult, board: Board, options: ArrayOptions,
               n_frames: int, groups: int) -> dict[str, dict] | None:
    """Delete-a-group jackknife over frames: per camera, the spread of its pose and intrinsics.

    Returns ``{"pose": {name: (6, 6) cov of (omega, t)}, "intrinsics": {name: (4+n,) std}, "pairs":
    {(a, b): (6, 6)}}`` or None when fewer than 3 groups could be solved.
    """
    frames = sorted({o.frame for o in obs})
    k = min(groups, len(frames))
    if k < 3:
        return None
    cams, poses, frame_poses = _unpack(names, res)
    samples: list[tuple[dict, dict]] = []
    for g in range(k):
        left_out = {frames[i] for i in range(len(frames)) if i % k == g}
        sub = [o for o in obs if o.frame not in left_out]
        used = {n: {o.frame for o in sub if o.camera == n} for n in names}
        if any(not used[n] for n in names) or len(components(names, shared_frames(used), options.min_shared_views)) > 1:
            continue
        try:
            # from the full solution, which is near the fold's: Levenberg–Marquardt steps only
            fold = _solve(names, ref, cams, poses, frame_poses, sub, board, options, n_frames, max_iterations=0)
        except (CalibrationError, InputError, np.linalg.LinAlgError):
            continue
        samples.append(_unpack(names, fold)[:2])
    if len(samples) < 3:
        return None
    m = len(samples)
    c = (m - 1) / m

    def spread(vectors: np.ndarray) -> np.ndarray:
        d = vectors - vectors.mean(axis=0)
        return c * d.T @ d

    def rel(p: Pose, centre: Pose) -> np.ndarray:
        return np.concatenate([Pose(p.R @ centre.R.T, np.zeros(3)).rvec, p.t - centre.t])

    out: dict[str, dict] = {"pose": {}, "intrinsics": {}, "pairs": {}}
    for n in names:
        out["pose"][n] = spread(np.array([rel(s[1][n], poses[n]) for s in samples]))
        vec = np.array([np.concatenate([[s[0][n].fx, s[0][n].fy, s[0][n].cx, s[0][n].cy], s[0][n].dist]) for s in samples])
        out["intrinsics"][n] = np.sqrt(np.diag(spread(vec)))
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            centre = poses[b] @ poses[a].inverse()
            out["pairs"][(a, b)] = spread(np.array([rel(s[1][b] @ s[1][a].inverse(), centre) for s in samples]))
    return out


def _inflate(formal: np.ndarray, jack: np.ndarray | None) -> np.ndarray:
    """The formal 6x6 covariance, each block scaled up to the jackknife's trace when that is larger."""
    if jack is None:
        return formal
    s = np.ones(6)
    for block in (slice(0, 3), slice(3, 6)):
        f, j = float(np.trace(formal[block, block])), float(np.trace(jack[block, block]))
        if f > 0 and j > f:
            s[block] = math.sqrt(j / f)
    return formal * np.outer(s, s)


def _relative_covariance(res: BundleResult, names: Sequence[str], a: str, b: str) -> np.ndarray:
    """6x6 covariance of ``b_from_a`` (left rotation, translation) from the joint covariance of both poses."""
    idx = {n: k for k, n in enumerate(names)}
    C = res.poses_covariance([idx[a], idx[b]])  # (12, 12): both poses, left perturbations, with their correlation
    J = relative_pose_jacobian(res.cam_from_ref[idx[a]], res.cam_from_ref[idx[b]])
    return J @ C @ J.T


def calibrate_array(
    detections: Mapping[str, Sequence[Detection]],
    board: Board,
    *,
    options: ArrayOptions = ArrayOptions(),
    progress: Callable[[str], None] | None = None,
) -> ArrayCalibration:
    """Calibrate an array of two or more cameras from board detections, in one joint solve.

    Steps: each camera is calibrated alone (:func:`~epipolar.calibration.mono.calibrate_camera`,
    its own lens model); the view graph links cameras that used the same frames; each
    camera's starting pose is chained from the reference along its best-connected path
    (the widest: its weakest link shares the most views); then one bundle adjustment refines
    every intrinsic, every camera pose and every board pose together (far corners and views
    that fit far worse than the rest are dropped and the solve repeats). Uncertainties are
    the formal covariance, raised to the delete-a-group jackknife over frames where that is
    larger; the pairs of cameras that shared views get their epipolar errors and the scatter
    of their per-view poses; then the verdict.

    Parameters
    ----------
    detections : mapping of str to sequence of Detection
        Per camera name (the array's order), one detection per frame: ``detections[c][j]``
        is camera c's image of frame j. The cameras need not all see the board at once.
    board : Board
    options : ArrayOptions
    progress : callable, optional
        Called with a short description of each stage.

    Returns
    -------
    ArrayCalibration

    Raises
    ------
    InputError
        Fewer than 2 cameras, a bad name, unequal numbers of frames, a reference or a per-camera
        model naming no camera.
    CalibrationError
        A camera that cannot be calibrated alone (it names the camera), cameras not
        connected to the reference (it names them and the views that would connect them),
        or a solver failure.
    """
    say = progress or (lambda msg: None)
    names, ref, n_frames = _check_inputs(detections, options)
    monos = {}
    for n in names:
        say(f"calibrating camera {n}")
        monos[n] = _mono(n, detections[n], board, options, say)
    obs_map = _observations(monos)
    used = {n: {j for (c, j) in obs_map if c == n} for n in names}
    shared = shared_frames(used)
    frame_names = [{n: detections[n][j].name for n in names} for j in range(n_frames)]
    found = {n: [d.found for d in detections[n]] for n in names}
    check_connected(names, ref, shared, options.min_shared_views, frame_names, found, used)
    paths = best_paths(names, ref, shared, options.min_shared_views)
    view_poses: dict[str, dict[int, Pose]] = {n: {} for n in names}
    for n in names:
        for j in used[n]:
            pose_j = monos[n].views[j].cam_from_board
            if pose_j is not None:  # a used view has its board pose
                view_poses[n][j] = pose_j
    poses = starting_poses(paths, shared, view_poses)
    cams = {n: monos[n].camera for n in names}
    frames0: dict[int, Pose] = {}
    for j in range(n_frames):
        seen = [n for n in names if j in used[n]]
        if seen:
            best = max(seen, key=lambda n: len(obs_map[(n, j)].ids))
            frames0[j] = poses[best].inverse() @ view_poses[best][j]
    obs = [obs_map[k] for k in sorted(obs_map, key=lambda k: (k[1], names.index(k[0])))]
    n_total = len(obs)
    dropped: dict[tuple[str, int], str] = {}
    solver = options.solver
    if solver is ArraySolver.OPENCV:
        say("joint solve (OpenCV calibrateMultiview)")
        cams, poses = solve_opencv_multiview(names, ref, cams, obs, board, n_frames)
        frames0 = {j: poses[ref] @ p for j, p in frames0.items()}  # OpenCV's reference is the first camera
        poses = {n: p @ poses[ref].inverse() for n, p in poses.items()}
        boards = _solve(names, ref, cams, poses, frames0, obs, board, options, n_frames, boards_only=True)
        res = _solve(names, ref, cams, poses, _unpack(names, boards)[2], obs, board, options, n_frames, solve=False)
    else:
        say(f"joint solve on {len(obs)} views")
        res = _solve(names, ref, cams, poses, frames0, obs, board, options, n_frames)
        for _round in range(6):
            cams, poses, frames0 = _unpack(names, res)
            if not _drop_outliers(obs, res, options, dropped, n_total):
                break
            say(f"joint solve on {len(obs)} views")
            res = _solve(names, ref, cams, poses, frames0, obs, board, options, n_frames)
        cams, poses, frames0 = _unpack(names, res)
    say("estimating uncertainty")
    jack = _jackknife(names, ref, obs, res, board, options, n_frames, options.jackknife_groups) \
        if options.jackknife_groups and solver is ArraySolver.LEAST_SQUARES else None
    return _result(names, ref, monos, detections, obs, res, jack, dropped, board, options, n_frames)


def joint_projection_covariance(res: BundleResult, k: int, frames: Sequence[int]) -> ProjectionCovariance | None:
    """A camera's projection covariance from the joint solve: its intrinsics and the motion of its boards' frame.

    The camera sees frame j's board through ``cam_from_board = cam_from_ref · ref_from_frame_j``;
    perturbing both poses as the solve does (left rotations, added translations) moves it by
    ``ε_ω = ω_c + R_c ω_j`` and ``ε_τ = τ_c + R_c τ_j − [R_c t_j]× ω_c + [t]× ε_ω`` (a motion on the
    left of the camera frame, as :mod:`epipolar.calibration.uncertainty` defines it). The
    boards' frame moves by the mean of those over the camera's frames (``mean-frames``); its
    joint covariance with the intrinsics comes from the whole solve's covariance, so what the
    other cameras' views pin down of the shared board poses counts too. None when it is not
    positive in floating point.
    """
    cam = res.cameras[k]
    n_int = 4 + cam.model.n_dist
    A = np.zeros((n_int + 6, res.covariance.shape[0]))
    cols = res.intrinsic_columns[k]
    for i, c in enumerate(cols):
        if c >= 0:
            A[i, c] = 1.0
    if cols[0] < 0 and cols[1] >= 0:  # fx follows fy (a fixed aspect ratio)
        A[0, cols[1]] = cam.fx / cam.fy
    pose = res.cam_from_ref[k]
    c0 = res.pose_columns[k]
    used = [j for j in frames if res.ref_from_frame[j] is not None and res.frame_columns[j] >= 0]
    if not used:
        return None
    w, tau = slice(n_int, n_int + 3), slice(n_int + 3, n_int + 6)
    for j in used:
        frame = res.ref_from_frame[j]
        assert frame is not None  # filtered above
        t = (pose @ frame).t
        f0 = res.frame_columns[j]
        m = 1.0 / len(used)
        if c0 >= 0:
            A[w, c0:c0 + 3] += m * np.eye(3)
            A[tau, c0:c0 + 3] += m * (cross_matrix(t) - cross_matrix(pose.R @ frame.t))
            A[tau, c0 + 3:c0 + 6] += m * np.eye(3)
        A[w, f0:f0 + 3] += m * pose.R
        A[tau, f0:f0 + 3] += m * cross_matrix(t) @ pose.R
        A[tau, f0 + 3:f0 + 6] += m * pose.R
    C = A @ res.covariance @ A.T
    try:
        return ProjectionCovariance(matrix=0.5 * (C + C.T), method="mean-frames", noise_px=float(res.sigma_px),
                                    n_views=len(used))
    except InputError:
        return None


def _camera_calibration(name: str, k: int, mono: MonoCalibration, dets: Sequence[Detection], obs: Sequence[_Obs],
                        res: BundleResult, jack: Mapping[str, dict] | None, dropped: Mapping[tuple[str, int], str],
                        board: Board) -> MonoCalibration:
    """The camera as the joint solve leaves it, in the shape of a mono calibration (views under the joint model),
    carrying its projection covariance from the joint solve and its map; its own calibration's findings,
    less those of its projection alone, which the grading makes again from the joint map."""
    cam = res.cameras[k]
    std = res.intrinsics_std(k)
    if jack is not None:
        std = np.maximum(std, np.where(res.intrinsic_columns[k] >= 0, jack["intrinsics"][name], 0.0))
    K_std = np.zeros((3, 3))
    K_std[0, 0], K_std[1, 1], K_std[0, 2], K_std[1, 2] = std[:4]
    if res.intrinsic_columns[k][0] < 0 and res.intrinsic_columns[k][1] >= 0:  # fx follows fy
        K_std[0, 0] = std[1] * cam.fx / cam.fy
    mine = {o.frame: (o, r) for o, r in zip(obs, res.residuals_px) if o.camera == name}
    views, pts, all_res = [], [], []
    pose_c = res.cam_from_ref[k]
    for j, v in enumerate(mono.views):
        if j in mine:
            o, r = mine[j]
            frame_pose = res.ref_from_frame[j]
            if frame_pose is None or v.ids is None:  # pragma: no cover - an observed frame has a pose
                raise CalibrationError(f"camera {name}: frame {j} was used but has no board pose")
            pose = pose_c @ frame_pose
            pred = cam.project_from(board.points_board[o.ids], pose)
            full = o.pixels - pred
            n_ids = len(v.ids)
            inl = np.zeros(n_ids, dtype=np.bool_)
            inl_mono = np.ones(n_ids, dtype=np.bool_) if v.inlier is None else np.asarray(v.inlier, dtype=np.bool_)
            inl[np.nonzero(inl_mono)[0][o.keep]] = True
            res_all = np.asarray(v.corners_px, np.float64) - cam.project_from(board.points_board[np.asarray(v.ids)], pose)
            n_out = int(np.count_nonzero(~inl))
            note = v.reason if n_out == v.n_outliers else (
                f"{n_out} corner(s) left out as outliers of the joint solve or the camera's own calibration")
            views.append(ViewResult(name=v.name, used=True, reason=note,
                                    rms_px=math.sqrt(float(np.mean(np.sum(r**2, axis=1)))), n_corners=v.n_corners,
                                    n_outliers=n_out, cam_from_board=pose, tilt_deg=math.degrees(tilt_angle(pose)),
                                    detector=v.detector, sharpness_px=v.sharpness_px, corners_px=v.corners_px,
                                    ids=v.ids, residuals_px=res_all, inlier=inl))
            pts.append(o.pixels[o.keep])
            all_res.append(full[o.keep])
        else:
            why = dropped.get((name, j), v.reason)
            views.append(replace(v, used=False, reason=why, rms_px=None, cam_from_board=None, tilt_deg=None,
                                 residuals_px=None) if v.used else v)
    res_cat = np.concatenate(all_res) if all_res else np.zeros((0, 2))
    rms = math.sqrt(float(np.mean(np.sum(res_cat**2, axis=1)))) if len(res_cat) else math.nan
    tilts = [v.tilt_deg for v in views if v.used and v.tilt_deg is not None]
    from epipolar.calibration.mono_verdict import corner_coverage

    coverage = corner_coverage(np.concatenate(pts), cam.image_size) if pts else 0.0
    cov = joint_projection_covariance(res, k, sorted(mine))
    if cov is not None:
        cam = replace(cam, covariance=cov)
    own = tuple(r for r in mono.reasons if r.code not in REGION_CODES and r.code != "model-too-rich")
    return MonoCalibration(camera=cam, board=board, K_std=K_std, dist_std=std[4:], rms_px=rms,
                           holdout_rms_px=mono.holdout_rms_px, views=tuple(views), coverage=coverage,
                           tilt_spread_deg=float(max(tilts) - min(tilts)) if tilts else 0.0,
                           verdict=verdict_of(own), reasons=own,
                           std_method="formal" if jack is None else "max(formal, jackknife)",
                           uncertainty=uncertainty_map(cam) if cov is not None else None)


def _result(names: Sequence[str], ref: str, monos: Mapping[str, MonoCalibration],
            detections: Mapping[str, Sequence[Detection]], obs: list[_Obs], res: BundleResult,
            jack: Mapping[str, dict] | None, dropped: Mapping[tuple[str, int], str], board: Board,
            options: ArrayOptions, n_frames: int) -> ArrayCalibration:
    used = {n: {o.frame for o in obs if o.camera == n} for n in names}
    cameras = []
    for k, n in enumerate(names):
        calib = _camera_calibration(n, k, monos[n], detections[n], obs, res, jack, dropped, board)
        cov = _inflate(res.pose_covariance(k), None if jack is None or n == ref else jack["pose"][n])
        others = set().union(*(used[m] for m in names if m != n))
        cameras.append(ArrayCamera(name=n, calibration=calib, mono=monos[n], mono_rms_px=monos[n].rms_px,
                                   cam_from_ref=res.cam_from_ref[k], pose_covariance=cov, n_views=len(used[n]),
                                   n_shared_views=len(used[n] & others)))
    frames = tuple(ArrayFrame(index=j, files={n: str(detections[n][j].name) for n in names},
                              ref_from_board=res.ref_from_frame[j], used_by=tuple(n for n in names if j in used[n]))
                   for j in range(n_frames))
    pairs = pair_figures(names, cameras, obs, res, board,
                         lambda a, b: _inflate(_relative_covariance(res, names, a, b),
                                               None if jack is None else jack["pairs"].get((a, b))))
    all_res = np.concatenate(res.residuals_px)
    rms = math.sqrt(float(np.mean(np.sum(all_res**2, axis=1))))
    fit_ratio = view_fit_ratio(cameras, obs, res, board)
    reasons = judge_array(cameras, pairs, ref, rms, dropped, options, fit_ratio=fit_ratio)
    result = ArrayCalibration(cameras=tuple(cameras), reference=ref, board=board, frames=frames, pairs=tuple(pairs),
                              rms_px=rms, verdict=verdict_of(reasons), reasons=tuple(reasons),
                              std_method="formal" if jack is None else "max(formal, jackknife)",
                              solver=options.solver.value, view_fit_ratio=fit_ratio)
    mono = options.camera_options
    return grade_calibration(result, GradeOptions(use_region=mono.use_region, distance_m=mono.distance_m,
                                                 thresholds=mono.thresholds))
