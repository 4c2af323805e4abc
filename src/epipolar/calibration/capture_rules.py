"""What guided capture keeps and what it asks for next: features of a view (ROS camera_calibration's),
the keep rule, the stop target, coverage of the image and advice in words.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from epipolar.calibration.capture_poses import board_quad
from epipolar.calibration.capture_sharpness import EdgeWidths, resolution_scale
from epipolar.calibration.types import MonoCalibration
from epipolar.core.camera import ImageSize
from epipolar.core.checks import check_int
from epipolar.core.errors import InputError
from epipolar.core.quality import Reason, Verdict
from epipolar.core.units import parse_length
from epipolar.detection.types import Detection
from epipolar.targets.board import Board

__all__ = [
    "advice", "blur_reason", "board_motion", "Coverage", "coverage_of", "FrameOutcome", "GRID_CELLS", "KeepRule",
    "may_stop", "novelty", "Target", "view_features", "ViewFeatures",
]


GRID_CELLS = 4  # image coverage grid (cells per side) of the keep rule and the advice


@dataclass(frozen=True)
class ViewFeatures:
    """Where a board view sits, normalised to 0..1 as ROS ``camera_calibration`` computes it.

    Attributes
    ----------
    x, y : float
        Mean corner position, relative to the range the board's centre can take.
    size : float
        ``sqrt(board quad area / image area)``.
    skew : float
        ``min(1, 2 |90° - angle at the top-right outer corner|)`` (radians): 0 for a
        frontoparallel board, growing with tilt.
    cells : tuple of int
        Cells of the 4x4 image grid (``row * 4 + col``) that the corners reach.
    """

    x: float
    y: float
    size: float
    skew: float
    cells: tuple[int, ...] = ()

    def vector(self) -> np.ndarray:
        return np.array([self.x, self.y, self.size, self.skew])

    def distance(self, other: ViewFeatures) -> float:
        """L1 distance on (x, y, size, skew), ROS's measure of novelty."""
        return float(np.abs(self.vector() - other.vector()).sum())

    def to_dict(self) -> dict:
        return {"x": round(self.x, 5), "y": round(self.y, 5), "size": round(self.size, 5),
                "skew": round(self.skew, 5), "cells": list(self.cells)}

    @classmethod
    def from_dict(cls, d: dict) -> ViewFeatures:
        return cls(float(d["x"]), float(d["y"]), float(d["size"]), float(d["skew"]),
                   tuple(int(c) for c in d.get("cells", ())))


def _outer_corners(det: Detection, board: Board) -> np.ndarray | None:
    """The four outer board corners (up-left, up-right, down-right, down-left) of a detection; for a
    partial ChArUco view, where its homography puts them."""
    cols, rows = board.pattern_size
    pos = {int(i): p for i, p in zip(det.ids, det.corners_px)}
    wanted = [0, cols - 1, rows * cols - 1, (rows - 1) * cols]
    if board.kind.value == "charuco":
        return board_quad(det, board)
    if not all(w in pos for w in wanted):
        return None
    return np.array([pos[w] for w in wanted], dtype=np.float64)


