"""AIC read against its paper (issue 29, ../shared/reviews/aic-paper-vs-code.md): each test fails on the
code before the fixes. One-step dynamics targets (Eq. 12-13), Alg. 1 line 9 on by default, the policy on
the frozen online encoder (Sec. 3.4), BatchNorm modes inside L_trans, Eq. 14's term weights and their
gradient norms, the drift columns across a representation stage, the AIC-DQN Q head's depth, and the
representation half as one part that both AIC agents hold."""

from __future__ import annotations

import csv

import gymnasium as gym
import numpy as np
import pytest
import torch
from torch import nn

from visrep.agents.aic import AIC, AICConfig
from visrep.agents.aic_dqn import AICDQN, AICDQNConfig
from visrep.agents.aic_representation import AICRepresentation, batch_statistics
from visrep.data import ReplayBuffer
from visrep.encoders.resnet import ResNetConfig, make_resnet
from visrep.objectives.dynamics import DynamicsHeads
from visrep.objectives.topology import TopologyDistillation
from visrep.train.drift import drift_columns, linear_cka
from visrep.types import Batch

pytestmark = pytest.mark.usefixtures("one_thread")

SHAPE = (9, 32, 32)
SPACE = gym.spaces.Box(-1, 1, (2,), np.float32)


class RecordingHeads(DynamicsHeads):
    """The real heads, remembering the reward and next observation their terms were given."""

    def terms(self, z, action, reward, next_z, next_obs):
        self.seen = {"reward": reward.detach().clone(), "next_obs": next_obs.detach().clone()}
        return super().terms(z, action, reward, next_z, next_obs)


def resnet():
    return make_resnet(ResNetConfig(width=4, feature_dim=16), SHAPE)


def build(seed=0, **overrides) -> AIC:
    torch.manual_seed(seed)
    cfg = AICConfig(**{"hidden_dim": 32, "dynamics_hidden_dim": 32, **overrides})
    encoder = resnet()
    return AIC(cfg, encoder, SHAPE, SPACE, torch.device("cpu"), TopologyDistillation(encoder.repr_dim, cfg.distill_eps),
               RecordingHeads(encoder.repr_dim, 2, SHAPE, 32))


def n_step_replay(n=3) -> ReplayBuffer:
    """Two 6-step episodes of 3-channel frames whose pixels hold the step index; reward r_t = t + 1."""
    replay = ReplayBuffer(100, (3, 32, 32), 3, (2,), n_step=n, gamma=0.5)
    for _ in range(2):
        replay.add_first(np.full((3, 32, 32), 0, np.uint8))
        for t in range(6):
            replay.add(np.array([0.1 * t, -0.1], np.float32), float(t + 1), np.full((3, 32, 32), t + 1, np.uint8),
                       terminated=False, truncated=t == 5)
    return replay


# ---------------------------------------------------------------- 1. one-step dynamics targets
def test_n_step_batches_carry_their_one_step_view_of_the_same_indices():
    replay = n_step_replay()
    idx = np.array([0, 2, 7])  # t = 0, 2 of episode 0; t = 0 of episode 1 (absolute frame 7)
    batch = replay.sample_at(idx)
    one = batch.transition()
    assert torch.equal(one.obs, batch.obs) and torch.equal(one.action, batch.action)
    assert one.reward[:, 0].tolist() == [1.0, 3.0, 1.0]  # r_t
    assert batch.reward[:, 0].tolist() == [1 + 0.5 * 2 + 0.25 * 3, 3 + 0.5 * 4 + 0.25 * 5, 1 + 0.5 * 2 + 0.25 * 3]
    assert one.discount[:, 0].tolist() == [0.5] * 3 and batch.discount[:, 0].tolist() == [0.125] * 3
    assert one.next_obs[:, -1, 0, 0].tolist() == [1, 3, 1]  # the newest frame of o_{t+1}
    assert batch.next_obs[:, -1, 0, 0].tolist() == [3, 5, 3]  # of o_{t+3}
    assert ReplayBuffer(100, (3, 32, 32), 3, (2,), n_step=1).one_step_view is False
    assert batch.to("cpu").transition().reward[:, 0].tolist() == [1.0, 3.0, 1.0]


def test_aic_dynamics_heads_regress_r_t_and_o_t_plus_1_under_n_step_replay():
    agent, batch = build(), n_step_replay().sample_at(np.array([0, 2, 7, 8]))
    agent.representation_update(batch, step=0)
    seen = agent.dynamics.seen
    assert torch.equal(seen["reward"], batch.transition().reward)  # not the 3-step return
    assert torch.equal(seen["next_obs"], batch.transition().next_obs)
    assert not torch.equal(seen["reward"], batch.reward)


