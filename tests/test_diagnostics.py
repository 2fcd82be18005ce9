"""Issue 12 instruments: SAC's opt-in diagnostics/* metrics, the replay's Monte-Carlo returns, and the
off-policy loop's diagnostics/q_minus_mc (docs/methods/sac.md, "Divergence audit (issue 12)")."""

from __future__ import annotations

import csv
import math

import gymnasium as gym
import numpy as np
import pytest
import torch

from visrep import config, rundir
from visrep.agents.sac import SAC, SACConfig, feature_probe, grad_norm
from visrep.data import ReplayBuffer
from visrep.encoders.conv import ConvConfig, make_conv
from visrep.train import off_policy
from visrep.types import Batch

OBS = (6, 16, 16)
SPACE = gym.spaces.Box(-1, 1, (2,), np.float32)
GAMMA = 0.9


def agent(**kw) -> SAC:
    torch.manual_seed(0)
    encoder = make_conv(ConvConfig(depth=2, channels=8, feature_dim=16), OBS)
    return SAC(SACConfig(batch_size=8, hidden_dim=32, **kw), encoder, OBS, SPACE, torch.device("cpu"))


def batch(n: int = 8) -> Batch:
    g = torch.Generator().manual_seed(1)
    return Batch(obs=torch.randint(0, 256, (n, *OBS), dtype=torch.uint8, generator=g),
                 action=torch.rand(n, 2, generator=g) * 2 - 1,
                 reward=torch.tensor([[0.5], [-3.0], [1.0], [0.0], [2.0], [0.1], [0.2], [0.3]]),
                 discount=torch.tensor([[0.99]] * 6 + [[0.0], [0.9801]]),
                 next_obs=torch.randint(0, 256, (n, *OBS), dtype=torch.uint8, generator=g))


# ---------------------------------------------------------------- the agent's diagnostics/*
def test_diagnostics_report_the_batch_facts_and_pre_clip_gradient_norms(monkeypatch):
    sac = agent(diagnostics=True, grad_clip=1e-3)  # a tiny clip: a post-clip norm would read <= 1e-3
    seen = {}
    step = torch.optim.Adam.step

    def recording_step(opt, *args, **kwargs):  # the gradient each optimizer steps on, after clipping
        if opt is sac.critic_opt:
            seen["critic"] = grad_norm(sac.critic.parameters())
        return step(opt, *args, **kwargs)

    monkeypatch.setattr(torch.optim.Adam, "step", recording_step)
    metrics = sac.update(batch(), step=2)
    assert metrics["diagnostics/reward_abs_max"] == pytest.approx(3.0)
    assert metrics["diagnostics/discount_min"] == 0.0
    assert metrics["diagnostics/discount_mean"] == pytest.approx((6 * 0.99 + 0.9801) / 8)
    assert metrics["diagnostics/target_q_max"] >= metrics["critic/target_q"]
    assert metrics["diagnostics/z_norm"] > 0
    for part in ("critic", "encoder", "actor"):
        assert metrics[f"diagnostics/{part}_grad_norm"] > 1e-3, part  # before clipping
    assert seen["critic"] <= 1e-3 * 1.001  # the step itself saw the clipped gradient


def test_diagnostics_z_norm_is_the_mean_feature_norm():
    sac = agent(diagnostics=True)
    b = batch()
    with torch.no_grad():
        z = sac._features(sac.encoder, b.obs)[1]  # augment none: the critic pass sees these features
    metrics = sac.update(b, step=1)
    assert metrics["diagnostics/z_norm"] == pytest.approx(z.norm(dim=-1).mean().item(), rel=1e-5)


def test_feature_probe_by_hand():
    # phi = relu(W x) of a one-hidden-layer MLP; x = [z, a]
    net = torch.nn.Sequential(torch.nn.Linear(2, 2, bias=False), torch.nn.ReLU(), torch.nn.Linear(2, 1))
    with torch.no_grad():
        net[0].weight.copy_(torch.tensor([[1.0, 0.0], [0.0, 1.0]]))
    z, a = torch.tensor([[3.0], [1.0]]), torch.tensor([[4.0], [-1.0]])  # phi: (3, 4) and (1, 0)
    next_z, next_a = torch.tensor([[3.0], [-2.0]]), torch.tensor([[0.0], [5.0]])  # phi': (3, 0) and (0, 5)
    probe = feature_probe(net, z, a, next_z, next_a)
    assert probe["diagnostics/feature_dot"] == pytest.approx((9.0 + 0.0) / 2)
    assert probe["diagnostics/feature_cos"] == pytest.approx((9.0 / (5 * 3) + 0.0) / 2)
    assert probe["diagnostics/z_cos_next"] == pytest.approx((1.0 - 1.0) / 2)  # 1-d z: signs only


