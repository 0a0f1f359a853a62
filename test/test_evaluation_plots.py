"""Plots are written as valid PNGs, atomically, under 300 KB."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from evaluation_helpers import noisy, random_walk, similarity

from tartanvo_ros.evaluation.evaluate import evaluate
from tartanvo_ros.evaluation.plots import plot_evaluation, plot_overlay
from tartanvo_ros.evaluation.trajectory import Trajectory

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_trajectory_and_overlay_plots(tmp_path: Path) -> None:
    rng = np.random.default_rng(4)
    ref = random_walk(rng, 200)
    runs = {
        name: evaluate(Trajectory(ref.stamps_ns, noisy(rng, similarity(rng, ref.poses, 2.0), sigma, 0.01)), ref)
        for name, sigma in (("a", 0.02), ("b", 0.1))
    }
    plot_evaluation(tmp_path / "top.png", runs["a"], title="synthetic")
    plot_overlay(tmp_path / "overlay.png", ref.positions,
                 {name: r.estimate_sim3_positions for name, r in runs.items()}, title="synthetic")
    for name in ("top.png", "overlay.png"):
        data = (tmp_path / name).read_bytes()
        assert data.startswith(PNG_MAGIC)
        assert 10_000 < len(data) < 300_000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["overlay.png", "top.png"]


def test_plot_rejects_mismatched_arrays(tmp_path: Path) -> None:
    from tartanvo_ros.evaluation.plots import plot_trajectory

    with pytest.raises(ValueError, match="shapes disagree"):
        plot_trajectory(tmp_path / "x.png", np.arange(3), np.zeros((3, 3)), np.zeros((2, 3)), np.zeros(3), title="x")
    assert not any(tmp_path.iterdir())
