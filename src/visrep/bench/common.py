"""What the update benchmarks share: a fixed synthetic replay batch."""

from __future__ import annotations

import torch


def pixel_batch(batch_size: int, obs_shape: tuple, action_dim: int, seed: int = 0):
    """A reproducible uint8 pixel batch whose next observations are its observations shifted by one
    row (consecutive frames, as a replay gives them), actions in [-1, 1], rewards in [0, 1), γ 0.99."""
    from visrep.types import Batch

    g = torch.Generator().manual_seed(seed)
    obs = torch.randint(0, 256, (batch_size + 1, *obs_shape), dtype=torch.uint8, generator=g)
    return Batch(obs=obs[:-1], action=torch.rand(batch_size, action_dim, generator=g) * 2 - 1,
                 reward=torch.rand(batch_size, 1, generator=g), discount=torch.full((batch_size, 1), 0.99),
                 next_obs=obs[1:])


def rate(step, repeats: int, rounds: int, between=None, record: list | None = None) -> float:
    """Calls per second of ``step(i)``: the best of ``rounds`` timings of ``repeats`` calls, after one
    warm-up call; ``between()`` runs before each round (a matmul-peak round under the same load);
    ``record``, if given, receives every round's calls/s (the spread the best is taken from)."""
    import time

    step(0)
    best = 0.0
    for _ in range(rounds):
        if between is not None:
            between()
        start = time.perf_counter()
        for i in range(repeats):
            step(i)
        speed = repeats / (time.perf_counter() - start)
        best = max(best, speed)
        if record is not None:
            record.append(speed)
    return best

