"""Module helpers shared by agents and objectives (objectives may not import agents).

``squashed_gaussian_log_prob`` is the one tanh-Gaussian log-density (SAC, AIC, the fast state update).
``soft_update_`` is the one exponential moving average of the code base: target networks of SAC /
DrQ-v2 and momentum encoders of CURL (and, later, BYOL) move by it.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn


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


def squashed_gaussian_log_prob(noise: Tensor, log_std: Tensor, pre_tanh: Tensor) -> Tensor:
    """log N(u; mu, std) - sum log(1 - tanh(u)^2), summed over action dims -> (B, 1).

    ``noise`` is (u - mu) / std. The tanh correction uses the stable form
    log(1 - tanh(u)^2) = 2 * (log 2 - u - softplus(-2u)).
    """
    gaussian = (-0.5 * noise.pow(2) - log_std - 0.5 * math.log(2 * math.pi)).sum(-1, keepdim=True)
    correction = (2 * (math.log(2) - pre_tanh - nn.functional.softplus(-2 * pre_tanh))).sum(-1, keepdim=True)
    return gaussian - correction


def squash_log_std(raw: Tensor, log_std_min: float, log_std_max: float) -> Tensor:
    """A policy head's raw log std mapped into [log_std_min, log_std_max] through tanh (SAC-AE's form)."""
    return log_std_min + 0.5 * (log_std_max - log_std_min) * (torch.tanh(raw) + 1)
