"""AIC on DQN (agents/aic_dqn.py): the TD step trains only beta + the Q head, one-hot actions in the
dynamics heads, the double-Q target on f^m by hand, RNG-free greedy acting, checkpoints, and
``visrep train vizdoom/fake-aic-dqn`` end to end through the CLI with a mid-stage stop and resume."""

from __future__ import annotations

import csv
import io
import os
import signal
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch import nn

from visrep import checkpoint, cli, config
from visrep.agents.aic_dqn import AICDQN, OneHotActions, one_hot_actions
from visrep.errors import ConfigError
from visrep.train import builders
from visrep.types import Batch

pytestmark = pytest.mark.usefixtures("one_thread")
PRESET = "vizdoom/fake-aic-dqn"


def build(overrides=(), seed=0):
    torch.manual_seed(seed)
    cfg = config.load(PRESET, list(overrides))
    env = builders.build_env(cfg, seed)
    agent = builders.build_agent(cfg, env.observation_space, env.action_space, torch.device("cpu"))
    return cfg, env, agent


def random_batch(size=8, seed=0, reward_scale=1.0) -> Batch:
    g = torch.Generator().manual_seed(seed)
    obs = torch.randint(0, 256, (size, 6, 16, 16), dtype=torch.uint8, generator=g)
    next_obs = torch.randint(0, 256, (size, 6, 16, 16), dtype=torch.uint8, generator=g)
    action = torch.randint(0, 5, (size,), generator=g)
    reward = reward_scale * torch.rand(size, 1, generator=g)
    discount = torch.full((size, 1), 0.99**3)  # 3-step returns, as the preset's replay gives them
    discount[0] = 0.0  # a terminal transition
    return Batch(obs, action, reward, discount, next_obs)


