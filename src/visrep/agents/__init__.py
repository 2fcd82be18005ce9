"""RL algorithms: they receive a ``Batch`` and return namespaced float metrics; they never log."""
