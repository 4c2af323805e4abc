"""The report of one depth frame: maps, measured fraction, sectors and a point-cloud preview.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import TYPE_CHECKING

import cv2
import numpy as np

from epipolar.calibration.stereo_types import StereoCalibration
from epipolar.core.errors import InputError
from epipolar.core.quality import Reason, Severity, Verdict, verdict_of
from epipolar.report import plots
from epipolar.report.html import (
    MAX_CLOUD_POINTS,
    fmt,
    img,
    page,
    para,
    sections,
    table,
    verdict_html,
    viewer_html,
)

if TYPE_CHECKING:
    from epipolar.depth.sectors import SectorDistance
    from epipolar.depth.stereo_depth import DepthFrame

__all__ = ["depth_report"]


def _depth_reasons(frame: DepthFrame, sectors: Sequence[SectorDistance] | None,
                   calibration: StereoCalibration | None) -> list[Reason]:
    reasons = []
    m = frame.disparity.measured_fraction
    filled = float(frame.disparity.filled.mean()) if frame.disparity.measured.size else 0.0
    if m < 0.1:
        reasons.append(Reason("few-measured", Severity.PROBLEM,
                              f"Only {100 * m:.1f} % of the pixels have a measured depth: check the rig file, the "
                              "range and that the scene has texture."))
    elif m < 0.4:
        reasons.append(Reason("few-measured", Severity.WARNING,
                              f"{100 * m:.1f} % of the pixels have a measured depth; much of the view has none."))
    else:
        reasons.append(Reason("measured", Severity.INFO, f"{100 * m:.1f} % of the pixels have a measured depth "
                                                         f"({100 * filled:.1f} % more were filled, without depth)."))
    if sectors:
        unknown = [s for s in sectors if not s.known]
        if unknown:
            reasons.append(Reason("sectors-unknown", Severity.WARNING,
                                  f"{len(unknown)} of {len(sectors)} sectors have too few measured pixels for a "
                                  "distance."))
    if calibration is not None:
        if calibration.verdict is not Verdict.GOOD:
            reasons.append(Reason("rig-verdict", calibration.verdict is Verdict.POOR and Severity.PROBLEM
                                  or Severity.WARNING, f"The rig's calibration is {calibration.verdict}: "
                                  + "; ".join(r.message for r in calibration.reasons if r.severity is not Severity.INFO)))
    else:
        reasons.append(Reason("rig-unknown", Severity.INFO, "The rig file has no calibration record, so its quality "
                                                            "is not known here."))
    return reasons


def depth_report(frame: DepthFrame, summary: dict | None = None, *, sectors: Sequence[SectorDistance] | None = None,
                 calibration: StereoCalibration | None = None, title: str | None = None) -> str:
    """The HTML report of one depth frame.

    The verdict is the worst of: the fraction of measured pixels (under 10 %: poor, under
    40 %: usable), sectors without a distance (usable), and the rig calibration's verdict
    when it is known.

    Parameters
    ----------
    frame : DepthFrame
    summary : dict, optional
        What ``epipolar depth`` writes to ``summary.json``; shown as a table.
    sectors : sequence of SectorDistance, optional
        From :func:`epipolar.depth.sectors.sector_distances`.
    calibration : StereoCalibration, optional
        The rig's calibration record, for its verdict.
    title : str, optional

    Returns
    -------
    str
        A complete, self-contained HTML document.
    """
    from epipolar.depth.colour import colorize
    from epipolar.depth.stereo_depth import DepthFrame

    if not isinstance(frame, DepthFrame):
        raise InputError(f"the depth report needs a DepthFrame, got {type(frame).__name__}")
    sectors = tuple(sectors or ())
    reasons = _depth_reasons(frame, sectors, calibration)
    parts, nav, add = sections()

    add("verdict", "Verdict", verdict_html(verdict_of(reasons), reasons, what="depth frame"))
    dmap = frame.disparity
    d_lo = float(dmap.options.min_disparity)
    d_hi = d_lo + float(dmap.options.num_disparities)
    z = frame.depth_m[np.isfinite(frame.depth_m)]
    rng = (summary or {}).get("range_m")
    if rng and rng[0] is not None and rng[1] is not None:
        z_lo, z_hi = float(rng[0]), float(rng[1])
    elif z.size:
        z_lo, z_hi = float(np.percentile(z, 1)), float(np.percentile(z, 99))
    else:
        z_lo, z_hi = 0.0, 1.0
    if not z_hi > z_lo:
        z_hi = z_lo + 1.0
    add("maps", "Disparity and depth",
        img(plots.png_bytes(colorize(dmap.disparity, vmin=d_lo, vmax=d_hi, label="disparity", unit="px")),
             "disparity map", f"Disparity (measured and filled), {d_lo:g}..{d_hi:g} px; black: none.")
        + img(plots.png_bytes(colorize(frame.depth_m, vmin=z_lo, vmax=z_hi, label="depth", unit="m")),
               "depth map", f"Depth of the measured pixels, {z_lo:.2f}..{z_hi:.2f} m, rectified left camera; black: "
                            "no measurement."))
    mask = np.where(dmap.measured, 255, np.where(dmap.valid, 128, 0)).astype(np.uint8)
    valid_rows = [["measured", f"{100 * dmap.measured_fraction:.1f} %"],
                  ["filled (no depth)", f"{100 * float(dmap.filled.mean()):.1f} %"],
                  ["none", f"{100 * (1 - dmap.valid_fraction):.1f} %"],
                  ["depth, 5..95 %", f"{np.percentile(z, 5):.3f} .. {np.percentile(z, 95):.3f} m" if z.size else "n/a"],
                  ["depth, median", f"{np.median(z):.3f} m" if z.size else "n/a"]]
    add("valid", "Valid pixels", table(["pixels", "fraction"], valid_rows, text_cols=(1,))
        + img(plots.png_bytes(mask), "measured mask", "White: measured; grey: filled; black: none."))
    if sectors:
        rows = [[str(s.index), f"{s.angle_from_deg:+.1f} .. {s.angle_to_deg:+.1f} deg",
                 fmt(s.distance_m, 3, "m"), fmt(s.sigma_m, 3, "m"), f"{100 * s.valid_fraction:.0f} %"]
                for s in sectors]
        add("sectors", "Sector distances", img(plots.plot_sectors(sectors), "sector distances",
                                                "Nearest obstacle per horizontal sector, horizontal range "
                                                "sqrt(X² + Z²).")
            + table(["sector", "angles", "distance", "± 1 std", "measured"], rows))
    else:
        add("sectors", "Sector distances", para("No sector distances were given.", "missing"))
    pts = frame.points().reshape(-1, 3)
    image = frame.left_rect
    cols = (cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image[..., :3]).reshape(-1, 3)
    ok = np.isfinite(pts).all(axis=1)
    if z.size and rng and rng[1] is not None:
        ok &= pts[:, 2] <= float(rng[1])
    pts, cols = pts[ok], cols[ok]
    viewer = ""
    if len(pts):
        sel = np.random.default_rng(0).choice(len(pts), min(len(pts), MAX_CLOUD_POINTS), replace=False)
        viewer = "<h4>Interactive</h4>" + viewer_html("cloud-3d", [], pts[sel], cols[sel][:, ::-1],
                                                   view=(-0.35, -0.3))
    add("cloud", "Point cloud", img(plots.plot_point_cloud(pts, cols), "point cloud preview",
                                     "Measured points in the rectified left camera frame (metres).") + viewer)
    if summary:
        flat = [[k, json.dumps(v) if isinstance(v, (dict, list)) else str(v)] for k, v in summary.items()
                if k not in ("options", "time_s", "files")]
        add("summary", "Summary", table(["field", "value"], flat, text_cols=(1,)))
    h, w = frame.depth_m.shape
    return page(title or "Depth report", f"{w}x{h} px, rectified left camera (x right, y down, z forward, metres)",
                 "".join(parts), nav)
