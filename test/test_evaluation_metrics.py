"""Metrics against evo 1.38 (run as a library, test-only) on synthetic trajectories, and hand-computed cases.

The installed evo package ships no test trajectories (no data files under site-packages/evo), so the real
data check is test_evaluation_v102.py.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from evaluation_helpers import assert_matches_evo, evo_scores, noisy, random_walk, similarity
from evo.core import sync

from tartanvo_ros.evaluation.association import associate, interpolate_reference, match_nearest
from tartanvo_ros.evaluation.errors import DegeneratePointSetError
from tartanvo_ros.evaluation.evaluate import evaluate_metrics
from tartanvo_ros.evaluation.io import read_tum, write_tum
from tartanvo_ros.evaluation.metrics import (
    kitti_relative_errors,
    kitti_segment_errors,
    oracle_scaled,
    pairs_by_path,
    umeyama_alignment,
)
from tartanvo_ros.evaluation.trajectory import Trajectory
from tartanvo_ros.geometry import make_transform, matrix_from_rotvec, rotation_angle

@pytest.mark.parametrize("seed", range(4))
def test_metrics_match_evo_on_random_trajectories(tmp_path: Path, seed: int) -> None:
    rng = np.random.default_rng(seed)
    ref = random_walk(rng, 300, period_ns=5_000_000)  # 200 Hz reference
    est_poses = noisy(rng, similarity(rng, ref.poses[::10], scale=rng.uniform(0.2, 3.0)), 0.05, 0.02)
    jitter = rng.integers(-3_000_000, 3_000_000, size=est_poses.shape[0])  # +-3 ms, within t_max_diff
    est = Trajectory(ref.stamps_ns[::10] + jitter, est_poses)
    write_tum(tmp_path / "ref.tum", ref)
    write_tum(tmp_path / "est.tum", est)
    ours = evaluate_metrics(read_tum(tmp_path / "est.tum"), read_tum(tmp_path / "ref.tum"))
    assert_matches_evo(ours, evo_scores(tmp_path / "ref.tum", tmp_path / "est.tum"))


@pytest.mark.parametrize("seed", range(3))
def test_association_matches_evo(seed: int) -> None:
    # Random ns stamps (never exactly 10 ms apart: there evo's float seconds and our integer ns may differ).
    rng = np.random.default_rng(seed)
    stamps = np.sort(rng.choice(10**10, size=300, replace=False)).astype(np.int64)
    targets = np.sort(rng.choice(10**10, size=500, replace=False)).astype(np.int64)
    ours = match_nearest(stamps, targets, 10_000_000)
    theirs = sync.matching_time_indices(stamps * 1e-9, targets * 1e-9, max_diff=0.01)
    np.testing.assert_array_equal(ours[0], theirs[0])
    np.testing.assert_array_equal(ours[1], theirs[1])


def test_association_tie_goes_to_earlier_and_respects_tolerance() -> None:
    idx, best = match_nearest(np.array([15, 40]), np.array([10, 20, 30]), 5)
    np.testing.assert_array_equal(idx, [0])  # 40 is 10 ns from 30: beyond 5 ns
    np.testing.assert_array_equal(best, [0])  # 15 is 5 ns from both 10 and 20: the earlier wins


def test_perfect_estimate_gives_zero_errors() -> None:
    rng = np.random.default_rng(7)
    ref = random_walk(rng, 400)
    for poses, rigid in ((ref.poses, True), (similarity(rng, ref.poses, 1.0), True), (similarity(rng, ref.poses, 0.37), False)):
        m = evaluate_metrics(Trajectory(ref.stamps_ns, poses), ref)
        zero_keys = ["ate_sim3_rmse_m", "ate_oracle_rmse_m", "rpe_trans_rmse_m", "rpe_rot_rmse_deg",
                     "rpe_per_m_trans_rmse_m", "rpe_per_m_rot_rmse_deg", "t_rel_pct", "r_rel_deg_per_100m"]
        if rigid:
            zero_keys.append("ate_se3_rmse_m")
        for key in zero_keys:
            value = m[key]
            assert value is not None and abs(value) < 1e-6, key
        assert m["frames_associated"] == m["frames_total"] == m["frames_tracked"] == 400
        assert m["tracking_rate"] == 1.0 and m["coverage"] == 1.0
    assert m["sim3_scale"] == pytest.approx(1 / 0.37, rel=1e-9)
    assert (m["ate_se3_rmse_m"] or 0.0) > 0.1  # a wrong scale is an error under SE(3)


def test_umeyama_recovers_similarity_and_rejects_degenerate() -> None:
    rng = np.random.default_rng(3)
    x = rng.normal(size=(50, 3))
    r = matrix_from_rotvec([0.3, -1.0, 2.0])
    y = 2.5 * x @ r.T + [1.0, 2.0, 3.0]
    sim = umeyama_alignment(x, y, with_scale=True)
    np.testing.assert_allclose(sim.rotation, r, atol=1e-12)
    np.testing.assert_allclose(sim.translation, [1.0, 2.0, 3.0], atol=1e-12)
    assert sim.scale == pytest.approx(2.5, rel=1e-12)
    line = np.outer(np.arange(10.0), [1.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="degenerate"):
        umeyama_alignment(line, line, with_scale=True)


def test_umeyama_names_the_degenerate_point_set() -> None:
    """A stationary or collinear estimate gets its own error type, saying which set and how (not a bare ValueError)."""
    spread = np.random.default_rng(4).normal(size=(10, 3))
    line = np.outer(np.arange(10.0), [1.0, 2.0, 0.5])
    still = np.tile([1.0, 2.0, 3.0], (10, 1))
    with pytest.raises(DegeneratePointSetError, match="the source points are all at one point") as info:
        umeyama_alignment(still, spread, with_scale=True)
    assert (info.value.source_spread, info.value.target_spread) == ("all at one point", None)
    with pytest.raises(DegeneratePointSetError, match="the target points are all on one line") as info:
        umeyama_alignment(spread, line, with_scale=False)
    assert (info.value.source_spread, info.value.target_spread) == (None, "all on one line")


def straight_line(count: int, step_m: float, yaw_rate_rad: float = 0.0) -> np.ndarray:
    """Poses along +x with ``step_m`` metres per frame, orientation yawing ``yaw_rate_rad`` per frame."""
    return np.array([make_transform(matrix_from_rotvec([0.0, 0.0, i * yaw_rate_rad]), [i * step_m, 0.0, 0.0])
                     for i in range(count)])


def kitti(est: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    """KITTI (t_rel %, r_rel deg/100 m), failing the test if the path has no segment."""
    result = kitti_relative_errors(est, ref)
    assert result is not None
    return result


def test_kitti_translation_drift_one_segment() -> None:
    # 102 poses 1 m apart: reference distances 0..101 m. The devkit's last frame for L = 100 from frame 0 is
    # the first with distance strictly > 100 m, frame 101. Only first frame 0 has one (step 10). The estimate
    # steps 1.01 m: its delta is 102.01 m against 101 m, error 1.01 m over L = 100 m -> t_rel = 1.01 %.
    ref, est = straight_line(102, 1.0), straight_line(102, 1.01)
    t_rel, r_rel = kitti(est, ref)
    assert t_rel == pytest.approx(1.01, abs=1e-9)
    assert r_rel == pytest.approx(0.0, abs=1e-9)
    assert kitti_relative_errors(est[:101], ref[:101]) is None  # 100 m exactly is not > 100 m


def test_kitti_translation_drift_pooled_over_all_segments() -> None:
    # 302 poses 1 m apart (distances 0..301 m), estimate 1.01 m steps. A segment of length L ends L + 1
    # frames later, error 0.01 (L + 1) m, so t_err/L = 0.01 (L + 1) / L. First frames 0, 10, ... with an end:
    #   L = 100: f <= 200 -> 21 segments of 0.0101;  L = 200: f <= 100 -> 11 of 0.01005;
    #   L = 300: f = 0    ->  1 of 3.01/300 = 0.0100333...
    # Pooled mean (devkit): (21 * 0.0101 + 11 * 0.01005 + 0.0100333...) / 33 = 0.0100813131... -> 1.00813 %.
    seg = kitti_segment_errors(straight_line(302, 1.01), straight_line(302, 1.0))
    assert seg.length_m.tolist().count(100.0) == 21 and seg.length_m.tolist().count(200.0) == 11
    assert seg.length_m.tolist().count(300.0) == 1 and seg.length_m.size == 33
    expected_pct = (21 * 0.0101 + 11 * 0.01005 + 3.01 / 300) / 33 * 100
    t_rel, _ = kitti(straight_line(302, 1.01), straight_line(302, 1.0))
    assert t_rel == pytest.approx(expected_pct, abs=1e-9)
    assert t_rel == pytest.approx(1.0081313, abs=1e-6)


def test_kitti_rotation_drift() -> None:
    # Same positions, the estimate yaws 1e-4 rad per frame. The one segment (frames 0 -> 101, L = 100 m)
    # has a rotation error of 101e-4 rad: r_rel = 101e-4 / 100 rad/m * 180/pi * 100 = 0.5787 deg/100 m.
    ref, est = straight_line(102, 1.0), straight_line(102, 1.0, yaw_rate_rad=1e-4)
    _, r_rel = kitti(est, ref)
    assert r_rel == pytest.approx(101e-4 / 100 * 180 / np.pi * 100, abs=1e-9)


def test_oracle_scale_restores_step_lengths() -> None:
    rng = np.random.default_rng(5)
    ref = random_walk(rng, 100).poses
    scales = rng.uniform(0.2, 2.0, size=99)  # a different wrong scale for every step
    est = [ref[0]]
    for k in range(1, 100):
        step = np.linalg.inv(ref[k - 1]) @ ref[k]
        step[:3, 3] *= scales[k - 1]
        est.append(est[-1] @ step)
    fixed = oracle_scaled(np.array(est), ref)
    np.testing.assert_allclose(fixed, ref, atol=1e-9)


def test_pairs_by_path_like_evo() -> None:
    positions = np.outer([0.0, 0.4, 0.8, 1.2, 1.3, 2.5, 2.6], [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(pairs_by_path(positions, 1.0), [[0, 3], [3, 5]])


def test_interpolation_linear_and_slerp_without_extrapolation() -> None:
    poses = np.array([make_transform(np.eye(3), [0.0, 0.0, 0.0]),
                      make_transform(matrix_from_rotvec([0.0, 0.0, 1.0]), [2.0, 0.0, 0.0]),
                      make_transform(matrix_from_rotvec([0.0, 0.0, 1.0]), [2.0, 4.0, 0.0])])
    ref = Trajectory(np.array([0, 100, 1_000_000_000]), poses)
    out, kept = interpolate_reference(ref, np.array([-1, 25, 100, 200, 2_000_000_000]), max_gap_ns=1000)
    np.testing.assert_array_equal(kept, [1, 2])  # -1 and 2 s: outside; 200: in a 1 s gap > 1000 ns
    np.testing.assert_allclose(out.positions[0], [0.5, 0.0, 0.0])
    assert rotation_angle(out.poses[0, :3, :3]) == pytest.approx(0.25)
    np.testing.assert_allclose(out.poses[1], poses[1])


def test_evaluate_rejects_too_few_poses() -> None:
    ref = random_walk(np.random.default_rng(0), 50)
    with pytest.raises(ValueError, match="too few poses: 2 associated"):
        evaluate_metrics(ref.subset([0, 1]), ref)
    with pytest.raises(ValueError, match="no estimate stamp within 0.01 s"):
        associate(Trajectory(ref.stamps_ns + 10**11, ref.poses), ref)


def test_evaluate_with_interpolated_reference() -> None:
    # The estimate is the reference itself, sampled half-way between reference stamps: nearest-neighbour
    # association compares poses half a step apart, interpolation compares the same instant (errors ~0).
    rng = np.random.default_rng(9)
    ref = random_walk(rng, 201, period_ns=5_000_000)
    mid, kept = interpolate_reference(ref, ref.stamps_ns[:-1:10] + 2_500_000)
    assert kept.size == 20
    m = evaluate_metrics(mid, ref, interpolate=True)
    assert m["frames_associated"] == 20 and m["association_interpolated"] is True
    assert (m["ate_sim3_rmse_m"] or 1.0) < 1e-9
    nearest = evaluate_metrics(mid, ref)
    assert (nearest["ate_sim3_rmse_m"] or 0.0) > 1e-4
