"""SAC and PPO math against references: the squashed Gaussian log-prob against torch.distributions, the
soft TD target with its -alpha log pi term, the actor and alpha losses, grad_clip, and PPO's Eq. 9
terms, max_grad_norm and advantage normalisation, all on fixed tensors.

SAC is tested through its public surface (``update``, ``actor``, ``critic``, ``critic_target``,
``log_alpha``, config keys): each update's draws are replayed by hand from the same seed, in the
algorithm's order (next-state policy noise for the target, then current-state noise for the actor).
"""

from __future__ import annotations

import copy
import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from torch.distributions import Normal, TanhTransform, TransformedDistribution

from visrep.agents.networks import SquashedGaussianActor, squashed_gaussian_log_prob
from visrep.agents.ppo import PPOConfig, make_ppo
from visrep.agents.ppo_parts import normalized_advantage, ppo_loss
from visrep.agents.sac import SAC, SACConfig
from visrep.data.rollout import RolloutBuffer
from visrep.encoders.identity import IdentityEncoder
from visrep.types import Batch

STATE, ACTIONS = 4, 2
SPACE = gym.spaces.Box(-1, 1, (ACTIONS,), np.float32)


def state_sac(**kw) -> SAC:
    torch.manual_seed(0)
    cfg = SACConfig(batch_size=6, hidden_dim=32, augment="none", **kw)
    return SAC(cfg, IdentityEncoder((STATE,)), (STATE,), SPACE, torch.device("cpu"))


def state_batch(n: int = 6) -> Batch:
    g = torch.Generator().manual_seed(3)
    return Batch(obs=torch.randn(n, STATE, generator=g), action=torch.rand(n, ACTIONS, generator=g) * 2 - 1,
                 reward=torch.rand(n, 1, generator=g), discount=torch.tensor([[0.99]] * (n - 1) + [[0.0]]),
                 next_obs=torch.randn(n, STATE, generator=g))


# ---------------------------------------------------------------- squashed Gaussian
def test_squashed_gaussian_log_prob_matches_transformed_distribution():
    g = torch.Generator().manual_seed(0)
    mu = torch.randn(64, 3, generator=g, dtype=torch.float64) * 2
    log_std = torch.rand(64, 3, generator=g, dtype=torch.float64) * 3 - 2
    noise = torch.randn(64, 3, generator=g, dtype=torch.float64)
    pre_tanh = mu + noise * log_std.exp()
    reference = TransformedDistribution(Normal(mu, log_std.exp()), [TanhTransform()])
    expected = reference.log_prob(torch.tanh(pre_tanh)).sum(-1, keepdim=True)
    got = squashed_gaussian_log_prob(noise, log_std, pre_tanh)
    assert got.shape == (64, 1)
    keep = pre_tanh.abs().max(-1).values < 4  # atanh in the reference loses digits where tanh saturates
    torch.testing.assert_close(got[keep], expected[keep], rtol=1e-6, atol=1e-6)


def test_actor_sample_is_the_reference_density_at_its_own_sample():
    torch.manual_seed(0)
    actor = SquashedGaussianActor(torch.nn.Identity(), 5, 2, 16, 2, log_std_min=-5.0, log_std_max=2.0)
    h = torch.randn(32, 5)
    torch.manual_seed(1)
    action, log_prob, mean_action = actor.sample(h)
    mu, log_std = actor(h)
    torch.manual_seed(1)
    noise = torch.randn_like(mu)  # the sample's own draw
    pre_tanh = mu + noise * log_std.exp()
    torch.testing.assert_close(action, torch.tanh(pre_tanh))
    torch.testing.assert_close(mean_action, torch.tanh(mu))
    reference = TransformedDistribution(Normal(mu.double(), log_std.exp().double()), [TanhTransform(cache_size=1)])
    expected = reference.log_prob(reference.transforms[0](pre_tanh.double())).sum(-1, keepdim=True)
    torch.testing.assert_close(log_prob.double(), expected, rtol=1e-5, atol=1e-4)
    # log std is mapped into [log_std_min, log_std_max] (SAC-AE): tanh -> affine
    assert log_std.min() >= -5.0 and log_std.max() <= 2.0


# ---------------------------------------------------------------- SAC losses, by hand
def test_td_target_has_the_entropy_term_and_critic_loss_is_the_twin_mse_sum():
    agent = state_sac(init_temperature=0.7)  # alpha 0.7: the -alpha log pi term is large
    hand, batch = copy.deepcopy(agent), state_batch()
    torch.manual_seed(5)
    metrics = agent.update(batch, step=1)  # odd step: critic only
    torch.manual_seed(5)
    with torch.no_grad():
        next_action, next_log_prob, _ = hand.actor.sample(batch.next_obs)
        tq1, tq2 = hand.critic_target(batch.next_obs, next_action)
        alpha = hand.log_alpha.exp()
        target = batch.reward + batch.discount * (torch.min(tq1, tq2) - alpha * next_log_prob)
        q1, q2 = hand.critic(batch.obs, batch.action)
        loss = ((q1 - target) ** 2).mean() + ((q2 - target) ** 2).mean()
        without_entropy = batch.reward + batch.discount * torch.min(tq1, tq2)
    assert alpha.item() == pytest.approx(0.7)
    assert (target - without_entropy).abs().max() > 0.1  # the term is large enough to be seen
    assert metrics["critic/target_q"] == pytest.approx(target.mean().item(), rel=1e-5, abs=1e-6)
    assert metrics["critic/loss"] == pytest.approx(loss.item(), rel=1e-5, abs=1e-6)
    assert metrics["critic/q"] == pytest.approx(q1.mean().item(), rel=1e-5, abs=1e-6)


