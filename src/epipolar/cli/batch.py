"""``epipolar batch depth|check|track``: a job over every pair of whole recordings, in parallel."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import click

from epipolar.apps.batch import EXIT_FRAMES_FAILED, BatchProgress, BatchResult, run_batch
from epipolar.apps.batch_exec import SCHEDULER_ENV, open_executor
from epipolar.apps.batch_jobs import BatchJob, BatchSpec, SaveMode
from epipolar.apps.run_options import parse_period, parse_rows
from epipolar.calibration.health import DEFAULT_THRESHOLD_DEG, HealthOptions
from epipolar.calibration.health_timeline import DEFAULT_CONFIRM
from epipolar.cli._common import ParsedType, err_console
from epipolar.cli._options import (
    F,
    apply,
    depth_settings,
    disparity_options,
    pair_image_options,
    range_options,
    track_options,
    tracker_options,
)
from epipolar.cli._vocabulary import QUIET, Command, output_option, pair_sources, stereo_inputs
from epipolar.cli.check import THRESHOLD
from epipolar.core.errors import InputError
from epipolar.io.rig_file import open_rig
from epipolar.sources.bags import DEFAULT_STAMP_TOLERANCE_S
from epipolar.sources.recording import Recording, open_bag_recording, open_recording, read_recording_list

ROWS = ParsedType("TOP..BOTTOM", parse_rows)
PERIOD = ParsedType("TIME", parse_period)


def _common(f: F) -> F:
    """The options every batch job takes: the rig, the recordings, the output, the workers, the health check."""
    options = [
        click.option("--rig", "rig_path", type=click.Path(dir_okay=False), required=True,
                     help="Rig file (rig.json) from 'epipolar calibrate-stereo' or 'epipolar import-rig'."),
        stereo_inputs(sbs_help="The one source is side by side (images or a video; left view in the left half)."),
        click.option("--bag", "bag_path", type=click.Path(), default=None,
                     help="A ROS 1 bag, a ROS 2 bag (folder or .db3) or an MCAP file: its two image topics, paired "
                          "by header stamp (needs epipolar[ros])."),
        click.option("--left-topic", metavar="TOPIC", default=None,
                     help="--bag: the left camera's image topic.  [default: the one image topic named *left*]"),
        click.option("--right-topic", metavar="TOPIC", default=None,
                     help="--bag: the right camera's image topic.  [default: the one image topic named *right*]"),
        click.option("--stamp-tolerance", "stamp_tolerance_s", type=PERIOD,
                     default=f"{1e3 * DEFAULT_STAMP_TOLERANCE_S:g}ms", show_default=True,
                     help="--bag: a left and a right frame are a pair when their header stamps are each other's "
                          "nearest and differ by at most this; the others are counted and reported unpaired."),
        click.option("--list", "list_path", type=click.Path(dir_okay=False), default=None,
                     help="A text file listing recordings, one per line: LEFT RIGHT, or one side-by-side SOURCE "
                          "(paths relative to the file), instead of LEFT RIGHT. Each gets a subfolder of OUT."),
        output_option("Output folder: frames.csv, timeline.html, batch.json, frames/ (created if missing; the "
                      "folder of an earlier batch is continued).", required=True, dir_okay=True, file_okay=False,
                      dest="out_dir"),
        click.option("--workers", type=click.IntRange(1, 1024), default=None,
                     help="Local worker processes.  [default: one per core]"),
        click.option("--scheduler", metavar="tcp://HOST:PORT", default=None,
                     help=f"Run on this Dask scheduler's workers instead (default: ${SCHEDULER_ENV} when set). "
                          "They must see the recording, the rig and OUT at the same paths."),
        click.option("--timeout", "timeout_s", type=click.FloatRange(0, None, min_open=True), default=10.0,
                     show_default=True, help="Seconds to wait for the Dask scheduler and a first worker."),
        click.option("--max-frames", type=click.IntRange(1, None), default=None,
                     help="Only the first N pairs of each recording (run again without it to do the rest)."),
        click.option("--chunk", "chunk_frames", type=click.IntRange(1, 10_000), default=None,
                     help="Pairs per task.  [default: 4 for image files, 16 for videos]"),
        click.option("--fps", type=click.FloatRange(0, None, min_open=True), default=None,
                     help="Frame rate: pair i is at time i/FPS s.  [default: the recording's own times: a video's "
                          "time stamps, a KITTI times.txt, times in the file names, the files' times; else 30]"),
        click.option("--threshold", "threshold", type=THRESHOLD, default=f"{DEFAULT_THRESHOLD_DEG:g}deg",
                     show_default=True,
                     help="Vertical error above which the rig is suspect: an angle (0.1deg, the same at every "
                          "image size) or rectified pixels (1px), as 'epipolar check'."),
        click.option("--confirm", type=click.IntRange(1, 10_000), default=DEFAULT_CONFIRM, show_default=True,
                     help="Health checks in a row that must agree before the rig's state changes."),
        click.option("--no-timeline", is_flag=True, help="Do not write timeline.html."),
        click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON on standard output."),
        QUIET,
    ]
    return apply(*options)(f)


def _health_every(f: F) -> F:
    """How often the jobs that are not a health check check the calibration."""
    return apply(
        click.option("--health-every", type=click.IntRange(1, None), default=10, show_default=True,
                     help="Check the calibration on every N-th pair (frames 0, N, 2N, ...)."),
        click.option("--no-health", is_flag=True, help="Do not check the calibration."),
    )(f)


#: The spellings of 0.1 that still work (docs/cli.md).
_RENAMED: dict = {"renamed": {"--out": "--output"}, "to_inputs": ("--left", "--right")}


@click.group("batch")
def batch() -> None:
    """Depth, health checks or tracking over every pair of whole recordings, in parallel.

    The same job as 'epipolar depth', 'epipolar check' or 'epipolar track' on each pair
    (the same options and defaults, the same results), run by local worker processes or
    by the workers of a Dask cluster (--scheduler). Each worker reads its own pairs.

    \b
    Writes to OUT (one recording; with --list, one subfolder per recording):
      frames.csv     one row per pair: time_s, measured_fraction, nearest_m, sector3_m,
                     sector3_sigma_m, vertical_px, ..., status and reason (docs/batch.md)
      timeline.html  vertical error, measured fraction, nearest obstacle over time,
                     the moments the rig's health changed marked
      frames/NNNNNN/ each pair's own files (batch depth --save)
      batch.json     the job, the rig, the options, the counts

    \b
    Examples:
      epipolar batch depth --rig rig.json left/ right/ -o drive/
      epipolar batch check --rig rig.json left.mp4 right.mp4 -o health/
      epipolar batch depth --rig rig.json --bag drive.mcap --left-topic /stereo/left/image_raw \\
          --right-topic /stereo/right/image_raw -o drive/
      epipolar batch track --rig rig.json --sbs 'run*/sbs_*.png' --color red -o track/
      epipolar batch depth --rig rig.json --list drives.txt -o all/ --scheduler tcp://10.0.0.5:8786

    Run the same command again to continue an interrupted batch: pairs whose results
    are there for this rig and these options are not computed again.

    Exit codes: 0 every pair done, 1 error, 2 usage, 3 some pairs failed (frames.csv says
    which and why), 130 interrupted.
    """


def _recordings(inputs: tuple[str, ...], sbs: bool, list_path: str | None, bag: str | None = None,
                topics: tuple[str | None, str | None] = (None, None),
                tolerance_s: float | None = None) -> list[Recording]:
    if bag is not None:
        if inputs or sbs or list_path is not None:
            raise click.UsageError("give --bag, or LEFT RIGHT, or --sbs SRC, or --list, not several")
        kwargs = {} if tolerance_s is None else {"tolerance_s": tolerance_s}
        return [open_bag_recording(bag, left_topic=topics[0], right_topic=topics[1], **kwargs)]
    if topics != (None, None):
        raise click.UsageError("--left-topic and --right-topic go with --bag")
    if list_path is not None:
        if inputs or sbs:
            raise click.UsageError("give --list, or LEFT RIGHT, or --sbs SRC, not several")
        recordings = []
        for spec in read_recording_list(list_path):
            try:
                recordings.append(spec.open())
            except InputError as exc:
                raise InputError(f"recording list {list_path!r}, line {spec.line}: {exc}") from None
        return recordings
    if not inputs:
        raise click.UsageError("give LEFT RIGHT, or one side-by-side SRC with --sbs, or a --bag, or a --list")
    left, right, sbs_source = pair_sources(inputs, sbs)
    return [open_recording(left, right, sbs=sbs_source)]


def _rig(rig_path: str, job: BatchJob) -> tuple[str, str]:
    """Load the rig once here (a bad file is one clear line before any work); its absolute path and digest."""
    setup = open_rig(rig_path)
    if job is BatchJob.DEPTH and setup.stored_rectification is not None:
        setup.require_metric()
    path = os.path.abspath(rig_path)
    return path, hashlib.sha1(Path(path).read_bytes()).hexdigest()


@contextlib.contextmanager
def _progress(quiet: bool) -> Iterator[Callable[[BatchProgress], None]]:
    if quiet or not err_console.is_terminal:
        yield lambda p: None
        return
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                   TextColumn("{task.fields[rate]:.1f} pairs/s"), TextColumn("{task.fields[workers]} workers"),
                   TimeElapsedColumn(), TimeRemainingColumn(), console=err_console, transient=True)
    task = None

    def update(p: BatchProgress) -> None:
        nonlocal task
        if task is None:
            task = bar.add_task("batch", total=p.total, rate=0.0, workers=p.workers)
        bar.update(task, completed=p.done, description=p.recording[-40:], rate=p.frames_per_s, workers=p.workers)

    with bar:
        yield update


def _report(result: BatchResult, as_json: bool) -> None:
    if as_json:
        click.echo(json.dumps({
            "executor": result.executor, "elapsed_s": round(result.elapsed_s, 3),
            "frames_per_s": round(result.frames_per_s, 3), "workers": result.workers,
            "recordings": [{
                "name": r.name, "folder": str(r.folder), "table": str(r.table) if r.table else None,
                "timeline": str(r.timeline) if r.timeline else None, "time_from": r.time_from,
                "unpaired": r.unpaired, "rows": r.rows,
                "computed": r.computed,
                "skipped": r.skipped, "failed": r.failed, "failures": [list(f) for f in r.failures],
                "health_changes": [{"frame": c.frame, "time_s": c.time_s, "confirmed_frame": c.confirmed_frame,
                                    "before": c.before.value, "after": c.after.value} for c in r.changes]}
                for r in result.recordings]}, indent=2))
        return
    for r in result.recordings:
        click.echo(f"{r.name}: {r.rows} pairs in {r.table}; {r.computed} computed, {r.skipped} done before, "
                   f"{r.failed} failed")
        click.echo(f"  times: {r.time_from}")
        if r.unpaired:
            click.echo(f"  unpaired: {r.unpaired}")
        for frame, reason in r.failures[:5]:
            click.echo(f"  failed: pair {frame}: {reason}")
        if r.failed > 5:
            click.echo(f"  ... {r.failed - 5} more failed pairs (status and reason in frames.csv)")
        for change in r.changes:
            click.echo(f"  health: {change.summary}")
        if r.timeline is not None:
            click.echo(f"  timeline: {r.timeline}")
    click.echo(f"{result.computed} pairs computed in {result.elapsed_s:.1f} s ({result.frames_per_s:.2f} pairs/s) on "
               f"{result.executor}")


def _run(job: BatchJob, common: dict[str, Any], **spec_fields: Any) -> int:
    recordings = _recordings(common["inputs"], common["sbs"], common["list_path"], common["bag_path"],
                             (common["left_topic"], common["right_topic"]), common["stamp_tolerance_s"])
    rig_path, rig_sha1 = _rig(common["rig_path"], job)
    spec = BatchSpec(job=job, rig_path=rig_path, rig_sha1=rig_sha1, rig_name=common["rig_path"], fps=common["fps"],
                     health=_health_options(common["threshold"]), **spec_fields)
    scheduler, workers = common["scheduler"], common["workers"]
    if scheduler and workers is not None:
        raise click.UsageError("give --workers (local processes) or --scheduler (a Dask cluster), not both")
    if not scheduler and workers is None:
        scheduler = os.environ.get(SCHEDULER_ENV) or None
    executor = open_executor(scheduler=scheduler, workers=workers, timeout_s=common["timeout_s"])
    with executor, _progress(common["quiet"] or common["as_json"]) as progress:
        result = run_batch(recordings, spec, common["out_dir"], executor=executor, max_frames=common["max_frames"],
                           chunk_frames=common["chunk_frames"], confirm=common["confirm"],
                           timeline=not common["no_timeline"], on_progress=progress)
    _report(result, common["as_json"])
    return EXIT_FRAMES_FAILED if result.failed else 0


_COMMON = ("rig_path", "inputs", "sbs", "bag_path", "left_topic", "right_topic", "stamp_tolerance_s",
           "list_path", "out_dir", "workers", "scheduler", "timeout_s",
           "max_frames", "chunk_frames", "fps", "threshold", "confirm", "no_timeline", "as_json", "quiet")


def _split(kwargs: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    return {k: kwargs.pop(k) for k in _COMMON}, kwargs


def _health(no_health: bool, health_every: int) -> int:
    return 0 if no_health else health_every


@batch.command("depth", cls=Command, **_RENAMED)
@_common
@range_options()
@disparity_options()
@pair_image_options()
@click.option("--save", type=click.Choice([m.value for m in SaveMode]), default=SaveMode.DEPTH.value,
              show_default=True, help="Each pair's own files in frames/NNNNNN/: all (what 'epipolar depth' writes), "
                                      "depth (depth.png, 16-bit mm), none (frames.csv only).")
@click.option("--sectors", "n_sectors", type=click.IntRange(1, 360), default=9, show_default=True,
              help="Horizontal sectors for the nearest-obstacle distances.")
@click.option("--rows", "rows", type=ROWS, default="0..1", show_default=True,
              help="Band of image rows for the sectors, fractions of the height from the top.")
@click.option("--percentile", type=click.FloatRange(0, 100), default=5.0, show_default=True,
              help="The low percentile of a sector's ranges that is its distance.")
@_health_every
def batch_depth(health_every: int, no_health: bool, save: str, n_sectors: int, rows: tuple[float, float],
                percentile: float, voxel_m: float | None, color: bool, rectified: bool, **kwargs: Any) -> int:
    """Depth and sector distances of every pair, as 'epipolar depth' (and the health check every N-th pair).

    \b
    Examples:
      epipolar batch depth --rig rig.json left/ right/ -o drive/ --range 1m..20m
      epipolar batch depth --rig rig.json --sbs drive.mp4 -o drive/ --save all --health-every 1
    """
    common, knobs = _split(kwargs)
    settings = depth_settings(knobs)
    return _run(BatchJob.DEPTH, common, disparity=settings.disparity, near_m=settings.near_m, far_m=settings.far_m,
                pixels=settings.pixels, default_m=settings.default_m, rectified=rectified,
                color=color, voxel_m=voxel_m, save=SaveMode(save), n_sectors=n_sectors, rows=rows,
                percentile=percentile, health_every=_health(no_health, health_every))


@batch.command("check", cls=Command, **_RENAMED)
@_common
def batch_check(**kwargs: Any) -> int:
    """The calibration health check on every pair, as 'epipolar check', and when the rig's state changed.

    \b
    Example:
      epipolar batch check --rig rig.json left.mp4 right.mp4 -o health/ --threshold 0.5px
    """
    common, _ = _split(kwargs)
    return _run(BatchJob.CHECK, common, health_every=1)


@batch.command("track", cls=Command, **_RENAMED)
@_common
@track_options()
@click.option("--segment", "segment_frames", type=click.IntRange(1, None), default=None,
              help="Track in segments of N pairs, each from a fresh filter, in parallel.  [default: each "
                   "recording whole, recordings in parallel]")
@_health_every
def batch_track(health_every: int, no_health: bool, segment_frames: int | None, **kwargs: Any) -> int:
    """A coloured object's X, Y, Z over every pair, as 'epipolar track' (and the health check every N-th pair).

    Tracking is sequential (the filter carries the object from pair to pair): each
    recording is one task, recordings run in parallel. --segment splits a recording into
    segments tracked in parallel, each starting with a fresh filter (the first pairs of a
    segment are then not smoothed by the ones before).

    \b
    Example:
      epipolar batch track --rig rig.json left/ right/ --color red -o track/
    """
    common, knobs = _split(kwargs)
    options = tracker_options(knobs)
    return _run(BatchJob.TRACK, common, track=options, segment_frames=segment_frames or 0,
                health_every=_health(no_health, health_every))


def _health_options(threshold: tuple[float, str]) -> HealthOptions:
    value, unit = threshold
    return HealthOptions(threshold_deg=value) if unit == "deg" else HealthOptions(threshold_px=value)


COMMANDS = [batch]
