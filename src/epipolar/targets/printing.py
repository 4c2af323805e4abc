"""Printable calibration targets: a board at its exact physical size on one sheet of paper.

A printed target is only as good as its scale. The sheet therefore carries, besides the
pattern, the board's spec string, a description for people, a 100 mm ruler and the
instruction to print at 100 % and measure. Three formats share one layout:

- PDF (reportlab) and SVG: vector shapes, exact at any printer resolution;
- PNG: rasterised at a given dpi with exact area coverage, the dpi stored in the file.

Sheet frame: metres, origin at the top-left corner of the sheet as it is printed (after
turning it to landscape where needed), x to the right, y down. The board is placed with
its x axis to the right and its y axis down the page, so that the printed board matches
the board frame of ``docs/conventions.md``.

Examples
--------
>>> from epipolar.targets.board import parse_board
>>> layout = layout_sheet(parse_board("chessboard:9x6:25mm"), paper=Paper.A4)
>>> layout.landscape, layout.sheet_size_m
(True, (0.297, 0.21))
"""

from __future__ import annotations

import enum
import functools
import io
import math
import operator
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np

from epipolar.core.errors import InputError
from epipolar.core.files import atomic_write_bytes
from epipolar.core.units import format_length
from epipolar.targets.board import Board, BoardKind

__all__ = [
    "layout_sheet", "M_PER_INCH", "MAX_DPI", "MIN_DPI", "MIN_QUIET_ZONE_FRACTION", "Paper", "PT_PER_M",
    "save_board_sheet", "SheetLayout", "SUPPORTED_SUFFIXES",
]


M_PER_INCH = 0.0254

PT_PER_M = 72.0 / M_PER_INCH  # PostScript points: 72 pt = 1 in = 25.4 mm

MIN_DPI = 72

MAX_DPI = 1200  # above this a PNG of a sheet runs into gigabytes and no printer uses the detail

SUPPORTED_SUFFIXES = (".pdf", ".svg", ".png")

# The quiet zone may shrink to this fraction of Board.quiet_zone_m (with a warning) before a
# board is refused: a 9x6 chessboard of 25 mm squares, the classic target, then fits A4.
MIN_QUIET_ZONE_FRACTION = 0.5

# Annotation block (ruler and text), metres.
_TEXT_M = 0.0020  # em size of the text (5.7 pt)

_LINE_PITCH_M = 0.0026

_TEXT_ASCENT_M = 0.0016  # baseline below the top of a text line

_GAP_M = 0.0010  # between the text and the ruler

_RULER_LENGTH_M = 0.100

_RULER_START_M = 0.0015  # room for the "0" label, centred on the first tick

_TICK_WIDTH_M = 0.00012

_TICK_MM_M, _TICK_5MM_M, _TICK_CM_M = 0.0014, 0.0022, 0.0030

_RULER_LABEL_M = 0.0015

_RULER_LABEL_BASELINE_M = _TICK_CM_M + 0.0003 + _RULER_LABEL_M * 0.75

_RULER_THICKNESS_M = _RULER_LABEL_BASELINE_M + 0.0005

_RULER_SPAN_M = _RULER_START_M + _RULER_LENGTH_M + 0.0045  # "10 cm" label after the last tick


class Paper(enum.StrEnum):
    """Paper sizes; ``Paper("A4")`` and ``Paper.parse("Letter")`` ignore case."""

    A4 = "a4"
    A3 = "a3"
    LETTER = "letter"
    LEGAL = "legal"

    @classmethod
    def _missing_(cls, value: object) -> Paper | None:
        if isinstance(value, str):
            key = value.strip().lower()
            for member in cls:
                if member.value == key:
                    return member
        return None

    @classmethod
    def parse(cls, text: str | Paper) -> Paper:
        """The paper named by ``text`` (case-insensitive).

        Raises
        ------
        InputError
            If the name is not a known paper size.
        """
        try:
            return cls(text)
        except ValueError:
            known = ", ".join(p.label for p in cls)
            raise InputError(f"paper: unknown paper size {text!r}; use one of {known}") from None

    @property
    def size_m(self) -> tuple[float, float]:
        """(width, height) in portrait, metres (ISO 216 and ANSI sizes, exact)."""
        return _PAPER_SIZES_M[self]

    @property
    def label(self) -> str:
        return self.value.upper() if self.value.startswith("a") else self.value.capitalize()


