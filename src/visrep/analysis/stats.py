"""Statistics over seeds with rliable (Agarwal et al. 2021, "Deep RL at the Edge of the Statistical Precipice").

IQM, mean, median and optimality gap of final scores with stratified bootstrap CIs, sample-efficiency
curves (IQM over frames), performance profiles and the probability of improvement between two methods.
Scores are normalised, ``(return - random) / (expert - random)``, for tasks with a published scale in
``scales.yaml``; an imitation run's rows carry its own expert's return (``expert_return``, from the dataset
card: the visual-imitation study scores imitators against the expert they imitate), which replaces the RL
table's expert, with the scale's random return (0 where the task has none); other tasks stay in raw
returns and every output says which. Input: rows of the result
schema (``analysis/results.py``). rliable ignores ``random_state`` in its bootstrap: NumPy's global RNG is
seeded before each estimate, so a report is reproducible.
"""

from __future__ import annotations

import csv
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

METRICS = ("IQM", "mean", "median", "optimality_gap")


def _rliable():
    try:
        from rliable import library, metrics
    except ImportError as err:
        raise ImportError(f"visrep report --stats needs rliable: pip install 'visrep[stats]' ({err})") from None
    return library, metrics


def load_scales(path: Path | None = None) -> dict[str, dict[str, float]]:
    import yaml

    path = Path(path) if path else Path(__file__).with_name("scales.yaml")
    return (yaml.safe_load(path.read_text()) or {}).get("tasks", {})


def normalise(value: float, task: str, scales: dict[str, dict[str, float]], expert: float | None = None) -> float:
    """``(value - random) / (expert - random)`` where ``task`` has a scale or ``expert`` (the run's own
    expert return) is given, else ``value``."""
    scale = scales.get(task) or {}
    if expert is not None:
        random = float(scale.get("random", 0.0))
        return (value - random) / (expert - random)
    if not scale:
        return value
    return (value - scale["random"]) / (scale["expert"] - scale["random"])


def score_table(rows: list[dict[str, Any]], scales: dict, frame: int | None = None) -> dict[str, dict]:
    """method -> task -> {seed: score}: each seed's last evaluation (or its evaluation at ``frame``)."""
    table: dict[str, dict[str, dict[int, tuple[int, float]]]] = defaultdict(lambda: defaultdict(dict))
    for row in rows:
        if frame is not None and row["frame"] != frame:
            continue
        seeds = table[row["method"]][row["task"]]
        if row["seed"] not in seeds or row["frame"] >= seeds[row["seed"]][0]:
            seeds[row["seed"]] = (row["frame"], normalise(row["return"], row["task"], scales, row.get("expert_return")))
    return {m: {t: {s: v for s, (_, v) in seeds.items()} for t, seeds in tasks.items()} for m, tasks in table.items()}


def final_frames(rows: list[dict[str, Any]], tasks: list[str]) -> dict[str, list[int]]:
    """method -> the frames its runs' last evaluations on ``tasks`` stand at (sorted, distinct)."""
    last: dict[tuple, int] = {}
    for row in rows:
        if row["task"] in tasks:
            key = (row["method"], row["task"], row["seed"])
            last[key] = max(last.get(key, row["frame"]), row["frame"])
    frames: dict[str, set] = defaultdict(set)
    for (method, _, _), frame in last.items():
        frames[method].add(int(frame))
    return {m: sorted(f) for m, f in frames.items()}


def score_matrices(rows: list[dict[str, Any]], scales: dict) -> tuple[dict[str, np.ndarray], list[str]]:
    """method -> (runs, tasks) final scores over the tasks every method has; runs = the fewest seeds any
    of those tasks has for that method (rliable needs a rectangle)."""
    table = score_table(rows, scales)
    tasks = sorted(set.intersection(*(set(t) for t in table.values()))) if table else []
    if not tasks:
        raise ValueError("no task is shared by every method; pass runs of the same tasks to compare them")
    matrices = {}
    for method, by_task in table.items():
        runs = min(len(by_task[t]) for t in tasks)
        matrices[method] = np.array([[sorted(by_task[t].items())[i][1] for t in tasks] for i in range(runs)])
    return matrices, tasks


