"""The per-pair work of run mode (and of batch runs), the pipeline that overlaps consecutive pairs,
and the calibration health check as a background worker.

- :class:`PairWork`: one raw pair in, its measurement out — rectify, match, refine, depth,
  sector distances, and (on request) the health figures. Built once, called per pair, from
  any thread (each thread gets its own matcher; the rectification maps are shared).
- :class:`PairPipeline`: overlaps consecutive pairs on the cores: up to ``depth`` pairs are
  measured at once in worker threads (OpenCV and NumPy release the GIL, so the matching of
  pair k+1 runs while pair k is refined), results come back in order.
- :class:`HealthWorker`: runs the health check (and, with auto-correct, the correction) on
  the latest pair offered, in a thread of its own at a lower scheduling priority, so a cycle
  never waits for it.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from epipolar.core.camera import ImageSize
from epipolar.core.checks import check_int
from epipolar.core.errors import EpipolarError, InputError
from epipolar.depth.disparity import DisparityOptions
from epipolar.depth.sectors import SectorDistance, check_n_sectors, sector_distances
from epipolar.depth.stereo_depth import DepthFrame, StereoDepth
from epipolar.sources.stereo import FramePair, PairSource

if TYPE_CHECKING:
    from epipolar.calibration.health import HealthOptions
    from epipolar.calibration.stereo_types import StereoCalibration
    from epipolar.stereo.rectification import Rectification
    from epipolar.stereo.rig import StereoRig

__all__ = ["HealthEvent", "HealthWorker", "PairMeasurement", "PairPipeline", "PairWork", "pipelined"]


log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class PairMeasurement:
    """What :class:`PairWork` made of one pair.

    Attributes
    ----------
    pair : FramePair
    frame : DepthFrame
        Rectified images, disparity, depth (measured pixels only), its sigma.
    sectors : tuple of SectorDistance
    health : HealthCheck or None
        The health figures of this pair (matches and their rectified offsets), when asked for.
    times_ms : dict of str to float
        ``rectify``, ``match`` (matching and refinement), ``depth``, ``sectors``, ``health``, ``total``.
    """

    pair: FramePair = field(repr=False)
    frame: DepthFrame = field(repr=False)
    sectors: tuple[SectorDistance, ...]
    health: Any = None
    times_ms: dict = field(default_factory=dict)


class PairWork:
    """Rectify, match, refine, depth, sectors (and health figures) of one raw pair.

    Parameters
    ----------
    rig : StereoRig
    rect : Rectification
        With a metric ``Q``.
    disparity : DisparityOptions, optional
        Default: the ``fast`` preset (run mode's).
    near_m, far_m : float or None
        Working range, metres (sets the disparity range); None: ``disparity``'s own range.
    calibration : StereoCalibration, optional
        Its depth uncertainty goes into the sigmas.
    n_sectors, percentile, rows, min_valid_fraction
        As :func:`~epipolar.depth.sectors.sector_distances`.
    health : HealthOptions, optional
        Options of the health figures (:func:`~epipolar.calibration.health.health_check`).

    Examples
    --------
    >>> work = PairWork(rig, rect, near_m=1.0, far_m=10.0)              # doctest: +SKIP
    >>> m = work(pair)                                                    # doctest: +SKIP
    >>> [s.distance_m for s in m.sectors]                                 # doctest: +SKIP
    """

    def __init__(self, rig: StereoRig, rect: Rectification, *, disparity: DisparityOptions | None = None,
                 near_m: float | None = 1.0, far_m: float | None = 10.0, calibration: StereoCalibration | None = None,
                 n_sectors: int = 9, percentile: float = 5.0, rows: tuple[float, float] = (0.0, 1.0),
                 min_valid_fraction: float = 0.02, health: HealthOptions | None = None) -> None:
        self.rig, self.rect = rig, rect
        self.disparity = DisparityOptions.preset("fast") if disparity is None else disparity
        self.near_m, self.far_m = near_m, far_m
        self.calibration = calibration
        self.n_sectors = check_n_sectors(n_sectors)
        self.percentile, self.rows, self.min_valid_fraction = percentile, rows, min_valid_fraction
        self.health_options = health
        self._local = threading.local()
        self.engine = self._engine()  # built here, so that a bad range fails before any cycle

    def _engine(self) -> StereoDepth:
        engine = getattr(self._local, "engine", None)
        if engine is None:
            engine = StereoDepth(self.rig, self.rect, options=self.disparity, near_m=self.near_m, far_m=self.far_m,
                                 calibration=self.calibration)
            self._local.engine = engine
        return engine

    def with_rig(self, rig: StereoRig, rect: Rectification) -> PairWork:
        """The same work for another rig (a corrected one)."""
        return PairWork(rig, rect, disparity=self.disparity, near_m=self.near_m, far_m=self.far_m,
                        calibration=self.calibration, n_sectors=self.n_sectors, percentile=self.percentile,
                        rows=self.rows, min_valid_fraction=self.min_valid_fraction, health=self.health_options)

    def check(self, pair: FramePair) -> None:
        """Refuse a pair that is not two 8-bit images of the rig's size.

        Raises
        ------
        InputError
            Naming the pair and the side.
        """
        for side, image, camera in (("left", pair.left, self.rig.left), ("right", pair.right, self.rig.right)):
            if not isinstance(image, np.ndarray) or image.ndim not in (2, 3) or image.size == 0:
                raise InputError(f"{pair.name}: the {side} image is not an image")
            if image.dtype != np.uint8:
                raise InputError(f"{pair.name}: the {side} image is {image.dtype}, expected 8-bit")
            if ImageSize.of(image) != camera.image_size:
                raise InputError(f"{pair.name}: the {side} image is {ImageSize.of(image)} but the rig's {side} camera "
                                 f"is {camera.image_size}")

    def __call__(self, pair: FramePair, *, health: bool = False) -> PairMeasurement:
        """Measure one raw pair.

        Raises
        ------
        InputError
            If an image is not 8-bit or not the rig's size.
        """
        t0 = time.perf_counter()
        self.check(pair)
        engine = self._engine()
        frame = engine(pair.left, pair.right)
        t1 = time.perf_counter()
        sectors = sector_distances(frame, n_sectors=self.n_sectors, percentile=self.percentile, rows=self.rows,
                                   min_valid_fraction=self.min_valid_fraction, sigma_fn=engine.sigma_at)
        t2 = time.perf_counter()
        times = {k: 1e3 * frame.time_s[k] for k in ("rectify", "match", "depth")}
        times["sectors"] = 1e3 * (t2 - t1)
        check = None
        if health:
            from epipolar.calibration.health import health_check

            check = health_check(self.rig, self.rect, pair.left, pair.right, options=self.health_options)
            times["health"] = 1e3 * (time.perf_counter() - t2)
        times["total"] = 1e3 * (time.perf_counter() - t0)
        return PairMeasurement(pair=pair, frame=frame, sectors=sectors, health=check, times_ms=times)


@dataclass
class _Job:
    pair: FramePair | None
    future: Future | None
    start: float  # perf_counter when its acquisition began
    acquire_ms: float
    error: EpipolarError | None = None
    ended: bool = False


class PairPipeline:
    """Up to ``depth`` pairs measured at once in worker threads; results taken in order.

    The caller reads the pairs (in its own order and with its own failure handling) and
    :meth:`submit`-s them; :meth:`take` waits for the oldest. A read failure or the end of
    the source is queued in its place with :meth:`submit_failure` / :meth:`submit_end`,
    so it reaches the caller after the pairs read before it.

    Parameters
    ----------
    work : callable
        ``work(pair) -> result``, called in a worker thread; its EpipolarError is the job's
        outcome.
    depth : int
        Pairs in flight (2: pair k+1 is matched while pair k is refined).
    """

    def __init__(self, work: Callable[[FramePair], Any], *, depth: int = 2) -> None:
        self.depth = check_int(depth, "depth", low=1, high=16, what="a whole number from 1 to 16")
        self.work = work
        self._pool = ThreadPoolExecutor(max_workers=self.depth, thread_name_prefix="epipolar-cycle")
        self._jobs: deque[_Job] = deque()

    def __len__(self) -> int:
        return len(self._jobs)

    @property
    def full(self) -> bool:
        return len(self._jobs) >= self.depth

    @property
    def blocked(self) -> bool:
        """A failure or the end is queued: nothing more is read until it is taken."""
        return any(j.error is not None or j.ended for j in self._jobs)

    def submit(self, pair: FramePair, *, start: float, acquire_ms: float,
               work: Callable[[FramePair], Any] | None = None) -> None:
        fn = self.work if work is None else work
        self._jobs.append(_Job(pair, self._pool.submit(fn, pair), start, acquire_ms))

    def submit_failure(self, error: EpipolarError, *, start: float, acquire_ms: float) -> None:
        self._jobs.append(_Job(None, None, start, acquire_ms, error=error))

    def submit_end(self, *, start: float, acquire_ms: float) -> None:
        self._jobs.append(_Job(None, None, start, acquire_ms, ended=True))

    def take(self) -> tuple[_Job, Any, EpipolarError | None]:
        """The oldest job, its result (None on failure) and its error (None on success)."""
        job = self._jobs.popleft()
        if job.future is None:
            return job, None, job.error
        try:
            return job, job.future.result(), None
        except EpipolarError as exc:
            return job, None, exc

    def close(self) -> None:
        """Wait for the jobs in flight (each is one pair's work) and stop the workers."""
        for job in self._jobs:
            if job.future is not None:
                job.future.cancel()
        self._pool.shutdown(wait=True)
        self._jobs.clear()


def pipelined(source: PairSource, work: Callable[[FramePair], Any], *,
              depth: int = 2) -> Iterator[tuple[FramePair | None, Any, EpipolarError | None]]:
    """``(pair, result, error)`` for every pair of a recorded source, ``depth`` pairs measured at once.

    A pair that cannot be read gives ``(None, None, error)`` and reading goes on (a recording
    skips a bad file); a pair whose work fails gives ``(pair, None, error)``.

    Examples
    --------
    >>> work = PairWork(rig, rect)                                     # doctest: +SKIP
    >>> for pair, m, error in pipelined(open_pairs("l/", "r/"), work):  # doctest: +SKIP
    ...     print(pair.name, m.sectors[4].distance_m if m else error)
    """
    pipe = PairPipeline(work, depth=depth)
    done = False
    try:
        while True:
            while not done and not pipe.full:
                t = time.perf_counter()
                try:
                    pair = source.read()
                except EpipolarError as exc:
                    pipe.submit_failure(exc, start=t, acquire_ms=1e3 * (time.perf_counter() - t))
                    continue
                if pair is None:
                    done = True
                    break
                pipe.submit(pair, start=t, acquire_ms=1e3 * (time.perf_counter() - t))
            if not len(pipe):
                return
            job, result, error = pipe.take()
            yield job.pair, result, error
    finally:
        pipe.close()


# The health check in the background
@dataclass(frozen=True, kw_only=True)
class HealthEvent:
    """A health check finished by :class:`HealthWorker`.

    Attributes
    ----------
    status : object or None
        What the monitor returned (``.status``, ``.summary``); None when the check failed.
    error : str
        Why the check failed ('' when it did not).
    cycle : int
        The cycle whose pair was checked.
    generation : int
        The monitor it came from (a new one after each correction).
    correction : object or None
        A correction the worker made after a suspect verdict (with auto-correct), applied or
        with its refusal.
    seconds : float
        How long the check took.
    """

    status: Any
    error: str
    cycle: int
    generation: int
    correction: Any = None
    seconds: float = math.nan


def _lower_priority(nice: int) -> None:
    """Initializer of the check process: a lower scheduling priority (where the system allows it)."""
    with contextlib.suppress(AttributeError, OSError, ValueError):
        os.nice(int(nice))


def _warm_up() -> bool:
    """Import what a check and a correction need, so that the first check does not wait for it."""
    import epipolar.calibration.correction  # noqa: F401
    import epipolar.calibration.health  # noqa: F401

    return True


class HealthWorker:
    """Checks the calibration on the latest pair offered, off the cycles, never in one.

    :meth:`offer` hands a pair over without waiting: while a check runs, a newer offer
    replaces the one waiting (so the check is always of the latest pair). :meth:`poll`
    returns the checks finished since. The heavy part of a check (feature matching, and the
    correction's fit) runs in a **separate process** at a lower scheduling priority (``nice``
    +10), where the system allows it: it shares neither the cycles' cores when they want them
    nor their interpreter lock (a check in a thread holds the lock between its NumPy and
    OpenCV calls, and a low-priority thread that holds it stalls the cycles). A monitor
    without ``check_images``/``add`` (or a system where the process cannot start) is run in
    this worker's thread instead.

    Parameters
    ----------
    monitor : object with ``update(left, right)``
        A :class:`~epipolar.calibration.health.HealthMonitor` is checked in the process.
    correct : callable, optional
        ``correct(monitor, status, run) -> correction or None``: called after each check
        (run mode's auto-correct); ``run(fn, *args, **kwargs)`` runs ``fn`` where the check ran.
    nice : int
        Added to the niceness of the check (0: leave it).
    process : bool
        Run the checks in a separate process (False: in this worker's thread).
    """

    def __init__(self, monitor: Any, *, correct: Callable[[Any, Any, Callable], Any] | None = None, nice: int = 10,
                 process: bool = True) -> None:
        self.monitor = monitor
        self.generation = 0
        self._correct = correct
        self._nice = int(nice)
        self._process = bool(process)
        self._pool: Any = None  # a ProcessPoolExecutor once started
        self._lock = threading.Condition()
        self._pending: tuple[np.ndarray, np.ndarray, int] | None = None
        self._events: list[HealthEvent] = []
        self._busy = False
        self._closed = False
        self.n_checks = 0
        self._thread = threading.Thread(target=self._loop, name="epipolar-health", daemon=True)
        self._thread.start()

    def offer(self, left: np.ndarray, right: np.ndarray, cycle: int) -> None:
        """Queue this pair for the next check (replacing one that waits); returns at once."""
        with self._lock:
            self._pending = (left, right, int(cycle))
            self._lock.notify_all()

    def replace_monitor(self, monitor: Any) -> None:
        """Check with another monitor from now on (after a correction); results of the old one are dropped."""
        with self._lock:
            self.monitor = monitor
            self.generation += 1
            self._pending = None
            self._events = [e for e in self._events if e.generation == self.generation]

    def poll(self) -> list[HealthEvent]:
        """The checks finished since the last poll, oldest first (of the current monitor only)."""
        with self._lock:
            events = [e for e in self._events if e.generation == self.generation]
            self._events = []
        return events

    @property
    def idle(self) -> bool:
        with self._lock:
            return not self._busy and self._pending is None

    def wait_idle(self, timeout_s: float) -> bool:
        """Wait until no check runs or waits (at the end of a run); False if it timed out."""
        deadline = time.monotonic() + timeout_s
        with self._lock:
            while self._busy or self._pending is not None:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._lock.wait(left)
        return True

    def close(self) -> None:
        with self._lock:
            self._closed = True
            self._pending = None
            self._lock.notify_all()
        self._thread.join(timeout=60.0)
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None

    def run(self, fn: Callable, *args: Any, **kwargs: Any) -> Any:
        """``fn(*args, **kwargs)`` in the check process (or here when there is none)."""
        if self._process:
            from concurrent.futures import ProcessPoolExecutor
            from concurrent.futures.process import BrokenProcessPool

            try:
                if self._pool is None:
                    import multiprocessing

                    self._pool = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"),
                                                     initializer=_lower_priority, initargs=(self._nice,))
                return self._pool.submit(fn, *args, **kwargs).result()
            except (BrokenProcessPool, OSError, RuntimeError) as exc:
                log.warning("the calibration health check runs in a thread: no separate process (%s)", exc)
                self._process = False
                if self._pool is not None:
                    self._pool.shutdown(wait=False, cancel_futures=True)
                    self._pool = None
                self._lower_this_thread()
        return fn(*args, **kwargs)

    def _lower_this_thread(self) -> None:
        if self._nice:
            with contextlib.suppress(AttributeError, OSError, ValueError):
                os.setpriority(os.PRIO_PROCESS, threading.get_native_id(),
                               os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) + self._nice)

    def _check(self, monitor: Any, left: np.ndarray, right: np.ndarray) -> Any:
        if self._process and callable(getattr(monitor, "add", None)) and callable(getattr(monitor, "check_images", None)):
            from epipolar.calibration.health import health_check

            monitor.check_images(left, right)
            return monitor.add(self.run(health_check, monitor.rig, monitor.rectification, left, right,
                                        options=monitor.options))
        return monitor.update(left, right)

    def _loop(self) -> None:
        if self._process:
            with contextlib.suppress(EpipolarError):
                self.run(_warm_up)  # the process starts now, while the first cycles run
        if not self._process:
            self._lower_this_thread()
        while True:
            with self._lock:
                while self._pending is None and not self._closed:
                    self._lock.wait()
                if self._closed:
                    return
                pending = self._pending
                assert pending is not None  # waited for above
                left, right, cycle = pending
                self._pending = None
                self._busy = True
                monitor, generation = self.monitor, self.generation
            t = time.perf_counter()
            status, error, correction = None, "", None
            try:
                status = self._check(monitor, left, right)
                if self._correct is not None:
                    correction = self._correct(monitor, status, self.run)
            except EpipolarError as exc:
                error = str(exc)
            except Exception as exc:  # a bug in a check must not end the run: say it, loudly
                log.exception("the calibration health check failed")
                error = f"the check failed unexpectedly ({type(exc).__name__}: {exc})"
            event = HealthEvent(status=status, error=error, cycle=cycle, generation=generation,
                                correction=correction, seconds=time.perf_counter() - t)
            with self._lock:
                self.n_checks += 1
                self._events.append(event)
                self._busy = False
                self._lock.notify_all()
