"""Printed targets: exact physical size in PDF, SVG and PNG; the layout; the CLI."""

from __future__ import annotations

import re
import shlex
import xml.etree.ElementTree as ET

import cv2
import numpy as np
import pytest
from numpy.testing import assert_allclose
from PIL import Image

from epipolar.cli import main
from epipolar.core.errors import InputError
from epipolar.targets.board import parse_board
from epipolar.targets.printing import (
    MAX_DPI,
    MIN_DPI,
    MIN_QUIET_ZONE_FRACTION,
    PT_PER_M,
    Paper,
    layout_sheet,
    save_board_sheet,
)

SVG = "{http://www.w3.org/2000/svg}"
CHESS = "chessboard:9x6:25mm"
CHARUCO = "charuco:5x7:25mm:18mm:DICT_5X5_100"
ASYM = "circles:4x11:20mm:asym"
SYM = "circles:7x5:20mm"


def _sheet_rects(layout, board) -> np.ndarray:
    """The board's dark rectangles where they must land on the sheet, metres."""
    ox, oy = layout.pattern_origin_m
    return board.dark_rectangles() + [ox, oy, ox, oy]


def _centres_px(layout, points_board, dpi) -> np.ndarray:
    """Sheet positions of board points as pixel coordinates (pixel centres at integers)."""
    return layout.sheet_from_board(points_board) * dpi / 0.0254 - 0.5


# --- paper ------------------------------------------------------------------------------
def test_paper_sizes_are_exact_and_names_ignore_case():
    assert_allclose(Paper.A4.size_m, (0.210, 0.297), rtol=0, atol=1e-12)
    assert_allclose(Paper.A3.size_m, (0.297, 0.420), rtol=0, atol=1e-12)
    assert_allclose(Paper.LETTER.size_m, (0.2159, 0.2794), rtol=0, atol=1e-12)  # 8.5 x 11 in
    assert_allclose(Paper.LEGAL.size_m, (0.2159, 0.3556), rtol=0, atol=1e-12)  # 8.5 x 14 in
    assert Paper("A4") is Paper.A4
    assert Paper.parse(" Letter ") is Paper.LETTER
    with pytest.raises(InputError, match=r"unknown paper size 'B5'; use one of A4, A3, Letter, Legal"):
        Paper.parse("B5")


# --- layout ---------------------------------------------------------------------------
FITTING = [(spec, paper) for spec in (CHESS, CHARUCO, ASYM, SYM, "chessboard:6x4:20mm", "chessboard:8x4:20mm")
           for paper in Paper if (spec, paper) != (CHESS, Paper.LETTER)]  # that one is refused, below


@pytest.mark.parametrize("spec, paper", FITTING)
def test_layout_keeps_pattern_printable_and_white_around_it(spec, paper):
    board = parse_board(spec)
    layout = layout_sheet(board, paper=paper)
    w, h = layout.sheet_size_m
    m = layout.margin_m
    x0, y0, x1, y1 = layout.pattern_bbox_m
    q = layout.quiet_zone_m
    eps = 1e-9
    assert (x0 >= m - eps and y0 >= m - eps and x1 <= w - m + eps and y1 <= h - m + eps), "pattern in the margin"
    assert min(x0, y0, w - x1, h - y1) >= q - eps, "quiet zone cut by the paper edge"
    assert q >= MIN_QUIET_ZONE_FRACTION * board.quiet_zone_m - eps
    ax0, ay0, ax1, ay1 = layout.annotation_bbox_m
    assert ax0 >= m - eps and ay0 >= m - eps and ax1 <= w - m + eps and ay1 <= h - m + eps
    gap = max(ax0 - x1, x0 - ax1, ay0 - y1, y0 - ay1)  # separation of the two boxes
    assert gap >= q - eps, "text inside the quiet zone"
    # the pattern is where the board frame says: origin + extent
    ex0, ey0, ex1, ey1 = board.extent_m()
    assert_allclose(layout.pattern_bbox_m, np.add(layout.pattern_origin_m * 2, (ex0, ey0, ex1, ey1)),
                    rtol=0, atol=1e-12)
    assert (layout.landscape and w > h) or (not layout.landscape and w < h)
    assert bool(layout.warnings) == (q < board.quiet_zone_m - eps)


