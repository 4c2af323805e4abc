"""File formats for stereo results: disparity maps, depth maps and point clouds.

- **PFM** (:func:`read_pfm`, :func:`write_pfm`): float32 images, Middlebury's format for
  ground truth. ``inf`` marks unknown pixels.
- **Disparity** (:func:`read_disparity`): PFM, ``.npy`` or an integer PNG whose values
  are ``scale · disparity`` with 0 = unknown. The scale is never guessed: it comes from
  the caller or from the ``info.txt`` Middlebury puts next to such files.
- **Depth PNG** (:func:`write_depth_png`, :func:`read_depth_png`): 16-bit millimetres,
  0 = invalid (as RealSense, Azure Kinect and TUM RGB-D write them, up to 65.535 m).
- **PLY** (:func:`write_ply`, :func:`read_ply`): point clouds in metres, optionally
  coloured, optionally thinned to one point per voxel.

In-memory conventions: disparity in pixels and depth in metres as float32, with NaN where
there is no value (files use ``inf`` or 0 for it, and readers turn that into NaN). Points
are in the rectified left camera frame (``docs/conventions.md``), metres.

Errors follow :mod:`epipolar.io`: a missing file or a bad argument is an
:class:`~epipolar.core.errors.InputError`, a file whose content is not what its format says is a
:class:`~epipolar.core.errors.FileFormatError`; both name the file. Writers are atomic
(:func:`epipolar.core.files.atomic_write_bytes`) and, like every writer of :mod:`epipolar.io`,
create missing parent folders.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike

from epipolar.core.checks import check_2d, describe_value
from epipolar.core.errors import FileFormatError, InputError
from epipolar.core.files import PathLike, atomic_write_bytes, write_image
from epipolar.core.version import __version__

__all__ = [
    "check_input_file", "DEPTH_PNG_MAX_M", "info_txt_ndisp", "info_txt_scale", "PathLike",
    "read_depth_png", "read_disparity", "read_input_bytes", "read_pfm", "read_ply",
    "read_single_channel_image", "write_depth_png", "write_pfm", "write_ply",
]


#: The largest depth a 16-bit millimetre PNG holds, metres.
DEPTH_PNG_MAX_M = 65.535

#: What the common integer disparity encodings are, for the error that asks for a scale.
_SCALE_HELP = (
    "an integer disparity PNG holds disparity x scale with 0 = unknown, and the scale depends on where it "
    "comes from: Middlebury 2001 (Tsukuba groundtruth.png) x16, some 2001 sets (Venus, Sawtooth) x8, "
    "2003 quarter size (Cones, Teddy disp2.png) x4, 2005/2006 half size (disp1.png) x2, third size x3, "
    "KITTI 16-bit x256, OpenCV StereoSGBM/StereoBM fixed point x16"
)


def check_input_file(path: PathLike, what: str) -> Path:
    """``path`` as a Path, or an InputError that names it (missing, a folder)."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{what} {str(path)!r}: no such file")
    if path.is_dir():
        raise InputError(f"{what} {str(path)!r}: is a folder, not a file")
    return path


def read_input_bytes(path: PathLike, what: str) -> bytes:
    """The bytes of a file, or an InputError that names it (missing, a folder, unreadable)."""
    path = check_input_file(path, what)
    try:
        return path.read_bytes()
    except OSError as exc:
        raise InputError(f"{what} {str(path)!r}: cannot read it ({exc.strerror or exc})") from None


def read_single_channel_image(path: PathLike, what: str) -> np.ndarray:
    """An 8- or 16-bit image file as one channel, exactly as stored (no scaling, no EXIF rotation).

    A grey image stored as RGB (Middlebury 2001 does this) gives its one channel; an
    image whose colour channels differ is a :class:`FileFormatError` (it is a picture,
    not a map of values).
    """
    where = f"{what} {str(path)!r}"
    data = read_input_bytes(path, what)
    if not data:
        raise FileFormatError(f"{where}: the file is empty")
    image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED | cv2.IMREAD_IGNORE_ORIENTATION)
    if image is None or image.size == 0:
        raise FileFormatError(f"{where}: not an image OpenCV can decode (unknown format or corrupt)")
    if image.ndim == 3:
        colour = image[..., :3]
        if not (np.array_equal(colour[..., 0], colour[..., 1]) and np.array_equal(colour[..., 0], colour[..., 2])):
            raise FileFormatError(f"{where}: is a colour image (its channels differ), but it should hold one value "
                                  "per pixel; a colour-coded picture of a map cannot be read back as values")
        image = np.ascontiguousarray(colour[..., 0])
    if image.dtype not in (np.uint8, np.uint16):
        raise FileFormatError(f"{where}: holds {image.dtype} pixels; expected an 8- or 16-bit integer image")
    return image


