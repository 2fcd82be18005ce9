"""CURL: contrastive representations for RL (docs/methods/curl.md; Srinivas et al. 2020, Sec. 4).

Anchor = the critic's z of its own augmented view (reused, one encoder pass; without it the objective
builds an anchor view itself); positive = a momentum key encoder (EMA of the encoder, tau_curl, never
trained by gradient) on a second view of the raw ``batch.obs`` the objective builds (``augment.build``);
bilinear logits z_a^T W z_k, InfoNCE with positives on the diagonal. The encoder gets the loss's
gradient through the agent's critic optimizer; W has its own optimizer.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from visrep import augment
from visrep.objectives.base import Objective
from visrep.objectives.functional import info_nce
from visrep.objectives.joint_functional import curl_logits
from visrep.ops import soft_update_
from visrep.types import Batch


@dataclass(frozen=True)
class CURLConfig:
    """Defaults: CURL's DMC settings (encoder / W lr 1e-3, key-encoder tau 0.05)."""

    name: str = "curl"
    augment: str = "shift"  # the positive's view; CURL crops 100 -> 84, shift is its same-size form
    augment_pad: int = 4
    tau: float = 0.05  # momentum of the key encoder (CURL encoder_tau)
    lr: float = 1e-3  # W (bilinear) learning rate

    def __post_init__(self) -> None:
        if not 0.0 < self.tau <= 1.0:
            raise ValueError(f"objective.tau={self.tau} must be in (0, 1]")
        if self.augment not in augment.SHAPE_KEEPING:
            raise ValueError(
                f"objective.augment={self.augment!r}; choose one of: {', '.join(augment.SHAPE_KEEPING)}"
            )


class CURL(Objective):
    """InfoNCE between the critic's z (anchor) and a momentum encoder's z of another view."""

    def __init__(self, cfg: CURLConfig, encoder: nn.Module):
        super().__init__()
        self.cfg, self.lr = cfg, cfg.lr
        # a copy, not a view: the key encoder moves only by after_update's EMA, never by gradient
        self.key_encoder = copy.deepcopy(encoder).requires_grad_(False)
        self.weight = nn.Parameter(torch.rand(encoder.repr_dim, encoder.repr_dim))  # CURL's W init
        self.aug = augment.build(cfg.augment, pad=cfg.augment_pad)  # the same builder as the agents'

    def view(self, obs: Tensor) -> Tensor:
        """One augmented view of the raw batch ``obs`` (B, C, H, W); each call draws afresh."""
        return self.aug(obs)

    def loss(
        self, encoder: nn.Module, batch: Batch, z: Tensor | None = None
    ) -> tuple[Tensor, dict[str, float]]:
        """Anchor z: (B, D) the critic's encoder(aug(obs)) with grad, or, if None, the encoder on an
        anchor view built here; the positive is a second view, built here, through the key encoder."""
        if z is None:
            z = encoder(self.view(batch.obs))
        with torch.no_grad():
            z_positive = self.key_encoder(self.view(batch.obs)).float()
        with torch.autocast(z.device.type, enabled=False):  # logits in fp32 even under bf16 autocast
            logits = curl_logits(z.float(), z_positive, self.weight)
        loss = info_nce(logits, subtract_log_k=False)  # CURL's loss: the plain cross-entropy
        accuracy = (
            (logits.argmax(dim=1) == torch.arange(len(logits), device=logits.device)).float().mean()
        )
        return loss, {"curl/loss": loss.item(), "curl/accuracy": accuracy.item()}

    def after_update(self, encoder: nn.Module) -> None:
        """key <- (1 - tau) key + tau encoder (CURL / MoCo momentum update)."""
        soft_update_(self.key_encoder, encoder, self.cfg.tau)

    @torch.no_grad()
    def sync_targets(self, encoder: nn.Module) -> None:
        """key <- encoder exactly (``visrep.transfer`` loaded the encoder, not this objective)."""
        self.key_encoder.load_state_dict(encoder.state_dict())

    def make_optimizer(self) -> torch.optim.Optimizer:
        """Adam over W only (the key encoder has no gradient; the encoder is the critic's)."""
        return torch.optim.Adam([self.weight], lr=self.cfg.lr)


def make_curl(cfg: CURLConfig, encoder: nn.Module, obs_shape: tuple, action_shape: tuple) -> CURL:
    """The CURL objective; its key encoder starts as a copy of ``encoder``."""
    if len(obs_shape) != 3:
        raise ValueError(
            f"objective curl needs pixel observations (C, H, W), got shape {tuple(obs_shape)}"
        )
    return CURL(cfg, encoder)
