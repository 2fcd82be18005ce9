"""Shared Gymnasium wrappers for every visrep env (docs/methods/envs.md).

Each suite builds a base env, then composes the same pieces so that all envs honour the env contract
(docs/ARCHITECTURE.md): ``ActionRepeat`` (sums rewards, reports physics frames), ``ChannelsFirst``
(HWC -> CHW for suites that render HWC), ``stack_frames`` (Gymnasium's ``FrameStackObservation``
folded into the channel axis) and ``EnvAttributes`` (``frame_stack`` / ``action_repeat`` for
``env.get_wrapper_attr``). Gymnasium's own ``ResizeObservation`` and ``GrayscaleObservation`` work
on HWC frames and slot in before ``ChannelsFirst``.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.wrappers import FrameStackObservation


class ActionRepeat(gymnasium.Wrapper):
    """Repeat each agent action ``repeat`` times and sum the rewards (frame skip).

    Stops early when the episode ends inside the repeat, so no step is taken past a terminal or time
    limit. ``info["frames"]`` counts the environment frames (physics steps) this agent step took; an
    inner env that already reports ``"frames"`` is counted through, so repeats nest correctly.
    """

    def __init__(self, env: gymnasium.Env, repeat: int):
        if repeat < 1:
            raise ValueError(f"action repeat must be >= 1, got {repeat}")
        super().__init__(env)
        self.repeat = repeat

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        total_reward, frames = 0.0, 0
        for _ in range(self.repeat):
            obs, reward, terminated, truncated, info = self.env.step(action)
            total_reward += float(reward)
            frames += int(info.get("frames", 1))
            if terminated or truncated:
                break
        info = {**info, "frames": frames}
        return obs, total_reward, terminated, truncated, info


class ChannelsFirst(gymnasium.ObservationWrapper):
    """Transpose image observations ``(H, W, C) -> (C, H, W)``; the encoders expect CHW."""

    def __init__(self, env: gymnasium.Env):
        super().__init__(env)
        space = env.observation_space
        assert isinstance(space, spaces.Box) and len(space.shape) == 3, space
        self.observation_space = spaces.Box(
            low=np.transpose(space.low, (2, 0, 1)),
            high=np.transpose(space.high, (2, 0, 1)),
            dtype=space.dtype,
        )

    def observation(self, observation: np.ndarray) -> np.ndarray:
        # contiguous so that replay buffers copy one flat block per frame
        return np.ascontiguousarray(np.transpose(observation, (2, 0, 1)))


class MergeStack(gymnasium.ObservationWrapper):
    """Fold a leading stack axis into the next one: ``(S, C, ...) -> (S*C, ...)``.

    ``FrameStackObservation`` returns ``(S, C, H, W)`` (or ``(S, D)`` for states); visrep
    observations are ``(S*C, H, W)`` / ``(S*D,)`` with the oldest frame first, as in DrQ and SAC-AE.
    """

    def __init__(self, env: gymnasium.Env):
        super().__init__(env)
        space = env.observation_space
        assert isinstance(space, spaces.Box) and len(space.shape) >= 2, space
        shape = (space.shape[0] * space.shape[1], *space.shape[2:])
        self.observation_space = spaces.Box(
            low=space.low.reshape(shape), high=space.high.reshape(shape), dtype=space.dtype
        )

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return observation.reshape(self.observation_space.shape)


def stack_frames(env: gymnasium.Env, frame_stack: int) -> gymnasium.Env:
    """Stack the last ``frame_stack`` observations along the first axis.

    At reset the first observation is repeated ``frame_stack`` times (``padding_type="reset"``, as
    in DrQ / SAC-AE); the replay buffer relies on this to rebuild stacks from single frames.

    Args:
        env: an env with observations ``(C, H, W)`` or ``(D,)``.
        frame_stack: number of frames, ``>= 1``; 1 returns ``env`` unchanged.

    Returns:
        An env with observations ``(frame_stack*C, H, W)`` or ``(frame_stack*D,)``.
    """
    if frame_stack < 1:
        raise ValueError(f"frame_stack must be >= 1, got {frame_stack}")
    if frame_stack == 1:
        return env
    return MergeStack(FrameStackObservation(env, frame_stack, padding_type="reset"))


class EnvAttributes(gymnasium.Wrapper):
    """Expose the protocol facts every run records: ``frame_stack`` and ``action_repeat`` (ints).

    Read them with ``env.get_wrapper_attr("frame_stack")``; budgets are in frames, so the loop needs
    the action repeat to convert agent steps to frames.
    """

    def __init__(self, env: gymnasium.Env, frame_stack: int, action_repeat: int):
        super().__init__(env)
        self.frame_stack = int(frame_stack)
        self.action_repeat = int(action_repeat)


def finish_env(
    env: gymnasium.Env, frame_stack: int, action_repeat: int, seed: int
) -> gymnasium.Env:
    """Common tail of every factory: stack frames, attach attributes, seed the action space.

    Args:
        env: an env whose observations are single frames ``(C, H, W)`` or states ``(D,)``, with the
            action repeat already applied.
        frame_stack: frames to stack (``>= 1``).
        action_repeat: the repeat applied inside ``env`` (recorded, not applied here).
        seed: seeds ``action_space.sample()`` so random-policy warm-up is reproducible.

    Returns:
        The finished env.
    """
    env = EnvAttributes(stack_frames(env, frame_stack), frame_stack, action_repeat)
    env.action_space.seed(seed)
    return env
