"""``visrep expert PRESET [key=value ...]`` trains a state expert, then records its demonstrations;
``visrep expert --resume RUN_DIR [key=value ...]`` continues a stopped expert from its newest checkpoint,
then records; ``visrep expert --from RUN_DIR [episodes=N ...]`` records from an expert already trained."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("preset", nargs="?", help="expert preset, e.g. imitation/cartpole_swingup-expert-quick")
    parser.add_argument("overrides", nargs="*",
                        help="config overrides (seed=2 expert.episodes=10); with --from: the expert section's "
                             "keys (episodes=50 deterministic=false size=84 render=fast seed=S out=DIR)")
    parser.add_argument("--from", dest="from_run", type=Path, metavar="RUN_DIR",
                        help="record from this trained run instead of training one")
    parser.add_argument("--checkpoint", type=Path, help="with --from: a specific checkpoint (default: the latest)")
    parser.add_argument("--resume", type=Path, metavar="RUN_DIR",
                        help="continue a stopped expert run from its newest checkpoint, then record")


def main(args: argparse.Namespace) -> int:
    from visrep import config, rundir
    from visrep.imitation.expert import ExpertConfig
    from visrep.train.dispatch import run as train
    from visrep.train.expert import record_from_run

    if args.from_run is not None:
        options = ([args.preset] if args.preset else []) + list(args.overrides)
        run_dir = args.from_run
        run_cfg = rundir.load_run_config(run_dir)
        base = run_cfg.expert if run_cfg.has_section("expert") else ExpertConfig()
        expert = expert_section(base, options)
    elif args.resume is not None:
        overrides = ([args.preset] if args.preset else []) + list(args.overrides)
        run_dir = args.resume
        cfg = rundir.load_run_config(run_dir, overrides)  # e.g. extend the budget: frames=200000
        print(f"run dir: {run_dir}", file=sys.stderr)
        result = train(cfg, run_dir, resume=True)
        expert = cfg.expert if cfg.has_section("expert") else ExpertConfig()
    else:
        if not args.preset:
            raise config.ConfigError("visrep expert needs a PRESET (e.g. imitation/cartpole_swingup-expert-quick) "
                                     "or --from RUN_DIR")
        cfg = config.load(args.preset, args.overrides)
        run_dir = rundir.create_run_dir(cfg, ["visrep", "expert", *sys.argv[2:]])
        print(f"run dir: {run_dir}", file=sys.stderr)
        result = train(cfg, run_dir)
        expert = cfg.expert if cfg.has_section("expert") else ExpertConfig()
    if args.from_run is None:
        if result.get("stopped"):  # Ctrl-C / SIGTERM saved a checkpoint: record nothing from a half-trained expert
            print(f"visrep expert: stopped at frame {result['frame']}; continue with visrep expert --resume "
                  f"{run_dir}", file=sys.stderr)
            return 0
        if result.get("eval"):
            print(f"expert eval return: {result['eval']['return_mean']:.1f} at frame {result['frame']}",
                  file=sys.stderr)
    start = time.time()
    card = record_from_run(run_dir, expert, args.checkpoint)
    shown = {k: v for k, v in card.items() if k not in ("expert_returns", "episode_seeds", "env", "expert_env")}
    print(json.dumps(shown, indent=2))
    print(f"visrep expert: {card['episodes']} episodes, {card['frames']} frames, return "
          f"{card['expert_return_mean']:.1f} ± {card['expert_return_std']:.1f} -> "
          f"{Path(expert.out) if expert.out else run_dir / 'demos'} ({card['bytes_on_disk'] / 2**20:.1f} MiB, "
          f"{card['bytes_per_frame_vs_raw']:.2f}x raw uint8) in {time.time() - start:.0f}s", file=sys.stderr)
    return 0


def expert_section(base, options: list[str]):
    """``base`` with ``key=value`` options applied (``episodes=50`` or ``expert.episodes=50``), validated."""
    import dataclasses

    from visrep import config

    raw = config.parse_overrides(options)
    raw = {**{k: v for k, v in raw.items() if k != "expert"}, **raw.get("expert", {})}
    merged = {**dataclasses.asdict(base), **raw}
    return config.build_dataclass(type(base), merged, "expert")
