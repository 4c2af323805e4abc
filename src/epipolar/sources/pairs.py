"""Stereo pairs of image files: two lists matched by the numbers in the names, or side-by-side images.

Every stereo command reads its input through this module, so the pairing rules are the
same everywhere:

* **Two lists of files** (:func:`pair_files`): files are matched by the number in their
  names (the last run of digits, so ``left01.jpg`` pairs with ``right01.jpg`` and
  ``left_001772846782141.png`` with ``right_001772846782141.png``); names without such
  numbers are paired in order. A number present on one side only is an error that names
  it, never a silent shift of every later pair.
* **Side-by-side files** (:func:`pair_side_by_side`): one file holds both views, the left
  view in the left half, as many USB stereo cameras deliver them.
* Two videos are read in step by :mod:`epipolar.sources.videos`.

Images are read as stored (no EXIF rotation), grey unless asked for colour, through
:func:`epipolar.sources.images.read_image`.
"""

from __future__ import annotations

import enum
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from epipolar.core.camera import ImageSize
from epipolar.core.errors import InputError
from epipolar.sources.images import ImageLike, ImageRead, as_image, collect_images, read_image

__all__ = [
    "file_number", "Inputs", "pair_files", "pair_side_by_side", "PairLayout", "read_pair", "split_side_by_side",
    "StereoPair",
]


_LAST_DIGITS = re.compile(r"(\d+)(?!.*\d)")

_LIST_AT_MOST = 10  # numbers named in an error message before "and N more"

Inputs = str | os.PathLike | Sequence[str | os.PathLike]


class PairLayout(enum.StrEnum):
    """How the two views of a pair are stored."""

    FILES = "files"  # one file per view
    SIDE_BY_SIDE = "sbs"  # one file, left view in the left half


