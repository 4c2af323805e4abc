"""Image files: read as stored (EXIF orientation never applied), and files, folders and globs
expanded into a list of images in natural order.
"""

from __future__ import annotations

import glob
import hashlib
import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from epipolar.core.errors import InputError

log = logging.getLogger(__name__)

__all__ = [
    "as_image", "collect_images", "EXIF_ROTATION", "IMAGE_SUFFIXES", "ImageLike", "ImageRead", "natural_key", "read_image",
]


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
    if _broken_link(Path(p)):
        return ImageRead(p, None, f"a broken link (to {os.readlink(p)!r}, which does not exist)")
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


#: What an entry point that takes an image accepts: an array, an image file's path, or what
#: :func:`read_image` gave.
ImageLike = np.ndarray | ImageRead | str | os.PathLike


def as_image(value: ImageLike, what: str = "image", *, color: bool = True) -> np.ndarray:
    """The pixels of an image given as an array, a path or an :class:`ImageRead`.

    An array is returned as it is (the caller checks its size and type); a path is read as
    stored (:func:`read_image`, colour unless ``color=False``).

    Raises
    ------
    InputError
        For a file that cannot be read or an ImageRead without pixels (the message names the
        file and why), or anything else, naming ``what``.

    Examples
    --------
    >>> as_image(np.zeros((4, 6), np.uint8)).shape
    (4, 6)
    """
    if isinstance(value, np.ndarray):
        return value
    if isinstance(value, (str, os.PathLike)):
        value = read_image(value, color=color)
    if isinstance(value, ImageRead):
        if value.image is None:
            raise InputError(f"{what} {value.path!r}: {value.error}")
        return value.image
    raise InputError(f"{what}: expected an image array, an image file's path or an ImageRead, got "
                     f"{type(value).__name__}")


def collect_images(inputs: Sequence[str | os.PathLike]) -> list[Path]:
    """Expand files, folders and glob patterns into a list of image paths.

    Folders give their image files in natural (number-aware) order; the order of the
    arguments is kept. A path that matches nothing is an error. A folder's subfolders are not
    read (a warning names them); a broken link named like an image is listed, so that its
    outcome says it cannot be read.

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
            entries = list(p.iterdir())
            # a broken link named like an image is kept: reading it fails, and the image's outcome says why
            files = [f for f in entries if f.suffix.lower() in IMAGE_SUFFIXES and (f.is_file() or _broken_link(f))]
            folders = sorted((f.name for f in entries if f.is_dir()), key=lambda n: natural_key(Path(n)))
            if folders:
                shown = ", ".join(folders[:3]) + (f" and {len(folders) - 3} more" if len(folders) > 3 else "")
                log.warning("%s: %d subfolder%s not read (%s); give a subfolder as its own argument to use its "
                            "images", s, len(folders), "s" if len(folders) != 1 else "", shown)
            if not files:
                raise InputError(f"{s}: the folder holds no images ({', '.join(IMAGE_SUFFIXES)})")
            out.extend(sorted(files, key=natural_key))
        elif p.is_file() or _broken_link(p):
            out.append(p)
        elif glob.has_magic(s):
            matches = sorted((Path(m) for m in glob.glob(s) if Path(m).is_file() or _broken_link(Path(m))),
                             key=natural_key)
            if not matches:
                raise InputError(f"{s}: the pattern matches no files")
            out.extend(matches)
        else:
            raise InputError(f"{s}: no such file or folder")
    if not out:
        raise InputError("no images given")
    return out


def _broken_link(path: Path) -> bool:
    return path.is_symlink() and not path.exists()


def natural_key(path: Path) -> tuple:
    """Sort key that orders ``img2`` before ``img10``."""
    import re

    return tuple(int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", path.name))
