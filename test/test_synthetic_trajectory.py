"""Trajectories stay in free space, are smooth and move at the documented speeds."""
from __future__ import annotations

import numpy as np
import pytest

from tartanvo_ros.geometry import rotvec_from_matrix
from tartanvo_ros.synthetic.camera import pinhole
from tartanvo_ros.synthetic.render import Renderer
from tartanvo_ros.synthetic.scene import build_scene
from tartanvo_ros.synthetic.sequence import Sequence, SequenceSpec
from tartanvo_ros.synthetic.trajectory import MAV_LEVELS, make_trajectory

TIMES = np.arange(0.0, 60.0, 0.05)


@pytest.mark.parametrize("level", list(MAV_LEVELS))
def test_mav_levels_respect_speed_and_yaw_rate(level: str) -> None:
    scene = build_scene("room", 1)
    tr = make_trajectory("mav", scene, 3, 60.0, level)
    v_peak, yaw_peak = MAV_LEVELS[level]
    speed = np.linalg.norm(tr.velocity(TIMES), axis=1)
    yaw = tr.ypr_fn(TIMES)[:, 0]
    yaw_rate = np.degrees(np.abs(np.gradient(yaw, TIMES)))
    assert speed.max() <= 1.05 * v_peak and yaw_rate.max() <= 1.05 * yaw_peak
    assert speed.max() >= 0.8 * v_peak or yaw_rate.max() >= 0.8 * yaw_peak
    assert min(scene.clearance(T[:3, 3]) for T in tr.poses(TIMES)) > 0.5


@pytest.mark.parametrize(("kind", "traj", "speed"), [("corridor", "handheld", 1.2), ("room", "handheld", 1.2), ("outdoor", "car", 8.0)])
def test_path_following_trajectories(kind: str, traj: str, speed: float) -> None:
    scene = build_scene(kind, 2)
    tr = make_trajectory(traj, scene, 4, 40.0)
    poses = tr.poses(TIMES[TIMES < 40.0])
    assert min(scene.clearance(T[:3, 3]) for T in poses) > 0.3
    assert np.allclose(poses[:, :3, :3] @ np.transpose(poses[:, :3, :3], (0, 2, 1)), np.eye(3), atol=1e-9)
    v = np.linalg.norm(tr.velocity(TIMES[TIMES < 40.0]), axis=1)
    assert 0.8 * speed < np.median(v) < 1.2 * speed
    # smooth: no jumps of the orientation between 20 Hz samples (< 10 deg)
    steps = [np.degrees(np.linalg.norm(rotvec_from_matrix(a[:3, :3].T @ b[:3, :3]))) for a, b in zip(poses, poses[1:])]
    assert max(steps) < 10.0
    # the camera never stares at a surface closer than 0.25 m
    r = Renderer(scene, pinhole(48, 32, 90.0))
    assert min(float(r.render(T).depth.min()) for T in poses[::80]) > 0.25


def test_motion_blur_and_exposure_drift() -> None:
    cam = pinhole(96, 64, 90.0)
    sharp = Sequence(SequenceSpec("corridor", "handheld", seed=1, n_frames=3, rate_hz=5.0, camera=cam))
    blurred = Sequence(SequenceSpec("corridor", "handheld", seed=1, n_frames=3, rate_hz=5.0, camera=cam,
                                    blur_samples=5, exposure_s=0.05))
    a = [f.image.astype(float) for f in sharp.frames()]
    b = [f.image.astype(float) for f in blurred.frames()]
    grad = lambda im: np.mean(np.abs(np.diff(im, axis=1)))  # noqa: E731
    assert grad(b[1]) < grad(a[1])
    gains = [sharp.gain(t) for t in np.linspace(0, 20, 50)]
    assert 0.75 < min(gains) < max(gains) < 1.25 and max(gains) - min(gains) > 0.1


def test_car_drive_longer_than_the_road_is_refused() -> None:
    with pytest.raises(ValueError, match="does not fit"):
        make_trajectory("car", build_scene("outdoor", 0), 1, 80.0)
