"""Score an estimated trajectory against a reference: association, alignment and every metric in one dict."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from tartanvo_ros.evaluation.association import (
    DEFAULT_MAX_DIFF_NS,
    DEFAULT_MAX_GAP_NS,
    Association,
    associate,
    interpolate_reference,
)
from tartanvo_ros.evaluation.metrics import (
    KITTI_LENGTHS_M,
    KITTI_STEP_FRAMES,
    align_poses,
    ate_errors,
    error_statistics,
    kitti_relative_errors,
    pairs_by_frames,
    pairs_by_path,
    path_length,
    relative_pose_errors,
    tracking_rate,
)
from tartanvo_ros.evaluation.trajectory import Trajectory

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
MetricValue = float | int | None
Metrics = dict[str, MetricValue]

MIN_POSES = 3
"""Fewest associated poses that can be aligned (Umeyama needs 3 non-collinear points)."""


@dataclass(frozen=True)
class Evaluation:
    """Metrics (JSON-safe) and the aligned arrays behind them (for plots), per associated pair.

    Positions are in the reference world frame, metres; ``stamps_ns`` are the estimate's stamps.
    """

    metrics: Metrics
    stamps_ns: IntArray
    reference_positions: FloatArray
    estimate_sim3_positions: FloatArray
    estimate_se3_positions: FloatArray
    estimate_oracle_positions: FloatArray
    ate_sim3_errors_m: FloatArray


def _stats(prefix: str, unit: str, errors: FloatArray) -> Metrics:
    """``{prefix}_{rmse,mean,median,std,max}_{unit}`` of an error vector."""
    s = error_statistics(errors)
    return {f"{prefix}_{name}_{unit}": s[name] for name in ("rmse", "mean", "median", "std", "max")}


def _rpe_metrics(prefix: str, est: FloatArray, ref: FloatArray, pairs: IntArray) -> Metrics:
    """RPE translation (m) and rotation (deg) statistics, or Nones when there is no pair."""
    keys = (f"{prefix}_trans_rmse_m", f"{prefix}_trans_mean_m", f"{prefix}_rot_rmse_deg", f"{prefix}_rot_mean_deg")
    if pairs.shape[0] == 0:
        return {**dict.fromkeys(keys), f"{prefix}_pairs": 0}
    trans, rot = relative_pose_errors(est, ref, pairs)
    t, r = error_statistics(trans), error_statistics(rot)
    values = (t["rmse"], t["mean"], r["rmse"], r["mean"])
    return {**dict(zip(keys, values)), f"{prefix}_pairs": int(pairs.shape[0])}


def _interpolated(estimate: Trajectory, reference: Trajectory, max_gap_ns: int) -> Association:
    """Pairs of every estimate pose inside the reference span with the reference interpolated at its stamp."""
    resampled, kept = interpolate_reference(reference, estimate.stamps_ns, max_gap_ns)
    no_index = np.full(kept.shape, -1, dtype=np.int64)
    return Association(resampled.stamps_ns, estimate.poses[kept], resampled.poses, kept, no_index)


def evaluate(
    estimate: Trajectory,
    reference: Trajectory,
    *,
    max_diff_ns: int = DEFAULT_MAX_DIFF_NS,
    interpolate: bool = False,
    max_gap_ns: int = DEFAULT_MAX_GAP_NS,
    frames_total: int | None = None,
    rpe_delta_m: float = 1.0,
    kitti_lengths_m: tuple[float, ...] = KITTI_LENGTHS_M,
    kitti_step_frames: int = KITTI_STEP_FRAMES,
) -> Evaluation:
    """Associate, align and score ``estimate`` against ``reference``.

    Association: nearest reference stamp within ``max_diff_ns`` (evo-compatible), or with ``interpolate``
    the reference interpolated at each estimate stamp (no extrapolation, gaps up to ``max_gap_ns``).
    ``frames_total`` is the number of input frames of the run (default: the estimate's pose count); the
    estimate holds only the finite (tracked) poses. RPE and KITTI errors are computed on the Sim(3)-aligned
    estimate (a rigid alignment does not change them; the scale does). Raises ``ValueError`` if fewer than
    ``MIN_POSES`` poses associate. Metric keys: see the README section on evaluation.
    """
    pairs = _interpolated(estimate, reference, max_gap_ns) if interpolate else associate(estimate, reference, max_diff_ns)
    if len(pairs) < MIN_POSES:
        raise ValueError(f"too few poses: {len(pairs)} associated, at least {MIN_POSES} needed")
    total = len(estimate) if frames_total is None else frames_total
    ref = pairs.reference_poses
    est_sim3, sim3 = align_poses(pairs.estimate_poses, ref, "sim3")
    est_se3, _ = align_poses(pairs.estimate_poses, ref, "se3")
    est_oracle, _ = align_poses(pairs.estimate_poses, ref, "oracle")
    ref_p = ref[:, :3, 3]
    ate_sim3 = ate_errors(est_sim3[:, :3, 3], ref_p)
    ref_span = int(reference.stamps_ns[-1] - reference.stamps_ns[0])
    est_span = int(pairs.stamps_ns[-1] - pairs.stamps_ns[0])
    metrics: Metrics = {
        "frames_total": int(total),
        "frames_tracked": len(estimate),
        "frames_associated": len(pairs),
        "tracking_rate": tracking_rate(len(estimate), int(total)),
        "coverage": min(1.0, est_span / ref_span) if ref_span > 0 else 1.0,
        "association_interpolated": interpolate,
        "association_max_diff_s": None if interpolate else max_diff_ns * 1e-9,
        "interpolation_max_gap_s": max_gap_ns * 1e-9 if interpolate else None,
        "path_length_m": path_length(ref_p),
        "duration_s": est_span * 1e-9,
        "sim3_scale": sim3.scale,
        **_stats("ate_sim3", "m", ate_sim3),
        **_stats("ate_se3", "m", ate_errors(est_se3[:, :3, 3], ref_p)),
        **_stats("ate_oracle", "m", ate_errors(est_oracle[:, :3, 3], ref_p)),
        **_rpe_metrics("rpe", est_sim3, ref, pairs_by_frames(len(pairs), 1)),
        **_rpe_metrics("rpe_per_m", est_sim3, ref, pairs_by_path(est_sim3[:, :3, 3], rpe_delta_m)),
        "rpe_per_m_delta_m": rpe_delta_m,
    }
    kitti = kitti_relative_errors(est_sim3, ref, kitti_lengths_m, kitti_step_frames)
    metrics["t_rel_pct"] = None if kitti is None else kitti[0]
    metrics["r_rel_deg_per_100m"] = None if kitti is None else kitti[1]
    return Evaluation(
        metrics, pairs.stamps_ns, ref_p, est_sim3[:, :3, 3], est_se3[:, :3, 3], est_oracle[:, :3, 3], ate_sim3
    )


def evaluate_metrics(
    estimate: Trajectory,
    reference: Trajectory,
    *,
    max_diff_ns: int = DEFAULT_MAX_DIFF_NS,
    interpolate: bool = False,
    frames_total: int | None = None,
    rpe_delta_m: float = 1.0,
) -> Metrics:
    """The JSON-safe metrics dict of :func:`evaluate`."""
    return evaluate(
        estimate,
        reference,
        max_diff_ns=max_diff_ns,
        interpolate=interpolate,
        frames_total=frames_total,
        rpe_delta_m=rpe_delta_m,
    ).metrics
