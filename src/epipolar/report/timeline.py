"""The timeline page of a recording: what happened to the rig, and to the depth, over time.

Made from a batch's ``frames.csv`` (:mod:`epipolar.io.frames_table`) alone, so it can be
drawn again later (``epipolar report frames.csv -o timeline.html``). One figure, its panels
sharing the time axis:

- **vertical error**: the median and the worst (over the image, from the fitted field) of
  the rectified vertical offset of the features matched in each checked pair, pixels, with
  the threshold; where the rig's confirmed state is ``calibration-suspect`` the panel is
  shaded;
- **measured fraction**: the fraction of pixels with a measured disparity;
- **nearest obstacle**: the nearest sector distance with its one-sigma band, metres;
- **tracked range**: z of the tracked object with its sigma, when tracking.

Panels the table has no data for are left out. The moments where the rig's health changed
state (:func:`epipolar.calibration.health_timeline.health_changes`) are vertical lines
across every panel, red when it became suspect and green when it became ``ok`` again,
listed in a table below with the frame that confirmed each.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from epipolar.calibration.health import HealthState
from epipolar.calibration.health_timeline import DEFAULT_CONFIRM, HealthChange, health_changes
from epipolar.core.errors import EpipolarError, InputError
from epipolar.io.frames_table import MANIFEST_NAME, read_frames_columns, read_manifest
from epipolar.report.html import fmt, img, page, para, section, table, write_report

__all__ = ["plot_timeline", "timeline_report", "write_timeline"]


_COLUMNS = ("frame", "time_s", "status", "reason", "health_state", "vertical_px", "vertical_worst_px",
            "measured_fraction", "nearest_m", "nearest_sigma_m", "z_m", "sigma_m", "track_state")

_SUSPECT, _OK, _LINE, _BAND = "#d1495b", "#3a9a3a", "#2b7bba", "#2b7bba33"

_MARKERS_UP_TO = 400  # points get markers below this many frames

_FAILURES_LISTED = 20


def plot_timeline(columns: dict[str, np.ndarray], changes: Sequence[HealthChange], *,
                  threshold_px: float | None = 1.0) -> bytes:
    """The timeline figure (see the module) as PNG bytes.

    Parameters
    ----------
    columns : dict of str to ndarray
        From :func:`epipolar.io.frames_table.read_frames_columns`: ``time_s``, and any of
        ``vertical_px``, ``vertical_worst_px``, ``measured_fraction``, ``nearest_m``,
        ``nearest_sigma_m``, ``z_m``, ``sigma_m``, ``health_state``.
    changes : sequence of HealthChange
    threshold_px : float, optional
        The health check's threshold, drawn on the vertical-error panel.

    Raises
    ------
    InputError
        If there is no time column or no row.
    """
    import matplotlib

    matplotlib.use("Agg", force=True)
    from matplotlib.figure import Figure

    t = np.asarray(columns.get("time_s", ()), dtype=np.float64)
    if t.size == 0:
        raise InputError("the table has no rows to draw a timeline of")

    def col(name: str) -> np.ndarray:
        v = columns.get(name)
        return np.full(t.shape, np.nan) if v is None else np.asarray(v, dtype=np.float64)

    def has(*names: str) -> bool:
        return any(np.isfinite(col(n)).any() for n in names)

    panels = [p for p, ok in (("vertical", has("vertical_px", "vertical_worst_px")),
                              ("measured", has("measured_fraction")), ("nearest", has("nearest_m")),
                              ("tracked", has("z_m"))) if ok] or ["vertical"]
    fig = Figure(figsize=(9.0, 1.9 + 1.9 * len(panels)), dpi=96)
    axes = fig.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0]
    marker = "." if t.size <= _MARKERS_UP_TO else None
    states = np.asarray(columns.get("health_state", np.full(t.shape, "", dtype=object)), dtype=object)
    for ax, name in zip(axes, panels, strict=True):
        if name == "vertical":
            v, w = col("vertical_px"), col("vertical_worst_px")
            checked = np.isfinite(v) | np.isfinite(w)
            ax.plot(t[checked], w[checked], color=_SUSPECT, lw=1, marker=marker, ms=3, label="worst over the image")
            ax.plot(t[checked], v[checked], color=_LINE, lw=1, marker=marker, ms=3, label="median")
            if threshold_px is not None:
                ax.axhline(threshold_px, color="k", ls="--", lw=0.8, label=f"threshold {threshold_px:g} px")
            unknown = states == HealthState.UNKNOWN.value
            if unknown.any():
                ax.plot(t[unknown], np.zeros(int(unknown.sum())), "x", color="#888888", ms=4,
                        label="too few matches to tell")
            ax.set_ylabel("vertical error (px)")
            ax.legend(fontsize=7, loc="upper left")
        elif name == "measured":
            ax.plot(t, col("measured_fraction"), color=_LINE, lw=1, marker=marker, ms=3)
            ax.set_ylim(0, 1.02)
            ax.set_ylabel("measured fraction")
        elif name == "nearest":
            d, s = col("nearest_m"), col("nearest_sigma_m")
            ax.fill_between(t, d - s, d + s, color=_BAND, lw=0, label="± 1 sigma")
            ax.plot(t, d, color=_LINE, lw=1, marker=marker, ms=3, label="nearest sector distance")
            ax.set_ylabel("nearest obstacle (m)")
            ax.legend(fontsize=7, loc="upper left")
        else:
            z, s = col("z_m"), col("sigma_m")
            ax.fill_between(t, z - s, z + s, color=_BAND, lw=0)
            ax.plot(t, z, color=_LINE, lw=1, marker=marker, ms=3)
            ax.set_ylabel("tracked z (m)")
        ax.grid(True, alpha=0.3)
    _shade_suspect(axes, t, changes)
    for change in changes:
        for ax in axes:
            ax.axvline(change.time_s, color=_SUSPECT if change.after is HealthState.SUSPECT else _OK, lw=1.5)
        axes[0].annotate(f"frame {change.frame}: {change.after.value}", (change.time_s, 1.0),
                         xycoords=("data", "axes fraction"), xytext=(3, -12), textcoords="offset points", fontsize=7,
                         color=_SUSPECT if change.after is HealthState.SUSPECT else _OK)
    axes[-1].set_xlabel("time, seconds of the recording")
    fig.tight_layout()
    from epipolar.report.plots import figure_png

    return figure_png(fig)


def _shade_suspect(axes, t: np.ndarray, changes: Sequence[HealthChange]) -> None:
    start = None
    for change in changes:
        if change.after is HealthState.SUSPECT:
            start = change.time_s
        elif start is not None:
            for ax in axes:
                ax.axvspan(start, change.time_s, color=_SUSPECT, alpha=0.08, lw=0)
            start = None
    if start is not None:
        for ax in axes:
            ax.axvspan(start, float(t.max()), color=_SUSPECT, alpha=0.08, lw=0)


def timeline_report(table_path: str | os.PathLike, *, confirm: int | None = None, title: str | None = None,
                    threshold_px: float | None = None) -> str:
    """The timeline page of a ``frames.csv`` (see the module), as one self-contained HTML document.

    Parameters
    ----------
    table_path : path
    confirm : int, optional
        Checks in a row that must agree before the rig's state changes; default the one
        the batch used (its ``batch.json`` beside the table), else 3.
    title : str, optional
    threshold_px : float, optional
        The health threshold, drawn on the figure; default the batch's, else 1 px.

    Raises
    ------
    InputError, FileFormatError
        If the table cannot be read (:func:`epipolar.io.frames_table.read_frames_table`) or has no row.
    """
    manifest = _manifest(Path(table_path).parent / MANIFEST_NAME)
    if confirm is None:
        confirm = manifest.get("confirm", DEFAULT_CONFIRM)
    if threshold_px is None:
        threshold_px = manifest.get("threshold_px", 1.0)
    c = read_frames_columns(table_path, _COLUMNS)
    frames = c["frame"].astype(np.int64) if c["frame"].size else np.zeros(0, np.int64)
    changes = health_changes(frames.tolist(), c["time_s"].tolist(), c["health_state"].tolist(), confirm=confirm)
    status = c["status"]
    n, failed = len(frames), int(np.sum(status != "ok"))
    checked = int(np.sum(c["health_state"] != ""))
    span = f"{np.nanmin(c['time_s']):.2f} .. {np.nanmax(c['time_s']):.2f} s" if n else "n/a"
    rows = [["pairs", str(n)], ["failed", str(failed)], ["time", span]]
    if manifest.get("time_from"):
        rows.append(["times from", str(manifest["time_from"])])
    rows += [["health checks", str(checked)], ["health changes", str(len(changes))]]
    suspect = int(np.sum(c["health_state"] == HealthState.SUSPECT.value))
    if checked:
        rows.append(["checks that said calibration-suspect", f"{suspect} of {checked}"])
    if np.isfinite(c["nearest_m"]).any():
        rows.append(["nearest obstacle, closest", fmt(float(np.nanmin(c["nearest_m"])), 2, "m")])
    parts = [section("summary", "Summary", table(["", "value"], rows, text_cols=(1,)))]
    if changes:
        first = changes[0]
        verdict = (f"The rig's health changed {len(changes)} time{'s' if len(changes) != 1 else ''}; the first at frame "
                   f"{first.frame} ({first.time_s:.2f} s), from {first.before.value} to {first.after.value}, "
                   f"confirmed at frame {first.confirmed_frame}.")
    elif checked:
        verdict = "The rig's health did not change over the recording."
    else:
        verdict = "No pair was checked for the rig's health."
    parts.append(para(verdict))
    parts.append(section("timeline", "Timeline", img(plot_timeline(c, changes, threshold_px=threshold_px), "timeline",
                                                       "Vertical error (median and worst over the image), measured "
                                                       "fraction and nearest obstacle over time. Red lines: the rig "
                                                       "became calibration-suspect; green: ok again; shaded: suspect.")))
    if changes:
        parts.append(section("changes", "Health changes", table(
            ["frame", "time", "confirmed at frame", "from", "to"],
            [[str(ch.frame), fmt(ch.time_s, 2, "s"), str(ch.confirmed_frame), ch.before.value, ch.after.value]
             for ch in changes], text_cols=(3, 4))
            + para(f"A change is dated at the first of the {confirm} checks in a row that confirmed it.")))
    if failed:
        bad = np.flatnonzero(status != "ok")[:_FAILURES_LISTED]
        parts.append(section("failures", "Failed pairs", table(["frame", "reason"], [
            [str(int(frames[i])), str(c["reason"][i])] for i in bad], text_cols=(1,))
            + (para(f"... and {failed - len(bad)} more (see frames.csv).") if failed > len(bad) else "")))
    nav = [("summary", "Summary"), ("timeline", "Timeline")] + ([("changes", "Health changes")] if changes else []) \
        + ([("failures", "Failed pairs")] if failed else [])
    return page(title or f"Timeline: {table_path}", f"from {table_path}", "\n".join(parts), nav)


def _manifest(path: Path) -> dict:
    """The batch's ``batch.json`` beside a table, or nothing (a table may travel alone)."""
    try:
        data = read_manifest(path)
    except EpipolarError:
        return {}
    data = data or {}
    if not isinstance(data.get("confirm"), int) or isinstance(data.get("confirm"), bool) or data["confirm"] < 1:
        data.pop("confirm", None)
    if not isinstance(data.get("threshold_px"), (int, float)) or not data["threshold_px"] > 0:
        data.pop("threshold_px", None)
    return data


def write_timeline(path: str | os.PathLike, table_path: str | os.PathLike, **kwargs) -> Path:
    """:func:`timeline_report` written to ``path`` (atomically); returns the path."""
    return write_report(path, timeline_report(table_path, **kwargs))
