"""The batch's table (frames.csv), its row blocks and manifest; the rig's health over time."""

from __future__ import annotations

import math

import numpy as np
import pytest

from epipolar.calibration.health import HealthState
from epipolar.calibration.health_timeline import HealthTimeline, health_changes
from epipolar.core.errors import FileFormatError, InputError
from epipolar.core.files import atomic_writer
from epipolar.io.frames_table import (
    BLOCK_FRAMES,
    RowBlocks,
    format_cell,
    frames_columns,
    read_frames_columns,
    read_frames_table,
    read_manifest,
    write_frames_table,
    write_manifest,
)
from epipolar.report.timeline import timeline_report

OK, SUSPECT, UNKNOWN = "ok", "calibration-suspect", "unknown"


def test_columns_per_job_carry_their_units():
    depth = frames_columns("depth", n_sectors=3)
    assert depth[:3] == ("frame", "time_s", "status")
    assert {"nearest_m", "nearest_sigma_m", "sector2_m", "sector2_sigma_m", "sector2_measured_fraction",
            "vertical_px", "vertical_worst_px", "matches", "rig_state", "reason", "key"} <= set(depth)
    assert "sector3_m" not in depth
    assert {"x_m", "y_m", "z_m", "sigma_m", "track_state"} <= set(frames_columns("track"))
    assert "nearest_m" not in frames_columns("check")
    with pytest.raises(InputError, match="expected depth, check or track, got 'other'"):
        frames_columns("other")


def test_cells_read_back_exactly(tmp_path):
    x = 0.1 + 0.2  # a float with every digit needed
    assert [format_cell(v) for v in (None, math.nan, math.inf, 3, np.int64(4), True, x, "a,b")] == [
        "", "", "", "3", "4", "1", repr(x), "a,b"]
    assert len(format_cell("x" * 10_000)) == 4000
    columns = frames_columns("check")
    rows = [dict.fromkeys(columns, "") | {"frame": str(i), "time_s": format_cell(i / 30), "status": "ok",
                                        "vertical_px": format_cell(x), "health_state": OK,
                                        "reason": 'said "no", then, left'} for i in range(3)]
    assert write_frames_table(tmp_path / "frames.csv", columns, iter(rows)) == 3
    back = list(read_frames_table(tmp_path / "frames.csv"))
    assert back[1]["frame"] == 1 and back[1]["time_s"] == 1 / 30 and back[2]["vertical_px"] == x
    assert back[0]["reason"] == 'said "no", then, left' and math.isnan(back[0]["vertical_worst_px"])
    assert back[0]["matches"] is None
    cols = read_frames_columns(tmp_path / "frames.csv", ["frame", "vertical_px", "health_state", "nearest_m", "z_m"])
    assert cols["frame"].tolist() == [0, 1, 2] and cols["health_state"].tolist() == [OK] * 3
    assert np.isnan(cols["nearest_m"]).all()  # a column the table does not have