def aggregates(scores: dict[str, np.ndarray], reps: int = 2000, seed: int = 0) -> dict[str, dict[str, tuple]]:
    """method -> metric -> (estimate, ci_low, ci_high), 95% stratified bootstrap over runs per task."""
    library, metrics = _rliable()

    def all_four(s: np.ndarray) -> np.ndarray:
        return np.array([metrics.aggregate_iqm(s), metrics.aggregate_mean(s), metrics.aggregate_median(s),
                         metrics.aggregate_optimality_gap(s)])

    np.random.seed(seed)
    point, ci = library.get_interval_estimates(scores, all_four, reps=reps)
    return {m: {name: (float(point[m][i]), float(ci[m][0, i]), float(ci[m][1, i])) for i, name in enumerate(METRICS)}
            for m in scores}


def efficiency_curves(rows: list[dict[str, Any]], scales: dict, reps: int = 500, seed: int = 0) -> dict[str, dict]:
    """method -> {frames, iqm, low, high}: IQM over runs × tasks at each frame every run evaluated."""
    library, metrics = _rliable()
    curves = {}
    for method in sorted({r["method"] for r in rows}):
        mine = [r for r in rows if r["method"] == method]
        per_run = defaultdict(set)
        for r in mine:
            per_run[(r["task"], r["seed"])].add(r["frame"])
        frames = sorted(set.intersection(*per_run.values()))
        if not frames:
            continue
        by_frame = [score_table(mine, scales, frame)[method] for frame in frames]
        tasks = sorted(by_frame[0])
        runs = min(len(by_frame[0][t]) for t in tasks)
        cube = np.array([[[sorted(f[t].items())[i][1] for f in by_frame] for t in tasks] for i in range(runs)])
        np.random.seed(seed)
        point, ci = library.get_interval_estimates(
            {method: cube}, lambda s: np.array([metrics.aggregate_iqm(s[..., j]) for j in range(s.shape[-1])]),
            reps=reps)
        curves[method] = {"frames": np.array(frames), "iqm": point[method], "low": ci[method][0],
                          "high": ci[method][1]}
    return curves


def performance_profiles(scores: dict[str, np.ndarray], taus: np.ndarray | None = None, reps: int = 500,
                         seed: int = 0) -> dict[str, dict]:
    """method -> {taus, fraction, low, high}: the fraction of runs (over all tasks) scoring above tau."""
    library, _ = _rliable()
    if taus is None:
        every = np.concatenate([s.ravel() for s in scores.values()])
        margin = 0.05 * (every.max() - every.min() or 1.0)
        taus = np.linspace(every.min() - margin, every.max() + margin, 41)
    np.random.seed(seed)
    fraction, ci = library.create_performance_profile(scores, taus, reps=reps)
    return {m: {"taus": taus, "fraction": fraction[m], "low": ci[m][0], "high": ci[m][1]} for m in scores}


def improvement(scores: dict[str, np.ndarray], reps: int = 1000, seed: int = 0) -> list[tuple]:
    """(x, y, P(X > Y), ci_low, ci_high) for every ordered pair of methods (Mann-Whitney U per task, averaged)."""
    library, metrics = _rliable()
    names = sorted(scores)
    pairs = {f"{x},{y}": (scores[x], scores[y]) for x in names for y in names if x < y}
    if not pairs:
        return []
    np.random.seed(seed)
    point, ci = library.get_interval_estimates(pairs, metrics.probability_of_improvement, reps=reps)
    return [(*key.split(",", 1), float(point[key]), *map(float, np.ravel(ci[key]))) for key in pairs]


