"""``epipolar run``: the vehicle's run mode — distances per sector to a file, one cycle per signal."""

from __future__ import annotations

import logging
import math
import sys
from collections.abc import Iterator
from pathlib import Path

import click

from epipolar.apps.auto_correct import corrected_rig_path
from epipolar.apps.run_options import parse_period, parse_rows
from epipolar.apps.runmode import CycleResult, RunMode, RunOptions
from epipolar.apps.show import ShowKind
from epipolar.apps.triggers import continuous_trigger, lines_trigger, period_trigger
from epipolar.cli._common import RANGE, ParsedType, SourceCommand, guard_outputs
from epipolar.core.errors import InputError
from epipolar.depth.disparity import Preset
from epipolar.io.rig_file import load_rig_corrections, load_rig_file
from epipolar.sources.stereo import open_pairs
from epipolar.stereo.rectification import rectify_calibrated

log = logging.getLogger(__name__)


ROWS = ParsedType("TOP..BOTTOM", parse_rows)
PERIOD = ParsedType("TIME", parse_period)


def _monitor(rig, rect, calibration, enabled: bool):
    if not enabled:
        return None
    try:
        from epipolar.calibration.health import HealthMonitor
    except ImportError:
        click.echo("warning: the calibration health check is not available in this version; running without it "
                   "(--no-health hides this)", err=True)
        return None
    return HealthMonitor(rig, rect, options=None, calibration=calibration)


def _line(result: CycleResult) -> str:
    r = result.report
    head = f"cycle {result.cycle}  {result.cycle_ms:.0f} ms  {r.status}"
    if not result.ok:
        return f"{head}  {r.detail}"
    nearest = r.nearest
    if nearest is None:
        text = f"{head}  nearest: none measured"
    else:
        sigma = f" ± {nearest.sigma_m:.3f}" if math.isfinite(nearest.sigma_m) else ""
        text = f"{head}  nearest {nearest.distance_m:.2f} m{sigma} at {nearest.angle_deg:+.0f}° (sector {nearest.index})"
    return f"{text}  [{r.detail}]" if r.detail else text


@click.command("run", cls=SourceCommand, quote=("--left", "--right", "--sbs"))
@click.option("--rig", "rig_path", type=click.Path(dir_okay=False), required=True,
              help="Rig file (rig.json) from 'epipolar calibrate-stereo'.")
@click.option("--out", "out_path", type=click.Path(dir_okay=False), required=True,
              help="The distances file, rewritten atomically every cycle.")
@click.option("--left", "left", metavar="SRC", default=None,
              help="Left camera: a device index (0), a video file, an image folder or a glob.")
@click.option("--right", "right", metavar="SRC", default=None, help="Right camera, as --left.")
@click.option("--sbs", "sbs", metavar="SRC", default=None,
              help="One side-by-side source instead (left view in the left half).")
@click.option("--trigger", type=click.Choice(["stdin"]), default=None,
              help="stdin: one cycle per line on standard input (end of input or a line 'quit' ends the run).")
@click.option("--every", "every_s", type=PERIOD, default=None,
              help="One cycle every TIME (0.5s, 200ms), on a fixed grid. Default: continuously.")
@click.option("--once", is_flag=True, help="One cycle, then exit.")
@click.option("--max-cycles", type=click.IntRange(1, None), default=None, help="Stop after N cycles.")
@click.option("--sectors", "n_sectors", type=click.IntRange(1, 360), default=9, show_default=True,
              help="Equal angles across the field of view.")
@click.option("--percentile", type=click.FloatRange(0, 100), default=5.0, show_default=True,
              help="Low percentile of a sector's measured ranges that is its distance.")
@click.option("--range", "range_m", type=RANGE, default=None,
              help="Working range, both ends with a unit; sets the disparity search.  [default: the data set's own "
                   "range for a rig imported from Middlebury or KITTI, else 1m..10m]")
@click.option("--rows", type=ROWS, default="0..1", show_default=True,
              help="Band of rows used, fractions of the image height from the top (0.3..0.9 leaves out "
                   "the sky and the ground).")
@click.option("--preset", type=click.Choice([p.value for p in Preset]), default="fast", show_default=True,
              help="Disparity settings.")
@click.option("--health-every", type=click.IntRange(1, None), default=10, show_default=True,
              help="Check the calibration on the first cycle and then every N good cycles.")
@click.option("--no-health", is_flag=True, help="Do not check the calibration.")
@click.option("--auto-correct", is_flag=True,
              help="When the health check says suspect and a correction of the right camera's pitch and roll is "
                   "well determined and lowers the vertical error, apply it for the following cycles and write the "
                   "corrected rig beside OUT (OUT's stem + .corrected-rig.json); the file's health line says so.")
@click.option("--retry", type=click.IntRange(0, None), default=0, show_default=True,
              help="Failed cycles in a row tolerated (a camera is opened again) before the run stops.")
@click.option("--retry-delay", "retry_delay_s", type=PERIOD, default="1s", show_default=True,
              help="Wait before the next attempt after a failure.")
@click.option("--jsonl", "jsonl", type=click.Path(dir_okay=False), default=None,
              help="Also append each cycle's report to this file as one JSON line.")
@click.option("--show", "show", type=click.Choice([s.value for s in ShowKind]), multiple=True,
              help="Write a picture per cycle: edges, disparity or distance (repeat for several).")
@click.option("--show-dir", type=click.Path(file_okay=False), default=None,
              help="Folder for the --show pictures (edges.png, ...). Default: the folder of --out.")
