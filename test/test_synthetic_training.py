"""Training pairs: shapes, conventions (TartanAir frame), flow consistent with the reported motion, shards."""
from __future__ import annotations

import numpy as np

from tartanvo_ros.geometry import R_TARTAN_OPTICAL
from tartanvo_ros.synthetic.camera import CameraSpec
from tartanvo_ros.synthetic.training import iter_shard_pairs, iter_training_pairs, write_training_shards

CAM = CameraSpec(160, 112, 80.0, 80.0, 80.0, 56.0)


def test_pairs_have_documented_layout_and_consistent_motion() -> None:
    pairs = list(iter_training_pairs(seed=4, n=4, camera=CAM, color=True))
    assert len(pairs) == 4
    for p in pairs:
        assert p["img1"].shape == (112, 160, 3) and p["img1"].dtype == np.uint8
        assert p["flow"].shape == (112, 160, 2) and p["flow"].dtype == np.float32
        assert p["valid"].dtype == np.bool_ and p["valid"].mean() > 0.3
        assert np.allclose(p["K"], [80.0, 80.0, 80.0, 56.0])
        T = p["T_cam1_cam2"]
        # TartanAir frame: x_t = z_opt, y_t = x_opt, z_t = y_opt
        assert np.allclose(p["motion_tartan"][:3, 3], T[[2, 0, 1], 3])
        assert np.allclose(p["motion_tartan"][:3, :3], R_TARTAN_OPTICAL @ T[:3, :3] @ R_TARTAN_OPTICAL.T)
        assert np.allclose(p["pose_tartan"][:3], p["motion_tartan"][:3, 3])
        # flow re-derived from depth1 and T_cam1_cam2 at a few valid pixels
        v, u = np.nonzero(p["valid"])
        for i in np.linspace(0, len(u) - 1, 5).astype(int):
            z = float(p["depth1"][v[i], u[i]])
            x1 = np.array([(u[i] - 80.0) / 80.0 * z, (v[i] - 56.0) / 80.0 * z, z, 1.0])
            x2 = np.linalg.inv(T) @ x1
            pix = [80.0 * x2[0] / x2[2] + 80.0, 80.0 * x2[1] / x2[2] + 56.0]
            assert np.allclose(pix, [u[i] + p["flow"][v[i], u[i], 0], v[i] + p["flow"][v[i], u[i], 1]], atol=1e-2)
    again = next(iter_training_pairs(seed=4, n=1, camera=CAM, color=True))
    assert np.array_equal(again["img1"], pairs[0]["img1"])


def test_shards_round_trip(tmp_path) -> None:
    paths = write_training_shards(tmp_path, seed=1, n=3, shard_size=2, camera=CAM)
    assert [p.name for p in paths] == ["shard_00000.npz", "shard_00001.npz"]
    back = list(iter_shard_pairs(paths))
    ref = list(iter_training_pairs(seed=1, n=3, camera=CAM))
    assert len(back) == 3
    for a, b in zip(back, ref):
        assert np.array_equal(a["flow"], b["flow"]) and np.array_equal(a["img2"], b["img2"])
        assert a["scene"] == b["scene"]
