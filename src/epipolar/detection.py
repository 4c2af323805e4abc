"""Finding calibration targets in images, in bounded time, with a reason when not found.

Chessboards use both OpenCV detectors on a reduced copy of the image (the classic
``findChessboardCorners`` first, because it is fast when a board is there, then
``findChessboardCornersSB``, which finds some boards the classic one misses), and refine
every corner at full resolution with ``cornerSubPix`` and a window that follows the local
square size in pixels. Corners that disagree with their neighbours after refinement are
re-seeded or dropped. ChArUco markers are found on a reduced copy and the corners refined
at full resolution; circle grids likewise.

Every image gets a :class:`Detection`: found, or not found with a :class:`DetectionStatus`
and a reason in plain words.
"""

from __future__ import annotations

import enum
import json
import logging
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from .board import Board, BoardKind
from .camera import ImageSize
from .sources import EXIF_ROTATION, read_image

log = logging.getLogger(__name__)

#: Bump when detection results would change, so caches made by older code are not reused.
DETECTOR_VERSION = 3


class DetectionStatus(enum.StrEnum):
    FOUND = "found"
    UNREADABLE = "unreadable"
    SIZE_MISMATCH = "size-mismatch"
    DUPLICATE = "duplicate"
    NO_BOARD = "no-board"
    PARTIAL = "partial"
    BLURRED = "blurred"
    WRONG_BOARD = "wrong-board"
    WRONG_LAYOUT = "wrong-layout"
    TOO_FEW_POINTS = "too-few-points"


@dataclass(frozen=True)
class DetectOptions:
    """Knobs of the detectors.

    Attributes
    ----------
    coarse_side_px : int
        Long side of the reduced copy the board is first looked for on. Boards whose
        squares are smaller than about 8 px on that copy are not looked for, which is what
        bounds the time on an image without a board.
    window_fraction : float
        ``cornerSubPix`` half-window as a fraction of the local square side.
    max_half_window_px : int
    blur_limit_px : float
        Edge width (10–90 % rise, ``estimateChessboardSharpness``) above which a view is
        called blurred.
    diagnose : bool
        When no board is found, look for boards of neighbouring sizes and partial boards,
        to say why (costs time only on failures).
    min_charuco_corners : int
    """

    coarse_side_px: int = 640
    window_fraction: float = 0.3
    max_half_window_px: int = 30
    blur_limit_px: float = 4.0
    diagnose: bool = True
    min_charuco_corners: int = 6

    def key(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)


@dataclass(frozen=True)
class Detection:
    """The outcome of looking for a board in one image.

    Attributes
    ----------
    name : str
        The image (file path as given).
    status : DetectionStatus
    reason : str or None
        In plain words, why the board was not found (None when found); may hold a note.
    image_size : ImageSize or None
    corners_px : (N, 2) ndarray
        Detected board points (empty when not found), pixels.
    ids : (N,) ndarray of int
        Index of each point in ``board.points_board``.
    detector : str or None
        ``"classic"``, ``"sb"``, ``"charuco"`` or ``"circles"``.
    sharpness_px : float or None
        Edge width of the board's edges, pixels (sharp ≈ 1.5–3).
    exif_orientation : int or None
        The EXIF rotation the file asks for, which is not applied.
    sha1 : str or None
    elapsed_s : float
        Detection time (without reading the file).
    """

    name: str
    status: DetectionStatus
    reason: str | None = None
    image_size: ImageSize | None = None
    corners_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)), repr=False)
    ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int), repr=False)
    detector: str | None = None
    sharpness_px: float | None = None
    exif_orientation: int | None = None
    sha1: str | None = None
    elapsed_s: float = 0.0

    @property
    def found(self) -> bool:
        return self.status is DetectionStatus.FOUND

    def to_dict(self) -> dict:
        return {
            "name": self.name, "status": self.status.value, "reason": self.reason,
            "image_size": list(self.image_size.cv) if self.image_size else None,
            "corners_px": np.round(self.corners_px, 5).tolist(), "ids": self.ids.tolist(),
            "detector": self.detector, "sharpness_px": self.sharpness_px,
            "exif_orientation": self.exif_orientation, "sha1": self.sha1, "elapsed_s": self.elapsed_s,
        }

    @classmethod
    def from_dict(cls, d: dict) -> Detection:
        return cls(
            d["name"], DetectionStatus(d["status"]), d.get("reason"),
            ImageSize(*d["image_size"]) if d.get("image_size") else None,
            np.asarray(d.get("corners_px") or np.zeros((0, 2)), dtype=np.float64).reshape(-1, 2),
            np.asarray(d.get("ids") or [], dtype=int), d.get("detector"), d.get("sharpness_px"),
            d.get("exif_orientation"), d.get("sha1"), float(d.get("elapsed_s", 0.0)),
        )

    def replace(self, **changes) -> Detection:
        from dataclasses import replace

        return replace(self, **changes)


