"""``epipolar calibrate``: one camera from photos of a board."""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from epipolar.calibration.mono import calibrate_camera
from epipolar.calibration.types import (
    CalibrationOptions,
    MonoCalibration,
    VerdictThresholds,
)
from epipolar.cli._common import (
    IMAGE_SIZE,
    ParsedType,
    Table,
    console,
    err_console,
    guard_outputs,
    is_stdout,
    lock_output,
    messages_to_stderr,
    progress_bar,
    status,
    text_output,
)
from epipolar.cli._options import (
    calibration_run_options,
    exclude_option,
    excluded_views,
    fisheye_terms_of,
    fisheye_terms_option,
    grading_options,
    lens_model_option,
    rms_options,
)
from epipolar.core.camera import ImageSize, LensModel
from epipolar.core.files import PathLike
from epipolar.core.quality import Reason, Severity, Verdict
from epipolar.detection.detect import detect_images
from epipolar.detection.types import Detection, DetectionStatus, DetectOptions
from epipolar.io.camera_file import save_camera
from epipolar.sources.images import collect_images
from epipolar.targets.board import Board
from epipolar.targets.points3d import PointTarget

if TYPE_CHECKING:
    from epipolar.calibration.uncertainty_types import UncertaintyMap, UseRegion

VERDICT_STYLE = {"good": "bold green", "usable": "bold yellow", "poor": "bold red"}
SEVERITY_MARK = {Severity.INFO: "[dim]·[/]", Severity.WARNING: "[yellow]![/]", Severity.PROBLEM: "[red]✗[/]"}



def _parse_target(text: str) -> Board | PointTarget:
    from epipolar.targets.points3d import parse_target

    return parse_target(text)


#: ``--board``: a board spec or file, or ``points3d:FILE`` (a 3-D object's points).
TARGET = ParsedType("SPEC", _parse_target)


def uncertainty_summary(umap: UncertaintyMap | None) -> dict | None:
    """The figures of an uncertainty map as the JSON summaries give them (None without a map): the same
    numbers the camera file, the report, the plot title and the verdict show."""
    if umap is None:
        return None
    from epipolar.calibration.uncertainty_types import CORNER_NAMES

    return {"distance_m": umap.distance_m, "region_px": None if umap.region is None else umap.region.to_list(),
            "centre_px": umap.centre_px, "median_px": umap.median_px, "p95_px": umap.p95_px,
            "worst_px": umap.worst_px, "worst_at_px": [float(v) for v in umap.worst_at_px],
            "worst_where": umap.worst_where,
            "corners_px": {k: (None if v != v else float(v)) for k, v in zip(CORNER_NAMES, umap.corner_sigma_px)},
            "outside_fraction": umap.outside_fraction, "outside_where": umap.outside_where}


def uncertainty_rows(umap: UncertaintyMap | None) -> list[tuple[str, str]]:
    """The map's figures as (name, value) rows of the summary tables (the verdict's figures)."""
    if umap is None:
        return []
    where = "" if umap.region is None else f" in {umap.region.text()}"
    at = "at infinity" if umap.distance_m is None else f"at {umap.distance_m:g} m"
    rows = [(f"projection σ ({at}{where})", f"centre {umap.centre_px:.3f}, median {umap.median_px:.3f}, "
             f"p95 {umap.p95_px:.3f} px"),
            ("projection σ worst", f"{umap.worst_px:.3f} px at {umap.worst_where}")]
    if umap.outside_fraction > 0:
        rows.append(("outside the model's field", f"{100 * umap.outside_fraction:.1f} % ({umap.outside_where})"))
    return rows

def calibration_summary(calib: MonoCalibration) -> dict:
    """The machine-readable summary printed by ``--json``."""
    from epipolar.calibration.information import view_influence

    cam = calib.camera
    growth = {v.name: v.growth for v in view_influence(calib)}

    def influence(name: str) -> float | None:
        g = growth.get(name)
        return None if g is None or not g < float("inf") else round(g, 4)

    return {
        "verdict": calib.verdict.value,
        "reasons": [r.to_dict() for r in calib.reasons],
        "model": cam.model.value,
        "image_size": list(cam.image_size.cv),
        "fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy, "skew": cam.skew,
        "fx_std": calib.K_std[0, 0], "fy_std": calib.K_std[1, 1], "cx_std": calib.K_std[0, 2], "cy_std": calib.K_std[1, 2],
        "dist": dict(zip(cam.model.dist_names, cam.dist.tolist())),
        "dist_std": dict(zip(cam.model.dist_names, calib.dist_std.tolist())),
        "rms_px": calib.rms_px, "holdout_rms_px": calib.holdout_rms_px,
        "views_used": calib.n_used, "views_total": len(calib.views),
        "coverage": calib.coverage, "tilt_spread_deg": calib.tilt_spread_deg, "std_method": calib.std_method,
        "uncertainty": uncertainty_summary(calib.uncertainty),
        "views": [{"index": k, "file": v.name, "used": v.used, "rms_px": v.rms_px, "reason": v.reason,
                   "influence": influence(v.name)} for k, v in enumerate(calib.views)],
    }


