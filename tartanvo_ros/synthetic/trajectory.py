"""Smooth 6-DoF camera trajectories that stay inside a scene's free space.

A trajectory gives ``T_world_cam`` (cam = ROS optical frame, world z up) at any time ``t`` (seconds,
continuous, also before 0 and after ``duration``), so ground truth can be sampled at any rate
without interpolation error. The body of the motion is a yaw-pitch-roll attitude (REP-103 body:
x forward, y left, z up; yaw about world z, pitch positive = looking down) and the optical frame is
attached with ``R_BASE_OPTICAL``.

Kinds:
- ``mav``: MAV-like flight in the scene's free box, EuRoC-like levels ``easy``, ``medium``,
  ``difficult`` (peak speed about 0.3 / 0.6 / 1.0 m/s, peak yaw rate about 20 / 45 / 90 deg/s).
- ``handheld``: a person walking the scene's loop (about 1.2 m/s) holding the camera: step bob,
  sway, look-around and hand shake (like a RealSense walk).
- ``car``: car-like forward motion along the scene's road (about 8 m/s), KITTI-like.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import numpy.typing as npt

from ..geometry import R_BASE_OPTICAL, rotvec_from_matrix
from .scene import Scene

FloatArray = npt.NDArray[np.float64]

MAV_LEVELS = {"easy": (0.3, 20.0), "medium": (0.6, 45.0), "difficult": (1.0, 90.0)}
"""Level -> (peak speed m/s, peak yaw rate deg/s)."""
TRAJECTORY_KINDS = ("mav", "handheld", "car")


@dataclass
class Trajectory:
    """Vectorised position (N, 3) and yaw/pitch/roll (N, 3, radians) functions of time (seconds)."""

    kind: str
    duration: float
    position_fn: Callable[[FloatArray], FloatArray]
    ypr_fn: Callable[[FloatArray], FloatArray]

    def poses(self, times_s: npt.ArrayLike) -> FloatArray:
        """``T_world_cam`` (N, 4, 4) at ``times_s``."""
        t = np.atleast_1d(np.asarray(times_s, dtype=np.float64))
        p = self.position_fn(t)
        ypr = self.ypr_fn(t)
        out = np.zeros((len(t), 4, 4))
        out[:, :3, :3] = _rot_zyx(ypr[:, 0], ypr[:, 1], ypr[:, 2]) @ R_BASE_OPTICAL
        out[:, :3, 3] = p
        out[:, 3, 3] = 1.0
        return out

    def pose(self, t_s: float) -> FloatArray:
        """``T_world_cam`` (4, 4) at ``t_s`` seconds."""
        return self.poses([t_s])[0]

    def velocity(self, times_s: npt.ArrayLike, h: float = 1e-4) -> FloatArray:
        """Linear velocity (N, 3) of the camera origin in the world frame (m/s), central differences."""
        t = np.atleast_1d(np.asarray(times_s, dtype=np.float64))
        return (self.position_fn(t + h) - self.position_fn(t - h)) / (2 * h)

    def angular_velocity_cam(self, times_s: npt.ArrayLike, h: float = 1e-4) -> FloatArray:
        """Angular velocity (N, 3) of the camera expressed in the camera (optical) frame (rad/s)."""
        t = np.atleast_1d(np.asarray(times_s, dtype=np.float64))
        a, b = self.poses(t - h), self.poses(t + h)
        return np.array([rotvec_from_matrix(ra[:3, :3].T @ rb[:3, :3]) for ra, rb in zip(a, b)]) / (2 * h)


def _rot_zyx(yaw: FloatArray, pitch: FloatArray, roll: FloatArray) -> FloatArray:
    """Rz(yaw) @ Ry(pitch) @ Rx(roll), (N, 3, 3)."""
    cy, sy, cp, sp, cr, sr = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    r = np.empty((len(yaw), 3, 3))
    r[:, 0, 0] = cy * cp
    r[:, 0, 1] = cy * sp * sr - sy * cr
    r[:, 0, 2] = cy * sp * cr + sy * sr
    r[:, 1, 0] = sy * cp
    r[:, 1, 1] = sy * sp * sr + cy * cr
    r[:, 1, 2] = sy * sp * cr - cy * sr
    r[:, 2, 0] = -sp
    r[:, 2, 1] = cp * sr
    r[:, 2, 2] = cp * cr
    return r


def _sines(rng: np.random.Generator, n: int, amp: float, omega: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Amplitudes (sum = ``amp``), angular frequencies around ``omega`` and phases of ``n`` sinusoids."""
    a = rng.uniform(0.5, 1.0, n)
    a *= amp / a.sum()
    return a, omega * rng.uniform(0.6, 1.6, n), rng.uniform(0, 2 * np.pi, n)