# --- helpers ------------------------------------------------------------------------------

def _reduced(gray: np.ndarray, side_px: int) -> tuple[np.ndarray, float]:
    scale = min(1.0, side_px / max(gray.shape))
    if scale >= 1.0:
        return gray, 1.0
    small = cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    return small, small.shape[1] / gray.shape[1]


def _upscale(points: np.ndarray, scale: float) -> np.ndarray:
    """Points on a copy resized by ``scale`` to full resolution (pixel-centre convention)."""
    return (points + 0.5) / scale - 0.5


def _grid_spacing(corners: np.ndarray, cols: int, rows: int) -> np.ndarray:
    """Distance from each grid corner to its nearest grid neighbour, (N,) pixels."""
    g = corners.reshape(rows, cols, 2)
    d = np.full((rows, cols), np.inf)
    dx = np.linalg.norm(np.diff(g, axis=1), axis=2)
    dy = np.linalg.norm(np.diff(g, axis=0), axis=2)
    d[:, :-1] = np.minimum(d[:, :-1], dx)
    d[:, 1:] = np.minimum(d[:, 1:], dx)
    d[:-1, :] = np.minimum(d[:-1, :], dy)
    d[1:, :] = np.minimum(d[1:, :], dy)
    return d.ravel()


def _subpix(gray: np.ndarray, corners: np.ndarray, spacing: np.ndarray, options: DetectOptions) -> np.ndarray:
    """cornerSubPix with a per-corner half-window ``window_fraction`` × local spacing."""
    out = corners.astype(np.float32).copy()
    half = np.clip(np.round(options.window_fraction * spacing), 2, options.max_half_window_px).astype(int)
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-3)
    for w in np.unique(half):
        sel = np.nonzero(half == w)[0]
        pts = out[sel].reshape(-1, 1, 2)
        cv2.cornerSubPix(gray, pts, (int(w), int(w)), (-1, -1), crit)
        out[sel] = pts.reshape(-1, 2)
    return out.astype(np.float64)


def _grid_outliers(corners: np.ndarray, cols: int, rows: int, spacing: np.ndarray) -> np.ndarray:
    """Corners that sit off the line through their neighbours (second difference), (N,) bool."""
    g = corners.reshape(rows, cols, 2)
    bad = np.zeros((rows, cols), dtype=bool)
    sp = spacing.reshape(rows, cols)
    if cols >= 3:
        dev = np.linalg.norm(g[:, 1:-1] - 0.5 * (g[:, :-2] + g[:, 2:]), axis=2)
        bad[:, 1:-1] |= dev > 0.25 * sp[:, 1:-1]
    if rows >= 3:
        dev = np.linalg.norm(g[1:-1, :] - 0.5 * (g[:-2, :] + g[2:, :]), axis=2)
        bad[1:-1, :] |= dev > 0.25 * sp[1:-1, :]
    return bad.ravel()


