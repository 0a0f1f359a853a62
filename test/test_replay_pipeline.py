"""The CLI running the real pipeline (random weights: plumbing only), its outputs, batch mode, offline == live."""
from __future__ import annotations

import json
import re

import numpy as np
import pytest

from replay_support import offset_args, random_checkpoint, recordings  # noqa: F401 - fixtures
from tartanvo_ros.evaluation.io import read_tum
from tartanvo_ros.replay.cli import main
from tartanvo_ros.synthetic.euroc import EUROC_T_BS_CAM0

OFFSET = [str(v) for v in offset_args(EUROC_T_BS_CAM0)]
REQUIRED_KEYS = (
    "ate_sim3_rmse_m", "ate_oracle_rmse_m", "rpe_trans_rmse_m", "rpe_rot_rmse_deg", "path_length_m",
    "frames_total", "frames_tracked", "runtime_s",
)


def _run(args: list[str]) -> int:
    return main([*args, "--quiet", "--threads", "1"])


@pytest.fixture(scope="module")
def offline_run(recordings, random_checkpoint, tmp_path_factory):
    out = tmp_path_factory.mktemp("offline") / "out"
    assert _run([str(recordings["mcap"]), "--out", str(out), "--checkpoint", str(random_checkpoint), "--gt-offset", *OFFSET,
                 "--max-frames", "10"]) == 0
    return out


def test_outputs_are_complete(offline_run):
    names = {p.name for p in offline_run.iterdir()}
    assert names == {"estimate_tum.txt", "groundtruth_tum.txt", "metrics.json", "summary.md", "trajectory.png", "bag"}
    metrics = json.loads((offline_run / "metrics.json").read_text())
    for key in REQUIRED_KEYS:
        assert isinstance(metrics[key], (int, float)), key
    assert metrics["frames_total"] == metrics["frames_tracked"] == 10
    assert metrics["run"]["mode"] == "offline (in-process pipeline)"
    assert "random init (test)" in metrics["run"]["checkpoint"]
    summary = (offline_run / "summary.md").read_text()
    assert re.search(r"^\| ATE RMSE, Sim\(3\) aligned \(m\) \| \d+\.\d{3} \|$", summary, re.MULTILINE)
    assert (offline_run / "trajectory.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in offline_run.parent.iterdir() if p.name.startswith(".")]  # no staging left behind


def test_output_bag_holds_odometry_and_ground_truth(offline_run):
    from rosbags.highlevel import AnyReader

    with AnyReader([offline_run / "bag"]) as reader:
        counts = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        odom = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages([c for c in reader.connections
                                                                                        if c.topic == "/tartanvo/odom"])]
    assert counts == {
        "/tartanvo/odom": ("nav_msgs/msg/Odometry", 10),
        "/tartanvo/odom_aligned": ("nav_msgs/msg/Odometry", 10),
        "/groundtruth/odom": ("nav_msgs/msg/Odometry", 10),
    }
    assert (odom[0].header.frame_id, odom[0].child_frame_id) == ("odom", "base_link")
    # unit steps along the camera's motion: the base_link odometry moves ~1 unit per frame
    p = np.array([[m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z] for m in odom])
    np.testing.assert_allclose(np.linalg.norm(np.diff(p, axis=0), axis=1), 1.0, atol=1e-9)


def test_ate_agrees_with_evo_on_the_written_files(offline_run):
    from evo.core import metrics as evo_metrics
    from evo.tools import file_interface

    ref = file_interface.read_tum_trajectory_file(str(offline_run / "groundtruth_tum.txt"))
    est = file_interface.read_tum_trajectory_file(str(offline_run / "estimate_tum.txt"))
    est.align(ref, correct_scale=True)
    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    ours = json.loads((offline_run / "metrics.json").read_text())["ate_sim3_rmse_m"]
    assert ape.get_statistic(evo_metrics.StatisticsType.rmse) == pytest.approx(ours, rel=1e-6, abs=1e-9)


