"""Learning curves over seeds: group run dirs by experiment, align on frames, mean ± std, final table."""

from __future__ import annotations

import re
from collections import defaultdict
from pathlib import Path

import numpy as np

from visrep.log import read_csv


def find_runs(paths: list[Path]) -> list[Path]:
    """Run dirs (folders holding eval.csv) under each path, sorted."""
    found: set[Path] = set()
    for path in paths:
        path = Path(path)
        if (path / "eval.csv").is_file():
            found.add(path)
        elif path.is_dir():
            found.update(p.parent for p in path.rglob("eval.csv"))
        else:
            raise FileNotFoundError(f"{path} is neither a run dir nor a folder of run dirs")
    return sorted(found)


def run_config(run_dir: Path) -> dict:
    """A run dir's config.yaml (``{}`` where it has none)."""
    import yaml

    path = Path(run_dir) / "config.yaml"
    return (yaml.safe_load(path.read_text()) if path.is_file() else None) or {}


def experiment_name(run_dir: Path, cfg: dict | None = None) -> str:
    """The run's ``run_name``, else its folder two levels up (``cfg``: its config, when already read)."""
    name = (run_config(run_dir) if cfg is None else cfg).get("run_name")
    return str(name) if name else Path(run_dir).parent.parent.name


def seed_label(run_dir: Path, name: str | None = None) -> str:
    """``name/seedN`` for one run among others (``name``: its experiment, default ``experiment_name``): the
    seed from its config, since a ``visrep train`` run dir sits in ``seedN/<time>`` and a sweep's is ``seedN``."""
    cfg = run_config(run_dir)
    seed = cfg.get("seed")
    return f"{experiment_name(run_dir, cfg) if name is None else name}/" + \
        (f"seed{seed}" if seed is not None else Path(run_dir).parent.name)


# config keys that say how a run was carried out, not what it learns: runs that differ only in these (and
# their seed) are seeds of one experiment
PLUMBING = frozenset({"seed", "run_name", "runs_dir", "device", "progress", "tensorboard", "torch_threads",
                      "flush_denormal", "frames", "log_every_frames", "eval_every_frames", "checkpoint_every_frames",
                      "keep_checkpoints", "keep_replays", "checkpoint_replay", "save_video", "trajectory_every_frames"})


def _flat(data: dict, prefix: str = "") -> dict[str, str]:
    out: dict[str, str] = {}
    for key, value in data.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = repr(value)
    return out


def _seedless(value: str, seed) -> str:
    """A path value with the run's own seed written ``{seed}`` where a path names it (``.../seed3``,
    ``seed_3``, ``seed=3``, ``-s3.npz``): what is left is the same for every seed of one experiment."""
    if seed is None:
        return value
    return re.sub(rf"(?<![A-Za-z0-9])(seed[_=-]?|s){int(seed)}(?![0-9])", r"\g<1>{seed}", value)


def _settings(cfg: dict) -> dict[str, str]:
    """A run's config flattened (``agent.reward_scale`` -> its value), plumbing keys left out."""
    return {k: v for k, v in _flat(cfg).items() if k.split(".")[0] not in PLUMBING}


def _shown(key: str, value: str) -> str:
    """``key=value`` for a name; a path shortened to its last two parts (``.../pretrain-byol/seed{seed}``)."""
    value = value.strip("'")
    if "/" in value:
        parts = [p for p in value.split("/") if p]
        value = "/".join(parts[-2:]) if len(parts) > 2 else value
    return f"{key}={value}"


def _tags_only(values: set[str]) -> bool:
    """Whether paths differ only in numbers or one-letter tags (``demos-a.npz`` / ``demos-b.npz``,
    ``.../seed1/20261220-1010`` / ``.../seed2/20261221-0909``): names that can follow a seed. Paths that differ
    in a word (``pretrain-byol`` / ``pretrain-simclr``) name different inputs."""
    split = [re.split(r"[/_.=\-]+", v.strip("'")) for v in values]
    if len({len(parts) for parts in split}) > 1:
        return False
    for tokens in zip(*split):
        if len(set(tokens)) > 1 and not all(t.isdigit() or len(t) <= 1 for t in tokens):
            return False
    return True


def _path_setting(key: str, members: list[Path], settings: dict, configs: dict) -> None:
    """Rewrite one path setting (``init_from``, ``imitate.dataset``, ``encoder.checkpoint``) of an experiment's
    runs, in place, to the form that tells experiments apart and not seeds. A path names where a seed's inputs
    lie: one file for every seed (a dataset recorded by seed 1), or one per seed (``init_from=.../seed3``),
    or one per encoder being compared. Of the raw paths and the paths with each run's seed written
    ``{seed}`` (``_seedless``), the form with fewer distinct values is kept: a shared file stays one value,
    per-seed files collapse to one, two encoders stay two. A path that is still one value per seed names
    each seed's input in a form the seed rule does not know (``demos-a.npz``): not a setting apart, so long
    as the paths differ only in numbers or one-letter tags (``_tags_only``); one seed each of two encoders
    (``pretrain-byol/seed1``, ``pretrain-simclr/seed2``) stays two experiments."""
    raw = {run: settings[run][key] for run in members}
    seedless = {run: _seedless(raw[run], configs[run].get("seed")) for run in members}
    chosen = min((raw, seedless), key=lambda form: len(set(form.values())))
    seeds_of: dict[str, set] = defaultdict(set)
    for run in members:
        seeds_of[chosen[run]].add(configs[run].get("seed"))
    seeds = set.union(*seeds_of.values())
    if len(seeds_of) > 1 and len(seeds_of) == len(seeds) and all(len(s) == 1 for s in seeds_of.values()) \
            and _tags_only(set(seeds_of)):
        chosen = dict.fromkeys(members, "(per seed)")  # the value follows the seed: each seed's own input
    for run in members:
        settings[run][key] = chosen[run]


