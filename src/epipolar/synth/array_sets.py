"""Synthetic camera arrays: several cameras at known poses, a board moved through the space they share,
each camera's view rendered (or only projected), with the truth (``epipolar.synth-array-truth/1``).

Two worlds come ready: :func:`ring_array`, four cameras on a circle looking inwards, whose
neighbours share views but whose opposite cameras never do (a board has one printed side),
and :func:`bar_array`, three cameras side by side on a bar, all seeing the same space.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from epipolar.core.camera import CameraModel, ImageSize, LensModel
from epipolar.core.checks import check_int
from epipolar.core.errors import InputError
from epipolar.core.files import encode_image
from epipolar.core.geometry import Pose, look_at, rotation_about
from epipolar.detection.types import Detection, DetectionStatus
from epipolar.synth.boards import board_corners_px, outline_board, random_board_poses, render_board, visible_points
from epipolar.synth.calibration_sets import (
    output_folder,
    read_truth_json,
    to_json,
    truth_board_from_dict,
    truth_camera_from_dict,
    truth_camera_to_dict,
    truth_fields,
    write_set_file,
)
from epipolar.synth.cameras import demo_camera
from epipolar.synth.options import RenderOptions, check_number, check_type
from epipolar.targets.board import Board

__all__ = [
    "ARRAY_TRUTH_FORMAT", "MAX_VIEW_ANGLE_DEG", "array_detections", "bar_array", "load_array_truth", "random_array_board_poses",
    "render_array_set", "ring_array", "SyntheticArrayCamera", "SyntheticArrayFrame", "SyntheticArraySet",
]


ARRAY_TRUTH_FORMAT = "epipolar.synth-array-truth/1"


@dataclass(frozen=True, eq=False)
class SyntheticArrayCamera:
    """One camera of a synthetic array.

    Attributes
    ----------
    name : str
    camera : CameraModel
    cam_from_world : Pose
        Metres.
    """

    name: str
    camera: CameraModel
    cam_from_world: Pose


@dataclass(frozen=True, eq=False)
class SyntheticArrayFrame:
    """One pose of the board and what each camera sees of it.

    Attributes
    ----------
    world_from_board : Pose
    files : dict of str to str
        Each camera's image file, relative to the set's folder.
    ids : dict of str to (N,) int ndarray
        The board points each camera sees in full view (empty when it does not see the
        whole board: the chessboard detector needs all of it).
    corners_px : dict of str to (N, 2) ndarray
        Their true pixels.
    """

    world_from_board: Pose
    files: dict[str, str]
    ids: dict[str, np.ndarray] = field(repr=False)
    corners_px: dict[str, np.ndarray] = field(repr=False)

    def seen_by(self) -> list[str]:
        return [name for name, ids in self.ids.items() if len(ids)]


@dataclass(frozen=True, eq=False)
class SyntheticArraySet:
    """A folder of rendered array frames with the cameras, board and poses that made them.

    Attributes
    ----------
    cameras : tuple of SyntheticArrayCamera
        The first is the reference of the ``<camera>_from_<reference>`` poses.
    board : Board
    frames : tuple of SyntheticArrayFrame
    options : RenderOptions
    seed : int
    folder : Path or None
        Where the images and ``truth.json`` are (None when only projected).
    """

    cameras: tuple[SyntheticArrayCamera, ...]
    board: Board
    frames: tuple[SyntheticArrayFrame, ...]
    options: RenderOptions
    seed: int
    folder: Path | None

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.cameras]

    def camera(self, name: str) -> SyntheticArrayCamera:
        for c in self.cameras:
            if c.name == name:
                return c
        raise InputError(f"camera {name!r}: the set has {', '.join(self.names)}")

    def cam_from_ref(self, name: str, reference: str | None = None) -> Pose:
        """The true ``<name>_from_<reference>`` (default reference: the first camera)."""
        ref = self.camera(reference or self.cameras[0].name)
        return self.camera(name).cam_from_world @ ref.cam_from_world.inverse()

    def image_paths(self, name: str) -> list[Path]:
        if self.folder is None:
            raise InputError("this set was only projected: it has no image files")
        return [self.folder / f.files[name] for f in self.frames]

    @property
    def truth_path(self) -> Path:
        if self.folder is None:
            raise InputError("this set was only projected: it has no truth file")
        return self.folder / "truth.json"

    def to_dict(self) -> dict:
        ref = self.cameras[0].name
        return {
            "format": ARRAY_TRUTH_FORMAT,
            "reference": ref,
            "cameras": {c.name: {**truth_camera_to_dict(c.camera), "cam_from_world": c.cam_from_world.to_dict()}
                        for c in self.cameras},
            "poses": {f"{c.name}_from_{ref}": self.cam_from_ref(c.name).to_dict() for c in self.cameras[1:]},
            "board": self.board.to_dict(),
            "options": self.options.to_dict(),
            "seed": self.seed,
            "frames": [{"world_from_board": f.world_from_board.to_dict(), "files": dict(f.files),
                        "views": {n: {"ids": [int(i) for i in f.ids[n]], "corners_px": f.corners_px[n].tolist()}
                                  for n in f.files}} for f in self.frames],
        }


def _camera_variant(base: CameraModel, k: int) -> CameraModel:
    """The k-th copy of a camera: focal lengths, principal point and distortion a little off."""
    K = base.K.copy()
    scale = base.image_size.width / 1280
    K[0, 0] *= 1.0 + 0.004 * ((k * 7) % 5 - 2)
    K[1, 1] = K[0, 0] * (1.0 + 0.0005 * ((k * 3) % 3 - 1))
    K[0, 2] += scale * 5.0 * ((k * 5) % 3 - 1)
    K[1, 2] += scale * 4.0 * ((k * 2) % 3 - 1)
    dist = base.dist * (1.0 + 0.05 * ((k * 3) % 5 - 2) / 2)
    return CameraModel(base.image_size, base.model, K, dist)


def ring_array(n_cameras: int = 4, *, radius_m: float = 0.8, image_size: ImageSize = ImageSize(640, 480),
               model: LensModel | str = LensModel.STANDARD) -> tuple[SyntheticArrayCamera, ...]:
    """Cameras ``c1 .. cN`` evenly spaced on a horizontal circle, each looking at its centre.

    With four cameras, neighbours are 90° apart: a board between two of them is seen by
    both, and opposite cameras (180° apart) never see its printed side together.

    Parameters
    ----------
    n_cameras : int
        At least 3.
    radius_m : float
        Radius of the circle, metres; the world origin is its centre (x right and z
        forward as seen by ``c1``, y down).
    image_size : ImageSize
    model : LensModel or str
        Lens model of every camera (each a variant of :func:`demo_camera`).

    Returns
    -------
    tuple of SyntheticArrayCamera

    Raises
    ------
    InputError
        On fewer than 3 cameras or a bad radius, size or model.
    """
    n = check_int(n_cameras, "n_cameras", low=3)
    radius = check_number(radius_m, "radius_m", low=0.0, low_open=True)
    base = demo_camera(model, image_size=image_size)
    out = []
    for k in range(n):
        phi = 2 * math.pi * k / n
        eye = np.array([-radius * math.sin(phi), 0.0, -radius * math.cos(phi)])
        world_from_cam = look_at(eye, np.zeros(3))
        out.append(SyntheticArrayCamera(f"c{k + 1}", _camera_variant(base, k), world_from_cam.inverse()))
    return tuple(out)


def bar_array(n_cameras: int = 3, *, spacing_m: float = 0.15, toe_in_deg: float = 3.0,
              image_size: ImageSize = ImageSize(640, 480),
              model: LensModel | str = LensModel.STANDARD) -> tuple[SyntheticArrayCamera, ...]:
    """Cameras ``c1 .. cN`` side by side along x, ``spacing_m`` apart, all looking along +z.

    Each is turned inwards by ``toe_in_deg`` per step from the middle, so that their views
    overlap at about a metre. The world frame is the middle of the bar.

    Raises
    ------
    InputError
        On fewer than 2 cameras or bad numbers.
    """
    n = check_int(n_cameras, "n_cameras", low=2)
    spacing = check_number(spacing_m, "spacing_m", low=0.0, low_open=True)
    toe = math.radians(check_number(toe_in_deg, "toe_in_deg", low=-20.0, high=20.0))
    base = demo_camera(model, image_size=image_size)
    out = []
    for k in range(n):
        offset = k - (n - 1) / 2
        R = rotation_about([0.0, 1.0, 0.0], -toe * offset) @ rotation_about([1.0, 0.0, 0.0], math.radians(0.3 * k))
        world_from_cam = Pose(R, np.array([spacing * offset, 0.002 * k, 0.003 * (k % 2)]))
        out.append(SyntheticArrayCamera(f"c{k + 1}", _camera_variant(base, k), world_from_cam.inverse()))
    return tuple(out)


def _default_groups(cameras: Sequence[SyntheticArrayCamera]) -> list[tuple[int, ...]]:
    """Which cameras each frame aims at: every pair whose optical axes meet at less than 100°, and each alone."""
    groups: list[tuple[int, ...]] = []
    axes = [c.cam_from_world.R[2] for c in cameras]  # optical axis in the world frame
    for a in range(len(cameras)):
        for b in range(a + 1, len(cameras)):
            if float(axes[a] @ axes[b]) > math.cos(math.radians(100)):
                groups.append((a, b))
    groups += [(a,) for a in range(len(cameras))]
    return groups


def random_array_board_poses(cameras: Sequence[SyntheticArrayCamera], board: Board, n: int, *,
                             rng: np.random.Generator, distance_m: tuple[float, float] = (0.55, 1.0),
                             max_jitter_deg: float = 15.0, max_roll_deg: float = 25.0, margin_px: float = 10.0,
                             groups: Sequence[Sequence[int]] | None = None) -> list[Pose]:
    """Board poses (``world_from_board``) aimed at groups of cameras in turn.

    Each frame aims at one group (default: every pair of cameras whose optical axes meet at
    less than 100°, then each camera alone, in shuffled rounds): the board's centre is put
    at a random distance in front of the group, facing the mean direction towards its
    cameras, then tilted by up to ``max_jitter_deg`` and rolled by up to ``max_roll_deg``.
    A pose is kept when every camera of the group sees the whole board.

    Raises
    ------
    InputError
        On bad arguments, or when no pose seen by a group is found.
    """
    check_type(board, Board, "board")
    check_type(rng, np.random.Generator, "rng")
    check_int(n, "n", low=1)
    groups = _default_groups(cameras) if groups is None else [tuple(g) for g in groups]
    x0, y0, x1, y1 = board.extent_m()
    centre_b = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    outline_b = outline_board(board)
    jitter = math.radians(max_jitter_deg)
    roll = math.radians(max_roll_deg)
    centres = [c.cam_from_world.inverse().t for c in cameras]
    axes = [c.cam_from_world.R[2] for c in cameras]
    poses: list[Pose] = []
    queue: list[tuple[int, ...]] = []
    while len(poses) < n:
        if not queue:
            queue = [groups[i] for i in rng.permutation(len(groups))]
        group = queue.pop()
        if len(group) == 1:  # one camera alone: a pose spread over its image, for its intrinsics
            cam = cameras[group[0]]
            pose = random_board_poses(cam.camera, board, 1, rng=rng, max_tilt_deg=50.0, margin_px=margin_px)[0]
            poses.append(cam.cam_from_world.inverse() @ pose)
            continue
        for _ in range(500):
            aims = [centres[k] + rng.uniform(*distance_m) * axes[k] for k in group]
            target = np.mean(aims, axis=0) + rng.normal(0.0, 0.05, 3)
            towards = np.mean([(centres[k] - target) / np.linalg.norm(centres[k] - target) for k in group], axis=0)
            z_board = -towards / np.linalg.norm(towards)  # z into the board, away from the cameras
            up = np.array([0.0, 1.0, 0.0]) if abs(z_board[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
            x_board = np.cross(up, z_board)
            x_board /= np.linalg.norm(x_board)
            R = np.column_stack([x_board, np.cross(z_board, x_board), z_board])
            tilt_axis = rng.uniform(0, 2 * math.pi)
            R = (R @ rotation_about([math.cos(tilt_axis), math.sin(tilt_axis), 0.0], jitter * math.sqrt(rng.uniform()))
                 @ rotation_about([0.0, 0.0, 1.0], rng.uniform(-roll, roll)))
            pose = Pose(R, target - R @ centre_b)
            ok = True
            for k in group:
                cam_from_board = cameras[k].cam_from_world @ pose
                seen, _ = visible_points(cameras[k].camera, board.points_board, cam_from_board, margin_px=margin_px)
                if (not seen.all() or _view_angle_deg(cam_from_board, board) > MAX_VIEW_ANGLE_DEG
                        or not visible_points(cameras[k].camera, outline_b, cam_from_board, margin_px=0.0)[0].all()):
                    ok = False
                    break
            if ok:
                poses.append(pose)
                break
        else:
            names = ", ".join(cameras[k].name for k in group)
            raise InputError(f"found no pose in which {names} see the whole board "
                             f"({board.describe()}) at {distance_m[0]:g}-{distance_m[1]:g} m; give another distance_m")
    return poses


#: A camera sees a board only when its line of sight meets the board at most this far from the normal.
MAX_VIEW_ANGLE_DEG = 65.0


def _view_angle_deg(cam_from_board: Pose, board: Board) -> float:
    """Angle between the board's normal (towards the camera) and the line from its centre to the camera."""
    x0, y0, x1, y1 = board.extent_m()
    centre_cam = cam_from_board.apply(np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0]))[0]
    normal_cam = -cam_from_board.R[:, 2]
    cos = float(normal_cam @ (-centre_cam)) / max(float(np.linalg.norm(centre_cam)), 1e-12)
    return math.degrees(math.acos(max(-1.0, min(1.0, cos))))


