"""Guided calibration capture: keep only views that add information, and say when to stop.

A capture watches a stream of frames (one camera, or the two of a stereo pair), looks for
the board in each, and keeps a frame only when

1. the board is found, whole, in every view needed;
2. it is **sharp**: the detector's edge width (``sharpness_px``) is at most
   ``KeepRule.max_sharpness_px``;
3. it is **still**: the board's corners moved at most ``KeepRule.max_motion_px`` (mean,
   full-resolution pixels) since the previous frame, so rolling shutter and motion blur
   have not bent it;
4. it is **new**: its features ``(x, y, size, skew)`` — computed exactly as ROS's
   ``camera_calibration`` does — are more than ``KeepRule.min_distance`` (0.2, ROS's value)
   away in L1 distance from every kept view, **or** its corners reach a cell of a 4x4 grid
   over the image that no kept view has reached (image corners and edges are where the
   distortion terms are decided, and ROS's distance alone can call a view at the image
   corner "old" when a view of similar mean position but smaller size was kept).

So every view ROS would keep is kept here too (the same distance test), plus the views that
extend the image coverage; and views ROS would keep but that are blurred are refused.

Kept frames go to a :class:`Session` folder as they are taken (images first, then the
manifest, both written atomically), so an interruption loses nothing already kept. A
running calibration every few kept views gives a verdict and the predicted uncertainty of
fx, fy, cx, cy; the capture is done when that meets a :class:`Target`.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Self

import numpy as np

from epipolar.calibration.capture_rules import (
    Coverage,
    FrameOutcome,
    KeepRule,
    Target,
    ViewFeatures,
    advice,
    board_motion,
    coverage_of,
    view_features,
)
from epipolar.calibration.mono import calibrate_camera
from epipolar.calibration.session import KeptView, Session
from epipolar.calibration.types import CalibrationOptions, MonoCalibration
from epipolar.core.checks import check_int
from epipolar.core.errors import CalibrationError, InputError
from epipolar.detection.detect import detect_board
from epipolar.detection.types import Detection, DetectionStatus, DetectOptions
from epipolar.sources.frames import Frame
from epipolar.sources.images import read_image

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
    """

    rule: KeepRule = field(default_factory=KeepRule)
    target: Target | None = None
    calibrate_every: int = 3
    min_views: int = 6
    calibration: CalibrationOptions = field(default_factory=lambda: CalibrationOptions(holdout_folds=5))
    detect: DetectOptions = field(default_factory=DetectOptions)
    never_found_s: float = 30.0

    def __post_init__(self) -> None:
        for name, low in (("calibrate_every", 1), ("min_views", 3)):
            v = getattr(self, name)
            check_int(v, f"CaptureOptions.{name}", low=low)
        if not (math.isfinite(self.never_found_s) and self.never_found_s > 0):
            raise InputError(f"CaptureOptions.never_found_s: expected a positive number, got {self.never_found_s!r}")


@dataclass(frozen=True, kw_only=True)
class CaptureStatus:
    """What the live display shows.

    Attributes
    ----------
    frames : int
        Frames seen.
    kept : int
    coverage : Coverage
    advice : str
    last : FrameOutcome or None
    verdict : str or None
        Of the last running calibration.
    uncertainty : float or None
        The target's figure (px, or metres of depth error), or the intrinsics std in px
        when no target was given.
    uncertainty_unit : str
    done : bool
        The target is met (by the latest finished running calibration).
    warning : str or None
        A board not found for ``never_found_s``: what the frames show instead.
    target : str or None
        The target, in words.
    calibrating : bool
        A running calibration is at work (its result is not shown yet).
    """

    frames: int
    kept: int
    coverage: Coverage
    advice: str
    last: FrameOutcome | None
    verdict: str | None
    uncertainty: float | None
    uncertainty_unit: str
    done: bool
    warning: str | None
    target: str | None = None
    calibrating: bool = False

    def to_dict(self) -> dict:
        last = None
        if self.last is not None:
            last = {"index": self.last.index, "kept": self.last.kept, "reason": self.last.reason, "code": self.last.code}
        return {"frames": self.frames, "kept": self.kept, "coverage": self.coverage.to_dict(), "advice": self.advice,
                "last": last, "verdict": self.verdict, "uncertainty": self.uncertainty,
                "uncertainty_unit": self.uncertainty_unit, "done": self.done, "warning": self.warning,
                "target": self.target, "calibrating": self.calibrating}


