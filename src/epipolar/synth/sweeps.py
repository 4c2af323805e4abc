"""Synthetic sweep videos: a board moved through stops in front of a camera or a rig, with motion blur
while it moves, and the truth of every frame.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from epipolar.core.camera import CameraModel, ImageSize
from epipolar.core.checks import check_int
from epipolar.core.errors import InputError
from epipolar.core.files import PathLike
from epipolar.core.geometry import Pose, rotation_about
from epipolar.targets.board import Board

if TYPE_CHECKING:
    from epipolar.stereo.rig import StereoRig

__all__ = ["render_stereo_sweep_videos", "render_sweep_video", "StereoSweepTruth", "SweepTruth"]


@dataclass(frozen=True)
class SweepTruth:
    """The truth of a synthetic sweep video.

    Attributes
    ----------
    path : Path
    camera : CameraModel
    board : Board
    poses : tuple of Pose
        ``cam_from_board`` of each frame.
    still : (N,) bool ndarray
        Frames of a pause (the board does not move).
    motion_px : (N,) ndarray
        True mean corner motion since the previous frame (the blur length), pixels.
    fps : float
    """

    path: Path
    camera: CameraModel
    board: Board
    poses: tuple[Pose, ...] = field(repr=False)
    still: np.ndarray = field(repr=False)
    motion_px: np.ndarray = field(repr=False)
    fps: float = 10.0


def _slerp(Ra: np.ndarray, Rb: np.ndarray, s: float) -> np.ndarray:
    rvec = cv2.Rodrigues(Rb @ Ra.T)[0].ravel()
    angle = float(np.linalg.norm(rvec))
    if angle < 1e-12:
        return Ra
    return rotation_about(rvec / angle, s * angle) @ Ra


def _blur_motion(img: np.ndarray, prev_px: np.ndarray | None, px: np.ndarray) -> tuple[np.ndarray, float]:
    """Blur ``img`` along the board's motion since the previous frame; returns it and the motion (px)."""
    if prev_px is None or len(px) != len(prev_px) or len(px) == 0:
        return img, 0.0
    d = px - prev_px
    motion = float(np.linalg.norm(d, axis=1).mean())
    step = d.mean(axis=0)
    length = float(np.linalg.norm(step))
    if length >= 1.5:  # blur along the motion over the exposure (one frame interval)
        n = math.ceil(length) | 1
        k = np.zeros((n, n), np.float32)
        c, u = (n - 1) / 2, step / length
        for t in np.linspace(-c, c, 2 * n):
            k[round(c + t * u[1]), round(c + t * u[0])] = 1.0
        img = cv2.filter2D(img, -1, k / k.sum())
    return img, motion


def _write_frame(writer: cv2.VideoWriter, img: np.ndarray, prev_px: np.ndarray | None, px: np.ndarray,
                 rng: np.random.Generator, noise_sigma: float) -> float:
    """Blur a rendered frame along the board's motion, add its noise and write it; returns the motion (px)."""
    img, motion = _blur_motion(img, prev_px, px)
    noisy = img.astype(np.float32) + rng.normal(0.0, noise_sigma, img.shape).astype(np.float32)
    writer.write(np.clip(noisy + 0.5, 0, 255).astype(np.uint8))
    return motion


def _sweep_poses(stops: Sequence[Pose], hold_frames: int, move_frames: int) -> tuple[list[Pose], list[bool]]:
    """Poses of a sweep: a pause of ``hold_frames`` at each stop, eased moves between them."""
    poses, still = [], []
    for k, p in enumerate(stops):
        poses += [p] * hold_frames
        still += [True] * hold_frames
        if k + 1 < len(stops):
            q = stops[k + 1]
            for j in range(1, move_frames + 1):
                s = j / (move_frames + 1)
                s = 0.5 - 0.5 * math.cos(math.pi * s)  # ease in and out
                poses.append(Pose(_slerp(p.R, q.R, s), (1 - s) * p.t + s * q.t))
                still.append(False)
    return poses, still


def _check_counts(**counts: int) -> None:
    for name, v in counts.items():
        check_int(v, name, low=1)


def _video_writer(path: Path, fps: float, size: ImageSize) -> cv2.VideoWriter:
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), fps, size.cv, False)
    if not writer.isOpened():
        raise InputError(f"{path}: cannot write an MJPG video there")
    return writer


