"""Sweeps that run for days without a hand on them (issue 33): the disk budget of a checkpoint, a full disk
survived (a small file system made for the test where the machine allows a mount), trials retried from their
newest checkpoint, the live status table, and Ray losing a node (slow)."""

from __future__ import annotations

import errno
import importlib.util
import json
import os
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest
import torch

from visrep import checkpoint, config, sweep
from visrep.commands import sweep as sweep_command
from visrep.data.replay import ReplayBuffer
from visrep.errors import ConfigError, DiskSpaceError

ROOT = Path(__file__).resolve().parents[1]
HAS_RAY = importlib.util.find_spec("ray") is not None


def _state(megabytes: float) -> dict:
    return {"agent": {"w": torch.zeros(int(megabytes * 2**20 / 4))}, "counters": {"frame": 0}}


# ------------------------------------------------------------------ the checkpoint's disk budget
def test_a_checkpoint_makes_room_from_older_ones_then_refuses_before_writing(tmp_path, monkeypatch):
    run = tmp_path / "run"
    for frame in (100, 200):
        checkpoint.save(run, frame, _state(0.1), keep=2)
    free = {"bytes": 10**12}
    monkeypatch.setattr(checkpoint, "free_bytes", lambda folder: free["bytes"])
    monkeypatch.setattr(checkpoint, "headroom", lambda folder: 0)
    pruned = []
    real_prune = checkpoint.prune

    def prune_and_free(run_dir, keep, keep_replays=0):
        pruned.append(keep)
        real_prune(run_dir, keep, keep_replays)
        free["bytes"] += 10 * 2**20  # what the older checkpoint gave back

    monkeypatch.setattr(checkpoint, "prune", prune_and_free)
    need = checkpoint.state_nbytes(_state(4))
    free["bytes"] = need - 2**20  # short by 1 MB: the older checkpoint goes first, then the write fits
    checkpoint.save(run, 300, _state(4), keep=2)
    assert pruned[0] == 1 and [p.name for p in checkpoint.list_checkpoints(run)] == ["step_0000000200.pt",
                                                                                    "step_0000000300.pt"]
    free["bytes"] = 2**20  # far too little even after pruning: refused before anything is written
    monkeypatch.setattr(checkpoint, "prune", real_prune)
    with pytest.raises(DiskSpaceError) as err:
        checkpoint.save(run, 400, _state(4), keep=2)
    message = str(err.value)
    assert err.value.errno == errno.ENOSPC and "step_0000000400.pt" in message and "needs ~" in message
    assert "step_0000000300.pt" in message and "then resume" in message  # names the checkpoint that stays
    assert [p.name for p in checkpoint.list_checkpoints(run)][-1] == "step_0000000300.pt"
    assert not list(checkpoint.checkpoint_dir(run).glob("*.tmp*"))
    assert checkpoint.load(run)["agent"]["w"].numel() == _state(4)["agent"]["w"].numel()


def test_keep_replays_leaves_the_replay_only_in_the_newest_and_drop_replays_frees_them(tmp_path):
    replay = ReplayBuffer(40, (3, 4, 4), frame_stack=2, action_shape=(1,))
    replay.add_first(np.zeros((3, 4, 4), np.uint8))
    for t in range(10):
        replay.add(np.zeros(1, np.float32), 0.0, np.full((3, 4, 4), t, np.uint8), False, False)
    for frame in (1, 2, 3):
        checkpoint.save(tmp_path, frame, _state(0.01), replay=replay, keep=2, keep_replays=1)
    folder = checkpoint.checkpoint_dir(tmp_path)
    assert sorted(p.name for p in folder.iterdir()) == ["step_0000000002.pt", "step_0000000003.pt",
                                                        "step_0000000003.replay.npz"]
    assert checkpoint.drop_replays(tmp_path) > 0 and not list(folder.glob("*.replay.npz"))


def _mount_small_fs(where: Path, megabytes: int) -> None:
    where.mkdir(parents=True, exist_ok=True)
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={megabytes}m", "tmpfs", str(where)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a small file system here ({done.stderr.strip()[:80]}); the injected-ENOSPC "
                    "tests (test_faults.py) cover the write path")