_PFM_HEADER = re.compile(rb"\A(P[Ff])\s+(\d+)\s+(\d+)\s+(\S+)(\r?\n|\s)")


def read_pfm(path: PathLike) -> np.ndarray:
    """Read a PFM (portable float map) file, Middlebury's format for disparity ground truth.

    The header is ``Pf`` (one channel) or ``PF`` (three), ``<width> <height>``, and a scale
    whose **sign** gives the byte order (negative: little-endian). Rows are stored bottom
    to top; they are returned top to bottom.

    The scale's magnitude is **not** applied. Middlebury 2014 files say ``-0.003922``
    (1/255) and their raw floats are the disparities in pixels (Adirondack: 9.5 to 63.0,
    inside its ``calib.txt`` ``vmin=8``/``vmax=65``). ``cv2.imread`` divides by the
    magnitude, so on these files it returns values **255 times too large**: do not read
    disparity PFMs with it.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    (H, W) or (H, W, 3) ndarray of float32
        Rows top to bottom. Channels as stored (PFM stores RGB). ``inf`` and NaN are kept
        (Middlebury marks unknown disparity with ``inf``; :func:`read_disparity` turns it
        into NaN).

    Raises
    ------
    InputError
        If the file does not exist or cannot be read.
    FileFormatError
        If the header is not a PFM header, a size or the scale is invalid, or the file
        holds fewer or more bytes than the header announces.
    """
    where = f"PFM file {str(path)!r}"
    data = read_input_bytes(path, "PFM file")
    m = _PFM_HEADER.match(data[:256])
    if m is None:
        start = data[:2]
        if start[:1] == b"P" and start[1:2] in (b"f", b"F"):
            raise FileFormatError(f"{where}: the header is damaged; a PFM header is 'Pf' (or 'PF' for colour), "
                                  "'<width> <height>' and a scale, each on its own line")
        raise FileFormatError(f"{where}: not a PFM file (it starts with {start!r}, not 'Pf' or 'PF')")
    kind, w_text, h_text, scale_text, _ = m.groups()
    width, height = int(w_text), int(h_text)
    channels = 3 if kind == b"PF" else 1
    if width <= 0 or height <= 0:
        raise FileFormatError(f"{where}: the header gives a size of {width}x{height}; both must be positive")
    try:
        scale = float(scale_text)
    except ValueError:
        raise FileFormatError(f"{where}: the scale {scale_text.decode('latin-1')!r} is not a number") from None
    if not math.isfinite(scale) or scale == 0:
        raise FileFormatError(f"{where}: the scale is {scale_text.decode('latin-1')!r}; it must be a non-zero "
                              "number (its sign gives the byte order: negative = little-endian)")
    pixels = data[m.end():]
    expected = width * height * channels * 4
    if len(pixels) != expected:
        shape = f"{width} x {height}" + (" x 3 channels" if channels == 3 else "")
        if len(pixels) < expected:
            raise FileFormatError(f"{where}: truncated: it holds {len(pixels)} bytes of pixels, but {shape} float32 "
                                  f"needs {expected}")
        raise FileFormatError(f"{where}: it holds {len(pixels)} bytes of pixels, {len(pixels) - expected} more than "
                              f"{shape} float32 needs ({expected}); the header's size is wrong")
    dtype = np.dtype("<f4") if scale < 0 else np.dtype(">f4")
    dims: tuple[int, ...] = (height, width, 3) if channels == 3 else (height, width)
    values = np.frombuffer(pixels, dtype=dtype).reshape(dims)
    return np.ascontiguousarray(values[::-1], dtype=np.float32)


