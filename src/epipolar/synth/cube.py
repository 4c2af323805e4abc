"""A synthetic 3-D calibration object: a cube with ArUco markers on three faces that meet at one
corner, rendered at known poses, with its 3-D point file and the truth (``epipolar.synth-cube-truth/1``).

Object frame: origin at the corner where the three marked faces meet, the faces on the planes
x = 0, y = 0 and z = 0 of the cube ``[0, side]³``; a camera in the octant x, y, z < 0 sees all
three. Point ``4 * marker + corner`` is a marker's corner (0 top-left, then clockwise, as printed).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from epipolar.core.camera import CameraModel
from epipolar.core.checks import check_int
from epipolar.core.errors import InputError
from epipolar.core.files import encode_image
from epipolar.core.geometry import Pose, look_at, rotation_about
from epipolar.detection.types import Detection, DetectionStatus
from epipolar.synth.boards import render_reflectance
from epipolar.synth.calibration_sets import (
    output_folder,
    read_truth_json,
    to_json,
    truth_camera_from_dict,
    truth_camera_to_dict,
    truth_fields,
    write_set_file,
)
from epipolar.synth.options import RenderOptions, check_number, check_type
from epipolar.targets.points3d import PointTarget

__all__ = [
    "CUBE_TRUTH_FORMAT", "cube_detections", "load_cube_truth", "MarkerCube", "random_cube_poses", "render_cube",
    "render_cube_set", "SyntheticCubeSet", "SyntheticCubeView",
]

CUBE_TRUTH_FORMAT = "epipolar.synth-cube-truth/1"

# Each marked face: (origin, x axis, y axis); x cross y points into the cube (the marker's z).
_FACES = (
    (np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 1.0, 0])),   # z = 0
    (np.zeros(3), np.array([0, 1.0, 0]), np.array([0, 0, 1.0])),   # x = 0
    (np.zeros(3), np.array([0, 0, 1.0]), np.array([1.0, 0, 0])),   # y = 0
)

#: A marker is taken as seen when its face turns at most this far from the camera.
MAX_MARKER_ANGLE_DEG = 75.0


@dataclass(frozen=True)
class MarkerCube:
    """A cube with ``markers_per_side``² ArUco markers on each of three faces.

    Attributes
    ----------
    side_m : float
    markers_per_side : int
    marker_m : float
        Side of each marker's black square, metres.
    dictionary : str
    """

    side_m: float = 0.12
    markers_per_side: int = 2
    marker_m: float = 0.035
    dictionary: str = "DICT_4X4_50"

    def __post_init__(self) -> None:
        check_number(self.side_m, "side_m", low=0.0, low_open=True)
        check_int(self.markers_per_side, "markers_per_side", low=1, high=8)
        pitch = self.side_m / self.markers_per_side
        check_number(self.marker_m, "marker_m", low=0.0, low_open=True, high=0.9 * pitch)

    @property
    def n_markers(self) -> int:
        return 3 * self.markers_per_side**2

    def markers(self) -> list[tuple[int, int, np.ndarray]]:
        """``(marker id, face, centre (3,))`` of every marker, object frame."""
        n, pitch = self.markers_per_side, self.side_m / self.markers_per_side
        out = []
        for f, (origin, ex, ey) in enumerate(_FACES):
            for r in range(n):
                for c in range(n):
                    centre = origin + ((c + 0.5) * pitch) * ex + ((r + 0.5) * pitch) * ey
                    out.append((f * n * n + r * n + c, f, centre))
        return out

    def corners_m(self) -> tuple[np.ndarray, np.ndarray]:
        """Point ids (4 * marker + corner) and their (N, 3) positions, metres."""
        h = self.marker_m / 2
        ids, pts = [], []
        for m, f, centre in self.markers():
            _, ex, ey = _FACES[f]
            for k, (a, b) in enumerate(((-h, -h), (h, -h), (h, h), (-h, h))):
                ids.append(4 * m + k)
                pts.append(centre + a * ex + b * ey)
        return np.array(ids, dtype=np.int64), np.array(pts)

    def target(self, source: str = "cube.yaml") -> PointTarget:
        ids, pts = self.corners_m()
        return PointTarget(ids, pts, source, self.dictionary, "mm")

    def points3d_yaml(self) -> str:
        """The cube's 3-D point file (YAML, millimetres), as ``epipolar calibrate --board points3d:`` reads it."""
        ids, pts = self.corners_m()
        lines = ["# a cube with ArUco markers on three faces (epipolar synth): point 4 * marker + corner",
                 "units: mm", f"dictionary: {self.dictionary}", "points:"]
        lines += [f"  - [{int(i)}, {1000 * p[0]:.6f}, {1000 * p[1]:.6f}, {1000 * p[2]:.6f}]" for i, p in zip(ids, pts)]
        return "\n".join(lines) + "\n"

    def to_dict(self) -> dict:
        return {"side_m": self.side_m, "markers_per_side": self.markers_per_side, "marker_m": self.marker_m,
                "dictionary": self.dictionary}


