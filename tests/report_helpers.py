"""Synthetic run dirs for the report tests: config.yaml + eval.csv (+ train.csv) with chosen returns."""

from pathlib import Path

import yaml


def fake_run(root: Path, agent: str, seed: int, returns: list[float], task: str = "cartpole_swingup",
             augment: str = "shift", every: int = 100, fps: float = 0.0) -> Path:
    """A run dir evaluated at frames 0, every, 2*every, ... with ``returns``."""
    run = Path(root) / f"{agent}-{augment}" / f"seed{seed}" / task
    run.mkdir(parents=True)
    env = {"name": "dmc", "task": task} if task != "fake" else {"name": "fake"}
    cfg = {"run_name": f"{agent}-{augment}-{task}", "seed": seed, "env": env,
           "agent": {"name": agent, "augment": augment}, "encoder": {"name": "conv"}}
    (run / "config.yaml").write_text(yaml.safe_dump(cfg))
    lines = ["frame,step,return_mean,return_std,length_mean"]
    lines += [f"{i * every},{i * every},{r},0.0,1000" for i, r in enumerate(returns)]
    (run / "eval.csv").write_text("\n".join(lines) + "\n")
    if fps:
        rows = [f"{i * every},{i},0.0,{every},{fps}" for i in range(1, len(returns))]
        (run / "train.csv").write_text("frame,episode,episode_return,episode_length,fps\n" + "\n".join(rows) + "\n")
    return run
