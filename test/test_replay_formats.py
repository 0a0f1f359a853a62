"""End to end over every recording kind: topics and ground truth are found, and a perfect estimate scores zero.

The perfect estimate comes from an oracle motion source fed the synthetic generator's own poses (not the
harness's ground truth), so a wrong T_BS, offset, quaternion order or frame would show up as an error.
"""
from __future__ import annotations

import json
import re
import warnings

import numpy as np
import pytest

from replay_support import (  # noqa: F401 - fixtures
    OracleMotion,
    camera_oracle,
    offset_args,
    recordings,
    small_euroc_spec,
    small_realsense_spec,
)
from tartanvo_ros.evaluation.io import read_tum
from tartanvo_ros.geometry import se3_inverse
from tartanvo_ros.replay.cli import main
from tartanvo_ros.replay.errors import ReplayWarning
from tartanvo_ros.replay.harness import GroundTruthOptions, TopicChoice, offline_runner, replay
from tartanvo_ros.replay.recording import EuRoCRecording, open_recording
from tartanvo_ros.replay.trajectories import parse_offset
from tartanvo_ros.synthetic.bags import T_INFRA1_T265
from tartanvo_ros.synthetic.euroc import EUROC_T_BS_CAM0
from tartanvo_ros.synthetic.sequence import Sequence

ZERO_M = 1e-6
ZERO_DEG = 1e-5
VICON = GroundTruthOptions(offset=EUROC_T_BS_CAM0)


def _assert_zero(metrics: dict, rotation: bool = True) -> None:
    for key in ("ate_sim3_rmse_m", "ate_oracle_rmse_m", "ate_se3_rmse_m", "rpe_trans_rmse_m"):
        assert metrics[key] < ZERO_M, (key, metrics[key])
    if rotation:
        assert metrics["rpe_rot_rmse_deg"] < ZERO_DEG
    assert metrics["frames_total"] == metrics["frames_tracked"] == metrics["frames_associated"] == 12


@pytest.mark.parametrize(
    ("kind", "image_topic"),
    [
        ("euroc_folder", "/cam0/image_raw"),
        ("sqlite3", "/cam0/image_raw"),
        ("mcap", "/cam0/image_raw"),
        ("ros1_leica", "/cam0/image_raw"),
        ("realsense", "/camera/camera/infra1/image_rect_raw"),
    ],
)
def test_list_prints_topics_and_types(recordings, kind, image_topic, capsys):
    assert main([str(recordings[kind]), "--list"]) == 0
    out = capsys.readouterr().out
    assert re.search(rf"^{re.escape(image_topic)} +sensor_msgs/msg/Image +12$", out, re.MULTILINE), out


@pytest.mark.parametrize("kind", ["sqlite3", "mcap"])
def test_ros2_bag_with_vicon_perfect_estimate_is_zero(recordings, kind, tmp_path):
    spec = small_euroc_spec()
    metrics = replay(recordings[kind], tmp_path / "out", offline_runner(camera_oracle(spec)), gt=VICON)
    _assert_zero(metrics)
    assert metrics["run"]["image topic"] == "/cam0/image_raw"
    assert metrics["run"]["camera_info topic"] == "/cam0/camera_info"
    assert "/vicon/firefly_sbx/firefly_sbx" in metrics["run"]["ground truth"]
    assert metrics["position_only"] is False


def test_vicon_without_the_body_to_camera_offset_is_not_zero(recordings, tmp_path):
    """The Vicon pose is the body's: scoring the camera against it without T_BS must show the lever arm."""
    metrics = replay(recordings["mcap"], tmp_path / "out", offline_runner(camera_oracle(small_euroc_spec())))
    assert metrics["rpe_trans_rmse_m"] > 1e-4


def test_euroc_folder_uses_T_BS_of_sensor_yaml(recordings, tmp_path):
    spec = small_euroc_spec()
    metrics = replay(recordings["euroc_folder"], tmp_path / "out", offline_runner(camera_oracle(spec)))
    _assert_zero(metrics)
    assert "state_groundtruth_estimate0" in metrics["run"]["ground truth"]
    assert metrics["run"]["rectification"] == "from sensor.yaml"