@pytest.fixture
def small_fs(tmp_path):
    where = tmp_path / "small"
    _mount_small_fs(where, 8)
    yield where
    subprocess.run(["umount", "-l", str(where)], capture_output=True)


def test_a_disk_that_fills_during_the_write_leaves_no_partial_file_and_the_last_good_loads(small_fs, monkeypatch):
    run = small_fs / "run"
    checkpoint.save(run, 100, _state(1), keep=2)
    monkeypatch.setattr(checkpoint, "free_bytes", lambda folder: 10**12)  # a check that was fooled
    monkeypatch.setattr(checkpoint, "headroom", lambda folder: 0)
    replay = ReplayBuffer(3000, (3, 16, 16), frame_stack=2, action_shape=(1,))
    replay.add_first(np.zeros((3, 16, 16), np.uint8))
    for t in range(2990):
        replay.add(np.zeros(1, np.float32), 0.0, np.full((3, 16, 16), t % 200, np.uint8), False, False)
    with pytest.raises(DiskSpaceError, match="step_0000000200.pt.*last good checkpoint stays.*step_0000000100"):
        checkpoint.save(run, 200, _state(6), replay=replay, keep=2)  # ~2.3 MB replay + 6 MB weights: no room
    monkeypatch.undo()
    assert [p.name for p in checkpoint.checkpoint_dir(run).iterdir()] == ["step_0000000100.pt"]
    assert checkpoint.load(run)["agent"]["w"].numel() == _state(1)["agent"]["w"].numel()


def test_a_full_disk_stops_training_in_one_line_and_resume_continues_bit_identically(small_fs, tmp_path):
    """``visrep train debug`` on an 8 MB file system that a ballast file fills after the first checkpoint:
    it stops naming the file and the space; with the space back, ``--resume`` gives a straight run's logs."""
    env = {**os.environ, "MUJOCO_GL": "egl"}
    run_args = ["frames=1000", "checkpoint_every_frames=250", "eval_every_frames=250", "log_every_frames=250",
                "progress=false", "tensorboard=false", "torch_threads=1", "run_name=d"]

    def train(runs: Path, *extra: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "visrep.cli", "train", *extra], capture_output=True, text=True,
                              env=env, timeout=300, cwd=tmp_path)

    straight = train(tmp_path / "straight", "debug", f"runs_dir={tmp_path / 'straight'}", *run_args)
    assert straight.returncode == 0, straight.stderr[-1500:]
    runs = small_fs / "runs"
    proc = subprocess.Popen([sys.executable, "-m", "visrep.cli", "train", "debug", f"runs_dir={runs}", *run_args],
                            stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path)
    import time

    deadline = time.time() + 120
    while not list(runs.glob("d/seed1/*/checkpoints/step_*.pt")):
        assert proc.poll() is None and time.time() < deadline, proc.stderr.read()[-1500:]
        time.sleep(0.02)
    ballast = small_fs / "ballast"
    free = os.statvfs(small_fs).f_bavail * os.statvfs(small_fs).f_frsize
    with open(ballast, "wb") as f:
        try:
            f.write(b"\0" * max(0, free - 16384))
        except OSError:
            pass
    err = proc.communicate(timeout=180)[1]
    lines = [line for line in err.splitlines() if line.startswith("visrep train: ")]
    assert proc.returncode == 2 and len(lines) == 1, err[-2000:]
    assert "No space" in lines[0] or "no space for" in lines[0], lines
    run_dir = next(runs.glob("d/seed1/*"))
    assert checkpoint.list_checkpoints(run_dir) and not list(checkpoint.checkpoint_dir(run_dir).glob("*.tmp*"))
    checkpoint.load(run_dir)  # the last good one loads
    ballast.unlink()
    resumed = train(runs, "--resume", str(run_dir))
    assert resumed.returncode == 0, resumed.stderr[-1500:]
    straight_dir = next((tmp_path / "straight").glob("d/seed1/*"))
    assert (run_dir / "eval.csv").read_text() == (straight_dir / "eval.csv").read_text()


