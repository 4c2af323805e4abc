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
from epipolar.core.camera import LensModel
from epipolar.core.quality import Reason, Severity
from epipolar.detection.types import Detection
from epipolar.targets.board import Board

__all__ = ["AUTO_MODELS", "calibrate_auto", "model_label"]

#: The candidates of ``--model auto``, richest first: (lens model, k3 held at 0).
AUTO_MODELS: tuple[tuple[LensModel, bool], ...] = (
    (LensModel.RATIONAL, False), (LensModel.STANDARD, False), (LensModel.STANDARD, True))


def model_label(model: LensModel, fix_k3: bool) -> str:
    """A model as the reports name it: ``"rational"``, ``"standard"``, ``"standard with k3 held at 0"``."""
    return f"{model} with k3 held at 0" if fix_k3 else str(model)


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
        say(f"--model auto: trying the {label} model")
        calib = calibrate_camera(detections, board, options=dataclasses.replace(options, model=model, fix_k3=fix_k3),
                                 progress=progress)
        rich = next((r for r in calib.reasons if r.code == "model-too-rich"), None)
        if rich is None:
            break
        rejected.append(f"the {label} model is too rich for them ({_short(rich.message)})")
    assert calib is not None  # AUTO_MODELS is not empty
    why = "; ".join(rejected) + ("; " if rejected else "")
    held = f"held-out RMS {calib.holdout_rms_px:.3f} px, " if calib.holdout_rms_px is not None else ""
    worst = calib.uncertainty.worst_px if calib.uncertainty is not None else float("nan")
    last = label == model_label(*AUTO_MODELS[-1])
    verdict_words = ("it is the simplest candidate, so the views decide no further" if last else
                     "its terms are determined by these views (a simpler model would predict them worse, or "
                     "cost no precision)")
    note = Reason("model-auto", Severity.INFO,
                  f"--model auto chose the {label} model: {why}{verdict_words}; {held}projection uncertain by "
                  f"{worst:.2f} px at worst")
    return dataclasses.replace(calib, reasons=order_reasons([*calib.reasons, note]))


def _short(message: str) -> str:
    """The evidence of a ``model-too-rich`` finding: what it extrapolates to, against what."""
    start = message.find("(")
    end = message.find("; use ")
    return message[start + 1 : end].replace("), so", ":", 1) if 0 <= start < end else message
