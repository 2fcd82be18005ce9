"""The error types every room may raise, and the helpers that word them; imports nothing of visrep.

Each is a user error the CLI prints as one line naming the cause and the fix (``cli.main``).
"""

from __future__ import annotations

import difflib
import math
import typing
from pathlib import Path


class ConfigError(ValueError):
    """A bad preset, key or value. Its message is one line that names the cause and the fix."""


class CheckpointError(RuntimeError):
    """A missing, damaged or foreign checkpoint."""


class DiskSpaceError(OSError):
    """A write that the free space of its file system cannot hold (checked before, or ENOSPC during it).

    An ``OSError`` with ``errno.ENOSPC``, so code that handles a full disk handles this too; its message
    names the file, the space it needs, what is free and how to go on.
    """

    def __init__(self, path: Path | str, need: int, free: int, after: str = ""):
        import errno

        self.path, self.need, self.free = Path(path), int(need), int(free)
        super().__init__(errno.ENOSPC, f"no space for {path}: it needs ~{mib(need)}, {mib(free)} free{after}; free "
                         "some space (or point runs_dir elsewhere), then resume")

    def __str__(self) -> str:
        return str(self.args[1])


def mib(n: float) -> str:
    """Bytes as a short human size: ``'3.2 GB'``, ``'740 MB'``."""
    return f"{n / 1e9:.1f} GB" if abs(n) >= 1e9 else f"{n / 1e6:.0f} MB"


class NonFiniteLoss(FloatingPointError):
    """A loss became NaN / inf (a user error: the CLI prints it as one line)."""


def close_match_hint(word: str, choices: typing.Iterable[str]) -> str:
    """`` (did you mean 'x'?)`` for the closest of ``choices``, or ``""``."""
    match = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f" (did you mean '{match[0]}'?)" if match else ""


def check_sizes(section: typing.Any, where: str, keys: typing.Iterable[str], minimum: int = 1) -> None:
    """Raise ``ConfigError`` naming ``where.key`` for the first size in ``keys`` below ``minimum``.

    Config dataclasses call it from ``__post_init__`` so a zero or negative size is refused where it is
    set, not as a reshape error deep inside a loop.
    """
    for key in keys:
        value = getattr(section, key)
        if value < minimum:
            raise ConfigError(f"{where}.{key}={value} must be >= {minimum}; pass {where}.{key}=N with N >= {minimum}")


def check_env_step(reward: float, obs: typing.Any, source: str) -> None:
    """Raise ``FloatingPointError`` (one line naming ``source``) when an env step's reward or float
    observation is NaN / inf, before it enters a buffer: a later loss would blame the agent instead."""
    import numpy as np

    obs = np.asarray(obs)
    bad = ("reward", reward) if not math.isfinite(reward) else \
        ("observation", "nan/inf") if obs.dtype.kind == "f" and not np.isfinite(obs).all() else None
    if bad is not None:
        raise FloatingPointError(f"{source} returned a non-finite {bad[0]} ({bad[1]}): fix the env (or wrap it to "
                                 f"clip / replace NaN and inf) before training on it")


def check_finite(value: float, name: str, where: str = "", run_dir: Path | str | None = None) -> None:
    """Raise ``NonFiniteLoss`` when ``value`` is NaN / inf, naming the loss, where, and the fix.

    The one non-finite-loss guard: agents call it on a loss tensor's value before ``backward`` (so no
    non-finite gradient reaches the weights), loops call it on every ``*loss*`` metric after an update
    (so the newest checkpoint on disk is always from before the divergence).
    """
    if math.isfinite(value):
        return
    at = f" at {where}" if where else ""
    kept = (f"the last good checkpoint in {Path(run_dir) / 'checkpoints'} is kept; resume it"
            if run_dir is not None else "retry")
    raise NonFiniteLoss(
        f"non-finite loss: {name} = {value}{at}: training diverged; {kept} with a lower learning rate, precision=fp32 "
        f"or gradient clipping (agent.grad_clip for SAC, agent.max_grad_norm for PPO)")


def check_losses(metrics: dict[str, float], where: str, run_dir: Path | str | None = None) -> None:
    """``check_finite`` on every metric whose name contains ``loss``."""
    for key, value in metrics.items():
        if "loss" in key:
            check_finite(float(value), key, where, run_dir)
