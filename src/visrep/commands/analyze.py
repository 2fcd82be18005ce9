"""``visrep analyze RUN_DIR... [--out DIR]``: the visual-imitation study's figures for imitation runs
(docs/methods/imitation_analysis.md; study Figs. 9-11).

For each run: its newest checkpoint's encoder and policy, its dataset, one evaluation episode (the
first episode ``visrep eval`` plays, policy without noise), and from them ``adjacent.png`` (Fig. 10
left), ``tsne.png`` (Fig. 10 right), ``nearest.png`` (Fig. 11) and ``analysis.json`` (the figures'
summary numbers, with the run's ``probe.json`` when it has one) in ``OUT/<run name>-<seed>-<stamp>/``;
and one ``bc_loss.png`` (Fig. 9) over every run that logged a BC loss.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", nargs="+", type=Path, help="imitation run dirs (paradigm=imitation)")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default: RUN_DIR/analysis for one "
                                                                "run, ./analysis for several)")
    parser.add_argument("--expert-episodes", type=int, default=5,
                        help="expert episodes drawn beside the agent in the t-SNE (default 5)")
    parser.add_argument("--no-tsne", action="store_true", help="skip the t-SNE figure (no scikit-learn needed)")


def main(args: argparse.Namespace) -> int:
    from visrep.analysis.imitation import plot_bc_loss, read_bc_loss

    out = args.out or (args.runs[0] / "analysis" if len(args.runs) == 1 else Path("analysis"))
    losses = {}
    for run_dir in args.runs:
        folder = out if len(args.runs) == 1 else out / run_label(run_dir)
        summary = analyze_run(run_dir, folder, args.expert_episodes, tsne=not args.no_tsne)
        print(json.dumps({"run": str(run_dir), **{k: v for k, v in summary.items() if k != "probe"}}))
        curve = read_bc_loss(run_dir)
        if curve is not None:
            losses[run_label(run_dir)] = curve
    if losses:
        plot_bc_loss(losses, out / "bc_loss.png")
    print(f"wrote {out}", file=sys.stderr)
    return 0


MAX_LABEL = 150


def run_label(run_dir: Path) -> str:
    from visrep.analysis.curves import experiment_name

    run_dir = Path(run_dir).resolve()
    # a sweep trial (SWEEP/<name>/seed<N>) would repeat its name
    parts = dict.fromkeys([experiment_name(run_dir), run_dir.parent.name, run_dir.name])
    label = "-".join(parts)
    if len(label) > MAX_LABEL:  # a folder name must fit the file system (255 bytes): keep the ends, hash the rest
        import hashlib

        digest = hashlib.sha1(label.encode()).hexdigest()[:8]
        label = f"{label[:60]}~{digest}~{label[-(MAX_LABEL - 70):]}"
    return label


def analyze_run(run_dir: Path, out: Path, expert_episodes: int = 5, tsne: bool = True) -> dict:
    """Figures 10-11 of one imitation run into ``out``; returns the summary written to analysis.json."""
    from visrep import rundir
    from visrep.analysis import imitation as figures
    from visrep.config import ConfigError
    from visrep.imitation.embed import cached_embeddings, embed
    from visrep.train.imitate import load_dataset

    cfg = rundir.load_run_config(run_dir)
    if cfg.paradigm != "imitation":
        raise ConfigError(f"visrep analyze reads imitation runs; {run_dir} is paradigm={cfg.paradigm}")
    agent, env, frame_stack = load_policy(run_dir, cfg)
    obs = play_episode(agent, env, cfg.seed)
    demos = load_dataset(cfg.imitate)
    encoder = agent.encoder
    z = embed_obs(encoder, obs, cfg.imitate.embed_batch)
    if getattr(agent, "on_features", False) or not getattr(agent, "trains", True):  # frozen: the loop's cache
        expert_z, _ = cached_embeddings(encoder, demos, frame_stack, cfg.imitate.cache_dir, "cpu",
                                        cfg.imitate.embed_batch)
    else:  # ABC: the encoder has trained, its features are the checkpoint's own
        expert_z = embed(encoder, demos, frame_stack, "cpu", cfg.imitate.embed_batch)

    out.mkdir(parents=True, exist_ok=True)
    repr_dist, pixel_dist = figures.adjacent_distances(z, obs)
    figures.plot_adjacent_distances(repr_dist, pixel_dist, out / "adjacent.png")
    nearest = figures.nearest_expert(z, expert_z, obs, lambda rows: demos.stacks(frame_stack, rows))
    temperature = float(getattr(cfg.agent, "temperature", 1.0))
    mass = figures.topk_softmin_mass(z, expert_z, (1, 5, 10), temperature)
    figures.plot_nearest(nearest, mass, out / "nearest.png")
    if tsne:
        ids = np.unique(demos.episode)[:expert_episodes]
        rows = np.isin(demos.episode, ids)
        points = figures.tsne(np.concatenate([z, expert_z[rows]]), seed=cfg.seed)
        figures.plot_tsne(points[: len(z)], points[len(z):], demos.episode[rows], out / "tsne.png")
    summary = {
        "episode_steps": int(len(obs)),
        "adjacent_repr_mean": float(repr_dist.mean()) if len(repr_dist) else None,
        "adjacent_pixel_mean": float(pixel_dist.mean()) if len(pixel_dist) else None,
        "nearest_repr_mean": float(nearest["repr"].mean()),
        "nearest_pixel_mean": float(nearest["pixel"].mean()),
        **{f"top{k}_mass_mean": float(v.mean()) for k, v in mass.items()},
        "temperature": temperature,
    }
    if (Path(run_dir) / "probe.json").is_file():
        summary["probe"] = json.loads((Path(run_dir) / "probe.json").read_text())
    rundir.write_json(out / "analysis.json", summary)
    return summary


def load_policy(run_dir: Path, cfg):
    """(agent with the newest loadable checkpoint, evaluation env, frame stack) of a run, on the CPU."""
    from visrep.train.builders import load_run

    run = load_run(run_dir, device="cpu", warn=lambda m: print(f"visrep analyze: {m}", file=sys.stderr))
    return run.agent, run.env, int(run.env.get_wrapper_attr("frame_stack"))


def play_episode(agent, env, seed: int) -> np.ndarray:
    """uint8 (T, C*S, H, W): the observations the policy acted on in ``visrep eval``'s first episode."""
    from visrep.train.evaluate import EPISODE_SALT, episode_seed

    obs, _ = env.reset(seed=episode_seed(seed + EPISODE_SALT, 0))
    seen, done = [], False
    while not done:
        seen.append(np.asarray(obs))
        obs, _, terminated, truncated, _ = env.step(agent.act(obs, 0, eval_mode=True))
        done = terminated or truncated
    env.close()
    return np.stack(seen)


def embed_obs(encoder, obs: np.ndarray, batch_size: int) -> np.ndarray:
    """float32 (T, D): the encoder (eval mode, no grad) on stacked observations."""
    import torch

    from visrep.agents.networks import evaluating

    with torch.no_grad(), evaluating(encoder):
        return np.concatenate([encoder(torch.as_tensor(obs[i:i + batch_size])).float().numpy()
                               for i in range(0, len(obs), batch_size)])
