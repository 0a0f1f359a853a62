"""Renderer, exact flow and camera models of the synthetic recordings agree with images and geometry."""
from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from tartanvo_ros.geometry import rotation_angle, se3_inverse
from tartanvo_ros.synthetic.camera import CameraSpec, euroc_cam0, pinhole
from tartanvo_ros.synthetic.flow import exact_flow
from tartanvo_ros.synthetic.render import Photometric, Renderer
from tartanvo_ros.synthetic.scene import build_scene
from tartanvo_ros.synthetic.trajectory import make_trajectory

SMALL_EUROC = euroc_cam0().scaled(0.5)  # 376x240, same distortion


def _pair(kind: str, traj: str, camera: CameraSpec, t0: float, dt: float, seed: int = 3):
    scene = build_scene(kind, seed)
    renderer = Renderer(scene, camera)
    tr = make_trajectory(traj, scene, seed + 2, 20.0, "medium")
    T1, T2 = tr.pose(t0), tr.pose(t0 + dt)
    a, b = renderer.render(T1), renderer.render(T2)
    rng = np.random.default_rng(seed)
    i1 = renderer.to_uint8(a.radiance, Photometric(), rng)
    i2 = renderer.to_uint8(b.radiance, Photometric(), rng)
    flow, valid = exact_flow(camera, a.depth, T1, T2, b.depth)
    return i1, i2, flow, valid, T1, T2, a.depth


@pytest.mark.parametrize(
    ("kind", "traj", "camera"),
    [
        ("room", "mav", SMALL_EUROC),
        ("corridor", "handheld", pinhole(424, 240, 90.0)),
        ("outdoor", "car", pinhole(320, 224, 90.0)),
        ("room", "handheld", CameraSpec(320, 240, 150.0, 150.0, 159.5, 119.5, "equidistant", (-0.02, 0.01, -0.005, 0.001))),
    ],
)
def test_exact_flow_matches_dis_flow(kind: str, traj: str, camera: CameraSpec) -> None:
    i1, i2, flow, valid, *_ = _pair(kind, traj, camera, 3.0, 0.05)
    assert valid.mean() > 0.6
    assert np.median(np.linalg.norm(flow[valid], axis=1)) > 1.0  # the pair really moves
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    est = dis.calc(np.ascontiguousarray(i1), np.ascontiguousarray(i2), None)
    epe = np.linalg.norm(est - flow, axis=2)[valid]
    assert np.median(epe) < 1.0, f"median EPE {np.median(epe):.3f} px"


def test_shifted_flow_disagrees_with_dis() -> None:
    """The DIS comparison can fail: a flow off by 3 px is rejected."""
    i1, i2, flow, valid, *_ = _pair("room", "mav", SMALL_EUROC, 3.0, 0.05)
    est = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM).calc(i1, i2, None)
    assert np.median(np.linalg.norm(est - (flow + 3.0), axis=2)[valid]) > 1.0


@pytest.mark.parametrize("camera", [SMALL_EUROC, pinhole(320, 224, 80.0)])
def test_essential_matrix_from_exact_flow_gives_ground_truth_motion(camera: CameraSpec) -> None:
    _, _, flow, valid, T1, T2, _ = _pair("room", "mav", camera, 5.0, 0.2)
    v, u = np.nonzero(valid)
    sel = np.random.default_rng(0).choice(len(u), 2000, replace=False)
    u, v = u[sel].astype(np.float64), v[sel].astype(np.float64)
    f = flow[valid][sel].astype(np.float64)
    n1 = camera.pixels_to_rays(u, v)[:, :2]
    n2 = camera.pixels_to_rays(u + f[:, 0], v + f[:, 1])[:, :2]
    E, _ = cv2.findEssentialMat(n1, n2, np.eye(3), method=cv2.RANSAC, prob=0.999, threshold=1e-4)
    _, R, t, _, _ = cv2.recoverPose(E[:3], n1, n2, np.eye(3), distanceThresh=1e6)
    T_c2_c1 = se3_inverse(T2) @ T1  # x2 = R x1 + t
    rot_err = np.degrees(rotation_angle(R.T @ T_c2_c1[:3, :3]))
    t_gt = T_c2_c1[:3, 3] / np.linalg.norm(T_c2_c1[:3, 3])
    dir_err = np.degrees(np.arccos(np.clip(float(t.ravel() @ t_gt), -1.0, 1.0)))
    assert rotation_angle(T_c2_c1[:3, :3]) > np.radians(0.5)
    assert rot_err < 0.1, f"rotation error {rot_err:.4f} deg"
    assert dir_err < 1.0, f"translation direction error {dir_err:.4f} deg"


