"""When run mode measures: a line on standard input, a period, or continuously.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Iterable, Iterator

from epipolar.core.errors import InputError

__all__ = ["continuous_trigger", "ContinuousTrigger", "lines_trigger", "period_trigger"]


log = logging.getLogger(__name__)


# Triggers
def lines_trigger(lines: Iterable[str]) -> Iterator[str]:
    """One cycle per line (the navigation software's signal): ends at the end or at a line ``quit``.

    Reads a stream line by line as it arrives (``lines_trigger(sys.stdin)``).
    """
    readline = getattr(lines, "readline", None)
    source = iter(readline, "") if callable(readline) else iter(lines)
    for line in source:
        text = line.strip()
        if text.lower() == "quit":
            log.info("trigger: 'quit' received")
            return
        yield text


def period_trigger(period_s: float, *, clock: Callable[[], float] = time.monotonic,
                   sleep: Callable[[float], None] = time.sleep) -> Iterator[int]:
    """One cycle every ``period_s`` seconds, on a fixed grid (no drift).

    Tick ``k`` is due at ``start + k·period``. When a cycle overruns, the ticks it missed are
    skipped (logged) and the next one on the grid is waited for, so the cadence holds.
    Yields the tick number.
    """
    if not (isinstance(period_s, (int, float)) and math.isfinite(period_s) and period_s > 0):
        raise InputError(f"period: expected a positive number of seconds, got {period_s!r}")
    start = clock()
    k = 0
    while True:
        yield k
        k += 1
        now = clock()
        due = start + k * period_s
        if now > due:
            missed = math.floor((now - due) / period_s) + 1
            log.info("a cycle took longer than the period (%.3f s): %d tick(s) skipped", period_s, missed)
            k += missed
            due = start + k * period_s
        sleep(max(0.0, due - clock()))


class ContinuousTrigger:
    """Cycles one after the other, as fast as they go; yields the tick number.

    Nothing waits for a signal, so run mode may acquire the next pair while the current one
    is measured (:class:`~epipolar.apps.pipeline.PairPipeline`): it recognises this trigger.
    """

    def __init__(self) -> None:
        self._n = 0

    def __iter__(self) -> ContinuousTrigger:
        return self

    def __next__(self) -> int:
        n = self._n
        self._n += 1
        return n


def continuous_trigger() -> ContinuousTrigger:
    """Cycles one after the other, as fast as they go (:class:`ContinuousTrigger`)."""
    return ContinuousTrigger()
