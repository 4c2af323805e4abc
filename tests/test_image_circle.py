"""The image circle of a circular fisheye: measured from the views, left out of the grade, kept in the file."""

from __future__ import annotations

import glob
import json
import math
from dataclasses import replace

import cv2
import numpy as np
import pytest

from conftest import camera, data_dir, poses, truth_detections
from epipolar.calibration.image_circle import image_circle_of
from epipolar.calibration.mono import calibrate_camera
from epipolar.calibration.types import CalibrationOptions
from epipolar.calibration.uncertainty import uncertainty_map
from epipolar.cli import main
from epipolar.core.camera import ImageCircle, ImageSize
from epipolar.core.errors import FileFormatError, InputError
from epipolar.detection.types import THUMBNAIL_PX, Detection, DetectionStatus, thumbnail_of
from epipolar.io.camera_file import camera_from_dict, camera_to_dict, load_calibration, save_camera
from epipolar.targets.board import parse_board

SIZE = ImageSize(960, 600)


def disc_views(n: int, centre: tuple[float, float], radius: float, rng: np.random.Generator, *, black: int = 9,
               size: ImageSize = SIZE) -> list[np.ndarray]:
    """``n`` grey views of a textured scene seen through a disc, the rest of the sensor at ``black``."""
    h, w = size.height, size.width
    yy, xx = np.mgrid[0:h, 0:w]
    inside = np.hypot(xx - centre[0], yy - centre[1]) <= radius
    views = []
    for _ in range(n):
        scene = cv2.GaussianBlur(rng.uniform(60, 250, (h, w)).astype(np.float32), (0, 0), 4)
        img = np.where(inside, scene, black + rng.normal(0, 1.0, (h, w))).clip(0, 255).astype(np.uint8)
        views.append(img)
    return views


def test_a_disc_is_found_where_every_view_is_dark_outside_it(rng):
    views = disc_views(6, (470.0, 305.0), 380.0, rng)
    circle = image_circle_of([thumbnail_of(v) for v in views], SIZE)
    assert circle is not None
    assert np.hypot(*(circle.centre_px - [470.0, 305.0])) < 8.0  # a thumbnail pixel is 6 image pixels
    assert abs(circle.radius_px - 380.0) < 8.0


def test_a_lit_image_and_dark_corners_that_are_no_rim_have_no_circle(rng):
    h, w = SIZE.height, SIZE.width
    lit = [cv2.GaussianBlur(rng.uniform(60, 250, (h, w)).astype(np.float32), (0, 0), 4).astype(np.uint8)
           for _ in range(5)]
    assert image_circle_of([thumbnail_of(v) for v in lit], SIZE) is None
    # strong vignetting: the corners fall off smoothly to near black, no sharp rim
    yy, xx = np.mgrid[0:h, 0:w]
    fall = np.clip(1.0 - (np.hypot(xx - w / 2, yy - h / 2) / (0.62 * math.hypot(w, h))) ** 4, 0.0, 1.0)
    vignetted = [(v * fall).astype(np.uint8) for v in lit]
    assert image_circle_of([thumbnail_of(v) for v in vignetted], SIZE) is None
    # one dark wall in every view inside an otherwise lit image
    walled = [v.copy() for v in lit]
    for v in walled:
        v[:, :200] = 8
    assert image_circle_of([thumbnail_of(v) for v in walled], SIZE) is None


def test_no_thumbnails_or_odd_ones_give_no_circle():
    assert image_circle_of([], SIZE) is None
    assert image_circle_of([None, None], SIZE) is None
    assert image_circle_of([np.zeros((4, 4), np.uint8)], SIZE) is None
    assert image_circle_of([np.zeros((100, 160), np.uint8)] * 3, SIZE) is None  # all black: no contrast


def test_the_image_circle_value_refuses_nonsense():
    with pytest.raises(InputError):
        ImageCircle(np.array([1.0, 2.0]), -3.0)
    with pytest.raises(InputError):
        ImageCircle(np.array([np.nan, 2.0]), 3.0)
    c = ImageCircle(np.array([10.0, 20.0]), 5.0)
    assert c.contains([[10, 24], [10, 26]]).tolist() == [True, False]
    assert np.allclose(c.nearest_inside([[10, 40]]), [[10, 25]])
    assert c.scaled(2.0).radius_px == 10.0


