"""The benchmark's bookkeeping (not its timings): passes, order, the median pass per case."""
from __future__ import annotations

import pytest

from tartanvo_ros import bench


def test_passes_alternate_the_order_of_the_cases(monkeypatch: pytest.MonkeyPatch) -> None:
    calls = []
    monkeypatch.setattr(bench, "run_isolated", lambda c, *a: calls.append(c) or {"case": c, "ms_median": 1.0})
    passes = bench.run_rounds(["a", "b", "c"], 3, 10, "cpu", 0)
    assert calls == ["a", "b", "c", "c", "b", "a", "a", "b", "c"]
    assert [[r["case"] for r in p] for p in passes] == [["a", "b", "c"], ["c", "b", "a"], ["a", "b", "c"]]


@pytest.mark.parametrize("medians, chosen", [([30.0, 10.0, 20.0], 20.0), ([40.0, 10.0], 10.0), ([5.0], 5.0)])
def test_the_table_takes_the_median_pass_with_all_pass_medians(medians: list, chosen: float) -> None:
    runs = [{"case": "x", "ms_median": m, "ms_p90": m + 1} for m in medians]
    out = bench.median_round(runs)
    assert out["ms_median"] == chosen and out["ms_p90"] == chosen + 1
    assert out["ms_median_rounds"] == medians


def test_lockstep_times_both_sides_in_turn_and_returns_a_table_row() -> None:
    """Two real processes (the published architecture, random weights): the protocol ends and every pair is timed."""
    row = bench.run_isolated("official-lockstep", 2, "cpu", 2)
    assert row["case"] == "official-lockstep" and len(row["ms"]) == len(row["plain_ms"]) == 2
    assert row["ratio"] == pytest.approx(row["plain_ms_median"] / row["ms_median"])
    # Winograd convolutions execute about a third of the architecture's direct-convolution arithmetic.
    assert row["gflop_direct_per_pair"] > 100 and 20 < row["gflop_per_pair"] < 0.5 * row["gflop_direct_per_pair"]
    assert row["peak_rss_mb"] > 0
