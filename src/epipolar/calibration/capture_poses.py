"""Board poses a person can hold in front of a camera, as guided capture proposes them: the
candidates, the start sequence, the ghost outline drawn on the live image, the overlap of the
live board with it, and the pose in words.

A pose is made as a person makes one: the board's centre placed at a point of the image, at a
distance, facing the camera, then tilted about an axis in its own plane (one edge or corner
away) by up to about 50°. Only poses whose whole pattern, with its quiet zone, stays in view
are proposed: a board half out of view cannot be matched against its outline.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from epipolar.core.camera import CameraModel, ImageSize, LensModel
from epipolar.core.geometry import Pose, rotation_about, rotation_to
from epipolar.detection.types import Detection
from epipolar.targets.board import Board, BoardKind

__all__ = [
    "board_quad", "describe_move", "guess_camera", "HeldPose", "holdable_poses", "in_view", "outline_px",
    "place_board", "quad_px", "quads_px", "sheet_outline", "start_sequence",
]

#: Widths of the image the board (pattern and quiet zone) spans at the nearest and farthest pose proposed.
SPAN_NEAR, SPAN_FAR = 0.7, 0.25

_EDGE_WORDS = ["right edge", "bottom-right corner", "bottom edge", "bottom-left corner", "left edge",
               "top-left corner", "top edge", "top-right corner"]


@dataclass(frozen=True)
class HeldPose:
    """A board pose as guidance proposes it.

    Attributes
    ----------
    cam_from_board : Pose
        In the frame of the camera estimate it was made with, metres.
    centre : (float, float)
        Where the board's centre sits, as a fraction of the image width and height.
    span : float
        Width of the image the board spans (pattern and quiet zone), 0..1.
    tilt_deg : float
        Angle between the board's normal and the line of sight to its centre.
    away_deg : float
        Direction, in the board's plane, of the edge that is turned away (0: its right edge,
        90: its bottom edge; image-like, y down).
    label : str
        What it is for ("start: facing the camera", "next best").
    """

    cam_from_board: Pose
    centre: tuple[float, float]
    span: float
    tilt_deg: float
    away_deg: float
    label: str = ""


def _sheet_side_m(board: Board) -> float:
    x0, y0, x1, y1 = board.extent_m()
    return max(x1 - x0, y1 - y0) + 2 * board.quiet_zone_m


def sheet_outline(board: Board, per_side: int = 12) -> np.ndarray:
    """Points around the pattern and its quiet zone, board frame (the sheet a person holds)."""
    return board.sheet_outline_m(per_side)


def _pattern_corners(board: Board) -> np.ndarray:
    """The four outermost board points (first row's ends, last row's ends), board frame, in quad order."""
    if board.kind is BoardKind.CHARUCO:
        cols, rows = board.cols - 1, board.rows - 1
    else:
        cols, rows = board.pattern_size
    pts = board.points_board
    return pts[[0, cols - 1, rows * cols - 1, (rows - 1) * cols]]


def guess_camera(size: ImageSize, model: LensModel = LensModel.STANDARD) -> CameraModel:
    """A camera to draw the first outlines with, before any calibration: a 60° lens across the
    width (pinhole models), or an equidistant fisheye of 180° across the diagonal."""
    w, h = size.cv
    if model is LensModel.FISHEYE:
        f = 0.5 * math.hypot(w, h) / (math.pi / 2)
        return CameraModel(size, model, np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1]]), np.zeros(4))
    f = 0.5 * w / math.tan(math.radians(30))
    return CameraModel(size, model, np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1]]),
                       np.zeros(model.n_dist))


def place_board(camera: CameraModel, board: Board, centre: tuple[float, float], span: float, tilt_deg: float,
                away_deg: float, *, label: str = "") -> HeldPose | None:
    """The pose with the board's centre at ``centre`` (fractions of the image), spanning about ``span`` of
    its width when facing the camera, then turned by ``tilt_deg`` with its ``away_deg`` edge away.

    Returns None when the centre lies outside the lens's field.
    """
    w, h = camera.image_size.cv
    q = np.array([[centre[0] * w - 0.5, centre[1] * h - 0.5]])
    ray = camera.unproject(q)[0]
    if not np.all(np.isfinite(ray)) or ray[2] <= 1e-6:
        return None
    # the distance at which the sheet spans `span` of the width, from the focal length near that ray
    distance = camera.fx * _sheet_side_m(board) / (span * w) * (1.0 if camera.model is not LensModel.FISHEYE else
                                                                1.0 / max(ray[2], 0.3))
    x0, y0, x1, y1 = board.extent_m()
    centre_b = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    a = math.radians(away_deg)
    axis = np.array([math.cos(a + math.pi / 2), math.sin(a + math.pi / 2), 0.0])  # the edge at `away` goes to +z
    R = rotation_to(ray / np.linalg.norm(ray)) @ rotation_about(axis, -math.radians(tilt_deg))
    pose = Pose(R, distance * ray / np.linalg.norm(ray) - R @ centre_b)
    return HeldPose(pose, (float(centre[0]), float(centre[1])), float(span), float(tilt_deg), float(away_deg) % 360,
                    label)


def _lit(camera: CameraModel, px: np.ndarray, margin_px: float) -> np.ndarray:
    """(N,) bool: the pixels within ``margin_px`` inside the camera's image circle (all, without one)."""
    c = camera.image_circle
    if c is None:
        return np.ones(len(px), dtype=bool)
    return np.asarray(np.hypot(px[:, 0] - c.centre_px[0], px[:, 1] - c.centre_px[1]) <= c.radius_px - margin_px)


