"""``epipolar batch``: depth, health and tracking over every pair of whole recordings, in parallel.

:func:`run_batch` plans the work of one or more recordings
(:class:`~epipolar.sources.recording.Recording`), hands it out in small chunks to an
executor (:mod:`epipolar.apps.batch_exec`: local worker processes, or a Dask cluster) that
runs :func:`~epipolar.apps.batch_jobs.run_chunk` on each, and writes, per recording, into
its output folder:

- ``frames.csv``: one row per pair (:mod:`epipolar.io.frames_table`);
- ``frames/NNNNNN/``: each pair's own files (depth: as ``epipolar depth`` writes them, or
  ``depth.png`` only, or none);
- ``timeline.html``: vertical error, measured fraction and nearest obstacle over time, the
  moments where the rig's health changed marked (:mod:`epipolar.report.timeline`);
- ``batch.json``: what made the folder, and how it went.

**Memory** stays bounded whatever the recording's length: the plan is made lazily, a
bounded number of chunks is in flight, rows wait in blocks of 256 frames until their block
is complete and written, and ``frames.csv`` is streamed from the blocks at the end.

**Resuming**: a pair whose row says ``ok``, whose key (a digest of the rig, of every option
that changes a result, and of the pair's files: their sizes and change times) is this
run's, and whose own last file exists, is not computed again. An interrupted batch keeps
every complete block and the rows of the others at the last checkpoint (and at a Ctrl-C);
run the same command again and it continues. Failed pairs are tried again.

**Tracking** is sequential, so its tasks are whole segments (the whole recording by
default): recordings are tracked in parallel, and one recording is split only when asked
(``segment_frames``), each segment's filter starting afresh. A segment with any pair to
compute is computed whole.
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import re
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from epipolar.apps.batch_exec import BatchExecutor, LocalExecutor
from epipolar.apps.batch_jobs import BatchJob, BatchSpec, outputs_exist, run_chunk
from epipolar.calibration.health_timeline import DEFAULT_CONFIRM, HealthChange, HealthTimeline
from epipolar.core.checks import check_int, check_real
from epipolar.core.clock import utc_ms
from epipolar.core.errors import EpipolarError, InputError
from epipolar.io.frames_table import (
    BLOCK_FRAMES,
    MANIFEST_NAME,
    TABLE_NAME,
    RowBlocks,
    format_cell,
    frames_columns,
    read_manifest,
    write_frames_table,
    write_manifest,
)
from epipolar.sources.recording import Recording, RecordingKind

__all__ = [
    "BatchProgress", "BatchResult", "check_output_folder", "check_output_folder_list", "EXIT_FRAMES_FAILED",
    "recording_folder_names", "RecordingResult", "run_batch",
]


log = logging.getLogger(__name__)

#: Exit code of ``epipolar batch`` when some pairs failed (the table says which and why).
EXIT_FRAMES_FAILED = 3

_CHUNK_FILES, _CHUNK_VIDEO = 4, 16  # pairs per task at most: image files, videos (one seek per chunk)

_FAILURES_KEPT = 20


@dataclass(frozen=True, kw_only=True)
class BatchProgress:
    """Where a batch stands, for a progress bar (given to ``on_progress`` after each chunk).

    Attributes
    ----------
    recording : str
        The recording whose chunk just finished.
    done, total : int
        Pairs settled (computed, failed or skipped) and pairs planned, over all recordings.
    computed, skipped, failed : int
        So far in this run; ``computed`` includes the failed ones.
    frames_per_s : float
        Pairs computed per second of wall time since the first task was handed out.
    workers : int
        Workers taking tasks.
    """

    recording: str
    done: int
    total: int
    computed: int
    skipped: int
    failed: int
    frames_per_s: float
    workers: int


@dataclass(frozen=True, kw_only=True)
class RecordingResult:
    """One recording's batch.

    Attributes
    ----------
    name : str
    folder : Path
    table : Path or None
        ``frames.csv`` (None when the batch was interrupted before it was written).
    timeline : Path or None
    time_from : str
        Where ``time_s`` comes from, in words (:mod:`epipolar.sources.times`).
    unpaired : str
        A ROS bag's frames that found no partner, in words ('' when none).
    rows : int
        Pairs in the table.
    computed, skipped : int
        Pairs computed in this run, and found done by an earlier one.
    failed : int
        Pairs of the table whose row says ``failed``.
    failures : tuple of (int, str)
        The first few failed pairs and why.
    changes : tuple of HealthChange
        When the rig's health changed (confirmed over ``confirm`` checks).
    """

    name: str
    folder: Path
    table: Path | None
    timeline: Path | None
    time_from: str
    unpaired: str
    rows: int
    computed: int
    skipped: int
    failed: int
    failures: tuple[tuple[int, str], ...]
    changes: tuple[HealthChange, ...]


@dataclass(frozen=True, kw_only=True)
class BatchResult:
    """A whole batch.

    Attributes
    ----------
    recordings : tuple of RecordingResult
    elapsed_s : float
    frames_per_s : float
        Pairs computed per second of wall time.
    workers : int
        The most workers seen taking tasks.
    executor : str
        Where the tasks ran.
    """

    recordings: tuple[RecordingResult, ...]
    elapsed_s: float
    frames_per_s: float
    workers: int
    executor: str

    @property
    def computed(self) -> int:
        return sum(r.computed for r in self.recordings)

    @property
    def skipped(self) -> int:
        return sum(r.skipped for r in self.recordings)

    @property
    def failed(self) -> int:
        return sum(r.failed for r in self.recordings)


def _slug(text: str) -> str:
    s = re.sub(r"[^A-Za-z0-9._-]+", "-", text).strip("-.")
    return s[:60] or "recording"


def recording_folder_names(recordings: Sequence[Recording]) -> list[str]:
    """A distinct output subfolder name for each recording of a list (from its folder or video name)."""
    names = []
    for rec in recordings:
        if rec.kind is RecordingKind.BAG:
            base = Path(rec.inputs[0]).stem
        elif rec.kind is RecordingKind.FILES:
            folders = [Path(p) for p in rec.inputs]
            common = Path(*_common_parts(folders)) if folders else Path("recording")
            base = common.name if len(folders) > 1 else folders[0].name if folders else "recording"
        else:
            base = Path(rec.videos[0]).stem if len(rec.videos) == 1 else Path(
                *_common_parts([Path(v).parent for v in rec.videos])).name or Path(rec.videos[0]).stem
        names.append(_slug(base))
    out: list[str] = []
    seen: dict[str, int] = {}
    for n in names:
        seen[n] = seen.get(n, 0) + 1
        out.append(n if names.count(n) == 1 else f"{n}-{seen[n]}")
    return out


def _common_parts(paths: Sequence[Path]) -> list[str]:
    parts = [p.resolve().parts for p in paths]
    common = []
    for items in zip(*parts):
        if len(set(items)) != 1:
            break
        common.append(items[0])
    return common or ["recording"]


def check_output_folder(folder: str | Path, recording: Recording, job: BatchJob) -> Path:
    """Refuse an output folder that would touch an input or a folder that is not a batch's.

    Raises
    ------
    InputError
        The folder is a link or a file; it is an input folder, lies inside one, or holds an
        input; it is not empty and holds no ``batch.json``; or it holds a batch of another
        job.
    """
    p = Path(folder)
    if p.is_symlink():
        raise InputError(f"output folder {str(p)!r} is a link: give a real folder (a link may lead to anything)")
    if p.exists() and not p.is_dir():
        raise InputError(f"output folder {str(p)!r} is a file, not a folder")
    out = p.resolve()
    for inp in recording.inputs:
        r = Path(inp).resolve()
        if r == out:
            raise InputError(f"output folder {str(p)!r} is an input of the batch ({recording.name}); give another folder")
        if r in out.parents:
            raise InputError(f"output folder {str(p)!r} lies inside the input folder {str(inp)!r}; give a folder "
                             "outside the recording")
        if out in r.parents:
            raise InputError(f"output folder {str(p)!r} holds the input {str(inp)!r}; give a folder outside the "
                             "recording")
    if p.is_dir():
        manifest = read_manifest(p / MANIFEST_NAME)
        if manifest is None:
            if any(p.iterdir()):
                raise InputError(f"output folder {str(p)!r} is not empty and no batch wrote it (it has no "
                                 f"{MANIFEST_NAME}): give an empty or new folder, or the folder of an earlier batch "
                                 "to continue it")
        elif manifest.get("job") != job.value:
            what = "a list of recordings" if manifest.get("job") == "list" else f"a 'batch {manifest.get('job')}' run"
            raise InputError(f"output folder {str(p)!r} holds {what}; give another folder for 'batch {job.value}'")
    return p


def _threshold_px(spec: BatchSpec) -> float | None:
    """The health threshold in rectified pixels, for the timeline (an angle is converted with the
    rig's rectified focal length; None when the rig file cannot be read here)."""
    if spec.health.threshold_px is not None:
        return float(spec.health.threshold_px)
    from epipolar.calibration.health import offset_focal_px
    from epipolar.io.rig_file import open_rig

    try:
        rect = open_rig(spec.rig_path).rectification
    except EpipolarError:
        return None
    return spec.health.threshold_for(offset_focal_px(rect))


class _Run:
    """One recording's plan, blocks in progress and counts."""

    def __init__(self, rec: Recording, folder: Path, spec: BatchSpec, *, n: int, chunk_frames: int | None,
                 confirm: int, timeline: bool) -> None:
        self.rec, self.folder, self.spec, self.n = rec, folder, spec, n
        self.columns = frames_columns(spec.job.value, n_sectors=spec.n_sectors)
        self.blocks = RowBlocks(folder / ".batch" / "rows", self.columns)
        self.fps = spec.fps_for(rec.fps)
        self.times = rec.times_for(spec.fps)
        self.chunk = chunk_frames
        self.confirm, self.timeline = confirm, timeline
        self.pending: dict[int, dict] = {}  # block -> {"rows": {frame: cells}, "left": n, "dirty": bool}
        self.computed = self.skipped = self.failed_now = 0
        self.inflight = 0
        self.planned = False
        self.result: RecordingResult | None = None
        self.started = utc_ms()
        self.threshold_px = _threshold_px(spec)

    def time_of(self, frame: int) -> float:
        """Pair ``frame``'s time, seconds from the first pair (``frame / fps`` for a video's own)."""
        t = self.times.at(frame)
        return frame / self.fps if t is None else t

    def key(self, frame: int) -> str:
        return hashlib.sha1(f"{self.spec.key}|{self.rec.stamp(frame)}".encode()).hexdigest()[:16]

    def _register(self, frame: int) -> None:
        block = frame // BLOCK_FRAMES
        if block not in self.pending:
            self.pending[block] = {"rows": self.blocks.load(block), "left": 0, "dirty": False}
        self.pending[block]["left"] += 1

    def _done(self, frame: int, row: dict | None, key: str | None) -> bool:
        return (row is not None and row.get("status") == "ok" and row.get("key") == key
                and outputs_exist(self.spec, self.folder, frame))

    def plan(self) -> Iterator[tuple[list[int], list[str]]]:
        """``(frames, keys)`` of each task, lazily, registering their frames with their blocks."""
        cached: tuple[int, dict] = (-1, {})

        def stored(frame: int) -> dict | None:
            nonlocal cached
            block = frame // BLOCK_FRAMES
            if cached[0] != block:
                cached = (block, self.blocks.load(block))
            return cached[1].get(frame)

        if self.spec.job is BatchJob.TRACK:
            size = self.spec.segment_frames or self.n
            for start in range(0, self.n, max(size, 1)):
                segment = list(range(start, min(start + size, self.n)))
                segment_keys = [self.key(f) for f in segment]
                if all(self._done(f, stored(f), k) for f, k in zip(segment, segment_keys)):
                    self.skipped += len(segment)
                    continue
                for f in segment:
                    self._register(f)
                yield segment, segment_keys
            return
        limit = self.chunk or (_CHUNK_FILES if self.rec.kind is RecordingKind.FILES else _CHUNK_VIDEO)
        frames: list[int] = []
        keys: list[str] = []
        for f in range(self.n):
            k = self.key(f)
            if self._done(f, stored(f), k):
                self.skipped += 1
                continue
            if frames and (len(frames) >= limit or f != frames[-1] + 1 and self.rec.kind is not RecordingKind.FILES):
                yield frames, keys
                frames, keys = [], []
            self._register(f)
            frames.append(f)
            keys.append(k)
        if frames:
            yield frames, keys

    def accept(self, rows: list[dict], keys: dict[int, str]) -> None:
        for row in rows:
            frame = int(row["frame"])
            cells = {c: format_cell(row.get(c)) for c in self.columns}
            cells["key"] = keys.get(frame, "")
            block = frame // BLOCK_FRAMES
            entry = self.pending.get(block)
            if entry is None:  # pragma: no cover - every frame handed out was registered
                continue
            entry["rows"][frame] = cells
            entry["left"] -= 1
            entry["dirty"] = True
            self.computed += 1
            self.failed_now += row.get("status") != "ok"
            if entry["left"] <= 0:
                self.blocks.save(block, entry["rows"])
                del self.pending[block]

    def checkpoint(self) -> None:
        for block, entry in self.pending.items():
            if entry["dirty"]:
                self.blocks.save(block, entry["rows"])
                entry["dirty"] = False

    def manifest(self, state: str, executor: str, **extra) -> None:
        write_manifest(self.folder / MANIFEST_NAME, {
            "job": self.spec.job.value, "state": state, "started": self.started.isoformat(),
            "recording": {"name": self.rec.name, "kind": self.rec.kind.value, "pairs": self.rec.n_pairs,
                          "fps": self.rec.fps},
            "frames_planned": self.n, "fps_for_time_s": self.fps, "time_from": self.times.source,
            "time_origin_unix_s": self.times.origin_unix_s, "rig": self.spec.rig_name or self.spec.rig_path,
            "rig_sha1": self.spec.rig_sha1, "spec_key": self.spec.key, "executor": executor,
            "confirm": self.confirm, "threshold_px": self.threshold_px,
            "threshold_deg": None if self.spec.health.threshold_px is not None else self.spec.health.threshold_deg,
            "options": _plain_spec(self.spec), **self._bag_fields(), **extra})

    def _bag_fields(self) -> dict:
        bag = self.rec.bag
        if bag is None:
            return {}
        return {"bag": {"path": bag.path, "left_topic": bag.left_topic, "right_topic": bag.right_topic,
                        "stamp_tolerance_s": bag.tolerance_s, "pairs": len(bag),
                        "unpaired_left": int(bag.unpaired_left_ns.size), "unpaired_right": int(bag.unpaired_right_ns.size),
                        "unpaired_left_stamps_ns": bag.unpaired_left_ns[:_FAILURES_KEPT].tolist(),
                        "unpaired_right_stamps_ns": bag.unpaired_right_ns[:_FAILURES_KEPT].tolist()}}

    def finish(self, executor: str) -> RecordingResult:
        timeline = HealthTimeline(confirm=self.confirm)
        failures: list[tuple[int, str]] = []
        counts = {"rows": 0, "failed": 0}

        def rows() -> Iterator[dict]:
            for row in self.blocks.rows(self.n):
                frame = int(row["frame"])
                t = self.times.at(frame)  # the recording's, even for rows of an earlier run
                if t is None:
                    t = float(row["time_s"]) if row.get("time_s") else frame / self.fps
                row = dict(row, time_s=format_cell(t))
                row["rig_state"] = timeline.update(frame, t, row.get("health_state") or None).value
                counts["rows"] += 1
                if row.get("status") != "ok":
                    counts["failed"] += 1
                    if len(failures) < _FAILURES_KEPT:
                        failures.append((frame, row.get("reason", "")))
                yield row

        table = self.folder / TABLE_NAME
        write_frames_table(table, self.columns, rows())
        page = None
        if self.timeline:
            from epipolar.report.timeline import write_timeline

            page = write_timeline(self.folder / "timeline.html", table, confirm=self.confirm,
                                  title=f"Timeline: {self.rec.name}", threshold_px=self.threshold_px)
        changes = tuple(timeline.changes)
        self.result = RecordingResult(name=self.rec.name, folder=self.folder, table=table, timeline=page,
                                      time_from=self.times.source,
                                      unpaired=self.rec.bag.unpaired_summary() if self.rec.bag is not None else "",
                                      rows=counts["rows"], computed=self.computed, skipped=self.skipped,
                                      failed=counts["failed"], failures=tuple(failures), changes=changes)
        state = "complete" if counts["failed"] == 0 else "complete-with-failures"
        self.manifest(state, executor, finished=utc_ms().isoformat(), rows=counts["rows"], computed=self.computed,
                      skipped=self.skipped, failed=counts["failed"],
                      health_changes=[{"frame": c.frame, "time_s": c.time_s, "confirmed_frame": c.confirmed_frame,
                                       "before": c.before.value, "after": c.after.value} for c in changes])
        return self.result


def _plain_spec(spec: BatchSpec) -> dict:
    import dataclasses
    import enum

    def plain(value):
        if dataclasses.is_dataclass(value):
            return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
        if isinstance(value, enum.Enum):
            return value.value
        if isinstance(value, tuple):
            return [plain(v) for v in value]
        return value

    return plain(spec)


def run_batch(recordings: Sequence[Recording], spec: BatchSpec, out: str | Path, *,
              executor: BatchExecutor | None = None, folder_names: Sequence[str] | None = None,
              max_frames: int | None = None, chunk_frames: int | None = None, confirm: int = DEFAULT_CONFIRM,
              timeline: bool = True, max_in_flight: int | None = None, checkpoint_s: float = 30.0,
              on_progress: Callable[[BatchProgress], None] | None = None) -> BatchResult:
    """Run a job over every pair of one or more recordings (see the module).

    Parameters
    ----------
    recordings : sequence of Recording
        From :func:`~epipolar.sources.recording.open_recording`.
    spec : BatchSpec
        The job and its options.
    out : path
        The output folder. One recording writes into it; several write into a subfolder
        each (``folder_names``, default :func:`recording_folder_names`).
    executor : BatchExecutor, optional
        Where tasks run; default local worker processes, one per core (closed at the end).
    max_frames : int, optional
        Only the first this many pairs of each recording (the rest in a later run).
    chunk_frames : int, optional
        Pairs per task (depth, check); default 4 for image files, 16 for videos.
    confirm : int
        Health checks in a row that must agree before the rig's state changes.
    timeline : bool
        Write ``timeline.html`` per recording.
    max_in_flight : int, optional
        Tasks handed out at once; default twice the workers, plus one.
    checkpoint_s : float
        Seconds between saves of the blocks in progress.
    on_progress : callable, optional
        Called with a :class:`BatchProgress` after each task.

    Returns
    -------
    BatchResult

    Raises
    ------
    InputError
        Bad arguments; an output folder that is an input, a link, a file, not a batch's,
        or a batch of another job (:func:`check_output_folder`); all before any work.
    """
    recordings = list(recordings)
    if not recordings or not all(isinstance(r, Recording) for r in recordings):
        raise InputError("recordings: expected one or more Recording (open_recording)")
    if not isinstance(spec, BatchSpec):
        raise InputError(f"spec: expected a BatchSpec, got {type(spec).__name__}")
    if max_frames is not None:
        max_frames = check_int(max_frames, "max_frames", low=1, what="a positive number of pairs")
    if chunk_frames is not None:
        chunk_frames = check_int(chunk_frames, "chunk_frames", low=1, high=10_000, what="a number of pairs per task")
    confirm = check_int(confirm, "confirm", low=1, high=10_000, what="a number of checks")
    checkpoint_s = check_real(checkpoint_s, "checkpoint_s", low=0.0, low_open=True)
    out = Path(out)
    if len(recordings) == 1:
        folders = [out]
    else:
        names = list(folder_names) if folder_names is not None else recording_folder_names(recordings)
        if len(names) != len(recordings) or len(set(names)) != len(names):
            raise InputError("folder_names: expected one distinct name per recording")
        folders = [out / n for n in names]
        check_output_folder_list(out, recordings)
    for rec, folder in zip(recordings, folders, strict=True):
        check_output_folder(folder, rec, spec.job)
    if len(recordings) > 1:
        write_manifest(out / MANIFEST_NAME, {"job": "list", "batch_job": spec.job.value, "recordings": [
            {"name": r.name, "folder": f.name, "pairs": r.n_pairs} for r, f in zip(recordings, folders, strict=True)]})
    runs = [_Run(rec, folder, spec, n=min(rec.n_pairs, max_frames or rec.n_pairs), chunk_frames=chunk_frames,
                 confirm=confirm, timeline=timeline) for rec, folder in zip(recordings, folders, strict=True)]
    own = executor is None
    executor = LocalExecutor() if executor is None else executor
    try:
        return _execute(runs, spec, executor, max_in_flight=max_in_flight, checkpoint_s=checkpoint_s,
                        on_progress=on_progress)
    finally:
        if own:
            executor.close()


def check_output_folder_list(out: Path, recordings: Sequence[Recording]) -> None:
    """The top folder of several recordings: not a link or a file, not an input, empty or a list's."""
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise InputError(f"output folder {str(out)!r} is {'a link' if out.is_symlink() else 'a file'}: give a folder")
    for rec in recordings:
        for inp in rec.inputs:
            r, o = Path(inp).resolve(), out.resolve()
            if r == o or r in o.parents:
                raise InputError(f"output folder {str(out)!r} is (or lies inside) the input {str(inp)!r}")
    if out.is_dir():
        manifest = read_manifest(out / MANIFEST_NAME)
        if manifest is None and any(out.iterdir()):
            raise InputError(f"output folder {str(out)!r} is not empty and no batch wrote it (it has no "
                             f"{MANIFEST_NAME}): give an empty or new folder")
        if manifest is not None and manifest.get("job") != "list":
            raise InputError(f"output folder {str(out)!r} holds the batch of one recording; give another folder for "
                             "a list of recordings")


def _execute(runs: list[_Run], spec: BatchSpec, executor: BatchExecutor, *, max_in_flight: int | None,
             checkpoint_s: float, on_progress: Callable[[BatchProgress], None] | None) -> BatchResult:
    def plans() -> Iterator[tuple[_Run, list[int], list[str]]]:
        for run in runs:
            run.manifest("running", executor.description)
            for frames, keys in run.plan():
                yield run, frames, keys
            run.planned = True
            if run.inflight == 0:
                run.finish(executor.description)

    total = sum(r.n for r in runs)
    n_workers = executor.workers()
    most_workers = n_workers
    limit = max_in_flight or 2 * max(n_workers, 1) + 1
    inflight: dict = {}
    source = plans()
    t0 = time.perf_counter()
    last_checkpoint = last_workers = t0
    exhausted = False
    interrupted = True
    try:
        while True:
            while not exhausted and len(inflight) < limit:
                item = next(source, None)
                if item is None:
                    exhausted = True
                    break
                run, frames, keys = item
                future = executor.submit(run_chunk, run.rec.chunk(frames), spec, str(run.folder), run.fps)
                inflight[future] = (run, frames, dict(zip(frames, keys, strict=True)))
                run.inflight += 1
            if not inflight:
                if exhausted:
                    break
                continue
            done, _ = executor.wait(list(inflight), timeout_s=max(1.0, min(checkpoint_s, 5.0)))
            for future in done:
                run, frames, keys = inflight.pop(future)
                run.inflight -= 1
                try:
                    rows = executor.result(future)
                except Exception as exc:  # the worker died or the task could not run: the pairs failed
                    reason = f"the worker failed: {type(exc).__name__}: {' '.join(str(exc).split())}"[:500]
                    rows = [{"frame": f, "time_s": run.time_of(f), "status": "failed", "reason": reason,
                             "left": run.rec.ref(f).names[0], "right": run.rec.ref(f).names[1]} for f in frames]
                run.accept(rows, keys)
                if run.planned and run.inflight == 0 and run.result is None:
                    run.finish(executor.description)
            now = time.perf_counter()
            if now - last_checkpoint >= checkpoint_s:
                for run in runs:
                    run.checkpoint()
                last_checkpoint = now
            if now - last_workers >= 2.0:
                n_workers, last_workers = executor.workers(), now
                most_workers = max(most_workers, n_workers)
            if on_progress is not None and done:
                computed = sum(r.computed for r in runs)
                on_progress(BatchProgress(
                    recording=run.rec.name,
                    done=computed + sum(r.skipped for r in runs), total=total, computed=computed,
                    skipped=sum(r.skipped for r in runs), failed=sum(r.failed_now for r in runs),
                    frames_per_s=computed / max(now - t0, 1e-9), workers=n_workers))
        interrupted = False
    finally:
        if interrupted:
            executor.cancel(list(inflight))
            for run in runs:
                with contextlib.suppress(Exception):
                    run.checkpoint()
                    if run.result is None:
                        run.manifest("interrupted", executor.description, computed=run.computed,
                                     skipped=run.skipped)
    elapsed = time.perf_counter() - t0
    results = tuple(r.result for r in runs if r.result is not None)
    computed = sum(r.computed for r in results)
    return BatchResult(recordings=results, elapsed_s=elapsed, frames_per_s=computed / max(elapsed, 1e-9),
                       workers=most_workers, executor=executor.description)
