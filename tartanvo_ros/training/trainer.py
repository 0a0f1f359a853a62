"""The training loop: batches of (flow, intrinsics layer) -> pose, validation, checkpoints, resume.

Files in ``out_dir``: ``config.json`` (the run's settings), ``resume.pt`` (model, optimizer, step,
torch RNG, best validation; rewritten every ``resume_every_s``), ``best.pt`` (best validation so far,
the project's checkpoint format with full metadata, float16; for a model without intrinsics layer a
plain state dict, since the two-stage model needs the layer; a fresh run moves an earlier run's to
``best.previous.pt``) and ``history.jsonl`` (one line per validation). A batch with a non-finite loss or gradient
is skipped (logged); ``MAX_NONFINITE_STEPS`` in a row stop the run. Batch ``n`` is drawn from ``numpy.random.default_rng([seed, 0, n])``, so a run is a
deterministic function of its config and resuming continues the same sequence.
"""
from __future__ import annotations

import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional, TextIO

import numpy as np
import torch
import torch.nn as nn

from ..checkpoint import ModelMetadata, atomic_torch_save, build_model, save_checkpoint
from ..evaluation.io import atomic_write_text
from ..network import FLOW_NORM, POSE_STD, VOFlowRes
from ..preprocess import intrinsics_layer
from .config import RunConfig
from .data import PairSample, SceneBank, exact_sample
from .flow import augment_flow
from .loss import angular_errors_deg, plain_loss, pose_target, translation_weight, up_to_scale_loss
from .pool import Pool, load_pool
from .rcr import IDENTITY, CropResize, apply_crop_resize, random_crop_resize

VAL_VARIANTS = ("exact_rcr", "exact_full", "dis_rcr", "dis_full")
"""Validation sets: exact (noisy) or DIS flow, each with a random crop-and-resize or the full base image."""
OBSERVABLE_WEIGHT = 1.0
"""Pairs with this translation weight (>= 1 px parallax) count in the translation direction error."""


@dataclass
class Batch:
    """Network input (B, C, 112, 160), target (B, 6) in normalised units, translation weights (B,)."""

    inputs: torch.Tensor
    target: torch.Tensor
    weight: torch.Tensor


def make_pose_net(config: RunConfig) -> VOFlowRes:
    """The pose network of a run (4 input channels with the intrinsics layer, 2 without)."""
    torch.manual_seed(config.seed)
    return VOFlowRes(width=config.pose_width, in_channels=4 if config.intrinsics_layer else 2)


def collate(samples: "list[PairSample]", crops: "list[CropResize]", with_layer: bool) -> Batch:
    """Stack pairs, crop-and-resize flow and layer together, normalise flow by ``FLOW_NORM``."""
    flow = torch.from_numpy(np.stack([s.flow for s in samples])).float()
    layer = torch.from_numpy(np.stack([intrinsics_layer(s.intrinsics) for s in samples]))
    if any(c != IDENTITY for c in crops):
        flow, layer = apply_crop_resize(flow, layer, crops)
    inputs = torch.cat((flow / FLOW_NORM, layer), 1) if with_layer else flow / FLOW_NORM
    target = torch.from_numpy(np.stack([pose_target(s.T_c1_c2) for s in samples])).float()
    weight = torch.from_numpy(translation_weight([s.parallax_px for s in samples])).float()
    return Batch(inputs.contiguous(), target, weight)


@dataclass
class Sources:
    """Training pairs: the DIS pool (DIS flow) and the exact flows (exact pool + the DIS pool's exact flows)."""

    dis: Optional[Pool]
    exact: Optional[Pool]

    def exact_count(self) -> int:
        return (len(self.exact) if self.exact is not None else 0) + (len(self.dis) if self.dis is not None else 0)

    def exact_pair(self, j: int) -> PairSample:
        if self.exact is not None and j < len(self.exact):
            return self.exact.sample(j, exact=True)
        assert self.dis is not None
        return self.dis.sample(j - (len(self.exact) if self.exact is not None else 0), exact=True)


