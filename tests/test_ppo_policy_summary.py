"""PPO's per-update policy summary (Beta alpha, beta, mean env action per dimension): hand values on
an actor with known heads, and its rows in train.csv (issue 12 part 4: watch the mean action move)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from gymnasium import spaces

from visrep.agents.ppo import PPOConfig, make_ppo
from visrep.encoders.identity import IdentityEncoder


def _inverse_softplus(y: float) -> float:
    return math.log(math.expm1(y))


def test_policy_summary_matches_hand_values():
    # CarRacing's space: steer [-1, 1], gas [0, 1], brake [0, 1]
    space = spaces.Box(np.array([-1, 0, 0], np.float32), np.ones(3, np.float32))
    agent = make_ppo(PPOConfig(hidden_dim=8), IdentityEncoder((4,)), (4,), space, "cpu")
    alpha, beta = torch.tensor([1.0, 3.0, 0.5]), torch.tensor([1.0, 1.0, 4.0])  # softplus outputs
    with torch.no_grad():
        for head, values in ((agent.actor.alpha_head, alpha), (agent.actor.beta_head, beta)):
            head.weight.zero_()
            head.bias.copy_(torch.tensor([_inverse_softplus(float(v)) for v in values]))
    summary = agent.policy_summary(torch.randn(10, 4))
    a, b = alpha + 1, beta + 1  # softplus + 1
    x = a / (a + b)  # the Beta mean, what evaluation acts with
    expected_action = [-1 + 2 * x[0], x[1], x[2]]  # steer 0, gas 0.8, brake 0.25
    for d in range(3):
        assert summary[f"ppo/alpha_{d}"] == pytest.approx(float(a[d]), rel=1e-5)
        assert summary[f"ppo/beta_{d}"] == pytest.approx(float(b[d]), rel=1e-5)
        assert summary[f"ppo/mean_action_{d}"] == pytest.approx(float(expected_action[d]), abs=1e-6)


def test_update_logs_the_policy_summary_for_box_actions_only():
    from tests.test_ppo import _rollout, _state_agent

    obs = np.random.default_rng(0).normal(size=(6, 2)).astype(np.float32)
    flags = [False] * 6
    for space, logged in ((None, True), (spaces.Discrete(3), False)):
        # lr 0: the weights stay, so the mean over the two equal minibatches is the rollout's summary
        agent = _state_agent(PPOConfig(rollout_steps=6, batch_size=3, epochs=1, lr=0.0), action_space=space)
        rollout = _rollout(agent, obs, [0.1] * 6, flags, flags, [o + 1 for o in obs])
        metrics = agent.update(rollout, 0)
        assert ("ppo/mean_action_0" in metrics) is logged
        if logged:
            expected = agent.policy_summary(torch.as_tensor(obs))
            assert {k: metrics[k] for k in expected} == pytest.approx(expected, rel=1e-6)
