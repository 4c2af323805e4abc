"""``epipolar run``: the vehicle's run mode — distances per sector to a file, one cycle per signal."""

from __future__ import annotations

import logging
import math
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from epipolar.apps.auto_correct import corrected_rig_path
from epipolar.apps.run_options import parse_period, parse_rows
from epipolar.apps.runmode import CycleResult, RunMode, RunOptions
from epipolar.apps.show import ShowKind
from epipolar.apps.triggers import continuous_trigger, lines_trigger, period_trigger
from epipolar.cli._common import RANGE, ParsedType, guard_outputs
from epipolar.cli._options import disparity_options, matcher_knobs
from epipolar.cli._vocabulary import QUIET, Command, output_option, pair_sources, stereo_inputs
from epipolar.depth.disparity import Preset
from epipolar.depth.settings import DepthSettings
from epipolar.io.rig_file import open_rig
from epipolar.sources.stereo import open_pairs

if TYPE_CHECKING:
    from epipolar.calibration.health import HealthMonitor
    from epipolar.calibration.setups import StereoSetup

log = logging.getLogger(__name__)


ROWS = ParsedType("TOP..BOTTOM", parse_rows)
PERIOD = ParsedType("TIME", parse_period)


def _monitor(setup: StereoSetup, enabled: bool) -> HealthMonitor | None:
    if not enabled:
        return None
    try:
        from epipolar.calibration.health import HealthMonitor
    except ImportError:
        click.echo("warning: the calibration health check is not available in this version; running without it "
                   "(--no-health hides this)", err=True)
        return None
    return HealthMonitor(setup)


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


@click.command("run", cls=Command, renamed={"--out": "--output", "--every": "--interval"},
               to_inputs=("--left", "--right"))
@click.option("--rig", "rig_path", type=click.Path(dir_okay=False), required=True,
              help="Rig file (rig.json) from 'epipolar calibrate-stereo'.")
@stereo_inputs(metavar="LEFT RIGHT", sbs_help="The one source is side by side (left view in the left half).")
@output_option("The distances file, rewritten atomically every cycle.", required=True, dest="out_path")
@click.option("--trigger", type=click.Choice(["stdin"]), default=None,
              help="stdin: one cycle per line on standard input (end of input or a line 'quit' ends the run).")
