"""Value types of projection uncertainty and calibration differencing: the coarse map a camera
file carries, the way the boards' motion is averaged, and the difference of two calibrations.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from epipolar.core.camera import ImageCircle, ImageSize
from epipolar.core.checks import check_real
from epipolar.core.errors import InputError

__all__ = ["CORNER_NAMES", "DEFAULT_CELLS", "CalibrationDiff", "FrameMethod", "UncertaintyMap", "UseRegion",
           "cell_centres", "checked_use"]

#: Cells of the coarse uncertainty map stored in camera and rig files (columns, rows).
DEFAULT_CELLS = (16, 12)

#: The four corners of an image or a use region, in the order the figures keep them.
CORNER_NAMES = ("top-left", "top-right", "bottom-left", "bottom-right")


@dataclass(frozen=True)
class UseRegion:
    """The part of the image a camera will be used in: a rectangle of pixel centres, inclusive.

    ``UseRegion(0, 0, W - 1, H - 1)`` is the whole image (:meth:`whole`). The grade of a
    calibration looks at the projection uncertainty there, its four exact corners included.

    Attributes
    ----------
    x0, y0, x1, y1 : float
        Pixel coordinates of the top-left and the bottom-right pixel of the region.
    """

    x0: float
    y0: float
    x1: float
    y1: float

    def __post_init__(self) -> None:
        values = [float(v) for v in (self.x0, self.y0, self.x1, self.y1)]
        if not all(np.isfinite(values)) or not (values[0] < values[2] and values[1] < values[3]):
            raise InputError(f"use region: expected X0,Y0,X1,Y1 with X0 < X1 and Y0 < Y1, got {values}")
        for name, v in zip(("x0", "y0", "x1", "y1"), values):
            object.__setattr__(self, name, v)

    @classmethod
    def whole(cls, size: ImageSize) -> UseRegion:
        return cls(0.0, 0.0, size.width - 1.0, size.height - 1.0)

    @classmethod
    def parse(cls, text: str) -> UseRegion:
        """From ``"X0,Y0,X1,Y1"`` (pixels), e.g. ``"160,120,1119,839"``."""
        parts = str(text).replace(" ", "").split(",")
        try:
            values = [float(v) for v in parts]
        except ValueError:
            values = []
        if len(values) != 4:
            raise InputError(f"use region: expected X0,Y0,X1,Y1 in pixels (the top-left and bottom-right pixels), "
                             f"got {text!r}")
        return cls(*values)

    def check_inside(self, size: ImageSize, what: str = "use region") -> UseRegion:
        """This region, when it lies within an image of ``size``; else InputError naming both."""
        if self.x0 < 0 or self.y0 < 0 or self.x1 > size.width - 1 or self.y1 > size.height - 1:
            raise InputError(f"{what} {self.text()} reaches outside the {size} image (pixels 0,0 to "
                             f"{size.width - 1},{size.height - 1})")
        return self

    def is_whole(self, size: ImageSize) -> bool:
        return self == UseRegion.whole(size)

    @property
    def corners_px(self) -> np.ndarray:
        """(4, 2) the region's corner pixels in :data:`CORNER_NAMES` order."""
        return np.array([[self.x0, self.y0], [self.x1, self.y0], [self.x0, self.y1], [self.x1, self.y1]])

    @property
    def centre_px(self) -> np.ndarray:
        return np.array([(self.x0 + self.x1) / 2, (self.y0 + self.y1) / 2])

    def grid(self, cells: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """x (cols,) and y (rows,) of the centres of ``cells`` over the region (its pixels' full extent)."""
        cols, rows = cells
        w, h = self.x1 - self.x0 + 1, self.y1 - self.y0 + 1
        return ((np.arange(cols) + 0.5) * w / cols + self.x0 - 0.5, (np.arange(rows) + 0.5) * h / rows + self.y0 - 0.5)

    def text(self) -> str:
        return ",".join(f"{v:g}" for v in (self.x0, self.y0, self.x1, self.y1))

    def to_list(self) -> list[float]:
        return [self.x0, self.y0, self.x1, self.y1]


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
    """Projection uncertainty over the image on a coarse grid of cells, and its figures, computed once.

    The figures are those of the use region (the whole image unless ``region`` says
    otherwise): every figure a verdict, a report, a plot title or a JSON summary shows is
    read from here, so one thing has one number.

    Attributes
    ----------
    image_size : ImageSize
    sigma_px : (rows, cols) ndarray
        Worst-direction standard deviation of the projection at each cell's centre, pixels
        (NaN where the model maps no ray to the pixel: outside the model's field).
    distance_m : float or None
        Distance of the world points, metres; None for points at infinity.
    median_px, p95_px : float
        Median and 95th percentile over the region's cells (where the model maps rays).
    worst_px : float
        The largest uncertainty over the region: its cells and its four exact corners.
    worst_at_px : (2,) ndarray
        Where that is, pixels (a cell's centre or a corner pixel).
    centre_px : float
        The uncertainty at the centre of the region (the image's by default).
    region : UseRegion or None
        The use region the figures cover; None: the whole image.
    corner_sigma_px : (4,) ndarray
        The uncertainty at the region's four exact corner pixels (:data:`CORNER_NAMES` order),
        NaN where the model maps no ray there.
    outside_fraction : float
        Share of the region where the model maps no ray to the pixel (the lens model folds
        over, or its field ends), sampled on a grid four times finer than the cells.
    outside_where : str
        Where that share lies, in words ("the top-left and bottom-left corners"); empty when none.
    image_circle : ImageCircle or None
        The camera's image circle (a circular fisheye): cells and corners outside it are NaN
        and in no figure, and ``outside_fraction`` is a share of the part of the region it lights.
    dark_fraction : float
        Share of the region outside the image circle (0 without one).
    """

    image_size: ImageSize
    sigma_px: np.ndarray = field(repr=False)
    distance_m: float | None
    median_px: float
    p95_px: float
    worst_px: float
    worst_at_px: np.ndarray = field(repr=False)
    centre_px: float
    region: UseRegion | None = None
    corner_sigma_px: np.ndarray = field(default_factory=lambda: np.full(4, np.nan), repr=False)
    outside_fraction: float = 0.0
    outside_where: str = ""
    image_circle: ImageCircle | None = None
    dark_fraction: float = 0.0

    def __post_init__(self) -> None:
        s = np.asarray(self.sigma_px, dtype=np.float64)
        if s.ndim != 2 or min(s.shape) < 1:
            raise InputError(f"UncertaintyMap.sigma_px: expected a (rows, cols) array, got shape {s.shape}")
        object.__setattr__(self, "sigma_px", s)
        object.__setattr__(self, "worst_at_px", np.asarray(self.worst_at_px, dtype=np.float64).reshape(2))
        object.__setattr__(self, "corner_sigma_px", np.asarray(self.corner_sigma_px, dtype=np.float64).reshape(4))
        if self.image_circle is not None and not isinstance(self.image_circle, ImageCircle):
            raise InputError(f"UncertaintyMap.image_circle: expected an ImageCircle or None, got "
                             f"{type(self.image_circle).__name__}")
        if not 0.0 <= float(self.dark_fraction) <= 1.0:
            raise InputError(f"UncertaintyMap.dark_fraction: expected a share from 0 to 1, got {self.dark_fraction!r}")
        if not 0.0 <= float(self.outside_fraction) <= 1.0:
            raise InputError(f"UncertaintyMap.outside_fraction: expected a share from 0 to 1, got "
                             f"{self.outside_fraction!r}")

    @property
    def graded_region(self) -> UseRegion:
        """The region the figures cover (the whole image when ``region`` is None)."""
        return self.region if self.region is not None else UseRegion.whole(self.image_size)

    @property
    def worst_where(self) -> str:
        """Where the worst figure lies, in words: a corner of the region, or a pixel."""
        region = self.graded_region
        for name, corner in zip(CORNER_NAMES, region.corners_px):
            if np.allclose(self.worst_at_px, corner):
                return f"the {name} corner"
        at = f"({self.worst_at_px[0]:.0f}, {self.worst_at_px[1]:.0f}) px"
        u = (self.worst_at_px[0] - region.x0) / max(region.x1 - region.x0, 1e-9)
        v = (self.worst_at_px[1] - region.y0) / max(region.y1 - region.y0, 1e-9)
        if (u < 0.2 or u > 0.8) and (v < 0.2 or v > 0.8):
            return f"{at}, near the {'top' if v < 0.5 else 'bottom'}-{'left' if u < 0.5 else 'right'} corner"
        return at

    @property
    def cells(self) -> tuple[int, int]:
        """(columns, rows)."""
        return (self.sigma_px.shape[1], self.sigma_px.shape[0])

    def cell_centres_px(self) -> tuple[np.ndarray, np.ndarray]:
        """x of the columns' centres (cols,) and y of the rows' centres (rows,), pixels."""
        return cell_centres(self.image_size, self.cells)

    def lit_cells(self) -> np.ndarray:
        """(rows, cols) bool: the cells whose centre the lens lights (all of them without an image circle)."""
        if self.image_circle is None:
            return np.ones(self.sigma_px.shape, dtype=bool)
        x, y = self.cell_centres_px()
        gx, gy = np.meshgrid(x, y)
        return self.image_circle.contains(np.column_stack([gx.ravel(), gy.ravel()])).reshape(self.sigma_px.shape)

    def fraction_below(self, limit_px: float) -> float:
        """Share of the image (cells) whose uncertainty is at most ``limit_px`` (NaN cells count as above;
        with an image circle, a share of the cells it lights)."""
        s = self.sigma_px
        lit = self.lit_cells()
        if not lit.any():
            return 0.0
        return float(np.mean(np.where(np.isfinite(s), s <= limit_px, False)[lit]))


def checked_use(use_region: UseRegion | None, distance_m: float | None) -> float | None:
    """Check an options object's use region and working distance; returns the distance as a float (or None).

    Raises
    ------
    InputError
        If ``use_region`` is not a UseRegion, or ``distance_m`` is not a positive number of metres.
    """
    if use_region is not None and not isinstance(use_region, UseRegion):
        raise InputError(f"use_region: expected a UseRegion, got {type(use_region).__name__}")
    return None if distance_m is None else check_real(distance_m, "distance_m", low=0.0, low_open=True)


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
