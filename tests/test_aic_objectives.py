"""AIC's representation objectives (topology distillation, dynamics heads), DeepMDP, DBC and the
oscillation indicator: hand-computed values, gradient flow, and a real SAC update with each."""

from __future__ import annotations

import math

import pytest
import torch
from tests.joint_helpers import (
    OBS_SHAPE,
    clone_params,
    same_params,
    tiny_agent,
    tiny_batch,
    tiny_encoder,
    update_checking_actor,
)

from visrep import registry
from visrep.encoders.identity import make_identity
from visrep.errors import ConfigError
from visrep.objectives.aic_functional import bisim_loss, deepmdp_terms, dynamics_terms
from visrep.objectives.deepmdp import DeepMDPConfig, make_deepmdp
from visrep.objectives.dynamics import DynamicsHeads
from visrep.objectives.topology import TopologyDistillation
from visrep.oscillation import OscillationMeter, last_conv_weight, oscillation_hook


def hand_topology(teacher, student, eps):
    """Eq. 9-11 with plain Python loops over the N^2 pairs."""
    n = len(teacher)

    def adjacency(points):
        a = [[sum((p - q) ** 2 for p, q in zip(points[i], points[j])) for j in range(n)] for i in range(n)]
        mean = sum(map(sum, a)) / n**2
        return [[x / mean for x in row] for row in a]

    u, v = adjacency(teacher), adjacency(student)
    return sum(max((u[i][j] - v[i][j]) ** 2 - eps, 0.0) for i in range(n) for j in range(n)) / n**2


def test_topology_distillation_against_a_hand_computation():
    teacher = [[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]]
    online = [[0.0, 0.0], [0.5, 1.0], [1.0, 0.0]]
    mapped = [[2 * x, y] for x, y in online]  # W^T s with W = diag(2, 1)
    distill = TopologyDistillation(dim=2, eps=0.05)
    with torch.no_grad():
        distill.map.weight.copy_(torch.diag(torch.tensor([2.0, 1.0])))
    loss, metrics = distill.loss(torch.tensor(online), torch.tensor(teacher))
    expected = hand_topology(teacher, mapped, 0.05)
    assert loss.item() == pytest.approx(expected, rel=1e-6)
    assert metrics["topology/loss"] == pytest.approx(expected, rel=1e-6)
    # the hinge: some pairs are inside eps, so a smaller eps gives a strictly larger loss, eps=0 the plain mean
    assert 0 < expected < hand_topology(teacher, mapped, 0.0)
    plain = TopologyDistillation(dim=2, eps=0.0)
    plain.load_state_dict(distill.state_dict())
    assert plain.loss(torch.tensor(online), torch.tensor(teacher))[0].item() == pytest.approx(
        hand_topology(teacher, mapped, 0.0), rel=1e-6)
    # mean normalisation: scaling either space changes nothing
    scaled = distill.loss(7.0 * torch.tensor(online), 0.1 * torch.tensor(teacher))[0]
    assert scaled.item() == pytest.approx(expected, rel=1e-5)


def test_topology_gradient_reaches_w_and_the_online_encoder_but_not_the_teacher():
    torch.manual_seed(0)
    online, teacher = tiny_encoder(), tiny_encoder()
    distill = TopologyDistillation(dim=online.repr_dim, eps=1e-3)
    obs = tiny_batch().obs
    loss, _ = distill.loss(online(obs), teacher(obs))  # the teacher's output carries grad: loss detaches it
    loss.backward()
    assert distill.map.weight.grad is not None and distill.map.weight.grad.abs().sum() > 0
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in online.parameters() if p.dim() > 1)
    assert all(p.grad is None for p in teacher.parameters())


def test_dynamics_terms_by_hand():
    reward_pred, reward = torch.tensor([[1.0], [2.0]]), torch.tensor([[0.0], [0.5]])
    next_pred, next_z = torch.tensor([[1.0, 2.0], [0.0, 0.0]]), torch.tensor([[0.0, 0.0], [1.0, 1.0]])
    decoded = torch.zeros(1, 2, 1, 2)
    target = torch.tensor([[[[1.0, 2.0]], [[3.0, 0.0]]]])  # C=2, H=1, W=2
    l_reward, l_state, l_dec = dynamics_terms(reward_pred, reward, next_pred, next_z, decoded, target)
    assert l_reward.item() == pytest.approx((1.0 + 1.5**2) / 2)  # mean (R - r)^2
    assert l_state.item() == pytest.approx((1 + 4 + 1 + 1) / 2)  # ||P - s'||^2 summed over D
    assert l_dec.item() == pytest.approx(((1 + 9) + (4 + 0)) / 2)  # per pixel: sum over C; mean over H W


