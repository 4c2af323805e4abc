"""Reports: the sections and figures of each, every image decodes, one file with nothing outside it."""

from __future__ import annotations

import base64
import dataclasses
import json
import math
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from numpy.testing import assert_allclose

from epipolar.cli import main
from epipolar.core.camera import CameraModel, ImageSize, LensModel
from epipolar.core.errors import InputError
from epipolar.io.camera_file import load_calibration, save_camera
from epipolar.io.rig_file import load_stereo_calibration, save_rig
from epipolar.report import plots
from epipolar.report.camera import camera_report
from epipolar.report.depth import depth_report
from epipolar.report.html import write_report
from epipolar.report.rig import matched_corners, rig_report
from epipolar.synth.calibration_sets import render_calibration_set
from epipolar.synth.cameras import demo_camera, demo_rig
from epipolar.synth.options import RenderOptions
from epipolar.synth.scenes import depth_scene
from epipolar.synth.stereo_sets import render_stereo_set
from epipolar.synth.trace import render_scene
from epipolar.targets.board import parse_board

BOARD = "chessboard:9x6:20mm"
_BUILT: dict = {}

CAMERA_SECTIONS = ("verdict", "parameters", "views", "coverage", "uncertainty", "residuals", "distortion", "poses",
                   "thumbnails")
RIG_SECTIONS = ("verdict", "pose", "errors", "pairs", "rectified", "depth-uncertainty", "left-camera", "right-camera")
DEPTH_SECTIONS = ("verdict", "maps", "valid", "sectors", "cloud", "summary")


def built(tmp_path_factory) -> dict:
    """The three reports made through the CLI (--report), once per session; the browser test shares them."""
    if _BUILT:
        return _BUILT
    root = tmp_path_factory.mktemp("reports")
    board = parse_board(BOARD)
    mono = render_calibration_set(demo_camera("standard", image_size=ImageSize(640, 480)), board, root / "mono",
                                  n_views=9, seed=3, options=RenderOptions(noise_sigma=1.0))
    assert main(["calibrate", "--board", BOARD, "-o", str(root / "camera.json"), str(mono.folder), "--workers", "2",
                 "--report", str(root / "camera.html")]) == 0
    stereo = render_stereo_set(demo_rig("standard", image_size=ImageSize(640, 480)), board, root / "stereo",
                               n_pairs=8, seed=5, options=RenderOptions(noise_sigma=1.0))
    assert main(["calibrate-stereo", "--board", BOARD, "-o", str(root / "rig.json"), "--left",
                 str(stereo.folder / "left_*.png"), "--right", str(stereo.folder / "right_*.png"), "--workers", "2",
                 "--report", str(root / "rig.html")]) == 0
    rig = demo_rig(image_size=ImageSize(320, 240))
    scene = depth_scene(rig, ranges_m=(1, 2, 4, 8))
    cv2.imwrite(str(root / "left.png"), render_scene(rig.left, scene, color=True))
    cv2.imwrite(str(root / "right.png"), render_scene(rig.right, scene, camera_from_scene=rig.right_from_left,
                                                      color=True))
    save_rig(root / "bare_rig.json", rig)
    assert main(["depth", "--rig", str(root / "bare_rig.json"), str(root / "left.png"), str(root / "right.png"),
                 "-o", str(root / "depth"), "--range", "80cm..12m", "--report", str(root / "depth.html")]) == 0
    _BUILT.update(root=root, mono=mono, stereo=stereo, depth_rig=rig,
                  camera=root / "camera.html", rig=root / "rig.html", depth=root / "depth.html")
    return _BUILT


@pytest.fixture(scope="module")
def reports(tmp_path_factory) -> dict:
    return built(tmp_path_factory)


# --- what every report must be ----------------------------------------------------------------

def section_ids(html: str) -> list[str]:
    return re.findall(r'<section id="([^"]+)"', html)


def top_level(ids: list[str]) -> list[str]:
    """The rig report's own sections (each camera's sections nest under left-camera / right-camera)."""
    return [i for i in ids if not re.match(r"(left|right)-(?!camera$)", i)]


def images(html: str) -> list[np.ndarray]:
    """Every <img> of the page, decoded; fails on any image that is not an embedded PNG."""
    out = []
    for src in re.findall(r'<img [^>]*src="([^"]*)"', html):
        assert src.startswith("data:image/png;base64,"), f"image not embedded: {src[:60]!r}"
        data = np.frombuffer(base64.b64decode(src.split(",", 1)[1], validate=True), dtype=np.uint8)
        image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
        assert image is not None and image.size > 0, "an embedded image does not decode"
        out.append(image)
    return out


