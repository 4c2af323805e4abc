"""Disparity scores, Middlebury masks and scenes, and the eval-disparity command."""

import json
import math

import cv2
import numpy as np
import pytest
from numpy.testing import assert_array_equal

from conftest import data_dir, png_file
from epipolar.cli import main
from epipolar.core.errors import FileFormatError, InputError
from epipolar.depth.evaluation import DisparityScores, evaluate_disparity
from epipolar.io.depth_files import write_pfm
from epipolar.io.middlebury import load_middlebury_scene, middlebury_scenes, read_mask


# --- scores ----------------------------------------------------------------------------
def test_ten_pixels_with_known_errors():
    truth = np.full((2, 5), 20.0)
    errors = np.array([0.0, 0.5, -0.9, 1.5, -1.0, 2.5, 3.0, -5.0])  # 8 estimates
    disp = np.full(10, np.nan)
    disp[:8] = 20.0 + errors
    disp = disp.reshape(2, 5)  # the last two pixels have no estimate
    s = evaluate_disparity(disp, truth, thresholds_px=(0.5, 1.0, 2.0, 4.0))
    assert s.n_evaluated == 10 and s.density == 0.8
    # error > t is bad: 0.5 and 1.0 are not bad at t = 0.5 and 1.0
    assert s.bad == pytest.approx(((6 + 2) / 10, (4 + 2) / 10, (3 + 2) / 10, (1 + 2) / 10))
    assert s.bad_estimated == pytest.approx((6 / 8, 4 / 8, 3 / 8, 1 / 8))
    abs_err = np.abs(errors)
    assert s.mean_abs_error_px == pytest.approx(abs_err.mean())
    assert s.rms_px == pytest.approx(math.sqrt(np.mean(abs_err**2)))
    assert s.bad_at(2) == pytest.approx(0.5) and s.bad_at(2.0, estimated=True) == pytest.approx(3 / 8)
    with pytest.raises(InputError, match="no score for a threshold of 3 px"):
        s.bad_at(3)


def test_mask_unknown_truth_and_negative_estimates():
    truth = np.array([[10.0, np.nan, 0.0, np.inf], [10.0, 10.0, 10.0, 10.0]])
    disp = np.array([[10.0, 99.0, 99.0, 99.0], [-1.0, np.inf, 10.5, 30.0]])
    mask = np.array([[True, True, True, True], [True, True, True, False]])
    s = evaluate_disparity(disp, truth, mask=mask)
    # evaluated: (0,0), (1,0), (1,1), (1,2); (1,1) has no estimate (inf); -1 is an estimate with error 11
    assert s.n_evaluated == 4 and s.density == 0.75
    assert s.bad == pytest.approx((0.5, 0.5, 0.5))
    assert s.bad_estimated == pytest.approx((1 / 3, 1 / 3, 1 / 3))
    assert s.mean_abs_error_px == pytest.approx((0 + 11 + 0.5) / 3)


def test_no_estimates_at_all_and_json():
    s = evaluate_disparity(np.full((3, 3), np.nan), np.ones((3, 3)), thresholds_px=[2])
    assert s.bad == (1.0,) and math.isnan(s.bad_estimated[0]) and s.density == 0.0
    assert math.isnan(s.mean_abs_error_px) and math.isnan(s.rms_px)
    d = s.to_dict()
    assert json.loads(json.dumps(d, allow_nan=False)) == {
        "thresholds_px": [2.0], "bad": {"2": 1.0}, "bad_estimated": {"2": None}, "mean_abs_error_px": None,
        "rms_px": None, "density": 0.0, "n_evaluated": 9}


def test_scores_are_frozen():
    s = evaluate_disparity(np.ones((2, 2)), np.ones((2, 2)))
    assert isinstance(s, DisparityScores) and s.bad == (0.0, 0.0, 0.0)
    with pytest.raises(AttributeError):
        s.n_evaluated = 3


def test_evaluation_errors():
    with pytest.raises(InputError, match=r"disparity has shape \(2, 3\).*ground_truth has \(3, 2\)"):
        evaluate_disparity(np.ones((2, 3)), np.ones((3, 2)))
    with pytest.raises(InputError, match="nothing to evaluate"):
        evaluate_disparity(np.ones((2, 2)), np.full((2, 2), np.nan))
    with pytest.raises(InputError, match="nothing to evaluate.*inside the mask"):
        evaluate_disparity(np.ones((2, 2)), np.ones((2, 2)), mask=np.zeros((2, 2), bool))
    with pytest.raises(InputError, match="boolean.*read_mask"):
        evaluate_disparity(np.ones((2, 2)), np.ones((2, 2)), mask=np.full((2, 2), 255, np.uint8))
    with pytest.raises(InputError, match=r"mask has shape \(2, 3\)"):
        evaluate_disparity(np.ones((2, 2)), np.ones((2, 2)), mask=np.ones((2, 3), bool))
    with pytest.raises(InputError, match="2-D"):
        evaluate_disparity(np.ones(4), np.ones(4))
    for bad in ((), (0,), (-1, 2), (math.nan,), "ab"):
        with pytest.raises(InputError, match="thresholds_px"):
            evaluate_disparity(np.ones((2, 2)), np.ones((2, 2)), thresholds_px=bad)


