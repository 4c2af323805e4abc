"""What epipolar refuses (issue 16): nothing a user owns is overwritten, small hostile files are refused
small, absurd values are refused with their field named, and the CLI's conventions hold.

Every test here failed before the change it covers: an output that was an input was written over,
a link was replaced by a file, a YAML alias expanded to gigabytes, and so on.
"""

from __future__ import annotations

import json
import logging
import os
import socket
import subprocess
import sys
from pathlib import Path

import click
import cv2
import numpy as np
import pytest

from epipolar.calibration.session import Session
from epipolar.cli import cli, main
from epipolar.core.camera import CameraModel, ImageSize, LensModel
from epipolar.core.documents import MAX_DEPTH, parse_json, parse_yaml
from epipolar.core.errors import FileFormatError, InputError
from epipolar.core.files import atomic_write_bytes, atomic_write_text, check_outputs, read_text_file
from epipolar.io.camera_file import camera_to_dict, load_camera, save_camera
from epipolar.io.middlebury import import_middlebury
from epipolar.io.rig_file import load_rig, save_rig
from epipolar.io.ros import export_ros_yaml, import_ros_yaml
from epipolar.stereo.rectification import rectify_calibrated
from epipolar.stereo.rectifier import Rectifier
from epipolar.stereo.undistort import Undistorter
from epipolar.synth.cameras import demo_camera, demo_rig
from epipolar.targets.board import parse_board

SIZE = ImageSize(320, 240)
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def photos(tmp_path) -> Path:
    """Three small images in a folder (what they show does not matter: every refusal comes first)."""
    folder = tmp_path / "photos"
    folder.mkdir()
    rng = np.random.default_rng(1)
    for i in (1, 2, 3):
        cv2.imwrite(str(folder / f"left{i:02d}.png"), rng.integers(0, 255, (240, 320), dtype=np.uint8))
    return folder


def _bytes(path: Path) -> bytes:
    return path.read_bytes()


# =========================================================================================
# 1-3. Data loss: an output that is an input, links, devices
# =========================================================================================
def test_calibrate_refuses_to_write_over_an_input_photo(photos, capsys):
    before = _bytes(photos / "left01.png")
    code = main(["calibrate", "--board", "chessboard:9x6:25mm", "-o", str(photos / "left01.png"), str(photos)])
    err = capsys.readouterr().err
    assert code == 1 and _bytes(photos / "left01.png") == before
    assert "is one of this command's inputs" in err and err.count("\n") == 1 and "Traceback" not in err
    assert not (photos / "left01.detections.jsonl").exists()  # refused before any work


def test_an_output_hard_linked_to_an_input_is_refused(photos, capsys):
    link = photos.parent / "camera.json"
    os.link(photos / "left02.png", link)
    code = main(["calibrate", "--board", "chessboard:9x6:25mm", "-o", str(link), str(photos)])
    assert code == 1 and "is the same file" in capsys.readouterr().err
    with pytest.raises(InputError, match="is one of this command's inputs"):
        check_outputs([link], inputs=[photos / "left02.png"])


def test_run_refuses_to_write_the_distances_over_the_rig_file(photos, tmp_path, capsys):
    rig_path = save_rig(tmp_path / "rig.json", demo_rig(image_size=SIZE))
    before = _bytes(rig_path)
    code = main(["run", "--rig", str(rig_path), str(photos), str(photos), "-o", str(rig_path), "--once"])
    assert code == 1 and _bytes(rig_path) == before
    assert "is one of this command's inputs" in capsys.readouterr().err


def test_two_outputs_on_one_path_are_refused(photos, tmp_path, capsys):
    out = tmp_path / "camera.json"
    code = main(["calibrate", "--board", "chessboard:9x6:25mm", "-o", str(out), "--report", str(out), str(photos)])
    assert code == 1 and "are the same path given twice" in capsys.readouterr().err


def test_a_link_and_its_target_as_two_outputs_are_named_as_such(tmp_path):
    """The message said "is given twice (also as ...)" of two different names: now it says how they are one file."""
    target = tmp_path / "camera.json"
    target.write_text("{}")
    link = tmp_path / "report.html"
    link.symlink_to(target)
    with pytest.raises(InputError, match=rf"outputs '{link}' and '{target}' are one file \('{link}' is a link to "
                                         rf"'{target}'\)"):
        check_outputs([link, target])
    os.link(target, tmp_path / "hard.json")  # a hard link was not caught at all
    with pytest.raises(InputError, match="are one file \\(hard links: two names of the same file\\)"):
        check_outputs([target, tmp_path / "hard.json"])


