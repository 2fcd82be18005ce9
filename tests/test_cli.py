"""End to end on the fake env: train, checkpoint round trip, resume equivalence, eval, report, errors."""

import csv
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from visrep import checkpoint, config, rundir
from visrep.cli import main
from visrep.log import read_csv
from visrep.train.off_policy import OffPolicyTrainer

FAST = ["progress=false", "tensorboard=false"]


def eval_rows(run_dir: Path) -> list[tuple[int, float]]:
    with (run_dir / "eval.csv").open() as f:
        return [(int(r["frame"]), float(r["return_mean"])) for r in csv.DictReader(f)]


def only_run(root: Path) -> Path:
    runs = [p.parent for p in root.rglob("config.yaml")]
    assert len(runs) == 1, runs
    return runs[0]


def test_train_debug_end_to_end(tmp_path):
    assert main(["train", "debug", f"runs_dir={tmp_path}", "seed=3", "progress=false", "tensorboard=true",
                 "save_video=true"]) == 0
    run_dir = only_run(tmp_path)
    assert list((run_dir / "videos").glob("*.mp4")) and list((run_dir / "tb").iterdir())
    for name in ("config.yaml", "manifest.json", "eval.csv", "train.csv"):
        assert (run_dir / name).is_file(), name
    rows = eval_rows(run_dir)
    assert rows[0][0] == 0 and len(rows) >= 2
    assert checkpoint.latest(run_dir) is not None
    assert main(["eval", str(run_dir), "episodes=2"]) == 0
    assert (run_dir / "eval_2ep.json").is_file()
    assert main(["report", str(tmp_path), "--out", str(tmp_path / "report")]) == 0
    assert (tmp_path / "report" / "curves.png").stat().st_size > 0


def test_run_dirs_are_never_overwritten(tmp_path):
    cfg = config.load("debug", [f"runs_dir={tmp_path}"])
    assert rundir.create_run_dir(cfg) != rundir.create_run_dir(cfg)


def test_checkpoint_round_trip_gives_identical_actions(tmp_path):
    cfg = config.load("debug", [f"runs_dir={tmp_path}", "frames=500", *FAST])
    run_dir = rundir.create_run_dir(cfg)
    trainer = OffPolicyTrainer(cfg, run_dir)
    trainer.run()
    other = OffPolicyTrainer(cfg, tmp_path / "other")
    other.agent.load_state_dict(checkpoint.load(run_dir)["agent"])
    obs = np.random.default_rng(0).integers(0, 256, trainer.env.observation_space.shape, dtype=np.uint8)
    assert np.array_equal(trainer.agent.act(obs, 0, True), other.agent.act(obs, 0, True))


def losses(run_dir: Path) -> list[tuple[str, str]]:
    return [(r["frame"], r["critic/loss"]) for r in read_csv(run_dir / "train.csv") if r.get("critic/loss")]


# SVEA draws a random conv per sample every update: its randomness must be in the checkpoint too
@pytest.mark.parametrize("extra", [[], ["agent.svea=true"]], ids=["sac", "svea"])
def test_resume_is_equivalent_to_an_uninterrupted_run(tmp_path, extra):
    straight = config.load("debug", [f"runs_dir={tmp_path / 'a'}", "seed=7", *FAST, *extra])
    run_a = rundir.create_run_dir(straight)
    OffPolicyTrainer(straight, run_a).run()
    half = config.load("debug", [f"runs_dir={tmp_path / 'b'}", "seed=7", "frames=750", *FAST, *extra])
    run_b = rundir.create_run_dir(half)
    OffPolicyTrainer(half, run_b).run()
    full = config.from_dict({**half.to_dict(), "frames": straight.frames})
    OffPolicyTrainer(full, run_b).run(resume=True)
    assert eval_rows(run_a) == eval_rows(run_b)
    # the critic's loss, row by row, past the resume: the updates themselves repeat, not only the returns
    assert len(losses(run_a)) > 2 and losses(run_a) == losses(run_b)


def train_rows(run_dir: Path) -> list[tuple[int, str, str]]:
    with (run_dir / "train.csv").open() as f:
        rows = [r for r in csv.DictReader(f) if r.get("episode_return")]
    return [(int(r["frame"]), r["episode"], r["episode_return"]) for r in rows]


def checkpoint_frame(run_dir: Path) -> int:
    return int(checkpoint.latest(run_dir).stem.split("_")[1])


