"""Held-out results of the default model on synthetic recordings that training never saw.

``python -m tartanvo_ros.training.evaluate --out DIR [--model PATH] [--frames N]`` renders the recordings
(scene seeds 300..303; training used 0..9 and validation 100..101), runs every *row* on them and writes
``DIR/results.json`` and ``DIR/results.md``. A row is a function ``(images, stamps_ns, intrinsics) ->
list of T_prev_curr`` (one 4x4 optical-frame motion per consecutive pair, translation of any length, or
``None`` where it gives no finite motion); add rows to ``rows()``.

Metrics per recording and row: tracking rate (pairs with a finite motion), per-pair rotation error
(deg, geodesic) and translation direction error (deg, pairs moving >= 1 mm), ATE (m, RMSE) with an
oracle scale (each step scaled to the true step length, then Sim(3)-aligned, as the TartanVO paper
reports) and with one Sim(3) alignment of the unit-step trajectory (no scale information at all).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional, Sequence

import cv2
import numpy as np
import numpy.typing as npt
import torch

from ..checkpoint import default_checkpoint_path, load_checkpoint
from ..errors import InputError
from ..evaluation.metrics import align_poses, ate_errors, path_length
from ..geometry import rotation_angle, se3_inverse
from ..network.matching import DIS_PRESETS
from ..pipeline import PipelineConfig, VOSession, recommended_torch_threads, use_recommended_opencv_threads
from ..preprocess import Intrinsics
from ..synthetic.camera import CameraSpec, realsense_infra1
from ..synthetic.sequence import Sequence as SynthSequence
from ..synthetic.sequence import SequenceSpec

FloatArray = npt.NDArray[np.float64]
Row = Callable[[Sequence[npt.NDArray[np.uint8]], Sequence[int], Intrinsics], "list[Optional[FloatArray]]"]
MIN_STEP_FOR_DIRECTION_M = 1e-3

EUROC_PINHOLE = CameraSpec(752, 480, 458.654, 457.296, 367.215, 248.375)
"""EuRoC cam0's intrinsics without distortion (the rectified-image case the pipeline expects)."""

RECORDINGS = {
    "euroc_easy": dict(scene_kind="room", trajectory_kind="mav", level="easy", seed=300, rate_hz=20.0, camera=EUROC_PINHOLE),
    "euroc_medium": dict(scene_kind="room", trajectory_kind="mav", level="medium", seed=301, rate_hz=20.0, camera=EUROC_PINHOLE),
    "euroc_difficult": dict(scene_kind="room", trajectory_kind="mav", level="difficult", seed=302, rate_hz=20.0,
                            camera=EUROC_PINHOLE),
    "realsense_loop": dict(scene_kind="room", trajectory_kind="handheld", seed=303, rate_hz=30.0, camera=realsense_infra1()),
}
"""Held-out recordings: scene and trajectory seeds disjoint from training (0..9) and validation (100..101)."""
DEFAULT_FRAMES = {"euroc_easy": 600, "euroc_medium": 600, "euroc_difficult": 600, "realsense_loop": 360}


@dataclass
class Recording:
    """Rendered BGR frames, their stamps (ns), intrinsics and true poses ``T_world_cam`` (optical)."""

    name: str
    images: "list[npt.NDArray[np.uint8]]"
    stamps_ns: "list[int]"
    intrinsics: Intrinsics
    T_world_cam: FloatArray


def render_recording(name: str, frames: int) -> Recording:
    """Render one held-out recording (mono8 sensor images published as BGR)."""
    spec = SequenceSpec(n_frames=frames, **RECORDINGS[name])  # type: ignore[arg-type]
    seq = SynthSequence(spec)
    images, stamps, poses = [], [], []
    for f in seq.frames():
        images.append(cv2.cvtColor(f.image, cv2.COLOR_GRAY2BGR))
        stamps.append(f.stamp_ns)
        poses.append(f.T_world_cam)
    c = spec.camera
    return Recording(name, images, stamps, Intrinsics(c.fx, c.fy, c.cx, c.cy, c.width, c.height), np.stack(poses))


