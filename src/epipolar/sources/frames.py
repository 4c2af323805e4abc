"""Streams of frames from one camera: image files, videos and camera devices, behind one
:class:`Source` interface, so a video file or an image folder stands in for a camera in tests
and in the field. Stereo pairs are :mod:`epipolar.sources.stereo`.

A *spec* names a source on the command line: a camera index (``0``), a video file, an image
folder, a glob or a list of files; :func:`open_source` opens any of them. A camera device is
**live** (:attr:`Source.live`): its frames exist only now, and it can stop delivering them
(:class:`DeviceStoppedError`), while a recording simply ends.

Images are read as stored: **EXIF orientation is never applied** (conventions).
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Self

import cv2
import numpy as np

from epipolar.core.errors import EpipolarError, InputError
from epipolar.sources.images import IMAGE_SUFFIXES, collect_images, read_image

__all__ = [
    "apply_settings", "available_cameras", "CameraSettings", "describe_spec", "DeviceSource", "DeviceStoppedError",
    "Frame", "ImageFilesSource", "is_device_spec", "open_source", "Source", "source_fps", "VideoSource",
]

log = logging.getLogger(__name__)


def is_device_spec(spec: object) -> bool:
    """Whether a spec names a camera device: an ``int`` or a string of digits (``"0"``)."""
    return (isinstance(spec, int) and not isinstance(spec, bool)) or (isinstance(spec, str) and spec.isdigit())


def describe_spec(spec: object) -> str:
    """A spec in words, for messages: ``camera 0`` or the path as given."""
    return f"camera {int(spec)}" if is_device_spec(spec) else f"{spec}"  # type: ignore[call-overload]


class DeviceStoppedError(EpipolarError):
    """A live camera device stopped delivering frames (unplugged, or its driver failed).

    Distinct from the end of a video: the capture stops, says so, and keeps its session.
    """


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
    ``with``) to release a device. A source opened from a camera index keeps the index in
    ``target`` (an ``int``); a video keeps its path (a ``str``).
    """

    target: str | int | None = None

    def read(self) -> Frame | None:  # pragma: no cover - interface
        raise NotImplementedError

    def close(self) -> None:
        pass

    @property
    def live(self) -> bool:
        """Whether this is a live camera device (opened by index), not a file, folder or video."""
        return isinstance(self.target, int) and not isinstance(self.target, bool)

    def __iter__(self) -> Iterator[Frame]:
        while (frame := self.read()) is not None:
            yield frame

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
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
    """Frames from a video file or a camera device index (OpenCV VideoCapture).

    Besides :meth:`read`, :meth:`grab` and :meth:`retrieve` split a read in two, so that two
    sources can be grabbed back to back and decoded after (or a frame skipped undecoded).
    """

    def __init__(self, target: str | int, *, color: bool = False) -> None:
        self.target = target
        self.color = color
        self._cap = cv2.VideoCapture(target)
        if not self._cap.isOpened():
            what = f"camera {target}" if isinstance(target, int) else f"video {target!r}"
            raise InputError(f"{what}: cannot be opened")
        self._index = 0
        self._grabbed_at: float | None = None

    @property
    def fps(self) -> float | None:
        """The frame rate the device or the file reports, None when unknown."""
        fps = self._cap.get(cv2.CAP_PROP_FPS)
        return float(fps) if fps and math.isfinite(fps) and fps > 0 else None

    def grab(self) -> bool:
        """Advance to the next frame without decoding it; False when there is none."""
        ok = bool(self._cap.grab())
        self._grabbed_at = time.time() if ok else None
        return ok

    def retrieve(self) -> Frame | None:
        """Decode the frame last grabbed (None when it cannot be decoded)."""
        ok, image = self._cap.retrieve()
        if not ok or image is None:
            return None
        return self._frame(image, self._grabbed_at)

    def read(self) -> Frame | None:
        ok, image = self._cap.read()
        if not ok or image is None:
            return None
        return self._frame(image, time.time())

    def _frame(self, image: np.ndarray, now: float | None) -> Frame:
        if not self.color and image.ndim == 3:
            image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        t = self._cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0 if isinstance(self.target, str) else (now or time.time())
        frame = Frame(image, self._index, f"{self.target}#{self._index}", t)
        self._index += 1
        return frame

    def close(self) -> None:
        self._cap.release()