# ------------------------------------------------------------------ retries
def _trial(tmp_path, retries_left=2) -> dict:
    trial = sweep.expand_grid(["debug"], [1], [])[0]
    trial.update(retries_left=retries_left, attempts=1, from_frame=0)
    (tmp_path / "logs").mkdir(exist_ok=True)
    return trial


def _checkpoint_at(tmp_path, trial, frame):
    folder = tmp_path / trial["id"] / "checkpoints"
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"step_{frame:010d}.pt").write_bytes(b"")


def test_a_killed_trial_is_retried_while_it_progresses_and_a_repeated_failure_is_not(tmp_path):
    policy = sweep_command.Policy(retries=2, delay=5, keep_replay=True)
    log = sweep.log_path(tmp_path, {"id": "debug/seed1"})
    trial = _trial(tmp_path)
    _checkpoint_at(tmp_path, trial, 250)
    assert sweep_command.record_exit(trial, -9, log, tmp_path, policy) == 5  # SIGKILL: retried after 5 s
    assert trial["status"] == "pending" and trial["history"][-1]["cause"] == "killed by signal 9"
    trial.update(from_frame=250, attempts=2)
    _checkpoint_at(tmp_path, trial, 500)  # it progressed: a second kill is retried too, after twice the delay
    assert sweep_command.record_exit(trial, -9, log, tmp_path, policy) == 10
    trial.update(from_frame=500, attempts=3)
    _checkpoint_at(tmp_path, trial, 750)
    assert sweep_command.record_exit(trial, -9, log, tmp_path, policy) is None  # retries used up
    assert trial["status"] == "interrupted"  # a re-run of the sweep resumes it
    assert [h["attempt"] for h in trial["history"]] == [1, 2, 3]
    trial.update(from_frame=750, attempts=4, retries_left=2)  # a re-run; killed again before a new checkpoint
    assert sweep_command.record_exit(trial, -9, log, tmp_path, policy) is None  # twice, nothing gained: the
    assert trial["status"] == "failed" and "failed the same way twice" in trial["error"]  # OOM at one spot

    error = _trial(tmp_path)  # an error that repeats from the same checkpoint is deterministic
    log.write_text("Traceback ...\nValueError: agent.lr must be > 0\n")
    assert sweep_command.record_exit(error, 1, log, tmp_path, policy) is not None
    error.update(from_frame=sweep.checkpoint_frame(tmp_path / error["id"]), attempts=2)
    assert sweep_command.record_exit(error, 1, log, tmp_path, policy) is None
    assert error["status"] == "failed"
    assert error["error"] == "ValueError: agent.lr must be > 0 (failed the same way twice)"

    stopped = _trial(tmp_path)  # SIGTERM / SIGINT: someone asked it to stop; not retried
    assert sweep_command.record_exit(stopped, sweep.EXIT_INTERRUPTED, log, tmp_path, policy) is None
    assert stopped["status"] == "interrupted"
    full = _trial(tmp_path)  # a full disk is not the trial's fault: no retry spent, it waits for room
    assert sweep_command.record_exit(full, sweep.EXIT_DISK_FULL, log, tmp_path, policy) == 0.0
    assert full["status"] == "pending" and full["retries_left"] == 2 and "once there is room" in full["error"]


def test_a_finished_trial_drops_its_replay_unless_kept(tmp_path):
    for keep in (False, True):
        trial = _trial(tmp_path)
        folder = tmp_path / trial["id"] / "checkpoints"
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "step_0000000100.pt").write_bytes(b"w")
        (folder / "step_0000000100.replay.npz").write_bytes(b"r" * 1000)
        sweep_command.record_exit(trial, 0, sweep.log_path(tmp_path, trial), tmp_path,
                                  sweep_command.Policy(2, 1, keep_replay=keep))
        assert trial["status"] == "finished"
        assert (folder / "step_0000000100.replay.npz").exists() == keep and (folder / "step_0000000100.pt").exists()


