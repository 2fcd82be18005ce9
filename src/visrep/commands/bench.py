"""``visrep bench NAME [--json]`` (NAME: one of ``BENCHES``): benchmarks measured side by side in one run."""

from __future__ import annotations

import argparse
import json

from visrep import registry

BENCHES = {"throughput": "visrep.bench.throughput:run", "ppo": "visrep.bench.ppo:run", "knn": "visrep.bench.knn:run",
           "ssl": "visrep.bench.ssl:run", "aic": "visrep.bench.aic:run",
           "vizdoom": "visrep.bench.vizdoom:run", "sac-state": "visrep.bench.sac_state:run",
           "svea": "visrep.bench.svea:run", "heavy": "visrep.bench.heavy:run"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("which", choices=sorted(BENCHES))
    parser.add_argument("--json", action="store_true", help="print one JSON object only")
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--no-render", action="store_true", help="throughput: skip the dm_control render timing")
    parser.add_argument("--profile", action="store_true",
                        help="throughput: also where the fast update's time goes (torch.profiler, conv GFLOP/s)")
    parser.add_argument("--steps", type=int, default=None,
                        help="ppo / vizdoom: agent steps per measure (512); sac-state: env steps per contender (6000)")
    parser.add_argument("--seed-steps", type=int, default=1000, help="sac-state: random steps before the updates")
    parser.add_argument("--threads", type=int, default=1, help="sac-state, heavy: torch threads of every contender "
                        "(heavy: 0 keeps torch's default)")
    parser.add_argument("--no-modules", action="store_true", help="sac-state: skip visrep's module-path baseline")
    parser.add_argument("--preset", default="dmc/cartpole_swingup-state-sac",
                        help="sac-state: the state-SAC preset timed (1,000-step episodes, action repeat 1)")
    parser.add_argument("--sb3-flush-denormal", action="store_true",
                        help="sac-state: also time stable-baselines3 with denormals flushed (separates that gain)")
    parser.add_argument("--no-sb3", action="store_true", help="ppo: skip stable-baselines3")
    parser.add_argument("--paper", action="store_true", help="heavy: add the full-width paper-scale paths (minutes)")
    parser.add_argument("--only", default="", help="heavy: comma-separated path labels to time")
    parser.add_argument("--rounds", type=int, default=None,
                        help="heavy: timed rounds per path and setting (3); sac-state: visrep / SB3 pairs, "
                             "alternating which goes first, the ratio their median (1)")


def main(args: argparse.Namespace) -> int:
    if args.which == "throughput":
        result = registry.resolve(BENCHES["throughput"])(args.batch_size, args.repeats, not args.no_render,
                                                         profile=args.profile)
    elif args.which == "knn":
        result = registry.resolve(BENCHES["knn"])(args.batch_size, args.repeats)
    elif args.which == "ssl":  # ResNet-18 BYOL steps: --batch-size 32 is minutes on a 2-core CPU
        result = registry.resolve(BENCHES["ssl"])(args.batch_size, args.repeats)
    elif args.which == "aic":  # ResNet-18 SAC update / AIC representation step: try --batch-size 16 on 2 cores
        result = registry.resolve(BENCHES["aic"])(args.batch_size, args.repeats)
    elif args.which == "svea":  # SVEA vs RAD updates and the random conv, compiled vs PyTorch (--batch-size 128)
        result = registry.resolve(BENCHES["svea"])(args.batch_size, args.repeats)
    elif args.which == "vizdoom":  # env steps/s with / without render, DQN ResNet-18 update bf16+CL vs fp32
        result = registry.resolve(BENCHES["vizdoom"])(args.batch_size, args.repeats, args.steps or 512)
    elif args.which == "heavy":  # quarter-width ResNet-18 SAC / AIC / DQN / BYOL at their presets' settings
        only = tuple(x for x in args.only.split(",") if x)
        result = registry.resolve(BENCHES["heavy"])(min(args.repeats, 5), args.rounds or 3, args.paper, only,
                                                    threads=args.threads)
    elif args.which == "sac-state":  # visrep vs stable-baselines3 state SAC, whole loops: minutes
        result = registry.resolve(BENCHES["sac-state"])(args.steps or 6000, args.seed_steps, args.threads,
                                                        not args.no_sb3, not args.no_modules,
                                                        sb3_flush_denormal=args.sb3_flush_denormal,
                                                        preset=args.preset, rounds=args.rounds or 1)
    else:
        result = registry.resolve(BENCHES[args.which])(args.steps or 512, 0, not args.no_sb3)
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key:>32}: {value:.4g}" if isinstance(value, float) else f"{key:>32}: {value}")
    return 0
