"""Sweeps: a grid of trials (presets × override values × seeds), its manifest, and the resume rules.

Layout: ``SWEEP_DIR/sweep.json`` (the manifest, written atomically by the one scheduler process) and one
run dir per trial, ``SWEEP_DIR/<name>/seed<seed>/`` (config.yaml, manifest.json, eval.csv, checkpoints/);
each trial's output goes to ``SWEEP_DIR/logs/<name>-seed<seed>.log``. Status of a trial: ``pending`` ->
``running`` -> ``finished`` | ``failed`` (its last error line kept) | ``interrupted`` (a stopped or killed
worker). Re-running the same sweep skips finished trials, continues interrupted ones from their latest
checkpoint (``visrep train --resume`` semantics) or restarts those that had none yet, and leaves failed ones
alone unless asked.

``python -m visrep.sweep SWEEP_DIR TRIAL_ID ACTION THREADS`` runs one trial; the scheduler
(``visrep.commands.sweep``) starts these as worker processes.
"""

from __future__ import annotations

import itertools
import json
import shutil
import sys
import time
from pathlib import Path
from typing import Any

from visrep.errors import ConfigError

MANIFEST = "sweep.json"
STATUSES = ("pending", "running", "finished", "failed", "interrupted")
EXIT_INTERRUPTED = 3  # a worker that stopped on SIGINT / SIGTERM before its budget
EXIT_DISK_FULL = 4  # a worker that stopped on a full disk (its last good checkpoint stays)
EXIT_ERROR = 1


def parse_seeds(text: str) -> list[int]:
    """``"1-5"`` -> [1, 2, 3, 4, 5]; ``"1,3,7"`` -> [1, 3, 7]; ranges and lists mix: ``"1-3,9"``."""
    seeds: list[int] = []
    try:
        for part in str(text).split(","):
            lo, _, hi = part.strip().partition("-")
            seeds.extend(range(int(lo), int(hi) + 1) if hi else [int(lo)])
    except ValueError:
        raise ConfigError(f"--seeds {text!r} is not a seed list; write e.g. --seeds 1-5 or --seeds 1,3,7") from None
    if not seeds or len(set(seeds)) != len(seeds):
        raise ConfigError(f"--seeds {text!r} is empty or repeats a seed; write e.g. --seeds 1-5")
    return seeds


def split_values(value: str) -> list[str]:
    """Comma-separated sweep values, keeping commas inside brackets: ``"[1,2],[3,4]"`` -> two values."""
    values, depth, current = [], 0, ""
    for char in value:
        depth += (char in "[{(") - (char in "]})")
        if char == "," and depth == 0:
            values.append(current)
            current = ""
        else:
            current += char
    values.append(current)
    return values


def parse_axes(overrides: list[str]) -> tuple[list[str], dict[str, list[str]]]:
    """Split ``key=v`` items into fixed overrides and swept axes (``key=v1,v2`` -> key: [v1, v2])."""
    fixed: list[str] = []
    axes: dict[str, list[str]] = {}
    for item in overrides:
        key, eq, value = item.partition("=")
        if not eq or not key:
            raise ConfigError(f"override {item!r} is not key=value; write e.g. agent.augment=shift,crop")
        if key in ("seed", "runs_dir"):
            raise ConfigError(f"{key}= is set by the sweep; use --seeds / --out instead")
        values = split_values(value)
        if len(values) > 1:
            if key in axes:
                raise ConfigError(f"{key} is swept twice; give its values once: {key}=v1,v2")
            axes[key] = values
        else:
            fixed.append(item)
    return fixed, axes


def trial_name(preset: str, combo: dict[str, str]) -> str:
    stem = Path(preset).stem if preset.endswith((".yaml", ".yml")) else preset.replace("/", "-")
    return "-".join([stem, *(f"{key}={value}".replace("/", "_") for key, value in combo.items())])


def expand_grid(presets: list[str], seeds: list[int], overrides: list[str]) -> list[dict[str, Any]]:
    """Every trial of presets × the product of swept values × seeds, in that order (seeds innermost).

    Each trial: ``id`` (``name/seed<seed>``, also its run dir under the sweep dir), ``preset``,
    ``overrides`` (the ``key=value`` list the run is built from), ``seed``, ``status`` ``pending``.
    """
    if not presets:
        raise ConfigError("a sweep needs at least one preset; e.g. visrep sweep debug --seeds 1-3")
    fixed, axes = parse_axes(overrides)
    trials = []
    for preset in presets:
        for values in itertools.product(*axes.values()):
            combo = dict(zip(axes, values))
            name = trial_name(preset, combo)
            for seed in seeds:
                trials.append({"id": f"{name}/seed{seed}", "preset": preset, "name": name, "seed": seed,
                               "overrides": [*fixed, *(f"{k}={v}" for k, v in combo.items()), f"seed={seed}"],
                               "status": "pending", "error": "", "attempts": 0, "frame": 0})
    if len({t["id"] for t in trials}) != len(trials):
        raise ConfigError("two trials of this grid share a run dir (a preset given twice?); list each once")
    return trials


