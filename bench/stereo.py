"""Stereo calibration against plain stereoCalibrate: the OpenCV sample, the fisheye set, the webcam rig and synthetic rigs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import tutorial
from common import Context, cmd, detect_cached, met, num, short_error, skipped, table, tutorial_detect_cached
from epipolar import synth
from epipolar.calibration.stereo import calibrate_stereo
from epipolar.calibration.stereo_types import StereoCalibration, StereoOptions
from epipolar.calibration.stereo_verdict import check_stereo
from epipolar.core.camera import CameraModel, ImageSize, LensModel
from epipolar.core.errors import EpipolarError
from epipolar.core.geometry import Pose
from epipolar.core.quality import Severity, Verdict
from epipolar.detection.detect import detect_images
from epipolar.detection.types import Detection, DetectionStatus
from epipolar.sources.pairs import StereoPair, pair_files
from epipolar.stereo.rectification import rectify_points
from epipolar.stereo.rig import StereoRig
from epipolar.targets.board import Board, parse_board

STEREO_HEADER = ["pipeline", "corners", "pairs used", "stereo RMS px", "epipolar error mean px",
                 "rectified vertical error median / p95 px", "baseline", "verdict", "target", "met?", "command"]



@dataclass
class StereoInputs:
    """One real stereo set as both pipelines see it: the pairs, OpenCV's raw corners, epipolar's detections."""

    pairs: list[StereoPair]
    board: Board
    tut_left: tutorial.TutorialDetections
    tut_right: tutorial.TutorialDetections
    dets_left: list[Detection]
    dets_right: list[Detection]

    @property
    def n(self) -> int:
        return len(self.pairs)

    @property
    def size(self) -> tuple[int, int]:
        return self.tut_left.size



def _stereo_inputs(ctx: Context, folder: Path, board: Board) -> StereoInputs:
    """Pairs by file number, and both pipelines' detections (reused from the mono part when it ran)."""
    pairs = pair_files(str(folder / "left*"), str(folder / "right*"))
    left = [p.left_path for p in pairs]
    right = [p.right_path for p in pairs]
    return StereoInputs(pairs, board, tutorial_detect_cached(ctx, left, board),
                        tutorial_detect_cached(ctx, right, board), detect_cached(ctx, left, board),
                        detect_cached(ctx, right, board))



@dataclass
class PlainStereo:
    """The plain-OpenCV stereo pipeline on one set of corners, and the rig's figures measured by epipolar."""

    fit: tutorial.TutorialStereo
    rig: StereoRig | None
    check: StereoCalibration | None
    check_error: str | None = None



def _as_detections(names: list[str], corners: list[np.ndarray | None], size: tuple[int, int]) -> list[Detection]:
    """Corners in board order (or None) as Detections, so that epipolar's checks can measure any rig."""
    out = []
    for name, c in zip(names, corners):
        if c is None:
            out.append(Detection(name=name, status=DetectionStatus.NO_BOARD, reason="not found", image_size=ImageSize(*size)))
        else:
            px = np.asarray(c, dtype=np.float64).reshape(-1, 2)
            out.append(Detection(name=name, status=DetectionStatus.FOUND, reason=None, image_size=ImageSize(*size),
                                 corners_px=px, ids=np.arange(len(px)),
                                 detector="classic"))
    return out



def _plain_stereo(inp: StereoInputs, left: list[np.ndarray | None], right: list[np.ndarray | None], *,
                  model: LensModel, f_guess_px: float | None = None) -> PlainStereo:
    """Mono calibrations on each camera's found views, stereoCalibrate(FIX_INTRINSIC) on the pairs found in both.

    ``left``/``right``: per pair, full-board corners in board order, or None.
    """
    objp = inp.board.points_board.astype(np.float32)
    found_l = [c for c in left if c is not None]
    found_r = [c for c in right if c is not None]
    slot_l = {k: j for j, k in enumerate(k for k, c in enumerate(left) if c is not None)}
    slot_r = {k: j for j, k in enumerate(k for k, c in enumerate(right) if c is not None)}
    pairs = [(slot_l[k], slot_r[k]) for k in range(inp.n) if k in slot_l and k in slot_r]
    if model is LensModel.FISHEYE:
        fit = tutorial.calibrate_stereo_fisheye(objp, found_l, found_r, pairs, inp.size, f_guess_px=f_guess_px)
    else:
        fit = tutorial.calibrate_stereo_pinhole(objp, found_l, found_r, pairs, inp.size)
    if fit.error:
        return PlainStereo(fit, None, None)
    size = ImageSize(*inp.size)
    rig = StereoRig(CameraModel(size, model, fit.left.K, fit.left.dist),
                    CameraModel(size, model, fit.right.K, fit.right.dist), Pose(fit.R, fit.T))
    try:
        check = check_stereo(rig, _as_detections([str(p.left_path) for p in inp.pairs], left, inp.size),
                             _as_detections([str(p.right_path) for p in inp.pairs], right, inp.size), inp.board)
    except EpipolarError as exc:
        return PlainStereo(fit, rig, None, str(exc))
    return PlainStereo(fit, rig, check)



