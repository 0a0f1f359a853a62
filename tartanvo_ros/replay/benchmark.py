"""Offline replay speed (a benchmark, not a test): a 30 s EuRoC-like recording, 600 frames of 752x480.

``python -m tartanvo_ros.replay.benchmark [--checkpoint FILE] [--dis-preset NAME] [--inference-backend NAME] [--frames 600]
[--distinct 20] [--threads 0]``

Renders ``distinct`` consecutive frames with the synthetic renderer and plays them forwards and backwards
(0, 1, ..., n-1, n-2, ..., 0, 1, ...: the camera flies back and forth, no jumps; new stamps, 20 Hz) into a EuRoC
ASL folder of ``frames`` images (rendering all 600 would take as long as replaying them), then times:

- ``read_rectify_s``: reading the PNGs and rectifying them (plumb_bob), no network;
- ``replay_loop_s``: the offline loop through the pipeline (``runtime_s`` of ``metrics.json``), and ``replay_cpu_s``,
  the CPU time the process used meanwhile (all threads: ``replay_cpu_s / replay_loop_s`` is the number of cores kept
  busy; on this shared VM the CPU time of the same work drifts with the host's load);
- ``replay_total_s``: the whole ``replay()`` call: opening, model load excluded, loop, results written;
- ``dis_reference_ms``: the host's speed just before and just after the replay, as one DIS flow of the run's preset
  on one thread (median of ``REFERENCE_CALLS`` on the recording's first pair at 640x448). The shared VM's speed
  drifts by up to 2x; the replay time scales with it, so a run is judged together with this number;
- ``host_steal_pct``: the CPU time the hypervisor took from this guest during the ``replay()`` call
  (``tartanvo_ros.cpuinfo.steal_percent``; None where unknown). A slow spell can also come with little steal (a busy
  neighbour on the same core or memory): the DIS reference shows both kinds.

Without ``--checkpoint`` the bundled model is used if installed, else a random-weight model of the
bundled architecture (DIS matcher, quarter-width pose network): timing does not depend on weight values.
Prints one JSON object.
"""
from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any, Optional

import numpy as np

from tartanvo_ros.network.matching import DIS_PRESETS
from tartanvo_ros.network.onnx_backend import BACKENDS


def make_recording(folder: Path, frames: int, distinct: int, seed: int = 0) -> Path:
    """A EuRoC ASL folder of ``frames`` images at 20 Hz, ``distinct`` rendered 752x480 frames back and forth; no ground truth."""
    from tartanvo_ros.synthetic.bags import euroc_spec
    from tartanvo_ros.synthetic.euroc import write_euroc

    spec = euroc_spec(n_frames=distinct, seed=seed)
    mav0 = write_euroc(folder, spec)
    shutil.rmtree(mav0 / "state_groundtruth_estimate0")
    names = [f"{s}.png" for s in spec.stamps_ns()]
    step = round(1e9 / spec.rate_hz)
    rows = ["#timestamp [ns],filename"]
    period = max(1, 2 * distinct - 2)
    order = [i % period if i % period < distinct else period - i % period for i in range(frames)]
    rows += [f"{spec.start_ns + i * step},{names[j]}" for i, j in enumerate(order)]
    (mav0 / "cam0" / "data.csv").write_text("\n".join(rows) + "\n")
    return folder


def _model(checkpoint: Optional[Path], dis_preset: Optional[str]) -> tuple[Any, str]:
    from tartanvo_ros.checkpoint import BUNDLED_DIS_PRESET, ModelMetadata, build_model, default_checkpoint_path, load_checkpoint

    path = checkpoint or default_checkpoint_path()
    if path.exists():
        model = load_checkpoint(path, dis_preset=dis_preset)
        return model, f"{path} (DIS {model.metadata.dis_preset})" if model.metadata.matcher == "dis" else str(path)
    meta = ModelMetadata(matcher="dis", pose_width=0.25, trained_on="random init (benchmark)", dis_preset=dis_preset or BUNDLED_DIS_PRESET)
    model = build_model(meta)
    setattr(model, "metadata", meta)  # as load_checkpoint does
    return model.eval(), "random weights, DIS matcher, pose_width 0.25 (bundled model not installed)"


REFERENCE_CALLS = 15
"""DIS flows timed for one ``dis_reference_ms`` value."""


