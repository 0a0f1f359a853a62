"""In-process ROS graph tests of tartanvo_node (real DDS on localhost, one domain per test, 62-75)."""
from __future__ import annotations

import itertools
import math
import time
from typing import Any, Dict, Iterator

import numpy as np
import pytest

from node_harness import (
    DT_NS,
    FX,
    H,
    T0_NS,
    W,
    Graph,
    camera_info_msg,
    compressed_image_msg,
    forward_frames,
    image_msg,
    random_checkpoint,
    wait_until,
)

rclpy = pytest.importorskip("rclpy")

_DOMAINS = itertools.cycle(range(62, 76))


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> str:
    return str(random_checkpoint(tmp_path_factory.mktemp("ckpt")))


@pytest.fixture(scope="module")
def frames():
    return forward_frames(6)


@pytest.fixture
def make_graph(checkpoint) -> Iterator[Any]:
    graphs = []

    def make(params: Dict[str, Any] = None, **kw: Any) -> Graph:
        base = {"checkpoint": checkpoint, "num_threads": 1, "diagnostics_period_s": 0.2}
        g = Graph(next(_DOMAINS), {**base, **(params or {})}, **kw)
        graphs.append(g)
        return g

    yield make
    errors = []
    for g in graphs:  # every graph is closed, even after one fails to close
        try:
            g.close()
        except Exception as exc:  # noqa: BLE001 - re-raised below
            errors.append(exc)
    if errors:
        raise errors[0]


def stamp_of(msg: Any) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def assert_finite_odometry(msg: Any) -> None:
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    values = [p.x, p.y, p.z, q.x, q.y, q.z, q.w, *msg.pose.covariance, *msg.twist.covariance]
    t = msg.twist.twist
    values += [t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z]
    assert all(math.isfinite(v) for v in values)
    for cov in (msg.pose.covariance, msg.twist.covariance):
        c = np.asarray(cov).reshape(6, 6)
        assert np.all(np.diag(c) > 0) and np.allclose(c, c.T)


def run_frames(g: Graph, frames, start: int = 0, received_before: int = 0, **kw: Any) -> None:
    for i, frame in enumerate(frames):
        g.send_and_wait(frame, T0_NS + (start + i) * DT_NS, received_before + i + 1, **kw)


def wait_odom(g: Graph, count: int, timeout_s: float = 5.0) -> list:
    wait_until(lambda: len(g.odom_copy()) >= count, timeout_s, f"{count} odometry messages")
    return g.odom_copy()


def test_one_odometry_per_frame_with_stamps_frames_and_covariance(make_graph, frames):
    g = make_graph()
    run_frames(g, frames)
    odom = wait_odom(g, len(frames) - 1)
    assert [stamp_of(m) for m in odom] == [T0_NS + i * DT_NS for i in range(1, len(frames))]
    assert all(m.header.frame_id == "odom" and m.child_frame_id == "base_link" for m in odom)
    for m in odom:
        assert_finite_odometry(m)
    traces = [np.trace(np.asarray(m.pose.covariance).reshape(6, 6)) for m in odom]
    assert traces == sorted(traces) and traces[-1] > traces[0]  # pose uncertainty grows


def test_camera_model_rebuilt_only_when_camera_info_changes(make_graph, frames):
    g = make_graph()
    run_frames(g, frames[:3])  # CameraInfo with every image, identical content
    assert g.counter("camera_model_builds") == 1
    g.info_pub.publish(camera_info_msg(T0_NS, fx=300.0))
    wait_until(lambda: g.counter("camera_model_builds") == 2, 5.0, "the changed CameraInfo")
    run_frames(g, frames[3:4], start=3, received_before=3, with_info=False)
    assert g.counter("camera_model_builds") == 2


def test_camera_infos_that_keep_changing_log_a_throttled_warning_not_a_line_each(make_graph):
    """Two cameras' CameraInfos on one topic: every change rebuilds the model (counted), but the log is throttled."""
    g = make_graph()
    lines = []

    class Recorder:
        def info(self, text: str) -> None:
            lines.append(("info", text))

        def warning(self, text: str) -> None:
            lines.append(("warning", text))

    g.node.get_logger = lambda: Recorder()
    for i in range(6):
        g.node._on_camera_info(camera_info_msg(T0_NS, fx=300.0 if i % 2 else 250.0))
    assert g.node._stats.snapshot(time.monotonic()).camera_model_builds == 6
    assert [level for level, _ in lines] == ["info", "warning"]
    assert "replaces the previous model and pairing restarts" in lines[1][1]


