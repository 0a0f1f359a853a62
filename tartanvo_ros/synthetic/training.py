"""Training pairs with exact optical flow and motion, as an in-memory generator and ``.npz`` shards.

Each pair is a dict of numpy arrays:

- ``img1``, ``img2``: (H, W) uint8 grey, or (H, W, 3) uint8 BGR with ``color=True``
- ``flow``: (H, W, 2) float32, pixels, from img1 to img2 (``pixel2 - pixel1``), 0 where invalid
- ``valid``: (H, W) bool, flow defined and not occluded
- ``depth1``: (H, W) float32, optical Z of frame 1 (metres)
- ``K``: (4,) float64 ``(fx, fy, cx, cy)`` pixels (undistorted pinhole cameras)
- ``T_cam1_cam2``: (4, 4) float64, pose of camera 2 in camera 1, ROS optical frames
- ``motion_tartan``: (4, 4) float64, the same motion in TartanAir's camera frame (x forward, y right,
  z down): ``T_t^-1 T_{t+1}`` as in the reference README
- ``pose_tartan``: (6,) float64 ``[tx, ty, tz, rx, ry, rz]`` of ``motion_tartan`` (metres, rotation
  vector in radians), the published network's output layout before its ``pose_std`` scaling
- ``scene``, ``trajectory``: the scene kind and trajectory kind (str)
"""
from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ..geometry import R_TARTAN_OPTICAL, change_basis, rotvec_from_matrix, se3_inverse
from .camera import CameraSpec
from .flow import exact_flow
from .render import Photometric, Renderer
from .scene import build_scene
from .trajectory import make_trajectory

SCENE_TRAJECTORIES = (("room", "mav"), ("room", "handheld"), ("corridor", "handheld"), ("outdoor", "car"))
"""(scene kind, trajectory kind) combinations drawn by :func:`iter_training_pairs`."""


def _random_photometric(rng: np.random.Generator) -> Photometric:
    return Photometric(
        gain=float(rng.uniform(0.6, 1.4)),
        read_noise=float(rng.uniform(0.002, 0.012)),
        shot_noise=float(rng.uniform(0.0, 0.02)),
        vignetting=float(rng.uniform(0.0, 0.4)),
        gamma=float(rng.uniform(0.8, 1.25)),
    )


