"""``tartanvo_node``: monocular TartanVO odometry from ``image`` + ``camera_info`` to ``/tartanvo/odom``.

A thin ROS 2 shell over :class:`tartanvo_ros.pipeline.VOSession`. The image callback only stores the newest
message in a depth-1 slot (older pending frames are dropped and counted as ``stale``); two worker threads run
inference on it, so the executor is never blocked by the network: the matching thread admits the frame (in order,
under the state lock) and computes its pair's flow, the motion thread runs the pose network and the refinement and
publishes, so the flow of one frame overlaps the motion stage of the previous one (the pairs stay in order; a reset
discards the pair in flight). Outputs follow REP-103/REP-105:
``nav_msgs/Odometry`` in ``odom_frame`` with ``child_frame_id = base_frame``, the twist in the child frame,
covariances from :mod:`tartanvo_ros.node_covariance`. Parameters: :mod:`tartanvo_ros.node_params`.
"""
from __future__ import annotations

import sys
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any, Deque, Dict, Iterator, List, Optional, Union

import numpy as np
import rclpy
import rclpy.duration
import rclpy.logging
import rclpy.time
import torch
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, TransformStamped, TwistStamped
from nav_msgs.msg import Odometry, Path
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from std_msgs.msg import Float32, Header
from std_srvs.srv import Trigger

from msg_adapters import header_stamp_ns, odometry_msg, pose_stamped_msg, transform_stamped_msg
from msg_adapters.errors import CameraInfoError, MessageFieldError, TimeRangeError

from .background import run_ahead
from .checkpoint import default_checkpoint_path, load_checkpoint
from .device import DeviceError, resolve_device
from .errors import InputError, TartanVOError
from .geometry import body_twist_from_step, make_transform, matrix_from_quat_xyzw
from .node_camera import CameraState, FrameRejected
from .node_covariance import (
    CovarianceParams,
    inflation,
    missed_step_covariance,
    propagate_pose_covariance,
    step_covariance,
    twist_covariance,
)
from .node_diagnostics import ERROR, OK, WARN, NodeStats, key_values
from .node_params import PARAMS, SPECS, ConfigError, NodeConfig, ParamSpec, config_from_values
from .node_queue import LatestSlot
from .node_scale import ScaleSource, ScaleUnavailable
from .node_transport import Decoder, compressed_topic, image_decoder
from .runtime import keep_freed_memory
from .pipeline import MatchedPair, MotionEstimate, PipelineConfig, TrajectoryIntegrator, VOSession, recommended_torch_threads

try:  # optional: not part of the ROS 2 wheels; present on a full ROS install
    import tf2_ros
except ImportError:
    tf2_ros = None

NODE_NAME = "tartanvo_node"
LOG_PERIOD_S = 5.0
TF_LOOKUP_TIMEOUT_S = 2.0
LATCHED_WATCH_PERIOD_S = 0.5
LATCHED_CAMERA_INFO_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
"""Second camera_info subscription, made when a latched publisher is discovered: gets a CameraInfo sent once."""
OUTPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)
_LEVELS = {OK: DiagnosticStatus.OK, WARN: DiagnosticStatus.WARN, ERROR: DiagnosticStatus.ERROR}
ImageMsg = Union[Image, CompressedImage]
"""An input frame: ``sensor_msgs/Image`` (``raw`` transport) or ``sensor_msgs/CompressedImage`` (``compressed``)."""


@dataclass(frozen=True)
class _MotionJob:
    """A matched pair handed from the matching thread to the motion thread."""

    generation: int
    """The node's reset generation when the pair was admitted: a pair from before a reset is discarded."""
    pair: MatchedPair
    stamp_ns: int
    dt_ns: int
    step_m: float


class StartupError(TartanVOError):
    """The node cannot start (bad parameters, missing model, unavailable device); the message says why."""


