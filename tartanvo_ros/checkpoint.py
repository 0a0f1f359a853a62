"""Loading and saving TartanVO checkpoints, safely (``torch.load(weights_only=True)``) and strictly.

Two formats are accepted:
- the authors' release (``tartanvo_1914.pkl``): a bare state dict of the two-stage network, 248 tensors,
  optionally with the ``module.`` prefix of ``nn.DataParallel``, zip or legacy (PyTorch 1.4) serialisation;
- the project's own format: ``{"format": FORMAT_NAME, "version": 1, "state_dict": ..., "metadata": ...}``
  where ``metadata`` records the architecture (matcher, pose-net width), ``pose_std``, ``flow_norm`` and
  what the model was trained on. Weights may be stored in float16; they are loaded as float32.

Every problem (missing file, truncated file, unsafe pickle, missing/unexpected keys, wrong shapes) raises
``CheckpointError`` naming it; a model is never returned with weights that were not loaded.
"""
from __future__ import annotations

import datetime
import os
import pickle
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Union

import torch
import torch.nn as nn

from .device import resolve_device
from .errors import CheckpointError
from .network import FLOW_NORM, POSE_STD, DISMatcher, VONet
from .network.matching import DIS_PRESETS

FORMAT_NAME = "tartanvo_ros.checkpoint"
FORMAT_VERSION = 1
MATCHERS = ("network", "dis")
PathLike = Union[str, "os.PathLike[str]"]


BARE_STATE_DICT_TRAINED_ON = "not recorded: a bare state dict in the layout of the authors' tartanvo_1914.pkl (TartanAir, if it is that file)"
"""What a bare state dict (no project metadata) says about its training: nothing; the layout is the release's."""


@dataclass(frozen=True)
class ModelMetadata:
    """What a checkpoint contains and how its outputs are scaled."""

    matcher: str = "network"  # "network" (PWC-DC weights in the file) or "dis" (OpenCV DIS, no weights)
    pose_width: float = 1.0
    pose_std: tuple = POSE_STD
    flow_norm: float = FLOW_NORM
    dis_preset: str = "medium"
    trained_on: str = BARE_STATE_DICT_TRAINED_ON
    training: Dict[str, Any] = field(default_factory=dict)
    source: str = "official"

    def __post_init__(self) -> None:
        if self.matcher not in MATCHERS:
            raise CheckpointError(f"metadata.matcher must be one of {MATCHERS}, got {self.matcher!r}")
        if len(self.pose_std) != 6:
            raise CheckpointError(f"metadata.pose_std must have 6 numbers, got {list(self.pose_std)}")
        if self.flow_norm != FLOW_NORM:  # the matchers and the pose network's input scaling are built for it
            raise CheckpointError(f"metadata.flow_norm must be {FLOW_NORM} (the published network's), got {self.flow_norm}")


def build_model(meta: ModelMetadata) -> VONet:
    """An untrained two-stage network with the architecture described by ``meta``."""
    matcher = DISMatcher(meta.dis_preset) if meta.matcher == "dis" else None
    return VONet(matcher=matcher, pose_width=meta.pose_width)


def _read(path: Path) -> Any:
    if not path.exists():
        raise CheckpointError(f"checkpoint file not found: {path}")
    if not path.is_file():
        raise CheckpointError(f"checkpoint path is not a file: {path}")
    if path.stat().st_size == 0:
        raise CheckpointError(f"checkpoint file is empty: {path}")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        message = str(exc).lower()  # a refused global: "Unsupported global" (recent torch), "Unsupported class" (older)
        if "unsupported global" not in message and "unsupported class" not in message:  # garbage: "invalid load key"
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise CheckpointError(f"cannot read {path}: corrupt or not a PyTorch checkpoint ({first})") from exc
        raise CheckpointError(
            f"refused to load {path}: it holds pickled objects other than tensors and plain containers "
            f"(weights_only loading; such a file could run code). Details: {exc}"
        ) from exc
    except (RuntimeError, EOFError, OSError, ValueError, KeyError, IndexError, UnicodeDecodeError) as exc:
        raise CheckpointError(f"cannot read {path}: truncated, corrupt or not a PyTorch checkpoint ({exc})") from exc


def _strip_prefix(state: Mapping[str, Any]) -> Dict[str, Any]:
    keys = list(state.keys())
    if keys and all(isinstance(k, str) and k.startswith("module.") for k in keys):
        return {k[len("module.") :]: v for k, v in state.items()}
    return dict(state)


def _check_state(model: nn.Module, state: Mapping[str, Any], path: Path) -> Dict[str, torch.Tensor]:
    expected = model.state_dict()
    not_tensor = [k for k, v in state.items() if not isinstance(v, torch.Tensor)]
    if not_tensor:
        raise CheckpointError(f"{path}: entries that are not tensors: {not_tensor[:5]}")
    missing = [k for k in expected if k not in state]
    unexpected = [k for k in state if k not in expected]
    problems = []
    if missing:
        problems.append(f"{len(missing)} missing key(s), e.g. {missing[:5]}")
    if unexpected:
        problems.append(f"{len(unexpected)} unexpected key(s), e.g. {unexpected[:5]}")
    shapes = [
        f"{k}: file {tuple(state[k].shape)} vs network {tuple(v.shape)}"
        for k, v in expected.items()
        if k in state and tuple(state[k].shape) != tuple(v.shape)
    ]
    if shapes:
        problems.append(f"{len(shapes)} shape mismatch(es): {shapes[:5]}")
    if problems:
        raise CheckpointError(f"{path} does not fit the network: " + "; ".join(problems))
    not_float = [f"{k} ({state[k].dtype})" for k, v in expected.items() if v.is_floating_point() and not state[k].is_floating_point()]
    if not_float:
        raise CheckpointError(f"{path}: integer or boolean tensors where the network has float weights: {not_float[:5]}")
    bad = [k for k, v in state.items() if v.is_floating_point() and not torch.isfinite(v).all()]
    if bad:
        raise CheckpointError(f"{path}: non-finite weights in {bad[:5]}")
    return {k: v.to(expected[k].dtype) for k, v in state.items()}