def write_pfm(path: PathLike, array: ArrayLike) -> Path:
    """Write a float32 PFM file: little-endian (scale ``-1.0``), rows bottom to top.

    NaN is written as ``+inf``, Middlebury's mark for "no value", so the file reads back
    with :func:`read_disparity` as NaN where the array had NaN.

    Parameters
    ----------
    path : str or os.PathLike
        Written atomically; missing parent folders are created.
    array : (H, W) or (H, W, 3) array_like
        Real values; a (H, W, 3) array is written as a colour ``PF`` file in its channel
        order (PFM readers expect RGB).

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    InputError
        If the array is not (H, W) or (H, W, 3) real numbers, or the file cannot be written.
    """
    a = np.asarray(array)
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[..., 0]
    if not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] == 3)):
        raise InputError(f"a PFM file holds an array of (H, W) or (H, W, 3), got shape {a.shape}")
    if a.size == 0:
        raise InputError(f"a PFM file cannot hold an empty array (shape {a.shape})")
    if not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer) or a.dtype == bool):
        raise InputError(f"a PFM file holds real numbers, got dtype {a.dtype}")
    values = a.astype("<f4")
    values[np.isnan(values)] = np.inf
    kind = "PF" if values.ndim == 3 else "Pf"
    header = f"{kind}\n{values.shape[1]} {values.shape[0]}\n-1.0\n".encode("ascii")
    return atomic_write_bytes(path, header + np.ascontiguousarray(values[::-1]).tobytes())


def info_txt_scale(folder: Path) -> float | None:
    """The scale in a Middlebury ``info.txt`` (first number; the second is ndisp), or None if absent."""
    info = folder / "info.txt"
    if not info.is_file():
        return None
    where = f"Middlebury info file {str(info)!r}"
    try:
        text = info.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise FileFormatError(f"{where}: cannot read it as text ({exc})") from None
    tokens = text.split()
    try:
        scale = float(tokens[0])
    except (IndexError, ValueError):
        raise FileFormatError(f"{where}: expected the disparity scale as its first number (e.g. '16' then "
                              f"ndisp '15' on the next line), got {text[:40]!r}") from None
    if not (math.isfinite(scale) and scale > 0):
        raise FileFormatError(f"{where}: the disparity scale must be a positive number, got {tokens[0]!r}")
    return scale


def info_txt_ndisp(folder: Path) -> int | None:
    """The number of disparities in a Middlebury ``info.txt`` (its second number), or None."""
    try:
        tokens = (folder / "info.txt").read_text(encoding="utf-8-sig").split()
        ndisp = int(float(tokens[1]))
    except (OSError, UnicodeDecodeError, IndexError, ValueError, OverflowError):
        return None
    return ndisp if ndisp > 0 else None