def print_influence(calib: MonoCalibration) -> None:
    """Each used view's residual and influence, most influential first: the views to keep, and the ones to retake."""
    from epipolar.calibration.information import view_influence

    rows = view_influence(calib)
    if not rows:
        return
    index = {v.name: k for k, v in enumerate(calib.views)}
    t = Table(title="views: residual and influence (how much the worst projection σ grows without the view)",
              show_edge=False)
    for col in ("#", "view", "RMS px", "worst σ without it"):
        t.add_column(col, justify="left" if col == "view" else "right")
    ordered = sorted(rows, key=lambda r: -r.growth)
    for r in ordered if len(ordered) <= 12 else ordered[:6] + ordered[-6:]:
        grow = "undetermined" if not r.growth < float("inf") else f"{r.worst_without_px:.2f} px (×{r.growth:.2f})"
        t.add_row(str(index.get(r.name, "?")), os.path.basename(r.name), "–" if r.rms_px is None else f"{r.rms_px:.3f}",
                  grow)
    console.print(t)


def print_summary(calib: MonoCalibration, output: Path | str) -> None:
    cam = calib.camera
    t = Table(title=f"{cam.model} camera, {cam.image_size} px, board {calib.board.spec}", show_edge=False)
    t.add_column("parameter")
    t.add_column("value", justify="right")
    t.add_column("± 1 std", justify="right")
    t.add_column("unit")
    for name, value, std in (("fx", cam.fx, calib.K_std[0, 0]), ("fy", cam.fy, calib.K_std[1, 1]),
                             ("cx", cam.cx, calib.K_std[0, 2]), ("cy", cam.cy, calib.K_std[1, 2])):
        t.add_row(name, f"{value:.2f}", f"{std:.2f}", "px")
    t.add_row("skew", f"{cam.skew:.2f}", "fixed", "px")
    for name, value, std in zip(cam.model.dist_names, cam.dist, calib.dist_std):
        t.add_row(name, f"{value:+.5f}", f"{std:.5f}" if std > 0 else "fixed", "")
    t.add_row("RMS", f"{calib.rms_px:.3f}", "", "px")
    t.add_row("held-out RMS", "n/a" if calib.holdout_rms_px is None else f"{calib.holdout_rms_px:.3f}", "", "px")
    t.add_row("views used", f"{calib.n_used} of {len(calib.views)}", "", "")
    t.add_row("coverage", f"{100 * calib.coverage:.0f}", "", "% of image")
    t.add_row("tilt spread", f"{calib.tilt_spread_deg:.0f}", "", "deg")
    for figure, text in uncertainty_rows(calib.uncertainty):
        t.add_row(figure, text, "", "")
    console.print(t)
    print_not_used("not used", [f"{os.path.basename(v.name)}: {v.reason}" for v in calib.views if not v.used], output)
    print_influence(calib)
    print_verdict(calib.verdict, calib.reasons)
    console.print(f"wrote {output}")


def print_not_used(title: str, lines: Sequence[str], output: Path | str) -> None:
    """The first 20 of what a calibration left out, one a line, and how many more the file lists (nothing
    when it left out nothing)."""
    if not lines:
        return
    console.print(f"[bold]{title}[/] ({len(lines)}):")
    for line in lines[:20]:
        console.print(f"  {line}", markup=False, highlight=False)
    if len(lines) > 20:
        console.print(f"  … and {len(lines) - 20} more (see {output})")


