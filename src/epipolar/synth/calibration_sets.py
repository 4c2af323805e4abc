"""Synthetic calibration sets: images of a board at known poses through a known camera, with
``truth.json`` (``epipolar.synth-truth/1``).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from epipolar.core.camera import CameraModel, ImageSize, LensModel
from epipolar.core.checks import check_int
from epipolar.core.errors import FileFormatError, InputError
from epipolar.core.files import atomic_write_bytes, encode_image
from epipolar.core.geometry import Pose
from epipolar.synth.boards import board_corners_px, random_board_poses, render_board
from epipolar.synth.options import TRUTH_FORMAT, RenderOptions, check_type
from epipolar.targets.board import Board, BoardKind, parse_board

if TYPE_CHECKING:
    from epipolar.stereo.rig import StereoRig

__all__ = [
    "load_truth", "output_folder", "read_truth_json", "render_calibration_set", "set_poses", "SyntheticSet",
    "SyntheticView", "to_json", "truth_board_from_dict", "truth_camera_from_dict", "truth_camera_to_dict",
    "truth_fields", "truth_rig_to_dict", "write_set_file",
]


@dataclass(frozen=True, eq=False)
class SyntheticView:
    """One rendered view and its truth.

    Attributes
    ----------
    name : str
        Image file name inside the set's folder, e.g. ``view_000.png``.
    cam_from_board : Pose
        Board pose, metres.
    ids : (N,) int ndarray
        Board points seen (``board.points_board`` rows; ChArUco corner ids).
    corners_px : (N, 2) float ndarray
        Their true image positions, pixels.
    """

    name: str
    cam_from_board: Pose
    ids: np.ndarray = field(repr=False)
    corners_px: np.ndarray = field(repr=False)

    def to_dict(self) -> dict:
        return {"file": self.name, "cam_from_board": self.cam_from_board.to_dict(),
                "ids": [int(i) for i in self.ids], "corners_px": np.asarray(self.corners_px).tolist()}


@dataclass(frozen=True, eq=False)
class SyntheticSet:
    """A folder of rendered views with the camera, board and poses that made them.

    Attributes
    ----------
    camera : CameraModel
    board : Board
    views : tuple of SyntheticView
    options : RenderOptions
    seed : int
    folder : Path
        Where the images and ``truth.json`` are.
    """

    camera: CameraModel
    board: Board
    views: tuple[SyntheticView, ...]
    options: RenderOptions
    seed: int
    folder: Path

    @property
    def image_paths(self) -> list[Path]:
        return [self.folder / v.name for v in self.views]

    @property
    def truth_path(self) -> Path:
        return self.folder / "truth.json"

    def to_dict(self) -> dict:
        return {
            "format": TRUTH_FORMAT,
            "camera": truth_camera_to_dict(self.camera),
            "board": self.board.to_dict(),
            "options": self.options.to_dict(),
            "seed": self.seed,
            "views": [v.to_dict() for v in self.views],
        }


def truth_camera_to_dict(cam: CameraModel) -> dict:
    return {"image_size": list(cam.image_size.cv), "model": cam.model.value, "K": cam.K.tolist(),
            "dist": cam.dist.tolist()}


def truth_rig_to_dict(rig: StereoRig) -> dict:
    """A rig's fields in a truth file (the stereo set's and the ball sequence's): both cameras and the pose."""
    return {"left_camera": truth_camera_to_dict(rig.left), "right_camera": truth_camera_to_dict(rig.right),
            "right_from_left": rig.right_from_left.to_dict()}


def truth_camera_from_dict(cam: dict) -> CameraModel:
    return CameraModel(ImageSize(*cam["image_size"]), LensModel(cam["model"]), np.array(cam["K"]),
                       np.array(cam["dist"]))


def set_poses(seed: int, n: int | None, poses: Iterable[Pose] | None, n_name: str, what: str,
              generate: Callable[[int], list[Pose]], *, default: int = 20) -> list[Pose]:
    """Validate the seed, the count and the given poses of a data set, or generate the poses."""
    check_int(seed, "seed", low=0, what="a non-negative integer")
    if n is not None:
        check_int(n, n_name, low=1, what=f"a positive number of {what}")
    if poses is None:
        return generate(default if n is None else int(n))
    poses = list(poses)
    for i, pose in enumerate(poses):
        check_type(pose, Pose, f"poses[{i}]")
    if n is not None and n != len(poses):
        raise InputError(f"{n_name}: {n} does not match the {len(poses)} poses given")
    if not poses:
        raise InputError("poses: expected at least one pose, got none")
    return poses


def output_folder(out_dir: str | os.PathLike) -> Path:
    folder = Path(out_dir)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"out_dir {str(folder)!r}: cannot create it ({exc.strerror})") from None
    return folder


def write_set_file(folder: Path, name: str, data: bytes) -> None:
    """Write one file of a data set (an image, the truth file) into ``folder``, atomically; a failure is an
    InputError that names the folder and the file."""
    try:
        atomic_write_bytes(folder / name, data)
    except OSError as exc:
        raise InputError(f"out_dir {str(folder)!r}: cannot write {name} ({exc.strerror})") from None


def to_json(data: dict) -> str:
    """Indented JSON with each innermost list of numbers on one line."""
    text = json.dumps(data, indent=1)
    return re.sub(r"\[\s+([^\[\]{}\"]*?)\s+\]", lambda m: "[" + " ".join(m.group(1).split()) + "]", text) + "\n"


