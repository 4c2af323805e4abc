"""ChArUco detection: markers (looked for again at full size when small), interpolated corners,
and the check of the layout (legacy or not) against the markers found.
"""

from __future__ import annotations

import cv2
import numpy as np

from epipolar.core.camera import ImageSize
from epipolar.detection.common import ReducedCopy, reduced_copy_of, subpix, x_junction
from epipolar.detection.types import Detection, DetectionStatus, DetectOptions
from epipolar.targets.board import Board

__all__ = ["charuco_spacing", "check_charuco_corners", "detect_charuco"]


def _marker_params(reduced: bool):
    params = cv2.aruco.DetectorParameters()
    if reduced:
        # markers on a reduced copy are small: two threshold windows instead of three, and
        # the marker corners refined there before they are scaled up
        params.adaptiveThreshWinSizeMin = 5
        params.adaptiveThreshWinSizeMax = 15
        params.adaptiveThreshWinSizeStep = 10
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    return params


_SMALL_MARKER_PX = 20  # median marker side on the reduced copy below which it is looked for again


def _find_markers(gray: np.ndarray, board: Board, options: DetectOptions):
    """ArUco markers of the board's dictionary: (list of (1, 4, 2) full-res corners, (M, 1) ids).

    Large images are searched on a reduced copy. When the markers found there are small
    (some of the same size are then likely missed), the full image is searched instead;
    when none are found there, none are looked for at full resolution: markers smaller
    than about 10 px on the copy are not found, which bounds the time on other images.
    """
    big = max(gray.shape) > 2 * options.marker_side_px
    copy = reduced_copy_of(gray, options.marker_side_px) if big else ReducedCopy(gray, np.ones(2))
    aruco = cv2.aruco.ArucoDetector(board.cv_dictionary(), _marker_params(copy.reduced))
    m_corners, m_ids, _ = aruco.detectMarkers(copy.image)
    if m_ids is None or len(m_ids) == 0:
        return [], None
    if copy.reduced:
        sides = [np.linalg.norm(np.diff(c.reshape(4, 2), axis=0, append=c.reshape(4, 2)[:1]), axis=1).mean()
                 for c in m_corners]
        if float(np.median(sides)) < _SMALL_MARKER_PX:
            copy = ReducedCopy(gray, np.ones(2))
            aruco = cv2.aruco.ArucoDetector(board.cv_dictionary(), _marker_params(False))
            m_corners, m_ids, _ = aruco.detectMarkers(gray)
            if m_ids is None or len(m_ids) == 0:
                return [], None
    m_corners = [copy.to_full(c.reshape(-1, 2)).astype(np.float32).reshape(1, 4, 2) for c in m_corners]
    if copy.reduced:
        crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
        for c in m_corners:
            side = float(np.linalg.norm(c[0, 0] - c[0, 1]))
            w = int(np.clip(0.05 * side, 2, 15))
            cv2.cornerSubPix(gray, c.reshape(-1, 1, 2), (w, w), (-1, -1), crit)
    return m_corners, m_ids


def _charuco_corners(gray: np.ndarray, board: Board, legacy: bool, m_corners, m_ids):
    """ChArUco corners interpolated from the markers and refined by OpenCV at full resolution."""
    # OpenCV's default: a corner needs both of its neighbouring markers (with one, a marker
    # read with a wrong id or corner puts corners far off)
    cparams = cv2.aruco.CharucoParameters()
    cparams.minMarkers = 2
    detector = cv2.aruco.CharucoDetector(board.cv_charuco(legacy=legacy), cparams, cv2.aruco.DetectorParameters())
    ch_corners, ch_ids, _, _ = detector.detectBoard(gray, markerCorners=m_corners, markerIds=m_ids)
    if ch_ids is None or len(ch_ids) == 0:
        return np.zeros((0, 2)), np.zeros(0, dtype=int)
    return ch_corners.reshape(-1, 2).astype(np.float64), ch_ids.reshape(-1).astype(int)


