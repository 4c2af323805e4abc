"""Colour tracking on a rendered moving ball: accuracy, honest sigma, loss, wrong blobs, outputs, CLI."""

from __future__ import annotations

import json
import os
import socket

import cv2
import numpy as np
import pytest
from numpy.testing import assert_allclose

from epipolar.cli import main
from epipolar.core.camera import ImageSize
from epipolar.core.errors import FileFormatError, InputError
from epipolar.io.rig_file import save_rig
from epipolar.io.tracks import TrackCsvWriter, parse_udp_address, read_track_csv
from epipolar.stereo.triangulation import triangulate_points
from epipolar.synth.ball import render_ball, render_ball_sequence
from epipolar.synth.cameras import demo_rig
from epipolar.tracking.blobs import centroid_sigma_px, detect_blobs
from epipolar.tracking.color import ColorRange, parse_color, pick_color
from epipolar.tracking.filter import ConstantVelocityFilter
from epipolar.tracking.tracker import Tracker, TrackOptions, TrackState, track_pairs

SIZE = ImageSize(640, 480)
N_FRAMES = 24


@pytest.fixture(scope="module")
def rig():
    return demo_rig(image_size=SIZE, baseline_m=0.40)


@pytest.fixture(scope="module")
def seq(rig):
    # A 4 cm red ball from 2 to 3 m, 2 grey levels of noise.
    return render_ball_sequence(rig, n_frames=N_FRAMES, seed=3)


@pytest.fixture(scope="module")
def hidden_seq(rig):
    # The ball leaves the left view for frames 8..10 (0.1 s), then the right for 14..33 (0.67 s).
    return render_ball_sequence(rig, n_frames=40, seed=4, hidden_left=(8, 9, 10), hidden_right=range(14, 34))


def _errors(points, truth, attr="position_m", sigma="sigma_m"):
    pos = np.array([getattr(p, attr) for p in points])
    sig = np.array([getattr(p, sigma) for p in points])
    err = np.linalg.norm(pos - truth, axis=1)
    return err, sig


def test_ball_sequence_rms_and_honest_sigma(rig, seq):
    points = track_pairs(Tracker(rig), seq.pairs, seq.times_s)
    assert all(p.state is TrackState.TRACKED for p in points)
    for attr, sigma in (("measured_m", "measured_sigma_m"), ("position_m", "sigma_m")):
        err, sig = _errors(points, seq.centres_m, attr, sigma)
        rms = float(np.sqrt(np.mean(err**2)))
        # sigma_m = sqrt(trace C) is the RMS length of the error vector, so with an honest sigma
        # the RMS error is about the RMS sigma; allow twice that (24 frames, correlated errors),
        # and the 1 cm.
        assert rms <= 2.0 * float(np.sqrt(np.mean(sig**2)))
        assert rms <= 0.01
        ratio = float(np.sqrt(np.mean((err / sig) ** 2)))
        assert 0.5 <= ratio <= 2.0, (attr, ratio)
    assert np.all(np.array([p.epipolar_px for p in points]) < 1.0)


def test_lost_and_found(rig, hidden_seq):
    options = TrackOptions(max_gap_s=0.5)
    points = track_pairs(Tracker(rig, options), hidden_seq.pairs, hidden_seq.times_s)
    states = [p.state for p in points]
    lost = [i for i, s in enumerate(states) if s is TrackState.LOST]
    assert lost == [8, 9, 10, *range(14, 34)]
    assert "left view" in points[9].detail and "right view" in points[20].detail
    assert np.all(np.isnan(points[9].position_m)) and np.isnan(points[9].sigma_m)
    # A short gap (0.1 s) keeps the filter: its estimate after is tighter than the measurement.
    assert points[11].sigma_m < points[11].measured_sigma_m
    # A long gap (0.67 s > max_gap_s) starts afresh: the first estimate is the measurement.
    assert_allclose(points[34].position_m, points[34].measured_m, atol=1e-12)
    assert_allclose(points[34].sigma_m, points[34].measured_sigma_m, rtol=1e-9)
    err = np.linalg.norm(points[36].position_m - hidden_seq.centres_m[36])
    assert err < 3 * points[36].sigma_m


def _decoy(rig, seq, frame: int, offset_m, side: str):
    """The frame's image of one side with a second, equal ball drawn at the true centre + offset."""
    centre = seq.centres_m[frame] + np.asarray(offset_m)
    image = seq.left[frame] if side == "left" else seq.right[frame]
    camera = rig.left if side == "left" else rig.right
    c = centre if side == "left" else rig.right_from_left.apply(centre)[0]
    return np.clip(np.rint(render_ball(camera, c, seq.radius_m, image, color_bgr=seq.color_bgr)), 0,
                   255).astype(np.uint8)


