"""Run-time encoder freezing (SAC, DrQ-v2), train vs eval mode of BatchNorm encoders, SVEA's views.

An alternating schedule freezes and unfreezes the encoder between stages: while frozen no encoder
weight moves (the heads still learn), the critic optimizer keeps the encoder's Adam state, and SAC's
encoder target keeps tracking the (fixed) online encoder. Acting and target passes run the encoder in
eval mode (BatchNorm on its running statistics, which they leave alone); updates run in train mode.
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
import torch
from torch import nn

from visrep.agents.drqv2 import DrQv2, DrQv2Config
from visrep.agents.sac import SAC, SACConfig
from visrep.encoders.base import Encoder
from visrep.encoders.conv import ConvConfig, make_conv
from visrep.encoders.pretrained import freeze_
from visrep.errors import ConfigError
from visrep.types import Batch

OBS = (6, 16, 16)
SPACE = gym.spaces.Box(-1, 1, (2,), np.float32)


def batch(n: int = 8, seed: int = 0) -> Batch:
    g = torch.Generator().manual_seed(seed)
    obs = torch.randint(0, 256, (n, *OBS), dtype=torch.uint8, generator=g)
    return Batch(obs=obs, action=torch.rand(n, 2, generator=g) * 2 - 1, reward=torch.rand(n, 1, generator=g),
                 discount=torch.full((n, 1), 0.99), next_obs=obs.roll(1, 0))


def conv_encoder() -> Encoder:
    return make_conv(ConvConfig(depth=2, channels=8, feature_dim=16), OBS)


def bn_encoder() -> Encoder:
    """A tiny BatchNorm trunk (as in the ResNet / VGG encoders) under the usual head."""
    trunk = nn.Sequential(nn.Conv2d(OBS[0], 4, 3, stride=2), nn.BatchNorm2d(4), nn.ReLU())
    return Encoder(OBS, trunk, feature_dim=16, layer_norm=True, tanh=True)


def make(kind: str, encoder: Encoder):
    torch.manual_seed(0)
    if kind == "sac":  # every update also steps the targets and the actor
        cfg = SACConfig(batch_size=8, hidden_dim=32, augment="shift", actor_update_every=1,
                        critic_target_update_every=1)
        return SAC(cfg, encoder, OBS, SPACE, torch.device("cpu"))
    return DrQv2(DrQv2Config(batch_size=8, hidden_dim=32), encoder, OBS, SPACE, torch.device("cpu"))


def snapshot(module: nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def changed(before: dict[str, torch.Tensor], module: nn.Module) -> bool:
    return any(not torch.equal(before[k], v) for k, v in module.state_dict().items())


@pytest.mark.parametrize("kind", ["sac", "drqv2"])
def test_freeze_stops_every_encoder_weight_and_unfreeze_resumes_with_its_adam_state(kind):
    agent = make(kind, conv_encoder())
    agent.update(batch(seed=1), step=1)  # a trained stage: the encoder has Adam moments
    first = next(agent.encoder.parameters())
    steps_before = float(agent.critic_opt.state[first]["step"])
    moment_before = agent.critic_opt.state[first]["exp_avg"].clone()

    agent.set_encoder_trainable(False)
    assert agent.frozen and not agent.encoder.training
    assert not any(p.requires_grad for p in agent.encoder.parameters())
    encoder, actor, critic = snapshot(agent.encoder), snapshot(agent.actor), snapshot(agent.critic)
    agent.update(batch(seed=2), step=2)
    assert not changed(encoder, agent.encoder), "a frozen encoder must not move"
    assert changed(actor, agent.actor) and changed(critic, agent.critic), "the heads still learn"
    assert float(agent.critic_opt.state[first]["step"]) == steps_before  # Adam skipped it
    assert torch.equal(agent.critic_opt.state[first]["exp_avg"], moment_before)

    agent.set_encoder_trainable(True)
    assert not agent.frozen and agent.encoder.training
    agent.update(batch(seed=3), step=3)
    assert changed(encoder, agent.encoder), "an unfrozen encoder learns again"
    assert float(agent.critic_opt.state[first]["step"]) == steps_before + 1  # the same Adam state, one step on


@pytest.mark.parametrize("kind", ["sac", "drqv2"])
def test_an_encoder_built_frozen_learns_once_unfrozen(kind):
    agent = make(kind, freeze_(conv_encoder()))  # encoder.freeze=true: a decoupled stage's start
    assert agent.frozen
    encoder = snapshot(agent.encoder)
    agent.update(batch(), step=2)
    assert not changed(encoder, agent.encoder)
    agent.set_encoder_trainable(True)
    agent.update(batch(seed=1), step=3)
    assert changed(encoder, agent.encoder), "the critic optimizer must hold the encoder built frozen"


def test_sac_encoder_target_tracks_the_frozen_encoder():
    agent = make("sac", conv_encoder())
    with torch.no_grad():  # a target that differs from the online encoder, so the EMA's direction shows
        for p in agent.encoder_target.parameters():
            p.add_(torch.randn_like(p))
    agent.set_encoder_trainable(False)
    online, target = snapshot(agent.encoder), snapshot(agent.encoder_target)
    agent.update(batch(), step=2)
    assert not changed(online, agent.encoder)  # a reversed EMA would pull the online encoder to the target
    tau = agent.cfg.encoder_tau
    for name, p in agent.encoder_target.state_dict().items():
        torch.testing.assert_close(p, target[name] + tau * (online[name] - target[name]))


@pytest.mark.parametrize("kind", ["sac", "drqv2"])
def test_acting_and_target_passes_leave_batchnorm_statistics_alone(kind):
    agent = make(kind, bn_encoder())
    bn = agent.encoder.trunk[1]
    stats = snapshot(bn)
    obs = batch().obs[0].numpy()
    for eval_mode in (False, True):
        agent.act(obs, step=0, eval_mode=eval_mode)  # one frame: train-mode BatchNorm would use its own stats
    assert not changed(stats, bn), "acting must run BatchNorm on its running statistics"
    assert agent.encoder.training  # and leave the encoder in train mode for the updates
    with torch.no_grad():  # the action is the eval-mode encoder's
        agent.encoder.eval()
        expected = agent.act(obs, step=0, eval_mode=True)
        agent.encoder.train()
    np.testing.assert_array_equal(agent.act(obs, step=0, eval_mode=True), expected)

    agent.update(batch(), step=2)
    assert changed(stats, bn), "an update runs the encoder in train mode"
    assert int(bn.num_batches_tracked) == 1  # the critic pass only: the target pass ran in eval mode


def test_frozen_batchnorm_encoder_keeps_its_statistics_through_updates():
    agent = make("sac", bn_encoder())
    agent.set_encoder_trainable(False)
    stats = snapshot(agent.encoder.trunk[1])
    agent.update(batch(), step=2)
    assert not changed(stats, agent.encoder.trunk[1]) and not agent.encoder.training


def test_svea_refuses_extra_critic_views():
    with pytest.raises(ConfigError, match=r"agent\.svea=true .* agent\.m_q=2; set agent\.m_q=1"):
        SACConfig(svea=True, m_q=2)
    SACConfig(svea=True, m_q=1, k_target=2)  # K target views are fine: SVEA averages its target too
    agent = make("sac", conv_encoder())
    agent.cfg = dataclasses.replace(agent.cfg, svea=True)
    views, weights = agent._critic_views(batch().obs)
    assert views.shape[0] == 2 * 8 and weights == [agent.cfg.svea_alpha, agent.cfg.svea_beta]


@pytest.mark.parametrize("preset,obs,space", [
    ("aic/cartpole_swingup-sac-random-resnet18-quick", (9, 84, 84), SPACE),
    ("vizdoom/medikit-dqn-random-quick", (9, 64, 64), gym.spaces.Discrete(3)),
])
def test_random_encoder_controls_train_their_heads_on_an_encoder_that_never_moves(preset, obs, space):
    """Issue 29's controls: the heavy encoder frozen at initialisation (BatchNorm on its initial running
    statistics) from the preset alone; an update moves the heads, not one encoder value."""
    from visrep import config
    from visrep.train.builders import build_agent

    cfg = config.load(preset, ["agent.batch_size=4", "precision=fp32"])
    torch.manual_seed(0)
    agent = build_agent(cfg, obs, space, torch.device("cpu"))
    assert agent.frozen and not agent.encoder.training
    g = torch.Generator().manual_seed(0)
    o = torch.randint(0, 256, (4, *obs), dtype=torch.uint8, generator=g)
    action = (torch.rand(4, 2, generator=g) * 2 - 1) if space.shape else torch.randint(0, space.n, (4,), generator=g)
    b = Batch(obs=o, action=action, reward=torch.rand(4, 1, generator=g), discount=torch.full((4, 1), 0.99),
              next_obs=o.roll(1, 0))
    encoder = snapshot(agent.encoder)
    heads = {name: snapshot(getattr(agent, name)) for name in ("critic", "actor", "q") if hasattr(agent, name)}
    assert heads
    for step in range(1, 4):
        agent.update(b, step=step)
    assert not changed(encoder, agent.encoder), "the control's encoder must stay at its initialisation"
    assert all(changed(before, getattr(agent, name)) for name, before in heads.items()), "the heads learn"
