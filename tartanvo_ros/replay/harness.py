"""Replay one recording: find its topics and ground truth, run the pipeline (offline or live), score, write results."""
from __future__ import annotations

import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np
import numpy.typing as npt

from tartanvo_ros.evaluation.io import read_euroc_groundtruth, write_json, write_tum
from msg_adapters import CameraModel, is_rectified_topic
from tartanvo_ros.evaluation.report import summary_markdown
from tartanvo_ros.replay.errors import (
    GroundTruthError,
    GroundTruthFrameWarning,
    NoFramesError,
    NoOverlapError,
    ReplayWarning,
    TopicError,
    TrajectoryFileError,
)
from tartanvo_ros.replay.offline import MotionSource, Progress, RunResult, run_offline
from tartanvo_ros.replay.recording import (
    CAMERA_INFO_TYPE,
    GROUND_TRUTH_TOPICS,
    IMAGE_TOPICS,
    BagRecording,
    EuRoCRecording,
    RawFrame,
    camera_info_topic_for,
    euroc_camera_model,
    format_topics,
    is_bag,
    open_recording,
    pick_image_topic,
    pick_topic,
    read_euroc_yaml,
)
from tartanvo_ros.replay.results import (
    check_replaceable,
    details_markdown,
    staged_dir,
    write_failure,
    write_odometry_bag,
    write_scored,
)
from tartanvo_ros.replay.scoring import AssociationConfig, score
from tartanvo_ros.replay.trajectories import (
    PoseSeries,
    apply_offset,
    bag_trajectory_topic,
    read_trajectory_file,
    series_from_bag_topic,
)

FloatArray = npt.NDArray[np.float64]
Runner = Callable[[Iterator[RawFrame], Optional[int], Optional[Progress]], RunResult]
"""Runs frames (offline or live) and returns the node-style result: (frames, max_frames, progress)."""


@dataclass(frozen=True)
class TopicChoice:
    """Topic overrides (None = auto-detect), whether images are already rectified (None = from the name),
    and a calibration file replacing CameraInfo."""

    image: Optional[str] = None
    camera_info: Optional[str] = None
    ground_truth: Optional[str] = None
    rectified: Optional[bool] = None
    camera_yaml: Optional[Path] = None
    """EuRoC/Kalibr-style ``sensor.yaml`` for bags without CameraInfo (the real EuRoC bags)."""


@dataclass(frozen=True)
class GroundTruthOptions:
    """A separate ground-truth file (else the recording's own), its KITTI stamps, and the body->camera offset."""

    path: Optional[Path] = None
    times: Optional[Path] = None
    rate_hz: Optional[float] = None
    offset: Optional[FloatArray] = None
    """``T_G_C``: camera in the ground-truth body frame; None = identity (EuRoC csv: ``T_BS`` of cam0)."""


@dataclass
class Inputs:
    """What was found in a recording: frames to replay, the ground truth (camera poses) and a description."""

    recording: BagRecording | EuRoCRecording
    frames: Iterator[RawFrame]
    frame_count: int
    ground_truth: Optional[PoseSeries]
    details: dict[str, Any] = field(default_factory=dict)


def list_topics(path: Path) -> str:
    """One line per topic: ``name  type  count`` (what ``--list`` prints)."""
    with open_recording(path) as recording:
        topics = recording.topics()
    width = max((len(t.name) for t in topics), default=0)
    return "\n".join(f"{t.name:<{width}}  {t.msgtype}  {t.count if t.count >= 0 else '-'}" for t in topics)


def _bag_frames(bag: BagRecording, choice: TopicChoice) -> tuple[Iterator[RawFrame], int, dict[str, Any]]:
    topics = bag.topics()
    image = pick_image_topic(topics, choice.image)
    if image is None:
        raise TopicError(
            f"{bag.path}: no image topic found (tried {list(IMAGE_TOPICS)} as sensor_msgs/msg/Image, the same with "
            f"/compressed as sensor_msgs/msg/CompressedImage, and a single topic of either type); "
            f"topics: {format_topics(topics)}"
        )
    is_rect = is_rectified_topic(image.name) if choice.rectified is None else choice.rectified
    details: dict[str, Any] = {"image topic": image.name}
    camera: Optional[CameraModel] = None
    info_name: Optional[str] = None
    if choice.camera_yaml is not None:
        camera = euroc_camera_model(read_euroc_yaml(choice.camera_yaml), choice.camera_yaml, rectified=is_rect)
        details["calibration"] = str(choice.camera_yaml)
    else:
        info_name = choice.camera_info or camera_info_topic_for(image.name)
        if choice.camera_info is None and info_name not in {t.name for t in topics}:
            raise TopicError(
                f"{bag.path}: no camera_info for {image.name} (looked for {info_name}); topics: {format_topics(topics)}; "
                "pass --camera-info-topic or --camera-yaml (a EuRoC/Kalibr-style sensor.yaml)"
            )
        pick_topic(topics, info_name, (), (CAMERA_INFO_TYPE,), "camera_info")
        details["camera_info topic"] = info_name
    details["rectification"] = "none (images already rectified)" if is_rect else "when the calibration has distortion"
    return bag.frames(image.name, info_name, is_rect, camera), image.count, details


