"""Pure math of AIC's representation losses and of the DeepMDP / DBC baselines (docs/methods/aic_objectives.md).

AIC study Eq. 7-14; DeepMDP (Gelada et al. 2019) and DBC (Zhang et al. 2021) in the form of the DBC
code (facebookresearch/deep_bisim4control, agent/deepmdp_agent.py, agent/bisim_agent.py). No modules,
no state: every function maps tensors to tensors and documents its shapes.
"""

from __future__ import annotations

from typing import Literal

import torch
import torch.nn.functional as F
from torch import Tensor


def squared_distances(x: Tensor) -> Tensor:
    """Adjacency of squared L2 distances (Eq. 9's A before normalisation): A[i, j] = ||x_i - x_j||^2.

    x: (N, D). Returns (N, N), computed from differences (exact zeros on the diagonal, never the
    negative values the ||a||^2 + ||b||^2 - 2ab expansion can round to).
    """
    return (x.unsqueeze(1) - x.unsqueeze(0)).pow(2).sum(dim=-1)


def mean_normalised(adjacency: Tensor, tiny: float = 1e-12) -> Tensor:
    """Eq. 9: A / ((1 / N^2) sum_{m,n} A[m, n]) — the scale of the latent space divided out.

    adjacency: (N, N). ``tiny`` only guards a batch of identical states (mean 0), where the result is 0.
    """
    return adjacency / adjacency.mean().clamp_min(tiny)


def topology_loss(z_teacher: Tensor, z_student_mapped: Tensor, eps: float) -> tuple[Tensor, Tensor, Tensor]:
    """Topology distillation L_trans (AIC Eq. 9-11).

    z_teacher: (N, D) states s^m of the momentum adaptor encoder (the caller detaches them);
    z_student_mapped: (N, D') the online states after the linear map, W^T s^o (Eq. 10).
    Returns (loss, A^m, A^o): loss = (1 / N^2) sum_{i,j} max((A^m_ij - A^o_ij)^2 - eps, 0) over all N^2
    pairs (the zero diagonal included, as Eq. 11 sums over [1, N]^2), both adjacencies mean-normalised.
    """
    assert z_teacher.shape[0] == z_student_mapped.shape[0], (z_teacher.shape, z_student_mapped.shape)
    teacher = mean_normalised(squared_distances(z_teacher))
    student = mean_normalised(squared_distances(z_student_mapped))
    loss = torch.clamp((teacher - student).pow(2) - eps, min=0.0).mean()
    return loss, teacher, student


def pixel_target(obs: Tensor) -> Tensor:
    """(B, C, H, W) pixels in [0, 255] (uint8 or float) -> float32 in [-0.5, 0.5], the decoder's target."""
    return obs.float() / 255.0 - 0.5


def dynamics_terms(
    reward_pred: Tensor, reward: Tensor, next_pred: Tensor, next_z: Tensor, decoded: Tensor, target: Tensor
) -> tuple[Tensor, Tensor, Tensor]:
    """AIC Eq. 12-13: L_reward, L_state, L_dec, each a mean over the batch.

    reward_pred, reward: (B, 1); next_pred = P(s_t, a_t), next_z = s_{t+1}: (B, D) (the caller detaches
    next_z); decoded = G(P(s_t, a_t)), target = o_{t+1}: (B, C, H, W) float.
    L_reward = (R - r)^2; L_state = ||P - s'||^2 (summed over D); L_dec = (1 / HW) sum_{h,w}
    ||G^[h,w] - o^[h,w]||^2, a pixel's error summed over its C channels (o^[h,w] is a C-vector).
    """
    assert decoded.shape == target.shape, (tuple(decoded.shape), tuple(target.shape))
    assert reward_pred.shape == reward.shape, (tuple(reward_pred.shape), tuple(reward.shape))
    l_reward = (reward_pred - reward).pow(2).mean()
    l_state = (next_pred - next_z).pow(2).sum(dim=1).mean()
    l_dec = (decoded - target).pow(2).sum(dim=1).mean()  # sum over C, mean over H, W and the batch
    return l_reward, l_state, l_dec


def deepmdp_terms(reward_pred: Tensor, reward: Tensor, next_pred: Tensor, next_z: Tensor) -> tuple[Tensor, Tensor]:
    """DeepMDP's reward and latent transition losses (Gelada et al. 2019, Sec. 2; the DBC code's form).

    reward_pred, reward: (B, 1); next_pred = P(z, a), next_z = phi(s'): (B, D) (caller detaches next_z).
    Returns (reward, transition): mean (R - r)^2, and mean over batch and dims of 0.5 (P - z')^2 — the
    deterministic model's Gaussian negative log-likelihood with sigma = 1 (deepmdp_agent.py), which for
    a Dirac latent transition is the squared W2 distance up to the factor 0.5 / D.
    """
    assert reward_pred.shape == reward.shape, (tuple(reward_pred.shape), tuple(reward.shape))
    return F.mse_loss(reward_pred, reward), 0.5 * (next_pred - next_z).pow(2).mean()


def bisim_loss(
    z: Tensor,
    reward: Tensor,
    next_mu: Tensor,
    perm: Tensor,
    discount: float,
    form: Literal["code", "paper"] = "code",
) -> Tensor:
    """DBC's bisimulation-metric loss (Zhang et al. 2021, Eq. 4) on pairs (i, perm[i]) of the batch.

    z: (B, D) states with grad; reward: (B, 1); next_mu: (B, D) the deterministic latent model's
    prediction P(z, a) (the caller computes it without grad, as bisim_agent.py does); perm: (B,) a
    permutation of the batch. A deterministic model's W2 between its Diracs is ||mu_i - mu_j||_2.
    form="code" (bisim_agent.py, the published numbers): per dimension, smooth-L1 distances,
    mean over (B, D) of (d_z - (d_r + discount * d_P))^2 with d_r broadcast over D.
    form="paper": (||z_i - z_j||_1 - |r_i - r_j| - discount * ||mu_i - mu_j||_2)^2, mean over B.
    Returns a scalar.
    """
    z2, reward2, next_mu2 = z[perm], reward[perm], next_mu[perm]
    if form == "code":
        z_dist = F.smooth_l1_loss(z, z2, reduction="none")
        r_dist = F.smooth_l1_loss(reward, reward2, reduction="none")
        transition_dist = F.smooth_l1_loss(next_mu, next_mu2, reduction="none")
        return (z_dist - (r_dist + discount * transition_dist)).pow(2).mean()
    if form == "paper":
        z_dist = (z - z2).abs().sum(dim=1)
        r_dist = (reward - reward2).abs().sum(dim=1)
        transition_dist = (next_mu - next_mu2).pow(2).sum(dim=1).sqrt()
        return (z_dist - r_dist - discount * transition_dist).pow(2).mean()
    raise ValueError(f"bisim form={form!r}; choose code or paper")
