"""``visrep collect PRESET [key=value ...]``: record a frame dataset (docs/methods/decoupled.md).

Frames are recorded at the env's own rate (frame skip 1, one frame each) while the policy acts every
``frame_skip`` frames on a stack of its last ``frame_stack`` agent-step frames, exactly the view the
RL env gives it. Sources: a uniform random policy, or trained policies
(``collect.policy=RUN_DIR[,RUN_DIR]``; ``collect.checkpoints=all`` spreads the episodes over every
checkpoint kept by a run, which mirrors the study's frames sampled along a Raw-Pixel PPO training
run)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np


@dataclass(frozen=True)
class CollectConfig:
    source: Literal["random", "policy"] = "random"
    policy: str = ""  # run dirs or checkpoint files, comma separated (source=policy)
    checkpoints: Literal["best", "latest", "all"] = "latest"
    episodes: int = 10
    max_episode_frames: int = 1000  # env frames per episode (the study: 1,000-frame episodes)
    deterministic: bool = False  # policy mean instead of samples (less varied data)
    out: str = ""  # dataset path; default <run dir>/dataset.npz
    seed_offset: int = 20_000  # collection tracks differ from training and evaluation tracks

    def __post_init__(self) -> None:
        if self.episodes < 1 or self.max_episode_frames < 2:
            raise ValueError("collect.episodes must be >= 1 and collect.max_episode_frames >= 2")
        if self.source == "policy" and not self.policy:
            raise ValueError("collect.source=policy needs collect.policy=RUN_DIR (a training run)")


def raw_env_config(env_cfg: Any) -> tuple[Any, int, int]:
    """(config with frame skip 1 and stack 1 and no shaping, frame skip, frame stack) of
    ``env_cfg``."""
    names = {f.name for f in dataclasses.fields(env_cfg)}
    skip_key = "frame_skip" if "frame_skip" in names else "action_repeat"
    changes = {skip_key: 1, "frame_stack": 1}
    raw = env_cfg.for_eval() if hasattr(env_cfg, "for_eval") else env_cfg
    return (
        dataclasses.replace(raw, **changes),
        int(getattr(env_cfg, skip_key)),
        int(env_cfg.frame_stack),
    )


def policy_files(spec: str, which: str) -> list[Path]:
    """Checkpoint files named by ``spec`` (comma-separated run dirs or files) and ``which``."""
    from visrep import checkpoint

    files: list[Path] = []
    for item in [s.strip() for s in spec.split(",") if s.strip()]:
        path = Path(item)
        if path.is_file():
            files.append(path)
        elif which == "best":
            files.append(path / "best.pt")
        else:
            found = checkpoint.list_checkpoints(path)
            if not found:
                raise FileNotFoundError(
                    f"no checkpoints in {path}/checkpoints; is it a training run dir?"
                )
            files.extend(found if which == "all" else found[-1:])
    return files


def load_policy(file: Path, obs_shape: tuple, action_space: Any) -> Any:
    """A policy acting on ``obs_shape``: the agent of the run that holds ``file`` (a checkpoint or
    best.pt) with its weights, in fp32 on the CPU (``train/builders.load_run``)."""
    from visrep.train.builders import load_run

    run_dir = file.parent if file.name == "best.pt" else file.parent.parent
    return load_run(run_dir, file, "cpu", ("precision=fp32", "channels_last=false"),
                    spaces=(obs_shape, action_space), encoder_file=False).agent


def record_episode(
    env: Any, act: Any, skip: int, stack: int, max_frames: int, seed: int | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One episode at frame rate: (frames (T, C, H, W), actions (T, ...), rewards (T,)).

    ``act(stacked_obs) -> action`` is queried every ``skip`` frames on the last ``stack`` agent-step
    frames (oldest first; at reset the first frame repeated, as ``FrameStackObservation``).
    """
    frame, _ = env.reset(seed=seed)
    history = [frame] * stack
    frames, actions, rewards = [frame], [], []
    action = None
    for i in range(max_frames - 1):
        if i % skip == 0:
            action = np.asarray(act(np.concatenate(history[-stack:], axis=0)))
        frame, reward, terminated, truncated, _ = env.step(action)
        frames.append(frame)
        actions.append(action)
        rewards.append(float(reward))
        if (i + 1) % skip == 0:
            history.append(frame)
        if terminated or truncated:
            break
    actions.append(np.zeros_like(actions[-1]))  # the last frame has no successor
    rewards.append(0.0)
    return np.stack(frames), np.stack(actions), np.asarray(rewards, np.float32)


def collect(cfg: Any) -> Any:
    """Record ``cfg.collect.episodes`` episodes into a ``FrameDataset`` (not yet saved)."""
    from visrep.data.datasets import DatasetWriter
    from visrep.envs import make_env

    c = cfg.collect
    raw_cfg, skip, stack = raw_env_config(cfg.env)
    env = make_env(raw_cfg, cfg.seed + c.seed_offset)
    obs_shape = (stack * env.observation_space.shape[0], *env.observation_space.shape[1:])
    if c.source == "random":
        actors, sources = [lambda obs: env.action_space.sample()], ["random"]
    else:
        files = policy_files(c.policy, c.checkpoints)
        agents = [load_policy(f, obs_shape, env.action_space) for f in files]
        actors = [lambda obs, a=a: a.act(obs, 0, eval_mode=c.deterministic) for a in agents]
        sources = [str(f) for f in files]
    version = (
        env.get_wrapper_attr("env_version") if _has_attr(env, "env_version") else str(env.spec)
    )
    writer = DatasetWriter(
        {
            "frame_skip": skip,
            "frame_stack": stack,
            "env": version,
            "source": sources,
            "env_config": dataclasses.asdict(cfg.env),
        }
    )
    for e in range(c.episodes):
        act = actors[e * len(actors) // c.episodes]  # episodes spread evenly over the policies
        writer.add_episode(
            *record_episode(
                env, act, skip, stack, c.max_episode_frames, cfg.seed + c.seed_offset + e
            )
        )
    env.close()
    return writer.dataset()


def _has_attr(env: Any, name: str) -> bool:
    try:
        env.get_wrapper_attr(name)
        return True
    except AttributeError:
        return False
