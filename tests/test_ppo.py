"""PPO: pure math against hand values, Beta vs torch.distributions, rollout buffer, gradient
isolation, checkpoints, reward-shaping isolation through the loop, and a short learning check on the
fake env."""

from __future__ import annotations

import math

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium import spaces

from visrep import config
from visrep.agents.ppo import PPOConfig, beta_entropy, beta_log_prob, clipped_surrogate, make_ppo
from visrep.data.rollout import RolloutBuffer
from visrep.encoders.conv6 import Conv6Config, make_conv6
from visrep.encoders.identity import IdentityEncoder
from visrep.encoders.pretrained import freeze_
from visrep.train import on_policy


def test_clipped_surrogate_matches_hand_values():
    old = torch.zeros(3)
    new = torch.log(torch.tensor([1.5, 0.5, 1.05]))  # ratios 1.5, 0.5, 1.05
    adv = torch.tensor([1.0, 1.0, -2.0])
    loss, clip_frac, _ = clipped_surrogate(new, old, adv, clip=0.2)
    # min(r A, clip(r) A): 1.5 -> min(1.5, 1.2) = 1.2; 0.5 -> min(0.5, 0.8) = 0.5; 1.05*-2 = -2.1
    assert loss.item() == pytest.approx(-(1.2 + 0.5 - 2.1) / 3)
    assert clip_frac.item() == pytest.approx(2 / 3)


def test_beta_log_prob_and_entropy_match_torch():
    alpha, beta = torch.rand(5, 3) * 4 + 1, torch.rand(5, 3) * 4 + 1
    x = torch.rand(5, 3).clamp(0.01, 0.99)
    ref = torch.distributions.Beta(alpha, beta)
    torch.testing.assert_close(beta_log_prob(alpha, beta, x), ref.log_prob(x).sum(-1))
    torch.testing.assert_close(beta_entropy(alpha, beta), ref.entropy().sum(-1))


def _state_agent(cfg: PPOConfig, dim: int = 2, action_space: spaces.Space | None = None):
    space = action_space or spaces.Box(-1.0, 1.0, (1,), np.float32)
    return make_ppo(cfg, IdentityEncoder((dim,)), (dim,), space, "cpu")


def _rollout(agent, obs, rewards, terminated, truncated, final_obs):
    buffer = RolloutBuffer(
        len(obs), agent.stored_shape, agent.stored_dtype, agent.action_shape, agent.action_dtype
    )
    for t in range(len(obs)):
        buffer.add(
            obs[t],
            np.full(agent.action_shape, 0.5, np.float32),
            0.0,
            rewards[t],
            terminated[t],
            truncated[t],
            final_obs[t],
        )
    return buffer.tensors()


def test_td0_advantages_bootstrap_through_truncation_not_termination():
    agent = _state_agent(PPOConfig(gamma=0.9, gae_lambda=0.0))
    agent.critic.forward = lambda z: z[:, 0] * 10.0  # V(s) = 10 * s[0], a known critic
    obs = np.array([[1, 0], [2, 0], [3, 0], [4, 0]], np.float32)
    nxt = np.array([[2, 0], [5, 0], [4, 0], [6, 0]], np.float32)  # t=1 truncated, t=2 terminated
    rollout = _rollout(
        agent,
        obs,
        [1.0, 1.0, 1.0, 1.0],
        [False, False, True, False],
        [False, True, False, False],
        nxt,
    )
    advantage, target = agent.advantages(rollout)
    # delta_t = r + gamma * V(s_{t+1}) * (1 - terminated) - V(s_t)
    expected = [1 + 0.9 * 20 - 10, 1 + 0.9 * 50 - 20, 1 - 30, 1 + 0.9 * 60 - 40]
    torch.testing.assert_close(advantage, torch.tensor(expected))
    torch.testing.assert_close(target, torch.tensor(expected) + torch.tensor([10.0, 20, 30, 40]))


def test_gae_option_matches_hand_recursion():
    agent = _state_agent(PPOConfig(gamma=0.5, gae_lambda=0.5))
    agent.critic.forward = lambda z: torch.zeros(len(z))
    obs = np.zeros((3, 2), np.float32)
    rollout = _rollout(agent, obs, [1.0, 2.0, 4.0], [False] * 3, [False] * 3, obs)
    advantage, _ = agent.advantages(rollout)
    # A_2 = 4; A_1 = 2 + 0.25 * 4 = 3; A_0 = 1 + 0.25 * 3 = 1.75
    torch.testing.assert_close(advantage, torch.tensor([1.75, 3.0, 4.0]))


