"""The sampled-policy evaluation column (``eval_sampled_episodes``): the mean-policy columns unchanged,
the sampled episodes act with ``eval_mode=False`` on the same tracks, reproducibly, and leave every
random stream of the training run where it was (issue 12 part 4)."""

from __future__ import annotations

import random

import numpy as np
import pytest
import torch

from visrep import config
from visrep.agents.ppo import PPOConfig, make_ppo
from visrep.encoders.identity import IdentityEncoder
from visrep.envs.fake import FakeConfig, make_fake
from visrep.log import read_csv
from visrep.train import on_policy
from visrep.train.evaluate import evaluate


def _ppo_and_env(seed: int = 0):
    env = make_fake(FakeConfig(from_pixels=False, frame_stack=1, episode_steps=20), seed)
    torch.manual_seed(seed)
    dim = env.observation_space.shape[0]
    agent = make_ppo(PPOConfig(hidden_dim=16), IdentityEncoder((dim,)), (dim,), env.action_space, "cpu")
    return agent, env


def test_sampled_columns_beside_unchanged_mean_columns():
    agent, env = _ppo_and_env()
    plain = evaluate(agent, env, 3, seed=5, step=0)
    both = evaluate(agent, env, 3, seed=5, step=0, sampled_episodes=3)  # the same three tracks
    assert {k: both[k] for k in plain} == plain  # the study's mean-policy protocol is untouched
    assert set(both) - set(plain) == {f"sampled_return_{s}" for s in ("mean", "std", "min", "max")}
    assert both["sampled_return_min"] <= both["sampled_return_mean"] <= both["sampled_return_max"]
    # sampled actions differ from the Beta mean, so the returns do too (equal only if eval_mode were True)
    assert both["sampled_return_mean"] != pytest.approx(both["return_mean"], abs=1e-9)


def test_sampled_episodes_leave_training_rngs_untouched_and_repeat():
    agent, env = _ppo_and_env()
    torch.manual_seed(123)
    np.random.seed(7)
    random.seed(9)
    before = (torch.get_rng_state(), np.random.get_state()[1].copy(), random.getstate())
    first = evaluate(agent, env, 1, seed=5, step=0, sampled_episodes=3)
    assert torch.equal(torch.get_rng_state(), before[0])  # PPO's Beta draws came from a private stream
    assert np.array_equal(np.random.get_state()[1], before[1]) and random.getstate() == before[2]
    torch.manual_seed(999)  # another training position: the sampled evaluation does not depend on it
    again = evaluate(agent, env, 1, seed=5, step=0, sampled_episodes=3)
    assert again["sampled_return_mean"] == first["sampled_return_mean"]


def _cfg(tmp_path, *overrides):
    base = ["paradigm=on_policy", "env.name=fake", "env.from_pixels=false", "env.frame_stack=1",
            "env.episode_steps=20", "encoder.name=identity", "agent.name=ppo", "agent.hidden_dim=32",
            "agent.batch_size=50", "agent.epochs=2", "agent.rollout_steps=100", "eval_episodes=2",
            "progress=false", "tensorboard=false", f"runs_dir={tmp_path}", "checkpoint_every_frames=0",
            "frames=300", "eval_every_frames=100"]
    return config.from_dict(config.merge({}, config.parse_overrides([*base, *overrides])))


def test_loop_logs_sampled_columns_without_changing_training(tmp_path):
    off, on = tmp_path / "off", tmp_path / "on"
    off.mkdir()
    on.mkdir()
    on_policy.run(_cfg(off), off, resume=False)
    on_policy.run(_cfg(on, "eval_sampled_episodes=3"), on, resume=False)
    evals_off, evals_on = read_csv(off / "eval.csv"), read_csv(on / "eval.csv")
    assert [r["frame"] for r in evals_on] == ["0", "100", "200", "300"]
    assert "sampled_return_mean" not in evals_off[0] and all(r["sampled_return_mean"] for r in evals_on)
    assert [r["return_mean"] for r in evals_on] == [r["return_mean"] for r in evals_off]
    # the training run is the same draw for draw: episodes and losses identical with the column on
    keys = ("episode_return", "ppo/policy_loss", "ppo/value_loss")
    rows = [[{k: r.get(k) for k in keys} for r in read_csv(d / "train.csv")] for d in (off, on)]
    assert rows[0] == rows[1]


def test_negative_sampled_episodes_is_a_config_error():
    with pytest.raises(ValueError, match="eval_sampled_episodes=-1 must be >= 0"):
        config.TrainConfig(eval_sampled_episodes=-1)
