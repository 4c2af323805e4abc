"""Shared fixtures: a seeded rng, and the path to the real data sets (skip when absent); and
:func:`edited`, a copy of a file's content with one field changed, for the readers' error tests, and
:func:`truth_detections`, a board's true corners with noise.

The data sets are looked for in ``$EPIPOLAR_DATA`` when it is set, else in ``../shared/data``
beside the repository (docs/data.md lists them).
"""

from __future__ import annotations

import copy
import functools
import math
import os
from pathlib import Path

# Two test workers share two cores (make test runs pytest -n 2): each keeps to one thread of
# BLAS and of OpenCV, so they do not fight over the cores (set before numpy and cv2 load).
if os.environ.get("PYTEST_XDIST_WORKER"):
    for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_name, "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

if os.environ.get("PYTEST_XDIST_WORKER"):
    cv2.setNumThreads(1)

DATA = Path(os.environ.get("EPIPOLAR_DATA") or Path(__file__).resolve().parents[1].parent / "shared" / "data")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)


@pytest.fixture
def shared_data() -> Path:
    if not DATA.is_dir():
        pytest.skip(f"real data sets not present at {DATA} (set EPIPOLAR_DATA to their folder)")
    return DATA


#: As the value given to :func:`edited`: the field is removed.
DELETE = object()


def edited(data: dict, keys: tuple, value) -> dict:
    """A deep copy of ``data`` with the field at ``keys`` set to ``value`` (a callable: applied to the
    field's value; :data:`DELETE`: removed)."""
    out = copy.deepcopy(data)
    target = out
    for key in keys[:-1]:
        target = target[key]
    if value is DELETE:
        del target[keys[-1]]
    elif callable(value):
        target[keys[-1]] = value(target[keys[-1]])
    else:
        target[keys[-1]] = value
    return out


def truth_detections(camera, board, poses, rng: np.random.Generator, noise_px: float) -> list:
    """Found detections of ``board`` at ``poses`` (``view_00.png``, ...): its true corners in ``camera`` plus
    N(0, noise_px²) per axis, drawn from ``rng`` view by view."""
    from epipolar.detection.types import Detection, DetectionStatus
    from epipolar.synth.boards import board_corners_px

    out = []
    for k, pose in enumerate(poses):
        ids, px = board_corners_px(camera, board, pose)
        out.append(Detection(name=f"view_{k:02d}.png", status=DetectionStatus.FOUND, image_size=camera.image_size,
                             ids=ids, corners_px=px + rng.normal(0.0, noise_px, px.shape), detector="classic",
                             sharpness_px=2.0))
    return out


def refusing(write, name: str):
    """``write(path, data)`` that fails with EACCES for the file called ``name``, for the write-error tests."""
    def refuse(path, data):
        if path.name == name:
            raise PermissionError(13, "Permission denied")
        return write(path, data)
    return refuse


def set_argument_cases(pose, n_name: str, what: str) -> list[tuple[dict, str]]:
    """The argument errors every synthetic-set renderer shares (its seed, count, poses and options), as
    ``(keyword arguments, message pattern)``; ``n_name`` is the count's keyword, ``what`` what it counts."""
    return [
        ({"seed": -1}, "seed: expected a non-negative integer, got -1"),
        ({n_name: 0}, f"{n_name}: expected a positive number of {what}, got 0"),
        ({n_name: 2, "poses": [pose]}, f"{n_name}: 2 does not match the 1 poses given"),
        ({"poses": []}, "poses: expected at least one pose, got none"),
        ({"poses": [pose, "pose"]}, r"poses\[1\]: expected a Pose, got str"),
        ({"options": None}, "options: expected a RenderOptions, got NoneType"),
    ]


def assert_refuses_writes(monkeypatch, names, render) -> None:
    """``render()`` fails naming each file of ``names`` when that one cannot be written (every set
    writes through ``calibration_sets.write_set_file``)."""
    from epipolar.core.errors import InputError
    from epipolar.synth import calibration_sets

    original = calibration_sets.atomic_write_bytes
    for name in names:
        monkeypatch.setattr(calibration_sets, "atomic_write_bytes", refusing(original, name))
        with pytest.raises(InputError, match=f"cannot write {name} \\(Permission denied\\)"):
            render()
    monkeypatch.setattr(calibration_sets, "atomic_write_bytes", original)