def render_calibration_set(camera: CameraModel, board: Board, out_dir: str | os.PathLike, *,
                           n_views: int | None = None, seed: int = 0,
                           options: RenderOptions = RenderOptions(), poses: Sequence[Pose] | None = None,
                           fully_visible: bool = True,
                           progress: Callable[[SyntheticView], None] | None = None) -> SyntheticSet:
    """Render a calibration data set: ``view_000.png``, ... and ``truth.json`` in ``out_dir``.

    Parameters
    ----------
    camera : CameraModel
    board : Board
    out_dir : path
        Folder to write into; created if missing. Files are written atomically.
    n_views : int, optional
        Number of views (default 20, or ``len(poses)``).
    seed : int
        Seeds the poses (``np.random.default_rng([seed, 0])``) and each view's texture,
        lighting and noise (``np.random.default_rng([seed, 1, index])``): the same seed gives
        the same files.
    options : RenderOptions
    poses : sequence of Pose, optional
        ``cam_from_board`` of each view; default :func:`random_board_poses`.
    fully_visible : bool
        Passed to :func:`random_board_poses`; False allows partly visible boards.
    progress : callable, optional
        Called with each view once its image is written.

    Returns
    -------
    SyntheticSet

    Raises
    ------
    InputError
        On bad arguments, or if ``out_dir`` cannot be written.
    """
    check_type(camera, CameraModel, "camera")
    check_type(board, Board, "board")
    check_type(options, RenderOptions, "options")
    poses = set_poses(seed, n_views, poses, "n_views", "views", lambda n: random_board_poses(
        camera, board, n, rng=np.random.default_rng([int(seed), 0]), fully_visible=fully_visible))
    folder = output_folder(out_dir)

    views = []
    for index, pose in enumerate(poses):
        image = render_board(camera, board, pose, options=options,
                             rng=np.random.default_rng([int(seed), 1, index]))
        name = f"view_{index:03d}.png"
        write_set_file(folder, name, encode_image(image))
        ids, corners = board_corners_px(camera, board, pose)
        view = SyntheticView(name, pose, ids, corners)
        views.append(view)
        if progress is not None:
            progress(view)
    result = SyntheticSet(camera, board, tuple(views), options, int(seed), folder)
    write_set_file(folder, "truth.json", to_json(result.to_dict()).encode())
    return result


def truth_board_from_dict(data: dict, where: str) -> Board:
    spec = data.get("spec")
    if not isinstance(spec, str):
        raise FileFormatError(f"{where}: 'board' has no 'spec' string")
    board = parse_board(spec)
    if board.kind is BoardKind.CIRCLES and data.get("diameter_m") is not None:
        diameter = float(data["diameter_m"])
        if not math.isclose(diameter, board.circle_diameter_m, rel_tol=1e-12):
            board = Board(board.kind, board.cols, board.rows, board.pitch_m, asymmetric=board.asymmetric,
                          diameter_m=diameter)
    return board


def read_truth_json(path: str | os.PathLike, fmt: str) -> tuple[Path, dict, str]:
    """The truth file's path (``truth.json`` inside a folder), its JSON object of format
    ``fmt``, and how messages name it."""
    path = Path(path)
    if path.is_dir():
        path = path / "truth.json"
    try:
        text = path.read_text()
    except OSError as exc:
        raise InputError(f"truth file {str(path)!r}: cannot read it ({exc.strerror})") from None
    where = f"truth file {str(path)!r}"
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise FileFormatError(f"{where}: not valid JSON: {exc}") from None
    if not isinstance(data, dict) or data.get("format") != fmt:
        found = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise FileFormatError(f"{where}: expected format {fmt!r}, got {found!r}")
    return path, data, where


@contextlib.contextmanager
def truth_fields(where: str, *more: type[Exception]) -> Iterator[None]:
    """Reading a truth file's fields: a missing one, or a wrong value (TypeError, ValueError, which includes
    InputError from the value types, and ``more``), is a FileFormatError that names the file."""
    wrong: tuple[type[Exception], ...] = (TypeError, ValueError, *more)
    try:
        yield
    except KeyError as exc:
        raise FileFormatError(f"{where}: missing field {exc.args[0]!r}") from None
    except wrong as exc:
        raise FileFormatError(f"{where}: {exc}") from None


def load_truth(path: str | os.PathLike) -> SyntheticSet:
    """Read a set written by :func:`render_calibration_set`.

    Parameters
    ----------
    path : path
        The ``truth.json`` file, or the folder holding it.

    Returns
    -------
    SyntheticSet

    Raises
    ------
    InputError
        If the file cannot be read.
    FileFormatError
        If it is not a truth file of this format.
    """
    path, data, where = read_truth_json(path, TRUTH_FORMAT)
    with truth_fields(where):
        camera = truth_camera_from_dict(data["camera"])
        board = truth_board_from_dict(data["board"], where)
        options = RenderOptions(**data["options"])
        views = tuple(
            SyntheticView(v["file"], Pose.from_dict(v["cam_from_board"]), np.asarray(v["ids"], dtype=np.int64),
                          np.asarray(v["corners_px"], dtype=np.float64).reshape(-1, 2))
            for v in data["views"]
        )
        seed = int(data["seed"])
    return SyntheticSet(camera, board, views, options, seed, path.parent)
