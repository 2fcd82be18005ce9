"""``visrep report --oscillation``: eval return beside the oscillation indicator, per experiment (AIC Fig. 1b / 8).

Where the indicator lives (``agent.oscillation_window`` = T > 0, docs/methods/aic_objectives.md):
- off-policy agents (SAC and its objectives): ``diagnostics/oscillation`` in train.csv, the mean over an
  episode's updates of the last completed block of T updates of the encoder's last conv gradient;
- AIC (alternating loop): the same column in epochs.csv, per representation epoch, for the online
  encoder f^o (the encoder the representation loss trains).

Each run's series is read from the first of those files holding a finite value. ``oscillation.png``:
left the eval-return curves (mean ± std over seeds), right the indicator over frames (mean over seeds
on the frames each series has, as a step function, with every seed's series thin). ``oscillation.json``
/ ``.md``: per experiment the seeds, T, the mean of the indicator over the run and over its last third
of frames, and the final eval return. The indicator only compares runs at the same T (for independent
gradients it grows like sqrt(T)); runs with different T are refused. A run whose encoder was frozen
(``encoder.freeze: true``: no encoder gradient, so no indicator) is passed over and named under the table.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from visrep.analysis.curves import run_config
from visrep.errors import ConfigError
from visrep.log import read_csv

COLUMN = "diagnostics/oscillation"
SOURCES = ("train.csv", "epochs.csv")


def read_series(run_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """(frames, values) of the run's finite indicator values, from train.csv or epochs.csv."""
    for name in SOURCES:
        path = Path(run_dir) / name
        if not path.is_file():
            continue
        rows = [r for r in read_csv(path) if _finite(r.get(COLUMN))]
        if rows:
            return np.array([float(r["frame"]) for r in rows]), np.array([float(r[COLUMN]) for r in rows])
    raise ConfigError(f"{run_dir} has no {COLUMN} values in train.csv or epochs.csv; train it with "
                      "agent.oscillation_window=100 (or another T > 0) to record the oscillation indicator")


def window_of(run_dir: Path) -> int:
    """The run's T (agent.oscillation_window in config.yaml; 0 when unknown)."""
    return int((run_config(run_dir).get("agent") or {}).get("oscillation_window", 0) or 0)


def encoder_frozen(run_dir: Path) -> bool:
    """Whether the run trained on a frozen encoder (``encoder.freeze`` in config.yaml): it has no encoder
    gradient, so no indicator to read."""
    return bool((run_config(run_dir).get("encoder") or {}).get("freeze", False))


def summarize(frames: np.ndarray, values: np.ndarray) -> dict[str, float]:
    """Mean over the whole series and over the rows in its last third of frames."""
    late = values[frames >= frames.min() + (frames.max() - frames.min()) * 2 / 3]
    return {"mean": float(values.mean()), "late_mean": float(late.mean()), "points": int(len(values))}


def build(runs: list[Path], names: list[str]) -> dict[str, dict]:
    """Per experiment name: seeds, T, per-run series and summaries, pooled means and the final returns."""
    from visrep.analysis.curves import eval_curve

    groups: dict[str, dict] = defaultdict(lambda: {"runs": []})
    windows = {}
    for run, name in zip(runs, names):
        frames, values = read_series(run)
        windows[str(run)] = window_of(run)
        eval_frames, returns = eval_curve(run)
        groups[name]["runs"].append({"run": str(run), "frames": frames, "values": values,
                                     "eval_frames": eval_frames, "returns": returns, **summarize(frames, values)})
    known = {w for w in windows.values() if w > 0}
    if len(known) > 1:
        raise ConfigError(f"these runs used different oscillation windows T ({sorted(known)}); the indicator "
                          "grows with T, so compare runs recorded with the same agent.oscillation_window")
    for group in groups.values():
        members = group["runs"]
        group.update(seeds=len(members), window=max(windows[m["run"]] for m in members),
                     mean=float(np.mean([m["mean"] for m in members])),
                     late_mean=float(np.mean([m["late_mean"] for m in members])),
                     final_return=float(np.mean([m["returns"][-1] for m in members])),
                     final_return_std=float(np.std([m["returns"][-1] for m in members])))
    return dict(groups)


