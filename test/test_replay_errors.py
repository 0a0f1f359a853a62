"""Bad input: each case gives its specific error, a one-line message, its exit code, and no half-written output."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from replay_support import camera_oracle, offset_args, random_checkpoint, recordings, small_euroc_spec  # noqa: F401
from tartanvo_ros.evaluation.io import read_tum, write_tum
from tartanvo_ros.evaluation.trajectory import Trajectory
from tartanvo_ros.replay import results
from tartanvo_ros.replay.cli import main
from tartanvo_ros.replay.errors import (
    GroundTruthError,
    LiveModeError,
    NoFramesError,
    NoOverlapError,
    NotEuRoCError,
    OutputError,
    RecordingError,
    TopicError,
    TrajectoryFileError,
)
from tartanvo_ros.replay.harness import GroundTruthOptions, offline_runner, replay
from tartanvo_ros.synthetic.euroc import EUROC_T_BS_CAM0

OFFSET = [str(v) for v in offset_args(EUROC_T_BS_CAM0)]


def _fails(args: list[str], code: int, capsys: pytest.CaptureFixture[str], *fragments: str) -> str:
    """Run the CLI, expect ``code`` and a single ``tartanvo-replay: error:`` line containing ``fragments``."""
    assert main(args) == code
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("tartanvo-replay: error: "), err
    assert "Traceback" not in err
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])
    return lines[0]


def test_exit_codes_are_distinct():
    classes = (RecordingError, NotEuRoCError, TopicError, GroundTruthError, NoOverlapError, TrajectoryFileError,
               OutputError, LiveModeError, NoFramesError)
    assert len({c.EXIT_CODE for c in classes}) == len(classes)
    assert all(c.EXIT_CODE not in (0, 1) for c in classes)


def test_missing_input(tmp_path, capsys):
    _fails([str(tmp_path / "nope.mcap"), "--out", str(tmp_path / "o")], RecordingError.EXIT_CODE, capsys, "not found")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("kind", ["mcap", "sqlite3", "ros1"])
def test_truncated_bag(recordings, tmp_path, capsys, kind):
    source = {
        "mcap": next(recordings["mcap"].glob("*.mcap")),
        "sqlite3": next(recordings["sqlite3"].glob("*.db3")),
        "ros1": recordings["ros1_leica"],
    }[kind]
    cut = tmp_path / f"cut{source.suffix}"
    data = source.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    _fails([str(cut), "--out", str(tmp_path / "o"), "--checkpoint", "unused.pt"], RecordingError.EXIT_CODE, capsys,
           str(cut))
    assert not (tmp_path / "o").exists()


def test_file_that_is_not_a_bag(tmp_path, capsys):
    fake = tmp_path / "notes.mcap"
    fake.write_text("not a bag\n")
    _fails([str(fake), "--list"], RecordingError.EXIT_CODE, capsys, "notes.mcap")


def test_folder_that_is_not_euroc(tmp_path, capsys):
    folder = tmp_path / "photos"
    (folder / "mav0").mkdir(parents=True)
    _fails([str(folder), "--out", str(tmp_path / "o")], NotEuRoCError.EXIT_CODE, capsys, "mav0/cam0/data.csv")


def test_missing_topic_lists_what_exists(recordings, tmp_path, capsys):
    _fails([str(recordings["mcap"]), "--out", str(tmp_path / "o"), "--image-topic", "/cam1/image_raw"],
           TopicError.EXIT_CODE, capsys, "/cam1/image_raw not found",
           "/cam0/image_raw (sensor_msgs/msg/Image, 12 msgs)", "/vicon/firefly_sbx/firefly_sbx")


def test_mistyped_topic(recordings, tmp_path, capsys):
    _fails([str(recordings["mcap"]), "--out", str(tmp_path / "o"), "--image-topic", "/cam0/camera_info"],
           TopicError.EXIT_CODE, capsys, "has type sensor_msgs/msg/CameraInfo")
    _fails([str(recordings["mcap"]), "--out", str(tmp_path / "o"), "--gt-topic", "/cam0/image_raw"],
           TopicError.EXIT_CODE, capsys, "has type sensor_msgs/msg/Image")


def test_bag_without_images(recordings, tmp_path, capsys):
    spec = small_euroc_spec()
    replay(recordings["mcap"], tmp_path / "run", offline_runner(camera_oracle(spec)),
           gt=GroundTruthOptions(offset=EUROC_T_BS_CAM0))
    _fails([str(tmp_path / "run" / "bag"), "--out", str(tmp_path / "o")], TopicError.EXIT_CODE, capsys,
           "no image topic found", "/tartanvo/odom (nav_msgs/msg/Odometry")


def test_ground_truth_without_time_overlap(recordings, random_checkpoint, tmp_path, capsys):
    spec = small_euroc_spec()
    replay(recordings["mcap"], tmp_path / "run", offline_runner(camera_oracle(spec)),
           gt=GroundTruthOptions(offset=EUROC_T_BS_CAM0))
    gt = read_tum(tmp_path / "run" / "groundtruth_tum.txt")
    shifted = tmp_path / "shifted.tum"
    write_tum(shifted, Trajectory(gt.stamps_ns + 1000 * 10**9, gt.poses))
    _fails([str(recordings["mcap"]), "--out", str(tmp_path / "o"), "--gt", str(shifted), "--checkpoint",
            str(random_checkpoint), "--max-frames", "3", "--threads", "1", "--quiet"],
           NoOverlapError.EXIT_CODE, capsys, "no time overlap", "ground truth 12 poses")
    assert not (tmp_path / "o").exists()


def test_unreadable_ground_truth_file(recordings, tmp_path, capsys):
    bad = tmp_path / "gt.txt"
    bad.write_text("1.0 2.0 3.0\n")
    _fails([str(recordings["mcap"]), "--out", str(tmp_path / "o"), "--gt", str(bad)], GroundTruthError.EXIT_CODE,
           capsys, "3 columns")


def test_missing_checkpoint(recordings, tmp_path, capsys):
    _fails([str(recordings["mcap"]), "--out", str(tmp_path / "o"), "--checkpoint", str(tmp_path / "none.pt"),
            "--gt-offset", *OFFSET], 12, capsys, "checkpoint file not found")
    assert not (tmp_path / "o").exists()


def test_bf16_with_a_dis_checkpoint_is_refused_before_reading(recordings, random_checkpoint, tmp_path, capsys):
    _fails([str(recordings["mcap"]), "--out", str(tmp_path / "o"), "--checkpoint", str(random_checkpoint),
            "--precision", "bf16", "--gt-offset", *OFFSET], 12, capsys, "precision 'bf16'", "DIS matcher has none")
    assert not (tmp_path / "o").exists()


def _copy_with_corrupt_images(source: Path, target: Path) -> None:
    """Copy a ROS 2 bag; image 4 gets bytes that do not deserialise, image 7 a data array of the wrong size."""
    store = get_typestore(Stores.ROS2_JAZZY)
    with AnyReader([source], default_typestore=store) as reader, Writer(target, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        out = {c.id: writer.add_connection(c.topic, c.msgtype, typestore=store) for c in reader.connections}
        images = 0
        for connection, stamp, raw in reader.messages():
            if connection.topic == "/cam0/image_raw":
                images += 1
                if images == 4:
                    raw = b"\x00\x01\x00\x00garbage"
                elif images == 7:
                    msg = reader.deserialize(raw, connection.msgtype)
                    msg.data = msg.data[:-10]
                    raw = store.serialize_cdr(msg, connection.msgtype)
            writer.write(out[connection.id], stamp, raw)


def test_partly_corrupt_bag_is_evaluated_and_skips_are_reported(recordings, tmp_path):
    corrupt = tmp_path / "corrupt"
    _copy_with_corrupt_images(recordings["mcap"], corrupt)
    spec = small_euroc_spec()
    metrics = replay(corrupt, tmp_path / "o", offline_runner(camera_oracle(spec)), gt=GroundTruthOptions(offset=EUROC_T_BS_CAM0))
    assert metrics["messages_skipped"] == 2
    assert metrics["frames_total"] == metrics["frames_tracked"] == 10
    assert metrics["ate_sim3_rmse_m"] < 1e-6
    assert metrics["run"]["messages skipped"] == "2 (1 undecodable /cam0/image_raw message, 1 undecodable image)"
    assert "messages skipped | 2 (" in (tmp_path / "o" / "summary.md").read_text()


def test_crash_while_writing_leaves_no_half_results(recordings, tmp_path, monkeypatch):
    spec = small_euroc_spec()
    out = tmp_path / "out"
    gt = GroundTruthOptions(offset=EUROC_T_BS_CAM0)
    replay(recordings["mcap"], out, offline_runner(camera_oracle(spec)), gt=gt)
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}

    def crash(*args: object, **kwargs: object) -> None:
        raise RuntimeError("disk full (simulated)")

    monkeypatch.setattr(results, "plot_evaluation", crash)
    with pytest.raises(RuntimeError, match="simulated"):
        replay(recordings["mcap"], out, offline_runner(camera_oracle(spec)), gt=gt, max_frames=5)
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before  # the previous run, intact
    assert json.loads((out / "metrics.json").read_text())["frames_total"] == 12
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no staging folder left
    with pytest.raises(RuntimeError, match="simulated"):
        replay(recordings["mcap"], tmp_path / "fresh", offline_runner(camera_oracle(spec)), gt=gt)
    assert not (tmp_path / "fresh").exists()


def test_refuses_to_replace_a_folder_that_is_not_a_results_folder(recordings, tmp_path, capsys):
    out = tmp_path / "thesis"
    out.mkdir()
    (out / "chapter1.tex").write_text("precious")
    _fails([str(recordings["mcap"]), "--out", str(out), "--gt-offset", *OFFSET], OutputError.EXIT_CODE, capsys,
           "refusing to replace")
    assert (out / "chapter1.tex").read_text() == "precious"


def test_score_kitti_without_times(tmp_path, capsys):
    kitti = tmp_path / "est.txt"
    kitti.write_text(" ".join(map(str, np.eye(4)[:3].ravel())) + "\n")
    gt = tmp_path / "gt.tum"
    gt.write_text("0 0 0 0 0 0 0 1\n")
    _fails(["score", str(kitti), "--gt", str(gt), "--out", str(tmp_path / "o")], TrajectoryFileError.EXIT_CODE, capsys,
           "KITTI", "--times")


def test_score_copes_with_a_missing_estimate(tmp_path, capsys):
    gt = tmp_path / "gt.tum"
    gt.write_text("0 0 0 0 0 0 0 1\n")
    _fails(["score", str(tmp_path / "missing.tum"), "--gt", str(gt), "--out", str(tmp_path / "o")],
           TrajectoryFileError.EXIT_CODE, capsys, "missing.tum")
    assert not (tmp_path / "o").exists()


def test_module_entry_point_exit_code_and_single_line(tmp_path):
    """``python -m tartanvo_ros.replay`` as a process: exit code of the error class, one stderr line."""
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-m", "tartanvo_ros.replay", str(tmp_path / "missing.bag"), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == RecordingError.EXIT_CODE
    assert done.stderr.splitlines() == [f"tartanvo-replay: error: input not found: {tmp_path / 'missing.bag'}"]