def _recording_ground_truth(
    recording: BagRecording | EuRoCRecording, topic: Optional[str], offset: Optional[FloatArray]
) -> Optional[PoseSeries]:
    """A recording's own ground truth as camera poses (EuRoC: ``T_BS`` unless ``offset``), None if it has none."""
    if isinstance(recording, EuRoCRecording):
        if not recording.groundtruth_csv.is_file():
            return None
        try:
            body = read_euroc_groundtruth(recording.groundtruth_csv)
        except (OSError, ValueError) as exc:
            raise GroundTruthError(f"cannot read {recording.groundtruth_csv}: {exc}") from None
        if offset is None:
            return apply_offset(PoseSeries(body, "state_groundtruth_estimate0"), recording.T_B_C)
        return apply_offset(PoseSeries(body, "state_groundtruth_estimate0"), offset)
    if topic is None and not any(t.name in GROUND_TRUTH_TOPICS for t in recording.topics()):
        return None
    name, msgtype = bag_trajectory_topic(recording, topic, GROUND_TRUTH_TOPICS, "ground truth")
    series = series_from_bag_topic(recording, name, msgtype)
    return series if offset is None else apply_offset(series, offset)


def _ground_truth(
    recording: BagRecording | EuRoCRecording, choice: TopicChoice, options: GroundTruthOptions
) -> Optional[PoseSeries]:
    """Ground truth as camera poses: the separate file if given, else the recording's (None if it has none)."""
    if options.path is not None:
        return load_ground_truth(options.path, choice.ground_truth, options)
    return _recording_ground_truth(recording, choice.ground_truth, options.offset)


def load_ground_truth(path: Path, topic: Optional[str], options: GroundTruthOptions) -> PoseSeries:
    """Camera poses from a file (TUM, KITTI, EuRoC csv), a bag (topic auto-detected) or a EuRoC folder.

    ``options.offset`` is applied (a EuRoC folder defaults to its ``T_BS``; everything else to identity).
    """
    if not path.exists():
        raise GroundTruthError(f"ground truth not found: {path}")
    if path.is_dir() and not is_bag(path):
        with open_recording(path) as recording:
            found = _recording_ground_truth(recording, topic, options.offset)
        if found is None:
            raise GroundTruthError(f"{path} holds no ground truth")
        return found
    if is_bag(path):
        with BagRecording(path) as bag:
            name, msgtype = bag_trajectory_topic(bag, topic, GROUND_TRUTH_TOPICS, "ground truth")
            series = series_from_bag_topic(bag, name, msgtype)
    else:
        try:
            series = read_trajectory_file(path, times=options.times, rate_hz=options.rate_hz, what="ground truth")
        except TrajectoryFileError as exc:
            raise GroundTruthError(str(exc)) from None
    return series if options.offset is None else apply_offset(series, options.offset)


def image_span_ns(path: Path, image_topic: Optional[str] = None) -> Optional[tuple[int, int]]:
    """First and last image stamp (ns) of a recording, None without images: EuRoC ``data.csv``, a bag's image
    header stamps (the frames' stamps, as the estimates and the ground truth carry; not the bag's log times).

    Score mode uses it as the recording's span for ``coverage`` when the ground truth is a recording.
    """
    if not (is_bag(path) or path.is_dir()):
        return None
    with open_recording(path) as recording:
        if isinstance(recording, EuRoCRecording):
            stamps = [s for s, _ in recording.images]
            return (stamps[0], stamps[-1]) if stamps else None
        found = pick_image_topic(recording.topics(), image_topic)
        return None if found is None else recording.header_stamp_span(found.name)


def open_inputs(path: Path, choice: TopicChoice, gt: GroundTruthOptions) -> Inputs:
    """Open ``path`` and resolve its image stream and ground truth (the caller closes ``inputs.recording``)."""
    recording = open_recording(path)
    try:
        if isinstance(recording, EuRoCRecording):
            frames: Iterator[RawFrame] = recording.frames()
            count = len(recording.images)
            details: dict[str, Any] = {
                "image topic": "mav0/cam0 (EuRoC folder)",
                "calibration": "cam0/sensor.yaml",
                "rectification": "from sensor.yaml" if recording.camera.needs_rectification else "none (no distortion)",
            }
        else:
            frames, count, details = _bag_frames(recording, choice)
        series = _ground_truth(recording, choice, gt)
        details["ground truth"] = series.source if series is not None else "none"
        if series is not None and series.position_only:
            details["ground truth"] += " (positions only: translation metrics only)"
        if series is not None and gt.offset is None and series.is_body_frame:
            details["ground truth"] += f" (poses of frame '{series.child_frame_id}' taken as camera poses: no --gt-offset)"
            warn_body_frame(series, "--gt-offset", GroundTruthFrameWarning)
    except BaseException:
        recording.close()
        raise
    return Inputs(recording, frames, count, series, details)


