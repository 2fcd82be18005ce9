"""``visrep sweep PRESET... --seeds 1-5 [key=v1,v2 ...] [--out DIR] [--workers N] [--backend local|ray]``.

Expands the grid (``visrep.sweep``), validates every trial's config before anything runs, then runs the
trials on N local worker processes (torch threads split between them) or as Ray tasks with resources per
trial, with a live table of trials (frames / ETA). Re-running the same command resumes the sweep.
"""

from __future__ import annotations

import argparse
import errno
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from visrep import sweep


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("presets", nargs="*", help="presets, then key=v1,v2 overrides (a comma sweeps a key)")
    parser.add_argument("--seeds", default="1", help="seeds: 1-5, 1,3,7 or 1-3,9 (default: 1)")
    parser.add_argument("--out", type=Path, default=None, help="sweep dir (default: runs/sweep-<presets>)")
    parser.add_argument("--workers", type=int, default=1, help="trials at once (default: 1)")
    parser.add_argument("--backend", choices=("local", "ray"), default="local")
    parser.add_argument("--address", default="", help="Ray cluster address (default: start a local Ray)")
    parser.add_argument("--gpus-per-trial", type=float, default=0.0, help="Ray: GPU fraction per trial")
    parser.add_argument("--retry-failed", action="store_true", help="run failed trials again")
    parser.add_argument("--retries", type=int, default=2, help="retry a trial that died (killed, out of memory, "
                        "node lost, disk full) from its newest checkpoint up to N times (default: 2)")
    parser.add_argument("--retry-delay", type=float, default=30.0,
                        help="seconds before a retry, doubling with each failure in a row (default: 30)")
    parser.add_argument("--keep-replay", action="store_true",
                        help="keep a finished trial's replay files (default: dropped, the weights stay)")
    parser.add_argument("--status", type=Path, default=None, metavar="DIR",
                        help="print the live table of the sweep in DIR (from its manifest) and exit")
    parser.add_argument("--only", default="", help="run only trials whose id matches these comma-separated globs, "
                        "in their order (e.g. 'aic-*/seed4,sac-*')")
    parser.add_argument("--extend", type=int, default=0, metavar="FRAMES",
                        help="raise the budget of every trial (with --only: of the trials it picks) to FRAMES: "
                        "finished trials resume from their newest checkpoint (off-policy ones need the replay "
                        "the first run kept: --keep-replay)")
    parser.add_argument("--poll", type=float, default=1.0, help=argparse.SUPPRESS)
    # `visrep sweep debug --seeds 1-5 agent.augment=shift,crop`: overrides may follow the options
    parser.parse_args = lambda args=None, namespace=None: argparse.ArgumentParser.parse_intermixed_args(
        parser, args, namespace)


