"""Benchmark part: ``epipolar check --fix`` (issue 14) on rigs whose right camera turned since calibration.

Three sets, each with its own true rig: the synthetic depth-strip scene (1–10 m, exact truth),
the OpenCV sample pairs (their own calibration as truth), and the Middlebury scenes (their
rectified rig as truth, the right image turned synthetically by a homography ``K·ΔR·K⁻¹``).
Every run is the command itself (``main([...])`` in-process, ``--json``), on files.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import math
import tempfile
from pathlib import Path

import cv2
import numpy as np

from common import detect_cached
from epipolar.calibration.correction import rotate_right_camera
from epipolar.calibration.stereo import calibrate_stereo
from epipolar.calibration.stereo_types import StereoOptions
from epipolar.cli import main
from epipolar.core.camera import ImageSize
from epipolar.core.geometry import Pose
from epipolar.depth.stereo_depth import StereoDepth
from epipolar.io.middlebury import import_middlebury, load_middlebury_scene
from epipolar.io.rig_file import open_rig, save_rig
from epipolar.sources.pairs import pair_files
from epipolar.stereo.rectification import rectified_pair, rectify_calibrated
from epipolar.stereo.rig import StereoRig
from epipolar.synth.cameras import demo_rig
from epipolar.synth.scenes import depth_scene, plane_scene
from epipolar.synth.trace import rectified_depth, rectified_panel_index, render_scene
from epipolar.targets.board import parse_board

TURNS = [("pitch", 0.2), ("pitch", 0.5), ("pitch", 1.0), ("roll", 0.2), ("roll", 0.5), ("roll", 1.0)]


def _check(rig_path: Path, left: str, right: str, *extra: str) -> tuple[int, dict]:
    """``epipolar check --rig RIG LEFT RIGHT --json ...``: exit code and the JSON it printed."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        code = main(["check", "--rig", str(rig_path), left, right, "--json", *extra])
    text = out.getvalue()
    return code, json.loads(text[text.index("{"):]) if "{" in text else {}


def _fix(rig_path: Path, left: str, right: str, out: Path) -> tuple[int, dict]:
    code, result = _check(rig_path, left, right, "--fix", "-o", str(out))
    return code, result.get("correction", {})


def _turn(kind: str, deg: float) -> tuple[float, float]:
    return (deg, 0.0) if kind == "pitch" else (0.0, deg)


def _strip_depth_error(rig, rect, scene, left, right) -> tuple[float, float]:
    """Worst |median relative depth error| over the 1–10 m strips, and the measured fraction."""
    frame = StereoDepth(rig, rect, near_m=0.8, far_m=12.0)(left, right)
    truth = rectified_depth(rect, scene)
    panel = rectified_panel_index(rect, scene)
    worst = 0.0
    for i in range(len(scene.panels) - 1):  # the last panel is the back wall
        inside = (panel == i) & np.isfinite(frame.depth_m)
        if inside.sum() < 50:
            return math.inf, frame.valid_fraction
        worst = max(worst, abs(float(np.median((frame.depth_m[inside] - truth[inside]) / truth[inside]))))
    return worst, frame.valid_fraction


