"""Pairing an estimate with a reference trajectory by timestamp.

Two ways:

- :func:`associate`: nearest-neighbour matching within ``max_diff_ns`` (default 10 ms, evo's
  ``--t_max_diff 0.01``), the same pairs as ``evo.core.sync.associate_trajectories``: the trajectory with
  fewer poses drives (if equal, the estimate); each of its poses takes the nearest pose of the other, ties
  going to the earlier one; a pose of the denser trajectory may be used more than once. Differences are
  compared in integer nanoseconds, whereas evo compares float seconds (~0.2 us resolution at epoch
  times), so a pair whose time difference is within a microsecond of ``max_diff`` may be decided differently.
- :func:`interpolate_reference`: the reference resampled at the estimate's stamps, linear in position and
  slerp in rotation between the two bracketing reference poses; stamps outside the reference span (no
  extrapolation) or inside a reference gap longer than ``max_gap_ns`` are left out.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from tartanvo_ros.evaluation.trajectory import Trajectory
from tartanvo_ros.geometry import make_transform, matrix_from_rotvec, rotvec_from_matrix

IntArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]

DEFAULT_MAX_DIFF_NS = 10_000_000
"""Default association tolerance: 10 ms, as evo's ``t_max_diff``."""

DEFAULT_MAX_GAP_NS = 100_000_000
"""Default longest reference gap (100 ms) across which :func:`interpolate_reference` interpolates."""


@dataclass(frozen=True)
class Association:
    """Matched pairs: ``estimate_poses[k]`` (``T_w_b`` of the estimate) is compared with ``reference_poses[k]``.

    ``stamps_ns[k]`` is the estimate's stamp of pair k; it repeats only if the estimate is the denser
    trajectory and one of its poses is the nearest to two reference stamps (as in evo). Interpolated
    reference poses have no index: ``reference_indices`` is -1 for them.
    """

    stamps_ns: IntArray
    estimate_poses: FloatArray
    reference_poses: FloatArray
    estimate_indices: IntArray
    reference_indices: IntArray

    def __len__(self) -> int:
        return int(self.stamps_ns.shape[0])


def match_nearest(stamps_ns: IntArray, targets_ns: IntArray, max_diff_ns: int) -> tuple[IntArray, IntArray]:
    """Indices ``(i, j)`` pairing each ``stamps_ns[i]`` with its nearest ``targets_ns[j]`` within ``max_diff_ns``.

    Both arrays are sorted int64 ns. Ties go to the earlier target. Unmatched stamps are left out.
    """
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    targets = np.asarray(targets_ns, dtype=np.int64)
    if targets.size == 0 or stamps.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    upper = np.clip(np.searchsorted(targets, stamps, side="right"), 0, targets.size - 1)
    lower = np.clip(upper - 1, 0, targets.size - 1)
    diff_upper = np.abs(targets[upper] - stamps)
    diff_lower = np.abs(stamps - targets[lower])
    best = np.where(diff_lower <= diff_upper, lower, upper)
    diff = np.minimum(diff_lower, diff_upper)
    keep = diff <= max_diff_ns
    return np.flatnonzero(keep).astype(np.int64), best[keep].astype(np.int64)


def associate(estimate: Trajectory, reference: Trajectory, max_diff_ns: int = DEFAULT_MAX_DIFF_NS) -> Association:
    """Nearest-neighbour pairs of estimate and reference poses within ``max_diff_ns`` (evo-compatible).

    Raises ``ValueError`` if no pair is found.
    """
    if max_diff_ns < 0:
        raise ValueError(f"max_diff_ns must be >= 0, got {max_diff_ns}")
    if len(estimate) > len(reference):
        ref_idx, est_idx = match_nearest(reference.stamps_ns, estimate.stamps_ns, max_diff_ns)
    else:
        est_idx, ref_idx = match_nearest(estimate.stamps_ns, reference.stamps_ns, max_diff_ns)
    if est_idx.size == 0:
        raise ValueError(
            f"no estimate stamp within {max_diff_ns * 1e-9:g} s of a reference stamp "
            f"(estimate {len(estimate)} poses, reference {len(reference)} poses)"
        )
    return Association(
        estimate.stamps_ns[est_idx], estimate.poses[est_idx], reference.poses[ref_idx], est_idx, ref_idx
    )


def interpolate_reference(
    reference: Trajectory, stamps_ns: npt.ArrayLike, max_gap_ns: int = DEFAULT_MAX_GAP_NS
) -> tuple[Trajectory, IntArray]:
    """Reference poses at ``stamps_ns`` (linear position, slerp rotation) and the indices of the stamps kept.

    A stamp is kept if it lies within ``[reference first, reference last]`` and the bracketing reference
    poses are at most ``max_gap_ns`` apart.
    """
    query = np.asarray(stamps_ns, dtype=np.int64)
    ref_t = reference.stamps_ns
    if len(reference) == 0:
        raise ValueError("cannot interpolate an empty reference trajectory")
    upper = np.clip(np.searchsorted(ref_t, query, side="left"), 0, len(reference) - 1)
    lower = np.where(ref_t[upper] == query, upper, np.maximum(upper - 1, 0))
    inside = (query >= ref_t[0]) & (query <= ref_t[-1])
    gap = ref_t[upper] - ref_t[lower]
    keep = np.flatnonzero(inside & (gap <= max_gap_ns))
    poses = np.empty((keep.size, 4, 4))
    for out, k in enumerate(keep):
        t0, t1 = reference.poses[lower[k]], reference.poses[upper[k]]
        span = int(gap[k])
        u = 0.0 if span == 0 else float(query[k] - ref_t[lower[k]]) / span
        delta = rotvec_from_matrix(t0[:3, :3].T @ t1[:3, :3])
        rotation = t0[:3, :3] @ matrix_from_rotvec(u * delta)
        poses[out] = make_transform(rotation, (1.0 - u) * t0[:3, 3] + u * t1[:3, 3])
    return Trajectory(query[keep], poses), keep.astype(np.int64)
