"""SAC / DrQ / DrQ-v2: finite updates, gradient isolation, target nets move by tau only."""

import copy

import gymnasium as gym
import numpy as np
import pytest
import torch

from visrep.agents.drqv2 import DrQv2, DrQv2Config, scheduled_std
from visrep.agents.sac import SAC, SACConfig, agent_augment
from visrep.encoders.conv import ConvConfig, make_conv
from visrep.encoders.identity import IdentityConfig, make_identity
from visrep.types import Batch

OBS = (6, 16, 16)
SPACE = gym.spaces.Box(-1, 1, (2,), np.float32)


def pixel_batch(n=8, obs_shape=OBS):
    obs = torch.randint(0, 256, (n, *obs_shape), dtype=torch.uint8)
    return Batch(obs=obs, action=torch.rand(n, 2) * 2 - 1, reward=torch.rand(n, 1),
                 discount=torch.full((n, 1), 0.99), next_obs=torch.randint(0, 256, (n, *obs_shape), dtype=torch.uint8))


def small_encoder():
    return make_conv(ConvConfig(depth=2, channels=8, feature_dim=16), OBS)


def sac(**kw):
    cfg = SACConfig(batch_size=8, hidden_dim=32, **kw)
    return SAC(cfg, small_encoder(), OBS, SPACE, torch.device("cpu"))


def drqv2(**kw):
    return DrQv2(DrQv2Config(batch_size=8, hidden_dim=32, **kw), small_encoder(), OBS, SPACE, torch.device("cpu"))


@pytest.mark.parametrize("kw", [{}, {"augment": "shift", "k_target": 2, "m_q": 2}, {"augment": "shift", "svea": True},
                                {"actor_head": "shared"}])
def test_sac_update_is_finite_and_trains_encoder(kw):
    agent = sac(**kw)
    before = copy.deepcopy(agent.encoder.state_dict())
    metrics = agent.update(pixel_batch(), step=2)
    assert {"critic/loss", "actor/loss", "alpha/value"} <= set(metrics)
    assert all(np.isfinite(v) for v in metrics.values())
    changed = any(not torch.equal(before[k], v) for k, v in agent.encoder.state_dict().items())
    assert changed, "the critic loss must train the encoder"


def test_sac_actor_loss_leaves_encoder_grads_untouched():
    agent = sac()
    batch = pixel_batch()
    _, h = agent._update_critic(batch)
    for p in agent.encoder.parameters():
        p.grad = None
    for p in agent.critic.parameters():
        p.grad = None
    agent._update_actor_and_alpha(h.detach())
    assert all(p.grad is None or torch.count_nonzero(p.grad) == 0 for p in agent.encoder.parameters())
    assert any(p.grad is not None for p in agent.actor.parameters())
    assert all(p.grad is None for p in agent.critic.parameters())  # the actor loss computes no critic gradients


def test_sac_targets_move_by_tau_only():
    agent = sac(critic_tau=0.1, encoder_tau=0.3)
    params = lambda module: {name: p.detach().clone() for name, p in module.named_parameters()}  # noqa: E731
    old_critic_t, old_encoder_t = params(agent.critic_target), params(agent.encoder_target)
    agent.update(pixel_batch(), step=2)  # step % 2 == 0: targets update
    for name, p in agent.critic.named_parameters():
        expected = 0.9 * old_critic_t[name] + 0.1 * p.detach()
        torch.testing.assert_close(params(agent.critic_target)[name], expected)
    for name, p in agent.encoder.named_parameters():
        expected = 0.7 * old_encoder_t[name] + 0.3 * p.detach()
        torch.testing.assert_close(params(agent.encoder_target)[name], expected)
    # odd step: targets do not move
    snapshot = copy.deepcopy(agent.critic_target.state_dict())
    agent.update(pixel_batch(), step=3)
    for k, v in agent.critic_target.state_dict().items():
        assert torch.equal(v, snapshot[k])


def test_frozen_encoder_does_not_move_and_its_target_moves_toward_it():
    encoder = small_encoder().requires_grad_(False)
    agent = SAC(SACConfig(batch_size=8, hidden_dim=32, encoder_tau=0.3), encoder, OBS, SPACE, torch.device("cpu"))
    with torch.no_grad():  # a target that differs from the encoder: a reversed EMA would now move the encoder
        for p in agent.encoder_target.parameters():
            p.add_(torch.randn_like(p))
    before = copy.deepcopy(encoder.state_dict())
    params = lambda module: {name: p.detach().clone() for name, p in module.named_parameters()}  # noqa: E731
    old_encoder, old_target = params(encoder), params(agent.encoder_target)
    agent.update(pixel_batch(), step=2)  # step % 2 == 0: targets update
    assert all(torch.equal(before[k], v) for k, v in encoder.state_dict().items())
    for name, p in agent.encoder_target.named_parameters():
        torch.testing.assert_close(p, 0.7 * old_target[name] + 0.3 * old_encoder[name])