def test_layout_turns_to_landscape_when_only_landscape_fits():
    # 10 x 7 squares of 25 mm = 250 x 175 mm: wider than A4 portrait (210 mm)
    layout = layout_sheet(parse_board(CHESS), paper="A4")
    assert layout.landscape and layout.orientation == "landscape"
    assert layout.sheet_size_m == (0.297, 0.210)
    # 297 - 250 mm leaves 47 mm across: 10 mm margin, the text column and two white borders
    assert 0.0125 <= layout.quiet_zone_m < 0.025
    assert "white border around the pattern is 12.9 mm" in layout.warnings[0]
    assert layout.text_lines[-1] == (
        "Print at 100 % / actual size (no 'fit to page'), then measure: the ruler must be 100 mm and a square 25mm"
    )


def test_layout_turns_to_landscape_when_it_fits_better():
    # 9 x 5 squares of 20 mm = 180 x 100 mm: fits A4 portrait with (210 - 180) / 2 = 15 mm of
    # white beside it, landscape gives the full 20 mm the board asks for
    layout = layout_sheet(parse_board("chessboard:8x4:20mm"), paper=Paper.A4)
    assert layout.landscape
    assert_allclose(layout.quiet_zone_m, 0.020, rtol=0, atol=1e-12)
    assert layout.warnings == ()


def test_layout_stays_portrait_when_portrait_is_as_good():
    layout = layout_sheet(parse_board("chessboard:6x4:20mm"), paper=Paper.A4)
    assert not layout.landscape and layout.sheet_size_m == (0.210, 0.297)
    assert not layout.annotation_rotated
    assert_allclose(layout.quiet_zone_m, 0.020, rtol=0, atol=1e-12)


def test_too_big_board_is_refused_with_sizes_and_what_would_fit():
    spec = "charuco:5x7:40mm:30mm:DICT_5X5_100"  # 200 x 280 mm
    with pytest.raises(InputError, match=(
        r"the pattern is 200 x 280 mm and does not fit A4 \(210 x 297 mm\) in either orientation: "
        r"the printable area within 10 mm margins is 190 x 277 mm; "
        r"the largest square that fits A4 is 34 mm \(marker 25.5 mm\), or print it on A3"
    )):
        layout_sheet(parse_board(spec), paper=Paper.A4)
    # the advice is right: 34 mm squares (markers scaled alike) fit, 35 mm do not
    layout_sheet(parse_board("charuco:5x7:34mm:25.5mm:DICT_5X5_100"), paper=Paper.A4)
    with pytest.raises(InputError, match="does not fit A4"):
        layout_sheet(parse_board("charuco:5x7:35mm:26.25mm:DICT_5X5_100"), paper=Paper.A4)
    layout_sheet(parse_board(spec), paper=Paper.A3)


def test_board_without_room_for_its_white_border_is_refused():
    # 250 x 175 mm fits Letter landscape (279.4 x 215.9 mm) only with less than half a square of white
    with pytest.raises(InputError, match=(
        r"250 x 175 mm and does not fit Letter \(215.9 x 279.4 mm\) in either orientation with a white "
        r"border of at least 12.5 mm \(detectors like 25 mm\).*largest square that fits Letter is 24 mm, "
        r"or print it on A4"
    )):
        layout_sheet(parse_board(CHESS), paper=Paper.LETTER)
    with pytest.raises(InputError, match=r"largest spacing that fits A4 is \d+ mm"):
        layout_sheet(parse_board("circles:4x11:30mm:asym"), paper=Paper.A4)


def test_layout_checks_its_arguments():
    with pytest.raises(InputError, match=r"margin_m: expected 0 to 0.05 m .* got -0.01"):
        layout_sheet(parse_board(CHESS), margin_m=-0.01)
    with pytest.raises(InputError, match=r"margin_m: expected a length in metres, got '1cm'"):
        layout_sheet(parse_board(CHESS), margin_m="1cm")
    with pytest.raises(InputError, match=r"board: expected a Board \(see parse_board\), got str"):
        layout_sheet(CHESS)


# --- PDF ------------------------------------------------------------------------------
_RE = re.compile(rb"(-?[\d.]+) (-?[\d.]+) (-?[\d.]+) (-?[\d.]+) re\b")


