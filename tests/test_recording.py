"""Whole recordings as workers read them: "pair k" as a small value, video chunks read by seeking once."""

from __future__ import annotations

import os
import pickle

import cv2
import numpy as np
import pytest

from epipolar.core.errors import InputError
from epipolar.sources.pairs import PairLayout
from epipolar.sources.recording import (
    PairChunk,
    PairRef,
    RecordingKind,
    open_recording,
    read_recording_list,
)

N = 40  # frames: more than a chunk's grab-on distance, so a later chunk must seek


def _frames(n: int, rng) -> list[np.ndarray]:
    base = rng.integers(0, 255, size=(48, 64, 3), dtype=np.uint8)
    out = []
    for i in range(n):
        f = np.roll(base, 2 * i, axis=1).copy()
        cv2.putText(f, str(i), (4, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (255, 255, 255), 2)
        out.append(f)
    return out


def _video(path, frames, fourcc, fps=25) -> str:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, (frames[0].shape[1], frames[0].shape[0]))
    assert writer.isOpened()
    for f in frames:
        writer.write(f)
    writer.release()
    return str(path)


def _sequential(path: str) -> list[np.ndarray]:
    cap = cv2.VideoCapture(path)
    out = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        out.append(f)
    cap.release()
    return out


@pytest.fixture(scope="module")
def videos(tmp_path_factory):
    rng = np.random.default_rng(7)
    root = tmp_path_factory.mktemp("videos")
    left, right = _frames(N, rng), _frames(N, rng)
    made = {}
    for fourcc, suffix in (("MJPG", "avi"), ("mp4v", "mp4")):  # every frame a key frame; key frames 12 apart
        made[fourcc] = (_video(root / f"left.{suffix}", left, fourcc), _video(root / f"right.{suffix}", right, fourcc))
    made["sbs"] = _video(root / "sbs.avi", [np.hstack([a, b]) for a, b in zip(left, right, strict=True)], "MJPG")
    return root, made


@pytest.mark.parametrize("fourcc", ["MJPG", "mp4v"])
def test_video_chunks_read_the_frames_sequential_reading_gives(videos, fourcc):
    _root, made = videos
    left_path, right_path = made[fourcc]
    rec = open_recording(left_path, right_path)
    assert rec.kind is RecordingKind.VIDEOS and rec.n_pairs == N and rec.fps == pytest.approx(25.0)
    seq_l, seq_r = _sequential(left_path), _sequential(right_path)
    # A late chunk (a seek), a jump within a chunk past the grab-on distance (another seek), a short gap (decoded on).
    for indices in ([30, 31, 32], [0, 1, 35, 38], [5, 9]):
        got = list(rec.chunk(indices).read(color=True))
        assert [ref.index for ref, _ in got] == indices
        for ref, pair in got:
            assert np.array_equal(pair.left, seq_l[ref.index]) and np.array_equal(pair.right, seq_r[ref.index])
            assert pair.left_frame.timestamp_s == pytest.approx(ref.index / 25.0, abs=1e-3)
    grey = rec.ref(3).read(color=False)
    assert grey.left.ndim == 2 and np.array_equal(grey.left, cv2.cvtColor(seq_l[3], cv2.COLOR_BGR2GRAY))


def test_a_side_by_side_video_and_names(videos):
    _root, made = videos
    rec = open_recording(sbs=made["sbs"])
    assert rec.kind is RecordingKind.SIDE_BY_SIDE_VIDEO and rec.n_pairs == N
    ref = rec.ref(4)
    pair = ref.read()
    assert pair.left.shape == pair.right.shape == (48, 64, 3)
    assert ref.names == (f"{made['sbs']}#4:left", f"{made['sbs']}#4:right")
    a, b = open_recording(*made["MJPG"]).ref(4).names
    assert a.endswith("left.avi#4") and b.endswith("right.avi#4")


def test_a_pair_description_is_small_and_picklable(videos, tmp_path):
    _root, made = videos
    rec = open_recording(*made["MJPG"])
    chunk = rec.chunk(range(16))
    assert len(pickle.dumps(chunk)) < 4000  # paths and numbers, never images
    assert pickle.loads(pickle.dumps(chunk)) == chunk and len(chunk) == 16 and chunk.indices == list(range(16))


def test_image_files_are_paired_as_every_command_pairs_them(tmp_path, rng):
    for side in ("left", "right"):
        (tmp_path / side).mkdir()
        for i in (1, 2, 10):
            cv2.imwrite(str(tmp_path / side / f"{side}{i}.png"), rng.integers(0, 255, (20, 30), dtype=np.uint8))
    rec = open_recording(tmp_path / "left", tmp_path / "right")
    assert rec.kind is RecordingKind.FILES and rec.n_pairs == 3 and rec.fps is None
    assert [os.path.basename(rec.ref(k).left) for k in range(3)] == ["left1.png", "left2.png", "left10.png"]
    assert sorted(p.name for p in rec.inputs) == ["left", "right"]  # the folders, for the output checks
    pair = rec.ref(2).read()
    assert pair.left.shape == (20, 30, 3) and pair.index == 2  # colour, as 'epipolar depth' reads
    stamp = rec.stamp(1)
    cv2.imwrite(str(tmp_path / "right" / "right2.png"), np.zeros((20, 30), np.uint8))
    os.utime(tmp_path / "right" / "right2.png", ns=(1, 1))
    assert rec.stamp(1) != stamp  # a replaced file is another pair
    sbs_dir = tmp_path / "sbs"
    sbs_dir.mkdir()
    cv2.imwrite(str(sbs_dir / "a.png"), np.zeros((10, 21), np.uint8))
    sbs = open_recording(sbs=sbs_dir)
    assert sbs.ref(0).layout is PairLayout.SIDE_BY_SIDE
    ref, result = next(sbs.chunk([0]).read())
    assert isinstance(result, InputError) and "even width" in str(result)  # an outcome, the chunk goes on