def session_row(model_path: Path, motion: str = "network", dis_preset: Optional[str] = None) -> Row:
    """The two-stage network of ``model_path`` through ``VOSession`` with motion source ``motion`` (unit translations).

    ``dis_preset`` replaces the DIS preset of the file's metadata (DIS-matcher checkpoints only, as
    ``load_checkpoint`` checks).
    """
    model = load_checkpoint(model_path, dis_preset=dis_preset)

    def run(images: Sequence[npt.NDArray[np.uint8]], stamps_ns: Sequence[int], k: Intrinsics) -> "list[Optional[FloatArray]]":
        torch.set_num_threads(recommended_torch_threads(model))  # the node's threads, so ms/frame is the node's
        use_recommended_opencv_threads(model)
        session = VOSession(model, PipelineConfig(motion=motion))
        out: list[Optional[FloatArray]] = []
        for i, (img, stamp) in enumerate(zip(images, stamps_ns)):
            try:
                est = session.process(img, stamp, k)
            except InputError:
                if i:
                    out.append(None)
                continue
            if i:
                out.append(est.T_prev_curr if est is not None else None)
        return out

    return run


SHIPPED_ROW = "network + refinement (shipped default)"
"""The row that runs what the node and the harness run by default (``PipelineConfig().motion``)."""


def rows(model_path: Path, dis_preset: Optional[str] = None) -> "dict[str, Row]":
    """The systems compared in the results table."""
    return {
        "network (DIS + VOFlowRes)": session_row(model_path, "network", dis_preset),
        SHIPPED_ROW: session_row(model_path, "refined", dis_preset),
        "essential-matrix baseline (same DIS flow)": session_row(model_path, "essential", dis_preset),
    }


def _chain(steps: "list[FloatArray]") -> FloatArray:
    poses = [np.eye(4)]
    for s in steps:
        poses.append(poses[-1] @ s)
    return np.stack(poses)


def score(rec: Recording, motions: "list[Optional[FloatArray]]") -> "dict[str, float]":
    """Metrics of one row on one recording (see the module docstring)."""
    gt = [se3_inverse(a) @ b for a, b in zip(rec.T_world_cam[:-1], rec.T_world_cam[1:])]
    if len(motions) != len(gt):
        raise ValueError(f"{rec.name}: row returned {len(motions)} motions for {len(gt)} pairs")
    finite = [m is not None and bool(np.all(np.isfinite(m))) for m in motions]
    rot, direction, steps = [], [], []
    for m, g, ok in zip(motions, gt, finite):
        if not ok:
            steps.append(np.eye(4))
            continue
        assert m is not None
        rot.append(math.degrees(rotation_angle(g[:3, :3].T @ m[:3, :3])))
        tn, gn = np.linalg.norm(m[:3, 3]), np.linalg.norm(g[:3, 3])
        if gn >= MIN_STEP_FOR_DIRECTION_M and tn > 0:
            cos = float(np.clip(m[:3, 3] @ g[:3, 3] / (tn * gn), -1.0, 1.0))
            direction.append(math.degrees(math.acos(cos)))
        unit = m.copy()
        unit[:3, 3] = m[:3, 3] / tn if tn > 0 else 0.0
        steps.append(unit)
    est = _chain(steps)
    ref = se3_inverse(rec.T_world_cam[0]) @ rec.T_world_cam
    length = path_length(ref[:, :3, 3])
    oracle, _ = align_poses(est, ref, "oracle")
    sim3, _ = align_poses(est, ref, "sim3")
    ate_oracle = float(np.sqrt(np.mean(ate_errors(oracle[:, :3, 3], ref[:, :3, 3]) ** 2)))
    ate_sim3 = float(np.sqrt(np.mean(ate_errors(sim3[:, :3, 3], ref[:, :3, 3]) ** 2)))
    gt_rot = [math.degrees(rotation_angle(g[:3, :3])) for g in gt]
    return {
        "pairs": len(gt),
        "tracking_rate": float(np.mean(finite)),
        "rot_err_deg_median": float(np.median(rot)) if rot else float("nan"),
        "rot_err_deg_mean": float(np.mean(rot)) if rot else float("nan"),
        "dir_err_deg_median": float(np.median(direction)) if direction else float("nan"),
        "dir_err_deg_mean": float(np.mean(direction)) if direction else float("nan"),
        "ate_oracle_m": ate_oracle,
        "ate_sim3_m": ate_sim3,
        "path_length_m": length,
        "ate_oracle_pct_of_path": 100.0 * ate_oracle / length if length > 0 else float("nan"),
        "gt_rot_deg_per_pair_median": float(np.median(gt_rot)),
        "gt_step_m_median": float(np.median([np.linalg.norm(g[:3, 3]) for g in gt])),
    }