_PAPER_SIZES_M = {
    Paper.A4: (0.210, 0.297),
    Paper.A3: (0.297, 0.420),
    Paper.LETTER: (8.5 * M_PER_INCH, 11.0 * M_PER_INCH),
    Paper.LEGAL: (8.5 * M_PER_INCH, 14.0 * M_PER_INCH),
}


@dataclass(frozen=True)
class _Run:
    text: str
    bold: bool
    u_m: float  # start along the line, metres from the block's start


@dataclass(frozen=True)
class _Annotation:
    """Ruler and text in block coordinates: u along the reading direction, v across, down."""

    lines: tuple[tuple[_Run, ...], ...]
    length_m: float  # along u
    thickness_m: float  # along v

    @property
    def ruler_v_m(self) -> float:
        return len(self.lines) * _LINE_PITCH_M + _GAP_M


@functools.cache
def _font_files() -> dict[bool, Path]:
    """Bitstream Vera (shipped with reportlab), regular and bold, registered with reportlab."""
    import reportlab
    from reportlab.pdfbase import pdfmetrics
    from reportlab.pdfbase.ttfonts import TTFont

    folder = Path(reportlab.__file__).parent / "fonts"
    files = {False: folder / "Vera.ttf", True: folder / "VeraBd.ttf"}
    for bold, path in files.items():
        pdfmetrics.registerFont(TTFont(_font_name(bold), str(path)))
    return files


def _font_name(bold: bool) -> str:
    return "EpipolarVera-Bold" if bold else "EpipolarVera"


def _text_width_m(text: str, *, bold: bool = False, size_m: float = _TEXT_M) -> float:
    from reportlab.pdfbase.pdfmetrics import stringWidth

    _font_files()
    return stringWidth(text, _font_name(bold), size_m * PT_PER_M) / PT_PER_M


def _wrap(text: str, width_m: float) -> list[str]:
    """Greedy word wrap to ``width_m`` with the text font's real widths."""
    lines: list[str] = []
    for word in text.split():
        if lines and _text_width_m(lines[-1] + " " + word) <= width_m:
            lines[-1] += " " + word
        else:
            lines.append(word)
    return lines


def _check_phrase(board: Board) -> str:
    size = format_length(board.pitch_m)
    if board.kind is not BoardKind.CIRCLES:
        return f"a square {size}"
    if board.asymmetric:
        return f"the row spacing {size} (circle centre to centre, top to bottom)"
    return f"the circle spacing {size} (centre to centre)"


def _instruction(board: Board) -> str:
    return ("Print at 100 % / actual size (no 'fit to page'), then measure: "
            f"the ruler must be 100 mm and {_check_phrase(board)}")


def _annotation(board: Board, max_length_m: float) -> _Annotation | None:
    """The ruler and text, wrapped to ``max_length_m``; None if the ruler itself does not fit."""
    if max_length_m < _RULER_SPAN_M:
        return None
    spec, describe = board.spec, board.describe()
    space = _text_width_m(" ")
    spec_width = _text_width_m(spec, bold=True)
    lines: list[tuple[_Run, ...]] = []
    if spec_width + 3 * space + _text_width_m(describe) <= max_length_m:
        lines.append((_Run(spec, True, 0.0), _Run(describe, False, spec_width + 3 * space)))
    else:
        lines.append((_Run(spec, True, 0.0),))
        lines += [(_Run(line, False, 0.0),) for line in _wrap(describe, max_length_m)]
    lines += [(_Run(line, False, 0.0),) for line in _wrap(_instruction(board), max_length_m)]
    widths = [run.u_m + _text_width_m(run.text, bold=run.bold) for line in lines for run in line]
    length = max([_RULER_SPAN_M, *widths])
    if length > max_length_m:  # a single word (a long spec) wider than the room
        return None
    thickness = len(lines) * _LINE_PITCH_M + _GAP_M + _RULER_THICKNESS_M
    return _Annotation(tuple(lines), length, thickness)


