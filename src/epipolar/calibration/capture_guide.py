"""Where to hold the board next: the pose that most lowers the figure the user asked for.

Before a calibration exists, the :func:`~epipolar.calibration.capture_poses.start_sequence`
(facing the camera, tilted about each axis, two image corners) makes the first solve well
conditioned. From then on, after each solve, every holdable pose
(:func:`~epipolar.calibration.capture_poses.holdable_poses`: the whole image, three
distances, tilts up to 50° in eight directions) is scored by the figure of the ``--target``
that the calibration would have with that view added (its full covariance, intrinsics and
board poses together, :class:`~epipolar.calibration.information.CalibrationInformation`), and
the lowest wins: the projection σ over the named share of the image (at ``--distance`` when
given), the intrinsics' largest std, or the depth error at the range. Without a target the
95th percentile of the projection σ is aimed at.

A :class:`Suggestion` carries the pose, its ghost outline in the live image, its words, and
the figure now and after; :func:`ghost_matches` says whether a live board matches it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from epipolar.calibration.capture_poses import (
    HeldPose,
    board_quad,
    describe_move,
    guess_camera,
    holdable_poses,
    in_view,
    outline_px,
    quad_px,
    quads_px,
    start_sequence,
)
from epipolar.calibration.capture_rules import Target
from epipolar.calibration.information import CalibrationInformation
from epipolar.calibration.mono import estimated_intrinsics, fisheye_flags, pinhole_flags
from epipolar.calibration.rig_information import RigSolve
from epipolar.calibration.types import CalibrationOptions, MonoCalibration
from epipolar.core.camera import CameraModel, ImageSize, LensModel
from epipolar.core.errors import CalibrationError, InputError
from epipolar.core.geometry import Pose
from epipolar.detection.types import Detection
from epipolar.targets.board import Board

__all__ = ["DEFAULT_AIM", "MATCH_TILT_DEG", "MATCH_TOLERANCE", "Guide", "QuickSolve", "RigGuide", "Suggestion",
           "ghost_distance", "ghost_matches", "ghost_tilt_error_deg", "quick_solve"]

#: What guidance aims at when no target is given.
DEFAULT_AIM = Target(projection_px=0.2, image_fraction=0.95)

_START_VIEWS = 3  # views of the start sequence (facing, tilted about each axis) before planning on a solve

#: A live board matches the ghost when its four outer corners lie, on average, within this fraction
#: of the image diagonal of the ghost's: about twice what a hand holding still misses by (5 % of the
#: field across, 5 % of the distance, 5° of tilt), and near enough that the view carries nearly the
#: information the suggestion was chosen for ...
MATCH_TOLERANCE = 0.1

#: ... and its normal within this many degrees of the suggested pose's (three times the hand's 5°):
#: the tilt is what the view is for, and a facing board's outline is near a tilted one's.
MATCH_TILT_DEG = 15.0


@dataclass(frozen=True)
class Suggestion:
    """The next pose to hold.

    Attributes
    ----------
    pose : HeldPose
    camera : CameraModel
        The estimate the pose and its outline were made with.
    outline_px : (K, 2) ndarray
        The ghost: the sheet's outline in the live image.
    quad_px : (4, 2) ndarray
        The pattern's four outermost points in the live image (what the live board is matched on).
    figure_now : float or None
        The target's figure of the calibration so far (None before one).
    figure_after : float or None
        Predicted with this view added.
    step : int
        The kept views this was planned for.
    """

    pose: HeldPose
    camera: CameraModel
    outline_px: np.ndarray
    quad_px: np.ndarray
    figure_now: float | None
    figure_after: float | None
    step: int

    def words(self, board: Board, live: Detection | None = None) -> str:
        return describe_move(self.pose, self.camera, board, live)

    def to_dict(self, board: Board, live: Detection | None = None) -> dict:
        return {"label": self.pose.label, "words": self.words(board, live),
                "outline_px": np.round(self.outline_px, 1).tolist(), "quad_px": np.round(self.quad_px, 1).tolist(),
                "tilt_deg": round(self.pose.tilt_deg, 1), "centre": [round(c, 3) for c in self.pose.centre],
                "figure_now": _num(self.figure_now), "figure_after": _num(self.figure_after), "step": self.step}


def _num(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def ghost_tilt_error_deg(det: Detection, suggestion: Suggestion, board: Board) -> float:
    """The angle between the live board's normal (its pose through the suggestion's camera) and the
    suggested pose's, degrees (inf when the pose cannot be found).

    A flat board's pose has two solutions that the image may barely tell apart (IPPE gives both);
    when their fits are within a factor 1.5 of each other the one nearer the suggestion is taken.
    """
    if not det.found or len(det.ids) < 4:
        return math.inf
    cam = suggestion.camera
    obj = board.points_board[det.ids].astype(np.float64)
    xy = cam.normalize(det.corners_px.astype(np.float64))
    if not np.all(np.isfinite(xy)):
        return math.inf
    try:
        n, rvecs, _, errs = cv2.solvePnPGeneric(obj, xy.reshape(-1, 1, 2), np.eye(3), None, flags=cv2.SOLVEPNP_IPPE)
    except cv2.error:
        return math.inf
    if not n:
        return math.inf
    n_want = suggestion.pose.cam_from_board.R[:, 2]
    angles = [math.degrees(math.acos(max(-1.0, min(1.0, float(cv2.Rodrigues(r)[0][:, 2] @ n_want))))) for r in rvecs]
    errs = np.asarray(errs, dtype=np.float64).reshape(-1)
    best = int(np.argmin(errs))
    near = [k for k in range(len(angles)) if errs[k] <= 1.5 * errs[best] + 1e-12]
    return min(angles[k] for k in near)


def ghost_matches(det: Detection, suggestion: Suggestion, board: Board, *, tolerance: float = MATCH_TOLERANCE,
                  tilt_deg: float = MATCH_TILT_DEG) -> bool:
    """Whether a live board matches the ghost: near it (:func:`ghost_distance`) and tilted as it is."""
    return ghost_distance(det, suggestion, board) <= tolerance and \
        ghost_tilt_error_deg(det, suggestion, board) <= tilt_deg


def ghost_distance(det: Detection, suggestion: Suggestion, board: Board) -> float:
    """How far a live board is from the ghost: the mean distance of their four outer corners, as a fraction
    of the image diagonal (inf when the board's outer corners are not known)."""
    quad = board_quad(det, board)
    if quad is None:
        return math.inf
    size = suggestion.camera.image_size
    return float(np.mean(np.linalg.norm(quad - suggestion.quad_px, axis=1)) / math.hypot(size.width, size.height))


class Guide:
    """Plans the next pose from the latest calibration.

    Parameters
    ----------
    board : Board
    image_size : ImageSize
    target : Target, optional
        What to aim at (default :data:`DEFAULT_AIM`).
    model : LensModel
        The lens model being calibrated (the first outlines are drawn with a guess of it).
    max_tilt_deg : float
        Largest tilt proposed.
    """

    def __init__(self, board: Board, image_size: ImageSize, *, target: Target | None = None,
                 model: LensModel = LensModel.STANDARD, max_tilt_deg: float = 50.0) -> None:
        self.board = board
        self.image_size = image_size
        self.target = target or DEFAULT_AIM
        self.model = LensModel(model)
        self.max_tilt_deg = float(max_tilt_deg)
        self._guess = guess_camera(image_size, self.model)

    def _suggest(self, pose: HeldPose, camera: CameraModel, now: float | None, after: float | None,
                 step: int) -> Suggestion:
        return Suggestion(pose, camera, outline_px(camera, self.board, pose.cam_from_board),
                          quad_px(camera, self.board, pose.cam_from_board), now, after, step)

    def start(self, step: int, camera: CameraModel | None = None, *, avoid: Sequence[tuple[float, float]] = ()
              ) -> Suggestion:
        """The start sequence's pose for the ``step``-th kept view; places in ``avoid`` (centres the person
        could not reach) are passed over, and past the sequence's end any holdable pose is taken."""
        camera = camera or self._guess
        plan = [p for p in (start_sequence(camera, self.board) or start_sequence(self._guess, self.board))
                if not _near(p.centre, avoid)]
        if step < len(plan):
            return self._suggest(plan[step], camera, None, None, step)
        more = [p for p in holdable_poses(camera, self.board, max_tilt_deg=self.max_tilt_deg)
                if not _near(p.centre, avoid)] or holdable_poses(self._guess, self.board, max_tilt_deg=self.max_tilt_deg)
        if not more:
            raise InputError(f"the board ({self.board.describe()}) cannot be held whole in view of a "
                             f"{self.image_size} camera")
        pick = more[(step * 7919) % len(more)]
        return self._suggest(HeldPose(pick.cam_from_board, pick.centre, pick.span, pick.tilt_deg, pick.away_deg,
                                      "start: anywhere"), camera, None, None, step)

    def plan(self, calibration: MonoCalibration | None, step: int, *,
             avoid: Sequence[tuple[float, float]] = ()) -> Suggestion:
        """The next pose: the start sequence until a calibration with a covariance exists (and for the
        first three views), then the best holdable pose for the target.

        Parameters
        ----------
        calibration : MonoCalibration or None
            The latest solve of the kept views.
        step : int
            Kept views so far.
        avoid : sequence of (float, float)
            Where the person could not hold the board (centres, fractions of the image): no pose is
            proposed within 0.15 of them.
        """
        if calibration is None or calibration.camera.covariance is None or step < _START_VIEWS:
            return self.start(step, None if calibration is None else calibration.camera, avoid=avoid)
        try:
            info = CalibrationInformation.of(calibration)
        except InputError:
            return self.start(step, calibration.camera, avoid=avoid)
        seen = [v.corners_px for v in calibration.used_views if v.corners_px is not None]
        return self._best(calibration.camera, info, step, avoid, np.concatenate(seen) if seen else None)

    def plan_from(self, solve: QuickSolve | None, step: int, *,
                  avoid: Sequence[tuple[float, float]] = ()) -> Suggestion:
        """:meth:`plan` from a running :func:`quick_solve`."""
        if solve is None or step < _START_VIEWS:
            return self.start(step, None if solve is None else solve.camera, avoid=avoid)
        return self._best(solve.camera, solve.information, step, avoid, solve.corners_px)

    def _reachable(self, camera: CameraModel, candidates: list[HeldPose], seen_px: np.ndarray | None) -> list[HeldPose]:
        """The candidates that reach out from the principal point no farther than 1.3 times the kept corners
        did, plus 5 % of the diagonal: a lens model extrapolates radially, and an outline it draws far
        beyond its data (the rim of a fisheye) may be one no board can make."""
        if seen_px is None or not len(seen_px) or not candidates:
            return candidates
        c = np.array([camera.cx, camera.cy])
        size = camera.image_size
        reach = 1.3 * float(np.max(np.linalg.norm(seen_px - c, axis=1))) + 0.05 * math.hypot(size.width, size.height)
        far = np.linalg.norm(quads_px(camera, self.board, [k.cam_from_board for k in candidates]) - c, axis=2).max(axis=1)
        ok = [k for k, f in zip(candidates, far) if f <= reach]
        return ok or candidates

    def _trusted(self, camera: CameraModel, info: CalibrationInformation, candidates: list[HeldPose]) -> list[HeldPose]:
        """The candidates whose ghost the estimate draws within half the match tolerance (the projection σ at
        their four outer corners); where none is, the fifth of them drawn most surely. An outline the
        estimate cannot place is one a person cannot match: the guidance grows outwards as it firms up."""
        if not candidates:
            return candidates
        quads = quads_px(camera, self.board, [c.cam_from_board for c in candidates]).reshape(-1, 2)
        mj = info.pixel_jacobian(quads)
        _, sig = info.figures(mj=mj)
        assert sig is not None  # asked with pixels
        full = np.full(len(quads), np.inf)
        full[mj.cells] = sig
        worst = full.reshape(len(candidates), 4).max(axis=1)
        size = camera.image_size
        trust = 0.5 * MATCH_TOLERANCE * math.hypot(size.width, size.height)
        ok = worst <= trust
        if not ok.any():
            ok = worst <= np.quantile(worst[np.isfinite(worst)], 0.2) if np.isfinite(worst).any() else ok
        return [c for c, keep in zip(candidates, ok) if keep]

    def _best(self, camera: CameraModel, info: CalibrationInformation, step: int,
              avoid: Sequence[tuple[float, float]], seen_px: np.ndarray | None) -> Suggestion:
        """The holdable pose whose view most lowers the target's figure; the start sequence when the
        information cannot be used."""
        try:
            candidates = [c for c in holdable_poses(camera, self.board, max_tilt_deg=self.max_tilt_deg)
                          if not _near(c.centre, avoid)]
            candidates = self._trusted(camera, info, self._reachable(camera, candidates, seen_px))
            if not candidates:
                return self.start(step, camera, avoid=avoid)
            mj = info.map_jacobian(distance_m=self.target.distance_m) if self.target.projection_px is not None \
                else None
            std0, sig0 = info.figures(mj=mj)
            now = float(self.target.predict(std0[None], None if sig0 is None else sig0[None], camera.K)[0])
            std, sig = info.score_poses(self.board.points_board, [c.cam_from_board for c in candidates], mj=mj)
            figure = self.target.predict(std, sig, camera.K)
        except (InputError, CalibrationError, np.linalg.LinAlgError):
            return self.start(step, camera, avoid=avoid)
        if not np.any(np.isfinite(figure)):
            return self.start(step, camera, avoid=avoid)
        k = int(np.argmin(np.where(np.isfinite(figure), figure, np.inf)))
        c = candidates[k]
        best = HeldPose(c.cam_from_board, c.centre, c.span, c.tilt_deg, c.away_deg, "next best")
        return self._suggest(best, camera, now, float(figure[k]), step)


def _near(centre: tuple[float, float], avoid: Sequence[tuple[float, float]], radius: float = 0.15) -> bool:
    return any(math.hypot(centre[0] - a[0], centre[1] - a[1]) < radius for a in avoid)


@dataclass(frozen=True)
class QuickSolve:
    """A running solve for planning: the camera, its views' poses and their information (no verdict)."""

    camera: CameraModel
    poses: tuple[Pose, ...]
    rms_px: float
    information: CalibrationInformation
    corners_px: np.ndarray  # (N, 2): every corner of the views, pixels


def quick_solve(detections: Sequence[Detection], board: Board, start: CameraModel, *,
                options: CalibrationOptions = CalibrationOptions()) -> QuickSolve:
    """One least-squares calibration of found views from ``start`` (OpenCV's solvers, no outlier rounds,
    no cross-validation, no verdict), with its information: what planning needs between full
    calibrations.

    Raises
    ------
    CalibrationError
        When OpenCV's solver fails or the views do not determine the camera.
    InputError
        Fewer than three found views.
    """
    found = [d for d in detections if d.found and len(d.ids) >= 6]
    if len(found) < 3:
        raise InputError(f"need at least 3 views with a detected board, got {len(found)}")
    objs = [board.points_board[d.ids].astype(np.float64) for d in found]
    imgs = [d.corners_px.astype(np.float64) for d in found]
    size = start.image_size
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-10)
    try:
        if start.model is LensModel.FISHEYE:
            flags = (cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
                     | cv2.fisheye.CALIB_USE_INTRINSIC_GUESS)
            if options.fix_principal_point:
                flags |= cv2.fisheye.CALIB_FIX_PRINCIPAL_POINT
            flags |= fisheye_flags(options.fisheye_terms)
            D0 = start.dist.reshape(4, 1).copy()
            D0[options.fisheye_terms :] = 0.0
            rms, K, D, rvecs, tvecs = cv2.fisheye.calibrate(
                [o.reshape(-1, 1, 3) for o in objs], [i.reshape(-1, 1, 2) for i in imgs], size.cv, start.K.copy(),
                D0, flags=flags, criteria=crit)
        else:
            flags = pinhole_flags(_with_model(options, start.model)) | cv2.CALIB_USE_INTRINSIC_GUESS
            rms, K, D, rvecs, tvecs = cv2.calibrateCamera(
                [o.astype(np.float32) for o in objs], [i.astype(np.float32) for i in imgs], size.cv, start.K.copy(),
                start.dist.copy(), flags=flags, criteria=crit)
    except cv2.error as exc:
        raise CalibrationError(f"OpenCV could not calibrate these views: {exc.err}") from None
    K, D = np.asarray(K, dtype=np.float64), np.asarray(D, dtype=np.float64).reshape(-1)[: start.model.n_dist]
    if not (math.isfinite(rms) and np.all(np.isfinite(K)) and np.all(np.isfinite(D)) and K[0, 0] > 0 and K[1, 1] > 0
            and abs(math.log(K[0, 0] / start.K[0, 0])) < 0.7):
        raise CalibrationError("the running solve diverged from its start")
    camera = CameraModel(size, start.model, K, D, image_circle=start.image_circle)
    poses = tuple(Pose.from_rvec_tvec(r, t) for r, t in zip(rvecs, tvecs))
    free = estimated_intrinsics(options, start.model)
    ssr = sum(float(np.sum((i - camera.project(p.apply(o))) ** 2)) for o, i, p in zip(objs, imgs, poses))
    n_obs = sum(i.size for i in imgs)
    dof = max(n_obs - int(free.sum()) - 6 * len(objs), 1)
    noise = math.sqrt(ssr / dof)
    if not (math.isfinite(noise) and noise > 0):
        raise CalibrationError("the running solve has no residuals to estimate the corner noise from")
    info = CalibrationInformation(camera, objs, poses, noise_px=noise, free=free,
                                  fix_aspect=options.fix_aspect_ratio)
    return QuickSolve(camera, poses, float(rms), info, np.concatenate(imgs))


