"""Tests of epipolar.detection: corners at the rendered truth, every outcome with its reason,
the image-set pipeline (order, parallel, cache) and the real data sets when present."""

from __future__ import annotations

import io
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from conftest import camera, data_dir, facing, poses
from epipolar import ImageSize, Pose, parse_board
from epipolar.detection import charuco, common, detect
from epipolar.detection.detect import (
    DetectionCache,
    check_set,
    detect_board,
    detect_images,
)
from epipolar.detection.types import (
    DETECTOR_VERSION,
    Detection,
    DetectionStatus,
    DetectOptions,
)
from epipolar.synth.boards import board_corners_px, random_board_poses, render_board
from epipolar.synth.cameras import demo_camera
from epipolar.synth.options import RenderOptions

SMALL = ImageSize(640, 480)
MEDIUM = ImageSize(960, 720)
CHESS = parse_board("chessboard:9x6:20mm")  # 9 + 6 odd: corner 0 can be told from the last
CHARUCO = parse_board("charuco:5x7:40mm:25mm:DICT_4X4_50")
Status = DetectionStatus


_renders: dict = {}


def render(model: str, spec: str, pose: Pose, size: ImageSize = SMALL, blur_sigma_px: float = 0.0) -> np.ndarray:
    """A sharp (or blurred) render, kept for the other tests of the session."""
    key = (model, spec, pose.R.tobytes(), pose.t.tobytes(), size, blur_sigma_px)
    if key not in _renders:
        image = render_board(camera(model, size), parse_board(spec), pose,
                             options=RenderOptions(blur_sigma_px=blur_sigma_px), rng=np.random.default_rng(7))
        image.setflags(write=False)
        _renders[key] = image
    return _renders[key]


CENTRE = [0.08, 0.05, 0.0]  # the middle of CHESS's corners


