"""PFM, disparity, depth PNG and PLY files, and the false-colour picture."""

import math
import struct

import cv2
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from conftest import data_dir, png_file, refusal
from epipolar.core.errors import FileFormatError, InputError
from epipolar.depth.colour import colorize, nice_ticks
from epipolar.io.depth_files import (
    read_depth_png,
    read_disparity,
    read_pfm,
    read_ply,
    write_depth_png,
    write_pfm,
    write_ply,
)


# --- PFM -------------------------------------------------------------------------------
def test_pfm_grey_round_trip_with_nan_as_inf(tmp_path, rng):
    a = rng.normal(30, 10, (5, 7)).astype(np.float32)
    a[1, 2] = np.nan
    a[4, 6] = -3.5
    path = write_pfm(tmp_path / "d.pfm", a)
    data = path.read_bytes()
    assert data.startswith(b"Pf\n7 5\n-1.0\n")
    header = len(b"Pf\n7 5\n-1.0\n")
    assert len(data) == header + 5 * 7 * 4
    # stored bottom row first, little-endian
    assert struct.unpack("<f", data[header:header + 4])[0] == a[4, 0]
    back = read_pfm(path)
    assert back.dtype == np.float32 and back.shape == (5, 7)
    assert back[1, 2] == np.inf  # NaN is written as inf (Middlebury's "unknown")
    mask = np.isfinite(a)
    assert_array_equal(back[mask], a[mask])
    disp = read_disparity(path)
    assert np.isnan(disp[1, 2]) and np.count_nonzero(np.isnan(disp)) == 1
    assert_array_equal(disp[mask], a[mask])


def test_pfm_colour_round_trip(tmp_path, rng):
    a = rng.uniform(-1, 1, (4, 3, 3)).astype(np.float32)
    a[0, 0, 1] = np.nan
    path = write_pfm(tmp_path / "c.pfm", a)
    assert path.read_bytes().startswith(b"PF\n3 4\n-1.0\n")
    back = read_pfm(path)
    assert back.shape == (4, 3, 3) and back[0, 0, 1] == np.inf
    keep = np.isfinite(a)
    assert_array_equal(back[keep], a[keep])


def test_pfm_big_endian_scale_magnitude_not_applied(tmp_path):
    # a positive scale means big-endian; its magnitude (2.5) must not change the values
    rows = np.array([[1.0, 2.0], [3.0, 4.0]], dtype=">f4")
    path = tmp_path / "be.pfm"
    path.write_bytes(b"Pf\n2 2\n2.5\n" + rows[::-1].tobytes())
    assert_array_equal(read_pfm(path), [[1.0, 2.0], [3.0, 4.0]])


def test_pfm_header_on_separate_lines_and_crlf(tmp_path):
    path = tmp_path / "x.pfm"
    path.write_bytes(b"Pf\r\n2\n1\r\n-1\r\n" + np.array([5.0, 6.0], "<f4").tobytes())
    assert_array_equal(read_pfm(path), [[5.0, 6.0]])


@pytest.mark.parametrize(("content", "message"), [
    (b"P5\n2 2\n255\n" + bytes(4), "not a PFM file"),
    (b"Pf\nabc def\n-1\n" + bytes(16), "header is damaged"),
    (b"Pf\n0 2\n-1\n", "both must be positive"),
    (b"Pf\n2 2\n0\n" + bytes(16), "non-zero"),
    (b"Pf\n2 2\nx1\n" + bytes(16), "not a number"),
    (b"Pf\n2 2\n-1\n" + bytes(15), "truncated"),
    (b"Pf\n2 2\n-1\n" + bytes(20), "more than"),
    (b"PF\n2 2\n-1\n" + bytes(16), "truncated"),
    (b"", "not a PFM file"),
])
def test_pfm_bad_files_are_file_format_errors(tmp_path, content, message):
    assert "bad.pfm" in refusal(read_pfm, tmp_path / "bad.pfm", content, message)


