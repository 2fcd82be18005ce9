"""highway-env from pixels: spaces, dtype, the wide view, seeding, truncation, lazy import (docs/methods/envs.md)."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from visrep import config, registry

highway_env = pytest.importorskip("highway_env", reason="needs: pip install 'visrep[driving]'")

from visrep.envs.highway import HighwayConfig, make_highway  # noqa: E402

SMALL = HighwayConfig(vehicles_count=5, duration=3)  # 15 decisions at 5 Hz


def rollout(env, actions, seed):
    obs, _ = env.reset(seed=seed)
    frames, ends = [obs], []
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(action)
        frames.append(obs)
        ends.append((terminated, truncated, reward))
        if terminated or truncated:
            break
    return np.stack(frames), ends


def test_pixels_are_uint8_chw_stacks_with_continuous_steering_and_throttle():
    env = make_highway(SMALL, seed=0)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.shape == obs.shape == (9, 84, 84), obs.shape
    assert obs.dtype == np.uint8 and env.observation_space.dtype == np.uint8, obs.dtype
    assert env.action_space.shape == (2,) and env.action_space.dtype == np.float32
    assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    assert env.get_wrapper_attr("frame_stack") == 3 and env.get_wrapper_attr("action_repeat") == 1
    assert obs.std() > 5, "a blank frame: highway-env drew nothing (SDL dummy driver?)"
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3, frame.shape
    env.close()


def test_the_wide_view_is_84x420_and_grey_has_one_channel_per_frame():
    env = make_highway(dataclasses.replace(SMALL, wide=True, grey=True, frame_stack=2), seed=0)
    obs, _ = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape == (2, 84, 420), obs.shape
    assert obs.dtype == np.uint8
    env.close()


def test_same_seed_same_pixels_other_seed_other_traffic():
    actions = [np.array([0.3, 0.0], np.float32)] * 4
    a, _ = rollout(make_highway(SMALL, seed=0), actions, seed=5)
    b, _ = rollout(make_highway(SMALL, seed=1), actions, seed=5)
    c, _ = rollout(make_highway(SMALL, seed=0), actions, seed=6)
    assert np.array_equal(a, b)
    assert not np.array_equal(a[0], c[0])


def test_the_time_limit_truncates_and_never_terminates():
    env = make_highway(dataclasses.replace(SMALL, vehicles_count=0), seed=0)  # an empty road: no crash
    _, ends = rollout(env, [np.zeros(2, np.float32)] * 50, seed=0)
    assert len(ends) == 15, len(ends)  # duration 3 s at 5 decisions per second
    assert ends[-1][:2] == (False, True) and not any(t for t, _, _ in ends)
    assert all(0.0 <= r <= 1.0 for _, _, r in ends)  # the true highway-env reward, normalised


def test_action_repeat_sums_rewards_and_counts_frames():
    env = make_highway(dataclasses.replace(SMALL, vehicles_count=0, action_repeat=3), seed=0)
    env.reset(seed=0)
    _, reward, _, _, info = env.step(np.zeros(2, np.float32))
    assert info["frames"] == 3 and 0.0 < reward <= 3.0


def test_registry_row_and_a_preset_build_it():
    assert registry.config_class("env", "highway") is HighwayConfig
    cfg = config.load("aic/highway-aic-quick")
    assert cfg.env.name == "highway" and cfg.paradigm == "alternating"


def test_importing_visrep_does_not_import_highway_env():
    code = ("import sys, visrep, visrep.envs, visrep.registry, visrep.train.alternating, visrep.envs.highway; "
            "print('highway_env' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
