"""Figures: reliability diagrams (10 equal-mass bins) and the sweep's Pareto plot (matplotlib,
headless Agg backend)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rtnav.train_reliability.probability_metrics import ece, equal_mass_bins


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def calibration_points(p: np.ndarray, y: np.ndarray, n_bins: int = 10) -> np.ndarray:
    """[n_bins, 2] (mean predicted, observed frequency) of each equal-mass bin."""
    p, y = np.asarray(p, np.float64), np.asarray(y, np.float64)
    return np.asarray([(p[i].mean(), y[i].mean()) for i in equal_mass_bins(p, n_bins) if len(i)])


def reliability_diagram(
    path: str | Path, curves: dict[str, tuple[np.ndarray, np.ndarray]], title: str, n_bins: int = 10
) -> Path:
    """One PNG: each model's calibration points (label -> (P(bad) [N], bad [N])) against the
    diagonal, with its ECE in the legend."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(4.5, 4.5), dpi=110)
    ax.plot([0, 1], [0, 1], color="0.6", lw=1, ls="--", label="perfect calibration")
    for label, (p, y) in curves.items():
        pts = calibration_points(p, y, n_bins)
        name = f"{label} (ECE {ece(p, y, n_bins):.3f})"
        ax.plot(pts[:, 0], pts[:, 1], marker="o", ms=4, label=name)
    ax.set(xlim=(0, 1), ylim=(0, 1), xlabel="predicted P(bad)", ylabel="observed bad rate")
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


def pareto_plot(
    path: str | Path,
    authorised: np.ndarray,
    wrong_rate: np.ndarray,
    front: np.ndarray,
    marks: dict[str, tuple[float, float]],
    ylabel: str = "wrong-override rate  P(bearing bad | authorised)",
) -> Path:
    """Every swept triple (grey), the Pareto front (line) and labelled marks (label -> (x, y))."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 4.5), dpi=110)
    ax.scatter(authorised, wrong_rate, s=6, color="0.75", label="threshold triples")
    order = np.argsort(authorised[front])
    fx, fy = authorised[front][order], wrong_rate[front][order]
    ax.plot(fx, fy, color="C0", marker=".", label="Pareto front")
    for i, (label, (x, y)) in enumerate(marks.items()):
        if x is not None and y is not None and np.isfinite([x, y]).all():
            ax.scatter([x], [y], s=60, marker="*", color=f"C{i + 1}", zorder=5, label=label)
    ax.set(xlabel="authorised fraction of decisions (joint gate)", ylabel=ylabel, xlim=(0, 1))
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


__all__ = ["calibration_points", "pareto_plot", "reliability_diagram"]
