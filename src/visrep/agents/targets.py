"""Pure target math shared by the agents: soft updates, TD targets, GAE / TD(0) advantages."""

from __future__ import annotations

import torch
from torch import Tensor, nn


@torch.no_grad()
def soft_update_(target: nn.Module, source: nn.Module, tau: float) -> None:
    """target <- (1 - tau) * target + tau * source, parameters only (buffers are copied).

    One multi-tensor lerp over all parameters (the kernel the optimizers use), not one op per tensor."""
    pairs = list(zip(target.parameters(), source.parameters(), strict=True))
    if pairs:
        torch._foreach_lerp_([t for t, _ in pairs], [s for _, s in pairs], tau)
    for t, s in zip(target.buffers(), source.buffers(), strict=True):
        t.copy_(s)


def td_target(reward: Tensor, discount: Tensor, next_value: Tensor) -> Tensor:
    """r + discount * V(s'), with ``discount`` already gamma**n * (1 - terminated)."""
    return reward + discount * next_value


def gae(rewards: Tensor, values: Tensor, next_values: Tensor, terminated: Tensor, ends: Tensor,
        gamma: float, lam: float) -> tuple[Tensor, Tensor]:
    """Generalised advantage estimation over a (T,) or (T, N) rollout.

    rewards, values, next_values: value of s_t and of s_{t+1} (the true next state, even at an end).
    terminated: 1 where s_{t+1} is terminal (no bootstrap). ends: 1 where the episode ended at t
    (terminated or truncated): the recursion is cut there, bootstrapping from next_values unless terminal.
    lam=0 gives the one-step TD(0) advantage. Returns (advantages, returns = advantages + values).
    """
    not_term = 1.0 - terminated.float()
    not_end = 1.0 - ends.float()
    deltas = rewards + gamma * not_term * next_values - values
    advantages = torch.zeros_like(deltas)
    running = torch.zeros_like(deltas[0])
    for t in range(deltas.shape[0] - 1, -1, -1):
        running = deltas[t] + gamma * lam * not_end[t] * running
        advantages[t] = running
    return advantages, advantages + values
