"""The disparity range to search: a data set's own, the scene's from a coarse pass, and `epipolar
depth` with its defaults on an imported rectified set (no blind strip, no guessed range).

The world: an already-rectified 320x240 pair, f = 280 px, B = 0.2 m (the issue's 640-px rig at
half size), looking at the depth scene: strips at 1, 2, 4 and 8 m (56, 28, 14 and 7 px of
disparity) before a wall at 12 m (4.7 px).
"""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from conftest import data_dir
from epipolar.cli import main
from epipolar.core.camera import ImageSize
from epipolar.core.errors import InputError
from epipolar.depth.disparity import DisparityOptions, disparity_range
from epipolar.depth.search_range import given_range, scene_disparity_range, search_bound, to_search
from epipolar.depth.stereo_depth import StereoDepth
from epipolar.stereo.rectification import rectified_pair
from epipolar.synth.scenes import depth_scene
from epipolar.synth.trace import rectified_depth, render_scene

SIZE = ImageSize(320, 240)
F_PX, BASELINE_M = 280.0, 0.2


@pytest.fixture(scope="module")
def world():
    K = np.array([[F_PX, 0.0, 159.5], [0.0, F_PX, 119.5], [0.0, 0.0, 1.0]])
    rig, rect = rectified_pair(SIZE, K, K.copy(), BASELINE_M)
    scene = depth_scene(rig, ranges_m=(1, 2, 4, 8), rect=rect)
    left = render_scene(rig.left, scene, color=True)
    right = render_scene(rig.right, scene, camera_from_scene=rig.right_from_left, color=True)
    truth = rectified_depth(rect, scene)
    return rig, rect, left, right, truth


def test_the_coarse_pass_finds_the_scene_range(world):
    _, rect, left, right, truth = world
    bound = search_bound(rect, 0.5, 20.0)  # 2.8 .. 112 px
    assert bound == (0, 128)
    lo, num = scene_disparity_range(left, right, bound=bound)
    d_true = F_PX * BASELINE_M / truth
    assert lo <= np.nanmin(d_true) and np.nanmax(d_true) <= lo + num  # 4.7 .. 56 px, all of it
    assert num <= 80 and num % 16 == 0  # and not the 128 of the bound


def test_a_pair_without_texture_keeps_the_bound():
    grey = np.full((240, 320), 128, np.uint8)
    assert scene_disparity_range(grey, grey, bound=(0, 64)) == (0, 64)
    small = np.full((60, 100), 128, np.uint8)  # too small to reduce: the bound
    assert scene_disparity_range(small, small, bound=(0, 32)) == (0, 32)


def test_coarse_pass_errors(world):
    _, _, left, right, _ = world
    with pytest.raises(InputError, match="bound: num_disparities must be a positive multiple of 16, got 40"):
        scene_disparity_range(left, right, bound=(0, 40))
    with pytest.raises(InputError, match="left, right: expected two 8-bit images of one size"):
        scene_disparity_range(left, right[:100], bound=(0, 64))
    with pytest.raises(InputError, match=r"bound: disparities 0..320 px do not fit images 320 px across"):
        scene_disparity_range(left, right, bound=(0, 320))
    with pytest.raises(InputError, match="factor: expected an integer of at least 2"):
        scene_disparity_range(left, right, bound=(0, 64), factor=1)


def test_a_bound_clips_what_the_images_cannot_hold(world):
    _, rect, _, _, _ = world
    with pytest.raises(InputError, match="needs 1136 disparities"):  # 5 cm: 1120 px
        disparity_range(rect, 0.05, 20.0)
    lo, num = search_bound(rect, 0.05, 20.0)
    assert lo + num < SIZE.width and num == 304
    with pytest.raises(InputError, match="need 0 < near < far"):
        search_bound(rect, 2.0, 1.0)


def test_a_data_set_carries_its_range():
    K = np.array([[F_PX, 0.0, 159.5], [0.0, F_PX, 119.5], [0.0, 0.0, 1.0]])
    _, rect = rectified_pair(SIZE, K, K.copy(), BASELINE_M, disparity_range_px=(0.0, 72.0))
    assert rect.given and given_range(rect) == to_search(0.0, 72.0) == (-2, 80)
    _, bare = rectified_pair(SIZE, K, K.copy(), BASELINE_M)
    assert bare.given and given_range(bare) is None


def test_depth_with_a_range_found_per_pair(world):
    rig, rect, left, right, truth = world
    options = DisparityOptions.preset().with_range(*search_bound(rect, 0.5, 20.0))
    engine = StereoDepth(rig, rect, options=options, auto_range=True)
    frame = engine(left, right)
    assert frame.disparity.options.num_disparities <= 80 and "search" in frame.time_s
    rel = (frame.depth_m - truth) / truth
    assert abs(float(np.nanmedian(rel))) < 0.005
    assert engine(left, right).disparity.options == frame.disparity.options  # one matcher, kept


def _write_set(folder, rect) -> tuple[str, str, str]:
    """The pair as a Middlebury 2014 scene: im0.png, im1.png and calib.txt."""
    f, cx, cy = rect.P1[0, 0], rect.P1[0, 2], rect.P1[1, 2]
    (folder / "calib.txt").write_text(
        f"cam0=[{f} 0 {cx}; 0 {f} {cy}; 0 0 1]\ncam1=[{f} 0 {cx}; 0 {f} {cy}; 0 0 1]\ndoffs=0\n"
        f"baseline={1000 * BASELINE_M}\nwidth={SIZE.width}\nheight={SIZE.height}\nndisp=64\n")
    return str(folder / "calib.txt"), str(folder / "im0.png"), str(folder / "im1.png")


