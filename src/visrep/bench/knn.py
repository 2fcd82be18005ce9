"""VINN nearest-neighbour action latency over an index of 50k x 512 embeddings (issue 13, "Performance").

For each metric (L2, L1) and weighting (hard 1-NN, softmin over k = 5): milliseconds per action for
one query (with torch's threads and with one), and actions per second for a batch of queries (L1: at
most ``L1_BATCH``), both on the
search alone (the encoder's pass is the encoder's cost). For reference, a naive L2 1-NN by the matmul
expansion alone (``|a|^2 + |b|^2 - 2ab``: fast but inexact, a demonstration's distance to itself is
not 0), which the policy refines by exact distances on its candidates.
``visrep bench knn [--batch-size 256] [--repeats 5] [--json]``.
"""

from __future__ import annotations

import time

import torch

from visrep.imitation.knn import knn_actions

L1_BATCH = 32  # L1 has no matmul form: every query reads all N x D values, so fewer queries are timed


def _best_seconds(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def run(batch_size: int = 256, repeats: int = 5, rows: int = 50_000, dim: int = 512, action_dim: int = 6,
        seed: int = 0) -> dict:
    """Latency (ms per action, one query) and throughput (actions/s, ``batch_size`` queries) per variant."""
    gen = torch.Generator().manual_seed(seed)
    keys = torch.randn(rows, dim, generator=gen)
    actions = torch.rand(rows, action_dim, generator=gen) * 2 - 1
    key_sq = keys.pow(2).sum(1)  # what KNNPolicy.index keeps
    one, batch = torch.randn(1, dim, generator=gen), torch.randn(batch_size, dim, generator=gen)
    l1_batch = batch[:L1_BATCH]
    result: dict = {"rows": rows, "dim": dim, "batch_size": batch_size, "l1_batch_size": len(l1_batch),
                    "threads": torch.get_num_threads(), "repeats": repeats}
    with torch.no_grad():
        for metric, queries in (("l2", batch), ("l1", l1_batch)):
            for weighting in ("hard", "soft"):
                name = f"{metric}_{weighting}"

                def act(q: torch.Tensor, metric: str = metric, weighting: str = weighting) -> torch.Tensor:
                    return knn_actions(q, keys, actions, metric, weighting, 5, 1.0, key_sq)

                result[f"{name}_ms_per_action"] = 1e3 * _best_seconds(lambda: act(one), repeats)
                seconds = _best_seconds(lambda q=queries: act(q), repeats)
                result[f"{name}_batched_actions_per_s"] = len(queries) / seconds
                threads = torch.get_num_threads()
                torch.set_num_threads(1)  # one query is a chain of small ops: thread sync can cost more than it saves
                try:
                    result[f"{name}_ms_per_action_1thread"] = 1e3 * _best_seconds(lambda: act(one), repeats)
                finally:
                    torch.set_num_threads(threads)

        def matmul_l2() -> torch.Tensor:
            d = torch.cdist(batch, keys, compute_mode="use_mm_for_euclid_dist")
            return actions[d.argmin(dim=1)]

        many = _best_seconds(matmul_l2, repeats)
    result["l2_hard_matmul_batched_actions_per_s"] = batch_size / many
    result["exact_vs_naive_matmul_l2_hard_speed"] = result["l2_hard_batched_actions_per_s"] / result[
        "l2_hard_matmul_batched_actions_per_s"]
    return result
