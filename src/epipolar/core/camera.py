"""Camera model value types: ``ImageSize``, ``LensModel`` and ``CameraModel``.

A ``CameraModel`` is what a calibration produces and what every later stage (stereo rigs,
rectification, tracking) consumes: intrinsics ``K``, distortion ``dist`` and the image size
they are valid for. It projects and un-projects points with OpenCV's own functions, so the
numbers mean exactly what they mean in OpenCV.
"""

from __future__ import annotations

import enum
import re
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import ArrayLike

from epipolar.core.errors import InputError
from epipolar.core.geometry import Pose, as_points

__all__ = ["CameraModel", "ImageCircle", "ImageSize", "LensModel", "ProjectionCovariance"]


@dataclass(frozen=True, order=True)
class ImageSize:
    """Image size in pixels, ``width`` first (the OpenCV order), never numpy's (h, w)."""

    width: int
    height: int

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            v = getattr(self, name)
            if int(v) != v or v <= 0:
                raise InputError(f"ImageSize.{name}: must be a positive integer, got {v!r}")
            object.__setattr__(self, name, int(v))

    @classmethod
    def parse(cls, text: str) -> ImageSize:
        """From ``"640x480"``."""
        m = re.fullmatch(r"\s*(\d+)\s*[xX×]\s*(\d+)\s*", str(text))
        if m is None:
            raise InputError(f"image size: expected WIDTHxHEIGHT such as 640x480, got {text!r}")
        return cls(int(m.group(1)), int(m.group(2)))

    @classmethod
    def of(cls, image: np.ndarray) -> ImageSize:
        """The size of a numpy image (``shape`` is (h, w[, c]))."""
        return cls(int(image.shape[1]), int(image.shape[0]))

    @property
    def cv(self) -> tuple[int, int]:
        """``(width, height)`` for OpenCV calls."""
        return (self.width, self.height)

    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)`` for numpy arrays."""
        return (self.height, self.width)

    def __str__(self) -> str:
        return f"{self.width}x{self.height}"


class LensModel(enum.StrEnum):
    """Which projection and distortion model a camera uses (see docs/conventions.md)."""

    STANDARD = "standard"
    RATIONAL = "rational"
    THIN_PRISM = "thin-prism"
    TILTED = "tilted"
    FISHEYE = "fisheye"

    @property
    def n_dist(self) -> int:
        """Number of distortion coefficients stored in ``dist``."""
        return {"standard": 5, "rational": 8, "thin-prism": 12, "tilted": 14, "fisheye": 4}[self.value]

    @property
    def cv_flags(self) -> int:
        """``calibrateCamera`` flags that select the model (pinhole models only)."""
        return {
            "standard": 0,
            "rational": cv2.CALIB_RATIONAL_MODEL,
            "thin-prism": cv2.CALIB_RATIONAL_MODEL | cv2.CALIB_THIN_PRISM_MODEL,
            "tilted": cv2.CALIB_RATIONAL_MODEL | cv2.CALIB_THIN_PRISM_MODEL | cv2.CALIB_TILTED_MODEL,
            "fisheye": 0,
        }[self.value]

    @property
    def dist_names(self) -> tuple[str, ...]:
        if self is LensModel.FISHEYE:
            return ("k1", "k2", "k3", "k4")
        names = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4", "tau_x", "tau_y")
        return names[: self.n_dist]

    @classmethod
    def parse(cls, text: str) -> LensModel:
        try:
            return cls(str(text).strip().lower())
        except ValueError:
            raise InputError(
                f"model: unknown lens model {text!r}; choose one of " + ", ".join(m.value for m in cls)
            ) from None


@dataclass(frozen=True, kw_only=True)
class ProjectionCovariance:
    """What a calibration knows about its own error, in the form projection uncertainty needs.

    The joint covariance of the intrinsics and of the small rigid motion ``(ω, τ)`` that
    carries the camera frame the calibration estimated to the frame fixed to the boards
    (the boards' poses are estimated too, so the camera frame itself is uncertain): see
    "Projection uncertainty" in docs/conventions.md.

    Attributes
    ----------
    matrix : (n, n) ndarray
        Covariance of ``fx, fy, cx, cy, dist..., ωx, ωy, ωz (rad), τx, τy, τz (m)``,
        ``n = 4 + model.n_dist + 6``; 0 rows and columns for parameters held fixed.
    method : str
        How the boards' motion was averaged (``calibration.uncertainty.FrameMethod``).
    noise_px : float
        The corner noise (one standard deviation per axis) the covariance was scaled with.
    n_views : int
        Board views behind it.
    """

    matrix: np.ndarray
    method: str
    noise_px: float
    n_views: int

    def __post_init__(self) -> None:
        C = np.asarray(self.matrix, dtype=np.float64)
        if C.ndim != 2 or C.shape[0] != C.shape[1] or C.shape[0] < 10:
            raise InputError(f"ProjectionCovariance.matrix: expected a square matrix of at least 10x10, got shape "
                             f"{C.shape}")
        if not np.all(np.isfinite(C)) or not np.allclose(C, C.T, rtol=1e-6, atol=1e-12 * max(1.0, float(np.abs(C).max()))):
            raise InputError("ProjectionCovariance.matrix: must be finite and symmetric")
        if np.any(np.diag(C) < 0):
            raise InputError("ProjectionCovariance.matrix: has a negative variance on its diagonal")
        C = 0.5 * (C + C.T)
        C.setflags(write=False)
        object.__setattr__(self, "matrix", C)

    @property
    def n_intrinsics(self) -> int:
        return int(self.matrix.shape[0]) - 6


@dataclass(frozen=True)
class ImageCircle:
    """The disc of the sensor a lens lights: a circular fisheye leaves the rest of the image dark.

    Measured from the images (:func:`epipolar.calibration.image_circle.image_circle_of`):
    pixels outside it are dark in every view, so no scene and no board is ever seen there and
    nothing about the lens model is judged there.

    Attributes
    ----------
    centre_px : (2,) ndarray
        Centre of the disc, pixels (it may lie off the principal point by a few pixels).
    radius_px : float
        Its radius, pixels; the disc may reach beyond the image edges.
    """

    centre_px: np.ndarray
    radius_px: float

    def __post_init__(self) -> None:
        c = np.asarray(self.centre_px, dtype=np.float64).reshape(-1)
        r = float(self.radius_px)
        if c.shape != (2,) or not np.all(np.isfinite(c)) or not (np.isfinite(r) and r > 0):
            raise InputError(f"ImageCircle: expected a centre (x, y) and a positive radius in pixels, got "
                             f"{np.asarray(self.centre_px).tolist()!r} and {self.radius_px!r}")
        c.setflags(write=False)
        object.__setattr__(self, "centre_px", c)
        object.__setattr__(self, "radius_px", r)

    def __eq__(self, other: object) -> bool:
        return (isinstance(other, ImageCircle) and bool(np.array_equal(self.centre_px, other.centre_px))
                and self.radius_px == other.radius_px)

    def __hash__(self) -> int:
        return hash((float(self.centre_px[0]), float(self.centre_px[1]), self.radius_px))

    def contains(self, pixels: ArrayLike) -> np.ndarray:
        """(N,) bool: which of (N, 2) pixels lie in the disc."""
        q = as_points(pixels, dim=2, name="pixels")
        return np.asarray(np.hypot(q[:, 0] - self.centre_px[0], q[:, 1] - self.centre_px[1]) <= self.radius_px)

    def nearest_inside(self, pixels: ArrayLike) -> np.ndarray:
        """(N, 2): each pixel, or where it lies outside, the point of the disc's rim nearest it."""
        q = as_points(pixels, dim=2, name="pixels")
        d = q - self.centre_px
        r = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-12)
        return np.where((r > self.radius_px)[:, None], self.centre_px + d * (self.radius_px / r)[:, None], q)

    def scaled(self, factor: float) -> ImageCircle:
        """The same disc for images resized by ``factor`` (pixel-centre convention kept)."""
        return ImageCircle((self.centre_px + 0.5) * factor - 0.5, self.radius_px * factor)

    def text(self) -> str:
        return f"centre ({self.centre_px[0]:.0f}, {self.centre_px[1]:.0f}) px, radius {self.radius_px:.0f} px"