def source_fps(source: Source) -> float | None:
    """The frame rate a source reports (a device's, or a video file's), None when unknown."""
    fps = getattr(source, "fps", None)
    return float(fps) if fps and np.isfinite(fps) and fps > 0 else None


@dataclass(frozen=True)
class CameraSettings:
    """Settings asked of a device; each is checked after setting, with a warning when ignored.

    Attributes
    ----------
    width_px, height_px : int or None
    fps : float or None
    autofocus_off : bool
    exposure : float or None
        The device's own exposure value (auto exposure is turned off when given).
    """

    width_px: int | None = None
    height_px: int | None = None
    fps: float | None = None
    autofocus_off: bool = True
    exposure: float | None = None


def available_cameras(max_index: int = 8) -> list[int]:
    """Indices of the camera devices that open (tries 0 .. ``max_index - 1``)."""
    found = []
    for i in range(max_index):
        cap = cv2.VideoCapture(i)
        try:
            if cap.isOpened():
                found.append(i)
        finally:
            cap.release()
    return found


def apply_settings(cap: cv2.VideoCapture, settings: CameraSettings, what: str) -> list[str]:
    """Set what ``settings`` asks on an open capture; returns a warning per setting not honoured."""
    warnings = []

    def ask(prop: int, value: float, name: str, tol: float = 0.5) -> None:
        cap.set(prop, value)
        got = cap.get(prop)
        if abs(got - value) > tol:
            warnings.append(f"{what}: the device did not take {name} {value:g} (it reports {got:g})")

    if settings.width_px is not None:
        ask(cv2.CAP_PROP_FRAME_WIDTH, settings.width_px, "width")
    if settings.height_px is not None:
        ask(cv2.CAP_PROP_FRAME_HEIGHT, settings.height_px, "height")
    if settings.fps is not None:
        ask(cv2.CAP_PROP_FPS, settings.fps, "frame rate", tol=0.6)
    if settings.autofocus_off:
        ask(cv2.CAP_PROP_AUTOFOCUS, 0, "autofocus off")
    if settings.exposure is not None:
        cap.set(cv2.CAP_PROP_AUTO_EXPOSURE, 1)  # V4L2: 1 = manual
        ask(cv2.CAP_PROP_EXPOSURE, settings.exposure, "exposure")
    for w in warnings:
        log.warning(w)
    return warnings


class DeviceSource(VideoSource):
    """A camera device by index, with settings; says which devices exist when it does not open.

    Raises
    ------
    InputError
        When the device does not open (the message lists those that do).
    """

    def __init__(self, index: int, *, settings: CameraSettings | None = None, color: bool = False) -> None:
        try:
            super().__init__(int(index), color=color)
        except InputError:
            others = available_cameras()
            listed = ", ".join(map(str, others)) if others else "none"
            raise InputError(f"camera {index}: no such device; the cameras that open are: {listed}") from None
        self.warnings = apply_settings(self._cap, settings, f"camera {index}") if settings else []

    @property
    def fps(self) -> float:
        return float(self._cap.get(cv2.CAP_PROP_FPS) or 0.0)


def open_source(spec: str | int | Sequence[str], *, settings: CameraSettings | None = None,
                color: bool = False) -> Source:
    """Open a camera index (``0``), a video file, an image folder, a glob or a list of files.

    Parameters
    ----------
    spec : int, str or sequence of str
    settings : CameraSettings, optional
        Asked of a camera device (ignored for files).
    color : bool
        BGR frames instead of grey.

    Raises
    ------
    InputError
        A missing device (the message lists those that exist), or a path that names nothing.
    """
    if is_device_spec(spec):
        return DeviceSource(int(spec), settings=settings, color=color)  # type: ignore[arg-type]
    if isinstance(spec, str) and not Path(spec).exists() and not any(c in spec for c in "*?["):
        raise InputError(f"{spec}: no such video file, image folder or camera index")
    if isinstance(spec, str) and Path(spec).is_file() and Path(spec).suffix.lower() not in IMAGE_SUFFIXES:
        return VideoSource(spec, color=color)
    items = [spec] if isinstance(spec, (str, os.PathLike)) else list(spec)  # type: ignore[arg-type]
    return ImageFilesSource(collect_images(items), color=color)
