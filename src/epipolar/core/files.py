"""Files written atomically, outputs checked before any work, text files read with a size cap.

Writes go to a temporary file in the same folder, flushed, then renamed over the target
(:func:`atomic_write_bytes`). A symbolic link is written through: the link stays and its
target is replaced. A target that is not a regular file (a folder, a device, a FIFO) is
refused. :func:`check_outputs` refuses, before a command starts, an output that is one of
its inputs (by path and by :func:`os.path.samefile`, hard links too), an output given twice,
and an output that is not a regular file. Images are encoded by OpenCV
(:func:`encode_image`) and written the same way (:func:`write_image`).
"""

from __future__ import annotations

import contextlib
import os
import secrets
import stat
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

from epipolar.core.errors import FileFormatError, InputError

if TYPE_CHECKING:
    import numpy as np

__all__ = [
    "atomic_write_bytes", "atomic_write_text", "atomic_writer", "check_input_file", "check_outputs", "encode_image",
    "MAX_TEXT_BYTES", "output_lock", "PathLike", "read_text_file", "write_image",
]


PathLike = str | os.PathLike[str]

#: Largest text file read (camera, rig, board, calibration YAML): 64 MiB. Real files are far
#: smaller (a 200-view calibration record is a few MB); a larger one is refused unread.
MAX_TEXT_BYTES = 64 * 2**20

_KINDS = ((stat.S_ISDIR, "a folder"), (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISSOCK, "a socket"))


def _kind(mode: int) -> str:
    return next((what for test, what in _KINDS if test(mode)), "not a regular file")


def _stat(path: Path) -> os.stat_result | None:
    """``os.stat`` through links; None when nothing is there (or a link points nowhere)."""
    try:
        return os.stat(path)
    except (FileNotFoundError, NotADirectoryError):
        return None
    except OSError as exc:
        raise InputError(f"cannot write {str(path)!r}: {exc.strerror or exc}") from None


def _prepare_write(path: Path) -> tuple[Path, Path, os.stat_result | None]:
    """The file a write of ``path`` replaces (links resolved: written through, never replaced), a
    fresh temporary name beside it and the target's stat (None when new); refuses a target that
    is not a regular file and creates the folder."""
    target = Path(os.path.realpath(path))
    st = _stat(target)
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise InputError(f"cannot write {str(path)!r}: it is {_kind(st.st_mode)}, not a regular file; "
                         "give the path of a file")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot write {str(path)!r}: cannot create its folder ({exc.strerror or exc})") from None
    return target, target.with_name(f".{target.name}.{secrets.token_hex(4)}.tmp"), st


def _install(tmp: Path, target: Path, st: os.stat_result | None) -> None:
    """Put a written temporary file in place of ``target``, keeping an existing file's permissions."""
    if st is not None:
        with contextlib.suppress(OSError):
            os.chmod(tmp, stat.S_IMODE(st.st_mode))
    os.replace(tmp, target)


def _discard(tmp: Path | None, path: Path, exc: BaseException) -> None:
    """After a failed write: remove the temporary file (None: none was created); an OSError is
    raised again as an InputError naming ``path``."""
    if tmp is not None:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
    if isinstance(exc, OSError):
        raise InputError(f"cannot write {str(path)!r}: {exc.strerror or exc}") from None


