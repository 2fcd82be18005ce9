"""One result schema: a row per evaluation — method, task, seed, frame, hour, return, plus extras.

visrep's runs are read from ``eval.csv`` + ``config.yaml``; a user's CSV with the same columns (another
library's published curves, say) is read by ``read_external`` and plotted beside them. docs/methods/report.md
documents the columns.
"""

from __future__ import annotations

import csv
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from visrep.errors import ConfigError

COLUMNS = ("method", "task", "seed", "frame", "hour", "return")
REQUIRED = ("method", "task", "seed", "frame", "return")
_EVAL_CORE = ("frame", "step", "return_mean")  # eval.csv columns the schema renames or drops


def method_name(cfg: dict[str, Any]) -> str:
    """``agent[-augment][+objective]/encoder[-frozen]`` from a run's config, e.g. ``sac-shift/conv``,
    ``ppo+vae/conv``, ``sac/resnet-frozen`` (``encoder.freeze``: the encoder never trained, another method
    than the one that trains it)."""
    agent = cfg.get("agent") or {}
    name = str(agent.get("name", cfg.get("paradigm", "run")))
    augment = agent.get("augment")
    if augment and augment != "none":
        name += f"-{augment}"
    objective = (cfg.get("objective") or {}).get("name")
    if objective and objective != "none":
        name += f"+{objective}"
    encoder_cfg = cfg.get("encoder") or {}
    encoder = encoder_cfg.get("name")
    if encoder and encoder_cfg.get("freeze"):
        encoder += "-frozen"
    return f"{name}/{encoder}" if encoder else name


def task_name(cfg: dict[str, Any]) -> str:
    """The env's task (``cartpole_swingup``) or, for envs with one task, the env's name (``fake``)."""
    env = cfg.get("env") or {}
    return str(env.get("task") or env.get("scenario") or env.get("name", "unknown"))


def hours_at(run_dir: Path, frames: np.ndarray) -> np.ndarray:
    """Training wall-clock hours at each frame, summed from ``train.csv``'s logged fps (evaluation time
    excluded); NaN where train.csv has no fps."""
    from visrep.log import read_csv

    path = Path(run_dir) / "train.csv"
    rows = [r for r in read_csv(path) if r.get("fps") not in (None, "")] if path.is_file() else []
    if not rows:
        return np.full(len(frames), np.nan)
    logged = np.array([float(r["frame"]) for r in rows])
    seconds = np.cumsum(np.diff(logged, prepend=0.0) / np.maximum([float(r["fps"]) for r in rows], 1e-9))
    return np.interp(frames, np.concatenate([[0.0], logged]), np.concatenate([[0.0], seconds])) / 3600


def run_rows(run_dir: Path, metric: str = "return_mean", experiment: str | None = None) -> list[dict[str, Any]]:
    """Every evaluation of one run dir in the schema; ``metric`` becomes ``return``, other eval.csv
    columns (``return_std``, ``length_mean``, a paradigm's extras) are kept under their names.
    ``experiment``: the run's experiment among others (``curves.experiment_names``); default its own name."""
    import yaml

    from visrep.analysis.curves import experiment_name
    from visrep.log import read_csv

    cfg = yaml.safe_load((Path(run_dir) / "config.yaml").read_text()) or {}
    evals = read_csv(Path(run_dir) / "eval.csv")
    frames = np.array([float(r["frame"]) for r in evals])
    hours = hours_at(run_dir, frames)
    method, task, seed = method_name(cfg), task_name(cfg), int(cfg.get("seed", 0))
    if experiment is None:  # the curves' grouping: run_name, else the run's folder
        experiment = experiment_name(Path(run_dir))
    expert = expert_return(Path(run_dir))  # imitation runs: their own expert's return normalises them
    rows = []
    for row, hour in zip(evals, hours):
        extras = {k: _number(v) for k, v in row.items() if k not in _EVAL_CORE and k != metric}
        rows.append({"method": method, "task": task, "seed": seed, "frame": int(float(row["frame"])),
                     "hour": float(hour), "return": float(row[metric]), **extras, "source": str(run_dir),
                     "experiment": experiment, **({"expert_return": expert} if expert is not None else {})})
    return rows


def expert_return(run_dir: Path) -> float | None:
    """The mean return of the demonstrations an imitation run learned from (its ``dataset.json``, written
    from the dataset's card), or None for other runs."""
    import json

    path = Path(run_dir) / "dataset.json"
    if not path.is_file():
        return None
    value = (json.loads(path.read_text()).get("meta") or {}).get("expert_return_mean")
    return float(value) if isinstance(value, (int, float)) else None


