"""The stateful frame-to-frame VO session shared by the ROS node and the replay harness (no ROS imports).

Per frame: prepare the image (resize/crop to 640x448, intrinsics layer), encode it once for the matcher,
compute flow to the previous frame, run the pose network, de-normalise with ``pose_std`` and convert the
motion from the TartanAir camera frame to the ROS optical frame.

Outputs are in the camera's optical frame: ``T_prev_curr`` (4x4) is the pose of the current camera in the
previous camera's optical frame, with a unit-length translation (monocular: direction only).
"""
from __future__ import annotations

import contextlib
import logging
import math
import os
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Iterable, Iterator, Optional, TypeVar, Union

import cv2
import numpy as np
import numpy.typing as npt
import torch

from .background import run_ahead
from .device import resolve_device
from .errors import InputError
from .geometry import R_BASE_OPTICAL, R_TARTAN_OPTICAL, change_basis, make_transform, matrix_from_rotvec, se3_inverse
from .network import DISMatcher, VONet
from .network.onnx_backend import BACKENDS, BackendError, OnnxEncoder, OnnxPoseNet, wants_onnxruntime
from .refinement import correspondences_from_flow, essential_matrix_motion, flow_covariance, refine_motion, sampson_distances
from .preprocess import (
    NET_HEIGHT,
    NET_WIDTH,
    ImageTransform,
    Intrinsics,
    apply_transform,
    intrinsics_layer,
    network_transform,
    to_network_tensor_layout,
)

LOG = logging.getLogger(__name__)
FloatArray = npt.NDArray[np.float64]

TEXTURE_GRADIENT_THRESHOLD = 8.0
"""Sobel magnitude (grey levels per pixel) above which a pixel counts as textured."""


@dataclass(frozen=True)
class MotionEstimate:
    """Relative motion between two frames, plus the evidence the covariance model uses."""

    T_prev_curr: FloatArray
    """Pose of the current optical frame in the previous one; translation has unit length (zero if the network's
    translation vanishes, norm <= ``ZERO_TRANSLATION_NORM``)."""
    translation_norm_raw: float
    """Norm of the de-normalised network translation before it was made unit length (a confidence cue)."""
    flow_median_px: float
    """Median flow magnitude in pixels of the 640x448 network image."""
    texture_fraction: float
    """Fraction of textured pixels (Sobel magnitude > TEXTURE_GRADIENT_THRESHOLD) in the current frame."""
    epipolar_residual_px: float
    """Median Sampson distance (px) of the flow to the epipolar geometry of the estimated motion."""
    inference_ms: float


@dataclass
class _Frame:
    stamp_ns: int
    features: Any
    gray: Optional[npt.NDArray[np.uint8]]
    """The 640x448 grayscale network image, kept when the motion stage refines (the next pair's flow noise)."""
    intrinsics: Intrinsics
    """The frame's intrinsics and size: a frame is paired only with a previous frame of the same."""


@dataclass(frozen=True)
class PendingPair:
    """The output of ``VOSession.admit``: an accepted frame paired with the previous one, input of ``VOSession.flow``."""

    stamp_ns: int
    prev_stamp_ns: int
    """Stamp of the previous frame, the pair's first."""
    prev_features: Any
    features: Any
    """Both frames' matcher features (DIS: the 640x448 gray images; PWC-Net: the feature pyramids)."""
    gray: npt.NDArray[np.uint8]
    """The current frame's 640x448 grayscale network image."""
    prev_gray: Optional[npt.NDArray[np.uint8]]
    """The previous frame's network image when the motion stage refines (``flow`` derives the flow's noise from it)."""
    net_intrinsics: Intrinsics
    layer: torch.Tensor
    admit_ms: float


