"""A learned matching cost on the CPU: MC-CNN features, a cost volume in bands, semi-global matching.

MC-CNN (Zbontar & LeCun, JMLR 2016) learns what makes two 11x11 patches the same point: a
small network of 3x3 convolutions turns every pixel of a rectified image into 64 numbers
(normalised to unit length), and the cost of matching left pixel ``x`` with right pixel
``x - d`` is ``1 - <f_left(x), f_right(x - d)>`` (one minus the cosine similarity: 0 for the
same patch, 1 for unrelated ones). Semi-global matching (Hirschmüller, PAMI 2008) then
aggregates that cost along 8 (or 4) paths through the image, with a penalty ``p1`` for a
disparity step of one pixel and ``p2`` for a larger one (both divided by 4 where the left image
has an intensity edge along the path, as MC-CNN's own SGM does), and the disparity is the aggregated
cost's arg-min with a parabola through its neighbours. :class:`~epipolar.depth.disparity.DisparityMatcher`
does the rest, as for SGBM: left-right check, speckle filter, Gauss–Newton sub-pixel
refinement, hole filling.

**Weights** (``src/epipolar/depth/weights``, NOTICE there): CNES's, from the ``mccnn`` 1.4.1
wheel (Apache-2.0), only the container changed (``tools/convert_mccnn_weights.py``); nothing is
ever downloaded. ``mb``: the depthwise-separable fast network, trained on Middlebury;
``mb-full``: the paper's fast network, trained on Middlebury; ``dfc``: the paper's fast
network trained on satellite images (Data Fusion Contest 2019), which have never seen a
Middlebury scene. The Middlebury weights were trained on every Middlebury scene with ground
truth except the test split of CNES's script (2014: Adirondack, Backpack; 2006: Aloe, Baby1;
2005: Art; 2003: Cones; 2001: Barn1) and Tsukuba (not used): a score on a scene they were
trained on (Motorcycle, Pipes, Reindeer, ...) says nothing about a new scene.

**Why our own network code and SGM.** The network is nine small layers: OpenCV's
``filter2D`` (the 3x3 depthwise layers) and a BLAS matrix product (the 1x1 layers) run it as
fast as onnxruntime does (Adirondack, one thread: 0.36 s against 0.57 s a view, measured
minutes apart on a shared machine), so no runtime is needed. CNES's ``libsgm`` aggregates only all 8 paths, on one core: 1.1 s of
CPU for Adirondack's volume (718x496x80), most of the time budget alone; the vectorised SGM
here runs 8 paths on two threads or 4 paths, and works in bands of rows so that memory stays
bounded however large the image.

**Memory.** Features are computed for 64 rows at a time and turned into cost rows at once;
the cost volume and its aggregation (four float32 volumes: the cost and its sum, in the
vertical and the horizontal paths' layouts) are kept for a band of rows at most
``max_volume_mib`` (900 MiB) large, bands overlapping by :data:`BAND_OVERLAP` rows so that
the vertical paths have a run-up. BENCHMARKS.md gives the peak memory of a 6 MP pair.
"""

from __future__ import annotations

import enum
import functools
import importlib.resources
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TypeVar

import cv2
import numpy as np

from epipolar.core.errors import InputError

__all__ = [
    "BAND_OVERLAP", "LearnedCost", "LearnedWeights", "MccnnNetwork", "load_network", "mccnn_features",
    "sgm_aggregate", "WEIGHT_FILES",
]


class LearnedWeights(enum.StrEnum):
    """``mb``: depthwise-separable fast network, Middlebury (default). ``mb-full``: the paper's fast
    network, Middlebury (about 4x the time). ``dfc``: the paper's fast network, satellite images."""

    MB = "mb"
    MB_FULL = "mb-full"
    DFC = "dfc"


#: The file of each set of weights, in ``epipolar/depth/weights``.
WEIGHT_FILES = {LearnedWeights.MB: "mccnn_fast_dw_mb.npz", LearnedWeights.MB_FULL: "mccnn_fast_mb.npz",
                LearnedWeights.DFC: "mccnn_fast_dfc.npz"}