def test_dynamics_heads_loss_is_eq_12_13_and_its_target_is_a_constant():
    torch.manual_seed(0)
    heads = DynamicsHeads(repr_dim=8, action_dim=2, obs_shape=OBS_SHAPE, hidden_dim=16, decoder_channels=4)
    batch = tiny_batch()
    z = torch.randn(8, 8, requires_grad=True)
    next_z = torch.randn(8, 8, requires_grad=True)
    loss, metrics = heads.loss(z, batch.action, batch.reward, next_z, batch.next_obs)
    sa = torch.cat([z, batch.action], dim=1)
    pred = heads.transition(sa)
    decoded = heads.decoder(pred)
    assert decoded.shape == batch.next_obs.shape  # the stacked o_{t+1} (Eq. 13), cropped to 16 x 16
    l_r, l_s, l_d = dynamics_terms(heads.reward(sa), batch.reward, pred, next_z.detach(), decoded,
                                   batch.next_obs.float() / 255 - 0.5)
    assert loss.item() == pytest.approx((l_r + l_s + l_d).item(), rel=1e-6)
    assert metrics["dynamics/state"] == pytest.approx(l_s.item(), rel=1e-6)
    without, _ = heads.loss(z, batch.action, batch.reward, next_z, batch.next_obs, transition=False)
    assert without.item() == pytest.approx((l_r + l_d).item(), rel=1e-6)
    loss.backward()
    assert next_z.grad is None  # s_{t+1} is the target, not trained by this loss
    assert z.grad.abs().sum() > 0
    # the decoder reads P's prediction: with R = 0 (zeroed last layer, r = 0) and no L_state, only
    # L_dec is left, and its gradient reaches P and z
    heads.zero_grad()
    z.grad = None
    torch.nn.init.zeros_(heads.reward[-1].weight)
    torch.nn.init.zeros_(heads.reward[-1].bias)
    dec_only, parts = heads.loss(z, batch.action, torch.zeros(8, 1), next_z, batch.next_obs, transition=False)
    assert parts["dynamics/reward"] == 0.0 and dec_only.item() == pytest.approx(parts["dynamics/dec"])
    dec_only.backward()
    assert heads.transition[0].weight.grad.abs().sum() > 0 and z.grad.abs().sum() > 0


def test_deepmdp_terms_by_hand():
    reward, transition = deepmdp_terms(
        torch.tensor([[1.0], [0.0]]), torch.tensor([[0.0], [2.0]]),
        torch.tensor([[1.0, 2.0]]), torch.tensor([[0.0, 0.0]]),
    )
    assert reward.item() == pytest.approx((1 + 4) / 2)
    assert transition.item() == pytest.approx(0.5 * (1 + 4) / 2)  # 0.5 * mean over B and D


def test_dbc_bisim_loss_by_hand_in_both_forms():
    z = torch.tensor([[0.0, 0.0], [0.5, 3.0]])
    reward = torch.tensor([[0.0], [2.0]])
    next_mu = torch.tensor([[0.0, 0.0], [1.0, 0.0]])
    perm = torch.tensor([1, 0])
    # code form, smooth-L1 (beta 1) per dimension: d_z = (0.125, 2.5), d_r = 1.5, d_P = (0.5, 0)
    code = bisim_loss(z, reward, next_mu, perm, discount=0.5, form="code")
    assert code.item() == pytest.approx(((0.125 - 1.75) ** 2 + (2.5 - 1.5) ** 2) / 2)
    # paper form: ||dz||_1 = 3.5, |dr| = 2, ||dmu||_2 = 1 -> (3.5 - 2 - 0.5)^2
    paper = bisim_loss(z, reward, next_mu, perm, discount=0.5, form="paper")
    assert paper.item() == pytest.approx(1.0)


def test_deepmdp_next_state_target_is_the_encoder_without_grad_in_eval_mode():
    torch.manual_seed(0)
    encoder, batch = tiny_encoder(), tiny_batch()
    objective = make_deepmdp(DeepMDPConfig(hidden_dim=16), encoder, OBS_SHAPE, (2,))
    encoder.train()
    loss, _ = objective.loss(encoder, batch)
    assert encoder.training  # the target pass's eval mode is undone
    loss.backward()
    grads = [p.grad.clone() for p in encoder.parameters()]
    encoder.zero_grad()
    z, next_z = encoder(batch.obs), encoder(batch.next_obs).detach()
    sa = torch.cat([z, batch.action], dim=1)
    reward, transition = deepmdp_terms(objective.reward(sa), batch.reward, objective.transition(sa), next_z)
    (reward + transition).backward()
    assert (reward + transition).item() == pytest.approx(loss.item(), rel=1e-6)
    assert all(torch.allclose(g, p.grad, atol=1e-7) for g, p in zip(grads, encoder.parameters()))