def test_feature_probe_in_the_update_reads_the_online_views_of_s_and_s_next(monkeypatch):
    from visrep.agents import sac as sac_module

    sac, b, seen = agent(diagnostics=True), batch(), {}
    with torch.no_grad():  # augment none: the critic pass and the target's online pass see these, before the step
        z, next_z = sac._features(sac.encoder, b.obs)[1], sac._features(sac.encoder, b.next_obs)[1]
        q1 = [p.clone() for p in sac.critic.q1.parameters()]

    def recording(q_net, *args, **kwargs):
        seen.update(args=args, weights=[p.clone() for p in q_net.parameters()])
        return feature_probe(q_net, *args, **kwargs)

    monkeypatch.setattr(sac_module, "feature_probe", recording)
    metrics = sac.update(b, step=1)
    got_z, got_a, got_next_z, got_next_a = seen["args"][:4]
    assert torch.allclose(got_z, z, atol=1e-6) and torch.equal(got_a, b.action)
    assert torch.allclose(got_next_z, next_z, atol=1e-6)
    assert got_next_a.shape == (8, 2) and got_next_a.abs().max() <= 1  # a' ~ pi(s'), squashed
    assert all(torch.equal(a, w) for a, w in zip(q1, seen["weights"]))  # the critic before its step
    by_hand = feature_probe(_with(sac.critic.q1, q1), z, b.action, next_z, got_next_a)  # the pre-step Q1
    assert metrics["diagnostics/feature_dot"] == pytest.approx(by_hand["diagnostics/feature_dot"], rel=1e-4)
    same = Batch(obs=b.obs, action=b.action, reward=b.reward, discount=b.discount, next_obs=b.obs.clone())
    assert sac.update(same, step=2)["diagnostics/z_cos_next"] == pytest.approx(1.0, abs=1e-5)  # s' = s


def _with(net: torch.nn.Sequential, params: list) -> torch.nn.Sequential:
    """A copy of ``net`` holding ``params``."""
    import copy

    clone = copy.deepcopy(net)
    with torch.no_grad():
        for p, v in zip(clone.parameters(), params):
            p.copy_(v)
    return clone


def test_diagnostics_off_adds_nothing_and_on_changes_no_weight():
    plain, instrumented = agent(augment="shift"), agent(augment="shift", diagnostics=True)
    torch.manual_seed(3)
    off = plain.update(batch(), step=2)
    torch.manual_seed(3)
    on = instrumented.update(batch(), step=2)
    assert not any(k.startswith("diagnostics/") for k in off)
    assert {k for k in on if not k.startswith("diagnostics/")} == set(off)
    for key in ("encoder", "critic", "actor", "encoder_target", "critic_target"):
        a, b = plain.state_dict()[key], instrumented.state_dict()[key]
        assert all(torch.equal(a[k], b[k]) for k in a), key


def test_q_values_are_the_critics_q1_on_unaugmented_obs_and_draw_no_random_numbers():
    sac = agent(augment="shift")
    b = batch()
    state = torch.get_rng_state()
    q = sac.q_values(b)
    assert torch.equal(torch.get_rng_state(), state)
    with torch.no_grad():
        expected = sac.critic(sac._features(sac.encoder, b.obs)[1], b.action)[0]
    assert q.shape == (8, 1) and torch.allclose(q, expected)


