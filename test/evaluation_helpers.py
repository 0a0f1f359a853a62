"""Synthetic trajectories shared by the evaluation tests."""
from __future__ import annotations

import numpy as np

from tartanvo_ros.evaluation.trajectory import Trajectory
from tartanvo_ros.geometry import make_transform, matrix_from_rotvec


def random_walk(rng: np.random.Generator, count: int, start_ns: int = 1_403_715_524_000_000_000,
                period_ns: int = 50_000_000) -> Trajectory:
    """A smooth random 3-D walk (~0.1 m, ~2 deg per step) at a fixed period, body frame ``T_w_b``."""
    poses = np.empty((count, 4, 4))
    pose = make_transform(matrix_from_rotvec(rng.normal(size=3)), rng.normal(size=3))
    velocity = np.array([0.1, 0.0, 0.0])
    for i in range(count):
        poses[i] = pose
        velocity = velocity + rng.normal(scale=0.02, size=3)
        step = make_transform(matrix_from_rotvec(rng.normal(scale=0.03, size=3)), velocity)
        pose = pose @ step
    return Trajectory(start_ns + period_ns * np.arange(count, dtype=np.int64), poses)


def similarity(rng: np.random.Generator, poses: np.ndarray, scale: float) -> np.ndarray:
    """Poses mapped by a random similarity ``p -> s R p + t`` (orientations rotated by R)."""
    r = matrix_from_rotvec(rng.normal(size=3))
    out = np.array(poses)
    out[:, :3, 3] *= scale
    return make_transform(r, rng.normal(scale=5.0, size=3)) @ out


def noisy(rng: np.random.Generator, poses: np.ndarray, sigma_m: float, sigma_rad: float) -> np.ndarray:
    """Poses with independent Gaussian position (m) and rotation-vector (rad) noise."""
    out = np.array(poses)
    for i in range(out.shape[0]):
        out[i, :3, :3] = out[i, :3, :3] @ matrix_from_rotvec(rng.normal(scale=sigma_rad, size=3))
        out[i, :3, 3] += rng.normal(scale=sigma_m, size=3)
    return out