def _tutorial_corners(tut: tutorial.TutorialDetections, half_window: int) -> list[np.ndarray | None]:
    refined = iter(tut.refined(half_window))
    return [next(refined) if r is not None else None for r in tut.raw]



def _epipolar_corners(dets: list[Detection], board: Board) -> list[np.ndarray | None]:
    """epipolar's corners in board order, for full boards (others None)."""
    out = []
    for d in dets:
        if not d.found or len(d.ids) != board.n_points:
            out.append(None)
            continue
        px = np.empty((board.n_points, 2))
        px[np.asarray(d.ids)] = d.corners_px
        out.append(px.astype(np.float32).reshape(-1, 1, 2))
    return out



def _baseline_text(baseline_m: float | None, board: Board, squares: bool) -> str:
    if baseline_m is None or not math.isfinite(baseline_m):
        return "–"
    text = f"{1000 * baseline_m:.1f} mm"
    return f"{baseline_m / board.pitch_m:.3f} squares ({text} at {1000 * board.pitch_m:g} mm)" if squares else text



def _plain_row(label: str, corners: str, res: PlainStereo, inp: StereoInputs, *, squares: bool, key: str) -> list[str]:
    fit = res.fit
    if fit.error:
        return [label, corners, f"{fit.n_pairs}/{inp.n}", "fails: " + short_error(fit.error)] + ["–"] * 6 + [cmd(key)]
    if res.check is None:
        epi, vert = "–", f"– ({res.check_error})"
    else:
        epi = num(res.check.epipolar_error_px.mean)
        vert = f"{num(res.check.vertical_error_px.median)} / {num(res.check.vertical_error_px.p95)}"
    return [label, corners, f"{fit.n_pairs}/{inp.n}", num(fit.rms_px), epi, vert,
            _baseline_text(float(np.linalg.norm(fit.T)), inp.board, squares), "–", "–", "–", cmd(key)]



def _epipolar_row(res: StereoCalibration, inp: StereoInputs, model: LensModel, *, squares: bool, target: str,
                  ok: bool | None, key: str, how: str = "defaults") -> list[str]:
    v = res.vertical_error_px
    return [f"**epipolar**: detect_images + calibrate_stereo (model {model}, {how})", "epipolar's",
            f"{res.n_used}/{inp.n}", num(res.rms_px), num(res.epipolar_error_px.mean),
            f"{num(v.median)} / {num(v.p95)}", _baseline_text(res.rig.baseline_m, inp.board, squares),
            f"{res.verdict}", target, met(ok), cmd(key)]



def _reason_lines(res: StereoCalibration) -> list[str]:
    return [f"- [{r.severity}] `{r.code}`: {r.message}" for r in res.reasons]



def _codes(res: StereoCalibration, *, with_info: bool = False) -> list[str]:
    """Reason codes in order, each once (info ones only when asked)."""
    codes = [r.code for r in res.reasons if with_info or r.severity is not Severity.INFO]
    return list(dict.fromkeys(codes))



def _mono_rms(res: PlainStereo) -> str:
    f = res.fit
    return f"{num(f.left.rms_px, 2)}/{num(f.right.rms_px, 2)} px"