def read_runs(runs: list[Path], metric: str = "return_mean") -> list[dict[str, Any]]:
    """Every run's rows (``run_rows``), with methods that would merge distinct experiments told apart."""
    from visrep.analysis.curves import experiment_names

    names = experiment_names(runs)
    return disambiguate([row for run in runs for row in run_rows(run, metric, names[run])])


def disambiguate(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Where runs of one ``method`` and task come from different experiments (a sweep's grid points: kNN
    with L1 and with L2, BC on three encoders all read ``bc/resnet``), the method becomes ``method ·
    <experiment>`` with the experiments' common prefix cut, so statistics never pool (or drop) them.
    Rows without an ``experiment`` (external CSVs) keep their method."""
    from collections import defaultdict

    experiments: dict[tuple[str, str], set[str]] = defaultdict(set)
    for row in rows:
        if row.get("experiment"):
            experiments[(row["method"], row["task"])].add(row["experiment"])
    cut = {key: _token_prefix(names) for key, names in experiments.items() if len(names) > 1}
    for row in rows:
        key = (row["method"], row["task"])
        if key in cut:
            row["method"] = f"{row['method']} · {row['experiment'][cut[key]:] or row['experiment']}"
    return rows


def add_external(rows: list[dict[str, Any]], path: Path) -> list[dict[str, Any]]:
    """``rows`` and the external CSV's rows. An external method that shares a task with a method already
    among ``rows`` (visrep's ``sac/resnet`` beside a recorded ``sac/resnet``) becomes ``method (<file
    stem>)``, as its curves are named, so the statistics never pool the two, nor drop one's seeds."""
    external = read_external(path)
    taken = {(r["method"], r["task"]) for r in rows}
    clash = {r["method"] for r in external if (r["method"], r["task"]) in taken}
    for row in external:
        if row["method"] in clash:
            row["method"] = f"{row['method']} ({Path(path).stem})"
    return rows + external


def read_external(path: Path) -> list[dict[str, Any]]:
    """A user's CSV in the schema (``hour`` optional; other columns kept as extras)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"--external {path}: no such file")
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in REQUIRED if c not in (reader.fieldnames or [])]
        if missing:
            raise ConfigError(f"--external {path} lacks column(s) {', '.join(missing)}; its header needs "
                              f"{', '.join(COLUMNS)} (hour may be empty), see docs/methods/report.md")
        rows = []
        for line, row in enumerate(reader, start=2):
            try:
                rows.append({**{k: _number(v) for k, v in row.items()}, "method": row["method"], "task": row["task"],
                             "seed": int(row["seed"]), "frame": int(float(row["frame"])),
                             "return": float(row["return"]), "hour": float(row.get("hour") or "nan"),
                             "source": str(path)})
            except ValueError as err:
                raise ConfigError(f"--external {path} line {line}: {err}; seed, frame and return must be "
                                  f"numbers") from None
    return rows


def write_rows(rows: list[dict[str, Any]], path: Path) -> None:
    """The schema's CSV: the six columns first, then every extra column any row has."""
    extras = sorted({k for row in rows for k in row} - set(COLUMNS) - {"source"})
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=[*COLUMNS, *extras], extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)


def curves(rows: list[dict[str, Any]]) -> dict[str, dict]:
    """``method · task`` -> the dict ``curves.plot`` draws (mean ± std over seeds on their common frames)."""
    by_key: dict[str, dict[int, list[tuple[int, float]]]] = defaultdict(lambda: defaultdict(list))
    for row in rows:
        by_key[f"{row['method']} · {row['task']}"][row["seed"]].append((row["frame"], row["return"]))
    groups = {}
    for key, seeds in by_key.items():
        series = [sorted(points) for points in seeds.values()]
        length = min(len(s) for s in series)
        values = np.array([[v for _, v in s[:length]] for s in series])
        finals = np.array([s[-1][1] for s in series])
        groups[key] = {"frames": np.array([f for f, _ in series[0][:length]]), "mean": values.mean(0),
                       "std": values.std(0), "seeds": len(series), "final_mean": float(finals.mean()),
                       "final_std": float(finals.std()), "final_frames": [int(s[-1][0]) for s in series]}
    return groups


def _token_prefix(names: set[str]) -> int:
    """The length of the names' common prefix, cut back to its last separator (``l1`` / ``l2`` stay whole),
    or to the start of a ``[settings]`` suffix (``curves.experiment_names``), which stays whole."""
    import os

    prefix = os.path.commonprefix(sorted(names))
    if "[" in prefix:
        return prefix.index("[")
    return max((prefix.rfind(sep) + 1 for sep in "-_=/.,"), default=0)


def _number(value: Any) -> Any:
    try:
        return float(value)
    except (TypeError, ValueError):
        return value
