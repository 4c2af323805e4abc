"""The reports in a real browser: headless Chromium opens each from file://, offline.

Needs Debian's ``chromium`` and ``chromium-driver`` (``make test`` installs them when it runs
as root with apt-get) and selenium (the ``test`` extra). Without them the test skips and
says which is missing.
"""

from __future__ import annotations

import cv2
import pytest

from conftest import chromium_driver
from test_report import built

REPORTS = ("camera", "rig", "depth")
VIEWERS = {"camera": 1, "rig": 2, "depth": 1}  # interactive 3-D views: board poses (per camera), point cloud


@pytest.fixture(scope="module")
def driver():
    d = chromium_driver("1200,900")
    yield d
    d.quit()


@pytest.mark.parametrize("name", REPORTS)
def test_report_loads_offline_without_errors(name, driver, tmp_path_factory, tmp_path):
    path = built(tmp_path_factory)[name]
    from selenium.webdriver.support.ui import WebDriverWait

    driver.get(path.resolve().as_uri())
    # a large report can still be parsing when get() returns on a loaded machine: wait for it, boundedly
    WebDriverWait(driver, 60).until(lambda d: d.execute_script("return document.readyState") == "complete")
    severe = [entry for entry in driver.get_log("browser") if entry["level"] == "SEVERE"]
    assert severe == [], f"console errors in the {name} report: {severe}"
    widths = driver.execute_script("return Array.from(document.images).map(i => i.complete ? i.naturalWidth : 0)")
    assert widths and all(w > 0 for w in widths), f"{widths.count(0)} of {len(widths)} images did not load"
    assert driver.execute_script("return document.getElementById('verdict').offsetTop") < \
        driver.execute_script("return document.querySelectorAll('section')[1].offsetTop"), "the verdict comes first"
    # the interactive 3-D views drew something: some canvas pixel is not transparent
    drawn = driver.execute_script("""
        return Array.from(document.querySelectorAll('canvas.v3d')).map(c => {
            const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
            for (let i = 3; i < d.length; i += 4) if (d[i] > 0) return true;
            return false; });""")
    assert len(drawn) == VIEWERS[name] and all(drawn)
    height = driver.execute_script("return document.body.scrollHeight")
    driver.set_window_size(1200, min(int(height) + 100, 16000))
    shot = tmp_path / f"{name}_report.png"
    assert driver.save_screenshot(str(shot))
    image = cv2.imread(str(shot))
    assert image is not None and image.shape[1] >= 1000
