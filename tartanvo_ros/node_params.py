"""Parameters of ``tartanvo_node``: one table of specs, value checks and the typed ``NodeConfig`` (no rclpy).

The node turns every :class:`ParamSpec` into a declared ROS parameter with a ``ParameterDescriptor``
(description, range, ``read_only``) and validates each change with :func:`config_from_values`, so a bad
value is rejected with a reason instead of being accepted and failing later.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Mapping, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

from msg_adapters.camera import MIN_FOCAL_PX

from .errors import TartanVOError
from .geometry import make_transform, matrix_from_quat_xyzw
from .network.matching import DIS_PRESETS
from .network.onnx_backend import BACKENDS

FloatArray = npt.NDArray[np.float64]
ParamValue = Union[bool, int, float, str, Sequence[float]]

MAX_PATH_LENGTH = 10_000
"""Most poses ``/tartanvo/path`` may keep: rclpy converts every pose of every Path it publishes, ~3-5 ms per 1000
poses on the 2-core development host (measured: 10000 poses ~35 ms a frame, 100000 ~0.4-0.6 s)."""
DEFAULT_CAMERA_TO_BASE: Tuple[float, ...] = (0.0, 0.0, 0.0, -math.pi / 2, 0.0, -math.pi / 2)
"""x, y, z (m), roll, pitch, yaw (rad) of the optical frame in base_link: camera looks along base x, no offset."""


class ConfigError(TartanVOError, ValueError):
    """One or more parameter values are invalid; the message lists every reason."""


@dataclass(frozen=True)
class ParamSpec:
    """One ROS parameter: name, default (its type is the parameter's type), description and constraints."""

    name: str
    default: ParamValue
    description: str
    read_only: bool = True
    float_range: Optional[Tuple[float, float]] = None
    int_range: Optional[Tuple[int, int]] = None
    choices: Tuple[str, ...] = ()


PARAMS: Tuple[ParamSpec, ...] = (
    ParamSpec("checkpoint", "", "Model file; empty = the bundled default model (the node exits if it is missing)"),
    ParamSpec("matcher", "", "Matching stage: '' = the checkpoint's own, 'network' (PWC-Net) or 'dis' (OpenCV DIS)",
              choices=("", "network", "dis")),
    ParamSpec("dis_preset", "", "DIS preset with the DIS matcher: '' = the checkpoint's, or one of " + ", ".join(DIS_PRESETS)
              + " (the bundled model's is 'balanced-lean'; 'balanced' is more accurate for ~1.7x its DIS time, README)",
              choices=("",) + tuple(DIS_PRESETS)),
    ParamSpec("motion", "refined", "Motion estimate: 'network' (the pose network), 'refined' (network + robust epipolar "
              "Gauss-Newton on the same flow) or 'essential' (classical RANSAC essential matrix on the same flow)",
              choices=("network", "refined", "essential")),
    ParamSpec("precision", "fp32", "Arithmetic of the matching network: 'fp32' or 'bf16' (PWC-Net only; fast with AMX / "
              "AVX512-BF16 or CUDA; deviation from fp32 measured in the README)", choices=("fp32", "bf16")),
    ParamSpec("inference_backend", "auto", "What runs the pose network and PWC-Net's feature encoder on the CPU: 'auto' "
              "(ONNX Runtime when installed, else torch), 'torch' or 'onnxruntime' (pip install 'tartanvo_ros[onnx]'; "
              "faster, same outputs to ~1e-6, README)", choices=BACKENDS),
    ParamSpec("device", "cpu", "Torch device: 'cpu', 'cuda' or 'cuda:N' (cuda without CUDA is a startup error)"),
    ParamSpec("num_threads", 0, "torch.set_num_threads for CPU inference (ONNX Runtime, when it runs, takes the same count); "
              "0 = automatic (1 with the DIS matcher, all cores with the matching network)", int_range=(0, 256)),
    ParamSpec("overlap_stages", True, "Overlap the stages of consecutive frames: the next frame is matched while the "
              "motion stage of the previous one runs (two worker threads; more frames per second near capacity); "
              "false: one frame at a time (lowest latency when the camera is faster than the node)"),
    ParamSpec("odom_frame", "odom", "header.frame_id of the outputs (REP-105 odom frame)"),
    ParamSpec("base_frame", "base_link", "child_frame_id of the odometry (REP-103 body frame)"),
    ParamSpec("camera_to_base", list(DEFAULT_CAMERA_TO_BASE),
              "Pose of the camera optical frame in base_frame: [x, y, z, roll, pitch, yaw] (m, rad) or "
              "[x, y, z, qx, qy, qz, qw]; used when TF has no transform"),
    ParamSpec("use_tf_extrinsic", True, "Look up base_frame <- image frame_id once in TF (only if tf2_ros is importable)"),
    ParamSpec("publish_tf", True, "Broadcast odom_frame -> base_frame on /tf (only if tf2_ros is importable)"),
    ParamSpec("publish_path", False, "Publish /tartanvo/path (nav_msgs/Path)"),
    ParamSpec("path_max_length", 1000, "Poses kept in /tartanvo/path (oldest dropped); publishing the path costs "
              "~3-5 ms a frame per 1000 poses", int_range=(1, MAX_PATH_LENGTH)),
    ParamSpec("image_transport", "raw",
              "Transport of the image input: 'raw' (sensor_msgs/Image on 'image') or 'compressed' "
              "(sensor_msgs/CompressedImage, JPEG or PNG, on the resolved 'image' topic + '/compressed', as "
              "image_transport names it)", choices=("raw", "compressed")),
    ParamSpec("qos_reliability", "best_effort",
              "Reliability of the image subscription ('best_effort' matches every publisher; 'reliable' only reliable "
              "ones). camera_info, scale and speed are always best effort (plus a latched camera_info subscription)",
              choices=("best_effort", "reliable")),
    ParamSpec("qos_depth", 5, "History depth of the input subscriptions (the worker keeps only the newest image)", int_range=(1, 100)),
    ParamSpec("rectified_input", "auto",
              "'auto': images are rectified if the image topic's last name starts with image_rect, else they are "
              "undistorted when CameraInfo has distortion; 'true': never undistort; 'false': always treat as raw",
              choices=("auto", "true", "false")),
    ParamSpec("fx", 0.0, "Focal length x (px) used without CameraInfo; 0 = not set (wait for CameraInfo), else at "
              "least 0.001", float_range=(0.0, 1.0e6)),
    ParamSpec("fy", 0.0, "Focal length y (px) used without CameraInfo; 0 = not set, else at least 0.001",
              float_range=(0.0, 1.0e6)),
    ParamSpec("cx", 0.0, "Principal point x (px) used without CameraInfo", float_range=(-1.0e6, 1.0e6)),
    ParamSpec("cy", 0.0, "Principal point y (px) used without CameraInfo", float_range=(-1.0e6, 1.0e6)),
    ParamSpec("distortion", [0.0] * 5, "plumb_bob D [k1, k2, p1, p2, k3] of the fx/fy/cx/cy camera (raw images are "
              "undistorted with it); all zero = none. Unused once CameraInfo arrives"),
    ParamSpec("scale_source", "none",
              "Metric scale of each step: 'none' (unit-length steps, up to scale), 'fixed', 'topic' "
              "(std_msgs/Float32 metres per frame on 'scale') or 'odometry' (speed on 'speed' times dt)",
              choices=("none", "fixed", "topic", "odometry")),
    ParamSpec("scale_odometry_type", "odometry",
              "Message type on 'speed' for scale_source=odometry: 'odometry' (nav_msgs/Odometry) or 'twist' "
              "(geometry_msgs/TwistStamped)", choices=("odometry", "twist")),
    ParamSpec("fixed_speed_mps", 0.0, "scale_source=fixed: step length = this speed (m/s) times dt; takes precedence "
              "over fixed_step_m when both are > 0", read_only=False, float_range=(0.0, 100.0)),
    ParamSpec("fixed_step_m", 0.0, "scale_source=fixed: step length per frame (m), used when fixed_speed_mps is 0 "
              "(at least one of them > 0)", read_only=False, float_range=(0.0, 100.0)),
    ParamSpec("scale_timeout_s", 0.5,
              "topic/odometry scale older than this (s) relative to the image (odometry) or received this long "
              "ago (topic) is not used: the frame is dropped as 'no_scale'", read_only=False,
              float_range=(0.001, 3600.0)),
    ParamSpec("max_gap_s", 1.0, "Frames further apart than this (s) are not paired: pairing restarts",
              read_only=False, float_range=(0.001, 3600.0)),
    ParamSpec("cov_translation_rel", 0.05, "Per-step translation std as a fraction of the step length",
              read_only=False, float_range=(0.0, 100.0)),
    ParamSpec("cov_translation_floor_m", 0.001, "Per-step translation std floor (m, or units without scale; > 0: a "
              "zero covariance would claim a perfect step)", read_only=False, float_range=(1e-6, 100.0)),
    ParamSpec("cov_rotation_rad", 0.002, "Per-step rotation std (rad) of a reliable frame (> 0: a zero covariance "
              "would claim a perfect rotation)", read_only=False, float_range=(1e-6, math.pi)),
    ParamSpec("diagnostics_period_s", 1.0, "Period of /diagnostics (s)", float_range=(0.01, 60.0)),
)
SPECS: Mapping[str, ParamSpec] = {p.name: p for p in PARAMS}
_DEVICE_RE = re.compile(r"^(cpu|cuda(:\d+)?)$")


@dataclass(frozen=True)
class NodeConfig:
    """Checked, typed parameter values (units as in the names: s, m, m/s, rad, px)."""

    checkpoint: str
    matcher: Optional[str]
    dis_preset: Optional[str]
    motion: str
    precision: str
    inference_backend: str
    device: str
    num_threads: int
    overlap_stages: bool
    odom_frame: str
    base_frame: str
    T_base_cam: FloatArray
    use_tf_extrinsic: bool
    publish_tf: bool
    publish_path: bool
    path_max_length: int
    image_transport: str
    qos_reliability: str
    qos_depth: int
    rectified_input: str
    intrinsics_px: Optional[Tuple[float, float, float, float]]
    distortion: Tuple[float, ...]
    scale_source: str
    scale_odometry_type: str
    fixed_speed_mps: float
    fixed_step_m: float
    scale_timeout_ns: int
    max_gap_ns: int
    cov_translation_rel: float
    cov_translation_floor_m: float
    cov_rotation_rad: float
    diagnostics_period_s: float


def check_value(spec: ParamSpec, value: ParamValue) -> Optional[str]:
    """Reason why ``value`` is not acceptable for ``spec`` (type, choices, range, finiteness), or None."""
    default = spec.default
    if isinstance(default, bool):
        return None if isinstance(value, bool) else f"{spec.name} must be a bool, got {value!r}"
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            return f"{spec.name} must be an integer, got {value!r}"
        if spec.int_range and not spec.int_range[0] <= value <= spec.int_range[1]:
            return f"{spec.name}={value} is outside [{spec.int_range[0]}, {spec.int_range[1]}]"
        return None
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            return f"{spec.name} must be a finite number, got {value!r}"
        if spec.float_range and not spec.float_range[0] <= value <= spec.float_range[1]:
            return f"{spec.name}={value} is outside [{spec.float_range[0]}, {spec.float_range[1]}]"
        return None
    if isinstance(default, str):
        if not isinstance(value, str):
            return f"{spec.name} must be a string, got {value!r}"
        if spec.choices and value not in spec.choices:
            return f"{spec.name}={value!r} is not one of {list(spec.choices)}"
        return None
    try:
        numbers = [float(v) for v in value]  # type: ignore[union-attr]
    except (TypeError, ValueError):
        return f"{spec.name} must be a list of numbers, got {value!r}"
    if not all(math.isfinite(v) for v in numbers):
        return f"{spec.name} must hold finite numbers, got {numbers}"
    return None


def transform_from_camera_to_base(values: Sequence[float]) -> FloatArray:
    """``T_base_cam`` (4x4) from ``[x, y, z, roll, pitch, yaw]`` or ``[x, y, z, qx, qy, qz, qw]`` (m, rad).

    Roll/pitch/yaw are fixed-axis X-Y-Z angles (``R = Rz(yaw) Ry(pitch) Rx(roll)``), as tf2 / static_transform_publisher.
    """
    v = [float(x) for x in values]
    if len(v) == 6:
        roll, pitch, yaw = v[3:]
        cr, sr, cp, sp, cy, sy = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
        rot = np.array(
            [
                [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                [-sp, cp * sr, cp * cr],
            ]
        )
    elif len(v) == 7:
        if not math.isfinite(math.hypot(*v[3:])) or math.hypot(*v[3:]) < 1e-6:
            raise ConfigError(f"camera_to_base quaternion {v[3:]} has (near) zero norm")
        rot = matrix_from_quat_xyzw(v[3:])
    else:
        raise ConfigError(f"camera_to_base needs 6 values [x,y,z,roll,pitch,yaw] or 7 [x,y,z,qx,qy,qz,qw], got {len(v)}")
    return make_transform(rot, v[:3])


def config_from_values(values: Mapping[str, ParamValue]) -> NodeConfig:
    """Check every value and the rules between them; raises ``ConfigError`` listing all problems."""
    problems = [f"unknown parameter {name!r}" for name in values if name not in SPECS]
    merged = {name: values.get(name, spec.default) for name, spec in SPECS.items()}
    problems += [r for r in (check_value(SPECS[n], v) for n, v in merged.items()) if r]
    if problems:
        raise ConfigError("; ".join(problems))
    device = str(merged["device"])
    if not _DEVICE_RE.match(device):
        problems.append(f"device={device!r} must be 'cpu', 'cuda' or 'cuda:N'")
    for name in ("odom_frame", "base_frame"):
        if not str(merged[name]).strip() or str(merged[name]).startswith("/"):
            problems.append(f"{name}={merged[name]!r} must be a non-empty frame id without a leading '/'")
    if merged["odom_frame"] == merged["base_frame"]:
        problems.append("odom_frame and base_frame must differ")
    T_base_cam = np.eye(4)
    try:
        T_base_cam = transform_from_camera_to_base(merged["camera_to_base"])  # type: ignore[arg-type]
    except ConfigError as exc:
        problems.append(str(exc))
    fx, fy, cx, cy = (float(merged[n]) for n in ("fx", "fy", "cx", "cy"))  # type: ignore[arg-type]
    distortion = tuple(float(v) for v in merged["distortion"])  # type: ignore[union-attr]
    if len(distortion) != 5:
        problems.append(f"distortion needs the 5 plumb_bob coefficients [k1, k2, p1, p2, k3], got {len(distortion)}")
    if (fx > 0) != (fy > 0):
        problems.append(f"set both fx and fy (> 0) or neither, got fx={fx}, fy={fy}")
    elif 0 < min(fx, fy) < MIN_FOCAL_PX:
        problems.append(f"fx and fy must be at least {MIN_FOCAL_PX:g} px (as a CameraInfo's), got fx={fx}, fy={fy}")
    speed, step = float(merged["fixed_speed_mps"]), float(merged["fixed_step_m"])  # type: ignore[arg-type]
    if merged["scale_source"] == "fixed" and not (speed > 0 or step > 0):
        problems.append(f"scale_source=fixed needs fixed_speed_mps or fixed_step_m > 0, got {speed} and {step}")
    if problems:
        raise ConfigError("; ".join(problems))
    return NodeConfig(
        checkpoint=str(merged["checkpoint"]),
        matcher=str(merged["matcher"]) or None,
        dis_preset=str(merged["dis_preset"]) or None,
        motion=str(merged["motion"]),
        precision=str(merged["precision"]),
        inference_backend=str(merged["inference_backend"]),
        device=device,
        num_threads=int(merged["num_threads"]),  # type: ignore[arg-type]
        overlap_stages=bool(merged["overlap_stages"]),
        odom_frame=str(merged["odom_frame"]),
        base_frame=str(merged["base_frame"]),
        T_base_cam=T_base_cam,
        use_tf_extrinsic=bool(merged["use_tf_extrinsic"]),
        publish_tf=bool(merged["publish_tf"]),
        publish_path=bool(merged["publish_path"]),
        path_max_length=int(merged["path_max_length"]),  # type: ignore[arg-type]
        image_transport=str(merged["image_transport"]),
        qos_reliability=str(merged["qos_reliability"]),
        qos_depth=int(merged["qos_depth"]),  # type: ignore[arg-type]
        rectified_input=str(merged["rectified_input"]),
        intrinsics_px=(fx, fy, cx, cy) if fx > 0 else None,
        distortion=distortion,
        scale_source=str(merged["scale_source"]),
        scale_odometry_type=str(merged["scale_odometry_type"]),
        fixed_speed_mps=speed,
        fixed_step_m=step,
        scale_timeout_ns=int(round(float(merged["scale_timeout_s"]) * 1e9)),  # type: ignore[arg-type]
        max_gap_ns=int(round(float(merged["max_gap_s"]) * 1e9)),  # type: ignore[arg-type]
        cov_translation_rel=float(merged["cov_translation_rel"]),  # type: ignore[arg-type]
        cov_translation_floor_m=float(merged["cov_translation_floor_m"]),  # type: ignore[arg-type]
        cov_rotation_rad=float(merged["cov_rotation_rad"]),  # type: ignore[arg-type]
        diagnostics_period_s=float(merged["diagnostics_period_s"]),  # type: ignore[arg-type]
    )