def main(args: argparse.Namespace) -> int:
    from visrep import config

    if args.status is not None:
        return print_status(args.status)
    presets = [p for p in args.presets if "=" not in p]
    overrides = [p for p in args.presets if "=" in p]
    if not presets:
        raise config.ConfigError("give the presets to sweep (e.g. visrep sweep debug --seeds 1-3), or --status DIR")
    if args.workers < 1:
        raise config.ConfigError(f"--workers {args.workers}: give at least 1")
    if args.retries < 0:
        raise config.ConfigError(f"--retries {args.retries}: give 0 (no retries) or more")
    trials = sweep.expand_grid(presets, sweep.parse_seeds(args.seeds), overrides)
    sweep_dir = args.out or Path("runs") / ("sweep-" + "-".join(p.replace("/", "-") for p in presets))
    manifest = sweep.merge_manifest(sweep.read_manifest(sweep_dir), trials,
                                    ["visrep", "sweep", *sys.argv[2:]])
    share = sweep.thread_share(args.workers, os.cpu_count() or 1)
    disk = {}
    if args.extend < 0:
        raise config.ConfigError(f"--extend {args.extend}: give the frame budget to extend the trials to")
    # --extend raises the trials --only picks (every trial without --only)
    extended = {t["id"] for t, _ in sweep.select([(t, "") for t in manifest["trials"]], getattr(args, "only", ""))}
    for trial in manifest["trials"]:  # a typo fails here, in one line, before any trial starts
        cfg = config.load(trial["preset"], trial["overrides"])
        if args.extend and trial["id"] in extended:
            sweep.extend_trial(trial, cfg.frames, args.extend)
        trial["frames"] = max(cfg.frames, trial.get("extend", 0))
        trial["threads"] = sweep.trial_threads(trial, share, cfg.torch_threads)
        disk[trial["id"]] = sweep.expected_disk(cfg.replace(keep_replays=cfg.keep_replays or 1))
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
    print(disk_line(sweep_dir, [disk[t["id"]] for t, _ in todo], args.workers, args.keep_replay), file=sys.stderr)
    policy = Policy(args.retries, args.retry_delay, args.keep_replay)
    try:
        if args.backend == "ray":
            run_ray(sweep_dir, manifest, todo, args.address, args.gpus_per_trial, table, args.poll, policy)
        else:
            run_local(sweep_dir, manifest, todo, args.workers, table, poll=args.poll, policy=policy)
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: the workers have checkpointed and are recorded interrupted
        table.close()
        print(f"sweep: stopped; the running trials checkpointed and are marked interrupted; re-run the same "
              f"command to resume ({sweep_dir / sweep.MANIFEST})", file=sys.stderr)
        return 130
    table.close()
    counts = {s: sum(t["status"] == s for t in manifest["trials"]) for s in sweep.STATUSES}
    summary = ", ".join(f"{n} {s}" for s, n in counts.items() if n)
    print(f"sweep: {summary}; manifest {sweep_dir / sweep.MANIFEST}", file=sys.stderr)
    return 0 if all(t["status"] == "finished" for t, _ in selected) else 1


# ---------------------------------------------------------------------------- outcomes
class Policy:
    """What the scheduler does with a trial that ended: retry it (``retries``, after ``delay`` seconds
    doubling with each failure in a row) and drop a finished trial's replay files (unless ``keep_replay``)."""

    def __init__(self, retries: int = 0, delay: float = 30.0, keep_replay: bool = True):
        self.retries, self.delay, self.keep_replay = int(retries), float(delay), bool(keep_replay)


def cause_of(code: int, log: Path) -> str:
    """Why a worker ended, in one line: ``""`` (finished), the signal that killed it, or its log's last line."""
    if code == 0:
        return ""
    if code < 0:
        return f"killed by signal {-code}"
    if code == sweep.EXIT_INTERRUPTED:
        return "stopped"
    return sweep.last_error_line(log) or f"exit code {code}"


def record_exit(trial: dict[str, Any], code: int, log: Path, sweep_dir: Path | None = None,
                policy: Policy | None = None) -> float | None:
    """A worker's exit code -> the trial's status; returns the delay before a retry, or None for none.

    0: finished (its replay files dropped unless the policy keeps them). Stopped (SIGTERM / SIGINT):
    interrupted, never retried (someone asked it to stop). Killed by a signal (SIGKILL, the OOM killer),
    a full disk or an error: retried while the policy allows and the failure is not a repeat without
    progress; then a kill or a full disk is left ``interrupted`` (a re-run resumes it), an error ``failed``
    with the log's last line.
    """
    policy = policy or Policy()
    cause = cause_of(code, log)
    run_dir = Path(sweep_dir) / trial["id"] if sweep_dir is not None else None
    full = code == sweep.EXIT_DISK_FULL
    if code not in (0, sweep.EXIT_INTERRUPTED) and run_dir is not None:
        free, need = sweep.room(run_dir)
        if full or free < need:  # a worker on a full disk may not even get its log line out
            from visrep.errors import mib

            cause, full = f"disk full ({mib(free)} free, ~{mib(need)} needed)", True
    end = sweep.checkpoint_frame(run_dir) if run_dir is not None else 0
    sweep.note_attempt(trial, cause, trial.get("from_frame", 0), end)
    trial.pop("pid", None)
    trial.pop("host", None)
    if code == 0:
        trial.update(status="finished", error="")
        if run_dir is not None and not policy.keep_replay:
            from visrep.checkpoint import drop_replays

            trial["replay_dropped_bytes"] = drop_replays(run_dir)
        return None
    resumable = code < 0 or code == sweep.EXIT_INTERRUPTED or full
    trial.update(status="interrupted" if resumable else "failed", error=cause)
    if code == sweep.EXIT_INTERRUPTED:
        return None
    if full:  # not the trial's fault: no retry spent; the scheduler starts it again once there is room
        verdict = sweep.retry_verdict(trial, 1)
        if verdict == "retry":
            trial.update(status="pending", error=f"{cause}; resumes once there is room")
            return 0.0
        trial.update(status="failed", error=f"{cause} ({verdict}, with room at its start)")
        return None
    verdict = sweep.retry_verdict(trial, trial.get("retries_left", 0))
    if verdict != "retry":
        if policy.retries and verdict == "failed the same way twice":
            trial.update(status="failed", error=f"{cause} ({verdict})")
        return None
    trial["retries_left"] = trial.get("retries_left", 0) - 1
    trial.update(status="pending", error=f"{cause} (retry {policy.retries - trial['retries_left']} of "
                                         f"{policy.retries})")
    return sweep.retry_delay(trial, policy.delay)


