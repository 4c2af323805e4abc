"""Every figure epipolar draws, as PNG bytes (matplotlib, Agg backend; OpenCV for image overlays).

The report layer (:mod:`epipolar.report`) only assembles what this module draws. Each
``plot_*`` function takes a result (or plain arrays) and returns the PNG file's bytes; the
figure is closed before it returns, so nothing accumulates in long runs. Nothing here
opens a window or needs a display.

Axes follow ``docs/conventions.md``: image plots have pixel (0, 0) at the top left with y
growing downwards; 3-D views use the camera frame (x right, y down, z forward), drawn with
y pointing down the screen so that what is above the camera appears above it.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import cv2
import matplotlib
import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from matplotlib.ticker import MaxNLocator
from numpy.typing import ArrayLike

from epipolar.calibration.types import MonoCalibration, ViewResult
from epipolar.core.camera import CameraModel, ImageSize
from epipolar.core.errors import InputError
from epipolar.core.geometry import Pose

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from mpl_toolkits.mplot3d.axes3d import Axes3D

__all__ = [
    "board_outlines_cam", "board_poses_figure", "distortion_shift_px", "figure_png", "plan_axes", "plot_board_poses",
    "plot_coverage", "plot_depth_uncertainty", "plot_distortion_field", "plot_error_histogram", "plot_point_cloud",
    "plot_residual_radius", "plot_residual_vectors", "plot_rig", "plot_sectors", "plot_view_rms", "png_bytes",
    "thumbnail",
]


matplotlib.use("Agg", force=True)

_DPI = 96

_OK = "#2b7bba"

_BAD = "#d1495b"

_GREY = "#888888"


def _figure(width_in: float = 6.4, height_in: float = 4.0) -> Figure:
    # Figure() directly (not pyplot): no global state, no GUI backend, garbage-collected.
    return Figure(figsize=(width_in, height_in), dpi=_DPI)


def figure_png(fig: Figure) -> bytes:
    """A matplotlib figure as PNG file bytes at the reports' resolution (the figure is cleared)."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=_DPI)
    fig.clear()
    return buffer.getvalue()


def plan_axes(ax: Axes, j: int, title: str) -> None:
    """A top (x, z) or front (x, y) view in metres of a camera frame: equal scales, y down."""
    ax.set_aspect("equal", adjustable="datalim")
    if j == 1:
        ax.invert_yaxis()
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)" if j == 2 else "y (m)")
    ax.set_title(title, fontsize=9)


def png_bytes(image: np.ndarray) -> bytes:
    """An 8-bit image (grey or BGR) as PNG file bytes."""
    ok, data = cv2.imencode(".png", image)
    if not ok:  # pragma: no cover - PNG encoding of a uint8 image does not fail
        raise InputError("could not encode the image as PNG")
    return data.tobytes()


