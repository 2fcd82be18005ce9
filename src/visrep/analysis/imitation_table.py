"""The visual-imitation study's Table 1 from run dirs (docs/methods/imitation_analysis.md; issue 13 part 6).

``visrep report RUNS... --imitation-table``: the grid encoder x actor x task of the final evaluation's
``return_mean``, mean ± std (population, as ``analysis/curves.py``) over seeds, the expert row from the
dataset cards (``dataset.json`` of each run: the expert's return over the recorded episodes), and the
study's published numbers beside each cell (``imitation_table1.yaml``). Markdown and CSV.

Labels follow the study: the encoder is the objective that pretrained ``encoder.checkpoint`` (BYOL,
SIMCLR, VICREG from the encoder file's header; ``RL`` for an RL run's encoder; ``random`` for none), or
``End-to-End`` for ABC; the actor is ``BC``, ``Augmented-BC-Crop|Translate`` or
``NN-{Euclidean|Manhattan}-{Soft|Hard}``.
"""

from __future__ import annotations

import csv
import json
import re
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from visrep.log import read_csv

PUBLISHED = Path(__file__).with_name("imitation_table1.yaml")
EXPERT = ("Proprioceptive", "SAC")
FIELDS = ("encoder", "actor", "task", "seeds", "mean", "std", "study_mean", "study_std")


def published(path: Path = PUBLISHED) -> dict[tuple[str, str, str], tuple[float, float]]:
    """(encoder, actor, task) -> (mean, std) of the study's Table 1."""
    import yaml

    data = yaml.safe_load(Path(path).read_text())
    out = {}
    for encoder, actor, *values in data["rows"]:
        for i, task in enumerate(data["tasks"]):
            out[(encoder, actor, task)] = (float(values[2 * i]), float(values[2 * i + 1]))
    return out


def actor_label(agent: dict[str, Any]) -> str:
    """The study's actor name of an ``agent`` config section."""
    if agent.get("name") == "knn":
        metric = {"l2": "Euclidean", "l1": "Manhattan"}[agent.get("metric", "l2")]
        return f"NN-{metric}-{agent.get('weighting', 'soft').capitalize()}"
    augment = agent.get("augment", "none")
    return "BC" if augment == "none" else f"Augmented-BC-{augment.capitalize()}"


def encoder_label(encoder: dict[str, Any], agent: dict[str, Any]) -> str:
    """The study's encoder name: the pretraining objective, ``End-to-End`` (ABC), ``RL`` or ``random``."""
    if agent.get("name") == "bc" and agent.get("augment", "none") != "none":
        return "End-to-End"
    checkpoint = str(encoder.get("checkpoint") or "")
    if not checkpoint:
        return "random"
    from visrep.encoders.pretrained import read_header

    try:
        header = read_header(checkpoint)
    except (OSError, ValueError):  # moved or foreign file: the pretrain run's name still says it
        header = {}
    if header.get("trained_by") == "rl":
        return "RL"
    name = str(header.get("pretrain", {}).get("objective", {}).get("name", ""))
    if not name:
        found = re.search(r"(byol|simclr|vicreg)", checkpoint.lower())
        name = found.group(1) if found else Path(checkpoint).name
    return name.upper() if name.lower() in ("byol", "simclr", "vicreg") else name


def run_entry(run_dir: Path) -> dict[str, Any]:
    """One run's cell: labels, task, final ``return_mean`` and its dataset card's expert return."""
    import yaml

    run_dir = Path(run_dir)
    cfg = yaml.safe_load((run_dir / "config.yaml").read_text()) or {}
    rows = read_csv(run_dir / "eval.csv")
    if not rows:
        raise ValueError(f"{run_dir}/eval.csv has no evaluation yet; train the run first")
    env, agent = cfg.get("env", {}), cfg.get("agent", {})
    meta = {}
    if (run_dir / "dataset.json").is_file():
        meta = json.loads((run_dir / "dataset.json").read_text()).get("meta", {})
    return {"encoder": encoder_label(cfg.get("encoder", {}), agent), "actor": actor_label(agent),
            "task": str(env.get("task") or env.get("name", "?")), "final": float(rows[-1]["return_mean"]),
            "expert_mean": meta.get("expert_return_mean"), "expert_std": meta.get("expert_return_std")}


def build_table(runs: list[Path], study: dict | None = None) -> list[dict[str, Any]]:
    """Rows (dicts of ``FIELDS``): each (encoder, actor, task) over its seeds, the study's rows first in
    its order, then the rest sorted, then the expert row of each task (its first run's dataset card)."""
    study = published() if study is None else study
    cells: dict[tuple[str, str, str], list[float]] = defaultdict(list)
    expert: dict[str, tuple[float, float]] = {}
    for run in runs:
        entry = run_entry(run)
        cells[(entry["encoder"], entry["actor"], entry["task"])].append(entry["final"])
        if entry["expert_mean"] is not None:
            expert.setdefault(entry["task"], (float(entry["expert_mean"]), float(entry["expert_std"] or 0.0)))
    order = list(dict.fromkeys((e, a) for e, a, _ in study))
    pairs = sorted({(e, a) for e, a, _ in cells}, key=lambda p: (order.index(p) if p in order else len(order), p))
    tasks = sorted({t for _, _, t in cells})
    rows = []
    for encoder, actor in pairs:
        for task in tasks:
            values = np.asarray(cells.get((encoder, actor, task), []), dtype=np.float64)
            if len(values):
                rows.append(_row(encoder, actor, task, len(values), values.mean(), values.std(), study))
    for task in tasks:
        if task in expert:
            rows.append(_row(*EXPERT, task, 0, *expert[task], study))
    return rows


def _row(encoder: str, actor: str, task: str, seeds: int, mean: float, std: float, study: dict) -> dict[str, Any]:
    study_mean, study_std = study.get((encoder, actor, task), (None, None))
    return {"encoder": encoder, "actor": actor, "task": task, "seeds": seeds, "mean": float(mean),
            "std": float(std), "study_mean": study_mean, "study_std": study_std}


def markdown(rows: list[dict[str, Any]]) -> str:
    """The grid: one line per (encoder, actor), per task ours (mean ± std, n seeds) and the study's."""
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    head = "| encoder | actor | " + " | ".join(f"{t} | {t} (study)" for t in tasks) + " |"
    lines = [head, "|---|---|" + "---|---|" * len(tasks)]
    grid: dict[tuple[str, str], dict[str, dict]] = defaultdict(dict)
    for r in rows:
        grid[(r["encoder"], r["actor"])][r["task"]] = r
    for (encoder, actor), by_task in grid.items():
        cells = []
        for task in tasks:
            r = by_task.get(task)
            ours = "—" if r is None else f"{r['mean']:.1f} ± {r['std']:.1f}" + (
                f" (n={r['seeds']})" if r["seeds"] else " (card)")
            theirs = "—" if r is None or r["study_mean"] is None else f"{r['study_mean']:.0f} ± {r['study_std']:.0f}"
            cells += [ours, theirs]
        lines.append(f"| {encoder} | {actor} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_csv(rows: list[dict[str, Any]], path: Path) -> Path:
    """Long format, one row per cell: ``FIELDS`` (seeds 0: the expert row, from the dataset card)."""
    with Path(path).open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    return Path(path)