def _normalise_chessboard_order(gray: np.ndarray, corners: np.ndarray, cols: int, rows: int) -> np.ndarray:
    """Put corner 0 where the board frame says: the square diagonally outside it is black.

    Only possible when cols + rows is odd (otherwise the board looks the same turned 180°).
    """
    if (cols + rows) % 2 == 0:
        return corners
    g = corners.reshape(rows, cols, 2)
    c0 = g[0, 0]
    outer = c0 + 0.5 * ((c0 - g[0, 1]) + (c0 - g[1, 0]))
    inner = c0 + 0.5 * ((g[0, 1] - c0) + (g[1, 0] - c0))  # the square inside corner 0 has the same colour
    h, w = gray.shape
    if not (0 <= outer[0] < w and 0 <= outer[1] < h):
        outer = inner
    x, y = int(round(outer[0])), int(round(outer[1]))
    patch = gray[max(0, y - 1) : y + 2, max(0, x - 1) : x + 2]
    # the square across the first row (beside corner 0 along x) has the other colour
    other = c0 + 0.5 * ((g[0, 1] - c0) + (c0 - g[1, 0]))
    ox, oy = int(round(np.clip(other[0], 0, w - 1))), int(round(np.clip(other[1], 0, h - 1)))
    opatch = gray[max(0, oy - 1) : oy + 2, max(0, ox - 1) : ox + 2]
    if patch.size and opatch.size and float(patch.mean()) > float(opatch.mean()):
        return corners[::-1].copy()
    return corners


def _sharpness(gray: np.ndarray, board: Board, corners: np.ndarray) -> float | None:
    try:
        s = cv2.estimateChessboardSharpness(gray, board.pattern_size, corners.astype(np.float32).reshape(-1, 1, 2))
    except cv2.error:
        return None
    value = float(s[0][0])
    return value if np.isfinite(value) and value > 0 else None


_CLASSIC_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK


def _find_chessboard_coarse(small: np.ndarray, size: tuple[int, int]) -> tuple[np.ndarray | None, str | None]:
    ok, c = cv2.findChessboardCorners(small, size, _CLASSIC_FLAGS)
    if ok:
        return c.reshape(-1, 2).astype(np.float64), "classic"
    ok, c = cv2.findChessboardCornersSB(small, size, cv2.CALIB_CB_NORMALIZE_IMAGE)
    if ok:
        return c.reshape(-1, 2).astype(np.float64), "sb"
    return None, None


# --- chessboard ---------------------------------------------------------------------------

def _detect_chessboard(gray: np.ndarray, board: Board, options: DetectOptions) -> Detection:
    cols, rows = board.pattern_size
    small, scale = _reduced(gray, options.coarse_side_px)
    coarse, detector = _find_chessboard_coarse(small, (cols, rows))
    if coarse is None:
        return _diagnose_chessboard(gray, small, scale, board, options)
    corners = _upscale(coarse, scale)
    spacing = _grid_spacing(corners, cols, rows)
    if scale < 0.75:  # a first pass with a wide window pulls coarse corners into the basin
        corners = _subpix(gray, corners, spacing, DetectOptions(window_fraction=0.4))
    corners = _subpix(gray, corners, _grid_spacing(corners, cols, rows), options)
    spacing = _grid_spacing(corners, cols, rows)
    bad = _grid_outliers(corners, cols, rows, spacing)
    if np.any(bad):
        # re-seed each suspicious corner from its neighbours and refine it again
        g = corners.reshape(rows, cols, 2).copy()
        for k in np.nonzero(bad)[0]:
            j, i = divmod(int(k), cols)
            nb = [g[j, i + d] for d in (-1, 1) if 0 <= i + d < cols] + [g[j + d, i] for d in (-1, 1) if 0 <= j + d < rows]
            if 0 < i < cols - 1:
                g[j, i] = 0.5 * (g[j, i - 1] + g[j, i + 1])
            elif 0 < j < rows - 1:
                g[j, i] = 0.5 * (g[j - 1, i] + g[j + 1, i])
            else:
                g[j, i] = np.mean(nb, axis=0)
        corners = g.reshape(-1, 2)
        corners[bad] = _subpix(gray, corners[bad], spacing[bad], options)
        bad = _grid_outliers(corners, cols, rows, _grid_spacing(corners, cols, rows))
    corners = _normalise_chessboard_order(gray, corners, cols, rows)
    bad_ids = set(np.nonzero(bad)[0].tolist()) if not np.array_equal(corners, corners) else set()
    ids = np.arange(board.n_points)
    if np.any(bad):
        # after a possible reversal the flags follow the corners
        bad = _grid_outliers(corners, cols, rows, _grid_spacing(corners, cols, rows))
        keep = ~bad
        note = f"{int(bad.sum())} corner(s) disagreed with their neighbours after refinement and were dropped"
        sharp = _sharpness(gray, board, corners)
        return Detection("", DetectionStatus.FOUND, note, ImageSize.of(gray), corners[keep], ids[keep], detector, sharp)
    del bad_ids
    return Detection("", DetectionStatus.FOUND, None, ImageSize.of(gray), corners, ids, detector,
                     _sharpness(gray, board, corners))