#: Rows by which consecutive bands of the cost volume overlap (the vertical paths' run-up).
BAND_OVERLAP = 16

_HALO = 5  # the network's 11x11 receptive field: 5 rows and columns each side

_FEATURE_ROWS = 64  # rows of features computed at once (14 MB for 720 px: stays in the cache)


@dataclass(frozen=True)
class _Layer:
    kind: str  # "dw3": depthwise 3x3, "pw": 1x1 (channels x channels), "full3": 3x3 over all channels
    weight: np.ndarray = field(repr=False)
    bias: np.ndarray = field(repr=False)
    relu: bool


@dataclass(frozen=True)
class MccnnNetwork:
    """The MC-CNN fast network's layers, ready to run (:func:`load_network`).

    Attributes
    ----------
    weights : LearnedWeights
    source : str
        The file the tensors were read from and its SHA-256.
    training : str
        What the weights were trained on.
    """

    weights: LearnedWeights
    source: str
    training: str
    layers: tuple[_Layer, ...] = field(repr=False)

    @property
    def channels(self) -> int:
        return int(self.layers[-1].bias.size)


@functools.lru_cache(maxsize=4)
def load_network(weights: LearnedWeights | str = LearnedWeights.MB) -> MccnnNetwork:
    """The network of one set of shipped weights (loaded once per process).

    Raises
    ------
    InputError
        If ``weights`` is not one of :class:`LearnedWeights`.
    """
    try:
        w = LearnedWeights(weights)
    except ValueError:
        raise InputError(f"weights: {weights!r} is not one of {', '.join(v.value for v in LearnedWeights)}") from None
    ref = importlib.resources.files("epipolar.depth").joinpath("weights", WEIGHT_FILES[w])
    with ref.open("rb") as f, np.load(f, allow_pickle=False) as z:
        tensors = {k: z[k] for k in z.files}
    source, training = str(tensors.pop("source")), str(tensors.pop("training"))
    names = sorted({k.rsplit(".", 1)[0] for k in tensors}, key=lambda s: int(s.split(".")[1]))
    layers: list[_Layer] = []
    for i, name in enumerate(names):
        weight, bias = tensors[name + ".weight"].astype(np.float32), tensors[name + ".bias"].astype(np.float32)
        out_c, in_c, kh, _ = weight.shape
        if kh == 1:
            layers.append(_Layer("pw", np.ascontiguousarray(weight[:, :, 0, 0]), bias, True))
        elif in_c == 1 and (out_c == 1 or (i + 1 < len(names) and tensors[names[i + 1] + ".weight"].shape[2] == 1)):
            layers.append(_Layer("dw3", np.ascontiguousarray(weight[:, 0]), bias, False))
        else:
            # (out, in, 3, 3) -> one (out, in) matrix per kernel tap, row-major taps
            layers.append(_Layer("full3", np.ascontiguousarray(weight.transpose(2, 3, 0, 1).reshape(9, out_c, in_c)),
                                 bias, True))
    # a ReLU follows every layer but a depthwise one (the separable pairs) and the last
    last = layers[-1]
    layers[-1] = _Layer(last.kind, last.weight, last.bias, False)
    return MccnnNetwork(weights=w, source=source, training=training, layers=tuple(layers))


def _normalised_grey(image: np.ndarray) -> np.ndarray:
    """Grey float32 with zero mean and unit standard deviation (MC-CNN's input), padded by the halo."""
    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    g = grey.astype(np.float32)
    mean, std = cv2.meanStdDev(g)
    g -= np.float32(mean[0, 0])
    g /= np.float32(std[0, 0] if std[0, 0] > 0 else 1.0)
    return cv2.copyMakeBorder(g, _HALO, _HALO, _HALO, _HALO, cv2.BORDER_REPLICATE)


