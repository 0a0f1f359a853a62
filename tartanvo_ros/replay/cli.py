"""``tartanvo-replay``: replay recordings through the TartanVO pipeline and score them; ``score`` mode for trajectories.

Usage::

    tartanvo-replay INPUT [INPUT ...] --out DIR [options]     one recording -> DIR; several -> DIR/<name>/ + comparison.md
    tartanvo-replay batch INPUT [INPUT ...] --out DIR          the same, always with a comparison table
    tartanvo-replay INPUT --list                               topics and types of a recording
    tartanvo-replay score EST [EST ...] --gt GT --out DIR [--names A B ...] [--recording NAME]

Errors print one line (``tartanvo-replay: error: ...``) and exit with the code of their class
(:mod:`tartanvo_ros.replay.errors`); 2 for a usage error, 12 for a checkpoint problem.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Optional

from tartanvo_ros.device import DeviceError
from tartanvo_ros.errors import InputError, TartanVOError
from tartanvo_ros.geometry import xyz_quat_xyzw
from tartanvo_ros.network.matching import DIS_PRESETS
from tartanvo_ros.node_params import DEFAULT_CAMERA_TO_BASE, transform_from_camera_to_base
from tartanvo_ros.network.onnx_backend import BACKENDS
from tartanvo_ros.pipeline import MOTION_SOURCES, PRECISIONS, PipelineConfig
from tartanvo_ros.evaluation.report import MIN_POSES, Result, failure_reason
from tartanvo_ros.replay.compare import check_name, collect_results, score_recording, write_comparison
from tartanvo_ros.replay.errors import (
    EstimateFrameWarning,
    GroundTruthError,
    GroundTruthFrameWarning,
    NoOverlapError,
    OutputError,
    ReplayError,
    ReplayWarning,
    UsageError,
)
from tartanvo_ros.replay.harness import (
    GroundTruthOptions,
    Runner,
    TopicChoice,
    image_span_ns,
    list_topics,
    load_ground_truth,
    replay,
    warn_body_frame,
)
from tartanvo_ros.replay.recording import read_euroc_yaml
from tartanvo_ros.replay.results import check_comparison_folder, staged_dir, write_failure
from tartanvo_ros.replay.scoring import ASSOCIATION_MODES, AssociationConfig
from tartanvo_ros.replay.trajectories import apply_offset, parse_offset, read_trajectory_file

PROG = "tartanvo-replay"
CHECKPOINT_EXIT_CODE = 12
USAGE_EXIT_CODE = 2
"""argparse's exit code for usage errors, also given to a ``--device`` this machine does not have."""
MODES_HELP = f"""modes:
  {PROG} INPUT --out DIR                    one recording -> the results folder DIR
  {PROG} batch INPUT [INPUT ...] --out DIR  DIR/<recording>/ each and one table, DIR/comparison.md
                                                     (several INPUTs without 'batch' do the same)
  {PROG} score EST [EST ...] --gt GT --out DIR
                                                     score trajectory files of any system against ground truth
                                                     ({PROG} score --help)"""
"""The modes, at the end of ``tartanvo-replay --help``."""
_T_BASE_CAM_NODE = transform_from_camera_to_base(DEFAULT_CAMERA_TO_BASE)
NODE_DEFAULT_EST_OFFSET: tuple[float, ...] = tuple(round(v, 6) + 0.0 for v in xyz_quat_xyzw(_T_BASE_CAM_NODE))
"""``tartanvo_node``'s default ``camera_to_base`` as ``--est-offset`` values (x y z qx qy qz qw)."""
_NODE_OFFSET_ARGS = " ".join(f"{v:g}" for v in NODE_DEFAULT_EST_OFFSET)


