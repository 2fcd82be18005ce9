"""DeepMind Control Suite as a Gymnasium env, from pixels or states (docs/methods/envs.md).

Protocol (PlaNet benchmark as used by SAC-AE, CURL, RAD, DrQ): 84x84 RGB from camera 0 (quadruped
2), 3 stacked frames, per-task action repeat, 1,000-frame episodes that end by time limit
(truncation).
``dm_control`` is imported only when an env is built, so configs load without it.
"""

from __future__ import annotations

import difflib
import os
from dataclasses import dataclass
from typing import Any, Literal

import gymnasium
import numpy as np
from gymnasium import spaces

from visrep.envs.wrappers import ActionRepeat, finish_env

# PlaNet's per-domain action repeat for pixel control (Hafner et al. 2019, Table 3); others get 2,
# the DrQ-v2 default.
PIXEL_ACTION_REPEAT = {
    "cartpole": 8,
    "reacher": 4,
    "cheetah": 4,
    "finger": 2,
    "walker": 2,
    "ball_in_cup": 4,
}
DEFAULT_PIXEL_ACTION_REPEAT = 2
UNBOUNDED = 1e6  # action bounds beyond this mean "no bound" (lqr), not a range to rescale to
PIXEL_FRAME_STACK = 3
RENDER_INSTALL_HINT = (
    "install an OpenGL backend (e.g. `apt-get install libegl1 libosmesa6`) and/or set MUJOCO_GL "
    "(egl for headless GPU/Mesa, osmesa for pure software); `visrep doctor` checks the setup"
)


@dataclass(frozen=True)
class DMCConfig:
    """A DMC task. ``0`` / ``-1`` mean "the protocol default", resolved at build time."""

    name: str = "dmc"
    task: str = "cartpole_swingup"  # <domain>_<task> from dm_control.suite.ALL_TASKS
    from_pixels: bool = True
    size: int = 84  # square render size in pixels
    camera: int = -1  # -1: camera 0, quadruped 2
    frame_stack: int = 0  # 0: 3 for pixels, 1 for states (state SAC stacks nothing)
    action_repeat: int = 0  # 0: PIXEL_ACTION_REPEAT for pixels, 1 for states
    render: Literal["standard", "fast"] = "standard"  # fast: no shadows or reflections
    # depth: one uint8 channel per frame, the camera's depth clipped to depth_max metres and scaled to
    # 0..255 (the task-adaptation report "tried depth maps" for humanoid; it names no scale)
    observation: Literal["rgb", "depth"] = "rgb"
    depth_max: float = 10.0

    def __post_init__(self) -> None:
        if "_" not in self.task:
            raise ValueError(
                f"task={self.task!r} must look like <domain>_<task>, e.g. cartpole_swingup"
            )
        if self.size <= 0:
            raise ValueError(f"size={self.size} must be a positive number of pixels")
        if self.camera < -1:
            raise ValueError(
                f"camera={self.camera} must be a camera id >= 0, or -1 for the default"
            )
        if self.frame_stack < 0:
            raise ValueError(f"frame_stack={self.frame_stack} must be >= 1, or 0 for the default")
        if self.action_repeat < 0:
            raise ValueError(
                f"action_repeat={self.action_repeat} must be >= 1, or 0 for the default"
            )
        if self.depth_max <= 0:
            raise ValueError(f"depth_max={self.depth_max} must be a positive distance in metres")


def default_action_repeat(task: str, from_pixels: bool) -> int:
    """PlaNet action repeat for pixel tasks (``cartpole_swingup`` -> 8), 1 for states."""
    if not from_pixels:
        return 1
    for domain, repeat in PIXEL_ACTION_REPEAT.items():
        if task.startswith(domain + "_"):
            return repeat
    return DEFAULT_PIXEL_ACTION_REPEAT


