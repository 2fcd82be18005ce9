"""The visual-imitation study's analyses as PNG figures (docs/methods/imitation_analysis.md; study Figs. 9-11).

Pure functions on arrays: the distances and weights are computed by ``adjacent_distances``,
``nearest_expert`` and ``topk_softmin_mass``; each ``plot_*`` takes arrays and writes one PNG.
``visrep analyze`` (commands/analyze.py) gathers the arrays from a run dir. t-SNE is scikit-learn's
(``pip install 'visrep[analysis]'``), imported only when asked for.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from visrep.imitation.knn import pairwise_distances, softmin_weights

TSNE_HINT = "t-SNE needs scikit-learn: pip install 'visrep[analysis]'"
QUERY_CHUNK = 64  # query rows per distance block against the whole dataset


def pixel_rows(obs: np.ndarray) -> np.ndarray:
    """uint8 (T, C, H, W) observations -> float32 (T, C*H*W) in [0, 1] (the pixel space of Figs. 10-11)."""
    assert obs.dtype == np.uint8, obs.dtype
    return obs.reshape(len(obs), -1).astype(np.float32) / 255.0


def adjacent_distances(z: np.ndarray, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Euclidean distance between consecutive steps of one episode (Fig. 10 left).

    z: (T, D) features; obs: uint8 (T, C, H, W) the observations they came from.
    Returns (T-1,) representation distances and (T-1,) pixel distances, entry t between steps t and t+1."""
    pixels = pixel_rows(obs)
    return np.linalg.norm(np.diff(z, axis=0), axis=1), np.linalg.norm(np.diff(pixels, axis=0), axis=1)


def nearest_expert(z: np.ndarray, expert_z: np.ndarray, obs: np.ndarray, expert_obs) -> dict[str, np.ndarray]:
    """Each step's nearest expert neighbour in representation space (L2, Fig. 11 left).

    z: (T, D) an evaluation episode's features; expert_z: (N, D) the dataset's; obs: uint8 (T, C, H, W);
    expert_obs: a callable ``rows -> uint8 (len(rows), C, H, W)`` (the dataset's stacks, built on demand).
    Returns ``index`` (T,), ``repr`` (T,) the representation distance to it and ``pixel`` (T,) the pixel
    distance to the same neighbour (is the representation's nearest also near in pixels?)."""
    query, keys = torch.as_tensor(z), torch.as_tensor(expert_z)
    index, dist = [], []
    for start in range(0, len(query), QUERY_CHUNK):
        d = pairwise_distances(query[start:start + QUERY_CHUNK], keys, "l2")
        value, idx = d.min(dim=1)  # first minimum: the lower dataset index among ties
        index.append(idx.numpy())
        dist.append(value.numpy())
    index = np.concatenate(index)
    pixel = np.linalg.norm(pixel_rows(obs) - pixel_rows(expert_obs(index)), axis=1)
    return {"index": index, "repr": np.concatenate(dist), "pixel": pixel}


def topk_softmin_mass(z: np.ndarray, expert_z: np.ndarray, ks: tuple[int, ...] = (1, 5, 10),
                      temperature: float = 1.0) -> dict[int, np.ndarray]:
    """The weight of the k largest softmin components over the *whole* dataset (Fig. 11 right).

    Weights are ``softmax(-|z - z_i|_2 / temperature)`` over all N expert embeddings (they sum to 1 per
    step, as the study's caption says); entry k is the sum of the k largest, (T,) per k. A dataset whose
    states are spread uniformly gives small top-k mass: no few demonstrations decide the action."""
    query, keys = torch.as_tensor(z), torch.as_tensor(expert_z)
    top = max(ks)
    out: list[np.ndarray] = []
    for start in range(0, len(query), QUERY_CHUNK):
        w = softmin_weights(pairwise_distances(query[start:start + QUERY_CHUNK], keys, "l2").double(), temperature)
        largest = w.topk(min(top, w.shape[1]), dim=1).values  # descending
        out.append(largest.cumsum(1).numpy())
    mass = np.concatenate(out)
    return {k: mass[:, min(k, mass.shape[1]) - 1] for k in ks}


def tsne(points: np.ndarray, seed: int = 0, perplexity: float = 30.0) -> np.ndarray:
    """(M, D) -> (M, 2) t-SNE (scikit-learn, PCA init); the perplexity is capped below M for small sets."""
    try:
        from sklearn.manifold import TSNE
    except ImportError as err:
        raise ImportError(f"{TSNE_HINT} ({err})") from err
    perplexity = float(min(perplexity, max(1.0, (len(points) - 1) / 3)))
    return TSNE(n_components=2, perplexity=perplexity, init="pca", random_state=seed).fit_transform(
        np.asarray(points, np.float32))