# --- masks -----------------------------------------------------------------------------
def test_read_mask_keeps_only_255(tmp_path):
    raw = np.array([[0, 128, 255], [255, 254, 1]], np.uint8)
    assert_array_equal(read_mask(png_file(tmp_path / "m.png", raw)), [[False, False, True], [True, False, False]])
    assert_array_equal(read_mask(png_file(tmp_path / "rgb.png", np.dstack([raw] * 3)))[0], [False, False, True])


def test_read_mask_refuses_a_0_1_mask_and_16_bits(tmp_path):
    with pytest.raises(FileFormatError, match="only 0 and 1"):
        read_mask(png_file(tmp_path / "m01.png", np.array([[0, 1]], np.uint8)))
    with pytest.raises(FileFormatError, match="16-bit"):
        read_mask(png_file(tmp_path / "m16.png", np.array([[0, 255]], np.uint16)))
    with pytest.raises(InputError, match="no such file"):
        read_mask(tmp_path / "none.png")


# --- Middlebury scenes (synthetic folders) ---------------------------------------------
def _pair(folder, left, right, w, h):
    rng = np.random.default_rng(1)
    png_file(folder / left, rng.integers(0, 256, (h, w, 3), dtype=np.uint8))
    png_file(folder / right, rng.integers(0, 256, (h, w, 3), dtype=np.uint8))


def test_load_2014_scene(tmp_path):
    folder = tmp_path / "Toy-2014"
    folder.mkdir()
    _pair(folder, "im0.png", "im1.png", 6, 4)
    gt = np.full((4, 6), 12.25, np.float32)
    gt[0, 0] = np.inf
    write_pfm(folder / "disp0GT.pfm", gt)
    mask = np.full((4, 6), 255, np.uint8)
    mask[1, 1], mask[2, 2] = 128, 0
    png_file(folder / "mask0nocc.png", mask)
    (folder / "calib.txt").write_text("cam0=[1 0 0; 0 1 0; 0 0 1]\nndisp=40\nvmin=12\n")
    scene = load_middlebury_scene(folder)
    assert scene.name == "Toy-2014" and scene.ndisp == 40 and scene.calib_path == folder / "calib.txt"
    assert scene.left.shape == (4, 6, 3) and scene.left.dtype == np.uint8 and scene.right.shape == (4, 6, 3)
    assert np.isnan(scene.disparity[0, 0]) and scene.disparity[1, 0] == 12.25
    assert scene.mask.sum() == 24 - 3 and not scene.mask[0, 0] and not scene.mask[1, 1]
    (folder / "calib.txt").write_text("cam0=[1 0 0; 0 1 0; 0 0 1]\n")
    with pytest.raises(FileFormatError, match="no 'ndisp=' line"):
        load_middlebury_scene(folder)


def test_load_2001_scene_scale_from_info_txt(tmp_path):
    folder = tmp_path / "tsukuba"
    folder.mkdir()
    _pair(folder, "imL.png", "imR.png", 5, 3)
    raw = np.full((3, 5), 160, np.uint8)
    raw[0] = 0
    png_file(folder / "groundtruth.png", np.dstack([raw] * 3))
    nonocc = np.full((3, 5), 255, np.uint8)
    nonocc[2, 4] = 0
    png_file(folder / "nonocc.png", nonocc)
    (folder / "info.txt").write_text("16\n15")
    scene = load_middlebury_scene(folder)
    assert scene.ndisp == 15 and scene.calib_path is None
    assert np.nanmax(scene.disparity) == 10.0 and np.isnan(scene.disparity[0]).all()
    assert scene.mask.sum() == 9  # 10 with ground truth, one occluded
    (folder / "info.txt").unlink()
    with pytest.raises(InputError, match="scale is not known"):
        load_middlebury_scene(folder)
    assert load_middlebury_scene(folder, gt_scale=16).ndisp == 10  # ceil(max) without info.txt


