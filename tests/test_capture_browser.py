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


def _shot(driver) -> np.ndarray:
    import cv2

    return cv2.imdecode(np.frombuffer(driver.get_screenshot_as_png(), np.uint8), cv2.IMREAD_COLOR)


def _rect(driver, script: str) -> tuple[int, int, int, int]:
    r = driver.execute_script(f"const r = {script}.getBoundingClientRect(); return [r.left, r.top, r.width, r.height];")
    return tuple(int(round(v)) for v in r)


def test_page_draws_the_ghost_thumbnails_and_the_map_and_drops_a_view(driver, tmp_path):
    from epipolar.calibration.capture import CaptureOptions
    from epipolar.calibration.capture_poses import place_board

    cam = demo_camera(image_size=ImageSize(640, 480))
    elsewhere = render_board(cam, BOARD, place_board(cam, BOARD, (0.25, 0.75), 0.3, 20.0, 0.0).cam_from_board)
    session = Session.create(tmp_path / "session", BOARD, ["cam"])
    cap = Capture(session, options=CaptureOptions(guide=True))
    follow = threading.Event()  # the person holds the board where the page says (else elsewhere)
    count = [0]
    cache: dict = {}

    def read():
        time.sleep(0.05)
        count[0] += 1
        s = cap.suggestion
        if follow.is_set() and s is not None:
            key = id(s)
            if key not in cache:
                cache.clear()
                cache[key] = render_board(cam, BOARD, s.pose.cam_from_board)
            image = cache[key]
        else:
            image = elsewhere
        return {"cam": Frame(image, count[0], f"live#{count[0]}", count[0] * 0.05)}

    loop = threading.Thread(target=run_capture, args=(cap, read), kwargs={"stop_when_done": False}, daemon=True)
    with CaptureServer(cap, port=0) as server:
        loop.start()
        driver.get(server.url)
        assert _wait(lambda: "move the board" in driver.find_element("id", "advice").text)
        time.sleep(1.0)  # a frame drawn with the ghost
        live = _rect(driver, "document.getElementById('live')")
        shot = _shot(driver)
        x, y, w, h = live
        img = shot[y : y + h, x : x + w].astype(int)
        ghost = (img[..., 2] > 200) & (img[..., 1] < 90) & (img[..., 0] > 200)  # magenta (BGR 255, 0, 255)
        assert ghost.sum() > 300, "the ghost outline of the suggested pose is drawn on the live image"
        follow.set()
        assert _wait(lambda: int(driver.find_element("id", "kept").text) >= 4, 60)
        assert _wait(lambda: driver.execute_script("return document.getElementById('map').naturalWidth") == 320, 60)
        follow.clear()
        time.sleep(0.5)
        cap.wait_for_calibration()  # the views and their figures settle: the page stops redrawing them
        time.sleep(1.0)
        kept = int(driver.find_element("id", "kept").text)
        thumbs = driver.execute_script("return Array.from(document.querySelectorAll('#thumbs .thumb img'))"
                                       ".map(i => i.complete && i.naturalWidth > 0)")
        assert len(thumbs) == kept == len(cap.session) and all(thumbs)
        for k in range(kept):
            el = f"document.querySelectorAll('#thumbs .thumb img')[{k}]"
            driver.execute_script(f"{el}.scrollIntoView()")
            shot = _shot(driver)
            tx, ty, tw, th = _rect(driver, el)
            crop = shot[max(ty, 0) : ty + th, max(tx, 0) : tx + tw]
            assert tw > 100 and th > 50 and crop.size > 0 and crop.std() > 20, "each thumbnail shows its view"
        driver.execute_script("document.getElementById('map').scrollIntoView()")
        shot = _shot(driver)
        mx, my, mw, mh = _rect(driver, "document.getElementById('map')")
        assert mw >= 320 and shot[my : my + mh, mx : mx + mw].std() > 10, "the uncertainty map is drawn"
        dropped = cap.session.views[1].index
        driver.execute_script(f"document.querySelector('#thumbs .thumb[data-view=\"{dropped}\"] .drop').click()")
        assert _wait(lambda: len(driver.find_elements("css selector", "#thumbs .thumb")) == kept - 1)
        assert int(driver.find_element("id", "kept").text) == kept - 1 == len(cap.session)
        assert dropped not in [v.index for v in cap.session.views]
        shot = os.environ.get("EPIPOLAR_CAPTURE_SCREENSHOT")
        if shot:  # the page as the README shows it: the person following the ghost
            follow.set()
            driver.execute_script("window.scrollTo(0, 0)")
            time.sleep(1.5)
            driver.save_screenshot(shot)
        driver.find_element("id", "finish").click()
        loop.join(10.0)
        assert not loop.is_alive()
    cap.close()
