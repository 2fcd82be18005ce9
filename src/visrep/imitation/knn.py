"""VINN nearest-neighbour policy (docs/methods/imitation.md; Pari et al. 2021, the study's Sec. 4.2.2).

The action for an observation is read from the demonstrations whose embeddings lie nearest to its
embedding: the nearest one's action (``weighting=hard``, 1-NN) or the softmin-weighted mean of the
``k`` nearest (``weighting=soft``, weights ``softmax(-d / temperature)``; VINN: k = 5, temperature 1).
Distances are L1 or L2 and exact (L2 finds candidates by one matmul within its rounding bound, then
ranks them by exact distance), for a batch of queries at once in chunks. Deterministic: among equal
distances the lower dataset index wins, in hard and soft alike.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
from torch import Tensor, nn

from visrep.agents.networks import evaluating
from visrep.errors import ConfigError

CHUNK_ELEMENTS = 1 << 24  # query rows per distance block: at most ~16M distances (64 MiB) at once


@dataclass(frozen=True)
class KNNConfig:
    name: str = "knn"
    metric: Literal["l2", "l1"] = "l2"  # Euclidean or Manhattan distance between embeddings
    weighting: Literal["hard", "soft"] = "soft"  # hard: 1-NN; soft: softmin over the k nearest
    k: int = 5  # neighbours in the softmin (VINN's default); 0: the whole dataset
    temperature: float = 1.0  # softmin temperature: weights exp(-d / temperature)
    batch_size: int = 256  # embedding batch (the index is built once; not a training batch)

    def __post_init__(self) -> None:
        if self.k < 0:
            raise ValueError(f"agent.k={self.k} must be >= 0 (0: every demonstration)")
        if not self.temperature > 0:
            raise ValueError(f"agent.temperature={self.temperature} must be > 0")


def pairwise_distances(query: Tensor, keys: Tensor, metric: str) -> Tensor:
    """query (Q, D), keys (N, D) -> (Q, N) float32 L1 or L2 distances, exact (no |a|^2 + |b|^2 - 2ab)."""
    p = {"l2": 2.0, "l1": 1.0}[metric]
    return torch.cdist(query.float(), keys.float(), p=p, compute_mode="donot_use_mm_for_euclid_dist")


def nearest(distances: Tensor, k: int) -> tuple[Tensor, Tensor]:
    """The ``k`` smallest distances of each row and their indices, ascending; ties: lower index first.

    distances: (Q, N). Returns (Q, k) values and (Q, k) int64 indices (k = 0 or k > N: all N)."""
    n = distances.shape[1]
    if k == 1:  # argmin returns the first minimum: the lowest index among ties
        index = distances.argmin(dim=1, keepdim=True)
        return distances.gather(1, index), index
    values, index = torch.sort(distances, dim=1, stable=True)  # stable: equal distances keep index order
    k = n if k <= 0 else min(k, n)
    return values[:, :k], index[:, :k]


def softmin_weights(distances: Tensor, temperature: float) -> Tensor:
    """(Q, K) distances -> (Q, K) weights ``softmax(-d / temperature)``: each row sums to 1; as the
    temperature falls, all weight goes to the smallest distance (1-NN)."""
    return torch.softmax(-distances / temperature, dim=1)


def search(query: Tensor, keys: Tensor, metric: str, k: int, key_sq: Tensor | None = None) -> tuple[Tensor, Tensor]:
    """The ``k`` nearest keys of each query, exact and deterministic: (Q, k) distances, (Q, k) indices.

    L2 with 0 < k < N takes the fast path: squared distances by one matmul (``|q|^2 + |x|^2 - 2 q.x``),
    whose float32 rounding is bounded by ``tol``; every key within ``2 tol`` of the k-th such value is a
    candidate (a superset of the true k nearest), and the candidates' exact distances decide, ties to the
    lower index. L1 (no matmul form), k = 0 or k >= N: exact distances to every key. ``key_sq``: the keys'
    squared norms (N,), if already known.
    """
    n = keys.shape[0]
    if metric != "l2" or k <= 0 or k >= n:
        return nearest(pairwise_distances(query, keys, metric), k)
    query, keys = query.float(), keys.float()
    key_sq = keys.pow(2).sum(1) if key_sq is None else key_sq
    q_sq = query.pow(2).sum(1, keepdim=True)
    approx = (q_sq + key_sq[None] - 2 * query @ keys.T).clamp_min_(0)  # (Q, N)
    # |float32 error| of each squared distance <= 2 (D + 2) u (|q|^2 + |x|^2), u = 2^-24 (Higham, Sec. 3.1)
    tol = 2 * (keys.shape[1] + 2) * 2.0**-24 * (q_sq + key_sq.max())
    kth = approx.topk(k, dim=1, largest=False).values[:, -1:]
    rows, cols = (approx <= kth + 2 * tol).nonzero(as_tuple=True)  # candidates, sorted by (row, index)
    exact = (keys[cols] - query[rows]).pow(2).sum(1).sqrt()
    # order by (row, exact distance, index): two stable sorts keep the index order among equal distances
    order = torch.sort(exact, stable=True).indices
    order = order[torch.sort(rows[order], stable=True).indices]
    starts = torch.cumsum(torch.bincount(rows, minlength=query.shape[0]), 0) - torch.bincount(
        rows, minlength=query.shape[0])
    take = order[starts[:, None] + torch.arange(k, device=query.device)]  # every row has >= k candidates
    return exact[take], cols[take]


def knn_actions(query: Tensor, keys: Tensor, actions: Tensor, metric: str = "l2", weighting: str = "soft",
                k: int = 5, temperature: float = 1.0, key_sq: Tensor | None = None) -> Tensor:
    """The VINN action for each query embedding.

    query: (Q, D) embeddings; keys: (N, D) demonstration embeddings; actions: (N, A) their actions.
    Returns (Q, A): the nearest demonstration's action (hard) or the softmin-weighted mean of the
    ``k`` nearest (soft). Queries run in chunks so that no more than ``CHUNK_ELEMENTS`` distances exist.
    """
    rows = max(1, CHUNK_ELEMENTS // max(1, keys.shape[0]))
    out = []
    for start in range(0, query.shape[0], rows):
        values, index = search(query[start:start + rows], keys, metric, 1 if weighting == "hard" else k, key_sq)
        if weighting == "hard":
            out.append(actions[index[:, 0]].float())
            continue
        w = softmin_weights(values, temperature)
        out.append(torch.einsum("qk,qka->qa", w, actions[index].float()))
    return torch.cat(out) if out else actions.new_zeros((0, actions.shape[1]))


class KNNPolicy:
    """Nearest neighbour over an index of demonstration embeddings; the agent contract for ``evaluate``.

    ``index(embeddings, actions)`` sets the demonstrations (the loop computes the embeddings once,
    cached); ``state_dict`` holds the index, so ``visrep eval`` needs no dataset.
    """

    trains = False  # no gradient steps: the loop indexes and evaluates

    def __init__(self, cfg: KNNConfig, encoder: nn.Module, obs_shape: tuple, action_space, device: torch.device):
        self.cfg, self.encoder, self.device = cfg, encoder.to(device), device
        self.obs_shape = tuple(obs_shape)
        action_dim = int(np.prod(action_space.shape))
        self.low = torch.as_tensor(action_space.low, dtype=torch.float32, device=device)
        self.high = torch.as_tensor(action_space.high, dtype=torch.float32, device=device)
        self.keys = torch.zeros((0, getattr(encoder, "repr_dim", 0)), device=device)
        self.actions = torch.zeros((0, action_dim), device=device)
        self.key_sq = torch.zeros(0, device=device)

    def index(self, embeddings: np.ndarray | Tensor, actions: np.ndarray | Tensor) -> None:
        """embeddings (N, D) float, actions (N, A): the demonstrations the policy reads from."""
        keys = torch.as_tensor(embeddings, dtype=torch.float32, device=self.device)
        acts = torch.as_tensor(actions, dtype=torch.float32, device=self.device)
        if keys.ndim != 2 or acts.ndim != 2 or keys.shape[0] != acts.shape[0] or acts.shape[1] != self.actions.shape[1]:
            raise ValueError(f"knn index: embeddings {tuple(keys.shape)} and actions {tuple(acts.shape)} must be "
                             f"(N, D) and (N, {self.actions.shape[1]})")
        self.keys, self.actions = keys, acts
        self.key_sq = keys.pow(2).sum(1)  # the L2 fast path's squared norms, once per index

    @torch.no_grad()
    def act_batch(self, obs: np.ndarray | Tensor) -> Tensor:
        """obs (B, *obs_shape) -> (B, A) actions (the batched path the benchmark measures)."""
        if not len(self.keys):
            raise RuntimeError("knn policy has an empty index; call index(embeddings, actions) first")
        with evaluating(self.encoder):
            z = self.encoder(torch.as_tensor(obs, device=self.device))
        c = self.cfg
        action = knn_actions(z, self.keys, self.actions, c.metric, c.weighting, c.k, c.temperature, self.key_sq)
        return torch.maximum(torch.minimum(action, self.high), self.low)

    def act(self, obs: np.ndarray, step: int, eval_mode: bool) -> np.ndarray:
        return self.act_batch(np.asarray(obs)[None])[0].cpu().numpy()

    def parts(self) -> dict[str, nn.Module]:
        return {"encoder": self.encoder}

    def state_dict(self) -> dict:
        return {"encoder": self.encoder.state_dict(), "keys": self.keys.cpu(), "actions": self.actions.cpu()}

    def load_state_dict(self, state: dict) -> None:
        self.encoder.load_state_dict(state["encoder"])
        self.index(state["keys"], state["actions"])


def make_knn(cfg: KNNConfig, encoder: nn.Module, obs_shape: tuple, action_space, device: torch.device,
             objective=None, precision: str = "fp32", channels_last: bool = False) -> KNNPolicy:
    """The agent factory (``agent.name=knn``); ``objective`` must be none (nothing trains here)."""
    if objective is not None:
        raise ConfigError("agent knn trains nothing: use objective.name=none")
    return KNNPolicy(cfg, encoder, obs_shape, action_space, device)
