"""``epipolar undistort``: straighten images with a camera file."""

from __future__ import annotations

from pathlib import Path

import click

from epipolar.cli._common import guard_outputs, progress_bar
from epipolar.cli._vocabulary import QUIET, Command, output_option
from epipolar.core.errors import InputError
from epipolar.core.files import atomic_write_bytes, encode_image
from epipolar.io.camera_file import load_camera, save_camera
from epipolar.sources.images import collect_images, read_image
from epipolar.stereo.undistort import Undistorter


def _suffix(path: Path) -> str:
    """The written image keeps its kind when OpenCV writes it, else becomes a PNG."""
    ext = path.suffix.lower()
    return ext if ext in (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff") else ".png"


@click.command(cls=Command, renamed={"--out": "--output"})
@click.option("--camera", "camera_path", type=click.Path(dir_okay=False), required=True,
              help="Camera file (camera.json) from 'epipolar calibrate' or 'epipolar import-camera'.")
@click.argument("images", nargs=-1, required=True)
@output_option("Folder for the undistorted images (created if missing).", required=True, dir_okay=True,
               file_okay=False, dest="out_dir")
@click.option("--alpha", type=click.FloatRange(0, 1), default=0.0, show_default=True,
              help="0: crop to valid pixels only; 1: keep every source pixel (black borders).")
@QUIET
def undistort(camera_path: str, images: tuple[str, ...], out_dir: str, alpha: float, quiet: bool) -> int:
    """Remove lens distortion from images, using a calibrated camera.

    Each image is written to OUT under its own name. The undistorted camera (a pinhole
    model with no distortion, the K that goes with the new images) is written to
    OUT/camera_undistorted.json.

    \b
    Examples:
      epipolar undistort --camera camera.json photos/*.jpg -o straight/
      epipolar undistort --camera camera.json photos/ -o straight/ --alpha 1
    """
    paths = collect_images(images)
    out = Path(out_dir)
    targets = [out / (p.stem + _suffix(p)) for p in paths]
    guard_outputs(outputs=[*targets, out / "camera_undistorted.json"], folders=[out], inputs=[camera_path, *paths])
    camera = load_camera(camera_path)
    und = Undistorter(camera, alpha=alpha)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create the folder {str(out)!r}: {exc.strerror or exc}") from None
    failed = []
    with progress_bar("undistorting", len(paths), enabled=not quiet) as advance:
        for p, target in zip(paths, targets, strict=True):
            r = read_image(p, color=True)
            advance()
            if r.image is None:
                failed.append(f"{p}: {r.error}")
                continue
            try:
                straight = und(r.image)
            except InputError as exc:
                failed.append(f"{p}: {exc}")
                continue
            try:
                data = encode_image(straight, target.suffix)
            except InputError as exc:
                failed.append(f"{p}: {exc}")
                continue
            atomic_write_bytes(target, data)
    save_camera(out / "camera_undistorted.json", und.camera_out)
    done = len(paths) - len(failed)
    click.echo(f"wrote {done} undistorted image(s) to {out}/ and their camera to {out / 'camera_undistorted.json'}")
    for line in failed:
        click.echo(f"skipped {line}", err=True)
    if done == 0:
        raise InputError("no image could be undistorted (see the reasons above)")
    return 0


COMMANDS = [undistort]
