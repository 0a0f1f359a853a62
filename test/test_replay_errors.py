"""Bad input: each case gives its specific error, a one-line message, its exit code, and no half-written output."""
from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from replay_support import camera_oracle, offset_args, random_checkpoint, recordings, small_euroc_spec  # noqa: F401
from tartanvo_ros.evaluation.io import read_tum, write_tum
from tartanvo_ros.evaluation.trajectory import Trajectory
from tartanvo_ros.geometry import make_transform
from tartanvo_ros.replay import results
from tartanvo_ros.replay.cli import main
from tartanvo_ros.replay.errors import (
    DegenerateTrajectoryError,
    GroundTruthError,
    LiveModeError,
    NoFramesError,
    NoOverlapError,
    NotEuRoCError,
    OutputError,
    RecordingError,
    TopicError,
    TrajectoryFileError,
    UsageError,
)
from tartanvo_ros.replay.harness import GroundTruthOptions, offline_runner, replay
from tartanvo_ros.replay.recording import BagRecording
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


def test_score_names_the_candidates_when_a_bag_has_several_pose_topics(recordings, tmp_path, capsys):
    spec = small_euroc_spec()
    replay(recordings["mcap"], tmp_path / "run", offline_runner(camera_oracle(spec)),
           gt=GroundTruthOptions(offset=EUROC_T_BS_CAM0))
    bag, gt = tmp_path / "run" / "bag", tmp_path / "run" / "groundtruth_tum.txt"
    line = _fails(["score", str(bag), "--gt", str(gt), "--out", str(tmp_path / "o")], TopicError.EXIT_CODE, capsys,
                  "3 topics could be the estimate", "/tartanvo/odom (nav_msgs/msg/Odometry", "/tartanvo/odom_aligned",
                  "/groundtruth/odom", "--est-topic")
    assert "no estimate topic found" not in line
    assert not (tmp_path / "o").exists()
    assert main(["score", str(bag), "--gt", str(gt), "--est-topic", "/tartanvo/odom", "--out", str(tmp_path / "o")]) == 0


def test_ground_truth_of_a_body_frame_without_an_offset_is_warned_about(recordings, random_checkpoint, tmp_path, capsys):
    """The Vicon poses are the MAV body's: without --gt-offset they are scored as camera poses, with one warning line
    (and a note in the summary); with the offset, no warning."""
    args = [str(recordings["mcap"]), "--checkpoint", str(random_checkpoint), "--max-frames", "8", "--threads", "1",
            "--quiet"]
    assert main([*args, "--out", str(tmp_path / "o")]) == 0
    warnings = [line for line in capsys.readouterr().err.splitlines() if "warning" in line]
    assert len(warnings) == 1 and warnings[0].startswith("tartanvo-replay: warning: "), warnings
    assert "frame 'vicon/firefly_sbx/firefly_sbx'" in warnings[0] and "--gt-offset" in warnings[0]
    assert "taken as camera poses: no --gt-offset" in (tmp_path / "o" / "summary.md").read_text()
    assert main([*args, "--gt-offset", *OFFSET, "--out", str(tmp_path / "o2")]) == 0
    assert "warning" not in capsys.readouterr().err
    assert "taken as camera poses" not in (tmp_path / "o2" / "summary.md").read_text()


def test_ground_truth_without_time_overlap(recordings, random_checkpoint, tmp_path, capsys):
    spec = small_euroc_spec()
    replay(recordings["mcap"], tmp_path / "run", offline_runner(camera_oracle(spec)),
           gt=GroundTruthOptions(offset=EUROC_T_BS_CAM0))
    gt = read_tum(tmp_path / "run" / "groundtruth_tum.txt")
    shifted = tmp_path / "shifted.tum"
    write_tum(shifted, Trajectory(gt.stamps_ns + 1000 * 10**9, gt.poses))
    out = tmp_path / "o"
    _fails([str(recordings["mcap"]), "--out", str(out), "--gt", str(shifted), "--checkpoint",
            str(random_checkpoint), "--max-frames", "3", "--threads", "1", "--quiet"],
           NoOverlapError.EXIT_CODE, capsys, "no time overlap", "ground truth 12 poses", f"the estimate is kept in {out}")
    assert {p.name for p in out.iterdir()} == {"estimate_tum.txt", "failure.json", "summary.md", "bag"}
    assert len(read_tum(out / "estimate_tum.txt")) == 3
    assert json.loads((out / "failure.json").read_text())["reason"].startswith("no time overlap")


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
    """Pipeline options that do not fit the model are a usage error (2), not a checkpoint problem (12); batch mode
    stops at the first recording instead of recording the same failure for each."""
    args = ["--checkpoint", str(random_checkpoint), "--precision", "bf16", "--gt-offset", *OFFSET, "--quiet"]
    _fails([str(recordings["mcap"]), "--out", str(tmp_path / "o"), *args], UsageError.EXIT_CODE, capsys,
           "precision 'bf16'", "DIS matcher has none")
    assert not (tmp_path / "o").exists()
    _fails(["batch", str(recordings["mcap"]), str(recordings["euroc_folder"]), "--out", str(tmp_path / "b"), *args],
           UsageError.EXIT_CODE, capsys, "precision 'bf16'")
    assert not (tmp_path / "b").exists()