def _fisheye_with_disc(radius: float) -> tuple:
    cam = camera("fisheye", SIZE)
    return replace(cam, image_circle=ImageCircle(np.array([cam.cx, cam.cy]), radius)), cam


def test_the_map_leaves_the_dark_out_of_its_figures_and_of_the_share_outside_the_field(rng):
    board = parse_board("chessboard:9x6:30mm")
    cam = camera("fisheye", SIZE)
    dets = truth_detections(cam, board, poses("fisheye", "chessboard:9x6:30mm", 20, 3, SIZE), rng, 0.1)
    calib = calibrate_camera(dets, board, options=CalibrationOptions(model="fisheye", holdout_folds=3))
    radius = 0.45 * SIZE.width
    lit_cam = replace(calib.camera, image_circle=ImageCircle(np.array([calib.camera.cx, calib.camera.cy]), radius))
    plain, dark = uncertainty_map(calib.camera), uncertainty_map(lit_cam)
    assert plain.dark_fraction == 0.0 and dark.dark_fraction > 0.1
    lit = dark.lit_cells()
    assert not np.any(np.isfinite(dark.sigma_px[~lit]))  # nothing judged in the dark
    assert np.allclose(dark.sigma_px[lit], plain.sigma_px[lit], equal_nan=True)
    assert dark.outside_fraction <= plain.outside_fraction
    assert dark.worst_px <= plain.worst_px
    # the target's share is of the cells the lens lights
    limit = float(np.nanmax(dark.sigma_px))
    assert dark.fraction_below(limit) == 1.0
    assert plain.fraction_below(limit) < 1.0


def _calibrated_with_disc(rng, n_views: int):
    """A fisheye calibrated from ``n_views`` projected views, told its image circle (0.45 of the width)."""
    board = parse_board("chessboard:9x6:30mm")
    cam = camera("fisheye", SIZE)
    dets = truth_detections(cam, board, poses("fisheye", "chessboard:9x6:30mm", n_views, 3, SIZE), rng, 0.1)
    circle = ImageCircle(np.array([cam.cx, cam.cy]), 0.45 * SIZE.width)
    return calibrate_camera(dets, board, options=CalibrationOptions(model="fisheye", holdout_folds=3,
                                                                    image_circle=circle)), circle


def test_calibrate_takes_the_circle_given_and_the_grade_says_so(rng):
    calib, circle = _calibrated_with_disc(rng, 20)
    assert calib.camera.image_circle == circle
    notes = [r for r in calib.reasons if r.code == "image-circle"]
    assert len(notes) == 1 and "dark in every view" in notes[0].message
    assert calib.uncertainty is not None and calib.uncertainty.image_circle == circle


def test_calibrate_measures_the_circle_from_the_detections_thumbnails(rng):
    board = parse_board("chessboard:9x6:30mm")
    cam = camera("fisheye", SIZE)
    dets = truth_detections(cam, board, poses("fisheye", "chessboard:9x6:30mm", 12, 3, SIZE), rng, 0.1)
    views = disc_views(len(dets), (cam.cx, cam.cy), 0.45 * SIZE.width, rng)
    dets = [d.replace(thumbnail=thumbnail_of(v)) for d, v in zip(dets, views)]
    calib = calibrate_camera(dets, board, options=CalibrationOptions(model="fisheye", holdout_folds=3))
    c = calib.camera.image_circle
    assert c is not None and abs(c.radius_px - 0.45 * SIZE.width) < 8


def test_the_circle_goes_into_the_camera_file_and_comes_back(tmp_path, rng):
    lit, _ = _fisheye_with_disc(400.0)
    back = camera_from_dict(json.loads(json.dumps(camera_to_dict(lit), default=float)), where="t")
    assert back.image_circle == lit.image_circle
    calib, circle = _calibrated_with_disc(rng, 12)
    path = save_camera(tmp_path / "fisheye.json", calib)
    again = load_calibration(path)
    assert again.camera.image_circle == circle
    assert again.uncertainty is not None and again.uncertainty.image_circle == circle
    assert again.uncertainty.dark_fraction == pytest.approx(calib.uncertainty.dark_fraction)


@pytest.mark.parametrize("value", [{"centre_px": [1, 2]}, {"centre_px": [1, 2], "radius_px": -1},
                                   {"centre_px": [1], "radius_px": 5}, "disc", {"centre_px": [1e400, 2], "radius_px": 3}])
