"""Sub-pixel refinement of a disparity map (Gauss–Newton on brightness constancy, without pixel
locking) and hole filling from the farther neighbour.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import DTypeLike

__all__ = ["fill_holes", "grey_float", "refine_disparity", "REFINE_SIGMA"]


REFINE_SIGMA = 1.0  # low pass of the refinement, pixels

_GAUSS = cv2.getGaussianKernel(7, REFINE_SIGMA).astype(np.float32)  # +-3 sigma

_HALF_PIXEL_TAPS = np.arange(-3.5, 4.0)  # a Hann-windowed sinc at x - 3.5 .. x + 3.5 gives the value at x + 0.5

_HALF_PIXEL = (np.sinc(_HALF_PIXEL_TAPS) * np.cos(np.pi * _HALF_PIXEL_TAPS / 8) ** 2)

_HALF_PIXEL = (_HALF_PIXEL / _HALF_PIXEL.sum()).astype(np.float32)

#: The derivative at x as the difference of the half-pixel values at x + 1/2 and x - 1/2 (a 1 px
#: span: 4 % short at the texture the low pass leaves, where a 2 px central difference is 14 % short).
_HALF_DIFFERENCE = (np.insert(_HALF_PIXEL, 0, 0.0) - np.append(_HALF_PIXEL, 0.0)).astype(np.float32)[None, :]


# Refinement and holes
def grey_float(image: np.ndarray) -> np.ndarray:
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY if image.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    return image.astype(np.float32)


def _grey(image: np.ndarray) -> np.ndarray:
    if image.ndim == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY if image.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    return image


def refine_disparity(left: np.ndarray, right: np.ndarray, disparity: np.ndarray, *, iterations: int = 3,
                     window: int = 9, max_change_px: float = 0.5, workspace: dict | None = None) -> np.ndarray:
    """Sub-pixel refinement of a disparity image by Gauss–Newton on brightness constancy.

    Each step warps the right image by the current disparity (linear interpolation on a
    2x upsampled copy, which has no phase error), linearises
    ``right(x - d) ≈ left(x)`` and solves for the disparity that best explains a
    ``window``-sized neighbourhood, weighting each neighbour by its squared gradient
    (Lucas–Kanade along the row, in its inverse-compositional form: the gradient is the
    left image's, computed once, so a step warps one image and the normal equations'
    denominator is fixed; its error, like the forward form's, is second order in the
    disparity's error). Both images are band-pass filtered first, so a gain or offset
    between the cameras does not bias the result. Values that would move by more than
    ``max_change_px`` (depth edges, where the window sees two surfaces) keep the matcher's
    value.

    Parameters
    ----------
    left, right : (H, W) or (H, W, 3) ndarray
        The rectified pair.
    disparity : (H, W) float ndarray
        Starting values, pixels; NaN where there is none (left as NaN).
    iterations : int
        Gauss–Newton steps (each moves a value by at most 0.5 px).
    window : int
        Odd window side, pixels.
    max_change_px : float
    workspace : dict, optional
        Buffers kept between calls on images of one size (a :class:`DisparityMatcher` keeps
        one): every intermediate image is written into them instead of new memory.

    Returns
    -------
    (H, W) float32 ndarray
    """
    d0 = np.asarray(disparity, dtype=np.float32)
    if iterations <= 0:
        return d0.copy()
    h, w = d0.shape
    ws = _Workspace.get(workspace, h, w)
    hp = 2 * window + 1
    # Band-pass both images: the high pass removes an offset between the cameras, the low pass
    # keeps the texture where a half-pixel difference is a true derivative (at 0.25 cycles per
    # pixel a central difference is 36 % short, and the Gauss–Newton steps would overshoot by
    # as much). Dividing by the local contrast then removes a gain difference too (auto exposure).
    L = ws.band_pass(_grey(left), "L", hp)
    R = ws.band_pass(_grey(right), "R", hp)
    # The right image, upsampled 2x along the rows with a windowed-sinc half-pixel filter:
    # linear interpolation on the doubled grid is free of the phase error that bicubic has
    # on the original one (which leaves a 0.03 px pull towards whole pixels).
    R_up = ws.upsample_rows(R)
    valid = np.isfinite(d0, out=ws.buffer("valid", (h, w), bool))
    g = cv2.filter2D(L, -1, _HALF_DIFFERENCE, dst=ws["g"], anchor=(4, 0), borderType=cv2.BORDER_REPLICATE)
    np.multiply(g, valid, out=g)                           # holes carry no weight
    den = np.multiply(g, g, out=ws["den"])
    cv2.blur(den, (window, window), dst=den)               # sum of g² over the window (as a mean)
    big = np.greater(den, 1e-3, out=ws.buffer("big", (h, w), bool))
    d = ws["d"]
    d.fill(0.0)
    np.copyto(d, d0, where=valid)
    xs2, ys = ws.grid()
    map_x, a, e, num, step = (ws[k] for k in ("map_x", "a", "e", "num", "step"))
    box = (window, window)
    for _ in range(iterations):
        np.multiply(d, np.float32(-2), out=map_x)
        map_x += xs2                                       # 2·(x - d) on the doubled grid
        cv2.remap(R_up, map_x, ys, cv2.INTER_LINEAR, dst=e, borderMode=cv2.BORDER_REPLICATE)
        e -= L                                             # brightness error
        np.multiply(g, d, out=a)
        a += e
        a *= g                                             # g·(g·d + e)
        cv2.blur(a, box, dst=num)
        np.copyto(step, d)
        np.divide(num, den, out=step, where=big)           # one d per window: Σ g·(g·d + e) / Σ g²
        step -= d
        np.clip(step, -0.5, 0.5, out=step)
        d += step
    np.subtract(d, d0, out=step)
    keep = np.less_equal(np.abs(step, out=step), max_change_px, out=big)
    keep &= valid
    return np.where(keep, d, d0).astype(np.float32, copy=False)


class _Workspace:
    """Named float32 buffers for one image size, reused by :func:`refine_disparity`."""

    def __init__(self, h: int, w: int) -> None:
        self.h, self.w = h, w
        self._buffers: dict[str, np.ndarray] = {}

    @classmethod
    def get(cls, store: dict | None, h: int, w: int) -> _Workspace:
        if store is None:
            return cls(h, w)
        ws = store.get("refine")
        if ws is None or (ws.h, ws.w) != (h, w):
            ws = store["refine"] = cls(h, w)
        return ws

    def buffer(self, name: str, shape: tuple[int, ...], dtype: DTypeLike = np.float32) -> np.ndarray:
        b = self._buffers.get(name)
        if b is None or b.shape != shape or b.dtype != dtype:
            b = self._buffers[name] = np.empty(shape, dtype)
        return b

    def __getitem__(self, name: str) -> np.ndarray:
        return self.buffer(name, (self.h, self.w))

    def grid(self) -> tuple[np.ndarray, np.ndarray]:
        if "ys" not in self._buffers:
            self._buffers["xs2"] = 2 * np.arange(self.w, dtype=np.float32)[None, :]
            self._buffers["ys"] = np.ascontiguousarray(
                np.broadcast_to(np.arange(self.h, dtype=np.float32)[:, None], (self.h, self.w)))
        return self._buffers["xs2"], self._buffers["ys"]

    def band_pass(self, image: np.ndarray, name: str, box: int) -> np.ndarray:
        """Low pass (Gaussian), minus the local mean, over the local RMS contrast (box windows).

        Both filters read the 8-bit (or float) image directly; the local mean is that of the
        image itself, the same linear filter for both views, so a shift between them passes
        through unchanged.
        """
        out: np.ndarray = cv2.sepFilter2D(image, cv2.CV_32F, _GAUSS, _GAUSS, dst=self[name],
                                          borderType=cv2.BORDER_REFLECT_101)
        mean: np.ndarray = cv2.boxFilter(image, cv2.CV_32F, (box, box), dst=self["mean"],
                                         borderType=cv2.BORDER_REFLECT_101)
        out -= mean
        sq = np.multiply(out, out, out=mean)
        cv2.blur(sq, (box, box), dst=sq)
        cv2.sqrt(sq, sq)
        sq += np.float32(1.0)  # grey levels: keeps flat regions flat instead of amplifying noise
        out /= sq
        return out

    def upsample_rows(self, image: np.ndarray) -> np.ndarray:
        """``image`` at twice the columns: the originals at even columns, half-pixel values between."""
        half = cv2.filter2D(image, -1, _HALF_PIXEL[None, :], dst=self["half"], anchor=(3, 0),
                            borderType=cv2.BORDER_REPLICATE)
        out = self.buffer("up", (self.h, self.w, 2))
        cv2.merge([image, half], dst=out)
        return out.reshape(self.h, 2 * self.w)
def fill_holes(disparity: np.ndarray) -> np.ndarray:
    """Fill NaN pixels along each row from the farther (smaller) of their valid neighbours.

    The standard choice for stereo holes, most of which are occlusions and therefore
    background. Rows with no valid pixel stay NaN.

    Parameters
    ----------
    disparity : (H, W) float ndarray

    Returns
    -------
    (H, W) float32 ndarray
    """
    d = np.asarray(disparity, dtype=np.float32)
    valid = np.isfinite(d)
    if valid.all() or not valid.any():
        return d.copy()
    h, w = d.shape
    cols = np.arange(w, dtype=np.int32)
    # Index of the nearest valid pixel to the left (-1: none) and to the right (w: none) ...
    left_i = np.where(valid, cols, -1)
    np.maximum.accumulate(left_i, axis=1, out=left_i)
    right_i = np.where(valid, cols, w)[:, ::-1]
    right_i = np.minimum.accumulate(right_i, axis=1)[:, ::-1]
    # ... looked up in a row-padded copy, where the pads (columns -1 and w) are +inf.
    padded = np.full((h, w + 2), np.inf, np.float32)
    padded[:, 1:-1] = np.where(valid, d, np.float32(np.inf))
    offsets = (np.arange(h, dtype=np.int64) * (w + 2) + 1)[:, None]
    flat = padded.ravel()
    out = np.minimum(flat.take(left_i + offsets), flat.take(right_i + offsets))
    np.copyto(out, d, where=valid)
    out[np.isinf(out)] = np.nan
    return out.astype(np.float32)
