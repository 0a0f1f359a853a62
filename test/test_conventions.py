"""Convention tests with exact values: intrinsics layer pixel centres, crop/resize, TartanAir -> optical frames."""
from __future__ import annotations

import cv2
import numpy as np
import pytest
from golden import golden_intrinsics_layer

from tartanvo_ros.errors import InputError
from tartanvo_ros.geometry import (
    R_BASE_OPTICAL,
    R_TARTAN_OPTICAL,
    body_twist_from_step,
    make_transform,
    matrix_from_quat_xyzw,
    matrix_from_rotvec,
    quat_xyzw_from_matrix,
    rotvec_from_matrix,
    xyz_quat_xyzw,
)
from tartanvo_ros.pipeline import TrajectoryIntegrator, motion_from_network_output
from tartanvo_ros.preprocess import (
    Intrinsics,
    apply_transform,
    intrinsics_layer,
    intrinsics_layer_full_resolution,
    network_transform,
)

POSE_STD = (0.13, 0.13, 0.13, 0.013, 0.013, 0.013)


def test_intrinsics_layer_pixel_centre_rule_exact():
    """Published rule (x - ox + 0.5)/fx with TartanAir's edge-convention ox = 320 is ROS cx = 319.5."""
    k = Intrinsics(fx=320.0, fy=320.0, cx=319.5, cy=223.5, width=640, height=448)
    full = intrinsics_layer_full_resolution(k)
    assert full[0, 0, 0] == (0 - 320 + 0.5) / 320
    assert full[0, 5, 321] == (321 - 320 + 0.5) / 320
    assert full[1, 447, 7] == (447 - 224 + 0.5) / 320
    np.testing.assert_array_equal(intrinsics_layer(k), golden_intrinsics_layer())


def test_quarter_layer_equals_bilinear_resize_of_full_layer():
    k = Intrinsics(fx=458.654, fy=457.296, cx=311.2, cy=232.4, width=640, height=448)
    full = intrinsics_layer_full_resolution(k)
    resized = np.stack([cv2.resize(c, (160, 112), interpolation=cv2.INTER_LINEAR) for c in full])
    np.testing.assert_allclose(intrinsics_layer(k), resized, atol=1e-6)


@pytest.mark.parametrize(
    "size,expected",
    [((752, 480), (1.0, 56, 16, 752, 480)), ((848, 480), (1.0, 104, 16, 848, 480)), ((640, 448), (1.0, 0, 0, 640, 448)),
     ((320, 240), (2.0, 0, 16, 640, 480)), ((1280, 400), (1.12, 397, 0, 1434, 448))],
)
def test_network_transform_rule(size, expected):
    t = network_transform(*size)
    scale, x0, y0, rw, rh = expected
    assert (t.x0, t.y0, t.resized_width, t.resized_height) == (x0, y0, rw, rh)
    assert t.scale_x == pytest.approx(rw / size[0]) and t.scale_y == pytest.approx(rh / size[1])
    assert t.scale_x == pytest.approx(scale, abs=2e-3)


@pytest.mark.parametrize("size", [(752, 480), (320, 240), (1280, 400)])
def test_crop_and_resize_keep_the_layer_consistent_with_the_image(size):
    """The layer of the transformed intrinsics equals the original full layer pushed through the same resize/crop."""
    w, h = size
    k = Intrinsics(fx=400.0, fy=390.0, cx=w / 2 + 7.25, cy=h / 2 - 3.5, width=w, height=h)
    t = network_transform(w, h)
    moved = np.stack([apply_transform(c, t) for c in intrinsics_layer_full_resolution(k)])
    direct = intrinsics_layer_full_resolution(t.apply_to_intrinsics(k))
    # Bilinear upscaling clamps at the image border; compare away from it (2 px margin).
    np.testing.assert_allclose(direct[:, 2:-2, 2:-2], moved[:, 2:-2, 2:-2], atol=2e-5)
    assert apply_transform(np.zeros((h, w, 3), np.uint8), t).shape == (448, 640, 3)


def test_frame_rotations_are_proper_and_map_axes():
    for r in (R_TARTAN_OPTICAL, R_BASE_OPTICAL):
        assert np.linalg.det(r) == pytest.approx(1.0)
    z_opt = np.array([0.0, 0.0, 1.0])
    np.testing.assert_array_equal(R_TARTAN_OPTICAL @ z_opt, [1, 0, 0])  # optical axis is TartanAir x (forward)
    np.testing.assert_array_equal(R_TARTAN_OPTICAL @ [1.0, 0, 0], [0, 1, 0])  # optical x (right) is TartanAir y
    np.testing.assert_array_equal(R_BASE_OPTICAL @ z_opt, [1, 0, 0])  # optical axis is base_link x
    np.testing.assert_array_equal(R_BASE_OPTICAL @ [0.0, 1, 0], [0, 0, -1])  # optical y (down) is base_link -z


def test_pure_forward_motion_in_tartan_frame_is_optical_z():
    T, norm = motion_from_network_output([2.0 / 0.13, 0, 0, 0, 0, 0], POSE_STD)
    np.testing.assert_allclose(T, [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 1], [0, 0, 0, 1]], atol=1e-12)
    assert norm == pytest.approx(2.0)


