"""Parameter trajectories of the last conv layer: the AIC study's Fig. 10 (docs/methods/aic_objectives.md).

Recording (``trajectory_every_frames``, driven by ``train.session.Session``): the flattened float32
weight of the encoder's last ``nn.Conv2d`` (``oscillation.last_conv_weight``; for AIC the online
encoder f^o, ``agent.parts()["encoder"]``) goes to ``RUN_DIR/trajectory/frame_<frame:010d>.npy``, each
file written whole or not at all; ``meta.json`` beside them names the layer and its shape.

Figure (``visrep report RUNS... --trajectory``): every run's snapshots embedded jointly by one
t-SNE per weight shape (runs of one shape are comparable; Conv-4 and ResNet-18 cannot share a space),
one panel per shape. Two numbers per run are computed in weight space, not in the embedding:
the path length sum_k ||w_{k+1} - w_k|| and its ratio to the displacement ||w_last - w_first||
(1 for a straight path, large for a wandering one: the weight-space analogue of the oscillation
indicator, which does the same with gradients).
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from torch import nn

from visrep.errors import ConfigError
from visrep.oscillation import last_conv_weight

FOLDER = "trajectory"
META = "meta.json"
PATTERN = re.compile(r"frame_(\d{10})\.npy")
MISSING_HINT = "record one with trajectory_every_frames=<frames> (e.g. 10000) in the run's config"


def recorded_encoder(agent) -> nn.Module | None:
    """The encoder whose trajectory is recorded: ``parts()["encoder"]``, for AIC the online encoder f^o
    (the one the study plots; the momentum adaptor encoder f^m only follows it by EMA)."""
    return agent.parts().get("encoder") if hasattr(agent, "parts") else None


def conv_weight(agent) -> nn.Parameter | None:
    """The last conv layer's weight of the agent's (online) encoder, or None when it has none."""
    encoder = recorded_encoder(agent)
    if encoder is None or not any(isinstance(m, nn.Conv2d) for m in encoder.modules()):
        return None
    return last_conv_weight(encoder)


def snapshot_path(run_dir: Path, frame: int) -> Path:
    return Path(run_dir) / FOLDER / f"frame_{int(frame):010d}.npy"


def write_meta(run_dir: Path, agent) -> None:
    """``trajectory/meta.json``: which layer is recorded and its shape (the figure groups runs by it)."""
    from visrep.rundir import write_json

    weight, encoder = conv_weight(agent), recorded_encoder(agent)
    name = next(n for n, p in encoder.named_parameters() if p is weight)
    folder = Path(run_dir) / FOLDER
    folder.mkdir(parents=True, exist_ok=True)
    write_json(folder / META, {"layer": name, "shape": list(weight.shape), "encoder": type(encoder).__name__})


def save_snapshot(run_dir: Path, frame: int, weight: nn.Parameter) -> Path:
    """Write ``weight`` flattened to float32 as frame ``frame``'s snapshot (tmp + rename: whole or absent)."""
    path = snapshot_path(run_dir, frame)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:  # a file object: np.save would add ".npy" to a tmp name
        np.save(f, weight.detach().reshape(-1).float().cpu().numpy(), allow_pickle=False)
    os.replace(tmp, path)
    return path


def snapshots(run_dir: Path) -> list[tuple[int, Path]]:
    """(frame, file) of every whole snapshot of a run, by frame."""
    folder = Path(run_dir) / FOLDER
    found = [(int(m.group(1)), p) for p in folder.glob("frame_*.npy") if (m := PATTERN.fullmatch(p.name))]
    return sorted(found)


def remove_after(run_dir: Path, frame: int) -> int:
    """On resume: delete snapshots above ``frame`` (they will be recorded again); returns how many."""
    later = [p for f, p in snapshots(run_dir) if f > frame]
    for path in later:
        path.unlink()
    return len(later)


def load(run_dir: Path) -> tuple[np.ndarray, np.ndarray, tuple[int, ...]]:
    """A run's trajectory: frames (K,), weights float32 (K, D) and the layer's shape (from meta.json;
    (D,) without it). Raises a one-line ConfigError naming the key when the run recorded none."""
    found = snapshots(run_dir)
    if not found:
        raise ConfigError(f"{run_dir} has no {FOLDER}/ snapshots for --trajectory; {MISSING_HINT}")
    weights = np.stack([np.load(p, allow_pickle=False) for _, p in found]).astype(np.float32, copy=False)
    meta = Path(run_dir) / FOLDER / META
    shape = tuple(json.loads(meta.read_text())["shape"]) if meta.is_file() else (weights.shape[1],)
    return np.array([f for f, _ in found], np.int64), weights, shape


def path_stats(weights: np.ndarray) -> dict[str, float | None]:
    """Weight-space path of K snapshots (K, D): ``path_length`` sum_k ||w_{k+1} - w_k||_2,
    ``displacement`` ||w_{K-1} - w_0||_2 and ``ratio`` path_length / displacement (1: a straight path;
    None when the weights never moved net: fewer than two snapshots, or a path that returns exactly)."""
    w = np.asarray(weights, np.float64)
    steps = np.linalg.norm(np.diff(w, axis=0), axis=1) if len(w) > 1 else np.zeros(0)
    path = float(steps.sum())
    displacement = float(np.linalg.norm(w[-1] - w[0])) if len(w) > 1 else 0.0
    return {"path_length": path, "displacement": displacement,
            "ratio": path / displacement if displacement > 0.0 else None}