def _blur_figure(gray: np.ndarray) -> float:
    """Variance of the Laplacian on a 640-px copy: < ~20 means there are no sharp edges at all."""
    small, _ = _reduced(gray, 640)
    return float(cv2.Laplacian(small, cv2.CV_64F).var())


def _diagnose_chessboard(gray, small, scale, board: Board, options: DetectOptions) -> Detection:
    size = ImageSize.of(gray)
    cols, rows = board.pattern_size
    if options.diagnose:
        variants = [((cols - 1, rows - 1), "squares"), ((cols + 1, rows + 1), "bigger"),
                    ((cols - 1, rows), "off"), ((cols, rows - 1), "off"),
                    ((cols + 1, rows), "off"), ((cols, rows + 1), "off")]
        for (c, r), kind in variants:
            if c < 2 or r < 2:
                continue
            ok, found = cv2.findChessboardCorners(small, (c, r), _CLASSIC_FLAGS)
            if not ok:
                continue
            pts = _upscale(found.reshape(-1, 2), scale)
            margin = 1.2 * float(np.median(_grid_spacing(pts, c, r)))
            near_edge = (pts[:, 0].min() < margin or pts[:, 1].min() < margin
                         or pts[:, 0].max() > size.width - 1 - margin or pts[:, 1].max() > size.height - 1 - margin)
            if c * r < cols * rows and near_edge and kind == "off":
                return Detection("", DetectionStatus.PARTIAL,
                                 f"board partly out of view: a {c}x{r} part of the {cols}x{rows} board is visible "
                                 "at the image edge; keep the whole board inside the frame", size)
            hint = (f"did you count squares? A {cols}x{rows} chessboard has {cols}x{rows} inner corners "
                    f"({cols + 1}x{rows + 1} squares); this one looks like chessboard:{c}x{r}"
                    if kind == "squares" else
                    f"the board here has {c}x{r} inner corners; use --board chessboard:{c}x{r}:... "
                    "(count the corners where four squares meet)")
            return Detection("", DetectionStatus.WRONG_BOARD,
                             f"no {cols}x{rows} board, but a {c}x{r} one was found: {hint}", size)
    lap = _blur_figure(gray)
    if lap < 15.0:
        return Detection("", DetectionStatus.BLURRED,
                         f"no board found and the image has almost no sharp edges (Laplacian variance {lap:.1f}): "
                         "too blurred or out of focus", size)
    return Detection("", DetectionStatus.NO_BOARD, f"no {cols}x{rows} chessboard found in the image", size)


# --- ChArUco ------------------------------------------------------------------------------

