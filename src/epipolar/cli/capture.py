"""``epipolar capture``: guided calibration capture from live cameras (or a video), kept in a session folder."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from epipolar.calibration.capture import Capture, CaptureOptions, run_capture
from epipolar.calibration.capture_rules import FrameOutcome, Target
from epipolar.calibration.mono import calibrate_camera
from epipolar.calibration.session import Session
from epipolar.cli._common import BOARD, console, err_console, guard_outputs
from epipolar.cli._vocabulary import QUIET, Command, pair_sources
from epipolar.core.errors import CalibrationError, InputError
from epipolar.detection.detect import detect_images
from epipolar.detection.types import DetectOptions
from epipolar.io.camera_file import save_camera
from epipolar.io.rig_file import save_rig
from epipolar.sources.frames import CameraSettings, open_source
from epipolar.sources.live import single_reader, stereo_reader
from epipolar.sources.stereo import SideBySideSource, StereoSource
from epipolar.targets.board import Board


class TargetType(click.ParamType):
    name = "TARGET"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Target:
        if isinstance(value, Target):
            return value
        try:
            return Target.parse(value)
        except InputError as exc:
            self.fail(str(exc), param, ctx)


def _progress_line(capture: Capture, out: FrameOutcome) -> str:
    s = capture.status()
    c = s.coverage
    def bar(v: float) -> str:
        return "█" * round(8 * v) + "·" * (8 - round(8 * v))

    unc = "–" if s.uncertainty is None else (f"{s.uncertainty:.2f} px" if s.uncertainty_unit == "px"
                                            else f"{100 * s.uncertainty:.2f} cm")
    return (f"frame {out.index:5d}  kept {s.kept:3d}  X {bar(c.x)} Y {bar(c.y)} size {bar(c.size)} tilt {bar(c.tilt)}"
            f"  verdict {s.verdict or '–'}  ± {unc}  | {out.reason}")


def calibrate_session(session: Session, *, progress: Callable[[str], None] | None = None) -> tuple[Path, Any]:
    """Calibrate a session's kept views; writes camera.json (mono) or rig.json (stereo) into it."""
    board = session.board
    if len(session.cameras) == 1:
        dets = detect_images(session.image_paths(), board, options=DetectOptions(), workers=1)
        calib = calibrate_camera(dets, board)
        return save_camera(session.folder / "camera.json", calib), calib
    from epipolar.calibration.stereo import calibrate_stereo

    left = detect_images(session.image_paths("left"), board, options=DetectOptions(), workers=1)
    right = detect_images(session.image_paths("right"), board, options=DetectOptions(), workers=1)
    res = calibrate_stereo(left, right, board)
    return save_rig(session.folder / "rig.json", res), res


@click.command(cls=Command, to_inputs=("--camera", "--left", "--right"))
@click.option("--board", "board", type=BOARD, default=None, help="Board spec (chessboard:9x6:25mm counts INNER corners).")
@click.argument("inputs", nargs=-1, metavar="SRC | LEFT RIGHT")
@click.option("--sbs", is_flag=True,
              help="Stereo from one device or video whose frames hold both views side by side (left view on the left).")
@click.option("-o", "--output", "output", type=click.Path(file_okay=False), default=None, help="Session folder to create.")
@click.option("--resume", "resume", type=click.Path(file_okay=False), default=None, help="Continue this session folder.")
@click.option("--target", "target", type=TargetType(), default=None,
              help="Stop when met: intrinsics std (0.2px), depth error at a range (1cm@2m), or projection "
                   "uncertainty over a share of the image (0.2px@95%).")
