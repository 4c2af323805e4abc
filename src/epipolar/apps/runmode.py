"""Run mode: the stereo distance sensor of a vehicle, one cycle per signal.

:class:`RunMode` runs cycles on a trigger (:mod:`~epipolar.apps.triggers`): each acquires a pair,
measures it (:class:`~epipolar.apps.pipeline.PairWork`: rectify, match, depth, sectors), and
atomically rewrites the distances file (:func:`~epipolar.io.distances.write_distances`), keeping
it valid through every failure; the health check runs off the loop
(:mod:`~epipolar.apps.run_health`). Its options and results are in :mod:`~epipolar.apps.run_types`,
the signals that stop it in :mod:`~epipolar.apps.run_signals`. Where this sits in the package:
docs/architecture.md; the sectors, the file and its uncertainty: docs/run-mode.md.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import signal
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from epipolar.apps.pipeline import PairPipeline, PairWork
from epipolar.apps.run_health import RunHealth
from epipolar.apps.run_options import DEFAULT_RANGE_M
from epipolar.apps.run_signals import STOP_SIGNALS, StopRequested, stop_on_signals
from epipolar.apps.run_types import (
    EXIT_INTERRUPTED,
    EXIT_SOURCE_FAILED,
    CycleResult,
    HealthMonitorLike,
    RunOptions,
    RunSummary,
)
from epipolar.apps.show import render_show
from epipolar.apps.triggers import ContinuousTrigger, continuous_trigger
from epipolar.calibration.setups import RigLike, stereo_setup
from epipolar.core.clock import utc_ms
from epipolar.core.errors import EpipolarError, InputError
from epipolar.core.files import write_image
from epipolar.depth.disparity import DisparityOptions
from epipolar.depth.search_range import choose_range
from epipolar.depth.sectors import SectorDistance, empty_sectors
from epipolar.depth.stereo_depth import DepthFrame, StereoDepth
from epipolar.io.distances import DistancesReport, Status, one_line, write_distances
from epipolar.sources.stereo import ArrayPairSource, FramePair, PairSource
from epipolar.stereo.rectification import Rectification

if TYPE_CHECKING:
    from epipolar.calibration.stereo_types import StereoCalibration
    from epipolar.stereo.rig import StereoRig

__all__ = [
    "CycleResult", "EXIT_INTERRUPTED", "EXIT_SOURCE_FAILED", "HealthMonitorLike", "RunMode", "RunOptions",
    "RunSummary", "STOP_SIGNALS", "time_cycles",
]


log = logging.getLogger(__name__)


class RunMode:
    """The run loop: cycles on a trigger, the distances file kept valid through failures.

    Parameters
    ----------
    rig : StereoSetup, StereoRig or StereoCalibration
        A setup (``epipolar.open_rig``) carries its rectification, calibration record,
        corrections and file name; the keywords below complete a bare rig.
    out : path
        The distances file.
    source : PairSource or callable returning one
        A callable (``lambda: open_pairs(...)``) lets the run open the source as a cycle
        (a camera that is not there yet is a failed cycle, not a crash) and open it again
        after a device failure.
    rect : Rectification, optional
        Default: Bouguet's from the rig.
    calibration : StereoCalibration, optional
        Its depth uncertainty goes into the sigmas.
    options : RunOptions, optional
    monitor : HealthMonitorLike, optional
        Calibration health monitor; None: no health check. It runs in a background thread
        (:class:`~epipolar.apps.pipeline.HealthWorker`) on the latest good pair when due,
        and its verdict reaches the file from the next cycle on. With ``auto_correct`` it
        must be a :class:`~epipolar.calibration.health.HealthMonitor`.
    rig_path : str
        What the file's ``rig`` line says (and, with ``auto_correct``, the input rig file,
        which the corrected rig never replaces).
    corrections : sequence of CorrectionRecord
        The corrections the input rig file already records (kept in a corrected rig).
    sleep : callable
        Waits between retries (tests pass a no-op).

    Raises
    ------
    InputError
        Bad options; ``auto_correct`` without a health monitor, or when the corrected rig's
        path (``<out stem>.corrected-rig.json`` beside the distances file) is the input rig,
        a link or not a regular file.

    Examples
    --------
    >>> run = RunMode(rig, "distances.txt", lambda: open_pairs("0", "1"))       # doctest: +SKIP
    >>> summary = run.run(period_trigger(0.5))                                  # doctest: +SKIP
    """

    def __init__(self, rig: RigLike, out: str | os.PathLike, source: PairSource | Callable[[], PairSource], *,
                 rect: Rectification | None = None, calibration: StereoCalibration | None = None,
                 options: RunOptions | None = None, monitor: HealthMonitorLike | None = None, rig_path: str = "",
                 corrections: Sequence[Any] = (), sleep: Callable[[float], None] = time.sleep) -> None:
        self.options = RunOptions() if options is None else options
        if not isinstance(self.options, RunOptions):
            raise InputError(f"options: expected RunOptions, got {type(self.options).__name__}")
        if monitor is not None and not callable(getattr(monitor, "update", None)):
            raise InputError(f"monitor: expected an object with update(left, right), got {type(monitor).__name__}")
        setup = stereo_setup(rig, rectification=rect, calibration=calibration)
        rig = self.rig = setup.rig
        self.rect = setup.rectification
        self.calibration = setup.calibration
        rig_path = rig_path or setup.source
        corrections = tuple(corrections) or setup.corrections
        o = self.options
        disparity = DisparityOptions.preset(o.preset) if o.disparity is None else o.disparity
        self.range = choose_range(self.rect, disparity, near_m=o.near_m, far_m=o.far_m, default_m=DEFAULT_RANGE_M,
                                  auto=False)
        near_m, far_m = self.range.engine_range()
        self.work = PairWork(rig, self.rect, disparity=self.range.options, near_m=near_m, far_m=far_m,
                             calibration=self.calibration, n_sectors=o.n_sectors, percentile=o.percentile,
                             rows=o.rows, min_valid_fraction=o.min_valid_fraction)
        self.near_m, self.far_m = self.range.span_m(self.rect)
        self.out = Path(out)
        self.monitor = monitor
        self.rig_path = str(rig_path)
        self._sleep = sleep
        self._open: Callable[[], PairSource] | None
        self._reader: PairSource | None
        if isinstance(source, PairSource):
            self._open, self._reader = None, source
        elif callable(source):
            self._open, self._reader = source, None
        else:
            raise InputError(f"source: expected a PairSource or a function that opens one, got "
                             f"{type(source).__name__}")
        self.cycle_count = 0
        self.good_cycles = 0
        self._last_good: DistancesReport | None = None
        self._last_report: DistancesReport | None = None
        self._end_message = ""
        process = o.health_process
        if process is None:
            process = o.max_cycles is None or o.max_cycles > 50
        self.health = RunHealth(monitor, rig, self.rect, self.out, every=o.health_every, auto_correct=o.auto_correct,
                                process=process, rig_path=self.rig_path, corrections=corrections)

    @property
    def corrected_rig_path(self) -> Path:
        """Where ``auto_correct`` writes the corrected rig: ``<out stem>.corrected-rig.json`` beside ``out``."""
        return self.health.corrector.path

    @property
    def corrections_applied(self) -> list[Any]:
        """The corrections applied during this run (:class:`~epipolar.calibration.correction.RigCorrection`)."""
        return self.health.applied

    @property
    def health_checks(self) -> int:
        """Health checks finished and taken into the file so far."""
        return self.health.checks

    @property
    def time_from(self) -> str:
        """Where the pairs' recording times come from, in words ("" for cameras, or before the first read)."""
        return self._reader.time_from if self._reader is not None else ""

    @property
    def engine(self) -> StereoDepth:
        """The depth engine of the current rig (rectification maps, matcher)."""
        return self.work.engine

    # --- one cycle ------------------------------------------------------------------------
    def _report(self, *, cycle: int, status: Status, detail: str, cycle_ms: float,
                data: DistancesReport | None = None, sectors=None, data_time=None,
                recording_s: float | None = None) -> DistancesReport:
        o = self.options
        if data is not None:
            sectors, data_cycle, data_time, recording_s = data.sectors, data.data_cycle, data.data_time, \
                data.data_recording_s
        elif sectors is not None:
            data_cycle = cycle
        else:
            sectors, data_cycle, data_time = empty_sectors(self.rect, o.n_sectors), None, None
        health = self.health.line
        return DistancesReport(time=utc_ms(), cycle=cycle, rig=self.rig_path, status=status, detail=detail,
                               health=health, data_cycle=data_cycle, data_time=data_time,
                               cycle_ms=cycle_ms, near_m=self.near_m, far_m=self.far_m, rows=o.rows,
                               percentile=float(o.percentile), sectors=sectors, data_recording_s=recording_s)

    def write_startup(self) -> DistancesReport:
        """Write the start-up file (cycle 0, ``no-data``), so no earlier run's file is taken as fresh."""
        report = self._report(cycle=0, status=Status.NO_DATA, detail="waiting for the first cycle", cycle_ms=math.nan)
        write_distances(self.out, report)
        return report

    def _take_health(self, *, corrections: bool = True) -> None:
        """Apply the health checks finished since the last cycle; switch to a corrected rig if one came."""
        switch = self.health.take(calibration=self.calibration, corrections=corrections)
        if switch is not None:
            fix, self.work, self.calibration = switch
            self.rig, self.rect, self.monitor = fix.rig, fix.rectification, self.health.monitor

    def _drop_live_reader(self) -> None:
        if self._reader is not None and self._reader.live and self._open is not None:
            self._reader.close()  # a device is opened again on the next attempt
            self._reader = None

    def _acquire(self) -> tuple[FramePair | None, str, bool, float]:
        """Read one pair: ``(pair, message, ended, milliseconds)``; a failure is returned, not raised."""
        t0 = time.perf_counter()
        try:
            if self._reader is None:
                assert self._open is not None  # a reader was given, or a function that opens one
                self._reader = self._open()
            pair = self._reader.read()
        except EpipolarError as exc:
            self._drop_live_reader()
            return None, one_line(exc), False, 1e3 * (time.perf_counter() - t0)
        if pair is None:
            return None, f"the source ended ({self._reader.name})", True, 1e3 * (time.perf_counter() - t0)
        return pair, "", False, 1e3 * (time.perf_counter() - t0)

    def cycle(self, *, requested: float | None = None) -> CycleResult:
        """Run one cycle: acquire, measure, write. Failures are reported, not raised.

        Parameters
        ----------
        requested : float, optional
            ``time.perf_counter()`` when the trigger asked for the cycle (for ``latency``);
            default: now.

        Raises
        ------
        InputError
            Only when the distances file (or the JSON lines file, or a picture) cannot be
            written: then there is no way to tell the navigation software anything.
        """
        self._take_health()
        self.cycle_count += 1
        t0 = time.perf_counter()
        pair, message, ended, acquire_ms = self._acquire()
        measurement = None
        if pair is not None:
            try:
                measurement = self.work(pair)
            except EpipolarError as exc:
                message = one_line(exc)
                self._drop_live_reader()
        return self._complete(self.cycle_count, t0, t0 if requested is None else requested, pair, measurement,
                              message, ended, acquire_ms)

    def _pipelined_cycle(self, pipe: PairPipeline) -> CycleResult:
        """The next cycle of a continuous run: pairs are read and measured ahead, up to the pipe's depth."""
        self._take_health()
        limit = None if self.options.max_cycles is None else self.options.max_cycles - self.cycle_count
        while not pipe.full and not pipe.blocked and (limit is None or len(pipe) < limit):
            t = time.perf_counter()
            pair, message, ended, acquire_ms = self._acquire()
            if pair is None:
                failure = InputError(message)
                if ended:
                    pipe.submit_end(start=t, acquire_ms=acquire_ms)
                    self._end_message = message
                else:
                    pipe.submit_failure(failure, start=t, acquire_ms=acquire_ms)
                break
            pipe.submit(pair, start=t, acquire_ms=acquire_ms, work=self.work)
        job, measurement, error = pipe.take()
        self.cycle_count += 1
        message = self._end_message if job.ended else ("" if error is None else one_line(error))
        if error is not None and job.pair is not None:
            self._drop_live_reader()
        return self._complete(self.cycle_count, job.start, job.start, job.pair, measurement, message, job.ended,
                              job.acquire_ms)

    def _complete(self, n: int, t0: float, requested: float, pair: FramePair | None, measurement: Any, message: str,
                  ended: bool, acquire_ms: float) -> CycleResult:
        times = {"acquire": acquire_ms}
        if measurement is not None:
            pair = measurement.pair
            times.update({k: measurement.times_ms[k] for k in ("rectify", "match", "depth", "sectors")})
            self.health.offer(pair, n, self.work)
            status = Status.CALIBRATION_SUSPECT if self.health.suspect else Status.OK
            detail = self.health.text if self.health.suspect else ""
            report = self._report(cycle=n, status=status, detail=detail, cycle_ms=1e3 * (time.perf_counter() - t0),
                                  sectors=measurement.sectors, data_time=pair.time, recording_s=pair.recording_s)
            self._last_good = report
            self.good_cycles += 1
        elif self._last_good is not None:
            assert self._last_good.data_time is not None  # a good report has its data time
            age = (utc_ms() - self._last_good.data_time).total_seconds()
            detail = f"{message}; distances from cycle {self._last_good.data_cycle}, {age:.1f} s old"
            report = self._report(cycle=n, status=Status.STALE, detail=detail,
                                  cycle_ms=1e3 * (time.perf_counter() - t0), data=self._last_good)
        else:
            report = self._report(cycle=n, status=Status.NO_DATA, detail=message,
                                  cycle_ms=1e3 * (time.perf_counter() - t0))

        t = time.perf_counter()
        self._write(report)
        times["write"] = 1e3 * (time.perf_counter() - t)
        times["cycle"] = 1e3 * (t - t0) + times["write"]
        times["latency"] = 1e3 * (time.perf_counter() - requested)
        if measurement is not None and self.options.show:
            t = time.perf_counter()
            self._show(measurement.frame, report.sectors)
            times["show"] = 1e3 * (time.perf_counter() - t)

        ok = measurement is not None
        if ok:
            nearest = report.nearest
            log.info("cycle %d: %s, %.0f ms, nearest %s", n, report.status, times["cycle"],
                     f"{nearest.distance_m:.2f} m" if nearest else "unknown")
        elif ended:
            log.info("cycle %d: %s", n, message)
        else:
            log.warning("cycle %d: %s; the distances file says %s", n, message, report.status)
        return CycleResult(n, report, ok, ended, message, times)

    def _write(self, report: DistancesReport) -> None:
        write_distances(self.out, report)
        if self.options.jsonl is not None:
            _append_line(self.options.jsonl, json.dumps(report.to_dict(), allow_nan=False))
        self._last_report = report

    def _finish_health(self, timeout_s: float = 60.0) -> None:
        """At a normal end: wait for a check still running and, when its verdict changes what the
        last file says, write that file again with it (same cycle, same distances)."""
        if not self.health.wait(timeout_s):
            return
        before = (self.health.text, self.health.suspect)
        self._take_health(corrections=False)  # a correction found now would serve no cycle
        last = self._last_report
        if last is None or last.cycle == 0 or (self.health.text, self.health.suspect) == before:
            return
        status, detail = last.status, last.detail
        good = last is self._last_good
        if good:  # fresh distances: the verdict sets the status
            status = Status.CALIBRATION_SUSPECT if self.health.suspect else Status.OK
            detail = self.health.text if self.health.suspect else ""
        report = dataclasses.replace(last, time=utc_ms(), status=status, detail=detail, health=self.health.line)
        self._write(report)
        if good:
            self._last_good = report

    def _show(self, frame: DepthFrame, sectors: Sequence[SectorDistance]) -> None:
        folder = Path(self.options.show_dir if self.options.show_dir is not None else self.out.parent)
        for kind in self.options.show:
            image = render_show(kind, frame, sectors, rows=self.options.rows)
            write_image(folder / f"{kind.value}.png", image)

    def wait_for_health(self, timeout_s: float = 60.0) -> bool:
        """Wait until no health check runs or waits in the background; False if it timed out.

        Its verdict reaches the file at the next cycle (or, at the end of :meth:`run`, in the
        last file written again).
        """
        return self.health.wait(timeout_s)

    def close(self) -> None:
        """Stop the background health check (:meth:`run` does this at its end)."""
        self.health.close()

    # --- the loop -------------------------------------------------------------------------
    def run(self, trigger: Iterable | None = None, *,
            on_cycle: Callable[[CycleResult], None] | None = None) -> RunSummary:
        """Run cycles, one per item of ``trigger`` (default: continuously), until an end.

        The run ends when ``max_cycles`` are done, the trigger ends (end of input, a line
        ``quit``), the source ends (exit 0 after a good cycle, else 3), the source fails
        more than ``retry`` times in a row (3), or a signal: SIGINT (Ctrl-C, 130), SIGTERM
        (143) or SIGHUP (129), after which the file says ``stopped``. After a failed cycle the
        next attempt comes after ``retry_delay_s`` without waiting for the trigger. The
        start-up file (``no-data``) is written first. With the continuous trigger the next
        pairs are acquired and measured while the current one finishes
        (``pipeline_depth``); with any other trigger each cycle acquires after its signal.
        At a normal end a health check still running is waited for, and its verdict written.

        Parameters
        ----------
        trigger : iterable, optional
            :func:`lines_trigger`, :func:`period_trigger`, :func:`continuous_trigger` (default).
        on_cycle : callable, optional
            Called with each :class:`CycleResult` (the CLI prints its line there).

        Returns
        -------
        RunSummary
        """
        o = self.options
        trigger = continuous_trigger() if trigger is None else trigger
        ticks = iter(trigger)
        pipe = PairPipeline(self.work, depth=o.pipeline_depth) if (
            isinstance(trigger, ContinuousTrigger) and o.pipeline_depth > 1) else None
        failed_in_row = failed = 0
        reason = message = ""
        code = 0
        stopped_by = None
        restore = stop_on_signals()
        try:
            self.health.start(self.work)  # a check process starts while the first cycles run
            self.write_startup()
            while True:
                if o.max_cycles is not None and self.cycle_count >= o.max_cycles:
                    reason, message = "max-cycles", f"done: {self.cycle_count} cycle{'s' * (self.cycle_count != 1)}"
                    break
                if failed_in_row == 0:
                    try:
                        next(ticks)
                    except StopIteration:
                        reason = "trigger-ended"
                        message = f"the trigger ended after {self.cycle_count} cycle{'s' * (self.cycle_count != 1)}"
                        break
                else:
                    self._sleep(o.retry_delay_s)
                requested = time.perf_counter()
                result = self._pipelined_cycle(pipe) if pipe is not None else self.cycle(requested=requested)
                if on_cycle is not None:
                    on_cycle(result)
                if result.ok:
                    failed_in_row = 0
                    continue
                if result.ended:  # a finite source: trying again would not help
                    before = self.cycle_count - 1
                    if self.good_cycles > 0:
                        reason, message = "source-ended", f"source ended after {before} cycle{'s' * (before != 1)}"
                    else:
                        reason, code = "source-failed", EXIT_SOURCE_FAILED
                        message = (f"stopped after {self.cycle_count} cycle{'s' * (self.cycle_count != 1)}: "
                                   f"{result.message} before any good cycle; the distances file says {result.report.status}")
                    break
                failed += 1
                failed_in_row += 1
                if failed_in_row > o.retry:
                    reason, code = "source-failed", EXIT_SOURCE_FAILED
                    tries = f" ({failed_in_row} attempts in a row)" if failed_in_row > 1 else ""
                    message = (f"stopped after {self.cycle_count} cycle{'s' * (self.cycle_count != 1)}: {result.message}{tries}; "
                               f"the distances file says {result.report.status}")
                    break
                log.info("retrying in %g s (attempt %d of %d)", o.retry_delay_s, failed_in_row, o.retry)
            if pipe is not None:
                pipe.close()
                pipe = None
            self._finish_health()
        except KeyboardInterrupt:
            reason, code, stopped_by = "interrupted", EXIT_INTERRUPTED, "SIGINT"
        except StopRequested as exc:
            reason, code, stopped_by = "stopped", 128 + exc.signum, signal.Signals(exc.signum).name
        finally:
            if pipe is not None:
                pipe.close()
            self.close()
            restore()
            if self._reader is not None:
                self._reader.close()
                if self._open is not None:
                    self._reader = None
        if stopped_by is not None:
            self.write_stopped(stopped_by)
            n = self.cycle_count
            message = f"stopped by {stopped_by} after {n} cycle{'s' * (n != 1)}; the distances file says stopped"
        return RunSummary(self.cycle_count, self.good_cycles, failed, code, reason, message,
                          self.health.line if self.monitor is not None else "", self.health.suspect)

    def write_stopped(self, signal_name: str) -> DistancesReport:
        """Mark the distances file ``stopped`` (now, naming the signal), keeping the last sector lines.

        A navigation client must see that the producer ended: a file that still said ``ok``
        would look fresh until its ``time`` is checked.
        """
        last = self._last_good
        detail = f"stopped by {signal_name}: no more cycles will come"
        if last is not None:
            detail += f"; the distances are from cycle {last.data_cycle}"
        report = self._report(cycle=self.cycle_count, status=Status.STOPPED, detail=detail, cycle_ms=math.nan,
                              data=last)
        write_distances(self.out, report)
        if self.options.jsonl is not None:
            _append_line(self.options.jsonl, json.dumps(report.to_dict(), allow_nan=False))
        return report




