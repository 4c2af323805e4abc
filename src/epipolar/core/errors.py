"""The project's exceptions: one base, three kinds.

The CLI turns any :class:`EpipolarError` into a one-line ``error: <message>`` and exit
code 1. Anything else escaping the library is a bug and keeps its traceback.
"""

from __future__ import annotations

__all__ = ["CalibrationError", "EpipolarError", "FileFormatError", "InputError", "MAX_MESSAGE"]


#: The longest message an error keeps. A longer one quotes a hostile value at length: its middle
#: is cut, keeping the start (which file, which field) and the end (what to do).
MAX_MESSAGE = 600


class EpipolarError(Exception):
    """Base of every error epipolar raises on purpose (its message is one line of at most
    :data:`MAX_MESSAGE` characters: a value that would make it longer is cut)."""

    def __init__(self, *args: object) -> None:
        if len(args) == 1 and isinstance(args[0], str):
            text = " ".join(args[0].split()) if "\n" in args[0] else args[0]
            if len(text) > MAX_MESSAGE:
                text = f"{text[:MAX_MESSAGE - 160]} … {text[-157:]}"
            args = (text,)
        super().__init__(*args)


class InputError(EpipolarError, ValueError):
    """An argument or input file is not what the function needs."""


class CalibrationError(EpipolarError):
    """An estimate cannot be made from the data given (too few views, no convergence)."""


class FileFormatError(EpipolarError):
    """A file cannot be read as the format it claims to be."""
