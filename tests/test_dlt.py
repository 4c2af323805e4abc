"""3-D calibration objects: point files, the normalised DLT and its decomposition, calibration refined by LM,
the pose of a known object, measured-pixel files, the marker cube, the CLI, and every error path."""

from __future__ import annotations

import json

import numpy as np
import pytest
from numpy.testing import assert_allclose

from conftest import rotation_between_deg
from epipolar.calibration.dlt import (
    calibrate_object,
    decompose_projection,
    dlt_projection,
    flatness,
    pose_from_points3d,
)
from epipolar.calibration.types import CalibrationOptions
from epipolar.cli import main
from epipolar.core.camera import CameraModel, ImageSize, LensModel
from epipolar.core.errors import CalibrationError, FileFormatError, InputError
from epipolar.core.geometry import Pose
from epipolar.detection.points3d import detect_points3d
from epipolar.detection.types import Detection, DetectionStatus
from epipolar.io.camera_file import load_calibration, save_camera
from epipolar.io.measured_pixels import load_measured_pixels
from epipolar.synth.cube import MarkerCube, cube_detections, load_cube_truth, render_cube, render_cube_set
from epipolar.targets.points3d import PointTarget, load_points3d, parse_target

SIZE = ImageSize(640, 480)
# a 44° lens with mild barrel distortion (an 8 mm lens on a small sensor), the camera of bench/arrays.py
CAMERA = CameraModel(SIZE, LensModel.STANDARD, np.array([[800.0, 0, 322.0], [0, 799.2, 237.0], [0, 0, 1]]),
                     np.array([-0.05, 0.0125, 3e-4, -2e-4, 0.0]))
PINHOLE = CameraModel(SIZE, LensModel.STANDARD, CAMERA.K, np.zeros(5))
CUBE = MarkerCube()
TARGET = CUBE.target()


def test_dlt_is_exact_on_a_pinhole_camera():
    world = render_cube_set(PINHOLE, None, n_views=1, seed=1)
    d = cube_detections(world, TARGET)[0]
    K, pose = decompose_projection(dlt_projection(TARGET.points_m[d.ids], d.corners_px))
    assert_allclose(K, PINHOLE.K, rtol=0, atol=1e-6)  # noise-free pinhole projections: exact up to rounding
    assert_allclose(pose.t, world.views[0].cam_from_object.t, atol=1e-9)
    assert rotation_between_deg(pose, world.views[0].cam_from_object) < 1e-6


def test_dlt_alone_on_one_noise_free_view_within_one_percent():
    world = render_cube_set(CAMERA, None, n_views=3, seed=2)
    for d in cube_detections(world, TARGET):
        K, _ = decompose_projection(dlt_projection(TARGET.points_m[d.ids], d.corners_px))
        # DLT is a pinhole fit: this lens' barrel distortion (k1 = -0.05) biases it by up to about 0.6 %
        assert abs(K[0, 0] / CAMERA.fx - 1) < 0.01


def test_refined_calibration_with_corner_noise():
    world = render_cube_set(CAMERA, None, n_views=8, seed=3)
    dets = cube_detections(world, TARGET, noise_px=0.2, rng=np.random.default_rng(3))
    calib = calibrate_object(dets, TARGET)
    fx_err = calib.camera.fx - CAMERA.fx
    # 0.2 px noise on 8 views of 48 points: fx std about 0.14 % (1.1 px); the error within 3 std and 0.5 %
    assert abs(fx_err) < 3 * calib.K_std[0, 0] and abs(fx_err) / CAMERA.fx < 0.005
    assert 0.05 < calib.K_std[0, 0] / CAMERA.fx * 100 < 0.4
    assert 0.25 < calib.rms_px < 0.32  # sqrt(2) * 0.2 = 0.28 px
    assert calib.board is TARGET and calib.n_used == 8 and calib.holdout_rms_px is None
    for v, truth in zip(calib.views, world.views):
        assert np.linalg.norm(v.cam_from_board.t - truth.cam_from_object.t) < 2e-3