def assert_self_contained(html: str) -> None:
    """One file: no src/href leaves it, no stylesheet, script or font is fetched."""
    assert html.startswith("<!DOCTYPE html>") and html.rstrip().endswith("</html>")
    for value in re.findall(r'(?<![\w-])(?:src|href)\s*=\s*["\']([^"\']*)["\']', html, flags=re.IGNORECASE):
        assert not value.lower().startswith(("http", "//", "file:")) and "://" not in value
        assert value.startswith(("data:image/png;base64,", "#")), f"external reference {value[:60]!r}"
    text = re.sub(r"data:image/png;base64,[A-Za-z0-9+/=]+", "", html)  # base64 may spell anything
    assert "http" not in text.lower() and "//" not in text.replace("<\\/", "").replace("</", "")
    assert not re.search(r"<link|@import|url\(|<iframe|<object|<embed", text, flags=re.IGNORECASE)


def test_camera_report_holds_every_section_and_figure(reports):
    html = reports["camera"].read_text()
    ids = section_ids(html)
    assert ids == list(CAMERA_SECTIONS), "the verdict comes first, then the figures behind it"
    assert_self_contained(html)
    imgs = images(html)
    calib = load_calibration(reports["root"] / "camera.json")
    # 7 figures (views, coverage, projection uncertainty, residual vectors, residual/radius, distortion, poses)
    # + one thumbnail per view
    assert len(imgs) == 7 + len(calib.views)
    thumbs = [im for im in imgs if im.shape[1] == 240]
    assert len(thumbs) == len(calib.views) and thumbs[0].shape[0] == 180  # 640x480 -> 240x180
    verdict = html[html.index('id="verdict"'):html.index('id="parameters"')]
    assert f'v-{calib.verdict.value}' in verdict
    for reason in calib.reasons:
        assert reason.message.replace("'", "&#x27;").replace('"', "&quot;") in verdict
    assert f"{calib.camera.fx:.3f}" in html and f"{calib.K_std[0, 0]:.3f}" in html
    assert 'class="v3d"' in html  # the interactive pose view


def test_rig_report_holds_both_cameras_and_the_stereo_figures(reports):
    html = reports["rig"].read_text()
    ids = section_ids(html)
    assert top_level(ids) == list(RIG_SECTIONS)
    for side in ("left", "right"):
        for name in CAMERA_SECTIONS:
            assert f"{side}-{name}" in ids
    assert len(ids) == len(set(ids)), "section ids are unique"
    assert_self_contained(html)
    imgs = images(html)
    calib = load_stereo_calibration(reports["root"] / "rig.json")
    n_views = len(calib.left_calibration.views) + len(calib.right_calibration.views)
    # rig, 2 histograms, rectified pair, depth curve + per camera 7 figures (and the map of the camera as the
    # rig solve left it, whose figures the rig's verdict grades) + thumbnails
    in_rig = sum(getattr(calib, f"{side}_uncertainty") is not None for side in ("left", "right"))
    assert in_rig == 2
    assert len(imgs) == 5 + 14 + in_rig + n_views
    assert any(im.shape[1] == 2 * 640 and im.shape[0] == 480 for im in imgs), "the rectified pair, side by side"
    assert f"{1000 * calib.rig.baseline_m:.3f} mm" in html


def test_histograms_measure_what_the_calibration_reports(reports):
    calib = load_stereo_calibration(reports["root"] / "rig.json")
    matched = matched_corners(calib)
    assert len(matched) == calib.n_used
    from epipolar.stereo.epipolar import epipolar_distances
    from epipolar.stereo.rectification import rectified_offsets

    lp, rp = np.vstack([m[1] for m in matched]), np.vstack([m[2] for m in matched])
    vert = np.abs(rectified_offsets(calib.rig, calib.rectification, lp, rp))
    epi = epipolar_distances(calib.rig, lp, rp)
    # the same corners and the same measures as the calibration's summary; it may drop outlier corners,
    # which moves a median of ~0.05 px by far less than 0.02 px
    assert_allclose(np.median(vert), calib.vertical_error_px.median, atol=0.02)
    assert_allclose(np.median(epi), calib.epipolar_error_px.median, atol=0.02)


def test_depth_report_holds_maps_sectors_and_cloud(reports):
    html = reports["depth"].read_text()
    assert section_ids(html) == list(DEPTH_SECTIONS)
    assert_self_contained(html)
    imgs = images(html)
    assert len(imgs) == 5  # disparity, depth (with colour bars), measured mask, sectors, cloud
    assert imgs[0].shape[0] == 240 and imgs[0].shape[1] > 320, "the colour bar is beside the map"
    measured = cv2.imread(str(reports["root"] / "depth" / "measured.png"), cv2.IMREAD_UNCHANGED) == 255
    assert f"<td>measured</td><td class=\"text\">{100 * measured.mean():.1f} %</td>" in html
    sectors_table = html[html.index('id="sectors"'):html.index('id="cloud"')]
    assert sectors_table.count("<tr>") == 1 + 9  # header + the default 9 sectors
    assert "no calibration record" in html  # a bare rig: its quality is not known, and the report says so