class ProgressBar:
    """``name [#####.....] 120/600 frames, 14.2 fps`` on stderr, redrawn in place at most 10 times a second."""

    def __init__(self, name: str, enabled: bool) -> None:
        self.name = name
        self.enabled = enabled
        self.start = time.perf_counter()
        self.last = 0.0

    def __call__(self, done: int, total: int) -> None:
        now = time.perf_counter()
        if not self.enabled or (now - self.last < 0.1 and done < total):
            return
        self.last = now
        width = 30
        filled = int(width * done / total) if total > 0 else width
        fps = done / (now - self.start) if now > self.start else 0.0
        sys.stderr.write(f"\r{self.name} [{'#' * filled}{'.' * (width - filled)}] {done}/{total} frames, {fps:.1f} fps")
        if done >= total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def _non_negative_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    value = _parse(text, int, "an integer")
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def _positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    value = _parse(text, int, "an integer")
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text}")
    return value


def _non_negative_float(text: str) -> float:
    """argparse type: a finite number >= 0."""
    value = _parse(text, float, "a number")
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return value


def _parse(text: str, kind: type, what: str) -> Any:
    try:
        return kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}") from None


def _association_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--association", choices=ASSOCIATION_MODES, default="interpolate",
                   help="interpolate ground truth at estimate stamps (default) or take the nearest stamp")
    p.add_argument("--t-max-diff", type=_non_negative_float, default=0.01, metavar="S",
                   help="nearest association: largest stamp difference, s (default 0.01, as evo)")
    p.add_argument("--max-gap", type=_non_negative_float, default=0.1, metavar="S",
                   help="interpolation: longest ground-truth gap interpolated across, s (default 0.1)")
    p.add_argument("--min-poses", type=int, default=MIN_POSES,
                   help=f"comparison tables: fewer associated poses is a failure (default {MIN_POSES})")


def _gt_args(p: argparse.ArgumentParser, required: bool) -> None:
    p.add_argument("--gt", type=Path, required=required,
                   help="ground truth: TUM, KITTI, EuRoC csv, a bag (topic auto-detected) or a EuRoC folder")
    p.add_argument("--gt-topic", help="ground-truth topic (TransformStamped, PoseStamped, Odometry, PointStamped)")
    p.add_argument("--gt-offset", type=float, nargs=7, metavar=("X", "Y", "Z", "QX", "QY", "QZ", "QW"),
                   help="camera pose in the ground-truth body frame (T_G_C; m, quat_xyzw): T_W_C = T_W_G T_G_C")
    p.add_argument("--gt-times", type=Path, help="times file of a KITTI ground truth")
    p.add_argument("--gt-rate-hz", type=float, help="frame rate of a KITTI ground truth without times file")


