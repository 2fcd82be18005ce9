"""visrep: state representation learning for visual RL and visual imitation.

Importing this package imports no simulator and no torch-heavy submodule; see ``visrep.registry``. The
Python API (``visrep.train``, ``visrep.load``, ``visrep.make_env``, ``visrep.evaluate``) is ``visrep/api.py``.
"""

__version__ = "0.1.0"

__all__ = ["train", "load", "make_env", "evaluate"]
# the registries for code outside the package (visrep/api.py), attributes beside the four above
REGISTRIES = ("register_agent", "register_objective", "register_encoder", "register_env", "register_instrument")


def __getattr__(name: str):
    """``visrep.train`` / ``load`` / ``make_env`` / ``evaluate`` / ``register_*`` (``visrep/api.py``),
    imported on first use so that ``import visrep`` stays light."""
    if name in __all__ or name in REGISTRIES:
        from visrep import api

        return getattr(api, name)
    raise AttributeError(f"module 'visrep' has no attribute {name!r}")