def test_dqn_and_sac_objectives_read_the_one_step_view():
    from visrep import config
    from visrep.train import builders

    cfg = config.load("vizdoom/fake-dqn", ["objective.name=deepmdp", "replay.n_step=3"])
    env = builders.build_env(cfg, 0)
    agent = builders.build_agent(cfg, env.observation_space, env.action_space, torch.device("cpu"))
    replay = builders.build_replay(cfg, env)
    assert replay.one_step_view and replay.n_step == 3
    obs, _ = env.reset(seed=0)
    replay.add_first(obs[-replay.frame_shape[0]:])
    for t in range(8):
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        replay.add(np.int64(t % 3), float(t + 1), obs[-replay.frame_shape[0]:], terminated, truncated)
        if terminated or truncated:
            break
    batch = replay.sample_at(np.array([0, 1]))
    assert torch.equal(agent._objective_batch(batch).reward, batch.transition().reward)
    assert not torch.equal(batch.transition().reward, batch.reward)


# ---------------------------------------------------------------- 2. Alg. 1 line 9 by default
def test_alg1_line9_runs_by_default_in_both_aic_agents():
    assert AICConfig().representation_td and AICDQNConfig().representation_td
    agent = build()
    adaptors = [a.weight.clone() for a in agent.momentum.adaptors]
    metrics = agent.representation_update(n_step_replay().sample_at(np.array([0, 2, 7, 8])), step=0)
    assert "critic/loss" in metrics
    assert any(not torch.equal(a, b.weight) for a, b in zip(adaptors, agent.momentum.adaptors))


# ---------------------------------------------------------------- 3. the policy on the frozen f^o
def test_the_policy_reads_the_frozen_online_encoder_by_default():
    assert AICConfig().policy_encoder == "online" and AICDQNConfig().policy_encoder == "online"
    agent = build()
    agent.set_encoder_trainable(False)
    obs = n_step_replay().sample_at(np.array([2])).obs[0].numpy()
    before = agent.act(obs, 0, eval_mode=True)
    with torch.no_grad():
        for adaptor in agent.momentum.adaptors:
            adaptor.weight.normal_(0, 0.5)  # f^m changes a lot: the online policy does not see it
    np.testing.assert_array_equal(agent.act(obs, 0, eval_mode=True), before)
    adaptors = [a.weight.clone() for a in agent.momentum.adaptors]
    agent.update(n_step_replay().sample_at(np.array([0, 2, 7, 8])), step=0)  # the policy stage
    assert all(torch.equal(a, b.weight) for a, b in zip(adaptors, agent.momentum.adaptors))
    momentum = build(policy_encoder="momentum")
    momentum.set_encoder_trainable(False)
    first = momentum.act(obs, 0, eval_mode=True)
    with torch.no_grad():
        for adaptor in momentum.momentum.adaptors:
            adaptor.weight.normal_(0, 0.5)
    assert not np.array_equal(momentum.act(obs, 0, eval_mode=True), first)  # the other reading stays an option


# ---------------------------------------------------------------- 5. BatchNorm modes inside L_trans
@pytest.mark.parametrize("target_bn, zero", [("batch", True), ("running", False)])
def test_l_trans_is_zero_at_identical_encoders_only_with_matching_batchnorm_modes(target_bn, zero):
    # theta^m = theta^o (no EMA step yet), beta = 0, W = I: the teacher's and the student's states agree
    # exactly when both normalise by the batch; the teacher on running statistics (the old code) does not
    agent = build(target_bn=target_bn, momentum_update="stage", representation_td=False)
    batch = n_step_replay().sample_at(np.array([0, 1, 2, 3, 7, 8, 9]))
    metrics = agent.representation_update(batch, step=0)
    assert (metrics["representation/trans"] == 0.0) is zero, metrics["representation/trans"]


def test_batch_statistics_leaves_running_statistics_and_modes_untouched():
    encoder = resnet().eval()
    before = {k: v.clone() for k, v in encoder.state_dict().items()}
    x = torch.randint(0, 256, (4, *SHAPE), dtype=torch.uint8)
    with torch.no_grad():
        eval_out = encoder(x)
        with batch_statistics(encoder):
            batch_out = encoder(x)
    assert not torch.allclose(eval_out, batch_out) and not encoder.training
    assert all(torch.equal(v, before[k]) for k, v in encoder.state_dict().items())


# ---------------------------------------------------------------- 6. Eq. 14's weights and their gradients
def test_eq14_weights_scale_each_term_and_each_terms_gradient_on_the_state_is_logged():
    batch = n_step_replay().sample_at(np.array([0, 2, 7, 8]))
    plain = build(momentum_update="stage", representation_td=False).representation_update(batch, step=0)
    weighted = build(momentum_update="stage", representation_td=False, reward_weight=2.0, state_weight=0.5,
                     dec_weight=3.0, trans_weight=4.0, reward_scale=10.0).representation_update(batch, step=0)
    assert {"grad_z/reward", "grad_z/state", "grad_z/dec", "grad_z/trans"} <= set(plain)
    expected = (2.0 * weighted["dynamics/reward"] + 0.5 * weighted["dynamics/state"] + 3.0 * weighted["dynamics/dec"]
                + 4.0 * weighted["representation/trans"])
    assert weighted["representation/loss"] == pytest.approx(expected, rel=1e-5)
    assert weighted["dynamics/reward"] > 10 * plain["dynamics/reward"]  # R regresses 10 r_t
    plain_sum = sum(plain[k] for k in ("dynamics/reward", "dynamics/state", "dynamics/dec", "representation/trans"))
    assert plain["representation/loss"] == pytest.approx(plain_sum, rel=1e-5)  # the paper: unweighted
    assert weighted["grad_z/dec"] == pytest.approx(3.0 * plain["grad_z/dec"], rel=1e-4)  # same heads, same batch


