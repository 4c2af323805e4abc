"""The ``epipolar`` command line: a thin layer over the library.

Every command lives in its own module of this package and is listed in :data:`REGISTRY`; a
command's module is imported only when the command runs or shows its own help (click's lazy
group), so ``epipolar --help`` answers at once. The words the commands share are in
``docs/cli.md``. Errors the library raises on purpose (:class:`epipolar.EpipolarError`) become
``error: <message>`` and exit code 1; usage errors exit 2; anything else is a bug and keeps its
traceback.
"""

from __future__ import annotations

import importlib
import sys
from typing import Any

import click

from epipolar.cli._verbosity import group_verbosity, quiet_opencv, verbose_option

__all__ = ["MAX_MESSAGE", "REGISTRY", "cli", "main"]

quiet_opencv()  # before any command module loads OpenCV: its own [ WARN ] lines only with -vv

CONTEXT = {"help_option_names": ["-h", "--help"], "max_content_width": 100}

#: The longest error line printed, characters.
MAX_MESSAGE = 2000

#: Every command: its name and ``module.function`` in this package, then (indented) the first line of
#: its help (what ``epipolar --help`` shows without importing the module; a test keeps it equal to the
#: command's own).
_COMMANDS = """
batch batch.batch
    Depth, health checks or tracking over every pair of whole recordings, in parallel.
board board.board
    Write a calibration target at exact physical size on one sheet.
calibrate calibrate.calibrate
    Calibrate one camera from photos of a board.
calibrate-array calibrate_array.calibrate_array_cmd
    Calibrate an array of cameras in one joint solve: intrinsics, poses and board poses together.
calibrate-stereo calibrate_stereo.calibrate_stereo_cmd
    Calibrate a stereo rig from pairs of board photos, and check that it holds together.
capture capture.capture
    Capture calibration views, keeping only still, sharp, new ones, into a session folder.
check check.check
    Check a rig's calibration on ordinary pairs of images (no board needed), and repair it.
demo demo.demo
    Render a synthetic calibration set, calibrate it, and compare with the truth.
depth depth.depth
    Disparity, depth and a coloured point cloud of one stereo pair, in metres.
diff diff.diff
    Compare two calibrations of the same camera: the difference of their projections.
eval-disparity eval_disparity.eval_disparity
    Score the disparity map DISP against the ground truth GT.
export-camera camera_io.export_camera
    Write a camera file in OpenCV's, ROS's or Kalibr's YAML format.
export-rig rig_io.export_rig
    Write a rig file in OpenCV's, ROS's or Kalibr's format.
extract-rig calibrate_array.extract_rig
    Write a stereo rig file (with its rectification) from two cameras of an array file.
import-camera camera_io.import_camera
    Make an epipolar camera file from OpenCV or ROS calibration YAML.
import-rig rig_io.import_rig
    Make an epipolar rig file from OpenCV stereo YAML or a data set's calibration.
pose pose.pose
    Pose of each ArUco/AprilTag marker per frame: cam_from_marker (metres, rotation) and sigma.
rectify rectify.rectify
    Rectify a stereo pair and draw the lines that show whether it worked.
render render.render
    Render synthetic calibration images through a known camera, with the truth.
report report.report
    Write an HTML report of a camera, rig or array file, or a batch's frames.csv (its timeline).
run run.run
    Measure the distance to the nearest obstacle per sector, cycle after cycle, into a file.
track track.track
    Track a coloured object in 3-D: X, Y, Z per frame in the left camera frame, with sigma.
track-pick track.track_pick
    Print the HSV range of a sample region, to give to 'epipolar track --hsv'.
undistort undistort.undistort
    Remove lens distortion from images, using a calibrated camera.
"""


def _registry(table: str) -> dict[str, tuple[str, str, str]]:
    entries: dict[str, tuple[str, str, str]] = {}
    for head, text in zip(*[iter(table.strip().splitlines())] * 2, strict=True):
        name, where = head.split()
        module, _, function = where.partition(".")
        entries[name] = (module, function, text.strip())
    return entries


#: name -> (module, function, first line of help), from the table above.
REGISTRY = _registry(_COMMANDS)


def _with_verbose(command: click.Command) -> click.Command:
    """-v/-vv after the command too (counted with the group's), on it and on a group's subcommands."""
    if not any("--verbose" in getattr(p, "opts", ()) for p in command.params):
        command.params.append(verbose_option())
    if isinstance(command, click.Group):
        for sub in command.commands.values():
            _with_verbose(sub)
    return command


