"""Run mode's calibration health: the checks in the background, the verdict the distances file
carries, and (with auto-correct) the corrections, never in a cycle and never silently.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from epipolar.apps.auto_correct import AutoCorrector
from epipolar.apps.pipeline import HealthWorker, PairWork
from epipolar.core.errors import InputError
from epipolar.io.distances import one_line

if TYPE_CHECKING:
    from epipolar.calibration.stereo_types import StereoCalibration
    from epipolar.sources.stereo import FramePair
    from epipolar.stereo.rectification import Rectification
    from epipolar.stereo.rig import StereoRig

__all__ = ["RunHealth"]


log = logging.getLogger("epipolar.apps.runmode")


class RunHealth:
    """The health side of a run: what to check when, what the file says, what was corrected.

    Parameters
    ----------
    monitor : object with ``update(left, right)``, or None
        None: no health check (the file says ``not checked``).
    rig, rect : StereoRig, Rectification
        The input rig (corrections are counted from it).
    out : path
        The distances file (a corrected rig goes beside it).
    every : int
        Check the first good cycle's pair and then every this many good cycles'.
    auto_correct : bool
    process : bool
        Checks in a separate process (see :class:`~epipolar.apps.pipeline.HealthWorker`).
    rig_path : str
    corrections : sequence of CorrectionRecord

    Raises
    ------
    InputError
        ``auto_correct`` without a health monitor, or a corrected rig's path that is the
        input rig, a link or not a regular file.
    """

    def __init__(self, monitor: Any, rig: StereoRig, rect: Rectification, out: str | Path, *, every: int,
                 auto_correct: bool, process: bool, rig_path: str = "", corrections: Sequence[Any] = ()) -> None:
        self.monitor = monitor
        self.every = every
        self.auto_correct = auto_correct
        self.process = process
        self.text = "not checked yet" if monitor is not None else "not checked"
        self.suspect = False
        self.marker = ""
        #: Checks finished and taken into the file so far.
        self.checks = 0
        #: The corrections applied during the run (RigCorrection), in order.
        self.applied: list[Any] = []
        self.corrector = AutoCorrector(rig, rect, out, rig_path=rig_path, corrections=corrections)
        self._since: int | None = None  # good cycles since the last offer; None: never offered
        self._worker: HealthWorker | None = None
        self._work: PairWork | None = None
        if auto_correct:
            if monitor is None or not callable(getattr(monitor, "for_rig", None)):
                raise InputError("auto-correct needs the calibration health check (a HealthMonitor); it cannot run "
                                 "with the health check off")
            self.corrector.check_target()

    @property
    def line(self) -> str:
        """The ``health`` line of the file: the correction marker (if any), then the latest verdict."""
        return "; ".join(t for t in (self.marker, self.text) if t)

    def start(self, work: PairWork) -> None:
        """Start the worker (and its process) now, so it is ready by the first check."""
        self._work = work
        if self._worker is None and self.monitor is not None:
            correct = self._propose if self.auto_correct else None
            self._worker = HealthWorker(self.monitor, correct=correct, process=self.process)

    def _propose(self, monitor: Any, status: Any, run: Callable) -> Any:
        assert self._work is not None  # set by start() before any check
        return self.corrector.propose(monitor, status, self._work, run)

    def offer(self, pair: FramePair, cycle: int, work: PairWork) -> None:
        """After a good cycle: hand its pair to the background check when due; never waits."""
        due = self._since is None or self._since >= self.every
        if self.monitor is None or not due:
            if self._since is not None:
                self._since += 1
            return
        self._since = 1
        self.start(work)
        self._work = work
        assert self._worker is not None  # started above (there is a monitor)
        self._worker.offer(pair.left, pair.right, cycle)

    def take(self, *, calibration: StereoCalibration | None,
             corrections: bool = True) -> tuple[Any, PairWork, StereoCalibration | None] | None:
        """The checks finished since the last call, into the verdict; a correction to switch to, if one came.

        Returns
        -------
        (RigCorrection, PairWork, StereoCalibration or None) or None
            The applied correction, the work for its rig and the corrected calibration
            record: the caller measures the following cycles with them.
        """
        if self._worker is None:
            return None
        switch = None
        for event in self._worker.poll():
            self.checks += 1
            if event.status is None:
                self.text = one_line(f"health check failed: {event.error}")
                self.suspect = False
                log.warning("calibration health check failed: %s", event.error)
                continue
            word = str(getattr(event.status, "status", "unknown"))
            summary = one_line(getattr(event.status, "summary", "") or word)
            self.text = summary
            suspect = word == "calibration-suspect"
            if suspect:
                log.warning("calibration suspect: %s", summary)
            elif self.suspect:
                log.warning("calibration health back to %s: %s", word, summary)
            self.suspect = suspect
            if event.correction is not None and corrections:
                switch = self._apply(*event.correction, calibration=calibration) or switch
        return switch

    def _apply(self, fix: Any, work: PairWork | None, *,
               calibration: StereoCalibration | None) -> tuple[Any, PairWork, StereoCalibration | None] | None:
        if not self.corrector.apply(fix, calibration=calibration) or work is None:
            self.text = one_line(f"{self.text}; {self.corrector.last_note}")
            log.warning("calibration suspect, %s", self.corrector.last_note)
            return None
        self.monitor = self.monitor.for_rig(fix.rig, fix.rectification)
        assert self._worker is not None  # the event came from it
        self._worker.replace_monitor(self.monitor)
        self._work = work
        self.applied.append(fix)
        self.marker = self.corrector.marker(fix.rig)
        self.text = one_line(fix.summary)
        self.suspect = False
        log.warning("calibration corrected: %s; the corrected rig is %s", fix.summary, self.corrector.path)
        return fix, work, self.corrector.calibration

    def wait(self, timeout_s: float) -> bool:
        """Wait until no check runs or waits; False if it timed out."""
        return self._worker is None or self._worker.wait_idle(timeout_s)

    def close(self) -> None:
        if self._worker is not None:
            self._worker.close()
            self._worker = None
