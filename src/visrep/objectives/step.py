"""``objective_step``: one gradient step of an objective, the step every objective loop shares.

The objective's loss on the raw batch (it builds its own views), every term checked finite
(``visrep.errors.check_losses``) *before* backward, so no NaN gradient reaches a weight, then the one
guarded step every agent takes (``visrep/step.guarded_step``: zero, backward on the optimizers' own
parameters, the gradient taps, optional clipping, step), then ``after_update`` (e.g. a momentum
encoder's EMA). ``visrep pretrain`` calls it; a joint agent's critic step is the same
sequence with its critic loss added (``extra_loss``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import torch
from torch import Tensor, nn

from visrep.errors import check_losses
from visrep.objectives.base import Objective
from visrep.step import guarded_step
from visrep.types import Batch
from visrep.utils import autocast


def objective_step(objective: Objective, encoder: nn.Module, batch: Batch,
                   optimizers: Sequence[torch.optim.Optimizer | None], *, z: Tensor | None = None,
                   extra_loss: Tensor | None = None, weight: float = 1.0, grad_clip: float = 0.0,
                   precision: str = "fp32", name: str = "loss", where: str = "",
                   run_dir: Path | str | None = None, clip_per_optimizer: bool = False,
                   before_step: Callable[[], None] | None = None) -> dict[str, float]:
    """One step on ``loss = extra_loss + weight * objective.loss(encoder, batch, z)``.

    optimizers: every optimizer whose parameters the loss trains (encoder and the objective's heads;
    None entries skipped), zeroed and stepped together. z: the encoder's output on the caller's own
    view, with grad (reuse: one encoder pass), or None: the objective encodes the views it builds.
    extra_loss: a loss of the caller's (a critic's) added before the single backward. grad_clip > 0:
    clip the global norm of all their parameters' gradients (``clip_per_optimizer``: of each optimizer's
    own, as SAC clips). before_step: called between backward and the steps (e.g. a diagnostic that
    reads the raw gradients). The loss runs under bf16 autocast when
    ``precision="bf16"`` on the batch's device. Returns ``{name: loss, **objective metrics}``;
    raises ``NonFiniteLoss`` naming ``where`` (and ``run_dir``'s checkpoints) on a NaN / inf loss.
    """
    with autocast(batch.obs.device, precision):
        objective_loss, metrics = objective.loss(encoder, batch, z=z)
    loss = objective_loss if weight == 1.0 else weight * objective_loss
    if extra_loss is not None:
        loss = extra_loss + loss
    metrics = {name: loss.item(), **metrics}
    check_losses(metrics, where, run_dir)  # every term, naming the run's checkpoints
    metrics.update(guarded_step(list(optimizers), loss, name, where, grad_clip, before_step=before_step,
                                clip="each" if clip_per_optimizer else "all"))
    objective.after_update(encoder)
    return metrics


def objective_state(objective: nn.Module | None, optimizer: torch.optim.Optimizer | None) -> dict:
    """A joint agent's objective entries for its checkpoint: ``objective`` and ``objective_opt`` (``{}``
    for an objective without heads of its own to optimise); nothing without an objective."""
    if objective is None:
        return {}
    return {"objective": objective.state_dict(),
            "objective_opt": optimizer.state_dict() if optimizer is not None else {}}


def load_objective_state(objective: nn.Module | None, optimizer: torch.optim.Optimizer | None,
                         state: dict) -> None:
    """The inverse of ``objective_state``, into the agent's own objective and its optimizer."""
    if objective is None:
        return
    objective.load_state_dict(state["objective"])
    if optimizer is not None:
        optimizer.load_state_dict(state["objective_opt"])
