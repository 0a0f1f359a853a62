"""Unit tests of the node's pure helpers: parameters, covariance, frame slot, diagnostics, scale, camera state,
image transports."""
from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from node_harness import camera_info_msg, compressed_image_msg, forward_frames
from tartanvo_ros.geometry import R_BASE_OPTICAL, matrix_from_rotvec
from tartanvo_ros.node_camera import CameraState, FrameRejected
from tartanvo_ros.node_covariance import (
    K_MAX,
    CovarianceParams,
    inflation,
    propagate_pose_covariance,
    step_covariance,
    twist_covariance,
)
from tartanvo_ros.node_diagnostics import DROP_REASONS, OK, WARN, NodeStats, key_values
from tartanvo_ros.node_params import PARAMS, SPECS, ConfigError, check_value, config_from_values, transform_from_camera_to_base
from tartanvo_ros.node_queue import LatestSlot
from tartanvo_ros.node_scale import ScaleSource, ScaleUnavailable
from tartanvo_ros.node_transport import compressed_topic, image_decoder

GOOD = dict(texture_fraction=0.5, flow_median_px=10.0, epipolar_residual_px=0.0, translation_norm_raw=0.2)


# ---- parameters ---------------------------------------------------------------------------------------------
def test_defaults_are_valid_and_default_extrinsic_is_the_optical_relation():
    config = config_from_values({})
    np.testing.assert_allclose(config.T_base_cam[:3, :3], R_BASE_OPTICAL, atol=1e-12)
    np.testing.assert_allclose(config.T_base_cam[:3, 3], 0.0)
    assert config.matcher is None and config.intrinsics_px is None and config.max_gap_ns == 1_000_000_000
    for spec in PARAMS:
        assert check_value(spec, spec.default) is None, spec.name
        assert spec.description


@pytest.mark.parametrize(
    "values, fragment",
    [
        ({"matcher": "pwc"}, "matcher"),
        ({"qos_reliability": "fast"}, "qos_reliability"),
        ({"image_transport": "theora"}, "image_transport"),
        ({"image_transport": "image_raw/compressed"}, "image_transport"),
        ({"device": "gpu"}, "device"),
        ({"inference_backend": "tensorrt"}, "inference_backend"),
        ({"num_threads": -1}, "num_threads"),
        ({"max_gap_s": float("nan")}, "max_gap_s"),
        ({"max_gap_s": -1.0}, "max_gap_s"),
        ({"fx": 300.0}, "fx and fy"),
        ({"fx": 1e-4, "fy": 1e-4}, "at least 0.001 px"),
        ({"scale_source": "fixed"}, "needs fixed_speed_mps or fixed_step_m > 0"),
        ({"camera_to_base": [0.0, 0.0, 1.0]}, "6 values"),
        ({"camera_to_base": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]}, "zero norm"),
        ({"camera_to_base": [0.0, float("inf"), 0.0, 0.0, 0.0, 0.0]}, "finite"),
        ({"odom_frame": "base_link"}, "must differ"),
        ({"base_frame": "/base_link"}, "leading"),
        ({"publish_path": 1}, "bool"),
        ({"not_a_param": 1}, "unknown"),
    ],
)
def test_bad_values_are_rejected_with_a_reason(values, fragment):
    with pytest.raises(ConfigError, match=fragment):
        config_from_values(values)


def test_fixed_scale_with_one_or_both_values_is_accepted():
    assert config_from_values({"scale_source": "fixed", "fixed_step_m": 0.1}).fixed_step_m == 0.1
    both = config_from_values({"scale_source": "fixed", "fixed_speed_mps": 1.0, "fixed_step_m": 0.1})
    assert (both.fixed_speed_mps, both.fixed_step_m) == (1.0, 0.1)