def _angle(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
    ab, cb = a - b, c - b
    cos = float(ab @ cb / max(np.linalg.norm(ab) * np.linalg.norm(cb), 1e-12))
    return math.acos(max(-1.0, min(1.0, cos)))


def view_features(det: Detection, board: Board) -> ViewFeatures | None:
    """The :class:`ViewFeatures` of a found board (None when its outer corners are not seen).

    Parameters
    ----------
    det : Detection
        A detection with its ``image_size``.
    board : Board

    Returns
    -------
    ViewFeatures or None
    """
    if not det.found or det.image_size is None:
        return None
    quad = _outer_corners(det, board)
    if quad is None:
        return None
    w, h = det.image_size.cv
    ul, ur, dr, dl = quad
    a, b = dr - ul, dl - ur
    area = abs(float(a[0] * b[1] - a[1] * b[0])) / 2.0
    border = math.sqrt(area)
    xs, ys = det.corners_px[:, 0], det.corners_px[:, 1]
    px = min(1.0, max(0.0, (float(xs.mean()) - border / 2) / max(w - border, 1.0)))
    py = min(1.0, max(0.0, (float(ys.mean()) - border / 2) / max(h - border, 1.0)))
    size = math.sqrt(area / (w * h))
    skew = min(1.0, 2.0 * abs(math.pi / 2 - _angle(ul, ur, dr)))
    gx = np.clip(((xs + 0.5) / w * GRID_CELLS).astype(int), 0, GRID_CELLS - 1)
    gy = np.clip(((ys + 0.5) / h * GRID_CELLS).astype(int), 0, GRID_CELLS - 1)
    cells = tuple(sorted(set((gy * GRID_CELLS + gx).tolist())))
    return ViewFeatures(px, py, size, skew, cells)


@dataclass(frozen=True)
class KeepRule:
    """When a frame is kept (module docstring).

    Attributes
    ----------
    min_distance : float
        L1 distance on (x, y, size, skew) a view must exceed from every kept view (ROS: 0.2).
    use_coverage : bool
        Also keep a view that reaches an image cell (4x4 grid) no kept view reached.
    max_motion_px : float
        Largest mean corner motion since the previous frame, full-resolution pixels.
    max_edge_width_px : float
        Largest edge width (10-90 % rise, the wider of the board's two directions) of a kept view,
        pixels at an 800 px image diagonal (640x480), scaled with the diagonal
        (:mod:`~epipolar.calibration.capture_sharpness`). Soft or defocused photos widen both
        directions alike and move no corner, so this limit is loose: it refuses the views
        too blurred to measure well.
    max_motion_blur_px : float
        Largest directional part of the blur (``sqrt(worse² - better²)`` of the two directions'
        widths), pixels at an 800 px diagonal, scaled likewise: the smear of a board that moved
        during the exposure. Fitted on the real sets: their sharp photos reach 2.0 px (the
        OpenCV sample's left06), the synthetic sweep's moving frames 2.6 px and more.
    min_fraction : float
        Fraction of a chessboard's or circle grid's points that must be found (1: the whole board).
    min_charuco_points : int
        ChArUco corners a view needs (ChArUco boards are made to be seen in part).
    same_pose_px : float
        Stills: a photo whose corners lie within this RMS of a kept photo's shows the same board
        pose (``calibration.view_groups``; the calibration counts such copies once).
    """

    min_distance: float = 0.2
    use_coverage: bool = True
    max_motion_px: float = 1.5
    max_edge_width_px: float = 8.0
    max_motion_blur_px: float = 2.3
    min_fraction: float = 1.0
    min_charuco_points: int = 12
    same_pose_px: float = 1.0

    def __post_init__(self) -> None:
        check_int(self.min_charuco_points, "KeepRule.min_charuco_points", low=6)
        for name in ("min_distance", "max_motion_px", "max_edge_width_px", "max_motion_blur_px", "same_pose_px"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InputError(f"KeepRule.{name}: expected a number of at least 0, got {v!r}")
        if not (isinstance(self.min_fraction, (int, float)) and 0 < self.min_fraction <= 1):
            raise InputError(f"KeepRule.min_fraction: expected a number in (0, 1], got {self.min_fraction!r}")


def blur_reason(widths: EdgeWidths | None, size: ImageSize, rule: KeepRule) -> str | None:
    """Why a view is too blurred to keep (its edge widths against the rule, scaled to its image), or None."""
    if widths is None:
        return None
    scale = resolution_scale(size)
    edge, motion = rule.max_edge_width_px * scale, rule.max_motion_blur_px * scale
    at = f" at {size}" if abs(scale - 1.0) > 0.05 else ""
    if not math.isfinite(widths.worst_px):
        return "blurred beyond measure (the edges never reach their plateau)"
    if widths.motion_px > motion:
        along = "rows" if widths.columns_px > widths.rows_px else "columns"
        return (f"smeared: edges {widths.rows_px:.1f} px wide along the board's rows, {widths.columns_px:.1f} px "
                f"along its columns, a smear of {widths.motion_px:.1f} px along its {along} (> {motion:.1f} px{at}); "
                "the board moved during the exposure")
    if widths.worst_px > edge:
        return f"blurred (edge width {widths.worst_px:.1f} px > {edge:.1f} px{at})"
    return None


@dataclass(frozen=True)
class FrameOutcome:
    """What happened to one frame (pair) of the stream.

    Attributes
    ----------
    index : int
        Frame index in the stream.
    kept : bool
    reason : str
        In plain words: why kept ("new: ...") or why not.
    code : str
        One word: ``kept``, ``no-board``, ``partial``, ``blurred``, ``moving``, ``not-new``.
    features : tuple of ViewFeatures or None
        One per camera, when the board was found in all of them.
    motion_px : float or None
        Mean corner motion since the previous frame (largest over the cameras).
    view : int or None
        Index of the kept view in the session, when kept.
    """

    index: int
    kept: bool
    reason: str
    code: str
    features: tuple[ViewFeatures, ...] | None = None
    motion_px: float | None = None
    view: int | None = None


def novelty(features: Sequence[ViewFeatures], kept: Sequence[Sequence[ViewFeatures]], rule: KeepRule,
            kept_names: Sequence[int] = ()) -> tuple[bool, str]:
    """Whether a view (one :class:`ViewFeatures` per camera) is new against the kept views, and why.

    New when the largest of its cameras' L1 distances to every kept view exceeds
    ``rule.min_distance`` (ROS's rule), or when its first camera's corners reach a cell of the
    4x4 image grid no kept view reached (``rule.use_coverage``). ``kept_names`` labels the
    kept views in the reason (default: their order).
    """
    if not kept:
        return True, "new: the first view"
    dist = [max(f.distance(k) for f, k in zip(features, view)) for view in kept]
    j = int(np.argmin(dist))
    if dist[j] > rule.min_distance:
        return True, f"new: {dist[j]:.2f} from the nearest kept view (> {rule.min_distance:g})"
    if rule.use_coverage:
        reached = {c for view in kept for c in view[0].cells}
        fresh = set(features[0].cells) - reached
        if fresh:
            return True, f"new: reaches {len(fresh)} image cell(s) no kept view reached"
    name = kept_names[j] if j < len(kept_names) else j
    return False, f"not new: {dist[j]:.2f} from kept view {name} (≤ {rule.min_distance:g})"


def board_motion(prev: Detection | None, cur: Detection) -> float | None:
    """Mean motion of the corners both detections share, pixels (None without a previous one)."""
    if prev is None or not prev.found:
        return None
    a = {int(i): p for i, p in zip(prev.ids, prev.corners_px)}
    d = [np.linalg.norm(p - a[int(i)]) for i, p in zip(cur.ids, cur.corners_px) if int(i) in a]
    return float(np.mean(d)) if len(d) >= 4 else None


@dataclass(frozen=True)
class Target:
    """When the calibration is good enough.

    A pixel target (the largest std of fx, fy, cx, cy), a depth target: the error at
    ``range_m`` that the focal uncertainty causes, ``range_m * std(f) / f`` (a relative
    focal error scales every metric distance measured at that range), or a projection
    target: ``image_fraction`` of the image the lens sees (cells of the calibration's
    uncertainty map, at ``distance_m`` or at infinity) with a projection uncertainty of at
    most ``projection_px`` (``calibration.uncertainty``).

    Attributes
    ----------
    std_px : float or None
    depth_error_m : float or None
    range_m : float or None
    projection_px : float or None
    image_fraction : float or None
        0 < fraction <= 1, with ``projection_px``.
    distance_m : float or None
        With ``projection_px``: the distance of the world points, metres (None: at infinity).
    """

    std_px: float | None = None
    depth_error_m: float | None = None
    range_m: float | None = None
    projection_px: float | None = None
    image_fraction: float | None = None
    distance_m: float | None = None

    def __post_init__(self) -> None:
        given = [v is not None for v in (self.std_px, self.depth_error_m, self.projection_px)]
        if sum(given) != 1:
            raise InputError("Target: give one of std_px, depth_error_m (with range_m) or projection_px (with "
                             "image_fraction)")
        if self.depth_error_m is not None and (self.range_m is None or self.range_m <= 0):
            raise InputError("Target: a depth target needs a positive range_m")
        if self.projection_px is not None and not (
                self.image_fraction is not None and math.isfinite(self.image_fraction) and 0 < self.image_fraction <= 1):
            raise InputError(f"Target: a projection target needs an image_fraction in (0, 1], got "
                             f"{self.image_fraction!r}")
        for v in (self.std_px, self.depth_error_m, self.projection_px):
            if v is not None and not (math.isfinite(v) and v > 0):
                raise InputError(f"Target: expected a positive number, got {v!r}")
        if self.distance_m is not None and (self.projection_px is None or not (
                math.isfinite(self.distance_m) and self.distance_m > 0)):
            raise InputError(f"Target: distance_m goes with a projection target and must be a positive distance, "
                             f"got {self.distance_m!r}")

    @classmethod
    def parse(cls, text: str, *, distance_m: float | None = None) -> Target:
        """``0.2px`` (intrinsics std), ``1cm@2m`` (depth error at a range) or ``0.2px@95%`` (95 % of the
        image with a projection uncertainty of at most 0.2 px; ``distance_m``: of points at that distance).

        Raises
        ------
        InputError
            When the text is none of these forms, or a distance is given with another form.
        """
        s = str(text).strip().replace(" ", "")
        number = r"([0-9]*\.?[0-9]+(?:e-?\d+)?)"
        m = re.fullmatch(number + "px@" + number + "%", s)
        if m:
            share = float(m.group(2))
            if not 0 < share <= 100:
                raise InputError(f"--target: the share of the image must be above 0 % and at most 100 %, got {text!r}")
            return cls(projection_px=float(m.group(1)), image_fraction=share / 100, distance_m=distance_m)
        if distance_m is not None:
            raise InputError(f"--distance goes with a projection target like 0.3px@95%, not {text!r}")
        m = re.fullmatch(number + "px", s)
        if m:
            return cls(std_px=float(m.group(1)))
        if "@" in s and not s.endswith("%") and "px" not in s:
            err, rng = s.split("@", 1)
            return cls(depth_error_m=parse_length(err, name="--target error"), range_m=parse_length(rng, name="--target range"))
        raise InputError(f"--target: expected a pixel std like 0.2px, a depth error at a range like 1cm@2m, or a "
                         f"projection uncertainty over a share of the image like 0.2px@95%, got {text!r}")

    def share_of(self, sigma: np.ndarray) -> np.ndarray:
        """The projection figure of (..., M) cell values: the value ``image_fraction`` of the cells the lens
        sees stay under (the "higher" quantile; inf where no cell is finite)."""
        sig = np.where(np.isfinite(sigma), sigma, np.inf)
        seen = np.isfinite(sig).sum(axis=-1)
        srt = np.sort(sig, axis=-1)
        share = float(self.image_fraction) if self.image_fraction is not None else 1.0
        k = np.ceil(share * np.maximum(seen - 1, 0)).astype(int)
        out = np.take_along_axis(srt, k[..., None], axis=-1)[..., 0]
        return np.where(seen > 0, out, np.inf)

    def measure(self, calib: MonoCalibration) -> float:
        """The figure this target is judged on: px, or metres of depth error (inf when unknown)."""
        K, S = calib.camera.K, calib.K_std
        if self.std_px is not None:
            return float(max(S[0, 0], S[1, 1], S[0, 2], S[1, 2]))
        if self.projection_px is not None:
            u = calib.uncertainty
            if u is not None and self.distance_m is not None and calib.camera.covariance is not None:
                from epipolar.calibration.uncertainty import uncertainty_map

                u = uncertainty_map(calib.camera, distance_m=self.distance_m)
            if u is None:
                return float("inf")
            return float(self.share_of(np.asarray(u.sigma_px, dtype=np.float64).ravel()))
        rel = max(S[0, 0] / K[0, 0], S[1, 1] / K[1, 1])
        return float(self.range_m * rel)

    def predict(self, std: np.ndarray, sigma: np.ndarray | None, K: np.ndarray) -> np.ndarray:
        """The figure from predicted stds of the intrinsics (K, n_int) and map cells (K, M)
        (``CalibrationInformation``), one per candidate."""
        if self.std_px is not None:
            return np.max(std[:, :4], axis=1)
        if self.projection_px is not None:
            if sigma is None:
                raise InputError("Target.predict: a projection target needs the map's cells")
            return self.share_of(sigma)
        assert self.range_m is not None  # a depth target
        return self.range_m * np.maximum(std[:, 0] / K[0, 0], std[:, 1] / K[1, 1])

    @property
    def limit(self) -> float:
        if self.projection_px is not None:
            return float(self.projection_px)
        value = self.std_px if self.std_px is not None else self.depth_error_m
        assert value is not None  # a target has one of the three
        return float(value)

    @property
    def unit(self) -> str:
        return "m" if self.depth_error_m is not None else "px"

    def describe(self) -> str:
        if self.std_px is not None:
            return f"intrinsics std ≤ {self.std_px:g} px"
        if self.projection_px is not None:
            share = 100 * (self.image_fraction or 0.0)
            at = f" at {self.distance_m:g} m" if self.distance_m is not None else ""
            return f"projection uncertainty ≤ {self.projection_px:g} px over {share:g} % of the image{at}"
        assert self.depth_error_m is not None and self.range_m is not None  # set together
        return f"depth error ≤ {100 * self.depth_error_m:g} cm at {self.range_m:g} m"

    def format(self, value: float | None) -> str:
        """A figure of this target in its unit ("0.42 px", "1.30 cm")."""
        if value is None or not math.isfinite(value):
            return "–"
        return f"{100 * value:.2f} cm" if self.unit == "m" else f"{value:.2f} px"

    def to_dict(self) -> dict:
        return {"std_px": self.std_px, "depth_error_m": self.depth_error_m, "range_m": self.range_m,
                "projection_px": self.projection_px, "image_fraction": self.image_fraction,
                "distance_m": self.distance_m}


@dataclass(frozen=True)
class Coverage:
    """How much of each feature's range the kept views cover, 0..1 (fraction of bins filled).

    Attributes
    ----------
    x, y : float
        Bins of 5 over the normalised position.
    size : float
        Bins of 4 over size 0.1..0.5.
    tilt : float
        Bins of 4 over skew 0..0.8.
    image : float
        Cells of the 4x4 image grid reached by corners.
    """

    x: float
    y: float
    size: float
    tilt: float
    image: float

    def to_dict(self) -> dict:
        return {"x": self.x, "y": self.y, "size": self.size, "tilt": self.tilt, "image": self.image}


def _bins(values: Sequence[float], lo: float, hi: float, n: int) -> set[int]:
    return {min(n - 1, max(0, int((v - lo) / (hi - lo) * n))) for v in values}


def coverage_of(features: Sequence[ViewFeatures]) -> Coverage:
    """The :class:`Coverage` bars of a set of views."""
    cells = {c for f in features for c in f.cells}
    return Coverage(len(_bins([f.x for f in features], 0, 1, 5)) / 5, len(_bins([f.y for f in features], 0, 1, 5)) / 5,
                    len(_bins([f.size for f in features], 0.1, 0.5, 4)) / 4,
                    len(_bins([f.skew for f in features], 0.0, 0.8, 4)) / 4, len(cells) / GRID_CELLS ** 2)


_PLACE = {(0, 0): "top-left", (1, 0): "top", (2, 0): "top-right", (0, 1): "left", (1, 1): "centre",
          (2, 1): "right", (0, 2): "bottom-left", (1, 2): "bottom", (2, 2): "bottom-right"}

_TILTED = 0.25  # skew above which a view counts as tilted


def advice(features: Sequence[ViewFeatures]) -> str:
    """Where to put the board next, in words: the least covered place and tilt.

    Corners of the image first, then edges, then the centre; each wants a flat and a tilted
    view. Then sizes: nearer or farther.
    """
    if not features:
        return "hold the board still in the middle of the view, facing the camera"
    seen: dict = {}
    for f in features:
        key = (min(2, int(f.x * 3)), min(2, int(f.y * 3)))
        seen.setdefault(key, set()).add(f.skew > _TILTED)
    order = [(0, 0), (2, 0), (2, 2), (0, 2), (1, 0), (2, 1), (1, 2), (0, 1), (1, 1)]
    for tilted in (False, True):
        for cell in order:
            if tilted not in seen.get(cell, set()):
                return f"move the board to the {_PLACE[cell]}" + (", tilted" if tilted else ", facing the camera")
    sizes = [f.size for f in features]
    if max(sizes) < 0.5:
        return "bring the board closer, so it fills more of the view"
    if min(sizes) > 0.3:
        return "move the board farther away"
    if max(f.skew for f in features) < 0.5:
        return "tilt the board more (about 40°), at any place"
    return "coverage is complete: keep holding still views anywhere until the target is met"


def may_stop(figure: float, target: Target, verdict: Verdict, reasons: Sequence[Reason]) -> bool:
    """Whether a session has what it came for: the target's figure met, by a calibration whose own verdict is
    not poor and does not ask for more views (``few-views``, for a rig ``left-few-views`` and the like): a
    figure met on four views of a fisheye is met on a solve that says its intrinsics cannot be trusted yet."""
    return (figure <= target.limit and verdict is not Verdict.POOR
            and not any(r.code == "few-views" or r.code.endswith("-few-views") for r in reasons))
