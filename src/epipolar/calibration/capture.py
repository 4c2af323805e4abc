"""Guided calibration capture: keep only views that add information, say where to hold the board
next, and say when to stop.

A capture watches a stream of frames (one camera, or the two of a stereo pair) or judges a folder
of stills, looks for the board in each, and keeps a frame only when

1. the board is found, whole (a chessboard or circle grid), or with at least
   ``KeepRule.min_charuco_points`` corners (ChArUco), in every view needed;
2. it is **sharp**: its edges, measured along the board's two directions
   (:mod:`~epipolar.calibration.capture_sharpness`), are not wider than ``KeepRule.max_edge_width_px``
   nor smeared along one direction by more than ``KeepRule.max_motion_blur_px`` (both scaled with
   the image diagonal);
3. it is **still** (live frames): the board's corners moved at most ``KeepRule.max_motion_px``
   since the previous frame, so rolling shutter and motion blur have not bent it;
4. it is **new**: live and unguided, its features ``(x, y, size, skew)`` — computed exactly as
   ROS's ``camera_calibration`` does — are more than ``KeepRule.min_distance`` (0.2) from every
   kept view in L1 distance, or its corners reach a cell of a 4x4 image grid no kept view has
   reached (``capture_rules.novelty``); live and guided, it matches the ghost of the suggested
   pose (:mod:`~epipolar.calibration.capture_guide`); a still, it is not a copy of a kept
   photo's board pose (corners within ``KeepRule.same_pose_px``).

Kept frames go to a :class:`Session` folder as they are taken (images first, then the
manifest, both written atomically), so an interruption loses nothing already kept. A running
calibration after kept views gives the verdict and the target's figure; the guide plans the next
pose from it; the capture is done when the figure meets the :class:`Target`.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Self

import numpy as np

from epipolar.calibration.capture_guide import (
    MATCH_TILT_DEG,
    MATCH_TOLERANCE,
    Guide,
    RigGuide,
    Suggestion,
    ghost_distance,
    ghost_tilt_error_deg,
)
from epipolar.calibration.capture_rules import (
    FrameOutcome,
    KeepRule,
    Target,
    ViewFeatures,
    advice,
    blur_reason,
    board_motion,
    coverage_of,
    may_stop,
    novelty,
    view_features,
)
from epipolar.calibration.capture_sharpness import edge_widths
from epipolar.calibration.capture_status import CaptureStatus, depth_figure, finite_or_none, same_pose, what_is_seen
from epipolar.calibration.information import view_influence
from epipolar.calibration.model_choice import calibrate_auto
from epipolar.calibration.mono import calibrate_camera
from epipolar.calibration.rig_information import RigSolve, quick_rig_solve
from epipolar.calibration.session import KeptView, Session
from epipolar.calibration.stereo import calibrate_stereo
from epipolar.calibration.stereo_types import StereoCalibration, StereoOptions
from epipolar.calibration.types import CalibrationOptions, MonoCalibration
from epipolar.core.camera import ImageSize, LensModel
from epipolar.core.checks import check_int
from epipolar.core.errors import CalibrationError, InputError
from epipolar.detection.detect import detect_board
from epipolar.detection.types import Detection, DetectionStatus, DetectOptions
from epipolar.sources.frames import Frame
from epipolar.sources.images import read_image
from epipolar.targets.board import BoardKind

__all__ = ["Capture", "CaptureOptions", "CaptureStatus", "run_capture"]


@dataclass(frozen=True)
class CaptureOptions:
    """How a capture runs.

    Attributes
    ----------
    rule : KeepRule
    target : Target or None
        Stop when the running calibration meets it (and its verdict is not poor).
    calibrate_every : int
        Run the calibration after every this many kept views ...
    min_views : int
        ... once at least this many are kept.
    calibration : CalibrationOptions
    detect : DetectOptions
        The live detection (reduced-resolution search, full-resolution refinement).
    never_found_s : float
        After this long (stream time) without a board, :attr:`CaptureStatus.warning` says
        what the frames show instead.
    guide : bool
        Plan the next pose after each solve and keep a live frame when it matches the suggested
        pose's ghost (the ROS novelty rule keeps frames when off). The running calibration then
        runs after every kept view from the third.
    stills : bool
        The frames are photos taken one by one (a folder or a glob): each is judged on its own,
        with no motion test between unrelated files, and is new unless it repeats a kept photo's
        board pose.
    match_tolerance : float
        A live board matches the ghost when its outer corners lie within this fraction of the image
        diagonal of the ghost's (``capture_guide.ghost_distance``).
    choose_model : bool
        One camera: each running calibration chooses its lens model within the family of
        ``calibration.model`` (``calibrate --model auto`` for a pinhole model, ``--fisheye-terms
        auto`` for a fisheye: :func:`~epipolar.calibration.model_choice.calibrate_auto`).
    """

    rule: KeepRule = field(default_factory=KeepRule)
    target: Target | None = None
    calibrate_every: int = 3
    min_views: int = 6
    calibration: CalibrationOptions = field(default_factory=lambda: CalibrationOptions(holdout_folds=5))
    detect: DetectOptions = field(default_factory=DetectOptions)
    never_found_s: float = 30.0
    guide: bool = False
    stills: bool = False
    match_tolerance: float = MATCH_TOLERANCE
    choose_model: bool = False

    def __post_init__(self) -> None:
        for name, low in (("calibrate_every", 1), ("min_views", 3)):
            v = getattr(self, name)
            check_int(v, f"CaptureOptions.{name}", low=low)
        if not (math.isfinite(self.never_found_s) and self.never_found_s > 0):
            raise InputError(f"CaptureOptions.never_found_s: expected a positive number, got {self.never_found_s!r}")
        if not (math.isfinite(self.match_tolerance) and 0 < self.match_tolerance <= 1):
            raise InputError(f"CaptureOptions.match_tolerance: expected a number in (0, 1], got {self.match_tolerance!r}")

    @property
    def every(self) -> int:
        """Kept views between running calibrations."""
        return 1 if self.guide else self.calibrate_every

    @property
    def first(self) -> int:
        """Kept views before the first running calibration."""
        return 3 if self.guide else self.min_views


class Capture:
    """The live capture: judge each frame, keep the good new ones, calibrate and plan as it goes.

    Thread-safe: a web page may call :meth:`request_keep`, :meth:`drop`, :meth:`finish` and
    :meth:`status` while another thread feeds :meth:`process`.

    Parameters
    ----------
    session : Session
    options : CaptureOptions
    """

    def __init__(self, session: Session, *, options: CaptureOptions = CaptureOptions()) -> None:
        if options.choose_model and len(session.cameras) > 1:
            raise InputError("choosing the lens model as the capture goes is for one camera; a rig's capture takes a "
                             "named model")
        self.session = session
        self.board = session.board
        self.options = options
        self._lock = threading.RLock()
        self._features = [v.features for v in session.views]
        self._kept_dets: list[dict[str, Detection] | None] = [None] * len(self._features)  # detected lazily
        self._prev: dict[str, Detection] = {}
        self._frames = 0
        self._last: FrameOutcome | None = None
        self._keep_requested = False
        self._finished = threading.Event()
        self._calib: MonoCalibration | None = None
        self._influence: dict[str, float] = {}
        self._first_t: float | None = None
        self._found_any = False
        self._misses: list[Detection] = []
        self._warning: str | None = None
        self.latest: dict[str, tuple[np.ndarray, Detection]] = {}
        self.outcomes: list[FrameOutcome] = []
        self.stop_message: str | None = None
        self._guide: Guide | RigGuide | None = None
        self._suggestion: Suggestion | None = None
        self._avoid: list[tuple[tuple[float, float], int]] = []  # places skipped, and at how many kept views
        self._rig: StereoCalibration | None = None
        self._rig_solve: RigSolve | None = None
        # the running calibration: one worker thread, off the frame loop
        self._executor: ThreadPoolExecutor | None = None
        self._future: Future | None = None
        self._running = False
        self._pending = False
        self._asked_at = 0
        self._generation = 0  # bumped by a drop: results of older view sets are stale
        self._solves = 0  # finished running calibrations (the map's version)
        self._calib_generation = 0
        size = session.image_size
        if options.guide and size is not None:
            self._start_guide(size)

    @property
    def rig_mode(self) -> bool:
        """A stereo session towards a depth target with pinhole lenses: the running calibration is the rig's."""
        t = self.options.target
        return (len(self.session.cameras) == 2 and t is not None and t.depth_error_m is not None
                and self.options.calibration.model is not LensModel.FISHEYE)

    def _start_guide(self, size: ImageSize) -> None:
        if self.rig_mode:
            assert self.options.target is not None  # rig_mode needs a depth target
            self._guide = RigGuide(self.board, size, target=self.options.target, model=self.options.calibration.model)
        else:
            self._guide = Guide(self.board, size, target=self.options.target, model=self.options.calibration.model)
        self._suggestion = self._start_pose(len(self.session))

    def _start_pose(self, n: int) -> Suggestion | None:
        g = self._guide
        if g is None:
            return None
        return g.plan(None, n) if isinstance(g, RigGuide) else g.start(n)

    # controls
    def request_keep(self) -> None:
        """Keep the next frame whose board is found whole, even if not still or new."""
        with self._lock:
            self._keep_requested = True

    def drop_last(self) -> KeptView | None:
        """Drop the last kept view (:meth:`drop`)."""
        with self._lock:
            views = self.session.views
            return self.drop(views[-1].index) if views else None

    def drop(self, index: int) -> KeptView | None:
        """Drop the kept view with this index: its images move to ``dropped/``, the calibration and the
        plan are made again without it. None when no kept view has that index."""
        with self._lock:
            order = [v.index for v in self.session.views]
            if index not in order:
                return None
            k = order.index(index)
            v = self.session.drop(index)
            self._features.pop(k)
            self._kept_dets.pop(k)
            self._generation += 1
            self._asked_at = -1  # recalibrate at the next chance
        if len(self.session) >= self.options.first:
            self.calibrate_soon()
        elif self._guide is not None:
            with self._lock:
                self._suggestion = self._start_pose(len(self.session))
        return v

    def skip(self) -> Suggestion | None:
        """The person cannot hold the suggested pose: no pose near it is proposed for the next three kept
        views, and another one is planned (in this thread). Returns it (None when not guiding)."""
        with self._lock:
            s, guide = self.suggestion, self._guide
            if s is None or guide is None:
                return None
            n = len(self.session)
            self._avoid.append((s.pose.centre, n))
            avoid = [c for c, at in self._avoid if n - at < 3]
            calib = self._calib if self._calib_generation == self._generation else None
            solve = self._rig_solve
        if isinstance(guide, RigGuide):
            plan = guide.plan(solve, n, avoid=avoid, seen_px=self.corners_seen(self.session.cameras[0]))
        else:
            plan = guide.plan(calib, n, avoid=avoid)
        with self._lock:
            if len(self.session) == n:
                self._suggestion = plan
        return plan

    def finish(self) -> None:
        self._finished.set()

    def close(self) -> None:
        """Wait for a running calibration and stop the worker thread (the capture stays readable)."""
        with self._lock:
            ex, self._executor = self._executor, None
        if ex is not None:
            ex.shutdown(wait=True)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def finished(self) -> bool:
        return self._finished.is_set()

    @property
    def calibration(self) -> MonoCalibration | None:
        return self._calib

    @property
    def suggestion(self) -> Suggestion | None:
        """The pose to hold next (guided captures), None while the next one is being planned."""
        with self._lock:
            s = self._suggestion
            return s if s is not None and s.step == len(self.session) else None

    # judging
    def process(self, frames: dict[str, Frame]) -> FrameOutcome:
        """Judge one frame (pair), keep it when the rule says so, and return why.

        Parameters
        ----------
        frames : dict of str to Frame
            One frame per session camera.

        Raises
        ------
        InputError
            When the cameras do not match the session's.
        """
        cams = self.session.cameras
        if sorted(frames) != sorted(cams):
            raise InputError(f"frames for cameras {sorted(frames)}, the session has {cams}")
        dets = {c: detect_board(frames[c].image, self.board, options=self.options.detect) for c in cams}
        first = frames[cams[0]]
        with self._lock:
            if self.options.guide and self._guide is None:  # the first frame says the image size
                self._start_guide(ImageSize.of(first.image))
            self._frames += 1
            self.latest = {c: (frames[c].image, dets[c]) for c in cams}
            outcome = self._judge(first, frames, dets)
            for c in cams:
                self._prev[c] = dets[c]
            self._watch(first, dets)
            self._last = outcome
            self.outcomes.append(outcome)
        if outcome.kept:
            self._maybe_calibrate()
        return outcome

    def _enough_points(self, c: str, d: Detection, i: int) -> FrameOutcome | None:
        rule = self.options.rule
        if not d.found:
            code = "partial" if d.status is DetectionStatus.PARTIAL else "no-board"
            return FrameOutcome(i, False, f"{c}: {d.reason or d.status.value}", code)
        if self.board.kind is BoardKind.CHARUCO:
            if len(d.ids) < rule.min_charuco_points:
                return FrameOutcome(i, False, f"{c}: only {len(d.ids)} ChArUco corners seen (a view needs "
                                    f"{rule.min_charuco_points})", "partial")
        elif len(d.ids) < rule.min_fraction * self.board.n_points:
            return FrameOutcome(i, False, f"{c}: only {len(d.ids)} of {self.board.n_points} board points seen",
                                "partial")
        return None

    def _judge(self, first: Frame, frames: dict[str, Frame], dets: dict[str, Detection]) -> FrameOutcome:
        o, i = self.options, first.index
        rule = o.rule
        forced = self._keep_requested
        for c, d in dets.items():
            short = self._enough_points(c, d, i)
            if short is not None:
                return short
        maybe = tuple(view_features(dets[c], self.board) for c in dets)
        if any(f is None for f in maybe):
            return FrameOutcome(i, False, "the board's outer corners are not all seen", "partial")
        feats = tuple(f for f in maybe if f is not None)
        motions = [board_motion(self._prev.get(c), d) for c, d in dets.items()]
        motion = None if any(m is None for m in motions) else max(m for m in motions if m is not None)
        if forced:
            self._keep_requested = False
            return self._keep(frames, dets, feats, motion, "kept on request")
        for c, d in dets.items():
            why = blur_reason(edge_widths(frames[c].image, d, self.board), ImageSize.of(frames[c].image), rule)
            if why is not None:
                return FrameOutcome(i, False, f"{c}: {why}", "blurred", feats, motion)
        if o.stills:
            return self._judge_still(frames, dets, feats)
        if motion is None:
            return FrameOutcome(i, False, "not known to be still yet (no board in the previous frame)", "moving",
                                feats, motion)
        if motion > rule.max_motion_px:
            return FrameOutcome(i, False, f"moving ({motion:.1f} px per frame > {rule.max_motion_px:g})", "moving",
                                feats, motion)
        if o.guide:
            s = self.suggestion
            if s is None:
                return FrameOutcome(i, False, "planning the next pose", "not-new", feats, motion)
            live = dets[self.session.cameras[0]]
            far, tilt = ghost_distance(live, s, self.board), ghost_tilt_error_deg(live, s, self.board)
            if far <= o.match_tolerance and tilt <= MATCH_TILT_DEG:
                return self._keep(frames, dets, feats, motion, f"matches the suggested pose ({s.pose.label}; "
                                  f"{100 * far:.0f} % of the diagonal and {tilt:.0f}° off)")
            why = (f"{100 * far:.0f} % of the diagonal from its outline (≤ {100 * o.match_tolerance:.0f} % keeps it)"
                   if far > o.match_tolerance else f"tilted {tilt:.0f}° from it (≤ {MATCH_TILT_DEG:.0f}° keeps it)")
            return FrameOutcome(i, False, f"not the suggested pose yet: {why}", "not-new", feats, motion)
        new, reason = novelty(feats, self._features, rule, [v.index for v in self.session.views])
        if new:
            return self._keep(frames, dets, feats, motion, reason)
        return FrameOutcome(i, False, reason, "not-new", feats, motion)

    def _judge_still(self, frames: dict[str, Frame], dets: dict[str, Detection],
                     feats: tuple[ViewFeatures, ...]) -> FrameOutcome:
        """A photo is new unless its board pose repeats a kept photo's (in every camera)."""
        first = frames[self.session.cameras[0]]
        tol = self.options.rule.same_pose_px
        for view, kept in zip(self.session.views, self._kept_view_dets()):
            if kept is not None and all(same_pose(dets[c], kept[c], tol) for c in dets):
                return FrameOutcome(first.index, False, f"the same board pose as kept view {view.index} "
                                    f"(corners within {tol:g} px): a copy adds nothing", "not-new", feats)
        return self._keep(frames, dets, feats, None, "new: a board pose no kept photo shows")

    def _kept_view_dets(self) -> list[dict[str, Detection] | None]:
        """The detections of the kept views (read back from the session for views kept before a resume)."""
        views = self.session.views
        for k, v in enumerate(views):
            if self._kept_dets[k] is None:
                dets = {}
                for c, rel in v.files.items():
                    r = read_image(self.session.folder / rel)
                    if r.image is not None:
                        dets[c] = detect_board(r.image, self.board, options=self.options.detect).replace(
                            name=str(self.session.folder / rel))
                self._kept_dets[k] = dets if len(dets) == len(v.files) else None
        return self._kept_dets

    def _keep(self, frames: dict[str, Frame], dets: dict[str, Detection], feats: tuple[ViewFeatures, ...],
              motion: float | None, reason: str) -> FrameOutcome:
        first = frames[self.session.cameras[0]]
        view = self.session.add({c: f.image for c, f in frames.items()}, frame=first.index, time_s=first.timestamp_s,
                                reason=reason, features=feats)
        self._features.append(feats)
        self._kept_dets.append({c: d.replace(name=str(self.session.folder / view.files[c])) for c, d in dets.items()})
        if self._guide is not None and len(self.session) < self.options.first:
            self._suggestion = self._start_pose(len(self.session))
        return FrameOutcome(first.index, True, reason, "kept", feats, motion, view.index)

    def _watch(self, first: Frame, dets: dict[str, Detection]) -> None:
        if self._first_t is None:
            self._first_t = first.timestamp_s
        if all(d.found for d in dets.values()):
            self._found_any, self._warning = True, None
            return
        if self._found_any:
            return
        self._misses.extend(d for d in dets.values() if not d.found)
        self._misses = self._misses[-300:]
        if first.timestamp_s - self._first_t >= self.options.never_found_s:
            self._warning = (f"no {self.board.spec} board found in {first.timestamp_s - self._first_t:.0f} s; "
                             f"the frames show {what_is_seen(self._misses)}")

    def _maybe_calibrate(self) -> None:
        n = len(self.session)
        o = self.options
        with self._lock:
            if n < o.first or (self._asked_at >= 0 and n - self._asked_at < o.every):
                return
            self._asked_at = n
        self.calibrate_soon()

    def calibrate_soon(self) -> None:
        """Start the running calibration (and the plan of the next pose) in the worker thread; returns at once.

        Only one calibration runs at a time: asked while one runs, another runs after it
        (on the views kept by then), so the latest result always catches up. The frame
        loop is never blocked; :meth:`status` shows the latest finished result.
        """
        with self._lock:
            if self._running:
                self._pending = True
                return
            if self._executor is None:
                self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="epipolar-calibrate")
            self._running, self._pending = True, False
            self._future = self._executor.submit(self._calibrate_job)

    def _calibrate_job(self) -> None:
        while True:
            try:
                self.calibrate_now()
            except BaseException:  # a bug: wait_for_calibration raises it
                with self._lock:
                    self._running = self._pending = False
                raise
            with self._lock:
                if not self._pending:
                    self._running = False
                    return
                self._pending = False

    @property
    def calibrating(self) -> bool:
        """Whether the running calibration is at work now."""
        with self._lock:
            return self._running

    def wait_for_calibration(self, timeout_s: float | None = None) -> MonoCalibration | None:
        """Wait until no running calibration is at work, and return the latest result.

        Used before the final calibration and by tests, so results do not depend on timing.

        Raises
        ------
        CalibrationError
            When the calibration is still running after ``timeout_s``.
        """
        end = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            with self._lock:
                fut, running = self._future, self._running
            if not running or fut is None:
                return self._calib
            try:
                fut.result(None if end is None else max(0.0, end - time.monotonic()))
            except TimeoutError:
                raise CalibrationError(f"the running calibration did not finish in {timeout_s:g} s") from None

    def calibrate_now(self) -> MonoCalibration | None:
        """Calibrate the kept views, in this thread, then plan the next pose (None when it cannot be done yet).

        The first camera's calibration (its map and its views' influence); in :attr:`rig_mode` the rig
        (``calibrate_stereo``, the target's range in its depth table), whose left camera's calibration
        is then the one returned.
        """
        cams = self.session.cameras
        with self._lock:
            generation = self._generation
            kept = list(zip(self.session.views, self._kept_view_dets()))
            n = len(kept)
        dets = [d for _, d in kept if d is not None]
        rig = solve = None
        calib: MonoCalibration | None = None
        if self.rig_mode:
            rig, solve = self._calibrate_rig([d[cams[0]] for d in dets], [d[cams[1]] for d in dets])
            calib = rig.left_calibration if rig is not None else None
        else:
            solve_mono = calibrate_auto if self.options.choose_model else calibrate_camera
            try:
                calib = solve_mono([d[cams[0]] for d in dets], self.board, options=self.options.calibration)
            except (CalibrationError, InputError):
                calib = None
        influence = {v.name: v.growth for v in view_influence(calib)} if calib is not None else {}
        with self._lock:
            avoid = [c for c, at in self._avoid if n - at < 3]
        plan = None
        if isinstance(self._guide, RigGuide):
            plan = self._guide.plan(solve, n, avoid=avoid, seen_px=np.concatenate([d[cams[0]].corners_px for d in dets])
                                    if dets else None)
        elif self._guide is not None:
            plan = self._guide.plan(calib, n, avoid=avoid)
        with self._lock:
            if generation != self._generation:
                return calib  # a view was dropped meanwhile: the pending run redoes it
            if calib is not None:
                self._calib, self._calib_generation, self._influence = calib, generation, influence
                self._rig, self._rig_solve = rig, solve
                self._solves += 1
            if plan is not None and len(self.session) == n:
                self._suggestion = plan
        return calib

    def _calibrate_rig(self, lefts: list[Detection], rights: list[Detection],
                       ) -> tuple[StereoCalibration | None, RigSolve | None]:
        """The rig of the kept pairs and a running solve of it for planning (either None when not possible)."""
        t = self.options.target
        assert t is not None and t.range_m is not None  # rig mode has a depth target
        model = self.options.calibration.model
        options = StereoOptions(model=model, ranges_m=tuple(sorted({*StereoOptions().ranges_m, float(t.range_m)})),
                                mono=self.options.calibration)
        try:
            rig = calibrate_stereo(lefts, rights, self.board, options=options)
        except (CalibrationError, InputError):
            return None, None
        try:
            solve = quick_rig_solve(lefts, rights, self.board, rig.rig.left, rig.rig.right, rig.rig.right_from_left,
                                    fisheye_terms=self.options.calibration.fisheye_terms)
        except (CalibrationError, InputError, np.linalg.LinAlgError):
            solve = None
        return rig, solve

    @property
    def rig(self) -> StereoCalibration | None:
        """The latest running rig calibration (:attr:`rig_mode`)."""
        return self._rig

    def _views_status(self) -> tuple[dict, ...]:
        calib = self._calib
        rms = {v.name: v.rms_px for v in calib.views} if calib is not None else {}
        cam = self.session.cameras[0]
        out = []
        for v in self.session.views:
            name = str(self.session.folder / v.files[cam])
            g = self._influence.get(name)
            out.append({"index": v.index, "files": dict(v.files), "reason": v.reason, "rms_px": rms.get(name),
                        "influence": None if g is None or not math.isfinite(g) else round(g, 4)})
        return tuple(out)

    def status(self) -> CaptureStatus:
        with self._lock:
            firsts = [f[0] for f in self._features]
            calib, target = self._calib, self.options.target
            unc, unit, done = None, "px", False
            if self.rig_mode and self._rig is not None and target is not None:
                unc, unit = depth_figure(self._rig, target), "m"
                done = may_stop(unc, target, self._rig.verdict, self._rig.reasons) \
                    and self._calib_generation == self._generation
            elif calib is not None:
                t = target or Target(std_px=1.0)
                unc = t.measure(calib)
                unit = t.unit
                # the latest finished result decides (views kept since only add to it), unless a
                # view it used was dropped since
                done = target is not None and may_stop(unc, target, calib.verdict, calib.reasons) \
                    and self._calib_generation == self._generation
            sug = None
            s = self.suggestion
            if s is not None:
                live = self.latest.get(self.session.cameras[0], (None, None))[1]
                sug = s.to_dict(self.board, live if live is not None and live.found else None)
                far = ghost_distance(live, s, self.board) if live is not None and live.found else math.inf
                tilt = ghost_tilt_error_deg(live, s, self.board) if live is not None and live.found else math.inf
                sug["distance"] = round(far, 4) if math.isfinite(far) else None
                sug["tilt_error_deg"] = round(tilt, 1) if math.isfinite(tilt) else None
                sug["matches"] = bool(far <= self.options.match_tolerance and tilt <= MATCH_TILT_DEG)
            umap = None
            if calib is not None and calib.uncertainty is not None:
                u = calib.uncertainty
                umap = {"sigma_px": [[None if not math.isfinite(x) else round(float(x), 4) for x in row]
                                     for row in u.sigma_px], "worst_px": finite_or_none(u.worst_px),
                        "p95_px": finite_or_none(u.p95_px), "version": self._solves}
            return CaptureStatus(frames=self._frames, kept=len(self.session), coverage=coverage_of(firsts),
                                 advice=sug["words"] if sug is not None else advice(firsts),
                                 last=self._last, verdict=calib.verdict.value if calib else None, uncertainty=unc,
                                 uncertainty_unit=unit, done=done, warning=self._warning,
                                 target=target.describe() if target else None, calibrating=self._running,
                                 suggestion=sug, views=self._views_status(), map=umap,
                                 limit=target.limit if target is not None else None)

    def corners_seen(self, camera: str) -> np.ndarray:
        """(N, 2): every corner of the kept views in one camera, pixels (the page's coverage overlay)."""
        with self._lock:
            dets = [d[camera] for d in self._kept_dets if d is not None and camera in d]
        return np.concatenate([d.corners_px for d in dets]) if dets else np.zeros((0, 2))