def draw_samples(rng: np.random.Generator, count: int, config: RunConfig, sources: Sources) -> "list[PairSample]":
    """``count`` pairs: a ``dis_fraction`` share with DIS flow, the rest exact flow made noisy."""
    if sources.exact_count() == 0:
        raise ValueError("no training pairs: both the DIS pool and the exact pool are empty")
    n_dis = int(round(count * config.train.dis_fraction)) if sources.dis is not None else 0
    samples = [sources.dis.sample(int(i)) for i in rng.integers(0, len(sources.dis), n_dis)] if sources.dis else []
    for j in rng.integers(0, sources.exact_count(), count - n_dis):
        s = sources.exact_pair(int(j))
        s.flow = augment_flow(s.flow, rng, config.train.noise_strength)
        samples.append(s)
    return samples


def training_batch(step: int, config: RunConfig, sources: Sources) -> Batch:
    """Batch number ``step`` (deterministic from the seed)."""
    rng = np.random.default_rng([config.seed, 0, step])
    samples = draw_samples(rng, config.train.batch_size, config, sources)
    r = config.train.rcr
    crops = [random_crop_resize(rng, r.scale, r.aspect_jitter, r.probability) for _ in samples]
    return collate(samples, crops, config.intrinsics_layer)


def validation_sets(config: RunConfig, bank: SceneBank, pool: Optional[Pool]) -> "dict[str, Batch]":
    """The fixed validation batches of ``VAL_VARIANTS`` (val scenes only; RCR variants always crop)."""
    rng = np.random.default_rng([config.seed, 2])
    exact = []
    for _ in range(config.train.val_exact_count):
        s = exact_sample(rng, bank)
        s.flow = augment_flow(s.flow, rng, config.train.noise_strength)
        exact.append(s)
    dis = [pool.sample(i) for i in range(len(pool))] if pool is not None else []
    r = config.train.rcr
    crop_rng = np.random.default_rng([config.seed, 3])
    out = {}
    for name, samples in (("exact", exact), ("dis", dis)):
        if not samples:
            continue
        crops = [random_crop_resize(crop_rng, r.scale, r.aspect_jitter, 1.0) for _ in samples]
        out[f"{name}_rcr"] = collate(samples, crops, config.intrinsics_layer)
        out[f"{name}_full"] = collate(samples, [IDENTITY] * len(samples), config.intrinsics_layer)
    return out


def loss_fn(config: RunConfig) -> Callable[[torch.Tensor, torch.Tensor, torch.Tensor], "tuple[torch.Tensor, torch.Tensor]"]:
    return up_to_scale_loss if config.train.loss == "up_to_scale" else plain_loss


def validate(model: nn.Module, sets: "dict[str, Batch]", config: RunConfig, chunk: int = 64) -> "dict[str, float]":
    """Per validation set: translation/rotation loss (the run's loss), median rotation and direction errors (deg).

    ``*_updir``: the up-to-scale loss whatever the run's loss (comparable across runs). ``*/pred_spread``: the
    predictions' standard deviation over the set relative to the targets' (mean over the 6 outputs); near zero the
    network answers every pair alike (``collapsed_sets``).
    """
    fn = loss_fn(config)
    metrics: dict[str, float] = {}
    model.eval()
    with torch.inference_mode():
        for name, b in sets.items():
            pred = torch.cat([model(b.inputs[i : i + chunk]) for i in range(0, len(b.inputs), chunk)])
            lt, lr = fn(pred, b.target, b.weight)
            ut, _ = up_to_scale_loss(pred, b.target, b.weight)
            rot, direction = angular_errors_deg(pred, b.target)
            observable = b.weight >= OBSERVABLE_WEIGHT
            metrics[f"{name}/loss_t"] = float(lt)
            metrics[f"{name}/loss_r"] = float(lr)
            metrics[f"{name}/loss"] = float(lt + lr)
            metrics[f"{name}/updir_t"] = float(ut)
            metrics[f"{name}/rot_err_deg_median"] = float(rot.median())
            metrics[f"{name}/dir_err_deg_median"] = float(direction[observable].median()) if observable.any() else float("nan")
            metrics[f"{name}/pred_spread"] = float((pred.std(0) / b.target.std(0).clamp_min(1e-12)).mean())
    model.train()
    metrics["val_loss"] = float(np.mean([metrics[f"{n}/loss"] for n in sets]))
    return metrics


