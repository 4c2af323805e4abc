"""The files of one depth frame, as ``epipolar depth`` writes them, for library users too.

:func:`write_depth_outputs` writes, into one folder, in the rectified left camera's frame:

======================  ====================================================================
``disparity.pfm``       float32 pixels, Middlebury's layout, ``inf`` = no value (holes filled
                        unless the options say not; ``measured.png`` says which)
``measured.png``        255 measured, 128 filled, 0 none
``depth.npy``           float32 metres, NaN = no measurement
``depth.png``           16-bit millimetres, 0 = no measurement
``cloud.ply``           binary, coloured, metres, within the working range
``disparity_color.png`` false-colour disparity with a scale bar (``depth_color.png`` likewise)
``confidence.png``      the WLS filter's confidence, when it ran
``summary.json``        what was done and what came out
======================  ====================================================================

Depth, ``depth.png`` and the cloud hold measured pixels only: a filled hole is a guess.
Every file is written atomically.
"""

from __future__ import annotations

import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from epipolar.core.files import PathLike, atomic_write_bytes, atomic_write_text, write_image
from epipolar.depth.colour import colorize
from epipolar.depth.stereo_depth import DepthFrame, StereoDepth, point_cloud
from epipolar.io.depth_files import write_depth_png, write_pfm, write_ply

__all__ = ["DEPTH_OUTPUT_NAMES", "DepthOutputs", "write_depth_outputs"]


#: The names of the files :func:`write_depth_outputs` may write (``confidence.png`` with WLS only).
DEPTH_OUTPUT_NAMES = ("disparity.pfm", "measured.png", "depth.npy", "depth.png", "cloud.ply", "disparity_color.png",
                      "depth_color.png", "confidence.png", "summary.json")


@dataclass(frozen=True, kw_only=True)
class DepthOutputs:
    """What :func:`write_depth_outputs` wrote.

    Attributes
    ----------
    folder : Path
    files : tuple of Path
        Every file written, ``summary.json`` last.
    summary : dict
        The content of ``summary.json``.
    """

    folder: Path
    files: tuple[Path, ...]
    summary: dict[str, Any] = field(repr=False)


def _stats(values: np.ndarray) -> dict[str, Any]:
    v = values[np.isfinite(values)]
    if v.size == 0:
        return {"n": 0}
    p = np.percentile(v, [5, 50, 95])
    return {"n": int(v.size), "p5": round(float(p[0]), 4), "median": round(float(p[1]), 4),
            "p95": round(float(p[2]), 4)}


def write_depth_outputs(out_dir: PathLike, frame: DepthFrame, engine: StereoDepth, *, near_m: float | None = None,
                        far_m: float | None = None, voxel_m: float | None = None,
                        rig_name: str | None = None, range_from: str | None = None) -> DepthOutputs:
    """Write the depth files of one frame (see the module's table) and return what was written.

    Parameters
    ----------
    out_dir : path
        The folder (created if missing).
    frame : DepthFrame
        From ``engine(left, right)``.
    engine : StereoDepth
        The engine that measured ``frame``: its options, disparity range and uncertainty go
        into the summary.
    near_m, far_m : float, optional
        The working range: the cloud and the depth colour map are clipped to it. Without it
        the cloud holds every measured point and the colour map spans the 1st to 99th
        percentile of depth.
    voxel_m : float, optional
        Thin the cloud to one point per voxel of this side.
    rig_name : str, optional
        What to call the rig in the summary (its file name).
    range_from : str, optional
        Where the disparity range searched came from, in words, for the summary
        (``disparity_range_from``).

    Returns
    -------
    DepthOutputs

    Raises
    ------
    InputError
        If a file cannot be written (the message names it).
    """
    out = Path(out_dir)
    dmap = frame.disparity
    rect = frame.rectification
    written = [write_pfm(out / "disparity.pfm", dmap.disparity)]
    mask = np.where(dmap.measured, 255, np.where(dmap.valid, 128, 0)).astype(np.uint8)
    written.append(write_image(out / "measured.png", mask))
    buffer = io.BytesIO()
    np.save(buffer, frame.depth_m.astype(np.float32))
    written.append(atomic_write_bytes(out / "depth.npy", buffer.getvalue()))
    dropped = write_depth_png(out / "depth.png", frame.depth_m)
    written.append(out / "depth.png")
    cloud_near, cloud_far = (near_m, far_m) if near_m is not None and far_m is not None else (0.0, math.inf)
    points, colors = point_cloud(frame, near_m=cloud_near, far_m=cloud_far)
    n_points = write_ply(out / "cloud.ply", points, colors, voxel_m=voxel_m)
    written.append(out / "cloud.ply")
    d_lo = dmap.options.min_disparity  # the range this frame searched (a coarse pass may have chosen it)
    d_hi = d_lo + dmap.options.num_disparities
    written.append(write_image(out / "disparity_color.png",
                               colorize(dmap.disparity, vmin=float(d_lo), vmax=float(d_hi), label="disparity",
                                        unit="px")))
    z = frame.depth_m[np.isfinite(frame.depth_m)]
    if near_m is not None and far_m is not None and math.isfinite(far_m):
        z_lo, z_hi = near_m, far_m
    else:
        z_lo, z_hi = (float(np.percentile(z, 1)), float(np.percentile(z, 99))) if z.size else (0.0, 1.0)
    if not z_hi > z_lo:
        z_hi = z_lo + 1.0
    written.append(write_image(out / "depth_color.png",
                               colorize(frame.depth_m, vmin=z_lo, vmax=z_hi, label="depth", unit="m")))
    if dmap.confidence is not None:
        written.append(write_image(out / "confidence.png", np.round(dmap.confidence * 255).astype(np.uint8)))
    summary = {
        "rig": rig_name,
        "frame": "rectified left camera (x right, y down, z forward, metres)",
        "image_size": list(rect.image_size.cv),
        "focal_px": round(rect.focal_px, 4),
        "baseline_m": round(rect.baseline_m, 6),
        "range_m": None if near_m is None else [near_m, None if far_m is None or math.isinf(far_m) else far_m],
        "disparity_range_px": [int(d_lo), int(d_hi)],
        "disparity_range_from": range_from,
        "options": dmap.options.to_dict(),
        "measured_fraction": round(dmap.measured_fraction, 4),
        "filled_fraction": round(float(dmap.filled.mean()), 4),
        "depth_m": _stats(frame.depth_m),
        "disparity_sigma_px": engine.disparity_sigma_px,
        "depth_sigma_m_at_median": (None if z.size == 0 else round(float(engine.sigma_at(float(np.median(z)))), 5)),
        "cloud_points": n_points,
        "depth_png_dropped": dropped,
        "time_s": {k: round(v, 4) for k, v in {**frame.time_s, **{f"disparity_{k}": v
                                                                  for k, v in dmap.time_s.items()}}.items()},
        "files": [p.name for p in written] + ["summary.json"],
    }
    written.append(atomic_write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n"))
    return DepthOutputs(folder=out, files=tuple(written), summary=summary)