def _eval_sines(t: FloatArray, s: tuple[FloatArray, FloatArray, FloatArray], time_scale: float = 1.0) -> FloatArray:
    a, w, ph = s
    return (a[None, :] * np.sin(np.outer(t * time_scale, w) + ph[None, :])).sum(axis=1)


def _peak_rate(f: Callable[[FloatArray], FloatArray], duration: float) -> float:
    """Peak |df/dt| of a vectorised function over [0, duration] (numerical)."""
    t = np.linspace(0.0, max(duration, 1.0), 4000)
    v = np.gradient(f(t), t, axis=0)
    return float(np.max(np.linalg.norm(v.reshape(len(t), -1), axis=1)))


def mav_trajectory(scene: Scene, level: str, seed: int, duration: float) -> Trajectory:
    """EuRoC-like flight inside ``scene.free_lo/free_hi`` at ``level`` (``easy``/``medium``/``difficult``)."""
    if level not in MAV_LEVELS:
        raise ValueError(f"unknown level {level!r}; expected one of {tuple(MAV_LEVELS)}")
    v_peak, yaw_rate_deg = MAV_LEVELS[level]
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(scene.free_lo), np.asarray(scene.free_hi)
    c, half = (lo + hi) / 2, (hi - lo) / 2
    pos_s = [_sines(rng, 3, 0.95 * half[k], 0.5) for k in range(3)]
    yaw_s = _sines(rng, 3, np.pi * 0.8, 0.5)
    pitch_s = _sines(rng, 2, np.radians(10.0), 0.5)
    roll_s = _sines(rng, 2, np.radians(6.0), 0.5)
    yaw0 = rng.uniform(-np.pi, np.pi)

    def raw_pos(t: FloatArray, ts: float = 1.0) -> FloatArray:
        return c[None, :] + np.stack([_eval_sines(t, pos_s[k], ts) for k in range(3)], axis=1)

    def raw_yaw(t: FloatArray, ts: float = 1.0) -> FloatArray:
        return yaw0 + _eval_sines(t, yaw_s, ts)

    # choose the time scale so that both peak speed and peak yaw rate respect the level
    ts = min(v_peak / _peak_rate(raw_pos, duration * 3), np.radians(yaw_rate_deg) / _peak_rate(raw_yaw, duration * 3))

    def position(t: FloatArray) -> FloatArray:
        return raw_pos(t, ts)

    def ypr(t: FloatArray) -> FloatArray:
        return np.stack(
            [raw_yaw(t, ts), np.radians(8.0) + _eval_sines(t, pitch_s, ts), _eval_sines(t, roll_s, ts)], axis=1
        )

    return Trajectory(f"mav-{level}", duration, position, ypr)


def _smooth_path(path_xy: FloatArray, closed: bool, spacing: float = 0.02, sigma_m: float = 0.6) -> tuple[FloatArray, FloatArray, float]:
    """Arc-length parameterised smoothed path: (s (M,), xy (M, 2), total length)."""
    pts = np.vstack([path_xy, path_xy[:1]]) if closed else path_xy
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    total = float(s[-1])
    n = int(np.ceil(total / spacing))
    ss = np.linspace(0.0, total, n, endpoint=not closed)
    xy = np.stack([np.interp(ss, s, pts[:, 0]), np.interp(ss, s, pts[:, 1])], axis=1)
    half = int(3 * sigma_m / spacing)
    k = np.exp(-0.5 * (np.arange(-half, half + 1) * spacing / sigma_m) ** 2)
    k /= k.sum()
    if closed:
        padded = np.vstack([xy[-half:], xy, xy[:half]])
    else:
        padded = np.vstack([np.repeat(xy[:1], half, 0), xy, np.repeat(xy[-1:], half, 0)])
    sm = np.stack([np.convolve(padded[:, i], k, mode="valid") for i in range(2)], axis=1)
    return ss, sm, total


def _path_follower(scene: Scene, speed_fn: Callable[[FloatArray], FloatArray], s0: float) -> tuple[
    Callable[[FloatArray], FloatArray], Callable[[FloatArray], FloatArray]
]:
    """xy position and heading (radians) as functions of time for a given arc-length function."""
    ss, xy, total = _smooth_path(scene.path_xy, scene.path_closed)
    d = np.gradient(xy, axis=0)
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    turn = 2.0 * np.pi * np.round((heading[-1] - heading[0]) / (2.0 * np.pi)) if scene.path_closed else 0.0

    def arc(t: FloatArray) -> tuple[FloatArray, FloatArray]:
        s = s0 + speed_fn(t)
        if scene.path_closed:
            laps = np.floor(s / total)
            return s - laps * total, laps
        return np.clip(s, 0.0, total - 1e-6), np.zeros_like(s)

    def xy_fn(t: FloatArray) -> FloatArray:
        s, _ = arc(t)
        return np.stack([np.interp(s, ss, xy[:, 0]), np.interp(s, ss, xy[:, 1])], axis=1)

    def heading_fn(t: FloatArray) -> FloatArray:
        s, laps = arc(t)
        return np.interp(s, ss, heading) + laps * turn

    return xy_fn, heading_fn


