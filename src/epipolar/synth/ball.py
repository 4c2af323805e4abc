"""A moving coloured ball rendered through a rig: the tracker's ground truth.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from epipolar.core.camera import CameraModel
from epipolar.core.checks import check_int
from epipolar.core.errors import InputError
from epipolar.core.files import atomic_write_bytes, encode_image
from epipolar.stereo.rig import StereoRig
from epipolar.synth.calibration_sets import output_folder, to_json, truth_rig_to_dict
from epipolar.synth.markers import render_marker
from epipolar.synth.options import RenderOptions, check_number, check_type
from epipolar.synth.rays import ray_map, sample_weights

__all__ = ["ball_trajectory", "BALL_TRUTH_FORMAT", "BallSequence", "render_ball", "render_ball_sequence"]


__all__ += ["BALL_TRUTH_FORMAT", "BallSequence", "ball_trajectory", "render_ball", "render_ball_sequence",
            "render_marker"]

BALL_TRUTH_FORMAT = "epipolar.synth-ball-truth/1"

# Light for the ball's shading: from above left of the camera, towards the scene (camera frame).
_BALL_LIGHT = np.array([-0.35, -0.6, 1.0]) / np.linalg.norm([-0.35, -0.6, 1.0])

_BALL_AMBIENT = 0.55  # shade = ambient + (1 - ambient) * max(0, -n . light)

_BALL_MARGIN_PX = 2.0


def ball_trajectory(n_frames: int, *, fps: float = 30.0, near_m: float = 2.0, far_m: float = 3.0,
                    centre_x_m: float = 0.2, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A smooth 3-D path through ``near_m .. far_m`` in front of a camera: the truth of a ball.

    The range (z) goes from ``near_m`` to ``far_m`` over the sequence (half a cosine), while
    x and y swing sinusoidally (±0.3 m about ``centre_x_m``, ±0.12 m about 0.05 m) with
    periods and phases drawn from ``seed``. Peak speed is about 2 m/s and peak
    acceleration about 6 m/s² at 30 frames per second over one second.

    Parameters
    ----------
    n_frames : int
        At least 2.
    fps : float
        Frames per second.
    near_m, far_m : float
        Range at the first and at the last frame, metres.
    centre_x_m : float
        Middle of the sideways swing, metres (0.2 m: midway between the cameras of a 0.4 m rig).
    seed : int

    Returns
    -------
    times_s : (N,) ndarray
        ``frame / fps``, seconds.
    centres_m : (N, 3) ndarray
        Ball centre in the (left) camera frame, metres.

    Raises
    ------
    InputError
        On bad arguments.
    """
    check_int(n_frames, "n_frames", low=2)
    fps = check_number(fps, "fps", low=0.0, low_open=True)
    near_m = check_number(near_m, "near_m", low=0.0, low_open=True)
    far_m = check_number(far_m, "far_m", low=0.0, low_open=True)
    centre_x_m = check_number(centre_x_m, "centre_x_m")
    rng = np.random.default_rng([int(seed), 7])
    t = np.arange(int(n_frames)) / fps
    duration = max(t[-1], 1e-9)
    period_x, period_y = rng.uniform(0.9, 1.4) * max(duration, 1.0), rng.uniform(1.2, 2.0) * max(duration, 1.0)
    phase_x, phase_y = rng.uniform(0, 2 * np.pi, 2)
    z = near_m + (far_m - near_m) * 0.5 * (1.0 - np.cos(np.pi * t / duration))
    x = centre_x_m + 0.3 * np.sin(2 * np.pi * t / period_x + phase_x)
    y = 0.05 + 0.12 * np.sin(2 * np.pi * t / period_y + phase_y)
    return t, np.column_stack([x, y, z])