def _frame(cameras: Sequence[SyntheticArrayCamera], board: Board, index: int, world_from_board: Pose,
           margin_px: float) -> SyntheticArrayFrame:
    files, ids, corners = {}, {}, {}
    outline_b = outline_board(board)
    for c in cameras:
        pose = c.cam_from_world @ world_from_board
        i, px = board_corners_px(c.camera, board, pose, margin_px=margin_px)
        whole = (len(i) == len(board.points_board) and _view_angle_deg(pose, board) <= MAX_VIEW_ANGLE_DEG
                 and visible_points(c.camera, outline_b, pose, margin_px=0.0)[0].all())
        files[c.name] = f"{c.name}/frame_{index:03d}.png"
        ids[c.name] = i if whole else np.zeros(0, dtype=np.int64)
        corners[c.name] = px if whole else np.zeros((0, 2))
    return SyntheticArrayFrame(world_from_board, files, ids, corners)


def render_array_set(cameras: Sequence[SyntheticArrayCamera], board: Board, out_dir: str | os.PathLike | None, *,
                     n_frames: int = 24, seed: int = 0, options: RenderOptions = RenderOptions(),
                     poses: Sequence[Pose] | None = None, margin_px: float = 10.0,
                     progress: Callable[[SyntheticArrayFrame], None] | None = None) -> SyntheticArraySet:
    """Render an array calibration set: ``<camera>/frame_000.png``, ... and ``truth.json``.

    Every camera's image is written for every frame (a board it does not see shows as
    background or a partial board, as in a real capture), so that the images of one frame
    share their file number across the camera folders.

    Parameters
    ----------
    cameras : sequence of SyntheticArrayCamera
        Distinct names; the first is the reference of the truth's poses.
    board : Board
    out_dir : path or None
        Folder to write into (created); None projects only (no images, no truth file), for
        tests and benchmarks that need the true corners alone.
    n_frames : int
    seed : int
        Seeds the poses (``[seed, 3]``) and each image's texture, lighting and noise
        (``[seed, 1, frame, camera]``).
    options : RenderOptions
    poses : sequence of Pose, optional
        ``world_from_board`` per frame; default :func:`random_array_board_poses`.
    margin_px : float
        A camera sees a frame when every board point is at least this far inside its image.
    progress : callable, optional
        Called with each frame once written.

    Returns
    -------
    SyntheticArraySet

    Raises
    ------
    InputError
        On bad arguments (duplicate names, fewer than 2 cameras), or if ``out_dir`` cannot be written.
    """
    cameras = tuple(cameras)
    for i, c in enumerate(cameras):
        check_type(c, SyntheticArrayCamera, f"cameras[{i}]")
    names = [c.name for c in cameras]
    if len(cameras) < 2 or len(set(names)) != len(names):
        raise InputError(f"cameras: expected two or more cameras with distinct names, got {names!r}")
    check_type(board, Board, "board")
    check_type(options, RenderOptions, "options")
    check_int(seed, "seed", low=0)
    if poses is None:
        poses = random_array_board_poses(cameras, board, check_int(n_frames, "n_frames", low=1),
                                         rng=np.random.default_rng([int(seed), 3]), margin_px=margin_px)
    frames = [_frame(cameras, board, j, pose, margin_px) for j, pose in enumerate(poses)]
    folder = None if out_dir is None else output_folder(out_dir)
    if folder is not None:
        for j, frame in enumerate(frames):
            for k, c in enumerate(cameras):
                image = render_board(c.camera, board, c.cam_from_world @ frame.world_from_board, options=options,
                                     rng=np.random.default_rng([int(seed), 1, j, k]))
                write_set_file(folder, frame.files[c.name], encode_image(image))
            if progress is not None:
                progress(frame)
    result = SyntheticArraySet(cameras, board, tuple(frames), options, int(seed), folder)
    if folder is not None:
        write_set_file(folder, "truth.json", to_json(result.to_dict()).encode())
    return result


