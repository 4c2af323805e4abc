"""``epipolar calibrate-array`` (several cameras in one joint solve) and ``epipolar extract-rig`` (a stereo
rig file from two cameras of an array)."""

from __future__ import annotations

import math
import os
import re
from pathlib import Path
from typing import TYPE_CHECKING

import click

from epipolar.calibration.array_types import (
    ArrayCalibration,
    ArrayOptions,
    ArraySolver,
    ArrayThresholds,
    check_camera_name,
    pose_name,
)
from epipolar.calibration.types import CalibrationOptions, VerdictThresholds
from epipolar.cli._common import BOARD, Table, console, guard_outputs, progress_bar, status
from epipolar.cli._options import calibration_run_options, grading_options, rms_options
from epipolar.cli._vocabulary import QUIET, Command, deprecated, output_option
from epipolar.cli.calibrate import finish, print_brief, print_verdict, uncertainty_summary, write_report_of
from epipolar.core.camera import LensModel
from epipolar.core.errors import InputError
from epipolar.detection.detect import detect_images
from epipolar.detection.types import DetectOptions
from epipolar.io.array_file import open_array, save_array
from epipolar.io.rig_file import save_rig
from epipolar.sources.arrays import match_array_files
from epipolar.targets.board import Board

_CAMERA_INPUT = re.compile(r"^[A-Za-z][A-Za-z0-9_-]*=")

if TYPE_CHECKING:
    from epipolar.calibration.uncertainty_types import UseRegion


def _split(text: str, option: str) -> tuple[str, str]:
    name, sep, value = str(text).partition("=")
    shown = f"{option} {text!r}" if option else repr(text)
    if not sep or not value.strip():
        raise click.UsageError(f"{shown}: expected NAME=VALUE, e.g. {option + ' ' if option else ''}c1='cam1/*.png'")
    try:
        return check_camera_name(name.strip(), shown), value.strip()
    except InputError as exc:
        raise click.UsageError(str(exc)) from None


def _cameras_and_session(inputs: tuple[str, ...], old: tuple[str, ...]) -> tuple[list[str], str | None]:
    """The NAME=IMAGES inputs (and the old --camera ones), or the one SESSION folder."""
    if old:
        deprecated("--camera NAME=IMAGES", "NAME=IMAGES (positional)")
    cameras = [i for i in inputs if _CAMERA_INPUT.match(i)] + list(old)
    others = [i for i in inputs if not _CAMERA_INPUT.match(i)]
    if others and cameras:
        raise click.UsageError(f"give a capture SESSION or NAME=IMAGES for each camera, not both (got {others[0]!r} "
                               "beside NAME=IMAGES)")
    if len(others) > 1:
        raise click.UsageError(f"give one capture SESSION folder, got {len(others)}: {' '.join(others[:3])}; or name "
                               "each camera's images: c1='cam1/*.png' c2='cam2/*.png'")
    return cameras, others[0] if others else None


def _frames(cameras: list[str], session: str | None) -> list[dict[str, Path]]:
    if session is not None:
        from epipolar.calibration.session import Session, session_folder

        folder = session_folder(session)
        if folder is None:
            raise InputError(f"{session}: not a capture session folder (no manifest.json); give each camera's images "
                             "as NAME=IMAGES")
        s = Session.open(folder)
        names = [check_camera_name(c, f"session camera {c!r}") for c in s.cameras]
        if len(names) < 2:
            raise InputError(f"{session}: the session has one camera ({', '.join(names)}); calibrate it with "
                             "`epipolar calibrate`")
        paths = {n: s.image_paths(n) for n in names}
        return [{n: paths[n][j] for n in names} for j in range(len(paths[names[0]]))]
    if len(cameras) < 2:
        raise click.UsageError("give two or more cameras: c1='cam1/*.png' c2='cam2/*.png' ...")
    inputs: dict[str, list[str]] = {}
    for item in cameras:
        name, pattern = _split(item, "")
        if name in inputs:
            raise click.UsageError(f"the camera name {name!r} is used twice; give each camera once "
                                   "(a glob pattern can match several folders)")
        inputs[name] = [pattern]
    return match_array_files(inputs)