@dataclass(frozen=True, kw_only=True)
class SheetLayout:
    """Where everything goes on the printed sheet (sheet frame: metres, top-left, y down).

    Attributes
    ----------
    paper : Paper
    landscape : bool
        The sheet is turned so that its long side runs along the board's x axis.
    sheet_size_m : (2,) tuple of float
        (width, height) of the sheet as printed, metres.
    margin_m : float
        Border the printer cannot print on; nothing dark is placed there.
    pattern_origin_m : (2,) tuple of float
        Where the board frame's origin lies on the sheet. A board point ``(x, y)`` lies at
        ``pattern_origin_m + (x, y)``: board x to the right, board y down the page.
    pattern_bbox_m : (4,) tuple of float
        ``x0, y0, x1, y1`` of the printed pattern on the sheet.
    quiet_zone_m : float
        White border kept around the pattern, up to the paper edge and the text, metres.
    annotation_bbox_m : (4,) tuple of float
        ``x0, y0, x1, y1`` of the ruler and text on the sheet.
    annotation_rotated : bool
        The ruler and text run up the page, to the right of the pattern (when that leaves
        more white around the pattern than putting them below it).
    text_lines : tuple of str
        The text printed on the sheet, line by line.
    measurements : tuple of (str, float)
        What to measure on the print and the length it must have, metres.
    warnings : tuple of str
        Things to know before printing, in plain words (e.g. a reduced quiet zone).
    """

    paper: Paper
    landscape: bool
    sheet_size_m: tuple[float, float]
    margin_m: float
    pattern_origin_m: tuple[float, float]
    pattern_bbox_m: tuple[float, float, float, float]
    quiet_zone_m: float
    annotation_bbox_m: tuple[float, float, float, float]
    annotation_rotated: bool
    text_lines: tuple[str, ...]
    measurements: tuple[tuple[str, float], ...]
    warnings: tuple[str, ...] = ()
    _annotation: _Annotation | None = field(default=None, repr=False, compare=False)

    @property
    def orientation(self) -> str:
        return "landscape" if self.landscape else "portrait"

    def sheet_from_board(self, points_board: np.ndarray) -> np.ndarray:
        """(N, 2) sheet coordinates, metres, of (N, 2) or (N, 3) board points (z ignored)."""
        points = np.asarray(points_board, dtype=np.float64)
        return points[..., :2] + np.asarray(self.pattern_origin_m)


@dataclass(frozen=True)
class _Candidate:
    landscape: bool
    rotated: bool
    quiet_zone_m: float
    layout: SheetLayout | None


def _check_board(board: object) -> Board:
    if not isinstance(board, Board):
        raise InputError(f"board: expected a Board (see parse_board), got {type(board).__name__}")
    return board


def _check_margin(margin_m: float) -> float:
    try:
        margin = float(margin_m)
    except (TypeError, ValueError):
        raise InputError(f"margin_m: expected a length in metres, got {margin_m!r}") from None
    if not math.isfinite(margin) or not 0 <= margin <= 0.05:
        raise InputError(f"margin_m: expected 0 to 0.05 m (0 to 50 mm), got {margin_m!r}")
    return margin


def _check_dpi(dpi: int) -> int:
    try:
        if isinstance(dpi, bool):
            raise TypeError
        value = operator.index(dpi)
    except TypeError:
        raise InputError(f"dpi: expected a whole number from {MIN_DPI} to {MAX_DPI}, got {dpi!r}") from None
    if not MIN_DPI <= value <= MAX_DPI:
        raise InputError(f"dpi: expected a whole number from {MIN_DPI} to {MAX_DPI}, got {value}")
    return value


def _quiet_zone_along(room_m: float, margin_m: float) -> float:
    """Largest q with ``max(margin, q) + q <= room``: white on both sides of the pattern
    along one axis, where one side (the sheet edge) may use the unprintable margin."""
    if room_m >= 2 * margin_m:
        return room_m / 2
    return room_m - margin_m


def _measurements(board: Board) -> tuple[tuple[str, float], ...]:
    x0, y0, x1, y1 = (float(v) for v in board.extent_m())
    s = board.pitch_m
    out: list[tuple[str, float]] = [("ruler", _RULER_LENGTH_M)]
    if board.kind is BoardKind.CIRCLES:
        first_to_last = (2 if board.asymmetric else 1) * (board.cols - 1) * s
        out += [("row spacing" if board.asymmetric else "circle spacing", s),
                ("first to last circle centre of a row", first_to_last)]
        return tuple(out)
    n_cols, n_rows = round((x1 - x0) / s), round((y1 - y0) / s)
    out.append(("one square", s))
    if board.kind is BoardKind.CHARUCO:
        out.append(("one marker (black border included)", board.marker_length_m))
    out += [(f"pattern width ({n_cols} squares)", x1 - x0), (f"pattern height ({n_rows} squares)", y1 - y0)]
    return tuple(out)


