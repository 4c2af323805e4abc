"""One camera's calibration: its options, the thresholds behind its verdict, and the result with
per-view outcomes, standard deviations and reasons.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from epipolar.calibration.uncertainty_types import UncertaintyMap, UseRegion, checked_use
from epipolar.core.camera import CameraModel, ImageCircle, LensModel
from epipolar.core.checks import check_int
from epipolar.core.errors import InputError
from epipolar.core.geometry import Pose
from epipolar.core.quality import Reason, Verdict
from epipolar.targets.board import Board
from epipolar.targets.points3d import PointTarget

__all__ = ["CalibrationOptions", "MonoCalibration", "SimplerModel", "VerdictThresholds", "ViewResult"]


@dataclass(frozen=True, kw_only=True)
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
    board_continues : bool
        The detector saw the chessboard go on beyond the corners found: the board given is
        smaller than the one in the image.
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
    board_continues: bool = False


@dataclass(frozen=True, kw_only=True)
class SimplerModel:
    """The nested simpler lens model fitted to the same corners: what a richer model is weighed against.

    Attributes
    ----------
    camera : CameraModel
        The simpler model's solution, carrying its projection covariance.
    label : str
        Its name in words (``"5-parameter"``, ``"4-parameter (k3 held at 0)"``).
    how : str
        How to ask for it (``"--model standard"``, ``"--fix-k3"``).
    terms : str
        What the richer model adds, with its verb (``"k3 term is"``).
    holdout_rms_px : float
        Its held-out RMS on the same folds; NaN when not measured (it is measured only where
        the richer model costs precision).
    evidence : str
        The richer model's coefficients that trade, in words.
    """

    camera: CameraModel
    label: str
    how: str
    terms: str
    holdout_rms_px: float
    evidence: str


@dataclass(frozen=True, kw_only=True)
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
        Fraction of the cells of a 10x10 grid over the image that corners of the used views reached.
    tilt_spread_deg : float
        Spread of the board tilt angles over the used views.
    verdict : Verdict
    reasons : tuple of Reason
    std_method : str
        How ``K_std``/``dist_std`` were obtained (``"formal"``, ``"jackknife"``, or ``"max(formal, jackknife)"``;
        views of one board pose count once in both). ``"undetermined (N board poses)"`` when the
        views show fewer than ``min_distinct_poses`` poses: then the free parameters' std is inf.
    uncertainty : UncertaintyMap or None
        Projection uncertainty over the image (16x12 cells) with the figures of the use region
        at the working distance (median, 95th percentile, worst with the exact corners, the share
        outside the model's field; ``calibration.uncertainty``), None when unknown (also when the
        views show fewer than ``min_distinct_poses`` board poses).
    simpler_model : SimplerModel or None
        The nested simpler model on the same corners (``model-too-rich`` weighs the two over
        the use region); None for the simplest models, and when not recorded (files).
    """

    camera: CameraModel
    board: Board | PointTarget  # a 3-D object's points for calibrate_object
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
    uncertainty: UncertaintyMap | None = None
    simpler_model: SimplerModel | None = field(default=None, repr=False, compare=False)

    @property
    def used_views(self) -> tuple[ViewResult, ...]:
        return tuple(v for v in self.views if v.used)

    @property
    def n_used(self) -> int:
        return sum(v.used for v in self.views)