def test_camera_to_base_rpy_and_quaternion_agree():
    rpy = transform_from_camera_to_base([0.1, 0.2, 0.3, -math.pi / 2, 0.0, -math.pi / 2])
    q = np.array([-0.5, 0.5, -0.5, 0.5])  # the usual optical -> body quaternion
    quat = transform_from_camera_to_base([0.1, 0.2, 0.3, *q])
    np.testing.assert_allclose(rpy, quat, atol=1e-12)
    yaw = transform_from_camera_to_base([0, 0, 0, 0, 0, 0.3])
    np.testing.assert_allclose(yaw[:3, :3], matrix_from_rotvec([0, 0, 0.3]), atol=1e-12)


def test_image_transport_defaults_to_raw_and_accepts_compressed():
    assert SPECS["image_transport"].default == "raw" and config_from_values({}).image_transport == "raw"
    assert SPECS["image_transport"].choices == ("raw", "compressed")
    assert config_from_values({"image_transport": "compressed"}).image_transport == "compressed"


def test_read_only_marks_restart_parameters():
    assert SPECS["checkpoint"].read_only and SPECS["device"].read_only and SPECS["scale_source"].read_only
    assert SPECS["image_transport"].read_only
    assert not SPECS["max_gap_s"].read_only and not SPECS["fixed_speed_mps"].read_only


# ---- covariance ---------------------------------------------------------------------------------------------
def test_inflation_is_one_for_a_good_frame_and_grows_with_each_cue():
    assert inflation(**GOOD) == 1.0
    for cue, bad in (("texture_fraction", 0.01), ("flow_median_px", 300.0), ("epipolar_residual_px", 3.0), ("translation_norm_raw", 1e-4)):
        worse = inflation(**{**GOOD, cue: bad})
        assert worse > 2.0, cue
        assert inflation(**{**GOOD, cue: bad * (0.5 if cue in ("texture_fraction", "translation_norm_raw") else 2)}) > worse, cue
    assert inflation(0.0, 1e9, 1e9, 0.0) == K_MAX
    assert inflation(float("nan"), 1.0, 1.0, 1.0) == K_MAX
    assert inflation(**{**GOOD, "epipolar_residual_px": 1e300}) == K_MAX  # huge but finite: no OverflowError
    assert inflation(**{**GOOD, "flow_median_px": 1e300}) == K_MAX


def test_step_and_twist_covariance_follow_the_formula():
    params = CovarianceParams(translation_rel=0.1, translation_floor_m=0.01, rotation_rad=0.002)
    cov = step_covariance(params, step_m=0.5, k=2.0)
    np.testing.assert_allclose(np.diag(cov), [(2 * (0.05 + 0.01)) ** 2] * 3 + [(2 * 0.002) ** 2] * 3)
    np.testing.assert_allclose(twist_covariance(cov, 0.1), cov * 100.0)
    with pytest.raises(ValueError):
        twist_covariance(cov, 0.0)


