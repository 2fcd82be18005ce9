"""On-policy training loop (PPO): rollout, update, evaluate, checkpoint (docs/methods/ppo.md).

Wiring only: env, encoder (pretrained / frozen via ``encoder.checkpoint`` / ``encoder.freeze``),
optional objective, agent, rollout buffer and logger come from the config. Budgets are environment
frames. The rollout learns on ``info["train_reward"]`` when the env shapes rewards; evaluation and
``eval.csv`` use only the returned raw env reward on a separate env built without shaping.

A checkpoint is written right after an update, so it never holds half a rollout; a SIGINT / SIGTERM
saves the weights and counters (the partial rollout, at most ``rollout_steps`` steps, is dropped).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from visrep import checkpoint, registry, rundir
from visrep.data.rollout import RolloutBuffer
from visrep.encoders.pretrained import build_encoder
from visrep.envs import make_env
from visrep.log import Logger
from visrep.train.evaluate import episode_seed, evaluate
from visrep.train.guards import check_losses
from visrep.train.signals import StopRequest
from visrep.utils import resolve_device, rng_state, seed_everything, set_rng_state

EVAL_SEED_OFFSET = 10_000  # eval tracks differ from training tracks


def eval_env_config(env_cfg: Any) -> Any:
    """The env config for evaluation: ``for_eval()`` strips training-only shaping where defined."""
    return env_cfg.for_eval() if hasattr(env_cfg, "for_eval") else env_cfg


def build(cfg: Any, device: torch.device) -> tuple[Any, Any, Any, RolloutBuffer]:
    """(train env, eval env, agent, rollout buffer) from a resolved config."""
    env = make_env(cfg.env, cfg.seed)
    eval_env = make_env(eval_env_config(cfg.env), cfg.seed + EVAL_SEED_OFFSET)
    obs_shape = tuple(env.observation_space.shape)
    encoder = build_encoder(cfg.encoder, obs_shape)
    action_shape = tuple(env.action_space.shape or ())
    objective = registry.factory("objective", cfg.objective.name)(
        cfg.objective, encoder, obs_shape, action_shape
    )
    agent = registry.factory("agent", cfg.agent.name)(
        cfg.agent,
        encoder,
        obs_shape,
        env.action_space,
        device,
        objective=objective,
        precision=cfg.precision,
        channels_last=cfg.channels_last,
    )
    buffer = RolloutBuffer(
        cfg.agent.rollout_steps,
        agent.stored_shape,
        agent.stored_dtype,
        agent.action_shape,
        agent.action_dtype,
    )
    return env, eval_env, agent, buffer


def _save_best(run_dir: Path, agent: Any, frame: int, return_mean: float) -> None:
    # the study's "best agent": weights at the best 10-episode evaluation, for the 100-episode test
    state = {
        "agent": {k: m.state_dict() for k, m in agent.parts().items()},
        "frame": int(frame),
        "return_mean": float(return_mean),
    }
    tmp = run_dir / "best.pt.tmp"
    torch.save(state, tmp)
    tmp.replace(run_dir / "best.pt")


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


def _init_from(cfg: Any, agent: Any) -> None:
    state = checkpoint.load(Path(cfg.init_from))
    source = state.get("agent", state)
    for part in [p.strip() for p in cfg.init_parts.split(",") if p.strip()]:
        agent.parts()[part].load_state_dict(source[part])


def run(cfg: Any, run_dir: Path, resume: bool = False) -> dict[str, Any]:
    """Train PPO for ``cfg.frames`` env frames in ``run_dir``; ``resume`` continues its latest
    checkpoint.

    Returns a summary: frames, episodes, last and best eval return, wall seconds, interrupted.
    """
    run_dir = Path(run_dir)
    seed_everything(cfg.seed)
    if cfg.torch_threads:
        torch.set_num_threads(cfg.torch_threads)
    device = resolve_device(cfg.device)
    env, eval_env, agent, buffer = build(cfg, device)
    repeat = int(env.get_wrapper_attr("action_repeat"))
    logger = Logger(run_dir, tensorboard=cfg.tensorboard)
    counters = {
        "frame": 0,
        "step": 0,
        "episode": 0,
        "updates": 0,
        "best_return": -float("inf"),
        "next_eval": 0,
        "next_checkpoint": cfg.checkpoint_every_frames,
    }
    if resume and checkpoint.latest(run_dir) is not None:
        state = checkpoint.load(run_dir, map_location=device)
        agent.load_state_dict(state["agent"])
        counters.update(state["counters"])
        set_rng_state(state["rng"])
        logger.truncate_after(counters["frame"])
    elif cfg.init_from:
        _init_from(cfg, agent)
    _record_env(run_dir, env, agent, buffer)
    summary = _Loop(cfg, run_dir, env, eval_env, agent, buffer, logger, counters, repeat).run()
    logger.close()
    env.close()
    eval_env.close()
    return summary


class _Loop:
    """Rollout, update, evaluate, checkpoint (in frames); ``c`` holds the checkpointed counters."""

    def __init__(self, cfg, run_dir, env, eval_env, agent, buffer, logger, counters, repeat):
        self.cfg, self.run_dir, self.env, self.eval_env = cfg, run_dir, env, eval_env
        self.agent, self.buffer, self.logger, self.c, self.repeat = (
            agent,
            buffer,
            logger,
            counters,
            repeat,
        )
        self.last_eval: dict[str, Any] | None = None
        self.episode = {"episode_return": 0.0, "episode_train_return": 0.0, "episode_length": 0}
        self.start, self.start_frame = time.time(), counters["frame"]

    def run(self) -> dict[str, Any]:
        from tqdm import tqdm

        cfg, c = self.cfg, self.c
        obs, _ = self.env.reset(seed=episode_seed(cfg.seed, c["episode"]))
        stored = self.agent.store(obs)
        bar = tqdm(
            total=cfg.frames,
            initial=c["frame"],
            unit="frame",
            unit_scale=True,
            disable=not cfg.progress,
            dynamic_ncols=True,
            desc="ppo",
        )
        with StopRequest() as flag:
            while True:
                self.evaluate_if_due(bar)
                if c["frame"] >= cfg.frames or flag.stop:
                    break
                stored = self.step(stored, bar)
                if self.buffer.full:
                    self.update()
            self.save()
        bar.close()
        wall = time.time() - self.start
        return {
            "stopped": flag.stop,
            "frame": c["frame"],
            "eval": self.last_eval,
            "episodes": c["episode"],
            "updates": c["updates"],
            "best_return": c["best_return"],
            "wall_seconds": wall,
            "fps": (c["frame"] - self.start_frame) / max(wall, 1e-9),
        }

    def step(self, stored: np.ndarray, bar: Any) -> np.ndarray:
        """One agent step; returns what the rollout stores for the next observation."""
        agent, c = self.agent, self.c
        action, sample, log_prob = agent.explore(stored)
        next_obs, reward, terminated, truncated, info = self.env.step(action)
        # one encoder pass per step when frozen, reused as the next step's input
        next_stored = agent.store(next_obs)
        train_reward = float(info.get("train_reward", reward))
        self.buffer.add(stored, sample, log_prob, train_reward, terminated, truncated, next_stored)
        frames = int(info.get("frames", self.repeat))
        c["frame"] += frames
        c["step"] += 1
        bar.update(frames)
        ep = self.episode
        ep["episode_return"] += float(reward)  # raw env reward: what evaluation also measures
        ep["episode_train_return"] += train_reward
        ep["episode_length"] += 1
        if not (terminated or truncated):
            return next_stored
        c["episode"] += 1
        self.logger.log("train", c["frame"], {"episode": c["episode"], **ep})
        self.episode = dict.fromkeys(ep, 0.0)
        obs, _ = self.env.reset(seed=episode_seed(self.cfg.seed, c["episode"]))
        return agent.store(obs)

    def update(self) -> None:
        c, t0 = self.c, time.time()
        metrics = self.agent.update(self.buffer.tensors(), c["step"])
        check_losses(metrics, f"frame {c['frame']}", self.run_dir)
        self.buffer.reset()
        c["updates"] += 1
        fps = (c["frame"] - self.start_frame) / max(time.time() - self.start, 1e-9)
        self.logger.log(
            "train",
            c["frame"],
            {
                **metrics,
                "ppo/update_seconds": time.time() - t0,
                "train/fps": fps,
                "train/updates": c["updates"],
            },
        )
        if self.cfg.checkpoint_every_frames and c["frame"] >= c["next_checkpoint"]:
            self.save()
            c["next_checkpoint"] += self.cfg.checkpoint_every_frames

    def evaluate_if_due(self, bar: Any) -> None:
        cfg, c = self.cfg, self.c
        if c["frame"] < c["next_eval"]:
            return
        video = self.run_dir / "videos" / f"eval_{c['frame']:010d}.mp4" if cfg.save_video else None
        result = evaluate(self.agent, self.eval_env, cfg.eval_episodes, cfg.seed, c["step"], video)
        result.pop("returns", None)
        self.last_eval = result
        self.logger.log("eval", c["frame"], result)
        if result["return_mean"] > c["best_return"]:
            c["best_return"] = result["return_mean"]
            _save_best(self.run_dir, self.agent, c["frame"], result["return_mean"])
        c["next_eval"] += cfg.eval_every_frames
        bar.set_postfix(eval=f"{result['return_mean']:.1f}")

    def save(self) -> None:
        state = {"agent": self.agent.state_dict(), "counters": dict(self.c), "rng": rng_state()}
        checkpoint.save(self.run_dir, self.c["frame"], state, keep=self.cfg.keep_checkpoints)