def _trim_history(path: Path, step: int) -> None:
    """Keep the validation records up to ``step`` (the resumed one; 0 for a fresh run): a fresh run in an old folder,
    or a resume after a crash between a record and its resume state, appends no stale or duplicate lines."""
    if not path.exists():
        return
    kept = []
    for line in path.read_text().splitlines():
        try:
            if int(json.loads(line)["step"]) <= step:
                kept.append(line)
        except (ValueError, KeyError, TypeError):  # a line cut short by a crash, or not a record: dropped
            continue
    path.write_text("".join(line + "\n" for line in kept))


PREVIOUS_BEST = "best.previous.pt"
"""Where a fresh run in a folder moves an earlier run's ``best.pt`` (replacing an older one of that name)."""
MAX_NONFINITE_STEPS = 20
"""Batches in a row with a non-finite loss or gradient (each skipped, the weights untouched) that stop a run."""
COLLAPSE_SPREAD = 0.02
"""A validation set whose ``pred_spread`` is below this is reported as collapsed (one motion for every pair)."""


def collapsed_sets(metrics: "dict[str, float]") -> "list[str]":
    """Validation sets on which the predictions barely vary (``pred_spread`` < ``COLLAPSE_SPREAD``)."""
    suffix = "/pred_spread"
    return [k[: -len(suffix)] for k, v in metrics.items() if k.endswith(suffix) and v < COLLAPSE_SPREAD]


def learning_rate(step: int, config: RunConfig) -> float:
    """Linear warm-up then cosine decay from ``lr`` to ``lr_min`` at ``steps``."""
    t = config.train
    if step < t.warmup_steps:
        return t.lr * (step + 1) / t.warmup_steps
    frac = min(1.0, (step - t.warmup_steps) / max(1, t.steps - t.warmup_steps))
    return t.lr_min + 0.5 * (t.lr - t.lr_min) * (1.0 + math.cos(math.pi * frac))


def trained_on(config: RunConfig) -> str:
    """Exact description of the training data, for the checkpoint's ``trained_on``."""
    kinds: dict[str, list[int]] = {}
    for kind, seed in config.train_data.scenes:
        kinds.setdefault(kind, []).append(seed)
    scenes = ", ".join(f"{kind} seeds {seeds}" for kind, seeds in kinds.items())
    r = config.train.rcr
    return (
        f"tartanvo_ros synthetic ray-cast box scenes only ({scenes}); {config.pool.train_count} pairs with OpenCV DIS "
        f"({config.train_data.dis_preset}) flow on rendered noisy 640x448 images + {config.pool.exact_count} pairs with "
        f"exact flow plus synthetic matcher noise ({config.train.dis_fraction:.0%} DIS per batch); motions: EuRoC-like MAV (20 Hz), "
        f"RealSense-like handheld (30 Hz), KITTI-like car (10 Hz), random 6-DoF and near-pure rotations; base camera "
        f"hfov {config.train_data.hfov_deg[0]:g}-{config.train_data.hfov_deg[1]:g} deg, RCR p={r.probability:g} "
        f"scale {r.scale[0]:g}-{r.scale[1]:g}; {config.train.loss} loss; no real images"
    )


