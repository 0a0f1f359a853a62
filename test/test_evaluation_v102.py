"""Real data: the TartanVO authors' published EuRoC V1_02 trajectory scored against the EuRoC ground truth.

Files (test/data/euroc_v102/README.md has the full provenance):
- ``v102_gt.tum``: EuRoC V1_02 body ground truth, 200 Hz, as redistributed in uzh-rpg/rpg_trajectory_evaluation.
- ``v102_tartanvo_published.tum``: castacks/tartanvo ``results/euroc_v102_tartanvo_1914.txt``, stamped at the
  V1_02 cam0 times (20 Hz).
Reference: ``evo_ape tum v102_gt.tum v102_tartanvo_published.tum -as`` gives ATE RMSE 0.366 m over 1671 poses,
Sim(3) scale 0.957.
"""
from __future__ import annotations

from pathlib import Path

import pytest
from evaluation_helpers import assert_matches_evo, evo_scores

from tartanvo_ros.evaluation.evaluate import Metrics, evaluate_metrics
from tartanvo_ros.evaluation.io import read_tum

DATA = Path(__file__).resolve().parent / "data" / "euroc_v102"
GT = DATA / "v102_gt.tum"
EST = DATA / "v102_tartanvo_published.tum"


@pytest.fixture(scope="module")
def metrics() -> Metrics:
    return evaluate_metrics(read_tum(EST), read_tum(GT))


def test_v102_reproduces_published_ate(metrics: Metrics) -> None:
    assert metrics["ate_sim3_rmse_m"] == pytest.approx(0.366, abs=0.001)
    assert metrics["sim3_scale"] == pytest.approx(0.957, abs=0.001)
    assert metrics["frames_associated"] == 1671
    assert metrics["frames_tracked"] == 1673
    # The published poses were scaled per step with the ground truth, so the oracle re-scaling changes little.
    assert metrics["ate_oracle_rmse_m"] == pytest.approx(metrics["ate_sim3_rmse_m"], abs=0.01)
    assert metrics["t_rel_pct"] is None  # the ~76 m path has no 100 m KITTI segment


def test_v102_matches_evo(metrics: Metrics) -> None:
    assert_matches_evo(metrics, evo_scores(GT, EST))
