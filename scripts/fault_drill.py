"""Fault drill for `visrep sweep` (issue 33): a local sweep of debug trials that loses a worker to SIGKILL
(twice, the same trial) and meets a full disk once, finishing without a hand on it; every trial's eval.csv
must equal a straight run's. Prints one JSON object.

    python scripts/fault_drill.py --trials 6 --out /tmp/drill            # kills only
    python scripts/fault_drill.py --trials 6 --out /tmp/drill --disk-mb 96  # + a full disk (needs mount: root)

With ``--disk-mb`` the faulty sweep runs on a tmpfs of that size made for the drill; once a trial has
checkpointed, a ballast file fills it, and is removed when a trial has stopped on the full disk (as when
another job frees space) or 20 s after it was written: the sweep waits for the space, then continues the
trials from their last good checkpoints.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

TRIAL = ["checkpoint_every_frames=250", "eval_every_frames=250", "log_every_frames=250",
         "tensorboard=false", "torch_threads=1"]


FRAMES = [1500]


def sweep_command(out: Path, trials: int, workers: int, *extra: str) -> list[str]:
    return [sys.executable, "-m", "visrep.cli", "sweep", "debug", "--seeds", f"1-{trials}", *TRIAL,
            f"frames={FRAMES[0]}", "--out",
            str(out), "--workers", str(workers), "--poll", "0.2", *extra]


def manifest(out: Path) -> list[dict]:
    try:
        return json.loads((out / "sweep.json").read_text())["trials"]
    except (OSError, ValueError, KeyError):
        return []


def checkpoints(run_dir: Path) -> list[int]:
    return sorted(int(p.stem.split("_")[1]) for p in (run_dir / "checkpoints").glob("step_*.pt"))


def mount_tmpfs(where: Path, megabytes: int) -> None:
    where.mkdir(parents=True, exist_ok=True)
    subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={megabytes}m", "tmpfs", str(where)], check=True,
                   capture_output=True)


def drill(out: Path, trials: int, workers: int, kills: int, disk_mb: int, timeout: float) -> dict:
    env = {**os.environ, "MUJOCO_GL": "egl"}
    t0 = time.time()
    straight = out / "straight"
    done = subprocess.run(sweep_command(straight, trials, workers, "--retries", "0"), capture_output=True, text=True,
                          env=env, timeout=timeout)
    if done.returncode != 0:
        raise SystemExit(f"the straight sweep failed: {done.stderr[-2000:]}")
    straight_s = time.time() - t0

    where = out / "disk"
    if disk_mb:
        mount_tmpfs(where, disk_mb)
    faulty = where / "faulty"
    target = "debug/seed1"
    events: list[str] = []
    t1 = time.time()
    proc = subprocess.Popen(sweep_command(faulty, trials, workers, "--retries", "3", "--retry-delay", "2"),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)
    killed_at: list[int] = []
    ballast, filled, freed, filled_at = where / "ballast.bin", False, False, 0.0
    try:
        while proc.poll() is None:
            assert time.time() - t1 < timeout, "the faulty sweep ran past its timeout"
            trials_now = {t["id"]: t for t in manifest(faulty)}
            one = trials_now.get(target, {})
            steps = checkpoints(faulty / target)
            # kill the target once it has a checkpoint newer than the last kill (progress between kills)
            if len(killed_at) < kills and one.get("status") == "running" and one.get("pid") and steps and (
                    not killed_at or steps[-1] > killed_at[-1]):
                os.kill(int(one["pid"]), signal.SIGKILL)
                killed_at.append(steps[-1])
                events.append(f"{time.time() - t1:.1f}s SIGKILL {target} (newest checkpoint: frame {steps[-1]})")
            others = [t for t in trials_now.values() if t["id"] != target and checkpoints(faulty / t["id"])]
            if disk_mb and not filled and others:
                free = os.statvfs(where).f_bavail * os.statvfs(where).f_frsize
                with open(ballast, "wb") as f:  # leave ~64 KB: the next checkpoint or log line meets a full disk
                    try:
                        f.write(b"\0" * max(0, free - 65536))
                    except OSError:
                        pass
                filled, filled_at = True, time.time()
                events.append(f"{time.time() - t1:.1f}s disk filled ({free // 1024} KB were free)")
            hit = [t for t in trials_now.values() if "space" in (t.get("error") or "").lower()
                   or any("space" in h.get("cause", "").lower() for h in t.get("history", []))]
            if filled and not freed and (hit or time.time() - filled_at > 20):  # the space comes back
                ballast.unlink(missing_ok=True)
                freed = True
                events.append(f"{time.time() - t1:.1f}s space back (trials that met the full disk: "
                              f"{[t['id'] for t in hit]})")
            time.sleep(0.1)
        stderr = proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
    faulty_s = time.time() - t1
    final = manifest(faulty)
    same = {}
    for trial in final:
        a, b = faulty / trial["id"] / "eval.csv", straight / trial["id"] / "eval.csv"
        same[trial["id"]] = a.is_file() and b.is_file() and a.read_text() == b.read_text()
    result = {
        "trials": trials, "workers": workers, "exit_code": proc.returncode, "straight_s": round(straight_s, 1),
        "faulty_s": round(faulty_s, 1), "events": events, "kills": len(killed_at), "disk_filled": filled,
        "statuses": {t["id"]: t["status"] for t in final},
        "attempts": {t["id"]: t.get("attempts", 0) for t in final},
        "causes": {t["id"]: [h["cause"] for h in t.get("history", []) if h["cause"]] for t in final},
        "eval_csv_identical": same, "all_identical": bool(same) and all(same.values()),
        "scheduler_tail": stderr.strip().splitlines()[-3:],
    }
    if disk_mb:
        subprocess.run(["umount", str(where)], capture_output=True)
    return result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--trials", type=int, default=6)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--kills", type=int, default=2)
    parser.add_argument("--disk-mb", type=int, default=0, help="run the faulty sweep on a tmpfs this big, filled once")
    parser.add_argument("--frames", type=int, default=1500, help="each trial's budget (checkpoints every 250)")
    parser.add_argument("--timeout", type=float, default=1200)
    args = parser.parse_args()
    FRAMES[0] = args.frames
    result = drill(args.out, args.trials, args.workers, args.kills, args.disk_mb, args.timeout)
    print(json.dumps(result, indent=1))
    ok = result["exit_code"] == 0 and result["all_identical"] and result["kills"] == args.kills
    return 0 if ok and (result["disk_filled"] or not args.disk_mb) else 1


if __name__ == "__main__":
    sys.exit(main())
