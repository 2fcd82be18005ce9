"""The Objective contract shared by joint training (added to the critic loss) and pretraining.

Docs: docs/methods/views.md. An objective receives the *raw* batch (uint8 pixels as sampled) and
builds the views it needs itself (``augment.build`` for one shape-keeping view, a
``views.ViewPipeline`` pair for self-supervised methods), so the loop never augments for it. ``z``,
when given, is the encoder's output (with grad) on the caller's own view of ``batch.obs`` — a joint
agent's augmented critic input — and an objective whose anchor is that view reuses it: one encoder
pass. An objective owns its heads (decoder, projector, momentum key encoder ...) and its optimizer
for them. The encoder's parameters are *not* in that optimizer: in joint training the agent's critic
optimizer steps the encoder on ``critic_loss + aux_weight * objective_loss``; in ``visrep pretrain``
the loop gives the encoder its own optimizer and runs ``objectives.step.objective_step``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from visrep.types import Batch


class Objective(nn.Module):
    """Base class: ``loss`` must be overridden; ``after_update`` and ``make_optimizer`` have defaults."""

    def loss(self, encoder: nn.Module, batch: Batch, z: Tensor | None = None) -> tuple[Tensor, dict[str, float]]:
        """Loss on the raw ``batch``, from views the objective builds. ``z``: the encoder's output on
        the caller's view of batch.obs, already computed with grad (reuse it: one pass), or None.

        Returns a scalar tensor and namespaced float metrics (``"rae/recon"`` ...).
        """
        raise NotImplementedError

    def after_update(self, encoder: nn.Module) -> None:
        """Called after each optimizer step (e.g. a momentum-encoder EMA). Default: nothing."""

    def make_optimizer(self) -> torch.optim.Optimizer | None:
        """Optimizer over this objective's own parameters (never the encoder's); None if it has none."""
        params = [p for p in self.parameters() if p.requires_grad]
        return torch.optim.Adam(params, lr=getattr(self, "lr", 1e-3)) if params else None


@dataclass(frozen=True)
class NoObjectiveConfig:
    name: str = "none"


def make_none(cfg: NoObjectiveConfig, encoder: nn.Module, obs_shape: tuple, action_shape: tuple) -> None:
    """The ``none`` objective: the agent trains its encoder by the RL loss alone."""
    return None
