"""What each board view tells a camera's calibration, view by view: the information it adds, what
is lost without it, and what a view not yet taken would add.

This is the projection covariance of :mod:`epipolar.calibration.uncertainty` (the same
linearisation, the same mean-of-boards frame; docs/conventions.md, "Projection uncertainty")
kept as a sum over views instead of one solve, so that a view can be added or taken out in
closed form:

- the intrinsics' information is ``S = Σ_i (A_i - B_i C_i⁻¹ B_iᵀ)``, each view's own pose
  eliminated by its Schur complement (``A = J_θᵀJ_θ``, ``B = J_θᵀJ_ε``, ``C = J_εᵀJ_ε``, with
  ``ε = (ω, τ)`` the small motion of that view's board);
- the boards' frame is the mean of their motions, which needs ``Σ B_i C_i⁻¹`` and ``Σ C_i⁻¹``.

So guided capture can score hundreds of candidate board poses (:meth:`CalibrationInformation.
score_poses`, batched) and a report can say how much each view matters (:func:`view_influence`:
how much the worst projection σ grows without it). The corner noise is held at the
calibration's own; everything is linearised at its solution.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from epipolar.calibration.types import MonoCalibration, VerdictThresholds, ViewResult
from epipolar.calibration.uncertainty import free_parameters, projection_jacobian, view_jacobian
from epipolar.calibration.uncertainty_types import DEFAULT_CELLS, UseRegion, cell_centres
from epipolar.calibration.view_groups import same_pose_groups
from epipolar.core.camera import CameraModel
from epipolar.core.errors import CalibrationError, InputError
from epipolar.core.geometry import Pose
from epipolar.targets.board import Board
from epipolar.targets.points3d import PointTarget

if TYPE_CHECKING:
    from epipolar.calibration.stereo_types import StereoCalibration

__all__ = ["CalibrationInformation", "MapJacobian", "ViewInfluence", "equilibrated_inverse", "pair_influence",
           "view_influence"]


def _reparametrisation(camera: CameraModel, free: np.ndarray | None, fix_aspect: bool) -> np.ndarray:
    """(n_int, n_free): the intrinsics as a linear function of the parameters the solver moved."""
    n_int = 4 + camera.model.n_dist
    free = np.ones(n_int, dtype=bool) if free is None else np.asarray(free, dtype=bool).reshape(-1).copy()
    if free.shape != (n_int,):
        raise InputError(f"free: expected {n_int} flags for the {camera.model} model, got {free.size}")
    if fix_aspect:
        free[0] = False
    cols = np.nonzero(free)[0]
    P = np.zeros((n_int, len(cols)))
    P[cols, np.arange(len(cols))] = 1.0
    if fix_aspect:
        P[0] = P[1] * camera.fx / camera.fy
    return P


def equilibrated_inverse(M: np.ndarray) -> np.ndarray:
    """Inverse of (..., n, n) symmetric positive matrices, scales equilibrated; inf where singular or not finite."""
    n = M.shape[-1]
    flat = M.reshape(-1, n, n)
    out = np.full_like(flat, np.inf)
    ok = np.all(np.isfinite(flat.reshape(len(flat), -1)), axis=1)
    if ok.any():
        Mk = flat[ok]
        d = np.sqrt(np.clip(np.diagonal(Mk, axis1=-2, axis2=-1), 1e-300, None))
        scale = d[:, :, None] * d[:, None, :]
        Mn = Mk / scale
        good = np.linalg.cond(Mn) < 1e13
        res = np.full_like(Mk, np.inf)
        if good.any():
            res[good] = np.linalg.inv(Mn[good]) / scale[good]
        out[ok] = res
    return out.reshape(M.shape)


@dataclass(frozen=True)
class MapJacobian:
    """The sensitivity of the projection at a grid of cells over the image (``projection_jacobian``),
    split for the information algebra.

    Attributes
    ----------
    theta : (M, 2, n_free) ndarray
        d pixel / d free intrinsics, at the cells the lens sees.
    frame : (M, 2, 6) ndarray
        d pixel / d boards' frame motion (ω, τ); τ's columns 0 at infinity.
    cells : (M,) int ndarray
        Flat index (row-major) of each cell in the full grid.
    shape : (int, int)
        (rows, columns) of the full grid.
    distance_m : float or None
    """

    theta: np.ndarray
    frame: np.ndarray
    cells: np.ndarray
    shape: tuple[int, int]
    distance_m: float | None


@dataclass(frozen=True)
class _Parts:
    A: np.ndarray  # (..., nf, nf)
    B: np.ndarray  # (..., nf, 6)
    C_inv: np.ndarray  # (..., 6, 6)


class CalibrationInformation:
    """The information of a set of board views about one camera, linearised at a solution.

    Parameters
    ----------
    camera : CameraModel
        The solution the views are linearised at.
    objs : sequence of (N_i, 3) ndarray
        Board points of each view, metres.
    poses : sequence of Pose
        ``cam_from_board`` of each view.
    noise_px : float
        Corner noise, one standard deviation per axis (the calibration's own).
    free : (4 + n_dist,) bool array_like, optional
        Intrinsics the solver estimated (default: all).
    fix_aspect : bool

    Raises
    ------
    InputError
        Mismatched lengths, a noise that is not positive.
    """

    def __init__(self, camera: CameraModel, objs: Sequence[np.ndarray], poses: Sequence[Pose], *, noise_px: float,
                 free: np.ndarray | None = None, fix_aspect: bool = False) -> None:
        if len(objs) != len(poses):
            raise InputError(f"objs and poses: expected one of each per view, got {len(objs)} and {len(poses)}")
        if not (math.isfinite(noise_px) and noise_px > 0):
            raise InputError(f"noise_px: expected a positive number, got {noise_px!r}")
        self.camera = camera
        self.noise_px = float(noise_px)
        self.P = _reparametrisation(camera, free, fix_aspect)
        parts = [self._parts(np.asarray(o, dtype=np.float64).reshape(-1, 3), p) for o, p in zip(objs, poses)]
        nf = self.P.shape[1]
        self._A = np.array([p.A for p in parts]).reshape(-1, nf, nf)
        self._B = np.array([p.B for p in parts]).reshape(-1, nf, 6)
        self._Ci = np.array([p.C_inv for p in parts]).reshape(-1, 6, 6)
        self._reduced = self._A - self._B @ self._Ci @ np.swapaxes(self._B, 1, 2)

    @classmethod
    def of(cls, calibration: MonoCalibration) -> CalibrationInformation:
        """The information of a calibration's used views (its corners, poses and noise).

        Raises
        ------
        InputError
            A calibration without a projection covariance (fewer than three board poses, or
            imported), or without its views' poses.
        """
        cov = calibration.camera.covariance
        if cov is None:
            raise InputError("the calibration carries no projection covariance (fewer than three board poses, or "
                             "an imported camera): its views' information is unknown")
        views, groups = _posed_views(calibration)
        if not views:
            raise InputError("the calibration record holds no used view with its pose")
        first = np.unique(groups, return_index=True)[1]  # a board pose seen k times counts once, as in the solve
        objs, poses = [], []
        for k in first:
            v = views[k]
            assert v.ids is not None and v.cam_from_board is not None  # _posed_views keeps those
            keep = np.ones(len(v.ids), dtype=bool) if v.inlier is None else np.asarray(v.inlier, dtype=bool)
            objs.append(_board_points(calibration.board, np.asarray(v.ids)[keep]))
            poses.append(v.cam_from_board)
        free, fix_aspect = free_parameters(calibration)
        return cls(calibration.camera, objs, poses, noise_px=cov.noise_px, free=free, fix_aspect=fix_aspect)

    # pieces
    def _parts(self, obj: np.ndarray, pose: Pose) -> _Parts:
        _, J_int, J_left = view_jacobian(self.camera, obj, pose)
        Jf = J_int @ self.P
        C = J_left.T @ J_left
        return _Parts(Jf.T @ Jf, Jf.T @ J_left, equilibrated_inverse(C))

    def _parts_many(self, obj: np.ndarray, poses: Sequence[Pose]) -> _Parts:
        """The pieces of many views of the same points (one per pose), batched."""
        Jfs, Jls = [], []
        for pose in poses:
            _, J_int, J_left = view_jacobian(self.camera, obj, pose)
            Jfs.append(J_int @ self.P)
            Jls.append(J_left)
        Jf, Jl = np.array(Jfs), np.array(Jls)
        JfT = np.swapaxes(Jf, 1, 2)
        return _Parts(JfT @ Jf, JfT @ Jl, equilibrated_inverse(np.swapaxes(Jl, 1, 2) @ Jl))

    @property
    def n_views(self) -> int:
        return len(self._A)

    @property
    def n_free(self) -> int:
        return self.P.shape[1]

    def _sums(self, keep: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        sel = slice(None) if keep is None else keep
        S = self._reduced[sel].sum(axis=0)
        Q = (self._B[sel] @ self._Ci[sel]).sum(axis=0)
        E = self._Ci[sel].sum(axis=0)
        n = self.n_views if keep is None else int(np.count_nonzero(keep))
        return S, Q, E, n

    def map_jacobian(self, *, cells: tuple[int, int] = DEFAULT_CELLS, distance_m: float | None = None) -> MapJacobian:
        """The projection's sensitivity at the centres of a grid of cells (as the camera file's map)."""
        size = self.camera.image_size
        x, y = cell_centres(size, cells)
        gx, gy = np.meshgrid(x, y)
        q = np.column_stack([gx.ravel(), gy.ravel()])
        J, ok = projection_jacobian(self.camera, q, distance_m=distance_m)
        if self.camera.image_circle is not None:  # the cells the lens lights, as the map's figures
            ok &= self.camera.image_circle.contains(q)
        n_int = self.P.shape[0]
        J = J[ok]
        return MapJacobian(theta=J[:, :, :n_int] @ self.P, frame=J[:, :, n_int:], cells=np.flatnonzero(ok),
                           shape=(cells[1], cells[0]), distance_m=distance_m)

    def pixel_jacobian(self, pixels: np.ndarray, *, distance_m: float | None = None) -> MapJacobian:
        """:meth:`map_jacobian` at any pixels (cells: their indices; NaN-free rows only)."""
        J, ok = projection_jacobian(self.camera, np.asarray(pixels, dtype=np.float64).reshape(-1, 2),
                                    distance_m=distance_m)
        n_int = self.P.shape[0]
        return MapJacobian(theta=J[ok][:, :, :n_int] @ self.P, frame=J[ok][:, :, n_int:], cells=np.flatnonzero(ok),
                           shape=(1, len(J)), distance_m=distance_m)

    # figures
    @staticmethod
    def _map_sigma(mj: MapJacobian, tt: np.ndarray, Q: np.ndarray, E: np.ndarray, sigma2: float) -> np.ndarray:
        """Worst-direction σ at each cell, for (K, ...) stacks of (tt, Q, E): (K, M).

        ``Cov(q) = G tt Gᵀ + σ² J_ε E J_εᵀ`` with ``G = J_θ - J_ε Qᵀ`` (the frame's motion is
        ``-Qᵀ δθ`` plus its own noise).
        """
        G = mj.theta[None] - np.einsum("mie,ked->kmid", mj.frame, np.swapaxes(Q, 1, 2))  # (K, M, 2, nf)
        K, M = G.shape[:2]
        Gf = G.reshape(K, 2 * M, -1)
        GT = Gf @ tt  # (K, 2M, nf)
        GT = GT.reshape(K, M, 2, -1)
        F = mj.frame.reshape(-1, 6)
        FE = (F[None] @ E).reshape(K, M, 2, 6)
        c00 = np.sum(GT[:, :, 0] * G[:, :, 0], axis=2) + sigma2 * np.sum(FE[:, :, 0] * mj.frame[None, :, 0], axis=2)
        c11 = np.sum(GT[:, :, 1] * G[:, :, 1], axis=2) + sigma2 * np.sum(FE[:, :, 1] * mj.frame[None, :, 1], axis=2)
        c01 = np.sum(GT[:, :, 0] * G[:, :, 1], axis=2) + sigma2 * np.sum(FE[:, :, 0] * mj.frame[None, :, 1], axis=2)
        out = np.sqrt(np.clip((c00 + c11) / 2 + np.sqrt((c00 - c11) ** 2 / 4 + c01 * c01), 0.0, None))
        return np.where(np.isfinite(out), out, np.inf)

    def _figures(self, S: np.ndarray, Q: np.ndarray, E: np.ndarray, n: np.ndarray | int,
                 mj: MapJacobian | None) -> tuple[np.ndarray, np.ndarray | None]:
        """(K, n_int) intrinsics std and (K, M) map σ from stacks of sums."""
        sigma2 = self.noise_px ** 2
        n_arr = np.asarray(n, dtype=np.float64).reshape(-1, 1, 1)
        tt = sigma2 * equilibrated_inverse(S)
        std = np.sqrt(np.clip(np.einsum("ip,kpq,iq->ki", self.P, tt, self.P), 0.0, None))
        std = np.where(np.isfinite(std), std, np.inf)
        if mj is None:
            return std, None
        Qn, En = Q / n_arr, E / n_arr ** 2
        finite = (np.all(np.isfinite(tt.reshape(len(tt), -1)), axis=1) & np.all(np.isfinite(Qn.reshape(len(Qn), -1)), axis=1)
                  & np.all(np.isfinite(En.reshape(len(En), -1)), axis=1))
        keep = finite[:, None, None]
        sig = self._map_sigma(mj, np.where(keep, tt, 0.0), np.where(keep, Qn, 0.0), np.where(keep, En, 0.0), sigma2)
        sig[~finite] = np.inf
        return std, sig

    def figures(self, *, mj: MapJacobian | None = None, exclude: Sequence[int] = ()) -> tuple[np.ndarray, np.ndarray | None]:
        """The intrinsics' std (n_int,) and the map σ (M,) of these views, less ``exclude`` (indices)."""
        keep = np.ones(self.n_views, dtype=bool)
        keep[list(exclude)] = False
        S, Q, E, n = self._sums(keep)
        std, sig = self._figures(S[None], Q[None], E[None], n, mj)
        return std[0], None if sig is None else sig[0]

    def score_poses(self, obj: np.ndarray, poses: Sequence[Pose], *, mj: MapJacobian | None = None,
                    chunk: int = 128) -> tuple[np.ndarray, np.ndarray | None]:
        """The figures after adding one view of the points ``obj`` at each pose (each alone).

        Parameters
        ----------
        obj : (N, 3) ndarray
            Board points seen in every candidate view, metres.
        poses : sequence of Pose
            Candidate ``cam_from_board`` poses.
        mj : MapJacobian, optional
            Where the projection σ is wanted (None: intrinsics only).
        chunk : int
            Candidates per batch (bounded memory).

        Returns
        -------
        std : (K, n_int) ndarray
        sigma : (K, M) ndarray or None
        """
        obj = np.asarray(obj, dtype=np.float64).reshape(-1, 3)
        S0, Q0, E0, n0 = self._sums()
        stds, sigs = [], []
        for start in range(0, len(poses), chunk):
            part = self._parts_many(obj, poses[start : start + chunk])
            S = S0[None] + part.A - part.B @ part.C_inv @ np.swapaxes(part.B, 1, 2)
            std, sig = self._figures(S, Q0[None] + part.B @ part.C_inv, E0[None] + part.C_inv, n0 + 1, mj)
            stds.append(std)
            if sig is not None:
                sigs.append(sig)
        if not stds:
            n_int = self.P.shape[0]
            return np.zeros((0, n_int)), (np.zeros((0, 0)) if mj is not None else None)
        return np.concatenate(stds), (np.concatenate(sigs) if mj is not None else None)

    def with_views(self, obj: np.ndarray, poses: Sequence[Pose]) -> CalibrationInformation:
        """These views and more (the same camera and noise), as a new value."""
        new = object.__new__(CalibrationInformation)
        new.camera, new.noise_px, new.P = self.camera, self.noise_px, self.P
        if not len(poses):
            new._A, new._B, new._Ci, new._reduced = self._A, self._B, self._Ci, self._reduced
            return new
        part = self._parts_many(np.asarray(obj, dtype=np.float64).reshape(-1, 3), poses)
        new._A = np.concatenate([self._A, part.A])
        new._B = np.concatenate([self._B, part.B])
        new._Ci = np.concatenate([self._Ci, part.C_inv])
        new._reduced = new._A - new._B @ new._Ci @ np.swapaxes(new._B, 1, 2)
        return new


