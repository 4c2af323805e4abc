"""``epipolar export-camera`` and ``epipolar import-camera``: camera files to and from OpenCV and ROS."""

from __future__ import annotations

from pathlib import Path

import click

from epipolar.cli._common import IMAGE_SIZE
from epipolar.core.camera import CameraModel, ImageSize, LensModel
from epipolar.io.camera_file import load_camera_file, save_camera
from epipolar.io.opencv import export_opencv_yaml, import_opencv_yaml
from epipolar.io.ros import export_ros_yaml, import_ros_yaml

FORMATS = ("opencv", "ros")


FILE = click.Path(dir_okay=False, path_type=Path)


def _summary(camera: CameraModel) -> str:
    return (f"{camera.model} model, {camera.image_size}, fx {camera.fx:.2f} fy {camera.fy:.2f} px, "
            f"centre ({camera.cx:.2f}, {camera.cy:.2f}) px")


@click.command("export-camera")
@click.argument("camera_json", type=FILE)
@click.option("--format", "fmt", type=click.Choice(FORMATS), required=True,
              help="opencv: cv::FileStorage YAML; ros: camera_info YAML.")
@click.option("-o", "--output", type=FILE, required=True, help="The YAML file to write.")
@click.option("--camera-name", default=None, metavar="NAME",
              help="ROS camera_name (--format ros only; default: camera).")
def export_camera(camera_json: Path, fmt: str, output: Path, camera_name: str | None) -> None:
    """Write a camera file in OpenCV's or ROS's YAML format.

    \b
    Examples:
      epipolar export-camera camera.json --format opencv -o camera.yaml
      epipolar export-camera left.json --format ros --camera-name left -o left.yaml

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
    """
    if camera_name is not None and fmt != "ros":
        raise click.UsageError("--camera-name only applies to --format ros")
    obj = load_camera_file(camera_json)
    camera = obj if isinstance(obj, CameraModel) else obj.camera
    if fmt == "opencv":
        export_opencv_yaml(output, obj)
    else:
        export_ros_yaml(output, obj, camera_name=camera_name or "camera")
    click.echo(f"wrote {output} ({fmt}): {_summary(camera)}")


@click.command("import-camera")
@click.argument("input_yaml", type=FILE)
@click.option("--format", "fmt", type=click.Choice(FORMATS), required=True,
              help="opencv: cv::FileStorage YAML/XML; ros: camera_info YAML.")
@click.option("--image-size", type=IMAGE_SIZE, default=None, metavar="WxH",
              help="Image size the camera was calibrated at, when the OpenCV file does not say.")
@click.option("--model", type=click.Choice([m.value for m in LensModel]), default=None,
              help="Lens model, when the OpenCV file does not say and the coefficients do not tell.")
@click.option("-o", "--output", type=FILE, required=True, help="The camera file to write (camera.json).")
def import_camera(input_yaml: Path, fmt: str, image_size: ImageSize | None, model: str | None, output: Path) -> None:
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
    if fmt == "opencv":
        camera = import_opencv_yaml(input_yaml, image_size=image_size,
                                    model=LensModel(model) if model is not None else None)
    else:
        camera = import_ros_yaml(input_yaml)
    save_camera(output, camera)
    click.echo(f"wrote {output}: {_summary(camera)}")


COMMANDS = [export_camera, import_camera]
