"""The results folder of one scored run, written atomically (staged in a hidden sibling, then renamed).

Files:
- ``estimate_tum.txt``, ``groundtruth_tum.txt``: associated camera poses (optical frame), same stamps, TUM,
  the estimate as estimated (``evo_ape tum groundtruth_tum.txt estimate_tum.txt -as`` gives ``ate_sim3_rmse_m``);
- ``metrics.json``: the evaluation metrics plus ``runtime_s`` and a ``run`` block (input, topics, skips);
- ``summary.md``: metric table and run details; ``trajectory.png``: top/side view (ground truth dashed), ATE over time;
- ``bag/``: a ROS 2 bag (mcap storage) with ``nav_msgs/Odometry`` on ``/tartanvo/odom`` (as the node publishes:
  ``odom`` -> ``base_link``, unaligned), ``/tartanvo/odom_aligned`` (Sim(3)-aligned, ``world``) and
  ``/groundtruth/odom`` (``world`` -> ``base_link``), for Foxglove.

A failed score leaves ``failure.json`` (``{"reason": ...}``) instead, so comparisons can show ``x (reason)``.
An existing folder is replaced only if it holds nothing but these names, ``metrics.json`` or ``failure.json`` among
them; the folders of comparisons (``comparison.md``, ``overlay.png`` and subfolders) are checked likewise.
"""
from __future__ import annotations

import contextlib
import json
import secrets
import shutil
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from msg_adapters import odometry_msg
from tartanvo_ros.evaluation.io import replace_folder, write_json, write_tum
from tartanvo_ros.evaluation.metrics import align_poses
from tartanvo_ros.evaluation.plots import plot_evaluation
from tartanvo_ros.evaluation.report import SUMMARY_KEYS, summary_markdown
from tartanvo_ros.evaluation.trajectory import Trajectory
from tartanvo_ros.geometry import R_BASE_OPTICAL, make_transform, se3_inverse
from tartanvo_ros.replay.errors import OutputError
from tartanvo_ros.replay.scoring import Scored

FloatArray = npt.NDArray[np.float64]
RESULT_FILES = frozenset(
    {"estimate_tum.txt", "groundtruth_tum.txt", "metrics.json", "failure.json", "summary.md", "trajectory.png", "bag"}
)
"""Every name this harness writes into one run's results folder (:func:`write_scored`, :func:`write_failure`, and the
unscored runs of :mod:`.harness`)."""
RESULT_MARKERS = ("metrics.json", "failure.json")
"""A results folder holds one of these."""
COMPARISON_FILE = "comparison.md"
OVERLAY_FILE = "overlay.png"
DEFAULT_T_BASE_CAM: FloatArray = make_transform(R_BASE_OPTICAL, np.zeros(3))
ODOM_TYPE = "nav_msgs/msg/Odometry"


def _is_replaceable(path: Path) -> bool:
    """True if ``path`` is absent, empty, or a results folder written by this harness: nothing but the names of
    :data:`RESULT_FILES`, among them ``metrics.json`` or ``failure.json``."""
    if not path.exists():
        return True
    if not path.is_dir():
        return False
    names = {p.name for p in path.iterdir()}
    return not names or (names <= RESULT_FILES and any(m in names for m in RESULT_MARKERS))


def check_replaceable(out: Path) -> None:
    """Raise :class:`OutputError` if ``out`` exists and is not empty nor a results folder of this harness."""
    try:
        replaceable = _is_replaceable(out)
    except OSError as exc:  # e.g. an unreadable folder
        raise OutputError(f"cannot check {out} before replacing it: {exc}") from None
    if not replaceable:
        raise OutputError(f"refusing to replace {out}: it exists and is not a tartanvo-replay results folder")


def _check_folder_of_folders(out: Path, files: frozenset[str], required: str | None, what: str) -> None:
    """Raise :class:`OutputError` unless ``out`` is absent, empty, or holds only folders and ``files`` (``required``
    among them); hidden names (staging of this harness) are ignored."""
    try:
        _check_folder_entries(out, files, required, what)
    except OSError as exc:  # e.g. an unreadable folder in it
        raise OutputError(f"cannot check {out} before writing into it: {exc}") from None


