"""Figures of projection uncertainty and of the difference of two calibrations, as PNG bytes (matplotlib,
Agg backend): a colour map of the image with labelled contours.
"""

from __future__ import annotations

import matplotlib
import numpy as np
from matplotlib.figure import Figure

from epipolar.calibration.diff import WITHIN_NOISE_RATIO
from epipolar.calibration.setups import CameraLike, camera_setup
from epipolar.calibration.uncertainty import projection_uncertainty, uncertainty_map
from epipolar.calibration.uncertainty_types import CalibrationDiff, UncertaintyMap, cell_centres
from epipolar.core.camera import CameraModel, ImageSize
from epipolar.core.errors import InputError
from epipolar.report.plots import figure_png

__all__ = ["contour_levels", "plot_diff_map", "plot_uncertainty_map", "uncertainty_grid", "uncertainty_title"]

matplotlib.use("Agg", force=True)

_DPI = 96

_LEVELS_PX = (0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0)


def _figure(size: ImageSize) -> Figure:
    width = 6.4
    return Figure(figsize=(width, 0.75 * width * size.height / size.width + 0.7), dpi=_DPI)




def contour_levels(values: np.ndarray) -> list[float]:
    """The round levels (0.05, 0.1, 0.2, 0.5, 1, 2 px, ...) that fall inside the range of ``values``."""
    v = values[np.isfinite(values)]
    if v.size == 0:
        return []
    return [lv for lv in _LEVELS_PX if v.min() < lv < v.max()]


