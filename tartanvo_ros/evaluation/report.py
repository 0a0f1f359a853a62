"""Markdown reports: a summary table for one run, comparison tables over recordings x systems."""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

from tartanvo_ros.evaluation.evaluate import Metrics

MIN_COVERAGE = 0.5
"""A run whose associated poses span less than this fraction of the reference is a failure."""

MIN_POSES = 50
"""A run with fewer associated poses than this is a failure."""

MIN_TRACKING_RATE = 0.5
"""A run with a finite pose for fewer than this fraction of its input frames is 'lost'."""


@dataclass(frozen=True)
class MetricSpec:
    """How a metric is labelled and printed; ``better`` (``lower``, ``higher`` or None) picks the bold value."""

    label: str
    unit: str
    digits: int
    better: Literal["lower", "higher"] | None = "lower"


METRIC_SPECS: dict[str, MetricSpec] = {
    "ate_sim3_rmse_m": MetricSpec("ATE RMSE, Sim(3) aligned", "m", 3),
    "ate_oracle_rmse_m": MetricSpec("ATE RMSE, oracle step scale + Sim(3)", "m", 3),
    "ate_se3_rmse_m": MetricSpec("ATE RMSE, SE(3) aligned", "m", 3),
    "ate_sim3_mean_m": MetricSpec("ATE mean, Sim(3)", "m", 3),
    "ate_sim3_median_m": MetricSpec("ATE median, Sim(3)", "m", 3),
    "ate_sim3_max_m": MetricSpec("ATE max, Sim(3)", "m", 3),
    "ate_sim3_std_m": MetricSpec("ATE std, Sim(3)", "m", 3),
    "rpe_trans_rmse_m": MetricSpec("RPE translation RMSE, 1 frame", "m", 4),
    "rpe_rot_rmse_deg": MetricSpec("RPE rotation RMSE, 1 frame", "deg", 3),
    "rpe_per_m_trans_rmse_m": MetricSpec("RPE translation RMSE, per metre", "m", 3),
    "rpe_per_m_rot_rmse_deg": MetricSpec("RPE rotation RMSE, per metre", "deg", 2),
    "t_rel_pct": MetricSpec("KITTI t_rel", "%", 2),
    "r_rel_deg_per_100m": MetricSpec("KITTI r_rel", "deg/100 m", 2),
    "sim3_scale": MetricSpec("Sim(3) scale", "", 3, better=None),
    "tracking_rate": MetricSpec("tracking rate", "", 3, better="higher"),
    "coverage": MetricSpec("coverage of the reference span", "", 3, better="higher"),
    "path_length_m": MetricSpec("path length (reference)", "m", 2, better=None),
    "duration_s": MetricSpec("duration", "s", 1, better=None),
    "frames_total": MetricSpec("frames in", "", 0, better=None),
    "frames_tracked": MetricSpec("frames tracked", "", 0, better=None),
    "frames_associated": MetricSpec("poses associated", "", 0, better=None),
}

SUMMARY_KEYS: tuple[str, ...] = (
    "ate_sim3_rmse_m", "ate_oracle_rmse_m", "ate_se3_rmse_m", "sim3_scale", "rpe_trans_rmse_m",
    "rpe_rot_rmse_deg", "rpe_per_m_trans_rmse_m", "rpe_per_m_rot_rmse_deg", "t_rel_pct",
    "r_rel_deg_per_100m", "path_length_m", "duration_s", "frames_total", "frames_tracked",
    "frames_associated", "tracking_rate", "coverage",
)

COMPARISON_KEYS: tuple[str, ...] = ("ate_sim3_rmse_m", "ate_oracle_rmse_m", "rpe_trans_rmse_m", "rpe_rot_rmse_deg")

Result = Mapping[str, float | int | None] | str
"""A metrics dict, or a failure reason (e.g. ``"lost"``, an evaluation error message).

A metrics dict without ``frames_associated`` is an unscored run (no ground truth: counts and runtime only).
"""

UNSCORED = "n/a (not scored)"
"""The comparison cell of an unscored run."""


def is_scored(result: Result) -> bool:
    """True for the metrics of a scored run (False for a failure reason or an unscored run's counts)."""
    return not isinstance(result, str) and "frames_associated" in result


