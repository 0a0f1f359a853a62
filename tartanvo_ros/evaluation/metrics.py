"""Trajectory error metrics (pure maths on arrays, no I/O).

All poses are (N, 4, 4) float64 ``T_w_b`` arrays of *associated* pairs: ``est[i]`` and ``ref[i]`` belong
to the same instant. Positions are in metres, angles in degrees unless a name says ``rad``.

Definitions (identical to evo 1.38 where evo has the metric; checked against evo in the tests):

- Umeyama alignment (:func:`umeyama_alignment`): the similarity ``x -> s R x + t`` minimising
  ``sum |ref_p - (s R est_p + t)|^2`` (Umeyama 1991); ``s = 1`` for SE(3). Applied to a pose as evo does:
  translation scaled by ``s``, then the rigid ``(R, t)`` left-multiplied.
- ATE: ``|ref_p[i] - aligned_est_p[i]|`` per pose; statistics over poses (:func:`error_statistics`).
- RPE (:func:`relative_pose_errors`): for index pairs ``(i, j)``, ``E = (ref_i^-1 ref_j)^-1 (est_i^-1 est_j)``;
  translation error ``|t(E)|`` (m), rotation error ``angle(R(E))`` (deg). Pairs (:func:`pairs_by_frames`,
  :func:`pairs_by_path`) as evo's consecutive (not all-pairs) mode; by path, the path of the *estimate*
  is walked (evo's default ``pairs_from_reference=False``) and a pair closes once it reaches ``delta_m``.
- KITTI ``t_rel``/``r_rel`` (:func:`kitti_relative_errors`): see its docstring.
- Scale modes (:func:`align_poses`): ``se3`` rigid alignment (metric runs), ``sim3`` one similarity
  alignment (monocular runs, scale as estimated), ``oracle`` (:func:`oracle_scaled`: each relative step
  rescaled to the ground-truth step length, integrated, then Sim(3)-aligned; how the TartanVO paper reports).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from tartanvo_ros.evaluation.errors import DegeneratePointSetError
from tartanvo_ros.geometry import make_transform, rotation_angle, se3_inverse

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
ScaleMode = Literal["se3", "sim3", "oracle"]

KITTI_LENGTHS_M: tuple[float, ...] = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)
"""Segment lengths of the KITTI odometry benchmark (evaluate_odometry.cpp ``lengths``)."""

KITTI_STEP_FRAMES = 10
"""First-frame step of the KITTI devkit (``step_size = 10``, one second at KITTI's 10 Hz)."""

ORACLE_MIN_STEP = 1e-12
"""An estimated step shorter than this (estimate units) cannot be given a direction; oracle keeps it."""

SPREAD_RTOL = 1e-9
"""A point set whose second principal spread is below this fraction of its first lies on one line."""


@dataclass(frozen=True)
class Similarity:
    """Similarity ``x -> scale * rotation @ x + translation`` (rotation 3x3, translation (3,) m)."""

    rotation: FloatArray
    translation: FloatArray
    scale: float

    def apply(self, poses: npt.ArrayLike) -> FloatArray:
        """Poses ``T_w_b`` (N, 4, 4) mapped into the target world: ``p -> s R p + t``, ``R_b -> R R_b``."""
        p = np.array(poses, dtype=np.float64)
        p[:, :3, 3] *= self.scale
        return np.asarray(make_transform(self.rotation, self.translation) @ p)

    def matrix(self) -> FloatArray:
        """4x4 matrix ``[[s R, t], [0, 1]]``."""
        return make_transform(self.scale * self.rotation, self.translation)


def umeyama_alignment(source: npt.ArrayLike, target: npt.ArrayLike, with_scale: bool) -> Similarity:
    """Least-squares similarity (``with_scale``) or rigid motion mapping ``source`` (N, 3) onto ``target`` (N, 3).

    Raises ``ValueError`` for mismatched shapes or too few points, :class:`DegeneratePointSetError` (also a
    ``ValueError``) for a degenerate point set (all at one point, collinear).
    """
    x = np.asarray(source, dtype=np.float64)
    y = np.asarray(target, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"source and target must both be (N, 3), got {x.shape} and {y.shape}")
    n = x.shape[0]
    if n < 3:
        raise ValueError(f"Umeyama alignment needs at least 3 points, got {n}")
    mean_x, mean_y = x.mean(axis=0), y.mean(axis=0)
    xc, yc = x - mean_x, y - mean_y
    sigma_x = float(np.sum(xc * xc)) / n
    cov = yc.T @ xc / n
    u, d, vt = np.linalg.svd(cov)
    if np.count_nonzero(d > np.finfo(d.dtype).eps) < 2:
        raise _degenerate(xc, yc)
    s = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0.0:
        s[2, 2] = -1.0
    rotation = u @ s @ vt
    scale = float(np.trace(np.diag(d) @ s) / sigma_x) if with_scale else 1.0
    return Similarity(rotation, mean_y - scale * rotation @ mean_x, scale)


def point_spread(points: npt.ArrayLike) -> str | None:
    """``"all at one point"`` or ``"all on one line"`` for a degenerate (N, 3) point set, None if it spans a plane."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if p.shape[0] < 2:
        return "all at one point"
    sv = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
    if not sv[0] > np.finfo(np.float64).tiny:
        return "all at one point"
    if not sv[1] > SPREAD_RTOL * sv[0]:
        return "all on one line"
    return None


def _degenerate(source_centred: FloatArray, target_centred: FloatArray) -> DegeneratePointSetError:
    """The error for a rank < 2 covariance, saying which point set is degenerate and how."""
    source, target = point_spread(source_centred), point_spread(target_centred)
    parts = [f"the {name} points are {spread}" for name, spread in (("source", source), ("target", target)) if spread]
    why = " and ".join(parts) or "the source and target points do not vary together in two directions"
    message = f"degenerate point set (rank < 2 covariance): {why}; Umeyama alignment is not possible"
    return DegeneratePointSetError(message, source, target)


def error_statistics(errors: npt.ArrayLike) -> dict[str, float]:
    """``rmse``, ``mean``, ``median``, ``std`` (population), ``min``, ``max`` of a non-empty error vector."""
    e = np.asarray(errors, dtype=np.float64).reshape(-1)
    if e.size == 0:
        raise ValueError("no errors to summarise")
    return {
        "rmse": float(np.sqrt(np.mean(e * e))),
        "mean": float(np.mean(e)),
        "median": float(np.median(e)),
        "std": float(np.std(e)),
        "min": float(np.min(e)),
        "max": float(np.max(e)),
    }


def _check_pair(est_poses: FloatArray, ref_poses: FloatArray) -> None:
    """Raise unless both are (N, 4, 4) with the same N."""
    if est_poses.shape != ref_poses.shape or est_poses.ndim != 3 or est_poses.shape[1:] != (4, 4):
        raise ValueError(f"estimate and reference poses must both be (N, 4, 4), got {est_poses.shape} and {ref_poses.shape}")


def ate_errors(est_positions: npt.ArrayLike, ref_positions: npt.ArrayLike) -> FloatArray:
    """Absolute translation error per pose, ``|ref_p - est_p|`` (m), of already aligned positions (N, 3)."""
    e = np.asarray(est_positions, dtype=np.float64)
    r = np.asarray(ref_positions, dtype=np.float64)
    if e.shape != r.shape:
        raise ValueError(f"position arrays differ in shape: {e.shape} vs {r.shape}")
    return np.asarray(np.linalg.norm(r - e, axis=1))


def trajectory_distances(positions: npt.ArrayLike) -> FloatArray:
    """Cumulative path length (m) at each pose, starting at 0 (devkit ``trajectoryDistances``)."""
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    if p.shape[0] == 0:
        raise ValueError("no positions: a path needs at least one pose")
    steps = np.linalg.norm(np.diff(p, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def path_length(positions: npt.ArrayLike) -> float:
    """Total path length (m) of a polyline of positions (N, 3); 0 for fewer than two positions."""
    return float(trajectory_distances(positions)[-1])


def pairs_by_frames(count: int, delta: int = 1) -> IntArray:
    """Consecutive index pairs ``(i, i + delta)`` for i = 0, delta, 2 delta, ... (evo, ``all_pairs=False``)."""
    if delta < 1:
        raise ValueError(f"delta must be >= 1 frame, got {delta}")
    ids = np.arange(0, count, delta, dtype=np.int64)
    return np.stack([ids[:-1], ids[1:]], axis=1) if ids.size > 1 else np.zeros((0, 2), dtype=np.int64)


def pairs_by_path(positions: npt.ArrayLike, delta_m: float) -> IntArray:
    """Consecutive index pairs along the path: a pair closes when the walked path reaches ``delta_m`` (m).

    Same as evo's ``filter_pairs_by_path(all_pairs=False)``: the path counter restarts at each pair end.
    """
    if not delta_m > 0.0:
        raise ValueError(f"delta_m must be positive, got {delta_m}")
    steps = np.linalg.norm(np.diff(np.asarray(positions, dtype=np.float64), axis=0), axis=1)
    ids = [0]
    walked = 0.0
    for i, step in enumerate(steps, start=1):
        walked += float(step)
        if walked >= delta_m:
            ids.append(i)
            walked = 0.0
    arr = np.array(ids, dtype=np.int64)
    return np.stack([arr[:-1], arr[1:]], axis=1) if arr.size > 1 else np.zeros((0, 2), dtype=np.int64)


def relative_pose_errors(
    est_poses: npt.ArrayLike, ref_poses: npt.ArrayLike, pairs: npt.ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """RPE translation (m) and rotation (deg) for each index pair: ``E = (ref_i^-1 ref_j)^-1 (est_i^-1 est_j)``."""
    est = np.asarray(est_poses, dtype=np.float64)
    ref = np.asarray(ref_poses, dtype=np.float64)
    _check_pair(est, ref)
    ij = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    trans = np.empty(ij.shape[0])
    rot = np.empty(ij.shape[0])
    for k, (i, j) in enumerate(ij):
        ref_rel = se3_inverse(ref[i]) @ ref[j]
        est_rel = se3_inverse(est[i]) @ est[j]
        err = se3_inverse(ref_rel) @ est_rel
        trans[k] = np.linalg.norm(err[:3, 3])
        rot[k] = np.degrees(rotation_angle(err[:3, :3]))
    return trans, rot


@dataclass(frozen=True)
class KittiSegments:
    """Per-segment KITTI errors: first frame, length (m), translation error / length, rotation error / length (rad/m)."""

    first_frame: IntArray
    length_m: FloatArray
    t_err_per_m: FloatArray
    r_err_rad_per_m: FloatArray


def kitti_segment_errors(
    est_poses: npt.ArrayLike,
    ref_poses: npt.ArrayLike,
    lengths_m: tuple[float, ...] = KITTI_LENGTHS_M,
    step_frames: int = KITTI_STEP_FRAMES,
) -> KittiSegments:
    """Segment errors as evaluate_odometry.cpp ``calcSequenceErrors`` (distances from the reference).

    For first frames 0, step, 2 step, ... and each length L: last frame = first index whose reference
    distance exceeds ``dist[first] + L`` (strictly; skipped if none); ``pose_error = (est_f^-1 est_l)^-1
    (ref_f^-1 ref_l)``; ``t_err = |t(pose_error)| / L``, ``r_err = angle(pose_error) / L`` (rad/m).
    The devkit computes in float32 with ``acos((trace - 1) / 2)``; this uses float64 and a quaternion angle.
    """
    est = np.asarray(est_poses, dtype=np.float64)
    ref = np.asarray(ref_poses, dtype=np.float64)
    _check_pair(est, ref)
    if step_frames < 1:
        raise ValueError(f"step_frames must be >= 1, got {step_frames}")
    dist = trajectory_distances(ref[:, :3, 3])
    firsts, lengths, t_errs, r_errs = [], [], [], []
    for first in range(0, len(dist), step_frames):
        for length in lengths_m:
            last = int(np.searchsorted(dist, dist[first] + length, side="right"))
            if last >= len(dist):
                continue
            ref_delta = se3_inverse(ref[first]) @ ref[last]
            est_delta = se3_inverse(est[first]) @ est[last]
            err = se3_inverse(est_delta) @ ref_delta
            firsts.append(first)
            lengths.append(length)
            t_errs.append(float(np.linalg.norm(err[:3, 3])) / length)
            r_errs.append(rotation_angle(err[:3, :3]) / length)
    return KittiSegments(
        np.array(firsts, dtype=np.int64), np.array(lengths), np.array(t_errs), np.array(r_errs)
    )


def kitti_relative_errors(
    est_poses: npt.ArrayLike,
    ref_poses: npt.ArrayLike,
    lengths_m: tuple[float, ...] = KITTI_LENGTHS_M,
    step_frames: int = KITTI_STEP_FRAMES,
) -> tuple[float, float] | None:
    """KITTI odometry ``(t_rel [%], r_rel [deg / 100 m])``, or None if the path is shorter than every length.

    As the devkit (evaluate_odometry.cpp ``saveStats``): the mean over *all* segments (all first frames,
    all lengths pooled) of ``t_err / L`` and of ``r_err / L``; ``t_rel = 100 * mean(t_err / L)``,
    ``r_rel = mean(r_err / L) * (180 / pi) * 100``. The devkit's own stats.txt holds the raw means (m/m,
    rad/m); the KITTI web tables print ``t_rel`` in % and rotation in deg/m, papers usually deg/100 m.

    The TartanVO repository (``evaluator/evaluate_kitti.py``) differs: first-frame step 1 instead of 10;
    it first averages per length, then averages those per-length means (segments of long lengths, being
    fewer, weigh more); its rotation is mean(r_err / L) in deg/m (no factor 100), its translation a
    fraction (no factor 100). Use ``step_frames=1`` for the step; the averaging is not reproduced here.
    """
    seg = kitti_segment_errors(est_poses, ref_poses, lengths_m, step_frames)
    if seg.first_frame.size == 0:
        return None
    return float(np.mean(seg.t_err_per_m) * 100.0), float(np.degrees(np.mean(seg.r_err_rad_per_m)) * 100.0)


def oracle_scaled(est_poses: npt.ArrayLike, ref_poses: npt.ArrayLike) -> FloatArray:
    """Estimate re-integrated with each relative step's translation rescaled to the reference step length.

    Step ``k``: ``M = est_{k-1}^-1 est_k``; its translation is scaled to ``|ref_p[k] - ref_p[k-1]|`` (m);
    a step shorter than ``ORACLE_MIN_STEP`` is kept as is (no direction to scale). Starts at ``est[0]``.
    """
    est = np.asarray(est_poses, dtype=np.float64)
    ref = np.asarray(ref_poses, dtype=np.float64)
    _check_pair(est, ref)
    out = np.empty_like(est)
    if est.shape[0] == 0:
        return out
    out[0] = est[0]
    ref_steps = np.linalg.norm(np.diff(ref[:, :3, 3], axis=0), axis=1)
    for k in range(1, est.shape[0]):
        step = se3_inverse(est[k - 1]) @ est[k]
        norm = float(np.linalg.norm(step[:3, 3]))
        if norm >= ORACLE_MIN_STEP:
            step[:3, 3] *= ref_steps[k - 1] / norm
        out[k] = out[k - 1] @ step
    return out


def align_poses(est_poses: npt.ArrayLike, ref_poses: npt.ArrayLike, mode: ScaleMode) -> tuple[FloatArray, Similarity]:
    """Estimate aligned to the reference for a scale mode (``se3``, ``sim3`` or ``oracle``) and the alignment used.

    For ``oracle`` the alignment applies to :func:`oracle_scaled` of the estimate, not to the estimate.
    """
    est = np.asarray(est_poses, dtype=np.float64)
    ref = np.asarray(ref_poses, dtype=np.float64)
    _check_pair(est, ref)
    if mode == "oracle":
        est = oracle_scaled(est, ref)
    elif mode not in ("se3", "sim3"):
        raise ValueError(f"unknown scale mode {mode!r}, expected 'se3', 'sim3' or 'oracle'")
    alignment = umeyama_alignment(est[:, :3, 3], ref[:, :3, 3], with_scale=mode != "se3")
    return alignment.apply(est), alignment


def tracking_rate(frames_tracked: int, frames_total: int) -> float:
    """Fraction of input frames that have a finite pose estimate."""
    if frames_total <= 0:
        raise ValueError(f"frames_total must be positive, got {frames_total}")
    if not 0 <= frames_tracked <= frames_total:
        raise ValueError(f"frames_tracked must be in [0, {frames_total}], got {frames_tracked}")
    return frames_tracked / frames_total
