"""Training loops (one per paradigm) and what they share (builders, session, evaluation).

``visrep.train`` is also the Python API's entry point: the package is callable, ``visrep.train(preset,
*overrides, **keywords)`` running ``visrep.api.train`` (the subpackage and the function share the name
``visrep.train``, so the module's class gets a ``__call__``).
"""

import sys
import types


class _CallableModule(types.ModuleType):
    def __call__(self, *args, **kwargs):
        from visrep.api import train

        return train(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
