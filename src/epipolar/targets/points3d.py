"""3-D calibration targets: points of known X, Y, Z (a calibration object, surveyed points), read from
a CSV or YAML file that states its units.

A target is named ``points3d:FILE`` wherever a board spec is taken. The file lists an id and
X, Y, Z per point, and says its unit::

    # CSV: a units line (or units in the header: x_mm, y_mm, z_mm)
    # units: mm
    # dictionary: DICT_4X4_50        (optional: the points are ArUco marker corners)
    id,x,y,z
    0,0,0,0
    1,100,0,0
    ...

    # YAML
    units: mm
    dictionary: DICT_4X4_50          # optional
    points:
      - [0, 0, 0, 0]                 # id, x, y, z
      - {id: 1, x: 100, y: 0, z: 0}

With a ``dictionary``, the points are observed as the corners of ArUco markers detected in
the images: point ``4 * m + k`` is corner ``k`` (0 top-left, 1 top-right, 2 bottom-right,
3 bottom-left, as printed) of marker ``m``. Without one, measured pixel positions come from
a CSV per image (``epipolar calibrate --pixels``).
"""

from __future__ import annotations

import csv
import io
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from epipolar.core.errors import FileFormatError, InputError
from epipolar.core.files import PathLike, read_text_file
from epipolar.core.units import format_length

if TYPE_CHECKING:
    from epipolar.targets.board import Board

__all__ = [
    "load_points3d", "MAX_COORDINATE_M", "MAX_ID", "MAX_POINTS3D", "MAX_POINTS3D_BYTES", "MIN_POINTS3D",
    "parse_target", "PointTarget", "UNITS_M",
]

#: Units a 3-D point file may state, in metres.
UNITS_M = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "um": 1e-6, "in": 0.0254, "ft": 0.3048}

#: The fewest points DLT can use (11 unknowns, 2 equations per point, and one to spare).
MIN_POINTS3D = 6

#: A 3-D point file larger than this is refused before it is parsed.
MAX_POINTS3D_BYTES = 8 * 1024 * 1024

#: Points a target may hold.
MAX_POINTS3D = 100_000

#: The largest point id (they index marker corners, 4 * marker + corner; OpenCV's ids are 32-bit).
MAX_ID = 2**31 - 1

#: A coordinate farther than this from the origin, metres, is an error in the file (100,000 km: a
#: survey in UTM coordinates, northings up to 10,000 km, still fits).
MAX_COORDINATE_M = 1e8

_HEADER_UNIT = re.compile(r"^\s*([xyz])\s*(?:_|\[|\()\s*([a-zA-Z]+)\s*[\])]?\s*$")