@click.option("-q", "--quiet", is_flag=True, help="No line per cycle (warnings and the final message still).")
def run(rig_path, out_path, left, right, sbs, trigger, every_s, once, max_cycles, n_sectors, percentile, range_m,
        rows, preset, health_every, no_health, auto_correct, retry, retry_delay_s, jsonl, show, show_dir,
        quiet) -> int:
    """Measure the distance to the nearest obstacle per sector, cycle after cycle, into a file.

    Each cycle acquires a pair, rectifies it, matches it, turns disparity into depth and
    writes OUT: a few '# key: value' header lines (time, cycle, status, ...) and one line
    per sector, left to right: index, angles (degrees), distance and its sigma (metres,
    nan = unknown), fraction of measured pixels. The status is ok, calibration-suspect
    (the health check says the rig moved), stale (this cycle failed: the last good
    distances are kept), no-data, or stopped (the run ended on a signal). See docs/run-mode.md.

    \b
    Examples:
      epipolar run --rig rig.json --left 0 --right 1 --out /run/distances.txt
      epipolar run --rig rig.json --sbs 0 --out d.txt --every 0.5s --retry 5
      navigator | epipolar run --rig rig.json --left 0 --right 1 --out d.txt --trigger stdin
      epipolar run --rig rig.json --left left/ --right right/ --out d.txt --once --show distance
      epipolar run --rig rig.json --left l.mp4 --right r.mp4 --out d.txt --range 50cm..8m --rows 0.2..0.8
    \b
    Read it:  awk '!/^#/ {print $1, $4}' d.txt      (sector, distance in metres)
              awk '/^# status:/ {print $3}' d.txt   (ok, calibration-suspect, stale, no-data, stopped)

    \b
    Exit codes: 0 done (cycles done, end of input, the video or images ended), 1 error
    before the run (message says why), 2 usage, 3 the source failed (the file says stale
    or no-data), 130 Ctrl-C (SIGINT), 143 SIGTERM, 129 SIGHUP: the file then says stopped.
    """
    if sbs is not None and (left is not None or right is not None):
        raise click.UsageError("give --left and --right, or --sbs, not both")
    if sbs is None and (left is None or right is None):
        raise click.UsageError("give --left SRC and --right SRC (or one side-by-side --sbs SRC)")
    if trigger is not None and every_s is not None:
        raise click.UsageError("give --trigger stdin or --every, not both")
    if once and max_cycles not in (None, 1):
        raise click.UsageError("--once is one cycle; leave out --max-cycles")
    if show_dir is not None and not show:
        raise click.UsageError("--show-dir needs --show edges, disparity or distance")
    if auto_correct and no_health:
        raise click.UsageError("--auto-correct needs the health check; leave out --no-health")
    show_folder = Path(show_dir) if show_dir is not None else Path(out_path).parent
    corrected = [corrected_rig_path(out_path)] if auto_correct else []
    guard_outputs(outputs=[out_path, *(show_folder / f"{kind}.png" for kind in show), *corrected], streams=[jsonl],
                  inputs=[rig_path, left, right, sbs], folders=[show_dir])

    rig, rect, calibration = load_rig_file(rig_path)
    if rect is None:
        rect = rectify_calibrated(rig)
    if not rect.has_metric_depth:
        raise InputError(f"{rig_path}: its rectification has no metric depth (an uncalibrated rectification); "
                         "calibrate the rig with 'epipolar calibrate-stereo'")
    near_m, far_m = range_m if range_m is not None else (None, None)
    options = RunOptions(n_sectors=n_sectors, percentile=percentile, rows=rows, near_m=near_m, far_m=far_m,
                         preset=preset, health_every=health_every, retry=retry, retry_delay_s=retry_delay_s,
                         max_cycles=1 if once else max_cycles, jsonl=jsonl, show=tuple(show), show_dir=show_dir,
                         auto_correct=auto_correct)
    monitor = _monitor(rig, rect, calibration, not no_health)
    mode = RunMode(rig, out_path, lambda: open_pairs(left, right, sbs=sbs, read_ahead=True), rect=rect, calibration=calibration,
                   options=options, monitor=monitor, rig_path=str(rig_path), corrections=load_rig_corrections(rig_path))
    if trigger == "stdin":
        ticks: Iterator[object] = lines_trigger(sys.stdin)
    elif every_s is not None:
        ticks = period_trigger(every_s)
    else:
        ticks = continuous_trigger()

    applied = 0

    def on_cycle(result: CycleResult) -> None:
        nonlocal applied
        if not quiet and result.cycle == 1 and mode.time_from:
            click.echo(f"recording times: {mode.time_from} (the distances file's data_recording_s)", err=True)
        if not quiet:
            click.echo(_line(result))
        if len(mode.corrections_applied) > applied:  # never silently, even with --quiet
            applied = len(mode.corrections_applied)
            click.echo(f"calibration corrected for the following cycles: {mode.corrections_applied[-1].summary}; "
                       f"the corrected rig is {mode.corrected_rig_path}", err=True)

    if not quiet:
        how = ("one per line on standard input" if trigger == "stdin" else
               f"every {every_s:g} s" if every_s is not None else "continuously")
        click.echo(f"run mode: {rig_path}, {n_sectors} sectors, {mode.near_m:.3g}..{mode.far_m:.3g} m "
                   f"({mode.range.source}), cycles {how}; writing {out_path}", err=True)
    summary = mode.run(ticks, on_cycle=on_cycle)
    if summary.calibration_suspect:
        click.echo(f"calibration-suspect: {summary.health}", err=True)
    click.echo(summary.message, err=summary.exit_code != 0)
    return summary.exit_code


COMMANDS = [run]