def run_capture(capture: Capture, read: Callable[[], dict[str, Frame] | None], *,
                max_frames: int | None = None, on_frame: Callable[[FrameOutcome], None] | None = None,
                stop_when_done: bool = True) -> str:
    """Feed frames to a capture until the target is met, the stream ends, or it is finished.

    The running calibration works in its own thread (:meth:`Capture.calibrate_soon`), so a
    slow calibration never holds up the frames; the stop-on-target check uses its latest
    finished result. Why it stopped, in words, is left in ``capture.stop_message``
    ("the video ended", "camera 0 stopped delivering frames; the session keeps its 7 views").

    Parameters
    ----------
    capture : Capture
    read : callable
        Returns the next frames (one per camera), or None at the end of the stream; raises
        :class:`~epipolar.sources.frames.DeviceStoppedError` when a live device stops
        delivering frames. A :class:`FrameReader` (:func:`single_reader`,
        :func:`stereo_reader`) also says what its end means.
    max_frames : int, optional
    on_frame : callable, optional
        Called with each :class:`FrameOutcome` (progress display).
    stop_when_done : bool

    Returns
    -------
    str
        Why it stopped: ``"target"``, ``"end"``, ``"finished"``, ``"max-frames"``,
        ``"device"`` (a device stopped delivering frames: the session is kept).
    """
    from epipolar.sources.frames import DeviceStoppedError

    n = 0
    while not capture.finished:
        if max_frames is not None and n >= max_frames:
            capture.stop_message = f"{max_frames} frames read"
            return "max-frames"
        try:
            frames = read()
        except DeviceStoppedError as exc:
            k = len(capture.session)
            capture.stop_message = f"{exc}; the session keeps its {k} view{'' if k == 1 else 's'}"
            capture.session.note(capture.stop_message)
            return "device"
        if frames is None:
            capture.stop_message = getattr(read, "end_message", "the source has no more frames")
            return "end"
        n += 1
        out = capture.process(frames)
        if on_frame is not None:
            on_frame(out)
        if stop_when_done and capture.status().done:
            capture.stop_message = "target met"
            return "target"
    capture.stop_message = "finished"
    return "finished"
