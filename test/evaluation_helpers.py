"""Synthetic trajectories and evo reference scores shared by the evaluation tests (evo: test-only, GPL)."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from evo.core import metrics as evo_metrics
from evo.core import sync
from evo.core.metrics import PoseRelation, StatisticsType, Unit
from evo.tools import file_interface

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


EVO_TOL = 1e-6


def evo_scores(ref_path: Path, est_path: Path) -> dict[str, float]:
    """evo's numbers for the files, the way evo_ape/evo_rpe ``-as`` / ``-a`` compute them."""
    out: dict[str, float] = {}
    for key, scale in (("sim3", True), ("se3", False)):
        ref = file_interface.read_tum_trajectory_file(str(ref_path))
        est = file_interface.read_tum_trajectory_file(str(est_path))
        ref, est = sync.associate_trajectories(ref, est, max_diff=0.01)
        _, _, s = est.align(ref, correct_scale=scale)
        ape = evo_metrics.APE(PoseRelation.translation_part)
        ape.process_data((ref, est))
        out[f"ate_{key}_rmse_m"] = ape.get_statistic(StatisticsType.rmse)
        out[f"ate_{key}_max_m"] = ape.get_statistic(StatisticsType.max)
        out[f"ate_{key}_median_m"] = ape.get_statistic(StatisticsType.median)
        if not scale:
            continue
        out["sim3_scale"] = s
        out["frames_associated"] = ref.num_poses
        for prefix, delta, unit in (("rpe", 1, Unit.frames), ("rpe_per_m", 1.0, Unit.meters)):
            for rel, name in ((PoseRelation.translation_part, "trans_rmse_m"), (PoseRelation.rotation_angle_deg, "rot_rmse_deg")):
                rpe = evo_metrics.RPE(rel, delta=delta, delta_unit=unit, all_pairs=False)
                rpe.process_data((ref, est))
                out[f"{prefix}_{name}"] = rpe.get_statistic(StatisticsType.rmse)
    return out


def assert_matches_evo(ours: dict[str, Any], theirs: dict[str, float]) -> None:
    for key, value in theirs.items():
        assert ours[key] == pytest.approx(value, abs=EVO_TOL), key
