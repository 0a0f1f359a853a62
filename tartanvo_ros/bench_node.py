"""Node end-to-end latency benchmark: image published -> odometry received, over DDS on this machine.

Starts ``python -m tartanvo_ros.node`` as its own process, publishes a synthetic 752x480 mono8 stream
with CameraInfo at ``rate_hz`` (slower than inference, so latency is not queueing), and measures for
each odometry message the time since its image was published. Also reports the node's peak RSS
(``VmHWM`` of its process). DDS stays on localhost (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``).
The frames are the rendered EuRoC-like ones of ``tartanvo-bench``'s default-pipeline cases. The latency is
compared with two compute times: the same frames through ``VOSession.process`` in this process, back to back with
the node's threads, measured before the node starts and again after it stopped (the host's speed drifts; the ratio
uses their mean), and the node's own mean inference time (``inference_ms_mean`` of its ``/diagnostics``, last 50
frames, paced at ``rate_hz`` beside DDS). A third reference tells the node's own cost from the compute's: the same
frames through ``VOSession.process`` in this process once more, paced at ``rate_hz`` as the node gets them, without
DDS (``paced_compute_ms_p50`` / ``_p99``; it adds ``frames / rate_hz`` seconds to the run): the target's ratio is
the paced compute's own p99 over the back-to-back compute times the node's p99 over the paced p99
(``latency_split``). The host's steal time
during the stream and during the paced reference (``host_steal_pct``, ``paced_host_steal_pct``; ``cpuinfo``) tells
a run on a busy virtual-machine host from one on a quiet host.

Isolation: localhost-only discovery in its own ``ROS_DOMAIN_ID`` (``DOMAIN_ID`` unless told another; never the
caller's, which may be a robot's), the node's topics remapped to ``/tartanvo_bench_<pid>/...`` and its TF broadcast
off, so two runs on one host do not see each other's odometry and nothing lands on a running robot's ``/tf``.
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from typing import Any, Dict, List, Optional

import numpy as np

from .cpuinfo import cpu_times, steal_percent

DOMAIN_ID = 41
"""The benchmark's ROS domain (``tartanvo-bench --node-domain-id``)."""


def latency_split(latency_p99_ms: float, compute_ms: float, paced_p99_ms: float) -> Dict[str, float]:
    """The target's ratio, the node's p99 latency over the back-to-back compute (``p99_over_compute``), as the product
    of the compute's own p99 when paced at the camera rate over the back-to-back compute (``paced_p99_over_compute``:
    what the host does to the compute between frames, without the node or DDS) and the node's p99 over that
    (``p99_over_paced_p99``: what the node and DDS add). Times in ms; NaN where a time is missing or not positive."""
    def ratio(a: float, b: float) -> float:
        return a / b if np.isfinite(a) and np.isfinite(b) and a > 0 and b > 0 else float("nan")

    return {
        "p99_over_compute": ratio(latency_p99_ms, compute_ms),
        "paced_p99_over_compute": ratio(paced_p99_ms, compute_ms),
        "p99_over_paced_p99": ratio(latency_p99_ms, paced_p99_ms),
    }


