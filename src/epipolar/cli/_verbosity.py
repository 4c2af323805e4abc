"""Verbosity of the CLI: ``-v``/``-vv`` before or after the command, third-party loggers kept quiet,
OpenCV's own warnings only with ``-vv``. Light on purpose: the group imports it before any command.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
from typing import Any

import click

__all__ = ["QUIET_LOGGERS", "group_verbosity", "quiet_opencv", "set_verbosity", "verbose_option"]

_VERBOSE_KEY = "epipolar.verbose"

#: Loggers of the libraries we use that are chatty at DEBUG; they stay at WARNING whatever -v says.
QUIET_LOGGERS = ("matplotlib", "PIL", "fontTools", "asyncio", "aiohttp", "urllib3", "selenium")


class _StderrHandler(logging.StreamHandler):
    """Log lines to whatever ``sys.stderr`` is now (tests replace it)."""

    def __init__(self) -> None:
        super().__init__(sys.stderr)

    @property
    def stream(self) -> Any:
        return sys.stderr

    @stream.setter
    def stream(self, value: Any) -> None:
        pass


def set_verbosity(count: int) -> None:
    """``-v``: epipolar's info lines; ``-vv``: its debug lines. Others' loggers stay at WARNING."""
    root = logging.getLogger()
    if not root.handlers:  # as logging.basicConfig would, once
        handler = _StderrHandler()
        handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
        root.addHandler(handler)
    for name in QUIET_LOGGERS:
        logging.getLogger(name).setLevel(logging.WARNING)
    logging.getLogger("epipolar").setLevel(logging.WARNING - 10 * min(int(count), 2))
    quiet_opencv(verbose=count >= 2)


def quiet_opencv(*, verbose: bool = False) -> None:
    """OpenCV's own ``[ WARN ]`` lines (a camera index that is not there, ...) only with -vv: the
    command says what went wrong in one line of its own."""
    os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")
    cv2 = sys.modules.get("cv2")
    if cv2 is not None:
        with contextlib.suppress(AttributeError):
            levels = cv2.utils.logging
            levels.setLogLevel(levels.LOG_LEVEL_WARNING if verbose else levels.LOG_LEVEL_ERROR)


def _verbose_callback(ctx: click.Context, param: click.Parameter, value: int) -> None:
    if not value:
        return
    root = ctx.find_root()
    total = root.meta.get(_VERBOSE_KEY, 0) + int(value)
    root.meta[_VERBOSE_KEY] = total
    set_verbosity(total)


def verbose_option() -> click.Option:
    """The ``-v/--verbose`` option every subcommand takes (counted with the group's)."""
    return click.Option(["-v", "--verbose"], count=True, expose_value=False, callback=_verbose_callback,
                        help="More log output (-v info, -vv debug); also before the command.")


def group_verbosity(ctx: click.Context, count: int) -> None:
    """The group's ``-v`` count, which a subcommand's adds to."""
    ctx.find_root().meta[_VERBOSE_KEY] = int(count)
    set_verbosity(count)