def render_ball(camera: CameraModel, centre_cam: ArrayLike, radius_m: float, background: np.ndarray, *,
                color_bgr: tuple[float, float, float] = (0.12, 0.12, 0.85), supersample: int = 4,
                black_level: float = 25.0, white_level: float = 225.0) -> np.ndarray:
    """Draw a shaded sphere into an image, exactly: each supersample ray is intersected with it.

    The pixels near the sphere's outline get ``supersample`` × ``supersample`` rays (the
    bilinear interpolation of the camera's exact corner rays, as :func:`render_board`
    traces them); a pixel is the mean over its samples of the ball's shaded colour where a
    ray hits the sphere and of ``background`` where it does not. The shading is Lambertian
    under a light from the camera's upper left with an ambient part of 0.55, so the ball
    keeps its hue and saturation and varies in brightness, as a real one does.

    Parameters
    ----------
    camera : CameraModel
        Any lens model.
    centre_cam : (3,) array_like
        Centre of the sphere, camera frame, metres; must be in front of the camera.
    radius_m : float
        Radius, metres, smaller than the distance to the centre.
    background : (H, W, 3) uint8 or float ndarray
        What the camera sees behind the ball (``camera.image_size``); not modified.
    color_bgr : (3,) tuple of float
        Reflectance of the ball in blue, green, red, each in [0, 1].
    supersample : int
        Samples per pixel along each axis, 1 to 16.
    black_level, white_level : float
        Grey levels of reflectance 0 and 1 (as :class:`RenderOptions`).

    Returns
    -------
    (H, W, 3) float32 ndarray
        The image in grey levels, not yet rounded (add noise, then round).

    Raises
    ------
    InputError
        On bad arguments.
    """
    check_type(camera, CameraModel, "camera")
    centre = np.asarray(centre_cam, dtype=np.float64).reshape(-1)
    if centre.shape != (3,) or not np.all(np.isfinite(centre)):
        raise InputError(f"centre_cam: expected 3 finite numbers, metres, got {centre_cam!r}")
    radius_m = check_number(radius_m, "radius_m", low=0.0, low_open=True)
    distance = float(np.linalg.norm(centre))
    if distance <= radius_m or centre[2] <= 0:
        raise InputError(f"centre_cam: the ball (radius {radius_m:g} m) must be in front of the camera, "
                         f"its centre is at {centre.tolist()} m")
    h, w = camera.image_size.shape
    bg = np.asarray(background)
    if bg.shape != (h, w, 3):
        raise InputError(f"background: expected a {w}x{h} colour image (shape {(h, w, 3)}), got shape {bg.shape}")
    check_int(supersample, "supersample", low=1, high=16)
    try:
        color = np.array([float(c) for c in color_bgr], dtype=np.float64)
    except (TypeError, ValueError):
        color = np.zeros(0)
    if color.shape != (3,) or not np.all((color >= 0) & (color <= 1)):
        raise InputError(f"color_bgr: expected 3 numbers (B, G, R) in [0, 1], got {color_bgr!r}")
    image = bg.astype(np.float32, copy=True)

    rays, ray_ok = ray_map(camera)
    # Pixels with a corner ray within the ball's angular radius (plus a margin) are drawn.
    direction = centre / distance
    alpha = math.asin(radius_m / distance) + _BALL_MARGIN_PX / camera.fx
    near = (rays @ direction.astype(np.float32) >= math.cos(alpha)) & ray_ok
    touched = near[:-1, :-1] | near[1:, :-1] | near[:-1, 1:] | near[1:, 1:]
    idx = np.argwhere(touched)
    if not len(idx):
        return image
    r, c = idx[:, 0], idx[:, 1]
    weights = sample_weights(int(supersample))
    corners = np.stack([rays[r, c], rays[r, c + 1], rays[r + 1, c], rays[r + 1, c + 1]], axis=1).astype(np.float64)
    d = np.einsum("sk,mkc->msc", weights, corners)  # (m, S, 3), not unit length
    dd = np.einsum("msc,msc->ms", d, d)
    dc = d @ centre
    disc = dc * dc - dd * (distance * distance - radius_m * radius_m)
    hit = (disc >= 0) & (dc > 0)
    lam = np.where(hit, (dc - np.sqrt(np.maximum(disc, 0.0))) / np.maximum(dd, 1e-300), 0.0)
    normal = (lam[..., None] * d - centre) / radius_m
    shade = _BALL_AMBIENT + (1.0 - _BALL_AMBIENT) * np.maximum(0.0, -(normal @ _BALL_LIGHT))
    level = black_level + (white_level - black_level) * color[None, None, :] * shade[..., None]  # (m, S, 3)
    n = weights.shape[0]
    covered = hit.sum(axis=1)  # samples on the ball, per pixel
    ball_sum = np.where(hit[..., None], level, 0.0).sum(axis=1)  # (m, 3)
    image[r, c] = ((ball_sum + (n - covered)[:, None] * image[r, c]) / n).astype(np.float32)
    return image


