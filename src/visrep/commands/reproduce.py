"""``visrep reproduce STUDY/ITEM --scale quick|paper``: the stages and the report that regenerate a table or
figure, listed with their cost before they start (docs/methods/report.md, "reproduce").

An item (``commands/studies.py``) is one ``visrep sweep`` or a list of stages: ``expert``, ``collect`` and
``pretrain`` run each preset once (``visrep expert|collect|pretrain PRESET ... runs_dir=OUT/<stage>``),
``sweep`` runs presets x seeds x overrides into ``OUT/<stage>/``. An override may name an earlier stage's
output as ``{stage}``: its run dir (expert: holding ``demos/``; pretrain: ``encoder.safetensors``; collect:
``dataset.npz``) or, for a sweep, each grid point's folder ``OUT/<stage>/<trial name>`` (its seeds inside);
a stage with several outputs gives them comma-joined, so a later sweep sweeps over them. Re-running the
same command skips a finished stage (its output exists), resumes a sweep, an unfinished expert or pretraining,
and refuses in one line while an earlier stage is marked failed (``--retry-failed`` runs it again).
Quick scale runs on a CPU; paper scale is the studies' budget. The cost is trials x frames (gradient steps
for imitation runs, epochs for pretraining), and hours where earlier runs logged their speed.
"""

from __future__ import annotations

import argparse
import contextlib
import re
import statistics
import sys
from pathlib import Path

from visrep import config, sweep
from visrep.commands.studies import STUDIES

PLACEHOLDER = re.compile(r"\{([A-Za-z0-9_-]+)\}")
KEEP = ("seed",)  # init_from's own {seed}: left for the run to fill in
MARKERS = {"expert": "demos/card.json", "collect": "dataset.npz", "pretrain": "pretrain.json"}  # a finished run
STATE = "reproduce.json"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("item", nargs="?", default="", help=f"one of: {', '.join(STUDIES)} (none: list them)")
    parser.add_argument("--scale", choices=("quick", "paper"), default="quick")
    parser.add_argument("--out", type=Path, default=None, help="output dir (default: runs/reproduce-<item>-<scale>)")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--runs", type=Path, default=Path("runs"), help="earlier runs to take speeds from")
    parser.add_argument("--dry-run", action="store_true", help="list the plan and its cost, run nothing")
    parser.add_argument("--retry-failed", action="store_true", help="run a failed stage (and failed trials) again")
    parser.add_argument("--extend", type=int, default=0, metavar="FRAMES", help="sweep stages: raise every trial's "
                        "budget to FRAMES, finished trials resumed from their checkpoints (visrep sweep --extend)")
    parser.add_argument("--only", default="", help="sweep stages: run only trials matching these comma-separated "
                        "globs, in order (visrep sweep --only); each sweep stage takes the globs that match its "
                        "trials and a stage that matches none is passed over; the report waits for the rest")


# ---------------------------------------------------------------------------- the plan
def stages_of(item: str, scale: str) -> list[dict]:
    """The item's stages; a one-sweep item is one ``sweep`` stage writing into OUT itself."""
    if item not in STUDIES:
        raise config.ConfigError(f"unknown study item '{item}'{config.close_match_hint(item, STUDIES)}; "
                                 f"choose one of: {', '.join(STUDIES)}")
    spec = STUDIES[item][scale]
    if "stages" in spec:
        return spec["stages"]
    return [{"name": "sweep", "kind": "sweep", "presets": spec["presets"], "seeds": spec["seeds"],
             "overrides": spec["overrides"], "root": True, "keep_replay": spec.get("keep_replay", False)}]


def stage_dir(out: Path, stage: dict) -> Path:
    return Path(out) if stage.get("root") else Path(out) / stage["name"]


