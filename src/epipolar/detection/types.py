"""What board detection returns: the status of a view, its options and the Detection record.
"""

from __future__ import annotations

import enum
import json
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from epipolar.core.camera import ImageSize

__all__ = ["Detection", "DetectionStatus", "DetectOptions", "DETECTOR_VERSION"]


#: Bump when detection results would change, so caches made by older code are not reused.
DETECTOR_VERSION = 5


class DetectionStatus(enum.StrEnum):
    FOUND = "found"
    UNREADABLE = "unreadable"
    SIZE_MISMATCH = "size-mismatch"
    DUPLICATE = "duplicate"
    NO_BOARD = "no-board"
    PARTIAL = "partial"
    BLURRED = "blurred"
    WRONG_BOARD = "wrong-board"
    WRONG_LAYOUT = "wrong-layout"
    TOO_FEW_POINTS = "too-few-points"
    EXCLUDED = "excluded"  # left out by the user (``--exclude``)


@dataclass(frozen=True)
class DetectOptions:
    """Knobs of the detectors.

    Attributes
    ----------
    coarse_side_px : int
        Long side of the reduced copy the board is looked for on. Boards whose squares are
        smaller than about 8 px on that copy are not found, which is what bounds the time
        on an image without a board.
    quick_side_px : int
        Long side of the copy the classic chessboard detector looks at first on images
        larger than twice ``coarse_side_px`` (boards with squares of 8 px or more there are
        found in a few milliseconds; the others are left to the coarse copy).
    marker_side_px : int
        Images whose long side is more than twice this are reduced to about this size
        (an integer factor) to find ChArUco markers.
    window_fraction : float
        ``cornerSubPix`` half-window as a fraction of the local square side (chessboards).
    max_half_window_px : int
    diagnose : bool
        When no board is found, say why: another grid, a partial board, a ChArUco layout
        (costs time only on failures).
    min_charuco_corners : int
    """

    coarse_side_px: int = 640
    quick_side_px: int = 320
    marker_side_px: int = 960
    window_fraction: float = 0.3
    max_half_window_px: int = 30
    diagnose: bool = True
    min_charuco_corners: int = 6

    def key(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)


@dataclass(frozen=True, kw_only=True)
class Detection:
    """The outcome of looking for a board in one image.

    Attributes
    ----------
    name : str
        The image (file path as given).
    status : DetectionStatus
    reason : str or None
        In plain words, why the board was not found (None when found); may hold a note.
    image_size : ImageSize or None
    corners_px : (N, 2) ndarray
        Detected board points (empty when not found), pixels.
    ids : (N,) ndarray of int
        Index of each point in ``board.points_board``.
    detector : str or None
        ``"classic"``, ``"sb"``, ``"charuco"`` or ``"circles"``.
    sharpness_px : float or None
        Edge width of the board's edges, pixels (sharp ≈ 1.5–3).
    exif_orientation : int or None
        The EXIF rotation the file asks for, which is not applied.
    sha1 : str or None
    elapsed_s : float
        Detection time (without reading the file).
    board_continues : bool
        Chessboards: the corners found are part of a larger chessboard (the board goes on
        beyond them); ``--board`` names a smaller board than the one in the image.
    """

    name: str
    status: DetectionStatus
    reason: str | None = None
    image_size: ImageSize | None = None
    corners_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)), repr=False)
    ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int), repr=False)
    detector: str | None = None
    sharpness_px: float | None = None
    exif_orientation: int | None = None
    sha1: str | None = None
    elapsed_s: float = 0.0
    board_continues: bool = False

    @property
    def found(self) -> bool:
        return self.status is DetectionStatus.FOUND

    def to_dict(self) -> dict:
        return {
            "name": self.name, "status": self.status.value, "reason": self.reason,
            "image_size": list(self.image_size.cv) if self.image_size else None,
            "corners_px": np.round(self.corners_px, 5).tolist(), "ids": self.ids.tolist(),
            "detector": self.detector, "sharpness_px": self.sharpness_px,
            "exif_orientation": self.exif_orientation, "sha1": self.sha1, "elapsed_s": self.elapsed_s,
            "board_continues": self.board_continues,
        }

    @classmethod
    def from_dict(cls, d: dict) -> Detection:
        return cls(
            name=d["name"], status=DetectionStatus(d["status"]), reason=d.get("reason"),
            image_size=ImageSize(*d["image_size"]) if d.get("image_size") else None,
            corners_px=np.asarray(d.get("corners_px") or np.zeros((0, 2)), dtype=np.float64).reshape(-1, 2),
            ids=np.asarray(d.get("ids") or [], dtype=int), detector=d.get("detector"), sharpness_px=d.get("sharpness_px"),
            exif_orientation=d.get("exif_orientation"), sha1=d.get("sha1"), elapsed_s=float(d.get("elapsed_s", 0.0)),
            board_continues=bool(d.get("board_continues", False)),
        )

    def replace(self, **changes: Any) -> Detection:
        from dataclasses import replace

        return replace(self, **changes)
