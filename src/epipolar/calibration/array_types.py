"""A camera array's calibration: its options, the thresholds behind its verdict, and the result
(every camera, its pose ``<camera>_from_<reference>`` with standard deviations, the pairs of cameras
that share views with their errors, the frames, the verdict and its reasons).
"""

from __future__ import annotations

import enum
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from epipolar.calibration.stereo_types import ErrorStats, RigPoseUncertainty
from epipolar.calibration.types import CalibrationOptions, MonoCalibration
from epipolar.core.camera import CameraModel, LensModel
from epipolar.core.checks import check_int, check_real
from epipolar.core.errors import InputError
from epipolar.core.geometry import Pose, relative_pose_jacobian
from epipolar.core.quality import Reason, Verdict
from epipolar.stereo.rig import StereoRig
from epipolar.targets.board import Board

__all__ = [
    "ArrayCalibration", "ArrayCamera", "ArrayFrame", "ArrayOptions", "ArrayPair", "ArraySolver", "ArrayThresholds",
    "check_camera_name", "pose_name",
]

_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,31}$")


def check_camera_name(name, what: str = "camera name") -> str:
    """A camera name: a letter, then letters, digits, ``_`` or ``-`` (at most 32), e.g. ``c1``, ``left``.

    Names become file keys (``c2_from_c1``) and folder names, so nothing else is allowed.

    Raises
    ------
    InputError
        For anything else.
    """
    if not isinstance(name, str) or not _NAME.match(name) or "_from_" in name:
        shown = repr(name) if len(repr(name)) <= 40 else repr(name)[:39] + "…"
        raise InputError(f"{what}: expected a name such as c1 or left (a letter, then letters, digits, _ or -, "
                         f"at most 32, without '_from_'), got {shown}")
    return name


def pose_name(camera: str, reference: str) -> str:
    """``<camera>_from_<reference>``: the pose mapping reference-camera points into ``camera``'s frame."""
    return f"{camera}_from_{reference}"


class ArraySolver(enum.StrEnum):
    """Which solver refines the array jointly.

    ``least-squares``: epipolar's bundle adjustment (SciPy ``least_squares``, sparse
    Jacobian), with each camera's own lens model, partial boards and the formal covariance.
    ``opencv``: OpenCV 5's ``calibrateMultiview`` (pinhole and fisheye models only; its
    frames must show the same board points to every camera that sees them).
    """

    LEAST_SQUARES = "least-squares"
    OPENCV = "opencv"


@dataclass(frozen=True, kw_only=True)
class ArrayThresholds:
    """The numbers behind the array verdict.

    ``rms_good_px``/``rms_usable_px``: RMS of the joint solve, overall and per camera.
    ``camera_rms_ratio``: a camera whose RMS in the joint solve exceeds this multiple of its
    RMS alone fits the array worse than it fits itself (the board moved between the
    exposures, or a camera is not rigid). ``recommended_shared_views``: fewer views shared
    with another camera is a warning; ``min_shared_views`` is what an edge of the view
    graph needs. ``epipolar_good_px``/``epipolar_usable_px``: mean epipolar error of a pair.
    ``pose_spread_ratio``/``pose_spread_ratio_poor``: scatter of a pair's per-view relative
    poses against their formal noise, as for stereo rigs. ``view_fit_ratio``/``view_fit_ratio_poor``:
    the median over views of a view's RMS under the shared board pose against its RMS under a
    pose of its own (about 1.03 for ideal corners: the own pose has 6 more unknowns), above
    which the cameras did not see the same board pose (warning, problem). The information floor
    of a pair, as for stereo rigs: shared corners within ``same_views_px`` of each other are one
    camera's images twice (a problem); a baseline below ``baseline_min_sigma`` of its standard
    deviation, or under ``min_parallax_px`` of disparity at the boards' distance, is no parallax
    (a warning: a panoramic array needs none, but no depth comes from that pair).
    """

    rms_good_px: float = 0.5
    rms_usable_px: float = 1.0
    camera_rms_ratio: float = 1.3
    recommended_shared_views: int = 5
    epipolar_good_px: float = 0.5
    epipolar_usable_px: float = 1.0
    pose_spread_ratio: float = 5.0
    pose_spread_ratio_poor: float = 25.0
    view_fit_ratio: float = 1.3
    view_fit_ratio_poor: float = 2.0
    same_views_px: float = 0.5
    baseline_min_sigma: float = 3.0
    min_parallax_px: float = 1.0

    def __post_init__(self) -> None:
        for name in ("rms_good_px", "rms_usable_px", "camera_rms_ratio", "epipolar_good_px", "epipolar_usable_px",
                     "pose_spread_ratio", "pose_spread_ratio_poor", "view_fit_ratio", "view_fit_ratio_poor",
                     "same_views_px", "baseline_min_sigma", "min_parallax_px"):
            object.__setattr__(self, name, check_real(getattr(self, name), name, low=0.0, low_open=True))
        check_int(self.recommended_shared_views, "recommended_shared_views", low=1)


