"""Where the tasks of ``epipolar batch`` run: local worker processes, or a Dask distributed cluster.

Both executors take the same task (:func:`epipolar.apps.batch_jobs.run_chunk` and its small
arguments) and give back futures; the batch keeps only a bounded number in flight.

- :class:`LocalExecutor`: a pool of worker processes on this machine
  (:class:`concurrent.futures.ProcessPoolExecutor`, started by ``forkserver`` where the
  system has it, else ``spawn``, so no OpenCV thread state is copied into them; the
  fork server loads the task's modules once, and each worker is forked from it).
- Either way a task runs OpenCV on one thread (:func:`~epipolar.apps.batch_jobs.run_chunk`
  sets it for its process): the workers are the parallelism, and OpenCV's own threads on
  top of them would only compete for the same cores.
- :class:`DaskExecutor`: a running Dask scheduler (``dask scheduler`` and ``dask worker``,
  a ``LocalCluster``, or any deployment) through :class:`distributed.Client`: Dask's own
  scheduler places the tasks and its workers run them. Workers read the pairs and write the
  files themselves, so they must see the recording, the rig file and the output folder at
  the same paths as this machine (a shared file system).

Dask is imported only when a scheduler is used.
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import multiprocessing
import os
import re
import time
from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING, Any, Self

from epipolar.core.checks import check_int, check_real
from epipolar.core.errors import InputError

if TYPE_CHECKING:
    from distributed import Future

__all__ = ["BatchExecutor", "DaskExecutor", "LocalExecutor", "open_executor", "SCHEDULER_ENV"]


log = logging.getLogger(__name__)

#: The environment variable Dask itself reads for a scheduler's address.
SCHEDULER_ENV = "DASK_SCHEDULER_ADDRESS"

_ADDRESS = re.compile(r"^(tcp|tls|inproc|ucx|ws|wss)://\S+$")


_TASK_MODULE = "epipolar.apps.batch_jobs"


class BatchExecutor:
    """What the batch needs of an executor (see the two below).

    Attributes
    ----------
    description : str
        Where the tasks run, in words.
    """

    description: str = ""

    def submit(self, fn: Callable, *args: Any) -> Any:  # pragma: no cover - interface
        raise NotImplementedError

    def wait(self, futures: Iterable, timeout_s: float | None) -> tuple[set, set]:  # pragma: no cover - interface
        """``(done, not_done)`` once at least one future is done, or after ``timeout_s``."""
        raise NotImplementedError

    def result(self, future: Any) -> Any:  # pragma: no cover - interface
        """What the task of ``future`` (one that :meth:`submit` returned) gave back."""
        raise NotImplementedError

    def workers(self) -> int:  # pragma: no cover - interface
        """Workers that can take tasks now."""
        raise NotImplementedError

    def cancel(self, futures: Iterable) -> None:
        for f in futures:
            f.cancel()

    def close(self) -> None:
        pass

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class LocalExecutor(BatchExecutor):
    """Worker processes on this machine.

    Parameters
    ----------
    n_workers : int, optional
        Default: the number of CPU cores this process may use.
    """

    def __init__(self, n_workers: int | None = None) -> None:
        if n_workers is None:
            n_workers = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        self.n_workers = check_int(n_workers, "workers", low=1, high=1024, what="a number of worker processes")
        self.description = f"{self.n_workers} local worker process{'es' if self.n_workers != 1 else ''}"
        self._pool = self._start()

    def _start(self) -> cf.ProcessPoolExecutor:
        if "forkserver" in multiprocessing.get_all_start_methods():
            forkserver = multiprocessing.get_context("forkserver")
            # Loaded once by the fork server (when this process starts it), not once per worker.
            forkserver.set_forkserver_preload([_TASK_MODULE])
            return cf.ProcessPoolExecutor(max_workers=self.n_workers, mp_context=forkserver)
        return cf.ProcessPoolExecutor(max_workers=self.n_workers,  # pragma: no cover - no forkserver (Windows)
                                      mp_context=multiprocessing.get_context("spawn"))

    def submit(self, fn: Callable, *args: Any) -> cf.Future:
        try:
            return self._pool.submit(fn, *args)
        except cf.process.BrokenProcessPool:  # a worker died (killed, out of memory): start the pool again
            log.warning("a worker process died; starting the worker processes again")
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = self._start()
            return self._pool.submit(fn, *args)

    def wait(self, futures: Iterable, timeout_s: float | None) -> tuple[set, set]:
        done, not_done = cf.wait(list(futures), timeout=timeout_s, return_when=cf.FIRST_COMPLETED)
        return set(done), set(not_done)

    def result(self, future: cf.Future) -> Any:
        return future.result()

    def workers(self) -> int:
        return self.n_workers

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class DaskExecutor(BatchExecutor):
    """A Dask distributed scheduler and its workers.

    Parameters
    ----------
    address : str
        The scheduler, ``tcp://HOST:PORT``.
    timeout_s : float
        How long to try to reach it, and to wait for a first worker.

    Raises
    ------
    InputError
        If Dask is not installed, the address is not a scheduler address, the scheduler
        cannot be reached, or it has no worker within the time.
    """

    def __init__(self, address: str, *, timeout_s: float = 10.0) -> None:
        address = str(address).strip()
        if not _ADDRESS.match(address):
            raise InputError(f"scheduler: expected a Dask scheduler address such as tcp://HOST:PORT, got {address!r}")
        timeout_s = check_real(timeout_s, "timeout", low=0.0, low_open=True, what="a positive number of seconds")
        try:
            from distributed import Client
        except ImportError:  # pragma: no cover - a dependency of the package
            raise InputError("a Dask scheduler needs the 'distributed' package: pip install distributed") from None
        try:
            self.client = Client(address, timeout=timeout_s, set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise InputError(f"cannot reach the Dask scheduler at {address} within {timeout_s:g} s ({_short(exc)}); "
                             f"start one ('dask scheduler', then 'dask worker {address}'), or leave out --scheduler "
                             f"and {SCHEDULER_ENV} to run on this machine") from None
        try:
            self.client.wait_for_workers(1, timeout=timeout_s)
        except (OSError, TimeoutError):
            self.client.close()
            raise InputError(f"the Dask scheduler at {address} has no worker (waited {timeout_s:g} s): start one with "
                             f"'dask worker {address}'") from None
        self.address = address
        self.description = f"Dask scheduler {address}"

    def submit(self, fn: Callable, *args: Any) -> Any:
        return self.client.submit(fn, *args, pure=False)

    def wait(self, futures: Iterable, timeout_s: float | None) -> tuple[set, set]:
        # Polled: distributed.wait needs a default client, and this one is not made the default (the caller's own
        # Dask work must not land on this cluster by surprise).
        futures = list(futures)
        start, pause = time.monotonic(), 0.005
        while True:
            done = {f for f in futures if f.done()}
            if done or (timeout_s is not None and time.monotonic() - start >= timeout_s):
                return done, set(futures) - done
            time.sleep(pause)
            pause = min(2 * pause, 0.05)

    def result(self, future: Future) -> Any:
        return future.result()

    def workers(self) -> int:
        try:
            return len(self.client.scheduler_info(n_workers=-1).get("workers", {}))
        except TypeError:  # older distributed: no n_workers argument
            return len(self.client.scheduler_info().get("workers", {}))
        except OSError:
            return 0

    def cancel(self, futures: Iterable) -> None:
        futures = list(futures)
        if futures:
            self.client.cancel(futures)

    def close(self) -> None:
        self.client.close()


def _short(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= 160 else text[:159] + "…"


def open_executor(*, scheduler: str | None = None, workers: int | None = None,
                  timeout_s: float = 10.0) -> BatchExecutor:
    """A Dask executor when a scheduler address is given, else local worker processes.

    Raises
    ------
    InputError
        As :class:`DaskExecutor`; or both a scheduler and a number of local workers.
    """
    if scheduler:
        if workers is not None:
            raise InputError("give a Dask scheduler or a number of local workers, not both (the cluster has its own)")
        return DaskExecutor(scheduler, timeout_s=timeout_s)
    return LocalExecutor(workers)