@dataclass(frozen=True)
class CameraModel:
    """A calibrated camera: intrinsics, distortion and the image size they belong to.

    Attributes
    ----------
    image_size : ImageSize
    model : LensModel
    K : (3, 3) ndarray
        Intrinsic matrix, pixels.
    dist : (n,) ndarray
        Distortion coefficients in OpenCV's order for ``model`` (``model.n_dist`` of them).
    covariance : ProjectionCovariance or None
        From the calibration that made this camera (what ``projection_uncertainty`` needs);
        None for a camera typed in or imported. Not part of equality. It belongs to these
        intrinsics: ``scaled`` drops it, and a ``dataclasses.replace`` that changes ``K`` or
        ``dist`` should pass ``covariance=None`` too.
    image_circle : ImageCircle or None
        The disc the lens lights when it leaves part of the image dark (a circular fisheye),
        measured from the calibration's images; None: the whole image is lit. Not part of
        equality; ``scaled`` scales it.
    """

    image_size: ImageSize
    model: LensModel
    K: np.ndarray
    dist: np.ndarray
    covariance: ProjectionCovariance | None = field(default=None, compare=False, repr=False)
    image_circle: ImageCircle | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        model = LensModel(self.model)
        K = np.asarray(self.K, dtype=np.float64)
        if K.shape != (3, 3):
            raise InputError(f"CameraModel.K: expected a 3x3 matrix, got shape {K.shape}")
        if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0 or not np.allclose(K[2], [0, 0, 1]) or K[1, 0] != 0:
            raise InputError(f"CameraModel.K: not an intrinsic matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]]: {K.tolist()}")
        dist = np.asarray(self.dist, dtype=np.float64).reshape(-1)
        if dist.size > model.n_dist or (model is LensModel.FISHEYE and dist.size != 4):
            raise InputError(f"CameraModel.dist: the {model} model has {model.n_dist} coefficients, got {dist.size}")
        if dist.size < model.n_dist:
            dist = np.concatenate([dist, np.zeros(model.n_dist - dist.size)])
        if not np.all(np.isfinite(dist)):
            raise InputError("CameraModel.dist: contains NaN or infinite values")
        object.__setattr__(self, "model", model)
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", dist)
        if not isinstance(self.image_size, ImageSize):
            object.__setattr__(self, "image_size", ImageSize(*self.image_size))
        if self.covariance is not None and (not isinstance(self.covariance, ProjectionCovariance)
                                            or self.covariance.n_intrinsics != 4 + model.n_dist):
            raise InputError(f"CameraModel.covariance: expected a ProjectionCovariance of {4 + model.n_dist + 6} "
                             f"parameters for the {model} model")
        if self.image_circle is not None and not isinstance(self.image_circle, ImageCircle):
            raise InputError(f"CameraModel.image_circle: expected an ImageCircle or None, got "
                             f"{type(self.image_circle).__name__}")

    # --- named parameters -------------------------------------------------------------
    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    @property
    def skew(self) -> float:
        return float(self.K[0, 1])

    @property
    def is_fisheye(self) -> bool:
        return self.model is LensModel.FISHEYE

    @property
    def fisheye_terms(self) -> int:
        """The Kannala-Brandt terms a fisheye uses: up to its last coefficient that is not 0 (one fitted
        with ``--fisheye-terms 2`` has k3 = k4 = 0 exactly); 4 for any other model."""
        if not self.is_fisheye:
            return 4
        used = np.flatnonzero(np.asarray(self.dist, dtype=np.float64)[:4] != 0.0)
        return int(used[-1]) + 1 if len(used) else 1

    def fov_deg(self) -> tuple[float, float]:
        """Horizontal and vertical field of view through the image centre lines, degrees."""
        w, h = self.image_size.cv
        edges = np.array([[-0.5, self.cy], [w - 0.5, self.cy], [self.cx, -0.5], [self.cx, h - 0.5]])
        rays = self.unproject(edges)
        ang = np.degrees(np.arctan2(rays[:, :2], rays[:, 2:3]))
        return float(ang[1, 0] - ang[0, 0]), float(ang[3, 1] - ang[2, 1])

    # --- projection -----------------------------------------------------------------------
    def project(self, points_cam: ArrayLike) -> np.ndarray:
        """Project (N, 3) points in the camera frame (metres) to (N, 2) pixels."""
        pts = as_points(points_cam, dim=3, name="points_cam")
        return self.project_from(pts, Pose.identity())

    def project_from(self, points_b: ArrayLike, cam_from_b: Pose) -> np.ndarray:
        """Project (N, 3) points given in frame b through ``cam_from_b`` to (N, 2) pixels."""
        pts = as_points(points_b, dim=3, name="points_b").reshape(-1, 1, 3)
        if pts.shape[0] == 0:
            return np.zeros((0, 2))
        rvec, tvec = cam_from_b.rvec.reshape(3, 1), cam_from_b.t.reshape(3, 1)
        if self.is_fisheye:
            px, _ = cv2.fisheye.projectPoints(pts, rvec, tvec, self.K, self.dist.reshape(4, 1))
        else:
            px, _ = cv2.projectPoints(pts, rvec, tvec, self.K, self.dist)
        return np.asarray(px).reshape(-1, 2)

    def normalize(self, pixels: ArrayLike) -> np.ndarray:
        """Undistort (N, 2) pixels to (N, 2) normalised image coordinates ``(x/z, y/z)``."""
        px = as_points(pixels, dim=2, name="pixels").reshape(-1, 1, 2)
        if px.shape[0] == 0:
            return np.zeros((0, 2))
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
        if self.is_fisheye:
            out = cv2.fisheye.undistortPoints(px, self.K, self.dist.reshape(4, 1), criteria=crit)
        else:
            out = cv2.undistortPoints(px, self.K, self.dist, criteria=crit)
        return np.asarray(out).reshape(-1, 2)

    def unproject(self, pixels: ArrayLike) -> np.ndarray:
        """(N, 2) pixels to (N, 3) unit-length rays in the camera frame."""
        xy = self.normalize(pixels)
        rays = np.column_stack([xy, np.ones(len(xy))])
        return np.asarray(rays / np.linalg.norm(rays, axis=1, keepdims=True))

    def scaled(self, factor: float) -> CameraModel:
        """The same camera for images resized by ``factor`` (pixel-centre convention kept)."""
        K = self.K.copy()
        K[:2, :2] *= factor
        K[:2, 2] = (K[:2, 2] + 0.5) * factor - 0.5
        size = ImageSize(round(self.image_size.width * factor), round(self.image_size.height * factor))
        circle = None if self.image_circle is None else self.image_circle.scaled(factor)
        return CameraModel(size, self.model, K, self.dist.copy(), image_circle=circle)
