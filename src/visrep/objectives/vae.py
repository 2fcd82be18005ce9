"""VAE objective (docs/methods/decoupled.md; Kingma & Welling 2014; decoupling study Sec. 2.2 and
appendix).

The encoder's output z is the posterior mean mu (so a frozen encoder hands the RL agent exactly mu);
the objective owns a log-variance head on mu and a transposed-conv decoder. Loss: -ELBO with beta
annealed linearly from 0 over the first ``beta_anneal_epochs`` (the pretrain loop calls
``set_epoch``). VAE-Frameskip is the same objective on stacks spaced by the RL frame skip
(``pretrain.spacing``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
from torch import Tensor, nn

from visrep.objectives import functional as Fn
from visrep.objectives.base import Objective
from visrep.types import Batch


@dataclass(frozen=True)
class VAEConfig:
    name: str = "vae"
    beta: float = 1.0  # KL weight after annealing (study: 1.0)
    beta_anneal_epochs: float = 10.0  # study: annealed over the first 10 epochs
    likelihood: Literal["bernoulli", "gaussian"] = "bernoulli"
    lr: float = 3e-4  # decoder / log-variance head (study: Adam 3e-4)
    decoder_width: int = 32  # generic decoder only (non-96x96 inputs)


class MirrorDecoder(nn.Module):
    """z (B, 64) -> logits (B, C, 96, 96): transposed convs mirroring the 6-conv encoder (1 ->
    96)."""

    def __init__(self, latent_dim: int, out_channels: int):
        super().__init__()
        spec = [
            (latent_dim, 128, 3, 1),
            (128, 64, 3, 1),
            (64, 32, 3, 2),
            (32, 16, 3, 2),
            (16, 8, 3, 2),
            (8, out_channels, 4, 2),
        ]  # sizes 1 -> 3 -> 5 -> 11 -> 23 -> 47 -> 96
        layers: list[nn.Module] = []
        for i, (c_in, c_out, k, s) in enumerate(spec):
            layers.append(nn.ConvTranspose2d(c_in, c_out, k, stride=s))
            if i < len(spec) - 1:
                layers.append(nn.ReLU())
        self.net = nn.Sequential(*layers)

    def forward(self, z: Tensor) -> Tensor:
        return self.net(z[:, :, None, None])


class GenericDecoder(nn.Module):
    """z (B, D) -> logits (B, C, H, W) for any H, W: Linear to an (H/8, W/8) map, three x2
    upsamplings, crop."""

    def __init__(self, latent_dim: int, obs_shape: tuple, width: int):
        super().__init__()
        c, self.h, self.w = obs_shape
        self.h0, self.w0 = -(-self.h // 8), -(-self.w // 8)
        self.width = width
        self.fc = nn.Linear(latent_dim, width * self.h0 * self.w0)
        self.net = nn.Sequential(
            nn.ReLU(),
            nn.ConvTranspose2d(width, width, 4, 2, 1),
            nn.ReLU(),
            nn.ConvTranspose2d(width, width, 4, 2, 1),
            nn.ReLU(),
            nn.ConvTranspose2d(width, c, 4, 2, 1),
        )

    def forward(self, z: Tensor) -> Tensor:
        x = self.fc(z).view(-1, self.width, self.h0, self.w0)
        return self.net(x)[:, :, : self.h, : self.w]


class VAE(Objective):
    def __init__(self, cfg: VAEConfig, repr_dim: int, obs_shape: tuple):
        super().__init__()
        self.cfg, self.lr = cfg, cfg.lr
        self.logvar_head = nn.Linear(repr_dim, repr_dim)
        nn.init.zeros_(self.logvar_head.weight)
        nn.init.constant_(self.logvar_head.bias, -4.0)  # start near-deterministic: sigma ~ 0.14
        mirror = tuple(obs_shape[1:]) == (96, 96)
        self.decoder = (
            MirrorDecoder(repr_dim, obs_shape[0])
            if mirror
            else GenericDecoder(repr_dim, obs_shape, cfg.decoder_width)
        )
        self.epoch = 0.0

    def set_epoch(self, epoch: float) -> None:
        """Fractional epochs done so far: drives the beta annealing."""
        self.epoch = float(epoch)

    @property
    def beta(self) -> float:
        return Fn.linear_anneal(self.epoch, self.cfg.beta_anneal_epochs, self.cfg.beta)

    def decode(self, z: Tensor) -> Tensor:
        """z (B, D) -> reconstruction in [0, 1], (B, C, H, W)."""
        out = self.decoder(z)
        return torch.sigmoid(out) if self.cfg.likelihood == "bernoulli" else out.clamp(0, 1)

    def loss(
        self, encoder: nn.Module, batch: Batch, z: Tensor | None = None
    ) -> tuple[Tensor, dict[str, float]]:
        mu = encoder(batch.obs) if z is None else z
        mu = mu.float()
        logvar = self.logvar_head(mu).clamp(-10.0, 5.0)
        sample = Fn.reparameterize(mu, logvar)
        out = self.decoder(sample).float()
        target = batch.obs.float() / 255.0  # reconstruction target in the encoder's [0, 1] scale
        nll = (
            Fn.bernoulli_nll(out, target)
            if self.cfg.likelihood == "bernoulli"
            else Fn.gaussian_nll(out, target)
        )
        kl = Fn.gaussian_kl(mu, logvar)
        loss = Fn.negative_elbo(nll, kl, self.beta)
        mse = (
            ((torch.sigmoid(out) if self.cfg.likelihood == "bernoulli" else out) - target)
            .pow(2)
            .mean()
        )
        return loss, {
            "vae/loss": loss.item(),
            "vae/recon_nll": nll.mean().item(),
            "vae/kl": kl.mean().item(),
            "vae/beta": self.beta,
            "vae/mse": mse.item(),
        }

    @torch.no_grad()
    def reconstruct(self, encoder: nn.Module, obs: Tensor) -> Tensor:
        """Reconstruction from the posterior mean: obs uint8 (B, C, H, W) -> float (B, C, H, W) in
        [0, 1]."""
        return self.decode(encoder(obs).float())


def make_vae(cfg: VAEConfig, encoder: nn.Module, obs_shape: tuple, action_shape: tuple) -> VAE:
    """VAE heads for ``encoder`` (z = mu, width ``encoder.repr_dim``) on observations
    ``obs_shape``."""
    assert len(obs_shape) == 3, f"the VAE decoder reconstructs pixels (C, H, W), got {obs_shape}"
    return VAE(cfg, int(encoder.repr_dim), tuple(obs_shape))
