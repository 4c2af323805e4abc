"""Calibration-target images rendered through a known camera, and board poses to render them at.

The renderer works backwards, from pixels to the board: every supersample position of
every pixel is turned into a ray by the camera's own un-projection (OpenCV's
``undistortPoints``, ``cv2.fisheye.undistortPoints`` for fisheye lenses), the ray is
intersected with the board plane, and the board's exact pattern (``Board.intensity``) is
read there. Averaging the supersamples of a pixel is a box filter over the pixel's area,
so edges land where the geometry puts them and detected corners agree with the truth
(``board_corners_px``, OpenCV's own projection) to a few hundredths of a pixel.

Two things keep it fast without giving up exactness:

* The expensive un-projection is done once per camera, on the grid of pixel *corners*, and
  cached; a supersample's ray is the bilinear interpolation of its pixel's four corner
  rays. The rays change smoothly over a pixel, so the interpolation error is below
  0.001 px (``tests/test_synth.py`` measures it).
* Only pixels near an edge are supersampled. The pattern is first read at the pixel
  corners; a pixel whose corners, and whose neighbours' corners, all read the same is
  uniform. This misses only features thinner than about one pixel, which no detector can
  use anyway (``RenderOptions(adaptive=False)`` supersamples every pixel).

Everything random (background texture, lighting direction, noise) comes from the
``numpy.random.Generator`` passed in, so a seed fixes every pixel.
"""

from __future__ import annotations

import logging
import math
from typing import Protocol

import cv2
import numpy as np

from epipolar.core.camera import CameraModel, ImageSize
from epipolar.core.checks import check_int
from epipolar.core.errors import InputError
from epipolar.core.geometry import Pose, rotation_about, rotation_to
from epipolar.synth.options import Background, RenderOptions, check_number, check_type
from epipolar.synth.rays import ray_map, sample_weights, unproject_checked
from epipolar.targets.board import Board

__all__ = [
    "background_image", "board_corners_px", "CHUNK_SAMPLES", "default_distances", "lighting",
    "outline_board", "plane_hits", "PlanarScene", "random_board_poses", "render_board", "render_reflectance", "rotation_to",
    "SHEET_MARGIN_QUIET_ZONES", "sheet_rect", "supersample", "visible_points",
]


log = logging.getLogger(__name__)

# The printed sheet is white out to this many quiet zones beyond the pattern's extent.
SHEET_MARGIN_QUIET_ZONES = 1.5

CHUNK_SAMPLES = 1 << 20  # supersamples processed at once: bounds memory at ~100 MB


def sheet_rect(board: Board) -> tuple[float, float, float, float]:
    x0, y0, x1, y1 = board.extent_m()
    m = SHEET_MARGIN_QUIET_ZONES * board.quiet_zone_m
    return (x0 - m, y0 - m, x1 + m, y1 + m)