def test_a_damaged_circle_in_a_camera_file_is_refused_by_name(value):
    data = json.loads(json.dumps(camera_to_dict(camera("fisheye", SIZE)), default=float))
    data["image_circle"] = value
    with pytest.raises(FileFormatError, match="image_circle"):
        camera_from_dict(data, where="cam.json")


def test_a_detection_keeps_its_thumbnail_through_the_cache_and_a_damaged_one_is_dropped():
    img = np.tile(np.arange(0, 250, 0.25, dtype=np.float32)[:960], (600, 1)).astype(np.uint8)
    thumb = thumbnail_of(img)
    assert max(thumb.shape) == THUMBNAIL_PX
    det = Detection(name="a.png", status=DetectionStatus.NO_BOARD, image_size=SIZE, thumbnail=thumb)
    back = Detection.from_dict(json.loads(json.dumps(det.to_dict())))
    assert back.thumbnail is not None and np.array_equal(back.thumbnail, thumb)
    for bad in ({"shape": [100, 160], "png_b64": "!!!"}, {"shape": [1, 1], "png_b64": det.to_dict()["thumbnail"]["png_b64"]},
                {"png_b64": "A" * 10**6}, "x"):
        rec = det.to_dict()
        rec["thumbnail"] = bad
        assert Detection.from_dict(rec).thumbnail is None


def test_the_fisheye_sets_disc_is_found_and_the_other_real_sets_have_none():
    folder = data_dir("fisheye_stereo_sourishg")
    thumbs = [thumbnail_of(cv2.imread(f, cv2.IMREAD_GRAYSCALE)) for f in sorted(glob.glob(str(folder / "left*.jpg")))]
    circle = image_circle_of(thumbs, SIZE)
    assert circle is not None
    # the lens's rim, about the principal point cv2.fisheye finds (471, 306): SOURCES.md
    assert np.hypot(*(circle.centre_px - [471.4, 305.8])) < 15
    assert 360 < circle.radius_px < 410
    sample = data_dir("opencv_stereo_sample")
    files = sorted(glob.glob(str(sample / "*.jpg")))
    thumbs = [thumbnail_of(cv2.imread(f, cv2.IMREAD_GRAYSCALE)) for f in files]
    assert image_circle_of(thumbs, ImageSize(640, 480)) is None


def test_a_session_does_not_stop_while_its_verdict_asks_for_more_views():
    from epipolar.calibration.capture_rules import Target, may_stop
    from epipolar.core.quality import Reason, Severity, Verdict

    target = Target.parse("0.3px@95%")
    few = Reason("few-views", Severity.WARNING, "only 5 views were usable")
    rig_few = Reason("left-few-views", Severity.WARNING, "left camera: only 5 views were usable")
    other = Reason("tilt-low", Severity.WARNING, "tilt")
    assert may_stop(0.2, target, Verdict.USABLE, [other])
    assert not may_stop(0.2, target, Verdict.USABLE, [few])
    assert not may_stop(0.2, target, Verdict.USABLE, [rig_few])
    assert not may_stop(0.2, target, Verdict.POOR, [other])
    assert not may_stop(0.4, target, Verdict.GOOD, [])


def test_the_simulated_fisheye_lights_the_disc_its_truth_maps_rays_to():
    from epipolar.apps.capture_sim import lit_disc
    from epipolar.calibration.lens_field import unproject_in_field
    from epipolar.core.camera import CameraModel

    assert lit_disc(camera("standard", SIZE)) is None
    assert lit_disc(camera("fisheye", SIZE)) is None  # the demo fisheye maps rays to the whole image
    # the fisheye set's lens as cv2.fisheye fits it (SOURCES.md): its polynomial folds at 90.8°, 338 px out
    K = np.array([[227.4, 0, 471.4], [0, 226.6, 305.8], [0, 0, 1]])
    folding = CameraModel(SIZE, "fisheye", K, np.array([0.0254, -0.0255, 0.0223, -0.0080]))
    disc = lit_disc(folding)
    assert disc is not None and 330 < disc.radius_px < 340
    _, ok = unproject_in_field(folding, disc.centre_px + np.array([[0.0, disc.radius_px - 3.0], [disc.radius_px - 3, 0]]))
    assert ok.all()
    _, ok = unproject_in_field(folding, disc.centre_px + np.array([[disc.radius_px + 3, 0.0]]))
    assert not ok.any()
    smaller = replace(folding, image_circle=ImageCircle(disc.centre_px, 300.0))
    assert lit_disc(smaller).radius_px == 300.0