def _run_rows(net: MccnnNetwork, padded: np.ndarray, y0: int, y1: int) -> np.ndarray:
    """Unit feature vectors of output rows ``y0 .. y1`` of the image ``padded`` (halo included):
    ``(y1 - y0, W, channels)`` float32."""
    x = padded[y0:y1 + 2 * _HALO]
    h, w = x.shape
    n = h * w
    X: np.ndarray | None = None  # (channels, n): the layer's output on the whole (shrinking) tile
    for layer in net.layers:
        if layer.kind == "dw3":
            if X is None:  # the first layer sees the one-channel image
                a = cv2.filter2D(x, cv2.CV_32F, layer.weight[0], delta=float(layer.bias[0]),
                                 borderType=cv2.BORDER_REPLICATE)
                X = a.reshape(1, n)
            else:
                D = np.empty_like(X)
                for c in range(X.shape[0]):
                    cv2.filter2D(X[c].reshape(h, w), cv2.CV_32F, layer.weight[c], dst=D[c].reshape(h, w),
                                 delta=float(layer.bias[c]), borderType=cv2.BORDER_REPLICATE)
                X = D
        elif layer.kind == "pw":
            assert X is not None
            if X.shape[0] == 1:
                Y = layer.weight[:, :1] * X
            else:  # OpenCV's gemm: a quarter faster than NumPy's BLAS on this shape (64x64 by 64xN)
                Y = cv2.gemm(layer.weight, X, 1.0, None, 0.0)  # type: ignore[call-overload]
            Y += layer.bias[:, None]
            X = Y
        else:  # full 3x3: nine matrix products over the flattened tile, shifted by each tap
            src = x.reshape(1, n) if X is None else X
            Y = np.zeros((layer.bias.size, n), np.float32)
            tmp = np.empty((layer.bias.size, n - 2 * w - 2), np.float32)
            m = n - 2 * w - 2
            for t in range(9):
                off = (t // 3) * w + (t % 3)
                np.matmul(layer.weight[t], src[:, off:off + m], out=tmp)
                Y[:, w + 1:w + 1 + m] += tmp  # centred: output (r, c) from inputs (r-1..r+1, c-1..c+1)
            Y += layer.bias[:, None]
            X = Y
        if layer.relu:
            cv2.max(X, 0.0, dst=X)  # (NumPy's maximum is several times slower here)
    assert X is not None
    f = X.reshape(-1, h, w)[:, _HALO:h - _HALO, _HALO:w - _HALO]
    f = np.ascontiguousarray(f.transpose(1, 2, 0))  # (rows, W, channels)
    norm = np.sqrt(np.einsum("rwc,rwc->rw", f, f))
    np.maximum(norm, np.float32(1e-12), out=norm)
    f /= norm[:, :, None]
    return f


def mccnn_features(image: np.ndarray, weights: LearnedWeights | str = LearnedWeights.MB) -> np.ndarray:
    """MC-CNN's unit feature vector of every pixel of a rectified image, ``(H, W, 64)`` float32.

    The image is converted to grey and normalised (zero mean, unit standard deviation), padded
    by 5 pixels (edge values) so that every pixel has a feature, and run through the network
    64 rows at a time. The cosine similarity of two pixels' features is the network's
    similarity of their 11x11 patches.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) uint8 ndarray
    weights : LearnedWeights or str

    Raises
    ------
    InputError
        If the image is not an 8-bit (H, W) or (H, W, 3) array.
    """
    if not (isinstance(image, np.ndarray) and image.dtype == np.uint8 and (
            image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 3))):
        raise InputError("image: expected an 8-bit (H, W) or (H, W, 3) array")
    net = load_network(weights)
    padded = _normalised_grey(image)
    h = image.shape[0]
    return np.concatenate([_run_rows(net, padded, y, min(h, y + _FEATURE_ROWS)) for y in range(0, h, _FEATURE_ROWS)])


