"""Training pairs from the synthetic scenes: camera pairs with realistic motion, exact and DIS flow.

A sample is one camera pair of a scene: frame 1 at ``T_world_cam1``, frame 2 at ``T_world_cam1 @ T_c1_c2``
(optical frames), a pinhole camera ``Intrinsics`` of the 640x448 network image, and the flow at 1/4
resolution in pixels of that image. Motions come from the synthetic trajectories (EuRoC-like MAV flights
at 20 Hz, RealSense-like walks at 30 Hz, KITTI-like driving at 10 Hz, with frame strides 1..3) and from
two broad profiles: random 6-DoF motions (any direction, 3 mm..10 cm, up to 6 deg) and near-pure
rotations (<= 2 mm). Every random draw comes from the ``numpy.random.Generator`` passed in, so a
sample is a deterministic function of its generator's seed.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import cv2
import numpy as np
import numpy.typing as npt

from ..geometry import make_transform, matrix_from_rotvec
from ..network.matching import DIS_PRESETS
from ..preprocess import NET_HEIGHT, NET_WIDTH, Intrinsics
from ..synthetic.render import Photometric, Renderer
from ..synthetic.scene import Scene, build_scene
from ..synthetic.trajectory import Trajectory, make_trajectory
from .flow import F32, flow_from_depth, parallax_px, quarter_camera, render_camera

FloatArray = npt.NDArray[np.float64]

PROFILES = ("mav-easy", "mav-medium", "mav-difficult", "handheld", "car", "random", "rotation")
"""Motion profiles; ``car`` only in outdoor scenes."""
PROFILE_RATE_HZ = {"mav-easy": 20.0, "mav-medium": 20.0, "mav-difficult": 20.0, "handheld": 30.0, "car": 10.0}
STRIDE_CHOICES = (1, 1, 1, 1, 2, 2, 3)
"""Frame strides of trajectory pairs (mostly consecutive frames, some faster motions)."""
TRAJECTORY_SEEDS_PER_KIND = 3
TRAJECTORY_DURATION_S = {"car": 35.0}
"""Trajectory length (s) per profile (default 60 s; a car drive must fit the 400 m road)."""
MIN_VALID_FRACTION = 0.8
MIN_CLEARANCE_M = 0.15
MAX_TRIES = 50


@dataclass(frozen=True)
class DataConfig:
    """What pairs look like: scenes, camera intrinsics range and motion-profile mixture."""

    scenes: tuple[tuple[str, int], ...]
    """``(kind, seed)`` of each scene (``room``, ``corridor``, ``outdoor``); a split owns its scenes."""
    hfov_deg: tuple[float, float] = (70.0, 100.0)
    """Range of the horizontal field of view of the 640x448 base camera (before RCR)."""
    principal_jitter: float = 0.05
    """Principal point offset from the image centre, uniform in +-this fraction of width / height."""
    profile_weights: dict[str, float] = field(
        default_factory=lambda: {
            "mav-easy": 1.0, "mav-medium": 1.5, "mav-difficult": 1.5, "handheld": 2.0,
            "car": 1.0, "random": 2.0, "rotation": 1.0,
        }
    )
    dis_preset: str = "medium"

    def __post_init__(self) -> None:
        if not self.scenes:
            raise ValueError("DataConfig.scenes is empty")
        unknown = set(self.profile_weights) - set(PROFILES)
        if unknown:
            raise ValueError(f"unknown motion profile(s) {sorted(unknown)}; known: {PROFILES}")
        if not 10.0 <= self.hfov_deg[0] <= self.hfov_deg[1] < 170.0:
            raise ValueError(f"hfov_deg must be an increasing range within [10, 170) deg, got {self.hfov_deg}")
        if self.dis_preset not in DIS_PRESETS:
            raise ValueError(f"unknown DIS preset {self.dis_preset!r}; choose one of {sorted(DIS_PRESETS)}")


@dataclass
class PairSample:
    """One training pair: flow (2, 112, 160) px, validity, intrinsics, motion (optical frame) and parallax."""

    flow: F32
    valid: npt.NDArray[np.bool_]
    intrinsics: Intrinsics
    T_c1_c2: FloatArray
    parallax_px: float
    profile: str


@dataclass
class _SceneEntry:
    scene: Scene
    trajectories: dict[str, list[Trajectory]]


@functools.lru_cache(maxsize=64)
def cached_scene(kind: str, seed: int) -> Scene:
    """``build_scene(kind, seed)``, built once per process (scenes are not modified after building)."""
    return build_scene(kind, seed)


class SceneBank:
    """The scenes of one split, built once, with a few trajectories of every suitable kind per scene."""

    def __init__(self, config: DataConfig) -> None:
        self.config = config
        self.entries: list[_SceneEntry] = []
        for kind, seed in config.scenes:
            scene = cached_scene(kind, seed)
            trajs: dict[str, list[Trajectory]] = {}
            for profile in PROFILE_RATE_HZ:
                if (profile == "car") != (kind == "outdoor") and not (profile == "handheld" and kind == "outdoor"):
                    continue
                traj_kind, _, level = profile.partition("-")
                trajs[profile] = [
                    make_trajectory(traj_kind, scene, 1000 * seed + 10 * j + PROFILES.index(profile),
                                    TRAJECTORY_DURATION_S.get(profile, 60.0), level or "medium")
                    for j in range(TRAJECTORY_SEEDS_PER_KIND)
                ]
            self.entries.append(_SceneEntry(scene, trajs))
        names = [p for p, w in config.profile_weights.items() if w > 0]
        weights = np.array([config.profile_weights[p] for p in names], dtype=np.float64)
        self._profiles = names
        self._profile_p = weights / weights.sum()


def sample_intrinsics(rng: np.random.Generator, config: DataConfig) -> Intrinsics:
    """Base 640x448 pinhole camera: square pixels, random field of view and principal point."""
    hfov = math.radians(rng.uniform(*config.hfov_deg))
    f = 0.5 * NET_WIDTH / math.tan(hfov / 2.0)
    cx = (NET_WIDTH - 1) / 2.0 + rng.uniform(-1.0, 1.0) * config.principal_jitter * NET_WIDTH
    cy = (NET_HEIGHT - 1) / 2.0 + rng.uniform(-1.0, 1.0) * config.principal_jitter * NET_HEIGHT
    return Intrinsics(f, f, cx, cy, NET_WIDTH, NET_HEIGHT)


def _random_rotation(rng: np.random.Generator, max_deg: float, min_deg: float = 0.0) -> FloatArray:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return matrix_from_rotvec(axis * math.radians(rng.uniform(min_deg, max_deg)))


def _random_direction(rng: np.random.Generator) -> FloatArray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def sample_motion(rng: np.random.Generator, bank: SceneBank) -> "tuple[_SceneEntry, FloatArray, FloatArray, str]":
    """(scene entry, ``T_world_cam1``, ``T_c1_c2``, profile) with both cameras in free space."""
    for _ in range(MAX_TRIES):
        entry = bank.entries[int(rng.integers(len(bank.entries)))]
        profile = str(rng.choice(bank._profiles, p=bank._profile_p))
        if profile == "car" and "car" not in entry.trajectories:
            continue
        if profile in PROFILE_RATE_HZ:
            if profile not in entry.trajectories:
                continue
            traj = entry.trajectories[profile][int(rng.integers(TRAJECTORY_SEEDS_PER_KIND))]
            dt = int(rng.choice(STRIDE_CHOICES)) / PROFILE_RATE_HZ[profile]
            t0 = rng.uniform(0.0, traj.duration)
            T1, T2 = traj.poses([t0, t0 + dt])
            T_c1_c2 = np.linalg.inv(T1) @ T2
        else:
            source = entry.trajectories[str(rng.choice(sorted(entry.trajectories)))][0]
            T1 = source.pose(rng.uniform(0.0, source.duration))
            T1[:3, :3] = T1[:3, :3] @ _random_rotation(rng, 35.0)
            if profile == "rotation":
                t = _random_direction(rng) * rng.uniform(0.0, 0.002)
                R = _random_rotation(rng, 6.0, 0.3)
            else:
                scale = 5.0 if entry.scene.kind == "outdoor" else 1.0
                t = _random_direction(rng) * scale * math.exp(rng.uniform(math.log(0.003), math.log(0.1)))
                R = _random_rotation(rng, 6.0)
            T_c1_c2 = make_transform(R, t)
        T2 = T1 @ T_c1_c2
        scene = entry.scene
        if scene.clearance(T1[:3, 3]) >= MIN_CLEARANCE_M and scene.clearance(T2[:3, 3]) >= MIN_CLEARANCE_M:
            return entry, T1, T_c1_c2, profile
    raise RuntimeError(f"no pair with {MIN_CLEARANCE_M} m clearance found in {MAX_TRIES} tries")


def _exact_pair(rng: np.random.Generator, bank: SceneBank) -> "tuple[_SceneEntry, FloatArray, PairSample]":
    for _ in range(MAX_TRIES):
        entry, T1, T_c1_c2, profile = sample_motion(rng, bank)
        k = sample_intrinsics(rng, bank.config)
        depth, _, _ = Renderer(entry.scene, quarter_camera(k)).cast(T1)
        flow, valid = flow_from_depth(k, depth, T_c1_c2)
        if valid.mean() >= MIN_VALID_FRACTION:
            par = parallax_px(flow, k, T_c1_c2[:3, :3], valid)
            return entry, T1, PairSample(flow, valid, k, T_c1_c2, par, profile)
    raise RuntimeError(f"no pair with {MIN_VALID_FRACTION:.0%} valid flow found in {MAX_TRIES} tries")


def exact_sample(rng: np.random.Generator, bank: SceneBank) -> PairSample:
    """A pair with exact quarter-resolution flow (depth ray-cast at the cell centres)."""
    return _exact_pair(rng, bank)[2]


def _photometric(rng: np.random.Generator, gain: float) -> Photometric:
    return Photometric(gain=gain, read_noise=rng.uniform(0.002, 0.01), shot_noise=rng.uniform(0.005, 0.02),
                       vignetting=rng.uniform(0.0, 0.35))


def dis_flow_quarter(gray1: npt.NDArray[np.uint8], gray2: npt.NDArray[np.uint8], dis: cv2.DISOpticalFlow) -> F32:
    """DIS flow at full resolution, area-downscaled to 1/4: (2, H/4, W/4) in full-resolution pixels (as DISMatcher)."""
    full = dis.calc(gray1, gray2, None)
    h, w = gray1.shape
    quarter = cv2.resize(full, (w // 4, h // 4), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(quarter.transpose(2, 0, 1), dtype=np.float32)


def dis_sample(rng: np.random.Generator, bank: SceneBank, dis: cv2.DISOpticalFlow) -> "tuple[PairSample, F32]":
    """A pair whose flow is OpenCV DIS on the two rendered, noisy 640x448 images; also returns the exact flow."""
    entry, T1, exact = _exact_pair(rng, bank)
    renderer = Renderer(entry.scene, render_camera(exact.intrinsics))
    gain = rng.uniform(0.6, 1.4)
    images = []
    for T, g in ((T1, gain), (T1 @ exact.T_c1_c2, gain * rng.uniform(0.93, 1.07))):
        radiance = renderer.render(T).radiance
        images.append(renderer.to_uint8(radiance, _photometric(rng, g), rng))
    flow = dis_flow_quarter(images[0], images[1], dis)
    sample = PairSample(flow, exact.valid, exact.intrinsics, exact.T_c1_c2, exact.parallax_px, exact.profile)
    return sample, exact.flow