def _models(values: tuple[str, ...]) -> tuple[LensModel, dict[str, LensModel]]:
    default, per = LensModel.STANDARD, {}
    for v in values:
        if "=" in v:
            name, model = _split(v, "--model")
            if name in per:
                raise click.UsageError(f"--model: camera {name!r} is given a model twice")
            per[name] = LensModel.parse(model)
        else:
            default = LensModel.parse(v)
    return default, per


def array_summary(calib: ArrayCalibration) -> dict:
    """The machine-readable summary printed by ``--json``."""
    ref = calib.reference
    return {
        "verdict": calib.verdict.value, "reasons": [r.to_dict() for r in calib.reasons], "rms_px": calib.rms_px,
        "reference": ref, "std_method": calib.std_method, "solver": calib.solver, "view_fit_ratio": calib.view_fit_ratio,
        "cameras": [{"name": c.name, "model": c.camera.model.value, "fx": c.camera.fx, "fy": c.camera.fy,
                     "cx": c.camera.cx, "cy": c.camera.cy, "rms_px": c.rms_px, "mono_rms_px": c.mono_rms_px,
                     "n_views": c.n_views, "n_shared_views": c.n_shared_views,
                     "uncertainty": uncertainty_summary((c.mono or c.calibration).uncertainty)}
                    for c in calib.cameras],
        "poses": {pose_name(c.name, ref): {"t_m": c.cam_from_ref.t.tolist(), "t_std_m": c.t_std_m.tolist(),
                                           "rotation_deg": math.degrees(c.cam_from_ref.angle),
                                           "rotation_std_deg": c.rotation_std_deg,
                                           "translation_std_m": c.translation_std_m}
                  for c in calib.cameras if c.name != ref},
        "pairs": [{"cameras": [p.a, p.b], "n_shared_views": p.n_shared_views, "rms_px": p.rms_px,
                   "epipolar_error_px": p.epipolar_error_px.to_dict(), "baseline_m": p.baseline_m,
                   "baseline_std_m": p.baseline_std_m, "rotation_std_deg": p.rotation_std_deg,
                   "pose_spread_ratio": p.pose_spread_ratio}
                  for p in calib.pairs],
    }


def _f(v: float, fmt: str) -> str:
    return format(v, fmt) if math.isfinite(v) else "n/a"


def print_array_summary(calib: ArrayCalibration, output: Path | str) -> None:
    t = Table(title=f"camera array: {len(calib.cameras)} cameras, reference {calib.reference}, "
                    f"joint RMS {calib.rms_px:.3f} px, view fit ratio {_f(calib.view_fit_ratio, '.2f')}", show_edge=False)
    for col in ("camera", "model", "size", "fx fy px", "cx cy px", "RMS joint", "RMS alone", "views", "shared"):
        t.add_column(col, justify="left" if col in ("camera", "model") else "right")
    for c in calib.cameras:
        cam = c.camera
        t.add_row(c.name, cam.model.value, str(cam.image_size), f"{cam.fx:.1f} {cam.fy:.1f}", f"{cam.cx:.1f} {cam.cy:.1f}",
                  f"{c.rms_px:.3f}", _f(c.mono_rms_px, ".3f"), str(c.n_views), str(c.n_shared_views))
    console.print(t)
    p = Table(title="poses (metres in files; mm here)", show_edge=False)
    for col in ("pose", "t (mm)", "|t| mm", "± mm", "rotation", "± deg"):
        p.add_column(col, justify="right")
    for c in calib.cameras:
        if c.name == calib.reference:
            continue
        tx, ty, tz = 1000 * c.cam_from_ref.t
        p.add_row(pose_name(c.name, calib.reference), f"({tx:.1f}, {ty:.1f}, {tz:.1f})",
                  f"{1000 * float(math.hypot(*c.cam_from_ref.t)):.2f}", f"{1000 * c.translation_std_m:.2f}",
                  f"{math.degrees(c.cam_from_ref.angle):.3f}°", f"{c.rotation_std_deg:.4f}")
    console.print(p)
    if calib.pairs:
        q = Table(title="pairs that shared views", show_edge=False)
        for col in ("pair", "shared views", "RMS px", "epipolar mean px", "baseline mm", "rotation ± deg",
                    "pose spread / noise"):
            q.add_column(col, justify="right")
        for pr in calib.pairs:
            q.add_row(f"{pr.a}–{pr.b}", str(pr.n_shared_views), _f(pr.rms_px, ".3f"),
                      _f(pr.epipolar_error_px.mean, ".3f"),
                      f"{1000 * pr.baseline_m:.2f} ± {1000 * pr.baseline_std_m:.2f}", _f(pr.rotation_std_deg, ".4f"),
                      _f(pr.pose_spread_ratio, ".1f"))
        console.print(q)
    skipped = [(c.name, v) for c in calib.cameras for v in c.calibration.views if not v.used]
    if skipped:
        console.print(f"[bold]views not used[/] ({len(skipped)}):")
        for name, v in skipped[:20]:
            console.print(f"  {name} {os.path.basename(v.name)}: {v.reason}", markup=False, highlight=False)
        if len(skipped) > 20:
            console.print(f"  … and {len(skipped) - 20} more (see {output})")
    print_verdict(calib.verdict, calib.reasons)
    console.print(f"wrote {output}")