def _peak_rss_mb(pid: int) -> Optional[float]:
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def run_node_benchmark(
    frames: int = 300, rate_hz: float = 10.0, checkpoint: str = "", warmup: int = 5, domain_id: int = DOMAIN_ID
) -> Dict[str, Any]:
    """Latency statistics (ms) of the node on a synthetic stream, in ROS domain ``domain_id``; see the module
    docstring."""
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_DOMAIN_ID"] = str(domain_id)
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import CameraInfo, Image

    from msg_adapters import numpy_to_image

    from .bench import _rendered_frames
    from .checkpoint import default_checkpoint_path, load_checkpoint

    gray, k = _rendered_frames(frames)
    model = load_checkpoint(checkpoint or default_checkpoint_path())  # the node's model, for the back-to-back compute
    compute_before_ms = _pipeline_compute_ms(gray, k, model)

    ns = f"/tartanvo_bench_{os.getpid()}"
    args = [sys.executable, "-m", "tartanvo_ros.node", "--ros-args", "-r", f"image:={ns}/image",
            "-r", f"camera_info:={ns}/camera_info", "-r", f"/tartanvo/odom:={ns}/odom", "-r", f"/tartanvo/pose:={ns}/pose",
            "-r", f"/diagnostics:={ns}/diagnostics", "-p", "publish_tf:=false", "-p", "publish_path:=false"]
    if checkpoint:
        args += ["-p", f"checkpoint:={checkpoint}"]
    log = tempfile.TemporaryFile()  # the node's log: a pipe nobody reads would block the node once full
    node_proc = subprocess.Popen(args, env=dict(os.environ), stdout=subprocess.DEVNULL, stderr=log)

    def log_tail() -> str:
        log.seek(0)
        return log.read().decode(errors="replace")[-2000:]

    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("tartanvo_bench", context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    sent: Dict[int, float] = {}
    latencies: List[float] = []
    def on_odom(msg: Any) -> None:
        published = sent.get(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
        if published is not None:
            latencies.append(time.perf_counter() - published)

    node.create_subscription(Odometry, f"{ns}/odom", on_odom, 10)
    node_inference: List[float] = []  # the node's own inference_ms_mean (last 50 frames) from /diagnostics
    camera_models: List[int] = [0]  # the node's camera_model_builds, from /diagnostics

    def on_diagnostics(msg: Any) -> None:
        for status in msg.status:
            for kv in status.values:
                if kv.key == "inference_ms_mean" and float(kv.value) > 0:
                    node_inference.append(float(kv.value))
                elif kv.key == "camera_model_builds":
                    camera_models[0] = int(kv.value)

    node.create_subscription(DiagnosticArray, f"{ns}/diagnostics", on_diagnostics, 10)
    image_pub = node.create_publisher(Image, f"{ns}/image", qos_profile_sensor_data)
    info_pub = node.create_publisher(CameraInfo, f"{ns}/camera_info", qos_profile_sensor_data)
    info = CameraInfo(width=k.width, height=k.height, distortion_model="plumb_bob")  # the frames' own camera
    info.k = [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0]
    info.p = [k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    info.d = [0.0] * 5
    try:
        deadline = time.monotonic() + 60.0
        while image_pub.get_subscription_count() == 0 or node.count_publishers(f"{ns}/odom") == 0:
            if node_proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"node did not come up: {log_tail()}")
            executor.spin_once(timeout_sec=0.05)
        # CameraInfo and Image travel on different topics: let the node take the first CameraInfo before the
        # first image, else that image is dropped (no intrinsics yet) and the stream starts one frame late.
        while camera_models[0] == 0:
            if node_proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"node did not take the CameraInfo: {log_tail()}")
            info_pub.publish(info)
            executor.spin_once(timeout_sec=0.1)
        period = 1.0 / rate_hz
        steal_before = cpu_times()
        for i, img in enumerate(gray):
            stamp_ns = 1_000_000_000 + i * int(period * 1e9)
            msg = numpy_to_image(img, "mono8", Image, stamp_ns=stamp_ns, frame_id="cam0")
            info.header = msg.header
            info_pub.publish(info)
            sent[stamp_ns] = time.perf_counter()
            image_pub.publish(msg)
            next_at = time.perf_counter() + period
            while time.perf_counter() < next_at:
                executor.spin_once(timeout_sec=max(0.0, next_at - time.perf_counter()))
        end = time.perf_counter() + 3.0
        while len(latencies) < frames - 1 and time.perf_counter() < end:
            executor.spin_once(timeout_sec=0.05)
        stream_steal = steal_percent(steal_before, cpu_times())
        rss = _peak_rss_mb(node_proc.pid)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
        node_proc.terminate()
        try:
            node_proc.wait(timeout=10)
        except subprocess.TimeoutExpired:  # never leave the node running
            node_proc.kill()
            node_proc.wait()
        log.close()
    compute_after_ms = _pipeline_compute_ms(gray, k, model)
    compute_ms = 0.5 * (compute_before_ms + compute_after_ms)
    steal_before = cpu_times()
    paced = _pipeline_compute_times_ms(gray, k, model, period_s=1.0 / rate_hz)[warmup:]
    paced_steal = steal_percent(steal_before, cpu_times())
    ms = np.array(latencies[warmup:]) * 1e3
    p99 = float(np.percentile(ms, 99)) if len(ms) else float("nan")
    paced_p99 = float(np.percentile(paced, 99)) if paced else float("nan")
    return {
        "frames_published": frames,
        "odometry_received": len(latencies),
        "latency_ms_p50": float(np.percentile(ms, 50)) if len(ms) else float("nan"),
        "latency_ms_p99": p99,
        "node_peak_rss_mb": rss,
        "rate_hz": rate_hz,
        "pipeline_compute_ms_median": compute_ms,
        "pipeline_compute_ms_before_after": [compute_before_ms, compute_after_ms],
        "latency_samples": int(len(ms)),
        **latency_split(p99, compute_ms, paced_p99),
        "node_inference_ms_mean": node_inference[-1] if node_inference else float("nan"),
        "p99_over_node_inference": p99 / node_inference[-1] if len(ms) and node_inference else float("nan"),
        "paced_compute_ms_p50": float(np.percentile(paced, 50)) if paced else float("nan"),
        "paced_compute_ms_p99": paced_p99,
        "host_steal_pct": stream_steal,
        "paced_host_steal_pct": paced_steal,
    }


def _pipeline_compute_ms(frames: List[np.ndarray], k: Any, model: Any) -> float:
    """Median ``VOSession.process`` time (ms) over ``frames`` in this process, back to back, with the node's model and
    threads."""
    return float(np.median(_pipeline_compute_times_ms(frames, k, model)))


def _pipeline_compute_times_ms(frames: List[np.ndarray], k: Any, model: Any, period_s: float = 0.0) -> List[float]:
    """``VOSession.process`` times (ms) of ``frames[1:]`` in this process with the node's model and threads: back to
    back, or one frame every ``period_s`` (sleeping in between, as the node waits for its camera: on a virtual
    machine an idle core can take milliseconds to come back, and caches go cold)."""
    import torch

    from .pipeline import PipelineConfig, VOSession, recommended_torch_threads

    previous_threads = torch.get_num_threads()
    torch.set_num_threads(recommended_torch_threads(model))
    try:
        session = VOSession(model, PipelineConfig())
        session.process(frames[0], 0, k)
        step_ns = int(period_s * 1e9) or 100_000_000  # the stamps follow the pacing (back to back: as at 10 Hz)
        times = []
        for i, frame in enumerate(frames[1:], start=1):
            start = time.perf_counter()
            session.process(frame, i * step_ns, k)
            elapsed = time.perf_counter() - start
            times.append(1e3 * elapsed)
            if period_s > elapsed:
                time.sleep(period_s - elapsed)
    finally:
        torch.set_num_threads(previous_threads)
    return times