@dataclass(frozen=True, eq=False)
class PointTarget:
    """A 3-D target: points of known position in the object's frame, metres.

    Attributes
    ----------
    ids : (N,) int ndarray
        Point ids, distinct, as the file gives them.
    points_m : (N, 3) ndarray
        X, Y, Z of each point, metres.
    source : str
        The file it was read from (``spec`` is ``points3d:<source>``).
    dictionary : str or None
        ArUco dictionary when the points are marker corners (id = 4 * marker + corner).
    unit : str
        The unit the file was written in (kept to write it back as given).
    """

    ids: np.ndarray = field(repr=False)
    points_m: np.ndarray = field(repr=False)
    source: str = ""
    dictionary: str | None = None
    unit: str = "m"
    _index: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        try:
            ids = np.asarray(self.ids, dtype=np.int64).reshape(-1)
            pts = np.asarray(self.points_m, dtype=np.float64).reshape(-1, 3)
        except (OverflowError, TypeError, ValueError) as exc:
            raise InputError(f"points3d: expected whole-number ids and (N, 3) coordinates ({exc})") from None
        if ids.size and np.max(np.abs(ids)) > MAX_ID:
            raise InputError(f"points3d: a point id is beyond ±{MAX_ID}")
        if len(ids) != len(pts):
            raise InputError(f"points3d: {len(ids)} ids for {len(pts)} points")
        if len(np.unique(ids)) != len(ids):
            dup = ids[np.nonzero(np.bincount(np.unique(ids, return_inverse=True)[1]) > 1)[0][0]]
            raise InputError(f"points3d: point id {int(dup)} is given twice; every point needs its own id")
        if not np.all(np.isfinite(pts)):
            raise InputError("points3d: a coordinate is NaN or infinite")
        if pts.size and np.max(np.abs(pts)) > MAX_COORDINATE_M:
            raise InputError(f"points3d: a point lies farther than {MAX_COORDINATE_M:.0e} m from the origin")
        ids.setflags(write=False)
        pts.setflags(write=False)
        object.__setattr__(self, "ids", ids)
        object.__setattr__(self, "points_m", pts)
        self._index.update({int(i): k for k, i in enumerate(ids)})

    # --- what a Board offers, so that calibrations and reports take either ---------------
    @property
    def kind(self) -> str:
        return "points3d"

    @property
    def spec(self) -> str:
        return f"points3d:{self.source}"

    def __str__(self) -> str:
        return self.spec

    @property
    def n_points(self) -> int:
        return len(self.ids)

    @property
    def points_board(self) -> np.ndarray:
        """(N, 3) points in id order of the file: ``points_board[rows_of(ids)]`` gives a view's points."""
        return self.points_m

    def rows_of(self, ids: ArrayLike) -> np.ndarray:
        """Row of each id in :attr:`points_m`.

        Raises
        ------
        InputError
            For an id the target does not have.
        """
        out = []
        for i in np.asarray(ids, dtype=np.int64).reshape(-1):
            k = self._index.get(int(i))
            if k is None:
                raise InputError(f"points3d: point id {int(i)} is not in {self.source or 'the target'}")
            out.append(k)
        return np.asarray(out, dtype=np.int64)

    @property
    def min_spacing_m(self) -> float:
        """Distance between the two nearest points, metres."""
        p = self.points_m
        if len(p) < 2:
            return 0.0
        d = np.linalg.norm(p[:, None] - p[None, :], axis=2) if len(p) <= 2000 else None
        if d is None:
            return float(np.min(np.linalg.norm(np.diff(p[np.lexsort(p.T)], axis=0), axis=1)))
        d[np.diag_indices(len(p))] = np.inf
        return float(d.min())

    def extent_m(self) -> tuple[float, float, float, float]:
        """``(x_min, y_min, x_max, y_max)`` of the points, metres (for figures drawn like a board's)."""
        p = self.points_m
        return (float(p[:, 0].min()), float(p[:, 1].min()), float(p[:, 0].max()), float(p[:, 1].max()))

    def describe(self) -> str:
        spread = np.ptp(self.points_m, axis=0)
        size = " x ".join(format_length(max(float(s), 1e-9)) for s in spread)
        how = f"corners of {self.dictionary} markers" if self.dictionary else "points measured in the images"
        return f"3-D target of {self.n_points} points spanning {size} ({how})"

    def to_dict(self) -> dict:
        s = UNITS_M[self.unit]
        return {"units": self.unit, "dictionary": self.dictionary, "source": self.source,
                "points": [[int(i), *(float(v) / s for v in p)] for i, p in zip(self.ids, self.points_m)]}

    @classmethod
    def from_dict(cls, data: Any, *, where: str) -> PointTarget:
        """From :meth:`to_dict`'s content (as embedded in a camera file).

        Raises
        ------
        FileFormatError
            Naming what is wrong.
        """
        if not isinstance(data, dict):
            raise FileFormatError(f"{where}: expected an object with units and points, got {type(data).__name__}")
        return _from_mapping(data, where, str(data.get("source", "")))


def _unit(text, where: str) -> str:
    u = str(text).strip().lower().replace("µ", "u")
    if u in ("metre", "metres", "meter", "meters"):
        u = "m"
    if u not in UNITS_M:
        raise FileFormatError(f"{where}: unknown unit {str(text).strip()[:20]!r}; expected one of {', '.join(UNITS_M)}")
    return u


def _dictionary(name: str, where: str) -> str:
    import cv2

    key = str(name).strip().upper()
    key = key if key.startswith("DICT_") else "DICT_" + key
    key = re.sub(r"APRILTAG_(\d+)H(\d+)", r"APRILTAG_\1h\2", key)
    if not hasattr(cv2.aruco, key):
        raise FileFormatError(f"{where}: unknown marker dictionary {str(name)[:30]!r}; use an OpenCV name such as "
                              "DICT_4X4_50 or DICT_APRILTAG_36h11")
    return key


