"""The parts every training loop shares: set-up, counters in frames, evaluation, checkpoints, resume.

One set of rules for every paradigm (docs/ARCHITECTURE.md, "Loops"):
- **Set-up**: torch threads, global seeds, the logger (CSV + TensorBoard) and a progress bar in frames.
- **Start**: ``--resume`` continues the run dir's latest checkpoint and raises when it has none (the
  optimizers keep the config's hyper-parameters, so ``--resume RUN agent.critic_lr=...`` takes effect);
  otherwise ``init_from`` loads named parts of another run (``visrep.transfer.init_from``, shape
  checks and target sync included).
- **Checkpoints** hold the agent, the counters, the RNG states, the loop's own extra state and the
  number of rows each log file had; on resume every log is cut back to those rows, so an evaluation
  logged after the checkpoint is not counted twice.
- **Evaluation** every ``eval_every_frames`` on the evaluation env (``builders.build_eval_env``), the
  policy mean and the true env reward; ``eval.csv`` gets a row and ``best.pt`` the weights of the best
  evaluation so far.
- **Instruments** (``train/instruments.py``: the oscillation indicator, the parameter trajectory, the
  divergence guard, and any registered from outside) attach in ``start``; their states ride in the
  checkpoints, a resume rewinds them, the evaluation points are their safe points, and ``close``
  detaches them.
- **Signals**: ``stop_request`` turns the first SIGINT / SIGTERM into a flag the loop polls at its
  next safe point; a second one interrupts at once (the last checkpoint survives).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from visrep import checkpoint
from visrep.errors import CheckpointError, DiskSpaceError, check_losses
from visrep.log import Logger
from visrep.optim import configured_hyperparameters, optimizers_of
from visrep.train.evaluate import evaluate
from visrep.train.instruments import Instruments
from visrep.train.signals import StopRequest
from visrep.utils import rng_state, seed_everything, set_rng_state

# counters every loop keeps (in environment frames where they are positions on the budget)
BASE_COUNTERS = {"frame": 0, "step": 0, "episode": 0, "next_eval": 0, "next_trajectory": 0,
                 "best_return": -float("inf")}


class Session:
    """A run in progress: ``counters`` (checkpointed), the logger, the progress bar, the stop flag.

    ``counters`` may be extended by a loop (``Session(cfg, run_dir, updates=0)``); every value must be
    a plain int or float (it is saved in a weights_only checkpoint).
    """

    def __init__(self, cfg: Any, run_dir: Path, **extra_counters: float):
        self.cfg, self.run_dir = cfg, Path(run_dir)
        if cfg.torch_threads > 0:
            torch.set_num_threads(cfg.torch_threads)
        torch.set_flush_denormal(bool(cfg.flush_denormal))  # False where the CPU cannot (no-op)
        seed_everything(cfg.seed)
        self.counters: dict[str, Any] = {**BASE_COUNTERS, "next_checkpoint": cfg.checkpoint_every_frames or cfg.frames,
                                         **extra_counters}
        self.logger = Logger(self.run_dir, cfg.tensorboard)
        self.last_eval: dict | None = None
        self.instruments = Instruments([])  # built by start()
        self.bar = None
        self.stop = StopRequest()
        self._tick = (time.perf_counter(), 0)

    # ------------------------------------------------------------------ start
    def start(self, agent: Any, resume: bool, map_location: torch.device | str = "cpu",
              action_repeat: int = 1, instruments: bool = True,
              upgrade: Callable[[dict], dict] | None = None) -> dict | None:
        """Resume (returns the checkpoint's state, for the loop's extra parts) or start afresh; the
        run's instruments are built and attached (``action_repeat``: the divergence guard's r_max;
        ``instruments=False``: none, e.g. pretraining). ``upgrade``: turns a checkpoint of an older
        layout into today's before it is read."""
        if instruments:
            self.instruments = Instruments.build(self.cfg, agent, action_repeat)
        state = None
        if resume:
            state = self.restore(agent, map_location, upgrade)
        elif self.cfg.init_from:  # cross-task transfer: start from another run's weights
            from visrep.transfer import init_from

            init_from(agent, self.cfg.init_from, self.cfg.init_parts, record_dir=self.run_dir, seed=self.cfg.seed)
        self.instruments.start(self, agent, resumed=resume)
        return state

    def restore(self, agent: Any, map_location: torch.device | str = "cpu",
                upgrade: Callable[[dict], dict] | None = None) -> dict:
        found = checkpoint.load_newest_good(self.run_dir, map_location, warn=_warn)
        if found is None:
            raise CheckpointError(f"nothing to resume in {self.run_dir}: it has no checkpoint yet "
                                  "(start it again without --resume)")
        path, state = found
        if upgrade is not None:
            state = upgrade(state)
        with configured_hyperparameters(optimizers_of(agent)) as hyper:  # the config's lr, not the checkpoint's
            agent.load_state_dict(state["agent"])
        if hyper.changes:
            _warn(f"resume: optimizer settings from the config, not the checkpoint: {'; '.join(hyper.changes)}")
        self.counters.update(state["counters"])
        set_rng_state(state["rng"])
        if "log_rows" in state:
            self.logger.truncate_rows(state["log_rows"])
        else:  # checkpoints from before log_rows: keep what was logged up to the checkpoint's frame
            self.logger.truncate_after(self.counters["frame"])
        self.logger.purge_tensorboard_after(self.counters["frame"])
        self.instruments.load_checkpoint_state(state)
        self.instruments.rewind(self)  # e.g. trajectory snapshots above the frame go: recorded again
        state["path"] = str(path)
        return state

    # ------------------------------------------------------------------ checkpoints
    def snapshot(self) -> dict:
        """The loop's position now: counters, RNG states and log rows (what a checkpoint records)."""
        self.logger.flush()
        return {"counters": dict(self.counters), "rng": rng_state(), "log_rows": self.logger.row_counts()}

    def save(self, agent: Any, extra: dict | None = None, replay: Any = None, at: dict | None = None) -> Path:
        """Checkpoint the agent with the loop's position: now, or ``at`` (a ``snapshot()`` a loop kept
        from an earlier safe point at which the agent was as it is now: PPO's last rollout boundary)."""
        state = {"agent": agent.state_dict(), **(at or self.snapshot()), "format": 2, **(extra or {}),
                 **self.instruments.checkpoint_state()}
        frame = int(state["counters"]["frame"])
        return checkpoint.save(self.run_dir, frame, state, replay=replay, keep=self.cfg.keep_checkpoints,
                               keep_replays=self.cfg.keep_replays)

    def checkpoint_due(self) -> bool:
        """True (and the next checkpoint scheduled) once the budget position passes the next one."""
        c = self.counters
        if c["frame"] < c["next_checkpoint"]:
            return False
        step = self.cfg.checkpoint_every_frames or self.cfg.frames
        while c["next_checkpoint"] <= c["frame"]:
            c["next_checkpoint"] += step
        return True

    # ------------------------------------------------------------------ evaluation
    def evaluate_if_due(self, agent: Any, eval_env: Any) -> dict | None:
        self.instruments.safe_point(self, agent)  # the loops' safe points are the evaluation points
        c, cfg = self.counters, self.cfg
        if c["frame"] < c["next_eval"] or cfg.eval_episodes <= 0:
            return None
        video = self.run_dir / "videos" / f"eval_{c['frame']:010d}.mp4" if cfg.save_video else None
        result = evaluate(agent, eval_env, cfg.eval_episodes, cfg.seed, c["step"], video,
                          sampled_episodes=cfg.eval_sampled_episodes)
        result.pop("returns")
        self.logger.log("eval", c["frame"], {"step": c["step"], **result})
        self.logger.flush()
        self.last_eval = result
        if result["return_mean"] > c["best_return"]:
            c["best_return"] = result["return_mean"]
            save_best(self.run_dir, agent, c["frame"], result["return_mean"])
        if self.bar is not None:
            self.bar.set_postfix(eval_return=f"{result['return_mean']:.1f}")
        while c["next_eval"] <= c["frame"]:
            c["next_eval"] += cfg.eval_every_frames
        return result

    # ------------------------------------------------------------------ progress and logging
    def open_bar(self, desc: str = "", total: int | None = None, unit: str = "frame"):
        """The progress bar over the budget (``cfg.frames``, or ``total`` of ``unit``: pretraining's iterations)."""
        from tqdm import tqdm

        cfg = self.cfg
        total = cfg.frames if total is None else total
        self.bar = tqdm(total=total, initial=min(self.counters["frame"], total), unit=unit, unit_scale=True,
                        dynamic_ncols=True, disable=not cfg.progress, desc=desc or cfg.run_name or "train",
                        smoothing=0.05, mininterval=1.0)
        self._tick = (time.perf_counter(), self.counters["frame"])
        return self.bar

    def add_frames(self, frames: int) -> None:
        """One agent step of ``frames`` env frames (action repeat included)."""
        self.counters["step"] += 1
        self.counters["frame"] += int(frames)
        if self.bar is not None:
            self.bar.update(int(frames))

    def fps(self) -> float:
        """Env frames per second since the previous call."""
        now, frame = time.perf_counter(), self.counters["frame"]
        fps = (frame - self._tick[1]) / max(now - self._tick[0], 1e-9)
        self._tick = (now, frame)
        return fps

    def check(self, metrics: dict[str, float]) -> None:
        """Stop the run (one line) if an update returned a non-finite loss."""
        check_losses(metrics, f"frame {self.counters['frame']}", self.run_dir)

    def stopped_message(self) -> str:
        return f"stopped at frame {self.counters['frame']}; continue with: visrep train --resume {self.run_dir}"

    def close(self) -> None:
        self.instruments.close()
        if self.bar is not None:
            self.bar.close()
            self.bar = None
        self.logger.close()


