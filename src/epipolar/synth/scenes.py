"""Synthetic 3-D scenes with exact depth: textured panels seen through any camera.

This is the ground truth for depth: a scene is a few planar rectangles (:class:`Panel`),
each covered by a smooth random texture, and every function here traces the same rays
through it. :func:`render_scene` makes the image a camera sees (any lens model, through
the camera's own un-projection, as :mod:`epipolar.synth` renders boards);
:func:`scene_depth` gives the exact depth behind each pixel centre of that camera, and
:func:`rectified_depth` / :func:`rectified_disparity` give it for each pixel of a stereo
rectification, so a depth map from the pipeline rectify -> disparity -> depth can be
compared with the truth pixel by pixel.

The texture of a panel is a sum of random-phase sinusoids in the panel's plane, with
wavelengths from 2 to 6 times its ``feature_m`` and orientations spread over all
directions, passed through a soft ``tanh`` so that it spans reflectance 0.075 to 0.925
(grey levels 40 to 210 with :class:`~epipolar.synth.options.RenderOptions`' default levels). It
is evaluated exactly at each ray's hit point, so it is band-limited: when ``feature_m``
projects to 3 px or more (:func:`feature_for`), supersampling the pixel's area (a box
filter, as in ``synth``) gives an image without aliasing, and block matchers such as
OpenCV's SGBM find the correct disparity at every range.

Frames (``docs/conventions.md``): the scene frame is the left camera frame unless a pose
(``camera_from_scene``, ``left_from_scene``) says otherwise; lengths are metres; depth is
z along the optical axis of the camera (rectified depth: of the rectified left camera).
"""

from __future__ import annotations

import colorsys
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from epipolar.core.camera import CameraModel
from epipolar.core.checks import check_int
from epipolar.core.errors import InputError
from epipolar.core.geometry import Pose, rotation_about
from epipolar.stereo.rectification import Rectification, rectify_calibrated
from epipolar.stereo.rig import StereoRig
from epipolar.synth.options import RenderOptions, check_number, check_type
from epipolar.synth.rays import ray_map

__all__ = [
    "CENTRE_CACHE_SIZE", "check_seed", "check_unit_vector", "check_vector", "CHUNK_RAYS", "DEFAULT_OPTIONS",
    "depth_scene", "DepthScene", "feature_for", "frozen_array", "left_camera_of", "MAX_PANELS", "Panel",
    "plane_scene", "SCENE_FORMAT", "texture", "waves",
]


SCENE_FORMAT = "epipolar.depth-scene/1"

# Texture: _N_WAVES sinusoids with wavelengths log-spread over [2, 2 * _WAVE_SPAN] feature sizes.
_N_WAVES = 32

_WAVE_SPAN = 3.0

_TEXTURE_GAIN = 0.5  # tanh(gain * S) with S of unit variance: soft limits, nearly linear in the middle

_REFL_MID, _REFL_HALF = 0.5, 0.425  # reflectance 0.075 .. 0.925

# Rays more than this far off the optical axis are left out of scene layouts (fisheye lenses
# see beyond 90 degrees, where a plane in front of the camera cannot reach).
_MAX_LAYOUT_ANGLE_DEG = 80.0

DEFAULT_OPTIONS = RenderOptions(supersample=2)

CHUNK_RAYS = 1 << 16  # rays traced at once (x panels: bounds memory to some tens of MB)

CENTRE_CACHE_SIZE = 4  # cameras

MAX_PANELS = 256


def check_vector(value: ArrayLike, name: str) -> np.ndarray:
    """``value`` as a finite (3,) float64 array, or an InputError naming ``name``."""
    try:
        v = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected 3 numbers (x, y, z), got {value!r}") from None
    if v.shape != (3,) or not np.all(np.isfinite(v)) or (np.asarray(value).dtype == bool):
        raise InputError(f"{name}: expected 3 finite numbers (x, y, z), got {value!r}")
    return v


