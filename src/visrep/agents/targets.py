"""Pure target math shared by the agents: soft updates, TD targets, GAE / TD(0) advantages."""

from __future__ import annotations

import torch
from torch import Tensor

from visrep.ops import soft_update_  # noqa: F401 - re-exported: the one EMA (tau = weight of the source)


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


def soft_td_target(reward: Tensor, discount: Tensor, target_q1: Tensor, target_q2: Tensor,
                   next_log_prob: Tensor, alpha: Tensor) -> Tensor:
    """SAC's soft TD target r + discount * (min(Q1', Q2') - alpha log pi(a'|s')) (AIC Eq. 5), all (B, 1);
    ``alpha`` is used as given (detach it)."""
    return td_target(reward, discount, torch.min(target_q1, target_q2) - alpha * next_log_prob)
