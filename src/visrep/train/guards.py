"""Stop a run whose losses diverge, before a non-finite model can be checkpointed."""

from __future__ import annotations

import math
from pathlib import Path


class NonFiniteLoss(FloatingPointError):
    """A loss became NaN / inf (a user error: the CLI prints it as one line)."""


def check_losses(metrics: dict[str, float], where: str, run_dir: Path | str) -> None:
    """Raise ``NonFiniteLoss`` naming the first non-finite ``*loss*`` metric, where it happened and the fix.

    Called after every update, so the newest checkpoint on disk is always from before the divergence.
    """
    for key, value in metrics.items():
        if "loss" in key and not math.isfinite(value):
            raise NonFiniteLoss(
                f"{key} = {value} at {where}: training diverged; the last good checkpoint in "
                f"{Path(run_dir) / 'checkpoints'} is kept; resume it with a lower learning rate, precision=fp32 "
                f"or gradient clipping (agent.grad_clip for SAC, agent.max_grad_norm for PPO)")