def test_the_refinement_holds_k3_when_asked():
    world = render_cube_set(CAMERA, None, n_views=8, seed=3)
    dets = cube_detections(world, TARGET, noise_px=0.2, rng=np.random.default_rng(3))
    held = calibrate_object(dets, TARGET, options=CalibrationOptions(fix_k3=True))  # calibrate --fix-k3 points3d:
    assert held.camera.dist[4] == 0.0 and held.dist_std[4] == 0.0
    assert abs(held.camera.dist[0] - CAMERA.dist[0]) < 3 * held.dist_std[0]


def test_one_view_is_enough_for_a_first_camera():
    world = render_cube_set(CAMERA, None, n_views=1, seed=4)
    calib = calibrate_object(cube_detections(world, TARGET, noise_px=0.1, rng=np.random.default_rng(4)), TARGET)
    assert abs(calib.camera.fx / CAMERA.fx - 1) < 0.02
    assert "one-view" in {r.code for r in calib.reasons}
    d = cube_detections(world, TARGET, noise_px=0.1, rng=np.random.default_rng(4))[0]
    few = Detection(name=d.name, status=DetectionStatus.FOUND, image_size=SIZE, corners_px=d.corners_px[::4], ids=d.ids[::4])
    limited = calibrate_object([few], TARGET)  # 12 points, 24 coordinates: too few for 9 intrinsics and a pose
    assert "distortion-limited" in {r.code for r in limited.reasons}


def test_calibration_file_round_trip(tmp_path):
    world = render_cube_set(CAMERA, None, n_views=3, seed=5)
    calib = calibrate_object(cube_detections(world, TARGET, noise_px=0.1, rng=np.random.default_rng(5)), TARGET)
    back = load_calibration(save_camera(tmp_path / "camera.json", calib))
    assert isinstance(back.board, PointTarget) and back.board.dictionary == "DICT_4X4_50"
    assert_allclose(back.board.points_m, TARGET.points_m, rtol=1e-12, atol=1e-15)  # written in mm, read back
    assert_allclose(back.camera.K, calib.camera.K, rtol=0, atol=0)
    data = json.loads((tmp_path / "camera.json").read_text())
    del data["points3d"]
    (tmp_path / "bad.json").write_text(json.dumps(data))
    with pytest.raises(FileFormatError, match="missing field 'points3d'"):
        load_calibration(tmp_path / "bad.json")


def test_coplanar_points_are_refused_with_the_planar_method_named():
    pts = np.column_stack([np.random.default_rng(0).uniform(0, 0.1, (20, 2)), np.zeros(20)])
    px = PINHOLE.project_from(pts, Pose(np.eye(3), [0, 0, 0.5]))
    with pytest.raises(InputError, match=r"lie in one plane .*planar method \(Zhang's\).*epipolar calibrate --board"):
        dlt_projection(pts, px)
    flat = PointTarget(np.arange(20), pts, "flat.csv", None, "m")
    det = Detection(name="v", status=DetectionStatus.FOUND, image_size=SIZE, corners_px=px, ids=np.arange(20))
    with pytest.raises(InputError, match=r"flat\.csv: the 20 points lie in one plane"):
        calibrate_object([det], flat)
    with pytest.raises(InputError, match=r"at least 6 points"):
        dlt_projection(pts[:5] + [[0, 0, 0.01 * k] for k in range(5)], px[:5])
    assert flatness(pts)[0] < 1e-12


def test_views_of_one_face_only_cannot_start_the_dlt():
    world = render_cube_set(CAMERA, None, n_views=2, seed=6)
    dets = []
    for d in cube_detections(world, TARGET):
        keep = TARGET.points_m[d.ids][:, 2] == 0  # the z = 0 face alone
        dets.append(Detection(name=d.name, status=DetectionStatus.FOUND, image_size=SIZE, corners_px=d.corners_px[keep],
                              ids=d.ids[keep]))
    with pytest.raises(InputError, match="in no view are 6 or more of its points seen off one plane"):
        calibrate_object(dets, TARGET)
    with pytest.raises(CalibrationError, match="need a view with at least 6"):
        calibrate_object([Detection(name="v", status=DetectionStatus.NO_BOARD, reason="nothing here", image_size=SIZE)], TARGET)


