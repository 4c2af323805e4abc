"""The joint Levenberg–Marquardt of a stereo rig (used for fisheye rigs, whose OpenCV solver fails
on real sets): projections with analytic Jacobians and the sparse bundle over rig and board poses.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, overload

import cv2
import numpy as np

from epipolar.core.camera import CameraModel, LensModel
from epipolar.core.errors import CalibrationError
from epipolar.core.geometry import Pose

__all__ = [
    "bundle_adjust_rig", "camera_from_vector", "compose_jacobian", "intrinsics_vector", "n_intrinsics",
    "pose_vector", "project_with_jacobian", "StereoSolve", "vector_pose",
]


def n_intrinsics(model: LensModel) -> int:
    return 4 + model.n_dist


def project_with_jacobian(model: LensModel, obj: np.ndarray, rvec: np.ndarray, tvec: np.ndarray,
                          intr: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixels (N, 2) and Jacobians: (2N, 6) wrt [rvec, tvec] and (2N, 4+n) wrt [fx fy cx cy dist]."""
    K = np.array([[intr[0], 0.0, intr[2]], [0.0, intr[1], intr[3]], [0.0, 0.0, 1.0]])
    dist = intr[4:]
    if model is LensModel.FISHEYE:
        px, J = cv2.fisheye.projectPoints(obj.reshape(-1, 1, 3), rvec.reshape(3, 1), tvec.reshape(3, 1), K,
                                          dist.reshape(4, 1))
        return px.reshape(-1, 2), J[:, 8:14], J[:, :8]  # columns f(2) c(2) k(4) om(3) T(3) alpha
    px, J = cv2.projectPoints(obj.reshape(-1, 1, 3), rvec.reshape(3, 1), tvec.reshape(3, 1), K, dist)
    return px.reshape(-1, 2), J[:, :6], J[:, 6:10 + len(dist)]


def intrinsics_vector(camera: CameraModel) -> np.ndarray:
    return np.concatenate([[camera.fx, camera.fy, camera.cx, camera.cy], camera.dist])


def camera_from_vector(template: CameraModel, intr: np.ndarray) -> CameraModel:
    K = np.array([[intr[0], 0.0, intr[2]], [0.0, intr[1], intr[3]], [0.0, 0.0, 1.0]])
    return CameraModel(template.image_size, template.model, K, intr[4:].copy(), image_circle=template.image_circle)


def pose_vector(pose: Pose) -> np.ndarray:
    return np.concatenate([pose.rvec, pose.t])


def vector_pose(v: np.ndarray) -> Pose:
    return Pose.from_rvec_tvec(v[:3], v[3:6])