def test_pose_covariance_rotates_step_noise_into_odom():
    step = np.diag([4.0, 1.0, 1.0, 0.1, 0.1, 0.1])
    yawed = matrix_from_rotvec([0, 0, math.pi / 2])  # body x is odom y
    p = propagate_pose_covariance(np.zeros((6, 6)), yawed, np.zeros(3), step)
    np.testing.assert_allclose(np.diag(p)[:3], [1.0, 4.0, 1.0], atol=1e-12)
    p2 = propagate_pose_covariance(p, np.eye(3), np.zeros(3), step)
    np.testing.assert_allclose(np.diag(p2)[:3], [5.0, 5.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(p2, p2.T)


def test_heading_uncertainty_becomes_lateral_position_uncertainty():
    var_yaw = 0.01
    prior = np.diag([0.0, 0.0, 0.0, 0.0, 0.0, var_yaw])
    p = propagate_pose_covariance(prior, np.eye(3), np.array([2.0, 0.0, 0.0]), np.zeros((6, 6)))
    assert p[1, 1] == pytest.approx(var_yaw * 2.0**2)  # 2 m forward with an uncertain heading
    assert p[0, 0] == pytest.approx(0.0) and p[1, 5] == pytest.approx(var_yaw * 2.0)
    assert np.all(np.linalg.eigvalsh(p) >= -1e-12)


# ---- frame slot ---------------------------------------------------------------------------------------------
def test_slot_keeps_the_newest_and_counts_replaced():
    slot: LatestSlot[int] = LatestSlot()
    assert slot.put(1) is False
    assert slot.put(2) is True and slot.put(3) is True
    assert slot.pending == 1 and slot.replaced == 2
    assert slot.take(0.0) == 3 and slot.take(0.0) is None


def test_slot_under_a_fast_producer_stays_bounded_and_delivers_the_last():
    slot: LatestSlot[int] = LatestSlot()
    taken = []
    done = threading.Event()

    def consume():
        while not done.is_set() or slot.pending:
            item = slot.take(0.01)
            if item is not None:
                taken.append(item)
                threading.Event().wait(0.002)  # slow consumer

    worker = threading.Thread(target=consume)
    worker.start()
    for i in range(2000):
        slot.put(i)
        assert slot.pending <= 1
    done.set()
    worker.join(5.0)
    assert taken[-1] == 1999 and taken == sorted(taken)
    assert len(taken) + slot.replaced == 2000 and slot.replaced > 0


def test_slot_close_wakes_a_waiting_take():
    slot: LatestSlot[int] = LatestSlot()
    result = []
    t = threading.Thread(target=lambda: result.append(slot.take(30.0)))
    t.start()
    slot.close()
    t.join(2.0)
    assert not t.is_alive() and result == [None]


# ---- diagnostics bookkeeping ----------------------------------------------------------------------------------
def test_stats_counters_rates_and_key_values():
    stats = NodeStats()
    for i in range(11):
        stats.received(100.0 + 0.1 * i)
    for i in range(5):
        stats.processed(20.0 + i)
        stats.published(100.0 + 0.2 * i)
    stats.drop("stale")
    stats.drop("size_mismatch")
    stats.missed_step()
    with pytest.raises(KeyError, match="unknown drop reason"):
        stats.drop("whatever")
    snap = stats.snapshot(101.0)
    assert snap.received == 11 and snap.processed == 5 and snap.published == 5
    assert snap.input_rate_hz == pytest.approx(10.0) and snap.output_rate_hz == pytest.approx(4 / 1.0)
    assert snap.inference_ms_mean == pytest.approx(22.0) and snap.inference_ms_last == 24.0
    kv = dict(key_values(snap, {"checkpoint": "/x.pt", "matcher": "dis"}))
    assert kv["dropped_size_mismatch"] == "1" and kv["dropped_stale"] == "1" and kv["dropped_total"] == "2"
    assert kv["model_checkpoint"] == "/x.pt" and kv["model_matcher"] == "dis" and kv["missed_steps"] == "1"
    assert {f"dropped_{r}" for r in DROP_REASONS} <= set(kv)
    level, message = stats.status(snap)
    assert level == WARN and "size_mismatch" in message
    assert stats.status(stats.snapshot(101.0))[0] == OK  # no new drops since the last report


def test_log_throttle_is_per_key():
    stats = NodeStats()
    assert stats.should_log("a", 0.0) and not stats.should_log("a", 1.0) and stats.should_log("b", 1.0)
    assert stats.should_log("a", 5.5)


# ---- scale ------------------------------------------------------------------------------------------------------
def test_scale_sources():
    assert ScaleSource("none").step_m(10**8, 0, 0) == 1.0 and not ScaleSource("none").metric
    assert ScaleSource("fixed", fixed_step_m=0.3).step_m(10**8, 0, 0) == 0.3
    assert ScaleSource("fixed", fixed_speed_mps=2.0).step_m(50_000_000, 0, 0) == pytest.approx(0.1)
    both = ScaleSource("fixed", fixed_speed_mps=2.0, fixed_step_m=0.3)
    assert both.step_m(50_000_000, 0, 0) == pytest.approx(0.1)  # fixed_speed_mps takes precedence
    topic = ScaleSource("topic", timeout_ns=10**9)
    with pytest.raises(ScaleUnavailable, match="no message"):
        topic.step_m(10**8, 0, 0)
    assert topic.set_topic_scale(float("nan"), 0) is not None and topic.set_topic_scale(-1.0, 0) is not None
    assert topic.set_topic_scale(0.25, 5 * 10**9) is None
    assert topic.step_m(10**8, 0, 5 * 10**9 + 10**8) == 0.25
    with pytest.raises(ScaleUnavailable, match="old"):
        topic.step_m(10**8, 0, 7 * 10**9)
    odo = ScaleSource("odometry", timeout_ns=2 * 10**8)
    assert odo.set_speed((3.0, 4.0, 0.0), 10**9) is None and odo.set_speed((float("inf"), 0, 0), 0) is not None
    assert odo.step_m(10**8, 10**9 + 10**8, 0) == pytest.approx(0.5)
    with pytest.raises(ScaleUnavailable, match="from the image stamp"):
        odo.step_m(10**8, 2 * 10**9, 0)


def test_odometry_scale_integrates_the_speed_over_the_frame_interval_by_stamp():
    """The step is the distance travelled between the two image stamps, from the speed samples around them: a frame
    processed late (newer speed messages already in) or a step over dropped frames gets its own interval's speed."""
    s = 10**9
    odo = ScaleSource("odometry", timeout_ns=2 * s)
    for t_s, v in [(1.0, 3.0), (0.0, 1.0), (3.0, 9.0), (2.0, 3.0)]:  # out of order (within the timeout): kept sorted
        assert odo.set_speed((v, 0.0, 0.0), int(t_s * s)) is None
    assert odo.step_m(s // 2, s, 0) == pytest.approx(0.5 * (2.0 + 3.0) / 2)  # 0.5 -> 1.0 s: 2 -> 3 m/s
    assert odo.step_m(2 * s, 2 * s, 0) == pytest.approx(0.5 * (1 + 3) + 3.0)  # 0 -> 2 s over two samples' segments
    assert odo.step_m(s // 10, 3 * s, 0) == pytest.approx(0.1 * (9.0 - 0.3))  # 2.9 -> 3.0 s: 8.4 -> 9 m/s
    with pytest.raises(ScaleUnavailable, match=r"nearest speed stamp is \+2.500 s from the image stamp"):
        odo.step_m(s // 10, int(5.5 * s), 0)
    odo.set_speed((5.0, 0.0, 0.0), 3 * s)  # a repeated stamp replaces its value
    assert odo.step_m(s // 10, 3 * s, 0) == pytest.approx(0.1 * (5.0 + 4.8) / 2)


def test_odometry_speed_with_a_non_finite_magnitude_is_rejected():
    odo = ScaleSource("odometry", timeout_ns=10**9)
    assert odo.set_speed((1.0, 0.0, 0.0), 0) is None
    reason = odo.set_speed((1e200, 0.0, 0.0), 0)  # finite components, |v| overflows to inf
    assert reason is not None and "not finite" in reason
    assert odo.step_m(10**8, 0, 0) == pytest.approx(0.1)  # the last valid speed stays in use


# ---- camera state -------------------------------------------------------------------------------------------------
def test_camera_model_is_rebuilt_only_when_camera_info_changes():
    cam = CameraState("auto", "/cam0/image_raw", None)
    assert cam.update_camera_info(camera_info_msg(1)) is True
    assert cam.update_camera_info(camera_info_msg(2)) is False  # only the stamp differs
    assert cam.update_camera_info(camera_info_msg(3, fx=300.0)) is True
    frame, k = cam.prepare(np.zeros((240, 320, 3), np.uint8))
    assert k.fx == 300.0 and frame.shape == (240, 320, 3)


def test_a_camera_info_whose_rectification_blacks_out_the_image_is_refused_once_and_the_last_model_kept(monkeypatch):
    from msg_adapters import CameraModel
    from msg_adapters.errors import CameraInfoError
    from msg_adapters import MIN_RECTIFIED_COVERAGE

    cam = CameraState("auto", "/cam0/image_raw", None)
    assert cam.update_camera_info(camera_info_msg(1, fx=300.0)) is True
    builds = []
    real = CameraModel.from_camera_info
    monkeypatch.setattr(CameraModel, "from_camera_info", classmethod(lambda cls, m: builds.append(1) or real(m)))
    errors = []
    for _ in range(3):  # the same bad content again: refused without rebuilding its maps, each time a new exception
        with pytest.raises(CameraInfoError, match=r"keeps only 0\.0 % of each image .*does not fit its K") as exc:
            cam.update_camera_info(camera_info_msg(2, d=[1e30, 0.0, 0.0, 0.0, 0.0]))
        errors.append(exc.value)
    assert len(builds) == 1 and len({id(e) for e in errors}) == 3  # re-raising one object would grow its traceback
    _, k = cam.prepare(np.zeros((240, 320, 3), np.uint8))
    assert k.fx == 300.0  # the last valid model
    strong = CameraModel.from_camera_info(camera_info_msg(3, d=[0.5, 0.3, 0.0, 0.0, 0.0]))  # pincushion, black corners
    assert MIN_RECTIFIED_COVERAGE < strong.rectified_coverage() < 1.0
    assert cam.update_camera_info(camera_info_msg(3, d=[0.5, 0.3, 0.0, 0.0, 0.0])) is True
    assert CameraState("true", "/cam0/image_rect", None).update_camera_info(camera_info_msg(4, d=[1e30, 0.0, 0.0, 0.0, 0.0]))
    # an already rectified topic is not remapped, so its D does not matter


def test_camera_state_rejects_what_it_cannot_use():
    cam = CameraState("auto", "/image", None)
    with pytest.raises(FrameRejected) as exc:
        cam.prepare(np.zeros((240, 320, 3), np.uint8))
    assert exc.value.reason == "no_intrinsics"
    cam.update_camera_info(camera_info_msg())
    with pytest.raises(FrameRejected) as exc:
        cam.prepare(np.zeros((120, 160, 3), np.uint8))
    assert exc.value.reason == "size_mismatch" and "160x120" in str(exc.value)
    from msg_adapters.errors import CameraInfoError

    bad = camera_info_msg()
    bad.k = [0.0] * 9
    with pytest.raises(CameraInfoError):
        cam.update_camera_info(bad)
    assert cam.prepare(np.zeros((240, 320, 3), np.uint8))[1].fx == 250.0  # last valid model kept


def test_parameter_intrinsics_follow_the_image_size():
    cam = CameraState("auto", "/image", (200.0, 200.0, 80.0, 60.0))
    _, k = cam.prepare(np.zeros((120, 160, 3), np.uint8))
    assert (k.fx, k.cx, k.width, k.height) == (200.0, 80.0, 160, 120)
    _, k = cam.prepare(np.zeros((240, 320, 3), np.uint8))
    assert (k.width, k.height) == (320, 240)


@pytest.mark.parametrize("mode, topic, rectifies", [("auto", "/cam0/image_raw", True), ("auto", "/cam/infra1/image_rect_raw", False), ("true", "/cam0/image_raw", False), ("false", "/cam/image_rect", True)])
def test_rectification_rule(mode, topic, rectifies):
    cam = CameraState(mode, topic, None)
    cam.update_camera_info(camera_info_msg(d=[-0.3, 0.1, 0.0, 0.0, 0.0]))
    rng = np.random.default_rng(0)
    image = rng.integers(0, 255, (240, 320, 3), dtype=np.uint8)
    out, _ = cam.prepare(image)
    assert (not np.array_equal(out, image)) == rectifies


def test_parameter_distortion_undistorts_raw_images():
    d = (-0.28, 0.07, 0.0, 0.0, 0.0)  # EuRoC-like radial distortion
    image = np.random.default_rng(1).integers(0, 255, (120, 160, 3), dtype=np.uint8)
    raw = CameraState("auto", "/cam0/image_raw", (100.0, 100.0, 80.0, 60.0), d)
    out, k = raw.prepare(image)
    assert not np.array_equal(out, image) and k.fx == 100.0
    plain = CameraState("auto", "/cam0/image_raw", (100.0, 100.0, 80.0, 60.0))
    assert np.array_equal(plain.prepare(image)[0], image)
    with pytest.raises(ConfigError, match="5 plumb_bob"):
        config_from_values({"distortion": [0.1, 0.2]})


def test_load_model_refuses_a_missing_bundled_model(monkeypatch, tmp_path):
    """The process test of this case is skipped once the model ships; the rule itself is checked here."""
    import tartanvo_ros.node as node_module
    from tartanvo_ros.node_params import config_from_values

    monkeypatch.setattr(node_module, "default_checkpoint_path", lambda: tmp_path / "tartanvo_ros_default.pt")
    with pytest.raises(node_module.StartupError, match="bundled default model is missing"):
        node_module.load_model(config_from_values({}))


# ---- image transports -----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("codec", ["png", "jpeg"])
def test_compressed_decoder_gives_the_frame(codec):
    frame = forward_frames(1)[0]
    out = image_decoder("compressed")(compressed_image_msg(frame, 0, codec))
    assert out.shape == frame.shape and out.dtype == np.uint8
    if codec == "png":  # lossless
        assert np.array_equal(out, frame)
    else:
        assert np.abs(out.astype(int) - frame).mean() < 3.0
    gray = np.ascontiguousarray(frame[:, :, 0])
    assert np.array_equal(image_decoder("compressed")(compressed_image_msg(gray, 0, "png")), gray)


def _compressed_with(**fields: object) -> object:
    msg = compressed_image_msg(np.zeros((24, 32, 3), np.uint8), 0, "png")
    for name, value in fields.items():
        setattr(msg, name, value)
    return msg


@pytest.mark.parametrize(
    "msg, reason",
    [
        (_compressed_with(data=bytes(64)), "bad_image"),  # no codec's signature: not decodable
        (_compressed_with(data=b""), "bad_image"),
        (_compressed_with(format="16UC1; compressedDepth png"), "unsupported_encoding"),
        (_compressed_with(format="jpeg; png; bgr8"), "unsupported_encoding"),
    ],
    ids=["corrupt", "empty", "compressedDepth", "unreadable_format"],
)
def test_undecodable_compressed_frames_map_to_drop_reasons(msg, reason):
    with pytest.raises(FrameRejected) as exc:
        image_decoder("compressed")(msg)
    assert exc.value.reason == reason


def test_each_transport_decodes_only_its_message_type():
    with pytest.raises(FrameRejected) as exc:
        image_decoder("raw")(_compressed_with())  # a CompressedImage has no encoding/step
    assert exc.value.reason == "bad_image"
    with pytest.raises(ValueError, match="image transport"):
        image_decoder("theora")


def test_compressed_topic_appends_the_transport_name():
    assert compressed_topic("/cam/image_raw") == "/cam/image_raw/compressed"
    assert compressed_topic("/image") == "/image/compressed"
    assert CameraState("auto", compressed_topic("/cam/infra1/image_rect_raw"), None).already_rectified
    assert not CameraState("auto", compressed_topic("/cam0/image_raw"), None).already_rectified


def test_speed_history_starts_again_after_the_clock_jumps_back():
    """A looped bag or a restarted clock: the samples after the jump are kept (not evicted as the oldest)."""
    from tartanvo_ros.node_scale import SPEED_HISTORY

    s = 10**9
    odo = ScaleSource("odometry", timeout_ns=2 * 10**8)
    for i in range(SPEED_HISTORY + 10):
        odo.set_speed((1.0, 0.0, 0.0), 100 * s + i * 10**7)
    for i in range(50):
        odo.set_speed((2.0, 0.0, 0.0), i * 10**7)
    assert len(odo._speeds) == 50
    assert odo.step_m(10**8, 4 * 10**8, 0) == pytest.approx(0.2)