def resolved(cfg: DMCConfig) -> dict[str, int]:
    """The ``camera``, ``frame_stack`` and ``action_repeat`` a config builds with."""
    domain = cfg.task.split("_", 1)[0]
    return {
        "camera": cfg.camera if cfg.camera >= 0 else (2 if domain == "quadruped" else 0),
        "frame_stack": cfg.frame_stack or (PIXEL_FRAME_STACK if cfg.from_pixels else 1),
        "action_repeat": cfg.action_repeat or default_action_repeat(cfg.task, cfg.from_pixels),
    }


def make_dmc(cfg: DMCConfig, seed: int) -> gymnasium.Env:
    """Build a DMC env honouring the env contract.

    Args:
        cfg: the task and its options.
        seed: seeds the task's initial-state RNG and ``action_space.sample()``.

    Returns:
        An env with actions ``float32 (A,)`` in ``[-1, 1]`` and observations
        ``uint8 (3*S, size, size)`` (pixels, oldest frame first) or ``float32 (S*D,)`` (states);
        ``info["frames"]`` is the number of physics steps taken by each agent step.
    """
    domain, task = split_task(cfg.task)
    facts = resolved(cfg)
    env: gymnasium.Env = DMCEnv(domain, task, seed, cfg.size, facts["camera"], cfg.render == "fast",
                                depth_max=cfg.depth_max if cfg.observation == "depth" else 0.0)
    if cfg.from_pixels:
        env.unwrapped.render()  # fail at build time, not mid-run, if OpenGL is missing
    env = ActionRepeat(env, facts["action_repeat"])
    if cfg.from_pixels:
        # after the repeat: render once per agent step, not once per physics step
        env = RenderObservation(env)
    return finish_env(env, facts["frame_stack"], facts["action_repeat"], seed)


def split_task(name: str) -> tuple[str, str]:
    """``"ball_in_cup_catch" -> ("ball_in_cup", "catch")``; an unknown name lists close matches."""
    suite = import_suite()
    tasks = {f"{domain}_{task}": (domain, task) for domain, task in suite.ALL_TASKS}
    if name in tasks:
        return tasks[name]
    close = difflib.get_close_matches(name, list(tasks), n=3, cutoff=0.5)
    hint = f"; did you mean {', '.join(close)}?" if close else ""
    raise ValueError(f"unknown DMC task '{name}'{hint} (tasks: dm_control.suite.ALL_TASKS)")


def import_suite() -> Any:
    """Import ``dm_control.suite``, choosing the EGL backend unless MUJOCO_GL is already set."""
    # MuJoCo reads MUJOCO_GL once, when it is first imported: set it before any import
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        from dm_control import suite
    except ImportError as err:
        raise ImportError(f"DMC support needs: pip install 'visrep[dmc]' ({err})") from err
    return suite


