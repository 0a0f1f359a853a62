"""Shared helpers of the replay tests: small synthetic recordings, a random-weight checkpoint, an oracle motion source."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Callable, Optional

import numpy as np
import pytest

from tartanvo_ros.checkpoint import ModelMetadata, build_model, save_checkpoint
from tartanvo_ros.geometry import quat_xyzw_from_matrix, se3_inverse
from tartanvo_ros.synthetic.bags import euroc_spec, realsense_spec, write_rosbag1, write_rosbag2
from tartanvo_ros.synthetic.camera import euroc_cam0, realsense_infra1
from tartanvo_ros.synthetic.euroc import write_euroc
from tartanvo_ros.synthetic.sequence import Sequence, SequenceSpec

N_FRAMES = 12
SCALE = 0.25
"""Image scale of the test recordings (EuRoC 752x480 -> 188x120): plumbing only, fast to render."""


def small_euroc_spec(n_frames: int = N_FRAMES, seed: int = 0) -> SequenceSpec:
    return euroc_spec(n_frames=n_frames, seed=seed, camera=euroc_cam0().scaled(SCALE))


def small_realsense_spec(n_frames: int = N_FRAMES, seed: int = 0) -> SequenceSpec:
    return realsense_spec(n_frames=n_frames, seed=seed, camera=realsense_infra1().scaled(SCALE))


def offset_args(T: np.ndarray) -> list[float]:
    """``[x, y, z, qx, qy, qz, qw]`` of a 4x4 transform (the ``--gt-offset`` form)."""
    return [*map(float, T[:3, 3]), *map(float, quat_xyzw_from_matrix(T[:3, :3]))]


class OracleMotion:
    """A motion source returning the exact relative motion of ``pose_at(t_s)`` (metric translation)."""

    def __init__(self, spec: SequenceSpec, pose_at: Callable[[float], np.ndarray]) -> None:
        self.spec = spec
        self.pose_at = pose_at
        self.prev: Optional[np.ndarray] = None

    def process(self, image: np.ndarray, stamp_ns: int, k: object) -> Optional[np.ndarray]:
        assert image.dtype == np.uint8 and image.ndim in (2, 3)
        pose = self.pose_at(self.spec.time_s(stamp_ns))
        prev, self.prev = self.prev, pose
        return None if prev is None else se3_inverse(prev) @ pose


def camera_oracle(spec: SequenceSpec) -> OracleMotion:
    """Oracle of the true camera trajectory (optical frame) of ``spec``."""
    return OracleMotion(spec, Sequence(spec).trajectory.pose)


def write_recording(kind: str, folder: Path, spec: SequenceSpec) -> Path:
    """Write a recording of ``kind`` (euroc_folder, sqlite3, mcap, ros1_leica, realsense) under ``folder``."""
    if kind == "euroc_folder":
        write_euroc(folder / "euroc", spec)
        return folder / "euroc"
    if kind in ("sqlite3", "mcap"):
        return write_rosbag2(folder / f"bag_{kind}", spec, storage=kind, ground_truth="vicon")
    if kind == "ros1_leica":
        return write_rosbag1(folder / "leica.bag", spec, ground_truth="leica")
    if kind == "realsense":
        return write_rosbag2(folder / "realsense", spec, profile="realsense", storage="mcap")
    raise ValueError(kind)


@pytest.fixture(scope="session")
def random_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Explicit random weights (DIS matcher, half-width pose net): plumbing only, no accuracy claims."""
    import torch

    torch.manual_seed(0)
    meta = ModelMetadata(matcher="dis", pose_width=0.5, trained_on="random init (test)")
    path = tmp_path_factory.mktemp("ckpt") / "random.pt"
    save_checkpoint(build_model(meta), meta, path)
    return path


@pytest.fixture(scope="session")
def recordings(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One small recording of every kind (rendered once per session)."""
    folder = tmp_path_factory.mktemp("recordings")
    specs = {"realsense": small_realsense_spec()}
    return {
        kind: write_recording(kind, folder, specs.get(kind, small_euroc_spec()))
        for kind in ("euroc_folder", "sqlite3", "mcap", "ros1_leica", "realsense")
    }


def ros_env(domain_id: int) -> dict[str, str]:
    """Environment keeping DDS on this machine, on a domain of the replay tests (80-99)."""
    return {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(domain_id)}