def read_disparity(path: PathLike, *, scale: float | None = None) -> np.ndarray:
    """Read a disparity map in pixels, with NaN where it is unknown.

    ``.pfm``
        Float disparities (:func:`read_pfm`; the PFM scale is not applied); ``inf`` and
        NaN are unknown. Middlebury 2014 ``disp0GT.pfm``.
    ``.npy``
        A 2-D numeric array of disparities; non-finite values are unknown.
    ``.png``
        An 8- or 16-bit grey image holding ``disparity · scale``; 0 is unknown. The scale
        depends on who wrote the file: Middlebury 2001 Tsukuba ``groundtruth.png`` x16
        (Venus, Sawtooth x8), 2003 quarter size (Cones ``disp2.png``) x4, 2005/2006 half
        size (Reindeer ``disp1.png``) x2 and third size x3, KITTI 16-bit x256, OpenCV's
        ``StereoSGBM`` fixed point x16. With ``scale=None`` it is taken from an ``info.txt`` in
        the same folder (Middlebury 2001: ``16`` then ndisp); without one the scale is
        **not** guessed and an :class:`InputError` asks for it.

    Parameters
    ----------
    path : str or os.PathLike
    scale : float, optional
        What the stored values are divided by to give pixels. Required for a PNG without an
        ``info.txt`` beside it; for PFM and ``.npy`` files it defaults to 1.

    Returns
    -------
    (H, W) ndarray of float32
        Disparity in pixels, NaN where unknown.

    Raises
    ------
    InputError
        If the file does not exist, its extension is not one of the above, ``scale`` is
        not a positive number, or a PNG's scale is unknown.
    FileFormatError
        If the content is not a one-channel disparity map of that format.
    """
    path = Path(path)
    if scale is not None:
        try:
            scale = float(scale)
        except (TypeError, ValueError):
            raise InputError(f"disparity scale must be a positive number, got {scale!r}") from None
        if not (math.isfinite(scale) and scale > 0):
            raise InputError(f"disparity scale must be a positive number, got {scale!r}")
    suffix = path.suffix.lower()
    if suffix == ".pfm":
        values = read_pfm(path)
        if values.ndim != 2:
            raise FileFormatError(f"disparity file {str(path)!r}: is a 3-channel PFM ('PF'); a disparity map has "
                                  "one channel ('Pf')")
    elif suffix == ".npy":
        check_input_file(path, "disparity file")
        try:
            raw = np.load(path, allow_pickle=False)
        except (ValueError, OSError, EOFError) as exc:
            raise FileFormatError(f"disparity file {str(path)!r}: not a NumPy .npy array ({exc})") from None
        try:
            values = check_2d(raw, "the array")
        except InputError as exc:
            raise FileFormatError(f"disparity file {str(path)!r}: {exc}") from None
        values = values.astype(np.float32)
    elif suffix == ".png":
        raw = read_single_channel_image(path, "disparity file")
        if scale is None:
            scale = info_txt_scale(path.parent)
        if scale is None:
            bits = "a 16" if raw.dtype == np.uint16 else "an 8"
            raise InputError(f"disparity file {str(path)!r}: {bits}-bit PNG, and its scale is not known; "
                             f"{_SCALE_HELP}. Give the scale (--gt-scale / --disp-scale on the command line, "
                             "scale= in Python); it is never guessed")
        values = raw.astype(np.float32)
        values[raw == 0] = np.nan
        values /= np.float32(scale)
        return values
    else:
        raise InputError(f"disparity file {str(path)!r}: unknown kind {path.suffix or '(no extension)'!r}; "
                         "expected .pfm (float), .npy (float array) or .png (integers = disparity x scale)")
    values = np.where(np.isfinite(values), values, np.float32(np.nan)).astype(np.float32)
    if scale is not None and scale != 1.0:
        values /= np.float32(scale)
    return values


def write_depth_png(path: PathLike, depth_m: ArrayLike) -> int:
    """Write depth as a 16-bit PNG of millimetres (rounded), 0 = invalid.

    NaN, infinite, zero and negative depths are written as 0. So are depths that a 16-bit
    millimetre value cannot hold: beyond :data:`DEPTH_PNG_MAX_M` (65.535 m), or under
    0.5 mm (rounding to 0); those are counted and the count returned, so a caller can say
    that far points were lost.

    Parameters
    ----------
    path : str or os.PathLike
        Must end in ``.png``. Written atomically; missing parent folders are created.
    depth_m : (H, W) array_like
        Depth in metres.

    Returns
    -------
    int
        How many finite, positive depths were dropped for being out of range.

    Raises
    ------
    InputError
        If ``depth_m`` is not a 2-D real array, the name does not end in ``.png``, or the
        file cannot be written.
    """
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise InputError(f"depth PNG {str(path)!r}: the name must end in .png (the file is a 16-bit PNG)")
    depth = check_2d(depth_m, "depth_m").astype(np.float64)
    with np.errstate(invalid="ignore"):
        positive = np.isfinite(depth) & (depth > 0)
        mm = np.where(positive, np.rint(depth * 1000.0), 0.0)
    in_range = positive & (mm >= 1) & (mm <= 65535)
    dropped = int(np.count_nonzero(positive & ~in_range))
    out = np.where(in_range, mm, 0).astype(np.uint16)
    write_image(path, out)
    return dropped


