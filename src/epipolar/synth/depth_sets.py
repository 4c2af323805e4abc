"""Synthetic stereo depth pairs on disk: images, exact depth and the rig, and loading them back.
"""

from __future__ import annotations

import io as _io
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from epipolar.core.errors import FileFormatError, InputError
from epipolar.core.files import atomic_write_bytes, encode_image
from epipolar.core.geometry import Pose
from epipolar.io.rig_file import rig_from_dict, rig_to_dict
from epipolar.stereo.rig import StereoRig
from epipolar.synth.calibration_sets import to_json, truth_fields
from epipolar.synth.options import RenderOptions, check_type
from epipolar.synth.scenes import DEFAULT_OPTIONS, SCENE_FORMAT, DepthScene, check_seed
from epipolar.synth.trace import check_pose, render_scene, scene_depth

__all__ = ["load_depth_scene", "render_stereo_scene", "SyntheticDepthPair"]


_FILE_NAMES = ("left.png", "right.png", "depth_left.npy")


@dataclass(frozen=True, eq=False, kw_only=True)
class SyntheticDepthPair:
    """A rendered stereo pair of a scene, its exact depth and the files that hold them.

    Attributes
    ----------
    rig : StereoRig
    scene : DepthScene
    left_from_scene : Pose
        The scene in the left camera frame, metres.
    options : RenderOptions
    seed : int
        Seeded the lighting and noise of both images.
    color : bool
        Whether the images are BGR.
    folder : Path
        Where ``left.png``, ``right.png``, ``depth_left.npy`` and ``scene.json`` are.
    left_image, right_image : (H, W) or (H, W, 3) uint8 ndarray
        Raw (distorted, not rectified) views of the two cameras.
    depth_left : (H, W) float32 ndarray
        :func:`scene_depth` of the raw left camera, metres, NaN where nothing is seen.
    """

    rig: StereoRig
    scene: DepthScene
    left_from_scene: Pose
    options: RenderOptions
    seed: int
    color: bool
    folder: Path
    left_image: np.ndarray = field(repr=False)
    right_image: np.ndarray = field(repr=False)
    depth_left: np.ndarray = field(repr=False)

    @property
    def left_path(self) -> Path:
        return self.folder / "left.png"

    @property
    def right_path(self) -> Path:
        return self.folder / "right.png"

    @property
    def depth_path(self) -> Path:
        return self.folder / "depth_left.npy"

    @property
    def scene_path(self) -> Path:
        return self.folder / "scene.json"

    def to_dict(self) -> dict:
        rig = rig_to_dict(self.rig)
        rig.pop("created", None)  # the same inputs give the same file
        return {
            "format": SCENE_FORMAT,
            "rig": rig,
            "left_from_scene": self.left_from_scene.to_dict(),
            "scene": self.scene.to_dict(),
            "options": self.options.to_dict(),
            "seed": self.seed,
            "color": self.color,
            "files": {"left": self.left_path.name, "right": self.right_path.name, "depth_left": self.depth_path.name},
        }


def render_stereo_scene(rig: StereoRig, scene: DepthScene, out_dir: str | os.PathLike, *,
                        left_from_scene: Pose | None = None, options: RenderOptions | None = None, seed: int = 0,
                        color: bool = False) -> SyntheticDepthPair:
    """Render a scene through both cameras of a rig and write it with its exact depth.

    Writes, atomically, into ``out_dir``: ``left.png`` and ``right.png`` (raw views, as the
    cameras see them; the right one at ``right_from_left @ left_from_scene``),
    ``depth_left.npy`` (:func:`scene_depth` of the left camera, float32 metres, NaN where
    nothing is seen) and ``scene.json`` (format ``epipolar.depth-scene/1``: the rig as a
    rig file holds it, the pose, the panels, the options and the seed). Read it back with
    :func:`load_depth_scene`; the rectified truth follows from the rig with
    :func:`rectified_depth`.

    Parameters
    ----------
    rig : StereoRig
    scene : DepthScene
    out_dir : path
        Folder to write into; created if missing.
    left_from_scene : Pose, optional
        The scene in the left camera frame, metres; default identity.
    options : RenderOptions, optional
        As for :func:`render_scene` (default ``RenderOptions(supersample=2)``).
    seed : int
        Seeds each image's lighting and noise (``[seed, 3, 0]`` left, ``[seed, 3, 1]``
        right); the textures come from the scene.
    color : bool
        BGR images (each panel's tint) instead of grey.

    Returns
    -------
    SyntheticDepthPair

    Raises
    ------
    InputError
        On bad arguments, or if ``out_dir`` cannot be written.
    """
    check_type(rig, StereoRig, "rig")
    check_type(scene, DepthScene, "scene")
    left_from_scene = check_pose(left_from_scene, "left_from_scene")
    options = DEFAULT_OPTIONS if options is None else check_type(options, RenderOptions, "options")
    seed = check_seed(seed, "seed")
    if not isinstance(color, (bool, np.bool_)):
        raise InputError(f"color: expected True or False, got {color!r}")
    folder = Path(out_dir)
    right_from_scene = rig.right_from_left @ left_from_scene
    left = render_scene(rig.left, scene, camera_from_scene=left_from_scene, options=options,
                        rng=np.random.default_rng([seed, 3, 0]), color=bool(color))
    right = render_scene(rig.right, scene, camera_from_scene=right_from_scene, options=options,
                         rng=np.random.default_rng([seed, 3, 1]), color=bool(color))
    depth = scene_depth(rig.left, scene, camera_from_scene=left_from_scene)
    for a in (left, right, depth):
        a.setflags(write=False)
    pair = SyntheticDepthPair(rig=rig, scene=scene, left_from_scene=left_from_scene, options=options, seed=seed,
                              color=bool(color), folder=folder, left_image=left, right_image=right, depth_left=depth)
    buf = _io.BytesIO()
    np.save(buf, depth, allow_pickle=False)
    for path, data in ((pair.left_path, encode_image(left)), (pair.right_path, encode_image(right)),
                       (pair.depth_path, buf.getvalue()), (pair.scene_path, to_json(pair.to_dict()).encode())):
        atomic_write_bytes(path, data)
    return pair


