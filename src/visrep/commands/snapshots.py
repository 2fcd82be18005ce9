"""``visrep snapshots RUN_DIR``: an eval episode's frames at chosen times, tinted green by reward
(the task-adaptation study's Table 3; the strip itself is ``analysis/snapshots.py``)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from visrep.analysis.snapshots import GAP, parse_times, run_episode, save_png, snapshot_strip


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", type=Path, help="a visrep run dir with a checkpoint")
    parser.add_argument(
        "--times", default="", help="env frames, e.g. 0,100,200 (default: 8 evenly spaced)"
    )
    parser.add_argument("--out", type=Path, help="PNG path (default: RUN_DIR/snapshots.png)")
    parser.add_argument(
        "--reward-max",
        type=float,
        default=0.0,
        help="step reward of a full green tint (default: action repeat; DMC: <= 1 per frame)",
    )
    parser.add_argument(
        "--episode", type=int, default=0, help="eval episode index (seeds as visrep eval)"
    )
    parser.add_argument("--device", default="cpu")


def main(args: argparse.Namespace) -> int:
    from visrep.train.builders import load_run
    from visrep.train.evaluate import EPISODE_SALT, episode_seed

    run = load_run(args.run_dir, device=args.device)  # the loops' eval env, the newest good checkpoint
    cfg, agent, path, env = run.cfg, run.agent, run.path, run.env
    repeat = int(env.get_wrapper_attr("action_repeat"))
    times = parse_times(args.times) if args.times else None
    if times is None:  # 8 evenly spaced over a 1,000-frame DMC episode
        times = [int(t) for t in np.linspace(0, 1000 - repeat, 8) // repeat * repeat]
    steps = {t // repeat for t in times}
    frames, rewards = run_episode(agent, env, steps, episode_seed(cfg.seed + EPISODE_SALT, args.episode))
    kept = [t for t in times if t // repeat in frames]
    if not kept:
        raise ValueError(
            f"--times {times} all fall after the episode's {len(rewards) * repeat} frames"
        )
    reward_max = args.reward_max or float(repeat)
    step_rewards = [rewards[t // repeat] for t in kept]
    strip = snapshot_strip(
        np.stack([frames[t // repeat] for t in kept]), np.array(step_rewards), reward_max
    )
    out = args.out or args.run_dir / "snapshots.png"
    save_png(out, strip, frames[kept[0] // repeat].shape[1], GAP, kept, step_rewards)
    record = {
        "checkpoint": str(path),
        "times": kept,
        "rewards": step_rewards,
        "reward_max": reward_max,
        "episode_return": float(np.sum(rewards)),
        "png": str(out),
    }
    out.with_suffix(".json").write_text(json.dumps(record, indent=2))
    dropped = sorted(set(times) - set(kept))
    print(
        f"snapshots: {out} (return {record['episode_return']:.1f}; frames {kept}"
        + (f"; dropped past the episode end: {dropped})" if dropped else ")")
    )
    return 0