def _image_axes(ax: Axes, size: ImageSize) -> None:
    ax.set_xlim(-0.5, size.width - 0.5)
    ax.set_ylim(size.height - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x (px)")
    ax.set_ylabel("y (px)")


def _used_points(calib: MonoCalibration) -> tuple[np.ndarray, np.ndarray]:
    """Corners (N, 2) and residuals (N, 2) of the inlier corners of the used views, pixels."""
    corners, residuals = [], []
    for v in calib.views:
        if not v.used or v.corners_px is None or v.residuals_px is None:
            continue
        c = np.asarray(v.corners_px, dtype=np.float64).reshape(-1, 2)
        r = np.asarray(v.residuals_px, dtype=np.float64).reshape(-1, 2)
        keep = np.ones(len(c), dtype=bool) if v.inlier is None else np.asarray(v.inlier, dtype=bool).reshape(-1)
        corners.append(c[keep])
        residuals.append(r[keep])
    if not corners:
        return np.zeros((0, 2)), np.zeros((0, 2))
    return np.vstack(corners), np.vstack(residuals)


def _short(text: str | None, n: int = 40) -> str:
    text = text or ""
    return text if len(text) <= n else text[: n - 1] + "…"


def plot_view_rms(calib: MonoCalibration, *, title: str = "reprojection RMS per view") -> bytes:
    """Bars of each view's RMS (px); views not used are marked in red with a short reason.

    The dashed line is the overall RMS.
    """
    import os

    views = calib.views
    n = max(len(views), 1)
    fig = _figure(6.4, max(2.2, 0.28 * n + 1.0))
    ax = fig.add_subplot()
    names = [os.path.basename(v.name) for v in views]
    values = [v.rms_px if (v.rms_px is not None and math.isfinite(v.rms_px)) else 0.0 for v in views]
    colours = [_OK if v.used else _BAD for v in views]
    y = np.arange(len(views))
    ax.barh(y, values, color=colours)
    top = max(values + [calib.rms_px, 1e-3])
    for k, v in enumerate(views):
        if not v.used:
            ax.text(values[k] + 0.01 * top, k, "not used: " + _short(v.reason), va="center", fontsize=7, color=_BAD)
    ax.axvline(calib.rms_px, color="k", ls="--", lw=1, label=f"overall {calib.rms_px:.3f} px")
    ax.set_yticks(y, names, fontsize=7)
    ax.invert_yaxis()
    ax.set_xlim(0, 1.6 * top)
    ax.set_xlabel("RMS (px)")
    ax.set_title(title)
    ax.legend(loc="lower right", fontsize=7)
    fig.subplots_adjust(left=0.22, right=0.97, top=1 - 0.45 / fig.get_figheight(), bottom=0.55 / fig.get_figheight())
    return figure_png(fig)


def plot_coverage(calib: MonoCalibration, *, cells: tuple[int, int] = (32, 24)) -> bytes:
    """Heat-map of how many corners (of the used views) fell in each cell of the image.

    The four image-corner regions the verdict checks (20 % of width and height) are outlined;
    an outline over empty cells is a region the calibration knows nothing about.
    """
    size = calib.camera.image_size
    pts, _ = _used_points(calib)
    fig = _figure(6.4, 0.75 * 6.4 * size.height / size.width + 0.6)
    ax = fig.add_subplot()
    counts, xe, ye = np.histogram2d(pts[:, 0] if len(pts) else [], pts[:, 1] if len(pts) else [],
                                    bins=cells, range=[[-0.5, size.width - 0.5], [-0.5, size.height - 0.5]])
    im = ax.imshow(counts.T, origin="upper", extent=(xe[0], xe[-1], ye[-1], ye[0]), cmap="magma",
                   interpolation="nearest", aspect="equal")
    fig.colorbar(im, ax=ax, label="corners per cell", shrink=0.85)
    fx, fy = 0.2 * size.width, 0.2 * size.height
    for x0, y0 in ((-0.5, -0.5), (size.width - 0.5 - fx, -0.5), (-0.5, size.height - 0.5 - fy),
                   (size.width - 0.5 - fx, size.height - 0.5 - fy)):
        ax.add_patch(Rectangle((x0, y0), fx, fy, fill=False, ec="#40c040", lw=1.2, ls="--"))
    _image_axes(ax, size)
    ax.set_title(f"corner coverage: {len(pts)} corners, {100 * calib.coverage:.0f} % of a 10x10 grid reached")
    return figure_png(fig)


def plot_residual_vectors(calib: MonoCalibration, *, scale: float | None = None) -> bytes:
    """Residual vectors (detected minus reprojected) drawn at each corner, magnified.

    Random residuals look like noise; a pattern (a swirl, arrows growing outwards) is a
    model the data does not fit. The magnification is printed in the title.
    """
    size = calib.camera.image_size
    pts, res = _used_points(calib)
    fig = _figure(6.4, 0.75 * 6.4 * size.height / size.width + 0.6)
    ax = fig.add_subplot()
    mag = np.hypot(res[:, 0], res[:, 1]) if len(res) else np.zeros(0)
    if scale is None:
        typical = float(np.percentile(mag, 90)) if mag.size else 0.0
        scale = (0.03 * size.width / typical) if typical > 0 else 1.0
    if len(pts):
        q = ax.quiver(pts[:, 0], pts[:, 1], res[:, 0] * scale, res[:, 1] * scale, mag, angles="xy",
                      scale_units="xy", scale=1.0, cmap="viridis", width=0.003)
        fig.colorbar(q, ax=ax, label="|residual| (px)", shrink=0.85)
    _image_axes(ax, size)
    ax.set_title(f"residual vectors, magnified {scale:.0f}x")
    return figure_png(fig)


def plot_residual_radius(calib: MonoCalibration) -> bytes:
    """|residual| against distance from the principal point, with the binned median.

    A median that climbs towards the edge says the distortion model is too weak there.
    """
    cam = calib.camera
    pts, res = _used_points(calib)
    fig = _figure(6.4, 3.4)
    ax = fig.add_subplot()
    if len(pts):
        r = np.hypot(pts[:, 0] - cam.cx, pts[:, 1] - cam.cy)
        mag = np.hypot(res[:, 0], res[:, 1])
        ax.scatter(r, mag, s=3, alpha=0.35, color=_OK, lw=0, label="corners")
        edges = np.linspace(0, r.max() + 1e-9, 11)
        idx = np.digitize(r, edges) - 1
        mids, meds = [], []
        for k in range(len(edges) - 1):
            sel = mag[idx == k]
            if sel.size >= 5:
                mids.append(0.5 * (edges[k] + edges[k + 1]))
                meds.append(float(np.median(sel)))
        if mids:
            ax.plot(mids, meds, color="k", marker="o", ms=3, lw=1.5, label="median per ring")
        ax.legend(fontsize=7, loc="upper left")
        ax.set_ylim(0, max(float(np.percentile(mag, 99.5)) * 1.1, 1e-3))
    ax.set_xlabel("distance from principal point (px)")
    ax.set_ylabel("|residual| (px)")
    ax.set_title("residual magnitude versus radius")
    fig.subplots_adjust(bottom=0.16, top=0.9)
    return figure_png(fig)


def distortion_shift_px(camera: CameraModel, *, step_px: int = 16) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """How far undistortion moves each pixel of a grid over the image.

    Returns
    -------
    xs : (W',) ndarray
    ys : (H',) ndarray
        Grid coordinates, pixels.
    shift : (H', W', 2) ndarray
        Undistorted minus raw position (pinhole pixels with the same K), pixels; NaN where
        a pixel has no finite undistorted position (outside a fisheye's field).
    """
    size = camera.image_size
    xs = np.arange(0, size.width, step_px, dtype=np.float64)
    ys = np.arange(0, size.height, step_px, dtype=np.float64)
    gx, gy = np.meshgrid(xs, ys)
    raw = np.column_stack([gx.ravel(), gy.ravel()])
    n = camera.normalize(raw)
    und = np.column_stack([camera.fx * n[:, 0] + camera.skew * n[:, 1] + camera.cx, camera.fy * n[:, 1] + camera.cy])
    shift = (und - raw).reshape(len(ys), len(xs), 2)
    shift[~np.isfinite(shift).all(axis=2)] = np.nan
    return xs, ys, shift


def plot_distortion_field(camera: CameraModel) -> bytes:
    """The distortion field: colour is how far each pixel moves when undistorted, arrows the direction."""
    size = camera.image_size
    step = max(4, int(round(size.width / 80)))
    xs, ys, shift = distortion_shift_px(camera, step_px=step)
    shift[np.abs(shift) < 1e-6] = 0.0  # round-off of undistorting a pixel that does not move (1e-14 px)
    mag = np.hypot(shift[..., 0], shift[..., 1])
    finite = mag[np.isfinite(mag)]
    # a fisheye's undistorted positions run off to infinity near 90°: show the bulk of the field
    top = float(np.percentile(finite, 98)) if finite.size else 1.0
    top = top if top > 0 else 1.0
    fig = _figure(6.4, 0.75 * 6.4 * size.height / size.width + 0.6)
    ax = fig.add_subplot()
    shown = np.clip(mag, 0, top)
    im = ax.imshow(shown, origin="upper", extent=(xs[0] - step / 2, xs[-1] + step / 2, ys[-1] + step / 2,
                                                  ys[0] - step / 2), cmap="cividis", aspect="equal",
                   vmin=0, vmax=top)
    fig.colorbar(im, ax=ax, label="shift (px)", shrink=0.85)
    levels = [v for v in (0.5, 1, 2, 5, 10, 20, 50, 100, 200) if v < top]
    if levels and finite.size:
        gx, gy = np.meshgrid(xs, ys)
        cs = ax.contour(gx, gy, np.where(np.isfinite(mag), mag, top), levels=levels, colors="w", linewidths=0.6)
        ax.clabel(cs, fontsize=6, fmt="%g px")
    k = max(1, len(xs) // 16)
    sub = shift[::k, ::k]
    length = np.hypot(sub[..., 0], sub[..., 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        ux = np.where(length > 0, sub[..., 0] / length, 0.0)
        uy = np.where(length > 0, sub[..., 1] / length, 0.0)
    ok = np.isfinite(ux) & np.isfinite(uy)
    gx, gy = np.meshgrid(xs[::k], ys[::k])
    ax.quiver(gx[ok], gy[ok], ux[ok], uy[ok], color="w", angles="xy", pivot="mid", scale=40, width=0.0025)
    _image_axes(ax, size)
    ax.set_title(f"distortion field: largest shift {float(finite.max()) if finite.size else 0:.1f} px")
    return figure_png(fig)


def board_outlines_cam(calib: MonoCalibration) -> list[np.ndarray]:
    """The printed board's outline (5, 3) in the camera frame, metres, for each used view."""
    x0, y0, x1, y1 = calib.board.extent_m()
    corners = np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0], [x0, y0, 0]], dtype=np.float64)
    out = []
    for v in calib.views:
        if v.used and v.cam_from_board is not None:
            pose = v.cam_from_board
            out.append(corners @ pose.R.T + pose.t)
    return out


def frustum_lines(camera: CameraModel, depth_m: float, cam_from_this: Pose | None = None) -> list[np.ndarray]:
    """Line strips (k, 3) of a camera's viewing pyramid, in the frame of ``cam_from_this`` inverted."""
    w, h = camera.image_size.width, camera.image_size.height
    px = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], dtype=np.float64)
    n = camera.normalize(px)
    if not np.isfinite(n).all() or np.abs(n).max() > 5:  # fisheye corners beyond 90°: a nominal pyramid
        n = np.array([[-1, -0.75], [1, -0.75], [1, 0.75], [-1, 0.75]], dtype=np.float64)
    far = np.column_stack([n, np.ones(4)]) * depth_m
    strips = [np.vstack([far, far[:1]])] + [np.vstack([np.zeros(3), p]) for p in far]
    if cam_from_this is not None:  # points in camera frame -> this frame
        R, t = cam_from_this.R, cam_from_this.t
        strips = [(s - t) @ R for s in strips]
    return strips


