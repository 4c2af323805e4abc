"""``epipolar pose``: each fiducial marker's pose per frame, with one camera or a stereo rig."""

from __future__ import annotations

import contextlib
import math
from typing import TYPE_CHECKING

import click

from epipolar.cli._common import LENGTH, guard_outputs, is_stdout
from epipolar.cli._vocabulary import QUIET, Command, output_option, pair_sources
from epipolar.cli.pose_object import OBJECT_COLUMNS, emit_record, lost_row, object_poses, open_sinks, tracked_row
from epipolar.cli.track import UDP
from epipolar.core.errors import InputError
from epipolar.detection.markers import detect_markers, parse_dictionary
from epipolar.io.camera_source import open_camera
from epipolar.io.rig_file import open_rig
from epipolar.sources.frames import open_source
from epipolar.sources.stereo import open_pairs
from epipolar.tracking.markers import estimate_marker_pose, triangulate_marker

if TYPE_CHECKING:
    import numpy as np

POSE_COLUMNS = OBJECT_COLUMNS  # the same columns, one marker a row


@click.command("pose", cls=Command, renamed={"--out": "--output"}, to_inputs=("--left", "--right"))
@click.argument("inputs", nargs=-1, metavar="SRC | LEFT RIGHT")
@click.option("--camera", "camera_path", type=click.Path(dir_okay=False), default=None,
              help="Camera file (camera.json) for one camera: SRC is its camera index, video or images.")
@click.option("--rig", "rig_path", type=click.Path(dir_okay=False), default=None,
              help="Rig file instead: the corners are triangulated (give LEFT RIGHT, or one SRC with --sbs).")
@click.option("--sbs", is_flag=True, help="With --rig: the one source is side by side (left view in the left half).")
@click.option("--markers", "dictionary", default=None,
              help="Dictionary: DICT_4X4_50, DICT_5X5_100, DICT_APRILTAG_36h11, ...")
@click.option("--marker-size", "marker_size", type=LENGTH, default=None,
              help="Side of the marker's black square, with a unit (5cm).")
@click.option("--points3d", "points3d", type=click.Path(dir_okay=False), default=None,
              help="A 3-D object's point file (id, x, y, z, units; its markers' dictionary): the object's pose per "
                   "frame from all its points (PnP), with --camera.")
@click.option("--corner-sigma", "corner_sigma", type=click.FloatRange(0, None, min_open=True), default=0.2,
              show_default=True, help="Prior corner noise, pixels (raised to what the fit shows).")
@output_option("CSV file ('-': standard output).", allow_dash=True, dest="out_path")
@click.option("--jsonl", "jsonl", type=click.Path(dir_okay=False, allow_dash=True), default=None,
              help="JSON lines to this file ('-': standard output).")
@click.option("--udp", "udp", type=UDP, default=None, help="JSON datagrams to HOST:PORT.")
@click.option("--fps", type=click.FloatRange(0, None, min_open=True), default=30.0, show_default=True,
              help="Frame i is at i/FPS seconds.")
