"""Evaluation: deterministic policy (``eval_mode=True``), true env reward, fixed episode seeds; optionally
also the sampled (training) policy on the same tracks, in a random stream of its own."""

from __future__ import annotations

import random
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch

EPISODE_SALT = 7_919  # evaluation episode i of a run with seed s: episode_seed(s + EPISODE_SALT, i)


def episode_seed(base: int, index: int) -> int:
    """Seed of episode ``index``: reproducible and independent of how the run was interrupted."""
    return (base * 1_000_003 + index) % 2**31


def evaluate(agent, env, episodes: int, seed: int, step: int, video_path: Path | None = None,
             sampled_episodes: int = 0) -> dict:
    """Run ``episodes`` episodes with the policy mean; record the first as mp4 if ``video_path``.

    The eval env's reward is the true reward (a shaped training reward lives in info["train_reward"]).
    Returns return_mean/std/min/max, length_mean and the list of returns; where the env reports
    ``info["survival_steps"]`` (VizDoom: agent steps alive) also survival_mean/std/min/max of its value
    at each episode's end. ``sampled_episodes`` > 0 adds sampled_return_mean/std/min/max: that many
    episodes on the same episode seeds with actions drawn from the policy (``eval_mode=False``), each
    from a seeded random stream that leaves the training's RNGs untouched.
    """
    returns, lengths, survival = [], [], []
    frames: list | None = [] if video_path is not None else None
    for i in range(episodes):
        total, length, info = run_episode(agent, env, episode_seed(seed + EPISODE_SALT, i), step, True,
                                          frames if i == 0 else None)
        returns.append(total)
        lengths.append(length)
        if "survival_steps" in info:
            survival.append(float(info["survival_steps"]))
    if frames:
        write_video(video_path, frames)
    result = {**spread("return", returns), "length_mean": float(np.mean(lengths)), "returns": returns}
    if survival:
        result.update(spread("survival", survival))
    if sampled_episodes > 0:
        sampled = []
        for i in range(sampled_episodes):
            with private_rng(episode_seed(seed + 104_729, i)):  # the agent's draws come from here
                sampled.append(run_episode(agent, env, episode_seed(seed + EPISODE_SALT, i), step, False)[0])
        result.update(spread("sampled_return", sampled))
    return result


def run_episode(agent, env, reset_seed: int, step: int, eval_mode: bool,
                frames: list | None = None) -> tuple[float, int, dict]:
    """One episode from ``env.reset(seed=reset_seed)`` -> (true return, agent steps, last info)."""
    obs, info = env.reset(seed=reset_seed)
    done, total, length = False, 0.0, 0
    while not done:
        if frames is not None:
            frames.append(env.render())
        obs, reward, terminated, truncated, info = env.step(agent.act(obs, step, eval_mode=eval_mode))
        total += float(reward)
        length += 1
        done = terminated or truncated
    return total, length, info


@contextmanager
def private_rng(seed: int) -> Iterator[None]:
    """Seed torch (CPU and CUDA), NumPy and ``random`` for the block, then restore every stream.

    Sampling agents draw from the global torch stream (PPO's Beta, SAC's Gaussian, DQN's epsilon,
    DrQ-v2's noise); their schedules are functions of ``step``, not state. Forking the streams keeps a
    sampled evaluation reproducible and leaves the training run's draws exactly where they were."""
    np_state, py_state = np.random.get_state(), random.getstate()
    devices = list(range(torch.cuda.device_count())) if torch.cuda.is_initialized() else []
    with torch.random.fork_rng(devices=devices):
        torch.manual_seed(seed)
        np.random.seed(seed)
        random.seed(seed)
        try:
            yield
        finally:
            np.random.set_state(np_state)
            random.setstate(py_state)


def spread(name: str, values: list[float]) -> dict[str, float]:
    """``{name}_mean/std/min/max`` of ``values`` (population std, as the study's tables)."""
    v = np.asarray(values, dtype=np.float64)
    return {f"{name}_mean": float(v.mean()), f"{name}_std": float(v.std()), f"{name}_min": float(v.min()),
            f"{name}_max": float(v.max())}


def write_video(path: Path, frames: list[np.ndarray], fps: int = 30) -> None:
    import imageio.v2 as imageio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # macro_block_size=1: imageio-ffmpeg would otherwise silently resize 84x84 to 96x96
    with imageio.get_writer(path, fps=fps, macro_block_size=1) as writer:
        for frame in frames:
            writer.append_data(np.asarray(frame, dtype=np.uint8))
