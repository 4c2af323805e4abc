"""The report of one camera: parameters, per-view RMS, coverage, residuals, distortion, poses, views.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from pathlib import Path

import cv2
import numpy as np

from epipolar.calibration.information import view_influence
from epipolar.calibration.setups import CameraLike, camera_setup
from epipolar.calibration.types import MonoCalibration
from epipolar.calibration.uncertainty_types import UncertaintyMap
from epipolar.core.camera import CameraModel
from epipolar.report import plots
from epipolar.report.html import (
    THUMB_PX,
    PathLike,
    fmt,
    img,
    page,
    para,
    section,
    table,
    verdict_html,
    viewer_html,
)
from epipolar.report.uncertainty_plots import plot_uncertainty_map

__all__ = ["camera_body", "camera_report", "find_image", "image_folders", "read_report_image", "uncertainty_text"]


def find_image(name: str, folders: Sequence[PathLike]) -> Path | None:
    """The image a view names: the path as recorded, else its file name in one of ``folders``."""
    path = Path(name)
    if path.is_file():
        return path
    for folder in folders:
        candidate = Path(folder) / path.name
        if candidate.is_file():
            return candidate
    return None


def read_report_image(path: Path) -> np.ndarray | None:
    # conventions: EXIF orientation is never applied
    return cv2.imread(str(path), cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION)


def image_folders(images: str | os.PathLike[str] | Iterable[str | os.PathLike[str]] | None) -> list[Path]:
    if images is None:
        return []
    if isinstance(images, (str, os.PathLike)):
        images = [images]
    return [Path(p) for p in images]


def _parameter_rows(camera: CameraModel, calib: MonoCalibration | None) -> list[list[str]]:
    K_std = calib.K_std if calib is not None else None
    rows = []
    for name, value, std in (("fx", camera.fx, None if K_std is None else K_std[0, 0]),
                             ("fy", camera.fy, None if K_std is None else K_std[1, 1]),
                             ("cx", camera.cx, None if K_std is None else K_std[0, 2]),
                             ("cy", camera.cy, None if K_std is None else K_std[1, 2])):
        rows.append([name, f"{value:.3f}", "not recorded" if std is None else f"{std:.3f}", "px"])
    rows.append(["skew", f"{camera.skew:.3f}", "fixed", "px"])
    dist_std = calib.dist_std if calib is not None else None
    for k, (name, value) in enumerate(zip(camera.model.dist_names, camera.dist)):
        std = None if dist_std is None else float(dist_std[k])
        rows.append([name, f"{value:+.6f}", "not recorded" if std is None else (f"{std:.6f}" if std > 0 else "fixed"),
                     "(unitless)"])
    hfov, vfov = camera.fov_deg()
    rows.append(["field of view", f"{hfov:.1f} x {vfov:.1f}", "", "deg"])
    return rows


def camera_body(obj: CameraLike, *, prefix: str, folders: Sequence[Path], level: int,
                 with_verdict: bool) -> tuple[str, list[tuple[str, str]]]:
    setup = camera_setup(obj, what="the camera report")
    calib, camera = setup.calibration, setup.camera
    def sid(name: str) -> str:
        return f"{prefix}{name}"

    parts, nav = [], []

    def add(name: str, title: str, body: str) -> None:
        parts.append(section(sid(name), title, body, level))
        nav.append((sid(name), title))

    if with_verdict:
        if calib is None:
            add("verdict", "Verdict", verdict_html(None, (), what="camera", none_text=(
                "This file holds only a camera model (imported, or saved without its calibration record): there are "
                "no views, residuals, poses or uncertainties to judge it by. Calibrate with 'epipolar calibrate' "
                "for a full report.")))
        else:
            add("verdict", "Verdict", verdict_html(calib.verdict, calib.reasons, what="calibration"))
    summary = [["model", str(camera.model)], ["image size", f"{camera.image_size} px"]]
    if calib is not None:
        summary += [["board", calib.board.spec], ["RMS", fmt(calib.rms_px, 3, "px")],
                    ["held-out RMS", fmt(calib.holdout_rms_px, 3, "px")],
                    ["views used", f"{calib.n_used} of {len(calib.views)}"],
                    ["coverage", f"{100 * calib.coverage:.0f} % of a 10x10 grid"],
                    ["tilt spread", f"{calib.tilt_spread_deg:.1f} deg"], ["std method", calib.std_method]]
    body = (table(["figure", "value"], summary, text_cols=(1,))
            + table(["parameter", "value", "± 1 std", "unit"], _parameter_rows(camera, calib))
            + para("Standard deviations are one sigma of each estimate; distortion coefficients act on normalised "
                 "image coordinates and have no unit."))
    add("parameters", "Parameters", body)
    if calib is None:
        add("distortion", "Distortion field", _distortion_section(camera, "How far undistortion moves each pixel."))
        parts.append(para("Missing from this file: per-view RMS, coverage, residuals, board poses and thumbnails "
                        "(they need a calibration record).", "missing"))
        return "".join(parts), nav

    # per view
    rows = []
    growth = {v.name: v.growth for v in view_influence(calib)}
    for k, v in enumerate(calib.views):
        g = growth.get(v.name)
        rows.append([str(k), os.path.basename(v.name), "yes" if v.used else "no", fmt(v.rms_px, 3),
                     "–" if g is None or not g < float("inf") else f"×{g:.2f}",
                     str(v.n_corners), str(v.n_outliers), fmt(v.tilt_deg, 1), fmt(v.sharpness_px, 2),
                     v.reason or ""])
    add("views", "Views", img(plots.plot_view_rms(calib), "per-view RMS bars",
                               "Reprojection RMS of each view; red bars are views not used, with the reason.")
        + table(["#", "view", "used", "RMS px", "influence", "corners", "outliers", "tilt deg", "edge width px", "note"],
                rows, text_cols=(1, 2, 9))
        + para("Influence: how much the worst projection uncertainty (the map below) grows without the view; "
               "×1.00 means the other views cover what it shows. A view with a large RMS and little influence is "
               "the one to retake; calibrate --exclude N leaves view N out."))
    add("coverage", "Coverage", img(plots.plot_coverage(calib), "corner coverage heat-map",
                                     "Corners of the used views over the image; dashed boxes are the image-corner "
                                     "regions the verdict checks. Empty cells are parts of the image the lens model "
                                     "was not fitted on."))
    if camera.covariance is not None:
        add("uncertainty", "Projection uncertainty", _uncertainty_body(calib))
    add("residuals", "Residuals", img(plots.plot_residual_vectors(calib), "residual vectors",
                                       "Detected minus reprojected corner, magnified. Noise looks random; a pattern "
                                       "means the model does not fit.")
        + img(plots.plot_residual_radius(calib), "residual versus radius",
               "A median that grows towards the edge says the distortion model is too weak there."))
    add("distortion", "Distortion field", _distortion_section(camera, "How far undistortion moves each pixel "
                                                                      "(colour) and where to (arrows)."))
    outlines = plots.board_outlines_cam(calib)
    far = max([float(np.max(o[:, 2])) for o in outlines] + [0.1])
    frustum = plots.frustum_lines(camera, 0.3 * far)
    lines = [(o, "#2b7bba") for o in outlines] + [(s, "#222222") for s in frustum]
    add("poses", "Board poses", img(plots.plot_board_poses(calib), "board poses in 3-D",
                                     "The board of each used view in the camera frame (metres, z forward); the "
                                     "black pyramid is the camera's field of view.")
        + "<h4>Interactive</h4>" + viewer_html(sid("poses-3d"), lines))
    add("thumbnails", "Views with corners", _thumbnails(calib, folders))
    return "".join(parts), nav


def _distortion_section(camera: CameraModel, caption: str) -> str:
    """The distortion field, or one sentence for a camera without distortion (nothing moves: no plot of noise)."""
    if not np.any(camera.dist):
        return para("No distortion: every coefficient of this camera's model is 0 (an already rectified or "
                    "undistorted camera, as imported data sets give), so undistortion moves no pixel.")
    return img(plots.plot_distortion_field(camera), "distortion field", caption)


def _uncertainty_body(calib: MonoCalibration) -> str:
    u = calib.uncertainty
    figures = "" if u is None else para(uncertainty_text(u))
    return img(plot_uncertainty_map(calib, distance_m=None if u is None else u.distance_m),
               "projection uncertainty map",
               "One standard deviation (worst direction) of the projection of a world point seen at each pixel, from "
               "the calibration's noise in the intrinsics and the board poses together; red dots are the corners "
               "used, the cross the worst place (the image's four exact corners included), a dashed box the use "
               "region. Where the boards never went the model is extrapolated and the figure grows; where the model "
               "maps no ray the map is empty.") + figures


def uncertainty_text(u: UncertaintyMap) -> str:
    """The map's figures in one sentence, as the verdict and the file give them."""
    where = "At infinity" if u.distance_m is None else f"At {u.distance_m:g} m"
    region = "the image" if u.region is None else f"the use region {u.region.text()}"
    text = (f"{where}, over {region}: {u.centre_px:.3f} px at the centre, median {u.median_px:.3f} px, 95 % under "
            f"{u.p95_px:.3f} px, worst {u.worst_px:.3f} px at {u.worst_where} (the four exact corners included).")
    if u.outside_fraction > 0:
        text += (f" The model maps no ray to {100 * u.outside_fraction:.1f} % of it ({u.outside_where}): the camera "
                 "file is not valid there.")
    return text