def _what_is_seen(detections: Sequence[Detection]) -> str:
    """In words, what frames without the board show: nothing, a partial board, another board."""
    counts: dict[DetectionStatus, int] = {}
    example: dict[DetectionStatus, str] = {}
    for d in detections:
        counts[d.status] = counts.get(d.status, 0) + 1
        if d.reason and d.status not in example:
            example[d.status] = d.reason
    if not counts:
        return "no frames"
    words = {DetectionStatus.NO_BOARD: "nothing like a board", DetectionStatus.PARTIAL: "a partial board",
             DetectionStatus.WRONG_BOARD: "a board of other dimensions", DetectionStatus.WRONG_LAYOUT: "another board layout",
             DetectionStatus.BLURRED: "nothing sharp (blurred, out of focus or covered)",
             DetectionStatus.TOO_FEW_POINTS: "too few board points"}
    top = max(counts, key=lambda s: counts[s])
    text = f"{words.get(top, top.value)} in {counts[top]} of {len(detections)} frames"
    if top in example:
        text += f" ({example[top]})"
    return text


class Capture:
    """The live capture: judge each frame, keep the good new ones, calibrate as it goes.

    Thread-safe: a web page may call :meth:`request_keep`, :meth:`drop_last`,
    :meth:`finish` and :meth:`status` while another thread feeds :meth:`process`.

    Parameters
    ----------
    session : Session
    options : CaptureOptions
    """

    def __init__(self, session: Session, *, options: CaptureOptions = CaptureOptions()) -> None:
        self.session = session
        self.board = session.board
        self.options = options
        self._lock = threading.RLock()
        self._features = [v.features for v in session.views]
        self._prev: dict[str, Detection] = {}
        self._frames = 0
        self._last: FrameOutcome | None = None
        self._keep_requested = False
        self._finished = threading.Event()
        self._calib: MonoCalibration | None = None
        self._calib_at = 0
        self._first_t: float | None = None
        self._found_any = False
        self._misses: list[Detection] = []
        self._warning: str | None = None
        self.latest: dict[str, tuple[np.ndarray, Detection]] = {}
        self.outcomes: list[FrameOutcome] = []
        self.stop_message: str | None = None
        # the running calibration: one worker thread, off the frame loop
        self._executor: ThreadPoolExecutor | None = None
        self._future: Future | None = None
        self._running = False
        self._pending = False
        self._asked_at = 0
        self._generation = 0  # bumped by drop_last: results of older view sets are stale
        self._calib_generation = 0

    # controls
    def request_keep(self) -> None:
        """Keep the next frame whose board is found whole, even if not still or new."""
        with self._lock:
            self._keep_requested = True

    def drop_last(self) -> KeptView | None:
        with self._lock:
            v = self.session.drop_last()
            if v is not None:
                self._features.pop()
                self._generation += 1
                self._calib_at = -1  # recalibrate at the next chance
                self._asked_at = -1
            return v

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

    def _judge(self, first: Frame, frames: dict[str, Frame], dets: dict[str, Detection]) -> FrameOutcome:
        rule, i = self.options.rule, first.index
        forced = self._keep_requested
        for c, d in dets.items():
            if not d.found:
                code = "partial" if d.status is DetectionStatus.PARTIAL else "no-board"
                return FrameOutcome(i, False, f"{c}: {d.reason or d.status.value}", code)
            if len(d.ids) < rule.min_fraction * self.board.n_points:
                return FrameOutcome(i, False, f"{c}: only {len(d.ids)} of {self.board.n_points} board points seen",
                                    "partial")
        maybe = tuple(view_features(dets[c], self.board) for c in dets)
        if any(f is None for f in maybe):
            return FrameOutcome(i, False, "the board's outer corners are not all seen", "partial")
        feats = tuple(f for f in maybe if f is not None)
        motions = [board_motion(self._prev.get(c), d) for c, d in dets.items()]
        motion = None if any(m is None for m in motions) else max(m for m in motions if m is not None)
        if forced:
            self._keep_requested = False
            return self._keep(frames, feats, motion, "kept on request")
        for c, d in dets.items():
            # values far beyond any blur are OpenCV's "could not be measured", not a verdict
            if d.sharpness_px is not None and rule.max_sharpness_px < d.sharpness_px < 100.0:
                return FrameOutcome(i, False, f"{c}: blurred (edge width {d.sharpness_px:.1f} px > "
                                    f"{rule.max_sharpness_px:g})", "blurred", feats, motion)
        if motion is None:
            return FrameOutcome(i, False, "not known to be still yet (no board in the previous frame)", "moving",
                                feats, motion)
        if motion > rule.max_motion_px:
            return FrameOutcome(i, False, f"moving ({motion:.1f} px per frame > {rule.max_motion_px:g})", "moving",
                                feats, motion)
        if not self._features:
            return self._keep(frames, feats, motion, "new: the first view")
        dist = [max(f.distance(k) for f, k in zip(feats, kept)) for kept in self._features]
        j = int(np.argmin(dist))
        if dist[j] > rule.min_distance:
            return self._keep(frames, feats, motion, f"new: {dist[j]:.2f} from the nearest kept view "
                              f"(> {rule.min_distance:g})")
        if rule.use_coverage:
            reached = {c for kept in self._features for c in kept[0].cells}
            fresh = set(feats[0].cells) - reached
            if fresh:
                return self._keep(frames, feats, motion, f"new: reaches {len(fresh)} image cell(s) no kept view reached")
        return FrameOutcome(i, False, f"not new: {dist[j]:.2f} from kept view {self.session.views[j].index} "
                            f"(≤ {rule.min_distance:g})", "not-new", feats, motion)

    def _keep(self, frames: dict[str, Frame], feats: tuple[ViewFeatures, ...], motion: float | None,
              reason: str) -> FrameOutcome:
        first = frames[self.session.cameras[0]]
        view = self.session.add({c: f.image for c, f in frames.items()}, frame=first.index, time_s=first.timestamp_s,
                                reason=reason, features=feats)
        self._features.append(feats)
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
                             f"the frames show {_what_is_seen(self._misses)}")

    def _maybe_calibrate(self) -> None:
        n = len(self.session)
        o = self.options
        with self._lock:
            if n < o.min_views or (self._asked_at >= 0 and n - self._asked_at < o.calibrate_every):
                return
            self._asked_at = n
        self.calibrate_soon()

    def calibrate_soon(self) -> None:
        """Start the running calibration in the worker thread; returns at once.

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
        """Calibrate the first camera from the kept views, in this thread (None when it cannot be done yet)."""
        with self._lock:
            paths = self.session.image_paths(self.session.cameras[0])
            n = len(paths)
            generation = self._generation
        dets = []
        for p in paths:
            r = read_image(p)
            if r.image is not None:
                dets.append(detect_board(r.image, self.board, options=self.options.detect).replace(name=str(p)))
        try:
            calib = calibrate_camera(dets, self.board, options=self.options.calibration)
        except (CalibrationError, InputError):
            return None
        with self._lock:
            self._calib, self._calib_at, self._calib_generation = calib, n, generation
        return calib

    def status(self) -> CaptureStatus:
        with self._lock:
            firsts = [f[0] for f in self._features]
            calib, target = self._calib, self.options.target
            unc, unit, done = None, "px", False
            if calib is not None:
                t = target or Target(std_px=1.0)
                unc = t.measure(calib)
                unit = "px" if t.depth_error_m is None else "m"
                # the latest finished result decides (views kept since only add to it), unless a
                # view it used was dropped since
                done = target is not None and unc <= target.limit and calib.verdict.value != "poor" \
                    and self._calib_generation == self._generation
            return CaptureStatus(frames=self._frames, kept=len(self.session), coverage=coverage_of(firsts),
                                 advice=advice(firsts), last=self._last,
                                 verdict=calib.verdict.value if calib else None, uncertainty=unc, uncertainty_unit=unit,
                                 done=done, warning=self._warning,
                                 target=target.describe() if target else None, calibrating=self._running)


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
