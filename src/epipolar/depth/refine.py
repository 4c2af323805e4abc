"""Sub-pixel refinement of a disparity map (Gauss–Newton on brightness constancy, without pixel
locking) and hole filling from the farther neighbour.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["fill_holes", "grey_float", "refine_disparity", "REFINE_SIGMA"]


REFINE_SIGMA = 1.0  # low pass of the refinement, pixels

_HALF_PIXEL_TAPS = np.arange(-3.5, 4.0)  # a Hann-windowed sinc at x - 3.5 .. x + 3.5 gives the value at x + 0.5

_HALF_PIXEL = (np.sinc(_HALF_PIXEL_TAPS) * np.cos(np.pi * _HALF_PIXEL_TAPS / 8) ** 2)

_HALF_PIXEL = (_HALF_PIXEL / _HALF_PIXEL.sum()).astype(np.float32)[None, :]

_CENTRAL_DIFFERENCE = np.array([[-1.0, 0.0, 1.0]], np.float32)  # on the doubled grid: per original pixel


# Refinement and holes
def grey_float(image: np.ndarray) -> np.ndarray:
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY if image.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    return image.astype(np.float32)


def refine_disparity(left: np.ndarray, right: np.ndarray, disparity: np.ndarray, *, iterations: int = 3,
                     window: int = 9, max_change_px: float = 0.5, workspace: dict | None = None) -> np.ndarray:
    """Sub-pixel refinement of a disparity image by Gauss–Newton on brightness constancy.

    Each step warps the right image by the current disparity (linear interpolation on a
    2x upsampled copy, which has no phase error), linearises
    ``right(x - d) ≈ left(x)`` and solves for the disparity that best explains a
    ``window``-sized neighbourhood, weighting each neighbour by its squared gradient
    (Lucas–Kanade along the row). Both images are high-pass filtered first, so a gain or
    offset between the cameras does not bias the result. Values that would move by more
    than ``max_change_px`` (depth edges, where the window sees two surfaces) keep the
    matcher's value.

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
        one): every intermediate image is written into them instead of new memory, which
        on small machines saves a third of the time.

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
    # keeps the texture where a central difference is a true derivative (at 0.25 cycles per
    # pixel it is 36 % short, and the Gauss–Newton steps would overshoot by as much).
    # Dividing by the local contrast then removes a gain difference too (auto exposure).
    L, R = ws.band_pass(grey_float(left), grey_float(right), hp)
    # The right image, upsampled 2x along the rows with a windowed-sinc half-pixel filter:
    # linear interpolation on the doubled grid is free of the phase error that bicubic has
    # on the original one (which leaves a 0.03 px pull towards whole pixels). Its gradient
    # is the central difference on the doubled grid (a 1 px span), 4 % short at the texture
    # the low pass leaves instead of the 14 % of a 2 px span.
    R_up = ws.upsample_rows(R)
    gx_up = cv2.filter2D(R_up, -1, _CENTRAL_DIFFERENCE, dst=ws["gx_up"], borderType=cv2.BORDER_REPLICATE)
    valid = np.isfinite(d0, out=ws.buffer("valid", (h, w), bool))
    weight = ws["weight"]
    np.copyto(weight, valid)
    d = ws["d"]
    np.copyto(d, d0)
    d[~valid] = 0.0
    xs2, ys = ws.grid()
    map_x, a, target, e, g, num, den, big = (ws[k] for k in ("map_x", "a", "target", "e", "g", "num", "den", "big"))
    box = (window, window)
    for _ in range(iterations):
        np.multiply(d, np.float32(-2), out=map_x)
        map_x += xs2                                       # 2·(x - d) on the doubled grid
        cv2.remap(R_up, map_x, ys, cv2.INTER_LINEAR, dst=e, borderMode=cv2.BORDER_REPLICATE)
        cv2.remap(gx_up, map_x, ys, cv2.INTER_LINEAR, dst=g, borderMode=cv2.BORDER_REPLICATE)
        g *= weight                                        # holes carry no weight
        e -= L                                             # brightness error
        np.multiply(g, d, out=a)
        a += e
        a *= g                                             # g·(g·d + e)
        g *= g                                             # g²
        cv2.blur(a, box, dst=num)
        cv2.blur(g, box, dst=den)
        np.copyto(target, d)
        np.greater(den, 1e-3, out=big)
        np.divide(num, den, out=target, where=big)
        target -= d
        np.clip(target, -0.5, 0.5, out=target)
        d += target
    np.subtract(d, d0, out=target)
    keep = np.less_equal(np.abs(target, out=target), max_change_px, out=big)
    keep &= valid
    return np.where(keep, d, d0).astype(np.float32, copy=False)


class _Workspace:
    """Named float32 buffers for one image size, reused by :func:`refine_disparity`."""

    _SHAPES = {"gx_up": 2, "up": 2}  # buffers twice as wide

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

    def buffer(self, name: str, shape: tuple[int, ...], dtype=np.float32) -> np.ndarray:
        b = self._buffers.get(name)
        if b is None or b.shape != shape or b.dtype != dtype:
            b = self._buffers[name] = np.empty(shape, dtype)
        return b

    def __getitem__(self, name: str) -> np.ndarray:
        if name == "big":
            return self.buffer(name, (self.h, self.w), bool)
        return self.buffer(name, (self.h, self.w * self._SHAPES.get(name, 1)))

    def grid(self) -> tuple[np.ndarray, np.ndarray]:
        if "ys" not in self._buffers:
            self._buffers["xs2"] = 2 * np.arange(self.w, dtype=np.float32)[None, :]
            self._buffers["ys"] = np.ascontiguousarray(
                np.broadcast_to(np.arange(self.h, dtype=np.float32)[:, None], (self.h, self.w)))
        return self._buffers["xs2"], self._buffers["ys"]

    def band_pass(self, L: np.ndarray, R: np.ndarray, box: int) -> tuple[np.ndarray, np.ndarray]:
        """Low pass (Gaussian), minus the local mean, over the local RMS contrast (box windows),
        of both images in one two-channel pass."""
        shape = (self.h, self.w, 2)
        pair = cv2.merge([L, R], dst=self.buffer("pair", shape))
        out: np.ndarray = cv2.GaussianBlur(pair, (0, 0), REFINE_SIGMA, dst=self.buffer("low", shape))
        mean: np.ndarray = cv2.blur(pair, (box, box), dst=self.buffer("mean", shape))
        out -= mean
        sq = np.multiply(out, out, out=self.buffer("sq", shape))
        rms: np.ndarray = cv2.blur(sq, (box, box), dst=mean)
        cv2.sqrt(rms, rms)
        rms += np.float32(1.0)  # grey levels: keeps flat regions flat instead of amplifying noise
        out /= rms
        L_out, R_out = self.buffer("L", (self.h, self.w)), self.buffer("R", (self.h, self.w))
        np.copyto(L_out, out[:, :, 0])
        np.copyto(R_out, out[:, :, 1])
        return L_out, R_out

    def upsample_rows(self, image: np.ndarray) -> np.ndarray:
        """``image`` at twice the columns: the originals at even columns, half-pixel values between."""
        half = cv2.filter2D(image, -1, _HALF_PIXEL, dst=self.buffer("half", (self.h, self.w)), anchor=(3, 0),
                            borderType=cv2.BORDER_REPLICATE)
        out = self["up"]
        out[:, 0::2] = image
        out[:, 1::2] = half
        return out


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
