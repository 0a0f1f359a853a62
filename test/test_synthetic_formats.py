"""EuRoC folder, ROS 2 (sqlite3, mcap) and ROS 1 bags parse back with the documented layout and content."""
from __future__ import annotations

import csv
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from msg_adapters import CameraModel, compressed_image_to_numpy, image_to_mono8
from tartanvo_ros.geometry import matrix_from_quat_xyzw, rotation_angle, se3_inverse
from tartanvo_ros.synthetic.bags import (
    T_INFRA1_T265,
    euroc_spec,
    realsense_spec,
    write_rosbag1,
    write_rosbag2,
)
from tartanvo_ros.synthetic.camera import CameraSpec, euroc_cam0, realsense_infra1
from tartanvo_ros.synthetic.euroc import EUROC_T_BS_CAM0, GT_HEADER, write_euroc
from tartanvo_ros.synthetic.render import Renderer
from tartanvo_ros.synthetic.scene import build_scene
from tartanvo_ros.synthetic.sequence import Sequence

N = 6
SMALL_EUROC = euroc_cam0().scaled(0.5)
SMALL_RS = realsense_infra1().scaled(0.25)


def _euroc_spec():
    return euroc_spec(n_frames=N, camera=SMALL_EUROC, seed=5)


@pytest.fixture(scope="module")
def euroc_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("euroc")
    write_euroc(out, _euroc_spec())
    return out / "mav0"


