"""Rebuilding a run from its directory: ``train/builders.load_run`` is the one way, for every file a run
keeps (a checkpoint, ``best.pt``) and every user of it (``visrep eval``, ``visrep.load``, the best-agent
table, frame collection along a run's checkpoints, the expert recorder). Canonical fast test of the room."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

import visrep
from visrep import checkpoint, config, rundir
from visrep.log import read_csv

pytestmark = pytest.mark.usefixtures("one_thread")
TINY = ["frames=600", "seed_frames=200", "eval_every_frames=300", "eval_episodes=2", "checkpoint_every_frames=300",
        "progress=false"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A short `debug` run (fake pixels, SAC): checkpoints at 300 and 600 frames, and its best.pt."""
    torch.set_num_threads(1)
    return visrep.train("debug", *TINY, seed=3, runs_dir=str(tmp_path_factory.mktemp("rebuild"))).run_dir


def _by_hand(run_dir, file):
    """The reference: the agent built from config.yaml on the CPU, each part loaded from ``file``."""
    from visrep.train.builders import build_agent, build_eval_env

    cfg = rundir.load_run_config(run_dir, save=False)
    env = build_eval_env(cfg)
    agent = build_agent(cfg, env.observation_space, env.action_space, torch.device("cpu"))
    state = torch.load(file, map_location="cpu", weights_only=True)["agent"]
    if "parts" not in state and set(state) == set(agent.parts()):  # best.pt: the parts' weights only
        for name, module in agent.parts().items():
            module.load_state_dict(state[name])
    else:
        agent.load_state_dict(state)
    return cfg, agent, env


def _same_weights(a, b):
    for name, module in a.parts().items():
        other = b.parts()[name].state_dict()
        for key, value in module.state_dict().items():
            assert torch.equal(value, other[key]), f"{name}.{key}"


def test_load_run_reads_a_checkpoint_and_best_pt_alike(run_dir):
    from visrep.train.builders import load_run

    best = run_dir / "best.pt"
    run = load_run(run_dir, best)
    _, reference, env = _by_hand(run_dir, best)
    env.close()
    _same_weights(run.agent, reference)
    assert run.path == best and run.state["frame"] in (0, 300, 600)
    newest = checkpoint.list_checkpoints(run_dir)[-1]
    latest = load_run(run_dir)
    _, reference, env = _by_hand(run_dir, newest)
    env.close()
    _same_weights(latest.agent, reference)
    for r in (run, latest):
        r.env.close()


def test_the_best_agent_table_evaluates_best_pt_on_the_loops_seeds(run_dir, capsys):
    """``report --best-agent N`` (train/best.py): best.pt's weights, the loops' evaluation seeds; ``visrep
    eval RUN --checkpoint RUN/best.pt`` gives the same row."""
    import json

    from visrep import cli
    from visrep.train.best import evaluate_best
    from visrep.train.evaluate import evaluate

    row = evaluate_best(run_dir, episodes=2)
    cfg, agent, env = _by_hand(run_dir, run_dir / "best.pt")
    expected = evaluate(agent, env, 2, cfg.seed, step=0)
    env.close()
    assert row["return_mean"] == expected["return_mean"] and row["episodes"] == 2
    capsys.readouterr()
    assert cli.main(["eval", str(run_dir), "episodes=2", "--checkpoint", str(run_dir / "best.pt")]) == 0
    assert json.loads(capsys.readouterr().out)["return_mean"] == row["return_mean"]
    assert row["best_eval_during_training"] == max(float(r["return_mean"]) for r in read_csv(run_dir / "eval.csv"))


def test_collection_along_a_runs_checkpoints_acts_with_each_of_them(run_dir):
    """``visrep collect collect.source=policy collect.checkpoints=all``: one policy per kept checkpoint,
    each the checkpoint's weights (fp32 on the CPU), its episodes deterministic when asked."""
    from visrep.train import collect as collect_module

    files = collect_module.policy_files(str(run_dir), "all")
    assert files == checkpoint.list_checkpoints(run_dir) and len(files) == 2
    env_cfg = rundir.load_run_config(run_dir, save=False).env
    cfg = config.from_dict({"env": dataclasses.asdict(env_cfg),
                            "collect": {"source": "policy", "policy": str(run_dir), "checkpoints": "all",
                                        "episodes": 2, "max_episode_frames": 30, "deterministic": True}})
    first, again = collect_module.collect(cfg), collect_module.collect(cfg)
    assert np.array_equal(first.frames, again.frames) and np.array_equal(first.actions, again.actions)
    assert first.meta["source"] == [str(f) for f in files]
    raw_cfg, skip, stack = collect_module.raw_env_config(cfg.env)
    obs_shape = (stack * 3, env_cfg.size, env_cfg.size)
    from visrep.envs import make_env

    space = make_env(raw_cfg, 0).action_space
    for file in files:
        agent = collect_module.load_policy(file, obs_shape, space)
        _, reference, env = _by_hand(run_dir, file)
        env.close()
        _same_weights(agent, reference)