FLOORS = {
    "finite motion on every pair of every recording": lambda r: all(v["tracking_rate"] == 1.0 for v in r.values()),
    "medium: median rotation error < 0.5 deg": lambda r: r["euroc_medium"]["rot_err_deg_median"] < 0.5,
    "medium: median translation direction error < 10 deg": lambda r: r["euroc_medium"]["dir_err_deg_median"] < 10.0,
    "medium: ATE (oracle scale) <= 1 % of the path length": lambda r: r["euroc_medium"]["ate_oracle_pct_of_path"] <= 1.0,
}
"""Hard floors of the shipped default (issue #8), evaluated on the shipped default row and, for reference, on every row."""


def markdown(results: "dict[str, dict[str, dict[str, float]]]", floors: "dict[str, bool]") -> str:
    """Results table (one line per recording and row) and the floors' pass/fail."""
    lines = ["| recording | row | pairs | tracking | rot err median (deg) | dir err median (deg) | ATE oracle (m) | "
             "ATE oracle / path | ATE Sim(3) (m) | path (m) | ms/frame |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for row, per in results.items():
        for name, m in per.items():
            lines.append(
                f"| {name} | {row} | {m['pairs']} | {100 * m['tracking_rate']:.1f} % | {m['rot_err_deg_median']:.3f} | "
                f"{m['dir_err_deg_median']:.2f} | {m['ate_oracle_m']:.3f} | {m['ate_oracle_pct_of_path']:.2f} % | "
                f"{m['ate_sim3_m']:.3f} | {m['path_length_m']:.2f} | {m['ms_per_frame']:.1f} |")
    lines.append("")
    lines += [f"- {'PASS' if ok else 'FAIL'}: {name}" for name, ok in floors.items()]
    return "\n".join(lines) + "\n"


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tartanvo_ros.training.evaluate", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="folder for results.json and results.md")
    parser.add_argument("--model", type=Path, default=default_checkpoint_path(), help="checkpoint (default: the bundled model)")
    parser.add_argument("--frames", type=int, help="frames per recording (default: 600 EuRoC-like, 360 RealSense-like)")
    parser.add_argument("--recordings", nargs="*", choices=sorted(RECORDINGS), help="subset of recordings")
    parser.add_argument("--dis-preset", choices=sorted(DIS_PRESETS), help="DIS preset instead of the file's (DIS checkpoints)")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    systems = rows(args.model, args.dis_preset)
    results: dict[str, dict[str, dict[str, float]]] = {name: {} for name in systems}
    for rec_name in args.recordings or RECORDINGS:
        t0 = time.perf_counter()
        rec = render_recording(rec_name, args.frames or DEFAULT_FRAMES[rec_name])
        sys.stderr.write(f"{rec_name}: rendered {len(rec.images)} frames in {time.perf_counter() - t0:.0f} s\n")
        for row_name, row in systems.items():
            t1 = time.perf_counter()
            motions = row(rec.images, rec.stamps_ns, rec.intrinsics)
            metrics = score(rec, motions)
            metrics["ms_per_frame"] = 1e3 * (time.perf_counter() - t1) / len(rec.images)
            results[row_name][rec_name] = metrics
            sys.stderr.write(f"  {row_name}: {json.dumps({k: round(v, 4) for k, v in metrics.items()})}\n")
    shipped = results[SHIPPED_ROW]
    floors = {name: bool(check(shipped)) for name, check in FLOORS.items()} if set(RECORDINGS) <= set(shipped) else {}
    (args.out / "results.json").write_text(json.dumps(
        {"model": str(args.model), "dis_preset": args.dis_preset, "results": results, "floors": floors}, indent=1))
    text = markdown(results, floors)
    (args.out / "results.md").write_text(text)
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
