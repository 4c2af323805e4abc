"""The one vocabulary of every command (docs/cli.md), kept in one place.

- Inputs are positional: images, folders, globs, videos or device indices; a stereo pair is
  ``LEFT RIGHT``, one side-by-side source is ``--sbs SRC``.
- ``-o/--output`` is what a command writes; ``-q/--quiet``, ``-v/--verbose`` and ``--json`` mean
  the same everywhere; ``--camera`` is a camera file; ``--every N`` is a stride and ``--interval``
  a period.

:class:`Command` keeps the spellings of earlier releases working, hidden from ``--help``, with a
one-line note on standard error, and turns the files a shell expanded from an unquoted pattern
into values or a hint to quote it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any, TypeVar

import click

__all__ = [
    "Command", "JSON", "QUIET", "deprecated", "output_option", "pair_sources", "stereo_inputs", "stereo_sources",
]

F = TypeVar("F", bound=Callable[..., Any])

#: The release in which the old spellings stop working.
REMOVED_IN = "epipolar 0.3"

QUIET = click.option("-q", "--quiet", is_flag=True,
                     help="No progress bars or lines; warnings, errors and the final result only.")
JSON = click.option("--json", "as_json", is_flag=True, help="Print the result as JSON on standard output.")


def output_option(help: str, *, required: bool = False, dir_okay: bool = False, file_okay: bool = True,
                  allow_dash: bool = False, dest: str = "output", default: Any = None,
                  metavar: str | None = None) -> Callable[[F], F]:
    """``-o/--output``: what the command writes (a file, or a folder with ``dir_okay``)."""
    extra = {} if default is None else {"default": default, "show_default": True}  # click: default=None is a value
    return click.option("-o", "--output", dest, type=click.Path(dir_okay=dir_okay, file_okay=file_okay,
                                                               allow_dash=allow_dash),
                        required=required, help=help, metavar=metavar or ("OUT" if dir_okay and not file_okay else "FILE"),
                        **extra)


def deprecated(old: str, new: str) -> None:
    """The one-line note an old spelling gets on standard error."""
    click.echo(f"note: {old} is deprecated, use {new} (the old spelling goes in {REMOVED_IN})", err=True)


class Command(click.Command):
    """A command of the one vocabulary.

    Parameters
    ----------
    renamed : mapping of str to str
        Old option -> its new spelling (``{"--out": "--output"}``); the value follows as before.
    flags : mapping of str to (str, str)
        Old option with a value -> ``(the one value it took, the new flag)``:
        ``{"--split": ("sbs", "--sbs")}``.
    to_inputs : sequence of str
        Old options whose values are now the positional inputs, in that order
        (``("--left", "--right")``): ``--left 0 --right 1`` reads as ``0 1``.
    fold : sequence of str
        Options (repeatable, hidden) that take the several files a shell expanded: each becomes
        one more value.
    quote : sequence of str
        Options that take one source: several values after one of them (an unquoted pattern)
        get a hint to quote it, instead of click's "unexpected extra arguments".
    """

    def __init__(self, *args: Any, renamed: Mapping[str, str] | None = None,
                 flags: Mapping[str, tuple[str, str]] | None = None, to_inputs: Sequence[str] = (),
                 fold: Sequence[str] = (), quote: Sequence[str] = (), **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.renamed = dict(renamed or {})
        self.flags = dict(flags or {})
        self.to_inputs = tuple(to_inputs)
        self.fold_options = tuple(fold)
        self.quote_options = tuple(quote) + self.to_inputs

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        return super().parse_args(ctx, self.rewrite(list(args)))

    def rewrite(self, args: list[str]) -> list[str]:
        """The arguments in the words of today: old spellings replaced (each noted once on standard error)."""
        out: list[str] = []
        inputs: dict[str, str] = {}
        noted: set[str] = set()
        i = 0
        while i < len(args):
            token = args[i]
            i += 1
            if token == "--":
                out += args[i - 1:]
                break
            name, eq, inline = token.partition("=")
            if name in self.renamed:
                if name not in noted:
                    deprecated(name, self.renamed[name])
                    noted.add(name)
                out.append(self.renamed[name] + (eq + inline if eq else ""))
                continue
            if name in self.flags:
                value, flag = self.flags[name]
                given = inline if eq else (args[i] if i < len(args) else None)
                i += 0 if eq else 1
                if given != value:
                    raise click.UsageError(f"{name} takes only {value!r} (now the flag {flag}), got {given!r}")
                deprecated(f"{name} {value}", flag)
                out.append(flag)
                continue
            if name == "--sbs" and eq:  # was an option with a value; now a flag, and the value an input
                out += [name, inline]
                continue
            if name in self.to_inputs:
                if not eq and i >= len(args):
                    raise click.UsageError(f"{name} needs a value")
                value = inline if eq else args[i]
                i += 0 if eq else 1
                i = self._refuse_expanded(name, value, args, i)
                if name in inputs:
                    raise click.UsageError(f"{name} given twice")
                inputs[name] = value
                continue
            out.append(token)
            if token not in self.fold_options + self.quote_options or i >= len(args):
                continue
            out.append(args[i])  # the option's own value
            i += 1
            if token in self.fold_options:
                while i < len(args) and not args[i].startswith("-"):
                    out += [token, args[i]]
                    i += 1
            else:
                i = self._refuse_expanded(token, args[i - 1], args, i)
        if inputs:
            names = [n for n in self.to_inputs if n in inputs]
            deprecated("/".join(names) + " SRC", " ".join(n.lstrip("-").upper() for n in names) + " (positional)")
            out += [inputs[n] for n in self.to_inputs if n in inputs]
        return out

    @staticmethod
    def _refuse_expanded(option: str, value: str, args: list[str], i: int) -> int:
        extra = []
        while i < len(args) and not args[i].startswith("-"):
            extra.append(args[i])
            i += 1
        if extra:
            shown = " ".join([value, *extra[:2]]) + (" ..." if len(extra) > 2 else "")
            raise click.UsageError(
                f"{option} takes one source but got {len(extra) + 1} ({shown}): the shell expanded a pattern; "
                f"quote it, as in {option} 'left*.jpg', or give the folder", ctx=None)
        return i


def stereo_inputs(*, sbs_help: str = "The one input holds both views side by side (left view in the left half).",
                  metavar: str = "LEFT RIGHT") -> Callable[[F], F]:
    """The positional inputs of a stereo command (``LEFT RIGHT``, or one source with ``--sbs``)."""
    def decorate(f: F) -> F:
        f = click.option("--sbs", is_flag=True, help=sbs_help)(f)
        return click.argument("inputs", nargs=-1, metavar=metavar)(f)

    return decorate


def stereo_sources(inputs: Sequence[str], sbs: bool, *, what: str = "LEFT RIGHT") -> tuple[str, str | None]:
    """``(left, right)`` of the positional inputs, or ``(source, None)`` with ``--sbs``.

    Raises
    ------
    click.UsageError
        Too few or too many inputs, saying what to give (and to quote a pattern the shell
        expanded).
    """
    inputs = list(inputs)
    if sbs:
        if len(inputs) == 1:
            return inputs[0], None
        if not inputs:
            raise click.UsageError("give the side-by-side source (with --sbs, one input holds both views)")
        raise click.UsageError(_too_many(inputs, "with --sbs give one side-by-side source and no RIGHT"))
    if len(inputs) == 2:
        return inputs[0], inputs[1]
    if len(inputs) < 2:
        raise click.UsageError(f"give {what} (two sources), or one side-by-side source with --sbs")
    raise click.UsageError(_too_many(inputs, f"give {what}: two sources"))


def pair_sources(inputs: Sequence[str], sbs: bool) -> tuple[str | None, str | None, str | None]:
    """``(left, right, side_by_side)`` as :func:`epipolar.sources.stereo.open_pairs` takes them.

    Raises
    ------
    click.UsageError
        As :func:`stereo_sources`.
    """
    left, right = stereo_sources(inputs, sbs)
    return (None, None, left) if sbs else (left, right, None)


def _too_many(inputs: Sequence[str], what: str) -> str:
    shown = " ".join(inputs[:3]) + (" ..." if len(inputs) > 3 else "")
    return (f"{what}, got {len(inputs)} ({shown}); if the shell expanded a pattern, quote it, as in "
            "'left/*.png' 'right/*.png', or give the folders")
