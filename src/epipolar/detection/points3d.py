"""Finding a 3-D target's points in images: the corners of the ArUco markers on a calibration object
(a cube, two boards at an angle), matched to the target's points by marker id and corner.

A :class:`~epipolar.targets.points3d.PointTarget` with a dictionary numbers its points
``4 * marker + corner``; a Detection's ``ids`` are rows of ``target.points_m``, as a board's
are rows of ``board.points_board``, so the calibrators take either.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence

import numpy as np

from epipolar.core.camera import ImageSize
from epipolar.core.errors import InputError
from epipolar.detection.markers import detect_markers
from epipolar.detection.types import Detection, DetectionStatus
from epipolar.sources.images import read_image
from epipolar.targets.points3d import MIN_POINTS3D, PointTarget

__all__ = ["detect_points3d", "detect_points3d_images"]


def detect_points3d(image: np.ndarray, target: PointTarget, *, name: str = "image") -> Detection:
    """The target's marker corners in one image.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) uint8 ndarray
    target : PointTarget
        With a ``dictionary`` (its points are marker corners).
    name : str
        The image's name, kept in the Detection.

    Returns
    -------
    Detection
        Found when at least 6 of the target's points are seen (markers of other ids are
        ignored); else ``no-board`` or ``too-few-points`` with the reason.

    Raises
    ------
    InputError
        If the target has no dictionary (its points are not markers) or the image is not 8-bit.
    """
    if not isinstance(target, PointTarget):
        raise InputError(f"target: expected a PointTarget, got {type(target).__name__}")
    if target.dictionary is None:
        raise InputError(f"{target.source}: the 3-D target names no marker dictionary, so its points cannot be found "
                         "in images; add 'dictionary: DICT_...' to it, or give measured pixels (--pixels)")
    t0 = time.perf_counter()
    size = ImageSize.of(image)
    found = detect_markers(image, target.dictionary)
    rows, corners, unknown = [], [], 0
    index = {int(i): k for k, i in enumerate(target.ids)}
    for m in found:
        hit = False
        for k in range(4):
            r = index.get(4 * m.id + k)
            if r is not None:
                rows.append(r)
                corners.append(m.corners_px[k])
                hit = True
        unknown += not hit
    elapsed = time.perf_counter() - t0
    if not rows:
        why = (f"no {target.dictionary} marker of the target found" if not found else
               f"{len(found)} {target.dictionary} marker(s) found, none of them on the target")
        return Detection(name=name, status=DetectionStatus.NO_BOARD, reason=why, image_size=size, detector="markers",
                         elapsed_s=elapsed)
    order = np.argsort(rows)
    ids = np.asarray(rows, dtype=np.int64)[order]
    px = np.asarray(corners, dtype=np.float64).reshape(-1, 2)[order]
    note = f"{unknown} marker(s) not on the target ignored" if unknown else None
    if len(ids) < MIN_POINTS3D:
        return Detection(name=name, status=DetectionStatus.TOO_FEW_POINTS,
                         reason=f"only {len(ids)} of the target's points seen, fewer than {MIN_POINTS3D}",
                         image_size=size, corners_px=px, ids=ids, detector="markers", elapsed_s=elapsed)
    return Detection(name=name, status=DetectionStatus.FOUND, reason=note, image_size=size, corners_px=px, ids=ids,
                     detector="markers", elapsed_s=elapsed)


def detect_points3d_images(paths: Sequence[str | os.PathLike], target: PointTarget) -> list[Detection]:
    """:func:`detect_points3d` on image files, one Detection each (unreadable files say so).

    Images of another size than the first readable one are ``size-mismatch``.
    """
    out = []
    size = None
    for p in paths:
        r = read_image(p)
        if r.image is None:
            out.append(Detection(name=str(p), status=DetectionStatus.UNREADABLE, reason=r.error, sha1=r.sha1))
            continue
        s = ImageSize.of(r.image)
        if size is None:
            size = s
        elif s != size:
            out.append(Detection(name=str(p), status=DetectionStatus.SIZE_MISMATCH,
                                 reason=f"the image is {s}, the first one {size}", image_size=s, sha1=r.sha1))
            continue
        out.append(detect_points3d(r.image, target, name=str(p)).replace(sha1=r.sha1))
    return out
