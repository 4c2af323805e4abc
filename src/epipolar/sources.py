"""Where images come from: files, folders, globs, videos and camera devices.

Every later stage reads frames through the same :class:`Source` interface, so a video file
or an image folder stands in for a camera in tests and in the field.

Images are read as stored: **EXIF orientation is never applied** (conventions). When a
file carries an EXIF rotation, :func:`read_image` reports it so the caller can say so.
"""

from __future__ import annotations

import glob
import hashlib
import os
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from .errors import InputError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm", ".webp", ".jp2")
EXIF_ROTATION = {3: "rotate 180°", 6: "rotate 90° clockwise", 8: "rotate 90° counter-clockwise",
                 2: "mirror", 4: "mirror vertically", 5: "transpose", 7: "transverse"}


@dataclass(frozen=True)
class ImageRead:
    """The outcome of reading one image file.

    Attributes
    ----------
    path : str
    image : (H, W) uint8 ndarray or None
        Grey image as stored, None when unreadable.
    error : str or None
        Why it could not be read.
    exif_orientation : int or None
        The file's EXIF orientation tag when it asks for a rotation or flip (not applied).
    sha1 : str or None
        Digest of the file's bytes, to spot duplicates.
    """

    path: str
    image: np.ndarray | None = field(repr=False)
    error: str | None = None
    exif_orientation: int | None = None
    sha1: str | None = None


def _exif_orientation(data: bytes) -> int | None:
    if not (data[:2] == b"\xff\xd8" or data[:4] in (b"II*\x00", b"MM\x00*")):
        return None
    try:
        import io

        from PIL import Image

        with Image.open(io.BytesIO(data)) as im:
            value = im.getexif().get(0x0112)
    except Exception:  # a broken EXIF block is not our problem: the pixels may still be fine
        return None
    return int(value) if value and int(value) != 1 else None


def read_image(path: str | os.PathLike, *, color: bool = False) -> ImageRead:
    """Read an image file as stored (no EXIF rotation), grey unless ``color``.

    Never raises for a bad file: an unreadable, empty or truncated file comes back with
    ``image=None`` and ``error`` saying why.
    """
    p = str(path)
    try:
        data = Path(p).read_bytes()
    except OSError as exc:
        return ImageRead(p, None, f"cannot read the file ({exc.strerror})")
    if not data:
        return ImageRead(p, None, "the file is empty")
    digest = hashlib.sha1(data).hexdigest()
    if data[:2] == b"\xff\xd8" and b"\xff\xd9" not in data[-1024:]:
        return ImageRead(p, None, "the JPEG file is truncated (no end-of-image marker)", sha1=digest)
    flags = (cv2.IMREAD_COLOR if color else cv2.IMREAD_GRAYSCALE) | cv2.IMREAD_IGNORE_ORIENTATION
    image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), flags)
    if image is None or image.size == 0:
        return ImageRead(p, None, "not an image OpenCV can decode (unknown format or corrupt)", sha1=digest)
    if image.dtype != np.uint8:
        image = cv2.convertScaleAbs(image, alpha=255.0 / max(float(image.max()), 1.0))
    return ImageRead(p, image, None, _exif_orientation(data), digest)


def collect_images(inputs: Sequence[str | os.PathLike]) -> list[Path]:
    """Expand files, folders and glob patterns into a list of image paths.

    Folders give their image files in natural (number-aware) order; the order of the
    arguments is kept. A path that matches nothing is an error.

    Raises
    ------
    InputError
        If an argument names nothing, or nothing at all was found.
    """
    out: list[Path] = []
    for item in inputs:
        s = str(item)
        p = Path(s)
        if p.is_dir():
            files = [f for f in p.iterdir() if f.is_file() and f.suffix.lower() in IMAGE_SUFFIXES]
            if not files:
                raise InputError(f"{s}: the folder holds no images ({', '.join(IMAGE_SUFFIXES)})")
            out.extend(sorted(files, key=natural_key))
        elif p.is_file():
            out.append(p)
        elif glob.has_magic(s):
            matches = sorted((Path(m) for m in glob.glob(s) if Path(m).is_file()), key=natural_key)
            if not matches:
                raise InputError(f"{s}: the pattern matches no files")
            out.extend(matches)
        else:
            raise InputError(f"{s}: no such file or folder")
    if not out:
        raise InputError("no images given")
    return out


def natural_key(path: Path) -> tuple:
    """Sort key that orders ``img2`` before ``img10``."""
    import re

    return tuple(int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", path.name))


# --- frame sources -----------------------------------------------------------------------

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
