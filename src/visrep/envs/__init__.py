"""Gymnasium envs, numpy only (docs/methods/envs.md; contract in docs/ARCHITECTURE.md).

Importing this package imports no simulator: each suite's module loads its simulator only when an
env is built, through ``visrep.registry``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from visrep import registry

if TYPE_CHECKING:
    import gymnasium


def make_env(cfg: Any, seed: int) -> gymnasium.Env:
    """Build the env a config section names (``cfg.name``: ``dmc``, ``fake``, ``car_racing``, ...).

    Args:
        cfg: an env config dataclass (``DMCConfig``, ``FakeConfig``, ...).
        seed: seeds the env's episode RNG and its action space.

    Returns:
        An env with ``uint8 (C*stack, H, W)`` pixel or ``float32 (D,)`` state observations that
        exposes ``get_wrapper_attr("frame_stack")`` and ``get_wrapper_attr("action_repeat")``.
    """
    return registry.factory("env", cfg.name)(cfg, seed)


__all__ = ["make_env"]
