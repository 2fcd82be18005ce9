"""AIC agent: gradient isolation per stage, the Eq. 2 EMA, adaptors, shapes, bf16, checkpoints.

The representation heads come from ``objectives/topology.py`` and ``objectives/dynamics.py``; these
tests use small stand-ins with the agreed interfaces, so they check the agent's wiring only.
"""

from __future__ import annotations

import io

import gymnasium as gym
import numpy as np
import pytest
import torch
from torch import nn

from visrep import registry
from visrep.agents.aic import AIC, AICConfig, make_aic
from visrep.encoders.adaptor import MomentumAdaptorEncoder, adaptable_convs, momentum_source_weight
from visrep.encoders.conv import Conv4Config, ConvConfig, make_conv
from visrep.encoders.resnet import ResNetConfig, make_resnet
from visrep.errors import ConfigError
from visrep.types import Batch

pytestmark = pytest.mark.usefixtures("one_thread")

SMALL = (9, 32, 32)
SPACE = gym.spaces.Box(-1, 1, (2,), np.float32)


class StandInDistillation(nn.Module):
    """TopologyDistillation's interface: mean-normalised squared-distance adjacencies, W on the student."""

    def __init__(self, dim: int, eps: float):
        super().__init__()
        self.w, self.eps = nn.Linear(dim, dim, bias=False), eps

    def loss(self, z_online, z_teacher):
        def adjacency(z):
            a = torch.cdist(z, z).pow(2)
            return a / a.mean().clamp_min(1e-8)

        loss = ((adjacency(z_teacher) - adjacency(self.w(z_online))).pow(2) - self.eps).clamp_min(0).mean()
        return loss, {"trans/loss": loss.item()}


class StandInDynamics(nn.Module):
    """DynamicsHeads' interface: reward, next state and a (pooled) next-observation decoder."""

    def __init__(self, repr_dim: int, action_dim: int, obs_shape: tuple, hidden_dim: int):
        super().__init__()
        self.reward = nn.Linear(repr_dim + action_dim, 1)
        self.next_state = nn.Linear(repr_dim + action_dim, repr_dim)
        self.decoder = nn.Linear(repr_dim, obs_shape[0] * 4 * 4)

    def terms(self, z, action, reward, next_z, next_obs):
        self.seen = {"reward": reward.detach().clone(), "next_obs": next_obs.detach().clone()}
        za = torch.cat([z, action], 1)
        predicted = self.next_state(za)
        target_obs = nn.functional.adaptive_avg_pool2d(next_obs.float() / 255.0, 4).flatten(1)
        return {"reward": (self.reward(za) - reward).pow(2).mean(), "state": (predicted - next_z).pow(2).sum(1).mean(),
                "dec": (self.decoder(predicted) - target_obs).pow(2).mean()}


def conv_encoder(obs_shape=SMALL):
    return make_conv(ConvConfig(depth=4, channels=8, feature_dim=16, tanh=False), obs_shape)


def resnet_encoder(obs_shape=SMALL):  # BatchNorm: buffers that a train-mode pass would move
    return make_resnet(ResNetConfig(width=4, feature_dim=16), obs_shape)


def build(encoder_fn=conv_encoder, obs_shape=SMALL, seed=0, precision="fp32", channels_last=False, **overrides):
    torch.manual_seed(seed)
    cfg = AICConfig(**{"hidden_dim": 32, "actor_update_every": 1, "critic_target_update_every": 1, **overrides})
    encoder = encoder_fn(obs_shape)
    return AIC(cfg, encoder, obs_shape, SPACE, torch.device("cpu"), StandInDistillation(encoder.repr_dim, 1e-3),
               StandInDynamics(encoder.repr_dim, 2, obs_shape, 32), precision, channels_last)


def batch(obs_shape=SMALL, size=6, seed=1) -> Batch:
    g = torch.Generator().manual_seed(seed)
    obs = torch.randint(0, 256, (size + 1, *obs_shape), dtype=torch.uint8, generator=g)
    return Batch(obs=obs[:-1], action=torch.rand(size, 2, generator=g) * 2 - 1,
                 reward=torch.rand(size, 1, generator=g), discount=torch.full((size, 1), 0.99), next_obs=obs[1:])