@click.option("--max-frames", type=click.IntRange(1, None), default=None)
@QUIET
def pose(inputs: tuple[str, ...], camera_path: str | None, rig_path: str | None, sbs: bool, dictionary: str | None,
         marker_size: float | None, points3d: str | None, corner_sigma: float, out_path: str | None,
         jsonl: str | None, udp: tuple[str, int] | None, fps: float, max_frames: int | None, quiet: bool) -> int:
    """Pose of each ArUco/AprilTag marker per frame: cam_from_marker (metres, rotation) and sigma.

    One camera: solvePnP with the square-marker solver (IPPE); both solutions' errors are
    reported (ambiguity near 1: the pose may be flipped). A rig: the corners are
    triangulated and the square fitted, in the left camera frame; more accurate at range.
    Marker frame: origin at the centre, x along the top edge, y down, z into the marker.
    See docs/tracking.md.

    With --points3d FILE (a 3-D object: markers on a cube, surveyed points) the object's
    pose cam_from_object comes from all its points seen at once (PnP refined on the pixel
    error), with its standard deviations; marker_id is "object" in the output.

    \b
    Examples:
      epipolar pose --camera camera.json --markers DICT_4X4_50 --marker-size 5cm 0
      epipolar pose --camera camera.json --points3d cube.yaml shots/ -o cube_poses.csv
      epipolar pose --rig rig.json left/ right/ --markers DICT_APRILTAG_36h11 --marker-size 10cm -o m.csv
    """
    src = inputs[0] if len(inputs) == 1 and not sbs else None
    if points3d is not None:
        if camera_path is None or rig_path is not None or src is None or marker_size is not None:
            raise click.UsageError("--points3d FILE takes --camera CAMERA and one SRC (and no --rig or --marker-size)")
        return object_poses(src, camera_path, points3d, dictionary, corner_sigma, out_path, jsonl, udp, fps, max_frames,
                            quiet)
    if dictionary is None or marker_size is None:
        raise click.UsageError("give --markers DICT and --marker-size LENGTH (or --points3d FILE for a 3-D object)")
    if (camera_path is None) == (rig_path is None):
        raise click.UsageError("give --camera CAMERA with SRC, or --rig RIG with LEFT RIGHT (or --sbs SRC)")
    if camera_path is not None and src is None:
        raise click.UsageError("with --camera give one SRC (and no --sbs)")
    left = right = sbs_source = None
    if rig_path is not None:
        left, right, sbs_source = pair_sources(inputs, sbs)
    if is_stdout(out_path) and is_stdout(jsonl):
        raise click.UsageError("-o - and --jsonl - both write to standard output; give one of them a file name")
    guard_outputs(streams=[out_path, jsonl], inputs=[camera_path, rig_path, src, left, right, sbs_source])
    size_m = marker_size
    name, _ = parse_dictionary(dictionary)
    to_stdout = is_stdout(jsonl)
    human = (lambda text: click.echo(text, err=True)) if to_stdout or is_stdout(out_path) else click.echo
    with contextlib.ExitStack() as stack:
        if camera_path is not None:
            assert src is not None  # one SRC with --camera, checked above
            camera = open_camera(camera_path).camera
            source = stack.enter_context(open_source(int(src) if src.isdigit() else src, color=False))

            def read() -> tuple[np.ndarray, np.ndarray | None] | None:
                frame = source.read()
                return None if frame is None else (frame.image, None)
        else:
            assert rig_path is not None  # --camera or --rig, checked above
            rig = open_rig(rig_path).rig
            reader = stack.enter_context(open_pairs(left, right, sbs=sbs_source))

            def read() -> tuple[np.ndarray, np.ndarray | None] | None:
                pair = reader.read()
                return None if pair is None else (pair.left, pair.right)
        writer, json_file, sender = open_sinks(stack, out_path, jsonl, udp)
        n = seen = 0
        while max_frames is None or n < max_frames:
            item = read()
            if item is None:
                break
            t = n / fps
            image_l, image_r = item
            results = []
            found = detect_markers(image_l, name)
            if image_r is None:
                for d in found:
                    results.append(estimate_marker_pose(d, camera, size_m, corner_sigma_px=corner_sigma))
            else:
                right_by_id = {d.id: d for d in detect_markers(image_r, name)}
                for d in found:
                    if d.id in right_by_id:
                        results.append(triangulate_marker(d, right_by_id[d.id], rig, size_m,
                                                          corner_sigma_px=corner_sigma))
            records = []
            for r in results:
                rec = {"frame": n, "time_s": t, "state": "tracked", **r.to_dict()}
                records.append(rec)
                if writer is not None:
                    writer.writerow(tracked_row(n, t, r.id, r.position_m, r.sigma_m, r.cam_from_marker.rvec,
                                                r.rotation_sigma_deg, r.reprojection_px, r.alternative_px, r.ambiguity,
                                                r.method))
                if not quiet:
                    x, y, z = r.position_m
                    amb = f"  ambiguity {r.ambiguity:.2f}" if math.isfinite(r.ambiguity) else ""
                    human(f"{n:5d}  marker {r.id}  X {x:+.4f}  Y {y:+.4f}  Z {z:.4f} m  ± {1000 * r.sigma_m:.1f} mm  "
                          f"reprojection {r.reprojection_px:.2f} px{amb}  ({r.method})")
            if not results:
                records.append({"frame": n, "time_s": t, "state": "lost", "id": None})
                if writer is not None:
                    writer.writerow(lost_row(n, t))
                if not quiet:
                    human(f"{n:5d}  lost: no {name} marker" + (" in both views" if image_r is not None else ""))
            for rec in records:
                emit_record(rec, to_stdout=to_stdout, json_file=json_file, sender=sender)
            n += 1
            seen += bool(results)
    if n == 0:
        raise InputError("no frames")
    click.echo(f"markers found on {seen} of {n} frames" + (f"; wrote {out_path}" if out_path else ""), err=True)
    return 0


COMMANDS = [pose]