def _metadata_from(raw: Mapping[str, Any], path: Path) -> ModelMetadata:
    if raw.get("version") != FORMAT_VERSION:
        raise CheckpointError(f"{path}: unsupported checkpoint version {raw.get('version')!r} (need {FORMAT_VERSION})")
    meta = raw.get("metadata")
    if not isinstance(meta, Mapping):
        raise CheckpointError(f"{path}: project checkpoint without a 'metadata' dictionary")
    known = {f for f in ModelMetadata.__dataclass_fields__}
    unknown = set(meta) - known
    if unknown:
        raise CheckpointError(f"{path}: unknown metadata field(s) {sorted(unknown)}")
    values = dict(meta)
    try:
        if "pose_std" in values:
            values["pose_std"] = tuple(float(x) for x in values["pose_std"])
        return ModelMetadata(**values)
    except CheckpointError as exc:
        raise CheckpointError(f"{path}: {exc}") from None
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{path}: invalid metadata ({exc})") from None


def read_checkpoint(path: PathLike) -> "tuple[ModelMetadata, Dict[str, torch.Tensor]]":
    """Metadata and (unchecked) state dict of a checkpoint file in either format."""
    p = Path(path)
    raw = _read(p)
    if not isinstance(raw, Mapping):
        raise CheckpointError(f"{p}: not a checkpoint (top-level object is {type(raw).__name__}, not a dictionary)")
    if raw.get("format") == FORMAT_NAME:
        meta = _metadata_from(raw, p)
        state = raw.get("state_dict")
        if not isinstance(state, Mapping):
            raise CheckpointError(f"{p}: project checkpoint without a 'state_dict' dictionary")
        return meta, _strip_prefix(state)
    if not raw or not all(isinstance(k, str) for k in raw):
        raise CheckpointError(f"{p}: not a checkpoint (no string-keyed tensors)")
    return ModelMetadata(), _strip_prefix(raw)


def load_checkpoint(
    path: PathLike, device: Union[str, torch.device] = "cpu", matcher: Optional[str] = None, dis_preset: Optional[str] = None
) -> VONet:
    """The two-stage model of a checkpoint, in eval mode on ``device``.

    ``matcher`` overrides the matching stage: ``"dis"`` runs OpenCV DIS in front of the file's pose
    network (the file's PWC-Net weights, if any, are still checked but not used); ``"network"``
    requires PWC-Net weights in the file. ``dis_preset`` overrides the DIS preset of the file's metadata
    (a DIS matcher only). The model carries its ``ModelMetadata`` as ``model.metadata``.
    """
    device = resolve_device(device)
    meta, state = read_checkpoint(path)
    try:
        model = build_model(meta)
    except ValueError as exc:  # e.g. a pose_width or dis_preset the architecture does not accept
        raise CheckpointError(f"{path}: metadata describes no buildable model ({exc})") from None
    checked = _check_state(model, state, Path(path))
    model.load_state_dict(checked, strict=True)
    if matcher is not None and matcher != meta.matcher:
        if matcher not in MATCHERS:
            raise CheckpointError(f"matcher must be one of {MATCHERS}, got {matcher!r}")
        if matcher == "network":
            raise CheckpointError(f"{path} has no matching-network weights (matcher={meta.matcher!r}); use matcher='dis'")
        meta = ModelMetadata(**{**asdict(meta), "matcher": matcher})
        model.flowNet = DISMatcher(meta.dis_preset)
    if dis_preset is not None:
        if meta.matcher != "dis":
            raise CheckpointError(f"dis_preset applies to the DIS matcher; {path} runs matcher={meta.matcher!r} (use matcher='dis')")
        if dis_preset not in DIS_PRESETS:
            raise CheckpointError(f"dis_preset must be one of {sorted(DIS_PRESETS)}, got {dis_preset!r}")
        if dis_preset != meta.dis_preset:
            meta = ModelMetadata(**{**asdict(meta), "dis_preset": dis_preset})
            model.flowNet = DISMatcher(dis_preset)
    model.metadata = meta  # type: ignore[assignment]
    return model.to(device).eval()


def save_checkpoint(model: VONet, meta: ModelMetadata, path: PathLike, half: bool = False) -> None:
    """Write ``model`` in the project's format, atomically (temp file + rename). ``half`` stores float16."""
    state = {k: (v.half() if half and v.is_floating_point() else v).detach().cpu().clone() for k, v in model.state_dict().items()}
    info = asdict(meta)
    info["pose_std"] = list(meta.pose_std)
    info["training"] = {**info["training"], "saved_utc": datetime.datetime.now(datetime.timezone.utc).isoformat()}
    payload = {"format": FORMAT_NAME, "version": FORMAT_VERSION, "state_dict": state, "metadata": info}
    atomic_torch_save(payload, Path(path))


def atomic_torch_save(obj: object, path: Path) -> None:
    """``torch.save`` to a temporary file beside ``path``, flushed to disk, then renamed: neither a crash nor a power
    loss leaves a half-written file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            torch.save(obj, fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


BUNDLED_DIS_PRESET = "balanced-lean"
"""The DIS preset in the bundled model's metadata (what a random-weight stand-in for it uses when the file is missing)."""


def default_checkpoint_path() -> Path:
    """The model bundled with the package (DIS matcher + our trained pose network)."""
    return Path(__file__).resolve().parent / "models" / "tartanvo_ros_default.pt"
