"""DeepMDP: reward + latent transition losses (docs/methods/aic_objectives.md; Gelada et al. 2019, Sec. 2).

A reward head R(z, a) and a deterministic latent transition P(z, a) -> z' trained with the encoder:
L = reward_weight * (R - r)^2 + transition_weight * 0.5 (P - z')^2 (``aic_functional.deepmdp_terms``),
in the form of the DBC code's DeepMDP baseline (deep_bisim4control, agent/deepmdp_agent.py), which
the AIC study compares against. The target z' = encoder(next_obs) is a constant (the online encoder
without grad, as that code's ``next_h.detach()``); z is the critic's z with grad, so the encoder learns
a latent space whose reward and dynamics are predictable. Not here: Gelada's Lipschitz gradient
penalty on the heads and the pixel decoder the DBC code adds by default (that is ``sac_aux``).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from visrep import augment
from visrep.objectives.aic_functional import deepmdp_terms
from visrep.objectives.base import Objective
from visrep.objectives.dynamics import encode_next, head_mlp
from visrep.types import Batch


@dataclass(frozen=True)
class DeepMDPConfig:
    """Defaults: the DBC code (transition / reward width 512, decoder_lr 1e-3, both weights 1)."""

    name: str = "deepmdp"
    hidden_dim: int = 512
    reward_weight: float = 1.0
    transition_weight: float = 1.0
    next_augment: str = "none"  # a view of next_obs for z'; shift when the agent shifts obs
    augment_pad: int = 4
    lr: float = 1e-3

    def __post_init__(self) -> None:
        if self.hidden_dim < 1:
            raise ValueError(f"objective.hidden_dim={self.hidden_dim} must be >= 1")
        if self.reward_weight < 0 or self.transition_weight < 0:
            raise ValueError("objective.reward_weight and transition_weight must be >= 0")
        if self.next_augment not in augment.SHAPE_KEEPING:
            raise ValueError(
                f"objective.next_augment={self.next_augment!r}; choose one of: {', '.join(augment.SHAPE_KEEPING)}"
            )


class DeepMDP(Objective):
    """Reward and latent transition losses on the critic's z; z' from ``encode_next``."""

    def __init__(self, cfg: DeepMDPConfig, repr_dim: int, action_dim: int):
        super().__init__()
        self.cfg, self.lr = cfg, cfg.lr
        self.reward = head_mlp(repr_dim + action_dim, cfg.hidden_dim, 1)  # deepmdp_agent: R(h, a)
        self.transition = head_mlp(repr_dim + action_dim, cfg.hidden_dim, repr_dim)
        self.next_view = augment.build(cfg.next_augment, pad=cfg.augment_pad)

    def loss(self, encoder: nn.Module, batch: Batch, z: Tensor | None = None) -> tuple[Tensor, dict[str, float]]:
        if z is None:
            z = encoder(batch.obs)
        next_z = encode_next(encoder, self.next_view(batch.next_obs))
        state_action = torch.cat([z, batch.action.to(z.dtype)], dim=1)
        reward, transition = deepmdp_terms(
            self.reward(state_action).float(), batch.reward.float(), self.transition(state_action).float(), next_z
        )
        loss = self.cfg.reward_weight * reward + self.cfg.transition_weight * transition
        return loss, {"deepmdp/loss": loss.item(), "deepmdp/reward": reward.item(),
                      "deepmdp/transition": transition.item()}


def make_deepmdp(cfg: DeepMDPConfig, encoder: nn.Module, obs_shape: tuple, action_shape: tuple) -> DeepMDP:
    """The DeepMDP objective for an encoder of width ``encoder.repr_dim`` and Box actions (A,)."""
    if len(action_shape) != 1:
        raise ValueError(f"objective deepmdp needs Box actions (A,), got action shape {tuple(action_shape)}")
    return DeepMDP(cfg, encoder.repr_dim, int(action_shape[0]))
