"""How a run stops on a signal: SIGINT, SIGTERM and SIGHUP end the loop as Ctrl-C does, so that the
distances file is marked ``stopped`` (docs/run-mode.md)."""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable

__all__ = ["STOP_SIGNALS", "StopRequested", "stop_on_signals"]


#: The signals that stop a run and mark its file ``stopped`` (SIGINT is Python's KeyboardInterrupt).
STOP_SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")


class StopRequested(BaseException):  # like KeyboardInterrupt: not an error, a request to stop
    """Raised in the main thread by SIGTERM or SIGHUP, so that the run ends as on Ctrl-C."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = int(signum)


def stop_on_signals() -> Callable[[], None]:
    """SIGTERM and SIGHUP raise StopRequested, SIGINT KeyboardInterrupt, whatever handler the process had
    (main thread only); returns what puts the old handlers back."""
    previous = {}
    if threading.current_thread() is threading.main_thread():
        def handler(signum, frame):
            if signum == signal.SIGINT:
                raise KeyboardInterrupt
            raise StopRequested(signum)

        for name in STOP_SIGNALS:
            sig = getattr(signal, name, None)
            if sig is not None:
                with contextlib.suppress(ValueError, OSError):
                    previous[sig] = signal.signal(sig, handler)

    def restore() -> None:
        for sig, old in previous.items():
            with contextlib.suppress(ValueError, OSError):
                signal.signal(sig, old)
    return restore