# ---------------------------------------------------------------------------- manifest
def read_manifest(sweep_dir: Path) -> dict[str, Any] | None:
    path = Path(sweep_dir) / MANIFEST
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ConfigError(f"{path} is not valid JSON ({err}); restore it or start a new --out dir") from None


def write_manifest(sweep_dir: Path, manifest: dict[str, Any]) -> None:
    """Atomic: a reader (or a killed scheduler) sees the old or the new manifest, never half of one."""
    from visrep.rundir import write_json

    Path(sweep_dir).mkdir(parents=True, exist_ok=True)
    write_json(Path(sweep_dir) / MANIFEST, manifest)


# overrides that say how a trial runs, not what it learns: a re-run may change them (a resumed trial is
# given its threads again; its config.yaml keeps the rest)
RUNTIME = ("torch_threads", "progress")


def _learning(overrides: list[str]) -> list[str]:
    return [item for item in overrides if item.partition("=")[0] not in RUNTIME]


def merge_manifest(old: dict[str, Any] | None, trials: list[dict[str, Any]], command: list[str]) -> dict[str, Any]:
    """The sweep's manifest after re-running it: known trials keep their state, new trials are added.

    A known trial id with other overrides (same dir, other config) is refused: its run dir would mix two
    experiments. Overrides that only say how a trial runs (``RUNTIME``: ``torch_threads=2`` for a trial
    that now has the cores to itself) may change: the trial keeps its state and takes the new ones.
    """
    known = {t["id"]: t for t in (old or {}).get("trials", [])}
    merged = []
    for trial in trials:
        previous = known.pop(trial["id"], None)
        if previous is None:
            merged.append(trial)
            continue
        if _learning(previous["overrides"]) == _learning(trial["overrides"]) and previous["preset"] == trial["preset"]:
            previous["overrides"] = trial["overrides"]
        if previous["overrides"] != trial["overrides"] or previous["preset"] != trial["preset"]:
            raise ConfigError(f"trial {trial['id']} already ran with {previous['overrides']}, now asked with "
                              f"{trial['overrides']}; use a new --out dir for another config")
        merged.append(previous)
    merged.extend(known.values())  # trials of an earlier, larger grid stay listed
    return {"version": 1, "command": command, "trials": merged}


def extend_trial(trial: dict[str, Any], budget: int, frames: int) -> None:
    """``--extend FRAMES``: the trial runs to ``frames`` instead of its config's ``budget``; a finished one is
    queued again to resume from its newest checkpoint. Its id and overrides stay (the run dir is the same
    experiment, run longer); ``extend`` in the manifest holds the raised budget and every later attempt
    loads it. A budget below the trial's own, or a finished off-policy trial whose replay was dropped (a
    sweep drops it unless ``--keep-replay``), is refused in one line."""
    current = max(budget, int(trial.get("extend", 0)))
    if frames < current:
        raise ConfigError(f"--extend {frames} is below trial {trial['id']}'s budget of {current} frames; "
                          f"give a larger one")
    if frames == budget:
        return
    if trial["status"] == "finished" and trial.get("frame", 0) < frames:
        if trial.get("replay_dropped_bytes") and "checkpoint_replay=false" not in trial["overrides"]:
            raise ConfigError(f"trial {trial['id']} finished and its replay was dropped (a sweep keeps it only with "
                              f"--keep-replay), so it cannot resume as it was; run the sweep again in a new --out "
                              f"dir with --keep-replay, or go on alone from an empty buffer: visrep train --resume "
                              f"RUN_DIR frames={frames} checkpoint_replay=false")
        trial.update(status="pending", error="")
    trial["extend"] = frames


# ---------------------------------------------------------------------------- resume rules
def has_checkpoint(run_dir: Path) -> bool:
    from visrep.checkpoint import list_checkpoints

    return bool(list_checkpoints(run_dir))


def plan(trials: list[dict[str, Any]], sweep_dir: Path, retry_failed: bool = False) -> list[tuple[dict, str]]:
    """What to do with each trial: ``skip`` (finished, or failed and not retried), ``resume`` (its run dir
    has a checkpoint) or ``restart`` (none yet: start afresh in a clean run dir)."""
    actions = []
    for trial in trials:
        if trial["status"] == "finished" or (trial["status"] == "failed" and not retry_failed):
            actions.append((trial, "skip"))
        else:
            actions.append((trial, "resume" if has_checkpoint(Path(sweep_dir) / trial["id"]) else "restart"))
    return actions


