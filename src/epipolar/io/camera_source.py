"""One camera from a camera file or from either side of a rig file, with its projection covariance."""

from __future__ import annotations

import enum
import json
from dataclasses import replace

from epipolar.core.camera import CameraModel
from epipolar.core.errors import FileFormatError, InputError
from epipolar.core.files import PathLike, read_text_file
from epipolar.io.camera_file import load_camera, with_recomputed_covariance
from epipolar.io.rig_file import load_rig_file, same_camera

__all__ = ["RigSide", "file_kind", "load_camera_from"]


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


def load_camera_from(path: PathLike, *, side: RigSide | str | None = None) -> CameraModel:
    """The camera of a camera file, or one camera of a rig file.

    Parameters
    ----------
    path : str or os.PathLike
        A camera file (``epipolar.camera/1``) or a rig file (``epipolar.rig/1``).
    side : {"left", "right"}, optional
        Which camera of a rig file (required for one; refused for a camera file).

    Returns
    -------
    CameraModel
        With its projection covariance when the file has it (or its calibration record to
        recompute it from).

    Raises
    ------
    InputError
        A missing file, a rig file without ``side``, a camera file with one.
    FileFormatError
        A file that is neither, or a field that is wrong.
    """
    kind = file_kind(path)
    if kind == "camera":
        if side is not None:
            raise InputError(f"{str(path)!r} is a camera file (one camera): --camera left/right applies to rig files "
                             "only; leave it out")
        return load_camera(path)
    if side is None:
        raise InputError(f"{str(path)!r} is a rig file (two cameras): say which camera with --camera left or "
                         "--camera right")
    try:
        side = RigSide(str(side).lower())
    except ValueError:
        raise InputError(f"camera: expected 'left' or 'right', got {side!r}") from None
    rig, _, calibration = load_rig_file(path)
    camera = rig.left if side is RigSide.LEFT else rig.right
    mono = getattr(calibration, f"{side.value}_calibration") if calibration is not None else None
    if camera.covariance is None and mono is not None and same_camera(mono.camera, camera):
        mono = with_recomputed_covariance(mono)
        if mono.camera.covariance is not None:
            camera = replace(camera, covariance=mono.camera.covariance)
    return camera
