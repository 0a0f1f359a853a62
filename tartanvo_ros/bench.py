"""Benchmark (not a test): ms per pair of the published architecture and of the default pipeline.

Run ``tartanvo-bench`` (or ``python -m tartanvo_ros.bench``). Each case runs in its own process so that
its peak RSS is its own. Cases:

- ``official-plain``: the published two-stage network as a plain port: both images' feature pyramids
  recomputed for every pair, straightforward per-displacement correlation.
- ``official-optimised``: the same network streaming (each frame encoded once, the previous frame's
  pyramid cached), matmul-based correlation, the concatenation-free decoder with the 2-channel
  predictors as matrix products (``PWCDCNet.fast``) and Winograd F(4x4, 3x3) convolutions for the
  dense blocks of levels 2-3 and the context network's first layer (its other layers too unless
  ``pwcnet.DIRECT_DILATED_CONTEXT``; ``PWCDCNet.winograd``), ``inference_mode``, freed
  memory kept by the allocator (``runtime.keep_freed_memory``, as in the node; the plain case runs with
  the default allocator).
  With ONNX Runtime installed it runs the pose network and the per-frame encoder there, as ``VOSession`` does by
  default (``inference_backend="auto"``); ``official-optimised-torch``: the same path all in torch. On AMD CPUs the
  Winograd convolutions' products, their transforms' and the few-output layers' run through oneDNN
  (``products.use_onednn_products``); ``official-optimised-bmm`` runs them through ``torch.bmm`` / ``torch.mm`` (MKL)
  instead, as on Intel CPUs, and nothing else: the context network's layers stay as this CPU runs them
  (``pwcnet.DIRECT_DILATED_CONTEXT``), so the case isolates the products' library.
- ``official-optimised-bf16``: the optimised path with the matching network under bf16 autocast
  (``precision="bf16"``), plus its deviation from fp32 on the first pair (same weights).
- ``official-lockstep``: ``official-plain`` and ``official-optimised`` in two processes (same weights and frames,
  each with its own allocator setting), timed pair by pair in turn, so that a drift of the machine's speed slows
  both alike: the robust plain/optimised ratio (its table row is the optimised side).
- ``matching-only`` / ``pose-only``: the two stages of the published network alone (640x448);
  ``pose-only-onnxruntime``: the published pose network on ONNX Runtime (``inference_backend="onnxruntime"``).
- ``default-pipeline``: the bundled default (DIS matcher + our pose network + the default epipolar
  refinement) through ``VOSession.process`` on rendered EuRoC-like 752x480 gray frames, pre/post-processing
  included; ``default-pipeline-network``: the same with ``motion="network"`` (no refinement);
  ``default-pipeline-pipelined``: the same frames through ``pipelined`` (frames admitted in order, their flows
  computed by ``recommended_matching_workers`` threads at once, overlapping the motion stage, as the offline replay
  runs), ms per frame = wall time / frames (throughput) over at least ``PIPELINED_MIN_FRAMES`` frames. These run the
  pose network as the node does (``inference_backend="auto"``: ONNX Runtime when installed; the row's ``inference_backend``);
  a ``-torch`` suffix (``default-pipeline-torch``, ``default-pipeline-pipelined-torch``) runs it on torch, a ``-balanced``
  suffix (``default-pipeline-balanced``, ``default-pipeline-pipelined-balanced``) with the ``balanced`` DIS preset
  instead of the bundled model's ``balanced-lean`` (more accurate, ~1.7x the DIS time).

Peak RSS is read right after the timed pairs (the FLOP-counting passes, bf16's fp32 comparison and the second
convolution-rate measurement run after it).

``--threads 0`` (default) uses the threads the node would: all cores for the published architecture,
``recommended_torch_threads`` (1 torch thread) for the DIS-based default pipeline.

Timings do not depend on the weights' values, so the published architecture is timed with random
weights (the official file cannot be downloaded here). The achieved fraction of the fp32 peak is given
against the largest of the theoretical peak of this CPU (cores x clock x fp32 FLOP/cycle: 32 with AVX2 FMA,
64 with two AVX-512 FMA units; the clock as the OS reports it, which on a VM can be below the turbo clock), the
rate a large fp32 matrix product reaches here and the rate of a compute-bound 3x3 convolution (both measured before
and after the cases; torch's GEMM is MKL's, which runs AVX2 code on AMD CPUs, the convolution oneDNN's), and against
the GEMM rate alone. Rates use
the FLOPs a case executes (counted as it runs); two columns divide the architecture's direct-convolution
FLOPs by the time, which is what an fp32 limit of the published architecture refers to (Winograd
convolutions execute fewer): against that run-wide peak, and against the convolution rate measured in the case's
own process when it started and right after its timing (``conv_gflops_around``; for ``official-lockstep`` the parent
measures it just before and after the interleaved pairs), a peak of the same minutes. The last column is the
host's steal time while the case was timed (``cpuinfo.steal_percent``).
"""
from __future__ import annotations

import argparse
import contextlib
import json
import multiprocessing as mp
import os
import platform
import resource
import statistics
import sys
import time
from queue import Empty
from typing import Any, Callable, Dict, List, Optional

import cv2
import numpy as np
import torch