def test_pure_rotation_about_tartan_down_axis_is_rotation_about_optical_y():
    angle = 0.2
    T, norm = motion_from_network_output([0, 0, 0, 0, 0, angle / 0.013], POSE_STD)
    c, s = np.cos(angle), np.sin(angle)
    np.testing.assert_allclose(T[:3, :3], [[c, 0, s], [0, 1, 0], [-s, 0, c]], atol=1e-12)
    np.testing.assert_array_equal(T[:3, 3], [0, 0, 0])
    assert norm == 0.0
    # Positive rotation about "down" turns the optical axis (z) towards the right (+x): a right (clockwise) yaw.
    assert (T[:3, :3] @ [0, 0, 1.0])[0] > 0


def test_tartan_right_translation_is_optical_x_and_base_minus_y():
    T, _ = motion_from_network_output([0, 1.0 / 0.13, 0, 0, 0, 0], POSE_STD)
    np.testing.assert_allclose(T[:3, 3], [1, 0, 0], atol=1e-12)
    integrator = TrajectoryIntegrator()
    T_odom_base, _ = integrator.step(T, scale_m=0.5)
    np.testing.assert_allclose(T_odom_base[:3, 3], [0, -0.5, 0], atol=1e-12)  # right of base_link is -y


def test_integrator_forward_then_left_yaw_in_base_frame():
    integrator = TrajectoryIntegrator()
    fwd, _ = motion_from_network_output([1 / 0.13, 0, 0, 0, 0, 0], POSE_STD)
    left_yaw, _ = motion_from_network_output([0, 0, 0, 0, 0, -0.5 / 0.013], POSE_STD)  # about -down = up: left
    integrator.step(fwd, 1.0)
    T, _ = integrator.step(left_yaw, 0.0)
    np.testing.assert_allclose(T[:3, 3], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(rotvec_from_matrix(T[:3, :3]), [0, 0, 0.5], atol=1e-12)  # +yaw about base z (up)
    with pytest.raises(InputError):
        integrator.step(fwd, float("nan"))


def test_rotvec_and_quaternion_round_trips():
    rng = np.random.default_rng(1)
    for _ in range(50):
        r = rng.normal(size=3)
        r *= min(1.0, 3.0 / np.linalg.norm(r))
        m = matrix_from_rotvec(r)
        np.testing.assert_allclose(rotvec_from_matrix(m), r, atol=1e-9)
        q = quat_xyzw_from_matrix(m)
        assert q[3] >= 0 and np.linalg.norm(q) == pytest.approx(1.0)
        np.testing.assert_allclose(matrix_from_quat_xyzw(q), m, atol=1e-12)


def test_xyz_quat_xyzw_is_what_parse_offset_reads_back():
    """The 7 offset values of a transform (x y z qx qy qz qw, w >= 0, no -0.0) rebuild the transform."""
    from tartanvo_ros.replay.trajectories import parse_offset

    t = make_transform(matrix_from_rotvec([0.3, -0.2, 2.9]), [0.5, -0.0, -1.25])
    values = xyz_quat_xyzw(t)
    assert len(values) == 7 and values[6] >= 0 and values[:3] == (0.5, 0.0, -1.25)
    assert all(str(v) != "-0.0" for v in values)
    np.testing.assert_allclose(parse_offset(values), t, atol=1e-12)


def test_intrinsics_validation():
    with pytest.raises(InputError, match="positive"):
        Intrinsics(0.0, 1.0, 1.0, 1.0, 10, 10)
    with pytest.raises(InputError, match="finite"):
        Intrinsics(1.0, 1.0, float("nan"), 1.0, 10, 10)


@pytest.mark.parametrize("angular", [(0.0, 0.0, 0.0), (1e-6, -2e-6, 0.5e-6), (0.1, -0.3, 0.2), (0.6, 0.5, -0.7)])
def test_body_twist_from_step_recovers_a_constant_body_twist(angular):
    """Integrate a constant body twist in tiny steps (independent of the closed form), then take the step's twist."""
    linear, angular, dt = np.array([0.8, -0.2, 0.3]), np.array(angular), 0.5
    n = 20_000
    h = dt / n
    small = make_transform(matrix_from_rotvec(angular * h), linear * h)  # exp of the twist over h, to O(h^2)
    T = np.eye(4)
    for _ in range(n):
        T = T @ small
    got_linear, got_angular = body_twist_from_step(T, dt)
    np.testing.assert_allclose(got_angular, angular, atol=1e-9)
    np.testing.assert_allclose(got_linear, linear, atol=1e-5)
    if np.linalg.norm(angular) > 0.5:  # the mean velocity in the start frame is not the body twist
        assert np.linalg.norm(T[:3, 3] / dt - linear) > 0.05


@pytest.mark.parametrize("size", [(8000, 1), (1, 2000), (20000, 1)])
def test_strips_that_would_need_a_huge_upscale_are_rejected_before_any_allocation(size):
    from tartanvo_ros.errors import InputError
    from tartanvo_ros.preprocess import network_transform

    with pytest.raises(InputError, match=f"a {size[0]}x{size[1]} image would have to be upscaled"):
        network_transform(*size)


def test_small_and_wide_images_still_fit():
    from tartanvo_ros.preprocess import network_transform

    assert network_transform(320, 240).resized_width == 640  # 2x
    assert network_transform(640, 100).resized_height == 448  # 4.48x: 2867x448, within the bound
