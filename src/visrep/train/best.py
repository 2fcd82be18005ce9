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

from visrep.analysis import ppo_report
from visrep.train.builders import load_run
from visrep.train.evaluate import evaluate


def evaluate_best(run_dir: Path, episodes: int = 100, run: Any = None) -> dict[str, Any]:
    """A run's ``best.pt`` over ``episodes`` consecutive deterministic episodes, raw reward (``run``: the
    run already rebuilt from its best.pt, whose env this closes)."""
    run = run if run is not None else load_run(Path(run_dir), Path(run_dir) / "best.pt", "cpu")
    try:
        result = evaluate(run.agent, run.env, episodes, run.cfg.seed, step=0)  # the loops' evaluation seeds
    finally:
        run.env.close()
    result.pop("returns", None)
    return {
        "run_dir": str(run_dir),
        "run_name": run.cfg.run_name,
        "seed": run.cfg.seed,
        "best_frame": run.state["frame"],
        "best_eval_during_training": run.state["return_mean"],
        "episodes": episodes,
        **result,
    }


def report(run_dirs: list[Path], episodes: int = 100) -> dict[str, Any]:
    """Parameters and memory (once per run name) and the best-agent table for ``run_dirs``: each run
    rebuilt once, from its best.pt (its newest checkpoint where it has none and no evaluation is asked)."""
    rebuilt, best_agents = [], []
    for run_dir in run_dirs:
        best = Path(run_dir) / "best.pt"
        run = load_run(Path(run_dir), best if best.is_file() or episodes > 0 else None, "cpu")
        rebuilt.append((run.cfg, run.agent))
        if episodes > 0:
            best_agents.append(evaluate_best(Path(run_dir), episodes, run))
        else:
            run.env.close()
    return ppo_report.assemble(rebuilt, best_agents)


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
