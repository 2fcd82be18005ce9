"""Fault injection (issue 17): SIGKILL at seeded random moments, then ``--resume``, must give the logs of an
uninterrupted run row by row; a crash inside a checkpoint write resumes from the previous checkpoint."""

from __future__ import annotations

import errno
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from visrep import checkpoint, cli
from visrep.log import read_csv

FAST = ["progress=false", "tensorboard=false", "torch_threads=1"]
DEBUG = ["frames=1000", "checkpoint_every_frames=250", "eval_every_frames=250", "log_every_frames=250", *FAST]
PPO = ["paradigm=on_policy", "env.from_pixels=false", "env.frame_stack=1", "env.episode_steps=30",
       "encoder.name=identity", "agent.name=ppo", "agent.hidden_dim=32", "agent.batch_size=50", "agent.epochs=2",
       "agent.rollout_steps=100", "eval_episodes=2", "eval_every_frames=250", "checkpoint_every_frames=100",
       "seed=4", "frames=500", *FAST]
TRAIN_COLUMNS = ("frame", "episode", "episode_return")


# ------------------------------------------------------------------ helpers
def _run_dir(runs: Path) -> Path:
    found = [p.parent for p in runs.glob("*/seed*/*/config.yaml")]
    assert len(found) == 1, found
    return found[0]


