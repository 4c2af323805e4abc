"""False-colour images of disparity and depth, with a scale bar in the data's units.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import ArrayLike

from epipolar.core.checks import check_2d
from epipolar.core.errors import InputError

__all__ = ["colorize", "nice_ticks"]


def nice_ticks(vmin: float, vmax: float) -> np.ndarray:
    """4 to 6 round values in [vmin, vmax]: steps of 1, 2, 2.5 or 5 times a power of ten, else 1.5, 3 or 4."""
    span = vmax - vmin
    for mantissas in ((1.0, 2.0, 2.5, 5.0), (1.5, 3.0, 4.0)):
        exponent = math.floor(math.log10(span)) - 2
        for _ in range(5):
            for mantissa in mantissas:
                step = mantissa * 10.0**exponent
                first = math.ceil(vmin / step - 1e-9)
                last = math.floor(vmax / step + 1e-9)
                if 4 <= last - first + 1 <= 6:
                    return np.arange(first, last + 1) * step
            exponent += 1
    return np.linspace(vmin, vmax, 5)


def _tick_text(values: np.ndarray) -> list[str]:
    """Tick labels with as few decimals as the step needs, all with the same number."""
    step = float(np.min(np.diff(values))) if len(values) > 1 else 1.0
    if step < 1e-4 or float(np.max(np.abs(values))) >= 1e7:  # very small or very large: short exponent form
        for digits in range(1, 18):
            texts = [f"{v:.{digits}g}" for v in values]
            if len(set(texts)) == len(texts) and all(abs(float(t) - v) < 1e-3 * step for t, v in zip(texts, values,
                                                                                                strict=True)):
                return texts
        return texts
    decimals = next((d for d in range(5) if abs(step * 10.0**d - round(step * 10.0**d)) < 1e-6 * 10.0**d), 4)
    texts = []
    for v in values:
        text = f"{v:.{decimals}f}"
        texts.append(f"{0:.{decimals}f}" if float(text) == 0 else text)  # never "-0"
    return texts


def colorize(values: ArrayLike, *, vmin: float, vmax: float, label: str, unit: str = "", cmap: int = cv2.COLORMAP_TURBO,
             invalid_bgr: tuple[int, int, int] = (0, 0, 0)) -> np.ndarray:
    """A false-colour picture of a disparity or depth map, with a labelled colour bar on its right.

    Values are mapped linearly from ``vmin`` (the colour map's first colour) to ``vmax``
    (its last); values outside are clipped to the ends. NaN and infinite pixels are drawn
    in ``invalid_bgr``. A panel of the image's height is appended on the right: the label
    (``"disparity (px)"``) at the top, the colour bar below it with ``vmax`` at the top,
    and 4 to 6 round tick values. The text size follows the image height, so that it is
    legible from 320x240 to 1280x960 and beyond.

    Parameters
    ----------
    values : (H, W) array_like
        Disparity, depth, or any real map.
    vmin, vmax : float
        The range the colours cover; ``vmin < vmax``, both finite.
    label : str
        What the values are (``"disparity"``, ``"depth"``).
    unit : str, optional
        Their unit (``"px"``, ``"m"``), shown as ``label (unit)``.
    cmap : int, optional
        An OpenCV colour map (``cv2.COLORMAP_*``); Turbo by default.
    invalid_bgr : (int, int, int), optional
        Colour of pixels without a value, BGR.

    Returns
    -------
    (H, W + panel, 3) ndarray of uint8
        BGR image, ready for ``cv2.imwrite``.

    Raises
    ------
    InputError
        If ``values`` is not a 2-D real array, ``vmin``/``vmax`` are not finite with
        ``vmin < vmax``, or ``invalid_bgr`` is not three values in 0..255.
    """
    v = check_2d(values, "values").astype(np.float64)
    try:
        lo, hi = float(vmin), float(vmax)
    except (TypeError, ValueError):
        raise InputError(f"vmin, vmax: expected numbers, got {vmin!r} and {vmax!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo >= hi:
        raise InputError(f"vmin, vmax: need finite vmin < vmax, got vmin={vmin!r}, vmax={vmax!r} (for a map whose "
                         "values are all the same, widen the range around that value)")
    invalid = np.asarray(invalid_bgr)
    if invalid.shape != (3,) or not np.all((invalid >= 0) & (invalid <= 255)):
        raise InputError(f"invalid_bgr: expected three values 0..255 (B, G, R), got {invalid_bgr!r}")
    invalid_colour = tuple(int(c) for c in invalid)
    height = v.shape[0]

    valid = np.isfinite(v)
    with np.errstate(invalid="ignore"):
        level = np.clip((np.where(valid, v, lo) - lo) / (hi - lo), 0.0, 1.0)
    image = cv2.applyColorMap(np.rint(level * 255).astype(np.uint8), cmap)
    image[~valid] = invalid_colour

    # text size: ~3 % of the height, never below what the Hershey font needs to stay readable
    font = cv2.FONT_HERSHEY_SIMPLEX
    scale = max(0.35, height / 700.0)
    thickness = max(1, round(scale * 1.6))
    pad = max(3, round(height * 0.02))
    title = f"{label} ({unit})" if unit else label
    (title_w, title_h), title_base = cv2.getTextSize(title, font, scale, thickness)
    ticks = nice_ticks(lo, hi)
    texts = _tick_text(ticks)
    sizes = [cv2.getTextSize(t, font, scale, thickness)[0] for t in texts]
    text_w = max(w for w, _ in sizes)
    text_h = max(h for _, h in sizes)
    bar_w = max(8, round(height * 0.04))
    tick_len = max(2, bar_w // 3)
    panel_w = max(pad + bar_w + tick_len + pad + text_w + pad, pad + title_w + pad)
    panel = np.full((height, panel_w, 3), 255, np.uint8)

    bar_top = pad + title_h + title_base + pad + text_h // 2
    bar_bottom = height - 1 - pad - text_h // 2
    if bar_bottom - bar_top < 2:  # a very small image: the bar takes what there is
        bar_top, bar_bottom = 0, height - 1
    rows = np.arange(bar_top, bar_bottom + 1)
    ramp = 1.0 - (rows - bar_top) / max(bar_bottom - bar_top, 1)
    colours = cv2.applyColorMap(np.rint(ramp * 255).astype(np.uint8).reshape(-1, 1), cmap)
    x0 = pad
    panel[bar_top:bar_bottom + 1, x0:x0 + bar_w] = colours
    cv2.rectangle(panel, (x0, bar_top), (x0 + bar_w - 1, bar_bottom), (0, 0, 0), 1)
    cv2.putText(panel, title, (pad, pad + title_h), font, scale, (0, 0, 0), thickness, cv2.LINE_AA)
    for value, text, (_, h) in zip(ticks, texts, sizes, strict=True):
        y = round(bar_bottom - (value - lo) / (hi - lo) * (bar_bottom - bar_top))
        cv2.line(panel, (x0 + bar_w, y), (x0 + bar_w + tick_len - 1, y), (0, 0, 0), 1)
        cv2.putText(panel, text, (x0 + bar_w + tick_len + pad, y + h // 2), font, scale, (0, 0, 0), thickness,
                    cv2.LINE_AA)
    return np.hstack([image, panel])
