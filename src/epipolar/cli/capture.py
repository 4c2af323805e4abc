"""``epipolar capture``: guided calibration capture from live cameras (or a video), kept in a session folder."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import click

from epipolar.calibration.capture import Capture, CaptureOptions, run_capture
from epipolar.calibration.capture_rules import FrameOutcome, Target
from epipolar.calibration.mono import calibrate_camera
from epipolar.calibration.session import Session
from epipolar.calibration.types import CalibrationOptions
from epipolar.cli._common import BOARD, LENGTH, console, err_console, guard_outputs
from epipolar.cli._options import fisheye_terms_of, fisheye_terms_option, lens_model_option
from epipolar.cli._vocabulary import QUIET, Command, pair_sources
from epipolar.core.camera import LensModel
from epipolar.core.errors import CalibrationError, InputError
from epipolar.detection.detect import detect_images
from epipolar.detection.types import DetectOptions
from epipolar.io.camera_file import load_camera, save_camera
from epipolar.io.rig_file import save_rig
from epipolar.sources.frames import CameraSettings, ImageFilesSource, is_device_spec, open_source
from epipolar.sources.live import single_reader, stereo_reader
from epipolar.sources.stereo import SideBySideSource, StereoSource
from epipolar.targets.board import Board


def _progress_line(capture: Capture, out: FrameOutcome) -> str:
    s = capture.status()
    c = s.coverage
    def bar(v: float) -> str:
        return "█" * round(8 * v) + "·" * (8 - round(8 * v))

    unc = "–" if s.uncertainty is None else (f"{s.uncertainty:.2f} px" if s.uncertainty_unit == "px"
                                            else f"{100 * s.uncertainty:.2f} cm")
    if s.limit is not None and s.uncertainty is not None:
        unc += f" (target {s.limit:g})" if s.uncertainty_unit == "px" else f" (target {100 * s.limit:g} cm)"
    line = (f"frame {out.index:5d}  kept {s.kept:3d}  X {bar(c.x)} Y {bar(c.y)} size {bar(c.size)} tilt {bar(c.tilt)}"
            f"  verdict {s.verdict or '–'}  ± {unc}  | {out.reason}")
    if s.suggestion is not None:
        line += f"\n    next: {s.suggestion['words']}"
    return line


def calibrate_session(session: Session, *, progress: Callable[[str], None] | None = None,
                      target: Target | None = None, lens: CalibrationOptions | None = None,
                      choose_model: bool = False) -> tuple[Path, Any]:
    """Calibrate a session's kept views as ``calibrate`` (``calibrate-stereo``) would, with their default
    options and ``lens``'s model (``--model``, ``--fisheye-terms``; with ``choose_model`` the model of its
    family the views determine, as ``--model auto`` and ``--fisheye-terms auto`` choose it): writes
    camera.json (mono, graded at a projection target's ``--distance`` as ``calibrate --distance`` grades) or
    rig.json (stereo, with a depth target's range in its depth table) into it."""
    board = session.board
    lens = lens if lens is not None else CalibrationOptions()
    if len(session.cameras) == 1:
        dets = detect_images(session.image_paths(), board, options=DetectOptions(), workers=1)
        at = None if target is None else target.distance_m
        one = CalibrationOptions(model=lens.model, fisheye_terms=lens.fisheye_terms, distance_m=at)
        if choose_model:
            from epipolar.calibration.model_choice import calibrate_auto

            calib = calibrate_auto(dets, board, options=one)
        else:
            calib = calibrate_camera(dets, board, options=one)
        return save_camera(session.folder / "camera.json", calib), calib
    from epipolar.calibration.stereo import calibrate_stereo
    from epipolar.calibration.stereo_types import StereoOptions

    left = detect_images(session.image_paths("left"), board, options=DetectOptions(), workers=1)
    right = detect_images(session.image_paths("right"), board, options=DetectOptions(), workers=1)
    mono = CalibrationOptions(model=lens.model, fisheye_terms=lens.fisheye_terms)
    options = StereoOptions(model=lens.model, mono=mono)
    if target is not None and target.range_m is not None:
        options = replace(options, ranges_m=tuple(sorted({*options.ranges_m, float(target.range_m)})))
    res = calibrate_stereo(left, right, board, options=options)
    return save_rig(session.folder / "rig.json", res), res


@click.command(cls=Command, to_inputs=("--camera", "--left", "--right"))
@click.option("--board", "board", type=BOARD, default=None, help="Board spec (chessboard:9x6:25mm counts INNER corners).")
@click.argument("inputs", nargs=-1, metavar="SRC | LEFT RIGHT")
@click.option("--sbs", is_flag=True,
              help="Stereo from one device or video whose frames hold both views side by side (left view on the left).")
@click.option("-o", "--output", "output", type=click.Path(), default=None,
              help="Session folder to create (with --simulate: the camera or rig file to write).")
@click.option("--resume", "resume", type=click.Path(file_okay=False), default=None, help="Continue this session folder.")
@click.option("--target", "target_text", default=None, metavar="TARGET",
              help="Aim at and stop when met: projection uncertainty over a share of the image (0.3px@95%), "
                   "intrinsics std (0.2px), or depth error at a range (1cm@2m; for a rig, its depth σ there).")
@click.option("--distance", "distance_m", type=LENGTH, default=None,
              help="With a projection target: of points at this distance (default: at infinity).")
@lens_model_option(help="The lens model the running and the final calibration fit (fisheye for a fisheye lens; with "
                   "--simulate the truth's model is taken). auto (one camera): each calibration takes the richest "
                   "of rational, standard and standard with k3 held at 0 that the views determine, as calibrate's.")
@fisheye_terms_option(auto="(one camera) each calibration takes the most terms the views determine whose field "
                          "covers the lens's image circle, as calibrate's.")
@click.option("--guide", type=click.Choice(["auto", "on", "off", "fixed"]), default="auto", show_default=True,
              help="Suggest the next pose (a ghost outline and words) and keep the frame when the board matches it; "
                   "off: keep any still, new view (ROS's rule). auto: on for a camera device and --simulate. "
                   "fixed (--simulate only): the person follows a fixed plan, the board into each corner, edge and "
                   "the centre, tilted 10-45 deg.")
@click.option("--max-frames", type=click.IntRange(min=1), default=None, help="Stop after this many frames.")
@click.option("--simulate", "simulate", type=click.Path(dir_okay=False, exists=True), default=None, metavar="TRUTH",
              help="Simulate the session against this camera (or rig) file: a person holds the board where told "
                   "(with a hand's error), or as an unguided person does with --guide off; -o is the file written.")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="With --simulate: the seed.")
@click.option("--json", "as_json", is_flag=True, help="With --simulate: print one JSON line with the result.")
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
            target_text: str | None, distance_m: float | None, model: str, fisheye_terms: str, guide: str,
            max_frames: int | None,
            simulate: str | None, seed: int, as_json: bool, ui: bool, host: str, port: int, allow_remote: bool,
            width_px: int | None, height_px: int | None, fps: float | None, no_calibrate: bool, quiet: bool) -> int:
    """Capture calibration views, keeping only still, sharp, new ones, into a session folder.

    A live camera is guided: after each kept view the calibration is solved and the pose
    that most lowers the --target figure is shown as a ghost outline on the live image and in
    words; when the board matches it and is still, the frame is kept by itself. A folder of
    photos is judged photo by photo (sharp, board found, not a copy of a kept pose). Kept
    images are written as they are taken, so Ctrl-C or an unplugged camera loses nothing. At
    the end (target met, end of a video, Ctrl-C, or Finish on the page) the session is
    calibrated (docs/capture.md).

    \b
    Examples:
      epipolar capture --board chessboard:9x6:25mm 0 -o session/ --target 0.3px@95% --ui
      epipolar capture --board chessboard:9x6:25mm photos/ -o session/
      epipolar capture --board chessboard:9x6:25mm 0 1 -o rig-session/ --target 1cm@2m
      epipolar capture --board chessboard:9x6:25mm --sbs 0 -o rig-session/
      epipolar capture --resume session/ 0
      epipolar capture --simulate camera.json --board chessboard:9x6:25mm --guide on --target 0.3px@95% \\
          --max-frames 80 --seed 1 -o cam.json --json
    """
    try:
        target = Target.parse(target_text, distance_m=distance_m) if target_text is not None else None
    except InputError as exc:
        raise click.BadParameter(str(exc), param_hint="--target") from None
    if distance_m is not None and target is None:
        raise click.UsageError("--distance goes with a projection --target like 0.3px@95%")
    terms, auto_terms = fisheye_terms_of(fisheye_terms, model)
    choose = model == "auto" or auto_terms
    if simulate is not None:
        if model != "standard" or fisheye_terms != "4":
            raise click.UsageError("--simulate calibrates the truth file's lens model; leave --model and "
                                   "--fisheye-terms out")
        return _simulate(simulate, board, output, target, guide, max_frames, seed, as_json, quiet,
                         given=bool(inputs or sbs or resume or ui))
    if as_json:
        raise click.UsageError("--json goes with --simulate")
    if guide == "fixed":
        raise click.UsageError("--guide fixed is a simulated person's fixed plan: it goes with --simulate")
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
    if choose and camera is None:
        raise click.UsageError(f"{'--model' if model == 'auto' else '--fisheye-terms'} auto chooses one camera's lens "
                               "model; a rig's capture takes a named model")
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
    source = None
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
    stills = isinstance(source, ImageFilesSource)
    live = any(s is not None and is_device_spec(s) for s in (camera, left, sbs_source))
    guided = guide == "on" or (guide == "auto" and live)
    if guided and stills:
        closer()
        if resume is None:
            session.discard()
        raise click.UsageError("--guide on: photos already taken cannot follow a suggestion; leave --guide out")
    lens = CalibrationOptions(model=LensModel.STANDARD if model == "auto" else LensModel(model),
                              fisheye_terms=terms)
    running = replace(lens, holdout_folds=5, distance_m=None if target is None else target.distance_m)
    cap = Capture(session, options=CaptureOptions(target=target, guide=guided, stills=stills, calibration=running,
                                                  choose_model=choose))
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
        why = run_capture(cap, read, max_frames=max_frames, on_frame=show, stop_when_done=not stills)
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
        path, result = calibrate_session(session, target=target, lens=lens, choose_model=choose)
    except CalibrationError as exc:
        err_console.print(f"not calibrated yet: {exc}", markup=False, highlight=False)
        console.print(f"continue with: epipolar capture --resume {session.folder} ...")
        return 1
    console.print(f"calibrated: verdict {result.verdict.value}; wrote {path}")
    return 0


