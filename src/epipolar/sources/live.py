"""Reading live devices for capture: a device that gives no frame is read again, and one that stops
delivering is told from a video that ends.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Any

from epipolar.core.checks import check_int
from epipolar.core.errors import InputError
from epipolar.sources.frames import DeviceStoppedError, Frame, ImageFilesSource, Source
from epipolar.sources.stereo import SideBySideSource, StereoSource

__all__ = ["FrameReader", "single_reader", "stereo_reader"]


class FrameReader:
    """A ``read`` for :func:`run_capture`: the next frames by camera name, None at the end.

    A live device (:attr:`Source.live`) that returns no frame is read again; after
    ``max_misses`` reads in a row without a frame, or ``timeout_s`` without one, it counts
    as stopped and :class:`~epipolar.sources.frames.DeviceStoppedError` is raised ("camera
    0 stopped delivering frames"). A video or an image folder that returns no frame has
    ended: None.

    Parameters
    ----------
    read_once : callable
        One attempt: the frames by camera, or None.
    devices : list of int
        The device indices behind the stream (empty for files).
    end_message : str
        What the end of the stream means, in words ("the video ended").
    failed : callable, optional
        Which devices failed the last attempt (default: all of ``devices``).
    max_misses : int
    timeout_s : float
    retry_s : float
        Pause between attempts on a live device.
    """

    def __init__(self, read_once: Callable[[], dict[str, Frame] | None], *, devices: Sequence[int] = (),
                 end_message: str = "the source has no more frames",
                 failed: Callable[[], Sequence[int]] | None = None, max_misses: int = 30,
                 timeout_s: float = 5.0, retry_s: float = 0.02) -> None:
        check_int(max_misses, "max_misses", low=1)
        for name, v in (("timeout_s", timeout_s), ("retry_s", retry_s)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InputError(f"{name}: expected a number of at least 0, got {v!r}")
        self._read_once, self.devices, self.end_message = read_once, list(devices), end_message
        self._failed, self.max_misses, self.timeout_s, self.retry_s = failed, max_misses, timeout_s, retry_s

    def __call__(self) -> dict[str, Frame] | None:
        misses, t0 = 0, time.monotonic()
        while True:
            frames = self._read_once()
            if frames is not None:
                return frames
            if not self.devices:
                return None
            misses += 1
            waited = time.monotonic() - t0
            if misses >= self.max_misses or waited >= self.timeout_s:
                which = list(self._failed()) if self._failed is not None else []
                which = which or self.devices
                cams = " and ".join(f"camera {d}" for d in which)
                raise DeviceStoppedError(f"{cams} stopped delivering frames")
            time.sleep(self.retry_s)


def _end_message(sources: Sequence[Source]) -> str:
    if all(isinstance(s, ImageFilesSource) for s in sources):
        first = sources[0]
        assert isinstance(first, ImageFilesSource)
        n = len(first.paths)
        return f"all {n} photo{'' if n == 1 else 's'} judged"
    if all(isinstance(s.target, str) for s in sources):
        return "the video ended" if len(sources) == 1 else "the videos ended"
    return "the source has no more frames"


def single_reader(source: Source, camera: str = "cam", **kwargs: Any) -> FrameReader:
    """A ``read`` for :func:`run_capture` from one source (``kwargs``: :class:`FrameReader`'s)."""
    def once() -> dict[str, Frame] | None:
        f = source.read()
        return None if f is None else {camera: f}
    devices = [int(source.target)] if source.live and source.target is not None else []
    return FrameReader(once, devices=devices, end_message=_end_message([source]), **kwargs)


def stereo_reader(stereo: StereoSource | SideBySideSource, **kwargs: Any) -> FrameReader:
    """A ``read`` for :func:`run_capture` from a :class:`~epipolar.sources.stereo.StereoSource`
    (or a :class:`~epipolar.sources.stereo.SideBySideSource`): cameras ``left`` and ``right``."""
    def once() -> dict[str, Frame] | None:
        pair = stereo.read_pair()
        return None if pair is None else {"left": pair[0], "right": pair[1]}
    sources = [stereo.left, stereo.right] if isinstance(stereo, StereoSource) else [stereo.source]
    devices = [int(s.target) for s in sources if s.live and s.target is not None]
    return FrameReader(once, devices=devices, end_message=_end_message(sources), failed=stereo.failed, **kwargs)
