"""``visrep collect PRESET [key=value ...]``: record a frame dataset from a policy or a training run."""

from __future__ import annotations

import argparse
import time
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("preset", help="preset with env and collect sections, e.g. carracing/collect-random")
    parser.add_argument("overrides", nargs="*", help="key=value overrides, e.g. collect.episodes=3")


def main(args: argparse.Namespace) -> int:
    from visrep import config, rundir
    from visrep.train.collect import collect

    cfg = config.load(args.preset, args.overrides)
    run_dir = rundir.create_run_dir(cfg)
    start = time.time()
    dataset = collect(cfg)
    out = dataset.save(Path(cfg.collect.out) if cfg.collect.out else run_dir / "dataset.npz")
    rundir.point_latest(run_dir)
    print(
        f"visrep collect: {len(dataset)} frames in {len(dataset.episode_starts)} episodes "
        f"(frame_skip {dataset.frame_skip}) -> {out} "
        f"({out.stat().st_size / 2**20:.1f} MiB on disk, "
        f"{dataset.frames.nbytes / 2**20:.1f} MiB in memory) in {time.time() - start:.0f}s"
    )
    return 0
