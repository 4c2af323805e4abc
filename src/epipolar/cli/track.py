"""``epipolar track`` and ``epipolar track-pick``: a coloured object's X, Y, Z per frame, with σ."""

from __future__ import annotations

import contextlib
import json
import sys
from pathlib import Path
from typing import Any

import click
import cv2

from epipolar.cli._common import ParsedType, guard_outputs, is_stdout, open_stream
from epipolar.cli._options import track_options, tracker_options
from epipolar.cli._vocabulary import QUIET, Command, output_option, pair_sources, stereo_inputs
from epipolar.core.errors import InputError
from epipolar.core.files import write_image
from epipolar.io.rig_file import open_rig
from epipolar.io.tracks import TrackCsvWriter, UdpSender, parse_udp_address
from epipolar.sources.images import as_image
from epipolar.sources.stereo import StereoSource, open_pairs
from epipolar.tracking.color import pick_color
from epipolar.tracking.tracker import Tracker, TrackPoint, draw_track


def _parse_roi(text: str) -> tuple[int, int, int, int]:
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) != 4 or not all(p.isdigit() for p in parts):
        raise InputError(f"--roi: expected x,y,width,height in whole pixels such as 300,200,20,20, got {text!r}")
    return tuple(int(p) for p in parts)  # type: ignore[return-value]


UDP = ParsedType("HOST:PORT", parse_udp_address)
ROI = ParsedType("X,Y,W,H", _parse_roi)


def _line(p: TrackPoint) -> str:
    if not p.tracked:
        return f"{p.frame:5d} {p.time_s:8.3f} s  lost  {p.detail}"
    x, y, z = p.position_m
    text = (f"{p.frame:5d} {p.time_s:8.3f} s  X {x:+.4f}  Y {y:+.4f}  Z {z:.4f} m  ± {1000 * p.sigma_m:.1f} mm  "
            f"epipolar {p.epipolar_px:.2f} px")
    if p.dense is not None:
        lo, hi, mean = p.dense.min_m, p.dense.max_m, p.dense.mean_m
        text += (f"  dense ({p.dense.n_pixels} px) Z mean {mean[2]:.3f} min {lo[2]:.3f} max {hi[2]:.3f} m")
    return text + (f"  [{p.detail}]" if p.detail else "")


def _remaining_frames(reader) -> str | None:
    """After a two-stream source ended: which side still had frames (they are of different lengths)."""
    if not isinstance(reader, StereoSource):
        return None
    sources = (reader.left, reader.right)
    more = []
    for side, source in zip(("left", "right"), sources, strict=True):
        with contextlib.suppress(Exception):
            if source.read() is not None:
                more.append(side)
    if len(more) == 1:
        return f"the {more[0]} source has more frames than the other; stopped at the end of the shorter"
    return None


@click.command("track", cls=Command, renamed={"--out": "--output"}, to_inputs=("--left", "--right"))
@click.option("--rig", "rig_path", type=click.Path(dir_okay=False), required=True,
              help="Rig file (rig.json) from 'epipolar calibrate-stereo'.")
@stereo_inputs(sbs_help="The one source is side by side (left view in the left half).")
@output_option("CSV file, one line per frame (frame, time_s, x_m, y_m, z_m, sigma_m, state, ...); '-': standard "
               "output.", allow_dash=True, dest="out_path")
@click.option("--jsonl", "jsonl", type=click.Path(dir_okay=False, allow_dash=True), default=None,
              help="JSON lines, one per frame, to this file ('-': standard output).")
@click.option("--udp", "udp", type=UDP, default=None,
              help="Also send each frame as a JSON datagram to HOST:PORT (or PORT: host 127.0.0.1).")
@click.option("--show", "show_dir", type=click.Path(file_okay=False), default=None,
              help="Write the annotated left frames here (track_00000.png, ...).")
@click.option("--fps", type=click.FloatRange(0, None, min_open=True), default=None,
              help="Frame rate of recorded sources (files, videos): frame i is at i/FPS s. Default: the "
                   "recording's own times (a video's time stamps, a KITTI times.txt, times in the file names, the "
                   "files' times), else 30; live cameras use their acquisition times.")
