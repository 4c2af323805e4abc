"""Pieces shared by the CLI commands: parameter types, the console, progress bars, output checks,
standard output as a file, verbosity, and options that take the files a shell expanded.
"""

from __future__ import annotations

import contextlib
import glob
import logging
import os
import sys
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

import click
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeRemainingColumn,
)

from epipolar.core.camera import ImageSize
from epipolar.core.errors import EpipolarError, InputError
from epipolar.core.files import check_outputs
from epipolar.core.units import parse_length, parse_range
from epipolar.targets.board import Board, parse_board

console = Console()
err_console = Console(stderr=True)


#: ``ctx.meta`` key of the input files a parameter type read (a board file), for :func:`guard_outputs`.
_INPUTS_KEY = "epipolar.inputs"


class BoardType(click.ParamType):
    """``--board SPEC``: a board spec string or a YAML/JSON board file (remembered as an input)."""

    name = "SPEC"

    def convert(self, value, param, ctx) -> Board:
        if isinstance(value, Board):
            return value
        if ctx is not None and str(value).strip().lower().endswith((".yaml", ".yml", ".json")):
            ctx.meta.setdefault(_INPUTS_KEY, []).append(str(value).strip())
        try:
            return parse_board(value)
        except EpipolarError as exc:
            self.fail(str(exc), param, ctx)


class LengthType(click.ParamType):
    """A length with a unit, e.g. ``25mm``; converted to metres."""

    name = "LENGTH"

    def convert(self, value, param, ctx) -> float:
        if isinstance(value, float):
            return value
        try:
            return parse_length(value, name=f"--{param.name.replace('_', '-')}" if param else "length")
        except EpipolarError as exc:
            self.fail(str(exc), param, ctx)


class ImageSizeType(click.ParamType):
    """``WxH``, e.g. ``1280x720``."""

    name = "WxH"

    def convert(self, value, param, ctx) -> ImageSize:
        if isinstance(value, ImageSize):
            return value
        try:
            return ImageSize.parse(value)
        except EpipolarError as exc:
            self.fail(str(exc), param, ctx)


class RangeType(click.ParamType):
    """A working range ``NEAR..FAR`` with units, e.g. ``1m..10m`` or ``50cm..4m``; metres.

    ``FAR`` may be ``inf`` (everything beyond ``NEAR``).
    """

    name = "NEAR..FAR"

    def convert(self, value, param, ctx) -> tuple[float, float]:
        if isinstance(value, tuple):
            return value
        try:
            return parse_range(value, name="range")
        except EpipolarError as exc:
            self.fail(str(exc), param, ctx)


class ParsedType(click.ParamType):
    """A click type around one of the library's parsers: its EpipolarError becomes a usage error."""

    def __init__(self, name: str, parse) -> None:
        self.name = name
        self._parse = parse

    def convert(self, value, param, ctx):
        if not isinstance(value, str):
            return value
        try:
            return self._parse(value)
        except EpipolarError as exc:
            self.fail(str(exc), param, ctx)


BOARD = BoardType()
IMAGE_SIZE = ImageSizeType()
LENGTH = LengthType()
RANGE = RangeType()


@contextlib.contextmanager
def progress_bar(description: str, total: int, *, enabled: bool = True) -> Iterator:
    """A rich progress bar on stderr; yields ``advance(n=1)``. Silent when not a terminal."""
    if not enabled or total <= 0 or not err_console.is_terminal:
        yield lambda *a, **k: None
        return
    progress = Progress(
        TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
        console=err_console, transient=True,
    )
    with progress:
        task = progress.add_task(description, total=total)
        yield lambda n=1, **k: progress.advance(task, n)


@contextlib.contextmanager
def status(message: str, *, enabled: bool = True) -> Iterator:
    """A spinner on stderr with a changing message; yields ``update(text)``. Silent when not a terminal."""
    if not enabled or not err_console.is_terminal:
        yield lambda text: None
        return
    with err_console.status(message) as st:
        yield lambda text: st.update(text)


def read_color(path: str, what: str):
    """An image file as stored, colour; InputError naming it when it cannot be read."""
    from epipolar.sources.images import read_image

    r = read_image(path, color=True)
    if r.image is None:
        raise InputError(f"{what} image {path!r}: {r.error}")
    return r.image


