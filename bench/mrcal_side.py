"""mrcal's side of the projection-uncertainty comparison, run by Debian's own interpreter.

Debian's ``python3-mrcal`` installs for ``/usr/bin/python3``, not for the project's virtual
environment, so ``bench/uncertainty.py`` writes the corners and its own solution to an
``.npz`` file and runs this script with that interpreter (numpy and mrcal only; nothing of
epipolar is imported here)::

    /usr/bin/python3 bench/mrcal_side.py problem.npz answer.npz

It re-solves the same problem with mrcal (from epipolar's solution, regularisation off, so
that both minimise the same cost) and writes mrcal's intrinsics, its board poses and
``mrcal.projection_uncertainty`` (worst direction, at infinity and at a distance) at the
requested pixels.
"""

from __future__ import annotations

import sys

import numpy as np


def main(argv: list[str]) -> int:
    import mrcal

    src, dst = argv
    p = dict(np.load(src, allow_pickle=False))
    lensmodel = str(p["lensmodel"])
    intrinsics = p["intrinsics"].astype(float).reshape(1, -1)
    frames = p["frames_rt_toref"].astype(float)
    observations = p["observations_board"].astype(float)
    n = len(frames)
    indices = np.column_stack([np.arange(n), np.zeros(n), -np.ones(n)]).astype(np.int32)
    inputs = {
        "intrinsics": intrinsics,
        "extrinsics_rt_fromref": np.zeros((0, 6)),
        "frames_rt_toref": frames,
        "points": None,
        "observations_board": observations,
        "indices_frame_camintrinsics_camextrinsics": indices,
        "observations_point": None,
        "indices_point_camintrinsics_camextrinsics": None,
        "lensmodel": lensmodel,
        "imagersizes": p["imagersize"].astype(np.int32).reshape(1, 2),
        "calobject_warp": None,
        "do_optimize_intrinsics_core": True,
        "do_optimize_intrinsics_distortions": True,
        "do_optimize_extrinsics": True,
        "do_optimize_frames": True,
        "do_optimize_calobject_warp": False,
        "calibration_object_spacing": float(p["spacing"]),
        "do_apply_outlier_rejection": False,
        "do_apply_regularization": False,
        "verbose": False,
    }
    stats = mrcal.optimize(**inputs)
    model = mrcal.cameramodel(optimization_inputs=inputs, icam_intrinsics=0)
    q = p["pixels"].astype(float)
    v = mrcal.unproject(q, *model.intrinsics(), normalize=True)
    out = {
        "intrinsics": inputs["intrinsics"][0],
        "frames_rt_toref": inputs["frames_rt_toref"],
        "rms_px": np.array(stats["rms_reproj_error__pixels"]),
        "sigma_inf": mrcal.projection_uncertainty(v, model, atinfinity=True, what="worstdirection-stdev"),
    }
    if "distance_m" in p:
        out["sigma_dist"] = mrcal.projection_uncertainty(v * float(p["distance_m"]), model, atinfinity=False,
                                                         what="worstdirection-stdev")
    np.savez(dst, **out)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