def test_pose_of_a_known_object_with_its_uncertainty():
    world = render_cube_set(CAMERA, None, n_views=4, seed=7)
    dets = cube_detections(world, TARGET, noise_px=0.2, rng=np.random.default_rng(7))
    ratios = []
    for d, truth in zip(dets, world.views):
        pose = pose_from_points3d(CAMERA, TARGET, d, corner_sigma_px=0.2)
        assert pose.n_points == 48 and pose.reprojection_px < 0.4
        ratios.append(np.linalg.norm(pose.position_m - truth.cam_from_object.t) / pose.sigma_m)
        assert rotation_between_deg(pose.cam_from_object, truth.cam_from_object) < 4 * pose.rotation_sigma_deg
    assert max(ratios) < 4  # the position error within 4 of its sqrt(trace) sigma
    with pytest.raises(InputError, match="a pose needs at least 4"):
        pose_from_points3d(CAMERA, TARGET, Detection(name="v", status=DetectionStatus.FOUND, image_size=SIZE,
                                                     corners_px=np.zeros((3, 2)), ids=np.arange(3)))
    with pytest.raises(InputError, match="corner_sigma_px"):
        pose_from_points3d(CAMERA, TARGET, dets[0], corner_sigma_px=0)


def _write(path, text):
    path.write_text(text)
    return path


def test_point_files_csv_and_yaml(tmp_path):
    rows = "\n".join(f"{i},{10 * (i % 3)},{10 * (i // 3 % 2)},{5 * (i // 6)}" for i in range(12))
    a = load_points3d(_write(tmp_path / "a.csv", "# units: mm\nid,x,y,z\n" + rows + "\n"))
    b = load_points3d(_write(tmp_path / "b.csv", "id,x_mm,y_mm,z_mm\n" + rows + "\n"))
    c = load_points3d(_write(tmp_path / "c.yaml", "units: cm\npoints:\n" + "".join(
        f"  - {{id: {i}, x: {p[0] / 10}, y: {p[1] / 10}, z: {p[2] / 10}}}\n" for i, p in enumerate(a.points_m * 1000))))
    assert_allclose(a.points_m, b.points_m, rtol=0, atol=0)
    assert_allclose(a.points_m, c.points_m, rtol=1e-12, atol=1e-15)
    assert a.points_m[1, 0] == pytest.approx(0.01) and a.spec == f"points3d:{tmp_path / 'a.csv'}"
    assert parse_target(f"points3d:{tmp_path / 'a.csv'}").n_points == 12
    assert parse_target("chessboard:9x6:25mm").kind.value == "chessboard"
    assert_allclose(a.rows_of([3, 0]), [3, 0])
    with pytest.raises(InputError, match="point id 99 is not in"):
        a.rows_of([99])