def markdown(groups: dict[str, dict]) -> str:
    lines = ["| experiment | seeds | T | oscillation, mean over the run | last third | final eval return |",
             "|---|---|---|---|---|---|"]
    for name, g in groups.items():
        lines.append(f"| {name} | {g['seeds']} | {g['window'] or '?'} | {g['mean']:.2f} | {g['late_mean']:.2f} | "
                     f"{g['final_return']:.1f} ± {g['final_return_std']:.1f} |")
    return "\n".join(lines) + "\n"


def plot(groups: dict[str, dict], out: Path, title: str = "") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4), dpi=120)
    for i, (name, g) in enumerate(groups.items()):
        color = f"C{i % 10}"
        length = min(len(m["returns"]) for m in g["runs"])
        frames = g["runs"][0]["eval_frames"][:length]
        returns = np.stack([m["returns"][:length] for m in g["runs"]])
        left.plot(frames, returns.mean(0), color=color, label=f"{name} (n={g['seeds']})")
        left.fill_between(frames, returns.mean(0) - returns.std(0), returns.mean(0) + returns.std(0),
                          color=color, alpha=0.2)
        for m in g["runs"]:
            right.step(m["frames"], m["values"], where="post", color=color, alpha=0.35, linewidth=0.8)
        grid = np.unique(np.concatenate([m["frames"] for m in g["runs"]]))
        mean = np.mean([_step_at(m["frames"], m["values"], grid) for m in g["runs"]], axis=0)
        right.step(grid, mean, where="post", color=color, linewidth=1.8, label=name)
    left.set_xlabel("environment frames")
    left.set_ylabel("eval return (mean ± std over seeds)")
    right.set_xlabel("environment frames")
    right.set_ylabel("oscillation indicator  Σ‖g‖ / ‖Σg‖  (1 = steady)")
    right.set_yscale("log")
    for ax in (left, right):
        ax.grid(alpha=0.3)
    left.legend(fontsize=7)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)


def report(runs: list[Path], names: list[str], out: Path, title: str = "") -> tuple[Path | None, Path | None, str]:
    """Write oscillation.png / .json / .md into ``out``; returns the png, the json and the table. Runs on
    a frozen encoder are passed over (named under the table); with nothing else left, only that line is
    returned and no file is written."""
    frozen = sorted({name for run, name in zip(runs, names) if encoder_frozen(run)})
    kept = [(run, name) for run, name in zip(runs, names) if not encoder_frozen(run)]
    passed_over = f"Passed over (frozen encoder: no gradient, no indicator): {', '.join(frozen)}\n"
    if not kept:
        return None, None, "Oscillation indicator: none. " + passed_over
    groups = build([run for run, _ in kept], [name for _, name in kept])
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    plot(groups, out / "oscillation.png", title)
    table = markdown(groups)
    if frozen:
        table += "\n" + passed_over
    (out / "oscillation.md").write_text(table)
    summary = {name: {k: v for k, v in g.items() if k != "runs"}
               | {"per_run": [{k: m[k] for k in ("run", "mean", "late_mean", "points")} for m in g["runs"]]}
               for name, g in groups.items()}
    (out / "oscillation.json").write_text(json.dumps(summary, indent=2))
    return out / "oscillation.png", out / "oscillation.json", table


def _step_at(frames: np.ndarray, values: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """The step function (value held from each frame on) at ``grid``; before the first point its first value."""
    index = np.clip(np.searchsorted(frames, grid, side="right") - 1, 0, len(values) - 1)
    return values[index]


def _finite(text) -> bool:
    try:
        return math.isfinite(float(text))
    except (TypeError, ValueError):
        return False
