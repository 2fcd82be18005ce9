"""Shared vocabulary of visrep: the batch every agent and objective consumes."""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch
from torch import Tensor


@dataclass
class Batch:
    """A batch of (possibly n-step) transitions.

    obs, next_obs: uint8 (B, C*stack, H, W) for pixels or float32 (B, D) for states.
    action: float32 (B, A) (or int64 (B,) for discrete actions).
    reward: float32 (B, 1), the n-step discounted sum of rewards.
    discount: float32 (B, 1), gamma**n times 0 if the episode terminated inside the n steps.
    one_step: the same transitions' one-step view (same obs and action; r_t, gamma or 0, o_{t+1}), set by
    the replay when its n > 1 and read through ``transition()``; None when the batch is one-step already.
    """

    obs: Tensor
    action: Tensor
    reward: Tensor
    discount: Tensor
    next_obs: Tensor
    one_step: Batch | None = None

    def to(self, device: torch.device | str, non_blocking: bool = False) -> Batch:
        moved = {f.name: getattr(self, f.name).to(device, non_blocking=non_blocking)
                 for f in fields(self) if f.name != "one_step"}
        one_step = None
        if self.one_step is not None:  # obs and action are shared, not moved twice
            one_step = Batch(obs=moved["obs"], action=moved["action"],
                             reward=self.one_step.reward.to(device, non_blocking=non_blocking),
                             discount=self.one_step.discount.to(device, non_blocking=non_blocking),
                             next_obs=self.one_step.next_obs.to(device, non_blocking=non_blocking))
        return Batch(**moved, one_step=one_step)

    def transition(self) -> Batch:
        """The one-step view (o_t, a_t, r_t, o_{t+1}) that dynamics heads regress (AIC Eq. 12-13, DeepMDP,
        DBC): a reward or next-state head conditioned on a_t alone must not read an n-step return or
        o_{t+n}, whatever n the TD step uses."""
        return self if self.one_step is None else self.one_step

    def __len__(self) -> int:
        return int(self.obs.shape[0])
