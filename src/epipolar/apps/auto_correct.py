"""Run mode's ``--auto-correct``: propose a correction of the right camera's pitch and roll when the
health check says suspect, and apply it only when it is well determined and lowers the vertical
error, writing the corrected rig beside the distances file (never over the input rig) and saying so.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from epipolar.core.errors import InputError
from epipolar.io.distances import one_line

if TYPE_CHECKING:
    from epipolar.apps.pipeline import PairWork
    from epipolar.calibration.correction import RigCorrection
    from epipolar.calibration.stereo_types import StereoCalibration
    from epipolar.stereo.rectification import Rectification
    from epipolar.stereo.rig import StereoRig

__all__ = ["AutoCorrector", "corrected_rig_path", "total_turn_deg"]


#: The checks a correction is fitted to: the latest few (a rig that moved between older ones and
#: these would mix two rigs).
RECENT_CHECKS = 3


def corrected_rig_path(out: str | Path) -> Path:
    """``d.txt`` -> ``d.corrected-rig.json`` beside it: where run mode writes a corrected rig."""
    out = Path(out)
    return out.with_name(f"{out.stem}.corrected-rig.json")


def total_turn_deg(input_rig: StereoRig, input_rect: Rectification, rig: StereoRig) -> tuple[float, float]:
    """``(pitch, roll)`` of the turn of the right camera from ``input_rig`` to ``rig``, degrees, in
    the input rectification's right frame (as :func:`~epipolar.calibration.correction.rotate_right_camera`)."""
    delta = rig.right_from_left.R @ input_rig.right_from_left.R.T
    R2 = np.asarray(input_rect.R2, dtype=np.float64)
    omega = np.degrees(cv2.Rodrigues(R2 @ delta @ R2.T)[0].ravel())
    return float(omega[1] if input_rect.vertical else omega[0]), float(omega[2])


class AutoCorrector:
    """What run mode's auto-correct needs: where the corrected rig goes, the record so far.

    Parameters
    ----------
    rig, rect : StereoRig, Rectification
        The input rig and its rectification.
    out : path
        The distances file (the corrected rig goes beside it).
    rig_path : str
        The input rig file, as given (recorded as the source; never written).
    corrections : sequence of CorrectionRecord
        Corrections the input rig file already records.
    """

    def __init__(self, rig: StereoRig, rect: Rectification, out: str | Path, *, rig_path: str = "",
                 corrections: Sequence[Any] = ()) -> None:
        self.input_rig, self.input_rect = rig, rect
        self.path = corrected_rig_path(out)
        self.rig_path = str(rig_path)
        self.records = list(corrections)
        self.calibration: StereoCalibration | None = None
        self.last_note = ""

    def check_target(self) -> None:
        """Refuse, before any cycle, a target that is the input rig, not a regular file, or not writable.

        Raises
        ------
        InputError
        """
        from epipolar.core.files import check_outputs

        check_outputs([self.path], inputs=[self.rig_path] if self.rig_path else [])

    def propose(self, monitor: Any, status: Any, work: PairWork,
                run: Callable[..., Any] | None = None) -> tuple[RigCorrection, PairWork | None] | None:
        """In the health worker: a correction from the monitor's recent checks, when it says suspect.

        ``run(fn, *args, **kwargs)`` runs the fit where the checks run (their process).
        Returns None for a rig that is not suspect; else the correction (applied or with its
        refusal) and, when applied, the work for the corrected rig (its rectification maps
        built here, off the cycles).
        """
        from epipolar.calibration.correction import correct_rig

        if not getattr(status, "suspect", False):
            return None
        checks = list(monitor.checks)[-RECENT_CHECKS:]
        threshold = getattr(status, "threshold_deg", math.nan)
        run = (lambda fn, *a, **k: fn(*a, **k)) if run is None else run
        fix = run(correct_rig, monitor.rig, monitor.rectification, [(c.left_px, c.right_px) for c in checks],
                  require_error_deg=threshold if math.isfinite(threshold) else None)
        return fix, (work.with_rig(fix.rig, fix.rectification) if fix.applied else None)

    def apply(self, fix: RigCorrection, *, calibration: StereoCalibration | None) -> bool:
        """Write the corrected rig (atomically, beside the distances file); True when written.

        A refused correction, or a rig file that cannot be written, leaves everything as it
        was and :attr:`last_note` says why.
        """
        from epipolar.calibration.correction import corrected_calibration
        from epipolar.io.fields import now_utc
        from epipolar.io.rig_file import save_rig

        if not fix.applied:
            self.last_note = fix.summary
            return False
        records = [*self.records, fix.record(source=self.rig_path, created=now_utc())]
        corrected = corrected_calibration(calibration, fix) if calibration is not None else None
        try:
            save_rig(self.path, corrected if corrected is not None else fix.rig,
                     rectification=None if corrected is not None else fix.rectification, corrections=records)
        except InputError as exc:
            self.last_note = one_line(f"not corrected: cannot write the corrected rig ({exc})")
            return False
        self.records, self.calibration = records, corrected
        return True

    def marker(self, rig: StereoRig) -> str:
        """``corrected pitch -0.31° roll +0.12° (rig d.corrected-rig.json)``: the total since the input rig."""
        pitch, roll = total_turn_deg(self.input_rig, self.input_rect, rig)
        return f"corrected pitch {pitch:+.2f}° roll {roll:+.2f}° (rig {self.path.name})"
