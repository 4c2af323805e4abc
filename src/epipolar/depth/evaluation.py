"""How good is a disparity map: scores against ground truth (the Middlebury measures).

:func:`evaluate_disparity` gives the Middlebury measures: **bad-t**, the fraction of
evaluated pixels whose disparity is off by more than ``t`` pixels, counting a pixel without
an estimate as bad (``bad``) or leaving such pixels out (``bad_estimated``), with the mean
absolute and RMS error over the pixels that have one, and the density of estimates.

:func:`epipolar.io.middlebury.load_middlebury_scene` reads the scenes to score on.

References
----------
Scharstein, Szeliski, "A taxonomy and evaluation of dense two-frame stereo correspondence
algorithms", IJCV 2002 (the bad-pixel measure); Scharstein et al., GCPR 2014.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from epipolar.core.errors import InputError
from epipolar.core.files import PathLike

__all__ = ["DisparityScores", "evaluate_disparity", "PathLike"]



@dataclass(frozen=True)
class DisparityScores:
    """How a disparity map compares with ground truth.

    Attributes
    ----------
    thresholds_px : tuple of float
        The error thresholds ``t`` the bad-pixel fractions are for, pixels.
    bad : tuple of float
        For each threshold, the fraction (0..1) of evaluated pixels whose error is more
        than ``t``, a pixel with no estimate counting as bad (Middlebury's "bad t.0" with
        invalid pixels included).
    bad_estimated : tuple of float
        The same, over the evaluated pixels that have an estimate only (NaN if none has).
    mean_abs_error_px, rms_px : float
        Mean absolute and root-mean-square error over the evaluated pixels that have an
        estimate, pixels (NaN if none has).
    density : float
        Fraction of the evaluated pixels that have an estimate.
    n_evaluated : int
        How many pixels were evaluated (ground truth known and inside the mask).
    """

    thresholds_px: tuple[float, ...]
    bad: tuple[float, ...]
    bad_estimated: tuple[float, ...]
    mean_abs_error_px: float
    rms_px: float
    density: float
    n_evaluated: int

    def _index(self, threshold_px: float) -> int:
        for i, t in enumerate(self.thresholds_px):
            if math.isclose(t, threshold_px, rel_tol=1e-9, abs_tol=1e-12):
                return i
        have = ", ".join(f"{t:g}" for t in self.thresholds_px)
        raise InputError(f"no score for a threshold of {threshold_px:g} px; these scores are for {have} px "
                         "(pass thresholds_px to evaluate_disparity)")

    def bad_at(self, threshold_px: float, *, estimated: bool = False) -> float:
        """The bad-pixel fraction at one of :attr:`thresholds_px`.

        Parameters
        ----------
        threshold_px : float
        estimated : bool, optional
            False: pixels without an estimate count as bad (:attr:`bad`); True: over the
            pixels with an estimate only (:attr:`bad_estimated`).

        Raises
        ------
        InputError
            If the scores were not computed for that threshold.
        """
        i = self._index(threshold_px)
        return self.bad_estimated[i] if estimated else self.bad[i]

    def to_dict(self) -> dict:
        """A JSON-ready dict; NaN becomes None. ``bad`` and ``bad_estimated`` are keyed by threshold."""

        def clean(x: float) -> float | None:
            return None if not math.isfinite(x) else float(x)

        keys = [f"{t:g}" for t in self.thresholds_px]
        return {
            "thresholds_px": [float(t) for t in self.thresholds_px],
            "bad": {k: clean(v) for k, v in zip(keys, self.bad, strict=True)},
            "bad_estimated": {k: clean(v) for k, v in zip(keys, self.bad_estimated, strict=True)},
            "mean_abs_error_px": clean(self.mean_abs_error_px),
            "rms_px": clean(self.rms_px),
            "density": clean(self.density),
            "n_evaluated": int(self.n_evaluated),
        }


def _real_2d(array, name: str) -> np.ndarray:
    a = np.asarray(array)
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[..., 0]
    if a.ndim != 2:
        raise InputError(f"{name} must be a 2-D array (H, W), got shape {a.shape}")
    if not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)):
        raise InputError(f"{name} must hold real numbers, got dtype {a.dtype}")
    return a


def _thresholds(thresholds_px) -> tuple[float, ...]:
    try:
        values = tuple(float(t) for t in thresholds_px)
    except (TypeError, ValueError):
        raise InputError(f"thresholds_px must be a list of positive numbers of pixels, got {thresholds_px!r}") from None
    if not values or not all(math.isfinite(t) and t > 0 for t in values):
        raise InputError(f"thresholds_px must be one or more positive numbers of pixels, got {thresholds_px!r}")
    return values


def evaluate_disparity(disparity: ArrayLike, ground_truth: ArrayLike, *, mask: ArrayLike | None = None,
                       thresholds_px: Sequence[float] = (1.0, 2.0, 4.0)) -> DisparityScores:
    """Score a disparity map against ground truth, as Middlebury does.

    Evaluated pixels are those with finite, positive ground truth that the mask keeps. A
    pixel has an estimate when its disparity is finite (NaN or inf: no estimate; negative
    values are estimates like any other). A pixel is bad at threshold ``t`` when
    ``|disparity - ground_truth| > t``.

    Parameters
    ----------
    disparity : (H, W) array_like
        The estimate, pixels, NaN where there is none (OpenCV's raw ``StereoSGBM`` output
        must first be divided by 16 and its negative values set to NaN).
    ground_truth : (H, W) array_like
        True disparity, pixels; NaN, inf or 0 where unknown.
    mask : (H, W) ndarray of bool, optional
        True where to evaluate (Middlebury's non-occluded mask, :func:`read_mask`).
    thresholds_px : sequence of float, optional
        Error thresholds, pixels; Middlebury uses 0.5, 1, 2 and 4.

    Returns
    -------
    DisparityScores

    Raises
    ------
    InputError
        If the arrays are not 2-D with the same shape, the mask is not boolean, a
        threshold is not positive, or no pixel is evaluated.
    """
    d = _real_2d(disparity, "disparity")
    gt = _real_2d(ground_truth, "ground_truth")
    if d.shape != gt.shape:
        raise InputError(f"disparity has shape {d.shape} (H, W) but ground_truth has {gt.shape}; they must be the "
                         "same size (a disparity map at another resolution must be resized and its values scaled)")
    thresholds = _thresholds(thresholds_px)
    gt = gt.astype(np.float64, copy=False)
    with np.errstate(invalid="ignore"):
        evaluated = np.isfinite(gt) & (gt > 0)
    if mask is not None:
        m = np.asarray(mask)
        if m.dtype != bool:
            raise InputError(f"mask must be a boolean array (True = evaluate), got {m.dtype}; read a Middlebury mask "
                             "with read_mask (255 = evaluate, 128 occluded and 0 unknown are not)")
        if m.shape != gt.shape:
            raise InputError(f"mask has shape {m.shape} but ground_truth has {gt.shape}; they must be the same size")
        evaluated &= m
    n = int(np.count_nonzero(evaluated))
    if n == 0:
        where = " inside the mask" if mask is not None else ""
        raise InputError(f"nothing to evaluate: no pixel has known ground truth (finite and > 0){where}")
    est = d[evaluated].astype(np.float64)
    truth = gt[evaluated]
    has = np.isfinite(est)
    n_est = int(np.count_nonzero(has))
    err = np.abs(est[has] - truth[has])
    n_missing = n - n_est
    bad, bad_est = [], []
    for t in thresholds:
        over = int(np.count_nonzero(err > t))
        bad.append((over + n_missing) / n)
        bad_est.append(over / n_est if n_est else math.nan)
    return DisparityScores(
        thresholds_px=thresholds, bad=tuple(bad), bad_estimated=tuple(bad_est),
        mean_abs_error_px=float(np.mean(err)) if n_est else math.nan,
        rms_px=float(np.sqrt(np.mean(err**2))) if n_est else math.nan,
        density=n_est / n, n_evaluated=n,
    )