def replay_step(session: Session, env: Any, agent: Any, replay: Any, rng: Any, obs: Any, seed_frames: int,
                action_repeat: int) -> tuple[Any, float, bool]:
    """One env step of a replay-buffer loop: a uniform random action during the first ``seed_frames``
    (drawn from ``rng``), else the agent's exploring action; the transition's latest frame into
    ``replay``; the frames counted. Returns (next obs, reward, episode ended)."""
    c = session.counters
    if c["frame"] < seed_frames:
        from visrep.train.builders import random_action

        action = random_action(rng, env.action_space)
    else:
        action = agent.act(obs, c["step"], eval_mode=False)
    obs, reward, terminated, truncated, info = env.step(action)
    replay.add(action, float(reward), obs[-replay.frame_shape[0]:], bool(terminated), bool(truncated))
    session.add_frames(int(info.get("frames", action_repeat)))
    return obs, float(reward), bool(terminated or truncated)


def _warn(message: str) -> None:
    import sys

    print(f"visrep: {message}", file=sys.stderr)


def save_best(run_dir: Path, agent: Any, frame: int, return_mean: float) -> None:
    """``best.pt``: the parts' weights at the best evaluation so far (the study's "best agent"), atomic."""
    state = {"agent": {k: m.state_dict() for k, m in agent.parts().items()}, "frame": int(frame),
             "return_mean": float(return_mean)}
    tmp = Path(run_dir) / "best.pt.tmp"
    try:
        torch.save(state, tmp)
    except (OSError, RuntimeError) as err:  # torch words a full disk as a RuntimeError
        tmp.unlink(missing_ok=True)
        if not checkpoint.disk_full(err, Path(run_dir), checkpoint.state_nbytes(state)):
            raise
        raise DiskSpaceError(Path(run_dir) / "best.pt", checkpoint.state_nbytes(state),
                             checkpoint.free_bytes(Path(run_dir)), " (the previous best.pt stays)") from None
    tmp.replace(Path(run_dir) / "best.pt")