def select(actions: list[tuple[dict, str]], only: str) -> list[tuple[dict, str]]:
    """The actions of the trials whose id matches one of ``only``'s comma-separated globs (``fnmatch``), in
    the order of the globs: ``--only 'aic-*/seed4,aic-*/seed5,sac-*'`` runs those first and nothing else.
    An empty ``only`` keeps every action; a glob that matches no trial of the grid is refused."""
    if not only:
        return actions
    from fnmatch import fnmatchcase

    chosen: list[tuple[dict, str]] = []
    for glob in (g.strip() for g in only.split(",") if g.strip()):
        hits = [a for a in actions if fnmatchcase(a[0]["id"], glob) and a not in chosen]
        if not hits and not any(fnmatchcase(a[0]["id"], glob) for a in actions):
            raise ConfigError(f"--only {glob!r} matches no trial of this sweep; trial ids look like "
                              f"{actions[0][0]['id'] if actions else 'name/seed1'}")
        chosen.extend(hits)
    return chosen


def live_worker(trial: dict[str, Any]) -> bool:
    """Whether a ``running`` trial's worker is still alive (a scheduler killed outright leaves its workers
    running): its pid exists and runs ``visrep.sweep`` (not a reused pid)."""
    pid = trial.get("pid")
    if trial["status"] != "running" or not pid:
        return False
    try:
        return b"visrep.sweep" in Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return False


