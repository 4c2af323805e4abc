"""The joint bundle adjustment of several cameras: every camera's intrinsics, every camera's pose in a
reference frame and the pose of the target in every frame, refined together on the pixel error.

One solver serves two jobs: a camera array (many cameras, one reference, a board seen by some
of them in each frame) and a camera calibrated from a 3-D object (one camera, each view a
frame). The problem is sparse (a residual depends on one camera and one frame), so the
Jacobian is built analytically as a sparse matrix from OpenCV's projection derivatives, and
solved by SciPy's ``least_squares`` (trust-region reflective, LSMR sub-problems); the sparsity
pattern (:func:`jacobian_sparsity`) is the one ``least_squares(jac_sparsity=...)`` would take
for finite differences. Levenberg–Marquardt steps on the exact normal equations finish it.

Rotations are parametrised locally: ``R = exp([ω]x) R0`` about a base rotation that is moved
to the current estimate after every step, so that cameras facing each other (180° apart, a
ring) are as well behaved as any other (a Rodrigues vector is singular there). The formal
covariance of every parameter comes from the Gauss–Newton normal equations at the solution,
scaled by the residual variance; a pose's rotation block is that of ``ω``: a rotation applied
on the left of the estimate.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import csr_matrix

from epipolar.calibration.stereo_bundle import (
    camera_from_vector,
    intrinsics_vector,
    n_intrinsics,
    project_with_jacobian,
)
from epipolar.core.camera import CameraModel
from epipolar.core.errors import CalibrationError, InputError
from epipolar.core.geometry import Pose

__all__ = ["bundle_adjust", "BundleResult", "jacobian_sparsity", "left_jacobian", "Observation"]


@dataclass(frozen=True, eq=False)
class Observation:
    """The target seen by one camera in one frame.

    Attributes
    ----------
    camera : int
        Index of the camera.
    frame : int
        Index of the frame (one pose of the target).
    points_m : (N, 3) ndarray
        The target points seen, in the target's frame, metres.
    pixels : (N, 2) ndarray
        Where they were detected, raw pixels.
    """

    camera: int
    frame: int
    points_m: np.ndarray = field(repr=False)
    pixels: np.ndarray = field(repr=False)


@dataclass(frozen=True, eq=False, kw_only=True)
class BundleResult:
    """The solution of :func:`bundle_adjust` with its residuals and covariance.

    Attributes
    ----------
    cameras : tuple of CameraModel
    cam_from_ref : tuple of Pose
        Each camera's pose, ``cam_from_ref`` (identity for the cameras whose pose is fixed).
    ref_from_frame : tuple of Pose or None
        The target's pose in each frame, None for frames without observations.
    residuals_px : tuple of (N, 2) ndarray
        Detected minus predicted pixels, per observation (same order as given).
    rms_px : float
        RMS of the residuals (per point, both axes together).
    sigma_px : float
        Per-axis noise implied by the fit: ``sqrt(SSR / (2N - P))``.
    covariance : (P, P) ndarray
        Covariance of the free parameters (σ² applied), in the layout of the ``*_columns``
        fields; a pose's six columns are (ω, t): a rotation applied on the left of the
        estimate (radians) and the translation (metres).
    intrinsic_columns : tuple of (4+n,) int ndarray
        Column of each camera's [fx, fy, cx, cy, dist...] in ``covariance``, -1 where fixed
        (fx of a camera with a fixed aspect ratio follows fy: -1).
    pose_columns : tuple of int
        First of the six columns (rvec, t) of each camera's pose, -1 where fixed.
    frame_columns : tuple of int
        First of the six columns of each frame's pose, -1 for frames without observations.
    n_parameters : int
    n_residuals : int
    converged : bool
    """

    cameras: tuple[CameraModel, ...]
    cam_from_ref: tuple[Pose, ...]
    ref_from_frame: tuple[Pose | None, ...]
    residuals_px: tuple[np.ndarray, ...]
    rms_px: float
    sigma_px: float
    covariance: np.ndarray = field(repr=False)
    intrinsic_columns: tuple[np.ndarray, ...] = field(repr=False)
    pose_columns: tuple[int, ...] = ()
    frame_columns: tuple[int, ...] = ()
    n_parameters: int = 0
    n_residuals: int = 0
    converged: bool = True

    def intrinsics_std(self, camera: int) -> np.ndarray:
        """(4+n,) standard deviations of [fx, fy, cx, cy, dist...], 0 where fixed."""
        cols = self.intrinsic_columns[camera]
        std = np.zeros(len(cols))
        ok = cols >= 0
        std[ok] = np.sqrt(np.clip(np.diag(self.covariance)[cols[ok]], 0, None))
        return std

    def pose_covariance(self, camera: int) -> np.ndarray:
        """6x6 covariance of a camera's pose as (rotation applied on the left, radians; translation, metres).

        Zero for a camera whose pose is fixed (the reference).
        """
        c0 = self.pose_columns[camera]
        return np.zeros((6, 6)) if c0 < 0 else self.covariance[c0:c0 + 6, c0:c0 + 6].copy()

    def frame_covariance(self, frame: int) -> np.ndarray:
        """6x6 covariance of a frame's target pose ``ref_from_frame``, as :meth:`pose_covariance`."""
        c0 = self.frame_columns[frame]
        return np.full((6, 6), np.nan) if c0 < 0 else self.covariance[c0:c0 + 6, c0:c0 + 6].copy()

    def poses_covariance(self, cameras: Sequence[int]) -> np.ndarray:
        """(6k, 6k) joint covariance of several cameras' poses (zeros for fixed ones), as :meth:`pose_covariance`."""
        idx = []
        for c in cameras:
            c0 = self.pose_columns[c]
            idx += list(range(c0, c0 + 6)) if c0 >= 0 else [-1] * 6
        idx_a = np.array(idx)
        out = np.zeros((len(idx), len(idx)))
        ok = idx_a >= 0
        out[np.ix_(ok, ok)] = self.covariance[np.ix_(idx_a[ok], idx_a[ok])]
        return out