def _posed_views(calibration: MonoCalibration) -> tuple[list[ViewResult], np.ndarray]:
    """The used views with their corners and poses, and a group label per view (one per board pose)."""
    views = [v for v in calibration.used_views
             if v.cam_from_board is not None and v.ids is not None and v.corners_px is not None]
    if not views:
        return [], np.zeros(0, dtype=int)
    tol = VerdictThresholds().same_pose_px  # the rule the solve used
    groups = same_pose_groups([np.asarray(v.corners_px) for v in views], [np.asarray(v.ids) for v in views],
                              tolerance_px=tol)
    return views, groups


def _board_points(board: Board | PointTarget, ids: np.ndarray) -> np.ndarray:
    rows = board.rows_of(ids) if isinstance(board, PointTarget) else ids
    return board.points_board[rows]


@dataclass(frozen=True)
class ViewInfluence:
    """How much one used view matters to a calibration.

    Attributes
    ----------
    name : str
    rms_px : float or None
        The view's reprojection RMS.
    worst_px : float
        The calibration's worst projection σ (its map's cells and corners) with every used view.
    worst_without_px : float
        The same without this view (inf when the rest do not determine the camera).
    """

    name: str
    rms_px: float | None
    worst_px: float
    worst_without_px: float

    @property
    def growth(self) -> float:
        """``worst_without / worst``: 1.0 for a view that adds nothing the others do not."""
        return self.worst_without_px / self.worst_px if self.worst_px > 0 else math.inf

    def to_dict(self) -> dict:
        return {"file": self.name, "rms_px": self.rms_px, "worst_px": _finite(self.worst_px),
                "worst_without_px": _finite(self.worst_without_px), "growth": _finite(self.growth)}


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _map_distance(calibration: MonoCalibration) -> float | None:
    return None if calibration.uncertainty is None else calibration.uncertainty.distance_m