def thread_share(workers: int, cores: int) -> int:
    """Torch threads per worker: the cores split between the workers, at least one."""
    return max(1, cores // max(1, workers))


def trial_threads(trial: dict[str, Any], share: int, preset_threads: int) -> int:
    """A trial's ``torch_threads=``: the user's override wins; else the share, or the preset's smaller value."""
    for item in trial["overrides"]:
        if item.startswith("torch_threads="):
            return int(item.partition("=")[2])
    return min(share, preset_threads) if preset_threads > 0 else share


def log_path(sweep_dir: Path, trial: dict[str, Any]) -> Path:
    return Path(sweep_dir) / "logs" / (trial["id"].replace("/", "-") + ".log")


def last_error_line(log: Path) -> str:
    """The last non-empty line of a trial's log (a traceback ends with ``Type: message``)."""
    if not Path(log).is_file():
        return ""
    lines = [line.strip() for line in Path(log).read_text(errors="replace").splitlines() if line.strip()]
    return lines[-1][:300] if lines else ""


def current_frame(run_dir: Path) -> int:
    """The newest logged frame of a run (``train.csv``'s last row), for the live table."""
    path = Path(run_dir) / "train.csv"
    if not path.is_file():
        return 0
    with open(path, "rb") as f:
        f.seek(max(0, path.stat().st_size - 512))
        lines = f.read().decode(errors="replace").strip().splitlines()
    try:
        return int(float(lines[-1].split(",")[0]))
    except (ValueError, IndexError):  # only the header so far
        return 0


# ---------------------------------------------------------------------------- retries
def checkpoint_frame(run_dir: Path) -> int:
    """The frame of a run's newest checkpoint (0: none yet): how far a retry resumes from."""
    from visrep.checkpoint import list_checkpoints

    found = list_checkpoints(run_dir)
    return int(found[-1].stem.split("_")[1]) if found else 0


def note_attempt(trial: dict[str, Any], cause: str, start_frame: int, end_frame: int) -> None:
    """Add an ended attempt to the trial's ``history``: its number, cause (``""``: finished), frames."""
    trial.setdefault("history", []).append({"attempt": trial.get("attempts", 0), "cause": cause,
                                            "from_frame": int(start_frame), "to_frame": int(end_frame),
                                            "ended": round(time.time(), 1)})


def retry_verdict(trial: dict[str, Any], retries_left: int) -> str:
    """After a failed attempt (``note_attempt`` called): ``"retry"`` or why not. A trial is retried while
    it has retries left; one that failed the same way twice in a row without progress (the same cause and
    no newer checkpoint than the attempt began from: a deterministic failure) is not."""
    history = trial.get("history", [])
    if len(history) >= 2:
        last, before = history[-1], history[-2]
        if last["cause"] == before["cause"] and last["to_frame"] <= last["from_frame"]:
            return "failed the same way twice"
    return "retry" if retries_left > 0 else "no retries left"


def retry_delay(trial: dict[str, Any], base: float) -> float:
    """Seconds before a retry: ``base`` doubling with each failure in a row (a full disk gets time)."""
    streak = 0
    for h in reversed(trial.get("history", [])):
        if not h["cause"]:
            break
        streak += 1
    return float(base) * 2 ** max(streak - 1, 0)


# ---------------------------------------------------------------------------- disk
def room(run_dir: Path) -> tuple[int, int]:
    """(free bytes, bytes a (re)start of this trial needs) on the run dir's file system: its newest
    checkpoint's files with a quarter more (the next one is written beside them), plus the checkpoint
    headroom; for a trial without a checkpoint, the headroom alone."""
    import shutil

    from visrep.checkpoint import headroom, latest

    folder = Path(run_dir)
    while not folder.exists():
        folder = folder.parent
    newest = latest(run_dir) if Path(run_dir).is_dir() else None
    files = [newest, newest.with_suffix(".replay.npz")] if newest is not None else []
    need = int(1.25 * sum(p.stat().st_size for p in files if p.is_file())) + headroom(folder)
    return shutil.disk_usage(folder).free, need


def expected_disk(cfg: Any) -> int:
    """At most the bytes a running trial of ``cfg`` keeps on disk: its replay file (the filled part of
    the buffer, written beside the previous one for a moment at each checkpoint) with a small margin for
    weights and logs. An upper bound: the action repeat is taken as 1 where the config leaves it to the env."""
    if not cfg.has_section("replay") or not cfg.checkpoint_replay:
        return 64 * 2**20
    env = cfg.env
    repeat = max(1, int(getattr(env, "action_repeat", 0) or 1))
    slots = min(int(cfg.replay.capacity), cfg.frames // repeat + cfg.frames // max(1, repeat * 20) + 1)
    if getattr(env, "from_pixels", hasattr(env, "size")):  # VizDoom, CarRacing, highway: pixels, no such key
        size = int(getattr(env, "size", 84))
        frame = (1 if getattr(env, "grayscale", False) else 3) * size * size
    else:
        frame = 4 * 128  # a state vector (upper bound)
    copies = 2 if cfg.keep_replays == 1 else max(1, cfg.keep_checkpoints) + 1
    return copies * slots * (frame + 64) + 64 * 2**20


# ---------------------------------------------------------------------------- one trial
def execute(sweep_dir: Path, trial: dict[str, Any], action: str, threads: int) -> str:
    """Run one trial in this process; returns ``finished`` or ``interrupted`` (errors propagate)."""
    from visrep import config, rundir
    from visrep.train.dispatch import run

    run_dir = Path(sweep_dir) / trial["id"]
    extra = [f"torch_threads={threads}", "progress=false", *([f"frames={trial['extend']}"] if trial.get("extend")
                                                             else [])]
    if not any(item.startswith("keep_replays=") for item in trial["overrides"]):
        extra.append("keep_replays=1")  # a sweep's retention: the replay only in the newest checkpoint
    if action == "auto":  # a retried Ray task: whatever its run dir holds now
        action = "resume" if has_checkpoint(run_dir) else "restart"
    if action == "resume":
        cfg = rundir.load_run_config(run_dir, extra)
    else:
        cfg = config.load(trial["preset"], [f"run_name={trial['name']}", *trial["overrides"], *extra])
        if run_dir.exists():  # an attempt that died before its first checkpoint: nothing to keep
            shutil.rmtree(run_dir)
        run_dir.mkdir(parents=True, exist_ok=True)
        config.save(cfg, run_dir / "config.yaml")
        rundir.write_json(run_dir / "manifest.json", rundir.manifest(["visrep", "sweep", *trial["overrides"]]))
    result = run(cfg, run_dir, resume=action == "resume")
    return "interrupted" if result.get("stopped") else "finished"


def main(argv: list[str]) -> int:
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    sweep_dir, trial_id, action, threads = Path(argv[0]), argv[1], argv[2], int(argv[3])
    manifest = read_manifest(sweep_dir) or {}
    trial = next((t for t in manifest.get("trials", []) if t["id"] == trial_id), None)
    if trial is None:
        print(f"ConfigError: no trial {trial_id} in {sweep_dir / MANIFEST}", file=sys.stderr)
        return 2
    try:
        status = execute(sweep_dir, trial, action, threads)
    except OSError as err:
        import errno

        if err.errno not in (errno.ENOSPC, errno.EDQUOT):
            raise
        try:  # one line (the log itself may be on the full disk): the scheduler waits for space, then resumes
            print(f"{type(err).__name__}: {err}", file=sys.stderr, flush=True)
        except OSError:
            pass
        return EXIT_DISK_FULL
    return 0 if status == "finished" else EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