def test_euroc_folder_parses_back(euroc_dir: Path) -> None:
    lines = (euroc_dir / "cam0" / "data.csv").read_text().splitlines()
    assert lines[0] == "#timestamp [ns],filename"
    rows = [line.split(",") for line in lines[1:]]
    stamps = [int(r[0]) for r in rows]
    assert len(rows) == N and all(r[1] == f"{r[0]}.png" for r in rows)
    assert set(np.diff(stamps)) <= {50_000_000}
    img = cv2.imread(str(euroc_dir / "cam0" / "data" / rows[0][1]), cv2.IMREAD_UNCHANGED)
    assert img.dtype == np.uint8 and img.shape == (SMALL_EUROC.height, SMALL_EUROC.width)
    sensor = yaml.safe_load((euroc_dir / "cam0" / "sensor.yaml").read_text())
    assert np.allclose(np.array(sensor["T_BS"]["data"]).reshape(4, 4), EUROC_T_BS_CAM0, atol=0, rtol=0)
    assert sensor["intrinsics"] == pytest.approx(list(SMALL_EUROC.intrinsics))
    assert sensor["distortion_coefficients"] == [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
    assert sensor["resolution"] == [SMALL_EUROC.width, SMALL_EUROC.height] and sensor["rate_hz"] == 20
    assert sensor["distortion_model"] == "radial-tangential"


def test_euroc_ground_truth_is_the_body_pose_at_200_hz(euroc_dir: Path) -> None:
    text = (euroc_dir / "state_groundtruth_estimate0" / "data.csv").read_text().splitlines()
    assert text[0] == GT_HEADER and len(text[0].split(",")) == 17
    rows = list(csv.reader(text[1:]))
    t = np.array([int(r[0]) for r in rows], dtype=np.int64)  # ns: too large for float64
    gt = np.array([[float(x) for x in r] for r in rows])
    assert set(np.diff(t)) <= {5_000_000}
    img_stamps = [int(line.split(",")[0]) for line in (euroc_dir / "cam0" / "data.csv").read_text().splitlines()[1:]]
    assert t[0] <= img_stamps[0] - 400_000_000 and t[-1] >= img_stamps[-1] + 400_000_000
    seq = Sequence(_euroc_spec())
    for stamp in img_stamps[::2]:
        row = gt[np.searchsorted(t, stamp)]
        assert t[np.searchsorted(t, stamp)] == stamp
        T_R_S = np.eye(4)
        T_R_S[:3, :3] = matrix_from_quat_xyzw([row[5], row[6], row[7], row[4]])  # file order is w, x, y, z
        T_R_S[:3, 3] = row[1:4]
        T_R_C = seq.trajectory.pose(seq.spec.time_s(stamp))
        assert np.allclose(T_R_S @ EUROC_T_BS_CAM0, T_R_C, atol=1e-6)
    vel_fd = np.gradient(gt[:, 1:4], (t - t[0]) / 1e9, axis=0)
    assert np.allclose(gt[5:-5, 8:11], vel_fd[5:-5], atol=2e-3)
    assert np.all(gt[:, 11:] == 0.0)


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_rosbag2_euroc_topics_stamps_and_images(tmp_path: Path, euroc_dir: Path, storage: str) -> None:
    bag = write_rosbag2(tmp_path / "bag", _euroc_spec(), "euroc", storage)
    with AnyReader([bag]) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert {t: c.msgtype for t, c in conns.items()} == {
            "/cam0/image_raw": "sensor_msgs/msg/Image",
            "/cam0/camera_info": "sensor_msgs/msg/CameraInfo",
            "/vicon/firefly_sbx/firefly_sbx": "geometry_msgs/msg/TransformStamped",
        }
        assert conns["/cam0/image_raw"].msgcount == N and conns["/vicon/firefly_sbx/firefly_sbx"].msgcount > 100
        last = 0
        images = []
        for conn, log_ns, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == log_ns
            assert log_ns >= last
            last = log_ns
            if conn.topic == "/cam0/image_raw":
                assert msg.encoding == "mono8" and msg.header.frame_id == "cam0"
                images.append((log_ns, image_to_mono8(msg)))
            elif conn.topic == "/cam0/camera_info":
                assert msg.header.frame_id == "cam0" and msg.distortion_model == "plumb_bob"
                assert np.allclose(msg.d, [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05, 0.0])
                assert np.allclose(msg.k.reshape(3, 3), SMALL_EUROC.K)
                assert np.allclose(msg.p.reshape(3, 4)[:, :3], SMALL_EUROC.K)
            else:
                assert msg.header.frame_id == "world" and msg.child_frame_id == "vicon/firefly_sbx/firefly_sbx"
    stamp, img = images[2]
    png = cv2.imread(str(euroc_dir / "cam0" / "data" / f"{stamp}.png"), cv2.IMREAD_UNCHANGED)
    assert np.array_equal(img, png)  # same spec, same pixels as the EuRoC folder


def test_mcap_reader_sees_cdr_messages(tmp_path: Path) -> None:
    bag = write_rosbag2(tmp_path / "bag", _euroc_spec(), "euroc", "mcap", ground_truth="leica")
    files = list(bag.glob("*.mcap"))
    assert len(files) == 1
    with files[0].open("rb") as f:
        reader = make_reader(f)
        seen = {}
        for schema, channel, message in reader.iter_messages():
            assert channel.message_encoding == "cdr"
            seen.setdefault(channel.topic, (schema.name, []))[1].append(message.log_time)
    assert seen["/leica/position"][0] == "geometry_msgs/msg/PointStamped"
    assert seen["/cam0/image_raw"][0] == "sensor_msgs/msg/Image" and len(seen["/cam0/image_raw"][1]) == N
    leica = np.diff(seen["/leica/position"][1])
    assert set(leica) <= {50_000_000}  # 20 Hz


def test_rosbag2_realsense_profile(tmp_path: Path) -> None:
    assert (realsense_infra1().width, realsense_infra1().height) == (848, 480)
    spec = realsense_spec(n_frames=N, camera=SMALL_RS, seed=2)
    bag = write_rosbag2(tmp_path / "rs", spec, "realsense", "mcap")
    seq = Sequence(spec)
    ref_stamps, ref_poses = [], []
    with AnyReader([bag]) as reader:
        topics = {c.topic: c.msgtype for c in reader.connections}
        assert topics == {
            "/camera/camera/infra1/image_rect_raw": "sensor_msgs/msg/Image",
            "/camera/camera/infra1/camera_info": "sensor_msgs/msg/CameraInfo",
            "/camera/pose/sample": "nav_msgs/msg/Odometry",
        }
        img_stamps = []
        for conn, log_ns, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == log_ns
            if conn.topic.endswith("camera_info"):
                assert msg.header.frame_id == "camera_infra1_optical_frame"
                assert msg.distortion_model == "plumb_bob" and not np.any(msg.d)
            elif conn.topic.endswith("image_rect_raw"):
                assert msg.header.frame_id == "camera_infra1_optical_frame" and msg.encoding == "mono8"
                img_stamps.append(log_ns)
            else:
                assert msg.header.frame_id == "odom_frame" and msg.child_frame_id == "camera_pose_frame"
                p, q = msg.pose.pose.position, msg.pose.pose.orientation
                T = np.eye(4)
                T[:3, :3] = matrix_from_quat_xyzw([q.x, q.y, q.z, q.w])
                T[:3, 3] = [p.x, p.y, p.z]
                ref_stamps.append(log_ns)
                ref_poses.append(T)
    assert set(np.diff(img_stamps)) <= {33_333_333, 33_333_334}
    assert set(np.diff(ref_stamps)) <= {5_000_000}
    # the reference follows the true T265 motion (rigid offset T_INFRA1_T265) up to drift and noise
    T_w_p = [seq.trajectory.pose(seq.spec.time_s(s)) @ T_INFRA1_T265 for s in ref_stamps]
    for i in range(0, len(ref_poses), 20):
        true_rel = se3_inverse(T_w_p[0]) @ T_w_p[i]
        ref_rel = se3_inverse(ref_poses[0]) @ ref_poses[i]
        assert np.linalg.norm(true_rel[:3, 3] - ref_rel[:3, 3]) < 0.03
        assert rotation_angle(true_rel[:3, :3].T @ ref_rel[:3, :3]) < np.radians(1.0)
    # odom_frame is gravity aligned: its z axis is the world's up
    z_world_in_odom = (ref_poses[0][:3, :3] @ T_w_p[0][:3, :3].T)[:, 2]
    assert np.allclose(z_world_in_odom, [0, 0, 1], atol=0.01)


def test_rosbag1_euroc(tmp_path: Path) -> None:
    bag = write_rosbag1(tmp_path / "euroc.bag", _euroc_spec())
    with AnyReader([bag]) as reader:
        assert {c.topic for c in reader.connections} == {"/cam0/image_raw", "/cam0/camera_info", "/vicon/firefly_sbx/firefly_sbx"}
        seqs: dict[str, list[int]] = {}
        for conn, log_ns, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == log_ns
            seqs.setdefault(conn.topic, []).append(msg.header.seq)
            if conn.topic == "/cam0/camera_info":
                assert np.allclose(msg.D[:4], SMALL_EUROC.distortion)
    assert all(s == list(range(len(s))) for s in seqs.values())


@pytest.mark.parametrize(("writer", "codec"), [("rosbag2", "png"), ("rosbag2", "jpeg"), ("rosbag1", "png")])
def test_compressed_images_on_the_compressed_topic(tmp_path: Path, euroc_dir: Path, writer: str, codec: str) -> None:
    """``compressed=``: CompressedImage of the rendered pixels on ``/cam0/image_raw/compressed``, no raw Image."""
    if writer == "rosbag2":
        bag = write_rosbag2(tmp_path / "bag", _euroc_spec(), "euroc", "mcap", compressed=codec)
    else:
        bag = write_rosbag1(tmp_path / "euroc.bag", _euroc_spec(), compressed=codec)
    images = []
    with AnyReader([bag]) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert {t: c.msgtype for t, c in conns.items()} == {
            "/cam0/image_raw/compressed": "sensor_msgs/msg/CompressedImage",
            "/cam0/camera_info": "sensor_msgs/msg/CameraInfo",
            "/vicon/firefly_sbx/firefly_sbx": "geometry_msgs/msg/TransformStamped",
        }
        image_conn = conns["/cam0/image_raw/compressed"]
        assert image_conn.msgcount == N
        for conn, log_ns, raw in reader.messages(connections=[image_conn]):
            msg = reader.deserialize(raw, conn.msgtype)
            assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == log_ns
            assert msg.header.frame_id == "cam0" and msg.format == f"mono8; {codec} compressed "
            images.append((log_ns, compressed_image_to_numpy(msg)))
    for stamp, img in images:
        png = cv2.imread(str(euroc_dir / "cam0" / "data" / f"{stamp}.png"), cv2.IMREAD_UNCHANGED)
        assert img.dtype == np.uint8 and img.shape == png.shape
        diff = np.abs(img.astype(np.int16) - png.astype(np.int16))
        if codec == "png":
            assert not diff.any()  # lossless: the pixels of the EuRoC folder of the same spec
        else:
            assert 0 < diff.mean() < 2.5 and diff.max() <= 16


def test_unknown_image_compression_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"unknown image compression 'webp'; expected None \(raw Image\) or one of"):
        write_rosbag2(tmp_path / "bag", _euroc_spec(), compressed="webp")
    with pytest.raises(ValueError, match="unknown image compression 'jpg'"):
        write_rosbag1(tmp_path / "e.bag", _euroc_spec(), compressed="jpg")
    assert not any(tmp_path.iterdir())