def read_pair(left: str, right: str | None, split: str | None):
    """``(left_image, right_image)`` from two files, or one side-by-side file with ``split='sbs'``."""

    if split == "sbs":
        if right is not None:
            raise click.UsageError("with --split sbs give one side-by-side image as LEFT and no RIGHT")
        both = read_color(left, "side-by-side")
        w = both.shape[1]
        if w % 2:
            raise InputError(f"side-by-side image {left!r} is {w} pixels wide; it must be even to split down the middle")
        return both[:, : w // 2], both[:, w // 2:]
    if right is None:
        raise click.UsageError("give LEFT and RIGHT images (or one side-by-side image with --split sbs)")
    return read_color(left, "left"), read_color(right, "right")


# --- outputs: never an input, never a device; '-' is standard output for one text file ---------
STDOUT = "-"


def is_stdout(path) -> bool:
    """Whether an output option was given as ``-`` (standard output)."""
    return path is not None and str(path) == STDOUT


def open_stream(stack: contextlib.ExitStack, path, *, newline: str | None = None, make_folder: bool = False):
    """A line-streamed text output (a CSV or JSON-lines file a reader may follow while it grows):
    standard output for ``-``, else the file opened on ``stack``; one clear line when it cannot be.

    Raises
    ------
    InputError
        If the file (or, with ``make_folder``, its folder) cannot be created.
    """
    if is_stdout(path):
        return sys.stdout
    try:
        if make_folder:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
        return stack.enter_context(open(path, "w", encoding="utf-8", newline=newline))
    except OSError as exc:
        raise InputError(f"cannot write {str(path)!r}: {exc.strerror or exc}") from None


def input_files(specs: Iterable) -> list[str]:
    """The files that input arguments name: files, the images of folders, glob matches.

    Device indices (``0``), ``-`` and names that match nothing are skipped: the command says
    what is wrong with them when it opens them.
    """
    from epipolar.sources.images import IMAGE_SUFFIXES

    out: list[str] = []
    for spec in specs:
        if spec is None:
            continue
        text = str(spec)
        if text == STDOUT or text.isdigit():
            continue
        p = Path(text)
        if p.is_dir():
            with contextlib.suppress(OSError):
                out += [str(f) for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES and f.is_file()]
        elif p.exists():
            out.append(text)
        elif glob.has_magic(text):
            out += glob.glob(text)
    return out


def guard_outputs(*, outputs: Iterable = (), text_outputs: Iterable = (), inputs: Iterable = (),
                  folders: Iterable = (), streams: Iterable = ()) -> None:
    """Refuse, before any work, an output that is an input, given twice, or not a regular file.

    Parameters
    ----------
    outputs : paths
        Files the command writes; ``-`` is refused (they cannot go to standard output).
    text_outputs : paths
        Files that may be ``-``, standard output (one text file).
    inputs : paths, folders, globs or device indices
        What the command reads (see :func:`input_files`); a board file given with
        ``--board`` is added by itself.
    folders : paths
        Folders the command writes into.
    streams : paths
        Files written line by line (``-`` allowed; a FIFO too).

    Raises
    ------
    click.UsageError
        An output that cannot be ``-``.
    InputError
        From :func:`epipolar.core.files.check_outputs`.
    """
    outputs, text_outputs, folders, streams = list(outputs), list(text_outputs), list(folders), list(streams)
    for p in outputs + folders:
        if is_stdout(p):
            what = "a folder of files" if p in folders else "this file"
            raise click.UsageError(f"'-' (standard output) cannot hold {what}; give a path")
    ctx = click.get_current_context(silent=True)
    extra = ctx.meta.get(_INPUTS_KEY, []) if ctx is not None else []
    check_outputs(outputs + text_outputs, inputs=input_files([*inputs, *extra]), folders=folders, streams=streams)


@contextlib.contextmanager
def text_output(path, suffix: str) -> Iterator[Path]:
    """The path a text output is written to; for ``-``, a temporary file then copied to standard output."""
    if not is_stdout(path):
        yield Path(path)
        return
    with tempfile.TemporaryDirectory(prefix="epipolar-") as folder:
        tmp = Path(folder) / f"output{suffix}"
        yield tmp
        if tmp.is_file():
            sys.stdout.write(tmp.read_text(encoding="utf-8"))
            sys.stdout.flush()


@contextlib.contextmanager
def messages_to_stderr(enabled: bool = True) -> Iterator[None]:
    """While standard output carries a file (``-o -``), the console's tables and lines go to stderr."""
    if not enabled:
        yield
        return
    console.file = sys.stderr
    try:
        yield
    finally:
        console.file = None  # type: ignore[assignment]  # None: back to whatever sys.stdout is


# --- verbosity: -v/-vv before or after the subcommand; third-party loggers stay quiet -------------
_VERBOSE_KEY = "epipolar.verbose"

#: Loggers of the libraries we use that are chatty at DEBUG; they stay at WARNING whatever -v says.
QUIET_LOGGERS = ("matplotlib", "PIL", "fontTools", "asyncio", "aiohttp", "urllib3", "selenium")


class _StderrHandler(logging.StreamHandler):
    """Log lines to whatever ``sys.stderr`` is now (tests replace it)."""

    def __init__(self) -> None:
        super().__init__(sys.stderr)

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:
        pass


def set_verbosity(count: int) -> None:
    """``-v``: epipolar's info lines; ``-vv``: its debug lines. Others' loggers stay at WARNING."""
    root = logging.getLogger()
    if not root.handlers:  # as logging.basicConfig would, once
        handler = _StderrHandler()
        handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
        root.addHandler(handler)
    for name in QUIET_LOGGERS:
        logging.getLogger(name).setLevel(logging.WARNING)
    logging.getLogger("epipolar").setLevel(logging.WARNING - 10 * min(int(count), 2))
    quiet_opencv(verbose=count >= 2)


def quiet_opencv(*, verbose: bool = False) -> None:
    """OpenCV's own ``[ WARN ]`` lines (a camera index that is not there, ...) only with -vv: the
    command says what went wrong in one line of its own."""
    os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")
    cv2 = sys.modules.get("cv2")
    if cv2 is not None:
        with contextlib.suppress(AttributeError):
            levels = cv2.utils.logging
            levels.setLogLevel(levels.LOG_LEVEL_WARNING if verbose else levels.LOG_LEVEL_ERROR)


def _verbose_callback(ctx, param, value) -> None:
    if not value:
        return
    root = ctx.find_root()
    total = root.meta.get(_VERBOSE_KEY, 0) + int(value)
    root.meta[_VERBOSE_KEY] = total
    set_verbosity(total)


def verbose_option() -> click.Option:
    """The ``-v/--verbose`` option every subcommand takes (counted with the group's)."""
    return click.Option(["-v", "--verbose"], count=True, expose_value=False, callback=_verbose_callback,
                        help="More log output (-v info, -vv debug); also before the command.")


def group_verbosity(ctx, count: int) -> None:
    """The group's ``-v`` count, which a subcommand's adds to."""
    ctx.find_root().meta[_VERBOSE_KEY] = int(count)
    set_verbosity(count)


EXCLUDE = click.option(
    "--exclude", "exclude", multiple=True, metavar="VIEW",
    help="Leave this view out: its number as the summary and the report list them (from 0) or its file name "
         "(a glob like 'left0*.jpg' works); repeat for more. Excluded views are listed, not used.")


def excluded_views(names: list[str], specs: Iterable[str], *, what: str = "image",
                   also: list[str] | None = None) -> dict[int, str]:
    """The indices into ``names`` that ``--exclude`` specs name, each with the spec that named it.

    A spec is a number (an index, from 0), a file name or path, or a glob over file names;
    ``also``: a second name for each index (a pair's right image), matched the same way.

    Raises
    ------
    InputError
        A spec that names none of them (the message shows how they are named).
    """
    import fnmatch

    out: dict[int, str] = {}
    lists = [list(names)] + ([list(also)] if also is not None else [])
    for spec in specs:
        s = str(spec).strip()
        if s.isdigit():
            k = int(s)
            if not 0 <= k < len(names):
                raise InputError(f"--exclude {s}: there are {len(names)} {what}s, numbered 0 to {len(names) - 1}")
            out.setdefault(k, s)
            continue
        hit = sorted({k for group in lists for k, n in enumerate(group)
                      if s in (str(n), os.path.basename(str(n))) or os.path.abspath(s) == os.path.abspath(str(n))
                      or fnmatch.fnmatchcase(os.path.basename(str(n)), s)})
        if not hit:
            bases = [os.path.basename(str(n)) for n in names]
            example = ", ".join(bases[:3]) + (" …" if len(bases) > 3 else "")
            raise InputError(f"--exclude {s}: no {what} of that name among the {len(names)} given ({example})")
        for k in hit:
            out.setdefault(k, s)
    return out


QUIET = click.option("-q", "--quiet", is_flag=True, help="No progress bars or lines; warnings, errors and the "
                     "final result only.")


# --- options that take files: what a shell makes of an unquoted pattern -------------------------
class SourceCommand(click.Command):
    """A command whose file options may be followed by the files a shell expanded from a pattern.

    ``--left left*.jpg`` unquoted reaches us as ``--left left01.jpg left02.jpg ...``. For an
    option listed in ``fold`` (repeatable) every such file becomes one more value; after an
    option listed in ``quote`` (one source) the command says to quote the pattern, instead
    of click's "Got unexpected extra arguments".
    """

    def __init__(self, *args, fold: tuple[str, ...] = (), quote: tuple[str, ...] = (), **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.fold_options, self.quote_options = tuple(fold), tuple(quote)

    def parse_args(self, ctx, args: list[str]) -> list[str]:
        return super().parse_args(ctx, self._regroup(list(args)))

    def _regroup(self, args: list[str]) -> list[str]:
        out: list[str] = []
        i = 0
        while i < len(args):
            token = args[i]
            out.append(token)
            i += 1
            if token == "--":
                out += args[i:]
                break
            if token not in self.fold_options + self.quote_options or i >= len(args):
                continue
            out.append(args[i])  # the option's own value
            i += 1
            extra = []
            while i < len(args) and not args[i].startswith("-"):
                extra.append(args[i])
                i += 1
            if not extra:
                continue
            if token in self.fold_options:
                for value in extra:
                    out += [token, value]
            else:
                shown = " ".join([out[-1], *extra[:2]]) + (" ..." if len(extra) > 2 else "")
                raise click.UsageError(
                    f"{token} takes one source but got {len(extra) + 1} ({shown}): the shell expanded a "
                    f"pattern; quote it, as in {token} 'left*.jpg', or give the folder", ctx=None)
        return out