def test_a_board_past_the_rim_of_the_image_circle_is_not_in_view():
    from epipolar.calibration.capture_poses import holdable_poses, in_view, place_board

    board = parse_board("chessboard:9x6:30mm")
    cam = camera("fisheye", SIZE)
    hp = place_board(cam, board, (0.2, 0.5), 0.3, 0.0, 0.0)
    assert hp is not None and in_view(cam, board, hp.cam_from_board)
    small = replace(cam, image_circle=ImageCircle(np.array([cam.cx, cam.cy]), 0.25 * SIZE.width))
    assert not in_view(small, board, hp.cam_from_board)  # the sheet's left part is in the dark
    inside = holdable_poses(small, board)
    assert inside and len(inside) < len(holdable_poses(cam, board))
    for p in inside:  # every candidate's sheet lies within the disc
        assert in_view(replace(small, image_circle=ImageCircle(small.image_circle.centre_px,
                                                               small.image_circle.radius_px + 1)),
                       board, p.cam_from_board, margin_px=0.0)


def test_fisheye_terms_hold_the_last_kannala_brandt_terms_at_zero(rng):
    with pytest.raises(InputError, match="fisheye_terms"):
        CalibrationOptions(model="standard", fisheye_terms=3)
    with pytest.raises(InputError, match="fisheye_terms"):
        CalibrationOptions(model="fisheye", fisheye_terms=5)
    board = parse_board("chessboard:9x6:30mm")
    cam = camera("fisheye", SIZE)
    dets = truth_detections(cam, board, poses("fisheye", "chessboard:9x6:30mm", 15, 3, SIZE), rng, 0.1)
    two = calibrate_camera(dets, board, options=CalibrationOptions(model="fisheye", holdout_folds=3, fisheye_terms=2))
    assert np.all(two.camera.dist[2:] == 0.0) and np.all(two.dist_std[2:] == 0.0)
    assert two.rms_px < 0.2 and np.all(two.dist_std[:2] > 0)
    assert main(["calibrate", "--board", board.spec, "--fisheye-terms", "3", "-o", "/dev/null", "x.png"]) == 2


def test_the_fisheye_sets_four_terms_are_too_rich_and_three_cover_its_disc():
    from epipolar.detection.detect import detect_images

    folder = data_dir("fisheye_stereo_sourishg")
    board = parse_board("chessboard:9x6:24.23mm")
    dets = detect_images(sorted(glob.glob(str(folder / "left*.jpg"))), board, workers=1)
    four = calibrate_camera(dets, board, options=CalibrationOptions(model="fisheye"))
    rich = [r for r in four.reasons if r.code == "model-too-rich"]
    assert rich and "--fisheye-terms 3" in rich[0].message
    assert any(r.code == "outside-field" and r.severity.value == "problem" for r in four.reasons)
    three = calibrate_camera(dets, board, options=CalibrationOptions(model="fisheye", fisheye_terms=3))
    assert three.camera.dist[3] == 0.0
    assert three.uncertainty is not None and three.uncertainty.outside_fraction < 0.005
    assert three.holdout_rms_px < 1.05 * four.holdout_rms_px  # the same prediction of views left out
    assert three.verdict.value != "poor"


def test_fisheye_terms_auto_walks_down_to_the_terms_whose_field_covers_the_disc():
    """The fisheye set's right camera: 4 and 3 terms fold inside its disc, and the 4-term verdict names no simpler
    fit (its nested 3-term one folds too); --fisheye-terms auto walks on down."""
    from epipolar.calibration.model_choice import calibrate_auto
    from epipolar.detection.detect import detect_images

    folder = data_dir("fisheye_stereo_sourishg")
    board = parse_board("chessboard:9x6:24.23mm")
    dets = detect_images(sorted(glob.glob(str(folder / "right*.jpg"))), board, workers=1)
    opts = CalibrationOptions(model="fisheye", holdout_folds=3)
    said: list[str] = []
    chosen = calibrate_auto(dets, board, options=opts, progress=said.append)
    assert "--fisheye-terms auto: trying the fisheye model" in said
    note = next(r for r in chosen.reasons if r.code == "model-auto")
    assert note.message.startswith("--fisheye-terms auto chose the fisheye model with ")
    assert "the fisheye model maps no ray to " in note.message  # why 4 terms were passed over
    assert chosen.camera.dist[3] == 0.0 and chosen.camera.dist[2] == 0.0
    assert chosen.uncertainty is not None and chosen.uncertainty.outside_fraction <= 0.005
    assert chosen.verdict.value != "poor"
    assert not any(r.code == "outside-field" and r.severity.value != "info" for r in chosen.reasons)
    # the 4-term verdict alone: poor for its field, and it says how to ask for fewer terms
    four = calibrate_camera(dets, board, options=opts)
    field = next(r for r in four.reasons if r.code == "outside-field")
    assert four.verdict.value == "poor" and "use fewer fisheye terms (--fisheye-terms N, or auto to find how " \
        "many)" in field.message
    corners = next(r for r in four.reasons if r.code == "corners-uncovered")
    assert "uncertain by no ray" not in corners.message and "the model maps no ray to the rim" in corners.message