def section_stereo_sample(ctx: Context, key: str) -> list[str]:
    folder = ctx.data / "opencv_stereo_sample"
    out = ["### 4a. OpenCV sample stereo set (640x480, 9x6, 13 pairs), standard model", ""]
    if not folder.is_dir():
        return out + skipped("opencv_stereo_sample", folder)
    board = parse_board("chessboard:9x6:25mm")  # the square size is not known: the baseline is also given in squares
    inp = _stereo_inputs(ctx, folder, board)
    model = LensModel.STANDARD
    plain = {hw: _plain_stereo(inp, _tutorial_corners(inp.tut_left, hw), _tutorial_corners(inp.tut_right, hw),
                               model=model) for hw in (11, 5)}
    epi_corners = _plain_stereo(inp, _epipolar_corners(inp.dets_left, board), _epipolar_corners(inp.dets_right, board),
                                model=model)
    res = calibrate_stereo(inp.dets_left, inp.dets_right, board, options=StereoOptions(model=model))
    n = inp.n
    # the rig is never graded better than either camera alone (issue 22: it said good beside 6-7 px of
    # projection σ at the cameras' uncovered image corners)
    cameras = res.left_calibration.verdict.worst(res.right_calibration.verdict)
    ok = (res.n_used == n and res.rms_px <= 0.20 and res.vertical_error_px.median <= 0.10
          and res.verdict.rank >= cameras.rank)
    rows = [
        _plain_row(f"tutorial: findChessboardCorners + cornerSubPix ({hw},{hw}) + calibrateCamera ×2 + "
                   "stereoCalibrate(FIX_INTRINSIC)", f"OpenCV ({hw},{hw})", plain[hw], inp, squares=True, key=key)
        for hw in (11, 5)]
    rows.append(_plain_row("epipolar corners + the same calibrateCamera ×2 + stereoCalibrate(FIX_INTRINSIC)",
                           "epipolar's", epi_corners, inp, squares=True, key=key))
    rows.append(_epipolar_row(res, inp, model, squares=True, ok=ok, key=key,
                              target=f"{n}/{n}, RMS ≤ 0.20 px, vertical median ≤ 0.10 px, no better than its "
                                     f"cameras ({cameras})"))
    rows.append(["mrcal joint solve (quoted in issue 3, not run here)", "mrcal's", "13/13", "0.21", "–", "–", "–", "–",
                 "–", "–", "issue 3"])
    out += table(STEREO_HEADER, rows) + [""]
    out.append(
        "Corners: the plain rows use OpenCV's own (findChessboardCorners + cornerSubPix with the window named), the "
        "epipolar rows `detect_images`'s; both are reused from part 1 when it ran in the same invocation (detection "
        "is not what this part measures). "
        f"Pairs by file number (`pair_files`). Quoted in issue 3 for the plain pipeline: 0.45 px with the (11,11) window, "
        f"0.22 px with (5,5). Epipolar error and rectified vertical error of the plain-OpenCV rows are measured by "
        f"`check_stereo` on that row's rig and corners (the same code as epipolar's own row; vertical error "
        f"through `rectify_calibrated`, i.e. `cv2.stereoRectify` + `cv2.undistortPoints`). The reference solution "
        f"(SOURCES.md: OpenCV's stereo_calib sample) has |T| = 3.343 squares. Mono RMS of the plain pipeline "
        f"(left/right): (11,11) {_mono_rms(plain[11])}, (5,5) {_mono_rms(plain[5])}.")
    out.append("")
    out.append(f"epipolar verdict: **{res.verdict}**. Reasons:")
    out += _reason_lines(res)
    out.append("")
    p11, p5, pe = plain[11].fit, plain[5].fit, epi_corners.fit
    out.append(
        f"What this shows: on the same {n} pairs the plain pipeline reaches a stereo RMS of {num(p11.rms_px, 2)} px "
        f"with the tutorial window and {num(p5.rms_px, 2)} px with (5,5) (vertical error median "
        f"{num(plain[11].check.vertical_error_px.median if plain[11].check else None, 3)} / "
        f"{num(plain[5].check.vertical_error_px.median if plain[5].check else None, 3)} px); epipolar, with no window "
        f"to choose, gives {num(res.rms_px, 3)} px on {res.n_used}/{n} pairs, a rectified vertical error of "
        f"{num(res.vertical_error_px.median, 3)} px (median) and the verdict {res.verdict}. Its corners through the "
        f"plain solver give {num(pe.rms_px, 3)} px: of the {num(p5.rms_px - res.rms_px, 3)} px it gains over the "
        f"(5,5) window, {num(p5.rms_px - pe.rms_px, 3)} px come from the corners and "
        f"{num(pe.rms_px - res.rms_px, 3)} px from the joint solve (intrinsics refined with the rig).")
    return out + [""]



def _dropped_lines(res: StereoCalibration) -> list[str]:
    return [f"- `{Path(p.left_name).name}` / `{Path(p.right_name).name}`: {p.reason}"
            + (f" (against the final rig, its board posed from the left view: {p.rms_px:.2f} px)"
               if p.rms_px is not None else "")
            for p in res.pairs if not p.used]



