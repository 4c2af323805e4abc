"""Track outputs: the CSV and JSON-lines formats (``epipolar.track/1``) and a UDP sender.
"""

from __future__ import annotations

import contextlib
import csv
import io as _io
import json
import math
import os
import socket
from pathlib import Path
from typing import Any, Self, TextIO

import numpy as np

from epipolar.core.errors import FileFormatError, InputError
from epipolar.core.files import PathLike
from epipolar.tracking.tracker import DenseStats, TrackPoint, TrackState

__all__ = ["parse_udp_address", "read_track_csv", "TRACK_COLUMNS", "TrackCsvWriter", "UdpSender"]


# Outputs
TRACK_COLUMNS = (
    "frame", "time_s", "x_m", "y_m", "z_m", "sigma_m", "state", "measured_x_m", "measured_y_m", "measured_z_m",
    "measured_sigma_m", "left_x_px", "left_y_px", "right_x_px", "right_y_px", "epipolar_px", "candidates_left",
    "candidates_right", "rejected", "dense_x_m", "dense_y_m", "dense_z_m", "dense_x_min_m", "dense_x_max_m",
    "dense_y_min_m", "dense_y_max_m", "dense_z_min_m", "dense_z_max_m", "dense_pixels", "detail",
)


def _fmt(v: float, digits: int) -> str:
    v = float(v)
    return f"{v:.{digits}f}" if math.isfinite(v) else "nan"


def _csv_row(p: TrackPoint) -> list[str]:
    d = p.dense
    dense = ([*d.mean_m, d.min_m[0], d.max_m[0], d.min_m[1], d.max_m[1], d.min_m[2], d.max_m[2]]
             if d is not None else [math.nan] * 9)
    return ([str(p.frame), _fmt(p.time_s, 6)] + [_fmt(v, 6) for v in p.position_m] + [_fmt(p.sigma_m, 6),
            p.state.value] + [_fmt(v, 6) for v in p.measured_m] + [_fmt(p.measured_sigma_m, 6)]
            + [_fmt(v, 3) for v in (*p.left_px, *p.right_px)] + [_fmt(p.epipolar_px, 3), str(p.candidates[0]),
            str(p.candidates[1]), str(p.rejected)] + [_fmt(v, 6) for v in dense]
            + [str(d.n_pixels if d is not None else 0), p.detail])


