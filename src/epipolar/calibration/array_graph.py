"""The view graph of a camera array: which cameras saw the board together, the best-connected path
from the reference camera to every other, the starting poses chained along it, and the message that
names the cameras left unconnected and the views that would connect them.
"""

from __future__ import annotations

import heapq
import os
from collections.abc import Mapping, Sequence

import numpy as np

from epipolar.calibration.stereo_poses import median_pose
from epipolar.core.errors import CalibrationError
from epipolar.core.geometry import Pose

__all__ = [
    "best_paths", "check_connected", "components", "disconnected_message", "frames_of", "shared_frames",
    "starting_poses",
]


def shared_frames(used: Mapping[str, set[int]]) -> dict[tuple[str, str], list[int]]:
    """``{(a, b): frames}`` for every pair of cameras (in the given order) and the frames both used."""
    names = list(used)
    out = {}
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            out[(a, b)] = sorted(used[a] & used[b])
    return out


def _weight(shared: Mapping[tuple[str, str], list[int]], a: str, b: str) -> int:
    return len(shared.get((a, b), shared.get((b, a), [])))


def components(names: Sequence[str], shared: Mapping[tuple[str, str], list[int]], min_shared: int) -> list[list[str]]:
    """The connected groups of cameras, edges being pairs with at least ``min_shared`` shared views."""
    left = list(names)
    groups = []
    while left:
        group, todo = [left[0]], [left[0]]
        while todo:
            a = todo.pop()
            for b in names:
                if b not in group and _weight(shared, a, b) >= min_shared:
                    group.append(b)
                    todo.append(b)
        groups.append([n for n in names if n in group])
        left = [n for n in left if n not in group]
    return groups


def best_paths(names: Sequence[str], reference: str, shared: Mapping[tuple[str, str], list[int]],
               min_shared: int) -> dict[str, list[str]]:
    """For every camera connected to ``reference``, the path to it that shares the most views.

    "Most" is the widest path: the one whose weakest link (fewest shared views) is the
    strongest, ties broken by fewer links, then by more views in total.
    """
    best: dict[str, tuple[int, int, int]] = {reference: (-10**9, 0, 0)}
    path = {reference: [reference]}
    heap = [(-10**9, 0, 0, reference)]
    while heap:
        neg_width, hops, neg_total, a = heapq.heappop(heap)
        if best.get(a) != (neg_width, hops, neg_total):
            continue
        for b in names:
            w = _weight(shared, a, b)
            if b == a or w < min_shared:
                continue
            key = (max(neg_width, -w), hops + 1, neg_total - w)
            if b not in best or key < best[b]:
                best[b] = key
                path[b] = path[a] + [b]
                heapq.heappush(heap, (*key, b))
    return path


def starting_poses(paths: Mapping[str, list[str]], shared: Mapping[tuple[str, str], list[int]],
                   view_poses: Mapping[str, Mapping[int, Pose]]) -> dict[str, Pose]:
    """``cam_from_ref`` of every connected camera, chained along its path.

    Each link's ``b_from_a`` is the median (rotation vector and translation, as OpenCV's
    stereo solver starts) of ``b_from_board @ inverse(a_from_board)`` over the views the two
    cameras share.
    """
    out = {}
    for name, chain in paths.items():
        pose = Pose.identity()
        for a, b in zip(chain[:-1], chain[1:]):
            frames = shared.get((a, b), shared.get((b, a), []))
            rel = [view_poses[b][j] @ view_poses[a][j].inverse() for j in frames]
            pose = median_pose(rel) @ pose
        out[name] = pose
    return out


def disconnected_message(groups: list[list[str]], reference: str, frame_names: Sequence[Mapping[str, str]],
                         found: Mapping[str, Sequence[bool]], used: Mapping[str, set[int]],
                         min_shared: int) -> str:
    """Which cameras are not connected to the reference, and which views would connect them."""
    main = next(g for g in groups if reference in g)
    others = [g for g in groups if reference not in g]
    lost = [n for g in others for n in g]
    parts = [f"cameras not connected to the reference camera {reference}: {', '.join(lost)}"]
    if len(others) > 1 or len(others[0]) > 1:
        parts.append("groups that share views among themselves: " + "; ".join("{" + ", ".join(g) + "}"
                                                                             for g in [main] + others))
    # frames where the board was found by a camera of each side but not used by both, or fewer than min_shared
    hints = []
    for g in others:
        for j, files in enumerate(frame_names):
            inside = [n for n in g if found[n][j]]
            outside = [n for n in main if found[n][j]]
            if inside and outside:
                why = "found by both, but a view was dropped by its camera's own calibration" if not (
                    any(j in used[n] for n in inside) and any(j in used[n] for n in outside)) else (
                    f"one of too few shared views (need {min_shared})")
                a, b = outside[0], inside[0]
                hints.append(f"frame {j} ({a}: {os.path.basename(files.get(a, '?'))}, "
                             f"{b}: {os.path.basename(files.get(b, '?'))}; {why})")
    need = (f"views in which the board is seen at once by one of {', '.join(main)} and one of {', '.join(lost)}"
            f" (at least {min_shared}): put the board where their fields of view overlap")
    text = "; ".join(parts) + ". To connect them, add " + need
    if hints:
        text += ". Nearly connecting: " + "; ".join(hints[:5]) + (f" and {len(hints) - 5} more" if len(hints) > 5 else "")
    return text


def check_connected(names: Sequence[str], reference: str, shared: Mapping[tuple[str, str], list[int]], min_shared: int,
                    frame_names: Sequence[Mapping[str, str]], found: Mapping[str, Sequence[bool]],
                    used: Mapping[str, set[int]]) -> None:
    """Raise CalibrationError naming the cameras not connected to the reference (and the views that would)."""
    groups = components(names, shared, min_shared)
    if len(groups) > 1:
        raise CalibrationError(disconnected_message(groups, reference, frame_names, found, used, min_shared))


def frames_of(used: Mapping[str, set[int]]) -> np.ndarray:
    """Sorted frame indices any camera used."""
    return np.array(sorted(set().union(*used.values())), dtype=int)