def replay_parser(prog: str = PROG) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=prog, formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Replay recordings through the TartanVO pipeline and score them; batch and score modes below.",
        epilog=MODES_HELP,
    )
    p.add_argument("inputs", nargs="+", type=Path, metavar="INPUT",
                   help="ROS 2 bag (folder, .mcap, .db3), ROS 1 .bag, or EuRoC ASL folder")
    p.add_argument("--out", type=Path, help="results folder (replaced atomically)")
    p.add_argument("--list", action="store_true", help="print the topics and types of each input and exit")
    _gt_args(p, required=False)
    p.add_argument("--image-topic",
                   help="image topic, sensor_msgs/Image or CompressedImage (.../compressed) (default: auto-detected)")
    p.add_argument("--camera-info-topic", help="camera_info topic (default: next to the image topic)")
    p.add_argument("--camera-yaml", type=Path,
                   help="calibration for bags without camera_info: a EuRoC/Kalibr-style sensor.yaml (e.g. mav0/cam0/sensor.yaml)")
    p.add_argument("--rectified", choices=("auto", "true", "false"), default="auto",
                   help="images already rectified? auto: from the topic name (image_rect*)")
    p.add_argument("--checkpoint", type=Path, help="model file, official or ours (default: the bundled model)")
    p.add_argument("--matcher", choices=("network", "dis"), help="matching stage (default: the checkpoint's)")
    p.add_argument("--dis-preset", choices=sorted(DIS_PRESETS),
                   help="DIS preset with the DIS matcher (default: the checkpoint's, balanced-lean for the bundled model; README 'Speed' compares them)")
    p.add_argument("--motion", choices=MOTION_SOURCES, default=PipelineConfig.motion,
                   help="pose source (default: the node's default, 'refined'): the network alone, network + epipolar "
                        "refinement, or the essential-matrix baseline")
    p.add_argument("--device", default="cpu", help="torch device (cpu, cuda, cuda:N)")
    p.add_argument("--precision", choices=PRECISIONS, default="fp32",
                   help="matching-network arithmetic (bf16: PWC-Net only, see docs/speed_history.md)")
    p.add_argument("--inference-backend", choices=BACKENDS, default=PipelineConfig.inference_backend,
                   help="what runs the pose network and PWC-Net's encoder on the CPU (default auto: ONNX Runtime when "
                        "installed, else torch)")
    p.add_argument("--threads", type=_non_negative_int, default=0,
                   help="torch CPU threads (default 0: automatic, 1 with the DIS matcher, all cores with the network)")
    p.add_argument("--scale-m", type=_non_negative_float, default=1.0,
                   help="metres per frame step (default 1: unit steps, scale unknown; Sim(3)/oracle metrics apply)")
    p.add_argument("--live", action="store_true", help="run through a spawned tartanvo_node over ROS 2")
    p.add_argument("--rate", type=float, default=0.0,
                   help="live: publish at recording time x RATE (1 = real time); 0 = lockstep, nothing dropped")
    p.add_argument("--max-frames", type=_positive_int, help="replay at most this many frames")
    p.add_argument("--name", help="system name in comparison tables (default from the checkpoint and mode)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _association_args(p)
    return p


def score_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=f"{PROG} score", description="Score trajectories against ground truth.")
    p.add_argument("estimates", nargs="+", type=Path, metavar="EST",
                   help="TUM, KITTI (with --times or --rate-hz), EuRoC csv, or a bag with an Odometry/PoseStamped topic")
    p.add_argument("--out", type=Path, required=True, help="results folder (recordings accumulate; comparison.md rebuilt)")
    p.add_argument("--names", nargs="+", help="system names, one per estimate (default: file names)")
    p.add_argument("--recording", help="recording name (default: the ground truth's name)")
    p.add_argument("--times", type=Path, help="times file of KITTI estimates")
    p.add_argument("--rate-hz", type=float, help="frame rate of KITTI estimates without times file")
    p.add_argument("--est-topic", help="pose topic of bag estimates (default: the only pose topic)")
    p.add_argument("--est-offset", type=float, nargs=7, metavar=("X", "Y", "Z", "QX", "QY", "QZ", "QW"),
                   help="camera pose in the estimates' body frame (T_B_C; m, quat_xyzw): T_W_C = T_W_B T_B_C; for "
                        "tartanvo_node's /tartanvo/odom (base_link poses) its camera_to_base, by default " + _NODE_OFFSET_ARGS)
    _gt_args(p, required=True)
    _association_args(p)
    return p


def _association(args: argparse.Namespace) -> AssociationConfig:
    return AssociationConfig(args.association, int(round(args.t_max_diff * 1e9)), int(round(args.max_gap * 1e9)))


def _gt_options(args: argparse.Namespace) -> GroundTruthOptions:
    offset = parse_offset(args.gt_offset) if args.gt_offset else None
    return GroundTruthOptions(args.gt, args.gt_times, args.gt_rate_hz, offset)