def load_depth_scene(path: str | os.PathLike) -> SyntheticDepthPair:
    """Read a pair written by :func:`render_stereo_scene`.

    Parameters
    ----------
    path : path
        The ``scene.json`` file, or the folder holding it.

    Returns
    -------
    SyntheticDepthPair
        With the images and the depth read from their files.

    Raises
    ------
    InputError
        If a file cannot be read.
    FileFormatError
        If ``scene.json`` is not of this format or a field is missing or wrong, or an image
        or the depth file does not fit the rig.
    """
    path = Path(path)
    if path.is_dir():
        path = path / "scene.json"
    where = f"scene file {str(path)!r}"
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"{where}: cannot read it ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise FileFormatError(f"{where}: not a text file (it is not UTF-8)") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise FileFormatError(f"{where}: not valid JSON: {exc}") from None
    if not isinstance(data, dict) or data.get("format") != SCENE_FORMAT:
        found = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise FileFormatError(f"{where}: expected format {SCENE_FORMAT!r}, got {found!r}")
    with truth_fields(where, AttributeError):
        rig = rig_from_dict(data["rig"], where=f"{where}, rig")
        left_from_scene = Pose.from_dict(data["left_from_scene"])
        scene = DepthScene.from_dict(data["scene"])
        options = RenderOptions(**data["options"])
        seed = check_seed(data["seed"], "seed")
        color = data["color"]
        if not isinstance(color, bool):
            raise InputError(f"color: expected true or false, got {color!r}")
        files = data["files"]
        names = [files["left"], files["right"], files["depth_left"]]
        if names != list(_FILE_NAMES):
            raise InputError(f"files: expected {dict(zip(('left', 'right', 'depth_left'), _FILE_NAMES))}, "
                             f"got {files!r}")
    folder = path.parent
    images = []
    for name in names[:2]:
        file = folder / name
        if not file.is_file():
            raise InputError(f"{where}: image {str(file)!r} is missing")
        image = cv2.imread(str(file), cv2.IMREAD_COLOR if color else cv2.IMREAD_GRAYSCALE)
        if image is None:
            raise FileFormatError(f"{where}: cannot read image {str(file)!r}")
        if image.shape[:2] != rig.left.image_size.shape:
            raise FileFormatError(f"{where}: image {name} is {image.shape[1]}x{image.shape[0]}, "
                                  f"the rig's cameras are {rig.left.image_size}")
        images.append(image)
    depth_file = folder / names[2]
    try:
        depth = np.load(depth_file, allow_pickle=False)
    except FileNotFoundError:
        raise InputError(f"{where}: depth file {str(depth_file)!r} is missing") from None
    except (OSError, ValueError) as exc:
        raise FileFormatError(f"{where}: cannot read depth file {str(depth_file)!r} ({exc})") from None
    if depth.shape != rig.left.image_size.shape or depth.dtype != np.float32:
        raise FileFormatError(f"{where}: depth file {names[2]} holds {depth.dtype} {depth.shape}, expected float32 "
                              f"{rig.left.image_size.shape}")
    return SyntheticDepthPair(rig=rig, scene=scene, left_from_scene=left_from_scene, options=options, seed=seed, color=color,
                              folder=folder, left_image=images[0], right_image=images[1], depth_left=depth)