def test_load_2003_and_2005_scenes_scale_from_size(tmp_path):
    cones = tmp_path / "cones"
    cones.mkdir()
    _pair(cones, "im2.png", "im6.png", 450, 375)
    raw = np.full((375, 450), 100, np.uint8)
    raw[:, :10] = 0
    raw[0, 20] = 221
    png_file(cones / "disp2.png", raw)
    scene = load_middlebury_scene(cones)
    assert np.nanmax(scene.disparity) == pytest.approx(55.25) and scene.ndisp == 56
    assert scene.mask.sum() == 375 * 440 and scene.calib_path is None

    reindeer = tmp_path / "reindeer"
    reindeer.mkdir()
    _pair(reindeer, "view1.png", "view5.png", 671, 20)
    png_file(reindeer / "disp1.png", np.full((20, 671), 201, np.uint8))
    scene = load_middlebury_scene(reindeer)
    assert np.nanmax(scene.disparity) == 100.5 and scene.ndisp == 101
    assert load_middlebury_scene(reindeer, gt_scale=1).ndisp == 201

    odd = tmp_path / "odd"
    odd.mkdir()
    _pair(odd, "view1.png", "view5.png", 300, 20)
    png_file(odd / "disp1.png", np.full((20, 300), 50, np.uint8))
    with pytest.raises(InputError, match="300 px wide is not one of the known sizes.*gt_scale"):
        load_middlebury_scene(odd)


def test_scene_errors(tmp_path):
    with pytest.raises(InputError, match="no such folder"):
        load_middlebury_scene(tmp_path / "none")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(InputError, match=r"no known layout; looked for im0.png, im1.png and disp0GT.pfm \(2014\)"):
        load_middlebury_scene(empty)
    _pair(empty, "im0.png", "im1.png", 4, 3)
    with pytest.raises(InputError, match="It has im0.png, im1.png but not the rest"):
        load_middlebury_scene(empty)
    write_pfm(empty / "disp0GT.pfm", np.ones((3, 5)))
    with pytest.raises(FileFormatError, match="ground truth disp0GT.pfm is 5x3 but im0.png is 4x3"):
        load_middlebury_scene(empty)
    write_pfm(empty / "disp0GT.pfm", np.full((3, 4), np.inf))
    with pytest.raises(FileFormatError, match="no known disparity"):
        load_middlebury_scene(empty)
    write_pfm(empty / "disp0GT.pfm", np.ones((3, 4)))
    png_file(empty / "mask0nocc.png", np.full((2, 4), 255, np.uint8))
    with pytest.raises(FileFormatError, match="mask mask0nocc.png is 4x2"):
        load_middlebury_scene(empty)


def test_middlebury_scenes_sorted_skipping_other_folders(tmp_path):
    for name in ("b-scene", "a-scene"):
        folder = tmp_path / name
        folder.mkdir()
        _pair(folder, "im0.png", "im1.png", 4, 3)
        write_pfm(folder / "disp0GT.pfm", np.full((3, 4), 7.5))
    (tmp_path / "notes").mkdir()
    (tmp_path / "README.txt").write_text("hi")
    scenes = middlebury_scenes(tmp_path)
    assert [s.name for s in scenes] == ["a-scene", "b-scene"]
    assert scenes[0].ndisp == 8 and scenes[0].calib_path is None and scenes[0].mask.all()
    with pytest.raises(InputError, match="no scene folder"):
        middlebury_scenes(tmp_path / "notes")
    with pytest.raises(InputError, match="no such folder"):
        middlebury_scenes(tmp_path / "none")


# --- the command -----------------------------------------------------------------------
@pytest.fixture
def disp_files(tmp_path):
    truth = np.full((4, 5), 10.0, np.float32)
    truth[0, 0] = np.nan
    disp = truth + 0.5
    disp[1, :2] = [13.0, np.nan]
    write_pfm(tmp_path / "gt.pfm", truth)
    write_pfm(tmp_path / "disp.pfm", disp)
    return tmp_path


def test_cli_table(disp_files, capsys):
    assert main(["eval-disparity", str(disp_files / "disp.pfm"), str(disp_files / "gt.pfm")]) == 0
    out = capsys.readouterr().out
    assert "bad-2" in out and "bad-4" in out and "10.53 %" in out and "19" in out and "RMS" in out


def test_cli_json_with_mask_and_png_scale(disp_files, capsys):
    raw = np.full((4, 5), 40, np.uint8)  # 10 px at x4
    raw[0, 0] = 0
    png_file(disp_files / "gt.png", raw)
    mask = np.full((4, 5), 255, np.uint8)
    mask[1, 0] = 128
    png_file(disp_files / "mask.png", mask)
    code = main(["eval-disparity", str(disp_files / "disp.pfm"), str(disp_files / "gt.png"), "--gt-scale", "4",
                 "--mask", str(disp_files / "mask.png"), "--thresholds", "0.25,1", "--json"])
    assert code == 0
    result = json.loads(capsys.readouterr().out)
    assert result["n_evaluated"] == 18 and result["thresholds_px"] == [0.25, 1.0]
    assert result["bad"] == {"0.25": pytest.approx(1.0), "1": pytest.approx(1 / 18)}
    assert result["bad_estimated"]["1"] == 0.0 and result["mean_abs_error_px"] == pytest.approx(0.5)
    assert result["density"] == pytest.approx(17 / 18)