def read_depth_png(path: PathLike) -> np.ndarray:
    """Read a 16-bit millimetre depth PNG (:func:`write_depth_png`) as metres.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    (H, W) ndarray of float32
        Depth in metres, NaN where the file holds 0.

    Raises
    ------
    InputError
        If the file does not exist.
    FileFormatError
        If it is not a one-channel 16-bit image (an 8-bit image cannot be millimetres).
    """
    raw = read_single_channel_image(path, "depth PNG")
    if raw.dtype != np.uint16:
        raise FileFormatError(f"depth PNG {str(path)!r}: is an 8-bit image; a depth PNG is 16-bit millimetres "
                              "(0 = invalid)")
    depth = raw.astype(np.float32) / np.float32(1000.0)
    depth[raw == 0] = np.nan
    return depth


_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def _voxel_means(points: np.ndarray, colors: np.ndarray | None,
                 voxel_m: float) -> tuple[np.ndarray, np.ndarray | None]:
    """One point per occupied voxel: the mean position (and mean colour) of the points in it."""
    cells = np.floor(points / voxel_m)
    if np.abs(cells).max(initial=0.0) > 2.0**52:
        raise InputError(f"voxel_m {voxel_m:g} m is too small for points {np.abs(points).max():g} m away "
                         "(the voxel indices do not fit in an integer)")
    keys = cells.astype(np.int64)
    keys -= keys.min(axis=0)
    extent = keys.max(axis=0) + 1
    if float(np.prod(extent.astype(np.float64))) < 2.0**62:  # one integer per voxel: a fast 1-D unique
        flat = (keys[:, 0] * extent[1] + keys[:, 1]) * extent[2] + keys[:, 2]
        _, inverse, counts = np.unique(flat, return_inverse=True, return_counts=True)
    else:
        _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    n = counts.size

    def mean(values: np.ndarray) -> np.ndarray:
        return np.stack([np.bincount(inverse, weights=values[:, k], minlength=n) for k in range(3)], axis=1) \
            / counts[:, None]

    out_points = mean(points)
    out_colors = None
    if colors is not None:
        out_colors = np.clip(np.rint(mean(colors.astype(np.float64))), 0, 255).astype(np.uint8)
    return out_points, out_colors


