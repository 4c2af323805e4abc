"""A synthetic drive: the depth test scene swaying past a rig, frame after frame, with a knock.

The scene is :func:`epipolar.synth.scenes.depth_scene` (one textured strip per range and a
back wall). The rig sways sideways past it, ``x = amplitude · sin(2π k / period)``, so the
strips move across the view and the nearest obstacle per sector changes over time. From
frame ``knock_frame`` on, the right camera is turned by ``knock_deg`` about an axis of its
own (its x axis: a pitch, by default) while the rig file still says the old pose: the
health check must notice, and must not before.

:func:`render_drive` writes ``left/left_000000.png`` ... and ``right/right_000000.png`` ...,
numbered so that :func:`epipolar.sources.pairs.pair_files` pairs them, and ``drive.json``
with the truth.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from epipolar.core.checks import check_int, check_real
from epipolar.core.files import atomic_write_text, write_image
from epipolar.core.geometry import Pose, rotation_about
from epipolar.stereo.rig import StereoRig
from epipolar.synth.options import RenderOptions, check_type

__all__ = ["DRIVE_FORMAT", "render_drive", "SyntheticDrive"]


DRIVE_FORMAT = "epipolar.synth-drive/1"


@dataclass(frozen=True, kw_only=True)
class SyntheticDrive:
    """A rendered drive and its truth.

    Attributes
    ----------
    rig : StereoRig
        The rig as its file says (the right camera's true pose differs from ``knock_frame`` on).
    n_frames : int
    offsets_m : (N,) ndarray
        The rig's sideways position per frame, metres.
    knock_frame : int or None
        The first frame with the right camera turned; None for no knock.
    knock_deg : float
    folder : Path
        Holds ``left/``, ``right/`` and ``drive.json``.
    """

    rig: StereoRig
    n_frames: int
    offsets_m: np.ndarray = field(repr=False)
    knock_frame: int | None
    knock_deg: float
    folder: Path

    @property
    def left_dir(self) -> Path:
        return self.folder / "left"

    @property
    def right_dir(self) -> Path:
        return self.folder / "right"

    def left_path(self, k: int) -> Path:
        return self.left_dir / f"left_{k:06d}.png"

    def right_path(self, k: int) -> Path:
        return self.right_dir / f"right_{k:06d}.png"


def render_drive(rig: StereoRig, out_dir: str | os.PathLike, *, n_frames: int = 300, knock_frame: int | None = None,
                 knock_deg: float = 0.4, knock_axis: Sequence[float] = (1.0, 0.0, 0.0), amplitude_m: float = 0.1,
                 period_frames: float = 60.0, ranges_m: Sequence[float] = (1, 2, 4, 8), supersample: int = 1,
                 noise_sigma: float = 1.0, color: bool = True, seed: int = 0) -> SyntheticDrive:
    """Render a drive past the depth scene (see the module) and write it as numbered image pairs.

    Parameters
    ----------
    rig : StereoRig
    out_dir : path
        Created if missing; ``left/``, ``right/`` and ``drive.json`` are written into it.
    n_frames : int
    knock_frame : int, optional
        From this frame on, the right camera is turned by ``knock_deg`` about ``knock_axis``
        (its own frame; default x: a pitch). None: no knock.
    knock_deg : float
    knock_axis : (3,) array_like
    amplitude_m, period_frames : float
        The sideways sway, metres, and its period, frames.
    ranges_m : sequence of float
        The strips' depths (:func:`epipolar.synth.scenes.depth_scene`).
    supersample : int
        Samples per pixel along each axis.
    noise_sigma : float
        Gaussian noise per image, grey levels.
    color : bool
        BGR images (each strip its tint) or grey.
    seed : int
        Seeds the textures and the noise.

    Returns
    -------
    SyntheticDrive

    Raises
    ------
    InputError
        On bad arguments.
    """
    from epipolar.synth.scenes import depth_scene
    from epipolar.synth.trace import render_scene

    check_type(rig, StereoRig, "rig")
    n = check_int(n_frames, "n_frames", low=1, high=1_000_000)
    if knock_frame is not None:
        knock_frame = check_int(knock_frame, "knock_frame", low=0)
    knock_deg = check_real(knock_deg, "knock_deg")
    amplitude_m = check_real(amplitude_m, "amplitude_m", low=0.0)
    period_frames = check_real(period_frames, "period_frames", low=0.0, low_open=True)
    options = RenderOptions(supersample=check_int(supersample, "supersample", low=1, high=8),
                            noise_sigma=check_real(noise_sigma, "noise_sigma", low=0.0, high=255.0))
    scene = depth_scene(rig, ranges_m=ranges_m, seed=seed)
    knocked = Pose(rotation_about(np.asarray(knock_axis, dtype=float), math.radians(knock_deg)) @ rig.right_from_left.R,
                   rig.right_from_left.t)
    folder = Path(out_dir)
    offsets = amplitude_m * np.sin(2.0 * math.pi * np.arange(n) / period_frames)
    drive = SyntheticDrive(rig=rig, n_frames=n, offsets_m=offsets, knock_frame=knock_frame, knock_deg=knock_deg,
                           folder=folder)
    for k in range(n):
        left_from_scene = Pose(np.eye(3), np.array([-offsets[k], 0.0, 0.0]))
        right_from_left = knocked if knock_frame is not None and k >= knock_frame else rig.right_from_left
        left = render_scene(rig.left, scene, camera_from_scene=left_from_scene, options=options,
                            rng=np.random.default_rng([seed, k, 0]), color=bool(color))
        right = render_scene(rig.right, scene, camera_from_scene=right_from_left @ left_from_scene, options=options,
                             rng=np.random.default_rng([seed, k, 1]), color=bool(color))
        write_image(drive.left_path(k), left)
        write_image(drive.right_path(k), right)
    atomic_write_text(folder / "drive.json", json.dumps({
        "format": DRIVE_FORMAT, "n_frames": n, "knock_frame": knock_frame, "knock_deg": knock_deg,
        "knock_axis": [float(v) for v in knock_axis], "offsets_m": [float(v) for v in offsets],
        "ranges_m": [float(r) for r in ranges_m], "seed": seed}, indent=1) + "\n")
    return drive
