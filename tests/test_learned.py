"""The learned matcher (``depth.learned``, ``--matcher mccnn``): the network against a plain
convolution, SGM against a loop over its definition, disparity against synthetic truth, every
refusal."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from epipolar.cli import main
from epipolar.core.camera import ImageSize
from epipolar.core.errors import InputError
from epipolar.depth.disparity import DisparityMatcher, DisparityOptions, Matcher
from epipolar.depth.learned import (
    LearnedCost,
    LearnedWeights,
    load_network,
    mccnn_features,
    sgm_aggregate,
)
from epipolar.depth.stereo_depth import StereoDepth
from epipolar.io.rig_file import save_rig
from epipolar.stereo.rectification import rectify_calibrated
from epipolar.synth.cameras import demo_rig
from epipolar.synth.scenes import plane_scene
from epipolar.synth.trace import rectified_depth, render_scene


def _valid_conv(x: np.ndarray, w: np.ndarray, b: np.ndarray, groups: int) -> np.ndarray:
    """Plain 'valid' cross-correlation, (C, H, W) -> (O, H-k+1, W-k+1), as torch's Conv2d."""
    o, i_per, k, _ = w.shape
    c, h, wd = x.shape
    out = np.zeros((o, h - k + 1, wd - k + 1))
    per_group = o // groups
    for oc in range(o):
        g = oc // per_group
        for ic in range(i_per):
            src = x[g * i_per + ic]
            for dy in range(k):
                for dx in range(k):
                    out[oc] += w[oc, ic, dy, dx] * src[dy:dy + h - k + 1, dx:dx + wd - k + 1]
        out[oc] += b[oc]
    return out


def _reference_features(image: np.ndarray, weights: str) -> np.ndarray:
    """MC-CNN fast as CNES defines it (torch Sequential of valid convolutions), from the shipped tensors."""
    import importlib.resources

    from epipolar.depth.learned import WEIGHT_FILES

    with importlib.resources.files("epipolar.depth").joinpath("weights", WEIGHT_FILES[LearnedWeights(weights)]).open(
            "rb") as f, np.load(f) as z:
        t = {k: z[k].astype(np.float64) for k in z.files if k.startswith("conv_blocks")}
    g = image.astype(np.float64)
    x = ((g - g.mean()) / g.std())[None]
    names = sorted({k.rsplit(".", 1)[0] for k in t}, key=lambda s: int(s.split(".")[1]))
    for i, name in enumerate(names):
        w, b = t[name + ".weight"], t[name + ".bias"]
        depthwise = w.shape[1] == 1 and w.shape[2] == 3 and x.shape[0] == w.shape[0]
        x = _valid_conv(x, w, b, groups=x.shape[0] if depthwise else 1)
        nxt = t[names[i + 1] + ".weight"] if i + 1 < len(names) else None
        # a ReLU after every layer except the last and a depthwise layer followed by its 1x1 partner
        if nxt is not None and not (w.shape[2] == 3 and nxt.shape[2] == 1):
            x = np.maximum(x, 0)
    return x / np.linalg.norm(x, axis=0, keepdims=True)


@pytest.mark.parametrize("weights", ["mb", "dfc"])
def test_features_are_the_network_of_the_shipped_weights(weights, rng):
    image = rng.integers(0, 256, (19, 23), dtype=np.uint8)
    got = mccnn_features(image, weights)
    assert got.shape == (19, 23, 64) and got.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(got, axis=2), 1.0, atol=1e-5)
    ref = _reference_features(image, weights)  # (64, 9, 13): the pixels whose 11x11 patch is inside
    # float32 through nine layers against float64: a few 1e-6 of a unit vector
    np.testing.assert_allclose(got[5:-5, 5:-5].transpose(2, 0, 1), ref, atol=2e-5)


def test_weights_say_where_they_come_from_and_what_they_saw():
    for w in LearnedWeights:
        net = load_network(w)
        assert net.channels == 64
        assert "mccnn-1.4.1" in net.source and "sha256=" in net.source
    assert "Middlebury" in load_network("mb").training
    assert "no Middlebury scene" in load_network("dfc").training
    with pytest.raises(InputError, match="weights: 'kitti' is not one of mb, mb-full, dfc"):
        load_network("kitti")
    with pytest.raises(InputError, match="expected an 8-bit"):
        mccnn_features(np.zeros((8, 8), np.float32))