@click.command("calibrate-array", cls=Command)
@click.argument("inputs", nargs=-1, metavar="NAME=IMAGES... | SESSION")
@click.option("--board", "board", type=BOARD, required=True, help="Board spec (chessboard counts INNER corners).")
@click.option("--camera", "old_cameras", multiple=True, hidden=True)
@output_option("Array file to write (JSON).", required=True)
@click.option("--model", "models", multiple=True, metavar="MODEL|NAME=MODEL",
              help="Lens model of every camera (standard, rational, thin-prism, tilted, fisheye), or of one: "
                   "--model c3=fisheye. Repeatable.")
@click.option("--reference", default=None, metavar="NAME", help="The camera the poses are given from (default: the first).")
@click.option("--solver", type=click.Choice([s.value for s in ArraySolver]), default="least-squares",
              show_default=True, help="The joint solve: epipolar's bundle adjustment, or OpenCV 5's calibrateMultiview.")
@click.option("--folds", type=click.IntRange(min=2), default=10, show_default=True,
              help="k of the k-fold cross-validation of each camera's own calibration.")
@click.option("--jackknife", type=click.IntRange(min=0), default=10, show_default=True,
              help="Groups of frames left out in turn to measure the poses' spread (0: formal standard deviations).")
@click.option("--fix-principal-point", is_flag=True, help="Keep every principal point at its image centre.")
@click.option("--zero-tangent", is_flag=True, help="No tangential distortion (p1 = p2 = 0).")
@rms_options()
@grading_options()
@calibration_run_options(what="array")
def calibrate_array_cmd(inputs: tuple[str, ...], board: Board, old_cameras: tuple[str, ...], output: str,
                        models: tuple[str, ...], reference: str | None, solver: str, folds: int, jackknife: int,
                        fix_principal_point: bool, zero_tangent: bool, rms_good: float, rms_usable: float,
                        use_region: UseRegion | None, distance_m: float | None, fail_on: str | None, as_json: bool,
                        workers: int | None, no_cache: bool, report_path: str | None, quiet: bool) -> int:
    """Calibrate an array of cameras in one joint solve: intrinsics, poses and board poses together.

    Each camera is calibrated alone first, then one bundle adjustment refines everything.
    The cameras need not all see the board at once: the starting poses are chained through
    the views they share (the best-connected path from the reference); a camera that shares
    no views with the rest is an error that names it and says which views would connect it.
    Each camera is NAME=IMAGES (a file, folder or quoted glob; the first is the reference
    unless --reference says otherwise). Images are matched across cameras by the number in
    their names, else by order. A capture session folder of several cameras (SESSION) may
    stand instead.

    The file holds every camera (as a camera file does), each pose <camera>_from_<reference>
    in metres with standard deviations, each pair's RMS and epipolar error, and the verdict:
    never better than its worst pair, or its worst camera graded alone by the rule of
    'epipolar calibrate' (over --use-region, at --distance).

    \b
    Examples:
      epipolar calibrate-array --board chessboard:9x6:25mm -o array.json \\
          c1='cam1/*.png' c2='cam2/*.png' c3='cam3/*.png'
      epipolar calibrate-array --board charuco:20x20:4mm:3.2mm:DICT_4X4_1000 -o array.json \\
          c1='1/cal*.jpg' c2='2/cal*.jpg' c3='3/cal*.jpg' --report array.html
      epipolar calibrate-array --board chessboard:9x6:25mm --model c3=fisheye -o array.json session/

    \b
    Exit codes: 0 done, 1 error, 2 usage, 3 verdict at or below --fail-on.
    """
    out = Path(output)
    default_model, per_model = _models(models)
    frames = _frames(*_cameras_and_session(inputs, old_cameras))
    names = list(frames[0]) if frames else []
    if not frames:
        raise InputError("no frames: the cameras hold no images")
    caches = [] if no_cache else [out.with_name(f"{out.stem}.{n}.detections.jsonl") for n in names]
    guard_outputs(outputs=[out, report_path, *caches], inputs=[p for f in frames for p in f.values()])
    detections = {}
    for n in names:
        paths = [f[n] for f in frames]
        cache = None if no_cache else out.with_name(f"{out.stem}.{n}.detections.jsonl")
        with progress_bar(f"detecting ({n})", len(paths), enabled=not (as_json or quiet)) as advance:
            detections[n] = detect_images([str(p) for p in paths], board, options=DetectOptions(), cache=cache,
                                          workers=workers, progress=lambda d: advance())
    th = VerdictThresholds(rms_good_px=rms_good, rms_usable_px=max(rms_usable, rms_good))
    options = ArrayOptions(
        model=default_model, models=per_model, reference=reference, solver=ArraySolver(solver), jackknife_groups=jackknife,
        mono=CalibrationOptions(model=default_model, holdout_folds=folds, fix_principal_point=fix_principal_point,
                                zero_tangent_dist=zero_tangent, thresholds=th, use_region=use_region,
                                distance_m=distance_m),
        thresholds=ArrayThresholds(rms_good_px=rms_good, rms_usable_px=max(rms_usable, rms_good)))
    from epipolar.calibration.array import calibrate_array  # the joint solve (SciPy) loads when it runs

    with status("calibrating the array", enabled=not quiet) as update:
        calib = calibrate_array(detections, board, options=options, progress=update)
    save_array(out, calib)
    if report_path is not None:
        from epipolar.report.array import array_report

        written = write_report_of(report_path, array_report(calib, title=f"Camera array report: {out.name}"))
    code = finish(calib, out, as_json=as_json, fail_on=fail_on, summary=array_summary,
                  show=print_brief if quiet else print_array_summary)
    if report_path is not None and not as_json and not quiet:
        console.print(f"wrote report {written}")
    return code


