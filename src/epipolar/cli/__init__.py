"""The ``epipolar`` command line: a thin layer over the library.

Every command lives in its own module of this package and is registered below. Errors the
library raises on purpose (:class:`epipolar.EpipolarError`) become ``error: <message>`` and
exit code 1; usage errors exit 2; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import sys

import click

from epipolar.cli._common import group_verbosity, quiet_opencv, verbose_option
from epipolar.core.errors import EpipolarError

quiet_opencv()  # before any command module loads OpenCV: its own [ WARN ] lines only with -vv

CONTEXT = {"help_option_names": ["-h", "--help"], "max_content_width": 100}

#: The longest error line printed, characters.
MAX_MESSAGE = 2000


@click.group(context_settings=CONTEXT)
@click.version_option(package_name="epipolar", prog_name="epipolar")
@click.option("-v", "--verbose", count=True, help="More log output (-v info, -vv debug); also after the command.")
@click.pass_context
def cli(ctx, verbose: int) -> None:
    """Calibrate cameras you can trust, then measure the world in metres.

    \b
    Start here:
      epipolar board chessboard:9x6:25mm -o board.pdf        print a target
      epipolar calibrate --board chessboard:9x6:25mm -o camera.json photos/
      epipolar undistort --camera camera.json photos/*.jpg -o undistorted/
      epipolar calibrate-stereo --board chessboard:9x6:25mm -o rig.json --left 'L*.jpg' --right 'R*.jpg'
      epipolar calibrate-array --board chessboard:9x6:25mm -o array.json --camera c1='1/*.jpg' --camera c2='2/*.jpg'
      epipolar calibrate --board points3d:cube.yaml -o camera.json shots/   a 3-D object (DLT)
      epipolar rectify --rig rig.json left.jpg right.jpg -o rectified/
      epipolar depth --rig rig.json left.png right.png -o out/ --range 1m..10m
      epipolar run --rig rig.json --left 0 --right 1 --out distances.txt --every 0.5s
      epipolar check --rig rig.json left.png right.png         has the rig moved?
      epipolar diff monday.json friday.json                    the same camera within its noise?
      epipolar track --rig rig.json --left 0 --right 1 --color red -o track.csv
      epipolar capture --board chessboard:9x6:25mm --camera 0 -o session/ --ui
      epipolar report rig.json -o rig.html                    see what the numbers mean
      epipolar demo                                           the whole job on synthetic data

    Lengths always carry a unit (25mm, 2.5cm, 0.025m). Run any command with --help for
    examples.
    """
    group_verbosity(ctx, verbose)


def _register() -> None:
    """Add the COMMANDS of every public module of this package, in their modules' order."""
    import importlib
    import pkgutil

    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        for command in getattr(module, "COMMANDS", ()):
            if not any("--verbose" in getattr(p, "opts", ()) for p in command.params):
                command.params.append(verbose_option())  # -v/-vv after the command too
            cli.add_command(command)


_register()


def main(argv: list[str] | None = None) -> int:
    """Run the CLI in-process and return its exit code (tests call this directly)."""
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
