"""Tests of epipolar.pairs: files matched by number or order, side-by-side images, videos in step."""

from __future__ import annotations

import logging

import cv2
import numpy as np
import pytest

from conftest import data_dir
from epipolar import ImageSize, InputError
from epipolar.sources.pairs import (
    PairLayout,
    StereoPair,
    file_number,
    pair_files,
    pair_side_by_side,
    split_side_by_side,
)
from epipolar.sources.stereo import FramePair
from epipolar.sources.videos import VideoPairs, extract_pairs, pair_videos


def _png(path, value: int = 100, shape=(24, 32)):
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.full(shape, value, np.uint8))
    return path


def _folders(tmp_path, left_names, right_names):
    for k, name in enumerate(left_names):
        _png(tmp_path / "L" / name, 10 + k)
    for k, name in enumerate(right_names):
        _png(tmp_path / "R" / name, 10 + k)
    return tmp_path / "L", tmp_path / "R"


# --- files ------------------------------------------------------------------------------------
def test_file_number_is_the_last_run_of_digits():
    assert file_number("left01.jpg") == "01"
    assert file_number("calib/left_001772846782141.png") == "001772846782141"
    assert file_number("cam2_img_0007.tif") == "0007"
    assert file_number("x7y/left.png") is None  # the folder does not count


def test_pairs_by_number_in_number_order(tmp_path):
    # Natural order would put left10 after left9 anyway; right1 vs left01 tests the integer match.
    left, right = _folders(tmp_path, ["left10.png", "left01.png", "left2.png"],
                           ["right2.png", "right1.png", "right010.png"])
    pairs = pair_files(left, right)
    assert [(p.left_path.name, p.right_path.name) for p in pairs] == [
        ("left01.png", "right1.png"), ("left2.png", "right2.png"), ("left10.png", "right010.png")]
    assert [p.number for p in pairs] == [1, 2, 10]
    assert all(p.layout is PairLayout.FILES for p in pairs)
    assert pairs[0].left_name == str(left / "left01.png") and pairs[0].right_name == str(right / "right1.png")


def test_pairs_webcam_timestamps(tmp_path):
    stamps = ["001772846782141", "001772846853680", "001772859841487"]
    for s in stamps:
        _png(tmp_path / f"left_{s}.png")
        _png(tmp_path / f"right_{s}.png")
    pairs = pair_files(str(tmp_path / "left_*.png"), str(tmp_path / "right_*.png"))
    assert [p.number for p in pairs] == [int(s) for s in stamps]
    assert all(p.left_path.name[5:] == p.right_path.name[6:] for p in pairs)


def test_pairs_by_order_when_names_carry_no_numbers(tmp_path):
    left, right = _folders(tmp_path, ["a.png", "b.png", "c.png"], ["x.png", "y.png", "z.png"])
    pairs = pair_files(left, right)
    assert [(p.left_path.name, p.right_path.name) for p in pairs] == [
        ("a.png", "x.png"), ("b.png", "y.png"), ("c.png", "z.png")]
    assert all(p.number is None for p in pairs)


def test_pairs_by_order_when_numbers_share_nothing(tmp_path):
    # Two free-running cameras stamping their own times: no number in common, same count.
    left, right = _folders(tmp_path, ["l_1000.png", "l_2000.png"], ["r_1003.png", "r_2004.png"])
    pairs = pair_files(left, right)
    assert [(p.left_path.name, p.right_path.name) for p in pairs] == [
        ("l_1000.png", "r_1003.png"), ("l_2000.png", "r_2004.png")]


def test_pairs_by_order_when_numbers_repeat_but_counts_agree(tmp_path):
    # Two sessions numbered from 1 each: the order the arguments give is kept.
    for day in ("d1", "d2"):
        for k in (1, 2):
            _png(tmp_path / day / f"left{k}.png")
            _png(tmp_path / day / f"right{k}.png")
    pairs = pair_files([str(tmp_path / d / "left*.png") for d in ("d1", "d2")],
                       [str(tmp_path / d / "right*.png") for d in ("d1", "d2")])
    assert [(p.left_path.parent.name, p.left_path.name, p.right_path.name) for p in pairs] == [
        ("d1", "left1.png", "right1.png"), ("d1", "left2.png", "right2.png"),
        ("d2", "left1.png", "right1.png"), ("d2", "left2.png", "right2.png")]