def _cost_rows(fl: np.ndarray, fr: np.ndarray, min_d: int, num: int, out: np.ndarray,
               out_t: np.ndarray | None = None) -> None:
    """``out[r, k, x] = 1 - <fl[r, x], fr[r, x - (min_d + k)]>``; 1 (no similarity) where ``x - d``
    lies outside the image. ``fl``, ``fr``: ``(rows, W, C)``; ``out``: ``(rows, num, W)``; ``out_t``,
    if given, gets the same costs turned to ``(W, num, rows)`` (the horizontal paths' layout).

    One matrix product per block of left columns against the right columns it can match, and
    the band of diagonals that holds the disparities read out of it as a strided view.
    """
    rows, w, c = fl.shape
    d_max = min_d + num - 1
    pad_l, pad_r = max(d_max, 0), max(-min_d, 0)
    frp = np.zeros((rows, pad_l + w + pad_r, c), np.float32)
    frp[:, pad_l:pad_l + w] = fr
    frt = frp.transpose(0, 2, 1)
    block = 32  # small blocks: less of each product is thrown away (measured: 32 beats num and 2·num)
    for x0 in range(0, w, block):
        b = min(block, w - x0)
        width = b + num - 1
        r0 = x0 - d_max + pad_l
        M = np.matmul(fl[:, x0:x0 + b], frt[:, :, r0:r0 + width])  # (rows, b, width)
        # cost[i, k] is M[i, i + num - 1 - k]: a view with strides (row, width + 1, -1)
        item = M.itemsize
        diag = np.lib.stride_tricks.as_strided(M.reshape(-1)[num - 1:], shape=(rows, b, num),
                                               strides=(b * width * item, (width + 1) * item, -item), writeable=False)
        np.subtract(np.float32(1.0), diag.transpose(0, 2, 1), out=out[:, :, x0:x0 + b])
        if out_t is not None:
            np.copyto(out_t[x0:x0 + b], out[:, :, x0:x0 + b].transpose(2, 1, 0))


def _step(prev: np.ndarray, tmp: np.ndarray, m: np.ndarray, mp: np.ndarray, p1: np.ndarray | np.float32,
          p2: np.ndarray | np.float32) -> np.ndarray:
    """``min(L(q, d), L(q, d±1) + p1, min_k L(q, k) + p2) - min_k L(q, k)`` for a stack of
    previous path costs ``prev`` (``(k, D + 2, n)``: disparity on the middle axis, padded with a
    large value at both ends), into ``tmp`` (``(k, D, n)``).

    Disparity is not the last axis: every operation runs along rows of ``n`` pixels, which
    NumPy vectorises; a minimum over a short last axis costs a call per pixel.
    """
    P = prev[:, 1:-1]
    np.min(P, axis=1, keepdims=True, out=m)
    np.minimum(prev[:, :-2], prev[:, 2:], out=tmp)
    tmp += p1
    np.minimum(tmp, P, out=tmp)
    np.add(m, p2, out=mp)
    np.minimum(tmp, mp, out=tmp)
    tmp -= m
    return tmp


