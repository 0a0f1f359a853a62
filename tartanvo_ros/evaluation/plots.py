"""Trajectory plots (matplotlib, Agg canvas, no pyplot state), written atomically as PNG.

Positions are (N, 3) in the reference world frame, metres; estimates must already be aligned
(e.g. :attr:`Evaluation.estimate_sim3_positions`). Ground truth is drawn dashed black.
"""
from __future__ import annotations

import io
from collections.abc import Mapping

import numpy as np
import numpy.typing as npt
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from tartanvo_ros.evaluation.evaluate import Evaluation
from tartanvo_ros.evaluation.io import PathLike, atomic_write_bytes

DPI = 100


def _save_png(fig: Figure, path: PathLike) -> None:
    """Render ``fig`` with the Agg canvas and write it atomically."""
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    atomic_write_bytes(path, buf.getvalue())


def _view(ax: Axes, axes_xy: tuple[int, int], reference: np.ndarray, estimates: Mapping[str, np.ndarray]) -> None:
    """One projection (axis indices ``axes_xy`` of x, y, z) of ground truth and estimates, equal scale."""
    names = "xyz"
    i, j = axes_xy
    ax.plot(reference[:, i], reference[:, j], color="black", linestyle="--", linewidth=1.2, label="ground truth")
    for name, p in estimates.items():
        ax.plot(p[:, i], p[:, j], linewidth=1.0, label=name)
    ax.set_xlabel(f"{names[i]} (m)")
    ax.set_ylabel(f"{names[j]} (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, linewidth=0.3)


def plot_trajectory(
    path: PathLike,
    stamps_ns: npt.ArrayLike,
    reference_positions: npt.ArrayLike,
    estimate_positions: npt.ArrayLike,
    ate_errors_m: npt.ArrayLike,
    *,
    title: str,
    label: str = "estimate",
) -> None:
    """PNG with the top view (x-y), the side view (x-z) and the ATE (m) over time (s from the first stamp)."""
    ref = np.asarray(reference_positions, dtype=np.float64)
    est = np.asarray(estimate_positions, dtype=np.float64)
    err = np.asarray(ate_errors_m, dtype=np.float64)
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    if not ref.shape == est.shape == (stamps.shape[0], 3) or err.shape != stamps.shape:
        raise ValueError(
            f"shapes disagree: stamps {stamps.shape}, reference {ref.shape}, estimate {est.shape}, errors {err.shape}"
        )
    fig = Figure(figsize=(10, 7.5), layout="constrained")
    grid = fig.add_gridspec(2, 2, height_ratios=(2.0, 1.0))
    top, side, over_time = fig.add_subplot(grid[0, 0]), fig.add_subplot(grid[0, 1]), fig.add_subplot(grid[1, :])
    _view(top, (0, 1), ref, {label: est})
    top.set_title("top view (x-y)")
    _view(side, (0, 2), ref, {label: est})
    side.set_title("side view (x-z)")
    top.legend(loc="best", fontsize="small")
    t = (stamps - stamps[0]) * 1e-9
    over_time.plot(t, err, color="tab:red", linewidth=1.0)
    rmse = float(np.sqrt(np.mean(err * err)))
    over_time.axhline(rmse, color="gray", linestyle=":", label=f"RMSE {rmse:.3f} m")
    over_time.set_xlabel("time (s)")
    over_time.set_ylabel("ATE (m)")
    over_time.legend(loc="upper left", fontsize="small")
    over_time.grid(True, linewidth=0.3)
    fig.suptitle(title)
    _save_png(fig, path)


def plot_evaluation(path: PathLike, evaluation: Evaluation, *, title: str, label: str = "estimate (Sim(3))") -> None:
    """:func:`plot_trajectory` of an :class:`Evaluation`'s Sim(3)-aligned estimate."""
    plot_trajectory(
        path,
        evaluation.stamps_ns,
        evaluation.reference_positions,
        evaluation.estimate_sim3_positions,
        evaluation.ate_sim3_errors_m,
        title=title,
        label=label,
    )


def plot_overlay(
    path: PathLike, reference_positions: npt.ArrayLike, estimates: Mapping[str, npt.ArrayLike], *, title: str
) -> None:
    """PNG overlaying several aligned estimates ``{system: (N_k, 3)}`` and ground truth: top and side views."""
    ref = np.asarray(reference_positions, dtype=np.float64)
    est = {name: np.asarray(p, dtype=np.float64).reshape(-1, 3) for name, p in estimates.items()}
    if ref.ndim != 2 or ref.shape[1] != 3:
        raise ValueError(f"reference_positions must be (N, 3), got {ref.shape}")
    fig = Figure(figsize=(11, 5.5), layout="constrained")
    top, side = fig.subplots(1, 2)
    _view(top, (0, 1), ref, est)
    top.set_title("top view (x-y)")
    _view(side, (0, 2), ref, est)
    side.set_title("side view (x-z)")
    handles, labels = top.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), 4), fontsize="small")
    fig.suptitle(title)
    _save_png(fig, path)
