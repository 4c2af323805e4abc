"""Camera devices: opened by index with settings (each checked after setting), the devices that
open, and a device that stops delivering frames told from a video that ends.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from epipolar.core.errors import EpipolarError, InputError
from epipolar.sources.frames import Source, VideoSource, open_source

__all__ = [
    "apply_settings", "available_cameras", "CameraSettings", "DeviceSource", "DeviceStoppedError",
    "open_capture_source", "source_fps",
]


log = logging.getLogger(__name__)


class DeviceStoppedError(EpipolarError):
    """A live camera device stopped delivering frames (unplugged, or its driver failed).

    Distinct from the end of a video: the capture stops, says so, and keeps its session.
    """


def source_fps(source: Source) -> float | None:
    """The frame rate a source reports (a device's, or a video file's), None when unknown."""
    fps = getattr(source, "fps", None)
    cap = getattr(source, "_cap", None)
    if fps is None and cap is not None:
        fps = cap.get(cv2.CAP_PROP_FPS)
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


def open_capture_source(spec: str | int, *, settings: CameraSettings | None = None, color: bool = False) -> Source:
    """A camera index (``0``), a video file or an image folder, as a :class:`Source`.

    Raises
    ------
    InputError
        A missing device (lists those that exist), or a path that names nothing.
    """
    if isinstance(spec, int) or (isinstance(spec, str) and spec.isdigit()):
        return DeviceSource(int(spec), settings=settings, color=color)
    if isinstance(spec, str) and not Path(spec).exists() and not any(c in spec for c in "*?["):
        raise InputError(f"{spec}: no such video file, image folder or camera index")
    return open_source(spec, color=color)
