"""tartanvo_node's failure paths, called directly on a node that is not spun: an unusable CameraInfo, a lost step,
a failure while building or publishing the outputs, run-time switches of the fixed scale, an unusable TF extrinsic."""
from __future__ import annotations

import math
import time
from types import SimpleNamespace
from typing import Any, Iterator, List, Tuple

import numpy as np
import pytest

from node_harness import DT_NS, T0_NS, camera_info_msg, random_checkpoint

rclpy = pytest.importorskip("rclpy")

DOMAIN = 76
"""Its own ROS domain (the graph tests use 62-75): nothing is awaited over DDS, but nothing crosses either."""
STEP_M = 0.1


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> str:
    return str(random_checkpoint(tmp_path_factory.mktemp("ckpt")))


@pytest.fixture
def make_node(checkpoint) -> Iterator[Any]:
    """``make_node(**params)``: a TartanVONode in a fresh context, not added to any executor."""
    from rclpy.parameter import Parameter

    from tartanvo_ros.node import TartanVONode

    made: List[Tuple[Any, Any]] = []

    def make(**params: Any) -> Any:
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=DOMAIN)
        values = {"checkpoint": checkpoint, "num_threads": 1, **params}
        node = TartanVONode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in values.items()])
        made.append((node, ctx))
        return node

    yield make
    for node, ctx in made:
        node.destroy_node()
        ctx.try_shutdown()


class _Log:
    """Stand-in for a node's logger: records (level, text)."""

    def __init__(self) -> None:
        self.lines: List[Tuple[str, str]] = []

    def __getattr__(self, level: str) -> Any:
        return lambda text, **kw: self.lines.append((level, str(text)))


def _capture_log(node: Any) -> _Log:
    log = _Log()
    node.get_logger = lambda: log
    return log


def _stub_motion(T_prev_curr: np.ndarray) -> Any:
    from tartanvo_ros.pipeline import MotionEstimate

    return MotionEstimate(T_prev_curr, 0.2, 10.0, 0.5, 0.1, 1.0)


def _turning_motion() -> np.ndarray:
    """Forward along optical z with a turn about optical -y (base +z): the pose's rotation matters."""
    from tartanvo_ros.geometry import make_transform, matrix_from_rotvec

    return make_transform(matrix_from_rotvec([0.0, -0.2, 0.0]), [0.0, 0.0, 1.0])


def _stamp(i: int) -> int:
    return T0_NS + i * DT_NS


def _job(i: int, generation: int = 0) -> Any:
    """The matched pair (i - 1, i) as the matching thread hands it over (the stub motion ignores its content)."""
    from tartanvo_ros.node import _MotionJob

    return _MotionJob(generation, SimpleNamespace(stamp_ns=_stamp(i)), _stamp(i), DT_NS, STEP_M)


def _snapshot(node: Any) -> Any:
    return node._stats.snapshot(time.monotonic())


# ---- CameraInfo ------------------------------------------------------------------------------------------------------
def test_a_huge_distorted_camera_info_is_a_counted_drop_and_the_last_model_stays(make_node):
    """10^7 x 10^7 with distortion on a raw topic: refused by the size bound before any map is built (it used to make
    cv2.initUndistortRectifyMap raise out of the callback, which killed the node)."""
    node = make_node()
    node._on_camera_info(camera_info_msg())
    good = node._camera._info_model
    assert good is not None and not node._camera.already_rectified
    node._on_camera_info(camera_info_msg(width=10_000_000, height=10_000_000, d=[0.1, 0.0, 0.0, 0.0, 0.0]))
    assert _snapshot(node).drops["bad_camera_info"] == 1 and _snapshot(node).camera_model_builds == 1
    assert node._camera._info_model is good


def test_an_unexpected_error_while_taking_a_camera_info_is_a_counted_drop_not_a_crash(make_node):
    node = make_node()
    node._on_camera_info(camera_info_msg())
    good = node._camera._info_model
    log = _capture_log(node)

    def failing(msg: Any) -> bool:
        raise RuntimeError("simulated OpenCV failure")

    node._camera.update_camera_info = failing
    node._on_camera_info(camera_info_msg(fx=300.0))
    assert _snapshot(node).drops["bad_camera_info"] == 1 and node._camera._info_model is good
    logged = [level for level, text in log.lines if "unexpected RuntimeError: simulated OpenCV failure" in text]
    assert logged == ["warning"]


