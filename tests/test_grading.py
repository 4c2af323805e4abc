"""One grade from one rule (issue 22): the lens model's field, the figures of the use region computed once,
models richer than the views determine, ``--model auto``, and the CLI's printing of them.

Small worlds (640x480, 12-16 views) so the suite stays quick; the 20-seed honesty study and the real
sets' figures are in ``bench/grading.py``.
"""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from numpy.testing import assert_allclose

from conftest import data_dir
from epipolar.calibration.grading import GradeOptions, grade_calibration, judge_region, order_reasons
from epipolar.calibration.lens_field import field_limit, project_in_field, unproject_in_field
from epipolar.calibration.model_choice import calibrate_auto
from epipolar.calibration.mono import calibrate_camera
from epipolar.calibration.types import CalibrationOptions, VerdictThresholds
from epipolar.calibration.uncertainty import projection_uncertainty, uncertainty_map
from epipolar.calibration.uncertainty_types import UseRegion
from epipolar.cli import main
from epipolar.core.camera import CameraModel, ImageSize, LensModel, ProjectionCovariance
from epipolar.core.errors import FileFormatError, InputError
from epipolar.core.geometry import Pose, rotation_about
from epipolar.core.quality import Reason, Severity, Verdict
from epipolar.detection.types import Detection, DetectionStatus
from epipolar.io.camera_file import load_calibration
from epipolar.report.uncertainty_plots import uncertainty_title
from epipolar.synth.boards import board_corners_px, random_board_poses
from epipolar.synth.cameras import demo_camera
from epipolar.targets.board import parse_board

SIZE = ImageSize(640, 480)
BOARD = parse_board("chessboard:9x6:20mm")


def _detections(camera, poses, rng, noise_px=0.15) -> list[Detection]:
    out = []
    for k, pose in enumerate(poses):
        ids, px = board_corners_px(camera, BOARD, pose)
        out.append(Detection(name=f"view_{k:02d}.png", status=DetectionStatus.FOUND, image_size=camera.image_size,
                             ids=ids, corners_px=px + rng.normal(0.0, noise_px, px.shape), detector="classic",
                             sharpness_px=2.0))
    return out


def _with_covariance(camera: CameraModel) -> CameraModel:
    """A camera with a small, plausible covariance (what a calibration would carry), for the map's mechanics."""
    n = 4 + camera.model.n_dist + 6
    C = np.diag(np.r_[[0.25, 0.25, 0.5, 0.5], np.full(camera.model.n_dist, 1e-6), np.full(3, 1e-8), np.full(3, 1e-8)])
    return CameraModel(camera.image_size, camera.model, camera.K, camera.dist,
                       covariance=ProjectionCovariance(matrix=C[:n, :n], method="mean-frames", noise_px=0.1, n_views=10))


@pytest.fixture(scope="module")
def centred():
    """Boards only near the image centre (0.4-0.6 m, tilted 20-45°): every image corner is extrapolated."""
    from test_calibration import facing_pose

    rng = np.random.default_rng(3)
    truth = demo_camera("standard", image_size=SIZE)
    poses = [facing_pose(truth, (SIZE.width / 2, SIZE.height / 2), rng.uniform(0.4, 0.6), tilt_deg=rng.uniform(20, 45),
                         tilt_axis=rng.uniform(0, 2 * np.pi), roll=rng.uniform(-0.3, 0.3)) for _ in range(14)]
    return truth, _detections(truth, poses, rng)


@pytest.fixture(scope="module")
def spread():
    """Partly visible boards that reach the image corners, 16 views."""
    rng = np.random.default_rng(5)
    truth = demo_camera("standard", image_size=SIZE)
    return truth, _detections(truth, random_board_poses(truth, BOARD, 16, rng=rng, fully_visible=False), rng)


