"""``epipolar pose --points3d FILE``: a 3-D object's pose per frame from all its points (PnP with uncertainty)."""

from __future__ import annotations

import contextlib
import csv
import json
import math
import sys
from collections.abc import Iterable
from typing import Any, TextIO

import click

from epipolar.cli._common import guard_outputs, is_stdout, open_stream
from epipolar.core.errors import CalibrationError, InputError
from epipolar.detection.points3d import detect_points3d
from epipolar.io.camera_source import open_camera
from epipolar.io.tracks import UdpSender
from epipolar.sources.frames import open_source
from epipolar.targets.points3d import PointTarget, load_points3d

#: The columns of ``epipolar pose``'s CSV (the marker's id is ``object`` here).
OBJECT_COLUMNS = ("frame", "time_s", "marker_id", "x_m", "y_m", "z_m", "sigma_m", "state", "rx_rad", "ry_rad",
                  "rz_rad", "rotation_sigma_deg", "reprojection_px", "alternative_px", "ambiguity", "method")

__all__ = ["csv_number", "emit_record", "lost_row", "object_poses", "OBJECT_COLUMNS", "open_sinks", "tracked_row"]


def csv_number(v: float, digits: int = 6) -> str:
    """A number as the pose CSVs write it: fixed-point with ``digits`` decimals, ``nan`` where not finite."""
    v = float(v)
    return f"{v:.{digits}f}" if math.isfinite(v) else "nan"


def lost_row(frame: int, time_s: float) -> list[str]:
    """The CSV row of a frame without a pose."""
    return [str(frame), csv_number(time_s), "", "nan", "nan", "nan", "nan", "lost"] + ["nan"] * 7 + [""]


def tracked_row(frame: int, time_s: float, marker_id: object, position_m: Iterable[float], sigma_m: float,
                rvec: Iterable[float], rotation_sigma_deg: float, reprojection_px: float, alternative_px: float,
                ambiguity: float, method: str) -> list[Any]:
    """The CSV row of a frame's pose (of a marker, or of the object)."""
    return [frame, csv_number(time_s), marker_id, *(csv_number(v) for v in position_m), csv_number(sigma_m), "tracked",
            *(csv_number(v) for v in rvec), csv_number(rotation_sigma_deg, 4), csv_number(reprojection_px, 4),
            csv_number(alternative_px, 4), csv_number(ambiguity, 4), method]


def open_sinks(stack: contextlib.ExitStack, out_path: str | None, jsonl: str | None,
               udp: tuple[str, int] | None) -> tuple[Any, TextIO | None, UdpSender | None]:
    """Where ``pose`` writes its rows: the CSV writer (its header written), the JSON-lines file (None when
    the lines go to standard output) and the UDP sender, each None when not asked for."""
    writer = None
    if out_path:
        writer = csv.writer(open_stream(stack, out_path, newline=""), lineterminator="\n")
        writer.writerow(OBJECT_COLUMNS)
    json_file = open_stream(stack, jsonl) if jsonl and not is_stdout(jsonl) else None
    sender = stack.enter_context(UdpSender(udp)) if udp else None
    return writer, json_file, sender


def emit_record(rec: dict[str, Any], *, to_stdout: bool, json_file: TextIO | None, sender: UdpSender | None) -> None:
    """One frame's record as a JSON line (standard output or the file) and a UDP datagram."""
    line = json.dumps(rec, separators=(",", ":"))
    if to_stdout:
        sys.stdout.write(line + "\n")
    elif json_file is not None:
        json_file.write(line + "\n")
    if sender is not None:
        sender.send(rec)


def object_poses(src: str, camera_path: str, points3d: str, dictionary: str | None, corner_sigma: float,
                 out_path: str | None, jsonl: str | None, udp: tuple[str, int] | None, fps: float,
                 max_frames: int | None, quiet: bool) -> int:
    """Pose the object in every frame of ``src`` and write the rows (CSV, JSON lines, UDP) as ``pose`` does."""
    from epipolar.calibration.dlt import pose_from_points3d  # SciPy: loads when the command runs

    guard_outputs(streams=[out_path, jsonl], inputs=[camera_path, points3d, src])
    if is_stdout(out_path) and is_stdout(jsonl):
        raise click.UsageError("-o - and --jsonl - both write to standard output; give one of them a file name")
    target = load_points3d(points3d)
    if dictionary is not None:
        target = PointTarget(target.ids, target.points_m, target.source, dictionary, target.unit)
    if target.dictionary is None:
        raise InputError(f"{points3d}: the 3-D target names no marker dictionary; add 'dictionary: DICT_...' to it "
                         "or give --markers DICT")
    camera = open_camera(camera_path).camera
    to_stdout = is_stdout(jsonl) or is_stdout(out_path)
    human = (lambda text: click.echo(text, err=True)) if to_stdout else click.echo
    n = seen = 0
    with contextlib.ExitStack() as stack:
        source = stack.enter_context(open_source(src if not str(src).isdigit() else int(src), color=False))
        writer, json_file, sender = open_sinks(stack, out_path, jsonl, udp)
        while max_frames is None or n < max_frames:
            frame = source.read()
            if frame is None:
                break
            t = n / fps
            det = detect_points3d(frame.image, target, name=f"frame {n}")
            result = None
            if det.found:
                try:
                    result = pose_from_points3d(camera, target, det, corner_sigma_px=corner_sigma)
                except (CalibrationError, InputError):
                    result = None
            if result is not None:
                rec = {"frame": n, "time_s": t, "state": "tracked", "id": "object", **result.to_dict(),
                       "method": "pnp"}
                if writer is not None:
                    writer.writerow(tracked_row(n, t, "object", result.position_m, result.sigma_m,
                                                result.cam_from_object.rvec, result.rotation_sigma_deg,
                                                result.reprojection_px, math.nan, math.nan, "pnp"))
                if not quiet:
                    x, y, z = result.position_m
                    human(f"{n:5d}  object  X {x:+.4f}  Y {y:+.4f}  Z {z:.4f} m  ± {1000 * result.sigma_m:.1f} mm  "
                          f"± {result.rotation_sigma_deg:.2f}°  reprojection {result.reprojection_px:.2f} px  "
                          f"({result.n_points} points)")
                seen += 1
            else:
                rec = {"frame": n, "time_s": t, "state": "lost", "id": None, "reason": det.reason}
                if writer is not None:
                    writer.writerow(lost_row(n, t))
                if not quiet:
                    human(f"{n:5d}  lost: {det.reason or 'no pose fits the points'}")
            emit_record(rec, to_stdout=is_stdout(jsonl), json_file=json_file, sender=sender)
            n += 1
    if n == 0:
        raise InputError("no frames")
    click.echo(f"object posed in {seen} of {n} frames" + (f"; wrote {out_path}" if out_path else ""), err=True)
    return 0