from .checkpoint import BUNDLED_DIS_PRESET, ModelMetadata, build_model, default_checkpoint_path, load_checkpoint
from .device import DeviceError, resolve_device
from .network import VONet, correlation, correlation_reference, products
from .network.onnx_backend import OnnxEncoder, OnnxPoseNet, wants_onnxruntime
from .network.pwcnet import FLOW_NORM
from .pipeline import PipelineConfig, VOSession, pipelined, recommended_torch_threads, use_recommended_opencv_threads
from .preprocess import Intrinsics
from .bench_node import DOMAIN_ID
from .cpuinfo import cpu_info, cpu_times, steal_percent
from .runtime import keep_freed_memory


def _frames(n: int, height: int, width: int, seed: int = 0) -> List[np.ndarray]:
    """A sequence of textured frames panning right by 2 px per frame (uint8 BGR)."""
    rng = np.random.default_rng(seed)
    base = cv2.resize(rng.integers(0, 256, (height // 6, (width + 2 * n) // 6), dtype=np.uint8), (width + 2 * n, height))
    return [np.ascontiguousarray(np.repeat(base[:, 2 * i : 2 * i + width, None], 3, axis=2)) for i in range(n)]


def _rendered_frames(n: int) -> "tuple[List[np.ndarray], Intrinsics]":
    """``n`` rendered EuRoC-like 752x480 gray frames (EuRoC cam0 is mono8; synthetic room, MAV trajectory, 20 Hz)
    and their intrinsics."""
    from .synthetic.sequence import Sequence, SequenceSpec
    from .training.evaluate import EUROC_PINHOLE

    spec = SequenceSpec(n_frames=n, scene_kind="room", trajectory_kind="mav", level="medium", seed=7, rate_hz=20.0,
                        camera=EUROC_PINHOLE)
    frames = [np.ascontiguousarray(f.image) for f in Sequence(spec).frames()]
    c = EUROC_PINHOLE
    return frames, Intrinsics(c.fx, c.fy, c.cx, c.cy, c.width, c.height)


def _tensor(img: np.ndarray, device: torch.device) -> torch.Tensor:
    return torch.from_numpy(img[:448, :640].transpose(2, 0, 1).astype(np.float32) / 255.0)[None].to(device)


def _time(fn: Callable[[int], Any], repeats: int, warmup: int, device: torch.device) -> List[float]:
    for i in range(warmup):
        fn(i)
    out = []
    for i in range(repeats):
        if device.type == "cuda":
            torch.cuda.synchronize()
        start = time.perf_counter()
        fn(warmup + i)
        if device.type == "cuda":
            torch.cuda.synchronize()
        out.append((time.perf_counter() - start) * 1e3)
    return out


def _timed_on_host(
    result: Dict[str, Any], measure: Callable[[], List[float]], conv_before: Optional[float] = None, conv_threads: int = 0
) -> List[float]:
    """``measure()``'s times. Puts into ``result`` the host's steal time during it (``host_steal_pct``, None off
    Linux) and this process's peak RSS right after it (``peak_rss_mb``); with ``conv_before`` (a
    ``measured_conv_gflops(conv_threads)`` taken when the case's process started) also that rate and the same
    measured right after the timing (``conv_gflops_around``).

    On a virtual machine a busy host takes CPU time from the guest, or slows its cores without taking time (a
    neighbour on the same core or memory): a case timed in such a spell reads slow. The steal is the whole guest's, so
    only a benchmark with nothing else running attributes it to its cases. The convolution rate of the same minutes
    is the peak that the case's fraction is fairest against: the run-wide peak, measured before and after all the
    cases, can come from another spell. The peak RSS is read before the second convolution, whose buffers would
    otherwise count."""
    before = cpu_times()
    times = measure()
    result["host_steal_pct"] = steal_percent(before, cpu_times())
    result["peak_rss_mb"] = _peak_rss_mb()
    if conv_before is not None:
        result["conv_gflops_around"] = [conv_before, measured_conv_gflops(conv_threads)]
    return times


def init_he_normal_(module: torch.nn.Module) -> None:
    """He-normal weights and U(-0.05, 0.05) biases in place, from torch's global generator (the scheme of the
    reference's golden vectors: activations and flows of realistic size)."""
    with torch.no_grad():
        for name, p in module.named_parameters():
            if name.endswith("bias"):
                p.uniform_(-0.05, 0.05)
            else:
                p.normal_(0.0, float(np.sqrt(2.0 / np.prod(p.shape[1:]))))


def _official_model(device: torch.device, plain: bool) -> VONet:
    """The published architecture with ``init_he_normal_`` weights (the bf16 deviation depends on realistic
    activations; timing does not)."""
    torch.manual_seed(0)
    model = VONet().eval()
    init_he_normal_(model)
    model = model.to(device)
    model.flowNet.correlation_fn = correlation_reference if plain else correlation
    model.flowNet.fast = not plain
    return model


def _count_gflop(fn: Callable[[], Any]) -> float:
    """GFLOP that ``fn`` executes, counted by torch's FLOP counter. oneDNN's matrix product (``products``' on AMD
    CPUs) is invisible to that counter, so the count runs them as ``torch.bmm`` / ``torch.mm``: the same arithmetic.
    It switches a module-wide setting: call it only while no other thread runs the network (the benchmark counts
    after timing)."""
    from torch.utils.flop_counter import FlopCounterMode

    counter = FlopCounterMode(display=False)
    with products.torch_products(), counter:
        fn()
    return counter.get_total_flops() / 1e9


def _streaming_step(
    model: VONet, frames: List[torch.Tensor], layer: torch.Tensor, bf16: bool, onnx: bool = False
) -> Callable[[int], Any]:
    """Pair ``(i, i + 1)`` of the optimised streaming path: each frame encoded once, the previous pyramid cached.

    ``bf16``: the matching network under bf16 autocast, as ``PipelineConfig(precision="bf16")`` runs it. ``onnx``: the
    pose network (and, in fp32, the encoder) on ONNX Runtime, as ``VOSession`` runs them with ``inference_backend``
    ``auto`` when it is installed.
    """
    cache: Dict[int, Any] = {}
    threads = torch.get_num_threads()
    encode: Callable[[torch.Tensor], Any] = OnnxEncoder(model.flowNet, 448, 640, threads) if onnx and not bf16 else model.encode
    onnx_pose = OnnxPoseNet(model.flowPoseNet, threads) if onnx else None

    def arithmetic() -> "contextlib.AbstractContextManager[Any]":
        return torch.autocast(layer.device.type, dtype=torch.bfloat16) if bf16 else contextlib.nullcontext()

    def step(i: int) -> Any:
        prev = cache.pop(i, None)
        with arithmetic():
            if prev is None:
                prev = encode(frames[i])
            cur = encode(frames[i + 1])
            flow = model.flowNet.decode(prev, cur).float()
        cache[i + 1] = cur
        if onnx_pose is not None:
            return flow, torch.from_numpy(onnx_pose(torch.cat((flow, layer), dim=1).numpy()))
        return flow, model.pose_from_flow(flow, layer)

    return step


def _bf16_deviation(model: VONet, frames: List[torch.Tensor], layer: torch.Tensor, bf16_step: Callable[[int], Any]) -> Dict[str, float]:
    """Flow end-point error (px of the 640x448 input) and relative pose difference of bf16 against fp32, pair (0, 1)."""
    flow32, pose32 = model.forward_features(model.encode(frames[0]), model.encode(frames[1]), layer)
    flow16, pose16 = bf16_step(0)
    epe = ((flow16 - flow32) * FLOW_NORM).norm(dim=1).flatten()
    return {
        "flow_px_median": float((flow32 * FLOW_NORM).norm(dim=1).median()),
        "epe_px_median": float(epe.median()),
        "epe_px_p99": float(epe.quantile(0.99)),
        "epe_px_max": float(epe.max()),
        "pose_rel_max": float((pose16 - pose32).abs().max() / pose32.abs().max()),
    }


PIPELINED_MIN_FRAMES = 60
"""The pipelined case streams at least this many frames: its throughput is wall time / frames, and a short stream
would be dominated by the start (flows of later frames already under way) and the final drain."""


def _time_pipelined(session: VOSession, frames: List[np.ndarray], k: Intrinsics) -> List[float]:
    """``[ms per frame]``: the wall time from the first frame handed to ``pipelined`` to its last result, over the
    frames (the results come in bursts, so per-result intervals say nothing; one throughput figure)."""
    start = time.perf_counter()
    count = sum(1 for _ in pipelined(session, ((i, f, i * 50_000_000, k) for i, f in enumerate(frames))))
    return [(time.perf_counter() - start) * 1e3 / count]


def _official_step(name: str, repeats: int, device: torch.device) -> "tuple[Callable[[int], Any], Callable[[], Dict[str, Any]]]":
    """The per-pair step of an official-architecture case, and a function that counts its GFLOP per pair (and, for
    bf16, its deviation from fp32). Call that one after the timing: its passes would otherwise raise the peak RSS.

    GFLOP: ``gflop_per_pair`` is what the step executes (counted as it runs, under the caller's
    ``inference_mode``: Winograd convolutions count their products and transforms), ``gflop_direct_per_pair``
    the same pair with direct convolutions (the architecture's arithmetic, which the fp32 limit refers to).
    """
    frames = [_tensor(f, device) for f in _frames(repeats + 3, 448, 640)]
    layer = torch.rand(1, 2, 112, 160, device=device)
    model = _official_model(device, plain=(name == "official-plain"))
    if name == "official-plain":
        step: Callable[[int], Any] = lambda i: model(frames[i], frames[i + 1], layer)  # noqa: E731
    elif name.startswith("official-optimised"):
        step = _streaming_step(model, frames, layer, bf16=name.endswith("-bf16"), onnx=_uses_onnx(name, device))
    elif name == "matching-only":
        step = lambda i: model.flowNet(frames[i], frames[i + 1])  # noqa: E731
    elif name == "pose-only":
        flow = torch.rand(1, 2, 112, 160, device=device)
        step = lambda i: model.pose_from_flow(flow, layer)  # noqa: E731
    elif name == "pose-only-onnxruntime":
        flow = torch.rand(1, 2, 112, 160, device=device)
        runner = OnnxPoseNet(model.flowPoseNet, threads=torch.get_num_threads())
        x = torch.cat((flow, layer), dim=1).numpy()
        step = lambda i: runner(x)  # noqa: E731
    else:
        raise ValueError(f"unknown case {name!r}")
    if name == "official-optimised-bmm":
        step = _with_bmm_products(step)
    def count() -> Dict[str, Any]:
        # A streaming step(0) starts without a cached pyramid and encodes both frames: one encoder pass is not per pair.
        encoder = _count_gflop(lambda: model.encode(frames[0])) if name.startswith("official-optimised") else 0.0
        counts: Dict[str, Any] = {}
        # ONNX Runtime's arithmetic is invisible to torch's counter: count the same networks in torch.
        counted = step
        if name == "pose-only-onnxruntime":
            counted = lambda i: model.pose_from_flow(flow, layer)  # noqa: E731
        elif name.startswith("official-optimised") and _uses_onnx(name, device):
            counted = _streaming_step(model, frames, layer, bf16=name.endswith("-bf16"))
        for key, use_winograd in (("gflop_per_pair", True), ("gflop_direct_per_pair", False)):
            model.flowNet.winograd = use_winograd
            counts[key] = _count_gflop(lambda: counted(0)) - encoder
        model.flowNet.winograd = True
        if name.endswith("-bf16"):
            counts["deviation_from_fp32"] = _bf16_deviation(model, frames, layer, step)
        return counts

    return step, count


def _with_bmm_products(step: Callable[[int], Any]) -> Callable[[int], Any]:
    """``step`` with every ``products`` product through ``torch.bmm`` / ``torch.mm`` (``official-optimised-bmm``), the
    module's setting restored after each call."""
    def bmm_step(i: int) -> Any:
        with products.torch_products():
            return step(i)

    return bmm_step


def _uses_onnx(name: str, device: torch.device) -> bool:
    """Whether an official case runs parts on ONNX Runtime: ``official-optimised`` (and its bf16 variant) as a session
    with ``inference_backend`` ``auto`` would (CPU, onnxruntime installed), ``official-optimised-torch`` never."""
    backend = "torch" if name.endswith("-torch") else PipelineConfig.inference_backend
    return name.startswith("official-optimised") and wants_onnxruntime(backend, device.type)


def _setup_process(name: str, threads: int) -> None:
    """Threads and allocator of a case's process: our paths run with the node's allocator setting, the plain port not."""
    torch.set_num_threads(threads or os.cpu_count() or 1)
    if name != "official-plain":
        keep_freed_memory()


def _lockstep_worker(name: str, repeats: int, device_name: str, threads: int, conn: Any) -> None:
    """One side of ``official-lockstep``: set up ``name``, warm up, then time pair ``i`` each time the parent sends it."""
    _setup_process(name, threads)
    device = resolve_device(device_name)
    with torch.inference_mode():
        step, count = _official_step(name, repeats, device)
        step(0)
        conn.send("ready")
        while (i := conn.recv()) is not None:
            conn.send(_time(lambda _: step(i), 1, 0, device)[0])
        rss = _peak_rss_mb()
        conn.send((count(), rss))


def _receive(conn: Any, proc: Any, name: str) -> Any:
    """The next message from a lock-step worker; a clear error instead of waiting forever if the worker died."""
    while not conn.poll(1.0):
        if not proc.is_alive():
            raise RuntimeError(f"the {name} process of official-lockstep exited with code {proc.exitcode} (its traceback is above)")
    return conn.recv()


def run_lockstep(repeats: int, device_name: str, threads: int) -> Dict[str, Any]:
    """``official-lockstep``: the plain port and the optimised path in two processes (each with its own allocator
    setting), timed pair by pair in turn, the order reversed every other pair, one running while the other waits:
    a drift of the machine's speed then slows both alike."""
    ctx = mp.get_context("spawn")
    device = resolve_device(device_name)
    cpu_threads = threads or os.cpu_count() or 1
    conv_threads = cpu_threads if device.type == "cpu" else 0
    names = ("official-plain", "official-optimised")
    pipes, procs, gflop = {}, {}, {}
    for name in names:
        parent, child = ctx.Pipe()
        procs[name] = ctx.Process(target=_lockstep_worker, args=(name, repeats, device_name, threads, child))
        procs[name].start()
        pipes[name] = parent
    try:
        for name in names:
            _receive(pipes[name], procs[name], name)  # set up and warmed up
        times: Dict[str, List[float]] = {name: [] for name in names}

        def interleaved() -> List[float]:
            for i in range(1, repeats + 1):
                for name in names if i % 2 else names[::-1]:
                    pipes[name].send(i)
                    times[name].append(_receive(pipes[name], procs[name], name))
            return times["official-optimised"]

        # The steal and the convolution rates around the pairs, measured here (this process's peak RSS is not the case's).
        host: Dict[str, Any] = {}
        _timed_on_host(host, interleaved, measured_conv_gflops(conv_threads) if conv_threads else None, conv_threads)
        rss = {}
        for name in names:
            pipes[name].send(None)
            gflop[name], rss[name] = _receive(pipes[name], procs[name], name)
            procs[name].join()
    finally:
        for proc in procs.values():
            if proc.is_alive():
                proc.kill()
    plain, optimised = times["official-plain"], times["official-optimised"]
    return {
        "case": "official-lockstep", "device": device_name,
        "inference_backend": "onnxruntime" if _uses_onnx("official-optimised", device) else "torch",
        "threads": cpu_threads,
        "ms": optimised, "ms_median": statistics.median(optimised), "ms_p90": float(np.percentile(optimised, 90)),
        "fps": 1e3 / statistics.median(optimised), "peak_rss_mb": rss["official-optimised"],
        **gflop["official-optimised"], "plain_ms": plain, "plain_ms_median": statistics.median(plain),
        "ratio": statistics.median(plain) / statistics.median(optimised),
        **{key: host[key] for key in ("host_steal_pct", "conv_gflops_around") if key in host},
    }


BALANCED_PRESET = "balanced"
"""The DIS preset of the ``-balanced`` default-pipeline cases (the bundled model's until session 11; more accurate)."""
PIPELINE_CASE_OPTIONS = ("network", "pipelined", "torch", "balanced")
"""Suffixes a ``default-pipeline`` case name may combine, in any order (``default-pipeline-pipelined-balanced``)."""


def default_pipeline_options(name: str) -> "frozenset[str]":
    """The suffixes of a ``default-pipeline[-...]`` case name; ``ValueError`` for an unknown or repeated one."""
    parts = name.split("-")[2:] if name == "default-pipeline" or name.startswith("default-pipeline-") else None
    if parts is None or any(p not in PIPELINE_CASE_OPTIONS for p in parts) or len(set(parts)) != len(parts):
        raise ValueError(f"unknown case {name!r}: default-pipeline takes the suffixes {', '.join(PIPELINE_CASE_OPTIONS)}")
    return frozenset(parts)


def run_case(name: str, repeats: int, device_name: str, threads: int) -> Dict[str, Any]:
    """Time one case in this process; returns its statistics (ms per pair, FLOPs, peak RSS).

    ``threads`` 0: all cores for the published architecture, ``recommended_torch_threads`` for the default pipeline.
    """
    _setup_process(name, threads)
    device = resolve_device(device_name)
    result: Dict[str, Any] = {"case": name, "device": device_name, "threads": torch.get_num_threads()}
    published = name.startswith("official") or name in ("matching-only", "pose-only", "pose-only-onnxruntime")
    # The convolution rate of the same minutes, for the fraction of the peak: measured first, while this process is
    # small (its buffers then stay below the case's own peak RSS), and again right after the timing.
    conv_threads = torch.get_num_threads() if published and device.type == "cpu" else 0
    conv_before = measured_conv_gflops(conv_threads) if conv_threads else None
    with torch.inference_mode():
        if published:
            step, count = _official_step(name, repeats, device)
            if name.startswith("official-optimised"):
                onnx = "onnxruntime (pose network only)" if name.endswith("-bf16") else "onnxruntime"
                result["inference_backend"] = onnx if _uses_onnx(name, device) else "torch"
            times = _timed_on_host(result, lambda: _time(step, repeats, warmup=1, device=device), conv_before, conv_threads)
            result.update(count())  # after the peak RSS was read: its passes would raise it
        elif name.startswith("default-pipeline"):
            options = default_pipeline_options(name)
            path = default_checkpoint_path()
            preset = BALANCED_PRESET if "balanced" in options else None  # None: the checkpoint's
            if path.exists():
                model = load_checkpoint(path, device=device_name, dis_preset=preset)
                result["model"] = str(path)
            else:
                model = build_model(ModelMetadata(matcher="dis", pose_width=0.25, dis_preset=preset or BUNDLED_DIS_PRESET))
                result["model"] = "architecture of the default (DIS + width-0.25 pose net), random weights: bundled file missing"
            result["dis_preset"] = model.flowNet.preset
            result["threads"] = threads or recommended_torch_threads(model)
            torch.set_num_threads(result["threads"])
            motion = "network" if "network" in options else PipelineConfig.motion
            backend = "torch" if "torch" in options else PipelineConfig.inference_backend
            session = VOSession(model, PipelineConfig(device=device_name, motion=motion, inference_backend=backend))
            result["inference_backend"] = session.inference_backend
            pipelined_case = "pipelined" in options
            frames_np, k = _rendered_frames(max(repeats, PIPELINED_MIN_FRAMES) + 2 if pipelined_case else repeats + 2)
            if pipelined_case:
                # as the offline replay (each case runs in its own process)
                result["opencv_threads"] = use_recommended_opencv_threads(model)
                times = _timed_on_host(result, lambda: _time_pipelined(session, frames_np, k))
            else:
                session.process(frames_np[0], 0, k)
                times = _timed_on_host(
                    result, lambda: _time(lambda i: session.process(frames_np[i + 1], (i + 1) * 50_000_000, k), repeats, 1, device))
        else:
            raise ValueError(f"unknown case {name!r}")
    result["ms"] = times
    if "-pipelined" in name:  # one throughput figure: wall time / frames (the intervals come in bursts)
        result["ms_median"], result["ms_p90"] = times[0], None
    else:
        result["ms_median"], result["ms_p90"] = statistics.median(times), float(np.percentile(times, 90))
    result["fps"] = 1e3 / result["ms_median"]
    if device.type == "cuda":
        result["peak_cuda_mb"] = torch.cuda.max_memory_allocated(device) / 2**20
    return result


def _peak_rss_mb() -> float:
    """Peak RSS of this process so far, MiB (``ru_maxrss`` is KiB on Linux)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _mib(value: Optional[float]) -> str:
    """``"406 MiB"``, or ``"n/a"`` where the size could not be read (``/proc`` unreadable)."""
    return "n/a" if value is None else f"{value:.0f} MiB"


def _worker(args: "tuple[str, int, str, int]", queue: "mp.Queue[Dict[str, Any]]") -> None:
    queue.put(run_case(*args))


def run_isolated(name: str, repeats: int, device: str, threads: int) -> Dict[str, Any]:
    """Run one case in a fresh process (so peak RSS is per case; ``official-lockstep`` runs two)."""
    if name == "official-lockstep":
        return run_lockstep(repeats, device, threads)
    ctx = mp.get_context("spawn")
    queue: "mp.Queue[Dict[str, Any]]" = ctx.Queue()
    proc = ctx.Process(target=_worker, args=((name, repeats, device, threads), queue))
    proc.start()
    while True:
        try:
            result = queue.get(timeout=1.0)
            break
        except Empty:
            if not proc.is_alive():
                raise RuntimeError(f"the {name} process exited with code {proc.exitcode} (its traceback is above)") from None
    proc.join()
    return result


def run_rounds(cases: List[str], rounds: int, repeats: int, device: str, threads: int) -> List[List[Dict[str, Any]]]:
    """``rounds`` passes over ``cases``, each case in its own process, the order reversed every other pass (so that
    a drift of the machine's speed during a pass does not always favour the same case)."""
    return [[run_isolated(c, repeats, device, threads) for c in (cases if i % 2 == 0 else cases[::-1])] for i in range(rounds)]


def median_round(runs: List[Dict[str, Any]]) -> Dict[str, Any]:
    """The run of one case whose median is the median over rounds (lower middle for an even count), with every
    round's median under ``ms_median_rounds``."""
    ordered = sorted(runs, key=lambda r: r["ms_median"])
    chosen = dict(ordered[(len(ordered) - 1) // 2])
    chosen["ms_median_rounds"] = [r["ms_median"] for r in runs]
    return chosen


def theoretical_peak_gflops(threads: int) -> float:
    """cores x clock x fp32 FLOP/cycle (AVX-512 assumed to have two FMA units). The clock is the maximum (turbo)
    frequency where cpufreq reports it, else /proc/cpuinfo's ``cpu MHz`` (on a VM: the nominal clock, which turbo
    can exceed; ``fp32_peak_gflops`` then takes the measured GEMM when that is higher)."""
    cpu = cpu_info()
    mhz = 2000.0 if cpu.mhz is None else cpu.mhz
    try:
        with open("/sys/devices/system/cpu/cpu0/cpufreq/cpuinfo_max_freq") as fh:
            mhz = max(mhz, int(fh.read()) / 1e3)
    except (OSError, ValueError):
        pass
    per_cycle = 64 if "avx512f" in cpu.flags else 32 if "fma" in cpu.flags else 16
    return threads * mhz / 1e3 * per_cycle


def fp32_peak_gflops(theoretical: float, measured: "List[float]") -> float:
    """The peak the % columns use: the larger of the theoretical peak and the best measured rate (GEMM or
    convolution; a measured rate above the theoretical one means the clock is higher than reported). The true peak
    may be higher still, so the fractions are upper bounds."""
    return max([theoretical, *measured])


def _best_gflops(op: Callable[[], Any], flop: float, repeats: int) -> float:
    op()
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        op()
        best = min(best, time.perf_counter() - start)
    return flop / best / 1e9


def measured_gemm_gflops(threads: int, n: int = 2048, repeats: int = 5) -> float:
    """Best fp32 GFLOP/s of an n x n matrix product on ``threads`` threads (an achievable peak; torch's GEMM is
    MKL's, which runs AVX2 code on AMD CPUs, so this can be half of what the convolutions reach there)."""
    torch.set_num_threads(threads)
    a, b = torch.randn(n, n), torch.randn(n, n)
    return _best_gflops(lambda: torch.mm(a, b), 2 * n**3, repeats)


CONV_PEAK_SHAPE = (128, 128, 112, 160)
"""(in channels, out channels, height, width) of ``measured_conv_gflops``' 3x3 convolution: the size of the wide
layers of PWC-Net's level-2 dense block, large enough to be bound by arithmetic."""


def measured_conv_gflops(threads: int, repeats: int = 5) -> float:
    """Best fp32 GFLOP/s of a 3x3 convolution (oneDNN, ``CONV_PEAK_SHAPE``) on ``threads`` threads: an achievable
    peak that, unlike the GEMM, uses AVX-512 on AMD CPUs too."""
    torch.set_num_threads(threads)
    cin, cout, h, w = CONV_PEAK_SHAPE
    x, weight = torch.randn(1, cin, h, w), torch.randn(cout, cin, 3, 3)
    with torch.inference_mode():
        return _best_gflops(lambda: torch.nn.functional.conv2d(x, weight, padding=1), 2 * cin * cout * 9 * h * w, repeats)


SIMD_FLAGS = ("avx2", "avx512f", "amx_tile")
"""The /proc/cpuinfo flags ``machine_description`` names: they decide which kernels MKL, oneDNN and OpenCV run."""


def machine_description(cpuinfo: str = "/proc/cpuinfo") -> str:
    """CPU model, its SIMD flags of ``SIMD_FLAGS``, logical CPUs, the optimised path's matrix products' library (oneDNN
    or torch's), torch and Python."""
    cpu = cpu_info(cpuinfo)
    flags = [f for f in SIMD_FLAGS if f in cpu.flags]
    library = "oneDNN" if products.use_onednn_products else "torch (MKL)"
    return (f"{cpu.model or platform.processor() or platform.machine()} ({' '.join(flags) or 'no AVX2'}), "
            f"{os.cpu_count()} logical CPUs, matrix products: {library}, "
            f"torch {torch.__version__}, Python {platform.python_version()}")


def _percent(value: Optional[float]) -> str:
    """``12.3 %``, or ``unknown`` for None."""
    return "unknown" if value is None else f"{value:.1f} %"


def format_table(results: List[Dict[str, Any]], peak_gflops: float, gemm_gflops: float) -> str:
    """Markdown table of the cases; % columns against the fp32 peak (``fp32_peak_gflops``) and the measured GEMM.

    The rate columns use the FLOPs a case executes; the ``direct-conv.`` columns divide the architecture's
    direct-convolution count by the time instead: above 100 % means faster than any direct-convolution fp32
    implementation could run on this CPU (Winograd convolutions execute fewer FLOPs). The first of them is against
    ``peak_gflops``; the second against the faster of the two convolution rates measured around the case
    (``conv_gflops_around``: when its process started and right after its timing; for the lock-step pair, by the
    parent around the interleaved pairs): a peak of the same minutes, which the host's drift between the cases does
    not skew. The peaks are the CPU's: the % columns read n/a for a case on CUDA. ``ms/pair`` of a
    pipelined case is its throughput (wall time / frames), so it has no p90. ``host steal %``: the CPU time the
    hypervisor took from this guest while the case was timed (``cpuinfo.steal_percent``; - where unknown).
    """
    rows = [
        "| case | device | threads | ms/pair median | p90 | frames/s | GFLOP/pair executed (direct conv.) | GFLOP/s | "
        "% fp32 peak | % GEMM | direct-conv. GFLOP / time, % fp32 peak | the same, % of the conv. rate around the case | "
        "peak RSS MiB | host steal % |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        gflop = r.get("gflop_per_pair")
        direct = r.get("gflop_direct_per_pair", gflop)
        seconds = r["ms_median"] / 1e3
        if gflop and r["case"].endswith("-bf16"):
            flops = f"{gflop:.1f} ({direct:.1f}) | {gflop / seconds:.0f} | n/a (bf16) | n/a (bf16) | n/a (bf16) | n/a (bf16)"
        elif gflop and str(r["device"]).startswith("cuda"):
            flops = f"{gflop:.1f} ({direct:.1f}) | {gflop / seconds:.0f} | n/a (GPU) | n/a (GPU) | n/a (GPU) | n/a (GPU)"
        elif gflop:
            rate = gflop / seconds
            around = r.get("conv_gflops_around")
            local = f"{100 * direct / seconds / max(around):.0f} (of {max(around):.0f})" if around else "-"
            flops = (f"{gflop:.1f} ({direct:.1f}) | {rate:.0f} | {100 * rate / peak_gflops:.0f} | {100 * rate / gemm_gflops:.0f} | "
                     f"{100 * direct / seconds / peak_gflops:.0f} | {local}")
        else:
            flops = "- | - | - | - | - | -"
        p90 = "-" if r["ms_p90"] is None else f"{r['ms_p90']:.1f}"
        memory = f"{r['peak_rss_mb']:.0f}" + (f" (GPU {r['peak_cuda_mb']:.0f})" if "peak_cuda_mb" in r else "")
        steal = "-" if r.get("host_steal_pct") is None else f"{r['host_steal_pct']:.1f}"
        rows.append(
            f"| {r['case']}{f' ({backend})' if (backend := r.get('inference_backend')) else ''} | {r['device']} | {r['threads']} | {r['ms_median']:.1f} | {p90} | {r['fps']:.1f} | {flops} | {memory} | {steal} |"
        )
    return "\n".join(rows)


def main(argv: "List[str] | None" = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--cases", nargs="+", default=["official-plain", "official-optimised", "matching-only", "pose-only",
                                                       "default-pipeline", "default-pipeline-pipelined"])
    parser.add_argument("--repeats", type=int, default=10, help="timed pairs per case (after one warm-up)")
    parser.add_argument("--device", default="cpu", help="cpu or cuda")
    parser.add_argument("--threads", type=int, default=0,
                        help="torch intra-op threads (0: all cores for the published network, the node's choice for the default pipeline)")
    parser.add_argument("--peak-gflops", type=float, default=None, help="theoretical fp32 peak, GFLOP/s (default: from /proc/cpuinfo)")
    parser.add_argument("--rounds", type=int, default=1,
                        help="passes over the cases (order reversed every other pass); the table shows the median pass per case")
    parser.add_argument("--node", action="store_true", help="also measure the node end to end over DDS")
    parser.add_argument("--node-frames", type=int, default=300,
                        help="frames of the node measurement (default 300: a p99 of ~300 latencies)")
    parser.add_argument("--node-rate-hz", type=float, default=10.0,
                        help="camera rate of the node measurement (10: below the node's capacity, so latency is not queueing)")
    parser.add_argument("--node-domain-id", type=int, default=DOMAIN_ID, choices=range(0, 233), metavar="ID",
                        help=f"ROS domain of the node measurement (default {DOMAIN_ID}; localhost-only discovery either way)")
    parser.add_argument("--json", help="also write all results to this JSON file")
    args = parser.parse_args(argv)
    try:
        resolve_device(args.device)
    except DeviceError as exc:
        print(f"tartanvo-bench: {exc}", file=sys.stderr)
        return 2
    if args.rounds < 1:
        parser.error("--rounds must be >= 1")
    peak_threads = args.threads or os.cpu_count() or 1
    # before and after the passes: the host's speed drifts
    gemm_runs, conv_runs = [measured_gemm_gflops(peak_threads)], [measured_conv_gflops(peak_threads)]
    passes = run_rounds(args.cases, args.rounds, args.repeats, args.device, args.threads)
    gemm_runs.append(measured_gemm_gflops(peak_threads))
    conv_runs.append(measured_conv_gflops(peak_threads))
    results = [median_round([r for p in passes for r in p if r["case"] == c]) for c in args.cases]
    theoretical = args.peak_gflops or theoretical_peak_gflops(peak_threads)
    peak = fp32_peak_gflops(theoretical, [] if args.peak_gflops else gemm_runs + conv_runs)
    gemm = max(gemm_runs)
    print(f"machine: {machine_description()}")
    print(f"fp32 on {peak_threads} threads: theoretical peak {theoretical:.0f} GFLOP/s, 2048^3 GEMM measured "
          f"{gemm_runs[0]:.0f} before / {gemm_runs[1]:.0f} after the cases, 3x3 convolution "
          f"{'x'.join(map(str, CONV_PEAK_SHAPE))} {conv_runs[0]:.0f} / {conv_runs[1]:.0f}; "
          f"% columns against {peak:.0f} (the largest)")
    print(format_table(results, peak, gemm))
    by = {r["case"]: r for r in results}
    if "official-plain" in by and "official-optimised" in by:
        ratios = [next(r for r in p if r["case"] == "official-plain")["ms_median"]
                  / next(r for r in p if r["case"] == "official-optimised")["ms_median"] for p in passes]
        per_pass = ", ".join(f"{x:.2f}x" for x in ratios)
        print(f"official architecture, streaming: plain/optimised = {statistics.median(ratios):.2f}x"
              + (f" (median of the passes' ratios: {per_pass})" if len(ratios) > 1 else ""))
    if "official-lockstep" in by:
        ratios = [next(r for r in p if r["case"] == "official-lockstep")["ratio"] for p in passes]
        lock = by["official-lockstep"]
        print(f"official architecture in lockstep (plain port and optimised path in two processes, timed pair by pair in "
              f"turn): plain {lock['plain_ms_median']:.1f} ms, optimised {lock['ms_median']:.1f} ms"
              + (" (the median pass)" if len(ratios) > 1 else "") + f"; plain/optimised {statistics.median(ratios):.2f}x"
              + (f" (median of the passes' ratios: {', '.join(f'{x:.2f}x' for x in ratios)})" if len(ratios) > 1 else ""))
    if "official-optimised-bf16" in by:
        d = by["official-optimised-bf16"]["deviation_from_fp32"]
        print(f"bf16 against fp32 (same random weights, bench pair 0-1): flow EPE median {d['epe_px_median']:.3f} px, "
              f"p99 {d['epe_px_p99']:.3f} px, max {d['epe_px_max']:.3f} px (flow median {d['flow_px_median']:.2f} px); "
              f"pose max relative difference {d['pose_rel_max']:.4f}")
        if "official-plain" in by:
            print(f"official architecture, bf16: plain fp32/bf16 = "
                  f"{by['official-plain']['ms_median'] / by['official-optimised-bf16']['ms_median']:.2f}x")
    if "default-pipeline" in by:
        print(f"default pipeline model: {by['default-pipeline']['model']}")
    node_result = None
    if args.node:
        from .bench_node import run_node_benchmark

        node_result = run_node_benchmark(frames=args.node_frames, rate_hz=args.node_rate_hz, domain_id=args.node_domain_id)
        before, after = node_result["pipeline_compute_ms_before_after"]
        print(
            f"node end to end (image published -> odometry received, DDS localhost, {node_result['rate_hz']:.0f} Hz, "
            f"{node_result['latency_samples']} latencies after the warm-up): "
            f"p50 {node_result['latency_ms_p50']:.1f} ms, p99 {node_result['latency_ms_p99']:.1f} ms, "
            f"{node_result['odometry_received']}/{node_result['frames_published'] - 1} odometry messages, "
            f"node peak RSS {_mib(node_result['node_peak_rss_mb'])}; pipeline compute on the same frames "
            f"{node_result['pipeline_compute_ms_median']:.1f} ms (median back to back: {before:.1f} before, {after:.1f} after "
            f"the node): p99 = {node_result['p99_over_compute']:.2f}x compute; the node's "
            f"own inference {node_result['node_inference_ms_mean']:.1f} ms: p99 = {node_result['p99_over_node_inference']:.2f}x"
        )
        print(
            f"the same frames through VOSession.process in this process, paced at {node_result['rate_hz']:.0f} Hz as the "
            f"node gets them (no DDS): p50 {node_result['paced_compute_ms_p50']:.1f} ms, p99 "
            f"{node_result['paced_compute_ms_p99']:.1f} ms (p99 = {node_result['paced_p99_over_compute']:.2f}x the "
            f"back-to-back compute); the node's p50 latency is "
            f"{node_result['latency_ms_p50'] - node_result['paced_compute_ms_p50']:.1f} ms above it, its p99 "
            f"{node_result['p99_over_paced_p99']:.2f}x the paced p99; host steal "
            f"{_percent(node_result['host_steal_pct'])} during the node's stream, "
            f"{_percent(node_result['paced_host_steal_pct'])} during the paced compute"
        )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"machine": machine_description(), "peak_gflops": peak, "theoretical_gflops": theoretical,
                       "gemm_gflops": gemm_runs, "conv_gflops": conv_runs, "results": results,
                       "passes": passes, "node": node_result}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