def test_frozen_encoder_gets_no_gradient_and_rollout_stores_features():
    encoder = freeze_(make_conv6(Conv6Config(), (4, 96, 96)))
    before = {k: v.clone() for k, v in encoder.state_dict().items()}
    agent = make_ppo(
        PPOConfig(epochs=2, batch_size=4),
        encoder,
        (4, 96, 96),
        spaces.Box(np.array([-1, 0, 0], np.float32), np.ones(3, np.float32)),
        "cpu",
    )
    assert agent.frozen and agent.stored_shape == (64,) and agent.stored_dtype == np.float32
    frames = np.random.default_rng(0).integers(0, 255, (8, 4, 96, 96), dtype=np.uint8)
    buffer = RolloutBuffer(
        8, agent.stored_shape, agent.stored_dtype, agent.action_shape, agent.action_dtype
    )
    for t in range(8):
        stored = agent.store(frames[t])
        _, sample, log_prob = agent.explore(stored)
        buffer.add(stored, sample, log_prob, 1.0, False, t == 7, agent.store(frames[t]))
    metrics = agent.update(buffer.tensors(), step=8)
    assert all(math.isfinite(v) for v in metrics.values()) and "ppo/policy_loss" in metrics
    assert all(p.grad is None for p in encoder.parameters())
    for key, value in encoder.state_dict().items():
        torch.testing.assert_close(value, before[key])
    frame_bytes = RolloutBuffer(8, (4, 96, 96), np.uint8, (3,), np.float32).obs_nbytes
    assert buffer.obs_nbytes * 100 < frame_bytes  # 64 float32 vs 36,864 uint8 per step


def test_pixel_update_trains_encoder_and_state_dict_round_trip():
    space = spaces.Box(np.array([-1, 0, 0], np.float32), np.ones(3, np.float32))
    agent = make_ppo(
        PPOConfig(epochs=1, batch_size=4),
        make_conv6(Conv6Config(), (4, 96, 96)),
        (4, 96, 96),
        space,
        "cpu",
    )
    frames = np.random.default_rng(1).integers(0, 255, (4, 4, 96, 96), dtype=np.uint8)
    buffer = RolloutBuffer(
        4, agent.stored_shape, agent.stored_dtype, agent.action_shape, agent.action_dtype
    )
    for t in range(4):
        _, sample, log_prob = agent.explore(agent.store(frames[t]))
        buffer.add(frames[t], sample, log_prob, float(t), False, False, frames[(t + 1) % 4])
    before = agent.encoder.trunk.layers[0][0].weight.clone()
    agent.update(buffer.tensors(), step=4)
    assert not torch.equal(before, agent.encoder.trunk.layers[0][0].weight)
    clone = make_ppo(
        PPOConfig(epochs=1, batch_size=4),
        make_conv6(Conv6Config(), (4, 96, 96)),
        (4, 96, 96),
        space,
        "cpu",
    )
    clone.load_state_dict(agent.state_dict())
    for obs in frames:
        np.testing.assert_array_equal(
            agent.act(obs, 0, eval_mode=True), clone.act(obs, 0, eval_mode=True)
        )
    action = agent.act(frames[0], 0, eval_mode=False)
    assert space.contains(action), action


def test_discrete_policy_acts_and_updates():
    """A rollout where action 0 pays 1 and the others 0: an update moves actor and critic, raises
    the probability of action 0 and fits the critic toward the returns."""
    torch.manual_seed(0)
    agent = make_ppo(PPOConfig(epochs=4, batch_size=8, lr=0.01), IdentityEncoder((2,)), (2,), spaces.Discrete(3), "cpu")
    assert agent.action_shape == () and agent.action_dtype == np.int64
    obs = np.random.default_rng(0).normal(size=(24, 2)).astype(np.float32)
    buffer = RolloutBuffer(24, agent.stored_shape, agent.stored_dtype, agent.action_shape, agent.action_dtype)
    for t in range(24):
        stored = agent.store(obs[t])
        action, sample, log_prob = agent.explore(stored)
        assert action in (0, 1, 2) and log_prob <= 0
        buffer.add(stored, np.int64(t % 3), math.log(1 / 3), float(t % 3 == 0), False, t == 23, obs[(t + 1) % 24])
    assert agent.act(obs[0], 0, eval_mode=True) in (0, 1, 2)
    rollout = buffer.tensors()
    z = torch.as_tensor(obs)
    with torch.no_grad():
        p0_before = torch.softmax(agent.actor(z), -1)[:, 0].mean().item()
    actor_before = [p.detach().clone() for p in agent.actor.parameters()]
    critic_before = [p.detach().clone() for p in agent.critic.parameters()]
    metrics = agent.update(rollout, step=24)
    assert all(math.isfinite(v) for v in metrics.values()), metrics
    assert all(not torch.equal(a, p) for a, p in zip(actor_before, agent.actor.parameters()))
    assert all(not torch.equal(a, p) for a, p in zip(critic_before, agent.critic.parameters()))
    with torch.no_grad():
        p0_after = torch.softmax(agent.actor(z), -1)[:, 0].mean().item()
    assert p0_after > p0_before + 0.02, (p0_before, p0_after)