@dataclass(frozen=True, kw_only=True)
class ArrayOptions:
    """How to calibrate a camera array.

    Attributes
    ----------
    model : LensModel
        Lens model of every camera not named in ``models``.
    models : mapping of str to LensModel
        Per camera lens models, e.g. ``{"c3": "fisheye"}``.
    reference : str or None
        The camera whose frame the poses are given in (default: the first camera).
    mono : CalibrationOptions or None
        Options of each camera's own calibration (its model is replaced by the camera's).
    solver : ArraySolver
    min_shared_views : int
        Views two cameras must share for their relative pose to be estimated from them (an
        edge of the view graph).
    corner_outlier_sigma : float
        After the joint solve, a corner farther than this many robust sigmas is dropped.
    view_outlier_factor : float
        A camera's view whose RMS in the joint solve exceeds this multiple of the median
        view's (and 0.5 px) is dropped and the solve repeats.
    max_dropped_fraction : float
        Never drop more than this fraction of the views in the joint solve.
    jackknife_groups : int
        Groups of frames left out in turn to measure the spread of the poses (0: formal
        standard deviations only).
    thresholds : ArrayThresholds

    Raises
    ------
    InputError
        On a bad name, model or number.
    """

    model: LensModel = LensModel.STANDARD
    models: Mapping[str, LensModel] = field(default_factory=dict)
    reference: str | None = None
    mono: CalibrationOptions | None = None
    solver: ArraySolver = ArraySolver.LEAST_SQUARES
    min_shared_views: int = 2
    corner_outlier_sigma: float = 5.0
    view_outlier_factor: float = 3.0
    max_dropped_fraction: float = 0.2
    jackknife_groups: int = 10
    thresholds: ArrayThresholds = field(default_factory=ArrayThresholds)

    def __post_init__(self) -> None:
        model = self.model if isinstance(self.model, LensModel) else LensModel.parse(self.model)
        object.__setattr__(self, "model", model)
        if not isinstance(self.models, Mapping):
            raise InputError(f"models: expected a mapping of camera names to lens models, got {type(self.models).__name__}")
        models = {}
        for name, m in self.models.items():
            models[check_camera_name(name, "models")] = m if isinstance(m, LensModel) else LensModel.parse(m)
        object.__setattr__(self, "models", dict(models))
        if self.reference is not None:
            check_camera_name(self.reference, "reference")
        try:
            object.__setattr__(self, "solver", ArraySolver(self.solver))
        except ValueError:
            raise InputError(f"solver: expected one of {', '.join(s.value for s in ArraySolver)}, "
                             f"got {self.solver!r}") from None
        check_int(self.min_shared_views, "min_shared_views", low=1)
        check_int(self.jackknife_groups, "jackknife_groups", low=0)
        for name in ("corner_outlier_sigma", "view_outlier_factor"):
            check_real(getattr(self, name), name, low=0.0, low_open=True)
        check_real(self.max_dropped_fraction, "max_dropped_fraction", low=0.0, high=1.0, high_open=True)
        mono = self.mono if self.mono is not None else CalibrationOptions(model=model)
        object.__setattr__(self, "mono", mono)

    @property
    def camera_options(self) -> CalibrationOptions:
        """``mono``, as set by the constructor (never None afterwards)."""
        assert self.mono is not None  # set in __post_init__
        return self.mono

    def model_of(self, camera: str) -> LensModel:
        return self.models.get(camera, self.model)

    def __hash__(self) -> int:  # models is a dict
        return hash((self.model, tuple(sorted(self.models.items())), self.reference, self.solver))