def _synthetic(folder: Path, size: ImageSize, num, met, key, cmd) -> tuple[list[list[str]], list[list[str]], int]:
    rig = demo_rig(image_size=size)
    rect = rectify_calibrated(rig)
    scene = depth_scene(rig, rect=rect)
    left, right = render_scene(rig.left, scene), render_scene(rig.right, scene, camera_from_scene=rig.right_from_left)
    lp, rp = folder / f"synth_{size}_l.png", folder / f"synth_{size}_r.png"
    cv2.imwrite(str(lp), left)
    cv2.imwrite(str(rp), right)
    save_rig(folder / "true.json", rig)
    _, true = _check(folder / "true.json", str(lp), str(rp))
    rows = []
    for kind, deg in TURNS:
        believed = rotate_right_camera(rig, rect, *_turn(kind, deg))
        save_rig(folder / "believed.json", believed)
        before_err, _ = _strip_depth_error(believed, rectify_calibrated(believed), scene, left, right)
        code, fix = _fix(folder / "believed.json", str(lp), str(rp), folder / "fixed.json")
        if code != 0:
            rows.append([f"synthetic {size}", f"{kind} {deg:g}°", "–", "–", "–", num(true["vertical_px"], 3), "–",
                         "–", "–", f"not corrected: {fix.get('reason', '?')}", met(False), cmd(key)])
            continue
        fixed = open_rig(folder / "fixed.json")
        fixed_rig, fixed_rect = fixed.rig, fixed.stored_rectification
        err, valid = _strip_depth_error(fixed_rig, fixed_rect, scene, left, right)
        after = fix["vertical_error_after"]["median_px"]
        got = fix["pitch_deg"] if kind == "pitch" else fix["roll_deg"]
        ok = after <= true["vertical_px"] + 0.1 and err <= 0.005
        rows.append([f"synthetic {size}", f"{kind} {deg:g}°", f"{got:+.3f} ± {max(fix[kind + '_std_deg'], 1e-4):.4f}°",
                     num(fix["vertical_error_before"]["median_px"], 2), f"**{num(after, 3)}**",
                     num(true["vertical_px"], 3), str(fix["n_matches"]), f"{100 * before_err:.2f}",
                     f"**{100 * err:.3f}**", f"measured {100 * valid:.0f} %", met(ok), cmd(key)])
    # the good rig: never corrected
    applied = _good_rig(folder / "true.json", str(lp), str(rp), folder / "fixed.json")
    # one far plane: refused with the reason
    far = plane_scene(rig, 10.0)
    fl, fr = folder / "far_l.png", folder / "far_r.png"
    cv2.imwrite(str(fl), render_scene(rig.left, far))
    cv2.imwrite(str(fr), render_scene(rig.right, far, camera_from_scene=rig.right_from_left))
    save_rig(folder / "believed.json", rotate_right_camera(rig, rect, 0.5, 0.0))
    code, fix = _fix(folder / "believed.json", str(fl), str(fr), folder / "fixed.json")
    refusals = [[f"synthetic {size}", "one plane at 10 m, pitch 0.5°", str(code), fix.get("refusal", "–"),
                 fix.get("reason", "–"), met(code == 5 and fix.get("refusal") == "one-distance"), cmd(key)]]
    return rows, refusals, applied


def _good_rig(rig_path: Path, left: str, right: str, out: Path) -> tuple[int, int]:
    """``check --fix`` of a rig that needs no correction: (1 if it corrected it anyway, 1 if it called it suspect)."""
    code, result = _check(rig_path, left, right, "--fix", "-o", str(out))
    return int(code == 0), int(result.get("status") == "calibration-suspect")


def _real_row(label: str, kind: str, deg: float, code: int, fix: dict, true: dict, num, met, key, cmd) -> list[str]:
    """One row of a real set turned by ``deg`` of ``kind``: what ``check --fix`` fitted against the true rig."""
    after = fix.get("vertical_error_after", {}).get("median_px", math.nan)
    got = fix.get("pitch_deg" if kind == "pitch" else "roll_deg") or math.nan
    ok = code == 0 and after <= true["vertical_px"] + 0.1
    return [label, f"{kind} {deg:g}°",
            f"{got:+.3f} ± {fix.get(kind + '_std_deg') or 0:.4f}°" if code == 0 else fix.get("reason", "?"),
            num(fix.get("vertical_error_before", {}).get("median_px"), 2), f"**{num(after, 3)}**",
            num(true["vertical_px"], 3), str(fix.get("n_matches", 0)), "–", "–", "–", met(ok), cmd(key)]