def check_unit_vector(value: ArrayLike, name: str) -> np.ndarray:
    v = check_vector(value, name)
    n = float(np.linalg.norm(v))
    if n < 1e-12:
        raise InputError(f"{name}: expected a non-zero direction, got {value!r}")
    return v / n


def check_seed(value: Any, name: str) -> int:
    return check_int(value, name, low=0, what="a non-negative integer")


def frozen_array(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Panel:
    """A flat textured rectangle in the scene.

    The panel's own frame follows the board convention (``docs/conventions.md``): ``x_axis``
    and ``y_axis`` lie in its plane and ``normal`` is its z axis, pointing into the panel
    (away from a camera that faces it). Both faces carry the texture.

    Attributes
    ----------
    centre : (3,) ndarray
        Centre of the rectangle, scene frame, metres.
    width_m, height_m : float
        Size along ``x_axis`` and ``y_axis``, metres.
    feature_m : float
        Texture scale: the finest texture wave has a wavelength of ``2 * feature_m``
        (bright and dark blobs about ``feature_m`` across), metres. See :func:`feature_for`.
    seed : int
        Seeds the texture: the same seed and ``feature_m`` give the same texture.
    normal : (3,) ndarray
        Unit normal, scene frame; default ``(0, 0, 1)``, a panel facing a camera at the origin
        that looks along +z (fronto-parallel).
    x_axis : (3,) ndarray
        Unit in-plane axis, perpendicular to ``normal``. Default: horizontal (``y_down x
        normal``), or the scene's x axis made perpendicular to a horizontal panel's normal.
    tint : (3,) tuple of float
        Colour (B, G, R), each in [0, 1], multiplying the texture in colour renders. Grey
        renders show the texture itself.
    name : str
        A label (``"range 5 m"``).
    """

    centre: np.ndarray
    width_m: float
    height_m: float
    feature_m: float
    seed: int = 0
    normal: np.ndarray = (0.0, 0.0, 1.0)  # type: ignore[assignment]  # made an array by __post_init__
    x_axis: np.ndarray = None  # type: ignore[assignment]  # None: chosen by __post_init__
    tint: tuple[float, float, float] = (1.0, 1.0, 1.0)
    name: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "centre", frozen_array(check_vector(self.centre, "Panel.centre")))
        for attr in ("width_m", "height_m", "feature_m"):
            value = check_number(getattr(self, attr), f"Panel.{attr}", low=0.0, low_open=True)
            object.__setattr__(self, attr, value)
        object.__setattr__(self, "seed", check_seed(self.seed, "Panel.seed"))
        normal = check_unit_vector(self.normal, "Panel.normal")
        if self.x_axis is None:
            x = np.cross([0.0, 1.0, 0.0], normal)
            if np.linalg.norm(x) < 0.1:  # a horizontal panel: the scene's x axis, made in-plane
                x = np.array([1.0, 0.0, 0.0]) - normal[0] * normal
            x_axis = x / np.linalg.norm(x)
        else:
            x_axis = check_unit_vector(self.x_axis, "Panel.x_axis")
            if abs(float(x_axis @ normal)) > 1e-6:
                raise InputError(f"Panel.x_axis: must lie in the panel's plane (perpendicular to normal "
                                 f"{normal.tolist()}), got {np.asarray(self.x_axis).tolist()}")
            x_axis = x_axis - (x_axis @ normal) * normal
            x_axis /= np.linalg.norm(x_axis)
        object.__setattr__(self, "normal", frozen_array(normal))
        object.__setattr__(self, "x_axis", frozen_array(x_axis))
        try:
            tint = tuple(float(c) for c in self.tint)
        except (TypeError, ValueError):
            tint = ()
        if len(tint) != 3 or not all(0.0 <= c <= 1.0 for c in tint):
            raise InputError(f"Panel.tint: expected 3 numbers (B, G, R) in [0, 1], got {self.tint!r}")
        object.__setattr__(self, "tint", tint)
        if not isinstance(self.name, str):
            raise InputError(f"Panel.name: expected a str, got {type(self.name).__name__}")

    @property
    def y_axis(self) -> np.ndarray:
        """(3,) unit in-plane axis, ``normal x x_axis`` (down on a fronto-parallel panel)."""
        return np.cross(self.normal, self.x_axis)

    @property
    def scene_from_panel(self) -> Pose:
        """The panel's frame (origin at its centre, z along ``normal``) in the scene, metres."""
        return Pose(np.column_stack([self.x_axis, self.y_axis, self.normal]), self.centre)

    def corners(self) -> np.ndarray:
        """(4, 3) corners in the scene frame, metres: (-x, -y), (+x, -y), (+x, +y), (-x, +y)."""
        w, h = self.width_m / 2, self.height_m / 2
        local = np.array([[-w, -h, 0.0], [w, -h, 0.0], [w, h, 0.0], [-w, h, 0.0]])
        return self.scene_from_panel.apply(local)

    def texture(self, u: ArrayLike, v: ArrayLike) -> np.ndarray:
        """Reflectance (0.075 to 0.925) at in-plane coordinates, metres from the centre.

        Parameters
        ----------
        u, v : array_like
            Coordinates along ``x_axis`` and ``y_axis``, metres (any shape, the same).

        Returns
        -------
        ndarray of float32
            Same shape as ``u``.
        """
        u = np.asarray(u, dtype=np.float32)
        v = np.asarray(v, dtype=np.float32)
        return texture(self.seed, self.feature_m, u.ravel(), v.ravel()).reshape(u.shape)

    def to_dict(self) -> dict:
        return {"name": self.name, "centre": self.centre.tolist(), "normal": self.normal.tolist(),
                "x_axis": self.x_axis.tolist(), "width_m": self.width_m, "height_m": self.height_m,
                "feature_m": self.feature_m, "seed": self.seed, "tint": list(self.tint)}

    @classmethod
    def from_dict(cls, data: dict) -> Panel:
        return cls(centre=data["centre"], width_m=data["width_m"], height_m=data["height_m"],
                   feature_m=data["feature_m"], seed=data["seed"], normal=data["normal"],
                   x_axis=data["x_axis"], tint=tuple(data.get("tint", (1.0, 1.0, 1.0))),
                   name=data.get("name", ""))


