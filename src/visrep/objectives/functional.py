"""Pure math of the representation objectives: ELBO terms and InfoNCE variants.

Every function is shape-documented and stateless; the objective modules are thin wrappers around
them. Sections: variational autoencoders (Kingma & Welling 2014), contrastive (Oord et al. 2018,
InfoNCE; Anand et al. 2019, ST-DIM; the decoupling study, Eq. 1)."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor


# ---------------------------------------------------------------- variational autoencoders
def gaussian_kl(mu: Tensor, logvar: Tensor) -> Tensor:
    """KL(N(mu, exp(logvar)) || N(0, I)) per sample: (B, D) -> (B,).

    0.5 * sum_d (mu^2 + sigma^2 - 1 - log sigma^2) (Kingma & Welling 2014, Appendix B).
    """
    return 0.5 * (mu.pow(2) + logvar.exp() - 1.0 - logvar).sum(-1)


def reparameterize(mu: Tensor, logvar: Tensor, noise: Tensor | None = None) -> Tensor:
    """z = mu + sigma * eps, eps ~ N(0, I) (or the given ``noise``); all (B, D)."""
    eps = torch.randn_like(mu) if noise is None else noise
    return mu + (0.5 * logvar).exp() * eps


def bernoulli_nll(logits: Tensor, target: Tensor) -> Tensor:
    """-log p(x | z) of a Bernoulli decoder, summed over pixels: (B, ...) logits, target in [0, 1]
    -> (B,)."""
    return F.binary_cross_entropy_with_logits(logits, target, reduction="none").flatten(1).sum(-1)


def gaussian_nll(mean: Tensor, target: Tensor) -> Tensor:
    """-log p(x | z) of a unit-variance Gaussian decoder up to its constant: 0.5 * ||x - mean||^2
    -> (B,)."""
    return 0.5 * (mean - target).pow(2).flatten(1).sum(-1)


def negative_elbo(recon_nll: Tensor, kl: Tensor, beta: float) -> Tensor:
    """mean_B (recon_nll + beta * kl): the beta-VAE loss (Higgins et al. 2017, Eq. 4); (B,), (B,)
    -> scalar."""
    return (recon_nll + beta * kl).mean()


def linear_anneal(progress: float, warmup: float, final: float) -> float:
    """``final * min(1, progress / warmup)``; ``warmup <= 0`` gives ``final`` at once (beta
    annealing)."""
    if warmup <= 0:
        return float(final)
    return float(final) * min(1.0, max(0.0, progress) / warmup)


# ---------------------------------------------------------------- contrastive
def info_nce(scores: Tensor, *, subtract_log_k: bool) -> Tensor:
    """InfoNCE with positives on the diagonal (Oord et al. 2018): the one InfoNCE of visrep.

    scores: (..., K, K), scores[..., i, j] = f(z_i, z'_j); row i's positive is column i and the other
    K - 1 columns are its negatives. Returns the scalar cross-entropy of each row against its own
    index, mean_i [ -s_ii + log sum_j exp(s_ij) ], averaged over leading axes;
    ``subtract_log_k=True`` subtracts log K: the decoupling study's Eq. 1,
    -mean_i log( exp(s_ii) / ((1/K) sum_j exp(s_ij)) ), 0 for uninformative scores, and -loss is the
    lower bound on the mutual information (<= log K). ST-DIM / InfoMax-Action use the Eq. 1 form,
    CURL the plain cross-entropy (its logged loss is CURL's); the gradients are the same.
    """
    k = scores.shape[-1]
    assert scores.shape[-2] == k, f"info_nce needs square (..., K, K) scores, got {tuple(scores.shape)}"
    rows = scores.reshape(-1, k)  # every leading slice has K rows: the row mean is the slice mean
    targets = torch.arange(k, device=scores.device).repeat(rows.shape[0] // k)
    loss = F.cross_entropy(rows, targets)
    return loss - math.log(k) if subtract_log_k else loss


def dot_scores(anchor: Tensor, positive: Tensor) -> Tensor:
    """Dot-product critic f(a, b) = a . b for all pairs: (B, D), (B, D) -> (B, B)."""
    return anchor @ positive.transpose(-1, -2)


def global_local_info_nce(global_z: Tensor, local: Tensor) -> Tensor:
    """ST-DIM global-local term (Anand et al. 2019, Eq. 4): a frame's global feature against each
    local feature of the next frame, negatives from the other batch items at the same location.

    global_z: (B, D) already projected to the local width; local: (B, L, D), L spatial locations.
    Returns a scalar: ``info_nce`` averaged over the L locations.
    """
    scores = torch.einsum("id,jld->lij", global_z, local)  # (L, B, B)
    return info_nce(scores, subtract_log_k=True)


def local_local_info_nce(local_a: Tensor, local_b: Tensor) -> Tensor:
    """ST-DIM local-local term (Anand et al. 2019, Eq. 5): local feature (l) of frame t against
    local feature (l) of frame t+1, negatives from other batch items at the same location.

    local_a: (B, L, D) projected locals of frame t; local_b: (B, L, D) locals of frame t+1 ->
    scalar."""
    scores = torch.einsum("ild,jld->lij", local_a, local_b)  # (L, B, B)
    return info_nce(scores, subtract_log_k=True)


def flatten_locations(feature_map: Tensor) -> Tensor:
    """(B, C, H, W) -> (B, H*W, C): one C-wide local feature per spatial location."""
    return feature_map.flatten(2).transpose(1, 2)
