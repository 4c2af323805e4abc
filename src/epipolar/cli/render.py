"""``epipolar render``: synthetic calibration images with known truth."""

from __future__ import annotations

import math
from pathlib import Path

import click

from epipolar.cli._common import BOARD, IMAGE_SIZE, LENGTH, guard_outputs, progress_bar
from epipolar.cli._vocabulary import QUIET, Command, output_option
from epipolar.core.camera import ImageSize, LensModel
from epipolar.synth.calibration_sets import render_calibration_set
from epipolar.synth.cameras import demo_camera, demo_rig
from epipolar.synth.options import RenderOptions
from epipolar.synth.stereo_sets import render_stereo_set
from epipolar.targets.board import Board


@click.command(cls=Command, renamed={"--out": "--output"})
@click.option("--board", "board", type=BOARD, required=True, help="Board spec or board file.")
@output_option("Folder for the images and truth.json (created if missing).", required=True, dir_okay=True,
               file_okay=False, dest="out_dir")
@click.option("--model", type=click.Choice([m.value for m in LensModel]), default=LensModel.STANDARD.value,
              show_default=True, help="Lens model of the demo camera.")
@click.option("--views", type=click.IntRange(min=1), default=20, show_default=True,
              help="Number of views (of pairs with --stereo).")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Seed of the poses, background, lighting and noise.")
@click.option("--size", "image_size", type=IMAGE_SIZE, default="1280x960", show_default=True,
              help="Image size, width x height.")
@click.option("--noise", type=click.FloatRange(min=0, max=255), default=1.0, show_default=True,
              help="Gaussian noise, grey levels (0..255).")
@click.option("--blur", type=click.FloatRange(min=0, max=50), default=0.0, show_default=True,
              help="Gaussian blur, pixels.")
@click.option("--supersample", type=click.IntRange(1, 16), default=4, show_default=True,
              help="Anti-aliasing samples per pixel along each axis.")
@click.option("--partial", is_flag=True, help="Allow views that show only part of the board.")
@click.option("--stereo", is_flag=True,
              help="Render stereo pairs through a demo rig of two different cameras "
                   "(left_000.png, right_000.png, ...).")
@click.option("--baseline", "baseline_m", type=LENGTH, default=None,
              help="Distance between the rig's cameras, with a unit (needs --stereo).  [default: 12cm]")
@click.option("--array", "array", type=click.Choice(["ring", "bar"]), default=None,
              help="Render a camera array instead: ring (4 cameras looking inwards, neighbours share views) or bar "
                   "(3 cameras side by side); c1/frame_000.png, c2/frame_000.png, ... (--views frames).")
@QUIET
def render(board: Board, out_dir: str, model: str, views: int, seed: int, image_size: ImageSize, noise: float,
           blur: float, supersample: int, partial: bool, stereo: bool, baseline_m: float | None, array: str | None,
           quiet: bool) -> None:
    """Render synthetic calibration images through a known camera, with the truth.

    Writes view_000.png, view_001.png, ... and truth.json (the camera, the board, each
    view's pose and the true pixel position of every visible board point), so a
    calibration or a detector can be checked against known answers.

    \b
    Examples:
      epipolar render --board chessboard:9x6:25mm -o synth/
      epipolar render --board charuco:5x7:40mm:30mm:DICT_5X5_100 -o synth/ --partial
      epipolar render --board circles:4x11:20mm:asym -o synth/ --model fisheye
      epipolar render --board chessboard:9x6:25mm -o synth/ --size 640x480 --views 5 --noise 0
      epipolar render --board chessboard:9x6:25mm -o stereo/ --stereo --baseline 12cm --views 15
      epipolar render --board chessboard:11x8:30mm -o ring/ --array ring --views 48

    \b
    Then calibrate and compare with truth.json:
      epipolar calibrate --board chessboard:9x6:25mm -o camera.json synth/

    With --stereo, truth.json holds both cameras, right_from_left, and for each pair the
    board pose in the left camera and the true corners in each view.
    """
    names = ([f"{side}_{i:03d}.png" for i in range(views) for side in ("left", "right")] if stereo
             else [f"view_{i:03d}.png" for i in range(views)])
    guard_outputs(outputs=[Path(out_dir) / n for n in [*names, "truth.json"]], folders=[out_dir])
    options = RenderOptions(supersample=supersample, blur_sigma_px=blur, noise_sigma=noise)
    if array is not None:
        if stereo or partial or baseline_m is not None:
            raise click.UsageError("--array takes none of --stereo, --partial, --baseline")
        from epipolar.synth.array_sets import bar_array, render_array_set, ring_array

        cams = (ring_array if array == "ring" else bar_array)(image_size=image_size, model=model)
        with progress_bar("rendering", views) as advance:
            world = render_array_set(cams, board, out_dir, n_frames=views, seed=seed, options=options,
                                     progress=lambda frame: advance())
        click.echo(f"wrote {len(world.frames)} frames of {board.spec} through a {array} of {len(cams)} {model} "
                   f"{image_size} cameras ({', '.join(world.names)}) to {world.folder}")
        click.echo(f"wrote the truth (cameras, <camera>_from_c1 poses, board poses, corners) to {world.truth_path}")
        return
    if stereo:
        _render_stereo(board, out_dir, model, views, seed, image_size, options, partial,
                       0.12 if baseline_m is None else baseline_m, quiet)
        return
    if baseline_m is not None:
        raise click.UsageError("--baseline needs --stereo")
    camera = demo_camera(LensModel(model), image_size=image_size)
    with progress_bar("rendering", views, enabled=not quiet) as advance:
        result = render_calibration_set(camera, board, out_dir, n_views=views, seed=seed, options=options,
                                        fully_visible=not partial, progress=lambda view: advance())
    first, last = result.views[0].name, result.views[-1].name
    files = first if len(result.views) == 1 else f"{first} ... {last}"
    click.echo(f"wrote {len(result.views)} views of {board.spec} through a {model} {image_size} camera "
               f"to {result.folder}: {files}")
    click.echo(f"wrote the truth (camera, poses, corners) to {result.truth_path}")


def _render_stereo(board, out_dir, model, n_pairs, seed, image_size, options, partial, baseline_m,
                   quiet: bool) -> None:
    rig = demo_rig(LensModel(model), image_size=image_size, baseline_m=baseline_m)
    with progress_bar("rendering", n_pairs, enabled=not quiet) as advance:
        result = render_stereo_set(rig, board, out_dir, n_pairs=n_pairs, seed=seed, options=options,
                                   fully_visible=not partial, progress=lambda pair: advance())
    first, last = result.pairs[0], result.pairs[-1]
    files = f"{first.left.name} {first.right.name}"
    if len(result.pairs) > 1:
        files += f" ... {last.left.name} {last.right.name}"
    click.echo(f"wrote {len(result.pairs)} stereo pairs of {board.spec} through a {model} {image_size} rig "
               f"(baseline {1000 * rig.baseline_m:.4g} mm, {math.degrees(rig.right_from_left.angle):.2f}° "
               f"between the cameras) to {result.folder}: {files}")
    click.echo(f"wrote the truth (both cameras, right_from_left, poses, corners) to {result.truth_path}")


COMMANDS = [render]
