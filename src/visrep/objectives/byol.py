"""BYOL: bootstrap your own latent (docs/methods/ssl.md; Grill et al. 2020, Sec. 3; study Sec. 4.2.1).

Online branch: encoder -> projector -> predictor, with gradient. Target branch: an EMA copy of encoder
and projector (no predictor), run under no_grad and never stepped by an optimizer. Each view's online
prediction regresses onto the target projection of the other view (``ssl_functional.byol_loss``,
symmetric, 2 - 2 cos each way). Heads and momentum as VINN's BYOL (byol-pytorch defaults): projector
and predictor MLPs 4096 -> 256, moving-average decay 0.99.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from visrep.objectives.base import Objective
from visrep.objectives.ssl_functional import byol_loss
from visrep.objectives.ssl_heads import TwoViews, check_view_set, mlp
from visrep.ops import soft_update_
from visrep.types import Batch


@dataclass(frozen=True)
class BYOLConfig:
    """Defaults: VINN's BYOL (byol-pytorch: hidden 4096, projection 256, decay 0.99, its views) with
    the study's Adam 1e-3 for the heads (VINN: 3e-4)."""

    name: str = "byol"
    views: str = "vinn"  # vinn | byol (docs/methods/ssl.md)
    crop_size: int = 0  # 0: the observation's height
    hidden_dim: int = 4096
    projection_dim: int = 256
    # BYOL's momentum m: the target keeps m of itself each step, target <- m target + (1 - m) online;
    # soft_update_'s tau is the weight of the source, so tau = 1 - m (0.99 -> tau 0.01)
    momentum: float = 0.99
    lr: float = 1e-3
    # one pass of each network over both views stacked (2B images: BatchNorm's statistics are over both,
    # as byol-pytorch's forward concatenates them) instead of one pass per view (B each, the recorded runs);
    # fewer, larger convolutions: faster where per-layer overheads dominate (docs/methods/ssl.md)
    joint_pass: bool = False

    def __post_init__(self) -> None:
        check_view_set("byol", self.views)
        if not 0.0 <= self.momentum < 1.0:
            raise ValueError(f"objective.momentum={self.momentum} must be in [0, 1) (the target keeps this share)")
        if min(self.hidden_dim, self.projection_dim) < 1 or self.crop_size < 0:
            raise ValueError("objective.hidden_dim / projection_dim must be >= 1, crop_size >= 0")

    @property
    def tau(self) -> float:
        """The online network's weight in each EMA step (``soft_update_``'s tau)."""
        return 1.0 - self.momentum


class BYOL(Objective):
    """Predict the EMA target's projection of one view from the online projection of the other."""

    def __init__(self, cfg: BYOLConfig, encoder: nn.Module, obs_shape: tuple):
        super().__init__()
        self.cfg, self.lr = cfg, cfg.lr
        self.views = TwoViews(cfg.views, obs_shape, cfg.crop_size, encoder)
        self.projector = mlp(encoder.repr_dim, cfg.hidden_dim, cfg.projection_dim)
        self.predictor = mlp(cfg.projection_dim, cfg.hidden_dim, cfg.projection_dim)  # online side only
        # copies, not views: the target moves only by after_update's EMA, never by gradient
        self.target_encoder = copy.deepcopy(encoder).requires_grad_(False)
        self.target_projector = copy.deepcopy(self.projector).requires_grad_(False)

    def loss(self, encoder: nn.Module, batch: Batch, z: Tensor | None = None) -> tuple[Tensor, dict[str, float]]:
        """Symmetric BYOL loss on two views built here from the raw ``batch.obs`` (a caller's ``z`` is
        of neither view and is not used)."""
        views = self.views(batch.obs)
        p = self._per_view(lambda v: self.predictor(self.projector(encoder(v))), *views)
        with torch.no_grad():  # stop-gradient: the target is a regression target only
            z_target = self._per_view(lambda v: self.target_projector(self.target_encoder(v)), *views)
        with torch.autocast(p.device.type, enabled=False):  # the loss in fp32 even under bf16 autocast
            loss = byol_loss(p.float(), z_target.float())
        return loss, {"byol/loss": loss.item()}

    def _per_view(self, net, view_a: Tensor, view_b: Tensor) -> Tensor:
        """``net`` on each view, stacked (2, B, D): one pass over the 2B images stacked with
        ``joint_pass``, else one pass per view."""
        if self.cfg.joint_pass:
            return net(torch.cat([view_a, view_b])).unflatten(0, (2, -1))
        return torch.stack([net(view_a), net(view_b)])

    def after_update(self, encoder: nn.Module) -> None:
        """target <- m target + (1 - m) online, for the encoder and the projector (buffers copied)."""
        soft_update_(self.target_encoder, encoder, self.cfg.tau)
        soft_update_(self.target_projector, self.projector, self.cfg.tau)

    @torch.no_grad()
    def sync_targets(self, encoder: nn.Module) -> None:
        """target <- online exactly (``visrep.transfer`` loaded the encoder, not this objective)."""
        self.target_encoder.load_state_dict(encoder.state_dict())
        self.target_projector.load_state_dict(self.projector.state_dict())

    def make_optimizer(self) -> torch.optim.Optimizer:
        """Adam over projector and predictor (the target has no gradient; the encoder is the loop's)."""
        return torch.optim.Adam([*self.projector.parameters(), *self.predictor.parameters()], lr=self.cfg.lr)


def make_byol(cfg: BYOLConfig, encoder: nn.Module, obs_shape: tuple, action_shape: tuple) -> BYOL:
    """The BYOL objective; its target starts as a copy of ``encoder`` and of the online projector."""
    return BYOL(cfg, encoder, obs_shape)