def resolve(overrides: list[str], outputs: dict[str, list[str]]) -> list[str]:
    """``{stage}`` in each override -> that earlier stage's output; several outputs are comma-joined (the
    whole value repeated per output: ``init_from={stand}/seed{seed}`` -> ``.../a/seed{seed},.../b/seed{seed}``)."""
    resolved = []
    for item in overrides:
        names = [n for n in dict.fromkeys(PLACEHOLDER.findall(item)) if n not in KEEP]
        unknown = [n for n in names if n not in outputs]
        if unknown:
            raise config.ConfigError(f"override {item!r} names stage '{unknown[0]}', which is not an earlier stage "
                                     f"of this item (earlier: {', '.join(outputs) or 'none'})")
        many = [n for n in names if len(outputs[n]) > 1]
        if len(many) > 1:
            raise config.ConfigError(f"override {item!r} names two stages with several outputs ({', '.join(many)}); "
                                     f"sweep over one per override")
        key, _, value = item.partition("=")
        choices = [{**outputs, many[0]: [one]} for one in outputs[many[0]]] if many else [outputs]
        resolved.append(f"{key}={','.join(_fill(value, chosen) for chosen in choices)}")
    return resolved


def _fill(value: str, outputs: dict[str, list[str]]) -> str:
    """Each ``{stage}`` of ``value`` -> the stage's (first) output; other braces (``{seed}``) stay."""
    return PLACEHOLDER.sub(lambda m: outputs[m.group(1)][0] if m.group(1) in outputs else m.group(0), value)


def shown(name: str, count: int) -> list[str]:
    """Stand-ins for a stage's outputs before it ran (one per output, so a later sweep counts its trials)."""
    return [f"<output of stage {name}>"] if count == 1 else [f"<output {i} of stage {name}>" for i in range(count)]


def plan_stages(item: str, scale: str, out: Path) -> list[dict]:
    """Every stage with its runs, each config built now (a typo fails here, before anything starts):
    ``{"stage": st, "dir": Path, "runs": [...], "outputs": int}``; a run has ``preset``, ``overrides`` and
    ``frames`` (a trial, an expert or a collection) or ``epochs`` (a pretraining)."""
    planned, stand_ins = [], {}
    for st in stages_of(item, scale):
        if st["name"] in stand_ins or st["name"] in KEEP:
            raise config.ConfigError(f"{item}: stage name '{st['name']}' is used twice or reserved; rename it")
        overrides, runs = resolve(st["overrides"], stand_ins), []
        if st["kind"] == "sweep":
            runs = sweep.expand_grid(st["presets"], sweep.parse_seeds(st["seeds"]), overrides)
            for trial in runs:
                cfg = config.load(trial["preset"], trial["overrides"])
                trial["frames"] = cfg.frames
                # kNN indexes the demos once and evaluates: its budget is no gradient step taken
                trial["evaluation_only"] = cfg.paradigm == "imitation" and cfg.agent.name == "knn"
            count = len(dict.fromkeys(t["name"] for t in runs))
        else:
            for preset in st["presets"]:
                cfg = config.load(preset, [*overrides, f"runs_dir={stage_dir(out, st)}"])
                run = {"preset": preset, "overrides": overrides, "run_name": cfg.run_name, "seed": cfg.seed}
                if st["kind"] == "pretrain":
                    run["epochs"] = cfg.pretrain.epochs
                else:
                    run["frames"] = (cfg.collect.episodes * cfg.collect.max_episode_frames
                                     if st["kind"] == "collect" else cfg.frames)
                runs.append(run)
            places = [(r["run_name"], r["seed"]) for r in runs]
            if len(set(places)) != len(places):
                raise config.ConfigError(f"stage '{st['name']}': two presets write the same run dir (run_name, "
                                         f"seed {places}); give each its own run_name")
            count = len(runs)
        stand_ins[st["name"]] = shown(st["name"], count)
        planned.append({"stage": st, "dir": stage_dir(out, st), "runs": runs, "outputs": count})
    return planned


