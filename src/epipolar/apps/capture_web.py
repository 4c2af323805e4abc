"""The capture's live view: a local web page (aiohttp) with the image, the ghost of the next pose, the
coverage so far, the kept views and the uncertainty map.

The server runs in a background thread with its own event loop; the capture loop feeds a
:class:`~epipolar.calibration.capture.Capture` in another thread, and the page reads it:

- ``GET /`` the page; ``GET /frame.jpg`` the latest frame(s) as JPEG, with the corners found, the
  cells of the image the kept views' corners reached (per camera, tinted green) and the ghost
  outline of the suggested pose (magenta; green when the live board matches it);
- ``GET /status.json`` counts, coverage bars, the suggestion in words, verdict, the target's figure
  and how far it is, the kept views with their RMS and influence;
- ``GET /thumb/N.jpg`` a kept view's thumbnail; ``GET /uncertainty.png`` the running calibration's
  projection uncertainty map, redrawn after each solve;
- ``POST /keep``, ``POST /skip`` (a pose the person cannot hold), ``POST /drop`` (``?view=N``: that
  view, else the last; the calibration is solved again without it), ``POST /finish`` the buttons.

A request the HTTP parser cannot take (no Host header, two of them, not HTTP) gets a short 400 of
our own and one line in the log, not aiohttp's bare answer and a traceback.

It listens on 127.0.0.1 unless told otherwise; another host is served only when asked, with
a warning, since anyone who can reach it can drive the capture. Every request must name the
page's own address in its ``Host`` header (a DNS-rebinding page, whose requests carry its
own host name, is refused), and a button's POST must come from the page's own ``Origin`` and
carry the per-session token the page holds (another site's page cannot read it), so no web
page the user happens to open can keep, drop or finish anything.
"""

from __future__ import annotations

import asyncio
import hmac
import ipaddress
import json
import logging
import secrets
import socket
import threading
from collections.abc import Mapping
from typing import Self

import cv2
import numpy as np
from aiohttp import web

from epipolar.calibration.capture import Capture
from epipolar.calibration.capture_guide import ghost_matches
from epipolar.core.errors import InputError
from epipolar.detection.drawing import draw_detection
from epipolar.sources.images import read_image

__all__ = ["CaptureServer", "check_address", "check_port", "draw_uncertainty", "GHOST_BGR", "MATCHED_BGR", "PAGE",
           "TOKEN_HEADER"]


log = logging.getLogger(__name__)

#: The header a button's POST carries the page's token in.
TOKEN_HEADER = "X-Epipolar-Token"

