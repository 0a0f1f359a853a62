"""A validated, timestamped trajectory of rigid poses ``T_w_b`` (body/camera ``b`` in world ``w``)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from tartanvo_ros.geometry import matrix_from_quat_xyzw, quat_xyzw_from_matrix

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

ROTATION_TOL = 1e-4
"""Max ``|R^T R - I|`` (any entry) and ``|det R - 1|`` accepted; 6-digit KITTI files are ~1e-6 off."""

QUAT_NORM_TOL = 1e-3
"""Max ``| |q| - 1 |`` accepted for an input quaternion (it is normalised afterwards)."""


def _check_stamps(stamps_ns: IntArray) -> None:
    """Raise ``ValueError`` unless stamps are strictly increasing (no duplicates, sorted)."""
    if stamps_ns.size < 2:
        return
    steps = np.diff(stamps_ns)
    duplicates = np.flatnonzero(steps == 0)
    if duplicates.size:
        i = int(duplicates[0])
        raise ValueError(f"duplicate stamp {int(stamps_ns[i])} ns at indices {i} and {i + 1}")
    unsorted = np.flatnonzero(steps < 0)
    if unsorted.size:
        i = int(unsorted[0])
        raise ValueError(
            f"stamps are not sorted: index {i + 1} ({int(stamps_ns[i + 1])} ns) "
            f"is earlier than index {i} ({int(stamps_ns[i])} ns)"
        )


def _check_poses(poses: FloatArray) -> None:
    """Raise ``ValueError`` unless every 4x4 pose is finite and rigid (orthonormal, det +1, last row 0 0 0 1)."""
    bad = np.flatnonzero(~np.isfinite(poses).all(axis=(1, 2)))
    if bad.size:
        raise ValueError(f"pose {int(bad[0])} is not finite ({bad.size} non-finite poses in total)")
    last_row_err = np.abs(poses[:, 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=1)
    bad = np.flatnonzero(last_row_err > 0.0)
    if bad.size:
        raise ValueError(f"pose {int(bad[0])} has last row {poses[bad[0], 3].tolist()}, expected [0, 0, 0, 1]")
    r = poses[:, :3, :3]
    ortho_err = np.abs(np.einsum("nji,njk->nik", r, r) - np.eye(3)).max(axis=(1, 2))
    det_err = np.abs(np.linalg.det(r) - 1.0)
    bad = np.flatnonzero((ortho_err > ROTATION_TOL) | (det_err > ROTATION_TOL))
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"pose {i} has no rotation matrix: max|R^T R - I| = {ortho_err[i]:.3g}, "
            f"det R = {np.linalg.det(r[i]):.6g} (tolerance {ROTATION_TOL})"
        )


@dataclass(frozen=True)
class Trajectory:
    """Poses ``T_w_b`` (N, 4, 4) float64 at strictly increasing stamps ``stamps_ns`` (N,) int64 nanoseconds.

    Positions are in metres (or in the estimate's unknown monocular scale). Construction validates and
    raises ``ValueError`` with the first offending index.
    """

    stamps_ns: IntArray
    poses: FloatArray

    def __post_init__(self) -> None:
        stamps = np.asarray(self.stamps_ns)
        if stamps.ndim != 1:
            raise ValueError(f"stamps_ns must be 1-D, got shape {stamps.shape}")
        if stamps.size and not np.issubdtype(stamps.dtype, np.integer):
            raise ValueError(f"stamps_ns must be integer nanoseconds, got dtype {stamps.dtype}")
        stamps = stamps.astype(np.int64)
        poses = np.asarray(self.poses, dtype=np.float64)
        if poses.ndim != 3 or poses.shape[1:] != (4, 4):
            raise ValueError(f"poses must have shape (N, 4, 4), got {poses.shape}")
        if poses.shape[0] != stamps.shape[0]:
            raise ValueError(f"{stamps.shape[0]} stamps but {poses.shape[0]} poses")
        _check_stamps(stamps)
        _check_poses(poses)
        stamps.setflags(write=False)
        poses.setflags(write=False)
        object.__setattr__(self, "stamps_ns", stamps)
        object.__setattr__(self, "poses", poses)

    @classmethod
    def from_positions_quats(
        cls, stamps_ns: npt.ArrayLike, positions: npt.ArrayLike, quat_xyzw: npt.ArrayLike
    ) -> Trajectory:
        """Build from positions (N, 3) and unit quaternions ``quat_xyzw`` (N, 4); |q| must be 1 within 1e-3."""
        p = np.asarray(positions, dtype=np.float64)
        q = np.asarray(quat_xyzw, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"positions must have shape (N, 3), got {p.shape}")
        if q.shape != (p.shape[0], 4):
            raise ValueError(f"quat_xyzw must have shape ({p.shape[0]}, 4), got {q.shape}")
        norms = np.linalg.norm(q, axis=1)
        bad = np.flatnonzero(~(np.abs(norms - 1.0) <= QUAT_NORM_TOL))
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"quaternion {i} {q[i].tolist()} has norm {norms[i]:.6g}, expected 1 +- {QUAT_NORM_TOL}")
        poses = np.tile(np.eye(4), (p.shape[0], 1, 1))
        for i in range(p.shape[0]):
            poses[i, :3, :3] = matrix_from_quat_xyzw(q[i])
        poses[:, :3, 3] = p
        return cls(np.asarray(stamps_ns), poses)

    def __len__(self) -> int:
        return int(self.stamps_ns.shape[0])

    @property
    def positions(self) -> FloatArray:
        """Positions of ``b`` in ``w`` (N, 3)."""
        return np.asarray(self.poses[:, :3, 3])

    @property
    def quat_xyzw(self) -> FloatArray:
        """Orientations as unit quaternions ``[x, y, z, w]`` with ``w >= 0`` (N, 4)."""
        return np.array([quat_xyzw_from_matrix(t[:3, :3]) for t in self.poses]).reshape(-1, 4)

    @property
    def stamps_s(self) -> FloatArray:
        """Stamps in float seconds (loses sub-microsecond precision for epoch stamps; for display only)."""
        return self.stamps_ns.astype(np.float64) * 1e-9

    def subset(self, indices: npt.ArrayLike) -> Trajectory:
        """Trajectory of the poses at ``indices`` (must keep stamps strictly increasing)."""
        idx = np.asarray(indices, dtype=np.int64)
        return Trajectory(self.stamps_ns[idx], self.poses[idx])


def finite_subset(stamps_ns: npt.ArrayLike, poses: npt.ArrayLike) -> tuple[Trajectory, int]:
    """Trajectory of the finite poses among (N, 4, 4) ``poses`` and the number dropped (frames marked lost)."""
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim != 3 or p.shape[1:] != (4, 4):
        raise ValueError(f"poses must have shape (N, 4, 4), got {p.shape}")
    keep = np.isfinite(p).all(axis=(1, 2))
    return Trajectory(np.asarray(stamps_ns)[keep], p[keep]), int(p.shape[0] - np.count_nonzero(keep))
