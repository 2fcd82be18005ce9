"""Frame datasets for encoder pretraining (docs/methods/decoupled.md, "Frame datasets").

On disk: one ``.npz`` (``np.savez_compressed``: lossless, loaded with ``allow_pickle=False``)
holding each environment frame once, at the env's own frame rate (frame skip 1), so stacks of any
spacing can be assembled at sample time: spacing 1 for the study's VAE, the RL frame skip for
VAE-Frameskip.

Arrays: ``frames`` uint8 (N, C, H, W); ``actions`` float32 (N, A) or int64 (N,), the action applied
at frame i (held over the agent's frame skip); ``rewards`` float32 (N,), the reward of frame i ->
i+1; ``episode_starts`` int64 (E,), first index of each episode (episodes are contiguous, the first
starts at 0); ``meta``, a 0-d string array with JSON (``format``, ``version``, ``frame_skip``,
``frame_stack``, ``env``, ``source``). The last frame of an episode has no successor; its action and
reward are zero."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from visrep.types import Batch

FORMAT = "visrep-frames"
VERSION = 1
ARRAYS = ("frames", "actions", "rewards", "episode_starts", "meta")


class DatasetError(ValueError):
    """A malformed dataset file; the message is one line naming the file and the problem."""


@dataclass
class FrameDataset:
    frames: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    episode_starts: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        validate(
            self.frames, self.actions, self.rewards, self.episode_starts, self.meta, "<memory>"
        )
        ends = np.append(self.episode_starts[1:], len(self.frames))
        self.episode_ends = ends  # one past the last frame of each episode
        self._episode_of = np.repeat(np.arange(len(ends)), ends - self.episode_starts)
        self._reward_sum = np.concatenate([[0.0], np.cumsum(self.rewards, dtype=np.float64)])

    def __len__(self) -> int:
        return int(len(self.frames))

    @property
    def frame_skip(self) -> int:
        return int(self.meta["frame_skip"])

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez_compressed(
            tmp,
            frames=self.frames,
            actions=self.actions,
            rewards=self.rewards,
            episode_starts=self.episode_starts,
            meta=np.array(json.dumps({"format": FORMAT, "version": VERSION, **self.meta})),
        )
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path: str | Path) -> FrameDataset:
        """Load and validate; raises ``DatasetError`` (one line) on any malformed content."""
        path = Path(path)
        if not path.is_file():
            raise DatasetError(f"dataset {path} not found; write one with `visrep collect`")
        try:
            with np.load(path, allow_pickle=False) as data:
                missing = [k for k in ARRAYS if k not in data.files]
                if missing:
                    raise DatasetError(
                        f"dataset {path} lacks arrays {missing}; expected {list(ARRAYS)}"
                    )
                arrays = {k: data[k] for k in ARRAYS}
        except (OSError, ValueError) as err:
            if isinstance(err, DatasetError):
                raise
            raise DatasetError(f"dataset {path} is not a readable npz file: {err}") from None
        try:
            meta = json.loads(str(arrays["meta"]))
        except json.JSONDecodeError:
            raise DatasetError(f"dataset {path}: 'meta' is not JSON") from None
        validate(
            arrays["frames"],
            arrays["actions"],
            arrays["rewards"],
            arrays["episode_starts"],
            meta,
            str(path),
        )
        return cls(
            arrays["frames"], arrays["actions"], arrays["rewards"], arrays["episode_starts"], meta
        )

    # ------------------------------------------------------------ sampling
    def anchors(self, stack: int, spacing: int, offset: int) -> np.ndarray:
        """Indices t whose stack (t - (stack-1)*spacing .. t) and successor t + offset lie in one
        episode."""
        t = np.arange(len(self))
        episode = self._episode_of
        ok = (t - (stack - 1) * spacing >= self.episode_starts[episode]) & (
            t + offset < self.episode_ends[episode]
        )
        return t[ok]

    def stacks(self, index: np.ndarray, stack: int, spacing: int) -> np.ndarray:
        """(B,) anchors -> uint8 (B, stack*C, H, W), oldest frame first (as the env's frame
        stack)."""
        offsets = np.arange(-(stack - 1) * spacing, 1, spacing)
        frames = self.frames[index[:, None] + offsets[None, :]]  # (B, stack, C, H, W)
        return frames.reshape(len(index), -1, *self.frames.shape[2:])

    def batch(self, index: np.ndarray, stack: int, spacing: int, offset: int) -> Batch:
        """Batch(obs = stack at t, action = action at t, reward = sum over t..t+offset-1,
        discount = 1, next_obs = stack at t + offset); CPU tensors, uint8 pixels."""
        reward = self._reward_sum[index + offset] - self._reward_sum[index]
        return Batch(
            obs=torch.from_numpy(self.stacks(index, stack, spacing)),
            action=torch.from_numpy(self.actions[index]),
            reward=torch.from_numpy(reward.astype(np.float32)).unsqueeze(-1),
            discount=torch.ones(len(index), 1),
            next_obs=torch.from_numpy(self.stacks(index + offset, stack, spacing)),
        )


def validate(
    frames: np.ndarray,
    actions: np.ndarray,
    rewards: np.ndarray,
    starts: np.ndarray,
    meta: dict[str, Any],
    where: str,
) -> None:
    """Check dtypes, shapes, finiteness, lengths and metadata; raise ``DatasetError`` naming the
    fault."""

    def fail(msg: str) -> None:
        raise DatasetError(f"dataset {where}: {msg}")

    if frames.dtype != np.uint8 or frames.ndim != 4:
        fail(f"frames must be uint8 (N, C, H, W), got {frames.dtype} {frames.shape}")
    n = len(frames)
    if n == 0:
        fail("no frames")
    if (
        actions.dtype not in (np.float32, np.int64)
        or len(actions) != n
        or actions.ndim not in (1, 2)
    ):
        fail(
            f"actions must be float32 (N, A) or int64 (N,) with N={n}, "
            f"got {actions.dtype} {actions.shape}"
        )
    if rewards.dtype != np.float32 or rewards.shape != (n,):
        fail(f"rewards must be float32 ({n},), got {rewards.dtype} {rewards.shape}")
    if actions.dtype == np.float32 and not np.isfinite(actions).all():
        fail("actions contain NaN or inf")
    if not np.isfinite(rewards).all():
        fail("rewards contain NaN or inf")
    if starts.dtype != np.int64 or starts.ndim != 1 or len(starts) == 0 or starts[0] != 0:
        fail(f"episode_starts must be int64 (E,) starting at 0, got {starts.dtype} {starts[:3]}")
    if (np.diff(starts) <= 0).any() or starts[-1] >= n:
        fail(f"episode_starts must increase strictly and stay below N={n}")
    skip = meta.get("frame_skip")
    if not isinstance(skip, int) or skip < 1:
        fail(f"meta.frame_skip must be an int >= 1, got {skip!r}")
    if meta.get("format", FORMAT) != FORMAT:
        fail(f"meta.format is {meta.get('format')!r}, expected {FORMAT!r}")


class DatasetWriter:
    """Accumulates whole episodes (frames, actions, rewards) and writes one ``FrameDataset``."""

    def __init__(self, meta: dict[str, Any]):
        self.meta = dict(meta)
        self._frames: list[np.ndarray] = []
        self._actions: list[np.ndarray] = []
        self._rewards: list[np.ndarray] = []

    def add_episode(self, frames: np.ndarray, actions: np.ndarray, rewards: np.ndarray) -> None:
        """frames (T, C, H, W); actions (T, ...) and rewards (T,) with zeros at the last frame."""
        assert len(frames) == len(actions) == len(rewards) and len(frames) > 0, (
            len(frames),
            len(actions),
            len(rewards),
        )
        self._frames.append(np.asarray(frames, np.uint8))
        self._actions.append(np.asarray(actions))
        self._rewards.append(np.asarray(rewards, np.float32))

    @property
    def num_frames(self) -> int:
        return sum(len(f) for f in self._frames)

    def dataset(self) -> FrameDataset:
        lengths = np.array([len(f) for f in self._frames], np.int64)
        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
        actions = np.concatenate(self._actions)
        actions = actions.astype(
            np.int64 if np.issubdtype(actions.dtype, np.integer) else np.float32
        )
        return FrameDataset(
            np.concatenate(self._frames),
            actions,
            np.concatenate(self._rewards),
            starts,
            {**self.meta, "episodes": len(lengths)},
        )