def test_unequal_counts_name_the_missing_numbers(tmp_path):
    left, right = _folders(tmp_path, [f"left{k:02d}.png" for k in range(1, 14)],
                           [f"right{k:02d}.png" for k in range(1, 14) if k != 7])
    with pytest.raises(InputError, match="^left has 13 images, right 12: no right image for number 07$"):
        pair_files(left, right)


def test_numbers_on_one_side_only_are_named_both_ways(tmp_path):
    left, right = _folders(tmp_path, ["left1.png", "left2.png", "left3.png"], ["right2.png", "right3.png", "right4.png"])
    with pytest.raises(InputError, match="^left and right image numbers differ: no right image for number 1; "
                                         "no left image for number 4$"):
        pair_files(left, right)


def test_long_lists_of_missing_numbers_are_cut_short(tmp_path):
    left, right = _folders(tmp_path, [f"l{k}.png" for k in range(20)], ["r0.png"])
    with pytest.raises(InputError, match=r"no right image for numbers 1, 2, .*, 10 and 9 more$"):
        pair_files(left, right)


def test_unequal_counts_without_numbers(tmp_path):
    left, right = _folders(tmp_path, ["a.png", "b.png"], ["x.png"])
    with pytest.raises(InputError, match="^left has 2 images, right 1; the file names carry no number to match them "
                                         "by, so the pairs cannot be told apart"):
        pair_files(left, right)
    _png(tmp_path / "R2" / "right1.png")
    with pytest.raises(InputError, match="^left has 2 images, right 1; not every left file name carries a number"):
        pair_files(left, tmp_path / "R2")


def test_unequal_counts_with_repeated_numbers(tmp_path):
    _png(tmp_path / "L" / "a" / "left1.png")
    _png(tmp_path / "L" / "b" / "left1.png")
    _png(tmp_path / "R" / "right1.png")
    with pytest.raises(InputError, match="left has 2 images, right 1, and the file numbers cannot match them: "
                                         "left repeats number 1$"):
        pair_files([tmp_path / "L" / "a", tmp_path / "L" / "b"], tmp_path / "R")


def test_pair_files_refuses_nothing_and_doubles(tmp_path):
    left, right = _folders(tmp_path, ["left1.png"], ["right1.png"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="^left images: none given$"):
        pair_files([], right)
    with pytest.raises(InputError, match="^right images: .*the folder holds no images"):
        pair_files(left, tmp_path / "empty")
    with pytest.raises(InputError, match="^left images: .*the pattern matches no files"):
        pair_files(str(tmp_path / "L" / "*.jpg"), right)
    with pytest.raises(InputError, match="^right images: .*no such file or folder"):
        pair_files(left, tmp_path / "missing")
    with pytest.raises(InputError, match="^left images: .*left1.png is given twice$"):
        pair_files([left, left / "left1.png"], right)
    with pytest.raises(InputError, match="is given as both a left and a right image .*'calib/left\\*.png'"):
        pair_files(tmp_path / "L", tmp_path / "L")


def test_load_a_pair(tmp_path):
    left, right = _folders(tmp_path, ["left1.png"], ["right1.png"])
    (pair,) = pair_files(left, right)
    assert StereoPair(str(left / "left1.png"), str(right / "right1.png"), "files", 1) == pair
    a, b = pair.load()
    assert a.shape == b.shape == (24, 32) and int(a[0, 0]) == 10 and int(b[0, 0]) == 10
    a, b = pair.load(color=True)
    assert a.shape == (24, 32, 3)


def test_load_refuses_unreadable_files_and_views_of_different_sizes(tmp_path):
    left = _png(tmp_path / "left1.png")
    right = _png(tmp_path / "right1.png", shape=(24, 30))
    with pytest.raises(InputError, match=r"^pair left1.png / right1.png: the views differ in size, left 32x24, "
                                         r"right 30x24$"):
        StereoPair(left, right).load()
    (tmp_path / "broken.png").write_bytes(b"not an image")
    with pytest.raises(InputError, match="broken.png: not an image OpenCV can decode"):
        StereoPair(left, tmp_path / "broken.png").load()


# --- side by side -------------------------------------------------------------------------------
def test_split_side_by_side():
    image = np.zeros((4, 6, 3), np.uint8)
    image[:, 3:] = 200
    left, right = split_side_by_side(image)
    assert left.shape == right.shape == (4, 3, 3)
    assert left.max() == 0 and right.min() == 200
    assert left.flags.c_contiguous and right.flags.c_contiguous


@pytest.mark.parametrize(("image", "match"), [
    (np.zeros((4, 7), np.uint8), "^frame: a side-by-side image needs an even width .*got 7 px$"),
    (np.zeros(8, np.uint8), r"^frame: expected an \(H, W\) or \(H, W, C\) image, got shape \(8,\)$"),
    (np.zeros((0, 8), np.uint8), r"got shape \(0, 8\)"),
])
def test_split_side_by_side_errors(image, match):
    with pytest.raises(InputError, match=match):
        split_side_by_side(image, name="frame")


def test_pair_side_by_side_files(tmp_path):
    sbs = np.hstack([np.full((10, 8), 30, np.uint8), np.full((10, 8), 90, np.uint8)])
    cv2.imwrite(str(tmp_path / "pair2.png"), sbs)
    cv2.imwrite(str(tmp_path / "pair1.png"), sbs)
    cv2.imwrite(str(tmp_path / "odd.png"), np.zeros((10, 15), np.uint8))
    pairs = pair_side_by_side(str(tmp_path / "pair*.png"))
    assert [p.left_path.name for p in pairs] == ["pair1.png", "pair2.png"]
    assert pairs[0].layout is PairLayout.SIDE_BY_SIDE and pairs[0].left_path == pairs[0].right_path
    assert pairs[0].left_name.endswith("pair1.png#left") and pairs[0].right_name.endswith("pair1.png#right")
    left, right = pairs[0].load()
    assert left.shape == right.shape == (10, 8) and int(left[0, 0]) == 30 and int(right[0, 0]) == 90
    with pytest.raises(InputError, match="odd.png: a side-by-side image needs an even width .*got 15 px"):
        pair_side_by_side(tmp_path / "odd.png")[0].load()
    with pytest.raises(InputError, match="^side-by-side images: .*no such file"):
        pair_side_by_side(tmp_path / "missing.png")


# --- videos -----------------------------------------------------------------------------------
FPS = 10.0


def _video(path, n_frames: int, size=(64, 48), offset: int = 0):
    """An MJPG video whose frame k is flat grey 10 + 15 k (+ offset), so frames can be told apart."""
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), FPS, size)
    assert writer.isOpened()
    for k in range(n_frames):
        writer.write(np.full((size[1], size[0], 3), 10 + 15 * k + offset, np.uint8))
    writer.release()
    return path