@dataclass(frozen=True)
class MatchedPair:
    """The output of ``VOSession.match`` (or ``flow``): a frame's flow from the previous frame, input of ``VOSession.estimate``."""

    stamp_ns: int
    prev_stamp_ns: int
    """Stamp of the previous frame (``estimate`` starts the refinement from that frame's own motion too)."""
    flow: torch.Tensor
    """(1, 2, 112, 160) flow / ``flow_norm`` as the matcher returned it (on the matcher's device)."""
    flow_px: FloatArray
    """(2, 112, 160) the same flow in pixels of the 640x448 network image (``estimate`` rejects it if not finite)."""
    gray: npt.NDArray[np.uint8]
    """The current frame's 640x448 grayscale network image (its texture is measured in the motion stage)."""
    prev_flow_cov: Optional[FloatArray]
    """Covariance (3, 112, 160) px^2 of the flow's cells (``refinement.flow_covariance`` of the previous frame,
    from which the flow is measured); None unless the motion stage refines."""
    net_intrinsics: Intrinsics
    """Pinhole intrinsics of the 640x448 network image."""
    layer: torch.Tensor
    """(1, 2, 112, 160) intrinsics layer on the session's device."""
    match_ms: float
    """Compute time of the matching stage (admission and flow)."""


MOTION_SOURCES = ("network", "refined", "essential")
PRECISIONS = ("fp32", "bf16")
ESSENTIAL_START_SUBSAMPLE = 3
"""The essential-matrix start of the refinement uses every 3rd correspondence (RANSAC cost; it is refined on all)."""
ESSENTIAL_START_MAX_ITERATIONS = 100
"""RANSAC iterations at most for that start: it is one of two starts, so a pair it cannot solve in 100 iterations
(inliers well under half) costs ~45 ms instead of ~0.45 s and is left to the network's start."""


@dataclass
class PipelineConfig:
    """Options of a VO session."""

    device: str = "cpu"
    max_gap_ns: int = 1_000_000_000
    """Pairs further apart than this are not matched: pairing restarts at the newer frame."""
    motion: str = "refined"
    """Default ``refined`` (measured: it lowers the per-frame translation-direction error of the bundled
    model from ~20 to ~1.5 deg on held-out synthetic recordings, see the README). ``network`` (the pose network), ``refined`` (robust epipolar Gauss-Newton on the same flow, started
    from the network's motion, from the essential-matrix solution and, for consecutive pairs, from the previous
    pair's refined motion, the best kept; see ``refinement.refine_motion`` and ``VOSession.estimate``) or
    ``essential`` (classical RANSAC baseline on the same flow)."""
    refine_iterations: int = 8
    correspondence_stride: int = 4
    """Use every n-th quarter-resolution flow cell in each direction for the epipolar residual and refinement."""
    precision: str = "fp32"
    """Arithmetic of the matching network: ``fp32``, or ``bf16`` (``torch.autocast``; fast only where the CPU has
    AMX / AVX512-BF16 or on a GPU; measured deviation from fp32 in the README). The pose network and the motion
    stage stay fp32; a DIS matcher has no network, so ``bf16`` is refused with it."""
    inference_backend: str = "auto"
    """``network.onnx_backend.BACKENDS``: what runs the pose network and (fp32) PWC-Net's feature encoder on the CPU.
    ONNX Runtime is faster than torch there (pose network ~2x, encoder ~1.3x on these CPUs; outputs equal to ~1e-6
    relative, docs/speed_history.md); its thread count is torch's when the session is created."""

    def __post_init__(self) -> None:
        if self.motion not in MOTION_SOURCES:
            raise InputError(f"motion must be one of {MOTION_SOURCES}, got {self.motion!r}")
        if self.precision not in PRECISIONS:
            raise InputError(f"precision must be one of {PRECISIONS}, got {self.precision!r}")
        if self.inference_backend not in BACKENDS:
            raise InputError(f"inference_backend must be one of {BACKENDS}, got {self.inference_backend!r}")
        if self.max_gap_ns <= 0 or self.refine_iterations < 0 or self.correspondence_stride < 1:
            raise InputError(
                f"invalid pipeline options: max_gap_ns={self.max_gap_ns} (> 0), refine_iterations="
                f"{self.refine_iterations} (>= 0), correspondence_stride={self.correspondence_stride} (>= 1)"
            )


def recommended_torch_threads(model: VONet, cpu_count: Optional[int] = None) -> int:
    """CPU threads for torch with this model: 1 with the DIS matcher, all cores with the matching network.

    With DIS the pose network is small and a second torch thread mostly spins while OpenCV's DIS threads need
    the cores (measured on the 2 cores of the Intel development host, 2026-12-13: 25-29 ms per frame with 1 thread against 30-31 ms with 2).
    """
    if isinstance(model.flowNet, DISMatcher):
        return 1
    return max(1, cpu_count if cpu_count is not None else (os.cpu_count() or 1))