def left_jacobian(w: np.ndarray) -> np.ndarray:
    """SO(3)'s left Jacobian: ``exp(w + d) ≈ exp(J d) exp(w)`` for small d."""
    w = np.asarray(w, dtype=np.float64).reshape(3)
    theta = float(np.linalg.norm(w))
    W = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if theta < 1e-8:
        return np.eye(3) + 0.5 * W
    return (np.eye(3) + (1 - math.cos(theta)) / theta**2 * W + (theta - math.sin(theta)) / theta**3 * (W @ W))


def _skews(v: np.ndarray) -> np.ndarray:
    """(N, 3, 3) cross-product matrices of (N, 3) vectors."""
    out = np.zeros((len(v), 3, 3))
    out[:, 0, 1], out[:, 0, 2], out[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    out[:, 1, 0], out[:, 2, 0], out[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    return out


def _exp(w: np.ndarray) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(w, dtype=np.float64).reshape(3, 1))[0]


def _layout(cameras: Sequence[CameraModel], free: Sequence[np.ndarray], tied: Sequence[bool], pose_free: Sequence[bool],
            frames_seen: np.ndarray) -> tuple[list[np.ndarray], list[int], list[int], int]:
    """Columns of every parameter: intrinsics per camera (-1 fixed), camera poses, frame poses."""
    col = 0
    intr_cols = []
    for cam, mask, tie in zip(cameras, free, tied):
        cols = np.full(n_intrinsics(cam.model), -1)
        m = np.asarray(mask, dtype=bool).copy()
        if tie:
            m[0] = False  # fx follows fy
        k = int(m.sum())
        cols[m] = col + np.arange(k)
        col += k
        intr_cols.append(cols)
    pose_cols = []
    for pf in pose_free:
        pose_cols.append(col if pf else -1)
        col += 6 if pf else 0
    frame_cols = []
    for seen in frames_seen:
        frame_cols.append(col if seen else -1)
        col += 6 if seen else 0
    return intr_cols, pose_cols, frame_cols, col


def jacobian_sparsity(observations: Sequence[Observation], intrinsic_columns: Sequence[np.ndarray],
                      pose_columns: Sequence[int], frame_columns: Sequence[int], n_parameters: int) -> csr_matrix:
    """(2·points, P) 0/1 pattern of the Jacobian: which parameters each residual depends on."""
    rows, cols = [], []
    r0 = 0
    for ob in observations:
        m = 2 * len(ob.points_m)
        deps = [c for c in intrinsic_columns[ob.camera] if c >= 0]
        if pose_columns[ob.camera] >= 0:
            deps += list(range(pose_columns[ob.camera], pose_columns[ob.camera] + 6))
        deps += list(range(frame_columns[ob.frame], frame_columns[ob.frame] + 6))
        rr = np.repeat(np.arange(r0, r0 + m), len(deps))
        cc = np.tile(np.asarray(deps), m)
        rows.append(rr)
        cols.append(cc)
        r0 += m
    rows_a, cols_a = np.concatenate(rows), np.concatenate(cols)
    return csr_matrix((np.ones(len(rows_a)), (rows_a, cols_a)), shape=(r0, n_parameters))


def bundle_adjust(
    cameras: Sequence[CameraModel],
    observations: Sequence[Observation],
    cam_from_ref: Sequence[Pose],
    ref_from_frame: Sequence[Pose | None],
    *,
    free_intrinsics: Sequence[np.ndarray] | None = None,
    fixed_aspect: Sequence[bool] | None = None,
    pose_free: Sequence[bool] | None = None,
    max_iterations: int = 10,
    solve: bool = True,
) -> BundleResult:
    """Refine cameras, camera poses and frame poses together on the pixel error.

    The model of observation (camera c, frame j) is
    ``pixels = project_c(cam_from_ref[c] @ ref_from_frame[j] @ points_m)``.

    Parameters
    ----------
    cameras : sequence of CameraModel
        Starting intrinsics (any lens model; each camera keeps its own).
    observations : sequence of Observation
    cam_from_ref : sequence of Pose
        Starting pose of each camera.
    ref_from_frame : sequence of Pose or None
        Starting pose of the target in each frame (None for a frame no observation uses).
    free_intrinsics : sequence of (4+n,) bool ndarray, optional
        Which of [fx, fy, cx, cy, dist...] each camera may change (default: all).
    fixed_aspect : sequence of bool, optional
        Cameras whose fx/fy ratio is kept at its starting value.
    pose_free : sequence of bool, optional
        Which camera poses are estimated (default: all but camera 0, the reference).
    max_iterations : int
        Function evaluations of SciPy's trust-region solve (0: only the final Levenberg–Marquardt
        steps, for a start already near the solution).
    solve : bool
        False: no refinement, only the residuals and covariance at the starting values (to
        judge a solution another solver found).

    Returns
    -------
    BundleResult

    Raises
    ------
    InputError
        On inconsistent arguments (an observation of a camera or frame that does not exist,
        a frame observed without a starting pose).
    CalibrationError
        When there are fewer residuals than parameters, or the solver fails.
    """
    n_cam = len(cameras)
    free = [np.ones(n_intrinsics(c.model), dtype=bool) if free_intrinsics is None else np.asarray(free_intrinsics[i], bool)
            for i, c in enumerate(cameras)]
    tied = [False] * n_cam if fixed_aspect is None else [bool(t) for t in fixed_aspect]
    pose_free = [i != 0 for i in range(n_cam)] if pose_free is None else [bool(p) for p in pose_free]
    if len(cam_from_ref) != n_cam or len(free) != n_cam or len(tied) != n_cam or len(pose_free) != n_cam:
        raise InputError("the bundle adjustment needs one pose, one free mask and one aspect flag per camera")
    n_frames = len(ref_from_frame)
    seen = np.zeros(n_frames, dtype=bool)
    for ob in observations:
        if not (0 <= ob.camera < n_cam and 0 <= ob.frame < n_frames):
            raise InputError(f"an observation of camera {ob.camera}, frame {ob.frame} is out of range")
        if ref_from_frame[ob.frame] is None:
            raise InputError(f"frame {ob.frame} is observed but has no starting pose")
        seen[ob.frame] = True
    intr_cols, pose_cols, frame_cols, n_par = _layout(cameras, free, tied, pose_free, seen)

    n_res = 2 * sum(len(ob.points_m) for ob in observations)
    if n_res <= n_par:
        raise CalibrationError(f"the joint solve has {n_par} unknowns but only {n_res} pixel coordinates to fit them; "
                               "add views")
    intr0 = [intrinsics_vector(c) for c in cameras]
    ratio = [c.fx / c.fy for c in cameras]
    # base rotations of the local parametrisation R = exp([w]x) R0, and the translations' starts
    base_cam = [np.asarray(p.R, dtype=np.float64).copy() for p in cam_from_ref]
    base_frame = [None if p is None else np.asarray(p.R, dtype=np.float64).copy() for p in ref_from_frame]
    x0 = np.zeros(n_par)
    for c in range(n_cam):
        ok = intr_cols[c] >= 0
        x0[intr_cols[c][ok]] = intr0[c][ok]
        if pose_cols[c] >= 0:
            x0[pose_cols[c] + 3:pose_cols[c] + 6] = cam_from_ref[c].t
    for j in range(n_frames):
        frame_pose = ref_from_frame[j]
        if frame_cols[j] >= 0 and frame_pose is not None:
            x0[frame_cols[j] + 3:frame_cols[j] + 6] = frame_pose.t
    fixed_t = [np.asarray(p.t, dtype=np.float64) for p in cam_from_ref]
    objs = [np.ascontiguousarray(ob.points_m, dtype=np.float64).reshape(-1, 3) for ob in observations]
    pix = [np.asarray(ob.pixels, dtype=np.float64).reshape(-1, 2) for ob in observations]
    pattern = jacobian_sparsity(observations, intr_cols, pose_cols, frame_cols, n_par).tocoo()
    # the Jacobian's entries in the order of the pattern's (row-major) nonzeros, per observation block
    order = np.lexsort((pattern.col, pattern.row))
    rows_nz, cols_nz = pattern.row[order], pattern.col[order]
    indptr = np.concatenate([[0], np.cumsum(np.bincount(rows_nz, minlength=n_res))])

    def intrinsics_of(x, c):
        v = intr0[c].copy()
        ok = intr_cols[c] >= 0
        v[ok] = x[intr_cols[c][ok]]
        if tied[c]:
            v[0] = ratio[c] * v[1]
        return v

    def poses_of(x):
        """Rotation, translation and left Jacobian of every camera and frame at ``x``."""
        cams, frames = [], {}
        for c in range(n_cam):
            c0 = pose_cols[c]
            if c0 < 0:
                cams.append((base_cam[c], fixed_t[c], None))
            else:
                w = x[c0:c0 + 3]
                cams.append((_exp(w) @ base_cam[c], x[c0 + 3:c0 + 6], left_jacobian(w)))
        for j in range(n_frames):
            f0 = frame_cols[j]
            if f0 >= 0:
                w = x[f0:f0 + 3]
                frames[j] = (_exp(w) @ base_frame[j], x[f0 + 3:f0 + 6], left_jacobian(w))
        return cams, frames

    def rebase(x):
        """Move the base rotations to ``x``'s and return ``x`` with every rotation parameter at 0."""
        cams, frames = poses_of(x)
        x = x.copy()
        for c in range(n_cam):
            if pose_cols[c] >= 0:
                base_cam[c] = cams[c][0]
                x[pose_cols[c]:pose_cols[c] + 3] = 0.0
        for j, (R, _, _) in frames.items():
            base_frame[j] = R
            x[frame_cols[j]:frame_cols[j] + 3] = 0.0
        return x

    def evaluate(x, want_jac: bool):
        cams, frames = poses_of(x)
        res = []
        blocks = []
        for k, ob in enumerate(observations):
            c, j = ob.camera, ob.frame
            Rc, tc, Jlc = cams[c]
            Rf, tf, Jlf = frames[j]
            R3 = Rc @ Rf
            t3 = Rc @ tf + tc
            intr = intrinsics_of(x, c)
            px, Jp, Ji = project_with_jacobian(cameras[c].model, objs[k], cv2.Rodrigues(R3)[0].ravel(), t3, intr)
            res.append((px - pix[k]).ravel())
            if not want_jac:
                continue
            n = len(objs[k])
            Jt = Jp[:, 3:6].reshape(n, 2, 3)  # d(pixel)/d(point in the camera frame) = d(pixel)/d(t)
            XR = objs[k] @ Rf.T  # the points turned into the reference frame, before the frame's translation
            ic = intr_cols[c]
            Ji = Ji[:, :len(ic)].copy()
            if tied[c]:
                Ji[:, 1] += ratio[c] * Ji[:, 0]
            order_cols = [(ic[q], Ji[:, q]) for q in range(len(ic)) if ic[q] >= 0]
            if pose_cols[c] >= 0:  # X_cam = exp(w_c) Rc X_ref + t_c: d/d(w_c) = -[Rc X_ref]x J_l(w_c)
                Jw = -np.einsum("nij,njk->nik", Jt, _skews((XR + tf) @ Rc.T)).reshape(2 * n, 3) @ Jlc
                Jtc = Jt.reshape(2 * n, 3)
                order_cols += [(pose_cols[c] + q, Jw[:, q]) for q in range(3)]
                order_cols += [(pose_cols[c] + 3 + q, Jtc[:, q]) for q in range(3)]
            JtR = np.einsum("nij,jk->nik", Jt, Rc)  # X_cam = Rc (exp(w_f) Rf X + t_f) + t_c
            Jw = -np.einsum("nij,njk->nik", JtR, _skews(XR)).reshape(2 * n, 3) @ Jlf
            Jtf = JtR.reshape(2 * n, 3)
            order_cols += [(frame_cols[j] + q, Jw[:, q]) for q in range(3)]
            order_cols += [(frame_cols[j] + 3 + q, Jtf[:, q]) for q in range(3)]
            order_cols.sort(key=lambda t: t[0])
            parts = np.column_stack([v for _, v in order_cols])  # (2N, deps) in column order
            blocks.append(parts.ravel())  # row-major: matches the pattern's lexsorted order
        r = np.concatenate(res)
        if not want_jac:
            return r
        return r, np.concatenate(blocks)

    def fun(x):
        r = evaluate(x, False)
        return np.where(np.isfinite(r), r, 1e6)

    def jac(x):
        _, data = evaluate(x, True)
        return csr_matrix((np.where(np.isfinite(data), data, 0.0), cols_nz, indptr), shape=(n_res, n_par))

    converged = True
    x = x0
    if solve and max_iterations > 0:
        try:
            sol = least_squares(fun, x0, jac=jac, method="trf", x_scale="jac", ftol=1e-5, xtol=1e-9, gtol=1e-9,
                                max_nfev=max_iterations, tr_solver="lsmr")
        except (ValueError, np.linalg.LinAlgError, cv2.error) as exc:
            raise CalibrationError(f"the joint solve failed: {exc}") from None
        x, converged = sol.x, bool(sol.success)
    # polish: Levenberg–Marquardt steps on the exact normal equations, each rotation re-based on its
    # estimate. LSMR's inexact sub-problems bring least_squares near the minimum in a few iterations
    # and then crawl; these finish it.
    x = rebase(x)
    r, J = fun(x), jac(x)
    cost = float(r @ r)
    lam = 1e-6
    for _ in range(30 if solve else 0):
        A = (J.T @ J).toarray()
        g = J.T @ r
        diag = np.maximum(np.diag(A), 1e-12)
        try:
            step = np.linalg.solve(A + lam * np.diag(diag), -g)
        except np.linalg.LinAlgError:
            lam *= 10
            continue
        trial = fun(x + step)
        new_cost = float(trial @ trial)
        if new_cost < cost:
            done = cost - new_cost <= 1e-10 * cost
            x, r, cost = rebase(x + step), trial, new_cost
            J = jac(x)
            lam = max(lam / 10, 1e-12)
            if done:
                break
        else:
            lam *= 10
            if lam > 1e6:
                break
    ssr = float(r @ r)
    if not math.isfinite(ssr):
        raise CalibrationError("the joint solve diverged (non-finite residuals)")
    A = (J.T @ J).toarray()
    dof = max(n_res - n_par, 1)
    sigma2 = ssr / dof
    try:
        cov = np.linalg.inv(A) * sigma2
    except np.linalg.LinAlgError:
        cov = np.linalg.pinv(A) * sigma2
    cams_out = tuple(camera_from_vector(cameras[c], intrinsics_of(x, c)) for c in range(n_cam))
    cam_poses, frame_poses = poses_of(x)  # x is re-based: every rotation parameter is 0
    poses_out = tuple(Pose(R, t) if pose_cols[c] >= 0 else cam_from_ref[c] for c, (R, t, _) in enumerate(cam_poses))
    frames_out = tuple(Pose(frame_poses[j][0], frame_poses[j][1]) if j in frame_poses else None
                       for j in range(n_frames))
    residuals, start = [], 0
    for ob in observations:
        m = len(ob.points_m)
        residuals.append(-r[start:start + 2 * m].reshape(m, 2))  # detected minus predicted
        start += 2 * m
    return BundleResult(
        cameras=cams_out, cam_from_ref=poses_out, ref_from_frame=frames_out, residuals_px=tuple(residuals),
        rms_px=math.sqrt(2 * ssr / n_res), sigma_px=math.sqrt(sigma2), covariance=cov,
        intrinsic_columns=tuple(intr_cols), pose_columns=tuple(pose_cols), frame_columns=tuple(frame_cols),
        n_parameters=n_par, n_residuals=n_res, converged=converged)
