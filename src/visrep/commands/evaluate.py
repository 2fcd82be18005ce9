"""``visrep eval RUN_DIR [episodes=N] [--video]``: evaluate a run's latest checkpoint with the policy mean."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from visrep import rundir


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("options", nargs="*", help="episodes=N (default: the run's eval_episodes), seed=S, and "
                        "env.KEY=V to evaluate in another env setting than training's (e.g. env.frame_skip=1: "
                        "the decoupled study's InfoMax-Action-FS1 row)")
    parser.add_argument("--video", action="store_true", help="save the first episode as eval_video.mp4")
    parser.add_argument("--checkpoint", type=Path, help="a specific checkpoint file (default: the latest)")


def main(args: argparse.Namespace) -> int:
    from visrep.train.builders import load_run
    from visrep.train.evaluate import evaluate

    env_overrides = [o for o in args.options if o.startswith("env.")]
    options = dict(_option(o) for o in args.options if not o.startswith("env."))
    cfg = rundir.load_run_config(args.run_dir, env_overrides, save=False)
    episodes = int(options.get("episodes", cfg.eval_episodes or 10))
    seed = int(options.get("seed", cfg.seed))
    # the loops' evaluation env and episode seeds: the run's last eval row again
    run = load_run(args.run_dir, args.checkpoint, cfg.device, tuple(env_overrides), seed,
                   warn=lambda message: print(f"visrep eval: {message}", file=sys.stderr))
    video = args.run_dir / "eval_video.mp4" if args.video else None
    try:
        result = evaluate(run.agent, run.env, episodes, seed, step=run.state.get("counters", {}).get("step", 0),
                          video_path=video)
    finally:
        run.env.close()
    result.update(checkpoint=str(run.path), episodes=episodes, frame=run.state.get("counters", {}).get("frame"),
                  env_overrides=env_overrides)
    suffix = "".join(f"_{o.removeprefix('env.')}" for o in env_overrides).replace("/", "_")
    out = args.run_dir / f"eval_{episodes}ep{suffix}.json"
    rundir.write_json(out, result)
    print(json.dumps({k: v for k, v in result.items() if k != "returns"}, indent=2))
    print(f"wrote {out}", file=sys.stderr)
    return 0


def _option(text: str) -> tuple[str, str]:
    from visrep.config import ConfigError

    key, sep, value = text.partition("=")
    if not sep or key not in ("episodes", "seed"):
        raise ConfigError(f"eval option '{text}' must be episodes=N, seed=S or env.KEY=VALUE")
    if not value.lstrip("-").isdigit():
        raise ConfigError(f"eval option '{text}': {key} must be an integer")
    return key, value