# ---- a lost step -----------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("failure, reason", [("input_error", "model_failure"), ("non_finite", "non_finite_output")])
def test_a_lost_step_holds_the_pose_and_grows_its_covariance_by_the_missed_step_term(make_node, failure, reason):
    """Pair 2 of 3 loses its motion (the estimate raises InputError, or its motion is NaN): the pose after pair 3 is
    two steps, its covariance the two steps' plus the missed step's, propagated in order."""
    from tartanvo_ros.errors import InputError
    from tartanvo_ros.node_covariance import (
        MISSED_STEP_ROTATION_RAD,
        inflation,
        propagate_pose_covariance,
        step_covariance,
    )
    from tartanvo_ros.pipeline import TrajectoryIntegrator

    node = make_node(scale_source="fixed", fixed_step_m=STEP_M)
    motion = _turning_motion()

    def estimate(pair: Any) -> Any:
        if pair.stamp_ns in (_stamp(2), _stamp(4)):
            if failure == "input_error":
                raise InputError("simulated: no essential matrix could be estimated")
            return _stub_motion(np.full((4, 4), np.nan))
        return _stub_motion(motion)

    node._session.estimate = estimate
    for i in (1, 2, 3):
        node._finish_or_drop(_job(i))

    integrator = TrajectoryIntegrator(T_base_cam=node._integrator.T_base_cam.copy())
    good = _stub_motion(motion)
    step_cov = step_covariance(node._cov, STEP_M, inflation(good.texture_fraction, good.flow_median_px,
                                                            good.epipolar_residual_px, good.translation_norm_raw))
    missed_cov = np.diag([STEP_M**2] * 3 + [MISSED_STEP_ROTATION_RAD**2] * 3)
    assert MISSED_STEP_ROTATION_RAD == pytest.approx(0.1)
    R_0 = integrator.T_odom_base[:3, :3].copy()
    _, delta_1 = integrator.step(motion, STEP_M)
    expected = propagate_pose_covariance(np.zeros((6, 6)), R_0, delta_1[:3, 3], step_cov)
    R_1 = integrator.T_odom_base[:3, :3].copy()
    expected = propagate_pose_covariance(expected, R_1, np.zeros(3), missed_cov)  # pair 2: the pose holds
    _, delta_3 = integrator.step(motion, STEP_M)
    expected = propagate_pose_covariance(expected, R_1, delta_3[:3, 3], step_cov)

    np.testing.assert_allclose(node._integrator.T_odom_base, integrator.T_odom_base, rtol=0, atol=1e-12)
    np.testing.assert_allclose(node._pose_cov, expected, rtol=1e-12, atol=1e-15)
    snap = _snapshot(node)
    assert snap.missed_steps == 1 and snap.drops[reason] == 1 and snap.published == 2

    before = node._pose_cov.copy()  # a pair from before a reset: not part of this trajectory, nothing grows
    node._finish_or_drop(_job(4, generation=node._generation - 1))
    np.testing.assert_array_equal(node._pose_cov, before)
    assert _snapshot(node).missed_steps == 1


# ---- building, then committing, then publishing ----------------------------------------------------------------------
@pytest.mark.parametrize("builder", ["odometry_msg", "pose_stamped_msg"])
def test_a_failure_while_building_the_messages_leaves_pose_covariance_and_path_unchanged(make_node, monkeypatch,
                                                                                          builder):
    import tartanvo_ros.node as node_module

    node = make_node(scale_source="fixed", fixed_step_m=STEP_M, publish_path=True)
    node._session.estimate = lambda pair: _stub_motion(_turning_motion())
    node._finish_or_drop(_job(1))
    pose, cov, path = node._integrator.T_odom_base.copy(), node._pose_cov.copy(), list(node._path)

    def refusing(*args: Any, **kwargs: Any) -> Any:
        raise RuntimeError("simulated message builder failure")

    monkeypatch.setattr(node_module, builder, refusing)
    with pytest.raises(RuntimeError, match="simulated message builder failure"):
        node._finish(_job(2))
    np.testing.assert_array_equal(node._integrator.T_odom_base, pose)
    np.testing.assert_array_equal(node._pose_cov, cov)
    assert list(node._path) == path and _snapshot(node).published == 1 and _snapshot(node).missed_steps == 0