def write_ply(path: PathLike, points_m: ArrayLike, colors: ArrayLike | None = None, *,
              voxel_m: float | None = None) -> int:
    """Write a point cloud as a binary little-endian PLY: float32 ``x y z`` (metres), optional ``uchar red green blue``.

    Points with a non-finite coordinate (where stereo found no depth) are left out. With
    ``voxel_m`` the cloud is thinned to one point per occupied cube of that side: the mean
    position, and the mean colour, of the points inside it.

    Parameters
    ----------
    path : str or os.PathLike
        Written atomically; missing parent folders are created.
    points_m : (N, 3) or (H, W, 3) array_like
        Points in metres (``cv2.reprojectImageTo3D`` gives (H, W, 3)).
    colors : (N, 3) or (H, W, 3) array_like of uint8, optional
        **RGB**, one per point, 0..255. An OpenCV image is BGR: pass
        ``cv2.cvtColor(image, cv2.COLOR_BGR2RGB)``.
    voxel_m : float, optional
        Side of the voxels for thinning, metres.

    Returns
    -------
    int
        The number of points written.

    Raises
    ------
    InputError
        If the shapes are wrong or disagree, the colours are not integers in 0..255,
        ``voxel_m`` is not a positive length, or the file cannot be written.
    """
    pts = np.asarray(points_m)
    if pts.ndim < 2 or pts.shape[-1] != 3:
        raise InputError(f"points_m: expected (N, 3) or (H, W, 3), got shape {pts.shape}")
    if not (np.issubdtype(pts.dtype, np.floating) or np.issubdtype(pts.dtype, np.integer)):
        raise InputError(f"points_m: expected real numbers, got dtype {pts.dtype}")
    pts = pts.reshape(-1, 3).astype(np.float64)
    cols = None
    if colors is not None:
        c = np.asarray(colors)
        if c.shape != np.asarray(points_m).shape:
            raise InputError(f"colors has shape {c.shape} but points_m has {np.asarray(points_m).shape}; "
                             "give one RGB colour per point")
        if c.dtype != np.uint8 and (not np.issubdtype(c.dtype, np.integer)
                                    or (c.size and (c.min() < 0 or c.max() > 255))):
            raise InputError(f"colors: expected uint8 RGB 0..255, got {c.dtype}"
                             + (" (floats in 0..1: multiply by 255 and round)" if c.dtype.kind == "f" else ""))
        cols = c.reshape(-1, 3).astype(np.uint8)
    if voxel_m is not None:
        try:
            voxel_m = float(voxel_m)
        except (TypeError, ValueError):
            raise InputError(f"voxel_m: expected a positive length in metres, got {voxel_m!r}") from None
        if not (math.isfinite(voxel_m) and voxel_m > 0):
            raise InputError(f"voxel_m: expected a positive length in metres, got {voxel_m!r}")
    keep = np.all(np.isfinite(pts), axis=1)
    pts = pts[keep]
    if cols is not None:
        cols = cols[keep]
    if voxel_m is not None and len(pts):
        pts, cols = _voxel_means(pts, cols, voxel_m)

    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if cols is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    vertices = np.empty(len(pts), dtype=fields)
    for k, name in enumerate("xyz"):
        vertices[name] = pts[:, k]
    if cols is not None:
        for k, name in enumerate(("red", "green", "blue")):
            vertices[name] = cols[:, k]
    lines = ["ply", "format binary_little_endian 1.0",
             f"comment written by epipolar {__version__}; metres, x right, y down, z forward",
             f"element vertex {len(pts)}", "property float x", "property float y", "property float z"]
    if cols is not None:
        lines += ["property uchar red", "property uchar green", "property uchar blue"]
    lines.append("end_header")
    header = ("\n".join(lines) + "\n").encode("ascii")
    atomic_write_bytes(path, header + vertices.tobytes())
    return len(pts)