PAGE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>epipolar capture</title>
<style>
body { font-family: system-ui, sans-serif; margin: 16px; background: #f6f6f4; color: #222; }
#wrap { display: flex; gap: 20px; flex-wrap: wrap; }
#live { max-width: 820px; width: 100%; border: 1px solid #999; background: #000; }
.bar { width: 260px; height: 14px; background: #ddd; border-radius: 3px; margin: 2px 0 8px; }
.bar > div { height: 100%; background: #3a7; border-radius: 3px; }
button { font-size: 16px; padding: 8px 16px; margin-right: 8px; }
#advice { font-size: 20px; font-weight: bold; margin: 8px 0; max-width: 420px; }
#progress { font-size: 16px; margin: 4px 0 10px; }
.good { color: #080; } .usable { color: #a60; } .poor { color: #b00; }
#warning { color: #b00; }
#map { width: 320px; height: 240px; border: 1px solid #999; background: #eee; image-rendering: pixelated; }
#thumbs { display: flex; gap: 8px; flex-wrap: wrap; margin-top: 12px; }
.thumb { position: relative; width: 160px; font-size: 12px; }
.thumb img { width: 160px; border: 1px solid #888; display: block; }
.thumb .drop { position: absolute; top: 2px; right: 2px; font-size: 13px; padding: 1px 7px; margin: 0;
  background: #b00; color: #fff; border: none; border-radius: 3px; cursor: pointer; }
</style></head><body>
<h1>epipolar capture</h1>
<div id="wrap">
 <div><img id="live" src="/frame.jpg?n=0" alt="live camera view">
  <div><button id="keep">Keep frame</button><button id="skip">Skip this pose</button>
  <button id="drop">Drop last</button><button id="finish">Finish</button></div></div>
 <div>
  <div id="advice">…</div>
  <div id="progress"></div>
  <div>frames <span id="frames">0</span> · kept <b id="kept">0</b></div>
  <div id="last"></div>
  <h3>Projection uncertainty</h3>
  <img id="map" alt="projection uncertainty over the image" src="/uncertainty.png?v=none">
  <h3>Coverage</h3>
  <div>X</div><div class="bar"><div id="bar-x" style="width:0"></div></div>
  <div>Y</div><div class="bar"><div id="bar-y" style="width:0"></div></div>
  <div>size</div><div class="bar"><div id="bar-size" style="width:0"></div></div>
  <div>tilt</div><div class="bar"><div id="bar-tilt" style="width:0"></div></div>
  <div>image cells</div><div class="bar"><div id="bar-image" style="width:0"></div></div>
  <h3>Calibration</h3>
  <div>verdict: <b id="verdict">not yet</b></div>
  <div>uncertainty: <span id="uncertainty">–</span> <span id="target"></span></div>
  <div id="state"></div><div id="warning"></div>
 </div></div>
<h3>Kept views</h3>
<div id="thumbs"></div>
<script>
let n = 0, busy = false, shown = '', mapKey = '';
const TOKEN = "__TOKEN__";
const $ = id => document.getElementById(id);
function post(path) {
  return fetch(path, {method: 'POST', headers: {'X-Epipolar-Token': TOKEN}}).then(r => r.json()).then(show);
}
$('keep').onclick = () => post('/keep');
$('skip').onclick = () => post('/skip');
$('drop').onclick = () => post('/drop');
$('finish').onclick = () => post('/finish');
function fmt(v, unit) {
  return v === null ? '–' : (unit === 'm' ? (100 * v).toFixed(2) + ' cm' : v.toFixed(2) + ' px');
}
function thumbs(views) {
  const key = views.map(v => v.index + ':' + (v.rms_px === null ? '' : v.rms_px.toFixed(3))).join(',');
  if (key === shown) return;
  shown = key;
  const box = $('thumbs');
  box.textContent = '';
  for (const v of views) {
    const d = document.createElement('div'); d.className = 'thumb'; d.dataset.view = v.index;
    const im = document.createElement('img'); im.src = '/thumb/' + v.index + '.jpg'; im.alt = 'view ' + v.index;
    const b = document.createElement('button'); b.className = 'drop'; b.textContent = '✕'; b.title = 'drop this view';
    b.onclick = () => post('/drop?view=' + v.index);
    const t = document.createElement('div');
    t.textContent = 'view ' + v.index + (v.rms_px === null ? '' : ' · ' + v.rms_px.toFixed(2) + ' px') +
      (v.influence === null ? '' : ' · ×' + v.influence.toFixed(2));
    d.append(im, b, t); box.append(d);
  }
}
function show(s) {
  $('frames').textContent = s.frames; $('kept').textContent = s.kept; $('advice').textContent = s.advice;
  for (const k of ['x', 'y', 'size', 'tilt', 'image']) $('bar-' + k).style.width = (100 * s.coverage[k]) + '%';
  $('verdict').textContent = s.verdict || 'not yet'; $('verdict').className = s.verdict || '';
  $('uncertainty').textContent = fmt(s.uncertainty, s.uncertainty_unit);
  $('target').textContent = s.target ? '(target: ' + s.target + ')' : '';
  let p = '';
  if (s.limit !== null && s.uncertainty !== null) {
    p = s.done ? 'target met: ' + fmt(s.uncertainty, s.uncertainty_unit) + ' against ' + fmt(s.limit, s.uncertainty_unit)
      : fmt(s.uncertainty, s.uncertainty_unit) + ' now, target ' + fmt(s.limit, s.uncertainty_unit) + ' (' +
        (s.uncertainty / s.limit).toFixed(1) + '× to go)';
  }
  if (s.suggestion && s.suggestion.figure_after !== null) p += (p ? '; ' : '') + 'the next pose: about ' +
      fmt(s.suggestion.figure_after, s.uncertainty_unit);
  $('progress').textContent = p;
  $('last').textContent = s.last ? ('frame ' + s.last.index + ': ' + s.last.reason) : '';
  $('state').textContent = s.finished ? 'finished: the session is saved'
    : (s.done ? 'target met' : (s.calibrating ? 'calibrating…' : ''));
  $('warning').textContent = s.warning || '';
  thumbs(s.views || []);
  const key = s.map ? s.map.version : 'none';
  if (key !== mapKey) { mapKey = key; $('map').src = '/uncertainty.png?v=' + key; }
}
function tick() {
  fetch('/status.json').then(r => r.json()).then(show).catch(() => {});
  if (!busy) {
    busy = true; const img = new Image();
    img.onload = () => { $('live').src = img.src; busy = false; }; img.onerror = () => { busy = false; };
    img.src = '/frame.jpg?n=' + (++n);
  }
}
setInterval(tick, 300);
</script></body></html>
"""

#: Colours (BGR) of the overlays on the live image.
GHOST_BGR = (255, 0, 255)
MATCHED_BGR = (0, 220, 0)
COVERED_BGR = (60, 200, 60)


def _loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_address(host: str, port: int, *, allow_remote: bool = False) -> None:
    """Raise when the page cannot be served on ``host:port`` (call it before anything is started).

    Raises
    ------
    InputError
        A non-loopback host without ``allow_remote``, a port in use (the message suggests a
        free one), or a host that is not an address of this machine.
    """
    if not _loopback(host) and not allow_remote:
        raise InputError(f"--host {host}: not a loopback address; the page lets anyone who reaches it drive "
                         "the capture, so allow it explicitly (--allow-remote)")
    check_port(host, port)


def _host_name(header: str) -> tuple[str, int | None]:
    """``('127.0.0.1', 8765)`` from a Host header (``[::1]:8765`` too); port None when absent or odd."""
    text = header.strip().lower()
    if text.startswith("["):
        name, _, rest = text[1:].partition("]")
        port = rest[1:] if rest.startswith(":") else ""
    else:
        name, _, port = text.rpartition(":") if text.count(":") == 1 else (text, "", "")
    return name, int(port) if port.isdigit() else None


def _is_ip(name: str) -> bool:
    try:
        ipaddress.ip_address(name)
    except ValueError:
        return False
    return True


def check_port(host: str, port: int) -> None:
    """Raise when ``port`` on ``host`` cannot be listened on, suggesting a free one.

    Raises
    ------
    InputError
        The port is in use (the message suggests a free one), or the host is not an address
        of this machine.
    """
    if not 0 <= int(port) <= 65535:
        raise InputError(f"--port: expected 0 to 65535, got {port}")
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, int(port)))
        except OSError as exc:
            if exc.errno not in (98, 48, 10048, 13):  # EADDRINUSE (Linux, macOS, Windows), EACCES
                raise InputError(f"--host {host}: cannot listen there ({exc.strerror})") from None
            with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as t:
                t.bind((host, 0))
                free = t.getsockname()[1]
            raise InputError(f"port {port} on {host} is in use (or not allowed); try --port {free}") from None


def _overlay_coverage(img: np.ndarray, corners: np.ndarray, cells: tuple[int, int] = (16, 12)) -> None:
    """Tint, in place, the cells of a 16x12 grid that kept views' corners reached (deeper with more)."""
    if not len(corners):
        return
    h, w = img.shape[:2]
    cols, rows = cells
    gx = np.clip((corners[:, 0] + 0.5) / w * cols, 0, cols - 1).astype(int)
    gy = np.clip((corners[:, 1] + 0.5) / h * rows, 0, rows - 1).astype(int)
    counts = np.zeros((rows, cols))
    np.add.at(counts, (gy, gx), 1.0)
    alpha = np.clip(counts / max(1.0, float(np.percentile(counts[counts > 0], 90))), 0.0, 1.0) * 0.35
    a = cv2.resize(alpha.astype(np.float32), (w, h), interpolation=cv2.INTER_NEAREST)[..., None]
    tint = np.zeros_like(img, dtype=np.float32)
    tint[:] = COVERED_BGR
    img[:] = np.clip(img.astype(np.float32) * (1 - a) + tint * a, 0, 255).astype(np.uint8)


def draw_uncertainty(sigma_px: np.ndarray, limit: float | None, *, size: tuple[int, int] = (320, 240)) -> np.ndarray:
    """The uncertainty map as a picture (BGR): cells coloured from 0 to twice the target (or the worst cell),
    the cells at or under the target outlined in white, the lens's blind cells grey."""
    sig = np.asarray(sigma_px, dtype=np.float64)
    finite = np.isfinite(sig)
    top = 2 * limit if limit else (float(np.max(sig[finite])) if finite.any() else 1.0)
    v = np.where(finite, np.clip(sig / max(top, 1e-9), 0, 1), 0)
    img = cv2.applyColorMap((255 * v).astype(np.uint8), cv2.COLORMAP_TURBO)
    img[~finite] = (128, 128, 128)
    img = cv2.resize(img, size, interpolation=cv2.INTER_NEAREST)
    if limit:
        met = cv2.resize((finite & (sig <= limit)).astype(np.uint8), size, interpolation=cv2.INTER_NEAREST)
        contours, _ = cv2.findContours(met, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(img, contours, -1, (255, 255, 255), 2)
    return img


class _Handler(web.RequestHandler):
    """aiohttp's connection handler, answering requests its parser refuses with our own short 400."""

    def handle_error(self, request: web.BaseRequest, status: int = 500, exc: BaseException | None = None,
                     message: str | None = None) -> web.StreamResponse:
        if status != 400:
            return super().handle_error(request, status, exc, message)  # a bug: aiohttp logs its traceback
        why = str(getattr(exc, "message", None) or message or "unreadable request").strip().splitlines()[0][:120]
        why = why.rstrip(".")
        log.warning("capture page: refused a malformed request from %s (%s)", request.remote, why)
        resp = web.Response(status=400, text=f"400 bad request: {why}; the capture page answers plain HTTP/1.1 "
                                             "requests with one Host header\n")
        resp.force_close()
        return resp


class _Server(web.Server):
    def __call__(self) -> web.RequestHandler:
        return _Handler(self, loop=self._loop, **self._kwargs)


class CaptureServer:
    """Serve the live page of a capture on ``host:port`` from a background thread.

    Parameters
    ----------
    capture : Capture
    host : str
        127.0.0.1 by default; another host only with ``allow_remote``.
    port : int
        0 picks a free port (see :attr:`url`).
    allow_remote : bool
    jpeg_width_px : int
        Frames are scaled down to this width before encoding.

    Raises
    ------
    InputError
        A non-loopback host without ``allow_remote``, or a port in use.
    """

    def __init__(self, capture: Capture, *, host: str = "127.0.0.1", port: int = 8765, allow_remote: bool = False,
                 jpeg_width_px: int = 800) -> None:
        check_address(host, port, allow_remote=allow_remote)
        if not _loopback(host):
            log.warning("serving the capture page on %s: anyone who can reach it can drive the capture", host)
        self.capture, self.host, self.port = capture, host, int(port)
        self.token = secrets.token_urlsafe(24)  # in the page; a button's POST must carry it
        self.jpeg_width_px = jpeg_width_px
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._ready = threading.Event()
        self._stop: asyncio.Event | None = None
        self._error: BaseException | None = None
        self._thumbs: dict[int, bytes] = {}
        self._map: tuple[str, bytes] | None = None
        self.frames_served = 0

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    # pictures
    def _jpeg(self) -> bytes:
        cap = self.capture
        latest = cap.latest
        if latest:
            views = []
            suggestion = cap.suggestion
            for k, (cam, (im, det)) in enumerate(latest.items()):
                v = draw_detection(im, det, cap.board)
                _overlay_coverage(v, cap.corners_seen(cam))
                if k == 0 and suggestion is not None:
                    matched = det.found and ghost_matches(det, suggestion, cap.board, tolerance=cap.options.match_tolerance)
                    pts = np.round(suggestion.outline_px).astype(np.int32).reshape(-1, 1, 2)
                    thick = max(2, round(v.shape[1] / 320))
                    cv2.polylines(v, [pts], True, MATCHED_BGR if matched else GHOST_BGR, thick, cv2.LINE_AA)
                views.append(v)
            h = min(v.shape[0] for v in views)
            img = np.hstack([v[:h] for v in views])
        else:
            img = np.zeros((240, 320, 3), np.uint8)
            cv2.putText(img, "waiting for frames", (30, 125), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (200, 200, 200), 2)
        if img.shape[1] > self.jpeg_width_px:
            s = self.jpeg_width_px / img.shape[1]
            img = cv2.resize(img, (self.jpeg_width_px, max(1, round(img.shape[0] * s))), interpolation=cv2.INTER_AREA)
        return cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 80])[1].tobytes()

    def _thumb(self, index: int) -> bytes | None:
        if index in self._thumbs:
            return self._thumbs[index]
        views = {v.index: v for v in self.capture.session.views}
        if index not in views:
            return None
        ims = []
        for rel in views[index].files.values():
            r = read_image(self.capture.session.folder / rel, color=True)
            if r.image is not None:
                ims.append(r.image)
        if not ims:
            return None
        h = min(i.shape[0] for i in ims)
        img = np.hstack([i[:h] for i in ims])
        img = cv2.resize(img, (160 * len(ims), max(1, round(img.shape[0] * 160 * len(ims) / img.shape[1]))),
                         interpolation=cv2.INTER_AREA)
        data = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 80])[1].tobytes()
        self._thumbs[index] = data
        return data

    def _uncertainty_png(self) -> bytes:
        st = self.capture.status()
        key = "none" if st.map is None else str(st.map.get("version"))
        if self._map is not None and self._map[0] == key:
            return self._map[1]
        if st.map is None:
            img = np.full((240, 320, 3), 235, np.uint8)
            cv2.putText(img, "after the first solve", (40, 125), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (90, 90, 90), 2)
        else:
            sig = np.array([[np.nan if x is None else x for x in row] for row in st.map["sigma_px"]], dtype=np.float64)
            img = draw_uncertainty(sig, st.limit if st.uncertainty_unit == "px" else None)
        data = cv2.imencode(".png", img)[1].tobytes()
        self._map = (key, data)
        return data

    def _status(self) -> dict:
        d = self.capture.status().to_dict()
        d["finished"] = self.capture.finished
        return d

    def host_allowed(self, header: str | None) -> bool:
        """Whether a request's Host header names this page: its own address and port, ``localhost``
        for a loopback page, or (served to other machines) an IP address. A host *name* other than
        those is what a DNS-rebinding page sends, and is refused."""
        if not header:
            return False
        name, port = _host_name(header)
        if port != self.port:
            return False
        if name == self.host.lower():
            return True
        if _loopback(self.host):
            return name == "localhost" or (_is_ip(name) and ipaddress.ip_address(name).is_loopback)
        return _is_ip(name)

    def refusal(self, method: str, headers: Mapping[str, str]) -> str | None:
        """Why a request is refused (one line), or None when it may go through."""
        hosts = headers.getall("Host", []) if hasattr(headers, "getall") else [headers.get("Host")]
        host = hosts[0] if len(hosts) == 1 else None
        if len(hosts) > 1:
            return "refused: the request names more than one Host"
        if not self.host_allowed(host):
            return f"refused: the Host header {str(host)[:80]!r} is not this page's address"
        if method == "POST":
            if headers.get("Origin") != f"http://{host}":
                return "refused: a button's request must come from the capture page itself (Origin)"
            if not hmac.compare_digest(str(headers.get(TOKEN_HEADER, "")), self.token):
                return "refused: the request does not carry this session's token; reload the page"
        return None

    async def _dispatch(self, request: web.BaseRequest) -> web.StreamResponse:
        why = self.refusal(request.method, request.headers)
        if why is not None:
            log.warning("capture page: %s", why)
            return web.Response(status=403, text=why + "\n")
        loop = asyncio.get_running_loop()
        path, method = request.path, request.method
        if method == "GET" and path == "/":
            return web.Response(text=PAGE.replace("__TOKEN__", self.token), content_type="text/html",
                                headers={"Cache-Control": "no-store", "X-Frame-Options": "DENY",
                                         "Referrer-Policy": "no-referrer"})
        if method == "GET" and path == "/frame.jpg":
            data = await loop.run_in_executor(None, self._jpeg)
            self.frames_served += 1
            return web.Response(body=data, content_type="image/jpeg", headers={"Cache-Control": "no-store"})
        if method == "GET" and path == "/status.json":
            return web.json_response(self._status(), dumps=json.dumps)
        if method == "GET" and path == "/uncertainty.png":
            data = await loop.run_in_executor(None, self._uncertainty_png)
            return web.Response(body=data, content_type="image/png", headers={"Cache-Control": "no-store"})
        if method == "GET" and path.startswith("/thumb/") and path.endswith(".jpg"):
            stem = path[len("/thumb/"):-len(".jpg")]
            thumb = await loop.run_in_executor(None, self._thumb, int(stem)) if stem.isdigit() and len(stem) < 9 \
                else None
            if thumb is None:
                return web.Response(status=404, text="no such kept view\n")
            return web.Response(body=thumb, content_type="image/jpeg")
        if method == "POST" and path in ("/keep", "/drop", "/finish", "/skip"):
            if path == "/keep":
                self.capture.request_keep()
            elif path == "/finish":
                self.capture.finish()
            elif path == "/skip":
                await loop.run_in_executor(None, self.capture.skip)
            else:
                view = request.query.get("view")
                if view is None:
                    await loop.run_in_executor(None, self.capture.drop_last)
                elif view.isdigit() and len(view) < 9:
                    await loop.run_in_executor(None, self.capture.drop, int(view))
                else:
                    return web.Response(status=400, text="400 bad request: view must be a kept view's number\n")
            return web.json_response(self._status())
        if path in ("/", "/frame.jpg", "/status.json", "/uncertainty.png", "/keep", "/drop", "/finish", "/skip"):
            return web.Response(status=405, text=f"405: {method} is not how {path} is used\n")
        return web.Response(status=404, text="404: the capture page has no such address\n")

    async def _serve(self) -> None:
        server = _Server(self._dispatch, access_log=None)
        runner = web.ServerRunner(server, shutdown_timeout=1.0)
        await runner.setup()
        try:
            site = web.TCPSite(runner, self.host, self.port)
            await site.start()
            if self.port == 0:
                self.port = runner.addresses[0][1]
            self._stop = asyncio.Event()
            self._ready.set()
            await self._stop.wait()
        finally:
            await asyncio.sleep(0.05)  # connections being accepted now are made before they are closed
            for conn in server.connections:  # a request left half-way is not waited for
                conn.force_close()
            await runner.cleanup()
            for conn in server.connections:
                conn.force_close()
            await server.shutdown(1.0)

    def _run(self) -> None:
        self._loop = asyncio.new_event_loop()
        try:
            self._loop.run_until_complete(self._serve())
        except BaseException as exc:  # noqa: BLE001 - handed to start(), which raises it in the caller's thread
            self._error = exc
            self._ready.set()
        finally:
            # what is still pending (a request the browser left open) is cancelled and awaited,
            # so that closing the loop destroys no pending task
            pending = [t for t in asyncio.all_tasks(self._loop) if not t.done()]
            for t in pending:
                t.cancel()
            if pending:
                self._loop.run_until_complete(asyncio.gather(*pending, return_exceptions=True))
            self._loop.run_until_complete(self._loop.shutdown_asyncgens())
            self._loop.run_until_complete(self._loop.shutdown_default_executor())
            self._loop.close()

    def start(self) -> CaptureServer:
        """Start serving; returns when the page can be loaded.

        Raises
        ------
        InputError
            When the server cannot listen.
        """
        self._thread = threading.Thread(target=self._run, name="capture-web", daemon=True)
        self._thread.start()
        self._ready.wait(10.0)
        if self._error is not None:
            raise InputError(f"cannot serve on {self.host}:{self.port}: {self._error}")
        return self

    def stop(self) -> None:
        if self._loop is not None and self._stop is not None and self._thread is not None and self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._stop.set)
            self._thread.join(5.0)

    def __enter__(self) -> Self:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
