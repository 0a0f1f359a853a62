"""Test support for tartanvo_node: a textured-plane image source and an in-process ROS graph harness."""
from __future__ import annotations

import os
import threading
import time
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from tartanvo_ros.spinning import SpinThread  # noqa: E402

W, H = 320, 240
FX = FY = 250.0
CX, CY = W / 2.0, H / 2.0
T0_NS = 1_000_000_000
DT_NS = 100_000_000


def random_checkpoint(tmp_dir: Path) -> Path:
    """A checkpoint with explicit random weights (DIS matcher), for plumbing tests only."""
    import torch

    from tartanvo_ros.checkpoint import ModelMetadata, build_model, save_checkpoint

    torch.manual_seed(0)
    meta = ModelMetadata(matcher="dis", pose_width=0.5, trained_on="random init (test)")
    path = tmp_dir / "random_test.pt"
    save_checkpoint(build_model(meta), meta, path)
    return path


def plane_texture(seed: int = 0, width: int = 3 * W, height: int = 3 * H) -> np.ndarray:
    """(height, width, 3) uint8 multi-scale blob texture (well textured at every scale)."""
    rng = np.random.default_rng(seed)
    acc = np.zeros((height, width), np.float32)
    for sigma in (1.0, 3.0, 8.0):
        acc += cv2.GaussianBlur(rng.standard_normal((height, width)).astype(np.float32), (0, 0), sigma) * sigma
    acc = (acc - acc.min()) / (acc.max() - acc.min()) * 255.0
    gray = acc.astype(np.uint8)
    return cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)


def K(fx: float = FX, fy: float = FY, cx: float = CX, cy: float = CY) -> np.ndarray:
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def render_plane(texture: np.ndarray, T_ref_cam: np.ndarray, depth_m: float = 3.0) -> np.ndarray:
    """View (H, W, 3) of a fronto-parallel textured plane at optical Z = depth_m of the reference camera.

    ``T_ref_cam``: pose (optical frame) of the rendering camera in the reference camera; the texture is the
    reference view, centred, of a camera with 3x the image size.
    """
    r, t = T_ref_cam[:3, :3], T_ref_cam[:3, 3]
    n = np.array([0.0, 0.0, 1.0])
    d_cam = depth_m - n @ t
    h_ref_cam = r + np.outer(t, n @ r) / d_cam  # maps camera rays to reference rays on the plane
    k_tex = K(cx=CX + W, cy=CY + H)
    hom = k_tex @ h_ref_cam @ np.linalg.inv(K())
    return cv2.warpPerspective(texture, hom, (W, H), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)


def image_msg(bgr: np.ndarray, stamp_ns: int, frame_id: str = "camera_optical_frame", encoding: str = "bgr8") -> Any:
    from sensor_msgs.msg import Image

    from msg_adapters import numpy_to_image

    return numpy_to_image(bgr, encoding, Image, stamp_ns=stamp_ns, frame_id=frame_id)


def compressed_image_msg(bgr: np.ndarray, stamp_ns: int, codec: str = "png", frame_id: str = "camera_optical_frame") -> Any:
    """``sensor_msgs/CompressedImage`` of a BGR (or gray) frame, as compressed_image_transport writes it."""
    from sensor_msgs.msg import CompressedImage

    from msg_adapters import numpy_to_compressed_image

    return numpy_to_compressed_image(bgr, codec, CompressedImage, stamp_ns=stamp_ns, frame_id=frame_id)


def camera_info_msg(stamp_ns: int = 0, fx: float = FX, width: int = W, height: int = H, d: Optional[List[float]] = None) -> Any:
    from sensor_msgs.msg import CameraInfo

    from msg_adapters import ns_to_time
    from builtin_interfaces.msg import Time

    msg = CameraInfo()
    msg.header.stamp = ns_to_time(stamp_ns, Time)
    msg.header.frame_id = "camera_optical_frame"
    msg.width, msg.height = width, height
    msg.k = [fx, 0.0, width / 2.0, 0.0, fx, height / 2.0, 0.0, 0.0, 1.0]
    msg.p = [fx, 0.0, width / 2.0, 0.0, 0.0, fx, height / 2.0, 0.0, 0.0, 0.0, 1.0, 0.0]
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    msg.distortion_model = "plumb_bob"
    msg.d = list(d) if d is not None else [0.0] * 5
    return msg


def forward_frames(n: int, step_m: float = 0.05, seed: int = 0) -> List[np.ndarray]:
    """n views of the plane, the camera moving forward (optical +z) by step_m per frame."""
    tex = plane_texture(seed)
    frames = []
    for i in range(n):
        T = np.eye(4)
        T[2, 3] = i * step_m
        frames.append(render_plane(tex, T))
    return frames


def wait_until(predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.01)