def _figure(ncols: int = 1):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, ncols, figsize=(5 * ncols, 3.6), dpi=120)
    return plt, fig, axes


def _save(plt, fig, out: Path, title: str) -> Path:
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return Path(out)


def _twin(ax, x, red: np.ndarray, blue: np.ndarray, red_label: str, blue_label: str) -> None:
    """Representation (red, left axis) and pixel (blue, right axis) distances: their scales differ."""
    ax.plot(x, red, color="tab:red", lw=1)
    ax.set_ylabel(red_label, color="tab:red")
    right = ax.twinx()
    right.plot(x, blue, color="tab:blue", lw=1)
    right.set_ylabel(blue_label, color="tab:blue")
    ax.set_xlabel("step")
    ax.grid(alpha=0.3)


def plot_adjacent_distances(repr_dist: np.ndarray, pixel_dist: np.ndarray, out: Path, title: str = "") -> Path:
    """Fig. 10 left: representation (red) and pixel (blue) distance between adjacent steps."""
    plt, fig, ax = _figure()
    _twin(ax, np.arange(1, len(repr_dist) + 1), repr_dist, pixel_dist, "representation distance", "pixel distance")
    return _save(plt, fig, out, title or "adjacent-step distance")


def plot_tsne(agent_2d: np.ndarray, expert_2d: np.ndarray, expert_episode: np.ndarray, out: Path,
              title: str = "") -> Path:
    """Fig. 10 right: the agent's trajectory (red line) and expert trajectories (blue, one marker per episode).

    agent_2d: (T, 2); expert_2d: (M, 2); expert_episode: (M,) episode id of each expert point."""
    plt, fig, ax = _figure()
    markers = "o^sDvP*X<>"
    for i, episode in enumerate(np.unique(expert_episode)):
        pts = expert_2d[expert_episode == episode]
        ax.scatter(pts[:, 0], pts[:, 1], s=8, color="tab:blue", marker=markers[i % len(markers)], alpha=0.6,
                   label="expert" if i == 0 else None)
    ax.plot(agent_2d[:, 0], agent_2d[:, 1], color="tab:red", lw=1, marker=".", ms=3, label="agent")
    ax.legend(fontsize=8)
    ax.set_xticks([])
    ax.set_yticks([])
    return _save(plt, fig, out, title or "t-SNE of representations")


def plot_nearest(nearest: dict[str, np.ndarray], mass: dict[int, np.ndarray], out: Path, title: str = "") -> Path:
    """Fig. 11: nearest-expert distance (representation red, pixel blue) and top-k softmin mass."""
    plt, fig, (left, right) = _figure(2)
    steps = np.arange(len(nearest["repr"]))
    _twin(left, steps, nearest["repr"], nearest["pixel"], "representation distance", "pixel distance")
    left.set_title("distance to the nearest expert step", fontsize=9)
    for k, color in zip(sorted(mass), ("tab:red", "tab:orange", "gold", "tab:green", "tab:purple")):
        right.plot(steps, mass[k], color=color, lw=1, label=f"top-{k}")
    right.set_xlabel("step")
    right.set_ylabel("softmin weight (dataset sums to 1)")
    right.set_ylim(0, 1.02)
    right.grid(alpha=0.3)
    right.legend(fontsize=8)
    return _save(plt, fig, out, title or "nearest expert neighbour")


def plot_bc_loss(curves: dict[str, tuple[np.ndarray, np.ndarray]], out: Path, title: str = "") -> Path:
    """Fig. 9: BC loss against gradient step, one line per run (name -> (steps, loss)), log scale."""
    plt, fig, ax = _figure()
    for name, (steps, loss) in curves.items():
        ax.plot(steps, loss, lw=1, label=name)
    ax.set_yscale("log")
    ax.set_xlabel("gradient step")
    ax.set_ylabel("BC loss (MSE)")
    ax.grid(alpha=0.3)
    if curves:
        ax.legend(fontsize=8)
    return _save(plt, fig, out, title or "behaviour cloning loss")


def read_bc_loss(run_dir: Path) -> tuple[np.ndarray, np.ndarray] | None:
    """(steps, bc/loss) from a run's train.csv; None for a run that logged none (kNN trains nothing)."""
    from visrep.log import read_csv

    path = Path(run_dir) / "train.csv"
    rows = [r for r in read_csv(path) if r.get("bc/loss") not in (None, "")] if path.is_file() else []
    if not rows:
        return None
    return np.array([float(r["step"]) for r in rows]), np.array([float(r["bc/loss"]) for r in rows])
