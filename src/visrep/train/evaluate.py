"""Evaluation: deterministic policy (``eval_mode=True``), true env reward, fixed episode seeds."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def episode_seed(base: int, index: int) -> int:
    """Seed of episode ``index``: reproducible and independent of how the run was interrupted."""
    return (base * 1_000_003 + index) % 2**31


def evaluate(agent, env, episodes: int, seed: int, step: int, video_path: Path | None = None) -> dict:
    """Run ``episodes`` episodes with the policy mean; record the first as mp4 if ``video_path``.

    The eval env's reward is the true reward (a shaped training reward lives in info["train_reward"]).
    Returns return_mean/std/min/max, length_mean and the list of returns; where the env reports
    ``info["survival_steps"]`` (VizDoom: agent steps alive) also survival_mean/std/min/max of its value
    at each episode's end.
    """
    returns, lengths, frames, survival = [], [], [], []
    for i in range(episodes):
        obs, _ = env.reset(seed=episode_seed(seed + 7_919, i))
        done, total, length = False, 0.0, 0
        while not done:
            if video_path is not None and i == 0:
                frames.append(env.render())
            obs, reward, terminated, truncated, info = env.step(agent.act(obs, step, eval_mode=True))
            total += float(reward)
            length += 1
            done = terminated or truncated
        returns.append(total)
        lengths.append(length)
        if "survival_steps" in info:
            survival.append(float(info["survival_steps"]))
    if video_path is not None and frames:
        write_video(video_path, frames)
    result = {**spread("return", returns), "length_mean": float(np.mean(lengths)), "returns": returns}
    if survival:
        result.update(spread("survival", survival))
    return result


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