def print_verdict(verdict: Verdict, reasons: Iterable[Reason]) -> None:
    """The verdict word, then each reason with its severity mark, in plain text."""
    console.print(f"verdict: [{VERDICT_STYLE[verdict.value]}]{verdict.value}[/]")
    for r in reasons:
        console.print(f"  {SEVERITY_MARK[r.severity]} ", end="")
        console.print(r.message, markup=False, highlight=False)


@click.command()
@click.option("--board", "board", type=TARGET, required=True,
              help="Board spec (chessboard:9x6:25mm counts INNER corners) or board file; or points3d:FILE, the "
                   "points of a 3-D calibration object (DLT).")
@click.argument("images", nargs=-1)
@click.option("-o", "--output", type=click.Path(dir_okay=False, allow_dash=True), required=True,
              help="Camera file to write (JSON); '-' writes it to standard output.")
@lens_model_option(help="standard (k1 k2 p1 p2 k3), rational (8), thin-prism (12), tilted (14), fisheye (Kannala-Brandt); "
                   "auto: the richest of rational, standard and standard with k3 held at 0 that the views "
                   "determine (the verdict says which and why).")
@click.option("--fix-aspect-ratio", is_flag=True, help="Constrain fx/fy to its initial value (square pixels).")
@click.option("--fix-principal-point", is_flag=True, help="Keep the principal point at the image centre.")
@click.option("--zero-tangent", is_flag=True, help="No tangential distortion (p1 = p2 = 0).")
@click.option("--fix-k3", is_flag=True,
              help="Keep the radial k3 at 0 (OpenCV's CALIB_FIX_K3, Bouguet's default; Kalibr's radtan has no k3).")
@fisheye_terms_option(auto="the most terms the views determine whose field covers the image (or the lens's "
                          "image circle), from 4 down to 1 (the verdict says which and why).")
@click.option("--folds", type=click.IntRange(min=2), default=10, show_default=True,
              help="k of the k-fold cross-validation behind the held-out RMS.")
@rms_options(usable_note=" (raise it for 4K images)")
@grading_options()
@calibration_run_options(what="calibration")
@click.option("--pixels", "pixels", type=click.Path(dir_okay=False), default=None,
              help="With points3d: a CSV image,id,x,y of the points measured in each image (instead of markers).")
@click.option("--image-size", "image_size", type=IMAGE_SIZE, default=None,
              help="With --pixels: the size of the images the pixels were measured in.")
