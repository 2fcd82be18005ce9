"""PPO's pure math (Beta log-prob / entropy, the clipped surrogate) and its actor / critic heads.

Split from ``agents/ppo.py`` (the agent and its update); tested against hand values and
``torch.distributions`` in tests/test_ppo.py.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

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


def ppo_loss(
    log_prob: Tensor,
    old_log_prob: Tensor,
    advantage: Tensor,
    value: Tensor,
    target: Tensor,
    entropy: Tensor,
    clip: float,
    value_coef: float,
    entropy_coef: float,
    value_loss: str = "smooth_l1",
) -> tuple[Tensor, dict[str, Tensor]]:
    """PPO's combined loss, Schulman et al. 2017 Eq. 9 (signs for minimisation):
    clipped surrogate + value_coef * value loss - entropy_coef * mean entropy.

    All inputs (B,). ``value_loss``: "smooth_l1" (Huber, delta 1, the public baseline) or "mse".
    Returns (loss scalar, terms: policy_loss, value_loss, entropy, clip_fraction, approx_kl).
    """
    policy_loss, clip_frac, approx_kl = clipped_surrogate(log_prob, old_log_prob, advantage, clip)
    regression = F.smooth_l1_loss if value_loss == "smooth_l1" else F.mse_loss
    v_loss = regression(value, target)
    mean_entropy = entropy.mean()
    loss = policy_loss + value_coef * v_loss - entropy_coef * mean_entropy
    terms = {"policy_loss": policy_loss, "value_loss": v_loss, "entropy": mean_entropy,
             "clip_fraction": clip_frac, "approx_kl": approx_kl}
    return loss, terms


def normalized_advantage(advantage: Tensor, eps: float = 1e-8) -> Tensor:
    """(A - mean A) / (std A + eps) over the whole rollout (T,), unbiased std as the public baselines."""
    return (advantage - advantage.mean()) / (advantage.std() + eps)


@contextmanager
def evaluation_mode(module: nn.Module) -> Iterator[None]:
    """Run ``module`` in eval mode inside the block, then restore its own mode.

    Acting and target passes see one observation or no gradient: a BatchNorm encoder must use its
    running statistics there, not update them from a batch of one (the heavy-encoder papers' rule)."""
    was_training = module.training
    module.eval()
    try:
        yield
    finally:
        module.train(was_training)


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
