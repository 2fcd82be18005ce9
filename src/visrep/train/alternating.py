"""Alternating paradigm: AIC's greedy bootstrapping (Alg. 1) and the stepping-decoupling baseline.

docs/methods/alternating.md. Greedy (``alternate.mode=greedy``): collect random episodes, then repeat
  1. a **representation stage**: epochs over the whole buffer, every ready transition exactly once per
     epoch in a shuffled order (``ReplayBuffer.epoch_indices``, the study's "ergodic sampling"), each
     batch one ``agent.representation_update``, until the epoch-mean ``convergence_key`` improves by
     less than ``tolerance`` (relative) or ``max_epochs`` is reached;
  2. a **policy stage**: ``policy_updates`` ``agent.update`` steps on uniform batches with the encoder
     frozen (``agent.set_encoder_trainable(False)``);
  3. **collection** of ``collect_frames`` new env frames (whole episodes) with the policy;
until the frame budget is spent. Stepping decoupling (``mode=stepping``, the study's Fig. 7 baseline):
one representation update then one frozen-encoder policy update per env step, as the off-policy loop.
Initial decoupling (``mode=initial``, Fig. 7's other baseline): the random-policy seed frames, one
representation stage on them, then the encoder stays frozen and the rest of the budget is one long
collection with one policy update per env step (SAC on a pretrained, frozen encoder).

Wiring only: parts from ``builders``, resume / checkpoints / evaluation / signals from ``Session``.
Exact resume mid-stage: the counters hold the stage, cycle, epoch, batch position and running sums;
the checkpoint holds the epoch's permutation and the loop's RNG, the buffer is saved beside it.
Checkpoints: at collection episode ends when ``checkpoint_every_frames`` is due, every
``checkpoint_every_updates`` updates inside a stage, on SIGINT / SIGTERM at the next update or
episode end, and at the end.
"""

from __future__ import annotations

import math
import sys
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from visrep import checkpoint
from visrep.config import Config
from visrep.errors import CheckpointError, ConfigError
from visrep.train.builders import build_parts, build_replay
from visrep.train.drift import drift_columns
from visrep.train.evaluate import episode_seed
from visrep.train.session import Session, replay_step
from visrep.utils import generator_state, set_generator_state

COLLECT, REPRESENT, POLICY = 0, 1, 2
STAGE_NAMES = {COLLECT: "collect", REPRESENT: "represent", POLICY: "policy"}


@dataclass(frozen=True)
class AlternateConfig:
    """The ``alternate`` section: stage lengths and the representation stage's convergence rule."""

    mode: Literal["greedy", "stepping", "initial"] = "greedy"
    collect_frames: int = 10_000  # env frames collected between cycles (whole episodes)
    batch_size: int = 0  # representation-stage batch; 0: agent.batch_size
    min_epochs: int = 2  # epochs before convergence may be declared
    max_epochs: int = 20  # cap on epochs per representation stage
    tolerance: float = 0.01  # converged: (L_{e-1} - L_e) / |L_{e-1}| < tolerance, L = epoch mean
    convergence_key: str = "representation/loss"  # representation_update metric the rule reads (AIC: Eq. 14)
    policy_updates: int = 5_000  # agent.update steps per policy stage (S in Alg. 1)
    checkpoint_every_updates: int = 0  # also checkpoint inside stages; 0: stage ends / episode ends only
    drift_probe: int = 256  # transitions of the fixed batch whose feature / action drift epochs.csv logs; 0: off

    def __post_init__(self) -> None:
        for key in ("collect_frames", "min_epochs", "max_epochs", "policy_updates"):
            if getattr(self, key) < 1:
                raise ValueError(f"alternate.{key}={getattr(self, key)} must be >= 1")
        if self.min_epochs > self.max_epochs:
            raise ValueError(f"alternate.min_epochs={self.min_epochs} exceeds alternate.max_epochs={self.max_epochs}")
        if self.batch_size < 0 or self.checkpoint_every_updates < 0 or self.tolerance < 0 or self.drift_probe < 0:
            raise ValueError("alternate.batch_size, checkpoint_every_updates, tolerance and drift_probe must be >= 0")


def epoch_batches(order: np.ndarray, batch_size: int) -> list[np.ndarray]:
    """Split one epoch's order into ceil(N / B) near-equal batches (sizes differ by at most one).

    Every index lands in exactly one batch and no batch is a tiny remainder (BatchNorm encoders
    cannot train on a batch of one).
    """
    return np.array_split(order, max(1, math.ceil(len(order) / batch_size)))


