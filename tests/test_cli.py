"""The calibrate / undistort / demo commands, in-process."""

import json

import cv2
import numpy as np
import pytest
from numpy.testing import assert_allclose

from epipolar.cli import main
from epipolar.core.camera import ImageSize
from epipolar.io.camera_file import load_calibration, load_camera
from epipolar.synth.calibration_sets import render_calibration_set
from epipolar.synth.cameras import demo_camera
from epipolar.synth.options import RenderOptions

BOARD = "chessboard:9x6:20mm"


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    folder = tmp_path_factory.mktemp("synth")
    camera = demo_camera("standard", image_size=ImageSize(640, 480))
    from epipolar.targets.board import parse_board

    return render_calibration_set(camera, parse_board(BOARD), folder, n_views=12, seed=3,
                                  options=RenderOptions(noise_sigma=1.0))


def test_calibrate_writes_a_camera_file_that_loads(synthetic, tmp_path, capsys):
    out = tmp_path / "cam" / "camera.json"
    out.parent.mkdir()
    assert main(["calibrate", "--board", BOARD, "-o", str(out), str(synthetic.folder)]) == 0
    calib = load_calibration(out)
    truth = synthetic.camera
    # 12 views, ~0.1 px corner noise: fx within 0.5 % is far outside what a wrong pipeline gives
    assert_allclose([calib.camera.fx, calib.camera.fy], [truth.fx, truth.fy], rtol=5e-3)
    assert calib.n_used == 12
    text = capsys.readouterr().out
    assert "held-out RMS" in text and "verdict:" in text and "wrote" in text
    assert (out.parent / "camera.detections.jsonl").is_file()


def test_calibrate_json_summary_and_fail_on(synthetic, tmp_path, capsys):
    out = tmp_path / "camera.json"
    # 12 views is below the recommended 10-20 only if fewer than 10: the set is good or usable, never poor
    code = main(["calibrate", "--board", BOARD, "-o", str(out), str(synthetic.folder), "--json", "--fail-on", "poor"])
    summary = json.loads(capsys.readouterr().out)
    assert code == 0 and summary["verdict"] in ("good", "usable")
    assert summary["views_used"] == 12 and summary["fx_std"] > 0
    # an impossible RMS limit makes the same set poor, and --fail-on turns that into exit code 3
    code = main(["calibrate", "--board", BOARD, "-o", str(out), str(synthetic.folder), "--json",
                 "--rms-good", "0.001", "--rms-usable", "0.001", "--fail-on", "poor"])
    assert code == 3
    assert json.loads(capsys.readouterr().out)["verdict"] == "poor"


def test_calibrate_reports_bad_images_and_goes_on(synthetic, tmp_path, capsys):
    import shutil

    folder = tmp_path / "imgs"
    shutil.copytree(synthetic.folder, folder)
    (folder / "truth.json").unlink()
    (folder / "broken.png").write_bytes(b"\x89PNG not really")
    shutil.copy(folder / "view_000.png", folder / "view_000_copy.png")
    cv2.imwrite(str(folder / "small.png"), np.zeros((100, 100), np.uint8))
    out = tmp_path / "camera.json"
    assert main(["calibrate", "--board", BOARD, "-o", str(out), str(folder), "--json"]) == 0
    views = {v["file"].split("/")[-1]: v for v in json.loads(capsys.readouterr().out)["views"]}
    assert not views["broken.png"]["used"] and "decode" in views["broken.png"]["reason"]
    assert not views["view_000_copy.png"]["used"] and "same file content" in views["view_000_copy.png"]["reason"]
    assert not views["small.png"]["used"] and "100x100" in views["small.png"]["reason"]
    assert sum(v["used"] for v in views.values()) == 12