def render_sweep_video(camera: CameraModel, board: Board, path: PathLike, *, n_stops: int = 10, hold_frames: int = 4,
                       move_frames: int = 4, fps: float = 10.0, seed: int = 0, noise_sigma: float = 2.0,
                       supersample: int = 2) -> SweepTruth:
    """Render a board sweeping the view into a video file (MJPG AVI), with its truth.

    The board visits ``n_stops`` poses spread over the image, its tilts and distances
    (``synth.random_board_poses``), pausing ``hold_frames`` at each (still frames, fresh
    noise), moving between them over ``move_frames`` frames (smooth: slerp and linear
    translation) with motion blur along the motion, as a camera's exposure would make it.

    Parameters
    ----------
    camera : CameraModel
    board : Board
    path : str or os.PathLike
        The video file (``.avi``) to write.
    n_stops, hold_frames, move_frames : int
    fps : float
    seed : int
    noise_sigma : float
        Grey-level noise per frame.
    supersample : int

    Returns
    -------
    SweepTruth

    Raises
    ------
    InputError
        For counts below 1, or when the video cannot be written.
    """
    from epipolar.synth.boards import board_corners_px, random_board_poses, render_board
    from epipolar.synth.options import RenderOptions

    _check_counts(n_stops=n_stops, hold_frames=hold_frames, move_frames=move_frames)
    rng = np.random.default_rng(seed)
    stops = random_board_poses(camera, board, n_stops, rng=rng, max_tilt_deg=45.0, margin_px=15.0)
    poses, still = _sweep_poses(stops, hold_frames, move_frames)
    path = Path(path)
    writer = _video_writer(path, fps, camera.image_size)
    motion = np.zeros(len(poses))
    prev_px = None
    opts = RenderOptions(supersample=supersample, noise_sigma=0.0)
    try:
        for i, pose in enumerate(poses):
            _, px = board_corners_px(camera, board, pose)
            img = render_board(camera, board, pose, options=opts, rng=np.random.default_rng(seed))
            motion[i] = _write_frame(writer, img, prev_px, px, rng, noise_sigma)
            prev_px = px
    finally:
        writer.release()
    return SweepTruth(path, camera, board, tuple(poses), np.array(still), motion, fps)


@dataclass(frozen=True, kw_only=True)
class StereoSweepTruth:
    """The truth of a synthetic stereo sweep (two videos, frame ``i`` of each taken together).

    Attributes
    ----------
    left_path, right_path : Path
    rig : StereoRig
    board : Board
    poses : tuple of Pose
        ``left_from_board`` of each frame (the right view: ``rig.right_from_left @ pose``).
    still : (N,) bool ndarray
        Frames of a pause.
    motion_px : (N, 2) ndarray
        True mean corner motion since the previous frame, left and right, pixels.
    whole : (N, 2) bool ndarray
        The whole board is inside the image, left and right.
    fps : float
    """

    left_path: Path
    right_path: Path
    rig: object
    board: Board
    poses: tuple[Pose, ...] = field(repr=False)
    still: np.ndarray = field(repr=False)
    motion_px: np.ndarray = field(repr=False)
    whole: np.ndarray = field(repr=False)
    fps: float = 10.0


def render_stereo_sweep_videos(rig: StereoRig, board: Board, left_path: PathLike, right_path: PathLike, *,
                               n_stops: int = 8, hold_frames: int = 3,
                               move_frames: int = 3, fps: float = 10.0, seed: int = 0, noise_sigma: float = 2.0,
                               supersample: int = 1) -> StereoSweepTruth:
    """Render a board sweeping the views of a stereo rig into two videos (MJPG AVI), with the truth.

    As :func:`render_sweep_video`, for both cameras at once: the stops are poses both
    cameras see whole (``synth.random_stereo_board_poses``), the board pauses
    ``hold_frames`` at each and moves over ``move_frames`` between them, blurred along its
    motion in each view. Frame ``i`` of the two videos shows the same instant.

    Parameters
    ----------
    rig : StereoRig
    board : Board
    left_path, right_path : str or os.PathLike
        The two video files (``.avi``) to write.
    n_stops, hold_frames, move_frames : int
    fps : float
    seed : int
    noise_sigma : float
        Grey-level noise per image.
    supersample : int

    Returns
    -------
    StereoSweepTruth

    Raises
    ------
    InputError
        For counts below 1, or when a video cannot be written.
    """
    from epipolar.stereo.rig import StereoRig
    from epipolar.synth.boards import board_corners_px, render_board
    from epipolar.synth.options import RenderOptions
    from epipolar.synth.stereo_sets import random_stereo_board_poses

    if not isinstance(rig, StereoRig):
        raise InputError(f"rig: expected a StereoRig, got {type(rig).__name__}")
    _check_counts(n_stops=n_stops, hold_frames=hold_frames, move_frames=move_frames)
    if rig.left.image_size != rig.right.image_size:
        raise InputError(f"rig: the two cameras have different image sizes ({rig.left.image_size}, "
                         f"{rig.right.image_size})")
    rng = np.random.default_rng(seed)
    stops = random_stereo_board_poses(rig, board, n_stops, rng=rng, max_tilt_deg=40.0, margin_px=15.0)
    poses, still = _sweep_poses(stops, hold_frames, move_frames)
    paths = (Path(left_path), Path(right_path))
    cams = (rig.left, rig.right)
    writers = [_video_writer(p, fps, rig.left.image_size) for p in paths]
    motion = np.zeros((len(poses), 2))
    whole = np.zeros((len(poses), 2), bool)
    prev: list[np.ndarray | None] = [None, None]
    opts = RenderOptions(supersample=supersample, noise_sigma=0.0)
    try:
        for i, pose in enumerate(poses):
            for side, (cam, writer) in enumerate(zip(cams, writers)):
                p = pose if side == 0 else rig.right_from_left @ pose
                ids, px = board_corners_px(cam, board, p)
                whole[i, side] = len(ids) == board.n_points
                img = render_board(cam, board, p, options=opts, rng=np.random.default_rng([seed, side]))
                motion[i, side] = _write_frame(writer, img, prev[side], px, rng, noise_sigma)
                prev[side] = px
    finally:
        for w in writers:
            w.release()
    return StereoSweepTruth(left_path=paths[0], right_path=paths[1], rig=rig, board=board, poses=tuple(poses),
                            still=np.array(still), motion_px=motion, whole=whole, fps=fps)