def test_pdf_page_is_the_paper_and_squares_are_exact(tmp_path):
    # 9 x 6 squares: an even number of rows, so a page upside down would not match
    board = parse_board("chessboard:8x5:25mm")
    path = tmp_path / "board.pdf"
    layout = save_board_sheet(board, path, paper=Paper.A4)
    data = path.read_bytes()
    media = re.search(rb"/MediaBox \[ *([\d.]+) ([\d.]+) ([\d.]+) ([\d.]+) *\]", data)
    # landscape A4: 297 x 210 mm in points (72 pt = 25.4 mm)
    assert_allclose([float(v) for v in media.groups()], [0, 0, 297 / 25.4 * 72, 210 / 25.4 * 72], rtol=0, atol=1e-3)
    assert b"/Title (Calibration target chessboard:8x5:25mm)" in data
    rects = np.array([[float(v) for v in m.groups()] for m in _RE.finditer(data)])
    square_pt = 0.025 * PT_PER_M  # 70.866 pt
    squares = rects[np.isclose(rects[:, 2], square_pt, atol=1e-3) & np.isclose(rects[:, 3], square_pt, atol=1e-3)]
    assert len(squares) == 27  # half of the 9 x 6 squares
    # each square where the layout puts it, with PDF's y axis pointing up from the page bottom
    height_pt = layout.sheet_size_m[1] * PT_PER_M
    expected = _sheet_rects(layout, board) * PT_PER_M
    expected_pdf = np.column_stack([expected[:, 0], height_pt - expected[:, 3]])
    order = np.lexsort((squares[:, 0], squares[:, 1]))
    order_expected = np.lexsort((expected_pdf[:, 0], expected_pdf[:, 1]))
    # reportlab writes 7 significant digits: 1e-3 pt = 0.35 um
    assert_allclose(squares[order, :2], expected_pdf[order_expected], rtol=0, atol=1e-3)
    # the black square diagonally outside the first inner corner is at the top left
    x0, y0 = layout.pattern_bbox_m[:2]
    top_left = [x0 * PT_PER_M, height_pt - (y0 + 0.025) * PT_PER_M]
    assert np.abs(squares[:, :2] - top_left).max(axis=1).min() < 1e-3
    # the ruler: 101 ticks whose centres span 100 mm
    ticks = rects[np.isclose(rects[:, 3], 0.00012 * PT_PER_M, atol=1e-3)]  # rotated ruler: ticks are flat
    assert len(ticks) == 101
    centres = ticks[:, 1] + ticks[:, 3] / 2
    assert_allclose(np.ptp(centres), 0.1 * PT_PER_M, rtol=0, atol=2e-3)


# --- SVG ------------------------------------------------------------------------------
def _rects(group) -> np.ndarray:
    return np.array([[float(r.get(k)) for k in ("x", "y", "width", "height")] for r in group.iter(f"{SVG}rect")])


def test_svg_is_the_paper_in_mm_and_squares_are_exact(tmp_path):
    board = parse_board(CHARUCO)
    path = tmp_path / "board.svg"
    layout = save_board_sheet(board, path, paper="a4")
    root = ET.parse(path).getroot()
    assert (root.get("width"), root.get("height"), root.get("viewBox")) == ("210mm", "297mm", "0 0 210 297")
    pattern = _rects(root.find(f".//{SVG}g[@id='pattern']"))
    expected = _sheet_rects(layout, board) * 1000  # mm
    assert len(pattern) == len(expected)
    assert_allclose(pattern, np.column_stack([expected[:, :2], expected[:, 2:] - expected[:, :2]]),
                    rtol=0, atol=1e-4)
    squares = pattern[np.isclose(pattern[:, 2], 25.0, atol=1e-4)]
    # the black squares of a 5 x 7 ChArUco board: those without a marker
    assert len(squares) == board.cols * board.rows - len(board.cv_charuco().getIds()) == 18
    assert_allclose(squares[:, 3], 25.0, rtol=0, atol=1e-4)
    ruler = _rects(root.find(f".//{SVG}g[@id='ruler']"))
    ticks = ruler[np.isclose(ruler[:, 2], 0.12, atol=1e-4)]  # ruler below the board: ticks stand up
    assert len(ticks) == 101
    assert_allclose(np.ptp(ticks[:, 0] + ticks[:, 2] / 2), 100.0, rtol=0, atol=1e-3)
    text = " ".join(t.text for t in root.iter(f"{SVG}text"))
    assert CHARUCO in text and "the ruler must be 100 mm and a square 25mm" in text


def test_svg_circles_sit_on_the_board_points(tmp_path):
    board = parse_board(ASYM)
    layout = save_board_sheet(board, tmp_path / "c.svg", paper=Paper.A4)
    root = ET.parse(tmp_path / "c.svg").getroot()
    circles = np.array([[float(c.get(k)) for k in ("cx", "cy", "r")] for c in root.iter(f"{SVG}circle")])
    assert_allclose(circles[:, :2], layout.sheet_from_board(board.points_board) * 1000, rtol=0, atol=1e-4)
    assert_allclose(circles[:, 2], board.circle_diameter_m / 2 * 1000, rtol=0, atol=1e-4)
    text = " ".join(t.text for t in root.iter(f"{SVG}text"))
    assert "the row spacing 20mm" in text