def handheld_trajectory(scene: Scene, seed: int, duration: float, speed: float = 1.2) -> Trajectory:
    """Walking loop along ``scene.path_xy`` with step bob, sway, look-around and hand shake."""
    rng = np.random.default_rng(seed)
    step_hz = rng.uniform(1.7, 2.0)
    s0 = rng.uniform(0.0, 10.0)
    var = _sines(rng, 2, 0.1 * speed, 0.4)

    def arc_len(t: FloatArray) -> FloatArray:
        a, w, ph = var
        return speed * t + (a[None, :] / w[None, :] * (np.cos(ph[None, :]) - np.cos(np.outer(t, w) + ph[None, :]))).sum(1)

    xy_fn, heading_fn = _path_follower(scene, arc_len, s0)
    look = _sines(rng, 3, np.radians(15.0), 0.6)
    shake = [_sines(rng, 4, np.radians(1.5), 9.0) for _ in range(3)]
    pitch_s = _sines(rng, 2, np.radians(6.0), 0.5)
    sway = _sines(rng, 2, 0.1, 1.0)

    def position(t: FloatArray) -> FloatArray:
        xy = xy_fn(t)
        hd = heading_fn(t)
        lateral = 0.03 * np.sin(np.pi * step_hz * t) + _eval_sines(t, sway)
        z = scene.eye_height + 0.02 * np.sin(2 * np.pi * step_hz * t) + 0.03 * np.sin(0.3 * t)
        return np.stack([xy[:, 0] - lateral * np.sin(hd), xy[:, 1] + lateral * np.cos(hd), z], axis=1)

    def ypr(t: FloatArray) -> FloatArray:
        return np.stack(
            [
                heading_fn(t) + _eval_sines(t, look) + _eval_sines(t, shake[0]),
                np.radians(5.0) + _eval_sines(t, pitch_s) + _eval_sines(t, shake[1]),
                _eval_sines(t, shake[2]) + np.radians(1.0) * np.sin(np.pi * step_hz * t),
            ],
            axis=1,
        )

    return Trajectory("handheld", duration, position, ypr)


def car_trajectory(scene: Scene, seed: int, duration: float, speed: float = 8.0) -> Trajectory:
    """Car-like forward motion along ``scene.path_xy`` at about ``speed`` m/s, camera at eye height."""
    rng = np.random.default_rng(seed)
    var = _sines(rng, 2, 0.15 * speed, 0.2)
    s0 = rng.uniform(5.0, 20.0)
    _, _, length = _smooth_path(scene.path_xy, scene.path_closed)
    if s0 + 1.15 * speed * (duration + 1.0) > length:
        raise ValueError(
            f"a {duration:.0f} s drive at {speed} m/s does not fit the {length:.0f} m road of scene {scene.kind!r}"
        )

    def arc_len(t: FloatArray) -> FloatArray:
        a, w, ph = var
        return speed * t + (a[None, :] / w[None, :] * (np.cos(ph[None, :]) - np.cos(np.outer(t, w) + ph[None, :]))).sum(1)

    xy_fn, heading_fn = _path_follower(scene, arc_len, s0)
    bump = [_sines(rng, 3, np.radians(0.6), 6.0) for _ in range(2)]

    def position(t: FloatArray) -> FloatArray:
        xy = xy_fn(t)
        return np.stack([xy[:, 0], xy[:, 1], scene.eye_height + 0.01 * np.sin(13.0 * t)], axis=1)

    def ypr(t: FloatArray) -> FloatArray:
        return np.stack([heading_fn(t), np.radians(1.0) + _eval_sines(t, bump[0]), _eval_sines(t, bump[1])], axis=1)

    return Trajectory("car", duration, position, ypr)


def make_trajectory(kind: str, scene: Scene, seed: int, duration: float, level: str = "medium") -> Trajectory:
    """Trajectory of ``kind`` (``mav`` at ``level``, ``handheld`` or ``car``) in ``scene``."""
    if kind == "mav":
        return mav_trajectory(scene, level, seed, duration)
    if kind == "handheld":
        return handheld_trajectory(scene, seed, duration)
    if kind == "car":
        return car_trajectory(scene, seed, duration)
    raise ValueError(f"unknown trajectory kind {kind!r}; expected one of {TRAJECTORY_KINDS}")
