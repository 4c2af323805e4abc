"""What board detection returns: the status of a view, its options and the Detection record.
"""

from __future__ import annotations

import base64
import binascii
import enum
import json
from dataclasses import asdict, dataclass, field
from typing import Any

import cv2
import numpy as np

from epipolar.core.camera import ImageSize

__all__ = ["Detection", "DetectionStatus", "DetectOptions", "DETECTOR_VERSION", "THUMBNAIL_PX", "thumbnail_of"]

#: The long side of a detection's thumbnail, pixels.
THUMBNAIL_PX = 160


def thumbnail_of(gray: np.ndarray) -> np.ndarray:
    """The grey image shrunk to :data:`THUMBNAIL_PX` on its long side (areas averaged; smaller ones kept).

    An image longer than 8 thumbnails is halved by Gaussian pyramid steps first (``pyrDown``,
    which keeps the geometry): OpenCV's area averaging by a large factor that is not a whole
    number takes 14 ms at 6 MP, the steps and the last averaging 2 ms.
    """
    h, w = gray.shape[:2]
    scale = THUMBNAIL_PX / max(h, w)
    if scale >= 1:
        return np.ascontiguousarray(gray, dtype=np.uint8)
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    while max(gray.shape[:2]) > 8 * THUMBNAIL_PX:
        gray = cv2.pyrDown(gray)
    return np.asarray(cv2.resize(gray, size, interpolation=cv2.INTER_AREA), dtype=np.uint8)


def _thumbnail_from(d: Any) -> np.ndarray | None:
    """A cached thumbnail, or None when the entry has none or a damaged one (the cache is only a cache)."""
    if not isinstance(d, dict) or not isinstance(d.get("png_b64"), str) or len(d["png_b64"]) > 4 * THUMBNAIL_PX ** 2:
        return None
    try:
        img = cv2.imdecode(np.frombuffer(base64.b64decode(d["png_b64"], validate=True), np.uint8), cv2.IMREAD_GRAYSCALE)
    except (binascii.Error, ValueError, cv2.error):
        return None
    if img is None or max(img.shape) > THUMBNAIL_PX or list(img.shape) != d.get("shape"):
        return None
    return np.asarray(img, dtype=np.uint8)


#: Bump when detection results would change, so caches made by older code are not reused.
DETECTOR_VERSION = 6  # 6: detections carry a thumbnail (the image circle)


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
    thumbnail : (h, w) uint8 ndarray or None
        The grey image shrunk to at most :data:`THUMBNAIL_PX` on its long side (pixel areas
        averaged): what the views' image circle is measured from. Not part of equality.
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
    thumbnail: np.ndarray | None = field(default=None, compare=False, repr=False)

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
            "thumbnail": None if self.thumbnail is None else {
                "shape": list(self.thumbnail.shape),
                "png_b64": base64.b64encode(cv2.imencode(".png", self.thumbnail)[1].tobytes()).decode("ascii")},
        }

    @classmethod
    def from_dict(cls, d: dict) -> Detection:
        return cls(
            name=d["name"], status=DetectionStatus(d["status"]), reason=d.get("reason"),
            image_size=ImageSize(*d["image_size"]) if d.get("image_size") else None,
            corners_px=np.asarray(d.get("corners_px") or np.zeros((0, 2)), dtype=np.float64).reshape(-1, 2),
            ids=np.asarray(d.get("ids") or [], dtype=int), detector=d.get("detector"), sharpness_px=d.get("sharpness_px"),
            exif_orientation=d.get("exif_orientation"), sha1=d.get("sha1"), elapsed_s=float(d.get("elapsed_s", 0.0)),
            board_continues=bool(d.get("board_continues", False)), thumbnail=_thumbnail_from(d.get("thumbnail")),
        )

    def replace(self, **changes: Any) -> Detection:
        from dataclasses import replace

        return replace(self, **changes)