def section_stereo_fisheye(ctx: Context, key: str) -> list[str]:
    folder = ctx.data / "fisheye_stereo_sourishg"
    out = ["### 4b. Fisheye stereo set (960x600, 9x6, 24.23 mm, 29 pairs), fisheye model", ""]
    if not folder.is_dir():
        return out + skipped("fisheye_stereo_sourishg", folder)
    board = parse_board("chessboard:9x6:24.23mm")
    inp = _stereo_inputs(ctx, folder, board)
    model = LensModel.FISHEYE
    guess = 250.0
    plain = {hw: _plain_stereo(inp, _tutorial_corners(inp.tut_left, hw), _tutorial_corners(inp.tut_right, hw),
                               model=model, f_guess_px=guess) for hw in (5, 11)}
    epi_corners = _plain_stereo(inp, _epipolar_corners(inp.dets_left, board), _epipolar_corners(inp.dets_right, board),
                                model=model, f_guess_px=guess)
    res = calibrate_stereo(inp.dets_left, inp.dets_right, board, options=StereoOptions(model=model))
    n = inp.n
    ok = res.n_used == n and res.rms_px <= 0.40
    what = f"fisheye.calibrate ×2 (K guess fx={guess:g}, RECOMPUTE_EXTRINSIC\\|FIX_SKEW) + fisheye.stereoCalibrate(FIX_INTRINSIC)"
    rows = [_plain_row(f"tutorial: findChessboardCorners + cornerSubPix ({hw},{hw}) + {what}", f"OpenCV ({hw},{hw})",
                       plain[hw], inp, squares=False, key=key) for hw in (5, 11)]
    rows.append(_plain_row(f"epipolar corners + the same {what}", "epipolar's", epi_corners, inp, squares=False,
                           key=key))
    rows.append(_epipolar_row(res, inp, model, squares=False, ok=ok, key=key, target=f"{n}/{n}, RMS ≤ 0.40 px"))
    auto = calibrate_stereo(inp.dets_left, inp.dets_right, board,
                            options=StereoOptions(model=model, choose_fisheye_terms=True))
    terms = f"--fisheye-terms auto: left {auto.rig.left.fisheye_terms}, right {auto.rig.right.fisheye_terms} terms"
    rows.append(_epipolar_row(auto, inp, model, squares=False, ok=auto.n_used == n and auto.rms_px <= 0.40, key=key,
                              target=f"{n}/{n}, RMS ≤ 0.40 px", how=terms))
    out += table(STEREO_HEADER, rows) + [""]
    out.append(
        "Corners and pairs as in 4a. Quoted in issue 3 for the plain pipeline: 0.53 px with (5,5), 3.0 px with the "
        "tutorial window. The plain rows' "
        "epipolar and vertical errors are measured by `check_stereo` on their rig and corners (fisheye: the epipolar "
        "error is the angle to the epipolar plane times the focal length; the rectification is epipolar's, because "
        "`cv2.fisheye.stereoRectify` picks a focal length near 0 px on this set). Mono RMS of the plain pipeline "
        f"(left/right): (5,5) {_mono_rms(plain[5])}, (11,11) {_mono_rms(plain[11])}. The source repo's README gives "
        "no baseline; epipolar's tests expect 110 mm ± 2 %.")
    out.append("")
    dropped = _dropped_lines(res)
    if dropped:
        out.append(f"Pairs epipolar did not use ({len(dropped)} of {n}):")
        out += dropped
        out.append("")
    out.append(f"epipolar verdict: **{res.verdict}**. Reasons:")
    out += _reason_lines(res)
    out.append("")
    out.append(f"With `--fisheye-terms auto` (left {auto.rig.left.fisheye_terms}, right {auto.rig.right.fisheye_terms} "
               f"terms; `epipolar calibrate-stereo --board {board.spec} --model fisheye "
               f"--fisheye-terms auto -o rig.json 'left*.jpg' 'right*.jpg'`): verdict **{auto.verdict}**; its findings "
               "above a note: " + "; ".join(f"`{r.code}` ({r.severity})" for r in auto.reasons
                                             if r.severity is not Severity.INFO) + ".")
    out.append("")
    p5, p11 = plain[5].fit, plain[11].fit
    plain11 = (f"fails ({short_error(p11.error)})" if p11.error else f"gives {num(p11.rms_px, 2)} px")
    out.append(
        "What this shows: the plain fisheye pipeline needs a focal-length guess and a small window: with (5,5) it "
        + (f"fails ({short_error(p5.error)})" if p5.error else f"gives {num(p5.rms_px, 2)} px on {p5.n_pairs} pairs")
        + f"; with the tutorial (11,11) window it {plain11}. epipolar, with no guess, uses {res.n_used}/{n} pairs at "
        f"{num(res.rms_px, 3)} px ({'meets' if ok else 'misses'} the target of all {n} pairs at ≤ 0.40 px"
        + ("" if ok else f": it drops {n - res.n_used} pair(s), listed above with the reason") + "); the same "
        f"{n} pairs with epipolar's corners through the plain solver give "
        + (f"{num(epi_corners.fit.rms_px, 3)} px" if not epi_corners.fit.error else "a failure")
        + f". Verdict {res.verdict} ({', '.join(_codes(res))}).")
    return out + [""]