def test_hostile_or_foreign_tables_are_refused(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text("a,b\n1,2\n")
    with pytest.raises(FileFormatError, match="not a frames table of 'epipolar batch' \\(no 'frame' column\\)"):
        list(read_frames_table(p))
    p.write_text("frame,time_s\n1,soon\n")
    with pytest.raises(FileFormatError, match=r"line 2: column 'time_s' holds 'soon', not a number"):
        list(read_frames_table(p))
    p.write_bytes(b"frame\n\xff\xfe\n")
    with pytest.raises(FileFormatError, match="cannot be read as CSV"):
        list(read_frames_table(p))
    with pytest.raises(InputError, match="no such file"):
        list(read_frames_table(tmp_path / "none.csv"))
    p.write_text("")
    with pytest.raises(FileFormatError, match="no 'frame' column"):
        list(read_frames_table(p))


def test_row_blocks_keep_rows_by_frame(tmp_path):
    columns = ("frame", "time_s", "status", "key")
    blocks = RowBlocks(tmp_path / "rows", columns)
    assert blocks.load(0) == {}
    rows = {f: {"frame": str(f), "time_s": "0.0", "status": "ok", "key": "k"} for f in (3, 1, BLOCK_FRAMES + 2)}
    blocks.save(0, {f: r for f, r in rows.items() if f < BLOCK_FRAMES})
    blocks.save(1, {f: r for f, r in rows.items() if f >= BLOCK_FRAMES})
    assert sorted(blocks.load(0)) == [1, 3]
    assert [r["frame"] for r in blocks.rows(BLOCK_FRAMES + 5)] == ["1", "3", str(BLOCK_FRAMES + 2)]
    assert [r["frame"] for r in blocks.rows(3)] == ["1"]
    assert RowBlocks(tmp_path / "rows", ("frame", "other")).load(0) == {}  # another job's layout: not read
    blocks.path(0).write_bytes(b"\xff\x00garbage")
    assert blocks.load(0) == {}  # a damaged block is computed again


def test_manifest(tmp_path):
    write_manifest(tmp_path / "batch.json", {"job": "depth", "n": 3})
    assert read_manifest(tmp_path / "batch.json") == {"format": "epipolar.batch/1", "job": "depth", "n": 3}
    assert read_manifest(tmp_path / "none.json") is None
    (tmp_path / "other.json").write_text('{"format": "epipolar.rig/1"}')
    with pytest.raises(FileFormatError, match="not a batch manifest .*format 'epipolar.rig/1'"):
        read_manifest(tmp_path / "other.json")
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(FileFormatError, match="not a batch manifest"):
        read_manifest(tmp_path / "bad.json")


def test_the_streaming_writer_is_atomic(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text("old\n")
    with pytest.raises(RuntimeError), atomic_writer(p) as f:
        f.write("new, half")
        raise RuntimeError
    assert p.read_text() == "old\n" and [q.name for q in tmp_path.iterdir()] == ["t.csv"]
    with atomic_writer(p) as f:
        f.write("new\r\n")
    assert p.read_bytes() == b"new\r\n"
    with pytest.raises(InputError, match="it is a folder"), atomic_writer(tmp_path):
        pass


def test_the_rig_state_changes_only_when_checks_in_a_row_agree():
    states = [OK, OK, OK, SUSPECT, OK, "", UNKNOWN, SUSPECT, SUSPECT, None, SUSPECT, OK, OK, OK]
    timeline = HealthTimeline(confirm=3)
    seen = [timeline.update(i, i / 10, s).value for i, s in enumerate(states)]
    assert seen[:3] == [UNKNOWN, UNKNOWN, OK]  # the first state the rig settles in is not a change
    assert seen[3:10] == [OK] * 7 and seen[10] == SUSPECT  # one suspect check is not enough; unknown ones are skipped
    assert seen[-1] == OK
    changes = timeline.changes
    assert [(c.frame, c.confirmed_frame, c.before, c.after) for c in changes] == [
        (7, 10, HealthState.OK, HealthState.SUSPECT), (11, 13, HealthState.SUSPECT, HealthState.OK)]
    assert changes[0].time_s == pytest.approx(0.7) and "frame 7" in changes[0].summary
    assert "confirmed at frame 10" in changes[0].summary and "moved" in changes[0].summary
    assert health_changes(range(len(states)), np.arange(len(states)) / 10, states, confirm=1)[0].frame == 3
    with pytest.raises(InputError, match="expected ok, calibration-suspect or unknown, got 'bad'"):
        HealthTimeline().update(0, 0.0, "bad")
    with pytest.raises(InputError, match="confirm"):
        HealthTimeline(confirm=0)


def test_the_timeline_page_of_a_table_without_checks(tmp_path):
    columns = frames_columns("depth", n_sectors=1)
    rows = [dict.fromkeys(columns, "") | {"frame": str(i), "time_s": str(i / 10), "status": "ok" if i != 2 else "failed",
                                        "reason": "" if i != 2 else "the <file> is gone", "measured_fraction": "0.5",
                                        "nearest_m": str(2.0 + i), "nearest_sigma_m": "0.1"} for i in range(4)]
    write_frames_table(tmp_path / "frames.csv", columns, rows)
    page = timeline_report(tmp_path / "frames.csv")
    assert "No pair was checked for the rig&#x27;s health." in page and "the &lt;file&gt; is gone" in page
    assert "Failed pairs" in page and "data:image/png" in page
    write_frames_table(tmp_path / "frames.csv", columns, [])
    with pytest.raises(InputError, match="no rows"):
        timeline_report(tmp_path / "frames.csv")