def test_wrong_blob_rejected_not_triangulated(rig, seq):
    # Right view: the ball is replaced by one 30 cm lower; its centroid is far off the epipolar line.
    empty_right = render_ball_sequence(rig, n_frames=1, centres_m=seq.centres_m[:1], hidden_right=(0,), seed=3).right[0]
    lower = rig.right_from_left.apply(seq.centres_m[0] + [0.0, 0.3, 0.0])[0]
    wrong_only = np.clip(np.rint(render_ball(rig.right, lower, seq.radius_m, empty_right, color_bgr=seq.color_bgr)),
                         0, 255).astype(np.uint8)
    wrong = _decoy(rig, seq, 0, [0.0, 0.3, 0.0], "right")
    point = Tracker(rig).update(seq.left[0], wrong_only, 0.0)
    assert point.state is TrackState.LOST
    assert point.rejected == 1 and "epipolar gate" in point.detail
    # With the true ball there as well, the wrong pair is rejected and the right one kept.
    point = Tracker(rig).update(seq.left[0], wrong, 0.0)
    assert point.tracked and point.candidates == (1, 2) and point.rejected == 1
    assert np.linalg.norm(point.measured_m - seq.centres_m[0]) < 0.01


def test_prediction_picks_the_right_blob_among_valid_pairs(rig, seq):
    # A decoy 40 cm farther along the same line of sight of the left camera lies on the epipolar
    # line too; once tracking, the prediction chooses the true ball although the decoy is drawn.
    tracker = Tracker(rig)
    points = track_pairs(tracker, seq.pairs[:6], seq.times_s[:6])
    frame = 6
    direction = seq.centres_m[frame] / np.linalg.norm(seq.centres_m[frame])
    far = seq.centres_m[frame] + 0.4 * direction
    right = np.clip(np.rint(render_ball(rig.right, rig.right_from_left.apply(far)[0], seq.radius_m * 1.3,
                                        seq.right[frame], color_bgr=seq.color_bgr)), 0, 255).astype(np.uint8)
    point = tracker.update(seq.left[frame], right, seq.times_s[frame])
    assert points[-1].tracked and point.tracked and point.candidates[1] == 2
    assert np.linalg.norm(point.measured_m - seq.centres_m[frame]) < 0.02


def test_triangulation_exact_and_covariance(rig, rng):
    points = np.column_stack([rng.uniform(-0.5, 0.8, 200), rng.uniform(-0.3, 0.3, 200), rng.uniform(1.5, 4, 200)])
    pl = rig.left.project(points)
    pr = rig.right.project(rig.right_from_left.apply(points))
    X, C = triangulate_points(rig, pl, pr, left_sigma_px=0.2, right_sigma_px=0.2)
    assert_allclose(X, points, atol=1e-8)
    # Monte Carlo at one point: 0.2 px noise on all four coordinates.
    k = 0
    noisy_l = pl[k] + rng.normal(0, 0.2, (3000, 2))
    noisy_r = pr[k] + rng.normal(0, 0.2, (3000, 2))
    Xs, _ = triangulate_points(rig, noisy_l, noisy_r, left_sigma_px=0.2, right_sigma_px=0.2)
    emp = np.cov((Xs - points[k]).T)
    # 3000 samples: variances within ~10 % (2.6 sigma of a variance estimate is 7 %).
    assert_allclose(np.diag(emp), np.diag(C[k]), rtol=0.12)


def test_triangulation_rejects_bad_input(rig):
    with pytest.raises(InputError, match="same number of points"):
        triangulate_points(rig, np.zeros((2, 2)), np.zeros((3, 2)))
    with pytest.raises(InputError, match="positive pixel standard deviations"):
        triangulate_points(rig, np.zeros((1, 2)), np.zeros((1, 2)), left_sigma_px=0.0)


