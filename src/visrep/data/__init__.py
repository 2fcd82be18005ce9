"""visrep.data: replay storage and datasets; never imports agents or objectives."""

from visrep.data.replay import ReplayBuffer, naive_bytes_per_transition

__all__ = ["ReplayBuffer", "naive_bytes_per_transition"]