def launch_process(sweep_dir: Path, trial: dict[str, Any], action: str) -> subprocess.Popen:
    log = sweep.log_path(sweep_dir, trial)
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "ab") as out:
        return subprocess.Popen([sys.executable, "-m", "visrep.sweep", str(sweep_dir), trial["id"], action,
                                 str(trial.get("threads", 1))], stdout=out, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL)


def start(trial: dict[str, Any], pid: int | None = None, sweep_dir: Path | None = None) -> None:
    trial.update(status="running", error=trial.get("error", "") if trial.get("history") else "",
                 attempts=trial.get("attempts", 0) + 1, started=time.time())
    trial["from_frame"] = sweep.checkpoint_frame(Path(sweep_dir) / trial["id"]) if sweep_dir is not None else 0
    if pid is not None:
        trial.update(pid=pid, host=socket.gethostname())  # --status tells a dead worker from a live one


class ManifestWriter:
    """Writes the manifest, surviving a full disk: a write that fails for lack of space is reported once
    and tried again at the next change (the scheduler's own state is the truth meanwhile)."""

    def __init__(self, sweep_dir: Path, manifest: dict):
        self.sweep_dir, self.manifest, self.failing = sweep_dir, manifest, False

    def __call__(self) -> None:
        try:
            sweep.write_manifest(self.sweep_dir, self.manifest)
        except OSError as err:
            if err.errno not in (errno.ENOSPC, errno.EDQUOT):
                raise
            if not self.failing:
                print(f"sweep: cannot write {self.sweep_dir / sweep.MANIFEST} ({err.strerror}); the sweep goes on "
                      "and writes it once there is space", file=sys.stderr)
            self.failing = True
            return
        self.failing = False


def run_local(sweep_dir: Path, manifest: dict, todo: list[tuple[dict, str]], workers: int, table: LiveTable,
              launch=launch_process, poll: float = 1.0, policy: Policy | None = None) -> None:
    """Up to ``workers`` trials at once, each in its own process; only this process writes the manifest.
    A trial that dies is queued again (resumed from its newest checkpoint) as ``policy`` allows."""
    policy = policy or Policy()
    write = ManifestWriter(sweep_dir, manifest)
    queue = [(trial, action, 0.0) for trial, action in todo]
    for trial, _, _ in queue:
        trial["retries_left"] = policy.retries
    running: dict[str, tuple[Any, dict]] = {}
    waiting_for_space = False
    handlers = _stop_on_signals()  # SIGTERM as SIGINT, and SIGINT even where a background shell ignored it
    try:
        while queue or running:
            ready = [item for item in queue if item[2] <= time.time()]
            while ready and len(running) < workers:
                item = ready.pop(0)
                free, need = sweep.room(Path(sweep_dir) / item[0]["id"])
                if free < need:  # a full disk: nothing starts until there is room (said once)
                    if not waiting_for_space:
                        from visrep.errors import mib

                        print(f"sweep: waiting for disk space ({mib(free)} free in {sweep_dir}, {item[0]['id']} "
                              f"needs ~{mib(need)}); trials go on once there is room", file=sys.stderr)
                    waiting_for_space = True
                    break
                waiting_for_space = False
                queue.remove(item)
                trial, action, _ = item
                proc = launch(sweep_dir, trial, action)
                start(trial, proc.pid, sweep_dir)
                running[trial["id"]] = (proc, trial)
                write()
            for key, (proc, trial) in list(running.items()):
                trial["frame"] = sweep.current_frame(Path(sweep_dir) / trial["id"])
                code = proc.poll()
                if code is not None:
                    delay = record_exit(trial, code, sweep.log_path(sweep_dir, trial), sweep_dir, policy)
                    del running[key]
                    if delay is not None:
                        action = "resume" if sweep.has_checkpoint(Path(sweep_dir) / trial["id"]) else "restart"
                        queue.append((trial, action, time.time() + delay))
                    write()
            table.update()
            if running or queue:
                time.sleep(poll)
    except KeyboardInterrupt:  # workers checkpoint at their next safe point on SIGTERM, then exit
        for proc, _ in running.values():
            proc.send_signal(signal.SIGTERM)
        for proc, trial in running.values():
            record_exit(trial, proc.wait(), sweep.log_path(sweep_dir, trial), sweep_dir, Policy(0, 0, True))
        write()
        raise
    finally:
        for signum, handler in handlers.items():
            signal.signal(signum, handler)


