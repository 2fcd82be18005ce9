"""Spatio-temporal InfoMax (ST-DIM) and InfoMax-Action (docs/methods/decoupled.md).

Anand et al. 2019 (ST-DIM, Eq. 4 global-local and Eq. 5 local-local InfoNCE between frame t and
t+1); decoupling study Sec. 2.2 (InfoMax-Action adds an image-action contrast with the InfoNCE of
Eq. 1). The batch's ``obs`` and ``next_obs`` are consecutive agent steps (stacks ``pretrain.offset``
frames apart). Local features come from ``encoder.feature_map`` (conv6: the 64x5x5 map after conv
4).

Critics (the study: two fully connected layers of the latent's width): ``global_critic`` maps z_t to
the local width; ``local_critic`` maps a local feature of frame t; the action term scores an
embedding of (z_t, z_{t+1}) against an embedding of a_t — the action is what links the two frames.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from visrep.objectives import functional as Fn
from visrep.objectives.base import Objective
from visrep.types import Batch


@dataclass(frozen=True)
class InfoMaxConfig:
    name: str = "infomax"
    global_local_weight: float = 1.0
    local_local_weight: float = 1.0
    action_weight: float = 0.0  # > 0: InfoMax-Action (study Sec. 2.2)
    lr: float = 1e-3  # critics (study: Adam 1e-3)
    n_actions: int = 0  # Discrete action spaces: number of actions (one-hot); 0 for Box actions


def two_layer(in_dim: int, out_dim: int) -> nn.Sequential:
    """The study's critic: two fully connected layers (ReLU between)."""
    return nn.Sequential(nn.Linear(in_dim, out_dim), nn.ReLU(), nn.Linear(out_dim, out_dim))


class InfoMax(Objective):
    def __init__(self, cfg: InfoMaxConfig, repr_dim: int, local_dim: int, action_dim: int):
        super().__init__()
        self.cfg, self.lr = cfg, cfg.lr
        self.global_critic = two_layer(repr_dim, local_dim)
        self.local_critic = two_layer(local_dim, local_dim)
        if cfg.action_weight > 0:
            self.image_critic = two_layer(2 * repr_dim, repr_dim)
            self.action_critic = two_layer(action_dim, repr_dim)

    def _action_input(self, action: Tensor) -> Tensor:
        if self.cfg.n_actions:
            return F.one_hot(action.long().view(-1), self.cfg.n_actions).float()
        return action.float().view(len(action), -1)

    def loss(
        self, encoder: nn.Module, batch: Batch, z: Tensor | None = None
    ) -> tuple[Tensor, dict[str, float]]:
        z = encoder(batch.obs) if z is None else z
        local_t = Fn.flatten_locations(encoder.feature_map(batch.obs)).float()  # (B, L, C)
        local_next = Fn.flatten_locations(encoder.feature_map(batch.next_obs)).float()
        gl = Fn.global_local_info_nce(self.global_critic(z.float()), local_next)
        ll = Fn.local_local_info_nce(self.local_critic(local_t), local_next)
        loss = self.cfg.global_local_weight * gl + self.cfg.local_local_weight * ll
        metrics = {"infomax/global_local": gl.item(), "infomax/local_local": ll.item()}
        if self.cfg.action_weight > 0:
            next_z = encoder(batch.next_obs).float()
            image = self.image_critic(torch.cat([z.float(), next_z], dim=-1))
            act = Fn.info_nce(
                Fn.dot_scores(image, self.action_critic(self._action_input(batch.action))), subtract_log_k=True
            )
            loss = loss + self.cfg.action_weight * act
            metrics["infomax/action"] = act.item()
        metrics["infomax/loss"] = loss.item()
        return loss, metrics


def make_infomax(
    cfg: InfoMaxConfig, encoder: nn.Module, obs_shape: tuple, action_shape: tuple
) -> InfoMax:
    """Critics sized from a dry ``feature_map`` pass; needs an encoder with ``feature_map``
    (conv6)."""
    if not hasattr(encoder, "feature_map"):
        raise ValueError(
            f"InfoMax needs an encoder with local features (feature_map), e.g. conv6; "
            f"got {type(encoder).__name__}"
        )
    with torch.no_grad():
        probe = torch.zeros(
            1, *obs_shape, dtype=torch.uint8, device=next(encoder.parameters()).device
        )
        local_dim = int(encoder.feature_map(probe).shape[1])
    action_dim = cfg.n_actions or max(1, int(math.prod(action_shape)))
    return InfoMax(cfg, int(encoder.repr_dim), local_dim, action_dim)
