"""Option blocks that several commands share, one decorator each, and the values they build.

A block is declared once here; the commands that take it (``depth``, ``batch depth`` and ``run``
the matcher's knobs, ``track`` and ``batch track`` the tracker's) apply its decorator and hand
the parsed values to the one builder of the library's options object.
"""

from __future__ import annotations

import fnmatch
import os
from collections.abc import Callable, Iterable, Sequence
from typing import TYPE_CHECKING, Any, TypeVar

import click

from epipolar.calibration.uncertainty_types import UseRegion
from epipolar.cli._common import LENGTH, RANGE, ParsedType
from epipolar.cli._vocabulary import QUIET
from epipolar.core.camera import LensModel
from epipolar.core.errors import InputError
from epipolar.depth.disparity import LRCheck, Matcher, Preset, SgbmMode
from epipolar.depth.settings import DEFAULT_RANGE_M, MATCHER_KNOBS, DepthSettings, parse_disparities, parse_speckle
from epipolar.tracking.color import COLORS, parse_color

__all__ = [
    "F", "COLOR", "DISPARITIES", "SPECKLE", "TRACK_KNOBS", "USE_REGION", "apply", "calibration_run_options",
    "depth_settings", "disparity_options", "exclude_option", "excluded_views", "grading_options", "matcher_knobs",
    "rms_options",
    "pair_image_options", "range_options", "track_options", "tracker_options",
]

if TYPE_CHECKING:
    from epipolar.tracking.tracker import TrackOptions

F = TypeVar("F", bound=Callable[..., Any])

DISPARITIES = ParsedType("MIN..MAX", parse_disparities)
#: ``--use-region X0,Y0,X1,Y1``: the part of the image a camera will be used in.
USE_REGION = ParsedType("X0,Y0,X1,Y1", UseRegion.parse)
COLOR = ParsedType("NAME|H-H,S-S,V-V", parse_color)
SPECKLE = ParsedType("WINDOW/RANGE", parse_speckle)


def apply(*decorators: Callable[[F], F]) -> Callable[[F], F]:
    """One decorator of several, applied as if written one above the other (the first on top)."""
    def decorate(f: F) -> F:
        for d in reversed(decorators):
            f = d(f)
        return f

    return decorate


def disparity_options(*, preset: str = Preset.BALANCED.value) -> Callable[[F], F]:
    """The matcher's knobs: ``--preset`` (default ``preset``), then single settings over it."""
    return apply(
        click.option("--preset", type=click.Choice([p.value for p in Preset]), default=preset, show_default=True,
                     help="Matcher settings; the options below override single knobs."),
        click.option("--matcher", type=click.Choice([m.value for m in Matcher]), default=None,
                     help="sgbm (default), bm, or mccnn: a learned matching cost (MC-CNN, weights shipped with "
                          "epipolar) with semi-global matching, tens of times SGBM's time; docs/learned-depth.md "
                          "says where it beats SGBM and which scenes its weights have seen."),
        click.option("--mode", type=click.Choice([m.value for m in SgbmMode]), default=None, help="SGBM path mode."),
        click.option("--block", "block_size", type=click.IntRange(1, 255), default=None,
                     help="Matching window, odd, pixels."),
        click.option("--uniqueness", "uniqueness_ratio", type=click.IntRange(0, 100), default=None,
                     help="Percent by which the best match must beat the second."),
        click.option("--speckle", "speckle", type=SPECKLE, default=None,
                     help="Speckle filter: regions under WINDOW pixels varying by more than RANGE px are removed "
                          "(0/0: off)."),
        click.option("--p1", type=click.IntRange(0), default=None, help="SGBM smoothness penalty for 1 px steps."),
        click.option("--p2", type=click.IntRange(0), default=None, help="SGBM smoothness penalty for larger steps."),
        click.option("--disp12", "disp12_max_diff", type=click.IntRange(-1), default=None,
                     help="Tolerance of SGBM's own left-right check, pixels (-1: off)."),
        click.option("--prefilter-cap", "pre_filter_cap", type=click.IntRange(1, 63), default=None,
                     help="Clip of the matchers' x-derivative pre-filter."),
        click.option("--texture", "texture_threshold", type=click.IntRange(0), default=None,
                     help="BM only: minimum texture in the window."),
        click.option("--lr-check", type=click.Choice([c.value for c in LRCheck]), default=None,
                     help="Left-right consistency: internal (SGBM's own), full (a right-to-left run), off."),
        click.option("--refine", "refine_iterations", type=click.IntRange(0, 10), default=None,
                     help="Sub-pixel refinement steps (0: off)."),
        click.option("--fill/--no-fill", default=None, help="Fill holes in disparity.pfm (never in depth or the cloud)."),
        click.option("--wls", is_flag=True, default=None, help="WLS filter (cv2.ximgproc); writes confidence.png."),
    )