class LazyGroup(click.Group):
    """A group whose commands load on first use (click's "lazily loading subcommands" pattern).

    ``epipolar --help`` lists the commands from :data:`REGISTRY` alone; ``epipolar CMD`` imports
    CMD's module only.
    """

    def __init__(self, *args: Any, registry: dict[str, tuple[str, str, str]], **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.registry = registry

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted({*self.registry, *self.commands})

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name in self.commands or cmd_name not in self.registry:
            return self.commands.get(cmd_name)
        module_name, attribute, _ = self.registry[cmd_name]
        module = importlib.import_module(f"{__name__}.{module_name}")
        command = getattr(module, attribute)
        if not isinstance(command, click.Command):  # pragma: no cover - the registry test keeps this true
            raise TypeError(f"{module.__name__}.{attribute} is not a click command")
        self.add_command(_with_verbose(command), cmd_name)
        return self.commands[cmd_name]

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        names = [n for n in self.list_commands(ctx) if not (n in self.commands and self.commands[n].hidden)]
        if not names:
            return
        limit = formatter.width - 6 - max(len(n) for n in names)
        rows = []
        for name in names:
            command = self.commands.get(name) or click.Command(name, help=self.registry[name][2], add_help_option=False)
            text = command.get_short_help_str(limit)
            rows.append((name, text))
        with formatter.section("Commands"):
            formatter.write_dl(rows)


@click.group(cls=LazyGroup, registry=REGISTRY, context_settings=CONTEXT)
@click.version_option(package_name="epipolar", prog_name="epipolar")
@click.option("-v", "--verbose", count=True, help="More log output (-v info, -vv debug); also after the command.")
@click.pass_context
def cli(ctx: click.Context, verbose: int) -> None:
    """Calibrate cameras you can trust, then measure the world in metres.

    \b
    Start here:
      epipolar board chessboard:9x6:25mm -o board.pdf        print a target
      epipolar calibrate --board chessboard:9x6:25mm -o camera.json photos/
      epipolar undistort --camera camera.json photos/*.jpg -o undistorted/
      epipolar calibrate-stereo --board chessboard:9x6:25mm -o rig.json 'L*.jpg' 'R*.jpg'
      epipolar calibrate-array --board chessboard:9x6:25mm -o array.json c1='1/*.jpg' c2='2/*.jpg'
      epipolar calibrate --board points3d:cube.yaml -o camera.json shots/   a 3-D object (DLT)
      epipolar rectify --rig rig.json left.jpg right.jpg -o rectified/
      epipolar depth --rig rig.json left.png right.png -o out/ --range 1m..10m
      epipolar run --rig rig.json 0 1 -o distances.txt --interval 0.5s
      epipolar check --rig rig.json left.png right.png         has the rig moved?
      epipolar diff monday.json friday.json                    the same camera within its noise?
      epipolar track --rig rig.json 0 1 --color red -o track.csv
      epipolar capture --board chessboard:9x6:25mm 0 -o session/ --ui
      epipolar report rig.json -o rig.html                    see what the numbers mean
      epipolar demo                                           the whole job on synthetic data

    Lengths always carry a unit (25mm, 2.5cm, 0.025m). Every command speaks the same words
    (inputs positional, -o/--output, -q, -v, --json: docs/cli.md). Run any command with --help
    for examples.
    """
    group_verbosity(ctx, verbose)


def main(argv: list[str] | None = None) -> int:
    """Run the CLI in-process and return its exit code (tests call this directly)."""
    from epipolar.core.errors import EpipolarError

    try:
        result = cli.main(args=argv, prog_name="epipolar", standalone_mode=False)
    except click.exceptions.UsageError as exc:
        exc.show()
        return 2
    except click.exceptions.Abort:
        click.echo("aborted", err=True)
        return 130
    except click.exceptions.ClickException as exc:
        exc.show()
        return exc.exit_code
    except EpipolarError as exc:
        text = str(exc)
        if len(text) > MAX_MESSAGE:  # a backstop: no message may flood the terminal
            text = text[:MAX_MESSAGE] + " … (message cut)"
        click.echo(f"error: {text}", err=True)
        return 1
    except BrokenPipeError:
        return 1
    except KeyboardInterrupt:
        click.echo("interrupted", err=True)
        return 130
    return result if isinstance(result, int) else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
