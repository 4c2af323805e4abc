"""Whole recordings, as parallel workers read them: "pair k of this recording" as a small value.

A :class:`~epipolar.sources.stereo.PairSource` is a stream: one reader, in order. A batch
over a whole recording (``epipolar batch``) hands its pairs to many workers instead, each
of which opens and reads its own pairs, so no image travels from the client to a worker.
For that a pair is described by a small picklable value, :class:`PairRef`: the two file
paths of an image pair, or the video path(s) and the frame index. :class:`PairChunk` is a
run of such pairs read in one go: a video is then opened and sought once per chunk and
read on frame by frame, so decoding stays cheap (a seek decodes from the previous key
frame; see ``bench/batch.py`` for the measured cost of one seek per pair against one per
chunk).

:func:`open_recording` describes a recording from specs as the command line gives them
(two image folders or globs, paired as every stereo command pairs them; side-by-side
images; two videos; one side-by-side video) and checks what can be checked without
decoding: both sides hold as many pairs, the videos open. :func:`read_recording_list`
reads a text file that lists several recordings, one per line.

Camera devices are not recordings (their frames exist only now): ``epipolar run`` and
``epipolar track`` read them.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import os
import shlex
from collections.abc import Generator, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from epipolar.core.checks import check_int
from epipolar.core.clock import utc_ms
from epipolar.core.errors import EpipolarError, InputError
from epipolar.core.files import read_text_file
from epipolar.sources.bags import DEFAULT_STAMP_TOLERANCE_S, BagIndex, index_bag
from epipolar.sources.frames import Frame, is_device_spec
from epipolar.sources.images import IMAGE_SUFFIXES
from epipolar.sources.pairs import PairLayout, StereoPair, pair_files, pair_side_by_side, split_side_by_side
from epipolar.sources.stereo import FramePair
from epipolar.sources.times import VIDEO_TIMES, RecordingTimes, file_pair_times, fps_times

__all__ = [
    "open_bag_recording", "open_recording", "PairChunk", "PairRef", "read_recording_list", "Recording", "RecordingKind",
    "RecordingSpec",
]

# Frames closer than this after the last one read are reached by decoding on, not by a seek.
_GRAB_ON_AT_MOST = 24

_MAX_LIST_LINES = 10_000


class RecordingKind(enum.StrEnum):
    """How a recording stores its pairs."""

    FILES = "files"  # image files: one per view, or side-by-side images
    VIDEOS = "videos"  # two videos read in step
    SIDE_BY_SIDE_VIDEO = "sbs-video"  # one video whose frames hold both views
    BAG = "bag"  # a ROS bag (or MCAP file): two image topics paired by header stamp


@dataclass(frozen=True)
class PairRef:
    """Pair ``index`` of a recording: what a worker needs to read it itself.

    Attributes
    ----------
    index : int
        The pair's number in its recording, from 0.
    kind : RecordingKind
    left, right : str
        Files: the two image paths (the same path for a side-by-side image). Videos: the
        two video paths; a side-by-side video has ``right == ""``.
    layout : PairLayout
        Files only: one file per view, or side by side.
    time_s : float or None
        The pair's time, seconds from the recording's first pair (:mod:`epipolar.sources.times`);
        None for a video, whose frames bring their container's time stamps.
    topics : (str, str)
        A bag only: the left and right image topics.
    messages : (int, int, int, int)
        A bag only: the left message's log time and header stamp, then the right's (ns).
    """

    index: int
    kind: RecordingKind
    left: str
    right: str = ""
    layout: PairLayout = PairLayout.FILES
    time_s: float | None = None
    topics: tuple[str, str] = ("", "")
    messages: tuple[int, int, int, int] = (0, 0, 0, 0)

    @property
    def names(self) -> tuple[str, str]:
        """How the two views are named in tables and messages (a path, ``video.mp4#17``, ``drive.bag:/left@12.3``)."""
        if self.kind is RecordingKind.BAG:
            return tuple(f"{self.left}:{topic}@{stamp / 1e9:.6f}"  # type: ignore[return-value]
                         for topic, stamp in zip(self.topics, self.messages[1::2]))
        if self.kind is RecordingKind.FILES:
            pair = StereoPair(Path(self.left), Path(self.right), self.layout)
            return pair.left_name, pair.right_name
        if self.kind is RecordingKind.SIDE_BY_SIDE_VIDEO:
            return f"{self.left}#{self.index}:left", f"{self.left}#{self.index}:right"
        return f"{self.left}#{self.index}", f"{self.right}#{self.index}"

    def read(self, *, color: bool = True) -> FramePair:
        """Open the recording and read this pair (for one pair; :class:`PairChunk` reads runs).

        Raises
        ------
        InputError
            If a file cannot be read or the video has no such frame.
        """
        reader = PairChunk((self,)).read(color=color)
        try:
            _, pair = next(reader)
        finally:
            reader.close()
        if isinstance(pair, EpipolarError):
            raise pair
        return pair


def _grey(image: np.ndarray, color: bool) -> np.ndarray:
    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if not color and image.ndim == 3 else image


class _VideoReader:
    """One video, read forward from wherever the last read left it; seeks only for a jump."""

    def __init__(self, path: str, side: str) -> None:
        self.path, self.side = path, side
        self.cap = cv2.VideoCapture(path)
        if not self.cap.isOpened():
            raise InputError(f"{side} video {path!r}: cannot be opened (not a video OpenCV can read)")
        self.next = 0  # the index the next read() gives

    def read(self, index: int) -> tuple[np.ndarray, float]:
        if index < self.next or index - self.next > _GRAB_ON_AT_MOST:
            self.cap.set(cv2.CAP_PROP_POS_FRAMES, float(index))
            at = self.cap.get(cv2.CAP_PROP_POS_FRAMES)
            if not math.isfinite(at) or round(at) != index:  # the backend cannot seek here: decode from the start
                self.cap.release()
                self.cap = cv2.VideoCapture(self.path)
                self.next = 0
            else:
                self.next = index
        while self.next < index:
            if not self.cap.grab():
                raise InputError(f"{self.side} video {self.path!r}: it ends after {self.next} frames, before frame "
                                 f"{index}")
            self.next += 1
        ok, image = self.cap.read()
        if not ok or image is None:
            raise InputError(f"{self.side} video {self.path!r}: frame {index} cannot be read (the video ends "
                             "before it, or the frame is damaged)")
        self.next += 1
        return image, float(self.cap.get(cv2.CAP_PROP_POS_MSEC)) / 1000.0

    def close(self) -> None:
        self.cap.release()


@dataclass(frozen=True)
class PairChunk:
    """A run of pairs of one recording, read by one worker in one go.

    Attributes
    ----------
    refs : tuple of PairRef
        In increasing frame order. For videos, reading opens the video(s) once, seeks to
        the first pair and decodes on; a jump of more than a few frames seeks again.
    """

    refs: tuple[PairRef, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "refs", tuple(self.refs))
        if not self.refs:
            raise InputError("a chunk needs at least one pair")
        kinds = {(r.kind, r.left, r.right) for r in self.refs if r.kind is not RecordingKind.FILES}
        if len(kinds) > 1:
            raise InputError("a chunk holds the pairs of one recording only")

    def __len__(self) -> int:
        return len(self.refs)

    @property
    def indices(self) -> list[int]:
        return [r.index for r in self.refs]

    def read(self, *, color: bool = True) -> Generator[tuple[PairRef, FramePair | EpipolarError], None, None]:
        """``(ref, pair)`` for each pair in order; ``pair`` is the InputError when it cannot be read.

        A pair that cannot be read does not end the chunk: the next one is tried.
        """
        kind = self.refs[0].kind
        if kind is RecordingKind.BAG:
            from epipolar.sources.bags import read_bag_pairs

            first = self.refs[0]
            reads = read_bag_pairs(first.left, first.topics, [r.messages for r in self.refs], color=color)
            for ref, got in zip(self.refs, reads, strict=True):
                if isinstance(got, EpipolarError):
                    yield ref, got
                    continue
                names, t = ref.names, ref.time_s or 0.0
                yield ref, FramePair(left_frame=Frame(got[0], ref.index, names[0], t),
                                     right_frame=Frame(got[1], ref.index, names[1], t), name=names[0], time=utc_ms(),
                                     recording_s=ref.time_s)
            return
        if kind is RecordingKind.FILES:
            for ref in self.refs:
                try:
                    left, right = StereoPair(Path(ref.left), Path(ref.right), ref.layout).load(color=color)
                except EpipolarError as exc:
                    yield ref, exc
                    continue
                names, t = ref.names, ref.time_s or 0.0
                yield ref, FramePair(left_frame=Frame(left, ref.index, names[0], t),
                                     right_frame=Frame(right, ref.index, names[1], t), name=names[0], time=utc_ms(),
                                     recording_s=ref.time_s)
            return
        readers: list[_VideoReader] = []
        try:
            try:
                readers.append(_VideoReader(self.refs[0].left, "side-by-side" if not self.refs[0].right else "left"))
                if self.refs[0].right:
                    readers.append(_VideoReader(self.refs[0].right, "right"))
            except EpipolarError as exc:
                for ref in self.refs:
                    yield ref, exc
                return
            for ref in self.refs:
                try:
                    images = [reader.read(ref.index) for reader in readers]
                    if len(images) == 1:
                        left, right = split_side_by_side(images[0][0], name=f"{ref.left} frame {ref.index}")
                        t_l = t_r = images[0][1]
                    else:
                        (left, t_l), (right, t_r) = images
                        if left.shape[:2] != right.shape[:2]:
                            raise InputError(f"frame {ref.index}: the videos differ in frame size, left "
                                             f"{left.shape[1]}x{left.shape[0]}, right {right.shape[1]}x{right.shape[0]}")
                except EpipolarError as exc:
                    yield ref, exc
                    continue
                names = ref.names
                yield ref, FramePair(left_frame=Frame(_grey(left, color), ref.index, names[0], t_l),
                                     right_frame=Frame(_grey(right, color), ref.index, names[1], t_r),
                                     name=names[0], time=utc_ms(), recording_s=t_l)
        finally:
            for reader in readers:
                reader.close()


@dataclass(frozen=True, kw_only=True)
class Recording:
    """A recording of stereo pairs, described without reading its images (:func:`open_recording`).

    Attributes
    ----------
    kind : RecordingKind
    name : str
        What it is, for messages: ``images left/ and right/``, ``videos l.mp4 and r.mp4``.
    n_pairs : int
    fps : float or None
        The video's frame rate; None for image files.
    inputs : tuple of Path
        The files and folders the recording reads (folders of image files, the videos).
    pairs : tuple of StereoPair
        Image files only: the pairs in order.
    videos : tuple of str
        Videos only: the left and right video (one path for a side-by-side video).
    times : RecordingTimes
        When each pair was taken, and where that comes from (:mod:`epipolar.sources.times`).
    bag : BagIndex or None
        A ROS bag only: its pairs and the frames left unpaired (:mod:`epipolar.sources.bags`).
    """

    kind: RecordingKind
    name: str
    n_pairs: int
    fps: float | None = None
    inputs: tuple[Path, ...] = ()
    pairs: tuple[StereoPair, ...] = field(default=(), repr=False)
    videos: tuple[str, ...] = ()
    times: RecordingTimes = field(default_factory=lambda: RecordingTimes(VIDEO_TIMES), repr=False, compare=False)
    bag: BagIndex | None = field(default=None, repr=False, compare=False)

    def times_for(self, fps: float | None) -> RecordingTimes:
        """The times a job uses: ``i / fps`` when a frame rate is given, else the recording's own."""
        if fps is not None:
            return fps_times(self.n_pairs, fps, source=f"--fps {fps:g} (frame number / {fps:g})")
        return self.times

    def __len__(self) -> int:
        return self.n_pairs

    def ref(self, index: int) -> PairRef:
        """Pair ``index`` as a worker reads it.

        Raises
        ------
        InputError
            If there is no such pair.
        """
        index = check_int(index, "index", low=0, high=self.n_pairs - 1, what=f"a pair of the {self.n_pairs}")
        if self.kind is RecordingKind.FILES:
            p = self.pairs[index]
            return PairRef(index, self.kind, str(p.left_path), str(p.right_path), p.layout, self.times.at(index))
        if self.bag is not None:
            return PairRef(index, self.kind, self.bag.path, time_s=self.times.at(index),
                           topics=(self.bag.left_topic, self.bag.right_topic), messages=self.bag.refs(index))
        return PairRef(index, self.kind, self.videos[0], self.videos[1] if len(self.videos) > 1 else "")

    def chunk(self, indices: Iterable[int]) -> PairChunk:
        """The pairs ``indices`` (increasing) as one :class:`PairChunk`."""
        return PairChunk(tuple(self.ref(i) for i in sorted(indices)))

    def stamp(self, index: int) -> str:
        """What pair ``index`` is on disk now: its files (or video) with their sizes and change times.

        Two stamps differ when a file was replaced, so a result computed from the old one
        is not taken for the new.
        """
        ref = self.ref(index)
        paths = [ref.left] + ([ref.right] if ref.right and ref.right != ref.left else [])
        if self.kind is RecordingKind.BAG and Path(ref.left).is_dir():
            paths = [str(p) for p in sorted(Path(ref.left).iterdir())]
        parts = []
        for p in paths:
            try:
                st = os.stat(p)
                parts.append(f"{os.path.abspath(p)}:{st.st_size}:{st.st_mtime_ns}")
            except OSError:
                parts.append(f"{os.path.abspath(p)}:missing")
        at = f"#{':'.join(map(str, ref.messages))}" if self.kind is RecordingKind.BAG else f"#{index}"
        return "|".join(parts) + (at if self.kind is not RecordingKind.FILES else "")


def _is_video(spec: str) -> bool:
    p = Path(spec)
    return p.is_file() and p.suffix.lower() not in IMAGE_SUFFIXES


def _video_info(path: str, side: str) -> tuple[int, float | None, tuple[int, int]]:
    """Frame count, frame rate and frame size of a video (the count by reading when the header has none)."""
    cap = cv2.VideoCapture(path)
    try:
        if not cap.isOpened():
            raise InputError(f"{side} video {path!r}: cannot be opened (not a video OpenCV can read)")
        reported = cap.get(cv2.CAP_PROP_FPS)
        fps = float(reported) if math.isfinite(reported) and reported > 0 else None
        count = cap.get(cv2.CAP_PROP_FRAME_COUNT)
        ok, first = cap.read()
        if not ok or first is None:
            raise InputError(f"{side} video {path!r}: holds no frames (or its first frame cannot be decoded)")
        if not (math.isfinite(count) and count >= 1):
            count = 1
            while cap.grab():
                count += 1
        return int(count), fps, (first.shape[1], first.shape[0])
    finally:
        cap.release()


def _folders(paths) -> tuple[Path, ...]:
    seen = dict.fromkeys(Path(os.path.abspath(p)).parent for p in paths)
    return tuple(seen)


def open_recording(left: str | os.PathLike | None = None, right: str | os.PathLike | None = None, *,
                   sbs: str | os.PathLike | None = None) -> Recording:
    """Describe a recording from two sources (``left``, ``right``) or one side-by-side source.

    A source is an image folder, a glob or a video file. Two image inputs are paired as
    every stereo command pairs them (:func:`epipolar.sources.pairs.pair_files`: by the
    numbers in the names, else in order). Nothing is decoded but the first frame of a
    video (for its size).

    Returns
    -------
    Recording

    Raises
    ------
    InputError
        Neither or both ways given; a camera device (not a recording); a path that names
        nothing; a video that does not open or holds no frames; one video and one image
        source; sides with unequal counts of pairs (the message gives both); two videos of
        different frame sizes or frame rates.
    """
    if sbs is not None:
        if left is not None or right is not None:
            raise InputError("give either left and right sources, or one side-by-side source, not both")
        specs = [str(sbs)]
    else:
        if left is None or right is None:
            raise InputError("give both a left and a right source (or one side-by-side source)")
        specs = [str(left), str(right)]
    for s in specs:
        if is_device_spec(s):
            raise InputError(f"{s!r} names a camera device, not a recording: a batch reads recorded files "
                             "(image folders, globs, videos); 'epipolar run' and 'epipolar track' read cameras")
    if sbs is not None:
        if _is_video(specs[0]):
            path = os.path.abspath(specs[0])
            count, fps, (w, _h) = _video_info(path, "side-by-side")
            if w % 2:
                raise InputError(f"side-by-side video {specs[0]!r}: its frames are {w} px wide; two equal halves "
                                 "need an even width")
            return Recording(kind=RecordingKind.SIDE_BY_SIDE_VIDEO, name=f"side-by-side video {specs[0]}",
                             n_pairs=count, fps=fps, inputs=(Path(path),), videos=(path,))
        pairs = tuple(pair_side_by_side(specs[0]))
        return Recording(kind=RecordingKind.FILES, name=f"side-by-side images {specs[0]}", n_pairs=len(pairs),
                         inputs=_folders(p.left_path for p in pairs), pairs=pairs,
                         times=file_pair_times([p.left_path for p in pairs]))
    videos = [_is_video(s) for s in specs]
    if any(videos):
        if not all(videos):
            v, other = (specs[0], specs[1]) if videos[0] else (specs[1], specs[0])
            raise InputError(f"{v!r} is a video but {other!r} is not: give two videos, or two image folders or globs")
        paths = [os.path.abspath(s) for s in specs]
        (n_l, fps_l, size_l), (n_r, fps_r, size_r) = _video_info(paths[0], "left"), _video_info(paths[1], "right")
        if n_l != n_r:
            raise InputError(f"the left video {specs[0]!r} has {n_l} frames and the right {specs[1]!r} {n_r}: a "
                             "recording needs as many frames on each side, taken together")
        if size_l != size_r:
            raise InputError(f"the videos differ in frame size: left {specs[0]!r} is {size_l[0]}x{size_l[1]}, "
                             f"right {specs[1]!r} is {size_r[0]}x{size_r[1]}")
        if fps_l and fps_r and abs(fps_l - fps_r) > 0.01 * max(fps_l, fps_r):
            raise InputError(f"the videos run at different frame rates: left {fps_l:g} fps, right {fps_r:g} fps; "
                             "frames read in step would not be taken at the same time")
        return Recording(kind=RecordingKind.VIDEOS, name=f"videos {specs[0]} and {specs[1]}", n_pairs=n_l,
                         fps=fps_l or fps_r, inputs=tuple(Path(p) for p in paths), videos=tuple(paths))
    pairs = tuple(pair_files(specs[0], specs[1]))
    inputs = _folders([p.left_path for p in pairs] + [p.right_path for p in pairs])
    return Recording(kind=RecordingKind.FILES, name=f"images {specs[0]} and {specs[1]}", n_pairs=len(pairs),
                     inputs=inputs, pairs=pairs, times=file_pair_times([p.left_path for p in pairs]))


def open_bag_recording(path: str | os.PathLike, *, left_topic: str | None = None, right_topic: str | None = None,
                       tolerance_s: float = DEFAULT_STAMP_TOLERANCE_S) -> Recording:
    """Describe the stereo pairs of a ROS bag or MCAP file (:func:`epipolar.sources.bags.index_bag`).

    The bag is read once here for its header stamps (not its images); each pair's time is
    its left stamp, seconds from the first pair's. ``rec.bag`` holds the frames that found
    no partner within ``tolerance_s``.

    Raises
    ------
    InputError, FileFormatError
        As :func:`~epipolar.sources.bags.index_bag`.
    """
    index = index_bag(path, left_topic=left_topic, right_topic=right_topic, tolerance_s=tolerance_s)
    times = RecordingTimes(f"header stamps of {index.left_topic}", index.times_s(), origin_unix_s=index.origin_ns / 1e9)
    where = os.path.abspath(path)
    return Recording(kind=RecordingKind.BAG, name=f"ROS bag {path} ({index.left_topic}, {index.right_topic})",
                     n_pairs=len(index), inputs=(Path(where),), times=times,
                     bag=dataclasses.replace(index, path=where))


@dataclass(frozen=True, kw_only=True)
class RecordingSpec:
    """One line of a recording list: two sources or one side-by-side source, as written there.

    Attributes
    ----------
    left, right, sbs : str or None
        Paths as given, made absolute against the list file's folder.
    line : int
        The line number in the list, from 1.
    """

    left: str | None = None
    right: str | None = None
    sbs: str | None = None
    line: int = 0

    def open(self) -> Recording:
        """:func:`open_recording` of this line (errors name it)."""
        return open_recording(self.left, self.right, sbs=self.sbs)


def read_recording_list(path: str | os.PathLike) -> list[RecordingSpec]:
    """The recordings a text file lists: one per line, ``LEFT RIGHT`` or one side-by-side ``SOURCE``.

    Sources are separated by spaces (quote a path that holds one: shell rules); relative
    paths are taken from the list file's folder; ``#`` starts a comment, blank lines are
    skipped. For example::

        # drive of 12 March
        drive1/left drive1/right
        "drive 2/left.mp4" "drive 2/right.mp4"
        drive3/sbs.mp4

    Raises
    ------
    InputError
        If the file cannot be read, lists nothing, or a line holds more than two sources
        or cannot be split (the message names the line).
    """
    where = str(path)
    text = read_text_file(path, "recording list")
    base = Path(path).resolve().parent
    out = []
    for number, raw in enumerate(text.splitlines(), start=1):
        if number > _MAX_LIST_LINES:
            raise InputError(f"recording list {where!r}: more than {_MAX_LIST_LINES} lines")
        try:
            words = shlex.split(raw, comments=True)
        except ValueError as exc:
            raise InputError(f"recording list {where!r}, line {number}: cannot be split into paths ({exc})") from None
        if not words:
            continue
        if len(words) > 2:
            raise InputError(f"recording list {where!r}, line {number}: expected LEFT RIGHT or one side-by-side "
                             f"source, got {len(words)} paths")
        absolute = [str(base / w) if not os.path.isabs(w) and not is_device_spec(w) else w for w in words]
        if len(absolute) == 2:
            out.append(RecordingSpec(left=absolute[0], right=absolute[1], line=number))
        else:
            out.append(RecordingSpec(sbs=absolute[0], line=number))
    if not out:
        raise InputError(f"recording list {where!r}: lists no recording (one per line: LEFT RIGHT, or one "
                         "side-by-side source)")
    return out