@exclude_option()
def calibrate(board: Board | PointTarget, images: tuple[str, ...], output: str, model: str, fix_aspect_ratio: bool,
              fix_principal_point: bool, zero_tangent: bool, fix_k3: bool, fisheye_terms: str, folds: int,
              rms_good: float,
              rms_usable: float, use_region: UseRegion | None, distance_m: float | None, fail_on: str | None,
              as_json: bool, workers: int | None, no_cache: bool, report_path: str | None, pixels: str | None,
              image_size: ImageSize | None, exclude: tuple[str, ...], quiet: bool) -> int:
    """Calibrate one camera from photos of a board.

    IMAGES are files, folders or glob patterns, or one capture session folder
    (``epipolar capture``), whose kept images are used. Every image gets an outcome: used, or
    not used with the reason (unreadable, other size, duplicate, no board, partly out of
    view, wrong board size, blurred, outlier). Detections are cached beside the output
    (OUTPUT.detections.jsonl), so an interrupted run resumes without redoing them.

    Lengths in the result are metres: the square size in --board must carry its unit.

    The verdict (good, usable, poor) is one rule for cameras, rigs and arrays: the fit and the
    held-out error, the information in the views, a model richer than they determine, and the
    projection uncertainty over the part of the image you will use (--use-region; the whole
    image by default, its four corners included) at your working distance (--distance). Each
    reason carries its figure; the ones that set the verdict come first.

    \b
    Examples:
      epipolar calibrate --board chessboard:9x6:25mm -o camera.json photos/
      epipolar calibrate --board chessboard:9x6:24.23mm --model fisheye -o fisheye.json 'left*.jpg'
      epipolar calibrate --board charuco:5x7:40mm:30mm:DICT_5X5_100 -o camera.json shots/
      epipolar calibrate --board chessboard:9x6:25mm -o camera.json photos/ --json --fail-on poor
      epipolar calibrate --board chessboard:9x6:25mm -o camera.json photos/ --exclude 3 --exclude IMG_0042.jpg
      epipolar calibrate --board chessboard:9x6:25mm --model auto -o camera.json photos/
      epipolar calibrate --board chessboard:9x6:24.23mm --model fisheye --fisheye-terms auto -o fisheye.json 'left*.jpg'
      epipolar calibrate --board chessboard:9x6:25mm -o camera.json photos/ --use-region 80,60,559,419 --distance 2m
      epipolar calibrate --board points3d:cube.yaml -o camera.json cube_shots/
      epipolar calibrate --board points3d:survey.csv --pixels clicked.csv --image-size 1920x1080 -o camera.json

    With points3d:FILE (a 3-D object: a cube with markers, surveyed points; CSV or YAML with
    id, x, y, z and its units) the camera comes from the Direct Linear Transformation of
    each view, refined with distortion by Levenberg-Marquardt; one view is enough. The
    points are found as ArUco marker corners when the file names a dictionary, else read
    from --pixels. Points in one plane are refused: use a board for a flat target.

    \b
    Exit codes: 0 done, 1 error (message says why), 2 usage, 3 verdict at or below --fail-on.
    """
    to_stdout = is_stdout(output)
    if to_stdout and as_json:
        raise click.UsageError("-o - and --json both write to standard output; give -o a file name")
    out = Path(output)
    terms, auto_terms = fisheye_terms_of(fisheye_terms, model)
    auto = model == "auto" or auto_terms
    if model == "auto" and fix_k3:
        raise click.UsageError("--model auto chooses whether k3 is held at 0 itself; leave --fix-k3 out, or name a model")
    options = CalibrationOptions(
        model=LensModel.STANDARD if model == "auto" else LensModel(model), holdout_folds=folds,
        fix_aspect_ratio=fix_aspect_ratio, fix_principal_point=fix_principal_point, zero_tangent_dist=zero_tangent,
        fix_k3=fix_k3, fisheye_terms=terms,
        thresholds=VerdictThresholds(rms_good_px=rms_good, rms_usable_px=max(rms_usable, rms_good)),
        use_region=use_region, distance_m=distance_m)
    from epipolar.targets.points3d import PointTarget

    if isinstance(board, PointTarget):
        if auto:
            raise click.UsageError(f"{'--model' if model == 'auto' else '--fisheye-terms'} auto chooses among board "
                                   "calibrations; a 3-D object takes a named model")
        if exclude:
            raise click.UsageError("--exclude goes with a board's photos (leave the point out of --pixels instead)")
        return _calibrate_object_files(board, images, pixels, image_size, output, options, as_json=as_json,
                                       fail_on=fail_on, report_path=report_path, quiet=quiet or as_json)
    if pixels is not None or image_size is not None:
        raise click.UsageError("--pixels and --image-size go with a 3-D target (--board points3d:FILE)")
    if not images:
        raise click.UsageError("give the IMAGES (files, folders or globs) to calibrate from")
    paths = session_images(images) or collect_images(images)
    left_out = excluded_views([str(p) for p in paths], exclude)
    cache = None if no_cache or to_stdout else out.with_name(out.stem + ".detections.jsonl")
    manifests = [Path(i) / "manifest.json" for i in images if Path(i).is_dir()]  # a capture session's
    guard_outputs(text_outputs=[output], outputs=[cache, report_path], inputs=[*paths, *manifests])
    with messages_to_stderr(to_stdout), lock_output(output):  # a second run onto this output is refused
        quiet = quiet or as_json
        with progress_bar(f"detecting {board.kind}", len(paths), enabled=not quiet) as advance:
            detections = detect_images(paths, board, options=DetectOptions(), cache=cache, workers=workers,
                                       progress=lambda d: advance())
        detections = exclude_detections(detections, left_out)
        solve = calibrate_camera
        if auto:
            from epipolar.calibration.model_choice import calibrate_auto as solve
        if quiet:
            calib = solve(detections, board, options=options)
        else:
            with status("calibrating") as update:
                calib = solve(detections, board, options=options, progress=update)
        return _save_and_print(calib, output, report_path=report_path, as_json=as_json, fail_on=fail_on,
                               quiet=quiet)