def _simulate(truth_path: str, board: Board | None, output: str | None, target: Target | None, guide: str,
              max_frames: int | None, seed: int, as_json: bool, quiet: bool, *, given: bool) -> int:
    """``capture --simulate``: a session against a known camera or rig, the result written and said."""
    import json
    import math

    from epipolar.apps.capture_sim import SimulationOptions, simulate_capture, simulate_rig_capture
    from epipolar.io.camera_source import file_kind
    from epipolar.io.rig_file import load_rig

    if given:
        raise click.UsageError("--simulate makes its own views: give no SRC, LEFT RIGHT, --sbs, --resume or --ui")
    if board is None:
        raise click.UsageError("--simulate needs --board")
    if output is None:
        raise click.UsageError("--simulate needs -o FILE (the calibrated camera or rig is written there)")
    guard_outputs(text_outputs=[output], inputs=[truth_path])
    rig = file_kind(truth_path) == "rig"
    if rig and target is None:
        raise click.UsageError("--simulate with a rig needs a depth --target like 1cm@2m")
    options = SimulationOptions(guide=guide not in ("off", "fixed"), fixed_plan=guide == "fixed", seed=seed,
                                max_frames=max_frames or 80,
                                target=target if target is not None else SimulationOptions().target)
    t = options.target

    def say(frame: int, views: int, figure: float) -> None:
        if not quiet and not as_json:
            console.print(f"frame {frame:3d}  kept {views:3d}  {t.format(figure if math.isfinite(figure) else None)}"
                          f" (target {t.format(t.limit)})", markup=False, highlight=False)

    if rig:
        rresult = simulate_rig_capture(load_rig(truth_path), board, options=options, progress=say)
        if rresult.calibration is not None:
            save_rig(output, rresult.calibration)
        line, calibrated = rresult.to_dict(), rresult.calibration is not None
        words = (f"{rresult.views} pairs kept in {rresult.frames} frames; target "
                 f"{'met' if rresult.target_met else 'not met'} ({t.format(rresult.figure)}); predicted depth σ "
                 f"{t.format(rresult.predicted_m)}, actual depth error {t.format(rresult.actual_m)}")
    else:
        result = simulate_capture(load_camera(truth_path), board, options=options, progress=say)
        if result.calibration is not None:
            save_camera(output, result.calibration)
        line, calibrated = result.to_dict(), result.calibration is not None
        words = (f"{result.views} views kept in {result.frames} frames; target "
                 f"{'met' if result.target_met else 'not met'} ({t.format(result.figure)}); predicted worst "
                 f"{result.predicted_worst_px:.2f} px, actual worst {result.actual_worst_px:.2f} px (the covariance "
                 f"predicts {result.predicted_worst_median_px:.2f} px for the worst of the same cells, median; the "
                 f"actual one is at its {100 * result.actual_worst_percentile:.0f}th percentile)")
    line = {**line, "guide": options.guide, "fixed_plan": options.fixed_plan, "seed": seed, "target": t.describe(),
            "output": output if calibrated else None}
    if as_json:
        click.echo(json.dumps(line))
    elif not quiet:
        console.print(words + (f"; wrote {output}" if calibrated else ""), markup=False, highlight=False)
    if not calibrated:
        err_console.print("not calibrated: fewer than three views were kept", markup=False, highlight=False)
        return 1
    return 0


COMMANDS = [capture]