def experiment_names(runs: list[Path]) -> dict[Path, str]:
    """Each run's experiment: its ``experiment_name``; where runs of one name were trained with different
    settings (two sweeps of one preset, one with ``agent.reward_scale=0.01``), the name gains the settings
    that tell them apart, ``name [agent.reward_scale=0.01]``, so curves and statistics never pool them."""
    configs = {run: run_config(run) for run in runs}  # each config.yaml read once
    by_name: dict[str, list[Path]] = defaultdict(list)
    for run in runs:
        by_name[experiment_name(run, configs[run])].append(run)
    names: dict[Path, str] = {}
    for name, members in by_name.items():
        settings = {run: _settings(configs[run]) for run in members}
        # keys every run has: a key only newer runs carry is a newer code's default, not another setting
        keys = sorted(set.intersection(*(set(s) for s in settings.values())))
        for key in keys:
            if any("/" in s[key] for s in settings.values()):
                _path_setting(key, members, settings, configs)
        varying = [k for k in keys if len({s[k] for s in settings.values()}) > 1]
        for run in members:
            if not varying:
                names[run] = name
                continue
            shown = [_shown(k, settings[run][k]) for k in varying[:3]]
            names[run] = f"{name} [{', '.join(shown)}{', ...' if len(varying) > 3 else ''}]"
    return names


def group_runs(runs: list[Path]) -> dict[str, list[Path]]:
    groups: dict[str, list[Path]] = defaultdict(list)
    for run, name in experiment_names(runs).items():
        groups[name].append(run)
    return dict(groups)


def eval_curve(run_dir: Path, metric: str = "return_mean") -> tuple[np.ndarray, np.ndarray]:
    rows = read_csv(run_dir / "eval.csv")
    frames = np.array([float(r["frame"]) for r in rows])
    values = np.array([float(r[metric]) for r in rows])
    return frames, values


def aggregate(runs: list[Path], metric: str = "return_mean") -> dict:
    """Mean and std over seeds on the frames every run has evaluated (the common prefix)."""
    curves = [eval_curve(r, metric) for r in runs]
    length = min(len(f) for f, _ in curves)
    frames = curves[0][0][:length]
    values = np.stack([v[:length] for _, v in curves])
    finals = np.array([v[-1] for _, v in curves])
    return {"frames": frames, "mean": values.mean(0), "std": values.std(0), "seeds": len(runs),
            "final_mean": float(finals.mean()), "final_std": float(finals.std()),
            "final_frames": [int(f[-1]) for f, _ in curves]}


def plot(groups: dict[str, dict], out: Path, title: str = "") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4), dpi=120)
    for name, agg in groups.items():
        ax.plot(agg["frames"], agg["mean"], label=f"{name} (n={agg['seeds']})")
        ax.fill_between(agg["frames"], agg["mean"] - agg["std"], agg["mean"] + agg["std"], alpha=0.2)
    ax.set_xlabel("environment frames")
    ax.set_ylabel("eval return (mean ± std over seeds)")
    if title:
        ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)


def run_task(run_dir: Path) -> str:
    """The env task of a run dir (``walker_walk``; the env's name for one-task envs)."""
    import yaml

    from visrep.analysis.results import task_name

    return task_name(yaml.safe_load((Path(run_dir) / "config.yaml").read_text()) or {})


def plot_grid(groups: dict[str, dict], tasks: dict[str, str], out: Path, title: str = "") -> None:
    """One axes per task, each with the curves (mean ± std over seeds) of the experiments on that task:
    the task-adaptation report's multi-panel figures. ``tasks``: experiment -> task."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    order = list(dict.fromkeys(tasks[name] for name in groups))
    cols = min(3, len(order))
    rows = -(-len(order) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.5 * cols, 3.4 * rows), dpi=120, squeeze=False)
    for ax, task in zip(axes.flat, order):
        for name, agg in groups.items():
            if tasks[name] != task:
                continue
            ax.plot(agg["frames"], agg["mean"], label=f"{name} (n={agg['seeds']})")
            ax.fill_between(agg["frames"], agg["mean"] - agg["std"], agg["mean"] + agg["std"], alpha=0.2)
        ax.set_title(task)
        ax.set_xlabel("environment frames")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    for ax in list(axes.flat)[len(order):]:
        ax.axis("off")
    axes[0][0].set_ylabel("eval return (mean ± std)")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)


def markdown_table(groups: dict[str, dict]) -> str:
    lines = ["| experiment | seeds | final frames | final return (mean ± std) |", "|---|---|---|---|"]
    for name, agg in groups.items():
        frames = sorted(set(agg["final_frames"]))
        lines.append(f"| {name} | {agg['seeds']} | {', '.join(map(str, frames))} | "
                     f"{agg['final_mean']:.1f} ± {agg['final_std']:.1f} |")
    return "\n".join(lines) + "\n"