def snapshot(module: nn.Module) -> dict[str, torch.Tensor]:
    """Parameters and buffers (BatchNorm statistics included)."""
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def same(module: nn.Module, before: dict) -> bool:
    return all(torch.equal(v, before[k]) for k, v in module.state_dict().items())


def moved_params(module: nn.Module, before: dict) -> list[str]:
    state = module.state_dict()
    return [k for k, _ in module.named_parameters() if not torch.equal(state[k], before[k])]


def perturb_(module: nn.Module, scale: float = 0.1, seed: int = 3) -> None:
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in module.parameters():
            p.add_(torch.randn(p.shape, generator=g) * scale)


# ---------------------------------------------------------------- f^m (Eq. 1)
def test_adaptors_sit_beside_every_3x3_conv_and_start_as_the_momentum_copy():
    conv, resnet = conv_encoder(), resnet_encoder()
    assert len(MomentumAdaptorEncoder(conv).adaptors) == 4
    # ResNet-18: two 3x3 convs in each of 8 BasicBlocks; the 7x7 stem and 1x1 shortcuts get none
    fm = MomentumAdaptorEncoder(resnet)
    assert len(fm.adaptors) == 16 == len(adaptable_convs(resnet))
    assert all(not a.weight.any() and a.bias is None for a in fm.adaptors)
    obs = batch().obs
    with torch.no_grad():
        assert torch.equal(fm(obs), resnet.eval()(obs))  # zero adaptors: f^m is the momentum copy
        assert not any(p.requires_grad for p in fm.momentum.parameters())


@pytest.mark.parametrize("padding", [0, 1], ids=["unpadded-drq", "padded-resnet"])
def test_adaptor_adds_a_1x1_conv_on_the_conv_output_grid(padding):
    torch.manual_seed(0)
    net = nn.Sequential(nn.Conv2d(3, 5, 3, stride=2, padding=padding))
    net.repr_dim, net.encode_trunk = 5, None  # MomentumAdaptorEncoder reads repr_dim only
    fm = MomentumAdaptorEncoder(net)
    beta = torch.randn(5, 3, 1, 1)
    fm.adaptors[0].weight.data.copy_(beta)
    x = torch.randn(2, 3, 11, 11)
    crop = x if padding else x[..., 1:-1, 1:-1]
    expected = net[0](x) + nn.functional.conv2d(crop, beta, stride=2)  # Eq. 1: theta * x + beta * x
    fm.adaptors[0].weight.requires_grad_(True)
    torch.testing.assert_close(fm.momentum(x), expected)  # side by side (a graph for beta)
    with torch.no_grad():
        torch.testing.assert_close(fm.momentum(x), expected)  # beta folded into the centre tap
    assert list(fm.momentum.state_dict()) == list(net.state_dict())  # keys (and EMA pairs) unchanged


# ---------------------------------------------------------------- Eq. 2
@pytest.mark.parametrize("convention, weight", [("printed", 0.95), ("usual", 0.05)])
def test_ema_moves_by_the_configured_factor_in_the_configured_direction(convention, weight):
    agent = build(resnet_encoder, momentum_convention=convention, momentum_update="stage")
    assert momentum_source_weight(0.05, convention) == weight
    perturb_(agent.encoder)
    old_m, online = snapshot(agent.momentum.momentum), snapshot(agent.encoder)
    assert agent.sync_momentum() is True
    for key, value in agent.momentum.momentum.named_parameters():
        expected = old_m[key] + weight * (online[key] - old_m[key])  # theta^m moves `weight` of the way
        torch.testing.assert_close(value.data, expected, rtol=0, atol=1e-6)
    for key, value in agent.momentum.momentum.named_buffers():
        assert torch.equal(value, online[key]), key  # BatchNorm statistics: copied
    per_step = build(momentum_update="representation_step")
    assert per_step.sync_momentum() is False  # the EMA runs in each representation step instead