def test_actor_and_alpha_losses_by_hand():
    agent = state_sac(init_temperature=0.3, critic_lr=0.0, target_entropy=-1.5)  # critic fixed through the step
    hand, batch = copy.deepcopy(agent), state_batch()
    torch.manual_seed(7)
    metrics = agent.update(batch, step=2)  # even step: critic, then actor and alpha
    torch.manual_seed(7)
    with torch.no_grad():
        hand.actor.sample(batch.next_obs)  # the target's draw comes first
        action, log_prob, _ = hand.actor.sample(batch.obs)
        q1, q2 = hand.critic(batch.obs, action)
        alpha = hand.log_alpha.exp()
        actor_loss = (alpha * log_prob - torch.min(q1, q2)).mean()  # SAC Eq. 7 (reparameterised)
        alpha_loss = (alpha * (-log_prob - (-1.5))).mean()  # SAC Eq. 18, target entropy -1.5
    assert metrics["actor/loss"] == pytest.approx(actor_loss.item(), rel=1e-5, abs=1e-6)
    assert metrics["alpha/loss"] == pytest.approx(alpha_loss.item(), rel=1e-5, abs=1e-6)
    assert metrics["actor/entropy"] == pytest.approx(-log_prob.mean().item(), rel=1e-5, abs=1e-6)
    # alpha moves against its loss gradient d/d(log alpha) = alpha * (-log pi - target entropy)
    direction = math.copysign(1.0, alpha_loss.item())
    assert direction * (agent.log_alpha.item() - hand.log_alpha.item()) < 0


def _grad_norm(params) -> float:
    return torch.linalg.vector_norm(torch.stack([p.grad.norm() for p in params])).item()


def test_grad_clip_rescales_each_optimizers_gradient_to_the_clip_norm():
    clip = 1e-3
    free, clipped = state_sac(), state_sac(grad_clip=clip)
    batch = state_batch()
    for agent in (free, clipped):
        torch.manual_seed(5)
        agent.update(batch, step=2)  # critic, actor and alpha steps; each leaves its gradients behind
    raw, cut = list(free.critic.parameters()), list(clipped.critic.parameters())
    norm = _grad_norm(raw)
    assert norm > 10 * clip, norm
    assert _grad_norm(cut) == pytest.approx(clip, rel=1e-4)
    for a, b in zip(raw, cut):  # the same direction, scaled by clip / norm (torch's clip_grad_norm_)
        torch.testing.assert_close(b.grad, a.grad * (clip / (norm + 1e-6)), rtol=1e-4, atol=1e-9)
    # the actor's step reads the critic after its (different) step: its norm only
    assert _grad_norm(list(free.actor.parameters())) > 10 * clip
    assert _grad_norm(list(clipped.actor.parameters())) == pytest.approx(clip, rel=1e-4)
    assert abs(clipped.log_alpha.grad.item()) <= clip * (1 + 1e-4)


# ---------------------------------------------------------------- PPO terms
def test_ppo_loss_terms_by_hand():
    log_prob = torch.log(torch.tensor([1.5, 0.5, 1.05]))  # ratios against old log-prob 0
    old = torch.zeros(3)
    advantage = torch.tensor([1.0, 1.0, -2.0])
    value, target = torch.tensor([0.0, 1.0, 3.0]), torch.tensor([0.5, 3.0, 3.0])  # errors 0.5, 2, 0
    entropy = torch.tensor([1.0, 2.0, 3.0])
    loss, terms = ppo_loss(log_prob, old, advantage, value, target, entropy, clip=0.2, value_coef=2.0,
                           entropy_coef=0.1, value_loss="smooth_l1")
    policy = -(1.2 + 0.5 - 2.1) / 3
    huber = (0.5 * 0.5**2 + (2 - 0.5) + 0.0) / 3  # 0.5 d^2 inside |d| < 1, |d| - 0.5 outside
    assert terms["policy_loss"].item() == pytest.approx(policy)
    assert terms["value_loss"].item() == pytest.approx(huber)
    assert terms["entropy"].item() == pytest.approx(2.0)
    assert loss.item() == pytest.approx(policy + 2.0 * huber - 0.1 * 2.0)
    loss, terms = ppo_loss(log_prob, old, advantage, value, target, entropy, clip=0.2, value_coef=2.0,
                           entropy_coef=0.1, value_loss="mse")
    assert terms["value_loss"].item() == pytest.approx((0.25 + 4.0) / 3)
    assert loss.item() == pytest.approx(policy + 2.0 * (0.25 + 4.0) / 3 - 0.2)


