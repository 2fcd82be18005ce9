"""Pure math of the joint objectives: RAE (docs/methods/sac_ae.md) and CURL (docs/methods/curl.md).

No modules, no state: every function maps tensors to tensors and documents its shapes.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor


def rae_target(
    obs: Tensor, bits: int = 5, noise: bool = True, generator: torch.Generator | None = None
) -> Tensor:
    """SAC-AE reconstruction target (Yarats et al. 2019, ``preprocess_obs``): pixels to [-0.5, 0.5).

    obs: (B, C, H, W) uint8 or float pixel scale [0, 255]. ``bits`` < 8 first reduces the bit depth
    (floor(x / 2**(8 - bits))); ``noise`` adds uniform dequantisation noise of one bin. With bits=8
    and noise=False this is exactly x / 256 - 0.5 (256 bins, so the top value maps just below 0.5).
    Returns float32 (B, C, H, W).
    """
    assert 1 <= bits <= 8, f"bits must be in [1, 8], got {bits}"
    x = obs.float()
    bins = 2**bits
    if bits < 8:
        x = torch.floor(x / 2 ** (8 - bits))
    x = x / bins
    if noise:
        x = x + torch.rand(x.shape, generator=generator, device=x.device) / bins
    return x - 0.5


def rae_loss_terms(reconstruction: Tensor, target: Tensor, z: Tensor) -> tuple[Tensor, Tensor]:
    """Reconstruction and latent terms of the regularised autoencoder (task-adaptation study Eq. 9).

    reconstruction, target: (B, C, H, W) float; z: (B, D) latent codes.
    Returns (recon, latent): recon = mean squared error over every pixel (the Gaussian -log p(o|z)
    up to constants); latent = mean over the batch of 0.5 * ||z||^2 (the SAC-AE code's form of
    lambda_z * ||z||^2; lambda_z is applied by the caller). lambda_theta * ||theta||^2 is the
    decoder optimizer's weight decay, not a term here.
    """
    assert reconstruction.shape == target.shape, (tuple(reconstruction.shape), tuple(target.shape))
    recon = F.mse_loss(reconstruction, target)
    latent = 0.5 * z.pow(2).sum(dim=1).mean()
    return recon, latent


def curl_logits(z_anchor: Tensor, z_positive: Tensor, weight: Tensor) -> Tensor:
    """Bilinear CURL similarities (Srinivas et al. 2020, Sec. 4.4): logits[i, j] = z_a[i]^T W z_k[j]

    z_anchor: (B, D) queries (with grad); z_positive: (B, D) keys (detached, momentum encoder);
    weight: (D, D). Each row has its max subtracted for numerical stability (it changes no softmax).
    Returns (B, B); the diagonal holds the positive pairs.
    """
    logits = z_anchor @ (weight @ z_positive.T)
    return logits - logits.max(dim=1, keepdim=True).values


def latest_frame(obs: Tensor, frame_channels: int) -> Tensor:
    """The newest frame of a stack (oldest first): (B, S*c, H, W) -> (B, c, H, W)."""
    assert obs.shape[1] % frame_channels == 0, (
        f"{obs.shape[1]} channels do not split into frames of {frame_channels}"
    )
    return obs[:, -frame_channels:]