def _opencv(ctx, folder: Path, num, met, key, cmd) -> tuple[list[list[str]], int, int]:
    data = ctx.data / "opencv_stereo_sample"
    board = parse_board("chessboard:9x6:25mm")  # the square size is not known; rows are in pixels either way
    pairs = pair_files(str(data / "left*"), str(data / "right*"))
    dets_l = detect_cached(ctx, [p.left_path for p in pairs], board)
    dets_r = detect_cached(ctx, [p.right_path for p in pairs], board)
    calibration = calibrate_stereo(dets_l, dets_r, board, options=StereoOptions())
    save_rig(folder / "sample_true.json", calibration)
    rig, rect = calibration.rig, calibration.rectification
    lefts, rights = str(data / "left*.jpg"), str(data / "right*.jpg")
    _, true = _check(folder / "sample_true.json", lefts, rights)
    rows = []
    for kind, deg in TURNS:
        believed = rotate_right_camera(rig, rect, *_turn(kind, deg))
        save_rig(folder / "sample_believed.json", believed)
        code, fix = _fix(folder / "sample_believed.json", lefts, rights, folder / "sample_fixed.json")
        rows.append(_real_row(f"OpenCV sample, {len(pairs)} pairs", kind, deg, code, fix, true, num, met, key, cmd))
    applied = tried = suspect = 0
    for p in pairs:  # the good rig, pair by pair: never corrected
        fixed, suspected = _good_rig(folder / "sample_true.json", str(p.left_path), str(p.right_path),
                                     folder / "sample_fixed.json")
        applied, suspect, tried = applied + fixed, suspect + suspected, tried + 1
    return rows, (applied, suspect), tried


def _middlebury_rig(scene) -> tuple[StereoRig, object, str]:
    if scene.calib_path is not None:
        rig, rect = import_middlebury(scene.calib_path)
        return rig, rect, "calib.txt"
    h, w = scene.left.shape[:2]
    f = float(w)  # no calib.txt (2001-2005 sets): a nominal focal length, 53° across
    K = np.array([[f, 0.0, (w - 1) / 2], [0.0, f, (h - 1) / 2], [0.0, 0.0, 1.0]])
    rig, rect = rectified_pair(ImageSize(w, h), K, K, 0.1)
    return rig, rect, f"nominal f = {f:g} px"


def _middlebury(ctx, folder: Path, num, met, key, cmd) -> tuple[list[list[str]], int, int]:
    root = ctx.data / "middlebury"
    rows = []
    applied = tried = suspect = 0
    for scene_dir in sorted(p for p in root.iterdir() if p.is_dir()):
        scene = load_middlebury_scene(scene_dir)
        rig, rect, how = _middlebury_rig(scene)
        save_rig(folder / "mb_believed.json", rig, rectification=rect)
        lp, rp = folder / "mb_l.png", folder / "mb_r.png"
        cv2.imwrite(str(lp), scene.left)
        cv2.imwrite(str(rp), scene.right)
        fixed, suspected = _good_rig(folder / "mb_believed.json", str(lp), str(rp), folder / "mb_fixed.json")
        applied, suspect, tried = applied + fixed, suspect + suspected, tried + 1
        h, w = scene.left.shape[:2]
        K = rig.right.K
        for kind, deg in TURNS:
            omega = np.zeros(3)
            omega[0 if kind == "pitch" else 2] = math.radians(deg)
            turn = cv2.Rodrigues(omega)[0]  # the right camera turned about its centre (camera axes = rectified)
            warped = cv2.warpPerspective(scene.right, K @ turn @ np.linalg.inv(K), (w, h), flags=cv2.INTER_CUBIC)
            cv2.imwrite(str(rp), warped)
            true_rig = StereoRig(rig.left, rig.right, Pose(turn @ rig.right_from_left.R, turn @ rig.right_from_left.t))
            true_rect = dataclasses.replace(rect, R2=turn.T @ rect.R2)
            save_rig(folder / "mb_true.json", true_rig, rectification=true_rect)
            _, true = _check(folder / "mb_true.json", str(lp), str(rp))
            code, fix = _fix(folder / "mb_believed.json", str(lp), str(rp), folder / "mb_fixed.json")
            rows.append(_real_row(f"Middlebury {scene.name} ({how})", kind, deg, code, fix, true, num, met, key, cmd))
        cv2.imwrite(str(rp), scene.right)
    return rows, (applied, suspect), tried