ZERO_TRANSLATION_NORM = 1e-12
"""De-normalised network translation norm at or below which the direction is undefined: a zero translation."""


def motion_from_network_output(pose_normalised: npt.ArrayLike, pose_std: "tuple[float, ...]") -> "tuple[FloatArray, float]":
    """(6,) network output -> (T_prev_curr in the optical frame with unit translation, or zero where it vanishes; raw
    translation norm).

    The network predicts ``[t, r] / pose_std`` in the TartanAir frame (x forward, y right, z down),
    with ``r`` a rotation vector and the motion ``T_t^-1 T_{t+1}``.
    """
    p = np.asarray(pose_normalised, dtype=np.float64).reshape(6) * np.asarray(pose_std, dtype=np.float64)
    t, r = p[:3], p[3:]
    norm = float(np.linalg.norm(t))
    direction = t / norm if norm > ZERO_TRANSLATION_NORM else np.zeros(3)
    T_tartan = make_transform(matrix_from_rotvec(r), direction)
    return change_basis(T_tartan, R_TARTAN_OPTICAL.T), norm


def texture_fraction(gray: npt.NDArray[np.uint8]) -> float:
    """Fraction of pixels whose Sobel gradient magnitude exceeds ``TEXTURE_GRADIENT_THRESHOLD``."""
    gx = cv2.Sobel(gray, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(gray, cv2.CV_32F, 0, 1, ksize=3)
    # Sobel 3x3 gain is 8 per unit gradient (a power of two: comparing against 8 x threshold is exact).
    textured = cv2.compare(cv2.magnitude(gx, gy), 8.0 * TEXTURE_GRADIENT_THRESHOLD, cv2.CMP_GT)
    return cv2.countNonZero(textured) / float(gray.size)


class VOSession:
    """Frame-to-frame visual odometry over a stream of images of one camera.

    ``process`` returns the motion from the previous accepted frame, or ``None`` for the first frame
    (or after a restart). It raises ``InputError`` for an unusable frame: if the frame itself is unusable
    (bad image, stamp, size) the state is left as it was; if only the pair's motion failed (non-finite flow or
    pose), the frame still becomes the previous frame. Stages: ``admit`` (per-stream state, in frame order),
    ``flow`` (no per-stream state) and ``estimate`` (in frame order: with ``motion: refined`` it keeps the last
    refined motion as the next pair's third start); ``pipelined`` overlaps them across frames.
    """

    def __init__(self, model: VONet, config: Optional[PipelineConfig] = None) -> None:
        self.config = config or PipelineConfig()
        self.device = resolve_device(self.config.device)
        self.model = model.to(self.device).eval()
        meta = getattr(model, "metadata", None)
        self.pose_std: "tuple[float, ...]" = tuple(meta.pose_std) if meta is not None else (0.13,) * 3 + (0.013,) * 3
        self.flow_norm: float = float(meta.flow_norm) if meta is not None else 20.0
        self._is_dis = isinstance(model.flowNet, DISMatcher)
        if self._is_dis and self.config.precision != "fp32":
            raise InputError(f"precision {self.config.precision!r} applies to the matching network; the DIS matcher has none")
        self._onnx_pose, self._onnx_encoder = self._onnx_runners()
        self._prev: Optional[_Frame] = None
        self._transform: Optional[ImageTransform] = None
        self._transform_key: Optional["tuple[int, int]"] = None
        self._layer_key: Optional[Intrinsics] = None
        self._layer: Optional[torch.Tensor] = None
        self._net_intrinsics: Optional[Intrinsics] = None
        self._last_refined: Optional["tuple[int, FloatArray]"] = None
        """(stamp_ns of the frame it ends at, T_prev_curr) of the last refined motion: the next pair's third start."""

    @property
    def inference_backend(self) -> str:
        """What runs the pose network (and an fp32 PWC-Net's encoder): ``onnxruntime`` or ``torch`` (``auto`` resolved)."""
        return "torch" if self._onnx_pose is None else "onnxruntime"

    def _onnx_runners(self) -> "tuple[Optional[OnnxPoseNet], Optional[OnnxEncoder]]":
        """ONNX Runtime runners of the pose network and of a network matcher's encoder (fp32 only: bf16 autocast is
        torch's), or None for torch (``PipelineConfig.inference_backend``)."""
        backend = self.config.inference_backend
        if not wants_onnxruntime(backend, self.device.type):
            return None, None
        if self.device.type != "cpu":
            raise InputError(f"inference_backend 'onnxruntime' runs on the CPU, not on {self.device}; use 'torch' or 'auto'")
        threads = torch.get_num_threads()
        try:
            pose = OnnxPoseNet(self.model.flowPoseNet, threads=threads)
            if self._is_dis or self.config.precision != "fp32":
                return pose, None
            return pose, OnnxEncoder(self.model.flowNet, NET_HEIGHT, NET_WIDTH, threads=threads)
        except Exception as exc:  # a broken install (the library fails to load) or a failed export
            if backend == "auto":
                LOG.warning("ONNX Runtime is installed but unusable (%s: %s): the networks run on torch",
                            type(exc).__name__, exc)
                return None, None
            if isinstance(exc, BackendError):
                raise InputError(str(exc)) from exc
            raise InputError(f"inference_backend 'onnxruntime' failed to start ({type(exc).__name__}: {exc}); "
                             "use 'torch' or 'auto'") from exc

    def reset(self) -> None:
        """Forget the previous frame and motion (the next frame starts a new pair)."""
        self._prev = None
        self._last_refined = None

    @property
    def has_previous(self) -> bool:
        return self._prev is not None

    def _prepare_geometry(self, k: Intrinsics, width: int, height: int) -> None:
        """Crop/resize and intrinsics layer for this frame's size and ``k`` (``admit`` restarts pairing when they
        differ from the previous frame's)."""
        if (k.width, k.height) != (width, height):
            raise InputError(f"image is {width}x{height} but the intrinsics are for {k.width}x{k.height}")
        if self._transform_key != (width, height):
            self._transform = network_transform(width, height)
            self._transform_key = (width, height)
            self._layer_key = None
        if self._layer_key != k:
            assert self._transform is not None
            self._net_intrinsics = self._transform.apply_to_intrinsics(k)
            layer = intrinsics_layer(self._net_intrinsics)
            self._layer = torch.from_numpy(layer)[None].to(self.device)
            self._layer_key = k

    def _matcher_arithmetic(self) -> "contextlib.AbstractContextManager[Any]":
        """bf16 autocast around the matching network when ``precision == "bf16"``."""
        if self.config.precision == "bf16":
            return torch.autocast(self.device.type, dtype=torch.bfloat16)
        return contextlib.nullcontext()

    def _encode(self, net_image: npt.NDArray[np.uint8]) -> "tuple[Any, npt.NDArray[np.uint8]]":
        """The matcher's features of a 640x448 gray or BGR image, and the image in gray."""
        gray = net_image if net_image.ndim == 2 else np.ascontiguousarray(cv2.cvtColor(net_image, cv2.COLOR_BGR2GRAY))
        if self._is_dis:
            return DISMatcher.encode_gray(gray), gray
        net_bgr = net_image if net_image.ndim == 3 else cv2.cvtColor(net_image, cv2.COLOR_GRAY2BGR)
        tensor = torch.from_numpy(to_network_tensor_layout(net_bgr))[None].to(self.device)
        if self._onnx_encoder is not None:
            return self._onnx_encoder(tensor), gray
        with self._matcher_arithmetic():
            return self.model.encode(tensor), gray

    def process(self, image: npt.NDArray[np.uint8], stamp_ns: int, k: Intrinsics) -> Optional[MotionEstimate]:
        """Feed one uint8 frame (already rectified) taken at ``stamp_ns`` with intrinsics ``k``.

        ``image`` is (H, W) gray or (H, W, 3) BGR; pass a gray camera's frames as (H, W): identical results,
        less work. The same as ``estimate(match(...))``; ``pipelined`` overlaps the stages of consecutive frames.
        """
        pair = self.match(image, stamp_ns, k)
        return None if pair is None else self.estimate(pair)

    def match(self, image: npt.NDArray[np.uint8], stamp_ns: int, k: Intrinsics) -> Optional[MatchedPair]:
        """Stage 1: ``flow(admit(...))``, the frame's flow from the previous frame (``None`` for a first frame)."""
        pending = self.admit(image, stamp_ns, k)
        return None if pending is None else self.flow(pending)

    def admit(self, image: npt.NDArray[np.uint8], stamp_ns: int, k: Intrinsics) -> Optional[PendingPair]:
        """Check and prepare an (H, W) gray or (H, W, 3) BGR frame, encode it and pair it with the previous frame.

        Returns ``None`` for a first frame (or a restart: after a gap, or when the intrinsics or the image size differ
        from the previous frame's). Raises ``InputError`` for an unusable frame
        (image, stamp, size) and then leaves the state as it was; otherwise the frame becomes the previous frame
        of the next call, whatever later becomes of this pair's motion.
        """
        if image.dtype != np.uint8 or not (image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 3)):
            raise InputError(f"expected an (H, W) gray or (H, W, 3) BGR uint8 image, got {image.dtype} {image.shape}")
        if self._prev is not None and stamp_ns <= self._prev.stamp_ns:
            raise InputError(
                f"stamp {stamp_ns} ns is not after the previous frame's {self._prev.stamp_ns} ns (repeated or backwards)"
            )
        self._prepare_geometry(k, image.shape[1], image.shape[0])
        assert self._transform is not None and self._layer is not None and self._net_intrinsics is not None
        start = time.perf_counter()
        with torch.inference_mode():
            features, gray = self._encode(apply_transform(image, self._transform))
        prev, self._prev = self._prev, _Frame(stamp_ns, features, gray if self.config.motion == "refined" else None, k)
        if prev is None or stamp_ns - prev.stamp_ns > self.config.max_gap_ns:
            if prev is not None:
                LOG.info("gap of %.3f s exceeds max_gap: pairing restarts", (stamp_ns - prev.stamp_ns) * 1e-9)
            return None
        if prev.intrinsics != k:  # no pair spans two image sizes or two sets of intrinsics
            LOG.info("camera intrinsics or image size changed (%s -> %s): pairing restarts", prev.intrinsics, k)
            return None
        return PendingPair(stamp_ns, prev.stamp_ns, prev.features, features, gray, prev.gray, self._net_intrinsics, self._layer,
                           (time.perf_counter() - start) * 1e3)

    def flow(self, pending: PendingPair) -> MatchedPair:
        """The matcher's flow of an admitted pair. Uses no per-stream state: ``pipelined`` runs several at once."""
        start = time.perf_counter()
        with torch.inference_mode():
            with self._matcher_arithmetic():
                flow = self.model.flowNet.decode(pending.prev_features, pending.features).float()
            flow_px = flow[0].double().cpu().numpy() * self.flow_norm
        prev_gray = pending.prev_gray
        flow_cov = None if prev_gray is None else flow_covariance(prev_gray, (flow_px.shape[1], flow_px.shape[2]))
        return MatchedPair(pending.stamp_ns, pending.prev_stamp_ns, flow, flow_px, pending.gray, flow_cov, pending.net_intrinsics, pending.layer,
                           pending.admit_ms + (time.perf_counter() - start) * 1e3)

    def network_pose(self, flow: torch.Tensor, layer: torch.Tensor) -> FloatArray:
        """The pose network's (6,) output (float64, normalised units) for one pair's normalised flow (1, 2, 112, 160)
        and intrinsics layer (1, 2, 112, 160), run by the session's ``inference_backend``."""
        if self._onnx_pose is not None:
            x = torch.cat((flow.to(dtype=torch.float32), layer), dim=1).numpy()
            return self._onnx_pose(x)[0].astype(np.float64)
        with torch.inference_mode():
            return self.model.pose_from_flow(flow, layer)[0].double().cpu().numpy()

    def estimate(self, pair: MatchedPair) -> MotionEstimate:
        """Stage 2: the motion of a matched pair (pose network, then the configured motion source).

        It may run while ``match`` handles the next frame (``pipelined``), but pairs must come in frame order: with the
        ``refined`` motion it keeps the last refined motion, and a pair that starts at that motion's frame is also
        refined from it (constant velocity: a third start besides the network's and the essential matrix's).
        Raises ``InputError`` when the matcher's flow or the pose network's motion is not finite (the pair's
        frame stays the session's previous frame).
        """
        if not np.all(np.isfinite(pair.flow_px)):
            raise InputError("the matcher produced a non-finite flow for this pair; frame skipped")
        start = time.perf_counter()
        pose_np = self.network_pose(pair.flow, pair.layer)
        if not np.all(np.isfinite(pose_np)):
            raise InputError("the pose network produced a non-finite motion for this pair; frame skipped")
        T_prev_curr, raw_norm = motion_from_network_output(pose_np, self.pose_std)
        matches = correspondences_from_flow(pair.flow_px, pair.net_intrinsics, self.config.correspondence_stride,
                                            pair.prev_flow_cov)
        if self.config.motion == "refined":
            T_essential = essential_matrix_motion(matches.every(ESSENTIAL_START_SUBSAMPLE), pair.net_intrinsics,
                                                  max_iterations=ESSENTIAL_START_MAX_ITERATIONS)
            starts = [] if T_essential is None else [T_essential]
            last = self._last_refined
            if last is not None and last[0] == pair.prev_stamp_ns:  # the previous pair ended at this pair's first frame
                starts.append(last[1])
            T_prev_curr, residual = refine_motion(matches, T_prev_curr, self.config.refine_iterations, extra_starts=starts)
            self._last_refined = (pair.stamp_ns, T_prev_curr)
        else:
            if self.config.motion == "essential":
                T_essential = essential_matrix_motion(matches, pair.net_intrinsics)
                if T_essential is None:
                    raise InputError("no essential matrix could be estimated from this pair's flow; frame skipped")
                T_prev_curr = T_essential
            residual = float(np.median(np.abs(sampson_distances(matches, T_prev_curr))))
        mags = np.sqrt(pair.flow_px[0] ** 2 + pair.flow_px[1] ** 2)  # np.hypot is 5x slower (guards overflow)
        return MotionEstimate(
            T_prev_curr=T_prev_curr,
            translation_norm_raw=raw_norm,
            flow_median_px=float(np.median(mags)),
            texture_fraction=texture_fraction(pair.gray),
            epipolar_residual_px=residual,
            inference_ms=pair.match_ms + (time.perf_counter() - start) * 1e3,
        )