def test_scoring_the_output_bag_reproduces_the_ate(offline_run, recordings, tmp_path):
    """Score mode on the Odometry topic of the results bag (base_link poses): same ATE after Sim(3)."""
    code = main(["score", str(offline_run / "bag"), "--est-topic", "/tartanvo/odom", "--gt", str(recordings["mcap"]),
                 "--gt-offset", *OFFSET, "--out", str(tmp_path / "s"), "--names", "bag", "--recording", "rec"])
    assert code == 0
    scored = json.loads((tmp_path / "s" / "rec" / "bag" / "metrics.json").read_text())
    replayed = json.loads((offline_run / "metrics.json").read_text())
    assert scored["ate_sim3_rmse_m"] == pytest.approx(replayed["ate_sim3_rmse_m"], rel=1e-6)


def test_batch_gives_one_table_over_recordings(recordings, random_checkpoint, tmp_path):
    out = tmp_path / "batch"
    code = _run(["batch", str(recordings["sqlite3"]), str(recordings["euroc_folder"]), "--out", str(out),
                 "--checkpoint", str(random_checkpoint), "--max-frames", "5", "--min-poses", "3", "--name", "rand"])
    assert code == 0
    table = (out / "comparison.md").read_text()
    assert "| system | bag_sqlite3 | euroc |" in table
    # the sqlite3 bag has body-frame Vicon without --gt-offset; both are scored, the row holds numbers
    assert re.search(r"^\| rand \| \*\*\d+\.\d+\*\* \| \*\*\d+\.\d+\*\* \|$", table, re.MULTILINE)
    for rec in ("bag_sqlite3", "euroc"):
        assert json.loads((out / rec / "metrics.json").read_text())["frames_total"] == 5


def test_batch_says_on_the_console_which_runs_the_table_marks_failed(recordings, random_checkpoint, tmp_path, capsys):
    out = tmp_path / "batch"
    assert _run(["batch", str(recordings["euroc_folder"]), "--out", str(out), "--checkpoint", str(random_checkpoint),
                 "--max-frames", "5", "--min-poses", "6", "--name", "rand"]) == 0
    captured = capsys.readouterr()
    assert "warning" not in captured.err  # a EuRoC folder's ground truth gets its T_BS: no body-frame warning
    line = next(line for line in captured.out.splitlines() if line.startswith(str(out / "euroc")))
    assert "ATE (Sim3)" in line and line.endswith("; comparison.md marks it x (too few poses: 5 < 6)"), line
    assert "x (too few poses: 5 < 6)" in (out / "comparison.md").read_text()
    assert _run(["batch", str(recordings["euroc_folder"]), "--out", str(out), "--checkpoint", str(random_checkpoint),
                 "--max-frames", "5", "--min-poses", "3", "--name", "rand"]) == 0
    assert "marks it x" not in capsys.readouterr().out


def test_offline_and_live_give_the_same_trajectory(recordings, random_checkpoint, offline_run, tmp_path, monkeypatch):
    """Live: the CLI spawns tartanvo_node, publishes each frame after the previous one was handled."""
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_DOMAIN_ID", "91")
    out = tmp_path / "live"
    assert _run([str(recordings["mcap"]), "--out", str(out), "--checkpoint", str(random_checkpoint), "--gt-offset", *OFFSET,
                 "--max-frames", "10", "--live"]) == 0
    live = read_tum(out / "estimate_tum.txt")
    offline = read_tum(offline_run / "estimate_tum.txt")
    np.testing.assert_array_equal(live.stamps_ns, offline.stamps_ns)
    np.testing.assert_allclose(live.poses, offline.poses, atol=1e-5)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["frames_dropped"] == 0 and metrics["frames_tracked"] == 10
    assert metrics["run"]["mode"] == "live (tartanvo_node, lockstep)"


