"""Score mode and comparison reports: several systems' trajectories against one ground truth, tables over recordings.

Layout of a score results folder ``OUT``::

    OUT/comparison.md                 one table per metric: systems x recordings (best bold, ``x (reason)``)
    OUT/<recording>/overlay.png       every system's Sim(3)-aligned estimate over the ground truth
    OUT/<recording>/<system>/...      the per-run files of :mod:`.results` (or ``failure.json``)

Each ``score`` call (re)writes one recording and rebuilds ``comparison.md`` from every recording in ``OUT``.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
import numpy as np

from tartanvo_ros.evaluation.io import atomic_write_text
from tartanvo_ros.evaluation.plots import plot_overlay
from tartanvo_ros.evaluation.report import COMPARISON_KEYS, MIN_POSES, Result, comparison_markdown
from tartanvo_ros.replay.errors import NoOverlapError, OutputError
from tartanvo_ros.replay.results import (
    COMPARISON_FILE,
    OVERLAY_FILE,
    check_recording_folder,
    read_result,
    staged_dir,
    write_failure,
    write_scored,
)
from tartanvo_ros.replay.scoring import AssociationConfig, score
from tartanvo_ros.replay.trajectories import PoseSeries


def check_name(name: str, what: str) -> str:
    """``name`` if it is usable as one folder name (no separators, not hidden)."""
    if not name or "/" in name or "\\" in name or name.startswith(".") or name in ("..",):
        raise OutputError(f"{what} name {name!r} cannot be a folder name")
    return name


def score_recording(
    out: Path,
    recording: str,
    estimates: Sequence[tuple[str, PoseSeries]],
    gt: PoseSeries,
    *,
    association: AssociationConfig = AssociationConfig(),
    recording_span_ns: tuple[int, int] | None = None,
) -> dict[str, Result]:
    """Score each ``(system, estimate)`` into ``out/recording/system/``; failures become ``failure.json``.

    ``recording_span_ns``: first/last image of the recording, for ``coverage`` (None: the ground truth's span).
    Writes ``out/recording/overlay.png`` with every scored system. Returns ``{system: metrics or reason}``.
    Raises :class:`OutputError` if ``out/recording`` holds anything but ``overlay.png`` and folders.
    """
    folder = out / check_name(recording, "recording")
    check_recording_folder(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create the recording folder {folder}: {exc}") from None
    results: dict[str, Result] = {}
    aligned: dict[str, np.ndarray] = {}
    for system, series in estimates:
        details = {"estimate": series.source, "ground truth": gt.source, "association": association.describe()}
        with staged_dir(folder / check_name(system, "system")) as stage:
            try:
                scored = score(series.trajectory, gt, config=association, recording_span_ns=recording_span_ns)
            except NoOverlapError as exc:  # and DegenerateTrajectoryError (stationary, collinear): recorded, the rest go on
                write_failure(stage, str(exc), details)
                results[system] = str(exc)
                continue
            title = f"{recording}: {system}"
            results[system] = write_scored(
                stage, scored, full_estimate=series.trajectory, title=title, details=details, extra_metrics={}
            )
            aligned[system] = scored.evaluation.estimate_sim3_positions
    if aligned:
        stamps = gt.trajectory.stamps_ns
        first, last = recording_span_ns or (int(stamps[0]), int(stamps[-1]))
        inside = (stamps >= first) & (stamps <= last)
        reference = gt.trajectory.positions[inside] if inside.any() else gt.trajectory.positions
        try:
            plot_overlay(folder / OVERLAY_FILE, reference, aligned, title=f"{recording} (Sim(3) aligned)")
        except OSError as exc:
            raise OutputError(f"cannot write {folder / OVERLAY_FILE}: {exc}") from None
    return results


def collect_results(out: Path) -> dict[str, dict[str, Result]]:
    """``{recording: {system: metrics or reason}}`` of every ``out/<recording>/<system>/`` results folder."""
    results: dict[str, dict[str, Result]] = {}
    for rec in sorted(p for p in out.iterdir() if p.is_dir() and not p.name.startswith(".")):
        per_system = {}
        for system in sorted(p for p in rec.iterdir() if p.is_dir() and not p.name.startswith(".")):
            result = read_result(system)
            if result is not None:
                per_system[system.name] = result
        if per_system:
            results[rec.name] = per_system
    return results


def write_comparison(
    out: Path,
    results: Mapping[str, Mapping[str, Result]],
    *,
    min_poses: int = MIN_POSES,
    keys: Sequence[str] = COMPARISON_KEYS,
) -> str:
    """Write ``out/comparison.md`` (atomically) and return its text; :class:`OutputError` if it cannot be written."""
    text = "# Comparison\n\n" + comparison_markdown(results, keys, min_poses=min_poses)
    try:
        atomic_write_text(out / COMPARISON_FILE, text)
    except OSError as exc:
        raise OutputError(f"cannot write {out / COMPARISON_FILE}: {exc}") from None
    return text

