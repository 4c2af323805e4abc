"""Guided capture, simulated: a person holds a board in front of a known camera, with or without
guidance, until the target is met; the written camera is then checked against the truth.

The synthetic world projects the board through the truth camera (its image size and lens,
``synth.board_corners_px``) with Gaussian corner noise (0.1 px per coordinate by default). Each
frame is one pose the person holds still:

- **guide on**: the person matches the ghost outline of the suggested pose
  (:class:`~epipolar.calibration.capture_guide.Guide`), which is drawn with the running
  calibration; the pose held is the one whose true image is that outline (solved through the
  truth), off by the hand's error: about 5 % of the field across the image and 5 % of the
  distance in depth, and a tilt of about 5° about a random axis in the board's plane. The view
  is kept when the live board is as near the ghost as the live capture asks
  (``capture_guide.MATCH_TOLERANCE``); else the person holds it again (a frame is spent).
- **guide off**: poses like an unguided person's, with ROS-style bars as the only feedback: the
  whole board in view with its centre anywhere it can be (drawn over 10-90 % of the image's width
  and height, and drawn again until the whole sheet is in view), up to 45° of tilt
  in any direction, rolled up to 20°, at distances where it spans 25-70 % of the width; kept
  by ROS's novelty rule (``capture_rules.novelty``), as the live capture keeps them.

Every calibration of the session fits the truth's lens model, a fisheye's with the truth's number
of Kannala-Brandt terms (:func:`truth_lens`). After each kept view a running solve
(:func:`~epipolar.calibration.capture_guide.quick_solve`)
gives the predicted figure; once it reaches the target, the full calibration
(:func:`~epipolar.calibration.mono.calibrate_camera`, what ``calibrate`` runs) decides, and its
verdict and figure are the ones reported and written.

The written camera is then checked against the truth: its actual worst projection error over
the 16x12 map's cells (:func:`actual_projection_error`), beside its largest σ and beside what its
own covariance predicts for that same figure, the worst over the same cells
(:func:`predicted_worst_draws`), with the percentile at which the actual worst falls.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np

from epipolar.calibration.capture_guide import (
    MATCH_TOLERANCE,
    Guide,
    QuickSolve,
    RigGuide,
    Suggestion,
    ghost_matches,
    quick_solve,
)
from epipolar.calibration.capture_poses import SPAN_FAR, SPAN_NEAR, in_view, outline_px, place_board, sheet_outline
from epipolar.calibration.capture_rules import KeepRule, Target, may_stop, novelty, view_features
from epipolar.calibration.lens_field import field_radius_px
from epipolar.calibration.mono import calibrate_camera
from epipolar.calibration.rig_information import RigSolve, quick_rig_solve, triangulated_depth_m
from epipolar.calibration.stereo import calibrate_stereo
from epipolar.calibration.stereo_types import StereoCalibration, StereoOptions
from epipolar.calibration.types import CalibrationOptions, MonoCalibration
from epipolar.calibration.uncertainty import board_frame_motion, projection_jacobian
from epipolar.calibration.uncertainty_types import DEFAULT_CELLS, cell_centres
from epipolar.core.camera import CameraModel, ImageCircle, LensModel
from epipolar.core.checks import check_int
from epipolar.core.errors import CalibrationError, InputError
from epipolar.core.geometry import Pose, rotation_about
from epipolar.detection.types import THUMBNAIL_PX, Detection, DetectionStatus
from epipolar.stereo.rig import StereoRig
from epipolar.synth.boards import board_corners_px
from epipolar.targets.board import Board

__all__ = ["RigSimulationResult", "SimulationOptions", "SimulationResult", "actual_projection_error",
           "actual_projection_vectors", "predicted_worst_draws", "simulate_capture", "simulate_rig_capture",
           "truth_lens"]

_TRIES = 3  # holds of one suggestion before the person skips it
_FORGET = 3  # kept views after which a skipped place may be proposed again (the estimate has moved)
WORST_DRAWS = 200  # draws of the predicted worst error over the map's cells


@dataclass(frozen=True, kw_only=True)
class SimulationOptions:
    """How the simulated person and capture behave.

    Attributes
    ----------
    guide : bool
    target : Target
    max_frames : int
        Poses held (kept or not) before giving up.
    seed : int
    noise_px : float
        Corner noise, one standard deviation per coordinate.
    hand_field : float
        The hand's position error: the board's direction off by this fraction of the horizontal field of
        view (one standard deviation about each image axis), its distance by this fraction.
    hand_tilt_deg : float
        The hand's tilt error, one standard deviation, about a random axis in the board's plane.
    match_tolerance : float
        How near the live board must be to the ghost for the view to be kept (``capture_guide.ghost_distance``).
    unguided_tilt_deg : float
        Largest tilt of the unguided person.
    rule : KeepRule
        The novelty rule of the unguided arm.
    fixed_plan : bool
        With ``guide`` off: the person follows a fixed plan instead of holding the board anywhere
        (:data:`FIXED_PLAN`: the board into each corner, each edge and the centre, tilted 10–45° with
        its outer edge away, in turn, then again with other tilts), with the hand's error.
    """

    guide: bool = True
    target: Target = field(default_factory=lambda: Target(projection_px=0.3, image_fraction=0.95))
    max_frames: int = 80
    seed: int = 0
    noise_px: float = 0.1
    hand_field: float = 0.05
    hand_tilt_deg: float = 5.0
    match_tolerance: float = MATCH_TOLERANCE
    unguided_tilt_deg: float = 45.0
    rule: KeepRule = field(default_factory=KeepRule)
    fixed_plan: bool = False

    def __post_init__(self) -> None:
        if self.fixed_plan and self.guide:
            raise InputError("SimulationOptions: a fixed plan is the unguided person's; set guide=False with it")
        check_int(self.max_frames, "max_frames", low=1, high=100000)
        check_int(self.seed, "seed", low=0)
        for name in ("noise_px", "hand_field", "hand_tilt_deg", "match_tolerance", "unguided_tilt_deg"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InputError(f"SimulationOptions.{name}: expected a number of at least 0, got {v!r}")


@dataclass(frozen=True)
class SimulationResult:
    """What a simulated capture ended with.

    Attributes
    ----------
    views : int
        Views kept.
    frames : int
        Poses held.
    target_met : bool
        By the final calibration (its figure and a verdict that is not poor).
    figure : float
        The target's figure of the final calibration (inf when none).
    calibration : MonoCalibration or None
    predicted_worst_px, actual_worst_px : float
        The written camera's worst projection σ over its 16x12 map, and its actual worst
        projection error against the truth over the same cells (after the rigid motion its board
        poses imply against the true ones; at infinity).
    history : tuple of (int, int, float)
        (frame, views, running figure) after each kept view.
    predicted_worst_median_px : float
        The median of the worst error over the same cells as the written camera's own
        covariance predicts it (:func:`predicted_worst_draws`, 200 draws): what the actual worst
        is to be compared with. The largest σ is not: the worst of many correlated cells' error
        lengths is neither one cell's worst-direction σ nor its 2-D length.
    actual_worst_percentile : float
        Where the actual worst falls among those draws (0-1): with an honest covariance it is
        uniform over sessions of fixed views.
    true_poses : tuple of Pose
        The true ``cam_from_board`` of each kept view, in the order kept (the views are named
        ``view_NNNN`` by frame).
    """

    views: int
    frames: int
    target_met: bool
    figure: float
    calibration: MonoCalibration | None
    predicted_worst_px: float
    actual_worst_px: float
    history: tuple[tuple[int, int, float], ...]
    predicted_worst_median_px: float = math.nan
    actual_worst_percentile: float = math.nan
    true_poses: tuple[Pose, ...] = ()

    def to_dict(self) -> dict:
        def num(x: float) -> float | None:
            return round(float(x), 5) if math.isfinite(x) else None

        c = self.calibration
        return {"views": self.views, "frames": self.frames, "target_met": self.target_met, "figure": num(self.figure),
                "verdict": c.verdict.value if c is not None else None,
                "predicted_worst_px": num(self.predicted_worst_px), "actual_worst_px": num(self.actual_worst_px),
                "ratio": num(self.actual_worst_px / self.predicted_worst_px) if self.predicted_worst_px > 0 else None,
                "predicted_worst_median_px": num(self.predicted_worst_median_px),
                "actual_worst_percentile": num(self.actual_worst_percentile)}


class _World:
    """The truth camera, the board and the person's hands."""

    def __init__(self, truth: CameraModel, board: Board, options: SimulationOptions) -> None:
        self.truth, self.board, self.o = truth, board, options
        self.rng = np.random.default_rng(options.seed)
        x0, y0, x1, y1 = board.extent_m()
        self.centre_b = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
        self.thumbnail = disc_thumbnail(truth)

    def observe(self, pose: Pose, name: str) -> Detection | None:
        ids, px = board_corners_px(self.truth, self.board, pose)
        if len(ids) < self.board.n_points:
            return None
        noisy = px + self.rng.normal(0.0, self.o.noise_px, px.shape)
        return Detection(name=name, status=DetectionStatus.FOUND, image_size=self.truth.image_size,
                         corners_px=noisy, ids=ids, thumbnail=self.thumbnail)

    def matching(self, suggestion: Suggestion) -> Pose | None:
        """The pose whose true image is the ghost: the outline solved through the truth camera."""
        sheet = sheet_outline(self.board)
        ghost = outline_px(suggestion.camera, self.board, suggestion.pose.cam_from_board)
        t = self.truth
        try:
            if t.model is LensModel.FISHEYE:
                ok, rvec, tvec = cv2.fisheye.solvePnP(sheet.reshape(-1, 1, 3), ghost.reshape(-1, 1, 2), t.K,
                                                      t.dist.reshape(4, 1))
            else:
                ok, rvec, tvec = cv2.solvePnP(sheet, ghost, t.K, t.dist)
        except cv2.error:
            return None
        if not ok or not np.all(np.isfinite(tvec)) or float(tvec.ravel()[2]) <= 0:
            return None
        return Pose.from_rvec_tvec(rvec, tvec)

    def hand(self, pose: Pose) -> Pose:
        """``pose`` as a hand holds it: its direction off by 5 % of the field of view (about each image axis),
        its distance by 5 %, and its tilt by 5° about a random axis in the board's plane."""
        rng, o, t = self.rng, self.o, self.truth
        centre = pose.apply(self.centre_b[None])[0]
        w, h = t.image_size.cv
        rays = t.unproject(np.array([[-0.5, (h - 1) / 2], [w - 0.5, (h - 1) / 2]]))
        fov = float(np.arccos(np.clip(rays[0] @ rays[1], -1.0, 1.0))) if np.all(np.isfinite(rays)) else math.pi
        turn = (rotation_about([0.0, 1.0, 0.0], rng.normal(0, o.hand_field * fov))
                @ rotation_about([1.0, 0.0, 0.0], rng.normal(0, o.hand_field * fov)))
        moved = turn @ centre * (1.0 + rng.normal(0, o.hand_field))
        a = rng.uniform(0, 2 * math.pi)
        axis = pose.R @ np.array([math.cos(a), math.sin(a), 0.0])
        R = rotation_about(axis, math.radians(rng.normal(0, o.hand_tilt_deg))) @ turn @ pose.R
        return Pose(R, moved - R @ self.centre_b)

    def planned(self, k: int) -> Pose:
        """The ``k``-th pose of :data:`FIXED_PLAN` as the person holds it (the hand's error added)."""
        (cx, cy), tilt = FIXED_PLAN[k % len(FIXED_PLAN)], _PLAN_TILTS[(k // len(FIXED_PLAN)) % len(_PLAN_TILTS)]
        tilt = tilt if (cx, cy) != (0.5, 0.5) else tilt / 2
        away = math.degrees(math.atan2(cy - 0.5, cx - 0.5)) if (cx, cy) != (0.5, 0.5) else 90.0 * k
        for span in (SPAN_NEAR, 0.8 * SPAN_NEAR, 0.6 * SPAN_NEAR, SPAN_FAR):
            hp = place_board(self.truth, self.board, (cx, cy), span, tilt, away)
            if hp is None:
                continue
            for _ in range(20):
                pose = self.hand(hp.cam_from_board)
                if in_view(self.truth, self.board, pose):
                    return pose
        return self.unguided()  # a plan's place this lens cannot show whole: the person holds it anywhere

    def unguided(self) -> Pose:
        rng, o = self.rng, self.o
        for _ in range(400):
            centre = (float(rng.uniform(0.1, 0.9)), float(rng.uniform(0.1, 0.9)))
            span = math.exp(rng.uniform(math.log(SPAN_FAR), math.log(SPAN_NEAR)))
            tilt = o.unguided_tilt_deg * math.sqrt(rng.uniform())
            hp = place_board(self.truth, self.board, centre, span, tilt, float(rng.uniform(0, 360)))
            if hp is None:
                continue
            roll = rotation_about([0.0, 0.0, 1.0], math.radians(rng.uniform(-20, 20)))
            pose = hp.cam_from_board
            R = pose.R @ roll
            pose = Pose(R, pose.apply(self.centre_b[None])[0] - R @ self.centre_b)
            if in_view(self.truth, self.board, pose):
                return pose
        raise InputError(f"the board ({self.board.describe()}) cannot be held whole in view of this camera")


#: The fixed plan of the "for scale" arm: the board into each corner, each edge and the centre (fractions of
#: the image), tilted by :data:`_PLAN_TILTS` in turn with its outer edge away from the image centre.
FIXED_PLAN = ((0.2, 0.2), (0.8, 0.2), (0.2, 0.8), (0.8, 0.8), (0.5, 0.2), (0.8, 0.5), (0.5, 0.8), (0.2, 0.5),
              (0.5, 0.5))
_PLAN_TILTS = (30.0, 45.0, 15.0, 40.0, 10.0, 25.0)


def disc_thumbnail(camera: CameraModel) -> np.ndarray | None:
    """What a frame of the synthetic world looks like at thumbnail size: lit over :func:`lit_disc`, dark
    outside it (None when the whole image is lit), so that the calibration measures the circle itself."""
    disc = lit_disc(camera)
    if disc is None:
        return None
    w, h = camera.image_size.width, camera.image_size.height
    scale = THUMBNAIL_PX / max(w, h)
    tw, th = max(1, round(w * scale)), max(1, round(h * scale))
    yy, xx = np.mgrid[0:th, 0:tw]
    centres = np.column_stack([(xx.ravel() + 0.5) * w / tw - 0.5, (yy.ravel() + 0.5) * h / th - 0.5])
    return np.where(disc.contains(centres), 200, 8).astype(np.uint8).reshape(th, tw)


def truth_lens(truth: CameraModel) -> tuple[LensModel, int]:
    """The truth's lens model and, for a fisheye, the Kannala-Brandt terms it uses (up to its last coefficient
    that is not 0: a truth fitted with ``--fisheye-terms 2`` is calibrated with 2; 4 for any other model)."""
    return truth.model, truth.fisheye_terms


def lit_disc(truth: CameraModel) -> ImageCircle | None:
    """The image circle of the synthetic world: the lens lights the pixels the truth maps rays to, and no
    more than its own image circle; None when that is the whole image (a pinhole truth).

    A fisheye truth's field ends where its θ(1 + k1 θ² + …) stops growing (``field_limit``): the disc of
    that radius about the principal point (the smaller focal length's), or the truth's measured circle
    where that is smaller."""
    if not truth.is_fisheye:
        return truth.image_circle
    radius = field_radius_px(truth)
    disc = ImageCircle(np.array([truth.cx, truth.cy]), radius)
    if truth.image_circle is not None and truth.image_circle.radius_px < radius:
        disc = truth.image_circle
    w, h = truth.image_size.width, truth.image_size.height
    corners = np.array([[0.0, 0.0], [w - 1.0, 0.0], [0.0, h - 1.0], [w - 1.0, h - 1.0]])
    return None if disc.contains(corners).all() else disc


def actual_projection_vectors(calibration: MonoCalibration, truth: CameraModel, true_poses: list[Pose],
                              pixels: np.ndarray) -> np.ndarray:
    """The written camera's actual projection error against the truth at ``pixels``: (N, 2) vectors, pixels.

    The calibration's camera frame sits against the true one as its board poses say
    (``board_frame_motion`` of the used views against their true poses); a direction seen by
    the truth at each pixel, carried by that motion (a rotation, at infinity), is projected
    through the calibration, less the pixel. NaN where either lens does not see.
    """
    motion = board_frame_motion(calibration, true_poses)
    q = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    rays = truth.unproject(q)
    with np.errstate(invalid="ignore"):
        seen = np.all(np.isfinite(rays), axis=1) & (rays[:, 2] > 1e-6)
        seen &= np.linalg.norm(truth.project(np.where(seen[:, None], rays, 1.0)) - q, axis=1) <= 0.01
        if calibration.camera.image_circle is not None:  # the cells its map judges: those the lens lights
            seen &= calibration.camera.image_circle.contains(q)
        back = calibration.camera.project(np.where(seen[:, None], rays, 1.0) @ motion.R.T)
    return np.where(seen[:, None], back - q, np.nan)


def actual_projection_error(calibration: MonoCalibration, truth: CameraModel, true_poses: list[Pose]) -> np.ndarray:
    """The written camera's actual projection error against the truth at its map's cells, pixels.

    The lengths of :func:`actual_projection_vectors` at the centres of the 16x12 cells, as a
    (rows, cols) grid; NaN where either lens does not see.
    """
    x, y = cell_centres(truth.image_size, DEFAULT_CELLS)
    gx, gy = np.meshgrid(x, y)
    err = actual_projection_vectors(calibration, truth, true_poses, np.column_stack([gx.ravel(), gy.ravel()]))
    return np.linalg.norm(err, axis=1).reshape(gy.shape)


def predicted_worst_draws(camera: CameraModel, pixels: np.ndarray, *, draws: int = WORST_DRAWS,
                          rng: np.random.Generator) -> np.ndarray:
    """The worst projection error over ``pixels`` as the camera's own covariance predicts it: one per draw.

    Each draw is an error of all the parameters at once (intrinsics and the boards' frame) from
    their joint covariance (``camera.covariance``), carried to every pixel by the projection's
    Jacobian (linearised, at infinity, as :func:`~epipolar.calibration.uncertainty.projection_uncertainty`
    is); the draw's figure is the longest error over the pixels. Its distribution is the honest
    reference for one calibration's actual worst error over the same pixels.

    Returns
    -------
    (draws,) ndarray
        Pixels; NaN everywhere when no pixel is seen.

    Raises
    ------
    InputError
        A camera without a covariance.
    """
    if camera.covariance is None:
        raise InputError("this camera carries no calibration record (no covariance), so the worst projection error it "
                         "predicts is unknown; calibrate it with `epipolar calibrate`")
    J, ok = projection_jacobian(camera, pixels)
    if not ok.any():
        return np.full(draws, np.nan)
    C = camera.covariance.matrix
    b = rng.multivariate_normal(np.zeros(len(C)), C, size=draws, method="eigh")  # (draws, n)
    e = np.einsum("nij,dj->dni", J[ok], b)
    return np.max(np.linalg.norm(e, axis=2), axis=1)


def simulate_capture(truth: CameraModel, board: Board, *, options: SimulationOptions = SimulationOptions(),
                     progress: Callable[[int, int, float], None] | None = None) -> SimulationResult:
    """Simulate a capture session against a known camera (module docstring).

    Parameters
    ----------
    truth : CameraModel
        Any camera (a camera file's): its image size, model and lens make the synthetic views.
    board : Board
    options : SimulationOptions
    progress : callable, optional
        Called with (frame, views, running figure) after each kept view.

    Returns
    -------
    SimulationResult

    Raises
    ------
    InputError
        A board that cannot be held whole in view.
    """
    o = options
    world = _World(truth, board, o)
    target = o.target
    disc = lit_disc(truth)
    model, terms = truth_lens(truth)
    calib_opts = CalibrationOptions(model=model, fisheye_terms=terms, holdout_folds=5, image_circle=disc,
                                    distance_m=target.distance_m)
    guide = Guide(board, truth.image_size, target=target, model=truth.model)
    dets: list[Detection] = []
    true_poses: list[Pose] = []
    kept_features: list = []
    solve: QuickSolve | None = None
    full: MonoCalibration | None = None
    history: list[tuple[int, int, float]] = []
    frames = misses = 0
    met = False
    avoid: list[tuple[tuple[float, float], int]] = []  # places the person could not reach, and when
    while frames < o.max_frames and not met:
        frames += 1
        name = f"view_{frames:04d}"
        if o.guide:
            places = [c for c, at in avoid if len(dets) - at < _FORGET]
            suggestion = guide.plan_from(solve, len(dets), avoid=places) if solve is not None else guide.start(
                len(dets), full.camera if full is not None else None, avoid=places)
            matched = world.matching(suggestion)
            pose = world.hand(matched) if matched is not None else None
            det = world.observe(pose, name) if pose is not None and in_view(truth, board, pose) else None
            if pose is None or det is None or not ghost_matches(det, suggestion, board, tolerance=o.match_tolerance):
                misses += 1
                if misses >= _TRIES:  # held three times without a match: the person skips this pose
                    avoid.append((suggestion.pose.centre, len(dets)))
                    misses = 0
                continue
            misses = 0
        elif o.fixed_plan:  # every shot of the plan is taken: the plan is the selection
            pose = world.planned(frames - 1)
            det = world.observe(pose, name)
            if det is None:
                continue
        else:
            pose = world.unguided()
            det = world.observe(pose, name)
            feats = view_features(det, board) if det is not None else None
            if det is None or feats is None:
                continue
            new, _ = novelty((feats,), kept_features, o.rule)
            if not new:
                continue
            kept_features.append((feats,))
        dets.append(det)
        true_poses.append(pose)
        figure = math.inf
        if len(dets) >= 3:
            try:
                if solve is None:  # no running solve to start from: the full calibration gives one
                    full = calibrate_camera(dets, board, options=calib_opts)
                    start = full.camera
                else:
                    start = solve.camera
                solve = quick_solve(dets, board, start, options=calib_opts)
                mj = solve.information.map_jacobian(distance_m=target.distance_m) \
                    if target.projection_px is not None else None
                std, sig = solve.information.figures(mj=mj)
                figure = float(target.predict(std[None], None if sig is None else sig[None], solve.camera.K)[0])
            except (CalibrationError, InputError, np.linalg.LinAlgError):
                solve = None
        if figure <= 1.05 * target.limit:  # the full calibration decides
            try:
                full = calibrate_camera(dets, board, options=calib_opts)
                figure = target.measure(full)
                met = may_stop(figure, target, full.verdict, full.reasons)
            except CalibrationError:
                pass
        history.append((frames, len(dets), figure))
        if progress is not None:
            progress(frames, len(dets), figure)
    final: MonoCalibration | None = None
    if len(dets) >= 3:
        try:  # what `calibrate` gives on the kept views: its options, its verdict
            final = calibrate_camera(dets, board, options=CalibrationOptions(model=model, fisheye_terms=terms,
                                                                             image_circle=disc,
                                                                             distance_m=target.distance_m))
        except CalibrationError:
            final = None
    if final is None:
        return SimulationResult(len(dets), frames, False, math.inf, None, math.nan, math.nan, tuple(history),
                                true_poses=tuple(true_poses))
    figure = target.measure(final)
    predicted = actual = median_worst = percentile = math.nan
    if final.uncertainty is not None:
        by_name = dict(zip((d.name for d in dets), true_poses))
        used_poses = [by_name[v.name] for v in final.used_views]
        err = actual_projection_error(final, truth, used_poses)
        seen = np.isfinite(final.uncertainty.sigma_px) & np.isfinite(err)
        if seen.any():
            predicted = float(np.max(final.uncertainty.sigma_px[seen]))
            actual = float(np.max(err[seen]))
            x, y = cell_centres(truth.image_size, DEFAULT_CELLS)
            gx, gy = np.meshgrid(x, y)
            # a stream of its own: the session's draws (hands, noise) stay as they were
            worst = predicted_worst_draws(final.camera, np.column_stack([gx[seen], gy[seen]]),
                                          rng=np.random.default_rng([o.seed, 21]))
            median_worst, percentile = float(np.median(worst)), float(np.mean(worst < actual))
    return SimulationResult(len(dets), frames, may_stop(figure, target, final.verdict, final.reasons), figure,
                            final, predicted, actual, tuple(history), median_worst, percentile, tuple(true_poses))


@dataclass(frozen=True)
class RigSimulationResult:
    """What a simulated rig capture ended with.

    Attributes
    ----------
    views : int
        Pairs kept.
    frames : int
    target_met : bool
        By the final calibration: the calibration part of its depth σ at the range (the rig file's
        depth table, ``sigma_calibration_m``) and a verdict that is not poor.
    figure : float
        That σ, metres (inf when none).
    calibration : StereoCalibration or None
    predicted_m, actual_m : float
        The written rig's depth σ at the range (calibration part) and its actual depth error there: a
        point on the true left optical axis at the range, seen at its true pixels, triangulated with the
        written rig.
    history : tuple of (int, int, float)
    """

    views: int
    frames: int
    target_met: bool
    figure: float
    calibration: StereoCalibration | None
    predicted_m: float
    actual_m: float
    history: tuple[tuple[int, int, float], ...]

    def to_dict(self) -> dict:
        def num(x: float) -> float | None:
            return round(float(x), 6) if math.isfinite(x) else None

        c = self.calibration
        return {"views": self.views, "frames": self.frames, "target_met": self.target_met, "figure_m": num(self.figure),
                "verdict": c.verdict.value if c is not None else None, "predicted_depth_sigma_m": num(self.predicted_m),
                "actual_depth_error_m": num(self.actual_m),
                "ratio": num(self.actual_m / self.predicted_m) if self.predicted_m > 0 else None}


def _depth_row(calib: StereoCalibration, range_m: float) -> float:
    rows = [r for r in calib.depth_uncertainty if abs(r.range_m - range_m) < 1e-9]
    return float(rows[0].sigma_calibration_m) if rows else math.inf


def simulate_rig_capture(truth: StereoRig, board: Board, *, options: SimulationOptions,
                         progress: Callable[[int, int, float], None] | None = None) -> RigSimulationResult:
    """Simulate a stereo capture against a known rig (pinhole or fisheye), towards a depth target (``1cm@2m``).

    As :func:`simulate_capture`, with pairs: the board is held whole in both views; guided, the ghost
    is drawn in the left image for the pose whose pair most lowers the depth σ at the range
    (``capture_guide.RigGuide``); unguided, kept when new in either view (the live stereo rule). The
    running solve is ``rig_information.quick_rig_solve``; the full calibration
    (:func:`~epipolar.calibration.stereo.calibrate_stereo`, what ``calibrate-stereo`` runs, with the
    target's range in its depth table) decides and is written.

    Raises
    ------
    InputError
        A target that is not a depth target, or a rig of a fisheye and a pinhole camera.
    """
    o = options
    target = o.target
    if target.depth_error_m is None or target.range_m is None:
        raise InputError(f"a rig is simulated towards a depth target like 1cm@2m, not {target.describe()}")
    if truth.left.is_fisheye != truth.right.is_fisheye:
        raise InputError("the rig simulation needs both cameras fisheye, or both pinhole")
    if o.fixed_plan:
        raise InputError("the fixed plan is simulated for one camera; a rig is guided or unguided")
    range_m = float(target.range_m)
    left_world = _World(truth.left, board, o)
    rl_true = truth.right_from_left
    ranges = tuple(sorted({*StereoOptions().ranges_m, range_m}))
    terms = max(truth_lens(truth.left)[1], truth_lens(truth.right)[1])
    stereo_opts = StereoOptions(model=truth.left.model, ranges_m=ranges,
                                mono=CalibrationOptions(model=truth.left.model, fisheye_terms=terms, holdout_folds=5))
    guide = RigGuide(board, truth.left.image_size, target=target, model=truth.left.model)
    lefts: list[Detection] = []
    rights: list[Detection] = []
    true_poses: list[Pose] = []
    kept_features: list = []
    solve: RigSolve | None = None
    history: list[tuple[int, int, float]] = []
    frames = misses = 0
    met = False
    avoid: list[tuple[tuple[float, float], int]] = []
    while frames < o.max_frames and not met:
        frames += 1
        name = f"{frames:04d}"
        if o.guide:
            places = [c for c, at in avoid if len(lefts) - at < _FORGET]
            seen = np.concatenate([d.corners_px for d in lefts]) if lefts else None
            suggestion = guide.plan(solve, len(lefts), avoid=places, seen_px=seen)
            matched = left_world.matching(suggestion)
            pose = left_world.hand(matched) if matched is not None else None
            ok = pose is not None and in_view(truth.left, board, pose) and in_view(truth.right, board, rl_true @ pose)
            dl = left_world.observe(pose, f"left_{name}") if ok and pose is not None else None
            if pose is None or dl is None or not ghost_matches(dl, suggestion, board, tolerance=o.match_tolerance):
                misses += 1
                if misses >= _TRIES:
                    avoid.append((suggestion.pose.centre, len(lefts)))
                    misses = 0
                continue
            misses = 0
            dr = _observe_right(left_world, truth, board, pose, f"right_{name}")
            if dr is None:
                continue
        else:
            pose = left_world.unguided()
            if not in_view(truth.right, board, rl_true @ pose):
                continue
            dl = left_world.observe(pose, f"left_{name}")
            dr = _observe_right(left_world, truth, board, pose, f"right_{name}")
            fl = view_features(dl, board) if dl is not None else None
            fr = view_features(dr, board) if dr is not None else None
            if dl is None or dr is None or fl is None or fr is None:
                continue
            new, _ = novelty((fl, fr), kept_features, o.rule)
            if not new:
                continue
            kept_features.append((fl, fr))
        lefts.append(dl)
        rights.append(dr)
        true_poses.append(pose)
        figure = math.inf
        if len(lefts) >= 3:
            try:
                if solve is None:
                    full = calibrate_stereo(lefts, rights, board, options=stereo_opts)
                    start = (full.rig.left, full.rig.right, full.rig.right_from_left)
                else:
                    start = (solve.left, solve.right, solve.right_from_left)
                solve = quick_rig_solve(lefts, rights, board, *start, fisheye_terms=terms)
                figure = solve.information.depth_sigma_m(range_m)
            except (CalibrationError, InputError, np.linalg.LinAlgError):
                solve = None
        if figure <= 1.05 * target.limit:
            try:
                full = calibrate_stereo(lefts, rights, board, options=stereo_opts)
                figure = _depth_row(full, range_m)
                met = may_stop(figure, target, full.verdict, full.reasons)
            except (CalibrationError, InputError):
                pass
        history.append((frames, len(lefts), figure))
        if progress is not None:
            progress(frames, len(lefts), figure)
    final: StereoCalibration | None = None
    if len(lefts) >= 3:
        try:  # what `calibrate-stereo` gives on the kept pairs, with the range in its depth table
            final = calibrate_stereo(lefts, rights, board, options=StereoOptions(
                model=truth.left.model, ranges_m=ranges, mono=CalibrationOptions(model=truth.left.model,
                                                                                 fisheye_terms=terms)))
        except (CalibrationError, InputError):
            final = None
    if final is None:
        return RigSimulationResult(len(lefts), frames, False, math.inf, None, math.nan, math.nan, tuple(history))
    figure = _depth_row(final, range_m)
    ray = truth.left.unproject(np.array([[truth.left.cx, truth.left.cy]]))[0]
    point = ray / ray[2] * range_m
    ql = truth.left.project(point[None])
    qr = truth.right.project(rl_true.apply(point[None]))
    r = final.rig
    actual = abs(float(triangulated_depth_m(r.left, r.right, r.right_from_left, ql, qr)[0]) - range_m)
    return RigSimulationResult(len(lefts), frames, may_stop(figure, target, final.verdict, final.reasons), figure,
                               final, figure, actual, tuple(history))


def _observe_right(world: _World, truth: StereoRig, board: Board, pose: Pose, name: str) -> Detection | None:
    ids, px = board_corners_px(truth.right, board, truth.right_from_left @ pose)
    if len(ids) < board.n_points:
        return None
    return Detection(name=name, status=DetectionStatus.FOUND, image_size=truth.right.image_size,
                     corners_px=px + world.rng.normal(0.0, world.o.noise_px, px.shape), ids=ids,
                     thumbnail=disc_thumbnail(truth.right))