def _append_line(path: str | os.PathLike, line: str) -> None:
    p = Path(path)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        with open(p, "a", encoding="utf-8") as f:
            f.write(line + "\n")
            f.flush()
    except OSError as exc:
        raise InputError(f"cannot append to {str(p)!r}: {exc.strerror or exc}") from None


# For benchmarks
def time_cycles(rig: StereoRig, pairs: Sequence[tuple[np.ndarray, np.ndarray]], out: str | os.PathLike, *,
                n_cycles: int = 10, rect: Rectification | None = None, options: RunOptions | None = None,
                monitor: HealthMonitorLike | None = None) -> list[dict]:
    """Run ``n_cycles`` cycles on pairs in memory (repeated as needed) and return each cycle's timings.

    Parameters
    ----------
    rig : StereoRig
    pairs : sequence of (left, right) raw images
    out : path
        The distances file the cycles write.
    n_cycles : int
    rect, options, monitor
        As for :class:`RunMode` (``options.max_cycles`` is replaced by ``n_cycles``).

    Returns
    -------
    list of dict
        :attr:`CycleResult.timings_ms` of each cycle, milliseconds (``cycle``: acquisition
        to the distances file written).

    Raises
    ------
    InputError
        If ``pairs`` is empty, or a cycle fails (the message says why).
    """
    if not pairs:
        raise InputError("pairs: no pairs given")
    options = dataclasses.replace(RunOptions() if options is None else options, max_cycles=int(n_cycles))
    run = RunMode(rig, out, ArrayPairSource(pairs, repeat=True, name="benchmark"), rect=rect, options=options,
                  monitor=monitor, rig_path="benchmark")
    timings: list[dict] = []
    failures: list[str] = []

    def keep(result: CycleResult) -> None:
        timings.append(result.timings_ms)
        if not result.ok:
            failures.append(result.message)

    run.run(on_cycle=keep)
    if failures:
        raise InputError(f"a timed cycle failed: {failures[0]}")
    return timings