@pytest.mark.parametrize(
    "camera",
    [euroc_cam0(), CameraSpec(320, 240, 180.0, 181.0, 161.0, 119.0, "equidistant", (-0.01, 0.02, -0.01, 0.002))],
)
def test_distortion_round_trip_and_opencv_agreement(camera: CameraSpec) -> None:
    rays = camera.pixel_rays
    v, u = np.mgrid[0 : camera.height, 0 : camera.width]
    back = camera.project(rays)
    assert np.max(np.abs(back[..., 0] - u)) < 1e-6 and np.max(np.abs(back[..., 1] - v)) < 1e-6
    pts = np.ascontiguousarray(rays.reshape(-1, 1, 3)[::97])
    D = np.array(camera.distortion)
    if camera.distortion_model == "plumb_bob":
        ref, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), camera.K, D)
    else:
        ref, _ = cv2.fisheye.projectPoints(pts, np.zeros(3), np.zeros(3), camera.K, D)
    assert np.allclose(ref.reshape(-1, 2), camera.project(pts.reshape(-1, 3)), atol=1e-6)


def test_depth_is_optical_z_of_the_hit_point() -> None:
    """A camera facing a wall of the empty room at 5 m sees depth 5 m on every pixel of that wall: optical z, not the
    range (up to 5 / cos(30 deg) = 5.77 m at the image's sides)."""
    shell = dataclasses.replace(build_scene("room", 0), boxes=build_scene("room", 0).boxes[:1])  # walls only
    assert shell.boxes[0].hi[0] == 10.0
    r = Renderer(shell, pinhole(64, 48, 60.0))
    # optical z along world +x from x = 5, halfway up the 3.5 m room: the middle rows all end on the +x wall
    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    T[:3, 3] = (5.0, 4.0, 1.75)
    depth = r.render(T).depth
    np.testing.assert_allclose(depth[20:28, :], 5.0, rtol=0, atol=1e-4)  # the whole width, sides included
    assert np.all(depth > 0) and depth.max() <= 5.0 + 1e-4  # floor and ceiling are nearer, nothing is further


def test_rendering_is_deterministic_and_textured() -> None:
    a = _pair("corridor", "handheld", pinhole(160, 120, 90.0), 2.0, 0.05, seed=11)
    b = _pair("corridor", "handheld", pinhole(160, 120, 90.0), 2.0, 0.05, seed=11)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[2], b[2])
    assert a[0].std() > 10.0


@pytest.mark.parametrize("camera", [SMALL_EUROC, pinhole(200, 120, 100.0)])
@pytest.mark.parametrize(("kind", "traj"), [("room", "mav"), ("outdoor", "car")])
def test_screen_space_culling_loses_no_pixel(camera: CameraSpec, kind: str, traj: str, monkeypatch) -> None:
    """Culled ray casting equals testing every box against every pixel."""
    scene = build_scene(kind, 1)
    tr = make_trajectory(traj, scene, 2, 20.0, "difficult")
    culled = Renderer(scene, camera)
    brute = Renderer(scene, camera)
    full = (0, camera.height, 0, camera.width)
    monkeypatch.setattr(brute, "_pixel_rects", lambda corners: [full] * len(corners))
    for T in tr.poses(np.linspace(0.0, 15.0, 6)):
        t_c, f_c, _ = culled.cast(T)
        t_b, f_b, _ = brute.cast(T)
        assert np.array_equal(f_c, f_b) and np.array_equal(t_c, t_b)
