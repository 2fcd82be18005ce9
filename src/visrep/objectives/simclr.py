"""SimCLR: NT-Xent between two views (docs/methods/ssl.md; Chen et al. 2020, Eq. 1; study Eq. 2-3).

Both views go through the same encoder and projector, with gradient (no stop-gradient, no predictor:
the study's Fig. 4); the loss is ``ssl_functional.nt_xent`` over the 2N projections. Projector and
temperature as VINN's ``SimCLR.py``: Linear(repr, 2048) -> BN -> ReLU -> Linear(2048, 128, no bias),
T = 0.5. The encoder is stepped by the pretrain loop's optimizer, the projector by ``make_optimizer``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from visrep.objectives.base import Objective
from visrep.objectives.functional import info_nce
from visrep.objectives.ssl_functional import nt_xent_scores
from visrep.objectives.ssl_heads import TwoViews, check_view_set, mlp
from visrep.types import Batch


@dataclass(frozen=True)
class SimCLRConfig:
    """Defaults: VINN's SimCLR (projector 2048 -> 128, temperature 0.5, its views) with the study's
    Adam 1e-3 for the projector (VINN: SGD 0.1, momentum 0.9)."""

    name: str = "simclr"
    views: str = "vinn"  # vinn | byol (docs/methods/ssl.md)
    crop_size: int = 0  # 0: the observation's height
    hidden_dim: int = 2048
    projection_dim: int = 128
    temperature: float = 0.5
    lr: float = 1e-3

    def __post_init__(self) -> None:
        check_view_set("simclr", self.views)
        if self.temperature <= 0 or min(self.hidden_dim, self.projection_dim) < 1 or self.crop_size < 0:
            raise ValueError(f"objective.temperature={self.temperature} must be > 0, hidden_dim / "
                             f"projection_dim >= 1, crop_size >= 0")


class SimCLR(Objective):
    """Contrastive: each view's projection must pick out the other view of its image among 2N - 1."""

    def __init__(self, cfg: SimCLRConfig, encoder: nn.Module, obs_shape: tuple):
        super().__init__()
        self.cfg, self.lr = cfg, cfg.lr
        self.views = TwoViews(cfg.views, obs_shape, cfg.crop_size, encoder)
        self.projector = mlp(encoder.repr_dim, cfg.hidden_dim, cfg.projection_dim, out_bias=False)

    def loss(self, encoder: nn.Module, batch: Batch, z: Tensor | None = None) -> tuple[Tensor, dict[str, float]]:
        """NT-Xent on two views built here from the raw ``batch.obs`` (a caller's ``z`` is of neither
        view and is not used)."""
        view_a, view_b = self.views(batch.obs)
        h_a, h_b = self.projector(encoder(view_a)), self.projector(encoder(view_b))
        with torch.autocast(h_a.device.type, enabled=False):  # the loss in fp32 even under bf16 autocast
            scores = nt_xent_scores(h_a.float(), h_b.float(), self.cfg.temperature)
            loss = info_nce(scores, subtract_log_k=False)  # = ssl_functional.nt_xent(h_a, h_b, T)
        accuracy = (scores.argmax(dim=1) == torch.arange(len(scores), device=scores.device)).float().mean()
        return loss, {"simclr/loss": loss.item(), "simclr/accuracy": accuracy.item()}


def make_simclr(cfg: SimCLRConfig, encoder: nn.Module, obs_shape: tuple, action_shape: tuple) -> SimCLR:
    """The SimCLR objective on ``encoder``'s output for raw observations of ``obs_shape``."""
    return SimCLR(cfg, encoder, obs_shape)
