"""On-policy training loop (PPO): rollout, update, evaluate, checkpoint (docs/methods/ppo.md).

Wiring only: env, encoder (pretrained / frozen via ``encoder.checkpoint`` / ``encoder.freeze``), optional
objective, agent, rollout buffer and logger come from the config. Budgets are environment frames. The
rollout learns on ``info["train_reward"]`` when the env shapes rewards; evaluation and ``eval.csv`` use
only the returned raw env reward on a separate env built without shaping.

A checkpoint is written right after an update, so it never holds half a rollout; a SIGINT / SIGTERM
saves the weights and counters (the partial rollout, at most ``rollout_steps`` steps, is dropped).
"""

from __future__ import annotations

import json
import signal
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from visrep import checkpoint, registry, rundir
from visrep.data.rollout import RolloutBuffer
from visrep.encoders.pretrained import build_encoder
from visrep.log import Logger
from visrep.utils import resolve_device, rng_state, seed_everything, set_rng_state

EVAL_SEED_OFFSET = 10_000  # eval tracks differ from training tracks


def make_env(env_cfg: Any, seed: int):
    return registry.factory("env", env_cfg.name)(env_cfg, seed)


def eval_env_config(env_cfg: Any) -> Any:
    """The env config for evaluation: ``for_eval()`` strips training-only shaping where defined."""
    return env_cfg.for_eval() if hasattr(env_cfg, "for_eval") else env_cfg


def evaluate(agent: Any, env: Any, episodes: int, step: int) -> dict[str, float]:
    """Deterministic-policy episodes on ``env``: the sum of the *returned* env reward only."""
    returns, lengths = [], []
    for _ in range(episodes):
        obs, _ = env.reset()
        done, total, length = False, 0.0, 0
        while not done:
            obs, reward, terminated, truncated, _ = env.step(agent.act(obs, step, eval_mode=True))
            total += float(reward)  # raw reward: info["train_reward"] is never read here
            length += 1
            done = terminated or truncated
        returns.append(total)
        lengths.append(length)
    return {"return_mean": float(np.mean(returns)), "return_std": float(np.std(returns)),
            "return_min": float(np.min(returns)), "return_max": float(np.max(returns)),
            "length_mean": float(np.mean(lengths)), "episodes": len(returns)}


def build(cfg: Any, device: torch.device) -> tuple[Any, Any, Any, RolloutBuffer]:
    """(train env, eval env, agent, rollout buffer) from a resolved config."""
    env = make_env(cfg.env, cfg.seed)
    eval_env = make_env(eval_env_config(cfg.env), cfg.seed + EVAL_SEED_OFFSET)
    obs_shape = tuple(env.observation_space.shape)
    encoder = build_encoder(cfg.encoder, obs_shape)
    action_shape = tuple(env.action_space.shape or ())
    objective = registry.factory("objective", cfg.objective.name)(cfg.objective, encoder, obs_shape, action_shape)
    agent = registry.factory("agent", cfg.agent.name)(
        cfg.agent, encoder, obs_shape, env.action_space, device, objective=objective,
        precision=cfg.precision, channels_last=cfg.channels_last)
    buffer = RolloutBuffer(cfg.agent.rollout_steps, agent.stored_shape, agent.stored_dtype,
                           agent.action_shape, agent.action_dtype)
    return env, eval_env, agent, buffer


class _StopFlag:
    """SIGINT / SIGTERM set ``stop``; the loop saves and returns at the next step."""

    def __init__(self) -> None:
        self.stop = False
        self._previous = {}

    def __enter__(self) -> _StopFlag:
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._previous[sig] = signal.signal(sig, self._handle)
            except ValueError:  # not the main thread: no handlers, Ctrl-C raises as usual
                pass
        return self

    def _handle(self, signum, frame) -> None:
        self.stop = True

    def __exit__(self, *exc) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