class _CubeScene:
    """The cube seen along object-frame rays: marked faces at x, y, z = 0, plain faces opposite them."""

    def __init__(self, cube: MarkerCube, cam_from_object: Pose) -> None:
        from epipolar.detection.markers import parse_dictionary

        self.cube = cube
        self.board_from_cam_R = cam_from_object.R.T
        self.origin_b = -cam_from_object.R.T @ cam_from_object.t
        _, dic = parse_dictionary(cube.dictionary)
        n = int(dic.markerSize) + 2
        self.bits = {m: (cv2.aruco.generateImageMarker(dic, m, n, borderBits=1) > 127).astype(np.float32)
                     for m, _, _ in cube.markers()}
        self.markers = cube.markers()

    def reflectance(self, rays_b: np.ndarray) -> np.ndarray:
        shape = rays_b.shape[:-1]
        rays = rays_b.reshape(-1, 3)
        s = self.cube.side_m
        best = np.full(len(rays), np.inf)
        out = np.full(len(rays), -1.0, dtype=np.float32)
        o = self.origin_b
        for axis in range(3):
            for plane in (0.0, s):
                with np.errstate(divide="ignore", invalid="ignore"):
                    lam = (plane - o[axis]) / rays[:, axis]
                hit = np.isfinite(lam) & (lam > 0) & (lam < best)
                p = o + lam[:, None] * rays
                for other in range(3):
                    if other != axis:
                        hit &= (p[:, other] >= 0) & (p[:, other] <= s)
                if not hit.any():
                    continue
                best[hit] = lam[hit]
                if plane == s:
                    out[hit] = 0.75
                    continue
                face = {2: 0, 0: 1, 1: 2}[axis]
                out[hit] = self._face(face, p[hit])
        return out.reshape(shape)

    def _face(self, face: int, points: np.ndarray) -> np.ndarray:
        _, ex, ey = _FACES[face]
        val = np.ones(len(points), dtype=np.float32)
        m_side = self.cube.marker_m
        for m, f, centre in self.markers:
            if f != face:
                continue
            bits = self.bits[m]
            n = bits.shape[0]
            u = (points - centre) @ ex + m_side / 2
            v = (points - centre) @ ey + m_side / 2
            col = np.floor(u / m_side * n).astype(np.int64)
            row = np.floor(v / m_side * n).astype(np.int64)
            inside = (col >= 0) & (col < n) & (row >= 0) & (row < n)
            val[inside] = bits[row[inside], col[inside]]
        return val


def render_cube(camera: CameraModel, cube: MarkerCube, cam_from_object: Pose, *,
                options: RenderOptions = RenderOptions(), rng: np.random.Generator | None = None) -> np.ndarray:
    """Render the cube at ``cam_from_object`` (grey uint8 image, as :func:`~epipolar.synth.boards.render_board`)."""
    check_type(camera, CameraModel, "camera")
    check_type(cube, MarkerCube, "cube")
    check_type(cam_from_object, Pose, "cam_from_object")
    return render_reflectance(camera, _CubeScene(cube, cam_from_object), options,
                              rng if rng is not None else np.random.default_rng(0), what="a marker cube")