def test_depth_defaults_on_an_imported_set(world, tmp_path, capsys):
    """`import-rig --format middlebury` then `depth` with no range and no --rectified: the set's
    own range (0..63), the strip on the left measured where the right camera saw it. Before:
    0.5..20 m through Q, a search of 128 px and the left 128 columns (40 %) unmeasured: 59.7 %
    of the pixels measured, now 81.0 % (columns 20-70 are wall hidden from the right camera by
    the strip at 1 m, and stay unmeasured)."""
    _, rect, left, right, truth = world
    calib, im0, im1 = _write_set(tmp_path, rect)
    cv2.imwrite(im0, left)
    cv2.imwrite(im1, right)
    rig_json = tmp_path / "rig.json"
    assert main(["import-rig", "--format", "middlebury", calib, "-o", str(rig_json)]) == 0
    capsys.readouterr()
    out = tmp_path / "out"
    assert main(["depth", "--rig", str(rig_json), im0, im1, "-o", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["disparity_range_from"] == "the data set's own range (rig file)"
    assert summary["disparity_range_px"] == [-2, 78]
    assert summary["measured_fraction"] > 0.78  # was 0.597
    depth = np.load(out / "depth.npy")
    assert np.isfinite(depth[:, 80:128]).mean() > 0.95  # inside the old blind strip: was 0
    assert abs(float(np.nanmedian((depth - truth) / truth))) < 0.005

    # a rig file written before data sets carried their range: the scene's, from a coarse pass
    data = json.loads(rig_json.read_text())
    del data["rectification"]["given"], data["rectification"]["disparity_range_px"]
    old = tmp_path / "old.json"
    old.write_text(json.dumps(data))
    assert main(["depth", "--rig", str(old), im0, im1, "-o", str(tmp_path / "old"), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["disparity_range_from"] == "a coarse pass within 0.5..20 m"
    assert summary["disparity_range_px"][1] - summary["disparity_range_px"][0] <= 80
    assert summary["measured_fraction"] > 0.78


@pytest.mark.realdata
@pytest.mark.parametrize("scene", ["Adirondack-2014Q", "Motorcycle-2014Q", "Pipes-2014Q"])
def test_depth_defaults_on_the_real_middlebury_scenes(scene, tmp_path, capsys):
    """Measured with the defaults: 42.5, 45.6 and 33.0 % of the pixels before; 88.3, 90.4 and
    82.2 % now (the data set's range; the coarse pass gives the same), with `balanced`."""
    folder = data_dir("middlebury") / scene
    rig_json = tmp_path / "rig.json"
    assert main(["import-rig", "--format", "middlebury", str(folder / "calib.txt"), "-o", str(rig_json)]) == 0
    capsys.readouterr()
    assert main(["depth", "--rig", str(rig_json), str(folder / "im0.png"), str(folder / "im1.png"),
                 "-o", str(tmp_path / "out"), "--json", "--preset", "fast"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["disparity_range_px"] == [-2, 78] and summary["measured_fraction"] > 0.75


def test_run_keeps_an_imported_sets_range(world, tmp_path, capsys):
    """`run --rig middlebury.json` searched 1..10 m through Q (a 1..10 m search on this set is 56..5.6 px:
    the wall at 12 m, 4.7 px, lay outside it); now the set's own range, as `depth`, and --range still
    overrides."""
    from epipolar.depth.search_range import depth_span_m
    from epipolar.io.distances import read_distances

    _, rect, left, right, _ = world
    calib, im0, im1 = _write_set(tmp_path, rect)
    for folder, image in (("left", left), ("right", right)):
        (tmp_path / folder).mkdir()
        cv2.imwrite(str(tmp_path / folder / "000.png"), image)
    rig_json = tmp_path / "rig.json"
    assert main(["import-rig", "--format", "middlebury", calib, "-o", str(rig_json)]) == 0
    capsys.readouterr()
    base = ["run", "--rig", str(rig_json), "--left", str(tmp_path / "left"), "--right", str(tmp_path / "right"),
            "--once", "--no-health"]
    assert main([*base, "--out", str(tmp_path / "d.txt")]) == 0
    err = capsys.readouterr().err
    assert "(the data set's own range (rig file))" in err
    report = read_distances(tmp_path / "d.txt")
    near_m, far_m = depth_span_m(rect, 0.0, 63.0)  # ndisp=64: disparities 0..63
    assert report.near_m == pytest.approx(near_m, abs=1e-3) and math.isinf(far_m) and math.isinf(report.far_m)
    assert near_m == pytest.approx(F_PX * BASELINE_M / 63.0)
    # the sector of the wall is measured: 4.7 px lies inside 0..63, not inside 1..10 m's 5.6..56 px
    assert max(s.distance_m for s in report.sectors if s.known) > 10.0

    assert main([*base, "--out", str(tmp_path / "e.txt"), "--range", "1m..10m"]) == 0
    assert "(--range 1..10 m)" in capsys.readouterr().err
    report = read_distances(tmp_path / "e.txt")
    assert (report.near_m, report.far_m) == (1.0, 10.0)