def _in_view(camera: CameraModel, points_b: np.ndarray, pose: Pose, margin_px: float) -> bool:
    p = pose.apply(points_b)
    if np.any(p[:, 2] <= 1e-6):
        return False
    px = camera.project(p)
    w, h = camera.image_size.cv
    if not np.all(np.isfinite(px)):
        return False
    if np.any(px[:, 0] < margin_px - 0.5) or np.any(px[:, 1] < margin_px - 0.5) or \
            np.any(px[:, 0] > w - 0.5 - margin_px) or np.any(px[:, 1] > h - 0.5 - margin_px):
        return False
    if not _lit(camera, px, margin_px).all():  # a circular fisheye shows nothing outside its image circle
        return False
    # inside the field where the lens model inverts: a distortion extrapolated past its data folds back,
    # and an outline drawn there is no shape a board can make
    rays = camera.unproject(px)
    off = np.linalg.norm(rays - p / np.linalg.norm(p, axis=1, keepdims=True), axis=1)
    return bool(np.all(np.isfinite(rays)) and np.max(off) <= 1e-3)


def in_view(camera: CameraModel, board: Board, pose: Pose, *, margin_px: float = 4.0) -> bool:
    """Whether the whole sheet (pattern and quiet zone) is in view."""
    return _in_view(camera, sheet_outline(board), pose, margin_px)


def _in_view_many(camera: CameraModel, points_b: np.ndarray, R: np.ndarray, t: np.ndarray,
                  margin_px: float) -> np.ndarray:
    """:func:`_in_view` for many poses at once (``R`` (K, 3, 3), ``t`` (K, 3)): one projection and one inversion
    of all their points."""
    if not len(R):
        return np.zeros(0, dtype=bool)
    pts = np.einsum("kij,nj->kni", R, points_b) + t[:, None, :]  # (K, N, 3)
    ok = np.all(pts[..., 2] > 1e-6, axis=1)
    flat = np.where(ok[:, None, None], pts, np.array([0.0, 0.0, 1.0])).reshape(-1, 3)
    px = camera.project(flat)
    w, h = camera.image_size.cv
    with np.errstate(invalid="ignore"):
        inside = (np.isfinite(px).all(axis=1) & (px[:, 0] >= margin_px - 0.5) & (px[:, 1] >= margin_px - 0.5)
                  & (px[:, 0] <= w - 0.5 - margin_px) & (px[:, 1] <= h - 0.5 - margin_px))
        # the rim, with no margin: a view reaching it is what pins the lens down there (the hand's error
        # that takes the sheet past it costs a frame, not a wrong view)
        inside &= _lit(camera, np.where(np.isfinite(px), px, 0.0), 0.0)
        rays = camera.unproject(np.where(np.isfinite(px), px, 0.0))
        off = np.linalg.norm(rays - flat / np.linalg.norm(flat, axis=1, keepdims=True), axis=1)
    inside &= np.isfinite(off) & (off <= 1e-3)
    return ok & inside.reshape(len(R), -1).all(axis=1)


