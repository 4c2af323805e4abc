"""``--model auto``: the richest lens model the views determine, and why.

The pinhole models nest: the standard model with k3 held at 0 inside the standard
(Brown–Conrady, k1 k2 p1 p2 k3) inside the rational. Each calibration compares its model
with the nested simpler one on the same corners (``model-too-rich`` in
:mod:`epipolar.calibration.grading`); the choice walks down from the rational model and
keeps the first whose extra terms the views determine: they predict held-out views better,
or cost no precision where the camera is used. The fisheye model is a family of its own and
is never chosen here (name it with ``--model fisheye``); nor are the thin-prism and tilted
models, which need far more views than most sets hold.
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

__all__ = ["AUTO_MODELS", "calibrate_auto", "model_label"]

#: The candidates of ``--model auto``, richest first: (lens model, k3 held at 0).
AUTO_MODELS: tuple[tuple[LensModel, bool], ...] = (
    (LensModel.RATIONAL, False), (LensModel.STANDARD, False), (LensModel.STANDARD, True))


def model_label(model: LensModel, fix_k3: bool) -> str:
    """A model as the reports name it: ``"rational model"``, ``"standard model with k3 held at 0"``."""
    return f"{model} model" + (" with k3 held at 0" if fix_k3 else "")


def calibrate_auto(detections: Sequence[Detection], board: Board, *,
                   options: CalibrationOptions = CalibrationOptions(),
                   progress: Callable[[str], None] | None = None) -> MonoCalibration:
    """Calibrate with the richest lens model of :data:`AUTO_MODELS` that the views determine.

    Parameters
    ----------
    detections : sequence of Detection
    board : Board
    options : CalibrationOptions
        Everything but the model (and ``fix_k3``, which the candidates set) is used as given.
    progress : callable, optional

    Returns
    -------
    MonoCalibration
        The chosen model's calibration, with a ``model-auto`` note saying which model was
        chosen and why (the richer models' ``model-too-rich`` findings in short).

    Raises
    ------
    CalibrationError, InputError
        As :func:`~epipolar.calibration.mono.calibrate_camera`.
    """
    say = progress or (lambda msg: None)
    rejected: list[str] = []
    calib: MonoCalibration | None = None
    label = ""
    for model, fix_k3 in AUTO_MODELS:
        label = model_label(model, fix_k3)
        say(f"--model auto: trying the {label}")
        calib = calibrate_camera(detections, board, options=dataclasses.replace(options, model=model, fix_k3=fix_k3),
                                 progress=progress)
        if not any(r.code == "model-too-rich" for r in calib.reasons):
            break
        rejected.append(_rejected(label, calib))
    assert calib is not None  # AUTO_MODELS is not empty
    why = "; ".join(rejected) + ("; " if rejected else "")
    held = f"held-out RMS {calib.holdout_rms_px:.3f} px, " if calib.holdout_rms_px is not None else ""
    worst = calib.uncertainty.worst_px if calib.uncertainty is not None else float("nan")
    last = label == model_label(*AUTO_MODELS[-1])
    kept = ("the simplest model auto considers" if last else
            "its terms are determined by these views: the simpler model predicts them worse, or its extra terms "
            "cost no precision")
    note = Reason("model-auto", Severity.INFO,
                  f"--model auto chose the {label}: {why}{kept}; {held}projection uncertain by {worst:.2f} px at "
                  "worst")
    return dataclasses.replace(calib, reasons=order_reasons([*calib.reasons, note]))


def _rejected(label: str, calib: MonoCalibration) -> str:
    """Why a candidate was passed over, in short: its worst figure against its simpler model's, and the held-out RMS."""
    simpler = calib.simpler_model
    u = calib.uncertainty
    if simpler is None or u is None:
        return f"the {label} is too rich for them"
    s = uncertainty_map(simpler.camera, distance_m=u.distance_m, region=u.region)
    cost = (f"no ray in {100 * u.outside_fraction:.1f} % of the image" if u.outside_fraction > 0 else
            f"{u.worst_px:.2f} px at worst")
    return (f"the {label} is too rich for them ({cost} against {s.worst_px:.2f} px for the {simpler.label} model, "
            f"held-out RMS {calib.holdout_rms_px:.3f} px against {simpler.holdout_rms_px:.3f} px)")