@track_options()
@click.option("--max-frames", type=click.IntRange(1, None), default=None, help="Stop after N frames.")
@QUIET
def track(rig_path: str, inputs: tuple[str, ...], sbs: bool, out_path: str | None,
          jsonl: str | None, udp: tuple[str, int] | None, show_dir: str | None, fps: float | None,
          max_frames: int | None, quiet: bool, **knobs: Any) -> int:
    """Track a coloured object in 3-D: X, Y, Z per frame in the left camera frame, with sigma.

    Each frame: threshold in HSV, clean the mask, take the blobs; pair the left and right
    blobs under the epipolar gate (a wrong pair is rejected, not triangulated); undistort
    and triangulate the centroids; smooth with a constant-velocity Kalman filter. When the
    object is missing in either view the state is 'lost'; it resumes when it returns.
    Positions are metres in the raw left camera frame (x right, y down, z forward);
    sigma_m is sqrt(trace) of the position covariance. See docs/tracking.md.

    \b
    Examples:
      epipolar track --rig rig.json 0 1 --color red -o track.csv
      epipolar track --rig rig.json left.mp4 right.mp4 --hsv 170-10,120-255,80-255 --jsonl -
      epipolar track --rig rig.json --sbs 0 --color green --udp 192.168.1.20:9000 -q
      epipolar track --rig rig.json left/ right/ --fps 60 -o t.csv --show shots/ --dense
    """
    left, right, sbs_source = pair_sources(inputs, sbs)
    if out_path is None and jsonl is None and udp is None and show_dir is None and quiet:
        raise click.UsageError("with --quiet give an output: -o CSV, --jsonl, --udp or --show")
    if is_stdout(out_path) and is_stdout(jsonl):
        raise click.UsageError("-o - and --jsonl - both write to standard output; give one of them a file name")
    guard_outputs(streams=[out_path, jsonl], inputs=[rig_path, left, right, sbs_source], folders=[show_dir])
    options = tracker_options(knobs)
    tracker = Tracker(open_rig(rig_path), options)
    to_stdout = is_stdout(jsonl)
    human = (lambda text: click.echo(text, err=True)) if to_stdout or is_stdout(out_path) else click.echo
    with contextlib.ExitStack() as stack:
        reader = stack.enter_context(open_pairs(left, right, sbs=sbs_source, color=True))
        csv_out = stack.enter_context(TrackCsvWriter(sys.stdout if is_stdout(out_path) else out_path)) \
            if out_path else None
        json_file = open_stream(stack, jsonl, make_folder=True) if jsonl and not to_stdout else None
        sender = stack.enter_context(UdpSender(udp)) if udp else None
        if show_dir:
            Path(show_dir).mkdir(parents=True, exist_ok=True)
        if not quiet:
            click.echo(f"tracking HSV {options.color} from {reader.name} with {rig_path}", err=True)
        n = tracked = 0
        rejected = 0
        start = None
        rate = fps if fps is not None else 30.0
        while max_frames is None or n < max_frames:
            pair = reader.read()
            if pair is None:
                note = _remaining_frames(reader)
                if note:
                    click.echo(f"warning: {note} ({n} pairs)", err=True)
                break
            if reader.live and fps is None:
                start = pair.time if start is None else start
                t = (pair.time - start).total_seconds()
            elif fps is None and pair.recording_s is not None:  # the recording's own time (as batch track)
                t = pair.recording_s
            else:
                t = n / rate
            point = tracker.update(pair.left, pair.right, t)
            n += 1
            tracked += point.tracked
            rejected += point.rejected
            if csv_out is not None:
                csv_out.write(point)
            if json_file is not None or to_stdout:
                line = json.dumps(point.to_dict(), separators=(",", ":"))
                if to_stdout:
                    sys.stdout.write(line + "\n")
                    sys.stdout.flush()
                elif json_file is not None:
                    json_file.write(line + "\n")
                    json_file.flush()
            if sender is not None:
                sender.send(point)
            if show_dir:
                write_image(Path(show_dir) / f"track_{point.frame:05d}.png", draw_track(pair.left, point))
            if not quiet:
                human(_line(point))
    if n == 0:
        raise InputError(f"{reader.name}: no frames")
    lost = n - tracked
    click.echo(f"tracked {tracked} of {n} frames ({lost} lost); {rejected} blob pairs rejected by the epipolar gate"
               + (f"; wrote {out_path}" if out_path else ""), err=True)
    return 0


@click.command("track-pick")
@click.argument("image", type=click.Path(dir_okay=False))
@click.option("--roi", "roi", type=ROI, required=True,
              help="The sample region x,y,width,height in pixels, on the object only.")
@QUIET
def track_pick(image: str, roi: tuple[int, int, int, int], quiet: bool) -> int:
    """Print the HSV range of a sample region, to give to 'epipolar track --hsv'.

    \b
    Example:
      epipolar track-pick left_000.png --roi 310,270,6,6
      epipolar track --rig rig.json 0 1 --hsv "$(epipolar track-pick snap.png --roi 310,270,6,6)"
    """
    img = as_image(image, "image")
    img = img if img.ndim == 3 else cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    click.echo(str(pick_color(img, roi)))
    return 0


COMMANDS = [track, track_pick]
