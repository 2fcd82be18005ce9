"""On-policy rollout buffer for PPO (docs/methods/ppo.md, "Rollout buffer").

Holds one rollout of ``capacity`` agent steps: the observation the policy saw (uint8 frames, or
float32 features when the encoder is frozen), the action sample, its log-probability under the
behaviour policy, the *training* reward and the episode flags. Next observations are not stored
twice: s_{t+1} is ``obs[t+1]`` except where an episode ended at t (terminated or truncated) and at
the last slot, where the true final observation is kept aside; so the value target bootstraps
through truncation correctly."""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from visrep.errors import check_env_step


class RolloutBuffer:
    """Fixed-size rollout storage; ``add`` per agent step, ``tensors`` for the update, ``reset``
    after.

    Args:
        capacity: agent steps per rollout (the study's "buffer size").
        obs_shape: shape of one stored observation, e.g. (4, 96, 96) frames or (64,) features.
        obs_dtype: numpy dtype of stored observations (uint8 frames, float32 features).
        action_shape: () for a Discrete index, (A,) for a Box sample.
        action_dtype: int64 for Discrete, float32 for Box.
    """

    def __init__(
        self,
        capacity: int,
        obs_shape: tuple,
        obs_dtype: np.dtype | type,
        action_shape: tuple,
        action_dtype: np.dtype | type,
        source: str = "the env",
    ):
        if capacity < 1:
            raise ValueError(f"rollout capacity must be >= 1, got {capacity}")
        self.capacity = int(capacity)
        self.source = source  # named by the non-finite guard in add()
        self.obs = np.zeros((capacity, *obs_shape), dtype=obs_dtype)
        self.action = np.zeros((capacity, *action_shape), dtype=action_dtype)
        self.log_prob = np.zeros(capacity, dtype=np.float32)
        self.reward = np.zeros(capacity, dtype=np.float32)
        self.terminated = np.zeros(capacity, dtype=np.bool_)
        self.ends = np.zeros(capacity, dtype=np.bool_)
        self.final_obs: dict[int, np.ndarray] = {}  # t -> s_{t+1} where the episode ended at t
        self.size = 0

    @property
    def full(self) -> bool:
        return self.size == self.capacity

    def add(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        log_prob: float,
        reward: float,
        terminated: bool,
        truncated: bool,
        next_obs: np.ndarray,
    ) -> None:
        """Store one agent step; ``next_obs`` is kept only at an episode end or in the last slot."""
        assert not self.full, "rollout buffer is full: call reset() after the update"
        check_env_step(float(reward), next_obs, self.source)
        t = self.size
        assert obs.shape == self.obs.shape[1:], (obs.shape, self.obs.shape[1:])
        self.obs[t] = obs
        self.action[t] = action
        self.log_prob[t] = log_prob
        self.reward[t] = reward
        self.terminated[t] = terminated
        self.ends[t] = terminated or truncated
        if self.ends[t] or t == self.capacity - 1:
            self.final_obs[t] = np.array(next_obs, dtype=self.obs.dtype, copy=True)
        self.size += 1

    def next_obs(self) -> np.ndarray:
        """(T, *obs_shape) s_{t+1} for every stored step (assembled, not stored twice)."""
        out = np.empty_like(self.obs[: self.size])
        out[:-1] = self.obs[1 : self.size]
        for t, obs in self.final_obs.items():
            out[t] = obs
        return out

    def tensors(self) -> dict[str, Tensor]:
        """CPU tensors of the stored rollout.

        Returns obs (T, ...), action, log_prob (T,), reward (T,), terminated (T,), ends (T,),
        final_index (K,) int64 and final_obs (K, ...): s_{t+1} of the steps whose next observation
        is
        not ``obs[t+1]`` (episode ends and the last slot).
        """
        n = self.size
        index = sorted(self.final_obs)
        final = (
            np.stack([self.final_obs[t] for t in index])
            if index
            else np.zeros((0, *self.obs.shape[1:]), dtype=self.obs.dtype)
        )
        arrays = {
            "obs": self.obs[:n],
            "action": self.action[:n],
            "log_prob": self.log_prob[:n],
            "reward": self.reward[:n],
            "terminated": self.terminated[:n],
            "ends": self.ends[:n],
            "final_index": np.asarray(index, dtype=np.int64),
            "final_obs": final,
        }
        return {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in arrays.items()}

    def reset(self) -> None:
        self.final_obs.clear()
        self.size = 0

    @property
    def nbytes(self) -> int:
        """Measured bytes held: all arrays at capacity plus the kept final observations."""
        arrays = (self.obs, self.action, self.log_prob, self.reward, self.terminated, self.ends)
        return int(sum(a.nbytes for a in arrays) + sum(o.nbytes for o in self.final_obs.values()))

    @property
    def obs_nbytes(self) -> int:
        """Bytes of the observation storage alone (frames vs features is the study's memory
        claim)."""
        return int(self.obs.nbytes)