def test_advantage_normalisation_by_hand():
    out = normalized_advantage(torch.tensor([1.0, 2.0, 3.0, 6.0]))
    std = math.sqrt(((1 - 3) ** 2 + (2 - 3) ** 2 + 0 + (6 - 3) ** 2) / 3)  # unbiased: n - 1
    torch.testing.assert_close(out, (torch.tensor([1.0, 2.0, 3.0, 6.0]) - 3.0) / (std + 1e-8))


def _ppo_rollout(agent, steps: int = 8):
    """Rewards 0, 3, 6, ...; stored log-probs are the agent's own, so every ratio starts at 1."""
    g = np.random.default_rng(0)
    obs = g.normal(size=(steps, 2)).astype(np.float32)
    actions = np.linspace(0.3, 0.7, steps, dtype=np.float32)[:, None]
    with torch.no_grad():
        log_probs, _ = agent.log_prob_entropy(agent.features(torch.as_tensor(obs)), torch.as_tensor(actions))
    buffer = RolloutBuffer(steps, agent.stored_shape, agent.stored_dtype, agent.action_shape, agent.action_dtype)
    for t in range(steps):
        buffer.add(obs[t], actions[t], float(log_probs[t]), float(3 * t), False, t == steps - 1, obs[(t + 1) % steps])
    return buffer.tensors()


def _ppo(**kw):
    torch.manual_seed(0)
    return make_ppo(PPOConfig(epochs=1, batch_size=8, **kw), IdentityEncoder((2,)), (2,),
                    gym.spaces.Box(-1.0, 1.0, (1,), np.float32), "cpu")


def test_ppo_max_grad_norm_clips_the_step_gradient():
    free, clipped = _ppo(max_grad_norm=0.0), _ppo(max_grad_norm=0.05)
    rollout = _ppo_rollout(free)
    for agent in (free, clipped):
        torch.manual_seed(1)
        agent.update(rollout, step=8)  # one minibatch: its gradients stay on the parameters
    raw = [p for m in (free.actor, free.critic) for p in m.parameters()]
    cut = [p for m in (clipped.actor, clipped.critic) for p in m.parameters()]
    norm = _grad_norm(raw)
    assert norm > 1.0, norm
    assert _grad_norm(cut) == pytest.approx(0.05, rel=1e-4)
    for a, b in zip(raw, cut):
        torch.testing.assert_close(b.grad, a.grad * (0.05 / (norm + 1e-6)), rtol=1e-4, atol=1e-9)


def test_ppo_normalize_advantage_option_reaches_the_update():
    plain, normalised = _ppo(), _ppo(normalize_advantage=True)
    rollout = _ppo_rollout(plain)
    raw_advantage, _ = plain.advantages(rollout)
    metrics = {}
    for name, agent in (("plain", plain), ("normalised", normalised)):
        torch.manual_seed(1)
        metrics[name] = agent.update(rollout, step=8)
    assert metrics["plain"]["ppo/advantage"] == pytest.approx(raw_advantage.mean().item(), rel=1e-5)
    assert abs(raw_advantage.mean().item()) > 1.0
    assert metrics["normalised"]["ppo/advantage"] == pytest.approx(0.0, abs=1e-6)
    # the surrogate of the first (only) minibatch sees the normalised advantages: ratio 1 at the start
    assert metrics["normalised"]["ppo/policy_loss"] == pytest.approx(0.0, abs=1e-6)
    assert metrics["plain"]["ppo/policy_loss"] == pytest.approx(-raw_advantage.mean().item(), rel=1e-4)


def test_actor_and_target_cadence_counts_updates_not_env_steps():
    # defect (issue 12): the cadence read the env step, so updates_per_step=2 updated the actor on both
    # updates of even steps and on neither of odd ones; it counts the agent's updates now (and resumes)
    from visrep.encoders.identity import IdentityConfig, make_identity

    def build():
        torch.manual_seed(0)
        cfg = SACConfig(batch_size=8, hidden_dim=16, actor_update_every=2, critic_target_update_every=2)
        return SAC(cfg, make_identity(IdentityConfig(), (4,)), (4,), gym.spaces.Box(-1, 1, (2,)), torch.device("cpu"))

    g = torch.Generator().manual_seed(0)
    data = Batch(obs=torch.randn(8, 4, generator=g), action=torch.rand(8, 2, generator=g) * 2 - 1,
                 reward=torch.rand(8, 1, generator=g), discount=torch.full((8, 1), 0.99),
                 next_obs=torch.randn(8, 4, generator=g))
    agent = build()
    target = [p.detach().clone() for p in agent.critic_target.parameters()]
    steps = [7, 7, 8, 8, 9, 9]  # two updates per env step
    updated = ["actor/loss" in agent.update(data, step) for step in steps]
    assert updated == [True, False, True, False, True, False]
    assert any(not torch.equal(a, b) for a, b in zip(target, agent.critic_target.parameters()))
    resumed = build()
    resumed.load_state_dict(agent.state_dict())
    assert resumed.updates == 6 and "actor/loss" in resumed.update(data, 10)