def test_colors_and_pick(seq, rig):
    assert parse_color("RED").wraps and str(parse_color("170-10,120-255,80-255")) == "170-10,120-255,80-255"
    assert parse_color("green") == ColorRange(40, 85, 80, 255, 50, 255)
    with pytest.raises(InputError, match="expected one of red"):
        parse_color("purple")
    with pytest.raises(InputError, match="hue_low: expected an integer from 0 to 179"):
        parse_color("200-10,0-255,0-255")
    with pytest.raises(InputError, match="saturation range 200-100 is empty"):
        ColorRange(0, 10, 200, 100, 0, 255)
    u, v = rig.left.project(seq.centres_m[0])[0]
    picked = pick_color(seq.left[0], (int(u) - 1, int(v) - 1, 3, 3))
    assert picked.wraps or picked.hue_low <= 5  # red, around hue 0
    blobs = detect_blobs(seq.left[0], picked)
    assert len(blobs) >= 1 and np.linalg.norm(blobs[0].centroid_px - [u, v]) < 0.5
    with pytest.raises(InputError, match="is not inside the 640x480 image"):
        pick_color(seq.left[0], (630, 470, 20, 20))
    with pytest.raises(InputError, match="needs a colour"):
        detect_blobs(cv2.cvtColor(seq.left[0], cv2.COLOR_BGR2GRAY), "red")
    assert_allclose(centroid_sigma_px(np.pi * 16), 1 / np.sqrt(12 * np.pi * 4))


def test_frame_size_must_match_rig(rig, seq):
    small = cv2.resize(seq.left[0], (320, 240))
    with pytest.raises(InputError, match="left frame is 320x240 but the rig's left camera is 640x480"):
        Tracker(rig).update(small, seq.right[0], 0.0)


def test_options_checked():
    with pytest.raises(InputError, match="gate_px: expected a positive number"):
        TrackOptions(gate_px=0)
    with pytest.raises(InputError, match="far_m .* must be beyond near_m"):
        TrackOptions(near_m=3.0, far_m=2.0)
    with pytest.raises(InputError, match="not been started"):
        ConstantVelocityFilter().predict(0.0)


def test_csv_round_trip(rig, hidden_seq, tmp_path):
    points = track_pairs(Tracker(rig), hidden_seq.pairs[:12], hidden_seq.times_s[:12])
    with TrackCsvWriter(tmp_path / "t.csv") as writer:
        for p in points:
            writer.write(p)
    back = read_track_csv(tmp_path / "t.csv")
    assert len(back) == len(points)
    for a, b in zip(points, back):
        assert a.frame == b.frame and a.state == b.state and a.detail == b.detail and a.candidates == b.candidates
        assert_allclose(b.position_m, a.position_m, atol=1e-6)  # written with 6 decimals (1 µm)
        assert_allclose(b.sigma_m, a.sigma_m, atol=1e-6)
        assert_allclose(b.left_px, a.left_px, atol=1e-3)
    (tmp_path / "bad.csv").write_text("a,b\n")
    with pytest.raises(FileFormatError, match="not the track header"):
        read_track_csv(tmp_path / "bad.csv")
    text = (tmp_path / "t.csv").read_text().splitlines()
    (tmp_path / "short.csv").write_text(text[0] + "\n1,2,3\n")
    with pytest.raises(FileFormatError, match="line 2: expected 30 fields"):
        read_track_csv(tmp_path / "short.csv")
    with pytest.raises(InputError, match="no such file"):
        read_track_csv(tmp_path / "none.csv")


def test_udp_address():
    assert parse_udp_address("9000") == ("127.0.0.1", 9000)
    assert parse_udp_address(":9000") == ("127.0.0.1", 9000)
    assert parse_udp_address("10.0.0.2:5005") == ("10.0.0.2", 5005)
    with pytest.raises(InputError, match="port from 1 to 65535"):
        parse_udp_address("host:99999")


@pytest.fixture(scope="module")
def folders(rig, hidden_seq, tmp_path_factory):
    root = tmp_path_factory.mktemp("track")
    seq = render_ball_sequence(rig, n_frames=12, seed=5, hidden_left=(5,), out_dir=root / "frames")
    (root / "left").mkdir()
    (root / "right").mkdir()
    for i in range(len(seq)):
        (seq.folder / f"left_{i:03d}.png").rename(root / "left" / f"left_{i:03d}.png")
        (seq.folder / f"right_{i:03d}.png").rename(root / "right" / f"right_{i:03d}.png")
        for side in ("left", "right"):  # a 20 Hz camera's files
            os.utime(root / side / f"{side}_{i:03d}.png", ns=(1_700_000_000 * 10**9 + i * 50_000_000,) * 2)
    save_rig(root / "rig.json", rig)
    return root, seq


