"""ROS bags as recordings: ROS 1 ``.bag`` files, ROS 2 bags (a folder with ``metadata.yaml``, or
its ``.db3``) and MCAP files, read directly with `rosbags <https://pypi.org/project/rosbags/>`_
(pure Python, no ROS install; ``pip install 'epipolar[ros]'``).

A robot records its two cameras as two image topics (``sensor_msgs/Image`` or
``sensor_msgs/CompressedImage``) whose messages arrive one by one, not in pairs.
:func:`index_bag` reads the bag once, keeping of each message only its topic, the time the
recorder logged it and its header stamp (the camera's time), and pairs the two topics by
header stamp: a left and a right frame are a pair when each is the other's nearest within
``tolerance_s``. Frames without a partner (a dropped frame on one side) are counted and
reported, never paired with a neighbour's.

A pair is then a small picklable value (its two log times and stamps), so a worker of a
batch reads only its own messages (:meth:`BagIndex.read`), from a reader it opens once and
keeps; memory stays bounded by one chunk of pairs whatever the size of the bag.

Images are converted as OpenCV reads files: 8-bit grey or BGR (``mono8``, ``bgr8``,
``rgb8``, ``bgra8``, ``rgba8``, Bayer ``bayer_*8`` demosaiced, ``yuv422``), 16-bit grey
(``mono16``) scaled to 8 bits by its largest value as for 16-bit image files; compressed
images are decoded (JPEG, PNG, ...).
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from epipolar.core.errors import EpipolarError, FileFormatError, InputError

__all__ = [
    "BagIndex", "DEFAULT_STAMP_TOLERANCE_S", "IMAGE_TYPES", "image_from_message", "index_bag", "is_bag",
    "read_bag_pairs",
]

#: Left and right frames whose header stamps differ by more than this are not a pair (seconds).
DEFAULT_STAMP_TOLERANCE_S = 0.010

#: The message types read as images.
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")

_MAX_SIDE_PX = 32767  # OpenCV's maps cannot address more (as for image files)
_MAX_MESSAGES = 50_000_000  # per topic: a bag of years at 30 Hz; an index of more is refused
_SHOWN = 5  # unpaired frames named in messages
_MISSING = "reading ROS bags needs the rosbags package: pip install 'epipolar[ros]'"

_BAYER = {"bayer_rggb8": cv2.COLOR_BayerRG2BGR, "bayer_bggr8": cv2.COLOR_BayerBG2BGR,
          "bayer_gbrg8": cv2.COLOR_BayerGB2BGR, "bayer_grbg8": cv2.COLOR_BayerGR2BGR}
_ENCODINGS = ("mono8", "8uc1", "mono16", "16uc1", "bgr8", "8uc3", "rgb8", "bgra8", "8uc4", "rgba8", "yuv422",
              "uyvy", "yuv422_yuy2", "yuyv", *_BAYER)


def is_bag(spec: str | os.PathLike) -> bool:
    """Whether a path names a ROS bag: a ``.bag``, ``.mcap`` or ``.db3`` file, or a folder with ``metadata.yaml``."""
    p = Path(spec)
    if p.is_dir():
        return (p / "metadata.yaml").is_file()
    return p.is_file() and p.suffix.lower() in (".bag", ".mcap", ".db3")


def _rosbags():
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise InputError(_MISSING) from None
    return AnyReader, get_typestore(Stores.LATEST)


def _damaged(path: str, exc: BaseException) -> FileFormatError:
    text = " ".join(str(exc).split())[:160] or type(exc).__name__
    return FileFormatError(f"ROS bag {path!r}: cannot be read ({text})")


def _open(path: str):
    """An open AnyReader of a bag; errors as one line."""
    AnyReader, typestore = _rosbags()
    if not Path(path).exists():
        raise InputError(f"ROS bag {path!r}: no such file or folder")
    try:
        reader = AnyReader([Path(path)], default_typestore=typestore)
        reader.open()
    except EpipolarError:
        raise
    except Exception as exc:  # rosbags raises its own errors, and struct/KeyError/... on damaged files
        raise _damaged(path, exc) from None
    return reader


def _image_topics(reader) -> dict[str, str]:
    return {name: info.msgtype for name, info in sorted(reader.topics.items()) if info.msgtype in IMAGE_TYPES}


def _pick_topics(path: str, topics: dict[str, str], left: str | None, right: str | None) -> tuple[str, str]:
    listed = ", ".join(topics) or "none"
    for given in (left, right):
        if given is not None and given not in topics:
            raise InputError(f"ROS bag {path!r}: no image topic {given!r} (sensor_msgs Image or CompressedImage); "
                             f"its image topics: {listed}")
    if left is not None and right is not None:
        if left == right:
            raise InputError(f"--left-topic and --right-topic are both {left!r}: give the two cameras' topics")
        return left, right
    guess = {side: [t for t in topics if side in t.lower()] for side in ("left", "right")}
    chosen = {"left": left, "right": right}
    for side in ("left", "right"):
        if chosen[side] is None:
            if len(guess[side]) != 1:
                raise InputError(f"ROS bag {path!r}: give --left-topic and --right-topic (the bag's image topics: "
                                 f"{listed})")
            chosen[side] = guess[side][0]
    assert chosen["left"] is not None and chosen["right"] is not None
    return chosen["left"], chosen["right"]


def _stamp_ns(message) -> int:
    stamp = message.header.stamp
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _pair_stamps(left_ns: np.ndarray, right_ns: np.ndarray, tolerance_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(i, j)`` of the mutual nearest left and right stamps within the tolerance (both sorted)."""
    if left_ns.size == 0 or right_ns.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)

    def nearest(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        k = np.clip(np.searchsorted(b, a), 1, len(b) - 1) if len(b) > 1 else np.zeros(len(a), np.int64)
        if len(b) == 1:
            return k
        before, after = b[k - 1], b[k]
        return np.where(np.abs(a - before) <= np.abs(after - a), k - 1, k)

    to_right, to_left = nearest(left_ns, right_ns), nearest(right_ns, left_ns)
    i = np.arange(left_ns.size)
    keep = (to_left[to_right] == i) & (np.abs(right_ns[to_right] - left_ns) <= tolerance_ns)
    return i[keep], to_right[keep]


@dataclass(frozen=True, eq=False)
class BagIndex:
    """The stereo pairs of a bag: per pair the two messages' log times and header stamps (ns).

    Attributes
    ----------
    path : str
    left_topic, right_topic : str
    tolerance_s : float
    left_log_ns, right_log_ns, left_stamp_ns, right_stamp_ns : (N,) int64 ndarray
        One entry per pair, in stamp order.
    unpaired_left_ns, unpaired_right_ns : (M,) int64 ndarray
        The header stamps of the frames left without a partner.
    """

    path: str
    left_topic: str
    right_topic: str
    tolerance_s: float
    left_log_ns: np.ndarray = field(repr=False)
    right_log_ns: np.ndarray = field(repr=False)
    left_stamp_ns: np.ndarray = field(repr=False)
    right_stamp_ns: np.ndarray = field(repr=False)
    unpaired_left_ns: np.ndarray = field(repr=False)
    unpaired_right_ns: np.ndarray = field(repr=False)

    def __len__(self) -> int:
        return len(self.left_stamp_ns)

    @property
    def origin_ns(self) -> int:
        """The first pair's left stamp (or the first frame's, without pairs)."""
        firsts = [a[0] for a in (self.left_stamp_ns, self.unpaired_left_ns, self.unpaired_right_ns) if a.size]
        return int(self.left_stamp_ns[0]) if self.left_stamp_ns.size else int(min(firsts, default=0))

    def times_s(self) -> np.ndarray:
        """Each pair's left header stamp, seconds from the first pair's."""
        return (self.left_stamp_ns - self.origin_ns) / 1e9

    def unpaired_summary(self) -> str:
        """The frames without a partner, in words ('' when every frame is paired)."""
        parts = []
        for side, other, stamps in (("left", "right", self.unpaired_left_ns), ("right", "left", self.unpaired_right_ns)):
            if stamps.size:
                at = ", ".join(f"{(t - self.origin_ns) / 1e9:.3f} s" for t in stamps[:_SHOWN])
                more = f", and {stamps.size - _SHOWN} more" if stamps.size > _SHOWN else ""
                parts.append(f"{stamps.size} {side} frame{'s' if stamps.size != 1 else ''} without a {other} one "
                             f"within {1e3 * self.tolerance_s:g} ms (at {at}{more})")
        return "; ".join(parts)

    def refs(self, index: int) -> tuple[int, int, int, int]:
        """Pair ``index`` as ``(left_log_ns, left_stamp_ns, right_log_ns, right_stamp_ns)``."""
        return (int(self.left_log_ns[index]), int(self.left_stamp_ns[index]), int(self.right_log_ns[index]),
                int(self.right_stamp_ns[index]))


def index_bag(path: str | os.PathLike, *, left_topic: str | None = None, right_topic: str | None = None,
              tolerance_s: float = DEFAULT_STAMP_TOLERANCE_S) -> BagIndex:
    """Read a bag's two image topics once and pair their frames by header stamp (see the module).

    Parameters
    ----------
    path : path
        A ROS 1 ``.bag``, a ROS 2 bag folder (or its ``.db3``), or an ``.mcap`` file.
    left_topic, right_topic : str, optional
        The two cameras' image topics; default the one image topic whose name holds
        ``left`` and the one that holds ``right``.
    tolerance_s : float
        The largest difference of header stamps in a pair, seconds.

    Returns
    -------
    BagIndex

    Raises
    ------
    InputError
        The rosbags package is missing; no such bag; a topic that is not an image topic of
        the bag (the message lists those that are); no pair at all.
    FileFormatError
        A bag that cannot be read (damaged, cut short) or a message without a header.
    """
    if not (isinstance(tolerance_s, (int, float)) and 0 <= tolerance_s <= 10.0):
        raise InputError(f"stamp tolerance: expected 0 to 10 s, got {tolerance_s!r}")
    where = str(path)
    reader = _open(where)
    try:
        topics = _image_topics(reader)
        left, right = _pick_topics(where, topics, left_topic, right_topic)
        stamps: dict[str, list[tuple[int, int]]] = {left: [], right: []}
        connections = [c for c in reader.connections if c.topic in (left, right)]
        try:
            for connection, log_ns, raw in reader.messages(connections=connections):
                entries = stamps[connection.topic]
                if len(entries) >= _MAX_MESSAGES:
                    raise InputError(f"ROS bag {where!r}: more than {_MAX_MESSAGES} messages on {connection.topic}")
                entries.append((_stamp_ns(reader.deserialize(raw, connection.msgtype)), int(log_ns)))
        except EpipolarError:
            raise
        except Exception as exc:  # a damaged chunk, a message that does not deserialize
            raise _damaged(where, exc) from None
    finally:
        reader.close()
    arrays = {}
    for topic in (left, right):
        a = np.asarray(sorted(stamps[topic]), dtype=np.int64).reshape(-1, 2)
        arrays[topic] = a
    lt, rt = arrays[left], arrays[right]
    i, j = _pair_stamps(lt[:, 0], rt[:, 0], round(tolerance_s * 1e9))
    if i.size == 0:
        raise InputError(f"ROS bag {where!r}: no stereo pair: {len(lt)} frames on {left} and {len(rt)} on {right}, "
                         f"none within {1e3 * tolerance_s:g} ms of the other side's (--stamp-tolerance)")
    unpaired_l = np.setdiff1d(np.arange(len(lt)), i)
    unpaired_r = np.setdiff1d(np.arange(len(rt)), j)
    return BagIndex(where, left, right, float(tolerance_s), lt[i, 1], rt[j, 1], lt[i, 0], rt[j, 0],
                    lt[unpaired_l, 0], rt[unpaired_r, 0])


def _channels_of(image: np.ndarray, color: bool) -> np.ndarray:
    if image.ndim == 2:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if color else image
    if image.shape[2] == 4:
        image = cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    return image if color else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


def _to_8bit(image: np.ndarray) -> np.ndarray:
    if image.dtype == np.uint8:
        return image
    return cv2.convertScaleAbs(image, alpha=255.0 / max(float(image.max()), 1.0))


def image_from_message(message: Any, msgtype: str, *, color: bool = True, what: str = "image") -> np.ndarray:
    """A ``sensor_msgs/Image`` or ``CompressedImage`` as an 8-bit BGR (``color``) or grey image.

    Raises
    ------
    FileFormatError
        An encoding epipolar does not read (depth, float), sizes that disagree with the
        data, or compressed data that does not decode; the message names ``what``.
    """
    if msgtype.endswith("CompressedImage"):
        data = np.asarray(message.data, dtype=np.uint8).reshape(-1)
        if "compresseddepth" in str(message.format).lower():
            raise FileFormatError(f"{what}: a compressed depth image, not a camera image")
        image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
        if image is None or image.size == 0:
            raise FileFormatError(f"{what}: the compressed image ({str(message.format)[:30]!r}) does not decode")
        return _channels_of(_to_8bit(image), color)
    encoding = str(message.encoding).strip().lower()
    height, width, step = int(message.height), int(message.width), int(message.step)
    if encoding not in _ENCODINGS:
        raise FileFormatError(f"{what}: encoding {str(message.encoding)[:30]!r} is not one epipolar reads (mono8, "
                              "mono16, bgr8, rgb8, bgra8, rgba8, bayer_rggb8 and the other Bayer orders, yuv422)")
    if not (0 < height <= _MAX_SIDE_PX and 0 < width <= _MAX_SIDE_PX):
        raise FileFormatError(f"{what}: {width}x{height} px is not an image size (1 to {_MAX_SIDE_PX} px a side)")
    depth = 2 if encoding in ("mono16", "16uc1") else 1
    channels = {"bgr8": 3, "8uc3": 3, "rgb8": 3, "bgra8": 4, "8uc4": 4, "rgba8": 4, "yuv422": 2, "uyvy": 2,
                "yuv422_yuy2": 2, "yuyv": 2}.get(encoding, 1)
    row = width * channels * depth
    data = np.asarray(message.data, dtype=np.uint8).reshape(-1)
    if step < row or data.size < step * (height - 1) + row:
        raise FileFormatError(f"{what}: {width}x{height} {encoding} needs {step * height} bytes (step {step}), the "
                              f"message holds {data.size}")
    rows = np.lib.stride_tricks.as_strided(data, (height, row), (step, 1))
    if depth == 2:
        pixels = np.ascontiguousarray(rows).view(">u2" if int(message.is_bigendian) else "<u2")
        return _channels_of(_to_8bit(pixels.astype(np.uint16)), color)
    image = np.ascontiguousarray(rows).reshape(height, width, channels)
    if encoding in _BAYER:
        return _channels_of(cv2.cvtColor(image[:, :, 0], _BAYER[encoding]), color)
    if channels == 2:
        code = cv2.COLOR_YUV2BGR_UYVY if encoding in ("yuv422", "uyvy") else cv2.COLOR_YUV2BGR_YUY2
        return _channels_of(cv2.cvtColor(image, code), color)
    if encoding in ("rgb8", "rgba8"):
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR if channels == 3 else cv2.COLOR_RGBA2BGR)
    return _channels_of(image[:, :, 0] if channels == 1 else image, color)