def test_changed_camera_info_restarts_pairing(make_graph, frames):
    """A rebuilt camera model restarts pairing: no odometry for the pair spanning the change, nor for a pair whose
    first frame was prepared under the old model while the change landed; the pairs after it are published."""
    g = make_graph()
    run_frames(g, frames[:3])
    g.info_pub.publish(camera_info_msg(T0_NS, fx=300.0))
    wait_until(lambda: g.counter("camera_model_builds") == 2, 5.0, "the changed CameraInfo")
    run_frames(g, frames[3:5], start=3, received_before=3, with_info=False)
    odom = wait_odom(g, 3)
    assert [stamp_of(m) for m in odom] == [T0_NS + i * DT_NS for i in (1, 2, 4)]  # not pair (2, 3)
    real_prepare = g.node._camera.prepare

    def prepare_then_change(image: Any) -> Any:
        out = real_prepare(image)  # under fx=300
        g.node._camera.prepare = real_prepare
        g.node._on_camera_info(camera_info_msg(T0_NS, fx=250.0))  # lands before the frame is admitted
        return out

    g.node._camera.prepare = prepare_then_change
    run_frames(g, frames[5:6], start=5, received_before=5, with_info=False)
    run_frames(g, frames[3:5], start=6, received_before=6, with_info=False)
    odom = wait_odom(g, 4)
    assert g.counter("camera_model_builds") == 3
    assert [stamp_of(m) for m in odom] == [T0_NS + i * DT_NS for i in (1, 2, 4, 7)]  # not pair (5, 6)


def test_latched_camera_info_published_once_before_the_node_starts(make_graph, frames):
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    g = make_graph(camera_info_qos=latched, before_node=lambda graph: graph.info_pub.publish(camera_info_msg()))
    wait_until(lambda: g.counter("camera_model_builds") == 1, 5.0, "the latched CameraInfo")
    run_frames(g, frames[:3], with_info=False)
    assert len(wait_odom(g, 2)) == 2 and g.counter("no_intrinsics") == 0


def test_volatile_best_effort_camera_info_publisher(make_graph, frames):
    from rclpy.qos import qos_profile_sensor_data

    g = make_graph(camera_info_qos=qos_profile_sensor_data)
    wait_until(lambda: g.info_pub.get_subscription_count() >= 1, 5.0, "camera_info subscription")
    run_frames(g, frames[:3])
    assert len(wait_odom(g, 2)) == 2 and g.counter("camera_model_builds") == 1


def test_intrinsics_from_parameters_and_waiting_without_any(make_graph, frames):
    g = make_graph({"fx": 250.0, "fy": 250.0, "cx": 160.0, "cy": 120.0})
    run_frames(g, frames[:3], with_info=False)
    assert len(wait_odom(g, 2)) == 2
    g2 = make_graph()
    run_frames(g2, frames[:3], with_info=False)
    assert g2.counter("no_intrinsics") == 3 and g2.odom_copy() == []


def test_first_camera_info_after_parameter_intrinsics_restarts_pairing(make_graph, frames):
    """Frames prepared with the fx/fy parameters are not paired with frames prepared under the first CameraInfo
    (even one with the same intrinsics: its model is another one)."""
    g = make_graph({"fx": FX, "fy": FX, "cx": W / 2.0, "cy": H / 2.0})
    run_frames(g, frames[:3], with_info=False)
    assert len(wait_odom(g, 2)) == 2
    g.info_pub.publish(camera_info_msg(T0_NS))
    wait_until(lambda: g.counter("camera_model_builds") == 1, 5.0, "the first CameraInfo")
    run_frames(g, frames[3:5], start=3, received_before=3, with_info=False)
    odom = wait_odom(g, 3)
    assert [stamp_of(m) for m in odom] == [T0_NS + i * DT_NS for i in (1, 2, 4)]  # not pair (2, 3)


def test_parameter_changes_are_validated(make_graph):
    from rclpy.parameter import Parameter

    g = make_graph()
    results = g.node.set_parameters(
        [
            Parameter("max_gap_s", value=-1.0),
            Parameter("checkpoint", value="/other.pt"),
            Parameter("fixed_speed_mps", value="fast"),
            Parameter("max_gap_s", value=2.5),
        ]
    )
    assert [r.successful for r in results] == [False, False, False, True]
    assert all(r.reason for r in results[:3])
    assert g.node._session.config.max_gap_ns == 2_500_000_000
    g2 = make_graph({"scale_source": "fixed", "fixed_step_m": 0.2})
    bad = g2.node.set_parameters([Parameter("fixed_step_m", value=0.0)])[0]  # would leave fixed without a value
    assert not bad.successful and "needs fixed_speed_mps or fixed_step_m > 0" in bad.reason
    assert g2.node._scale.fixed_step_m == 0.2


def test_builtin_parameters_are_not_rejected_as_unknown(make_graph):
    from rclpy.parameter import Parameter

    g = make_graph()
    results = g.node.set_parameters([Parameter("use_sim_time", value=True), Parameter("use_sim_time", value=False)])
    assert [r.successful for r in results] == [True, True], [r.reason for r in results]
    assert g.node.get_parameter("use_sim_time").value is False
    mixed = g.node.set_parameters_atomically([Parameter("use_sim_time", value=True), Parameter("odom_frame", value="/odom")])
    assert not mixed.successful and "odom_frame" in mixed.reason  # the node's own parameters are still checked


