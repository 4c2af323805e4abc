"""One camera from a camera file or from either side of a rig file, with its projection covariance."""

from __future__ import annotations

import enum
import json
from dataclasses import replace

from epipolar.calibration.setups import CameraSetup
from epipolar.core.camera import CameraModel
from epipolar.core.errors import FileFormatError, InputError
from epipolar.core.files import PathLike, read_text_file
from epipolar.io.camera_file import load_camera, open_camera_file, with_recomputed_covariance
from epipolar.io.rig_file import open_rig, same_camera

__all__ = ["RigSide", "file_kind", "load_camera_from", "open_camera"]


class RigSide(enum.StrEnum):
    LEFT = "left"
    RIGHT = "right"


def file_kind(path: PathLike) -> str:
    """``"rig"`` or ``"camera"``, from the file's ``format`` field (a file that is not JSON counts as a
    camera file, whose loader then says what is wrong with it)."""
    try:
        data = json.loads(read_text_file(path, "camera or rig file"))
    except (json.JSONDecodeError, FileFormatError):
        return "camera"
    fmt = data.get("format") if isinstance(data, dict) else None
    if isinstance(fmt, str) and fmt.split("/")[0] in ("epipolar.rig", "epipolar.stereo"):
        return "rig"
    return "camera"


def open_camera(path: PathLike, *, side: RigSide | str | None = None) -> CameraSetup:
    """The camera of a camera file, or one camera of a rig file, as a
    :class:`~epipolar.calibration.setups.CameraSetup` (the model and its calibration record).

    Parameters
    ----------
    path : str or os.PathLike
        A camera file (``epipolar.camera/1``) or a rig file (``epipolar.rig/1``).
    side : {"left", "right"}, optional
        Which camera of a rig file (required for one; refused for a camera file).

    Returns
    -------
    CameraSetup
        Its camera carries its projection covariance when the file has it (or a calibration
        record to recompute it from).

    Raises
    ------
    InputError
        A missing file, a rig file without ``side``, a camera file with one.
    FileFormatError
        A file that is neither, or a field that is wrong.

    Examples
    --------
    >>> cam = epipolar.open_camera("camera.json")                 # doctest: +SKIP
    >>> cam.camera.fx, cam.calibration.verdict                    # doctest: +SKIP
    """
    kind = file_kind(path)
    if kind == "camera":
        if side is not None:
            raise InputError(f"{str(path)!r} is a camera file (one camera): a side (left/right) applies to rig "
                             "files only; leave it out")
        return open_camera_file(path)
    if side is None:
        raise InputError(f"{str(path)!r} is a rig file (two cameras): say which camera, left or right "
                         "(--side left or --side right)")
    try:
        side = RigSide(str(side).lower())
    except ValueError:
        raise InputError(f"side: expected 'left' or 'right', got {side!r}") from None
    setup = open_rig(path).camera(side.value)
    camera, mono = setup.camera, setup.calibration
    if camera.covariance is None and mono is not None and same_camera(mono.camera, camera):
        mono = with_recomputed_covariance(mono)
        if mono.camera.covariance is not None:
            camera = replace(camera, covariance=mono.camera.covariance)
    return replace(setup, camera=camera, calibration=mono, source=f"{path} ({side.value})")


def load_camera_from(path: PathLike, *, side: RigSide | str | None = None) -> CameraModel:
    """The camera model of a camera file, or of one camera of a rig file (:func:`open_camera`).

    A camera file's model is read as :func:`~epipolar.io.camera_file.load_camera` reads it (a
    calibration record that a newer release wrote differently does not stop it loading).
    """
    if side is None and file_kind(path) == "camera":
        return load_camera(path)
    return open_camera(path, side=side).camera
