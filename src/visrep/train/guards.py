"""Stop a run whose losses diverge, before a non-finite model can be checkpointed (``visrep.errors``)."""

from visrep.errors import NonFiniteLoss, check_losses  # noqa: F401 - re-exported
