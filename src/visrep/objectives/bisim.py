"""DBC: deep bisimulation for control (docs/methods/aic_objectives.md; Zhang et al. 2021, Eq. 4 and Alg. 1).

Three losses on the critic's z, one step, as the DBC code's ``BisimAgent.update`` (deep_bisim4control,
agent/bisim_agent.py): bisim_weight * L_bisim + L_transition + L_reward, where
- L_bisim pairs each state with a random other of the batch (a permutation) and regresses their
  latent distance on |r_i - r_j| + discount * W2(P(z_i, a_i), P(z_j, a_j)); the reward and the
  latent model's predictions are constants there (the code runs P under no_grad), so this loss
  shapes the encoder only (``aic_functional.bisim_loss``);
- L_transition = 0.5 (P(z, a) - z')^2 with z' = encoder(next_obs) a constant (``next_h.detach()``);
- L_reward = (R(P(z, a)) - r)^2: the reward head reads the *predicted next* latent (bisim_agent.py).
The latent model is the code's default deterministic one (``transition_model_type=''``), so W2 between
its Diracs is the L2 distance of the means and the Gaussian's log-sigma term is 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from visrep import augment
from visrep.objectives.aic_functional import bisim_loss, deepmdp_terms
from visrep.objectives.base import Objective
from visrep.objectives.dynamics import encode_next, head_mlp
from visrep.types import Batch


@dataclass(frozen=True)
class DBCConfig:
    """Defaults: the DBC code (bisim_coef 0.5, discount 0.99, width 512, decoder_lr 1e-3)."""

    name: str = "dbc"
    bisim_weight: float = 0.5  # bisim_coef
    discount: float = 0.99  # the metric's gamma (the code's agent discount, not the batch's n-step one)
    form: str = "code"  # code: per-dimension smooth-L1 (bisim_agent.py); paper: L1 / W2 norms of Eq. 4
    hidden_dim: int = 512
    next_augment: str = "none"  # a view of next_obs for z'; shift when the agent shifts obs
    augment_pad: int = 4
    lr: float = 1e-3

    def __post_init__(self) -> None:
        if self.form not in ("code", "paper"):
            raise ValueError(f"objective.form={self.form!r}; choose code or paper")
        if not 0.0 <= self.discount < 1.0:
            raise ValueError(f"objective.discount={self.discount} must be in [0, 1)")
        if self.bisim_weight < 0 or self.hidden_dim < 1:
            raise ValueError("objective.bisim_weight must be >= 0 and hidden_dim >= 1")
        if self.next_augment not in augment.SHAPE_KEEPING:
            raise ValueError(
                f"objective.next_augment={self.next_augment!r}; choose one of: {', '.join(augment.SHAPE_KEEPING)}"
            )


class DBC(Objective):
    """Bisimulation metric + latent model losses on the critic's z (one backward with the critic)."""

    def __init__(self, cfg: DBCConfig, repr_dim: int, action_dim: int):
        super().__init__()
        self.cfg, self.lr = cfg, cfg.lr
        self.transition = head_mlp(repr_dim + action_dim, cfg.hidden_dim, repr_dim)
        self.reward = head_mlp(repr_dim, cfg.hidden_dim, 1)  # reads P's prediction
        self.next_view = augment.build(cfg.next_augment, pad=cfg.augment_pad)

    def loss(self, encoder: nn.Module, batch: Batch, z: Tensor | None = None) -> tuple[Tensor, dict[str, float]]:
        if z is None:
            z = encoder(batch.obs)
        next_z = encode_next(encoder, self.next_view(batch.next_obs))
        next_mu = self.transition(torch.cat([z, batch.action.to(z.dtype)], dim=1)).float()
        reward, transition = deepmdp_terms(self.reward(next_mu.to(z.dtype)).float(), batch.reward.float(),
                                           next_mu, next_z)
        perm = torch.randperm(len(z), device=z.device)
        bisim = bisim_loss(z.float(), batch.reward.float(), next_mu.detach(), perm, self.cfg.discount, self.cfg.form)
        loss = self.cfg.bisim_weight * bisim + transition + reward
        return loss, {"dbc/loss": loss.item(), "dbc/bisim": bisim.item(), "dbc/transition": transition.item(),
                      "dbc/reward": reward.item()}


def make_dbc(cfg: DBCConfig, encoder: nn.Module, obs_shape: tuple, action_shape: tuple) -> DBC:
    """The DBC objective for an encoder of width ``encoder.repr_dim`` and Box actions (A,)."""
    if len(action_shape) != 1:
        raise ValueError(f"objective dbc needs Box actions (A,), got action shape {tuple(action_shape)}")
    return DBC(cfg, encoder.repr_dim, int(action_shape[0]))