def errors_by_id(det: Detection, ids: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Distance of each detected point to the true point of the same id (no reordering)."""
    row = {int(i): k for k, i in enumerate(ids)}
    assert set(det.ids.tolist()) <= set(row)
    return np.linalg.norm(det.corners_px - truth[[row[int(i)] for i in det.ids]], axis=1)


def write_png(path: Path, image: np.ndarray) -> Path:
    assert cv2.imwrite(str(path), image)
    return path


# --- accuracy against the rendered truth ------------------------------------------------------
@pytest.mark.parametrize("model", ["standard", "fisheye"])
def test_chessboard_corners_agree_with_truth_in_board_order(model):
    cam = camera(model)
    errors = []
    for pose in poses(model, CHESS.spec, 6, 3):
        ids, truth = board_corners_px(cam, CHESS, pose)
        det = detect_board(render(model, CHESS.spec, pose), CHESS)
        assert det.found and det.reason is None
        assert_array_equal(det.ids, np.arange(CHESS.n_points))
        errors.append(errors_by_id(det, ids, truth))  # ids match without reversal: corner 0 is the board's
    errors = np.concatenate(errors)
    # Measured 0.075 (standard) / 0.063 (fisheye) mean, 0.28 max: cornerSubPix's own error
    # on sharp, 8-bit, box-filtered edges (tests/test_synth.py), not the detector's. A wrong
    # numbering would put errors at a square (~40 px).
    assert errors.mean() <= 0.1
    assert errors.max() <= 0.4


@pytest.mark.parametrize("roll_deg", [90.0, 180.0, 250.0])
def test_chessboard_numbering_follows_the_board_when_turned(roll_deg):
    pose = facing(0.45, CENTRE, roll_deg=roll_deg, tilt_deg=20.0)
    ids, truth = board_corners_px(camera(), CHESS, pose)
    det = detect_board(render("standard", CHESS.spec, pose), CHESS)
    assert det.found and len(ids) == CHESS.n_points
    # Turned upside down, the detectors start the grid at the other end; the colour of
    # the square outside corner 0 puts it back. Measured 0.26 max (as above); a grid
    # numbered from the wrong end is a square (~40 px) off.
    assert errors_by_id(det, ids, truth).max() <= 0.4


def test_chessboard_with_even_cols_plus_rows_starts_nearest_the_top_left():
    board = parse_board("chessboard:8x6:20mm")  # looks the same turned 180°: no colour to tell
    for roll in (0.0, 180.0):
        pose = facing(0.45, [0.07, 0.05, 0.0], roll_deg=roll + 5.0)
        det = detect_board(render("standard", board.spec, pose), board)
        assert det.found and len(det.ids) == board.n_points
        c = det.corners_px
        assert c[0].sum() < c[-1].sum()
        # right-handed: x along the first row, y down the first column, seen from the front
        ex, ey = c[1] - c[0], c[board.cols] - c[0]
        assert ex[0] * ey[1] - ex[1] * ey[0] > 0


def test_large_image_is_found_on_the_quick_copy_and_refined_at_full_resolution():
    # A 640x480 render scaled up 3x (1920x1440): the classic detector runs on a 320 px copy.
    pose = facing(0.33, CENTRE, roll_deg=10.0, tilt_deg=25.0)
    ids, truth = board_corners_px(camera(), CHESS, pose)
    big = cv2.resize(render("standard", CHESS.spec, pose), None, fx=3, fy=3, interpolation=cv2.INTER_CUBIC)
    det = detect_board(big, CHESS)
    assert det.found and det.detector == "classic" and det.image_size == ImageSize(1920, 1440)
    # Pixel centres scale as (x + 0.5) * 3 - 0.5. Measured 0.08 mean, 0.34 max: the
    # render's 0.07 px at 640x480 (above), which the 3x scale could at worst triple.
    errors = errors_by_id(det, ids, (truth + 0.5) * 3 - 0.5)
    assert errors.mean() <= 0.2
    assert errors.max() <= 0.6


@pytest.mark.parametrize("marker_side_px", [960, 400])  # 960x720 as it is, and markers on a half-size copy
def test_charuco_corners_agree_with_truth(marker_side_px):
    # 25 mm markers in 40 mm squares at 960x720, as in tests/test_synth.py: OpenCV's
    # refinement window stays clear of the markers there.
    cam = camera("standard", MEDIUM)
    options = DetectOptions(marker_side_px=marker_side_px)
    errors, n_truth = [], 0
    for pose in poses("standard", CHARUCO.spec, 3, 3, MEDIUM):
        ids, truth = board_corners_px(cam, CHARUCO, pose)
        det = detect_board(render("standard", CHARUCO.spec, pose, MEDIUM), CHARUCO, options=options)
        assert det.found and det.detector == "charuco"
        errors.append(errors_by_id(det, ids, truth))
        n_truth += len(ids)
    errors = np.concatenate(errors)
    assert len(errors) >= 0.9 * n_truth
    # Measured 0.054 mean, 0.18 max either way: the corners are refined by OpenCV at full
    # resolution, whose accuracy on these renders is 0.06 mean (tests/test_synth.py).
    assert errors.mean() <= 0.1
    assert errors.max() <= 0.5


def disc_centroids_px(cam, board, pose) -> np.ndarray:
    """(N, 2) area centroids of the projected circles: where a blob detector puts them."""
    r = board.circle_diameter_m / 2
    a = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    out = []
    for cx, cy, _ in board.points_board:
        q = cam.project_from(np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a), np.zeros_like(a)]), pose)
        x, y, x1, y1 = q[:, 0], q[:, 1], np.roll(q[:, 0], -1), np.roll(q[:, 1], -1)
        cross = x * y1 - x1 * y
        out.append([((x + x1) * cross).sum() / (3 * cross.sum()), ((y + y1) * cross).sum() / (3 * cross.sum())])
    return np.array(out)


@pytest.mark.parametrize("spec", ["circles:7x6:20mm", "circles:4x11:20mm:asym"])
def test_circle_centres_agree_with_truth_in_board_order(spec):
    board = parse_board(spec)
    cam = camera()
    to_truth, bias = [], []
    # tilts up to 30°: the perspective shift of a disc's centroid off its centre stays small
    for pose in poses("standard", spec, 4, 5, SMALL, 30.0):
        ids, truth = board_corners_px(cam, board, pose)
        det = detect_board(render("standard", spec, pose), board)
        assert det.found and det.detector == "circles"
        to_truth.append(errors_by_id(det, ids, truth))  # ids match: the grid is numbered as the board
        bias.append(np.linalg.norm(disc_centroids_px(cam, board, pose) - truth, axis=1))
    to_truth, bias = np.concatenate(to_truth), np.concatenate(bias)
    # The truth is the projected centre; a blob detector finds the disc's centroid, which
    # perspective and distortion move off it (bias: measured 0.03 / 0.01 mean, 0.07 max);
    # detections agree with the centroids to ~0.02 px (tests/test_synth.py). Measured to
    # the truth: 0.03 / 0.02 mean, 0.09 max. A wrong numbering is a spacing (~30 px) off.
    assert to_truth.mean() <= 0.05 + bias.mean()
    assert to_truth.max() <= 0.1 + bias.max()


def test_circle_centres_on_a_large_image_are_refined_at_full_resolution():
    board = parse_board("circles:4x11:20mm:asym")
    pose = poses("standard", board.spec, 1, 5, SMALL, 30.0)[0]
    ids, truth = board_corners_px(camera(), board, pose)
    big = cv2.resize(render("standard", board.spec, pose), None, fx=3, fy=3, interpolation=cv2.INTER_CUBIC)
    det = detect_board(big, board)  # found on a 1280 px copy, centroids taken at 1920x1440
    assert det.found
    # the 640x480 figures above, tripled by the scale: 0.02 px mean becomes ~0.06
    assert errors_by_id(det, ids, (truth + 0.5) * 3 - 0.5).mean() <= 0.15


# --- outcomes and their reasons --------------------------------------------------------------
@pytest.fixture(scope="module")
def board_view() -> np.ndarray:
    """CHESS seen whole, a little turned and tilted, with white paper around it."""
    return render("standard", CHESS.spec, facing(0.45, CENTRE, roll_deg=8.0, tilt_deg=15.0))


def shapes_image(rng: np.random.Generator, size: ImageSize = SMALL) -> np.ndarray:
    """A scene without a board: random filled discs and bars, with sharp edges."""
    w, h = size.cv
    image = np.full((h, w), 120, np.uint8)
    for _ in range(60):
        x, y = (int(v) for v in rng.integers(0, [w, h]))
        shade = int(rng.integers(0, 256))
        if rng.uniform() < 0.5:
            cv2.circle(image, (x, y), int(rng.integers(5, 60)), shade, -1, cv2.LINE_AA)
        else:
            cv2.line(image, (x, y), (x + int(rng.integers(-150, 150)), y + int(rng.integers(-150, 150))),
                     shade, int(rng.integers(2, 12)), cv2.LINE_AA)
    return image


def test_image_without_a_board(rng):
    det = detect_board(shapes_image(rng), CHESS)
    assert det.status is Status.NO_BOARD and not det.found
    assert det.reason == "no 9x6 chessboard found in the image"
    assert det.image_size == SMALL and len(det.ids) == 0 and det.corners_px.shape == (0, 2)


def test_pixel_noise_is_no_board(rng):
    # mostly pixel noise: the classic detector is skipped, SB alone finds nothing
    noise = rng.integers(0, 256, (480, 640), dtype=np.uint8)
    assert common.noise_dominated(noise) and not common.noise_dominated(shapes_image(rng))
    assert detect_board(noise, CHESS).status is Status.NO_BOARD


def test_colour_and_16_bit_images_are_accepted(board_view):
    colour = cv2.cvtColor(board_view, cv2.COLOR_GRAY2BGR)
    deep = board_view.astype(np.uint16)  # values 0..255 as 16 bit: converted, not rescaled
    grey = detect_board(board_view, CHESS)
    for image in (colour, deep):
        det = detect_board(image, CHESS)
        assert det.found
        assert_allclose(det.corners_px, grey.corners_px, atol=1e-9)


def test_squares_counted_instead_of_inner_corners(board_view):
    det = detect_board(board_view, parse_board("chessboard:10x7:20mm"))  # the 9x6 board's squares
    assert det.status is Status.WRONG_BOARD
    assert "a 9x6 one was found" in det.reason
    assert "a board of 10x7 squares is chessboard:9x6" in det.reason and "count squares" in det.reason


@pytest.mark.parametrize("spec", ["chessboard:7x4:20mm", "chessboard:9x7:20mm"])
def test_another_board_size(board_view, spec):
    det = detect_board(board_view, parse_board(spec))
    assert det.status is Status.WRONG_BOARD
    assert "a whole 9x6 one was found: use --board chessboard:9x6" in det.reason


def cut_board(image: np.ndarray, pose: Pose, *, keep_sq: float = 0.4, margin_sq: float = 0.1) -> np.ndarray:
    """CHESS as the OpenCV sample's board is printed: its outer squares cut to ``keep_sq`` of a
    square, a thin white margin, grey cardboard beyond (on such a board OpenCV finds 8x6)."""
    cols, rows = CHESS.pattern_size
    sq = CHESS.pitch_m

    def outline(a: float) -> np.ndarray:
        corners = np.array([[-a, -a], [cols - 1 + a, -a], [cols - 1 + a, rows - 1 + a], [-a, rows - 1 + a]]) * sq
        edge = [p + t * (q - p) for p, q in zip(corners, np.roll(corners, -1, axis=0))
                for t in np.linspace(0.0, 1.0, 20, endpoint=False)]
        return camera().project_from(np.column_stack([edge, np.zeros(len(edge))]), pose).astype(np.int32)

    out = np.full_like(image, 100)
    board = cv2.fillPoly(np.zeros(image.shape[:2], np.uint8), [outline(keep_sq + margin_sq)], 255)
    out[board > 0] = 235
    inside = cv2.fillPoly(np.zeros(image.shape[:2], np.uint8), [outline(keep_sq)], 255)
    out[inside > 0] = image[inside > 0]
    return out


def test_a_smaller_board_than_the_one_in_the_image_is_noted():
    """--board 8x6 on a 9x6 board: OpenCV finds an 8x6 part of it, a good grid that calibrates;
    the detection now says that the board goes on beyond it (it said nothing). The whole board,
    cut as it is, is not taken for part of a larger one."""
    pose = facing(0.45, CENTRE, roll_deg=8.0, tilt_deg=15.0)
    image = cut_board(render("standard", CHESS.spec, pose), pose)
    part = detect_board(image, parse_board("chessboard:8x6:20mm"))
    assert part.found and len(part.ids) == 48 and part.board_continues
    assert part.reason.startswith("a larger chessboard is visible: the board goes on beyond the 8x6 corners found")
    whole = detect_board(image, CHESS)
    assert whole.found and not whole.board_continues and whole.reason is None


def test_a_whole_board_is_not_part_of_a_larger_one(board_view):
    images = [board_view, *(render("standard", CHESS.spec, pose) for pose in poses("standard", CHESS.spec, 3, 8))]
    for image in images:
        det = detect_board(image, CHESS)
        assert det.found and not det.board_continues


def test_board_partly_out_of_view():
    pose = facing(0.25, [CENTRE[0] + 0.12, CENTRE[1], 0.0], roll_deg=3.0)  # the left column is cut off
    assert len(board_corners_px(camera(), CHESS, pose, margin_px=3.0)[0]) == 48
    det = detect_board(render("standard", CHESS.spec, pose), CHESS)
    assert det.status is Status.PARTIAL
    assert "only 8x6 of its 9x6 corners were found, at the image edge" in det.reason


def test_board_partly_hidden_inside_the_image(board_view):
    # grey paper over the top-right 2x2 squares: SB finds a 7x6 grid, the board goes on beyond it
    _, truth = board_corners_px(camera(), CHESS, facing(0.45, CENTRE, roll_deg=8.0, tilt_deg=15.0))
    g, sq = truth.reshape(6, 9, 2), np.linalg.norm(truth[1] - truth[0])
    cover = np.array([g[0, 7] - 0.5 * sq, g[0, 8] + [sq, -sq], g[1, 8] + [sq, 0.5 * sq], g[1, 7] + [-0.5 * sq, 0.5 * sq]])
    image = cv2.fillPoly(board_view.copy(), [cover.astype(np.int32)], 128)
    det = detect_board(image, CHESS)
    assert det.status is Status.PARTIAL
    assert "only 7x6 of its 9x6 corners were found, and the board goes on beyond it" in det.reason


@pytest.mark.parametrize("k", [0, 22, 53])  # first, inner, last corner
def test_covered_corner_is_dropped_with_a_note(board_view, k):
    ids, truth = board_corners_px(camera(), CHESS, facing(0.45, CENTRE, roll_deg=8.0, tilt_deg=15.0))
    x, y = np.round(truth[k]).astype(int)
    image = cv2.circle(board_view.copy(), (int(x), int(y)), 10, 128, -1)  # squares are 22 px
    det = detect_board(image, CHESS)
    assert det.found and k not in det.ids and len(det.ids) == CHESS.n_points - 1
    assert det.reason.startswith("1 corner(s) were dropped")
    assert errors_by_id(det, ids, truth).max() <= 0.4  # the rest as in the accuracy tests, numbering kept


def test_heavily_blurred_board_is_called_blurred():
    image = render("standard", CHESS.spec, facing(0.45, CENTRE), blur_sigma_px=15.0)  # squares ~22 px
    det = detect_board(image, CHESS)
    assert det.status is Status.BLURRED
    assert "too blurred" in det.reason


def test_diagnosis_can_be_switched_off(board_view):
    det = detect_board(board_view, parse_board("chessboard:10x7:20mm"), options=DetectOptions(diagnose=False))
    assert det.status is Status.NO_BOARD


LEGACY = parse_board("charuco:5x6:40mm:25mm:DICT_4X4_50:legacy")  # even rows: the layouts differ
NEW = LEGACY.with_legacy(False)


@pytest.mark.parametrize("drawn, given, fix", [(LEGACY, NEW, "add ':legacy'"), (NEW, LEGACY, "remove ':legacy'")])
def test_charuco_with_the_other_layout(drawn, given, fix):
    image = render("standard", drawn.spec, poses("standard", drawn.spec, 1, 2, MEDIUM)[0], MEDIUM)
    assert detect_board(image, drawn).found
    det = detect_board(image, given)
    assert det.status is Status.WRONG_LAYOUT
    assert fix in det.reason and "markers found but 0 ChArUco corners" in det.reason


def test_charuco_corner_started_off_the_junction_is_put_back_or_dropped():
    # What a marker read a little off on a reduced copy does: OpenCV's refinement starts a
    # corner too far away and stops on an edge. The check re-seeds it from its neighbours.
    pose = poses("standard", CHARUCO.spec, 1, 2, MEDIUM)[0]
    image = render("standard", CHARUCO.spec, pose, MEDIUM)
    ids, truth = board_corners_px(camera("standard", MEDIUM), CHARUCO, pose)
    det = detect_board(image, CHARUCO)
    spacing = charuco.charuco_spacing(CHARUCO, det.ids, det.corners_px)  # ~24 px
    k = 7
    off = det.corners_px.copy()
    off[k] += [0.12 * spacing[k], 0.05 * spacing[k]]
    corners, kept, n_dropped = charuco.check_charuco_corners(image, CHARUCO, det.ids, off)
    assert n_dropped == 0
    assert_array_equal(kept, det.ids)
    row = {int(i): n for n, i in enumerate(ids)}
    assert np.linalg.norm(corners[k] - truth[row[int(det.ids[k])]]) <= 0.3  # back to the truth (0.07 measured)
    assert_allclose(np.delete(corners, k, 0), np.delete(det.corners_px, k, 0), atol=0)  # the others untouched
    # covered by grey paper, with nothing of a corner to refine to: dropped
    x, y = np.round(det.corners_px[k]).astype(int)
    covered = cv2.circle(image.copy(), (int(x), int(y)), int(0.14 * spacing[k]), 128, -1)
    off[k] = det.corners_px[k] + [0.3 * spacing[k], 0.0]
    corners, kept, n_dropped = charuco.check_charuco_corners(covered, CHARUCO, det.ids, off)
    assert n_dropped == 1 and det.ids[k] not in kept and len(corners) == len(kept)


def test_charuco_too_few_corners_and_no_markers():
    image = render("standard", CHARUCO.spec, poses("standard", CHARUCO.spec, 1, 2, MEDIUM)[0], MEDIUM)
    det = detect_board(image, CHARUCO, options=DetectOptions(min_charuco_corners=CHARUCO.n_points + 1))
    assert det.status is Status.TOO_FEW_POINTS and f"(need {CHARUCO.n_points + 1})" in det.reason
    other = detect_board(image, parse_board("charuco:5x7:40mm:25mm:DICT_5X5_50"))
    assert other.status is Status.NO_BOARD and other.reason == "no DICT_5X5_50 markers found in the image"


def test_charuco_corners_on_one_line_cannot_pose_the_board():
    line = parse_board("charuco:7x2:40mm:30mm:DICT_4X4_50")  # one row of 6 inner corners
    det = detect_board(render("standard", line.spec, facing(0.4, [0.14, 0.04, 0.0])), line)
    assert det.status is Status.TOO_FEW_POINTS
    assert "the 6 ChArUco corners found lie on one line" in det.reason


def test_circle_grid_not_found(rng):
    det = detect_board(shapes_image(rng), parse_board("circles:4x11:20mm:asym"))
    assert det.status is Status.NO_BOARD and det.reason == "no 4x11 circle grid found"


# --- files -----------------------------------------------------------------------------------
def test_unreadable_files(tmp_path):
    good = cv2.imencode(".jpg", np.full((48, 64), 200, np.uint8))[1].tobytes()
    (tmp_path / "empty.png").write_bytes(b"")
    (tmp_path / "cut.jpg").write_bytes(good[: len(good) // 2])
    (tmp_path / "text.png").write_bytes(b"not an image at all" * 10)
    names = [str(tmp_path / n) for n in ("empty.png", "cut.jpg", "text.png", "missing.png")]
    dets = detect_images(names, CHESS, workers=1)
    assert [d.status for d in dets] == [Status.UNREADABLE] * 4
    assert [d.name for d in dets] == names
    assert dets[0].reason == "the file is empty"
    assert "truncated" in dets[1].reason
    assert "not an image OpenCV can decode" in dets[2].reason
    assert dets[3].reason.startswith("cannot read the file")


def jpeg_with_orientation(image: np.ndarray, orientation: int) -> bytes:
    from PIL import Image

    exif = Image.Exif()
    exif[0x0112] = orientation
    out = io.BytesIO()
    Image.fromarray(image).save(out, format="JPEG", quality=95, exif=exif.tobytes())
    return out.getvalue()


def test_exif_orientation_is_noted_not_applied(tmp_path, board_view):
    path = tmp_path / "phone.jpg"
    path.write_bytes(jpeg_with_orientation(np.ascontiguousarray(board_view), 6))
    (det,) = detect_images([path], CHESS, workers=1)
    assert det.found and det.exif_orientation == 6
    assert det.image_size == SMALL  # as stored (640x480), not turned to 480x640
    assert "EXIF" in det.reason and "rotate 90° clockwise" in det.reason and "NOT applied" in det.reason


def test_set_checks_size_mismatch_and_duplicates(tmp_path, board_view, rng):
    a = write_png(tmp_path / "a.png", board_view)
    b = write_png(tmp_path / "b.png", shapes_image(rng))
    copy = tmp_path / "a_copy.png"
    copy.write_bytes(a.read_bytes())
    turned = write_png(tmp_path / "turned.png", np.ascontiguousarray(board_view.T))
    small = write_png(tmp_path / "small.png", board_view[:240, :320])
    dets = detect_images([a, b, copy, turned, small], CHESS, workers=1)
    assert [d.status for d in dets] == [Status.FOUND, Status.NO_BOARD, Status.DUPLICATE, Status.SIZE_MISMATCH,
                                        Status.SIZE_MISMATCH]
    assert dets[2].reason == f"same file content as {a}"
    assert dets[3].reason == "image is 480x640, the rest of the set is 640x480 (it looks rotated: check EXIF orientation)"
    assert dets[4].reason == "image is 320x240, the rest of the set is 640x480"


def test_check_set_leaves_unreadable_files_alone():
    bad = Detection(name="x.png", status=Status.UNREADABLE, reason="the file is empty", sha1="d")
    again = Detection(name="y.png", status=Status.UNREADABLE, reason="the file is empty", sha1="d")
    assert check_set([bad, again]) == [bad, again]
    assert check_set([]) == []


# --- detect_images: order, parallel, cache ----------------------------------------------------
@pytest.fixture(scope="module")
def image_set(tmp_path_factory) -> list[Path]:
    folder = tmp_path_factory.mktemp("set")
    paths = [write_png(folder / f"view_{k}.png", render("standard", CHESS.spec, pose))
             for k, pose in enumerate(poses("standard", CHESS.spec, 3, 8))]
    paths.insert(1, write_png(folder / "nothing.png", shapes_image(np.random.default_rng(3))))
    return paths


def same(a: Detection, b: Detection) -> bool:
    return (a.name, a.status, a.reason, a.image_size, a.detector, a.sha1) == (b.name, b.status, b.reason, b.image_size,
                                                                               b.detector, b.sha1) \
        and np.array_equal(a.ids, b.ids) and np.allclose(a.corners_px, b.corners_px, atol=1e-5)


def test_parallel_detection_keeps_order_and_equals_serial(image_set):
    seen = []
    serial = detect_images(image_set, CHESS, workers=1, progress=seen.append)
    parallel = detect_images(image_set, CHESS, workers=2)
    assert [d.name for d in serial] == [str(p) for p in image_set] == [d.name for d in parallel]
    assert [d.status for d in serial] == [Status.FOUND, Status.NO_BOARD, Status.FOUND, Status.FOUND]
    assert all(same(a, b) for a, b in zip(serial, parallel))
    assert sorted(d.name for d in seen) == sorted(str(p) for p in image_set)


def counting(monkeypatch) -> list[str]:
    calls: list[str] = []
    real = detect.detect_file

    def spy(path, board, options):
        calls.append(path)
        return real(path, board, options)

    monkeypatch.setattr(detect, "detect_file", spy)
    return calls


def test_cache_is_reused_resumed_and_invalidated(tmp_path, image_set, monkeypatch):
    cache = tmp_path / "run.detections.jsonl"
    calls = counting(monkeypatch)
    first = detect_images(image_set, CHESS, cache=cache, workers=1)
    assert len(calls) == 4 and len(cache.read_text().splitlines()) == 4
    calls.clear()
    again = detect_images(image_set, CHESS, cache=cache, workers=1)
    assert calls == [] and all(same(a, b) for a, b in zip(first, again))
    # an interrupted run leaves its last line cut short: only that image is redone
    lines = cache.read_text().splitlines()
    cache.write_text("\n".join(lines[:-1]) + "\n" + lines[-1][: len(lines[-1]) // 2])
    last = json.loads(lines[-1])["detection"]["name"]
    resumed = detect_images(image_set, CHESS, cache=cache, workers=1)
    assert calls == [last] and all(same(a, b) for a, b in zip(first, resumed))
    calls.clear()
    detect_images(image_set, CHESS, cache=cache, workers=1)  # the redone entry was written whole
    assert calls == []
    # another board spec (or options, or detector version) shares nothing with the cache
    detect_images(image_set, parse_board("chessboard:9x6:25mm"), cache=cache, workers=1)
    assert len(calls) == 4
    calls.clear()
    detect_images(image_set, CHESS, cache=cache, workers=1, options=DetectOptions(window_fraction=0.25))
    assert len(calls) == 4
    assert f"|{DETECTOR_VERSION}|" in json.loads(cache.read_text().splitlines()[0])["key"]


def test_cache_key_follows_the_file(tmp_path, image_set):
    store = DetectionCache(tmp_path / "c.jsonl", CHESS, DetectOptions())
    det = detect_images(image_set[:1], CHESS, workers=1)[0]
    store.put(str(image_set[0]), det)
    assert len(store) == 1 and same(store.get(str(image_set[0])), det)
    assert store.get(str(tmp_path / "gone.png")) is None


def test_detection_round_trips_through_a_dict(board_view):
    det = detect_board(board_view, CHESS).replace(name="a.png", sha1="abc", exif_orientation=6)
    back = Detection.from_dict(json.loads(json.dumps(det.to_dict())))
    assert same(det, back) and back.exif_orientation == 6 and back.sharpness_px == det.sharpness_px
    larger = det.replace(board_continues=True)
    assert Detection.from_dict(json.loads(json.dumps(larger.to_dict()))).board_continues
    assert not Detection.from_dict({k: v for k, v in det.to_dict().items() if k != "board_continues"}).board_continues
    missing = Detection.from_dict(Detection(name="b.png", status=Status.UNREADABLE, reason="the file is empty").to_dict())
    assert missing.image_size is None and missing.corners_px.shape == (0, 2) and missing.ids.dtype.kind == "i"


# --- real data sets (skipped when ../shared/data is absent) -----------------------------------
def detect_folder(name: str, pattern: str, spec: str) -> list[Detection]:
    paths = sorted(data_dir(name).glob(pattern))
    assert paths, f"no {pattern} in {name}"
    return detect_images(paths, parse_board(spec), workers=2)


def all_found(dets: list[Detection], n_points: int) -> bool:
    return all(d.found and len(d.ids) == n_points for d in dets)


@pytest.mark.realdata
@pytest.mark.parametrize("side", ["left", "right"])
def test_real_opencv_sample(side):
    dets = detect_folder("opencv_stereo_sample", f"{side}*.jpg", "chessboard:9x6:25mm")
    assert len(dets) == 13 and all_found(dets, 54)


@pytest.mark.realdata
@pytest.mark.parametrize("side", ["left", "right"])
def test_real_fisheye(side):
    dets = detect_folder("fisheye_stereo_sourishg", f"{side}*.jpg", "chessboard:9x6:24.23mm")
    assert len(dets) == 29 and all_found(dets, 54)


@pytest.mark.realdata
def test_real_opencv_sample_with_a_smaller_board_spec():
    """--board chessboard:8x6 on the sample's 9x6 board: 25 of 26 images gave an 8x6 part
    without a word; each now says that a larger board is visible (measured 25 of 25)."""
    dets = detect_folder("opencv_stereo_sample", "*.jpg", "chessboard:8x6:25mm")
    found = [d for d in dets if d.found]
    assert len(found) == 25 and all(d.board_continues for d in found)
    assert not any(d.board_continues for d in detect_folder("opencv_stereo_sample", "*.jpg", "chessboard:9x6:25mm"))


@pytest.mark.realdata
def test_real_dark_blurry_webcams():
    dets = detect_folder("stereo_webcam_1280x720_bakaaayush", "*.png", "chessboard:7x10:23mm")
    # 23 of 24: one left view (left_001772847230107) is found by no OpenCV detector on
    # the 640 px copy; at full resolution the classic one finds it.
    assert len(dets) == 24 and sum(d.found and len(d.ids) == 70 for d in dets) >= 23


@pytest.mark.realdata
def test_real_6mp_phone_images():
    dets = detect_folder("chessboard_6mp_visual_servoing", "*.jpg", "chessboard:8x6:25mm")
    assert len(dets) == 9 and all_found(dets, 48)
    assert {d.image_size for d in dets} == {ImageSize(3264, 1836)}  # EXIF rotations not applied


@pytest.mark.realdata
def test_real_charuco_4k_needs_the_legacy_layout():
    legacy = detect_folder("charuco_mono3d", "Calibration_*.jpg", "charuco:5x10:55mm:43mm:DICT_4X4_50:legacy")
    assert len(legacy) == 13 and all_found(legacy, 36)
    new = detect_folder("charuco_mono3d", "Calibration_*.jpg", "charuco:5x10:55mm:43mm:DICT_4X4_50")
    assert all(d.status is Status.WRONG_LAYOUT and "add ':legacy'" in d.reason for d in new)


def test_a_script_without_a_main_guard_still_detects(tmp_path):
    """detect_images on several files starts worker processes; a script that calls it at top
    level (no ``if __name__ == "__main__":``) makes them fail to start. It then detects in
    its own process and says why, instead of ending in a BrokenProcessPool traceback."""
    import subprocess
    import sys

    camera = demo_camera("standard", image_size=ImageSize(320, 240))
    board = parse_board("chessboard:9x6:20mm")
    for k, pose in enumerate(random_board_poses(camera, board, 4, rng=np.random.default_rng(3))):
        cv2.imwrite(str(tmp_path / f"view{k}.png"), render_board(camera, board, pose))
    script = tmp_path / "unguarded.py"
    script.write_text(
        "import glob\n"
        "from epipolar import parse_board\n"
        "from epipolar.detection.detect import detect_images\n"
        f"dets = detect_images(sorted(glob.glob({str(tmp_path / 'view*.png')!r})), parse_board('chessboard:9x6:20mm'),"
        " workers=2)\n"
        "print('found', sum(d.found for d in dets), 'of', len(dets))\n")
    run = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert run.returncode == 0, run.stderr[-2000:]
    # one answer, from the script itself (the workers that re-ran it stopped without a result)
    assert run.stdout.count("found") == 1 and " of 4" in run.stdout and not run.stdout.startswith("found 0")
    assert "if __name__" in run.stderr