def test_report_command_on_camera_and_rig_files(reports, tmp_path, capsys):
    root = reports["root"]
    assert main(["report", str(root / "camera.json"), "-o", str(tmp_path / "c.html")]) == 0
    assert "wrote" in capsys.readouterr().out
    html = (tmp_path / "c.html").read_text()
    assert section_ids(html) == list(CAMERA_SECTIONS) and "not found" not in html
    assert main(["report", str(root / "rig.json"), "--images", str(reports["stereo"].folder),
                 "-o", str(tmp_path / "r.html")]) == 0
    html = (tmp_path / "r.html").read_text()
    assert top_level(section_ids(html)) == list(RIG_SECTIONS)
    assert_self_contained(html)
    images(html)


def test_files_without_a_record_get_what_they_have(reports, tmp_path):
    root = reports["root"]
    cam = demo_camera("standard", image_size=ImageSize(640, 480))
    save_camera(tmp_path / "bare.json", cam)
    assert main(["report", str(tmp_path / "bare.json"), "-o", str(tmp_path / "bare.html")]) == 0
    html = (tmp_path / "bare.html").read_text()
    assert section_ids(html) == ["verdict", "parameters", "distortion"]
    assert "no verdict" in html and "Missing from this file" in html
    assert len(images(html)) == 1
    assert main(["report", str(root / "bare_rig.json"), "-o", str(tmp_path / "bare_rig.html")]) == 0
    html = (tmp_path / "bare_rig.html").read_text()
    assert section_ids(html)[:2] == ["verdict", "pose"] and "no calibration record" in html
    assert "left-distortion" in section_ids(html) and "left-views" not in section_ids(html)
    assert_self_contained(html)
    images(html)


def test_report_command_errors(reports, tmp_path, capsys):
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"format": "something.else/1"}))
    assert main(["report", str(other), "-o", str(tmp_path / "x.html")]) == 1
    assert "format is 'something.else/1'" in capsys.readouterr().err
    assert main(["report", str(tmp_path / "missing.json"), "-o", str(tmp_path / "x.html")]) == 1
    assert "no such file" in capsys.readouterr().err
    assert main(["report", str(reports["root"] / "camera.json")]) == 2  # -o is required
    assert not (tmp_path / "x.html").exists()


def test_thumbnails_found_through_images_folders_and_missing_ones_said(reports, tmp_path):
    calib = load_calibration(reports["root"] / "camera.json")
    moved = dataclasses.replace(calib, views=tuple(dataclasses.replace(v, name=f"/nowhere/{Path(v.name).name}")
                                                   for v in calib.views))
    html = camera_report(moved, images=[reports["mono"].folder])
    assert len(images(html)) == 7 + len(calib.views) and "not found" not in html
    html = camera_report(moved)
    assert len(images(html)) == 7 and f"{len(calib.views)} image(s) not found" in html


def test_text_from_files_is_escaped(reports):
    calib = load_calibration(reports["root"] / "camera.json")
    view = dataclasses.replace(calib.views[0], used=False, reason='<script>alert("x")</script>',
                               name="<i>view&1.png")
    html = camera_report(dataclasses.replace(calib, views=(view, *calib.views[1:])), title="A & B")
    assert "<script>alert" not in html and "&lt;script&gt;alert(&quot;x&quot;)" in html
    assert "&lt;i&gt;view&amp;1.png" in html and "<title>A &amp; B</title>" in html


def test_write_report_is_atomic_and_checks_its_input(tmp_path):
    path = write_report(tmp_path / "sub" / "r.html", "<!DOCTYPE html><html></html>")
    assert path.read_text() == "<!DOCTYPE html><html></html>"
    with pytest.raises(InputError, match="html: expected the report's text, got bytes"):
        write_report(tmp_path / "r.html", b"<html>")


def test_wrong_result_types_are_refused():
    with pytest.raises(InputError, match="the camera report: expected a CameraModel or a MonoCalibration, got str"):
        camera_report("camera.json")
    with pytest.raises(InputError, match="the rig report: expected a StereoRig or a StereoCalibration, got int"):
        rig_report(3)
    with pytest.raises(InputError, match="the depth report needs a DepthFrame, got dict"):
        depth_report({})
    with pytest.raises(InputError, match=r"image: expected an \(H, W\) or \(H, W, C\) array, got list"):
        plots.thumbnail([[0]], None)