@pytest.mark.parametrize(
    "params, fragment",
    [({"device": "tpu"}, "device"), ({"matcher": "pwc"}, "matcher"), ({"num_threads": -1}, "num_threads"),
     ({"camera_to_base": [1.0, 2.0]}, "camera_to_base"), ({"checkpoint": "/nonexistent/model.pt"}, "/nonexistent/model.pt"),
     ({"precision": "bf16"}, "DIS matcher has none"), ({"precision": "fp16"}, "precision")],
)
def test_invalid_startup_parameters_raise_a_startup_error(checkpoint, params, fragment):
    from rclpy.parameter import Parameter

    from tartanvo_ros.node import StartupError, TartanVONode

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=next(_DOMAINS))
    try:
        overrides = [Parameter(k, value=v) for k, v in {"checkpoint": checkpoint, **params}.items()]
        with pytest.raises(StartupError, match=fragment):
            TartanVONode(context=ctx, parameter_overrides=overrides)
    finally:
        ctx.try_shutdown()


def test_reset_service_restarts_at_identity(make_graph, frames):
    from std_srvs.srv import Trigger

    g = make_graph()
    run_frames(g, frames[:4])
    before = wait_odom(g, 3)[-1]
    assert np.linalg.norm([before.pose.pose.position.x, before.pose.pose.position.y, before.pose.pose.position.z]) > 1.5
    client = g.io.create_client(Trigger, "/tartanvo_node/reset")
    assert client.wait_for_service(timeout_sec=5.0)
    future = client.call_async(Trigger.Request())
    wait_until(future.done, 5.0, "the reset response")
    assert future.result().success
    run_frames(g, frames[4:6], start=4, received_before=4)
    after = wait_odom(g, 4)[-1]
    p = after.pose.pose.position
    assert np.linalg.norm([p.x, p.y, p.z]) == pytest.approx(1.0, abs=1e-6)  # one unit step from identity
    one_step = np.asarray(after.pose.covariance).reshape(6, 6)
    assert np.trace(one_step) < np.trace(np.asarray(before.pose.covariance).reshape(6, 6))
    assert g.counter("resets") == 1


def test_diagnostics_content(make_graph, frames, checkpoint):
    g = make_graph()
    run_frames(g, frames[:3])
    wait_until(lambda: any(_kv(d).get("odometry_published") == "2" for d in g.diags), 5.0, "diagnostics after 3 frames")
    last = [d for d in g.diags if _kv(d).get("odometry_published") == "2"][-1]
    kv = _kv(last)
    assert kv["model_checkpoint"] == checkpoint and kv["model_matcher"] == "dis"
    assert kv["model_trained_on"] == "random init (test)" and kv["model_device"] == "cpu"
    assert kv["model_inference_backend"] == g.node._session.inference_backend in ("onnxruntime", "torch")
    assert kv["frames_received"] == "3" and kv["frames_processed"] == "3" and kv["dropped_total"] == "0"
    assert float(kv["input_rate_hz"]) > 0 and float(kv["output_rate_hz"]) > 0 and float(kv["inference_ms_mean"]) > 0
    assert last.status[0].name == "tartanvo_node: visual odometry"


def _kv(diag: Any) -> Dict[str, str]:
    return {v.key: v.value for s in diag.status for v in s.values}


def test_flood_at_100_hz_drops_stale_frames_and_processes_the_newest(make_graph, frames):
    g = make_graph({"qos_reliability": "reliable", "qos_depth": 100})  # DDS keeps all: drops are the node's own
    wait_until(lambda: g.info_pub.get_subscription_count() >= 1, 5.0, "camera_info subscription")
    g.info_pub.publish(camera_info_msg())
    wait_until(lambda: g.counter("camera_model_builds") == 1, 5.0, "CameraInfo")
    n = 100
    max_pending = 0
    for i in range(n):
        g.send(frames[i % len(frames)], T0_NS + i * 10_000_000, with_info=False)
        max_pending = max(max_pending, g.node._slot.pending)
        time.sleep(0.01)
    wait_until(lambda: g.counter("received") == n, 10.0, "all flood images")
    g.settle()
    stale, processed = g.counter("stale"), g.counter("processed")
    assert max_pending <= 1
    assert stale > 0 and processed + stale == n  # each image either processed or replaced by a newer one
    odom = wait_odom(g, processed - 1)
    assert len(odom) == processed - 1
    assert stamp_of(odom[-1]) == T0_NS + (n - 1) * 10_000_000  # the newest frame was processed
    assert all(stamp_of(a) < stamp_of(b) for a, b in zip(odom, odom[1:]))


