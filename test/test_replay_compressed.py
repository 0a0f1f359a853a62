"""The harness replays ``sensor_msgs/CompressedImage`` topics (image_transport's ``compressed`` transport).

PNG is lossless: a png-compressed bag must give exactly the frames (pixels, stamps) of the raw bag of the same
spec; JPEG must give frames close to them. Auto-detection prefers raw images; broken compressed messages are
skipped and counted like broken raw ones.
"""
from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from msg_adapters import image_to_mono8, numpy_to_compressed_image
from replay_support import camera_oracle, offset_args, random_checkpoint, small_euroc_spec  # noqa: F401 - fixture
from tartanvo_ros.replay.cli import main
from tartanvo_ros.replay.errors import TopicError
from tartanvo_ros.replay.harness import GroundTruthOptions, TopicChoice, image_span_ns, offline_runner, open_inputs, replay
from tartanvo_ros.replay.recording import (
    CAMERA_INFO_TYPE,
    COMPRESSED_IMAGE_TYPE,
    IMAGE_TYPE,
    RawFrame,
    TopicInfo,
    camera_info_topic_for,
    pick_image_topic,
)
from tartanvo_ros.synthetic.bags import write_rosbag1, write_rosbag2
from tartanvo_ros.synthetic.euroc import EUROC_T_BS_CAM0

