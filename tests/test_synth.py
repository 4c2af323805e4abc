"""Tests of epipolar.synth: renders whose detected corners come back at the true positions."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from conftest import assert_refuses_writes, camera, facing, poses, set_argument_cases
from epipolar import (
    Board,
    BoardKind,
    CameraModel,
    FileFormatError,
    ImageSize,
    InputError,
    LensModel,
    Pose,
    parse_board,
)
from epipolar.cli import main
from epipolar.core.geometry import tilt_angle
from epipolar.synth.boards import board_corners_px, random_board_poses, render_board
from epipolar.synth.calibration_sets import (
    SyntheticSet,
    load_truth,
    render_calibration_set,
)
from epipolar.synth.cameras import demo_camera
from epipolar.synth.options import TRUTH_FORMAT, RenderOptions
from epipolar.synth.rays import ray_map

SMALL = ImageSize(640, 480)
CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 40, 1e-3)
CHESS = parse_board("chessboard:9x6:20mm")


def pinhole(size: ImageSize = SMALL) -> CameraModel:
    """The demo camera without distortion."""
    return CameraModel(size, LensModel.STANDARD, camera("standard", size).K, np.zeros(5))


def detect_chessboard(image: np.ndarray, board: Board) -> np.ndarray:
    """(N, 2) corners from findChessboardCorners + cornerSubPix (half-window 0.28 squares)."""
    found, corners = cv2.findChessboardCorners(image, board.pattern_size)
    assert found
    corners = corners.reshape(-1, 2)
    square_px = np.median(np.linalg.norm(np.diff(corners.reshape(board.rows, board.cols, 2), axis=1), axis=2))
    half = max(2, round(0.28 * square_px))
    return cv2.cornerSubPix(image, corners.reshape(-1, 1, 2), (half, half), (-1, -1), CRITERIA).reshape(-1, 2)


def errors_in_order(detected: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Distances in the detector's order or its reverse (the grid's 180-degree ambiguity)."""
    forward = np.linalg.norm(detected - truth, axis=1)
    backward = np.linalg.norm(detected[::-1] - truth, axis=1)
    return forward if forward.mean() < backward.mean() else backward


