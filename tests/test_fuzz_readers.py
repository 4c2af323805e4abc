"""Every reader the project has, fed mutated files: a result or one short line of the project's own
errors, never a traceback (property-based, with Hypothesis).

Each reader starts from a valid file the project writes (or, for the data sets' formats, one as the
data sets ship it) and gets mutants of it: cut short, bytes flipped, pieces spliced in, numbers
replaced by evil ones (1e308, -0, nan, a count of a billion), brackets nested thousands deep. The
runs are reproducible (``derandomize=True``, no example database) and small (``MUTANTS`` a
reader), so a commit that passed passes again and the suite stays quick.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from epipolar.core.camera import ImageSize
from epipolar.core.errors import EpipolarError

#: Mutants per reader (a few hundred readings in all; each takes milliseconds).
MUTANTS = 60

#: Longest error message allowed: one line a user reads.
MAX_MESSAGE = 1000

EVIL = ["1e308", "-1e308", "1e-320", "-0", "-0.0", "nan", "NaN", "inf", "-inf", ".inf", "1e300", "0", "-1",
        "999999999", "4294967296", "9223372036854775808", "1" * 400, "0x1F", "1_000", "true", "null", "[]", "{}", '""']
NESTING = ["[" * 3000, "{\"a\": " * 1500, "- " * 2000, "[[[[[[[[[[" * 200 + "1" + "]]]]]]]]]]" * 200]
_NUMBER = re.compile(rb"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")


@st.composite
def mutants(draw, seed: bytes) -> bytes:
    """``seed`` changed by one to three of: a cut, flipped bytes, a splice, an evil number, deep nesting."""
    data = bytearray(seed)
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["cut", "flip", "splice", "number", "number", "nest", "repeat"]))
        if op == "cut" and data:
            data = data[: draw(st.integers(0, len(data) - 1))]
        elif op == "flip" and data:
            for _ in range(draw(st.integers(1, 8))):
                data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
        elif op == "splice" and data:
            a = draw(st.integers(0, len(data)))
            b = draw(st.integers(0, len(data)))
            piece = bytes(data[min(a, b):max(a, b)])[:4096]
            at = draw(st.integers(0, len(data)))
            data[at:at] = piece
        elif op == "number":
            found = list(_NUMBER.finditer(bytes(data)))
            if found:
                m = found[draw(st.integers(0, len(found) - 1))]
                data[m.start():m.end()] = draw(st.sampled_from(EVIL)).encode()
        elif op == "nest":
            at = draw(st.integers(0, len(data)))
            data[at:at] = draw(st.sampled_from(NESTING)).encode()
        elif op == "repeat" and data:
            lines = bytes(data).split(b"\n")
            k = draw(st.integers(0, len(lines) - 1))
            lines[k:k] = [lines[k]] * draw(st.integers(1, 50))
            data = bytearray(b"\n".join(lines))
    return bytes(data)


@dataclass(frozen=True)
class Reader:
    """A reader, the name its file needs, and a function that writes a valid seed into a folder."""

    name: str
    filename: str
    seed: Callable[[Path], None]
    read: Callable[[Path], object]


# --- seeds: valid files, as the project writes them -------------------------------------------------
def _array_calibration():
    from epipolar.calibration.array import calibrate_array
    from epipolar.calibration.array_types import ArrayOptions
    from epipolar.calibration.types import CalibrationOptions
    from epipolar.synth.array_sets import array_detections, bar_array, render_array_set
    from epipolar.targets.board import parse_board

    board = parse_board("chessboard:9x6:25mm")
    world = render_array_set(bar_array(image_size=ImageSize(320, 240)), board, None, n_frames=6, seed=5)
    dets = array_detections(world, noise_px=0.1, rng=np.random.default_rng(5))
    return calibrate_array(dets, board, options=ArrayOptions(mono=CalibrationOptions(holdout_folds=2),
                                                             jackknife_groups=0))


_CACHE: dict[str, object] = {}


def _array():
    if "array" not in _CACHE:
        _CACHE["array"] = _array_calibration()
    return _CACHE["array"]


def _rig():
    from epipolar.synth.cameras import demo_rig

    return demo_rig(image_size=ImageSize(320, 240))


def _target():
    from epipolar.targets.points3d import PointTarget

    pts = np.array([[0, 0, 0], [100, 0, 0], [0, 100, 0], [0, 0, 100], [100, 100, 0], [100, 0, 100], [0, 100, 100],
                    [100, 100, 100]], dtype=float) * 1e-3
    return PointTarget(np.arange(8), pts, "cube.csv", None, "mm")


def _seed_camera(folder: Path) -> None:
    from epipolar.io.camera_file import save_camera

    save_camera(folder / "camera.json", _array().cameras[0].calibration)


def _seed_rig(folder: Path) -> None:
    from epipolar.io.rig_file import save_rig
    from epipolar.stereo.rectification import rectify_calibrated

    rig = _rig()
    save_rig(folder / "rig.json", rig, rectification=rectify_calibrated(rig))


def _seed_array(folder: Path) -> None:
    from epipolar.io.array_file import save_array

    save_array(folder / "array.json", _array())


def _seed_points_csv(folder: Path) -> None:
    (folder / "cube.csv").write_text("# units: mm\n# dictionary: DICT_4X4_50\nid,x,y,z\n" + "".join(
        f"{i},{x:g},{y:g},{z:g}\n" for i, (x, y, z) in enumerate(1e3 * _target().points_m)))


def _seed_points_yaml(folder: Path) -> None:
    rows = "".join(f"  - [{i}, {x:g}, {y:g}, {z:g}]\n" for i, (x, y, z) in enumerate(1e3 * _target().points_m))
    (folder / "cube.yaml").write_text(f"units: mm\ndictionary: DICT_4X4_50\npoints:\n{rows}  - {{id: 9, x: 5, y: 5, "
                                      "z: 5}\n")


def _seed_pixels(folder: Path) -> None:
    (folder / "pixels.csv").write_text("image,id,x,y\n" + "".join(
        f"shot{k}.png,{i},{100 + 20 * i + k:.3f},{80 + 15 * i:.3f}\n" for k in range(2) for i in range(8)))


def _seed_distances(folder: Path) -> None:
    from epipolar.core.clock import utc_ms
    from epipolar.depth.sectors import SectorDistance
    from epipolar.io.distances import DistancesReport, Status, write_distances

    sectors = tuple(SectorDistance(i, -30.0 + 10 * i, -20.0 + 10 * i, 2.0 + i, 0.05, 0.9) for i in range(6))
    write_distances(folder / "d.txt", DistancesReport(
        time=utc_ms(), cycle=3, rig="rig.json", status=Status.OK, detail="", health="ok", data_cycle=3,
        data_time=utc_ms(), cycle_ms=41.5, near_m=1.0, far_m=10.0, rows=(0.0, 1.0), percentile=5.0,
        sectors=sectors, data_recording_s=0.3))


def _seed_frames(folder: Path) -> None:
    from epipolar.io.frames_table import format_cell, frames_columns, write_frames_table

    columns = frames_columns("depth", n_sectors=2)
    rows = [{c: format_cell({"frame": k, "time_s": 0.1 * k, "status": "ok", "nearest_m": 2.5 + k,
                             "health_state": "ok"}.get(c)) for c in columns} for k in range(4)]
    write_frames_table(folder / "frames.csv", columns, rows)


def _seed_manifest(folder: Path) -> None:
    from epipolar.io.frames_table import write_manifest

    write_manifest(folder / "batch.json", {"job": "depth", "state": "complete", "confirm": 3, "threshold_px": 0.5,
                                           "time_from": "KITTI times.txt", "recording": {"pairs": 4}})


def _seed_opencv(folder: Path) -> None:
    from epipolar.io.opencv import export_opencv_yaml

    export_opencv_yaml(folder / "camera.yml", _rig().left)


def _seed_opencv_stereo(folder: Path) -> None:
    from epipolar.io.opencv import export_opencv_stereo

    export_opencv_stereo(folder / "stereo.yml", _rig())


def _seed_ros(folder: Path) -> None:
    from epipolar.io.ros import export_ros_yaml

    export_ros_yaml(folder / "left.yaml", _rig().left, camera_name="left")


def _seed_middlebury(folder: Path) -> None:  # as Middlebury 2014 ships it
    (folder / "calib.txt").write_text(
        "cam0=[1038.018 0 322.037; 0 1038.018 243.393; 0 0 1]\ncam1=[1038.018 0 375.308; 0 1038.018 243.393; 0 0 1]\n"
        "doffs=53.271\nbaseline=176.252\nwidth=718\nheight=496\nndisp=73\nisint=0\nvmin=8\nvmax=65\ndyavg=0\ndymax=0\n")


def _seed_kitti(folder: Path) -> None:  # as the KITTI odometry set ships it
    p = "7.188560e+02 0.000000e+00 6.071928e+02 {tx} 0.000000e+00 7.188560e+02 1.852157e+02 {ty} 0.000000e+00 " \
        "0.000000e+00 1.000000e+00 {tz}"
    (folder / "calib.txt").write_text("".join(
        f"P{k}: " + p.format(tx=tx, ty=ty, tz=tz) + "\n" for k, (tx, ty, tz) in enumerate(
            [("0.0", "0.0", "0.0"), ("-3.861448e+02", "0.0", "0.0"), ("4.538225e+01", "-1.130887e-01", "3.779761e-03"),
             ("-3.372877e+02", "2.369057e+00", "4.915215e-03")])))


def _seed_pfm(folder: Path) -> None:
    from epipolar.io.depth_files import write_pfm

    d = np.linspace(1, 60, 12 * 9, dtype=np.float32).reshape(9, 12)
    d[2, 3] = np.nan
    write_pfm(folder / "disp.pfm", d)


def _seed_depth_png(folder: Path) -> None:
    from epipolar.io.depth_files import write_depth_png

    depth = np.linspace(0.5, 20, 12 * 9, dtype=np.float32).reshape(9, 12)
    depth[0, 0] = np.nan
    write_depth_png(folder / "depth.png", depth)


def _seed_ply(folder: Path) -> None:
    from epipolar.io.depth_files import write_ply

    pts = np.random.default_rng(1).uniform(-1, 5, (20, 3))
    write_ply(folder / "cloud.ply", pts, np.full((20, 3), 200, np.uint8))


def _seed_cache(folder: Path) -> None:
    from epipolar.detection.detect import DetectionCache
    from epipolar.detection.types import Detection, DetectionStatus, DetectOptions
    from epipolar.targets.board import parse_board

    board = parse_board("chessboard:9x6:25mm")
    cache = DetectionCache(folder / "camera.detections.jsonl", board, DetectOptions())
    corners = np.stack(np.meshgrid(np.arange(9) * 20.0 + 10, np.arange(6) * 20.0 + 10), -1).reshape(-1, 2)
    for k in range(2):
        image = folder / f"img{k}.png"
        image.write_bytes(b"x")
        cache.put(str(image), Detection(name=str(image), status=DetectionStatus.FOUND, image_size=ImageSize(320, 240),
                                        corners_px=corners + k, ids=np.arange(54)))


def _seed_session(folder: Path) -> None:
    from epipolar.calibration.capture_rules import ViewFeatures
    from epipolar.calibration.session import Session
    from epipolar.targets.board import parse_board

    session = Session.create(folder / "session", parse_board("chessboard:9x6:25mm"), ["cam"])
    for k in range(2):
        session.add({"cam": np.full((24, 32), 100 + k, np.uint8)}, frame=k, time_s=0.5 * k, reason="new view",
                    features=[ViewFeatures(0.5, 0.5, 0.3, 0.1, (1, 2))])


def _seed_board(folder: Path) -> None:
    (folder / "board.yaml").write_text("type: charuco\ncols: 5\nrows: 7\nsquare: 40mm\nmarker: 30mm\n"
                                       "dictionary: DICT_5X5_100\n")


def _seed_track(folder: Path) -> None:
    from epipolar.io.tracks import TrackCsvWriter
    from epipolar.tracking.tracker import TrackPoint, TrackState

    with TrackCsvWriter(folder / "track.csv") as writer:
        for k in range(3):
            writer.write(TrackPoint(frame=k, time_s=0.05 * k, state=TrackState.TRACKED, position_m=np.array([0.1, 0.2, 2.0 + k]),
                                    sigma_m=0.01))


def _seed_list(folder: Path) -> None:
    (folder / "drives.txt").write_text('# drives\nd1/left d1/right\n"drive 2/l.mp4" "drive 2/r.mp4"\nsbs.mp4\n')


def _seed_times(folder: Path) -> None:
    (folder / "image_2").mkdir()
    for k in range(3):
        (folder / "image_2" / f"{k:06d}.png").write_bytes(b"x")
    (folder / "times.txt").write_text("0.000000e+00\n1.036117e-01\n2.073529e-01\n")


def _seed_mask(folder: Path) -> None:
    cv2.imwrite(str(folder / "mask0nocc.png"), np.where(np.arange(96).reshape(8, 12) % 3, 255, 0).astype(np.uint8))


def _reader(name, filename, seed, read) -> Reader:
    return Reader(name, filename, seed, read)


def _readers() -> list[Reader]:
    from epipolar.calibration.session import Session
    from epipolar.detection.detect import DetectionCache
    from epipolar.detection.types import DetectOptions
    from epipolar.io.array_file import load_array
    from epipolar.io.camera_file import open_camera_file
    from epipolar.io.depth_files import read_depth_png, read_pfm, read_ply
    from epipolar.io.distances import read_distances
    from epipolar.io.frames_table import read_frames_table, read_manifest
    from epipolar.io.kitti import import_kitti
    from epipolar.io.measured_pixels import load_measured_pixels
    from epipolar.io.middlebury import import_middlebury, read_mask
    from epipolar.io.opencv import import_opencv_stereo, import_opencv_yaml
    from epipolar.io.rig_file import open_rig
    from epipolar.io.ros import import_ros_yaml
    from epipolar.io.tracks import read_track_csv
    from epipolar.sources.recording import read_recording_list
    from epipolar.sources.times import file_pair_times
    from epipolar.targets.board import load_board_file, parse_board
    from epipolar.targets.points3d import load_points3d

    board = parse_board("chessboard:9x6:25mm")
    return [
        _reader("camera file", "camera.json", _seed_camera, open_camera_file),
        _reader("rig file", "rig.json", _seed_rig, open_rig),
        _reader("array file", "array.json", _seed_array, load_array),
        _reader("points3d CSV", "cube.csv", _seed_points_csv, load_points3d),
        _reader("points3d YAML", "cube.yaml", _seed_points_yaml, load_points3d),
        _reader("measured pixels", "pixels.csv", _seed_pixels,
                lambda p: load_measured_pixels(p, _target(), image_size=ImageSize(640, 480))),
        _reader("distances file", "d.txt", _seed_distances, read_distances),
        _reader("frames table", "frames.csv", _seed_frames, lambda p: list(read_frames_table(p))),
        _reader("batch manifest", "batch.json", _seed_manifest, read_manifest),
        _reader("OpenCV YAML", "camera.yml", _seed_opencv, import_opencv_yaml),
        _reader("OpenCV stereo YAML", "stereo.yml", _seed_opencv_stereo, import_opencv_stereo),
        _reader("ROS camera YAML", "left.yaml", _seed_ros, import_ros_yaml),
        _reader("Middlebury calib.txt", "calib.txt", _seed_middlebury, import_middlebury),
        _reader("KITTI calib.txt", "calib.txt", _seed_kitti, lambda p: import_kitti(p, image_size=ImageSize(1241, 376))),
        _reader("PFM", "disp.pfm", _seed_pfm, read_pfm),
        _reader("depth PNG", "depth.png", _seed_depth_png, read_depth_png),
        _reader("Middlebury mask", "mask0nocc.png", _seed_mask, read_mask),
        _reader("PLY cloud", "cloud.ply", _seed_ply, read_ply),
        _reader("detection cache", "camera.detections.jsonl", _seed_cache,
                lambda p: DetectionCache(p, board, DetectOptions())),
        _reader("capture manifest", "session/manifest.json", _seed_session, lambda p: Session.open(p.parent, adopt=False)),
        _reader("board file", "board.yaml", _seed_board, load_board_file),
        _reader("track CSV", "track.csv", _seed_track, read_track_csv),
        _reader("recording list", "drives.txt", _seed_list, read_recording_list),
        _reader("KITTI times.txt", "times.txt", _seed_times,
                lambda p: file_pair_times(sorted((p.parent / "image_2").iterdir()))),
    ]


READERS = _readers()


@pytest.fixture(scope="module")
def seeds(tmp_path_factory) -> dict[str, tuple[Path, bytes]]:
    """Each reader's folder and the valid seed file's bytes (read back once, so a seed is known good)."""
    out = {}
    for reader in READERS:
        folder = tmp_path_factory.mktemp(re.sub(r"\W+", "_", reader.name))
        reader.seed(folder)
        path = folder / reader.filename
        reader.read(path)  # the seed itself reads
        out[reader.name] = (path, path.read_bytes())
    return out


@pytest.mark.parametrize("reader", READERS, ids=[r.name for r in READERS])
@settings(max_examples=MUTANTS, derandomize=True, database=None, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=st.data())
def test_a_mutated_file_gives_a_result_or_one_short_line(reader, seeds, data):
    path, seed = seeds[reader.name]
    mutant = data.draw(mutants(seed), label="mutant")
    path.write_bytes(mutant)
    try:
        reader.read(path)
    except EpipolarError as exc:
        message = str(exc)
        assert message and "\n" not in message.strip(), message[:300]
        assert len(message) <= MAX_MESSAGE, message[:300]
    finally:
        path.write_bytes(seed)


def _sub(pattern: str, repl: str, count: int = 1) -> Callable[[str], str]:
    return lambda text: re.sub(pattern, repl, text, count=count, flags=re.S)


# What the mutants found, each as a fixed example: it ended in a traceback (or a warning, an error in the
# tests) or a message of kilobytes, and is now one short line of the project's errors.
FOUND = [
    ("camera file", _sub(r'"rms_px": [^,]+', '"rms_px": ' + "9" * 400), "expected a number"),  # OverflowError
    ("camera file", _sub(r'("ids": \[)\d+', r"\g<1>4294967296"), "must be at most 2147483647"),  # int32
    ("camera file", _sub(r'("corners_px": \[\s*\[)[-\d.e]+', r"\g<1>1e300"), r"beyond ±1e\+07"),  # overflow
    ("camera file", _sub(r'("t": \[)[-\d.e]+', r"\g<1>1e300"), r"beyond ±1e\+06"),
    ("camera file", _sub(r'("R": \[\s*\[)[-\d.e]+', r"\g<1>1e300"), r"beyond ±2"),  # R @ R.T overflowed
    ("rig file", _sub(r'("t": \[)[-\d.e]+', r"\g<1>1e300"), r"beyond ±1e\+06"),
    ("rig file", _sub(r'("E": \[\s*\[)[-\d.e]+', r"\g<1>1e308"), "E"),  # the norm of E overflowed
    ("rig file", _sub(r'("P2": \[\s*\[)[-\d.e]+', r"\g<1>0"), "has a focal length of 0 px"),  # divide by zero
    ("rig file", _sub(r'"disparity_range_px": null', '"disparity_range_px": [0, 1e300]'), None),
    ("points3d YAML", _sub(r"- \[1, ", "- [" + "1" * 400 + ", "), "not a number"),  # OverflowError
    ("batch manifest", lambda t: "[" * 100_000, "nested too deeply"),  # RecursionError
    ("capture manifest", _sub(r'"x": 0.5', '"x": ' + "9" * 400), r"views\[0\] is not a kept view"),
    ("PLY cloud", _sub(rb"property float y".decode(), "property float x"), "property 'x' is given twice"),
    ("OpenCV stereo YAML", _sub(r"(T: !!opencv-matrix.*?data: \[ )[-\d.e]+", r"\g<1>1e300"), r"beyond 1e\+09"),
    ("distances file", _sub(r"\n0 (\S+)", "\n0 \\g<1>" + "[" * 5000), "not a number"),  # a message of 5 kB
]


@pytest.mark.parametrize(("reader_name", "change", "needle"), FOUND, ids=[f"{r}-{k}" for k, (r, _, _) in enumerate(FOUND)])
def test_what_the_mutants_found(reader_name, change, needle, seeds):
    reader = next(r for r in READERS if r.name == reader_name)
    path, seed = seeds[reader_name]
    changed = change(seed.decode("latin-1")).encode("latin-1")
    assert changed != seed or needle is None
    path.write_bytes(changed)
    try:
        if needle is None:
            with pytest.raises(EpipolarError):
                reader.read(path)
        else:
            with pytest.raises(EpipolarError, match=needle) as info:
                reader.read(path)
            assert "\n" not in str(info.value) and len(str(info.value)) <= 600
    finally:
        path.write_bytes(seed)


def test_a_cache_line_nested_thousands_deep_is_redone_not_a_traceback(seeds):
    from epipolar.detection.detect import DetectionCache
    from epipolar.detection.types import DetectOptions
    from epipolar.targets.board import parse_board

    path, seed = seeds["detection cache"]
    path.write_bytes(b"[" * 100_000 + b"\n" + seed)
    try:
        assert len(DetectionCache(path, parse_board("chessboard:9x6:25mm"), DetectOptions())) == 2
    finally:
        path.write_bytes(seed)


def test_every_error_is_one_short_line():
    from epipolar.core.errors import MAX_MESSAGE, InputError

    long = InputError("file 'x': field 'a': " + "[" * 5000 + " ; give a file epipolar wrote")
    assert len(str(long)) <= MAX_MESSAGE and str(long).startswith("file 'x': field 'a': [[[")
    assert str(long).endswith("; give a file epipolar wrote") and " … " in str(long)
    assert str(InputError("two\nlines")) == "two lines"


def test_a_rotation_of_huge_entries_is_no_rotation():
    from epipolar.core.geometry import is_rotation

    assert is_rotation(np.eye(3)) and not is_rotation(np.eye(3) * 1e300) and not is_rotation(np.full((3, 3), np.nan))
    assert not is_rotation(-np.eye(3)) and not is_rotation(np.eye(2))