# --- the use region ---------------------------------------------------------------------------------
def test_use_region_parses_and_refuses():
    r = UseRegion.parse("80, 60,559,419")
    assert (r.x0, r.y0, r.x1, r.y1) == (80, 60, 559, 419) and r.text() == "80,60,559,419"
    assert_allclose(r.corners_px, [[80, 60], [559, 60], [80, 419], [559, 419]])
    assert UseRegion.whole(SIZE).is_whole(SIZE) and not r.is_whole(SIZE)
    with pytest.raises(InputError, match="X0,Y0,X1,Y1 in pixels"):
        UseRegion.parse("80x60")
    with pytest.raises(InputError, match="X0 < X1 and Y0 < Y1"):
        UseRegion(100, 0, 50, 10)
    with pytest.raises(InputError, match="reaches outside the 640x480 image"):
        UseRegion(0, 0, 640, 479).check_inside(SIZE)
    with pytest.raises(InputError, match="expected a UseRegion"):
        GradeOptions(use_region=(0, 0, 10, 10))


# --- the lens model's field ---------------------------------------------------------------------------
@pytest.mark.parametrize("model", ["standard", "rational", "fisheye"])
def test_every_pixel_a_ray_maps_to_comes_back(model):
    camera = demo_camera(model, image_size=SIZE)
    rng = np.random.default_rng(1)
    # rays in front of the camera, out to the image's corners (and beyond 90° for the fisheye model)
    dirs = rng.normal(size=(400, 3))
    dirs[:, 2] = np.abs(dirs[:, 2]) if model != "fisheye" else dirs[:, 2]
    px = project_in_field(camera, dirs)
    inside = np.all((px > -0.5) & (px < [SIZE.width - 0.5, SIZE.height - 0.5]), axis=1)
    rays, ok = unproject_in_field(camera, px[inside])
    assert ok.all()
    # the ray found projects back onto its pixel (0.01 px is the field's own test)
    assert np.max(np.linalg.norm(project_in_field(camera, rays) - px[inside], axis=1)) < 0.01


def test_the_fisheye_projection_is_opencvs_in_front_and_goes_on_beyond_90_degrees():
    camera = demo_camera("fisheye", image_size=SIZE)
    front = np.array([[0.1, -0.2, 1.0], [0.5, 0.4, 0.6], [-0.9, 0.1, 0.2]])
    assert_allclose(project_in_field(camera, front), camera.project(front), atol=1e-9)
    # the demo fisheye (fx 214 px) sees 107° from its axis at the image corners: rays exist, σ is finite
    rays, ok = unproject_in_field(camera, UseRegion.whole(SIZE).corners_px)
    assert ok.all() and np.all(rays[:, 2] < 0)


def test_a_strong_barrel_lens_maps_no_ray_to_the_extreme_corners():
    # k1 = -0.12: r(1 + k1 r²) stops growing at r = 1.67, 667 px from the centre at f = 600; a 1280x720
    # sensor's corners are 734 px out: no ray of the model reaches them (its edges are inside)
    camera = _with_covariance(CameraModel(ImageSize(1280, 720), "standard",
                                          [[600, 0, 639.5], [0, 600, 359.5], [0, 0, 1]], [-0.12, 0, 0, 0, 0]))
    assert field_limit(camera) == pytest.approx(1 / math.sqrt(3 * 0.12), rel=1e-3)
    corners = UseRegion.whole(camera.image_size).corners_px
    _, ok = unproject_in_field(camera, corners)
    assert not ok.any()
    assert np.all(np.isnan(projection_uncertainty(camera, corners)))
    umap = uncertainty_map(camera)
    assert np.all(np.isnan(umap.corner_sigma_px)) and umap.outside_where == "all four corners"
    assert 0.005 < umap.outside_fraction < 0.05
    assert np.isfinite(umap.worst_px)  # the worst of where a ray maps
    reasons = judge_region(umap, None, VerdictThresholds(), size=camera.image_size)
    found = next(r for r in reasons if r.code == "outside-field")
    assert found.severity is Severity.WARNING  # between 0.5 % and 5 % of the image
    assert re.search(r"not valid in \d\.\d % of the image, in all four corners", found.message)
    # a lens twice as strong loses its edges too: more than 5 % of the image, a problem
    strong = _with_covariance(CameraModel(ImageSize(1280, 720), "standard",
                                          [[600, 0, 639.5], [0, 600, 359.5], [0, 0, 1]], [-0.4, 0, 0, 0, 0]))
    worse = uncertainty_map(strong)
    assert worse.outside_fraction > 0.05 and "along the edges" in worse.outside_where
    assert next(r for r in judge_region(worse, None, VerdictThresholds(), size=strong.image_size)
                if r.code == "outside-field").severity is Severity.PROBLEM
    # cropped to where the model holds, it maps a ray everywhere
    inner = uncertainty_map(camera, region=UseRegion(200, 60, 1079, 659))
    assert inner.outside_fraction == 0 and np.all(np.isfinite(inner.corner_sigma_px))