def plan(item: str, scale: str) -> tuple[dict, list[dict]]:
    """The item's scale spec and every run with a frame budget (trials, experts, collections)."""
    out = Path("runs") / f"reproduce-{item.replace('/', '-')}-{scale}"
    trials = [r for p in plan_stages(item, scale, out) for r in p["runs"] if "frames" in r]
    return STUDIES[item][scale], trials


def commands(planned: dict, overrides: list[str], workers: int, retry_failed: bool = False,
             only: str = "", extend: int = 0) -> list[list[str]]:
    """The ``visrep`` argv of a stage: one sweep, or one run per preset."""
    st, where = planned["stage"], str(planned["dir"])
    if st["kind"] == "sweep":
        return [["sweep", *st["presets"], "--seeds", st["seeds"], *overrides, "--out", where, "--workers",
                 str(workers), *(["--retry-failed"] if retry_failed else []), *(["--only", only] if only else []),
                 *(["--extend", str(extend)] if extend else []), *(["--keep-replay"] if st.get("keep_replay") else [])]]
    return [[st["kind"], preset, *overrides, f"runs_dir={where}"] for preset in st["presets"]]


# ---------------------------------------------------------------------------- cost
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


def cost_lines(trials: list[dict], runs: Path, pretraining: tuple[dict, ...] = ()) -> list[str]:
    lines, total_hours, unknown = [], 0.0, []
    for run in pretraining:
        lines.append(f"  {run['preset']}: pretraining, {run['epochs']:g} epochs over its dataset (untimed)")
    evaluated = [t for t in trials if t.get("evaluation_only")]
    for preset in dict.fromkeys(t["preset"] for t in evaluated):
        lines.append(f"  {preset}: {sum(t['preset'] == preset for t in evaluated)} trials, evaluation only")
    trials = [t for t in trials if not t.get("evaluation_only")]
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
    also = f" (+ {len(evaluated)} evaluation only)" if evaluated else ""
    lines.append(f"  total: {len(trials)} trials{also}, {sum(t['frames'] for t in trials)} frames, {known}"
                 + (f"; untimed: {', '.join(unknown)}" if unknown else ""))
    return lines


# ---------------------------------------------------------------------------- running
class _LastLine:
    """stderr that also keeps its last non-empty line: a failed stage's one-line error."""

    def __init__(self, stream):
        self.stream, self.last = stream, ""

    def write(self, text: str) -> int:
        lines = [line.strip() for line in text.splitlines() if line.strip()]
        self.last = lines[-1] if lines else self.last
        return self.stream.write(text)

    def __getattr__(self, name: str):
        return getattr(self.stream, name)


def read_state(out: Path, item: str, scale: str) -> dict:
    import json

    path = Path(out) / STATE
    state = json.loads(path.read_text()) if path.is_file() else {"item": item, "scale": scale, "stages": {}}
    if (state.get("item"), state.get("scale")) != (item, scale):
        raise config.ConfigError(f"{out} holds `visrep reproduce {state.get('item')} --scale {state.get('scale')}`; "
                                 f"give this one another --out")
    return state


def mark(out: Path, state: dict, name: str, status: str, error: str = "") -> None:
    from visrep.rundir import write_json

    state["stages"][name] = {"status": status, "error": error}
    Path(out).mkdir(parents=True, exist_ok=True)
    write_json(Path(out) / STATE, state)


def call(argv: list[str], out: Path, state: dict, name: str) -> tuple[int, str]:
    """``visrep.cli.main(argv)``; a crash marks the stage failed (then propagates)."""
    from visrep import cli

    tee = _LastLine(sys.stderr)
    try:
        with contextlib.redirect_stderr(tee):
            return cli.main(argv), tee.last
    except Exception as err:
        mark(out, state, name, "failed", f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}")
        raise


def finished_run(base: Path, kind: str) -> Path | None:
    """The newest run dir under ``base`` (``<runs_dir>/<run_name>/seed<seed>``) holding the kind's output."""
    done = [d for d in sorted(Path(base).glob("*")) if (d / MARKERS[kind]).exists()]
    return done[-1] if done else None


