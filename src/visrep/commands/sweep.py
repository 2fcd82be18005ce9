"""``visrep sweep PRESET... --seeds 1-5 [key=v1,v2 ...] [--out DIR] [--workers N] [--backend local|ray]``.

Expands the grid (``visrep.sweep``), validates every trial's config before anything runs, then runs the
trials on N local worker processes (torch threads split between them) or as Ray tasks with resources per
trial, with a live table of trials (frames / ETA). Re-running the same command resumes the sweep.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from visrep import sweep


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("presets", nargs="+", help="presets, then key=v1,v2 overrides (a comma sweeps a key)")
    parser.add_argument("--seeds", default="1", help="seeds: 1-5, 1,3,7 or 1-3,9 (default: 1)")
    parser.add_argument("--out", type=Path, default=None, help="sweep dir (default: runs/sweep-<presets>)")
    parser.add_argument("--workers", type=int, default=1, help="trials at once (default: 1)")
    parser.add_argument("--backend", choices=("local", "ray"), default="local")
    parser.add_argument("--address", default="", help="Ray cluster address (default: start a local Ray)")
    parser.add_argument("--gpus-per-trial", type=float, default=0.0, help="Ray: GPU fraction per trial")
    parser.add_argument("--retry-failed", action="store_true", help="run failed trials again")
    parser.add_argument("--only", default="", help="run only trials whose id matches these comma-separated globs, "
                        "in their order (e.g. 'aic-*/seed4,sac-*')")
    parser.add_argument("--poll", type=float, default=1.0, help=argparse.SUPPRESS)
    # `visrep sweep debug --seeds 1-5 agent.augment=shift,crop`: overrides may follow the options
    parser.parse_args = lambda args=None, namespace=None: argparse.ArgumentParser.parse_intermixed_args(
        parser, args, namespace)


def main(args: argparse.Namespace) -> int:
    from visrep import config

    presets = [p for p in args.presets if "=" not in p]
    overrides = [p for p in args.presets if "=" in p]
    if args.workers < 1:
        raise config.ConfigError(f"--workers {args.workers}: give at least 1")
    trials = sweep.expand_grid(presets, sweep.parse_seeds(args.seeds), overrides)
    sweep_dir = args.out or Path("runs") / ("sweep-" + "-".join(p.replace("/", "-") for p in presets))
    manifest = sweep.merge_manifest(sweep.read_manifest(sweep_dir), trials,
                                    ["visrep", "sweep", *sys.argv[2:]])
    share = sweep.thread_share(args.workers, os.cpu_count() or 1)
    for trial in manifest["trials"]:  # a typo fails here, in one line, before any trial starts
        cfg = config.load(trial["preset"], trial["overrides"])
        trial["frames"] = cfg.frames
        trial["threads"] = sweep.trial_threads(trial, share, cfg.torch_threads)
    for trial in manifest["trials"]:  # two workers in one run dir would interleave its checkpoints
        if sweep.live_worker(trial):
            raise config.ConfigError(f"trial {trial['id']} is still running in pid {trial['pid']} (a worker of an "
                                     f"earlier sweep); wait for it or stop it (kill {trial['pid']}), then re-run")
    actions = sweep.plan(manifest["trials"], sweep_dir, args.retry_failed)
    table = LiveTable(manifest["trials"])
    for trial, action in actions:
        if action == "skip" and trial["status"] == "failed":
            print(f"failed (not retried; --retry-failed runs it): {trial['id']}: {trial['error']}", file=sys.stderr)
    sweep.write_manifest(sweep_dir, manifest)
    selected = sweep.select(actions, getattr(args, "only", ""))
    todo = [(t, a) for t, a in selected if a != "skip"]
    print(f"sweep {sweep_dir}: {len(manifest['trials'])} trials, {len(todo)} to run "
          f"({sum(a == 'resume' for _, a in todo)} resumed), backend {args.backend}", file=sys.stderr)
    if args.backend == "ray":
        run_ray(sweep_dir, manifest, todo, args.address, args.gpus_per_trial, table, args.poll)
    else:
        run_local(sweep_dir, manifest, todo, args.workers, table, poll=args.poll)
    table.close()
    counts = {s: sum(t["status"] == s for t in manifest["trials"]) for s in sweep.STATUSES}
    summary = ", ".join(f"{n} {s}" for s, n in counts.items() if n)
    print(f"sweep: {summary}; manifest {sweep_dir / sweep.MANIFEST}", file=sys.stderr)
    return 0 if all(t["status"] == "finished" for t, _ in selected) else 1


# ---------------------------------------------------------------------------- outcomes
def record_exit(trial: dict[str, Any], code: int, log: Path) -> None:
    """A worker's exit code -> the trial's status: 0 finished; stopped or killed by a signal: interrupted
    (its checkpoints are whole, so it resumes); anything else failed, with the log's last line."""
    if code == 0:
        trial.update(status="finished", error="")
    elif code == sweep.EXIT_INTERRUPTED or code < 0:
        trial.update(status="interrupted", error=f"killed by signal {-code}" if code < 0 else "stopped")
    else:
        trial.update(status="failed", error=sweep.last_error_line(log) or f"exit code {code}")
    trial.pop("pid", None)


def launch_process(sweep_dir: Path, trial: dict[str, Any], action: str) -> subprocess.Popen:
    log = sweep.log_path(sweep_dir, trial)
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "ab") as out:
        return subprocess.Popen([sys.executable, "-m", "visrep.sweep", str(sweep_dir), trial["id"], action,
                                 str(trial.get("threads", 1))], stdout=out, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL)


