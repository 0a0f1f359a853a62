"""File formats (TUM, KITTI, EuRoC csv), atomic writes and trajectory validation."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from evaluation_helpers import random_walk

from tartanvo_ros.evaluation.errors import StampRangeError
from tartanvo_ros.evaluation.io import (
    ns_to_seconds_str,
    read_euroc_groundtruth,
    read_kitti,
    read_tum,
    seconds_to_ns,
    write_json,
    write_kitti,
    write_tum,
)
from tartanvo_ros.evaluation.trajectory import Trajectory, finite_subset


def test_seconds_ns_round_trip_is_exact() -> None:
    assert seconds_to_ns("1403715523.912143104") == 1_403_715_523_912_143_104
    assert seconds_to_ns("1.403715524907143116e+09") == 1_403_715_524_907_143_116
    assert seconds_to_ns("0.000000e+00") == 0
    assert ns_to_seconds_str(1_403_715_523_912_143_104) == "1403715523.912143104"
    assert ns_to_seconds_str(-1_500_000_000) == "-1.500000000"
    with pytest.raises(ValueError, match="not a time"):
        seconds_to_ns("abc")


def test_tum_round_trip(tmp_path: Path) -> None:
    traj = random_walk(np.random.default_rng(1), 40)
    path = tmp_path / "a.tum"
    write_tum(path, traj)
    back = read_tum(path)
    np.testing.assert_array_equal(back.stamps_ns, traj.stamps_ns)
    np.testing.assert_allclose(back.poses, traj.poses, atol=1e-12)
    assert [p.name for p in tmp_path.iterdir()] == ["a.tum"]  # no temp file left behind


def test_kitti_with_times_file_round_trips_against_tum(tmp_path: Path) -> None:
    traj = random_walk(np.random.default_rng(2), 30)
    write_tum(tmp_path / "t.tum", traj)
    write_kitti(tmp_path / "poses.txt", traj, times_path=tmp_path / "times.txt")
    from_kitti = read_kitti(tmp_path / "poses.txt", times_path=tmp_path / "times.txt")
    from_tum = read_tum(tmp_path / "t.tum")
    np.testing.assert_array_equal(from_kitti.stamps_ns, from_tum.stamps_ns)
    np.testing.assert_allclose(from_kitti.poses, from_tum.poses, atol=1e-12)
    np.testing.assert_allclose(from_kitti.quat_xyzw, from_tum.quat_xyzw, atol=1e-12)


def test_kitti_devkit_style_times_and_rate(tmp_path: Path) -> None:
    (tmp_path / "poses.txt").write_text(
        "1.000000e+00 0.000000e+00 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00 "
        "0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00\n"
        "1 0 0 0.5 0 1 0 0 0 0 1 2.0\n"
    )
    (tmp_path / "times.txt").write_text("0.000000e+00\n1.036602e-01\n")
    traj = read_kitti(tmp_path / "poses.txt", times_path=tmp_path / "times.txt")
    np.testing.assert_array_equal(traj.stamps_ns, [0, 103_660_200])
    np.testing.assert_array_equal(traj.positions[1], [0.5, 0.0, 2.0])
    by_rate = read_kitti(tmp_path / "poses.txt", rate_hz=10.0, start_ns=5)
    np.testing.assert_array_equal(by_rate.stamps_ns, [5, 100_000_005])
    with pytest.raises(ValueError, match="exactly one of"):
        read_kitti(tmp_path / "poses.txt")
    (tmp_path / "short_times.txt").write_text("0.0\n")
    with pytest.raises(ValueError, match="1 times but .* 2 poses"):
        read_kitti(tmp_path / "poses.txt", times_path=tmp_path / "short_times.txt")


def test_euroc_groundtruth_is_wxyz(tmp_path: Path) -> None:
    path = tmp_path / "data.csv"
    # Header and layout of EuRoC state_groundtruth_estimate0/data.csv (velocity and bias columns shortened).
    path.write_text(
        "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], v_RS_R_x [m s^-1]\n"
        "1403715523912143104,0.1,0.2,0.3,0.7071067811865476,0.7071067811865476,0.0,0.0,0.0\n"
        "1403715523917143040,0.1,0.2,0.4,1.0,0.0,0.0,0.0,0.0\n"
    )
    traj = read_euroc_groundtruth(path)
    np.testing.assert_array_equal(traj.stamps_ns, [1_403_715_523_912_143_104, 1_403_715_523_917_143_040])
    np.testing.assert_allclose(traj.quat_xyzw[0], [np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5)])
    # 90 deg about x maps y to z.
    np.testing.assert_allclose(traj.poses[0, :3, :3] @ [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], atol=1e-15)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("1.0 0 0 0 0 0 0 1\n0.5 0 0 0 0 0 0 1\n", "not sorted: index 1"),
        ("1.0 0 0 0 0 0 0 1\n1.0 0 0 0 0 0 0 1\n", "duplicate stamp"),
        ("1.0 0 0 nan 0 0 0 1\n", "pose 0 is not finite"),
        ("1.0 0 0 0 0 0 0 2\n", "quaternion 0 .* has norm 2"),
        ("1.0 0 0 0 0 0 1\n", "expected 8 columns"),
    ],
)
def test_tum_validation_errors(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.tum"
    path.write_text(text)
    with pytest.raises(ValueError, match=message):
        read_tum(path)


def test_trajectory_rejects_non_rotation() -> None:
    poses = np.tile(np.eye(4), (2, 1, 1))
    poses[1, :3, :3] = np.diag([1.0, 1.0, -1.0])
    with pytest.raises(ValueError, match="pose 1 has no rotation matrix"):
        Trajectory(np.array([0, 1]), poses)
    with pytest.raises(ValueError, match="integer nanoseconds"):
        Trajectory(np.array([0.0, 1.0]), np.tile(np.eye(4), (2, 1, 1)))


def test_finite_subset_drops_lost_frames() -> None:
    poses = np.tile(np.eye(4), (4, 1, 1))
    poses[2, 0, 3] = np.nan
    traj, dropped = finite_subset(np.arange(4), poses)
    assert dropped == 1
    np.testing.assert_array_equal(traj.stamps_ns, [0, 1, 3])


def test_write_json_rejects_nan_and_is_atomic(tmp_path: Path) -> None:
    write_json(tmp_path / "m.json", {"a": 1.5, "b": None})
    assert (tmp_path / "m.json").read_text() == '{\n  "a": 1.5,\n  "b": null\n}\n'
    with pytest.raises(ValueError):
        write_json(tmp_path / "m.json", {"a": float("nan")})
    assert [p.name for p in tmp_path.iterdir()] == ["m.json"]


def test_out_of_range_stamps_name_the_line_and_nanoseconds(tmp_path: Path) -> None:
    """A TUM file with nanosecond stamps (or a KITTI times file, a EuRoC csv beyond int64) is refused clearly."""
    tum = tmp_path / "ns.tum"
    tum.write_text("1403715523.912143104 0 0 0 0 0 0 1\n1403715524912143104 0 0 0 0 0 0 1\n")
    with pytest.raises(StampRangeError, match=r"ns\.tum:2: time 1403715524912143104 s is out of range .*looks like nanoseconds"):
        read_tum(tum)
    with pytest.raises(StampRangeError, match="out of range") as info:
        seconds_to_ns("-1e12")
    assert "nanoseconds, but" not in str(info.value)  # far out, but not a plausible nanosecond stamp either
    (tmp_path / "poses.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n")
    (tmp_path / "times.txt").write_text("1.5e18\n")
    with pytest.raises(StampRangeError, match=r"times\.txt:1: .*looks like nanoseconds"):
        read_kitti(tmp_path / "poses.txt", times_path=tmp_path / "times.txt")
    csv = tmp_path / "data.csv"
    csv.write_text("#timestamp,x,y,z,qw,qx,qy,qz\n99999999999999999999,0,0,0,1,0,0,0\n")
    with pytest.raises(StampRangeError, match=r"data\.csv:2: timestamp 99999999999999999999 ns is out of range"):
        read_euroc_groundtruth(csv)
    assert isinstance(StampRangeError("x"), ValueError)