class TrackCsvWriter:
    """Write track points to a CSV file as they come, one line per frame, flushed each time.

    The file starts with the header line ``TRACK_COLUMNS``; a controller may read it while
    it grows (``tail -f``). A text stream (``sys.stdout``) may be given instead of a path; it
    is written to and left open.

    Raises
    ------
    InputError
        If the file cannot be created.
    """

    def __init__(self, path: PathLike | TextIO) -> None:
        self.path: Path | None = None
        self._file: TextIO
        self._own = isinstance(path, (str, os.PathLike))  # a stream (standard output) is written to, not closed
        if not isinstance(path, (str, os.PathLike)):
            self._file = path
        else:
            self.path = Path(path)
            try:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self._file = open(self.path, "w", encoding="utf-8", newline="")  # noqa: SIM115 - closed by close()
            except OSError as exc:
                raise InputError(f"cannot write {str(self.path)!r}: {exc.strerror or exc}") from None
        self._writer = csv.writer(self._file, lineterminator="\n")
        self._writer.writerow(TRACK_COLUMNS)
        self._file.flush()

    def write(self, point: TrackPoint) -> None:
        self._writer.writerow(_csv_row(point))
        self._file.flush()

    def close(self) -> None:
        if self._own:
            self._file.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_track_csv(path: PathLike) -> list[TrackPoint]:
    """Read a track CSV written by :class:`TrackCsvWriter` (``covariance_m2`` is not stored: None).

    Raises
    ------
    InputError
        If the file does not exist.
    FileFormatError
        If its header is not the track header or a line does not parse (the line number says which).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"track file {str(p)!r}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise FileFormatError(f"track file {str(p)!r}: cannot read it ({exc})") from None
    rows = list(csv.reader(_io.StringIO(text)))
    if not rows or tuple(rows[0]) != TRACK_COLUMNS:
        raise FileFormatError(f"track file {str(p)!r}: the first line is not the track header "
                              f"({','.join(TRACK_COLUMNS[:7])},...)")
    out = []
    for line_no, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        try:
            if len(row) != len(TRACK_COLUMNS):
                raise ValueError(f"expected {len(TRACK_COLUMNS)} fields, got {len(row)}")
            r = dict(zip(TRACK_COLUMNS, row, strict=True))
            f = {k: float(v) for k, v in r.items() if k not in ("state", "detail", "frame", "candidates_left",
                                                                 "candidates_right", "rejected", "dense_pixels")}
            n_dense = int(r["dense_pixels"])
            dense = None
            if n_dense > 0:
                dense = DenseStats(np.array([f["dense_x_m"], f["dense_y_m"], f["dense_z_m"]]),
                                   np.array([f["dense_x_min_m"], f["dense_y_min_m"], f["dense_z_min_m"]]),
                                   np.array([f["dense_x_max_m"], f["dense_y_max_m"], f["dense_z_max_m"]]), n_dense)
            out.append(TrackPoint(
                frame=int(r["frame"]), time_s=f["time_s"], state=TrackState(r["state"]), position_m=np.array([f["x_m"], f["y_m"],
                                                                                                              f["z_m"]]),
                sigma_m=f["sigma_m"], covariance_m2=None, measured_m=np.array([f["measured_x_m"], f["measured_y_m"],
                                                                               f["measured_z_m"]]),
                measured_sigma_m=f["measured_sigma_m"], left_px=np.array([f["left_x_px"], f["left_y_px"]]),
                right_px=np.array([f["right_x_px"], f["right_y_px"]]), epipolar_px=f["epipolar_px"],
                candidates=(int(r["candidates_left"]), int(r["candidates_right"])), rejected=int(r["rejected"]),
                detail=r["detail"], dense=dense))
        except (ValueError, KeyError) as exc:
            raise FileFormatError(f"track file {str(p)!r}, line {line_no}: {exc}") from None
    return out


def parse_udp_address(text: str) -> tuple[str, int]:
    """``HOST:PORT``, ``:PORT`` or ``PORT`` (host 127.0.0.1) to ``(host, port)``.

    Raises
    ------
    InputError
        If the port is not a number from 1 to 65535.
    """
    s = str(text).strip()
    host, sep, port = s.rpartition(":")
    if not sep:
        host, port = "", s
    host = host.strip("[]") or "127.0.0.1"
    if not port.isdigit() or not 1 <= int(port) <= 65535:
        raise InputError(f"UDP address: expected HOST:PORT (or PORT, host 127.0.0.1) with a port from 1 to 65535, "
                         f"got {text!r}")
    return host, int(port)


class UdpSender:
    """Send each track point as one JSON datagram (UTF-8, the :meth:`TrackPoint.to_dict` form).

    Parameters
    ----------
    address : str or (str, int)
        ``HOST:PORT`` (:func:`parse_udp_address`).
    """

    def __init__(self, address: str | tuple[str, int]) -> None:
        self.address = parse_udp_address(address) if isinstance(address, str) else (str(address[0]), int(address[1]))
        try:
            info = socket.getaddrinfo(self.address[0], self.address[1], type=socket.SOCK_DGRAM)
        except socket.gaierror as exc:
            raise InputError(f"UDP address {self.address[0]}:{self.address[1]}: unknown host ({exc})") from None
        family, _, _, _, sockaddr = info[0]
        self._sockaddr = sockaddr
        self._socket = socket.socket(family, socket.SOCK_DGRAM)

    def send(self, message: TrackPoint | dict[str, Any]) -> None:
        data = message.to_dict() if isinstance(message, TrackPoint) else message
        # nobody listening, a full buffer: a datagram may be lost, the track goes on
        with contextlib.suppress(OSError):
            self._socket.sendto(json.dumps(data, separators=(",", ":")).encode(), self._sockaddr)

    def close(self) -> None:
        self._socket.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
