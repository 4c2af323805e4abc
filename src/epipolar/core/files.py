"""Files written atomically: a temporary file in the same folder, flushed, then renamed over the target.

Images are encoded by OpenCV (:func:`encode_image`) and written the same way (:func:`write_image`).
"""

from __future__ import annotations

import contextlib
import os
import secrets
import stat
from collections.abc import Iterator
from pathlib import Path
from typing import TextIO

from epipolar.core.errors import FileFormatError, InputError

__all__ = [
    "atomic_write_bytes", "atomic_write_text", "atomic_writer", "encode_image", "PathLike", "read_text_file",
    "write_image",
]


PathLike = str | os.PathLike


def atomic_write_bytes(path: PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` so that readers see the old file or the new one, never half.

    The bytes go to a temporary file in the same folder, are flushed to disk, and replace
    ``path`` with :func:`os.replace`. Missing parent folders are created. An existing file's
    permissions are kept; a new file gets the usual ones (``0o666`` less the umask).

    Parameters
    ----------
    path : str or os.PathLike
    data : bytes

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    InputError
        If the folder cannot be created or the file cannot be written (the message names
        the path and says why); the old file, if any, is then left untouched.
    """
    path = Path(path)
    if path.is_dir():
        raise InputError(f"cannot write {str(path)!r}: it is a folder")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot write {str(path)!r}: cannot create its folder ({exc.strerror or exc})") from None
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    created = False
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666)
        created = True
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        with contextlib.suppress(OSError):
            os.chmod(tmp, stat.S_IMODE(path.stat().st_mode))  # keep an existing file's permissions
        os.replace(tmp, path)
    except BaseException as exc:
        if created:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        if isinstance(exc, OSError):
            raise InputError(f"cannot write {str(path)!r}: {exc.strerror or exc}") from None
        raise
    return path


def atomic_write_text(path: PathLike, text: str, *, encoding: str = "utf-8") -> Path:
    """:func:`atomic_write_bytes` for text (no newline translation)."""
    return atomic_write_bytes(path, text.encode(encoding))


@contextlib.contextmanager
def atomic_writer(path: PathLike, *, encoding: str = "utf-8") -> Iterator[TextIO]:
    """A text file written piece by piece, that readers see whole or not at all.

    For files too long to hold in memory (a table of a whole recording): the text goes to
    a temporary file in the same folder, which replaces ``path`` (:func:`os.replace`) when
    the ``with`` block ends without an error. On an error the temporary file is removed and
    the old file, if any, is left untouched. Newlines are written as given.

    Examples
    --------
    >>> with atomic_writer("table.csv") as f:   # doctest: +SKIP
    ...     for line in lines:
    ...         f.write(line)

    Raises
    ------
    InputError
        If the folder cannot be created or the file cannot be written (the message names
        the path and says why).
    """
    path = Path(path)
    if path.is_dir():
        raise InputError(f"cannot write {str(path)!r}: it is a folder")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot write {str(path)!r}: cannot create its folder ({exc.strerror or exc})") from None
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    try:
        f = open(tmp, "x", encoding=encoding, newline="")  # noqa: SIM115 - closed below, before the rename
    except OSError as exc:
        raise InputError(f"cannot write {str(path)!r}: {exc.strerror or exc}") from None
    try:
        with f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        with contextlib.suppress(OSError):
            os.chmod(tmp, stat.S_IMODE(path.stat().st_mode))
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise InputError(f"cannot write {str(path)!r}: {exc.strerror or exc}") from None
        raise


def read_text_file(path: PathLike, what: str) -> str:
    """The text of a file, or an InputError (missing, a folder) / FileFormatError (not text)."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{what} {str(path)!r}: no such file")
    if path.is_dir():
        raise InputError(f"{what} {str(path)!r}: is a folder, not a file")
    try:
        return path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise FileFormatError(f"{what} {str(path)!r}: not a text file (it is not UTF-8)") from None
    except OSError as exc:
        raise InputError(f"{what} {str(path)!r}: cannot read it ({exc.strerror or exc})") from None


def encode_image(image, suffix: str = ".png", params: tuple[int, ...] | list[int] = ()) -> bytes:
    """Encode an image as a file of its kind (``.png``, ``.jpg``, ...) with OpenCV.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) ndarray
        uint8 (any format) or uint16 (PNG, TIFF), BGR channel order.
    suffix : str
        The file kind, as a suffix.
    params : sequence of int
        OpenCV's ``imwrite`` flags (``[cv2.IMWRITE_JPEG_QUALITY, 95]``).

    Raises
    ------
    InputError
        If OpenCV cannot encode the image as that kind.
    """
    import cv2

    ok, data = cv2.imencode(suffix, image, list(params))
    if not ok:
        raise InputError(f"cannot encode a {getattr(image, 'dtype', '?')} image of shape "
                         f"{getattr(image, 'shape', '?')} as {suffix}")
    return data.tobytes()


def write_image(path: PathLike, image, *, params: tuple[int, ...] | list[int] = ()) -> Path:
    """Encode ``image`` by the suffix of ``path`` and write it atomically (:func:`atomic_write_bytes`).

    Returns
    -------
    Path
        ``path``.
    """
    return atomic_write_bytes(path, encode_image(image, Path(path).suffix.lower() or ".png", params))
