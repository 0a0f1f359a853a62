"""``tartanvo-train --config config/train_default.yaml``: make the data pools (once), then train (or resume).

``--pool-only`` stops after the pools; ``--export PATH`` copies the run's best checkpoint to PATH
(e.g. ``tartanvo_ros/models/tartanvo_ros_default.pt``) after training.
"""
from __future__ import annotations

import argparse
import shutil
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Optional, Sequence

from ..checkpoint import load_checkpoint
from .config import RunConfig, load_config
from .pool import generate_pool
from .trainer import train


def _log(text: str) -> None:
    sys.stderr.write(f"[{time.strftime('%H:%M:%S')}] {text}\n")
    sys.stderr.flush()


def make_pools(config: RunConfig) -> None:
    """Generate the missing shards of the validation and train DIS pools and of the exact pool."""
    for split in ("val", "train", "exact"):
        count = config.pool_count(split)
        if not count:
            continue
        folder = config.pool_dir(split)
        _log(f"pool {split}: {count} pairs in {folder}")
        generate_pool(config.pool_data(split), folder, count, config.pool_seed(split), config.pool.workers,
                      progress=lambda done, total: _log(f"  {split} pool {done}/{total}"), with_dis=split != "exact")


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="tartanvo-train", description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=Path, required=True, help="training YAML (see config/train_default.yaml)")
    parser.add_argument("--out-dir", type=str, help="override out_dir of the config")
    parser.add_argument("--max-minutes", type=float, help="override train.max_minutes (wall-time limit)")
    parser.add_argument("--pool-only", action="store_true", help="only generate the pools")
    parser.add_argument("--export", type=Path, help="copy the best checkpoint here when training ends")
    args = parser.parse_args(argv)
    try:
        config = load_config(args.config)
    except (OSError, ValueError) as exc:
        parser.error(f"bad config {args.config}: {exc}")
    if args.out_dir:
        config = replace(config, out_dir=args.out_dir)
    if args.max_minutes is not None:
        config = replace(config, train=replace(config.train, max_minutes=args.max_minutes))
    if args.export and not config.intrinsics_layer:  # before the run, not after it
        parser.error("--export needs a model with the intrinsics layer (the two-stage model requires it)")
    make_pools(config)
    if args.pool_only:
        return 0
    try:
        best = train(config, log=_log)
    except FloatingPointError as exc:  # diverged: said in one line, the last good weights are in resume.pt
        _log(f"error: {exc}")
        return 1
    _log(f"best: step {best.get('step')} val_loss {best['val_loss']:.4f}")
    if args.export:
        src = Path(config.out_dir) / "best.pt"
        if not src.is_file():
            _log(f"error: nothing to export: no {src} (the run stopped before its first validation, every "
                 f"{config.train.val_every} steps, or no validation loss was finite)")
            return 1
        load_checkpoint(src)  # refuse to export a file that does not load
        args.export.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, args.export)
        _log(f"exported {src} -> {args.export}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