def range_options() -> Callable[[F], F]:
    """Where depth searches: ``--range`` in metres or ``--disparities`` in pixels (default: the rig's or the scene's)."""
    lo, hi = DEFAULT_RANGE_M
    return apply(
        click.option("--range", "depth_range", type=RANGE, default=None,
                     help="Working range, e.g. 1m..10m: sets the disparity search range from the rig.  [default: the "
                          "data set's own range for an imported rig, else the scene's, found by a coarse pass within "
                          f"{lo:g}m..{hi:g}m]"),
        click.option("--disparities", "disparities", type=DISPARITIES, default=None,
                     help="Disparity search range in pixels instead of --range (needed for a rig without metric Q)."),
    )


def matcher_knobs(kwargs: dict[str, Any]) -> dict[str, Any]:
    """Take the matcher's knobs of :func:`disparity_options` out of a command's keyword arguments."""
    knobs = {name: kwargs.pop(name) for name in MATCHER_KNOBS}
    knobs["preset"] = kwargs.pop("preset")
    knobs["speckle"] = kwargs.pop("speckle")
    return knobs


def depth_settings(kwargs: dict[str, Any]) -> DepthSettings:
    """The :class:`DepthSettings` of :func:`disparity_options` and :func:`range_options`, taken out of ``kwargs``.

    Raises
    ------
    click.UsageError
        Both ``--range`` and ``--disparities``.
    """
    knobs = matcher_knobs(kwargs)
    depth_range, disparities = kwargs.pop("depth_range"), kwargs.pop("disparities")
    if depth_range is not None and disparities is not None:
        raise click.UsageError("give --range (metres) or --disparities (pixels), not both")
    return DepthSettings.from_knobs(range_m=depth_range, disparities_px=disparities, **knobs)


def pair_image_options() -> Callable[[F], F]:
    """How depth treats the images of a pair: the cloud's voxel, colour or grey, already rectified."""
    return apply(
        click.option("--voxel", "voxel_m", type=LENGTH, default=None, help="Voxel size for cloud.ply, e.g. 1cm."),
        click.option("--color/--grey", "color", default=True, show_default=True, help="Match in colour or in grey."),
        click.option("--rectified", is_flag=True,
                     help="The images are already rectified for this rig (never needed for an imported data set)."),
    )


