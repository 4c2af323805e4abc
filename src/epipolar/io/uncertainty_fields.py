"""The projection-uncertainty blocks of camera and rig files: the covariance a camera carries and
the coarse map of its calibration.

Both blocks are optional (files written before them still load), and a reader that finds
one checks it as strictly as any other field::

    "projection_covariance": {
      "method": "cross-reprojection", "noise_px": 0.041, "n_views": 20,
      "parameters": ["fx", "fy", "cx", "cy", "k1", ..., "wx", "wy", "wz", "tx", "ty", "tz"],
      "matrix": [[...], ...]                    # (4 + n_dist + 6) square, pixels, radians, metres
    },
    "uncertainty": {
      "distance_m": null,                       # null: points at infinity
      "cells": [16, 12],
      "sigma_px": [[...16 values...], ... 12 rows],
      "median_px": 0.16, "p95_px": 0.28, "worst_px": 0.61, "worst_at_px": [0, 0],
      "centre_px": 0.05,
      "region_px": null,                        # [x0, y0, x1, y1] of --use-region; null: the whole image
      "corner_sigma_px": [0.61, 0.55, 0.58, 0.52],   # at the region's four exact corners (null: no ray)
      "outside_fraction": 0.0, "outside_where": ""   # share of the region the model maps no ray to
    }

The figures (median, p95, worst, centre, corners, outside) are those of the region; ``sigma_px``
covers the whole image. Files written before the region fields load with the whole image.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from epipolar.calibration.uncertainty import parameter_names
from epipolar.calibration.uncertainty_types import FrameMethod, UncertaintyMap, UseRegion
from epipolar.core.camera import ImageSize, LensModel, ProjectionCovariance
from epipolar.core.errors import InputError
from epipolar.io.fields import (
    bad_field,
    field_array,
    field_enum,
    field_integer,
    field_number,
    field_object,
    member_number,
    require_field,
)

__all__ = [
    "COVARIANCE_FIELD", "MAP_FIELD", "covariance_from_dict", "covariance_to_dict", "map_from_dict", "map_to_dict",
]

COVARIANCE_FIELD = "projection_covariance"

MAP_FIELD = "uncertainty"

_MAX_CELLS = 256  # per side: a coarse map, never an image


def covariance_to_dict(cov: ProjectionCovariance, model: LensModel) -> dict[str, Any]:
    return {
        "method": cov.method,
        "noise_px": cov.noise_px,
        "n_views": cov.n_views,
        "parameters": list(parameter_names(model)),
        "matrix": cov.matrix,
    }


def covariance_from_dict(value: Any, model: LensModel, where: str) -> ProjectionCovariance:
    """The covariance block of a camera, checked against the camera's lens model."""
    f = COVARIANCE_FIELD
    block = field_object(value, f, where, "the projection covariance")
    names = list(parameter_names(model))
    if block.get("parameters") != names:
        raise bad_field(where, f"{f}.parameters", f"expected the {model} model's {names!r}, got "
                        f"{block.get('parameters')!r}")
    method = field_enum(require_field(block, "method", where, f"{f}."), f"{f}.method", where, FrameMethod, "method").value
    n = len(names)
    matrix = field_array(require_field(block, "matrix", where, f"{f}."), f"{f}.matrix", where, shape=(n, n))
    noise = field_number(require_field(block, "noise_px", where, f"{f}."), f"{f}.noise_px", where)
    n_views = field_integer(require_field(block, "n_views", where, f"{f}."), f"{f}.n_views", where)
    try:
        return ProjectionCovariance(matrix=matrix, method=method, noise_px=noise, n_views=n_views)
    except InputError as exc:
        raise bad_field(where, f"{f}.matrix", str(exc).split(": ", 1)[-1]) from None