def test_live_mode_reports_a_node_that_cannot_start(recordings, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_DOMAIN_ID", "92")
    broken = tmp_path / "broken.pt"
    broken.write_bytes(b"not a checkpoint")
    assert _run([str(recordings["mcap"]), "--out", str(tmp_path / "o"), "--checkpoint", str(broken), "--gt-offset", *OFFSET,
                 "--live"]) == 10
    err = capsys.readouterr().err.strip()
    assert err.startswith("tartanvo-replay: error: tartanvo_node exited with code 1") and "cannot load checkpoint" in err
    assert not (tmp_path / "o").exists()


def test_dis_preset_reaches_the_offline_model_and_the_live_node(recordings, random_checkpoint, tmp_path):
    from tartanvo_ros.replay.live import LiveConfig, node_command

    out = tmp_path / "sparse"
    assert _run([str(recordings["mcap"]), "--out", str(out), "--checkpoint", str(random_checkpoint), "--gt-offset", *OFFSET,
                 "--max-frames", "4", "--dis-preset", "balanced-sparse"]) == 0
    assert "matcher dis balanced-sparse" in json.loads((out / "metrics.json").read_text())["run"]["checkpoint"]
    command = node_command(LiveConfig(random_checkpoint, dis_preset="balanced-sparse"))
    assert "dis_preset:='balanced-sparse'" in command


def test_inference_backend_reaches_the_offline_session_and_the_live_node(recordings, random_checkpoint, tmp_path):
    from tartanvo_ros.replay.live import LiveConfig, node_command

    out = tmp_path / "torch"
    assert _run([str(recordings["mcap"]), "--out", str(out), "--checkpoint", str(random_checkpoint), "--gt-offset", *OFFSET,
                 "--max-frames", "4", "--inference-backend", "torch"]) == 0
    assert json.loads((out / "metrics.json").read_text())["run"]["inference_backend"] == "torch"
    assert "inference_backend:='torch'" in node_command(LiveConfig(random_checkpoint, inference_backend="torch"))


def test_live_result_puts_the_origin_on_the_frame_the_node_processed():
    from tartanvo_ros.replay.live import _result

    step = np.eye(4)
    step[0, 3] = 1.0
    result = _result([10, 20, 30, 40], {30: step, 40: step @ step}, 1.0, origin=1)
    assert np.isnan(result.T_odom_base[0]).all() and np.isnan(result.T_odom_base[3]).sum() == 0
    np.testing.assert_array_equal(result.T_odom_base[1:], [np.eye(4), step, step @ step])
    assert result.dropped_frames == 1 and result.frames_tracked == 3
    nothing = _result([10, 20], {}, 1.0, origin=None)  # the node dropped every frame
    assert nothing.frames_tracked == 0 and nothing.dropped_frames == 2


def test_live_waits_for_odometry_the_node_counted_before_the_odometry_arrived():
    """The node counts a frame after publishing its odometry, but the counters (``/diagnostics``) may arrive first:
    the recorder reports all odometry in only once it has as many messages as the node had published."""
    from types import SimpleNamespace

    from tartanvo_ros.replay.live import _Recorder

    def odom(stamp_ns: int) -> SimpleNamespace:
        pose = SimpleNamespace(position=SimpleNamespace(x=0.0, y=0.0, z=0.0), orientation=SimpleNamespace(x=0.0, y=0.0, z=0.0, w=1.0))
        return SimpleNamespace(header=SimpleNamespace(stamp=SimpleNamespace(sec=0, nanosec=stamp_ns)), pose=SimpleNamespace(pose=pose))

    def diagnostics(**counters: int) -> SimpleNamespace:
        values = [SimpleNamespace(key=k, value=str(v)) for k, v in counters.items()]
        return SimpleNamespace(status=[SimpleNamespace(name="tartanvo_node: visual odometry", values=values)])

    recorder = _Recorder()
    recorder.on_odom(odom(20))
    recorder.on_diagnostics(diagnostics(frames_processed=3, dropped_total=0, odometry_published=2))
    assert recorder.handled() == 3 and not recorder.all_odometry_arrived()
    recorder.on_odom(odom(30))
    assert recorder.all_odometry_arrived() and sorted(recorder.odom) == [20, 30]


def test_live_result_gives_a_frame_that_was_not_sent_no_pose_even_when_its_stamp_has_odometry():
    from tartanvo_ros.replay.live import _result

    step = np.eye(4)
    step[0, 3] = 1.0
    result = _result([10, 20, 20, 30], {20: step, 30: step @ step}, 1.0, origin=0, not_sent={2})
    np.testing.assert_array_equal(result.T_odom_base[[0, 1, 3]], [np.eye(4), step, step @ step])
    assert np.isnan(result.T_odom_base[2]).all()
    assert result.frames_rejected == 1 and result.dropped_frames == 0
    result.camera_trajectory()  # one pose per stamp: no duplicate-stamp error


def test_live_origin_is_the_first_frame_the_node_did_not_drop(recordings, random_checkpoint, monkeypatch):
    """The node drops frame 0 (its image does not match the CameraInfo): frame 1 is the odom origin, and the poses are
    those of an offline run from frame 1 (a pair's refinement also starts from the previous pair's motion, so the
    history matters)."""
    import dataclasses

    from tartanvo_ros.checkpoint import load_checkpoint
    from tartanvo_ros.pipeline import PipelineConfig, VOSession
    from tartanvo_ros.replay.live import LiveConfig, run_live
    from tartanvo_ros.replay.offline import PipelineMotion, run_offline
    from tartanvo_ros.replay.recording import BagRecording

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_DOMAIN_ID", "93")
    with BagRecording(recordings["mcap"]) as bag:
        frames = list(bag.frames("/cam0/image_raw", "/cam0/camera_info", False))[:10]
    frames[0] = dataclasses.replace(frames[0], image=frames[0].image[:-8], rectified=True)  # size mismatch: dropped
    result = run_live(iter(frames), LiveConfig(checkpoint=random_checkpoint))
    assert result.dropped_frames == 1 and result.frames_tracked == 9
    assert np.isnan(result.T_odom_base[0]).all()
    np.testing.assert_allclose(result.T_odom_base[1], np.eye(4))
    live = result.camera_trajectory()
    session = VOSession(load_checkpoint(random_checkpoint), PipelineConfig())
    offline = run_offline(iter(frames[1:]), PipelineMotion(session)).camera_trajectory()  # origin frame 1
    np.testing.assert_array_equal(live.stamps_ns, offline.stamps_ns)
    np.testing.assert_allclose(live.poses, offline.poses, atol=1e-5)


def test_live_does_not_send_a_repeated_stamp_and_matches_offline(recordings, random_checkpoint, monkeypatch):
    """A frame repeating the previous stamp is rejected in both modes; the other frames get the same poses."""
    import dataclasses

    from tartanvo_ros.checkpoint import load_checkpoint
    from tartanvo_ros.pipeline import PipelineConfig, VOSession
    from tartanvo_ros.replay.live import LiveConfig, run_live
    from tartanvo_ros.replay.offline import PipelineMotion, run_offline
    from tartanvo_ros.replay.recording import BagRecording

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_DOMAIN_ID", "94")
    with BagRecording(recordings["mcap"]) as bag:
        frames = list(bag.frames("/cam0/image_raw", "/cam0/camera_info", False))[:8]
    frames[4] = dataclasses.replace(frames[4], stamp_ns=frames[3].stamp_ns)
    offline = run_offline(iter(frames), PipelineMotion(VOSession(load_checkpoint(random_checkpoint), PipelineConfig())))
    live = run_live(iter(frames), LiveConfig(checkpoint=random_checkpoint))
    assert offline.frames_rejected == live.frames_rejected == 1 and live.dropped_frames == 0
    assert np.isnan(live.T_odom_base[4]).all() and live.frames_tracked == 7
    np.testing.assert_allclose(live.T_odom_base[[0, 1, 2, 3, 5, 6, 7]], offline.T_odom_base[[0, 1, 2, 3, 5, 6, 7]], atol=1e-5)
    np.testing.assert_array_equal(live.camera_trajectory().stamps_ns, offline.camera_trajectory().stamps_ns)