def _spawn(runs: Path, command: str, preset: str, overrides: list[str], kill_after: float | None = None):
    """Run ``visrep COMMAND`` in a subprocess; SIGKILL it ``kill_after`` seconds after it made its run dir
    (None: let it finish). Returns the run dir and the seconds from making it to its last checkpoint."""
    env = {**os.environ, "MUJOCO_GL": "egl"}
    proc = subprocess.Popen([sys.executable, "-m", "visrep.cli", command, preset, f"runs_dir={runs}", *overrides],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, cwd=runs.parent)
    try:
        deadline = time.monotonic() + 120
        while not list(runs.glob("*/seed*/*/config.yaml")) and proc.poll() is None:
            assert time.monotonic() < deadline, "the run never made its run dir"
            time.sleep(0.01)
        made = time.time()
        if kill_after is None:
            assert proc.wait(timeout=120) == 0
        else:
            time.sleep(kill_after)
            proc.send_signal(signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
    run_dir = _run_dir(runs)
    last = max((p.stat().st_mtime for p in checkpoint.list_checkpoints(run_dir)), default=made)
    return run_dir, last - made


def _resume(command: str, run_dir: Path, capsys) -> str:
    """Resume a killed run; a run killed before its first checkpoint must say so in one line."""
    capsys.readouterr()
    newest = checkpoint.latest(run_dir)
    status = cli.main([command, "--resume", str(run_dir)])
    lines = [line for line in capsys.readouterr().err.splitlines() if line.startswith(f"visrep {command}: ")]
    if not checkpoint.list_checkpoints(run_dir):
        assert status == 2 and len(lines) == 1 and "start it again without --resume" in lines[0], lines
        return "refused: no checkpoint yet"
    assert status == 0, lines
    return f"resumed from {newest.name}"


def _same_logs(run_dir: Path, straight: Path, train_columns=TRAIN_COLUMNS) -> None:
    assert read_csv(run_dir / "eval.csv") == read_csv(straight / "eval.csv")
    pick = [[{k: r[k] for k in train_columns} for r in read_csv(d / "train.csv")] for d in (run_dir, straight)]
    assert pick[0] == pick[1]


def _kill_trials(tmp_path, capsys, command, preset, overrides, seeds, compare) -> list[tuple[float, str]]:
    straight, seconds = _spawn(tmp_path / "straight", command, preset, overrides)  # the window to kill in
    found = []
    for seed in seeds:
        delay = random.Random(seed).uniform(0.0, seconds)
        run_dir = _spawn(tmp_path / f"trial{seed}", command, preset, overrides, kill_after=delay)[0]
        outcome = _resume(command, run_dir, capsys)
        if outcome.startswith("resumed"):
            compare(run_dir, straight)
        found.append((round(delay, 2), outcome))
    print(f"{command} {preset} kill trials (delay s, outcome): {found}")
    return found


# ------------------------------------------------------------------ SIGKILL, then resume
def test_sigkill_debug_run_then_resume_matches_uninterrupted(tmp_path, capsys, one_thread):
    _kill_trials(tmp_path, capsys, "train", "debug", DEBUG, range(3), _same_logs)


@pytest.mark.slow
def test_sigkill_debug_run_more_trials(tmp_path, capsys, one_thread):
    _kill_trials(tmp_path, capsys, "train", "debug", DEBUG, range(3, 13), _same_logs)


def test_sigkill_on_policy_run_then_resume_matches_uninterrupted(tmp_path, capsys, one_thread):
    _kill_trials(tmp_path, capsys, "train", "debug", PPO, [0], _same_logs)


@pytest.mark.slow
def test_sigkill_on_policy_more_trials(tmp_path, capsys, one_thread):
    _kill_trials(tmp_path, capsys, "train", "debug", PPO, range(1, 6), _same_logs)


def _pretrain_preset(tmp_path: Path) -> Path:
    from visrep.data.datasets import DatasetWriter

    rng = np.random.default_rng(2)
    writer = DatasetWriter({"frame_skip": 1, "frame_stack": 2})
    for _ in range(2):
        writer.add_episode(rng.integers(0, 255, (10, 1, 96, 96), dtype=np.uint8),
                           rng.random((10, 3)).astype(np.float32), np.zeros(10, np.float32))
    data = writer.dataset().save(tmp_path / "d.npz")
    preset = tmp_path / "tiny-pretrain.yaml"
    preset.write_text(
        "encoder: {name: conv6, channels: [4, 4, 4, 4, 4, 4], final_relu: false}\n"
        "objective: {name: vae}\n"
        f"pretrain: {{dataset: {data}, epochs: 40, batch_size: 4, checkpoint_every_epochs: 1, figures: false}}\n"
        "seed: 3\n")
    return preset


def _same_pretrain(run_dir: Path, straight: Path) -> None:
    strip = [[{k: v for k, v in r.items() if k != "seconds"} for r in read_csv(d / "train.csv")]
             for d in (run_dir, straight)]
    assert strip[0] == strip[1]
    a, b = (torch.load(checkpoint.latest(d), weights_only=True)["agent"]["encoder"] for d in (straight, run_dir))
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_sigkill_pretrain_then_resume_matches_uninterrupted(tmp_path, capsys, one_thread):
    preset = str(_pretrain_preset(tmp_path))
    _kill_trials(tmp_path, capsys, "pretrain", preset, FAST, [0], _same_pretrain)


# ------------------------------------------------------------------ a crash inside the checkpoint write
@pytest.fixture(scope="module")
def straight_debug(tmp_path_factory) -> Path:
    torch.set_num_threads(1)
    runs = tmp_path_factory.mktemp("straight") / "runs"
    assert cli.main(["train", "debug", f"runs_dir={runs}", *DEBUG]) == 0
    return _run_dir(runs)


def test_crash_between_replay_file_and_model_file_resumes_from_previous(tmp_path, capsys, monkeypatch,
                                                                       straight_debug, one_thread):
    real_save = torch.save

    def disk_full_at_750(obj, f, *args, **kwargs):
        name = str(getattr(f, "name", f))
        if name.endswith("step_0000000750.pt.tmp"):
            f.write(b"\x80half a checkpoint")
            raise OSError(errno.ENOSPC, "No space left on device (injected)", name)
        return real_save(obj, f, *args, **kwargs)

    runs = tmp_path / "runs"
    monkeypatch.setattr(torch, "save", disk_full_at_750)
    assert cli.main(["train", "debug", f"runs_dir={runs}", *DEBUG]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("visrep train: ")]
    assert len(err) == 1 and "No space left" in err[0] and "step_0000000750.pt.tmp" in err[0], err
    assert "DiskSpaceError: no space for" in err[0] and "step_0000000500.pt" in err[0], err  # names the one kept
    run_dir = _run_dir(runs)
    folder = checkpoint.checkpoint_dir(run_dir)
    # the half-written model file and the replay written just before it are gone: a full disk gets its space back
    assert not (folder / "step_0000000750.replay.npz").exists() and not (folder / "step_0000000750.pt.tmp").exists()
    assert checkpoint.latest(run_dir).name == "step_0000000500.pt"
    monkeypatch.setattr(torch, "save", real_save)
    assert cli.main(["train", "--resume", str(run_dir)]) == 0
    _same_logs(run_dir, straight_debug)


def test_truncated_newest_checkpoint_and_tmp_files_resume_from_previous(tmp_path, capsys, straight_debug,
                                                                        one_thread):
    run_dir = tmp_path / "run"
    shutil.copytree(straight_debug, run_dir)
    folder = checkpoint.checkpoint_dir(run_dir)
    newest = folder / "step_0000001000.pt"
    data = newest.read_bytes()
    newest.write_bytes(data[: len(data) // 2])  # as if a non-atomic copy of the run was cut short
    (folder / "step_0000001250.pt.tmp").write_bytes(data[: len(data) // 3])
    (folder / "step_0000001250.replay.npz.tmp.npz").write_bytes(b"PK\x03\x04truncated")
    capsys.readouterr()
    assert cli.main(["train", "--resume", str(run_dir)]) == 0
    err = capsys.readouterr().err
    assert "step_0000001000.pt" in err and "step_0000000750.pt" in err, err  # names the bad one and the one used
    _same_logs(run_dir, straight_debug)