def _stop_on_signals() -> dict:
    """Make SIGTERM (``kill``, a job scheduler, systemd) stop the sweep as Ctrl-C does, and SIGINT do so
    even when the sweep was started from a background shell (which sets SIGINT to ignored): the
    scheduler asks its workers to checkpoint and records them as interrupted. Returns the previous
    handlers (none outside the main thread, where signals cannot be set)."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        return {}

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    return {signum: signal.signal(signum, interrupt) for signum in (signal.SIGTERM, signal.SIGINT)}


# ---------------------------------------------------------------------------- Ray
def ray_trial(sweep_dir: str, trial: dict[str, Any], action: str) -> tuple[str, str]:
    """One trial inside a Ray worker, its output in the trial's log; returns (status, error line).

    A task Ray retries after its worker or node died runs this again with ``action`` ``auto``: it resumes
    from the newest checkpoint the lost attempt left on the shared sweep dir. Each start is a line of
    ``logs/<trial>.attempts`` (the node it ran on), which the scheduler counts.
    """
    import contextlib
    import socket
    import traceback

    log = sweep.log_path(Path(sweep_dir), trial)
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log.with_suffix(".attempts"), "a") as attempts:
        attempts.write(f"{time.time():.1f} {socket.gethostname()} pid {os.getpid()}\n")
    with open(log, "a") as out, contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
        try:
            return sweep.execute(Path(sweep_dir), trial, action, trial.get("threads", 1)), ""
        except Exception as err:  # noqa: BLE001 - a trial's failure is recorded, the sweep goes on
            traceback.print_exc()
            line = f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"
            full = isinstance(err, OSError) and err.errno in (errno.ENOSPC, errno.EDQUOT)
            return ("disk_full" if full else "failed"), line


def shared_check(sweep_dir: Path, probe_path=None) -> None:
    """Refuse a sweep dir that a Ray node cannot see: a token written here must be readable from a task
    pinned to each alive node (trials resume from checkpoints there, on whichever node runs them).
    ``probe_path`` (tests) maps the token to the path the nodes look for."""
    import ray
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    token = Path(sweep_dir).resolve() / f".visible-{os.getpid()}-{time.time_ns()}"
    token.write_text("visrep sweep: shared-storage check\n")

    def sees(path: str) -> tuple[bool, str]:
        import socket

        return Path(path).is_file(), socket.gethostname()

    try:
        nodes = [n for n in ray.nodes() if n.get("Alive") and n.get("Resources", {}).get("CPU", 0) > 0]
        probe = ray.remote(sees)
        refs = {probe.options(num_cpus=0, scheduling_strategy=NodeAffinitySchedulingStrategy(n["NodeID"], soft=False))
                .remote(str(probe_path(token) if probe_path else token)): n for n in nodes}
        for ref, node in refs.items():
            seen, host = ray.get(ref, timeout=120)
            if not seen:
                raise config_error(f"sweep dir {Path(sweep_dir).resolve()} is not visible from Ray node "
                                   f"{node.get('NodeManagerAddress', '?')} ({host}); put --out on storage every "
                                   "node shares (NFS, a cluster file system) and run again")
    finally:
        token.unlink(missing_ok=True)


def config_error(message: str) -> Exception:
    from visrep.config import ConfigError

    return ConfigError(message)


def attempts_started(sweep_dir: Path, trial: dict[str, Any]) -> int:
    path = sweep.log_path(sweep_dir, trial).with_suffix(".attempts")
    return len(path.read_text().splitlines()) if path.is_file() else 0


def run_ray(sweep_dir: Path, manifest: dict, todo: list[tuple[dict, str]], address: str, gpus: float,
            table: LiveTable, poll: float = 1.0, policy: Policy | None = None) -> None:
    """Each trial a Ray task with ``num_cpus`` = its torch threads and ``num_gpus`` = ``gpus``. On a
    cluster the sweep dir must be on storage every node shares (checked first, ``shared_check``).

    A task whose worker or node is lost is re-run by Ray (``max_retries`` = the policy's retries) and
    resumes from its newest checkpoint; a trial that fails (an error, a full disk) is submitted again by
    this scheduler as ``record_exit`` decides for local workers."""
    try:
        import ray
    except ImportError:
        raise ImportError("the Ray backend needs: pip install 'visrep[ray]'") from None
    policy = policy or Policy()
    write = ManifestWriter(sweep_dir, manifest)
    started = not ray.is_initialized()
    if started:
        ray.init(address=address or None, include_dashboard=False, log_to_driver=False,
                 **({} if address else {"num_cpus": os.cpu_count()}))
    try:
        shared_check(sweep_dir)
        where = str(Path(sweep_dir).resolve())
        task = ray.remote(ray_trial)
        refs, waiting = {}, []

        def submit(trial: dict[str, Any]) -> None:
            options = task.options(num_cpus=trial.get("threads", 1), num_gpus=gpus, max_retries=policy.retries,
                                   retry_exceptions=False)
            refs[options.remote(where, trial, "auto")] = trial
            start(trial, sweep_dir=sweep_dir)
            trial["starts_before"] = attempts_started(sweep_dir, trial)

        for trial, _ in todo:
            trial["retries_left"] = policy.retries
            submit(trial)
        write()
        while refs or waiting:
            for item in [w for w in waiting if w[1] <= time.time()]:
                free, need = sweep.room(Path(sweep_dir) / item[0]["id"])
                if free < need:  # a full disk: resubmitted once there is room
                    continue
                waiting.remove(item)
                submit(item[0])
                write()
            done, _ = ray.wait(list(refs), num_returns=1, timeout=poll) if refs else ([], [])
            for ref in done:
                trial = refs.pop(ref)
                try:
                    status, error = ray.get(ref)
                except Exception as err:  # noqa: BLE001 - Ray gave up on the task (its retries spent)
                    status, error = "lost", f"ray: {type(err).__name__}"
                lost = attempts_started(sweep_dir, trial) - trial.pop("starts_before", 0) - 1
                for _ in range(max(0, lost)):  # Ray ran the task again after losing its worker or node
                    sweep.note_attempt(trial, "worker or node lost; Ray ran it again", trial.get("from_frame", 0),
                                       trial.get("from_frame", 0))
                    trial["attempts"] += 1
                code = {"finished": 0, "interrupted": sweep.EXIT_INTERRUPTED, "disk_full": sweep.EXIT_DISK_FULL,
                        "lost": -9}.get(status, sweep.EXIT_ERROR)
                log = sweep.log_path(sweep_dir, trial)
                if code == sweep.EXIT_ERROR or code == sweep.EXIT_DISK_FULL:  # the worker's own last line
                    with open(log, "a") as out:
                        out.write(error + "\n")
                delay = record_exit(trial, code, log, sweep_dir, policy)
                if code == -9:
                    trial["error"] = error
                if delay is not None:
                    waiting.append((trial, time.time() + delay))
                write()
            for trial in refs.values():
                trial["frame"] = sweep.current_frame(Path(sweep_dir) / trial["id"])
            table.update()
            if not refs and waiting:
                time.sleep(poll)
    finally:
        if started:
            ray.shutdown()


# ---------------------------------------------------------------------------- disk and status
def disk_line(sweep_dir: Path, needs: list[int], workers: int, keep_replay: bool) -> str:
    """What the trials to run will keep on disk, beside what is free (an estimate, stated as one)."""
    import shutil

    from visrep.errors import mib

    if not needs:
        return "disk: nothing to run"
    folder = Path(sweep_dir)
    while not folder.exists():
        folder = folder.parent
    free = shutil.disk_usage(folder).free
    at_once = sum(sorted(needs, reverse=True)[:workers])
    left = sum(needs) if keep_replay else 0
    line = (f"disk: up to ~{mib(max(needs))} per running trial (replay + checkpoint), ~{mib(at_once)} with {workers} "
            "at "
            f"once; finished trials {'keep theirs: ~' + mib(left) + ' in all' if keep_replay else 'drop their replay'}"
            f"; {mib(free)} free on {folder}")
    if max(at_once, left) > free:
        line += " -- NOT ENOUGH: free space, lower replay.capacity or use fewer --workers"
    return line


def status_rows(sweep_dir: Path) -> list[dict[str, str]]:
    """One row per trial of the sweep in ``sweep_dir``: status, frames, ETA, last eval return, attempts,
    error; read from the manifest and each run dir, so it works from any shell while the sweep runs."""
    from visrep.log import read_csv

    manifest = sweep.read_manifest(Path(sweep_dir))
    if manifest is None:
        raise config_error(f"{Path(sweep_dir) / sweep.MANIFEST} not found; give the --out dir of a sweep")
    rows = []
    for trial in manifest["trials"]:
        run_dir = Path(sweep_dir) / trial["id"]
        frame, total = sweep.current_frame(run_dir), int(trial.get("frames", 0) or 0)
        eta, last, status, error = "", "", trial["status"], trial.get("error", "")
        here = trial.get("host", socket.gethostname()) == socket.gethostname()  # no host: an older local sweep's
        if status == "running" and trial.get("pid") and here and not sweep.live_worker(trial):
            # its scheduler and worker died without a word (a reboot, kill -9): no ETA, and what to do
            status, error = "stopped", (f"no live worker (pid {trial['pid']} on this host); re-run the sweep "
                                        "command to resume it")
        elif status == "running" and trial.get("started") and frame > int(trial.get("from_frame", 0) or 0):
            # the attempt's own wall-clock rate: updates, evaluations and stages included (a train row's fps
            # is the env's speed between two rows, which an alternating run's collection stages overstate)
            fps = (frame - int(trial.get("from_frame", 0) or 0)) / max(time.time() - float(trial["started"]), 1e-6)
            eta = f"{(total - frame) / fps / 60:.0f} min" if total > frame else ""
        elif (run_dir / "train.csv").is_file() and trial["status"] in ("running", "pending", "interrupted"):
            speeds = [float(r["fps"]) for r in read_csv(run_dir / "train.csv")[-5:] if r.get("fps") not in (None, "")]
            fps = sum(speeds) / len(speeds) if speeds else 0.0
            eta = f"{(total - frame) / fps / 60:.0f} min" if fps > 0 and total > frame else ""
        if (run_dir / "eval.csv").is_file():
            evals = read_csv(run_dir / "eval.csv")
            last = f"{float(evals[-1]['return_mean']):.1f} @ {evals[-1]['frame']}" if evals else ""
        rows.append({"trial": trial["id"], "status": status, "frames": f"{frame}/{total or '?'}",
                     "ETA": eta, "last eval": last, "attempts": str(trial.get("attempts", 0)), "error": error})
    return rows


def print_status(sweep_dir: Path) -> int:
    rows = status_rows(sweep_dir)
    counts: dict[str, int] = {}
    for row in rows:
        counts[row["status"]] = counts.get(row["status"], 0) + 1
    try:
        from rich.console import Console
        from rich.table import Table

        table = Table(*rows[0].keys()) if rows else Table("trial")
        for row in rows:
            table.add_row(*row.values())
        Console(width=200).print(table)
    except ImportError:
        for row in rows:
            print("  ".join(row.values()))
    print(f"{sweep_dir}: " + ", ".join(f"{n} {s}" for s, n in counts.items()))
    return 0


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
