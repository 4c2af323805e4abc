"""Render options of the synthetic world: noise, blur, lighting, background, supersampling.
"""

from __future__ import annotations

import enum
import math
from dataclasses import asdict, dataclass
from typing import Any, TypeVar

from epipolar.core.checks import check_int
from epipolar.core.errors import InputError

__all__ = [
    "Background", "check_number", "check_type", "RenderOptions", "STEREO_TRUTH_FORMAT", "TRUTH_FORMAT",
]


TRUTH_FORMAT = "epipolar.synth-truth/1"

STEREO_TRUTH_FORMAT = "epipolar.synth-stereo-truth/1"


class Background(enum.StrEnum):
    """What the camera sees around the board sheet."""

    FLAT = "flat"
    TEXTURE = "texture"


def check_number(value: Any, name: str, *, low: float | None = None, high: float | None = None,
                  low_open: bool = False, high_open: bool = False) -> float:
    """``value`` as a finite float within the bounds, or an InputError naming ``name``."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = math.nan
    too_low = low is not None and (number <= low if low_open else number < low)
    too_high = high is not None and (number >= high if high_open else number > high)
    if isinstance(value, bool) or not math.isfinite(number) or too_low or too_high:
        lo = "" if low is None else ("(" if low_open else "[") + f"{low:g}"
        hi = "" if high is None else f"{high:g}" + (")" if high_open else "]")
        expected = f"a number in {lo}, {hi}" if low is not None and high is not None else (
            f"a number {'>' if low_open else '>='} {low:g}" if low is not None else "a finite number")
        raise InputError(f"{name}: expected {expected}, got {value!r}")
    return number


_T = TypeVar("_T")


def check_type(value: object, expected: type[_T], name: str) -> _T:
    if not isinstance(value, expected):
        raise InputError(f"{name}: expected a {expected.__name__}, got {type(value).__name__}")
    return value


@dataclass(frozen=True, kw_only=True)
class RenderOptions:
    """How a synthetic view is rendered.

    Attributes
    ----------
    supersample : int
        Samples per pixel along each axis (box-filter anti-aliasing); 4 means 16 per pixel.
    blur_sigma_px : float
        Gaussian blur applied to the anti-aliased image, standard deviation in pixels.
    noise_sigma : float
        Gaussian noise added last, standard deviation in grey levels (0..255).
    black_level, white_level : float
        Grey levels of reflectance 0 (ink) and 1 (paper).
    lighting_gradient : float
        Fractional brightness change across the image, in a random direction
        (0.3: one side 30 % brighter than the other).
    vignetting : float
        Fractional darkening at the image corner farthest from the principal point,
        growing with the square of the distance from it.
    background : Background or str
        ``"flat"`` (uniform grey) or ``"texture"`` (seeded random texture).
    background_reflectance : float
        Mean reflectance of the background, 0..1.
    adaptive : bool
        Supersample only near edges (exact for every feature wider than about a pixel).
    """

    supersample: int = 4
    blur_sigma_px: float = 0.0
    noise_sigma: float = 0.0
    black_level: float = 25.0
    white_level: float = 225.0
    lighting_gradient: float = 0.0
    vignetting: float = 0.0
    background: Background = Background.TEXTURE
    background_reflectance: float = 0.45
    adaptive: bool = True

    def __post_init__(self) -> None:
        s = self.supersample
        object.__setattr__(self, "supersample", check_int(s, "RenderOptions.supersample", low=1, high=16))
        for name, low, high, high_open in (
            ("blur_sigma_px", 0.0, 50.0, False), ("noise_sigma", 0.0, 255.0, False),
            ("black_level", 0.0, 255.0, False), ("white_level", 0.0, 255.0, False),
            ("lighting_gradient", 0.0, 1.0, False), ("vignetting", 0.0, 1.0, True),
            ("background_reflectance", 0.0, 1.0, False),
        ):
            value = check_number(getattr(self, name), f"RenderOptions.{name}", low=low, high=high,
                                  high_open=high_open)
            object.__setattr__(self, name, value)
        if self.white_level <= self.black_level:
            raise InputError(
                f"RenderOptions.white_level: must be above black_level ({self.black_level:g}), "
                f"got {self.white_level:g}"
            )
        try:
            object.__setattr__(self, "background", Background(str(self.background).lower()))
        except ValueError:
            raise InputError(
                f"RenderOptions.background: expected one of {', '.join(b.value for b in Background)}, "
                f"got {self.background!r}"
            ) from None
        object.__setattr__(self, "adaptive", bool(self.adaptive))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["background"] = self.background.value
        return d
