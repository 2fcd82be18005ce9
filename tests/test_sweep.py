"""visrep sweep: grid expansion, the manifest, the resume rules (skip finished, continue interrupted, failed
reported and retried only when asked), a killed worker resumed from its checkpoint, and the Ray backend."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from visrep import sweep
from visrep.commands import sweep as sweep_command
from visrep.errors import ConfigError
from visrep.log import read_csv

TINY = ["frames=400", "seed_frames=60", "eval_every_frames=200", "checkpoint_every_frames=20",
        "env.episode_steps=20", "eval_episodes=1", "log_every_frames=20"]


def test_grid_is_presets_times_value_product_times_seeds():
    trials = sweep.expand_grid(["debug", "dmc/cheetah_run"], [1, 2],
                               ["agent.augment=shift,none", "agent.lr=1e-3,3e-4", "frames=500"])
    assert len(trials) == 2 * 2 * 2 * 2
    assert [t["id"] for t in trials[:3]] == ["debug-agent.augment=shift-agent.lr=1e-3/seed1",
                                             "debug-agent.augment=shift-agent.lr=1e-3/seed2",
                                             "debug-agent.augment=shift-agent.lr=3e-4/seed1"]
    assert trials[0]["overrides"] == ["frames=500", "agent.augment=shift", "agent.lr=1e-3", "seed=1"]
    assert trials[-1]["id"] == "dmc-cheetah_run-agent.augment=none-agent.lr=3e-4/seed2"
    assert all(t["status"] == "pending" for t in trials)
    assert sweep.split_values("[1,2],[3,4]") == ["[1,2]", "[3,4]"]  # a list value keeps its commas


def test_seeds_and_bad_grids_are_one_line_errors():
    assert sweep.parse_seeds("1-5") == [1, 2, 3, 4, 5]
    assert sweep.parse_seeds("1-3,9") == [1, 2, 3, 9]
    for bad in ("one", "1,1", "3-1"):
        with pytest.raises(ConfigError, match="--seeds"):
            sweep.parse_seeds(bad)
    with pytest.raises(ConfigError, match="--seeds"):
        sweep.expand_grid(["debug"], [1], ["seed=3"])
    with pytest.raises(ConfigError, match="share a run dir"):
        sweep.expand_grid(["debug", "debug"], [1], [])


def test_rerun_keeps_trial_state_and_refuses_another_config_in_the_same_dir():
    old = {"trials": sweep.expand_grid(["debug"], [1, 2], [])}
    old["trials"][0].update(status="finished")
    merged = sweep.merge_manifest(old, sweep.expand_grid(["debug"], [1, 2, 3], []), ["visrep", "sweep"])
    assert [t["status"] for t in merged["trials"]] == ["finished", "pending", "pending"]
    with pytest.raises(ConfigError, match="new --out"):
        sweep.merge_manifest(old, sweep.expand_grid(["debug"], [1], ["frames=10"]), [])
    # how a trial runs may change on a re-run (two threads once it has the cores to itself): state kept
    threaded = sweep.merge_manifest(old, sweep.expand_grid(["debug"], [1, 2], ["torch_threads=2"]), [])
    assert [(t["status"], t["overrides"]) for t in threaded["trials"]] == \
        [("finished", ["torch_threads=2", "seed=1"]), ("pending", ["torch_threads=2", "seed=2"])]
    assert sweep.trial_threads(threaded["trials"][0], share=1, preset_threads=1) == 2
    with pytest.raises(ConfigError, match="new --out"):  # a learning setting beside it still refuses
        sweep.merge_manifest(old, sweep.expand_grid(["debug"], [1], ["torch_threads=2", "frames=10"]), [])


def _trials(tmp_path, statuses, checkpointed=()):
    trials = sweep.expand_grid(["debug"], list(range(1, len(statuses) + 1)), [])
    for trial, status in zip(trials, statuses):
        trial["status"] = status
        if trial["seed"] in checkpointed:
            folder = tmp_path / trial["id"] / "checkpoints"
            folder.mkdir(parents=True)
            (folder / "step_0000000040.pt").write_bytes(b"")
    return trials


def test_plan_skips_finished_resumes_checkpointed_restarts_the_rest_and_leaves_failed_alone(tmp_path):
    trials = _trials(tmp_path, ["finished", "interrupted", "running", "pending", "failed"], checkpointed=(2, 5))
    actions = [a for _, a in sweep.plan(trials, tmp_path)]
    assert actions == ["skip", "resume", "restart", "restart", "skip"]
    assert [a for _, a in sweep.plan(trials, tmp_path, retry_failed=True)][-1] == "resume"


def test_only_runs_the_trials_its_globs_match_in_the_globs_order(tmp_path):
    trials = sweep.expand_grid(["debug", "dmc/cheetah_run"], [1, 2, 3], [])
    actions = sweep.plan(trials, tmp_path)
    picked = sweep.select(actions, "dmc-cheetah_run/seed3, debug/seed[12], debug/*")
    assert [t["id"] for t, _ in picked] == ["dmc-cheetah_run/seed3", "debug/seed1", "debug/seed2", "debug/seed3"]
    assert sweep.select(actions, "") == actions
    with pytest.raises(ConfigError, match="matches no trial"):
        sweep.select(actions, "debg/*")


class FakeWorker:
    def __init__(self, code, polls=2):
        self.code, self.polls, self.pid = code, polls, 1000 + abs(code)

    def poll(self):
        self.polls -= 1
        return self.code if self.polls <= 0 else None


def test_local_scheduler_records_each_exit_and_never_runs_more_than_its_workers(tmp_path):
    trials = _trials(tmp_path, ["pending"] * 4)
    codes = {1: 0, 2: 1, 3: -signal.SIGKILL, 4: sweep.EXIT_INTERRUPTED}
    manifest, seen_running = {"trials": trials}, []

    def launch(sweep_dir, trial, action):
        sweep.log_path(sweep_dir, trial).parent.mkdir(parents=True, exist_ok=True)
        sweep.log_path(sweep_dir, trial).write_text("Traceback ...\nValueError: agent.lr must be > 0\n\n")
        path = sweep_dir / sweep.MANIFEST
        on_disk = json.loads(path.read_text())["trials"] if path.exists() else []
        seen_running.append(sum(t["status"] == "running" for t in on_disk))
        return FakeWorker(codes[trial["seed"]])

    sweep_command.run_local(tmp_path, manifest, [(t, "restart") for t in trials], workers=2,
                            table=sweep_command.LiveTable([]), launch=launch, poll=0)
    assert [t["status"] for t in trials] == ["finished", "failed", "interrupted", "interrupted"]
    assert trials[1]["error"] == "ValueError: agent.lr must be > 0"  # the log's last line
    assert trials[2]["error"] == "killed by signal 9"
    assert max(seen_running) <= 1  # the second worker starts beside one running trial, never a third
    on_disk = json.loads((tmp_path / sweep.MANIFEST).read_text())
    assert [t["status"] for t in on_disk["trials"]] == [t["status"] for t in trials]
    assert all(t["attempts"] == 1 and "pid" not in t for t in on_disk["trials"])


def test_a_still_running_worker_of_an_earlier_sweep_is_recognised_by_pid_and_command(tmp_path):
    worker = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)", "visrep.sweep"])
    try:
        # Popen returns once the child is in execve; under load the kernel may publish the new argv a little
        # later (an empty /proc/PID/cmdline), so wait for it as a real sweep's minutes-old worker has it
        deadline = time.monotonic() + 10
        while not Path(f"/proc/{worker.pid}/cmdline").read_bytes() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert sweep.live_worker({"status": "running", "pid": worker.pid})
        assert not sweep.live_worker({"status": "interrupted", "pid": worker.pid})
        assert not sweep.live_worker({"status": "running", "pid": os.getpid()})  # a reused pid: another program
    finally:
        worker.kill()
        worker.wait()
    assert not sweep.live_worker({"status": "running", "pid": worker.pid})


def test_threads_split_between_workers_and_an_explicit_override_wins():
    assert sweep.thread_share(workers=2, cores=16) == 8
    assert sweep.thread_share(workers=4, cores=2) == 1
    trial = {"overrides": ["seed=1"]}
    assert sweep.trial_threads(trial, share=8, preset_threads=0) == 8
    assert sweep.trial_threads(trial, share=8, preset_threads=1) == 1  # the debug preset asks for one
    assert sweep.trial_threads({"overrides": ["torch_threads=3"]}, share=8, preset_threads=1) == 3


def _sweep(out, *extra, timeout=240):
    command = [sys.executable, "-m", "visrep.cli", "sweep", "debug", "--seeds", "1", "--out", str(out),
               "--poll", "0.2", *TINY, *extra]
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "MUJOCO_GL": "egl"})


def test_killed_worker_resumes_from_its_checkpoint_failed_trial_waits_for_retry(tmp_path):
    out = tmp_path / "sw"
    parent = _sweep(out, "init_from=,/no/such/run", "--workers", "2", "--retries", "0")  # retries: test_sweep_faults
    good = out / "debug-init_from=" / "seed1"
    deadline = time.time() + 180
    while not (good / "checkpoints").is_dir() or not list((good / "checkpoints").glob("step_*.pt")):
        assert time.time() < deadline and parent.poll() is None, parent.communicate()[0][-2000:]
        time.sleep(0.2)
    trials = json.loads((out / sweep.MANIFEST).read_text())["trials"]
    pid = next(t["pid"] for t in trials if t["id"] == "debug-init_from=/seed1")
    first_manifest = (good / "manifest.json").read_bytes()
    os.kill(pid, signal.SIGKILL)
    log = parent.communicate(timeout=180)[0]
    assert parent.returncode == 1, log
    status = {t["id"]: t for t in json.loads((out / sweep.MANIFEST).read_text())["trials"]}
    assert status["debug-init_from=/seed1"]["status"] == "interrupted", log
    failed = status["debug-init_from=_no_such_run/seed1"]
    assert failed["status"] == "failed" and "/no/such/run" in failed["error"], failed
    killed_at = max(int(p.stem.split("_")[1]) for p in (good / "checkpoints").glob("step_*.pt"))
    assert killed_at < 400

    # the same command: resume, report the failure, no retry
    again = _sweep(out, "init_from=,/no/such/run", "--retries", "0")
    log = again.communicate(timeout=180)[0]
    assert "1 to run (1 resumed)" in log and "not retried" in log, log
    frames = [int(r["frame"]) for r in read_csv(good / "eval.csv")]
    assert frames == [0, 200, 400]  # continued from the checkpoint: no evaluation lost or logged twice
    assert (good / "manifest.json").read_bytes() == first_manifest  # the same run dir went on, not a fresh one
    status = {t["id"]: t for t in json.loads((out / sweep.MANIFEST).read_text())["trials"]}
    assert status["debug-init_from=/seed1"]["status"] == "finished"
    assert status["debug-init_from=/seed1"]["attempts"] == 2 and failed["attempts"] == 1


def test_extend_resumes_finished_trials_to_the_larger_budget_and_refuses_what_it_cannot(tmp_path):
    """``--extend FRAMES``: a finished trial (its replay kept) is queued again and resumes from its newest
    checkpoint to the new budget, in the same run dir; a smaller budget and a trial whose replay was dropped
    are refused in one line before anything runs."""
    out = tmp_path / "sw"
    first = _sweep(out, "--keep-replay")
    assert first.wait(timeout=240) == 0, first.communicate()[0][-2000:]
    run = out / "debug" / "seed1"
    assert [int(r["frame"]) for r in read_csv(run / "eval.csv")] == [0, 200, 400]
    made = (run / "manifest.json").read_bytes()
    longer = _sweep(out, "--keep-replay", "--extend", "600")
    log = longer.communicate(timeout=240)[0]
    assert longer.returncode == 0 and "1 to run (1 resumed)" in log, log
    assert [int(r["frame"]) for r in read_csv(run / "eval.csv")] == [0, 200, 400, 600]  # nothing logged twice
    assert (run / "manifest.json").read_bytes() == made  # the same run dir went on
    (trial,) = json.loads((out / sweep.MANIFEST).read_text())["trials"]
    assert (trial["status"], trial["frames"], trial["extend"], trial["frame"]) == ("finished", 600, 600, 600)

    both = _sweep(out, "--seeds", "1-2", "--keep-replay", "--extend", "800", "--only", "debug/seed2")
    log = both.communicate(timeout=240)[0]  # --only: seed 2 runs to 800, seed 1 stays at 600
    assert both.returncode == 0, log
    trials = {t["id"]: t for t in json.loads((out / sweep.MANIFEST).read_text())["trials"]}
    assert (trials["debug/seed1"]["frame"], trials["debug/seed2"]["frame"]) == (600, 800), trials

    done = {"id": "debug/seed1", "status": "finished", "frame": 400, "overrides": [], "replay_dropped_bytes": 10}
    with pytest.raises(ConfigError, match="below trial debug/seed1's budget of 400"):
        sweep.extend_trial(dict(done), 400, 300)
    with pytest.raises(ConfigError, match="its replay was dropped.*--keep-replay"):
        sweep.extend_trial(dict(done), 400, 800)
    kept = {**done, "replay_dropped_bytes": 0}
    sweep.extend_trial(kept, 400, 800)
    assert (kept["status"], kept["extend"]) == ("pending", 800)


@pytest.mark.skipif(__import__("importlib").util.find_spec("ray") is None,
                    reason="Ray backend test needs ray: pip install 'visrep[ray]'")
def test_ray_backend_runs_the_grid_on_a_local_two_cpu_ray(tmp_path):
    out = tmp_path / "ray"
    code = ("import ray, sys; from visrep import cli; ray.init(num_cpus=2, include_dashboard=False, "
            "log_to_driver=False); rc = cli.main(sys.argv[1:]); ray.shutdown(); sys.exit(rc)")
    command = [sys.executable, "-c", code, "sweep", "debug", "--seeds", "1-2", "--out", str(out), "--backend", "ray",
               "--poll", "0.2", *TINY, "frames=60", "eval_every_frames=60"]
    done = subprocess.run(command, capture_output=True, text=True, timeout=240, env={**os.environ, "MUJOCO_GL": "egl"})
    assert done.returncode == 0, done.stderr[-3000:]
    trials = json.loads((out / sweep.MANIFEST).read_text())["trials"]
    assert [t["status"] for t in trials] == ["finished", "finished"]
    for trial in trials:
        assert [int(r["frame"]) for r in read_csv(out / trial["id"] / "eval.csv")] == [0, 60]
        assert Path(out / trial["id"] / "config.yaml").is_file()