@dataclass(frozen=True, eq=False, kw_only=True)
class ArrayCamera:
    """One camera of a calibrated array.

    Attributes
    ----------
    name : str
    calibration : MonoCalibration
        The camera as the joint solve left it: intrinsics, their standard deviations, RMS,
        and every view (its board pose, residuals) under the joint model. Written to the
        array file as a camera file holds it.
    mono : MonoCalibration or None
        The camera's own calibration that started the joint solve (None when read from a file).
    mono_rms_px : float
        RMS of that calibration alone.
    cam_from_ref : Pose
        ``<name>_from_<reference>``, metres (identity for the reference).
    pose_covariance : (6, 6) ndarray
        Of (rotation applied on the left, radians; translation, metres); zeros for the reference.
    n_views : int
        Frames in which this camera's view took part in the joint solve.
    n_shared_views : int
        Of those, frames another camera saw too.
    """

    name: str
    calibration: MonoCalibration
    mono: MonoCalibration | None
    mono_rms_px: float
    cam_from_ref: Pose
    pose_covariance: np.ndarray = field(repr=False)
    n_views: int = 0
    n_shared_views: int = 0

    @property
    def camera(self) -> CameraModel:
        return self.calibration.camera

    @property
    def rms_px(self) -> float:
        return self.calibration.rms_px

    @property
    def rotation_std_deg(self) -> float:
        """sqrt(trace) of the rotation covariance, degrees: the RMS size of the rotation error."""
        return math.degrees(math.sqrt(max(float(np.trace(self.pose_covariance[:3, :3])), 0.0)))

    @property
    def translation_std_m(self) -> float:
        """sqrt(trace) of the translation covariance, metres: the RMS length of the position error."""
        return math.sqrt(max(float(np.trace(self.pose_covariance[3:, 3:])), 0.0))

    @property
    def R_std_deg(self) -> np.ndarray:
        """(3,) standard deviations of the rotation about x, y, z (reference... camera axes), degrees."""
        return np.degrees(np.sqrt(np.clip(np.diag(self.pose_covariance)[:3], 0, None)))

    @property
    def t_std_m(self) -> np.ndarray:
        """(3,) standard deviations of the translation, metres."""
        return np.sqrt(np.clip(np.diag(self.pose_covariance)[3:], 0, None))


@dataclass(frozen=True, eq=False, kw_only=True)
class ArrayPair:
    """Two cameras of an array that saw the board together.

    Attributes
    ----------
    a, b : str
        Camera names (``a`` before ``b`` in the array's order).
    n_shared_views : int
        Frames both saw (and both used).
    b_from_a : Pose
        From the joint solve, metres.
    baseline_m, baseline_std_m : float
        ``|t_b_from_a|`` and one standard deviation of it.
    rotation_std_deg : float
        RMS size of the relative rotation's error, degrees.
    rms_px : float
        RMS of both cameras' residuals over the shared frames.
    epipolar_error_px : ErrorStats
        Distances of the board points seen by both to their partners' epipolar lines.
    pose_spread_deg, pose_spread_m : float
        RMS scatter of the per-view relative poses (from each shared frame's two PnP poses)
        about the joint solution; NaN with fewer than 2 shared views.
    pose_spread_ratio : float
        That scatter against the per-view formal noise (about 1 for ideal data).
    corner_offset_px : float
        Median distance between a shared corner in the two images (under ``same_views_px``:
        one camera's images given twice); NaN when unknown.
    parallax_px : float
        The disparity the baseline gives at the boards' median distance from ``a``, pixels.
    pose_covariance : (6, 6) ndarray or None
        Of ``b_from_a`` as (rotation applied on the left, radians; translation, metres), from
        both poses' joint covariance (raised to the jackknife's where larger); None when unknown.
    """

    a: str
    b: str
    n_shared_views: int
    b_from_a: Pose
    baseline_m: float
    baseline_std_m: float
    rotation_std_deg: float
    rms_px: float
    epipolar_error_px: ErrorStats
    pose_spread_deg: float = math.nan
    pose_spread_m: float = math.nan
    pose_spread_ratio: float = math.nan
    corner_offset_px: float = math.nan
    parallax_px: float = math.nan
    pose_covariance: np.ndarray | None = field(default=None, repr=False)

    @property
    def name(self) -> str:
        return pose_name(self.b, self.a)


@dataclass(frozen=True, eq=False, kw_only=True)
class ArrayFrame:
    """One moment of the capture: each camera's image and the board's pose.

    Attributes
    ----------
    index : int
    files : dict of str to str
        Each camera's image.
    ref_from_board : Pose or None
        The board in the reference camera's frame (None when no camera used this frame).
    used_by : tuple of str
        The cameras whose view of this frame took part in the joint solve.
    """

    index: int
    files: dict[str, str]
    ref_from_board: Pose | None
    used_by: tuple[str, ...] = ()


