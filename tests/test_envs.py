"""Envs: spaces, dtypes, seeding, action repeat, truncation, stacking (docs/methods/envs.md)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys

import gymnasium
import numpy as np
import pytest

from visrep.config import ConfigError, build_dataclass
from visrep.envs import make_env
from visrep.envs.dmc import DMCConfig, default_action_repeat, make_dmc, resolved
from visrep.envs.doctor import check_suite, gl_backend
from visrep.envs.fake import FakeConfig, make_fake
from visrep.envs.wrappers import ActionRepeat

needs_dmc = pytest.mark.skipif(
    importlib.util.find_spec("dm_control") is None, reason="no dm_control"
)

# cartpole_swingup at repeat 8: 125 agent steps per episode
SMALL_PIXELS = DMCConfig(size=32, render="fast")
STATES = DMCConfig(from_pixels=False)


def run_episode(env: gymnasium.Env, policy, seed: int) -> tuple[float, bool, bool, int]:
    """Return (return, terminated, truncated, frames) of one episode."""
    obs, _ = env.reset(seed=seed)
    total, frames = 0.0, 0
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(env, obs))
        total += reward
        frames += info["frames"]
        if terminated or truncated:
            return total, terminated, truncated, frames


def random_policy(env: gymnasium.Env, obs: np.ndarray) -> np.ndarray:
    return env.action_space.sample()


def goal_seeking_policy(env: gymnasium.Env, obs: np.ndarray) -> np.ndarray:
    base = env.unwrapped
    return np.sign(base._goal - base._position).astype(np.float32)


def test_importing_envs_imports_no_simulator():
    code = (
        "import sys, visrep.envs, visrep.envs.dmc, visrep.envs.fake, visrep.envs.wrappers, "
        "visrep.envs.doctor; heavy = {'mujoco', 'dm_control', 'Box2D', 'torch'} & "
        "set(sys.modules); assert not heavy, heavy"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@needs_dmc
def test_dmc_pixels_spaces_render_and_time_limit():
    env = make_dmc(SMALL_PIXELS, seed=0)
    assert env.observation_space.shape == (9, 32, 32), env.observation_space
    assert env.observation_space.dtype == np.uint8, env.observation_space.dtype
    assert env.action_space.dtype == np.float32
    assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    assert env.get_wrapper_attr("frame_stack") == 3
    assert env.get_wrapper_attr("action_repeat") == 8
    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.uint8 and obs.shape == (9, 32, 32), (obs.dtype, obs.shape)
    # reset pads the stack with the first frame (FrameStackObservation padding_type="reset")
    np.testing.assert_array_equal(obs[0:3], obs[3:6])
    np.testing.assert_array_equal(obs[3:6], obs[6:9])
    steps = 0
    while True:
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        steps += 1
        assert info["frames"] == 8
        if steps == 1:
            np.testing.assert_array_equal(obs[0:3], obs[3:6])  # still the reset frame
            assert not np.array_equal(obs[3:6], obs[6:9])  # the newest frame moved
        if terminated or truncated:
            break
    # the 1,000-step limit is a time limit: truncated, never terminated
    assert (steps, truncated, terminated) == (125, True, False)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (32, 32, 3), (frame.dtype, frame.shape)
    np.testing.assert_array_equal(frame.transpose(2, 0, 1), obs[6:9])  # render = newest frame
    env.close()


@needs_dmc
def test_humanoid_egocentric_camera_and_depth_observation():
    """The task-adaptation report's humanoid camera (egocentric, id 2) sees another image than camera 0,
    and its depth-map option gives one uint8 channel per frame, near dark, far bright, within 0..255."""
    import dataclasses

    base = DMCConfig(task="humanoid_stand", size=32, render="fast", frame_stack=3, action_repeat=2)
    frames = {}
    for camera in (0, 2):
        env = make_dmc(dataclasses.replace(base, camera=camera), seed=0)
        frames[camera], _ = env.reset(seed=0)
        env.close()
    assert frames[0].shape == frames[2].shape == (9, 32, 32)
    assert np.abs(frames[0].astype(int) - frames[2].astype(int)).mean() > 10
    env = make_dmc(dataclasses.replace(base, camera=2, observation="depth", depth_max=5.0), seed=0)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.shape == obs.shape == (3, 32, 32) and obs.dtype == np.uint8
    obs, *_ = env.step(env.action_space.sample())
    assert obs.min() < obs.max() and env.render().shape == (32, 32, 3)  # a grey frame for videos
    env.close()
    with pytest.raises(ValueError, match="depth_max"):
        DMCConfig(observation="depth", depth_max=0)
    from visrep import config

    assert config.load("transfer/humanoid_stand-svea").env.camera == 2


def test_dmc_pixel_seeding_is_deterministic():
    first = make_dmc(SMALL_PIXELS, seed=3)
    second = make_dmc(SMALL_PIXELS, seed=3)
    np.testing.assert_array_equal(first.reset()[0], second.reset()[0])
    action = np.full(first.action_space.shape, 0.5, np.float32)
    np.testing.assert_array_equal(first.step(action)[0], second.step(action)[0])
    first.close()
    second.close()


@needs_dmc
def test_dmc_states_spaces_seeding_and_truncation():
    env = make_dmc(STATES, seed=1)
    assert env.get_wrapper_attr("frame_stack") == 1
    assert env.get_wrapper_attr("action_repeat") == 1
    obs, _ = env.reset(seed=5)
    assert obs.dtype == np.float32 and obs.shape == (5,), (obs.dtype, obs.shape)  # cartpole
    assert env.observation_space.contains(obs)
    again, _ = env.reset(seed=5)
    np.testing.assert_array_equal(obs, again)
    other, _ = env.reset(seed=6)
    assert not np.array_equal(obs, other)
    _, terminated, truncated, frames = run_episode(env, random_policy, seed=0)
    assert (terminated, truncated, frames) == (False, True, 1000)
    frame = env.render()  # videos work for state runs too
    assert frame.dtype == np.uint8 and frame.shape == (84, 84, 3)
    env.close()


@needs_dmc
def test_dmc_states_stack_only_when_asked():
    env = make_dmc(DMCConfig(from_pixels=False, frame_stack=2, action_repeat=4), seed=0)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (10,), obs.shape
    np.testing.assert_array_equal(obs[:5], obs[5:])
    assert env.step(env.action_space.sample())[4]["frames"] == 4
    env.close()


@pytest.mark.parametrize(
    "task, pixels, repeat",
    [
        ("cartpole_swingup", True, 8),
        ("reacher_easy", True, 4),
        ("cheetah_run", True, 4),
        ("finger_spin", True, 2),
        ("walker_walk", True, 2),
        ("ball_in_cup_catch", True, 4),
        ("quadruped_walk", True, 2),
        ("cartpole_swingup", False, 1),
    ],
)
def test_default_action_repeat_table(task, pixels, repeat):
    assert default_action_repeat(task, pixels) == repeat


def test_resolved_defaults():
    assert resolved(DMCConfig(task="quadruped_walk"))["camera"] == 2
    assert resolved(DMCConfig()) == {"camera": 0, "frame_stack": 3, "action_repeat": 8}
    assert resolved(DMCConfig(frame_stack=1, action_repeat=2)) == {
        "camera": 0,
        "frame_stack": 1,
        "action_repeat": 2,
    }


@needs_dmc
def test_unknown_task_names_close_matches():
    with pytest.raises(ValueError, match="cartpole_swingup"):
        make_dmc(DMCConfig(task="cartpole_swingpu", from_pixels=False), seed=0)


def test_bad_configs_fail_clearly():
    with pytest.raises(ValueError, match="size"):
        DMCConfig(size=0)
    with pytest.raises(ValueError, match="domain"):
        DMCConfig(task="cartpole")
    with pytest.raises(ConfigError, match="fast"):
        build_dataclass(DMCConfig, {"render": "slow"}, "env")
    with pytest.raises(ValueError, match="2 dimensions"):
        FakeConfig(action_dim=3)


@pytest.mark.parametrize("from_pixels", [True, False])
def test_fake_spaces_seeding_and_stacking(from_pixels):
    cfg = FakeConfig(from_pixels=from_pixels, action_dim=2)
    env = make_env(cfg, seed=0)
    shape, dtype = ((6, 16, 16), np.uint8) if from_pixels else ((8,), np.float32)
    obs, _ = env.reset()
    assert obs.shape == shape and obs.dtype == dtype, (obs.shape, obs.dtype)
    assert env.observation_space.contains(obs)
    np.testing.assert_array_equal(obs, make_env(cfg, seed=0).reset()[0])  # factory seed alone
    np.testing.assert_array_equal(env.reset(seed=9)[0], env.reset(seed=9)[0])
    half = shape[0] // 2
    np.testing.assert_array_equal(obs[:half], obs[half:])  # reset pads with the first frame
    assert env.get_wrapper_attr("frame_stack") == 2
    assert env.get_wrapper_attr("action_repeat") == 1
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (16, 16, 3)


def test_fake_is_learnable_and_truncates():
    env = make_fake(FakeConfig(action_repeat=2), seed=0)
    scripted = [run_episode(env, goal_seeking_policy, seed) for seed in range(5)]
    random = [run_episode(env, random_policy, seed) for seed in range(5)]
    for _, terminated, truncated, frames in scripted + random:
        assert (terminated, truncated, frames) == (False, True, 50)
    scripted_return = np.mean([r[0] for r in scripted])
    random_return = np.mean([r[0] for r in random])
    assert scripted_return > random_return + 5.0, (scripted_return, random_return)
    assert scripted_return <= 50.0  # 25 agent steps, each the sum of two rewards in [0, 1]


def test_fake_terminates_on_goal():
    env = make_fake(
        FakeConfig(from_pixels=False, terminate_on_goal=True, episode_steps=1000), seed=0
    )
    _, terminated, truncated, _ = run_episode(env, goal_seeking_policy, seed=1)
    assert (terminated, truncated) == (True, False)


class _Scripted(gymnasium.Env):
    """Rewards 1, 2, 4, 8, ... per physics step; ends (terminated or truncated) after ``length`` steps."""

    observation_space = gymnasium.spaces.Box(0, 100, (1,), np.float32)
    action_space = gymnasium.spaces.Box(-1, 1, (1,), np.float32)

    def __init__(self, length: int, end: str):
        self.length, self.end, self.t = length, end, 0

    def reset(self, *, seed=None, options=None):
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        assert self.t < self.length, "stepped past the end of the episode"
        self.t += 1
        last = self.t == self.length
        obs = np.full(1, self.t, np.float32)
        return obs, float(2 ** (self.t - 1)), last and self.end == "terminated", last and self.end == "truncated", {}


@pytest.mark.parametrize("end", ["terminated", "truncated"])
def test_action_repeat_stops_at_an_end_inside_the_repeat(end):
    env = ActionRepeat(_Scripted(length=7, end=end), repeat=3)  # 7 = 3 + 3 + 1: the end is mid-repeat
    env.reset()
    steps = [env.step(np.zeros(1, np.float32)) for _ in range(3)]
    assert [s[1] for s in steps] == [1 + 2 + 4, 8 + 16 + 32, 64]  # only the rewards seen are summed
    assert [s[4]["frames"] for s in steps] == [3, 3, 1]  # the frames actually stepped
    obs, _, terminated, truncated, _ = steps[-1]
    assert obs[0] == 7 and (terminated, truncated) == (end == "terminated", end == "truncated")
    assert not any(s[2] or s[3] for s in steps[:2])


def test_fake_episode_ending_mid_repeat_counts_its_frames():
    env = make_fake(FakeConfig(from_pixels=False, action_repeat=4, episode_steps=10), seed=0)
    env.reset(seed=0)
    frames = [env.step(np.ones(1, np.float32))[4]["frames"] for _ in range(3)]
    assert frames == [4, 4, 2]  # 10 frames: the time limit falls inside the third repeat
    _, terminated, truncated, total = run_episode(env, goal_seeking_policy, seed=1)
    assert (terminated, truncated, total) == (False, True, 10)


def test_doctor_reports_fake_and_backend():
    row = check_suite("fake")
    assert row["ok"] and "(6, 16, 16)" in row["detail"], row
    assert gl_backend()["suite"] == "MUJOCO_GL"


@needs_dmc
def test_dmc_clips_and_rescales_actions_to_task_bounds():
    env = make_dmc(STATES, seed=0)
    base = env.unwrapped
    env.reset(seed=0)
    sent, physics_step = [], base._env.step

    def record(action):
        sent.append(action.copy())
        return physics_step(np.zeros_like(action))

    base._env.step = record
    base._low, base._high = np.array([0.0]), np.array([2.0])  # pretend the task's range is [0, 2]
    for action in (-1.0, 0.0, 3.0):
        env.step(np.array([action], np.float32))
    np.testing.assert_allclose(np.concatenate(sent), [0.0, 1.0, 2.0])