def charuco_spacing(board: Board, ids: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Local square side in pixels at each ChArUco corner, from a homography of all of them."""
    pts = board.points_board[ids, :2]
    H = cv2.findHomography(pts, corners, 0)[0] if len(ids) >= 4 else None
    if H is None:
        d = np.linalg.norm(corners[:, None] - corners[None], axis=2)
        np.fill_diagonal(d, np.inf)
        return np.full(len(ids), float(np.min(d)) if len(ids) > 1 else 10.0)
    step = np.array([[board.pitch_m, 0.0]])
    near = cv2.perspectiveTransform((pts + step).reshape(-1, 1, 2), H).reshape(-1, 2)
    return np.linalg.norm(near - corners, axis=1)


def check_charuco_corners(gray: np.ndarray, board: Board, ids: np.ndarray,
                          corners: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Fix or drop ChArUco corners that are not X-junctions.

    A marker read a little off on a reduced copy can put the interpolated start too far
    for OpenCV's refinement window, which then stops on an edge. The test circle stays
    inside the white margin between a corner and its markers. A suspicious corner is
    predicted from a homography of good corners around it (up to two squares away, else
    the whole board; not all on one line) and refined from there with a window inside
    that margin. The result replaces OpenCV's corner when it is an X-junction clearly
    nearer the prediction (a lopsided but correct corner moves by a pixel or two with the
    window, and stays as OpenCV put it); OpenCV's corner is dropped when it is more than a
    quarter square off the prediction and the refinement found no X-junction either.
    Returns the corners, ids and the number dropped.
    """
    spacing = charuco_spacing(board, ids, corners)
    assert board.marker_m is not None  # a ChArUco board has markers
    margin = spacing * (board.pitch_m - board.marker_m) / (2 * board.pitch_m)
    radius = np.clip(0.7 * margin, 2.0, 15.0)
    ok = x_junction(gray, corners, radius)
    if np.all(ok):
        return corners, ids, 0
    cvb = board.cv_charuco()
    out = corners.copy()
    keep = np.ones(len(ids), dtype=bool)
    pts = board.points_board[ids, :2]
    for k in np.nonzero(~ok)[0]:
        guess = None
        for near in (ok & (np.abs(pts - pts[k]).max(axis=1) <= 2.01 * board.pitch_m), ok):
            if near.sum() >= 4 and not cvb.checkCharucoCornersCollinear(ids[near].reshape(-1, 1).astype(np.int32)):
                H = cv2.findHomography(pts[near], corners[near], 0)[0]
                if H is not None:
                    guess = cv2.perspectiveTransform(pts[k].reshape(1, 1, 2), H).reshape(2)
                    break
        d_old = np.inf if guess is None else float(np.linalg.norm(corners[k] - guess))
        if d_old > 0.5 * spacing[k]:
            continue  # no prediction to trust: OpenCV's corner stays
        w = int(np.clip(round(0.8 * margin[k]), 2, 30))
        refined = subpix(gray, np.asarray(guess).reshape(1, 2), np.array([w]))
        good = bool(x_junction(gray, refined, radius[k : k + 1])[0])
        d_new = float(np.linalg.norm(refined[0] - guess))
        if good and d_old > d_new + max(1.0, 0.02 * spacing[k]):
            out[k] = refined[0]
        elif not good and d_old > 0.25 * spacing[k]:
            keep[k] = False
    return out[keep], ids[keep], int((~keep).sum())


def detect_charuco(gray: np.ndarray, board: Board, options: DetectOptions) -> Detection:
    size = ImageSize.of(gray)
    m_corners, m_ids = _find_markers(gray, board, options)
    n_markers = 0 if m_ids is None else len(m_ids)
    if n_markers == 0:
        return Detection(name="", status=DetectionStatus.NO_BOARD, reason=f"no {board.dictionary} markers found in the image",
                         image_size=size)
    corners, ids = _charuco_corners(gray, board, board.legacy, m_corners, m_ids)
    n_dropped = 0
    if len(ids):
        corners, ids, n_dropped = check_charuco_corners(gray, board, ids, corners)
    need = options.min_charuco_corners
    if len(ids) < need:
        if options.diagnose:
            _, other_ids = _charuco_corners(gray, board, not board.legacy, m_corners, m_ids)
            if len(other_ids) >= max(need, 2 * len(ids)):
                want = "legacy" if not board.legacy else "new (OpenCV ≥ 4.6)"
                fix = "add ':legacy' to the board spec" if not board.legacy else "remove ':legacy' from the board spec"
                return Detection(name="", status=DetectionStatus.WRONG_LAYOUT,
                                 reason=f"{n_markers} markers found but {len(ids)} ChArUco corners with this layout; with "
                                 f"the {want} layout {len(other_ids)} corners are found: {fix}", image_size=size)
        return Detection(name="", status=DetectionStatus.TOO_FEW_POINTS,
                         reason=f"{n_markers} markers but only {len(ids)} ChArUco corners found (need {need}); "
                         "the board is mostly hidden or too small", image_size=size)
    if board.cv_charuco().checkCharucoCornersCollinear(ids.reshape(-1, 1).astype(np.int32)):
        return Detection(name="", status=DetectionStatus.TOO_FEW_POINTS,
                         reason=f"the {len(ids)} ChArUco corners found lie on one line of the board, from which no "
                         "pose can be computed; show more of the board", image_size=size)
    note = (f"{n_dropped} ChArUco corner(s) were not clean corners after refinement and were dropped"
            if n_dropped else None)
    return Detection(name="", status=DetectionStatus.FOUND, reason=note, image_size=size, corners_px=corners, ids=ids,
                     detector="charuco", sharpness_px=None)