@dataclass(frozen=True, kw_only=True)
class VerdictThresholds:
    """The numbers behind the verdict words (pixels, degrees, fractions).

    ``rms_good_px`` / ``rms_usable_px``: fit RMS limits for good and usable (raise them for
    4K images, where the same angular error spans more pixels). ``recommended_views``: fewer
    is a warning. ``min_tilt_deg``: 90th-percentile board tilt below which the set is called
    frontoparallel. ``holdout_ratio``: held-out RMS over fit RMS above which the model is
    over-fitted (a warning; a problem beyond ``holdout_ratio_poor``), provided the held-out
    RMS exceeds the fit by ``holdout_min_excess_px`` at least. ``max_focal_rel_std``: relative
    std of fx above which the focal length is called undetermined (a warning; a problem beyond
    ``focal_poor_factor`` times it). ``blur_limit_px``: edge width (10–90 % rise) above which a
    view is called blurred. ``corner_region``: size of each image-corner region, as a fraction
    of width and height, that should hold corners.

    Residuals that grow towards the edge (a model too weak for the lens): corners are split by
    their radius relative to the farthest corner reached, inside ``edge_inner_radius`` and
    beyond ``edge_outer_radius``, each side needing ``edge_min_corners``; the residual RMS
    outside is above ``edge_rms_ratio`` times the inside and above ``edge_rms_min_px``, or the
    mean radial residual outside has a t statistic above ``edge_radial_t`` and exceeds
    ``edge_radial_min_px``. After outlier rejection: at least ``edge_outliers_min`` corners
    dropped, ``edge_outliers_share`` of them outside, at ``edge_outlier_rate_ratio`` times the
    inside rate. Or residuals shared by neighbouring corners above ``smooth_min_px`` and above
    the corner noise.

    Projection uncertainty (``calibration.uncertainty``, over the use region at the working
    distance): a corner of the region whose exact corner pixel (or, where the model maps no ray
    to it, the worst cell beside it) is above ``projection_warn_px`` and above
    ``projection_corner_ratio`` times the centre's is a warning (the model is extrapolated there; the figure also backs the
    uncovered-corner finding); a median over the image above ``projection_poor_px`` is a
    problem (15 stereo-style views of a small board at 1 m, 0.15 px noise, 1280x960, give a
    median of 0.8-1.0 px at infinity; sets of 4-6 views, 1.1-3.3 px at 640x480). A set of 20
    well spread views with 0.15 px corner noise (640x480) gives about 0.17 px at the centre
    and 0.6 px at the corner cells (3.8x), 2-4x at the exact corner pixels for the standard
    model and 2-10x for the rational ones on partly visible boards; one whose boards never
    reached a corner gives 10-25x there.

    The projection over the use region (``calibration.grading``): a share of the region above
    ``outside_poor_fraction`` where the lens model maps no ray is a problem, above
    ``outside_warn_fraction`` a warning, any share at all a note (a seam a pixel or two wide
    where a fitted rational numerator and denominator nearly cancel); a 95th percentile above
    ``projection_p95_poor_px`` is a problem (one twentieth of the region is then off by several
    pixels at one sigma: nothing measured there holds). The worst figure, which the corner
    warning weighs against the centre, includes the region's four exact corners.

    A richer lens model than the views determine (``model-too-rich``, a warning): its nested
    simpler model predicts views left out of the fit within ``richer_model_gain`` (a
    fraction) of its held-out RMS, while the richer one's worst projection uncertainty over
    the region is above ``richer_model_factor`` times the simpler one's.

    Smeared views (motion blur, rolling-shutter-like smear bias corners along the motion): a
    used view is smeared when its edge width is above ``blur_limit_px`` or its residuals are
    stretched along one direction (square root of the ratio of the eigenvalues of their 2x2
    scatter above ``smear_ratio``, over at least ``smear_min_corners`` corners). At least
    ``smear_min_views`` smeared views making more than ``smear_share_poor`` of the views is a
    problem: nothing in the set can check their bias. With fewer, when at least
    ``smear_check_min_views`` clean views remain, the calibration is repeated on them alone; an
    intrinsic that moves by more than ``smear_shift_sigma`` of the clean solution's std is a
    problem, and the reported std covers the shift.
    Pose diversity: two views whose common corners lie within ``same_pose_px`` (RMS) show
    one board pose (copies of one JPEG differ by 0.01 px, two shots of a board on a tripod by
    0.3 px, the closest distinct views of the real sets by 12 px); fewer than
    ``min_distinct_poses`` poses is a problem (Zhang's method needs three).
    """

    rms_good_px: float = 0.5
    rms_usable_px: float = 1.0
    recommended_views: int = 10
    min_tilt_deg: float = 15.0
    holdout_ratio: float = 1.5
    max_focal_rel_std: float = 0.01
    blur_limit_px: float = 4.0
    corner_region: float = 0.2
    holdout_ratio_poor: float = 3.0
    holdout_min_excess_px: float = 0.05
    focal_poor_factor: float = 5.0
    edge_inner_radius: float = 0.5
    edge_outer_radius: float = 0.75
    edge_min_corners: int = 20
    edge_rms_ratio: float = 2.0
    edge_rms_min_px: float = 0.3
    edge_radial_t: float = 6.0
    edge_radial_min_px: float = 0.15
    edge_outliers_min: int = 10
    edge_outliers_share: float = 0.8
    edge_outlier_rate_ratio: float = 5.0
    smooth_min_px: float = 0.2
    projection_warn_px: float = 0.5
    projection_poor_px: float = 2.0
    projection_corner_ratio: float = 5.0
    projection_p95_poor_px: float = 5.0
    outside_warn_fraction: float = 0.005
    outside_poor_fraction: float = 0.05
    richer_model_factor: float = 2.0
    richer_model_gain: float = 0.02
    smear_ratio: float = 2.0
    smear_min_corners: int = 20
    smear_min_views: int = 3
    smear_share_poor: float = 0.5
    smear_check_min_views: int = 6
    smear_shift_sigma: float = 3.0
    same_pose_px: float = 1.0
    min_distinct_poses: int = 3


