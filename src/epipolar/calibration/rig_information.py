"""What each board pair tells a stereo rig's calibration about depth, and what a pair not yet taken
would add: the rig's information kept as a sum over pairs (as :mod:`~epipolar.calibration.information`
does for one camera), and the depth σ at a range that it implies.

The parameters are the two cameras' free intrinsics and the rig's pose ``right_from_left`` (a
small motion on its left, in the right camera's frame); each pair's board pose (a small motion
in the left camera's frame) is eliminated by its Schur complement. The depth figure is the one
the rig file's depth table gives: a point on the left camera's optical axis at the range, seen
at its two pixels, triangulated again with the perturbed calibration; its σ is
``sqrt(gᵀ σ² S⁻¹ g)`` with ``g`` the depth's gradient (central differences) and ``S`` the
information. Pinhole models; the corner noise is held at the solve's own.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import cv2
import numpy as np

from epipolar.calibration.information import equilibrated_inverse
from epipolar.calibration.mono import fisheye_flags
from epipolar.calibration.uncertainty import view_jacobian
from epipolar.core.camera import CameraModel
from epipolar.core.errors import CalibrationError, InputError
from epipolar.core.geometry import Pose
from epipolar.detection.types import Detection
from epipolar.targets.board import Board

__all__ = ["RigInformation", "RigSolve", "quick_rig_solve", "triangulated_depth_m"]


def triangulated_depth_m(left: CameraModel, right: CameraModel, right_from_left: Pose, left_px: np.ndarray,
                         right_px: np.ndarray) -> np.ndarray:
    """Depth (left camera z, metres) of the midpoint of the two rays through matching pixels."""
    a = left.unproject(np.asarray(left_px, dtype=np.float64).reshape(-1, 2))
    b = right.unproject(np.asarray(right_px, dtype=np.float64).reshape(-1, 2)) @ right_from_left.R  # left frame
    c = -right_from_left.R.T @ right_from_left.t  # the right camera's centre, left frame
    ab = np.sum(a * b, axis=1)
    den = 1.0 - ab ** 2
    ca, cb = a @ c, b @ c
    s = (ca - ab * cb) / np.where(np.abs(den) > 1e-15, den, np.nan)
    u = (ab * ca - cb) / np.where(np.abs(den) > 1e-15, den, np.nan)
    mid = 0.5 * (s[:, None] * a + (c + u[:, None] * b))
    return mid[:, 2]


class RigInformation:
    """The information of a set of board pairs about a pinhole rig, linearised at a solution.

    Parameters
    ----------
    left, right : CameraModel
    right_from_left : Pose
    objs : sequence of (N_i, 3) ndarray
        Board points seen in both views of each pair, metres.
    poses : sequence of Pose
        ``left_from_board`` of each pair.
    noise_px : float
        Corner noise, one standard deviation per axis.
    fisheye_terms : int
        For two fisheyes: the Kannala-Brandt terms free (k1..kN); the rest are held (no parameters).

    Raises
    ------
    InputError
        One fisheye and one pinhole camera, mismatched lengths or a noise that is not positive.
    """

    def __init__(self, left: CameraModel, right: CameraModel, right_from_left: Pose, objs: Sequence[np.ndarray],
                 poses: Sequence[Pose], *, noise_px: float, fisheye_terms: int = 4) -> None:
        if left.is_fisheye != right.is_fisheye:
            raise InputError("the rig's depth information needs both cameras fisheye, or both pinhole")
        if len(objs) != len(poses):
            raise InputError(f"objs and poses: expected one of each per pair, got {len(objs)} and {len(poses)}")
        if not (math.isfinite(noise_px) and noise_px > 0):
            raise InputError(f"noise_px: expected a positive number, got {noise_px!r}")
        self.left, self.right, self.right_from_left = left, right, right_from_left
        self.noise_px = float(noise_px)
        self.n_left, self.n_right = (4 + min(c.model.n_dist, fisheye_terms) if c.is_fisheye else 4 + c.model.n_dist
                                     for c in (left, right))
        parts = [self._parts(np.asarray(o, dtype=np.float64).reshape(-1, 3), p) for o, p in zip(objs, poses)]
        n = self.n_global
        self._S = np.zeros((n, n))
        for A, B, C in parts:
            self._S += A - B @ equilibrated_inverse(C) @ B.T

    @property
    def n_global(self) -> int:
        return self.n_left + self.n_right + 6

    def _parts(self, obj: np.ndarray, pose: Pose) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A, B, C of one pair (global parameters: left intrinsics, right intrinsics, rig motion)."""
        rl = self.right_from_left
        _, JLt, JLp = view_jacobian(self.left, obj, pose)
        right_pose = rl @ pose
        _, JRt, JRrl = view_jacobian(self.right, obj, right_pose)
        JRp = JRrl @ rl.adjoint()  # the pair's board motion in the left frame, seen in the right one
        nl, nr, m = self.n_left, self.n_right, len(obj)
        Jg = np.zeros((4 * m, self.n_global))
        Jg[: 2 * m, :nl] = JLt[:, :nl]
        Jg[2 * m :, nl : nl + nr] = JRt[:, :nr]
        Jg[2 * m :, nl + nr :] = JRrl
        Jp = np.vstack([JLp, JRp])
        return Jg.T @ Jg, Jg.T @ Jp, Jp.T @ Jp

    def _gradient(self, range_m: float) -> np.ndarray:
        """d depth / d global parameters for the point on the left optical axis at ``range_m``."""
        left, right, rl = self.left, self.right, self.right_from_left
        ray = left.unproject(np.array([[left.cx, left.cy]]))[0]
        point = ray / ray[2] * range_m
        ql = left.project(point[None])
        qr = right.project(rl.apply(point[None]))
        nl, nr = self.n_left, self.n_right
        theta0 = np.concatenate([[left.fx, left.fy, left.cx, left.cy], left.dist[: nl - 4],
                                 [right.fx, right.fy, right.cx, right.cy], right.dist[: nr - 4], np.zeros(6)])

        def depth(theta: np.ndarray) -> float:
            def cam(c: CameraModel, t: np.ndarray) -> CameraModel:
                K = np.array([[t[0], c.skew, t[2]], [0.0, t[1], t[3]], [0.0, 0.0, 1.0]])
                return replace(c, K=K, dist=np.concatenate([t[4:], c.dist[len(t) - 4 :]]), covariance=None)

            motion = theta[nl + nr :]
            R = cv2.Rodrigues(motion[:3].reshape(3, 1))[0]
            moved = Pose(R @ rl.R, R @ rl.t + motion[3:])
            return float(triangulated_depth_m(cam(left, theta[:nl]), cam(right, theta[nl : nl + nr]), moved, ql,
                                              qr)[0])

        grad = np.zeros(len(theta0))
        scale = np.abs(theta0) * 1e-6 + np.concatenate([np.full(nl + nr, 1e-7), np.full(6, 1e-8)])
        for k in range(len(theta0)):
            e = np.zeros(len(theta0))
            e[k] = scale[k]
            grad[k] = (depth(theta0 + e) - depth(theta0 - e)) / (2 * scale[k])
        return grad

    def depth_sigma_m(self, range_m: float) -> float:
        """σ of the depth at ``range_m`` on the left optical axis, from these pairs."""
        g = self._gradient(range_m)
        C = self.noise_px ** 2 * equilibrated_inverse(self._S[None])[0]
        v = float(g @ C @ g)
        return math.sqrt(v) if math.isfinite(v) and v >= 0 else math.inf

    def score_poses(self, obj: np.ndarray, poses: Sequence[Pose], range_m: float) -> np.ndarray:
        """The depth σ at ``range_m`` after adding one pair of the points ``obj`` at each ``left_from_board``."""
        obj = np.asarray(obj, dtype=np.float64).reshape(-1, 3)
        g = self._gradient(range_m)
        add = []
        for pose in poses:
            A, B, C = self._parts(obj, pose)
            add.append(A - B @ equilibrated_inverse(C) @ B.T)
        if not add:
            return np.zeros(0)
        S = self._S[None] + np.array(add)
        cov = self.noise_px ** 2 * equilibrated_inverse(S)
        v = np.einsum("i,kij,j->k", g, cov, g)
        return np.where(np.isfinite(v) & (v >= 0), np.sqrt(np.clip(v, 0, None)), np.inf)


