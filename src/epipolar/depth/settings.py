"""What a depth job asks for, built once: the matcher's options and the range to search.

``epipolar depth``, ``epipolar batch depth`` and ``epipolar run`` take the same knobs (a preset,
then single settings of the matcher, a working range in metres or a search range in pixels);
:meth:`DepthSettings.from_knobs` turns them, given as keywords, into one value, and
:meth:`DepthSettings.engine` wires it to a rig: the range the job searches (the user's, the
data set's own, else the scene's, :func:`~epipolar.depth.search_range.choose_range`) and the
depth engine that searches it. The command line only parses the knobs and prints.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any

from epipolar.calibration.setups import RigLike, stereo_setup
from epipolar.core.errors import InputError
from epipolar.depth.disparity import DisparityOptions, Preset
from epipolar.depth.search_range import RangeChoice, choose_range
from epipolar.depth.stereo_depth import StereoDepth

__all__ = ["DEFAULT_RANGE_M", "DepthSettings", "MATCHER_KNOBS", "parse_disparities", "parse_speckle"]

#: Where a job without a range looks for the scene's, metres (a coarse pass within it).
DEFAULT_RANGE_M = (0.5, 20.0)

#: The single settings of the matcher that a job may override after its preset (DisparityOptions fields).
MATCHER_KNOBS = ("matcher", "mode", "block_size", "uniqueness_ratio", "p1", "p2", "lr_check", "disp12_max_diff",
                 "pre_filter_cap", "texture_threshold", "refine_iterations", "fill", "wls")

_DISPARITIES = re.compile(r"^\s*(-?\d+)\s*\.\.\s*(-?\d+)\s*$")
_SPECKLE = re.compile(r"^\s*(\d+)\s*/\s*(\d+)\s*$")


def parse_disparities(text: str) -> tuple[int, int]:
    """``"0..64"`` -> ``(0, 64)``: a search range in pixels, lowest and highest disparity.

    Raises
    ------
    InputError
        Not two whole numbers ``MIN..MAX``, or ``MAX`` not above ``MIN``.
    """
    m = _DISPARITIES.match(str(text))
    if m is None:
        raise InputError(f"{text!r}: expected MIN..MAX pixels, e.g. 0..64")
    lo, hi = int(m.group(1)), int(m.group(2))
    if hi <= lo:
        raise InputError(f"{text!r}: MAX must exceed MIN")
    return lo, hi


def parse_speckle(text: str) -> tuple[int, int]:
    """``"100/2"`` -> ``(100, 2)``: the speckle filter's window (pixels) and range (disparity pixels).

    Raises
    ------
    InputError
        Not two whole numbers ``WINDOW/RANGE``.
    """
    m = _SPECKLE.match(str(text))
    if m is None:
        raise InputError(f"{text!r}: expected WINDOW/RANGE, e.g. 100/2")
    return int(m.group(1)), int(m.group(2))


@dataclass(frozen=True, kw_only=True)
class DepthSettings:
    """The matcher's options and the range a depth job searches.

    Attributes
    ----------
    disparity : DisparityOptions
        With the user's search range when ``pixels``.
    near_m, far_m : float or None
        The user's working range, metres; None without one.
    pixels : bool
        ``disparity`` holds the user's search range in pixels.
    default_m : (float, float)
        Without either, the range within which a coarse pass finds the scene's.
    """

    disparity: DisparityOptions = field(default_factory=DisparityOptions.preset)
    near_m: float | None = None
    far_m: float | None = None
    pixels: bool = False
    default_m: tuple[float, float] = DEFAULT_RANGE_M

    def __post_init__(self) -> None:
        if not isinstance(self.disparity, DisparityOptions):
            raise InputError(f"disparity: expected DisparityOptions, got {type(self.disparity).__name__}")
        if (self.near_m is None) != (self.far_m is None):
            raise InputError("working range: give both near_m and far_m, or neither")
        if self.near_m is not None and self.pixels:
            raise InputError("give a working range (metres) or a disparity search range (pixels), not both")

    @classmethod
    def from_knobs(cls, *, preset: Preset | str = Preset.BALANCED, range_m: tuple[float, float] | None = None,
                   disparities_px: tuple[int, int] | None = None, speckle: tuple[int, int] | None = None,
                   default_m: tuple[float, float] = DEFAULT_RANGE_M, **knobs: Any) -> DepthSettings:
        """The settings from a preset and single knobs (None: the preset's), as the commands take them.

        Parameters
        ----------
        preset : {"fast", "balanced", "quality"}
        range_m : (float, float), optional
            Working range, metres.
        disparities_px : (int, int), optional
            Search range in pixels instead, lowest and highest disparity (the matcher's width
            is rounded up to a multiple of 16).
        speckle : (int, int), optional
            The speckle filter's window and range (``0, 0``: off).
        default_m : (float, float)
        **knobs
            Any of :data:`MATCHER_KNOBS`; None leaves the preset's.

        Raises
        ------
        InputError
            An unknown knob, both ranges, or a value :class:`DisparityOptions` refuses.

        Examples
        --------
        >>> DepthSettings.from_knobs(preset="fast", range_m=(1.0, 10.0)).near_m
        1.0
        """
        unknown = sorted(set(knobs) - set(MATCHER_KNOBS))
        if unknown:
            raise InputError(f"unknown matcher settings: {', '.join(unknown)}; expected some of "
                             f"{', '.join(MATCHER_KNOBS)}")
        overrides = {k: v for k, v in knobs.items() if v is not None}
        if speckle is not None:
            overrides.update(speckle_window=int(speckle[0]), speckle_range=int(speckle[1]))
        options = DisparityOptions.preset(preset, **overrides)
        if disparities_px is not None:
            if range_m is not None:
                raise InputError("give a working range (metres) or a disparity search range (pixels), not both")
            lo, hi = (int(v) for v in disparities_px)
            if hi <= lo:
                raise InputError(f"disparities: the highest ({hi} px) must exceed the lowest ({lo} px)")
            return cls(disparity=options.with_range(lo, int(math.ceil((hi - lo) / 16) * 16)), pixels=True,
                       default_m=default_m)
        near_m, far_m = (None, None) if range_m is None else (float(range_m[0]), float(range_m[1]))
        return cls(disparity=options, near_m=near_m, far_m=far_m, default_m=default_m)

    def choose_range(self, rig: RigLike) -> RangeChoice:
        """Where this job searches with this rig (see :func:`~epipolar.depth.search_range.choose_range`)."""
        rect = stereo_setup(rig).require_metric()
        return choose_range(rect, self.disparity, near_m=self.near_m, far_m=self.far_m, pixels=self.pixels,
                            default_m=self.default_m)

    def engine(self, rig: RigLike) -> tuple[StereoDepth, RangeChoice]:
        """The depth engine for this rig and the range it searches (and why: ``choice.source``).

        Raises
        ------
        InputError
            A rig without metric depth or without parallax, or a range its images cannot hold.
        """
        setup = stereo_setup(rig)
        choice = self.choose_range(setup)
        near_m, far_m = choice.engine_range()
        return StereoDepth(setup, options=choice.options, near_m=near_m, far_m=far_m, auto_range=choice.auto), choice
