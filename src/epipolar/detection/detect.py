"""Finding calibration targets in images, in bounded time, with a reason when not found.

Chessboards are looked for on reduced copies of the image, cheapest first:

1. OpenCV's classic ``findChessboardCorners`` on a *quick* copy (~320 px for images larger
   than twice the coarse side, else the 640 px coarse copy). It takes a few milliseconds
   when a board is there; when none is, its cost grows with the pixels and the clutter of
   the copy, which is why large images get the small copy. On a copy that is mostly pixel
   noise it is skipped: its thresholding turns noise into thousands of false quads.
2. ``findChessboardCornersSB`` on the coarse copy, asked for a *smaller* square grid with
   ``CALIB_CB_LARGER``: it finds the board, and also tells what grid is there when it is
   not the one asked for (counted squares, another board, a partial view). Its cost is
   bounded on images without a board.
3. Only when step 2 saw a chessboard grid: the classic detector on the coarse copy (large
   images) and at a second scale, and SB for the exact size.

Every corner is then refined at full resolution with ``cornerSubPix`` and a window that
follows the local square size, and checked: a refined corner should be point-symmetric
(an X-junction) and in line with its grid neighbours; one that is not is re-seeded from
its neighbours and refined again. One still out of line, or with no contrast around it
(covered), is dropped with a note. Corner 0 is put where the board frame says
(``docs/conventions.md``).

ChArUco markers are found on a reduced copy of large images (marker corners refined there
and at full resolution), and OpenCV's ``CharucoDetector`` interpolates and refines the
ChArUco corners at full resolution, with its window that stays clear of the markers. A
corner that is then not an X-junction is re-seeded from its neighbours, or dropped.
Circle grids are found on a reduced copy and their centres refined at full resolution.

Every image gets a :class:`Detection`: found, or not found with a :class:`DetectionStatus`
and a reason in plain words.
"""

from __future__ import annotations

import json
import logging
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import cv2
import numpy as np

from epipolar.core.camera import ImageSize
from epipolar.core.documents import parse_json
from epipolar.core.errors import EpipolarError, InputError
from epipolar.detection.charuco import detect_charuco
from epipolar.detection.chessboard import detect_chessboard
from epipolar.detection.circles import detect_circles
from epipolar.detection.types import (
    DETECTOR_VERSION,
    Detection,
    DetectionStatus,
    DetectOptions,
    thumbnail_of,
)
from epipolar.sources.images import EXIF_ROTATION, ImageLike, ImageRead, read_image
from epipolar.targets.board import Board, BoardKind

__all__ = ["check_set", "detect_board", "detect_file", "detect_images", "DetectionCache"]

_log = logging.getLogger(__name__)


def detect_board(image: ImageLike, board: Board, *, options: DetectOptions = DetectOptions()) -> Detection:
    """Look for ``board`` in one image.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) uint8 ndarray, an image file's path, or an ImageRead
        A file is read as stored (no EXIF rotation; the detection says when it has one).
    board : Board
    options : DetectOptions

    Returns
    -------
    Detection
        Found, or not found with the reason (an unreadable file too). Never raises for an
        image without a board.
    """
    if not isinstance(image, np.ndarray):
        return _detect_read(image if isinstance(image, ImageRead) else read_image(image), board, options)
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if gray.dtype != np.uint8:
        gray = cv2.convertScaleAbs(gray)
    t0 = time.perf_counter()
    if board.kind is BoardKind.CHESSBOARD:
        det = detect_chessboard(gray, board, options)
    elif board.kind is BoardKind.CHARUCO:
        det = detect_charuco(gray, board, options)
    else:
        det = detect_circles(gray, board, options)
    return det.replace(elapsed_s=time.perf_counter() - t0, thumbnail=thumbnail_of(gray))


def detect_file(path: str, board: Board, options: DetectOptions) -> Detection:
    return _detect_read(read_image(path), board, options)


def _detect_read(r: ImageRead, board: Board, options: DetectOptions) -> Detection:
    path = r.path
    if r.image is None:
        return Detection(name=path, status=DetectionStatus.UNREADABLE, reason=r.error, sha1=r.sha1)
    det = detect_board(r.image, board, options=options).replace(name=path, sha1=r.sha1)
    if r.exif_orientation:
        note = (f"the file's EXIF tag says '{EXIF_ROTATION.get(r.exif_orientation, r.exif_orientation)}'; "
                "it was NOT applied (pixels used as stored)")
        det = det.replace(exif_orientation=r.exif_orientation,
                          reason=note if det.reason is None else f"{det.reason}; {note}")
    return det


def _worker_init() -> None:
    cv2.setNumThreads(1)