def test_a_fold_over_ends_the_field_and_a_cancelled_pole_does_not():
    # the rational fit of the OpenCV sample's left camera: its radial mapping peaks 369 px out
    folded = CameraModel(SIZE, "rational", [[533.2, 0, 342.1], [0, 533.3, 234.0], [0, 0, 1]],
                         [-5.0675, 18.7752, 0.0011, -0.0001, -8.4932, -4.8061, 17.6784, -4.8288])
    assert field_limit(folded) == pytest.approx(0.946, abs=0.002)
    assert not unproject_in_field(folded, [[0.0, 0.0]])[1][0]
    # numerator and denominator sharing a zero at r = 0.9675: the mapping goes on, smooth
    cancelled = CameraModel(SIZE, "rational", [[500, 0, 319.5], [0, 500, 239.5], [0, 0, 1]],
                            [0.3487, -1.6136, 0.0002, -0.0006, 0.1068, 0.6423, -1.5637, -0.2815])
    assert field_limit(cancelled) > 1.2
    assert unproject_in_field(cancelled, UseRegion.whole(SIZE).corners_px)[1].all()


# --- the figures, computed once ---------------------------------------------------------------------
def test_the_worst_figure_covers_the_exact_corners(centred):
    _, dets = centred
    calib = calibrate_camera(dets, BOARD)
    u = calib.uncertainty
    corners = projection_uncertainty(calib.camera, UseRegion.whole(SIZE).corners_px)
    assert np.all(np.isfinite(corners))
    assert_allclose(u.corner_sigma_px, corners, rtol=1e-12)
    assert u.worst_px == pytest.approx(max(float(np.nanmax(u.sigma_px)), float(corners.max())))
    assert u.worst_where.endswith("corner") and u.worst_px > np.nanmax(u.sigma_px)  # the corner pixel, not a cell
    # the verdict's figure for that corner is the map's
    corner = next(r for r in calib.reasons if r.code == "corners-uncovered")
    assert f"{u.worst_px:.2f} px at the {u.worst_where.split()[1]}" in corner.message


def test_json_file_text_and_plot_title_give_one_worst_figure(tmp_path, centred):
    _, dets = centred
    from epipolar.cli.calibrate import calibration_summary, uncertainty_rows
    from epipolar.io.camera_file import save_camera

    calib = calibrate_camera(dets, BOARD)
    path = save_camera(tmp_path / "camera.json", calib)
    back = load_calibration(path)
    summary = calibration_summary(back)["uncertainty"]
    worst = f"{calib.uncertainty.worst_px:.2f} px"
    assert f"{summary['worst_px']:.2f} px" == worst
    assert f"worst {worst} at {summary['worst_where']}" in uncertainty_title(back.uncertainty)
    assert any(f"{calib.uncertainty.worst_px:.3f} px" in text for _, text in uncertainty_rows(back.uncertainty))
    data = json.loads(path.read_text())["uncertainty"]
    assert data["corner_sigma_px"] == pytest.approx(list(calib.uncertainty.corner_sigma_px))
    assert data["region_px"] is None and data["outside_fraction"] == 0


def test_old_camera_files_without_the_region_fields_still_load(tmp_path, centred):
    _, dets = centred
    from epipolar.io.camera_file import save_camera

    path = save_camera(tmp_path / "camera.json", calibrate_camera(dets, BOARD))
    data = json.loads(path.read_text())
    for key in ("region_px", "corner_sigma_px", "outside_fraction", "outside_where"):
        del data["uncertainty"][key]
    path.write_text(json.dumps(data))
    back = load_calibration(path)
    assert back.uncertainty.region is None and back.uncertainty.outside_fraction == 0
    data["uncertainty"]["outside_fraction"] = 2.0
    path.write_text(json.dumps(data))
    with pytest.raises(FileFormatError, match="'uncertainty.outside_fraction': expected a share from 0 to 1"):
        load_calibration(path)