class DMCEnv(gymnasium.Env):
    """One dm_control task: one physics step per ``step``, flattened state observations.

    Actions in ``[-1, 1]`` are clipped and rescaled to the task's bounds. The dm_control episode end
    with discount 1 is a time limit (``truncated``); discount 0 is a true terminal (``terminated``).
    ``render()`` draws the current state as ``uint8 (size, size, 3)`` with one reused renderer.
    """

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, domain: str, task: str, seed: int, size: int, camera: int, fast: bool,
                 depth_max: float = 0.0):
        suite = import_suite()
        self.render_mode = "rgb_array"
        self._env = suite.load(domain, task, task_kwargs={"random": seed})
        self._size, self._camera, self._fast = size, camera, fast
        self._depth_max = float(depth_max)  # > 0: render() gives depth, (size, size, 1) uint8
        self._renderer: Any = None
        spec = self._env.action_spec()
        self._low = np.broadcast_to(spec.minimum, spec.shape).astype(np.float64)
        self._high = np.broadcast_to(spec.maximum, spec.shape).astype(np.float64)
        if np.any(np.abs(self._low) > UNBOUNDED) or np.any(np.abs(self._high) > UNBOUNDED):
            # lqr declares +-1e10 ("unbounded"): rescaling [-1, 1] to that is useless; pass through
            self._low, self._high = -np.ones(spec.shape), np.ones(spec.shape)
        self.action_space = spaces.Box(-1.0, 1.0, spec.shape, np.float32)
        dim = sum(int(np.prod(s.shape)) for s in self._env.observation_spec().values())
        self.observation_space = spaces.Box(-np.inf, np.inf, (dim,), np.float32)

    def reset(
        self, *, seed: int | None = None, options: dict | None = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        if seed is not None:
            # the task draws initial states from this RandomState (dm_control task_kwargs random)
            self._env.task.random.seed(seed)
        timestep = self._env.reset()
        return self._flatten(timestep.observation), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        unit = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        timestep = self._env.step(self._low + (unit + 1.0) * 0.5 * (self._high - self._low))
        # timeouts are not terminals: bootstrap through truncation (Pardo et al. 2018; SB3 #284)
        terminated = timestep.last() and timestep.discount == 0.0
        truncated = timestep.last() and not terminated
        return (
            self._flatten(timestep.observation),
            float(timestep.reward),
            terminated,
            truncated,
            {},
        )

    def render(self) -> np.ndarray:
        """The current frame, ``uint8 (size, size, 3)`` RGB, or with depth on ``uint8 (size, size, 1)``:
        metres from the camera, clipped to ``depth_max``, scaled to 0..255 (near is dark)."""
        import mujoco

        if self._renderer is None:
            self._renderer = self._make_renderer()
            if self._depth_max > 0:
                self._renderer.enable_depth_rendering()
        self._renderer.update_scene(self._env.physics.data.ptr, camera=self._camera)
        if self._fast:
            # shadows and reflections are most of the software rasteriser's cost (~7x at 84x84)
            self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        frame = self._renderer.render()
        if self._depth_max > 0:
            scaled = np.clip(frame / self._depth_max, 0.0, 1.0) * 255.0
            return np.rint(scaled).astype(np.uint8)[:, :, None]
        return frame

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self._env.close()

    def _make_renderer(self) -> Any:
        import mujoco

        model = self._env.physics.model.ptr
        # the offscreen buffer must hold the frame; suite models default to 640x480
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, self._size)
        model.vis.global_.offheight = max(model.vis.global_.offheight, self._size)
        backend = os.environ.get("MUJOCO_GL", "")
        try:
            # one mujoco.Renderer reused for the episode: ~15% faster than physics.render at
            # standard visuals and ~1.8x faster with shadows and reflections off (docs page)
            return mujoco.Renderer(model, self._size, self._size)
        except (ImportError, OSError, RuntimeError, AttributeError, mujoco.FatalError) as err:
            raise RuntimeError(
                f"MuJoCo rendering failed (MUJOCO_GL={backend!r}): {err}; {RENDER_INSTALL_HINT}"
            ) from err

    @staticmethod
    def _flatten(observation: dict[str, np.ndarray]) -> np.ndarray:
        return np.concatenate([np.asarray(v, np.float32).ravel() for v in observation.values()])


class RenderObservation(gymnasium.ObservationWrapper):
    """Replace the observation by the rendered frame ``uint8 (3, size, size)``, kept for video."""

    def __init__(self, env: gymnasium.Env):
        super().__init__(env)
        size = env.unwrapped._size
        channels = 1 if getattr(env.unwrapped, "_depth_max", 0.0) > 0 else 3
        self.observation_space = spaces.Box(0, 255, (channels, size, size), np.uint8)
        self._frame: np.ndarray | None = None

    def observation(self, observation: np.ndarray) -> np.ndarray:
        self._frame = self.env.render()
        return np.ascontiguousarray(self._frame.transpose(2, 0, 1))

    def render(self) -> np.ndarray:
        """The latest observed frame ``uint8 (size, size, 3)``, without drawing it again."""
        frame = self._frame.copy() if self._frame is not None else self.env.render()
        return np.repeat(frame, 3, axis=2) if frame.shape[2] == 1 else frame  # depth shown as grey
