"""``--model auto`` and ``--fisheye-terms auto``: the richest lens model the views determine, and why.

The pinhole models nest: the standard model with k3 held at 0 inside the standard
(Brown–Conrady, k1 k2 p1 p2 k3) inside the rational; the fisheye (Kannala-Brandt) model's
terms nest too, k1 inside k1 k2 inside k1..k3 inside k1..k4. Each calibration compares its
model with the nested simpler one on the same corners (``model-too-rich`` in
:mod:`epipolar.calibration.grading`). The choice walks down from the richest candidate and
keeps the first that the views determine (its extra terms predict held-out views better, or
cost no precision where the camera is used) and whose field covers the use region (no
``outside-field`` warning: the fitted polynomial does not fold over before the image, or a
fisheye's image circle, ends). When none does, the one that maps rays to the most of the
region is kept. Pinhole and fisheye models are families of their own: ``--model auto``
walks the pinhole ones, ``--model fisheye --fisheye-terms auto`` the fisheye terms; the
thin-prism and tilted models, which need far more views than most sets hold, are never
chosen.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

from epipolar.calibration.grading import order_reasons
from epipolar.calibration.mono import calibrate_camera
from epipolar.calibration.types import CalibrationOptions, MonoCalibration
from epipolar.calibration.uncertainty import uncertainty_map
from epipolar.core.camera import LensModel
from epipolar.core.quality import Reason, Severity
from epipolar.detection.types import Detection
from epipolar.targets.board import Board

__all__ = ["AUTO_MODELS", "FISHEYE_AUTO_TERMS", "calibrate_auto", "model_label"]

#: The candidates of ``--model auto``, richest first: (lens model, k3 held at 0).
AUTO_MODELS: tuple[tuple[LensModel, bool], ...] = (
    (LensModel.RATIONAL, False), (LensModel.STANDARD, False), (LensModel.STANDARD, True))

#: The candidates of ``--fisheye-terms auto``, richest first: the Kannala-Brandt terms fitted.
FISHEYE_AUTO_TERMS: tuple[int, ...] = (4, 3, 2, 1)


def model_label(model: LensModel, fix_k3: bool = False, fisheye_terms: int = 4) -> str:
    """A model as the reports name it: ``"rational model"``, ``"standard model with k3 held at 0"``,
    ``"fisheye model with 3 terms (k1..k3)"``."""
    if model is LensModel.FISHEYE:
        return f"{model} model" + ("" if fisheye_terms == 4 else
                                   f" with {fisheye_terms} term{'s' if fisheye_terms > 1 else ''} "
                                   f"({'k1' if fisheye_terms == 1 else f'k1..k{fisheye_terms}'})")
    return f"{model} model" + (" with k3 held at 0" if fix_k3 else "")


def _candidates(options: CalibrationOptions) -> list[tuple[str, CalibrationOptions]]:
    """The options of each candidate, richest first, with its label."""
    if options.model is LensModel.FISHEYE:
        return [(model_label(LensModel.FISHEYE, fisheye_terms=n), dataclasses.replace(options, fisheye_terms=n))
                for n in FISHEYE_AUTO_TERMS]
    return [(model_label(model, fix_k3), dataclasses.replace(options, model=model, fix_k3=fix_k3, fisheye_terms=4))
            for model, fix_k3 in AUTO_MODELS]


def _passed_over(calib: MonoCalibration) -> bool:
    """Too rich for the views, or without a ray over more of the use region than a warning allows."""
    return any(r.code == "model-too-rich" or (r.code == "outside-field" and r.severity is not Severity.INFO)
               for r in calib.reasons)


def _outside(calib: MonoCalibration) -> float:
    return calib.uncertainty.outside_fraction if calib.uncertainty is not None else 0.0


def calibrate_auto(detections: Sequence[Detection], board: Board, *,
                   options: CalibrationOptions = CalibrationOptions(),
                   progress: Callable[[str], None] | None = None) -> MonoCalibration:
    """Calibrate with the richest candidate lens model that the views determine (module docstring).

    Parameters
    ----------
    detections : sequence of Detection
    board : Board
    options : CalibrationOptions
        A fisheye model walks :data:`FISHEYE_AUTO_TERMS` (``fisheye_terms`` is set by the
        candidates); any other model walks :data:`AUTO_MODELS` (the model and ``fix_k3`` are
        set by the candidates). Everything else is used as given.
    progress : callable, optional

    Returns
    -------
    MonoCalibration
        The chosen model's calibration, with a ``model-auto`` note saying which model was
        chosen and why (the richer models' findings in short).

    Raises
    ------
    CalibrationError, InputError
        As :func:`~epipolar.calibration.mono.calibrate_camera`.
    """
    say = progress or (lambda msg: None)
    flag = "--fisheye-terms auto" if options.model is LensModel.FISHEYE else "--model auto"
    tried: list[tuple[str, MonoCalibration]] = []
    for label, candidate in _candidates(options):
        say(f"{flag}: trying the {label}")
        calib = calibrate_camera(detections, board, options=candidate, progress=progress)
        tried.append((label, calib))
        if not _passed_over(calib):
            break
    chosen = len(tried) - 1  # the loop stopped at the first candidate not passed over ...
    if _passed_over(tried[chosen][1]):  # ... or every one folds or is too rich: the one with the most field
        chosen = min(range(len(tried)), key=lambda k: _outside(tried[k][1]))
    label, calib = tried[chosen]
    why = "; ".join(_rejected(lb, c) for k, (lb, c) in enumerate(tried) if k != chosen)
    why += "; " if why else ""
    held = f"held-out RMS {calib.holdout_rms_px:.3f} px, " if calib.holdout_rms_px is not None else ""
    worst = calib.uncertainty.worst_px if calib.uncertainty is not None else float("nan")
    if _passed_over(calib):
        kept = "no candidate is determined by these views with a field over the whole region; this one maps rays " \
               "to the most of it"
    elif chosen == len(_candidates(options)) - 1:
        kept = f"the simplest model {flag} considers"
    else:
        kept = ("its terms are determined by these views: the simpler model predicts them worse, or its extra terms "
                "cost no precision")
    note = Reason("model-auto", Severity.INFO,
                  f"{flag} chose the {label}: {why}{kept}; {held}projection uncertain by {worst:.2f} px at worst")
    return dataclasses.replace(calib, reasons=order_reasons([*calib.reasons, note]))


def _rejected(label: str, calib: MonoCalibration) -> str:
    """Why a candidate was passed over, in short: its worst figure against its simpler model's, and the held-out RMS."""
    u = calib.uncertainty
    of = "of the image" if u is None or u.image_circle is None else "of the image circle"
    if not any(r.code == "model-too-rich" for r in calib.reasons):  # passed over for its field alone
        share = 100 * u.outside_fraction if u is not None else float("nan")
        return f"the {label} maps no ray to {share:.1f} % {of}"
    simpler = calib.simpler_model
    if simpler is None or u is None:
        return f"the {label} is too rich for them"
    s = uncertainty_map(simpler.camera, distance_m=u.distance_m, region=u.region)
    cost = (f"no ray in {100 * u.outside_fraction:.1f} % {of}" if u.outside_fraction > 0 else
            f"{u.worst_px:.2f} px at worst")
    return (f"the {label} is too rich for them ({cost} against {s.worst_px:.2f} px for the {simpler.label} model, "
            f"held-out RMS {calib.holdout_rms_px:.3f} px against {simpler.holdout_rms_px:.3f} px)")