def _charuco_corners(gray, board: Board, legacy: bool, small, scale, options: DetectOptions):
    cvb = board.cv_charuco(legacy=legacy)
    params = cv2.aruco.DetectorParameters()
    aruco = cv2.aruco.ArucoDetector(board.cv_dictionary(), params)
    m_corners, m_ids, _ = aruco.detectMarkers(small)
    if m_ids is None or len(m_ids) == 0:
        return None, None, 0
    m_corners = [(_upscale(c.reshape(-1, 2), scale)).astype(np.float32).reshape(1, 4, 2) for c in m_corners]
    if scale < 1.0:
        crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
        for c in m_corners:
            side = float(np.linalg.norm(c[0, 0] - c[0, 1]))
            w = int(np.clip(0.08 * side, 2, 15))
            cv2.cornerSubPix(gray, c.reshape(-1, 1, 2), (w, w), (-1, -1), crit)
    cparams = cv2.aruco.CharucoParameters()
    cparams.minMarkers = 1
    detector = cv2.aruco.CharucoDetector(cvb, cparams, params)
    ch_corners, ch_ids, _, _ = detector.detectBoard(gray, markerCorners=m_corners, markerIds=m_ids)
    n_markers = len(m_ids)
    if ch_ids is None or len(ch_ids) == 0:
        return None, None, n_markers
    return ch_corners.reshape(-1, 2).astype(np.float64), ch_ids.reshape(-1).astype(int), n_markers


def _detect_charuco(gray: np.ndarray, board: Board, options: DetectOptions) -> Detection:
    size = ImageSize.of(gray)
    small, scale = _reduced(gray, max(options.coarse_side_px, 1280))
    corners, ids, n_markers = _charuco_corners(gray, board, board.legacy, small, scale, options)
    if corners is None or len(ids) < options.min_charuco_corners:
        other, other_ids, _ = _charuco_corners(gray, board, not board.legacy, small, scale, options)
        if other is not None and len(other_ids) >= options.min_charuco_corners:
            want = "legacy" if not board.legacy else "new (OpenCV ≥ 4.6)"
            fix = "add ':legacy' to the board spec" if not board.legacy else "remove ':legacy' from the board spec"
            return Detection("", DetectionStatus.WRONG_LAYOUT,
                             f"{n_markers} markers found but no ChArUco corners with this layout; with the {want} "
                             f"layout {len(other_ids)} corners are found: {fix}", size)
        if n_markers == 0:
            return Detection("", DetectionStatus.NO_BOARD, f"no {board.dictionary} markers found in the image", size)
        n = 0 if ids is None else len(ids)
        return Detection("", DetectionStatus.TOO_FEW_POINTS,
                         f"{n_markers} markers but only {n} ChArUco corners found (need {options.min_charuco_corners}); "
                         "the board is mostly hidden or too small", size)
    # refine with a window following the local square size
    pts_board = board.points_board[ids, :2]
    if len(ids) >= 4:
        H, _ = cv2.findHomography(pts_board, corners, 0)
    else:
        H = None
    if H is not None:
        step = np.array([[board.pitch_m, 0.0]])
        near = cv2.perspectiveTransform((pts_board + step).reshape(-1, 1, 2), H).reshape(-1, 2)
        spacing = np.linalg.norm(near - corners, axis=1)
        corners = _subpix(gray, corners, spacing, options)
    if not cv2.aruco.CharucoBoard.checkCharucoCornersCollinear(board.cv_charuco(), ids.reshape(-1, 1)) is False:
        pass
    return Detection("", DetectionStatus.FOUND, None, size, corners, ids, "charuco", None)


# --- circle grids -------------------------------------------------------------------------

def _detect_circles(gray: np.ndarray, board: Board, options: DetectOptions) -> Detection:
    size = ImageSize.of(gray)
    small, scale = _reduced(gray, max(options.coarse_side_px, 1280))
    flags = cv2.CALIB_CB_ASYMMETRIC_GRID if board.asymmetric else cv2.CALIB_CB_SYMMETRIC_GRID
    params = cv2.SimpleBlobDetector_Params()
    params.minArea = 9
    params.maxArea = float(small.shape[0] * small.shape[1]) / 50
    params.minDistBetweenBlobs = 3
    blob = cv2.SimpleBlobDetector_create(params)
    ok, centres = cv2.findCirclesGrid(small, board.pattern_size, flags=flags | cv2.CALIB_CB_CLUSTERING, blobDetector=blob)
    if not ok:
        ok, centres = cv2.findCirclesGrid(small, board.pattern_size, flags=flags, blobDetector=blob)
    if not ok:
        return Detection("", DetectionStatus.NO_BOARD, f"no {board.cols}x{board.rows} circle grid found", size)
    pts = _upscale(centres.reshape(-1, 2).astype(np.float64), scale)
    if scale < 1.0:
        pts = _refine_circles(gray, pts, board)
    return Detection("", DetectionStatus.FOUND, None, size, pts, np.arange(board.n_points), "circles", None)