def holdable_poses(camera: CameraModel, board: Board, *, max_tilt_deg: float = 50.0,
                   positions: tuple[int, int] = (5, 4), spans: Sequence[float] = (0.6, 0.42, 0.3),
                   tilts_deg: Sequence[float] = (0.0, 25.0, 45.0), n_away: int = 8) -> list[HeldPose]:
    """Candidate poses over the whole image: centres on a grid, three distances, tilts up to ``max_tilt_deg``
    in ``n_away`` directions; only those whose whole sheet stays in view (with 3 % of the width to spare
    for the hand's error). The same poses as :func:`place_board` makes, made all at once."""
    w, h = camera.image_size.cv
    us, vs = np.linspace(0.14, 0.86, positions[0]), np.linspace(0.14, 0.86, positions[1])
    centres = [(float(u), float(v)) for v in vs for u in us]
    rays = camera.unproject(np.array([[u * w - 0.5, v * h - 0.5] for u, v in centres]))
    turns = [(float(tilt), 360.0 * k / n_away) for tilt in tilts_deg if tilt <= max_tilt_deg
             for k in range(1 if tilt == 0 else n_away)]
    R_turn = [rotation_about([math.cos(math.radians(a) + math.pi / 2), math.sin(math.radians(a) + math.pi / 2), 0.0],
                             -math.radians(tilt)) for tilt, a in turns]
    x0, y0, x1, y1 = board.extent_m()
    centre_b = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    side = _sheet_side_m(board)
    meta, Rs, ts = [], [], []
    for span in spans:
        for (u, v), ray in zip(centres, rays):
            if not np.all(np.isfinite(ray)) or ray[2] <= 1e-6:
                continue
            unit = ray / np.linalg.norm(ray)
            distance = camera.fx * side / (span * w) * (1.0 if camera.model is not LensModel.FISHEYE
                                                        else 1.0 / max(ray[2], 0.3))
            R_to = rotation_to(unit)
            for (tilt, away), Rt in zip(turns, R_turn):
                R = R_to @ Rt
                Rs.append(R)
                ts.append(distance * unit - R @ centre_b)
                meta.append(((u, v), span, tilt, away % 360))
    if not Rs:
        return []
    keep = _in_view_many(camera, sheet_outline(board, per_side=8), np.array(Rs), np.array(ts),
                         0.03 * camera.image_size.width)
    return [HeldPose(Pose(Rs[k], ts[k]), m[0], float(m[1]), m[2], m[3]) for k, m in enumerate(meta) if keep[k]]


def start_sequence(camera: CameraModel, board: Board) -> list[HeldPose]:
    """The first views, before a calibration exists: facing the camera, tilted about each axis, then
    two image corners tilted, so the first solve sees the focal length and the distortion."""
    plan = [((0.5, 0.5), 0.55, 0.0, 0.0, "start: facing the camera, in the middle"),
            ((0.5, 0.5), 0.5, 40.0, 180.0, "start: tilted, left edge away"),
            ((0.5, 0.5), 0.5, 40.0, 270.0, "start: tilted, top edge away"),
            ((0.3, 0.3), 0.35, 30.0, 225.0, "start: near the top-left corner"),
            ((0.7, 0.7), 0.35, 30.0, 45.0, "start: near the bottom-right corner")]
    out = []
    outline = sheet_outline(board)
    for centre, span, tilt, away, label in plan:
        for s in (span, 0.8 * span, 0.6 * span, 0.45 * span):  # farther until it fits this lens
            hp = place_board(camera, board, centre, s, tilt, away, label=label)
            if hp is not None and _in_view(camera, outline, hp.cam_from_board, 4.0):
                out.append(hp)
                break
    return out


