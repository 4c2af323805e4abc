"""ROS bags as recordings (`epipolar.sources.bags`): ROS 1, ROS 2 and MCAP, written here with rosbags'
own writer; two image topics paired by header stamp, the frames without a partner counted and
reported, and `batch` giving the table it gives for the same pairs as image folders."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from epipolar.cli import main
from epipolar.core.camera import ImageSize
from epipolar.core.errors import EpipolarError, FileFormatError, InputError
from epipolar.io.frames_table import read_frames_table, read_manifest
from epipolar.io.rig_file import save_rig
from epipolar.sources.bags import image_from_message, index_bag
from epipolar.sources.recording import open_bag_recording
from epipolar.synth.cameras import demo_rig
from epipolar.synth.drive import render_drive

rosbags = pytest.importorskip("rosbags")
from rosbags.rosbag1 import Writer as Writer1  # noqa: E402
from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

TS = get_typestore(Stores.ROS2_HUMBLE)
Image, CompressedImage = TS.types["sensor_msgs/msg/Image"], TS.types["sensor_msgs/msg/CompressedImage"]
Header, Time = TS.types["std_msgs/msg/Header"], TS.types["builtin_interfaces/msg/Time"]
T0_NS = 1_700_000_000 * 10**9
LEFT, RIGHT = "/stereo/left/image_raw", "/stereo/right/image_raw"


def _header(stamp_ns: int):
    return Header(stamp=Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9), frame_id="camera")


def _image(image: np.ndarray, stamp_ns: int, *, encoding: str = "bgr8"):
    if encoding == "rgb8":
        image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    h, w = image.shape[:2]
    channels = 1 if image.ndim == 2 else image.shape[2]
    return Image(header=_header(stamp_ns), height=h, width=w, encoding=encoding, is_bigendian=0, step=w * channels,
                 data=np.ascontiguousarray(image).reshape(-1))


def _compressed(image: np.ndarray, stamp_ns: int):
    return CompressedImage(header=_header(stamp_ns), format="png", data=cv2.imencode(".png", image)[1].reshape(-1))


def write_bag(path, pairs, *, kind="sqlite3", compressed=False, skip_right=(), step_ns=100_000_000,
              offset_ns=2_000_000, encoding="bgr8"):
    """A bag of two image topics: pair k stamped T0 + k·step (the right ``offset_ns`` later), logged by the
    recorder a few ms after its stamp; the right frames of ``skip_right`` dropped."""
    msgtype = (CompressedImage if compressed else Image).__msgtype__
    make = _compressed if compressed else (lambda im, t: _image(im, t, encoding=encoding))
    if kind == "ros1":
        writer = Writer1(path)
        serialize = TS.serialize_ros1
    else:
        plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
        writer = Writer(path, version=9, storage_plugin=plugin)
        serialize = TS.serialize_cdr
    with writer:
        conns = {t: writer.add_connection(t, msgtype, typestore=TS) for t in (LEFT, RIGHT)}
        for k, (left, right) in enumerate(pairs):
            stamp = T0_NS + k * step_ns
            writer.write(conns[LEFT], stamp + 3_000_000, serialize(make(left, stamp), msgtype))
            if k not in skip_right:
                writer.write(conns[RIGHT], stamp + 4_000_000 + offset_ns, serialize(make(right, stamp + offset_ns),
                                                                                    msgtype))
    return path


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    root = tmp_path_factory.mktemp("bags")
    rig = demo_rig(image_size=ImageSize(160, 120))
    save_rig(root / "rig.json", rig)
    d = render_drive(rig, root / "drive", n_frames=10, knock_frame=None)
    frames = [(cv2.imread(str(p)), cv2.imread(str(q))) for p, q in
              zip(sorted(d.left_dir.iterdir()), sorted(d.right_dir.iterdir()), strict=True)]
    return root, frames


def _rows(folder) -> list[dict]:
    return list(read_frames_table(folder / "frames.csv"))


def test_a_ros2_bag_of_100_pairs_with_a_dropped_right_frame(drive, tmp_path, capsys):
    """The issue's target: 100 pairs, the right frame of pair 37 dropped: 99 pairs processed, one left
    frame reported unpaired, times from the header stamps, and the table the same pairs give as folders."""
    root, frames = drive
    pairs = [frames[k % len(frames)] for k in range(100)]
    bag = write_bag(tmp_path / "drive_bag", pairs, skip_right={37})
    args = ["batch", "depth", "--rig", str(root / "rig.json"), "--save", "none", "--workers", "2", "--json"]
    assert main([*args, "--bag", str(bag), "-o", str(tmp_path / "from_bag")]) == 0
    summary = json.loads(capsys.readouterr().out)["recordings"][0]
    assert summary["rows"] == 99 and summary["failed"] == 0
    assert summary["time_from"] == f"header stamps of {LEFT}"
    assert summary["unpaired"] == "1 left frame without a right one within 10 ms (at 3.700 s)"
    manifest = read_manifest(tmp_path / "from_bag" / "batch.json")
    assert manifest["bag"]["pairs"] == 99 and manifest["bag"]["unpaired_left"] == 1
    assert manifest["bag"]["unpaired_right"] == 0 and manifest["time_origin_unix_s"] == 1_700_000_000
    bag_rows = _rows(tmp_path / "from_bag")
    kept = [k for k in range(100) if k != 37]
    assert [r["time_s"] for r in bag_rows] == pytest.approx([0.1 * k for k in kept], abs=1e-9)

    for side in ("left", "right"):  # the same 99 pairs as image folders
        (tmp_path / side).mkdir()
        for n, k in enumerate(kept):
            cv2.imwrite(str(tmp_path / side / f"{n:03d}.png"), pairs[k][side == "right"])
    assert main([*args, "--left", str(tmp_path / "left"), "--right", str(tmp_path / "right"), "-o",
                 str(tmp_path / "from_folders")]) == 0
    capsys.readouterr()
    folder_rows = _rows(tmp_path / "from_folders")
    assert len(folder_rows) == 99
    same = [c for c in bag_rows[0] if c not in ("time_s", "left", "right", "key", "compute_s")]
    assert "nearest_m" in same and "vertical_px" in same
    for a, b in zip(bag_rows, folder_rows, strict=True):
        assert {c: a[c] for c in same} == pytest.approx({c: b[c] for c in same}, nan_ok=True)
    assert all(r["status"] == "ok" for r in bag_rows)
    assert bag_rows[5]["left"] == f"{tmp_path / 'drive_bag'}:{LEFT}@1700000000.500000"


@pytest.mark.parametrize(("kind", "compressed", "encoding"), [
    ("ros1", False, "rgb8"), ("ros1", True, "bgr8"), ("mcap", False, "bgr8"), ("mcap", True, "bgr8"),
    ("sqlite3", True, "bgr8"),
])
def test_every_bag_kind_reads_back_the_images(drive, tmp_path, kind, compressed, encoding):
    _, frames = drive
    path = tmp_path / ("drive.bag" if kind == "ros1" else "drive")
    write_bag(path, frames[:4], kind=kind, compressed=compressed, encoding=encoding, skip_right={2})
    target = path if kind != "mcap" else next(path.glob("*.mcap"))  # an MCAP file given alone
    rec = open_bag_recording(target)
    assert rec.n_pairs == 3 and rec.bag is not None and rec.bag.unpaired_left_ns.size == 1
    assert rec.times.times_s.tolist() == pytest.approx([0.0, 0.1, 0.3])
    got = list(rec.chunk(range(3)).read(color=True))
    for (ref, pair), k in zip(got, (0, 1, 3), strict=True):
        assert not isinstance(pair, EpipolarError)
        assert np.array_equal(pair.left, frames[k][0]) and np.array_equal(pair.right, frames[k][1])
        assert pair.recording_s == pytest.approx(ref.time_s)
    grey = rec.ref(1).read(color=False)
    assert grey.left.ndim == 2


def test_stamps_are_paired_as_each_others_nearest(drive, tmp_path):
    _, frames = drive
    write_bag(tmp_path / "b", frames[:3] * 2, skip_right={1, 4}, offset_ns=6_000_000)
    index = index_bag(tmp_path / "b", tolerance_s=0.010)
    assert len(index) == 4 and index.unpaired_left_ns.size == 2
    assert index.unpaired_summary() == "2 left frames without a right one within 10 ms (at 0.100 s, 0.400 s)"
    assert np.all(np.abs(index.right_stamp_ns - index.left_stamp_ns) == 6_000_000)
    with pytest.raises(InputError, match="no stereo pair: 6 frames on .* none within 5 ms"):  # 6 ms apart
        index_bag(tmp_path / "b", tolerance_s=0.005)


def test_topics_are_chosen_or_named(drive, tmp_path):
    _, frames = drive
    write_bag(tmp_path / "b", frames[:2])
    assert index_bag(tmp_path / "b", left_topic=LEFT, right_topic=RIGHT).left_topic == LEFT
    swapped = index_bag(tmp_path / "b", left_topic=RIGHT, right_topic=LEFT)
    assert swapped.left_topic == RIGHT and len(swapped) == 2
    with pytest.raises(InputError, match=r"no image topic '/cam' .*its image topics: /stereo/left/image_raw, "
                                         r"/stereo/right/image_raw"):
        index_bag(tmp_path / "b", left_topic="/cam")
    with pytest.raises(InputError, match="both '/stereo/left/image_raw'"):
        index_bag(tmp_path / "b", left_topic=LEFT, right_topic=LEFT)


def test_a_damaged_or_missing_bag_is_one_line(drive, tmp_path, capsys):
    root, frames = drive
    write_bag(tmp_path / "d.bag", frames[:3], kind="ros1")
    data = (tmp_path / "d.bag").read_bytes()
    (tmp_path / "cut.bag").write_bytes(data[: len(data) // 2])
    with pytest.raises(FileFormatError, match=r"ROS bag .*cut.bag': cannot be read"):
        index_bag(tmp_path / "cut.bag")
    (tmp_path / "noise.mcap").write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 4)
    with pytest.raises(FileFormatError, match="cannot be read"):
        index_bag(tmp_path / "noise.mcap")
    with pytest.raises(InputError, match="no such file"):
        index_bag(tmp_path / "none.bag")
    base = ["batch", "check", "--rig", str(root / "rig.json"), "-o", str(tmp_path / "out")]
    assert main([*base, "--bag", str(tmp_path / "cut.bag")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ROS bag") and len(err.splitlines()) == 1
    assert main([*base, "--bag", str(tmp_path / "d.bag"), "--left", "x"]) == 2
    assert main([*base, "--left", "a", "--right", "b", "--left-topic", LEFT]) == 2
    assert "--left-topic and --right-topic go with --bag" in capsys.readouterr().err


def test_without_rosbags_the_message_says_what_to_install(tmp_path, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "rosbags.highlevel", None)
    (tmp_path / "x.bag").write_bytes(b"#ROSBAG V2.0\n")
    with pytest.raises(InputError, match=r"pip install 'epipolar\[ros\]'"):
        index_bag(tmp_path / "x.bag")


def _msg(**fields):
    base = {"header": _header(T0_NS), "height": 2, "width": 3, "encoding": "mono8", "is_bigendian": 0, "step": 3,
            "data": np.arange(6, dtype=np.uint8)}
    base.update(fields)
    return Image(**base)


def test_image_encodings():
    t = "sensor_msgs/msg/Image"
    assert image_from_message(_msg(), t, color=False).tolist() == [[0, 1, 2], [3, 4, 5]]
    assert image_from_message(_msg(), t).shape == (2, 3, 3)
    rgb = image_from_message(_msg(encoding="rgb8", step=9, data=np.tile([10, 20, 30], 6).astype(np.uint8)), t)
    assert rgb[0, 0].tolist() == [30, 20, 10]  # BGR
    bgra = image_from_message(_msg(encoding="bgra8", step=12, data=np.tile([1, 2, 3, 255], 6).astype(np.uint8)), t)
    assert bgra.shape == (2, 3, 3) and bgra[1, 2].tolist() == [1, 2, 3]
    big = np.array([0, 0, 1, 0, 2, 0, 3, 0, 4, 0, 255, 0], dtype=np.uint8)  # big-endian 16-bit: 0, 256, ..., 65280
    mono16 = image_from_message(_msg(encoding="mono16", step=6, is_bigendian=1, data=big), t, color=False)
    assert mono16[1, 2] == 255 and mono16[0, 0] == 0
    padded = image_from_message(_msg(step=4, data=np.arange(8, dtype=np.uint8)), t, color=False)  # rows padded
    assert padded.tolist() == [[0, 1, 2], [4, 5, 6]]
    bayer = image_from_message(_msg(encoding="bayer_rggb8", height=4, width=4, step=4,
                                    data=np.full(16, 100, np.uint8)), t)
    assert bayer.shape == (4, 4, 3)
    yuv = image_from_message(_msg(encoding="yuv422", height=2, width=2, step=4, data=np.full(8, 128, np.uint8)), t)
    assert yuv.shape == (2, 2, 3)


@pytest.mark.parametrize(("fields", "needle"), [
    ({"encoding": "32FC1"}, "encoding '32FC1' is not one epipolar reads"),
    ({"height": 0}, "3x0 px is not an image size"),
    ({"width": 40000, "step": 40000}, "40000x2 px is not an image size"),
    ({"step": 2}, "needs 4 bytes"),
    ({"data": np.arange(5, dtype=np.uint8)}, "the message holds 5"),
    ({"height": 30000, "width": 30000, "step": 30000}, "the message holds 6"),
])
def test_image_messages_that_cannot_be_images(fields, needle):
    with pytest.raises(FileFormatError, match=needle):
        image_from_message(_msg(**fields), "sensor_msgs/msg/Image", what="frame")


def test_compressed_messages_that_do_not_decode():
    t = "sensor_msgs/msg/CompressedImage"
    bad = CompressedImage(header=_header(T0_NS), format="jpeg", data=np.frombuffer(b"\xff\xd8garbage", np.uint8))
    with pytest.raises(FileFormatError, match="does not decode"):
        image_from_message(bad, t)
    depth = CompressedImage(header=_header(T0_NS), format="16UC1; compressedDepth", data=np.zeros(4, np.uint8))
    with pytest.raises(FileFormatError, match="compressed depth image"):
        image_from_message(depth, t)
