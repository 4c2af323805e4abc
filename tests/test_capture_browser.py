"""The capture page in a real browser: headless Chromium sees the live image update, clicks Keep and Finish.

Needs Debian's ``chromium`` and ``chromium-driver`` and selenium (the ``test`` extra);
without them the test skips and says which is missing.
"""

from __future__ import annotations

import json
import os
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import chromium_driver
from epipolar.apps.capture_web import CaptureServer
from epipolar.calibration.capture import Capture, run_capture
from epipolar.calibration.session import Session
from epipolar.core.camera import ImageSize
from epipolar.sources.frames import Frame
from epipolar.synth.boards import random_board_poses, render_board
from epipolar.synth.cameras import demo_camera
from epipolar.targets.board import parse_board

BOARD = parse_board("chessboard:9x6:25mm")


@pytest.fixture(scope="module")
def driver():
    d = chromium_driver("1300,820")
    yield d
    d.quit()


def _wait(cond, timeout_s: float = 15.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.1)
    return False


def test_page_updates_keeps_and_finishes(driver, tmp_path):
    cam = demo_camera(image_size=ImageSize(640, 480))
    pose = random_board_poses(cam, BOARD, 1, rng=np.random.default_rng(5))[0]
    image = render_board(cam, BOARD, pose)
    session = Session.create(tmp_path / "session", BOARD, ["cam"])
    cap = Capture(session)
    count = [0]

    def read():  # a live camera looking at a still board: a new frame every 50 ms
        time.sleep(0.05)
        count[0] += 1
        noisy = np.clip(image + np.random.default_rng(count[0]).normal(0, 2, image.shape), 0, 255).astype(np.uint8)
        return {"cam": Frame(noisy, count[0], f"live#{count[0]}", count[0] * 0.05)}

    loop = threading.Thread(target=run_capture, args=(cap, read), kwargs={"stop_when_done": False}, daemon=True)
    with CaptureServer(cap, port=0) as server:
        loop.start()
        driver.get(server.url)
        assert _wait(lambda: driver.execute_script(
            "const i = document.getElementById('live'); return i.complete && i.naturalWidth > 0 && "
            "i.src.indexOf('n=0') < 0"))
        src1, frames1 = driver.execute_script("return [document.getElementById('live').src, "
                                              "document.getElementById('frames').textContent]")
        assert _wait(lambda: driver.execute_script("return document.getElementById('live').src") != src1)
        assert _wait(lambda: int(driver.find_element("id", "frames").text) > int(frames1))
        assert driver.execute_script("return document.getElementById('live').naturalWidth") == 640
        # the still board was kept by the rule once; Keep adds one more on request
        assert _wait(lambda: driver.find_element("id", "kept").text == "1")
        driver.find_element("id", "keep").click()
        assert _wait(lambda: driver.find_element("id", "kept").text == "2")
        assert _wait(lambda: "kept on request" in driver.find_element("id", "last").text
                     or driver.find_element("id", "kept").text == "2")
        shot = os.environ.get("EPIPOLAR_CAPTURE_SCREENSHOT")
        if shot:
            driver.save_screenshot(shot)
        driver.find_element("id", "finish").click()
        assert _wait(lambda: "finished" in driver.find_element("id", "state").text)
        loop.join(5.0)
        assert not loop.is_alive() and cap.finished
    m = json.loads((tmp_path / "session" / "manifest.json").read_text())
    assert [v["reason"] for v in m["views"]] == ["new: the first view", "kept on request"]
    assert all(Path(tmp_path / "session" / v["files"]["cam"]).is_file() for v in m["views"])