@dataclass(frozen=True, eq=False, kw_only=True)
class BallSequence:
    """A rendered stereo sequence of a moving ball, and its truth.

    Attributes
    ----------
    rig : StereoRig
    radius_m : float
    color_bgr : (3,) tuple of float
        Reflectance of the ball (B, G, R).
    times_s : (N,) ndarray
        Frame times, seconds.
    centres_m : (N, 3) ndarray
        True ball centre per frame, **left camera frame**, metres.
    visible_left, visible_right : (N,) bool ndarray
        Whether the ball was drawn in each view (False on frames hidden on purpose).
    left, right : tuple of (H, W, 3) uint8 ndarray
        The frames, BGR.
    folder : Path or None
        Where ``left_000.png``, ``right_000.png``, ... and ``truth.json`` were written.
    """

    rig: StereoRig
    radius_m: float
    color_bgr: tuple[float, float, float]
    times_s: np.ndarray
    centres_m: np.ndarray
    visible_left: np.ndarray
    visible_right: np.ndarray
    left: tuple[np.ndarray, ...] = field(repr=False)
    right: tuple[np.ndarray, ...] = field(repr=False)
    folder: Path | None = None

    def __len__(self) -> int:
        return len(self.times_s)

    @property
    def pairs(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """``(left, right)`` per frame."""
        return list(zip(self.left, self.right, strict=True))

    def to_dict(self) -> dict:
        return {
            "format": BALL_TRUTH_FORMAT,
            **truth_rig_to_dict(self.rig),
            "radius_m": self.radius_m,
            "color_bgr": list(self.color_bgr),
            "frames": [
                {"left": f"left_{i:03d}.png", "right": f"right_{i:03d}.png", "time_s": float(t),
                 "centre_left_m": c.tolist(), "visible_left": bool(vl), "visible_right": bool(vr)}
                for i, (t, c, vl, vr) in enumerate(zip(self.times_s, self.centres_m, self.visible_left,
                                                        self.visible_right, strict=True))
            ],
        }


def render_ball_sequence(rig: StereoRig, *, n_frames: int = 30, fps: float = 30.0, radius_m: float = 0.02,
                         color_bgr: tuple[float, float, float] = (0.12, 0.12, 0.85),
                         centres_m: np.ndarray | None = None, near_m: float = 2.0, far_m: float = 3.0,
                         background_m: float = 4.0, hidden_left: Sequence[int] = (),
                         hidden_right: Sequence[int] = (), supersample: int = 4, noise_sigma: float = 2.0,
                         seed: int = 0, out_dir: str | os.PathLike | None = None) -> BallSequence:
    """Render a ball moving in front of a textured wall, through both cameras of a rig.

    The wall is :func:`epipolar.synth.scenes.plane_scene` at ``background_m`` (grey texture, rendered
    once per camera); each frame draws the ball exactly (:func:`render_ball`) at its true
    centre (``right_from_left`` applied for the right camera) and adds fresh Gaussian noise.

    Parameters
    ----------
    rig : StereoRig
    n_frames : int
        Frames, when ``centres_m`` is not given.
    fps : float
        Frames per second: frame ``i`` is at ``i / fps`` seconds.
    radius_m : float
        Ball radius, metres (0.02: a 4 cm ball).
    color_bgr : (3,) tuple of float
        Ball reflectance (B, G, R), default red.
    centres_m : (N, 3) array_like, optional
        Ball centres, left camera frame, metres. Default :func:`ball_trajectory` from
        ``near_m`` to ``far_m`` (with its sideways swing centred between the cameras).
    near_m, far_m : float
        Range of the default trajectory, metres.
    background_m : float
        Distance of the textured wall, metres.
    hidden_left, hidden_right : sequence of int
        Frames on which the ball is not drawn in that view (lost-and-found tests).
    supersample : int
        Samples per pixel along each axis for the ball's outline (the wall uses 2).
    noise_sigma : float
        Gaussian noise per frame, grey levels.
    seed : int
        Seeds the trajectory, the wall's texture and the noise.
    out_dir : path, optional
        Also write ``left_000.png``, ``right_000.png``, ... and ``truth.json`` there.

    Returns
    -------
    BallSequence

    Raises
    ------
    InputError
        On bad arguments, or when a ball centre is not in front of both cameras.
    """
    from epipolar.synth.scenes import plane_scene
    from epipolar.synth.trace import render_scene  # scene imports this module

    check_type(rig, StereoRig, "rig")
    noise_sigma = check_number(noise_sigma, "noise_sigma", low=0.0, high=255.0)
    background_m = check_number(background_m, "background_m", low=0.0, low_open=True)
    if centres_m is None:
        times, centres = ball_trajectory(n_frames, fps=fps, near_m=near_m, far_m=far_m,
                                         centre_x_m=0.5 * float(rig.right_from_left.inverse().t[0]), seed=seed)
    else:
        centres = np.asarray(centres_m, dtype=np.float64)
        if centres.ndim != 2 or centres.shape[1] != 3 or len(centres) < 1 or not np.all(np.isfinite(centres)):
            raise InputError(f"centres_m: expected an (N, 3) array of finite positions, metres, got shape "
                             f"{centres.shape}")
        times = np.arange(len(centres)) / check_number(fps, "fps", low=0.0, low_open=True)
    n = len(centres)
    visible = []
    for name, hidden in (("hidden_left", hidden_left), ("hidden_right", hidden_right)):
        mask = np.ones(n, dtype=bool)
        for i in hidden:
            check_int(i, name, low=0, high=n - 1, what=f"frame numbers from 0 to {n - 1}")
            mask[int(i)] = False
        visible.append(mask)
    scene = plane_scene(rig, background_m, seed=seed)
    wall_options = RenderOptions(supersample=2)
    walls = (render_scene(rig.left, scene, options=wall_options, color=True),
             render_scene(rig.right, scene, camera_from_scene=rig.right_from_left, options=wall_options, color=True))
    rng = np.random.default_rng([int(seed), 11])
    frames: tuple[list, list] = ([], [])
    for i, centre in enumerate(centres):
        for side, (camera, wall) in enumerate(((rig.left, walls[0]), (rig.right, walls[1]))):
            c = centre if side == 0 else rig.right_from_left.apply(centre)[0]
            if visible[side][i]:
                image = render_ball(camera, c, radius_m, wall, color_bgr=color_bgr, supersample=supersample)
            else:
                image = wall.astype(np.float32)
            if noise_sigma > 0:
                image = image + rng.normal(0.0, noise_sigma, image.shape).astype(np.float32)
            frames[side].append(np.clip(np.rint(image), 0, 255).astype(np.uint8))
    result = BallSequence(rig=rig, radius_m=float(radius_m), color_bgr=(float(color_bgr[0]), float(color_bgr[1]),
                                                                        float(color_bgr[2])), times_s=times,
                          centres_m=centres,
                          visible_left=visible[0], visible_right=visible[1], left=tuple(frames[0]), right=tuple(frames[1]),
                          folder=None)
    if out_dir is None:
        return result
    folder = output_folder(out_dir)
    try:
        for i in range(n):
            for name, images in (("left", frames[0]), ("right", frames[1])):
                atomic_write_bytes(folder / f"{name}_{i:03d}.png", encode_image(images[i]))
        atomic_write_bytes(folder / "truth.json", to_json(result.to_dict()).encode())
    except OSError as exc:
        raise InputError(f"out_dir {str(folder)!r}: cannot write the frames ({exc.strerror})") from None
    import dataclasses

    return dataclasses.replace(result, folder=folder)