def test_two_calibrations_onto_one_output_do_not_interleave(photos, tmp_path, capsys):
    """Two `calibrate` runs onto one output appended to one detection cache and replaced one file in turn;
    now the second is refused at once, in one line naming the first; a lock never outlives its process."""
    import subprocess
    import sys

    from epipolar.core.files import output_lock

    out = tmp_path / "camera.json"
    with output_lock(out) as lock:
        assert lock == tmp_path / "camera.json.lock" and lock.read_text() == f"{os.getpid()}\n"
        code = main(["calibrate", "--board", "chessboard:9x6:25mm", "-o", str(out), str(photos)])
        err = capsys.readouterr().err
        assert code == 1 and err.count("\n") == 1
        assert f"is being written by another epipolar run (process {os.getpid()}" in err
        assert not (tmp_path / "camera.detections.jsonl").exists()
        with pytest.raises(InputError, match="another epipolar run"):  # a link to it shares its lock
            (tmp_path / "link.json").symlink_to(out)
            with output_lock(tmp_path / "link.json"):
                pass
    assert not lock.exists()  # removed when the run ends
    # a run killed while it holds the lock leaves the file, but not the lock: the next run takes over
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from epipolar.core.files import output_lock\n"
                               f"with output_lock({str(out)!r}):\n    print('held', flush=True); time.sleep(60)"],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout is not None and holder.stdout.readline() == "held\n"
        with pytest.raises(InputError, match=f"process {holder.pid}"), output_lock(out):
            pass
    finally:
        holder.kill()
        holder.wait()
        holder.stdout.close()
    assert (tmp_path / "camera.json.lock").exists()
    with output_lock(out) as again:
        assert again.read_text() == f"{os.getpid()}\n"
    assert not again.exists()
    assert main(["calibrate", "--board", "chessboard:9x6:25mm", "-o", "-", str(photos), "-q"]) == 1  # no lock for -
    assert "another epipolar run" not in capsys.readouterr().err


def test_writes_go_through_a_link_and_the_link_stays(tmp_path):
    target = tmp_path / "real" / "camera.json"
    target.parent.mkdir()
    target.write_text("old")
    link = tmp_path / "camera.json"
    link.symlink_to(target)
    atomic_write_text(link, "new")
    assert link.is_symlink() and target.read_text() == "new"
    assert not list(target.parent.glob(".*.tmp")) and not list(tmp_path.glob(".*.tmp"))


def test_cli_output_through_a_link_keeps_the_link(tmp_path, capsys):
    camera = save_camera(tmp_path / "camera.json", demo_camera(image_size=SIZE))
    target = tmp_path / "target.yaml"
    target.write_text("old")
    link = tmp_path / "camera.yaml"
    link.symlink_to(target)
    assert main(["export-camera", str(camera), "--format", "opencv", "-o", str(link)]) == 0
    assert link.is_symlink() and "camera_matrix" in target.read_text()


def _device(tmp_path) -> Path:
    """A character device like /dev/full (1, 7), made in tmp_path: a test that fails must not replace a real one."""
    import stat

    path = tmp_path / "full"
    try:
        os.mknod(path, stat.S_IFCHR | 0o666, os.makedev(1, 7))
    except (PermissionError, AttributeError, OSError):
        pytest.skip("cannot make a device node here (needs root)")
    return path


@pytest.mark.parametrize("kind", ["device", "folder", "fifo"])
def test_a_target_that_is_not_a_regular_file_is_refused(tmp_path, kind):
    if kind == "device":
        path = _device(tmp_path)
        what = "character device"
    elif kind == "folder":
        path = tmp_path / "folder"
        path.mkdir()
        what = "folder"
    else:
        path = tmp_path / "fifo"
        os.mkfifo(path)
        what = r"FIFO \(named pipe\)"
    with pytest.raises(InputError, match=f"it is a {what}, not a regular file"):
        atomic_write_bytes(path, b"x")
    with pytest.raises(InputError, match=f"is a {what}, not a regular file"):
        check_outputs([path])
    assert not path.is_file()  # the device, folder or FIFO is still what it was