class Graph:
    """A TartanVONode plus a test I/O node in one rclpy context on its own domain, spun in a thread.

    With ``image_transport: compressed`` in ``params`` the images go out as CompressedImage on ``/image/compressed``.
    """

    def __init__(self, domain_id: int, params: Dict[str, Any], camera_info_qos: Any = None, before_node: Optional[Callable[["Graph"], None]] = None) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from nav_msgs.msg import Odometry
        from rclpy.executors import MultiThreadedExecutor
        from rclpy.parameter import Parameter
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import CameraInfo, CompressedImage, Image
        from std_msgs.msg import Float32

        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.io = rclpy.create_node("tartanvo_test_io", context=self.ctx)
        reliable = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
        self.compressed = params.get("image_transport") == "compressed"
        if self.compressed:
            self.image_pub = self.io.create_publisher(CompressedImage, "/image/compressed", reliable)
        else:
            self.image_pub = self.io.create_publisher(Image, "/image", reliable)
        self.info_pub = self.io.create_publisher(CameraInfo, "/camera_info", camera_info_qos or reliable)
        self.scale_pub = self.io.create_publisher(Float32, "/scale", reliable)
        self.odom: List[Any] = []
        self.diags: List[Any] = []
        self._lock = threading.Lock()
        self.io.create_subscription(Odometry, "/tartanvo/odom", self._on_odom, QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE))
        self.io.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)
        if before_node is not None:
            before_node(self)
        from tartanvo_ros.node import TartanVONode

        overrides = [Parameter(k, value=v) for k, v in params.items()]
        self.node = TartanVONode(context=self.ctx, parameter_overrides=overrides)
        self.executor = MultiThreadedExecutor(num_threads=2, context=self.ctx)
        self.executor.add_node(self.node)
        self.executor.add_node(self.io)
        self._spin = SpinThread(self.executor)
        self._spin.start()
        try:
            wait_until(lambda: self.image_pub.get_subscription_count() >= 1, 5.0, f"the node to subscribe to {self.image_pub.topic_name}")
            wait_until(lambda: self.node._odom_pub.get_subscription_count() >= 1, 5.0, "the test to subscribe to /tartanvo/odom")
            wait_until(lambda: self.info_pub.get_subscription_count() >= 1, 5.0, "the node to subscribe to /camera_info")
        except AssertionError:
            self.close()  # the caller never gets the graph: stop its threads before the error propagates
            raise

    def _on_odom(self, msg: Any) -> None:
        with self._lock:
            self.odom.append(msg)

    def _on_diag(self, msg: Any) -> None:
        with self._lock:
            self.diags.append(msg)

    def counter(self, name: str) -> int:
        """A drop counter or other integer diagnostics value, read from the node's bookkeeping."""
        snap = self.node._stats.snapshot(time.monotonic())
        return snap.drops[name] if name in snap.drops else int(getattr(snap, name))

    def send(self, bgr: np.ndarray, stamp_ns: int, with_info: bool = True, encoding: str = "bgr8", codec: str = "png") -> None:
        """Publish one frame (``encoding`` for Image, ``codec`` for CompressedImage), after its CameraInfo."""
        if with_info:
            first = self.counter("camera_model_builds") == 0
            if first:
                wait_until(lambda: self.info_pub.get_subscription_count() >= 1, 5.0, "the camera_info subscription")
            self.info_pub.publish(camera_info_msg(stamp_ns))
            if first:  # CameraInfo and Image travel on different topics: let the first one land before the image
                wait_until(lambda: self.counter("camera_model_builds") >= 1, 5.0, "the first CameraInfo")
        if self.compressed:
            self.image_pub.publish(compressed_image_msg(bgr, stamp_ns, codec))
        else:
            self.image_pub.publish(image_msg(bgr, stamp_ns, encoding=encoding))

    def settle(self, timeout_s: float = 30.0) -> None:
        """Wait until every received image has been taken by the worker and handled."""
        def idle() -> bool:
            s = self.node._stats.snapshot(time.monotonic())
            handled = s.processed + sum(s.drops.values()) - s.drops["bad_camera_info"] - s.drops["bad_scale"]
            return self.node._slot.pending == 0 and handled >= s.received and not self.node._state_lock.locked()
        wait_until(idle, timeout_s, "the node to handle every received image")

    def send_and_wait(self, bgr: np.ndarray, stamp_ns: int, expected_received: int, **kw: Any) -> None:
        """Publish one frame and wait until the node received and handled it (lock-step, no stale drops)."""
        self.send(bgr, stamp_ns, **kw)
        wait_until(lambda: self.counter("received") >= expected_received, 5.0, f"image {expected_received} to arrive")
        self.settle()

    def odom_copy(self) -> List[Any]:
        with self._lock:
            return list(self.odom)

    def close(self) -> None:
        self._spin.stop()  # out of the wait set before the executor and its nodes are destroyed
        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        self.io.destroy_node()
        self.ctx.try_shutdown()