def _naive_sgm(C: np.ndarray, p1: float, p2: float, directions, guide=None, edge=(20.0, 4.0)) -> np.ndarray:
    """Hirschmüller's recursion pixel by pixel; C is (H, W, D); penalties divided by edge[1] where
    the guide image changes by edge[0] or more from the previous pixel on the path."""
    h, w, nd = C.shape
    total = np.zeros(C.shape)
    for dy, dx in directions:
        L = np.zeros(C.shape)
        ys = range(h) if dy >= 0 else range(h - 1, -1, -1)
        xs = list(range(w)) if dx >= 0 else list(range(w - 1, -1, -1))
        for y in ys:
            for x in xs:
                py, px = y - dy, x - dx
                if not (0 <= py < h and 0 <= px < w):
                    L[y, x] = C[y, x]
                    continue
                prev = L[py, px]
                m = prev.min()
                f = 1.0 if guide is None or abs(guide[y, x] - guide[py, px]) < edge[0] else 1.0 / edge[1]
                best = np.minimum(prev, m + p2 * f)
                best[1:] = np.minimum(best[1:], prev[:-1] + p1 * f)
                best[:-1] = np.minimum(best[:-1], prev[1:] + p1 * f)
                L[y, x] = C[y, x] + best - m
        total += L
    return total


@pytest.mark.parametrize("paths", [4, 8])
@pytest.mark.parametrize("threads", [1, 2])
def test_sgm_is_hirschmullers_recursion(paths, threads, rng):
    C = rng.random((7, 9, 5)).astype(np.float32)  # (H, W, D)
    directions = [(0, 1), (0, -1), (1, 0), (-1, 0), (1, 1), (1, -1), (-1, 1), (-1, -1)][:paths]
    ref = _naive_sgm(C.astype(np.float64), 0.1, 0.5, directions)
    got = sgm_aggregate(np.ascontiguousarray(C.transpose(0, 2, 1)), p1=0.1, p2=0.5, paths=paths, threads=threads)
    np.testing.assert_allclose(got.transpose(0, 2, 1), ref, atol=1e-5)


def test_sgm_penalties_drop_at_edges_of_the_guide(rng):
    C = rng.random((6, 8, 5)).astype(np.float32)
    guide = rng.integers(0, 60, (6, 8)).astype(np.float32)  # about a third of the steps are edges (>= 20)
    directions = [(0, 1), (0, -1), (1, 0), (-1, 0), (1, 1), (1, -1), (-1, 1), (-1, -1)]
    ref = _naive_sgm(C.astype(np.float64), 0.2, 0.9, directions, guide=guide, edge=(20.0, 4.0))
    got = sgm_aggregate(np.ascontiguousarray(C.transpose(0, 2, 1)), p1=0.2, p2=0.9, guide=guide, edge_step=20.0,
                        edge_divisor=4.0)
    np.testing.assert_allclose(got.transpose(0, 2, 1), ref, atol=1e-5)
    plain = sgm_aggregate(np.ascontiguousarray(C.transpose(0, 2, 1)), p1=0.2, p2=0.9)
    assert not np.allclose(plain, got)  # the guide made a difference
    with pytest.raises(InputError, match="guide: expected an image of 8x6, got 6x8"):
        sgm_aggregate(np.ascontiguousarray(C.transpose(0, 2, 1)), p1=0.2, p2=0.9, guide=guide.T)
    with pytest.raises(InputError, match="need edge_step > 0 and edge_divisor >= 1"):
        sgm_aggregate(np.ascontiguousarray(C.transpose(0, 2, 1)), p1=0.2, p2=0.9, guide=guide, edge_divisor=0.5)


def test_sgm_refuses_what_it_cannot_aggregate():
    C = np.zeros((4, 3, 5), np.float32)
    with pytest.raises(InputError, match=r"expected an \(H, D, W\) float32 volume, got float64"):
        sgm_aggregate(C.astype(np.float64), p1=0.1, p2=0.5)
    with pytest.raises(InputError, match="paths: expected 4 or 8, got 6"):
        sgm_aggregate(C, p1=0.1, p2=0.5, paths=6)
    with pytest.raises(InputError, match="need 0 <= p1 < p2"):
        sgm_aggregate(C, p1=0.5, p2=0.5)


def _shifted_pair(rng, d: int, h: int = 48, w: int = 96) -> tuple[np.ndarray, np.ndarray]:
    base = cv2.GaussianBlur(rng.integers(0, 256, (h, w + d), dtype=np.uint8), (0, 0), 1.0)
    return np.ascontiguousarray(base[:, :w]), np.ascontiguousarray(base[:, d:d + w])  # right(x - d) = left(x)


