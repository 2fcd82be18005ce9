"""On-policy loop (PPO): rollout, update, evaluate, checkpoint (docs/methods/ppo.md).

Wiring only: the parts come from ``builders`` (the encoder pretrained / frozen via
``encoder.checkpoint`` / ``encoder.freeze``), the shared rules from ``session.Session``. Budgets are
environment frames. The rollout learns on ``info["train_reward"]`` when the env shapes rewards;
evaluation and ``eval.csv`` use only the raw env reward on the evaluation env (``for_eval()``).

Exact resume: a checkpoint is always the state at a rollout boundary (right after an update, the
rollout empty), when the agent's weights are what they are until the next update. It records the env
actions taken since the current episode's reset; a resumed run resets that episode from its seed and
replays them, so the env stands where it stood and the run continues as if never stopped. A SIGINT /
SIGTERM (or the end of the budget) mid-rollout writes the last boundary's checkpoint: the steps of the
unfinished rollout (at most ``rollout_steps``) are run again on resume, identically.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from visrep import rundir
from visrep.data.rollout import RolloutBuffer
from visrep.train.builders import build_parts
from visrep.train.evaluate import episode_seed
from visrep.train.session import Session


def _record_env(run_dir: Path, env: Any, agent: Any, buffer: RolloutBuffer) -> None:
    path = run_dir / "manifest.json"
    info = json.loads(path.read_text()) if path.is_file() else {}
    try:
        info["env_version"] = env.get_wrapper_attr("env_version")
    except AttributeError:
        info["env_version"] = str(env.spec.id if env.spec else env)
    info["rollout_bytes"] = buffer.nbytes
    info["rollout_obs_bytes"] = buffer.obs_nbytes
    info["rollout_stores"] = "features" if agent.frozen else "frames"
    rundir.write_json(path, info)


EPISODE_STATS = ("episode_return", "episode_train_return", "episode_length")


class OnPolicyTrainer:
    """Rollout, update, evaluate, checkpoint at rollout boundaries."""

    def __init__(self, cfg: Any, run_dir: Path):
        self.cfg, self.run_dir = cfg, Path(run_dir)
        self.session = Session(cfg, run_dir, updates=0)
        self.parts = parts = build_parts(cfg)
        self.env, self.eval_env, self.agent, self.device = parts.env, parts.eval_env, parts.agent, parts.device
        self.repeat = parts.action_repeat
        agent = self.agent
        self.buffer = RolloutBuffer(cfg.agent.rollout_steps, agent.stored_shape, agent.stored_dtype,
                                    agent.action_shape, agent.action_dtype, source=f"env '{cfg.env.name}'")
        self.episode = dict.fromkeys(EPISODE_STATS, 0.0)
        self.actions: list[np.ndarray] = []  # env actions since the current episode's reset
        self.boundary: dict | None = None  # the last rollout boundary: what a checkpoint records
        self.start_time, self.start_frame = time.time(), 0

    def run(self, resume: bool = False) -> dict[str, Any]:
        s, c, cfg = self.session, self.session.counters, self.cfg
        state = s.start(self.agent, resume, self.device, self.repeat)
        if state is not None:
            self.episode = {k: float(v) for k, v in state["episode_stats"].items()}
            self.actions = list(state["episode_actions"].numpy())
        _record_env(self.run_dir, self.env, self.agent, self.buffer)
        stored = self._place_env()
        self._mark_boundary()
        self.start_time, self.start_frame = time.time(), c["frame"]
        s.open_bar("ppo")
        try:
            with s.stop as stop:
                while True:
                    s.evaluate_if_due(self.agent, self.eval_env)
                    if c["frame"] >= cfg.frames or stop.requested:
                        break
                    stored = self.step(stored)
                    if self.buffer.full:
                        self.update()
                        self._mark_boundary()
                        if cfg.checkpoint_every_frames and s.checkpoint_due():
                            self.save()
                self.save()
                if stop.requested:
                    s.bar.write(s.stopped_message(), file=sys.stderr)
        finally:
            s.close()
            self.parts.close()
        wall = time.time() - self.start_time
        return {"stopped": s.stop.requested, "frame": c["frame"], "eval": s.last_eval, "episodes": c["episode"],
                "updates": c["updates"], "best_return": c["best_return"], "wall_seconds": wall,
                "fps": (c["frame"] - self.start_frame) / max(wall, 1e-9)}

    # ------------------------------------------------------------------ env position
    def _place_env(self) -> np.ndarray:
        """Reset the current episode from its seed and replay its recorded actions; returns what the
        rollout stores for the observation reached."""
        obs, _ = self.env.reset(seed=episode_seed(self.cfg.seed, self.session.counters["episode"]))
        for action in self.actions:
            obs, *_ = self.env.step(action)
        return self.agent.store(obs)

    def _mark_boundary(self) -> None:
        self.boundary = {**self.session.snapshot(), "episode_stats": dict(self.episode),
                         "episode_actions": _action_tensor(self.actions, self.env.action_space)}

    def save(self) -> Path:
        at = {k: self.boundary[k] for k in ("counters", "rng", "log_rows")}
        extra = {k: self.boundary[k] for k in ("episode_stats", "episode_actions")}
        return self.session.save(self.agent, extra, at=at)

    # ------------------------------------------------------------------ steps
    def step(self, stored: np.ndarray) -> np.ndarray:
        """One agent step; returns what the rollout stores for the next observation."""
        s, agent = self.session, self.agent
        action, sample, log_prob = agent.explore(stored)
        next_obs, reward, terminated, truncated, info = self.env.step(action)
        self.actions.append(np.asarray(action))
        # one encoder pass per step when frozen, reused as the next step's input
        next_stored = agent.store(next_obs)
        train_reward = float(info.get("train_reward", reward))
        self.buffer.add(stored, sample, log_prob, train_reward, terminated, truncated, next_stored)
        s.add_frames(int(info.get("frames", self.repeat)))
        s.instruments.observe_reward(train_reward)  # what the agent learns on
        ep = self.episode
        ep["episode_return"] += float(reward)  # raw env reward: what evaluation also measures
        ep["episode_train_return"] += train_reward
        ep["episode_length"] += 1
        if not (terminated or truncated):
            return next_stored
        c = s.counters
        c["episode"] += 1
        s.logger.log("train", c["frame"], {"episode": c["episode"], **ep})
        self.episode = dict.fromkeys(EPISODE_STATS, 0.0)
        self.actions = []
        obs, _ = self.env.reset(seed=episode_seed(self.cfg.seed, c["episode"]))
        return agent.store(obs)

    def update(self) -> None:
        s, c, t0 = self.session, self.session.counters, time.time()
        metrics = self.agent.update(self.buffer.tensors(), c["step"])
        s.check(metrics)
        self.buffer.reset()
        c["updates"] += 1
        fps = (c["frame"] - self.start_frame) / max(time.time() - self.start_time, 1e-9)
        s.logger.log("train", c["frame"], {**metrics, "ppo/update_seconds": time.time() - t0, "train/fps": fps,
                                           "train/updates": c["updates"],
                                           **s.instruments.columns(c["frame"], metrics, s.bar)})


def _action_tensor(actions: list[np.ndarray], action_space) -> torch.Tensor:
    """The episode's env actions as one tensor (weights_only checkpoints hold no NumPy arrays)."""
    if actions:
        return torch.from_numpy(np.stack(actions))
    shape = tuple(action_space.shape or ())
    dtype = torch.int64 if np.issubdtype(action_space.dtype, np.integer) else torch.float32
    return torch.zeros((0, *shape), dtype=dtype)


def run(cfg: Any, run_dir: Path, resume: bool = False) -> dict[str, Any]:
    """Train PPO for ``cfg.frames`` env frames in ``run_dir``; ``resume`` continues its latest checkpoint.

    Returns a summary: frames, episodes, last and best eval return, wall seconds, stopped.
    """
    return OnPolicyTrainer(cfg, run_dir).run(resume=resume)