def test_term_gradient_norms_by_hand():
    from visrep.agents.aic_representation import grad_norms_on

    z = torch.tensor([[3.0, 4.0]], requires_grad=True)
    norms = grad_norms_on(z, {"a": (z ** 2).sum(), "b": 0.5 * z.sum(), "c": torch.tensor(1.0)})
    assert norms == {"grad_z/a": pytest.approx(10.0), "grad_z/b": pytest.approx(0.5 * 2 ** 0.5)}


# ---------------------------------------------------------------- 4. drift across a representation stage
def test_linear_cka_by_hand():
    g = torch.Generator().manual_seed(0)
    x = torch.randn(50, 6, generator=g)
    rotation, _ = torch.linalg.qr(torch.randn(6, 6, generator=g))
    assert linear_cka(x, 3.0 * x @ rotation + 1.0) == pytest.approx(1.0, abs=1e-9)
    assert linear_cka(x, torch.randn(50, 6, generator=g)) < 0.4
    # one-column case: CKA is the squared correlation
    a, b = torch.tensor([[1.0], [2.0], [3.0], [4.0]]), torch.tensor([[1.0], [3.0], [2.0], [4.0]])
    assert linear_cka(a, b) == pytest.approx(0.8 ** 2)
    cols = drift_columns((a, torch.tensor([0, 1, 1, 2])), (b, torch.tensor([0, 1, 2, 2])))
    assert cols["drift/action_agreement"] == 0.75 and "drift/action_rms" not in cols
    cont = drift_columns((a, torch.zeros(4, 2)), (a, torch.full((4, 2), 0.5)))
    assert cont["drift/action_rms"] == pytest.approx(0.5) and cont["drift/feature_change"] == 0.0


def test_epochs_csv_logs_the_drift_of_the_policys_features_and_actions(tmp_path):
    from visrep import config, rundir
    from visrep.train import alternating

    cfg = config.load("debug", [f"runs_dir={tmp_path}", "paradigm=alternating", "agent.name=aic",
                                "agent.batch_size=16", "agent.hidden_dim=32", "agent.dynamics_hidden_dim=32",
                                "encoder.name=conv4", "encoder.feature_dim=16", "env.episode_steps=20",
                                "frames=120", "seed_frames=60", "alternate.collect_frames=60",
                                "alternate.policy_updates=3", "alternate.max_epochs=2", "alternate.min_epochs=2",
                                "eval_every_frames=120", "eval_episodes=1", "checkpoint_every_frames=0",
                                "progress=false", "tensorboard=false"])
    trainer = alternating.AlternatingTrainer(cfg, rundir.create_run_dir(cfg))
    trainer.run()
    with (trainer.run_dir / "epochs.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4  # two stages of two epochs
    for row in rows:
        assert 0.0 <= float(row["drift/cka"]) <= 1.0 + 1e-9
        assert float(row["drift/feature_change"]) > 0 and float(row["drift/action_rms"]) >= 0


# ---------------------------------------------------------------- 7-8. AIC-DQN's head and parts
def test_aic_dqn_q_head_is_a_3_layer_mlp_and_both_agents_hold_one_representation_part():
    from visrep import config
    from visrep.train import builders

    cfg = config.load("vizdoom/fake-aic-dqn")
    env = builders.build_env(cfg, 0)
    dqn = builders.build_agent(cfg, env.observation_space, env.action_space, torch.device("cpu"))
    assert sum(isinstance(m, nn.Linear) for m in dqn.q.modules()) == 3  # Sec. 3.2: 3-layer heads
    assert isinstance(dqn.rep, AICRepresentation) and isinstance(build().rep, AICRepresentation)
    # owned, not borrowed: no AIC method attached to AIC-DQN as a class attribute
    assert not any(getattr(AICDQN, name, None) is member for name, member in vars(AIC).items() if callable(member))
    assert dqn.encoder is dqn.rep.encoder and dqn.representation_opt is dqn.rep.opt


def test_a_batch_without_one_step_view_is_its_own_transition():
    b = Batch(torch.zeros(2, 3), torch.zeros(2, 1), torch.ones(2, 1), torch.ones(2, 1), torch.zeros(2, 3))
    assert b.transition() is b