def converged(prev_loss: float, loss: float, epochs_done: int, cfg: AlternateConfig) -> tuple[bool, float]:
    """The stated rule: (converged, relative improvement of the epoch-mean loss; nan for the first)."""
    improvement = (prev_loss - loss) / max(abs(prev_loss), 1e-12) if math.isfinite(prev_loss) else math.nan
    done = epochs_done >= cfg.max_epochs or (epochs_done >= cfg.min_epochs and improvement < cfg.tolerance)
    return bool(done), improvement


class AlternatingTrainer:
    def __init__(self, cfg: Config, run_dir: Path):
        if not cfg.checkpoint_replay:
            raise ConfigError("paradigm=alternating iterates the whole replay buffer, so its checkpoints must hold "
                              "it: set checkpoint_replay=true")
        if cfg.alternate.mode == "greedy" and cfg.seed_frames <= 0:
            raise ConfigError("greedy bootstrapping starts from random episodes (AIC Alg. 1, line 1): set "
                              "seed_frames > 0")
        self.cfg, self.alt, self.run_dir = cfg, cfg.alternate, Path(run_dir)
        self.session = Session(cfg, run_dir, cycle=0, stage=COLLECT, collect_until=cfg.seed_frames, epoch=0,
                               position=0, stage_updates=0, epoch_loss_sum=0.0, epoch_loss_count=0,
                               prev_epoch_loss=math.inf, rep_updates=0, policy_updates=0)
        self.parts = parts = build_parts(cfg)
        self.env, self.eval_env, self.agent, self.device = parts.env, parts.eval_env, parts.agent, parts.device
        self.action_repeat = parts.action_repeat
        self.replay = build_replay(cfg, self.env)
        self.frame_channels = self.replay.frame_shape[0]
        self.rng = np.random.default_rng(cfg.seed)  # seed-phase actions and epoch orders
        self.order = np.zeros(0, np.int64)  # the current epoch's permutation of buffer indices
        # the drift probe: fixed transitions of this representation stage and the policy's view of them
        # at its start (agents with a ``probe`` method; docs/methods/alternating.md)
        self.probe_idx = np.zeros(0, np.int64)
        self.probe_start: tuple[torch.Tensor, torch.Tensor] | None = None
        self.sums: dict[str, list[float]] = defaultdict(lambda: [0.0, 0])  # running means of a stage / epoch

    @property
    def counters(self) -> dict:
        return self.session.counters

    def save(self) -> Path:
        extra = {"action_rng": generator_state(self.rng), "epoch_order": torch.from_numpy(self.order.copy()),
                 "stage_sums": {k: list(v) for k, v in self.sums.items()}}
        if self.probe_start is not None:
            extra["drift_probe"] = {"idx": torch.from_numpy(self.probe_idx.copy()), "z": self.probe_start[0],
                                    "action": self.probe_start[1]}
        return self.session.save(self.agent, extra, replay=self.replay)

    def _restore(self, state: dict) -> None:
        set_generator_state(self.rng, state["action_rng"])
        self.order = state["epoch_order"].numpy().astype(np.int64)
        self.sums.update({k: [float(v[0]), int(v[1])] for k, v in state["stage_sums"].items()})
        if "drift_probe" in state:
            probe = state["drift_probe"]
            self.probe_idx = probe["idx"].numpy().astype(np.int64)
            self.probe_start = (probe["z"], probe["action"])
        replay_file = checkpoint.replay_path(Path(state["path"]))
        if not replay_file.is_file():
            raise CheckpointError(f"{replay_file} is missing: the alternating paradigm cannot resume without its "
                                  "buffer (start the run again without --resume)")
        self.replay.load(replay_file)

    # ------------------------------------------------------------------ the schedule
    def run(self, resume: bool = False) -> dict:
        state = self.session.start(self.agent, resume, self.device, self.action_repeat)
        if state is not None:
            self._restore(state)
        # the encoder is trainable only inside representation stages (stepping: only inside its update)
        self.agent.set_encoder_trainable(self.counters["stage"] == REPRESENT)
        s, c = self.session, self.session.counters
        stages = {COLLECT: self._collect, REPRESENT: self._represent, POLICY: self._policy}
        s.open_bar()
        try:
            with s.stop as stop:
                while True:
                    if c["stage"] == COLLECT:
                        s.evaluate_if_due(self.agent, self.eval_env)
                        if c["frame"] >= self.cfg.frames:
                            break
                    finished = stages[c["stage"]]()
                    if stop.requested:
                        self.save()
                        s.bar.write(s.stopped_message(), file=sys.stderr)
                        return {"stopped": True, "frame": c["frame"]}
                    if finished:
                        self._next_stage()
                self.save()
        finally:
            s.close()
            self.parts.close()  # the envs' renderers and simulators go with the run
        return {"stopped": False, "frame": c["frame"], "eval": s.last_eval}

    def _next_stage(self) -> None:
        """Log the stage that ended and enter the next: collect -> represent -> policy -> collect."""
        c, s = self.counters, self.session
        if self._per_step():  # one long collection stage: updates happen per env step
            return
        row = {"cycle": c["cycle"], "stage": STAGE_NAMES[c["stage"]], "step": c["step"],
               "transitions": len(self.replay)}
        if c["stage"] == REPRESENT:
            row.update(epochs=c["epoch"], updates=c["stage_updates"])
        elif c["stage"] == POLICY:
            means = self._means()
            row.update(updates=c["stage_updates"], **means, **s.instruments.columns(c["frame"], means, s.bar))
        s.logger.log("stages", c["frame"], row)
        initial_done = self.alt.mode == "initial" and c["stage"] == REPRESENT  # pretrained once: frozen for good
        c["stage"] = COLLECT if initial_done else (c["stage"] + 1) % 3
        c["stage_updates"] = c["position"] = c["epoch"] = c["epoch_loss_count"] = 0
        c["epoch_loss_sum"], c["prev_epoch_loss"] = 0.0, math.inf
        self.sums.clear()
        if c["stage"] == REPRESENT:
            self.agent.set_encoder_trainable(True)
            self.order = self.replay.epoch_indices(self.rng)
            self._start_probe()
            return
        if c["stage"] == POLICY or initial_done:
            if hasattr(self.agent, "sync_momentum"):
                self.agent.sync_momentum()
            self.agent.set_encoder_trainable(False)  # the policy stage must not move the encoder (Alg. 1 l. 13)
        if c["stage"] == COLLECT:  # collection acts with the frozen encoder of the policy just trained
            c["cycle"] += 1
            c["collect_until"] = self.cfg.frames if initial_done else c["frame"] + self.alt.collect_frames

    def _start_probe(self) -> None:
        """Fix the probe (the first ``drift_probe`` transitions of the stage's first epoch order, sorted:
        no random draw) and record what the policy reads on it before the stage moves the encoder."""
        self.probe_start = None
        if not self.alt.drift_probe or not hasattr(self.agent, "probe"):
            return
        self.probe_idx = np.sort(self.order[: self.alt.drift_probe])
        self.probe_start = tuple(t.cpu() for t in self.agent.probe(self.replay.sample_at(self.probe_idx).obs))

    def _drift(self) -> dict[str, float]:
        if self.probe_start is None:
            return {}
        now = tuple(t.cpu() for t in self.agent.probe(self.replay.sample_at(self.probe_idx).obs))
        return drift_columns(self.probe_start, now)

    def _update_done(self, metrics: dict) -> bool:
        """Finite check, running means, periodic checkpoint; True when the loop must stop now."""
        self.session.check(metrics)
        for key, value in metrics.items():
            total = self.sums[key]
            total[0], total[1] = total[0] + float(value), total[1] + 1
        self.counters["stage_updates"] += 1
        every = self.alt.checkpoint_every_updates
        if every and (self.counters["rep_updates"] + self.counters["policy_updates"]) % every == 0:
            self.save()
        return self.session.stop.requested

    def _means(self) -> dict[str, float]:
        return {k: total / max(n, 1) for k, (total, n) in sorted(self.sums.items())}

    # ------------------------------------------------------------------ stages
    def _represent(self) -> bool:
        """Ergodic epochs until convergence; True once converged (False: stopped mid-stage)."""
        c, batch_size = self.counters, self.alt.batch_size or self.cfg.agent.batch_size
        while True:
            batches = epoch_batches(self.order, batch_size)
            while c["position"] < len(batches):
                metrics = self.agent.representation_update(self.replay.sample_at(batches[c["position"]]), c["step"])
                key = self.alt.convergence_key
                if key not in metrics:
                    raise ConfigError(f"alternate.convergence_key={key!r} is not a metric of the agent's "
                                      f"representation_update; choose one of: {', '.join(sorted(metrics))}")
                c["epoch_loss_sum"] += float(metrics[key])
                c["epoch_loss_count"] += 1
                c["position"] += 1
                c["rep_updates"] += 1
                if self._update_done(metrics):
                    return False
            if self._end_epoch():
                return True

    def _end_epoch(self) -> bool:
        """Log the epoch, apply the convergence rule; start the next epoch's order unless converged."""
        c = self.counters
        loss = c["epoch_loss_sum"] / max(c["epoch_loss_count"], 1)
        c["epoch"] += 1
        done, improvement = converged(c["prev_epoch_loss"], loss, c["epoch"], self.alt)
        self.session.logger.log("epochs", c["frame"], {
            "cycle": c["cycle"], "epoch": c["epoch"], "transitions": len(self.order),
            "updates": c["epoch_loss_count"], "loss": loss, "improvement": improvement, "converged": int(done),
            **self._means(), **self._drift()})
        c["prev_epoch_loss"], c["epoch_loss_sum"], c["epoch_loss_count"], c["position"] = loss, 0.0, 0, 0
        self.sums.clear()
        if not done:
            self.order = self.replay.epoch_indices(self.rng)
        return done

    def _policy(self) -> bool:
        """``policy_updates`` SAC steps on the frozen encoder; True when done."""
        c, batch_size = self.counters, self.cfg.agent.batch_size
        while c["stage_updates"] < self.alt.policy_updates:
            metrics = self.agent.update(self.replay.sample(batch_size), c["step"])
            c["policy_updates"] += 1
            if self._update_done(metrics):
                return False
        return True

    def _collect(self) -> bool:
        """Whole episodes until the stage's frame target; True when reached (False: stopped)."""
        s, c, cfg = self.session, self.counters, self.cfg
        target = cfg.frames if self.alt.mode == "stepping" else min(c["collect_until"], cfg.frames)
        while c["frame"] < target:
            self._run_episode()
            if s.checkpoint_due() or s.stop.requested:
                self.save()
            if s.stop.requested:
                return False
            if self._per_step() and c["frame"] < cfg.frames:  # greedy: the policy moves only in
                s.evaluate_if_due(self.agent, self.eval_env)  # policy stages, so it is evaluated after them
        return True

    def _per_step(self) -> bool:
        """Updates per env step now: stepping decoupling always, initial decoupling after its one
        representation stage (cycle >= 1)."""
        return self.alt.mode == "stepping" or (self.alt.mode == "initial" and self.counters["cycle"] >= 1)

    def _run_episode(self) -> None:
        s, c, cfg = self.session, self.counters, self.cfg
        obs, _ = self.env.reset(seed=episode_seed(cfg.seed, c["episode"]))
        self.replay.add_first(obs[-self.frame_channels:])
        done, total, length, updates = False, 0.0, 0, defaultdict(list)
        while not done:
            obs, reward, done = replay_step(s, self.env, self.agent, self.replay, self.rng, obs, cfg.seed_frames,
                                            self.action_repeat)
            total, length = total + reward, length + 1
            s.instruments.observe_reward(reward)
            if self._per_step():
                self._stepping_updates(updates)
        c["episode"] += 1
        means = {k: float(np.mean(v)) for k, v in updates.items()}
        s.logger.log("train", c["frame"], {"episode": c["episode"], "cycle": c["cycle"], "episode_return": total,
                                           "episode_length": length, "fps": s.fps(), **means,
                                           **s.instruments.columns(c["frame"], means, s.bar)})

    def _stepping_updates(self, updates: dict[str, list]) -> None:
        """Per env step. Stepping decoupling: the encoder by its objectives, then the policy on the frozen
        encoder; initial decoupling (after its one representation stage): the policy only."""
        c, cfg = self.counters, self.cfg
        batch_size = self.alt.batch_size or cfg.agent.batch_size
        if (c["frame"] < cfg.seed_frames or c["step"] % cfg.update_every_steps
                or len(self.replay) < max(batch_size, cfg.agent.batch_size)):
            return
        for _ in range(cfg.updates_per_step):
            metrics = {}
            if self.alt.mode == "stepping":  # initial decoupling: the encoder stays as pretrained
                self.agent.set_encoder_trainable(True)
                metrics = self.agent.representation_update(self.replay.sample(batch_size), c["step"])
                self.agent.set_encoder_trainable(False)
                c["rep_updates"] += 1
            metrics = {**metrics, **self.agent.update(self.replay.sample(cfg.agent.batch_size), c["step"])}
            self.session.check(metrics)
            c["policy_updates"] += 1
            for key, value in metrics.items():
                updates[key].append(value)


def run(cfg: Config, run_dir: Path, resume: bool = False) -> dict:
    return AlternatingTrainer(cfg, run_dir).run(resume=resume)