def test_sac_bf16_channels_last_update_is_finite():
    cfg = SACConfig(batch_size=8, hidden_dim=32, augment="shift")
    agent = SAC(cfg, small_encoder(), OBS, SPACE, torch.device("cpu"), precision="bf16", channels_last=True)
    metrics = agent.update(pixel_batch(), step=2)
    assert all(np.isfinite(v) for v in metrics.values())
    action = agent.act(np.zeros(OBS, np.uint8), 0, eval_mode=True)
    assert action.shape == (2,) and action.dtype == np.float32


def test_sac_bf16_losses_track_fp32_on_the_same_weights_and_batch():
    torch.manual_seed(0)
    fp32 = sac(augment="shift")
    cfg = SACConfig(batch_size=8, hidden_dim=32, augment="shift")
    bf16 = SAC(cfg, small_encoder(), OBS, SPACE, torch.device("cpu"), precision="bf16", channels_last=True)
    bf16.load_state_dict(fp32.state_dict())
    batch, runs = pixel_batch(), {}
    bf16.act(np.zeros(OBS, np.uint8), 0, eval_mode=True)  # the kernel probe's draws happen here (see below)
    for name, agent in (("fp32", fp32), ("bf16", bf16)):
        torch.manual_seed(1)  # the same shifts and the same policy noise
        runs[name] = agent.update(batch, step=2)
    for key in ("critic/loss", "critic/target_q", "actor/loss", "alpha/loss"):
        # bf16 keeps 8 mantissa bits (relative step 2**-8 = 0.4 %); measured gaps here are <= 0.3 %
        assert abs(runs["bf16"][key] - runs["fp32"][key]) <= 0.02 * abs(runs["fp32"][key]) + 0.005, (
            key, runs["bf16"][key], runs["fp32"][key])


def _forget_kernel_probes() -> None:
    """Clear the cached "is the fused bf16 kernel usable" probe."""
    from visrep.accel import fused

    fused.fused_available.cache_clear()


def test_first_bf16_update_of_a_process_draws_what_any_other_would():
    torch.manual_seed(0)
    cfg = SACConfig(batch_size=8, hidden_dim=32, augment="shift")
    first = SAC(cfg, small_encoder(), OBS, SPACE, torch.device("cpu"), precision="bf16", channels_last=True)
    second = copy.deepcopy(first)
    batch = pixel_batch()
    _forget_kernel_probes()  # as in a fresh process, e.g. a resumed run
    torch.manual_seed(1)
    a = first.update(batch, step=2)
    torch.manual_seed(1)
    b = second.update(batch, step=2)
    assert a == b


def test_drq_target_averages_k_views_and_loss_averages_m_views():
    """DrQ Eq. 3 (K) and Eq. 4 (M), recomputed by hand from the same seeded shifts and noise."""
    k, m = 2, 3
    agent = sac(augment="shift", k_target=k, m_q=m, init_temperature=0.5)  # alpha large enough to matter
    hand, batch, size = copy.deepcopy(agent), pixel_batch(), 8
    aug = agent_augment("shift", agent.cfg.augment_pad)
    torch.manual_seed(5)
    metrics = agent.update(batch, step=1)  # odd step: critic only
    torch.manual_seed(5)  # the update's draws, in its order: next-obs shifts, policy noise, obs shifts
    with torch.no_grad():
        next_views = aug(batch.next_obs.repeat(k, 1, 1, 1))  # (K*B, C, H, W): view j is rows j*B .. j*B+B-1
        next_action, next_log_prob, _ = hand.actor.sample(hand.encoder.encode_trunk(next_views))
        tq1, tq2 = hand.critic_target(hand.encoder_target(next_views), next_action)
        next_v = torch.min(tq1, tq2) - hand.log_alpha.exp() * next_log_prob
        targets = [batch.reward + batch.discount * next_v[j * size:(j + 1) * size] for j in range(k)]
        target = sum(targets) / k
        obs_views = aug(batch.obs.repeat(m, 1, 1, 1))
        q1, q2 = hand.critic(hand.encoder(obs_views), batch.action.repeat(m, 1))
        loss = sum(((q1[rows] - target) ** 2 + (q2[rows] - target) ** 2).mean()
                   for rows in (slice(j * size, (j + 1) * size) for j in range(m))) / m
    assert not torch.allclose(targets[0], targets[1], atol=1e-3)  # the K views really differ
    assert metrics["critic/target_q"] == pytest.approx(target.mean().item(), rel=1e-4, abs=1e-5)
    assert metrics["critic/loss"] == pytest.approx(loss.item(), rel=1e-4, abs=1e-6)


