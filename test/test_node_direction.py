"""Direction of the node's odometry with the bundled trained model: forward -> +x, left yaw -> +yaw (base_link, REP-103).

The synthetic input (a textured plane 3 m in front of the camera) is checked here too, model-free, so the
direction test has a verified stimulus: forward motion gives expanding flow, left yaw moves the image right.
"""
from __future__ import annotations

import math
from typing import Any, List

import cv2
import numpy as np
import pytest

from node_harness import DT_NS, T0_NS, Graph, plane_texture, render_plane, wait_until
from tartanvo_ros.checkpoint import default_checkpoint_path
from tartanvo_ros.geometry import make_transform, matrix_from_rotvec

YAW_STEP_RAD = math.radians(1.5)
FORWARD_STEP_M = 0.05


def sequence(kind: str, n: int = 6) -> List[np.ndarray]:
    """Frames of the plane: camera moving forward (optical +z) or yawing left (about optical -y = base +z)."""
    tex = plane_texture(3)
    poses = []
    for i in range(n):
        if kind == "forward":
            poses.append(make_transform(np.eye(3), [0.0, 0.0, i * FORWARD_STEP_M]))
        else:
            poses.append(make_transform(matrix_from_rotvec([0.0, -i * YAW_STEP_RAD, 0.0]), np.zeros(3)))
    return [render_plane(tex, T) for T in poses]


def dis_flow(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    return dis.calc(cv2.cvtColor(a, cv2.COLOR_BGR2GRAY), cv2.cvtColor(b, cv2.COLOR_BGR2GRAY), None)


def test_synthetic_stimulus_moves_as_intended():
    fwd = sequence("forward", 2)
    flow = dis_flow(fwd[0], fwd[1])[20:-20, 20:-20]
    h, w = flow.shape[:2]
    ys, xs = np.mgrid[0:h, 0:w]
    radial = flow[..., 0] * (xs - w / 2) + flow[..., 1] * (ys - h / 2)
    assert np.mean(radial > 0) > 0.8  # expansion: moving forward
    yaw = sequence("yaw", 2)
    dx = np.median(dis_flow(yaw[0], yaw[1])[..., 0])
    assert dx == pytest.approx(250.0 * math.tan(YAW_STEP_RAD), rel=0.2)  # image content moves right


def _yaw(msg: Any) -> float:
    q = msg.pose.pose.orientation
    return math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))


@pytest.mark.parametrize("kind", ["forward", "yaw"])
def test_bundled_model_direction_in_base_link(kind):
    assert default_checkpoint_path().exists(), f"the bundled model is missing: {default_checkpoint_path()}"
    g = Graph(76 if kind == "forward" else 77, {"checkpoint": "", "num_threads": 2})
    try:
        frames = sequence(kind)
        for i, frame in enumerate(frames):
            g.send_and_wait(frame, T0_NS + i * DT_NS, i + 1)
        wait_until(lambda: len(g.odom_copy()) >= len(frames) - 1, 10.0, "odometry")
        last = g.odom_copy()[-1]
        p = last.pose.pose.position
        if kind == "forward":
            norm = math.sqrt(p.x**2 + p.y**2 + p.z**2)
            assert p.x > 0.8 * norm, (p.x, p.y, p.z)
            assert abs(_yaw(last)) < math.radians(3.0)
        else:
            expected = (len(frames) - 1) * YAW_STEP_RAD
            assert 0.5 * expected < _yaw(last) < 2.0 * expected, (_yaw(last), expected)
    finally:
        g.close()
