"""ViZDoom health gathering supreme ("medikit", AIC study Sec. 4.3), headless, discrete actions (docs/methods/envs.md).

The agent stands on an acid floor that takes 8 health every 32 tics; medikits (+20 health) and poison
vials appear at random places. Actions (Discrete(4)): 0 move forward, 1 move backward, 2 turn left,
3 turn right. One agent step holds the action for ``action_repeat`` game tics (the frame skip, default
4); the game runs tic by tic without drawing the intermediate tics, so each pickup is seen in the tic it
happens. Observations: the last tic's screen, resized to ``size`` x ``size``, stacked ``frame_stack``
(default 3) times: uint8 (3 * frame_stack, size, size).

Reward. The study prints r_t = 1 - xi3 E_m - xi4 E_v - xi5 E_d with xi3 = xi4 = xi5 = 100, which would
punish picking up a medikit. Its Table 1 (returns up to 4,800 in at most 210 steps) is only reachable if
medikits pay, so the default weights read it as +100 per medikit, -100 per vial, -100 at death and +1 per
agent step alive (``reward: events``). This event reward is the env's true reward here (the task the
study defines and reports); the scenario's own reward (+1 per tic alive, -100 at death) is
``reward: standard`` and is always in ``info["standard_reward"]``.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass

import gymnasium
import numpy as np
from gymnasium import spaces

from visrep.envs.wrappers import finish_env

VIZDOOM_HINT = "ViZDoom support needs: pip install 'visrep[vizdoom]'"
ACTIONS = ("MOVE_FORWARD", "MOVE_BACKWARD", "TURN_LEFT", "TURN_RIGHT")  # one button held per action
REWARDS = ("events", "standard")


@dataclass(frozen=True)
class VizDoomConfig:
    """Defaults: health_gathering_supreme, 84x84 RGB, 3 stacked frames, frame skip 4, the event reward."""

    name: str = "vizdoom"
    scenario: str = "health_gathering_supreme"  # a .cfg in vizdoom.scenarios_path
    size: int = 84
    frame_stack: int = 3
    action_repeat: int = 4  # game tics per agent step (frame skip)
    episode_tics: int = 2100  # the scenario's timeout (truncation), in tics
    screen: str = "RES_160X120"  # the game's render resolution before resizing
    reward: str = "events"  # events | standard
    alive_reward: float = 1.0  # per agent step alive (events)
    medikit_reward: float = 100.0
    vial_reward: float = -100.0
    death_reward: float = -100.0

    def __post_init__(self) -> None:
        for key in ("size", "frame_stack", "action_repeat", "episode_tics"):
            if getattr(self, key) < 1:
                raise ValueError(f"env.{key}={getattr(self, key)} must be >= 1")
        if self.reward not in REWARDS:
            raise ValueError(f"env.reward={self.reward!r}; choose one of: {', '.join(REWARDS)}")


@dataclass(frozen=True)
class Events:
    """What happened during one agent step, read from the game's own variables."""

    medikits: int = 0
    vials: int = 0
    died: bool = False


def tic_events(health: np.ndarray, items: np.ndarray, died: bool) -> Events:
    """Events of one agent step from per-tic game variables.

    health, items: (T + 1,) HEALTH and ITEMCOUNT before the step and after each of its T tics. Acid only
    lowers health and medikits are no ``countitem`` in this scenario, so a rise in health is a medikit;
    a poison vial is a counted item, so each ITEMCOUNT increment is a vial. A medikit in the very tic the
    acid bites at health > 72 can net out to no rise and is then missed (rare; health is capped at 100).
    """
    medikits = int((np.diff(np.asarray(health, dtype=np.float64)) > 0).sum())
    vials = int(max(np.diff(np.asarray(items, dtype=np.float64)).clip(min=0).sum(), 0))
    return Events(medikits, vials, bool(died))


def event_reward(cfg: VizDoomConfig, events: Events) -> float:
    """r_t = alive + w_m E_m + w_v E_v + w_d E_d (the study's Sec. 4.3 reward, weights as configured);
    the alive term is paid on every step but the fatal one."""
    alive = 0.0 if events.died else cfg.alive_reward
    return (alive + cfg.medikit_reward * events.medikits + cfg.vial_reward * events.vials
            + (cfg.death_reward if events.died else 0.0))


def resize(frame: np.ndarray, size: int) -> np.ndarray:
    """(H, W, 3) uint8 -> (size, size, 3) uint8, bilinear with antialiasing (PIL)."""
    from PIL import Image

    return np.asarray(Image.fromarray(frame).resize((size, size), Image.BILINEAR))