def _candidates(board: Board, paper: Paper, margin_m: float) -> list[_Candidate]:
    """Every orientation and annotation placement, with the quiet zone each leaves."""
    x0, y0, x1, y1 = (float(v) for v in board.extent_m())
    pw, ph = x1 - x0, y1 - y0
    wanted = board.quiet_zone_m
    out = []
    for landscape in (False, True):
        short, long_ = paper.size_m
        sw, sh = (long_, short) if landscape else (short, long_)
        if pw > sw - 2 * margin_m or ph > sh - 2 * margin_m:
            out += [_Candidate(landscape, rotated, -math.inf, None) for rotated in (False, True)]
            continue
        for rotated in (False, True):
            block = _annotation(board, (sh if rotated else sw) - 2 * margin_m)
            if block is None:
                out.append(_Candidate(landscape, rotated, -math.inf, None))
                continue
            # across: the pattern centred between the paper edges; along: edge, pattern,
            # quiet zone, annotation, margin
            across_room, along_room = (sh - ph, sw - pw) if rotated else (sw - pw, sh - ph)
            along = along_room - block.thickness_m - margin_m
            q = min(wanted, across_room / 2, _quiet_zone_along(along, margin_m))
            if q <= 0:
                out.append(_Candidate(landscape, rotated, q, None))
                continue
            lead = max(margin_m, q) + (along - max(margin_m, q) - q) / 2  # spread the spare room
            if rotated:
                px0, py0 = lead, across_room / 2
                ax0 = px0 + pw + q
                ay1 = min(sh - margin_m, max(margin_m + block.length_m, py0 + ph))
                ann = (ax0, ay1 - block.length_m, ax0 + block.thickness_m, ay1)
            else:
                px0, py0 = across_room / 2, lead
                ax0 = min(sw - margin_m - block.length_m, max(margin_m, px0))
                ay0 = py0 + ph + q
                ann = (ax0, ay0, ax0 + block.length_m, ay0 + block.thickness_m)
            warnings = []
            if q < wanted - 1e-9:
                warnings.append(
                    f"the white border around the pattern is {_mm(q)} mm, less than the {_mm(wanted)} mm "
                    "detectors like: lay the print on a white surface, or use a larger paper"
                )
            text_lines = tuple(" ".join(run.text for run in line) for line in block.lines)
            layout = SheetLayout(
                paper=paper, landscape=landscape, sheet_size_m=(sw, sh), margin_m=margin_m,
                pattern_origin_m=(px0 - x0, py0 - y0), pattern_bbox_m=(px0, py0, px0 + pw, py0 + ph),
                quiet_zone_m=q, annotation_bbox_m=ann, annotation_rotated=rotated, text_lines=text_lines,
                measurements=_measurements(board), warnings=tuple(warnings), _annotation=block,
            )
            out.append(_Candidate(landscape, rotated, q, layout))
    return out


def _best(board: Board, paper: Paper, margin_m: float) -> SheetLayout | None:
    """The layout with the widest quiet zone (portrait, then text below, on ties)."""
    floor = MIN_QUIET_ZONE_FRACTION * board.quiet_zone_m - 1e-12
    fitting = [c for c in _candidates(board, paper, margin_m) if c.layout is not None and c.quiet_zone_m >= floor]
    if not fitting:
        return None
    best = max(c.quiet_zone_m for c in fitting)
    return next(c.layout for c in fitting if c.quiet_zone_m >= best - 1e-9)


def _mm(metres: float) -> str:
    return f"{metres * 1000:.1f}".rstrip("0").rstrip(".")


def _scaled(board: Board, pitch_m: float) -> Board:
    k = pitch_m / board.pitch_m
    return replace(
        board, pitch_m=pitch_m,
        marker_m=None if board.marker_m is None else board.marker_m * k,
        diameter_m=None if board.diameter_m is None else board.diameter_m * k,
    )


