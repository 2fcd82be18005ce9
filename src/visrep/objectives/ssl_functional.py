"""Pure math of the self-supervised objectives: NT-Xent (SimCLR), BYOL's loss, VICReg's three terms.

Docs: docs/methods/ssl.md. Every function is stateless and shape-documented; ``objectives/simclr.py``,
``byol.py`` and ``vicreg.py`` are thin modules around them. Equation numbers are the visual-imitation
study's (Eq. 2-6) and the papers' (Chen et al. 2020; Grill et al. 2020; Bardes et al. 2022).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from visrep.objectives.functional import info_nce


def nt_xent_scores(z_a: Tensor, z_b: Tensor, temperature: float) -> Tensor:
    """SimCLR's cosine-similarity scores over the 2N embeddings, arranged for ``info_nce``.

    z_a, z_b: (N, D) embeddings of two views (row i of each from image i), not necessarily unit
    length. Returns (2N, 2N): row r is anchor r of [z_a; z_b], column c is candidate c of [z_b; z_a]
    (halves swapped), so each anchor's positive (the other view of its image) is on the diagonal;
    the anchor itself (column (r + N) mod 2N) is set to -inf: it is neither positive nor negative.
    Entries are cos(u, v) / temperature.
    """
    n = z_a.shape[0]
    assert z_b.shape == z_a.shape and z_a.ndim == 2, f"nt_xent needs two (N, D), got {z_a.shape}, {z_b.shape}"
    anchors = F.normalize(torch.cat([z_a, z_b]), dim=1)
    candidates = torch.cat([anchors[n:], anchors[:n]])
    scores = anchors @ candidates.T / temperature
    own = (torch.arange(2 * n, device=scores.device) + n) % (2 * n)
    return scores.index_put((torch.arange(2 * n, device=scores.device), own),
                            torch.tensor(float("-inf"), device=scores.device, dtype=scores.dtype))


def nt_xent(z_a: Tensor, z_b: Tensor, temperature: float) -> Tensor:
    """NT-Xent (SimCLR, Chen et al. 2020, Eq. 1; the study's Eq. 2-3): scalar.

    For each of the 2N anchors, -log( exp(cos(z_i, z_i') / T) / sum_{k != i} exp(cos(z_i, z_k) / T) )
    over the 2N - 1 other embeddings (its positive and the 2(N - 1) negatives), averaged over the 2N
    anchors: the study's L = 1/(2N) sum_i l_i, l_i holding both directions. z_a, z_b: (N, D).
    Computed by the one ``info_nce`` (plain cross-entropy form) on ``nt_xent_scores``.
    """
    return info_nce(nt_xent_scores(z_a, z_b, temperature), subtract_log_k=False)


def byol_loss(p: Tensor, z_target: Tensor) -> Tensor:
    """BYOL's symmetric loss (Grill et al. 2020, Eq. 2 and L + L~): scalar in [0, 8].

    p: (2, B, D) the online predictions of view a and view b; z_target: (2, B, D) the target
    projections of view a and view b (no gradient: the caller computes them under no_grad). The
    prediction of each view is regressed onto the target of the *other* view:
    mean_B [ (2 - 2 cos(p_a, z'_b)) + (2 - 2 cos(p_b, z'_a)) ], where 2 - 2 cos(u, v) is
    ||u/|u| - v/|v| ||^2 (the study's L0 + L1; byol-pytorch's loss_one + loss_two, as VINN uses it).
    """
    assert p.shape == z_target.shape and p.ndim == 3 and p.shape[0] == 2, (
        f"byol_loss needs (2, B, D) predictions and targets, got {tuple(p.shape)}, {tuple(z_target.shape)}")
    cos = F.cosine_similarity(p, z_target.flip(0), dim=-1)  # (2, B): p_a . z'_b, p_b . z'_a
    return (2.0 - 2.0 * cos).sum(0).mean()


def vicreg_variance(z: Tensor, eps: float = 1e-4) -> Tensor:
    """v(Z) (Eq. 4): mean over the D dimensions of max(0, 1 - sqrt(Var(Z^j) + eps)); z (N, D) ->
    scalar. Var is the unbiased variance over the batch (torch.var, as VICReg's code)."""
    return F.relu(1.0 - torch.sqrt(z.var(dim=0) + eps)).mean()


def vicreg_covariance(z: Tensor) -> Tensor:
    """C(Z) (Eq. 5): (1 / D) sum over i != j of Cov(Z)_ij^2, the diagonal (variances) excluded;
    Cov = (Z - mean)^T (Z - mean) / (N - 1). z (N, D) -> scalar."""
    n, d = z.shape
    centred = z - z.mean(dim=0)
    cov = centred.T @ centred / (n - 1)
    off_diagonal = cov.pow(2).sum() - cov.diagonal().pow(2).sum()
    return off_diagonal / d


def vicreg_terms(z_a: Tensor, z_b: Tensor, eps: float = 1e-4) -> tuple[Tensor, Tensor, Tensor]:
    """Invariance, variance and covariance terms of VICReg (Bardes et al. 2022, Eq. 4-6).

    z_a, z_b: (N, D) embeddings of two views; row i of each comes from the same image.
    Returns three scalars: S(Z, Z') the mean squared error over all N x D entries (F.mse_loss, as
    VICReg's and VINN's code; the text's 1/N sum ||z_i - z'_i||^2 is D times it), V(Z) + V(Z') the
    hinge on the per-dimension std at 1, C(Z) + C(Z') the off-diagonal covariance. The loss is
    c0 S + c1 (V(Z) + V(Z')) + c2 (C(Z) + C(Z')) (Eq. 6; study: c0 = c1 = 25, c2 = 1).
    """
    assert z_a.shape == z_b.shape and z_a.ndim == 2 and z_a.shape[0] >= 2, (
        f"vicreg_terms needs two (N >= 2, D), got {tuple(z_a.shape)}, {tuple(z_b.shape)}")
    invariance = F.mse_loss(z_a, z_b)
    variance = vicreg_variance(z_a, eps) + vicreg_variance(z_b, eps)
    covariance = vicreg_covariance(z_a) + vicreg_covariance(z_b)
    return invariance, variance, covariance
