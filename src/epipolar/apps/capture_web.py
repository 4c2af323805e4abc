"""The capture's live view: a local web page (aiohttp) with the image, coverage, advice and buttons.

The server runs in a background thread with its own event loop; the capture loop feeds a
:class:`~epipolar.calibration.capture.Capture` in another thread, and the page reads it:

- ``GET /`` the page; ``GET /frame.jpg`` the latest frame(s), corners drawn, as JPEG;
- ``GET /status.json`` counts, coverage bars, advice, verdict, uncertainty;
- ``POST /keep``, ``POST /drop``, ``POST /finish`` the buttons.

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
from typing import TYPE_CHECKING, Self

import cv2
import numpy as np

from epipolar.calibration.capture import Capture
from epipolar.core.errors import InputError
from epipolar.detection.drawing import draw_detection

if TYPE_CHECKING:
    from aiohttp import web
    from aiohttp.typedefs import Handler

__all__ = ["CaptureServer", "check_address", "check_port", "PAGE", "TOKEN_HEADER"]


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
#advice { font-size: 20px; font-weight: bold; margin: 8px 0; }
.good { color: #080; } .usable { color: #a60; } .poor { color: #b00; }
#warning { color: #b00; }
</style></head><body>
<h1>epipolar capture</h1>
<div id="wrap">
 <div><img id="live" src="/frame.jpg?n=0" alt="live camera view">
  <div><button id="keep">Keep frame</button><button id="drop">Drop last</button>
  <button id="finish">Finish</button></div></div>
 <div>
  <div id="advice">…</div>
  <div>frames <span id="frames">0</span> · kept <b id="kept">0</b></div>
  <div id="last"></div>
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
<script>
let n = 0, busy = false;
const TOKEN = "__TOKEN__";
const $ = id => document.getElementById(id);
function post(path) {
  return fetch(path, {method: 'POST', headers: {'X-Epipolar-Token': TOKEN}}).then(r => r.json()).then(show);
}
$('keep').onclick = () => post('/keep');
$('drop').onclick = () => post('/drop');
$('finish').onclick = () => post('/finish');
function show(s) {
  $('frames').textContent = s.frames; $('kept').textContent = s.kept; $('advice').textContent = s.advice;
  for (const k of ['x', 'y', 'size', 'tilt', 'image']) $('bar-' + k).style.width = (100 * s.coverage[k]) + '%';
  $('verdict').textContent = s.verdict || 'not yet'; $('verdict').className = s.verdict || '';
  $('uncertainty').textContent = s.uncertainty === null ? '–' :
      (s.uncertainty_unit === 'm' ? (100 * s.uncertainty).toFixed(2) + ' cm' : s.uncertainty.toFixed(2) + ' px');
  $('target').textContent = s.target ? '(target: ' + s.target + ')' : '';
  $('last').textContent = s.last ? ('frame ' + s.last.index + ': ' + s.last.reason) : '';
  $('state').textContent = s.finished ? 'finished: the session is saved'
    : (s.done ? 'target met' : (s.calibrating ? 'calibrating…' : ''));
  $('warning').textContent = s.warning || '';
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
        self.frames_served = 0

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    # handlers
    def _jpeg(self) -> bytes:
        latest = self.capture.latest
        if latest:
            views = [draw_detection(im, det, self.capture.board) for im, det in latest.values()]
            h = min(v.shape[0] for v in views)
            img = np.hstack([v[:h] for v in views])
        else:
            img = np.zeros((240, 320, 3), np.uint8)
            cv2.putText(img, "waiting for frames", (30, 125), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (200, 200, 200), 2)
        if img.shape[1] > self.jpeg_width_px:
            s = self.jpeg_width_px / img.shape[1]
            img = cv2.resize(img, (self.jpeg_width_px, max(1, round(img.shape[0] * s))), interpolation=cv2.INTER_AREA)
        return cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 80])[1].tobytes()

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
        host = headers.get("Host")
        if not self.host_allowed(host):
            return f"refused: the Host header {str(host)[:80]!r} is not this page's address"
        if method == "POST":
            if headers.get("Origin") != f"http://{host}":
                return "refused: a button's request must come from the capture page itself (Origin)"
            if not hmac.compare_digest(str(headers.get(TOKEN_HEADER, "")), self.token):
                return "refused: the request does not carry this session's token; reload the page"
        return None

    def _app(self) -> web.Application:
        from aiohttp import web

        @web.middleware
        async def guard(request: web.Request, handler: Handler) -> web.StreamResponse:
            why = self.refusal(request.method, request.headers)
            if why is not None:
                log.warning("capture page: %s", why)
                return web.Response(status=403, text=why + "\n")
            return await handler(request)

        async def page(request: web.Request) -> web.Response:
            return web.Response(text=PAGE.replace("__TOKEN__", self.token), content_type="text/html",
                                headers={"Cache-Control": "no-store", "X-Frame-Options": "DENY",
                                         "Referrer-Policy": "no-referrer"})

        async def frame(request: web.Request) -> web.Response:
            data = await asyncio.get_running_loop().run_in_executor(None, self._jpeg)
            self.frames_served += 1
            return web.Response(body=data, content_type="image/jpeg", headers={"Cache-Control": "no-store"})

        async def status(request: web.Request) -> web.Response:
            return web.json_response(self._status(), dumps=json.dumps)

        async def keep(request: web.Request) -> web.Response:
            self.capture.request_keep()
            return web.json_response(self._status())

        async def drop(request: web.Request) -> web.Response:
            await asyncio.get_running_loop().run_in_executor(None, self.capture.drop_last)
            return web.json_response(self._status())

        async def finish(request: web.Request) -> web.Response:
            self.capture.finish()
            return web.json_response(self._status())

        app = web.Application(middlewares=[guard])
        app.router.add_get("/", page)
        app.router.add_get("/frame.jpg", frame)
        app.router.add_get("/status.json", status)
        app.router.add_post("/keep", keep)
        app.router.add_post("/drop", drop)
        app.router.add_post("/finish", finish)
        return app

    async def _serve(self) -> None:
        from aiohttp import web

        runner = web.AppRunner(self._app(), access_log=None)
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
            await runner.cleanup()

    def _run(self) -> None:
        self._loop = asyncio.new_event_loop()
        try:
            self._loop.run_until_complete(self._serve())
        except BaseException as exc:  # noqa: BLE001 - handed to start(), which raises it in the caller's thread
            self._error = exc
            self._ready.set()
        finally:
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