def only_globs(only: str) -> list[str]:
    return [g.strip() for g in only.split(",") if g.strip()]


def matching(globs: list[str], trials: list[dict]) -> list[str]:
    """The globs of ``--only`` that match a trial id of ``trials``, in their order."""
    from fnmatch import fnmatchcase

    return [g for g in globs if any(fnmatchcase(t["id"], g) for t in trials)]


def check_only(only: str, planned: list[dict]) -> None:
    """Refuse, before anything runs, a ``--only`` glob that can match no trial of the item. A trial id that
    holds an earlier stage's output (``encoder.checkpoint=<output 0 of stage pretrain>``) is known only once
    that stage ran; while the item has such ids a glob is let through, and checked again at the end."""
    trials = [t for p in planned if p["stage"]["kind"] == "sweep" for t in p["runs"]]
    if not only or any("<output" in t["id"] for t in trials):
        return
    for glob in only_globs(only):
        if not matching([glob], trials):
            raise config.ConfigError(f"--only {glob!r} matches no trial of this item; trial ids look like "
                                     f"{trials[0]['id'] if trials else 'name/seed1'}")


def run_stage(planned: dict, outputs: dict[str, list[str]], args, out: Path, state: dict,
              progress: dict | None = None) -> list[str] | None:
    """Run (or skip) one stage; its outputs, or None when it did not finish (failed or stopped). Under
    ``--only`` a sweep stage runs the trials its matching globs pick; when those finished, its outputs are
    returned for the later stages, and ``progress`` gains ``partial`` (the item is not whole yet) and the
    globs that ``matched``."""
    progress = {} if progress is None else progress
    st, where = planned["stage"], planned["dir"]
    overrides = resolve(st["overrides"], outputs)
    if st["kind"] == "sweep":
        trials = sweep.expand_grid(st["presets"], sweep.parse_seeds(st["seeds"]), overrides)
        found = [str(where / name) for name in dict.fromkeys(t["name"] for t in trials)]
        known = {t["id"]: t for t in (sweep.read_manifest(where) or {}).get("trials", [])}
        only, chosen = getattr(args, "only", ""), trials
        picked = matching(only_globs(only), trials)
        progress.setdefault("matched", set()).update(picked)
        extend = getattr(args, "extend", 0)
        if all(known.get(t["id"], {}).get("status") == "finished" and known[t["id"]]["overrides"] == t["overrides"]
               and known[t["id"]].get("frame", 0) >= extend for t in trials):
            print(f"stage {st['name']}: all {len(trials)} trials finished, skipped", file=sys.stderr)
            return found
        if only:
            if not picked:
                progress["partial"] = True
                print(f"stage {st['name']}: no trial matches --only, passed over", file=sys.stderr)
                return found
            only = ",".join(picked)
            chosen = [t for t, _ in sweep.select([(t, "") for t in trials], only)]  # the sweep's own choice
        code, last = call(commands(planned, overrides, args.workers, args.retry_failed, only, extend)[0],
                          out, state, st["name"])
        status = {t["id"]: t.get("status") for t in (sweep.read_manifest(where) or {}).get("trials", [])}
        if code == 0 and all(status.get(t["id"]) == "finished" for t in chosen):
            if all(status.get(t["id"]) == "finished" for t in trials):
                mark(out, state, st["name"], "finished")
            else:
                progress["partial"] = True
            return found
        if code == 2:  # bad input, nothing ran
            mark(out, state, st["name"], "failed", last)
        print(f"visrep reproduce: the sweep did not finish every trial; re-run to resume ({where / sweep.MANIFEST})",
              file=sys.stderr)
        return None
    found = []
    for run, argv in zip(planned["runs"], commands(planned, overrides, args.workers)):
        base = where / run["run_name"] / f"seed{run['seed']}"
        done = finished_run(base, st["kind"])
        if done is None:
            unfinished = [d for d in sorted(base.glob("*")) if sweep.has_checkpoint(d)]
            if st["kind"] in ("pretrain", "expert") and unfinished:  # continue it from its newest checkpoint
                argv = [st["kind"], "--resume", str(unfinished[-1])]
            code, last = call(argv, out, state, st["name"])
            done = finished_run(base, st["kind"])
            if code != 0 or done is None:
                status = "failed" if code != 0 else "stopped"
                mark(out, state, st["name"], status, last if code != 0 else "")
                print(f"visrep reproduce: stage '{st['name']}' {status} ({run['preset']}); "
                      + ("fix it, then re-run with --retry-failed" if code else "re-run to continue"), file=sys.stderr)
                return None
        else:
            print(f"stage {st['name']}: {run['preset']} finished earlier ({done}), skipped", file=sys.stderr)
        found.append(str(done))
    mark(out, state, st["name"], "finished")
    return found


