"""The plain-OpenCV baselines the benchmarks compare against, written as the tutorials do.

Pinhole: ``findChessboardCorners`` (default flags) + ``cornerSubPix`` (tutorial criteria
EPS+COUNT, 30, 0.001) + ``calibrateCamera`` (default model). Fisheye: the same detection
and ``cv2.fisheye.calibrate`` from a user's focal-length guess. ChArUco: OpenCV's
``CharucoDetector`` on the full-resolution image + ``calibrateCamera``. Held-out error is
leave-one-out: intrinsics from n-1 views, the held-out view posed by ``solvePnP`` with
them, RMS over all held-out corners. Stereo: each camera calibrated alone as above, then
``stereoCalibrate`` (``cv2.fisheye.stereoCalibrate``) with ``CALIB_FIX_INTRINSIC`` on the
pairs with the board found in both views.

Nothing here uses epipolar, so the baseline cannot inherit its behaviour.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import cv2
import numpy as np

SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.001)


def read_gray(path: str) -> np.ndarray:
    """The tutorial's ``imread`` + ``cvtColor``, with the EXIF rotation ignored (pixels as stored)."""
    image = cv2.imread(str(path), cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION)
    if image is None:
        raise OSError(f"cannot read {path}")
    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


def chessboard_points(cols: int, rows: int, square: float) -> np.ndarray:
    """The tutorial's ``objp``: (cols*rows, 3) float32, x fastest."""
    objp = np.zeros((rows * cols, 3), np.float32)
    objp[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square
    return objp


@dataclass
class TutorialDetections:
    """Raw ``findChessboardCorners`` output per image, refined on demand with any window."""

    names: list[str]
    size: tuple[int, int]  # (width, height)
    raw: list[np.ndarray | None]  # (N, 1, 2) float32 or None when not found
    grays: list[np.ndarray] = field(repr=False)

    @property
    def n_found(self) -> int:
        return sum(r is not None for r in self.raw)

    def refined(self, half_window: int) -> list[np.ndarray]:
        """``cornerSubPix`` with a (half_window, half_window) half-window, found views only."""
        out = []
        for gray, raw in zip(self.grays, self.raw):
            if raw is None:
                continue
            out.append(cv2.cornerSubPix(gray, raw.copy(), (half_window, half_window), (-1, -1), SUBPIX_CRITERIA))
        return out


def detect_chessboards(paths: list[str], pattern: tuple[int, int]) -> TutorialDetections:
    grays, raw = [], []
    for p in paths:
        gray = read_gray(p)
        ok, corners = cv2.findChessboardCorners(gray, pattern, None)
        grays.append(gray)
        raw.append(corners if ok else None)
    size = (grays[0].shape[1], grays[0].shape[0])
    return TutorialDetections([str(p) for p in paths], size, raw, grays)


@dataclass(frozen=True)
class TutorialFit:
    rms_px: float
    K: np.ndarray
    dist: np.ndarray
    holdout_rms_px: float | None
    holdout_failed: int = 0  # leave-one-out folds where the solver failed
    error: str | None = None


def _loo_rms(objs, imgs, solve, pose_and_project) -> tuple[float | None, int]:
    """Leave-one-out RMS over all held-out corners, and the number of folds that failed.

    The folds run on threads: OpenCV releases the GIL inside its solvers.
    """
    def fold(i: int) -> np.ndarray | None:
        train = [k for k in range(len(objs)) if k != i]
        try:
            K, dist = solve([objs[k] for k in train], [imgs[k] for k in train])
            proj = pose_and_project(objs[i], imgs[i], K, dist)
        except cv2.error:
            return None
        if proj is None:
            return None
        return imgs[i].reshape(-1, 2) - proj.reshape(-1, 2)

    with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        residuals = list(pool.map(fold, range(len(objs))))
    done = [r for r in residuals if r is not None]
    failed = len(residuals) - len(done)
    if not done:
        return None, failed
    r = np.concatenate(done)
    return math.sqrt(float(np.mean(np.sum(r**2, axis=1)))), failed


def calibrate_pinhole(objs: list[np.ndarray], imgs: list[np.ndarray], size: tuple[int, int], *,
                      holdout: bool = True) -> TutorialFit:
    """``calibrateCamera`` with the default model, then leave-one-out."""
    def solve(o, i):
        _, K, dist, _, _ = cv2.calibrateCamera(o, i, size, None, None)
        return K, dist

    def pose_and_project(obj, img, K, dist):
        ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist)
        if not ok:
            return None
        return cv2.projectPoints(obj, rvec, tvec, K, dist)[0]

    rms, K, dist, _, _ = cv2.calibrateCamera(objs, imgs, size, None, None)
    loo, failed = _loo_rms(objs, imgs, solve, pose_and_project) if holdout else (None, 0)
    return TutorialFit(float(rms), K, dist.ravel(), loo, failed)


def calibrate_pinhole_extended(objs, imgs, size) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """``calibrateCameraExtended``: K, dist, and OpenCV's own std of (fx, fy, cx, cy, k1, k2, p1, p2, k3)."""
    rms, K, dist, _, _, std_int, _, _ = cv2.calibrateCameraExtended(objs, imgs, size, None, None)
    return K, dist.ravel(), std_int.ravel(), float(rms)


FISHEYE_FLAGS = (cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
                 | cv2.fisheye.CALIB_USE_INTRINSIC_GUESS)
FISHEYE_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 1e-6)


