"""End-to-end: ``python -m tartanvo_ros.node`` as its own process, DDS between processes (domains 60-61)."""
from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Dict, List

import numpy as np
import pytest

from tartanvo_ros.spinning import SpinThread

from node_harness import DT_NS, T0_NS, camera_info_msg, forward_frames, image_msg, random_checkpoint, wait_until

rclpy = pytest.importorskip("rclpy")
REPO = Path(__file__).resolve().parent.parent
E2E_DOMAIN, FAIL_DOMAIN = 60, 61
STARTUP_S = 60.0  # importing torch + rclpy on a loaded 2-core machine


def node_env(domain: int) -> Dict[str, str]:
    return {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "OMP_NUM_THREADS": "1"}


def start_node(ros_args: List[str], domain: int) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "tartanvo_ros.node", "--ros-args", *ros_args]
    return subprocess.Popen(cmd, cwd=REPO, env=node_env(domain), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def stamp_of(msg: Any) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


class Io:
    """Camera-driver stand-in and odometry/diagnostics listener in this process."""

    def __init__(self, domain: int) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from nav_msgs.msg import Odometry
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import qos_profile_sensor_data
        from sensor_msgs.msg import CameraInfo, Image

        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("e2e_camera", context=self.ctx)
        self.image_pub = self.node.create_publisher(Image, "/cam0/image_raw", 10)
        self.info_pub = self.node.create_publisher(CameraInfo, "/cam0/camera_info", qos_profile_sensor_data)
        self.odom: List[Any] = []
        self.processed = 0
        self.camera_builds = 0
        self.node.create_subscription(Odometry, "/tartanvo/odom", self.odom.append, 50)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.thread = SpinThread(self.executor)
        self.thread.start()

    def _on_diag(self, msg: Any) -> None:
        for status in msg.status:
            values = {v.key: v.value for v in status.values}
            if "frames_processed" in values:
                self.processed = int(values["frames_processed"])
                self.camera_builds = int(values["camera_model_builds"])

    def close(self) -> None:
        self.thread.stop()  # out of the wait set before the executor and its node are destroyed
        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        self.ctx.try_shutdown()


def test_node_process_publishes_odometry_and_exits_cleanly_on_sigint(tmp_path):
    checkpoint = random_checkpoint(tmp_path)
    proc = start_node(
        ["-p", f"checkpoint:={checkpoint}", "-p", "num_threads:=1", "-p", "diagnostics_period_s:=0.1",
         "-p", "qos_reliability:=reliable", "-r", "image:=/cam0/image_raw", "-r", "camera_info:=/cam0/camera_info"],
        E2E_DOMAIN,
    )
    io = Io(E2E_DOMAIN)
    try:
        wait_until(lambda: io.image_pub.get_subscription_count() >= 1 or proc.poll() is not None, STARTUP_S, "the node")
        assert proc.poll() is None, proc.communicate()[0]
        wait_until(lambda: io.node.count_publishers("/tartanvo/odom") >= 1, 5.0, "the odometry publisher")
        frames = forward_frames(5)
        wait_until(lambda: _send_info(io) and io.camera_builds >= 1, 10.0, "the node to take the CameraInfo")
        for i, frame in enumerate(frames):
            stamp = T0_NS + i * DT_NS
            io.info_pub.publish(camera_info_msg(stamp))
            io.image_pub.publish(image_msg(frame, stamp))
            wait_until(lambda: io.processed >= i + 1, 30.0, f"frame {i} to be processed")
        wait_until(lambda: len(io.odom) >= len(frames) - 1, 5.0, "odometry of every pair")
        odom = list(io.odom)
        assert [stamp_of(m) for m in odom] == [T0_NS + i * DT_NS for i in range(1, len(frames))]
        for m in odom:
            assert m.header.frame_id == "odom" and m.child_frame_id == "base_link"
            cov = np.concatenate([np.asarray(m.pose.covariance), np.asarray(m.twist.covariance)])
            assert np.all(np.isfinite(cov)) and np.all(np.diag(np.asarray(m.pose.covariance).reshape(6, 6)) > 0)
            p = m.pose.pose.position
            assert all(math.isfinite(v) for v in (p.x, p.y, p.z))
    finally:
        out = close_and_stop(io, proc, signal.SIGINT)
    assert proc.returncode == 0, out
    assert "Traceback" not in out, out


def close_and_stop(io: Io, proc: subprocess.Popen, sig: int) -> str:
    """Close the reader, then stop the node process with ``sig`` (even if the reader does not close cleanly);
    returns the node's output."""
    try:
        io.close()
    finally:
        if proc.poll() is None:
            proc.send_signal(sig)
        out = proc.communicate(timeout=30)[0]
    return out


def _send_info(io: Io) -> bool:
    """Publish a CameraInfo (best effort, like a camera driver: repeated until the node has one)."""
    io.info_pub.publish(camera_info_msg(T0_NS))
    time.sleep(0.05)
    return True


def _cuda_available() -> bool:
    import torch

    return torch.cuda.is_available()


@pytest.mark.parametrize(
    "case",
    [
        "missing_file",
        pytest.param("cuda_without_cuda", marks=pytest.mark.skipif(_cuda_available(), reason="this machine has CUDA")),
        pytest.param("bundled_default_missing", marks=pytest.mark.skipif(
            (REPO / "tartanvo_ros" / "models" / "tartanvo_ros_default.pt").exists(), reason="the bundled model exists")),
    ],
)
def test_node_process_refuses_to_start_without_a_usable_model(tmp_path, case):
    args = {
        "missing_file": ["-p", f"checkpoint:={tmp_path / 'absent.pt'}"],
        "cuda_without_cuda": ["-p", f"checkpoint:={random_checkpoint(tmp_path)}", "-p", "device:=cuda"],
        "bundled_default_missing": [],
    }[case]
    proc = start_node(args, FAIL_DOMAIN)
    out = proc.communicate(timeout=STARTUP_S)[0]
    assert proc.returncode == 1, out
    assert "Traceback" not in out, out
    expected = {"missing_file": str(tmp_path / "absent.pt"), "cuda_without_cuda": "no CUDA device",
                "bundled_default_missing": "tartanvo_ros_default.pt"}[case]
    assert expected in out


def test_node_process_exits_cleanly_on_sigterm(tmp_path):
    proc = start_node(["-p", f"checkpoint:={random_checkpoint(tmp_path)}", "-p", "num_threads:=1"], FAIL_DOMAIN)
    io = Io(FAIL_DOMAIN)
    try:
        wait_until(lambda: io.node.count_publishers("/tartanvo/odom") >= 1 or proc.poll() is not None, STARTUP_S, "the node")
    finally:
        out = close_and_stop(io, proc, signal.SIGTERM)
    assert proc.returncode == 0 and "Traceback" not in out, out
