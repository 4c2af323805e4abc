"""Stereo rectification: the Rectification type, Bouguet's calibrated method, rectified points and offsets.

Conventions (docs/conventions.md): ``R1`` is ``rect_left_from_left`` and ``R2`` is
``rect_right_from_right`` (rotations of the camera frames into the rectified frames),
``P1``/``P2`` are the 3x4 projections of the rectified frames, ``Q`` is the 4x4
disparity-to-depth matrix in metres. They are OpenCV's ``stereoRectify`` outputs, kept
under OpenCV's names because every tool that reads them uses those names.

Both methods use the same representation: a raw pixel ``u`` of a camera goes to the
rectified pixel ``P[:, :3] @ R @ n``, where ``n`` is ``u`` undistorted to normalised
coordinates (OpenCV's ``undistortPoints(u, K, dist, R=R, P=P)``). For Hartley's method the
product ``P[:, :3] @ R`` is the homography (:mod:`epipolar.stereo.hartley`) ``H @ K`` split by an RQ decomposition into an
upper-triangular ``P[:, :3]`` and a rotation ``R``, so :func:`rectify_points`,
:func:`rectified_offsets` and the maps of :class:`Rectifier` serve both methods unchanged.
A Hartley rectification made without cameras (``raw_pixels``) works on the pixels as they
are (``n = u``). Hartley's method knows no scale: its ``Q`` is all NaN and
``has_metric_depth`` is False; a Q is never guessed.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike

from epipolar.core.camera import CameraModel, ImageSize, LensModel
from epipolar.core.checks import describe_value
from epipolar.core.errors import InputError
from epipolar.core.geometry import Pose, as_points
from epipolar.stereo.rig import StereoRig

__all__ = [
    "check_alpha", "check_image_size", "MIN_MATCHES", "Rectification", "rectification_cameras",
    "rectified_offsets", "rectified_pair", "rectify_calibrated", "rectify_points", "RectifyMethod",
]



_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)

MIN_MATCHES = 8  # the eight-point algorithm's minimum


class RectifyMethod(enum.StrEnum):
    """``bouguet``: calibrated (from the rig's R, t). ``hartley``: uncalibrated, from F."""

    BOUGUET = "bouguet"
    HARTLEY = "hartley"


@dataclass(frozen=True, kw_only=True)
class Rectification:
    """How to warp a stereo pair so that matching points share a row (or a column).

    Attributes
    ----------
    method : RectifyMethod
    image_size : ImageSize
        Size of the rectified images.
    R1, R2 : (3, 3) ndarray
        ``rect_left_from_left`` and ``rect_right_from_right``.
    P1, P2 : (3, 4) ndarray
        Projection matrices of the rectified cameras, pixels and metres
        (``P2[0, 3] = -f · baseline_m`` for a horizontal rig). Hartley: ``[U | 0]`` with
        ``U`` upper triangular (it may have skew and unequal focal lengths).
    Q : (4, 4) ndarray
        Disparity-to-depth matrix: ``[x y d 1] -> [X Y Z W]``, metres. All NaN for Hartley.
    alpha : float
        Free scaling (0: only valid pixels, 1: all source pixels; fisheye: OpenCV's balance).
    vertical : bool
        True when the rig is stacked vertically (matching points share a column).
    roi_left, roi_right : tuple of int
        ``(x, y, w, h)`` of the all-valid region in each rectified image.
    H1, H2 : (3, 3) ndarray or None
        Hartley only: homographies from undistorted pixels (pinhole, the camera's own K; raw
        pixels when ``raw_pixels``) to rectified pixels.
    F : (3, 3) ndarray or None
        Hartley only: the fundamental matrix estimated from the matches, for the same
        pixels as ``H1``/``H2`` (``u_right^T F u_left = 0``).
    n_matches, n_inliers : int
        Hartley only: matches given, and those consistent with ``F``.
    offset_median_px : float
        Hartley only: median |offset| across the epipolar lines of the inliers after
        rectification, pixels (NaN for Bouguet).
    raw_pixels : bool
        True for a Hartley rectification made without cameras: it applies to raw pixels
        and uses no lens model.
    given : bool
        True for an already-rectified data set (Middlebury, KITTI): its images are used as
        they come, never warped, whatever the rig's cameras say.
    disparity_range_px : (float, float) or None
        The disparities the data set's scenes hold, pixels, lowest and highest, when it
        says (Middlebury's ``vmin``/``vmax`` or ``0 .. ndisp``; KITTI's practical range):
        depth searches this range unless told another.
    """

    method: RectifyMethod
    image_size: ImageSize
    R1: np.ndarray
    R2: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    Q: np.ndarray
    alpha: float = 0.0
    vertical: bool = False
    roi_left: tuple[int, int, int, int] = (0, 0, 0, 0)
    roi_right: tuple[int, int, int, int] = (0, 0, 0, 0)
    H1: np.ndarray | None = None
    H2: np.ndarray | None = None
    F: np.ndarray | None = None
    n_matches: int = 0
    n_inliers: int = 0
    offset_median_px: float = float("nan")
    raw_pixels: bool = False
    given: bool = False
    disparity_range_px: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if self.disparity_range_px is not None:
            try:
                lo, hi = (float(v) for v in self.disparity_range_px)
            except (TypeError, ValueError):
                raise InputError(f"disparity_range_px: expected (lowest, highest) pixels, got "
                                 f"{describe_value(self.disparity_range_px)}") from None
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise InputError(f"disparity_range_px: need finite lowest < highest, got {lo:g} .. {hi:g} px")
            object.__setattr__(self, "disparity_range_px", (lo, hi))

    @property
    def has_metric_depth(self) -> bool:
        """True when ``Q`` turns disparity into metres (Bouguet); False for Hartley."""
        return self.method is RectifyMethod.BOUGUET and bool(np.all(np.isfinite(self.Q)))

    def require_metric(self, what: str = "this rig") -> Rectification:
        """This rectification, when its ``Q`` turns disparity into metres.

        The one check of every command and function that needs depth in metres.

        Raises
        ------
        InputError
            For a Hartley (uncalibrated) rectification, naming ``what`` (a rig file's name).
        """
        if not self.has_metric_depth:
            raise InputError(f"{what}: its rectification has no metric Q (Hartley's uncalibrated method knows no "
                             "scale, and a Q is never guessed), so there is no depth in metres; calibrate the rig "
                             "with 'epipolar calibrate-stereo'")
        return self

    @property
    def metric(self) -> bool:
        """Same as :attr:`has_metric_depth`."""
        return self.has_metric_depth

    @property
    def focal_px(self) -> float:
        """Focal length of the rectified cameras, pixels (Hartley: the left image's x scale)."""
        return float(self.P1[0, 0])

    @property
    def baseline_m(self) -> float:
        """Distance between the rectified optical centres, metres (from P2); NaN for Hartley."""
        if not self.has_metric_depth:
            return float("nan")
        k = 1 if self.vertical else 0
        return float(abs(self.P2[k, 3] / self.P2[k, k]))


def check_image_size(value: object, name: str) -> ImageSize:
    if not isinstance(value, ImageSize):
        raise InputError(f"{name}: expected an ImageSize(width, height), got {value!r}")
    return value


def check_alpha(alpha: float) -> float:
    a = float(alpha)
    if not 0.0 <= a <= 1.0:
        raise InputError(f"alpha: must be between 0 and 1, got {alpha}")
    return a


# Calibrated (Bouguet) rectification
def rectify_calibrated(rig: StereoRig, *, alpha: float = 0.0, image_size: ImageSize | None = None) -> Rectification:
    """Bouguet's rectification of a calibrated rig (``cv2.stereoRectify``, fisheye included).

    Parameters
    ----------
    rig : StereoRig
    alpha : float
        0 keeps only valid pixels, 1 keeps every source pixel (fisheye: OpenCV's balance).
    image_size : ImageSize, optional
        Size of the rectified images (default: the left camera's).

    Returns
    -------
    Rectification
        With ``vertical`` set when the baseline is mostly along y (matching points then
        share a column).

    Raises
    ------
    InputError
        If alpha is outside [0, 1], or the two cameras differ in model family or size.
    """
    alpha = check_alpha(alpha)
    left, right = rig.left, rig.right
    if left.image_size != right.image_size:
        raise InputError(f"the rig's cameras have different image sizes: left {left.image_size}, right {right.image_size}")
    if left.is_fisheye != right.is_fisheye:
        raise InputError("the rig mixes a fisheye and a pinhole camera; rectify them with the same model family")
    size = left.image_size if image_size is None else check_image_size(image_size, "image_size")
    R, T = rig.right_from_left.R, rig.right_from_left.t.reshape(3, 1)
    if left.is_fisheye:
        R1, R2, P1, P2, Q = cv2.fisheye.stereoRectify(
            left.K, left.dist.reshape(4, 1), right.K, right.dist.reshape(4, 1), left.image_size.cv, R, T,
            flags=cv2.CALIB_ZERO_DISPARITY, newImageSize=size.cv, balance=alpha, fov_scale=1.0)
        P1, P2, Q = _fisheye_projections(left, right, size, np.asarray(R2) @ T.reshape(3), np.asarray(P1))
        roi1 = roi2 = (0, 0, size.width, size.height)
    else:
        R1, R2, P1, P2, Q, roi1, roi2 = cv2.stereoRectify(  # type: ignore[assignment]
            left.K, left.dist, right.K, right.dist, left.image_size.cv, R, T,
            flags=cv2.CALIB_ZERO_DISPARITY, alpha=alpha, newImageSize=size.cv)
    vertical = abs(float(T[1, 0])) > abs(float(T[0, 0]))  # OpenCV's own test
    return Rectification(method=RectifyMethod.BOUGUET, image_size=size, R1=np.asarray(R1), R2=np.asarray(R2), P1=np.asarray(P1),
                         P2=np.asarray(P2), Q=np.asarray(Q), alpha=alpha, vertical=vertical, roi_left=_roi(roi1),
                         roi_right=_roi(roi2))


# Mapping points
def _fisheye_projections(left: CameraModel, right: CameraModel, size: ImageSize, t_rect: np.ndarray,
                         P1_cv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """P1, P2, Q of a fisheye rig, built from the rectified baseline ourselves.

    ``cv2.fisheye.stereoRectify`` picks its new focal length from the image border; for a
    lens whose image circle lies inside the frame (the corners see nothing) the border
    points un-distort to infinity and the focal comes out near zero (0.001 px on the
    fisheye set of docs/data.md). It also puts a vertical rig's baseline in P2[0, 3].
    We keep its focal and centre when they are sane and otherwise use the cameras' own
    focal length (an equidistant lens has that scale at its centre) and the image centre.
    """
    f_cam = 0.5 * (min(left.fx, left.fy) + min(right.fx, right.fy))
    f, cx, cy = float(P1_cv[0, 0]), float(P1_cv[0, 2]), float(P1_cv[1, 2])
    inside = -0.5 <= cx <= size.width - 0.5 and -0.5 <= cy <= size.height - 0.5
    if not (0.2 * f_cam <= f <= 5.0 * f_cam) or not inside:
        f, cx, cy = f_cam, (size.width - 1) / 2.0, (size.height - 1) / 2.0
    P1 = np.array([[f, 0.0, cx, 0.0], [0.0, f, cy, 0.0], [0.0, 0.0, 1.0, 0.0]])
    P2 = P1.copy()
    vertical = abs(t_rect[1]) > abs(t_rect[0])
    b = float(t_rect[1] if vertical else t_rect[0])
    P2[1 if vertical else 0, 3] = f * b
    Q = np.array([[1.0, 0.0, 0.0, -cx], [0.0, 1.0, 0.0, -cy], [0.0, 0.0, 0.0, f], [0.0, 0.0, -1.0 / b, 0.0]])
    return P1, P2, Q


def rectify_points(camera: CameraModel | None, R: np.ndarray, P: np.ndarray, pixels: ArrayLike) -> np.ndarray:
    """Map (N, 2) raw pixels of ``camera`` into its rectified image (``R1, P1`` or ``R2, P2``).

    ``camera=None`` takes the pixels as they are (a Hartley rectification with
    ``raw_pixels``): the result is ``P[:, :3] @ R @ [u, v, 1]``.
    """
    px = as_points(pixels, dim=2, name="pixels")
    if px.shape[0] == 0:
        return np.zeros((0, 2))
    if camera is None:
        M = np.asarray(P, dtype=np.float64)[:, :3] @ np.asarray(R, dtype=np.float64)
        h = np.column_stack([px, np.ones(len(px))]) @ M.T
        return h[:, :2] / h[:, 2:3]
    px = px.reshape(-1, 1, 2)
    if camera.is_fisheye:
        out = cv2.fisheye.undistortPoints(px, camera.K, camera.dist.reshape(4, 1), R=R, P=P, criteria=_CRITERIA)
    else:
        out = cv2.undistortPoints(px, camera.K, camera.dist, R=R, P=P, criteria=_CRITERIA)
    return out.reshape(-1, 2)


def rectification_cameras(rect: Rectification, left: CameraModel | None,
                          right: CameraModel | None) -> tuple[CameraModel | None, CameraModel | None]:
    """Check that the cameras given suit ``rect``; (left, right) or (None, None)."""
    if (left is None) != (right is None):
        raise InputError("give both cameras or neither")
    if rect.raw_pixels and left is not None:
        raise InputError("this Hartley rectification was made on raw pixels, without cameras; give no cameras")
    if not rect.raw_pixels and left is None:
        raise InputError(f"this {rect.method} rectification was made for a rig's cameras; give the cameras (or the rig)")
    return left, right


def rectified_offsets(rig: StereoRig | None, rect: Rectification, left_px: ArrayLike, right_px: ArrayLike) -> np.ndarray:
    """Signed offset across the epipolar lines after rectification, (N,) pixels.

    For a horizontal rig the row difference ``y_right - y_left``; for a vertical rig the
    column difference. Zero for a perfect rig and perfect matches. ``rig`` is None for a
    Hartley rectification made on raw pixels.

    Raises
    ------
    InputError
        If the point arrays differ in length, or ``rig`` does not suit ``rect``.
    """
    left, right = rectification_cameras(rect, *((rig.left, rig.right) if rig is not None else (None, None)))
    a = as_points(left_px, dim=2, name="left_px")
    b = as_points(right_px, dim=2, name="right_px")
    if len(a) != len(b):
        raise InputError(f"left_px and right_px: need the same number of points, got {len(a)} and {len(b)}")
    a = rectify_points(left, rect.R1, rect.P1, a)
    b = rectify_points(right, rect.R2, rect.P2, b)
    k = 0 if rect.vertical else 1
    return b[:, k] - a[:, k]


def rectified_pair(size: ImageSize, K_left: np.ndarray, K_right: np.ndarray, baseline_m: float, *,
                    doffs_px: float | None = None,
                    disparity_range_px: tuple[float, float] | None = None) -> tuple[StereoRig, Rectification]:
    """An ideal rectified horizontal rig (an already-rectified data set): no distortion, R = I, the
    right camera ``baseline_m`` along +x.

    ``Q`` follows OpenCV's ``stereoRectify``: ``W = (d + doffs) / B``, so that depth =
    f·B / (d + doffs), where ``doffs = cx_right - cx_left`` unless given (Middlebury's). The
    rectification is marked ``given`` (the images come rectified) and carries the data set's
    ``disparity_range_px`` when it has one.
    """
    left = CameraModel(size, LensModel.STANDARD, K_left, np.zeros(5))
    right = CameraModel(size, LensModel.STANDARD, K_right, np.zeros(5))
    rig = StereoRig(left, right, Pose(np.eye(3), np.array([-baseline_m, 0.0, 0.0])))
    f, cx, cy = K_left[0, 0], K_left[0, 2], K_left[1, 2]
    doffs = K_right[0, 2] - cx if doffs_px is None else doffs_px
    P1 = np.hstack([K_left, np.zeros((3, 1))])
    P2 = np.hstack([K_right, [[-f * baseline_m], [0.0], [0.0]]])
    Q = np.array([[1.0, 0.0, 0.0, -cx], [0.0, 1.0, 0.0, -cy], [0.0, 0.0, 0.0, f],
                  [0.0, 0.0, 1.0 / baseline_m, doffs / baseline_m]])
    full = (0, 0, size.width, size.height)
    rect = Rectification(method=RectifyMethod.BOUGUET, image_size=size, R1=np.eye(3), R2=np.eye(3), P1=P1, P2=P2, Q=Q,
                         alpha=math.nan, vertical=False, roi_left=full, roi_right=full, given=True,
                         disparity_range_px=disparity_range_px)
    return rig, rect


def _roi(values) -> tuple[int, int, int, int]:
    x, y, w, h = (int(v) for v in values)
    return (x, y, w, h)