def _make_runner(args: argparse.Namespace) -> tuple[Runner, dict[str, Any], str]:
    """The offline or live runner, its description and the default system name."""
    from tartanvo_ros.checkpoint import default_checkpoint_path

    checkpoint = args.checkpoint or default_checkpoint_path()
    name = args.name or f"tartanvo-{Path(checkpoint).stem}" + ("" if args.motion == PipelineConfig.motion else f"-{args.motion}")
    if args.live:
        from tartanvo_ros.replay.live import LiveConfig, run_live

        if args.scale_m != 1.0 or args.device != "cpu" or args.precision != "fp32":
            raise UsageError("--live runs the node with unit steps on the CPU in fp32: --scale-m 1, --device cpu, --precision fp32")
        config = LiveConfig(Path(checkpoint).resolve(), args.matcher or "", args.dis_preset or "", args.motion, args.threads,
                            args.rate, inference_backend=args.inference_backend)
        details = {"mode": f"live (tartanvo_node, {'lockstep' if args.rate <= 0 else f'rate x{args.rate:g}'})"}

        def live(frames: Any, max_frames: Optional[int], progress: Any) -> Any:
            _check_checkpoint(args, checkpoint)
            return run_live(frames, config, max_frames=max_frames, progress=progress)

        return live, {**details, "checkpoint": str(checkpoint)}, name
    details = {
        "mode": "offline (in-process pipeline)",
        "checkpoint": str(checkpoint),
        "motion": args.motion,
        "scale": "unit steps (unknown scale)" if args.scale_m == 1.0 else f"{args.scale_m:g} m per frame",
    }
    loaded: list[Runner] = []

    def offline(frames: Any, max_frames: Optional[int], progress: Any) -> Any:
        if not loaded:  # the model loads only once the recording has been opened and checked
            loaded.append(_offline_runner(args, checkpoint, details))
        return loaded[0](frames, max_frames, progress)

    return offline, details, name


def _check_checkpoint(args: argparse.Namespace, checkpoint: Path) -> None:
    """Fail clearly when the bundled default model (no ``--checkpoint``) is not installed."""
    if args.checkpoint is None and not checkpoint.exists():
        raise TartanVOError(f"the bundled default model is missing: {checkpoint}; pass --checkpoint FILE")


def _offline_runner(args: argparse.Namespace, checkpoint: Path, details: dict[str, Any]) -> Runner:
    """Load the model and build the in-process runner; adds the model's description to ``details``."""
    _check_checkpoint(args, checkpoint)
    import torch

    from tartanvo_ros.checkpoint import ModelMetadata, load_checkpoint
    from tartanvo_ros.pipeline import PipelineConfig, VOSession, recommended_torch_threads, use_recommended_opencv_threads
    from tartanvo_ros.replay.offline import PipelineMotion, run_offline
    from tartanvo_ros.runtime import keep_freed_memory

    model = load_checkpoint(checkpoint, device=args.device, matcher=args.matcher, dis_preset=args.dis_preset)
    torch.set_num_threads(args.threads or recommended_torch_threads(model))
    use_recommended_opencv_threads(model)
    keep_freed_memory()
    # Checks the options against the model (e.g. bf16 needs a matching network) before reading; the first recording
    # then uses this session (building one exports the ONNX Runtime parts, ~1-2 s).
    try:
        config = PipelineConfig(device=args.device, motion=args.motion, precision=args.precision,
                                inference_backend=args.inference_backend)
        unused = [VOSession(model, config)]
    except InputError as exc:  # options that do not fit the model or this machine: a usage error
        raise UsageError(str(exc)) from None
    details["inference_backend"] = unused[0].inference_backend
    meta: ModelMetadata = getattr(model, "metadata")
    matcher = f"dis {meta.dis_preset}" if meta.matcher == "dis" else meta.matcher
    details["checkpoint"] = f"{checkpoint} (matcher {matcher}, trained on {meta.trained_on})"

    def run(frames: Any, max_frames: Optional[int], progress: Any) -> Any:
        source = PipelineMotion(unused.pop() if unused else VOSession(model, config))  # a fresh session per recording
        return run_offline(frames, source, scale_m=args.scale_m, max_frames=max_frames, progress=progress)

    return run


def recording_name(path: Path) -> str:
    """A recording's name from its path: a bag file's stem, a folder's name; a EuRoC sequence's name when given as
    its ``mav0`` or as a csv in ``mav0`` (``V1_01/mav0/state_groundtruth_estimate0/data.csv`` -> ``V1_01``)."""
    if path.name == "mav0":
        path = path.parent
    elif path.suffix == ".csv" and path.parent.parent.name == "mav0":
        path = path.parent.parent.parent
    return (path.stem if path.is_file() else path.name) or "recording"


