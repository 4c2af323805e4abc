"""Synthetic stereo calibration sets: board poses both cameras see, pairs rendered through a known
rig, with their truth (``epipolar.synth-stereo-truth/1``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from epipolar.core.checks import check_int
from epipolar.core.errors import InputError
from epipolar.core.files import encode_image
from epipolar.core.geometry import Pose
from epipolar.stereo.rig import StereoRig
from epipolar.synth.boards import (
    board_corners_px,
    outline_board,
    random_board_poses,
    render_board,
    visible_points,
)
from epipolar.synth.calibration_sets import (
    SyntheticView,
    output_folder,
    read_truth_json,
    set_poses,
    to_json,
    truth_board_from_dict,
    truth_camera_from_dict,
    truth_fields,
    truth_rig_to_dict,
    write_set_file,
)
from epipolar.synth.options import (
    STEREO_TRUTH_FORMAT,
    RenderOptions,
    check_number,
    check_type,
)
from epipolar.targets.board import Board

__all__ = [
    "load_stereo_truth", "random_stereo_board_poses", "render_stereo_set", "SyntheticStereoPair",
    "SyntheticStereoSet",
]


def _default_stereo_distances(rig: StereoRig, board: Board) -> tuple[float, float]:
    """Distances at which both cameras see the whole board comfortably.

    Near: the board (with quiet zone) spans at most 60 % of the image width and the shift
    between the views (about f·baseline/Z) is at most 25 % of it. Far: the board spans
    20 % of the width, or twice the near distance if that is farther.
    """
    x0, y0, x1, y1 = board.extent_m()
    side_m = max(x1 - x0, y1 - y0) + 2 * board.quiet_zone_m
    f = max(rig.left.fx, rig.right.fx)
    w = min(rig.left.image_size.width, rig.right.image_size.width)
    near = max(f * side_m / (0.6 * w), f * rig.baseline_m / (0.25 * w))
    return near, max(f * side_m / (0.2 * w), 2 * near)


def random_stereo_board_poses(rig: StereoRig, board: Board, n: int, *, rng: np.random.Generator,
                              distance_m: float | tuple[float, float] | None = None,
                              max_tilt_deg: float = 45.0, max_roll_deg: float = 20.0,
                              fully_visible: bool = True, margin_px: float = 20.0) -> list[Pose]:
    """Varied board poses that both cameras of a rig see.

    Candidates come from :func:`random_board_poses` for the left camera (spread over its
    image) and are kept when the right camera sees the board as well, by the same rule.

    Parameters
    ----------
    rig : StereoRig
    board : Board
    n : int
        Number of poses.
    rng : numpy.random.Generator
    distance_m : float or (float, float), optional
        Distance (range) from the left camera to the board's centre, metres. Default: near
        enough to fill the images, far enough that the shift between the two views stays
        below a quarter of the image width.
    max_tilt_deg, max_roll_deg, fully_visible, margin_px
        As for :func:`random_board_poses`, applied to both cameras.

    Returns
    -------
    list of Pose
        ``left_from_board`` poses, metres.

    Raises
    ------
    InputError
        On bad arguments, or when no pose seen by both cameras is found.
    """
    check_type(rig, StereoRig, "rig")
    check_type(board, Board, "board")
    check_type(rng, np.random.Generator, "rng")
    check_int(n, "n", low=1, what="a positive number of poses")
    margin_px = check_number(margin_px, "margin_px", low=0.0)
    if distance_m is None:
        distance_m = _default_stereo_distances(rig, board)
    points_b = board.points_board
    outline_b = outline_board(board)
    need = len(points_b) if fully_visible else max(4, math.ceil(0.25 * len(points_b)))
    tries_per_pose = 200
    poses: list[Pose] = []
    while len(poses) < n:
        for _ in range(tries_per_pose):
            left_from_board = random_board_poses(
                rig.left, board, 1, rng=rng, distance_m=distance_m, max_tilt_deg=max_tilt_deg,
                max_roll_deg=max_roll_deg, fully_visible=fully_visible, margin_px=margin_px)[0]
            right_from_board = rig.right_from_left @ left_from_board
            seen, _ = visible_points(rig.right, points_b, right_from_board, margin_px=margin_px)
            if seen.sum() < need:
                continue
            if fully_visible and not visible_points(rig.right, outline_b, right_from_board, margin_px=0.0)[0].all():
                continue
            poses.append(left_from_board)
            break
        else:
            raise InputError(
                f"synthetic pairs: found no pose in which both cameras see the board "
                f"({board.describe()}) after {tries_per_pose} tries; give a distance_m range at which "
                f"it fits in both images (baseline {rig.baseline_m:.3g} m)"
            )
    return poses


@dataclass(frozen=True, eq=False)
class SyntheticStereoPair:
    """One rendered stereo pair and its truth.

    Attributes
    ----------
    left_from_board : Pose
        Board pose in the left camera frame, metres.
    left, right : SyntheticView
        Each view's file, board pose in that camera's frame (the right one is
        ``right_from_left @ left_from_board``), and the true corners it sees.
    """

    left_from_board: Pose
    left: SyntheticView
    right: SyntheticView

    def to_dict(self) -> dict:
        def view(v: SyntheticView) -> dict:
            d = v.to_dict()
            del d["cam_from_board"]  # follows from left_from_board and the rig
            return d

        return {"left_from_board": self.left_from_board.to_dict(), "left": view(self.left),
                "right": view(self.right)}


@dataclass(frozen=True, eq=False)
class SyntheticStereoSet:
    """A folder of rendered stereo pairs with the rig, board and poses that made them.

    Attributes
    ----------
    rig : StereoRig
    board : Board
    pairs : tuple of SyntheticStereoPair
    options : RenderOptions
    seed : int
    folder : Path
        Where the images and ``truth.json`` are.
    """

    rig: StereoRig
    board: Board
    pairs: tuple[SyntheticStereoPair, ...]
    options: RenderOptions
    seed: int
    folder: Path

    @property
    def left_paths(self) -> list[Path]:
        return [self.folder / p.left.name for p in self.pairs]

    @property
    def right_paths(self) -> list[Path]:
        return [self.folder / p.right.name for p in self.pairs]

    @property
    def truth_path(self) -> Path:
        return self.folder / "truth.json"

    def to_dict(self) -> dict:
        return {
            "format": STEREO_TRUTH_FORMAT,
            **truth_rig_to_dict(self.rig),
            "baseline_m": self.rig.baseline_m,
            "board": self.board.to_dict(),
            "options": self.options.to_dict(),
            "seed": self.seed,
            "pairs": [p.to_dict() for p in self.pairs],
        }


def _stereo_pair(rig: StereoRig, board: Board, index: int, left_from_board: Pose) -> SyntheticStereoPair:
    right_from_board = rig.right_from_left @ left_from_board
    views = []
    for side, camera, pose in (("left", rig.left, left_from_board), ("right", rig.right, right_from_board)):
        ids, corners = board_corners_px(camera, board, pose)
        views.append(SyntheticView(f"{side}_{index:03d}.png", pose, ids, corners))
    return SyntheticStereoPair(left_from_board, *views)


def render_stereo_set(rig: StereoRig, board: Board, out_dir: str | os.PathLike, *, n_pairs: int | None = None,
                      seed: int = 0, options: RenderOptions = RenderOptions(), poses: Sequence[Pose] | None = None,
                      fully_visible: bool = True,
                      progress: Callable[[SyntheticStereoPair], None] | None = None) -> SyntheticStereoSet:
    """Render a stereo calibration set: ``left_000.png``, ``right_000.png``, ... and ``truth.json``.

    Each pair shows the board at one pose through both cameras of ``rig``; the right view
    is rendered at ``right_from_left @ left_from_board``. The background texture, lighting
    and noise are drawn per image: only the board is a consistent 3-D scene.

    Parameters
    ----------
    rig : StereoRig
    board : Board
    out_dir : path
        Folder to write into; created if missing. Files are written atomically.
    n_pairs : int, optional
        Number of pairs (default 15, or ``len(poses)``).
    seed : int
        Seeds the poses (``np.random.default_rng([seed, 2])``) and each image's texture,
        lighting and noise (``[seed, 1, index, 0]`` left, ``[seed, 1, index, 1]`` right):
        the same seed gives the same files.
    options : RenderOptions
    poses : sequence of Pose, optional
        ``left_from_board`` of each pair; default :func:`random_stereo_board_poses`.
    fully_visible : bool
        Passed to :func:`random_stereo_board_poses`; False allows partly visible boards.
    progress : callable, optional
        Called with each pair once its images are written.

    Returns
    -------
    SyntheticStereoSet

    Raises
    ------
    InputError
        On bad arguments, or if ``out_dir`` cannot be written.
    """
    check_type(rig, StereoRig, "rig")
    check_type(board, Board, "board")
    check_type(options, RenderOptions, "options")
    poses = set_poses(seed, n_pairs, poses, "n_pairs", "pairs", lambda n: random_stereo_board_poses(
        rig, board, n, rng=np.random.default_rng([int(seed), 2]), fully_visible=fully_visible), default=15)
    folder = output_folder(out_dir)

    pairs = []
    for index, left_from_board in enumerate(poses):
        pair = _stereo_pair(rig, board, index, left_from_board)
        for side, camera, view in ((0, rig.left, pair.left), (1, rig.right, pair.right)):
            image = render_board(camera, board, view.cam_from_board, options=options,
                                 rng=np.random.default_rng([int(seed), 1, index, side]))
            write_set_file(folder, view.name, encode_image(image))
        pairs.append(pair)
        if progress is not None:
            progress(pair)
    result = SyntheticStereoSet(rig, board, tuple(pairs), options, int(seed), folder)
    write_set_file(folder, "truth.json", to_json(result.to_dict()).encode())
    return result


def load_stereo_truth(path: str | os.PathLike) -> SyntheticStereoSet:
    """Read a set written by :func:`render_stereo_set`.

    Parameters
    ----------
    path : path
        The ``truth.json`` file, or the folder holding it.

    Returns
    -------
    SyntheticStereoSet
        Each view's ``cam_from_board`` is rebuilt from ``left_from_board`` and the rig.

    Raises
    ------
    InputError
        If the file cannot be read.
    FileFormatError
        If it is not a stereo truth file of this format.
    """
    path, data, where = read_truth_json(path, STEREO_TRUTH_FORMAT)
    with truth_fields(where):
        rig = StereoRig(truth_camera_from_dict(data["left_camera"]), truth_camera_from_dict(data["right_camera"]),
                        Pose.from_dict(data["right_from_left"]))
        board = truth_board_from_dict(data["board"], where)
        options = RenderOptions(**data["options"])
        pairs = []
        for p in data["pairs"]:
            left_from_board = Pose.from_dict(p["left_from_board"])
            views = [
                SyntheticView(v["file"], pose, np.asarray(v["ids"], dtype=np.int64),
                              np.asarray(v["corners_px"], dtype=np.float64).reshape(-1, 2))
                for v, pose in ((p["left"], left_from_board), (p["right"], rig.right_from_left @ left_from_board))
            ]
            pairs.append(SyntheticStereoPair(left_from_board, *views))
        seed = int(data["seed"])
    return SyntheticStereoSet(rig, board, tuple(pairs), options, seed, path.parent)