def format_value(key: str, value: float | int | None) -> str:
    """A metric value with the digits of its spec; ``n/a`` for None (e.g. KITTI on a short path)."""
    if value is None:
        return "n/a"
    spec = METRIC_SPECS.get(key)
    return f"{value:.{spec.digits}f}" if spec else f"{value:.6g}"


def _label(key: str) -> str:
    """Metric label with unit, or the raw key."""
    spec = METRIC_SPECS.get(key)
    if spec is None:
        return key
    return f"{spec.label} ({spec.unit})" if spec.unit else spec.label


def summary_markdown(metrics: Metrics, title: str, keys: Sequence[str] = SUMMARY_KEYS) -> str:
    """Markdown for one run: a heading and a two-column ``metric | value`` table (keys missing are skipped)."""
    lines = [f"## {title}", "", "| metric | value |", "| --- | ---: |"]
    lines += [f"| {_label(k)} | {format_value(k, metrics[k])} |" for k in keys if k in metrics]
    return "\n".join(lines) + "\n"


def failure_reason(
    result: Result,
    *,
    min_coverage: float = MIN_COVERAGE,
    min_poses: int = MIN_POSES,
    min_tracking_rate: float = MIN_TRACKING_RATE,
) -> str | None:
    """Why a run counts as failed (``too few poses ...``, ``lost ...``, or the given reason), None if it did not
    (also None for an unscored run: it has no metrics to fail on)."""
    if isinstance(result, str):
        return result
    if not is_scored(result):
        return None
    associated = int(result["frames_associated"] or 0)
    if associated < min_poses:
        return f"too few poses: {associated} < {min_poses}"
    coverage = float(result["coverage"] or 0.0)
    if coverage < min_coverage:
        return f"too few poses: covers {coverage:.0%} of the recording"
    rate = float(result["tracking_rate"] or 0.0)
    if rate < min_tracking_rate:
        return f"lost: tracked {rate:.0%} of frames"
    return None


def _systems(results: Mapping[str, Mapping[str, Result]]) -> list[str]:
    """System names over all recordings, in name order."""
    return sorted({s for per_system in results.values() for s in per_system})


def comparison_markdown(
    results: Mapping[str, Mapping[str, Result]],
    keys: Sequence[str] = COMPARISON_KEYS,
    *,
    min_coverage: float = MIN_COVERAGE,
    min_poses: int = MIN_POSES,
    min_tracking_rate: float = MIN_TRACKING_RATE,
) -> str:
    """Comparison tables, ``results[recording][system]``: one table per metric, systems as rows (in name order),
    recordings as columns (in the order given).

    The best value of each column (as printed; lowest error, highest rate) is **bold**; a failed run is ``x (reason)``, see
    :func:`failure_reason`; a system missing for a recording is ``x (no result)``; an unscored run (no ground
    truth) is ``n/a (not scored)``.
    """
    recordings = list(results)
    systems = _systems(results)
    blocks = []
    for key in keys:
        spec = METRIC_SPECS.get(key, MetricSpec(key, "", 4))
        cells: dict[tuple[str, str], str] = {}
        for rec in recordings:
            printed: dict[str, str] = {}
            for system in systems:
                result = results[rec].get(system, "no result")
                reason = failure_reason(
                    result, min_coverage=min_coverage, min_poses=min_poses, min_tracking_rate=min_tracking_rate
                )
                if reason is not None:
                    cells[(system, rec)] = f"x ({reason})"
                elif not is_scored(result):
                    cells[(system, rec)] = UNSCORED
                elif isinstance(result, Mapping):
                    cells[(system, rec)] = format_value(key, result.get(key))
                    if result.get(key) is not None:
                        printed[system] = cells[(system, rec)]
            if printed and spec.better is not None:
                pick = min if spec.better == "lower" else max
                best = pick(float(v) for v in printed.values())
                for system, text in printed.items():
                    if float(text) == best:
                        cells[(system, rec)] = f"**{text}**"
        lines = [f"### {_label(key)}", "", "| system | " + " | ".join(recordings) + " |"]
        lines.append("| --- |" + " ---: |" * len(recordings))
        lines += ["| " + " | ".join([s] + [cells[(s, r)] for r in recordings]) + " |" for s in systems]
        blocks.append("\n".join(lines) + "\n")
    return "\n".join(blocks)