def _scan_rows(C: np.ndarray, acc: np.ndarray, p1: np.float32, p2: np.float32, *, reverse: bool, shifts: tuple[int, ...],
               guide: np.ndarray | None = None, edge: tuple[float, float] = (0.0, 1.0)) -> None:
    """Add the costs of the paths that step from row to row of ``C`` (``(rows, D, n)``; down, or up
    with ``reverse``), moving ``shift`` pixels along each row per step (0: straight, ±1: diagonal),
    to ``acc``; the paths run stacked, one set of array operations per row for all of them.

    ``L(p) = C(p) + min(L(q, d), L(q, d±1) + p1, min_k L(q, k) + p2) - min_k L(q, k)``, ``q``
    the previous pixel on the path (Hirschmüller 2008); a path starts (``L = C``) where ``q``
    falls outside the image. With a ``guide`` image (``(rows, n)``, grey levels) both penalties
    are divided by ``edge[1]`` where the guide changes by ``edge[0]`` or more from ``q`` to ``p``
    (a disparity step is likelier at an intensity edge: MC-CNN's own SGM, Zbontar & LeCun 2016).
    """
    h, nd, w = C.shape
    k = len(shifts)
    pen1 = np.full((k, 1, w), p1, C.dtype)
    pen2 = np.full((k, 1, w), p2, C.dtype)
    diff = np.empty(w, C.dtype)
    low = C.dtype.type(1.0 / edge[1])
    prev = np.full((k, nd + 2, w), _BIG, C.dtype)  # the previous row's path costs, aligned with this row
    prev[:, 1:-1] = 0  # "no previous pixel": the step adds nothing, L = C
    tmp = np.empty((k, nd, w), C.dtype)
    m = np.empty((k, 1, w), C.dtype)
    mp = np.empty_like(m)
    total = np.empty((nd, w), C.dtype)
    y_prev = -1
    for y in (range(h - 1, -1, -1) if reverse else range(h)):
        if guide is not None and y_prev >= 0:
            for j, sh in enumerate(shifts):  # |guide(p) - guide(q)|, q = (y_prev, x - sh)
                diff.fill(0)
                a, b = guide[y], guide[y_prev]
                if sh == 0:
                    np.subtract(a, b, out=diff)
                elif sh > 0:
                    np.subtract(a[sh:], b[:-sh], out=diff[sh:])
                else:
                    np.subtract(a[:sh], b[-sh:], out=diff[:sh])
                factor = np.where(np.abs(diff) >= edge[0], low, C.dtype.type(1.0))
                np.multiply(factor, p1, out=pen1[j, 0])
                np.multiply(factor, p2, out=pen2[j, 0])
            _step(prev, tmp, m, mp, pen1, pen2)
        else:
            _step(prev, tmp, m, mp, p1, p2)
        y_prev = y
        tmp += C[y]
        if k == 1:
            acc[y] += tmp[0]
        else:
            np.add(tmp[0], tmp[1], out=total)
            for j in range(2, k):
                total += tmp[j]
            acc[y] += total
        for j, s in enumerate(shifts):  # the next row's pixel x continues the path of x - s
            if s == 0:
                prev[j, 1:-1] = tmp[j]
            elif s > 0:
                prev[j, 1:-1, s:] = tmp[j, :, :-s]
                prev[j, 1:-1, :s] = 0
            else:
                prev[j, 1:-1, :s] = tmp[j, :, -s:]
                prev[j, 1:-1, s:] = 0


_BIG = np.float32(1e30)