class _BatchNormEncoder(torch.nn.Module):
    """States through a BatchNorm1d; records the mode of every forward pass."""

    def __init__(self, dim: int):
        super().__init__()
        self.repr_dim, self.norm, self.modes = dim, torch.nn.BatchNorm1d(dim), []

    def forward(self, obs):
        self.modes.append(self.training)
        return self.norm(obs.float())


def test_acting_and_value_targets_run_batchnorm_in_eval_mode_updates_in_train_mode():
    encoder = _BatchNormEncoder(2)
    agent = make_ppo(PPOConfig(epochs=2, batch_size=4), encoder, (2,), spaces.Box(-1.0, 1.0, (1,), np.float32), "cpu")
    obs = np.random.default_rng(0).normal(3.0, 2.0, size=(8, 2)).astype(np.float32)
    for x in obs:  # batch-size-1 acting: in train mode BatchNorm would raise, or corrupt its statistics
        agent.act(x, 0, eval_mode=True)
        agent.act(x, 0, eval_mode=False)
        agent.explore(agent.store(x))
    assert encoder.modes and not any(encoder.modes), encoder.modes
    assert encoder.training  # restored after acting
    assert int(encoder.norm.num_batches_tracked) == 0
    torch.testing.assert_close(encoder.norm.running_mean, torch.zeros(2))
    encoder.modes.clear()
    rollout = _rollout(agent, obs, [1.0] * 8, [False] * 8, [False] * 7 + [True], obs)
    agent.update(rollout, step=8)
    # value targets first (all 8 observations, then the final one), in eval mode; then 2 epochs x 2 minibatches
    assert encoder.modes == [False, False, True, True, True, True], encoder.modes
    assert int(encoder.norm.num_batches_tracked) == 4 and encoder.training
    assert encoder.norm.running_mean.min() > 0.1  # the statistics moved toward the data's mean of 3


class _ShapedToy(gymnasium.Wrapper):
    """Fake env whose training reward is +1000 per step: it must never reach the eval return."""

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, {**info, "train_reward": 1000.0}


def _fake_cfg(tmp_path, *overrides):
    base = [
        "paradigm=on_policy",
        "env.name=fake",
        "env.from_pixels=false",
        "env.frame_stack=1",
        "env.episode_steps=20",
        "encoder.name=identity",
        "agent.name=ppo",
        "agent.hidden_dim=64",
        "agent.batch_size=64",
        "agent.epochs=4",
        "agent.rollout_steps=200",
        "agent.lr=0.003",
        "agent.gamma=0.9",
        "eval_episodes=10",
        "progress=false",
        "tensorboard=false",
        f"runs_dir={tmp_path}",
        "checkpoint_every_frames=0",
    ]
    data = config.merge({}, config.parse_overrides([*base, *overrides]))
    return config.from_dict(data)


def test_reward_shaping_cannot_reach_eval_return(tmp_path, monkeypatch):
    import visrep.envs

    real = visrep.envs.make_env
    monkeypatch.setattr(
        visrep.envs, "make_env", lambda env_cfg, seed: _ShapedToy(real(env_cfg, seed))
    )
    cfg = _fake_cfg(tmp_path, "frames=400", "eval_every_frames=200")
    summary = on_policy.run(cfg, tmp_path, resume=False)
    from visrep.log import read_csv

    evals = [float(r["return_mean"]) for r in read_csv(tmp_path / "eval.csv")]
    episodes = [r for r in read_csv(tmp_path / "train.csv") if r.get("episode_return")]
    assert len(evals) == 3 and all(
        0 <= e <= 20 for e in evals
    )  # raw rewards are in [0, 1] per step
    assert all(float(r["episode_train_return"]) == 20_000 for r in episodes)
    assert all(float(r["episode_return"]) <= 20 for r in episodes)
    assert summary["frame"] == 400