def compose_jacobian(board_vec: np.ndarray, rig_vec: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``right_from_board = rig @ left_from_board`` as a 6-vector, and its 6x6 Jacobians."""
    r3, t3, dr3dr1, dr3dt1, dr3dr2, dr3dt2, dt3dr1, dt3dt1, dt3dr2, dt3dt2 = cv2.composeRT(
        board_vec[:3].reshape(3, 1), board_vec[3:].reshape(3, 1), rig_vec[:3].reshape(3, 1), rig_vec[3:].reshape(3, 1))
    d_board = np.block([[dr3dr1, dr3dt1], [dt3dr1, dt3dt1]])
    d_rig = np.block([[dr3dr2, dr3dt2], [dt3dr2, dt3dt2]])
    return np.concatenate([r3.ravel(), t3.ravel()]), d_board, d_rig


@dataclass
class StereoSolve:
    left: CameraModel
    right: CameraModel
    right_from_left: Pose
    left_from_board: list[Pose]


def bundle_adjust_rig(model: LensModel, objs: Sequence[np.ndarray], lpx: Sequence[np.ndarray],
                      rpx: Sequence[np.ndarray], left: CameraModel, right: CameraModel, rig: Pose,
            poses: Sequence[Pose | None], *, free_left: np.ndarray, free_right: np.ndarray, same_focal: bool,
            solve_rig: bool = True) -> StereoSolve:
    """Joint Levenberg–Marquardt over intrinsics, rig pose and board poses (pixel residuals).

    Used for fisheye rigs, where ``cv2.fisheye.stereoCalibrate`` (OpenCV 5.1) needs the same
    number of points in every pair, asserts on any residual above 50 px, and fails on the
    fisheye test set ("total number of matrix elements is not divisible by the new number
    of rows") as soon as its pair 20 is included; also used to pose boards with a fixed rig.
    The board poses are eliminated with the Schur complement, so each iteration costs a
    few small solves. ``free_left``/``free_right`` mask [fx fy cx cy dist...];
    ``same_focal`` ties the right camera's fx, fy to the left's.
    """
    n_int = n_intrinsics(model)
    n = len(objs)
    # column of each global parameter (intrinsics, then rig), -1 where fixed
    col_left = np.full(n_int, -1)
    col_left[free_left] = np.arange(int(free_left.sum()))
    k = int(free_left.sum())
    fr = free_right.copy()
    if same_focal:
        fr[:2] = False
    col_right = np.full(n_int, -1)
    col_right[fr] = k + np.arange(int(fr.sum()))
    if same_focal:
        col_right[:2] = col_left[:2]
    k += int(fr.sum())
    col_rig = k
    n_glob = k + (6 if solve_rig else 0)
    il0, ir0 = intrinsics_vector(left), intrinsics_vector(right)
    if same_focal:
        ir0[:2] = il0[:2]
    rig0 = pose_vector(rig)
    g = np.zeros(n_glob)
    g[col_left[col_left >= 0]] = il0[col_left >= 0]
    g[col_right[fr]] = ir0[fr]
    if solve_rig:
        g[col_rig:col_rig + 6] = rig0
    if any(q is None for q in poses):
        raise CalibrationError("the board pose of a pair could not be found (solvePnP failed): drop that pair")
    p = np.array([pose_vector(q) for q in poses if q is not None]).reshape(n, 6)

    def unpack(g: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        il, ir = il0.copy(), ir0.copy()
        il[col_left >= 0] = g[col_left[col_left >= 0]]
        ir[col_right >= 0] = g[col_right[col_right >= 0]]
        return il, ir, (g[col_rig:col_rig + 6] if solve_rig else rig0)

    @overload
    def pair(i: int, il: np.ndarray, ir: np.ndarray, rv: np.ndarray, pv: np.ndarray,
             jac: Literal[False]) -> np.ndarray: ...
    @overload
    def pair(i: int, il: np.ndarray, ir: np.ndarray, rv: np.ndarray, pv: np.ndarray,
             jac: Literal[True]) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...
    def pair(i: int, il: np.ndarray, ir: np.ndarray, rv: np.ndarray, pv: np.ndarray,
             jac: bool) -> np.ndarray | tuple[np.ndarray, np.ndarray, np.ndarray]:
        px_l, Jp_l, Ji_l = project_with_jacobian(model, objs[i], pv[:3], pv[3:], il)
        rvec_r, d_board, d_rig = compose_jacobian(pv, rv)
        px_r, Jp_r, Ji_r = project_with_jacobian(model, objs[i], rvec_r[:3], rvec_r[3:], ir)
        r = np.concatenate([(px_l - lpx[i]).ravel(), (px_r - rpx[i]).ravel()])
        if not jac:
            return r
        m = 2 * len(objs[i])
        Jg = np.zeros((2 * m, n_glob))
        for j in range(n_int):
            if col_left[j] >= 0:
                Jg[:m, col_left[j]] += Ji_l[:, j]
            if col_right[j] >= 0:
                Jg[m:, col_right[j]] += Ji_r[:, j]
        if solve_rig:
            Jg[m:, col_rig:col_rig + 6] = Jp_r @ d_rig
        Jl = np.vstack([Jp_l, Jp_r @ d_board])
        return r, Jg, Jl

    def cost(g: np.ndarray, p: np.ndarray) -> float:
        il, ir, rv = unpack(g)
        return sum(float(np.sum(pair(i, il, ir, rv, p[i], False) ** 2)) for i in range(n))

    lam = 1e-3
    current = cost(g, p)
    for _ in range(200):
        il, ir, rv = unpack(g)
        A = np.zeros((n_glob, n_glob))
        a = np.zeros(n_glob)
        Bs, Cs, cs = [], [], []
        for i in range(n):
            r, Jg, Jl = pair(i, il, ir, rv, p[i], True)
            A += Jg.T @ Jg
            a -= Jg.T @ r
            Bs.append(Jg.T @ Jl)
            Cs.append(Jl.T @ Jl)
            cs.append(-Jl.T @ r)
        improved = False
        while lam < 1e12:
            damp_A = A + lam * np.diag(np.maximum(np.diag(A), 1e-12))
            S, s = damp_A.copy(), a.copy()
            Cinv = []
            for B, C, c in zip(Bs, Cs, cs):
                Ci = np.linalg.inv(C + lam * np.diag(np.maximum(np.diag(C), 1e-12)))
                Cinv.append(Ci)
                S -= B @ Ci @ B.T
                s -= B @ Ci @ c
            try:
                dg = np.linalg.solve(S, s) if n_glob else np.zeros(0)
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            dp = np.array([Ci @ (c - B.T @ dg) for B, Ci, c in zip(Bs, Cinv, cs)]).reshape(n, 6)
            trial = cost(g + dg, p + dp)
            if np.isfinite(trial) and trial < current:
                gain = current - trial
                g, p, current = g + dg, p + dp, trial
                lam = max(lam / 10, 1e-12)
                improved = True
                break
            lam *= 10
        if not improved or gain <= 1e-12 * max(current, 1e-300):
            break
    il, ir, rv = unpack(g)
    return StereoSolve(camera_from_vector(left, il), camera_from_vector(right, ir), vector_pose(rv), [vector_pose(q) for q in p])