def _save_and_print(calib: MonoCalibration, output: str, *, report_path: str | None, as_json: bool,
                    fail_on: str | None, quiet: bool) -> int:
    """Write the camera file (and the report), print the result, and return the exit code of its verdict."""
    with text_output(output, ".json") as path:
        save_camera(path, calib)
    name = "standard output" if is_stdout(output) else str(output)
    if report_path is not None:
        from epipolar.report.camera import camera_report

        written = write_report_of(report_path, camera_report(calib, title=f"Camera report: {Path(name).name}"))
    show = print_brief if quiet and not as_json else print_summary
    code = finish(calib, name, as_json=as_json, fail_on=fail_on, summary=calibration_summary, show=show)
    if report_path is not None and not as_json and not quiet:
        console.print(f"wrote report {written}")
    return code


def _calibrate_object_files(target: PointTarget, images: tuple[str, ...], pixels: str | None,
                            image_size: ImageSize | None, output: str, options: CalibrationOptions, *,
                            as_json: bool, fail_on: str | None, report_path: str | None, quiet: bool) -> int:
    """A 3-D target: detect (or read) its points, calibrate by DLT and LM, write and print the result."""
    from epipolar.calibration.dlt import calibrate_object
    from epipolar.core.errors import InputError
    from epipolar.detection.points3d import detect_points3d_images
    from epipolar.io.measured_pixels import load_measured_pixels

    if pixels is not None:
        if images:
            raise click.UsageError("with --pixels the measured points are the input: give no IMAGES")
        if image_size is None:
            raise click.UsageError("--pixels needs --image-size WxH: the size of the images the points were measured in")
        inputs = [Path(pixels)]
    else:
        if image_size is not None:
            raise click.UsageError("--image-size goes with --pixels (images say their own size)")
        if not images:
            raise click.UsageError("give the IMAGES of the 3-D object, or its measured points with --pixels")
        if target.dictionary is None:
            raise InputError(f"{target.source}: the 3-D target names no marker dictionary, so its points cannot be "
                             "found in images; add 'dictionary: DICT_...' to it, or give measured pixels with --pixels")
        inputs = collect_images(images)
    guard_outputs(text_outputs=[output], outputs=[report_path], inputs=[*inputs, target.source])
    to_stdout = is_stdout(output)
    if to_stdout and as_json:
        raise click.UsageError("-o - and --json both write to standard output; give -o a file name")
    with messages_to_stderr(to_stdout), lock_output(output):
        if pixels is not None:
            assert image_size is not None  # --pixels needs --image-size, checked above
            detections = load_measured_pixels(pixels, target, image_size=image_size)
        else:
            with status(f"finding the {target.dictionary} markers", enabled=not quiet):
                detections = detect_points3d_images(inputs, target)
        with status("calibrating (DLT, then Levenberg-Marquardt)", enabled=not quiet) as update:
            calib = calibrate_object(detections, target, options=options, progress=update)
        return _save_and_print(calib, output, report_path=report_path, as_json=as_json, fail_on=fail_on,
                               quiet=quiet)


def exclude_detections(detections: list[Detection], left_out: dict[int, str]) -> list[Detection]:
    """The detections with those ``--exclude`` named marked excluded (listed with the reason, never used)."""
    return [d.replace(status=DetectionStatus.EXCLUDED, reason=f"excluded with --exclude {left_out[k]}")
            if k in left_out else d for k, d in enumerate(detections)]


def print_brief(result: Any, output: Path | str) -> None:
    """-q: the verdict and the file, one line."""
    console.print(f"verdict {result.verdict.value}; wrote {output}", markup=False, highlight=False)


def session_images(images: Sequence[str]) -> list[Path] | None:
    """The kept images of a capture session when IMAGES is one session folder, else None."""
    from epipolar.calibration.session import Session, session_folder

    folder = session_folder(images[0]) if len(images) == 1 else None
    return None if folder is None else Session.open(folder).image_paths()


def write_report_of(path: PathLike, html: str) -> Path:
    """Write the report of ``--report``; returns its path."""
    from epipolar.report.html import write_report

    return write_report(path, html)


def finish(result: Any, output: Path | str, *, as_json: bool, fail_on: str | None,
           summary: Callable[[Any], dict[str, Any]], show: Callable[[Any, Path | str], None]) -> int:
    """Print a result (JSON summary or tables) and turn its verdict into the exit code."""
    if as_json:
        click.echo(json.dumps(summary(result), indent=2))
    else:
        show(result, output)
    if fail_on is not None and result.verdict.rank >= Verdict(fail_on).rank:
        if not as_json:
            err_console.print(f"verdict {result.verdict} fails --fail-on {fail_on}")
        return 3
    return 0


COMMANDS = [calibrate]
