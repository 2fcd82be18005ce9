"""The guarded optimizer step: finite check, zero, backward, (a look at the gradients), clip, step.

One function so that every agent reads a non-finite loss the same way (before ``backward``: no
non-finite gradient ever lands) and clips the same parameters it steps.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor


def trainable_params(optimizers: list) -> list[Tensor]:
    """The parameters of these optimizers (None entries skipped) that take a gradient now (a frozen
    encoder's do not), in order."""
    return [p for opt in optimizers if opt is not None for group in opt.param_groups for p in group["params"]
            if p.requires_grad]


def guarded_step(optimizers: list, loss: Tensor, name: str, where: str, grad_clip: float = 0.0,
                 before_step: Callable[[], None] | None = None) -> None:
    """One step of ``optimizers`` on ``loss``: gradients for their own parameters only (``backward(inputs=)``:
    an actor loss that runs through the critic must not train it); ``before_step`` sees the gradients
    before clipping (the oscillation meter); ``grad_clip`` > 0 clips their global norm."""
    from visrep.errors import check_finite

    check_finite(loss.item(), name, where)
    for opt in optimizers:
        opt.zero_grad(set_to_none=True)
    params = trainable_params(optimizers)
    loss.backward(inputs=params)
    if before_step is not None:
        before_step()
    if grad_clip > 0:
        torch.nn.utils.clip_grad_norm_(params, grad_clip)
    for opt in optimizers:
        opt.step()