def test_euroc_folder_calibration_matches_the_camera(recordings):
    """sensor.yaml -> CameraModel: undistorting the synthetic camera's projections gives the pinhole pixels."""
    cam = small_euroc_spec().camera
    with open_recording(recordings["euroc_folder"]) as rec:
        assert isinstance(rec, EuRoCRecording)
        model = rec.camera
        np.testing.assert_allclose(rec.T_B_C, EUROC_T_BS_CAM0, atol=1e-9)
    points = np.array([[0.3, -0.2, 1.0], [-0.25, 0.15, 1.0], [0.0, 0.0, 2.0]])
    pinhole = points[:, :2] / points[:, 2:] * [cam.fx, cam.fy] + [cam.cx, cam.cy]
    np.testing.assert_allclose(model.undistort_points(cam.project(points)), pinhole, atol=1e-3)


def test_ros1_bag_with_leica_positions_scores_translation_only(recordings, tmp_path):
    """Leica gives body positions: the body's own motion scores zero, rotation metrics are left out."""
    spec = small_euroc_spec()
    trajectory = Sequence(spec).trajectory
    body = OracleMotion(spec, lambda t: trajectory.pose(t) @ se3_inverse(EUROC_T_BS_CAM0))
    with warnings.catch_warnings():
        warnings.simplefilter("error", ReplayWarning)  # positions carry no frame to warn about
        metrics = replay(recordings["ros1_leica"], tmp_path / "out", offline_runner(body))
    _assert_zero(metrics, rotation=False)
    assert metrics["position_only"] is True
    assert metrics["rpe_rot_rmse_deg"] is None
    assert "positions only" in metrics["run"]["ground truth"]
    written = read_tum(tmp_path / "out" / "estimate_tum.txt")  # the estimate as estimated: orientations kept
    assert not np.allclose(written.poses[:, :3, :3], np.eye(3))


def test_leica_rejects_an_offset(recordings, tmp_path):
    code = main([str(recordings["ros1_leica"]), "--out", str(tmp_path / "o"), "--gt-offset", *map(str, offset_args(EUROC_T_BS_CAM0))])
    assert code == 6
    assert not (tmp_path / "o").exists()


def test_realsense_bag_with_t265_reference(recordings, tmp_path):
    """T265-like odometry of a rigidly offset device: with the offset the true camera motion agrees to the
    reference's drift and noise; without it the rotation errors are clearly larger."""
    spec = small_realsense_spec()
    T_pose_cam = se3_inverse(T_INFRA1_T265)
    right = replay(recordings["realsense"], tmp_path / "right", offline_runner(camera_oracle(spec)),
                   gt=GroundTruthOptions(offset=parse_offset(offset_args(T_pose_cam))))
    wrong = replay(recordings["realsense"], tmp_path / "wrong", offline_runner(camera_oracle(spec)))
    assert right["run"]["image topic"] == "/camera/camera/infra1/image_rect_raw"
    assert right["run"]["rectification"] == "none (images already rectified)"
    assert "/camera/pose/sample" in right["run"]["ground truth"]
    assert right["ate_sim3_rmse_m"] < 0.01
    assert right["rpe_rot_rmse_deg"] < 0.3
    assert wrong["rpe_rot_rmse_deg"] > 2 * right["rpe_rot_rmse_deg"]


def test_ground_truth_fed_back_scores_zero_against_the_t265_reference(recordings, tmp_path):
    """Score mode: the written camera-frame ground truth, as an estimate, against the bag's reference."""
    spec = small_realsense_spec()
    offset = offset_args(se3_inverse(T_INFRA1_T265))
    replay(recordings["realsense"], tmp_path / "run", offline_runner(camera_oracle(spec)),
           gt=GroundTruthOptions(offset=parse_offset(offset)))
    gt_tum = tmp_path / "run" / "groundtruth_tum.txt"
    code = main(["score", str(gt_tum), "--gt", str(recordings["realsense"]), "--gt-offset", *map(str, offset),
                 "--out", str(tmp_path / "score"), "--names", "gt", "--recording", "realsense"])
    assert code == 0
    metrics = json.loads((tmp_path / "score" / "realsense" / "gt" / "metrics.json").read_text())
    for key in ("ate_sim3_rmse_m", "ate_oracle_rmse_m", "ate_se3_rmse_m", "rpe_trans_rmse_m"):
        assert metrics[key] < ZERO_M
    assert metrics["rpe_rot_rmse_deg"] < ZERO_DEG