def sgm_aggregate(cost: np.ndarray, *, p1: float, p2: float, paths: int = 8, threads: int = 2,
                  guide: np.ndarray | None = None, edge_step: float = 20.0, edge_divisor: float = 4.0,
                  cost_t: np.ndarray | None = None, workspace: dict | None = None) -> np.ndarray:
    """Semi-global aggregation of a cost volume: the sum of ``paths`` path costs, ``(H, D, W)`` float32.

    Parameters
    ----------
    cost : (H, D, W) float32 ndarray
        Disparity on the middle axis (each row of the image is a ``(D, W)`` block).
    p1, p2 : float
        Penalties for a disparity step of one pixel and of more, in the cost's units
        (``0 <= p1 < p2``).
    paths : int
        4 (left, right, up, down) or 8 (and the diagonals).
    threads : int
        2: the horizontal paths run on a second thread (NumPy releases the GIL inside each
        step), on a transposed copy of the volume (two more volumes of memory).
    guide : (H, W) float32 ndarray, optional
        The left image, grey levels: where it changes by ``edge_step`` or more between two
        neighbours on a path, both penalties are divided by ``edge_divisor`` there.
    edge_step, edge_divisor : float
    cost_t : (W, D, H) float32 ndarray, optional
        ``cost`` turned to ``(W, D, H)``, if the caller has it (else it is made here).
    workspace : dict, optional
        Volumes kept between calls on one size (the sums are written into them, not into new
        memory: a fresh volume's first touch costs as much as a path).

    Raises
    ------
    InputError
        If the volume is not 3-D float32, the penalties are out of order, or ``paths`` is not 4 or 8.
    """
    C = np.asarray(cost)
    if C.ndim != 3 or C.dtype != np.float32:
        raise InputError(f"cost: expected an (H, D, W) float32 volume, got {C.dtype} of shape {C.shape}")
    if paths not in (4, 8):
        raise InputError(f"paths: expected 4 or 8, got {paths!r}")
    if not (0 <= p1 < p2) or not np.isfinite(p2):
        raise InputError(f"penalties: need 0 <= p1 < p2, got p1={p1!r}, p2={p2!r}")
    straight = (0,) if paths == 4 else (0, 1, -1)
    q1, q2 = np.float32(p1), np.float32(p2)
    edge = (float(edge_step), float(edge_divisor))
    g = None
    if guide is not None:
        g = np.asarray(guide, np.float32)
        if g.shape != (C.shape[0], C.shape[2]):
            raise InputError(f"guide: expected an image of {C.shape[2]}x{C.shape[0]}, got {g.shape[1]}x{g.shape[0]}")
        if not (edge_divisor >= 1 and edge_step > 0):
            raise InputError(f"edge: need edge_step > 0 and edge_divisor >= 1, got {edge_step!r}, {edge_divisor!r}")
    ws = {} if workspace is None else workspace
    acc = _buffer(ws, "sum", C.shape)
    acc.fill(0)
    acc_t = _buffer(ws, "sum_t", (C.shape[2], C.shape[1], C.shape[0]))
    acc_t.fill(0)

    def scan(kind: str) -> None:
        if kind == "vertical":
            _scan_rows(C, acc, q1, q2, reverse=False, shifts=straight, guide=g, edge=edge)
            _scan_rows(C, acc, q1, q2, reverse=True, shifts=straight, guide=g, edge=edge)
        else:  # along the rows: the same scans over the volume turned to (W, D, H)
            Ct = cost_t
            if Ct is None:
                Ct = _buffer(ws, "cost_t", acc_t.shape)
                np.copyto(Ct, C.transpose(2, 1, 0))
            gt = None if g is None else np.ascontiguousarray(g.T)
            _scan_rows(Ct, acc_t, q1, q2, reverse=False, shifts=(0,), guide=gt, edge=edge)
            _scan_rows(Ct, acc_t, q1, q2, reverse=True, shifts=(0,), guide=gt, edge=edge)

    if threads > 1:
        _in_threads(scan, ["vertical", "horizontal"])
    else:
        scan("vertical")
        scan("horizontal")
    acc += acc_t.transpose(2, 1, 0)
    return acc


def _buffer(ws: dict, name: str, shape: tuple[int, ...]) -> np.ndarray:
    """A float32 volume of ``shape`` kept in ``ws`` between calls (contents undefined)."""
    b = ws.get(name)
    if b is None or b.shape != shape:
        ws.pop(name, None)
        b = ws[name] = np.empty(shape, np.float32)
    return b