_Tag = TypeVar("_Tag")
MAX_DIS_WORKERS = 4
"""At most this many DIS flows at once: beyond it the motion stage (one thread) bounds the throughput."""
PIPELINE_DEPTH = 4
"""Frames ``pipelined`` admits ahead of the motion stage (bounds memory; buffers the stages' time jitter)."""
StageResult = Union[MotionEstimate, None, InputError]
"""What ``pipelined`` yields per frame: the motion, ``None`` (first frame or restart) or the frame's ``InputError``."""


def recommended_matching_workers(model: VONet, cpu_count: Optional[int] = None) -> int:
    """Threads computing flows at once in ``pipelined``: one per core (at most ``MAX_DIS_WORKERS``) with DIS, else 1.

    DIS pairs are independent once admitted, and each thread has its own ``cv2.DISOpticalFlow``; a matching
    network already uses every core through torch, so it gets one.
    """
    if not isinstance(model.flowNet, DISMatcher):
        return 1
    return max(1, min(MAX_DIS_WORKERS, cpu_count or os.cpu_count() or 1))


def recommended_opencv_threads(model: VONet, cpu_count: Optional[int] = None) -> Optional[int]:
    """OpenCV's thread count for ``pipelined`` with this model: 1 when its DIS flows (one thread each,
    ``recommended_matching_workers``) already fill the cores, else ``None`` (leave OpenCV's default).

    Two DIS flows at once, each splitting its work over OpenCV's one shared thread pool, took ~13 % longer per flow
    than two single-threaded ones on 2 cores (docs/speed_history.md). Process-wide: set it where the process only replays.
    """
    cores = cpu_count or os.cpu_count() or 1
    if isinstance(model.flowNet, DISMatcher) and recommended_matching_workers(model, cores) >= cores:
        return 1
    return None