def test_a_worker_that_fails_on_a_short_disk_counts_as_disk_full_and_the_scheduler_waits_for_room(tmp_path,
                                                                                                 monkeypatch):
    import shutil

    policy = sweep_command.Policy(retries=0, delay=5, keep_replay=True)
    trial = _trial(tmp_path, retries_left=0)
    usage = shutil.disk_usage(tmp_path)
    short = type(usage)(usage.total, usage.total - 1000, 1000)  # 1000 bytes free
    monkeypatch.setattr(shutil, "disk_usage", lambda path: short)
    log = sweep.log_path(tmp_path, trial)  # its log is empty: the worker could not even write its error
    assert sweep_command.record_exit(trial, 1, log, tmp_path, policy) == 0.0  # retried even with --retries 0
    assert trial["history"][-1]["cause"].startswith("disk full (0 MB free")
    launched = []

    def launch(sweep_dir, trial, action):
        launched.append(trial["id"])
        return FakeDone()

    class FakeDone:
        pid = 1

        def poll(self):
            return 0

    calls = {"n": 0}

    def sleep(seconds):  # the space comes back after three polls
        calls["n"] += 1
        if calls["n"] == 3:
            monkeypatch.setattr(shutil, "disk_usage", lambda path: usage)

    monkeypatch.setattr(sweep_command.time, "sleep", sleep)
    trial["status"] = "pending"
    sweep_command.run_local(tmp_path, {"trials": [trial]}, [(trial, "resume")], workers=1,
                            table=sweep_command.LiveTable([]), launch=launch, poll=0, policy=policy)
    assert launched == [trial["id"]] and calls["n"] >= 3 and trial["status"] == "finished"


def test_the_manifest_writer_survives_a_full_disk(tmp_path, monkeypatch, capsys):
    manifest = {"trials": []}
    write = sweep_command.ManifestWriter(tmp_path, manifest)
    real = sweep.write_manifest

    def full(*args):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(sweep, "write_manifest", full)
    write()
    write()
    assert capsys.readouterr().err.count("cannot write") == 1  # said once
    monkeypatch.setattr(sweep, "write_manifest", real)
    write()
    assert json.loads((tmp_path / sweep.MANIFEST).read_text()) == manifest


def test_a_trial_killed_twice_finishes_by_itself_with_a_straight_runs_eval_csv(tmp_path):
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "fault_drill.py"), "--trials", "1", "--workers",
                           "1", "--frames", "750", "--out", str(tmp_path), "--timeout", "400"],
                          capture_output=True, text=True, timeout=900, env={**os.environ, "MUJOCO_GL": "egl"})
    result = json.loads(done.stdout)
    assert done.returncode == 0, (result, done.stderr[-1500:])
    assert result["kills"] == 2 and result["statuses"] == {"debug/seed1": "finished"}
    assert result["attempts"]["debug/seed1"] == 3 and result["causes"]["debug/seed1"] == ["killed by signal 9"] * 2
    assert result["all_identical"]


@pytest.mark.slow
def test_fault_drill_six_trials_killed_twice_and_a_full_disk(tmp_path):
    """The drill docs/results.md records: 6 debug trials on 2 workers, one SIGKILLed twice, the disk filled
    once (needs a tmpfs mount: root), every eval.csv identical to a straight sweep's."""
    probe = tmp_path / "probe"
    _mount_small_fs(probe, 1)
    subprocess.run(["umount", str(probe)], capture_output=True)
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "fault_drill.py"), "--trials", "6", "--out",
                           str(tmp_path / "drill"), "--disk-mb", "96", "--timeout", "1200"],
                          capture_output=True, text=True, timeout=2400, env={**os.environ, "MUJOCO_GL": "egl"})
    result = json.loads(done.stdout)
    assert done.returncode == 0 and result["all_identical"] and result["disk_filled"], result
    assert all(status == "finished" for status in result["statuses"].values())
    assert any("DiskSpaceError" in c or "No space" in c for causes in result["causes"].values() for c in causes)


