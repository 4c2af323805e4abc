"""The capture session folder: every kept image written atomically with a manifest, resumable.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from epipolar.calibration.capture_rules import Target, ViewFeatures, view_features
from epipolar.core.camera import ImageSize
from epipolar.core.checks import describe_value
from epipolar.core.documents import parse_json
from epipolar.core.errors import FileFormatError, InputError
from epipolar.core.files import atomic_write_text, read_text_file, write_image
from epipolar.detection.detect import detect_board
from epipolar.sources.images import read_image
from epipolar.targets.board import Board, parse_board

__all__ = ["FORMAT", "FORMAT_VERSION", "KeptView", "MANIFEST", "now_text", "Session", "session_folder"]


MANIFEST = "manifest.json"

FORMAT = "epipolar-capture-session"

FORMAT_VERSION = 1


@dataclass(frozen=True)
class KeptView:
    """One kept frame (pair) as the manifest records it."""

    index: int
    files: dict[str, str]
    frame: int
    time_s: float
    reason: str
    features: tuple[ViewFeatures, ...]

    def to_dict(self) -> dict:
        return {"index": self.index, "files": dict(self.files), "frame": self.frame, "time_s": self.time_s,
                "reason": self.reason, "features": [f.to_dict() for f in self.features]}

    @classmethod
    def from_dict(cls, d: dict) -> KeptView:
        return cls(int(d["index"]), {str(k): str(v) for k, v in d["files"].items()}, int(d.get("frame", -1)),
                   float(d.get("time_s", 0.0)), str(d.get("reason", "")),
                   tuple(ViewFeatures.from_dict(f) for f in d.get("features", [])))


def now_text() -> str:
    return _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


class Session:
    """A capture session folder: kept images, written as they are taken, and a manifest.

    Layout (``docs/capture.md``)::

        SESSION/manifest.json
        SESSION/cam/view_0000.png         (mono; stereo: left/ and right/)
        SESSION/dropped/...               (views dropped with "drop last")
        SESSION/camera.json | rig.json    (after calibration)

    Every image is written atomically before the manifest names it, and the manifest is
    replaced atomically, so the folder is consistent after any interruption. Images found
    in the folder without a manifest entry (an interruption between the two writes) are
    adopted back on :meth:`open`.
    """

    def __init__(self, folder: Path, manifest: dict) -> None:
        self.folder = folder
        self._m = manifest
        self._lock = threading.RLock()
        self._created: list[Path] = []  # folders create() made, which discard() may remove

    # construction
    @classmethod
    def create(cls, folder: str | os.PathLike[str], board: Board, cameras: Sequence[str], *,
               target: Target | None = None) -> Session:
        """Start a new session in ``folder`` (created; it must not hold a session already).

        Raises
        ------
        InputError
            When the folder already holds a session (use :meth:`open` to resume), or is a file.
        """
        folder = Path(folder)
        cls.check_new(folder)
        cams = [str(c) for c in cameras]
        if not cams or len(set(cams)) != len(cams) or not all(_is_plain_name(c) for c in cams):
            raise InputError(f"cameras: expected one or more distinct plain names, got {describe_value(cams)}")
        m = {"format": FORMAT, "version": FORMAT_VERSION, "board": board.spec, "cameras": cams,
             "image_size": None, "created": now_text(), "updated": now_text(),
             "target": target.to_dict() if target else None, "views": [], "dropped": [], "events": []}
        s = cls(folder, m)
        made = [] if folder.is_dir() else [p for p in (folder, *folder.parents) if not p.exists()]
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"{folder}: cannot create the session folder ({exc.strerror or exc})") from None
        s._created = made  # the folders this session made, for discard()
        s._save()
        return s

    @staticmethod
    def check_new(folder: str | os.PathLike[str]) -> None:
        """Raise unless a new session can start in ``folder`` (before anything is opened or written).

        Raises
        ------
        InputError
            When the folder already holds a session (resume it), or is a file.
        """
        folder = Path(folder)
        if (folder / MANIFEST).exists():
            raise InputError(f"{folder}: already holds a capture session; resume it with --resume {folder}")
        if folder.exists() and not folder.is_dir():
            raise InputError(f"{folder}: is a file, not a folder")

    def discard(self) -> None:
        """Remove a session that never kept a view: its manifest, and the folders it created if empty.

        A session with views is left as it is.
        """
        with self._lock:
            if self._m["views"] or self._m["dropped"]:
                return
            with contextlib.suppress(OSError):
                (self.folder / MANIFEST).unlink()
            for made in self._created:
                with contextlib.suppress(OSError):
                    made.rmdir()  # only when empty

    @classmethod
    def open(cls, folder: str | os.PathLike[str], *, adopt: bool = True) -> Session:
        """Open an existing session (to resume or to calibrate it).

        Raises
        ------
        InputError
            When the folder holds no manifest.
        FileFormatError
            When the manifest is not a capture session.
        """
        folder = Path(folder)
        path = folder / MANIFEST
        if not path.is_file():
            raise InputError(f"{folder}: not a capture session (no {MANIFEST})")
        try:
            m = parse_json(read_text_file(path, "capture manifest"), str(path))
        except json.JSONDecodeError as exc:
            raise FileFormatError(f"{path}: cannot be read as JSON (line {exc.lineno}: {exc.msg})") from None
        if not isinstance(m, dict) or m.get("format") != FORMAT:
            raise FileFormatError(f"{path}: not an epipolar capture manifest (format "
                                  f"{describe_value(m.get('format'))})" if isinstance(m, dict)
                                  else f"{path}: not a JSON object")
        version = m.get("version", 0)
        if not isinstance(version, int) or isinstance(version, bool):
            raise FileFormatError(f"{path}: 'version' must be a whole number, got {describe_value(version)}")
        if version > FORMAT_VERSION:
            raise FileFormatError(f"{path}: manifest version {m.get('version')} is newer than this epipolar reads")
        s = cls(folder, m)
        s._check_manifest(path)
        if adopt:
            s._adopt_orphans()
        return s

    def _check_manifest(self, path: Path) -> None:
        """The manifest's cameras, board and views, and that every file it names lies inside the session.

        Raises
        ------
        FileFormatError
            Naming what is wrong: a path outside the session (``../x.jpg``, ``/etc/passwd``, a
            link out of the folder) is never read, moved or written.
        """
        m = self._m
        cams = m.get("cameras")
        if not isinstance(cams, list) or not cams or not all(isinstance(c, str) and _is_plain_name(c) for c in cams):
            raise FileFormatError(f"{path}: 'cameras' must be a list of plain names, got {describe_value(cams)}")
        try:
            parse_board(m.get("board"))
        except (InputError, FileFormatError, TypeError, AttributeError):
            raise FileFormatError(f"{path}: 'board' is not a board spec: {describe_value(m.get('board'))}") from None
        root = os.path.realpath(self.folder)
        for key in ("views", "dropped"):
            entries = m.get(key, [])
            if not isinstance(entries, list):
                raise FileFormatError(f"{path}: {key!r} must be a list, got {describe_value(entries)}")
            for i, entry in enumerate(entries):
                try:
                    view = KeptView.from_dict(entry)
                except (KeyError, TypeError, ValueError, AttributeError, OverflowError):
                    raise FileFormatError(f"{path}: {key}[{i}] is not a kept view: {describe_value(entry)}") from None
                for rel in view.files.values():
                    target = os.path.realpath(os.path.join(root, rel))
                    if (os.path.isabs(rel) or ".." in Path(rel).parts
                            or os.path.commonpath([root, target]) != root):
                        raise FileFormatError(f"{path}: {key}[{i}] names {describe_value(rel)}, which is outside the "
                                              "session folder; a session only holds its own images")
        m.setdefault("views", [])
        m.setdefault("dropped", [])
        m.setdefault("events", [])

    # properties
    @property
    def board(self) -> Board:
        return parse_board(self._m["board"])

    @property
    def cameras(self) -> list[str]:
        return list(self._m["cameras"])

    @property
    def image_size(self) -> ImageSize | None:
        s = self._m.get("image_size")
        return ImageSize(*s) if s else None

    @property
    def views(self) -> list[KeptView]:
        with self._lock:
            return [KeptView.from_dict(v) for v in self._m["views"]]

    @property
    def manifest(self) -> dict:
        with self._lock:
            return json.loads(json.dumps(self._m))

    def __len__(self) -> int:
        return len(self._m["views"])

    def image_paths(self, camera: str | None = None) -> list[Path]:
        """Kept images of one camera (default: the only one), in the order kept.

        Raises
        ------
        InputError
            When ``camera`` is not one of the session's, or is omitted for a stereo session.
        """
        if camera is None:
            if len(self.cameras) != 1:
                raise InputError(f"{self.folder}: a stereo session ({', '.join(self.cameras)}); name the camera")
            camera = self.cameras[0]
        if camera not in self.cameras:
            raise InputError(f"camera {camera!r}: the session has {', '.join(self.cameras)}")
        return [self.folder / v.files[camera] for v in self.views]

    # changes
    def _save(self) -> None:
        self._m["updated"] = now_text()
        atomic_write_text(self.folder / MANIFEST, json.dumps(self._m, indent=1) + "\n")

    def note(self, event: str) -> None:
        """Record an event (device lost, resumed, ...) in the manifest."""
        with self._lock:
            self._m["events"].append({"time": now_text(), "event": str(event)})
            self._save()

    def _next_index(self) -> int:
        used = [v["index"] for v in self._m["views"]] + [v["index"] for v in self._m["dropped"]]
        return max(used, default=-1) + 1

    def add(self, images: dict[str, np.ndarray], *, frame: int, time_s: float, reason: str,
            features: Sequence[ViewFeatures]) -> KeptView:
        """Write one kept frame (pair): images first, then the manifest.

        Raises
        ------
        InputError
            When the cameras do not match the session's, or the image size differs from the
            session's first view.
        """
        with self._lock:
            if sorted(images) != sorted(self.cameras):
                raise InputError(f"images for cameras {sorted(images)}, the session has {self.cameras}")
            sizes = {ImageSize.of(im) for im in images.values()}
            size = self.image_size
            if len(sizes) != 1 or (size is not None and sizes != {size}):
                raise InputError(f"image size {', '.join(map(str, sizes))} differs from the session's {size}")
            i = self._next_index()
            files = {}
            for cam, im in images.items():
                rel = f"{cam}/view_{i:04d}.png"
                write_image(self.folder / rel, im)
                files[cam] = rel
            view = KeptView(i, files, int(frame), float(time_s), reason, tuple(features))
            if size is None:
                self._m["image_size"] = list(sizes.pop().cv)
            self._m["views"].append(view.to_dict())
            self._save()
            return view

    def drop_last(self) -> KeptView | None:
        """Drop the last kept view: its images move to ``dropped/``, the manifest lists it there."""
        with self._lock:
            if not self._m["views"]:
                return None
            return self.drop(int(self._m["views"][-1]["index"]))

    def drop(self, index: int) -> KeptView | None:
        """Drop the kept view with this index (``KeptView.index``): its images move to ``dropped/``, the
        manifest lists it there. None when no kept view has that index."""
        with self._lock:
            at = [k for k, v in enumerate(self._m["views"]) if int(v["index"]) == int(index)]
            if not at:
                return None
            d = self._m["views"][at[0]]
            moved = {}
            for cam, rel in d["files"].items():
                src, dst = self.folder / rel, self.folder / "dropped" / rel
                dst.parent.mkdir(parents=True, exist_ok=True)
                if src.exists():
                    src.replace(dst)
                moved[cam] = f"dropped/{rel}"
            self._m["views"].pop(at[0])
            self._m["dropped"].append({**d, "files": moved})
            self._save()
            return KeptView.from_dict(d)

    def _adopt_orphans(self) -> None:
        """Images written but not yet in the manifest (interrupted between the writes) join it."""
        named = {rel for v in self._m["views"] for rel in v["files"].values()}
        first = self.cameras[0]
        folder = self.folder / first
        if not folder.is_dir():
            return
        board = self.board
        for p in sorted(folder.glob("view_*.png")):
            rels = {c: f"{c}/{p.name}" for c in self.cameras}
            if any(r in named for r in rels.values()) or not all((self.folder / r).is_file() for r in rels.values()):
                continue
            images: dict[str, np.ndarray] = {}
            feats: list = []
            for cam, rel in rels.items():
                r = read_image(self.folder / rel)
                det = detect_board(r.image, board) if r.image is not None else None
                f = view_features(det, board) if det is not None else None
                if f is None:
                    break
                images[cam], feats = r.image, feats + [f]  # type: ignore[assignment]  # found, so read
            else:
                i = int(p.stem.split("_")[1])
                self._m["views"].append(KeptView(i, rels, -1, 0.0, "recovered after an interruption",
                                                 tuple(feats)).to_dict())
                self._m["views"].sort(key=lambda v: v["index"])
                if self._m.get("image_size") is None:
                    self._m["image_size"] = list(ImageSize.of(next(iter(images.values()))).cv)
                self._save()


def _is_plain_name(name: str) -> bool:
    """A camera name that is one path component: no separators, not '.' or '..'."""
    return bool(name) and name not in (".", "..") and not any(c in name for c in "/\\\0") and len(name) <= 64


def session_folder(path: str | os.PathLike[str]) -> Path | None:
    """``path`` as a session folder when it holds a capture manifest, else None."""
    p = Path(path)
    return p if p.is_dir() and (p / MANIFEST).is_file() else None