@dataclass(frozen=True, eq=False, kw_only=True)
class ArrayCalibration:
    """A calibrated camera array with the evidence for trusting it.

    Attributes
    ----------
    cameras : tuple of ArrayCamera
        In the order given; ``reference`` is one of them.
    reference : str
    board : Board
    frames : tuple of ArrayFrame
    pairs : tuple of ArrayPair
        Every pair of cameras that shares at least one used view.
    rms_px : float
        RMS of the joint solve over every corner of every camera.
    verdict : Verdict
    reasons : tuple of Reason
    std_method : str
        ``formal`` (Gauss–Newton covariance) or ``max(formal, jackknife)`` (the larger of
        it and the delete-a-group jackknife over frames, per camera pose).
    solver : str
        The :class:`ArraySolver` used.
    view_fit_ratio : float
        Median over the views of each view's RMS under the frame's shared board pose against
        its RMS under a pose of its own (PnP with the joint intrinsics): about 1 when the
        cameras saw the board at the same moment, more when it moved between exposures.
    """

    cameras: tuple[ArrayCamera, ...]
    reference: str
    board: Board
    frames: tuple[ArrayFrame, ...]
    pairs: tuple[ArrayPair, ...]
    rms_px: float
    verdict: Verdict
    reasons: tuple[Reason, ...] = ()
    std_method: str = "formal"
    solver: str = ArraySolver.LEAST_SQUARES.value
    view_fit_ratio: float = math.nan

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.cameras]

    def camera(self, name: str) -> ArrayCamera:
        """The camera called ``name``.

        Raises
        ------
        InputError
            If there is none, naming the cameras there are.
        """
        for c in self.cameras:
            if c.name == name:
                return c
        raise InputError(f"camera {name!r}: the array has {', '.join(self.names)}")

    def pose(self, camera: str, of: str | None = None) -> Pose:
        """``<camera>_from_<of>`` (default ``of``: the reference)."""
        cam = self.camera(camera).cam_from_ref
        return cam if of is None else cam @ self.camera(of).cam_from_ref.inverse()

    def pair(self, a: str, b: str) -> ArrayPair | None:
        for p in self.pairs:
            if {p.a, p.b} == {a, b}:
                return p
        return None

    def rig_pose_uncertainty(self, left: str, right: str) -> RigPoseUncertainty | None:
        """The standard deviations of the rig ``right_from_left`` of two cameras that shared views, from
        their pair's covariance (that of ``b_from_a``, turned into its inverse when ``left`` is ``b``);
        None when the two shared no views (their pose comes through the other cameras)."""
        pair = self.pair(left, right)
        if pair is None:
            return None
        cov = pair.pose_covariance
        if cov is not None and pair.a != left:
            # a_from_b = identity · b_from_a⁻¹: the relative pose of b_from_a (as "a") and an identity
            J = relative_pose_jacobian(self.pose(pair.b, pair.a), Pose.identity())[:, :6]
            cov = J @ np.asarray(cov) @ J.T
        return RigPoseUncertainty(baseline_std_m=pair.baseline_std_m, rotation_std_deg=pair.rotation_std_deg,
                                  covariance=cov, source=f"pair {pair.a}-{pair.b} of an array's joint solve "
                                                         f"({self.std_method})")

    def rig(self, left: str, right: str) -> StereoRig:
        """The stereo rig of two of the cameras: ``right_from_left`` from their poses.

        Raises
        ------
        InputError
            If a name is not a camera of the array, the two are the same, or their images differ in size.
        """
        if left == right:
            raise InputError(f"left and right are both {left!r}: a rig needs two different cameras")
        a, b = self.camera(left), self.camera(right)
        if a.camera.image_size != b.camera.image_size:
            raise InputError(f"cameras {left} ({a.camera.image_size}) and {right} ({b.camera.image_size}) take images "
                             "of different sizes; a stereo rig needs one size")
        if a.camera.model is not b.camera.model:
            raise InputError(f"cameras {left} ({a.camera.model}) and {right} ({b.camera.model}) use different lens "
                             "models; a stereo rig needs one model")
        return StereoRig(a.camera, b.camera, self.pose(right, left))