def test_sac_eval_action_is_deterministic_and_bounded():
    agent = sac()
    obs = np.random.default_rng(0).integers(0, 256, OBS, dtype=np.uint8)
    a1, a2 = agent.act(obs, 0, True), agent.act(obs, 0, True)
    assert np.array_equal(a1, a2) and np.all(np.abs(a1) <= 1)
    assert not np.array_equal(agent.act(obs, 0, False), agent.act(obs, 0, False))


def test_state_sac_with_identity_encoder():
    encoder = make_identity(IdentityConfig(), (5,))
    agent = SAC(SACConfig(batch_size=8, hidden_dim=32), encoder, (5,), SPACE, torch.device("cpu"))
    batch = Batch(obs=torch.randn(8, 5), action=torch.rand(8, 2), reward=torch.rand(8, 1),
                  discount=torch.ones(8, 1), next_obs=torch.randn(8, 5))
    metrics = agent.update(batch, step=2)
    assert np.isfinite(metrics["critic/loss"])
    assert agent.act(np.zeros(5, np.float32), 0, True).shape == (2,)


def test_sac_nan_loss_is_a_clear_error():
    agent = sac()
    batch = pixel_batch()
    batch.reward[0] = float("nan")
    with pytest.raises(FloatingPointError, match="non-finite loss"):
        agent.update(batch, step=1)


def test_drqv2_update_and_targets():
    agent = drqv2()
    old_target = copy.deepcopy(agent.critic_target.state_dict())
    metrics = agent.update(pixel_batch(), step=10)
    assert all(np.isfinite(v) for v in metrics.values())
    for name, p in agent.critic.named_parameters():
        torch.testing.assert_close(agent.critic_target.state_dict()[name], 0.99 * old_target[name] + 0.01 * p.detach())


def record_gradient_phases(agent, optimizers: dict, extra: dict | None = None) -> dict[str, dict[str, set]]:
    """Hooks that record, per optimizer phase of a real ``update``, which parts received a gradient.

    A phase starts when that optimizer zeroes its gradients (each step does, before its backward);
    every parameter hook then files its part under the running phase. ``extra``: single tensors."""
    phases: dict[str, dict[str, set]] = {phase: {} for phase in optimizers}
    running = [None]
    for phase, opt in optimizers.items():
        zero_grad = opt.zero_grad

        def start(*args, _phase=phase, _zero_grad=zero_grad, **kwargs):
            running[0] = _phase
            return _zero_grad(*args, **kwargs)

        opt.zero_grad = start
    parts = {"trunk": agent.encoder.trunk, "head": agent.encoder.head, "critic": agent.critic, "actor": agent.actor}
    named = {part: list(module.named_parameters()) for part, module in parts.items()}
    named.update({part: [(part, tensor)] for part, tensor in (extra or {}).items()})
    for part, params in named.items():
        for name, p in params:
            p.register_hook(lambda grad, _part=part, _name=name: phases[running[0]].setdefault(_part, set()).add(_name))
    return phases


def test_sac_real_update_sends_each_loss_to_its_own_parts():
    agent = sac()
    phases = record_gradient_phases(agent, {"critic": agent.critic_opt, "actor": agent.actor_opt,
                                            "alpha": agent.alpha_opt}, extra={"log_alpha": agent.log_alpha})
    agent.update(pixel_batch(), step=2)  # critic, actor and alpha steps
    counts = {part: len(list(module.parameters())) for part, module in
              (("trunk", agent.encoder.trunk), ("head", agent.encoder.head), ("critic", agent.critic))}
    assert {part: len(names) for part, names in phases["critic"].items()} == counts, phases["critic"]
    # the actor (and its own head on detached trunk features) only: no encoder, no critic weight (SAC-AE Sec. 6)
    actor_count = len(list(agent.actor.parameters()))
    assert {part: len(names) for part, names in phases["actor"].items()} == {"actor": actor_count}
    assert set(phases["alpha"]) == {"log_alpha"}, phases["alpha"]


def test_drqv2_real_update_isolates_the_actor_from_encoder_and_critic():
    agent = drqv2()
    phases = record_gradient_phases(agent, {"critic": agent.critic_opt, "actor": agent.actor_opt})
    agent.update(pixel_batch(), step=10)
    counts = {part: len(list(module.named_parameters())) for part, module in
              (("trunk", agent.encoder.trunk), ("head", agent.encoder.head), ("critic", agent.critic))}
    # the critic loss trains every trunk, head and critic weight, and no actor weight
    assert {part: len(names) for part, names in phases["critic"].items()} == counts, phases["critic"]
    # the actor loss reaches the actor only: no trunk, no encoder.head, no critic gradient
    assert set(phases["actor"]) == {"actor"}, phases["actor"]
    assert len(phases["actor"]["actor"]) == len(list(agent.actor.parameters()))