def _largest_pitch(board: Board, paper: Paper, margin_m: float) -> float | None:
    """Largest square side (or spacing), in whole millimetres (0.1 mm below 2 mm), that fits."""
    lo, hi = 1e-4, board.pitch_m
    if _best(_scaled(board, lo), paper, margin_m) is None:
        return None
    for _ in range(40):  # bisection: fitting is monotone in the pitch
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _best(_scaled(board, mid), paper, margin_m) is not None else (lo, mid)
    step = 1e-3 if lo >= 2e-3 else 1e-4
    rounded = math.floor(lo / step + 1e-9) * step
    return rounded if rounded > 0 else None


def _refusal(board: Board, paper: Paper, margin_m: float) -> str:
    x0, y0, x1, y1 = (float(v) for v in board.extent_m())
    pw, ph = x1 - x0, y1 - y0
    short, long_ = paper.size_m
    printable = f"{_mm(short - 2 * margin_m)} x {_mm(long_ - 2 * margin_m)} mm"
    what = "spacing" if board.kind is BoardKind.CIRCLES else "square"
    head = (f"board {board.spec}: the pattern is {_mm(pw)} x {_mm(ph)} mm and does not fit "
            f"{paper.label} ({_mm(short)} x {_mm(long_)} mm) in either orientation")
    if max(pw, ph) > long_ - 2 * margin_m or min(pw, ph) > short - 2 * margin_m:
        reason = f": the printable area within {_mm(margin_m)} mm margins is {printable}"
    else:
        reason = (f" with a white border of at least {_mm(MIN_QUIET_ZONE_FRACTION * board.quiet_zone_m)} mm "
                  f"(detectors like {_mm(board.quiet_zone_m)} mm) and room for the 100 mm ruler and the text, "
                  f"within {_mm(margin_m)} mm margins")
    advice = []
    largest = _largest_pitch(board, paper, margin_m)
    if largest is not None:
        scaled = "" if board.marker_m is None else f" (marker {_mm(board.marker_m * largest / board.pitch_m)} mm)"
        advice.append(f"the largest {what} that fits {paper.label} is {_mm(largest)} mm{scaled}")
    bigger = [p for p in sorted(Paper, key=lambda p: p.size_m[0] * p.size_m[1])
              if p is not paper and _best(board, p, margin_m) is not None]
    if bigger:
        advice.append(f"or print it on {bigger[0].label}")
    if not advice:
        advice.append("no paper size here fits it: use fewer or smaller squares")
    return f"{head}{reason}; " + ", ".join(advice)


def layout_sheet(board: Board, *, paper: Paper | str = Paper.A4, margin_m: float = 0.01) -> SheetLayout:
    """Place a board at its exact size on one sheet, with its ruler and instructions.

    Chooses landscape when only landscape fits or it leaves a wider white border around
    the pattern, and puts the ruler and text below the pattern or, rotated, beside it.

    Parameters
    ----------
    board : Board
    paper : Paper or str
        Paper size (``"A4"``, ``"letter"``, ... case-insensitive).
    margin_m : float
        Border of the sheet the printer cannot print on, metres. The white border the
        detectors need (``board.quiet_zone_m``; down to half of it, with a warning) may
        extend into it, since unprinted paper is white.

    Returns
    -------
    SheetLayout

    Raises
    ------
    InputError
        If the board does not fit the paper in either orientation; the message gives the
        sizes in millimetres, the largest square (or spacing) that fits this paper and a
        paper it fits on. Also for an unknown paper or a margin outside 0 to 50 mm.
    """
    board = _check_board(board)
    paper = Paper.parse(paper)
    margin_m = _check_margin(margin_m)
    layout = _best(board, paper, margin_m)
    if layout is None:
        raise InputError(_refusal(board, paper, margin_m))
    return layout


@dataclass(frozen=True)
class _Text:
    x_m: float  # anchor on the baseline, sheet frame
    y_m: float
    size_m: float
    text: str
    bold: bool = False
    rotated: bool = False  # reads up the page (turned 90° counter-clockwise)
    centred: bool = False


@dataclass(frozen=True)
class _Items:
    pattern_rects: np.ndarray  # (M, 4) x0, y0, x1, y1, sheet frame, metres
    pattern_circles: np.ndarray  # (K, 3) cx, cy, r
    ruler_rects: np.ndarray  # (101 ticks + baseline, 4)
    texts: tuple[_Text, ...]


