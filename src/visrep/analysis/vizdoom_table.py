"""The AIC study's VizDoom Table 1 from run dirs: return and survival time over the evaluation episodes.

For each experiment (runs grouped as ``visrep report`` groups them, one run per seed) the final row of
each run's ``eval.csv`` gives the mean / std / min / max of its evaluation episodes; the table pools
them over seeds exactly (every evaluation has the same number of episodes): the mean of the means, the
pooled standard deviation ``sqrt(mean(std**2 + mean**2) - grand_mean**2)``, the smallest minimum and the
largest maximum. Survival time is in agent steps (``info["survival_steps"]``, docs/methods/dqn.md).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

from visrep.analysis.curves import group_runs
from visrep.log import read_csv

COLUMNS = ("return", "survival")


def pooled(rows: list[dict[str, str]], name: str) -> dict[str, float] | None:
    """Pooled mean / std / min / max of ``name`` over runs' final eval rows; None if a row lacks it."""
    if not rows or any(f"{name}_mean" not in r or r[f"{name}_mean"] in ("", None) for r in rows):
        return None
    means = [float(r[f"{name}_mean"]) for r in rows]
    stds = [float(r[f"{name}_std"]) for r in rows]
    grand = sum(means) / len(means)
    second = sum(s * s + m * m for s, m in zip(stds, means)) / len(means)
    return {"mean": grand, "std": math.sqrt(max(second - grand * grand, 0.0)),
            "min": min(float(r[f"{name}_min"]) for r in rows), "max": max(float(r[f"{name}_max"]) for r in rows)}


def build_table(runs: list[Path]) -> list[dict]:
    """One row per experiment: seeds, final frame, and the pooled return / survival statistics."""
    table = []
    for name, members in sorted(group_runs(runs).items()):
        finals = [rows[-1] for rows in (read_csv(Path(run) / "eval.csv") for run in members) if rows]
        row = {"method": name, "seeds": len(finals), "frame": max((int(float(r["frame"])) for r in finals), default=0)}
        for column in COLUMNS:
            stats = pooled(finals, column)
            for key in ("mean", "std", "min", "max"):
                row[f"{column}_{key}"] = None if stats is None else stats[key]
        table.append(row)
    return table


def markdown(table: list[dict]) -> str:
    head = ("| method | seeds | frames | return mean | std | min | max | survival mean | std | min | max |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|\n")

    def cell(value):
        return "—" if value is None else f"{value:.1f}"

    lines = [f"| {r['method']} | {r['seeds']} | {r['frame']} | "
             + " | ".join(cell(r[f"{c}_{k}"]) for c in COLUMNS for k in ("mean", "std", "min", "max")) + " |"
             for r in table]
    return head + "\n".join(lines) + "\n"


def write_csv(table: list[dict], path: Path) -> None:
    if not table:
        return
    with Path(path).open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(table[0]))
        writer.writeheader()
        writer.writerows(table)
