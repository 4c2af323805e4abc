"""What the live display of a capture shows (:class:`CaptureStatus`), and the small judgements it rests on."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from epipolar.calibration.capture_rules import Coverage, FrameOutcome, Target
from epipolar.calibration.stereo_types import StereoCalibration
from epipolar.calibration.view_groups import same_pose_groups
from epipolar.detection.types import Detection, DetectionStatus

__all__ = ["CaptureStatus", "depth_figure", "finite_or_none", "same_pose", "what_is_seen"]


@dataclass(frozen=True, kw_only=True)
class CaptureStatus:
    """What the live display shows.

    Attributes
    ----------
    frames : int
        Frames seen.
    kept : int
    coverage : Coverage
    advice : str
    last : FrameOutcome or None
    verdict : str or None
        Of the last running calibration.
    uncertainty : float or None
        The target's figure (px, or metres of depth error), or the intrinsics std in px
        when no target was given.
    uncertainty_unit : str
    done : bool
        The target is met (by the latest finished running calibration).
    warning : str or None
        A board not found for ``never_found_s``: what the frames show instead.
    target : str or None
        The target, in words.
    calibrating : bool
        A running calibration is at work (its result is not shown yet).
    suggestion : dict or None
        The next pose (``Suggestion.to_dict``: words, ghost outline, figure now and after), with
        ``distance`` of the live board from its ghost (fraction of the diagonal) and ``matches``.
    views : tuple of dict
        The kept views: ``index``, ``files``, ``reason``, and ``rms_px`` / ``influence`` from the
        latest running calibration.
    map : dict or None
        The running calibration's projection uncertainty map: ``sigma_px`` (rows of cells, None
        where the lens does not see), ``worst_px``, ``p95_px``.
    limit : float or None
        The target's limit, in ``uncertainty_unit``.
    """

    frames: int
    kept: int
    coverage: Coverage
    advice: str
    last: FrameOutcome | None
    verdict: str | None
    uncertainty: float | None
    uncertainty_unit: str
    done: bool
    warning: str | None
    target: str | None = None
    calibrating: bool = False
    suggestion: dict | None = None
    views: tuple[dict, ...] = ()
    map: dict | None = None
    limit: float | None = None

    def to_dict(self) -> dict:
        last = None
        if self.last is not None:
            last = {"index": self.last.index, "kept": self.last.kept, "reason": self.last.reason, "code": self.last.code}
        unc = self.uncertainty if self.uncertainty is None or math.isfinite(self.uncertainty) else None
        return {"frames": self.frames, "kept": self.kept, "coverage": self.coverage.to_dict(), "advice": self.advice,
                "last": last, "verdict": self.verdict, "uncertainty": unc,
                "uncertainty_unit": self.uncertainty_unit, "done": self.done, "warning": self.warning,
                "target": self.target, "calibrating": self.calibrating, "suggestion": self.suggestion,
                "views": list(self.views), "map": self.map, "limit": self.limit}


def what_is_seen(detections: Sequence[Detection]) -> str:
    """In words, what frames without the board show: nothing, a partial board, another board."""
    counts: dict[DetectionStatus, int] = {}
    example: dict[DetectionStatus, str] = {}
    for d in detections:
        counts[d.status] = counts.get(d.status, 0) + 1
        if d.reason and d.status not in example:
            example[d.status] = d.reason
    if not counts:
        return "no frames"
    words = {DetectionStatus.NO_BOARD: "nothing like a board", DetectionStatus.PARTIAL: "a partial board",
             DetectionStatus.WRONG_BOARD: "a board of other dimensions", DetectionStatus.WRONG_LAYOUT: "another board layout",
             DetectionStatus.BLURRED: "nothing sharp (blurred, out of focus or covered)",
             DetectionStatus.TOO_FEW_POINTS: "too few board points"}
    top = max(counts, key=lambda s: counts[s])
    text = f"{words.get(top, top.value)} in {counts[top]} of {len(detections)} frames"
    if top in example:
        text += f" ({example[top]})"
    return text


def depth_figure(rig: StereoCalibration, target: Target) -> float:
    """The calibration part of the rig's depth σ at the target's range (its depth table's row)."""
    rows = [r for r in rig.depth_uncertainty if target.range_m is not None and abs(r.range_m - target.range_m) < 1e-9]
    return float(rows[0].sigma_calibration_m) if rows else math.inf


def finite_or_none(x: float) -> float | None:
    return round(float(x), 4) if math.isfinite(x) else None


def same_pose(a: Detection, b: Detection, tolerance_px: float) -> bool:
    """Two detections show one board pose: their common corners (half of the smaller view, 4 at least) lie
    within ``tolerance_px`` RMS (``calibration.view_groups``' rule)."""
    groups = same_pose_groups([a.corners_px, b.corners_px], [a.ids, b.ids], tolerance_px=tolerance_px)
    return bool(groups[0] == groups[1])