def test_cli_refuses_a_device_like_dev_full_before_any_work(photos, tmp_path, capsys):
    device = _device(tmp_path)
    code = main(["calibrate", "--board", "chessboard:9x6:25mm", "-o", str(device), str(photos)])
    assert code == 1 and f"'{device}' is a character device" in capsys.readouterr().err
    assert device.is_char_device()


def test_output_folders_that_are_files_and_image_outputs_over_inputs(photos, tmp_path, capsys):
    camera = save_camera(tmp_path / "camera.json", demo_camera(image_size=SIZE))
    # undistort into the photos' own folder would write each photo over itself
    before = _bytes(photos / "left01.png")
    assert main(["undistort", "--camera", str(camera), str(photos), "-o", str(photos)]) == 1
    assert "is one of this command's inputs" in capsys.readouterr().err and _bytes(photos / "left01.png") == before
    with pytest.raises(InputError, match="output folder .* is a file, not a folder"):
        check_outputs(folders=[camera])


def test_a_board_file_is_an_input_too(tmp_path, capsys):
    board = tmp_path / "board.yaml"
    board.write_text("type: chessboard\ncols: 9\nrows: 6\nsquare: 25mm\n")
    assert main(["board", str(board), "-o", str(board)]) == 1
    assert "is one of this command's inputs" in capsys.readouterr().err and "type: chessboard" in board.read_text()


# =========================================================================================
# 4. A capture that cannot start leaves nothing behind
# =========================================================================================
def _capture(tmp_path, *extra) -> int:
    return main(["capture", "--board", "chessboard:9x6:25mm", str(tmp_path / "frames"), "-o",
                 str(tmp_path / "session"), "--ui", *extra])


@pytest.fixture
def frames(tmp_path) -> Path:
    folder = tmp_path / "frames"
    folder.mkdir()
    cv2.imwrite(str(folder / "f000.png"), np.zeros((240, 320), np.uint8))
    return folder


def test_capture_refused_for_a_port_in_use_leaves_no_session(tmp_path, frames, capsys):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen(1)
        port = busy.getsockname()[1]
        assert _capture(tmp_path, "--port", str(port)) == 1
    err = capsys.readouterr().err
    assert f"port {port} on 127.0.0.1 is in use" in err and not (tmp_path / "session").exists()
    # the next start is not told to resume a session that never began
    assert _capture(tmp_path, "--host", "0.0.0.0") == 1
    err = capsys.readouterr().err
    assert "not a loopback address" in err and "--resume" not in err and not (tmp_path / "session").exists()


def test_capture_without_its_camera_leaves_no_session(tmp_path, capsys):
    code = main(["capture", "--board", "chessboard:9x6:25mm", str(tmp_path / "missing.mp4"), "-o", str(tmp_path / "session")])
    assert code == 1 and not (tmp_path / "session").exists()


def test_a_discarded_session_keeps_a_folder_it_did_not_make(tmp_path):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep")
    session = Session.create(tmp_path / "mine", parse_board("chessboard:9x6:25mm"), ["cam"])
    session.discard()
    assert (tmp_path / "mine" / "notes.txt").read_text() == "keep" and not (tmp_path / "mine" / "manifest.json").exists()
    fresh = Session.create(tmp_path / "a" / "b", parse_board("chessboard:9x6:25mm"), ["cam"])
    fresh.discard()
    assert not (tmp_path / "a").exists()


