"""Trajectories from messages and files: ground truth and estimates for scoring, all as camera poses ``T_w_c``.

Supported message types (ROS 2 names; ROS 1 bags are mapped to them by rosbags):
``geometry_msgs/TransformStamped`` (Vicon), ``geometry_msgs/PoseStamped``, ``PoseWithCovarianceStamped``,
``nav_msgs/Odometry`` (T265 ``/camera/pose/sample``, the node's ``/tartanvo/odom``) and
``geometry_msgs/PointStamped`` (Leica: position only, so only translation metrics are meaningful).
Files: TUM (8 columns), KITTI (12 columns, with a times file or a frame rate) and the EuRoC ground-truth csv.

A rigid offset ``T_G_C`` (camera in the tracked body's frame) turns body poses into camera poses:
``T_W_C = T_W_G @ T_G_C`` (EuRoC: ``T_BS`` of ``cam0/sensor.yaml``; T265 / Vicon: ``--gt-offset``). Estimates in a
body frame (``tartanvo_node``'s ``/tartanvo/odom`` is ``base_link``) take the same kind of offset (``--est-offset``).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

import numpy as np
import numpy.typing as npt

from msg_adapters.errors import MsgAdapterError
from tartanvo_ros.evaluation.io import read_euroc_groundtruth, read_kitti, read_tum
from tartanvo_ros.evaluation.trajectory import Trajectory
from tartanvo_ros.geometry import make_transform, matrix_from_quat_xyzw
from tartanvo_ros.replay.errors import GroundTruthError, TopicError, TrajectoryFileError, UsageError
from tartanvo_ros.replay.recording import BagRecording, format_topics, is_bag, message_stamp_ns, pick_topic

FloatArray = npt.NDArray[np.float64]

TOPIC_OPTIONS = {"estimate": "--est-topic", "ground truth": "--gt-topic"}
"""The ``tartanvo-replay`` option that names each trajectory's topic, for the error messages."""

POSE_TYPES: tuple[str, ...] = (
    "geometry_msgs/msg/TransformStamped",
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
    "nav_msgs/msg/Odometry",
)
POSITION_TYPES: tuple[str, ...] = ("geometry_msgs/msg/PointStamped",)
TRAJECTORY_TYPES = POSE_TYPES + POSITION_TYPES


@dataclass(frozen=True)
class PoseSeries:
    """A trajectory ``T_w_c`` and where it came from; ``position_only`` if the source has no orientation."""

    trajectory: Trajectory
    source: str
    position_only: bool = False
    child_frame_id: Optional[str] = None
    """The frame whose poses these are, where the messages name it (``Odometry``, ``TransformStamped``)."""

    @property
    def is_body_frame(self) -> bool:
        """The messages name a child frame that is not a camera optical frame (REP-103 ``*_optical_frame``)."""
        return bool(self.child_frame_id) and "optical" not in str(self.child_frame_id)

    def body_frame_warning(self, option: str) -> Optional[str]:
        """Why these poses may not be camera poses (a body frame, and no ``option`` offset applied), else None."""
        if not self.is_body_frame:
            return None
        return (
            f"{self.source} holds poses of frame '{self.child_frame_id}', not of the camera, and no {option} gives the "
            f"camera's pose in it: they are scored as camera poses, so the RPE includes the rotation between "
            f"the two and the ATE their lever arm ({option} 0 0 0 0 0 0 1 says they are camera poses)"
        )


def parse_offset(values: Sequence[float], option: str = "--gt-offset") -> FloatArray:
    """``T_G_C`` (4x4) from ``[x, y, z, qx, qy, qz, qw]`` (metres, ``quat_xyzw``, normalised); a malformed value of
    ``option`` is a :class:`UsageError`."""
    v = np.asarray(values, dtype=np.float64)
    if v.shape != (7,) or not np.all(np.isfinite(v)):
        raise UsageError(f"{option} needs 7 finite numbers x y z qx qy qz qw, got {list(values)}")
    norm = float(np.linalg.norm(v[3:]))
    if norm < 1e-6:
        raise UsageError(f"{option} quaternion {v[3:].tolist()} has zero norm")
    return make_transform(matrix_from_quat_xyzw(v[3:] / norm), v[:3])


def apply_offset(series: PoseSeries, T_G_C: FloatArray, option: str = "--gt-offset") -> PoseSeries:
    """Camera poses ``T_W_G @ T_G_C``; a position-only series accepts only the identity offset."""
    if np.allclose(T_G_C, np.eye(4)):
        return series
    if series.position_only:
        raise GroundTruthError(f"{series.source} has positions only: a rigid offset needs the body's orientation; drop {option}")
    poses = series.trajectory.poses @ T_G_C
    return PoseSeries(Trajectory(series.trajectory.stamps_ns, poses), series.source + " @ T_G_C offset", False)


def _xyz(v: Any) -> list[float]:
    return [float(v.x), float(v.y), float(v.z)]


def _pose_matrix(position: Any, orientation: Any) -> FloatArray:
    q = np.array([orientation.x, orientation.y, orientation.z, orientation.w], dtype=np.float64)
    norm = float(np.linalg.norm(q))
    if not np.isfinite(norm) or abs(norm - 1.0) > 1e-3:
        raise ValueError(f"quaternion {q.tolist()} is not unit length")
    return make_transform(matrix_from_quat_xyzw(q / norm), _xyz(position))


