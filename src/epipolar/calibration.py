"""Single-camera calibration: result types (the solver follows in this module)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .board import Board
from .camera import CameraModel
from .geometry import Pose
from .quality import Reason, Verdict


@dataclass(frozen=True)
class ViewResult:
    """What happened to one input image in a calibration.

    Attributes
    ----------
    name : str
        The image's path as given.
    used : bool
        Whether the view took part in the final solve.
    reason : str or None
        Why it was not used (not found, dropped as an outlier, ...), or a note.
    rms_px : float or None
        Reprojection RMS of this view's corners under the final model.
    n_corners : int
        Corners detected; ``n_outliers`` of them were dropped.
    cam_from_board : Pose or None
        The board's pose (metres) when the view was used.
    tilt_deg : float or None
        Angle between board normal and optical axis.
    detector : str or None
        Which detector found the board.
    sharpness_px : float or None
        Edge width of the board's edges (10-90 % rise), pixels: large means blurred.
    corners_px : (N, 2) ndarray or None
        The detected corners; ``ids`` gives each one's board point index.
    ids : (N,) ndarray or None
    residuals_px : (N, 2) ndarray or None
        Detected minus reprojected, for used views.
    inlier : (N,) bool ndarray or None
        False for corners dropped as outliers.
    """

    name: str
    used: bool
    reason: str | None = None
    rms_px: float | None = None
    n_corners: int = 0
    n_outliers: int = 0
    cam_from_board: Pose | None = None
    tilt_deg: float | None = None
    detector: str | None = None
    sharpness_px: float | None = None
    corners_px: np.ndarray | None = field(default=None, repr=False)
    ids: np.ndarray | None = field(default=None, repr=False)
    residuals_px: np.ndarray | None = field(default=None, repr=False)
    inlier: np.ndarray | None = field(default=None, repr=False)


@dataclass(frozen=True)
class MonoCalibration:
    """A calibrated camera with the evidence for trusting it.

    Attributes
    ----------
    camera : CameraModel
    board : Board
    K_std : (3, 3) ndarray
        One standard deviation of each entry of ``K`` (0 where fixed).
    dist_std : (n,) ndarray
        One standard deviation of each distortion coefficient (0 where fixed).
    rms_px : float
        Reprojection RMS over the corners used.
    holdout_rms_px : float or None
        RMS on views held out of the fit (k-fold), None when too few views.
    views : tuple of ViewResult
        Every input image, used or not.
    coverage : float
        Fraction of the image (cells of a 8x6 grid ... see ``calibrate_camera``) that corners reached.
    tilt_spread_deg : float
        Spread of the board tilt angles over the used views.
    verdict : Verdict
    reasons : tuple of Reason
    std_method : str
        How ``K_std``/``dist_std`` were obtained (``"formal"``, ``"jackknife"``, or ``"max(formal, jackknife)"``).
    """

    camera: CameraModel
    board: Board
    K_std: np.ndarray
    dist_std: np.ndarray
    rms_px: float
    holdout_rms_px: float | None
    views: tuple[ViewResult, ...]
    coverage: float
    tilt_spread_deg: float
    verdict: Verdict
    reasons: tuple[Reason, ...]
    std_method: str = "formal"

    @property
    def used_views(self) -> tuple[ViewResult, ...]:
        return tuple(v for v in self.views if v.used)

    @property
    def n_used(self) -> int:
        return sum(v.used for v in self.views)
