"""A run's best agent, rebuilt and evaluated: the decoupling study's Tables 1-2 (docs/methods/decoupled.md).

``evaluate_best``: a run's ``best.pt`` over N consecutive deterministic episodes on the raw env
reward, seeded as the loops' evaluations; ``report``: the PPO report (``analysis/ppo_report.py``:
parameters, rollout memory, the best-agent tables) of a set of run dirs. ``visrep report RUNS
--best-agent 100`` calls it; ``python -m visrep.train.best RUN_DIR [RUN_DIR ...] [--episodes 100] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import torch

from visrep import rundir
from visrep.analysis import ppo_report
from visrep.train.evaluate import evaluate


def build_run_agent(run_dir: Path) -> tuple[Any, Any, Any]:
    """(config, agent, eval env) rebuilt from a run dir's config.yaml (untrained weights)."""
    from visrep.train.builders import build_parts

    cfg = rundir.load_run_config(run_dir).replace(device="cpu")
    parts = build_parts(cfg)
    parts.env.close()
    return cfg, parts.agent, parts.eval_env


def evaluate_best(run_dir: Path, episodes: int = 100) -> dict[str, Any]:
    """A run's ``best.pt`` over ``episodes`` consecutive deterministic episodes, raw reward."""
    cfg, agent, eval_env = build_run_agent(run_dir)
    best = torch.load(Path(run_dir) / "best.pt", map_location="cpu", weights_only=True)
    for name, module in agent.parts().items():
        module.load_state_dict(best["agent"][name])
    result = evaluate(agent, eval_env, episodes, cfg.seed, step=0)  # the loops' evaluation seeds
    eval_env.close()
    result.pop("returns", None)
    return {
        "run_dir": str(run_dir),
        "run_name": cfg.run_name,
        "seed": cfg.seed,
        "best_frame": best["frame"],
        "best_eval_during_training": best["return_mean"],
        "episodes": episodes,
        **result,
    }


def report(run_dirs: list[Path], episodes: int = 100) -> dict[str, Any]:
    """Parameters and memory (once per run name) and the best-agent table for ``run_dirs``."""
    rebuilt = []
    for run_dir in run_dirs:
        cfg, agent, eval_env = build_run_agent(Path(run_dir))
        eval_env.close()
        rebuilt.append((cfg, agent))
    best = [evaluate_best(Path(d), episodes) for d in run_dirs] if episodes > 0 else []
    return ppo_report.assemble(rebuilt, best)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="visrep-ppo-report", description=__doc__.splitlines()[0])
    parser.add_argument("run_dirs", nargs="+", type=Path)
    parser.add_argument(
        "--episodes", type=int, default=100, help="0: skip the best-agent evaluation"
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    result = report(args.run_dirs, args.episodes)
    print(json.dumps(result, default=str) if args.json else ppo_report.markdown(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
