"""Cached pools of training pairs, generated once to disk: DIS-flow pairs (rendering + DIS, ~0.3 s a pair)
and exact-flow pairs (quarter-resolution ray casting, ~30 ms a pair).

Layout: ``DIR/manifest.json`` (data config, seed, count) and ``DIR/shard_XXXXX.npz`` with
``SHARD_SIZE`` pairs each (an exact pool stores no ``flow_dis``). Pair ``i`` is drawn from ``numpy.random.default_rng([seed, i])``, so the
pool does not depend on how many workers made it, and an interrupted generation resumes by making
only the missing shards. Flows are stored in float16 pixels of the 640x448 image.
"""
from __future__ import annotations

import json
import multiprocessing as mp
import os
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Optional

import cv2
import numpy as np
import numpy.typing as npt

from ..evaluation.io import atomic_write_text
from ..network.matching import create_dis
from ..preprocess import Intrinsics, NET_HEIGHT, NET_WIDTH
from .data import PROFILES, DataConfig, PairSample, SceneBank, dis_sample, exact_sample

SHARD_SIZE = 32


@dataclass
class Pool:
    """Pairs of a pool in memory: exact and (DIS pools) DIS flow (N, 2, 112, 160) float16 px and their geometry."""

    flow_exact: npt.NDArray[np.float16]
    valid: npt.NDArray[np.bool_]
    intrinsics: npt.NDArray[np.float64]  # (N, 4) fx, fy, cx, cy of the 640x448 image
    T_c1_c2: npt.NDArray[np.float64]  # (N, 4, 4) optical frames
    parallax_px: npt.NDArray[np.float64]
    profile: npt.NDArray[np.int64]  # index into PROFILES
    flow_dis: Optional[npt.NDArray[np.float16]] = None

    def __len__(self) -> int:
        return int(self.flow_exact.shape[0])

    def sample(self, i: int, exact: bool = False) -> PairSample:
        """Pair ``i`` as a ``PairSample`` with the DIS flow (or the exact flow), float32."""
        fx, fy, cx, cy = (float(v) for v in self.intrinsics[i])
        if not exact and self.flow_dis is None:
            raise ValueError("this pool holds exact flow only")
        flow = (self.flow_exact if exact or self.flow_dis is None else self.flow_dis)[i].astype(np.float32)
        return PairSample(flow, self.valid[i], Intrinsics(fx, fy, cx, cy, NET_WIDTH, NET_HEIGHT),
                          self.T_c1_c2[i], float(self.parallax_px[i]), PROFILES[int(self.profile[i])])


def _manifest(config: DataConfig, count: int, seed: int, with_dis: bool) -> dict:
    return {"data": asdict(config), "count": count, "seed": seed, "shard_size": SHARD_SIZE, "dis": with_dis}


_WORKER: dict = {}


def _init_worker(config: DataConfig) -> None:
    cv2.setNumThreads(1)
    _WORKER["bank"] = SceneBank(config)
    _WORKER["dis"] = create_dis(config.dis_preset)


def _make_shard(args: "tuple[Path, int, int, int, bool]") -> int:
    out_dir, shard, count, seed, with_dis = args
    bank, dis = _WORKER["bank"], _WORKER["dis"]
    rows = []
    for i in range(shard * SHARD_SIZE, min(count, (shard + 1) * SHARD_SIZE)):
        rng = np.random.default_rng([seed, i])
        if with_dis:
            s, exact = dis_sample(rng, bank, dis)
        else:
            s = exact_sample(rng, bank)
            exact = s.flow
        k = s.intrinsics
        rows.append((s.flow, exact, s.valid, (k.fx, k.fy, k.cx, k.cy), s.T_c1_c2, s.parallax_px, PROFILES.index(s.profile)))
    cols = list(zip(*rows))
    path = out_dir / f"shard_{shard:05d}.npz"
    fd, tmp = tempfile.mkstemp(dir=out_dir, suffix=".npz.tmp")
    with os.fdopen(fd, "wb") as fh:
        arrays = {"flow_dis": np.stack(cols[0]).astype(np.float16)} if with_dis else {}
        np.savez(fh, **arrays, flow_exact=np.stack(cols[1]).astype(np.float16), valid=np.stack(cols[2]), intrinsics=np.array(cols[3]), T_c1_c2=np.stack(cols[4]),
                 parallax_px=np.array(cols[5]), profile=np.array(cols[6], dtype=np.int64))
    os.replace(tmp, path)
    return len(rows)


def generate_pool(config: DataConfig, out_dir: Path, count: int, seed: int, workers: int = 1,
                  progress: Optional[Callable[[int, int], None]] = None, with_dis: bool = True) -> Path:
    """Make the missing shards of a pool of ``count`` DIS (or exact-only) pairs in ``out_dir``; returns ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    manifest = _manifest(config, count, seed, with_dis)
    mpath = out_dir / "manifest.json"
    if mpath.exists():
        old = json.loads(mpath.read_text())
        if old != json.loads(json.dumps(manifest)):
            raise ValueError(f"{out_dir} holds a pool made with other settings; delete it or choose another folder")
    else:
        atomic_write_text(mpath, json.dumps(manifest, indent=1))  # a cut-short manifest would refuse the pool later
    n_shards = (count + SHARD_SIZE - 1) // SHARD_SIZE
    todo = [s for s in range(n_shards) if not (out_dir / f"shard_{s:05d}.npz").exists()]
    done = (n_shards - len(todo)) * SHARD_SIZE
    jobs = [(out_dir, s, count, seed, with_dis) for s in todo]
    if not jobs:
        return out_dir
    if workers <= 1:
        _init_worker(config)
        results = map(_make_shard, jobs)
        for n in results:
            done += n
            if progress:
                progress(min(done, count), count)
    else:
        with mp.get_context("fork").Pool(workers, _init_worker, (config,)) as pool:
            for n in pool.imap_unordered(_make_shard, jobs):
                done += n
                if progress:
                    progress(min(done, count), count)
    return out_dir


def load_pool(out_dir: Path) -> Pool:
    """All shards of a complete pool (DIS or exact-only)."""
    out_dir = Path(out_dir)
    mpath = out_dir / "manifest.json"
    if not mpath.exists():
        raise FileNotFoundError(f"no DIS pool in {out_dir} (manifest.json missing); generate it first")
    count = int(json.loads(mpath.read_text())["count"])
    shards = sorted(out_dir.glob("shard_*.npz"))
    parts = [dict(np.load(p)) for p in shards]
    n = sum(len(p["profile"]) for p in parts)
    if n != count:
        raise ValueError(f"DIS pool {out_dir} is incomplete: {n} of {count} pairs")
    return Pool(**{key: np.concatenate([p[key] for p in parts]) for key in parts[0]})
