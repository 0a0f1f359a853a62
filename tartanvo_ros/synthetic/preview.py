"""Render benchmark and preview pictures (frame montages, flow picture) of the synthetic scenes."""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from .camera import CameraSpec, euroc_cam0, pinhole
from .flow import exact_flow
from .render import Photometric, Renderer
from .scene import build_scene
from .trajectory import make_trajectory

SCENE_PREVIEWS = (("room", "mav", "difficult"), ("corridor", "handheld", "medium"), ("outdoor", "car", "medium"))
MAX_PNG_BYTES = 500_000


@dataclass(frozen=True)
class BenchResult:
    """Wall-clock frames per second of the renderer (``render_fps``: geometry + texture), with sensor
    effects (``full_fps``), and process CPU time per rendered frame (ms, all threads)."""

    scene: str
    camera: str
    width: int
    height: int
    render_fps: float
    full_fps: float
    cpu_ms_per_frame: float


def benchmark(frames: int = 20, camera: CameraSpec | None = None, seed: int = 0) -> list[BenchResult]:
    """Time ``frames`` renderings per scene kind along its trajectory (default camera: EuRoC cam0)."""
    cam = camera if camera is not None else euroc_cam0()
    name = "distorted" if cam.is_distorted else "pinhole"
    out = []
    for kind, traj_kind, level in SCENE_PREVIEWS:
        scene = build_scene(kind, seed)
        renderer = Renderer(scene, cam)
        traj = make_trajectory(traj_kind, scene, seed + 1, 30.0, level)
        poses = traj.poses(np.linspace(0.0, 10.0, frames))
        renderer.render(poses[0])  # warm-up
        t0 = time.perf_counter()
        c0 = time.process_time()
        results = [renderer.render(T) for T in poses]
        t1 = time.perf_counter()
        cpu = time.process_time() - c0
        rng = np.random.default_rng(seed)
        for res in results:
            renderer.to_uint8(res.radiance, Photometric(), rng)
        t2 = time.perf_counter()
        out.append(BenchResult(kind, name, cam.width, cam.height, frames / (t1 - t0), frames / (t2 - t0), 1e3 * cpu / frames))
    return out


def flow_to_bgr(flow: npt.NDArray[np.float32], valid: npt.NDArray[np.bool_], max_px: float | None = None) -> npt.NDArray[np.uint8]:
    """Colour-wheel picture of a flow field (hue = direction, saturation = magnitude); invalid = black."""
    mag, ang = cv2.cartToPolar(flow[..., 0], flow[..., 1])
    scale = max_px if max_px is not None else float(np.percentile(mag[valid], 99)) if valid.any() else 1.0
    hsv = np.zeros((*flow.shape[:2], 3), np.uint8)
    hsv[..., 0] = (ang * 90.0 / np.pi).astype(np.uint8)
    hsv[..., 1] = np.clip(mag / max(scale, 1e-6) * 255.0, 0, 255).astype(np.uint8)
    hsv[..., 2] = np.where(valid, 255, 0).astype(np.uint8)
    return np.asarray(cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR), dtype=np.uint8)


