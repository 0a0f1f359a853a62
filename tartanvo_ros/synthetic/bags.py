"""ROS 2 (sqlite3 / mcap) and ROS 1 bags of synthetic recordings, with the topics real drivers use.

Profiles:

- ``euroc`` (like the EuRoC MAV bags): ``/cam0/image_raw`` (sensor_msgs/Image, mono8, frame ``cam0``),
  ``/cam0/camera_info`` (plumb_bob D = [k1, k2, p1, p2, 0], K, R = I, P = [K | 0]; the real EuRoC bags
  have no CameraInfo, their calibration is in sensor.yaml), and the ground truth of the body (IMU)
  frame ``T_world_body = T_world_cam0 * inv(T_BS)``: either ``/vicon/firefly_sbx/firefly_sbx``
  (geometry_msgs/TransformStamped, 100 Hz, frame ``world``, child ``vicon/firefly_sbx/firefly_sbx``)
  or ``/leica/position`` (geometry_msgs/PointStamped, 20 Hz, frame ``world``). Our Vicon marker
  frame and Leica prism coincide with the body frame (in EuRoC they are offset from it).
- ``realsense`` (realsense-ros 4.x names): ``/camera/camera/infra1/image_rect_raw`` (mono8, 848x480,
  30 Hz, frame ``camera_infra1_optical_frame``), ``/camera/camera/infra1/camera_info`` (plumb_bob,
  D = 0: already rectified) and a T265-like reference ``/camera/pose/sample`` (nav_msgs/Odometry,
  200 Hz, frame ``odom_frame``, child ``camera_pose_frame``) from a second device rigidly mounted at
  ``T_INFRA1_T265`` with drift and noise (see :func:`t265_reference`).

With ``compressed`` (``png`` or ``jpeg``) the camera images are written as ``sensor_msgs/CompressedImage`` on
``<image topic>/compressed`` (image_transport's ``compressed`` transport, format ``"mono8; <codec> compressed "``,
JPEG quality :data:`JPEG_QUALITY`) instead of raw ``sensor_msgs/Image``; CameraInfo stays on the info topic.

Every header stamp equals the message's log time (ns).
"""
from __future__ import annotations

import functools
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

import numpy as np
import numpy.typing as npt
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer
from rosbags.typesys import Stores, get_typestore

from msg_adapters import CODECS, make_header, numpy_to_compressed_image, numpy_to_image, odometry_msg, transform_stamped_msg
from msg_adapters.compressed import TRANSPORT_SUFFIX

from ..geometry import R_BASE_OPTICAL, make_transform, matrix_from_rotvec, rotvec_from_matrix, se3_inverse
from .camera import CameraSpec, euroc_cam0, realsense_infra1
from .euroc import EUROC_T_BS_CAM0, body_poses, gt_stamps_ns
from .sequence import Sequence, SequenceSpec

FloatArray = npt.NDArray[np.float64]

T_INFRA1_T265 = make_transform(R_BASE_OPTICAL.T, [0.0, -0.045, -0.012])
"""Pose of the T265 ``camera_pose_frame`` (x forward, y left, z up) in ``camera_infra1_optical_frame``:
mounted 45 mm above and 12 mm behind the D435 infra1 camera, looking the same way."""

T265_RATE_HZ = 200.0
T265_SCALE_ERROR = 0.008
"""Relative scale error of the reported positions (1 sigma; drawn once per recording)."""
T265_DRIFT_POS = 0.004
"""Position random-walk density (m / sqrt(s)) of the T265-like reference."""
T265_DRIFT_YAW = np.radians(0.1)
"""Yaw random-walk density (rad / sqrt(s))."""
T265_NOISE_POS = 0.001
"""White position noise (m, 1 sigma)."""
T265_NOISE_ROT = np.radians(0.05)
"""White rotation noise (rad, 1 sigma)."""

PROFILES = ("euroc", "realsense")
GROUND_TRUTH = ("vicon", "leica")
JPEG_QUALITY = 95
"""OpenCV JPEG quality (0-100) of ``compressed="jpeg"`` images (compressed_image_transport's default is 80)."""
IMAGE_TYPE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE_TYPE = "sensor_msgs/msg/CompressedImage"


@dataclass(frozen=True)
class Topics:
    """Topic names and frame ids of a profile."""

    image: str
    info: str
    frame_id: str


EUROC_TOPICS = Topics("/cam0/image_raw", "/cam0/camera_info", "cam0")
REALSENSE_TOPICS = Topics("/camera/camera/infra1/image_rect_raw", "/camera/camera/infra1/camera_info",
                          "camera_infra1_optical_frame")
VICON_TOPIC = "/vicon/firefly_sbx/firefly_sbx"
LEICA_TOPIC = "/leica/position"
T265_TOPIC = "/camera/pose/sample"