# ---- bad input ------------------------------------------------------------------------------------------------------
def test_unsupported_encoding_and_broken_image_are_dropped_and_the_stream_continues(make_graph, frames):
    g = make_graph()
    run_frames(g, frames[:2])
    g.info_pub.publish(camera_info_msg())
    msg = image_msg(frames[2], T0_NS + 2 * DT_NS)
    msg.encoding = "32FC1"
    g.image_pub.publish(msg)
    wait_until(lambda: g.counter("unsupported_encoding") == 1, 5.0, "the unsupported-encoding drop")
    truncated = image_msg(frames[2], T0_NS + 2 * DT_NS + 1)
    truncated.data = bytes(truncated.data[: len(truncated.data) // 2])
    g.image_pub.publish(truncated)
    wait_until(lambda: g.counter("bad_image") == 1, 5.0, "the truncated-image drop")
    run_frames(g, frames[3:4], start=3, received_before=4)
    odom = wait_odom(g, 2)
    assert [stamp_of(m) for m in odom] == [T0_NS + DT_NS, T0_NS + 3 * DT_NS]


@pytest.mark.parametrize("codec", ["png", "jpeg"])
def test_compressed_transport_gives_odometry_and_drops_undecodable_frames(make_graph, frames, codec):
    """image_transport:=compressed: CompressedImage on <image>/compressed; a corrupt frame (bad_image) and a
    compressedDepth frame (unsupported_encoding) are dropped and the stream continues."""
    from sensor_msgs.msg import CompressedImage

    g = make_graph({"image_transport": "compressed"})
    assert g.node._image_sub.topic_name == "/image/compressed" and g.node._image_sub.msg_type is CompressedImage
    run_frames(g, frames[:2], codec=codec)
    corrupt = compressed_image_msg(frames[2], T0_NS + 2 * DT_NS, codec)
    corrupt.data = bytes(16) + bytes(corrupt.data[16:])  # signature overwritten: no codec reads it
    g.image_pub.publish(corrupt)
    wait_until(lambda: g.counter("bad_image") == 1, 5.0, "the corrupt-frame drop")
    depth = compressed_image_msg(frames[2], T0_NS + 2 * DT_NS + 1, "png")
    depth.format = "16UC1; compressedDepth png"
    g.image_pub.publish(depth)
    wait_until(lambda: g.counter("unsupported_encoding") == 1, 5.0, "the compressedDepth drop")
    run_frames(g, frames[3:5], start=3, received_before=4, codec=codec)
    odom = wait_odom(g, 3)
    assert [stamp_of(m) for m in odom] == [T0_NS + i * DT_NS for i in (1, 3, 4)]
    for m in odom:
        assert_finite_odometry(m)


@pytest.mark.parametrize(
    "args, namespace, topic, rectified",
    [(["-r", "image:=/cam/infra1/image_rect_raw"], None, "/cam/infra1/image_rect_raw/compressed", True),
     ([], "robot", "/robot/image/compressed", False)],
)
def test_compressed_transport_subscribes_the_resolved_image_topic(checkpoint, args, namespace, topic, rectified):
    """The base name ``image`` is remapped/namespaced first, then ``/compressed`` is appended (image_transport's
    rule); rectified_input auto judges the compressed topic by its base."""
    from rclpy.parameter import Parameter

    from tartanvo_ros.node import TartanVONode

    ctx = rclpy.Context()
    rclpy.init(args=["--ros-args", *args], context=ctx, domain_id=next(_DOMAINS))
    try:
        overrides = [Parameter("checkpoint", value=checkpoint), Parameter("num_threads", value=1),
                     Parameter("image_transport", value="compressed")]
        node = TartanVONode(context=ctx, parameter_overrides=overrides, **({"namespace": namespace} if namespace else {}))
        assert node._image_sub.topic_name == topic
        assert node._camera.already_rectified is rectified
        assert node._info_sub.topic_name == ("/robot/camera_info" if namespace else "/camera_info")
        node.destroy_node()
    finally:
        ctx.try_shutdown()


def test_image_and_camera_info_size_mismatch(make_graph, frames):
    g = make_graph()
    small = np.ascontiguousarray(frames[0][:120, :160])
    run_frames(g, [small, small])
    assert g.counter("size_mismatch") == 2 and g.odom_copy() == []


@pytest.mark.parametrize("field, value", [("k", [0.0] * 9), ("k", [float("nan")] + [0.0] * 8), ("p", [float("inf")] * 12)])
def test_invalid_camera_info_is_rejected(make_graph, frames, field, value):
    g = make_graph()
    bad = camera_info_msg()
    setattr(bad, field, value)
    g.info_pub.publish(bad)
    wait_until(lambda: g.counter("bad_camera_info") >= 1, 5.0, "the CameraInfo rejection")
    run_frames(g, frames[:2], with_info=False)
    assert g.counter("no_intrinsics") == 2 and g.odom_copy() == []
    run_frames(g, frames[2:4], start=2, received_before=2)  # valid CameraInfo from now on
    assert len(wait_odom(g, 1)) == 1


def test_repeated_and_backwards_stamps_do_not_corrupt_the_trajectory(make_graph, frames):
    g = make_graph()
    run_frames(g, frames[:2])
    g.send_and_wait(frames[2], T0_NS + DT_NS, 3)  # repeated
    g.send_and_wait(frames[2], T0_NS, 4)  # backwards
    assert g.counter("bad_stamp") == 2
    g.send_and_wait(frames[2], T0_NS + 2 * DT_NS, 5)
    odom = wait_odom(g, 2)
    assert [stamp_of(m) for m in odom] == [T0_NS + DT_NS, T0_NS + 2 * DT_NS]
    for m in odom:
        assert_finite_odometry(m)


def test_long_gap_restarts_pairing(make_graph, frames):
    g = make_graph({"max_gap_s": 0.5})
    run_frames(g, frames[:2])
    g.send_and_wait(frames[2], T0_NS + 20 * DT_NS, 3)  # 1.9 s later
    g.send_and_wait(frames[3], T0_NS + 21 * DT_NS, 4)
    odom = wait_odom(g, 2)
    assert g.counter("gap_restarts") == 1
    assert [stamp_of(m) for m in odom] == [T0_NS + DT_NS, T0_NS + 21 * DT_NS]


def test_time_jumping_back_by_more_than_max_gap_restarts_pairing(make_graph, frames):
    """A looped bag or a restarted clock: the frames after the jump are paired again (not dropped as bad_stamp)."""
    g = make_graph({"max_gap_s": 0.5})
    run_frames(g, frames[:2])
    g.send_and_wait(frames[2], T0_NS - 9 * DT_NS, 3)  # 1 s back (0.9 s before the first frame)
    g.send_and_wait(frames[3], T0_NS - 8 * DT_NS, 4)
    odom = wait_odom(g, 2)
    assert g.counter("gap_restarts") == 1 and g.counter("bad_stamp") == 0
    assert [stamp_of(m) for m in odom] == [T0_NS + DT_NS, T0_NS - 8 * DT_NS]
    for m in odom:
        assert_finite_odometry(m)


def _raise_on_first_call(exc: BaseException, then: Any) -> Any:
    """A stand-in that raises ``exc`` on its first call and returns ``then(*args)`` on every later one."""
    calls = {"n": 0}

    def stand_in(*args: Any) -> Any:
        calls["n"] += 1
        if calls["n"] == 1:
            raise exc
        return then(*args)

    return stand_in


def test_model_failure_and_non_finite_output_publish_nothing(make_graph, frames):
    g = make_graph()
    run_frames(g, frames[:2])
    session = g.node._session
    original = session.network_pose
    session.network_pose = _raise_on_first_call(RuntimeError("simulated CUDA out of memory"),
                                                lambda *args: np.full_like(original(*args), np.nan))
    run_frames(g, frames[2:5], start=2, received_before=2)
    assert g.counter("model_failure") == 2  # the exception, then the NaN pose (the frame after the restart pairs nothing)
    session.network_pose = original
    run_frames(g, frames[5:6], start=5, received_before=5)
    odom = wait_odom(g, 2)
    assert [stamp_of(m) for m in odom] == [T0_NS + DT_NS, T0_NS + 5 * DT_NS]
    for m in odom:
        assert_finite_odometry(m)


def test_a_failure_while_publishing_leaves_the_trajectory_and_counts_once(make_graph, frames, monkeypatch):
    """A step that fails after it was integrated (here: the covariance model raises) is rolled back: the next
    published pose is one step from the last published one; the frame counts as one drop, not also as processed."""
    import tartanvo_ros.node as node_module

    g = make_graph({"scale_source": "fixed", "fixed_step_m": 0.1})
    run_frames(g, frames[:3])
    monkeypatch.setattr(node_module, "inflation", _raise_on_first_call(OverflowError("simulated"), node_module.inflation))
    run_frames(g, frames[3:5], start=3, received_before=3)
    odom = wait_odom(g, 3)
    assert [stamp_of(m) for m in odom] == [T0_NS + i * DT_NS for i in (1, 2, 4)]
    positions = [np.array([m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z]) for m in odom]
    assert np.linalg.norm(positions[0]) == pytest.approx(0.1)
    for a, b in zip(positions, positions[1:]):
        assert np.linalg.norm(b - a) == pytest.approx(0.1)  # the failed step is not in the chain
    snap = g.node._stats.snapshot(time.monotonic())
    assert snap.drops["internal_error"] == 1 and snap.processed + sum(snap.drops.values()) == snap.received == 5


def test_scale_topic_bad_and_missing_values(make_graph, frames):
    from std_msgs.msg import Float32

    g = make_graph({"scale_source": "topic", "scale_timeout_s": 30.0})
    wait_until(lambda: g.scale_pub.get_subscription_count() >= 1, 5.0, "scale subscription")
    run_frames(g, frames[:2])
    assert g.counter("no_scale") == 1 and g.odom_copy() == []
    g.scale_pub.publish(Float32(data=float("nan")))
    wait_until(lambda: g.counter("bad_scale") == 1, 5.0, "the bad scale")
    g.scale_pub.publish(Float32(data=0.25))
    wait_until(lambda: g.node._scale._topic is not None, 5.0, "the good scale")
    run_frames(g, frames[2:3], start=2, received_before=2)
    odom = wait_odom(g, 1)
    p = odom[0].pose.pose.position
    assert np.linalg.norm([p.x, p.y, p.z]) == pytest.approx(0.25, abs=1e-6)


# ---- frame conventions of the node (stubbed network output) --------------------------------------------------------------
def _stub_motion(T_prev_curr: np.ndarray) -> Any:
    from tartanvo_ros.pipeline import MotionEstimate

    return MotionEstimate(T_prev_curr, 0.2, 10.0, 0.5, 0.1, 1.0)


@pytest.mark.parametrize("motion", ["forward", "yaw_left"])
def test_optical_motion_maps_to_rep103_base_link(make_graph, frames, motion):
    from tartanvo_ros.geometry import make_transform, matrix_from_rotvec

    g = make_graph({"scale_source": "fixed", "fixed_step_m": 0.5})
    if motion == "forward":
        T = make_transform(np.eye(3), [0.0, 0.0, 1.0])  # optical +z, unit length
    else:
        T = make_transform(matrix_from_rotvec([0.0, -0.1, 0.0]), [0.0, 0.0, 1.0])  # about optical -y = base +z
    g.node._session.estimate = lambda pair: _stub_motion(T)  # the real matching stage, a known motion
    run_frames(g, frames[:3])
    odom = wait_odom(g, 2)
    last = odom[-1]
    q, tw = last.pose.pose.orientation, last.twist.twist
    yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
    if motion == "forward":
        assert last.pose.pose.position.x == pytest.approx(1.0) and abs(last.pose.pose.position.y) < 1e-9
        assert tw.linear.x == pytest.approx(5.0) and abs(yaw) < 1e-9  # 0.5 m per 0.1 s
    else:
        assert yaw == pytest.approx(0.2) and tw.angular.z == pytest.approx(1.0)
        assert last.pose.pose.position.y > 0  # the second step goes forward along the yawed (left) heading


@pytest.mark.parametrize("name", ["tartanvo.yaml", "euroc.yaml", "realsense_d435i.yaml"])
def test_shipped_params_files_load_into_the_node(checkpoint, name):
    """The rcl YAML parser and the declared parameter types accept each shipped file (with --params-file)."""
    from pathlib import Path

    from rclpy.parameter import Parameter

    from tartanvo_ros.node import TartanVONode

    path = Path(__file__).resolve().parent.parent / "config" / name
    ctx = rclpy.Context()
    rclpy.init(args=["--ros-args", "--params-file", str(path)], context=ctx, domain_id=next(_DOMAINS))
    try:
        node = TartanVONode(context=ctx, parameter_overrides=[Parameter("checkpoint", value=checkpoint)])
        loaded = node.get_parameter("max_gap_s").value
        expected = {"tartanvo.yaml": 1.0, "euroc.yaml": 0.5, "realsense_d435i.yaml": 0.3}[name]
        assert loaded == expected
        node.destroy_node()
    finally:
        ctx.try_shutdown()


@pytest.mark.parametrize("kind", ["odometry", "twist"])
def test_scale_from_wheel_odometry_speed_times_dt(make_graph, frames, kind):
    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry

    from msg_adapters import ns_to_time
    from builtin_interfaces.msg import Time

    g = make_graph({"scale_source": "odometry", "scale_odometry_type": kind, "scale_timeout_s": 0.2, "max_gap_s": 5.0})
    msg_type = Odometry if kind == "odometry" else TwistStamped
    pub = g.io.create_publisher(msg_type, "/speed", 10)
    wait_until(lambda: pub.get_subscription_count() >= 1, 5.0, "the speed subscription")
    run_frames(g, frames[:1])
    speed = msg_type()
    speed.header.stamp = ns_to_time(T0_NS + DT_NS, Time)
    twist = speed.twist.twist if kind == "odometry" else speed.twist
    twist.linear.x = 2.0  # m/s
    pub.publish(speed)
    wait_until(lambda: len(g.node._scale._speeds) == 1, 5.0, "the speed message")
    run_frames(g, frames[1:2], start=1, received_before=1)
    p = wait_odom(g, 1)[0].pose.pose.position
    assert np.linalg.norm([p.x, p.y, p.z]) == pytest.approx(0.2, abs=1e-6)  # 2 m/s * 0.1 s
    run_frames(g, frames[2:3], start=20, received_before=2)  # 1.9 s later: speed stamp too old
    assert g.counter("no_scale") == 1


class _FakeTf2:
    """Stand-in for tf2_ros (not installable here): records broadcasts, serves one camera transform."""

    sent: list = []
    camera_frame = "camera_optical_frame"

    class Buffer:
        def lookup_transform(self, target: str, source: str, when: Any, timeout: Any = None) -> Any:
            from geometry_msgs.msg import TransformStamped

            from msg_adapters.rotations import quat_xyzw_from_matrix
            from tartanvo_ros.geometry import R_BASE_OPTICAL, matrix_from_rotvec

            if (target, source) != ("base_link", _FakeTf2.camera_frame):
                raise LookupError(f"no transform {target} <- {source}")
            tf = TransformStamped()
            q = quat_xyzw_from_matrix(matrix_from_rotvec([0, 0, math.pi / 2]) @ R_BASE_OPTICAL)  # camera looks left
            tf.transform.rotation.x, tf.transform.rotation.y, tf.transform.rotation.z, tf.transform.rotation.w = q
            return tf

    listeners: list = []

    class TransformListener:
        def __init__(self, buffer: Any, node: Any, spin_thread: bool = False) -> None:
            self.buffer, self.spin_thread, self.unregistered = buffer, spin_thread, False
            _FakeTf2.listeners.append(self)

        def unregister(self) -> None:
            self.unregistered = True

    class TransformBroadcaster:
        def __init__(self, node: Any) -> None:
            pass

        def sendTransform(self, tf: Any) -> None:  # noqa: N802 - tf2_ros API name
            _FakeTf2.sent.append(tf)


@pytest.mark.parametrize("camera_frame", ["camera_optical_frame", "unknown_frame"])
def test_tf_extrinsic_lookup_and_broadcast_when_tf2_ros_is_importable(make_graph, frames, monkeypatch, camera_frame):
    import tartanvo_ros.node as node_module
    from tartanvo_ros.geometry import make_transform

    monkeypatch.setattr(node_module, "tf2_ros", _FakeTf2)
    monkeypatch.setattr(_FakeTf2, "sent", [])
    monkeypatch.setattr(_FakeTf2, "camera_frame", camera_frame)
    g = make_graph()
    forward = make_transform(np.eye(3), [0.0, 0.0, 1.0])
    g.node._session.estimate = lambda pair: _stub_motion(forward)
    run_frames(g, frames[:2])
    p = wait_odom(g, 1)[0].pose.pose.position
    if camera_frame == "camera_optical_frame":  # extrinsic from TF: the camera looks along base +y
        assert p.y == pytest.approx(1.0) and abs(p.x) < 1e-9
    else:  # lookup failed: camera_to_base parameter (looks along base +x)
        assert p.x == pytest.approx(1.0) and abs(p.y) < 1e-9
    assert len(_FakeTf2.sent) == 1
    tf = _FakeTf2.sent[0]
    assert (tf.header.frame_id, tf.child_frame_id) == ("odom", "base_link")
    assert (tf.transform.translation.x, tf.transform.translation.y) == pytest.approx((p.x, p.y))


def test_tf_listener_leaves_spinning_to_the_executor_and_is_unregistered(checkpoint, monkeypatch):
    from rclpy.parameter import Parameter

    import tartanvo_ros.node as node_module

    monkeypatch.setattr(node_module, "tf2_ros", _FakeTf2)
    monkeypatch.setattr(_FakeTf2, "listeners", [])
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=next(_DOMAINS))
    try:
        overrides = [Parameter("checkpoint", value=checkpoint), Parameter("num_threads", value=1)]
        node = node_module.TartanVONode(context=ctx, parameter_overrides=overrides)
        [listener] = _FakeTf2.listeners
        assert listener.spin_thread is False and not listener.unregistered  # no executor of its own
        node.destroy_node()
        assert listener.unregistered
    finally:
        ctx.try_shutdown()


def test_path_is_published_and_bounded(make_graph, frames):
    from nav_msgs.msg import Path

    g = make_graph({"publish_path": True, "path_max_length": 2})
    paths: list = []
    g.io.create_subscription(Path, "/tartanvo/path", paths.append, 10)
    wait_until(lambda: g.node._path_pub.get_subscription_count() >= 1, 5.0, "the path subscription")
    run_frames(g, frames[:4])
    wait_until(lambda: len(paths) >= 3, 5.0, "3 paths")
    assert [len(p.poses) for p in paths[:3]] == [1, 2, 2]
    assert all(p.header.frame_id == "odom" for p in paths)
    assert stamp_of(paths[2].poses[-1]) == T0_NS + 3 * DT_NS


def test_mono8_frames_give_the_odometry_of_their_bgr8_replicas(make_graph, frames):
    """A gray camera's mono8 images go through the node one-channel; the result is that of the same pixels as bgr8."""
    gray = [np.ascontiguousarray(f[:, :, 0]) for f in frames[:4]]
    gray_bgr = [np.repeat(g[:, :, None], 3, axis=2) for g in gray]
    poses = []
    for images, encoding in ((gray, "mono8"), (gray_bgr, "bgr8")):
        g = make_graph()
        run_frames(g, images, encoding=encoding)
        odom = wait_odom(g, 3)
        poses.append([(m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z,
                       m.pose.pose.orientation.x, m.pose.pose.orientation.y, m.pose.pose.orientation.z,
                       m.pose.pose.orientation.w) for m in odom])
    assert poses[0] == poses[1]


def test_next_frame_is_matched_while_the_motion_stage_runs(make_graph, frames):
    """The matching thread computes frame 2's flow while the motion thread still works on pair (0, 1)."""
    import threading

    g = make_graph()
    session = g.node._session
    flows: list = []
    real_flow, real_estimate = session.flow, session.estimate
    overlapped: list = []

    def flow(pending: Any) -> Any:
        out = real_flow(pending)
        flows.append(pending.stamp_ns)
        return out

    def estimate(pair: Any) -> Any:
        if pair.stamp_ns == T0_NS + DT_NS:  # hold the first pair until the next frame has been matched
            deadline = time.monotonic() + 10.0
            while len(flows) < 2 and time.monotonic() < deadline:
                time.sleep(0.005)
            overlapped.append(len(flows) >= 2 and threading.current_thread().name == "tartanvo_motion")
        return real_estimate(pair)

    session.flow, session.estimate = flow, estimate
    g.send_and_wait(frames[0], T0_NS, 1)
    g.send(frames[1], T0_NS + DT_NS)
    wait_until(lambda: len(flows) >= 1, 5.0, "the first pair's flow")
    g.send(frames[2], T0_NS + 2 * DT_NS)
    odom = wait_odom(g, 2, timeout_s=15.0)
    assert overlapped == [True]
    assert [stamp_of(m) for m in odom] == [T0_NS + DT_NS, T0_NS + 2 * DT_NS]  # in order


def test_reset_discards_the_pair_in_flight(make_graph, frames):
    """A reset while a pair is in the motion stage: that pair is not published; the next pair starts at identity."""
    import threading

    from std_srvs.srv import Trigger

    g = make_graph()
    session = g.node._session
    real_estimate = session.estimate
    entered, release = threading.Event(), threading.Event()

    def held(pair: Any) -> Any:
        entered.set()
        release.wait(10.0)
        return real_estimate(pair)

    session.estimate = held
    g.send_and_wait(frames[0], T0_NS, 1)
    g.send(frames[1], T0_NS + DT_NS)
    wait_until(entered.is_set, 5.0, "the pair to reach the motion stage")
    g.node._on_reset(Trigger.Request(), Trigger.Response())
    release.set()
    g.settle()
    assert g.odom_copy() == [] and g.counter("processed") == 2
    session.estimate = lambda pair: _stub_motion(np.eye(4))
    run_frames(g, frames[2:4], start=2, received_before=2)
    odom = wait_odom(g, 1)
    assert [stamp_of(m) for m in odom] == [T0_NS + 3 * DT_NS]  # pair (2, 3): frame 2 started a new pair
    p = odom[0].pose.pose.position
    assert (p.x, p.y, p.z) == (0.0, 0.0, 0.0)


def test_shutdown_with_a_pair_in_flight_is_quiet(make_graph, frames):
    """The context shut down (as rclpy's SIGINT handler does) while a pair is in the motion stage: nothing is
    published and nothing is counted as a drop."""
    import threading

    g = make_graph()
    real_estimate = g.node._session.estimate
    entered, release = threading.Event(), threading.Event()

    def held(pair: Any) -> Any:
        entered.set()
        release.wait(10.0)
        return real_estimate(pair)

    g.node._session.estimate = held
    warnings: list = []
    real_log = g.node._log_throttled
    g.node._log_throttled = lambda key, text: (warnings.append(text), real_log(key, text))
    g.send_and_wait(frames[0], T0_NS, 1)
    g.send(frames[1], T0_NS + DT_NS)
    wait_until(entered.is_set, 5.0, "the pair to reach the motion stage")
    g.ctx.shutdown()
    release.set()
    g.node._running = False  # as destroy_node: the workers end once the pair in flight is finished
    g.node._slot.close()
    g.node._motion_worker.join(10.0)
    assert not g.node._motion_worker.is_alive()
    assert g.counter("processed") == 2 and g.counter("published") == 0
    assert g.counter("internal_error") == 0 and warnings == []


def test_one_frame_at_a_time_when_overlap_stages_is_off(make_graph, frames):
    import threading

    g = make_graph({"overlap_stages": False})
    threads: list = []
    real_estimate = g.node._session.estimate

    def estimate(pair: Any) -> Any:
        threads.append(threading.current_thread().name)
        return real_estimate(pair)

    g.node._session.estimate = estimate
    run_frames(g, frames[:3])
    odom = wait_odom(g, 2)
    assert threads == ["tartanvo_matching"] * 2
    assert [stamp_of(m) for m in odom] == [T0_NS + DT_NS, T0_NS + 2 * DT_NS]