# --- reading pairs back, in a worker --------------------------------------------------------------
_LOCAL = threading.local()


def _cached_reader(path: str):
    """One open reader per thread and bag, kept for the thread's later chunks (reopened when the bag changed)."""
    key = (path, _signature(path))
    cached = getattr(_LOCAL, "reader", None)
    if cached is not None and cached[0] == key:
        return cached[1]
    if cached is not None:
        with contextlib.suppress(Exception):  # a reader that cannot close has nothing left to lose
            cached[1].close()
        _LOCAL.reader = None
    reader = _open(path)
    _LOCAL.reader = (key, reader)
    return reader


def _signature(path: str) -> tuple:
    p = Path(path)
    files = sorted(p.iterdir()) if p.is_dir() else [p]
    out = []
    for f in files:
        try:
            st = f.stat()
            out.append((f.name, st.st_size, st.st_mtime_ns))
        except OSError:
            out.append((f.name, -1, -1))
    return tuple(out)


def read_bag_pairs(path: str, topics: tuple[str, str], wanted: Sequence[tuple[int, int, int, int]], *,
                   color: bool = True) -> Iterator[tuple[np.ndarray, np.ndarray] | EpipolarError]:
    """The pairs ``wanted`` (``BagIndex.refs``, in order) of a bag: ``(left, right)`` images, or the error
    of a pair that cannot be read. Reads only the messages between the first and the last pair's."""
    try:
        reader = _cached_reader(path)
    except EpipolarError as exc:
        for _ in wanted:
            yield exc
        return
    left_topic, right_topic = topics
    by_key: dict[tuple[str, int, int], int] = {}
    for k, (l_log, l_stamp, r_log, r_stamp) in enumerate(wanted):
        by_key[(left_topic, l_log, l_stamp)] = k
        by_key[(right_topic, r_log, r_stamp)] = k
    logged = {(topic, log) for topic, log, _ in by_key}
    logs = [t for w in wanted for t in (w[0], w[2])]
    images: dict[int, dict[str, np.ndarray | EpipolarError]] = {k: {} for k in range(len(wanted))}
    connections = [c for c in reader.connections if c.topic in topics and c.msgtype in IMAGE_TYPES]
    error: EpipolarError | None = None
    try:
        for connection, log_ns, raw in reader.messages(connections=connections, start=min(logs), stop=max(logs) + 1):
            side = "left" if connection.topic == left_topic else "right"
            if (connection.topic, int(log_ns)) not in logged:
                continue
            message = reader.deserialize(raw, connection.msgtype)
            slot = by_key.get((connection.topic, int(log_ns), _stamp_ns(message)))
            if slot is None:
                continue
            what = f"ROS bag {path!r}, {connection.topic} at {int(log_ns) / 1e9:.6f} s"
            try:
                images[slot][side] = image_from_message(message, connection.msgtype, color=color, what=what)
            except EpipolarError as exc:
                images[slot][side] = exc
    except Exception as exc:  # a damaged chunk: the pairs not read yet fail with it
        error = exc if isinstance(exc, EpipolarError) else _damaged(path, exc)
    for k in range(len(wanted)):
        got = images[k]
        left, right = got.get("left"), got.get("right")
        bad = next((v for v in (left, right) if isinstance(v, EpipolarError)), None)
        if bad is not None:
            yield bad
        elif left is None or right is None:
            yield error or FileFormatError(f"ROS bag {path!r}: the {'left' if left is None else 'right'} frame of "
                                           f"this pair is not in the bag (it changed since it was indexed?)")
        else:
            assert isinstance(left, np.ndarray) and isinstance(right, np.ndarray)
            if left.shape[:2] != right.shape[:2]:
                yield InputError(f"ROS bag {path!r}: the left frame is {left.shape[1]}x{left.shape[0]} and the "
                                 f"right {right.shape[1]}x{right.shape[0]}")
            else:
                yield left, right
