"""highway-env from pixels: continuous steering / throttle, an ego-centred top-down camera (docs/methods/envs.md).

The driving task of the AIC study that runs on these machines (the study's CARLA highway needs a
server: ``envs/carla.py``). highway-env (Leurent 2018) is a 2-D traffic simulator; its only view is
top-down, so the "multi-camera-like wide observation" is a wide top-down strip (``wide=true``:
84x420, the CARLA adapter's shape) showing more road ahead and behind, not five first-person cameras.

Frames are rendered by a viewer of our own at the observation size (highway-env's ``EnvViewer``
offscreen, ``SDL_VIDEODRIVER=dummy``), the env itself observing only cheap kinematics; RGB by
default, grey on request. The reward is highway-env's own (speed, right lane, collision, on road),
crashes (and, by default, leaving the road) terminate, the ``duration`` time limit truncates.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from visrep.envs.wrappers import ActionRepeat, ChannelsFirst, finish_env

HIGHWAY_HINT = "highway-env support needs: pip install 'visrep[driving]'"
GREY_WEIGHTS = (0.2989, 0.5870, 0.1140)  # ITU-R 601 luma, as highway-env's GrayscaleObservation


@dataclass(frozen=True)
class HighwayConfig:
    """highway-env options. Defaults: highway-fast-v0 with the CARLA study's 20 other vehicles."""

    name: str = "highway"
    env_id: str = "highway-fast-v0"  # or highway-v0 (15 Hz physics, slower)
    size: int = 84  # image height in pixels
    wide: bool = False  # True: width 5 * size (84x420, the five-camera shape of the study)
    grey: bool = False
    frame_stack: int = 3
    action_repeat: int = 1  # agent actions are repeated this many policy steps
    policy_frequency: int = 5  # highway-env decisions per simulated second (0.2 s each)
    duration: int = 40  # simulated seconds before the time limit (truncation)
    vehicles_count: int = 20
    lanes_count: int = 3
    offroad_terminal: bool = True  # leaving the road ends the episode (continuous steering can do it)
    scaling: float = 2.5  # pixels per metre of the camera
    centering: tuple[float, float] = (0.3, 0.5)  # ego position in the image, fractions of (width, height)

    def __post_init__(self) -> None:
        for key in ("size", "frame_stack", "action_repeat", "policy_frequency", "duration", "lanes_count"):
            if getattr(self, key) < 1:
                raise ValueError(f"env.{key}={getattr(self, key)} must be >= 1")
        if self.vehicles_count < 0 or self.scaling <= 0:
            raise ValueError(f"env.vehicles_count={self.vehicles_count} must be >= 0 and env.scaling="
                             f"{self.scaling} > 0")

    @property
    def width(self) -> int:
        return 5 * self.size if self.wide else self.size


class HighwayPixels(gymnasium.ObservationWrapper):
    """Replace highway-env's observation with an ego-centred RGB (or grey) frame, uint8 (H, W, C)."""

    def __init__(self, env: gymnasium.Env, cfg: HighwayConfig):
        from highway_env.envs.common.graphics import EnvViewer

        super().__init__(env)
        base = env.unwrapped
        viewer_config = {**base.config, "offscreen_rendering": True, "screen_width": cfg.width,
                         "screen_height": cfg.size, "scaling": cfg.scaling,
                         "centering_position": list(cfg.centering)}
        self.viewer = EnvViewer(base, config=viewer_config)
        # highway-env skips all drawing under SDL_VIDEODRIVER=dummy; offscreen surfaces need no display
        self.viewer.enabled = True
        self.grey = cfg.grey
        self.observation_space = spaces.Box(0, 255, (cfg.size, cfg.width, 1 if cfg.grey else 3), np.uint8)

    def observation(self, observation: Any) -> np.ndarray:
        self.viewer.display()
        rgb = self.viewer.get_image()  # (H, W, 3) uint8
        if self.grey:
            return np.dot(rgb[..., :3], GREY_WEIGHTS).clip(0, 255).astype(np.uint8)[..., None]
        return np.ascontiguousarray(rgb[..., :3])

    def close(self) -> None:
        self.viewer.close()
        super().close()


def make_base(cfg: HighwayConfig) -> gymnasium.Env:
    """The highway-env env with continuous actions and kinematics observations; one-line error if missing."""
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # headless pygame
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        import highway_env  # noqa: F401 - registers the env ids
    except ImportError:
        raise ImportError(HIGHWAY_HINT) from None
    config = {
        "observation": {"type": "Kinematics"},  # cheap: the pixels come from HighwayPixels
        "action": {"type": "ContinuousAction", "longitudinal": True, "lateral": True},
        "policy_frequency": cfg.policy_frequency,
        "duration": cfg.duration,
        "vehicles_count": cfg.vehicles_count,
        "lanes_count": cfg.lanes_count,
        "offroad_terminal": cfg.offroad_terminal,
        "offscreen_rendering": True,
    }
    return gymnasium.make(cfg.env_id, render_mode="rgb_array", config=config)


def make_highway(cfg: HighwayConfig, seed: int) -> gymnasium.Env:
    """highway-env with uint8 (frame_stack * C, size, width) observations, C = 3 RGB or 1 grey.

    Args:
        cfg: env options.
        seed: seeds the first ``reset`` (traffic placement) and ``action_space.sample()``.

    Returns:
        An env honouring the visrep env contract: actions float32 (2,) in [-1, 1] (throttle, steering),
        the true highway-env reward, crashes terminate, the time limit truncates.
    """
    env = ChannelsFirst(HighwayPixels(make_base(cfg), cfg))
    env = ActionRepeat(env, cfg.action_repeat)
    env = finish_env(env, cfg.frame_stack, cfg.action_repeat, seed)
    env.reset(seed=seed)
    return env
