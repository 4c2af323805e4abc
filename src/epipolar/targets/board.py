"""Calibration targets: the board spec grammar, board geometry and the board's pattern.

A ``Board`` knows where its points are (metres, in the board frame of
``docs/conventions.md``) and what it looks like (``Board.intensity``), which is all the
detector, the calibrator, the renderer and the printer need.

Spec grammar (lengths must carry a unit)::

    chessboard:COLSxROWS:SQUARE                      inner corners, e.g. chessboard:9x6:25mm
    charuco:COLSxROWS:SQUARE:MARKER:DICT[:legacy]    squares, e.g. charuco:5x7:40mm:30mm:DICT_5X5_100
    circles:COLSxROWS:SPACING[:asym]                 circles, e.g. circles:4x11:20mm:asym
"""

from __future__ import annotations

import enum
import functools
import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from epipolar.core.errors import FileFormatError, InputError
from epipolar.core.units import format_length, parse_length

__all__ = ["Board", "BoardKind", "load_board_file", "parse_board"]


class BoardKind(enum.StrEnum):
    CHESSBOARD = "chessboard"
    CHARUCO = "charuco"
    CIRCLES = "circles"


_GRID = re.compile(r"^\s*(\d+)\s*[xX×]\s*(\d+)\s*$")


def _dictionary_id(name: str) -> tuple[str, int]:
    """OpenCV's id for a dictionary name such as ``DICT_4X4_50`` (case and prefix optional)."""
    key = str(name).strip().upper()
    if not key.startswith("DICT_"):
        key = "DICT_" + key
    key = key.replace("APRILTAG_36H11", "APRILTAG_36h11").replace("APRILTAG_25H9", "APRILTAG_25h9")
    key = key.replace("APRILTAG_16H5", "APRILTAG_16h5").replace("APRILTAG_36H10", "APRILTAG_36h10")
    if not hasattr(cv2.aruco, key):
        known = sorted(k for k in dir(cv2.aruco) if k.startswith("DICT_"))
        raise InputError(f"board: unknown ArUco dictionary {name!r}; known: {', '.join(known)}")
    return key, int(getattr(cv2.aruco, key))