@pytest.mark.parametrize("name", ["sac_aux", "deepmdp", "dbc"])
def test_objective_in_a_real_sac_update(name):
    cfg = registry.config_class("objective", name)(hidden_dim=16)  # through the registry row
    agent = tiny_agent(lambda encoder: registry.factory("objective", name)(cfg, encoder, OBS_SHAPE, (2,)))
    heads = clone_params(agent.objective)
    metrics = update_checking_actor(agent, tiny_batch())
    assert metrics["encoder_had_grad"] == 1.0
    own = [k for k in metrics if k.startswith(name.replace("sac_aux", "dynamics") + "/")]
    assert own and all(math.isfinite(metrics[k]) for k in own), metrics
    assert not same_params(agent.objective, heads)  # its optimizer stepped its heads


def test_oscillation_is_one_for_constant_and_grows_for_alternating_gradients():
    meter = OscillationMeter(window=4)
    g = torch.tensor([3.0, -4.0])
    for _ in range(3):
        meter.update(g)
    assert meter.value() is None  # no completed window yet
    meter.update(g)
    assert meter.value() == pytest.approx(1.0)

    def alternating(amplitude):
        m = OscillationMeter(window=4)
        for t in range(4):
            m.update(torch.tensor([1.0, amplitude * (-1) ** t]))
        return m.value()

    assert 1.0 < alternating(0.5) < alternating(2.0) < alternating(8.0)
    assert alternating(2.0) == pytest.approx(math.sqrt(5.0))  # 4 sqrt(5) / ||(4, 0)||
    # non-overlapping windows: a constant block after an alternating one reads 1 again
    meter = OscillationMeter(window=2)
    for grad in ([1.0, 5.0], [1.0, -5.0], [2.0, 1.0], [2.0, 1.0]):
        meter.update(torch.tensor(grad))
    assert meter.value() == pytest.approx(1.0)


def test_oscillation_hook_reads_the_last_conv_weight_gradient():
    torch.manual_seed(0)
    encoder, batch = tiny_encoder(), tiny_batch()
    weight = last_conv_weight(encoder)
    assert weight is encoder.trunk.convs[2].weight  # the second (last) of the two convs
    hook = oscillation_hook(encoder, window=2)
    assert hook() == {}  # no gradient yet
    encoder(batch.obs).sum().backward()
    assert hook() == {}
    encoder(batch.obs).sum().backward()  # accumulates: the second reading is twice the first
    assert hook()["diagnostics/oscillation"] == pytest.approx(1.0, rel=1e-5)
    with pytest.raises(ConfigError, match="no Conv2d"):
        last_conv_weight(make_identity(None, (4,)))
    with pytest.raises(ConfigError, match="window"):
        OscillationMeter(0)


def test_sac_reports_the_oscillation_indicator_when_asked():
    from joint_helpers import tiny_agent, tiny_batch
    from visrep.train.instruments import Oscillation
    agent = tiny_agent(oscillation_window=2)
    Oscillation(2).attach(agent)  # as a run's instruments attach it (train/instruments.py)
    first = agent.update(tiny_batch(seed=0), step=1)
    second = agent.update(tiny_batch(seed=1), step=2)
    assert "diagnostics/oscillation" not in first  # the first block of T = 2 updates is not complete yet
    assert second["diagnostics/oscillation"] >= 1.0 - 1e-6  # sum of norms >= norm of the sum
    assert "diagnostics/oscillation" not in tiny_agent().update(tiny_batch(), step=1)  # off by default


def test_sac_with_an_objective_keeps_the_dr3_feature_probe_of_its_critic_step():
    # the joint critic + objective step used to replace the critic step's metrics, dropping the probe
    agent = tiny_agent(lambda encoder: make_deepmdp(DeepMDPConfig(), encoder, OBS_SHAPE, (2,)), diagnostics=True)
    metrics = agent.update(tiny_batch(), step=1)
    assert {"diagnostics/feature_dot", "diagnostics/feature_cos", "critic/total_loss"} <= set(metrics)
    assert math.isfinite(metrics["diagnostics/feature_dot"])