# --- the rule -----------------------------------------------------------------------------------------
def test_reasons_come_grade_setting_first():
    r = [Reason("a", Severity.INFO, "a"), Reason("b", Severity.WARNING, "b"), Reason("c", Severity.PROBLEM, "c"),
         Reason("d", Severity.WARNING, "d")]
    assert [x.code for x in order_reasons(r)] == ["c", "b", "d", "a"]


def test_a_crop_the_views_cover_grades_better_than_the_whole_image(centred):
    _, dets = centred
    calib = calibrate_camera(dets, BOARD)
    assert calib.verdict is not Verdict.GOOD
    assert calib.reasons[0].severity.verdict is calib.verdict  # the grade-setting reason first
    inner = grade_calibration(calib, GradeOptions(use_region=UseRegion(220, 160, 419, 319)))
    assert inner.uncertainty.region == UseRegion(220, 160, 419, 319)
    assert inner.uncertainty.worst_px < calib.uncertainty.worst_px
    assert inner.verdict.rank <= calib.verdict.rank
    assert not [r for r in inner.reasons if r.code == "corners-uncovered"]  # inside the views' hull
    # the same options given to the calibration give the same verdict (one entry point, one rule)
    again = calibrate_camera(dets, BOARD, options=CalibrationOptions(use_region=UseRegion(220, 160, 419, 319)))
    assert again.verdict is inner.verdict and [r.code for r in again.reasons] == [r.code for r in inner.reasons]
    with pytest.raises(InputError, match="reaches outside the 640x480 image"):
        grade_calibration(calib, GradeOptions(use_region=UseRegion(0, 0, 700, 479)))
    with pytest.raises(InputError, match="expected a MonoCalibration, StereoCalibration or ArrayCalibration"):
        grade_calibration(calib.camera)


def test_the_working_distance_is_graded_and_said(centred):
    _, dets = centred
    calib = calibrate_camera(dets, BOARD, options=CalibrationOptions(distance_m=0.5))
    assert calib.uncertainty.distance_m == 0.5
    at_inf = grade_calibration(calib, GradeOptions())
    assert at_inf.uncertainty.distance_m is None
    assert any("at 0.5 m" in r.message for r in calib.reasons if r.code in ("projection-uncertain", "ok",
                                                                            "corners-uncovered"))


def test_a_model_too_rich_for_the_views_is_said_and_graded_so(centred):
    _, dets = centred
    rich = calibrate_camera(dets, BOARD, options=CalibrationOptions(model=LensModel.RATIONAL))
    found = next(r for r in rich.reasons if r.code == "model-too-rich")
    assert found.severity is Severity.WARNING and rich.verdict is not Verdict.GOOD
    assert "use --model standard" in found.message and "held-out RMS" in found.message
    assert re.search(r"k\d = [-+][\d.e+-]+ ± [\d.e+-]+, trading with k\d at a correlation of [-+]\d\.\d{3}",
                     found.message)
    # on views that reach the corners the standard model's terms are determined: nothing to say
    assert rich.simpler_model is not None and rich.simpler_model.camera.model is LensModel.STANDARD


def test_model_auto_chooses_a_model_whose_terms_are_determined(centred, spread):
    _, dets = centred
    chosen = calibrate_auto(dets, BOARD)
    note = next(r for r in chosen.reasons if r.code == "model-auto")
    assert note.severity is Severity.INFO and "--model auto chose the" in note.message
    assert "model-too-rich" not in {r.code for r in chosen.reasons}
    assert "the rational model is too rich" in note.message
    _, good = spread
    plain = calibrate_auto(good, BOARD)
    assert "model-too-rich" not in {r.code for r in plain.reasons}


# --- the CLI --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    from epipolar.synth.calibration_sets import render_calibration_set

    truth = demo_camera("standard", image_size=SIZE)
    return render_calibration_set(truth, BOARD, tmp_path_factory.mktemp("set") / "views", n_views=12, seed=4)