def start(trial: dict[str, Any], pid: int | None = None) -> None:
    trial.update(status="running", error="", attempts=trial.get("attempts", 0) + 1, started=time.time())
    if pid is not None:
        trial["pid"] = pid


def run_local(sweep_dir: Path, manifest: dict, todo: list[tuple[dict, str]], workers: int, table: LiveTable,
              launch=launch_process, poll: float = 1.0) -> None:
    """Up to ``workers`` trials at once, each in its own process; only this process writes the manifest."""
    queue, running = list(todo), {}
    try:
        while queue or running:
            while queue and len(running) < workers:
                trial, action = queue.pop(0)
                proc = launch(sweep_dir, trial, action)
                start(trial, proc.pid)
                running[trial["id"]] = (proc, trial)
                sweep.write_manifest(sweep_dir, manifest)
            for key, (proc, trial) in list(running.items()):
                trial["frame"] = sweep.current_frame(Path(sweep_dir) / trial["id"])
                code = proc.poll()
                if code is not None:
                    record_exit(trial, code, sweep.log_path(sweep_dir, trial))
                    del running[key]
                    sweep.write_manifest(sweep_dir, manifest)
            table.update()
            if running:
                time.sleep(poll)
    except KeyboardInterrupt:  # workers checkpoint at their next safe point on SIGTERM, then exit
        for proc, _ in running.values():
            proc.send_signal(signal.SIGTERM)
        for proc, trial in running.values():
            record_exit(trial, proc.wait(), sweep.log_path(sweep_dir, trial))
        sweep.write_manifest(sweep_dir, manifest)
        raise


# ---------------------------------------------------------------------------- Ray
def ray_trial(sweep_dir: str, trial: dict[str, Any], action: str) -> tuple[str, str]:
    """One trial inside a Ray worker, its output in the trial's log; returns (status, error line)."""
    import contextlib
    import traceback

    log = sweep.log_path(Path(sweep_dir), trial)
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "a") as out, contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
        try:
            return sweep.execute(Path(sweep_dir), trial, action, trial.get("threads", 1)), ""
        except Exception as err:  # noqa: BLE001 - a trial's failure is recorded, the sweep goes on
            traceback.print_exc()
            return "failed", f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"


def run_ray(sweep_dir: Path, manifest: dict, todo: list[tuple[dict, str]], address: str, gpus: float,
            table: LiveTable, poll: float = 1.0) -> None:
    """Each trial a Ray task with ``num_cpus`` = its torch threads and ``num_gpus`` = ``gpus``. On a
    cluster the sweep dir must be on storage every node shares."""
    try:
        import ray
    except ImportError:
        raise ImportError("the Ray backend needs: pip install 'visrep[ray]'") from None
    started = not ray.is_initialized()
    if started:
        ray.init(address=address or None, include_dashboard=False, log_to_driver=False,
                 **({} if address else {"num_cpus": os.cpu_count()}))
    try:
        refs = {}
        for trial, action in todo:
            task = ray.remote(ray_trial).options(num_cpus=trial.get("threads", 1), num_gpus=gpus, max_retries=0)
            refs[task.remote(str(Path(sweep_dir).resolve()), trial, action)] = trial
            start(trial)
        sweep.write_manifest(sweep_dir, manifest)
        while refs:
            done, _ = ray.wait(list(refs), num_returns=1, timeout=poll)
            for ref in done:
                trial = refs.pop(ref)
                status, error = ray.get(ref)
                trial.update(status=status, error=error)
                sweep.write_manifest(sweep_dir, manifest)
            for trial in refs.values():
                trial["frame"] = sweep.current_frame(Path(sweep_dir) / trial["id"])
            table.update()
    finally:
        if started:
            ray.shutdown()


# ---------------------------------------------------------------------------- live table
class LiveTable:
    """Trials with status, frames and ETA: a rich live table on a terminal, a line per change elsewhere."""

    def __init__(self, trials: list[dict[str, Any]]):
        self.trials, self.seen, self.live, self.rates = trials, {}, None, {}
        if sys.stderr.isatty():
            try:
                from rich.console import Console
                from rich.live import Live

                self.live = Live(self.render(), console=Console(stderr=True), refresh_per_second=2)
                self.live.start()
            except ImportError:
                self.live = None

    def eta(self, trial: dict[str, Any]) -> str:
        if trial["status"] != "running" or not trial.get("frame"):
            return ""
        first = self.rates.setdefault(trial["id"], (time.time(), trial["frame"]))
        fps = (trial["frame"] - first[1]) / max(time.time() - first[0], 1e-6)
        return f"{(trial.get('frames', 0) - trial['frame']) / fps:.0f} s" if fps > 0 else ""

    def render(self):
        from rich.table import Table

        table = Table("trial", "status", "frames", "ETA", "error")
        for trial in self.trials:
            table.add_row(trial["id"], trial["status"], f"{trial.get('frame', 0)}/{trial.get('frames', '?')}",
                          self.eta(trial), trial.get("error", ""))
        return table

    def update(self) -> None:
        if self.live is not None:
            self.live.update(self.render())
            return
        for trial in self.trials:
            if self.seen.get(trial["id"]) != trial["status"]:
                self.seen[trial["id"]] = trial["status"]
                error = f": {trial['error']}" if trial.get("error") else ""
                print(f"{trial['id']}: {trial['status']}{error}", file=sys.stderr)

    def close(self) -> None:
        if self.live is not None:
            self.live.stop()
        else:
            self.update()