def save_best(model: VOFlowRes, config: RunConfig, path: Path, info: dict) -> None:
    """Best model: the two-stage DIS model in the project format (fp16), or a bare state dict without layer."""
    if not config.intrinsics_layer:
        atomic_torch_save({"pose_net": model.state_dict(), "info": info}, path)
        return
    meta = ModelMetadata(
        matcher="dis", pose_width=config.pose_width, pose_std=POSE_STD, flow_norm=FLOW_NORM,
        dis_preset=config.train_data.dis_preset, trained_on=trained_on(config), training=info,
        source="tartanvo_ros.training",
    )
    full = build_model(meta)
    full.flowPoseNet.load_state_dict(model.state_dict())
    save_checkpoint(full, meta, path, half=True)


def _trajectory_settings(config: dict) -> dict:
    """A run's settings without its wall-time limit (which may change between resumptions)."""
    return {**config, "train": {k: v for k, v in config["train"].items() if k != "max_minutes"}}


class ProgressBar:
    """Step counter with running losses: redrawn in place on a terminal, one line every ``every`` steps otherwise."""

    def __init__(self, total: int, stream: TextIO = sys.stderr, every: int = 25) -> None:
        self.total, self.stream, self.every = total, stream, every
        self.tty = stream.isatty()
        self.start = time.perf_counter()

    def update(self, step: int, first: int, text: str) -> None:
        done = step - first
        if not self.tty and step % self.every and step != self.total:
            return
        rate = (time.perf_counter() - self.start) / max(done, 1)
        eta = rate * (self.total - step)
        width = 24
        filled = int(width * step / self.total)
        line = f"[{'#' * filled}{'.' * (width - filled)}] {step}/{self.total} {text} {rate:.2f}s/step eta {eta / 60:.1f}min"
        self.stream.write(("\r" + line) if self.tty else line + "\n")
        self.stream.flush()


