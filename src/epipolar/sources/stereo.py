"""Stereo pairs read as one stream: two sources grabbed close in time, or one side-by-side source.
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from epipolar.core.errors import InputError
from epipolar.sources.devices import source_fps
from epipolar.sources.frames import Frame, Source

__all__ = ["SideBySideSource", "StereoSource"]


class SideBySideSource(Source):
    """One device whose frames hold two views side by side: yields the left or right half."""

    def __init__(self, source: Source) -> None:
        self.source = source
        self._pending: Frame | None = None

    def read_pair(self) -> tuple[Frame, Frame] | None:
        f = self.source.read()
        if f is None:
            return None
        w = f.image.shape[1]
        if w % 2:
            raise InputError(f"side-by-side frames need an even width, got {w}")
        h = w // 2
        left = Frame(np.ascontiguousarray(f.image[:, :h]), f.index, f.name + ":left", f.timestamp_s)
        right = Frame(np.ascontiguousarray(f.image[:, h:]), f.index, f.name + ":right", f.timestamp_s)
        return left, right

    def read(self) -> Frame | None:
        pair = self.read_pair()
        return None if pair is None else pair[0]

    def close(self) -> None:
        self.source.close()


class StereoSource:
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
        self._index = 0
        self._failed: list[int] = []
        lf, rf = source_fps(left), source_fps(right)
        if lf and rf and abs(lf - rf) > 0.5:
            raise InputError(f"the two cameras run at different frame rates: left {lf:g} fps, right {rf:g} fps; "
                             "frames read in step would not be taken at the same time")
        self._size = None

    def failed(self) -> list[int]:
        """The device indices that gave no frame at the last read (empty for files)."""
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
        lc, rc = getattr(self.left, "_cap", None), getattr(self.right, "_cap", None)
        devices = isinstance(getattr(self.left, "target", None), int) and isinstance(getattr(self.right, "target", None), int)
        if devices and lc is not None and rc is not None:
            t0 = time.perf_counter()
            ok_l = lc.grab()
            t1 = time.perf_counter()
            ok_r = rc.grab()
            self._failed = [s.target for s, ok in ((self.left, ok_l), (self.right, ok_r)) if not ok]
            if not (ok_l and ok_r):
                return None
            _, li = lc.retrieve()
            _, ri = rc.retrieve()
            self._failed = [s.target for s, im in ((self.left, li), (self.right, ri)) if im is None]
            if li is None or ri is None:
                return None
            if li.ndim == 3 and not self.left.color:
                li, ri = cv2.cvtColor(li, cv2.COLOR_BGR2GRAY), cv2.cvtColor(ri, cv2.COLOR_BGR2GRAY)
            now = time.time()
            self.offsets_s.append(t1 - t0)
            lf = Frame(li, self._index, f"left#{self._index}", now)
            rf = Frame(ri, self._index, f"right#{self._index}", now + (t1 - t0))
        else:
            lf, rf = self.left.read(), self.right.read()
            self._failed = [s.target for s, f in ((self.left, lf), (self.right, rf))
                            if f is None and isinstance(getattr(s, "target", None), int)]
            if lf is None or rf is None:
                return None
            self.offsets_s.append(rf.timestamp_s - lf.timestamp_s)
        if lf.image.shape[:2] != rf.image.shape[:2]:
            raise InputError(f"the two cameras give different image sizes: left {lf.image.shape[1]}x{lf.image.shape[0]}, "
                             f"right {rf.image.shape[1]}x{rf.image.shape[0]}")
        self._index += 1
        return lf, rf

    def close(self) -> None:
        self.left.close()
        self.right.close()
