"""Guided capture: which frames of a synthetic sweep video are kept and why, the session folder, bad input."""

from __future__ import annotations

import json
import socket

import cv2
import numpy as np
import pytest
from numpy.testing import assert_allclose

from epipolar.apps.capture_web import CaptureServer, check_port
from epipolar.calibration.capture import Capture, CaptureOptions, run_capture
from epipolar.calibration.capture_rules import KeepRule, Target, advice, view_features
from epipolar.calibration.session import Session
from epipolar.cli import main
from epipolar.core.camera import ImageSize
from epipolar.core.errors import FileFormatError, InputError
from epipolar.detection.detect import detect_board
from epipolar.io.camera_file import load_camera
from epipolar.sources.frames import Frame, Source, VideoSource, open_source
from epipolar.sources.live import single_reader
from epipolar.sources.stereo import StereoSource
from epipolar.synth.boards import random_board_poses, render_board
from epipolar.synth.cameras import demo_camera
from epipolar.synth.sweeps import render_sweep_video
from epipolar.targets.board import parse_board

BOARD = parse_board("chessboard:9x6:25mm")


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    cam = demo_camera(image_size=ImageSize(640, 480))
    return render_sweep_video(cam, BOARD, tmp_path_factory.mktemp("video") / "sweep.avi", n_stops=12, seed=0)


@pytest.fixture(scope="module")
def captured(sweep, tmp_path_factory):
    session = Session.create(tmp_path_factory.mktemp("s") / "session", BOARD, ["cam"])
    cap = Capture(session)
    with VideoSource(str(sweep.path)) as src:
        why = run_capture(cap, single_reader(src))
    return cap, why


def test_kept_frames_are_still_and_new(captured, sweep):
    cap, why = captured
    assert why == "end"
    kept = [o for o in cap.outcomes if o.kept]
    # one view per pause of the board: 12 stops, each kept once (the first still frame after a move)
    assert len(kept) == 12
    assert all(sweep.still[o.index] for o in kept), "only frames of a pause are kept"
    stops = {int(np.searchsorted(np.flatnonzero(~sweep.still), o.index)) for o in kept}
    assert len(stops) == 12, "one kept view per pause"
    for o in cap.outcomes:
        if not o.kept and o.code == "not-new":
            assert sweep.still[o.index] and "not new" in o.reason
    moving = [o for o in cap.outcomes if sweep.motion_px[o.index] > 5.0]
    assert moving and not any(o.kept for o in moving), "no frame of a fast move is kept"
    assert {o.code for o in moving} <= {"no-board", "partial", "blurred", "moving"}


def test_capture_covers_the_image_and_calibrates_near_truth(captured, sweep):
    cap, _ = captured
    st = cap.status()
    assert st.coverage.x == 1.0 and st.coverage.y == 1.0 and st.coverage.tilt >= 0.75 and st.coverage.image == 1.0
    calib = cap.calibrate_now()
    assert calib is not None and calib.verdict.value in ("good", "usable")
    true = sweep.camera
    # 12 views of 54 corners, 2 grey levels of noise: the focal lengths within 0.5 %, the centre within 5 px
    assert_allclose([calib.camera.fx, calib.camera.fy], [true.fx, true.fy], rtol=5e-3)
    assert_allclose([calib.camera.cx, calib.camera.cy], [true.cx, true.cy], atol=5.0)


def test_rule_refuses_moving_and_blurred_frames():
    cam = demo_camera(image_size=ImageSize(640, 480))
    from epipolar.synth.boards import random_board_poses

    pose = random_board_poses(cam, BOARD, 1, rng=np.random.default_rng(3))[0]
    img = render_board(cam, BOARD, pose)
    det = detect_board(img, BOARD)
    f = view_features(det, BOARD)
    assert f is not None and 0 <= f.x <= 1 and 0 <= f.y <= 1 and f.size > 0 and f.cells
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        s = Session.create(f"{tmp}/s", BOARD, ["cam"])
        cap = Capture(s, options=CaptureOptions(rule=KeepRule(max_edge_width_px=0.5)))
        first = cap.process({"cam": Frame(img, 0, "a", 0.0)})
        assert not first.kept and first.code == "blurred"
        shifted = np.roll(img, 6, axis=1)
        cap2 = Capture(Session.create(f"{tmp}/t", BOARD, ["cam"]))
        cap2.process({"cam": Frame(img, 0, "a", 0.0)})
        moved = cap2.process({"cam": Frame(shifted, 1, "b", 0.1)})
        assert moved.code == "moving" and "6.0 px per frame" in moved.reason
        still = cap2.process({"cam": Frame(shifted, 2, "c", 0.2)})
        assert still.kept and still.reason == "new: the first view"
        again = cap2.process({"cam": Frame(shifted, 3, "d", 0.3)})
        assert again.code == "not-new"
        cap2.request_keep()
        forced = cap2.process({"cam": Frame(shifted, 4, "e", 0.4)})
        assert forced.kept and forced.reason == "kept on request"


