"""``visrep train [PRESET] [key=value ...]`` and ``visrep train --resume RUN_DIR [key=value ...]``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from visrep import config, registry, rundir
from visrep.train.dispatch import run  # noqa: F401 - re-exported (the paradigm dispatch lives in train/)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("preset", nargs="?", default="quick",
                        help="builtin preset name or a .yaml path (default: quick)")
    parser.add_argument("overrides", nargs="*", help="key=value overrides, e.g. seed=3 agent.batch_size=64")
    parser.add_argument("--resume", metavar="RUN_DIR", help="continue a stopped run from its latest checkpoint")


def main(args: argparse.Namespace) -> int:
    if args.resume:
        overrides = ([args.preset] if args.preset != "quick" else []) + list(args.overrides)
        run_dir = Path(args.resume)
        cfg = rundir.load_run_config(run_dir, overrides)  # e.g. extend the budget: frames=200000
    else:
        if "=" in args.preset:  # `visrep train seed=3`: no preset, only overrides
            args.overrides, args.preset = [args.preset, *args.overrides], "quick"
        cfg = config.load(args.preset, args.overrides)
        registry.check_agent(cfg.paradigm, cfg.agent.name)  # before a run dir exists
        run_dir = rundir.create_run_dir(cfg, ["visrep", "train", *sys.argv[2:]])
    print(f"run dir: {run_dir}", file=sys.stderr)
    result = run(cfg, run_dir, resume=bool(args.resume))
    if result.get("eval"):
        print(f"final eval return: {result['eval']['return_mean']:.1f} at frame {result['frame']}", file=sys.stderr)
    return 0