def calibrate_fisheye(objs: list[np.ndarray], imgs: list[np.ndarray], size: tuple[int, int], *,
                      f_guess_px: float | None, holdout: bool = True) -> TutorialFit:
    """``cv2.fisheye.calibrate`` from K = [[f, 0, w/2], [0, f, h/2]] (None: no guess), then leave-one-out."""
    objs = [o.reshape(-1, 1, 3).astype(np.float64) for o in objs]
    imgs = [i.reshape(-1, 1, 2).astype(np.float64) for i in imgs]
    w, h = size
    if f_guess_px is None:
        flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
        K0 = np.zeros((3, 3))
    else:
        flags = FISHEYE_FLAGS
        K0 = np.array([[f_guess_px, 0, w / 2], [0, f_guess_px, h / 2], [0, 0, 1]])

    def solve(o, i):
        _, K, D, _, _ = cv2.fisheye.calibrate(o, i, size, K0.copy(), np.zeros((4, 1)), flags=flags,
                                              criteria=FISHEYE_CRITERIA)
        return K, D

    def pose_and_project(obj, img, K, D):
        ok, rvec, tvec = cv2.fisheye.solvePnP(obj, img, K, D)
        if not ok:
            return None
        return cv2.fisheye.projectPoints(obj, rvec, tvec, K, D)[0]

    try:
        rms, K, D, _, _ = cv2.fisheye.calibrate(objs, imgs, size, K0.copy(), np.zeros((4, 1)), flags=flags,
                                                criteria=FISHEYE_CRITERIA)
    except cv2.error as exc:
        msg = (exc.err or str(exc)).strip().splitlines()[0]
        return TutorialFit(math.nan, np.zeros((3, 3)), np.zeros(4), None, 0, error=msg)
    loo, failed = _loo_rms(objs, imgs, solve, pose_and_project) if holdout else (None, 0)
    return TutorialFit(float(rms), K, D.ravel(), loo, failed)


def _cv_error(exc: cv2.error) -> str:
    return (exc.err or str(exc)).strip().splitlines()[0]


@dataclass(frozen=True)
class TutorialStereo:
    """``stereoCalibrate`` with the intrinsics fixed: its RMS and R, T (``right_from_left``)."""

    left: TutorialFit
    right: TutorialFit
    n_pairs: int
    rms_px: float = math.nan
    R: np.ndarray | None = None
    T: np.ndarray | None = None  # (3,), in the unit of the object points
    error: str | None = None


def calibrate_stereo_pinhole(objp: np.ndarray, left: list[np.ndarray], right: list[np.ndarray],
                             pairs: list[tuple[int, int]], size: tuple[int, int]) -> TutorialStereo:
    """``calibrateCamera`` on each camera's found views, then ``stereoCalibrate(CALIB_FIX_INTRINSIC)``.

    ``left``/``right`` are each camera's refined corners (found views only); ``pairs`` the
    (left index, right index) of the views that form a pair.
    """
    fit_l = calibrate_pinhole([objp] * len(left), left, size, holdout=False)
    fit_r = calibrate_pinhole([objp] * len(right), right, size, holdout=False)
    try:
        rms, _, _, _, _, R, T, _, _ = cv2.stereoCalibrate(
            [objp] * len(pairs), [left[i] for i, _ in pairs], [right[j] for _, j in pairs], fit_l.K, fit_l.dist,
            fit_r.K, fit_r.dist, size, flags=cv2.CALIB_FIX_INTRINSIC)
    except cv2.error as exc:
        return TutorialStereo(fit_l, fit_r, len(pairs), error=_cv_error(exc))
    return TutorialStereo(fit_l, fit_r, len(pairs), float(rms), R, T.ravel())


def calibrate_stereo_fisheye(objp: np.ndarray, left: list[np.ndarray], right: list[np.ndarray],
                             pairs: list[tuple[int, int]], size: tuple[int, int], *,
                             f_guess_px: float) -> TutorialStereo:
    """``fisheye.calibrate`` (from the focal guess) on each camera, then ``fisheye.stereoCalibrate``
    with ``CALIB_FIX_INTRINSIC``; an OpenCV error is kept as text."""
    fit_l = calibrate_fisheye([objp] * len(left), left, size, f_guess_px=f_guess_px, holdout=False)
    fit_r = calibrate_fisheye([objp] * len(right), right, size, f_guess_px=f_guess_px, holdout=False)
    if fit_l.error or fit_r.error:
        return TutorialStereo(fit_l, fit_r, len(pairs), error=fit_l.error or fit_r.error)
    obj = objp.reshape(-1, 1, 3).astype(np.float64)
    try:
        out = cv2.fisheye.stereoCalibrate(
            [obj] * len(pairs), [left[i].reshape(-1, 1, 2).astype(np.float64) for i, _ in pairs],
            [right[j].reshape(-1, 1, 2).astype(np.float64) for _, j in pairs], fit_l.K, fit_l.dist.reshape(4, 1),
            fit_r.K, fit_r.dist.reshape(4, 1), size, flags=cv2.fisheye.CALIB_FIX_INTRINSIC,
            criteria=FISHEYE_CRITERIA)
    except cv2.error as exc:
        return TutorialStereo(fit_l, fit_r, len(pairs), error=_cv_error(exc))
    rms, R, T = out[0], out[5], out[6]
    return TutorialStereo(fit_l, fit_r, len(pairs), float(rms), np.asarray(R), np.asarray(T).ravel())


def charuco_board(squares: tuple[int, int], square: float, marker: float, dictionary: int, *, legacy: bool):
    board = cv2.aruco.CharucoBoard(squares, square, marker, cv2.aruco.getPredefinedDictionary(dictionary))
    board.setLegacyPattern(legacy)
    return board


def detect_charuco_one(detector, gray: np.ndarray):
    """``CharucoDetector.detectBoard`` on the full image: (corners, ids) or (None, None)."""
    corners, ids, _, _ = detector.detectBoard(gray)
    if ids is None or len(ids) < 4:
        return None, None
    return corners, ids