def input_qos(reliability: str, depth: int) -> QoSProfile:
    """Volatile input QoS, ``best_effort`` (matches every publisher) or ``reliable`` (only reliable publishers)."""
    policy = ReliabilityPolicy.RELIABLE if reliability == "reliable" else ReliabilityPolicy.BEST_EFFORT
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=policy, durability=DurabilityPolicy.VOLATILE)


def descriptor_for(spec: ParamSpec) -> ParameterDescriptor:
    """ROS parameter descriptor (description, range, read_only) of a spec."""
    text = spec.description + (f" (one of {list(spec.choices)})" if spec.choices else "")
    desc = ParameterDescriptor(description=text, read_only=spec.read_only)
    if spec.float_range:
        desc.floating_point_range = [FloatingPointRange(from_value=spec.float_range[0], to_value=spec.float_range[1])]
    if spec.int_range:
        desc.integer_range = [IntegerRange(from_value=spec.int_range[0], to_value=spec.int_range[1], step=1)]
    return desc


def load_model(config: NodeConfig) -> Any:
    """The VO model on the configured device; raises ``StartupError`` (never runs with random weights)."""
    try:
        resolve_device(config.device)
    except DeviceError as exc:
        raise StartupError(f"{exc} (parameter device)") from exc
    path = config.checkpoint or str(default_checkpoint_path())
    if not config.checkpoint and not default_checkpoint_path().exists():
        raise StartupError(f"the bundled default model is missing: {path}; pass -p checkpoint:=<file>")
    try:
        return load_checkpoint(path, device=config.device, matcher=config.matcher, dis_preset=config.dis_preset), path
    except TartanVOError as exc:
        raise StartupError(f"cannot load checkpoint {path}: {exc}") from exc