def train(config: RunConfig, log: Callable[[str], None] = lambda s: None, max_new_steps: Optional[int] = None) -> "dict[str, float]":
    """Run (or resume) training; returns the best validation metrics. ``max_new_steps`` stops this call early."""
    torch.set_num_threads(config.train.threads)
    out = Path(config.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sources = Sources(*(load_pool(config.pool_dir(split)) if config.pool_count(split) else None
                        for split in ("train", "exact")))
    val_pool = load_pool(config.pool_dir("val")) if config.pool.val_count else None
    log("building validation scenes and sets")
    val_sets = validation_sets(config, SceneBank(config.val_data), val_pool)
    model = make_pose_net(config)
    optim = torch.optim.Adam(model.parameters(), lr=config.train.lr, weight_decay=config.train.weight_decay)
    step, best, elapsed_before = 0, {"val_loss": float("inf")}, 0.0
    resumed_loss: Optional[list] = None
    resume = out / "resume.pt"
    if resume.exists():
        state = torch.load(resume, map_location="cpu", weights_only=True)
        if _trajectory_settings(state["config"]) != _trajectory_settings(config.to_dict()):
            raise ValueError(f"{resume} was written by a run with other settings; use another out_dir or delete it")
        model.load_state_dict(state["model"])
        optim.load_state_dict(state["optim"])
        torch.set_rng_state(state["torch_rng"])
        step, best, elapsed_before = state["step"], state["best"], state["elapsed_s"]
        resumed_loss = state.get("running_loss")  # absent in resume files of older versions
        log(f"resumed at step {step} (best val_loss {best['val_loss']:.4f})")
    elif (out / "best.pt").exists():  # a fresh run: an earlier run's best.pt is not this run's, but it is kept
        os.replace(out / "best.pt", out / PREVIOUS_BEST)
        log(f"an earlier run's best.pt in {out} is now {PREVIOUS_BEST} (this fresh run writes its own best.pt)")
    # Written once the pools loaded and a resume state was found compatible: it describes this folder's checkpoints.
    atomic_write_text(out / "config.json", json.dumps(config.to_dict(), indent=1))
    _trim_history(out / "history.jsonl", step)
    fn = loss_fn(config)
    bar = ProgressBar(config.train.steps)
    t_start = time.perf_counter()
    last_save = t_start
    first = step
    running: Optional[np.ndarray] = None if resumed_loss is None else np.asarray(resumed_loss, dtype=np.float64)

    def elapsed() -> float:
        return elapsed_before + time.perf_counter() - t_start

    def save_resume() -> None:
        atomic_torch_save({"model": model.state_dict(), "optim": optim.state_dict(), "step": step,
                            "torch_rng": torch.get_rng_state(), "best": best, "elapsed_s": elapsed(),
                            "running_loss": None if running is None else running.tolist(),
                            "config": config.to_dict()}, resume)

    model.train()
    skipped_in_a_row = 0
    limit_s = config.train.max_minutes * 60.0 if config.train.max_minutes else float("inf")
    while step < config.train.steps and elapsed() < limit_s and (max_new_steps is None or step - first < max_new_steps):
        batch = training_batch(step, config, sources)
        for g in optim.param_groups:
            g["lr"] = learning_rate(step, config)
        lt, lr_ = fn(model(batch.inputs), batch.target, batch.weight)
        loss = lt + lr_
        optim.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = nn.utils.clip_grad_norm_(model.parameters(), config.train.grad_clip)
        finite = bool(torch.isfinite(loss) and torch.isfinite(grad_norm))
        if finite:
            skipped_in_a_row = 0
            optim.step()
        else:  # one bad batch must not poison every weight: the step is skipped, the weights stay as they were
            skipped_in_a_row += 1
            log(f"warning: step {step}: loss {loss.item()}, gradient norm {grad_norm.item()}: the batch is skipped")
            optim.zero_grad(set_to_none=True)
        step += 1
        if finite:
            cur = np.array([lt.item(), lr_.item()])
            running = cur if running is None else 0.98 * running + 0.02 * cur
            bar.update(step, first, f"loss_t {running[0]:.3f} loss_r {running[1]:.3f} lr {learning_rate(step - 1, config):.1e}")
        if step % config.train.val_every == 0 or step == config.train.steps:
            metrics = validate(model, val_sets, config)
            train_loss = (None, None) if running is None else (float(running[0]), float(running[1]))
            record = {"step": step, "elapsed_s": round(elapsed(), 1), "train_loss_t": train_loss[0],
                      "train_loss_r": train_loss[1], **metrics}
            with open(out / "history.jsonl", "a") as fh:
                fh.write(json.dumps(record) + "\n")
            log(f"step {step}: val_loss {metrics['val_loss']:.4f} " + " ".join(
                f"{k}={v:.3f}" for k, v in metrics.items() if k.endswith("median")))
            if not math.isfinite(metrics["val_loss"]):
                log(f"warning: step {step}: validation loss is {metrics['val_loss']}: best.pt is not updated")
            collapsed = collapsed_sets(metrics)
            if collapsed:
                log(f"warning: step {step}: the network gives nearly the same motion for every pair of {', '.join(collapsed)} "
                    f"(prediction spread < {COLLAPSE_SPREAD} of the targets'): collapsed, its losses say nothing")
            if metrics["val_loss"] < best["val_loss"]:
                best = record
                save_best(model, config, out / "best.pt", {"step": step, "elapsed_s": record["elapsed_s"],
                                                           "validation": metrics, "config": config.to_dict()})
            save_resume()
            last_save = time.perf_counter()
        elif time.perf_counter() - last_save > config.train.resume_every_s:
            save_resume()
            last_save = time.perf_counter()
        if skipped_in_a_row >= MAX_NONFINITE_STEPS:  # after this step's validation, so none is left out
            save_resume()  # the weights from before those batches
            raise FloatingPointError(f"{skipped_in_a_row} batches in a row gave a non-finite loss or gradient (the last "
                                     f"at step {step - 1}): stopped; resume.pt holds the weights from before them")
    save_resume()
    log(f"stopped at step {step} after {elapsed() / 60:.1f} min; best val_loss {best['val_loss']:.4f} at step {best.get('step')}")
    return best
