"""Actor / critic heads shared by the agents (MLPs on encoder features)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch
from torch import Tensor, nn

from visrep.encoders.base import orthogonal_init_
from visrep.ops import squash_log_std, squashed_gaussian_log_prob  # noqa: F401 - the log-prob is re-exported


@contextlib.contextmanager
def evaluating(*modules: nn.Module) -> Iterator[None]:
    """``modules`` in eval mode inside the block, each back in its own mode after it.

    Acting and target passes run this way (BatchNorm on its running statistics, which it then leaves
    alone, as the heavy-encoder papers do); updates run in train mode."""
    modes = [(module, module.training) for module in modules]
    for module, _ in modes:
        module.eval()
    try:
        yield
    finally:
        for module, training in modes:
            module.train(training)


def mlp(in_dim: int, hidden_dim: int, out_dim: int, hidden_depth: int) -> nn.Sequential:
    """``hidden_depth`` ReLU hidden layers then a linear output (3-layer MLP for depth 2)."""
    layers: list[nn.Module] = []
    dim = in_dim
    for _ in range(hidden_depth):
        layers += [nn.Linear(dim, hidden_dim), nn.ReLU(inplace=True)]
        dim = hidden_dim
    layers.append(nn.Linear(dim, out_dim))
    net = nn.Sequential(*layers)
    net.apply(orthogonal_init_)
    return net


class TwinQ(nn.Module):
    """Two independent Q(z, a) MLPs (clipped double Q-learning)."""

    def __init__(self, repr_dim: int, action_dim: int, hidden_dim: int, hidden_depth: int):
        super().__init__()
        self.q1 = mlp(repr_dim + action_dim, hidden_dim, 1, hidden_depth)
        self.q2 = mlp(repr_dim + action_dim, hidden_dim, 1, hidden_depth)

    def forward(self, z: Tensor, action: Tensor) -> tuple[Tensor, Tensor]:
        za = torch.cat([z, action], dim=-1)
        return self.q1(za), self.q2(za)


class SquashedGaussianActor(nn.Module):
    """tanh-squashed diagonal Gaussian policy; log std mapped into [log_std_min, log_std_max]."""

    def __init__(self, head: nn.Module, repr_dim: int, action_dim: int, hidden_dim: int,
                 hidden_depth: int, log_std_min: float, log_std_max: float):
        super().__init__()
        self.head = head  # the actor's own projection of (detached) trunk features, or Identity
        self.net = mlp(repr_dim, hidden_dim, 2 * action_dim, hidden_depth)
        self.log_std_min, self.log_std_max = log_std_min, log_std_max

    def forward(self, h: Tensor) -> tuple[Tensor, Tensor]:
        mu, log_std = self.net(self.head(h)).float().chunk(2, dim=-1)
        return mu, squash_log_std(log_std, self.log_std_min, self.log_std_max)

    def sample(self, h: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Returns (tanh(sample), log_prob (B,1), tanh(mean)) with the tanh change of variables."""
        mu, log_std = self(h)
        std = log_std.exp()
        noise = torch.randn_like(mu)
        pre_tanh = mu + noise * std
        action = torch.tanh(pre_tanh)
        log_prob = squashed_gaussian_log_prob(noise, log_std, pre_tanh)
        return action, log_prob, torch.tanh(mu)


def adam(params, lr: float, betas: tuple[float, float] = (0.9, 0.999), weight_decay: float = 0.0):
    """Adam with the fused kernel (CPU and CUDA): ~7x faster steps than the per-tensor loop on CPU."""
    params = list(params)
    try:
        return torch.optim.Adam(params, lr=lr, betas=betas, weight_decay=weight_decay, fused=True)
    except (RuntimeError, TypeError, ValueError):  # a device or dtype without a fused kernel
        return torch.optim.Adam(params, lr=lr, betas=betas, weight_decay=weight_decay)


def actor_alpha_losses(log_prob: Tensor, q1: Tensor, q2: Tensor, log_alpha: Tensor,
                       target_entropy: float) -> tuple[Tensor, Tensor]:
    """SAC's actor loss alpha log pi - min(Q1, Q2) (AIC Eq. 6, alpha detached) and the temperature
    loss alpha (-log pi - target entropy) (log pi detached), each a mean over the batch of (B, 1)."""
    alpha = log_alpha.exp()
    actor_loss = (alpha.detach() * log_prob - torch.min(q1, q2)).mean()
    alpha_loss = (alpha * (-log_prob.detach() - target_entropy)).mean()
    return actor_loss, alpha_loss
