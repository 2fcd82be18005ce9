"""A tiny, fast, learnable goal-reaching env for tests (numpy only; docs/methods/envs.md).

A point ``p`` in ``[-1, 1]^d`` moves by ``0.25 * a`` per step (clipped to the box); the start and a
goal ``g`` are drawn each episode; the reward ``1 - ||p - g|| / (2 sqrt(d))`` lies in ``[0, 1]``.
From pixels, channel 0 shows ``p`` and channel 1 shows ``g`` as bright blobs, so a small CNN can
learn it in minutes; a scripted ``a = sign(g - p)`` policy scores far above a random one.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium
import numpy as np
from gymnasium import spaces

from visrep.envs.wrappers import ActionRepeat, finish_env

STEP_SCALE = 0.25  # position change per unit action
GOAL_RADIUS = 0.1  # termination distance when terminate_on_goal
GOAL_BONUS = 1.0  # added to the reward of the step that reaches the goal (terminate_on_goal only)
BLOB_SIGMA = 0.15  # blob width in position units ([-1, 1] spans the image)
BACKGROUND = 32  # faint constant in channel 2: a non-zero channel that carries no information


@dataclass(frozen=True)
class FakeConfig:
    name: str = "fake"
    from_pixels: bool = True
    size: int = 16  # square image size in pixels
    frame_stack: int = 2  # applied as given, for pixels and states alike
    action_repeat: int = 1
    action_dim: int = 1  # d: dimensions of p, g and the action
    episode_steps: int = 50  # env frames (action repeat included) before the time limit
    terminate_on_goal: bool = False  # end the episode (terminated) when ||p - g|| < GOAL_RADIUS
    discrete: bool = False  # Discrete(2d + 1) actions: 0 stays, 2i + 1 / 2i + 2 move +1 / -1 along axis i

    def __post_init__(self) -> None:
        if self.size < 4:
            raise ValueError(f"size={self.size} must be >= 4 pixels")
        if self.frame_stack < 1 or self.action_repeat < 1 or self.episode_steps < 1:
            raise ValueError(
                f"frame_stack={self.frame_stack}, action_repeat={self.action_repeat} and "
                f"episode_steps={self.episode_steps} must all be >= 1"
            )
        if self.action_dim < 1:
            raise ValueError(f"action_dim={self.action_dim} must be >= 1")
        if self.from_pixels and self.action_dim > 2:
            raise ValueError(f"action_dim={self.action_dim}: pixels can show at most 2 dimensions")


def make_fake(cfg: FakeConfig, seed: int) -> gymnasium.Env:
    """Build the fake env honouring the env contract.

    Args:
        cfg: the env options.
        seed: seeds the episode RNG (start and goal) and ``action_space.sample()``.

    Returns:
        An env with actions ``float32 (d,)`` in ``[-1, 1]`` and observations
        ``uint8 (3*frame_stack, size, size)`` or ``float32 (frame_stack*2d,)`` (``concat(p, g)``).
    """
    # always wrapped, even for repeat 1, so every step reports info["frames"]
    env = ActionRepeat(FakeEnv(cfg, seed), cfg.action_repeat)
    return finish_env(env, cfg.frame_stack, cfg.action_repeat, seed)


def blob(grid_x: np.ndarray, grid_y: np.ndarray, point: np.ndarray) -> np.ndarray:
    """A Gaussian blob ``uint8 (H, W)`` centred at ``point``, ``(x,)`` or ``(x, y)`` in [-1, 1]."""
    y = point[1] if point.shape[0] > 1 else 0.0  # 1-D points sit on the middle row
    dist2 = (grid_x - point[0]) ** 2 + (grid_y - y) ** 2
    return (255.0 * np.exp(-dist2 / (2 * BLOB_SIGMA**2))).astype(np.uint8)


class FakeEnv(gymnasium.Env):
    """The single-step goal-reaching env; ``make_fake`` adds repeat, stacking and attributes."""

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, cfg: FakeConfig, seed: int):
        self.cfg = cfg
        self.render_mode = "rgb_array"
        d = cfg.action_dim
        if cfg.discrete:
            self.action_space = spaces.Discrete(2 * d + 1)
        else:
            self.action_space = spaces.Box(-1.0, 1.0, (d,), np.float32)
        if cfg.from_pixels:
            self.observation_space = spaces.Box(0, 255, (3, cfg.size, cfg.size), np.uint8)
        else:
            self.observation_space = spaces.Box(-1.0, 1.0, (2 * d,), np.float32)
        axis = np.linspace(-1.0, 1.0, cfg.size)
        self._grid_x, self._grid_y = np.meshgrid(axis, axis)  # rows are y, columns are x
        # deterministic from the factory seed even if reset() is first called without one
        self._np_random, self._np_random_seed = gymnasium.utils.seeding.np_random(seed)
        self._position = np.zeros(d)
        self._goal = np.zeros(d)
        self._steps = 0

    def reset(
        self, *, seed: int | None = None, options: dict | None = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        d = self.cfg.action_dim
        self._position = self.np_random.uniform(-1.0, 1.0, d)
        self._goal = self.np_random.uniform(-1.0, 1.0, d)
        self._steps = 0
        return self._observe(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        unit = self._discrete_move(action) if self.cfg.discrete else \
            np.clip(np.asarray(action, dtype=np.float64).reshape(-1), -1.0, 1.0)
        self._position = np.clip(self._position + STEP_SCALE * unit, -1.0, 1.0)
        self._steps += 1
        distance = float(np.linalg.norm(self._position - self._goal))
        reward = 1.0 - distance / (2.0 * np.sqrt(self.cfg.action_dim))
        terminated = self.cfg.terminate_on_goal and distance < GOAL_RADIUS
        if terminated:
            reward += GOAL_BONUS
        truncated = not terminated and self._steps >= self.cfg.episode_steps
        return self._observe(), reward, terminated, truncated, {"distance": distance}

    def _discrete_move(self, action) -> np.ndarray:
        """Discrete action index -> unit move: 0 none, 2i + 1 -> +e_i, 2i + 2 -> -e_i."""
        index = int(np.asarray(action).reshape(()))
        if not 0 <= index <= 2 * self.cfg.action_dim:
            raise ValueError(f"action {index} is outside Discrete({2 * self.cfg.action_dim + 1})")
        unit = np.zeros(self.cfg.action_dim)
        if index:
            unit[(index - 1) // 2] = 1.0 if index % 2 else -1.0
        return unit

    def render(self) -> np.ndarray:
        """The current frame, ``uint8 (size, size, 3)`` RGB (red: position, green: goal)."""
        return self._frame().transpose(1, 2, 0).copy()

    def _observe(self) -> np.ndarray:
        if self.cfg.from_pixels:
            return self._frame()
        return np.concatenate([self._position, self._goal]).astype(np.float32)

    def _frame(self) -> np.ndarray:
        background = np.full_like(self._grid_x, BACKGROUND, dtype=np.uint8)
        channels = [blob(self._grid_x, self._grid_y, p) for p in (self._position, self._goal)]
        return np.stack([*channels, background])