def pose_from_msg(msg: Any, msgtype: str) -> FloatArray:
    """The 4x4 pose carried by a message of ``msgtype`` (rotation identity for ``PointStamped``)."""
    if msgtype == "geometry_msgs/msg/TransformStamped":
        return _pose_matrix(msg.transform.translation, msg.transform.rotation)
    if msgtype == "geometry_msgs/msg/PoseStamped":
        return _pose_matrix(msg.pose.position, msg.pose.orientation)
    if msgtype in ("geometry_msgs/msg/PoseWithCovarianceStamped", "nav_msgs/msg/Odometry"):
        return _pose_matrix(msg.pose.pose.position, msg.pose.pose.orientation)
    if msgtype == "geometry_msgs/msg/PointStamped":
        return make_transform(np.eye(3), _xyz(msg.point))
    raise ValueError(f"unsupported message type {msgtype}")


def series_from_bag_topic(bag: BagRecording, topic: str, msgtype: str) -> PoseSeries:
    """The poses of one topic, sorted; repeated stamps keep the first message.

    Stamps as frames get them (``recording.message_stamp_ns``): the header stamp, else (zero) the bag's log time.
    """
    stamps: list[int] = []
    poses: list[FloatArray] = []
    child_frame: Optional[str] = None
    for _, bag_ns, msg in bag.messages([topic]):
        try:
            stamp = message_stamp_ns(msg, bag_ns)
            pose = pose_from_msg(msg, msgtype)
        except (MsgAdapterError, ValueError, AttributeError):
            bag.skipped.add(f"unusable {topic} message")
            continue
        if np.all(np.isfinite(pose)):
            stamps.append(stamp)
            poses.append(pose)
            if child_frame is None:
                child_frame = str(getattr(msg, "child_frame_id", "")) or None
    if not stamps:
        raise GroundTruthError(f"{bag.path}: topic {topic} holds no usable pose")
    order = np.argsort(np.asarray(stamps, dtype=np.int64), kind="stable")
    sorted_stamps = np.asarray(stamps, dtype=np.int64)[order]
    keep = np.concatenate(([True], np.diff(sorted_stamps) > 0))
    trajectory = Trajectory(sorted_stamps[keep], np.asarray(poses)[order][keep])
    return PoseSeries(trajectory, f"{bag.path.name}:{topic}", msgtype in POSITION_TYPES, child_frame)


def bag_trajectory_topic(bag: BagRecording, override: Optional[str], candidates: Sequence[str], what: str) -> tuple[str, str]:
    """``(topic, msgtype)`` of the trajectory topic for ``what`` (``"estimate"`` or ``"ground truth"``): the override,
    a candidate, or the only pose topic.

    Raises ``TopicError`` naming the bag's pose topics when several leave the choice open, and listing all its topics
    when there is none."""
    topics = bag.topics()
    found = pick_topic(topics, override, candidates, TRAJECTORY_TYPES, what)
    if found is not None:
        return found.name, found.msgtype
    typed = [t for t in topics if t.msgtype in TRAJECTORY_TYPES]
    if typed:
        raise TopicError(
            f"{bag.path}: {len(typed)} topics could be the {what} ({format_topics(typed)}); "
            f"pass the topic explicitly ({TOPIC_OPTIONS[what]})"
        )
    raise TopicError(
        f"{bag.path}: no {what} topic found (need one of {list(TRAJECTORY_TYPES)}); "
        f"topics: {format_topics(topics)}; pass the topic explicitly ({TOPIC_OPTIONS[what]})"
    )


def _count_columns(path: Path) -> int:
    """Number of whitespace/comma separated fields on the first data line of a text file."""
    with open(path, encoding="utf-8") as f:
        for line in f:
            stripped = line.strip()
            if stripped and not stripped.startswith("#"):
                return len(stripped.replace(",", " ").split())
    raise TrajectoryFileError(f"{path} holds no data line")


def read_trajectory_file(
    path: Path,
    *,
    topic: Optional[str] = None,
    times: Optional[Path] = None,
    rate_hz: Optional[float] = None,
    what: str = "estimate",
) -> PoseSeries:
    """A trajectory from a TUM, KITTI or EuRoC csv file, or a pose topic of a bag (format from the content).

    KITTI needs ``times`` (a times.txt) or ``rate_hz``; a bag needs ``topic`` unless it has exactly one pose topic.
    """
    if not path.exists():
        raise TrajectoryFileError(f"{what} not found: {path}")
    if is_bag(path):
        with BagRecording(path) as bag:
            name, msgtype = bag_trajectory_topic(bag, topic, (), what)
            return series_from_bag_topic(bag, name, msgtype)
    try:
        if path.suffix == ".csv":
            return PoseSeries(read_euroc_groundtruth(path), f"{path.name} (EuRoC csv)")
        columns = _count_columns(path)
        if columns == 8:
            return PoseSeries(read_tum(path), f"{path.name} (TUM)")
        if columns == 12:
            if times is None and rate_hz is None:
                raise TrajectoryFileError(f"{path} is a KITTI pose file: give a times file (--times) or a frame rate (--rate-hz)")
            return PoseSeries(read_kitti(path, times_path=times, rate_hz=rate_hz), f"{path.name} (KITTI)")
    except (OSError, UnicodeDecodeError, ValueError, OverflowError) as exc:  # ValueError: StampRangeError too
        raise TrajectoryFileError(f"cannot read {what} {path}: {exc}") from None
    raise TrajectoryFileError(
        f"{path}: {columns} columns; expected TUM (8: t x y z qx qy qz qw), KITTI (12) or a EuRoC csv"
    )
