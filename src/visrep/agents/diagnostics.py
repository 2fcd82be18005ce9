"""Update diagnostics (issue 12): cheap per-update facts about what a critic regressed, the DR3 feature probe,
gradient norms. Read by SAC, DQN and the loops' divergence guard; docs/methods/divergence.md."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from visrep.types import Batch
from visrep.utils import autocast


def grad_norm(params) -> float:
    """The global L2 norm of these parameters' gradients (those without one skipped)."""
    grads = [p.grad.detach().float() for p in params if p.grad is not None]
    return float(torch.linalg.vector_norm(torch.stack([g.norm() for g in grads]))) if grads else 0.0


@torch.no_grad()
def feature_probe(q_net: nn.Sequential, z: Tensor, action: Tensor, next_z: Tensor, next_action: Tensor,
                  device: torch.device | str = "cpu", precision: str = "fp32") -> dict[str, float]:
    """How alike the critic sees consecutive states (issue 12; DR3, Kumar et al. 2021): with phi the
    last hidden layer of ``q_net`` (an MLP ending in a Linear), the mean over the batch of
    ``phi(s, a) . phi(s', a')`` (``feature_dot``, DR3's co-adaptation measure) and of its cosine
    (``feature_cos``), and the mean cosine of the encoder features ``z(s), z(s')`` (``z_cos_next``). A
    TD update on Q(s, a) moves Q(s', a') by about the step times ``phi . phi'``: as consecutive states'
    features align, the bootstrap chases its own update and over-estimation feeds back."""
    with autocast(device, precision):
        phi = q_net[:-1](torch.cat([z, action], dim=-1)).float()
        phi_next = q_net[:-1](torch.cat([next_z, next_action], dim=-1)).float()
    cos = torch.nn.functional.cosine_similarity
    return {"diagnostics/feature_dot": (phi * phi_next).sum(-1).mean().item(),
            "diagnostics/feature_cos": cos(phi, phi_next, dim=-1).mean().item(),
            "diagnostics/z_cos_next": cos(z.float(), next_z.float(), dim=-1).mean().item()}


def batch_diagnostics(batch: Batch, target_q: Tensor, z_norm: Tensor) -> dict[str, float]:
    """Cheap per-update facts about what the critic regressed (issue 12): the batch's largest |r| and its
    smallest / mean discount, the largest target, and the mean L2 norm of the encoder features z."""
    return {"diagnostics/reward_abs_max": batch.reward.abs().max().item(),
            "diagnostics/discount_min": batch.discount.min().item(),
            "diagnostics/discount_mean": batch.discount.mean().item(),
            "diagnostics/target_q_max": target_q.max().item(),
            "diagnostics/z_norm": z_norm.mean().item()}
