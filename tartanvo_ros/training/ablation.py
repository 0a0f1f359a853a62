"""Table-1-like ablations: intrinsics layer x RCR, and the up-to-scale vs the plain loss.

``python -m tartanvo_ros.training.ablation --config config/train_ablation.yaml`` trains every variant
(short runs, one after the other; resumable like any run) and writes ``ablation.json`` and
``ablation.md`` to the config's ``out_dir``. Held-out numbers are on the validation scenes, with
(``exact_rcr``: a random crop-and-resize, i.e. other focal lengths and principal points) and without
(``exact_full``: the training camera) RCR. ``updir_t`` is the up-to-scale translation loss of every
variant (comparable across losses); ``rot`` is the median rotation error (deg).
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path
from typing import Optional, Sequence

from .cli import _log, make_pools
from .config import RunConfig, load_config
from .trainer import train

VARIANTS = {
    "layer+rcr": {"intrinsics_layer": True, "rcr": True, "loss": "up_to_scale"},
    "layer, no rcr": {"intrinsics_layer": True, "rcr": False, "loss": "up_to_scale"},
    "no layer+rcr": {"intrinsics_layer": False, "rcr": True, "loss": "up_to_scale"},
    "no layer, no rcr": {"intrinsics_layer": False, "rcr": False, "loss": "up_to_scale"},
    "layer+rcr, plain loss": {"intrinsics_layer": True, "rcr": True, "loss": "plain"},
}


def variant_config(base: RunConfig, name: str) -> RunConfig:
    """``base`` with the switches of variant ``name`` and its own output folder."""
    v = VARIANTS[name]
    rcr = base.train.rcr if v["rcr"] else replace(base.train.rcr, probability=0.0)
    folder = name.replace(", ", "_").replace("+", "_").replace(" ", "-")
    return replace(base, out_dir=str(Path(base.out_dir) / folder), intrinsics_layer=bool(v["intrinsics_layer"]),
                   train=replace(base.train, rcr=rcr, loss=str(v["loss"])))


def _cell(value: Optional[float]) -> str:
    """``0.123``, or ``n/a`` for a value the run has not got (no finite training batch yet, no validation)."""
    return "n/a" if value is None else f"{value:.3f}"


def table(rows: "dict[str, dict]") -> str:
    """Markdown table of the best validation record of each variant (a variant without one: its reason)."""
    head = ("| variant | steps | train loss_t | train loss_r | held-out RCR: updir_t / loss_r / rot (deg) | "
            "held-out no RCR: updir_t / loss_r / rot (deg) |\n|---|---|---|---|---|---|\n")
    lines = []
    for name, r in rows.items():
        if "failed" in r or "step" not in r:
            lines.append(f"| {name} | x ({r.get('failed', 'no validation')}) | | | | |")
            continue
        cells = [" / ".join(_cell(r.get(f"{split}/{key}")) for key in ("updir_t", "loss_r", "rot_err_deg_median"))
                 for split in ("exact_rcr", "exact_full")]
        lines.append(f"| {name} | {r['step']} | {_cell(r.get('train_loss_t'))} | {_cell(r.get('train_loss_r'))} | "
                     f"{cells[0]} | {cells[1]} |")
    return head + "\n".join(lines) + "\n"


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tartanvo_ros.training.ablation", description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=Path, required=True)
    parser.add_argument("--only", nargs="*", choices=sorted(VARIANTS), help="run only these variants")
    args = parser.parse_args(argv)
    base = load_config(args.config)
    make_pools(base)
    rows = {}
    for name in args.only or VARIANTS:
        _log(f"ablation variant {name!r}")
        try:
            rows[name] = train(variant_config(base, name), log=_log)
        except FloatingPointError as exc:  # one diverged variant does not stop the others
            _log(f"ablation variant {name!r} failed: {exc}")
            rows[name] = {"failed": str(exc)}
    out = Path(base.out_dir)
    (out / "ablation.json").write_text(json.dumps(rows, indent=1))
    (out / "ablation.md").write_text(table(rows))
    sys.stdout.write(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