def test_resume_continues_from_checkpoint(tmp_path):
    cfg = _fake_cfg(tmp_path, "frames=400", "eval_every_frames=400", "eval_episodes=1")
    on_policy.run(cfg, tmp_path, resume=False)
    longer = cfg.replace(frames=800)
    summary = on_policy.run(longer, tmp_path, resume=True)
    from visrep.log import read_csv

    assert summary["frame"] == 800 and summary["updates"] == 4  # counted across the resume
    assert [int(r["frame"]) for r in read_csv(tmp_path / "eval.csv")] == [0, 400, 800]


@pytest.mark.parametrize("seed", [1])
def test_ppo_learns_fake_goal_reaching(tmp_path, seed):
    """Random Beta policy scores ~12 of 20; a learnt one clearly more (fails if PPO does not
    learn)."""
    cfg = _fake_cfg(tmp_path, "frames=6000", "eval_every_frames=6000", f"seed={seed}")
    summary = on_policy.run(cfg, tmp_path, resume=False)
    from visrep.log import read_csv

    first, last = (float(r["return_mean"]) for r in read_csv(tmp_path / "eval.csv"))
    assert last > 16.0 and last > first + 2.0, (first, last, summary)


def test_report_counts_trainable_parameters_and_rollout_bytes():
    from visrep.analysis.ppo_report import memory_table, parameter_table

    space = spaces.Box(np.array([-1, 0, 0], np.float32), np.ones(3, np.float32))
    encoder = freeze_(make_conv6(Conv6Config(), (4, 96, 96)))
    rows = parameter_table(make_ppo(PPOConfig(), encoder, (4, 96, 96), space, "cpu"))
    # conv6: kernels 4,3,3,3,3,3 over widths 4 -> 8,16,32,64,128,64, each c_in*c_out*k*k + c_out bias
    widths, kernels = (4, 8, 16, 32, 64, 128, 64), (4, 3, 3, 3, 3, 3)
    encoder_count = sum(widths[i] * widths[i + 1] * k * k + widths[i + 1] for i, k in enumerate(kernels))
    assert encoder_count == 172_472
    assert rows["encoder"] == {"total": encoder_count, "trainable": 0}
    actor = (64 * 100 + 100) + 2 * (100 * 3 + 3)  # body Linear(64,100), alpha and beta heads Linear(100,3)
    critic = (64 * 100 + 100) + (100 * 1 + 1)  # Linear(64,100), Linear(100,1)
    assert (actor, critic) == (7_106, 6_601)
    assert rows["all"]["trainable"] == actor + critic  # the study's "around 13K" policy weights
    memory = memory_table((4, 96, 96), 64, 5000, (3,))
    assert (
        memory["frames_obs_bytes"] == 5000 * 4 * 96 * 96
        and memory["features_obs_bytes"] == 5000 * 256
    )


def test_bf16_channels_last_pixel_update_tracks_fp32():
    space = spaces.Box(np.array([-1, 0, 0], np.float32), np.ones(3, np.float32))
    frames = np.random.default_rng(2).integers(0, 255, (4, 4, 96, 96), dtype=np.uint8)
    runs = {}
    for precision, channels_last in (("fp32", False), ("bf16", True)):
        torch.manual_seed(0)
        agent = make_ppo(PPOConfig(epochs=1, batch_size=4), make_conv6(Conv6Config(), (4, 96, 96)), (4, 96, 96),
                         space, "cpu", precision=precision, channels_last=channels_last)
        buffer = RolloutBuffer(4, agent.stored_shape, agent.stored_dtype, agent.action_shape, agent.action_dtype)
        for t in range(4):
            buffer.add(frames[t], np.full(3, 0.5, np.float32), -1.0, float(t), False, False, frames[(t + 1) % 4])
        torch.manual_seed(1)  # same minibatch order
        before = agent.encoder.trunk.layers[0][0].weight.clone()
        runs[precision] = agent.update(buffer.tensors(), step=4)
        assert not torch.equal(before, agent.encoder.trunk.layers[0][0].weight)
        assert agent.act(frames[0], 0, eval_mode=True).dtype == np.float32
    assert all(np.isfinite(v) for v in runs["bf16"].values())
    for key, value in runs["fp32"].items():
        if "loss" in key:
            assert abs(runs["bf16"][key] - value) <= 0.05 * abs(value) + 0.05, (key, runs["bf16"][key], value)