def _worst_points(calibration: MonoCalibration) -> np.ndarray:
    """(M, 2) pixels over which the calibration's map takes its worst σ: the cells and the four corners of its
    use region (the whole image by default), as :func:`~epipolar.calibration.uncertainty.uncertainty_map` does."""
    size = calibration.camera.image_size
    region = None if calibration.uncertainty is None else calibration.uncertainty.region
    use = UseRegion.whole(size) if region is None else region
    x, y = cell_centres(size, DEFAULT_CELLS) if region is None else use.grid(DEFAULT_CELLS)
    gx, gy = np.meshgrid(x, y)
    return np.vstack([np.column_stack([gx.ravel(), gy.ravel()]), use.corners_px])


def view_influence(calibration: MonoCalibration) -> tuple[ViewInfluence, ...]:
    """Each used view's residual and influence: how much the worst projection σ grows without it.

    The figure is the calibration's worst projection σ as its uncertainty map takes it (the
    16x12 cells and the four exact corners of the image, or of its use region, at its working
    distance: the worst σ the camera file and the verdict carry), recomputed with the view taken
    out of the information (noise held at the calibration's); a view whose loss doubles it is the
    one to keep, a view at 1.00x is one the others already cover, and the views to retake are
    those with a large RMS and little influence.

    Returns
    -------
    tuple of ViewInfluence
        One per used view with a pose, in the calibration's order; empty when the calibration
        carries no projection covariance.
    """
    try:
        info = CalibrationInformation.of(calibration)
    except InputError:
        return ()
    try:
        mj = info.pixel_jacobian(_worst_points(calibration), distance_m=_map_distance(calibration))
    except (InputError, CalibrationError):
        return ()
    if not len(mj.cells):
        return ()
    views, groups = _posed_views(calibration)
    _, sig = info.figures(mj=mj)
    assert sig is not None  # a map was asked for
    worst = float(np.max(sig))
    sizes = np.bincount(groups)
    out = []
    for v, g in zip(views, groups):
        if sizes[g] > 1:  # another view of the same board pose stays: nothing is lost
            out.append(ViewInfluence(v.name, v.rms_px, worst, worst))
            continue
        _, without = info.figures(mj=mj, exclude=[int(g)])
        assert without is not None
        out.append(ViewInfluence(v.name, v.rms_px, worst, float(np.max(without))))
    return tuple(out)


def pair_influence(calibration: StereoCalibration) -> list[tuple[float | None, float | None]]:
    """Per pair of a stereo calibration, the influence of its left and right views on each camera's own
    calibration (:func:`view_influence` of ``left_calibration`` and ``right_calibration``: how much that
    camera's worst projection σ grows without the view); None where unknown (cameras given fixed, a
    view not used)."""
    sides = []
    for mono in (calibration.left_calibration, calibration.right_calibration):
        sides.append({v.name: v.growth for v in view_influence(mono)} if mono is not None else {})
    out = []
    for p in calibration.pairs:
        gl, gr = sides[0].get(p.left_name), sides[1].get(p.right_name)
        out.append((gl if gl is not None and math.isfinite(gl) else None,
                    gr if gr is not None and math.isfinite(gr) else None))
    return out
