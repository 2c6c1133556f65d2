"""Figures for experiment results (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from nfp.io import atomic_write


def bar_chart(labels: list[str], values: dict[str, list[float | None]], path: Path,
              title: str) -> Path:
    """Grouped bars: one group per metric, one bar per variant (lower is better)."""
    metrics = list(values)
    fig, axes = plt.subplots(1, len(metrics), figsize=(2.6 * len(metrics), 3.2), squeeze=False)
    for ax, metric in zip(axes[0], metrics, strict=True):
        vals = [v if v is not None else 0.0 for v in values[metric]]
        ax.bar(range(len(labels)), vals, color=[f"C{i}" for i in range(len(labels))])
        ax.set_title(metric)
        ax.set_xticks(range(len(labels)), labels, rotation=45, ha="right", fontsize=8)
    fig.suptitle(f"{title} (RMSE, lower is better)")
    fig.tight_layout()
    return _save(fig, path)


def line_plot(xs: list[float], series: dict[str, list[float | None]], path: Path, xlabel: str,
              ylabel: str, title: str) -> Path:
    """One line per series over ``xs`` (the paper's Fig. 9 relative-RMSE curves)."""
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for name, ys in series.items():
        ax.plot(xs, [y if y is not None else float("nan") for y in ys], marker="o", label=name)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def _save(fig: plt.Figure, path: Path) -> Path:
    with atomic_write(path) as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)
    return path
