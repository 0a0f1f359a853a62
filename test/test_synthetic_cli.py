"""tartanvo-synth subcommands run and write what they announce (small sizes)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader

from tartanvo_ros.synthetic.cli import main
from tartanvo_ros.synthetic.preview import benchmark, flow_to_bgr
from tartanvo_ros.synthetic.camera import pinhole
from tartanvo_ros.synthetic.training import iter_shard_pairs


def test_sample_writes_a_euroc_folder(tmp_path: Path, capsys) -> None:
    assert main(["sample", "--out", str(tmp_path), "--frames", "3"]) == 0
    assert len(list((tmp_path / "mav0" / "cam0" / "data").glob("*.png"))) == 3
    assert (tmp_path / "mav0" / "state_groundtruth_estimate0" / "data.csv").is_file()
    assert "mav0" in capsys.readouterr().out


def test_sample_replaces_its_own_recording_whole_and_nothing_else(tmp_path: Path, capsys) -> None:
    """A rerun with fewer frames leaves no stale image; a mav0 that tartanvo-synth did not write is refused in one
    line; a failure while rendering leaves the previous recording as it was."""
    import pytest

    from tartanvo_ros.synthetic import euroc

    assert main(["sample", "--out", str(tmp_path), "--frames", "4"]) == 0
    assert main(["sample", "--out", str(tmp_path), "--frames", "2"]) == 0
    images = sorted((tmp_path / "mav0" / "cam0" / "data").glob("*.png"))
    assert len(images) == 2 and len((tmp_path / "mav0" / "cam0" / "data.csv").read_text().splitlines()) == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mav0"]  # no staging left behind
    before = {p: p.read_bytes() for p in (tmp_path / "mav0").rglob("*") if p.is_file()}
    with pytest.MonkeyPatch.context() as m:
        def fail(*args: object) -> None:
            raise OSError("disk full (simulated)")
        m.setattr(euroc, "body_poses", fail)
        assert main(["sample", "--out", str(tmp_path), "--frames", "3"]) == 1
    assert {p: p.read_bytes() for p in (tmp_path / "mav0").rglob("*") if p.is_file()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mav0"]
    foreign = tmp_path / "real"
    (foreign / "mav0" / "cam0").mkdir(parents=True)
    (foreign / "mav0" / "cam0" / "data.csv").write_text("#timestamp [ns],filename\n")
    capsys.readouterr()
    assert main(["sample", "--out", str(foreign), "--frames", "2"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "was not written by tartanvo-synth: not replaced" in err
    assert (foreign / "mav0" / "cam0" / "data.csv").is_file() and not (foreign / "mav0" / "cam0" / "data").exists()


def test_bag_and_training_subcommands(tmp_path: Path) -> None:
    assert main(["rosbag2", "--out", str(tmp_path / "rs"), "--profile", "realsense", "--storage", "sqlite3",
                 "--frames", "2", "--scale", "0.25"]) == 0
    with AnyReader([tmp_path / "rs"]) as reader:
        assert {c.topic for c in reader.connections} >= {"/camera/camera/infra1/image_rect_raw", "/camera/pose/sample"}
    assert main(["rosbag1", "--out", str(tmp_path / "e.bag"), "--frames", "2", "--scale", "0.25", "--gt", "leica"]) == 0
    assert (tmp_path / "e.bag").stat().st_size > 0
    assert main(["training", "--out", str(tmp_path / "tr"), "--n", "2", "--width", "96", "--height", "64",
                 "--focal", "48"]) == 0
    pairs = list(iter_shard_pairs(sorted((tmp_path / "tr").glob("*.npz"))))
    assert len(pairs) == 2 and pairs[0]["flow"].shape == (64, 96, 2)


def test_bag_subcommands_write_compressed_images(tmp_path: Path, capsys) -> None:
    assert main(["rosbag2", "--out", str(tmp_path / "rs"), "--profile", "realsense", "--compressed", "jpeg",
                 "--frames", "2", "--scale", "0.25"]) == 0
    assert main(["rosbag1", "--out", str(tmp_path / "e.bag"), "--compressed", "png", "--frames", "2", "--scale", "0.25"]) == 0
    out = capsys.readouterr().out
    assert "(realsense, mcap, jpeg-compressed images)" in out and "e.bag (png-compressed images)" in out
    for bag, topic, fmt in ((tmp_path / "rs", "/camera/camera/infra1/image_rect_raw", "mono8; jpeg compressed "),
                            (tmp_path / "e.bag", "/cam0/image_raw", "mono8; png compressed ")):
        with AnyReader([bag]) as reader:
            types = {c.topic: c.msgtype for c in reader.connections}
            assert types[f"{topic}/compressed"] == "sensor_msgs/msg/CompressedImage" and topic not in types
            conn = next(c for c in reader.connections if c.topic == f"{topic}/compressed")
            formats = {reader.deserialize(raw, c.msgtype).format for c, _, raw in reader.messages(connections=[conn])}
            assert conn.msgcount == 2 and formats == {fmt}


def test_benchmark_and_flow_picture() -> None:
    results = benchmark(frames=2, camera=pinhole(64, 48))
    assert [r.scene for r in results] == ["room", "corridor", "outdoor"]
    assert all(r.render_fps > 0 and r.full_fps <= r.render_fps for r in results)
    flow = np.zeros((4, 4, 2), np.float32)
    flow[..., 0] = 1.0
    valid = np.ones((4, 4), bool)
    valid[0, 0] = False
    pic = flow_to_bgr(flow, valid, 1.0)
    assert pic.shape == (4, 4, 3) and pic[0, 0].sum() == 0 and pic[1, 1].sum() > 0


def _camera_motion_direction(T_a: np.ndarray, T_b: np.ndarray) -> np.ndarray:
    """Unit direction of the camera's displacement from pose ``T_a`` to ``T_b``, in the frame of ``T_a``."""
    d = T_a[:3, :3].T @ (T_b[:3, 3] - T_a[:3, 3])
    return d / np.linalg.norm(d)