N = 4
"""Frames per test bag (188x120, rendered once per module)."""
JPEG_MAX_ABS = 16
"""Largest per-pixel |jpeg - raw| allowed (gray levels); measured 10 on these bags (quality 95)."""
JPEG_MEAN_ABS = 2.5
"""Largest per-frame mean |jpeg - raw| allowed (gray levels); measured 1.42."""
STORE = get_typestore(Stores.ROS2_JAZZY)
VICON = GroundTruthOptions(offset=EUROC_T_BS_CAM0)
Edit = Callable[[str, str, Any], list[tuple[str, str, Any]]]


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Bags of one spec: raw Image, png and jpeg CompressedImage (ROS 2 mcap), png CompressedImage (ROS 1)."""
    folder = tmp_path_factory.mktemp("compressed")
    spec = small_euroc_spec(n_frames=N)
    return {
        "raw": write_rosbag2(folder / "raw", spec, storage="mcap"),
        "png": write_rosbag2(folder / "png", spec, storage="mcap", compressed="png"),
        "jpeg": write_rosbag2(folder / "jpeg", spec, storage="sqlite3", compressed="jpeg"),
        "ros1_png": write_rosbag1(folder / "png.bag", spec, compressed="png"),
    }


@pytest.fixture(scope="module")
def raw_frames(bags: dict[str, Path]) -> list[RawFrame]:
    return _replayed(bags["raw"])[0]


def _replayed(path: Path, choice: TopicChoice = TopicChoice()) -> tuple[list[RawFrame], dict[str, Any], str]:
    """The frames the harness reads from ``path``, its description of the inputs and the messages it skipped."""
    inputs = open_inputs(path, choice, GroundTruthOptions())
    with inputs.recording:
        frames = list(inputs.frames)
        return frames, inputs.details, inputs.recording.skipped.describe()


def _rebag(source: Path, target: Path, edit: Edit) -> Path:
    """Copy a ROS 2 bag into a new mcap bag; ``edit(topic, msgtype, msg)`` lists the (topic, msgtype, msg) to write."""
    with AnyReader([source], default_typestore=STORE) as reader, \
            Writer(target, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections: dict[str, Any] = {}
        for connection, stamp, raw in reader.messages():
            for topic, msgtype, msg in edit(connection.topic, connection.msgtype, reader.deserialize(raw, connection.msgtype)):
                if topic not in connections:
                    connections[topic] = writer.add_connection(topic, msgtype, typestore=STORE)
                writer.write(connections[topic], stamp, bytes(STORE.serialize_cdr(msg, msgtype)))
    return target


def _png_of(msg: Any) -> Any:
    """A png CompressedImage of the raw mono8 Image ``msg`` (same header)."""
    return numpy_to_compressed_image(image_to_mono8(msg), "png", STORE.types[COMPRESSED_IMAGE_TYPE], header=msg.header)


def _assert_same_frames(frames: list[RawFrame], expected: list[RawFrame]) -> None:
    assert len(frames) == len(expected) == N
    for got, want in zip(frames, expected):
        assert got.stamp_ns == want.stamp_ns
        assert got.image.dtype == np.uint8 and got.image.shape == want.image.shape
        np.testing.assert_array_equal(got.image, want.image)
        np.testing.assert_array_equal(got.camera.K, want.camera.K)


@pytest.mark.parametrize("kind", ["png", "ros1_png"])
def test_png_compressed_bag_replays_exactly_the_raw_frames(bags, raw_frames, kind):
    frames, details, skipped = _replayed(bags[kind])
    assert details["image topic"] == "/cam0/image_raw/compressed"
    assert details["camera_info topic"] == "/cam0/camera_info"
    assert skipped == "0"
    _assert_same_frames(frames, raw_frames)
    assert image_span_ns(bags[kind]) == image_span_ns(bags["raw"]) == (raw_frames[0].stamp_ns, raw_frames[-1].stamp_ns)


def test_jpeg_compressed_bag_replays_frames_close_to_the_raw_ones(bags, raw_frames):
    frames, details, skipped = _replayed(bags["jpeg"])
    assert details["image topic"] == "/cam0/image_raw/compressed" and skipped == "0"
    assert [f.stamp_ns for f in frames] == [f.stamp_ns for f in raw_frames]
    for got, want in zip(frames, raw_frames):
        assert got.image.shape == want.image.shape
        diff = np.abs(got.image.astype(np.int16) - want.image.astype(np.int16))
        assert 0 < diff.mean() <= JPEG_MEAN_ABS and diff.max() <= JPEG_MAX_ABS, (diff.mean(), diff.max())


def test_ros1_compressed_bag_replays_to_a_zero_score(bags, tmp_path):
    """End to end: a perfect estimate of the ROS 1 png-compressed bag scores zero against its Vicon ground truth."""
    spec = small_euroc_spec(n_frames=N)
    metrics = replay(bags["ros1_png"], tmp_path / "out", offline_runner(camera_oracle(spec)), gt=VICON)
    assert metrics["frames_total"] == metrics["frames_tracked"] == N and metrics["messages_skipped"] == 0
    assert metrics["ate_se3_rmse_m"] < 1e-6 and metrics["rpe_rot_rmse_deg"] < 1e-5
    assert metrics["run"]["image topic"] == "/cam0/image_raw/compressed"


def _topics(*pairs: tuple[str, str]) -> list[TopicInfo]:
    return [TopicInfo(name, msgtype, 5) for name, msgtype in pairs]


@pytest.mark.parametrize(
    ("topics", "expected"),
    [
        (_topics(("/cam0/camera_info", CAMERA_INFO_TYPE), ("/cam0/image_raw/compressed", COMPRESSED_IMAGE_TYPE)),
         "/cam0/image_raw/compressed"),
        (_topics(("/cam0/image_raw/compressed", COMPRESSED_IMAGE_TYPE), ("/cam0/image_raw", IMAGE_TYPE)), "/cam0/image_raw"),
        (_topics(("/x/image_raw/compressed", COMPRESSED_IMAGE_TYPE), ("/x/image_raw", IMAGE_TYPE)), "/x/image_raw"),
        (_topics(("/depth/image", IMAGE_TYPE), ("/camera/color/image_raw/compressed", COMPRESSED_IMAGE_TYPE)),
         "/camera/color/image_raw/compressed"),
        (_topics(("/x/image_raw/compressed", COMPRESSED_IMAGE_TYPE), ("/x/camera_info", CAMERA_INFO_TYPE)),
         "/x/image_raw/compressed"),
        (_topics(("/a/image_raw", IMAGE_TYPE), ("/b/image_raw", IMAGE_TYPE), ("/a/image_raw/compressed", COMPRESSED_IMAGE_TYPE)),
         None),  # two raw cameras: ambiguous, not a guess at the compressed copy of one
        (_topics(("/a/image", IMAGE_TYPE), ("/b/image/compressed", COMPRESSED_IMAGE_TYPE)), "/a/image"),
        (_topics(("/a/image_raw/compressed", COMPRESSED_IMAGE_TYPE), ("/b/image_raw/compressed", COMPRESSED_IMAGE_TYPE)), None),
    ],
    ids=["compressed_only", "raw_and_compressed", "raw_and_compressed_unknown_name", "known_compressed_before_only_raw",
         "only_compressed", "two_raw_one_compressed", "one_raw_one_compressed_unknown_names", "two_compressed"],
)
def test_image_topic_auto_detection(topics, expected):
    found = pick_image_topic(topics, None)
    assert (found.name if found is not None else None) == expected


def test_image_topic_override_accepts_compressed_and_rejects_other_types():
    topics = _topics(("/cam0/image_raw", IMAGE_TYPE), ("/x/image_raw/compressed", COMPRESSED_IMAGE_TYPE),
                     ("/x/camera_info", CAMERA_INFO_TYPE))
    assert pick_image_topic(topics, "/x/image_raw/compressed").msgtype == COMPRESSED_IMAGE_TYPE
    with pytest.raises(TopicError, match=r"image topic /x/camera_info has type sensor_msgs/msg/CameraInfo, expected one "
                                         r"of \['sensor_msgs/msg/Image', 'sensor_msgs/msg/CompressedImage'\]"):
        pick_image_topic(topics, "/x/camera_info")
    with pytest.raises(TopicError, match="image topic /y/image_raw/compressed not found"):
        pick_image_topic(topics, "/y/image_raw/compressed")


@pytest.mark.parametrize(
    ("image_topic", "info_topic"),
    [("/x/image_raw/compressed", "/x/camera_info"), ("/cam0/image_raw", "/cam0/camera_info"),
     ("/camera/camera/infra1/image_rect_raw/compressed", "/camera/camera/infra1/camera_info")],
)
def test_camera_info_is_next_to_the_base_image_topic(image_topic, info_topic):
    assert camera_info_topic_for(image_topic) == info_topic


def test_bag_with_raw_and_compressed_images_of_one_camera_replays_the_raw_ones(bags, raw_frames, tmp_path):
    def both(topic: str, msgtype: str, msg: Any) -> list[tuple[str, str, Any]]:
        if topic != "/cam0/image_raw":
            return [(topic, msgtype, msg)]
        garbage = _png_of(msg)
        garbage.data = np.frombuffer(b"not a png", dtype=np.uint8)  # would be skipped if the compressed one were read
        return [(topic + "/compressed", COMPRESSED_IMAGE_TYPE, garbage), (topic, msgtype, msg)]

    frames, details, skipped = _replayed(_rebag(bags["raw"], tmp_path / "both", both))
    assert details["image topic"] == "/cam0/image_raw" and skipped == "0"
    _assert_same_frames(frames, raw_frames)


def test_image_topic_option_selects_a_compressed_topic_and_its_camera_info(bags, raw_frames, random_checkpoint, tmp_path):
    """``--image-topic /x/image_raw/compressed``: found with ``/x/camera_info`` although ``/cam0/image_raw`` exists."""
    def add_x(topic: str, msgtype: str, msg: Any) -> list[tuple[str, str, Any]]:
        if topic == "/cam0/image_raw":
            return [(topic, msgtype, msg), ("/x/image_raw/compressed", COMPRESSED_IMAGE_TYPE, _png_of(msg))]
        if topic == "/cam0/camera_info":
            return [(topic, msgtype, msg), ("/x/camera_info", msgtype, msg)]
        return [(topic, msgtype, msg)]

    bag = _rebag(bags["raw"], tmp_path / "x", add_x)
    assert _replayed(bag)[1]["image topic"] == "/cam0/image_raw"
    frames, details, skipped = _replayed(bag, TopicChoice(image="/x/image_raw/compressed"))
    assert details["image topic"] == "/x/image_raw/compressed" and details["camera_info topic"] == "/x/camera_info"
    _assert_same_frames(frames, raw_frames)
    out = tmp_path / "out"
    assert main([str(bag), "--out", str(out), "--image-topic", "/x/image_raw/compressed", "--checkpoint",
                 str(random_checkpoint), "--threads", "1", "--quiet", "--gt-offset",
                 *map(str, offset_args(EUROC_T_BS_CAM0))]) == 0
    run = json.loads((out / "metrics.json").read_text())["run"]
    assert run["image topic"] == "/x/image_raw/compressed" and run["camera_info topic"] == "/x/camera_info"
    assert json.loads((out / "metrics.json").read_text())["frames_total"] == N


def _break_second_image(change: Callable[[Any], None]) -> Edit:
    """An edit applying ``change`` to the second CompressedImage message of the bag."""
    seen = [0]

    def edit(topic: str, msgtype: str, msg: Any) -> list[tuple[str, str, Any]]:
        if msgtype == COMPRESSED_IMAGE_TYPE:
            seen[0] += 1
            if seen[0] == 2:
                change(msg)
        return [(topic, msgtype, msg)]

    return edit


def _garbage(msg: Any) -> None:
    msg.data = np.frombuffer(bytes(range(256)) * 2, dtype=np.uint8)


def _compressed_depth(msg: Any) -> None:
    msg.format = "16UC1; compressedDepth png"  # the bytes are still a readable png: only the format rejects it


@pytest.mark.parametrize("change", [_garbage, _compressed_depth], ids=["garbage_bytes", "compressed_depth"])
def test_unusable_compressed_image_is_skipped_and_counted(bags, raw_frames, tmp_path, change):
    bag = _rebag(bags["png"], tmp_path / "broken", _break_second_image(change))
    frames, details, skipped = _replayed(bag)
    assert details["image topic"] == "/cam0/image_raw/compressed"
    assert skipped == "1 (1 undecodable image)"
    assert [f.stamp_ns for f in frames] == [f.stamp_ns for i, f in enumerate(raw_frames) if i != 1]
    for got, want in zip(frames, raw_frames[:1] + raw_frames[2:]):
        np.testing.assert_array_equal(got.image, want.image)