def dis_reference_ms(first: np.ndarray, second: np.ndarray, preset: str, calls: int = REFERENCE_CALLS) -> float:
    """Median ms of one single-threaded DIS flow (``preset``) between two frames at the network's 640x448."""
    import cv2

    from tartanvo_ros.network.matching import create_dis
    from tartanvo_ros.preprocess import apply_transform, network_transform

    transform = network_transform(first.shape[1], first.shape[0])
    a, b = (apply_transform(image, transform) for image in (first, second))
    dis = create_dis(preset)
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        times = []
        for _ in range(calls):
            start = time.perf_counter()
            dis.calc(a, b, None)
            times.append(time.perf_counter() - start)
    finally:
        cv2.setNumThreads(threads)
    return 1e3 * float(np.median(times))


class _NoMotion:
    """A motion source that does nothing (times reading and rectification alone)."""

    def process(self, image: np.ndarray, stamp_ns: int, k: object) -> None:
        return None


def run(checkpoint: Optional[Path], frames: int, distinct: int, threads: int, dis_preset: Optional[str] = None,
        inference_backend: str = "auto") -> dict[str, Any]:
    """Build the recording in a temp folder, time the stages, return the numbers."""
    import torch

    from tartanvo_ros.checkpoint import BUNDLED_DIS_PRESET
    from tartanvo_ros.cpuinfo import cpu_times, steal_percent
    from tartanvo_ros.pipeline import (
        PipelineConfig,
        VOSession,
        recommended_matching_workers,
        recommended_torch_threads,
        use_recommended_opencv_threads,
    )
    from tartanvo_ros.replay.harness import offline_runner, replay
    from tartanvo_ros.replay.offline import PipelineMotion, rectified_input, run_offline
    from tartanvo_ros.replay.recording import EuRoCRecording
    from tartanvo_ros.runtime import keep_freed_memory

    with tempfile.TemporaryDirectory(prefix="replay_bench_") as tmp:
        folder = make_recording(Path(tmp) / "euroc", frames, distinct)
        with EuRoCRecording(folder) as recording:
            start = time.perf_counter()
            run_offline(recording.frames(), _NoMotion())
            read_rectify_s = time.perf_counter() - start
            pair = [rectified_input(frame)[0] for frame in itertools.islice(recording.frames(), 2)]
        model, model_desc = _model(checkpoint, dis_preset)
        reference_preset = model.metadata.dis_preset if model.metadata.matcher == "dis" else BUNDLED_DIS_PRESET
        reference_before = dis_reference_ms(pair[0], pair[1], reference_preset)
        threads = threads or recommended_torch_threads(model)
        torch.set_num_threads(threads)
        opencv_threads = use_recommended_opencv_threads(model)  # as tartanvo-replay does
        keep_freed_memory()  # as tartanvo-replay does
        session = VOSession(model, PipelineConfig(inference_backend=inference_backend))
        runner = offline_runner(PipelineMotion(session))
        start, cpu_start, host_start = time.perf_counter(), time.process_time(), cpu_times()
        metrics = replay(folder, Path(tmp) / "out", runner)
        total_s, cpu_s = time.perf_counter() - start, time.process_time() - cpu_start
        steal = steal_percent(host_start, cpu_times())
        reference_after = dis_reference_ms(pair[0], pair[1], reference_preset)
    return {
        "frames": frames,
        "resolution": "752x480 (EuRoC cam0, plumb_bob, rectified per frame)",
        "model": model_desc,
        "torch_threads": threads,
        "inference_backend": session.inference_backend,
        "matching_workers": recommended_matching_workers(model),
        "opencv_threads": opencv_threads,
        "cpu": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "read_rectify_s": round(read_rectify_s, 2),
        "replay_loop_s": round(float(metrics["runtime_s"]), 2),
        "replay_total_s": round(total_s, 2),
        "replay_cpu_s": round(cpu_s, 2),
        "fps": round(frames / float(metrics["runtime_s"]), 1),
        "target_s": 15.0,
        "dis_reference_preset": reference_preset,
        "dis_reference_ms": [round(reference_before, 1), round(reference_after, 1)],
        "host_steal_pct": None if steal is None else round(steal, 1),
    }


def main(argv: Optional[list[str]] = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", type=Path)
    p.add_argument("--dis-preset", choices=sorted(DIS_PRESETS), help="DIS preset (default: the checkpoint's)")
    p.add_argument("--frames", type=int, default=600)
    p.add_argument("--distinct", type=int, default=20)
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: automatic, as the node and the CLI)")
    p.add_argument("--inference-backend", choices=BACKENDS, default="auto", help="inference backend (as tartanvo-replay)")
    args = p.parse_args(argv)
    result = run(args.checkpoint, args.frames, args.distinct, args.threads, args.dis_preset, args.inference_backend)
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