def atomic_write_bytes(path: PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` so that readers see the old file or the new one, never half.

    The bytes go to a temporary file in the same folder, are flushed to disk, and replace
    ``path`` with :func:`os.replace`. A symbolic link is written through: its target is
    replaced and the link stays. Missing parent folders are created. An existing file's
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
        If ``path`` (or what its link points to) is a folder, a device, a FIFO or anything
        else that is not a regular file, if the folder cannot be created or the file cannot
        be written (the message names the path and says why); the old file, if any, is then
        left untouched.
    """
    path = Path(path)
    target, tmp, st = _prepare_write(path)
    created = False
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666)
        created = True
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        _install(tmp, target, st)
    except BaseException as exc:
        _discard(tmp if created else None, path, exc)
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
    the ``with`` block ends without an error, as :func:`atomic_write_bytes` does (a link
    is written through). On an error the temporary file is removed and the old file, if
    any, is left untouched. Newlines are written as given.

    Examples
    --------
    >>> with atomic_writer("table.csv") as f:   # doctest: +SKIP
    ...     for line in lines:
    ...         f.write(line)

    Raises
    ------
    InputError
        If ``path`` (or what its link points to) is not a regular file, or the folder
        cannot be created or the file cannot be written (the message names the path and
        says why).
    """
    path = Path(path)
    target, tmp, st = _prepare_write(path)
    try:
        f = open(tmp, "x", encoding=encoding, newline="")  # noqa: SIM115 - closed below, before the rename
    except OSError as exc:
        raise InputError(f"cannot write {str(path)!r}: {exc.strerror or exc}") from None
    try:
        with f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        _install(tmp, target, st)
    except BaseException as exc:
        _discard(tmp, path, exc)
        raise


def _identity(path: PathLike) -> tuple[str, tuple[int, int] | None]:
    """The resolved path and, for an existing file, ``(st_dev, st_ino)``."""
    real = os.path.realpath(path)
    try:
        st = os.stat(real)
    except OSError:
        return real, None
    return real, (st.st_dev, st.st_ino)


def _same_file(a: str, b: str) -> str:
    """How two names of outputs are one file, in words: the same path, a link and its target, two links."""
    if os.path.abspath(a) == os.path.abspath(b):
        return "the same path given twice"
    links = [n for n in (a, b) if os.path.islink(n)]
    if len(links) == 1:
        link, target = links[0], b if links[0] == a else a
        return f"one file ({link!r} is a link to {target!r})"
    if len(links) == 2:
        return f"one file (both links to {os.path.realpath(a)!r})"
    return "one file (hard links: two names of the same file)"


def _check_folder_writable(folder: Path, name: str) -> None:
    """The nearest existing folder of an output must let us create files (it is created below it)."""
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    if folder.is_dir() and not os.access(folder, os.W_OK | os.X_OK):
        raise InputError(f"cannot write {name!r}: the folder {str(folder)!r} is not writable; write the output "
                         "somewhere you can")


def check_outputs(outputs: Iterable[PathLike | None] = (), *, inputs: Iterable[PathLike | None] = (),
                  folders: Iterable[PathLike | None] = (), streams: Iterable[PathLike | None] = ()) -> None:
    """Refuse, before any work, outputs that would destroy a file or cannot be written.

    An output file is refused when it is one of the inputs (same resolved path, or the
    same file by :func:`os.path.samefile`: a hard link, a link), when two outputs are the
    same file, when it exists and is not a regular file (a folder, a device, a FIFO), and
    when its folder is not writable.
    A link is fine: it is written through. An output folder is refused when it exists and
    is not a folder. ``-`` (standard output) and None are skipped.

    Parameters
    ----------
    outputs : iterable of path
        Files the command writes (atomically).
    inputs : iterable of path
        Files the command reads (images, videos, camera, rig and board files). Folders
        among them are not expanded: pass the files read from them.
    folders : iterable of path
        Folders the command writes into (created when missing).
    streams : iterable of path
        Files written line by line as the command runs (JSON lines, CSV); a FIFO or a
        character device is accepted there, since a stream may go to another program.

    Raises
    ------
    InputError
        Naming the output and what is wrong with it.
    """
    seen_inputs: dict[str, str] = {}
    seen_ids: dict[tuple[int, int], str] = {}
    for p in inputs:
        if p is None or str(p) == "-":
            continue
        real, ident = _identity(p)
        seen_inputs.setdefault(real, str(p))
        if ident is not None:
            seen_ids.setdefault(ident, str(p))
    written: dict[str, str] = {}
    written_ids: dict[tuple[int, int], str] = {}
    for p, is_stream in [(p, False) for p in outputs] + [(p, True) for p in streams]:
        if p is None or str(p) == "-":
            continue
        name = str(p)
        real, ident = _identity(p)
        source = seen_inputs.get(real) or (seen_ids.get(ident) if ident is not None else None)
        if source is not None:
            same = "" if os.path.abspath(source) == os.path.abspath(name) else f" ({source!r} is the same file)"
            raise InputError(f"output {name!r} is one of this command's inputs{same}; writing it would destroy "
                             "it: choose another output path")
        other = written.get(real) or (written_ids.get(ident) if ident is not None else None)
        if other is not None:
            raise InputError(f"outputs {other!r} and {name!r} are {_same_file(other, name)}; each output needs its "
                             "own path")
        written[real] = name
        if ident is not None:
            written_ids[ident] = name
        st = _stat(Path(real))
        if st is not None and not stat.S_ISREG(st.st_mode):
            if is_stream and (stat.S_ISFIFO(st.st_mode) or stat.S_ISCHR(st.st_mode)):
                continue
            raise InputError(f"output {name!r} is {_kind(st.st_mode)}, not a regular file; give the path of a "
                             "file")
        if st is None or not is_stream:  # a new file, or one replaced through a temporary file beside it
            _check_folder_writable(Path(real).parent, name)
    for p in folders:
        if p is None:
            continue
        st = _stat(Path(os.path.realpath(p)))
        if st is not None and not stat.S_ISDIR(st.st_mode):
            kind = "a file" if stat.S_ISREG(st.st_mode) else _kind(st.st_mode)
            raise InputError(f"output folder {str(p)!r} is {kind}, not a folder; give a folder (it is created "
                             "when missing)")


@contextlib.contextmanager
def output_lock(path: PathLike) -> Iterator[Path | None]:
    """Hold an advisory lock on an output while the ``with`` block runs: ``<output>.lock`` beside it.

    Two runs onto one output (and its caches) would interleave their writes; the second is
    refused at once, in one line that names the first's process. The lock is the kernel's
    (``flock`` on the lock file), so it ends with its process: a crash or a kill never leaves
    a lock held, and the next run takes over a file a killed run left. The file is removed
    when the block ends. Links are followed (two links to one file share its lock). Yields
    the lock file, or None where the system has no ``flock`` (Windows: no lock).

    Raises
    ------
    InputError
        If another process holds the lock, or the lock file cannot be made.
    """
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows
        yield None
        return
    target = Path(os.path.realpath(path))
    lock = target.with_name(target.name + ".lock")
    while True:
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise InputError(f"cannot lock {str(path)!r} ({lock}: {exc.strerror or exc})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.read(fd, 32).decode("ascii", "replace").strip() or "?"
            os.close(fd)
            raise InputError(f"{str(path)!r} is being written by another epipolar run (process {holder[:12]}, lock "
                             f"{lock}); wait for it to end, or write elsewhere") from None
        try:  # the file locked must still be the one at that path (a run that ended removes it)
            current = os.stat(lock).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            current = False
        if current:
            break
        os.close(fd)
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield lock
    finally:
        with contextlib.suppress(OSError):
            os.unlink(lock)  # while still held: a run waiting on this file sees it gone and makes its own
        os.close(fd)


def check_input_file(path: PathLike, what: str) -> Path:
    """``path`` as a Path, or an InputError that names it (missing, a folder)."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{what} {str(path)!r}: no such file")
    if path.is_dir():
        raise InputError(f"{what} {str(path)!r}: is a folder, not a file")
    return path


def read_text_file(path: PathLike, what: str, *, max_bytes: int = MAX_TEXT_BYTES) -> str:
    """The text of a file, or an InputError (missing, a folder, too large) / FileFormatError (not text).

    At most ``max_bytes`` are read: a larger file (or an endless one such as a device) is
    refused without reading it into memory.
    """
    path = check_input_file(path, what)
    try:
        with path.open("rb") as f:
            raw = f.read(max_bytes + 1)
    except OSError as exc:
        raise InputError(f"{what} {str(path)!r}: cannot read it ({exc.strerror or exc})") from None
    if len(raw) > max_bytes:
        raise InputError(f"{what} {str(path)!r}: larger than {max_bytes / 2**20:g} MiB, which no such file is; "
                         "check that this is the right file")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise FileFormatError(f"{what} {str(path)!r}: not a text file (it is not UTF-8)") from None
    return text.replace("\r\n", "\n").replace("\r", "\n")  # as Python's text mode reads it


def encode_image(image: np.ndarray, suffix: str = ".png", params: tuple[int, ...] | list[int] = ()) -> bytes:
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
    return bytes(data.tobytes())


def write_image(path: PathLike, image: np.ndarray, *, params: tuple[int, ...] | list[int] = ()) -> Path:
    """Encode ``image`` by the suffix of ``path`` and write it atomically (:func:`atomic_write_bytes`).

    Returns
    -------
    Path
        ``path``.
    """
    return atomic_write_bytes(path, encode_image(image, Path(path).suffix.lower() or ".png", params))