def _items(board: Board, layout: SheetLayout) -> _Items:
    ox, oy = layout.pattern_origin_m
    rects = np.asarray(board.dark_rectangles(), dtype=np.float64).reshape(-1, 4) + [ox, oy, ox, oy]
    circles = np.asarray(board.dark_circles(), dtype=np.float64).reshape(-1, 3) + [ox, oy, 0.0]
    block = layout._annotation
    assert block is not None  # a layout always carries its annotation block here
    ax0, ay0, ax1, ay1 = layout.annotation_bbox_m
    rotated = layout.annotation_rotated

    def rect(u0: float, v0: float, u1: float, v1: float) -> tuple[float, float, float, float]:
        if rotated:  # block u runs up the page from its bottom edge, v to the right
            return (ax0 + v0, ay1 - u1, ax0 + v1, ay1 - u0)
        return (ax0 + u0, ay0 + v0, ax0 + u1, ay0 + v1)

    def point(u: float, v: float) -> tuple[float, float]:
        return (ax0 + v, ay1 - u) if rotated else (ax0 + u, ay0 + v)

    texts = []
    for k, line in enumerate(block.lines):
        for run in line:
            x, y = point(run.u_m, _TEXT_ASCENT_M + k * _LINE_PITCH_M)
            texts.append(_Text(x, y, _TEXT_M, run.text, bold=run.bold, rotated=rotated))
    v = block.ruler_v_m
    half = _TICK_WIDTH_M / 2
    ticks = [rect(_RULER_START_M - half, v, _RULER_START_M + _RULER_LENGTH_M + half, v + _TICK_WIDTH_M)]
    for mm in range(101):
        u = _RULER_START_M + mm * 1e-3
        length = _TICK_CM_M if mm % 10 == 0 else _TICK_5MM_M if mm % 5 == 0 else _TICK_MM_M
        ticks.append(rect(u - half, v, u + half, v + length))
        if mm % 10 == 0:
            x, y = point(u, v + _RULER_LABEL_BASELINE_M)
            label = "10 cm" if mm == 100 else str(mm // 10)
            if mm == 100:  # keep "10" centred on its tick, " cm" after it
                x, y = point(u - _text_width_m("10", size_m=_RULER_LABEL_M) / 2, v + _RULER_LABEL_BASELINE_M)
            texts.append(_Text(x, y, _RULER_LABEL_M, label, rotated=rotated, centred=mm != 100))
    return _Items(rects, circles, np.array(ticks), tuple(texts))


def _pdf_bytes(board: Board, layout: SheetLayout, items: _Items) -> bytes:
    from reportlab.pdfgen import canvas

    _font_files()
    width_m, height_m = layout.sheet_size_m
    k = PT_PER_M
    height_pt = height_m * k
    buffer = io.BytesIO()
    pdf = canvas.Canvas(buffer, pagesize=(width_m * k, height_pt), pageCompression=0, invariant=1)
    pdf.setTitle(f"Calibration target {board.spec}")
    pdf.setSubject(board.describe())
    pdf.setCreator("epipolar")
    pdf.setFillGray(0.0)
    for rects in (items.pattern_rects, items.ruler_rects):
        if len(rects):
            path = pdf.beginPath()  # one path: abutting cells fill as one shape, without seams
            for x0, y0, x1, y1 in rects:  # PDF y points up from the bottom of the page
                path.rect(x0 * k, height_pt - y1 * k, (x1 - x0) * k, (y1 - y0) * k)
            pdf.drawPath(path, stroke=0, fill=1)
    if len(items.pattern_circles):
        path = pdf.beginPath()
        for cx, cy, r in items.pattern_circles:
            path.circle(cx * k, height_pt - cy * k, r * k)
        pdf.drawPath(path, stroke=0, fill=1)
    for t in items.texts:
        pdf.saveState()
        pdf.setFont(_font_name(t.bold), t.size_m * k)
        pdf.translate(t.x_m * k, height_pt - t.y_m * k)
        if t.rotated:
            pdf.rotate(90)
        (pdf.drawCentredString if t.centred else pdf.drawString)(0, 0, t.text)
        pdf.restoreState()
    pdf.showPage()
    pdf.save()
    return buffer.getvalue()


def _svg_number(metres: float) -> str:
    text = f"{metres * 1000:.4f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def _svg_bytes(board: Board, layout: SheetLayout, items: _Items) -> bytes:
    n = _svg_number
    width_m, height_m = layout.sheet_size_m
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<svg xmlns="http://www.w3.org/2000/svg" version="1.1" width="{n(width_m)}mm" height="{n(height_m)}mm" '
        f'viewBox="0 0 {n(width_m)} {n(height_m)}">',
        f"<title>{escape('Calibration target ' + board.spec)}</title>",
        f"<desc>{escape(board.describe())}; units: mm; print at 100 %</desc>",
        f'<rect id="sheet" x="0" y="0" width="{n(width_m)}" height="{n(height_m)}" fill="#fff"/>',
        '<g id="pattern" fill="#000" stroke="none">',
    ]
    out += [f'<rect x="{n(x0)}" y="{n(y0)}" width="{n(x1 - x0)}" height="{n(y1 - y0)}"/>'
            for x0, y0, x1, y1 in items.pattern_rects]
    out += [f'<circle cx="{n(cx)}" cy="{n(cy)}" r="{n(r)}"/>' for cx, cy, r in items.pattern_circles]
    out.append("</g>")
    out.append('<g id="ruler" fill="#000" stroke="none">')
    out += [f'<rect x="{n(x0)}" y="{n(y0)}" width="{n(x1 - x0)}" height="{n(y1 - y0)}"/>'
            for x0, y0, x1, y1 in items.ruler_rects]
    out.append("</g>")
    out.append('<g id="text" fill="#000" font-family="Bitstream Vera Sans, DejaVu Sans, Verdana, sans-serif">')
    for t in items.texts:
        attrs = f'x="{n(t.x_m)}" y="{n(t.y_m)}" font-size="{n(t.size_m)}"'
        if t.bold:
            attrs += ' font-weight="bold"'
        if t.centred:
            attrs += ' text-anchor="middle"'
        if t.rotated:
            attrs += f' transform="rotate(-90 {n(t.x_m)} {n(t.y_m)})"'
        out.append(f"<text {attrs} xml:space=\"preserve\">{escape(t.text)}</text>")
    out += ["</g>", "</svg>", ""]
    return "\n".join(out).encode("utf-8")