def test_session_manifest_round_trip_drop_and_resume(tmp_path):
    cam = demo_camera(image_size=ImageSize(320, 240))
    img = np.full((240, 320), 128, np.uint8)
    from epipolar.calibration.capture_rules import ViewFeatures

    s = Session.create(tmp_path / "s", BOARD, ["cam"], target=Target.parse("0.2px"))
    f = ViewFeatures(0.1, 0.2, 0.3, 0.4, (1, 2))
    for i in range(3):
        s.add({"cam": img}, frame=i, time_s=i / 10, reason="new", features=[f])
    s.drop_last()
    assert (tmp_path / "s" / "dropped" / "cam" / "view_0002.png").is_file()
    m = json.loads((tmp_path / "s" / "manifest.json").read_text())
    assert m["format"] == "epipolar-capture-session" and m["image_size"] == [320, 240]
    assert [v["index"] for v in m["views"]] == [0, 1] and m["dropped"][0]["index"] == 2
    back = Session.open(tmp_path / "s")
    assert [v.features[0] for v in back.views] == [f, f]
    assert [p.name for p in back.image_paths()] == ["view_0000.png", "view_0001.png"]
    # a kept image whose manifest entry was never written (crash between the two writes) is adopted
    from epipolar.synth.boards import random_board_poses

    pose = random_board_poses(cam, BOARD, 1, rng=np.random.default_rng(1))[0]
    import cv2

    cv2.imwrite(str(tmp_path / "s" / "cam" / "view_0007.png"), render_board(cam, BOARD, pose))
    again = Session.open(tmp_path / "s")
    assert [v.index for v in again.views] == [0, 1, 7] and again.views[-1].reason == "recovered after an interruption"
    with pytest.raises(InputError, match="already holds a capture session"):
        Session.create(tmp_path / "s", BOARD, ["cam"])
    with pytest.raises(InputError, match="different|differs"):
        again.add({"cam": np.zeros((10, 10), np.uint8)}, frame=0, time_s=0, reason="x", features=[f])


def test_session_open_bad(tmp_path):
    with pytest.raises(InputError, match="not a capture session"):
        Session.open(tmp_path)
    (tmp_path / "manifest.json").write_text('{"format": "other"}')
    with pytest.raises(FileFormatError, match="not an epipolar capture manifest"):
        Session.open(tmp_path)


def test_target_parse():
    assert Target.parse("0.2px").std_px == pytest.approx(0.2)
    t = Target.parse("1cm@2m")
    assert t.depth_error_m == pytest.approx(0.01) and t.range_m == pytest.approx(2.0)
    with pytest.raises(InputError, match="expected a pixel std"):
        Target.parse("fast")


def test_advice_words():
    from epipolar.calibration.capture_rules import ViewFeatures

    assert "middle" in advice([])
    assert advice([ViewFeatures(0.5, 0.5, 0.3, 0.0)]) == "move the board to the top-left, facing the camera"
    flat = [ViewFeatures(x, y, 0.3, 0.0) for x in (0.1, 0.5, 0.9) for y in (0.1, 0.5, 0.9)]
    assert advice(flat) == "move the board to the top-left, tilted"


def test_board_never_found_says_what_it_sees(tmp_path):
    cam = demo_camera(image_size=ImageSize(320, 240))
    other = parse_board("chessboard:7x5:25mm")
    from epipolar.synth.boards import random_board_poses

    pose = random_board_poses(cam, other, 1, rng=np.random.default_rng(2))[0]
    img = render_board(cam, other, pose)
    cap = Capture(Session.create(tmp_path / "s", BOARD, ["cam"]), options=CaptureOptions(never_found_s=1.0))
    for i in range(4):
        cap.process({"cam": Frame(img, i, f"f{i}", i * 0.5)})
    w = cap.status().warning
    assert w is not None and "no chessboard:9x6:25mm board found in 2 s" in w and "7x5" in w
    blank = Capture(Session.create(tmp_path / "t", BOARD, ["cam"]), options=CaptureOptions(never_found_s=1.0))
    for i in range(4):
        blank.process({"cam": Frame(np.full((240, 320), 90, np.uint8), i, f"f{i}", i * 0.5)})
    assert "the frames show nothing sharp" in blank.status().warning
    scene = Capture(Session.create(tmp_path / "u", BOARD, ["cam"]), options=CaptureOptions(never_found_s=1.0))
    texture = cv2.GaussianBlur(np.random.default_rng(4).integers(0, 255, (240, 320)).astype(np.uint8), (0, 0), 2.0)
    for i in range(4):
        scene.process({"cam": Frame(texture, i, f"f{i}", i * 0.5)})
    assert "the frames show nothing like a board" in scene.status().warning


