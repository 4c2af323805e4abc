"""Middlebury stereo data sets: ``calib.txt`` as a rig, and scenes with their ground truth (the
images, the disparity, the masks) from a scene folder in any of the layouts the sets use.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from epipolar.core.camera import ImageSize
from epipolar.core.checks import describe_value
from epipolar.core.errors import FileFormatError, InputError
from epipolar.core.files import PathLike, read_text_file
from epipolar.io.depth_files import (
    info_txt_ndisp,
    info_txt_scale,
    read_disparity,
    read_single_channel_image,
)
from epipolar.io.fields import check_image_size, check_intrinsics
from epipolar.stereo.rectification import Rectification, rectified_pair
from epipolar.stereo.rig import StereoRig

__all__ = [
    "GroundTruthScene", "import_middlebury", "load_middlebury_scene", "middlebury_scenes", "read_mask",
]


def _middlebury_matrix(text: str, key: str, where: str) -> np.ndarray:
    body = text.strip()
    if not (body.startswith("[") and body.endswith("]")):
        raise FileFormatError(f"{where}: {key!r} must be a matrix [f 0 cx; 0 f cy; 0 0 1], got {describe_value(text)}")
    try:
        rows = [[float(v) for v in row.split()] for row in body[1:-1].split(";")]
    except ValueError:
        raise FileFormatError(f"{where}: {key!r} holds something that is not a number: {describe_value(text)}") from None
    if len(rows) != 3 or any(len(r) != 3 for r in rows):
        raise FileFormatError(f"{where}: {key!r} must be 3x3 ([f 0 cx; 0 f cy; 0 0 1]), got {describe_value(text)}")
    K = np.array(rows)
    check_intrinsics(K, key, where)
    return K


def import_middlebury(path: PathLike) -> tuple[StereoRig, Rectification]:
    """Read a Middlebury 2014 ``calib.txt``: an already-rectified rig without distortion.

    The file gives ``cam0``, ``cam1`` (``[f 0 cx; 0 f cy; 0 0 1]``), ``doffs`` (``cx1 - cx0``,
    pixels), ``baseline`` (millimetres), ``width`` and ``height``. The rectification is the
    identity on both images (marked ``given``: the images come rectified) and ``Q`` gives
    depth = f·baseline / (d + doffs) in metres, Middlebury's own formula (with ``doffs`` as
    written, which may differ from ``cx1 - cx0`` by the files' rounding).

    The scene's disparity range goes with it (``disparity_range_px``): ``0 .. ndisp - 1``,
    the search Middlebury allows a matcher (``ndisp`` is its conservative bound); without
    ``ndisp``, ``vmin .. vmax`` (the tight bounds Middlebury gives for display, which its
    benchmark does not let a matcher use); without either, none.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    (StereoRig, Rectification)

    Raises
    ------
    InputError
        If the file does not exist.
    FileFormatError
        If a field is missing or malformed, the cameras are not rectified (different f or
        cy), or ``doffs`` disagrees with ``cx1 - cx0``.

    References
    ----------
    Scharstein et al., "High-resolution stereo datasets with subpixel-accurate ground
    truth", GCPR 2014; https://vision.middlebury.edu/stereo/data/scenes2014/
    """
    where = f"Middlebury calib file {str(path)!r}"
    text = read_text_file(path, "Middlebury calib file", max_bytes=2**20)
    fields: dict[str, str] = {}
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        key, sep, value = line.partition("=")
        if not sep:
            hint = "; it looks like a KITTI calib.txt: use --format kitti" if ":" in line else ""
            raise FileFormatError(f"{where}: line {n} is not 'name=value': {describe_value(line.strip())}{hint}")
        if key.strip() in fields:
            raise FileFormatError(f"{where}: line {n} gives {describe_value(key.strip())} again; a calib.txt names each value "
                                  "once (which one is right?)")
        fields[key.strip()] = value.strip()
    for key in ("cam0", "cam1", "doffs", "baseline", "width", "height"):
        if key not in fields:
            raise FileFormatError(f"{where}: missing {key!r} (a Middlebury 2014 calib.txt has cam0, cam1, doffs, "
                                  "baseline, width, height)")
    K0, K1 = (_middlebury_matrix(fields[k], k, where) for k in ("cam0", "cam1"))

    def number(key: str) -> float:
        try:
            value = float(fields[key])
        except ValueError:
            raise FileFormatError(f"{where}: {key!r} is {describe_value(fields[key])}, not a number") from None
        if not math.isfinite(value):
            raise FileFormatError(f"{where}: {key!r} is {describe_value(fields[key])}, not a finite number")
        return value

    doffs, baseline_mm, width, height = (number(k) for k in ("doffs", "baseline", "width", "height"))
    disparities = _disparities(fields, number, where)
    if baseline_mm <= 0:
        raise FileFormatError(f"{where}: 'baseline' must be a positive length in millimetres, got {baseline_mm:g}")
    try:
        size = ImageSize(width, height)  # type: ignore[arg-type]  # ImageSize refuses a fraction
    except InputError as exc:
        raise FileFormatError(f"{where}: 'width'/'height': {exc}") from None
    check_image_size(size.width, size.height, "width/height", where)
    for name, i, j in (("fx", 0, 0), ("fy", 1, 1), ("cy", 1, 2)):
        if not math.isclose(K0[i, j], K1[i, j], rel_tol=1e-9):
            raise FileFormatError(f"{where}: cam0 and cam1 differ in {name} ({K0[i, j]:g} and {K1[i, j]:g}): "
                                  "the images are not rectified")
    if K0[0, 1] != 0 or K1[0, 1] != 0:
        raise FileFormatError(f"{where}: cam0 or cam1 has skew; a rectified Middlebury camera has none")
    # The three numbers are written with 3 decimals: they may disagree by 0.0015 px (Pipes: 0.001).
    if not math.isclose(K1[0, 2] - K0[0, 2], doffs, abs_tol=0.002):
        raise FileFormatError(f"{where}: 'doffs' is {doffs:g} but cam1's cx - cam0's cx is "
                              f"{K1[0, 2] - K0[0, 2]:g}; they must agree (doffs is that difference)")
    return rectified_pair(size, K0, K1, baseline_mm * 1e-3, doffs_px=doffs, disparity_range_px=disparities)


def _disparities(fields: dict[str, str], number: Callable[[str], float], where: str) -> tuple[float, float] | None:
    """The scene's disparity range from ``ndisp`` (else ``vmin``/``vmax``), pixels, or None."""
    if "ndisp" in fields:
        ndisp = number("ndisp")
        if not (ndisp >= 2 and ndisp == int(ndisp)):
            raise FileFormatError(f"{where}: 'ndisp' must be a whole number of disparities, 2 or more, got "
                                  f"{describe_value(fields['ndisp'])}")
        return 0.0, ndisp - 1.0
    if "vmin" in fields and "vmax" in fields:
        vmin, vmax = number("vmin"), number("vmax")
        if not vmin < vmax:
            raise FileFormatError(f"{where}: 'vmin' ({vmin:g}) must be below 'vmax' ({vmax:g}) disparity")
        return vmin, vmax
    return None


