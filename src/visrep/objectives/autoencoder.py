"""Regularised autoencoder of SAC+AE (docs/methods/sac_ae.md; task-adaptation study Eq. 9).

Yarats et al. 2019: a deconvolutional decoder reconstructs the observation from the critic's latent
z; the loss is MSE(reconstruction, target) + lambda_z * 0.5 ||z||^2, and lambda_theta ||theta||^2 is
the decoder optimizer's weight decay (decoder only). The encoder gets this loss's gradient through
the agent's critic optimizer (critic_loss + aux_weight * loss); the decoder has its own optimizer.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
from torch import Tensor, nn

from visrep.encoders.base import delta_orthogonal_init_
from visrep.objectives.base import Objective
from visrep.objectives.joint_functional import latest_frame, rae_loss_terms, rae_target
from visrep.types import Batch


@dataclass(frozen=True)
class RAEConfig:
    """Defaults: SAC-AE (Yarats et al. 2019) and the task-adaptation study's appendix table."""

    name: str = "rae"
    target: Literal["latest", "stack"] = "latest"  # the study: "only reconstruct the current frame"
    frame_channels: int = 3  # channels of one frame (RGB) when target=latest
    channels: int = 32
    deconv_layers: int = 4  # all stride 1 except the last (stride 2)
    kernel: int = 3
    lr: float = 1e-3  # appendix: autoencoder learning rate
    latent_lambda: float = 1e-6  # lambda_z (SAC-AE decoder_latent_lambda)
    weight_decay: float = 1e-7  # lambda_theta, decoder only (SAC-AE decoder_weight_lambda)
    target_bits: int = 5  # bit-depth reduction of the target (8: none)
    target_noise: bool = True  # uniform dequantisation noise on the target

    def __post_init__(self) -> None:
        if self.deconv_layers < 1 or self.channels < 1 or self.frame_channels < 1:
            raise ValueError("objective.deconv_layers, channels and frame_channels must be >= 1")
        if self.kernel < 1 or self.kernel % 2 == 0:
            raise ValueError(f"objective.kernel={self.kernel} must be odd")
        if not 1 <= self.target_bits <= 8:
            raise ValueError(f"objective.target_bits={self.target_bits} must be in [1, 8]")


def start_size(out: int, layers: int, kernel: int) -> tuple[int, int]:
    """(input size, output_padding) of ``layers`` deconvs (stride 1, ..., 1, 2) ending at ``out``.

    Each stride-1 deconv adds kernel - 1 pixels; the stride-2 one maps n to 2(n - 1) + kernel + pad.
    """
    before_last = out - kernel  # = 2 * (n_last_in - 1) + pad
    pad = before_last % 2
    size = (before_last - pad) // 2 + 1 - (layers - 1) * (kernel - 1)
    if size < 1:
        raise ValueError(
            f"{layers} deconvs of kernel {kernel} cannot end at size {out}; use fewer deconv_layers"
        )
    return size, pad


class Decoder(nn.Module):
    """z (B, D) -> FC -> ReLU -> (B, channels, h0, w0) -> deconvs (ReLU but last) -> (B, C, H, W).

    The appendix: one fully-connected layer, then four 3x3 deconvs with 32 channels, stride 1 except
    the last (stride 2). h0, w0 and the last deconv's output padding make it end at exactly H x W.
    """

    def __init__(
        self,
        repr_dim: int,
        out_shape: tuple[int, int, int],
        channels: int,
        layers: int,
        kernel: int,
    ):
        super().__init__()
        out_channels, height, width = out_shape
        (h0, pad_h), (w0, pad_w) = (
            start_size(height, layers, kernel),
            start_size(width, layers, kernel),
        )
        self.start = (channels, h0, w0)
        self.fc = nn.Linear(repr_dim, channels * h0 * w0)
        deconvs = [
            nn.ConvTranspose2d(channels, channels, kernel, stride=1) for _ in range(layers - 1)
        ]
        deconvs.append(
            nn.ConvTranspose2d(
                channels, out_channels, kernel, stride=2, output_padding=(pad_h, pad_w)
            )
        )
        self.deconvs = nn.ModuleList(deconvs)
        self.apply(delta_orthogonal_init_)

    def forward(self, z: Tensor) -> Tensor:
        x = torch.relu(self.fc(z)).view(-1, *self.start)
        for deconv in self.deconvs[:-1]:
            x = torch.relu(deconv(x))
        return self.deconvs[-1](x)  # pixels in [-0.5, 0.5]-ish: no activation (SAC-AE)


class RAE(Objective):
    """Reconstruct the latest frame (or the stack) from z: recon + lambda_z * latent (Eq. 9)."""

    def __init__(self, cfg: RAEConfig, repr_dim: int, obs_shape: tuple):
        super().__init__()
        if len(obs_shape) != 3:
            raise ValueError(
                f"objective rae needs pixel observations (C, H, W), got shape {tuple(obs_shape)}"
            )
        stack_channels, height, width = obs_shape
        if cfg.target == "latest" and stack_channels % cfg.frame_channels:
            raise ValueError(
                f"objective.frame_channels={cfg.frame_channels} does not divide {stack_channels}"
            )
        out_channels = cfg.frame_channels if cfg.target == "latest" else stack_channels
        self.cfg, self.lr = cfg, cfg.lr
        self.decoder = Decoder(
            repr_dim, (out_channels, height, width), cfg.channels, cfg.deconv_layers, cfg.kernel
        )

    def target(self, obs: Tensor) -> Tensor:
        """(B, S*c, H, W) pixels -> (B, c or S*c, H, W) float target in [-0.5, 0.5)."""
        if self.cfg.target == "latest":
            obs = latest_frame(obs, self.cfg.frame_channels)
        return rae_target(obs, self.cfg.target_bits, self.cfg.target_noise)

    def loss(
        self, encoder: nn.Module, batch: Batch, z: Tensor | None = None
    ) -> tuple[Tensor, dict[str, float]]:
        """z: the critic's encoder(obs) with grad (computed if None); its gradient trains it."""
        if z is None:
            z = encoder(batch.obs)
        reconstruction = self.decoder(z).float()  # bf16 under the agent's autocast
        recon, latent = rae_loss_terms(reconstruction, self.target(batch.obs), z.float())
        loss = recon + self.cfg.latent_lambda * latent
        return loss, {
            "rae/loss": loss.item(),
            "rae/recon": recon.item(),
            "rae/latent": latent.item(),
        }

    def make_optimizer(self) -> torch.optim.Optimizer:
        """Adam over the decoder only; lambda_theta as its L2 weight decay (Eq. 9's ||theta||^2)."""
        group = {"params": list(self.decoder.parameters()), "weight_decay": self.cfg.weight_decay}
        return torch.optim.Adam([group], lr=self.cfg.lr)


def make_rae(cfg: RAEConfig, encoder: nn.Module, obs_shape: tuple, action_shape: tuple) -> RAE:
    """The RAE objective for an encoder of width ``encoder.repr_dim`` on ``obs_shape`` pixels."""
    return RAE(cfg, encoder.repr_dim, tuple(obs_shape))
