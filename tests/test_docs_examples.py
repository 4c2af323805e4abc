"""The Python examples of README.md and docs/*.md run as written.

Every ```python block is executed in a folder that holds what the examples name (``photos/``,
``camera.json``, ``friday.json``, ``rig.json``, ``drive/left`` and ``drive/right``), all rendered
by the synthetic world. A block that needs something else fails here, so the docs stay true.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest

from epipolar.calibration.mono import CalibrationOptions, calibrate_camera
from epipolar.core.camera import ImageSize
from epipolar.detection.detect import detect_images
from epipolar.io.camera_file import save_camera
from epipolar.io.rig_file import save_rig
from epipolar.sources.images import collect_images
from epipolar.synth import calibration_sets, cameras
from epipolar.synth.drive import render_drive
from epipolar.targets.board import parse_board

ROOT = Path(__file__).resolve().parents[1]
FENCE = re.compile(r"^```python\n(.*?)^```", re.S | re.M)


def _blocks() -> list[tuple[str, str]]:
    found = []
    for path in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        text = path.read_text(encoding="utf-8")
        for m in FENCE.finditer(text):
            line = text.count("\n", 0, m.start()) + 1
            found.append((f"{path.relative_to(ROOT)}:{line}", m.group(1)))
    return found


BLOCKS = _blocks()

@pytest.fixture(scope="module")
def world(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("docs")
    board = parse_board("chessboard:9x6:25mm")
    camera = cameras.demo_camera(image_size=ImageSize(640, 480))
    for name, seed in (("photos", 3), ("friday", 4)):
        calibration_sets.render_calibration_set(camera, board, root / name, n_views=12, seed=seed)
    for name, folder in (("camera.json", "photos"), ("friday.json", "friday")):
        detections = detect_images(collect_images([str(root / folder)]), board)
        save_camera(root / name, calibrate_camera(detections, board, options=CalibrationOptions(model="standard")))
    shutil.rmtree(root / "friday")
    rig = cameras.demo_rig(image_size=ImageSize(320, 240))
    save_rig(root / "rig.json", rig)
    render_drive(rig, root / "drive", n_frames=4)
    return root


def test_the_docs_have_python_examples():
    names = [name for name, _ in BLOCKS]
    assert any(n.startswith("README.md:") for n in names) and any(n.startswith("docs/") for n in names), names


@pytest.mark.parametrize("code", [code for _, code in BLOCKS], ids=[name for name, _ in BLOCKS])
def test_the_example_runs_as_written(code, world, tmp_path, monkeypatch):
    folder = tmp_path / "here"
    shutil.copytree(world, folder)
    monkeypatch.chdir(folder)
    namespace: dict = {"__name__": "docs_example"}
    exec(compile(code, "example", "exec"), namespace)
    if "point_at" in code:  # the README's depth example: a pixel that has a measurement
        point = namespace["p"]
        assert point.measured and 1.0 < point.z_m < 10.0 and 0 < point.sigma_m < 0.1 * point.z_m
    if "ep.calibrate_camera" in code:  # the README's library example: a camera file, and a good fit
        assert (folder / "camera.json").is_file() and namespace["calib"].rms_px < 0.5
