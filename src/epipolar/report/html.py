"""Reports: one self-contained HTML file per result, to open in a browser, offline.

A report starts with the verdict and its reasons in plain words, then shows the figures
behind them. Everything is inside the one file: the CSS and the little JavaScript (a 3-D
viewer you can drag) are inline, and every figure is a ``data:image/png;base64`` image, so
the file opens from disk on a computer with no network. The figures are drawn by
:mod:`epipolar.report.plots`; this module only assembles them. All text from results and files
is escaped.

Examples
--------
>>> html = camera_report(load_calibration("camera.json"), images=["photos/"])  # doctest: +SKIP
>>> write_report("camera.html", html)                                          # doctest: +SKIP
"""

from __future__ import annotations

import base64
import html as _html
import json
import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from epipolar.core.errors import InputError
from epipolar.core.files import atomic_write_text
from epipolar.core.quality import Reason, Verdict

__all__ = [
    "esc", "fmt", "img", "MAX_CLOUD_POINTS", "page", "PAIR_PX", "para", "PathLike", "section", "sections", "table",
    "THUMB_PX", "verdict_html", "viewer_html", "write_report",
]


PathLike = str | os.PathLike

THUMB_PX = 240  # thumbnail width

PAIR_PX = 1280  # widest rectified pair shown

MAX_CLOUD_POINTS = 4000  # points sent to the interactive viewer