@click.option("--max-frames", type=click.IntRange(min=1), default=None, help="Stop after this many frames.")
@click.option("--ui", is_flag=True, help="Serve the live view as a local web page.")
@click.option("--host", default="127.0.0.1", show_default=True, help="Address of the page (loopback unless asked).")
@click.option("--port", type=click.IntRange(0, 65535), default=8765, show_default=True)
@click.option("--allow-remote", is_flag=True, help="Allow a non-loopback --host (anyone reaching it can drive the capture).")
@click.option("--width", "width_px", type=click.IntRange(min=1), default=None, help="Ask devices for this width.")
@click.option("--height", "height_px", type=click.IntRange(min=1), default=None, help="Ask devices for this height.")
@click.option("--fps", type=click.FloatRange(min=0, min_open=True), default=None, help="Ask devices for this frame rate.")
@click.option("--no-calibrate", is_flag=True, help="Only capture; calibrate later with `epipolar calibrate SESSION`.")
@QUIET
def capture(board: Board | None, inputs: tuple[str, ...], sbs: bool, output: str | None, resume: str | None,
            target: Target | None, max_frames: int | None, ui: bool, host: str, port: int, allow_remote: bool,
            width_px: int | None, height_px: int | None, fps: float | None, no_calibrate: bool, quiet: bool) -> int:
    """Capture calibration views live, keeping only still, sharp, new ones, into a session folder.

    The board's position, size and tilt are compared with every kept view; a frame is
    kept when it is far enough from all of them (docs/capture.md). Kept images are written
    as they are taken, so Ctrl-C or an unplugged camera loses nothing. At the end (target
    met, end of a video, Ctrl-C, or Finish on the page) the session is calibrated.

    \b
    Examples:
      epipolar capture --board chessboard:9x6:25mm 0 -o session/ --target 0.3px
      epipolar capture --board chessboard:9x6:25mm 0 1 -o rig-session/ --ui
      epipolar capture --board chessboard:9x6:25mm --sbs 0 -o rig-session/
      epipolar capture --resume session/ 0
      epipolar calibrate --board chessboard:9x6:25mm -o camera.json session/
    """
    camera = left = right = sbs_source = None
    if sbs or len(inputs) == 2:
        left, right, sbs_source = pair_sources(inputs, sbs)
    elif len(inputs) == 1:
        camera = inputs[0]
    else:
        raise click.UsageError("give one camera SRC, or LEFT RIGHT for a rig (or one side-by-side SRC with --sbs)"
                               + (f"; got {len(inputs)} inputs: if the shell expanded a pattern, quote it" if inputs
                                  else ""))
    if (output is None) == (resume is None):
        raise click.UsageError("give either -o SESSION_DIR (new) or --resume SESSION_DIR")
    cameras = ["cam"] if camera is not None else ["left", "right"]
    guard_outputs(folders=[output], inputs=[camera, left, right, sbs_source])
    if resume is not None:
        session = Session.open(resume)
        if board is not None and board.spec != session.board.spec:
            raise InputError(f"--board {board.spec} differs from the session's {session.board.spec}")
        if session.cameras != cameras:
            raise InputError(f"the session holds cameras {', '.join(session.cameras)}, "
                             f"but {'one camera' if camera else ('--sbs' if sbs else 'LEFT RIGHT')} was given")
    elif board is None:
        raise click.UsageError("--board is needed for a new session")
    else:
        assert output is not None  # -o or --resume, checked above
        Session.check_new(output)  # refused before any device is opened or anything is written
    if ui:
        from epipolar.apps.capture_web import check_address

        check_address(host, port, allow_remote=allow_remote)  # a refused page leaves no session behind
    settings = CameraSettings(width_px, height_px, fps)
    stereo = None
    if camera is not None:
        source = open_source(camera, settings=settings)
        read, closer = single_reader(source), source.close
    elif sbs_source is not None:
        side_by_side = SideBySideSource(open_source(sbs_source, settings=settings))
        read, closer = stereo_reader(side_by_side), side_by_side.close
    else:
        assert left is not None and right is not None  # LEFT RIGHT were given
        first = open_source(left, settings=settings)
        try:
            stereo = StereoSource(first, open_source(right, settings=settings))
        except InputError:
            first.close()
            raise
        read, closer = stereo_reader(stereo), stereo.close
    try:
        if resume is not None:
            session.note("resumed")
            console.print(f"resuming {resume}: {len(session)} views kept so far")
        else:
            assert output is not None and board is not None  # checked above for a new session
            session = Session.create(output, board, cameras, target=target)
    except BaseException:
        closer()
        raise
    cap = Capture(session, options=CaptureOptions(target=target))
    server = None
    why = "interrupted"
    if ui:
        from epipolar.apps.capture_web import CaptureServer

        try:
            server = CaptureServer(cap, host=host, port=port, allow_remote=allow_remote).start()
        except BaseException:
            closer()
            cap.close()
            if resume is None:
                session.discard()  # nothing was captured: no session to resume
            raise
        console.print(f"live view at {server.url} (Finish on the page, or Ctrl-C, ends the capture)")
    try:
        warned: list[str | None] = [None]

        def show(out: FrameOutcome) -> None:
            s = cap.status()
            if s.warning and s.warning != warned[0]:
                err_console.print(f"warning: {s.warning}", markup=False, highlight=False)
                warned[0] = s.warning
            if not ui and not quiet:
                console.print(_progress_line(cap, out), markup=False, highlight=False)
        why = run_capture(cap, read, max_frames=max_frames, on_frame=show)
        if ui and why in ("end", "max-frames", "device"):
            console.print("the source has no more frames; press Finish on the page (or Ctrl-C)")
            while not cap.finished:
                time.sleep(0.2)
    except KeyboardInterrupt:
        why = "interrupted"
    finally:
        closer()
        if server is not None:
            server.stop()
        cap.wait_for_calibration()  # the running calibration's worker ends before the final one
        cap.close()
    if stereo is not None:
        offsets = stereo.describe_offsets()
        console.print(offsets, markup=False, highlight=False)
        session.note(offsets)
    messages = {"target": f"target met ({target.describe() if target else ''})", "end": cap.stop_message,
                "finished": "finished", "max-frames": f"{max_frames} frames read", "interrupted": "interrupted",
                "device": cap.stop_message}
    if why == "device":
        console.print(f"{cap.stop_message}, in {session.folder}", markup=False, highlight=False)
    else:
        console.print(f"{messages[why]}: {len(session)} views kept in {session.folder}", markup=False, highlight=False)
    if why == "device":
        err_console.print(f"{cap.stop_message}; resume with --resume {session.folder}", markup=False, highlight=False)
    if no_calibrate:
        return 0
    try:
        path, result = calibrate_session(session)
    except CalibrationError as exc:
        err_console.print(f"not calibrated yet: {exc}", markup=False, highlight=False)
        console.print(f"continue with: epipolar capture --resume {session.folder} ...")
        return 1
    console.print(f"calibrated: verdict {result.verdict.value}; wrote {path}")
    return 0


COMMANDS = [capture]