def _number(v, where: str, what: str) -> float:
    if isinstance(v, bool):
        raise FileFormatError(f"{where}: {what} is {v!r}, not a number")
    try:
        x = float(v)
    except (TypeError, ValueError, OverflowError):  # an integer of 400 digits overflows a float
        raise FileFormatError(f"{where}: {what} is {str(v)[:30]!r}, not a number") from None
    if not math.isfinite(x):
        raise FileFormatError(f"{where}: {what} is {str(v)[:30]!r}, not a finite number")
    return x


def _id(v, where: str, what: str) -> int:
    x = _number(v, where, what)
    if abs(x) > MAX_ID:
        raise FileFormatError(f"{where}: {what} is {str(v)[:30]!r}; a point id is a whole number within "
                              f"±{MAX_ID}")
    if x != int(x):
        raise FileFormatError(f"{where}: {what} is {str(v)[:30]!r}, not a whole number")
    return int(x)


def _finish(ids: list[int], pts: list[list[float]], unit: str | None, where: str, source: str,
            dictionary: str | None) -> PointTarget:
    if unit is None:
        raise FileFormatError(f"{where}: the file does not say its unit; add a line '# units: mm' (CSV), a field "
                              "'units: mm' (YAML), or name the columns x_mm, y_mm, z_mm — a coordinate without a unit "
                              "would leave every translation in unknown units")
    if len(pts) < MIN_POINTS3D:
        raise FileFormatError(f"{where}: {len(pts)} point(s); a 3-D target needs at least {MIN_POINTS3D} "
                              "(DLT has 11 unknowns)")
    if dictionary is not None:
        dictionary = _dictionary(dictionary, where)
    points_m = np.array(pts, dtype=np.float64).reshape(-1, 3) * UNITS_M[unit]
    far = np.nonzero(np.any(np.abs(points_m) > MAX_COORDINATE_M, axis=1))[0]
    if far.size:
        k = int(far[0])
        raise FileFormatError(f"{where}: point {ids[k]} lies {float(np.max(np.abs(points_m[k]))):.3g} m from the "
                              f"origin; a calibration object's or a survey's points lie within {MAX_COORDINATE_M:.0e} m "
                              f"(is the unit, {unit}, right?)")
    try:
        return PointTarget(np.array(ids, dtype=np.int64), points_m, source, dictionary, unit)
    except InputError as exc:
        raise FileFormatError(f"{where}: {str(exc).removeprefix('points3d: ')}") from None


def _from_mapping(data: dict, where: str, source: str) -> PointTarget:
    unit = _unit(data["units"], where) if data.get("units") is not None else None
    dictionary = data.get("dictionary")
    if dictionary is not None and not isinstance(dictionary, str):
        raise FileFormatError(f"{where}: 'dictionary' must be a name such as DICT_4X4_50, got {dictionary!r}")
    points = data.get("points")
    if not isinstance(points, list):
        raise FileFormatError(f"{where}: expected a list 'points' of [id, x, y, z] or {{id, x, y, z}}, "
                              f"got {type(points).__name__}")
    if len(points) > MAX_POINTS3D:
        raise FileFormatError(f"{where}: {len(points)} points; at most {MAX_POINTS3D} are read")
    ids, pts = [], []
    for k, p in enumerate(points):
        what = f"points[{k}]"
        if isinstance(p, dict):
            missing = [key for key in ("id", "x", "y", "z") if key not in p]
            if missing:
                raise FileFormatError(f"{where}: {what} has no {', '.join(missing)}")
            values = [p["id"], p["x"], p["y"], p["z"]]
        elif isinstance(p, list) and len(p) == 4:
            values = p
        else:
            raise FileFormatError(f"{where}: {what} is {str(p)[:40]!r}; expected [id, x, y, z] or {{id, x, y, z}}")
        ids.append(_id(values[0], where, f"{what} id"))
        pts.append([_number(v, where, f"{what} {axis}") for v, axis in zip(values[1:], "xyz")])
    return _finish(ids, pts, unit, where, source, dictionary)