def section_stereo_webcam(ctx: Context, key: str) -> list[str]:
    folder = ctx.data / "stereo_webcam_1280x720_bakaaayush"
    out = ["### 4c. Webcam rig (two HP w100, 1280x720, 7x10, 23 mm, 12 pairs): a bad rig must come out poor", ""]
    if not folder.is_dir():
        return out + skipped("stereo_webcam_1280x720_bakaaayush", folder)
    board = parse_board("chessboard:7x10:23mm")
    inp = _stereo_inputs(ctx, folder, board)
    model = LensModel.STANDARD
    plain = {hw: _plain_stereo(inp, _tutorial_corners(inp.tut_left, hw), _tutorial_corners(inp.tut_right, hw),
                               model=model) for hw in (11, 5)}
    res = calibrate_stereo(inp.dets_left, inp.dets_right, board, options=StereoOptions(model=model))
    codes = _codes(res)
    ok = res.verdict is Verdict.POOR
    rows = [
        _plain_row(f"tutorial: findChessboardCorners + cornerSubPix ({hw},{hw}) + calibrateCamera ×2 + "
                   "stereoCalibrate(FIX_INTRINSIC)", f"OpenCV ({hw},{hw})", plain[hw], inp, squares=False, key=key)
        for hw in (11, 5)]
    rows.append(_epipolar_row(res, inp, model, squares=False, ok=ok, key=key, target="verdict poor, with the cause"))
    out += table(STEREO_HEADER, rows) + [""]
    out.append(
        f"Pairs by the timestamp in the file names (`pair_files`). SOURCES.md quotes 15.2 px for the plain pipeline on "
        f"this subset; the source repo's own calibration has 21.5 px. Mono RMS of the plain pipeline (left/right): "
        f"(11,11) {_mono_rms(plain[11])}, (5,5) {_mono_rms(plain[5])}. The plain pipeline prints its RMS and nothing "
        "else.")
    out.append("")
    out.append(f"epipolar verdict: **{res.verdict}**. Reasons:")
    out += _reason_lines(res)
    out.append("")
    unsync = any(r.code == "stereo-rms" and "not synchronised" in r.message for r in res.reasons)
    out.append(
        f"What this shows: plain OpenCV returns a rig with a stereo RMS of {num(plain[11].fit.rms_px, 1)} px and no "
        f"judgement; epipolar calls the same images **{res.verdict}**, with the reason codes {', '.join(codes)}"
        + (" (the stereo-rms reason names the cause: each camera alone fits far better, so the cameras are probably "
           "not synchronised)." if unsync else ".")
        + f" Its own stereo RMS ({num(res.rms_px, 1)} px) is higher than the plain pipeline's: with intrinsics "
        "refined (the default) the joint solve wanders on inconsistent pairs, which `intrinsics-moved` reports."
        if "intrinsics-moved" in codes and res.rms_px > plain[11].fit.rms_px else
        f"What this shows: plain OpenCV returns a rig with a stereo RMS of {num(plain[11].fit.rms_px, 1)} px and no "
        f"judgement; epipolar calls the same images **{res.verdict}**, with the reason codes {', '.join(codes)}"
        + (" (the stereo-rms reason names the cause: each camera alone fits far better, so the cameras are probably "
           "not synchronised)." if unsync else "."))
    return out + [""]



SYNTH_STEREO_BOARD = "chessboard:9x6:30mm"  # the board of `epipolar demo`



def _rotation_error_deg(est: Pose, true: Pose) -> float:
    """Angle of est · true⁻¹, degrees."""
    return math.degrees((est @ true.inverse()).angle)



def _projected_stereo(rig: StereoRig, board: Board, poses: list[Pose], rng: np.random.Generator,
                      noise_px: float) -> tuple[list[Detection], list[Detection]]:
    """Projected true corners + Gaussian noise, as Detections of both views."""
    lefts, rights = [], []
    for k, pose in enumerate(poses):
        for side, cam, cam_from_board, out in (("left", rig.left, pose, lefts),
                                               ("right", rig.right, rig.right_from_left @ pose, rights)):
            ids, px = synth.board_corners_px(cam, board, cam_from_board)
            out.append(Detection(name=f"{side}_{k:03d}", status=DetectionStatus.FOUND, reason=None, image_size=cam.image_size,
                                 corners_px=px + rng.normal(0.0, noise_px, px.shape), ids=ids, detector="classic",
                                 sharpness_px=2.0))
    return lefts, rights