@dataclass(frozen=True)
class Board:
    """A planar calibration target.

    Attributes
    ----------
    kind : BoardKind
    cols, rows : int
        Chessboard: inner corners per row and per column. ChArUco: squares. Circles:
        circles per row and rows.
    pitch_m : float
        Square side (chessboard, ChArUco) or circle spacing (circles), metres.
    marker_m : float or None
        ChArUco marker side, metres.
    dictionary : str or None
        ChArUco dictionary name, e.g. ``"DICT_4X4_50"``.
    legacy : bool
        ChArUco layout of OpenCV < 4.6.
    asymmetric : bool
        Asymmetric circle grid.
    diameter_m : float or None
        Circle diameter, metres (default: half the distance between nearest circles).
    """

    kind: BoardKind
    cols: int
    rows: int
    pitch_m: float
    marker_m: float | None = None
    dictionary: str | None = None
    legacy: bool = False
    asymmetric: bool = False
    diameter_m: float | None = None
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False, hash=False)

    def __post_init__(self) -> None:
        kind = BoardKind(self.kind)
        object.__setattr__(self, "kind", kind)
        if self.pitch_m <= 0:
            raise InputError(f"board: the square size or spacing must be positive, got {self.pitch_m}")
        minimum = {BoardKind.CHESSBOARD: 2, BoardKind.CHARUCO: 2, BoardKind.CIRCLES: 2}[kind]
        if self.cols < minimum or self.rows < minimum:
            raise InputError(f"board: {kind} needs at least {minimum}x{minimum}, got {self.cols}x{self.rows}")
        if kind is BoardKind.CHESSBOARD and self.cols == self.rows:
            # A square grid of inner corners is 90°-symmetric: its orientation is ambiguous.
            pass
        if kind is BoardKind.CHARUCO:
            if self.marker_m is None or self.dictionary is None:
                raise InputError("board: a ChArUco board needs a marker size and a dictionary")
            if not 0 < self.marker_m < self.pitch_m:
                raise InputError(
                    f"board: the ChArUco marker ({format_length(self.marker_m)}) must be smaller than "
                    f"the square ({format_length(self.pitch_m)})"
                )
            name, _ = _dictionary_id(self.dictionary)
            object.__setattr__(self, "dictionary", name)
            n_markers = (self.cols * self.rows) // 2
            dict_size = len(cv2.aruco.getPredefinedDictionary(_dictionary_id(name)[1]).bytesList)
            if n_markers > dict_size:
                raise InputError(
                    f"board: a {self.cols}x{self.rows} ChArUco board needs {n_markers} markers but "
                    f"{name} has only {dict_size}"
                )
        if kind is BoardKind.CIRCLES and self.diameter_m is not None and self.diameter_m >= self.min_spacing_m:
            raise InputError("board: the circle diameter must be smaller than the distance between circles")

    def __getstate__(self) -> dict:
        # the cache holds OpenCV objects (CharucoBoard) that cannot be pickled; workers rebuild it
        state = self.__dict__.copy()
        state["_cache"] = {}
        return state

    # --- spec -------------------------------------------------------------------------
    @property
    def marker_length_m(self) -> float:
        """The marker side of a ChArUco board, metres.

        Raises
        ------
        InputError
            For a board without markers.
        """
        if self.marker_m is None:
            raise InputError(f"a {self.kind.value} board has no markers")
        return self.marker_m

    @property
    def spec(self) -> str:
        """The canonical spec string, which :func:`parse_board` reads back."""
        grid = f"{self.cols}x{self.rows}"
        if self.kind is BoardKind.CHESSBOARD:
            return f"chessboard:{grid}:{format_length(self.pitch_m)}"
        if self.kind is BoardKind.CHARUCO:
            s = f"charuco:{grid}:{format_length(self.pitch_m)}:{format_length(self.marker_length_m)}:{self.dictionary}"
            return s + (":legacy" if self.legacy else "")
        s = f"circles:{grid}:{format_length(self.pitch_m)}"
        return s + (":asym" if self.asymmetric else "")

    def __str__(self) -> str:
        return self.spec

    def describe(self) -> str:
        """One line for people: what to print and count."""
        if self.kind is BoardKind.CHESSBOARD:
            return (f"chessboard of {self.cols}x{self.rows} inner corners ({self.cols + 1}x{self.rows + 1} squares), "
                    f"square {format_length(self.pitch_m)}")
        if self.kind is BoardKind.CHARUCO:
            return (f"ChArUco board of {self.cols}x{self.rows} squares, square {format_length(self.pitch_m)}, "
                    f"marker {format_length(self.marker_length_m)}, {self.dictionary}{' (legacy layout)' if self.legacy else ''}")
        return (f"{'asymmetric' if self.asymmetric else 'symmetric'} circle grid of {self.cols}x{self.rows}, "
                f"spacing {format_length(self.pitch_m)}")

    # --- geometry ---------------------------------------------------------------------
    @property
    def pattern_size(self) -> tuple[int, int]:
        """OpenCV's ``patternSize`` (points per row, rows) for chessboards and circle grids."""
        return (self.cols, self.rows)

    @property
    def n_points(self) -> int:
        if self.kind is BoardKind.CHARUCO:
            return (self.cols - 1) * (self.rows - 1)
        return self.cols * self.rows

    @property
    def min_spacing_m(self) -> float:
        """Distance between the two nearest board points, metres."""
        if self.kind is BoardKind.CIRCLES and self.asymmetric:
            return self.pitch_m * np.sqrt(2.0)
        return self.pitch_m

    @property
    def circle_diameter_m(self) -> float:
        if self.kind is not BoardKind.CIRCLES:
            raise InputError("board: only circle grids have a circle diameter")
        return self.diameter_m if self.diameter_m is not None else 0.5 * self.min_spacing_m

    @property
    def points_board(self) -> np.ndarray:
        """(N, 3) board points in the board frame, metres, in OpenCV's order (index = id)."""
        if "points" not in self._cache:
            if self.kind is BoardKind.CHESSBOARD:
                j, i = np.mgrid[0 : self.rows, 0 : self.cols]
                pts = np.column_stack([i.ravel(), j.ravel(), np.zeros(i.size)]) * self.pitch_m
            elif self.kind is BoardKind.CHARUCO:
                # OpenCV's getChessboardCorners() order, in float64 (OpenCV stores float32)
                j, i = np.mgrid[1 : self.rows, 1 : self.cols]
                pts = np.column_stack([i.ravel(), j.ravel(), np.zeros(i.size)]) * self.pitch_m
            elif self.asymmetric:
                i, j = np.mgrid[0 : self.rows, 0 : self.cols]
                x = (2 * j + i % 2) * self.pitch_m
                pts = np.column_stack([x.ravel(), (i * self.pitch_m).ravel(), np.zeros(i.size)])
            else:
                j, i = np.mgrid[0 : self.rows, 0 : self.cols]
                pts = np.column_stack([i.ravel(), j.ravel(), np.zeros(i.size)]) * self.pitch_m
            pts.setflags(write=False)
            self._cache["points"] = pts
        return self._cache["points"]

    def extent_m(self) -> tuple[float, float, float, float]:
        """``(x_min, y_min, x_max, y_max)`` of the printed pattern in the board frame, metres."""
        s = self.pitch_m
        if self.kind is BoardKind.CHESSBOARD:
            return (-s, -s, self.cols * s, self.rows * s)
        if self.kind is BoardKind.CHARUCO:
            return (0.0, 0.0, self.cols * s, self.rows * s)
        pts = self.points_board
        r = self.circle_diameter_m / 2
        return (pts[:, 0].min() - r, pts[:, 1].min() - r, pts[:, 0].max() + r, pts[:, 1].max() + r)

    @property
    def quiet_zone_m(self) -> float:
        """White margin the detectors need around the pattern, metres."""
        return self.pitch_m

    def sheet_outline_m(self, per_side: int = 16) -> np.ndarray:
        """``(4 * per_side, 3)`` points around the pattern and its quiet zone, board frame, metres:
        the sheet a person holds, clockwise from the top-left."""
        x0, y0, x1, y1 = self.extent_m()
        q = self.quiet_zone_m
        x0, y0, x1, y1 = x0 - q, y0 - q, x1 + q, y1 + q
        t = np.linspace(0.0, 1.0, per_side, endpoint=False)
        xs = np.concatenate([x0 + t * (x1 - x0), np.full(per_side, x1), x1 - t * (x1 - x0), np.full(per_side, x0)])
        ys = np.concatenate([np.full(per_side, y0), y0 + t * (y1 - y0), np.full(per_side, y1), y1 - t * (y1 - y0)])
        return np.column_stack([xs, ys, np.zeros_like(xs)])

    # --- OpenCV objects -------------------------------------------------------------
    def cv_dictionary(self) -> cv2.aruco.Dictionary:
        if self.kind is not BoardKind.CHARUCO or self.dictionary is None:  # a ChArUco board has one (__post_init__)
            raise InputError("board: only ChArUco boards have a marker dictionary")
        return cv2.aruco.getPredefinedDictionary(_dictionary_id(self.dictionary)[1])

    def cv_charuco(self, *, legacy: bool | None = None) -> cv2.aruco.CharucoBoard:
        """OpenCV's ``CharucoBoard`` for this board (``legacy`` overrides the layout)."""
        legacy = self.legacy if legacy is None else legacy
        key = ("charuco", legacy)
        if key not in self._cache:
            board = cv2.aruco.CharucoBoard((self.cols, self.rows), self.pitch_m, self.marker_length_m, self.cv_dictionary())
            board.setLegacyPattern(bool(legacy))
            self._cache[key] = board
        return self._cache[key]

    # --- appearance -----------------------------------------------------------------
    def intensity(self, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
        """Reflectance of the board at board-frame points: 0 = black, 1 = white.

        Exact (no rasterisation): edges fall where the geometry says, which is what lets the
        synthetic renderer anti-alias to ground truth. Outside the pattern it is white.
        """
        x_m = np.asarray(x_m, dtype=np.float64)
        y_m = np.asarray(y_m, dtype=np.float64)
        s = self.pitch_m
        out = np.ones(np.broadcast(x_m, y_m).shape, dtype=np.float32)
        if self.kind is BoardKind.CIRCLES:
            pts = self.points_board
            r2 = (self.circle_diameter_m / 2) ** 2
            # nearest lattice candidates: check all circles whose bounding box could contain the point
            x0, y0, x1, y1 = self.extent_m()
            inside = (x_m >= x0) & (x_m <= x1) & (y_m >= y0) & (y_m <= y1)
            xs, ys = x_m[inside], y_m[inside]
            dark = np.zeros(xs.shape, dtype=bool)
            row = np.round(ys / s).astype(int)
            for dr in (-1, 0, 1):
                rr = row + dr
                ok = (rr >= 0) & (rr < self.rows)
                if self.asymmetric:
                    col = np.round((xs / s - (rr % 2)) / 2).astype(int)
                    cx = (2 * col + rr % 2) * s
                else:
                    col = np.round(xs / s).astype(int)
                    cx = col * s
                ok &= (col >= 0) & (col < self.cols)
                cy = rr * s
                dark |= ok & ((xs - cx) ** 2 + (ys - cy) ** 2 <= r2)
            del pts
            vals = np.ones(xs.shape, dtype=np.float32)
            vals[dark] = 0.0
            out[inside] = vals
            return out
        x0, y0, x1, y1 = self.extent_m()
        inside = (x_m >= x0) & (x_m < x1) & (y_m >= y0) & (y_m < y1)
        xs, ys = x_m[inside], y_m[inside]
        ci = np.floor((xs - x0) / s).astype(int)
        cj = np.floor((ys - y0) / s).astype(int)
        if self.kind is BoardKind.CHESSBOARD:
            vals = np.where((ci + cj) % 2 == 0, 0.0, 1.0).astype(np.float32)
            out[inside] = vals
            return out
        black, marker_of_square, bits = self._charuco_layout()
        vals = np.where(black[cj, ci], 0.0, 1.0).astype(np.float32)
        mk = marker_of_square[cj, ci]
        has = mk >= 0
        if np.any(has):
            origin = self._marker_origins()[mk[has]]  # top-left corner of each marker, board frame
            n_cells = bits.shape[1]
            cell = self.marker_m / n_cells
            u = np.floor((xs[has] - origin[:, 0]) / cell).astype(int)
            v = np.floor((ys[has] - origin[:, 1]) / cell).astype(int)
            in_marker = (u >= 0) & (u < n_cells) & (v >= 0) & (v < n_cells)
            mv = np.ones(u.shape, dtype=np.float32)
            idx = np.nonzero(in_marker)[0]
            mv[idx] = bits[mk[has][idx], v[idx], u[idx]]
            vals[has] = mv
        out[inside] = vals
        return out

    def dark_rectangles(self) -> np.ndarray:
        """(M, 4) black axis-aligned rectangles ``x0, y0, x1, y1`` of the pattern, metres.

        For vector output (PDF, SVG): chessboard squares, ChArUco black squares and the black
        cells of each marker (border included). Empty for circle grids.
        """
        s = self.pitch_m
        rects = []
        if self.kind is BoardKind.CIRCLES:
            return np.zeros((0, 4))
        x0, y0, x1, y1 = self.extent_m()
        n_cols, n_rows = round((x1 - x0) / s), round((y1 - y0) / s)
        if self.kind is BoardKind.CHESSBOARD:
            for j in range(n_rows):
                for i in range(n_cols):
                    if (i + j) % 2 == 0:
                        rects.append((x0 + i * s, y0 + j * s, x0 + (i + 1) * s, y0 + (j + 1) * s))
            return np.array(rects, dtype=np.float64)
        black, marker_of_square, bits = self._charuco_layout()
        origins = self._marker_origins()
        for j in range(self.rows):
            for i in range(self.cols):
                if black[j, i]:
                    rects.append((i * s, j * s, (i + 1) * s, (j + 1) * s))
        n_cells = bits.shape[1]
        cell = self.marker_m / n_cells
        for k, (ox, oy) in enumerate(origins):
            for v in range(n_cells):
                for u in range(n_cells):
                    if bits[k, v, u] < 0.5:
                        rects.append((ox + u * cell, oy + v * cell, ox + (u + 1) * cell, oy + (v + 1) * cell))
        return np.array(rects, dtype=np.float64)

    def dark_circles(self) -> np.ndarray:
        """(M, 3) black circles ``cx, cy, radius`` of a circle grid, metres (empty otherwise)."""
        if self.kind is not BoardKind.CIRCLES:
            return np.zeros((0, 3))
        pts = self.points_board
        return np.column_stack([pts[:, 0], pts[:, 1], np.full(len(pts), self.circle_diameter_m / 2)])

    def _charuco_layout(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        key = "layout"
        if key not in self._cache:
            cvb = self.cv_charuco()
            px = 64  # pixels per square: enough to read which squares are black
            img = cvb.generateImage((self.cols * px, self.rows * px), marginSize=0, borderBits=1)
            black = np.zeros((self.rows, self.cols), dtype=bool)
            obj = [np.asarray(c, dtype=np.float64).reshape(4, 3) for c in cvb.getObjPoints()]
            ids = np.asarray(cvb.getIds()).reshape(-1)
            marker_of_square = -np.ones((self.rows, self.cols), dtype=int)
            for k, corners in enumerate(obj):
                c = corners[:, :2].mean(axis=0)
                marker_of_square[int(c[1] // self.pitch_m), int(c[0] // self.pitch_m)] = k
            for j in range(self.rows):
                for i in range(self.cols):
                    if marker_of_square[j, i] < 0:
                        black[j, i] = img[j * px + px // 2, i * px + 1] < 128
            d = self.cv_dictionary()
            n_bits = d.markerSize + 2
            bits = np.stack([
                (cv2.aruco.generateImageMarker(d, int(i), n_bits, borderBits=1) > 127).astype(np.float32) for i in ids
            ])
            self._cache[key] = (black, marker_of_square, bits)
            offset = (self.pitch_m - self.marker_length_m) / 2  # markers sit centred in their squares
            origins = np.zeros((len(obj), 2))
            for j in range(self.rows):
                for i in range(self.cols):
                    k = marker_of_square[j, i]
                    if k >= 0:
                        origins[k] = (i * self.pitch_m + offset, j * self.pitch_m + offset)
            self._cache["origins"] = origins
        return self._cache[key]

    def _marker_origins(self) -> np.ndarray:
        self._charuco_layout()
        return self._cache["origins"]

    # --- files ------------------------------------------------------------------------
    def to_dict(self) -> dict:
        d: dict = {"type": self.kind.value, "cols": self.cols, "rows": self.rows, "spec": self.spec}
        if self.kind is BoardKind.CIRCLES:
            d.update(spacing_m=self.pitch_m, asymmetric=self.asymmetric, diameter_m=self.circle_diameter_m)
        else:
            d["square_m"] = self.pitch_m
        if self.kind is BoardKind.CHARUCO:
            d.update(marker_m=self.marker_m, dictionary=self.dictionary, legacy=self.legacy)
        return d

    def with_legacy(self, legacy: bool) -> Board:
        """The same ChArUco board with the other layout."""
        return Board(self.kind, self.cols, self.rows, self.pitch_m, self.marker_m, self.dictionary,
                     legacy, self.asymmetric, self.diameter_m)


def _parse_grid(text: str, spec: str) -> tuple[int, int]:
    m = _GRID.match(text)
    if m is None:
        raise InputError(f"board {spec!r}: expected COLSxROWS such as 9x6, got {text!r}")
    return int(m.group(1)), int(m.group(2))


@functools.lru_cache(maxsize=64)
def parse_board(spec: str) -> Board:
    """Read a board spec string, or a YAML/JSON board file.

    Parameters
    ----------
    spec : str
        ``chessboard:9x6:25mm``, ``charuco:5x7:40mm:30mm:DICT_5X5_100[:legacy]``,
        ``circles:4x11:20mm[:asym]``, or the path of a ``.yaml``/``.yml``/``.json`` file.

    Returns
    -------
    Board

    Raises
    ------
    InputError
        If the spec is malformed; the message says which part and what was expected.
    FileFormatError
        If a board file cannot be read.
    """
    text = str(spec).strip()
    if text.lower().endswith((".yaml", ".yml", ".json")):
        return load_board_file(Path(text))
    parts = text.split(":")
    kind = parts[0].lower()
    usage = {
        "chessboard": "chessboard:COLSxROWS:SQUARE (inner corners), e.g. chessboard:9x6:25mm",
        "charuco": "charuco:COLSxROWS:SQUARE:MARKER:DICT[:legacy] (squares), e.g. charuco:5x7:40mm:30mm:DICT_5X5_100",
        "circles": "circles:COLSxROWS:SPACING[:asym], e.g. circles:4x11:20mm:asym",
    }
    if kind not in usage:
        raise InputError(
            f"board {text!r}: unknown board type {parts[0]!r}; expected one of: " + "; ".join(usage.values())
        )
    if kind == "chessboard":
        if len(parts) != 3:
            raise InputError(f"board {text!r}: expected {usage[kind]}")
        cols, rows = _parse_grid(parts[1], text)
        return Board(BoardKind.CHESSBOARD, cols, rows, parse_length(parts[2], name=f"board {text!r}: square size"))
    if kind == "charuco":
        if len(parts) not in (5, 6) or (len(parts) == 6 and parts[5].lower() != "legacy"):
            raise InputError(f"board {text!r}: expected {usage[kind]}")
        cols, rows = _parse_grid(parts[1], text)
        return Board(
            BoardKind.CHARUCO, cols, rows,
            parse_length(parts[2], name=f"board {text!r}: square size"),
            marker_m=parse_length(parts[3], name=f"board {text!r}: marker size"),
            dictionary=parts[4], legacy=len(parts) == 6,
        )
    if len(parts) not in (3, 4) or (len(parts) == 4 and parts[3].lower() not in ("asym", "sym")):
        raise InputError(f"board {text!r}: expected {usage[kind]}")
    cols, rows = _parse_grid(parts[1], text)
    return Board(BoardKind.CIRCLES, cols, rows, parse_length(parts[2], name=f"board {text!r}: spacing"),
                 asymmetric=len(parts) == 4 and parts[3].lower() == "asym")


def load_board_file(path: Path) -> Board:
    """Read a board from a small YAML or JSON file (fields as in ``Board.to_dict``).

    Raises
    ------
    InputError
        If the file cannot be read (missing, a folder, larger than 1 MiB).
    FileFormatError
        If it is not valid YAML/JSON (aliases, repeated keys and deep nesting are refused,
        see :mod:`epipolar.core.documents`), or a field is missing or wrong.
    """
    from epipolar.core.checks import describe_value
    from epipolar.core.documents import parse_json, parse_yaml
    from epipolar.core.files import read_text_file

    where = f"board file {str(path)!r}"
    raw = read_text_file(path, "board file", max_bytes=2**20)
    if path.suffix.lower() == ".json":
        try:
            data = parse_json(raw, where)
        except json.JSONDecodeError as exc:
            raise FileFormatError(f"{where}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") \
                from None
    else:
        data = parse_yaml(raw, where)
    if not isinstance(data, dict):
        raise FileFormatError(f"{where}: expected a mapping with 'type', 'cols', 'rows'")
    if "spec" in data and isinstance(data["spec"], str) and "type" not in data:
        return parse_board(data["spec"])
    for key in ("type", "cols", "rows"):
        if key not in data:
            raise FileFormatError(f"{where}: missing field {key!r}")
    if not isinstance(data["type"], str) or data["type"].lower() not in {k.value for k in BoardKind}:
        raise FileFormatError(f"{where}: field 'type' is {describe_value(data['type'])}; expected one of "
                              + ", ".join(k.value for k in BoardKind))
    kind = BoardKind(data["type"].lower())
    for key in ("cols", "rows"):
        value = data[key]
        if not ((isinstance(value, int) and not isinstance(value, bool)) or (isinstance(value, str)
                                                                           and value.strip().isdigit())):
            raise FileFormatError(f"{where}: field {key!r} is {describe_value(value)}; expected a whole number")
    cols, rows = int(data["cols"]), int(data["rows"])

    def optional_length(*keys: str) -> float | None:
        for key in keys:
            if key in data:
                value = data[key]
                if key.endswith("_m"):
                    if isinstance(value, bool) or not isinstance(value, (int, float)):
                        raise FileFormatError(f"{where}: field {key!r} is {describe_value(value)}; expected a "
                                              "number of metres")
                    return float(value)
                if not isinstance(value, str):
                    raise FileFormatError(f"{where}: field {key!r} is {describe_value(value)}; expected a length "
                                          "with a unit such as '25mm'")
                return parse_length(value, name=f"board file {str(path)!r}: {key}")
        return None

    def length(*keys: str) -> float:
        value = optional_length(*keys)
        if value is None:
            raise FileFormatError(f"{where}: missing field {keys[0]!r} (a length with a unit)")
        return value

    if kind is BoardKind.CIRCLES:
        return Board(kind, cols, rows, length("spacing", "spacing_m"), asymmetric=bool(data.get("asymmetric", False)),
                     diameter_m=optional_length("diameter", "diameter_m"))
    square = length("square", "square_m")
    if kind is BoardKind.CHARUCO:
        if "dictionary" not in data:
            raise FileFormatError(f"{where}: missing field 'dictionary'")
        if not isinstance(data["dictionary"], str):
            raise FileFormatError(f"{where}: field 'dictionary' is {describe_value(data['dictionary'])}; expected a "
                                  "name such as DICT_5X5_100")
        return Board(kind, cols, rows, square, marker_m=length("marker", "marker_m"),
                     dictionary=data["dictionary"], legacy=bool(data.get("legacy", False)))
    return Board(kind, cols, rows, square)