def test_cli_errors(disp_files, capsys):
    png_file(disp_files / "gt.png", np.full((4, 5), 40, np.uint8))
    assert main(["eval-disparity", str(disp_files / "disp.pfm"), str(disp_files / "gt.png")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "--gt-scale" in err
    write_pfm(disp_files / "small.pfm", np.ones((3, 5)))
    assert main(["eval-disparity", str(disp_files / "small.pfm"), str(disp_files / "gt.pfm")]) == 1
    assert "is 5x3 but the ground truth" in capsys.readouterr().err
    assert main(["eval-disparity", str(disp_files / "disp.pfm"), str(disp_files / "gt.pfm"),
                 "--thresholds", "1,x"]) == 2
    assert main(["eval-disparity", str(disp_files / "none.pfm"), str(disp_files / "gt.pfm")]) == 1
    assert "no such file" in capsys.readouterr().err


def test_cli_help_teaches_by_example(capsys):
    assert main(["eval-disparity", "--help"]) == 0
    out = capsys.readouterr().out
    assert "Examples:" in out and "epipolar eval-disparity disp.pfm" in out and "--gt-scale 4" in out


# --- real data -------------------------------------------------------------------------
#: bad-2.0 (%) of plain OpenCV SGBM on the non-occluded pixels (all pixels with GT for 2003/2005), no estimate = bad
SGBM_BAD2 = {"Adirondack-2014Q": 17.0, "Motorcycle-2014Q": 12.5, "Pipes-2014Q": 16.3, "Tsukuba-2001": 3.3,
             "Cones-2003": 21.6, "Reindeer-2005": 30.4}
NDISP = {"Adirondack-2014Q": 73, "Motorcycle-2014Q": 70, "Pipes-2014Q": 75, "Tsukuba-2001": 15,
         "Cones-2003": 55, "Reindeer-2005": 101}


@pytest.fixture(scope="module")
def scenes():
    return {s.name: s for s in middlebury_scenes(data_dir("middlebury"))}


def _sgbm(scene) -> np.ndarray:
    n = -(-scene.ndisp // 16) * 16
    sgbm = cv2.StereoSGBM_create(minDisparity=0, numDisparities=n, blockSize=5, P1=8 * 3 * 25, P2=32 * 3 * 25,
                                 disp12MaxDiff=1, uniquenessRatio=10, speckleWindowSize=100, speckleRange=2,
                                 mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)
    raw = sgbm.compute(scene.left, scene.right)
    return np.where(raw < 0, np.nan, raw / 16.0).astype(np.float32)


@pytest.mark.realdata
def test_middlebury_scenes_load(scenes):
    assert sorted(scenes) == sorted(SGBM_BAD2)
    for name, scene in scenes.items():
        assert scene.ndisp == NDISP[name], name
        assert scene.left.shape == scene.right.shape and scene.left.shape[:2] == scene.disparity.shape
        assert scene.left.dtype == np.uint8 and scene.left.shape[2] == 3
        known = np.isfinite(scene.disparity)
        assert not scene.mask[~known].any() and 0.3 < scene.mask.mean() < 1.0
        assert np.nanmax(scene.disparity) <= scene.ndisp + 5  # right scale: not 2x, 4x or 255x off
        assert (scene.calib_path is not None) == name.endswith("2014Q")


@pytest.mark.realdata
@pytest.mark.parametrize("name", sorted(SGBM_BAD2))
def test_sgbm_baseline_bad2(scenes, name):
    scene = scenes[name]
    scores = evaluate_disparity(_sgbm(scene), scene.disparity, mask=scene.mask)
    assert 100 * scores.bad_at(2.0) == pytest.approx(SGBM_BAD2[name], abs=0.2)
    assert scores.bad_at(2.0, estimated=True) < scores.bad_at(2.0)


@pytest.mark.realdata
def test_cli_on_middlebury_ground_truth_against_itself(capsys):
    folder = data_dir("middlebury") / "Adirondack-2014Q"
    gt = str(folder / "disp0GT.pfm")
    assert main(["eval-disparity", gt, gt, "--mask", str(folder / "mask0nocc.png"), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["bad"]["2"] == 0.0 and result["density"] == 1.0 and result["n_evaluated"] == 325114