def test_distortion_field_is_zero_without_distortion_and_grows_outwards():
    size = ImageSize(640, 480)
    K = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])
    flat = CameraModel(size, LensModel.STANDARD, K, np.zeros(5))
    _, _, shift = plots.distortion_shift_px(flat, step_px=32)
    assert_allclose(shift, 0.0, atol=1e-6)  # undistorting a distortion-free camera moves nothing
    barrel = CameraModel(size, LensModel.STANDARD, K, np.array([-0.2, 0.0, 0.0, 0.0, 0.0]))
    xs, ys, shift = plots.distortion_shift_px(barrel, step_px=32)
    mag = np.hypot(shift[..., 0], shift[..., 1])
    # k1 < 0 (barrel): undistortion pushes pixels outwards, most at the image corners
    assert mag[0, 0] == mag.max()
    centre_row = mag[np.argmin(np.abs(ys - 239.5)), xs > 319.5]
    assert centre_row[0] < 0.5 and np.all(np.diff(centre_row) > 0)  # grows from the centre outwards
    x = xs[0] - 319.5 + shift[0, 0, 0]
    assert x < xs[0] - 319.5  # the top-left pixel moves further left
    assert math.isfinite(float(mag.max()))


def test_fisheye_rig_without_record_reports_its_distortion_field():
    # a fisheye's image corners lie beyond its field: the field is drawn where it is finite
    html = rig_report(demo_rig("fisheye", image_size=ImageSize(640, 480)))
    ids = section_ids(html)
    assert top_level(ids) == ["verdict", "pose", "rectified", "depth-uncertainty", "left-camera", "right-camera"]
    assert len(images(html)) == 3  # the rig, and each camera's distortion field
    assert_self_contained(html)


# --- an imported rectified rig, and one severity per reason (issue 16) ----------------------------

def _reasons(html: str) -> list[tuple[str, str]]:
    """``(severity, message)`` of every reason listed in a report."""
    import html as _html

    found = re.findall(r'<li class="sev-(\w+)"><span class="sev">\w+</span>(.*?)</li>', html, re.S)
    return [(sev, _html.unescape(re.sub(r"<[^>]+>", "", text)).strip()) for sev, text in found]


def test_imported_rectified_rig_reports_no_noise_and_no_rectification_it_never_had():
    from epipolar.stereo.rectification import rectified_pair

    K0 = np.array([[1038.018, 0, 322.037], [0, 1038.018, 243.393], [0, 0, 1]])
    K1 = np.array([[1038.018, 0, 375.308], [0, 1038.018, 243.393], [0, 0, 1]])
    rig, rect = rectified_pair(ImageSize(718, 496), K0, K1, 0.176252, doffs_px=53.271)  # Middlebury's Adirondack
    html = rig_report(rig, rectification=rect)
    assert "none needed: the images come rectified (as imported), horizontal" in html
    assert "alpha nan" not in html
    assert html.count("No distortion: every coefficient of this camera") == 2
    assert len(images(html)) == 1  # the rig only: no distortion field of round-off noise


def test_a_reason_has_one_severity_everywhere_in_a_rig_report(reports):
    from epipolar.calibration.grading import grade_calibration
    from epipolar.core.quality import Reason, Severity

    calib = load_stereo_calibration(reports["root"] / "rig.json")
    note = "the board was blurred in 3 views (edge width above 4 px): hold it still"
    left = dataclasses.replace(calib.left_calibration,
                               reasons=(*calib.left_calibration.reasons, Reason("blurred", Severity.WARNING, note)))
    # the rig is graded with each camera's findings at their own severity (issue 22: they were notes)
    graded = grade_calibration(dataclasses.replace(calib, left_calibration=left))
    assert Reason("left-blurred", Severity.WARNING, f"left camera: {note}") in graded.reasons
    assert graded.verdict.rank >= left.verdict.worst(Severity.WARNING.verdict).rank
    html = rig_report(graded)
    seen = {sev for sev, text in _reasons(html) if text.endswith(note)}
    assert seen == {"warning"}  # the rig's verdict and the left camera's section say the same
    assert "at their own severity" in html
    assert ("warning", note) in _reasons(camera_report(left))


def test_board_pose_figure_tick_labels_do_not_overlap(reports):
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = plots.board_poses_figure(load_calibration(reports["root"] / "camera.json"))
    FigureCanvasAgg(fig).draw()
    renderer = fig.canvas.get_renderer()
    ax = fig.axes[0]
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        boxes = [t.get_window_extent(renderer) for t in axis.get_ticklabels() if t.get_visible() and t.get_text()]
        assert len(boxes) >= 2
        assert not any(a.overlaps(b) for i, a in enumerate(boxes) for b in boxes[i + 1:])
