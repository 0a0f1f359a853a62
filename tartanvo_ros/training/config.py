"""Training configuration: a YAML file mapped onto typed dataclasses, with specific errors for bad fields."""
from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping, Optional

import yaml

from .data import DataConfig

LOSSES = ("up_to_scale", "plain")
POOL_SPLITS = ("train", "val", "exact")


@dataclass(frozen=True)
class RCRConfig:
    """Random crop-and-resize: scale ``s`` (crop is 1/s of the image) uniform in ``scale``, applied with ``probability``."""

    probability: float = 0.8
    scale: tuple[float, float] = (1.0, 2.2)
    aspect_jitter: float = 0.1
    """The vertical scale is ``s * (1 + u)``, ``u`` uniform in +-aspect_jitter (clipped to >= 1)."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.probability <= 1.0:
            raise ValueError(f"rcr.probability must be in [0, 1], got {self.probability}")
        if not 1.0 <= self.scale[0] <= self.scale[1]:
            raise ValueError(f"rcr.scale must be an increasing range >= 1, got {self.scale}")


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation, batches, validation and checkpointing of one run."""

    steps: int = 8000
    batch_size: int = 32
    dis_fraction: float = 0.5
    """Fraction of each batch drawn from the DIS pool; the rest is exact flow made noisy (``noise_strength``)."""
    noise_strength: float = 1.0
    lr: float = 1e-3
    lr_min: float = 1e-5
    warmup_steps: int = 200
    weight_decay: float = 0.0
    grad_clip: float = 5.0
    loss: str = "up_to_scale"
    rcr: RCRConfig = field(default_factory=RCRConfig)
    val_every: int = 250
    val_exact_count: int = 256
    resume_every_s: float = 180.0
    max_minutes: Optional[float] = None
    """Stop (keeping the best checkpoint) after this much wall time, whatever ``steps`` says."""
    threads: int = 1

    def __post_init__(self) -> None:
        if self.loss not in LOSSES:
            raise ValueError(f"train.loss must be one of {LOSSES}, got {self.loss!r}")
        if self.steps <= 0 or self.batch_size <= 0 or self.val_every <= 0:
            raise ValueError("train.steps, train.batch_size and train.val_every must be positive")
        if not 0.0 <= self.dis_fraction <= 1.0:
            raise ValueError(f"train.dis_fraction must be in [0, 1], got {self.dis_fraction}")


@dataclass(frozen=True)
class PoolConfig:
    """Where the pools live and how big they are (``train_count`` 0: no DIS pool, exact flow only)."""

    dir: str = "data/training/pool"
    train_count: int = 2400
    """DIS pairs of the training scenes (their exact flows join the exact pool)."""
    val_count: int = 192
    """DIS pairs of the validation scenes."""
    exact_count: int = 12000
    """Exact-flow pairs of the training scenes."""
    workers: int = 2


@dataclass(frozen=True)
class RunConfig:
    """A whole training run."""

    seed: int
    out_dir: str
    train_data: DataConfig
    val_data: DataConfig
    pose_width: float = 0.25
    intrinsics_layer: bool = True
    pool: PoolConfig = field(default_factory=PoolConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    def to_dict(self) -> dict:
        return json.loads(json.dumps(asdict(self)))

    def pool_seed(self, split: str) -> int:
        """Seed of a pool: ``seed`` (train), ``seed + 1`` (val), ``seed + 2`` (exact)."""
        return self.seed + POOL_SPLITS.index(split)

    def pool_count(self, split: str) -> int:
        return {"train": self.pool.train_count, "val": self.pool.val_count, "exact": self.pool.exact_count}[split]

    def pool_data(self, split: str) -> DataConfig:
        return self.val_data if split == "val" else self.train_data

    def pool_dir(self, split: str) -> Path:
        """Folder of the pool of ``split`` (``train``/``val`` DIS, ``exact``), named by a hash of what makes it."""
        key = json.dumps({"data": asdict(self.pool_data(split)), "count": self.pool_count(split),
                          "seed": self.pool_seed(split)}, sort_keys=True)
        return Path(self.pool.dir) / f"{split}_{hashlib.sha1(key.encode()).hexdigest()[:10]}"


def _scenes(spec: Any, where: str) -> tuple[tuple[str, int], ...]:
    if not isinstance(spec, Mapping):
        raise ValueError(f"{where} must map a scene kind to a list of seeds, got {spec!r}")
    return tuple((str(kind), int(seed)) for kind, seeds in spec.items() for seed in seeds)


def _build(cls: type, raw: Mapping[str, Any], where: str) -> Any:
    known = {f.name for f in fields(cls)}
    unknown = set(raw) - known
    if unknown:
        raise ValueError(f"unknown field(s) in {where}: {sorted(unknown)} (known: {sorted(known)})")
    values = {k: (tuple(v) if isinstance(v, list) else v) for k, v in raw.items()}
    return cls(**values)


def _data(raw: Mapping[str, Any], scenes_key: str, where: str) -> DataConfig:
    common = {k: v for k, v in raw.items() if k not in ("train_scenes", "val_scenes")}
    if scenes_key not in raw:
        raise ValueError(f"{where}.{scenes_key} is missing")
    return _build(DataConfig, {**common, "scenes": _scenes(raw[scenes_key], f"{where}.{scenes_key}")}, where)


def load_config(path: Path) -> RunConfig:
    """Parse a training YAML file (see ``config/train_default.yaml``)."""
    raw = yaml.safe_load(Path(path).read_text())
    if not isinstance(raw, Mapping):
        raise ValueError(f"{path}: a training config must be a YAML mapping")
    raw = dict(raw)
    for key in ("seed", "out_dir", "data"):
        if key not in raw:
            raise ValueError(f"{path}: missing top-level field {key!r}")
    data = raw.pop("data")
    train = dict(raw.pop("train", {}))
    rcr = _build(RCRConfig, train.pop("rcr", {}), "train.rcr")
    model = dict(raw.pop("model", {}))
    pool = _build(PoolConfig, raw.pop("pool", {}), "pool")
    unknown = set(raw) - {"seed", "out_dir"}
    if unknown:
        raise ValueError(f"{path}: unknown top-level field(s) {sorted(unknown)}")
    unknown_model = set(model) - {"pose_width", "intrinsics_layer"}
    if unknown_model:
        raise ValueError(f"{path}: unknown model field(s) {sorted(unknown_model)}")
    train_data, val_data = _data(data, "train_scenes", "data"), _data(data, "val_scenes", "data")
    shared = sorted(set(train_data.scenes) & set(val_data.scenes))
    if shared:
        raise ValueError(f"{path}: data.val_scenes must not include training scenes, both have {shared}")
    return RunConfig(
        seed=int(raw["seed"]),
        out_dir=str(raw["out_dir"]),
        train_data=train_data,
        val_data=val_data,
        pose_width=float(model.get("pose_width", 0.25)),
        intrinsics_layer=bool(model.get("intrinsics_layer", True)),
        pool=pool,
        train=_build(TrainConfig, {**train, "rcr": rcr}, "train"),
    )
