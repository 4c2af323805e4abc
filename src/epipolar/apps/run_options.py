"""Run mode's small text parsers: a band of image rows and a period with its unit.
"""

from __future__ import annotations

import math
import re

from epipolar.core.errors import InputError

__all__ = ["DEFAULT_RANGE_M", "parse_period", "parse_rows"]

#: Run mode's working range, metres, when neither the user nor the rig file gives one (the vehicle's 1-10 m).
DEFAULT_RANGE_M = (1.0, 10.0)


# Parsing the run options
_RANGE_SEP = re.compile(r"\s*\.\.\s*")

_PERIOD = re.compile(r"^\s*((?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)\s*(ms|s)\s*$")


def _two(text: str, what: str, example: str) -> tuple[str, str]:
    parts = _RANGE_SEP.split(str(text).strip())
    if len(parts) != 2 or not all(parts):
        raise InputError(f"{what}: expected two values joined by '..', such as {example!r}, got {text!r}")
    return parts[0], parts[1]


def parse_rows(text: str) -> tuple[float, float]:
    """``"0.3..0.9"`` -> ``(0.3, 0.9)``: a band of rows as fractions of the image height from the top.

    Raises
    ------
    InputError
        If it is not ``TOP..BOTTOM`` with ``0 <= TOP < BOTTOM <= 1``.
    """
    a, b = _two(text, "rows", "0.3..0.9")
    try:
        top, bottom = float(a), float(b)
    except ValueError:
        raise InputError(f"rows: expected two fractions of the image height such as '0.3..0.9', got {text!r}") \
            from None
    if not (0.0 <= top < bottom <= 1.0):
        raise InputError(f"rows: need 0 <= top < bottom <= 1 (fractions of the image height from the top), "
                         f"got {text!r}")
    return top, bottom


def parse_period(text: str) -> float:
    """``"0.5s"`` or ``"500ms"`` -> 0.5 (seconds). A bare number is refused.

    Raises
    ------
    InputError
        If there is no unit (s or ms) or the period is not positive.
    """
    m = _PERIOD.match(str(text))
    if m is None:
        raise InputError(f"expected a time with a unit, s or ms, such as '0.5s' or '200ms', got {text!r}")
    seconds = float(m.group(1)) * (1e-3 if m.group(2) == "ms" else 1.0)
    if not (math.isfinite(seconds) and seconds > 0):
        raise InputError(f"expected a positive time, got {text!r}")
    return seconds
