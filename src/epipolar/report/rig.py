"""The report of a stereo rig: pose and baseline, epipolar and vertical errors, a rectified pair,
depth uncertainty, and both cameras.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from epipolar.calibration.information import pair_influence
from epipolar.calibration.setups import RigLike, stereo_setup
from epipolar.calibration.stereo_types import PairResult, StereoCalibration
from epipolar.calibration.types import MonoCalibration, ViewResult
from epipolar.core.camera import CameraModel
from epipolar.core.errors import EpipolarError
from epipolar.report import plots
from epipolar.report.camera import (
    camera_body,
    find_image,
    image_folders,
    read_report_image,
    uncertainty_text,
)
from epipolar.report.html import (
    PAIR_PX,
    PathLike,
    fmt,
    img,
    page,
    para,
    sections,
    table,
    verdict_html,
)
from epipolar.report.uncertainty_plots import plot_uncertainty_map
from epipolar.stereo.epipolar import epipolar_distances
from epipolar.stereo.rectification import (
    Rectification,
    rectified_offsets,
)
from epipolar.stereo.rectifier import Rectifier, draw_rectified_pair
from epipolar.stereo.rig import StereoRig

__all__ = ["matched_corners", "rig_report"]


def _views_by_name(calib: MonoCalibration | None) -> dict[str, ViewResult]:
    if calib is None:
        return {}
    out: dict[str, ViewResult] = {}
    for v in calib.views:
        out.setdefault(str(v.name), v)
        out.setdefault(os.path.basename(str(v.name)), v)
    return out


def matched_corners(calib: StereoCalibration) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """``(pair index, left_px (N, 2), right_px (N, 2))`` of the board points both views of a used pair saw.

    Empty when the mono calibrations (which keep the corners) are not part of the result.
    """
    left, right = _views_by_name(calib.left_calibration), _views_by_name(calib.right_calibration)
    out = []
    for k, pair in enumerate(calib.pairs):
        if not pair.used:
            continue
        a = left.get(pair.left_name) or left.get(os.path.basename(pair.left_name))
        b = right.get(pair.right_name) or right.get(os.path.basename(pair.right_name))
        if a is None or b is None or a.corners_px is None or b.corners_px is None or a.ids is None or b.ids is None:
            continue
        ia, ib = np.asarray(a.ids).reshape(-1), np.asarray(b.ids).reshape(-1)
        common, ka, kb = np.intersect1d(ia, ib, return_indices=True)
        if common.size == 0:
            continue
        out.append((k, np.asarray(a.corners_px, dtype=np.float64).reshape(-1, 2)[ka],
                    np.asarray(b.corners_px, dtype=np.float64).reshape(-1, 2)[kb]))
    return out


def _rectified_pair(calib_pairs: Sequence[PairResult], rig: StereoRig, rect: Rectification, folders: Sequence[Path]) -> str:
    if rect.raw_pixels:
        cams: tuple[CameraModel | None, CameraModel | None] = (None, None)
    else:
        cams = (rig.left, rig.right)
    for pair in calib_pairs:
        if not pair.used:
            continue
        lp, rp = find_image(pair.left_name, folders), find_image(pair.right_name, folders)
        if lp is None or rp is None:
            continue
        a, b = read_report_image(lp), read_report_image(rp)
        if a is None or b is None:
            continue
        try:
            la, rb = Rectifier(rect, *cams)(a, b)
        except EpipolarError as exc:
            return para(f"The pair {lp.name} / {rp.name} could not be rectified: {exc}", "missing")
        step = max(16, int(round(rect.image_size.height / 24)))
        both = draw_rectified_pair(la, rb, step_px=step, vertical=rect.vertical)
        if both.shape[1] > PAIR_PX:
            s = PAIR_PX / both.shape[1]
            both = cv2.resize(both, (PAIR_PX, int(round(both.shape[0] * s))), interpolation=cv2.INTER_AREA)
        along = "columns" if rect.vertical else "rows"
        return img(plots.png_bytes(both), "rectified pair",
                    f"{lp.name} / {rp.name} rectified, with lines every {step} px: matching points must lie on the "
                    f"same {along[:-1]} in both images.")
    return para("No image pair was found, so no rectified pair is shown. Give the folder of the images with --images.",
              "missing")


def _rectification_text(rect: Rectification, rig: StereoRig) -> str:
    """How the pair is rectified, in words: an imported rectified set has no method or alpha of its own."""
    layout = "vertical" if rect.vertical else "horizontal"
    identity = (np.allclose(rect.R1, np.eye(3)) and np.allclose(rect.R2, np.eye(3))
                and not np.any(rig.left.dist) and not np.any(rig.right.dist))
    if identity and not math.isfinite(rect.alpha):
        return f"none needed: the images come rectified (as imported), {layout}"
    alpha = f"alpha {rect.alpha:g}" if math.isfinite(rect.alpha) else "alpha not recorded"
    return f"{rect.method}, {alpha}, {layout}"


def rig_report(calibration: RigLike, *, rectification: Rectification | None = None,
               images: Sequence[PathLike] | PathLike | None = None, title: str | None = None) -> str:
    """The HTML report of a stereo calibration (or of a bare rig, saying what is missing).

    Parameters
    ----------
    calibration : StereoSetup, StereoCalibration or StereoRig
    rectification : Rectification, optional
        For a bare rig (e.g. an imported one); default the setup's or calibration's, else Bouguet's.
    images : folder or sequence of folders, optional
        Where to look for the pairs' images when the recorded paths do not exist.
    title : str, optional

    Returns
    -------
    str
        A complete, self-contained HTML document.

    Raises
    ------
    InputError
        If ``calibration`` is neither a StereoCalibration nor a StereoRig.
    """
    setup = stereo_setup(calibration, what="the rig report")
    calib, rig = setup.calibration, setup.rig
    rect = rectification if rectification is not None else setup.rectification
    folders = image_folders(images)
    parts, nav, add = sections()

    if calib is None:
        add("verdict", "Verdict", verdict_html(None, (), what="rig", none_text=(
            "This rig file holds no calibration record (it was imported, or saved without one): there are no "
            "pairs, error figures or uncertainties to judge it by. Missing here: the epipolar and rectified "
            "vertical error histograms, the per-pair table, the cameras' views, and the depth-uncertainty "
            "table of a calibration. Check it on board pairs with 'epipolar check' or calibrate with "
            "'epipolar calibrate-stereo'.")))
    else:
        add("verdict", "Verdict", verdict_html(calib.verdict, calib.reasons, what="stereo rig"))

    # relative pose
    pose = rig.right_from_left
    tx, ty, tz = pose.t
    rows = [["baseline", f"{1000 * rig.baseline_m:.3f} mm",
             "n/a" if calib is None else f"{1000 * calib.baseline_std_m:.3f} mm"],
            ["t right_from_left", f"({1000 * tx:.2f}, {1000 * ty:.2f}, {1000 * tz:.2f}) mm", ""],
            ["rotation angle", f"{math.degrees(pose.angle):.4f} deg",
             "n/a" if calib is None else f"{calib.rotation_std_deg:.4f} deg"],
            ["rotation vector", "(" + ", ".join(f"{math.degrees(a):.4f}" for a in pose.rvec) + ") deg", ""],
            ["rectification", _rectification_text(rect, rig), ""],
            ["rectified focal", f"{rect.focal_px:.2f} px", ""]]
    if calib is not None:
        e, v = calib.epipolar_error_px, calib.vertical_error_px
        rows += [["stereo RMS", f"{calib.rms_px:.4f} px", ""],
                 ["epipolar error", f"mean {e.mean:.4f}, median {e.median:.4f}, p95 {e.p95:.4f}, max {e.max:.4f} px", ""],
                 ["rectified vertical error", f"mean {v.mean:.4f}, median {v.median:.4f}, p95 {v.p95:.4f}, "
                                              f"max {v.max:.4f} px", ""],
                 ["pose spread", f"{calib.pose_spread_deg:.4f} deg, {1000 * calib.pose_spread_m:.3f} mm "
                                 f"(ratio to noise {fmt(calib.pose_spread_ratio, 2)})", ""],
                 ["pairs used", f"{calib.n_used} of {len(calib.pairs)}", ""],
                 ["intrinsics", calib.intrinsics_mode, ""], ["std method", calib.std_method, ""]]
    add("pose", "Relative pose and baseline",
        table(["figure", "value", "± 1 std"], rows, text_cols=(1, 2))
        + img(plots.plot_rig(rig.left, rig.right, pose), "the two cameras",
               "Both cameras in the left camera's frame; the dotted line is the baseline."))

    if calib is not None:
        matched = matched_corners(calib)
        if matched:
            lp = np.vstack([m[1] for m in matched])
            rp = np.vstack([m[2] for m in matched])
            epi = epipolar_distances(rig, lp, rp)
            vert = np.abs(rectified_offsets(None if rect.raw_pixels else rig, rect, lp, rp))
            hist = (img(plots.plot_error_histogram(epi, title="epipolar error", xlabel="distance to epipolar line (px)"),
                         "epipolar error histogram",
                         "Distance of each undistorted corner to its partner's epipolar line, both images.")
                    + img(plots.plot_error_histogram(vert, title="rectified vertical error",
                                                      xlabel="|Δ" + ("x" if rect.vertical else "y") + "| after "
                                                             "rectification (px)", limit_px=1.0),
                           "rectified vertical error histogram",
                           "What breaks depth: matching corners must share a row after rectification."))
        else:
            hist = para("The corners of the pairs are not in this file (the cameras were given fixed), so only the "
                      "summary figures above are known.", "missing")
        add("errors", "Epipolar and rectified vertical error", hist)
        growth = pair_influence(calib)
        rows = [[str(k), os.path.basename(p.left_name), os.path.basename(p.right_name), "yes" if p.used else "no",
                 fmt(p.rms_px, 3), fmt(p.epipolar_error_px, 3), fmt(p.vertical_error_px, 3), str(p.n_points),
                 "–" if g[0] is None else f"×{g[0]:.2f}", "–" if g[1] is None else f"×{g[1]:.2f}", p.reason or ""]
                for k, (p, g) in enumerate(zip(calib.pairs, growth))]
        add("pairs", "Pairs", table(["#", "left", "right", "used", "RMS px", "epipolar px", "|Δy| px", "points",
                                     "influence left", "influence right", "note"], rows, text_cols=(1, 2, 3, 10))
            + para("Influence: how much that camera's worst projection uncertainty grows without the view (×1.00: "
                   "the other views cover it). A pair with a large RMS and little influence is the one to retake; "
                   "calibrate-stereo --exclude N leaves pair N out."))
    add("rectified", "Rectified pair", _rectified_pair(calib.pairs if calib is not None else (), rig, rect, folders)
        if calib is not None else para("This file lists no image pairs; no rectified pair can be drawn.", "missing"))
    if calib is not None and calib.depth_uncertainty:
        rows = [[f"{d.range_m:g} m", f"{d.disparity_px:.1f} px", f"{1000 * d.sigma_m:.1f} mm",
                 f"{1000 * d.sigma_disparity_m:.1f} mm", f"{1000 * d.sigma_calibration_m:.1f} mm"]
                for d in calib.depth_uncertainty]
        add("depth-uncertainty", "Depth uncertainty versus range",
            img(plots.plot_depth_uncertainty(calib.depth_uncertainty, disparity_sigma_px=calib.disparity_sigma_px),
                 "depth uncertainty versus range", "One standard deviation of depth; matching noise grows with the "
                 "square of the range, the calibration's part linearly.")
            + table(["range", "disparity", "± depth", "from matching", "from calibration"], rows))
    else:
        add("depth-uncertainty", "Depth uncertainty versus range",
            para("No depth-uncertainty table in this file (it comes with a calibration record).", "missing"))

    for side, mono, camera in (("left", None if calib is None else calib.left_calibration, rig.left),
                               ("right", None if calib is None else calib.right_calibration, rig.right)):
        shown = mono if mono is not None else camera
        body, _ = camera_body(shown, prefix=f"{side}-", folders=folders, level=3, with_verdict=mono is not None)
        if mono is None:
            body = para(f"No calibration record of the {side} camera in this file: only its model is shown.",
                      "missing") + body
        elif calib is not None and calib.intrinsics_mode != "fixed":
            body = para(f"This is the {side} camera's own calibration, which started the stereo solve; the rig's "
                      f"refined {side} camera is fx {camera.fx:.2f}, fy {camera.fy:.2f}, cx {camera.cx:.2f}, "
                      f"cy {camera.cy:.2f} px. Its findings count in the rig's verdict at their own severity: a rig is "
                      "never graded better than either of its cameras alone.") + body
        umap = None if calib is None else getattr(calib, f"{side}_uncertainty")
        if umap is not None and camera.covariance is not None:
            body += ("<h4>Projection uncertainty of the camera as the rig solve left it</h4>"
                     + img(plot_uncertainty_map(camera, distance_m=umap.distance_m, figures=umap),
                           f"{side} camera's projection uncertainty in the rig",
                           "The same figure for the rig's refined camera, from its own view of the pairs; the rig's "
                           "verdict grades the camera by the worse of this and its own calibration.")
                     + para(uncertainty_text(umap)))
        add(f"{side}-camera", f"{side.capitalize()} camera", body)
    subtitle = f"{rig.left.model} cameras, {rig.left.image_size} px, baseline {1000 * rig.baseline_m:.1f} mm"
    return page(title or "Stereo rig report", subtitle, "".join(parts), nav)
