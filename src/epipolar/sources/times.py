"""When each pair of a recording was taken: the recording's own times, and where they came from.

A recording of image files rarely says its frame rate, and an invented one (1/30 s) puts a
10 Hz drive on a time axis three times too short. :func:`file_pair_times` looks, in this
order, for

1. a ``times.txt`` beside the left images or one folder up (KITTI's layout: ``02/times.txt``
   beside ``02/image_2/``; one time in seconds per line, line ``k`` for frame ``k``, the frame
   number taken from the file name, else the lines in order when they count the pairs);
2. times in the file names (``left_1772846782141.png``: Unix seconds, milliseconds,
   microseconds or nanoseconds, told apart by their size; ``1617000000.123456.png``);
3. the files' modification times, the last resort, used only when they increase from pair
   to pair by a millisecond or more on average (a copy or a checkout writes files one time,
   or a fraction of a millisecond apart).

Without any of these, frame ``i`` is at ``i / 30`` s, and the source says so. Videos carry
their own time stamps (the container's, read with each frame) and ROS bags their header
stamps (:mod:`epipolar.sources.bags`). Times are **seconds from the first pair**;
``origin_unix_s`` keeps the first pair's absolute time where the recording has one.
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from epipolar.core.errors import EpipolarError
from epipolar.core.files import read_text_file

__all__ = [
    "DEFAULT_FPS", "file_pair_times", "fps_times", "name_time_ns", "RecordingTimes", "TIMES_FILE", "VIDEO_TIMES",
]

#: Frame rate assumed when a recording says nothing of its times (frame i at i / 30 s).
DEFAULT_FPS = 30.0

#: ``RecordingTimes.source`` of a video's frames.
VIDEO_TIMES = "video time stamps (the container's, read with each frame)"

#: The name of a KITTI-style file of frame times (seconds, one per line).
TIMES_FILE = "times.txt"

#: A times file longer than this is not read (KITTI's longest sequence has under 5,000 lines).
_MAX_TIMES_BYTES = 16 * 1024 * 1024

# File times closer than this on average (over 1000 frames a second) are a copy's, not a camera's.
_MIN_FILE_INTERVAL_S = 1e-3

# A time in a times file beyond this many seconds (30,000 years) is no recording's.
_MAX_TIME_S = 1e12

# Unix times between 2001-09-09 and 2099-12-31, in seconds, ms, us or ns.
_UNIX_LOW_S, _UNIX_HIGH_S = 1.0e9, 4.1e9
_NAME_DECIMAL = re.compile(r"(?<!\d)(\d{9,10})[._](\d{1,9})(?!\d)")
_NAME_DIGITS = re.compile(r"\d{10,20}")


@dataclass(frozen=True, eq=False)
class RecordingTimes:
    """The time of each pair of a recording.

    Attributes
    ----------
    source : str
        Where the times come from, in words (``KITTI times.txt 02/times.txt``, ``time
        stamps in the file names``, ``video time stamps``, ...), for the user and the outputs.
    times_s : (N,) float ndarray or None
        Seconds from the first pair, one per pair; None when each frame brings its own
        (a video's container time stamps, read with the frame).
    origin_unix_s : float or None
        The first pair's time, Unix seconds, when the recording has an absolute time.
    assumed : bool
        No time was found: the times are ``i / 30`` s.
    """

    source: str
    times_s: np.ndarray | None = field(default=None, repr=False)
    origin_unix_s: float | None = None
    assumed: bool = False

    def at(self, index: int) -> float | None:
        """Pair ``index``'s time, seconds from the first (None: the frame carries its own)."""
        if self.times_s is None or not 0 <= index < len(self.times_s):
            return None
        return float(self.times_s[index])


def fps_times(n: int, fps: float, *, source: str | None = None) -> RecordingTimes:
    """Frame ``i`` at ``i / fps`` seconds (a frame rate the user gave, or the assumed 30)."""
    return RecordingTimes(source or f"frame number / {fps:g} fps", np.arange(n, dtype=np.float64) / float(fps))


def name_time_ns(name: str) -> int | None:
    """The Unix time, nanoseconds, that a file name holds, or None.

    ``1617000000.123456`` (seconds with a fraction), or a run of 10 to 20 digits read as
    seconds, milliseconds, microseconds or nanoseconds, whichever puts it between 2001 and
    2099 (``left_001772846782141.png``: milliseconds, March 2026). A frame number
    (``000017``) is no time.
    """
    stem = Path(name).stem
    m = _NAME_DECIMAL.search(stem)
    if m is not None:
        ns = int(m.group(1)) * 10**9 + int(m.group(2).ljust(9, "0"))
        return ns if _UNIX_LOW_S <= ns / 1e9 <= _UNIX_HIGH_S else None
    runs = _NAME_DIGITS.findall(stem)
    if len(runs) != 1:
        return None
    digits = int(runs[0])
    for per_s in (1, 10**3, 10**6, 10**9):
        if _UNIX_LOW_S <= digits / per_s <= _UNIX_HIGH_S:
            return digits * (10**9 // per_s)
    return None


def _increasing(values: np.ndarray) -> bool:
    """Finite, never decreasing, and not all one value."""
    return bool(values.size > 0 and np.all(np.isfinite(values)) and np.all(np.diff(values) >= 0)
                and (values.size == 1 or values[-1] > values[0]))


def _relative(values: np.ndarray) -> np.ndarray:
    return np.asarray(values, dtype=np.float64) - float(values[0])


def _relative_ns(ns: Sequence[int]) -> np.ndarray:
    """Seconds from the first of integer nanoseconds, without float64's loss at 1.7e18."""
    return np.asarray([(t - ns[0]) / 1e9 for t in ns], dtype=np.float64)


def _times_file(paths: Sequence[Path]) -> Path | None:
    folder = paths[0].resolve().parent
    for candidate in (folder / TIMES_FILE, folder.parent / TIMES_FILE):
        if candidate.is_file():
            return candidate
    return None


def _read_times(path: Path) -> np.ndarray | None:
    try:
        text = read_text_file(path, "times file", max_bytes=_MAX_TIMES_BYTES)
    except EpipolarError:
        return None
    values = []
    for line in text.splitlines():
        word = line.split("#", 1)[0].strip()
        if not word:
            continue
        try:
            value = float(word.split()[0])
        except ValueError:
            return None
        if not abs(value) <= _MAX_TIME_S:  # NaN too
            return None
        values.append(value)
    return np.asarray(values, dtype=np.float64) if values else None


def _from_times_file(paths: Sequence[Path]) -> RecordingTimes | None:
    found = _times_file(paths)
    if found is None:
        return None
    values = _read_times(found)
    if values is None:
        return None
    where = os.path.relpath(found, paths[0].resolve().parent)  # times.txt, or ../times.txt (KITTI's layout)
    stems = [p.stem for p in paths]
    if all(s.isdigit() for s in stems):
        numbers = np.asarray([int(s) for s in stems], dtype=np.int64)
        if numbers.max() < len(values):
            picked = values[numbers]
            if _increasing(picked):
                return RecordingTimes(f"KITTI {TIMES_FILE} ({where} from the left images; line k for frame k)",
                                      _relative(picked))
    if len(values) == len(paths) and _increasing(values):
        return RecordingTimes(f"{TIMES_FILE} ({where} from the left images; one line per pair)", _relative(values))
    return None


def _from_names(paths: Sequence[Path]) -> RecordingTimes | None:
    ns = [name_time_ns(p.name) for p in paths]
    if any(t is None for t in ns):
        return None
    values = _relative_ns(ns)  # type: ignore[arg-type]
    if not _increasing(values):
        return None
    return RecordingTimes("time stamps in the file names", values, origin_unix_s=ns[0] / 1e9)  # type: ignore[operator]


def _from_mtimes(paths: Sequence[Path]) -> RecordingTimes | None:
    try:
        ns = [os.stat(p).st_mtime_ns for p in paths]
    except OSError:
        return None
    values = _relative_ns(ns)
    # a copy or a checkout writes files a fraction of a millisecond apart: that is no frame rate
    if len(paths) < 2 or not _increasing(values) or np.any(np.diff(values) <= 0) \
            or values[-1] / (len(paths) - 1) < _MIN_FILE_INTERVAL_S:
        return None
    return RecordingTimes("the files' modification times (the recording holds no other)", values,
                          origin_unix_s=ns[0] / 1e9)


def file_pair_times(left_paths: Sequence[str | os.PathLike], *, fps: float | None = None) -> RecordingTimes:
    """The times of a recording of image files, from its left images (see the module).

    Parameters
    ----------
    left_paths : sequence of path
        The left image of each pair, in pair order (for side-by-side images, the images).
    fps : float, optional
        A frame rate the user gave: frame ``i`` at ``i / fps``, whatever the files say.

    Returns
    -------
    RecordingTimes
    """
    paths = [Path(p) for p in left_paths]
    n = len(paths)
    if fps is not None:
        return fps_times(n, fps, source=f"--fps {fps:g} (frame number / {fps:g})")
    if n == 0:
        return fps_times(0, DEFAULT_FPS)
    for find in (_from_times_file, _from_names, _from_mtimes):
        found = find(paths)
        if found is not None:
            return found
    times = fps_times(n, DEFAULT_FPS, source=f"assumed {DEFAULT_FPS:g} fps (no {TIMES_FILE}, no times in the file "
                                             "names, file times that do not increase): give --fps")
    return RecordingTimes(times.source, times.times_s, assumed=True)