def warn_body_frame(series: PoseSeries, option: str, category: type[ReplayWarning], hint: str = "") -> None:
    """Warn (``category``) when ``series`` holds poses of a body frame that no ``option`` offset turned into the
    camera's, ``hint`` appended; the caller checks that no offset was given."""
    text = series.body_frame_warning(option)
    if text is not None:
        warnings.warn(category(text + hint), stacklevel=3)


def replay(
    path: Path,
    out: Path,
    runner: Runner,
    *,
    choice: TopicChoice = TopicChoice(),
    gt: GroundTruthOptions = GroundTruthOptions(),
    association: AssociationConfig = AssociationConfig(),
    max_frames: Optional[int] = None,
    progress: Optional[Callable[[int, int], None]] = None,
    run_details: Optional[dict[str, Any]] = None,
    system: str = "TartanVO replay",
    keep_previous_success: bool = False,
) -> dict[str, Any]:
    """Replay ``path`` with ``runner`` and write the results folder ``out``; returns the metrics written.

    ``system`` names the run in titles (plots, summary). A run that cannot be scored (:class:`NoOverlapError`: no
    overlap, too few poses, degenerate) still writes its estimate and ``failure.json`` and raises with
    ``kept_output``; with ``keep_previous_success`` (batch mode) it leaves a previous ``metrics.json`` folder in
    ``out`` as it is instead and raises without.
    """
    check_replaceable(out)
    inputs = open_inputs(path, choice, gt)
    total = inputs.frame_count if max_frames is None else min(max_frames, inputs.frame_count)
    tick: Optional[Progress] = None if progress is None else (lambda n: progress(n, total))
    with inputs.recording:
        try:
            result = runner(inputs.frames, max_frames, tick)
        except NoFramesError as exc:
            raise NoFramesError(f"{path}: {exc}; messages skipped: {inputs.recording.skipped.describe()}") from None
    estimate = result.camera_trajectory()
    details = {"input": str(path), **inputs.details, **(run_details or {})}
    details["messages skipped"] = inputs.recording.skipped.describe()
    details["frames rejected by the pipeline"] = result.frames_rejected
    details["frames dropped (live)"] = result.dropped_frames
    extra = {
        "runtime_s": result.runtime_s,
        "fps": result.frames_total / result.runtime_s if result.runtime_s > 0 else None,
        "messages_skipped": inputs.recording.skipped.total,
        "frames_rejected": result.frames_rejected,
        "frames_dropped": result.dropped_frames,
    }
    title = f"{inputs.recording.name}: {system}"
    with staged_dir(out) as stage:
        if inputs.ground_truth is None:
            return _write_unscored(stage, estimate, result, title, details, extra)
        span = (int(result.stamps_ns.min()), int(result.stamps_ns.max()))  # frames stamped backwards included
        details["association"] = association.describe()
        try:
            scored = score(
                estimate, inputs.ground_truth, config=association, frames_total=result.frames_total, recording_span_ns=span
            )
        except NoOverlapError as exc:  # the trajectory is still a result: kept, with why it is not scored
            if keep_previous_success and (out / "metrics.json").is_file():
                raise  # the stage goes, the previous results stay
            _write_unscored(stage, estimate, result, title, details, extra, failure=str(exc))
            failure = exc
        else:
            return write_scored(
                stage, scored, full_estimate=estimate, title=title, details=details, extra_metrics=extra,
                T_base_cam=result.T_base_cam,
            )
    kept = type(failure)(f"{failure}; not scored, the estimate is kept in {out}")
    kept.kept_output = out
    raise kept


def _write_unscored(
    out: Path,
    estimate: Any,
    result: RunResult,
    title: str,
    details: dict[str, Any],
    extra: dict[str, Any],
    failure: Optional[str] = None,
) -> dict[str, Any]:
    """Results without metrics: the estimate, counts and runtime (no plot); ``metrics.json`` without ground truth,
    ``failure.json`` (the reason, counts in ``metrics``) when the ground truth was there but scoring failed."""
    metrics = {"frames_total": result.frames_total, "frames_tracked": result.frames_tracked, **extra, "run": details}
    write_tum(out / "estimate_tum.txt", estimate)
    if failure is None:
        write_json(out / "metrics.json", metrics)
        note = "No ground truth: not scored."
    else:
        write_failure(out, failure, details, metrics={k: v for k, v in metrics.items() if k != "run"})
        note = f"Not scored: {failure}"
    summary = summary_markdown(metrics, title, ("frames_total", "frames_tracked", "runtime_s", "fps"))
    (out / "summary.md").write_text(summary + details_markdown(details) + f"\n{note}\n", encoding="utf-8")
    write_odometry_bag(out / "bag", estimate, None, None, result.T_base_cam)
    return metrics


def offline_runner(source: MotionSource, scale_m: float = 1.0, T_base_cam: Optional[FloatArray] = None) -> Runner:
    """A :data:`Runner` feeding frames to ``source`` in-process (see :func:`run_offline`)."""

    def run(frames: Iterator[RawFrame], max_frames: Optional[int], progress: Optional[Progress]) -> RunResult:
        return run_offline(frames, source, scale_m=scale_m, T_base_cam=T_base_cam, max_frames=max_frames, progress=progress)

    return run