def read_ply(path: PathLike) -> tuple[np.ndarray, np.ndarray | None]:
    """Read the vertices of a PLY point cloud: positions and, when the file has them, colours.

    Reads ``ascii``, ``binary_little_endian`` and ``binary_big_endian`` files whose
    ``vertex`` element has ``x``, ``y``, ``z`` and optionally ``red``, ``green``, ``blue``
    (other vertex properties, such as normals, are skipped, as are elements after the
    vertices, such as faces).

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    points : (N, 3) ndarray of float32
        As stored (metres for files :func:`write_ply` wrote).
    colors : (N, 3) ndarray of uint8 or None
        RGB, or None when the vertices have no colour.

    Raises
    ------
    InputError
        If the file does not exist.
    FileFormatError
        If the header is not a PLY header, the vertices lack x, y or z, have list
        properties, are preceded by an element whose size cannot be known, or the file is
        truncated.
    """
    where = f"PLY file {str(path)!r}"
    data = read_input_bytes(path, "PLY file")
    if not data.startswith(b"ply"):
        raise FileFormatError(f"{where}: not a PLY file (it does not start with 'ply')")
    end = re.search(rb"end_header[ \t]*\r?\n", data)
    if end is None:
        raise FileFormatError(f"{where}: the header has no 'end_header' line (the file is truncated or not PLY)")
    header = data[:end.start()].decode("ascii", errors="replace").splitlines()
    body = data[end.end():]
    fmt = None
    elements: list[tuple[str, int, list[tuple[str, str | None]]]] = []  # name, count, [(prop, dtype|None=list)]
    for n, line in enumerate(header[1:], 2):
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format":
            if len(words) < 2 or words[1] not in ("ascii", "binary_little_endian", "binary_big_endian"):
                raise FileFormatError(f"{where}: line {n}: unknown format {describe_value(line.strip())}; expected ascii, "
                                      "binary_little_endian or binary_big_endian")
            fmt = words[1]
        elif words[0] == "element":
            try:
                elements.append((words[1], int(words[2]), []))
            except (IndexError, ValueError):
                raise FileFormatError(f"{where}: line {n}: expected 'element <name> <count>', got "
                                      f"{describe_value(line.strip())}") from None
            if elements[-1][1] < 0:
                raise FileFormatError(f"{where}: line {n}: negative element count")
        elif words[0] == "property":
            if not elements:
                raise FileFormatError(f"{where}: line {n}: a property before any element")
            prop: tuple[str, str | None]
            if len(words) >= 5 and words[1] == "list":
                prop = (words[4], None)
            elif len(words) == 3 and words[1] in _PLY_TYPES:
                prop = (words[2], _PLY_TYPES[words[1]])
            else:
                raise FileFormatError(f"{where}: line {n}: cannot read property {describe_value(line.strip())}")
            if any(prop[0] == name for name, _ in elements[-1][2]):
                raise FileFormatError(f"{where}: line {n}: property {describe_value(prop[0])} is given twice in "
                                      f"element {describe_value(elements[-1][0])}")
            elements[-1][2].append(prop)
        else:
            raise FileFormatError(f"{where}: line {n}: unexpected header line {describe_value(line.strip())}")
    if fmt is None:
        raise FileFormatError(f"{where}: the header has no 'format' line")
    names = [e[0] for e in elements]
    if "vertex" not in names:
        raise FileFormatError(f"{where}: no 'vertex' element (elements: {describe_value(', '.join(names) or 'none')})")
    index = names.index("vertex")
    _, count, props = elements[index]
    prop_names = [p[0] for p in props]
    for axis in "xyz":
        if axis not in prop_names:
            raise FileFormatError(f"{where}: the vertices have no {axis!r} property (they have "
                                  f"{describe_value(', '.join(prop_names) or 'none')})")
    if any(t is None for _, t in props):
        raise FileFormatError(f"{where}: the vertices have a list property; only fixed-size vertex properties "
                              "can be read")
    has_color = all(c in prop_names for c in ("red", "green", "blue"))

    if fmt == "ascii":
        lines = body.decode("ascii", errors="replace").splitlines()
        skip = 0
        for _name, n_rows, _ in elements[:index]:
            skip += n_rows
        rows = [ln.split() for ln in lines[skip:skip + count]]
        if len(rows) < count:
            raise FileFormatError(f"{where}: truncated: the header announces {count} vertices, the file has "
                                  f"{len(rows)}")
        if any(len(r) != len(props) for r in rows):
            bad = next(i for i, r in enumerate(rows) if len(r) != len(props))
            raise FileFormatError(f"{where}: vertex {bad} has {len(rows[bad])} values, expected {len(props)}")
        try:
            table = np.array(rows, dtype=np.float64).reshape(count, len(props))
        except ValueError:
            raise FileFormatError(f"{where}: a vertex holds something that is not a number") from None
        column = {name: table[:, k] for k, name in enumerate(prop_names)}
    else:
        order = "<" if fmt == "binary_little_endian" else ">"
        offset = 0
        for name, n_rows, eprops in elements[:index]:
            if any(t is None for _, t in eprops):
                raise FileFormatError(f"{where}: element {name!r} before the vertices has a list property, so "
                                      "where the vertices start cannot be known")
            offset += n_rows * np.dtype([(p, order + str(t)) for p, t in eprops]).itemsize
        dtype = np.dtype([(p, order + str(t)) for p, t in props])
        need = offset + count * dtype.itemsize
        if len(body) < need:
            raise FileFormatError(f"{where}: truncated: {count} vertices need {need} bytes after the header, the "
                                  f"file has {len(body)}")
        records: Any = np.frombuffer(body, dtype=dtype, count=count, offset=offset)
        column = {name: records[name] for name in prop_names}
    points = np.stack([column[a] for a in "xyz"], axis=1).astype(np.float32)
    colors = None
    if has_color:
        rgb = np.stack([column[c] for c in ("red", "green", "blue")], axis=1)
        if rgb.size and (not np.all(np.isfinite(rgb)) or rgb.min() < 0 or rgb.max() > 255
                         or not np.all(rgb == np.rint(rgb))):
            raise FileFormatError(f"{where}: the colours are not integers in 0..255")
        colors = rgb.astype(np.uint8)
    return points, colors