def use_recommended_opencv_threads(model: VONet) -> int:
    """Set OpenCV's thread count process-wide to ``recommended_opencv_threads`` (when it has one); returns the count
    in effect. For processes that run ``pipelined`` (offline replay, its benchmarks), not the node."""
    threads = recommended_opencv_threads(model)
    if threads is not None:
        cv2.setNumThreads(threads)
    return int(cv2.getNumThreads())


_Admitted = Union["Future[MatchedPair]", None, InputError]


def _admitted(
    session: VOSession, frames: Iterable["tuple[_Tag, npt.NDArray[np.uint8], int, Intrinsics]"], pool: ThreadPoolExecutor
) -> Iterator["tuple[_Tag, _Admitted]"]:
    """``session.admit`` of each frame in order, its pair's flow submitted to ``pool``; an ``InputError`` handed on."""
    for tag, image, stamp_ns, k in frames:
        try:
            pending = session.admit(image, stamp_ns, k)
        except InputError as exc:
            yield tag, exc
            continue
        yield tag, None if pending is None else pool.submit(session.flow, pending)


def pipelined(
    session: VOSession,
    frames: Iterable["tuple[_Tag, npt.NDArray[np.uint8], int, Intrinsics]"],
    workers: Optional[int] = None,
) -> Iterator["tuple[_Tag, StageResult]"]:
    """``session.process`` over ``(tag, image, stamp_ns, k)`` items, with the stages of consecutive frames overlapped.

    A background thread admits frames in order (``VOSession.admit``) and hands each pair to ``workers`` flow threads
    (default ``recommended_matching_workers``), at most ``PIPELINE_DEPTH`` frames ahead; this thread runs ``estimate``
    in frame order. Results come in input order and equal those of calling ``process`` frame by frame. An exception
    other than ``InputError`` from any stage is re-raised here; closing the iterator (``close()``, or
    its garbage collection) stops the threads.
    """
    n_workers = recommended_matching_workers(session.model) if workers is None else workers
    if n_workers < 1:
        raise InputError(f"pipelined needs at least one matching worker, got {n_workers}")
    pool = ThreadPoolExecutor(n_workers, thread_name_prefix="vo-flow")
    try:
        with contextlib.closing(run_ahead(_admitted(session, frames, pool), PIPELINE_DEPTH, "vo-admit")) as admitted:
            for tag, item in admitted:
                if isinstance(item, Future):
                    try:
                        yield tag, session.estimate(item.result())
                    except InputError as exc:
                        yield tag, exc
                else:
                    yield tag, item
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