def test_pfm_missing_file_and_folder_are_input_errors(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_pfm(tmp_path / "none.pfm")
    with pytest.raises(InputError, match="is a folder"):
        read_pfm(tmp_path)


def test_write_pfm_refuses_bad_arrays(tmp_path):
    with pytest.raises(InputError, match=r"\(H, W\) or \(H, W, 3\)"):
        write_pfm(tmp_path / "x.pfm", np.zeros((2, 2, 2)))
    with pytest.raises(InputError, match="empty"):
        write_pfm(tmp_path / "x.pfm", np.zeros((0, 3)))
    with pytest.raises(InputError, match="real numbers"):
        write_pfm(tmp_path / "x.pfm", np.array([["a", "b"]]))


def test_writers_create_missing_folders_like_io(tmp_path):
    # the same rule as epipolar.io's writers: missing parent folders are created
    write_pfm(tmp_path / "a" / "b" / "d.pfm", np.ones((2, 2)))
    write_depth_png(tmp_path / "c" / "depth.png", np.ones((2, 2)))
    write_ply(tmp_path / "e" / "cloud.ply", np.zeros((1, 3)))
    assert (tmp_path / "a" / "b" / "d.pfm").is_file()
    assert (tmp_path / "c" / "depth.png").is_file() and (tmp_path / "e" / "cloud.ply").is_file()
    with pytest.raises(InputError, match="it is a folder"):
        write_pfm(tmp_path / "a", np.ones((2, 2)))


# --- disparity -------------------------------------------------------------------------
def test_read_disparity_png_with_scale(tmp_path):
    raw = np.array([[0, 4, 8], [10, 255, 1]], np.uint8)
    path = png_file(tmp_path / "disp2.png", raw)
    d = read_disparity(path, scale=4)
    assert d.dtype == np.float32
    assert np.isnan(d[0, 0])
    assert_allclose(d[~np.isnan(d)], [1.0, 2.0, 2.5, 63.75, 0.25])
    raw16 = np.array([[0, 256 * 40 + 128]], np.uint16)
    d16 = read_disparity(png_file(tmp_path / "kitti.png", raw16), scale=256)
    assert np.isnan(d16[0, 0]) and d16[0, 1] == pytest.approx(40.5)


def test_read_disparity_png_scale_from_info_txt(tmp_path):
    (tmp_path / "info.txt").write_text("16\n15")
    path = png_file(tmp_path / "groundtruth.png", np.array([[0, 80, 224]], np.uint8))
    d = read_disparity(path)
    assert np.isnan(d[0, 0])
    assert_allclose(d[0, 1:], [5.0, 14.0])
    assert read_disparity(path, scale=8)[0, 2] == 28.0  # an explicit scale wins over info.txt


def test_read_disparity_png_grey_stored_as_rgb(tmp_path):
    grey = np.array([[0, 8], [16, 32]], np.uint8)
    path = png_file(tmp_path / "g.png", np.dstack([grey] * 3))
    assert_allclose(read_disparity(path, scale=8)[1], [2.0, 4.0])
    colour = np.dstack([grey, grey, grey + 1])
    with pytest.raises(FileFormatError, match="channels differ"):
        read_disparity(png_file(tmp_path / "c.png", colour), scale=8)


def test_read_disparity_png_without_scale_is_never_guessed(tmp_path):
    path = png_file(tmp_path / "disp2.png", np.array([[0, 40]], np.uint8))
    with pytest.raises(InputError) as info:
        read_disparity(path)
    text = str(info.value)
    assert "disp2.png" in text and "8-bit" in text and "never guessed" in text
    assert "x4" in text and "x16" in text and "x256" in text and "--gt-scale" in text
    with pytest.raises(InputError, match="16-bit"):
        read_disparity(png_file(tmp_path / "k.png", np.array([[0, 40]], np.uint16)))


def test_read_disparity_bad_info_txt_and_bad_scale(tmp_path):
    (tmp_path / "info.txt").write_text("sixteen\n")
    path = png_file(tmp_path / "gt.png", np.array([[1]], np.uint8))
    with pytest.raises(FileFormatError, match="info.txt"):
        read_disparity(path)
    for bad in (0, -2, math.nan, "x"):
        with pytest.raises(InputError, match="positive number"):
            read_disparity(path, scale=bad)


def test_read_disparity_npy_and_other_kinds(tmp_path):
    a = np.array([[1.5, np.inf], [-2.0, np.nan]])
    np.save(tmp_path / "d.npy", a)
    d = read_disparity(tmp_path / "d.npy")
    assert d.dtype == np.float32 and d[0, 0] == 1.5 and d[1, 0] == -2.0
    assert np.isnan(d[0, 1]) and np.isnan(d[1, 1])
    assert read_disparity(tmp_path / "d.npy", scale=2)[0, 0] == 0.75
    np.save(tmp_path / "v.npy", np.zeros(4))
    with pytest.raises(FileFormatError, match="2-D"):
        read_disparity(tmp_path / "v.npy")
    (tmp_path / "junk.npy").write_bytes(b"not numpy")
    with pytest.raises(FileFormatError, match="not a NumPy"):
        read_disparity(tmp_path / "junk.npy")
    with pytest.raises(InputError, match="no such file"):
        read_disparity(tmp_path / "none.npy")
    (tmp_path / "d.tif").write_bytes(b"x")
    with pytest.raises(InputError, match=r"unknown kind '\.tif'"):
        read_disparity(tmp_path / "d.tif")
    write_pfm(tmp_path / "c.pfm", np.zeros((2, 2, 3)))
    with pytest.raises(FileFormatError, match="one channel"):
        read_disparity(tmp_path / "c.pfm")
    (tmp_path / "broken.png").write_bytes(b"\x89PNG garbage")
    with pytest.raises(FileFormatError, match="OpenCV can decode"):
        read_disparity(tmp_path / "broken.png", scale=1)


# --- depth PNG -------------------------------------------------------------------------
def test_depth_png_round_trip_in_millimetres(tmp_path):
    depth = np.array([[1.2344, 0.0, -1.0], [np.nan, np.inf, 65.535], [70.0, 0.0004, 0.001]])
    path = tmp_path / "depth.png"
    dropped = write_depth_png(path, depth)
    assert dropped == 2  # 70 m is beyond 65.535 m; 0.4 mm rounds to 0
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16
    assert_array_equal(raw, [[1234, 0, 0], [0, 0, 65535], [0, 0, 1]])
    back = read_depth_png(path)
    assert back.dtype == np.float32
    assert back[0, 0] == pytest.approx(1.234) and back[1, 2] == pytest.approx(65.535) and back[2, 2] == 0.001
    assert np.count_nonzero(np.isnan(back)) == 6


def test_depth_png_errors(tmp_path):
    with pytest.raises(InputError, match="must end in .png"):
        write_depth_png(tmp_path / "depth.tif", np.ones((2, 2)))
    with pytest.raises(InputError, match="2-D"):
        write_depth_png(tmp_path / "depth.png", np.ones(3))
    with pytest.raises(FileFormatError, match="8-bit"):
        read_depth_png(png_file(tmp_path / "eight.png", np.ones((2, 2), np.uint8)))
    with pytest.raises(InputError, match="no such file"):
        read_depth_png(tmp_path / "none.png")


# --- PLY -------------------------------------------------------------------------------
def test_ply_binary_round_trip_without_colour(tmp_path, rng):
    pts = rng.normal(0, 2, (50, 3))
    pts[3, 1] = np.nan
    pts[7, 2] = np.inf
    path = tmp_path / "cloud.ply"
    assert write_ply(path, pts) == 48
    data = path.read_bytes()
    header, _, body = data.partition(b"end_header\n")
    assert b"format binary_little_endian 1.0" in header and b"element vertex 48" in header
    assert b"red" not in header and len(body) == 48 * 12
    back, colors = read_ply(path)
    assert colors is None and back.dtype == np.float32
    keep = np.all(np.isfinite(pts), axis=1)
    assert_allclose(back, pts[keep], rtol=1e-6)


def test_ply_binary_round_trip_with_colour_from_an_image_shape(tmp_path, rng):
    pts = rng.uniform(-1, 1, (4, 5, 3))
    pts[0, 0] = np.nan
    rgb = rng.integers(0, 256, (4, 5, 3), dtype=np.uint8)
    path = tmp_path / "c.ply"
    assert write_ply(path, pts, rgb) == 19
    back, colors = read_ply(path)
    assert colors.dtype == np.uint8
    assert_allclose(back, pts.reshape(-1, 3)[1:], rtol=1e-6)
    assert_array_equal(colors, rgb.reshape(-1, 3)[1:])
    # integer colours in range are accepted
    assert write_ply(tmp_path / "i.ply", pts, rgb.astype(np.int64)) == 19


def test_ply_voxel_downsampling_counts_and_means(tmp_path):
    pts = np.array([[0.01, 0.02, 0.03], [0.03, 0.04, 0.05],   # voxel (0, 0, 0) of 0.1 m
                    [0.15, 0.02, 0.03],                       # voxel (1, 0, 0)
                    [-0.05, 0.0, 0.0], [-0.01, 0.0, 0.0],     # voxel (-1, 0, 0)
                    [np.nan, 0.0, 0.0]])                      # dropped
    rgb = np.array([[10, 20, 30], [20, 40, 61], [1, 2, 3], [0, 0, 0], [255, 255, 255], [9, 9, 9]], np.uint8)
    path = tmp_path / "v.ply"
    assert write_ply(path, pts, rgb, voxel_m=0.1) == 3
    back, colors = read_ply(path)
    order = np.argsort(back[:, 0])
    assert_allclose(back[order], [[-0.03, 0.0, 0.0], [0.02, 0.03, 0.04], [0.15, 0.02, 0.03]], atol=1e-7)
    assert_array_equal(colors[order], [[128, 128, 128], [15, 30, 46], [1, 2, 3]])  # means rounded: 127.5 -> 128, 45.5 -> 46
    assert write_ply(tmp_path / "n.ply", pts, voxel_m=1.0) == 2  # 1 m voxels: (0, 0, 0) holds three points, (-1, 0, 0) two


def test_ply_voxel_far_points_take_the_general_path(tmp_path, rng):
    near = rng.uniform(0, 1, (2000, 3))
    far = np.vstack([near, [[1e12, -1e12, 1e12]]])  # too many voxels for one integer key each
    n_near = write_ply(tmp_path / "near.ply", near, voxel_m=0.1)
    assert write_ply(tmp_path / "far.ply", far, voxel_m=0.1) == n_near + 1
    a, _ = read_ply(tmp_path / "near.ply")
    b, _ = read_ply(tmp_path / "far.ply")
    b = b[np.abs(b[:, 0]) < 10]  # the same voxels as without the far point

    def ordered(p):
        return p[np.lexsort(p.T)]

    assert_allclose(ordered(b), ordered(a), rtol=1e-6)
    with pytest.raises(InputError, match="too small"):
        write_ply(tmp_path / "x.ply", [[1e15, 0, 0]], voxel_m=0.05)


def test_ply_voxel_of_everything_non_finite(tmp_path):
    assert write_ply(tmp_path / "e.ply", np.full((3, 3), np.nan), voxel_m=0.1) == 0
    back, colors = read_ply(tmp_path / "e.ply")
    assert back.shape == (0, 3) and colors is None


def test_read_ascii_ply_with_extra_properties_and_faces(tmp_path):
    path = tmp_path / "a.ply"
    path.write_text("ply\nformat ascii 1.0\ncomment made by hand\nelement vertex 3\nproperty float x\n"
                    "property float y\nproperty float z\nproperty float nx\nproperty uchar red\n"
                    "property uchar green\nproperty uchar blue\nelement face 1\n"
                    "property list uchar int vertex_indices\nend_header\n"
                    "0 0 1 0.5 255 0 0\n1 0 1 0.5 0 255 0\n0 1 1.5 0.5 0 0 255\n3 0 1 2\n")
    pts, colors = read_ply(path)
    assert_allclose(pts, [[0, 0, 1], [1, 0, 1], [0, 1, 1.5]])
    assert_array_equal(colors, [[255, 0, 0], [0, 255, 0], [0, 0, 255]])


def test_read_big_endian_ply_after_another_element(tmp_path):
    head = (b"ply\nformat binary_big_endian 1.0\nelement camera 1\nproperty double f\nelement vertex 2\n"
            b"property double x\nproperty double y\nproperty double z\nend_header\n")
    body = np.array([800.0], ">f8").tobytes() + np.array([[1, 2, 3], [4, 5, 6]], ">f8").tobytes()
    (tmp_path / "b.ply").write_bytes(head + body)
    pts, colors = read_ply(tmp_path / "b.ply")
    assert colors is None
    assert_array_equal(pts, [[1, 2, 3], [4, 5, 6]])


@pytest.mark.parametrize(("content", "message"), [
    (b"hello", "not a PLY file"),
    (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n", "no 'end_header'"),
    (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n0 0\n",
     "no 'z' property"),
    (b"ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
     b"property float z\nend_header\n" + bytes(12), "truncated"),
    ((b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\n"
     b"end_header\n0 0 0\n"), "truncated"),
    ((b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n"
     b"end_header\n0 0 zero\n"), "not a number"),
    ((b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n"
     b"end_header\n0 0\n"), "has 2 values, expected 3"),
    (b"ply\nformat binary_middle_endian 1.0\nend_header\n", "unknown format"),
    (b"ply\nformat ascii 1.0\nelement face 0\nend_header\n", "no 'vertex' element"),
    ((b"ply\nformat ascii 1.0\nelement vertex 1\nproperty list uchar float x\nproperty float y\n"
     b"property float z\nend_header\n"), "list property"),
    (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty quad x\nend_header\n", "cannot read property"),
    (b"ply\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
     "no 'format' line"),
    ((b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n"
     b"property float red\nproperty float green\nproperty float blue\nend_header\n0 0 0 0.5 0.5 0.5\n"),
     "not integers in 0..255"),
])
def test_read_ply_errors(tmp_path, content, message):
    assert "bad.ply" in refusal(read_ply, tmp_path / "bad.ply", content, message)


def test_write_ply_argument_errors(tmp_path):
    path = tmp_path / "x.ply"
    with pytest.raises(InputError, match=r"\(N, 3\)"):
        write_ply(path, np.zeros((4, 2)))
    with pytest.raises(InputError, match="one RGB colour per point"):
        write_ply(path, np.zeros((4, 3)), np.zeros((3, 3), np.uint8))
    with pytest.raises(InputError, match="multiply by 255"):
        write_ply(path, np.zeros((4, 3)), np.full((4, 3), 0.5))
    with pytest.raises(InputError, match="uint8"):
        write_ply(path, np.zeros((1, 3)), np.array([[0, 256, 0]]))
    for bad in (0, -0.1, math.inf, "big"):
        with pytest.raises(InputError, match="voxel_m"):
            write_ply(path, np.zeros((1, 3)), voxel_m=bad)
    assert not path.exists()


# --- colorize --------------------------------------------------------------------------
@pytest.mark.parametrize(("w", "h"), [(320, 240), (1280, 960)])
def test_colorize_shape_invalid_colour_and_bar(w, h, rng):
    values = rng.uniform(0, 100, (h, w))
    values[10:20, 30:40] = np.nan
    values[0, 0] = np.inf
    out = colorize(values, vmin=0, vmax=100, label="disparity", unit="px", invalid_bgr=(255, 0, 255))
    assert out.dtype == np.uint8 and out.ndim == 3 and out.shape[0] == h and out.shape[2] == 3
    panel_w = out.shape[1] - w
    assert 0.1 * w < panel_w < 0.4 * w
    assert np.all(out[10:20, 30:40] == (255, 0, 255)) and np.all(out[0, 0] == (255, 0, 255))
    expected = cv2.applyColorMap(np.rint(np.clip(values[100:110, 100:110] / 100, 0, 1) * 255).astype(np.uint8),
                                 cv2.COLORMAP_TURBO)
    assert_array_equal(out[100:110, 100:110], expected)
    panel = out[:, w:]
    dark = np.all(panel < 60, axis=2)
    assert dark.sum() > 0.01 * panel.shape[0] * panel.shape[1]  # text and bar outline were drawn


def test_colorize_clips_and_accepts_other_maps():
    values = np.array([[-5.0, 0.0, 5.0, 10.0, 20.0]] * 40)
    out = colorize(values, vmin=0, vmax=10, label="depth", unit="m", cmap=cv2.COLORMAP_VIRIDIS)
    assert_array_equal(out[0, 0], out[0, 1])  # clipped below
    assert_array_equal(out[0, 3], out[0, 4])  # clipped above
    assert not np.array_equal(out[0, 1], out[0, 3])


@pytest.mark.parametrize(("vmin", "vmax"), [(5, 5), (6, 5), (math.nan, 1), (0, math.inf)])
def test_colorize_refuses_a_bad_range(vmin, vmax):
    with pytest.raises(InputError, match="vmin < vmax"):
        colorize(np.zeros((10, 10)), vmin=vmin, vmax=vmax, label="x")


def test_colorize_argument_errors():
    with pytest.raises(InputError, match="2-D"):
        colorize(np.zeros((3, 3, 3)), vmin=0, vmax=1, label="x")
    with pytest.raises(InputError, match="invalid_bgr"):
        colorize(np.zeros((3, 3)), vmin=0, vmax=1, label="x", invalid_bgr=(0, 0))


@pytest.mark.parametrize(("vmin", "vmax"), [(0, 1), (8, 65), (-3, 3), (0.3, 7.7), (0, 255), (1000, 65535),
                                            (1e-9, 2e-9), (1.234, 1.235)])
def test_tick_values_are_four_to_six_inside_the_range(vmin, vmax):
    ticks = nice_ticks(vmin, vmax)
    span = vmax - vmin
    assert 4 <= len(ticks) <= 6
    assert ticks.min() >= vmin - 1e-9 * span and ticks.max() <= vmax + 1e-9 * span


# --- real data -------------------------------------------------------------------------
@pytest.mark.realdata
def test_middlebury_pfm_values_are_disparities_not_255_times(tmp_path):
    scene = data_dir("middlebury") / "Adirondack-2014Q"
    d = read_disparity(scene / "disp0GT.pfm")
    assert d.shape == (496, 718)
    known = d[np.isfinite(d)]
    assert 0.7 * d.size < known.size < d.size  # some pixels are unknown (inf in the file)
    assert known.min() >= 8 and known.max() <= 65  # calib.txt vmin=8, vmax=65
    # the trap the docstring warns about: OpenCV applies the scale 0.003922 and is 255x off
    trap = cv2.imread(str(scene / "disp0GT.pfm"), cv2.IMREAD_UNCHANGED)
    ratio = np.nanmedian(trap[np.isfinite(d)] / known)
    assert ratio == pytest.approx(255, rel=1e-3)
    # and a PFM written here reads back identically
    write_pfm(tmp_path / "copy.pfm", d)
    assert_array_equal(read_disparity(tmp_path / "copy.pfm"), d)


@pytest.mark.realdata
def test_middlebury_png_encodings():
    root = data_dir("middlebury")
    tsukuba = read_disparity(root / "Tsukuba-2001" / "groundtruth.png")  # x16 from info.txt, stored as RGB
    assert np.nanmin(tsukuba) == 5.0 and np.nanmax(tsukuba) == 14.0
    with pytest.raises(InputError, match="scale is not known"):
        read_disparity(root / "Cones-2003" / "disp2.png")
    cones = read_disparity(root / "Cones-2003" / "disp2.png", scale=4)
    assert np.nanmax(cones) == 55.0