class VizDoomEnv(gymnasium.Env):
    """One ViZDoom game; ``make_vizdoom`` adds stacking and the attributes."""

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, cfg: VizDoomConfig, seed: int):
        try:
            import vizdoom
        except ImportError:
            raise ImportError(VIZDOOM_HINT) from None
        self.cfg, self.render_mode = cfg, "rgb_array"
        self._vzd = vizdoom
        game = vizdoom.DoomGame()
        game.load_config(os.path.join(vizdoom.scenarios_path, f"{cfg.scenario}.cfg"))
        game.set_window_visible(False)
        # the engine's settings file, written at init: not into the caller's working directory
        game.set_doom_config_path(os.path.join(tempfile.gettempdir(), "visrep_vizdoom.ini"))
        game.set_mode(vizdoom.Mode.PLAYER)
        game.set_screen_resolution(getattr(vizdoom.ScreenResolution, cfg.screen))
        game.set_screen_format(vizdoom.ScreenFormat.RGB24)
        game.set_available_buttons([getattr(vizdoom.Button, name) for name in ACTIONS])
        game.set_available_game_variables([vizdoom.GameVariable.HEALTH, vizdoom.GameVariable.ITEMCOUNT])
        game.set_episode_timeout(cfg.episode_tics)
        game.set_sound_enabled(False)
        game.set_seed(int(seed) % 2**31)
        game.init()
        self.game = game
        self.action_space = spaces.Discrete(len(ACTIONS))
        self.observation_space = spaces.Box(0, 255, (3, cfg.size, cfg.size), np.uint8)
        self._buttons = np.eye(len(ACTIONS)).tolist()
        self._screen = np.zeros((cfg.size, cfg.size, 3), np.uint8)
        self._steps = 0

    def _variables(self) -> tuple[float, float]:
        variable = self._vzd.GameVariable
        return self.game.get_game_variable(variable.HEALTH), self.game.get_game_variable(variable.ITEMCOUNT)

    def _observe(self) -> np.ndarray:
        state = self.game.get_state()
        if state is not None:  # None once the episode has finished: keep the last frame
            self._screen = resize(state.screen_buffer, self.cfg.size)
        return np.ascontiguousarray(self._screen.transpose(2, 0, 1))

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        if seed is not None:
            self.game.set_seed(int(seed) % 2**31)
        self.game.new_episode()
        self._steps = 0
        return self._observe(), {}

    def step(self, action) -> tuple[np.ndarray, float, bool, bool, dict]:
        index = int(np.asarray(action).reshape(()))
        if not 0 <= index < len(ACTIONS):
            raise ValueError(f"action {index} is outside Discrete({len(ACTIONS)})")
        health, items = self._variables()
        healths, counts, standard, tics = [health], [items], 0.0, 0
        self.game.set_action(self._buttons[index])
        for tic in range(self.cfg.action_repeat):
            self.game.advance_action(1, tic == self.cfg.action_repeat - 1)  # draw only the last tic
            standard += self.game.get_last_reward()
            tics += 1
            health, items = self._variables()
            healths.append(health)
            counts.append(items)
            if self.game.is_episode_finished():
                break
        self._steps += 1
        died = self.game.is_player_dead()
        finished = self.game.is_episode_finished()
        events = tic_events(np.asarray(healths), np.asarray(counts), died)
        reward = event_reward(self.cfg, events) if self.cfg.reward == "events" else standard
        info = {"frames": tics, "standard_reward": standard, "medikits": events.medikits,
                "vials": events.vials, "survival_steps": self._steps,
                "survival_frames": int(self.game.get_episode_time()) - 1}  # tics since new_episode
        # the scenario's timeout is a time limit: truncated, bootstrapped through
        return self._observe(), float(reward), died, finished and not died, info

    def render(self) -> np.ndarray:
        """The frame the agent last saw, uint8 (size, size, 3) RGB."""
        return self._screen.copy()

    def close(self) -> None:
        self.game.close()


def make_vizdoom(cfg: VizDoomConfig, seed: int) -> gymnasium.Env:
    """The medikit env honouring the visrep env contract.

    Args:
        cfg: env options (frame skip inside the game: ``info["frames"]`` counts tics).
        seed: seeds the game (medikit / vial placement) and ``action_space.sample()``.

    Returns:
        An env with Discrete(4) actions and uint8 (3 * frame_stack, size, size) observations; death
        terminates, the scenario's timeout truncates; ``info["survival_steps"]`` (agent steps) and
        ``info["survival_frames"]`` (game tics) count the episode so far.
    """
    return finish_env(VizDoomEnv(cfg, seed), cfg.frame_stack, cfg.action_repeat, seed)
