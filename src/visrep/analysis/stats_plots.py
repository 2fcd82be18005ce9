"""The PNGs of ``visrep report --stats`` (matplotlib only): aggregate intervals, IQM over frames,
performance profiles, probability of improvement."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_all(stats: dict, out: Path) -> list[Path]:
    plt = _pyplot()
    unit = "normalised score" if len(stats["normalised"]) == len(stats["tasks"]) else "return"
    written = []
    methods = sorted(stats["aggregates"])
    colour = {m: f"C{i}" for i, m in enumerate(methods)}  # one colour per method in every figure
    shown = [m for m in stats["aggregates"][methods[0]] if unit != "return" or m != "optimality_gap"]  # raw: no gap
    fig, axes = plt.subplots(1, len(shown), figsize=(3 * len(shown), 0.5 + 0.45 * max(len(methods), 2)), dpi=110,
                             sharey=True)
    for ax, metric in zip(axes, shown):
        for i, method in enumerate(methods):
            est, low, high = stats["aggregates"][method][metric]
            ax.barh(i, high - low, left=low, height=0.6, color=colour[method], alpha=0.75)
            ax.plot([est, est], [i - 0.3, i + 0.3], color="k", lw=1.5)
        ax.set_title(metric.replace("_", " "))
        ax.set_xlabel(unit)
        ax.grid(axis="x", alpha=0.3)
    axes[0].set_yticks(range(len(methods)), methods)
    written.append(_save(fig, out / "stats_aggregates.png"))

    fig, ax = plt.subplots(figsize=(6, 4), dpi=110)
    for method, curve in sorted(stats["efficiency"].items()):
        ax.plot(curve["frames"], curve["iqm"], color=colour.get(method), label=method)
        ax.fill_between(curve["frames"], curve["low"], curve["high"], color=colour.get(method), alpha=0.2)
    ax.set(xlabel="environment frames", ylabel=f"IQM {unit} (95% CI)", title="sample efficiency")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    written.append(_save(fig, out / "stats_efficiency.png"))

    fig, ax = plt.subplots(figsize=(6, 4), dpi=110)
    for method, profile in sorted(stats["profiles"].items()):
        ax.plot(profile["taus"], profile["fraction"], color=colour[method], label=method)
        ax.fill_between(profile["taus"], profile["low"], profile["high"], color=colour[method], alpha=0.2)
    ax.set(xlabel=f"{unit} threshold τ", ylabel="fraction of runs with score > τ", title="performance profile")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    written.append(_save(fig, out / "stats_profiles.png"))

    if stats["improvement"]:
        pairs = stats["improvement"]
        fig, ax = plt.subplots(figsize=(6, 0.6 + 0.45 * len(pairs)), dpi=110)
        for i, (_, _, p, low, high) in enumerate(pairs):
            ax.barh(i, high - low, left=low, height=0.6, color="C0", alpha=0.75)
            ax.plot([p, p], [i - 0.3, i + 0.3], color="k", lw=1.5)
        ax.axvline(0.5, color="grey", ls="--", lw=1)
        ax.set_yticks(np.arange(len(pairs)), [f"P({x} > {y})" for x, y, *_ in pairs])
        ax.set(xlim=(0, 1), xlabel="probability of improvement (95% CI)")
        written.append(_save(fig, out / "stats_improvement.png"))
    return written


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path)
    _pyplot().close(fig)
    return path
