import json

import numpy as np
import pytest
from numpy.testing import assert_allclose

from epipolar.core.errors import FileFormatError, InputError
from epipolar.targets.board import BoardKind, parse_board


def test_chessboard_spec_counts_inner_corners():
    b = parse_board("chessboard:9x6:25mm")
    assert b.kind is BoardKind.CHESSBOARD and b.pattern_size == (9, 6) and b.n_points == 54
    assert_allclose(b.pitch_m, 0.025, rtol=1e-12)
    # row-major, x along the row: point 1 is one square along x, point 9 one square along y
    assert_allclose(b.points_board[1], [0.025, 0, 0], atol=1e-15)
    assert_allclose(b.points_board[9], [0, 0.025, 0], atol=1e-15)
    assert_allclose(b.extent_m(), (-0.025, -0.025, 0.225, 0.15), atol=1e-12)  # 10x7 squares
    assert "10x7 squares" in b.describe()


def test_charuco_points_match_opencv():
    b = parse_board("charuco:5x7:40mm:30mm:DICT_5X5_100")
    ref = np.asarray(b.cv_charuco().getChessboardCorners(), dtype=np.float64).reshape(-1, 3)
    assert_allclose(b.points_board, ref, atol=1e-7)  # OpenCV stores float32
    assert b.n_points == 24 and not b.legacy
    assert parse_board("charuco:5x10:55mm:43mm:4x4_50:legacy").legacy


def test_asymmetric_circles_layout():
    b = parse_board("circles:4x11:20mm:asym")
    assert b.asymmetric and b.n_points == 44
    assert_allclose(b.points_board[4], [0.02, 0.02, 0], atol=1e-15)  # row 1 is shifted by one spacing
    assert_allclose(b.circle_diameter_m, 0.5 * 0.02 * np.sqrt(2), rtol=1e-12)


@pytest.mark.parametrize("spec", ["chessboard:9x6:25mm", "charuco:5x7:40mm:30mm:DICT_5X5_100",
                                  "charuco:5x10:55mm:43mm:DICT_4X4_50:legacy", "circles:4x11:20mm:asym",
                                  "circles:7x5:30mm"])
def test_spec_round_trip(spec):
    b = parse_board(spec)
    assert parse_board(b.spec) == b


def test_intensity_is_exact_at_square_edges():
    b = parse_board("chessboard:9x6:25mm")
    eps = 1e-9
    # square (0, 0) of the printed board is black, its neighbours white
    assert b.intensity(np.array([-0.0125]), np.array([-0.0125]))[0] == 0.0
    assert b.intensity(np.array([0.0 + eps]), np.array([-0.0125]))[0] == 1.0
    assert b.intensity(np.array([0.0 - eps]), np.array([-0.0125]))[0] == 0.0
    assert b.intensity(np.array([1.0]), np.array([1.0]))[0] == 1.0  # outside the pattern: white paper


def test_charuco_intensity_matches_opencv_render():
    b = parse_board("charuco:5x7:40mm:30mm:DICT_5X5_100")
    px = 56  # pixels per square: marker 42 px, 7 cells of 6 px, so every edge falls between pixels
    ref = b.cv_charuco().generateImage((5 * px, 7 * px), marginSize=0, borderBits=1)
    ys, xs = np.mgrid[0 : 7 * px, 0 : 5 * px]
    ours = b.intensity((xs + 0.5) * b.pitch_m / px, (ys + 0.5) * b.pitch_m / px)
    mismatch = np.mean((ours > 0.5) != (ref > 127))
    assert mismatch == 0.0


def test_board_file_yaml_and_json(tmp_path):
    (tmp_path / "b.yaml").write_text("type: chessboard\ncols: 9\nrows: 6\nsquare: 25mm\n")
    assert parse_board(str(tmp_path / "b.yaml")) == parse_board("chessboard:9x6:25mm")
    (tmp_path / "c.json").write_text(json.dumps({"type": "charuco", "cols": 5, "rows": 7, "square": "40mm",
                                                 "marker": "30mm", "dictionary": "DICT_5X5_100"}))
    assert parse_board(str(tmp_path / "c.json")).marker_m == pytest.approx(0.03)


@pytest.mark.parametrize("spec, message", [
    ("chessboard:9x6:25", "has no unit"),
    ("chessboard:9x6", "expected chessboard:COLSxROWS:SQUARE"),
    ("chessboard:9by6:25mm", "expected COLSxROWS"),
    ("hexagons:9x6:25mm", "unknown board type 'hexagons'"),
    ("chessboard:1x6:25mm", "at least 2x2"),
    ("charuco:5x7:40mm:50mm:DICT_5X5_100", "must be smaller than the square"),
    ("charuco:5x7:40mm:30mm:DICT_9X9_1", "unknown ArUco dictionary"),
    ("charuco:20x20:40mm:30mm:DICT_4X4_50", "needs 200 markers but DICT_4X4_50 has only 50"),
    ("charuco:5x7:40mm:30mm:DICT_5X5_100:old", "expected charuco"),
    ("circles:4x11:20mm:skew", "expected circles"),
])
def test_bad_specs_say_why(spec, message):
    with pytest.raises(InputError, match=message):
        parse_board(spec)


def test_bad_board_files(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        parse_board(str(tmp_path / "missing.yaml"))
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(FileFormatError, match="not valid JSON"):
        parse_board(str(tmp_path / "bad.json"))
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(FileFormatError, match="expected a mapping"):
        parse_board(str(tmp_path / "list.yaml"))
    (tmp_path / "nosq.yaml").write_text("type: chessboard\ncols: 9\nrows: 6\n")
    with pytest.raises(FileFormatError, match="missing field 'square'"):
        parse_board(str(tmp_path / "nosq.yaml"))
    (tmp_path / "nocols.yaml").write_text("type: chessboard\nrows: 6\nsquare: 2cm\n")
    with pytest.raises(FileFormatError, match="missing field 'cols'"):
        parse_board(str(tmp_path / "nocols.yaml"))
    (tmp_path / "nodict.yaml").write_text("type: charuco\ncols: 5\nrows: 7\nsquare: 4cm\nmarker: 3cm\n")
    with pytest.raises(FileFormatError, match="missing field 'dictionary'"):
        parse_board(str(tmp_path / "nodict.yaml"))
    (tmp_path / "kind.yaml").write_text("type: hexagon\ncols: 5\nrows: 7\nsquare: 4cm\n")
    with pytest.raises(FileFormatError, match="hexagon"):
        parse_board(str(tmp_path / "kind.yaml"))


def test_board_pickles_after_its_opencv_objects_were_built():
    import pickle

    # detect_images sends the board to worker processes; a used ChArUco board must still pickle
    b = parse_board("charuco:5x7:40mm:30mm:DICT_5X5_100")
    b.cv_charuco()
    assert pickle.loads(pickle.dumps(b)) == b