ORTHONORMAL_TOLERANCE = 1e-9
"""``TrajectoryIntegrator`` projects the chained rotation back onto SO(3) once ``R^T R`` is off by more than this."""


@dataclass
class TrajectoryIntegrator:
    """Chains relative camera motions into ``T_odom_base`` (REP-105 odom frame, REP-103 body frame).

    ``T_base_cam`` is the camera's optical frame in the body frame (default: camera looking along the
    body x axis, no offset). The odom frame coincides with the body frame at the first frame.
    """

    T_base_cam: FloatArray = field(default_factory=lambda: make_transform(R_BASE_OPTICAL, np.zeros(3)))
    T_odom_base: FloatArray = field(default_factory=lambda: np.eye(4))

    def step(self, T_prev_curr_cam: FloatArray, scale_m: float) -> "tuple[FloatArray, FloatArray]":
        """Apply one camera motion scaled to ``scale_m`` metres; returns (T_odom_base, T_prevbase_currbase)."""
        if not math.isfinite(scale_m) or scale_m < 0:
            raise InputError(f"step scale must be a finite, non-negative number of metres, got {scale_m}")
        scaled = T_prev_curr_cam.copy()
        scaled[:3, 3] *= scale_m
        delta = self.T_base_cam @ scaled @ se3_inverse(self.T_base_cam)
        self.T_odom_base = self.T_odom_base @ delta
        rotation = self.T_odom_base[:3, :3]
        if np.abs(rotation.T @ rotation - np.eye(3)).max() > ORTHONORMAL_TOLERANCE:  # rounding over many steps
            u, _, vt = np.linalg.svd(rotation)
            self.T_odom_base[:3, :3] = u @ vt
        return self.T_odom_base.copy(), delta

    def reset(self) -> None:
        self.T_odom_base = np.eye(4)