def _depth_errors(true: StereoRig, res: StereoCalibration, range_m: float, n_points: int,
                  rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Depth errors of points at ``range_m`` seen by the true rig, measured through the estimated rig's Q.

    Returns the calibration part (noise-free pixels) and the noise part (disparity noise of
    ``res.disparity_sigma_px`` added to the rectified right x), metres, per point.
    """
    w, h = true.left.image_size.cv
    px = rng.uniform([0.1 * w, 0.1 * h], [0.9 * w, 0.9 * h], (n_points, 2))
    rays = true.left.unproject(px)
    points_left = rays / rays[:, 2:3] * range_m
    pl = true.left.project(points_left)
    pr = true.right.project(true.right_from_left.apply(points_left))
    inside = np.all((pr >= 0) & (pr <= [w - 1, h - 1]), axis=1)
    points_left, pl, pr = points_left[inside], pl[inside], pr[inside]
    rect, est = res.rectification, res.rig
    a = rectify_points(est.left, rect.R1, rect.P1, pl)
    b = rectify_points(est.right, rect.R2, rect.P2, pr)
    z_true = (points_left @ rect.R1.T)[:, 2]  # depth in the estimated rectified left frame

    def depth(disparity: np.ndarray) -> np.ndarray:
        X = np.column_stack([a[:, 0], a[:, 1], disparity, np.ones(len(a))]) @ rect.Q.T
        return X[:, 2] / X[:, 3]

    d = a[:, 0] - b[:, 0]
    z_clean = depth(d)
    z_noisy = depth(d + rng.normal(0.0, res.disparity_sigma_px, d.shape))
    return z_clean - z_true, z_noisy - z_clean



def section_stereo_synth(ctx: Context, key: str, *, n_seeds: int = 10, n_pairs: int = 15,
                         noise_px: float = 0.15) -> list[str]:
    out = [f"### 4d. Synthetic rig, known truth: {n_seeds} seeds, {n_pairs} projected pairs, {noise_px} px noise", ""]
    rig = synth.demo_rig(LensModel.STANDARD)
    board = parse_board(SYNTH_STEREO_BOARD)
    true = rig.right_from_left
    ranges = (1.0, 2.0, 5.0, 10.0)
    options = StereoOptions()
    rec = {"b_err": [], "b_std": [], "r_err": [], "r_std": [], "b_cv": [], "r_cv": [], "used": [], "verdicts": []}
    depth = {z: {"cal": [], "noise": [], "pred": [], "pred_d": [], "pred_c": []} for z in ranges}
    objp = board.points_board.astype(np.float32)
    for seed in range(n_seeds):
        rng = np.random.default_rng([seed, 40])
        poses = synth.random_stereo_board_poses(rig, board, n_pairs, rng=rng)
        lefts, rights = _projected_stereo(rig, board, poses, rng, noise_px)
        res = calibrate_stereo(lefts, rights, board, options=options)
        rec["used"].append(res.n_used)
        rec["verdicts"].append(str(res.verdict))
        rec["b_err"].append(res.rig.baseline_m - rig.baseline_m)
        rec["b_std"].append(res.baseline_std_m)
        rec["r_err"].append(_rotation_error_deg(res.rig.right_from_left, true))
        rec["r_std"].append(res.rotation_std_deg)
        # plain OpenCV on the same points (all boards are whole here)
        pts_l = [d.corners_px.astype(np.float32).reshape(-1, 1, 2) for d in lefts]
        pts_r = [d.corners_px.astype(np.float32).reshape(-1, 1, 2) for d in rights]
        cv = tutorial.calibrate_stereo_pinhole(objp, pts_l, pts_r, [(k, k) for k in range(n_pairs)],
                                               rig.left.image_size.cv)
        rec["b_cv"].append(float(np.linalg.norm(cv.T)) - rig.baseline_m)
        rec["r_cv"].append(_rotation_error_deg(Pose(cv.R, cv.T), true))
        table_of = {round(u.range_m, 6): u for u in res.depth_uncertainty}
        drng = np.random.default_rng([seed, 41])
        for z in ranges:
            cal, noise = _depth_errors(rig, res, z, 2000, drng)
            u = table_of[round(z, 6)]
            depth[z]["cal"].append(cal)
            depth[z]["noise"].append(noise)
            depth[z]["pred"].append(u.sigma_m)
            depth[z]["pred_d"].append(u.sigma_disparity_m)
            depth[z]["pred_c"].append(u.sigma_calibration_m)

    def rms(v) -> float:
        return float(np.sqrt(np.mean(np.square(np.asarray(v, dtype=np.float64)))))

    b_err, b_std, r_err, r_std = (rms(rec[k]) for k in ("b_err", "b_std", "r_err", "r_std"))
    b_ratio, r_ratio = b_err / b_std, r_err / r_std
    header = ["figure", "epipolar RMS error", "epipolar RMS reported std", "error ÷ std", "plain OpenCV RMS error",
              "target (honest std, as in 3a)", "met?", "command"]
    rows = [
        ["baseline", f"{1000 * b_err:.3f} mm", f"{1000 * b_std:.3f} mm (`baseline_std_m`)", f"**{b_ratio:.2f}**",
         f"{1000 * rms(rec['b_cv']):.3f} mm", "0.7–1.5", met(0.7 <= b_ratio <= 1.5), cmd(key)],
        ["rotation (angle of est · true⁻¹)", f"{r_err:.4f}°", f"{r_std:.4f}° (`rotation_std_deg`)",
         f"**{r_ratio:.2f}**", f"{rms(rec['r_cv']):.4f}°", "0.7–1.5", met(0.7 <= r_ratio <= 1.5), cmd(key)],
    ]
    out += table(header, rows) + [""]
    verdicts = sorted(set(rec["verdicts"]))
    out.append(
        f"Rig `synth.demo_rig('standard')` (1280x960, baseline {1000 * rig.baseline_m:.0f} mm, rotation "
        f"{math.degrees(true.angle):.2f}°), board {SYNTH_STEREO_BOARD}, poses `synth.random_stereo_board_poses` "
        f"(seeds [s, 40]), projected true corners + {noise_px} px Gaussian noise. epipolar: `calibrate_stereo` "
        f"defaults ({_span(rec['used'])} of {n_pairs} pairs used; verdicts: {', '.join(verdicts)}). "
        "Plain OpenCV: calibrateCamera ×2 + stereoCalibrate(FIX_INTRINSIC) on the same points. RMS over the seeds.")
    out.append("")
    drows = []
    depth_cal: dict[float, tuple[float, float]] = {}
    for z in ranges:
        cal = np.concatenate(depth[z]["cal"])
        noise = np.concatenate(depth[z]["noise"])
        total = cal + noise
        pred, pred_d, pred_c = rms(depth[z]["pred"]), rms(depth[z]["pred_d"]), rms(depth[z]["pred_c"])
        ratio = rms(total) / pred
        depth_cal[z] = (rms(cal), pred_c)
        depth_noise_far = float(np.std(noise))
        drows.append([f"{z:g} m", _len(pred_d), _len(float(np.std(noise))), _len(pred_c), _len(rms(cal)),
                      _len(pred), _len(rms(total)), _len(float(np.mean(total)), signed=True), f"**{ratio:.2f}**",
                      "0.7–1.5", met(0.7 <= ratio <= 1.5), cmd(key)])
    out += table(["range", "predicted σ disparity part", "observed σ (noise)", "predicted σ calibration part",
                  "observed RMS (calibration)", "predicted σ total", "observed RMS total", "observed bias",
                  "observed ÷ predicted", "target", "met?", "command"], drows) + [""]
    out.append(
        f"Depth check: per seed, 2000 points at each range in front of the true left camera (pixels within the central "
        f"80 % of the image, seen by the right camera), projected through the true cameras, rectified through the "
        f"**estimated** rig's rectification and turned into depth with its Q. 'Calibration' is the depth error of the "
        f"noise-free projections (the estimated rig against the true one); 'noise' adds Gaussian noise of "
        f"σ = {options.disparity_sigma_px:g} px (`disparity_sigma_px`) to the rectified right x. Predicted: the rig's "
        f"`depth_uncertainty` table at the same ranges (RMS over the seeds). Observed figures pool all seeds.")
    out.append("")
    ratios = ", ".join(f"{r[0]} {r[8].strip('*')}" for r in drows)
    cal_near, cal_far = depth_cal[ranges[0]], depth_cal[ranges[-1]]
    out.append(
        f"What this shows: the actual baseline error is {b_ratio:.2f}× the reported `baseline_std_m` (so that std is "
        f"{_honest(b_ratio)}) and the actual rotation error {r_ratio:.2f}× `rotation_std_deg` ({_honest(r_ratio)}); "
        f"epipolar's rig is {rms(rec['b_cv']) / b_err:.1f}× closer in baseline and {rms(rec['r_cv']) / r_err:.1f}× "
        f"closer in rotation than plain OpenCV's (fixed intrinsics) on the same points. Depth: observed ÷ predicted "
        f"total σ is {ratios}. The table's calibration part is {_len(cal_near[1])} predicted against "
        f"{_len(cal_near[0])} observed at {ranges[0]:g} m and {_len(cal_far[1])} against {_len(cal_far[0])} at "
        f"{ranges[-1]:g} m (the table's part is the jackknife spread of the depth of an on-axis point "
        f"triangulated by rigs re-solved without groups of pairs: observed ÷ predicted "
        f"{cal_near[0] / cal_near[1]:.2f} near, {cal_far[0] / cal_far[1]:.2f} far)"
        + (f"; at {ranges[-1]:g} m the disparity noise dominates both." if depth_noise_far > max(cal_far) else "."))
    return out + [""]



def _honest(error_over_std: float) -> str:
    if 0.7 <= error_over_std <= 1.5:
        return "honest"
    return "too large" if error_over_std < 0.7 else "too small"



def _span(values: list[int]) -> str:
    lo, hi = min(values), max(values)
    return str(lo) if lo == hi else f"{lo}–{hi}"



def _len(metres: float, *, signed: bool = False) -> str:
    """A length in mm below 1 m, else in m."""
    sign = "+" if signed else ""
    if abs(metres) < 1.0:
        return f"{1000 * metres:{sign}.2f} mm"
    return f"{metres:{sign}.3f} m"



def section_stereo_rendered(ctx: Context, key: str, *, n_pairs: int = 12, noise_grey: float = 1.0) -> list[str]:
    out = [f"### 4e. One rendered rig end to end: {n_pairs} pairs 1280x960, noise {noise_grey} grey level", ""]
    rig = synth.demo_rig(LensModel.STANDARD)
    board = parse_board(SYNTH_STEREO_BOARD)
    sset = synth.render_stereo_set(rig, board, ctx.tmp / "stereo_rendered", n_pairs=n_pairs, seed=0,
                                   options=synth.RenderOptions(noise_sigma=noise_grey))
    left, right = [str(p) for p in sset.left_paths], [str(p) for p in sset.right_paths]
    res = calibrate_stereo(detect_images(left, board), detect_images(right, board), board)
    tl = tutorial.detect_chessboards(left, board.pattern_size)
    tr = tutorial.detect_chessboards(right, board.pattern_size)
    inp = StereoInputs([StereoPair(Path(a), Path(b)) for a, b in zip(left, right)], board, tl, tr, [], [])
    cv = _plain_stereo(inp, _tutorial_corners(tl, 11), _tutorial_corners(tr, 11), model=LensModel.STANDARD)
    true = rig.right_from_left
    rows = []
    b_err = res.rig.baseline_m - rig.baseline_m
    r_err = _rotation_error_deg(res.rig.right_from_left, true)
    rows.append(["**epipolar** detect_images + calibrate_stereo", f"{res.n_used}/{n_pairs}", num(res.rms_px),
                 f"{1000 * res.rig.baseline_m:.3f} ± {1000 * res.baseline_std_m:.3f} mm", f"{1000 * b_err:+.3f} mm",
                 f"{b_err / res.baseline_std_m:+.2f}", f"{r_err:.4f}° (std {res.rotation_std_deg:.4f}°)",
                 f"{r_err / res.rotation_std_deg:.2f}", f"{res.verdict}", cmd(key)])
    if cv.fit.error:
        rows.append(["tutorial (11,11) + calibrateCamera ×2 + stereoCalibrate(FIX_INTRINSIC)", f"{cv.fit.n_pairs}/{n_pairs}",
                     "fails: " + short_error(cv.fit.error)] + ["–"] * 6 + [cmd(key)])
    else:
        cb = float(np.linalg.norm(cv.fit.T))
        label = ("tutorial: findChessboardCorners + cornerSubPix (11,11) + calibrateCamera ×2 + "
                 "stereoCalibrate(FIX_INTRINSIC)")
        rows.append([label, f"{cv.fit.n_pairs}/{n_pairs}", num(cv.fit.rms_px),
                     f"{1000 * cb:.3f} mm", f"{1000 * (cb - rig.baseline_m):+.3f} mm", "–",
                     f"{_rotation_error_deg(Pose(cv.fit.R, cv.fit.T), true):.4f}°", "–", "–", cmd(key)])
    out += table(["pipeline", "pairs used", "stereo RMS px", "baseline ± std", "baseline error", "error ÷ std",
                  "rotation error", "error ÷ std", "verdict", "command"], rows) + [""]
    out.append(
        f"Rendered by `synth.render_stereo_set(demo_rig('standard'), {SYNTH_STEREO_BOARD}, n_pairs={n_pairs}, seed=0, "
        f"RenderOptions(noise_sigma={noise_grey}))`; truth: baseline {1000 * rig.baseline_m:.3f} mm, rotation "
        f"{math.degrees(true.angle):.4f}°. epipolar reasons: {', '.join(r.code for r in res.reasons)}.")
    out.append("")
    out.append(
        f"What this shows: end to end on rendered pixels epipolar recovers the baseline to {1000 * abs(b_err):.3f} mm "
        f"({abs(b_err / res.baseline_std_m):.1f} reported std) and the rotation to {r_err:.4f}° "
        f"({r_err / res.rotation_std_deg:.1f} reported std).")
    return out + [""]