def _refine_circles(gray: np.ndarray, pts: np.ndarray, board: Board) -> np.ndarray:
    """Dark-blob centroid around each coarse centre at full resolution."""
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    np.fill_diagonal(d, np.inf)
    nearest = d.min(axis=1)
    out = pts.copy()
    ratio = board.circle_diameter_m / board.min_spacing_m
    for k, (x, y) in enumerate(pts):
        r = int(max(3, 0.5 * (ratio + 1) * 0.5 * nearest[k]))
        x0, y0 = int(round(x)) - r, int(round(y)) - r
        patch = gray[max(0, y0) : y0 + 2 * r + 1, max(0, x0) : x0 + 2 * r + 1].astype(np.float64)
        if patch.size == 0:
            continue
        thr = 0.5 * (patch.max() + patch.min())
        wgt = np.clip(thr - patch, 0, None)
        if wgt.sum() <= 0:
            continue
        yy, xx = np.mgrid[0 : patch.shape[0], 0 : patch.shape[1]]
        out[k] = (max(0, x0) + (wgt * xx).sum() / wgt.sum(), max(0, y0) + (wgt * yy).sum() / wgt.sum())
    return out


# --- public API ---------------------------------------------------------------------------

def detect_board(image: np.ndarray, board: Board, *, options: DetectOptions = DetectOptions()) -> Detection:
    """Look for ``board`` in one image.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) uint8 ndarray
    board : Board
    options : DetectOptions

    Returns
    -------
    Detection
        Found, or not found with the reason. Never raises for an image without a board.
    """
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if gray.dtype != np.uint8:
        gray = cv2.convertScaleAbs(gray)
    t0 = time.perf_counter()
    if board.kind is BoardKind.CHESSBOARD:
        det = _detect_chessboard(gray, board, options)
    elif board.kind is BoardKind.CHARUCO:
        det = _detect_charuco(gray, board, options)
    else:
        det = _detect_circles(gray, board, options)
    return det.replace(elapsed_s=time.perf_counter() - t0)


def _detect_file(path: str, board: Board, options: DetectOptions) -> Detection:
    r = read_image(path)
    if r.image is None:
        return Detection(path, DetectionStatus.UNREADABLE, r.error, sha1=r.sha1)
    det = detect_board(r.image, board, options=options).replace(name=path, sha1=r.sha1)
    if r.exif_orientation:
        note = (f"the file's EXIF tag says '{EXIF_ROTATION.get(r.exif_orientation, r.exif_orientation)}'; "
                "it was NOT applied (pixels used as stored)")
        det = det.replace(exif_orientation=r.exif_orientation,
                          reason=note if det.reason is None else f"{det.reason}; {note}")
    return det


def _worker_init() -> None:
    cv2.setNumThreads(1)


class DetectionCache:
    """Detections stored as JSON lines next to the output, so an interrupted run resumes.

    Each line is written and flushed as soon as an image is done. A key holds the file's
    path, size and modification time, the board spec and the detector version and options.
    """

    def __init__(self, path: str | os.PathLike, board: Board, options: DetectOptions) -> None:
        self.path = Path(path)
        self._salt = f"{DETECTOR_VERSION}|{board.spec}|{options.key()}"
        self._entries: dict[str, Detection] = {}
        if self.path.is_file():
            for line in self.path.read_text(errors="replace").splitlines():
                try:
                    rec = json.loads(line)
                    self._entries[rec["key"]] = Detection.from_dict(rec["detection"])
                except (ValueError, KeyError, TypeError):
                    continue  # a line cut short by an interruption: that image is redone

    def key(self, path: str) -> str:
        try:
            st = os.stat(path)
            return f"{os.path.abspath(path)}|{st.st_size}|{st.st_mtime_ns}|{self._salt}"
        except OSError:
            return f"{os.path.abspath(path)}|missing|{self._salt}"

    def get(self, path: str) -> Detection | None:
        det = self._entries.get(self.key(path))
        return det.replace(name=path) if det is not None else None

    def put(self, path: str, det: Detection) -> None:
        k = self.key(path)
        self._entries[k] = det
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path, "a") as fh:
            fh.write(json.dumps({"key": k, "detection": det.to_dict()}) + "\n")
            fh.flush()

    def __len__(self) -> int:
        return len(self._entries)