@pytest.mark.parametrize(("name", "text", "match"), [
    ("nounit.csv", "id,x,y,z\n" + "".join(f"{i},{i},{i % 2},{i % 3}\n" for i in range(8)), "does not say its unit"),
    ("few.csv", "# units: mm\nid,x,y,z\n0,0,0,0\n1,1,0,0\n2,0,1,0\n3,0,0,1\n4,1,1,1\n", r"5 point\(s\); .*at least 6"),
    ("dup.csv", "# units: mm\nid,x,y,z\n" + "".join(f"{i % 5},{i},{i % 2},{i % 3}\n" for i in range(8)),
     "point id 0 is given twice"),
    ("nan.csv", "# units: mm\nid,x,y,z\n0,a,0,0\n", "data line 1 x is 'a', not a number"),
    ("unit.csv", "# units: furlong\nid,x,y,z\n", "unknown unit 'furlong'"),
    ("head.csv", "# units: mm\nx,y,z\n", "the first line must be the header id,x,y,z"),
    ("inf.yaml", "units: mm\npoints: [[0, .inf, 0, 0]]\n", "not a finite number"),
    ("list.yaml", "units: mm\npoints: 3\n", "expected a list 'points'"),
    ("dict.yaml", "[1, 2]\n", "expected a mapping with 'units' and 'points'"),
    ("bad.yaml", "units: [\n", "not valid YAML"),
    ("marker.yaml", "units: mm\ndictionary: DICT_9X9_1\npoints: [" + ",".join(f"[{i},{i},{i % 2},{i % 3}]" for i in range(8))
     + "]\n", "unknown marker dictionary"),
    ("x.txt.bin", "whatever", "unknown kind of file"),
    # a point id of 1e308 ended in "OverflowError: Python int too large to convert to C long"
    ("bigid.csv", "# units: mm\nid,x,y,z\n" + "".join(f"{i},{i},{i % 2},{i % 3}\n" for i in range(7)) + "1e308,1,0,1\n",
     r"data line 8 id is '1e308'; a point id is a whole number within ±2147483647"),
    ("bigid.yaml", "units: mm\npoints: [[1e20, 0, 0, 0]]\n", "a point id is a whole number within"),
    # 1e300 mm passed the checks and the DLT then blamed the geometry; the file's value is the cause
    ("far.csv", "# units: mm\nid,x,y,z\n" + "".join(f"{i},{i},{i % 2},{i % 3}\n" for i in range(7)) + "7,1e300,0,1\n",
     r"point 7 lies 1e\+297 m from the origin; .* within 1e\+08 m \(is the unit, mm, right\?\)"),
])
def test_point_file_errors(tmp_path, name, text, match):
    with pytest.raises(FileFormatError, match=match):
        load_points3d(_write(tmp_path / name, text))


def test_a_target_built_in_code_is_checked_alike():
    with pytest.raises(InputError, match="a point id is beyond"):
        PointTarget(np.arange(8) * 2**40, np.eye(8, 3))
    with pytest.raises(InputError, match="expected whole-number ids"):
        PointTarget([10**30] * 8, np.eye(8, 3))
    with pytest.raises(InputError, match="farther than 1e\\+08 m"):
        PointTarget(np.arange(8), np.eye(8, 3) * 1e300)


