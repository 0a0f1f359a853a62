"""Score mode (issue #5): trajectory formats in, the same outputs per estimate, comparison tables over recordings."""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from msg_adapters import pose_stamped_msg
from replay_support import offset_args, random_checkpoint, recordings, small_euroc_spec, write_recording  # noqa: F401
from rosbags.highlevel import AnyReader
from tartanvo_ros.evaluation.io import read_euroc_groundtruth, read_tum, write_kitti, write_tum
from tartanvo_ros.evaluation.report import format_value
from tartanvo_ros.evaluation.trajectory import Trajectory
from tartanvo_ros.geometry import make_transform, matrix_from_rotvec
from tartanvo_ros.replay.cli import main
from tartanvo_ros.replay.harness import GroundTruthOptions, image_span_ns, load_ground_truth
from tartanvo_ros.synthetic.euroc import EUROC_T_BS_CAM0

OFFSET = [str(v) for v in offset_args(EUROC_T_BS_CAM0)]
SYSTEMS = ("drifted_gt", "essential", "tartanvo", "ten_percent")
SCORED = SYSTEMS[:3]
"""Systems with a full trajectory (bold is decided among them); ``ten_percent`` must fail."""


def _metrics(folder: Path) -> dict:
    return json.loads((folder / "metrics.json").read_text())


def _smooth_trajectory(n: int = 120, start_ns: int = 0, rate_hz: float = 20.0) -> Trajectory:
    """A curved 3-D path with changing orientation, ``n`` poses at ``rate_hz`` from ``start_ns``."""
    t = np.arange(n) / rate_hz
    poses = np.array([make_transform(matrix_from_rotvec([0.1 * np.sin(s), 0.05 * s, 0.3 * s]),
                                     [np.cos(0.5 * s) * 2, np.sin(0.5 * s) * 2, 0.1 * s]) for s in t])
    return Trajectory(start_ns + np.round(t * 1e9).astype(np.int64), poses)


def _drifted(gt: Trajectory, yaw_rate: float, seed: int) -> Trajectory:
    """``gt`` with a known yaw drift (rad/s) and small noise: an estimate of known quality."""
    rng = np.random.default_rng(seed)
    t = (gt.stamps_ns - gt.stamps_ns[0]) * 1e-9
    poses = np.array([make_transform(matrix_from_rotvec([0, 0, yaw_rate * s]), rng.normal(0, 1e-3, 3)) @ T
                      for s, T in zip(t, gt.poses)])
    return Trajectory(gt.stamps_ns, poses)


def test_kitti_with_times_file_scores_as_tum(tmp_path):
    gt = _smooth_trajectory(start_ns=1_403_715_273_262_142_976)
    est = _drifted(gt, 0.02, seed=1)
    write_tum(tmp_path / "gt.tum", gt)
    write_tum(tmp_path / "est.tum", est)
    write_kitti(tmp_path / "est_kitti.txt", est, times_path=tmp_path / "times.txt")
    assert main(["score", str(tmp_path / "est.tum"), str(tmp_path / "est_kitti.txt"), "--times", str(tmp_path / "times.txt"),
                 "--names", "tum", "kitti", "--gt", str(tmp_path / "gt.tum"), "--out", str(tmp_path / "o")]) == 0
    tum, kitti = (_metrics(tmp_path / "o" / "gt" / name) for name in ("tum", "kitti"))
    assert tum["ate_sim3_rmse_m"] > 1e-3  # a real error, not a trivial zero
    for key in ("ate_sim3_rmse_m", "ate_oracle_rmse_m", "rpe_trans_rmse_m", "rpe_rot_rmse_deg", "frames_associated"):
        assert kitti[key] == pytest.approx(tum[key], rel=1e-9, abs=1e-12), key
    np.testing.assert_array_equal(read_tum(tmp_path / "o" / "gt" / "kitti" / "estimate_tum.txt").stamps_ns, gt.stamps_ns)


def test_kitti_with_a_frame_rate(tmp_path):
    gt = _smooth_trajectory(start_ns=0, rate_hz=10.0)
    write_tum(tmp_path / "gt.tum", gt)
    write_kitti(tmp_path / "est.txt", gt)
    assert main(["score", str(tmp_path / "est.txt"), "--rate-hz", "10", "--gt", str(tmp_path / "gt.tum"),
                 "--out", str(tmp_path / "o")]) == 0
    metrics = _metrics(tmp_path / "o" / "gt" / "est")
    assert metrics["frames_associated"] == 120 and metrics["ate_sim3_rmse_m"] < 1e-9