def _thumbnails(calib: MonoCalibration, folders: Sequence[Path]) -> str:
    figures, missing = [], []
    for v in calib.views:
        path = find_image(v.name, folders)
        image = read_report_image(path) if path is not None else None
        if image is None:
            missing.append(os.path.basename(v.name))
            continue
        note = f"RMS {fmt(v.rms_px, 3, 'px')}" if v.used else f"not used: {v.reason}"
        figures.append(img(plots.png_bytes(plots.thumbnail(image, v, width_px=THUMB_PX)),
                            f"view {os.path.basename(v.name)}", f"{os.path.basename(v.name)} — {note}"))
    text = para("Green circles: detected corners (orange: dropped as outliers); red crosses: the corners "
              "reprojected by the calibration.")
    if missing:
        text += para(f"{len(missing)} image(s) not found, so not shown: {', '.join(missing[:12])}"
                   f"{' …' if len(missing) > 12 else ''}. Give the folder with --images.", "missing")
    return text + f'<div class="thumbs">{"".join(figures)}</div>'


def camera_report(calibration: CameraLike, *, images: Sequence[PathLike] | PathLike | None = None,
                  title: str | None = None) -> str:
    """The HTML report of one camera calibration.

    Parameters
    ----------
    calibration : CameraSetup, MonoCalibration or CameraModel
        A bare camera model (an imported file) gets the parts it can have: parameters and
        the distortion field, and a note of what is missing.
    images : folder or sequence of folders, optional
        Where to look for the views' images (by file name) when the recorded paths do not
        exist; thumbnails are drawn for the images found.
    title : str, optional

    Returns
    -------
    str
        A complete, self-contained HTML document.

    Raises
    ------
    InputError
        If ``calibration`` is neither a MonoCalibration nor a CameraModel.
    """
    body, nav = camera_body(calibration, prefix="", folders=image_folders(images), level=2, with_verdict=True)
    camera = camera_setup(calibration, what="the camera report").camera
    return page(title or "Camera calibration report", f"{camera.model} camera, {camera.image_size} px", body, nav)