def section_correction(ctx, key: str, *, cmd, num, table, met, skipped) -> list[str]:
    lines = ["### 4f. `epipolar check --fix`: rigs whose right camera turned since calibration", ""]
    header = ["set", "turn since calibration", "correction fitted (the turn back ± σ)", "vertical error before, median px",
              "after, median px", "the true rig's, median px", "matches", "depth error before, worst strip %",
              "depth error after, worst strip %", "", "after ≤ the true rig's + 0.1 px (and depth ≤ 0.5 %)?",
              "command"]
    rows, refusals, good = [], [], []
    with tempfile.TemporaryDirectory(dir=ctx.tmp) as tmp:
        folder = Path(tmp)
        for size in (ImageSize(320, 240), ImageSize(640, 480)):
            r, refused, (applied, suspect) = _synthetic(folder, size, num, met, key, cmd)
            rows += r
            refusals += refused
            good.append([f"synthetic {size}", "1", str(suspect), str(applied), met(applied == 0), cmd(key)])
        for name, label, measure in (("opencv_stereo_sample", "OpenCV sample, each pair alone", _opencv),
                                     ("middlebury", "Middlebury, each scene", _middlebury)):
            if not (ctx.data / name).is_dir():
                lines += skipped(name, ctx.data / name)
                continue
            r, (applied, suspect), tried = measure(ctx, folder, num, met, key, cmd)
            rows += r
            good.append([label, str(tried), str(suspect), str(applied), met(applied == 0), cmd(key)])
    lines += table(header, rows) + [""]
    lines += table(["good rig on", "pairs checked", "checks that said suspect", "corrections applied", "zero?",
                    "command"], good) + [""]
    lines += table(["set", "scene", "exit code", "refusal", "reason (as printed)", "refused with the reason?",
                    "command"], refusals) + [""]
    lines += [("Each row runs `epipolar check --rig BELIEVED LEFT RIGHT --fix -o fixed.json --json` on files. The "
               "believed rig is the true one with its right camera turned about its centre by the angle given (about "
               "the rectified x axis: pitch; z: roll); `--fix` fits the turn back from SIFT matches consistent with "
               "each pair's own F, writes the corrected rig, and its record gives the vertical error before and after "
               "on those matches; 'the true rig's' is `epipolar check --rig TRUE` on the same images (the same "
               "matches). Synthetic: the 1–10 m strip scene through the demo rig; depth error is the worst median "
               "relative error over the ten strips, against ray-cast truth, with the rig file before and after. OpenCV "
               "sample: the 13 pairs together, truth = epipolar's calibration of them (square size unknown: 25 mm "
               "assumed; pixels do not depend on it). Middlebury: the right image warped by K·ΔR·K⁻¹ (a turn of the "
               "right camera about its centre), truth = the scene's rig with that turn; scenes without calib.txt get "
               "a nominal focal length. The good rig is corrected nowhere: `--fix` on the true rig of each pair (or "
               "scene) alone must write nothing (a rig is corrected only when the check calls it suspect, and only when a turn "
               "lowers its vertical error). 'After' may be below the true rig's: the Middlebury 2014 and 2005 rigs leave a "
               "vertical error of their own (0.2–0.3 px median), part of which is a small turn that `--fix` removes too. "
               "One far plane: a textured plane 10 m away filling the view, the rig "
               "file turned by 0.5° of pitch: refused, with the reason printed."), ""]
    return lines