def _coverage_1d(a_px: float, b_px: float, n: int) -> tuple[int, np.ndarray]:
    """First pixel and the fraction of each pixel ``[i, i+1)`` covered by ``[a, b]`` (edge coordinates)."""
    i0 = max(0, math.floor(a_px))
    i1 = min(n, math.ceil(b_px))
    if i1 <= i0:
        return i0, np.zeros(0, dtype=np.float32)
    edges = np.arange(i0, i1 + 1, dtype=np.float64)
    cover = np.clip(np.minimum(edges[1:], b_px) - np.maximum(edges[:-1], a_px), 0.0, 1.0)
    return i0, cover.astype(np.float32)


def _darken(image: np.ndarray, row0: int, col0: int, coverage: np.ndarray) -> None:
    """Subtract ``coverage`` (0..1) of black from a region of a uint8 image; exact for disjoint shapes."""
    if coverage.size == 0:
        return
    rows, cols = coverage.shape
    region = image[row0 : row0 + rows, col0 : col0 + cols]
    region[...] = np.clip(np.rint(region.astype(np.float32) - 255.0 * coverage), 0, 255).astype(np.uint8)


def _png_bytes(board: Board, layout: SheetLayout, items: _Items, dpi: int) -> bytes:
    from PIL import Image, ImageDraw, ImageFont, PngImagePlugin

    px_per_m = dpi / M_PER_INCH
    width_m, height_m = layout.sheet_size_m
    width_px, height_px = round(width_m * px_per_m), round(height_m * px_per_m)
    image = np.full((height_px, width_px), 255, dtype=np.uint8)
    # Pixel i covers [i, i+1) in these edge coordinates (its centre is i in conventions.md).
    for x0, y0, x1, y1 in np.concatenate([items.pattern_rects, items.ruler_rects]):
        c0, cx = _coverage_1d(x0 * px_per_m, x1 * px_per_m, width_px)
        r0, cy = _coverage_1d(y0 * px_per_m, y1 * px_per_m, height_px)
        _darken(image, r0, c0, np.outer(cy, cx))
    for cx_m, cy_m, r_m in items.pattern_circles:
        cx, cy, r = cx_m * px_per_m, cy_m * px_per_m, r_m * px_per_m
        c0, c1 = max(0, math.floor(cx - r - 1)), min(width_px, math.ceil(cx + r + 1))
        r0, r1 = max(0, math.floor(cy - r - 1)), min(height_px, math.ceil(cy + r + 1))
        yy, xx = np.mgrid[r0:r1, c0:c1]
        distance = np.hypot(xx + 0.5 - cx, yy + 0.5 - cy)
        _darken(image, r0, c0, np.clip(r - distance + 0.5, 0.0, 1.0).astype(np.float32))
    sheet = Image.fromarray(image)
    draw = ImageDraw.Draw(sheet)
    files = _font_files()
    for t in items.texts:
        font = ImageFont.truetype(str(files[t.bold]), size=max(1.0, t.size_m * px_per_m))
        x, y = t.x_m * px_per_m, t.y_m * px_per_m
        anchor = "ms" if t.centred else "ls"
        if not t.rotated:
            draw.text((x, y), t.text, font=font, fill=0, anchor=anchor)
            continue
        left, top, right, bottom = font.getbbox(t.text, anchor=anchor)
        stamp = Image.new("L", (max(1, math.ceil(right - left)), max(1, math.ceil(bottom - top))), 255)
        ImageDraw.Draw(stamp).text((-left, -top), t.text, font=font, fill=0, anchor=anchor)
        stamp = stamp.transpose(Image.Transpose.ROTATE_90)  # counter-clockwise: reads up the page
        # the anchor (-left, -top) of the unrotated stamp of width w lands at (-top, w + left)
        w = math.ceil(right - left)
        corner = (round(x + top), round(y - (w + left)))
        region = (corner[0], corner[1], corner[0] + stamp.width, corner[1] + stamp.height)
        sheet.paste(Image.fromarray(np.minimum(np.asarray(sheet.crop(region)), np.asarray(stamp))), region[:2])
    info = PngImagePlugin.PngInfo()
    info.add_text("Title", f"Calibration target {board.spec}")
    info.add_text("Description", f"{board.describe()}; {dpi} dpi; print at 100 %")
    info.add_text("Software", "epipolar")
    buffer = io.BytesIO()
    sheet.save(buffer, format="PNG", dpi=(dpi, dpi), pnginfo=info)
    return buffer.getvalue()