def _check_folder_entries(out: Path, files: frozenset[str], required: str | None, what: str) -> None:
    if not out.exists():
        return
    if not out.is_dir():
        raise OutputError(f"refusing to write into {out}: it is not a tartanvo-replay {what} (it is a file)")
    entries = _visible(out)
    foreign = sorted(p.name for p in entries if p.name not in files and not p.is_dir())
    if foreign:
        found = "it holds " + ", ".join(foreign[:3]) + (" ..." if len(foreign) > 3 else "")
    elif entries and required is not None and not (out / required).is_file() and not all(map(_holds_results, entries)):
        found = f"no {required}, and not every folder in it holds results of this harness"
    else:
        return
    raise OutputError(f"refusing to write into {out}: it is not a tartanvo-replay {what} ({found}); pick an empty or new folder")


def _visible(folder: Path) -> list[Path]:
    """The entries of ``folder`` that are not hidden (hidden ones are this harness's staging)."""
    return [p for p in folder.iterdir() if not p.name.startswith(".")]


def _holds_results(path: Path) -> bool:
    """True for a results folder (batch mode's ``OUT/<recording>``) or a folder of results folders and its
    ``overlay.png`` (score mode's): what a batch or score run interrupted before its ``comparison.md`` leaves."""
    if not path.is_dir():
        return False
    entries = _visible(path)
    if entries and _is_replaceable(path):
        return True
    folders = [p for p in entries if p.name != OVERLAY_FILE]
    return bool(folders) and all(p.is_dir() and bool(_visible(p)) and _is_replaceable(p) for p in folders)


def check_comparison_folder(out: Path) -> None:
    """Raise :class:`OutputError` unless ``out`` (batch and score mode's ``--out``) is absent, empty, or a comparison
    folder of this harness: ``comparison.md`` and recording folders only, or (a run interrupted before it wrote
    ``comparison.md``) only folders of results."""
    _check_folder_of_folders(out, frozenset({COMPARISON_FILE}), COMPARISON_FILE, "comparison folder")


def check_recording_folder(folder: Path) -> None:
    """Raise :class:`OutputError` unless ``folder`` (score mode's ``OUT/<recording>``) is absent, empty, or holds only
    ``overlay.png`` and system folders."""
    _check_folder_of_folders(folder, frozenset({OVERLAY_FILE}), None, "recording folder of a comparison")