def test_oscillation_indicator_reads_the_encoders_gradient_per_minibatch_before_clipping():
    # agent.oscillation_window=2 with two minibatch steps per update: (|g1| + |g2|) / |g1 + g2| of the
    # last conv's gradient, unchanged by clipping at 1e-6; silent when off and when the encoder is frozen
    from visrep.oscillation import last_conv_weight
    from visrep.train.instruments import Oscillation

    space = spaces.Box(np.array([-1, 0, 0], np.float32), np.ones(3, np.float32))
    frames = np.random.default_rng(1).integers(0, 255, (4, 4, 96, 96), dtype=np.uint8)

    def run(cfg: PPOConfig, frozen: bool = False):
        encoder = make_conv6(Conv6Config(), (4, 96, 96))
        if frozen:
            freeze_(encoder)
        agent = make_ppo(cfg, encoder, (4, 96, 96), space, "cpu")
        if cfg.oscillation_window:  # as a run's instruments attach it (train/instruments.py)
            Oscillation(cfg.oscillation_window).attach(agent)
        buffer = RolloutBuffer(4, agent.stored_shape, agent.stored_dtype, agent.action_shape, agent.action_dtype)
        stored = [agent.store(frame) for frame in frames]  # frames, or a frozen encoder's features
        for t in range(4):
            _, sample, log_prob = agent.explore(stored[t])
            buffer.add(stored[t], sample, log_prob, float(t), False, False, stored[(t + 1) % 4])
        weight, grads = last_conv_weight(agent.encoder), []
        seen = weight.register_hook(lambda g: grads.append(g.detach().clone())) if not frozen else None
        metrics = agent.update(buffer.tensors(), step=4)
        if seen is not None:
            seen.remove()
        return metrics, grads

    metrics, grads = run(PPOConfig(epochs=1, batch_size=2, oscillation_window=2, max_grad_norm=1e-6))
    assert len(grads) == 2
    expected = (grads[0].norm() + grads[1].norm()) / (grads[0] + grads[1]).norm()
    assert metrics["diagnostics/oscillation"] == pytest.approx(expected.item(), rel=1e-5)
    assert "diagnostics/oscillation" not in run(PPOConfig(epochs=1, batch_size=2))[0]
    assert "diagnostics/oscillation" not in run(PPOConfig(epochs=1, batch_size=2, oscillation_window=2), True)[0]
    with pytest.raises(ValueError, match="oscillation_window"):
        PPOConfig(oscillation_window=-1)


def test_the_decoupled_studys_two_tables_from_best_agent_rows():
    """Table 1: each seed's best agent and a Total pooling the seeds' trials; Table 2: the best seed per
    agent beside all eight of the study's rows (its external baselines included)."""
    from visrep.analysis.ppo_report import STUDY_TABLE2, markdown, pooled, study_tables

    rows = [{"run_name": "Raw-Pixel", "seed": 1, "episodes": 100, "return_mean": 800.0, "return_std": 10.0},
            {"run_name": "Raw-Pixel", "seed": 2, "episodes": 100, "return_mean": 900.0, "return_std": 10.0},
            {"run_name": "Random-CNN", "seed": 1, "episodes": 100, "return_mean": 5.0, "return_std": 2.0}]
    mean, std = pooled(rows[:2])
    assert mean == 850.0 and abs(std - (10.0**2 + 50.0**2) ** 0.5) < 1e-9  # within- and between-seed spread
    tables = study_tables(rows)
    first = [(r["seed"], round(r["return_mean"])) for r in tables["table1"][:3]]
    assert first == [(1, 800), (2, 900), ("Total", 850)]
    assert [(r["run_name"], r["seed"]) for r in tables["table2"]] == [("Raw-Pixel", 2), ("Random-CNN", 1)]
    assert len(STUDY_TABLE2) == 8 and "DQN (Prieur 2017)" in STUDY_TABLE2
    text = markdown({"parameters": {}, "memory": {}, "best_agents": [dict(r, run_dir="/x/a", best_frame=0)
                                                                      for r in rows]})
    assert "| Raw-Pixel | Total | 850 ± 51 | 895 ± 46 |" in text
    assert "| World Models (Ha and Schmidhuber 2018) (study) |" in text
