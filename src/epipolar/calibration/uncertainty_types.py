"""Value types of projection uncertainty and calibration differencing: the coarse map a camera
file carries, the way the boards' motion is averaged, and the difference of two calibrations.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from epipolar.core.camera import ImageSize
from epipolar.core.errors import InputError

__all__ = ["DEFAULT_CELLS", "CalibrationDiff", "FrameMethod", "UncertaintyMap", "cell_centres"]

#: Cells of the coarse uncertainty map stored in camera and rig files (columns, rows).
DEFAULT_CELLS = (16, 12)


class FrameMethod(enum.StrEnum):
    """How the boards' estimated poses fix the frame in which a world point stays put.

    ``mean-frames`` (the default): the plain mean of the boards' pose errors, as mrcal 2.x
    averages the world point over the board frames (its "mean-pcam" method); on the same
    corners our maps and mrcal 2.2's agree to the 3-4 % by which the two noise estimates
    differ. ``cross-reprojection``: the rigid motion of the whole set of boards that best
    explains the boards' own pose errors, each board weighed by what its corners say about
    its pose (mrcal's cross-reprojection idea, announced for mrcal 3.0, in its linear form);
    it gives about half the uncertainty near the image centre, where far, loosely posed
    boards no longer count as much as near ones.
    """

    MEAN_FRAMES = "mean-frames"
    CROSS_REPROJECTION = "cross-reprojection"


@dataclass(frozen=True, kw_only=True)
class UncertaintyMap:
    """Projection uncertainty over the image on a coarse grid of cells.

    Attributes
    ----------
    image_size : ImageSize
    sigma_px : (rows, cols) ndarray
        Worst-direction standard deviation of the projection at each cell's centre, pixels
        (NaN where the lens does not see).
    distance_m : float or None
        Distance of the world points, metres; None for points at infinity.
    median_px, p95_px, worst_px : float
        Median, 95th percentile and largest cell over the image.
    worst_at_px : (2,) ndarray
        Centre of the worst cell, pixels.
    centre_px : float
        The uncertainty at the centre of the image.
    """

    image_size: ImageSize
    sigma_px: np.ndarray = field(repr=False)
    distance_m: float | None
    median_px: float
    p95_px: float
    worst_px: float
    worst_at_px: np.ndarray = field(repr=False)
    centre_px: float

    def __post_init__(self) -> None:
        s = np.asarray(self.sigma_px, dtype=np.float64)
        if s.ndim != 2 or min(s.shape) < 1:
            raise InputError(f"UncertaintyMap.sigma_px: expected a (rows, cols) array, got shape {s.shape}")
        object.__setattr__(self, "sigma_px", s)
        object.__setattr__(self, "worst_at_px", np.asarray(self.worst_at_px, dtype=np.float64).reshape(2))

    @property
    def cells(self) -> tuple[int, int]:
        """(columns, rows)."""
        return (self.sigma_px.shape[1], self.sigma_px.shape[0])

    def cell_centres_px(self) -> tuple[np.ndarray, np.ndarray]:
        """x of the columns' centres (cols,) and y of the rows' centres (rows,), pixels."""
        return cell_centres(self.image_size, self.cells)

    def fraction_below(self, limit_px: float) -> float:
        """Share of the image (cells) whose uncertainty is at most ``limit_px`` (NaN cells count as above)."""
        s = self.sigma_px
        return float(np.mean(np.where(np.isfinite(s), s <= limit_px, False)))


def cell_centres(size: ImageSize, cells: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    cols, rows = cells
    x = (np.arange(cols) + 0.5) * size.width / cols - 0.5
    y = (np.arange(rows) + 0.5) * size.height / rows - 0.5
    return x, y


@dataclass(frozen=True, kw_only=True)
class CalibrationDiff:
    """The projection difference between two calibrations of one camera, after fitting the
    motion between their frames, and whether it lies within their combined uncertainty.

    Attributes
    ----------
    image_size : ImageSize
    distance_m : float or None
        Distance of the world points compared, metres (None: at infinity, rotation only).
    grid_x_px, grid_y_px : (cols,) and (rows,) ndarray
        Pixel positions of the grid (in the first camera's image).
    difference_px : (rows, cols) ndarray
        |q_B - q_A| at each grid point after the fit, pixels (NaN where either lens does not see).
    combined_sigma_px : (rows, cols) ndarray or None
        Worst-direction standard deviation of the difference that the two calibrations' noise
        leaves after the same motion fit; None when either camera carries no calibration record.
    ratio : (rows, cols) ndarray or None
        Mahalanobis length of the difference under that covariance, per grid point.
    median_px, p95_px, worst_px : float
        Of ``difference_px`` over the grid.
    worst_at_px : (2,) ndarray
    within_noise : bool or None
        Whether the difference is explained by the two calibrations' noise (None without
        uncertainties).
    p95_ratio : float or None
        95th percentile of ``ratio`` over the grid, the figure ``within_noise`` rests on.
    rotation_deg : float
        Angle of the fitted rotation between the two camera frames.
    translation_m : float
        Length of the fitted translation (0 at infinity).
    fit_radius_px : float or None
        Radius around the image centre the motion was fitted in (None: the whole image,
        weighed by the uncertainty).
    message : str
        The finding in plain words.
    """

    image_size: ImageSize
    distance_m: float | None
    grid_x_px: np.ndarray = field(repr=False)
    grid_y_px: np.ndarray = field(repr=False)
    difference_px: np.ndarray = field(repr=False)
    combined_sigma_px: np.ndarray | None = field(repr=False)
    ratio: np.ndarray | None = field(repr=False)
    median_px: float
    p95_px: float
    worst_px: float
    worst_at_px: np.ndarray = field(repr=False)
    within_noise: bool | None
    p95_ratio: float | None
    rotation_deg: float
    translation_m: float
    fit_radius_px: float | None
    message: str