def test_learned_cost_finds_a_known_shift_left_and_right(rng):
    left, right = _shifted_pair(rng, 7)
    d_left, d_right = LearnedCost()(left, right, 0, 16)
    inner = (slice(6, -6), slice(20, -6))
    assert np.nanmedian(np.abs(d_left[inner] - 7)) < 0.05
    assert np.mean(np.abs(d_left[inner] - 7) < 0.5) > 0.98
    assert np.nanmedian(np.abs(d_right[6:-6, 6:-20] - 7)) < 0.05  # sub-pixel, with the left side's parabola
    assert np.mean(np.abs(d_right[6:-6, 6:-20] - 7) < 0.5) > 0.98
    # no match is ever left of the right image's edge (there the true one is not in the image)
    edge = d_left[:, :7]
    assert np.all(np.isnan(edge) | (edge <= np.arange(7) + 0.5))


def test_the_right_disparity_is_sub_pixel_as_the_left_one(rng):
    # a shift of 7.5 px: a whole-pixel right winner is 0.5 px off everywhere, a parabola is not
    h, w = 48, 96
    fine = cv2.GaussianBlur(rng.integers(0, 256, (h, 2 * w + 16), dtype=np.uint8), (0, 0), 2.0)
    # each image pixel averages two fine columns: right x averages fine 2x + 15, 2x + 16, which is left x + 7.5
    left = cv2.resize(fine[:, 0:2 * w], (w, h), interpolation=cv2.INTER_AREA)
    right = cv2.resize(fine[:, 15:15 + 2 * w], (w, h), interpolation=cv2.INTER_AREA)
    d_left, d_right = LearnedCost()(left, right, 0, 16)
    assert abs(np.nanmedian(d_left[6:-6, 20:-6]) - 7.5) < 0.15
    inner = d_right[6:-6, 6:-20]
    assert abs(np.nanmedian(inner) - 7.5) < 0.15
    assert np.mean(np.abs(inner - 7.5) < 0.3) > 0.8


def test_the_learned_left_right_check_tries_both_right_pixels_beside_the_match(monkeypatch):
    # left x = 10 at 3.4 px matches right 6.6: right pixel 6 says 3.3 (agrees), right 7 says 8
    # (the other side of an edge); the nearest right pixel alone (7) would drop it
    d_left = np.full((4, 32), np.nan, np.float32)
    d_left[:, 10] = 3.4
    d_right = np.full((4, 32), 8.0, np.float32)
    cases = [(3.3, 8.0, True), (2.3, 8.0, False), (8.0, 4.3, True), (8.0, 2.3, False)]  # right 6, right 7, kept?
    for row, (r6, r7, _) in enumerate(cases):
        d_right[row, 6], d_right[row, 7] = r6, r7
    monkeypatch.setattr(LearnedCost, "__call__", lambda self, left, right, lo, num: (d_left.copy(), d_right.copy()))
    options = DisparityOptions.preset("balanced", matcher="mccnn", speckle_window=0, refine_iterations=0, fill=False)
    image = np.zeros((4, 32), np.uint8)
    result = DisparityMatcher(options.with_range(0, 16))(image, image)
    assert [bool(result.measured[row, 10]) for row in range(4)] == [kept for *_, kept in cases]
    assert result.measured.sum() == 2 and np.all(result.disparity[result.measured] == np.float32(3.4))


def test_bands_of_rows_give_the_whole_image_s_answer(rng):
    left, right = _shifted_pair(rng, 5, h=150, w=64)
    whole = LearnedCost()(left, right, -2, 16)[0]
    banded_cost = LearnedCost(max_volume_mib=0.5)  # 0.5 MiB: bands of 48 rows, 16 of them overlap
    assert banded_cost.band_rows(64, 16) < 150
    banded = banded_cost(left, right, -2, 16)[0]
    inner = (slice(6, -6), slice(12, -6))
    assert np.mean(np.abs(banded[inner] - whole[inner]) < 0.1) > 0.98


def test_a_search_too_wide_for_the_memory_is_refused_before_any_work():
    with pytest.raises(InputError, match="search fewer disparities"):
        LearnedCost(max_volume_mib=1.0).band_rows(4000, 1024)
    big = np.zeros((60, 4000), np.uint8)
    with pytest.raises(InputError, match="needs 3000 MiB"):
        LearnedCost(max_volume_mib=1.0)(big, big, 0, 1024)