def test_point_file_hostile(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        load_points3d(tmp_path / "none.csv")
    big = tmp_path / "big.csv"
    big.write_bytes(b"#" * (8 * 1024 * 1024 + 1))
    with pytest.raises(FileFormatError, match="at most 8388608 bytes"):
        load_points3d(big)
    with pytest.raises(InputError, match="give the file after the colon"):
        parse_target("points3d:")


def test_measured_pixels(tmp_path):
    world = render_cube_set(CAMERA, None, n_views=2, seed=8)
    truth = cube_detections(world, TARGET)
    lines = ["image,id,x,y"] + [f"shot{k}.png,{int(TARGET.ids[i])},{x:.6f},{y:.6f}"
                                for k, d in enumerate(truth) for i, (x, y) in zip(d.ids, d.corners_px)]
    path = _write(tmp_path / "px.csv", "\n".join(lines) + "\n")
    dets = load_measured_pixels(path, TARGET, image_size=SIZE)
    assert [d.name for d in dets] == ["shot0.png", "shot1.png"] and all(d.found for d in dets)
    assert_allclose(dets[0].corners_px, truth[0].corners_px, atol=1e-6)
    calib = calibrate_object(dets, TARGET)
    assert abs(calib.camera.fx / CAMERA.fx - 1) < 0.01
    for text, match in (("image,id,x,y\nshot.png,999,1,1\n", "point id 999 is not in"),
                        ("image,id,x,y\nshot.png,0,1000,1\n", r"outside a 640x480 image"),
                        ("image,id,x,y\nshot.png,0,1,1\nshot.png,0,2,2\n", "is given twice"),
                        ("im,id\n", "header image,id,x,y"), ("image,id,x,y\nshot.png,0,one,1\n", "not image,id,x,y")):
        with pytest.raises(FileFormatError, match=match):
            load_measured_pixels(_write(tmp_path / "bad.csv", text), TARGET, image_size=SIZE)


@pytest.fixture(scope="module")
def cube_set(tmp_path_factory):
    """Two rendered views of the marker cube at 640x480, with cube.yaml and truth.json."""
    return render_cube_set(CAMERA, tmp_path_factory.mktemp("cube"), n_views=2, seed=9)


def test_rendered_cube_markers_are_found(cube_set):
    assert load_cube_truth(cube_set.folder).cube == CUBE
    target = load_points3d(cube_set.points3d_path)
    image = render_cube(CAMERA, CUBE, cube_set.views[0].cam_from_object)
    det = detect_points3d(image, target, name="v0")
    assert det.found and len(det.ids) == 48
    truth = cube_set.views[0]
    order = target.rows_of(truth.ids)
    err = det.corners_px - truth.corners_px[np.argsort(order)]
    assert np.sqrt(np.mean(err**2)) < 0.6  # ArUco corners of rendered markers: a few tenths of a pixel
    blank = detect_points3d(np.full((480, 640), 128, np.uint8), target)
    assert blank.status is DetectionStatus.NO_BOARD
    with pytest.raises(InputError, match="names no marker dictionary"):
        detect_points3d(image, PointTarget(target.ids, target.points_m, "p.csv", None, "mm"))


def test_cli_calibrate_and_pose_from_a_cube(tmp_path, cube_set, capsys):
    folder = cube_set.folder
    out = tmp_path / "camera.json"
    assert main(["calibrate", "--board", f"points3d:{folder / 'cube.yaml'}", "-o", str(out), "--json",
                 str(folder / "view_*.png")]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["views_used"] == 2 and abs(summary["fx"] / CAMERA.fx - 1) < 0.03
    calib = load_calibration(out)
    assert isinstance(calib.board, PointTarget)
    poses = tmp_path / "poses.csv"
    assert main(["pose", "--camera", str(out), "--points3d", str(folder / "cube.yaml"), str(folder), "-o",
                 str(poses), "-q"]) == 0
    rows = poses.read_text().splitlines()
    assert rows[0].startswith("frame,time_s,marker_id") and len(rows) == 3 and rows[1].split(",")[2] == "object"
    z = float(rows[1].split(",")[5])
    assert abs(z - cube_set.views[0].cam_from_object.t[2]) < 0.02
    capsys.readouterr()


def test_cli_errors(tmp_path, cube_set, capsys):
    folder = cube_set.folder
    cube = folder / "cube.yaml"
    for args, code, match in (
        (["calibrate", "--board", f"points3d:{cube}", "-o", str(tmp_path / "c.json")], 2, "give the IMAGES"),
        (["calibrate", "--board", f"points3d:{cube}", "-o", str(tmp_path / "c.json"), "--pixels", "p.csv"], 2,
         "--pixels needs --image-size"),
        (["calibrate", "--board", "chessboard:9x6:25mm", "-o", str(tmp_path / "c.json"), "--pixels", "p.csv"], 2,
         "go with a 3-D target"),
        (["calibrate", "--board", f"points3d:{tmp_path / 'none.csv'}", "-o", str(tmp_path / "c.json"), "x.png"], 2,
         "no such file"),
        (["calibrate", "--board", f"points3d:{cube}", "-o", str(cube), str(folder / "view_*.png")], 1,
         "is one of this command's inputs"),
        (["pose", "--camera", "c.json", "--points3d", str(cube)], 2, "--points3d FILE takes --camera CAMERA and one SRC"),
        (["pose", "--camera", "c.json", "0"], 2, "give --markers DICT and --marker-size"),
    ):
        assert main(args) == code
        assert match in capsys.readouterr().err
        assert not (tmp_path / "c.json").exists()
    assert cube.read_text().startswith("# a cube")  # the input was not overwritten