def read_mask(path: PathLike) -> np.ndarray:
    """Read a Middlebury evaluation mask: 255 = evaluate.

    Middlebury's ``mask0nocc.png`` (2014) and ``nonocc.png`` (2001) hold 255 where a pixel
    is evaluated (non-occluded), 128 where it is occluded and 0 where the truth is unknown;
    only 255 is kept. A grey mask stored as RGB (2001) is read as its one channel.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    (H, W) ndarray of bool
        True where the file holds 255.

    Raises
    ------
    InputError
        If the file does not exist.
    FileFormatError
        If it is not an 8-bit grey image, or holds only 0 and 1 (a 0/1 mask: with the
        255 rule it would evaluate nothing, so it is refused rather than misread).
    """
    raw = read_single_channel_image(path, "mask file")
    if raw.dtype != np.uint8:
        raise FileFormatError(f"mask file {str(path)!r}: is a 16-bit image; a Middlebury mask is 8-bit "
                              "(255 = evaluate)")
    if raw.max() == 1:
        raise FileFormatError(f"mask file {str(path)!r}: holds only 0 and 1; a Middlebury mask uses 255 for the "
                              "pixels to evaluate (128 = occluded, 0 = unknown); save it with 255 for 1")
    return np.asarray(raw == 255)


@dataclass(frozen=True, eq=False)
class GroundTruthScene:
    """A rectified stereo pair with ground-truth disparity for the left image.

    Attributes
    ----------
    name : str
        The folder's name.
    left, right : (H, W, 3) ndarray of uint8
        The images, BGR.
    disparity : (H, W) ndarray of float32
        True disparity of the left image, pixels, NaN where unknown.
    mask : (H, W) ndarray of bool
        Where to evaluate: the non-occluded pixels with known disparity where the scene
        has a mask, else every pixel with known disparity.
    ndisp : int
        How many disparities a matcher must search (``0 .. ndisp-1``): Middlebury's own
        number where it gives one (2014 ``calib.txt``, 2001 ``info.txt``), else
        ``ceil(max disparity)``.
    calib_path : Path or None
        The scene's ``calib.txt`` (2014; :func:`epipolar.io.middlebury.import_middlebury` reads it),
        None for older scenes.
    """

    name: str
    left: np.ndarray
    right: np.ndarray
    disparity: np.ndarray
    mask: np.ndarray
    ndisp: int
    calib_path: Path | None


