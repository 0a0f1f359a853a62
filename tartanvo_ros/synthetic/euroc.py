"""EuRoC MAV (ASL folder) writer: ``mav0/cam0`` images + ``state_groundtruth_estimate0`` at 200 Hz.

Layout (as in the real EuRoC zips)::

    mav0/cam0/data/<stamp_ns>.png        mono8 PNG
    mav0/cam0/data.csv                   #timestamp [ns],filename
    mav0/cam0/sensor.yaml                T_BS, rate_hz, resolution, intrinsics, radial-tangential coefficients
    mav0/state_groundtruth_estimate0/data.csv    #timestamp, p_RS_R_x [m], ..., b_a_RS_S_z [m s^-2]
    mav0/state_groundtruth_estimate0/sensor.yaml

Frames: R = world (z up), S = body = IMU frame, C = cam0 optical frame; the camera pose is
``T_R_C`` and the ground truth is ``T_R_S = T_R_C * inv(T_BS)`` with EuRoC's real cam0 ``T_BS``
(= ``T_S_C``). Velocities are the body origin's in R; no IMU is simulated, so the bias columns are 0.
"""
from __future__ import annotations

import secrets
import shutil
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from ..evaluation.io import replace_folder
from ..geometry import quat_xyzw_from_matrix, se3_inverse
from .camera import CameraSpec
from .sequence import Sequence, SequenceSpec

EUROC_T_BS_CAM0 = np.array(
    [
        [0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975],
        [0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768],
        [-0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949],
        [0.0, 0.0, 0.0, 1.0],
    ]
)
"""EuRoC cam0 extrinsics ``T_BS``: pose of cam0 (optical) in the body/IMU frame, from its sensor.yaml."""

GT_RATE_HZ = 200.0
GT_MARGIN_S = 0.5
"""Ground truth starts this long before the first image and ends this long after the last."""

GT_HEADER = (
    "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], "
    "v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], "
    "b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], "
    "b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]"
)


def gt_stamps_ns(spec: SequenceSpec, rate_hz: float = GT_RATE_HZ) -> list[int]:
    """Ground-truth stamps (ns) at ``rate_hz`` covering the images with a ``GT_MARGIN_S`` margin."""
    step = 1e9 / rate_hz
    n = int(np.floor((spec.duration_s + 2 * GT_MARGIN_S) * rate_hz)) + 1
    first = spec.start_ns - round(GT_MARGIN_S * 1e9)
    return [first + round(i * step) for i in range(n)]