class _Publisher:
    """Stand-in for a publisher: records (name, state lock held, poses in a Path), or raises."""

    def __init__(self, name: str, node: Any, events: List[Tuple[str, bool, int]], fail: bool = False) -> None:
        self.name, self.node, self.events, self.fail = name, node, events, fail

    def publish(self, msg: Any) -> None:
        if self.fail:
            raise RuntimeError(f"simulated {self.name} publish failure")
        self.events.append((self.name, self.node._state_lock.locked(), len(getattr(msg, "poses", ()))))


def test_a_publish_error_after_the_messages_are_built_keeps_the_step(make_node):
    """The messages were built, so the step is committed (the camera did move); the failure propagates (the worker
    counts it as internal_error) and nothing is counted as published."""
    from tartanvo_ros.pipeline import TrajectoryIntegrator

    node = make_node(scale_source="fixed", fixed_step_m=STEP_M, publish_path=True)
    node._session.estimate = lambda pair: _stub_motion(_turning_motion())
    node._pose_pub = _Publisher("pose", node, [], fail=True)
    with pytest.raises(RuntimeError, match="simulated pose publish failure"):
        node._finish(_job(1))
    integrator = TrajectoryIntegrator(T_base_cam=node._integrator.T_base_cam.copy())
    integrator.step(_turning_motion(), STEP_M)
    np.testing.assert_allclose(node._integrator.T_odom_base, integrator.T_odom_base, rtol=0, atol=1e-12)
    assert np.all(np.diag(node._pose_cov) > 0) and len(node._path) == 1
    assert _snapshot(node).published == 0 and _snapshot(node).processed == 0


def test_the_path_is_published_after_the_odometry_with_the_state_lock_released(make_node):
    """The Path (the largest message: rclpy converts every pose) leaves the lock free for admission and ~/reset."""
    node = make_node(publish_path=True, path_max_length=2)
    node._session.estimate = lambda pair: _stub_motion(_turning_motion())
    events: List[Tuple[str, bool, int]] = []
    node._odom_pub, node._pose_pub = _Publisher("odom", node, events), _Publisher("pose", node, events)
    node._path_pub = _Publisher("path", node, events)
    for i in (1, 2, 3):
        node._finish_or_drop(_job(i))
    assert events == [("odom", True, 0), ("pose", True, 0), ("path", False, 1)] + [
        ("odom", True, 0), ("pose", True, 0), ("path", False, 2)] * 2
    assert [p.header.stamp.nanosec for p in node._path] == [_stamp(2) % 10**9, _stamp(3) % 10**9]


def test_a_path_built_before_a_reset_is_not_published_after_it(make_node):
    """~/reset between the release of the state lock and the path's publication: the old trajectory's path stays
    unpublished (the reset already answered), its odometry and pose went out before the reset."""
    import threading

    from std_srvs.srv import Trigger

    node = make_node(publish_path=True)
    node._session.estimate = lambda pair: _stub_motion(_turning_motion())
    events: List[Tuple[str, bool, int]] = []
    node._odom_pub, node._pose_pub = _Publisher("odom", node, events), _Publisher("pose", node, events)
    node._path_pub = _Publisher("path", node, events)

    class ResetFirst:
        """The path lock, with a ~/reset getting it first once armed."""

        def __init__(self) -> None:
            self.lock, self.armed = threading.Lock(), False

        def __enter__(self) -> None:
            if self.armed:
                self.armed = False
                node._on_reset(Trigger.Request(), Trigger.Response())
            self.lock.acquire()

        def __exit__(self, *exc: Any) -> None:
            self.lock.release()

    node._path_lock = ResetFirst()
    node._finish_or_drop(_job(1))
    node._path_lock.armed = True
    node._finish_or_drop(_job(2))
    assert events == [("odom", True, 0), ("pose", True, 0), ("path", False, 1), ("odom", True, 0), ("pose", True, 0)]
    assert len(node._path) == 0 and np.allclose(node._integrator.T_odom_base, np.eye(4))


