"""Rendered image sequences (what a camera driver would publish) with their exact camera poses.

A :class:`SequenceSpec` fixes the scene, trajectory, camera, frame rate and photometric settings; the
frames are deterministic from ``seed``. Frame ``i`` has ``stamp_ns = start_ns + round(i * 1e9 / rate_hz)``
and trajectory time ``t_s = (stamp_ns - start_ns) / 1e9`` (mid-exposure). Exposure (gain) drifts
smoothly (auto-exposure-like, +-20 %), every frame gets fresh sensor noise, and ``blur_samples > 1``
averages that many renderings over ``exposure_s`` (motion blur).
"""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from .camera import CameraSpec, euroc_cam0
from .render import Photometric, Renderer
from .scene import Scene, build_scene
from .trajectory import Trajectory, make_trajectory

EUROC_START_NS = 1_403_715_273_262_142_976
"""Default first image stamp (ns): a 2014 epoch time like EuRoC's V1_01_easy."""


@dataclass(frozen=True)
class SequenceSpec:
    """What to render: scene kind/trajectory kind (and MAV level), camera, ``n_frames`` at ``rate_hz``."""

    scene_kind: str = "room"
    trajectory_kind: str = "mav"
    level: str = "medium"
    seed: int = 0
    n_frames: int = 100
    rate_hz: float = 20.0
    start_ns: int = EUROC_START_NS
    camera: CameraSpec = field(default_factory=euroc_cam0)
    photometric: Photometric = field(default_factory=Photometric)
    exposure_drift: float = 0.2
    blur_samples: int = 1
    exposure_s: float = 0.008

    def __post_init__(self) -> None:
        if self.n_frames <= 0 or self.rate_hz <= 0:
            raise ValueError(f"need n_frames > 0 and rate_hz > 0, got {self.n_frames}, {self.rate_hz}")
        if self.blur_samples < 1:
            raise ValueError(f"blur_samples must be >= 1, got {self.blur_samples}")

    @property
    def duration_s(self) -> float:
        """Time from the first to the last frame (s)."""
        return (self.n_frames - 1) / self.rate_hz

    def stamps_ns(self) -> list[int]:
        """Image stamps (ns)."""
        return [self.start_ns + round(i * 1e9 / self.rate_hz) for i in range(self.n_frames)]

    def time_s(self, stamp_ns: int) -> float:
        """Trajectory time (s) of a stamp (ns)."""
        return (stamp_ns - self.start_ns) / 1e9


@dataclass
class Frame:
    """One rendered image (mono8) with its stamp (ns) and exact pose ``T_world_cam`` (optical frame)."""

    stamp_ns: int
    image: npt.NDArray[np.uint8]
    T_world_cam: npt.NDArray[np.float64]
    depth: npt.NDArray[np.float32]


class Sequence:
    """Scene, trajectory and renderer of a :class:`SequenceSpec`; iterate :meth:`frames`."""

    def __init__(self, spec: SequenceSpec) -> None:
        self.spec = spec
        self.scene: Scene = build_scene(spec.scene_kind, spec.seed)
        self.trajectory: Trajectory = make_trajectory(
            spec.trajectory_kind, self.scene, spec.seed + 1, spec.duration_s + 2.0, spec.level
        )
        self.renderer = Renderer(self.scene, spec.camera)
        rng = np.random.default_rng(spec.seed + 2)
        self._gain_phase = rng.uniform(0, 2 * np.pi, 2)

    def gain(self, t_s: float) -> float:
        """Exposure gain at time ``t_s`` (smooth drift around the photometric gain)."""
        a = self.spec.exposure_drift
        drift = 0.6 * np.sin(0.35 * t_s + self._gain_phase[0]) + 0.4 * np.sin(1.1 * t_s + self._gain_phase[1])
        return float(self.spec.photometric.gain * (1.0 + a * drift))

    def frames(self) -> Iterator[Frame]:
        """Render every frame in order."""
        spec = self.spec
        rng = np.random.default_rng(spec.seed + 3)
        for stamp in spec.stamps_ns():
            t = spec.time_s(stamp)
            if spec.blur_samples > 1:
                offsets = np.linspace(-0.5, 0.5, spec.blur_samples) * spec.exposure_s
                res = self.renderer.render_radiance(list(self.trajectory.poses(t + offsets)))
            else:
                res = self.renderer.render(self.trajectory.pose(t))
            p = spec.photometric
            photo = Photometric(self.gain(t), p.read_noise, p.shot_noise, p.vignetting, p.gamma)
            yield Frame(stamp, self.renderer.to_uint8(res.radiance, photo, rng), self.trajectory.pose(t), res.depth)
