"""``visrep pretrain PRESET [key=value ...]`` / ``--resume RUN_DIR``: pretrain an encoder with an objective."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("preset", nargs="?", help="pretrain preset, e.g. carracing/pretrain-vae-frameskip")
    parser.add_argument("overrides", nargs="*", help="key=value overrides, e.g. pretrain.epochs=2")
    parser.add_argument("--resume", metavar="RUN_DIR", help="continue (or, with pretrain.epochs=N, extend) a run")


def main(args: Any) -> int:
    from visrep import config, rundir
    from visrep.rundir import point_latest, write_json
    from visrep.train.pretrain import pretrain

    if args.resume:
        run_dir = Path(args.resume)
        overrides = ([args.preset] if args.preset else []) + list(args.overrides)
        cfg = rundir.load_run_config(run_dir, overrides)  # e.g. more epochs
    elif not args.preset:
        raise config.ConfigError("visrep pretrain needs a PRESET (visrep list) or --resume RUN_DIR")
    else:
        cfg = config.load(args.preset, args.overrides)
        run_dir = rundir.create_run_dir(cfg)
    summary = pretrain(cfg, run_dir, resume=bool(args.resume))
    if summary.get("stopped"):
        return 0
    write_json(run_dir / "pretrain.json", summary)
    point_latest(run_dir)
    final = ", ".join(f"{k}={v:.4g}" for k, v in summary["final"].items())
    print(
        f"visrep pretrain: {summary['iterations']} iterations ({summary['epochs']:.1f} epochs) in "
        f"{summary['seconds']:.0f}s; final {final}; encoder -> {run_dir / 'encoder.safetensors'}"
    )
    return 0
