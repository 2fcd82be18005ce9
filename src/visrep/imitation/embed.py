"""Embeddings of a demonstration set under an encoder, computed once and cached on disk.

The cache key is the dataset's content hash, the encoder's weights hash, its class and the frame
stack, so a changed dataset, a changed encoder or another stack never reads a stale file
(docs/methods/imitation.md, "Embedding cache"). Files are ``<cache_dir>/<key>.npz`` written atomically.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np
import torch
from torch import nn

from visrep.agents.networks import evaluating
from visrep.data.demos import Demos


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/visrep/embeddings`` (default ``~/.cache/visrep/embeddings``)."""
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "visrep" / "embeddings"


def dataset_hash(demos: Demos) -> str:
    """The dataset's content hash: its card's (``meta["hash"]``, ``minari_io.content_hash``) when it
    has one, else sha256 of the frames, actions and episode ids (what an embedding index depends on)."""
    if demos.meta.get("hash"):
        return str(demos.meta["hash"])
    digest = hashlib.sha256()
    for array in (demos.frames, demos.actions, demos.episode):
        digest.update(str((array.dtype, array.shape)).encode())
        digest.update(np.ascontiguousarray(array).data)
    return digest.hexdigest()


def weights_hash(module: nn.Module) -> str:
    """sha256 of a module's state dict (keys, dtypes, shapes and values, in key order)."""
    digest = hashlib.sha256()
    for key, tensor in sorted(module.state_dict().items()):
        value = tensor.detach().cpu().contiguous()
        digest.update(f"{key}:{value.dtype}:{tuple(value.shape)}".encode())
        digest.update(value.reshape(-1).view(torch.uint8).numpy().data if value.numel() else b"")
    return digest.hexdigest()


@torch.no_grad()
def embed(encoder: nn.Module, demos: Demos, frame_stack: int, device: torch.device | str = "cpu",
          batch_size: int = 256) -> np.ndarray:
    """float32 (N, repr_dim): the encoder (eval mode, no grad) on every step's stacked observation."""
    out = []
    with evaluating(encoder):
        for start in range(0, len(demos), batch_size):
            rows = np.arange(start, min(start + batch_size, len(demos)))
            obs = torch.as_tensor(demos.stacks(frame_stack, rows), device=device)
            out.append(encoder(obs).float().cpu().numpy())
    return np.concatenate(out) if out else np.zeros((0, 0), np.float32)


def cached_embeddings(encoder: nn.Module, demos: Demos, frame_stack: int, cache_dir: str | Path = "",
                      device: torch.device | str = "cpu", batch_size: int = 256) -> tuple[np.ndarray, Path]:
    """(embeddings, cache file): read from the cache when the key matches, else computed and written."""
    key = hashlib.sha256(f"{dataset_hash(demos)}:{weights_hash(encoder)}:{type(encoder).__name__}:"
                         f"{frame_stack}".encode()).hexdigest()[:32]
    path = Path(cache_dir or default_cache_dir()) / f"{key}.npz"
    if path.is_file():
        with np.load(path, allow_pickle=False) as data:
            return data["embeddings"], path
    embeddings = embed(encoder, demos, frame_stack, device, batch_size)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, embeddings=embeddings)
    tmp.replace(path)
    return embeddings, path