# ---------------------------------------------------------------- replay Monte-Carlo returns
def filled_buffer(capacity: int = 100) -> ReplayBuffer:
    """Episode 0: rewards 1, 2, 3 then a time limit; episode 1: 10, 20 then a termination;
    episode 2: 5, 6, 7 still running."""
    buffer = ReplayBuffer(capacity, (1, 2, 2), 2, (1,), gamma=GAMMA)
    for rewards, end in (([1.0, 2.0, 3.0], "truncated"), ([10.0, 20.0], "terminated"), ([5.0, 6.0, 7.0], None)):
        buffer.add_first(np.zeros((1, 2, 2), np.uint8))
        for t, r in enumerate(rewards):
            last = t == len(rewards) - 1
            buffer.add(np.zeros(1, np.float32), r, np.zeros((1, 2, 2), np.uint8),
                       terminated=last and end == "terminated", truncated=last and end == "truncated")
    return buffer


def test_mc_returns_are_hand_computed_sums_to_the_episode_end_and_nan_while_running():
    buffer = filled_buffer()
    # absolute frames: ep 0 = 0..3 (obs t at frame t), ep 1 = 4..6, ep 2 = 7..10
    got = buffer.mc_returns(np.array([0, 1, 2, 4, 5, 7]))
    expected = [1 + GAMMA * 2 + GAMMA**2 * 3, 2 + GAMMA * 3, 3.0, 10 + GAMMA * 20, 20.0]
    np.testing.assert_allclose(got[:5], expected)
    assert math.isnan(got[5])  # the running episode's end is not seen yet


def test_mc_returns_follow_the_ring_after_wrap_around():
    buffer = filled_buffer(capacity=8)  # 11 frames written: frames 0..2 overwritten
    np.testing.assert_allclose(buffer.mc_returns(np.array([4, 5])), [10 + GAMMA * 20, 20.0])
    with pytest.raises(ValueError, match="ready transitions"):
        buffer.mc_returns(np.array([0]))


# ---------------------------------------------------------------- the loop's q_minus_mc
def test_off_policy_loop_logs_q_minus_mc_every_log_every_frames(tmp_path):
    overrides = [f"runs_dir={tmp_path}", "progress=false", "tensorboard=false", "frames=600",
                 "eval_every_frames=10000", "checkpoint_every_frames=10000", "agent.diagnostics=true"]
    cfg = config.load("debug", overrides)
    run_dir = rundir.create_run_dir(cfg)
    off_policy.run(cfg, run_dir)
    with (run_dir / "diagnostics.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [int(r["frame"]) for r in rows] == [250, 500]  # log_every_frames=250; episode 0 ends at 50
    for row in rows:
        q, mc = float(row["diagnostics/q"]), float(row["diagnostics/mc_return"])
        assert float(row["diagnostics/q_minus_mc"]) == pytest.approx(q - mc, abs=1e-4)
        assert 0 < float(row["diagnostics/finished_fraction"]) <= 1
    with (run_dir / "train.csv").open() as f:
        assert "diagnostics/critic_grad_norm" in next(csv.DictReader(f))


def test_diagnostics_are_off_by_default_in_the_loop(tmp_path):
    cfg = config.load("debug", [f"runs_dir={tmp_path}", "progress=false", "tensorboard=false", "frames=300",
                                "eval_every_frames=10000", "checkpoint_every_frames=10000"])
    run_dir = rundir.create_run_dir(cfg)
    off_policy.run(cfg, run_dir)
    assert not (run_dir / "diagnostics.csv").exists()
    assert cfg.agent.diagnostics is False


# ---------------------------------------------------------------- the DrQ-paper preset
def test_walker_drq_paper_preset_holds_the_authors_settings():
    """github denisyarats/drq config.yaml + drq.py: one tau for the whole target critic (encoder included),
    the temperature's Adam at lr 1e-3 with default betas, batch 512, K = M = 2, action repeat 2."""
    cfg = config.load("dmc/walker_walk-drq-paper")
    a = cfg.agent
    assert (a.critic_tau, a.encoder_tau, a.alpha_lr, a.alpha_beta1, a.init_temperature) == (0.01, 0.01, 1e-3, 0.9, 0.1)
    assert (a.batch_size, a.k_target, a.m_q, a.critic_lr, a.actor_lr) == (512, 2, 2, 1e-3, 1e-3)
    assert (a.critic_target_update_every, a.actor_update_every, a.log_std_min, a.log_std_max) == (2, 2, -10.0, 2.0)
    assert (cfg.env.action_repeat, cfg.env.frame_stack, cfg.seed_frames, cfg.replay.capacity) == (2, 3, 2000, 100_000)
    assert a.diagnostics
