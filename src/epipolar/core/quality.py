"""Verdicts and the reasons behind them.

Every estimate epipolar makes carries a :class:`Verdict` and a tuple of :class:`Reason`s in
plain words, so that a person (or a script, through ``--fail-on``) can tell a calibration
worth trusting from one that only has a small RMS.
"""

from __future__ import annotations

import enum
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

__all__ = ["Reason", "Severity", "Verdict", "verdict_of"]


class Verdict(enum.StrEnum):
    """How far to trust a result; ordered ``good`` < ``usable`` < ``poor``."""

    GOOD = "good"
    USABLE = "usable"
    POOR = "poor"

    @property
    def rank(self) -> int:
        return {"good": 0, "usable": 1, "poor": 2}[self.value]

    def worst(self, other: Verdict) -> Verdict:
        return self if self.rank >= other.rank else other


class Severity(enum.StrEnum):
    """What a reason does to the verdict: ``info`` nothing, ``warning`` at most usable, ``problem`` poor."""

    INFO = "info"
    WARNING = "warning"
    PROBLEM = "problem"

    @property
    def verdict(self) -> Verdict:
        return {"info": Verdict.GOOD, "warning": Verdict.USABLE, "problem": Verdict.POOR}[self.value]


@dataclass(frozen=True)
class Reason:
    """One finding behind a verdict.

    Attributes
    ----------
    code : str
        Stable identifier for scripts and tests, e.g. ``"few-views"``.
    severity : Severity
    message : str
        The finding in plain words, with the numbers and what to do about it.
    """

    code: str
    severity: Severity
    message: str

    def to_dict(self) -> dict[str, str]:
        return {"code": self.code, "severity": self.severity.value, "message": self.message}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Reason:
        return cls(str(data["code"]), Severity(data["severity"]), str(data["message"]))

    def __str__(self) -> str:
        return f"[{self.severity}] {self.message}"


def verdict_of(reasons: Iterable[Reason], *, base: Verdict = Verdict.GOOD) -> Verdict:
    """The verdict implied by ``reasons``: the worst of ``base`` and each reason's severity."""
    v = base
    for r in reasons:
        v = v.worst(r.severity.verdict)
    return v
