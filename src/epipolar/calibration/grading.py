"""One grading rule for a camera, a stereo rig and a camera array, written once.

A grade is the worst severity among its reasons, and every reason carries the figure it
rests on. Three kinds of finding make it, for every kind of result:

- **the projection over the use region** (the whole image unless ``--use-region`` crops it,
  at the working distance where one is given): the share of the region the lens model maps
  no ray to, the median and 95th percentile of the projection uncertainty, the worst of it
  (the region's four exact corners included) against the centre, and corners no board
  reached (:func:`judge_region`, from the :class:`~epipolar.calibration.uncertainty_types.UncertaintyMap`
  computed once);
- **the information floors**: distinct board poses, parallax and baseline, the spread of
  the poses (made where the figures are, in the camera, rig and array judges);
- **the residuals and the held-out error** (the same judges), and a lens model richer than
  the views determine (:func:`judge_richness`).

A rig is graded by its own figures and by each of its cameras graded alone by the camera
rule (its mono calibration, and the camera as the rig solve left it): never better than
either. An array is graded by its own figures, its pairs', and each camera graded alone:
never better than its worst camera or pair. Reasons come ordered, the ones that set the
grade first; a finding that lowers the grade is never shown as a note.

:func:`grade_calibration` is the public entry point: it grades (or re-grades, for another
use region or working distance) any calibration result and returns it with its verdict,
reasons and uncertainty maps replaced.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, overload

import cv2
import numpy as np

from epipolar.calibration.array_types import ArrayCalibration
from epipolar.calibration.stereo_types import StereoCalibration
from epipolar.calibration.types import MonoCalibration, SimplerModel, VerdictThresholds
from epipolar.calibration.uncertainty import uncertainty_map
from epipolar.calibration.uncertainty_types import CORNER_NAMES, UncertaintyMap, UseRegion, checked_use
from epipolar.core.camera import CameraModel, ImageCircle, ImageSize
from epipolar.core.errors import InputError
from epipolar.core.quality import Reason, Severity, Verdict, verdict_of

__all__ = [
    "GradeOptions", "REGION_CODES", "corner_figures", "grade_array", "grade_calibration", "grade_camera", "grade_rig",
    "judge_region", "judge_richness", "order_reasons", "prefixed", "uncovered_corners",
]

#: Reason codes the use region decides (recomputed when a calibration is graded for another region).
REGION_CODES = frozenset({"corners-uncovered", "projection-uncertain", "outside-field", "model-too-rich", "image-circle",
                          "ok"})

_ORDER = {Severity.PROBLEM: 0, Severity.WARNING: 1, Severity.INFO: 2}


@dataclass(frozen=True, kw_only=True)
class GradeOptions:
    """Where and how a calibration is graded.

    Attributes
    ----------
    use_region : UseRegion or None
        The part of the image the camera will be used in; None: the whole image.
    distance_m : float or None
        The working distance the projection uncertainty is taken at, metres; None: at infinity.
    thresholds : VerdictThresholds
    """

    use_region: UseRegion | None = None
    distance_m: float | None = None
    thresholds: VerdictThresholds = field(default_factory=VerdictThresholds)

    def __post_init__(self) -> None:
        object.__setattr__(self, "distance_m", checked_use(self.use_region, self.distance_m))

    def region(self, size: ImageSize) -> UseRegion:
        return UseRegion.whole(size) if self.use_region is None else self.use_region.check_inside(size)


def order_reasons(reasons: Sequence[Reason]) -> tuple[Reason, ...]:
    """The reasons with the ones that set the grade first: problems, then warnings, then notes (stable)."""
    return tuple(sorted(reasons, key=lambda r: _ORDER[r.severity]))


def prefixed(reasons: Sequence[Reason], code: str, words: str, *, notes: bool = False) -> list[Reason]:
    """A part's reasons (a rig's camera, an array's camera) as the whole's: ``<code>-<reason code>``,
    ``"<words>: <message>"``, at their own severity; notes only when ``notes``."""
    return [Reason(f"{code}-{r.code}", r.severity, f"{words}: {r.message}") for r in reasons
            if notes or r.severity is not Severity.INFO]


# --- the projection over the use region -------------------------------------------------------
def uncovered_corners(points_px: np.ndarray, region: UseRegion, th: VerdictThresholds,
                      circle: ImageCircle | None = None) -> list[str]:
    """The corners of ``region`` the model is extrapolated to: no board corner in its corner zone
    (``corner_region`` of the region's width and height), and the corner pixel itself outside the
    convex hull of the board corners (inside it, the model interpolates between views, and the
    projection uncertainty there says all there is to say). With the lens's image ``circle``, a
    corner in the dark stands for the rim point nearest it: the farthest a board can be seen there."""
    pts = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
    corners = region.corners_px if circle is None else circle.nearest_inside(region.corners_px)
    c = th.corner_region
    w, h = region.x1 - region.x0, region.y1 - region.y0
    hull = cv2.convexHull(pts.astype(np.float32)) if len(pts) >= 3 else None
    empty = []
    for name, corner, (rx, ry) in zip(CORNER_NAMES, corners, ((0, 0), (1, 0), (0, 1), (1, 1))):
        inx = pts[:, 0] < region.x0 + c * w if rx == 0 else pts[:, 0] > region.x1 - c * w
        iny = pts[:, 1] < region.y0 + c * h if ry == 0 else pts[:, 1] > region.y1 - c * h
        inside = (pts[:, 0] >= region.x0 - 0.5) & (pts[:, 0] <= region.x1 + 0.5) & (pts[:, 1] >= region.y0 - 0.5) \
            & (pts[:, 1] <= region.y1 + 0.5)
        if np.any(inx & iny & inside):
            continue
        if hull is not None and cv2.pointPolygonTest(hull, (float(corner[0]), float(corner[1])), False) >= 0:
            continue
        empty.append(name)
    return empty


def corner_figures(umap: UncertaintyMap, th: VerdictThresholds) -> dict[str, float]:
    """The uncertainty at each exact corner of the map's region; where the model maps no ray to a corner,
    the worst of the map's cells in that corner zone (NaN when none has a ray either)."""
    region = umap.graded_region
    x, y = umap.cell_centres_px()
    c = th.corner_region
    w, h = region.x1 - region.x0, region.y1 - region.y0
    out = {}
    for k, (name, (rx, ry)) in enumerate(zip(CORNER_NAMES, ((0, 0), (1, 0), (0, 1), (1, 1)))):
        value = float(umap.corner_sigma_px[k])
        if not math.isfinite(value):
            cols = (x >= region.x0) & (x <= region.x1) & ((x < region.x0 + c * w) if rx == 0 else (x > region.x1 - c * w))
            rows = (y >= region.y0) & (y <= region.y1) & ((y < region.y0 + c * h) if ry == 0 else (y > region.y1 - c * h))
            cell = umap.sigma_px[np.ix_(rows, cols)]
            value = float(np.nanmax(cell)) if np.any(np.isfinite(cell)) else math.nan
        out[name] = value
    return out


def _share(fraction: float) -> str:
    return f"{100 * fraction:.1f} %" if fraction >= 0.001 else "less than 0.1 %"


def _of_region(umap: UncertaintyMap) -> str:
    where = "" if umap.region is None else f" of the use region {umap.region.text()}"
    at = "" if umap.distance_m is None else f" at {umap.distance_m:g} m"
    return where + at


def _names(names: Sequence[str]) -> str:
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


def judge_region(umap: UncertaintyMap | None, points_px: np.ndarray | None, th: VerdictThresholds, *,
                 size: ImageSize, region: UseRegion | None = None, simpler: str = "a simpler model") -> list[Reason]:
    """The findings of the projection over the use region: the camera rule's first part.

    Parameters
    ----------
    umap : UncertaintyMap or None
        The map (and its figures) over the region; None when the camera carries no covariance:
        then only the corners no board reached are judged.
    points_px : (N, 2) ndarray or None
        The board corners the calibration used (None: coverage unknown, not judged).
    th : VerdictThresholds
    size : ImageSize
    region : UseRegion, optional
        Without a map, the region the coverage is judged over (default: the whole image).
    simpler : str
        How the ``outside-field`` finding says to ask for a simpler model of the camera's kind.

    Returns
    -------
    list of Reason
        ``outside-field`` (a warning; a problem beyond ``outside_poor_fraction`` of the region),
        ``projection-uncertain`` (a problem when the median exceeds ``projection_poor_px`` or the
        95th percentile ``projection_p95_poor_px``; a warning for a corner, or another worst
        place, above ``projection_warn_px`` and ``projection_corner_ratio`` times the centre),
        ``corners-uncovered`` (a warning, with the figure there when there is a map).
    """
    use = umap.graded_region if umap is not None else (region if region is not None else UseRegion.whole(size))
    circle = umap.image_circle if umap is not None else None
    uncovered = uncovered_corners(points_px, use, th, circle) if points_px is not None and len(points_px) else []
    R: list[Reason] = []
    if umap is None:
        if uncovered:
            R.append(Reason("corners-uncovered", Severity.WARNING,
                            f"no board corners reached the {_names(uncovered)} of the "
                            f"{'image' if use.is_whole(size) else 'use region'}: the distortion there is "
                            "extrapolated; add views with the board near those corners"))
        return R
    on = _of_region(umap)
    of = "of the image" if circle is None else "of the lens's image circle"
    if circle is not None and umap.dark_fraction > 0:
        R.append(Reason("image-circle", Severity.INFO,
                        f"the lens lights a disc ({circle.text()}): {_share(umap.dark_fraction)} of the "
                        f"{'image' if umap.region is None else 'use region'} is dark in every view, where no board "
                        "and no scene is ever seen; the grade judges the model over the disc"))
    if umap.outside_fraction > th.outside_warn_fraction:
        sev = Severity.PROBLEM if umap.outside_fraction > th.outside_poor_fraction else Severity.WARNING
        R.append(Reason("outside-field", sev,
                        f"the lens model is not valid in {_share(umap.outside_fraction)} {of}{on}, in "
                        f"{umap.outside_where or 'its outer part'}: it maps no ray to those pixels (the fitted "
                        f"distortion folds over, or its field ends, before the {'image' if circle is None else 'disc'} does), so "
                        "nothing measured "
                        f"there can be trusted; add views with the board there, use {simpler}, or keep to "
                        "the part of the image the views cover (--use-region)"))
    elif umap.outside_fraction > 0:
        R.append(Reason("outside-field", Severity.INFO,
                        f"the lens model maps no ray to a sliver of {_share(umap.outside_fraction)} {of}{on} "
                        f"({umap.outside_where or 'in its outer part'}): a seam where the fitted distortion's "
                        "numerator and denominator nearly cancel, or where its field ends just inside the image"))
    centre = umap.centre_px
    if umap.median_px > th.projection_poor_px:
        R.append(Reason("projection-uncertain", Severity.PROBLEM,
                        f"the projection is uncertain by {umap.median_px:.2f} px over half of the image{on} (median; "
                        f"{centre:.2f} px at the centre, {umap.worst_px:.2f} px at worst): the views do not "
                        "pin the camera down; add views with the board at varied angles, distances and positions"))
    elif umap.p95_px > th.projection_p95_poor_px:
        R.append(Reason("projection-uncertain", Severity.PROBLEM,
                        f"the projection is uncertain by more than {umap.p95_px:.2f} px over 5 % of the image{on} "
                        f"(95th percentile; {umap.worst_px:.2f} px at worst, at {umap.worst_where}; {centre:.2f} px "
                        f"at the centre; limit {th.projection_p95_poor_px:g} px): nothing measured there can be "
                        "trusted; add views with the board near the image corners and edges, or keep to the part "
                        "of the image the views cover (--use-region)"))
    limit = max(th.projection_warn_px, th.projection_corner_ratio * centre)
    corners = corner_figures(umap, th)
    dark_corner = [False] * 4 if circle is None else list(~circle.contains(use.corners_px))
    if uncovered:

        def place(k: str) -> str:
            dark = dark_corner[CORNER_NAMES.index(k)]
            return f"the rim of the lens's image circle nearest the {k}" if dark else f"the {k}"

        def figure(k: str) -> str:
            exact = math.isfinite(umap.corner_sigma_px[CORNER_NAMES.index(k)])
            dark = dark_corner[CORNER_NAMES.index(k)]
            return (f"{corners[k]:.2f} px at {place(k)}" if exact else
                    f"{corners[k]:.2f} px near {place(k)} (the model maps no ray to the {'rim' if dark else 'corner'} "
                    "itself)")
        known = [figure(k) for k in uncovered if math.isfinite(corners[k])]
        rayless = [place(k) for k in uncovered if not math.isfinite(corners[k])]
        said = " and ".join(part for part in (
            f"the projection there is uncertain by {', '.join(known)}" if known else "",
            f"the model maps no ray to {', '.join(rayless)}" if rayless else "") if part)
        R.append(Reason("corners-uncovered", Severity.WARNING,
                        f"no board corners reached the {_names(uncovered)} of the "
                        f"{'image' if umap.region is None else 'use region'}: {said} ({centre:.2f} px at the "
                        f"centre){' ' + on.strip() if umap.distance_m else ''}, the distortion extrapolated; add views "
                        "with the board near those corners"))
    above = {k: v for k, v in corners.items() if k not in uncovered and math.isfinite(v) and v > limit}
    if umap.median_px > th.projection_poor_px:
        return R  # uncertain everywhere: a corner's figure says nothing more
    if above:
        worst = max(above, key=lambda k: above[k])
        others = [k for k in above if k != worst]
        R.append(Reason("projection-uncertain", Severity.WARNING,
                        f"the projection is uncertain by {above[worst]:.2f} px at the "
                        + (f"rim of the lens's image circle nearest the {worst} corner{on}"
                           if dark_corner[CORNER_NAMES.index(worst)] else f"{worst} corner{on}")
                        + (f" (and above {limit:.2f} px at the {', '.join(others)})" if others else "")
                        + f" ({centre:.2f} px at the centre): add views with the board there"))
    elif not uncovered and umap.worst_px > limit and "corner" not in umap.worst_where:
        R.append(Reason("projection-uncertain", Severity.WARNING,
                        f"the projection is uncertain by {umap.worst_px:.2f} px at {umap.worst_where}{on} "
                        f"({centre:.2f} px at the centre): add views with the board there"))
    return R


def judge_richness(model: str, simpler: SimplerModel, *, rich: UncertaintyMap, simple: UncertaintyMap,
                   rich_holdout_px: float, simple_holdout_px: float | None = None, uncovered: Sequence[str],
                   th: VerdictThresholds) -> list[Reason]:
    """A lens model richer than the views determine (``model-too-rich``, a warning), or nothing.

    The extra terms of ``model`` over the nested simpler one are not determined when they
    buy no better prediction (the simpler model's held-out RMS within ``richer_model_gain``
    of the richer one's) while they cost precision where the camera is used (the richer
    model's worst projection uncertainty over the use region more than
    ``richer_model_factor`` times the simpler one's, or more than ``outside_warn_fraction``
    of the region it maps no ray to where the simpler one maps rays). A coefficient smaller
    than its own standard deviation and correlations near 1 show the trade (the record's
    ``evidence``), but they are no test by themselves: the rational model's k1 trades with k4
    at a correlation of 0.9999 even on views that pin its projection to 0.05 px.

    Parameters
    ----------
    model : str
        The model fitted (``"rational"``).
    simpler : SimplerModel
        The nested simpler model on the same corners.
    rich, simple : UncertaintyMap
        Each model's map over the same use region and distance.
    rich_holdout_px : float
        The richer model's held-out RMS.
    simple_holdout_px : float, optional
        The simpler one's (default: the record's).
    uncovered : sequence of str
        Corners of the use region no board reached.
    th : VerdictThresholds
    """
    held = simpler.holdout_rms_px if simple_holdout_px is None else simple_holdout_px
    if not (math.isfinite(rich_holdout_px) and math.isfinite(held)):
        return []
    if held > rich_holdout_px * (1 + th.richer_model_gain):
        return []
    folds = rich.outside_fraction > th.outside_warn_fraction >= simple.outside_fraction
    costly = folds or (simple.outside_fraction <= th.outside_warn_fraction
                       and rich.worst_px > th.richer_model_factor * simple.worst_px)
    if not costly:
        return []
    of = "of the image" if rich.image_circle is None else "of the lens's image circle"
    cost = (f"it maps no ray to {_share(rich.outside_fraction)} {of} ({rich.outside_where}) and is "
            f"uncertain by {rich.worst_px:.2f} px at {rich.worst_where}" if folds else
            f"it extrapolates to {rich.worst_px:.2f} px at {rich.worst_where}")
    need = (f"; to determine it, add views with the board in the {_names(list(uncovered))} of the image"
            if uncovered else "; to determine it, add views with the board nearer the image corners and edges")
    return [Reason("model-too-rich", Severity.WARNING,
                   f"the {model} model is too rich for these views: its {simpler.terms} not determined by them "
                   f"({simpler.evidence}), so {cost}{_of_region(rich)}, against {simple.worst_px:.2f} px at worst "
                   f"for the {simpler.label} model, which predicts views left out of the fit as well (held-out RMS "
                   f"{held:.3f} px against {rich_holdout_px:.3f} px); use {simpler.how}{need}")]


# --- grading a result -------------------------------------------------------------------------
def _used_points(calib: MonoCalibration) -> np.ndarray | None:
    pts = []
    for v in calib.views:
        if not v.used or v.corners_px is None:
            continue
        c = np.asarray(v.corners_px, dtype=np.float64).reshape(-1, 2)
        pts.append(c if v.inlier is None else c[np.asarray(v.inlier, dtype=bool)])
    return np.concatenate(pts) if pts else None


def _region_map(camera: CameraModel, current: UncertaintyMap | None, options: GradeOptions) -> UncertaintyMap | None:
    """The camera's map over the options' region and distance (``current`` when it already is that one)."""
    if camera.covariance is None:
        return current
    region = options.region(camera.image_size)
    wanted = None if region.is_whole(camera.image_size) else region
    if current is not None and current.region == wanted and current.distance_m == options.distance_m:
        return current
    return uncertainty_map(camera, distance_m=options.distance_m, region=wanted)


def _camera_ok(calib: MonoCalibration, umap: UncertaintyMap | None) -> Reason:
    held = f", held-out {calib.holdout_rms_px:.2f} px" if calib.holdout_rms_px else ""
    text = f"RMS {calib.rms_px:.2f} px{held} over {calib.n_used} views covering {100 * calib.coverage:.0f} % of the image"
    if umap is not None and math.isfinite(umap.worst_px):
        where = "image" if umap.region is None else "use region"
        at = "" if umap.distance_m is None else f" at {umap.distance_m:g} m"
        text += (f"; the projection is uncertain by at most {umap.worst_px:.2f} px anywhere in the {where}{at}, "
                 f"its corners included ({umap.centre_px:.2f} px at the centre)")
    return Reason("ok", Severity.INFO, text)


def grade_camera(calib: MonoCalibration, options: GradeOptions, *, camera: CameraModel | None = None,
                 umap: UncertaintyMap | None = None) -> tuple[Verdict, tuple[Reason, ...], UncertaintyMap | None]:
    """The camera rule: a calibration's own findings and those of its projection over the use region.

    ``camera`` (default: the calibration's) is the camera whose projection is judged: a rig's
    camera as the rig solve left it, graded with its calibration's views and findings;
    ``umap`` is its map when already computed for these options.

    Returns
    -------
    (Verdict, tuple of Reason, UncertaintyMap or None)
        The verdict, the reasons ordered, and the map the figures come from.
    """
    cam = calib.camera if camera is None else camera
    current = umap if umap is not None else (calib.uncertainty if camera is None else None)
    umap = _region_map(cam, current, options)
    has_map = umap is not None
    own = [r for r in calib.reasons if r.code not in REGION_CODES]
    if not has_map and options.use_region is None:
        # no covariance to judge the projection by (an imported or DLT camera): keep its own findings of it
        own += [r for r in calib.reasons if r.code in ("corners-uncovered", "model-too-rich")]
        region_reasons: list[Reason] = []
    else:
        pts = _used_points(calib)
        region_reasons = judge_region(umap, pts, options.thresholds, size=cam.image_size,
                                      region=options.region(cam.image_size), simpler=_simpler_words(cam))
        region_reasons += _richness(calib, cam, umap, pts, options)
    reasons = own + region_reasons
    if all(r.severity is Severity.INFO for r in reasons):
        reasons.insert(0, _camera_ok(calib, umap))
    return verdict_of(reasons, base=_floor(calib)), order_reasons(reasons), umap


def _simpler_words(camera: CameraModel) -> str:
    """How to ask for a simpler model of ``camera``'s kind, in the words of the outside-field finding."""
    if camera.is_fisheye:
        return "fewer fisheye terms (--fisheye-terms N, or auto to find how many)"
    return "a simpler model (calibrate --model auto finds one)"


def _richness(calib: MonoCalibration, cam: CameraModel, umap: UncertaintyMap | None, pts: np.ndarray | None,
              options: GradeOptions) -> list[Reason]:
    """``model-too-rich`` over the options' region, when the calibration recorded its simpler model;
    without the record (a file), the finding it was saved with."""
    simpler = calib.simpler_model
    if simpler is None or umap is None or calib.holdout_rms_px is None or cam is not calib.camera:
        return [r for r in calib.reasons if r.code == "model-too-rich"] if simpler is None else []
    simple = _region_map(simpler.camera, None, options)
    if simple is None:
        return []
    uncovered = (uncovered_corners(pts, umap.graded_region, options.thresholds, umap.image_circle)
                 if pts is not None else [])
    return judge_richness(str(cam.model), simpler, rich=umap, simple=simple, rich_holdout_px=calib.holdout_rms_px,
                          uncovered=uncovered, th=options.thresholds)


def _floor(calib: MonoCalibration) -> Verdict:
    """A verdict a calibration record carries beyond what its reasons say (never better than its reasons)."""
    return calib.verdict if calib.verdict.rank > verdict_of(calib.reasons).rank else Verdict.GOOD


@overload
def grade_calibration(result: MonoCalibration, options: GradeOptions | None = None) -> MonoCalibration: ...
@overload
def grade_calibration(result: StereoCalibration, options: GradeOptions | None = None) -> StereoCalibration: ...
@overload
def grade_calibration(result: ArrayCalibration, options: GradeOptions | None = None) -> ArrayCalibration: ...


def grade_calibration(result: MonoCalibration | StereoCalibration | ArrayCalibration,
                      options: GradeOptions | None = None) -> MonoCalibration | StereoCalibration | ArrayCalibration:
    """Grade a calibration by the one rule: the public entry point for cameras, rigs and arrays.

    ``calibrate_camera``, ``calibrate_stereo`` and ``calibrate_array`` end with it (with the
    use region and working distance of their options), so calling it on their result with
    the same options gives the same verdict; call it with other options to grade the same
    calibration for another use (a crop of the image, a working distance).

    Parameters
    ----------
    result : MonoCalibration, StereoCalibration or ArrayCalibration
    options : GradeOptions, optional
        Default: the whole image at infinity, the default thresholds.

    Returns
    -------
    The same type as ``result``
        With ``verdict`` and ``reasons`` (ordered: the ones that set the grade first) and the
        uncertainty maps of its cameras replaced by those over the use region.

    Raises
    ------
    InputError
        For anything else, or a use region outside the images.

    Examples
    --------
    >>> calib = calibrate_camera(detections, board)                           # doctest: +SKIP
    >>> crop = GradeOptions(use_region=UseRegion(160, 120, 1119, 839), distance_m=2.0)
    >>> grade_calibration(calib, crop).verdict                                # doctest: +SKIP
    <Verdict.GOOD: 'good'>
    """
    options = GradeOptions() if options is None else options
    if not isinstance(options, GradeOptions):
        raise InputError(f"options: expected GradeOptions, got {type(options).__name__}")
    grader = _GRADERS.get(type(result))
    if grader is not None:
        return grader(result, options)
    raise InputError(f"result: expected a MonoCalibration, StereoCalibration or ArrayCalibration, got "
                     f"{type(result).__name__}")


def _rig_ok(calib: StereoCalibration) -> Reason:
    e, v = calib.epipolar_error_px, calib.vertical_error_px
    return Reason("ok", Severity.INFO,
                  f"stereo RMS {calib.rms_px:.2f} px over {calib.n_used} pairs, epipolar error {e.mean:.2f} px, "
                  f"rectified vertical error {v.median:.2f} px (95 % within {v.p95:.2f} px), baseline "
                  f"{1000 * calib.rig.baseline_m:.1f} mm; each camera graded alone is good too")


def grade_rig(calib: StereoCalibration, options: GradeOptions) -> StereoCalibration:
    """The rig rule: its own figures, and each camera graded alone by the camera rule; never better than either.

    A camera is graded twice and the worse kept: as its own calibration found it (what
    ``calibrate`` says of it), and with the projection of the camera as the rig solve left it
    (the map the rig file carries). Its findings enter at their own severity.
    """
    own = [r for r in calib.reasons if r.code != "ok" and not r.code.startswith(("left-", "right-"))]
    sides: list[Reason] = []
    maps: dict[str, UncertaintyMap | None] = {}
    monos: dict[str, MonoCalibration | None] = {}
    for side, mono, cam, current in (("left", calib.left_calibration, calib.rig.left, calib.left_uncertainty),
                                     ("right", calib.right_calibration, calib.rig.right, calib.right_uncertainty)):
        graded = None
        if mono is not None:
            v_m, r_m, u_m = grade_camera(mono, options)
            graded = dataclasses.replace(mono, verdict=v_m, reasons=r_m, uncertainty=u_m)
        monos[side] = graded
        verdict: Verdict | None = None
        reasons: Sequence[Reason] = ()
        umap = None
        if cam.covariance is not None:
            if mono is not None:
                verdict, reasons, umap = grade_camera(mono, options, camera=cam, umap=current)
            else:
                umap = _region_map(cam, current, options)
                reasons = order_reasons(judge_region(umap, None, options.thresholds, size=cam.image_size))
                verdict = verdict_of(reasons)
        if graded is not None and (verdict is None or graded.verdict.rank > verdict.rank):
            verdict, reasons = graded.verdict, graded.reasons  # the camera alone is graded worse: that grade holds
        maps[side] = umap if umap is not None else current
        sides += prefixed(reasons, side, f"{side} camera")
    reasons_all = own + sides
    if all(r.severity is Severity.INFO for r in reasons_all):
        reasons_all.insert(0, _rig_ok(calib))
    return dataclasses.replace(calib, verdict=verdict_of(reasons_all), reasons=order_reasons(reasons_all),
                               left_calibration=monos["left"], right_calibration=monos["right"],
                               left_uncertainty=maps["left"], right_uncertainty=maps["right"])


def grade_array(calib: ArrayCalibration, options: GradeOptions) -> ArrayCalibration:
    """The array rule: its own and its pairs' figures, and each camera graded by the camera rule.

    Never better than its worst camera or pair. A camera is graded as the joint solve left
    it: its own calibration's findings on its views, and the projection uncertainty from the
    joint solve's covariance (the other cameras' views of the shared boards pin it down
    too), over the use region.
    """
    names = calib.names
    own = [r for r in calib.reasons if r.code != "ok" and not any(r.code.startswith(f"{n}-") for n in names)]
    per: list[Reason] = []
    cameras = []
    for c in calib.cameras:
        verdict, reasons, umap = grade_camera(c.calibration, options)
        cameras.append(dataclasses.replace(c, calibration=dataclasses.replace(
            c.calibration, verdict=verdict, reasons=reasons, uncertainty=umap)))
        per += prefixed(reasons, c.name, f"camera {c.name}")
    reasons_all = own + per
    if all(r.severity is Severity.INFO for r in reasons_all):
        epi = [p.epipolar_error_px.mean for p in calib.pairs if math.isfinite(p.epipolar_error_px.mean)]
        reasons_all.insert(0, Reason("ok", Severity.INFO,
                                     f"joint RMS {calib.rms_px:.2f} px over {len(calib.cameras)} cameras and "
                                     f"{len(calib.pairs)} pairs that shared views"
                                     + (f", mean epipolar error at most {max(epi):.2f} px" if epi else "")
                                     + "; each camera is good by the camera rule too"))
    return dataclasses.replace(calib, cameras=tuple(cameras), verdict=verdict_of(reasons_all),
                               reasons=order_reasons(reasons_all))


def _grade_mono(calib: MonoCalibration, options: GradeOptions) -> MonoCalibration:
    verdict, reasons, umap = grade_camera(calib, options)
    return dataclasses.replace(calib, verdict=verdict, reasons=reasons, uncertainty=umap)


#: The rule's entry for each kind of calibration record (:func:`grade_calibration`).
_GRADERS: dict[type, Callable[[Any, GradeOptions], Any]] = {
    MonoCalibration: _grade_mono, StereoCalibration: grade_rig, ArrayCalibration: grade_array}