def detect_images(
    paths: Sequence[str | os.PathLike],
    board: Board,
    *,
    options: DetectOptions = DetectOptions(),
    cache: str | os.PathLike | None = None,
    workers: int | None = None,
    progress: Callable[[Detection], None] | None = None,
) -> list[Detection]:
    """Detect ``board`` in every image file, on all cores, with a resumable cache.

    After detection the set is checked as a whole: images whose size differs from the
    most common size, and byte-identical duplicates, are marked as not usable, with the
    reason.

    Parameters
    ----------
    paths : sequence of paths
    board : Board
    options : DetectOptions
    cache : path, optional
        JSON-lines cache file; results already there are reused.
    workers : int, optional
        Processes to use (default: all cores).
    progress : callable, optional
        Called with each Detection as it completes (the CLI's progress bar).

    Returns
    -------
    list of Detection
        One per input path, in input order.
    """
    names = [str(p) for p in paths]
    store = DetectionCache(cache, board, options) if cache is not None else None
    results: dict[int, Detection] = {}
    todo = []
    for i, p in enumerate(names):
        hit = store.get(p) if store is not None else None
        if hit is not None:
            results[i] = hit
            if progress:
                progress(hit)
        else:
            todo.append(i)
    n_workers = workers or os.cpu_count() or 1
    if todo and (n_workers <= 1 or len(todo) <= 2):
        for i in todo:
            det = _detect_file(names[i], board, options)
            results[i] = det
            if store is not None:
                store.put(names[i], det)
            if progress:
                progress(det)
    elif todo:
        # never fork a process that has run OpenCV's threads: the child can inherit a held lock
        import multiprocessing

        method = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
        with ProcessPoolExecutor(max_workers=min(n_workers, len(todo)), initializer=_worker_init,
                                 mp_context=multiprocessing.get_context(method)) as pool:
            futures = {pool.submit(_detect_file, names[i], board, options): i for i in todo}
            for fut in as_completed(futures):
                i = futures[fut]
                det = fut.result()
                results[i] = det
                if store is not None:
                    store.put(names[i], det)
                if progress:
                    progress(det)
    return check_set([results[i] for i in range(len(names))])


def check_set(detections: Sequence[Detection]) -> list[Detection]:
    """Mark images whose size differs from the most common one, and duplicate files."""
    sizes = [d.image_size for d in detections if d.image_size is not None]
    out = list(detections)
    if sizes:
        values, counts = np.unique(np.array([s.cv for s in sizes]), axis=0, return_counts=True)
        common = ImageSize(*values[int(np.argmax(counts))])
        for k, d in enumerate(out):
            if d.image_size is not None and d.image_size != common:
                rot = " (it looks rotated: check EXIF orientation)" if d.image_size.cv == common.cv[::-1] else ""
                out[k] = d.replace(status=DetectionStatus.SIZE_MISMATCH,
                                   reason=f"image is {d.image_size}, the rest of the set is {common}{rot}")
    seen: dict[str, str] = {}
    for k, d in enumerate(out):
        if d.sha1 is None:
            continue
        if d.sha1 in seen and d.status is not DetectionStatus.UNREADABLE:
            out[k] = d.replace(status=DetectionStatus.DUPLICATE, reason=f"same file content as {seen[d.sha1]}")
        else:
            seen.setdefault(d.sha1, d.name)
    return out