def _axes3d(fig: Figure, points: np.ndarray) -> Axes3D:
    ax: Axes3D = fig.add_subplot(projection="3d")
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre, half = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo)) + 1e-6
    # plot (x, z, -y): z forward is the depth axis, y down is drawn downwards
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[2] - half, centre[2] + half)
    ax.set_zlim(-centre[1] - half, -centre[1] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.set_zlabel("-y (m)")
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):  # few, short tick labels: they must not run into each other
        axis.set_major_locator(MaxNLocator(nbins=4, min_n_ticks=3))
    ax.tick_params(labelsize=7)
    ax.view_init(elev=20, azim=-60)
    return ax


def _line3d(ax: Axes3D, p: np.ndarray, **kw: Any) -> None:
    ax.plot(p[:, 0], p[:, 2], -p[:, 1], **kw)


def plot_board_poses(calib: MonoCalibration) -> bytes:
    """3-D view of the board poses relative to the camera (camera frame, metres), as PNG bytes."""
    return figure_png(board_poses_figure(calib))


def board_poses_figure(calib: MonoCalibration) -> Figure:
    """The figure of :func:`plot_board_poses`."""
    outlines = board_outlines_cam(calib)
    far = max([float(np.max(o[:, 2])) for o in outlines] + [0.1])
    frustum = frustum_lines(calib.camera, 0.3 * far)
    allpts = np.vstack(outlines + frustum) if outlines else np.vstack(frustum)
    fig = _figure(6.4, 5.2)
    ax = _axes3d(fig, allpts)
    cmap = matplotlib.colormaps["viridis"]
    for k, o in enumerate(outlines):
        _line3d(ax, o, color=cmap(k / max(len(outlines) - 1, 1)), lw=1.2)
        c = o[:4].mean(axis=0)
        ax.text(c[0], c[2], -c[1], str(k), fontsize=6)
    for s in frustum:
        _line3d(ax, s, color="k", lw=1.0)
    ax.set_title(f"board poses seen from the camera ({len(outlines)} views used)")
    return fig