def plane_hits(origin_b: np.ndarray, rays_b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where (..., 3) rays from ``origin_b`` meet the plane z = 0 of their frame: ``(hit, x, y)``."""
    dz = rays_b[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = -origin_b[2] / dz
    hit = np.isfinite(lam) & (lam > 0)
    lam = np.where(hit, lam, 0.0)
    return hit, origin_b[0] + lam * rays_b[..., 0], origin_b[1] + lam * rays_b[..., 1]


class PlanarScene(Protocol):
    """What :func:`render_reflectance` asks of a scene: the rotation into the plane's frame, and what a ray finds."""

    board_from_cam_R: np.ndarray  # (3, 3)

    def reflectance(self, rays_b: np.ndarray) -> np.ndarray:
        """(...,) reflectance along (..., 3) rays in the plane's frame; -1 where nothing is hit."""
        ...


class _Scene:
    """One board at one pose, seen along board-frame rays: what reflectance a ray finds."""

    def __init__(self, board: Board, cam_from_board: Pose) -> None:
        self.board = board
        self.board_from_cam_R = cam_from_board.R.T
        self.origin_b = -cam_from_board.R.T @ cam_from_board.t  # camera centre, board frame
        self.sheet = sheet_rect(board)
        # The board's z axis points into it, away from a camera that sees its front.
        self.front = self.origin_b[2] < 0

    def reflectance(self, rays_b: np.ndarray) -> np.ndarray:
        """(...,) reflectance along (..., 3) board-frame rays; -1 where the sheet is missed."""
        hit, x, y = plane_hits(self.origin_b, rays_b)
        sx0, sy0, sx1, sy1 = self.sheet
        hit &= (x >= sx0) & (x < sx1) & (y >= sy0) & (y < sy1)
        out = np.full(hit.shape, -1.0, dtype=np.float32)
        if self.front:
            out[hit] = self.board.intensity(x[hit], y[hit])
        else:
            out[hit] = 1.0  # the back of the sheet is blank paper
        return out


def background_image(size: ImageSize, options: RenderOptions, rng: np.random.Generator) -> np.ndarray:
    """(H, W) float32 background reflectance: flat, or smooth noise over a few scales."""
    w, h = size.cv
    mean = options.background_reflectance
    if options.background is Background.FLAT:
        return np.full((h, w), mean, dtype=np.float32)
    texture = np.zeros((h, w), dtype=np.float32)
    for scale_px, weight in ((96.0, 1.0), (24.0, 0.6), (6.0, 0.25)):
        gh, gw = math.ceil(h / scale_px) + 2, math.ceil(w / scale_px) + 2
        coarse = rng.standard_normal((gh, gw)).astype(np.float32)
        big = cv2.resize(coarse, (round(gw * scale_px), round(gh * scale_px)), interpolation=cv2.INTER_CUBIC)
        texture += weight * big[:h, :w]
    texture /= max(float(texture.std()), 1e-6)
    return np.clip(mean + 0.15 * texture, 0.02, 0.98)


def lighting(camera: CameraModel, options: RenderOptions, rng: np.random.Generator) -> np.ndarray | None:
    """(H, W) float32 multiplicative illumination, or None when uniform."""
    if options.lighting_gradient == 0 and options.vignetting == 0:
        return None
    w, h = camera.image_size.cv
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    light = np.ones((h, w), dtype=np.float32)
    if options.lighting_gradient > 0:
        phi = rng.uniform(0.0, 2 * np.pi)
        c, s = math.cos(phi), math.sin(phi)
        span = abs(c) * (w - 1) + abs(s) * (h - 1)
        light *= 1.0 + options.lighting_gradient * ((xs - (w - 1) / 2) * c + (ys - (h - 1) / 2) * s) / span
    if options.vignetting > 0:
        cx, cy = camera.cx, camera.cy
        r2 = (xs - cx) ** 2 + (ys - cy) ** 2
        r2_max = max((x - cx) ** 2 + (y - cy) ** 2 for x in (-0.5, w - 0.5) for y in (-0.5, h - 0.5))
        light *= 1.0 - options.vignetting * r2 / r2_max
    return light


def render_board(camera: CameraModel, board: Board, cam_from_board: Pose, *,
                 options: RenderOptions = RenderOptions(), rng: np.random.Generator | None = None) -> np.ndarray:
    """Render what ``camera`` sees of ``board`` at ``cam_from_board``.

    Parameters
    ----------
    camera : CameraModel
        The camera, any lens model.
    board : Board
        The target; it is printed on a white sheet reaching 1.5 quiet zones
        (``board.quiet_zone_m``) beyond its pattern.
    cam_from_board : Pose
        Board pose, metres (``docs/conventions.md``).
    options : RenderOptions
        Anti-aliasing, blur, noise, levels, lighting and background.
    rng : numpy.random.Generator, optional
        Source of the background texture, lighting direction and noise. None means a
        generator seeded with 0, so the result is always reproducible.

    Returns
    -------
    (H, W) uint8 ndarray
        Grey image; pixel ``(x, y)`` is ``image[y, x]``.

    Raises
    ------
    InputError
        If an argument has the wrong type.

    Notes
    -----
    Rays that miss the board plane, hit it behind the camera, miss the sheet, or lie
    outside the lens' field (where the model cannot be inverted) show the background.
    """
    check_type(camera, CameraModel, "camera")
    check_type(board, Board, "board")
    check_type(cam_from_board, Pose, "cam_from_board")
    check_type(options, RenderOptions, "options")
    if rng is None:
        rng = np.random.default_rng(0)
    check_type(rng, np.random.Generator, "rng")
    return render_reflectance(camera, _Scene(board, cam_from_board), options, rng, what=board.spec)


def render_reflectance(camera: CameraModel, scene: PlanarScene, options: RenderOptions, rng: np.random.Generator, *,
                       what: str = "a planar scene") -> np.ndarray:
    """:func:`render_board`'s pipeline for any planar scene (a board, a marker, a cube's faces).

    Reflectance is read at the pixel corners, pixels near an edge are supersampled, and the
    background, levels, lighting, blur and noise of ``options`` are applied (``rng`` draws
    them). ``what`` names the scene in the debug log. Arguments are not checked: the
    ``render_*`` functions check theirs first.
    """
    w, h = camera.image_size.cv
    rays, ray_ok = ray_map(camera)
    pixel_ok = ray_ok[:-1, :-1] & ray_ok[1:, :-1] & ray_ok[:-1, 1:] & ray_ok[1:, 1:]

    # Reflectance at the pixel corners decides which pixels need supersampling.
    rays_b = rays.reshape(-1, 3).astype(np.float64) @ scene.board_from_cam_R.T
    corner: np.ndarray = np.full(ray_ok.size, -1.0, dtype=np.float32)
    ok = ray_ok.ravel()
    corner[ok] = scene.reflectance(rays_b[ok])
    corner = corner.reshape(h + 1, w + 1)
    c00, c01, c10, c11 = corner[:-1, :-1], corner[:-1, 1:], corner[1:, :-1], corner[1:, 1:]
    if options.adaptive and options.supersample > 1:
        mixed = (c00 != c01) | (c00 != c10) | (c00 != c11)
        # A feature can cross a pixel between its corners; it then shows in a neighbour.
        mixed = cv2.dilate(mixed.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    else:  # every pixel sampled (with one sample, at its centre)
        mixed = np.ones((h, w), dtype=bool)
    mixed &= pixel_ok

    background = background_image(camera.image_size, options, rng)
    refl = np.where(pixel_ok & (c00 >= 0), c00, background)
    idx = np.argwhere(mixed)
    if len(idx):
        total, n_bg = supersample(rays_b.reshape(h + 1, w + 1, 3), idx, scene, options.supersample)
        rows, cols = idx[:, 0], idx[:, 1]
        refl[rows, cols] = (total + n_bg * background[rows, cols]) / options.supersample**2
    log.debug("rendered %s: %d of %d pixels supersampled", what, len(idx), w * h)

    grey: np.ndarray = options.black_level + (options.white_level - options.black_level) * refl
    light = lighting(camera, options, rng)
    if light is not None:
        grey *= light
    if options.blur_sigma_px > 0:
        grey = cv2.GaussianBlur(grey, (0, 0), options.blur_sigma_px, borderType=cv2.BORDER_REPLICATE)
    if options.noise_sigma > 0:
        grey += rng.normal(0.0, options.noise_sigma, grey.shape).astype(np.float32)
    return np.clip(np.rint(grey), 0, 255).astype(np.uint8)


def supersample(rays_b: np.ndarray, idx: np.ndarray, scene: PlanarScene, s: int) -> tuple[np.ndarray, np.ndarray]:
    """Sum of sheet reflectance and count of background samples over each listed pixel.

    ``rays_b`` is the (H+1, W+1, 3) corner-ray grid in the board frame, ``idx`` (M, 2) the
    (row, col) of the pixels. With ``s == 1`` the one sample is the pixel centre.
    """
    weights = sample_weights(s)  # (S, 4)
    total = np.empty(len(idx), dtype=np.float64)
    n_bg = np.empty(len(idx), dtype=np.float64)
    step = max(1, CHUNK_SAMPLES // len(weights))
    for start in range(0, len(idx), step):
        r, c = idx[start : start + step, 0], idx[start : start + step, 1]
        corners = np.stack([rays_b[r, c], rays_b[r, c + 1], rays_b[r + 1, c], rays_b[r + 1, c + 1]], axis=1)
        samples = np.einsum("sk,mkc->msc", weights, corners)  # (m, S, 3)
        value = scene.reflectance(samples)
        on_sheet = value >= 0
        total[start : start + step] = np.where(on_sheet, value, 0.0).sum(axis=1)
        n_bg[start : start + step] = (~on_sheet).sum(axis=1)
    return total, n_bg


def visible_points(camera: CameraModel, points_b: np.ndarray, cam_from_board: Pose, *,
             margin_px: float) -> tuple[np.ndarray, np.ndarray]:
    """(N,) mask of board-frame points the camera sees in its image, and their (N, 2) pixels.

    Seen means: in front of the camera, on the front of the board, projected at least
    ``margin_px`` inside the image, and inside the lens' field (the pixel un-projects back
    onto the point's ray, which fails where a fisheye model folds over or is clamped).
    """
    n = len(points_b)
    px = np.full((n, 2), np.nan)
    seen = np.zeros(n, dtype=bool)
    points_cam = cam_from_board.apply(points_b)
    facing = (-cam_from_board.R.T @ cam_from_board.t)[2] < 0
    front = points_cam[:, 2] > 0
    if not facing or not np.any(front):
        return seen, px
    px[front] = camera.project_from(points_b[front], cam_from_board)
    w, h = camera.image_size.cv
    inside = front.copy()
    inside[front] = (
        np.all(np.isfinite(px[front]), axis=1)
        & (px[front, 0] >= -0.5 + margin_px) & (px[front, 0] <= w - 0.5 - margin_px)
        & (px[front, 1] >= -0.5 + margin_px) & (px[front, 1] <= h - 0.5 - margin_px)
    )
    if np.any(inside):
        xy = camera.normalize(px[inside])
        ray = np.column_stack([xy, np.ones(len(xy))])
        ray /= np.linalg.norm(ray, axis=1, keepdims=True)
        truth = points_cam[inside] / np.linalg.norm(points_cam[inside], axis=1, keepdims=True)
        angle = np.linalg.norm(np.cross(ray, truth), axis=1)
        seen[inside] = np.all(np.isfinite(xy), axis=1) & (angle * camera.fx < 1e-2)
    return seen, px


def board_corners_px(camera: CameraModel, board: Board, cam_from_board: Pose, *,
                     margin_px: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The true image positions of the board points the camera sees.

    Parameters
    ----------
    camera : CameraModel
    board : Board
    cam_from_board : Pose
        Board pose, metres.
    margin_px : float
        Keep only points at least this far inside the image border, pixels.

    Returns
    -------
    ids : (N,) int ndarray
        Board point indices (``board.points_board`` rows; ChArUco corner ids).
    corners_px : (N, 2) float ndarray
        Their projections (``CameraModel.project_from``), pixels.

    Raises
    ------
    InputError
        If an argument has the wrong type or ``margin_px`` is negative.
    """
    check_type(camera, CameraModel, "camera")
    check_type(board, Board, "board")
    check_type(cam_from_board, Pose, "cam_from_board")
    margin_px = check_number(margin_px, "margin_px", low=0.0)
    seen, px = visible_points(camera, board.points_board, cam_from_board, margin_px=margin_px)
    ids = np.flatnonzero(seen)
    return ids, px[ids]


def outline_board(board: Board, *, per_side: int = 16) -> np.ndarray:
    """(4 * per_side, 3) points around the pattern plus its quiet zone, board frame."""
    return board.sheet_outline_m(per_side)


def default_distances(camera: CameraModel, board: Board) -> tuple[float, float]:
    """Distances at which the board (with quiet zone) spans 70 % and 20 % of the image width."""
    x0, y0, x1, y1 = board.extent_m()
    side_m = max(x1 - x0, y1 - y0) + 2 * board.quiet_zone_m
    w = camera.image_size.width
    return camera.fx * side_m / (0.7 * w), camera.fx * side_m / (0.2 * w)


def random_board_poses(camera: CameraModel, board: Board, n: int, *, rng: np.random.Generator,
                       distance_m: float | tuple[float, float] | None = None, max_tilt_deg: float = 50.0,
                       max_roll_deg: float = 20.0, fully_visible: bool = True,
                       margin_px: float = 20.0) -> list[Pose]:
    """Varied board poses that the camera sees, for calibration data sets.

    The board's centre is aimed at points spread over the whole image (a shuffled 3x3 grid
    of cells, so corners are covered), at distances spread log-uniformly over
    ``distance_m``, facing the camera, then tilted by up to ``max_tilt_deg`` about a random
    axis in the board plane (both board axes get tilts) and rolled by up to
    ``max_roll_deg`` about its normal. Candidates are drawn until one is visible.

    Parameters
    ----------
    camera : CameraModel
    board : Board
    n : int
        Number of poses.
    rng : numpy.random.Generator
    distance_m : float or (float, float), optional
        Distance (range) from the camera to the board's centre, metres. Default: the range
        over which the board, quiet zone included, spans 70 % to 20 % of the image width.
    max_tilt_deg : float
        Largest angle between the board's normal and the line of sight to its centre, degrees.
    max_roll_deg : float
        Largest rotation about the board's normal, degrees.
    fully_visible : bool
        True: every board point at least ``margin_px`` inside the image, and the pattern's
        quiet zone inside the image. False: the centre may be aimed up to 25 % beyond the
        image border and a pose needs only a quarter of its points (at least 4) seen.
    margin_px : float
        Required distance of the board points from the image border, pixels.

    Returns
    -------
    list of Pose
        ``cam_from_board`` poses, metres.

    Raises
    ------
    InputError
        On bad arguments, or when no visible pose is found (board too large or too far).
    """
    check_type(camera, CameraModel, "camera")
    check_type(board, Board, "board")
    check_type(rng, np.random.Generator, "rng")
    check_int(n, "n", low=1, what="a positive number of poses")
    if distance_m is None:
        d_near, d_far = default_distances(camera, board)
    elif np.ndim(distance_m) == 0:
        d_near = d_far = check_number(distance_m, "distance_m", low=0.0, low_open=True)
    elif np.shape(distance_m) == (2,):
        assert isinstance(distance_m, (tuple, list, np.ndarray))
        d_near = check_number(distance_m[0], "distance_m[0]", low=0.0, low_open=True)
        d_far = check_number(distance_m[1], "distance_m[1]", low=d_near)
    else:
        raise InputError(f"distance_m: expected a distance or a (near, far) pair in metres, got {distance_m!r}")
    max_tilt = math.radians(check_number(max_tilt_deg, "max_tilt_deg", low=0.0, high=85.0))
    max_roll = math.radians(check_number(max_roll_deg, "max_roll_deg", low=0.0, high=180.0))
    margin_px = check_number(margin_px, "margin_px", low=0.0)

    w, h = camera.image_size.cv
    x0, y0, x1, y1 = board.extent_m()
    centre_b = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    points_b = board.points_board
    outline_b = outline_board(board)
    reach = 0.0 if fully_visible else 0.25
    need = len(points_b) if fully_visible else max(4, math.ceil(0.25 * len(points_b)))
    tries_per_pose = 400
    poses: list[Pose] = []
    cells: list = []
    while len(poses) < n:
        if not cells:
            cells = list(rng.permutation(9))
        cell = int(cells.pop())
        for attempt in range(tries_per_pose):
            if attempt < tries_per_pose // 2:  # aim into this cell, then anywhere
                u = (cell % 3 + rng.uniform()) / 3
                v = (cell // 3 + rng.uniform()) / 3
            else:
                u, v = rng.uniform(size=2)
            target_px = np.array([(-reach + (1 + 2 * reach) * u) * w - 0.5, (-reach + (1 + 2 * reach) * v) * h - 0.5])
            direction = unproject_checked(camera, target_px.reshape(1, 2))[0]
            if direction[2] <= 0:  # outside the lens' field
                continue
            distance = math.exp(rng.uniform(math.log(d_near), math.log(d_far)))
            tilt = max_tilt * math.sqrt(rng.uniform())  # uniform over the disc of tilts
            tilt_axis = rng.uniform(0, 2 * np.pi)
            roll = rng.uniform(-max_roll, max_roll)
            R = (rotation_to(direction)
                 @ rotation_about([math.cos(tilt_axis), math.sin(tilt_axis), 0.0], tilt)
                 @ rotation_about([0.0, 0.0, 1.0], roll))
            pose = Pose(R, distance * direction - R @ centre_b)
            seen, _ = visible_points(camera, points_b, pose, margin_px=margin_px)
            if seen.sum() < need:
                continue
            if fully_visible and not visible_points(camera, outline_b, pose, margin_px=0.0)[0].all():
                continue
            poses.append(pose)
            break
        else:
            raise InputError(
                f"synthetic views: found no pose in which the camera sees the board "
                f"({board.describe()}) at {d_near:.3g}-{d_far:.3g} m after {tries_per_pose} tries; "
                "give a distance_m range that fits it in the image"
            )
    return poses
