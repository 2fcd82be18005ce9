"""Optimizers and learning-rate schedules a loop selects by name (docs/methods/decoupled.md).

``make_optimizer("adamw", params, lr, weight_decay)`` and ``make_schedule(optimizer, "cosine", total,
warmup)``: a ``LambdaLR`` whose factor is the pure function ``schedule_factor`` of the step, so its
state (the step reached) is all a checkpoint needs to continue bit-exactly.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import torch

from visrep.errors import ConfigError, close_match_hint

OPTIMIZERS = ("adam", "adamw")
SCHEDULES = ("constant", "cosine")


def _check(kind: str, name: str, choices: tuple[str, ...]) -> None:
    if name not in choices:
        raise ConfigError(f"unknown {kind} '{name}'{close_match_hint(name, choices)}; choose one of: "
                          f"{', '.join(choices)}")


def make_optimizer(name: str, params: Iterable[torch.Tensor], lr: float,
                   weight_decay: float = 0.0) -> torch.optim.Optimizer:
    """adam: Adam with L2 weight decay added to the gradient (Kingma & Ba 2015); adamw: Adam with
    decoupled weight decay (Loshchilov & Hutter 2019), the usual choice for SSL pretraining."""
    _check("optimizer", name, OPTIMIZERS)
    if weight_decay < 0:
        raise ConfigError(f"weight_decay={weight_decay} must be >= 0")
    cls = torch.optim.AdamW if name == "adamw" else torch.optim.Adam
    return cls(params, lr=lr, weight_decay=weight_decay)


def schedule_factor(step: int, total: int, warmup: int, schedule: str) -> float:
    """The learning-rate multiplier of step ``step`` (0-based) of ``total``.

    Linear warm-up over the first ``warmup`` steps, (step + 1) / warmup (never 0: every step moves);
    then 1 (constant) or half a cosine from 1 towards 0 over the remaining steps (Loshchilov & Hutter
    2017, SGDR without restarts; BYOL / SimCLR pretraining): 0.5 (1 + cos(pi (step - warmup) /
    (total - warmup))).
    """
    if step < warmup:
        return (step + 1) / warmup
    if schedule == "constant":
        return 1.0
    progress = (step - warmup) / max(1, total - warmup)
    return 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))


def make_schedule(optimizer: torch.optim.Optimizer, schedule: str, total: int,
                  warmup: int = 0) -> torch.optim.lr_scheduler.LambdaLR:
    """``schedule_factor`` as a scheduler: call ``step()`` once after each optimizer step."""
    _check("schedule", schedule, SCHEDULES)
    if warmup < 0 or total < 1:
        raise ConfigError(f"warm-up {warmup} steps must be >= 0 and total {total} steps >= 1")
    return torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda step: schedule_factor(step, total, warmup, schedule))


def load_schedule(scheduler: torch.optim.lr_scheduler.LambdaLR, state: dict | None, step: int) -> None:
    """Continue ``scheduler`` from a checkpoint: its state (or, for a checkpoint written before
    schedules, step ``step``), then the current learning rates recomputed from the factor, so a run
    extended to more steps re-stretches its schedule from the step it reached."""
    if state is not None:
        scheduler.load_state_dict(state)
    else:
        scheduler.last_epoch = step
    for group, base, factor in zip(scheduler.optimizer.param_groups, scheduler.base_lrs, scheduler.lr_lambdas):
        group["lr"] = base * factor(scheduler.last_epoch)