def thumbnail(image: np.ndarray, view: ViewResult, *, width_px: int = 320) -> np.ndarray:
    """A small copy of a view with its detected corners (green) and reprojected points (red).

    Outlier corners are drawn in orange. Returns a BGR uint8 image ``width_px`` wide.
    """
    if not isinstance(image, np.ndarray) or image.ndim not in (2, 3):
        raise InputError(f"image: expected an (H, W) or (H, W, C) array, got {type(image).__name__}")
    img = image
    if img.dtype != np.uint8:
        img = cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img[..., :3].copy()
    s = width_px / img.shape[1]
    small = cv2.resize(img, (width_px, max(1, int(round(img.shape[0] * s)))), interpolation=cv2.INTER_AREA)
    if view.corners_px is None:
        return small
    corners = np.asarray(view.corners_px, dtype=np.float64).reshape(-1, 2)
    inlier = (np.ones(len(corners), dtype=bool) if view.inlier is None
              else np.asarray(view.inlier, dtype=bool).reshape(-1))

    def at(p: np.ndarray) -> tuple[int, int]:  # pixel centre convention: (x + 0.5) * s - 0.5
        return (int(round(((p[0] + 0.5) * s - 0.5) * 16)), int(round(((p[1] + 0.5) * s - 0.5) * 16)))

    for p, ok in zip(corners, inlier):
        cv2.circle(small, at(p), 3 * 16, (0, 200, 0) if ok else (0, 140, 255), 1, cv2.LINE_AA, shift=4)
    if view.residuals_px is not None:
        reproj = corners - np.asarray(view.residuals_px, dtype=np.float64).reshape(-1, 2)
        for p in reproj:
            x, y = at(p)
            d = 2 * 16
            cv2.line(small, (x - d, y), (x + d, y), (40, 40, 230), 1, cv2.LINE_AA, shift=4)
            cv2.line(small, (x, y - d), (x, y + d), (40, 40, 230), 1, cv2.LINE_AA, shift=4)
    return small


