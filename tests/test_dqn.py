"""DQN (agents/dqn.py): target and Huber loss by hand, epsilon schedule, RNG-free greedy evaluation,
gradient isolation for every representation variant, checkpoint round trip, learning on the fake env."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from visrep import config
from visrep.agents.dqn import DQNConfig, dqn_target, epsilon_at
from visrep.train import builders
from visrep.types import Batch

VARIANTS = {
    "dqn": [],
    "drq": ["agent.augment=shift", "agent.augment_pad=2", "agent.k_target=2", "agent.m_q=2"],
    "svea": ["agent.augment=shift", "agent.augment_pad=2", "agent.svea=true"],
    "curl": ["objective.name=curl"],
    "deepmdp": ["objective.name=deepmdp"],
    "double_q": ["agent.double_q=true"],
}


def build(overrides=(), seed=0):
    torch.manual_seed(seed)
    cfg = config.load("vizdoom/fake-dqn", list(overrides))
    env = builders.build_env(cfg, seed)
    agent = builders.build_agent(cfg, env.observation_space, env.action_space, torch.device("cpu"))
    return cfg, env, agent


def random_batch(size=8, seed=0, reward_scale=1.0):
    g = torch.Generator().manual_seed(seed)
    obs = torch.randint(0, 256, (size, 6, 16, 16), dtype=torch.uint8, generator=g)
    next_obs = torch.randint(0, 256, (size, 6, 16, 16), dtype=torch.uint8, generator=g)
    action = torch.randint(0, 5, (size,), generator=g)
    reward = reward_scale * torch.rand(size, 1, generator=g)
    discount = torch.full((size, 1), 0.99)
    discount[0] = 0.0  # a terminal transition
    return Batch(obs, action, reward, discount, next_obs)


def test_dqn_target_by_hand_plain_double_and_n_step():
    reward = torch.tensor([[1.0], [0.5], [2.0]])
    discount = torch.tensor([[0.9], [0.0], [0.9**3]])  # row 2: a 3-step return, gamma^3 (replay's form)
    next_q_target = torch.tensor([[1.0, 3.0], [2.0, 5.0], [4.0, -1.0]])
    next_q_online = torch.tensor([[4.0, 0.0], [0.0, 1.0], [0.0, 9.0]])
    plain = dqn_target(reward, discount, next_q_target)
    torch.testing.assert_close(plain, torch.tensor([[1.0 + 0.9 * 3.0], [0.5], [2.0 + 0.729 * 4.0]]))
    double = dqn_target(reward, discount, next_q_target, next_q_online)  # online argmax, target value
    torch.testing.assert_close(double, torch.tensor([[1.0 + 0.9 * 1.0], [0.5], [2.0 + 0.729 * -1.0]]))


def test_epsilon_schedule_is_linear_then_constant():
    cfg = DQNConfig(eps_init=1.0, eps_final=0.1, eps_steps=100)
    assert [round(epsilon_at(cfg, s), 6) for s in (0, 50, 100, 1000)] == [1.0, 0.55, 0.1, 0.1]


@pytest.mark.parametrize("double_q", [False, True])
def test_update_loss_is_the_huber_td_error_of_the_taken_action(double_q):
    """critic/loss equals Huber(Q(s)[a], r + discount Q'(s', a*)) recomputed here from the agent's own
    networks (rewards up to 10: errors beyond delta, so an MSE would differ)."""
    _, _, agent = build([f"agent.double_q={str(double_q).lower()}"])
    batch = random_batch(reward_scale=10.0)
    with torch.no_grad():
        q_next_target = agent.q_target(agent.encoder_target(batch.next_obs))
        q_next_online = agent.q(agent.encoder(batch.next_obs))
        a_star = (q_next_online if double_q else q_next_target).argmax(1, keepdim=True)
        target = batch.reward + batch.discount * q_next_target.gather(1, a_star)
        q = agent.q(agent.encoder(batch.obs)).gather(1, batch.action.view(-1, 1))
        expected = F.huber_loss(q, target, delta=1.0).item()
        mse = F.mse_loss(q, target).item()
    metrics = agent.update(batch, step=0)
    assert metrics["critic/loss"] == pytest.approx(expected, rel=1e-5)
    assert abs(expected - mse) > 1.0  # the check can tell Huber from MSE


def test_greedy_evaluation_with_eps_zero_draws_no_random_numbers():
    _, env, agent = build(["agent.eval_eps=0.0"])
    obs, _ = env.reset(seed=0)
    torch_state, np_state = torch.get_rng_state(), np.random.get_state()[1].copy()
    actions = {int(agent.act(obs, step=0, eval_mode=True)) for _ in range(20)}
    assert torch.equal(torch.get_rng_state(), torch_state)
    assert np.array_equal(np.random.get_state()[1], np_state)
    assert len(actions) == 1  # greedy: always the argmax
    _, _, noisy = build(["agent.eval_eps=0.5"])
    noisy.act(obs, step=0, eval_mode=True)
    assert not torch.equal(torch.get_rng_state(), torch_state)  # a positive eps does draw


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_gradient_isolation_per_variant(variant):
    """The TD loss (+ objective) trains the encoder and Q head; targets get no gradient and do not
    move between target updates; a CURL key encoder moves only by its EMA; a frozen encoder stays put."""
    _, _, agent = build(VARIANTS[variant] + ["agent.target_update_every=1000"])
    before = {name: copy.deepcopy(module.state_dict()) for name, module in
              (("encoder", agent.encoder), ("encoder_target", agent.encoder_target), ("q", agent.q),
               ("q_target", agent.q_target))}
    metrics = agent.update(random_batch(), step=0)
    assert all(np.isfinite(v) for v in metrics.values()), metrics
    for name in ("encoder_target", "q_target"):
        module = getattr(agent, name)
        assert all(p.grad is None for p in module.parameters()), name
        assert all(torch.equal(v, before[name][k]) for k, v in module.state_dict().items()), name
    for name in ("encoder", "q"):
        changed = [k for k, v in getattr(agent, name).state_dict().items() if not torch.equal(v, before[name][k])]
        assert changed, f"{name} did not train"
    if variant == "curl":
        assert all(p.grad is None for p in agent.objective.key_encoder.parameters())
    if variant in ("curl", "deepmdp"):
        assert any(p.grad is not None for p in agent.objective.parameters() if p.requires_grad)
    agent.set_encoder_trainable(False)
    frozen = copy.deepcopy(agent.encoder.state_dict())
    q_before = copy.deepcopy(agent.q.state_dict())
    agent.update(random_batch(seed=1), step=1)
    assert all(torch.equal(v, frozen[k]) for k, v in agent.encoder.state_dict().items())
    assert any(not torch.equal(v, q_before[k]) for k, v in agent.q.state_dict().items())


def test_target_network_hard_copy_every_n_updates():
    _, _, agent = build(["agent.target_update_every=2"])
    agent.update(random_batch(), step=0)
    assert not torch.equal(agent.q.net[0].weight, agent.q_target.net[0].weight)
    agent.update(random_batch(seed=1), step=1)
    assert torch.equal(agent.q.net[0].weight, agent.q_target.net[0].weight)  # tau = 1: a copy
    assert torch.equal(agent.encoder.head[0].weight, agent.encoder_target.head[0].weight)


def test_checkpoint_round_trip_gives_identical_actions_and_continuation():
    _, env, agent = build(["objective.name=curl"])
    agent.update(random_batch(), step=0)
    _, _, restored = build(["objective.name=curl"], seed=1)
    restored.load_state_dict(copy.deepcopy(agent.state_dict()))
    obs, _ = env.reset(seed=3)
    for _ in range(5):
        assert int(agent.act(obs, 10_000, eval_mode=True)) == int(restored.act(obs, 10_000, eval_mode=True))
        obs, *_ = env.step(agent.act(obs, 10_000, eval_mode=True))
    torch.manual_seed(7)
    first = agent.update(random_batch(seed=2), step=1)
    torch.manual_seed(7)
    second = restored.update(random_batch(seed=2), step=1)
    assert first == second


def test_dqn_refuses_box_actions():
    from gymnasium import spaces

    from visrep.errors import ConfigError

    cfg, _, agent = build()
    with pytest.raises(ConfigError, match="Discrete"):
        type(agent)(cfg.agent, agent.encoder, (6, 16, 16), spaces.Box(-1, 1, (2,)), torch.device("cpu"))


# 1-D states (Discrete(3): stay, right, left), short horizon: DQN learns sign(g - p) in a few seconds
LEARN = ["env.from_pixels=false", "env.frame_stack=1", "env.action_dim=1", "encoder.name=identity",
         "replay.gamma=0.9", "replay.n_step=3", "frames=3000", "eval_every_frames=3000", "eval_episodes=10"]


def test_dqn_learns_the_discrete_fake_env_through_the_cli(tmp_path, monkeypatch):
    """The CLI end to end: `visrep train vizdoom/fake-dqn` beats a random policy by a clear margin."""
    from visrep import cli
    from visrep.train.evaluate import evaluate

    monkeypatch.chdir(tmp_path)
    assert cli.main(["train", "vizdoom/fake-dqn", *LEARN, "run_name=dqn", "progress=false"]) == 0
    import csv

    rows = list(csv.DictReader(open(next(tmp_path.rglob("eval.csv")))))
    learned = float(rows[-1]["return_mean"])
    cfg = config.load("vizdoom/fake-dqn", LEARN)
    env = builders.build_eval_env(cfg)
    rng = np.random.default_rng(0)

    class Random:
        def act(self, obs, step, eval_mode):
            return np.asarray(rng.integers(3))

    random_return = evaluate(Random(), env, 10, cfg.seed, 0)["return_mean"]
    assert learned > random_return + 2.0, (learned, random_return)


def test_drq_target_is_the_mean_over_k_views_and_loss_the_mean_over_m():
    """K = 2 with a view function that blanks the second copy: the target is the mean of the targets
    of next_obs and of a blank frame (a sum, or a reshape that mixes rows, fails)."""
    _, _, agent = build(["agent.k_target=2", "agent.m_q=2"])

    def blank_second_copy(x):
        x = x.clone()
        x[len(x) // 2:] = 0
        return x

    agent.aug = blank_second_copy
    batch = random_batch()
    blank = Batch(batch.obs, batch.action, batch.reward, batch.discount, torch.zeros_like(batch.next_obs))
    with torch.no_grad():
        def target(b):
            return b.reward + b.discount * agent.q_target(agent.encoder_target(b.next_obs)).max(1, keepdim=True).values
        expected = 0.5 * (target(batch) + target(blank))
        q_real = agent.q(agent.encoder(batch.obs)).gather(1, batch.action.view(-1, 1))
        q_blank = agent.q(agent.encoder(torch.zeros_like(batch.obs))).gather(1, batch.action.view(-1, 1))
        loss = 0.5 * (F.huber_loss(q_real, expected) + F.huber_loss(q_blank, expected))
    torch.testing.assert_close(agent._target_q(batch), expected)
    assert agent.update(batch, step=0)["critic/loss"] == pytest.approx(loss.item(), rel=1e-5)


def test_oscillation_indicator_reads_the_encoders_td_gradient_before_clipping():
    # agent.oscillation_window=2: after two updates (|g1| + |g2|) / |g1 + g2| of the last conv's gradient
    from visrep.oscillation import last_conv_weight
    from visrep.train.instruments import Oscillation
    _, _, agent = build(["agent.oscillation_window=2", "agent.grad_clip=1e-6"])  # clipping must not change it
    Oscillation(2).attach(agent)  # as a run's instruments attach it (train/instruments.py)
    weight, grads = last_conv_weight(agent.encoder), []
    seen = weight.register_hook(lambda g: grads.append(g.detach().clone()))
    first = agent.update(random_batch(seed=1), step=0)
    second = agent.update(random_batch(seed=2), step=1)
    seen.remove()
    assert "diagnostics/oscillation" not in first and len(grads) == 2
    expected = (grads[0].norm() + grads[1].norm()) / (grads[0] + grads[1]).norm()
    assert second["diagnostics/oscillation"] == pytest.approx(expected.item(), rel=1e-5)
    _, _, plain = build()
    assert "diagnostics/oscillation" not in plain.update(random_batch(seed=1), step=0)  # off by default