@click.option("--interval", "interval_s", type=PERIOD, default=None,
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
@disparity_options(preset=Preset.FAST.value)
@click.option("--health-every", type=click.IntRange(1, None), default=10, show_default=True,
              help="Check the calibration on the first cycle and then every N good cycles.")
@click.option("--no-health", is_flag=True, help="Do not check the calibration.")
@click.option("--auto-correct", is_flag=True,
              help="When the health check says suspect and a correction of the right camera's pitch and roll is "
                   "well determined and lowers the vertical error, apply it for the following cycles and write the "
                   "corrected rig beside the -o file (its stem + .corrected-rig.json); the file's health line says so.")
@click.option("--retry", type=click.IntRange(0, None), default=0, show_default=True,
              help="Failed cycles in a row tolerated (a camera is opened again) before the run stops.")
@click.option("--retry-delay", "retry_delay_s", type=PERIOD, default="1s", show_default=True,
              help="Wait before the next attempt after a failure.")
@click.option("--jsonl", "jsonl", type=click.Path(dir_okay=False), default=None,
              help="Also append each cycle's report to this file as one JSON line.")
@click.option("--show", "show", type=click.Choice([s.value for s in ShowKind]), multiple=True,
              help="Write a picture per cycle: edges, disparity or distance (repeat for several).")
@click.option("--show-dir", type=click.Path(file_okay=False), default=None,
              help="Folder for the --show pictures (edges.png, ...). Default: the folder of -o.")
@QUIET
def run(rig_path: str, inputs: tuple[str, ...], sbs: bool, out_path: str, trigger: str | None,
        interval_s: float | None, once: bool, max_cycles: int | None, n_sectors: int, percentile: float,
        range_m: tuple[float, float] | None, rows: tuple[float, float], health_every: int, no_health: bool,
        auto_correct: bool, retry: int, retry_delay_s: float, jsonl: str | None, show: tuple[str, ...],
        show_dir: str | None, quiet: bool, **knobs: Any) -> int:
    """Measure the distance to the nearest obstacle per sector, cycle after cycle, into a file.

    Each cycle acquires a pair, rectifies it, matches it, turns disparity into depth and
    writes the -o file: a few '# key: value' header lines (time, cycle, status, ...) and one line
    per sector, left to right: index, angles (degrees), distance and its sigma (metres,
    nan = unknown), fraction of measured pixels. The status is ok, calibration-suspect
    (the health check says the rig moved), stale (this cycle failed: the last good
    distances are kept), no-data, or stopped (the run ended on a signal). See docs/run-mode.md.

    \b
    Examples:
      epipolar run --rig rig.json 0 1 -o /run/distances.txt
      epipolar run --rig rig.json --sbs 0 -o d.txt --interval 0.5s --retry 5
      navigator | epipolar run --rig rig.json 0 1 -o d.txt --trigger stdin
      epipolar run --rig rig.json left/ right/ -o d.txt --once --show distance
      epipolar run --rig rig.json l.mp4 r.mp4 -o d.txt --range 50cm..8m --rows 0.2..0.8
    \b
    Read it:  awk '!/^#/ {print $1, $4}' d.txt      (sector, distance in metres)
              awk '/^# status:/ {print $3}' d.txt   (ok, calibration-suspect, stale, no-data, stopped)

    \b
    Exit codes: 0 done (cycles done, end of input, the video or images ended), 1 error
    before the run (message says why), 2 usage, 3 the source failed (the file says stale
    or no-data), 130 Ctrl-C (SIGINT), 143 SIGTERM, 129 SIGHUP: the file then says stopped.
    """
    left, right, sbs_source = pair_sources(inputs, sbs)
    if trigger is not None and interval_s is not None:
        raise click.UsageError("give --trigger stdin or --interval, not both")
    if once and max_cycles not in (None, 1):
        raise click.UsageError("--once is one cycle; leave out --max-cycles")
    if show_dir is not None and not show:
        raise click.UsageError("--show-dir needs --show edges, disparity or distance")
    if auto_correct and no_health:
        raise click.UsageError("--auto-correct needs the health check; leave out --no-health")
    show_folder = Path(show_dir) if show_dir is not None else Path(out_path).parent
    corrected = [corrected_rig_path(out_path)] if auto_correct else []
    guard_outputs(outputs=[out_path, *(show_folder / f"{kind}.png" for kind in show), *corrected], streams=[jsonl],
                  inputs=[rig_path, left, right, sbs_source], folders=[show_dir])

    setup = open_rig(rig_path)
    setup.require_metric()
    near_m, far_m = range_m if range_m is not None else (None, None)
    matcher = matcher_knobs(knobs)
    disparity = DepthSettings.from_knobs(**matcher).disparity
    options = RunOptions(n_sectors=n_sectors, percentile=percentile, rows=rows, near_m=near_m, far_m=far_m,
                         preset=matcher["preset"], disparity=disparity, health_every=health_every,
                         retry=retry, retry_delay_s=retry_delay_s, max_cycles=1 if once else max_cycles, jsonl=jsonl,
                         show=tuple(ShowKind(s) for s in show), show_dir=show_dir, auto_correct=auto_correct)
    monitor = _monitor(setup, not no_health)
    mode = RunMode(setup, out_path, lambda: open_pairs(left, right, sbs=sbs_source, read_ahead=True), options=options,
                   monitor=monitor)
    if trigger == "stdin":
        ticks: Iterator[object] = lines_trigger(sys.stdin)
    elif interval_s is not None:
        ticks = period_trigger(interval_s)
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
               f"every {interval_s:g} s" if interval_s is not None else "continuously")
        click.echo(f"run mode: {rig_path}, {n_sectors} sectors, {mode.near_m:.3g}..{mode.far_m:.3g} m "
                   f"({mode.range.source}), cycles {how}; writing {out_path}", err=True)
    summary = mode.run(ticks, on_cycle=on_cycle)
    if summary.calibration_suspect:
        click.echo(f"calibration-suspect: {summary.health}", err=True)
    click.echo(summary.message, err=summary.exit_code != 0)
    return summary.exit_code


COMMANDS = [run]