def compute(rows: list[dict[str, Any]], scales: dict | None = None, reps: int = 2000, seed: int = 0) -> dict:
    """Every statistic for ``visrep report --stats``."""
    scales = load_scales() if scales is None else scales
    scores, tasks = score_matrices(rows, scales)
    by_expert = {row["task"] for row in rows if row.get("expert_return") is not None}
    return {"tasks": tasks, "normalised": [t for t in tasks if t in scales or t in by_expert], "scores": scores,
            "final_frames": final_frames(rows, tasks),
            "aggregates": aggregates(scores, reps, seed),
            "efficiency": efficiency_curves(rows, scales, reps // 4, seed),
            "profiles": performance_profiles(scores, reps=reps // 4, seed=seed),
            "improvement": improvement(scores, reps // 2, seed)}


def markdown(stats: dict) -> str:
    kind = ("normalised score" if len(stats["normalised"]) == len(stats["tasks"]) else
            f"raw return (normalised for: {', '.join(stats['normalised']) or 'none'})")
    lines = [f"Final {kind} over tasks {', '.join(stats['tasks'])}; 95% stratified bootstrap CIs (rliable).", "",
             "| method | runs | " + " | ".join(METRICS) + " |", "|---|---|" + "---|" * len(METRICS)]
    for method, est in stats["aggregates"].items():
        cells = [f"{est[m][0]:.3g} [{est[m][1]:.3g}, {est[m][2]:.3g}]" for m in METRICS]
        if len(stats["normalised"]) < len(stats["tasks"]):  # a gap below 1 is meaningless on raw returns
            cells[-1] = "n/a (raw returns)"
        lines.append(f"| {method} | {stats['scores'][method].shape[0]} | " + " | ".join(cells) + " |")
    budgets = {m: f for m, f in stats.get("final_frames", {}).items() if m in stats["scores"] and f}
    every = [f for frames in budgets.values() for f in frames]
    # a longer run set beside a shorter one: say so (episodes ending off the grid, 40,080 / 40,250, are one budget)
    if every and max(every) > 1.1 * max(min(every), 1):
        by_budget: dict[str, list[str]] = defaultdict(list)
        for method, frames in budgets.items():
            low, high = frames[0], frames[-1]
            by_budget[f"{low:,}" if high <= 1.1 * max(low, 1) else f"{low:,}–{high:,}"].append(method)
        said = "; ".join(f"{', '.join(ms)} at {frames}" for frames, ms in by_budget.items())
        lines += ["", f"**Unequal budgets** (final frames): {said}. A score or P(X > Y) across budgets sets "
                      "a longer run beside a shorter one."]
    if stats["improvement"]:
        lines += ["", "| X | Y | P(X > Y) [95% CI] |", "|---|---|---|"]
        lines += [f"| {x} | {y} | {p:.2f} [{lo:.2f}, {hi:.2f}] |" for x, y, p, lo, hi in stats["improvement"]]
    return "\n".join(lines) + "\n"


def write(stats: dict, out: Path) -> list[Path]:
    """stats_*.csv and stats_*.png in ``out``; returns the paths written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tables = {
        "stats_aggregates.csv": (["method", "metric", "estimate", "ci_low", "ci_high"],
                                 [[m, k, *v] for m, est in stats["aggregates"].items() for k, v in est.items()]),
        "stats_efficiency.csv": (["method", "frame", "iqm", "ci_low", "ci_high"],
                                 [[m, *vals] for m, c in stats["efficiency"].items()
                                  for vals in zip(c["frames"], c["iqm"], c["low"], c["high"])]),
        "stats_profiles.csv": (["method", "tau", "fraction", "ci_low", "ci_high"],
                               [[m, *vals] for m, p in stats["profiles"].items()
                                for vals in zip(p["taus"], p["fraction"], p["low"], p["high"])]),
        "stats_improvement.csv": (["x", "y", "probability", "ci_low", "ci_high"], stats["improvement"]),
    }
    written = []
    for name, (header, body) in tables.items():
        with open(out / name, "w", newline="") as f:
            csv.writer(f).writerows([header, *body])
        written.append(out / name)
    from visrep.analysis.stats_plots import plot_all

    return written + plot_all(stats, out)
