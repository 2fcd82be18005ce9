"""CarRacing env contract: spaces, dtype, attributes, seeding, discrete mode, shaping isolation."""

from __future__ import annotations

import importlib.util
import sys

import gymnasium
import numpy as np
import pytest
from gymnasium import spaces

from visrep.envs.car_racing import BOX2D_HINT, CarRacingConfig, TrainReward, make_car_racing

# the TrainReward tests run on fake inner envs; only the ones building CarRacing need box2d
needs_box2d = pytest.mark.skipif(importlib.util.find_spec("Box2D") is None,
                                 reason="no box2d: pip install 'visrep[box2d]'")


@needs_box2d
def test_spaces_attributes_and_frames_per_step():
    env = make_car_racing(CarRacingConfig(max_episode_frames=64), seed=0)
    assert env.observation_space.shape == (4, 96, 96) and env.observation_space.dtype == np.uint8
    assert env.get_wrapper_attr("frame_stack") == 4 and env.get_wrapper_attr("action_repeat") == 8
    assert env.get_wrapper_attr("env_version").startswith("CarRacing-v3 gymnasium==")
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4, 96, 96) and obs.dtype == np.uint8
    steps, truncated = 0, False
    while not truncated:
        obs, reward, terminated, truncated, info = env.step(np.array([0.0, 0.5, 0.0], np.float32))
        assert info["frames"] == 8 and info["train_reward"] == reward  # no shaping by default
        assert not terminated
        steps += 1
    assert steps == 8  # 64 frames / frame skip 8: the time limit is a truncation
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    env.close()


@needs_box2d
def test_seeding_is_reproducible_and_discrete_option():
    a = make_car_racing(CarRacingConfig(), seed=3).reset(seed=3)[0]
    b = make_car_racing(CarRacingConfig(), seed=3).reset(seed=3)[0]
    np.testing.assert_array_equal(a, b)
    env = make_car_racing(CarRacingConfig(continuous=False, grey=False, frame_stack=2), seed=0)
    assert isinstance(env.action_space, spaces.Discrete) and env.action_space.n == 5
    assert env.observation_space.shape == (6, 96, 96)


class _LeavesField(gymnasium.Env):
    """Two steps of -0.1, then terminates with the -100 of leaving the playfield."""

    observation_space = spaces.Box(0, 1, (1,), np.float32)
    action_space = spaces.Box(-1, 1, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        if self.t == 3:
            return np.zeros(1, np.float32), -100.1, True, False, {"lap_finished": False}
        return np.zeros(1, np.float32), -0.1, False, False, {}


def test_shaping_changes_only_the_training_reward():
    env = TrainReward(_LeavesField(), shaping=True, no_progress_steps=0)
    env.reset()
    rewards, train_rewards = [], []
    for _ in range(3):
        _, reward, _, _, info = env.step(np.zeros(1, np.float32))
        rewards.append(reward)
        train_rewards.append(info["train_reward"])
    assert rewards == [-0.1, -0.1, -100.1]  # the returned reward is the raw env reward
    assert train_rewards[:2] == [-0.1, -0.1] and train_rewards[2] == pytest.approx(-0.1)


def test_no_progress_truncation_is_training_only():
    env = TrainReward(_LeavesField(), shaping=False, no_progress_steps=2)
    env.reset()
    env.step(np.zeros(1, np.float32))
    _, _, terminated, truncated, info = env.step(np.zeros(1, np.float32))
    assert truncated and not terminated and info["no_progress"]
    cfg = CarRacingConfig(shaping=True, no_progress_steps=20)
    assert cfg.for_eval().shaping is False and cfg.for_eval().no_progress_steps == 0


def test_missing_box2d_gives_one_line_hint(monkeypatch):
    monkeypatch.setitem(sys.modules, "Box2D", None)  # import of Box2D now raises ImportError
    with pytest.raises(ImportError, match="visrep\\[box2d\\]") as err:
        make_car_racing(CarRacingConfig(), seed=0)
    assert str(err.value) == BOX2D_HINT


class _Scripted(gymnasium.Env):
    """Plays a fixed list of (reward, terminated, info) steps."""

    observation_space = spaces.Box(0, 1, (1,), np.float32)
    action_space = spaces.Box(-1, 1, (1,), np.float32)

    def __init__(self, steps):
        self.steps, self.t = steps, 0

    def reset(self, *, seed=None, options=None):
        return np.zeros(1, np.float32), {}

    def step(self, action):
        reward, terminated, info = self.steps[self.t]
        self.t += 1
        return np.zeros(1, np.float32), reward, terminated, False, info


def test_shaping_keeps_the_reward_of_a_finished_lap():
    # a lap completed: terminated with lap_finished=True is no exit from the playfield, nothing is added
    env = TrainReward(_Scripted([(-0.1, False, {}), (99.9, True, {"lap_finished": True})]), shaping=True,
                      no_progress_steps=0)
    env.reset()
    env.step(np.zeros(1, np.float32))
    _, reward, terminated, _, info = env.step(np.zeros(1, np.float32))
    assert terminated and reward == 99.9 and info["train_reward"] == 99.9


def test_no_progress_window_slides_and_restarts_at_reset():
    steps = [(-0.1, False, {}), (0.5, False, {}), (-0.1, False, {}), (-0.1, False, {}),  # episode 1
             (-0.1, False, {}), (-0.1, False, {}), (-0.1, False, {})]  # episode 2, after a reset
    env = TrainReward(_Scripted(steps), shaping=False, no_progress_steps=3)
    env.reset()
    truncations = [env.step(np.zeros(1, np.float32))[3] for _ in range(4)]
    assert truncations == [False, False, False, False]  # the +0.5 stays in the last-3 window until step 4
    env.reset()  # the window must not carry the last episode's two losses over
    truncations = [env.step(np.zeros(1, np.float32))[3] for _ in range(3)]
    assert truncations == [False, False, True]