def _visible(camera: CameraModel, cube: MarkerCube, cam_from_object: Pose,
             margin_px: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ids, (N, 3) points and (N, 2) true pixels of the marker corners the camera sees."""
    ids, pts = cube.corners_m()
    centre_obj = cam_from_object.inverse().t
    keep = np.zeros(len(ids), bool)
    for m, f, centre in cube.markers():
        origin, ex, ey = _FACES[f]
        inward = np.cross(ex, ey)
        to_cam = centre_obj - centre
        cos = float(-inward @ to_cam) / float(np.linalg.norm(to_cam))
        if cos > math.cos(math.radians(MAX_MARKER_ANGLE_DEG)):
            keep[4 * m:4 * m + 4] = True
    px = camera.project_from(pts, cam_from_object)
    w, h = camera.image_size.cv
    depth = cam_from_object.apply(pts)[:, 2]
    inside = (depth > 0) & (px[:, 0] >= margin_px) & (px[:, 0] <= w - 1 - margin_px) & (px[:, 1] >= margin_px) & (
        px[:, 1] <= h - 1 - margin_px)
    keep &= inside
    for m in range(cube.n_markers):  # a marker counts whole or not at all
        if not keep[4 * m:4 * m + 4].all():
            keep[4 * m:4 * m + 4] = False
    return ids[keep], pts[keep], px[keep]


def random_cube_poses(camera: CameraModel, cube: MarkerCube, n: int, *, rng: np.random.Generator,
                      distance_m: tuple[float, float] = (0.3, 0.5), max_jitter_deg: float = 15.0,
                      margin_px: float = 10.0) -> list[Pose]:
    """``cam_from_object`` poses from which the camera sees the three marked faces, spread over its image.

    Raises
    ------
    InputError
        When no pose shows every marker (a camera too narrow for the cube at that distance).
    """
    check_int(n, "n", low=1)
    centre = np.full(3, cube.side_m / 2)
    diag = -np.ones(3) / math.sqrt(3)
    poses = []
    for _ in range(n):
        for _try in range(500):
            axis = np.cross(diag, rng.normal(size=3))
            d = rotation_about(axis, math.radians(max_jitter_deg) * math.sqrt(rng.uniform())) @ diag
            eye = centre + rng.uniform(*distance_m) * d
            aim = centre + rng.normal(0.0, 0.35 * cube.side_m, 3)
            world_from_cam = look_at(eye, aim, up=(0.0, 0.0, -1.0))
            roll = rotation_about([0.0, 0.0, 1.0], rng.uniform(-math.pi, math.pi))
            pose = (world_from_cam @ Pose(roll, np.zeros(3))).inverse()
            ids, _, _ = _visible(camera, cube, pose, margin_px)
            if len(ids) == 4 * cube.n_markers:
                poses.append(pose)
                break
        else:
            raise InputError(f"no pose at {distance_m[0]:g}-{distance_m[1]:g} m shows the whole "
                             "cube; give another distance_m")
    return poses


@dataclass(frozen=True, eq=False)
class SyntheticCubeView:
    """One rendered view of the cube: its file, pose, and the true pixels of the corners seen."""

    name: str
    cam_from_object: Pose
    ids: np.ndarray = field(repr=False)
    corners_px: np.ndarray = field(repr=False)


@dataclass(frozen=True, eq=False)
class SyntheticCubeSet:
    """Views of the marker cube through a known camera, with its 3-D point file.

    Attributes
    ----------
    camera : CameraModel
    cube : MarkerCube
    views : tuple of SyntheticCubeView
    seed : int
    folder : Path or None
        Where ``view_000.png``, ..., ``cube.yaml`` and ``truth.json`` are (None when projected only).
    """

    camera: CameraModel
    cube: MarkerCube
    views: tuple[SyntheticCubeView, ...]
    seed: int
    folder: Path | None

    @property
    def points3d_path(self) -> Path:
        if self.folder is None:
            raise InputError("this set was only projected: it has no files")
        return self.folder / "cube.yaml"

    @property
    def image_paths(self) -> list[Path]:
        if self.folder is None:
            raise InputError("this set was only projected: it has no files")
        return [self.folder / v.name for v in self.views]

    def to_dict(self) -> dict:
        return {"format": CUBE_TRUTH_FORMAT, "camera": truth_camera_to_dict(self.camera), "cube": self.cube.to_dict(),
                "seed": self.seed, "views": [{"file": v.name, "cam_from_object": v.cam_from_object.to_dict(),
                                              "ids": [int(i) for i in v.ids], "corners_px": v.corners_px.tolist()}
                                             for v in self.views]}


def render_cube_set(camera: CameraModel, out_dir: str | os.PathLike | None, *, cube: MarkerCube = MarkerCube(),
                    n_views: int = 5, seed: int = 0, options: RenderOptions = RenderOptions(),
                    poses: Sequence[Pose] | None = None, margin_px: float = 10.0) -> SyntheticCubeSet:
    """Render views of the marker cube: ``view_000.png``, ..., ``cube.yaml`` (its points) and ``truth.json``.

    Parameters
    ----------
    camera : CameraModel
    out_dir : path or None
        None projects only (no files).
    cube : MarkerCube
    n_views : int
    seed : int
        Seeds the poses (``[seed, 4]``) and each image's texture and noise (``[seed, 1, view]``).
    options : RenderOptions
    poses : sequence of Pose, optional
        ``cam_from_object`` per view; default :func:`random_cube_poses`.
    margin_px : float

    Returns
    -------
    SyntheticCubeSet

    Raises
    ------
    InputError
        On bad arguments, or if ``out_dir`` cannot be written.
    """
    check_type(camera, CameraModel, "camera")
    check_type(cube, MarkerCube, "cube")
    check_int(seed, "seed", low=0)
    if poses is None:
        poses = random_cube_poses(camera, cube, n_views, rng=np.random.default_rng([int(seed), 4]),
                                  margin_px=margin_px)
    views = []
    for k, pose in enumerate(poses):
        check_type(pose, Pose, f"poses[{k}]")
        ids, _, px = _visible(camera, cube, pose, margin_px)
        views.append(SyntheticCubeView(f"view_{k:03d}.png", pose, ids, px))
    folder = None if out_dir is None else output_folder(out_dir)
    result = SyntheticCubeSet(camera, cube, tuple(views), int(seed), folder)
    if folder is not None:
        for k, v in enumerate(views):
            image = render_cube(camera, cube, v.cam_from_object, options=options,
                                rng=np.random.default_rng([int(seed), 1, k]))
            write_set_file(folder, v.name, encode_image(image))
        write_set_file(folder, "cube.yaml", cube.points3d_yaml().encode())
        write_set_file(folder, "truth.json", to_json(result.to_dict()).encode())
    return result


def cube_detections(result: SyntheticCubeSet, target: PointTarget, *, noise_px: float = 0.0,
                    rng: np.random.Generator | None = None) -> list[Detection]:
    """What the marker detector would report from the truth, with Gaussian noise of ``noise_px`` per axis.

    ``ids`` are rows of ``target.points_m`` (the target of the cube's point file).
    """
    noise = check_number(noise_px, "noise_px", low=0.0)
    rng = np.random.default_rng(0) if rng is None else rng
    out = []
    for v in result.views:
        rows = target.rows_of(v.ids)
        order = np.argsort(rows)
        px = v.corners_px[order] + (rng.normal(0.0, noise, v.corners_px.shape) if noise > 0 else 0.0)
        name = str((result.folder or Path(".")) / v.name)
        out.append(Detection(name=name, status=DetectionStatus.FOUND, image_size=result.camera.image_size, corners_px=px,
                             ids=rows[order], detector="truth"))
    return out


def load_cube_truth(path: str | os.PathLike) -> SyntheticCubeSet:
    """Read a set written by :func:`render_cube_set`.

    Raises
    ------
    InputError
        If the file cannot be read.
    FileFormatError
        If it is not a cube truth file.
    """
    path, data, where = read_truth_json(path, CUBE_TRUTH_FORMAT)
    with truth_fields(where):
        views = tuple(SyntheticCubeView(v["file"], Pose.from_dict(v["cam_from_object"]),
                                        np.asarray(v["ids"], dtype=np.int64),
                                        np.asarray(v["corners_px"], dtype=np.float64).reshape(-1, 2))
                      for v in data["views"])
        return SyntheticCubeSet(truth_camera_from_dict(data["camera"]), MarkerCube(**data["cube"]), views,
                                int(data["seed"]), path.parent)
