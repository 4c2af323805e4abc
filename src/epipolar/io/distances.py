"""The distances file of run mode (``epipolar.distances/1``): written atomically each cycle, read back
by navigation clients. Format in docs/run-mode.md.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from epipolar.core.checks import describe_value
from epipolar.core.errors import FileFormatError, InputError
from epipolar.core.files import PathLike, atomic_write_text
from epipolar.depth.sectors import SectorDistance

__all__ = [
    "DISTANCES_FORMAT", "DistancesReport", "one_line", "read_distances", "Status", "time_text",
    "write_distances",
]


DISTANCES_FORMAT = "epipolar.distances/1"

_FORMAT_KIND, _FORMAT_MAJOR = "epipolar.distances", 1

_COLUMNS = ("index", "angle_from_deg", "angle_to_deg", "distance_m", "sigma_m", "valid_fraction")

_HEADER_KEYS = ("format", "time", "cycle", "rig", "status", "detail", "health", "data_cycle", "data_time",
                "data_age_s", "cycle_ms", "range_m", "rows", "percentile", "sectors", "columns")

_NONE = "-"  # an empty text or a missing value in the file


# The distances file
class Status(enum.StrEnum):
    """The status word of a distances file."""

    OK = "ok"
    CALIBRATION_SUSPECT = "calibration-suspect"
    STALE = "stale"
    NO_DATA = "no-data"
    STOPPED = "stopped"  # the producer ended on a signal; the sector lines are its last ones


def one_line(text: object) -> str:
    return " ".join(str(text).split())


def time_text(t: datetime | None) -> str:
    if t is None:
        return _NONE
    return t.astimezone(UTC).strftime("%Y-%m-%dT%H:%M:%S.") + f"{t.microsecond // 1000:03d}Z"


@dataclass(frozen=True, kw_only=True)
class DistancesReport:
    """What one cycle tells the navigation software: the content of the distances file.

    Attributes
    ----------
    time : datetime
        When the report was made (UTC; the file holds milliseconds).
    cycle : int
        The cycle that made it (0: the start-up file, before any cycle).
    rig : str
        The rig file used, as given.
    status : Status
    detail : str
        One line: why the data is stale or missing, or the health figure when suspect.
    health : str
        The latest calibration health summary ('' when not checked).
    data_cycle : int or None
        The cycle the distances were measured in (None: no data yet).
    data_time : datetime or None
        When they were measured (acquisition time).
    cycle_ms : float
        Acquisition to report, milliseconds.
    near_m, far_m : float
        Working range, metres.
    rows : (float, float)
        Row band, fractions of the image height.
    percentile : float
    sectors : tuple of SectorDistance
    data_recording_s : float or None
        Where in a recording the distances were measured: seconds from its first pair (a
        video's time stamp, a ``times.txt``, the file names); None for cameras or no data.
        The header line ``data_recording_s`` is optional for readers (files before 0.2 lack it).
    """

    time: datetime
    cycle: int
    rig: str
    status: Status
    detail: str
    health: str
    data_cycle: int | None
    data_time: datetime | None
    cycle_ms: float
    near_m: float
    far_m: float
    rows: tuple[float, float]
    percentile: float
    sectors: tuple[SectorDistance, ...]
    data_recording_s: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "status", Status(self.status))
        for name in ("rig", "detail", "health"):
            text = one_line(getattr(self, name))
            object.__setattr__(self, name, "" if text == _NONE else text)
        object.__setattr__(self, "rows", tuple(float(v) for v in self.rows))
        object.__setattr__(self, "sectors", tuple(self.sectors))

    @property
    def data_age_s(self) -> float:
        """Seconds between the measurement and this report (NaN without data)."""
        if self.data_time is None:
            return math.nan
        return (self.time - self.data_time).total_seconds()

    @property
    def nearest(self) -> SectorDistance | None:
        """The sector with the smallest known distance, or None."""
        known = [s for s in self.sectors if s.known]
        return min(known, key=lambda s: s.distance_m) if known else None

    def to_text(self) -> str:
        """The file's text (see the module's notes)."""
        def num(value: float, decimals: int) -> str:
            return f"{value:.{decimals}f}" if math.isfinite(value) else "nan"

        header = {
            "format": DISTANCES_FORMAT,
            "time": time_text(self.time),
            "cycle": str(self.cycle),
            "rig": self.rig or _NONE,
            "status": self.status.value,
            "detail": self.detail or _NONE,
            "health": self.health or _NONE,
            "data_cycle": _NONE if self.data_cycle is None else str(self.data_cycle),
            "data_time": time_text(self.data_time),
            "data_age_s": num(self.data_age_s, 3),
            "data_recording_s": _NONE if self.data_recording_s is None else num(self.data_recording_s, 3),
            "cycle_ms": num(self.cycle_ms, 1),
            "range_m": f"{num(self.near_m, 3)} {'inf' if self.far_m == math.inf else num(self.far_m, 3)}",
            "rows": f"{self.rows[0]:.3f} {self.rows[1]:.3f}",
            "percentile": f"{self.percentile:.1f}",
            "sectors": str(len(self.sectors)),
            "columns": " ".join(_COLUMNS),
        }
        lines = [f"# {k}: {v}" for k, v in header.items()]
        for s in self.sectors:
            lines.append(f"{s.index} {s.angle_from_deg:.3f} {s.angle_to_deg:.3f} {num(s.distance_m, 3)} "
                         f"{num(s.sigma_m, 3)} {s.valid_fraction:.3f}")
        return "\n".join(lines) + "\n"

    def to_dict(self) -> dict[str, Any]:
        """The same report as plain JSON values (NaN as None), for the ``--jsonl`` file."""
        def num(value: float) -> float | None:
            return value if math.isfinite(value) else None

        nearest = self.nearest
        return {
            "format": DISTANCES_FORMAT, "time": time_text(self.time), "cycle": self.cycle, "rig": self.rig,
            "status": self.status.value, "detail": self.detail, "health": self.health,
            "data_cycle": self.data_cycle, "data_time": None if self.data_time is None else time_text(self.data_time),
            "data_age_s": num(round(self.data_age_s, 3)),
            "data_recording_s": None if self.data_recording_s is None else num(round(self.data_recording_s, 3)),
            "cycle_ms": num(round(self.cycle_ms, 1)),
            "range_m": [num(self.near_m), num(self.far_m)], "rows": list(self.rows), "percentile": self.percentile,
            "nearest_m": None if nearest is None else round(nearest.distance_m, 3),
            "sectors": [{"index": s.index, "angle_from_deg": round(s.angle_from_deg, 3),
                         "angle_to_deg": round(s.angle_to_deg, 3),
                         "distance_m": num(round(s.distance_m, 3)), "sigma_m": num(round(s.sigma_m, 3)),
                         "valid_fraction": round(s.valid_fraction, 3)} for s in self.sectors],
        }

    @classmethod
    def from_text(cls, text: str, *, where: str = "distances file") -> DistancesReport:
        """Parse a distances file's text.

        Raises
        ------
        FileFormatError
            Naming the line or field that is missing or wrong (a truncated or edited file).
        """
        lines = text.splitlines()
        if not lines or not lines[0].startswith("# format:"):
            raise FileFormatError(f"{where}: not a distances file (the first line must be "
                                  f"'# format: {DISTANCES_FORMAT}')")
        header: dict[str, str] = {}
        body: list[tuple[int, str]] = []
        for n, line in enumerate(lines, 1):
            if line.startswith("#"):
                if body:
                    raise FileFormatError(f"{where}: line {n}: a header line after the sector lines")
                key, sep, value = line[1:].strip().partition(":")
                if not sep:
                    raise FileFormatError(f"{where}: line {n} is not '# key: value': {describe_value(line)}")
                header[key.strip()] = value.strip()
            elif line.strip():
                body.append((n, line))
        fmt = header["format"]
        kind, _, version = fmt.partition("/")
        major = version.split(".")[0]
        if kind != _FORMAT_KIND or not major.isdigit():
            raise FileFormatError(f"{where}: format {fmt!r} is not {DISTANCES_FORMAT}")
        if int(major) != _FORMAT_MAJOR:
            raise FileFormatError(f"{where}: format {fmt!r} is a version this reader does not know "
                                  f"(it reads {_FORMAT_KIND}/{_FORMAT_MAJOR}.x)")
        for key in _HEADER_KEYS:
            if key not in header:
                raise FileFormatError(f"{where}: missing header line '# {key}: ...'")

        def bad(key: str, expected: str) -> FileFormatError:
            return FileFormatError(f"{where}: '{key}' is {header[key]!r}, expected {expected}")

        def integer(key: str, *, optional: bool = False) -> int | None:
            value = header[key]
            if optional and value == _NONE:
                return None
            if not value.isdigit():
                raise bad(key, "a whole number")
            return int(value)

        def number(value: str, key: str, *, nan_ok: bool = False) -> float:
            try:
                x = float(value)
            except ValueError:
                raise bad(key, "a number") from None
            if math.isinf(x) or (math.isnan(x) and not nan_ok):
                raise bad(key, "a finite number")
            return x

        def when(key: str, *, optional: bool = False) -> datetime | None:
            value = header[key]
            if optional and value == _NONE:
                return None
            try:
                return datetime.strptime(value, "%Y-%m-%dT%H:%M:%S.%fZ").replace(tzinfo=UTC)
            except ValueError:
                raise bad(key, "a UTC time like 2026-02-01T10:15:30.123Z") from None

        def pair(key: str, *, open_end: bool = False) -> tuple[float, float]:
            parts = header[key].split()
            if len(parts) != 2:
                raise bad(key, "two numbers")
            far = math.inf if open_end and parts[1] == "inf" else number(parts[1], key, nan_ok=True)
            return number(parts[0], key, nan_ok=True), far

        try:
            status = Status(header["status"])
        except ValueError:
            raise bad("status", "one of " + ", ".join(s.value for s in Status)) from None
        if header["columns"].split() != list(_COLUMNS):
            raise bad("columns", " ".join(_COLUMNS))
        n_sectors = integer("sectors")
        if len(body) != n_sectors:
            raise FileFormatError(f"{where}: the header says {n_sectors} sectors but the file holds {len(body)} "
                                  "sector lines (a truncated file?)")
        sectors = []
        for i, (n, line) in enumerate(body):
            parts = line.split()
            if len(parts) != len(_COLUMNS):
                raise FileFormatError(f"{where}: line {n} has {len(parts)} values, expected {len(_COLUMNS)} "
                                      f"({' '.join(_COLUMNS)})")
            if parts[0] != str(i):
                raise FileFormatError(f"{where}: line {n}: sector index {parts[0]!r}, expected {i}")
            try:
                values = [float(v) for v in parts[1:]]
            except ValueError:
                raise FileFormatError(f"{where}: line {n} holds something that is not a number: "
                                      f"{describe_value(line)}") from None
            a0, a1, d, s, v = values
            if not (math.isfinite(a0) and math.isfinite(a1) and a0 < a1 and math.isfinite(v) and 0 <= v <= 1):
                raise FileFormatError(f"{where}: line {n}: angles must be finite and increasing, valid_fraction "
                                      f"0..1: {describe_value(line)}")
            if math.isinf(d) or math.isinf(s) or d == 0 or (math.isfinite(d) and d < 0):
                raise FileFormatError(f"{where}: line {n}: a distance is positive or nan: {describe_value(line)}")
            sectors.append(SectorDistance(i, a0, a1, d, s, v))
        near_m, far_m = pair("range_m", open_end=True)  # far: inf for a data set searched to infinity
        recording = header.get("data_recording_s", _NONE)
        time, cycle = when("time"), integer("cycle")
        assert time is not None and cycle is not None  # required fields: never None
        return cls(time=time, cycle=cycle, rig="" if header["rig"] == _NONE else header["rig"],
                   status=status, detail=header["detail"], health=header["health"],
                   data_cycle=integer("data_cycle", optional=True), data_time=when("data_time", optional=True),
                   cycle_ms=number(header["cycle_ms"], "cycle_ms", nan_ok=True), near_m=near_m, far_m=far_m,
                   rows=pair("rows"), percentile=number(header["percentile"], "percentile"),
                   sectors=tuple(sectors),
                   data_recording_s=None if recording == _NONE else number(recording, "data_recording_s"))


def write_distances(path: PathLike, report: DistancesReport) -> Path:
    """Replace the distances file atomically (a reader sees the old file or the new one, never half).

    Parameters
    ----------
    path : str or os.PathLike
    report : DistancesReport

    Returns
    -------
    Path

    Raises
    ------
    InputError
        If the file cannot be written (the old one is then left as it was).
    """
    if not isinstance(report, DistancesReport):
        raise InputError(f"report: expected a DistancesReport, got {type(report).__name__}")
    return atomic_write_text(path, report.to_text())


def read_distances(path: PathLike) -> DistancesReport:
    """Read a distances file written by :func:`write_distances`.

    Raises
    ------
    InputError
        If the file does not exist or cannot be read.
    FileFormatError
        If it is not a distances file, or is damaged (the message names the line).
    """
    p = Path(path)
    where = f"distances file {str(p)!r}"
    if not p.is_file():
        raise InputError(f"{where}: no such file")
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise FileFormatError(f"{where}: not a text file (it is not UTF-8)") from None
    except OSError as exc:
        raise InputError(f"{where}: cannot read it ({exc.strerror or exc})") from None
    return DistancesReport.from_text(text, where=where)
