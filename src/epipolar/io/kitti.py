"""KITTI calibration files (``calib_cam_to_cam.txt``, the odometry ``calib.txt``) as rectified rigs.
"""

from __future__ import annotations

import numpy as np

from epipolar.core.camera import ImageSize
from epipolar.core.checks import describe_value
from epipolar.core.errors import FileFormatError, InputError
from epipolar.core.files import PathLike, read_text_file
from epipolar.io.fields import check_image_size, check_intrinsics
from epipolar.stereo.rectification import Rectification, rectified_pair
from epipolar.stereo.rig import StereoRig

__all__ = ["import_kitti", "KITTI_DISPARITY_RANGE_PX"]

#: The disparities KITTI's driving scenes hold in practice, pixels: ``0 .. 192``, the search the
#: KITTI stereo methods use (192 px is 2.0 m for the colour pair of the odometry set; nearer is
#: rare from a car's roof). Carried by an imported KITTI rig as its ``disparity_range_px``.
KITTI_DISPARITY_RANGE_PX = (0.0, 192.0)


def _kitti_cameras(cameras: str | tuple[int, int] | list[int]) -> tuple[int, int]:
    parts: list[str] | list[int]
    if isinstance(cameras, str):
        parts = [p.strip() for p in cameras.split(",")]
    elif isinstance(cameras, (tuple, list)):
        parts = list(cameras)
    else:
        parts = []
    try:
        pair = tuple(int(p) for p in parts)
    except (TypeError, ValueError):
        pair = ()
    if len(pair) != 2 or not all(0 <= c <= 3 for c in pair) or pair[0] == pair[1]:
        raise InputError(f"cameras: expected two different KITTI cameras LEFT,RIGHT from 0-3, such as '2,3' "
                         f"(colour) or '0,1' (grey), got {cameras!r}")
    return pair


def import_kitti(path: PathLike, *, cameras: str | tuple[int, int] = "2,3",
                 image_size: ImageSize | None = None) -> tuple[StereoRig, Rectification]:
    """Read a KITTI ``calib.txt``: an already-rectified rig without distortion.

    KITTI gives each camera's rectified projection ``P0 .. P3`` (odometry ``calib.txt``;
    ``P_rect_00 .. P_rect_03`` in the raw data's ``calib_cam_to_cam.txt``, with ``S_rect``
    the image size). The two cameras chosen must share K; the baseline is
    ``(P_left[0, 3] - P_right[0, 3]) / fx`` (0.532 m for the colour pair 2,3 of the
    odometry set with fx = 718.856). The few millimetres of y and z offset KITTI's
    matrices also hold are left out: the images are used as rectified (the rectification is
    marked ``given``), with :data:`KITTI_DISPARITY_RANGE_PX` as the scenes' disparity range.

    Parameters
    ----------
    path : str or os.PathLike
    cameras : str or (int, int)
        ``"LEFT,RIGHT"``: ``"2,3"`` (colour, default) or ``"0,1"`` (grey).
    image_size : ImageSize, optional
        Required when the file has no ``S_rect`` (odometry's calib.txt does not: its images
        are 1241x376 in sequences 00-02; look at any image of the sequence).

    Returns
    -------
    (StereoRig, Rectification)

    Raises
    ------
    InputError
        If the file does not exist, ``cameras`` is not two of 0-3, the right camera is left
        of the left one, or the image size is missing or disagrees with ``S_rect``.
    FileFormatError
        If a projection matrix is missing or malformed, or the two do not share K.

    References
    ----------
    Geiger, Lenz, Urtasun, "Are we ready for autonomous driving? The KITTI vision benchmark
    suite", CVPR 2012.
    """
    pair = _kitti_cameras(cameras)
    if image_size is not None and not isinstance(image_size, ImageSize):
        image_size = ImageSize(*image_size)
    where = f"KITTI calib file {str(path)!r}"
    text = read_text_file(path, "KITTI calib file", max_bytes=2**20)
    values: dict[str, list[str]] = {}
    for n, line in enumerate(text.splitlines(), 1):
        key, sep, rest = line.partition(":")
        if sep:
            if key.strip() in values:
                raise FileFormatError(f"{where}: line {n} gives {describe_value(key.strip())} again; a calib.txt "
                                      "names each matrix once (which one is right?)")
            values[key.strip()] = rest.split()

    def numbers(key: str, n: int) -> np.ndarray:
        try:
            out = np.array([float(v) for v in values[key]])
        except ValueError:
            raise FileFormatError(f"{where}: {key!r} holds something that is not a number") from None
        if out.size != n or not np.all(np.isfinite(out)):
            raise FileFormatError(f"{where}: {key!r} must hold {n} finite numbers, got {len(values[key])}")
        return out

    P = []
    for c in pair:
        p_key = next((k for k in (f"P{c}", f"P_rect_0{c}") if k in values), None)
        if p_key is None:
            hint = "; it looks like a Middlebury calib.txt: use --format middlebury" if "cam0=" in text else ""
            raise FileFormatError(f"{where}: no P{c} (or P_rect_0{c}) for camera {c}; a KITTI calib.txt has "
                                  f"lines 'P0: 12 numbers' .. 'P3: ...'{hint}")
        Pc = numbers(p_key, 12).reshape(3, 4)
        check_intrinsics(Pc[:, :3], p_key, where)
        P.append((p_key, Pc))
    (key_l, P_l), (key_r, P_r) = P
    if not np.allclose(P_l[:, :3], P_r[:, :3], rtol=1e-9, atol=0):
        raise FileFormatError(f"{where}: {key_l} and {key_r} have different K (their left 3x3); the cameras of a "
                              "rectified KITTI pair share it")
    K = P_l[:, :3].copy()
    baseline_m = (P_l[0, 3] - P_r[0, 3]) / K[0, 0]
    if baseline_m <= 0:
        raise InputError(f"{where}: camera {pair[1]} is to the left of camera {pair[0]} (baseline "
                         f"{baseline_m:.4g} m); swap them: cameras '{pair[1]},{pair[0]}'")
    size = None
    s_key = f"S_rect_0{pair[0]}"
    if s_key in values:
        w, h = numbers(s_key, 2)
        try:
            size = ImageSize(w, h)
        except InputError as exc:
            raise FileFormatError(f"{where}: {s_key!r}: {exc}") from None
    if size is None and image_size is None:
        raise InputError(f"{where}: the file gives no image size (KITTI odometry's calib.txt does not); pass it with "
                         "--image-size WxH (1241x376 for odometry sequences 00-02; any image of the sequence "
                         "tells)")
    if size is not None and image_size is not None and size != image_size:
        raise InputError(f"{where}: {s_key} says the image size is {size} but {image_size} was given "
                         "(leave --image-size out)")
    size = size or image_size
    assert size is not None  # one of the two, checked above
    check_image_size(size.width, size.height, s_key if s_key in values else "--image-size", where)
    return rectified_pair(size, K, K.copy(), float(baseline_m), disparity_range_px=KITTI_DISPARITY_RANGE_PX)