def _save_best(run_dir: Path, agent: Any, frame: int, return_mean: float) -> None:
    # the study's "best agent": weights at the best 10-episode evaluation, for the 100-episode test
    state = {"agent": {k: m.state_dict() for k, m in agent.parts().items()}, "frame": int(frame),
             "return_mean": float(return_mean)}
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
    """Train PPO for ``cfg.frames`` env frames in ``run_dir``; ``resume`` continues its latest checkpoint.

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
    counters = {"frame": 0, "step": 0, "episode": 0, "updates": 0, "best_return": -float("inf"),
                "next_eval": 0, "next_checkpoint": cfg.checkpoint_every_frames}
    if resume and checkpoint.latest(run_dir) is not None:
        state = checkpoint.load(run_dir, map_location=device)
        agent.load_state_dict(state["agent"])
        counters.update(state["counters"])
        set_rng_state(state["rng"])
        logger.truncate_after(counters["frame"])
    elif cfg.init_from:
        _init_from(cfg, agent)
    _record_env(run_dir, env, agent, buffer)
    summary = _loop(cfg, run_dir, env, eval_env, agent, buffer, logger, counters, repeat)
    logger.close()
    env.close()
    eval_env.close()
    return summary


def _loop(cfg, run_dir, env, eval_env, agent, buffer, logger, c, repeat) -> dict[str, Any]:
    from tqdm import tqdm

    start, start_frame, last_eval = time.time(), c["frame"], float("nan")
    obs, _ = env.reset(seed=cfg.seed + c["episode"])
    stored = agent.store(obs)
    ep = {"return": 0.0, "train_return": 0.0, "length": 0}

    def save() -> None:
        checkpoint.save(run_dir, c["frame"], {"agent": agent.state_dict(), "counters": dict(c),
                                              "rng": rng_state()}, keep=cfg.keep_checkpoints)

    bar = tqdm(total=cfg.frames, initial=c["frame"], unit="frame", unit_scale=True, disable=not cfg.progress,
               dynamic_ncols=True, desc="ppo")
    with _StopFlag() as flag:
        while True:
            if c["frame"] >= c["next_eval"]:
                result = evaluate(agent, eval_env, cfg.eval_episodes, c["step"])
                last_eval = result["return_mean"]
                logger.log("eval", c["frame"], result)
                if last_eval > c["best_return"]:
                    c["best_return"] = last_eval
                    _save_best(run_dir, agent, c["frame"], last_eval)
                c["next_eval"] += cfg.eval_every_frames
                bar.set_postfix(eval=f"{last_eval:.1f}")
            if c["frame"] >= cfg.frames or flag.stop:
                break
            action, sample, log_prob = agent.explore(stored)
            next_obs, reward, terminated, truncated, info = env.step(action)
            next_stored = agent.store(next_obs)
            train_reward = float(info.get("train_reward", reward))
            buffer.add(stored, sample, log_prob, train_reward, terminated, truncated, next_stored)
            frames = int(info.get("frames", repeat))
            c["frame"] += frames
            c["step"] += 1
            bar.update(frames)
            ep["return"] += float(reward)
            ep["train_return"] += train_reward
            ep["length"] += 1
            if terminated or truncated:
                c["episode"] += 1
                logger.log("train", c["frame"], {"episode": c["episode"], "episode_return": ep["return"],
                                                 "episode_train_return": ep["train_return"],
                                                 "episode_length": ep["length"]})
                ep = {"return": 0.0, "train_return": 0.0, "length": 0}
                obs, _ = env.reset()
                stored = agent.store(obs)
            else:
                stored = next_stored
            if buffer.full:
                t0 = time.time()
                metrics = agent.update(buffer.tensors(), c["step"])
                buffer.reset()
                c["updates"] += 1
                fps = (c["frame"] - start_frame) / max(time.time() - start, 1e-9)
                logger.log("train", c["frame"], {**metrics, "ppo/update_seconds": time.time() - t0,
                                                 "train/fps": fps, "train/updates": c["updates"]})
                if cfg.checkpoint_every_frames and c["frame"] >= c["next_checkpoint"]:
                    save()
                    c["next_checkpoint"] += cfg.checkpoint_every_frames
        save()
    bar.close()
    wall = time.time() - start
    return {"frames": c["frame"], "episodes": c["episode"], "updates": c["updates"], "eval_return": last_eval,
            "best_return": c["best_return"], "wall_seconds": wall, "interrupted": flag.stop,
            "fps": (c["frame"] - start_frame) / max(wall, 1e-9)}