def plot_error_histogram(values: ArrayLike, *, title: str, xlabel: str, limit_px: float | None = None) -> bytes:
    """Histogram of a per-corner error (px), with its median and 95th percentile marked."""
    v = np.abs(np.asarray(values, dtype=np.float64).ravel())
    v = v[np.isfinite(v)]
    fig = _figure(6.4, 3.2)
    ax = fig.add_subplot()
    if v.size:
        top = float(np.percentile(v, 99.5)) * 1.15 or 1e-3
        ax.hist(np.clip(v, 0, top), bins=40, range=(0, top), color=_OK)
        for q, ls, name in ((np.median(v), "-", "median"), (np.percentile(v, 95), "--", "95 %")):
            ax.axvline(q, color="k", ls=ls, lw=1, label=f"{name} {q:.3f} px")
        if limit_px is not None and limit_px < top:
            ax.axvline(limit_px, color=_BAD, lw=1.2, label=f"limit {limit_px:g} px")
        ax.legend(fontsize=7)
    else:
        ax.text(0.5, 0.5, "no matching corners recorded", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("corners")
    ax.set_title(title)
    fig.subplots_adjust(bottom=0.17, top=0.88)
    return figure_png(fig)


def plot_rig(left: CameraModel, right: CameraModel, right_from_left: Pose) -> bytes:
    """The two cameras of a rig in the left camera's frame (top view and side view), metres."""
    b = float(np.linalg.norm(right_from_left.t)) or 0.1
    left_strips = frustum_lines(left, 0.6 * b)
    right_strips = frustum_lines(right, 0.6 * b, cam_from_this=right_from_left)
    centre_r = -right_from_left.R.T @ right_from_left.t
    fig = _figure(6.4, 3.0)
    for k, (i, j, name) in enumerate(((0, 2, "top view: x right, z forward"), (0, 1, "front view: x right, y down"))):
        ax = fig.add_subplot(1, 2, k + 1)
        for strips, colour, label in ((left_strips, _OK, "left"), (right_strips, _BAD, "right")):
            for n, s in enumerate(strips):
                ax.plot(s[:, i], s[:, j], color=colour, lw=1, label=label if n == 0 else None)
        ax.plot([0, centre_r[i]], [0, centre_r[j]], color="k", lw=1.5, ls=":", label=f"baseline {1000 * b:.1f} mm")
        plan_axes(ax, j, name)
        if k == 0:
            ax.legend(fontsize=6, loc="upper left")
    fig.subplots_adjust(wspace=0.4, bottom=0.17, left=0.13, right=0.97)
    return figure_png(fig)


def plot_depth_uncertainty(rows: Sequence, *, disparity_sigma_px: float) -> bytes:
    """Depth standard deviation versus range (m), split into matching noise and calibration."""
    z = np.array([r.range_m for r in rows], dtype=np.float64)
    fig = _figure(6.4, 3.4)
    ax = fig.add_subplot()
    if z.size:
        for attr, name, ls in (("sigma_m", "total", "-"), ("sigma_disparity_m", f"matching ({disparity_sigma_px:g} px)",
                                                             "--"),
                               ("sigma_calibration_m", "calibration", ":")):
            y = np.array([getattr(r, attr) for r in rows], dtype=np.float64)
            ax.plot(z, 1000 * y, ls=ls, marker="o", ms=3, label=name)
        ax.set_yscale("log")
        ax.legend(fontsize=7)
    ax.set_xlabel("range (m)")
    ax.set_ylabel("σ depth (mm)")
    ax.set_title("depth uncertainty versus range (one standard deviation)")
    ax.grid(True, which="both", alpha=0.3)
    fig.subplots_adjust(bottom=0.16, top=0.9)
    return figure_png(fig)


def plot_sectors(sectors: Sequence) -> bytes:
    """Top view of the sector distances: each sector a wedge out to its distance (m)."""
    fig = _figure(6.4, 3.6)
    ax = fig.add_subplot()
    known = [s for s in sectors if s.known]
    far = max([s.distance_m for s in known] + [1.0])
    for s in sectors:
        a0, a1 = math.radians(s.angle_from_deg), math.radians(s.angle_to_deg)
        d = s.distance_m if s.known else far
        ang = np.linspace(a0, a1, 12)
        xs = np.concatenate([[0], d * np.sin(ang), [0]])
        zs = np.concatenate([[0], d * np.cos(ang), [0]])
        ax.fill(xs, zs, color=_OK if s.known else "#dddddd", alpha=0.6 if s.known else 0.4,
                ec="k", lw=0.5, hatch=None if s.known else "//")
        mid = 0.5 * (a0 + a1)
        text = f"{s.distance_m:.2f} m" if s.known else "unknown"
        ax.text(0.55 * d * math.sin(mid), 0.55 * d * math.cos(mid), text, fontsize=6, ha="center", va="center",
                rotation=-math.degrees(mid))
    ax.plot([0], [0], marker="^", color="k")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m, right)")
    ax.set_ylabel("z (m, forward)")
    ax.set_title("nearest obstacle per sector (top view; grey: too few measured pixels)")
    fig.subplots_adjust(bottom=0.15, top=0.9)
    return figure_png(fig)