def test_topic_overrides_pick_the_given_topics(recordings, tmp_path):
    spec = small_euroc_spec()
    choice = TopicChoice(image="/cam0/image_raw", camera_info="/cam0/camera_info", ground_truth="/vicon/firefly_sbx/firefly_sbx")
    metrics = replay(recordings["sqlite3"], tmp_path / "out", offline_runner(camera_oracle(spec)), choice=choice, gt=VICON)
    _assert_zero(metrics)


def test_separate_ground_truth_file(recordings, tmp_path):
    """--gt FILE (TUM of the camera) instead of the recording's own ground truth."""
    spec = small_euroc_spec()
    first = replay(recordings["mcap"], tmp_path / "a", offline_runner(camera_oracle(spec)), gt=VICON)
    tum = tmp_path / "camera_gt.tum"
    tum.write_text((tmp_path / "a" / "groundtruth_tum.txt").read_text())
    second = replay(recordings["mcap"], tmp_path / "b", offline_runner(camera_oracle(spec)), gt=GroundTruthOptions(path=tum))
    _assert_zero(second)
    assert second["run"]["ground truth"] == "camera_gt.tum (TUM)"
    assert first["path_length_m"] == pytest.approx(second["path_length_m"], abs=1e-9)


def test_written_trajectories_are_associated_camera_poses(recordings, tmp_path):
    spec = small_euroc_spec()
    replay(recordings["mcap"], tmp_path / "out", offline_runner(camera_oracle(spec)), gt=VICON)
    est = read_tum(tmp_path / "out" / "estimate_tum.txt")
    gt = read_tum(tmp_path / "out" / "groundtruth_tum.txt")
    np.testing.assert_array_equal(est.stamps_ns, gt.stamps_ns)
    np.testing.assert_array_equal(est.stamps_ns, spec.stamps_ns())
    truth = Sequence(spec).trajectory
    for stamp, pose in zip(gt.stamps_ns, gt.poses):
        np.testing.assert_allclose(pose, truth.pose(spec.time_s(int(stamp))), atol=1e-6)
    np.testing.assert_allclose(est.poses[0], np.eye(4), atol=1e-12)


