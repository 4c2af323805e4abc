import numpy as np
import pytest
from numpy.testing import assert_allclose

from epipolar.core.camera import CameraModel, ImageSize, LensModel
from epipolar.core.errors import InputError
from epipolar.core.geometry import Pose, is_rotation, look_at, rotation_about, rotation_to, tilt_angle
from epipolar.synth.cameras import demo_camera


@pytest.mark.parametrize("model", list(LensModel))
def test_project_unproject_round_trip(model, rng):
    cam = demo_camera(model, image_size=ImageSize(640, 480))
    px = np.column_stack([rng.uniform(60, 580, 200), rng.uniform(60, 420, 200)])
    rays = cam.unproject(px)
    assert_allclose(np.linalg.norm(rays, axis=1), 1.0, rtol=1e-12)
    # the iterative undistortion converges to far below any detector's noise
    assert_allclose(cam.project(rays), px, atol=1e-6)


def test_image_size_parse_and_orders():
    s = ImageSize.parse("640x480")
    assert s.cv == (640, 480) and s.shape == (480, 640) and str(s) == "640x480"
    assert ImageSize.of(np.zeros((480, 640), np.uint8)) == s
    with pytest.raises(InputError, match="expected WIDTHxHEIGHT"):
        ImageSize.parse("640")
    with pytest.raises(InputError, match="positive integer"):
        ImageSize(0, 480)


def test_camera_model_validation():
    K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    cam = CameraModel(ImageSize(640, 480), "standard", K, [0.1, 0.01])
    assert cam.dist.shape == (5,) and cam.model is LensModel.STANDARD  # missing terms are zero
    with pytest.raises(InputError, match="expected a 3x3 matrix"):
        CameraModel(ImageSize(640, 480), "standard", np.eye(2), [])
    with pytest.raises(InputError, match="not an intrinsic matrix"):
        CameraModel(ImageSize(640, 480), "standard", -K, [])
    with pytest.raises(InputError, match="has 5 coefficients, got 8"):
        CameraModel(ImageSize(640, 480), "standard", K, np.zeros(8))
    with pytest.raises(InputError, match="fisheye model has 4 coefficients"):
        CameraModel(ImageSize(640, 480), "fisheye", K, np.zeros(3))
    with pytest.raises(InputError, match="NaN"):
        CameraModel(ImageSize(640, 480), "standard", K, [np.nan])
    with pytest.raises(InputError, match="unknown lens model 'pinball'"):
        LensModel.parse("pinball")


def test_fov_and_scaling():
    K = np.array([[500.0, 0, 319.5], [0, 500, 239.5], [0, 0, 1]])
    cam = CameraModel(ImageSize(640, 480), "standard", K, [])
    hfov, vfov = cam.fov_deg()
    assert_allclose(hfov, 2 * np.degrees(np.arctan(320 / 500)), rtol=1e-9)
    half = cam.scaled(0.5)
    assert half.image_size == ImageSize(320, 240)
    assert_allclose([half.fx, half.cx], [250.0, 159.5], rtol=1e-12)  # pixel-centre convention kept


def test_pose_algebra(rng):
    a_from_b = Pose(rotation_about([0, 1, 0], 0.3), [0.1, 0.2, 0.3])
    b_from_c = Pose(rotation_about([1, 0, 0], -0.2), [0.0, -0.1, 1.0])
    p = rng.normal(size=(5, 3))
    assert_allclose((a_from_b @ b_from_c).apply(p), a_from_b.apply(b_from_c.apply(p)), atol=1e-12)
    assert_allclose((a_from_b @ a_from_b.inverse()).R, np.eye(3), atol=1e-12)
    assert_allclose(Pose.from_rvec_tvec(a_from_b.rvec, a_from_b.t).R, a_from_b.R, atol=1e-12)
    assert_allclose(Pose.from_dict(a_from_b.to_dict()).t, a_from_b.t, atol=0)
    with pytest.raises(InputError, match="not a rotation matrix"):
        Pose(np.diag([1.0, 1.0, -1.0]), np.zeros(3))


def test_look_at_and_tilt():
    world_from_cam = look_at([0, 0, -1], [0, 0, 0])
    assert_allclose(world_from_cam.R, np.eye(3), atol=1e-12)  # camera looking along +z, y down
    cam_from_board = Pose(rotation_about([0, 1, 0], np.radians(30)), [0, 0, 1])
    assert_allclose(np.degrees(tilt_angle(cam_from_board)), 30.0, rtol=1e-9)
    with pytest.raises(InputError, match="parallel to 'up'"):
        look_at([0, 0, 0], [0, 1, 0])


@pytest.mark.parametrize("direction", [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [0.0, 0.0, -3.0], [0.3, -0.5, 0.8],
                                       [1.0, 0.0, 0.0], [0.2, 0.1, -0.9], [1e-13, 0.0, -1.0]])
def test_rotation_to_takes_z_to_the_direction_by_the_shortest_turn(direction):
    d = np.asarray(direction) / np.linalg.norm(direction)
    R = rotation_to(direction)
    assert is_rotation(R, atol=1e-12)
    assert_allclose(R @ [0.0, 0.0, 1.0], d, atol=1e-12)
    # the smallest such rotation turns by the angle between +z and the direction (a half turn for -z)
    assert_allclose(Pose(R, np.zeros(3)).angle, np.arccos(np.clip(d[2], -1.0, 1.0)), atol=1e-9)
    with pytest.raises(InputError, match="direction: expected a non-zero finite vector"):
        rotation_to([0.0, 0.0, 0.0])


def test_adjoint_carries_a_small_motion_into_the_other_frame(rng):
    for _ in range(5):
        a_from_b = Pose(rotation_about(rng.normal(size=3), rng.uniform(0.1, 3.0)), rng.normal(size=3))
        p_b = rng.normal(size=(7, 3))
        p_a = a_from_b.apply(p_b)
        motion_b = rng.normal(size=6)
        motion_a = a_from_b.adjoint() @ motion_b
        # to first order both sides are linear in the motion, so they agree exactly
        assert_allclose(a_from_b.apply(p_b + np.cross(motion_b[:3], p_b) + motion_b[3:]),
                        p_a + np.cross(motion_a[:3], p_a) + motion_a[3:], atol=1e-12)
        # a finite motion exp(εω), ετ in b and the adjoint's in a part by O(ε²)
        eps = 1e-5
        moved_b = Pose(rotation_about(motion_b[:3], eps * np.linalg.norm(motion_b[:3])), eps * motion_b[3:])
        moved_a = Pose(rotation_about(motion_a[:3], eps * np.linalg.norm(motion_a[:3])), eps * motion_a[3:])
        assert_allclose((a_from_b @ moved_b).apply(p_b), (moved_a @ a_from_b).apply(p_b), atol=1e-8)