# ---- fixed scale: switching between speed and step at run time -------------------------------------------------------
def test_fixed_scale_switches_between_speed_and_step_one_parameter_at_a_time(make_node):
    """Both > 0 is accepted and fixed_speed_mps takes precedence, so each switch works in single-parameter sets."""
    from rclpy.parameter import Parameter

    node = make_node(scale_source="fixed", fixed_speed_mps=1.0)
    log = _capture_log(node)

    def set_one(name: str, value: float) -> Any:
        return node.set_parameters([Parameter(name, value=value)])[0]

    def step_m() -> float:
        return float(node._scale.step_m(DT_NS, _stamp(1), 0))

    assert step_m() == pytest.approx(0.1)
    assert set_one("fixed_step_m", 0.3).successful  # speed -> step
    assert step_m() == pytest.approx(0.1)  # both > 0: the speed still counts
    assert set_one("fixed_speed_mps", 0.0).successful
    assert step_m() == pytest.approx(0.3)
    assert set_one("fixed_speed_mps", 2.0).successful  # step -> speed: takes over at once
    assert step_m() == pytest.approx(0.2)
    assert set_one("fixed_step_m", 0.0).successful
    assert step_m() == pytest.approx(0.2)
    refused = set_one("fixed_speed_mps", 0.0)
    assert not refused.successful and "needs fixed_speed_mps or fixed_step_m > 0" in refused.reason
    assert step_m() == pytest.approx(0.2)
    precedence = [level for level, text in log.lines if "fixed_step_m is ignored" in text]
    assert precedence == ["info", "info"]  # once each time both became > 0


# ---- TF extrinsic ----------------------------------------------------------------------------------------------------
def _tf2_serving(rotation: Tuple[float, ...], translation: Tuple[float, ...]) -> Any:
    """Stand-in for tf2_ros (not installable here) whose buffer serves one transform with these values."""

    class Buffer:
        def lookup_transform(self, target: str, source: str, when: Any, timeout: Any = None) -> Any:
            from geometry_msgs.msg import TransformStamped

            tf = TransformStamped()
            r, t = tf.transform.rotation, tf.transform.translation
            r.x, r.y, r.z, r.w = rotation
            t.x, t.y, t.z = translation
            return tf

    class TransformListener:
        def __init__(self, buffer: Any, node: Any, spin_thread: bool = False) -> None:
            pass

    class TransformBroadcaster:
        def __init__(self, node: Any) -> None:
            pass

        def sendTransform(self, tf: Any) -> None:  # noqa: N802 - tf2_ros API name
            pass

    return SimpleNamespace(Buffer=Buffer, TransformListener=TransformListener,
                           TransformBroadcaster=TransformBroadcaster)


@pytest.mark.parametrize("rotation, translation, problem", [
    ((0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), "zero or non-finite norm"),
    ((0.0, 0.0, 0.0, 1.0), (math.nan, 0.0, 0.0), "translation .* is not finite"),
])
def test_an_unusable_tf_extrinsic_falls_back_to_the_parameter_with_a_warning(make_node, monkeypatch, rotation,
                                                                             translation, problem):
    import re

    import tartanvo_ros.node as node_module

    monkeypatch.setattr(node_module, "tf2_ros", _tf2_serving(rotation, translation))
    node = make_node()
    log = _capture_log(node)
    node._resolve_extrinsic("camera_optical_frame")
    np.testing.assert_array_equal(node._integrator.T_base_cam, node._config.T_base_cam)
    [(level, text)] = log.lines
    assert level == "warning" and re.search(f"unusable TF base_link <- camera_optical_frame .*{problem}", text)
    assert text.endswith("using the camera_to_base parameter")