def _label(img: npt.NDArray[np.uint8], text: str) -> npt.NDArray[np.uint8]:
    out = img if img.ndim == 3 else np.asarray(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR), dtype=np.uint8)
    (w, h), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)
    cv2.rectangle(out, (0, 0), (w + 8, h + 10), (0, 0, 0), -1)
    cv2.putText(out, text, (4, h + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def _write_png(path: Path, img: npt.NDArray[np.uint8]) -> Path:
    """Write a PNG, halving it until it is below ``MAX_PNG_BYTES``."""
    while True:
        ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 9])
        if not ok:
            raise OSError(f"PNG encoding failed for {path}")
        if len(buf) <= MAX_PNG_BYTES or img.shape[1] < 200:
            path.write_bytes(buf.tobytes())
            return path
        img = np.asarray(cv2.resize(img, (img.shape[1] // 2, img.shape[0] // 2), interpolation=cv2.INTER_AREA), np.uint8)


def write_montages(out_dir: str | Path, seed: int = 0) -> list[Path]:
    """``synthetic_<scene>.png`` (6 frames each, 376x240 tiles, with depth) and ``synthetic_flow.png``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cams = {"room": euroc_cam0().scaled(0.5), "corridor": pinhole(424, 240, 90.0), "outdoor": pinhole(376, 240, 80.0)}
    paths = []
    rng = np.random.default_rng(seed)
    for kind, traj_kind, level in SCENE_PREVIEWS:
        scene = build_scene(kind, seed)
        cam = cams[kind]
        renderer = Renderer(scene, cam)
        duration = 40.0 if traj_kind == "car" else 60.0
        traj = make_trajectory(traj_kind, scene, seed + 1, duration, level)
        tiles = []
        for i, t in enumerate(np.linspace(0.0, duration - 10.0, 6)):
            res = renderer.render(traj.pose(t))
            img = renderer.to_uint8(res.radiance, Photometric(gain=1.0 + 0.2 * np.sin(t)), rng)
            tiles.append(_label(img, f"{kind} {traj.kind} t={t:.0f}s"))
            if i == 0:
                depth = np.clip(255.0 * (1.0 - np.log1p(res.depth) / np.log1p(float(res.depth.max()))), 0, 255)
                depth_tile = _label(np.asarray(cv2.applyColorMap(depth.astype(np.uint8), cv2.COLORMAP_VIRIDIS), np.uint8), "depth t=0s")
        tiles[-1] = depth_tile
        rows = [np.concatenate(tiles[j : j + 3], axis=1) for j in (0, 3)]
        paths.append(_write_png(out / f"synthetic_{kind}.png", np.concatenate(rows, axis=0)))
    paths.append(write_flow_picture(out / "synthetic_flow.png", seed))
    return paths


def write_flow_picture(path: str | Path, seed: int = 0) -> Path:
    """Frame pair, exact flow, DIS flow and their end-point error on a street pair (car, 0.1 s apart)."""
    cam = pinhole(376, 240, 80.0)
    scene = build_scene("outdoor", seed)
    renderer = Renderer(scene, cam)
    traj = make_trajectory("car", scene, seed + 1, 30.0)
    T1, T2 = traj.pose(4.0), traj.pose(4.1)
    a, b = renderer.render(T1), renderer.render(T2)
    rng = np.random.default_rng(seed)
    i1 = renderer.to_uint8(a.radiance, Photometric(), rng)
    i2 = renderer.to_uint8(b.radiance, Photometric(gain=1.05), rng)
    flow, valid = exact_flow(cam, a.depth, T1, T2, b.depth)
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM).calc(i1, i2, None)  # type: ignore[attr-defined]
    epe = np.linalg.norm(dis - flow, axis=2)
    scale = float(np.percentile(np.linalg.norm(flow[valid], axis=1), 99))
    epe_img = np.asarray(cv2.applyColorMap(np.clip(epe / 2.0 * 255, 0, 255).astype(np.uint8), cv2.COLORMAP_INFERNO), np.uint8)
    epe_img[~valid] = 0
    top = np.concatenate([_label(i1, "frame t"), _label(i2, "frame t+0.1s"),
                          _label(flow_to_bgr(flow, valid, scale), "exact flow (black: occluded/out)")], axis=1)
    bottom = np.concatenate([_label(flow_to_bgr(dis, np.ones_like(valid), scale), "OpenCV DIS flow"),
                             _label(epe_img, f"EPE 0..2 px, median {np.median(epe[valid]):.2f}"),
                             _label((valid * 255).astype(np.uint8), "valid mask")], axis=1)
    return _write_png(Path(path), np.concatenate([top, bottom], axis=0))
