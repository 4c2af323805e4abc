"""The figures of a camera array: every camera and board pose in the reference camera's frame, each
camera's corner coverage, and the errors of each pair of cameras (PNG bytes, matplotlib Agg).
"""

from __future__ import annotations

import math

import matplotlib
import numpy as np
from matplotlib.figure import Figure

from epipolar.calibration.array_types import ArrayCalibration
from epipolar.report.plots import figure_png, frustum_lines, plan_axes, plot_coverage

__all__ = ["array_lines", "plot_array", "plot_array_coverage", "plot_pair_errors"]

_DPI = 96




def _scale_m(calib: ArrayCalibration) -> float:
    centres = np.array([c.cam_from_ref.inverse().t for c in calib.cameras])
    spread = float(np.max(np.linalg.norm(centres - centres.mean(axis=0), axis=1))) if len(centres) > 1 else 0.0
    return max(spread, 0.1)


def array_lines(calib: ArrayCalibration) -> list[tuple[np.ndarray, str, str]]:
    """Line strips ``(points (k, 3), colour, kind)`` of every camera's frustum and every board outline,
    in the reference camera's frame, metres (``kind`` is a camera name or ``"board"``)."""
    cmap = matplotlib.colormaps["tab10"]
    depth = 0.25 * _scale_m(calib)
    out = []
    for k, c in enumerate(calib.cameras):
        colour = matplotlib.colors.to_hex(cmap(k % 10))
        for s in frustum_lines(c.camera, depth, cam_from_this=c.cam_from_ref):
            out.append((s, colour, c.name))
    x0, y0, x1, y1 = calib.board.extent_m()
    outline = np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0], [x0, y0, 0]], dtype=np.float64)
    for f in calib.frames:
        if f.ref_from_board is not None:
            out.append((f.ref_from_board.apply(outline), "#999999", "board"))
    return out


def plot_array(calib: ArrayCalibration) -> bytes:
    """Top view (x, z) and front view (x, y) of all cameras and board poses, reference frame, metres."""
    lines = array_lines(calib)
    fig = Figure(figsize=(6.8, 3.4), dpi=_DPI)
    for k, (i, j, name) in enumerate(((0, 2, "top view: x right, z forward"), (0, 1, "front view: x right, y down"))):
        ax = fig.add_subplot(1, 2, k + 1)
        labelled = set()
        for pts, colour, kind in lines:
            label = kind if kind not in labelled else None
            labelled.add(kind)
            ax.plot(pts[:, i], pts[:, j], color=colour, lw=0.6 if kind == "board" else 1.2, label=label)
        for c in calib.cameras:
            centre = c.cam_from_ref.inverse().t
            ax.annotate(c.name, (centre[i], centre[j]), fontsize=7, xytext=(3, 3), textcoords="offset points")
        plan_axes(ax, j, name)
        if k == 0:
            ax.legend(fontsize=6, loc="best")
    fig.subplots_adjust(wspace=0.35, bottom=0.15, left=0.1, right=0.98)
    return figure_png(fig)


def plot_array_coverage(calib: ArrayCalibration) -> list[bytes]:
    """Each camera's corner coverage in the joint solve (one figure per camera)."""
    return [plot_coverage(c.calibration) for c in calib.cameras]


def plot_pair_errors(calib: ArrayCalibration) -> bytes:
    """Per pair of cameras: RMS over the shared views and mean epipolar error, pixels."""
    pairs = list(calib.pairs)
    fig = Figure(figsize=(6.4, 0.4 * max(len(pairs), 2) + 1.2), dpi=_DPI)
    ax = fig.add_subplot()
    y = np.arange(len(pairs))
    rms = [p.rms_px for p in pairs]
    epi = [p.epipolar_error_px.mean if math.isfinite(p.epipolar_error_px.mean) else 0.0 for p in pairs]
    ax.barh(y - 0.2, rms, height=0.38, color="#2b7bba", label="RMS of the shared views")
    ax.barh(y + 0.2, epi, height=0.38, color="#d1495b", label="mean epipolar error")
    ax.set_yticks(y, [f"{p.a}–{p.b} ({p.n_shared_views} views)" for p in pairs], fontsize=7)
    ax.invert_yaxis()
    top = max([v for v in rms + epi if math.isfinite(v)] + [0.1])
    ax.set_xlim(0, 1.5 * top)  # room for the legend beside the bars
    ax.set_xlabel("pixels")
    ax.set_title("errors of each pair of cameras that shared views", fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    fig.subplots_adjust(left=0.3, right=0.97, bottom=0.55 / fig.get_figheight() + 0.05,
                        top=1 - 0.35 / fig.get_figheight())
    return figure_png(fig)
