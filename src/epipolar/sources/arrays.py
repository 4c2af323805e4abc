"""The frames of a camera array: one list of image files per camera, matched across the cameras by the
number in their names (as stereo pairs are, :mod:`epipolar.sources.pairs`), else by order.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from epipolar.core.errors import InputError
from epipolar.sources.pairs import Inputs, collect_inputs, file_number, number_listing

__all__ = ["match_array_files"]


def _collect(name: str, inputs: Inputs) -> list[Path]:
    return collect_inputs(inputs, f"camera {name}", none="no images given")


def match_array_files(inputs: Mapping[str, Inputs]) -> list[dict[str, Path]]:
    """Match each camera's image files into frames: ``frames[j][camera]`` is camera's image of frame j.

    Each camera's inputs are files, folders or glob patterns (natural order). When every file
    of every camera carries a number (the last run of digits in its name), no number repeats
    within a camera and every camera holds the same numbers, the frames are matched by
    number (in number order). Otherwise the cameras must hold as many files each, and are
    matched in order.

    Parameters
    ----------
    inputs : mapping of str to path, glob or sequence of them
        Per camera name, its images.

    Returns
    -------
    list of dict of str to Path

    Raises
    ------
    InputError
        If a camera's inputs name nothing (the message names the camera and the pattern), a
        file is given twice or to two cameras, or the cameras hold different numbers of
        images (the message gives each camera's count and, for numbered files, the numbers
        each camera lacks).
    """
    names = list(inputs)
    files = {n: _collect(n, inputs[n]) for n in names}
    owner: dict[Path, str] = {}
    for n in names:
        for p in files[n]:
            key = p.resolve()
            if key in owner:
                raise InputError(f"{p} is given to both camera {owner[key]} and camera {n}; give each camera its own "
                                 "images, e.g. 'cam1/*.png' and 'cam2/*.png'")
            owner[key] = n
    counts = ", ".join(f"{n} {len(files[n])}" for n in names)
    numbered = {}
    for n in names:
        table: dict[int, Path] = {}
        digits_of: dict[int, str] = {}
        ok = True
        for p in files[n]:
            d = file_number(p)
            if d is None or int(d) in table:
                ok = False
                break
            table[int(d)] = p
            digits_of[int(d)] = d
        if not ok:
            break
        numbered[n] = (table, digits_of)
    if len(numbered) == len(names):
        sets = {n: set(numbered[n][0]) for n in names}
        every = set().union(*sets.values())
        if all(s == every for s in sets.values()):
            return [{n: numbered[n][0][k] for n in names} for k in sorted(every)]
        common = set.intersection(*sets.values())
        if common or len({len(files[n]) for n in names}) != 1:
            parts = []
            for n in names:
                lack = sorted(every - sets[n])
                if lack:
                    digits = [next(numbered[m][1][k] for m in names if k in numbered[m][1]) for k in lack]
                    parts.append(f"camera {n} has no image for {number_listing(digits)}")
            raise InputError(f"the cameras' image numbers differ (images per camera: {counts}): " + "; ".join(parts))
    if len({len(files[n]) for n in names}) != 1:
        raise InputError(f"every camera needs one image per frame, but the counts differ ({counts}) and the file names "
                         "carry no numbers that would match them; give each camera as many images, in the same order")
    return [{n: files[n][j] for n in names} for j in range(len(files[names[0]]))]