# ------------------------------------------------------------------ watching it
def test_status_prints_the_live_table_from_the_manifest(tmp_path, capsys):
    trials = sweep.expand_grid(["debug"], [1, 2], [])
    trials[0].update(status="running", frames=1000, attempts=2, error="killed by signal 9 (retry 1 of 2)")
    trials[1].update(status="failed", frames=1000, attempts=1, error="ValueError: agent.lr must be > 0")
    sweep.write_manifest(tmp_path, {"version": 1, "command": [], "trials": trials})
    run = tmp_path / "debug" / "seed1"
    run.mkdir(parents=True)
    (run / "train.csv").write_text("frame,fps\n250,50\n500,50\n")
    (run / "eval.csv").write_text("frame,return_mean\n0,1.5\n500,12.25\n")
    rows = sweep_command.status_rows(tmp_path)
    assert rows[0] == {"trial": "debug/seed1", "status": "running", "frames": "500/1000", "ETA": "0 min",
                       "last eval": "12.2 @ 500", "attempts": "2", "error": "killed by signal 9 (retry 1 of 2)"}
    assert rows[1]["status"] == "failed" and rows[1]["frames"] == "0/1000"
    from visrep import cli

    assert cli.main(["sweep", "--status", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "debug/seed1" in out and "12.2 @ 500" in out and "1 running, 1 failed" in out
    assert cli.main(["sweep", "--status", str(tmp_path / "nothing")]) == 2
    assert "sweep.json not found" in capsys.readouterr().err


def test_status_eta_of_a_running_trial_is_its_attempts_wall_clock_rate(tmp_path):
    # 500 frames in the attempt's 600 s (evaluations and updates included): 500 more take 10 min, whatever
    # the env-speed fps column of its train rows says
    import time

    trials = sweep.expand_grid(["debug"], [1], [])
    trials[0].update(status="running", frames=1000, attempts=1, started=time.time() - 600, from_frame=0)
    sweep.write_manifest(tmp_path, {"version": 1, "command": [], "trials": trials})
    run = tmp_path / "debug" / "seed1"
    run.mkdir(parents=True)
    (run / "train.csv").write_text("frame,fps\n250,500\n500,500\n")
    assert sweep_command.status_rows(tmp_path)[0]["ETA"] == "10 min"


def test_status_names_a_running_trial_whose_worker_is_gone(tmp_path):
    """A sweep killed outright (a reboot, kill -9 of scheduler and worker) leaves ``running`` in its
    manifest: on the worker's host --status checks the pid and says the trial is stopped, with no ETA."""
    import os
    import socket
    import subprocess
    import time

    gone = subprocess.Popen(["true"])
    gone.wait()
    trials = sweep.expand_grid(["debug"], [1, 2], [])
    for trial, pid in zip(trials, (gone.pid, os.getpid())):
        trial.update(status="running", frames=1000, attempts=1, started=time.time() - 60, from_frame=0, pid=pid,
                     host=socket.gethostname())
    sweep.write_manifest(tmp_path, {"version": 1, "command": [], "trials": trials})
    for seed in (1, 2):
        run = tmp_path / "debug" / f"seed{seed}"
        run.mkdir(parents=True)
        (run / "train.csv").write_text("frame,fps\n250,50\n500,50\n")
    dead, other = sweep_command.status_rows(tmp_path)
    assert dead["status"] == "stopped" and dead["ETA"] == "" and f"pid {gone.pid}" in dead["error"]
    # a live pid that is not a sweep worker (this test's own) counts as gone too: pids are reused
    assert other["status"] == "stopped"
    trials[0]["host"] = "another-node"  # a worker elsewhere: its pid means nothing here, the manifest stands
    sweep.write_manifest(tmp_path, {"version": 1, "command": [], "trials": trials})
    assert sweep_command.status_rows(tmp_path)[0]["status"] == "running"
    del trials[0]["host"]  # an older manifest's local worker (only the local backend records a pid)
    sweep.write_manifest(tmp_path, {"version": 1, "command": [], "trials": trials})
    assert sweep_command.status_rows(tmp_path)[0]["status"] == "stopped"


def test_the_disk_estimate_bounds_the_replay_a_trial_keeps():
    cfg = config.load("debug", ["frames=1500", "replay.capacity=5000"])
    need = sweep.expected_disk(cfg.replace(keep_replays=1))
    assert need == 2 * (1500 + 1500 // 20 + 1) * (3 * 16 * 16 + 64) + 64 * 2**20  # 2 copies around a checkpoint
    small = sweep.expected_disk(config.load("debug", ["frames=100000", "replay.capacity=200"]).replace(keep_replays=1))
    assert small == 2 * 200 * (3 * 16 * 16 + 64) + 64 * 2**20  # the capacity caps it
    doom = config.load("vizdoom/medikit-dqn-quick").replace(keep_replays=1)  # pixels without a from_pixels key
    assert sweep.expected_disk(doom) > 2 * 10_000 * 3 * 84 * 84
    line = sweep_command.disk_line(Path("/"), [10**20], workers=1, keep_replay=False)
    assert "NOT ENOUGH" in line


# ------------------------------------------------------------------ Ray
@pytest.mark.skipif(not HAS_RAY, reason="needs ray: pip install 'visrep[ray]'")
def test_a_sweep_dir_a_ray_node_cannot_see_is_refused(tmp_path):
    import ray

    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    try:
        sweep_command.shared_check(tmp_path)  # one machine: every node sees it
        with pytest.raises(ConfigError, match="not visible from Ray node"):
            sweep_command.shared_check(tmp_path, probe_path=lambda token: f"/nonexistent/{uuid.uuid4()}/{token.name}")
    finally:
        ray.shutdown()
    assert not list(tmp_path.glob(".visible-*"))  # its token cleaned up


@pytest.mark.slow
@pytest.mark.skipif(not HAS_RAY, reason="needs ray: pip install 'visrep[ray]'")
def test_ray_sweep_survives_losing_a_node_mid_trial(tmp_path):
    """Two raylets on this machine (plus a head with no CPUs); one is killed while a trial checkpoints on it:
    Ray runs the task again on the other, it resumes, and every eval.csv equals a straight local sweep's."""
    code = (ROOT / "tests" / "ray_node_loss.py").read_text()
    done = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, timeout=900,
                          env={**os.environ, "MUJOCO_GL": "egl", "PYTHONPATH": str(ROOT / "src")})
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-3000:]
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result["node_killed"] and result["all_identical"] and result["exit_code"] == 0, result
    assert any(a >= 2 for a in result["attempts"].values()), result  # the lost trial ran again


def test_sigterm_to_a_background_sweep_stops_it_as_ctrl_c_does(tmp_path):
    # started as a background shell starts it (SIGINT ignored); SIGTERM to the scheduler: the running
    # trial checkpoints, is recorded as interrupted (not failed, not retried), and the sweep exits
    import signal as sig
    import time

    out = tmp_path / "sweep"
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "MUJOCO_GL": "egl"}
    proc = subprocess.Popen([sys.executable, "-m", "visrep.cli", "sweep", "debug", "--seeds", "1", "frames=3000",
                             "checkpoint_every_frames=500", "--out", str(out), "--workers", "1"],
                            env=env, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: sig.signal(sig.SIGINT, sig.SIG_IGN))
    deadline = time.time() + 240
    while time.time() < deadline and not list((out / "debug" / "seed1").glob("checkpoints/*.pt")):
        time.sleep(0.5)
    assert list((out / "debug" / "seed1").glob("checkpoints/*.pt")), "the trial never checkpointed"
    proc.send_signal(sig.SIGTERM)
    _, err = proc.communicate(timeout=240)
    trial = json.loads((out / "sweep.json").read_text())["trials"][0]
    assert trial["status"] == "interrupted", (trial, err[-500:])
    assert proc.returncode == 130 and "re-run the same command to resume" in err
    assert "Traceback" not in err  # one line, not a KeyboardInterrupt trace