def euroc_spec(**kwargs: Any) -> SequenceSpec:
    """EuRoC-like sequence: room, MAV trajectory, cam0 752x480 at 20 Hz (``kwargs`` override fields)."""
    base = dict(scene_kind="room", trajectory_kind="mav", camera=euroc_cam0(), rate_hz=20.0)
    base.update(kwargs)
    return SequenceSpec(**base)  # type: ignore[arg-type]


def realsense_spec(**kwargs: Any) -> SequenceSpec:
    """RealSense-walk-like sequence: corridor loop, handheld, infra1 848x480 at 30 Hz."""
    base = dict(scene_kind="corridor", trajectory_kind="handheld", camera=realsense_infra1(), rate_hz=30.0)
    base.update(kwargs)
    return SequenceSpec(**base)  # type: ignore[arg-type]


class _Msgs:
    """Message construction and serialisation for one typestore (ROS 2 CDR or ROS 1)."""

    def __init__(self, ros1: bool) -> None:
        self.ros1 = ros1
        self.ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_JAZZY)
        self.types: dict[str, Any] = dict(self.ts.types)
        self._seq: dict[str, int] = {}

    def _namespace(self, topic: str) -> dict[str, Any]:
        """Type namespace for the next message on ``topic`` (ROS 1: its Header gets the next ``seq``)."""
        if not self.ros1:
            return self.types
        seq = self._seq.get(topic, 0)
        self._seq[topic] = seq + 1
        ns = dict(self.types)
        ns["std_msgs/msg/Header"] = functools.partial(self.ts.types["std_msgs/msg/Header"], seq=seq)
        return ns

    def header(self, topic: str, stamp_ns: int, frame_id: str) -> Any:
        """Header with stamp (ns) and frame id for the next message on ``topic``."""
        ns = self._namespace(topic)
        return make_header(ns["std_msgs/msg/Header"], stamp_ns, frame_id, namespace=ns)

    def serialize(self, msg: Any, msgtype: str) -> bytes:
        if self.ros1:
            return bytes(self.ts.serialize_ros1(msg, msgtype))
        return bytes(self.ts.serialize_cdr(msg, msgtype))

    def image(self, topic: str, image: npt.NDArray[np.uint8], stamp_ns: int, frame_id: str) -> Any:
        return numpy_to_image(image, "mono8", self.types[IMAGE_TYPE], header=self.header(topic, stamp_ns, frame_id))

    def compressed_image(self, topic: str, image: npt.NDArray[np.uint8], stamp_ns: int, frame_id: str, codec: str) -> Any:
        """CompressedImage of the mono8 ``image`` as compressed_image_transport writes it (``codec``: png, jpeg)."""
        return numpy_to_compressed_image(image, codec, self.types[COMPRESSED_IMAGE_TYPE], jpeg_quality=JPEG_QUALITY,
                                         header=self.header(topic, stamp_ns, frame_id))

    def camera_info(self, topic: str, camera: CameraSpec, stamp_ns: int, frame_id: str) -> Any:
        """CameraInfo of ``camera``: D as the images are distorted, R = I, P = [K | 0]."""
        k = camera.K
        p = np.hstack([k, np.zeros((3, 1))])
        arrays = {
            "d": np.array(camera.ros_distortion(), dtype=np.float64),
            "k": k.reshape(-1).copy(),
            "r": np.eye(3).reshape(-1),
            "p": p.reshape(-1),
        }
        if self.ros1:
            arrays = {key.upper(): val for key, val in arrays.items()}
        roi = self.types["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        return self.types["sensor_msgs/msg/CameraInfo"](
            header=self.header(topic, stamp_ns, frame_id), height=camera.height, width=camera.width,
            distortion_model=camera.ros_distortion_model(), binning_x=0, binning_y=0, roi=roi, **arrays,
        )

    def point(self, topic: str, xyz: FloatArray, stamp_ns: int, frame_id: str) -> Any:
        pt = self.types["geometry_msgs/msg/Point"](x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]))
        return self.types["geometry_msgs/msg/PointStamped"](header=self.header(topic, stamp_ns, frame_id), point=pt)

    def transform(self, topic: str, T: FloatArray, stamp_ns: int, frame_id: str, child: str) -> Any:
        return transform_stamped_msg(self.types["geometry_msgs/msg/TransformStamped"], T, stamp_ns, frame_id, child,
                                     namespace=self._namespace(topic))

    def odometry(self, topic: str, T: FloatArray, stamp_ns: int, frame_id: str, child: str,
                 linear: FloatArray, angular: FloatArray, pose_cov: FloatArray, twist_cov: FloatArray) -> Any:
        return odometry_msg(self.types["nav_msgs/msg/Odometry"], T, stamp_ns, frame_id, child, linear=linear,
                            angular=angular, pose_covariance=pose_cov, twist_covariance=twist_cov,
                            namespace=self._namespace(topic))