_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0;color:#222;background:#fafafa}
main{max-width:1100px;margin:0 auto;padding:1em 1.5em 3em}
h1{font-size:1.6em;margin:.6em 0 .2em} h2{font-size:1.25em;border-bottom:1px solid #ccc;padding-bottom:.2em;
margin-top:1.8em} h3{font-size:1.05em;margin-top:1.2em}
.meta{color:#666;font-size:.9em}
.verdict{border-radius:6px;padding:.7em 1em;margin:1em 0;border:2px solid}
.verdict .word{font-size:1.4em;font-weight:bold;text-transform:uppercase}
.v-good{background:#eaf7ea;border-color:#3a9a3a} .v-usable{background:#fff6e0;border-color:#d39a00}
.v-poor{background:#fdecec;border-color:#c62828} .v-none{background:#eee;border-color:#999}
.reasons{margin:.4em 0 0;padding-left:1.2em} .reasons li{margin:.2em 0}
.sev-problem::marker{color:#c62828} .sev-warning::marker{color:#d39a00} .sev-info::marker{color:#888}
.sev{font-size:.75em;text-transform:uppercase;font-weight:bold;margin-right:.4em}
.sev-problem .sev{color:#c62828} .sev-warning .sev{color:#b07f00} .sev-info .sev{color:#888}
table{border-collapse:collapse;margin:.5em 0;font-size:.9em} th,td{padding:.2em .6em;border-bottom:1px solid #ddd;
text-align:right} th{background:#f0f0f0} td:first-child,th:first-child{text-align:left}
td.text,th.text{text-align:left}
figure{margin:.8em 0;display:inline-block;vertical-align:top} figure img{max-width:100%;height:auto;
border:1px solid #ddd;background:#fff} figcaption{font-size:.85em;color:#555;max-width:680px}
.thumbs figure{width:250px;margin:.3em} .thumbs figcaption{font-size:.75em}
.unused{color:#c62828} .missing{color:#666;font-style:italic}
canvas.v3d{border:1px solid #ddd;background:#fff;cursor:grab;max-width:100%}
nav{font-size:.85em;margin:.5em 0} nav a{margin-right:.8em}
"""

# A small 3-D viewer: orthographic, drag to turn, wheel to zoom. Written for these reports;
# its data sit in a <script type="application/json"> beside each canvas.
_JS = """
(function(){
function draw(c){var d=c._d,g=c.getContext('2d'),w=c.width,h=c.height;g.clearRect(0,0,w,h);
var cy=Math.cos(c._yaw),sy=Math.sin(c._yaw),cp=Math.cos(c._pitch),sp=Math.sin(c._pitch);
var s=c._zoom*Math.min(w,h)/(2.2*d.r);
function P(x,y,z){x-=d.c[0];y-=d.c[1];z-=d.c[2];var x1=cy*x+sy*z,z1=-sy*x+cy*z;var y1=cp*y-sp*z1;
return [w/2+s*x1,h/2+s*y1];}
g.lineWidth=1.2;
(d.lines||[]).forEach(function(L){g.strokeStyle=L.c;g.beginPath();
for(var i=0;i<L.p.length;i++){var q=P(L.p[i][0],L.p[i][1],L.p[i][2]);if(i)g.lineTo(q[0],q[1]);else g.moveTo(q[0],q[1]);}
g.stroke();});
var p=d.points||[],k=d.colors||[];
for(var i=0;i<p.length;i+=3){var q=P(p[i],p[i+1],p[i+2]);
g.fillStyle=k.length?'rgb('+k[i]+','+k[i+1]+','+k[i+2]+')':'#2b7bba';g.fillRect(q[0]-1,q[1]-1,2,2);}
g.fillStyle='#666';g.font='11px sans-serif';g.fillText('drag to turn, wheel to zoom',6,h-6);}
function setup(c){var src=document.getElementById(c.getAttribute('data-json'));if(!src)return;
c._d=JSON.parse(src.textContent);var v=c._d.v||[-0.7,-0.35];c._yaw=v[0];c._pitch=v[1];c._zoom=1;var down=null;
c.addEventListener('pointerdown',function(e){down=[e.clientX,e.clientY];c.setPointerCapture(e.pointerId);});
c.addEventListener('pointermove',function(e){if(!down)return;c._yaw+=(e.clientX-down[0])*0.01;
c._pitch+=(e.clientY-down[1])*0.01;down=[e.clientX,e.clientY];draw(c);});
c.addEventListener('pointerup',function(){down=null;});
c.addEventListener('wheel',function(e){e.preventDefault();c._zoom*=e.deltaY<0?1.1:1/1.1;draw(c);},{passive:false});
draw(c);}
document.querySelectorAll('canvas.v3d').forEach(setup);
})();
"""


def esc(text: object) -> str:
    return _html.escape(str(text), quote=True)


def img(png: bytes, alt: str, caption: str | None = None) -> str:
    data = base64.b64encode(png).decode("ascii")
    cap = f"<figcaption>{esc(caption)}</figcaption>" if caption else ""
    return f'<figure><img src="data:image/png;base64,{data}" alt="{esc(alt)}">{cap}</figure>'


def section(sid: str, title: str, body: str, level: int = 2) -> str:
    return f'<section id="{esc(sid)}"><h{level}>{esc(title)}</h{level}>\n{body}\n</section>\n'


def sections() -> tuple[list[str], list[tuple[str, str]], Callable[[str, str, str], None]]:
    """A page's sections as they are added: their HTML, the navigation entries (id, name), and the
    ``add(sid, name, body)`` that appends a :func:`section` to both."""
    parts: list[str] = []
    nav: list[tuple[str, str]] = []

    def add(sid: str, name: str, body: str) -> None:
        parts.append(section(sid, name, body))
        nav.append((sid, name))

    return parts, nav, add


def table(header: Sequence[str], rows: Sequence[Sequence], *, text_cols: Sequence[int] = ()) -> str:
    head = "".join(f'<th class="text">{esc(h)}</th>' if i in text_cols else f"<th>{esc(h)}</th>"
                   for i, h in enumerate(header))
    body = []
    for row in rows:
        cells = "".join(f'<td class="text">{esc(c)}</td>' if i in text_cols else f"<td>{esc(c)}</td>"
                        for i, c in enumerate(row))
        body.append(f"<tr>{cells}</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def para(text: str, cls: str | None = None) -> str:
    return f'<p class="{cls}">{esc(text)}</p>' if cls else f"<p>{esc(text)}</p>"


def verdict_html(verdict: Verdict | None, reasons: Sequence[Reason], *, what: str, none_text: str = "") -> str:
    if verdict is None:
        word, cls, lead = "no verdict", "v-none", none_text
    else:
        word, cls = verdict.value, f"v-{verdict.value}"
        lead = {"good": f"This {what} can be trusted for measurement.",
                "usable": f"This {what} can be used, with the caveats below.",
                "poor": f"Do not trust this {what}: see the problems below."}[verdict.value]
    items = "".join(f'<li class="sev-{r.severity.value}"><span class="sev">{esc(r.severity.value)}</span>'
                    f"{esc(r.message)}</li>" for r in reasons)
    listing = f'<ul class="reasons">{items}</ul>' if items else "<p>No findings.</p>"
    return f'<div class="verdict {cls}"><span class="word">{esc(word)}</span> — {esc(lead)}{listing}</div>'


def viewer_html(sid: str, lines: Sequence[tuple[np.ndarray, str]], points: np.ndarray | None = None,
            colors_rgb: np.ndarray | None = None, *, width: int = 640, height: int = 420,
            view: tuple[float, float] = (-0.7, -0.35)) -> str:
    """An interactive 3-D view (canvas + inline JSON); points are in the camera frame, metres."""
    everything = [p for p, _ in lines] + ([points] if points is not None and len(points) else [])
    allpts = np.vstack(everything) if everything else np.zeros((1, 3))
    lo, hi = allpts.min(axis=0), allpts.max(axis=0)
    data = {"c": [round(float(v), 5) for v in 0.5 * (lo + hi)],
            "r": round(max(float(np.max(hi - lo)) / 2, 1e-6), 5), "v": [float(view[0]), float(view[1])],
            "lines": [{"c": c, "p": np.round(p, 5).tolist()} for p, c in lines]}
    if points is not None and len(points):
        data["points"] = np.round(points, 4).ravel().tolist()
        if colors_rgb is not None:
            data["colors"] = np.asarray(colors_rgb, dtype=int).ravel().tolist()
    text = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")
    return (f'<canvas class="v3d" width="{width}" height="{height}" data-json="{esc(sid)}-data"></canvas>'
            f'<script type="application/json" id="{esc(sid)}-data">{text}</script>')


def page(title: str, subtitle: str, body: str, nav: Sequence[tuple[str, str]]) -> str:
    links = "".join(f'<a href="#{esc(sid)}">{esc(name)}</a>' for sid, name in nav)
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>{esc(title)}</title><style>{_CSS}</style></head>\n<body><main>\n"
            f"<h1>{esc(title)}</h1><p class=\"meta\">{esc(subtitle)}</p><nav>{links}</nav>\n"
            f"{body}\n</main><script>{_JS}</script></body></html>\n")


def fmt(value: float | None, digits: int = 3, unit: str = "") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    return f"{value:.{digits}f}{(' ' + unit) if unit else ''}"


def write_report(path: PathLike, html: str) -> Path:
    """Write a report atomically (parent folders are created); returns the path."""
    if not isinstance(html, str):
        raise InputError(f"html: expected the report's text, got {type(html).__name__}")
    return atomic_write_text(path, html)