def test_sigterm_then_resume_matches_straight_run(tmp_path):
    env = {**os.environ, "MUJOCO_GL": "egl"}
    args = [sys.executable, "-m", "visrep.cli", "train", "debug", "seed=7", *FAST]
    budget = config.load("debug").frames
    subprocess.run(args + [f"runs_dir={tmp_path / 'a'}"], check=True, env=env, capture_output=True)
    proc = subprocess.Popen(args + [f"runs_dir={tmp_path / 'b'}"], env=env, stderr=subprocess.PIPE, text=True)
    run_b = None
    for _ in range(600):
        found = list((tmp_path / "b").rglob("train.csv"))
        if found and len(found[0].read_text().splitlines()) >= 8:
            run_b = found[0].parent
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert run_b is not None, f"the child never logged 7 episodes: {err[-400:]}"
    # the child must have been interrupted: a stop message naming a frame before the budget, and its checkpoint
    stopped = re.search(r"stopped at frame (\d+)", err)
    assert stopped, f"no interruption happened (the child finished before SIGTERM): {err[-400:]}"
    frame = int(stopped.group(1))
    assert 0 < frame < budget and checkpoint_frame(run_b) == frame, (frame, budget)
    assert max(f for f, _ in eval_rows(run_b)) <= frame
    resumed = subprocess.run([sys.executable, "-m", "visrep.cli", "train", "--resume", str(run_b)], check=True,
                             env=env, capture_output=True, text=True)
    # it resumed (not restarted): one train.csv row per episode, frames rising to the budget, no row twice
    frames = [f for f, _, _ in train_rows(run_b)]
    assert frames == sorted(set(frames)) and frames[-1] == budget, (frames, resumed.stderr[-400:])
    assert checkpoint_frame(run_b) == budget
    run_a = only_run(tmp_path / "a")
    assert eval_rows(run_a) == eval_rows(run_b)
    assert train_rows(run_a) == train_rows(run_b)


@pytest.mark.parametrize("argv, fragment", [
    (["train", "nosuchpreset"], "unknown preset"),
    (["train", "debug", "agent.lr=1"], "unknown key 'agent.lr'"),
    (["train", "debug", "encoder.depth=two"], "must be an integer"),
    (["frobnicate"], "unknown command"),
])
def test_cli_errors_are_one_line(argv, fragment, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert fragment in err and "\n" not in err


def test_list_and_help(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "debug" in out and "sac" in out and "dmc" in out
    assert main([]) == 0
    top = capsys.readouterr().out  # a sentence for a newcomer, not a module docstring cut mid-line
    assert "``" not in top and "visrep list" in top and "exposing" not in top
    with pytest.raises(SystemExit):
        main(["bench", "-h"])
    from visrep.commands.bench import BENCHES

    shown = capsys.readouterr().out
    assert all(name in shown for name in BENCHES)  # `bench -h` names every bench


def test_nan_loss_stops_with_one_line_and_keeps_the_last_good_checkpoint(tmp_path, monkeypatch, capsys):
    import torch

    from visrep.agents.sac import SAC

    update, calls = SAC.update, []

    def diverging(self, batch, step):
        metrics = update(self, batch, step)
        calls.append(1)
        if len(calls) >= 400:  # past the checkpoint at frame 500 (250 seed frames, one update per frame)
            with torch.no_grad():
                for p in self.critic.parameters():
                    p.fill_(float("nan"))
            metrics["critic/loss"] = float("nan")
        return metrics

    monkeypatch.setattr(SAC, "update", diverging)
    assert main(["train", "debug", f"runs_dir={tmp_path}", *FAST]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "critic/loss = nan at frame" in err and "last good checkpoint" in err
    run_dir = only_run(tmp_path)
    last = checkpoint.latest(run_dir)
    assert last is not None and int(last.stem.split("_")[1]) <= 650
    state = checkpoint.load(last)
    assert all(torch.isfinite(v).all() for v in state["agent"]["critic"].values())


def test_check_losses_looks_at_losses_only():
    from visrep.train.guards import NonFiniteLoss, check_losses

    check_losses({"critic/loss": 1.0, "critic/q": float("nan")}, "frame 1", "run")  # a nan Q is not a loss
    with pytest.raises(NonFiniteLoss, match="vae/loss = inf at iteration 7"):
        check_losses({"vae/loss": float("inf")}, "iteration 7", "run")