def test_a_pair_that_cannot_be_read_is_an_outcome_not_the_end(tmp_path, videos):
    _root, made = videos
    missing = PairRef(0, RecordingKind.FILES, str(tmp_path / "a.png"), str(tmp_path / "b.png"))
    ok_l, ok_r = tmp_path / "l.png", tmp_path / "r.png"
    cv2.imwrite(str(ok_l), np.zeros((8, 8), np.uint8))
    cv2.imwrite(str(ok_r), np.zeros((8, 8), np.uint8))
    out = list(PairChunk((missing, PairRef(1, RecordingKind.FILES, str(ok_l), str(ok_r)))).read())
    assert isinstance(out[0][1], InputError) and "a.png" in str(out[0][1]) and out[1][1].left.shape == (8, 8, 3)
    with pytest.raises(InputError, match="a.png"):
        missing.read()
    past = PairRef(N + 5, RecordingKind.VIDEOS, *made["MJPG"])
    with pytest.raises(InputError, match=rf"left video .*: it ends after {N} frames, before frame {N + 5}"):
        past.read()
    with pytest.raises(InputError, match="at least one pair"):
        PairChunk(())
    with pytest.raises(InputError, match="one recording only"):
        PairChunk((PairRef(0, RecordingKind.VIDEOS, "a.mp4", "b.mp4"), PairRef(1, RecordingKind.VIDEOS, "c.mp4", "d.mp4")))


def test_open_recording_refuses_what_is_not_a_recording(tmp_path, videos):
    _root, made = videos
    short = _video(tmp_path / "short.avi", _frames(N - 2, np.random.default_rng(1)), "MJPG")
    (tmp_path / "junk.mp4").write_bytes(b"\x00" * 64)
    (tmp_path / "empty").mkdir()
    cases = [
        ({"left": made["MJPG"][0], "right": short}, rf"has {N} frames and the right .* {N - 2}"),
        ({"left": tmp_path / "junk.mp4", "right": made["MJPG"][1]}, r"left video .*junk\.mp4': cannot be opened"),
        ({"left": made["MJPG"][0], "right": tmp_path / "empty"}, r"is a video but .* is not"),
        ({"left": "0", "right": "1"}, r"names a camera device, not a recording"),
        ({"left": tmp_path / "empty", "right": tmp_path / "empty"}, r"holds no images"),
        ({"left": made["MJPG"][0]}, r"give both a left and a right source"),
        ({"left": "a", "right": "b", "sbs": "c"}, r"not both"),
    ]
    for kwargs, match in cases:
        with pytest.raises(InputError, match=match):
            open_recording(**kwargs)
    big = _video(tmp_path / "big.avi", [np.zeros((50, 64, 3), np.uint8)] * N, "MJPG")
    with pytest.raises(InputError, match=r"differ in frame size: left .* is 64x48, right .* is 64x50"):
        open_recording(made["MJPG"][0], big)
    fast = _video(tmp_path / "fast.avi", [np.zeros((48, 64, 3), np.uint8)] * N, "MJPG", fps=50)
    with pytest.raises(InputError, match=r"different frame rates: left 25 fps, right 50 fps"):
        open_recording(made["MJPG"][0], fast)
    rec = open_recording(*made["MJPG"])
    with pytest.raises(InputError, match=r"index: .* a pair of the 40"):
        rec.ref(N)


def test_a_recording_list(tmp_path):
    listing = tmp_path / "drives.txt"
    listing.write_text("# drives\n\nday1/left day1/right  # first\n'my drive/sbs.mp4'\n/abs/l /abs/r\n")
    specs = read_recording_list(listing)
    assert [(s.left, s.right, s.sbs, s.line) for s in specs] == [
        (str(tmp_path / "day1/left"), str(tmp_path / "day1/right"), None, 3),
        (None, None, str(tmp_path / "my drive/sbs.mp4"), 4),
        ("/abs/l", "/abs/r", None, 5)]
    with pytest.raises(InputError, match="no such file or folder"):
        specs[0].open()
    for text, match in (("", "lists no recording"), ("# only\n", "lists no recording"),
                        ("a b c\n", "line 1: expected LEFT RIGHT or one side-by-side source, got 3 paths"),
                        ("a 'b\n", "line 1: cannot be split into paths")):
        listing.write_text(text)
        with pytest.raises(InputError, match=match):
            read_recording_list(listing)
    with pytest.raises(InputError, match="no such file"):
        read_recording_list(tmp_path / "none.txt")
