"""Off-policy loop (SAC, DrQ, DrQ-v2, SAC+AE, SVEA, any replay agent): seed frames, updates, evaluation.

Wiring only: the parts come from ``builders``, the shared rules (resume, checkpoints, evaluation,
signals, logging) from ``session.Session``. Budgets are environment frames. Checkpoints are taken at
episode boundaries (every episode is reset from a seed derived from its index), so a resumed run
continues exactly as if never stopped. SIGINT / SIGTERM: finish the current episode, save, exit.
Continuous (Box) and discrete actions alike: the seed phase draws uniform actions of either kind.
"""

from __future__ import annotations

import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from visrep.config import Config
from visrep.train.builders import build_parts, build_replay
from visrep.train.evaluate import episode_seed
from visrep.train.session import Session, replay_step
from visrep.utils import generator_state, set_generator_state


class OffPolicyTrainer:
    def __init__(self, cfg: Config, run_dir: Path):
        self.cfg, self.run_dir = cfg, Path(run_dir)
        self.session = Session(cfg, run_dir)
        self.parts = parts = build_parts(cfg)
        self.env, self.eval_env, self.agent, self.device = parts.env, parts.eval_env, parts.agent, parts.device
        self.action_repeat = parts.action_repeat
        self.replay = build_replay(cfg, self.env)
        self.frame_channels = self.replay.frame_shape[0]
        self.rng = np.random.default_rng(cfg.seed)  # seed-phase random actions
        # diagnostics draw their own transitions: the run's replay / torch RNG streams stay untouched
        self.diagnostics_rng = np.random.default_rng(cfg.seed + 20_000)

    @property
    def counters(self) -> dict:
        return self.session.counters

    @property
    def last_eval(self) -> dict | None:
        return self.session.last_eval

    def save(self) -> Path:
        replay = self.replay if self.cfg.checkpoint_replay else None
        return self.session.save(self.agent, {"action_rng": generator_state(self.rng)}, replay=replay)

    def run(self, resume: bool = False) -> dict:
        from visrep import checkpoint

        state = self.session.start(self.agent, resume, self.device, self.action_repeat)
        if state is not None:
            set_generator_state(self.rng, state["action_rng"])
            replay_file = checkpoint.replay_path(Path(state["path"]))
            if self.cfg.checkpoint_replay:
                if not replay_file.is_file():
                    raise checkpoint.CheckpointError(
                        f"{replay_file} is missing; resume with checkpoint_replay=false to continue with an empty "
                        "replay buffer")
                self.replay.load(replay_file)
            # checkpoint_replay=false: the buffer starts empty and updates wait until it holds a batch
        s, c, cfg = self.session, self.session.counters, self.cfg
        s.open_bar()
        try:
            with s.stop as stop:
                while True:
                    s.evaluate_if_due(self.agent, self.eval_env)
                    if c["frame"] >= cfg.frames:
                        break
                    self._run_episode()
                    if s.checkpoint_due() or stop.requested:
                        self.save()
                    if stop.requested:
                        s.bar.write(s.stopped_message(), file=sys.stderr)
                        return {"stopped": True, "frame": c["frame"]}
                self.save()
        finally:
            s.close()
            self.parts.close()  # the envs' renderers and simulators go with the run
        return {"stopped": False, "frame": c["frame"], "eval": s.last_eval}

    def _run_episode(self) -> None:
        s, c, cfg = self.session, self.session.counters, self.cfg
        obs, _ = self.env.reset(seed=episode_seed(cfg.seed, c["episode"]))
        self.replay.add_first(obs[-self.frame_channels:])
        done, total, length, updates = False, 0.0, 0, defaultdict(list)
        while not done:
            before = c["frame"]
            obs, reward, done = replay_step(s, self.env, self.agent, self.replay, self.rng, obs, cfg.seed_frames,
                                            self.action_repeat)
            total, length = total + reward, length + 1
            s.instruments.observe_reward(reward)
            if (c["frame"] >= cfg.seed_frames and c["step"] % cfg.update_every_steps == 0
                    and len(self.replay) >= cfg.agent.batch_size):
                for _ in range(cfg.updates_per_step):
                    metrics = self.agent.update(self.replay.sample(cfg.agent.batch_size), c["step"])
                    s.check(metrics)
                    for key, value in metrics.items():
                        updates[key].append(value)
                if c["frame"] // cfg.log_every_frames > before // cfg.log_every_frames:
                    self._log_q_minus_mc()
            if not done:
                s.evaluate_if_due(self.agent, self.eval_env)
        c["episode"] += 1
        means = {k: float(np.mean(v)) for k, v in updates.items()}
        s.logger.log("train", c["frame"], {"episode": c["episode"], "episode_return": total,
                                           "episode_length": length, "fps": s.fps(), **means,
                                           **s.instruments.columns(c["frame"], means, s.bar)})


    def _log_q_minus_mc(self) -> None:
        """``diagnostics/q_minus_mc`` (diagnostics.csv): Q of replayed transitions minus the discounted
        Monte-Carlo return of their finished episodes (issue 12; biased low near a time limit)."""
        if (not getattr(self.cfg.agent, "diagnostics", False) or not hasattr(self.agent, "q_values")
                or len(self.replay) == 0):
            return
        idx = self.replay.epoch_indices(self.diagnostics_rng)[: self.cfg.agent.batch_size]
        mc = self.replay.mc_returns(idx)
        finished = ~np.isnan(mc)
        if not finished.any():
            return
        q = self.agent.q_values(self.replay.sample_at(idx[finished])).numpy()[:, 0]
        self.session.logger.log("diagnostics", self.counters["frame"], {
            "step": self.counters["step"], "diagnostics/q": float(q.mean()),
            "diagnostics/mc_return": float(mc[finished].mean()),
            "diagnostics/q_minus_mc": float((q - mc[finished]).mean()),
            "diagnostics/finished_fraction": float(finished.mean())})


def run(cfg: Config, run_dir: Path, resume: bool = False) -> dict:
    return OffPolicyTrainer(cfg, run_dir).run(resume=resume)