def map_to_dict(umap: UncertaintyMap) -> dict[str, Any]:
    return {
        "distance_m": umap.distance_m,
        "cells": list(umap.cells),
        "sigma_px": umap.sigma_px,
        "median_px": umap.median_px,
        "p95_px": umap.p95_px,
        "worst_px": umap.worst_px,
        "worst_at_px": umap.worst_at_px,
        "centre_px": umap.centre_px,
        "region_px": None if umap.region is None else umap.region.to_list(),
        "corner_sigma_px": umap.corner_sigma_px,
        "outside_fraction": umap.outside_fraction,
        "outside_where": umap.outside_where,
        **({"dark_fraction": umap.dark_fraction} if umap.image_circle is not None else {}),
    }


def map_from_dict(value: Any, size: ImageSize, where: str, field: str = MAP_FIELD) -> UncertaintyMap:
    """The coarse uncertainty map of a camera of ``size``."""
    block = field_object(value, field, where, "the projection uncertainty map")
    cells = require_field(block, "cells", where, f"{field}.")
    if not isinstance(cells, list) or len(cells) != 2:
        raise bad_field(where, f"{field}.cells", f"expected [columns, rows], got {cells!r}")
    cols = field_integer(cells[0], f"{field}.cells", where, minimum=1)
    rows = field_integer(cells[1], f"{field}.cells", where, minimum=1)
    if cols > _MAX_CELLS or rows > _MAX_CELLS:
        raise bad_field(where, f"{field}.cells", f"expected at most {_MAX_CELLS} cells a side, got {cols}x{rows}")
    sigma = field_array(require_field(block, "sigma_px", where, f"{field}."), f"{field}.sigma_px", where,
                        shape=(rows, cols), null_is_nan=True)
    if np.any(sigma < 0):
        raise bad_field(where, f"{field}.sigma_px", "holds a negative standard deviation")

    def number(key: str) -> float:
        return member_number(block, key, field, where)

    distance = field_number(block.get("distance_m"), f"{field}.distance_m", where, nullable=True)
    if distance is not None and not distance > 0:
        raise bad_field(where, f"{field}.distance_m", f"expected a positive distance in metres or null, got {distance!r}")
    at = field_array(require_field(block, "worst_at_px", where, f"{field}."), f"{field}.worst_at_px", where,
                     shape=(2,), null_is_nan=True)
    region = None
    if block.get("region_px") is not None:
        box = field_array(block["region_px"], f"{field}.region_px", where, shape=(4,))
        try:
            region = UseRegion(*box.tolist()).check_inside(size, f"{field}.region_px")
        except InputError as exc:
            raise bad_field(where, f"{field}.region_px", str(exc).split(": ", 1)[-1]) from None
    corners = np.full(4, np.nan)
    if block.get("corner_sigma_px") is not None:
        corners = field_array(block["corner_sigma_px"], f"{field}.corner_sigma_px", where, shape=(4,),
                              null_is_nan=True)
        if np.any(corners < 0):
            raise bad_field(where, f"{field}.corner_sigma_px", "holds a negative standard deviation")
    outside = field_number(block.get("outside_fraction", 0.0), f"{field}.outside_fraction", where)
    if not 0.0 <= outside <= 1.0:
        raise bad_field(where, f"{field}.outside_fraction", f"expected a share from 0 to 1, got {outside!r}")
    outside_where = block.get("outside_where", "")
    if not isinstance(outside_where, str) or len(outside_where) > 200:
        raise bad_field(where, f"{field}.outside_where", "expected a short text")
    dark = field_number(block.get("dark_fraction", 0.0), f"{field}.dark_fraction", where)
    if not 0.0 <= dark <= 1.0:
        raise bad_field(where, f"{field}.dark_fraction", f"expected a share from 0 to 1, got {dark!r}")
    return UncertaintyMap(image_size=size, sigma_px=sigma, distance_m=distance, median_px=number("median_px"),
                          p95_px=number("p95_px"), worst_px=number("worst_px"), worst_at_px=at,
                          centre_px=number("centre_px"), region=region, corner_sigma_px=corners,
                          outside_fraction=outside, outside_where=outside_where, dark_fraction=dark)