def track_options() -> Callable[[F], F]:
    """The tracked object and the filter: colour or HSV range, dense measurement, the gate, the filter's noise."""
    return apply(
        click.option("--color", "color", type=COLOR, default=None,
                     help=f"The object's colour: {', '.join(COLORS)} (default red), or an HSV range as --hsv."),
        click.option("--hsv", "hsv", type=COLOR, default=None,
                     help="HSV range H-H,S-S,V-V in OpenCV units (hue 0..179; 170-10 wraps through red). "
                          "'epipolar track-pick' measures one."),
        click.option("--dense", is_flag=True,
                     help="Also measure the object by dense disparity (rectify + SGBM) and report min, max, mean X, "
                          "Y, Z over its pixels (slower)."),
        click.option("--range", "range_m", type=RANGE, default="50cm..10m", show_default=True,
                     help="Working range for --dense."),
        click.option("--gate", "gate_px", type=click.FloatRange(0, None, min_open=True), default=2.0,
                     show_default=True,
                     help="Epipolar gate, pixels (raised to 4 sigma of the centroids when those are larger)."),
        click.option("--accel", "accel", type=click.FloatRange(0, None, min_open=True), default=6.0,
                     show_default=True,
                     help="Kalman filter acceleration noise, m/s^2 (how quickly the object may change speed)."),
        click.option("--max-gap", "max_gap_s", type=click.FloatRange(0, None, min_open=True), default=0.5,
                     show_default=True, help="After a loss longer than this (seconds) the filter starts afresh."),
        click.option("--min-area", "min_area", type=click.IntRange(1, None), default=6, show_default=True,
                     help="Smallest blob, pixels."),
        click.option("--no-filter", is_flag=True, help="Report the raw triangulated positions (no Kalman filter)."),
    )


#: The keyword arguments :func:`track_options` adds.
TRACK_KNOBS = ("color", "hsv", "dense", "range_m", "gate_px", "accel", "max_gap_s", "min_area", "no_filter")


def tracker_options(kwargs: dict[str, Any]) -> TrackOptions:
    """The tracker's :class:`TrackOptions` of :func:`track_options`, taken out of ``kwargs``.

    Raises
    ------
    click.UsageError
        Both ``--color`` and ``--hsv``.
    """
    from epipolar.tracking.tracker import TrackOptions

    k = {name: kwargs.pop(name) for name in TRACK_KNOBS}
    if k["color"] is not None and k["hsv"] is not None:
        raise click.UsageError("give --color or --hsv, not both")
    return TrackOptions(color=k["hsv"] or k["color"] or COLORS["red"], gate_px=k["gate_px"],
                        accel_sigma_m_s2=k["accel"], max_gap_s=k["max_gap_s"], min_area_px=k["min_area"],
                        filter=not k["no_filter"], dense=k["dense"], near_m=k["range_m"][0],
                        far_m=min(k["range_m"][1], 1e3))


def rms_options(*, usable_note: str = "") -> Callable[[F], F]:
    """The RMS thresholds of a calibration's verdict: ``--rms-good``, ``--rms-usable``."""
    return apply(
        click.option("--rms-good", type=click.FloatRange(min=0, min_open=True), default=0.5, show_default=True,
                     help="RMS (px) below which a fit counts as good."),
        click.option("--rms-usable", type=click.FloatRange(min=0, min_open=True), default=1.0, show_default=True,
                     help=f"RMS (px) below which a fit counts as usable{usable_note}."),
    )


def grading_options() -> Callable[[F], F]:
    """Where the verdict judges the projection: ``--use-region`` (the part of the image in use) and ``--distance``
    (the working distance); the same in every calibrating command (``calibration.grading``)."""
    return apply(
        click.option("--use-region", "use_region", type=USE_REGION, default=None,
                     help="The part of the image you will use, X0,Y0,X1,Y1 in pixels (top-left and bottom-right "
                          "pixels, e.g. 160,120,1119,839): the verdict judges the projection uncertainty there, its "
                          "corners included (default: the whole image)."),
        click.option("--distance", "distance_m", type=LENGTH, default=None,
                     help="The working distance, e.g. 2m: the verdict judges the projection uncertainty of points at "
                          "this distance (default: at infinity)."),
    )