@dataclass
class LearnedCost:
    """The learned-cost matcher's core: left and right disparity of a rectified pair, arg-min
    and a parabola (:class:`~epipolar.depth.disparity.DisparityMatcher` runs it for ``matcher="mccnn"``).

    Parameters
    ----------
    weights : LearnedWeights
    p1, p2 : float
        SGM penalties in units of the cost (``1 - cosine``).
    paths : int
        4 or 8.
    edge_step, edge_divisor : float
        Both penalties are divided by ``edge_divisor`` where the left image changes by
        ``edge_step`` grey levels or more along a path (1: constant penalties).
    threads : int
    max_volume_mib : float
        Memory for the cost volume and its sums, MiB: the image is matched in bands of rows
        that fit it (a 718x496 pair with 80 disparities needs 435 MiB: one band).
    """

    weights: LearnedWeights = LearnedWeights.MB
    p1: float = 0.6
    p2: float = 4.8
    paths: int = 8
    threads: int = 2
    edge_step: float = 20.0
    edge_divisor: float = 4.0
    max_volume_mib: float = 900.0
    _workspace: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def band_rows(self, width: int, num: int) -> int:
        """Rows of one band (overlap included) whose volumes fit ``max_volume_mib``.

        Raises
        ------
        InputError
            If even the smallest band (48 rows) would need more than twice that memory.
        """
        per_row = width * num * 4 * 4  # the cost and its sum, in both layouts
        fewest = 2 * BAND_OVERLAP + 16
        if fewest * per_row > 2 * self.max_volume_mib * 2**20:
            raise InputError(f"a search of {num} disparities over {width} px needs {fewest * per_row / 2**20:.0f} MiB "
                             f"for the learned cost's smallest band of rows (the limit is {self.max_volume_mib:g} MiB):"
                             " search fewer disparities (a working range) or use the sgbm matcher")
        return max(fewest, int(self.max_volume_mib * 2**20 // per_row))

    def __call__(self, left: np.ndarray, right: np.ndarray, min_disparity: int, num_disparities: int,
                 ) -> tuple[np.ndarray, np.ndarray]:
        """``(disparity_left, disparity_right)``, ``(H, W)`` float32 pixels, NaN where there is none.

        ``disparity_left[y, x]`` matches left ``x`` with right ``x - d``; ``disparity_right[y, x]``
        is the disparity of right pixel ``x`` (left ``x + d``) from the same aggregated volume,
        with the same parabola, for the left-right check.
        """
        h, w = left.shape[:2]
        num = int(num_disparities)
        rows = self.band_rows(w, num)
        net = load_network(self.weights)
        pl, pr = _normalised_grey(left), _normalised_grey(right)
        d_left = np.full((h, w), np.nan, np.float32)
        d_right = np.full((h, w), np.nan, np.float32)
        step = h if rows >= h else rows - 2 * BAND_OVERLAP
        for y0 in range(0, h, step):
            y1 = min(h, y0 + step)
            b0, b1 = (0, h) if step == h else (max(0, y0 - BAND_OVERLAP), min(h, y1 + BAND_OVERLAP))
            ws = self._workspace
            C = _buffer(ws, "cost", (b1 - b0, num, w))
            Ct = _buffer(ws, "cost_t", (w, num, b1 - b0))
            starts = list(range(b0, b1, _FEATURE_ROWS))

            def fill(part: list[int], b0: int = b0, b1: int = b1, C: np.ndarray = C, Ct: np.ndarray = Ct) -> None:
                for r in part:
                    r1 = min(b1, r + _FEATURE_ROWS)
                    _cost_rows(_run_rows(net, pl, r, r1), _run_rows(net, pr, r, r1), int(min_disparity), num,
                               C[r - b0:r1 - b0], Ct[:, :, r - b0:r1 - b0])

            _in_threads(fill, [starts[k::self.threads] for k in range(max(1, min(self.threads, len(starts))))])
            guide = None
            if self.edge_divisor > 1:
                grey = left if left.ndim == 2 else cv2.cvtColor(left, cv2.COLOR_BGR2GRAY)
                guide = grey[b0:b1].astype(np.float32)
            S = sgm_aggregate(C, p1=self.p1, p2=self.p2, paths=self.paths, threads=self.threads, guide=guide,
                              edge_step=self.edge_step, edge_divisor=max(self.edge_divisor, 1.0), cost_t=Ct,
                              workspace=ws)
            keep = slice(y0 - b0, y1 - b0)

            def winners(side: str, y0: int = y0, y1: int = y1, keep: slice = keep, S: np.ndarray = S) -> None:
                if side == "left":
                    d_left[y0:y1] = _winner(S[keep], int(min_disparity))
                else:
                    d_right[y0:y1] = _winner_right(S[keep], int(min_disparity))

            _in_threads(winners, ["left", "right"] if self.threads > 1 else ["left"])
            if self.threads <= 1:
                winners("right")
        return d_left, d_right


_Part = TypeVar("_Part")


def _in_threads(fn: Callable[[_Part], None], parts: list[_Part]) -> None:
    """``fn(part)`` for each part, the first in this thread and the others in threads of their own;
    an exception in any is raised here."""
    errors: list[BaseException] = []

    def run(part: _Part) -> None:
        try:
            fn(part)
        except BaseException as exc:  # re-raised below
            errors.append(exc)

    workers = [threading.Thread(target=run, args=(part,), daemon=True) for part in parts[1:]]
    for t in workers:
        t.start()
    run(parts[0])
    for t in workers:
        t.join()
    if errors:
        raise errors[0]


def _winner(S: np.ndarray, min_d: int) -> np.ndarray:
    """Arg-min over disparity (``S``: ``(H, D, W)``) with a parabola through its neighbours; NaN
    where the match lies outside the right image."""
    h, nd, w = S.shape
    # arg-min by planes (NumPy's argmin along a middle axis is several times slower)
    c1 = S[:, 0].copy()
    k = np.zeros((h, w), np.intp)
    better = np.empty((h, w), bool)
    for j in range(1, nd):
        np.less(S[:, j], c1, out=better)
        np.copyto(c1, S[:, j], where=better)
        k[better] = j
    c0 = np.take_along_axis(S, np.maximum(k - 1, 0)[:, None], axis=1)[:, 0]
    c2 = np.take_along_axis(S, np.minimum(k + 1, nd - 1)[:, None], axis=1)[:, 0]
    den = c0 - 2 * c1 + c2
    with np.errstate(divide="ignore", invalid="ignore"):
        off = np.where((den > 0) & (k > 0) & (k < nd - 1), (c0 - c2) / (2 * den), 0.0)
    d = (k + min_d).astype(np.float32) + np.clip(off, -0.5, 0.5).astype(np.float32)
    xs = np.arange(w, dtype=np.float32)[None, :]
    d[(xs - d < -0.5) | (xs - d > w - 0.5)] = np.nan
    return d


def _winner_right(S: np.ndarray, min_d: int) -> np.ndarray:
    """Disparity of each right pixel ``x``: arg-min over ``d`` of ``S[y, d, x + d]`` with a parabola
    through its neighbours on the same diagonal (``d ± 1`` at left ``x + d ± 1``), as the left
    image's disparity has one (:func:`_winner`); NaN where no left pixel can match ``x``."""
    h, nd, w = S.shape
    best = np.full((h, w), np.inf, np.float32)
    arg = np.full((h, w), -1, np.intp)
    better = np.empty((h, w), bool)
    for k in range(nd):
        d = min_d + k
        lo, hi = max(0, -d), min(w, w - d)  # right x whose left partner x + d is inside
        if hi <= lo:
            continue
        col = S[:, k, lo + d:hi + d]
        b = np.less(col, best[:, lo:hi], out=better[:, lo:hi])
        np.copyto(best[:, lo:hi], col, where=b)
        arg[:, lo:hi][b] = k
    out = np.full((h, w), np.nan, np.float32)
    ys, xs = np.nonzero(arg >= 0)
    won = arg[ys, xs]

    def neighbour(step: int) -> np.ndarray:  # S at disparity won + step on x's diagonal; inf outside
        kk = won + step
        xl = xs + min_d + kk
        ok = (kk >= 0) & (kk < nd) & (xl >= 0) & (xl < w)
        v = np.full(won.shape, np.inf, np.float32)
        v[ok] = S[ys[ok], kk[ok], xl[ok]]
        return v

    c0, c1, c2 = neighbour(-1), best[ys, xs], neighbour(1)
    den = c0 - 2 * c1 + c2
    with np.errstate(divide="ignore", invalid="ignore"):
        off = np.where(np.isfinite(den) & (den > 0), (c0 - c2) / (2 * den), 0.0)
    out[ys, xs] = (won + min_d).astype(np.float32) + np.clip(off, -0.5, 0.5).astype(np.float32)
    return out