def test_cli_track_csv_jsonl_udp_show(folders, tmp_path, capsys):
    root, seq = folders
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.bind(("127.0.0.1", 0))
    receiver.settimeout(5.0)
    port = receiver.getsockname()[1]
    try:
        code = main(["track", "--rig", str(root / "rig.json"), str(root / "left"), str(root / "right"), "--color",
                     "red", "-o", str(tmp_path / "track.csv"), "--jsonl", "-", "--udp", f":{port}", "--show",
                     str(tmp_path / "shots")])
        out = capsys.readouterr()
        assert code == 0, out.err
        datagrams = [json.loads(receiver.recv(65536)) for _ in range(len(seq))]
    finally:
        receiver.close()
    lines = [json.loads(line) for line in out.out.splitlines()]
    assert len(lines) == len(seq) == len(datagrams)
    assert [d["state"] for d in datagrams] == ["lost" if i == 5 else "tracked" for i in range(len(seq))]
    assert datagrams[3] == lines[3]
    assert lines[5]["x_m"] is None and lines[6]["z_m"] is not None
    back = read_track_csv(tmp_path / "track.csv")
    assert len(back) == len(seq) and back[5].state is TrackState.LOST
    err = np.linalg.norm(np.array([p.position_m for p in back if p.tracked]) - seq.centres_m[seq.visible_left], axis=1)
    assert np.sqrt(np.mean(err**2)) < 0.01
    # the recording's own times: these files hold none but their modification times, written 20 Hz apart below
    assert_allclose([p.time_s for p in back], np.arange(len(seq)) * 0.05, atol=1e-6)
    assert len(list((tmp_path / "shots").glob("track_*.png"))) == len(seq)
    assert "tracked 11 of 12 frames (1 lost)" in out.err


def test_cli_track_dense(folders, tmp_path, capsys):
    root, _ = folders
    code = main(["track", "--rig", str(root / "rig.json"), str(root / "left"), str(root / "right"), "--dense",
                 "--range", "1m..5m", "--max-frames", "2", "-o", str(tmp_path / "d.csv")])
    assert code == 0, capsys.readouterr().err
    back = read_track_csv(tmp_path / "d.csv")
    assert len(back) == 2 and back[0].dense is not None and back[0].dense.n_pixels > 0
    d = back[0].dense
    assert np.all(d.min_m <= d.mean_m) and np.all(d.mean_m <= d.max_m)
    # Not asserted: its accuracy. On a ball 8 px across, SGBM's 5x5 blocks mostly match the wall
    # behind it (bench/tracking.py measures this against the centroid triangulation).


def test_cli_track_errors(folders, tmp_path, capsys):
    root, _ = folders
    assert main(["track", "--rig", str(root / "rig.json"), "--left", str(root / "left")]) == 2
    assert main(["track", "--rig", str(root / "rig.json"), "a", "b", "--color", "red", "--hsv", "0-10,0-255,0-255"]) == 2
    assert main(["track", "--rig", str(root / "rig.json"), "--sbs", "x", "--color", "mauve"]) == 2
    small = demo_rig(image_size=ImageSize(320, 240), baseline_m=0.4)
    save_rig(tmp_path / "small.json", small)
    capsys.readouterr()
    assert main(["track", "--rig", str(tmp_path / "small.json"), str(root / "left"), str(root / "right"), "-q", "-o",
                 str(tmp_path / "x.csv")]) == 1
    assert "left frame is 640x480 but the rig's left camera is 320x240" in capsys.readouterr().err


def test_cli_track_pick(folders, capsys):
    root, seq = folders
    u, v = seq.rig.left.project(seq.centres_m[0])[0]
    assert main(["track-pick", str(root / "left" / "left_000.png"), "--roi", f"{int(u) - 1},{int(v) - 1},3,3"]) == 0
    text = capsys.readouterr().out.strip()
    assert parse_color(text).mask(cv2.cvtColor(seq.left[0], cv2.COLOR_BGR2HSV))[int(v), int(u)] == 255
    assert main(["track-pick", str(root / "left" / "left_000.png"), "--roi", "1,2,3"]) == 2


def test_cli_track_videos_of_different_lengths(folders, tmp_path, capsys):
    root, seq = folders
    paths = {}
    for side, images, n in (("left", seq.left, 8), ("right", seq.right, 6)):
        paths[side] = tmp_path / f"{side}.avi"
        writer = cv2.VideoWriter(str(paths[side]), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (SIZE.width, SIZE.height))
        for image in images[:n]:
            writer.write(image)
        writer.release()
    code = main(["track", "--rig", str(root / "rig.json"), str(paths["left"]), str(paths["right"]), "-q", "-o",
                 str(tmp_path / "v.csv")])
    err = capsys.readouterr().err
    assert code == 0, err
    assert "left source has more frames than the other; stopped at the end of the shorter (6 pairs)" in err
    assert len(read_track_csv(tmp_path / "v.csv")) == 6