def calibration_run_options(*, what: str) -> Callable[[F], F]:
    """What every calibration command takes besides its model: the exit code on a poor verdict, ``--json``,
    the detection workers and cache, the HTML report of ``what``, ``-q``."""
    return apply(
        click.option("--fail-on", type=click.Choice(["poor", "usable"]), default=None,
                     help="Exit with code 3 when the verdict is this bad or worse (for scripts)."),
        click.option("--json", "as_json", is_flag=True, help="Print a machine-readable summary instead of the tables."),
        click.option("--workers", type=click.IntRange(min=1), default=None,
                     help="Processes for detection (default: all cores)."),
        click.option("--no-cache", is_flag=True, help="Do not read or write the detection caches beside the output."),
        click.option("--report", "report_path", type=click.Path(dir_okay=False), default=None,
                     help=f"Also write an HTML report (one self-contained file) of the {what}."),
        QUIET,
    )


def lens_model_option(*, help: str) -> Callable[[F], F]:
    """``--model NAME|auto``: the lens model fitted, or ``auto`` for the richest of the pinhole models that the
    views determine (``help`` says it for this command)."""
    return click.option("--model", type=click.Choice([m.value for m in LensModel] + ["auto"]), default="standard",
                        show_default=True, help=help)


def fisheye_terms_option(*, auto: str) -> Callable[[F], F]:
    """``--fisheye-terms N|auto``: the Kannala-Brandt terms fitted with ``--model fisheye``; ``auto`` says
    what ``auto`` chooses in this command."""
    return click.option(
        "--fisheye-terms", "fisheye_terms", type=click.Choice(["1", "2", "3", "4", "auto"]), default="4",
        show_default=True,
        help="With --model fisheye: the Kannala-Brandt terms fitted (k1..kN), the rest held at 0; fewer extrapolate "
             f"more tamely towards a lens's rim (the verdict says when the views call for it). auto: {auto}")


def fisheye_terms_of(text: str, model: str) -> tuple[int, bool]:
    """``--fisheye-terms``' value as (the terms to fit, whether auto chooses them); refused without a fisheye."""
    if text != "4" and model != "fisheye":
        raise click.UsageError("--fisheye-terms goes with --model fisheye")
    return (4, True) if text == "auto" else (int(text), False)


def exclude_option(*, what: str = "view") -> Callable[[F], F]:
    """``--exclude VIEW`` (repeatable): a view (``what``) left out by its number or its file name."""
    return click.option(
        "--exclude", "exclude", multiple=True, metavar=what.upper(),
        help=f"Leave this {what} out: its number as the summary and the report list them (from 0) or a file name "
             "(a glob like 'left0*.jpg' works); repeat for more. It is listed, not used.")


def excluded_views(names: Sequence[str], specs: Iterable[str], *, what: str = "image",
                   also: Sequence[str] | None = None) -> dict[int, str]:
    """The indices into ``names`` that ``--exclude`` specs name, each with the spec that named it.

    A spec is a number (an index, from 0), a file name or path, or a glob over file names;
    ``also``: a second name for each index (a pair's right image), matched the same way.

    Raises
    ------
    InputError
        A spec that names none of them (the message shows how they are named).
    """
    out: dict[int, str] = {}
    lists = [list(names)] + ([list(also)] if also is not None else [])
    for spec in specs:
        s = str(spec).strip()
        if s.isdigit():
            k = int(s)
            if not 0 <= k < len(names):
                raise InputError(f"--exclude {s}: there are {len(names)} {what}s, numbered 0 to {len(names) - 1}")
            out.setdefault(k, s)
            continue
        hit = sorted({k for group in lists for k, n in enumerate(group)
                      if s in (str(n), os.path.basename(str(n))) or os.path.abspath(s) == os.path.abspath(str(n))
                      or fnmatch.fnmatchcase(os.path.basename(str(n)), s)})
        if not hit:
            bases = [os.path.basename(str(n)) for n in names]
            example = ", ".join(bases[:3]) + (" …" if len(bases) > 3 else "")
            raise InputError(f"--exclude {s}: no {what} of that name among the {len(names)} given ({example})")
        for k in hit:
            out.setdefault(k, s)
    return out
