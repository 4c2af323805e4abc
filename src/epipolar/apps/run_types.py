"""The value types of run mode: its options, what a cycle did, how a run ended, and what the loop
needs of a health monitor (the loop is :mod:`epipolar.apps.runmode`; docs/run-mode.md)."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from epipolar.apps.run_options import parse_rows
from epipolar.apps.show import ShowKind
from epipolar.core.checks import check_int
from epipolar.core.errors import InputError
from epipolar.depth.disparity import DisparityOptions
from epipolar.depth.sectors import check_n_sectors
from epipolar.io.distances import DistancesReport

__all__ = [
    "CycleResult", "EXIT_INTERRUPTED", "EXIT_SOURCE_FAILED", "HealthMonitorLike", "RunOptions", "RunSummary",
]


class HealthMonitorLike(Protocol):
    """What the loop needs of a calibration health monitor (:class:`epipolar.calibration.health.HealthMonitor`)."""

    def update(self, left_raw: np.ndarray, right_raw: np.ndarray) -> Any:
        """Check one raw pair; returns an object with ``.status`` and ``.summary``."""


@dataclass(frozen=True, kw_only=True)
class RunOptions:
    """How a run measures and what it writes besides the distances file.

    Attributes
    ----------
    n_sectors : int
    percentile : float
    rows : (float, float)
        Row band, fractions of the image height.
    min_valid_fraction : float
    near_m, far_m : float or None
        Working range, metres (sets the disparity range); None: an imported data set's, else 1..10 m.
    preset : str
        Disparity preset (``fast``, ``balanced``, ``quality``), when ``disparity`` is not given.
    disparity : DisparityOptions or None
        The matcher's options (their range is replaced by the working range's); default the
        preset's.
    health_every : int
        Check the calibration on the first good cycle and then every this many good cycles.
    retry : int
        Failed cycles in a row tolerated before the run stops (each failed cycle is
        followed by another attempt after ``retry_delay_s``; 0: stop at the first failure).
    retry_delay_s : float
    max_cycles : int or None
    jsonl : path or None
        Append each report as one JSON line.
    show : tuple of ShowKind
    show_dir : path or None
        Folder for the pictures (``edges.png``, ``disparity.png``, ``distance.png``).
    pipeline_depth : int
        Pairs measured at once when cycles run continuously (2: the next pair is acquired,
        rectified and matched while this one is refined; 1: one at a time). Triggered
        cycles (a line, a period) always acquire after their signal.
    auto_correct : bool
        When the health check says suspect and a correction of the right camera's pitch and
        roll is well determined and lowers the vertical error, apply it for the following
        cycles, write the corrected rig beside the distances file and mark the ``health``
        line (:mod:`epipolar.calibration.correction`).
    health_process : bool or None
        Run the health check in a separate process at a lower priority (False: in a thread
        of this one; see :class:`~epipolar.apps.pipeline.HealthWorker`). None: a process,
        unless the run has at most 50 cycles (starting one costs a few seconds).
    """

    n_sectors: int = 9
    percentile: float = 5.0
    rows: tuple[float, float] = (0.0, 1.0)
    min_valid_fraction: float = 0.02
    near_m: float | None = None
    far_m: float | None = None
    preset: str = "fast"
    disparity: DisparityOptions | None = None
    health_every: int = 10
    retry: int = 0
    retry_delay_s: float = 1.0
    max_cycles: int | None = None
    jsonl: str | os.PathLike | None = None
    show: tuple[ShowKind, ...] = ()
    show_dir: str | os.PathLike | None = None
    pipeline_depth: int = 2
    auto_correct: bool = False
    health_process: bool | None = None

    def __post_init__(self) -> None:
        check_int(self.pipeline_depth, "pipeline_depth", low=1, high=8, what="a whole number from 1 to 8")
        check_n_sectors(self.n_sectors)
        parse_rows(f"{self.rows[0]}..{self.rows[1]}")
        if not (0 <= self.percentile <= 100):
            raise InputError(f"percentile: expected 0..100, got {self.percentile!r}")
        if (self.near_m, self.far_m) != (None, None) and not (0 < (self.near_m or 0) < (self.far_m or 0)):
            raise InputError(f"range: need 0 < near < far (or neither), got {self.near_m} m .. {self.far_m} m")
        for name in ("health_every", "retry"):
            value = getattr(self, name)
            low = 1 if name == "health_every" else 0
            check_int(value, name, low=low, what=f"a whole number >= {low}")
        if self.max_cycles is not None:
            check_int(self.max_cycles, "max_cycles", low=1, what="a whole number >= 1")
        if not (math.isfinite(self.retry_delay_s) and self.retry_delay_s >= 0):
            raise InputError(f"retry_delay_s: expected a non-negative number of seconds, got {self.retry_delay_s!r}")
        if self.disparity is not None and not isinstance(self.disparity, DisparityOptions):
            raise InputError(f"disparity: expected DisparityOptions, got {type(self.disparity).__name__}")
        object.__setattr__(self, "show", tuple(ShowKind(s) for s in self.show))


@dataclass(frozen=True)
class CycleResult:
    """What one cycle did.

    Attributes
    ----------
    cycle : int
    report : DistancesReport
        As written to the file.
    ok : bool
        True when the cycle measured (status ok or calibration-suspect).
    ended : bool
        True when the source had ended (no pair was read).
    message : str
        Why the cycle failed or what ended ('' for a good cycle).
    timings_ms : dict of str to float
        ``acquire``, ``rectify``, ``match``, ``depth``, ``sectors``, ``write`` (the
        distances file and the JSON line), ``show``, ``cycle`` (acquisition to the distances
        file written) and ``latency`` (the trigger to the distances file written: for a
        continuous run, the acquisition). The health check is not in a cycle: it runs in
        the background on the latest pair.
    """

    cycle: int
    report: DistancesReport
    ok: bool
    ended: bool
    message: str
    timings_ms: dict

    @property
    def cycle_ms(self) -> float:
        return float(self.timings_ms.get("cycle", math.nan))


@dataclass(frozen=True)
class RunSummary:
    """How a run ended.

    Attributes
    ----------
    cycles, good_cycles, failed_cycles : int
    exit_code : int
        0: a normal end (cycles done, the trigger ended, the source ended after a good
        cycle); 3: the source failed (the file says stale or no-data); 128 + the signal's
        number when stopped by one (130 SIGINT, 143 SIGTERM, 129 SIGHUP; the file says stopped).
    reason : str
        ``max-cycles``, ``trigger-ended``, ``source-ended``, ``source-failed``, ``interrupted``
        (SIGINT), ``stopped`` (SIGTERM, SIGHUP).
    message : str
        The final message, in plain words.
    health : str
        The last health line (what the final file says), '' when not checked.
    calibration_suspect : bool
        The last health check said the calibration no longer fits.
    """

    cycles: int
    good_cycles: int
    failed_cycles: int
    exit_code: int
    reason: str
    message: str
    health: str = ""
    calibration_suspect: bool = False


EXIT_SOURCE_FAILED = 3

EXIT_INTERRUPTED = 130