def uncertainty_grid(camera: CameraModel, *, cells: tuple[int, int] = (64, 48),
                     distance_m: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x (cols,), y (rows,) and the projection uncertainty (rows, cols) on a grid over the image, pixels."""
    x, y = cell_centres(camera.image_size, cells)
    gx, gy = np.meshgrid(x, y)
    sigma = projection_uncertainty(camera, np.column_stack([gx.ravel(), gy.ravel()]), distance_m=distance_m)
    return x, y, sigma.reshape(len(y), len(x))


def _map_axes(fig: Figure, size: ImageSize, x, y, values, *, label: str, cmap: str = "viridis"):
    ax = fig.add_subplot()
    edges_x = (-0.5, size.width - 0.5)
    edges_y = (size.height - 0.5, -0.5)
    finite = values[np.isfinite(values)]
    vmax = float(np.percentile(finite, 99)) if finite.size else 1.0
    im = ax.imshow(values, origin="upper", extent=(*edges_x, *edges_y), cmap=cmap, vmin=0.0, vmax=max(vmax, 1e-6),
                   interpolation="bilinear", aspect="equal")
    fig.colorbar(im, ax=ax, label=label, shrink=0.85)
    levels = contour_levels(values)
    if levels and min(values.shape) >= 2:
        cs = ax.contour(x, y, np.where(np.isfinite(values), values, np.nanmax(finite) if finite.size else 0.0),
                        levels=levels, colors="white", linewidths=0.9)
        ax.clabel(cs, fmt=lambda v: f"{v:g} px", fontsize=8)
    ax.set_xlim(*edges_x)
    ax.set_ylim(*edges_y)
    ax.set_xlabel("x (px)")
    ax.set_ylabel("y (px)")
    return ax


def plot_uncertainty_map(obj: CameraLike | UncertaintyMap, *, cells: tuple[int, int] = (64, 48),
                         distance_m: float | None = None, figures: UncertaintyMap | None = None) -> bytes:
    """The projection uncertainty over the image (colour, with labelled contours), and where the corners were.

    Parameters
    ----------
    obj : MonoCalibration, CameraModel or UncertaintyMap
        A camera with its covariance is mapped on ``cells``; a stored map is drawn as it is.
    cells : (int, int)
    distance_m : float, optional
        Distance of the world points, metres (default: at infinity).
    figures : UncertaintyMap, optional
        The map whose figures the title gives (default: the calibration's own, else one made here):
        the numbers its file and its verdict give.

    Raises
    ------
    InputError
        For a camera without its calibration's covariance.
    """
    calib = None
    if isinstance(obj, UncertaintyMap):
        umap = obj
        size = obj.image_size
        x, y = obj.cell_centres_px()
        values = obj.sigma_px
    else:
        try:
            setup = camera_setup(obj)
        except InputError:
            raise InputError(f"an uncertainty map figure: expected a calibration, a camera or a map, got "
                             f"{type(obj).__name__}") from None
        calib, camera = setup.calibration, setup.camera
        size = camera.image_size
        x, y, values = uncertainty_grid(camera, cells=cells, distance_m=distance_m)
        # the figures are the calibration's own (computed once, as its file and verdict give them)
        umap = figures if figures is not None else calib.uncertainty if calib is not None and \
            calib.uncertainty is not None and calib.uncertainty.distance_m == distance_m else \
            uncertainty_map(camera, distance_m=distance_m)
    fig = _figure(size)
    ax = _map_axes(fig, size, x, y, values, label="projection σ (px, worst direction)")
    if calib is not None:
        pts = [v.corners_px[v.inlier] if v.inlier is not None else v.corners_px for v in calib.views
               if v.used and v.corners_px is not None]
        if pts:
            p = np.concatenate(pts)
            ax.plot(p[:, 0], p[:, 1], ".", ms=1.2, color="#ff8080", alpha=0.5)
    if umap.region is not None:
        r = umap.region
        ax.plot([r.x0, r.x1, r.x1, r.x0, r.x0], [r.y0, r.y0, r.y1, r.y1, r.y0], "--", color="white", lw=1.0)
    ax.plot(*umap.worst_at_px, "x", color="red", ms=7, mew=1.5)
    ax.set_title(uncertainty_title(umap), fontsize=9)
    return figure_png(fig)


def uncertainty_title(umap: UncertaintyMap) -> str:
    """The figure's title: the map's own figures (the ones the file, the text and the verdict give)."""
    where = "at infinity" if umap.distance_m is None else f"at {umap.distance_m:g} m"
    region = "" if umap.region is None else f" in {umap.region.text()}"
    if not np.isfinite(umap.worst_px):
        return f"projection uncertainty {where}{region}: the model maps no ray there"
    outside = (f"; no ray in {100 * umap.outside_fraction:.1f} % ({umap.outside_where})"
               if umap.outside_fraction > 0 else "")
    return (f"projection uncertainty {where}{region}: median {umap.median_px:.2f} px, 95 % under "
            f"{umap.p95_px:.2f} px, worst {umap.worst_px:.2f} px at {umap.worst_where}{outside}")


def plot_diff_map(diff: CalibrationDiff) -> bytes:
    """The difference of two calibrations over the image (colour, contours), with the line where it
    reaches the noise limit when both carry their uncertainty."""
    if not isinstance(diff, CalibrationDiff):
        raise InputError(f"a difference map figure: expected a CalibrationDiff, got {type(diff).__name__}")
    size = diff.image_size
    fig = _figure(size)
    ax = _map_axes(fig, size, diff.grid_x_px, diff.grid_y_px, diff.difference_px,
                   label="projection difference (px)", cmap="magma")
    if diff.ratio is not None and np.nanmax(diff.ratio) > WITHIN_NOISE_RATIO > np.nanmin(diff.ratio):
        r = np.where(np.isfinite(diff.ratio), diff.ratio, 0.0)
        ax.contour(diff.grid_x_px, diff.grid_y_px, r, levels=[WITHIN_NOISE_RATIO], colors="#40c0ff",
                   linewidths=1.5, linestyles="--")
    verdict = {True: "within noise", False: "beyond noise", None: "noise unknown"}[diff.within_noise]
    ax.set_title(f"difference: median {diff.median_px:.2f} px, worst {diff.worst_px:.2f} px ({verdict}); dashed: "
                 f"{WITHIN_NOISE_RATIO:.2f} combined σ", fontsize=9)
    return figure_png(fig)
