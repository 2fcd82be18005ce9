"""Encoders: pixels (or states) -> features z (B, repr_dim). Contract in ``encoders/base.py``."""

from __future__ import annotations

from typing import Any

from visrep.encoders.base import Encoder, load_local_weights, load_trunk_weights, make_head

__all__ = ["Encoder", "load_local_weights", "load_trunk_weights", "make_encoder", "make_head"]


def make_encoder(cfg: Any, obs_shape: tuple) -> Encoder:
    """Build the encoder named by ``cfg.name`` (a row of ``registry.TABLES["encoder"]``).

    ``obs_shape`` is the runtime observation shape, (C, H, W) for pixels or (D,) for states.
    ``cfg.checkpoint`` (a `visrep pretrain` encoder file or run dir) is loaded and ``cfg.freeze``
    applied here, for every encoder (see ``encoders/pretrained.py``).
    """
    from visrep.encoders.pretrained import build_encoder

    return build_encoder(cfg, tuple(obs_shape))
