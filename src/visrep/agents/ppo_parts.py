"""PPO's pure math (Beta log-prob / entropy, the clipped surrogate) and its actor / critic heads.

Split from ``agents/ppo.py`` (the agent and its update); tested against hand values and
``torch.distributions`` in tests/test_ppo.py.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn


# ---------------------------------------------------------------- pure math
def beta_log_prob(alpha: Tensor, beta: Tensor, x: Tensor) -> Tensor:
    """log Beta(x; alpha, beta) summed over the last (action) axis: (B, A) -> (B,)."""
    log_norm = torch.lgamma(alpha) + torch.lgamma(beta) - torch.lgamma(alpha + beta)
    return ((alpha - 1) * torch.log(x) + (beta - 1) * torch.log1p(-x) - log_norm).sum(-1)


def beta_entropy(alpha: Tensor, beta: Tensor) -> Tensor:
    """Differential entropy of independent Betas summed over actions: (B, A) -> (B,)."""
    log_norm = torch.lgamma(alpha) + torch.lgamma(beta) - torch.lgamma(alpha + beta)
    return (
        log_norm
        - (alpha - 1) * torch.digamma(alpha)
        - (beta - 1) * torch.digamma(beta)
        + (alpha + beta - 2) * torch.digamma(alpha + beta)
    ).sum(-1)


def clipped_surrogate(
    log_prob: Tensor, old_log_prob: Tensor, advantage: Tensor, clip: float
) -> tuple[Tensor, Tensor, Tensor]:
    """PPO's clipped policy loss, Schulman et al. 2017 Eq. 7, negated for minimisation.

    log_prob, old_log_prob, advantage: (B,). Returns (loss scalar, clip fraction, approx KL).
    """
    ratio = torch.exp(log_prob - old_log_prob)
    unclipped = ratio * advantage
    clipped = torch.clamp(ratio, 1.0 - clip, 1.0 + clip) * advantage
    loss = -torch.min(unclipped, clipped).mean()
    with torch.no_grad():
        clip_frac = ((ratio - 1.0).abs() > clip).float().mean()
        approx_kl = ((ratio - 1.0) - (log_prob - old_log_prob)).mean()  # Schulman's k3 estimator
    return loss, clip_frac, approx_kl


# ---------------------------------------------------------------- networks
def _hidden(in_dim: int, hidden_dim: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(in_dim, hidden_dim), nn.ReLU())


class BetaActor(nn.Module):
    """z (B, D) -> Beta concentrations (B, A) each > 1 (softplus + 1: unimodal, as the public
    baseline)."""

    def __init__(self, repr_dim: int, action_dim: int, hidden_dim: int):
        super().__init__()
        self.body = _hidden(repr_dim, hidden_dim)
        self.alpha_head = nn.Linear(hidden_dim, action_dim)
        self.beta_head = nn.Linear(hidden_dim, action_dim)

    def forward(self, z: Tensor) -> tuple[Tensor, Tensor]:
        h = self.body(z)
        return F.softplus(self.alpha_head(h)).float() + 1.0, F.softplus(
            self.beta_head(h)
        ).float() + 1.0


class CategoricalActor(nn.Module):
    """z (B, D) -> logits (B, n) of a categorical policy."""

    def __init__(self, repr_dim: int, n_actions: int, hidden_dim: int):
        super().__init__()
        self.net = nn.Sequential(_hidden(repr_dim, hidden_dim), nn.Linear(hidden_dim, n_actions))

    def forward(self, z: Tensor) -> Tensor:
        return self.net(z).float()


class Critic(nn.Module):
    """z (B, D) -> V(z) (B,)."""

    def __init__(self, repr_dim: int, hidden_dim: int):
        super().__init__()
        self.net = nn.Sequential(_hidden(repr_dim, hidden_dim), nn.Linear(hidden_dim, 1))

    def forward(self, z: Tensor) -> Tensor:
        return self.net(z).float().squeeze(-1)
