"""The rig's health over a recording: when did the calibration stop fitting the cameras?

Each pair checked by :func:`epipolar.calibration.health.check_pair` gives a state of its
own: ``ok``, ``calibration-suspect`` or ``unknown`` (too few matches to tell). Over a
recording, a single pair can be misleading (a blurred frame, a scene of sky), so the rig's
state changes only when ``confirm`` checks in a row agree on the new state; ``unknown``
checks say nothing and neither confirm nor break a run. A change is dated at the first
check of the run that confirmed it, the moment the rig was (most likely) knocked, and also
records the check that confirmed it: a live system would have known only then.

:class:`HealthTimeline` follows the checks in frame order (one at a time, so a recording
of any length needs no memory); :func:`health_changes` runs it over whole arrays.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

from epipolar.calibration.health import HealthState
from epipolar.core.checks import check_int
from epipolar.core.errors import InputError

__all__ = ["DEFAULT_CONFIRM", "health_changes", "HealthChange", "HealthTimeline"]


#: Checks in a row that must agree before the rig's state changes.
DEFAULT_CONFIRM = 3


@dataclass(frozen=True, kw_only=True)
class HealthChange:
    """The rig's state changed.

    Attributes
    ----------
    frame : int
        The first check of the run that confirmed the new state: when it began.
    time_s : float
        That frame's time, seconds.
    confirmed_frame : int
        The check that confirmed it (``confirm`` informative checks after ``frame``, counted
        from 1).
    before, after : HealthState
        ``ok`` or ``calibration-suspect``.
    """

    frame: int
    time_s: float
    confirmed_frame: int
    before: HealthState
    after: HealthState

    @property
    def summary(self) -> str:
        """One line in plain words."""
        what = ("the calibration stopped fitting the images (the rig probably moved)"
                if self.after is HealthState.SUSPECT else "the calibration fits the images again")
        return (f"frame {self.frame} ({self.time_s:.2f} s): {self.before.value} -> {self.after.value}: {what}; "
                f"confirmed at frame {self.confirmed_frame}")


def _state(value: str | float | None) -> HealthState | None:
    """A per-check state from a table cell: None for a frame that was not checked."""
    if value is None or value == "" or (isinstance(value, float) and math.isnan(value)):
        return None
    try:
        return HealthState(str(value))  # a float other than NaN is no state: the ValueError below
    except ValueError:
        raise InputError(f"health state: expected ok, calibration-suspect or unknown, got {value!r}") from None


class HealthTimeline:
    """Follows per-pair health checks in frame order and says the rig's confirmed state.

    Parameters
    ----------
    confirm : int
        Informative checks in a row that must agree before the state changes (1: every
        check counts on its own).

    Examples
    --------
    >>> timeline = HealthTimeline(confirm=2)
    >>> [timeline.update(i, i / 10, s).value for i, s in enumerate(["ok", "ok", "unknown", "calibration-suspect",
    ...                                                              "calibration-suspect"])]
    ['unknown', 'ok', 'ok', 'ok', 'calibration-suspect']
    >>> timeline.changes[0].frame, timeline.changes[0].confirmed_frame
    (3, 4)
    """

    def __init__(self, *, confirm: int = DEFAULT_CONFIRM) -> None:
        self.confirm = check_int(confirm, "confirm", low=1, high=10_000, what="a whole number of checks, at least 1")
        self.state = HealthState.UNKNOWN
        self.changes: list[HealthChange] = []
        self._run_state: HealthState | None = None
        self._run_start: tuple[int, float] = (0, 0.0)
        self._run_length = 0

    def update(self, frame: int, time_s: float, state: str | float | None) -> HealthState:
        """Add one frame's check (``state`` None or ``""`` when it was not checked); returns the rig's state."""
        s = _state(state)
        if s is None or s is HealthState.UNKNOWN:
            return self.state
        if s is self.state:
            self._run_state, self._run_length = None, 0
            return self.state
        if s is not self._run_state:
            self._run_state, self._run_start, self._run_length = s, (int(frame), float(time_s)), 0
        self._run_length += 1
        if self._run_length >= self.confirm:
            if self.state is not HealthState.UNKNOWN:
                self.changes.append(HealthChange(frame=self._run_start[0], time_s=self._run_start[1],
                                                 confirmed_frame=int(frame), before=self.state, after=s))
            self.state = s
            self._run_state, self._run_length = None, 0
        return self.state


def health_changes(frames: Iterable[int], times_s: Iterable[float], states: Iterable,
                   *, confirm: int = DEFAULT_CONFIRM) -> list[HealthChange]:
    """The confirmed changes of the rig's state over a recording (see the module).

    Parameters
    ----------
    frames : iterable of int
        Frame numbers, increasing.
    times_s : iterable of float
        Their times, seconds.
    states : iterable of str, HealthState or None
        Each frame's own check: ``ok``, ``calibration-suspect``, ``unknown``, or None / ``""``
        for a frame that was not checked.
    confirm : int

    Returns
    -------
    list of HealthChange
        Changes between ``ok`` and ``calibration-suspect``; the first state the rig settles
        in is not a change.
    """
    timeline = HealthTimeline(confirm=confirm)
    for frame, t, state in zip(frames, times_s, states, strict=True):
        timeline.update(frame, t, state)
    return list(timeline.changes)
