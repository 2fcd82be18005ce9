"""VICReg: variance, invariance, covariance (docs/methods/ssl.md; Bardes et al. 2022; study Eq. 4-6).

Both views through the same encoder and projector (VINN's code shares them; the study's Fig. 5 draws
two branches), loss c0 S(Z, Z') + c1 (V(Z) + V(Z')) + c2 (C(Z) + C(Z')) with c0 = c1 = 25, c2 = 1 on
the projections (``ssl_functional.vicreg_terms``). Projector as VINN's ``VICReg.py``: Linear(repr,
8192) -> BN -> ReLU -> Linear(8192, 8192). The three unweighted terms are logged (the study's Fig. 7).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from visrep.objectives.base import Objective
from visrep.objectives.ssl_functional import vicreg_terms
from visrep.objectives.ssl_heads import TwoViews, check_view_set, mlp
from visrep.types import Batch


@dataclass(frozen=True)
class VICRegConfig:
    """Defaults: the study's coefficients (c0 = c1 = 25, c2 = 1), VINN's projector, eps and views, the
    study's Adam 1e-3 for the projector (VINN: Adam 1e-4, weight decay 1e-6)."""

    name: str = "vicreg"
    views: str = "vinn"  # vinn | byol (docs/methods/ssl.md)
    crop_size: int = 0  # 0: the observation's height
    hidden_dim: int = 8192
    projection_dim: int = 8192
    invariance_weight: float = 25.0  # c0
    variance_weight: float = 25.0  # c1
    covariance_weight: float = 1.0  # c2
    eps: float = 1e-4  # inside the std's square root (Eq. 4)
    lr: float = 1e-3

    def __post_init__(self) -> None:
        check_view_set("vicreg", self.views)
        if min(self.invariance_weight, self.variance_weight, self.covariance_weight, self.eps) < 0:
            raise ValueError("objective.invariance_weight, variance_weight, covariance_weight and eps must be >= 0")
        if min(self.hidden_dim, self.projection_dim) < 1 or self.crop_size < 0:
            raise ValueError("objective.hidden_dim / projection_dim must be >= 1, crop_size >= 0")


class VICReg(Objective):
    """Non-contrastive: two views agree (S) while each batch keeps unit-std (V), decorrelated (C) dims."""

    def __init__(self, cfg: VICRegConfig, encoder: nn.Module, obs_shape: tuple):
        super().__init__()
        self.cfg, self.lr = cfg, cfg.lr
        self.views = TwoViews(cfg.views, obs_shape, cfg.crop_size, encoder)
        self.projector = mlp(encoder.repr_dim, cfg.hidden_dim, cfg.projection_dim)

    def loss(self, encoder: nn.Module, batch: Batch, z: Tensor | None = None) -> tuple[Tensor, dict[str, float]]:
        """Eq. 6 on two views built here from the raw ``batch.obs`` (a caller's ``z`` is not used)."""
        c = self.cfg
        view_a, view_b = self.views(batch.obs)
        h_a, h_b = self.projector(encoder(view_a)), self.projector(encoder(view_b))
        with torch.autocast(h_a.device.type, enabled=False):  # the terms in fp32 even under bf16 autocast
            invariance, variance, covariance = vicreg_terms(h_a.float(), h_b.float(), c.eps)
            loss = c.invariance_weight * invariance + c.variance_weight * variance + c.covariance_weight * covariance
        return loss, {"vicreg/loss": loss.item(), "vicreg/invariance": invariance.item(),
                      "vicreg/variance": variance.item(), "vicreg/covariance": covariance.item()}


def make_vicreg(cfg: VICRegConfig, encoder: nn.Module, obs_shape: tuple, action_shape: tuple) -> VICReg:
    """The VICReg objective on ``encoder``'s output for raw observations of ``obs_shape``."""
    return VICReg(cfg, encoder, obs_shape)
