"""Streams of frames: image files, videos and camera devices behind one :class:`Source`
interface, so a video file or an image folder stands in for a camera in tests and in the field.

Images are read as stored: **EXIF orientation is never applied** (conventions).
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from epipolar.core.errors import InputError
from epipolar.sources.images import IMAGE_SUFFIXES, collect_images, read_image

__all__ = ["Frame", "ImageFilesSource", "open_source", "Source", "VideoSource"]


@dataclass(frozen=True)
class Frame:
    """One image from a source, with where and when it was taken."""

    image: np.ndarray = field(repr=False)
    index: int
    name: str
    timestamp_s: float


class Source:
    """A stream of frames: a camera device, a video file or a list of image files.

    Use as an iterator or call :meth:`read` until it returns None; close it (or use
    ``with``) to release a device.
    """

    def read(self) -> Frame | None:  # pragma: no cover - interface
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __iter__(self) -> Iterator[Frame]:
        while (frame := self.read()) is not None:
            yield frame

    def __enter__(self) -> Source:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class ImageFilesSource(Source):
    """Frames from image files, in the order given (unreadable files are skipped and listed)."""

    def __init__(self, paths: Sequence[str | os.PathLike], *, color: bool = False) -> None:
        self.paths = [Path(p) for p in paths]
        self.color = color
        self.skipped: list[tuple[str, str]] = []
        self._next = 0

    def read(self) -> Frame | None:
        while self._next < len(self.paths):
            i = self._next
            self._next += 1
            r = read_image(self.paths[i], color=self.color)
            if r.image is None:
                self.skipped.append((r.path, r.error or "unreadable"))
                continue
            return Frame(r.image, i, r.path, time.time())
        return None


class VideoSource(Source):
    """Frames from a video file or a camera device index (OpenCV VideoCapture)."""

    def __init__(self, target: str | int, *, color: bool = False) -> None:
        self.target = target
        self.color = color
        self._cap = cv2.VideoCapture(target)
        if not self._cap.isOpened():
            what = f"camera {target}" if isinstance(target, int) else f"video {target!r}"
            raise InputError(f"{what}: cannot be opened")
        self._index = 0

    def read(self) -> Frame | None:
        ok, image = self._cap.read()
        if not ok or image is None:
            return None
        if not self.color and image.ndim == 3:
            image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        t = self._cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0 if isinstance(self.target, str) else time.time()
        frame = Frame(image, self._index, f"{self.target}#{self._index}", t)
        self._index += 1
        return frame

    def close(self) -> None:
        self._cap.release()


def open_source(spec: str | int | Sequence[str], *, color: bool = False) -> Source:
    """Open a camera index (``0``), a video file, an image folder, a glob or a list of files."""
    if isinstance(spec, int) or (isinstance(spec, str) and spec.isdigit()):
        return VideoSource(int(spec), color=color)
    if isinstance(spec, str) and Path(spec).is_file() and Path(spec).suffix.lower() not in IMAGE_SUFFIXES:
        return VideoSource(spec, color=color)
    items = [spec] if isinstance(spec, str) else list(spec)
    return ImageFilesSource(collect_images(items), color=color)
