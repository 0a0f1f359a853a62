"""The held-out scoring of tartanvo_ros.training.evaluate on known motions (no rendering)."""
from __future__ import annotations

import numpy as np

from tartanvo_ros.geometry import make_transform, matrix_from_rotvec, se3_inverse
from tartanvo_ros.preprocess import Intrinsics
from tartanvo_ros.training.evaluate import Recording, score


def _recording(n: int = 40) -> Recording:
    poses = [np.eye(4)]
    rng = np.random.default_rng(0)
    for _ in range(n - 1):
        step = make_transform(matrix_from_rotvec(np.radians(rng.uniform(-2, 2, 3))), rng.uniform(-0.05, 0.05, 3) + [0, 0, 0.05])
        poses.append(poses[-1] @ step)
    k = Intrinsics(400.0, 400.0, 319.5, 239.5, 640, 480)
    return Recording("fake", [], list(range(n)), k, np.stack(poses))


def _true_motions(rec: Recording) -> "list[np.ndarray]":
    return [se3_inverse(a) @ b for a, b in zip(rec.T_world_cam[:-1], rec.T_world_cam[1:])]


def test_true_motions_score_zero_errors_even_with_unit_translations() -> None:
    rec = _recording()
    unit = []
    for m in _true_motions(rec):
        u = m.copy()
        u[:3, 3] /= np.linalg.norm(u[:3, 3])
        unit.append(u)
    s = score(rec, unit)
    assert s["tracking_rate"] == 1.0
    assert s["rot_err_deg_median"] < 1e-5 and s["dir_err_deg_median"] < 1e-5
    assert s["ate_oracle_m"] < 1e-9 and s["ate_oracle_pct_of_path"] < 1e-7


def test_wrong_rotation_and_missing_pairs_are_counted() -> None:
    rec = _recording()
    motions: list = []
    for m in _true_motions(rec):
        bad = m.copy()
        bad[:3, :3] = bad[:3, :3] @ matrix_from_rotvec(np.radians([0.0, 1.0, 0.0]))
        motions.append(bad)
    motions[5] = None
    s = score(rec, motions)
    assert abs(s["tracking_rate"] - (len(motions) - 1) / len(motions)) < 1e-12
    assert abs(s["rot_err_deg_median"] - 1.0) < 1e-6
    assert s["ate_oracle_m"] > 0.01