# --- PNG ------------------------------------------------------------------------------
def test_png_has_the_sheet_size_at_its_dpi_and_says_so(tmp_path):
    path = tmp_path / "board.png"
    layout = save_board_sheet(parse_board(CHESS), path, paper=Paper.A4, dpi=300)
    with Image.open(path) as image:
        assert image.size == (3508, 2480)  # 297 x 210 mm at 300 dpi, landscape
        # PNG stores pixels per metre as an integer: 11811 px/m reads back as 299.9994 dpi
        assert_allclose(image.info["dpi"], (300, 300), rtol=0, atol=0.01)
        assert "chessboard:9x6:25mm" in image.info["Title"]
    assert layout.landscape


def _gray(path) -> np.ndarray:
    with Image.open(path) as image:
        return np.asarray(image.convert("L"))


def test_png_chessboard_is_found_at_the_exact_scale(tmp_path):
    board, dpi = parse_board(CHESS), 100
    path = tmp_path / "board.png"
    layout = save_board_sheet(board, path, dpi=dpi)
    # a little blur, as any camera has: cornerSubPix on 1-px edges has a pixel-locking bias
    # of up to 0.08 px, with sigma = 1 px it is below 0.04 px
    gray = cv2.GaussianBlur(_gray(path), (0, 0), 1.0)
    found, corners = cv2.findChessboardCorners(gray, board.pattern_size)
    assert found
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
    corners = cv2.cornerSubPix(gray, corners, (7, 7), (-1, -1), criteria).reshape(board.rows, board.cols, 2)
    neighbours = np.concatenate([
        np.linalg.norm(np.diff(corners, axis=1), axis=2).ravel(),
        np.linalg.norm(np.diff(corners, axis=0), axis=2).ravel(),
    ])
    # 25 mm at 100 dpi = 98.43 px; a wrong scale (96 dpi, points for pixels) is off by > 3 px
    assert_allclose(np.median(neighbours), 0.025 / 0.0254 * dpi, rtol=0, atol=0.5)
    # and each corner where the board frame puts it (OpenCV may number from either end): a
    # half-pixel slip in the rasteriser would show as 0.5 px
    expected = _centres_px(layout, board.points_board, dpi)
    found_px = corners.reshape(-1, 2)
    error = min(np.abs(found_px - expected).max(), np.abs(found_px[::-1] - expected).max())
    assert error < 0.1


def test_png_charuco_is_found_with_every_corner_in_the_board_frame(tmp_path):
    board, dpi = parse_board(CHARUCO), 100
    path = tmp_path / "charuco.png"
    layout = save_board_sheet(board, path, dpi=dpi)
    detector = cv2.aruco.CharucoDetector(board.cv_charuco())
    corners, ids, _, _ = detector.detectBoard(_gray(path))
    assert ids is not None and len(ids) == (board.cols - 1) * (board.rows - 1)
    # ids identify the corners: matching positions proves board x right and y down the page
    expected = _centres_px(layout, board.points_board[ids.ravel()], dpi)
    assert_allclose(corners.reshape(-1, 2), expected, rtol=0, atol=0.2)  # found within 0.09 px


@pytest.mark.parametrize("spec, flags", [
    (ASYM, cv2.CALIB_CB_ASYMMETRIC_GRID),
    (SYM, cv2.CALIB_CB_SYMMETRIC_GRID),
])
def test_png_circle_grid_is_found_where_the_board_says(tmp_path, spec, flags):
    board, dpi = parse_board(spec), 100
    path = tmp_path / "circles.png"
    layout = save_board_sheet(board, path, dpi=dpi)
    found, centres = cv2.findCirclesGrid(_gray(path), board.pattern_size, flags=flags)
    assert found
    expected = _centres_px(layout, board.points_board, dpi)
    found_px = centres.reshape(-1, 2)
    error = min(np.abs(found_px - expected).max(), np.abs(found_px[::-1] - expected).max())
    assert error < 0.1  # centroids of anti-aliased discs: found within 0.03 px


