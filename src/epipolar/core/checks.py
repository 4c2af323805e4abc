"""Shared argument checks: whole numbers and real numbers, with one message shape.

Every public function checks its input first; these helpers give the message its shape,
"``name``: expected ``what``, got ``value``", so that a user learns which argument, what
was expected and what came. ``True`` is never taken for 1: a bool is refused wherever a
number is expected.

>>> check_int(3, "n_views", low=1)
3
>>> check_real(0.5, "alpha", low=0.0, high=1.0)
0.5
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from epipolar.core.errors import InputError

__all__ = ["check_2d", "check_int", "check_real", "describe_value", "is_int", "is_real"]

_MAX_REPR = 80  # characters of a value shown in a message


def is_int(value: Any) -> bool:
    """Whether ``value`` is a whole number (Python or NumPy integer, not a bool)."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def is_real(value: Any) -> bool:
    """Whether ``value`` is a real number (integer or float, Python or NumPy, not a bool)."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def describe_value(value: Any) -> str:
    """``repr(value)``, cut to a bounded length so that a hostile value cannot flood a message."""
    text = repr(value)
    return text if len(text) <= _MAX_REPR else text[: _MAX_REPR - 1] + "…"


def _range_text(low: float | None, high: float | None) -> str:
    if low is not None and high is not None:
        return f" from {low:g} to {high:g}"
    if low is not None:
        return f" of at least {low:g}"
    if high is not None:
        return f" of at most {high:g}"
    return ""


def check_int(value: Any, name: str, *, low: int | None = None, high: int | None = None, what: str | None = None) -> int:
    """``value`` as an ``int``, checked to lie in ``[low, high]``.

    Parameters
    ----------
    value : object
    name : str
        The argument's name, for the message.
    low, high : int, optional
        Inclusive bounds.
    what : str, optional
        What was expected, in words (default: "an integer", with the bounds).

    Returns
    -------
    int

    Raises
    ------
    InputError
        ``"{name}: expected {what}, got {value!r}"`` for a bool, a non-integer or a value
        out of range.
    """
    if not is_int(value) or (low is not None and value < low) or (high is not None and value > high):
        expected = what if what is not None else "an integer" + _range_text(low, high)
        raise InputError(f"{name}: expected {expected}, got {describe_value(value)}")
    return int(value)


def check_real(value: Any, name: str, *, low: float | None = None, high: float | None = None,
               low_open: bool = False, high_open: bool = False, what: str | None = None) -> float:
    """``value`` as a finite ``float``, checked against ``low``/``high`` (open ends on request).

    Parameters
    ----------
    value : object
    name : str
    low, high : float, optional
        Bounds; inclusive unless ``low_open``/``high_open``.
    what : str, optional
        What was expected, in words (default: "a number", with the bounds).

    Returns
    -------
    float

    Raises
    ------
    InputError
        For a bool, a non-number, NaN, an infinity or a value out of range.
    """
    ok = is_real(value) and math.isfinite(float(value))
    if ok:
        v = float(value)
        if low is not None and (v < low or (low_open and v == low)):
            ok = False
        if high is not None and (v > high or (high_open and v == high)):
            ok = False
    if not ok:
        if what is None:
            if low == 0.0 and low_open and high is None:
                what = "a positive number"
            elif low == 0.0 and not low_open and high is None:
                what = "a non-negative number"
            else:
                what = "a number" + _range_text(low, high)
        raise InputError(f"{name}: expected {what}, got {describe_value(value)}")
    return float(value)


def check_2d(array: Any, name: str) -> np.ndarray:
    """``array`` as a real-valued 2-D ndarray ((H, W, 1) is taken as (H, W)).

    Raises
    ------
    InputError
        If it is not 2-D, is empty, or does not hold real numbers.
    """
    a = np.asarray(array)
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[..., 0]
    if a.ndim != 2:
        raise InputError(f"{name} must be a 2-D array (H, W), got shape {a.shape}")
    if a.size == 0:
        raise InputError(f"{name} is empty (shape {a.shape})")
    if not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer) or a.dtype == bool):
        raise InputError(f"{name} must hold real numbers, got dtype {a.dtype}")
    return a