def test_auto_keeps_the_candidate_with_the_most_field_when_every_one_folds(monkeypatch):
    """The choice rule alone: passed over for model-too-rich or an outside-field warning; when no candidate is
    left, the one that maps rays to the most of the region, said so."""
    from epipolar.calibration import model_choice
    from epipolar.core.quality import Reason, Severity

    board = parse_board("chessboard:9x6:30mm")
    real = calibrate_camera(truth_detections(camera("fisheye", SIZE), board,
                                             poses("fisheye", "chessboard:9x6:30mm", 12, 3, SIZE),
                                             np.random.default_rng(4), 0.1), board,
                            options=CalibrationOptions(model="fisheye", holdout_folds=3))
    assert real.uncertainty is not None
    share = {4: 0.20, 3: 0.04, 2: 0.09, 1: 0.06}  # every one above the 0.5 % warning

    def folding(dets, board, *, options, progress=None):
        u = replace(real.uncertainty, outside_fraction=share[options.fisheye_terms])
        fold = Reason("outside-field", Severity.WARNING, "the lens model is not valid in part of the disc")
        return replace(real, uncertainty=u, reasons=(fold,), simpler_model=None)

    monkeypatch.setattr(model_choice, "calibrate_camera", folding)
    tried: list[str] = []
    chosen = model_choice.calibrate_auto([], board, options=CalibrationOptions(model="fisheye"),
                                         progress=tried.append)
    assert len(tried) == 4 and chosen.uncertainty.outside_fraction == 0.04
    note = next(r for r in chosen.reasons if r.code == "model-auto")
    assert "chose the fisheye model with 3 terms (k1..k3)" in note.message
    assert "maps rays to the most of it" in note.message and "maps no ray to 20.0 %" in note.message
    assert "with 1 term (k1) maps no ray to 6.0 %" in note.message  # every candidate passed over is said
    # a candidate with only a sliver of no ray (a note) is not passed over
    share[4] = 0.001

    def sliver(dets, board, *, options, progress=None):
        out = folding(dets, board, options=options)
        if options.fisheye_terms == 4:
            return replace(out, reasons=(Reason("outside-field", Severity.INFO, "a sliver"),))
        return out

    monkeypatch.setattr(model_choice, "calibrate_camera", sliver)
    tried.clear()
    first = model_choice.calibrate_auto([], board, options=CalibrationOptions(model="fisheye"), progress=tried.append)
    assert len(tried) == 1 and "chose the fisheye model:" in next(r.message for r in first.reasons
                                                                  if r.code == "model-auto")


def test_fisheye_terms_auto_on_the_command_line_goes_with_a_fisheye_and_a_board(tmp_path, capsys):
    assert main(["calibrate", "--board", "chessboard:9x6:30mm", "--fisheye-terms", "auto", "-o",
                 str(tmp_path / "c.json"), "x.png"]) == 2
    assert "--fisheye-terms goes with --model fisheye" in capsys.readouterr().err
    pts = tmp_path / "cube.csv"  # units in the column names
    pts.write_text("id,x_mm,y_mm,z_mm\n" + "".join(f"{k},{k % 2},{k // 2 % 2},{k // 4}\n" for k in range(8)))
    assert main(["calibrate", "--board", f"points3d:{pts}", "--model", "fisheye", "--fisheye-terms", "auto", "-o",
                 str(tmp_path / "c.json"), "x.png"]) == 2
    assert "--fisheye-terms auto chooses among board calibrations" in capsys.readouterr().err
    assert main(["calibrate", "--board", "chessboard:9x6:30mm", "--fisheye-terms", "5", "-o",
                 str(tmp_path / "c.json"), "x.png"]) == 2