# --- files ------------------------------------------------------------------------------
def test_unknown_suffix_is_refused(tmp_path):
    with pytest.raises(InputError, match=r"unsupported file type '\.jpg'; use one of \.pdf, \.svg, \.png"):
        save_board_sheet(parse_board(CHESS), tmp_path / "board.jpg")
    with pytest.raises(InputError, match=r"unsupported file type '\(no suffix\)'"):
        save_board_sheet(parse_board(CHESS), tmp_path / "board")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("dpi", [MIN_DPI - 1, MAX_DPI + 1, 300.5, True, "300"])
def test_bad_dpi_is_refused(tmp_path, dpi):
    with pytest.raises(InputError, match=rf"dpi: expected a whole number from {MIN_DPI} to {MAX_DPI}, got"):
        save_board_sheet(parse_board(CHESS), tmp_path / "board.png", dpi=dpi)


def test_files_are_written_atomically(tmp_path):
    path = tmp_path / "board.svg"
    path.write_text("old")
    save_board_sheet(parse_board(CHESS), path)
    assert path.read_text().startswith("<?xml")
    assert [p.name for p in tmp_path.iterdir()] == ["board.svg"]  # no temporary file left
    save_board_sheet(parse_board(CHESS), tmp_path / "new" / "board.svg")  # missing folders are made
    assert (tmp_path / "new" / "board.svg").is_file()
    (tmp_path / "afile").write_text("x")
    with pytest.raises(InputError, match="cannot write"):
        save_board_sheet(parse_board(CHESS), tmp_path / "afile" / "board.svg")


# --- CLI ------------------------------------------------------------------------------
def test_cli_writes_a_pdf_and_says_what_to_measure(tmp_path, capsys):
    path = tmp_path / "b.pdf"
    assert main(["board", CHESS, "-o", str(path)]) == 0
    assert path.read_bytes().startswith(b"%PDF")
    out, err = capsys.readouterr()
    assert "A4 landscape (297 x 210 mm)" in out
    assert re.search(r"ruler +100mm", out) and re.search(r"one square +25mm", out)
    assert "warning: the white border" in err


def test_cli_paper_and_dpi_options(tmp_path, capsys):
    path = tmp_path / "b.png"
    assert main(["board", "chessboard:6x4:20mm", "-o", str(path), "--paper", "LETTER", "--dpi", "72"]) == 0
    with Image.open(path) as image:
        assert image.size == (612, 792)  # 8.5 x 11 in at 72 dpi
    assert "Letter portrait (215.9 x 279.4 mm), 72 dpi" in capsys.readouterr().out


def test_cli_square_without_unit_is_a_usage_error(tmp_path, capsys):
    assert main(["board", "chessboard:9x6:25", "-o", str(tmp_path / "b.pdf")]) == 2
    err = capsys.readouterr().err
    assert "'25' has no unit" in err and "25mm" in err
    assert not (tmp_path / "b.pdf").exists()


def test_cli_bad_options_are_usage_errors(tmp_path, capsys):
    assert main(["board", CHESS, "-o", str(tmp_path / "b.png"), "--dpi", "5000"]) == 2
    assert "5000 is not in the range 72<=x<=1200" in capsys.readouterr().err
    assert main(["board", CHESS, "-o", str(tmp_path / "b.pdf"), "--paper", "B5"]) == 2
    assert "'B5' is not one of" in capsys.readouterr().err
    assert main(["board", CHESS]) == 2
    assert "Missing option '-o'" in capsys.readouterr().err


def test_cli_reports_library_refusals_as_errors(tmp_path, capsys):
    assert main(["board", "charuco:5x7:40mm:30mm:DICT_5X5_100", "-o", str(tmp_path / "b.pdf")]) == 1
    assert "error: board charuco:5x7:40mm:30mm:DICT_5X5_100: the pattern is 200 x 280 mm" in capsys.readouterr().err
    assert main(["board", CHESS, "-o", str(tmp_path / "b.jpg")]) == 1
    assert "error: output" in capsys.readouterr().err


def test_cli_help_examples_work(tmp_path, capsys):
    assert main(["board", "--help"]) == 0
    help_text = capsys.readouterr().out
    examples = [shlex.split(line.strip())[1:] for line in help_text.splitlines()
                if line.strip().startswith("epipolar board ")]
    assert len(examples) == 4
    for argv in examples:
        argv[argv.index("-o") + 1] = str(tmp_path / argv[argv.index("-o") + 1])
        if "--dpi" in argv:  # keep the test fast: the same sheet at a lower resolution
            argv[argv.index("--dpi") + 1] = "100"
        assert main(argv) == 0, argv