def array_detections(result: SyntheticArraySet, *, noise_px: float = 0.0,
                     rng: np.random.Generator | None = None) -> dict[str, list[Detection]]:
    """What a detector would report from the truth: per camera, one Detection per frame.

    Corners get independent Gaussian noise of ``noise_px`` per axis; frames a camera does
    not see in full are ``no-board``. Names are the image files the set would hold.
    """
    noise = check_number(noise_px, "noise_px", low=0.0)
    rng = np.random.default_rng(0) if rng is None else rng
    out: dict[str, list[Detection]] = {}
    for c in result.cameras:
        dets = []
        for f in result.frames:
            name = str((result.folder or Path(".")) / f.files[c.name])
            ids = f.ids[c.name]
            if len(ids) == 0:
                dets.append(Detection(name=name, status=DetectionStatus.NO_BOARD, reason="board not in view",
                                      image_size=c.camera.image_size))
                continue
            px = f.corners_px[c.name] + (rng.normal(0.0, noise, f.corners_px[c.name].shape) if noise > 0 else 0.0)
            dets.append(Detection(name=name, status=DetectionStatus.FOUND, image_size=c.camera.image_size, corners_px=px,
                                  ids=np.asarray(ids, dtype=np.int64), detector="truth"))
        out[c.name] = dets
    return out


def load_array_truth(path: str | os.PathLike) -> SyntheticArraySet:
    """Read a set written by :func:`render_array_set`.

    Raises
    ------
    InputError
        If the file cannot be read.
    FileFormatError
        If it is not an array truth file.
    """
    path, data, where = read_truth_json(path, ARRAY_TRUTH_FORMAT)
    with truth_fields(where, AttributeError):
        cams = tuple(SyntheticArrayCamera(name, truth_camera_from_dict(c), Pose.from_dict(c["cam_from_world"]))
                     for name, c in data["cameras"].items())
        board = truth_board_from_dict(data["board"], where)
        frames = []
        for f in data["frames"]:
            views: Mapping = f["views"]
            frames.append(SyntheticArrayFrame(
                Pose.from_dict(f["world_from_board"]), {str(k): str(v) for k, v in f["files"].items()},
                {n: np.asarray(v["ids"], dtype=np.int64) for n, v in views.items()},
                {n: np.asarray(v["corners_px"], dtype=np.float64).reshape(-1, 2) for n, v in views.items()}))
        result = SyntheticArraySet(cams, board, tuple(frames), RenderOptions(**data["options"]), int(data["seed"]),
                                   path.parent)
    return result
