"""The report of a camera array: the verdict, every camera's pose with its uncertainty, the pairs of
cameras with their errors, the array and its board poses in 3-D, each camera's coverage, then each camera.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from epipolar.calibration.array_types import ArrayCalibration, pose_name
from epipolar.calibration.setups import ArraySetup, array_calibration
from epipolar.report import array_plots
from epipolar.report.camera import camera_body, image_folders
from epipolar.report.html import PathLike, fmt, img, page, para, section, table, verdict_html, viewer_html

__all__ = ["array_report"]


def array_report(calibration: ArrayCalibration | ArraySetup, *, images: Sequence[PathLike] | PathLike | None = None,
                 title: str | None = None, camera_sections: bool = True) -> str:
    """The HTML report of an array calibration.

    Parameters
    ----------
    calibration : ArrayCalibration
    images : folder or sequence of folders, optional
        Where to look for the views' images when the recorded paths do not exist.
    title : str, optional
    camera_sections : bool
        Also each camera's own section (views, coverage, residuals, distortion, poses, thumbnails).

    Returns
    -------
    str
        A complete, self-contained HTML document.

    Raises
    ------
    InputError
        If ``calibration`` is not an ArrayCalibration.
    """
    calib = array_calibration(calibration, "a camera array report")
    ref = calib.reference
    folders = image_folders(images)
    parts, nav = [], []

    def add(sid: str, name: str, body: str) -> None:
        parts.append(section(sid, name, body))
        nav.append((sid, name))

    add("verdict", "Verdict", verdict_html(calib.verdict, calib.reasons, what="camera array"))
    rows = [[c.name, str(c.camera.model), str(c.camera.image_size), f"{c.camera.fx:.2f}", f"{c.camera.fy:.2f}",
             f"{c.camera.cx:.2f}", f"{c.camera.cy:.2f}", fmt(c.rms_px, 3), fmt(c.mono_rms_px, 3), str(c.n_views),
             str(c.n_shared_views)] for c in calib.cameras]
    add("cameras", "Cameras",
        table(["camera", "model", "size", "fx", "fy", "cx", "cy", "RMS joint px", "RMS alone px", "views",
               "shared views"], rows, text_cols=(0, 1, 2))
        + para(f"Joint RMS over every corner of every camera: {calib.rms_px:.3f} px. A view fits "
               f"{fmt(calib.view_fit_ratio, 2)}x worse under its frame's shared board pose than under a pose of its "
               f"own (median; about 1.0 when the cameras saw the board at the same moment). Solver: {calib.solver}; "
               f"standard deviations: {calib.std_method}."))
    rows = []
    for c in calib.cameras:
        if c.name == ref:
            continue
        t, s = c.cam_from_ref.t, c.t_std_m
        rows.append([pose_name(c.name, ref), f"({1000 * t[0]:.2f}, {1000 * t[1]:.2f}, {1000 * t[2]:.2f})",
                     f"({1000 * s[0]:.2f}, {1000 * s[1]:.2f}, {1000 * s[2]:.2f})", f"{1000 * math.hypot(*t):.2f}",
                     f"{math.degrees(c.cam_from_ref.angle):.4f}", f"{c.rotation_std_deg:.4f}"])
    add("poses", "Poses",
        table(["pose", "t mm", "± t mm", "|t| mm", "rotation deg", "± rotation deg"], rows, text_cols=(0,))
        + para(f"Each pose maps points from the reference camera {ref}'s frame into the camera's: "
               f"p_camera = R · p_{ref} + t (metres in the file). ± is one standard deviation."))
    if calib.pairs:
        rows = [[f"{p.a}–{p.b}", str(p.n_shared_views), fmt(p.rms_px, 3), fmt(p.epipolar_error_px.mean, 3),
                 fmt(p.epipolar_error_px.p95, 3), f"{1000 * p.baseline_m:.2f} ± {1000 * p.baseline_std_m:.2f}",
                 fmt(p.rotation_std_deg, 4), fmt(p.pose_spread_deg, 4), fmt(1000 * p.pose_spread_m, 3),
                 fmt(p.pose_spread_ratio, 2)] for p in calib.pairs]
        add("pairs", "Pairs of cameras",
            img(array_plots.plot_pair_errors(calib), "pair errors",
                "RMS of both cameras over the views they shared, and the mean distance of their common corners to "
                "the partner's epipolar line.")
            + table(["pair", "shared views", "RMS px", "epipolar mean px", "epipolar p95 px", "baseline mm",
                     "± rotation deg", "pose spread deg", "pose spread mm", "spread / noise"], rows, text_cols=(0,))
            + para("Pose spread: the scatter of the relative pose each shared view gives alone about the joint "
                   "solution; about 1x its corner noise for a rigid, synchronised array."))
    lines = array_plots.array_lines(calib)
    add("array-3d", "The array in 3-D",
        img(array_plots.plot_array(calib), "cameras and board poses",
            f"Every camera's field of view and every board pose, in camera {ref}'s frame (metres).")
        + "<h4>Interactive</h4>" + viewer_html("array-3d-view", [(p, c) for p, c, _ in lines]))
    cover = "".join(img(png, f"coverage of camera {c.name}", f"camera {c.name}: corners of its views in the joint solve")
                    for c, png in zip(calib.cameras, array_plots.plot_array_coverage(calib)))
    add("coverage", "Coverage per camera", cover)
    for c in calib.cameras if camera_sections else ():
        body, _ = camera_body(c.calibration, prefix=f"{c.name}-", folders=folders, level=3, with_verdict=False)
        add(f"camera-{c.name}", f"Camera {c.name}", para(
            f"The camera as the joint solve left it (RMS {c.rms_px:.3f} px; alone {fmt(c.mono_rms_px, 3)} px)."
            + ("" if c.name == ref else f" Pose {pose_name(c.name, ref)} ± {1000 * c.translation_std_m:.2f} mm, "
                                        f"± {c.rotation_std_deg:.4f}°.")) + body)
    subtitle = f"{len(calib.cameras)} cameras, reference {ref}, board {calib.board.spec}"
    return page(title or "Camera array report", subtitle, "".join(parts), nav)
