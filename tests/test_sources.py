import io

import cv2
import numpy as np
import pytest
from PIL import Image

from epipolar.core.errors import InputError
from epipolar.sources.frames import ImageFilesSource, VideoSource, open_source
from epipolar.sources.images import collect_images, read_image


def _png(path, value=100, shape=(40, 60)):
    cv2.imwrite(str(path), np.full(shape, value, np.uint8))
    return path


def test_read_image_reports_instead_of_raising(tmp_path):
    assert read_image(tmp_path / "missing.png").error.startswith("cannot read the file")
    (tmp_path / "empty.png").write_bytes(b"")
    assert read_image(tmp_path / "empty.png").error == "the file is empty"
    (tmp_path / "junk.png").write_bytes(b"not an image at all")
    assert "can decode (unknown format or corrupt)" in read_image(tmp_path / "junk.png").error
    ok, jpg = cv2.imencode(".jpg", np.zeros((50, 50), np.uint8))
    (tmp_path / "cut.jpg").write_bytes(jpg.tobytes()[: len(jpg) // 2])
    assert "truncated" in read_image(tmp_path / "cut.jpg").error
    good = read_image(_png(tmp_path / "ok.png"))
    assert good.error is None and good.image.shape == (40, 60) and good.sha1


def test_exif_orientation_is_reported_not_applied(tmp_path):
    im = Image.fromarray(np.zeros((30, 80), np.uint8))
    exif = Image.Exif()
    exif[0x0112] = 6  # "rotate 90° clockwise"
    buf = io.BytesIO()
    im.save(buf, format="JPEG", exif=exif)
    (tmp_path / "rot.jpg").write_bytes(buf.getvalue())
    r = read_image(tmp_path / "rot.jpg")
    assert r.exif_orientation == 6
    assert r.image.shape == (30, 80)  # as stored, not rotated to 80x30


def test_collect_images_orders_naturally_and_refuses_nothing(tmp_path):
    for name in ("img10.png", "img2.png", "img1.png"):
        _png(tmp_path / name)
    (tmp_path / "notes.txt").write_text("x")
    assert [p.name for p in collect_images([tmp_path])] == ["img1.png", "img2.png", "img10.png"]
    assert [p.name for p in collect_images([str(tmp_path / "img1*.png")])] == ["img1.png", "img10.png"]
    with pytest.raises(InputError, match="no such file or folder"):
        collect_images([tmp_path / "nope"])
    with pytest.raises(InputError, match="matches no files"):
        collect_images([str(tmp_path / "*.jpg")])
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="holds no images"):
        collect_images([tmp_path / "empty"])
    with pytest.raises(InputError, match="no images given"):
        collect_images([])


def test_a_folder_says_what_it_does_not_read(tmp_path, caplog):
    """A broken link and a subfolder were skipped without a word: the link is now an image whose
    outcome says it is broken, and the subfolders are named in a warning."""
    _png(tmp_path / "img1.png")
    (tmp_path / "img3.png").symlink_to(tmp_path / "gone.png")
    for name in ("rejected", "old"):
        (tmp_path / name).mkdir()
        _png(tmp_path / name / "img2.png")
    with caplog.at_level("WARNING", logger="epipolar.sources.images"):
        found = collect_images([tmp_path])
    assert [p.name for p in found] == ["img1.png", "img3.png"]
    assert [r.getMessage() for r in caplog.records] == [
        f"{tmp_path}: 2 subfolders not read (old, rejected); give a subfolder as its own argument to use its images"]
    r = read_image(found[1])
    assert r.image is None and r.error == f"a broken link (to {str(tmp_path / 'gone.png')!r}, which does not exist)"
    assert [p.name for p in collect_images([str(tmp_path / "img*.png")])] == ["img1.png", "img3.png"]
    assert [p.name for p in collect_images([tmp_path / "img3.png"])] == ["img3.png"]


def test_image_files_source_skips_unreadable(tmp_path):
    a = _png(tmp_path / "a.png", 10)
    (tmp_path / "b.png").write_bytes(b"junk")
    c = _png(tmp_path / "c.png", 30)
    with ImageFilesSource([a, tmp_path / "b.png", c]) as src:
        frames = list(src)
    assert [int(f.image[0, 0]) for f in frames] == [10, 30] and [f.index for f in frames] == [0, 2]
    assert src.skipped[0][0].endswith("b.png")


def test_video_source_reads_frames_and_ends(tmp_path):
    path = tmp_path / "v.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
    for k in range(5):
        writer.write(np.full((48, 64, 3), 40 * k, np.uint8))
    writer.release()
    with open_source(str(path)) as src:
        assert isinstance(src, VideoSource)
        frames = list(src)
    assert len(frames) == 5 and frames[0].image.shape == (48, 64)
    assert frames[3].timestamp_s == pytest.approx(0.3, abs=0.05)
    with pytest.raises(InputError, match="cannot be opened"):
        VideoSource(str(tmp_path / "missing.avi"))
