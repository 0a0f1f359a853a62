"""Markdown summary and comparison tables."""
from __future__ import annotations

import numpy as np
from evaluation_helpers import noisy, random_walk, similarity

from tartanvo_ros.evaluation.evaluate import Metrics, evaluate_metrics
from tartanvo_ros.evaluation.report import comparison_markdown, failure_reason, summary_markdown
from tartanvo_ros.evaluation.trajectory import Trajectory


def table_rows(markdown: str, heading: str) -> list[list[str]]:
    """Cells of the table under ``### heading`` (header row first, separator row dropped)."""
    block = markdown.split(f"### {heading}\n", 1)[1].split("\n### ", 1)[0]
    rows = [line for line in block.splitlines() if line.startswith("|")]
    return [[c.strip() for c in row.strip("|").split("|")] for i, row in enumerate(rows) if i != 1]


def make_results() -> dict[str, dict[str, Metrics]]:
    """Two recordings x three systems; 'short' covers only the first 10% of recording 'b'."""
    rng = np.random.default_rng(11)
    results: dict[str, dict[str, Metrics]] = {}
    for rec, count in (("a", 300), ("b", 600)):
        ref = random_walk(rng, count)
        results[rec] = {}
        for system, sigma in (("good", 0.01), ("bad", 0.2), ("short", 0.05)):
            poses = noisy(rng, similarity(rng, ref.poses, 0.5), sigma, 0.01)
            n = count if system != "short" or rec == "a" else count // 10
            results[rec][system] = evaluate_metrics(Trajectory(ref.stamps_ns[:n], poses[:n]), ref)
    return results


def test_comparison_table_shape_bold_and_failures() -> None:
    results = make_results()
    md = comparison_markdown(results, keys=("ate_sim3_rmse_m", "rpe_rot_rmse_deg"))
    assert md.count("### ") == 2
    rows = table_rows(md, "ATE RMSE, Sim(3) aligned (m)")
    assert rows[0] == ["system", "a", "b"]
    assert [r[0] for r in rows[1:]] == ["bad", "good", "short"]  # name order
    assert all(len(r) == 3 for r in rows)
    bad, good, short = rows[1:]
    assert good[1].startswith("**") and good[2].startswith("**")  # lowest noise wins both columns
    assert not bad[1].startswith("**") and not short[1].startswith("**")
    assert float(good[1].strip("*")) == round(results["a"]["good"]["ate_sim3_rmse_m"], 3)
    assert short[2] == "x (too few poses: covers 10% of the recording)"
    assert short[1] != short[2] and not short[1].startswith("x")


def test_failure_reasons() -> None:
    ok = {"frames_associated": 500, "coverage": 0.99, "tracking_rate": 0.95}
    assert failure_reason(ok) is None
    assert failure_reason({**ok, "frames_associated": 20}) == "too few poses: 20 < 50"
    assert failure_reason({**ok, "tracking_rate": 0.3}) == "lost: tracked 30% of frames"
    assert failure_reason("lost") == "lost"
    md = comparison_markdown({"a": {"s1": ok | {"ate_sim3_rmse_m": 0.5}, "s2": "crashed"}, "b": {"s1": "lost"}},
                             keys=("ate_sim3_rmse_m",))
    rows = table_rows(md, "ATE RMSE, Sim(3) aligned (m)")
    assert rows[1] == ["s1", "**0.500**", "x (lost)"]
    assert rows[2] == ["s2", "x (crashed)", "x (no result)"]


def test_systems_are_rows_in_name_order_recordings_columns_as_given() -> None:
    """Not the order systems first appear in: a system that only the second recording has is not last."""
    ok = {"frames_associated": 500, "coverage": 0.99, "tracking_rate": 0.95, "ate_sim3_rmse_m": 0.5}
    md = comparison_markdown({"z_rec": {"zeta": ok, "mu": ok}, "a_rec": {"beta": ok}}, keys=("ate_sim3_rmse_m",))
    rows = table_rows(md, "ATE RMSE, Sim(3) aligned (m)")
    assert rows[0] == ["system", "z_rec", "a_rec"]
    assert [r[0] for r in rows[1:]] == ["beta", "mu", "zeta"]
    assert rows[1] == ["beta", "x (no result)", "**0.500**"]


def test_summary_lists_metrics_with_units() -> None:
    metrics = make_results()["a"]["good"]
    md = summary_markdown(metrics, "run a")
    assert md.startswith("## run a\n")
    assert f"| ATE RMSE, Sim(3) aligned (m) | {metrics['ate_sim3_rmse_m']:.3f} |" in md
    assert f"| KITTI t_rel (%) | {metrics['t_rel_pct']:.2f} |" in md
    assert "| KITTI t_rel (%) | n/a |" in summary_markdown({**metrics, "t_rel_pct": None}, "short path")


def test_unscored_runs_show_not_applicable() -> None:
    """A run without ground truth (counts and runtime only) is neither a failure nor a value: ``n/a (not scored)``."""
    ok = {"frames_associated": 500, "coverage": 0.99, "tracking_rate": 0.95, "ate_sim3_rmse_m": 0.5}
    unscored = {"frames_total": 12, "frames_tracked": 12, "runtime_s": 1.0}
    assert failure_reason(unscored) is None
    md = comparison_markdown({"a": {"s1": ok, "s2": unscored}, "b": {"s1": unscored}}, keys=("ate_sim3_rmse_m",))
    rows = table_rows(md, "ATE RMSE, Sim(3) aligned (m)")
    assert rows[1] == ["s1", "**0.500**", "n/a (not scored)"]
    assert rows[2] == ["s2", "n/a (not scored)", "x (no result)"]