FISHEYE = CameraSpec(376, 240, 160.0, 160.0, 187.5, 119.5, "equidistant", (-0.02, 0.01, -0.005, 0.001))


@pytest.mark.parametrize("cam", [SMALL_EUROC, FISHEYE], ids=["plumb_bob", "equidistant"])
def test_camera_info_distortion_matches_the_rendered_images(cam: CameraSpec) -> None:
    """Rectifying a distorted rendering with CameraModel(CameraInfo) gives the undistorted rendering."""
    from tartanvo_ros.synthetic.bags import _Msgs

    info = _Msgs(ros1=False).camera_info("/cam0/camera_info", cam, 0, "cam0")
    assert info.distortion_model == cam.distortion_model
    model = CameraModel.from_camera_info(info)
    scene = build_scene("room", 2)
    T = Sequence(_euroc_spec()).trajectory.pose(1.0)
    distorted = Renderer(scene, cam).render(T).radiance
    straight_cam = CameraSpec(cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy)  # same K, no distortion
    straight = Renderer(scene, straight_cam).render(T).radiance
    rect = model.rectify_image(distorted)
    inner = (slice(30, cam.height - 30), slice(40, cam.width - 40))
    err = np.abs(rect[inner] - straight[inner])
    assert np.median(err) < 0.01 and np.mean(err) < 0.03
    assert np.mean(np.abs(distorted[inner] - straight[inner])) > 3 * np.mean(err)
    # a straight 3-D edge projects to a curve that CameraModel.undistort_points makes straight
    pts = np.stack([np.linspace(-1.5, 1.5, 40), np.full(40, -0.8), np.full(40, 2.0)], axis=1)
    px = cam.project(pts)
    und = model.undistort_points(px)
    curv = lambda p: np.abs(np.polyfit(p[:, 0], p[:, 1], 2)[0])  # noqa: E731
    assert curv(und) < 1e-9 and curv(px) > 1e-5
