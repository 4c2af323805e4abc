"""Two videos read in step: frame k of one with frame k of the other, sampled by frames or seconds,
and frame pairs written out as numbered image files.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Iterable, Iterator
from pathlib import Path

import cv2
import numpy as np

from epipolar.core.camera import ImageSize
from epipolar.core.checks import check_int, check_real
from epipolar.core.errors import InputError
from epipolar.core.files import write_image
from epipolar.sources.pairs import PairLayout, StereoPair
from epipolar.sources.stereo import FramePair, PairSource

__all__ = ["extract_pairs", "pair_videos", "VideoPairs"]


log = logging.getLogger(__name__)

# Frame times within this of a sampling instant count as on it (timestamps are rounded to ms).
_TIME_TOL_S = 1e-4


class _Video:
    """One video read frame by frame, decoding only the frames asked for."""

    def __init__(self, path: str | os.PathLike, side: str, color: bool) -> None:
        self.path = str(path)
        self.side = side
        self.color = color
        if not Path(self.path).is_file():
            raise InputError(f"{side} video {self.path!r}: no such file")
        self.cap = cv2.VideoCapture(self.path)
        if not self.cap.isOpened():
            raise InputError(f"{side} video {self.path!r}: cannot be opened (not a video OpenCV can read)")
        fps = self.cap.get(cv2.CAP_PROP_FPS)
        self.fps = fps if math.isfinite(fps) and fps > 0 else None
        self.n_read = 0

    def grab(self) -> bool:
        """Advance one frame without decoding it; False at the end."""
        ok = bool(self.cap.grab())
        self.n_read += ok
        return ok

    def time_s(self) -> float:
        """Timestamp of the frame last grabbed, seconds."""
        t = self.cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0
        index = self.n_read - 1
        if (not math.isfinite(t) or (t <= 0 and index > 0)) and self.fps:
            t = index / self.fps  # the backend keeps no timestamps: count frames
        return float(t)

    def retrieve(self) -> np.ndarray:
        """Decode the frame last grabbed."""
        ok, image = self.cap.retrieve()
        if not ok or image is None:
            raise InputError(f"{self.side} video {self.path!r}: frame {self.n_read - 1} cannot be decoded")
        if not self.color and image.ndim == 3:
            image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        return image

    def close(self) -> None:
        self.cap.release()


class VideoPairs(PairSource):
    """Frame pairs from two videos read in step: a :class:`~epipolar.sources.stereo.PairSource`.

    Made by :func:`pair_videos`; iterate (once) or :meth:`read` to get
    :class:`~epipolar.sources.stereo.FramePair` s. Reading stops at the end of the
    shorter video; when the other one still had frames, :attr:`warnings` says so (and the
    module's logger). Use as a context manager, or call :meth:`close`, to release the files
    early.

    Attributes
    ----------
    left_path, right_path : str
    image_size : ImageSize
        Size of the frames of both videos.
    warnings : list of str
        What a caller should report (one video longer than the other).
    """

    def __init__(self, left_video: str | os.PathLike, right_video: str | os.PathLike, *, every_n: int,
                 every_s: float | None, max_pairs: int | None, color: bool) -> None:
        self.warnings: list[str] = []
        self._every_n, self._every_s, self._max_pairs = every_n, every_s, max_pairs
        self._videos: list[_Video] = []
        self._first: FramePair | None = None
        try:
            self._videos.append(_Video(left_video, "left", color))
            self._videos.append(_Video(right_video, "right", color))
            self.left_path, self.right_path = (v.path for v in self._videos)
            self.name = f"{self.left_path} and {self.right_path}"
            if not self._grab():
                empty = next(v for v in self._videos if v.n_read == 0)
                raise InputError(f"{empty.side} video {empty.path!r}: holds no frames")
            first = self._first = self._decode()
            size_l, size_r = ImageSize.of(first.left), ImageSize.of(first.right)
            if size_l != size_r:
                raise InputError(
                    f"the videos differ in frame size: left {self.left_path!r} is {size_l}, "
                    f"right {self.right_path!r} is {size_r}"
                )
        except BaseException:
            self.close()
            raise
        self.image_size = size_l
        self._started = False
        self._reader: Iterator[FramePair] | None = None

    @property
    def n_frames_read(self) -> int:
        """Frames read from each video so far."""
        return min(v.n_read for v in self._videos)

    def _grab(self) -> bool:
        """Advance both videos one frame; False (with a warning when only one ended) at the end."""
        left, right = self._videos
        ok_l, ok_r = left.grab(), right.grab()
        if ok_l and ok_r:
            return True
        if ok_l or ok_r:
            ended, other = (right, left) if ok_l else (left, right)
            msg = (f"the {ended.side} video ended after {ended.n_read} frames while the {other.side} one "
                   "goes on; pairs stop at the end of the shorter video")
            self.warnings.append(msg)
            log.warning(msg)
        return False

    def _decode(self) -> FramePair:
        left, right = self._videos
        index = left.n_read - 1
        return FramePair.of(left.retrieve(), right.retrieve(), index=index, name=f"{self.name} #{index}",
                            t_left_s=left.time_s(), t_right_s=right.time_s())

    def _wanted(self, index: int, t_s: float, next_t_s: float) -> bool:
        if self._every_s is None:
            return index % self._every_n == 0
        return t_s >= next_t_s - _TIME_TOL_S

    def read(self) -> FramePair | None:
        """The next pair kept by the sampling, None at the end of the shorter video."""
        if self._reader is None:
            self._reader = iter(self)
        return next(self._reader, None)

    def __iter__(self) -> Iterator[FramePair]:
        if self._started:
            raise InputError("these video pairs were read already; call pair_videos again")
        self._started = True
        left = self._videos[0]
        n_out, next_t_s = 0, 0.0
        try:
            pair: FramePair | None = self._first
            self._first = None
            while self._max_pairs is None or n_out < self._max_pairs:
                if pair is None:
                    if not self._grab():
                        return
                    index, t_s = left.n_read - 1, left.time_s()
                    if not self._wanted(index, t_s, next_t_s):
                        continue  # grabbed, never decoded
                    pair = self._decode()
                if self._wanted(pair.index, pair.t_left_s, next_t_s):
                    if self._every_s is not None:
                        next_t_s = (math.floor((pair.t_left_s + _TIME_TOL_S) / self._every_s) + 1) * self._every_s
                    n_out += 1
                    yield pair
                pair = None
        finally:
            self.close()

    def close(self) -> None:
        for v in self._videos:
            v.close()


def pair_videos(left_video: str | os.PathLike, right_video: str | os.PathLike, *, every_n: int = 1,
                every_s: float | None = None, max_pairs: int | None = None,
                color: bool = False) -> VideoPairs:
    """Read two videos in step, frame ``k`` of one with frame ``k`` of the other.

    Parameters
    ----------
    left_video, right_video : path
        Video files OpenCV can read.
    every_n : int
        Keep every n-th frame pair (frames 0, n, 2n, ...); the others are skipped without
        decoding.
    every_s : float, optional
        Instead, keep about one pair per this many seconds of the left video's timestamps.
    max_pairs : int, optional
        Stop after this many pairs.
    color : bool
        BGR frames instead of grey.

    Returns
    -------
    VideoPairs
        An iterable of :class:`FramePair`; its ``warnings`` say when one video was longer.

    Raises
    ------
    InputError
        If a video is missing, unreadable or empty, the two frame sizes differ (both are
        named), or a sampling argument is invalid.
    """
    check_int(every_n, "every_n", low=1, what="a positive whole number of frames")
    if every_s is not None:
        if every_n != 1:
            raise InputError(f"give every_n or every_s, not both (got every_n={every_n}, every_s={every_s})")
        every_s = check_real(every_s, "every_s", low=0.0, low_open=True, what="a positive number of seconds")
    if max_pairs is not None:
        check_int(max_pairs, "max_pairs", low=1, what="a positive number of pairs")
    return VideoPairs(left_video, right_video, every_n=int(every_n), every_s=every_s,
                      max_pairs=None if max_pairs is None else int(max_pairs), color=bool(color))


def extract_pairs(frame_pairs: Iterable[FramePair], out_dir: str | os.PathLike, *,
                  image_format: str = "png") -> list[StereoPair]:
    """Write frame pairs to ``out_dir`` as ``left_<frame>.png`` / ``right_<frame>.png``.

    The frame number (six digits) in the names lets :func:`pair_files` match the files
    again, e.g. ``pair_files(out / "left_*.png", out / "right_*.png")``. Files are written
    atomically.

    Parameters
    ----------
    frame_pairs : iterable of FramePair
        Usually :func:`pair_videos`.
    out_dir : path
        Created if missing.
    image_format : str
        ``png`` (lossless, the default) or ``jpg``.

    Returns
    -------
    list of StereoPair
        The pairs written, in order.

    Raises
    ------
    InputError
        If the format is unknown or a file cannot be written.
    """

    suffix = str(image_format).lower().lstrip(".")
    if suffix not in ("png", "jpg"):
        raise InputError(f"image_format: expected 'png' or 'jpg', got {image_format!r}")
    folder = Path(out_dir)
    params = [cv2.IMWRITE_JPEG_QUALITY, 95] if suffix == "jpg" else []
    written = []
    for pair in frame_pairs:
        paths = []
        for side, image in (("left", pair.left), ("right", pair.right)):
            paths.append(write_image(folder / f"{side}_{pair.index:06d}.{suffix}", image, params=params))
        written.append(StereoPair(paths[0], paths[1], PairLayout.FILES, pair.index))
    return written
