"""Lengths with units: ``25mm`` -> 0.025 (metres).

A bare number is refused, because a silently assumed unit is how translation vectors end
up in "squares" or millimetres without anyone noticing.
"""

from __future__ import annotations

import math
import re

from epipolar.core.errors import InputError

__all__ = ["format_length", "parse_length", "parse_range"]


_FACTORS_M = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "um": 1e-6, "in": 0.0254, "ft": 0.3048}

_LENGTH = re.compile(r"^\s*([+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)\s*([a-zA-Zµ]+)\s*$")


def parse_length(text: str | float | int, *, name: str = "length") -> float:
    """Parse a length that carries its unit and return it in metres.

    Parameters
    ----------
    text : str
        A number followed by a unit: ``m``, ``cm``, ``mm``, ``um``, ``in`` or ``ft``,
        e.g. ``"25mm"``, ``"2.5 cm"``, ``"0.025m"``.
    name : str
        What the length is, for the error message.

    Returns
    -------
    float
        The length in metres, > 0.

    Raises
    ------
    InputError
        If the text has no unit, an unknown unit, or is not a positive finite length.

    Examples
    --------
    >>> parse_length("25mm")
    0.025
    """
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        raise InputError(
            f"{name}: {text!r} has no unit; write it with one, e.g. '{text}mm' or '{text}m' "
            "(a bare number would leave every translation in unknown units)"
        )
    s = str(text).strip()
    if len(s) > 40:  # no length is written this long; keep the message short
        raise InputError(f"{name}: expected a number and a unit such as '25mm', got {s[:24]!r}… ({len(s)} characters)")
    match = _LENGTH.match(s)
    if match is None:
        try:
            float(s)
        except ValueError:
            raise InputError(
                f"{name}: cannot read {s!r} as a length; expected a number and a unit, e.g. '25mm'"
            ) from None
        raise InputError(
            f"{name}: {s!r} has no unit; write it with one, e.g. '{s}mm' or '{s}m' "
            "(a bare number would leave every translation in unknown units)"
        )
    value, unit = float(match.group(1)), match.group(2).lower().replace("µ", "u")
    if unit not in _FACTORS_M:
        raise InputError(
            f"{name}: unknown unit {match.group(2)!r} in {s!r}; use one of "
            + ", ".join(_FACTORS_M)
        )
    metres = value * _FACTORS_M[unit]
    if not math.isfinite(metres) or metres <= 0:
        raise InputError(f"{name}: must be a positive length, got {s!r}")
    return metres


def format_length(metres: float) -> str:
    """Write a length in metres the way a person would say it: ``0.025`` -> ``'25mm'``."""
    if metres >= 1.0:
        return f"{metres:.6g}m"
    return f"{metres * 1000:.6g}mm"


def parse_range(text: str, *, name: str = "range") -> tuple[float, float]:
    """``"1m..10m"`` -> ``(1.0, 10.0)``: a working range, both ends with a unit, metres.

    The far end may be ``inf`` (everything beyond the near end).

    Raises
    ------
    InputError
        If it is not ``NEAR..FAR`` with units, or not ``0 < NEAR < FAR``.
    """
    if len(str(text)) > 80:
        raise InputError(f"{name}: expected NEAR..FAR with units, such as '1m..10m', got {str(text)[:24]!r}… "
                         f"({len(str(text))} characters)")
    parts = re.split(r"\s*\.\.\s*", str(text).strip())
    if len(parts) != 2 or not all(parts):
        raise InputError(f"{name}: expected NEAR..FAR with units, such as '1m..10m', got {text!r}")
    near = parse_length(parts[0], name=f"{name} (near end)")
    far = math.inf if parts[1].lower() == "inf" else parse_length(parts[1], name=f"{name} (far end)")
    if not 0 < near < far:
        raise InputError(f"{name}: need 0 < near < far, got {text!r}")
    return near, far