def test_drqv2_std_schedule():
    cfg = DrQv2Config(std_init=1.0, std_final=0.1, std_duration=100)
    assert scheduled_std(cfg, 0) == 1.0
    assert abs(scheduled_std(cfg, 50) - 0.55) < 1e-9
    assert scheduled_std(cfg, 1000) == pytest.approx(0.1)


def test_micro_batches_give_the_same_gradient():
    torch.manual_seed(1)
    whole = sac(augment="none", critic_lr=0.0)
    chunked = copy.deepcopy(whole)
    chunked.cfg = SACConfig(batch_size=8, hidden_dim=32, augment="none", critic_lr=0.0, micro_batch=3)
    batch = pixel_batch()
    torch.manual_seed(2)
    metrics_whole, h_whole = whole._update_critic(batch)
    torch.manual_seed(2)
    metrics_chunked, h_chunked = chunked._update_critic(batch)
    assert metrics_whole["critic/loss"] == pytest.approx(metrics_chunked["critic/loss"], rel=1e-5)
    torch.testing.assert_close(h_whole, h_chunked)
    for a, b in zip(whole.encoder.parameters(), chunked.encoder.parameters()):
        torch.testing.assert_close(a.grad, b.grad, rtol=1e-4, atol=1e-6)


def test_the_joint_step_with_an_objective_is_the_shared_objective_step(monkeypatch):
    """SAC's critic + objective step and `visrep pretrain`'s step are one function (objectives/step.py)."""
    from joint_helpers import OBS_SHAPE, tiny_agent, tiny_batch
    from visrep.agents import sac as sac_module
    from visrep.objectives.autoencoder import RAEConfig, make_rae

    calls = []
    real = sac_module.objective_step

    def counting(*args, **kwargs):
        calls.append(kwargs["extra_loss"].item())
        return real(*args, **kwargs)

    monkeypatch.setattr(sac_module, "objective_step", counting)
    agent = tiny_agent(lambda e: make_rae(RAEConfig(), e, OBS_SHAPE, (2,)))
    metrics = agent.update(tiny_batch(), step=1)
    assert len(calls) == 1 and calls[0] == pytest.approx(metrics["critic/loss"])
    assert metrics["critic/total_loss"] > metrics["critic/loss"]  # the objective's loss is added to the critic's


def test_a_checkpoint_with_an_objective_restores_its_heads_and_optimizer_and_continues_identically():
    from joint_helpers import OBS_SHAPE, tiny_agent, tiny_batch
    from visrep.objectives.autoencoder import RAEConfig, make_rae

    def rae(encoder):
        return make_rae(RAEConfig(), encoder, OBS_SHAPE, (2,))

    agent = tiny_agent(rae)
    agent.update(tiny_batch(), step=1)
    state = copy.deepcopy(agent.state_dict())
    assert state["objective_opt"]["state"], "the objective's optimizer has moments after a step"
    restored = tiny_agent(rae, seed=1)
    restored.load_state_dict(state)
    for a, b in zip(agent.objective.parameters(), restored.objective.parameters()):
        assert torch.equal(a, b)
    torch.manual_seed(5)
    first = agent.update(tiny_batch(seed=2), step=2)
    torch.manual_seed(5)
    second = restored.update(tiny_batch(seed=2), step=2)
    assert first == second
    for a, b in zip(agent.objective.parameters(), restored.objective.parameters()):
        assert torch.equal(a, b)


def test_drqv2_oscillation_indicator_reads_the_critics_encoder_gradient():
    # agent.oscillation_window=2: after two updates (|g1| + |g2|) / |g1 + g2| of the last conv's critic gradient
    from visrep.oscillation import last_conv_weight
    from visrep.train.instruments import Oscillation
    agent = drqv2(oscillation_window=2)
    Oscillation(2).attach(agent)  # as a run's instruments attach it (train/instruments.py)
    weight, grads = last_conv_weight(agent.encoder), []
    seen = weight.register_hook(lambda g: grads.append(g.detach().clone()))
    first = agent.update(pixel_batch(), step=10)
    second = agent.update(pixel_batch(), step=11)
    seen.remove()
    assert "diagnostics/oscillation" not in first and len(grads) == 2  # the actor's loss sends it none
    expected = (grads[0].norm() + grads[1].norm()) / (grads[0] + grads[1]).norm()
    assert second["diagnostics/oscillation"] == pytest.approx(expected.item(), rel=1e-5)
    assert "diagnostics/oscillation" not in drqv2().update(pixel_batch(), step=10)  # off by default
