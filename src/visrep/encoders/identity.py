"""The identity encoder for state vectors (docs/methods/encoders.md): z = obs, no /255, no head.

State-based SAC (the task-adaptation study's state baseline) composes with the same agents this way.
"""

from __future__ import annotations

from dataclasses import dataclass

from torch import nn

from visrep.encoders.base import Encoder


@dataclass(frozen=True)
class IdentityConfig:
    name: str = "identity"
    checkpoint: str = ""  # encoder file from `visrep pretrain` (or its run dir) to load
    freeze: bool = False  # requires_grad False + eval(): the encoder stops learning


class IdentityEncoder(Encoder):
    """``forward(obs float (B, D)) -> obs`` unchanged; trunk_dim = repr_dim = D."""

    def __init__(self, obs_shape: tuple):
        assert len(obs_shape) == 1, f"identity encoder needs (D,) states, got {obs_shape}"
        super().__init__(obs_shape, nn.Identity(), feature_dim=0, layer_norm=False, tanh=False,
                         pixels=False, trunk_dim=int(obs_shape[0]))


def make_identity(cfg: IdentityConfig, obs_shape: tuple) -> IdentityEncoder:
    """Build the identity encoder for ``obs_shape`` (D,)."""
    return IdentityEncoder(obs_shape)
