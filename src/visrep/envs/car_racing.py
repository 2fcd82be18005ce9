"""Gymnasium CarRacing-v3, grey 96x96, frame skip and stack as in the decoupling study
(docs/methods/ppo.md).

The study used CarRacing-v0 with a frame skip of 8 and a stack of 4 grey frames (appendix).
Gymnasium 1.x only ships v3. Its car physics and its reward formula (-0.1 per frame, +1000/N per
visited tile) are v0's, but the version history lists changes that make the numbers not
interchangeable: v1 changed the track-completion logic, v2 terminates the episode once the lap is
finished, and v3 carries later fixes (Gymnasium's CarRacing page, "Version History"). The env id and
the Gymnasium version are recorded in ``env.get_wrapper_attr("env_version")``.

Training-time reward shaping (off by default) never touches the returned reward: the shaped value is
put in ``info["train_reward"]``, which only the training loop reads; evaluation sums the returned
reward."""

from __future__ import annotations

import dataclasses
from collections import deque
from dataclasses import dataclass
from typing import Any

import gymnasium
import numpy as np

from visrep.envs.wrappers import ActionRepeat, ChannelsFirst, finish_env

ENV_ID = "CarRacing-v3"
BOX2D_HINT = "CarRacing needs: pip install 'visrep[box2d]'"


@dataclass(frozen=True)
class CarRacingConfig:
    """CarRacing options. Defaults: the study's appendix (frame skip 8, image stack 4, grey
    96x96)."""

    name: str = "car_racing"
    continuous: bool = True  # False: Discrete(5) (noop, left, right, gas, brake)
    frame_skip: int = 8
    frame_stack: int = 4
    grey: bool = True
    domain_randomize: bool = False
    lap_complete_percent: float = 0.95
    max_episode_frames: int = 1000  # Gymnasium's TimeLimit for v3 (truncation, not termination)
    # training-only shaping, reported in info["train_reward"] (docs/methods/ppo.md)
    shaping: bool = False  # remove the -100 leaving-the-field penalty from the training reward
    # > 0: truncate a *training* episode after this many agent steps that all lost reward
    no_progress_steps: int = 0

    def __post_init__(self) -> None:
        if self.frame_skip < 1 or self.frame_stack < 1:
            raise ValueError(
                f"env.frame_skip={self.frame_skip} and env.frame_stack={self.frame_stack} "
                "must be >= 1"
            )
        if self.no_progress_steps < 0:
            raise ValueError(f"env.no_progress_steps={self.no_progress_steps} must be >= 0")

    def for_eval(self) -> CarRacingConfig:
        """The same env for evaluation: no training-only shaping and no early truncation."""
        return dataclasses.replace(self, shaping=False, no_progress_steps=0)


class TrainReward(gymnasium.Wrapper):
    """Adds ``info["train_reward"]`` (shaped) and truncates stuck training episodes; reward stays
    raw.

    Shaping (study's public PPO baseline, xtma/pytorch_car_caring): leaving the playfield terminates
    with -100; that penalty is removed from the training reward so that an early exit is not scored
    far below driving slowly. ``no_progress_steps`` ends an episode whose last N agent steps all
    lost reward (car on grass): it is a truncation, so the value target still bootstraps through it.
    """

    def __init__(self, env: gymnasium.Env, shaping: bool, no_progress_steps: int):
        super().__init__(env)
        self.shaping = shaping
        self.no_progress_steps = no_progress_steps
        self._recent: deque[float] = deque(maxlen=max(1, no_progress_steps))

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        self._recent.clear()
        return self.env.reset(**kwargs)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        train_reward = float(reward)
        if self.shaping and terminated and not info.get("lap_finished", False):
            # terminated without finishing the lap: the car left the playfield
            train_reward += 100.0
        if self.no_progress_steps:
            self._recent.append(float(reward))
            if (
                len(self._recent) == self.no_progress_steps
                and max(self._recent) < 0
                and not terminated
            ):
                truncated = True
                info = {**info, "no_progress": True}
        return obs, reward, terminated, truncated, {**info, "train_reward": train_reward}


class EnvVersion(gymnasium.Wrapper):
    """Exposes ``env_version`` (``"CarRacing-v3 gymnasium==X"``) for the run manifest."""

    def __init__(self, env: gymnasium.Env):
        super().__init__(env)
        self.env_version = f"{ENV_ID} gymnasium=={gymnasium.__version__}"


def make_base(cfg: CarRacingConfig, render_mode: str = "rgb_array") -> gymnasium.Env:
    """The raw Gymnasium env (HWC RGB frames); raises a one-line error when box2d is missing."""
    try:
        import Box2D  # noqa: F401 - only to give the install hint before gymnasium's long message
    except ImportError:
        raise ImportError(BOX2D_HINT) from None
    return gymnasium.make(
        ENV_ID,
        continuous=cfg.continuous,
        domain_randomize=cfg.domain_randomize,
        lap_complete_percent=cfg.lap_complete_percent,
        render_mode=render_mode,
        max_episode_steps=cfg.max_episode_frames,
    )


def make_car_racing(cfg: CarRacingConfig, seed: int) -> gymnasium.Env:
    """CarRacing with uint8 (frame_stack * C, 96, 96) observations, C = 1 grey or 3 RGB.

    Args:
        cfg: env options.
        seed: seeds the first ``reset`` (tracks are procedural) and ``action_space.sample()``.

    Returns:
        An env honouring the visrep env contract; ``get_wrapper_attr("action_repeat")`` is the frame
        skip and ``get_wrapper_attr("env_version")`` names the env id and Gymnasium version.
    """
    env = make_base(cfg)
    if cfg.grey:
        env = gymnasium.wrappers.GrayscaleObservation(env, keep_dim=True)
    env = ChannelsFirst(env)
    env = ActionRepeat(env, cfg.frame_skip)
    env = TrainReward(env, cfg.shaping, cfg.no_progress_steps)
    env = EnvVersion(finish_env(env, cfg.frame_stack, cfg.frame_skip, seed))
    env.reset(seed=seed)  # seed the track generator once; later resets continue its stream
    return env