def snapshot(module: nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def moved(module: nn.Module, before: dict) -> list[str]:
    return [k for k, v in module.state_dict().items() if not torch.equal(v, before[k])]


def perturb_(module: nn.Module, scale: float = 0.1, seed: int = 3) -> None:
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in module.parameters():
            p.add_(torch.randn(p.shape, generator=g) * scale)


# ---------------------------------------------------------------- policy stage: what trains what
@pytest.mark.parametrize("policy", ["momentum", "online"])
def test_td_step_trains_only_the_q_head_and_the_adaptors_of_a_momentum_policy(policy):
    """Even with f^o trainable, the policy stage's TD step leaves f^o, theta^m, the target Q head and the
    representation heads bit-identical (no gradient either) and moves Q, and beta only when the policy
    reads f^m (``policy_encoder=momentum``); on the frozen f^o (the default) beta gets no gradient."""
    _, _, agent = build(["agent.target_update_every=1000", f"agent.policy_encoder={policy}"])
    agent.set_encoder_trainable(True)
    parts = {"encoder": agent.encoder, "theta_m": agent.momentum.momentum, "adaptors": agent.momentum.adaptors,
             "q": agent.q, "q_target": agent.q_target, "distillation": agent.distillation,
             "dynamics": agent.dynamics}
    before = {name: snapshot(m) for name, m in parts.items()}
    metrics = agent.update(random_batch(), step=0)
    assert all(np.isfinite(v) for v in metrics.values()), metrics
    assert set(metrics) == {"critic/loss", "critic/q", "critic/target_q", "explore/epsilon"}
    for name in ("encoder", "theta_m", "q_target", "distillation", "dynamics"):
        assert not moved(parts[name], before[name]), name
        assert all(p.grad is None for p in parts[name].parameters()), name
    if policy == "momentum":
        assert moved(agent.momentum.adaptors, before["adaptors"]), "the TD loss must train beta (Eq. 3-4)"
    else:
        assert not moved(agent.momentum.adaptors, before["adaptors"])
    assert moved(agent.q, before["q"])


def test_representation_stage_trains_the_online_encoder_by_aic_objectives_not_the_q_head():
    _, _, agent = build(["agent.representation_td=false"])
    agent.set_encoder_trainable(True)
    q, adaptors, encoder = snapshot(agent.q), snapshot(agent.momentum.adaptors), snapshot(agent.encoder)
    metrics = agent.representation_update(random_batch(), step=0)
    assert {"representation/loss", "representation/trans", "dynamics/reward", "momentum/source_weight"} <= set(metrics)
    assert moved(agent.encoder, encoder)
    assert not moved(agent.q, q) and not moved(agent.momentum.adaptors, adaptors)
    agent.set_encoder_trainable(False)
    with pytest.raises(RuntimeError, match="set_encoder_trainable"):
        agent.representation_update(random_batch(), step=0)


def test_representation_td_runs_the_dqn_td_step_inside_each_representation_step_by_default():
    """Alg. 1 line 9, on by default: AIC's representation update calls this agent's DQN TD step on f^m
    (beta and Q move, the TD metrics are logged), not SAC's."""
    _, _, agent = build()
    agent.set_encoder_trainable(True)
    q, adaptors = snapshot(agent.q), snapshot(agent.momentum.adaptors)
    metrics = agent.representation_update(random_batch(), step=0)
    assert {"critic/loss", "explore/epsilon", "representation/loss"} <= set(metrics)
    assert moved(agent.q, q) and moved(agent.momentum.adaptors, adaptors) and agent.updates == 1


# ---------------------------------------------------------------- one-hot actions in the dynamics heads
def test_one_hot_actions_by_hand():
    expected = torch.tensor([[0.0, 0, 1, 0, 0], [1, 0, 0, 0, 0], [0, 0, 0, 0, 1]])
    assert torch.equal(one_hot_actions(torch.tensor([2, 0, 4]), 5), expected)
    assert torch.equal(one_hot_actions(torch.tensor([[2], [0], [4]]), 5), expected)  # (B, 1) too


def test_dynamics_heads_read_state_and_one_hot_action_and_their_reward_term_by_hand():
    """The heads' (s, a) input is (B, repr + |A|) = [z, one-hot(a)]; L_reward recomputed from a
    one-hot matrix written out here equals the logged ``dynamics/reward``."""
    _, _, agent = build()
    assert isinstance(agent.dynamics, OneHotActions) and agent.dynamics.num_actions == 5
    heads = agent.dynamics.heads
    repr_dim = agent.encoder.repr_dim
    assert heads.reward[0].in_features == heads.transition[0].in_features == repr_dim + 5
    seen = []
    heads.reward.register_forward_pre_hook(lambda module, args: seen.append(args[0].detach().clone()))
    batch = Batch(random_batch(size=3).obs, torch.tensor([3, 1, 4]), torch.tensor([[1.0], [-2.0], [0.5]]),
                  torch.ones(3, 1), random_batch(size=3, seed=1).next_obs)
    z = torch.randn(3, repr_dim)
    hand = torch.tensor([[0.0, 0, 0, 1, 0], [0, 1, 0, 0, 0], [0, 0, 0, 0, 1]])
    _, metrics = agent.dynamics.loss(z, batch.action, batch.reward, torch.randn(3, repr_dim), batch.next_obs)
    assert seen[0].shape == (3, repr_dim + 5)
    assert torch.equal(seen[0], torch.cat([z, hand], dim=1))
    with torch.no_grad():
        expected = (heads.reward(torch.cat([z, hand], dim=1)) - batch.reward).pow(2).mean().item()
    assert metrics["dynamics/reward"] == pytest.approx(expected, rel=1e-6)


# ---------------------------------------------------------------- the TD target and loss by hand
def test_double_q_target_on_the_momentum_encoder_by_hand():
    """y = r + discount Q'(f^m(s'), argmax_a Q(f^m(s'), a)) for a policy on f^m. f^o differs from f^m and
    Q' from Q, so reading f^o, or the plain DQN argmax, gives another number; the loss is Huber, not MSE."""
    _, _, agent = build(["agent.double_q=true", "agent.target_update_every=1000", "agent.policy_encoder=momentum"])
    perturb_(agent.momentum.adaptors, seed=1)
    perturb_(agent.encoder, seed=2)  # f^o != theta^m now
    perturb_(agent.q_target, scale=0.5, seed=4)
    batch = random_batch(reward_scale=10.0)
    with torch.no_grad():
        next_z = agent.momentum(batch.next_obs)
        a_star = agent.q(next_z).argmax(1, keepdim=True)
        target = batch.reward + batch.discount * agent.q_target(next_z).gather(1, a_star)
        plain = batch.reward + batch.discount * agent.q_target(next_z).max(1, keepdim=True).values
        next_z_online = agent.encoder.eval()(batch.next_obs)
        from_online = batch.reward + batch.discount * agent.q_target(next_z_online).gather(
            1, agent.q(next_z_online).argmax(1, keepdim=True))
        q = agent.q(agent.momentum(batch.obs)).gather(1, batch.action.view(-1, 1))
        huber, mse = F.huber_loss(q, target).item(), F.mse_loss(q, target).item()
    assert not torch.allclose(target, plain) and not torch.allclose(target, from_online)
    torch.testing.assert_close(agent._target_q(batch, agent.momentum), target)
    torch.testing.assert_close(agent._target_q(batch, agent.encoder), from_online)
    assert target[0, 0] == batch.reward[0, 0]  # the terminal row does not bootstrap
    metrics = agent.update(batch, step=0)
    assert metrics["critic/loss"] == pytest.approx(huber, rel=1e-5)
    assert abs(huber - mse) > 1.0


def test_target_q_head_is_copied_every_target_update_every_updates():
    _, _, agent = build(["agent.target_update_every=2"])
    agent.update(random_batch(), step=0)
    assert not torch.equal(agent.q.net[0].weight, agent.q_target.net[0].weight)
    agent.update(random_batch(seed=1), step=1)
    assert torch.equal(agent.q.net[0].weight, agent.q_target.net[0].weight)  # tau = 1: a hard copy


# ---------------------------------------------------------------- acting
@pytest.mark.parametrize("policy", ["momentum", "online"])
def test_greedy_acting_at_eps_zero_draws_no_random_numbers_and_reads_the_policy_encoder(policy):
    _, env, agent = build(["agent.eval_eps=0.0", "agent.eps_final=0.0", "agent.eps_steps=10",
                           f"agent.policy_encoder={policy}"])
    perturb_(agent.momentum.adaptors, scale=0.3)
    obs, _ = env.reset(seed=0)
    torch_state, np_state = torch.get_rng_state(), np.random.get_state()[1].copy()
    evals = {int(agent.act(obs, step=0, eval_mode=True)) for _ in range(10)}
    trains = {int(agent.act(obs, step=10, eval_mode=False)) for _ in range(10)}  # schedule at eps_final = 0
    assert torch.equal(torch.get_rng_state(), torch_state)
    assert np.array_equal(np.random.get_state()[1], np_state)
    with torch.no_grad():
        encoder = agent.momentum if policy == "momentum" else agent.encoder.eval()
        greedy = int(agent.q(encoder(torch.as_tensor(obs)[None])).argmax())
    assert evals == trains == {greedy}
    agent.act(obs, step=0, eval_mode=False)  # eps_init = 1 at step 0: a random action, so a draw
    assert not torch.equal(torch.get_rng_state(), torch_state)


def test_aic_dqn_refuses_box_actions_and_an_objective():
    from gymnasium import spaces

    cfg, _, agent = build()
    with pytest.raises(ConfigError, match="Discrete"):
        AICDQN(cfg.agent, agent.encoder, (6, 16, 16), spaces.Box(-1, 1, (2,)), torch.device("cpu"),
               agent.distillation, agent.dynamics)
    with pytest.raises(ConfigError, match="objective.name=none"):
        build(["objective.name=curl"])
    with pytest.raises(ConfigError, match="target_tau"):
        build(["agent.target_tau=0"])  # DQN's own validation of its keys


# ---------------------------------------------------------------- checkpoints
def test_checkpoint_round_trip_gives_identical_actions_and_continuation():
    _, env, agent = build(["agent.target_update_every=3", "agent.eval_eps=0.0"])
    agent.set_encoder_trainable(True)
    agent.representation_update(random_batch(), step=0)
    agent.update(random_batch(seed=1), step=0)
    buffer = io.BytesIO()
    torch.save(agent.state_dict(), buffer)
    buffer.seek(0)
    _, _, restored = build(["agent.target_update_every=3", "agent.eval_eps=0.0"], seed=1)
    restored.load_state_dict(torch.load(buffer, weights_only=True))
    restored.set_encoder_trainable(True)
    assert restored.updates == agent.updates == 2  # Alg. 1 line 9's TD step, then the policy stage's
    obs, _ = env.reset(seed=3)
    for _ in range(5):
        action = agent.act(obs, 10_000, eval_mode=True)
        assert int(action) == int(restored.act(obs, 10_000, eval_mode=True))
        obs, *_ = env.step(action)
    continued = []
    for a in (agent, restored):
        torch.manual_seed(7)
        continued.append([a.representation_update(random_batch(seed=2), step=1),
                          a.update(random_batch(seed=3), step=1), a.update(random_batch(seed=4), step=2)])
    assert continued[0] == continued[1]
    for key, value in agent.state_dict().items():
        if key.endswith("_opt"):
            continue
        other = restored.state_dict()[key]
        if isinstance(value, dict):
            assert all(torch.equal(value[k], other[k]) for k in value), key
        else:
            assert torch.equal(torch.as_tensor(value), torch.as_tensor(other)), key


# ---------------------------------------------------------------- the CLI end to end, stopped and resumed
def rows(run_dir: Path, kind: str) -> list[dict[str, str]]:
    with (run_dir / f"{kind}.csv").open() as f:
        return [{k: v for k, v in r.items() if k != "fps"} for r in csv.DictReader(f)]


def only_run(root: Path) -> Path:
    (config_file,) = root.rglob("config.yaml")
    return config_file.parent


@pytest.mark.parametrize("method, at", [("update", 30), ("representation_update", 15)])
def test_visrep_train_debug_preset_through_the_cli_with_a_mid_stage_stop_and_resume(tmp_path, monkeypatch,
                                                                                       method, at):
    """A straight run and a run stopped (SIGINT) inside its second policy / representation stage then
    ``visrep train --resume`` log the same rows and end with the same weights."""
    args = ["train", PRESET, "seed=3", "progress=false"]
    assert cli.main([*args, f"runs_dir={tmp_path / 'a'}"]) == 0
    straight = only_run(tmp_path / "a")
    calls, original = [], getattr(AICDQN, method)

    def stopping(self, batch, step):
        calls.append(step)
        if len(calls) == at:
            os.kill(os.getpid(), signal.SIGINT)  # the session's first-signal flag: stop at the next safe point
        return original(self, batch, step)

    monkeypatch.setattr(AICDQN, method, stopping)
    assert cli.main([*args, f"runs_dir={tmp_path / 'b'}"]) == 0
    half = only_run(tmp_path / "b")
    state = checkpoint.load(checkpoint.latest(half))
    assert state["counters"]["frame"] < config.load(PRESET).frames and state["counters"]["cycle"] == 1
    monkeypatch.setattr(AICDQN, method, original)
    assert cli.main(["train", "--resume", str(half)]) == 0
    for kind in ("train", "stages", "epochs", "eval"):
        assert rows(half, kind) == rows(straight, kind), kind
    assert {r["stage"] for r in rows(half, "stages")} == {"collect", "represent", "policy"}
    a = checkpoint.load(checkpoint.latest(straight))["agent"]
    b = checkpoint.load(checkpoint.latest(half))["agent"]
    for name in ("encoder", "momentum", "q", "q_target", "dynamics", "distillation"):
        assert all(torch.equal(a[name][k], b[name][k]) for k in a[name]), name
    # 3 policy stages of 20 TD steps, and Alg. 1 line 9's TD step in every representation step
    assert int(a["updates"]) == int(b["updates"]) == 60 + a["representation_steps"] > 60