def refusal(read, path: Path, content: bytes | str, match: str) -> str:
    """The message of the FileFormatError (matching ``match``) that ``read(path)`` raises once ``content``
    is written to ``path``, for the caller to check that it names the file."""
    from epipolar.core.errors import FileFormatError

    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    with pytest.raises(FileFormatError, match=match) as info:
        read(path)
    return str(info.value)


def write_file(tmp_path: Path, name: str, text: str) -> Path:
    """``text`` written to ``tmp_path / name``; returns the path."""
    path = tmp_path / name
    path.write_text(text)
    return path


def png_file(path: Path, array: np.ndarray) -> Path:
    """``array`` written to ``path`` as a PNG; returns the path."""
    ok, data = cv2.imencode(".png", array)
    assert ok
    path.write_bytes(data.tobytes())
    return path


def rotation_between_deg(a, b) -> float:
    """The angle of the rotation between two poses' rotations, degrees."""
    from epipolar.core.geometry import Pose

    return math.degrees(Pose(a.R @ b.R.T, np.zeros(3)).angle)


def assert_optional_equal(a, b) -> None:
    """Both None, or both the same numbers exactly (NaN equal to NaN)."""
    from numpy.testing import assert_allclose

    assert (a is None) == (b is None)
    assert_allclose(np.nan if a is None else a, np.nan if b is None else b, equal_nan=True, rtol=0, atol=0)


@functools.cache
def camera(model: str = "standard", size=None):
    """The demo camera of lens ``model`` at ``size`` (default 640x480), made once a session."""
    from epipolar.core.camera import ImageSize, LensModel
    from epipolar.synth.cameras import demo_camera

    return demo_camera(LensModel(model), image_size=ImageSize(640, 480) if size is None else size)


@functools.cache
def poses(model: str, spec: str, n: int, seed: int, size=None, max_tilt_deg: float = 50.0):
    """``n`` random poses of the board ``spec`` that :func:`camera` sees (seeded), made once a session."""
    from epipolar.synth.boards import random_board_poses
    from epipolar.targets.board import parse_board

    return tuple(random_board_poses(camera(model, size), parse_board(spec), n, rng=np.random.default_rng(seed),
                                    max_tilt_deg=max_tilt_deg))


def facing(distance_m: float, centre_b, *, roll_deg: float = 0.0, tilt_deg: float = 0.0):
    """A pose putting board point ``centre_b`` on the optical axis at ``distance_m``."""
    from epipolar.core.geometry import Pose, rotation_about

    R = rotation_about([1.0, 0.3, 0.0], math.radians(tilt_deg)) @ rotation_about([0, 0, 1], math.radians(roll_deg))
    return Pose(R, np.array([0.0, 0.0, distance_m]) - R @ np.asarray(centre_b, dtype=float))


def data_dir(name: str) -> Path:
    """A data set folder under ../shared/data, or skip the test with the reason."""
    path = DATA / name
    if not path.is_dir():
        pytest.skip(f"real data set {name!r} not present at {path} (set EPIPOLAR_DATA to the data folder)")
    return path


def _chromium() -> str | None:
    import shutil

    for name in ("chromium", "chromium-browser"):
        path = shutil.which(name)
        if path:
            return path
    return None


def chromium_driver(window_size: str = "1200,900"):
    """A headless Chromium driven by Debian's chromium-driver, or skip saying what is missing.

    ``make test`` installs no system packages; ``.ci/run`` installs ``chromium`` and
    ``chromium-driver`` where it can (root with apt-get). The driver binary is given to
    selenium, so it never looks for (or downloads) one.
    Call :meth:`quit` on the result.
    """
    import shutil

    browser, chromedriver = _chromium(), shutil.which("chromedriver")
    if browser is None or chromedriver is None:
        missing = " and ".join(n for n, p in (("chromium", browser), ("chromedriver", chromedriver)) if p is None)
        pytest.skip(f"{missing} not found on PATH: install Debian's chromium and chromium-driver "
                    "(apt-get install chromium chromium-driver; .ci/run does so where it can)")
    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed (pip install '.[test]')")
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    options = Options()
    options.binary_location = browser
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                f"--window-size={window_size}", "--disable-background-networking", "--no-first-run"):
        options.add_argument(arg)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    return webdriver.Chrome(service=Service(chromedriver), options=options)