class DetectionCache:
    """Detections stored as JSON lines next to the output, so an interrupted run resumes.

    Each line is written and flushed as soon as an image is done. A key holds the file's
    path, size and modification time, the board spec and the detector version and options.
    """

    def __init__(self, path: str | os.PathLike, board: Board, options: DetectOptions) -> None:
        self.path = Path(path)
        self._salt = f"{DETECTOR_VERSION}|{board.spec}|{options.key()}"
        self._entries: dict[str, Detection] = {}
        self._cut_short = False  # the file ends inside a line: the next write starts a new one
        if self.path.is_file():
            try:
                text = self.path.read_text(errors="replace")
            except OSError as exc:
                raise InputError(f"cannot read the detection cache {str(self.path)!r} ({exc.strerror or exc}); "
                                 "remove it, or pass --no-cache") from None
            self._cut_short = bool(text) and not text.endswith("\n")
            for line in text.splitlines():
                try:
                    rec = parse_json(line, "detection cache")
                    self._entries[rec["key"]] = Detection.from_dict(rec["detection"])
                except (ValueError, KeyError, TypeError, OverflowError, EpipolarError):
                    continue  # a line cut short by an interruption, or damaged: that image is redone

    def key(self, path: str) -> str:
        try:
            st = os.stat(path)
            return f"{os.path.abspath(path)}|{st.st_size}|{st.st_mtime_ns}|{self._salt}"
        except OSError:
            return f"{os.path.abspath(path)}|missing|{self._salt}"

    def get(self, path: str) -> Detection | None:
        det = self._entries.get(self.key(path))
        return det.replace(name=path) if det is not None else None

    def put(self, path: str, det: Detection) -> None:
        k = self.key(path)
        self._entries[k] = det
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with open(self.path, "a") as fh:
                fh.write(("\n" if self._cut_short else "") + json.dumps({"key": k, "detection": det.to_dict()}) + "\n")
                fh.flush()
        except OSError as exc:
            raise InputError(f"cannot write the detection cache {str(self.path)!r} ({exc.strerror or exc}); write "
                             "the output in a folder you can write to, or pass --no-cache") from None
        self._cut_short = False

    def __len__(self) -> int:
        return len(self._entries)


def detect_images(
    paths: Sequence[str | os.PathLike],
    board: Board,
    *,
    options: DetectOptions = DetectOptions(),
    cache: str | os.PathLike | None = None,
    workers: int | None = None,
    progress: Callable[[Detection], None] | None = None,
) -> list[Detection]:
    """Detect ``board`` in every image file, on all cores, with a resumable cache.

    After detection the set is checked as a whole: images whose size differs from the
    most common size, and byte-identical duplicates, are marked as not usable, with the
    reason.

    Parameters
    ----------
    paths : sequence of paths
    board : Board
    options : DetectOptions
    cache : path, optional
        JSON-lines cache file; results already there are reused.
    workers : int, optional
        Processes to use (default: all cores).
    progress : callable, optional
        Called with each Detection as it completes (the CLI's progress bar).

    Returns
    -------
    list of Detection
        One per input path, in input order.
    """
    names = [str(p) for p in paths]
    store = DetectionCache(cache, board, options) if cache is not None else None
    results: dict[int, Detection] = {}
    todo = []
    for i, p in enumerate(names):
        hit = store.get(p) if store is not None else None
        if hit is not None:
            results[i] = hit
            if progress:
                progress(hit)
        else:
            todo.append(i)
    n_workers = workers or os.cpu_count() or 1

    def done(i: int, det: Detection) -> None:
        results[i] = det
        if store is not None:
            store.put(names[i], det)
        if progress:
            progress(det)

    if todo and n_workers > 1 and len(todo) > 2:
        # never fork a process that has run OpenCV's threads: the child can inherit a held lock
        import multiprocessing
        from concurrent.futures.process import BrokenProcessPool

        method = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
        try:
            with ProcessPoolExecutor(max_workers=min(n_workers, len(todo)), initializer=_worker_init,
                                     mp_context=multiprocessing.get_context(method)) as pool:
                futures = {pool.submit(detect_file, names[i], board, options): i for i in todo}
                for fut in as_completed(futures):
                    done(futures[fut], fut.result())
        except (BrokenProcessPool, RuntimeError):
            if getattr(multiprocessing.current_process(), "_inheriting", False):
                # a worker re-running the script while it starts (the flag multiprocessing itself
                # checks): it must stop here, not do the work and the rest of the script too
                raise
            # the workers could not start: a script that calls this without
            # ``if __name__ == "__main__":`` is run again by every worker (Python's spawn rule)
            _log.warning("detection worker processes could not start (a script that detects images must call it "
                         "under 'if __name__ == \"__main__\":'); detecting the rest in this process")
        todo = [i for i in todo if i not in results]
    for i in todo:
        done(i, detect_file(names[i], board, options))
    return check_set([results[i] for i in range(len(names))])


def check_set(detections: Sequence[Detection]) -> list[Detection]:
    """Mark images whose size differs from the most common one, and duplicate files."""
    sizes = [d.image_size for d in detections if d.image_size is not None]
    out = list(detections)
    if sizes:
        values, counts = np.unique(np.array([s.cv for s in sizes]), axis=0, return_counts=True)
        common = ImageSize(*values[int(np.argmax(counts))])
        for k, d in enumerate(out):
            if d.image_size is not None and d.image_size != common:
                rot = " (it looks rotated: check EXIF orientation)" if d.image_size.cv == common.cv[::-1] else ""
                out[k] = d.replace(status=DetectionStatus.SIZE_MISMATCH,
                                   reason=f"image is {d.image_size}, the rest of the set is {common}{rot}")
    seen: dict[str, str] = {}
    for k, d in enumerate(out):
        if d.sha1 is None:
            continue
        if d.sha1 in seen and d.status is not DetectionStatus.UNREADABLE:
            out[k] = d.replace(status=DetectionStatus.DUPLICATE, reason=f"same file content as {seen[d.sha1]}")
        else:
            seen.setdefault(d.sha1, d.name)
    return out