def main(args: argparse.Namespace) -> int:
    from visrep import cli

    if not args.item:
        for name, study in STUDIES.items():
            print(f"{name}: {study['about']}")
        return 0
    out = args.out or Path("runs") / f"reproduce-{args.item.replace('/', '-')}-{args.scale}"
    planned = plan_stages(args.item, args.scale, out)
    study, spec = STUDIES[args.item], STUDIES[args.item][args.scale]
    names = spec.get("report_from") or [p["stage"]["name"] for p in planned if p["stage"]["kind"] == "sweep"]
    by_name = {p["stage"]["name"]: p for p in planned}
    report_argv = ["report", *(str(by_name[n]["dir"]) for n in names), "--out", str(out / "report"),
                   *spec.get("report", study["report"]), "--html", str(out / "report" / "html")] if names else []
    state = read_state(out, args.item, args.scale)
    for p in planned if not args.dry_run else ():  # an earlier failure is refused before anything runs again
        record = state["stages"].get(p["stage"]["name"], {})
        if record.get("status") == "failed" and not args.retry_failed:
            raise config.ConfigError(f"stage '{p['stage']['name']}' failed on an earlier run ({record['error']}); "
                                     f"fix the cause, then re-run with --retry-failed")
    check_only(getattr(args, "only", ""), planned)  # a dry run checks the globs too
    stand_ins = {p["stage"]["name"]: [f"<output of stage {p['stage']['name']}>"] for p in planned}
    listed = [argv for p in planned for argv in commands(p, resolve(p["stage"]["overrides"], stand_ins), args.workers,
                                                         args.retry_failed, getattr(args, "only", ""),
                                                         getattr(args, "extend", 0))]
    print(f"{args.item} ({args.scale}): {study['about']}", file=sys.stderr)
    print("\n".join([*(("will run: " if i == 0 else "then:     ") + "visrep " + " ".join(argv)
                       for i, argv in enumerate([*listed, *([report_argv] if report_argv else [])])), "cost:",
                     *cost_lines([r for p in planned for r in p["runs"] if "frames" in r], args.runs,
                                 tuple(r for p in planned for r in p["runs"] if "epochs" in r))]), file=sys.stderr)
    if args.dry_run:
        return 0
    outputs: dict[str, list[str]] = {}
    progress: dict = {}
    for p in planned:
        found = run_stage(p, outputs, args, out, state, progress)
        if found is None:
            return 1
        outputs[p["stage"]["name"]] = found
    unmatched = [g for g in only_globs(getattr(args, "only", "")) if g not in progress.get("matched", set())]
    if unmatched:
        raise config.ConfigError(f"--only {unmatched[0]!r} matched no trial of this item (see `visrep sweep "
                                 f"--status` in its stage dirs for the trial ids)")
    if progress.get("partial"):
        print(f"visrep reproduce: --only ran part of {args.item}; the report waits for the rest (re-run without "
              f"--only)", file=sys.stderr)
        return 0
    return cli.main(report_argv) if report_argv else 0  # an item of runs only (no sweep): nothing to report