# ---------------------------------------------------------------- cadence
@pytest.mark.parametrize("env_step", [625, 1250])  # the env step of a greedy policy stage, odd or even
def test_policy_stage_cadence_counts_td_steps_not_the_constant_env_step(env_step):
    # defect (issue 12): a greedy policy stage runs all its TD steps at one env step; with `step % 2` the
    # actor and target updated on every step of an even stage and never in an odd one
    agent = build(actor_update_every=2, critic_target_update_every=2)
    data = batch()
    updated = ["actor/loss" in agent.update(data, env_step) for _ in range(6)]
    assert updated == [True, False] * 3
    state = agent.state_dict()
    assert state["td_updates"] == 6
    again = build(actor_update_every=2, critic_target_update_every=2)
    again.load_state_dict(state)  # a resumed run keeps the phase
    assert "actor/loss" in again.update(data, env_step) and "actor/loss" not in again.update(data, env_step)


# ---------------------------------------------------------------- what each stage trains
def test_td_step_on_the_momentum_policy_moves_only_the_adaptors_and_the_sac_heads():
    agent = build(resnet_encoder, momentum_update="stage", policy_encoder="momentum")
    perturb_(agent.encoder)  # theta^o != theta^m: an EMA hidden in the TD step would show
    with torch.no_grad():
        for adaptor in agent.momentum.adaptors:
            adaptor.weight.normal_(0, 0.01)  # gradients into earlier adaptors flow through later ones
    frozen = {name: snapshot(m) for name, m in [("online", agent.encoder), ("momentum", agent.momentum.momentum),
                                                ("distillation", agent.distillation), ("dynamics", agent.dynamics)]}
    trained = {name: snapshot(m) for name, m in [("adaptors", agent.momentum.adaptors), ("critic", agent.critic),
                                                 ("actor", agent.actor), ("critic_target", agent.critic_target)]}
    metrics = agent.update(batch(), step=0)
    assert all(np.isfinite(v) for v in metrics.values()) and "actor/loss" in metrics
    for name, module in [("online", agent.encoder), ("momentum", agent.momentum.momentum),
                         ("distillation", agent.distillation), ("dynamics", agent.dynamics)]:
        assert same(module, frozen[name]), f"{name} moved in a TD step"
    for name, module in [("adaptors", agent.momentum.adaptors), ("critic", agent.critic), ("actor", agent.actor),
                         ("critic_target", agent.critic_target)]:
        still = [k for k, _ in module.named_parameters() if k not in moved_params(module, trained[name])]
        assert not still, f"{name}: {still} did not move"


def test_representation_step_trains_the_online_encoder_and_its_heads_only():
    agent = build(resnet_encoder, momentum_update="stage", representation_td=False)
    with torch.no_grad():
        for adaptor in agent.momentum.adaptors:
            adaptor.weight.normal_(0, 0.01)
    kept = {name: snapshot(getattr(agent, name)) for name in ("momentum", "critic", "critic_target", "actor")}
    before = {name: snapshot(getattr(agent, name)) for name in ("encoder", "distillation", "dynamics")}
    log_alpha = agent.log_alpha.item()
    metrics = agent.representation_update(batch(), step=0)
    assert np.isfinite(metrics["representation/loss"]) and metrics["representation/trans"] >= 0
    for name in kept:  # f^m (theta^m and beta) and the SAC heads stay
        assert same(getattr(agent, name), kept[name]), f"{name} moved in a representation step"
    assert agent.log_alpha.item() == log_alpha
    for name in before:
        module = getattr(agent, name)
        assert len(moved_params(module, before[name])) == len(list(module.named_parameters())), name