def t265_reference(seq: Sequence, stamps_ns: list[int], seed: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """T265-like odometry: ``T_odom_pose`` (N, 4, 4), linear and angular velocity in ``camera_pose_frame``.

    ``odom_frame`` is the gravity-aligned start of the T265: origin at its first pose, z up, x along
    its initial heading. The reported pose drifts (scale error ``T265_SCALE_ERROR``, position random
    walk ``T265_DRIFT_POS``, yaw random walk ``T265_DRIFT_YAW``) and carries white noise (``T265_NOISE_POS``, ``T265_NOISE_ROT``); the
    velocities are exact plus 1 % noise.
    """
    rng = np.random.default_rng(seed)
    t = np.array([seq.spec.time_s(s) for s in stamps_ns])
    T_world_pose = seq.trajectory.poses(t) @ T_INFRA1_T265
    x_axis = T_world_pose[0, :3, 0]
    yaw0 = np.arctan2(x_axis[1], x_axis[0])
    T_world_odom = make_transform(matrix_from_rotvec([0.0, 0.0, yaw0]), T_world_pose[0, :3, 3])
    T_odom_pose = se3_inverse(T_world_odom) @ T_world_pose
    T_odom_pose[:, :3, 3] *= 1.0 + T265_SCALE_ERROR * rng.standard_normal()
    dt = np.diff(t, prepend=t[0])
    drift_p = np.cumsum(rng.standard_normal((len(t), 3)) * T265_DRIFT_POS * np.sqrt(dt)[:, None], axis=0)
    drift_yaw = np.cumsum(rng.standard_normal(len(t)) * T265_DRIFT_YAW * np.sqrt(dt))
    noisy = np.empty_like(T_odom_pose)
    for i, T in enumerate(T_odom_pose):
        drift = make_transform(matrix_from_rotvec([0.0, 0.0, drift_yaw[i]]), drift_p[i])
        white = make_transform(matrix_from_rotvec(rng.standard_normal(3) * T265_NOISE_ROT),
                               rng.standard_normal(3) * T265_NOISE_POS)
        noisy[i] = drift @ T @ white
    h = 1e-4
    a = seq.trajectory.poses(t - h) @ T_INFRA1_T265
    b = seq.trajectory.poses(t + h) @ T_INFRA1_T265
    v_world = (b[:, :3, 3] - a[:, :3, 3]) / (2 * h)
    linear = np.einsum("nji,nj->ni", T_world_pose[:, :3, :3], v_world)
    angular = np.array([rotvec_from_matrix(ra[:3, :3].T @ rb[:3, :3]) for ra, rb in zip(a, b)]) / (2 * h)
    linear *= 1.0 + 0.01 * rng.standard_normal(linear.shape)
    angular *= 1.0 + 0.01 * rng.standard_normal(angular.shape)
    return noisy, linear, angular


def _messages(seq: Sequence, msgs: _Msgs, profile: str, ground_truth: str,
              compressed: Optional[str]) -> Iterator[tuple[str, str, int, Any]]:
    """(topic, msgtype, stamp_ns, message) in log-time order; images are rendered lazily, raw Image or (with
    ``compressed``, a codec) CompressedImage on ``<image topic>/compressed``."""
    spec = seq.spec
    topics = EUROC_TOPICS if profile == "euroc" else REALSENSE_TOPICS
    side: list[tuple[int, str, str, Any]] = []  # reference messages, built up front (small)
    if profile == "euroc":
        if ground_truth == "vicon":
            stamps = gt_stamps_ns(spec, 100.0)
            for s, T in zip(stamps, body_poses(seq, stamps, EUROC_T_BS_CAM0)):
                side.append((s, VICON_TOPIC, "geometry_msgs/msg/TransformStamped",
                             msgs.transform(VICON_TOPIC, T, s, "world", "vicon/firefly_sbx/firefly_sbx")))
        else:
            stamps = gt_stamps_ns(spec, 20.0)
            for s, T in zip(stamps, body_poses(seq, stamps, EUROC_T_BS_CAM0)):
                side.append((s, LEICA_TOPIC, "geometry_msgs/msg/PointStamped", msgs.point(LEICA_TOPIC, T[:3, 3], s, "world")))
    else:
        stamps = gt_stamps_ns(spec, T265_RATE_HZ)
        poses, lin, ang = t265_reference(seq, stamps, spec.seed + 7)
        pose_cov = np.diag([1e-4, 1e-4, 1e-4, 1e-5, 1e-5, 1e-5])
        twist_cov = np.diag([1e-3, 1e-3, 1e-3, 1e-4, 1e-4, 1e-4])
        for s, T, v, w in zip(stamps, poses, lin, ang):
            side.append((s, T265_TOPIC, "nav_msgs/msg/Odometry",
                         msgs.odometry(T265_TOPIC, T, s, "odom_frame", "camera_pose_frame", v, w, pose_cov, twist_cov)))
    image_topic = topics.image if compressed is None else f"{topics.image}/{TRANSPORT_SUFFIX}"
    i = 0
    for frame in seq.frames():
        while i < len(side) and side[i][0] <= frame.stamp_ns:
            s, topic, mt, m = side[i]
            yield topic, mt, s, m
            i += 1
        if compressed is None:
            yield image_topic, IMAGE_TYPE, frame.stamp_ns, msgs.image(image_topic, frame.image, frame.stamp_ns,
                                                                       topics.frame_id)
        else:
            yield image_topic, COMPRESSED_IMAGE_TYPE, frame.stamp_ns, msgs.compressed_image(
                image_topic, frame.image, frame.stamp_ns, topics.frame_id, compressed)
        yield topics.info, "sensor_msgs/msg/CameraInfo", frame.stamp_ns, msgs.camera_info(
            topics.info, spec.camera, frame.stamp_ns, topics.frame_id)
    for s, topic, mt, m in side[i:]:
        yield topic, mt, s, m


def ground_truth_offset(profile: str, ground_truth: str = "vicon") -> Optional[FloatArray]:
    """``T_G_C`` (4x4) of the ground truth a bag of ``profile`` holds: the camera's pose in the frame whose poses
    the ground-truth topic gives (``tartanvo-replay --gt-offset``); None for position-only ground truth (Leica).

    EuRoC Vicon: the MAV body (= the marker here), so cam0's ``T_BS``. RealSense: the T265 ``camera_pose_frame``,
    so ``inv(T_INFRA1_T265)``."""
    _check(profile, ground_truth, None)
    if profile == "realsense":
        return se3_inverse(T_INFRA1_T265)
    return EUROC_T_BS_CAM0.copy() if ground_truth == "vicon" else None


def _check(profile: str, ground_truth: str, compressed: Optional[str]) -> None:
    if profile not in PROFILES:
        raise ValueError(f"unknown profile {profile!r}; expected one of {PROFILES}")
    if ground_truth not in GROUND_TRUTH:
        raise ValueError(f"unknown ground truth {ground_truth!r}; expected one of {GROUND_TRUTH}")
    if compressed is not None and compressed not in CODECS:
        raise ValueError(f"unknown image compression {compressed!r}; expected None (raw Image) or one of {CODECS}")


def write_rosbag2(path: str | Path, spec: SequenceSpec, profile: str = "euroc", storage: str = "sqlite3",
                  ground_truth: str = "vicon", compressed: Optional[str] = None) -> Path:
    """Render ``spec`` into a new ROS 2 bag directory ``path`` (``storage``: ``sqlite3`` or ``mcap``).

    ``compressed``: None for raw ``sensor_msgs/Image``, or ``png``/``jpeg`` for ``sensor_msgs/CompressedImage`` on
    ``<image topic>/compressed``.
    """
    _check(profile, ground_truth, compressed)
    plugins = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}
    if storage not in plugins:
        raise ValueError(f"unknown storage {storage!r}; expected 'sqlite3' or 'mcap'")
    msgs = _Msgs(ros1=False)
    seq = Sequence(spec)
    connections: dict[str, Any] = {}
    with Ros2Writer(Path(path), version=9, storage_plugin=plugins[storage]) as writer:
        for topic, msgtype, stamp, msg in _messages(seq, msgs, profile, ground_truth, compressed):
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=msgs.ts)
            writer.write(connections[topic], stamp, msgs.serialize(msg, msgtype))
    return Path(path)


def write_rosbag1(path: str | Path, spec: SequenceSpec, ground_truth: str = "vicon",
                  compressed: Optional[str] = None) -> Path:
    """Render ``spec`` into a ROS 1 ``.bag`` file with the EuRoC topics (ROS 1 Noetic types).

    ``compressed``: as :func:`write_rosbag2` (``/cam0/image_raw/compressed`` instead of ``/cam0/image_raw``).
    """
    _check("euroc", ground_truth, compressed)
    msgs = _Msgs(ros1=True)
    seq = Sequence(spec)
    connections: dict[str, Any] = {}
    with Ros1Writer(Path(path)) as writer:
        for topic, msgtype, stamp, msg in _messages(seq, msgs, "euroc", ground_truth, compressed):
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=msgs.ts)
            writer.write(connections[topic], stamp, msgs.serialize(msg, msgtype))
    return Path(path)