class TartanVONode(Node):
    """Subscribes ``image`` (or ``<image>/compressed``: ``image_transport``)/``camera_info`` (+ ``scale``/``speed``);
    publishes /tartanvo/odom, pose, path, /diagnostics."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        try:
            for spec in PARAMS:
                self.declare_parameter(spec.name, spec.default, descriptor_for(spec))
        except ParameterException as exc:  # wrong type or outside the descriptor's range
            raise StartupError(f"invalid parameter: {exc}") from exc
        try:
            self._config = config_from_values(self._param_values())
        except ConfigError as exc:
            raise StartupError(f"invalid parameters: {exc}") from exc
        model, self._checkpoint_path = load_model(self._config)
        torch.set_num_threads(self._config.num_threads or recommended_torch_threads(model))
        self._model_info = self._describe_model(model)
        self._stats = NodeStats()
        try:
            self._session = VOSession(model, PipelineConfig(
                device=self._config.device, max_gap_ns=self._config.max_gap_ns, motion=self._config.motion,
                precision=self._config.precision, inference_backend=self._config.inference_backend))
        except InputError as exc:  # e.g. precision bf16 with the DIS matcher, onnxruntime not installed
            raise StartupError(f"invalid parameters: {exc}") from exc
        self._integrator = TrajectoryIntegrator(T_base_cam=self._config.T_base_cam.copy())
        self._scale = self._make_scale_source(self._config)
        self._log_scale_precedence(self._config, None)
        self._cov = self._cov_params(self._config)
        self._pose_cov = np.zeros((6, 6))
        self._last_stamp_ns: Optional[int] = None
        self._extrinsic_resolved = False
        self._state_lock = threading.Lock()
        self._generation = 0
        self._camera_epoch = 0  # bumped (state lock held) after each camera model change that restarts pairing
        self._slot: LatestSlot[ImageMsg] = LatestSlot()
        self._path: Deque[PoseStamped] = deque(maxlen=self._config.path_max_length)
        self._path_lock = threading.Lock()  # taken before the state lock: a path built before a reset is not published after it
        self._path_epoch = 0  # bumped by ~/reset (both locks held)
        self._create_interfaces(self._config)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        self._running = True
        # The motion thread consumes the pairs that its matching thread ("tartanvo_matching", run_ahead) produces.
        self._motion_worker = threading.Thread(target=self._motion_work, name="tartanvo_motion", daemon=True)
        self._motion_worker.start()
        self.get_logger().info(
            f"ready: model {self._checkpoint_path} (matcher {self._model_info['matcher']}, trained on "
            f"{self._model_info['trained_on']}) on {self._config.device}, inference backend "
            f"{self._session.inference_backend}; image {self._image_sub.topic_name} "
            f"({self._config.image_transport} transport), "
            f"scale_source {self._config.scale_source}; tf2_ros {'available' if tf2_ros else 'not importable (no TF)'}"
        )

    # ---- setup -------------------------------------------------------------------------------------------
    def _param_values(self) -> Dict[str, Any]:
        return {spec.name: self.get_parameter(spec.name).value for spec in PARAMS}

    @staticmethod
    def _describe_model(model: Any) -> Dict[str, str]:
        meta = model.metadata
        return {"matcher": str(meta.matcher), "trained_on": str(meta.trained_on), "source": str(meta.source)}

    @staticmethod
    def _make_scale_source(config: NodeConfig) -> ScaleSource:
        return ScaleSource(config.scale_source, config.fixed_speed_mps, config.fixed_step_m, config.scale_timeout_ns)

    def _log_scale_precedence(self, config: NodeConfig, previous: Optional[NodeConfig]) -> None:
        """Say once, when it becomes so, that ``fixed_step_m`` is ignored: ``fixed_speed_mps`` takes precedence."""
        def both(c: Optional[NodeConfig]) -> bool:
            return c is not None and c.scale_source == "fixed" and c.fixed_speed_mps > 0 and c.fixed_step_m > 0

        if both(config) and not both(previous):
            self.get_logger().info(f"fixed_speed_mps={config.fixed_speed_mps} and fixed_step_m={config.fixed_step_m} "
                                   "are both > 0: steps are fixed_speed_mps * dt, fixed_step_m is ignored")

    @staticmethod
    def _cov_params(config: NodeConfig) -> CovarianceParams:
        return CovarianceParams(config.cov_translation_rel, config.cov_translation_floor_m, config.cov_rotation_rad)

    def _create_interfaces(self, config: NodeConfig) -> None:
        qos_image = input_qos(config.qos_reliability, config.qos_depth)
        qos_in = input_qos("best_effort", config.qos_depth)  # matches every publisher; only the latest value matters
        self._decode: Decoder = image_decoder(config.image_transport)
        if config.image_transport == "compressed":  # as image_transport: the remappable base name, then /compressed
            self._image_sub = self.create_subscription(
                CompressedImage, compressed_topic(self.resolve_topic_name("image")), self._on_image, qos_image
            )
        else:
            self._image_sub = self.create_subscription(Image, "image", self._on_image, qos_image)
        self._info_sub = self.create_subscription(CameraInfo, "camera_info", self._on_camera_info, qos_in)
        self._latched_info_sub: Optional[Any] = None
        self._latched_watch = self.create_timer(LATCHED_WATCH_PERIOD_S, self._watch_latched_camera_info)
        self._camera = CameraState(
            config.rectified_input, self._image_sub.topic_name, config.intrinsics_px, config.distortion
        )
        if config.scale_source == "topic":
            self.create_subscription(Float32, "scale", self._on_scale, qos_in)
        elif config.scale_source == "odometry":
            speed_type = Odometry if config.scale_odometry_type == "odometry" else TwistStamped
            self.create_subscription(speed_type, "speed", self._on_speed, qos_in)
        self._odom_pub = self.create_publisher(Odometry, "/tartanvo/odom", OUTPUT_QOS)
        self._pose_pub = self.create_publisher(PoseStamped, "/tartanvo/pose", OUTPUT_QOS)
        self._path_pub = self.create_publisher(Path, "/tartanvo/path", OUTPUT_QOS) if config.publish_path else None
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", OUTPUT_QOS)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_timer(config.diagnostics_period_s, self._publish_diagnostics)
        self._tf_broadcaster = tf2_ros.TransformBroadcaster(self) if tf2_ros and config.publish_tf else None
        self._tf_buffer = None
        self._tf_listener: Optional[Any] = None
        if tf2_ros and config.use_tf_extrinsic:
            self._tf_buffer = tf2_ros.Buffer()
            # no spin thread: the executor spinning this node already serves the listener's subscriptions
            self._tf_listener = tf2_ros.TransformListener(self._tf_buffer, self, spin_thread=False)

    # ---- parameters --------------------------------------------------------------------------------------
    def _on_set_parameters(self, params: List[Parameter]) -> SetParametersResult:
        """Reject a change unless the resulting full configuration is valid (reason in the result).

        Only the node's own parameters are checked; rclpy's (e.g. ``use_sim_time``) are left to rclpy.
        """
        values = self._param_values()
        values.update({p.name: p.value for p in params if p.name in SPECS})
        try:
            config_from_values(values)
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, params: List[Parameter]) -> None:
        """Apply accepted run-time changes (scale, gap, covariance)."""
        config = config_from_values(self._param_values())
        self._log_scale_precedence(config, self._config)
        with self._state_lock:
            self._config = config
            self._session.config.max_gap_ns = config.max_gap_ns
            self._scale.fixed_speed_mps, self._scale.fixed_step_m = config.fixed_speed_mps, config.fixed_step_m
            self._scale.timeout_ns = config.scale_timeout_ns
            self._cov = self._cov_params(config)
        self.get_logger().info("parameters updated: " + ", ".join(f"{p.name}={p.value}" for p in params))

    # ---- input callbacks (executor thread, never blocking) ------------------------------------------------
    def _on_image(self, msg: ImageMsg) -> None:
        self._stats.received(time.monotonic())
        if self._slot.put(msg):
            self._stats.drop("stale")

    def _on_camera_info(self, msg: CameraInfo) -> None:
        """Take a CameraInfo; a new model restarts pairing: frames prepared under the old model (an earlier
        CameraInfo, or the fx/fy parameters before the first one) are never paired with frames prepared under it."""
        replaces = self._camera.has_camera_info or self._camera.parameter_model_used
        try:
            rebuilt = self._camera.update_camera_info(msg)
        except (CameraInfoError, MessageFieldError) as exc:
            self._drop("bad_camera_info", f"CameraInfo rejected (the last valid one stays in use): {exc}")
            return
        except Exception as exc:  # noqa: BLE001 - e.g. cv2.error building the maps: must not kill the executor
            self._drop("bad_camera_info", f"CameraInfo rejected (the last valid one stays in use): unexpected "
                                          f"{type(exc).__name__}: {exc}")
            return
        if rebuilt:
            with self._state_lock:  # after the model is replaced: see _admit_and_match
                self._camera_epoch += 1
                self._restart_pairing(self._generation)
            self._stats.camera_model_built()
            text = (f"camera model from CameraInfo: {msg.width}x{msg.height}, distortion {msg.distortion_model or 'none'}, "
                    f"{'input treated as rectified' if self._camera.already_rectified else 'undistorted when needed'}")
            if replaces:  # throttled: CameraInfos that keep changing (two cameras on one topic) would log every message
                self._log_throttled("camera_model", f"{text}; it replaces the previous model and pairing restarts "
                                                    "(if this repeats, is more than one camera publishing this CameraInfo?)")
            else:
                self.get_logger().info(text)

    def _watch_latched_camera_info(self) -> None:
        """Add the transient-local subscription once a latched (transient-local, reliable) publisher appears.

        Created only then, so volatile camera drivers never see an incompatible-QoS subscription (and warn).
        """
        for info in self.get_publishers_info_by_topic(self._info_sub.topic_name):
            qos = info.qos_profile
            if qos.durability == DurabilityPolicy.TRANSIENT_LOCAL and qos.reliability == ReliabilityPolicy.RELIABLE:
                self._latched_info_sub = self.create_subscription(
                    CameraInfo, self._info_sub.topic_name, self._on_camera_info, LATCHED_CAMERA_INFO_QOS
                )
                self._latched_watch.cancel()
                self.get_logger().info(f"latched CameraInfo publisher on {self._info_sub.topic_name}: subscribed transient-local")
                return

    def _on_scale(self, msg: Float32) -> None:
        reason = self._scale.set_topic_scale(float(msg.data), time.monotonic_ns())
        if reason:
            self._drop("bad_scale", reason)

    def _on_speed(self, msg: Any) -> None:
        twist = msg.twist.twist if isinstance(msg, Odometry) else msg.twist
        try:
            stamp_ns = header_stamp_ns(msg)
        except (TimeRangeError, MessageFieldError) as exc:
            self._drop("bad_scale", f"speed message stamp: {exc}")
            return
        reason = self._scale.set_speed((twist.linear.x, twist.linear.y, twist.linear.z), stamp_ns)
        if reason:
            self._drop("bad_scale", reason)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self._path_lock, self._state_lock:
            self._generation += 1  # a pair in flight belongs to the old trajectory
            self._path_epoch += 1  # and so does a path built but not yet published
            self._session.reset()
            self._integrator.reset()
            self._pose_cov = np.zeros((6, 6))
            self._last_stamp_ns = None
            self._path.clear()
        self._stats.reset()
        self.get_logger().info("trajectory reset to identity; the next image starts a new pair")
        response.success = True
        response.message = "trajectory restarted at identity"
        return response

    # ---- worker threads --------------------------------------------------------------------------------
    def _matched(self) -> Iterator[_MotionJob]:
        """Matching thread: newest image -> admitted frame -> its pair's flow, yielded to the motion thread
        (with ``overlap_stages`` false, finished here instead)."""
        while self._running:
            msg = self._slot.take(timeout_s=0.2)
            if msg is None:
                continue
            try:
                job = self._handle_frame(msg)
                if job is not None and not self._config.overlap_stages:  # one frame at a time
                    self._finish_or_drop(job)
                    continue
            except Exception as exc:  # noqa: BLE001 - keep the worker alive; the error is counted and logged
                self._drop("internal_error", f"unexpected {type(exc).__name__}: {exc}")
                continue
            if job is not None:
                yield job

    def _motion_work(self) -> None:
        """Motion thread: pose network, refinement and publication of each matched pair, in order; at most one
        matched pair waits for it while the matching thread works on the next frame."""
        for job in run_ahead(self._matched(), depth=1, name="tartanvo_matching"):
            try:
                self._finish_or_drop(job)
            except Exception as exc:  # noqa: BLE001 - keep the worker alive; the error is counted and logged
                self._drop("internal_error", f"unexpected {type(exc).__name__}: {exc}")

    def _finish_or_drop(self, job: _MotionJob) -> None:
        try:
            self._finish(job)
        except FrameRejected as exc:
            self._drop(exc.reason, str(exc))

    def _handle_frame(self, msg: ImageMsg) -> Optional[_MotionJob]:
        """Decode, rectify, admit and match one frame; every failure becomes a counted, throttled drop."""
        try:
            stamp_ns = self._stamp_of(msg)
            camera_epoch = self._camera_epoch  # read before the model is: a newer model gives a newer epoch
            frame, k = self._camera.prepare(self._decode(msg))
            self._resolve_extrinsic(msg.header.frame_id)
            return self._admit_and_match(frame, k, stamp_ns, camera_epoch)
        except FrameRejected as exc:
            self._drop(exc.reason, str(exc))
            return None

    @staticmethod
    def _stamp_of(msg: ImageMsg) -> int:
        try:
            return header_stamp_ns(msg)
        except (TimeRangeError, MessageFieldError) as exc:
            raise FrameRejected("bad_stamp", f"image stamp unusable: {exc}") from exc

    def _admit_and_match(self, frame: Any, k: Any, stamp_ns: int, camera_epoch: int) -> Optional[_MotionJob]:
        """Pair the frame with the previous one (in order, under the state lock), then compute the flow outside it.

        Returns the job for the motion thread, or None when the frame starts a pair (first frame, restart) or was
        prepared before the camera model changed (``camera_epoch`` outdated: not admitted, as if the restart came
        after it).
        """
        start = time.perf_counter()
        with self._state_lock:
            if camera_epoch != self._camera_epoch:
                self._stats.processed((time.perf_counter() - start) * 1e3)
                return None
            last = self._last_stamp_ns
            if last is not None and last - self._config.max_gap_ns <= stamp_ns <= last:
                raise FrameRejected("bad_stamp", f"stamp {stamp_ns} ns is not after the previous frame's {last} ns")
            if last is not None and abs(stamp_ns - last) > self._config.max_gap_ns:
                # forwards: a gap; backwards by more than max_gap_s: a time jump (a looped bag, a restarted clock)
                jump = "gap of" if stamp_ns > last else "time jumped back by"
                self._stats.gap_restart()
                self._log_throttled("gap", f"{jump} {abs(stamp_ns - last) * 1e-9:.3f} s > max_gap_s: pairing restarts here")
                self._session.reset()
                last = None
            step_m = 1.0
            if last is not None:
                try:
                    step_m = self._scale.step_m(stamp_ns - last, stamp_ns, time.monotonic_ns())
                except ScaleUnavailable as exc:
                    raise FrameRejected("no_scale", str(exc)) from exc
            pending = self._guarded(lambda: self._session.admit(frame, stamp_ns, k), self._generation, locked=True)
            self._last_stamp_ns = stamp_ns  # the frame is the previous frame of the next one, whatever its pair gives
            generation = self._generation
        if pending is None or last is None:
            self._stats.processed((time.perf_counter() - start) * 1e3)
            return None
        pair = self._guarded(lambda: self._session.flow(pending), generation)
        return _MotionJob(generation, pair, stamp_ns, stamp_ns - last, step_m)

    def _guarded(self, stage: Any, generation: int, locked: bool = False) -> Any:
        """Run a pipeline stage: ``InputError`` (bad input or non-finite output: state kept) and any other failure
        (pairing restarts, unless a reset already restarted it) become ``model_failure`` drops. ``locked``: the
        caller holds the state lock."""
        try:
            return stage()
        except InputError as exc:
            raise FrameRejected("model_failure", str(exc)) from exc
        except Exception as exc:  # noqa: BLE001 - a network failure must not kill the node
            if locked:
                self._restart_pairing(generation)
            else:
                with self._state_lock:
                    self._restart_pairing(generation)
            raise FrameRejected("model_failure", f"inference failed ({type(exc).__name__}: {exc}); pairing restarts") from exc

    def _restart_pairing(self, generation: int) -> None:
        """After a stage failure (state lock held): the next frame starts a new pair, pairs in flight are discarded."""
        if generation == self._generation:
            self._generation += 1
            self._session.reset()
            self._last_stamp_ns = None

    def _finish(self, job: _MotionJob) -> None:
        """Motion stage of one pair, then (in order, under the state lock) its publication; the path, the largest
        message, is published after the lock is released (only this thread publishes it: the order is kept)."""
        try:
            estimate: MotionEstimate = self._guarded(lambda: self._session.estimate(job.pair), job.generation)
        except FrameRejected:
            with self._state_lock:
                self._miss_step(job)
            raise
        with self._state_lock:  # published under the lock (the path just after): "processed" means its outputs are out
            path_epoch = self._path_epoch
            if job.generation != self._generation:
                self._stats.processed(estimate.inference_ms)
                return  # reset (service or failure) while the pair was in flight: not part of the new trajectory
            try:
                path = self._publish_motion(estimate, job.step_m, job.dt_ns, job.stamp_ns)
            except FrameRejected:
                self._miss_step(job)
                raise  # counted as its drop reason, not as processed
            except Exception:
                if self.context.ok():
                    raise
                path = None  # the context was shut down (SIGINT) with the pair in flight: nowhere to publish, not a drop
        if path is not None and self._path_pub is not None:
            with self._path_lock:
                try:
                    if path_epoch == self._path_epoch:  # no ~/reset since it was built
                        self._path_pub.publish(path)
                except Exception:
                    if self.context.ok():
                        raise  # as above: a shut-down context is not a drop
        self._stats.processed(estimate.inference_ms)

    def _miss_step(self, job: _MotionJob) -> None:
        """A pair of the current trajectory whose motion is lost (state lock held): the pose holds, its covariance
        grows by ``missed_step_covariance(job.step_m)`` (no translation: the motion itself is unknown)."""
        if job.generation != self._generation:
            return
        grown = propagate_pose_covariance(self._pose_cov, self._integrator.T_odom_base[:3, :3], np.zeros(3),
                                          missed_step_covariance(job.step_m))
        if np.all(np.isfinite(grown)):  # a step length too large to square would poison every later covariance
            self._pose_cov = grown
        self._stats.missed_step()

    def _publish_motion(self, est: MotionEstimate, step_m: float, dt_ns: int, stamp_ns: int) -> Optional[Path]:
        """Integrate one step; publish odom/pose/TF only if everything is finite, and return the Path to publish
        (None without ``publish_path``). Every message is built before the state (pose, covariance, path) changes:
        any failure until then leaves it as it was. Then the state is committed and the messages are published
        (the camera did move: a publish error after that keeps the step)."""
        dt_s = dt_ns * 1e-9
        previous = self._integrator.T_odom_base.copy()
        cfg = self._config
        try:
            T_odom_base, delta = self._integrator.step(est.T_prev_curr, step_m)
            k = inflation(est.texture_fraction, est.flow_median_px, est.epipolar_residual_px, est.translation_norm_raw)
            step_cov = step_covariance(self._cov, step_m, k)
            twist_cov = twist_covariance(step_cov, dt_s)
            pose_cov = propagate_pose_covariance(self._pose_cov, previous[:3, :3], delta[:3, 3], step_cov)
            linear, angular = body_twist_from_step(delta, dt_s)
            if not all(np.all(np.isfinite(a)) for a in (T_odom_base, linear, angular, pose_cov, twist_cov)):
                raise FrameRejected("non_finite_output", "pose, twist or covariance not finite: step discarded")
            odom = odometry_msg(Odometry, T_odom_base, stamp_ns, cfg.odom_frame, cfg.base_frame, linear=linear,
                                angular=angular, pose_covariance=pose_cov, twist_covariance=twist_cov)
            pose = pose_stamped_msg(PoseStamped, T_odom_base, stamp_ns, cfg.odom_frame)
            path = None
            if self._path_pub is not None:
                poses = [*self._path, pose][-cfg.path_max_length:]  # as the bounded deque after the append
                path = Path(header=pose.header, poses=poses)
            tf = None
            if self._tf_broadcaster is not None:
                tf = transform_stamped_msg(TransformStamped, T_odom_base, stamp_ns, cfg.odom_frame, cfg.base_frame)
        except BaseException:
            self._integrator.T_odom_base = previous
            raise
        self._pose_cov = pose_cov
        if path is not None:
            self._path.append(pose)
        self._odom_pub.publish(odom)
        self._pose_pub.publish(pose)
        if tf is not None:
            self._tf_broadcaster.sendTransform(tf)
        self._stats.published(time.monotonic())
        return path

    def _resolve_extrinsic(self, camera_frame: str) -> None:
        """Once: take T_base_cam from TF (base_frame <- image frame_id) if possible, else keep the parameter."""
        if self._extrinsic_resolved:
            return
        self._extrinsic_resolved = True
        if self._tf_buffer is None:
            return
        if not camera_frame:
            self.get_logger().warning("image header.frame_id is empty: using the camera_to_base parameter")
            return
        try:
            tf = self._tf_buffer.lookup_transform(
                self._config.base_frame, camera_frame, rclpy.time.Time(), timeout=rclpy.duration.Duration(seconds=TF_LOOKUP_TIMEOUT_S)
            )
        except Exception as exc:  # noqa: BLE001 - tf2 raises several unrelated exception types
            self.get_logger().warning(f"no TF {self._config.base_frame} <- {camera_frame} ({exc}): using the camera_to_base parameter")
            return
        t, q = tf.transform.translation, tf.transform.rotation
        try:
            translation = [t.x, t.y, t.z]
            if not all(np.isfinite(translation)):
                raise ValueError(f"translation {translation} is not finite")
            T_base_cam = make_transform(matrix_from_quat_xyzw([q.x, q.y, q.z, q.w]), translation)
        except ValueError as exc:  # e.g. an all-zero quaternion
            self.get_logger().warning(f"unusable TF {self._config.base_frame} <- {camera_frame} ({exc}): "
                                      "using the camera_to_base parameter")
            return
        with self._state_lock:
            self._integrator.T_base_cam = T_base_cam
        self.get_logger().info(f"camera extrinsic from TF {self._config.base_frame} <- {camera_frame}")

    # ---- logging and diagnostics ---------------------------------------------------------------------------
    def _drop(self, reason: str, detail: str) -> None:
        self._stats.drop(reason)
        self._log_throttled(reason, f"frame dropped [{reason}]: {detail}")

    def _log_throttled(self, key: str, text: str) -> None:
        if self._stats.should_log(key, time.monotonic(), LOG_PERIOD_S):
            self.get_logger().warning(text)

    def _publish_diagnostics(self) -> None:
        snap = self._stats.snapshot(time.monotonic())
        level, message = self._stats.status(snap)
        info = {"checkpoint": self._checkpoint_path, "device": self._config.device,
                "inference_backend": self._session.inference_backend, **self._model_info}
        status = DiagnosticStatus(
            level=_LEVELS[level], name=f"{self.get_name()}: visual odometry", message=message, hardware_id=self._image_sub.topic_name,
            values=[KeyValue(key=k, value=v) for k, v in key_values(snap, info)],
        )
        header = Header(stamp=self.get_clock().now().to_msg())
        self._diag_pub.publish(DiagnosticArray(header=header, status=[status]))

    def destroy_node(self) -> None:
        """Stop the worker threads (after at most one pair each), then destroy the node."""
        self._running = False
        self._slot.close()  # the matching thread ends, then the motion thread after the pairs already matched
        if self._motion_worker.is_alive():
            self._motion_worker.join()
        if self._tf_listener is not None and hasattr(self._tf_listener, "unregister"):
            self._tf_listener.unregister()
        super().destroy_node()


def main(args: Optional[List[str]] = None) -> int:
    """Run the node until Ctrl-C / SIGTERM (exit 0); exit 1 if it cannot start (reason logged)."""
    keep_freed_memory()
    rclpy.init(args=args)
    executor = SingleThreadedExecutor()
    node: Optional[TartanVONode] = None
    try:
        node = TartanVONode()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except StartupError as exc:
        rclpy.logging.get_logger(NODE_NAME).fatal(str(exc))
        return 1
    except Exception:
        if rclpy.ok():
            raise
        # a signal shut the context down while the node was starting: a normal exit
    finally:
        executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
