"""The pairs of a stereo set: views with the board in both images, on the points seen in both,
and why the others are not used.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from epipolar.calibration.types import ViewResult
from epipolar.core.camera import ImageSize
from epipolar.core.errors import InputError
from epipolar.detection.types import Detection
from epipolar.targets.board import Board

__all__ = ["collect_pairs", "few_pairs_message", "pairs_image_size", "StereoPairs", "subset_pairs"]


@dataclass
class StereoPairs:
    """The board points of the usable pairs, in both views."""

    index: list[int]            # position of each pair in the input sequences
    objs: list[np.ndarray]      # (N, 3) board points seen in both views
    left_px: list[np.ndarray]   # (N, 2)
    right_px: list[np.ndarray]  # (N, 2)


_MIN_PAIR_POINTS = 6


def collect_pairs(left: Sequence[Detection], right: Sequence[Detection], board: Board,
                  inlier_left: Sequence[np.ndarray | None] | None, inlier_right: Sequence[np.ndarray | None] | None,
                  views_left: Sequence[ViewResult] | None,
                  views_right: Sequence[ViewResult] | None) -> tuple[StereoPairs, dict[int, str]]:
    """The usable pairs (board seen in both views, used by both mono fits) and why the others are not."""
    pairs = StereoPairs([], [], [], [])
    why: dict[int, str] = {}
    for i, (a, b) in enumerate(zip(left, right)):
        if not a.found and not b.found:
            why[i] = f"board in neither view (left: {a.reason or a.status.value}; right: {b.reason or b.status.value})"
            continue
        if not a.found:
            why[i] = f"board in the right view only (left: {a.reason or a.status.value})"
            continue
        if not b.found:
            why[i] = f"board in the left view only (right: {b.reason or b.status.value})"
            continue
        for side, views in (("left", views_left), ("right", views_right)):
            if views is not None and not views[i].used:
                why[i] = f"the {side} view was not used by the {side} camera's calibration: {views[i].reason}"
        if i in why:
            continue
        ia_mask = inlier_left[i] if inlier_left is not None and inlier_left[i] is not None else np.ones(len(a.ids), bool)
        ib_mask = inlier_right[i] if inlier_right is not None and inlier_right[i] is not None else np.ones(len(b.ids), bool)
        ids_a, ids_b = np.asarray(a.ids)[ia_mask], np.asarray(b.ids)[ib_mask]
        common, ja, jb = np.intersect1d(ids_a, ids_b, return_indices=True)
        if len(common) < _MIN_PAIR_POINTS:
            why[i] = (f"only {len(common)} board point(s) seen in both views, fewer than the "
                      f"{_MIN_PAIR_POINTS} a pair needs")
            continue
        pairs.index.append(i)
        pairs.objs.append(board.points_board[common].astype(np.float64))
        pairs.left_px.append(np.asarray(a.corners_px, dtype=np.float64)[ia_mask][ja])
        pairs.right_px.append(np.asarray(b.corners_px, dtype=np.float64)[ib_mask][jb])
    return pairs, why


def subset_pairs(pairs: StereoPairs, keep: Sequence[int]) -> StereoPairs:
    return StereoPairs([pairs.index[k] for k in keep], [pairs.objs[k] for k in keep], [pairs.left_px[k] for k in keep],
                  [pairs.right_px[k] for k in keep])


def pairs_image_size(detections: Sequence[Detection], side: str) -> ImageSize:
    sizes = {d.image_size for d in detections if d.found and d.image_size is not None}
    if len(sizes) != 1:
        raise InputError(f"the {side} images come in different sizes: {', '.join(sorted(map(str, sizes)))}")
    return sizes.pop()


def few_pairs_message(n: int, n_input: int, why: dict[int, str]) -> str:
    counts: dict[str, int] = {}
    for reason in why.values():
        key = reason.split(" (")[0].split(":")[0]
        counts[key] = counts.get(key, 0) + 1
    detail = "; ".join(f"{v} x {k}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1]))
    return (f"need at least 3 pairs with the board in both views, got {n} of {n_input} pairs"
            + (f" ({detail})" if detail else ""))