def _unique_names(inputs: Sequence[Path]) -> list[str]:
    """Folder names for batch results: :func:`recording_name`, ``_2``, ``_3`` ... on repeats."""
    names: list[str] = []
    for path in inputs:
        base = recording_name(path)
        name, n = base, 2
        while name in names:
            name, n = f"{base}_{n}", n + 1
        names.append(name)
    return names


def run_replay(args: argparse.Namespace, batch: bool) -> int:
    if args.list:
        for path in args.inputs:
            print(f"{path}:\n{list_topics(path)}")
        return 0
    if args.out is None:
        raise UsageError("--out DIR is required (or --list)")
    _check_shared_inputs(args)
    collection = batch or len(args.inputs) > 1
    if collection:
        check_comparison_folder(args.out)
    runner, details, system = _make_runner(args)
    rectified = None if args.rectified == "auto" else args.rectified == "true"
    choice = TopicChoice(args.image_topic, args.camera_info_topic, args.gt_topic, rectified, args.camera_yaml)
    common = dict(choice=choice, gt=_gt_options(args), association=_association(args), max_frames=args.max_frames)
    if not collection:
        bar = ProgressBar(args.inputs[0].name, not args.quiet)
        metrics = replay(args.inputs[0], args.out, runner, progress=bar, run_details=details, system=system, **common)
        _print_headline(args.out, metrics)
        return 0
    results: dict[str, dict[str, Result]] = {}
    failures: list[ReplayError] = []
    for path, rec in zip(args.inputs, _unique_names(args.inputs)):
        bar = ProgressBar(rec, not args.quiet)
        folder = args.out / rec
        try:
            metrics = replay(path, folder, runner, progress=bar, run_details=details, system=system,
                             keep_previous_success=True, **common)
        except UsageError:
            raise  # every recording would fail alike
        except ReplayError as exc:
            failures.append(exc)
            sys.stderr.write(f"{PROG}: {rec}: {_one_line(exc)}\n")
            # kept_output: the run's folder holds its estimate and failure.json already; OutputError: the folder
            # cannot be written (or is not ours to replace), so nothing is written there; a previous successful run
            # (metrics.json) is not replaced by this failure
            if exc.kept_output is None and not isinstance(exc, OutputError):
                if (folder / "metrics.json").is_file():
                    sys.stderr.write(f"{PROG}: {rec}: the previous results in {folder} are kept (not this failure)\n")
                else:
                    try:
                        with staged_dir(folder) as stage:
                            write_failure(stage, _one_line(exc), {"input": str(path)})
                    except OutputError as output_exc:
                        sys.stderr.write(f"{PROG}: {rec}: failure.json not written: {_one_line(output_exc)}\n")
            results[rec] = {system: _one_line(exc)}
            continue
        results[rec] = {system: metrics}
        _print_headline(folder, metrics, args.min_poses)
    write_comparison(args.out, results, min_poses=args.min_poses)
    print(f"comparison: {args.out / 'comparison.md'}")
    if len(failures) == len(args.inputs):
        raise failures[-1]
    return 0


def _check_shared_inputs(args: argparse.Namespace) -> None:
    """The files every recording shares (``--gt``, ``--gt-times``, ``--camera-yaml``), checked once before any
    recording: in batch mode a mistake there is not each recording's failure."""
    for option, path in (("--gt", args.gt), ("--gt-times", args.gt_times)):
        if path is not None and not path.exists():
            raise GroundTruthError(f"{option} {path} not found")
    if args.camera_yaml is not None:
        read_euroc_yaml(args.camera_yaml)


def _print_headline(out: Path, metrics: dict[str, Any], min_poses: Optional[int] = None) -> None:
    """One line per run; with ``min_poses`` (runs that go into ``comparison.md``) also why the table marks it failed."""
    ate = metrics.get("ate_sim3_rmse_m")
    text = f"ATE (Sim3) {ate:.4f} m, " if isinstance(ate, float) else ""
    note = "" if min_poses is None else _table_note(metrics, min_poses)
    print(f"{out}: {text}{metrics['frames_tracked']}/{metrics['frames_total']} frames tracked in {metrics['runtime_s']:.2f} s{note}")