def plot_point_cloud(points_m: np.ndarray, colors_bgr: np.ndarray | None = None, *, max_points: int = 20000,
                     seed: int = 0) -> bytes:
    """Preview of a point cloud (N, 3) in the rectified left frame: a perspective view and a top view."""
    pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
    ok = np.isfinite(pts).all(axis=1)
    pts = pts[ok]
    cols = None if colors_bgr is None else np.asarray(colors_bgr).reshape(-1, 3)[ok]
    if len(pts) > max_points:
        sel = np.random.default_rng(seed).choice(len(pts), max_points, replace=False)
        pts = pts[sel]
        cols = None if cols is None else cols[sel]
    fig = _figure(6.8, 3.4)
    ax = fig.add_subplot(1, 2, 1, projection="3d") if len(pts) else fig.add_subplot(1, 2, 1)
    ax2 = fig.add_subplot(1, 2, 2)
    if len(pts):
        c = (cols[:, ::-1] / 255.0) if cols is not None else None
        kw = {"c": c} if c is not None else {"c": pts[:, 2], "cmap": "turbo"}
        ax.scatter(pts[:, 0], pts[:, 2], -pts[:, 1], s=0.5, lw=0, **kw)  # type: ignore[misc]
        ax.set_xlabel("x (m)")
        ax.set_ylabel("z (m)")
        ax.set_zlabel("-y (m)")  # type: ignore[union-attr]
        ax.view_init(elev=15, azim=-75)  # type: ignore[union-attr]
        ax2.scatter(pts[:, 0], pts[:, 2], s=0.5, lw=0, **kw)
        ax2.set_aspect("equal", adjustable="datalim")
    else:
        for a in (ax, ax2):
            a.text(0.5, 0.5, "no measured points", ha="center", va="center", transform=a.transAxes)
    ax.set_title("point cloud", fontsize=9)
    ax2.set_xlabel("x (m)")
    ax2.set_ylabel("z (m)")
    ax2.set_title("top view", fontsize=9)
    fig.subplots_adjust(wspace=0.3, bottom=0.14, left=0.02, right=0.97)
    return figure_png(fig)
