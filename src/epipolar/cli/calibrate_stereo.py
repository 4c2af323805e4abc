"""``epipolar calibrate-stereo``: a stereo rig from pairs of board photos."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

import click

from epipolar.calibration.information import pair_influence
from epipolar.calibration.stereo import calibrate_stereo
from epipolar.calibration.stereo_types import (
    IntrinsicsMode,
    StereoCalibration,
    StereoOptions,
    StereoThresholds,
)
from epipolar.calibration.types import CalibrationOptions
from epipolar.cli._common import (
    BOARD,
    LENGTH,
    Table,
    console,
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
)
from epipolar.cli._vocabulary import Command, deprecated, output_option, stereo_inputs, stereo_sources
from epipolar.cli.calibrate import (
    exclude_detections,
    finish,
    print_brief,
    print_verdict,
    uncertainty_rows,
    uncertainty_summary,
    write_report_of,
)
from epipolar.core.camera import LensModel
from epipolar.core.errors import InputError
from epipolar.core.files import write_image
from epipolar.detection.detect import detect_images
from epipolar.detection.types import DetectOptions
from epipolar.io.camera_file import load_camera
from epipolar.io.rig_file import save_rig
from epipolar.sources.images import IMAGE_SUFFIXES
from epipolar.sources.pairs import PairLayout, pair_files, pair_side_by_side
from epipolar.sources.videos import extract_pairs, pair_videos
from epipolar.targets.board import Board

INTRINSICS_HELP = {
    "refine": "start from each camera's own calibration and refine everything together (default)",
    "fixed": "keep each camera's own calibration; solve only for the pose between them",
    "same-focal": "refine, with one focal length for both (two identical cameras and lenses only)",
}

if TYPE_CHECKING:
    from collections.abc import Sequence

    from epipolar.calibration.uncertainty_types import UseRegion
    from epipolar.sources.pairs import StereoPair


def _is_video(path: str) -> bool:
    p = Path(path)
    return p.is_file() and p.suffix.lower() not in IMAGE_SUFFIXES


def stereo_summary(calib: StereoCalibration) -> dict:
    """The machine-readable summary printed by ``--json``."""
    rig = calib.rig
    return {
        "verdict": calib.verdict.value,
        "reasons": [r.to_dict() for r in calib.reasons],
        "baseline_m": rig.baseline_m, "baseline_std_m": calib.baseline_std_m,
        "t_right_from_left_m": rig.right_from_left.t.tolist(),
        "rotation_deg": float(rig.right_from_left.angle * 180 / 3.141592653589793),
        "rotation_std_deg": calib.rotation_std_deg,
        "rms_px": calib.rms_px,
        "epipolar_error_px": calib.epipolar_error_px.to_dict(),
        "vertical_error_px": calib.vertical_error_px.to_dict(),
        "pairs_used": calib.n_used, "pairs_total": len(calib.pairs),
        "depth_uncertainty": [{"range_m": d.range_m, "sigma_m": d.sigma_m} for d in calib.depth_uncertainty],
        "left_uncertainty": uncertainty_summary(calib.left_uncertainty),
        "right_uncertainty": uncertainty_summary(calib.right_uncertainty),
        "pairs": [{"index": k, "left": p.left_name, "right": p.right_name, "used": p.used, "reason": p.reason,
                   "rms_px": p.rms_px, "influence_left": _round(g[0]), "influence_right": _round(g[1])}
                  for k, (p, g) in enumerate(zip(calib.pairs, pair_influence(calib)))],
    }


def _round(x: float | None) -> float | None:
    return None if x is None else round(x, 4)


def print_stereo_summary(calib: StereoCalibration, output: Path | str) -> None:
    rig = calib.rig
    t = Table(title=f"stereo rig: {rig.left.model} cameras, {rig.left.image_size} px", show_edge=False)
    t.add_column("figure")
    t.add_column("value", justify="right")
    t.add_column("± 1 std", justify="right")
    tx, ty, tz = rig.right_from_left.t
    t.add_row("baseline", f"{1000 * rig.baseline_m:.2f} mm", f"{1000 * calib.baseline_std_m:.2f} mm")
    t.add_row("t right_from_left", f"({1000 * tx:.1f}, {1000 * ty:.1f}, {1000 * tz:.1f}) mm", "")
    t.add_row("rotation", f"{rig.right_from_left.angle * 57.29577951308232:.3f}°", f"{calib.rotation_std_deg:.3f}°")
    for side, cam in (("left", rig.left), ("right", rig.right)):
        t.add_row(f"{side} fx fy", f"{cam.fx:.2f} {cam.fy:.2f} px", "")
        t.add_row(f"{side} cx cy", f"{cam.cx:.2f} {cam.cy:.2f} px", "")
    t.add_row("stereo RMS", f"{calib.rms_px:.3f} px", "")
    e, v = calib.epipolar_error_px, calib.vertical_error_px
    t.add_row("epipolar error", f"mean {e.mean:.3f}, p95 {e.p95:.3f} px", "")
    t.add_row("rectified |Δy|", f"median {v.median:.3f}, p95 {v.p95:.3f} px", "")
    t.add_row("pairs used", f"{calib.n_used} of {len(calib.pairs)}", "")
    for side, umap in (("left", calib.left_uncertainty), ("right", calib.right_uncertainty)):
        for figure, text in uncertainty_rows(umap):
            t.add_row(f"{side} {figure}", text, "")
    console.print(t)
    if calib.depth_uncertainty:
        d = Table(title=f"depth uncertainty (disparity noise {calib.disparity_sigma_px:g} px assumed)",
                  show_edge=False)
        for col in ("range", "disparity", "± depth", "from disparity", "from calibration"):
            d.add_column(col, justify="right")
        for row in calib.depth_uncertainty:
            d.add_row(f"{row.range_m:g} m", f"{row.disparity_px:.1f} px", _length(row.sigma_m),
                      _length(row.sigma_disparity_m), _length(row.sigma_calibration_m))
        console.print(d)
    skipped = [p for p in calib.pairs if not p.used]
    if skipped:
        console.print(f"[bold]pairs not used[/] ({len(skipped)}):")
        for p in skipped[:20]:
            console.print(f"  {os.path.basename(p.left_name)} / {os.path.basename(p.right_name)}: {p.reason}",
                          markup=False, highlight=False)
    growth = pair_influence(calib)
    ranked = sorted(((max(g for g in pair if g is not None), k) for k, pair in enumerate(growth)
                     if any(g is not None for g in pair)), reverse=True)
    if ranked:
        words = ", ".join(f"#{k} {os.path.basename(calib.pairs[k].left_name)} ×{g:.2f}" for g, k in ranked[:3])
        console.print(f"most influential pairs (a camera's worst projection σ without them): {words}",
                      markup=False, highlight=False)
    print_verdict(calib.verdict, calib.reasons)
    console.print(f"wrote {output}")


def _length(m: float) -> str:
    return f"{1000 * m:.1f} mm" if m < 1 else f"{m:.2f} m"


def _image_inputs(inputs: tuple[str, ...], sbs: bool, old_left: tuple[str, ...],
                  old_right: tuple[str, ...]) -> tuple[list[str], list[str]]:
    """The left and right images (files, folders, globs, a video each), or the side-by-side ones with --sbs."""
    if old_left or old_right:
        deprecated("--left/--right IMAGES", "LEFT RIGHT (positional)")
        if inputs:
            raise click.UsageError("give the images as LEFT RIGHT or with the old --left/--right, not both")
        if sbs and old_right:
            raise click.UsageError("--sbs takes the side-by-side images alone (each holds both views); no right ones")
        if not sbs and not (old_left and old_right):
            raise click.UsageError("give the left and the right images (or --sbs for side-by-side images)")
        return list(old_left), list(old_right)
    if sbs:
        if not inputs:
            raise click.UsageError("give the side-by-side images (with --sbs each holds both views)")
        return list(inputs), []
    left, right = stereo_sources(inputs, sbs)
    return [left], [right] if right is not None else []


@click.command("calibrate-stereo", cls=Command, fold=("--left", "--right"), flags={"--split": ("sbs", "--sbs")})
@click.option("--board", "board", type=BOARD, required=True, help="Board spec (chessboard counts INNER corners).")
@stereo_inputs(sbs_help="Each input holds both views side by side (left view in the left half): give them all "
                        "(files, folders or globs) and no RIGHT.")
@click.option("--left", "old_left", multiple=True, hidden=True)
@click.option("--right", "old_right", multiple=True, hidden=True)
@output_option("Rig file to write (JSON); '-' writes it to standard output.", required=True, allow_dash=True)
@click.option("--every", type=click.IntRange(min=1), default=15, show_default=True,
              help="With two videos: use every n-th frame pair.")
@click.option("--model", type=click.Choice([m.value for m in LensModel]), default="standard", show_default=True)
@click.option("--fix-k3", is_flag=True, help="Keep each camera's radial k3 at 0 (OpenCV's CALIB_FIX_K3).")
@fisheye_terms_option(auto="each camera the most terms its own views determine whose field covers its image "
                          "circle, as calibrate --fisheye-terms auto chooses them (the verdict says which and why).")
@click.option("--intrinsics", type=click.Choice([m.value for m in IntrinsicsMode]), default="refine",
              show_default=True, help="; ".join(f"{k}: {v}" for k, v in INTRINSICS_HELP.items()))
@click.option("--left-camera", type=click.Path(dir_okay=False), default=None,
              help="Use this camera file for the left camera, fixed (skips its mono calibration).")
@click.option("--right-camera", type=click.Path(dir_okay=False), default=None,
              help="Use this camera file for the right camera, fixed.")
@click.option("--expect-baseline", type=LENGTH, default=None,
              help="The baseline you built, e.g. 40cm; a solved baseline more than 5 %% off is a problem.")
@click.option("--alpha", type=click.FloatRange(0, 1), default=0.0, show_default=True,
              help="Rectification: 0 keeps valid pixels only, 1 keeps every source pixel.")
@grading_options()
@calibration_run_options(what="rig")
@exclude_option(what="pair")
def calibrate_stereo_cmd(board: Board, inputs: tuple[str, ...], sbs: bool, old_left: tuple[str, ...],
                         old_right: tuple[str, ...], output: str, every: int, model: str, fix_k3: bool,
                         fisheye_terms: str, intrinsics: str, left_camera: str | None, right_camera: str | None,
                         expect_baseline: float | None, alpha: float, use_region: UseRegion | None,
                         distance_m: float | None, fail_on: str | None, as_json: bool,
                         workers: int | None, no_cache: bool, report_path: str | None, exclude: tuple[str, ...],
                         quiet: bool) -> int:
    """Calibrate a stereo rig from pairs of board photos, and check that it holds together.

    LEFT and RIGHT are the two cameras' images (folders, quoted globs or files) or two videos.
    Each camera is calibrated on its own first (or taken from --left-camera/--right-camera,
    fixed), then the pose between them is solved. Pairs are matched by the number in the
    file names (left01.jpg with right01.jpg), else by sorted order. Pairs whose relative
    pose disagrees with the rest are dropped and reported. The result says, in plain words,
    how far to trust the rig: stereo RMS, epipolar error, rectified vertical error (the
    error that breaks depth), the spread of the per-pair poses, the baseline, and depth
    uncertainty versus range. The verdict is never better than either camera's graded alone
    by the same rule as 'epipolar calibrate' (over --use-region, at --distance).

    \b
    Examples:
      epipolar calibrate-stereo --board chessboard:9x6:25mm -o rig.json 'left*.jpg' 'right*.jpg'
      epipolar calibrate-stereo --board chessboard:9x6:24.23mm --model fisheye --fisheye-terms auto -o rig.json \\
          'imgs/left*.jpg' 'imgs/right*.jpg'
      epipolar calibrate-stereo --board chessboard:9x6:25mm -o rig.json --sbs sbs/
      epipolar calibrate-stereo --board chessboard:9x6:25mm -o rig.json L.mp4 R.mp4 --every 30
      epipolar calibrate-stereo --board chessboard:9x6:25mm -o rig.json 'l*.jpg' 'r*.jpg' --exclude 4
      epipolar calibrate-stereo --board chessboard:9x6:25mm -o rig.json L/ R/ \\
          --left-camera left.json --right-camera right.json --expect-baseline 40cm --fail-on poor

    \b
    Exit codes: 0 done, 1 error, 2 usage, 3 verdict at or below --fail-on.
    """
    left, right = _image_inputs(inputs, sbs, old_left, old_right)
    terms, auto_terms = fisheye_terms_of(fisheye_terms, model)
    to_stdout = is_stdout(output)
    if to_stdout and as_json:
        raise click.UsageError("-o - and --json both write to standard output; give -o a file name")
    out = Path(output) if not to_stdout else Path("rig.json")
    frames_dir = out.with_name(out.stem + ".frames")
    with contextlib.ExitStack() as scratch:
        if to_stdout:  # no folder beside a file on standard output: the frames live as long as the command
            frames_dir = Path(scratch.enter_context(tempfile.TemporaryDirectory(prefix="epipolar-frames-")))
        guard_outputs(text_outputs=[output], outputs=[report_path],
                      inputs=[*left, *right, left_camera, right_camera], folders=[frames_dir])
        scratch.enter_context(lock_output(output))  # a second run onto this output (and its frames) is refused
        if sbs:
            pairs = pair_side_by_side(list(left))
        else:
            if len(left) == 1 and len(right) == 1 and _is_video(left[0]) and _is_video(right[0]):
                with status("reading the videos", enabled=not quiet):
                    pairs = extract_pairs(pair_videos(left[0], right[0], every_n=every), frames_dir)
                if not pairs:
                    raise InputError(f"no frame pairs could be read from {left[0]} and {right[0]}")
            else:
                pairs = pair_files(list(left), list(right))
        if any(p.layout is PairLayout.SIDE_BY_SIDE for p in pairs):
            pairs = _split_to_files(pairs, frames_dir)
        left_paths = [p.left_path for p in pairs]
        right_paths = [p.right_path for p in pairs]
        left_out = excluded_views([str(p) for p in left_paths], exclude, what="pair",
                                  also=[str(p) for p in right_paths])
        caches = {side: None if no_cache or to_stdout else out.with_name(f"{out.stem}.{side}.detections.jsonl")
                  for side in ("left", "right")}
        guard_outputs(text_outputs=[output], outputs=[report_path, *caches.values()],
                      inputs=[*left_paths, *right_paths, left_camera, right_camera])
        quiet = quiet or as_json
        detections = {}
        with messages_to_stderr(to_stdout):
            for side, paths in (("left", left_paths), ("right", right_paths)):
                with progress_bar(f"detecting ({side})", len(paths), enabled=not quiet) as advance:
                    detections[side] = exclude_detections(
                        detect_images(paths, board, options=DetectOptions(), cache=caches[side], workers=workers,
                                      progress=lambda d: advance()), left_out)
            options = StereoOptions(model=LensModel(model), intrinsics=IntrinsicsMode(intrinsics), alpha=alpha,
                                    expect_baseline_m=expect_baseline, thresholds=StereoThresholds(),
                                    mono=CalibrationOptions(model=LensModel(model), fix_k3=fix_k3,
                                                            fisheye_terms=terms, use_region=use_region,
                                                            distance_m=distance_m),
                                    choose_fisheye_terms=auto_terms)
            cams = {k: (load_camera(v) if v else None) for k, v in (("left", left_camera), ("right", right_camera))}
            with status("calibrating the rig", enabled=not quiet) as update:
                calib = calibrate_stereo(detections["left"], detections["right"], board, options=options,
                                         left_camera=cams["left"], right_camera=cams["right"], progress=update)
            with text_output(output, ".json") as path:
                save_rig(path, calib)
            if report_path is not None:
                from epipolar.report.rig import (
                    rig_report,  # matplotlib loads only when a report is asked for
                )

                written = write_report_of(report_path, rig_report(calib, title=f"Stereo rig report: {out.name}"))
            show = print_brief if quiet and not as_json else print_stereo_summary
            code = finish(calib, "standard output" if to_stdout else out, as_json=as_json, fail_on=fail_on,
                          summary=stereo_summary, show=show)
            if report_path is not None and not as_json and not quiet:
                console.print(f"wrote report {written}")
        return code


def _split_to_files(pairs: Sequence[StereoPair], folder: Path) -> list[StereoPair]:
    """Side-by-side images become left/right files (so detection caches and reports name them)."""

    from epipolar.sources.pairs import StereoPair

    out = []
    for k, pair in enumerate(pairs):
        left_img, right_img = pair.load()
        paths = []
        for side, img in (("left", left_img), ("right", right_img)):
            paths.append(write_image(folder / f"{side}_{k:06d}.png", img))
        out.append(StereoPair(paths[0], paths[1], PairLayout.FILES, k))
    return out


COMMANDS = [calibrate_stereo_cmd]