def motion_in_tartan_frame(T_cam1_cam2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``T_cam1_cam2`` (optical frames) in TartanAir's frame: 4x4 and ``[t, rotvec]`` (6,)."""
    m = change_basis(T_cam1_cam2, R_TARTAN_OPTICAL)
    return m, np.concatenate([m[:3, 3], rotvec_from_matrix(m[:3, :3])])


def iter_training_pairs(
    seed: int,
    n: int,
    camera: CameraSpec | None = None,
    *,
    color: bool = False,
    max_gap: int = 3,
    frame_rate_hz: float = 10.0,
    scenes_per_kind: int = 2,
    focal_jitter: float = 0.0,
) -> Iterator[dict[str, Any]]:
    """Yield ``n`` training pairs (see the module docstring), deterministic from ``seed``.

    ``camera`` defaults to a 640x448 pinhole with fx = fy = 320 (TartanAir-like). Each pair draws a
    scene (``scenes_per_kind`` seeds per kind), a trajectory and a time, then a frame gap of 1 to
    ``max_gap`` frames at ``frame_rate_hz``, and random photometric settings (the same for both frames
    up to a small exposure change). ``focal_jitter`` (e.g. 0.2) scales the focal length by a random
    factor in ``[1 - j, 1 + j]`` per pair.
    """
    base = camera if camera is not None else CameraSpec(640, 448, 320.0, 320.0, 320.0, 224.0)
    if base.is_distorted:
        raise ValueError("training pairs need an undistorted camera (K is reported as a pinhole)")
    rng = np.random.default_rng(seed)
    scenes: dict[tuple[str, int], Any] = {}
    renderers: dict[tuple[str, int, float], Renderer] = {}
    for _ in range(n):
        kind, traj_kind = SCENE_TRAJECTORIES[int(rng.integers(len(SCENE_TRAJECTORIES)))]
        scene_seed = int(rng.integers(scenes_per_kind))
        key = (kind, scene_seed)
        if key not in scenes:
            scenes[key] = build_scene(kind, 1000 * scene_seed + 17)
        scene = scenes[key]
        f_scale = float(rng.uniform(1 - focal_jitter, 1 + focal_jitter)) if focal_jitter else 1.0
        f_scale = round(f_scale, 2)  # bounded number of cached renderers
        rkey = (kind, scene_seed, f_scale)
        if rkey not in renderers:
            cam = CameraSpec(base.width, base.height, base.fx * f_scale, base.fy * f_scale, base.cx, base.cy)
            renderers[rkey] = Renderer(scene, cam)
        renderer = renderers[rkey]
        cam = renderer.camera
        level = str(rng.choice(["easy", "medium", "difficult"]))
        duration = 40.0 if traj_kind == "car" else 60.0  # the street is 400 m long
        traj = make_trajectory(traj_kind, scene, int(rng.integers(1 << 31)), duration, level)
        t0 = float(rng.uniform(0.0, duration - 2.0))
        gap = int(rng.integers(1, max_gap + 1))
        T1, T2 = traj.pose(t0), traj.pose(t0 + gap / frame_rate_hz)
        a, b = renderer.render(T1), renderer.render(T2)
        photo = _random_photometric(rng)
        photo2 = Photometric(photo.gain * float(rng.uniform(0.93, 1.07)), photo.read_noise, photo.shot_noise,
                             photo.vignetting, photo.gamma)
        img1 = renderer.to_uint8(a.radiance, photo, rng)
        img2 = renderer.to_uint8(b.radiance, photo2, rng)
        if color:
            img1, img2 = renderer.colorize(img1, a.face), renderer.colorize(img2, b.face)
        flow, valid = exact_flow(cam, a.depth, T1, T2, b.depth)
        T_cam1_cam2 = se3_inverse(T1) @ T2
        motion, pose6 = motion_in_tartan_frame(T_cam1_cam2)
        yield {
            "img1": img1,
            "img2": img2,
            "flow": flow,
            "valid": valid,
            "depth1": a.depth,
            "K": np.array(cam.intrinsics, dtype=np.float64),
            "T_cam1_cam2": T_cam1_cam2,
            "motion_tartan": motion,
            "pose_tartan": pose6,
            "scene": kind,
            "trajectory": traj.kind,
        }


def write_training_shards(out_dir: str | Path, seed: int, n: int, shard_size: int = 64, **kwargs: Any) -> list[Path]:
    """Write ``n`` pairs of :func:`iter_training_pairs` as ``shard_00000.npz`` ... (arrays stacked per key).

    Returns the shard paths. ``kwargs`` go to :func:`iter_training_pairs`.
    """
    if shard_size <= 0:
        raise ValueError(f"shard_size must be positive, got {shard_size}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    batch: list[dict[str, Any]] = []

    def flush() -> None:
        path = out / f"shard_{len(paths):05d}.npz"
        arrays = {k: np.stack([np.asarray(p[k]) for p in batch]) for k in batch[0]}
        np.savez_compressed(path, **arrays)  # type: ignore[arg-type]  # numpy's stub confuses **kwds with allow_pickle
        paths.append(path)
        batch.clear()

    for pair in iter_training_pairs(seed, n, **kwargs):
        batch.append(pair)
        if len(batch) == shard_size:
            flush()
    if batch:
        flush()
    return paths


def iter_shard_pairs(paths: list[Path] | list[str]) -> Iterator[dict[str, Any]]:
    """Read pairs back from shards written by :func:`write_training_shards`, one dict per pair."""
    for path in paths:
        with np.load(path) as data:
            arrays = {k: data[k] for k in data.files}
        for i in range(len(arrays["img1"])):
            yield {k: (v[i].item() if v.dtype.kind == "U" else v[i]) for k, v in arrays.items()}


__all__ = ["SCENE_TRAJECTORIES", "iter_shard_pairs", "iter_training_pairs", "motion_in_tartan_frame", "write_training_shards"]