def _copy_without(source, target, drop: set[str]):
    """Copy a ROS 2 bag, leaving out the topics in ``drop``."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    with AnyReader([source], default_typestore=store) as reader, Writer(target, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        keep = [c for c in reader.connections if c.topic not in drop]
        out = {c.id: writer.add_connection(c.topic, c.msgtype, typestore=store) for c in keep}
        for connection, stamp, raw in reader.messages(connections=keep):
            writer.write(out[connection.id], stamp, raw)
    return target


def test_bag_without_camera_info_takes_a_sensor_yaml(recordings, tmp_path, capsys):
    """Like the real EuRoC bags: no CameraInfo; the calibration comes from cam0/sensor.yaml (--camera-yaml)."""
    bag = _copy_without(recordings["mcap"], tmp_path / "no_info", {"/cam0/camera_info"})
    assert main([str(bag), "--out", str(tmp_path / "x")]) == 5
    assert "--camera-yaml" in capsys.readouterr().err
    yaml_path = recordings["euroc_folder"] / "mav0" / "cam0" / "sensor.yaml"
    choice = TopicChoice(camera_yaml=yaml_path)
    metrics = replay(bag, tmp_path / "out", offline_runner(camera_oracle(small_euroc_spec())), choice=choice, gt=VICON)
    _assert_zero(metrics)
    assert metrics["run"]["calibration"] == str(yaml_path)


def test_recording_without_ground_truth_is_replayed_unscored(recordings, tmp_path):
    bag = _copy_without(recordings["mcap"], tmp_path / "no_gt", {"/vicon/firefly_sbx/firefly_sbx"})
    metrics = replay(bag, tmp_path / "out", offline_runner(camera_oracle(small_euroc_spec())))
    assert "ate_sim3_rmse_m" not in metrics and metrics["frames_tracked"] == 12
    assert {p.name for p in (tmp_path / "out").iterdir()} == {"estimate_tum.txt", "metrics.json", "summary.md", "bag"}
    assert "No ground truth: not scored." in (tmp_path / "out" / "summary.md").read_text()
    assert len(read_tum(tmp_path / "out" / "estimate_tum.txt")) == 12


@pytest.mark.parametrize(
    "image_topic",
    ["/cam0/image_raw", "/camera/camera/infra1/image_rect_raw", "/camera/infra1/image_rect_raw",
     "/camera/camera/color/image_raw", "/camera/color/image_raw"],
)
def test_known_image_topics_are_detected_among_others(image_topic):
    from tartanvo_ros.replay.recording import IMAGE_TOPICS, IMAGE_TYPE, TopicInfo, camera_info_topic_for, pick_topic

    topics = [TopicInfo("/camera/camera/depth/image_rect_raw", IMAGE_TYPE, 5), TopicInfo(image_topic, IMAGE_TYPE, 5)]
    assert pick_topic(topics, None, IMAGE_TOPICS, (IMAGE_TYPE,), "image").name == image_topic
    assert camera_info_topic_for(image_topic) == image_topic.rsplit("/", 1)[0] + "/camera_info"


def test_offline_rectification_is_the_nodes(recordings):
    """The frames the pipeline sees offline equal what tartanvo_node's CameraState makes of the same messages."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from msg_adapters import image_to_mono8_or_bgr8
    from tartanvo_ros.node_camera import CameraState
    from tartanvo_ros.replay.offline import rectified_input
    from tartanvo_ros.replay.recording import BagRecording

    with AnyReader([recordings["mcap"]], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        msgs = {}
        for c, _, raw in reader.messages():
            if c.topic in ("/cam0/image_raw", "/cam0/camera_info") and c.topic not in msgs:
                msgs[c.topic] = reader.deserialize(raw, c.msgtype)
    state = CameraState("auto", "/cam0/image_raw", None)
    state.update_camera_info(msgs["/cam0/camera_info"])
    node_image, node_k = state.prepare(image_to_mono8_or_bgr8(msgs["/cam0/image_raw"]))
    with BagRecording(recordings["mcap"]) as bag:
        frame = next(iter(bag.frames("/cam0/image_raw", "/cam0/camera_info", False)))
        ours_image, ours_k = rectified_input(frame)
    assert frame.camera.is_distorted
    assert ours_image.shape == (frame.camera.height, frame.camera.width)  # EuRoC's mono8 stays one channel
    np.testing.assert_array_equal(ours_image, node_image)
    assert ours_k == node_k
    assert not np.array_equal(ours_image, frame.image)  # rectification did something


def test_replay_benchmark_recording_plays_its_frames_back_and_forth(tmp_path):
    from tartanvo_ros.replay.benchmark import make_recording

    folder = make_recording(tmp_path / "bench", frames=10, distinct=4)
    rows = (folder / "mav0" / "cam0" / "data.csv").read_text().splitlines()[1:]
    stamps = [int(r.split(",")[0]) for r in rows]
    names = [r.split(",")[1] for r in rows]
    distinct = sorted(set(names))
    assert len(rows) == 10 and len(distinct) == 4
    assert [distinct.index(n) for n in names] == [0, 1, 2, 3, 2, 1, 0, 1, 2, 3]  # no jump from the last frame to the first
    assert all(b - a == 50_000_000 for a, b in zip(stamps, stamps[1:]))


def test_replay_benchmark_host_reference_times_one_thread_and_restores_opencv_threads(monkeypatch):
    import cv2

    from tartanvo_ros.network import matching
    from tartanvo_ros.replay.benchmark import dis_reference_ms

    threads_in_calc: list = []
    create = matching.create_dis

    class Recording:
        """The DIS object, noting OpenCV's thread count at each timed call."""

        def __init__(self, preset: str) -> None:
            self.dis = create(preset)

        def calc(self, *args: object) -> object:
            threads_in_calc.append(cv2.getNumThreads())
            return self.dis.calc(*args)

    monkeypatch.setattr(matching, "create_dis", Recording)
    rng = np.random.default_rng(0)
    first = cv2.GaussianBlur((rng.random((480, 752)) * 255).astype(np.uint8), (0, 0), 2.0)
    second = np.ascontiguousarray(np.roll(first, 2, axis=1))
    before = cv2.getNumThreads()
    cv2.setNumThreads(2)
    try:
        ms = dis_reference_ms(first, second, "ultrafast", calls=3)
        assert cv2.getNumThreads() == 2
    finally:
        cv2.setNumThreads(before)
    assert threads_in_calc == [1, 1, 1]
    assert np.isfinite(ms) and ms > 0
