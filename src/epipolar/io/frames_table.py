"""The files of a batch over a recording: ``frames.csv`` (one row per pair), its row blocks, ``batch.json``.

``frames.csv`` is plain CSV (RFC 4180, UTF-8, one header line, comma separated, ``""``
for a value that is missing or not a number), so that a spreadsheet, ``pandas.read_csv``
or ``awk -F,`` reads it. Every column says its unit: ``_m`` metres, ``_px`` pixels,
``_s`` seconds, ``_fraction`` 0..1; counts and words have none. Floats are written with
every digit Python needs to read back the same number (``repr``). The columns, per job
(``docs/batch.md`` explains each):

======================  ================================================================
all jobs                ``frame time_s status`` ... ``reason left right compute_s key``
``depth``               ``measured_fraction filled_fraction depth_median_m nearest_m
                        nearest_sigma_m nearest_sector`` and per sector *i*
                        ``sector{i}_m sector{i}_sigma_m sector{i}_measured_fraction``
``track``               ``track_segment track_state x_m y_m z_m sigma_m epipolar_px
                        track_detail``
health (all jobs)       ``health_state vertical_px vertical_worst_px vertical_signed_px
                        matches matched_features rig_state``
======================  ================================================================

While a batch runs, rows are kept in blocks of :data:`BLOCK_FRAMES` frames under
``.batch/rows/`` in the output folder (:class:`RowBlocks`), each block written atomically
when it is complete (and at checkpoints), so an interrupted batch loses at most the rows of
the blocks it was working on. ``frames.csv`` is assembled from them in frame order at the
end (:func:`write_frames_table`, streamed: no recording is too long for it). ``batch.json``
says what made the folder (job, rig, options, counts): :func:`write_manifest`,
:func:`read_manifest`.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from epipolar.core.documents import parse_json
from epipolar.core.errors import FileFormatError, InputError
from epipolar.core.files import PathLike, atomic_write_text, atomic_writer

__all__ = [
    "BATCH_FORMAT", "BLOCK_FRAMES", "format_cell", "FRAMES_BASE", "frames_columns", "FRAMES_DEPTH", "FRAMES_HEALTH",
    "FRAMES_TAIL", "FRAMES_TRACK", "MANIFEST_NAME", "read_frames_columns", "read_frames_table", "read_manifest",
    "RowBlocks", "sector_columns", "TABLE_NAME", "write_frames_table", "write_manifest",
]


BATCH_FORMAT = "epipolar.batch/1"

TABLE_NAME = "frames.csv"

MANIFEST_NAME = "batch.json"

#: Frames per row block under ``.batch/rows/``.
BLOCK_FRAMES = 256

FRAMES_BASE = ("frame", "time_s", "status")

FRAMES_DEPTH = ("measured_fraction", "filled_fraction", "depth_median_m", "nearest_m", "nearest_sigma_m",
                 "nearest_sector")

FRAMES_TRACK = ("track_segment", "track_state", "x_m", "y_m", "z_m", "sigma_m", "epipolar_px", "track_detail")

FRAMES_HEALTH = ("health_state", "vertical_px", "vertical_worst_px", "vertical_signed_px", "matches",
                  "matched_features", "rig_state")

FRAMES_TAIL = ("reason", "left", "right", "compute_s", "key")

_INT_COLUMNS = {"frame", "nearest_sector", "matches", "matched_features", "track_segment"}

_FLOAT_SUFFIXES = ("_s", "_m", "_px", "_fraction")

_MAX_CELL = 4000  # characters of a text cell kept (a failure's reason, a path)


def sector_columns(n_sectors: int) -> tuple[str, ...]:
    """``sector0_m sector0_sigma_m sector0_measured_fraction sector1_m ...``."""
    return tuple(c for i in range(int(n_sectors))
                 for c in (f"sector{i}_m", f"sector{i}_sigma_m", f"sector{i}_measured_fraction"))


def frames_columns(job: str, *, n_sectors: int = 9) -> tuple[str, ...]:
    """The columns of ``frames.csv`` for a job: ``depth``, ``check`` or ``track``.

    Raises
    ------
    InputError
        For another job.
    """
    if job == "depth":
        middle = FRAMES_DEPTH + sector_columns(n_sectors)
    elif job == "track":
        middle = FRAMES_TRACK
    elif job == "check":
        middle = ()
    else:
        raise InputError(f"job: expected depth, check or track, got {job!r}")
    return FRAMES_BASE + middle + FRAMES_HEALTH + FRAMES_TAIL


def format_cell(value: object) -> str:
    """One value as ``frames.csv`` writes it: ``""`` for None and NaN, ``repr`` for floats, words as they are."""
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return "1" if value else "0"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return repr(v) if math.isfinite(v) else ""
    text = str(value)
    return text if len(text) <= _MAX_CELL else text[: _MAX_CELL - 1] + "…"


def _kind(column: str) -> str:
    if column in _INT_COLUMNS:
        return "int"
    if column.endswith(_FLOAT_SUFFIXES):
        return "float"
    return "str"


def _parse(column: str, text: str, where: str) -> str | int | float | None:
    kind = _kind(column)
    if kind == "str":
        return text
    if text == "":
        return None if kind == "int" else math.nan
    try:
        return int(text) if kind == "int" else float(text)
    except ValueError:
        raise FileFormatError(f"{where}: column {column!r} holds {text[:40]!r}, not a number") from None


def _reader(f: TextIO, where: str) -> tuple[csv.DictReader[str], list[str]]:
    reader = csv.DictReader(f)
    try:
        header = reader.fieldnames
    except (csv.Error, UnicodeDecodeError) as exc:
        raise FileFormatError(f"{where}: cannot be read as CSV ({exc})") from None
    if not header or "frame" not in header:
        raise FileFormatError(f"{where}: not a frames table of 'epipolar batch' (no 'frame' column)")
    return reader, list(header)


def _open_text(path: PathLike, what: str) -> TextIO:
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{what} {str(p)!r}: no such file")
    try:
        return open(p, encoding="utf-8", newline="")  # noqa: SIM115 - the caller closes it
    except OSError as exc:
        raise InputError(f"{what} {str(p)!r}: cannot read it ({exc.strerror or exc})") from None


def read_frames_table(path: PathLike) -> Iterator[dict[str, Any]]:
    """The rows of a ``frames.csv``, one dict per pair, values typed by column (NaN / None for empty).

    Streamed: the file is never held whole.

    Raises
    ------
    InputError
        If the file does not exist.
    FileFormatError
        If it is not a frames table or a number column holds text (the message names both).
    """
    where = f"frames table {str(path)!r}"
    with _open_text(path, "frames table") as f:
        reader, header = _reader(f, where)
        try:
            for n, row in enumerate(reader, start=2):
                yield {c: _parse(c, row.get(c) or "", f"{where} line {n}") for c in header}
        except (csv.Error, UnicodeDecodeError) as exc:
            raise FileFormatError(f"{where}: cannot be read as CSV ({exc})") from None


def read_frames_columns(path: PathLike, columns: Sequence[str]) -> dict[str, np.ndarray]:
    """Some columns of a ``frames.csv`` as arrays: float64 (NaN for empty) or object for words.

    Columns the file does not have come back as NaN (numbers) or ``""`` (words), so that a
    table of another job can be plotted with what it has.

    Raises
    ------
    InputError, FileFormatError
        As :func:`read_frames_table`.
    """
    out: dict[str, list[Any]] = {c: [] for c in columns}
    for row in read_frames_table(path):
        for c in columns:
            v = row.get(c)
            if _kind(c) == "str":
                out[c].append("" if v is None else v)
            else:
                out[c].append(math.nan if v is None else v)
    return {c: (np.asarray(v, dtype=object) if _kind(c) == "str" else np.asarray(v, dtype=np.float64))
            for c, v in out.items()}


def write_frames_table(path: PathLike, columns: Sequence[str], rows: Iterable[Mapping[str, str]]) -> int:
    """Write ``frames.csv`` atomically from rows of cells (:func:`format_cell`), in the order given.

    Returns
    -------
    int
        Rows written.
    """
    n = 0
    with atomic_writer(path) as f:
        writer = csv.DictWriter(f, fieldnames=list(columns), extrasaction="ignore", lineterminator="\n")
        writer.writeheader()
        for row in rows:
            writer.writerow(row)
            n += 1
    return n


class RowBlocks:
    """The rows of a batch in progress, in blocks of :data:`BLOCK_FRAMES` frames, one CSV file each.

    Parameters
    ----------
    folder : path
        ``OUT/.batch/rows``.
    columns : sequence of str
        The table's columns; a block file with other columns (another job) is not read.
    """

    def __init__(self, folder: PathLike, columns: Sequence[str]) -> None:
        self.folder = Path(folder)
        self.columns = tuple(columns)

    def path(self, block: int) -> Path:
        return self.folder / f"{int(block):06d}.csv"

    def load(self, block: int) -> dict[int, dict[str, str]]:
        """``{frame: row of cells}`` of one block; empty when it has no file or another layout."""
        p = self.path(block)
        if not p.is_file():
            return {}
        try:
            with open(p, encoding="utf-8", newline="") as f:
                reader = csv.DictReader(f)
                if tuple(reader.fieldnames or ()) != self.columns:
                    return {}
                rows = {}
                for row in reader:
                    try:
                        frame = int(row["frame"])
                    except (TypeError, ValueError):
                        continue
                    if block * BLOCK_FRAMES <= frame < (block + 1) * BLOCK_FRAMES:
                        rows[frame] = {c: row.get(c) or "" for c in self.columns}
                return rows
        except (OSError, csv.Error, UnicodeDecodeError):
            return {}  # a damaged block is computed again

    def save(self, block: int, rows: Mapping[int, Mapping[str, str]]) -> None:
        """Write one block (atomically), rows in frame order."""
        buffer = io.StringIO()
        writer = csv.DictWriter(buffer, fieldnames=list(self.columns), extrasaction="ignore", lineterminator="\n")
        writer.writeheader()
        for frame in sorted(rows):
            writer.writerow(rows[frame])
        atomic_write_text(self.path(block), buffer.getvalue())

    def rows(self, n_frames: int) -> Iterator[dict[str, str]]:
        """Every stored row of frames ``0 .. n_frames - 1``, in frame order, one block in memory at a time."""
        for block in range(0, (int(n_frames) + BLOCK_FRAMES - 1) // BLOCK_FRAMES):
            stored = self.load(block)
            for frame in sorted(stored):
                if frame < n_frames:
                    yield stored[frame]


def write_manifest(path: PathLike, manifest: Mapping[str, Any]) -> Path:
    """Write ``batch.json`` (atomically), with its format."""
    data = {"format": BATCH_FORMAT, **manifest}
    return atomic_write_text(path, json.dumps(data, indent=2, default=str) + "\n")


def read_manifest(path: PathLike) -> dict[str, Any] | None:
    """``batch.json`` of an output folder; None when there is none.

    Raises
    ------
    FileFormatError
        If it is there but is not a batch manifest (another program's file).
    """
    p = Path(path)
    if not p.exists():
        return None
    try:
        if p.stat().st_size > 10_000_000:
            raise FileFormatError(f"{str(p)!r}: too large for a batch manifest")
        data = parse_json(p.read_text(encoding="utf-8"), f"{str(p)!r}")
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FileFormatError(f"{str(p)!r}: not a batch manifest of 'epipolar batch' ({exc})") from None
    if not isinstance(data, dict) or str(data.get("format", "")).split("/")[0] != BATCH_FORMAT.split("/")[0]:
        raise FileFormatError(f"{str(p)!r}: not a batch manifest of 'epipolar batch' (format "
                              f"{data.get('format') if isinstance(data, dict) else None!r})")
    return data