def test_calibrate_prints_and_writes_the_region_and_distance(tmp_path, rendered, capsys):
    out = tmp_path / "camera.json"
    code = main(["calibrate", "--board", BOARD.spec, "-o", str(out), str(rendered.folder), "--json",
                 "--use-region", "64,48,575,431", "--distance", "1m", "--no-cache"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    u = summary["uncertainty"]
    assert u["region_px"] == [64, 48, 575, 431] and u["distance_m"] == 1.0
    back = load_calibration(out)
    assert back.uncertainty.region == UseRegion(64, 48, 575, 431) and back.uncertainty.worst_px == u["worst_px"]
    assert summary["verdict"] == back.verdict.value
    # the order of the reasons in the summary: the grade-setting ones first
    ranks = [{"problem": 0, "warning": 1, "info": 2}[r["severity"]] for r in summary["reasons"]]
    assert ranks == sorted(ranks)


def test_calibrate_refuses_a_bad_region(tmp_path, rendered, capsys):
    out = tmp_path / "camera.json"
    assert main(["calibrate", "--board", BOARD.spec, "-o", str(out), str(rendered.folder), "--use-region",
                 "0,0,900,479", "--no-cache"]) == 1
    assert "reaches outside the 640x480 image" in capsys.readouterr().err
    assert main(["calibrate", "--board", BOARD.spec, "-o", str(out), str(rendered.folder), "--use-region",
                 "1,2,3"]) == 2
    assert "X0,Y0,X1,Y1" in capsys.readouterr().err
    assert main(["calibrate", "--board", BOARD.spec, "-o", str(out), str(rendered.folder), "--model", "auto",
                 "--fix-k3"]) == 2
    assert "leave --fix-k3 out" in capsys.readouterr().err


# --- arrays, rigs and their figures ----------------------------------------------------------------------
def test_relative_pose_jacobian_is_the_derivative():
    import cv2

    from epipolar.calibration.array import relative_pose_jacobian

    rng = np.random.default_rng(2)
    a = Pose(rotation_about(rng.normal(size=3), 0.8), rng.normal(size=3))
    b = Pose(rotation_about(rng.normal(size=3), 2.5), rng.normal(size=3))
    base = b @ a.inverse()

    def f(v: np.ndarray) -> np.ndarray:
        qa = Pose(cv2.Rodrigues(v[0:3].reshape(3, 1))[0] @ a.R, a.t + v[3:6])
        qb = Pose(cv2.Rodrigues(v[6:9].reshape(3, 1))[0] @ b.R, b.t + v[9:12])
        q = qb @ qa.inverse()
        return np.concatenate([Pose(q.R @ base.R.T, np.zeros(3)).rvec, q.t - base.t])

    # a step of 1e-4 (OpenCV returns rotations below 1e-5 rad as zero: the old 1e-7 step gave 0)
    numeric = np.column_stack([(f(s) - f(-s)) / 2e-4 for s in 1e-4 * np.eye(12)])
    assert_allclose(relative_pose_jacobian(a, b), numeric, atol=1e-6)


def test_check_fix_names_the_fitted_field_for_what_it_is():
    from epipolar.calibration.correction import VerticalError

    after = VerticalError(median_px=0.19, worst_px=0.04, focal_px=533.0, n_matches=1727)
    text = after.describe()
    assert "0.19 px median per match" in text and "fitted across the image reaches 0.04 px" in text
    assert "up to" not in text  # a fitted field below the median is no "worst" of the matches


@pytest.mark.realdata
def test_opencv_sample_rational_is_not_usable_and_auto_chooses_a_determined_model():
    from epipolar.detection.detect import detect_images
    from epipolar.sources.images import natural_key

    folder = data_dir("opencv_stereo_sample")
    board = parse_board("chessboard:9x6:25mm")
    dets = detect_images(sorted(folder.glob("left*.jpg"), key=natural_key), board, workers=1)
    rational = calibrate_camera(dets, board, options=CalibrationOptions(model=LensModel.RATIONAL))
    assert rational.verdict is Verdict.POOR  # issue 22: this said usable beside 89.7 px at worst
    assert {"model-too-rich", "outside-field"} <= {r.code for r in rational.reasons}
    assert "k1 = -5.07 ± 7.4, trading with k4" in next(r.message for r in rational.reasons
                                                        if r.code == "model-too-rich")
    # the fit folds over before the corners: no ray there, said and counted, never a NaN without a word
    assert np.all(np.isnan(rational.uncertainty.corner_sigma_px)) and rational.uncertainty.outside_fraction > 0
    auto = calibrate_auto(dets, board)
    assert "model-too-rich" not in {r.code for r in auto.reasons}
    assert np.all(np.isfinite(auto.uncertainty.corner_sigma_px))
