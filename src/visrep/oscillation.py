"""The oscillation indicator of the AIC study (docs/methods/aic_objectives.md; Sec. 1, Fig. 1b).

Indicator over T updates: (sum_t ||g_t||) / ||sum_t g_t||, g_t the gradient of the last conv layer's
weight at update t. It is 1 when every gradient points the same way and grows as they cancel.

Estimator: non-overlapping windows. A sliding window would have to subtract each gradient as it
leaves, i.e. keep T gradient copies; instead the meter keeps one running vector sum and one running
norm sum over the current block of T updates and, when the block is full, turns them into the value
and starts the next block. Memory: one gradient-sized float32 vector; cost: one add and one norm per
update. ``value()`` is the last *completed* block's indicator (None before the first), so a logged
curve is a step function that changes every T updates.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
from torch import Tensor, nn

from visrep.errors import ConfigError


class OscillationMeter:
    """Sum of gradient norms over the norm of the gradient sum, per block of ``window`` updates."""

    def __init__(self, window: int):
        if window < 1:
            raise ConfigError(f"oscillation window={window} must be >= 1 updates; use e.g. 100")
        self.window = window
        self._sum: Tensor | None = None
        self._norms = 0.0
        self._count = 0
        self._value: float | None = None

    def update(self, grad: Tensor) -> None:
        """Add one update's gradient (any shape and dtype; accumulated in float32)."""
        g = grad.detach().reshape(-1).float()
        if self._sum is None or self._sum.shape != g.shape or self._sum.device != g.device:
            self._sum = torch.zeros_like(g)
        self._sum += g
        self._norms += float(g.norm())
        self._count += 1
        if self._count == self.window:
            self._value = _ratio(self._norms, float(self._sum.norm()))
            self._sum.zero_()
            self._norms, self._count = 0.0, 0

    def value(self) -> float | None:
        """The last completed block's indicator; None before one is complete or when its gradients
        were all zero (a frozen layer: nothing oscillates, nothing moves)."""
        return self._value


def _ratio(norm_sum: float, sum_norm: float) -> float | None:
    if norm_sum == 0.0:
        return None
    return norm_sum / sum_norm if sum_norm > 0.0 else math.inf


def last_conv_weight(encoder: nn.Module) -> nn.Parameter:
    """The weight of the last ``nn.Conv2d`` registered in ``encoder`` (its last conv layer in forward
    order for the sequential conv trunks and the ResNet / VGG stacks). For AIC pass the online encoder."""
    convs = [m for m in encoder.modules() if isinstance(m, nn.Conv2d)]
    if not convs:
        raise ConfigError(
            f"{type(encoder).__name__} has no Conv2d layer for the oscillation indicator; "
            "use a pixel encoder or turn it off"
        )
    return convs[-1].weight


def oscillation_hook(encoder: nn.Module, window: int) -> Callable[[], dict[str, float]]:
    """A callable for an agent or loop to call after backward (before the optimizer step): it feeds
    the last conv weight's current ``.grad`` to an ``OscillationMeter`` and returns
    ``{"diagnostics/oscillation": value}`` once a block is complete ({} before, or with no grad)."""
    weight, meter = last_conv_weight(encoder), OscillationMeter(window)

    def hook() -> dict[str, float]:
        if weight.grad is not None:
            meter.update(weight.grad)
        value = meter.value()
        return {} if value is None else {"diagnostics/oscillation": value}

    hook.meter = meter  # type: ignore[attr-defined]  # for tests and reports
    return hook


def attach(encoder: nn.Module, window: int) -> tuple[OscillationMeter, Callable[[], None]] | None:
    """Meter ``encoder``'s last conv weight through a gradient tap (``visrep/taps.py``): every step
    that trains it feeds the gradient (before clipping) to an ``OscillationMeter`` and adds
    ``{"diagnostics/oscillation": value}`` to the step's metrics once a block is complete. Returns
    (the meter, a function that removes the tap), or None when ``window`` is 0 or the encoder has no
    conv layer (state SAC). How the run's instruments attach it: ``train/instruments.Oscillation``."""
    from visrep.taps import tap_gradient

    if window <= 0 or not any(isinstance(m, nn.Conv2d) for m in encoder.modules()):
        return None
    meter = OscillationMeter(window)

    def tap(weight: Tensor) -> dict[str, float]:
        if weight.grad is not None:
            meter.update(weight.grad)
        value = meter.value()
        return {} if value is None else {"diagnostics/oscillation": value}

    return meter, tap_gradient(last_conv_weight(encoder), tap)