def test_oscillation_indicator_reads_the_online_encoders_representation_gradient():
    # agent.oscillation_window=2: after two representation steps the indicator is
    # (|g1| + |g2|) / |g1 + g2| of f^o's last conv gradient (the TD steps in between do not count)
    from visrep.oscillation import last_conv_weight
    from visrep.train.instruments import Oscillation
    agent, data = build(oscillation_window=2), batch()
    Oscillation(2).attach(agent)  # as a run's instruments attach it (train/instruments.py)
    weight, grads = last_conv_weight(agent.encoder), []
    first = agent.representation_update(data, step=0)
    grads.append(weight.grad.detach().clone())
    agent.update(batch(seed=4), step=0)  # a TD step: f^o gets no gradient, the meter sees nothing
    second = agent.representation_update(batch(seed=2), step=1)
    grads.append(weight.grad.detach().clone())
    assert "diagnostics/oscillation" not in first
    expected = (grads[0].norm() + grads[1].norm()) / (grads[0] + grads[1]).norm()
    assert second["diagnostics/oscillation"] == pytest.approx(expected.item(), rel=1e-5)
    assert "diagnostics/oscillation" not in build().representation_update(data, step=0)  # off by default


def test_per_step_momentum_is_the_ema_of_the_pre_step_online_weights():
    # Alg. 1 order: EMA (line 8) before the online step (line 11); the online step's gradient never
    # reaches theta^m, so theta^m after the step is exactly the EMA of theta^o before it
    agent = build(resnet_encoder, momentum_update="representation_step")
    perturb_(agent.encoder)
    old_m, online = snapshot(agent.momentum.momentum), snapshot(agent.encoder)
    agent.representation_update(batch(), step=0)
    for key, value in agent.momentum.momentum.named_parameters():
        torch.testing.assert_close(value.data, old_m[key] + 0.95 * (online[key] - old_m[key]), rtol=0, atol=1e-6)
    assert moved_params(agent.encoder, online)


def test_representation_td_option_runs_alg1_line9_in_the_representation_step():
    agent = build(representation_td=True, momentum_update="stage")
    adaptors = snapshot(agent.momentum.adaptors)
    metrics = agent.representation_update(batch(), step=0)
    assert "critic/loss" in metrics and moved_params(agent.momentum.adaptors, adaptors)


def test_policy_stage_leaves_the_frozen_online_encoder_bit_identical():
    agent = build(resnet_encoder, momentum_update="stage")
    perturb_(agent.encoder)
    agent.set_encoder_trainable(False)
    online, momentum = snapshot(agent.encoder), snapshot(agent.momentum.momentum)
    for step in range(3):
        agent.update(batch(seed=step), step)
        agent.act(batch().obs[0].numpy(), step, eval_mode=False)
    assert same(agent.encoder, online) and not agent.encoder.training  # BatchNorm buffers included
    assert same(agent.momentum.momentum, momentum)
    with pytest.raises(RuntimeError, match="set_encoder_trainable"):
        agent.representation_update(batch(), 0)
    agent.set_encoder_trainable(True)
    assert agent.encoder.training and all(p.requires_grad for p in agent.encoder.parameters())


# ---------------------------------------------------------------- shapes, precision, checkpoints
@pytest.mark.parametrize("obs_shape", [(9, 84, 84), (9, 84, 420)], ids=["84x84", "84x420"])
@pytest.mark.parametrize("encoder_fn", [conv_encoder, resnet_encoder], ids=["conv4", "resnet18"])
def test_shapes_at_study_resolutions(obs_shape, encoder_fn):
    agent = build(encoder_fn, obs_shape)
    data = batch(obs_shape, size=3)
    assert agent.momentum(data.obs).shape == agent.encoder(data.obs).shape == (3, 16)
    action = agent.act(data.obs[0].numpy(), 0, eval_mode=True)
    assert action.shape == (2,) and action.dtype == np.float32 and np.all(np.abs(action) <= 1)
    metrics = {**agent.update(data, 0), **agent.representation_update(data, 0)}
    assert all(np.isfinite(v) for v in metrics.values())


def seeded_steps(agent: AIC, data: Batch) -> tuple[dict, dict]:
    torch.manual_seed(5)  # the same policy noise for both precisions
    return agent.update(data, 0), agent.representation_update(data, 0)


