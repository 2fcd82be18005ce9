"""Expert demonstrations in memory: single frames, states, actions, rewards, episode boundaries.

``Demos`` is what the imitation paradigm trains and indexes on, whatever the file it came from (a
Minari dataset written by ``visrep expert``, ``data/minari_io.py``). Frames are stored once per env
step as ``uint8 (3, H, W)``; the stack a policy sees is assembled when asked (``stacks``), never across
episodes (the first frame of an episode is repeated, as the env's frame stack does after a reset).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from visrep.errors import ConfigError


class DemosError(ConfigError):
    """A malformed or mismatched demonstration set (one line naming the field and the fix)."""


@dataclass
class Demos:
    """N steps of expert data over E episodes.

    frames: uint8 (N, C, H, W), the observation the expert acted on at each step (one frame).
    states: float32 (N, D), the proprioceptive state at the same step.
    actions: float32 (N, A), the expert's action.
    rewards: float32 (N,), the reward that action received.
    episode: int64 (N,), the episode index of each step (non-decreasing, steps of an episode contiguous).
    meta: the dataset card (task, expert, expert_return, episodes, frames, ...).
    """

    frames: np.ndarray
    states: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    episode: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.validate()

    def __len__(self) -> int:
        return int(self.frames.shape[0])

    @property
    def num_episodes(self) -> int:
        return int(len(np.unique(self.episode)))

    def validate(self) -> None:
        n = self.frames.shape[0] if self.frames.ndim else 0
        if self.frames.ndim != 4 or self.frames.dtype != np.uint8:
            raise DemosError(f"demos: frames must be uint8 (N, C, H, W), got {self.frames.dtype} "
                             f"{tuple(self.frames.shape)}")
        for name, ndim in (("states", 2), ("actions", 2), ("rewards", 1), ("episode", 1)):
            value = getattr(self, name)
            if value.ndim != ndim or value.shape[0] != n:
                raise DemosError(f"demos: {name} has shape {tuple(value.shape)}, expected {ndim}-d with {n} rows "
                                 "(one per frame)")
        if n and np.any(np.diff(self.episode) < 0):
            raise DemosError("demos: episode indices must be non-decreasing (each episode's steps contiguous)")
        for name in ("states", "actions", "rewards"):
            if not np.isfinite(getattr(self, name)).all():
                raise DemosError(f"demos: {name} holds NaN or inf")

    def episode_starts(self) -> np.ndarray:
        """int64 (N,): the index of the first step of each step's episode."""
        if not len(self):
            return np.zeros(0, np.int64)
        new = np.r_[True, self.episode[1:] != self.episode[:-1]]
        starts = np.where(new, np.arange(len(self)), 0)
        return np.maximum.accumulate(starts)

    def stack_indices(self, frame_stack: int) -> np.ndarray:
        """int64 (N, S): for each step, the frame indices of its stack, oldest first, clamped to the
        episode's first frame."""
        offsets = np.arange(-(frame_stack - 1), 1)
        idx = np.arange(len(self))[:, None] + offsets[None, :]
        return np.maximum(idx, self.episode_starts()[:, None])

    def stacks(self, frame_stack: int, rows: np.ndarray | None = None) -> np.ndarray:
        """uint8 (len(rows), C * S, H, W): the stacked observations of ``rows`` (default: all steps)."""
        idx = self.stack_indices(frame_stack)
        if rows is not None:
            idx = idx[rows]
        out = self.frames[idx.reshape(-1)]
        return out.reshape(idx.shape[0], frame_stack * self.frames.shape[1], *self.frames.shape[2:])

    def episode_returns(self) -> np.ndarray:
        """float64 (E,): the return of each episode."""
        _, inverse = np.unique(self.episode, return_inverse=True)
        return np.bincount(inverse, weights=self.rewards.astype(np.float64))

    def split_episodes(self, holdout: int) -> tuple[Demos, Demos]:
        """(train, held-out) by whole episodes: the last ``holdout`` episodes are held out."""
        ids = np.unique(self.episode)
        if not 0 < holdout < len(ids):
            raise DemosError(f"demos: cannot hold out {holdout} of {len(ids)} episodes")
        held = np.isin(self.episode, ids[-holdout:])
        return self.select(~held), self.select(held)

    def to_frame_dataset(self, frame_stack: int = 3):
        """The frames as a ``FrameDataset`` (``visrep pretrain``'s input): one frame per demo step,
        so stacks of consecutive steps are the policy's own inputs (``frame_skip`` 1 in step units)."""
        from visrep.data.datasets import FrameDataset

        starts = np.flatnonzero(np.r_[True, self.episode[1:] != self.episode[:-1]]).astype(np.int64)
        meta = {"format": "visrep-frames", "version": 1, "frame_skip": 1, "frame_stack": int(frame_stack),
                "env": self.meta.get("task", ""), "source": f"demos {self.meta.get('hash', '')}".strip()}
        return FrameDataset(self.frames, self.actions.astype(np.float32), self.rewards.astype(np.float32),
                            starts, meta)

    def select(self, mask: np.ndarray) -> Demos:
        return Demos(self.frames[mask], self.states[mask], self.actions[mask], self.rewards[mask],
                     self.episode[mask], dict(self.meta))