def test_missing_camera_index_lists_the_ones_that_do():
    with pytest.raises(InputError, match=r"camera 57: no such device; the cameras that open are: "):
        open_source("57")
    with pytest.raises(InputError, match="no such video file"):
        open_source("/nonexistent/video.avi")


def test_stereo_sizes_must_agree(sweep, tmp_path):
    import cv2

    small = tmp_path / "small.avi"
    w = cv2.VideoWriter(str(small), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (320, 240), False)
    for _ in range(2):
        w.write(np.zeros((240, 320), np.uint8))
    w.release()
    st = StereoSource(VideoSource(str(sweep.path)), VideoSource(str(small)))
    with pytest.raises(InputError, match="different image sizes"):
        st.read_pair()
    st.close()


def test_port_in_use_suggests_another(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(InputError, match=rf"port {port} on 127.0.0.1 is in use.*try --port \d+"):
            check_port("127.0.0.1", port)
    cap = Capture(Session.create(tmp_path / "s", BOARD, ["cam"]))
    with pytest.raises(InputError, match="not a loopback address"):
        CaptureServer(cap, host="0.0.0.0", port=0)


def test_cli_capture_then_calibrate_session(sweep, tmp_path, capsys):
    out = tmp_path / "session"
    code = main(["capture", "--board", BOARD.spec, str(sweep.path), "-o", str(out), "--max-frames", "60"])
    assert code == 0, capsys.readouterr()
    text = capsys.readouterr().out
    assert "kept" in text and (out / "camera.json").is_file()
    n = len(Session.open(out))
    assert 6 <= n <= 9
    cam = load_camera(out / "camera.json")
    assert_allclose(cam.fx, sweep.camera.fx, rtol=0.02)  # fewer views (60 frames): 2 %
    # resume continues the same session, and calibrate takes the folder
    code = main(["capture", "--resume", str(out), str(sweep.path), "--no-calibrate", "--max-frames", "5"])
    assert code == 0
    assert len(Session.open(out)) >= n
    code = main(["calibrate", "--board", BOARD.spec, "-o", str(tmp_path / "c.json"), "--no-cache", str(out)])
    assert code == 0 and (tmp_path / "c.json").is_file()
    assert main(["capture", "--board", BOARD.spec, str(sweep.path)]) == 2
    # a projection target at a distance: the written camera is graded there, as `calibrate --distance` grades
    from epipolar.calibration.capture_rules import Target
    from epipolar.cli.capture import calibrate_session

    _, calib = calibrate_session(Session.open(out), target=Target.parse("1px@90%", distance_m=1.5))
    assert calib.uncertainty is not None and calib.uncertainty.distance_m == 1.5
    assert load_camera(out / "camera.json").image_size == sweep.camera.image_size
    # --model: the running and the written calibration fit that lens model
    fish = tmp_path / "fisheye-session"
    code = main(["capture", "--board", BOARD.spec, str(sweep.path), "-o", str(fish), "--max-frames", "60", "-q",
                 "--model", "fisheye", "--fisheye-terms", "2"])
    assert code == 0
    cam = load_camera(fish / "camera.json")
    assert cam.is_fisheye and np.all(cam.dist[2:] == 0.0)
    assert main(["capture", "--board", BOARD.spec, str(sweep.path), "-o", str(tmp_path / "x"), "--fisheye-terms",
                 "3"]) == 2
    # --fisheye-terms auto: the written camera's terms chosen as `calibrate --fisheye-terms auto` chooses them
    from epipolar.calibration.types import CalibrationOptions
    from epipolar.io.camera_file import load_calibration

    path, chosen = calibrate_session(Session.open(fish), lens=CalibrationOptions(model="fisheye"), choose_model=True)
    note = next(r for r in chosen.reasons if r.code == "model-auto")
    assert note.message.startswith("--fisheye-terms auto chose the fisheye model")
    assert any(r.code == "model-auto" for r in load_calibration(path).reasons)
    assert main(["capture", "--board", BOARD.spec, str(sweep.path), str(sweep.path), "-o", str(tmp_path / "y"),
                 "--model", "fisheye", "--fisheye-terms", "auto"]) == 2
    assert not (tmp_path / "y").exists()
    auto = tmp_path / "auto-session"
    assert main(["capture", "--board", BOARD.spec, str(sweep.path), "-o", str(auto), "--max-frames", "30", "-q",
                 "--model", "auto"]) == 0
    assert any(r.code == "model-auto" for r in load_calibration(auto / "camera.json").reasons)
    with pytest.raises(InputError, match="for one camera; a rig's capture takes a named model"):
        Capture(Session.create(tmp_path / "rig", BOARD, ["left", "right"]), options=CaptureOptions(choose_model=True))


# --- stereo capture, end to end -------------------------------------------------------------

STEREO_SIZE = ImageSize(320, 240)


@pytest.fixture(scope="module")
def stereo_sweep(tmp_path_factory):
    from epipolar.synth.cameras import demo_rig
    from epipolar.synth.sweeps import render_stereo_sweep_videos

    d = tmp_path_factory.mktemp("stereo")
    rig = demo_rig(image_size=STEREO_SIZE)
    return render_stereo_sweep_videos(rig, BOARD, d / "L.avi", d / "R.avi", n_stops=7, hold_frames=3,
                                      move_frames=2, seed=0)


def test_cli_stereo_capture_keeps_pairs_still_and_whole_in_both(stereo_sweep, tmp_path, capsys):
    from epipolar.io.rig_file import load_rig

    out = tmp_path / "rig-session"
    code = main(["capture", "--board", BOARD.spec, str(stereo_sweep.left_path), str(stereo_sweep.right_path), "-o", str(out)])
    text = " ".join(capsys.readouterr().out.split())  # the console wraps lines
    assert code == 0, text
    assert "the videos ended" in text
    # the time offsets between the two views of each pair are measured and reported
    assert "time between the two views of a pair: median 0.0 ms" in text
    session = Session.open(out)
    assert session.cameras == ["left", "right"]
    assert any("time between the two views" in e["event"] for e in session.manifest["events"])
    views = session.views
    assert len(views) >= 5, [v.reason for v in views]
    for v in views:  # kept only when the board is whole and still in BOTH views
        assert stereo_sweep.whole[v.frame].all() and stereo_sweep.still[v.frame]
        assert (stereo_sweep.motion_px[v.frame] == 0).all()
        assert len(v.features) == 2 and v.reason.startswith("new")
        assert sorted(v.files) == ["left", "right"]
    assert len({int(np.searchsorted(np.flatnonzero(~stereo_sweep.still), v.frame)) for v in views}) == len(views)
    # the rig: baseline within 1 % of the truth (0.12 m; 320x240, 2 grey levels of noise)
    rig = load_rig(out / "rig.json")
    true_b = stereo_sweep.rig.baseline_m
    assert abs(rig.baseline_m - true_b) < 0.01 * true_b
    # calibrate-stereo takes the session's two image folders
    code = main(["calibrate-stereo", "--board", BOARD.spec, "-o", str(tmp_path / "rig2.json"), "--no-cache",
                 "--left", str(out / "left"), "--right", str(out / "right")])
    capsys.readouterr()
    assert code == 0 and abs(load_rig(tmp_path / "rig2.json").baseline_m - true_b) < 0.01 * true_b


def test_stereo_source_records_time_offsets(stereo_sweep):
    st = StereoSource(VideoSource(str(stereo_sweep.left_path)), VideoSource(str(stereo_sweep.right_path)))
    n = 0
    while n < 5 and st.read_pair() is not None:
        n += 1
    st.close()
    assert len(st.offsets_s) == n == 5 and np.isfinite(st.offsets_s).all()
    o = st.offset_summary()
    assert o["pairs"] == 5 and o["max_ms"] == pytest.approx(0.0, abs=1e-6)
    assert st.describe_offsets().startswith("time between the two views of a pair: median 0.0 ms")
    assert StereoSource(VideoSource(str(stereo_sweep.left_path)),
                        VideoSource(str(stereo_sweep.right_path))).offset_summary()["median_ms"] is None


def test_stereo_pair_needs_the_board_whole_and_still_in_both_views(stereo_sweep, tmp_path):
    from epipolar.synth.boards import board_corners_px

    rig, pose = stereo_sweep.rig, stereo_sweep.poses[0]
    left = render_board(rig.left, BOARD, pose)
    right = render_board(rig.right, BOARD, rig.right_from_left @ pose)
    assert len(board_corners_px(rig.right, BOARD, rig.right_from_left @ pose)[0]) == BOARD.n_points
    cap = Capture(Session.create(tmp_path / "s", BOARD, ["left", "right"]))

    def pair(i, lim, rim):
        return {"left": Frame(lim, i, f"l{i}", i / 10), "right": Frame(rim, i, f"r{i}", i / 10)}

    blank = np.full_like(right, 120)
    o = cap.process(pair(0, left, blank))
    assert not o.kept and o.code == "no-board" and o.reason.startswith("right:")
    half = right.copy()
    half[:, : right.shape[1] // 2] = 120  # the board cut in the right view only
    o = cap.process(pair(1, left, half))
    assert not o.kept and o.reason.startswith("right:") and o.code in ("partial", "no-board")
    assert cap.process(pair(2, left, right)).code == "moving"  # not known still yet
    assert cap.process(pair(3, left, right)).kept
    o = cap.process(pair(4, left, np.roll(right, 6, axis=1)))  # still on the left, moving on the right
    assert o.code == "moving" and "6.0 px per frame" in o.reason
    cap.close()


def _write_video(path, fps, size, n=3):
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, size.cv, False)
    for _ in range(n):
        w.write(np.full((size.height, size.width), 100, np.uint8))
    w.release()
    return path


def test_stereo_rates_must_agree(tmp_path, capsys):
    a = _write_video(tmp_path / "a.avi", 10.0, STEREO_SIZE)
    b = _write_video(tmp_path / "b.avi", 15.0, STEREO_SIZE)
    left, right = VideoSource(str(a)), VideoSource(str(b))
    with pytest.raises(InputError, match="different frame rates: left 10 fps, right 15 fps"):
        StereoSource(left, right)
    left.close()
    right.close()
    code = main(["capture", "--board", BOARD.spec, str(a), str(b), "-o", str(tmp_path / "s")])
    assert code == 1 and "different frame rates" in capsys.readouterr().err


# --- a device that stops delivering frames --------------------------------------------------


def _fake_source(images, target):
    class FakeDevice(Source):
        """Frames, then nothing; ``target`` an int claims to be a camera device."""

        def __init__(self):
            self.target, self.reads, self._i = target, 0, 0

        def read(self):
            self.reads += 1
            if self._i >= len(images):
                return None
            self._i += 1
            return Frame(images[self._i - 1], self._i - 1, f"f{self._i}", self._i / 10)

    return FakeDevice()


@pytest.fixture(scope="module")
def board_image():
    cam = demo_camera(image_size=STEREO_SIZE)
    from epipolar.synth.boards import random_board_poses

    return render_board(cam, BOARD, random_board_poses(cam, BOARD, 1, rng=np.random.default_rng(5))[0])


def test_device_that_stops_is_told_apart_from_a_video_that_ends(board_image, tmp_path):
    images = [board_image] * 3
    dev = _fake_source(images, 3)
    cap = Capture(Session.create(tmp_path / "d", BOARD, ["cam"]))
    why = run_capture(cap, single_reader(dev, max_misses=4, retry_s=0.0))
    assert why == "device" and dev.reads == 3 + 4  # read again before giving up
    assert cap.stop_message == "camera 3 stopped delivering frames; the session keeps its 1 view"
    assert any("camera 3 stopped" in e["event"] for e in cap.session.manifest["events"])
    assert len(Session.open(tmp_path / "d")) == 1
    # the time budget ends it as well
    slow = _fake_source([], 0)
    cap2 = Capture(Session.create(tmp_path / "e", BOARD, ["cam"]))
    assert run_capture(cap2, single_reader(slow, max_misses=10 ** 6, timeout_s=0.05, retry_s=0.005)) == "device"
    assert cap2.stop_message == "camera 0 stopped delivering frames; the session keeps its 0 views"
    # a video that returns no frame has ended: read once, no retries
    video = _fake_source(images, "clip.avi")
    cap3 = Capture(Session.create(tmp_path / "f", BOARD, ["cam"]))
    assert run_capture(cap3, single_reader(video)) == "end" and video.reads == 4
    assert cap3.stop_message == "the video ended"


def test_cli_reports_a_stopped_camera(board_image, tmp_path, capsys, monkeypatch):
    import epipolar.cli.capture as cli_capture

    monkeypatch.setattr(cli_capture, "open_source", lambda spec, **kw: _fake_source([board_image] * 3, 2))
    out = tmp_path / "s"
    code = main(["capture", "--board", BOARD.spec, "2", "-o", str(out), "--no-calibrate", "--guide", "off"])
    captured = capsys.readouterr()
    text, err = " ".join(captured.out.split()), " ".join(captured.err.split())  # the console wraps lines
    assert code == 0
    assert "camera 2 stopped delivering frames; the session keeps its 1 view" in text
    assert f"resume with --resume {out}" in err


# --- the running calibration off the frame loop ---------------------------------------------

def test_running_calibration_never_blocks_the_frames(captured, board_image, monkeypatch):
    import threading

    import epipolar.calibration.capture as capture_mod

    gate, started = threading.Event(), threading.Event()
    real = capture_mod.calibrate_camera

    def slow(*a, **kw):
        started.set()
        assert gate.wait(20)
        return real(*a, **kw)

    monkeypatch.setattr(capture_mod, "calibrate_camera", slow)
    cap = Capture(Session.open(captured[0].session.folder), options=CaptureOptions(target=Target(std_px=50.0)))
    cap.calibrate_soon()
    assert started.wait(20) and cap.calibrating
    cap.calibrate_soon()  # asked again while running: runs once more after
    st = cap.status()
    assert st.verdict is None and not st.done
    # frames go on while the calibration waits
    other = cap.process({"cam": Frame(np.full((480, 640), 90, np.uint8), 0, "x", 0.0)})
    assert other.code == "no-board" and cap.calibrating
    with pytest.raises(Exception, match="did not finish in 0.05 s"):
        cap.wait_for_calibration(0.05)
    gate.set()
    calib = cap.wait_for_calibration()
    assert calib is not None and not cap.calibrating
    st = cap.status()
    assert st.verdict == calib.verdict.value and st.uncertainty is not None and st.done  # latest result decides
    assert not st.calibrating and cap.status().to_dict()["calibrating"] is False
    cap.close()


def test_a_dropped_view_makes_the_latest_result_stale(captured, tmp_path):
    import shutil

    # a copy of the sweep's session (the drop must not touch the shared one)
    shutil.copytree(captured[0].session.folder, tmp_path / "s")
    cap = Capture(Session.open(tmp_path / "s"), options=CaptureOptions(target=Target(std_px=50.0)))
    cap.calibrate_soon()
    assert cap.wait_for_calibration() is not None and cap.status().done
    cap.drop_last()
    assert not cap.status().done, "a result that used a dropped view does not stop the capture"
    cap.calibrate_soon()
    assert cap.wait_for_calibration() is not None and cap.status().done
    cap.close()


# --- one side-by-side device or video -------------------------------------------------------

def test_cli_capture_side_by_side(stereo_sweep, tmp_path, capsys):
    n = 14  # the first three pauses of the sweep, left and right views side by side in one video
    sbs = tmp_path / "sbs.avi"
    w = cv2.VideoWriter(str(sbs), cv2.VideoWriter_fourcc(*"MJPG"), stereo_sweep.fps,
                        (2 * STEREO_SIZE.width, STEREO_SIZE.height), False)
    with VideoSource(str(stereo_sweep.left_path)) as ls, VideoSource(str(stereo_sweep.right_path)) as rs:
        for _ in range(n):
            w.write(np.hstack([ls.read().image, rs.read().image]))
    w.release()
    out = tmp_path / "sbs-session"
    code = main(["capture", "--board", BOARD.spec, "--sbs", str(sbs), "-o", str(out), "--no-calibrate"])
    text = " ".join(capsys.readouterr().out.split())
    assert code == 0 and "the video ended" in text
    session = Session.open(out)
    assert session.cameras == ["left", "right"] and session.image_size == STEREO_SIZE
    views = session.views
    assert len(views) >= 2
    for v in views:
        assert stereo_sweep.whole[v.frame].all() and (stereo_sweep.motion_px[v.frame] == 0).all()
    assert main(["capture", "--board", BOARD.spec, "--sbs", str(sbs), str(sbs), "-o", str(tmp_path / "x")]) == 2


# --- the page answers its own page only (issue 16) -----------------------------------------------
def _request(url: str, *, method: str = "GET", headers: dict | None = None) -> tuple[int, str]:
    import http.client
    from urllib.parse import urlsplit

    parts = urlsplit(url)
    conn = http.client.HTTPConnection(parts.hostname, parts.port, timeout=10)
    try:
        conn.putrequest(method, parts.path or "/", skip_host=True)
        for key, value in (headers or {}).items():
            conn.putheader(key, value)
        conn.endheaders()
        resp = conn.getresponse()
        return resp.status, resp.read().decode("utf-8", "replace")
    finally:
        conn.close()


def test_capture_page_refuses_other_sites_and_rebinding_hosts(tmp_path):
    import re

    from epipolar.apps.capture_web import TOKEN_HEADER

    cap = Capture(Session.create(tmp_path / "s", BOARD, ["cam"]))
    with CaptureServer(cap, port=0) as server:
        host = f"127.0.0.1:{server.port}"
        own = {"Host": host, "Origin": f"http://{host}"}
        status, page = _request(server.url, headers={"Host": host})
        assert status == 200
        token = re.search(r'const TOKEN = "([^"]+)"', page).group(1)
        assert token == server.token and len(token) >= 24
        # DNS rebinding: a page at evil.example that resolves to 127.0.0.1 sends its own Host
        for bad_host in (f"evil.example:{server.port}", "127.0.0.1:1"):
            status, text = _request(server.url, headers={"Host": bad_host})
            assert status == 403 and "Host header" in text
        # a cross-site POST: no token, another Origin, or no Origin at all
        for headers in ({"Host": host}, {**own, TOKEN_HEADER: "guess"}, {"Host": host, "Origin": "http://evil.example",
                                                                          TOKEN_HEADER: token},
                        {"Host": host, TOKEN_HEADER: token}):
            status, _ = _request(server.url + "finish", method="POST", headers=headers)
            assert status == 403 and not cap.finished
        status, _ = _request(server.url + "finish", method="POST", headers={**own, TOKEN_HEADER: token})
        assert status == 200 and cap.finished
        # localhost names the same loopback page
        assert server.host_allowed(f"localhost:{server.port}") and not server.host_allowed(f"localhost:{server.port + 1}")
    cap.close()


def test_a_page_served_to_other_machines_takes_addresses_not_names(tmp_path):
    cap = Capture(Session.create(tmp_path / "s", BOARD, ["cam"]))
    server = CaptureServer(cap, host="0.0.0.0", port=0, allow_remote=True)
    server.port = 8765
    assert server.host_allowed("192.168.1.20:8765") and server.host_allowed("[::1]:8765")
    assert not server.host_allowed("attacker.example:8765") and not server.host_allowed("192.168.1.20:80")
    cap.close()


# --- stills, guidance, any view dropped (issue 21) ----------------------------------------------

@pytest.fixture(scope="module")
def stills(tmp_path_factory):
    """A folder of photos: six distinct sharp poses, a copy of the first, one smeared by a moving board."""
    from epipolar.calibration.capture_poses import place_board

    cam = demo_camera(image_size=ImageSize(640, 480))
    folder = tmp_path_factory.mktemp("photos")
    plan = [((0.5, 0.5), 0.5, 0, 0), ((0.5, 0.5), 0.5, 35, 180), ((0.5, 0.5), 0.5, 35, 270), ((0.3, 0.3), 0.35, 30, 225),
            ((0.7, 0.7), 0.35, 30, 45), ((0.7, 0.3), 0.35, 30, 315)]
    images = [render_board(cam, BOARD, place_board(cam, BOARD, *p).cam_from_board) for p in plan]
    for k, im in enumerate(images):
        cv2.imwrite(str(folder / f"IMG_{k:02d}.png"), im)
    cv2.imwrite(str(folder / "IMG_06.png"), images[0])  # the same photo saved twice
    k = np.zeros((9, 9), np.float32)
    k[4, :] = 1 / 9  # 9 px along the image x
    pose = place_board(cam, BOARD, (0.3, 0.7), 0.4, 20, 0).cam_from_board
    cv2.imwrite(str(folder / "IMG_07.png"), cv2.filter2D(render_board(cam, BOARD, pose), -1, k))
    return folder


def test_a_folder_of_stills_is_judged_photo_by_photo(stills, tmp_path, capsys):
    out = tmp_path / "session"
    code = main(["capture", "--board", BOARD.spec, str(stills), "-o", str(out)])
    text = " ".join(capsys.readouterr().out.split())
    assert code == 0, text
    assert "all 8 photos judged: 6 views kept" in text
    assert "the same board pose as kept view 0" in text and "smeared" in text and "the board moved" in text
    session = Session.open(out)
    assert len(session) == 6 and (out / "camera.json").is_file()
    # the written file carries the verdict calibrate gives on the kept views
    assert main(["calibrate", "--board", BOARD.spec, "-o", str(tmp_path / "c.json"), "--no-cache", "--json", str(out)]) == 0
    again = json.loads(capsys.readouterr().out)
    assert json.loads((out / "camera.json").read_text())["verdict"] == again["verdict"]
    assert main(["capture", "--board", BOARD.spec, str(stills), "-o", str(tmp_path / "x"), "--guide", "on"]) == 2


@pytest.mark.realdata
def test_the_opencv_samples_stills_are_kept(tmp_path):
    from conftest import data_dir

    folder = data_dir("opencv_stereo_sample")
    cap = Capture(Session.create(tmp_path / "s", BOARD, ["cam"]), options=CaptureOptions(stills=True))
    with open_source(str(folder / "left*.jpg")) as src:
        run_capture(cap, single_reader(src), stop_when_done=False)
    assert len(cap.session) >= 12, [o.reason for o in cap.outcomes if not o.kept]


def test_a_guided_capture_keeps_the_frame_that_matches_the_ghost(tmp_path):
    from epipolar.calibration.capture_guide import Suggestion

    cam = demo_camera(image_size=ImageSize(640, 480))
    cap = Capture(Session.create(tmp_path / "s", BOARD, ["cam"]), options=CaptureOptions(guide=True))
    s = cap.suggestion
    assert s is None  # no image size yet: the first frame starts the guide

    def frame(image, i):
        return {"cam": Frame(image, i, f"f{i}", i / 10)}

    elsewhere = render_board(cam, BOARD, random_board_poses(cam, BOARD, 1, rng=np.random.default_rng(9))[0])
    for i in range(2):
        o = cap.process(frame(elsewhere, i))
    assert not o.kept and o.reason.startswith("not the suggested pose yet")
    s = cap.suggestion
    assert isinstance(s, Suggestion) and s.pose.label.startswith("start: facing")
    st = cap.status().to_dict()
    assert st["suggestion"]["words"].startswith("move the board") and not st["suggestion"]["matches"]
    at = render_board(cam, BOARD, s.pose.cam_from_board)
    cap.process(frame(at, 2))
    o = cap.process(frame(at, 3))  # still: kept by itself
    assert o.kept and o.reason.startswith("matches the suggested pose (start: facing the camera")
    assert cap.suggestion.pose.label.startswith("start: tilted")
    before = cap.suggestion.pose.centre
    assert cap.skip() is not None  # the person cannot hold it: another place
    assert cap.suggestion.pose.centre != before or cap.suggestion.pose.label != "start: tilted, left edge away"
    cap.close()


def test_any_kept_view_can_be_dropped_and_the_calibration_follows(captured, tmp_path):
    import shutil

    shutil.copytree(captured[0].session.folder, tmp_path / "s")
    cap = Capture(Session.open(tmp_path / "s"), options=CaptureOptions(target=Target(std_px=50.0)))
    cap.calibrate_soon()
    first = cap.wait_for_calibration()
    n = len(cap.session)
    middle = cap.session.views[n // 2].index
    v = cap.drop(middle)
    assert v is not None and v.index == middle and len(cap.session) == n - 1
    assert middle not in [x.index for x in cap.session.views]
    assert (tmp_path / "s" / "dropped" / v.files["cam"]).is_file()
    assert cap.drop(999) is None
    again = cap.wait_for_calibration()
    assert again is not first and again.n_used == n - 1
    views = cap.status().views
    assert len(views) == n - 1 and all(x["rms_px"] is not None and x["influence"] is not None for x in views)
    m = json.loads((tmp_path / "s" / "manifest.json").read_text())
    assert [d["index"] for d in m["dropped"]][-1] == middle
    cap.close()


def _raw(port: int, data: bytes) -> bytes:
    with socket.create_connection(("127.0.0.1", port), timeout=5) as s:
        s.sendall(data)
        chunks = []
        while True:
            try:
                c = s.recv(4096)
            except TimeoutError:
                break
            if not c:
                break
            chunks.append(c)
    return b"".join(chunks)


def test_capture_page_answers_malformed_requests_itself_and_stops_cleanly(tmp_path, caplog):
    import logging

    cap = Capture(Session.create(tmp_path / "s", BOARD, ["cam"]))
    caplog.set_level(logging.DEBUG)
    with CaptureServer(cap, port=0) as server:
        port = server.port
        for request, why in ((b"GET / HTTP/1.1\r\n\r\n", b"Missing 'Host' header"),
                             (f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nHost: 127.0.0.1:{port}\r\n\r\n".encode(),
                              b"Duplicate 'Host' header"),
                             (b"\x16\x03\x01\x02\x00\x01\x00\x01\xfc\x03\x03", b"HTTPS traffic")):
            answer = _raw(port, request)
            assert answer.startswith(b"HTTP/1.0 400") and b"400 bad request: " in answer and why in answer
            assert b"the capture page answers plain HTTP/1.1 requests with one Host header" in answer
        # a connection left half-way through its request when the page stops
        half = socket.create_connection(("127.0.0.1", port))
        half.sendall(f"GET /status.json HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n".encode())
    half.close()
    lines = [r for r in caplog.records if "malformed" in r.getMessage()]
    assert len(lines) == 3 and all(r.exc_info is None for r in lines)
    assert not [r for r in caplog.records if r.exc_info is not None or "Task was destroyed" in r.getMessage()]
    cap.close()