def embed(weights: list[np.ndarray], seed: int = 0, tsne: Callable | None = None) -> list[np.ndarray]:
    """One joint 2-D embedding of several runs' snapshots (each (K_i, D), one D): t-SNE of all rows
    together, split back per run. Under 4 rows in all (t-SNE needs a neighbourhood) the layout is the
    cumulative weight-space path length on x, 0 on y."""
    from visrep.analysis.imitation import tsne as default_tsne

    rows = np.concatenate(weights)
    if len(rows) < 4:
        xy = [np.stack([np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(w, axis=0), axis=1))]),
                        np.zeros(len(w))], 1) for w in weights]
        return xy
    points = (tsne or default_tsne)(rows, seed=seed)
    return np.split(points, np.cumsum([len(w) for w in weights])[:-1])


def group_by_shape(runs: Sequence[dict]) -> dict[tuple[int, ...], list[dict]]:
    """Runs (dicts with ``shape``) by layer shape, in first-seen order: one embedding and panel each."""
    groups: dict[tuple[int, ...], list[dict]] = {}
    for run in runs:
        groups.setdefault(tuple(run["shape"]), []).append(run)
    return groups


def plot(groups: dict[tuple[int, ...], list[dict]], out: Path, title: str = "") -> Path:
    """One panel per shape group: each run a line in its method's colour, markers fading in with
    training progress (light early, solid late), the start a square and the end a star."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = list(dict.fromkeys(run["label"] for runs in groups.values() for run in runs))
    colours = {label: plt.get_cmap("tab10")(i % 10) for i, label in enumerate(labels)}
    fig, axes = plt.subplots(1, len(groups), figsize=(4.6 * len(groups), 4.0), dpi=120, squeeze=False)
    for ax, (shape, runs) in zip(axes[0], groups.items()):
        for run in runs:
            xy, colour = run["xy"], colours[run["label"]]
            progress = np.linspace(0.0, 1.0, len(xy))
            ax.plot(xy[:, 0], xy[:, 1], color=colour, lw=0.8, alpha=0.5)
            rgba = np.tile(np.asarray(colour, float), (len(xy), 1))
            rgba[:, 3] = 0.2 + 0.8 * progress
            ax.scatter(xy[:, 0], xy[:, 1], c=rgba, s=14, lw=0)
            ax.scatter(*xy[0], marker="s", s=40, color=colour, edgecolors="black", zorder=3)
            ax.scatter(*xy[-1], marker="*", s=110, color=colour, edgecolors="black", zorder=3)
        ax.set_title(f"last conv {'x'.join(map(str, shape))} ({len(runs)} runs)", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    handles = [plt.Line2D([], [], color=colours[label], lw=2, label=label) for label in labels]
    handles += [plt.Line2D([], [], ls="", marker="s", color="grey", label="start"),
                plt.Line2D([], [], ls="", marker="*", ms=10, color="grey", label="end")]
    axes[0][-1].legend(handles=handles, fontsize=7, loc="best")
    fig.suptitle(title or "Parameter trajectories, t-SNE (AIC study Fig. 10)", fontsize=10)
    fig.tight_layout()
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return Path(out)


def report(run_dirs: Sequence[Path], labels: Sequence[str], out: Path, title: str = "",
           seed: int = 0) -> tuple[Path, Path]:
    """``trajectory.png`` + ``trajectory.json`` in ``out`` for ``run_dirs`` (legend labels ``labels``,
    one per run): per run its snapshot count, path length, displacement and ratio; per shape group
    its runs and how it was embedded."""
    runs = []
    for run_dir, label in zip(run_dirs, labels):
        frames, weights, shape = load(run_dir)
        runs.append({"run": str(run_dir), "label": label, "shape": shape, "frames": frames, "weights": weights})
    groups = group_by_shape(runs)
    for members in groups.values():
        for run, xy in zip(members, embed([r["weights"] for r in members], seed=seed)):
            run["xy"] = xy
    out = Path(out)
    png = plot(groups, out / "trajectory.png", title)
    summary = {"embedding": {"method": "t-SNE (scikit-learn, PCA init), one per shape group", "seed": seed},
               "groups": [{"shape": list(shape), "runs": [r["run"] for r in members],
                           "points": int(sum(len(r["frames"]) for r in members))}
                          for shape, members in groups.items()],
               "runs": [{"run": r["run"], "label": r["label"], "shape": list(r["shape"]),
                         "snapshots": len(r["frames"]), "first_frame": int(r["frames"][0]),
                         "last_frame": int(r["frames"][-1]), **path_stats(r["weights"])} for r in runs]}
    from visrep.rundir import write_json

    write_json(out / "trajectory.json", summary)
    return png, out / "trajectory.json"
