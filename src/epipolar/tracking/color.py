"""Colour ranges in HSV: named colours, ``H1-H2,S1-S2,V1-V2`` text, and a range picked from a patch.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from epipolar.core.camera import ImageSize
from epipolar.core.checks import check_int
from epipolar.core.errors import InputError

__all__ = ["check_color_image", "ColorRange", "COLORS", "H_MAX", "parse_color", "pick_color"]


# OpenCV's hue runs 0..179 (degrees / 2); saturation and value 0..255.
H_MAX = 180


# Colour
@dataclass(frozen=True)
class ColorRange:
    """An HSV box in OpenCV's units: hue 0..179, saturation and value 0..255.

    ``hue_low > hue_high`` wraps around red: ``170-10`` is 170..179 and 0..10.

    Attributes
    ----------
    hue_low, hue_high : int
    sat_low, sat_high : int
    val_low, val_high : int
    """

    hue_low: int
    hue_high: int
    sat_low: int
    sat_high: int
    val_low: int
    val_high: int

    def __post_init__(self) -> None:
        for name, top in (("hue_low", H_MAX - 1), ("hue_high", H_MAX - 1), ("sat_low", 255), ("sat_high", 255),
                          ("val_low", 255), ("val_high", 255)):
            v = getattr(self, name)
            object.__setattr__(self, name, check_int(v, f"ColorRange.{name}", low=0, high=top))
        for what, lo, hi in (("saturation", self.sat_low, self.sat_high), ("value", self.val_low, self.val_high)):
            if lo > hi:
                raise InputError(f"ColorRange: the {what} range {lo}-{hi} is empty (low above high)")

    @property
    def wraps(self) -> bool:
        """True when the hue range wraps through 0 (red)."""
        return self.hue_low > self.hue_high

    def mask(self, hsv: np.ndarray) -> np.ndarray:
        """(H, W) uint8 mask, 255 inside the box, of an (H, W, 3) HSV image."""
        lo_s, hi_s, lo_v, hi_v = self.sat_low, self.sat_high, self.val_low, self.val_high
        if not self.wraps:
            return cv2.inRange(hsv, (self.hue_low, lo_s, lo_v), (self.hue_high, hi_s, hi_v))
        a = cv2.inRange(hsv, (self.hue_low, lo_s, lo_v), (H_MAX - 1, hi_s, hi_v))
        b = cv2.inRange(hsv, (0, lo_s, lo_v), (self.hue_high, hi_s, hi_v))
        return cv2.bitwise_or(a, b)

    def __str__(self) -> str:
        return (f"{self.hue_low}-{self.hue_high},{self.sat_low}-{self.sat_high},{self.val_low}-{self.val_high}")

    def to_dict(self) -> dict:
        return {"hsv": str(self)}


COLORS: dict[str, ColorRange] = {
    "red": ColorRange(170, 10, 120, 255, 70, 255),
    "orange": ColorRange(8, 20, 120, 255, 80, 255),
    "yellow": ColorRange(20, 35, 100, 255, 80, 255),
    "green": ColorRange(40, 85, 80, 255, 50, 255),
    "blue": ColorRange(95, 130, 100, 255, 50, 255),
}

_HSV_TEXT = re.compile(r"^\s*(\d+)\s*-\s*(\d+)\s*,\s*(\d+)\s*-\s*(\d+)\s*,\s*(\d+)\s*-\s*(\d+)\s*$")


def parse_color(text: str | ColorRange) -> ColorRange:
    """A colour by name (``red``, ``orange``, ``yellow``, ``green``, ``blue``) or an HSV box.

    Parameters
    ----------
    text : str or ColorRange
        A name, or ``H-H,S-S,V-V`` in OpenCV's units (hue 0..179, wrapping when the first
        hue is above the second: ``170-10,120-255,80-255`` is red).

    Returns
    -------
    ColorRange

    Raises
    ------
    InputError
        If it is neither a known name nor an HSV box.
    """
    if isinstance(text, ColorRange):
        return text
    key = str(text).strip().lower()
    if key in COLORS:
        return COLORS[key]
    m = _HSV_TEXT.match(key)
    if m is None:
        raise InputError(f"colour: expected one of {', '.join(COLORS)} or an HSV range H-H,S-S,V-V such as "
                         f"170-10,120-255,80-255 (hue 0..179), got {text!r}")
    return ColorRange(*(int(g) for g in m.groups()))


def _check_roi(roi, size: ImageSize) -> tuple[int, int, int, int]:
    try:
        x, y, w, h = (int(v) for v in roi)
    except (TypeError, ValueError):
        raise InputError(f"roi: expected x, y, width, height in pixels, got {roi!r}") from None
    if w <= 0 or h <= 0 or x < 0 or y < 0 or x + w > size.width or y + h > size.height:
        raise InputError(f"roi: {x},{y},{w},{h} is not inside the {size} image (x, y, width, height in pixels)")
    return x, y, w, h


def pick_color(image: np.ndarray, roi: Sequence[int], *, margin_hue: int = 5, margin_sv: int = 30) -> ColorRange:
    """The HSV box that holds a sample region of an object, for :func:`parse_color` later.

    Hue is taken around its circular median (so a red sample across 0 gives a wrapping
    range); the box spans the 5th to 95th percentiles of each channel, widened by the
    margins.

    Parameters
    ----------
    image : (H, W, 3) uint8 ndarray
        BGR image.
    roi : (4,) sequence of int
        ``x, y, width, height`` of the sample region, pixels; inside the image.
    margin_hue, margin_sv : int
        Widening of the hue (0..179 units) and of saturation and value (0..255).

    Returns
    -------
    ColorRange

    Raises
    ------
    InputError
        If the image is not colour or the region is not inside it.
    """
    img = check_color_image(image, "image")
    x, y, w, h = _check_roi(roi, ImageSize.of(img))
    hsv = cv2.cvtColor(np.ascontiguousarray(img[y : y + h, x : x + w]), cv2.COLOR_BGR2HSV).reshape(-1, 3)
    hue = hsv[:, 0].astype(np.float64)
    angle = hue * 2 * np.pi / H_MAX
    centre = math.atan2(float(np.sin(angle).mean()), float(np.cos(angle).mean())) * H_MAX / (2 * np.pi)
    offset = (hue - centre + H_MAX / 2) % H_MAX - H_MAX / 2
    lo_off, hi_off = np.percentile(offset, [5, 95])
    spread = hi_off - lo_off + 2 * margin_hue
    if spread >= H_MAX - 1:
        h_lo, h_hi = 0, H_MAX - 1
    else:
        h_lo = math.floor(centre + lo_off - margin_hue) % H_MAX
        h_hi = math.ceil(centre + hi_off + margin_hue) % H_MAX
    s_lo, s_hi = np.percentile(hsv[:, 1], [5, 95])
    v_lo, v_hi = np.percentile(hsv[:, 2], [5, 95])
    def clip(v: float) -> int:
        return int(min(255, max(0, round(v))))

    return ColorRange(h_lo, h_hi, clip(s_lo - margin_sv), clip(s_hi + margin_sv), clip(v_lo - margin_sv),
                      clip(v_hi + margin_sv))


def check_color_image(image: np.ndarray, name: str) -> np.ndarray:
    if not isinstance(image, np.ndarray) or image.size == 0:
        raise InputError(f"{name}: expected an image array, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise InputError(f"{name}: expected an 8-bit image, got {image.dtype}")
    if image.ndim != 3 or image.shape[2] != 3:
        raise InputError(f"{name}: colour tracking needs a colour (BGR) image, got shape {image.shape}")
    return image