@contextlib.contextmanager
def staged_dir(out: Path) -> Iterator[Path]:
    """A hidden temp folder next to ``out`` that replaces ``out`` when the block succeeds; removed on error.

    Refuses to replace an existing non-empty folder that is not a results folder.
    """
    check_replaceable(out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        stage = out.parent / f".{out.name}.tmp-{secrets.token_hex(8)}"
        stage.mkdir()  # not mkdtemp (0700): the umask applies, as to any folder the user makes
    except OSError as exc:
        raise OutputError(f"cannot create the results folder next to {out}: {exc}") from None
    try:
        try:
            yield stage
        except OSError as exc:  # disk full, permissions: the stage goes, the previous results stay
            raise OutputError(f"cannot write the results for {out}: {exc}") from exc
        _replace(stage, out)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise


def _replace(stage: Path, out: Path) -> None:
    """``replace_folder``, its failure an :class:`OutputError` (the previous results stay)."""
    try:
        replace_folder(stage, out)
    except OSError as exc:
        raise OutputError(f"cannot move the results into {out}: {exc}") from exc


def _base_poses(camera_poses: FloatArray, T_base_cam: FloatArray) -> FloatArray:
    """Body poses ``T_w_base = T_w_cam @ T_base_cam^-1`` (N, 4, 4)."""
    return np.asarray(camera_poses) @ se3_inverse(T_base_cam)


def write_odometry_bag(
    path: Path, estimate: Trajectory, reference: Trajectory | None, aligned: FloatArray | None, T_base_cam: FloatArray
) -> None:
    """ROS 2 bag (mcap) at ``path`` with the estimate (``odom`` frame, as the node), aligned estimate and ground truth."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    odom_type = store.types[ODOM_TYPE]
    odom_poses = T_base_cam @ _base_poses(estimate.poses, T_base_cam)  # T_odom_base with odom = first body pose
    streams: list[tuple[str, str, Trajectory, FloatArray]] = [("/tartanvo/odom", "odom", estimate, odom_poses)]
    if reference is not None and aligned is not None:
        streams.append(("/tartanvo/odom_aligned", "world", reference, _base_poses(aligned, T_base_cam)))
        streams.append(("/groundtruth/odom", "world", reference, _base_poses(reference.poses, T_base_cam)))
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        for topic, frame, trajectory, poses in streams:
            connection = writer.add_connection(topic, ODOM_TYPE, typestore=store)
            for stamp, pose in zip(trajectory.stamps_ns, poses):
                msg = odometry_msg(odom_type, pose, int(stamp), frame, "base_link", namespace=store.types)
                writer.write(connection, int(stamp), store.serialize_cdr(msg, ODOM_TYPE))


def details_markdown(details: Mapping[str, Any]) -> str:
    """A ``| item | value |`` table of run details (input, topics, skipped messages, runtime)."""
    lines = ["", "| run | |", "| --- | --- |"]
    lines += [f"| {k} | {v} |" for k, v in details.items()]
    return "\n".join(lines) + "\n"


def write_scored(
    out: Path,
    scored: Scored,
    *,
    full_estimate: Trajectory,
    title: str,
    details: Mapping[str, Any],
    extra_metrics: Mapping[str, Any],
    T_base_cam: FloatArray = DEFAULT_T_BASE_CAM,
) -> dict[str, Any]:
    """Write every file of one scored run into ``out`` (an existing, staged folder); returns metrics.json's content."""
    metrics: dict[str, Any] = {**scored.metrics, **extra_metrics, "run": dict(details)}
    write_tum(out / "estimate_tum.txt", scored.estimate)
    write_tum(out / "groundtruth_tum.txt", scored.reference)
    write_json(out / "metrics.json", metrics)
    keys = SUMMARY_KEYS + tuple(k for k in ("runtime_s", "fps") if k in metrics)
    summary = summary_markdown(metrics, title, keys) + details_markdown(details)
    (out / "summary.md").write_text(summary, encoding="utf-8")
    plot_evaluation(out / "trajectory.png", scored.evaluation, title=title)
    aligned, _ = align_poses(scored.estimate.poses, scored.reference.poses, "sim3")
    write_odometry_bag(out / "bag", full_estimate, scored.reference, aligned, T_base_cam)
    return metrics


def write_failure(out: Path, reason: str, details: Mapping[str, Any], metrics: Mapping[str, Any] | None = None) -> None:
    """``failure.json`` with the reason a run could not be scored (into a staged folder), and the run's counts
    (``metrics``) where it ran."""
    data: dict[str, Any] = {"reason": reason, "run": dict(details)}
    if metrics is not None:
        data["metrics"] = dict(metrics)
    write_json(out / "failure.json", data)


def read_result(folder: Path) -> Mapping[str, Any] | str | None:
    """A results folder's metrics dict, its failure reason, or None if it holds neither; ``OutputError`` if the file
    is unreadable (edited, truncated by hand)."""
    for name, key in (("metrics.json", None), ("failure.json", "reason")):
        path = folder / name
        if path.is_file():
            try:
                data = json.loads(path.read_text(encoding="utf-8"))
                return data if key is None else str(data[key])
            except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError) as exc:
                what = f"no {exc}" if isinstance(exc, KeyError) else str(exc)
                raise OutputError(f"cannot read the results in {path} ({what}); move or delete that folder") from None
    return None