@click.command("extract-rig")
@click.argument("array_json", type=click.Path(dir_okay=False))
@click.option("--left", required=True, metavar="NAME", help="The camera that becomes the rig's left camera.")
@click.option("--right", required=True, metavar="NAME", help="The camera that becomes the rig's right camera.")
@click.option("-o", "--output", type=click.Path(dir_okay=False), required=True, help="Rig file to write (JSON).")
@click.option("--alpha", type=click.FloatRange(0, 1), default=0.0, show_default=True,
              help="Rectification: 0 keeps valid pixels only, 1 keeps every source pixel.")
@QUIET
def extract_rig(array_json: str, left: str, right: str, output: str, alpha: float, quiet: bool) -> int:
    """Write a stereo rig file (with its rectification) from two cameras of an array file.

    The rig is right_from_left = <right>_from_<reference> · inverse(<left>_from_<reference>),
    with both cameras as the joint solve left them; depth, run mode and tracking read it as
    any rig file. The left camera is the one the depth maps are given in.

    \b
    Examples:
      epipolar extract-rig array.json --left c1 --right c2 -o rig.json
    """
    out = Path(output)
    guard_outputs(outputs=[out], inputs=[array_json])
    array = open_array(array_json)
    setup = array.rig(left, right, alpha=alpha)  # with the pair's pose σ, when the two shared views
    rig, rect = setup.rig, setup.rectification
    save_rig(out, setup)
    pair = array.calibration.pair(left, right)
    std = (f" ± {1000 * pair.baseline_std_m:.2f} mm, rotation ± {pair.rotation_std_deg:.4f}°" if pair is not None
           else " mm")
    shared = (f", {pair.n_shared_views} shared views" if pair is not None else
              f"; {left} and {right} shared no views: their pose comes through the other cameras (no pose σ written)")
    if quiet:
        click.echo(f"wrote {out}")
        return 0
    click.echo(f"wrote {out}: {left} (left) and {right} (right), baseline {1000 * rig.baseline_m:.2f}{std}, "
               f"rectified ({'vertical' if rect.vertical else 'horizontal'}){shared}")
    return 0


COMMANDS = [calibrate_array_cmd, extract_rig]
