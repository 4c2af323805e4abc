"""Pieces shared by the CLI commands: parameter types, the console, progress bars, output checks,
standard output as a file, verbosity, and options that take the files a shell expanded.
"""

from __future__ import annotations

import contextlib
import glob
import sys
import tempfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

import click
import rich.table
from rich.console import Console, ConsoleDimensions
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeRemainingColumn,
)

from epipolar.core.camera import ImageSize
from epipolar.core.errors import EpipolarError, InputError
from epipolar.core.files import PathLike, check_outputs, output_lock
from epipolar.core.units import parse_length, parse_range
from epipolar.targets.board import Board, parse_board

if TYPE_CHECKING:
    pass

#: Columns of the console when it writes to a file or a pipe: wide enough that no table is cut.
FILE_WIDTH = 1000


class _Console(Console):
    """A rich console whose tables are never cut: in a terminal their cells wrap to its width (rich's
    own behaviour, with :class:`Table`'s folding columns); written to a file or a pipe, where rich
    would assume 80 columns, they keep their full width."""

    @property
    def size(self) -> ConsoleDimensions:
        size = super().size
        return size if self.is_terminal else ConsoleDimensions(FILE_WIDTH, size.height)  # COLUMNS too is a terminal's

    @size.setter
    def size(self, new_size: tuple[int, int]) -> None:
        Console.size.fset(self, new_size)  # type: ignore[attr-defined]


class Table(rich.table.Table):
    """A rich table whose columns fold a long value onto more lines instead of cutting it with '…'."""

    def add_column(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("overflow", "fold")
        super().add_column(*args, **kwargs)


console = _Console()
err_console = _Console(stderr=True)


#: ``ctx.meta`` key of the input files a parameter type read (a board file), for :func:`guard_outputs`.
_INPUTS_KEY = "epipolar.inputs"


class BoardType(click.ParamType):
    """``--board SPEC``: a board spec string or a YAML/JSON board file (remembered as an input)."""

    name = "SPEC"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Board:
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

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> float:
        if isinstance(value, float):
            return value
        try:
            return parse_length(value, name=f"--{param.name.replace('_', '-')}" if param else "length")
        except EpipolarError as exc:
            self.fail(str(exc), param, ctx)


class ParsedType(click.ParamType):
    """A click type around one of the library's parsers: its EpipolarError becomes a usage error."""

    def __init__(self, name: str, parse: Callable[[str], Any]) -> None:
        self.name = name
        self._parse = parse

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        if not isinstance(value, str):
            return value
        try:
            return self._parse(value)
        except EpipolarError as exc:
            self.fail(str(exc), param, ctx)


BOARD = BoardType()
#: ``WxH``, e.g. ``1280x720``.
IMAGE_SIZE = ParsedType("WxH", ImageSize.parse)
LENGTH = LengthType()
#: A working range ``NEAR..FAR`` with units, e.g. ``1m..10m`` or ``50cm..4m``; metres. ``FAR`` may be ``inf``
#: (everything beyond ``NEAR``).
RANGE = ParsedType("NEAR..FAR", parse_range)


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


# --- outputs: never an input, never a device; '-' is standard output for one text file ---------
STDOUT = "-"


def is_stdout(path: PathLike | None) -> bool:
    """Whether an output option was given as ``-`` (standard output)."""
    return path is not None and str(path) == STDOUT


def open_stream(stack: contextlib.ExitStack, path: PathLike, *, newline: str | None = None,
                make_folder: bool = False) -> TextIO:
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
def text_output(path: PathLike, suffix: str) -> Iterator[Path]:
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


def lock_output(path: PathLike | None) -> contextlib.AbstractContextManager[Any]:
    """The advisory lock of an output file (:func:`epipolar.core.files.output_lock`); none for ``-``."""
    return contextlib.nullcontext() if path is None or is_stdout(path) else output_lock(path)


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