#: (layout, left, right, ground truth) of each Middlebury layout, in the order they are tried.
_LAYOUTS = (
    ("2014", "im0.png", "im1.png", "disp0GT.pfm"),
    ("2001", "imL.png", "imR.png", "groundtruth.png"),
    ("2003", "im2.png", "im6.png", "disp2.png"),
    ("2005", "view1.png", "view5.png", "disp1.png"),
)

#: 2003 (im2/im6) PNGs store the full-size disparity: x1 at full size, x2 half, x4 quarter.
_SCALE_2003 = ((1700, 1900, 1.0), (850, 950, 2.0), (425, 475, 4.0))

#: 2005/2006 (view1/view5): full size ~1240-1400 px wide x1, half x2, third x3.
_SCALE_2005 = ((1200, 1420, 1.0), (600, 710, 2.0), (400, 474, 3.0))


def _read_colour(path: Path, what: str) -> np.ndarray:
    data = cv2.imdecode(np.fromfile(path, dtype=np.uint8), cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION)
    if data is None or data.size == 0:
        raise FileFormatError(f"{what} {str(path)!r}: not an image OpenCV can decode (unknown format or corrupt)")
    return data


def _calib_ndisp(path: Path) -> int:
    where = f"Middlebury calib file {str(path)!r}"
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise FileFormatError(f"{where}: cannot read it as text ({exc})") from None
    m = re.search(r"^\s*ndisp\s*=\s*(\S+)\s*$", text, flags=re.MULTILINE)
    if m is None:
        raise FileFormatError(f"{where}: no 'ndisp=' line (a Middlebury 2014 calib.txt gives the disparity range "
                              "as ndisp=)")
    try:
        ndisp = int(m.group(1))
    except ValueError:
        raise FileFormatError(f"{where}: 'ndisp' is {m.group(1)!r}, not a whole number") from None
    if ndisp <= 0:
        raise FileFormatError(f"{where}: 'ndisp' must be positive, got {ndisp}")
    return ndisp


def _size_scale(table: tuple[tuple[int, int, float], ...], width: int, layout: str, gt: Path) -> float:
    for lo, hi, scale in table:
        if lo <= width <= hi:
            return scale
    raise InputError(f"ground truth {str(gt)!r}: a Middlebury {layout} image {width} px wide is not one of the known "
                     "sizes, so the disparity scale is not known; pass gt_scale")


