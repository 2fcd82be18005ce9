import pytest
import torch
from torch import nn

from visrep.agents.targets import gae, soft_update_, td_target


def test_soft_update_moves_by_tau_exactly():
    source, target = nn.Linear(3, 2), nn.Linear(3, 2)
    before = [p.detach().clone() for p in target.parameters()]
    soft_update_(target, source, 0.1)
    for b, t, s in zip(before, target.parameters(), source.parameters()):
        torch.testing.assert_close(t, 0.9 * b + 0.1 * s.detach())


def test_soft_update_is_the_one_ema_tau_weighs_the_source_and_buffers_are_copied():
    from visrep import ops

    assert soft_update_ is ops.soft_update_  # agents and objectives (CURL's key encoder) share it
    source, target = nn.BatchNorm1d(2), nn.BatchNorm1d(2)
    with torch.no_grad():
        source.weight.fill_(3.0)
        target.weight.fill_(1.0)
        source.running_mean.fill_(5.0)
    ops.soft_update_(target, source, 0.25)
    torch.testing.assert_close(target.weight, torch.full((2,), 0.75 * 1.0 + 0.25 * 3.0))
    assert target.running_mean.eq(5.0).all()  # buffers are copied, not averaged


def test_td_target():
    out = td_target(torch.tensor([[1.0]]), torch.tensor([[0.81]]), torch.tensor([[10.0]]))
    assert out.item() == pytest.approx(9.1)


def test_gae_by_hand():
    rewards = torch.tensor([1.0, 0.0, 2.0])
    values = torch.tensor([0.5, 1.0, 1.5])
    next_values = torch.tensor([1.0, 1.5, 3.0])
    terminated = torch.tensor([0.0, 0.0, 1.0])
    ends = torch.tensor([0.0, 0.0, 1.0])
    gamma, lam = 0.9, 0.8
    d2 = 2.0 - 1.5  # terminal: no bootstrap
    d1 = 0.0 + 0.9 * 1.5 - 1.0
    d0 = 1.0 + 0.9 * 1.0 - 0.5
    a2 = d2
    a1 = d1 + gamma * lam * a2
    a0 = d0 + gamma * lam * a1
    adv, ret = gae(rewards, values, next_values, terminated, ends, gamma, lam)
    torch.testing.assert_close(adv, torch.tensor([a0, a1, a2]))
    torch.testing.assert_close(ret, adv + values)


def test_gae_cuts_at_truncation_but_bootstraps():
    rewards = torch.tensor([1.0, 1.0])
    values = torch.tensor([0.0, 0.0])
    next_values = torch.tensor([5.0, 7.0])
    terminated = torch.tensor([0.0, 0.0])
    ends = torch.tensor([1.0, 0.0])  # truncated after step 0
    adv, _ = gae(rewards, values, next_values, terminated, ends, 0.5, 1.0)
    torch.testing.assert_close(adv, torch.tensor([1.0 + 0.5 * 5.0, 1.0 + 0.5 * 7.0]))


def test_td0_is_gae_lambda_zero():
    rewards, values, nv = torch.rand(5), torch.rand(5), torch.rand(5)
    zeros = torch.zeros(5)
    adv, _ = gae(rewards, values, nv, zeros, zeros, 0.99, 0.0)
    torch.testing.assert_close(adv, rewards + 0.99 * nv - values)
