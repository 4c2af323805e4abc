"""Pieces shared by the CLI commands: parameter types, the console, progress bars."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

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
from epipolar.core.errors import EpipolarError
from epipolar.core.units import parse_length, parse_range
from epipolar.targets.board import Board, parse_board

console = Console()
err_console = Console(stderr=True)


class BoardType(click.ParamType):
    """``--board SPEC``: a board spec string or a YAML/JSON board file."""

    name = "SPEC"

    def convert(self, value, param, ctx) -> Board:
        if isinstance(value, Board):
            return value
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
def status(message: str) -> Iterator:
    """A spinner on stderr with a changing message; yields ``update(text)``. Silent when not a terminal."""
    if not err_console.is_terminal:
        yield lambda text: None
        return
    with err_console.status(message) as st:
        yield lambda text: st.update(text)


def check_outputs(outputs, inputs) -> None:
    """Refuse, before any work, an output that is a link, not a regular file, or one of the inputs.

    Raises
    ------
    InputError
        Naming the output and why.
    """
    from pathlib import Path

    from epipolar.core.errors import InputError

    given = {Path(p).resolve() for p in inputs}
    for out in map(Path, outputs):
        if out.is_symlink():
            raise InputError(f"output {str(out)!r} is a symbolic link; give a plain file name (nothing is written "
                             "through links)")
        if out.exists() and not out.is_file():
            raise InputError(f"output {str(out)!r} exists and is not a regular file")
        if out.resolve() in given:
            raise InputError(f"output {str(out)!r} is one of the input files; give another name")


def read_color(path: str, what: str):
    """An image file as stored, colour; InputError naming it when it cannot be read."""
    from epipolar.core.errors import InputError
    from epipolar.sources.images import read_image

    r = read_image(path, color=True)
    if r.image is None:
        raise InputError(f"{what} image {path!r}: {r.error}")
    return r.image


def read_pair(left: str, right: str | None, split: str | None):
    """``(left_image, right_image)`` from two files, or one side-by-side file with ``split='sbs'``."""
    from epipolar.core.errors import InputError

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
