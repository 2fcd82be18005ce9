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
    """

    obs: Tensor
    action: Tensor
    reward: Tensor
    discount: Tensor
    next_obs: Tensor

    def to(self, device: torch.device | str, non_blocking: bool = False) -> Batch:
        return Batch(
            **{f.name: getattr(self, f.name).to(device, non_blocking=non_blocking) for f in fields(self)}
        )

    def __len__(self) -> int:
        return int(self.obs.shape[0])