def _from_csv(text: str, where: str, source: str) -> PointTarget:
    unit, dictionary = None, None
    rows = []
    for line in text.splitlines():
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            key, sep, value = stripped[1:].partition(":")
            key = key.strip().lower()
            if sep and key in ("units", "unit"):
                unit = _unit(value, where)
            elif sep and key == "dictionary":
                dictionary = value.strip()
            continue
        rows.append(line)
    table = list(csv.reader(io.StringIO("\n".join(rows))))
    if not table:
        raise FileFormatError(f"{where}: no points (expected a header id,x,y,z and one line per point)")
    header = [h.strip().lower() for h in table[0]]
    if len(header) < 4 or header[0] != "id":
        raise FileFormatError(f"{where}: the first line must be the header id,x,y,z (or id,x_mm,y_mm,z_mm), got "
                              f"{','.join(table[0])[:60]!r}")
    axes = {}
    for k, h in enumerate(header[1:], start=1):
        m = _HEADER_UNIT.match(h)
        if m:
            axes[m.group(1)] = k
            u = _unit(m.group(2), where)
            if unit is not None and u != unit:
                raise FileFormatError(f"{where}: the columns say {u} but the file says {unit}")
            unit = u
        elif h in ("x", "y", "z"):
            axes[h] = k
    if sorted(axes) != ["x", "y", "z"]:
        raise FileFormatError(f"{where}: the header needs columns id, x, y, z, got {','.join(table[0])[:60]!r}")
    if len(table) - 1 > MAX_POINTS3D:
        raise FileFormatError(f"{where}: {len(table) - 1} points; at most {MAX_POINTS3D} are read")
    ids, pts = [], []
    for n, row in enumerate(table[1:], start=2):
        if len(row) < len(header):
            raise FileFormatError(f"{where}: data line {n - 1} has {len(row)} values, expected {len(header)}")
        ids.append(_id(row[0].strip(), where, f"data line {n - 1} id"))
        pts.append([_number(row[axes[a]].strip(), where, f"data line {n - 1} {a}") for a in "xyz"])
    return _finish(ids, pts, unit, where, source, dictionary)


def load_points3d(path: PathLike) -> PointTarget:
    """Read a 3-D target file (CSV or YAML, by its suffix; see the module's description).

    Raises
    ------
    InputError
        If the file does not exist.
    FileFormatError
        If it is too large, states no unit, has fewer than 6 points, repeats an id, or has
        a value that is not a number (the message names the line or entry).
    """
    p = Path(path)
    where = f"3-D point file {str(path)!r}"
    if p.is_file() and p.stat().st_size > MAX_POINTS3D_BYTES:
        raise FileFormatError(f"{where}: {p.stat().st_size} bytes; a 3-D point file may have at most "
                              f"{MAX_POINTS3D_BYTES} bytes")
    text = read_text_file(p, "3-D point file")
    suffix = p.suffix.lower()
    if suffix in (".yaml", ".yml", ".json"):
        from epipolar.core.documents import parse_yaml

        data = parse_yaml(text, where)  # no aliases (a "billion laughs" file), no repeated keys, bounded nesting
        if not isinstance(data, dict):
            raise FileFormatError(f"{where}: expected a mapping with 'units' and 'points', got {type(data).__name__}")
        return _from_mapping(data, where, str(path))
    if suffix in (".csv", ".txt", ""):
        return _from_csv(text, where, str(path))
    raise FileFormatError(f"{where}: unknown kind of file {suffix!r}; give a .csv or .yaml file")


def parse_target(text: str) -> Board | PointTarget:
    """A board spec or ``points3d:FILE``: a :class:`~epipolar.targets.board.Board` or a :class:`PointTarget`.

    Raises
    ------
    InputError, FileFormatError
        As :func:`~epipolar.targets.board.parse_board` and :func:`load_points3d`.
    """
    from epipolar.targets.board import parse_board

    s = str(text).strip()
    if s.lower().startswith("points3d:"):
        name = s.split(":", 1)[1].strip()
        if not name:
            raise InputError("points3d: give the file after the colon, e.g. points3d:cube.yaml")
        return load_points3d(name)
    return parse_board(s)
