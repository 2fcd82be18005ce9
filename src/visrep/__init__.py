"""visrep: state representation learning for visual RL and visual imitation.

Importing this package imports no simulator and no torch-heavy submodule; see ``visrep.registry``.
"""

__version__ = "0.1.0"
