"""Views that show the board in the same pose: one photo saved again, a burst of a still board.

A calibration learns the intrinsics from the *differences* between board poses. Two views of
one pose add nothing but a second sample of the corner noise, so a set of one photo re-encoded
13 times is one view, not 13: its formal covariance, counted per view, would claim a precision
13 times the information it holds, and its cross-validation would hold out copies of views it
trained on. :func:`same_pose_groups` finds such views from their corners alone (no model), so
that the solver can count poses rather than files.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from epipolar.core.checks import check_real
from epipolar.core.errors import InputError

__all__ = ["same_pose_groups"]


def same_pose_groups(corners_px: Sequence[np.ndarray], ids: Sequence[np.ndarray], *,
                     tolerance_px: float = 1.0) -> np.ndarray:
    """A group label per view; views of the same board pose share one.

    Two views are the same pose when they share at least half of the smaller view's board
    points (and 4 at least) and those common points lie within ``tolerance_px`` of each
    other (RMS over the points). Groups are the connected components of that relation.

    Parameters
    ----------
    corners_px : sequence of (N_i, 2) ndarray
        Detected board points of each view, pixels.
    ids : sequence of (N_i,) int ndarray
        The board point index of each corner.
    tolerance_px : float
        RMS distance, pixels. Copies of one JPEG re-encoded at other qualities differ by
        0.01 px at most; two photos of a board on a tripod by 0.3 px (the fisheye set's
        left1/left2); distinct views of the real sets by 12 px at the least.

    Returns
    -------
    (n,) int ndarray
        Labels ``0 .. n_groups - 1``, numbered in the order of each group's first view.

    Raises
    ------
    InputError
        If the sequences differ in length, or a view's corners and ids do not match.

    Examples
    --------
    >>> labels = same_pose_groups([d.corners_px for d in dets], [d.ids for d in dets])  # doctest: +SKIP
    >>> len(set(labels))  # distinct poses                                              # doctest: +SKIP
    """
    tol = check_real(tolerance_px, "tolerance_px", low=0.0)
    if len(corners_px) != len(ids):
        raise InputError(f"corners_px and ids must describe the same views, got {len(corners_px)} and {len(ids)}")
    views = []
    for k, (c, i) in enumerate(zip(corners_px, ids)):
        c = np.asarray(c, dtype=np.float64).reshape(-1, 2)
        i = np.asarray(i).reshape(-1)
        if len(c) != len(i):
            raise InputError(f"view {k}: {len(c)} corners but {len(i)} ids")
        views.append((c, i))
    n = len(views)
    parent = list(range(n))

    def root(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for a in range(n):
        ca, ia = views[a]
        for b in range(a + 1, n):
            cb, ib = views[b]
            _, ka, kb = np.intersect1d(ia, ib, assume_unique=False, return_indices=True)
            if len(ka) < max(4, 0.5 * min(len(ia), len(ib))):
                continue
            rms = float(np.sqrt(np.mean(np.sum((ca[ka] - cb[kb]) ** 2, axis=1))))
            if rms <= tol:
                parent[root(b)] = root(a)
    labels = np.empty(n, dtype=int)
    seen: dict[int, int] = {}
    for k in range(n):
        labels[k] = seen.setdefault(root(k), len(seen))
    return labels
