"""What run mode shows: edges, disparity or distances drawn over the rectified image.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence

import cv2
import numpy as np

from epipolar.depth.sectors import SectorDistance, focal_centre, row_band
from epipolar.depth.stereo_depth import DepthFrame

__all__ = ["render_show", "ShowKind"]


class ShowKind(enum.StrEnum):
    """Pictures a run can write per cycle: ``edges``, ``disparity``, ``distance``."""

    EDGES = "edges"
    DISPARITY = "disparity"
    DISTANCE = "distance"


# Pictures
def _bgr(image: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image.copy()


def _grey(image: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image


def render_show(kind: ShowKind | str, frame: DepthFrame, sectors: Sequence[SectorDistance] = (), *,
                rows: tuple[float, float] = (0.0, 1.0)) -> np.ndarray:
    """A picture of one cycle: ``edges`` (Canny of the rectified left), ``disparity`` (colour
    map with a bar) or ``distance`` (the rectified left with the sectors and their distances).

    Returns
    -------
    (H, W[+bar], 3) or (H, W) uint8 ndarray
    """
    kind = ShowKind(kind)
    if kind is ShowKind.EDGES:
        return cv2.Canny(_grey(frame.left_rect), 50, 150)
    if kind is ShowKind.DISPARITY:
        from epipolar.depth.colour import colorize

        opts = frame.disparity.options
        lo, hi = float(opts.min_disparity), float(opts.min_disparity + opts.num_disparities)
        return colorize(frame.disparity.measured_only(), vmin=lo, vmax=hi, label="disparity", unit="px")
    image = _bgr(frame.left_rect)
    h, w = image.shape[:2]
    f, cx = focal_centre(frame.rectification)
    y0, y1 = row_band(rows, h)
    scale = max(0.35, h / 600.0)
    thickness = max(1, round(scale * 1.5))
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.line(image, (0, y0), (w - 1, y0), (255, 200, 0), 1)
    cv2.line(image, (0, y1 - 1), (w - 1, y1 - 1), (255, 200, 0), 1)
    for s in sectors:
        x = round(cx + f * math.tan(math.radians(s.angle_to_deg)))
        if s.index < len(sectors) - 1:
            cv2.line(image, (x, 0), (x, h - 1), (0, 255, 255), 1)
        xm = cx + f * math.tan(math.radians(s.angle_deg))
        text = f"{s.distance_m:.1f}" if s.known else "?"
        (tw, th), base = cv2.getTextSize(text, font, scale, thickness)
        x0, yb = round(xm - tw / 2), min(h - 1, y1 - 1) - base - 2
        cv2.rectangle(image, (x0 - 2, yb - th - 2), (x0 + tw + 2, yb + base + 1), (0, 0, 0), cv2.FILLED)
        colour = (80, 80, 255) if s.known and s.distance_m < 2.0 else (80, 255, 80) if s.known else (160, 160, 160)
        cv2.putText(image, text, (x0, yb), font, scale, colour, thickness, cv2.LINE_AA)
    return image