def _with_model(options: CalibrationOptions, model: LensModel) -> CalibrationOptions:
    import dataclasses

    return options if options.model is model else dataclasses.replace(options, model=model)


class RigGuide:
    """Plans the next pair pose for a pinhole rig: the pose, held whole in both views, whose pair most
    lowers the depth σ at the target's range (:class:`~epipolar.calibration.rig_information.RigInformation`);
    the left camera's start sequence before the first solve.

    Parameters
    ----------
    board : Board
    image_size : ImageSize
        The left camera's.
    target : Target
        A depth target (``1cm@2m``).
    model : LensModel
        The cameras' lens model (the first outlines are drawn with a guess of it).
    max_tilt_deg : float

    Raises
    ------
    InputError
        A target that is not a depth target.
    """

    def __init__(self, board: Board, image_size: ImageSize, *, target: Target, model: LensModel = LensModel.STANDARD,
                 max_tilt_deg: float = 50.0) -> None:
        if target.depth_error_m is None or target.range_m is None:
            raise InputError(f"a rig is guided towards a depth target like 1cm@2m, not {target.describe()}")
        self.board, self.target, self.max_tilt_deg = board, target, float(max_tilt_deg)
        self._mono = Guide(board, image_size, target=target, model=model, max_tilt_deg=max_tilt_deg)

    def plan(self, solve: RigSolve | None, step: int, *, avoid: Sequence[tuple[float, float]] = (),
             seen_px: np.ndarray | None = None) -> Suggestion:
        """The next pair pose (the ghost is drawn in the left image)."""
        if solve is None or step < _START_VIEWS:
            return self._mono.start(step, None if solve is None else solve.left, avoid=avoid)
        left, right, rl = solve.left, solve.right, solve.right_from_left
        candidates = [c for c in holdable_poses(left, self.board, max_tilt_deg=self.max_tilt_deg)
                      if not _near(c.centre, avoid) and in_view(right, self.board, rl @ c.cam_from_board,
                                                                margin_px=0.03 * right.image_size.width)]
        candidates = self._mono._reachable(left, candidates, seen_px)
        if not candidates:
            return self._mono.start(step, left, avoid=avoid)
        assert self.target.range_m is not None  # a depth target, checked above
        try:
            now = solve.information.depth_sigma_m(self.target.range_m)
            figure = solve.information.score_poses(self.board.points_board, [c.cam_from_board for c in candidates],
                                                   self.target.range_m)
        except (InputError, CalibrationError, np.linalg.LinAlgError):
            return self._mono.start(step, left, avoid=avoid)
        if not np.any(np.isfinite(figure)):
            return self._mono.start(step, left, avoid=avoid)
        k = int(np.argmin(np.where(np.isfinite(figure), figure, np.inf)))
        c = candidates[k]
        best = HeldPose(c.cam_from_board, c.centre, c.span, c.tilt_deg, c.away_deg, "next best pair")
        return self._mono._suggest(best, left, now, float(figure[k]), step)