def _table_note(metrics: dict[str, Any], min_poses: int) -> str:
    """``"; comparison.md marks it x (reason)"`` for a scored run that the comparison table counts as failed, else ``""``."""
    failed = failure_reason(metrics, min_poses=min_poses)
    return f"; comparison.md marks it x ({failed})" if failed else ""


def run_score(args: argparse.Namespace) -> int:
    names = args.names or [p.stem for p in args.estimates]
    if len(names) != len(args.estimates):
        raise UsageError(f"--names has {len(names)} names for {len(args.estimates)} estimates")
    if len(set(names)) != len(names):
        raise UsageError(f"system names must be unique, got {names}")
    options = _gt_options(args)
    est_offset = parse_offset(args.est_offset, "--est-offset") if args.est_offset else None
    check_comparison_folder(args.out)
    gt = load_ground_truth(args.gt, args.gt_topic, options)
    if options.offset is None:
        warn_body_frame(gt, "--gt-offset", GroundTruthFrameWarning)
    recording = check_name(args.recording or recording_name(args.gt), "recording")
    estimates = []
    for name, path in zip(names, args.estimates):
        series = read_trajectory_file(path, topic=args.est_topic, times=args.times, rate_hz=args.rate_hz)
        if est_offset is not None:
            series = apply_offset(series, est_offset, "--est-offset")
        else:
            warn_body_frame(series, "--est-offset", EstimateFrameWarning, hint=(
                f"; tartanvo_node's /tartanvo/odom is base_link, its default camera_to_base gives --est-offset "
                f"{_NODE_OFFSET_ARGS}"))
        estimates.append((check_name(name, "system"), series))
    span = image_span_ns(args.gt)  # read before the results folder is made: a corrupt recording leaves nothing
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create the results folder {args.out}: {exc}") from None
    results = score_recording(args.out, recording, estimates, gt, association=_association(args), recording_span_ns=span)
    for system, result in results.items():
        line = f"x ({result})" if isinstance(result, str) else f"ATE (Sim3) {result['ate_sim3_rmse_m']:.4f} m"
        note = "" if isinstance(result, str) else _table_note(result, args.min_poses)
        print(f"{recording}/{system}: {line}{note}")
    write_comparison(args.out, collect_results(args.out), min_poses=args.min_poses)
    print(f"comparison: {args.out / 'comparison.md'}")
    if all(isinstance(r, str) for r in results.values()):
        raise NoOverlapError("no estimate could be scored: " + "; ".join(f"{s}: {r}" for s, r in results.items()))
    return 0


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point; returns the exit code (0 success, the error class's code otherwise)."""
    with warnings.catch_warnings():
        warnings.simplefilter("always", ReplayWarning)
        shown = warnings.showwarning

        def show(message: Any, category: Any, *args: Any, **kwargs: Any) -> None:
            if issubclass(category, ReplayWarning):  # the harness's own: one line, as the errors
                sys.stderr.write(f"{PROG}: warning: {_one_line(message)}\n")
            else:
                shown(message, category, *args, **kwargs)

        warnings.showwarning = show
        return _main(list(sys.argv[1:] if argv is None else argv))


def _main(args_list: list[str]) -> int:
    try:
        if args_list[:1] == ["score"]:
            return run_score(score_parser().parse_args(args_list[1:]))
        if args_list[:1] == ["batch"]:
            return run_replay(replay_parser(f"{PROG} batch").parse_args(args_list[1:]), batch=True)
        return run_replay(replay_parser().parse_args(args_list), batch=False)
    except ReplayError as exc:
        sys.stderr.write(f"{PROG}: error: {_one_line(exc)}\n")
        return exc.EXIT_CODE
    except DeviceError as exc:  # a --device this machine does not have: a usage error
        sys.stderr.write(f"{PROG}: error: {_one_line(exc)}\n")
        return USAGE_EXIT_CODE
    except TartanVOError as exc:
        sys.stderr.write(f"{PROG}: error: {_one_line(exc)}\n")
        return CHECKPOINT_EXIT_CODE
    except KeyboardInterrupt:
        sys.stderr.write(f"{PROG}: interrupted\n")
        return 130