def _level(frame: np.ndarray) -> int:
    """The frame number a grey level encodes (JPEG moves flat levels by a grey level or two)."""
    return round((float(frame.mean()) - 10) / 15)


def test_videos_read_in_step_and_stop_at_the_shorter(tmp_path, caplog):
    left = _video(tmp_path / "left.avi", 12)
    right = _video(tmp_path / "right.avi", 9, offset=3)
    with caplog.at_level(logging.WARNING, logger="epipolar.pairs"):
        pairs = pair_videos(left, right, every_n=2)
        got = list(pairs)
    assert isinstance(pairs, VideoPairs) and pairs.image_size == ImageSize(64, 48)
    assert all(isinstance(p, FramePair) for p in got)
    assert [p.index for p in got] == [0, 2, 4, 6, 8]
    # Each pair holds frame k of both videos.
    assert [_level(p.left) for p in got] == [_level(p.right) for p in got] == [0, 2, 4, 6, 8]
    assert got[0].left.shape == (48, 64)  # grey by default
    # MJPG in AVI keeps frame times at 1/FPS steps; 5 ms allows for the container's rounding.
    assert [p.t_left_s for p in got] == pytest.approx([k / FPS for k in (0, 2, 4, 6, 8)], abs=0.005)
    assert [p.t_right_s for p in got] == pytest.approx([p.t_left_s for p in got], abs=0.005)
    assert pairs.warnings == [("the right video ended after 9 frames while the left one goes on; "
                               "pairs stop at the end of the shorter video")]
    assert pairs.warnings[0] in caplog.text
    # The other way round, the left video is the shorter.
    swapped = pair_videos(right, left)
    assert len(list(swapped)) == 9 and "the left video ended after 9 frames" in swapped.warnings[0]


def test_videos_sampled_by_time_and_capped(tmp_path):
    left = _video(tmp_path / "left.avi", 10)
    right = _video(tmp_path / "right.avi", 10)
    got = list(pair_videos(left, right, every_s=0.3))
    assert [p.index for p in got] == [0, 3, 6, 9]
    assert [_level(p.right) for p in got] == [0, 3, 6, 9]
    capped = pair_videos(left, right, max_pairs=2, color=True)
    got = list(capped)
    assert [p.index for p in got] == [0, 1] and got[0].left.shape == (48, 64, 3)
    assert capped.warnings == []  # stopped by the cap, not by a video's end
    equal = pair_videos(left, right)
    assert len(list(equal)) == 10 and equal.warnings == []
    with pytest.raises(InputError, match="were read already"):
        list(equal)


