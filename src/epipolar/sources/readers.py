"""Where a run's stereo pairs come from: image files, two cameras or videos read in step, one
side-by-side source, arrays in memory, and recorded sources read one pair ahead.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Self

import numpy as np

from epipolar.core.errors import InputError
from epipolar.sources.frames import Source
from epipolar.sources.images import IMAGE_SUFFIXES
from epipolar.sources.pairs import StereoPair, pair_files, pair_side_by_side

__all__ = [
    "AcquiredPair", "ArrayPairReader", "describe_spec", "FilePairReader", "is_device_spec", "open_pairs",
    "PairReader", "ReadAhead", "StreamPairReader", "utc_ms",
]


def utc_ms(t: datetime | None = None) -> datetime:
    """A UTC time with whole milliseconds (what the file holds)."""
    t = datetime.now(UTC) if t is None else t
    if t.tzinfo is None:
        raise InputError("time: expected a time with a time zone (UTC)")
    t = t.astimezone(UTC)
    return t.replace(microsecond=t.microsecond // 1000 * 1000)


# Where pairs come from
@dataclass(frozen=True)
class AcquiredPair:
    """One raw stereo pair and when it was taken.

    Attributes
    ----------
    left, right : (H, W) or (H, W, 3) uint8 ndarray
    name : str
        What it is, for messages (``left/003.png``, ``camera 0 #17``).
    time : datetime
        Acquisition time, UTC.
    """

    left: np.ndarray = field(repr=False)
    right: np.ndarray = field(repr=False)
    name: str
    time: datetime


class PairReader:
    """Where a run's pairs come from.

    :meth:`read` returns the next pair, None when a finite source (files, a video) has
    ended, and raises :class:`~epipolar.core.errors.InputError` when a pair cannot be had now
    (an unreadable image, a camera that gives no frame). ``live`` readers (camera devices)
    are closed and opened again after a failure.
    """

    name: str = "pairs"
    live: bool = False

    def read(self) -> AcquiredPair | None:  # pragma: no cover - interface
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class FilePairReader(PairReader):
    """Pairs from image files (:func:`epipolar.sources.pairs.pair_files` or ``pair_side_by_side``), in order.

    A pair that cannot be loaded raises InputError for that cycle; the next read moves on.
    """

    def __init__(self, pairs: Sequence[StereoPair], *, name: str = "image files", color: bool = False) -> None:
        self.pairs = list(pairs)
        self.name = name
        self.color = color
        self._next = 0

    def read(self) -> AcquiredPair | None:
        if self._next >= len(self.pairs):
            return None
        pair = self.pairs[self._next]
        self._next += 1
        t = utc_ms()
        left, right = pair.load(color=self.color)
        return AcquiredPair(left, right, pair.left_name, t)


class StreamPairReader(PairReader):
    """Pairs from two video sources read in step, or one side-by-side source (``right=None``).

    Parameters
    ----------
    left : str or int
        A camera index (``0``) or a video file (or anything :func:`epipolar.sources.frames.open_source` opens).
    right : str or int, optional
        The right camera or video; None when ``left`` is side by side.
    """

    def __init__(self, left: str | int, right: str | int | None = None, *, color: bool = False) -> None:
        from epipolar.sources.devices import open_capture_source
        from epipolar.sources.stereo import SideBySideSource, StereoSource

        self.specs = (left, right)
        self.color = color
        self.live = any(is_device_spec(s) for s in self.specs if s is not None)
        self.name = (f"side-by-side {describe_spec(left)}" if right is None
                     else f"{describe_spec(left)} and {describe_spec(right)}")
        self._sources: list[Source] = []
        self._count = 0
        try:
            # The capture layer's sources: a missing camera lists the ones that open; two
            # devices are grabbed back to back, then retrieved, and the offset is recorded;
            # two sources of different sizes or frame rates are refused.
            self._sources = [open_capture_source(int(s) if is_device_spec(s) else s, color=color)
                             for s in self.specs if s is not None]
            self._pairs = (StereoSource(*self._sources) if len(self._sources) == 2
                           else SideBySideSource(self._sources[0]))
        except BaseException:
            self.close()
            raise

    @property
    def offsets(self) -> dict:
        """Time between the two views of the pairs read so far (two sources only; see StereoSource)."""
        return self._pairs.offset_summary() if hasattr(self._pairs, "offset_summary") else {"pairs": 0}

    def read(self) -> AcquiredPair | None:
        t = utc_ms()
        pair = self._pairs.read_pair()
        if pair is None:
            failed = (self._pairs.failed() if hasattr(self._pairs, "failed")
                      else [s for s in self.specs[:1] if is_device_spec(s)])
            if failed:
                raise InputError(f"{', '.join(describe_spec(f) for f in failed)} gave no frame")
            return None
        self._count += 1
        return AcquiredPair(pair[0].image, pair[1].image, f"{self.name} #{self._count}", t)

    def close(self) -> None:
        for source in self._sources:
            source.close()


class ArrayPairReader(PairReader):
    """Pairs from arrays in memory: for tests and benchmarks.

    Parameters
    ----------
    pairs : iterable of (left, right)
        Read in order; an item that is an exception instance is raised instead (a failure).
    repeat : bool
        Start again at the end (the list must then be a sequence), for endless runs.
    """

    def __init__(self, pairs: Iterable, *, repeat: bool = False, name: str = "arrays", live: bool = False) -> None:
        self._items = list(pairs)
        self.repeat = repeat
        self.name = name
        self.live = live
        self._next = 0

    def read(self) -> AcquiredPair | None:
        if self._next >= len(self._items):
            if not self.repeat or not self._items:
                return None
            self._next = 0
        item = self._items[self._next]
        self._next += 1
        if isinstance(item, BaseException):
            raise item
        left, right = item
        return AcquiredPair(np.asarray(left), np.asarray(right), f"{self.name} #{self._next}", utc_ms())


def is_device_spec(spec) -> bool:
    return isinstance(spec, int) or (isinstance(spec, str) and spec.isdigit())


def describe_spec(spec) -> str:
    return f"camera {int(spec)}" if is_device_spec(spec) else f"{spec}"


def _is_stream(spec) -> bool:
    """A camera index or a video file (not images), as :func:`epipolar.sources.frames.open_source` tells them."""
    if is_device_spec(spec):
        return True
    p = Path(str(spec))
    return p.is_file() and p.suffix.lower() not in IMAGE_SUFFIXES


class ReadAhead(PairReader):
    """Reads the next pair of a recorded source (files, a video) while the current one is measured.

    Decoding overlaps the matching, so a cycle waits only for what is not ready. Not for
    live cameras: a frame read ahead would be one cycle old when its cycle starts.
    Failures reach the caller at the :meth:`read` that would have returned that pair.
    """

    def __init__(self, inner: PairReader) -> None:
        from concurrent.futures import ThreadPoolExecutor

        if inner.live:
            raise InputError("ReadAhead: a live source must not be read ahead (its frames would be old)")
        self.inner = inner
        self.name = inner.name
        self.live = False
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="epipolar-read-ahead")
        self._pending = None

    def read(self) -> AcquiredPair | None:
        if self._pending is None:
            self._pending = self._pool.submit(self.inner.read)
        pending, self._pending = self._pending, None
        pair = pending.result()  # re-raises the reader's InputError here
        if pair is not None:
            self._pending = self._pool.submit(self.inner.read)
        return pair

    def close(self) -> None:
        if self._pending is not None:
            self._pending.cancel()
            with contextlib.suppress(Exception):
                self._pending.result()
            self._pending = None
        self._pool.shutdown(wait=True)
        self.inner.close()


def open_pairs(left: str | int | None = None, right: str | int | None = None, *, sbs: str | int | None = None,
               color: bool = False, read_ahead: bool = False) -> PairReader:
    """Open the pairs of a run: two sources (``left``, ``right``) or one side-by-side source.

    A source is a camera index (``0``), a video file, an image folder or a glob. Two image
    inputs are paired as every stereo command pairs them (:func:`epipolar.sources.pairs.pair_files`:
    by the numbers in the names, else in order). With ``read_ahead``, recorded sources
    (not cameras) are read one pair ahead (:class:`ReadAhead`).

    Raises
    ------
    InputError
        If the sources are not given as one of the two ways, or cannot be opened (a camera
        that does not open, a folder without images, unequal counts of images).
    """
    reader = _open_pairs(left, right, sbs, color)
    return ReadAhead(reader) if read_ahead and not reader.live else reader


def _open_pairs(left, right, sbs, color: bool) -> PairReader:
    if sbs is not None:
        if left is not None or right is not None:
            raise InputError("give either left and right sources, or one side-by-side source, not both")
        if _is_stream(sbs):
            return StreamPairReader(sbs, None, color=color)
        return FilePairReader(pair_side_by_side(str(sbs)), name=f"side-by-side images {sbs}", color=color)
    if left is None or right is None:
        raise InputError("give both a left and a right source (or one side-by-side source)")
    if _is_stream(left) or _is_stream(right):
        return StreamPairReader(left, right, color=color)
    return FilePairReader(pair_files(str(left), str(right)), name=f"images {left} and {right}", color=color)