def outline_px(camera: CameraModel, board: Board, pose: Pose, *, per_side: int = 12) -> np.ndarray:
    """The sheet's outline (pattern and quiet zone) in the image, pixels (the ghost)."""
    return camera.project(pose.apply(sheet_outline(board, per_side)))


def quad_px(camera: CameraModel, board: Board, pose: Pose) -> np.ndarray:
    """(4, 2): the outermost board points in the image, in quad order."""
    return camera.project(pose.apply(_pattern_corners(board)))


def quads_px(camera: CameraModel, board: Board, poses: Sequence[Pose]) -> np.ndarray:
    """(K, 4, 2): :func:`quad_px` of many poses, in one projection."""
    if not poses:
        return np.zeros((0, 4, 2))
    corners = _pattern_corners(board)
    R = np.array([p.R for p in poses])
    t = np.array([p.t for p in poses])
    pts = np.einsum("kij,nj->kni", R, corners) + t[:, None, :]
    return camera.project(pts.reshape(-1, 3)).reshape(len(poses), 4, 2)


def board_quad(det: Detection, board: Board) -> np.ndarray | None:
    """(4, 2): the outermost board points of a detection; for a partial view, from its homography."""
    if not det.found or len(det.ids) < 4:
        return None
    want = _pattern_corners(board)
    pts = board.points_board
    pos = {int(i): p for i, p in zip(det.ids, det.corners_px)}
    ids = [int(np.flatnonzero(np.all(pts == w, axis=1))[0]) for w in want]
    if all(i in pos for i in ids):
        return np.array([pos[i] for i in ids], dtype=np.float64)
    if len(det.ids) < 6:
        return None
    H, _ = cv2.findHomography(pts[det.ids, :2].astype(np.float64), det.corners_px.astype(np.float64))
    if H is None:
        return None
    q = cv2.perspectiveTransform(want[:, :2].reshape(-1, 1, 2).astype(np.float64), H)
    return q.reshape(4, 2)


def _place_words(centre: tuple[float, float]) -> str:
    col = 0 if centre[0] < 0.37 else (2 if centre[0] > 0.63 else 1)
    row = 0 if centre[1] < 0.37 else (2 if centre[1] > 0.63 else 1)
    return {(0, 0): "upper left", (1, 0): "top", (2, 0): "upper right", (0, 1): "left", (1, 1): "middle",
            (2, 1): "right", (0, 2): "lower left", (1, 2): "bottom", (2, 2): "lower right"}[(col, row)]


def describe_move(target: HeldPose, camera: CameraModel, board: Board, live: Detection | None = None) -> str:
    """The pose in words, relative to the live board when there is one.

    "move the board to the lower left, a little closer, and turn its top edge away about 30°".
    """
    tilt = round(target.tilt_deg / 5) * 5
    k = int(round(target.away_deg / 45.0)) % 8
    turn = "face the camera squarely" if tilt < 10 else f"turn its {_EDGE_WORDS[k]} away about {tilt:.0f}°"
    place = _place_words(target.centre)
    quad = board_quad(live, board) if live is not None else None
    if quad is None:
        size = "filling about half the view" if target.span >= 0.5 else (
            "about a third of the view wide" if target.span >= 0.35 else "about a quarter of the view wide")
        where = "in the middle of the view" if place == "middle" else f"at the {place} of the view"
        return f"hold the board {where}, {size}, and {turn}"
    w, h = camera.image_size.cv
    want = quad_px(camera, board, target.cam_from_board)
    shift = (want.mean(axis=0) - quad.mean(axis=0)) / np.array([w, h])
    parts = []
    if float(np.hypot(*shift)) > 0.08:
        parts.append(f"move the board to the {place}" if place != "middle" else "move the board to the middle")
    ratio = math.sqrt(max(cv2.contourArea(want.astype(np.float32)), 1.0) /
                      max(cv2.contourArea(quad.astype(np.float32)), 1.0))
    if ratio > 1.15:
        parts.append("closer" if ratio < 1.6 else "much closer")
    elif ratio < 0.87:
        parts.append("farther away" if ratio > 0.6 else "much farther away")
    parts.append(turn)
    return ", ".join(parts[:-1]) + (" and " if len(parts) > 1 else "") + parts[-1]