@dataclass(frozen=True, eq=False)
class DepthScene:
    """Panels in a common scene frame; along each ray the nearest panel hit is seen.

    Attributes
    ----------
    panels : tuple of Panel
        At least one. Their order breaks exact ties only.
    name : str
    """

    panels: tuple[Panel, ...]
    name: str = ""

    def __post_init__(self) -> None:
        if isinstance(self.panels, Panel):
            raise InputError("DepthScene.panels: expected a sequence of Panel, got a single Panel; wrap it in a tuple")
        try:
            panels = tuple(self.panels)
        except TypeError:
            raise InputError(f"DepthScene.panels: expected a sequence of Panel, got "
                             f"{type(self.panels).__name__}") from None
        if not panels:
            raise InputError("DepthScene.panels: a scene needs at least one panel, got none")
        if len(panels) > MAX_PANELS:
            raise InputError(f"DepthScene.panels: at most {MAX_PANELS} panels, got {len(panels)}")
        for i, p in enumerate(panels):
            if not isinstance(p, Panel):
                raise InputError(f"DepthScene.panels[{i}]: expected a Panel, got {type(p).__name__}")
        object.__setattr__(self, "panels", panels)
        if not isinstance(self.name, str):
            raise InputError(f"DepthScene.name: expected a str, got {type(self.name).__name__}")

    def __len__(self) -> int:
        return len(self.panels)

    def to_dict(self) -> dict:
        return {"name": self.name, "panels": [p.to_dict() for p in self.panels]}

    @classmethod
    def from_dict(cls, data: dict) -> DepthScene:
        return cls(tuple(Panel.from_dict(p) for p in data["panels"]), data.get("name", ""))


