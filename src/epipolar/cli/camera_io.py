"""``epipolar export-camera`` and ``epipolar import-camera``: camera files to and from OpenCV, ROS and Kalibr."""

from __future__ import annotations

from pathlib import Path

import click

from epipolar.cli._common import IMAGE_SIZE, guard_outputs, is_stdout, text_output
from epipolar.cli._vocabulary import QUIET
from epipolar.core.camera import CameraModel, ImageSize, LensModel
from epipolar.io.camera_file import open_camera_file, save_camera
from epipolar.io.kalibr import export_kalibr_camera
from epipolar.io.opencv import export_opencv_yaml, import_opencv_yaml
from epipolar.io.ros import export_ros_yaml, import_ros_yaml

FORMATS = ("opencv", "ros")

EXPORT_FORMATS = ("opencv", "ros", "kalibr")


FILE = click.Path(dir_okay=False, path_type=Path)

OUT = click.Path(dir_okay=False, allow_dash=True)


def _summary(camera: CameraModel) -> str:
    return (f"{camera.model} model, {camera.image_size}, fx {camera.fx:.2f} fy {camera.fy:.2f} px, "
            f"centre ({camera.cx:.2f}, {camera.cy:.2f}) px")


@click.command("export-camera")
@click.argument("camera_json", type=FILE)
@click.option("--format", "fmt", type=click.Choice(EXPORT_FORMATS), required=True,
              help="opencv: cv::FileStorage YAML; ros: camera_info YAML; kalibr: a camchain with cam0.")
@click.option("-o", "--output", type=OUT, required=True, help="The YAML file to write ('-': standard output).")
@click.option("--camera-name", default=None, metavar="NAME",
              help="ROS camera_name (--format ros only; default: camera).")
@click.option("--drop-k3", is_flag=True, default=False,
              help="kalibr: export a camera with k3 != 0 without it (Kalibr's radtan has k1 k2 p1 p2 only).")
@QUIET
def export_camera(camera_json: Path, fmt: str, output: str, camera_name: str | None, drop_k3: bool, quiet: bool) -> None:
    """Write a camera file in OpenCV's, ROS's or Kalibr's YAML format.

    \b
    Examples:
      epipolar export-camera camera.json --format opencv -o camera.yaml
      epipolar export-camera left.json --format ros --camera-name left -o left.yaml
      epipolar export-camera camera.json --format kalibr -o camchain.yaml
      epipolar export-camera camera.json --format opencv -o -

    \b
    --format opencv writes the keys OpenCV's calibration sample writes:
      image_width, image_height, camera_matrix, distortion_coefficients,
      distortion_model and avg_reprojection_error (when the file has it).
      In Python:
        fs = cv2.FileStorage("camera.yaml", cv2.FILE_STORAGE_READ)
        K = fs.getNode("camera_matrix").mat()
        dist = fs.getNode("distortion_coefficients").mat()

    \b
    --format ros writes sensor_msgs/CameraInfo YAML for camera_calibration_parsers
    (plumb_bob, rational_polynomial or equidistant). ROS has no thin-prism or
    tilted model: use --format opencv for those.

    \b
    --format kalibr writes cam0 as kalibr_calibrate_cameras does: standard lenses
    as radtan (k1 k2 p1 p2: k3 must be 0, or pass --drop-k3; calibrate with
    --fix-k3 to keep it 0), fisheye lenses as equidistant.
    """
    if camera_name is not None and fmt != "ros":
        raise click.UsageError("--camera-name only applies to --format ros")
    if drop_k3 and fmt != "kalibr":
        raise click.UsageError("--drop-k3 only applies to --format kalibr")
    guard_outputs(text_outputs=[output], inputs=[camera_json])
    obj = open_camera_file(camera_json)
    camera = obj.camera
    with text_output(output, ".yaml") as path:
        if fmt == "opencv":
            export_opencv_yaml(path, obj)
        elif fmt == "ros":
            export_ros_yaml(path, obj, camera_name=camera_name or "camera")
        else:
            export_kalibr_camera(path, obj, drop_k3=drop_k3)
    if not quiet:
        click.echo(f"wrote {'standard output' if is_stdout(output) else output} ({fmt}): {_summary(camera)}",
                   err=is_stdout(output))


@click.command("import-camera")
@click.argument("input_yaml", type=FILE)
@click.option("--format", "fmt", type=click.Choice(FORMATS), required=True,
              help="opencv: cv::FileStorage YAML/XML; ros: camera_info YAML.")
@click.option("--image-size", type=IMAGE_SIZE, default=None, metavar="WxH",
              help="Image size the camera was calibrated at, when the OpenCV file does not say.")
@click.option("--model", type=click.Choice([m.value for m in LensModel]), default=None,
              help="Lens model, when the OpenCV file does not say and the coefficients do not tell.")
@click.option("-o", "--output", type=OUT, required=True,
              help="The camera file to write (camera.json; '-': standard output).")
@QUIET
def import_camera(input_yaml: Path, fmt: str, image_size: ImageSize | None, model: str | None, output: str, quiet: bool) -> None:
    """Make an epipolar camera file from OpenCV or ROS calibration YAML.

    \b
    Examples:
      epipolar import-camera calib.yaml --format opencv -o camera.json
      epipolar import-camera calib.yml --format opencv --image-size 1280x720 -o camera.json
      epipolar import-camera fisheye.yaml --format opencv --model fisheye -o camera.json
      epipolar import-camera ~/.ros/camera_info/left.yaml --format ros -o left.json

    \b
    --format opencv accepts the usual key names: camera_matrix, cameraMatrix, K, M1;
    distortion_coefficients, distCoeffs, D, D1; image_width + image_height or
    image_size. The model follows from distortion_model, or from the number of
    coefficients (5 standard, 8 rational, 12 thin-prism, 14 tilted); four are
    ambiguous (fisheye or pinhole without k3), so pass --model.

    The camera file written holds the model only, no calibration record: it works
    wherever a camera is needed (undistort, stereo), not where a calibration's
    evidence is.
    """
    if fmt == "ros" and (image_size is not None or model is not None):
        raise click.UsageError("--image-size and --model only apply to --format opencv (ROS files say both)")
    guard_outputs(text_outputs=[output], inputs=[input_yaml])
    if fmt == "opencv":
        camera = import_opencv_yaml(input_yaml, image_size=image_size,
                                    model=LensModel(model) if model is not None else None)
    else:
        camera = import_ros_yaml(input_yaml)
    with text_output(output, ".json") as path:
        save_camera(path, camera)
    if not quiet:
        click.echo(f"wrote {'standard output' if is_stdout(output) else output}: {_summary(camera)}",
                   err=is_stdout(output))


COMMANDS = [export_camera, import_camera]