def test_bag_subcommands_print_the_ground_truth_offset_that_makes_it_camera_poses(tmp_path: Path, capsys) -> None:
    """The printed ``--gt-offset`` turns the bag's ground truth (body / T265 frame) into the camera's poses: exactly
    for the Vicon body, up to the T265-like reference's noise and drift for RealSense; the identity does not."""
    from tartanvo_ros.replay.harness import GroundTruthOptions, load_ground_truth
    from tartanvo_ros.replay.trajectories import parse_offset
    from tartanvo_ros.synthetic.bags import euroc_spec, realsense_spec
    from tartanvo_ros.synthetic.sequence import Sequence

    for profile, make in (("euroc", euroc_spec), ("realsense", realsense_spec)):
        bag = tmp_path / profile
        assert main(["rosbag2", "--out", str(bag), "--profile", profile, "--frames", "12", "--scale", "0.25",
                     "--seed", "5"]) == 0
        hint = [line for line in capsys.readouterr().out.splitlines() if line.startswith("replay: ")]
        assert len(hint) == 1 and f"tartanvo-replay {bag} --out RESULTS --gt-offset " in hint[0], hint
        offset = parse_offset([float(v) for v in hint[0].split("--gt-offset ")[1].split()])
        seq = Sequence(make(n_frames=12, seed=5))  # the trajectory does not depend on the camera's scale
        truth = seq.trajectory
        for T_G_C, expect_match in ((offset, True), (np.eye(4), False)):
            gt = load_ground_truth(bag, None, GroundTruthOptions(offset=T_G_C)).trajectory
            t0, t1 = (seq.spec.time_s(int(s)) for s in (gt.stamps_ns[0], gt.stamps_ns[-1]))
            cos = float(_camera_motion_direction(gt.poses[0], gt.poses[-1])
                        @ _camera_motion_direction(truth.pose(t0), truth.pose(t1)))
            angle_deg = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
            assert (angle_deg < 3.0) == expect_match, (profile, expect_match, angle_deg)
        if profile == "euroc":  # the Vicon body is exact: the offset gives the camera poses themselves
            gt = load_ground_truth(bag, None, GroundTruthOptions(offset=offset)).trajectory
            np.testing.assert_allclose(gt.poses[0], truth.pose(seq.spec.time_s(int(gt.stamps_ns[0]))), atol=1e-6)
    assert main(["rosbag1", "--out", str(tmp_path / "v.bag"), "--frames", "2", "--scale", "0.25"]) == 0
    assert f"replay: tartanvo-replay {tmp_path / 'v.bag'} --out RESULTS --gt-offset -0.0216401455 " in capsys.readouterr().out
    assert main(["rosbag1", "--out", str(tmp_path / "l.bag"), "--frames", "2", "--scale", "0.25", "--gt", "leica"]) == 0
    out = capsys.readouterr().out
    assert "position-only ground truth" in out and "--gt-offset" not in out
