"""The project's exceptions: one base, three kinds.

The CLI turns any :class:`EpipolarError` into a one-line ``error: <message>`` and exit
code 1. Anything else escaping the library is a bug and keeps its traceback.
"""

from __future__ import annotations

__all__ = ["CalibrationError", "EpipolarError", "FileFormatError", "InputError"]


class EpipolarError(Exception):
    """Base of every error epipolar raises on purpose."""


class InputError(EpipolarError, ValueError):
    """An argument or input file is not what the function needs."""


class CalibrationError(EpipolarError):
    """An estimate cannot be made from the data given (too few views, no convergence)."""


class FileFormatError(EpipolarError):
    """A file cannot be read as the format it claims to be."""
