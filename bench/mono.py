"""Mono calibration against the OpenCV tutorial pipeline on the real sets (the stereo sample, fisheye, 6 MP, ChArUco).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import cv2
import numpy as np

import tutorial
from common import (
    Context,
    cache_key,
    cmd,
    epipolar_objs_imgs,
    folds_label,
    images,
    median_max,
    met,
    ms,
    num,
    ratio_x,
    short_error,
    single_threaded,
    skipped,
    table,
    times_x,
)
from epipolar.apps.capture_sim import truth_lens
from epipolar.calibration.lens_field import field_limit, field_radius_px
from epipolar.calibration.model_choice import calibrate_auto
from epipolar.calibration.mono import calibrate_camera
from epipolar.calibration.types import CalibrationOptions
from epipolar.core.camera import LensModel
from epipolar.detection.detect import detect_board, detect_images
from epipolar.sources.images import read_image
from epipolar.targets.board import Board, parse_board

MONO_HEADER = ["camera", "pipeline", "boards found", "fit RMS px", "held-out RMS px", "held-out by",
               "held-out ÷ tutorial (11,11) / (5,5)", "verdict", "target", "met?", "command"]



def _mono_rows(ctx: Context, key: str, label: str, paths: list[Path], board: Board, model: LensModel,
               target_holdout_px: float | None, fisheye_guess_px: float | None = None) -> tuple[list[list[str]], dict]:
    """Tutorial (11,11) and (5,5), epipolar, and epipolar's corners through the tutorial's leave-one-out."""
    n = len(paths)
    tut = tutorial.detect_chessboards([str(p) for p in paths], board.pattern_size)
    ctx.detections[cache_key("tutorial", board, paths)] = tut
    objp = tutorial.chessboard_points(board.cols, board.rows, board.pitch_m)
    fisheye = model is LensModel.FISHEYE
    facts: dict = {"n": n, "tut_found": tut.n_found}

    def fit(objs, imgs, size, guess):
        if fisheye:
            return tutorial.calibrate_fisheye(objs, imgs, size, f_guess_px=guess)
        return tutorial.calibrate_pinhole(objs, imgs, size)

    variants = [("tut11", 11, fisheye_guess_px), ("tut5", 5, fisheye_guess_px)]
    if fisheye:
        variants.append(("tut11_noguess", 11, None))
    for name, hw, guess in variants:
        imgs = tut.refined(hw)
        facts[name] = fit([objp] * len(imgs), imgs, tut.size, guess)
    b11, b5 = facts["tut11"].holdout_rms_px, facts["tut5"].holdout_rms_px

    def ratios(value):
        return f"{ratio_x(value, b11)} / {ratio_x(value, b5)}"

    rows = []
    for name, hw, guess in variants:
        res = facts[name]
        if fisheye:
            what = (f"tutorial: findChessboardCorners + cornerSubPix ({hw},{hw}) + fisheye.calibrate, "
                    + (f"K guess fx={guess:g}" if guess else "no K guess"))
        else:
            what = f"tutorial: findChessboardCorners + cornerSubPix ({hw},{hw}) + calibrateCamera"
        if res.error:
            failure = "fails: " + short_error(res.error)
            rows.append([label, what, f"{tut.n_found}/{n}", failure] + ["–"] * 6 + [cmd(key)])
            continue
        loo = "leave-one-out" + (f" ({res.holdout_failed} folds failed)" if res.holdout_failed else "")
        rows.append([label, what, f"{tut.n_found}/{n}", num(res.rms_px), num(res.holdout_rms_px), loo,
                     ratios(res.holdout_rms_px), "–", "–", "–", cmd(key)])

    options = CalibrationOptions(model=model)
    t0 = time.perf_counter()
    dets = detect_images([str(p) for p in paths], board)
    cal = calibrate_camera(dets, board, options=options)
    facts["epipolar_s"] = time.perf_counter() - t0
    ctx.detections[cache_key("epipolar", board, paths)] = dets
    facts["cal"] = cal
    ok, target = None, "–"
    if target_holdout_px is not None:
        ok = cal.n_used == n and cal.holdout_rms_px is not None and cal.holdout_rms_px <= target_holdout_px
        target = f"{n}/{n}, held-out ≤ {target_holdout_px:g} px" + (", no user guess" if fisheye else "")
    rows.append([label, f"**epipolar**: detect_images + calibrate_camera (model {model})", f"{cal.n_used}/{n} used",
                 num(cal.rms_px), num(cal.holdout_rms_px), folds_label(cal, options), ratios(cal.holdout_rms_px),
                 str(cal.verdict), target, met(ok), cmd(key)])
    # epipolar's corners through exactly the tutorial's solver and leave-one-out
    objs, imgs = epipolar_objs_imgs(dets, board)
    size = next(d.image_size for d in dets if d.found).cv
    res = fit(objs, imgs, size, fisheye_guess_px)
    solver = f"fisheye.calibrate (K guess fx={fisheye_guess_px:g})" if fisheye else "calibrateCamera"
    rows.append([label, f"epipolar corners + tutorial {solver}", f"{len(objs)}/{n}", num(res.rms_px),
                 num(res.holdout_rms_px), "leave-one-out", ratios(res.holdout_rms_px), "–", "–", "–", cmd(key)])
    facts["epi_corners_tut"] = res
    return rows, facts



def section_mono_stereo(ctx: Context, key: str) -> list[str]:
    folder = ctx.data / "opencv_stereo_sample"
    out = ["### 1a. OpenCV sample stereo set (640x480, 9x6, 13 views per camera)", ""]
    if not folder.is_dir():
        return out + skipped("opencv_stereo_sample", folder)
    board = parse_board("chessboard:9x6:25mm")  # the square size is arbitrary: pixel errors do not depend on it
    rows, facts = [], {}
    for side in ("left", "right"):
        r, facts[side] = _mono_rows(ctx, key, side, images(folder, f"{side}*.jpg"), board, LensModel.STANDARD, 0.20)
        rows += r
    out += table(MONO_HEADER, rows) + [""]
    L, R = facts["left"], facts["right"]
    out.append(
        f"What this shows: the tutorial's (11,11) window gives held-out {num(L['tut11'].holdout_rms_px, 2)}/"
        f"{num(R['tut11'].holdout_rms_px, 2)} px (left/right); a (5,5) window gives "
        f"{num(L['tut5'].holdout_rms_px, 2)}/{num(R['tut5'].holdout_rms_px, 2)} px; epipolar, with no window to choose, "
        f"gives {num(L['cal'].holdout_rms_px, 2)}/{num(R['cal'].holdout_rms_px, 2)} px held-out with "
        f"{L['cal'].n_used}/{L['n']} and {R['cal'].n_used}/{R['n']} views used. Its corners through the tutorial's own "
        f"solver and leave-one-out give {num(L['epi_corners_tut'].holdout_rms_px, 2)}/"
        f"{num(R['epi_corners_tut'].holdout_rms_px, 2)} px"
        + (", so the gain comes from the corners, not from the error measure."
           if all(abs(x['epi_corners_tut'].holdout_rms_px - x['cal'].holdout_rms_px) < 0.02 for x in (L, R))
           else " (the two error measures differ here by more than 0.02 px)."))
    return out + [""]



def section_mono_fisheye(ctx: Context, key: str) -> list[str]:
    folder = ctx.data / "fisheye_stereo_sourishg"
    out = ["### 1b. Fisheye stereo set (960x600, 9x6, 24.23 mm, 29 views per camera), fisheye model", ""]
    if not folder.is_dir():
        return out + skipped("fisheye_stereo_sourishg", folder)
    board = parse_board("chessboard:9x6:24.23mm")
    rows, facts = [], {}
    for side in ("left", "right"):
        r, facts[side] = _mono_rows(ctx, key, side, images(folder, f"{side}*.jpg"), board, LensModel.FISHEYE, 0.25,
                                    fisheye_guess_px=250.0)
        rows += r
    out += table(MONO_HEADER, rows) + [""]
    L, R = facts["left"], facts["right"]
    noguess = L["tut11_noguess"].error or R["tut11_noguess"].error
    out.append(
        f"What this shows: the tutorial finds {L['tut_found']}/{L['n']} and {R['tut_found']}/{R['n']} boards "
        "(left/right). "
        f"Given fx = 250 px it reaches held-out {num(L['tut11'].holdout_rms_px, 2)}/{num(R['tut11'].holdout_rms_px, 2)} px "
        f"with the (11,11) window and {num(L['tut5'].holdout_rms_px, 2)}/{num(R['tut5'].holdout_rms_px, 2)} px with (5,5)"
        + (f"; without the guess fisheye.calibrate fails ({short_error(noguess)})" if noguess else
           "; without the guess it also converged in this run")
        + f". epipolar, with no guess and no window to choose, uses {L['cal'].n_used}/{L['n']} and "
        f"{R['cal'].n_used}/{R['n']} views at held-out {num(L['cal'].holdout_rms_px, 2)}/"
        f"{num(R['cal'].holdout_rms_px, 2)} px (detection + calibration {L['epipolar_s']:.0f}/{R['epipolar_s']:.0f} s).")
    return out + [""] + _fisheye_terms(ctx, key, folder, board)


def _fisheye_terms(ctx: Context, key: str, folder: Path, board: Board) -> list[str]:
    """The fisheye model's Kannala-Brandt terms (``--fisheye-terms``) on the same detections: fit, held-out error,
    where each fit's field ends against the lens's image circle, and the verdict."""
    rows = []
    for side in ("left", "right"):
        dets = detect_images([str(p) for p in images(folder, f"{side}*.jpg")], board, workers=1)
        for terms in (4, 3, 2, 1, "auto"):
            if terms == "auto":  # the walk from 4 terms down that --fisheye-terms auto makes
                cal = calibrate_auto(dets, board, options=CalibrationOptions(model=LensModel.FISHEYE))
                terms = f"auto (chose {truth_lens(cal.camera)[1]})"
            else:
                cal = calibrate_camera(dets, board, options=CalibrationOptions(model=LensModel.FISHEYE,
                                                                               fisheye_terms=terms))
            cam, u = cal.camera, cal.uncertainty
            theta, reach = field_limit(cam), field_radius_px(cam)
            circle = cam.image_circle
            codes = ", ".join(f"{r.code} ({r.severity})" for r in cal.reasons if r.severity.value != "info") or "–"
            rows.append([side, str(terms), num(cal.rms_px), num(cal.holdout_rms_px),
                         f"{np.degrees(theta):.1f}° at {reach:.0f} px",
                         "–" if circle is None else f"{circle.radius_px:.0f} px",
                         "–" if u is None else f"{100 * u.outside_fraction:.1f}",
                         "–" if u is None else num(u.p95_px, 2), cal.verdict.value, codes,
                         f"`epipolar calibrate --board {board.spec} --model fisheye --fisheye-terms {str(terms).split()[0]} "
                         f"'{side}*.jpg'`"])
    lines = ["The fisheye model's terms on the same detections (`--fisheye-terms`; epipolar only):", ""]
    lines += table(["camera", "terms", "fit RMS px", "held-out RMS px", "field ends", "image circle radius",
                    "no ray, % of the disc", "σ p95 px", "verdict", "findings", "command"], rows)
    lines += ["", "The field ends where the fitted θ(1 + k1 θ² + …) stops growing; beyond it the model maps no ray. "
              "The image circle is measured from the views (their brightest values fall to black at its rim). "
              "`model-too-rich` names the nested fit with one term fewer when it predicts the held-out views as "
              "well and covers more of the disc, or extrapolates more tamely; `--fisheye-terms auto` keeps the most "
              "terms that are neither too rich nor without a ray over more than 0.5 % of the disc.", ""]
    return lines



# published / checked solutions for the 6 MP set (SOURCES.md section 3)
BOUGUET_6MP = {"fx": 2603.90, "fy": 2603.64, "cx": 1594.22, "cy": 949.73, "rms": None,
               "note": "Bouguet toolbox, 16 images (7 not in the data set); pixel error [1.169, 1.215]"}

OPENCV_SB_6MP = {"fx": 2588.8, "fy": 2589.3, "cx": 1597.9, "cy": 931.8, "rms": 1.57,
                 "note": "SOURCES.md check: findChessboardCornersSB + calibrateCamera, same 9 images"}



def section_mono_6mp(ctx: Context, key: str) -> list[str]:
    folder = ctx.data / "chessboard_6mp_visual_servoing"
    out = ["### 1c. 6 MP phone set (3264x1836, 8x6, 9 views), standard model", ""]
    if not folder.is_dir():
        return out + skipped("chessboard_6mp_visual_servoing", folder)
    board = parse_board("chessboard:8x6:25mm")  # square size not stated; pixel quantities do not depend on it
    paths = images(folder, "*.jpg")
    n = len(paths)
    tut = tutorial.detect_chessboards([str(p) for p in paths], board.pattern_size)
    objp = tutorial.chessboard_points(board.cols, board.rows, board.pitch_m)
    imgs = tut.refined(11)
    t11 = tutorial.calibrate_pinhole([objp] * len(imgs), imgs, tut.size)
    options = CalibrationOptions()
    dets = detect_images([str(p) for p in paths], board)
    cal = calibrate_camera(dets, board, options=options)
    c, s = cal.camera, cal.K_std
    header = ["solution", "views", "fx px", "fy px", "cx px", "cy px", "fit RMS px", "held-out RMS px",
              "command / source"]
    rows = [
        ["**epipolar** (± 1 std, " + cal.std_method + ")", f"{cal.n_used}/{n} used",
         f"{c.fx:.1f} ± {s[0, 0]:.1f}", f"{c.fy:.1f} ± {s[1, 1]:.1f}", f"{c.cx:.1f} ± {s[0, 2]:.1f}",
         f"{c.cy:.1f} ± {s[1, 2]:.1f}", num(cal.rms_px), num(cal.holdout_rms_px) + f" ({folds_label(cal, options)})",
         cmd(key)],
        ["tutorial: findChessboardCorners + cornerSubPix (11,11) + calibrateCamera", f"{tut.n_found}/{n}",
         f"{t11.K[0, 0]:.1f}", f"{t11.K[1, 1]:.1f}", f"{t11.K[0, 2]:.1f}", f"{t11.K[1, 2]:.1f}", num(t11.rms_px),
         num(t11.holdout_rms_px) + " (leave-one-out)", cmd(key)],
        ["Bouguet (published in the source repo)", "16", f"{BOUGUET_6MP['fx']:.2f}", f"{BOUGUET_6MP['fy']:.2f}",
         f"{BOUGUET_6MP['cx']:.2f}", f"{BOUGUET_6MP['cy']:.2f}", "1.17 / 1.22 (per axis)", "–", BOUGUET_6MP["note"]],
        ["OpenCV SB (checked when the data was collected)", "9", f"{OPENCV_SB_6MP['fx']:.1f}",
         f"{OPENCV_SB_6MP['fy']:.1f}", f"{OPENCV_SB_6MP['cx']:.1f}", f"{OPENCV_SB_6MP['cy']:.1f}", "1.57", "–",
         OPENCV_SB_6MP["note"]],
    ]
    out += table(header, rows) + [""]
    out.append(f"epipolar verdict: **{cal.verdict}**. Reasons:")
    out += [f"- [{r.severity}] `{r.code}`: {r.message}" for r in cal.reasons]
    out.append("")
    dfx = c.fx - BOUGUET_6MP["fx"]
    dcx = c.cx - BOUGUET_6MP["cx"]
    out.append(
        f"What this shows: on {cal.n_used} views epipolar's fx is {dfx:+.1f} px ({dfx / s[0, 0]:+.1f} std) and cx {dcx:+.1f} px "
        f"({dcx / s[0, 2]:+.1f} std) from the 16-view Bouguet solution, and its std (fx ± {s[0, 0]:.1f} px, "
        f"{100 * s[0, 0] / c.fx:.1f} %) says how little {cal.n_used} views pin down; the verdict is {cal.verdict}, with the "
        f"reasons above. The tutorial pipeline on the same images: fit {num(t11.rms_px, 2)} px, held-out "
        f"{num(t11.holdout_rms_px, 2)} px, against epipolar's {num(cal.rms_px, 2)} / {num(cal.holdout_rms_px, 2)} px.")
    return out + [""]



def section_mono_charuco(ctx: Context, key: str) -> list[str]:
    folder = ctx.data / "charuco_mono3d"
    out = ["### 1d. ChArUco 4K set (3840x2160, charuco:5x10:55mm:43mm:DICT_4X4_50:legacy, 13 views)", ""]
    if not folder.is_dir():
        return out + skipped("charuco_mono3d", folder)
    board = parse_board("charuco:5x10:55mm:43mm:DICT_4X4_50:legacy")
    # in-process timing works on a copy: Board caches OpenCV objects that cannot be pickled,
    # and detect_images must send the board to its worker processes
    timed_board = dataclasses.replace(board)
    paths = images(folder, "Calibration_*.jpg")
    n = len(paths)
    cv_board = tutorial.charuco_board((5, 10), 0.055, 0.043, cv2.aruco.DICT_4X4_50, legacy=True)
    cv_det = cv2.aruco.CharucoDetector(cv_board)
    grays = [read_image(p).image for p in paths]
    image_shape = grays[0].shape
    t_cv = [[] for _ in paths]
    t_epi = [[] for _ in paths]
    cv_found: list[tuple | None] = [None] * n
    with single_threaded():
        for _ in range(ctx.reps):
            for i, gray in enumerate(grays):
                t0 = time.perf_counter()
                corners, ids = tutorial.detect_charuco_one(cv_det, gray)
                t_cv[i].append(time.perf_counter() - t0)
                cv_found[i] = (corners, ids) if ids is not None else None
                t0 = time.perf_counter()
                detect_board(gray, timed_board)
                t_epi[i].append(time.perf_counter() - t0)
    del grays
    objs, imgs = [], []
    for item in cv_found:
        if item is None:
            continue
        o, p = cv_board.matchImagePoints(*item)
        objs.append(o.astype(np.float32))
        imgs.append(p.astype(np.float32))
    size = (int(image_shape[1]), int(image_shape[0]))
    cvfit = tutorial.calibrate_pinhole(objs, imgs, size)
    options = CalibrationOptions()
    dets = detect_images([str(p) for p in paths], board)
    cal = calibrate_camera(dets, board, options=options)
    cv_med, cv_max = median_max([min(t) for t in t_cv])
    ep_med, ep_max = median_max([min(t) for t in t_epi])
    n_cv_corners = sum(len(p) for p in imgs)
    n_ep_corners = sum(int(v.inlier.sum()) if v.inlier is not None else 0 for v in cal.used_views)
    header = ["pipeline", "boards found", "corners used", "fit RMS px", "held-out RMS px", "detection ms median / max",
              "epipolar faster by (median)", "target", "met?", "command"]
    ok = cal.n_used == n and ep_med <= 0.040
    e_objs, e_imgs = epipolar_objs_imgs(dets, board)
    e_fit = tutorial.calibrate_pinhole(e_objs, e_imgs, size)
    rows = [
        ["OpenCV: CharucoDetector.detectBoard (full res) + calibrateCamera", f"{len(objs)}/{n}", str(n_cv_corners),
         num(cvfit.rms_px), num(cvfit.holdout_rms_px) + " (leave-one-out)",
         f"{ms(cv_med, 0)} / {ms(cv_max, 0)}", "–", "–", "–", cmd(key)],
        ["**epipolar**: detect_images + calibrate_camera", f"{cal.n_used}/{n} used", str(n_ep_corners), num(cal.rms_px),
         num(cal.holdout_rms_px) + f" ({folds_label(cal, options)})", f"{ms(ep_med, 0)} / {ms(ep_max, 0)}",
         times_x(cv_med / ep_med), f"{n}/{n}, median ≤ 40 ms", met(ok), cmd(key)],
        ["epipolar corners + OpenCV calibrateCamera", f"{len(e_objs)}/{n}", str(sum(len(p) for p in e_imgs)),
         num(e_fit.rms_px), num(e_fit.holdout_rms_px) + " (leave-one-out)", "–", "–", "–", "–", cmd(key)],
    ]
    out += table(header, rows) + [""]
    out.append(
        f"Detection times: single-threaded (`cv2.setNumThreads(1)`), decode excluded, fastest of {ctx.reps} runs per "
        f"image, then median / max over the {n} images. epipolar verdict: {cal.verdict} "
        f"({'; '.join(r.code for r in cal.reasons)}).")
    out.append("")
    out.append(
        f"What this shows: both find {len(objs)}/{n} (OpenCV) and {cal.n_used}/{n} (epipolar) boards; epipolar's "
        f"median detection is {times_x(cv_med / ep_med)} faster than OpenCV's at full resolution "
        f"({ms(ep_med, 0)} against "
        f"{ms(cv_med, 0)} ms), {'within' if ep_med <= 0.040 else 'above'} the 40 ms target (max {ms(ep_max, 0)} ms). "
        f"Held-out RMS: epipolar {num(cal.holdout_rms_px, 2)} px, OpenCV {num(cvfit.holdout_rms_px, 2)} px; epipolar's "
        f"corners through OpenCV's solver and leave-one-out give {num(e_fit.holdout_rms_px, 2)} px.")
    return out + [""]