def test_videos_errors(tmp_path):
    left = _video(tmp_path / "left.avi", 3)
    big = _video(tmp_path / "big.avi", 3, size=(80, 48))
    with pytest.raises(InputError, match=r"^the videos differ in frame size: left '.*left.avi' is 64x48, "
                                         r"right '.*big.avi' is 80x48$"):
        pair_videos(left, big)
    with pytest.raises(InputError, match="^right video '.*missing.avi': no such file$"):
        pair_videos(left, tmp_path / "missing.avi")
    (tmp_path / "junk.avi").write_bytes(b"no video here")
    with pytest.raises(InputError, match="^left video '.*junk.avi': cannot be opened"):
        pair_videos(tmp_path / "junk.avi", left)
    cases = [
        ({"every_n": 0}, "every_n: expected a positive whole number of frames, got 0"),
        ({"every_n": 1.5}, "every_n: expected a positive whole number of frames, got 1.5"),
        ({"every_s": -1.0}, "every_s: expected a positive number of seconds, got -1.0"),
        ({"every_s": 0.5, "every_n": 2}, "give every_n or every_s, not both"),
        ({"max_pairs": 0}, "max_pairs: expected a positive number of pairs, got 0"),
    ]
    for kwargs, match in cases:
        with pytest.raises(InputError, match=match):
            pair_videos(left, left, **kwargs)


def test_extract_pairs_writes_files_that_pair_again(tmp_path):
    left = _video(tmp_path / "left.avi", 6)
    right = _video(tmp_path / "right.avi", 6)
    written = extract_pairs(pair_videos(left, right, every_n=2), tmp_path / "out")
    assert [p.number for p in written] == [0, 2, 4]
    assert [p.left_path.name for p in written] == ["left_000000.png", "left_000002.png", "left_000004.png"]
    again = pair_files(str(tmp_path / "out" / "left_*.png"), str(tmp_path / "out" / "right_*.png"))
    assert [(p.left_path, p.right_path, p.number) for p in again] == [
        (p.left_path, p.right_path, p.number) for p in written]
    a, b = again[2].load()
    assert _level(a) == _level(b) == 4
    jpg = extract_pairs(pair_videos(left, right, max_pairs=1), tmp_path / "jpg", image_format="JPG")
    assert jpg[0].right_path.name == "right_000000.jpg" and jpg[0].right_path.is_file()
    with pytest.raises(InputError, match="image_format: expected 'png' or 'jpg', got 'gif'"):
        extract_pairs([], tmp_path, image_format="gif")
    assert not list((tmp_path / "out").glob(".*.tmp"))


# --- real data ---------------------------------------------------------------------------------
def test_opencv_stereo_sample_pairs_by_number():
    folder = data_dir("opencv_stereo_sample")
    pairs = pair_files(str(folder / "left*.jpg"), str(folder / "right*.jpg"))
    # 13 pairs: OpenCV's sample has no left10/right10.
    assert [p.number for p in pairs] == [1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13, 14]
    assert all(p.left_path.name[4:] == p.right_path.name[5:] for p in pairs)
    left, right = pairs[0].load()
    assert left.shape == right.shape == (480, 640)
    # Without right07 the error names it.
    rights = [p.right_path for p in pairs if p.number != 7]
    with pytest.raises(InputError, match="^left has 13 images, right 12: no right image for number 07$"):
        pair_files([p.left_path for p in pairs], rights)


def test_fisheye_stereo_pairs_by_number():
    folder = data_dir("fisheye_stereo_sourishg")
    pairs = pair_files(str(folder / "left*.jpg"), str(folder / "right*.jpg"))
    assert [p.number for p in pairs] == list(range(1, 30))
    assert pairs[9].left_path.name == "left10.jpg" and pairs[9].right_path.name == "right10.jpg"


def test_webcam_stereo_pairs_by_timestamp():
    folder = data_dir("stereo_webcam_1280x720_bakaaayush")
    pairs = pair_files(str(folder / "left_*.png"), str(folder / "right_*.png"))
    assert len(pairs) == 12
    assert all(p.left_path.name.removeprefix("left_") == p.right_path.name.removeprefix("right_") for p in pairs)
    assert [p.number for p in pairs] == sorted(p.number for p in pairs)
    left, right = pairs[0].load()
    assert left.shape == right.shape == (720, 1280)
