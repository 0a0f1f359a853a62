"""Score an estimated camera trajectory against ground truth with :mod:`tartanvo_ros.evaluation`.

Association (documented defaults, both configurable):

- ``interpolate`` (default): ground truth is interpolated at each estimate stamp (linear position, slerp
  rotation) when the bracketing ground-truth poses are at most ``max_gap_ns`` (100 ms) apart; estimate
  stamps outside the ground truth, or in a longer gap, are left out. Suits Vicon/Leica/T265 rates (100-400 Hz).
- ``nearest``: evo's nearest-stamp pairing within ``max_diff_ns`` (10 ms, evo's ``--t_max_diff 0.01``).

Scale modes side by side in the metrics: ``ate_sim3_*`` (Umeyama Sim(3), monocular scale fitted once),
``ate_oracle_*`` (each step rescaled to the ground-truth step, then Sim(3)) and ``ate_se3_*`` (rigid only: the
estimate's own scale, meaningful only when the node ran with a metric scale source).
A position-only ground truth (Leica) is scored with every orientation set to identity: ATE and the
translational RPE/KITTI errors compare displacements in the world frame; rotation metrics are None.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from tartanvo_ros.evaluation.association import DEFAULT_MAX_DIFF_NS, DEFAULT_MAX_GAP_NS, associate, interpolate_reference
from tartanvo_ros.evaluation.errors import DegeneratePointSetError
from tartanvo_ros.evaluation.evaluate import MIN_POSES, Evaluation, Metrics, evaluate
from tartanvo_ros.evaluation.metrics import (
    error_statistics,
    kitti_relative_errors,
    pairs_by_frames,
    pairs_by_path,
    relative_pose_errors,
)
from tartanvo_ros.evaluation.trajectory import Trajectory
from tartanvo_ros.replay.errors import DegenerateTrajectoryError, NoOverlapError
from tartanvo_ros.replay.trajectories import PoseSeries

AssociationMode = Literal["interpolate", "nearest"]
ASSOCIATION_MODES: tuple[str, ...] = ("interpolate", "nearest")

ROTATION_KEYS: tuple[str, ...] = (
    "rpe_rot_rmse_deg", "rpe_rot_mean_deg", "rpe_per_m_rot_rmse_deg", "rpe_per_m_rot_mean_deg", "r_rel_deg_per_100m",
)


@dataclass(frozen=True)
class AssociationConfig:
    """How estimate and ground truth are paired (see the module docstring); times in ns."""

    mode: AssociationMode = "interpolate"
    max_diff_ns: int = DEFAULT_MAX_DIFF_NS
    max_gap_ns: int = DEFAULT_MAX_GAP_NS

    def describe(self) -> str:
        if self.mode == "interpolate":
            return f"ground truth interpolated at estimate stamps (gaps <= {self.max_gap_ns * 1e-9:g} s)"
        return f"nearest stamp within {self.max_diff_ns * 1e-9:g} s"


@dataclass(frozen=True)
class Scored:
    """Metrics and the associated pairs: ``estimate`` (as given) and ``reference`` share their stamps."""

    evaluation: Evaluation
    metrics: Metrics
    estimate: Trajectory
    reference: Trajectory


def _without_rotation(t: Trajectory) -> Trajectory:
    """The same positions with every orientation set to identity."""
    return Trajectory(t.stamps_ns, _positions_as_poses(t.positions))


def _reference_at(estimate: Trajectory, gt: Trajectory, config: AssociationConfig) -> tuple[Trajectory, Trajectory]:
    """``(estimate subset, reference)`` with one reference pose per kept estimate stamp, equal stamps."""
    if config.mode == "interpolate":
        reference, kept = interpolate_reference(gt, estimate.stamps_ns, config.max_gap_ns)
        return estimate.subset(kept), reference
    pairs = associate(estimate, gt, config.max_diff_ns)
    first = np.concatenate(([True], np.diff(pairs.stamps_ns) > 0))  # a repeated estimate pose is used once
    est_idx = pairs.estimate_indices[first]
    return estimate.subset(est_idx), Trajectory(estimate.stamps_ns[est_idx], pairs.reference_poses[first])


def score(
    estimate: Trajectory,
    gt: PoseSeries,
    *,
    config: AssociationConfig = AssociationConfig(),
    frames_total: int | None = None,
    recording_span_ns: tuple[int, int] | None = None,
) -> Scored:
    """Associate, align and score; raises :class:`NoOverlapError` when fewer than 3 poses associate,
    :class:`DegenerateTrajectoryError` when they cannot be aligned (stationary or collinear positions).

    ``coverage`` is the part of the recording's span within the ground truth that the associated poses span,
    in [0, 1]: ``recording_span_ns`` (first, last input frame, header stamps as the estimate's; replay) clipped
    to the ground truth, or the whole ground-truth span (score mode).
    """
    spans = f"estimate {_span(estimate)}, ground truth {_span(gt.trajectory)}"
    if len(estimate) == 0:
        raise NoOverlapError(f"the estimate has no pose to score ({spans})")
    try:
        est, ref = _reference_at(estimate, gt.trajectory, config)
    except ValueError as exc:
        raise NoOverlapError(f"no time overlap with the ground truth ({config.describe()}): {exc}; {spans}") from None
    if len(est) == 0:
        raise NoOverlapError(f"no time overlap with the ground truth ({config.describe()}); {spans}")
    if len(est) < MIN_POSES:
        raise NoOverlapError(f"too few poses: {len(est)} associated with the ground truth ({config.describe()}); {spans}")
    associated = est  # written out as estimated (with its orientations); scored without them for position-only truth
    if gt.position_only:
        est, ref = _without_rotation(est), _without_rotation(ref)
    total = len(estimate) if frames_total is None else frames_total
    try:
        evaluation = evaluate(est, ref, max_diff_ns=0, frames_total=total)
    except DegeneratePointSetError as exc:
        reason = _degeneracy(exc, len(est))
        raise DegenerateTrajectoryError(f"cannot align the estimate to the ground truth: {reason}; {spans}") from None
    metrics = dict(evaluation.metrics)
    metrics["frames_tracked"] = len(estimate)
    metrics["tracking_rate"] = len(estimate) / total if total > 0 else 0.0
    first, last = int(gt.trajectory.stamps_ns[0]), int(gt.trajectory.stamps_ns[-1])
    if recording_span_ns is not None:
        first, last = max(first, recording_span_ns[0]), min(last, recording_span_ns[1])
    metrics["coverage"] = _coverage(int(est.stamps_ns[0]), int(est.stamps_ns[-1]), first, last)
    metrics["position_only"] = gt.position_only
    metrics["association_interpolated"] = config.mode == "interpolate"
    metrics["association_max_diff_s"] = config.max_diff_ns * 1e-9 if config.mode == "nearest" else None
    metrics["interpolation_max_gap_s"] = config.max_gap_ns * 1e-9 if config.mode == "interpolate" else None
    if gt.position_only:
        metrics.update(_translation_only(evaluation))
    return Scored(evaluation, metrics, associated, ref)


def _coverage(start: int, end: int, first: int, last: int) -> float:
    """The fraction of ``[first, last]`` that ``[start, end]`` covers, in [0, 1] (0 if ``last < first``: no span)."""
    span = last - first
    if span <= 0:
        return 1.0 if span == 0 and start <= first <= end else 0.0
    return min(1.0, max(0.0, (min(end, last) - max(start, first)) / span))


def _degeneracy(exc: DegeneratePointSetError, associated: int) -> str:
    """``"the estimate is stationary (its 12 associated positions are all at one point)"`` and the like."""
    words = {"all at one point": "stationary", "all on one line": "collinear"}
    parts = [
        f"the {what} is {words.get(spread, spread)} (its {associated} associated positions are {spread})"
        for what, spread in (("estimate", exc.source_spread), ("ground truth", exc.target_spread))
        if spread
    ]
    return " and ".join(parts) or str(exc)


def _translation_only(evaluation: Evaluation) -> Metrics:
    """RPE/KITTI translation errors from displacements of the Sim(3)-aligned positions in the world frame
    (no orientation to express them in the body), rotation metrics None."""
    est = _positions_as_poses(evaluation.estimate_sim3_positions)
    ref = _positions_as_poses(evaluation.reference_positions)
    out: Metrics = dict.fromkeys(ROTATION_KEYS)
    for prefix, pairs in (
        ("rpe", pairs_by_frames(est.shape[0], 1)),
        ("rpe_per_m", pairs_by_path(est[:, :3, 3], float(evaluation.metrics["rpe_per_m_delta_m"] or 1.0))),
    ):
        if pairs.shape[0]:
            stats = error_statistics(relative_pose_errors(est, ref, pairs)[0])
            out[f"{prefix}_trans_rmse_m"], out[f"{prefix}_trans_mean_m"] = stats["rmse"], stats["mean"]
    kitti = kitti_relative_errors(est, ref)
    out["t_rel_pct"] = None if kitti is None else kitti[0]
    return out


def _positions_as_poses(positions: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    poses = np.tile(np.eye(4), (positions.shape[0], 1, 1))
    poses[:, :3, 3] = positions
    return poses


def _span(t: Trajectory) -> str:
    """``"N poses, t0..t1 s"`` for messages."""
    if len(t) == 0:
        return "0 poses"
    return f"{len(t)} poses, {t.stamps_ns[0] * 1e-9:.3f}..{t.stamps_ns[-1] * 1e-9:.3f} s"