@pytest.mark.parametrize("option", ["--gt-offset", "--est-offset"])
def test_a_malformed_offset_is_a_usage_error(tmp_path, capsys, option):
    gt = tmp_path / "gt.tum"
    gt.write_text("0 0 0 0 0 0 0 1\n")
    _fails(["score", str(gt), "--gt", str(gt), "--out", str(tmp_path / "o"), option, "0", "0", "0", "0", "0", "0", "0"],
           UsageError.EXIT_CODE, capsys, f"{option} quaternion [0.0, 0.0, 0.0, 0.0] has zero norm")
    assert not (tmp_path / "o").exists()


def _copy_bag(source: Path, target: Path, topic: str, edit) -> int:
    """Copy a ROS 2 bag to an mcap one; the ``n``-th (1-based) message of ``topic`` becomes ``edit(n, raw, msg_of,
    raw_of)`` (``msg_of(raw)`` deserialises, ``raw_of(msg)`` serialises). Returns the number of ``topic`` messages."""
    store = get_typestore(Stores.ROS2_JAZZY)
    with AnyReader([source], default_typestore=store) as reader, Writer(target, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        out = {c.id: writer.add_connection(c.topic, c.msgtype, typestore=store) for c in reader.connections}
        count = 0
        for connection, stamp, raw in reader.messages():
            if connection.topic == topic:
                count += 1
                raw = edit(count, raw, lambda r: reader.deserialize(r, connection.msgtype),
                           lambda m: store.serialize_cdr(m, connection.msgtype))
            writer.write(out[connection.id], stamp, raw)
    return count


def _copy_with_corrupt_images(source: Path, target: Path) -> None:
    """Copy a ROS 2 bag; image 4 gets bytes that do not deserialise, image 7 a data array of the wrong size."""

    def corrupt(n, raw, msg_of, raw_of):
        if n == 4:
            return b"\x00\x01\x00\x00garbage"
        if n == 7:
            msg = msg_of(raw)
            msg.data = msg.data[:-10]
            return raw_of(msg)
        return raw

    _copy_bag(source, target, "/cam0/image_raw", corrupt)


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


def _copy_with_camera_info_d(source: Path, target: Path, first_bad: int, last_bad: int = 10**9) -> int:
    """Copy a ROS 2 bag; its ``first_bad``-th to ``last_bad``-th CameraInfo (1-based) get an absurd D (k1 = 1e30:
    rectification maps every pixel outside the image). Returns the number of CameraInfo messages."""

    def absurd_d(n, raw, msg_of, raw_of):
        if not first_bad <= n <= last_bad:
            return raw
        msg = msg_of(raw)
        msg.d = np.array([1e30, 0.0, 0.0, 0.0, 0.0])
        return raw_of(msg)

    return _copy_bag(source, target, "/cam0/camera_info", absurd_d)


def test_camera_infos_whose_rectification_keeps_nothing_are_skipped_and_the_last_usable_one_stays(recordings, tmp_path, monkeypatch):
    from msg_adapters import camera as camera_module

    usable = camera_module.usable_camera_model
    bag = tmp_path / "bad_info"
    infos = _copy_with_camera_info_d(recordings["mcap"], bag, first_bad=3)
    spec = small_euroc_spec()
    metrics = replay(bag, tmp_path / "o", offline_runner(camera_oracle(spec)), gt=GroundTruthOptions(offset=EUROC_T_BS_CAM0))
    assert metrics["frames_total"] == metrics["frames_tracked"] == spec.n_frames  # every frame, rectified with info 1
    assert metrics["ate_sim3_rmse_m"] < 1e-6
    assert metrics["messages_skipped"] == infos - 2  # each refused CameraInfo is counted (and parsed only once)
    assert metrics["run"]["messages skipped"] == f"{infos - 2} ({infos - 2} unusable camera_info)"
    parsed = []
    monkeypatch.setattr(camera_module, "usable_camera_model", lambda msg, rectified: parsed.append(msg) or usable(msg, rectified))
    with BagRecording(bag) as recording:
        cameras = [frame.camera for frame in recording.frames("/cam0/image_raw", "/cam0/camera_info", rectified=False)]
    assert len(cameras) == spec.n_frames and all(c is cameras[0] for c in cameras)  # info 1's model, kept throughout
    assert len(parsed) == 2  # info 1 (its repeat is recognised) and info 3 (its repeats are refused unparsed)


def test_the_calibration_comes_back_after_refused_camera_infos_and_rectified_input_is_not_checked(recordings, tmp_path):
    bag = tmp_path / "bad_info"
    infos = _copy_with_camera_info_d(recordings["mcap"], bag, first_bad=3, last_bad=5)
    with BagRecording(bag) as recording:
        raw = list(recording.frames("/cam0/image_raw", "/cam0/camera_info", rectified=False))
        assert recording.skipped.total == 3  # infos 3-5; info 6 on is the first content again
        assert all(frame.camera.D[0] < 1.0 for frame in raw)
    with BagRecording(bag) as recording:  # already rectified images: D is never applied, so nothing is refused
        rect = list(recording.frames("/cam0/image_raw", "/cam0/camera_info", rectified=True))
        assert recording.skipped.total == 0
        assert sum(frame.camera.D[0] == 1e30 for frame in rect) >= 2 and len(rect) == len(raw) == infos


def test_a_camera_info_without_its_fields_is_skipped(recordings, monkeypatch):
    """A CameraInfo lacking fields (a hand-made bag) is counted as unusable and skipped, not a crash."""
    from types import SimpleNamespace

    real_messages = BagRecording.messages

    def messages(self, topics):
        infos = 0
        for topic, bag_ns, msg in real_messages(self, topics):
            if topic == "/cam0/camera_info":
                infos += 1
                if infos > 1 and len(topics) > 1:  # in the frames' read, not the first-camera one
                    msg = SimpleNamespace(width=752, height=480)
            yield topic, bag_ns, msg

    monkeypatch.setattr(BagRecording, "messages", messages)
    with BagRecording(recordings["mcap"]) as recording:
        frames = list(recording.frames("/cam0/image_raw", "/cam0/camera_info", rectified=False))
        assert len(frames) == small_euroc_spec().n_frames
        assert recording.skipped.total == len(frames) - 1 and "unusable camera_info" in recording.skipped.describe()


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


def _opens_but_fails_reading_images(bag: Path) -> bool:
    """True if rosbags opens ``bag`` but raises while reading its image messages (a mid-stream corruption)."""
    reader = AnyReader([bag])
    try:
        reader.open()
    except Exception:  # noqa: BLE001 - any failure to open: not the case wanted
        return False
    try:
        for _ in reader.messages(connections=[c for c in reader.connections if c.topic == "/cam0/image_raw"]):
            pass
    except Exception:  # noqa: BLE001 - whatever rosbags or its storage raises mid-stream
        return True
    finally:
        reader.close()
    return False


def _corrupt_mid_stream(bag: Path, target: Path) -> Path:
    """A copy of ``bag`` whose middle bytes are overwritten so that it opens but fails while reading images:
    the record header before an image (mcap, ROS 1) or a b-tree page header (sqlite3)."""
    storage = bag if bag.is_file() else next(p for p in bag.iterdir() if p.suffix in (".mcap", ".db3"))
    data = storage.read_bytes()
    with AnyReader([bag]) as reader:
        images = [raw for c, _, raw in reader.messages() if c.topic == "/cam0/image_raw"]
    pages = len(data) // 4096
    candidates = [(data.find(raw[:64]) - 32, 32) for raw in images[len(images) // 2:]]
    candidates += [(page * 4096, 16) for page in range(pages // 2, pages)]
    if not bag.is_file():
        target.mkdir()
        shutil.copy(bag / "metadata.yaml", target / "metadata.yaml")
    out = target.with_suffix(bag.suffix) if bag.is_file() else target / storage.name
    for offset, size in candidates:
        if offset > 0:
            corrupt = bytearray(data)
            corrupt[offset:offset + size] = b"\xff" * size
            out.write_bytes(bytes(corrupt))
            if _opens_but_fails_reading_images(out if bag.is_file() else target):
                return out if bag.is_file() else target
    pytest.fail(f"no mid-stream corruption of {bag} found")


@pytest.mark.parametrize("kind", ["mcap", "sqlite3", "ros1_leica"])
def test_bag_corrupt_mid_stream(recordings, tmp_path, capsys, kind):
    """rosbags' own ReaderError, apsw's CorruptError, OverflowError from mcap: a RecordingError naming the file."""
    bag = _corrupt_mid_stream(recordings[kind], tmp_path / "corrupt")
    with pytest.raises(RecordingError, match=r"is truncated or corrupt: reading .* failed after \d+ messages") as info:
        replay(bag, tmp_path / "o", offline_runner(camera_oracle(small_euroc_spec())))
    assert str(bag) in str(info.value)
    assert not (tmp_path / "o").exists()
    with BagRecording(bag) as recording:
        for read_span in (recording.log_time_span, recording.header_stamp_span):
            with pytest.raises(RecordingError, match="reading /cam0/image_raw failed"):
                read_span("/cam0/image_raw")
    est = tmp_path / "est.tum"
    est.write_text("0 0 0 0 0 0 0 1\n")
    offset = [] if kind == "ros1_leica" else ["--gt-offset", *OFFSET]  # Vicon: the body's poses; Leica: positions
    _fails(["score", str(est), "--gt", str(bag), *offset, "--out", str(tmp_path / "s")],
           RecordingError.EXIT_CODE, capsys, str(bag), "truncated or corrupt")
    assert not (tmp_path / "s").exists()


def test_stationary_replay_keeps_its_estimate_and_says_why_it_is_not_scored(recordings, tmp_path):
    """``--scale-m 0`` (or a stationary camera): Umeyama has nothing to align; the trajectory is still written."""
    out = tmp_path / "o"
    runner = offline_runner(camera_oracle(small_euroc_spec()), scale_m=0.0)
    with pytest.raises(DegenerateTrajectoryError, match="the estimate is stationary .* all at one point") as info:
        replay(recordings["mcap"], out, runner, gt=GroundTruthOptions(offset=EUROC_T_BS_CAM0))
    assert info.value.kept_output == out and f"the estimate is kept in {out}" in str(info.value)
    assert info.value.EXIT_CODE == NoOverlapError.EXIT_CODE
    assert {p.name for p in out.iterdir()} == {"estimate_tum.txt", "failure.json", "summary.md", "bag"}
    assert len(read_tum(out / "estimate_tum.txt")) == 12
    failure = json.loads((out / "failure.json").read_text())
    assert failure["reason"].startswith("cannot align the estimate to the ground truth: the estimate is stationary")
    assert failure["metrics"]["frames_tracked"] == 12 and failure["run"]["input"] == str(recordings["mcap"])
    assert "Not scored: cannot align" in (out / "summary.md").read_text()
    assert [p.name for p in tmp_path.iterdir()] == ["o"]  # no staging folder left


def test_stationary_replay_from_the_cli(recordings, random_checkpoint, tmp_path, capsys):
    out = tmp_path / "o"
    _fails([str(recordings["mcap"]), "--out", str(out), "--checkpoint", str(random_checkpoint), "--scale-m", "0",
            "--max-frames", "4", "--threads", "1", "--quiet", "--gt-offset", *OFFSET],
           NoOverlapError.EXIT_CODE, capsys, "cannot align", "stationary", "estimate is kept in")
    assert (out / "estimate_tum.txt").is_file() and (out / "failure.json").is_file()


def test_batch_records_degenerate_and_unscored_recordings(recordings, random_checkpoint, tmp_path):
    """One recording cannot be aligned (x, estimate kept), one has no ground truth (n/a): both in comparison.md."""
    no_gt = tmp_path / "no_gt"
    shutil.copytree(recordings["euroc_folder"], no_gt)
    (no_gt / "mav0" / "state_groundtruth_estimate0" / "data.csv").unlink()
    out = tmp_path / "batch"
    assert main(["batch", str(recordings["mcap"]), str(no_gt), "--out", str(out), "--checkpoint", str(random_checkpoint),
                 "--scale-m", "0", "--max-frames", "4", "--threads", "1", "--quiet", "--name", "still"]) == 0
    table = (out / "comparison.md").read_text()
    assert "| system | bag_mcap | no_gt |" in table
    row = next(line for line in table.splitlines() if line.startswith("| still |"))
    assert "x (cannot align the estimate to the ground truth: the estimate is stationary" in row, row
    assert row.endswith("| n/a (not scored) |"), row
    assert {"estimate_tum.txt", "failure.json"} <= {p.name for p in (out / "bag_mcap").iterdir()}
    assert json.loads((out / "no_gt" / "metrics.json").read_text())["frames_total"] == 4


def test_score_mode_records_a_degenerate_estimate_and_scores_the_rest(tmp_path, capsys):
    stamps = np.arange(60, dtype=np.int64) * 50_000_000
    t = stamps * 1e-9
    gt = Trajectory(stamps, np.array([make_transform(np.eye(3), [np.cos(s), np.sin(s), 0.1 * s]) for s in t]))
    write_tum(tmp_path / "gt.tum", gt)
    write_tum(tmp_path / "still.tum", Trajectory(stamps, np.tile(np.eye(4), (60, 1, 1))))
    write_tum(tmp_path / "good.tum", gt)
    out = tmp_path / "o"
    assert main(["score", str(tmp_path / "still.tum"), str(tmp_path / "good.tum"), "--gt", str(tmp_path / "gt.tum"),
                 "--out", str(out), "--min-poses", "3"]) == 0
    assert "gt/still: x (cannot align the estimate to the ground truth: the estimate is stationary" in capsys.readouterr().out
    assert json.loads((out / "gt" / "still" / "failure.json").read_text())["reason"].startswith("cannot align")
    assert json.loads((out / "gt" / "good" / "metrics.json").read_text())["ate_sim3_rmse_m"] < 1e-9
    table = (out / "comparison.md").read_text()
    assert "| still | x (cannot align the estimate to the ground truth: the estimate is stationary" in table


@pytest.mark.parametrize("args, fragment", [
    (["--max-frames", "-1"], "argument --max-frames: must be >= 1, got -1"),
    (["--max-frames", "0"], "argument --max-frames: must be >= 1, got 0"),
    (["--threads", "-2"], "argument --threads: must be >= 0, got -2"),
    (["--scale-m", "-1"], "argument --scale-m: must be a finite number >= 0, got -1"),
    (["--scale-m", "nan"], "argument --scale-m: must be a finite number >= 0, got nan"),
    (["--max-gap", "-0.1"], "argument --max-gap: must be a finite number >= 0, got -0.1"),
    (["--t-max-diff", "inf"], "argument --t-max-diff: must be a finite number >= 0, got inf"),
])
def test_bad_numbers_are_usage_errors_before_anything_is_loaded(recordings, tmp_path, capsys, args, fragment):
    """argparse rejects them (exit 2, its usage message): no traceback, no model load (the checkpoint does not exist)."""
    with pytest.raises(SystemExit) as info:
        main([str(recordings["mcap"]), "--out", str(tmp_path / "o"), "--checkpoint", str(tmp_path / "none.pt"), *args])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert fragment in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_score_rejects_a_negative_max_gap(tmp_path, capsys):
    gt = tmp_path / "gt.tum"
    gt.write_text("0 0 0 0 0 0 0 1\n")
    with pytest.raises(SystemExit) as info:
        main(["score", str(gt), "--gt", str(gt), "--out", str(tmp_path / "o"), "--max-gap", "-1"])
    assert info.value.code == 2 and "argument --max-gap: must be a finite number >= 0" in capsys.readouterr().err


def test_nanosecond_stamps_in_a_tum_file(tmp_path, capsys):
    gt = tmp_path / "gt.tum"
    gt.write_text("1403715523.912143104 0 0 0 0 0 0 1\n")
    est = tmp_path / "est.tum"
    est.write_text("1403715523912143104 0 0 0 0 0 0 1\n")
    _fails(["score", str(est), "--gt", str(gt), "--out", str(tmp_path / "o")], TrajectoryFileError.EXIT_CODE, capsys,
           "est.tum:1: time 1403715523912143104 s is out of range", "looks like nanoseconds")
    _fails(["score", str(gt), "--gt", str(est), "--out", str(tmp_path / "o")], GroundTruthError.EXIT_CODE, capsys,
           "looks like nanoseconds")
    assert not (tmp_path / "o").exists()


def test_no_frames_names_why_they_were_skipped(recordings, tmp_path):
    folder = tmp_path / "unreadable"
    shutil.copytree(recordings["euroc_folder"], folder)
    for png in (folder / "mav0" / "cam0" / "data").iterdir():
        png.write_bytes(b"not a png")
    with pytest.raises(NoFramesError, match=r"no usable image frame; messages skipped: 12 \(12 missing or unreadable png\)"):
        replay(folder, tmp_path / "o", offline_runner(camera_oracle(small_euroc_spec())))
    assert not (tmp_path / "o").exists()


def _reflected_T_BS(text: str) -> str:
    """T_BS with the first column of its rotation negated: still orthonormal, determinant -1."""
    data = np.array(EUROC_T_BS_CAM0)
    data[:3, 0] *= -1
    return re.sub(r"data: \[[^\]]*\]", "data: [" + ", ".join(repr(float(v)) for v in data.reshape(-1)) + "]", text, count=1)


SENSOR_YAML_EDITS = [  # (case, pattern, replacement, fragment of the error) on the synthetic cam0/sensor.yaml
    ("omni", r"camera_model: pinhole", "camera_model: omni", "camera_model 'omni' is not supported"),
    ("no_camera_model", r"camera_model: pinhole\n", "", "camera_model missing"),
    ("8_coefficients", r"distortion_coefficients: \[(.*)\]", r"distortion_coefficients: [\1, 0.001, 0.0, 0.0, 0.0]",
     "'radial-tangential' needs 4 or 5 distortion_coefficients, got 8"),
    ("3_coefficients", r"distortion_coefficients: \[([^,]*), ([^,]*), ([^,]*), ([^,]*)\]",
     r"distortion_coefficients: [\1, \2, \3]", "'radial-tangential' needs 4 or 5 distortion_coefficients, got 3"),
    ("no_coefficients", r"distortion_coefficients: .*\n", "",
     "distortion_coefficients missing for distortion_model 'radial-tangential'"),
    ("equidistant_5", r"distortion_model: radial-tangential\ndistortion_coefficients: \[(.*)\]",
     r"distortion_model: equidistant\ndistortion_coefficients: [\1, 0.0]",
     "'equidistant' needs 4 distortion_coefficients, got 5"),
    ("no_distortion_model", r"distortion_model: radial-tangential\n", "", "distortion_model missing"),
    ("none_with_coefficients", r"distortion_model: radial-tangential", "distortion_model: none",
     "distortion_model 'none' with non-zero distortion_coefficients"),
    ("reflection", None, None, "T_BS rotation has determinant -1"),
    ("absurd_k1", r"distortion_coefficients: \[[^,]*,", "distortion_coefficients: [1.0e+30,",
     "unusable camera calibration (rectifying with this CameraInfo keeps only 0.0 % of each image"),
]


@pytest.mark.parametrize(("case", "pattern", "replacement", "fragment"), SENSOR_YAML_EDITS, ids=[e[0] for e in SENSOR_YAML_EDITS])
def test_bad_sensor_yaml_is_rejected_naming_file_and_field(recordings, tmp_path, capsys, case, pattern, replacement, fragment):
    folder = tmp_path / "euroc"
    shutil.copytree(recordings["euroc_folder"], folder)
    yaml_path = folder / "mav0" / "cam0" / "sensor.yaml"
    text = yaml_path.read_text()
    edited = _reflected_T_BS(text) if pattern is None else re.sub(pattern, replacement, text, count=1)
    assert edited != text, case
    yaml_path.write_text(edited)
    _fails([str(folder), "--out", str(tmp_path / "o")], NotEuRoCError.EXIT_CODE, capsys, str(yaml_path), fragment)
    assert not (tmp_path / "o").exists()


def test_sensor_yaml_without_distortion_is_accepted(recordings, tmp_path):
    """distortion_model none: the coefficients may be left out (or all zero)."""
    from tartanvo_ros.replay.recording import EuRoCRecording

    folder = tmp_path / "euroc"
    shutil.copytree(recordings["euroc_folder"], folder)
    yaml_path = folder / "mav0" / "cam0" / "sensor.yaml"
    lines = [line for line in yaml_path.read_text().splitlines() if not line.startswith("distortion_")]
    yaml_path.write_text("\n".join([*lines, "distortion_model: none", ""]))
    with EuRoCRecording(folder) as recording:
        assert not recording.camera.is_distorted


def test_batch_goes_on_after_a_folder_it_must_not_replace(recordings, random_checkpoint, tmp_path, capsys):
    """An OutputError (the recording's folder is not a results folder) is reported; that folder is left alone and
    the other recordings are still replayed."""
    out = tmp_path / "batch"
    foreign = out / "bag_mcap"
    foreign.mkdir(parents=True)
    (foreign / "notes.txt").write_text("mine")
    (out / "comparison.md").write_text("# Comparison\n")  # of an earlier batch
    assert main(["batch", str(recordings["mcap"]), str(recordings["euroc_folder"]), "--out", str(out), "--checkpoint",
                 str(random_checkpoint), "--max-frames", "4", "--threads", "1", "--quiet", "--name", "rand"]) == 0
    assert "bag_mcap: refusing to replace" in capsys.readouterr().err
    assert [p.name for p in foreign.iterdir()] == ["notes.txt"] and (foreign / "notes.txt").read_text() == "mine"
    assert json.loads((out / "euroc" / "metrics.json").read_text())["frames_total"] == 4
    row = next(line for line in (out / "comparison.md").read_text().splitlines() if line.startswith("| rand |"))
    assert "refusing to replace" in row, row


def test_staged_results_folder_follows_the_umask_and_a_failed_write_keeps_the_previous_results(tmp_path):
    import os

    from tartanvo_ros.replay.errors import OutputError
    from tartanvo_ros.replay.results import staged_dir

    out = tmp_path / "out"
    old_mask = os.umask(0o022)
    try:
        with staged_dir(out) as stage:
            (stage / "metrics.json").write_text("{}")
    finally:
        os.umask(old_mask)
    assert out.stat().st_mode & 0o777 == 0o755  # not mkdtemp's 0700
    with pytest.raises(OutputError, match="cannot write the results"):
        with staged_dir(out) as stage:
            (stage / "metrics.json").write_text('{"new": 1}')
            raise OSError(28, "No space left on device")
    assert (out / "metrics.json").read_text() == "{}"
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no stage left behind


@pytest.mark.parametrize("name, text, fragment", [("metrics.json", "{trunc", "Expecting property name"),
                                                  ("failure.json", "{}", "no 'reason'")])
def test_an_unreadable_result_in_the_comparison_folder_is_an_output_error(tmp_path, name, text, fragment):
    from tartanvo_ros.replay.compare import collect_results
    from tartanvo_ros.replay.errors import OutputError

    folder = tmp_path / "rec" / "sys"
    folder.mkdir(parents=True)
    (folder / name).write_text(text)
    with pytest.raises(OutputError, match=re.escape(str(folder / name)) + ".*" + fragment):
        collect_results(tmp_path)


def test_a_device_this_machine_lacks_is_a_usage_error(recordings, random_checkpoint, tmp_path, capsys, monkeypatch):
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    code = main([str(recordings["mcap"]), "--out", str(tmp_path / "o"), "--checkpoint", str(random_checkpoint),
                 "--gt-offset", *OFFSET, "--device", "cuda", "--quiet"])
    assert code == 2
    assert capsys.readouterr().err.strip().startswith("tartanvo-replay: error: device 'cuda' requested but torch")
    assert not (tmp_path / "o").exists()


def test_a_sensor_yaml_for_rectified_images_is_not_checked_for_rectification(recordings):
    """--camera-yaml on an image_rect topic: D is never applied, so an absurd one does not refuse the calibration."""
    from tartanvo_ros.replay.recording import euroc_camera_model, read_euroc_yaml

    path = recordings["euroc_folder"] / "mav0" / "cam0" / "sensor.yaml"
    sensor = read_euroc_yaml(path)
    sensor["distortion_coefficients"] = [1e30, 0.0, 0.0, 0.0]
    assert euroc_camera_model(sensor, path, rectified=True).D[0] == 1e30
    with pytest.raises(NotEuRoCError, match="keeps only 0.0 % of each image"):
        euroc_camera_model(sensor, path)