def body_poses(seq: Sequence, stamps_ns: list[int], T_body_cam: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """``T_world_body`` (N, 4, 4) at ``stamps_ns`` for a camera mounted at ``T_body_cam``."""
    t = np.array([seq.spec.time_s(s) for s in stamps_ns])
    return seq.trajectory.poses(t) @ se3_inverse(T_body_cam)


def body_velocities(seq: Sequence, stamps_ns: list[int], T_body_cam: npt.NDArray[np.float64], h: float = 1e-4) -> npt.NDArray[np.float64]:
    """Velocity (N, 3) of the body origin in the world frame (m/s), central differences."""
    t = np.array([seq.spec.time_s(s) for s in stamps_ns])
    inv = se3_inverse(T_body_cam)
    a = (seq.trajectory.poses(t - h) @ inv)[:, :3, 3]
    b = (seq.trajectory.poses(t + h) @ inv)[:, :3, 3]
    return (b - a) / (2 * h)


def _fmt(x: float) -> str:
    return repr(float(x))


def sensor_yaml(camera: CameraSpec, rate_hz: float, T_BS: npt.NDArray[np.float64]) -> str:
    """cam0/sensor.yaml text in EuRoC's layout."""
    if camera.distortion_model not in ("plumb_bob", "none"):
        raise ValueError(f"EuRoC sensor.yaml supports radial-tangential only, got {camera.distortion_model}")
    d = list(camera.distortion[:4]) if camera.distortion_model == "plumb_bob" else [0.0, 0.0, 0.0, 0.0]
    rows = ",\n         ".join(", ".join(_fmt(v) for v in row) for row in T_BS)
    return (
        "# General sensor definitions.\n"
        "sensor_type: camera\n"
        "comment: synthetic VI-Sensor cam0 (tartanvo_ros.synthetic)\n\n"
        "# Sensor extrinsics wrt. the body-frame.\n"
        f"T_BS:\n  cols: 4\n  rows: 4\n  data: [{rows}]\n\n"
        "# Camera specific definitions.\n"
        f"rate_hz: {rate_hz:g}\n"
        f"resolution: [{camera.width}, {camera.height}]\n"
        "camera_model: pinhole\n"
        f"intrinsics: [{', '.join(_fmt(v) for v in camera.intrinsics)}] #fu, fv, cu, cv\n"
        "distortion_model: radial-tangential\n"
        f"distortion_coefficients: [{', '.join(_fmt(v) for v in d)}]\n"
    )


GT_SENSOR_YAML = (
    "# Synthetic ground truth (exact): pose of the body/IMU frame S in the world frame R.\n"
    "sensor_type: visual-inertial\n"
    "comment: tartanvo_ros.synthetic exact trajectory sampled at 200 Hz; biases are 0 (no IMU simulated)\n\n"
    "T_BS:\n  cols: 4\n  rows: 4\n  data: [1.0, 0.0, 0.0, 0.0,\n         0.0, 1.0, 0.0, 0.0,\n"
    "         0.0, 0.0, 1.0, 0.0,\n         0.0, 0.0, 0.0, 1.0]\n"
)


def write_euroc(out_dir: str | Path, spec: SequenceSpec, T_BS: npt.NDArray[np.float64] = EUROC_T_BS_CAM0) -> Path:
    """Render ``spec`` into an EuRoC ASL folder ``out_dir/mav0``; returns the ``mav0`` path.

    Rendered into a hidden sibling and renamed into place, so an interrupted run leaves the previous recording or
    none. An existing ``mav0`` is replaced only if this module wrote it; any other raises ``FileExistsError``.
    """
    mav0 = Path(out_dir) / "mav0"
    if mav0.exists() and not _written_here(mav0):
        raise FileExistsError(f"{mav0} exists and was not written by tartanvo-synth: not replaced")
    mav0.parent.mkdir(parents=True, exist_ok=True)
    stage = mav0.parent / f".mav0.tmp-{secrets.token_hex(8)}"
    stage.mkdir()  # not mkdtemp (0700): the umask applies, as to any folder the user makes
    try:
        _write_mav0(stage, spec, T_BS)
        replace_folder(stage, mav0)
    finally:
        shutil.rmtree(stage, ignore_errors=True)  # gone already after the rename
    return mav0


def _written_here(mav0: Path) -> bool:
    """True if ``mav0`` holds this module's ground-truth sensor.yaml (a tartanvo-synth recording)."""
    marker = mav0 / "state_groundtruth_estimate0" / "sensor.yaml"
    try:
        return marker.read_text(encoding="utf-8") == GT_SENSOR_YAML
    except (OSError, UnicodeDecodeError):
        return False


def _write_mav0(mav0: Path, spec: SequenceSpec, T_BS: npt.NDArray[np.float64]) -> None:
    """Every file of ``mav0`` (an existing, empty folder)."""
    cam_dir = mav0 / "cam0"
    data_dir = cam_dir / "data"
    gt_dir = mav0 / "state_groundtruth_estimate0"
    data_dir.mkdir(parents=True, exist_ok=True)
    gt_dir.mkdir(parents=True, exist_ok=True)
    seq = Sequence(spec)
    lines = ["#timestamp [ns],filename"]
    for frame in seq.frames():
        name = f"{frame.stamp_ns}.png"
        if not cv2.imwrite(str(data_dir / name), frame.image):
            raise OSError(f"could not write {data_dir / name}")
        lines.append(f"{frame.stamp_ns},{name}")
    (cam_dir / "data.csv").write_text("\n".join(lines) + "\n")
    (cam_dir / "sensor.yaml").write_text(sensor_yaml(spec.camera, spec.rate_hz, T_BS))
    stamps = gt_stamps_ns(spec)
    poses = body_poses(seq, stamps, T_BS)
    vel = body_velocities(seq, stamps, T_BS)
    rows = [GT_HEADER]
    for stamp, T, v in zip(stamps, poses, vel):
        x, y, z, w = quat_xyzw_from_matrix(T[:3, :3])
        vals = [*T[:3, 3], w, x, y, z, *v] + [0.0] * 6
        rows.append(f"{stamp}," + ",".join(f"{val:.9g}" for val in vals))
    (gt_dir / "data.csv").write_text("\n".join(rows) + "\n")
    (gt_dir / "sensor.yaml").write_text(GT_SENSOR_YAML, encoding="utf-8")
