"""Experts for visual imitation: a state-SAC run records pixel demonstrations (docs/methods/imitation_data.md).

The study (004, "Dataset Details") trains SAC on proprioceptive state, then renders 84x84 images of 50
expert trajectories. Here the expert is any visrep run acting on states (trained by the off-policy loop
from an ``imitation/*-expert`` preset); ``record`` steps its state env with the policy mean and stores,
at every agent step, the state the expert acted on, the RGB render of that same physics state (the
renderer and camera of the pixel env: ``DMCEnv.render``), the action and its reward. The dataset's rate
is the expert's action repeat, which the imitation policy then acts at.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from visrep.data.minari_io import EpisodeRecord

RECORD_SEED_OFFSET = 30_000  # recorded episodes share no seed with training (0) or evaluation (10k, 20k)


@dataclass(frozen=True)
class ExpertConfig:
    """The ``expert`` section: how a trained expert records its demonstrations."""

    episodes: int = 50  # the study records 50 expert trajectories
    deterministic: bool = True  # the policy mean (as evaluation); false: sample the SAC policy
    seed: int = -1  # base of the episode seeds; -1: the run's seed + RECORD_SEED_OFFSET
    size: int = 84  # square render size of the stored frames
    render: Literal["standard", "fast"] = "standard"  # as the pixel presets (fast: no shadows / reflections)
    out: str = ""  # dataset folder; default <run_dir>/demos
    # keep only episodes whose return reaches this (a failed episode is no demonstration: the study's
    # expert scores 937 +- 18 on reacher_easy); the card lists the rejected seeds. None: keep every episode
    min_return: float | None = None
    max_attempts: int = 0  # with min_return: episodes tried at most; 0: 4 x episodes

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ValueError(f"episodes={self.episodes} must be >= 1")
        if self.max_attempts < 0 or (self.max_attempts and self.max_attempts < self.episodes):
            raise ValueError(f"expert.max_attempts={self.max_attempts} must be 0 (4 x episodes) or >= "
                             f"expert.episodes={self.episodes}")
        if self.size < 4:
            raise ValueError(f"size={self.size} must be >= 4 pixels")


def task_name(env_cfg: Any) -> str:
    """``cartpole_swingup`` for a DMC section, the env name otherwise (``fake``)."""
    return str(getattr(env_cfg, "task", env_cfg.name))


def recording_env_config(env_cfg: Any, expert: ExpertConfig) -> Any:
    """The expert's state env with the render options of the dataset (states are unchanged by them)."""
    if getattr(env_cfg, "from_pixels", False):
        raise ValueError(f"the expert must act on states (env.from_pixels=false), its run has {env_cfg}")
    changes = {k: v for k, v in (("size", expert.size), ("render", expert.render)) if hasattr(env_cfg, k)}
    return dataclasses.replace(env_cfg, **changes)


def pixel_env_config(env_cfg: Any) -> Any:
    """The pixel env an imitation policy acts in: same task, camera, size, render and action repeat,
    the env's default pixel frame stack (DMC: 3)."""
    return dataclasses.replace(env_cfg, from_pixels=True, frame_stack=type(env_cfg)().frame_stack)


def record(agent: Any, env: Any, episodes: int, seed: int, deterministic: bool = True) -> list[EpisodeRecord]:
    """Run ``episodes`` episodes of ``agent`` on the state ``env``, rendering every step.

    Episode ``i`` resets with ``episode_seed(seed, i)``; a stochastic policy draws from a torch RNG
    seeded the same way (the global RNG is restored afterwards).
    """
    return record_successes(agent, env, episodes, seed, deterministic)[0]


def record_successes(agent: Any, env: Any, episodes: int, seed: int, deterministic: bool = True,
                     min_return: float | None = None, max_attempts: int = 0
                     ) -> tuple[list[EpisodeRecord], list[dict[str, float]]]:
    """``record``, keeping only episodes whose return reaches ``min_return``: episodes ``i = 0, 1, ...``
    (seeded as ``record``'s) until ``episodes`` are kept, at most ``max_attempts`` (0: 4 x episodes).
    Returns the kept records and the rejected ``{"seed", "return"}``; too few kept is a ``ValueError``
    naming the returns and the fix. With ``min_return=None`` it is ``record``."""
    import torch

    from visrep.train.evaluate import episode_seed

    frame_stack = int(env.get_wrapper_attr("frame_stack"))
    limit = episodes if min_return is None else (max_attempts or 4 * episodes)
    records: list[EpisodeRecord] = []
    rejected: list[dict[str, float]] = []
    for i in range(limit):
        if len(records) == episodes:
            break
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(episode_seed(seed, i))
            episode = record_episode(agent, env, episode_seed(seed, i), frame_stack, deterministic)
        total = float(episode.rewards.sum())
        if min_return is not None and total < min_return:
            rejected.append({"seed": episode.seed, "return": total})
        else:
            records.append(episode)
    if len(records) < episodes:
        returns = ", ".join(f"{r['return']:.1f}" for r in rejected[:10])
        raise ValueError(f"the expert reached expert.min_return={min_return} in {len(records)} of {limit} episodes "
                         f"(rejected returns: {returns}{' ...' if len(rejected) > 10 else ''}), {episodes} needed; "
                         f"train the expert longer, lower expert.min_return or raise expert.max_attempts")
    return records, rejected


def record_episode(agent: Any, env: Any, seed: int, frame_stack: int, deterministic: bool) -> EpisodeRecord:
    obs, _ = env.reset(seed=seed)
    frames, states, actions, rewards, terminations, truncations = [], [], [], [], [], []
    done = False
    while True:
        frames.append(np.ascontiguousarray(env.render().transpose(2, 0, 1)))
        states.append(np.asarray(obs, np.float32).reshape(frame_stack, -1)[-1])  # newest state of a stack
        if done:
            break
        action = agent.act(obs, 0, eval_mode=deterministic)
        obs, reward, terminated, truncated, _ = env.step(action)
        actions.append(np.asarray(action, np.float32).reshape(-1))
        rewards.append(float(reward))
        terminations.append(bool(terminated))
        truncations.append(bool(truncated))
        done = terminated or truncated
    return EpisodeRecord(np.stack(frames), np.stack(states), np.stack(actions), np.asarray(rewards, np.float32),
                         np.asarray(terminations), np.asarray(truncations), seed)