@pytest.fixture(scope="module")
def plane_world():
    rig = demo_rig(image_size=ImageSize(160, 120))
    rect = rectify_calibrated(rig)
    scene = plane_scene(rig, 1.5)
    left = render_scene(rig.left, scene)
    right = render_scene(rig.right, scene, camera_from_scene=rig.right_from_left)
    return rig, rect, scene, left, right


def test_mccnn_depth_of_a_plane_within_its_sigma(plane_world):
    rig, rect, scene, left, right = plane_world
    engine = StereoDepth(rig, rect, near_m=0.8, far_m=6.0, matcher="mccnn")
    assert engine.options.matcher is Matcher.MCCNN
    frame = engine(left, right)
    truth = rectified_depth(rect, scene)
    rel = (frame.depth_m - truth) / truth
    assert frame.valid_fraction > 0.8
    assert abs(np.nanmedian(rel)) < 0.003  # the shared Gauss-Newton refinement: no pixel locking
    sigma = frame.sigma_m[frame.valid]
    err = np.abs(frame.depth_m - truth)[frame.valid]
    assert np.mean(err <= 2 * sigma) > 0.95  # the σ model (0.25 px) holds for the learned matcher too
    assert frame.disparity.options.to_dict()["matcher"] == "mccnn"


def test_mccnn_on_a_vertical_rig_is_the_transposed_match(rng):
    left, right = _shifted_pair(rng, 6, h=40, w=80)
    options = DisparityOptions.preset("balanced", matcher="mccnn", refine_iterations=0).with_range(0, 16)
    flat = DisparityMatcher(options)(left, right)
    upright = DisparityMatcher(options, vertical=True)(left.T.copy(), right.T.copy())
    np.testing.assert_allclose(upright.disparity, flat.disparity.T, atol=1e-5, equal_nan=True)


def test_mccnn_options_refuse_what_does_not_fit():
    with pytest.raises(InputError, match="wls: the WLS filter needs OpenCV's matchers"):
        DisparityOptions(matcher="mccnn", wls=True)
    with pytest.raises(InputError, match="sgm_paths: expected 4 or 8, got 5"):
        DisparityOptions(matcher="mccnn", sgm_paths=5)
    with pytest.raises(InputError, match="cost_p1: expected a number from 0 to below cost_p2"):
        DisparityOptions(matcher="mccnn", cost_p1=2.0, cost_p2=1.0)
    with pytest.raises(InputError, match="cost_edge_divisor: expected a number >= 1, got 0.5"):
        DisparityOptions(matcher="mccnn", cost_edge_divisor=0.5)
    with pytest.raises(InputError, match="weights: 'imagenet' is not one of mb, mb-full, dfc"):
        DisparityOptions(matcher="mccnn", weights="imagenet")
    with pytest.raises(InputError, match="matcher: 'census' is not one of sgbm, bm, mccnn"):
        StereoDepth(demo_rig(image_size=ImageSize(160, 120)), matcher="census")


def test_depth_cli_with_the_learned_matcher(plane_world, tmp_path, capsys):
    rig, _rect, _scene, left, right = plane_world
    save_rig(tmp_path / "rig.json", rig)
    cv2.imwrite(str(tmp_path / "l.png"), left)
    cv2.imwrite(str(tmp_path / "r.png"), right)
    out = tmp_path / "out"
    assert main(["depth", "--rig", str(tmp_path / "rig.json"), str(tmp_path / "l.png"), str(tmp_path / "r.png"),
                 "-o", str(out), "--range", "80cm..6m", "--matcher", "mccnn", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["options"]["matcher"] == "mccnn"
    assert summary["options"]["weights"] == "mb"
    depth = np.load(out / "depth.npy")
    assert np.nanmedian(depth) == pytest.approx(1.5, rel=0.01)


def test_run_with_the_learned_matcher(plane_world, tmp_path):
    rig, _rect, _scene, left, right = plane_world
    save_rig(tmp_path / "rig.json", rig)
    for side, image in (("left", left), ("right", right)):
        (tmp_path / side).mkdir()
        cv2.imwrite(str(tmp_path / side / "000.png"), image)
    out = tmp_path / "d.txt"
    assert main(["run", "--rig", str(tmp_path / "rig.json"), str(tmp_path / "left"), str(tmp_path / "right"),
                 "-o", str(out), "--no-health", "--once", "--matcher", "mccnn",
                 "--range", "80cm..6m", "-q"]) == 0
    text = out.read_text()
    assert "status: ok" in text