# =========================================================================================
# 8. Hostile YAML and JSON are refused small
# =========================================================================================
def _laughs(levels: int = 9) -> str:
    lines = ["a: &a [lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    for i in range(1, levels):
        name, prev = chr(ord("a") + i), chr(ord("a") + i - 1)
        lines.append(f"{name}: &{name} [{', '.join(['*' + prev] * 9)}]")
    return "\n".join(lines) + "\n"


def test_billion_laughs_board_file_is_refused_in_one_short_line(tmp_path, capsys):
    board = tmp_path / "board.yaml"
    board.write_text(_laughs() + "type: *i\ncols: 9\nrows: 6\nsquare: 25mm\n")
    with pytest.raises(FileFormatError, match=r"line 2: a YAML alias \(\*a\); epipolar reads files without anchors"):
        parse_board(str(board))
    assert main(["board", str(board), "-o", str(tmp_path / "b.pdf")]) == 2  # a bad --board is a usage error
    err = capsys.readouterr().err
    assert "YAML alias" in err and len(err) < 600


def test_billion_laughs_ros_camera_info_is_refused(tmp_path):
    good = tmp_path / "good.yaml"
    export_ros_yaml(good, demo_camera(image_size=SIZE))
    bad = tmp_path / "bad.yaml"
    bad.write_text(_laughs() + good.read_text().replace("camera_name: camera", "camera_name: *i"))
    with pytest.raises(FileFormatError, match="YAML alias") as info:
        import_ros_yaml(bad)
    assert len(str(info.value)) < 300


def test_yaml_repeated_keys_and_deep_nesting_are_refused():
    with pytest.raises(FileFormatError, match=r"line 2: the key 'image_width' is given twice"):
        parse_yaml("image_width: 640\nimage_width: 320\n", "f")
    with pytest.raises(FileFormatError, match=f"nested more than {MAX_DEPTH} levels deep"):
        parse_yaml("[" * (MAX_DEPTH + 1) + "]" * (MAX_DEPTH + 1), "f")
    assert parse_yaml("a: {b: [1, 2]}\nc: x\n", "f") == {"a": {"b": [1, 2]}, "c": "x"}  # the happy case


def test_ros_camera_info_with_a_repeated_key_is_refused(tmp_path):
    path = tmp_path / "cam.yaml"
    export_ros_yaml(path, demo_camera(image_size=SIZE))
    path.write_text(path.read_text() + "image_width: 1280\n")
    with pytest.raises(FileFormatError, match="the key 'image_width' is given twice"):
        import_ros_yaml(path)


def test_middlebury_calib_with_a_repeated_key_is_refused(tmp_path):
    text = ("cam0=[1038.018 0 322.037; 0 1038.018 243.393; 0 0 1]\ncam1=[1038.018 0 375.308; 0 1038.018 243.393; "
            "0 0 1]\ndoffs=53.271\nbaseline=176.252\nwidth=718\nheight=496\nndisp=73\n")
    path = tmp_path / "calib.txt"
    path.write_text(text)
    import_middlebury(path)  # the happy case
    path.write_text(text + "baseline=17.6\n")
    with pytest.raises(FileFormatError, match=r"line 8 gives 'baseline' again"):
        import_middlebury(path)


def test_a_long_value_in_a_file_never_floods_the_message(tmp_path):
    data = camera_to_dict(demo_camera(image_size=SIZE))
    data["model"] = "x" * 5_000_000
    path = tmp_path / "camera.json"
    path.write_text(json.dumps(data))
    with pytest.raises(FileFormatError, match="unknown lens model") as info:
        load_camera(path)
    assert len(str(info.value)) < 300


def test_files_larger_than_any_real_one_are_refused_unread(tmp_path):
    path = tmp_path / "board.yaml"
    path.write_bytes(b"#" * (2**20 + 1))
    with pytest.raises(InputError, match=r"larger than 1 MiB, which no such file is"):
        parse_board(str(path))
    with pytest.raises(InputError, match="larger than"):
        read_text_file("/dev/zero", "camera file", max_bytes=1000)


# =========================================================================================
# 9-11. Sizes, nesting, absurd values
# =========================================================================================
@pytest.mark.parametrize("size", [[1_000_000_000, 1_000_000_000], [40000, 30000]])
def test_an_image_size_no_camera_has_is_refused_when_read(tmp_path, size):
    data = camera_to_dict(demo_camera(image_size=SIZE))
    data["image_size"] = size
    path = tmp_path / "camera.json"
    path.write_text(json.dumps(data))
    with pytest.raises(FileFormatError, match=r"field 'image_size': the width \d+ px is outside 1\.\.32767 px"):
        load_camera(path)


def _counting_maps(monkeypatch) -> list:
    calls = []
    real = cv2.initUndistortRectifyMap

    def counted(*args, **kwargs):
        calls.append(args[-2])
        return real(*args, **kwargs)

    monkeypatch.setattr(cv2, "initUndistortRectifyMap", counted)
    return calls


def test_a_rig_of_another_size_allocates_no_maps_before_the_images_are_compared(monkeypatch):
    rig = demo_rig(image_size=ImageSize(20000, 20000))
    calls = _counting_maps(monkeypatch)
    rectifier = Rectifier.from_rig(rig, rectify_calibrated(rig))
    small = np.zeros((240, 320), np.uint8)
    with pytest.raises(InputError, match="left image is 320x240 but the rig's left camera is 20000x20000"):
        rectifier(small, small)
    assert calls == []  # 2.5 GB of maps were built before this was checked
    ok = Rectifier.from_rig(demo_rig(image_size=SIZE, baseline_m=0.1234))  # a rig no other test has cached
    left, _ = ok(small, small)
    assert left.shape == (240, 320) and len(calls) == 2  # the happy case builds them on first use


def test_undistort_allocates_no_maps_for_an_image_of_another_size(monkeypatch):
    calls = _counting_maps(monkeypatch)
    und = Undistorter(demo_camera(image_size=ImageSize(20000, 20000)))
    with pytest.raises(InputError, match="image is 320x240 but the camera was calibrated at 20000x20000"):
        und(np.zeros((240, 320), np.uint8))
    assert calls == []


def test_cli_depth_with_a_rig_of_another_size_says_so_in_one_line(tmp_path, monkeypatch, capsys):
    calls = _counting_maps(monkeypatch)
    rig_path = save_rig(tmp_path / "rig.json", demo_rig(image_size=ImageSize(20000, 15000)))  # not in the map cache
    for side in ("l", "r"):
        cv2.imwrite(str(tmp_path / f"{side}.png"), np.zeros((240, 320, 3), np.uint8))
    code = main(["depth", "--rig", str(rig_path), str(tmp_path / "l.png"), str(tmp_path / "r.png"), "-o",
                 str(tmp_path / "out"), "--range", "1m..10m"])
    err = capsys.readouterr().err
    assert code == 1 and "is 320x240 but the rig's left camera is 20000x15000" in err and calls == []


@pytest.mark.parametrize("loader, what", [(load_camera, "camera"), (load_rig, "rig")])
def test_deeply_nested_json_is_one_line_not_a_recursion_error(tmp_path, loader, what):
    path = tmp_path / f"{what}.json"
    path.write_text(f'{{"format": "epipolar.{what}/1", "x": ' + "[" * 200_000 + "]" * 200_000 + "}")
    with pytest.raises(FileFormatError, match="nested too deeply"):
        loader(path)
    with pytest.raises(FileFormatError, match=f"nested more than {MAX_DEPTH} levels deep"):
        parse_json("[" * 100 + "]" * 100, "f")


def test_a_read_only_detection_cache_is_one_line(photos, tmp_path, monkeypatch, capsys):
    import epipolar.detection.detect as detect

    def refuse(path, *args, **kwargs):
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setattr(detect, "open", refuse, raising=False)  # the cache's folder is read-only
    code = main(["calibrate", "--board", "chessboard:9x6:25mm", "-o", str(tmp_path / "camera.json"), str(photos),
                 "--workers", "1"])
    err = capsys.readouterr().err
    assert code == 1 and "cannot write the detection cache" in err and "--no-cache" in err and "Traceback" not in err


def test_a_folder_that_cannot_be_written_is_refused_before_any_work(tmp_path, monkeypatch):
    real = os.access
    monkeypatch.setattr(os, "access", lambda p, mode: False if str(p) == str(tmp_path) else real(p, mode))
    with pytest.raises(InputError, match="is not writable"):
        check_outputs([tmp_path / "camera.json"])


@pytest.mark.parametrize("name, value, message", [
    ("k1", 1e300, r"k1 = 1e\+300 is beyond ±10000"),
    ("k3", -2e4, r"k3 = -20000 is beyond ±10000"),
])
def test_an_absurd_distortion_coefficient_is_refused_with_its_name(tmp_path, name, value, message):
    camera = demo_camera(image_size=SIZE)
    data = camera_to_dict(camera)
    data["dist"][camera.model.dist_names.index(name)] = value
    path = tmp_path / "camera.json"
    path.write_text(json.dumps(data))
    with pytest.raises(FileFormatError, match=f"field 'dist': {message}"):
        load_camera(path)


@pytest.mark.parametrize("model", ["rational", "fisheye", "tilted"])
def test_real_lens_models_still_load(tmp_path, model):
    camera = demo_camera(model, image_size=SIZE)
    dist = camera.dist.copy()
    if model == "rational":  # a real rational fit of the OpenCV sample's left camera
        dist = np.array([-5.07, 18.78, 0.0011, -0.0001, -8.49, -4.81, 17.68, -4.83])
    back = load_camera(save_camera(tmp_path / "c.json", CameraModel(SIZE, LensModel(model), camera.K, dist)))
    np.testing.assert_allclose(back.dist, dist, rtol=0, atol=1e-12)


def test_an_absurd_focal_length_is_refused(tmp_path):
    data = camera_to_dict(demo_camera(image_size=SIZE))
    data["K"][0][0] = 3e302
    path = tmp_path / "camera.json"
    path.write_text(json.dumps(data))
    with pytest.raises(FileFormatError, match=r"field 'K': fx = 3e\+302 px is beyond"):
        load_camera(path)


# =========================================================================================
# 14. A capture manifest never reaches outside its session
# =========================================================================================
@pytest.mark.parametrize("where", ["../../outside.jpg", "/etc/passwd", "cam/../../x.png"])
def test_manifest_paths_outside_the_session_are_refused(tmp_path, where, capsys):
    session = Session.create(tmp_path / "s", parse_board("chessboard:9x6:25mm"), ["cam"])
    cv2.imwrite(str(tmp_path / "outside.jpg"), np.zeros((8, 8), np.uint8))
    m = session.manifest
    m["views"] = [{"index": 0, "files": {"cam": where}, "frame": 0, "time_s": 0.0, "reason": "", "features": []}]
    (tmp_path / "s" / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(FileFormatError, match="which is outside the session folder"):
        Session.open(tmp_path / "s")
    assert main(["calibrate", "--board", "chessboard:9x6:25mm", "-o", str(tmp_path / "c.json"),
                 str(tmp_path / "s")]) == 1
    assert "outside the session folder" in capsys.readouterr().err


def test_a_link_out_of_the_session_is_refused(tmp_path):
    session = Session.create(tmp_path / "s", parse_board("chessboard:9x6:25mm"), ["cam"])
    (tmp_path / "s" / "cam").mkdir()
    (tmp_path / "s" / "cam" / "view_0000.png").symlink_to("/etc/hostname")
    m = session.manifest
    m["views"] = [{"index": 0, "files": {"cam": "cam/view_0000.png"}, "frame": 0, "time_s": 0.0, "reason": "",
                   "features": []}]
    (tmp_path / "s" / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(FileFormatError, match="outside the session folder"):
        Session.open(tmp_path / "s")


# =========================================================================================
# 16-19. Messages and CLI conventions
# =========================================================================================
def test_no_message_tells_an_internal_story_or_starts_with_a_function_name():
    import ast
    import re

    src = ROOT / "src" / "epipolar"
    functions = set()
    for path in src.rglob("*.py"):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        functions |= {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef) and "_" in n.name}
    bad = []
    for path in src.rglob("*.py"):
        text = path.read_text(encoding="utf-8")
        for story in ("vehicle project", "MISSION.md", "../shared/"):
            if story in text and path.name != "_compat.py":
                bad.append(f"{path.name}: {story}")
        for m in re.finditer(r"raise \w+Error\(\s*f?\"([a-z_]+): ", text):
            if m.group(1) in functions:
                bad.append(f"{path.name}: {m.group(0)}")
    assert bad == []
    for doc in (ROOT / "docs").glob("*.md"):
        assert "MISSION.md" not in doc.read_text(encoding="utf-8"), doc


def test_export_errors_speak_of_the_files_not_of_functions(tmp_path, capsys):
    rig = save_rig(tmp_path / "rig.json", demo_rig(image_size=SIZE))
    assert main(["export-rig", str(rig), "--format", "kalibr", "-o", str(tmp_path / "c.yaml")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: Kalibr's radtan model") and "export_" not in err and "--fix-k3" in err


@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_dash_writes_one_text_file_to_standard_output(tmp_path, monkeypatch, capsys, suffix):
    monkeypatch.chdir(tmp_path)
    camera = save_camera(tmp_path / "camera.json", demo_camera(image_size=SIZE))
    if suffix == ".yaml":
        assert main(["export-camera", str(camera), "--format", "opencv", "-o", "-"]) == 0
        out = capsys.readouterr()
        assert out.out.startswith("%YAML:1.0") and "camera_matrix" in out.out and "wrote standard output" in out.err
    else:
        yaml_path = tmp_path / "c.yaml"
        export_ros_yaml(yaml_path, demo_camera(image_size=SIZE))
        assert main(["import-camera", str(yaml_path), "--format", "ros", "-o", "-"]) == 0
        assert json.loads(capsys.readouterr().out)["format"] == "epipolar.camera/1"
    assert not (tmp_path / "-").exists()


def test_dash_is_refused_where_the_output_is_not_one_text_file(tmp_path, capsys):
    camera = save_camera(tmp_path / "camera.json", demo_camera(image_size=SIZE))
    assert main(["undistort", "--camera", str(camera), str(tmp_path / "camera.json"), "-o", "-"]) == 2
    assert "'-' (standard output) cannot hold a folder of files" in capsys.readouterr().err


def test_verbose_before_or_after_the_command_and_no_third_party_debug(tmp_path, capsys):
    camera = save_camera(tmp_path / "camera.json", demo_camera(image_size=SIZE))
    try:
        for argv in (["-vv", "export-camera", str(camera), "--format", "ros", "-o", str(tmp_path / "a.yaml")],
                     ["export-camera", str(camera), "--format", "ros", "-o", str(tmp_path / "b.yaml"), "-vv"]):
            assert main(argv) == 0
            assert logging.getLogger("epipolar").getEffectiveLevel() == logging.DEBUG
            assert logging.getLogger("matplotlib").getEffectiveLevel() >= logging.WARNING
            assert logging.getLogger("PIL").getEffectiveLevel() >= logging.WARNING
    finally:
        logging.getLogger("epipolar").setLevel(logging.NOTSET)


def test_quiet_on_every_command_that_prints_progress():
    for name in ("calibrate", "calibrate-stereo", "capture", "demo", "pose", "render", "run", "track", "undistort"):
        opts = {o for p in cli.get_command(click.Context(cli), name).params for o in getattr(p, "opts", ())}
        assert "-q" in opts, name


def test_an_expanded_glob_is_several_files_or_a_quoting_hint(photos, tmp_path, capsys):
    files = [str(p) for p in sorted(photos.glob("left*.png"))]
    code = main(["calibrate-stereo", "--board", "chessboard:9x6:25mm", "-o", str(tmp_path / "rig.json"), "--left",
                 *files, "--right", *files, "--no-cache", "--workers", "1"])
    err = capsys.readouterr().err
    assert code == 1 and "unexpected extra argument" not in err  # all six files were taken; no board is found
    rig = save_rig(tmp_path / "r.json", demo_rig(image_size=SIZE))
    code = main(["run", "--rig", str(rig), "--left", *files, "--right", str(photos), "-o", str(tmp_path / "d.txt")])
    err = capsys.readouterr().err
    assert code == 2 and "the shell expanded a pattern; quote it, as in --left 'left*.jpg'" in err


def test_opencv_warnings_for_a_missing_camera_index_are_not_shown(tmp_path):
    done = subprocess.run([sys.executable, "-c", "import sys; from epipolar.cli import main; sys.exit(main())",
                           "capture", "--board", "chessboard:9x6:25mm", "7", "-o", str(tmp_path / "s")],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert done.returncode == 1 and "[ WARN" not in done.stderr
    assert done.stderr.strip().count("\n") == 0 and done.stderr.startswith("error: camera 7")
    assert not (tmp_path / "s").exists()


# =========================================================================================
# 22. The project stands on its own: the data sets are documented and found by one variable
# =========================================================================================
def test_docs_list_every_data_set_the_tests_and_benchmarks_use():
    import ast

    from conftest import DATA

    if not DATA.is_dir():
        pytest.skip(f"real data sets not present at {DATA} (set EPIPOLAR_DATA to their folder)")
    folders = {p.name for p in DATA.iterdir() if p.is_dir()}
    used = set()
    for path in [*(ROOT / "tests").glob("*.py"), *(ROOT / "bench").glob("*.py")]:
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value in folders:
                used.add(node.value)
    text = (ROOT / "docs" / "data.md").read_text(encoding="utf-8")
    assert used and not {name for name in used if f"| `{name}` |" not in text}


def test_tests_and_benchmarks_read_the_data_folder_from_one_variable(tmp_path):
    code = ("import sys; sys.path[:0] = ['tests', 'bench']; import conftest, common; "
            "print(conftest.DATA); print(common.DEFAULT_DATA); print(common.data_label(common.DEFAULT_DATA))")
    env = {**os.environ, "EPIPOLAR_DATA": str(tmp_path / "copy")}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=env, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    conf, bench, label = done.stdout.split("\n")[:3]
    assert conf == bench == str(tmp_path / "copy")
    assert not label.startswith("/")  # BENCHMARKS.md never prints this machine's absolute path
