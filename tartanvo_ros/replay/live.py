"""Live replay: spawn ``tartanvo_node`` (``python -m tartanvo_ros.node``), publish the recording into the ROS
graph and record ``/tartanvo/odom``.

The harness publishes the frames it would feed offline (rectified ``mono8`` or ``bgr8`` images (as recorded) on
``/tartanvo_replay/image`` with a pinhole CameraInfo of the rectified intrinsics, the node started with
``rectified_input:=true``), so both modes run the same pixels through the same ``VOSession`` and
``TrajectoryIntegrator``. Pacing:

- ``rate == 0`` (lockstep, default): each image is published only after the node has handled the
  previous one (its odometry arrived, or its ``/diagnostics`` counters, published every 50 ms, show it was
  processed or dropped), so nothing is dropped and the trajectory equals the offline one;
- ``rate > 0``: images at the recording's time stamps scaled by ``rate`` (1 = real time); frames the node
  cannot keep up with are dropped by it (load shedding) and reported.

A frame whose stamp is not after the last one sent is not sent and has no pose (rejected, as the offline session
rejects it): odometry is matched to frames by stamp.

Discovery is awaited by matching counts, not sleeps; the caller's ``ROS_DOMAIN_ID`` and
``ROS_AUTOMATIC_DISCOVERY_RANGE`` are inherited by the node.
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import threading
import time
import warnings
from collections.abc import Collection, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

import numpy as np
import numpy.typing as npt

from tartanvo_ros.geometry import make_transform, matrix_from_quat_xyzw
from tartanvo_ros.node_params import DEFAULT_CAMERA_TO_BASE, transform_from_camera_to_base
from tartanvo_ros.replay.errors import LiveModeError, NoFramesError, ReplayWarning
from tartanvo_ros.replay.offline import Progress, RunResult, rectified_input
from tartanvo_ros.replay.recording import RawFrame
from tartanvo_ros.spinning import SpinStopTimeout, SpinThread

FloatArray = npt.NDArray[np.float64]
IMAGE_TOPIC = "/tartanvo_replay/image"
CAMERA_INFO_TOPIC = "/tartanvo_replay/camera_info"
ODOM_TOPIC = "/tartanvo/odom"
DIAGNOSTICS_PERIOD_S = 0.05


@dataclass(frozen=True)
class LiveConfig:
    """How the node is started and paced: checkpoint, matcher and DIS preset ('' = the file's), motion source,
    threads, rate, timeouts (s), inference backend."""

    checkpoint: Path
    matcher: str = ""
    dis_preset: str = ""
    motion: str = "refined"
    num_threads: int = 1
    rate: float = 0.0
    startup_timeout_s: float = 120.0
    frame_timeout_s: float = 30.0
    inference_backend: str = "auto"


def node_command(config: LiveConfig) -> list[str]:
    """The ``python -m tartanvo_ros.node`` command line with the replay's parameters and remappings."""
    strings = {
        "checkpoint": str(config.checkpoint),
        "matcher": config.matcher,
        "dis_preset": config.dis_preset,
        "motion": config.motion,
        "inference_backend": config.inference_backend,
        "qos_reliability": "reliable",
        "rectified_input": "true",
    }
    numbers = {"num_threads": config.num_threads, "qos_depth": 10, "diagnostics_period_s": DIAGNOSTICS_PERIOD_S}
    args = [sys.executable, "-m", "tartanvo_ros.node", "--ros-args"]
    for name, text in strings.items():  # YAML single-quoted, so 'true' or '' stay strings
        args += ["-p", f"{name}:='" + text.replace("'", "''") + "'"]
    for name, number in numbers.items():
        args += ["-p", f"{name}:={number}"]
    args += ["-p", "publish_tf:=false", "-p", "use_tf_extrinsic:=false"]
    return args + ["-r", f"image:={IMAGE_TOPIC}", "-r", f"camera_info:={CAMERA_INFO_TOPIC}"]


class _Recorder:
    """Odometry and node diagnostics as they arrive (executor thread), with a condition to wait on."""

    def __init__(self) -> None:
        self.cond = threading.Condition()
        self.odom: dict[int, FloatArray] = {}
        self.odom_received = 0
        self.counters: dict[str, int] = {}

    def on_odom(self, msg: Any) -> None:
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        pose = make_transform(matrix_from_quat_xyzw([q.x, q.y, q.z, q.w]), [p.x, p.y, p.z])
        with self.cond:
            self.odom[stamp] = pose
            self.odom_received += 1
            self.cond.notify_all()

    def on_diagnostics(self, msg: Any) -> None:
        for status in msg.status:
            if not status.name.startswith("tartanvo_node"):
                continue
            values = {kv.key: kv.value for kv in status.values}
            with self.cond:
                for key in ("frames_processed", "dropped_total", "camera_model_builds", "dropped_stale", "odometry_published"):
                    if key in values:
                        self.counters[key] = int(values[key])
                self.cond.notify_all()

    def handled(self) -> int:
        """Frames the node processed or dropped (CameraInfo rejections included, as the node counts them)."""
        return self.counters.get("frames_processed", 0) + self.counters.get("dropped_total", 0)

    def processed(self) -> int:
        """Frames the node processed (not dropped)."""
        return self.counters.get("frames_processed", 0)

    def all_odometry_arrived(self) -> bool:
        """Every odometry message the node had published when it sent the latest counters has arrived (the node
        counts a frame only after publishing its odometry, but the two topics arrive in no guaranteed order)."""
        return self.odom_received >= self.counters.get("odometry_published", 0)


def _wait(recorder: _Recorder, predicate: Any, timeout_s: float, process: subprocess.Popen[bytes], what: str, log: Path) -> None:
    deadline = time.monotonic() + timeout_s
    with recorder.cond:
        while not predicate():
            if process.poll() is not None:
                raise LiveModeError(f"tartanvo_node exited with code {process.returncode} while {what}: {_node_log_line(log)}")
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise LiveModeError(f"timed out after {timeout_s:g} s {what}; node log: {_node_log_line(log)}")
            recorder.cond.wait(min(remaining, 0.1))


def _node_log_line(log: Path) -> str:
    """The node log's first ``[FATAL]``/``[ERROR]`` line, else its last line (for one-line error messages)."""
    lines = [line for line in log.read_text(errors="replace").splitlines() if line.strip()] if log.exists() else []
    errors = [line for line in lines if "[FATAL]" in line or "[ERROR]" in line]
    return (errors or lines or ["(no output)"])[0 if errors else -1]


def _camera_info(msg_type: Any, frame: RawFrame, stamp: Any, header_type: Any) -> Any:
    """Pinhole CameraInfo (no distortion, K = P) of the rectified intrinsics of ``frame``."""
    k = frame.camera.rectified_intrinsics
    msg = msg_type()
    msg.header = header_type(stamp=stamp, frame_id="camera_optical_frame")
    msg.width, msg.height = k.width, k.height
    msg.distortion_model = "plumb_bob"
    msg.d = [0.0] * 5
    msg.k = [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0]
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    msg.p = [k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return msg


def run_live(
    frames: Iterator[RawFrame], config: LiveConfig, *, max_frames: Optional[int] = None, progress: Optional[Progress] = None
) -> RunResult:
    """Replay ``frames`` through a spawned node and return its odometry per frame (see the module docstring)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import CameraInfo, Image
    from std_msgs.msg import Header

    from msg_adapters import ns_to_time, numpy_to_image
    from builtin_interfaces.msg import Time

    log = Path(tempfile.mkstemp(prefix="tartanvo_node_", suffix=".log")[1])
    context = rclpy.Context()
    rclpy.init(context=context)
    recorder = _Recorder()
    process: Optional[subprocess.Popen[bytes]] = None
    executor = SingleThreadedExecutor(context=context)
    spinner = SpinThread(executor)
    completed = False  # the run's body reached its end (else an error is on its way out)
    try:
        node = rclpy.create_node("tartanvo_replay", context=context)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        image_pub = node.create_publisher(Image, IMAGE_TOPIC, qos)
        info_pub = node.create_publisher(CameraInfo, CAMERA_INFO_TOPIC, qos)
        node.create_subscription(Odometry, ODOM_TOPIC, recorder.on_odom, QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        node.create_subscription(DiagnosticArray, "/diagnostics", recorder.on_diagnostics, qos)
        executor.add_node(node)
        spinner.start()
        with open(log, "wb") as log_file:
            process = subprocess.Popen(node_command(config), stdout=log_file, stderr=subprocess.STDOUT, env=dict(os.environ))
        _wait(
            recorder,
            lambda: image_pub.get_subscription_count() > 0 and info_pub.get_subscription_count() > 0
            and bool(recorder.counters) and node.count_publishers(ODOM_TOPIC) > 0,
            config.startup_timeout_s, process, "waiting for tartanvo_node to start and match", log,
        )
        start = time.perf_counter()
        stamps: list[int] = []
        first_stamp: Optional[int] = None
        # The odom origin is the first frame the node processes (it answers it with no odometry); frames before
        # it that the node dropped have no pose. Until it is known, frames go in lockstep whatever the rate, and
        # rate pacing counts from it.
        origin: Optional[int] = None
        pace_from = (start, 0)
        # Frames not after the last one sent are not sent (the offline session rejects them too); odometry is keyed
        # by stamp, so a repeated stamp would take another frame's pose.
        not_sent: set[int] = set()
        last_sent: Optional[int] = None
        for frame in frames:
            if max_frames is not None and len(stamps) >= max_frames:
                break
            if last_sent is not None and frame.stamp_ns <= last_sent:
                not_sent.add(len(stamps))
                stamps.append(frame.stamp_ns)
                if progress is not None:
                    progress(len(stamps))
                continue
            pixels, _ = rectified_input(frame)
            stamp = ns_to_time(frame.stamp_ns, Time)
            if first_stamp is None:
                first_stamp = frame.stamp_ns
                info_pub.publish(_camera_info(CameraInfo, frame, stamp, Header))
                _wait(recorder, lambda: recorder.counters.get("camera_model_builds", 0) > 0, config.frame_timeout_s,
                      process, "waiting for the node to take the CameraInfo", log)
            elif config.rate > 0 and origin is not None:
                due = pace_from[0] + (frame.stamp_ns - pace_from[1]) * 1e-9 / config.rate
                time.sleep(max(0.0, due - time.perf_counter()))
            with recorder.cond:
                processed_before = recorder.processed()
            encoding = "mono8" if pixels.ndim == 2 else "bgr8"
            image_pub.publish(numpy_to_image(pixels, encoding, Image, stamp_ns=frame.stamp_ns, frame_id="camera_optical_frame"))
            stamps.append(frame.stamp_ns)
            last_sent = frame.stamp_ns
            if config.rate <= 0 or origin is None:
                # handled by count of frames sent, not by a rise of the counter: the counters lag the odometry by
                # up to a diagnostics period, so a rise may still be the previous frame's
                _wait(recorder, lambda s=frame.stamp_ns, n=len(stamps) - len(not_sent): s in recorder.odom or recorder.handled() >= n,
                      config.frame_timeout_s, process, f"waiting for the node to handle frame {len(stamps)}", log)
            if origin is None:
                with recorder.cond:  # no odometry before the origin: the counters tell this frame's fate
                    if recorder.processed() > processed_before:
                        origin = len(stamps) - 1
                        pace_from = (time.perf_counter(), frame.stamp_ns)
            if progress is not None:
                progress(len(stamps))
        if last_sent is None:
            raise NoFramesError("the recording yielded no usable image frame")
        _wait(recorder, lambda: last_sent in recorder.odom
              or (recorder.handled() >= len(stamps) - len(not_sent) and recorder.all_odometry_arrived()),
              config.frame_timeout_s, process, "waiting for the last frame", log)
        runtime = time.perf_counter() - start
        completed = True
    finally:
        if process is not None and process.poll() is None:
            process.terminate()
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        log.unlink(missing_ok=True)
        _shut_down(spinner, executor, context, failing=not completed)
    return _result(stamps, recorder.odom, runtime, origin, not_sent)


def _shut_down(spinner: SpinThread, executor: Any, context: Any, failing: bool) -> None:
    """Stop spinning, then shut the executor and the context down. If a recorder callback outlasts the stop (it
    would crash under a shut-down executor), both stay up: a ``LiveModeError``, or only a warning while another
    error (``failing``) is already on its way out, so that it is the one reported."""
    try:
        spinner.stop()  # out of the wait set before the executor and the context go away
    except SpinStopTimeout as exc:
        if not failing:
            raise LiveModeError(f"cannot shut the recorder down cleanly: {exc}") from exc
        warnings.warn(f"the recorder was not shut down cleanly: {exc}", ReplayWarning)
        return
    executor.shutdown()
    context.try_shutdown()


def _result(
    stamps: list[int], odom: dict[int, FloatArray], runtime_s: float, origin: Optional[int], not_sent: Collection[int] = ()
) -> RunResult:
    """RunResult of the recorded odometry: ``stamps[origin]`` is the identity (None: the node processed no frame);
    the frames at indices ``not_sent`` (stamp not after the previous frame's) are NaN and count as rejected, the
    others without odometry are NaN and count as dropped."""
    poses = np.full((len(stamps), 4, 4), np.nan)
    dropped = 0
    for i, stamp in enumerate(stamps):
        if i == origin:
            poses[i] = np.eye(4)
        elif i in not_sent:
            continue
        elif stamp in odom:
            poses[i] = odom[stamp]
        else:
            dropped += 1
    T_base_cam = transform_from_camera_to_base(DEFAULT_CAMERA_TO_BASE)
    return RunResult(np.asarray(stamps, dtype=np.int64), poses, T_base_cam, len(not_sent), runtime_s, dropped)
