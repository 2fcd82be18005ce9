"""``visrep reproduce STUDY/ITEM --scale quick|paper``: the sweep and the report that regenerate a table or
figure, listed with their cost before they start.

Each item is one ``visrep sweep`` (presets × seeds × overrides per scale) and one ``visrep report`` over
its sweep dir. Quick scale runs on a CPU; paper scale is the studies' budget. The cost is trials × frames,
and hours where earlier runs of the same presets logged their speed (train.csv fps under ``--runs``).
Items whose study needs several stages (collect, pretrain, then train) are not listed here yet.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

from visrep import config, sweep

_CURL_TASKS = ("cartpole_swingup", "reacher_easy", "walker_walk", "cheetah_run", "finger_spin", "ball_in_cup_catch")
_VIZDOOM = ("dqn", "drq", "curl", "svea", "deepmdp")

# item -> description, report flags, and per scale: presets, seeds, overrides
STUDIES: dict[str, dict] = {
    "debug/augment": {
        "about": "SAC with vs without the DrQ shift on the fake env (the recorded tiny sweep)",
        "report": ["--stats"],
        "quick": {"presets": ["debug"], "seeds": "1-3", "overrides": ["agent.augment=shift,none"]},
        "paper": {"presets": ["debug"], "seeds": "1-10", "overrides": ["agent.augment=shift,none", "frames=20000"]},
    },
    "dmc/curl-table1": {
        "about": "pixel SAC vs DrQ on the six DMC tasks of CURL Table 1, normalised by scales.yaml",
        "report": ["--stats"],
        "quick": {"presets": [f"dmc/{t}-{m}" for t in ("cartpole_swingup", "walker_walk") for m in ("sac", "drq")],
                  "seeds": "1-3", "overrides": ["frames=20000", "eval_every_frames=5000", "env.render=fast"]},
        "paper": {"presets": [f"dmc/{t}-{m}" for t in _CURL_TASKS for m in ("sac", "drq")], "seeds": "1-10",
                  "overrides": []},
    },
    "vizdoom/table1": {
        "about": "AIC study Table 1 baselines on the VizDoom medikit task (DQN, DrQ, CURL, SVEA, DeepMDP)",
        "report": ["--stats"],
        "quick": {"presets": [f"vizdoom/medikit-{m}-quick" for m in _VIZDOOM], "seeds": "1-3", "overrides": []},
        "paper": {"presets": [f"vizdoom/medikit-{m}" for m in _VIZDOOM], "seeds": "1-5", "overrides": []},
    },
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("item", nargs="?", default="", help=f"one of: {', '.join(STUDIES)} (none: list them)")
    parser.add_argument("--scale", choices=("quick", "paper"), default="quick")
    parser.add_argument("--out", type=Path, default=None, help="sweep dir (default: runs/reproduce-<item>-<scale>)")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--runs", type=Path, default=Path("runs"), help="earlier runs to take speeds from")
    parser.add_argument("--dry-run", action="store_true", help="list the plan and its cost, run nothing")


def plan(item: str, scale: str) -> tuple[dict, list[dict]]:
    if item not in STUDIES:
        raise config.ConfigError(f"unknown study item '{item}'{config.close_match_hint(item, STUDIES)}; "
                                 f"choose one of: {', '.join(STUDIES)}")
    spec = STUDIES[item][scale]
    trials = sweep.expand_grid(spec["presets"], sweep.parse_seeds(spec["seeds"]), spec["overrides"])
    for trial in trials:
        trial["frames"] = config.load(trial["preset"], trial["overrides"]).frames
    return spec, trials


def measured_fps(preset: str, runs: Path) -> float | None:
    """Median training fps logged by earlier runs of ``preset`` (run names start with its name)."""
    import yaml

    from visrep.log import read_csv

    stem = preset.replace("/", "-")
    speeds = []
    for cfg_path in sorted(Path(runs).rglob("config.yaml")) if Path(runs).is_dir() else []:
        name = str((yaml.safe_load(cfg_path.read_text()) or {}).get("run_name", ""))
        train = cfg_path.with_name("train.csv")
        if name.startswith(stem) and train.is_file():
            speeds += [float(r["fps"]) for r in read_csv(train) if r.get("fps") not in (None, "")]
    return statistics.median(speeds) if speeds else None


def cost_lines(trials: list[dict], runs: Path) -> list[str]:
    lines, total_hours, unknown = [], 0.0, []
    for preset in dict.fromkeys(t["preset"] for t in trials):
        mine = [t for t in trials if t["preset"] == preset]
        frames = sum(t["frames"] for t in mine)
        fps = measured_fps(preset, runs)
        if fps:
            total_hours += frames / fps / 3600
        else:
            unknown.append(preset)
        speed = f"~{frames / fps / 3600:.2f} h at {fps:.0f} fps" if fps else "no earlier run to time it"
        lines.append(f"  {preset}: {len(mine)} trials, {frames} frames, {speed}")
    known = f"~{total_hours:.2f} CPU-hours for the timed presets" if total_hours else "no timing yet"
    lines.append(f"  total: {len(trials)} trials, {sum(t['frames'] for t in trials)} frames, {known}"
                 + (f"; untimed: {', '.join(unknown)}" if unknown else ""))
    return lines


def main(args: argparse.Namespace) -> int:
    from visrep import cli

    if not args.item:
        for name, study in STUDIES.items():
            print(f"{name}: {study['about']}")
        return 0
    spec, trials = plan(args.item, args.scale)
    out = args.out or Path("runs") / f"reproduce-{args.item.replace('/', '-')}-{args.scale}"
    sweep_argv = ["sweep", *spec["presets"], "--seeds", spec["seeds"], *spec["overrides"], "--out", str(out),
                  "--workers", str(args.workers)]
    report_argv = ["report", str(out), "--out", str(out / "report"), *STUDIES[args.item]["report"],
                   "--html", str(out / "report" / "html")]
    print(f"{args.item} ({args.scale}): {STUDIES[args.item]['about']}", file=sys.stderr)
    print("\n".join(["will run: visrep " + " ".join(sweep_argv), "then:     visrep " + " ".join(report_argv),
                     "cost:", *cost_lines(trials, args.runs)]), file=sys.stderr)
    if args.dry_run:
        return 0
    code = cli.main(sweep_argv)
    if code != 0:
        print(f"visrep reproduce: the sweep did not finish every trial; re-run to resume ({out / 'sweep.json'})",
              file=sys.stderr)
        return code
    return cli.main(report_argv)