def errors_nearest(detected: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Distance of each detection to its nearest truth point, which must be a one-to-one match.

    findCirclesGrid can number an asymmetric grid mirrored (rows reversed), which no single
    reversal undoes; points are a spacing apart and errors a fraction of a pixel, so the
    nearest truth point is the right one.
    """
    d = np.linalg.norm(detected[:, None] - truth[None], axis=2)
    nearest = d.argmin(axis=1)
    assert len(set(nearest.tolist())) == len(detected)
    return d[np.arange(len(detected)), nearest]


def disc_centroids_px(cam: CameraModel, board: Board, pose: Pose) -> np.ndarray:
    """(N, 2) area centroids of the projected circles (the blob centres a detector sees)."""
    r = board.circle_diameter_m / 2
    a = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    out = []
    for cx, cy, _ in board.points_board:
        q = cam.project_from(np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a), np.zeros_like(a)]), pose)
        x, y = q[:, 0], q[:, 1]
        x1, y1 = np.roll(x, -1), np.roll(y, -1)
        cross = x * y1 - x1 * y
        area = cross.sum() / 2
        out.append([((x + x1) * cross).sum() / (6 * area), ((y + y1) * cross).sum() / (6 * area)])
    return np.array(out)


# --- accuracy: detected corners against the truth --------------------------------------------
@pytest.mark.parametrize("model", ["standard", "fisheye"])
def test_chessboard_corners_agree_with_truth(model):
    cam = camera(model)
    errors = []
    for pose in poses(model, CHESS.spec, 8, 3):
        ids, truth = board_corners_px(cam, CHESS, pose)
        assert len(ids) == CHESS.n_points
        errors.append(errors_in_order(detect_chessboard(render_board(cam, CHESS, pose), CHESS), truth))
    errors = np.concatenate(errors)
    # Measured 0.073 (standard) / 0.068 (fisheye) mean, 0.28 max. That is cornerSubPix's own
    # error on sharp, 8-bit, box-filtered edges (it drops to 0.01 px on blurred renders, see
    # test_corner_subpix_on_blurred_pinhole_render), not the renderer's.
    assert errors.mean() <= 0.1
    assert errors.max() <= 0.4


@pytest.mark.parametrize("model", ["standard", "fisheye"])
def test_charuco_corners_agree_with_truth(model):
    # 960x720 and 25 mm markers in 40 mm squares: CharucoDetector refines with a window that
    # reaches to 2 px short of the nearest marker corner, so with thin white margins (30 mm
    # markers at 640x480) the markers' black borders enter it and pull corners by 0.15 px.
    size = ImageSize(960, 720)
    board = parse_board("charuco:5x7:40mm:25mm:DICT_4X4_50")
    cam = camera(model, size)
    detector = cv2.aruco.CharucoDetector(board.cv_charuco())
    errors, n_truth = [], 0
    for pose in poses(model, board.spec, 6, 3, size):
        ids, truth = board_corners_px(cam, board, pose)
        corners, found_ids, _, _ = detector.detectBoard(render_board(cam, board, pose))
        row = {int(i): k for k, i in enumerate(ids)}
        found_ids = found_ids.ravel()
        errors.append(np.linalg.norm(corners.reshape(-1, 2) - truth[[row[int(i)] for i in found_ids]], axis=1))
        n_truth += len(ids)
    errors = np.concatenate(errors)
    assert len(errors) >= 0.9 * n_truth
    # Measured 0.057 (standard) / 0.076 (fisheye) mean, 0.26 max.
    assert errors.mean() <= 0.1
    assert errors.max() <= 0.5


@pytest.mark.parametrize("model", ["standard", "fisheye"])
@pytest.mark.parametrize("spec", ["circles:7x6:20mm", "circles:4x11:20mm:asym"])
def test_circle_centres_agree_with_truth(model, spec):
    board = parse_board(spec)
    cam = camera(model)
    flags = cv2.CALIB_CB_ASYMMETRIC_GRID if board.asymmetric else cv2.CALIB_CB_SYMMETRIC_GRID
    # findCirclesGrid looks for a projective grid; steep fisheye views bend it too much.
    tilt = 50.0 if model == "standard" else 30.0
    to_truth, to_blob, bias, n_found = [], [], [], 0
    views = poses(model, spec, 8, 5, SMALL, tilt)
    for pose in views:
        _, truth = board_corners_px(cam, board, pose)
        blobs = disc_centroids_px(cam, board, pose)
        found, centres = cv2.findCirclesGrid(render_board(cam, board, pose), board.pattern_size, flags=flags)
        bias.append(np.linalg.norm(blobs - truth, axis=1))
        if found:
            n_found += 1
            to_truth.append(errors_nearest(centres.reshape(-1, 2), truth))
            to_blob.append(errors_nearest(centres.reshape(-1, 2), blobs))
    assert n_found >= 6
    to_truth, to_blob, bias = np.concatenate(to_truth), np.concatenate(to_blob), np.concatenate(bias)
    # The truth is the projected circle centre; a blob detector finds the centroid of the
    # projected disc, which perspective and distortion move off it (measured here: up to
    # 0.14 px standard, 0.27 px fisheye). Against those centroids the detections agree to
    # 0.017 px mean (0.07 max), the renderer's and blob detector's accuracy together;
    # against the truth (measured 0.04-0.06 mean) the bias adds in.
    assert to_blob.mean() <= 0.05
    assert to_truth.mean() <= 0.1 + bias.mean()
    assert bias.max() <= 0.35


def test_corner_subpix_on_blurred_pinhole_render():
    # Without lens distortion and with the board facing the camera, every X-corner is
    # point-symmetric, a 1.2 px blur removes cornerSubPix's sensitivity to the sub-pixel
    # phase of sharp edges, and what is left is the renderer's error (measured 0.016 mean).
    cam = pinhole()
    errors = []
    for roll in (3.0, 10.0, 25.0, 37.0):
        pose = facing(0.35, [0.08, 0.05, 0.0], roll_deg=roll)
        image = render_board(cam, CHESS, pose, options=RenderOptions(supersample=8, blur_sigma_px=1.2))
        errors.append(errors_in_order(detect_chessboard(image, CHESS), board_corners_px(cam, CHESS, pose)[1]))
    errors = np.concatenate(errors)
    assert errors.mean() <= 0.03
    assert errors.max() <= 0.06


def test_render_matches_opencv_board_image_pixel_for_pixel():
    # A 1.4 px/mm fronto-parallel view puts every square (56 px), marker (42 px) and marker
    # cell (6 px) edge on a pixel boundary: the render must equal OpenCV's own board image,
    # which checks the layout and the pixel-centre convention at once.
    board = parse_board("charuco:5x7:40mm:30mm:DICT_5X5_100")
    w, h = 5 * 56, 7 * 56
    f = 1000.0
    cam = CameraModel(ImageSize(w, h), LensModel.STANDARD, [[f, 0, -0.5], [0, f, -0.5], [0, 0, 1]], np.zeros(5))
    pose = Pose(np.eye(3), [0.0, 0.0, f / 1400.0])
    image = render_board(cam, board, pose, options=RenderOptions(black_level=0, white_level=255))
    assert_array_equal(image, board.cv_charuco().generateImage((w, h), marginSize=0, borderBits=1))


@pytest.mark.parametrize("model", ["standard", "fisheye"])
def test_interpolated_rays_match_exact_unprojection(model, rng):
    cam = camera(model)
    rays, valid = ray_map(cam)
    w, h = cam.image_size.cv
    px = rng.uniform([0, 0], [w - 1, h - 1], size=(5000, 2))
    col, row = np.floor(px[:, 0] + 0.5).astype(int), np.floor(px[:, 1] + 0.5).astype(int)
    inside = valid[row, col] & valid[row + 1, col] & valid[row, col + 1] & valid[row + 1, col + 1]
    u, v = (px[:, 0] + 0.5 - col)[:, None], (px[:, 1] + 0.5 - row)[:, None]
    interp = ((1 - u) * (1 - v) * rays[row, col] + u * (1 - v) * rays[row, col + 1]
              + (1 - u) * v * rays[row + 1, col] + u * v * rays[row + 1, col + 1])[inside]
    interp /= np.linalg.norm(interp, axis=1, keepdims=True)
    exact = cam.unproject(px[inside])
    angle = np.linalg.norm(np.cross(interp, exact), axis=1)
    assert inside.mean() > 0.9
    # The ray through a pixel is smooth at the scale of a pixel; bilinear interpolation of
    # unit rays (float32) stays within 1e-3 px (angle times focal length).
    assert (angle * cam.fx).max() < 1e-3


@pytest.mark.parametrize("model, spec", [("standard", "charuco:5x7:40mm:30mm:DICT_5X5_100"),
                                         ("fisheye", "circles:4x11:20mm:asym")])
def test_adaptive_supersampling_equals_full_supersampling(model, spec):
    size = ImageSize(320, 240)
    cam, board = camera(model, size), parse_board(spec)
    pose = random_board_poses(cam, board, 1, rng=np.random.default_rng(1))[0]
    options = RenderOptions(background="flat")
    full = RenderOptions(background="flat", adaptive=False)
    assert_array_equal(render_board(cam, board, pose, options=options), render_board(cam, board, pose, options=full))


def test_supersample_one_samples_pixel_centres():
    cam = camera("standard", ImageSize(320, 240))
    pose = facing(0.4, [0.08, 0.05, 0.0], roll_deg=20)
    image = render_board(cam, CHESS, pose, options=RenderOptions(supersample=1, background="flat"))
    assert set(np.unique(image).tolist()) == {25, 115, 225}  # black, background, white: no grey edges
    smooth = render_board(cam, CHESS, pose, options=RenderOptions(supersample=4, background="flat"))
    assert len(np.unique(smooth)) > 10


# --- geometry of the truth and of the field -------------------------------------------------
def test_fisheye_outside_the_field_is_background():
    cam = camera("fisheye")
    rays, valid = ray_map(cam)
    r_px = np.hypot(*(np.mgrid[0 : cam.image_size.height + 1, 0 : cam.image_size.width + 1][::-1]
                      - 0.5 - np.array([cam.cx, cam.cy])[:, None, None]))
    # undistortPoints clamps the distorted angle to 90 degrees: beyond r = f*pi/2 it returns
    # garbage, which the ray map must refuse (the image corners), and within it keep.
    assert not valid[r_px > cam.fx * np.pi / 2 + 1].any()
    assert valid[r_px < cam.fx * np.pi / 2 - 1].all()
    assert not valid[0, 0] and not valid[-1, -1]
    # A huge board right in front of the lens fills the field; the rest must stay background.
    board = parse_board("chessboard:9x6:200mm")
    pose = facing(0.05, [0.8, 0.5, 0.0])
    options = RenderOptions(background="flat", black_level=0, white_level=255, background_reflectance=0.5)
    image = render_board(cam, board, pose, options=options)
    pixel_ok = valid[:-1, :-1] & valid[1:, :-1] & valid[:-1, 1:] & valid[1:, 1:]
    assert (~pixel_ok).sum() > 1000
    assert (image[~pixel_ok] == 128).all()
    # ... and the truth lists no point where the renderer shows none.
    ids, corners = board_corners_px(cam, board, pose)
    assert 0 < len(ids) < board.n_points
    c = np.clip(np.round(corners).astype(int), 0, [cam.image_size.width - 1, cam.image_size.height - 1])
    assert pixel_ok[c[:, 1], c[:, 0]].all()


def test_board_behind_or_facing_away_shows_nothing():
    cam = camera("standard")
    options = RenderOptions(background="flat")
    blank = np.full(SMALL.shape, round(25 + 200 * 0.45), dtype=np.uint8)
    behind = Pose(np.eye(3), [-0.1, -0.07, -0.5])
    assert_array_equal(render_board(cam, CHESS, behind, options=options), blank)
    assert len(board_corners_px(cam, CHESS, behind)[0]) == 0
    # Seen from behind, the sheet is blank paper and none of its points counts as seen.
    back = facing(0.5, [0.08, 0.05, 0.0], tilt_deg=180.0)
    image = render_board(cam, CHESS, back, options=options)
    assert (image == 225).sum() > 10_000 and (image == 25).sum() == 0
    assert len(board_corners_px(cam, CHESS, back)[0]) == 0


def test_partly_visible_board():
    cam = camera("standard")
    board = parse_board("charuco:5x7:40mm:30mm:DICT_5X5_100")
    pose = facing(0.25, [0.2, 0.2, 0.0], roll_deg=8.0)  # the board extends off the top left
    ids, truth = board_corners_px(cam, board, pose)
    assert 0 < len(ids) < board.n_points
    w, h = SMALL.cv
    assert ((truth >= -0.5) & (truth <= [w - 0.5, h - 0.5])).all()
    corners, found, _, _ = cv2.aruco.CharucoDetector(board.cv_charuco()).detectBoard(render_board(cam, board, pose))
    found = found.ravel()
    assert set(found.tolist()) <= set(ids.tolist()) and len(found) >= 0.7 * len(ids)
    row = {int(i): k for k, i in enumerate(ids)}
    errors = np.linalg.norm(corners.reshape(-1, 2) - truth[[row[int(i)] for i in found]], axis=1)
    assert errors.mean() <= 0.15  # 30 mm markers at 640x480: see test_charuco_corners_agree_with_truth
    # With margin_px, points near the border drop out.
    assert len(board_corners_px(cam, board, pose, margin_px=30)[0]) < len(ids)


def test_random_partial_poses_show_at_least_a_quarter(rng):
    cam, board = camera("standard"), parse_board("charuco:5x7:40mm:30mm:DICT_5X5_100")
    counts = [len(board_corners_px(cam, board, p, margin_px=20)[0])
              for p in random_board_poses(cam, board, 30, rng=rng, fully_visible=False)]
    assert min(counts) >= math.ceil(0.25 * board.n_points)
    assert min(counts) < board.n_points  # some are cut off


def test_random_poses_are_visible_and_varied(rng):
    cam = camera("standard")
    result = random_board_poses(cam, CHESS, 18, rng=rng)
    w, h = SMALL.cv
    centres, tilts, normals, distances = [], [], [], []
    x0, y0, x1, y1 = CHESS.extent_m()
    q = CHESS.quiet_zone_m
    outline = np.array([[x0 - q, y0 - q, 0], [x1 + q, y0 - q, 0], [x1 + q, y1 + q, 0], [x0 - q, y1 + q, 0]])
    for pose in result:
        ids, corners = board_corners_px(cam, CHESS, pose, margin_px=20)
        assert len(ids) == CHESS.n_points
        px = cam.project_from(outline, pose)
        assert ((px >= -0.5) & (px <= [w - 0.5, h - 0.5])).all()
        centres.append(cam.project_from([[(x0 + x1) / 2, (y0 + y1) / 2, 0]], pose)[0])
        tilts.append(math.degrees(tilt_angle(pose)))
        normals.append(pose.R[:2, 2])
        distances.append(pose.apply([[(x0 + x1) / 2, (y0 + y1) / 2, 0]])[0, 2])
    cells = {(min(2, int(3 * (x + 0.5) / w)), min(2, int(3 * (y + 0.5) / h))) for x, y in centres}
    assert len(cells) >= 8  # centres spread over the image, corners included
    normals = np.array(normals)
    assert (normals.min(axis=0) < -0.2).all() and (normals.max(axis=0) > 0.2).all()  # tilts about both axes
    assert max(tilts) > 30
    assert max(distances) / min(distances) > 1.8


def test_random_poses_for_fisheye_stay_in_the_field(rng):
    cam = camera("fisheye")
    for pose in random_board_poses(cam, CHESS, 6, rng=rng):
        assert len(board_corners_px(cam, CHESS, pose, margin_px=20)[0]) == CHESS.n_points


@pytest.mark.parametrize("kwargs, match", [
    ({"n": 0}, "n: expected a positive number"),
    ({"rng": None}, "rng: expected a Generator"),
    ({"distance_m": -1.0}, r"distance_m: expected a number > 0"),
    ({"distance_m": (0.5, 0.2)}, r"distance_m\[1\]: expected a number >= 0.5"),
    ({"distance_m": (0.1, 0.2, 0.3)}, "distance_m: expected a distance or a"),
    ({"max_tilt_deg": 90}, r"max_tilt_deg: expected a number in \[0, 85\]"),
    ({"max_roll_deg": -1}, r"max_roll_deg: expected a number in \[0, 180\]"),
    ({"margin_px": -2}, "margin_px: expected a number >= 0"),
    ({"distance_m": 0.05}, "found no pose in which the camera sees the board"),
])
def test_random_poses_errors(kwargs, match):
    args = {"n": 2, "rng": np.random.default_rng(0)} | kwargs
    n = args.pop("n")
    with pytest.raises(InputError, match=match):
        random_board_poses(camera(), CHESS, n, **args)


def test_board_corners_px_errors():
    with pytest.raises(InputError, match="margin_px: expected a number >= 0"):
        board_corners_px(camera(), CHESS, Pose.identity(), margin_px=-1)
    with pytest.raises(InputError, match="board: expected a Board, got str"):
        board_corners_px(camera(), "chessboard:9x6:20mm", Pose.identity())


# --- cameras ---------------------------------------------------------------------------------
@pytest.mark.parametrize("model", list(LensModel))
def test_demo_cameras_are_realistic(model):
    big = demo_camera(model)
    small = demo_camera(model, image_size=SMALL)
    assert big.model is model and big.dist.size == model.n_dist
    assert_allclose(small.fx, big.fx / 2, rtol=1e-12)
    if model is LensModel.FISHEYE:
        # about 170 degrees across; the corners fall outside the field
        assert 160 < big.fov_deg()[0] < 180
        assert not ray_map(small)[1][0, 0]
    else:
        assert 65 < big.fov_deg()[0] < 80
        # distortion monotonic out to the image corners: the whole image un-projects
        assert ray_map(small)[1].all()


@pytest.mark.parametrize("model", ["rational", "thin-prism", "tilted"])
def test_other_lens_models_render_at_their_truth(model):
    cam = camera(model)
    pose = poses(model, CHESS.spec, 1, 11)[0]
    errors = errors_in_order(detect_chessboard(render_board(cam, CHESS, pose), CHESS),
                             board_corners_px(cam, CHESS, pose)[1])
    assert errors.mean() <= 0.1  # as for the standard model


def test_demo_camera_errors():
    with pytest.raises(InputError, match="model: unknown lens model 'pinhole'"):
        demo_camera("pinhole")
    with pytest.raises(InputError, match="image_size: expected a ImageSize, got tuple"):
        demo_camera(image_size=(640, 480))


# --- options and their effects -------------------------------------------------------------
@pytest.mark.parametrize("kwargs, match", [
    ({"supersample": 0}, "RenderOptions.supersample: expected an integer from 1 to 16, got 0"),
    ({"supersample": 2.5}, "RenderOptions.supersample: expected an integer"),
    ({"supersample": True}, "RenderOptions.supersample: expected an integer"),
    ({"blur_sigma_px": -1}, r"RenderOptions.blur_sigma_px: expected a number in \[0, 50\], got -1"),
    ({"noise_sigma": float("nan")}, "RenderOptions.noise_sigma: expected a number in"),
    ({"noise_sigma": "loud"}, "RenderOptions.noise_sigma: expected a number in"),
    ({"black_level": 300}, "RenderOptions.black_level"),
    ({"white_level": 20}, r"RenderOptions.white_level: must be above black_level \(25\), got 20"),
    ({"lighting_gradient": 1.5}, "RenderOptions.lighting_gradient"),
    ({"vignetting": 1.0}, r"RenderOptions.vignetting: expected a number in \[0, 1\)"),
    ({"background": "sky"}, "RenderOptions.background: expected one of flat, texture, got 'sky'"),
    ({"background_reflectance": 2}, "RenderOptions.background_reflectance"),
])
def test_render_options_validation(kwargs, match):
    with pytest.raises(InputError, match=match):
        RenderOptions(**kwargs)


@pytest.mark.parametrize("which, match", [
    ("camera", "camera: expected a CameraModel, got str"),
    ("board", "board: expected a Board, got str"),
    ("cam_from_board", "cam_from_board: expected a Pose, got ndarray"),
    ("options", "options: expected a RenderOptions, got dict"),
    ("rng", "rng: expected a Generator, got int"),
])
def test_render_board_argument_errors(which, match):
    args = {"camera": camera(), "board": CHESS, "cam_from_board": Pose.identity(), "options": RenderOptions(),
            "rng": np.random.default_rng(0)}
    args[which] = {"camera": "cam", "board": "chessboard:9x6:20mm", "cam_from_board": np.eye(4),
                   "options": {}, "rng": 7}[which]
    with pytest.raises(InputError, match=match):
        render_board(args["camera"], args["board"], args["cam_from_board"], options=args["options"], rng=args["rng"])


def _empty_view(cam: CameraModel, **options) -> np.ndarray:
    """The image of a board behind the camera: background only."""
    return render_board(cam, CHESS, Pose(np.eye(3), [0, 0, -1]), options=RenderOptions(background="flat", **options),
                        rng=np.random.default_rng(4)).astype(float)


def test_lighting_vignetting_noise_and_blur():
    cam = camera("standard", ImageSize(160, 120))
    base = 25 + 200 * 0.45
    vignetted = _empty_view(cam, vignetting=0.3)
    # centre about undimmed, the farthest corner dimmed by 30 % (within rounding)
    assert abs(vignetted[round(cam.cy), round(cam.cx)] - base) <= 0.5
    assert abs(vignetted.min() - 0.7 * base) <= 1.0
    lit = _empty_view(cam, lighting_gradient=0.4)
    assert_allclose(lit.max() / lit.min(), 1.2 / 0.8, rtol=0.02)  # 1 +- 0.2 across the image
    noisy = _empty_view(cam, noise_sigma=5.0)
    assert_allclose((noisy - base).std(), 5.0, rtol=0.05)  # 19200 samples: std within 1 %
    pose = facing(0.3, [0.08, 0.05, 0.0], roll_deg=10)
    sharp = render_board(cam, CHESS, pose).astype(float)
    blurred = render_board(cam, CHESS, pose, options=RenderOptions(blur_sigma_px=2.0)).astype(float)
    assert np.abs(np.diff(blurred, axis=1)).max() < 0.6 * np.abs(np.diff(sharp, axis=1)).max()


def test_textured_background_is_seeded():
    cam = camera("standard", ImageSize(160, 120))
    behind = Pose(np.eye(3), [0, 0, -1])
    a = render_board(cam, CHESS, behind, rng=np.random.default_rng(1))
    b = render_board(cam, CHESS, behind, rng=np.random.default_rng(1))
    c = render_board(cam, CHESS, behind, rng=np.random.default_rng(2))
    assert_array_equal(a, b)
    assert (a != c).mean() > 0.5
    assert a.std() > 10  # a texture, not a flat grey
    assert_array_equal(render_board(cam, CHESS, behind), render_board(cam, CHESS, behind))  # rng=None: seed 0


# --- data sets and the truth file -----------------------------------------------------------
def _options() -> RenderOptions:
    return RenderOptions(noise_sigma=2.0, lighting_gradient=0.2, vignetting=0.1)


def test_calibration_set_round_trip_and_determinism(tmp_path):
    cam = camera("standard", ImageSize(320, 240))
    seen = []
    made = render_calibration_set(cam, CHESS, tmp_path / "a", n_views=3, seed=7, options=_options(),
                                  progress=seen.append)
    assert [v.name for v in seen] == ["view_000.png", "view_001.png", "view_002.png"]
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["truth.json", *[v.name for v in seen]]
    loaded = load_truth(tmp_path / "a" / "truth.json")
    assert isinstance(loaded, SyntheticSet) and loaded.folder == tmp_path / "a"
    assert json.loads((tmp_path / "a" / "truth.json").read_text())["format"] == TRUTH_FORMAT
    assert loaded.board == CHESS and loaded.options == _options() and loaded.seed == 7
    assert loaded.camera.model is cam.model and loaded.camera.image_size == cam.image_size
    assert_allclose(loaded.camera.K, cam.K, rtol=0, atol=0)
    assert_allclose(loaded.camera.dist, cam.dist, rtol=0, atol=0)
    for a, b, path in zip(made.views, loaded.views, loaded.image_paths, strict=True):
        assert a.name == b.name
        assert_allclose(b.cam_from_board.R, a.cam_from_board.R, rtol=0, atol=1e-15)
        assert_allclose(b.cam_from_board.t, a.cam_from_board.t, rtol=0, atol=1e-15)
        assert_array_equal(b.ids, a.ids)
        assert_allclose(b.corners_px, board_corners_px(cam, CHESS, a.cam_from_board)[1], rtol=0, atol=1e-12)
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        assert image.shape == cam.image_size.shape and image.dtype == np.uint8
    # Same seed, same bytes; another seed, other images.
    render_calibration_set(cam, CHESS, tmp_path / "b", n_views=3, seed=7, options=_options())
    render_calibration_set(cam, CHESS, tmp_path / "c", n_views=3, seed=8, options=_options())
    for name in ["truth.json", "view_000.png", "view_002.png"]:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    assert (tmp_path / "a" / "view_000.png").read_bytes() != (tmp_path / "c" / "view_000.png").read_bytes()
    # Given poses are rendered in order; the folder may be passed instead of the file.
    again = render_calibration_set(cam, CHESS, tmp_path / "d", poses=[made.views[1].cam_from_board], seed=7)
    assert len(load_truth(tmp_path / "d").views) == 1
    assert_array_equal(again.views[0].corners_px, made.views[1].corners_px)


def test_truth_keeps_a_circle_diameter(tmp_path):
    board = Board(BoardKind.CIRCLES, 4, 5, 0.02, diameter_m=0.008)
    render_calibration_set(camera("standard", ImageSize(320, 240)), board, tmp_path, n_views=1)
    assert load_truth(tmp_path).board.circle_diameter_m == 0.008


def test_render_calibration_set_errors(tmp_path, monkeypatch):
    cam = camera("standard", ImageSize(160, 120))
    pose = facing(0.5, [0.08, 0.05, 0])
    cases = set_argument_cases(pose, "n_views", "views")
    for kwargs, match in cases:
        with pytest.raises(InputError, match=match):
            render_calibration_set(cam, CHESS, tmp_path, **kwargs)
    (tmp_path / "file").write_text("")
    with pytest.raises(InputError, match="cannot create it"):
        render_calibration_set(cam, CHESS, tmp_path / "file" / "sub", poses=[pose])

    assert_refuses_writes(monkeypatch, ("view_000.png", "truth.json"),
                          lambda: render_calibration_set(cam, CHESS, tmp_path / "out", poses=[pose]))
    assert not list((tmp_path / "out").glob(".*.tmp"))



def test_load_truth_errors(tmp_path):
    with pytest.raises(InputError, match="cannot read it"):
        load_truth(tmp_path / "missing.json")
    path = tmp_path / "truth.json"
    cases = [
        ("{not json", FileFormatError, "not valid JSON"),
        ('{"format": "other/2"}', FileFormatError, "expected format 'epipolar.synth-truth/1', got 'other/2'"),
        ("[1, 2]", FileFormatError, "expected format .* got 'list'"),
        (json.dumps({"format": TRUTH_FORMAT}), FileFormatError, "missing field 'camera'"),
    ]
    good = render_calibration_set(camera("standard", ImageSize(160, 120)), CHESS, tmp_path / "good",
                                  poses=[facing(0.5, [0.08, 0.05, 0])]).to_dict()
    bad_k = json.loads(json.dumps(good))
    bad_k["camera"]["K"] = [[1, 0], [0, 1]]
    no_spec = json.loads(json.dumps(good))
    del no_spec["board"]["spec"]
    bad_option = json.loads(json.dumps(good))
    bad_option["options"]["supersample"] = 99
    cases += [
        (json.dumps(bad_k), FileFormatError, "CameraModel.K: expected a 3x3 matrix"),
        (json.dumps(no_spec), FileFormatError, "'board' has no 'spec' string"),
        (json.dumps(bad_option), FileFormatError, "RenderOptions.supersample"),
    ]
    for text, kind, match in cases:
        path.write_text(text)
        with pytest.raises(kind, match=match):
            load_truth(path)


# --- command line ----------------------------------------------------------------------------
def test_cli_render(tmp_path, capsys):
    assert main(["render", "--board", "chessboard:9x6:20mm", "-o", str(tmp_path), "--views", "3",
                 "--size", "640x480"]) == 0
    out = capsys.readouterr().out
    assert str(tmp_path) in out and "view_000.png ... view_002.png" in out and "truth.json" in out
    truth = load_truth(tmp_path)
    assert len(truth.views) == 3 and all(p.is_file() for p in truth.image_paths)
    assert truth.camera.image_size == SMALL and truth.options.noise_sigma == 1.0
    assert all(len(v.ids) == 54 for v in truth.views)


def test_cli_render_partial_fisheye(tmp_path):
    assert main(["render", "--board", "charuco:5x7:40mm:30mm:DICT_5X5_100", "-o", str(tmp_path), "--views", "2",
                 "--size", "320x240", "--model", "fisheye", "--partial", "--noise", "0", "--blur", "0.5",
                 "--supersample", "2", "--seed", "3"]) == 0
    truth = load_truth(tmp_path)
    assert truth.camera.model is LensModel.FISHEYE and truth.seed == 3
    assert truth.options == RenderOptions(supersample=2, blur_sigma_px=0.5, noise_sigma=0.0)


@pytest.mark.parametrize("args", [
    ["--size", "640"],
    ["--model", "pinhole"],
    ["--views", "0"],
    ["--board", "chessboard:9x6"],
    ["--noise", "-1"],
])
def test_cli_render_usage_errors(tmp_path, args, capsys):
    argv = ["render", "--board", "chessboard:9x6:20mm", "-o", str(tmp_path), *args]
    assert main(argv) == 2
    assert "Invalid value" in capsys.readouterr().err
    assert not (tmp_path / "truth.json").exists()


def test_cli_render_needs_a_board(tmp_path):
    assert main(["render", "-o", str(tmp_path)]) == 2


def test_cli_render_help_teaches_by_example(capsys):
    assert main(["render", "--help"]) == 0
    out = capsys.readouterr().out
    assert "epipolar render --board chessboard:9x6:25mm -o synth/" in out
    assert "--partial" in out