@dataclass(frozen=True)
class RigSolve:
    """A running rig solve for planning: the two cameras, their pose, the pairs' poses and the information."""

    left: CameraModel
    right: CameraModel
    right_from_left: Pose
    poses: tuple[Pose, ...]
    rms_px: float
    information: RigInformation


def quick_rig_solve(left: Sequence[Detection], right: Sequence[Detection], board: Board, start_left: CameraModel,
                    start_right: CameraModel, start_right_from_left: Pose, *, fisheye_terms: int = 4) -> RigSolve:
    """One joint least-squares solve of a rig from a start (``cv2.stereoCalibrateExtended``, or
    ``cv2.fisheye.stereoCalibrate`` for two fisheyes, their Kannala-Brandt terms past
    ``fisheye_terms`` held at their start; intrinsics refined), with its information: what planning
    needs between full calibrations.

    Raises
    ------
    CalibrationError
        When OpenCV's solver fails or diverges.
    InputError
        Fewer than three pairs with the board in both views, or one fisheye and one pinhole camera.
    """
    if start_left.is_fisheye != start_right.is_fisheye:
        raise InputError("the running rig solve needs both cameras fisheye, or both pinhole")
    objs, il, ir = [], [], []
    for a, b in zip(left, right):
        if not (a.found and b.found):
            continue
        common = np.intersect1d(a.ids, b.ids)
        if len(common) < 6:
            continue
        pa = {int(i): p for i, p in zip(a.ids, a.corners_px)}
        pb = {int(i): p for i, p in zip(b.ids, b.corners_px)}
        objs.append(board.points_board[common].astype(np.float32))
        il.append(np.array([pa[int(i)] for i in common], dtype=np.float32))
        ir.append(np.array([pb[int(i)] for i in common], dtype=np.float32))
    if len(objs) < 3:
        raise InputError(f"need at least 3 pairs with the board in both views, got {len(objs)}")
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-10)
    R0 = start_right_from_left.R.copy()
    T0 = start_right_from_left.t.reshape(3, 1).copy()
    try:
        if start_left.is_fisheye:  # cv2.fisheye's own joint solve, as calibrate_stereo's fisheye path
            fout = cv2.fisheye.stereoCalibrate(
                [o.reshape(-1, 1, 3).astype(np.float64) for o in objs], [p.reshape(-1, 1, 2).astype(np.float64) for p in il],
                [p.reshape(-1, 1, 2).astype(np.float64) for p in ir], start_left.K.copy(),
                start_left.dist.reshape(4, 1).copy(), start_right.K.copy(), start_right.dist.reshape(4, 1).copy(),
                start_left.image_size.cv, R0, T0,
                flags=cv2.fisheye.CALIB_USE_INTRINSIC_GUESS | cv2.fisheye.CALIB_FIX_SKEW | fisheye_flags(fisheye_terms),
                criteria=crit)
            rms, K1, D1, K2, D2, R, T, rvecs, tvecs = fout[:9]
        else:
            out = cv2.stereoCalibrateExtended(objs, il, ir, start_left.K.copy(), start_left.dist.copy(),
                                              start_right.K.copy(), start_right.dist.copy(), start_left.image_size.cv,
                                              R0, T0, flags=cv2.CALIB_USE_INTRINSIC_GUESS | start_left.model.cv_flags,
                                              criteria=crit)
            rms, K1, D1, K2, D2, R, T = out[:7]
            rvecs, tvecs = out[9], out[10]
    except cv2.error as exc:
        raise CalibrationError(f"OpenCV could not solve the rig: {exc.err}") from None
    ok = all(np.all(np.isfinite(K)) and K[0, 0] > 0 and K[1, 1] > 0 for K in (K1, K2)) and math.isfinite(rms)
    if not ok or abs(math.log(K1[0, 0] / start_left.K[0, 0])) > 0.7:
        raise CalibrationError("the running rig solve diverged from its start")
    n_l, n_r = start_left.model.n_dist, start_right.model.n_dist
    lcam = CameraModel(start_left.image_size, start_left.model, K1, np.asarray(D1).reshape(-1)[:n_l],
                       image_circle=start_left.image_circle)
    rcam = CameraModel(start_right.image_size, start_right.model, K2, np.asarray(D2).reshape(-1)[:n_r],
                       image_circle=start_right.image_circle)
    rl = Pose(np.asarray(R, dtype=np.float64), np.asarray(T, dtype=np.float64).reshape(3))
    poses = tuple(Pose.from_rvec_tvec(r, t) for r, t in zip(rvecs, tvecs))
    ssr, n_obs = 0.0, 0
    for o, pl, pr, p in zip(objs, il, ir, poses):
        o64 = o.astype(np.float64)
        ssr += float(np.sum((pl - lcam.project(p.apply(o64))) ** 2) + np.sum((pr - rcam.project((rl @ p).apply(o64))) ** 2))
        n_obs += 2 * pl.size
    if start_left.is_fisheye:
        n_l, n_r = min(n_l, fisheye_terms), min(n_r, fisheye_terms)
    dof = max(n_obs - (4 + n_l) - (4 + n_r) - 6 - 6 * len(objs), 1)
    noise = math.sqrt(ssr / dof)
    if not (math.isfinite(noise) and noise > 0):
        raise CalibrationError("the running rig solve has no residuals to estimate the corner noise from")
    info = RigInformation(lcam, rcam, rl, [o.astype(np.float64) for o in objs], poses, noise_px=noise,
                          fisheye_terms=fisheye_terms)
    return RigSolve(lcam, rcam, rl, poses, float(rms), info)