def test_calibrate_errors_are_one_line(tmp_path, capsys):
    blank = tmp_path / "blank"
    blank.mkdir()
    for i in range(3):
        cv2.imwrite(str(blank / f"b{i}.png"), np.full((120, 160), 128, np.uint8))
    out = tmp_path / "camera.json"
    assert main(["calibrate", "--board", BOARD, "-o", str(out), str(blank)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: need at least 3 views with a detected board, got 0 of 3")
    assert "Traceback" not in err and not out.exists()
    # the detection cache survives the failure, so fixing the set does not redo the work
    assert (tmp_path / "camera.detections.jsonl").is_file()
    assert main(["calibrate", "--board", BOARD, "-o", str(out), str(tmp_path / "nope")]) == 1
    assert "no such file or folder" in capsys.readouterr().err
    assert main(["calibrate", "--board", "chessboard:9x6:20", "-o", str(out), str(blank)]) == 2
    assert "has no unit" in capsys.readouterr().err
    assert main(["calibrate", "--board", BOARD, "-o", str(tmp_path), str(blank)]) == 2
    assert "is a directory" in capsys.readouterr().err


def test_undistort_straightens_lines(synthetic, tmp_path, capsys):
    cam_file = tmp_path / "truth_camera.json"
    from epipolar.io.camera_file import save_camera

    save_camera(cam_file, synthetic.camera)
    out = tmp_path / "straight"
    first = synthetic.folder / synthetic.views[0].name
    assert main(["undistort", "--camera", str(cam_file), str(first), "-o", str(out)]) == 0
    straight = cv2.imread(str(out / first.name), cv2.IMREAD_GRAYSCALE)
    assert straight.shape == (480, 640)
    und = load_camera(out / "camera_undistorted.json")
    assert und.model.value == "standard" and np.all(und.dist == 0)
    # true corners mapped into the undistorted image lie on straight rows
    ok, corners = cv2.findChessboardCorners(straight, (9, 6))
    assert ok
    corners = cv2.cornerSubPix(straight, corners, (4, 4), (-1, -1),
                               (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 40, 1e-3)).reshape(6, 9, 2)
    for row in corners:
        line = np.polyfit(row[:, 0], row[:, 1], 1)
        # a straight row fits a line to the detector's noise (~0.1 px); distorted rows bow by pixels
        assert np.abs(np.polyval(line, row[:, 0]) - row[:, 1]).max() < 0.3
    assert main(["undistort", "--camera", str(tmp_path / "missing.json"), str(first), "-o", str(out)]) == 1
    assert "error:" in capsys.readouterr().err


def test_undistort_refuses_other_sizes(tmp_path, capsys):
    from epipolar.io.camera_file import save_camera

    cam_file = tmp_path / "camera.json"
    save_camera(cam_file, demo_camera("standard", image_size=ImageSize(640, 480)))
    img = tmp_path / "big.png"
    cv2.imwrite(str(img), np.zeros((960, 1280), np.uint8))
    assert main(["undistort", "--camera", str(cam_file), str(img), "-o", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err
    assert "1280x960 but the camera was calibrated at 640x480" in err and "error: no image could be" in err


def test_demo_recovers_the_truth(tmp_path, capsys):
    # the demo's world at 640x480 (make demo renders 1280x960): the same job in a quarter of the pixels
    assert main(["demo", "-o", str(tmp_path), "--size", "640x480", "--views", "8", "--seed", "2", "--pairs", "4"]) == 0
    text = capsys.readouterr().out
    assert "recovered against truth" in text
    calib = load_calibration(tmp_path / "camera.json")
    truth = demo_camera("standard", image_size=ImageSize(640, 480))
    # 8 rendered views with noise and blur: focal length within 0.5 %, principal point within 5 px
    # (seed 2 measured 0.19 % and 0.3 px: the fx std is 0.9 px, 0.18 %)
    assert_allclose(calib.camera.fx, truth.fx, rtol=5e-3)
    assert_allclose([calib.camera.cx, calib.camera.cy], [truth.cx, truth.cy], atol=5)
    from epipolar.io.rig_file import load_rig
    from epipolar.synth.cameras import demo_rig

    # 4 rendered pairs of a 120 mm rig: the baseline within 1 mm (its std is ~0.1 mm)
    assert load_rig(tmp_path / "rig.json").baseline_m == pytest.approx(demo_rig().baseline_m, abs=1e-3)
    assert "rig recovered against truth" in text


def test_version_help_and_unknown_command(capsys):
    assert main(["--version"]) == 0
    assert "epipolar" in capsys.readouterr().out
    assert main(["calibrate", "--help"]) == 0
    assert "Examples" in capsys.readouterr().out
    assert main(["frobnicate"]) == 2


def test_calibrate_excludes_views_by_number_or_name_and_lists_their_influence(synthetic, tmp_path, capsys):
    out = tmp_path / "camera.json"
    names = sorted(p.name for p in synthetic.folder.glob("*.png"))
    code = main(["calibrate", "--board", BOARD, "-o", str(out), str(synthetic.folder), "--json", "--no-cache",
                 "--exclude", "2", "--exclude", names[5], "--exclude", "view_01[01].png"])
    summary = json.loads(capsys.readouterr().out)
    assert code == 0 and summary["views_used"] == 8 and summary["views_total"] == 12
    by_index = {v["index"]: v for v in summary["views"]}
    excluded = [k for k, v in by_index.items() if not v["used"]]
    assert excluded == [2, 5, 10, 11]
    assert by_index[2]["reason"] == "excluded with --exclude 2"
    assert by_index[10]["reason"] == "excluded with --exclude view_01[01].png"
    used = [v for v in summary["views"] if v["used"]]
    assert all(v["influence"] is not None and v["influence"] > 0.9 for v in used)  # ~1.0: the others cover most
    assert max(v["influence"] for v in used) > 1.0
    # the table says it too, and a name that is no image's is refused in one line
    assert main(["calibrate", "--board", BOARD, "-o", str(out), str(synthetic.folder), "--no-cache"]) == 0
    text = capsys.readouterr().out
    assert "worst σ without it" in text and "×1." in text
    assert main(["calibrate", "--board", BOARD, "-o", str(out), str(synthetic.folder), "--exclude", "nope.png"]) == 1
    err = capsys.readouterr().err
    assert "--exclude nope.png: no image of that name among the 12 given (view_000.png" in err
    assert main(["calibrate", "--board", BOARD, "-o", str(out), str(synthetic.folder), "--exclude", "12"]) == 1
    assert "there are 12 images, numbered 0 to 11" in capsys.readouterr().err
