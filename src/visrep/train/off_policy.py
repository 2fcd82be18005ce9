"""Off-policy loop (SAC, DrQ, DrQ-v2, SAC+AE, SVEA ...): seed frames, updates, evaluation, checkpoints.

Wiring only. Budgets are environment frames. Checkpoints are taken at episode boundaries (every episode
is reset from a seed derived from its index), so a resumed run continues exactly as if never stopped.
SIGINT / SIGTERM: finish the current episode, save, exit; a second signal exits at once (the last
checkpoint survives).
"""

from __future__ import annotations

import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch

from visrep import checkpoint
from visrep.config import Config
from visrep.log import Logger
from visrep.train.builders import build_agent, build_env, frame_shape, random_action
from visrep.train.evaluate import episode_seed, evaluate
from visrep.train.guards import check_losses
from visrep.train.signals import StopRequest
from visrep.utils import generator_state, resolve_device, rng_state, seed_everything, set_generator_state, set_rng_state


class OffPolicyTrainer:
    def __init__(self, cfg: Config, run_dir: Path):
        from visrep.data.replay import ReplayBuffer

        self.cfg, self.run_dir = cfg, Path(run_dir)
        if cfg.torch_threads > 0:
            torch.set_num_threads(cfg.torch_threads)
        seed_everything(cfg.seed)
        self.device = resolve_device(cfg.device)
        self.env = build_env(cfg, cfg.seed)
        self.eval_env = build_env(cfg, cfg.seed + 10_000)
        self.action_repeat = int(self.env.get_wrapper_attr("action_repeat"))
        frame_stack = int(self.env.get_wrapper_attr("frame_stack"))
        obs_space, action_space = self.env.observation_space, self.env.action_space
        self.agent = build_agent(cfg, obs_space, action_space, self.device)
        self.frame_shape = frame_shape(obs_space.shape, frame_stack)
        self.replay = ReplayBuffer(cfg.replay.capacity, self.frame_shape, frame_stack, tuple(action_space.shape),
                                   n_step=cfg.replay.n_step, gamma=cfg.replay.gamma, frame_dtype=obs_space.dtype,
                                   seed=cfg.seed)
        self.rng = np.random.default_rng(cfg.seed)  # seed-phase random actions
        self.logger = Logger(self.run_dir, cfg.tensorboard)
        self.counters = {"step": 0, "frame": 0, "episode": 0, "next_eval": 0,
                         "next_checkpoint": cfg.checkpoint_every_frames or cfg.frames}
        self.batch_size = cfg.agent.batch_size

    # ------------------------------------------------------------------ persistence
    def save(self) -> Path:
        state = {"agent": self.agent.state_dict(), "counters": dict(self.counters), "rng": rng_state(),
                 "action_rng": generator_state(self.rng), "format": 1}
        replay = self.replay if self.cfg.checkpoint_replay else None
        return checkpoint.save(self.run_dir, self.counters["frame"], state, replay=replay,
                               keep=self.cfg.keep_checkpoints)

    def restore(self) -> None:
        path = checkpoint.latest(self.run_dir)
        if path is None:
            raise checkpoint.CheckpointError(f"nothing to resume in {self.run_dir}: it has no checkpoint yet")
        state = checkpoint.load(path)
        self.agent.load_state_dict(state["agent"])
        self.replay.load(checkpoint.replay_path(path))
        self.counters = dict(state["counters"])
        set_rng_state(state["rng"])
        set_generator_state(self.rng, state["action_rng"])
        self.logger.truncate_after(self.counters["frame"])

    # ------------------------------------------------------------------ loop
    def run(self, resume: bool = False) -> dict:
        if resume:
            self.restore()
        elif self.cfg.init_from:  # cross-task transfer: start from another run's weights (visrep.transfer)
            from visrep.transfer import init_from

            init_from(self.agent, self.cfg.init_from, self.cfg.init_parts, record_dir=self.run_dir, seed=self.cfg.seed)
        c, cfg = self.counters, self.cfg
        bar = _progress(cfg, c["frame"])
        self._tick = (time.perf_counter(), c["frame"])
        try:
            with StopRequest() as stop:
                while True:
                    self._maybe_evaluate(bar)
                    if c["frame"] >= cfg.frames:
                        break
                    self._run_episode(bar)
                    if stop.requested or c["frame"] >= c["next_checkpoint"]:
                        self.save()
                        c["next_checkpoint"] += cfg.checkpoint_every_frames or cfg.frames
                    if stop.requested:
                        bar.write(f"stopped at frame {c['frame']}; continue with: visrep train --resume {self.run_dir}",
                                  file=sys.stderr)
                        return {"stopped": True, "frame": c["frame"]}
                self.save()
        finally:
            bar.close()
            self.logger.close()
        return {"stopped": False, "frame": c["frame"], "eval": self.last_eval}

    def _run_episode(self, bar) -> None:
        c, cfg = self.counters, self.cfg
        obs, _ = self.env.reset(seed=episode_seed(cfg.seed, c["episode"]))
        self.replay.add_first(obs[-self.frame_shape[0]:])
        done, total, length, updates = False, 0.0, 0, defaultdict(list)
        while not done:
            if c["frame"] < cfg.seed_frames:
                action = random_action(self.rng, self.env.action_space)
            else:
                action = self.agent.act(obs, c["step"], eval_mode=False)
            obs, reward, terminated, truncated, info = self.env.step(action)
            self.replay.add(action, float(reward), obs[-self.frame_shape[0]:], bool(terminated), bool(truncated))
            done = terminated or truncated
            total, length = total + float(reward), length + 1
            c["step"] += 1
            c["frame"] += int(info.get("frames", self.action_repeat))
            bar.update(int(info.get("frames", self.action_repeat)))
            if c["frame"] >= cfg.seed_frames and c["step"] % cfg.update_every_steps == 0:
                for _ in range(cfg.updates_per_step):
                    metrics = self.agent.update(self.replay.sample(self.batch_size), c["step"])
                    check_losses(metrics, f"frame {c['frame']}", self.run_dir)
                    for key, value in metrics.items():
                        updates[key].append(value)
            if not done:
                self._maybe_evaluate(bar)
        c["episode"] += 1
        self._log_episode(total, length, updates)

    def _log_episode(self, total: float, length: int, updates: dict) -> None:
        now, frame = time.perf_counter(), self.counters["frame"]
        fps = (frame - self._tick[1]) / max(now - self._tick[0], 1e-9)
        self._tick = (now, frame)
        metrics = {"episode": self.counters["episode"], "episode_return": total, "episode_length": length,
                   "fps": fps, **{k: float(np.mean(v)) for k, v in updates.items()}}
        self.logger.log("train", frame, metrics)

    last_eval: dict | None = None

    def _maybe_evaluate(self, bar) -> None:
        c, cfg = self.counters, self.cfg
        if c["frame"] < c["next_eval"] or cfg.eval_episodes <= 0:
            return
        video = self.run_dir / "videos" / f"eval_{c['frame']:010d}.mp4" if cfg.save_video else None
        result = evaluate(self.agent, self.eval_env, cfg.eval_episodes, cfg.seed, c["step"], video)
        result.pop("returns")
        self.logger.log("eval", c["frame"], {"step": c["step"], **result})
        self.logger.flush()
        self.last_eval = result
        bar.set_postfix(eval_return=f"{result['return_mean']:.1f}")
        c["next_eval"] += cfg.eval_every_frames
        while c["next_eval"] <= c["frame"]:
            c["next_eval"] += cfg.eval_every_frames


def _progress(cfg: Config, initial: int):
    from tqdm import tqdm

    return tqdm(total=cfg.frames, initial=initial, unit="frame", unit_scale=True, dynamic_ncols=True,
                disable=not cfg.progress, desc=cfg.run_name or "train", smoothing=0.05, mininterval=1.0)


def run(cfg: Config, run_dir: Path, resume: bool = False) -> dict:
    return OffPolicyTrainer(cfg, run_dir).run(resume=resume)