def test_bf16_channels_last_losses_and_states_match_fp32():
    agents = [build(resnet_encoder), build(resnet_encoder, precision="bf16", channels_last=True),
              build(conv_encoder), build(conv_encoder, precision="bf16", channels_last=True)]
    for agent in agents:  # nonzero adaptors: a fast path that skipped them would show
        with torch.no_grad():
            for i, adaptor in enumerate(agent.momentum.adaptors):
                g = torch.Generator().manual_seed(i)
                adaptor.weight.copy_(torch.randn(adaptor.weight.shape, generator=g) * 0.3)
    data = batch(size=8)
    for fp32, bf16 in (agents[:2], agents[2:]):
        z32 = fp32._encode(fp32.momentum, data.obs)
        z16 = bf16._encode(bf16.momentum, data.obs)
        assert z16.dtype == torch.float32 and (z16 - z32).abs().max() < 0.1  # LayerNorm'd, std ~1
        (td32, rep32), (td16, rep16) = [seeded_steps(agent, data) for agent in (fp32, bf16)]
        for key in ("critic/loss", "actor/loss"):
            assert td16[key] == pytest.approx(td32[key], rel=0.05, abs=0.02), key
        assert rep16["representation/loss"] == pytest.approx(rep32["representation/loss"], rel=0.05)
        # L_trans is a difference of two normalised adjacencies: bf16's rounding of 16-d states shows
        # magnified (measured 0.817 vs 0.769 on the width-4 ResNet, 0.412 vs 0.409 on the conv)
        assert rep16["representation/trans"] == pytest.approx(rep32["representation/trans"], rel=0.1)


def test_checkpoint_round_trip_gives_identical_actions_and_continuation():
    agent = build(resnet_encoder, momentum_update="representation_step")
    for step in range(2):
        agent.representation_update(batch(seed=step), step)
        agent.update(batch(seed=step + 5), step)
    buffer = io.BytesIO()
    torch.save(agent.state_dict(), buffer)
    buffer.seek(0)
    clone = build(resnet_encoder, seed=7, momentum_update="representation_step")
    clone.load_state_dict(torch.load(buffer, weights_only=True))
    obs = batch(seed=9).obs[0].numpy()
    assert np.array_equal(agent.act(obs, 0, eval_mode=True), clone.act(obs, 0, eval_mode=True))
    outputs = []
    for a in (agent, clone):
        torch.manual_seed(11)
        outputs.append((a.act(obs, 0, eval_mode=False), a.update(batch(seed=3), 2),
                        a.representation_update(batch(seed=4), 2)))
    assert np.array_equal(outputs[0][0], outputs[1][0])
    assert outputs[0][1] == outputs[1][1] and outputs[0][2] == outputs[1][2]


# ---------------------------------------------------------------- config and factory
def test_config_refusals_are_one_line():
    with pytest.raises(ValueError, match="choose printed or usual"):
        AICConfig(momentum_convention="reversed")
    with pytest.raises(ConfigError, match="representation_step, stage"):
        AICConfig(momentum_update="epoch")
    with pytest.raises(ConfigError, match="objective.name=none"):
        make_aic(AICConfig(), conv_encoder(), SMALL, SPACE, "cpu", objective=nn.Linear(1, 1))
    with pytest.raises(ConfigError, match="Box action space"):
        build_discrete = AIC(AICConfig(), conv_encoder(), SMALL, gym.spaces.Discrete(3), "cpu",
                             StandInDistillation(16, 0.0), StandInDynamics(16, 1, SMALL, 8))
        del build_discrete
    assert registry.config_class("agent", "aic") is AICConfig
    assert registry.config_class("encoder", "conv4") is Conv4Config


def test_factory_builds_the_real_objectives_when_they_exist():
    pytest.importorskip("visrep.objectives.topology")
    pytest.importorskip("visrep.objectives.dynamics")
    agent = registry.factory("agent", "aic")(AICConfig(hidden_dim=32, dynamics_hidden_dim=32), conv_encoder(),
                                             SMALL, SPACE, torch.device("cpu"))
    metrics = {**agent.update(batch(), 0), **agent.representation_update(batch(), 0)}
    assert all(np.isfinite(v) for v in metrics.values())
