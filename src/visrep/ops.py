"""Module helpers shared by agents and objectives (objectives may not import agents).

``soft_update_`` is the one exponential moving average of the code base: target networks of SAC /
DrQ-v2 and momentum encoders of CURL (and, later, BYOL) move by it.
"""

from __future__ import annotations

import torch
from torch import nn


@torch.no_grad()
def soft_update_(target: nn.Module, source: nn.Module, tau: float) -> None:
    """target <- (1 - tau) * target + tau * source for parameters; buffers are copied.

    ``tau`` is the weight of the *source* (SAC's critic_tau 0.01, CURL's encoder tau 0.05); a MoCo /
    BYOL momentum m is tau = 1 - m. One multi-tensor lerp over all parameters (the kernel the
    optimizers use), not one op per tensor. target, source: modules of the same architecture.
    """
    pairs = list(zip(target.parameters(), source.parameters(), strict=True))
    if pairs:
        torch._foreach_lerp_([t for t, _ in pairs], [s for _, s in pairs], tau)
    for t, s in zip(target.buffers(), source.buffers(), strict=True):
        t.copy_(s)