@functools.lru_cache(maxsize=512)
def waves(seed: int, feature_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(2, K) wave vectors (radians per metre), (K,) phases and (K,) amplitudes, float32.

    Wavelengths are stratified over [2, 2 * _WAVE_SPAN] feature sizes on a log scale and
    orientations over [0, pi), each with a random jitter, so every scale and direction is
    present; the amplitudes give the sum unit variance.
    """
    rng = np.random.default_rng([seed, 0x5CE7E])
    k = np.arange(_N_WAVES)
    wavelength = 2.0 * feature_m * _WAVE_SPAN ** ((k + rng.uniform(size=_N_WAVES)) / _N_WAVES)
    theta = np.pi * (k + rng.uniform(size=_N_WAVES)) / _N_WAVES
    theta = theta[rng.permutation(_N_WAVES)]
    phase = rng.uniform(0.0, 2 * np.pi, _N_WAVES)
    kvec = (2 * np.pi / wavelength) * np.vstack([np.cos(theta), np.sin(theta)])
    amp = np.full(_N_WAVES, math.sqrt(2.0 / _N_WAVES))  # equal: _texture relies on it
    out = (kvec.astype(np.float32), phase.astype(np.float32), amp.astype(np.float32))
    for a in out:
        a.setflags(write=False)
    return out


def texture(seed: int, feature_m: float, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(N,) float32 reflectance at (N,) float32 in-plane coordinates."""
    kvec, phase, amp = waves(seed, feature_m)
    if u.size == 0:
        return np.zeros(0, dtype=np.float32)
    # Elementwise rather than BLAS: with inner dimensions of 2 and 32 BLAS gains nothing
    # and its threads stall when the machine is busy.
    arg = u[:, None] * kvec[0]
    arg += v[:, None] * kvec[1]
    arg += phase
    np.cos(arg, out=arg)
    s = arg.sum(axis=1) * amp[0]  # equal amplitudes
    return (_REFL_MID + _REFL_HALF * np.tanh(_TEXTURE_GAIN * s)).astype(np.float32)


def feature_for(camera: CameraModel | StereoRig, depth_m: float, *, feature_px: float = 4.0) -> float:
    """The ``feature_m`` that projects to ``feature_px`` pixels at ``depth_m`` (image centre).

    Parameters
    ----------
    camera : CameraModel or StereoRig
        For a rig, the left camera.
    depth_m : float
        Depth of the surface, metres.
    feature_px : float
        Wanted feature size in pixels; 3 to 6 suits block matchers. Below 2 the texture aliases.

    Returns
    -------
    float
        ``feature_px * depth_m / f``, metres (``f`` the mean of fx and fy).

    Raises
    ------
    InputError
        On a wrong type or a non-positive number.
    """
    camera = left_camera_of(camera, "camera")
    depth_m = check_number(depth_m, "depth_m", low=0.0, low_open=True)
    feature_px = check_number(feature_px, "feature_px", low=0.0, low_open=True)
    return feature_px * depth_m / (0.5 * (camera.fx + camera.fy))


def left_camera_of(value: object, name: str) -> CameraModel:
    if isinstance(value, StereoRig):
        return value.left
    if not isinstance(value, CameraModel):
        raise InputError(f"{name}: expected a CameraModel or a StereoRig, got {type(value).__name__}")
    return value


def _field(camera: CameraModel, R: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """Normalised coordinates (x/z, y/z) of the camera's corner rays within
    _MAX_LAYOUT_ANGLE_DEG of its axis, (N, 2), in the frame ``R @ camera frame`` (default
    the camera's), and the camera's focal length (mean of fx, fy)."""
    rays, valid = ray_map(camera)
    rays = rays.reshape(-1, 3).astype(np.float64)
    cos_max = math.cos(math.radians(_MAX_LAYOUT_ANGLE_DEG))
    usable = valid.ravel() & (rays[:, 2] >= cos_max * np.linalg.norm(rays, axis=1))
    rays = rays[usable]
    if R is not None:
        rays = rays @ np.asarray(R).T
        rays = rays[rays[:, 2] > 0.1]
    if not len(rays):  # pragma: no cover - a CameraModel always sees along its axis
        raise InputError("camera: no pixel of this camera can be un-projected")
    return rays[:, :2] / rays[:, 2:], 0.5 * (camera.fx + camera.fy)


def _tints(n: int) -> list[tuple[float, float, float]]:
    """``n`` distinct soft colours (B, G, R), hues spread by the golden ratio."""
    out = []
    for i in range(n):
        r, g, b = colorsys.hsv_to_rgb((0.61803398875 * i) % 1.0, 0.45, 1.0)
        out.append((b, g, r))
    return out


def depth_scene(rig: StereoRig, *, ranges_m: Sequence[float] = (1, 2, 3, 4, 5, 6, 7, 8, 9, 10),
                back_wall: float | None = 1.5, feature_px: float = 4.0, margin_px: float = 8.0,
                rect: Rectification | None = None, seed: int = 0) -> DepthScene:
    """The standard depth test scene: one flat strip per range, side by side, and a back wall.

    The strips face the rectified left camera (the left camera turned by ``R1``, under a
    degree for a well-built rig), so in the frame where depth maps are measured each strip
    has exactly its range as depth and one disparity, ``f * baseline / range``. They stand
    side by side across the rectified left image, each covering an equal share of its width
    and its full height (and the full height of the raw left image), nearest on the left:
    the right camera sees near things shifted left, so no strip hides any part of another
    in either view. The first strip starts ``N + margin_px`` pixels from the left edge,
    where ``N`` is the nearest range's disparity rounded up to a multiple of 16 (a
    matcher's ``numDisparities``, which leaves that many columns unmatched on the left),
    so both cameras see all of it and a matcher can match all of it; the last one ends
    ``margin_px`` from the right edge. The back wall fills the rest of both views. For a
    vertical rig the strips are stacked top to bottom instead, nearest at the top.

    Parameters
    ----------
    rig : StereoRig
    ranges_m : sequence of float
        Depths of the strips in the rectified left frame, metres (any order; laid out
        nearest first). Panel ``i`` of the result is at ``ranges_m[i]``.
    back_wall : float or None
        Depth of the wall behind everything, as a multiple (> 1) of the largest range; it
        covers the left camera's whole field. None: no wall (the margins then see nothing).
    feature_px : float
        Texture feature size at each panel's depth, pixels, in whichever of the raw left and
        the rectified images shows it smaller (the one with the shorter focal length;
        :func:`feature_for`).
    margin_px : float
        Margins, pixels (see above).
    rect : Rectification, optional
        The calibrated rectification the layout is made for; default
        ``rectify_calibrated(rig)`` (alpha 0).
    seed : int
        Seeds the panels' textures.

    Returns
    -------
    DepthScene
        Scene frame = left camera frame. Panels named ``"range 5 m"``, ..., then
        ``"back wall"``; each strip has its own tint for colour renders.

    Raises
    ------
    InputError
        On bad arguments, or when the strips do not fit: the nearest range's disparity
        leaves no room, or the strips would be narrower than 8 pixels.
    """
    check_type(rig, StereoRig, "rig")
    if isinstance(ranges_m, (str, bytes)) or not isinstance(ranges_m, (Sequence, np.ndarray)):
        raise InputError(f"ranges_m: expected a sequence of depths in metres, got {ranges_m!r}")
    ranges = [check_number(r, f"ranges_m[{i}]", low=0.0, low_open=True) for i, r in enumerate(ranges_m)]
    if not ranges:
        raise InputError("ranges_m: expected at least one depth, got none")
    if len(ranges) >= MAX_PANELS:
        raise InputError(f"ranges_m: at most {MAX_PANELS - 1} depths, got {len(ranges)}")
    if back_wall is not None:
        back_wall = check_number(back_wall, "back_wall", low=1.0, low_open=True)
    feature_px = check_number(feature_px, "feature_px", low=0.0, low_open=True)
    margin_px = check_number(margin_px, "margin_px", low=0.0)
    seed = check_seed(seed, "seed")
    if rect is None:
        rect = rectify_calibrated(rig)
    check_type(rect, Rectification, "rect")
    if not rect.has_metric_depth:
        raise InputError("rect: expected a calibrated (Bouguet) rectification, from rectify_calibrated")

    # Along axis k (x, or y for a vertical rig) the strips share the rectified image; the
    # other axis spans the raw left camera's field and the rectified image, whichever is wider.
    k = 1 if rect.vertical else 0
    f_k, c_k, size_k = float(rect.P1[k, k]), float(rect.P1[k, 2]), rect.image_size.cv[k]
    other = 1 - k
    f_o, c_o, size_o = float(rect.P1[other, other]), float(rect.P1[other, 2]), rect.image_size.cv[other]
    nearest = min(ranges)
    d_near = float(rect.P1[k, 2] - rect.P2[k, 2] - rect.P2[k, 3] / nearest)  # pixels
    lead = 16.0 * math.ceil(abs(d_near) / 16.0 - 1e-9) + margin_px
    lo, hi = -0.5, size_k - 0.5
    b0, b1 = (lo + lead, hi - margin_px) if d_near >= 0 else (lo + margin_px, hi - lead)
    strip_px = (b1 - b0) / len(ranges)
    if strip_px < 8.0:
        raise InputError(
            f"ranges_m: {len(ranges)} strips do not fit in the {rect.image_size} rectified image: the nearest "
            f"range ({nearest:g} m) has a disparity of {abs(d_near):.0f} px, and {lead:.0f} px are kept free for "
            f"it; the strips would be {max(strip_px, 0.0):.1f} px wide (at least 8 needed). Use fewer or farther ranges"
        )
    xy_raw, _ = _field(rig.left, rect.R1)  # raw left view, rectified-frame normalised coordinates

    def span(axis: int, f: float, c: float, size: int) -> tuple[float, float]:
        a = min(float(xy_raw[:, axis].min()), (-0.5 - c) / f)
        b = max(float(xy_raw[:, axis].max()), (size - 0.5 - c) / f)
        pad = 0.05 * (b - a)
        return a - pad, b + pad

    o_lo, o_hi = span(other, f_o, c_o, size_o)
    f_texture = min(0.5 * (rig.left.fx + rig.left.fy), f_k)
    to_left = rect.R1.T  # rectified-left frame to left (scene) frame
    seeds = np.random.default_rng([seed, 0xDE]).integers(0, 2**31, size=len(ranges) + 1)
    tints = _tints(len(ranges))
    order = np.argsort(ranges, kind="stable")
    slot = np.empty(len(ranges), dtype=int)
    slot[order] = np.arange(len(ranges)) if d_near >= 0 else np.arange(len(ranges))[::-1]

    def panel(z: float, k_lo: float, k_hi: float, o_lo: float, o_hi: float, **kw) -> Panel:
        lo_hi = {k: (k_lo, k_hi), other: (o_lo, o_hi)}
        centre = np.array([0.5 * (lo_hi[0][0] + lo_hi[0][1]) * z, 0.5 * (lo_hi[1][0] + lo_hi[1][1]) * z, z])
        return Panel(centre=to_left @ centre, width_m=(lo_hi[0][1] - lo_hi[0][0]) * z,
                     height_m=(lo_hi[1][1] - lo_hi[1][0]) * z, feature_m=feature_px * z / f_texture,
                     normal=to_left[:, 2], x_axis=to_left[:, 0], **kw)

    panels = []
    for i, z in enumerate(ranges):
        a0 = (b0 + slot[i] * strip_px - c_k) / f_k
        a1 = (b0 + (slot[i] + 1) * strip_px - c_k) / f_k
        panels.append(panel(z, a0, a1, o_lo, o_hi, seed=int(seeds[i]), tint=tints[i], name=f"range {z:g} m"))
    if back_wall is not None:
        k_lo, k_hi = span(k, f_k, c_k, size_k)
        panels.append(panel(back_wall * max(ranges), k_lo, k_hi, o_lo, o_hi, seed=int(seeds[-1]), name="back wall"))
    return DepthScene(tuple(panels), name="depth ranges " + ", ".join(f"{r:g}" for r in ranges) + " m")


def plane_scene(camera: CameraModel | StereoRig, depth_m: float, *, tilt_deg: float = 0.0,
                tilt_axis: ArrayLike = (0.0, 1.0, 0.0), feature_px: float = 4.0, seed: int = 0) -> DepthScene:
    """One textured plane filling the camera's view: fronto-parallel, or tilted.

    Parameters
    ----------
    camera : CameraModel or StereoRig
        The camera (a rig's left camera) whose view the plane fills; the scene frame is
        its frame.
    depth_m : float
        Where the plane crosses the optical axis, metres.
    tilt_deg : float
        Rotation of the plane about ``tilt_axis`` through that point, degrees, below 80.
        0: fronto-parallel, depth ``depth_m`` at every pixel. About the default vertical
        axis a positive tilt moves the right side of the image away.
    tilt_axis : (3,) array_like
        Axis of the tilt, camera frame (default y: the plane turns left-right).
    feature_px : float
        Texture feature size in the image at the plane's farthest point in view, pixels
        (nearer parts show coarser texture).
    seed : int
        Seeds the texture.

    Returns
    -------
    DepthScene
        One panel, large enough that every ray of the view (out to 80 degrees off the
        axis) hits it.

    Raises
    ------
    InputError
        On bad arguments, or when the tilted plane reaches its horizon inside the view.
    """
    cam = left_camera_of(camera, "camera")
    depth_m = check_number(depth_m, "depth_m", low=0.0, low_open=True)
    tilt = math.radians(check_number(tilt_deg, "tilt_deg", low=-80.0, high=80.0, low_open=True, high_open=True))
    axis = check_unit_vector(tilt_axis, "tilt_axis")
    feature_px = check_number(feature_px, "feature_px", low=0.0, low_open=True)
    seed = check_seed(seed, "seed")
    R = rotation_about(axis, tilt) if tilt != 0 else np.eye(3)
    normal, x_axis = R[:, 2], R[:, 0]
    centre = np.array([0.0, 0.0, depth_m])
    xy, f = _field(cam)
    rays = np.column_stack([xy, np.ones(len(xy))])
    denom = rays @ normal
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = (centre @ normal) / denom
    if not np.all(np.isfinite(lam) & (lam > 0)) or np.max(lam) > 1000 * depth_m:
        raise InputError(f"tilt_deg: at {tilt_deg:g} degrees the plane reaches its horizon inside the camera's view; "
                         "use a smaller tilt")
    points = rays * lam[:, None] - centre
    half_w = 1.05 * float(np.max(np.abs(points @ x_axis)))
    half_h = 1.05 * float(np.max(np.abs(points @ np.cross(normal, x_axis))))
    z_far = float(np.max(lam))  # the rays have z = 1: lam is the depth
    feature_m = feature_px * z_far / f
    name = f"plane at {depth_m:g} m" + (f", tilted {tilt_deg:g} deg" if tilt != 0 else "")
    panel = Panel(centre=centre, width_m=2 * half_w, height_m=2 * half_h, feature_m=feature_m, seed=seed,
                  normal=normal, x_axis=x_axis, name=name)
    return DepthScene((panel,), name=name)
