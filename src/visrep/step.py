"""The guarded optimizer step: finite check, zero, backward, (a look at the gradients), clip, step.

One function so that every agent and every objective (``objectives/step.objective_step``) reads a
non-finite loss the same way (before ``backward``: no non-finite gradient ever lands) and clips the
same parameters it steps. It lives beside ``taps.py``, outside ``agents/`` and ``objectives/``, so
that both can import it; it imports only ``errors`` and ``taps``.

Every step reads the gradient taps (``visrep/taps.py``: how a study instrument such as the
oscillation indicator looks at a gradient without the agent knowing it) between backward and
clipping, and returns their metrics.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from torch import Tensor

from visrep.taps import read_taps


def trainable_params(optimizers: list) -> list[Tensor]:
    """The parameters of these optimizers (None entries skipped) that take a gradient now (a frozen
    encoder's do not), in order."""
    return [p for opt in optimizers if opt is not None for group in opt.param_groups for p in group["params"]
            if p.requires_grad]


def guarded_step(optimizers: list, loss: Tensor, name: str, where: str, grad_clip: float = 0.0,
                 before_step: Callable[[], None] | None = None, clip: str | Sequence = "all",
                 step: Callable[[torch.optim.Optimizer], None] | None = None) -> dict[str, float]:
    """One step of ``optimizers`` (None entries skipped) on ``loss``: gradients for their own
    parameters only (``backward(inputs=)``: an actor loss that runs through the critic must not
    train it); ``before_step`` sees the gradients before clipping (a diagnostic); ``grad_clip`` > 0
    clips the global norm of ``clip``'s parameters: ``"all"`` of them together, ``"each"``
    optimizer's own (SAC, DQN), or a list of the optimizers to clip (PPO clips its policy's, not an
    objective's heads). ``step``: how to step one optimizer (default ``opt.step()``). Returns the
    gradient taps' metrics (``read_taps``)."""
    from visrep.errors import check_finite

    optimizers = [opt for opt in optimizers if opt is not None]
    check_finite(loss.item(), name, where)
    for opt in optimizers:
        opt.zero_grad(set_to_none=True)
    loss.backward(inputs=trainable_params(optimizers))
    taps = read_taps(optimizers)
    if before_step is not None:
        before_step()
    if grad_clip > 0:
        clip_gradients(optimizers, grad_clip, clip)
    for opt in optimizers:
        opt.step() if step is None else step(opt)
    return taps


def clip_gradients(optimizers: list, grad_clip: float, clip: str | Sequence = "all") -> None:
    """``guarded_step``'s clipping rule, for the steps that backward on their own."""
    groups = {"all": [optimizers], "each": [[opt] for opt in optimizers]}.get(clip) if isinstance(clip, str) \
        else [[opt for opt in clip if opt is not None]]
    if groups is None:
        raise ValueError(f"clip={clip!r}: use 'all', 'each' or a list of optimizers")
    for group in groups:
        torch.nn.utils.clip_grad_norm_(trainable_params(group), grad_clip)