@dataclass(frozen=True, kw_only=True)
class CalibrationOptions:
    """How to calibrate one camera.

    Attributes
    ----------
    model : LensModel
    holdout_folds : int
        k of the k-fold cross-validation (k = number of views when there are fewer).
    corner_outlier_sigma : float
        A corner whose residual exceeds this many robust sigmas is dropped.
    view_outlier_factor : float
        A view whose RMS exceeds this multiple of the median view RMS is dropped.
    fix_aspect_ratio, fix_principal_point, zero_tangent_dist, fix_k3 : bool
        OpenCV's constraints, in words. ``fix_aspect_ratio`` keeps fx/fy at 1 (OpenCV's
        default ratio when no guess is given); the fisheye model cannot fix it, and has no
        tangential terms for ``zero_tangent_dist`` to fix. ``fix_k3`` keeps the radial
        ``k3`` at 0 (``CALIB_FIX_K3``, Bouguet's toolbox default, what Kalibr's ``radtan``
        holds); pinhole models only.
    thresholds : VerdictThresholds
    use_region : UseRegion or None
        The part of the image the camera will be used in: the verdict judges the projection
        uncertainty there (``--use-region``); None: the whole image.
    distance_m : float or None
        The working distance the projection uncertainty is judged at, metres (``--distance``);
        None: at infinity (the rotation part only, the largest for most uses).
    fisheye_terms : int
        The fisheye model's Kannala-Brandt terms fitted, 1 to 4 (k1..k4); the rest are held at 0
        (``cv2.fisheye.CALIB_FIX_K4`` and the like). Fewer terms extrapolate more tamely beyond the
        views: on the fisheye set the 4-term fit folds at 90.8° (338 px) inside a lens circle of
        389 px, the 3-term fit at 113° (403 px), at the same held-out error.
    image_circle : ImageCircle or None
        The disc the lens lights, when known beforehand (a simulation's truth); None: measured
        from the detections' thumbnails (a circular fisheye's dark outside), or none.

    Raises
    ------
    InputError
        On an unknown model, fewer than 2 folds, non-positive outlier factors, or
        ``fix_aspect_ratio`` or ``fix_k3`` with the fisheye model, a bad region or distance.
    """

    model: LensModel = LensModel.STANDARD
    holdout_folds: int = 10
    corner_outlier_sigma: float = 5.0
    view_outlier_factor: float = 3.0
    fix_aspect_ratio: bool = False
    fix_principal_point: bool = False
    zero_tangent_dist: bool = False
    fix_k3: bool = False
    fisheye_terms: int = 4
    thresholds: VerdictThresholds = field(default_factory=VerdictThresholds)
    use_region: UseRegion | None = None
    distance_m: float | None = None
    image_circle: ImageCircle | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "distance_m", checked_use(self.use_region, self.distance_m))
        if self.image_circle is not None and not isinstance(self.image_circle, ImageCircle):
            raise InputError(f"image_circle: expected an ImageCircle or None, got {type(self.image_circle).__name__}")
        model = self.model if isinstance(self.model, LensModel) else LensModel.parse(self.model)
        object.__setattr__(self, "model", model)
        check_int(self.holdout_folds, "holdout_folds", low=2)
        for name in ("corner_outlier_sigma", "view_outlier_factor"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InputError(f"{name}: expected a positive number, got {value!r}")
        if self.fix_aspect_ratio and model is LensModel.FISHEYE:
            raise InputError("fix_aspect_ratio: the fisheye model (cv2.fisheye) cannot fix the aspect ratio; "
                             "leave it free or use a pinhole model")
        check_int(self.fisheye_terms, "fisheye_terms", low=1, high=4)
        if self.fisheye_terms != 4 and model is not LensModel.FISHEYE:
            raise InputError(f"the number of Kannala-Brandt terms (fisheye_terms) goes with the fisheye model; the "
                             f"{model} model has none (use fix_k3 for its radial k3)")
        if self.fix_k3 and model is LensModel.FISHEYE:
            raise InputError("fix_k3: the fisheye model's k1..k4 are Kannala-Brandt terms, not the radial k3 of "
                             "the pinhole models; leave fix_k3 out, or use a pinhole model")