def test_euroc_csv_and_pose_stamped_topic(recordings, tmp_path):
    """The EuRoC ground-truth csv and a PoseStamped topic of a bag, each scored against the csv: zero."""
    csv = recordings["euroc_folder"] / "mav0" / "state_groundtruth_estimate0" / "data.csv"
    body = read_euroc_groundtruth(csv)
    store = get_typestore(Stores.ROS2_JAZZY)
    msgtype = "geometry_msgs/msg/PoseStamped"
    with Writer(tmp_path / "poses", version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection("/estimate/pose", msgtype, typestore=store)
        for stamp, pose in zip(body.stamps_ns, body.poses):
            msg = pose_stamped_msg(store.types[msgtype], pose, int(stamp), "world", namespace=store.types)
            writer.write(conn, int(stamp), store.serialize_cdr(msg, msgtype))
    assert main(["score", str(csv), str(tmp_path / "poses"), "--names", "csv", "bag", "--gt", str(csv),
                 "--out", str(tmp_path / "o"), "--recording", "euroc"]) == 0
    for name in ("csv", "bag"):
        metrics = _metrics(tmp_path / "o" / "euroc" / name)
        assert metrics["ate_sim3_rmse_m"] < 1e-9 and metrics["rpe_rot_rmse_deg"] < 1e-6
        assert metrics["frames_associated"] == len(body)


def test_smaller_drift_is_bold(tmp_path):
    gt = _smooth_trajectory()
    write_tum(tmp_path / "gt.tum", gt)
    for name, rate in (("small", 0.01), ("large", 0.05)):
        write_tum(tmp_path / f"{name}.tum", _drifted(gt, rate, seed=2))
    assert main(["score", str(tmp_path / "small.tum"), str(tmp_path / "large.tum"), "--gt", str(tmp_path / "gt.tum"),
                 "--out", str(tmp_path / "o")]) == 0
    table = (tmp_path / "o" / "comparison.md").read_text()
    ate = table.split("### ")[1]
    assert re.search(r"^\| small \| \*\*\d+\.\d+\*\* \|$", ate, re.MULTILINE), ate
    assert re.search(r"^\| large \| \d+\.\d+ \|$", ate, re.MULTILINE), ate


@pytest.fixture(scope="module")
def comparison(recordings, random_checkpoint, tmp_path_factory):
    """Two recordings x systems: the pipeline (random weights), the essential-matrix baseline on the same flow,
    the ground truth perturbed by a known yaw drift, and the ground truth of the first 10 % of the recording."""
    base = tmp_path_factory.mktemp("comparison")
    recs = {"recA": recordings["mcap"], "recB": write_recording("mcap", base / "b", small_euroc_spec(seed=1))}
    out = base / "scores"
    for rec, bag in recs.items():
        runs = {}
        for system, motion in (("tartanvo", "network"), ("essential", "essential")):
            runs[system] = base / rec / system
            assert main([str(bag), "--out", str(runs[system]), "--checkpoint", str(random_checkpoint), "--motion", motion,
                         "--gt-offset", *OFFSET, "--quiet", "--threads", "1"]) == 0
        gt = read_tum(runs["tartanvo"] / "groundtruth_tum.txt")
        tenth = base / rec / "ten_percent.tum"
        write_tum(tenth, _vicon_first_tenth(bag, gt))
        drifted = base / rec / "drifted_gt.tum"
        write_tum(drifted, _drifted(gt, 0.05, seed=3))
        ests = [str(drifted), str(runs["essential"] / "estimate_tum.txt"), str(runs["tartanvo"] / "estimate_tum.txt"),
                str(tenth)]
        assert len(gt) == 12
        assert main(["score", *ests, "--names", *SYSTEMS, "--gt", str(bag), "--gt-offset", *OFFSET, "--recording", rec,
                     "--out", str(out), "--min-poses", "5"]) == 0
    return out


def _vicon_first_tenth(bag: Path, images: Trajectory) -> Trajectory:
    """The camera ground truth (100 Hz Vicon @ T_BS) over the first 10 % of the images' span."""
    full = load_ground_truth(bag, None, GroundTruthOptions(offset=EUROC_T_BS_CAM0)).trajectory
    first, last = images.stamps_ns[0], images.stamps_ns[-1]
    return full.subset(np.flatnonzero((full.stamps_ns >= first) & (full.stamps_ns <= first + (last - first) // 10)))


def test_comparison_tables(comparison):
    text = (comparison / "comparison.md").read_text()
    blocks = text.split("### ")[1:]
    assert [b.splitlines()[0] for b in blocks] == [
        "ATE RMSE, Sim(3) aligned (m)", "ATE RMSE, oracle step scale + Sim(3) (m)",
        "RPE translation RMSE, 1 frame (m)", "RPE rotation RMSE, 1 frame (deg)",
    ]
    keys = ("ate_sim3_rmse_m", "ate_oracle_rmse_m", "rpe_trans_rmse_m", "rpe_rot_rmse_deg")
    for block, key in zip(blocks, keys):
        assert "| system | recA | recB |" in block
        rows = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:-1]]
                for line in block.splitlines() if line.startswith("| ") and not line.startswith(("| system", "| ---"))}
        assert list(rows) == sorted(SYSTEMS)  # folders are collected in name order
        for col, rec in enumerate(("recA", "recB")):
            cell = rows["ten_percent"][col]
            assert re.fullmatch(r"x \(too few poses: covers (9|10)% of the recording\)", cell), cell
            values = {s: _metrics(comparison / rec / s)[key] for s in SCORED}
            best = min(values, key=lambda s: float(format_value(key, values[s])))
            for system in SCORED:
                printed = format_value(key, values[system])
                bold = float(printed) == float(format_value(key, values[best]))
                assert rows[system][col] == (f"**{printed}**" if bold else printed), (key, rec, system)


def test_comparison_outputs_per_recording(comparison):
    for rec in ("recA", "recB"):
        assert (comparison / rec / "overlay.png").read_bytes()[:4] == b"\x89PNG"
        for system in SYSTEMS:
            names = {p.name for p in (comparison / rec / system).iterdir()}
            assert {"estimate_tum.txt", "groundtruth_tum.txt", "metrics.json", "summary.md", "trajectory.png", "bag"} <= names
        tenth = _metrics(comparison / rec / "ten_percent")
        assert tenth["coverage"] == pytest.approx(0.1, abs=0.02)
        assert tenth["ate_sim3_rmse_m"] < 1e-9  # its poses are right; it fails for covering too little


def _copy_with_shifted_log_times(source: Path, target: Path, shift_ns: int) -> None:
    """Copy a ROS 2 bag with every log (receive) time shifted by ``shift_ns``; header stamps unchanged."""
    store = get_typestore(Stores.ROS2_JAZZY)
    with AnyReader([source], default_typestore=store) as reader, Writer(target, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        out = {c.id: writer.add_connection(c.topic, c.msgtype, typestore=store) for c in reader.connections}
        for connection, stamp, raw in reader.messages():
            writer.write(out[connection.id], stamp + shift_ns, raw)


def test_coverage_uses_header_stamps_and_stays_within_one(recordings, tmp_path):
    """The recording's span comes from the image header stamps (as the estimates'), not the bag's log times; an
    estimate spanning more than the images covers 1.0 of them, not more."""
    shifted = tmp_path / "shifted"
    _copy_with_shifted_log_times(recordings["mcap"], shifted, 1000 * 10**9)
    images = np.array(small_euroc_spec().stamps_ns())
    assert image_span_ns(shifted) == image_span_ns(recordings["mcap"]) == (images[0], images[-1])
    full = load_ground_truth(recordings["mcap"], None, GroundTruthOptions(offset=EUROC_T_BS_CAM0)).trajectory
    assert full.stamps_ns[0] < images[0] and full.stamps_ns[-1] > images[-1]  # Vicon runs beyond the images
    half = full.subset(np.flatnonzero((full.stamps_ns >= images[0]) & (full.stamps_ns <= (images[0] + images[-1]) // 2)))
    write_tum(tmp_path / "full.tum", full)
    write_tum(tmp_path / "half.tum", half)
    for bag in (recordings["mcap"], shifted):
        out = tmp_path / f"o_{bag.name}"
        assert main(["score", str(tmp_path / "full.tum"), str(tmp_path / "half.tum"), "--gt", str(bag), "--gt-offset",
                     *OFFSET, "--recording", "rec", "--out", str(out), "--min-poses", "3"]) == 0
        assert _metrics(out / "rec" / "full")["coverage"] == 1.0
        assert _metrics(out / "rec" / "half")["coverage"] == pytest.approx(0.5, abs=0.03)


def _copy_with_zero_header_stamps(source: Path, target: Path) -> None:
    """Copy a ROS 2 bag with every message's header stamp set to 0 (log times kept)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    zero = store.types["builtin_interfaces/msg/Time"](sec=0, nanosec=0)
    with AnyReader([source], default_typestore=store) as reader, Writer(target, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        out = {c.id: writer.add_connection(c.topic, c.msgtype, typestore=store) for c in reader.connections}
        for connection, stamp, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            msg.header.stamp = zero
            writer.write(out[connection.id], stamp, store.serialize_cdr(msg, connection.msgtype))


def test_ground_truth_with_zero_header_stamps_falls_back_to_log_times(recordings, tmp_path):
    """As images do: a zero header stamp becomes the bag's log time (here equal to the original stamps)."""
    zeroed = tmp_path / "zeroed"
    _copy_with_zero_header_stamps(recordings["mcap"], zeroed)
    options = GroundTruthOptions(offset=EUROC_T_BS_CAM0)
    expected = load_ground_truth(recordings["mcap"], None, options).trajectory
    got = load_ground_truth(zeroed, None, options).trajectory
    np.testing.assert_array_equal(got.stamps_ns, expected.stamps_ns)
    np.testing.assert_allclose(got.poses, expected.poses, atol=1e-12)
    assert image_span_ns(zeroed) == image_span_ns(recordings["mcap"])


def test_node_odometry_is_scored_as_camera_poses_with_est_offset(tmp_path, capsys):
    """``/tartanvo/odom`` holds base_link poses: with the node's camera_to_base as --est-offset a perfect run scores
    RPE 0; without it the scorer warns (the rotated frame gives a wrong RPE that the alignment cannot absorb)."""
    from replay_support import camera_oracle
    from tartanvo_ros.replay.cli import NODE_DEFAULT_EST_OFFSET
    from tartanvo_ros.replay.harness import offline_runner, replay

    spec = small_euroc_spec(n_frames=30)
    rec = write_recording("euroc_folder", tmp_path, spec)
    assert replay(rec, tmp_path / "run", offline_runner(camera_oracle(spec)))["rpe_rot_rmse_deg"] < 1e-6
    common = ["score", str(tmp_path / "run" / "bag"), "--est-topic", "/tartanvo/odom", "--gt", str(rec), "--names", "odom",
              "--min-poses", "3"]
    assert main([*common, "--out", str(tmp_path / "raw")]) == 0
    assert "holds poses of frame 'base_link', not of the camera" in capsys.readouterr().err
    assert _metrics(tmp_path / "raw" / "euroc" / "odom")["rpe_rot_rmse_deg"] > 0.1
    offset = [str(v) for v in NODE_DEFAULT_EST_OFFSET]
    assert main([*common, "--out", str(tmp_path / "cam"), "--est-offset", *offset]) == 0
    assert "warning" not in capsys.readouterr().err
    metrics = _metrics(tmp_path / "cam" / "euroc" / "odom")
    assert metrics["rpe_rot_rmse_deg"] < 1e-6 and metrics["rpe_trans_rmse_m"] < 1e-6 and metrics["ate_se3_rmse_m"] < 1e-6


def test_est_offset_is_validated(tmp_path, capsys):
    gt = tmp_path / "gt.tum"
    write_tum(gt, _smooth_trajectory())
    assert main(["score", str(gt), "--gt", str(gt), "--out", str(tmp_path / "o"), "--est-offset", "0", "0", "0", "0", "0",
                 "0", "0"]) == 2  # a usage error
    assert "--est-offset quaternion" in capsys.readouterr().err


def test_score_warns_about_a_ground_truth_of_a_body_frame(tmp_path, capsys):
    """``/groundtruth/odom`` of a results bag holds base_link poses: scored against it without --gt-offset, one warning
    names the frame; an explicit offset (the identity: "these are camera poses") silences it."""
    from replay_support import camera_oracle
    from tartanvo_ros.replay.harness import offline_runner, replay

    spec = small_euroc_spec(n_frames=20)
    rec = write_recording("euroc_folder", tmp_path, spec)
    replay(rec, tmp_path / "run", offline_runner(camera_oracle(spec)))
    common = ["score", str(tmp_path / "run" / "estimate_tum.txt"), "--gt", str(tmp_path / "run" / "bag"),
              "--gt-topic", "/groundtruth/odom", "--names", "est", "--min-poses", "3"]
    assert main([*common, "--out", str(tmp_path / "a")]) == 0
    warnings = [line for line in capsys.readouterr().err.splitlines() if "warning" in line]
    assert len(warnings) == 1 and warnings[0].startswith("tartanvo-replay: warning: "), warnings
    assert "/groundtruth/odom holds poses of frame 'base_link'" in warnings[0] and "--gt-offset" in warnings[0]
    assert main([*common, "--out", str(tmp_path / "b"), "--gt-offset", "0", "0", "0", "0", "0", "0", "1"]) == 0
    assert "warning" not in capsys.readouterr().err


def test_cli_restores_the_warning_machinery(tmp_path, capsys):
    import warnings

    shown, filters = warnings.showwarning, list(warnings.filters)
    gt = tmp_path / "gt.tum"
    gt.write_text("0 0 0 0 0 0 0 1\n")
    main(["score", str(tmp_path / "missing.tum"), "--gt", str(gt), "--out", str(tmp_path / "o")])
    capsys.readouterr()
    assert warnings.showwarning is shown and warnings.filters == filters