@dataclass(frozen=True)
class StereoPair:
    """One stereo pair on disk, and how to load it.

    Attributes
    ----------
    left_path, right_path : Path
        The files holding the left and the right view; the same file for a side-by-side
        pair.
    layout : PairLayout
    number : int or None
        The number the pair was matched by (the last run of digits in the file names),
        None when paired by order or side by side.
    """

    left_path: Path
    right_path: Path
    layout: PairLayout = PairLayout.FILES
    number: int | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "left_path", Path(self.left_path))
        object.__setattr__(self, "right_path", Path(self.right_path))
        object.__setattr__(self, "layout", PairLayout(self.layout))

    @classmethod
    def side_by_side(cls, path: str | os.PathLike) -> StereoPair:
        """A pair stored as one side-by-side image."""
        return cls(Path(path), Path(path), PairLayout.SIDE_BY_SIDE)

    @property
    def left_name(self) -> str:
        """How reports name the left view: its file, or ``FILE#left`` for side by side."""
        return f"{self.left_path}#left" if self.layout is PairLayout.SIDE_BY_SIDE else str(self.left_path)

    @property
    def right_name(self) -> str:
        return f"{self.right_path}#right" if self.layout is PairLayout.SIDE_BY_SIDE else str(self.right_path)

    def load(self, *, color: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Read both views, grey unless ``color``.

        Returns
        -------
        left, right : (H, W) or (H, W, 3) uint8 ndarray

        Raises
        ------
        InputError
            If a file cannot be read, a side-by-side image has an odd width, or the two
            views differ in size.
        """
        if self.layout is PairLayout.SIDE_BY_SIDE:
            return split_side_by_side(_read(self.left_path, color), name=str(self.left_path))
        left, right = _read(self.left_path, color), _read(self.right_path, color)
        if left.shape[:2] != right.shape[:2]:
            raise InputError(
                f"pair {self.left_path.name} / {self.right_path.name}: the views differ in size, "
                f"left {ImageSize.of(left)}, right {ImageSize.of(right)}"
            )
        return left, right


def _read(path: Path, color: bool) -> np.ndarray:
    r = read_image(path, color=color)
    if r.image is None:
        raise InputError(f"{path}: {r.error}")
    return r.image


def split_side_by_side(image: np.ndarray, *, name: str = "image") -> tuple[np.ndarray, np.ndarray]:
    """Split a side-by-side stereo image into its left and right halves.

    Parameters
    ----------
    image : (H, W) or (H, W, C) ndarray
        Both views next to each other, the left camera's on the left; ``W`` must be even.
    name : str
        What the image is, for the error message.

    Returns
    -------
    left, right : (H, W/2) or (H, W/2, C) ndarray
        Contiguous copies of the two halves.

    Raises
    ------
    InputError
        If the image is not 2-D (or 2-D with channels), or its width is odd.

    Examples
    --------
    >>> left, right = split_side_by_side(np.zeros((480, 1280), np.uint8))
    >>> left.shape, right.shape
    ((480, 640), (480, 640))
    """
    image = np.asarray(image)
    if image.ndim not in (2, 3) or image.shape[0] == 0 or image.shape[1] == 0:
        raise InputError(f"{name}: expected an (H, W) or (H, W, C) image, got shape {image.shape}")
    width = image.shape[1]
    if width % 2:
        raise InputError(
            f"{name}: a side-by-side image needs an even width (two equal halves), got {width} px"
        )
    half = width // 2
    return np.ascontiguousarray(image[:, :half]), np.ascontiguousarray(image[:, half:])


def read_pair(left: ImageLike, right: ImageLike | None = None, *, sbs: bool = False,
              color: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """One stereo pair: two images (arrays, paths or ImageReads), or one side-by-side image with ``sbs``.

    Raises
    ------
    InputError
        A file that cannot be read (named, with why), a side-by-side image of odd width, a
        right image given with ``sbs`` or missing without it.
    """
    if sbs:
        if right is not None:
            raise InputError("with a side-by-side image (--sbs) give one image, holding both views, and no right one")
        name = str(left.path) if isinstance(left, ImageRead) else str(left) if isinstance(left, (str, os.PathLike)) \
            else "side-by-side image"
        return split_side_by_side(as_image(left, "side-by-side image", color=color), name=name)
    if right is None:
        raise InputError("give the left and the right image (or one side-by-side image with --sbs)")
    return as_image(left, "left image", color=color), as_image(right, "right image", color=color)


def file_number(path: str | os.PathLike) -> str | None:
    """The last run of digits in a file's name without its suffix, as written; None if none.

    Examples
    --------
    >>> file_number("calib/left_001772846782141.png"), file_number("right07.jpg"), file_number("a.png")
    ('001772846782141', '07', None)
    """
    m = _LAST_DIGITS.search(Path(path).stem)
    return m.group(1) if m else None


def _as_list(inputs: Inputs) -> list:
    return [inputs] if isinstance(inputs, (str, os.PathLike)) else list(inputs)


def _collect(inputs: Inputs, side: str) -> list[Path]:
    items = _as_list(inputs)
    if not items:
        raise InputError(f"{side} images: none given")
    try:
        paths = collect_images(items)
    except InputError as exc:
        raise InputError(f"{side} images: {exc}") from None
    seen: dict[Path, Path] = {}
    for p in paths:
        key = p.resolve()
        if key in seen:
            raise InputError(f"{side} images: {p} is given twice")
        seen[key] = p
    return paths


def _listing(numbers: Sequence[str | None]) -> str:
    shown = ", ".join(str(n) for n in numbers[:_LIST_AT_MOST])
    more = len(numbers) - _LIST_AT_MOST
    word = "number" if len(numbers) == 1 else "numbers"
    return f"{word} {shown}" + (f" and {more} more" if more > 0 else "")


def _by_number(paths: list[Path]) -> tuple[dict[int, Path], list[str]] | None:
    """{number: path} for files that all carry a number, and the duplicated numbers; None
    when some file has no number."""
    table: dict[int, Path] = {}
    duplicates: list[str] = []
    for p in paths:
        digits = file_number(p)
        if digits is None:
            return None
        n = int(digits)
        if n in table and digits not in duplicates:
            duplicates.append(digits)
        table.setdefault(n, p)
    return table, duplicates


def _missing(left: dict[int, Path], right: dict[int, Path]) -> str:
    """'no right image for numbers 07; no left image for number 15' (the numbers as written)."""
    parts = []
    for have, lack, other in ((left, right, "right"), (right, left, "left")):
        absent = sorted(set(have) - set(lack))
        if absent:
            parts.append(f"no {other} image for {_listing([file_number(have[n]) for n in absent])}")
    return "; ".join(parts)


def pair_files(left_inputs: Inputs, right_inputs: Inputs) -> list[StereoPair]:
    """Match left and right image files into stereo pairs.

    Each side is a file, folder or glob pattern, or a list of them
    (:func:`epipolar.sources.images.collect_images`: folders and globs in natural order).

    Files are matched by the number in their names (:func:`file_number`, compared as
    integers, so ``left1`` pairs with ``right01``) when every file on both sides carries one,
    no number repeats on a side, and both sides hold the same numbers; the pairs then come
    in number order. Otherwise, when both sides hold as many files, they are paired in the
    order collected.

    Parameters
    ----------
    left_inputs, right_inputs : path, glob, or sequence of them

    Returns
    -------
    list of StereoPair

    Raises
    ------
    InputError
        If a side names nothing or no images; a file is given twice, or on both sides; the
        counts differ (the message gives both counts and, for numbered files, the numbers
        missing on each side); both sides are numbered but some numbers are on one side
        only; or, with unequal counts, a side repeats a number.

    Examples
    --------
    ``pair_files("calib/left*.jpg", "calib/right*.jpg")`` pairs ``left01.jpg`` with
    ``right01.jpg``, ..., and says ``no right image for number 10`` if ``right10.jpg``
    alone is missing.
    """
    left = _collect(left_inputs, "left")
    right = _collect(right_inputs, "right")
    both = {p.resolve() for p in left} & {p.resolve() for p in right}
    if both:
        first = next(p for p in left if p.resolve() in both)
        raise InputError(
            f"{first} is given as both a left and a right image ({len(both)} such files); "
            "give each side its own files, e.g. 'calib/left*.png' and 'calib/right*.png'"
        )
    counts = f"left has {len(left)} image{'s' * (len(left) != 1)}, right {len(right)}"
    numbered_l, numbered_r = _by_number(left), _by_number(right)
    if numbered_l is not None and numbered_r is not None:
        (table_l, dup_l), (table_r, dup_r) = numbered_l, numbered_r
        if not dup_l and not dup_r:
            if set(table_l) == set(table_r):
                return [StereoPair(table_l[n], table_r[n], PairLayout.FILES, n) for n in sorted(table_l)]
            common = set(table_l) & set(table_r)
            if common or len(left) != len(right):
                # Some numbers agree, so the names are meant to match: name the strays.
                head = counts if len(left) != len(right) else "left and right image numbers differ"
                raise InputError(f"{head}: {_missing(table_l, table_r)}")
            # No number in common (say, two free-running cameras stamping their own
            # times) and equal counts: pair in order, below.
        elif len(left) != len(right):
            dups = "; ".join(f"{side} repeats {_listing(d)}" for side, d in (("left", dup_l), ("right", dup_r)) if d)
            raise InputError(f"{counts}, and the file numbers cannot match them: {dups}")
    if len(left) != len(right):
        which = "the file names carry no number" if numbered_l is None and numbered_r is None else (
            f"not every {'left' if numbered_l is None else 'right'} file name carries a number")
        raise InputError(
            f"{counts}; {which} to match them by, so the pairs cannot be told apart: "
            "give as many files on each side, in the same order"
        )
    return [StereoPair(a, b) for a, b in zip(left, right, strict=True)]


def pair_side_by_side(inputs: Inputs) -> list[StereoPair]:
    """Stereo pairs stored as side-by-side images (left view in the left half).

    Parameters
    ----------
    inputs : path, glob, or sequence of them
        Files, folders or glob patterns (:func:`epipolar.sources.images.collect_images`).

    Returns
    -------
    list of StereoPair
        With ``layout`` ``sbs``; the width is checked when a pair is loaded.

    Raises
    ------
    InputError
        If the inputs name nothing, or a file is given twice.
    """
    return [StereoPair.side_by_side(p) for p in _collect(inputs, "side-by-side")]