def save_board_sheet(board: Board, path: str | os.PathLike, *, paper: Paper | str = Paper.A4,
                     dpi: int = 300) -> SheetLayout:
    """Write a printable sheet with the board at its exact size: PDF, SVG or PNG.

    Parameters
    ----------
    board : Board
    path : str or path-like
        Output file; its suffix picks the format: ``.pdf`` (vector, reportlab), ``.svg``
        (vector, sizes in mm) or ``.png`` (raster at ``dpi``, the dpi stored in the file).
        Written atomically: a temporary file beside it, then renamed.
    paper : Paper or str
        Paper size, case-insensitive.
    dpi : int
        PNG resolution, dots per inch, 72 to 1200 (checked for every format). A square of
        side ``s`` metres is ``s / 0.0254 * dpi`` pixels wide.

    Returns
    -------
    SheetLayout
        Where the pattern went and what to measure after printing.

    Raises
    ------
    InputError
        If the suffix is not one of ``.pdf``, ``.svg``, ``.png``; if ``dpi`` is out of
        range; if the board does not fit the paper (see :func:`layout_sheet`); if the file
        cannot be written.
    """
    board = _check_board(board)
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SUPPORTED_SUFFIXES:
        raise InputError(
            f"output {str(path)!r}: unsupported file type {path.suffix or '(no suffix)'!r}; "
            f"use one of {', '.join(SUPPORTED_SUFFIXES)}"
        )
    dpi = _check_dpi(dpi)
    layout = layout_sheet(board, paper=paper)
    items = _items(board, layout)
    if suffix == ".pdf":
        data = _pdf_bytes(board, layout, items)
    elif suffix == ".svg":
        data = _svg_bytes(board, layout, items)
    else:
        data = _png_bytes(board, layout, items, dpi)
    atomic_write_bytes(path, data)
    return layout
