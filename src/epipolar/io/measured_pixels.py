"""Measured pixel positions of a 3-D target's points, per image (CSV): the observations of a
calibration object whose points are not markers (surveyed points clicked in the images).

Format: a header ``image,id,x,y``, one line per measured point, pixels (``(0, 0)`` the centre
of the top-left pixel); lines starting with ``#`` are comments::

    image,id,x,y
    shot1.jpg,0,412.5,233.25
    shot1.jpg,1,598.0,240.75
    shot2.jpg,0,388.0,301.5
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from epipolar.core.camera import ImageSize
from epipolar.core.errors import FileFormatError, InputError
from epipolar.core.files import PathLike, read_text_file
from epipolar.detection.types import Detection, DetectionStatus
from epipolar.targets.points3d import MIN_POINTS3D, PointTarget

__all__ = ["load_measured_pixels", "MAX_PIXELS_BYTES", "MAX_PIXEL_ROWS"]

#: A measured-pixels file larger than this is refused before it is parsed.
MAX_PIXELS_BYTES = 16 * 1024 * 1024

#: Lines a measured-pixels file may hold.
MAX_PIXEL_ROWS = 1_000_000


def load_measured_pixels(path: PathLike, target: PointTarget, *, image_size: ImageSize) -> list[Detection]:
    """One Detection per image named in the file (in the order first named), ``ids`` as target rows.

    Parameters
    ----------
    path : str or os.PathLike
    target : PointTarget
        Every id in the file must be one of its points.
    image_size : ImageSize
        The size of the images the pixels were measured in.

    Returns
    -------
    list of Detection
        ``found`` for images with at least 6 points, else ``too-few-points``.

    Raises
    ------
    InputError
        If the file does not exist, or ``image_size`` is not an ImageSize.
    FileFormatError
        Too large, no header ``image,id,x,y``, a value that is not a number, an id the
        target lacks, a point given twice for one image, or a pixel outside the image (the
        message names the line).
    """
    if not isinstance(image_size, ImageSize):
        raise InputError(f"the image size: expected an ImageSize, got {type(image_size).__name__}")
    if not isinstance(target, PointTarget):
        raise InputError(f"target: expected a PointTarget, got {type(target).__name__}")
    p = Path(path)
    where = f"measured pixels file {str(path)!r}"
    if p.is_file() and p.stat().st_size > MAX_PIXELS_BYTES:
        raise FileFormatError(f"{where}: {p.stat().st_size} bytes; at most {MAX_PIXELS_BYTES} are read")
    text = read_text_file(p, "measured pixels file")
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if len(lines) > MAX_PIXEL_ROWS + 1:
        raise FileFormatError(f"{where}: {len(lines) - 1} lines; at most {MAX_PIXEL_ROWS} are read")
    rows = list(csv.reader(io.StringIO("\n".join(lines))))
    if not rows or [h.strip().lower() for h in rows[0][:4]] != ["image", "id", "x", "y"]:
        raise FileFormatError(f"{where}: the first line must be the header image,id,x,y")
    index = {int(i): k for k, i in enumerate(target.ids)}
    per_image: dict[str, dict[int, tuple[float, float]]] = {}
    w, h = image_size.cv
    for n, row in enumerate(rows[1:], start=1):
        if len(row) < 4:
            raise FileFormatError(f"{where}: data line {n} has {len(row)} values, expected image,id,x,y")
        name = row[0].strip()
        try:
            pid = int(row[1])
            x, y = float(row[2]), float(row[3])
        except ValueError:
            raise FileFormatError(f"{where}: data line {n}: {','.join(row[:4])[:60]!r} is not image,id,x,y with "
                                  "numbers") from None
        if not (math.isfinite(x) and math.isfinite(y)):
            raise FileFormatError(f"{where}: data line {n}: the pixel is not finite")
        if not (-0.5 <= x <= w - 0.5 and -0.5 <= y <= h - 0.5):
            raise FileFormatError(f"{where}: data line {n}: pixel ({x:g}, {y:g}) is outside a {image_size} image")
        if pid not in index:
            raise FileFormatError(f"{where}: data line {n}: point id {pid} is not in {target.source or 'the target'}")
        seen = per_image.setdefault(name, {})
        if index[pid] in seen:
            raise FileFormatError(f"{where}: data line {n}: point {pid} of {name!r} is given twice")
        seen[index[pid]] = (x, y)
    if not per_image:
        raise FileFormatError(f"{where}: no measured points")
    out = []
    for name, pts in per_image.items():
        ids = np.array(sorted(pts), dtype=np.int64)
        px = np.array([pts[i] for i in ids], dtype=np.float64).reshape(-1, 2)
        if len(ids) < MIN_POINTS3D:
            out.append(Detection(name=name, status=DetectionStatus.TOO_FEW_POINTS,
                                 reason=f"only {len(ids)} points measured, fewer than {MIN_POINTS3D}",
                                 image_size=image_size, corners_px=px, ids=ids, detector="measured"))
        else:
            out.append(Detection(name=name, status=DetectionStatus.FOUND, image_size=image_size, corners_px=px, ids=ids,
                                 detector="measured"))
    return out
