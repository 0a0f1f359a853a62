"""Offline replay: frames through the node's pipeline in-process, as fast as the CPU allows.

The same steps as ``tartanvo_node``: rectify with the frame's :class:`msg_adapters.CameraModel` (unless the
topic is already rectified), the session's stages (overlapped across frames by ``pipelined``) on the rectified
image with the rectified intrinsics (``P``), then ``TrajectoryIntegrator.step`` with a per-step scale. Any
:class:`MotionSource` can stand in for the pipeline (tests feed ground-truth motion to check the harness end to end).
"""
from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Optional, Protocol, Union

import numpy as np
import numpy.typing as npt

from tartanvo_ros.background import run_ahead
from tartanvo_ros.errors import InputError
from tartanvo_ros.evaluation.trajectory import Trajectory
from tartanvo_ros.geometry import se3_inverse
from tartanvo_ros.pipeline import MotionEstimate, TrajectoryIntegrator, VOSession, pipelined
from tartanvo_ros.preprocess import Intrinsics
from tartanvo_ros.replay.errors import NoFramesError
from tartanvo_ros.replay.recording import RawFrame

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
Progress = Callable[[int], None]


class MotionSource(Protocol):
    """Relative camera motion per frame: ``T_prev_curr`` (optical frame) or None (first frame, restart)."""

    def process(self, image: npt.NDArray[np.uint8], stamp_ns: int, k: Intrinsics) -> Optional[FloatArray]:
        """Motion from the previous frame to this one ((H, W) gray or (H, W, 3) BGR image); raises ``InputError`` for an unusable frame."""


class PipelineMotion:
    """The node's pipeline as a motion source (unit-length translation).

    ``run_offline`` runs it with ``pipelined`` (flows of consecutive pairs computed at once beside the motion
    stage; the same results as ``process`` frame by frame).
    """

    def __init__(self, session: VOSession) -> None:
        self.session = session

    def process(self, image: npt.NDArray[np.uint8], stamp_ns: int, k: Intrinsics) -> Optional[FloatArray]:
        estimate = self.session.process(image, stamp_ns, k)
        return None if estimate is None else estimate.T_prev_curr


def rectified_input(frame: RawFrame) -> tuple[npt.NDArray[np.uint8], Intrinsics]:
    """The image and intrinsics the pipeline sees: rectified pixels, intrinsics from ``P``."""
    camera = frame.camera
    image = frame.image if frame.rectified else camera.rectify_image(frame.image)
    p = camera.rectified_intrinsics
    return np.ascontiguousarray(image), Intrinsics(p.fx, p.fy, p.cx, p.cy, p.width, p.height)


PREFETCH_DEPTH = 4
"""Frames decoded and rectified ahead of the pipeline by the reader thread (bounds memory)."""

_Prepared = tuple[RawFrame, npt.NDArray[np.uint8], Intrinsics]


def _rectified(frames: Iterable[RawFrame]) -> Iterator[_Prepared]:
    for frame in frames:
        image, k = rectified_input(frame)
        yield frame, image, k


def prefetched(frames: Iterable[RawFrame], depth: int = PREFETCH_DEPTH) -> Iterator[_Prepared]:
    """Read and rectify frames in a background thread, ``depth`` ahead (decoding overlaps inference).

    OpenCV and torch release the GIL, so the two overlap on a 2-core machine. An exception in the reader
    is re-raised here, in order; abandoning the iterator stops the reader.
    """
    return run_ahead(_rectified(frames), depth, "replay-reader")


@dataclass(frozen=True)
class RunResult:
    """Per input frame: stamp and ``T_odom_base`` (NaN where the frame was not tracked), plus counts."""

    stamps_ns: IntArray
    T_odom_base: FloatArray
    T_base_cam: FloatArray
    frames_rejected: int
    runtime_s: float
    dropped_frames: int = 0
    """Frames sent but never answered (live mode)."""

    @property
    def frames_total(self) -> int:
        return int(self.stamps_ns.shape[0])

    @property
    def frames_tracked(self) -> int:
        return int(np.count_nonzero(np.isfinite(self.T_odom_base).all(axis=(1, 2))))

    def camera_trajectory(self) -> Trajectory:
        """Tracked camera poses ``T_c0_ck`` (optical frame of the first frame), as scored."""
        keep = np.isfinite(self.T_odom_base).all(axis=(1, 2))
        inv = se3_inverse(self.T_base_cam)
        poses = np.einsum("ij,njk,kl->nil", inv, self.T_odom_base[keep], self.T_base_cam)
        return Trajectory(self.stamps_ns[keep], poses)


def _motions(source: MotionSource, inputs: Iterable[_Prepared]) -> Iterator[tuple[RawFrame, "Union[FloatArray, None, InputError]"]]:
    """Each frame with its motion, ``None`` or its ``InputError``, in order (a ``PipelineMotion`` runs ``pipelined``)."""
    if isinstance(source, PipelineMotion):
        for frame, result in pipelined(source.session, ((frame, image, frame.stamp_ns, k) for frame, image, k in inputs)):
            yield frame, result.T_prev_curr if isinstance(result, MotionEstimate) else result
        return
    for frame, image, k in inputs:
        try:
            yield frame, source.process(image, frame.stamp_ns, k)
        except InputError as exc:
            yield frame, exc


def run_offline(
    frames: Iterable[RawFrame],
    source: MotionSource,
    *,
    scale_m: float = 1.0,
    T_base_cam: Optional[FloatArray] = None,
    max_frames: Optional[int] = None,
    progress: Optional[Progress] = None,
) -> RunResult:
    """Feed ``frames`` to ``source`` and integrate the motions as the node does (``scale_m`` metres per unit step).

    The first accepted frame is the odom origin (identity). A frame the source rejects (``InputError``) or answers
    with None after the first (gap restart) has no pose; the chain goes on from the last pose.
    """
    integrator = TrajectoryIntegrator() if T_base_cam is None else TrajectoryIntegrator(T_base_cam=T_base_cam)
    stamps: list[int] = []
    poses: list[FloatArray] = []
    rejected = 0
    has_origin = False
    nan_pose = np.full((4, 4), np.nan)
    start = time.perf_counter()
    inputs = prefetched(frames) if max_frames is None else itertools.islice(prefetched(frames), max_frames)
    for frame, motion in _motions(source, inputs):
        if isinstance(motion, InputError):
            rejected += 1
            motion, pose = None, nan_pose
        else:
            pose = nan_pose if has_origin else integrator.T_odom_base.copy()
            has_origin = True
        if motion is not None:
            pose, _ = integrator.step(motion, scale_m)
        stamps.append(frame.stamp_ns)
        poses.append(pose)
        if progress is not None:
            progress(len(stamps))
    if not stamps:
        raise NoFramesError("the recording yielded no usable image frame")
    return RunResult(
        np.asarray(stamps, dtype=np.int64),
        np.asarray(poses),
        integrator.T_base_cam.copy(),
        rejected,
        time.perf_counter() - start,
    )
