"""``epipolar import-rig`` and ``epipolar export-rig``: rig files to and from OpenCV, ROS, Kalibr, Middlebury, KITTI."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from epipolar.cli._common import IMAGE_SIZE, guard_outputs, is_stdout, text_output
from epipolar.cli._vocabulary import QUIET
from epipolar.core.camera import ImageSize, LensModel
from epipolar.core.errors import EpipolarError
from epipolar.core.units import parse_length
from epipolar.io.kalibr import export_kalibr_array, export_kalibr_camchain
from epipolar.io.kitti import import_kitti
from epipolar.io.middlebury import import_middlebury
from epipolar.io.opencv import export_opencv_stereo, import_opencv_stereo
from epipolar.io.rig_file import open_rig, save_rig
from epipolar.io.ros import export_ros_stereo
from epipolar.stereo.rectification import Rectification
from epipolar.stereo.rig import StereoRig

IMPORT_FORMATS = ("opencv", "middlebury", "kitti")
EXPORT_FORMATS = ("opencv", "ros", "kalibr")

FILE = click.Path(dir_okay=False, path_type=Path)
PATH = click.Path(allow_dash=True)
OUT = click.Path(dir_okay=False, allow_dash=True)


class UnitType(click.ParamType):
    """``--unit``: a unit (``m``, ``cm``, ``mm``, ``in``) or a length (``25mm``: T counted in 25 mm squares)."""

    name = "UNIT"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> float:
        if isinstance(value, float):
            return value
        text = str(value).strip()
        try:
            return parse_length(f"1{text}" if text.isalpha() else text, name="--unit")
        except EpipolarError as exc:
            self.fail(str(exc), param, ctx)


UNIT = UnitType()


def _summary(rig: StereoRig, rect: Rectification | None) -> str:
    left = rig.left
    text = (f"baseline {rig.baseline_m:.6g} m, {left.model} model, {left.image_size}, "
            f"fx {left.fx:.2f} px (left)")
    if rect is not None:
        text += f", rectified ({rect.method}, f {rect.focal_px:.2f} px)"
    return text


@click.command("import-rig")
@click.argument("input_file", type=FILE)
@click.option("--format", "fmt", type=click.Choice(IMPORT_FORMATS), required=True,
              help="opencv: stereo cv::FileStorage YAML/XML; middlebury or kitti: a data set's calib.txt.")
@click.option("-o", "--output", type=OUT, required=True, help="The rig file to write (rig.json; '-': standard output).")
@click.option("--image-size", type=IMAGE_SIZE, default=None, metavar="WxH",
              help="Image size, when the file does not say (OpenCV files often, KITTI odometry always).")
@click.option("--unit", type=UNIT, default=None,
              help="opencv: the unit of T (m, cm, mm, in), or a length such as 25mm when T is counted in "
                   "board squares. Default: metres, or the file's T_unit.")
@click.option("--intrinsics", type=FILE, default=None, metavar="FILE",
              help="opencv: a second file with M1 D1 M2 D2 (OpenCV's stereo_calib writes intrinsics.yml "
                   "beside extrinsics.yml).")
@click.option("--model", type=click.Choice([m.value for m in LensModel]), default=None,
              help="opencv: both cameras' lens model, when the file does not say and the coefficients do not tell.")
@click.option("--cameras", default=None, metavar="L,R",
              help="kitti: which cameras are left and right: 2,3 colour (default) or 0,1 grey.")
@QUIET
def import_rig(input_file: Path, fmt: str, output: str, image_size: ImageSize | None, unit: float | None,
               intrinsics: Path | None, model: str | None, cameras: str | None, quiet: bool) -> None:
    """Make an epipolar rig file from OpenCV stereo YAML or a data set's calibration.

    \b
    Examples:
      epipolar import-rig --format opencv stereo.yml -o rig.json
      epipolar import-rig --format opencv stereo.yml --image-size 1280x720 --unit mm -o rig.json
      epipolar import-rig --format opencv extrinsics.yml --intrinsics intrinsics.yml \\
          --image-size 640x480 --unit 25mm -o rig.json
      epipolar import-rig --format middlebury Adirondack/calib.txt -o rig.json
      epipolar import-rig --format kitti sequences/02/calib.txt --image-size 1241x376 -o rig.json

    \b
    --format opencv reads M1 D1 M2 D2 R T as stereoCalibrate returns them: R, T map
    left-camera points to the right camera (right_from_left). T has the unit of the
    board's square size when it was calibrated: say which with --unit (OpenCV's
    stereo_calib sample counts in squares: --unit 25mm for 25 mm squares). R1 R2 P1 P2 Q,
    when present, are kept as the rectification, scaled to metres like T.

    \b
    --format middlebury reads a 2014 calib.txt (cam0, cam1, doffs, baseline in mm,
    width, height); --format kitti reads P0..P3 of a KITTI calib.txt. Both are
    already-rectified pairs: the rig file keeps that rectification (identity), with Q
    giving depth in metres, so depth works on the data set's images directly.

    The rig file written holds no calibration record (no RMS, verdict): it works where a
    rig is needed, not where a calibration's evidence is.
    """
    opencv_only = {"--unit": unit, "--intrinsics": intrinsics, "--model": model}
    given = [name for name, value in opencv_only.items() if value is not None]
    if fmt != "opencv" and given:
        raise click.UsageError(f"{', '.join(given)} only apply to --format opencv")
    if fmt != "kitti" and cameras is not None:
        raise click.UsageError("--cameras only applies to --format kitti")
    if fmt == "middlebury" and image_size is not None:
        raise click.UsageError("--image-size does not apply to --format middlebury (calib.txt gives width, height)")
    guard_outputs(text_outputs=[output], inputs=[input_file, intrinsics])
    if fmt == "opencv":
        rig, rect = import_opencv_stereo(input_file, intrinsics=intrinsics, image_size=image_size, unit_m=unit,
                                         model=LensModel(model) if model is not None else None)
    elif fmt == "middlebury":
        rig, rect = import_middlebury(input_file)
    else:
        rig, rect = import_kitti(input_file, cameras=cameras or "2,3", image_size=image_size)
    with text_output(output, ".json") as path:
        save_rig(path, rig, rectification=rect)
    if not quiet:
        click.echo(f"wrote {'standard output' if is_stdout(output) else output}: {_summary(rig, rect)}",
                   err=is_stdout(output))


def _is_array_file(path: Path) -> bool:
    """Whether ``path`` holds an epipolar array file (its "format" field says so)."""
    from epipolar.core.documents import parse_json
    from epipolar.core.errors import EpipolarError
    from epipolar.core.files import read_text_file

    try:
        data = parse_json(read_text_file(path, "rig file"), str(path))
    except (EpipolarError, ValueError):
        return False  # the rig loader says what is wrong with it
    fmt = data.get("format") if isinstance(data, dict) else None
    return isinstance(fmt, str) and fmt.split("/")[0] == "epipolar.array"


@click.command("export-rig")
@click.argument("rig_json", type=FILE)
@click.option("--format", "fmt", type=click.Choice(EXPORT_FORMATS), required=True,
              help="opencv: stereo cv::FileStorage YAML; ros: left.yaml + right.yaml camera_info; "
                   "kalibr: camchain.yaml.")
@click.option("-o", "--output", type=PATH, required=True,
              help="The file to write ('-': standard output); for --format ros the folder that gets left.yaml and "
                   "right.yaml.")
@click.option("--drop-k3", is_flag=True, default=False,
              help="kalibr: export a camera with k3 != 0 without it (Kalibr's radtan has k1 k2 p1 p2 only).")
@QUIET
def export_rig(rig_json: Path, fmt: str, output: str, drop_k3: bool, quiet: bool) -> None:
    """Write a rig file in OpenCV's, ROS's or Kalibr's format.

    \b
    Examples:
      epipolar export-rig rig.json --format opencv -o stereo.yaml
      epipolar export-rig rig.json --format ros -o camera_info/
      epipolar export-rig rig.json --format kalibr -o camchain.yaml
      epipolar export-rig rig.json --format kalibr --drop-k3 -o camchain.yaml

    \b
    --format opencv writes M1 D1 M2 D2 R T E F R1 R2 P1 P2 Q, with T in metres (T_unit: m).
      In Python:
        fs = cv2.FileStorage("stereo.yaml", cv2.FILE_STORAGE_READ)
        R, T, Q = (fs.getNode(k).mat() for k in ("R", "T", "Q"))

    \b
    --format ros writes OUT/left.yaml and OUT/right.yaml (camera_info, for
    stereo_image_proc): R = R1, P = P1 on the left; R = R2, P = P2 on the right,
    where P[0,3] = -fx'·baseline (metres). Horizontal rigs only.

    \b
    --format kalibr writes cam0 (left) and cam1 (right) with T_cn_cnm1 =
    right_from_left (metres); standard lenses as radtan (k1 k2 p1 p2: k3 must be 0,
    or pass --drop-k3), fisheye lenses as equidistant. Given an array file
    (epipolar calibrate-array), it writes the N-camera camchain: cam0 .. camN-1 in the
    array's order, each T_cn_cnm1 = cam<n>_from_cam<n-1>.

    The rectification is the rig file's; a rig without one gets Bouguet's (alpha 0).
    """
    if drop_k3 and fmt != "kalibr":
        raise click.UsageError("--drop-k3 only applies to --format kalibr")
    if fmt == "ros":
        folder = Path(output)
        guard_outputs(outputs=[folder / "left.yaml", folder / "right.yaml"], folders=[folder], inputs=[rig_json])
    else:
        guard_outputs(text_outputs=[output], inputs=[rig_json])
    if _is_array_file(rig_json):
        if fmt != "kalibr":
            raise click.UsageError(f"{rig_json} is a camera array file: it exports with --format kalibr (an N-camera "
                                   "camchain); for opencv or ros, extract a pair first with `epipolar extract-rig`")
        from epipolar.io.array_file import load_array

        array = load_array(rig_json)
        with text_output(output, ".yaml") as path:
            export_kalibr_array(path, array, drop_k3=drop_k3)
        if not quiet:
            click.echo(f"wrote {'standard output' if is_stdout(output) else output} (kalibr): {len(array.cameras)} cameras, "
                       + ", ".join(f"cam{i} = {n}" for i, n in enumerate(array.names)), err=is_stdout(output))
        return
    obj = open_rig(rig_json)
    rig, rect = obj.rig, obj.stored_rectification
    rectification = None
    note = "" if rect is not None or fmt == "kalibr" else f" (no rectification in {rig_json}: Bouguet's, alpha 0)"
    name, err = ("standard output", True) if is_stdout(output) else (output, False)
    if fmt == "ros":
        left, right = export_ros_stereo(output, obj, rectification=rectification)
        if not quiet:
            click.echo(f"wrote {left} and {right} (ros camera_info){note}: {_summary(rig, rect)}")
        return
    with text_output(output, ".yaml") as path:
        if fmt == "opencv":
            export_opencv_stereo(path, obj, rectification=rectification)
        else:
            export_kalibr_camchain(path, obj, drop_k3=drop_k3)
    if fmt == "opencv":
        if not quiet:
            click.echo(f"wrote {name} (opencv){note}: {_summary(rig, rect)}", err=err)
    else:
        if not quiet:
            click.echo(f"wrote {name} (kalibr): {_summary(rig, None)}", err=err)


COMMANDS = [import_rig, export_rig]