def load_middlebury_scene(folder: PathLike, *, gt_scale: float | None = None) -> GroundTruthScene:
    """Read one Middlebury scene folder: the rectified pair, true disparity, mask and ndisp.

    The layouts recognised, by the files in the folder:

    ==========  =====================  ===============================================  ==============
    layout      left, right            ground truth                                     mask
    ==========  =====================  ===============================================  ==============
    2014        im0.png, im1.png       disp0GT.pfm (float, inf unknown); ndisp from     mask0nocc.png
                                       calib.txt
    2001        imL.png, imR.png       groundtruth.png, scale and ndisp in info.txt     nonocc.png
                                       (Tsukuba: 16, 15)
    2003        im2.png, im6.png       disp2.png, x4 at quarter size (450x375), x2      nonocc.png
                                       half, x1 full
    2005/2006   view1.png, view5.png   disp1.png, x2 at half size, x3 third, x1 full    nonocc.png
    ==========  =====================  ===============================================  ==============

    0 is unknown in every PNG. The mask is optional (the 2003 and 2005 sets come without
    one: then every pixel with known disparity is evaluated). Where the folder has no
    ndisp, it is ``ceil(max disparity)``. For 2003 and 2005 the PNG values are the
    full-size disparities, so the scale follows from the image width; an ``info.txt``
    beside the PNG, or ``gt_scale``, overrides it.

    Parameters
    ----------
    folder : str or os.PathLike
    gt_scale : float, optional
        What the ground-truth PNG's values are divided by (ignored for PFM).

    Returns
    -------
    GroundTruthScene

    Raises
    ------
    InputError
        If the folder does not exist or holds none of the layouts (the message lists what
        was looked for), or the scale of a PNG is not known.
    FileFormatError
        If a file cannot be read, or the images, disparity and mask differ in size.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"Middlebury scene {str(folder)!r}: " + ("is a file, not a folder" if folder.exists()
                                                                   else "no such folder"))
    layout = next((lay for lay in _LAYOUTS if all((folder / f).is_file() for f in lay[1:])), None)
    if layout is None:
        looked = "; ".join(f"{a}, {b} and {c} ({name})" for name, a, b, c in _LAYOUTS)
        partial = [f for lay in _LAYOUTS for f in lay[1:] if (folder / f).is_file()]
        found = f" It has {', '.join(partial)} but not the rest of a layout." if partial else ""
        raise InputError(f"Middlebury scene {str(folder)!r}: no known layout; looked for {looked}.{found}")
    name, left_name, right_name, gt_name = layout
    gt_path = folder / gt_name
    left = _read_colour(folder / left_name, "left image")
    right = _read_colour(folder / right_name, "right image")
    calib_path = None
    mask_path = folder / ("mask0nocc.png" if name == "2014" else "nonocc.png")
    if name == "2014":
        disparity = read_disparity(gt_path)
        calib = folder / "calib.txt"
        calib_path = calib if calib.is_file() else None
        ndisp = _calib_ndisp(calib) if calib_path else None
    else:
        scale = gt_scale
        if scale is None and name != "2001":
            scale = info_txt_scale(folder)
            if scale is None:
                table = _SCALE_2003 if name == "2003" else _SCALE_2005
                scale = _size_scale(table, left.shape[1], name, gt_path)
        disparity = read_disparity(gt_path, scale=scale)
        ndisp = info_txt_ndisp(folder) if name == "2001" else None
    for what, path, shape in (("right image", folder / right_name, right.shape[:2]),
                              ("ground truth", gt_path, disparity.shape)):
        if shape != left.shape[:2]:
            raise FileFormatError(f"Middlebury scene {str(folder)!r}: {what} {path.name} is {shape[1]}x{shape[0]} "
                                  f"but {left_name} is {left.shape[1]}x{left.shape[0]}")
    known = np.isfinite(disparity) & (disparity > 0)
    if not known.any():
        raise FileFormatError(f"ground truth {str(gt_path)!r}: holds no known disparity (every pixel is 0 or inf)")
    if mask_path.is_file():
        mask = read_mask(mask_path)
        if mask.shape != disparity.shape:
            raise FileFormatError(f"Middlebury scene {str(folder)!r}: mask {mask_path.name} is "
                                  f"{mask.shape[1]}x{mask.shape[0]} but {left_name} is {left.shape[1]}x{left.shape[0]}")
        mask = mask & known
    else:
        mask = known
    if ndisp is None:
        ndisp = math.ceil(float(np.max(disparity[known])))
    return GroundTruthScene(folder.name, left, right, disparity, mask, int(ndisp), calib_path)


def middlebury_scenes(root: PathLike) -> list[GroundTruthScene]:
    """Read every Middlebury scene folder directly under ``root``, sorted by folder name.

    Sub-folders that hold none of the layouts of :func:`load_middlebury_scene` are skipped.

    Parameters
    ----------
    root : str or os.PathLike

    Returns
    -------
    list of GroundTruthScene

    Raises
    ------
    InputError
        If ``root`` is not a folder or holds no scene.
    """
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"Middlebury folder {str(root)!r}: " + ("is a file, not a folder" if root.exists()
                                                                  else "no such folder"))
    folders = sorted((p for p in root.iterdir() if p.is_dir()), key=lambda p: p.name)
    scenes = [load_middlebury_scene(p) for p in folders
              if any(all((p / f).is_file() for f in lay[1:]) for lay in _LAYOUTS)]
    if not scenes:
        raise InputError(f"Middlebury folder {str(root)!r}: no scene folder in it (a scene folder holds, e.g., "
                         "im0.png, im1.png and disp0GT.pfm)")
    return scenes
