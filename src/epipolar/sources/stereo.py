"""Streams of stereo pairs, behind one :class:`PairSource` interface.

Every command that reads pairs (run mode, tracking, marker poses, guided capture,
calibration from videos) reads them through a :class:`PairSource`:

- :class:`StereoSource`: two single sources (cameras, videos, image folders) read in step;
  two devices are grabbed back to back, then decoded, so their exposures are as close as the
  drivers allow, and the time between the grabs is recorded;
- :class:`SideBySideSource`: one source whose frames hold both views side by side;
- :class:`FilePairSource`: image files paired by :mod:`epipolar.sources.pairs`;
- :class:`~epipolar.sources.videos.VideoPairs`: two videos read in step, sampled by frames or
  seconds, decoding only the frames kept;
- :class:`ArrayPairSource`: arrays in memory (tests, benchmarks);
- :class:`ReadAhead`: any recorded source read one pair ahead in a second thread.

:meth:`PairSource.read` gives a :class:`FramePair`, None at the end of a recording, and
raises :class:`~epipolar.core.errors.InputError` when a pair cannot be had now (an
unreadable image, a camera that gives no frame). A :attr:`~PairSource.live` source (a camera
device) may be closed and opened again after a failure. :func:`open_pairs` opens a source
from specs as the command line gives them.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import Future
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Self

import numpy as np

from epipolar.core.clock import utc_ms
from epipolar.core.errors import InputError
from epipolar.sources.frames import Frame, Source, VideoSource, describe_spec, is_device_spec, open_source, source_fps
from epipolar.sources.images import IMAGE_SUFFIXES
from epipolar.sources.pairs import StereoPair, pair_files, pair_side_by_side
from epipolar.sources.times import VIDEO_TIMES, RecordingTimes, file_pair_times

__all__ = [
    "ArrayPairSource", "FilePairSource", "FramePair", "open_pairs", "PairSource", "ReadAhead", "SideBySideSource",
    "StereoSource",
]


@dataclass(frozen=True, kw_only=True)
class FramePair:
    """One raw stereo pair: the two frames, what it is and when it was taken.

    Attributes
    ----------
    left_frame, right_frame : Frame
        The two views with their own index, name and time stamp (a video's position, a
        device's grab time).
    name : str
        What the pair is, for messages (``left/003.png``, ``camera 0 and camera 1 #17``).
    time : datetime
        When it was acquired, UTC, whole milliseconds.
    recording_s : float or None
        Where in its recording the pair lies, seconds from the first pair (a video's time
        stamp, a ``times.txt``, the file names: :mod:`epipolar.sources.times`); None for a
        camera device.
    """

    left_frame: Frame = field(repr=False)
    right_frame: Frame = field(repr=False)
    name: str
    time: datetime
    recording_s: float | None = None

    @property
    def left(self) -> np.ndarray:
        """The left image, (H, W) or (H, W, 3) uint8."""
        return self.left_frame.image

    @property
    def right(self) -> np.ndarray:
        """The right image, (H, W) or (H, W, 3) uint8."""
        return self.right_frame.image

    @property
    def index(self) -> int:
        """The frame number of the pair in its source, from 0."""
        return self.left_frame.index

    @property
    def t_left_s(self) -> float:
        return self.left_frame.timestamp_s

    @property
    def t_right_s(self) -> float:
        return self.right_frame.timestamp_s

    @classmethod
    def of(cls, left: np.ndarray, right: np.ndarray, *, index: int, name: str, t_left_s: float = 0.0,
           t_right_s: float | None = None, time: datetime | None = None) -> FramePair:
        """A pair from two images."""
        return cls(left_frame=Frame(left, index, f"{name}:left", t_left_s),
                   right_frame=Frame(right, index, f"{name}:right", t_left_s if t_right_s is None else t_right_s),
                   name=name, time=utc_ms() if time is None else time)


class PairSource:
    """A stream of stereo pairs (see the module).

    Attributes
    ----------
    name : str
        What the source is, for messages.
    live : bool
        A camera device: its pairs exist only now, and it may be opened again after a failure.
    """

    name: str = "pairs"
    live: bool = False
    #: Where :attr:`FramePair.recording_s` comes from, in words; "" when the pairs carry none (cameras).
    time_from: str = ""

    def read(self) -> FramePair | None:  # pragma: no cover - interface
        raise NotImplementedError

    def failed(self) -> list[int]:
        """The device indices that gave no frame at the last read (empty for recordings)."""
        return []

    def offset_summary(self) -> dict:
        """The time between the two views of the pairs read so far (see :class:`StereoSource`)."""
        return {"pairs": 0, "median_ms": None, "max_ms": None}

    def close(self) -> None:
        pass

    def __iter__(self) -> Iterator[FramePair]:
        while (pair := self.read()) is not None:
            yield pair

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _FramesPairSource(PairSource):
    """A pair source built on :meth:`read_pair`, which gives two frames or None."""

    _count = 0

    def read_pair(self) -> tuple[Frame, Frame] | None:  # pragma: no cover - interface
        raise NotImplementedError

    def read(self) -> FramePair | None:
        t = utc_ms()
        pair = self.read_pair()
        if pair is None:
            failed = self.failed()
            if failed:
                raise InputError(f"{', '.join(describe_spec(f) for f in failed)} gave no frame")
            return None
        self._count += 1
        return FramePair(left_frame=pair[0], right_frame=pair[1], name=f"{self.name} #{self._count}", time=t,
                         recording_s=pair[0].timestamp_s if self.time_from else None)


class SideBySideSource(_FramesPairSource):
    """One source whose frames hold two views side by side (left view in the left half)."""

    def __init__(self, source: Source) -> None:
        self.source = source
        self.live = source.live
        self.name = f"side-by-side {describe_spec(source.target) if source.target is not None else 'images'}"
        self.time_from = VIDEO_TIMES if isinstance(source, VideoSource) and not source.live else ""
        self._failed: list[int] = []

    def failed(self) -> list[int]:
        return list(self._failed)

    def read_pair(self) -> tuple[Frame, Frame] | None:
        f = self.source.read()
        self._failed = [self.source.target] if f is None and self.source.live else []  # type: ignore[list-item]
        if f is None:
            return None
        w = f.image.shape[1]
        if w % 2:
            raise InputError(f"side-by-side frames need an even width, got {w}")
        h = w // 2
        left = Frame(np.ascontiguousarray(f.image[:, :h]), f.index, f.name + ":left", f.timestamp_s)
        right = Frame(np.ascontiguousarray(f.image[:, h:]), f.index, f.name + ":right", f.timestamp_s)
        return left, right

    def close(self) -> None:
        self.source.close()


class StereoSource(_FramesPairSource):
    """Two sources read as one stream of pairs, as close together in time as the devices allow.

    For two devices, both are ``grab()``-ed back to back, then ``retrieve()``-d, so the
    exposures are as close as the drivers allow; ``offsets_s`` records the time between
    the two grabs of each pair (for files, the difference of their time stamps), and
    :meth:`describe_offsets` reports it. Files are read in step. Frames must agree in
    size, and sources in frame rate (a device's, or a video file's).

    Raises
    ------
    InputError
        Two sources of different image sizes or frame rates.
    """

    def __init__(self, left: Source, right: Source) -> None:
        self.left, self.right = left, right
        self.offsets_s: list[float] = []
        self.live = left.live or right.live
        self.name = f"{_what(left)} and {_what(right)}"
        recorded = all(isinstance(s, VideoSource) and not s.live for s in (left, right))
        self.time_from = VIDEO_TIMES if recorded else ""
        self._index = 0
        self._failed: list[int] = []
        lf, rf = source_fps(left), source_fps(right)
        if lf and rf and abs(lf - rf) > 0.5:
            raise InputError(f"the two cameras run at different frame rates: left {lf:g} fps, right {rf:g} fps; "
                             "frames read in step would not be taken at the same time")

    def failed(self) -> list[int]:
        return list(self._failed)

    def offset_summary(self) -> dict:
        """The time between the two views of the pairs read so far: ``pairs``, ``median_ms``, ``max_ms``.

        For two devices, the time between the two grabs; for files, the difference of
        their time stamps. ``median_ms`` and ``max_ms`` are None before the first pair.
        """
        d = np.abs(np.asarray(self.offsets_s, dtype=float))
        if d.size == 0:
            return {"pairs": 0, "median_ms": None, "max_ms": None}
        return {"pairs": int(d.size), "median_ms": float(1e3 * np.median(d)), "max_ms": float(1e3 * d.max())}

    def describe_offsets(self) -> str:
        """:meth:`offset_summary` in words."""
        o = self.offset_summary()
        if not o["pairs"]:
            return "no stereo pairs read"
        return (f"time between the two views of a pair: median {o['median_ms']:.1f} ms, "
                f"largest {o['max_ms']:.1f} ms, over {o['pairs']} pairs")

    def read_pair(self) -> tuple[Frame, Frame] | None:
        if self.left.live and self.right.live and isinstance(self.left, VideoSource) \
                and isinstance(self.right, VideoSource):
            t0 = time.perf_counter()
            ok_l = self.left.grab()
            t1 = time.perf_counter()
            ok_r = self.right.grab()
            self._failed = [s.target for s, ok in ((self.left, ok_l), (self.right, ok_r)) if not ok]  # type: ignore[misc]
            if not (ok_l and ok_r):
                return None
            li, ri = self.left.retrieve(), self.right.retrieve()
            self._failed = [s.target for s, f in ((self.left, li), (self.right, ri)) if f is None]  # type: ignore[misc]
            if li is None or ri is None:
                return None
            now = time.time()
            self.offsets_s.append(t1 - t0)
            lf = Frame(li.image, self._index, f"left#{self._index}", now)
            rf = Frame(ri.image, self._index, f"right#{self._index}", now + (t1 - t0))
        else:
            lf_, rf_ = self.left.read(), self.right.read()
            self._failed = [s.target for s, f in ((self.left, lf_), (self.right, rf_))  # type: ignore[misc]
                            if f is None and s.live]
            if lf_ is None or rf_ is None:
                return None
            lf, rf = lf_, rf_
            self.offsets_s.append(rf.timestamp_s - lf.timestamp_s)
        if lf.image.shape[:2] != rf.image.shape[:2]:
            raise InputError(f"the two cameras give different image sizes: left {lf.image.shape[1]}x{lf.image.shape[0]}, "
                             f"right {rf.image.shape[1]}x{rf.image.shape[0]}")
        self._index += 1
        return lf, rf

    def close(self) -> None:
        self.left.close()
        self.right.close()


def _what(source: Source) -> str:
    return describe_spec(source.target) if source.target is not None else "images"


class FilePairSource(PairSource):
    """Pairs from image files (:func:`epipolar.sources.pairs.pair_files` or ``pair_side_by_side``), in order.

    A pair that cannot be loaded raises InputError for that cycle; the next read moves on.
    """

    def __init__(self, pairs: Sequence[StereoPair], *, name: str = "image files", color: bool = False,
                 times: RecordingTimes | None = None) -> None:
        self.pairs = list(pairs)
        self.name = name
        self.color = color
        self.times = file_pair_times([p.left_path for p in self.pairs]) if times is None else times
        self.time_from = self.times.source
        self._next = 0

    def read(self) -> FramePair | None:
        if self._next >= len(self.pairs):
            return None
        pair = self.pairs[self._next]
        index = self._next
        self._next += 1
        t = utc_ms()
        left, right = pair.load(color=self.color)
        at = self.times.at(index)
        return FramePair(left_frame=Frame(left, index, pair.left_name, at or 0.0),
                         right_frame=Frame(right, index, pair.right_name, at or 0.0), name=pair.left_name, time=t,
                         recording_s=at)


class ArrayPairSource(PairSource):
    """Pairs from arrays in memory: for tests and benchmarks.

    Parameters
    ----------
    pairs : iterable of (left, right)
        Read in order; an item that is an exception instance is raised instead (a failure).
    repeat : bool
        Start again at the end (the list must then be a sequence), for endless runs.
    name : str
    live : bool
        Behave as a camera device (for tests of what a run does when a camera fails).
    """

    def __init__(self, pairs: Iterable, *, repeat: bool = False, name: str = "arrays", live: bool = False) -> None:
        self._items = list(pairs)
        self.repeat = repeat
        self.name = name
        self.live = live
        self._next = 0

    def read(self) -> FramePair | None:
        if self._next >= len(self._items):
            if not self.repeat or not self._items:
                return None
            self._next = 0
        item = self._items[self._next]
        self._next += 1
        if isinstance(item, BaseException):
            raise item
        left, right = item
        return FramePair.of(np.asarray(left), np.asarray(right), index=self._next - 1,
                            name=f"{self.name} #{self._next}")


class ReadAhead(PairSource):
    """Reads the next pair of a recorded source (files, a video) while the current one is measured.

    Decoding overlaps the matching, so a cycle waits only for what is not ready. Not for
    live cameras: a frame read ahead would be one cycle old when its cycle starts.
    Failures reach the caller at the :meth:`read` that would have returned that pair.
    """

    def __init__(self, inner: PairSource) -> None:
        from concurrent.futures import ThreadPoolExecutor

        if inner.live:
            raise InputError("ReadAhead: a live source must not be read ahead (its frames would be old)")
        self.inner = inner
        self.name, self.time_from = inner.name, inner.time_from
        self.live = False
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="epipolar-read-ahead")
        self._pending: Future[FramePair | None] | None = None

    def offset_summary(self) -> dict:
        return self.inner.offset_summary()

    def read(self) -> FramePair | None:
        if self._pending is None:
            self._pending = self._pool.submit(self.inner.read)
        pending: Future[FramePair | None] = self._pending
        self._pending = None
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


def _is_stream(spec: str | int) -> bool:
    """A camera index or a video file (not images), as :func:`open_source` tells them."""
    if is_device_spec(spec):
        return True
    p = Path(str(spec))
    return p.is_file() and p.suffix.lower() not in IMAGE_SUFFIXES


def _open_stream(spec: str | int, color: bool) -> Source:
    return open_source(int(spec) if is_device_spec(spec) else spec, color=color)


def open_pairs(left: str | int | None = None, right: str | int | None = None, *, sbs: str | int | None = None,
               color: bool = False, read_ahead: bool = False) -> PairSource:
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
    source = _open_pairs(left, right, sbs, color)
    return ReadAhead(source) if read_ahead and not source.live else source


def _open_pairs(left: str | int | None, right: str | int | None, sbs: str | int | None, color: bool) -> PairSource:
    if sbs is not None:
        if left is not None or right is not None:
            raise InputError("give either left and right sources, or one side-by-side source, not both")
        if _is_stream(sbs):
            return SideBySideSource(_open_stream(sbs, color))
        return FilePairSource(pair_side_by_side(str(sbs)), name=f"side-by-side images {sbs}", color=color)
    if left is None or right is None:
        raise InputError("give both a left and a right source (or one side-by-side source)")
    if _is_stream(left) or _is_stream(right):
        first = _open_stream(left, color)
        try:
            return StereoSource(first, _open_stream(right, color))
        except BaseException:
            first.close()
            raise
    return FilePairSource(pair_files(str(left), str(right)), name=f"images {left} and {right}", color=color)

