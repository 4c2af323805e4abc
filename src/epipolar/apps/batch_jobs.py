"""The per-pair work of ``epipolar batch``, as a worker runs it: one chunk of pairs in, table rows out.

This module is what runs on a worker (a local process or a Dask worker). A task is
:func:`run_chunk`: a :class:`~epipolar.sources.recording.PairChunk` (the paths, or the video
and frame numbers, of a few pairs) and a :class:`BatchSpec` (the job, the rig file and every
option). The worker reads the pairs itself, does for each exactly what the single-pair
command does, writes the pair's own files into the output folder, and returns small rows
for ``frames.csv`` (:mod:`epipolar.io.frames_table`); no image travels back.

- ``depth``: :class:`~epipolar.depth.stereo_depth.StereoDepth` with the options of
  ``epipolar depth`` (the same defaults), :func:`~epipolar.depth.sectors.sector_distances`,
  and the files of ``epipolar depth`` (:func:`~epipolar.io.depth_outputs.write_depth_outputs`),
  or only ``depth.png``, or none;
- ``check``: :func:`~epipolar.calibration.health.check_pair`, as ``epipolar check``;
- ``track``: :class:`~epipolar.tracking.tracker.Tracker`, as ``epipolar track``. Tracking is
  sequential (the filter carries the object from frame to frame), so a tracking task is a
  whole **segment**: the whole recording by default, or ``segment_frames`` frames, each
  segment's filter starting afresh (as after a loss longer than ``max_gap_s``).

The health check runs in every job, every ``health_every`` frames (``check``: every frame).
A pair that fails is a row with ``status`` ``failed`` and its ``reason``; the chunk goes on.

Engines (rectification maps, matchers, the loaded rig) are built once per worker thread
and per spec, and reused by the worker's later tasks.
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import json
import logging
import math
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from epipolar.calibration.health import HealthOptions, check_pair
from epipolar.core.checks import check_int
from epipolar.core.errors import EpipolarError, InputError
from epipolar.depth.disparity import DisparityOptions
from epipolar.depth.search_range import RangeChoice
from epipolar.depth.settings import DepthSettings
from epipolar.depth.stereo_depth import StereoDepth
from epipolar.sources.recording import PairChunk, PairRef
from epipolar.sources.times import DEFAULT_FPS  # the frame rate a recording without times is given
from epipolar.tracking.tracker import TrackOptions

__all__ = ["BatchJob", "BatchSpec", "DEFAULT_FPS", "frame_folder", "outputs_exist", "run_chunk", "SaveMode"]


log = logging.getLogger(__name__)



class BatchJob(enum.StrEnum):
    """What a batch does to every pair."""

    DEPTH = "depth"
    CHECK = "check"
    TRACK = "track"


class SaveMode(enum.StrEnum):
    """Which files of its own each pair gets in ``frames/NNNNNN/`` (depth only)."""

    ALL = "all"  # every file 'epipolar depth' writes
    DEPTH = "depth"  # depth.png (16-bit millimetres) only
    NONE = "none"  # the row in frames.csv only


@dataclass(frozen=True, kw_only=True)
class BatchSpec:
    """Everything a worker needs besides the pairs: the job, the rig file and the options.

    Attributes
    ----------
    job : BatchJob
    rig_path : str
        Absolute path of the rig file, as every worker sees it.
    rig_sha1 : str
        Digest of the rig file's bytes: a worker refuses a rig file that changed.
    rig_name : str
        The rig file as the user named it (written in each frame's ``summary.json``).
    disparity : DisparityOptions, optional
        Depth: the matcher's options (``epipolar depth``'s preset and knobs).
    near_m, far_m : float, optional
        Depth: the user's working range (sets the disparity range); None without one: then
        the range is the data set's, or each pair's from a coarse pass inside ``default_m``
        (:func:`~epipolar.depth.search_range.choose_range`, as ``epipolar depth``).
    pixels : bool
        Depth: ``disparity`` holds the user's range in pixels.
    default_m : (float, float)
        Depth: the bound of the coarse pass when no range is given.
    rectified : bool
        The images are already rectified for this rig.
    color : bool
        Depth: match in colour (as ``epipolar depth`` does by default) or in grey.
    voxel_m : float, optional
        Depth, ``save=all``: thin ``cloud.ply`` to one point per voxel.
    save : SaveMode
    n_sectors : int
    rows : (float, float)
        The band of rows for the sector distances, fractions of the height from the top.
    percentile : float
        The low percentile that is a sector's distance.
    health : HealthOptions
    health_every : int
        Check the calibration every this many frames (frame 0, n, 2n, ...); 0: never.
    track : TrackOptions, optional
        Track: the object and the filter.
    segment_frames : int
        Track: frames per segment, each tracked from a fresh filter; 0: the whole recording.
    fps : float, optional
        Frame rate for ``time_s`` (frame i is at i / fps); default the recording's own times
        (:mod:`epipolar.sources.times`: a video's time stamps, a ``times.txt``, the file names, ...).
    """

    job: BatchJob
    rig_path: str
    rig_sha1: str
    rig_name: str = ""
    disparity: DisparityOptions | None = None
    near_m: float | None = None
    far_m: float | None = None
    pixels: bool = False
    default_m: tuple[float, float] = (0.5, 20.0)
    rectified: bool = False
    color: bool = True
    voxel_m: float | None = None
    save: SaveMode = SaveMode.DEPTH
    n_sectors: int = 9
    rows: tuple[float, float] = (0.0, 1.0)
    percentile: float = 5.0
    health: HealthOptions = field(default_factory=HealthOptions)
    health_every: int = 1
    track: TrackOptions | None = None
    segment_frames: int = 0
    fps: float | None = None

    def __post_init__(self) -> None:
        for name, kind in (("job", BatchJob), ("save", SaveMode)):
            try:
                object.__setattr__(self, name, kind(getattr(self, name)))
            except ValueError:
                raise InputError(f"{name}: expected one of {', '.join(k.value for k in kind)}, got "
                                 f"{getattr(self, name)!r}") from None
        check_int(self.health_every, "health_every", low=0, what="a whole number of frames (0: never)")
        check_int(self.segment_frames, "segment_frames", low=0, what="a whole number of frames (0: whole recording)")
        if self.job is BatchJob.DEPTH and self.disparity is None:
            object.__setattr__(self, "disparity", DisparityOptions.preset())
        if self.job is BatchJob.TRACK and self.track is None:
            object.__setattr__(self, "track", TrackOptions())
        if self.fps is not None and not (math.isfinite(self.fps) and self.fps > 0):
            raise InputError(f"fps: expected a positive frame rate, got {self.fps!r}")

    @property
    def key(self) -> str:
        """A digest of the rig and of every option that changes a row or a file (not of the workers)."""
        def plain(value):
            if dataclasses.is_dataclass(value):
                return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
            if isinstance(value, enum.Enum):
                return value.value
            if isinstance(value, (tuple, list)):
                return [plain(v) for v in value]
            return value

        fields = {k: v for k, v in plain(self).items() if k not in ("rig_path", "rig_name")}
        return hashlib.sha1(json.dumps(fields, sort_keys=True, default=str).encode()).hexdigest()[:16]

    def fps_for(self, video_fps: float | None) -> float:
        """The frame rate ``time_s`` uses: the given one, else the video's, else :data:`DEFAULT_FPS`."""
        return float(self.fps or video_fps or DEFAULT_FPS)

    def checks(self, index: int) -> bool:
        """Whether frame ``index`` gets a health check."""
        return self.health_every > 0 and index % self.health_every == 0


def frame_folder(folder: str | os.PathLike, index: int) -> Path:
    """Where pair ``index`` of a recording writes its own files: ``FOLDER/frames/000017``."""
    return Path(folder) / "frames" / f"{int(index):06d}"


def outputs_exist(spec: BatchSpec, folder: str | os.PathLike, index: int) -> bool:
    """Whether pair ``index``'s own files are there (its last written file: ``summary.json`` or ``depth.png``)."""
    if spec.job is not BatchJob.DEPTH or spec.save is SaveMode.NONE:
        return True
    last = "summary.json" if spec.save is SaveMode.ALL else "depth.png"
    return (frame_folder(folder, index) / last).is_file()


class _Engines:
    """What one worker thread builds once per spec: the rig, the depth engine."""

    def __init__(self, spec: BatchSpec) -> None:
        from epipolar.io.rig_file import open_rig

        try:
            data = Path(spec.rig_path).read_bytes()
        except OSError as exc:
            raise InputError(f"rig file {spec.rig_path!r}: this worker cannot read it ({exc.strerror or exc}); on a "
                             "cluster, every worker must see the rig file and the recording at the same paths") from None
        if hashlib.sha1(data).hexdigest() != spec.rig_sha1:
            raise InputError(f"rig file {spec.rig_path!r} changed since the batch started (or this worker sees "
                             "another file at that path)")
        self.setup = dataclasses.replace(open_rig(spec.rig_path), source=spec.rig_name or spec.rig_path)
        self.depth: StereoDepth | None = None
        self.range: RangeChoice | None = None
        if spec.job is BatchJob.DEPTH:
            settings = DepthSettings(disparity=spec.disparity or DisparityOptions.preset(), near_m=spec.near_m,
                                     far_m=spec.far_m, pixels=spec.pixels, default_m=spec.default_m)
            self.depth, self.range = settings.engine(self.setup)


_LOCAL = threading.local()


def _engines(spec: BatchSpec) -> _Engines:
    cache = getattr(_LOCAL, "engines", None)
    if cache is None or cache[0] != (spec.key, spec.rig_path):
        cache = ((spec.key, spec.rig_path), _Engines(spec))
        _LOCAL.engines = cache
    return cache[1]


def _health(engines: _Engines, spec: BatchSpec, left: np.ndarray, right: np.ndarray) -> dict:
    status, result = check_pair(engines.setup, left, right, options=spec.health)
    return {"health_state": status.status, "vertical_px": status.vertical_px, "vertical_worst_px": status.worst_px,
            "vertical_signed_px": status.signed_px, "matches": status.n_matches,
            "matched_features": result.n_matches}


def _grey(image: np.ndarray) -> np.ndarray:
    import cv2

    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image


def _depth(engines: _Engines, spec: BatchSpec, ref: PairRef, left: np.ndarray, right: np.ndarray,
           folder: str) -> dict:
    from epipolar.depth.sectors import sector_distances

    engine = engines.depth
    if engine is None or engines.range is None:  # pragma: no cover - built for every depth spec
        raise InputError("the depth engine was not built for this batch")
    if not spec.color:
        left, right = _grey(left), _grey(right)
    frame = engine(left, right, rectified=spec.rectified)
    sectors = sector_distances(frame, sigma_fn=engine.sigma_at, n_sectors=spec.n_sectors,
                               percentile=spec.percentile, rows=spec.rows)
    if spec.save is SaveMode.ALL:
        from epipolar.io.depth_outputs import write_depth_outputs

        choice = engines.range
        write_depth_outputs(frame_folder(folder, ref.index), frame, engine, near_m=choice.near_m, far_m=choice.far_m,
                            voxel_m=spec.voxel_m, rig_name=spec.rig_name or spec.rig_path, range_from=choice.source)
    elif spec.save is SaveMode.DEPTH:
        from epipolar.io.depth_files import write_depth_png

        write_depth_png(frame_folder(folder, ref.index) / "depth.png", frame.depth_m)
    z = frame.depth_m[np.isfinite(frame.depth_m)]
    known = [s for s in sectors if s.known]
    nearest = min(known, key=lambda s: s.distance_m) if known else None
    row = {"measured_fraction": frame.disparity.measured_fraction,
           "filled_fraction": float(frame.disparity.filled.mean()),
           "depth_median_m": float(np.median(z)) if z.size else None,
           "nearest_m": nearest.distance_m if nearest else None,
           "nearest_sigma_m": nearest.sigma_m if nearest else None,
           "nearest_sector": nearest.index if nearest else None}
    for s in sectors:
        row.update({f"sector{s.index}_m": s.distance_m, f"sector{s.index}_sigma_m": s.sigma_m,
                    f"sector{s.index}_measured_fraction": s.valid_fraction})
    return row


def _track(point) -> dict:
    x, y, z = (float(v) for v in point.position_m)
    return {"track_state": point.state.value, "x_m": x, "y_m": y, "z_m": z, "sigma_m": point.sigma_m,
            "epipolar_px": point.epipolar_px, "track_detail": point.detail}


def _reason(exc: BaseException) -> str:
    text = str(exc) if isinstance(exc, EpipolarError) else f"{type(exc).__name__}: {exc}"
    return " ".join(text.split()) or type(exc).__name__


def _time_s(ref: PairRef, pair, spec: BatchSpec, fps: float) -> float:
    """A pair's ``time_s``: ``--fps``'s, else the recording's (its times, a video frame's stamp), else i / fps."""
    if spec.fps is not None:
        return ref.index / spec.fps
    if ref.time_s is not None:
        return ref.time_s
    recorded = getattr(pair, "recording_s", None)
    return float(recorded) if recorded is not None else ref.index / fps


def run_chunk(chunk: PairChunk, spec: BatchSpec, folder: str, fps: float) -> list[dict]:
    """Do the job to every pair of a chunk; one row (plain values) per pair, in order.

    The task a worker runs. It reads the pairs itself, writes each pair's files under
    ``folder/frames/``, and never raises for one pair: a pair that fails comes back as a row
    with ``status`` ``failed`` and its ``reason``. A spec the worker cannot set up (the
    rig file unreadable or changed) fails every pair of the chunk the same way.

    Parameters
    ----------
    chunk : PairChunk
        For ``track``, one whole segment, in order.
    spec : BatchSpec
    folder : str
        The recording's output folder.
    fps : float
        Frame rate for ``time_s`` where the pair has no time of its own (``PairRef.time_s``, a
        video frame's time stamp) or ``spec.fps`` is given: frame i is at i / fps.

    Returns
    -------
    list of dict
        Keys: the columns of ``frames.csv`` that the job fills (not ``key``, ``rig_state``).
    """
    import cv2

    cv2.setNumThreads(1)  # the workers are the parallelism (see epipolar.apps.batch_exec)
    rows = []
    try:
        engines = _engines(spec)
    except EpipolarError as exc:
        return [{"frame": ref.index, "time_s": _time_s(ref, None, spec, fps), "status": "failed", "reason": _reason(exc),
                 "left": ref.names[0], "right": ref.names[1]} for ref in chunk.refs]
    tracker = None
    if spec.job is BatchJob.TRACK:
        from epipolar.tracking.tracker import Tracker

        tracker = Tracker(engines.setup, spec.track or TrackOptions())
    t_read = time.perf_counter()
    for ref, pair in chunk.read(color=True):
        time_s = _time_s(ref, pair, spec, fps)
        row: dict = {"frame": ref.index, "time_s": time_s, "left": ref.names[0], "right": ref.names[1]}
        if spec.job is BatchJob.TRACK:
            row["track_segment"] = ref.index // spec.segment_frames if spec.segment_frames else 0
        try:
            if isinstance(pair, BaseException):
                raise pair
            if spec.job is BatchJob.DEPTH:
                row.update(_depth(engines, spec, ref, pair.left, pair.right, folder))
            elif tracker is not None:
                row.update(_track(tracker.update(pair.left, pair.right, time_s)))
            if spec.job is BatchJob.CHECK or spec.checks(ref.index):
                row.update(_health(engines, spec, pair.left, pair.right))
            row["status"] = "ok"
        except Exception as exc:  # one bad pair must not end a batch of hours: record it, go on
            if not isinstance(exc, EpipolarError):
                log.warning("pair %d (%s) failed", ref.index, ref.names[0], exc_info=True)
            row = {k: row[k] for k in ("frame", "time_s", "left", "right", "track_segment") if k in row}
            row.update(status="failed", reason=_reason(exc))
        now = time.perf_counter()
        row["compute_s"] = now - t_read
        t_read = now
        rows.append(row)
    return rows
