"""Imitation loop (``paradigm=imitation``): BC, ABC and VINN nearest neighbour on expert demonstrations.

Wiring only (docs/methods/imitation.md): the dataset comes through ``load_dataset`` (the Minari
recorder's ``visrep.data.minari_io.load_demos``), the eval env from ``builders.build_eval_env`` (the
pixel env of the dataset's task; its frame stack is the policy's input), the policy from
``builders.build_agent`` (``agent.name=bc`` or ``knn``), and every shared rule (resume, checkpoints,
evaluation with ``train/evaluate.py`` + ``best.pt``, signals, logging) from ``session.Session``.

**Budget and x-axis.** No environment frames are consumed in training, so for this paradigm the
Session counter ``frame`` counts *BC gradient steps* (the study's "120k training steps"), and so do
``frames``, ``eval_every_frames``, ``checkpoint_every_frames`` and ``log_every_frames``; every logged
row's x value and its ``step`` are the gradient steps taken. A kNN run takes no steps: it indexes the
demonstrations' embeddings, evaluates once at step 0 and checkpoints.

**Encoders.** ``encoder.checkpoint`` may be a ``visrep pretrain`` encoder file or run dir, or an RL
run dir (``imitation/rl_encoder.py`` exports its ``agent.encoder`` first). Frozen features (BC without
augmentation, kNN) are computed once per (dataset, encoder weights, frame stack) and cached
(``imitate.cache_dir``).
"""

from __future__ import annotations

import dataclasses
import sys
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from visrep.config import Config
from visrep.data.demos import Demos
from visrep.errors import ConfigError
from visrep.rundir import write_json
from visrep.train.builders import build_agent, build_eval_env, frame_shape
from visrep.train.session import Session
from visrep.types import Batch
from visrep.utils import generator_state, resolve_device, set_generator_state

POLICIES = ("bc", "knn")  # agent rows this loop can train: BC / ABC (imitation/bc.py), VINN (imitation/knn.py)


@dataclass(frozen=True)
class ImitateConfig:
    dataset: str = ""  # the expert dataset (written by `visrep expert`): required
    episodes: int = 0  # use the first N episodes only (0: all)
    cache_dir: str = ""  # embedding cache; "": $XDG_CACHE_HOME/visrep/embeddings
    embed_batch: int = 256  # observations per encoder pass when embedding the dataset
    probe: bool = True  # linear probe of the starting encoder's features -> states, probe.json (imitation/probe.py)

    def __post_init__(self) -> None:
        if self.episodes < 0 or self.embed_batch < 1:
            raise ValueError("imitate.episodes must be >= 0 and imitate.embed_batch >= 1")


def load_dataset(cfg: ImitateConfig) -> Demos:
    """The demonstrations ``imitate.dataset`` names (first ``imitate.episodes`` episodes, if set).

    The path may be a dataset folder, an expert run dir holding ``demos/``, or a folder of expert runs
    (``runs/imitation-<task>-expert``): the newest run in it with a dataset."""
    if not cfg.dataset:
        raise ConfigError("imitate.dataset is empty: pass imitate.dataset=PATH (an expert dataset from visrep expert)")
    from visrep.data.minari_io import load_demos

    demos = load_demos(resolve_dataset(Path(cfg.dataset)))
    if cfg.episodes:
        ids = np.unique(demos.episode)[: cfg.episodes]
        demos = demos.select(np.isin(demos.episode, ids))
        if demos.meta.get("hash"):  # a subset is another dataset for the embedding cache
            demos.meta["hash"] = f"{demos.meta['hash']}:first{cfg.episodes}"
    return demos


def resolve_dataset(path: Path) -> Path:
    """``path`` if it holds a card (itself or ``demos/``), else the newest ``*/*/demos`` below it."""
    if (path / "card.json").is_file() or (path / "demos" / "card.json").is_file():
        return path
    found = sorted(path.glob("*/*/demos/card.json"), key=lambda p: p.parent.parent.name) if path.is_dir() else []
    return found[-1].parent if found else path  # no dataset: load_demos says so in one line


def check_fits(demos: Demos, cfg: Config, obs_shape: tuple, action_shape: tuple, frame_stack: int,
               action_repeat: int | None = None) -> None:
    """One-line ConfigError when the dataset is of another task, image size, action size or action
    repeat than the env (an expert acting every 2 frames is no demonstration for a policy acting every 8)."""
    task, env_task = demos.meta.get("task"), getattr(cfg.env, "task", None)
    if task and env_task and task != env_task:
        raise ConfigError(f"imitate.dataset {cfg.imitate.dataset} is of task {task}, the env is {env_task}; "
                          f"set env.task={task} or pick that task's dataset")
    if tuple(demos.frames.shape[1:]) != frame_shape(obs_shape, frame_stack):
        raise ConfigError(f"imitate.dataset frames are {tuple(demos.frames.shape[1:])}, the env's are "
                          f"{frame_shape(obs_shape, frame_stack)}; set env.size (and the env) to the dataset's")
    if tuple(demos.actions.shape[1:]) != tuple(action_shape):
        raise ConfigError(f"imitate.dataset actions are {tuple(demos.actions.shape[1:])}, the env's "
                          f"{tuple(action_shape)}; is it this env's dataset?")
    recorded = demos.meta.get("action_repeat")
    if recorded is not None and action_repeat is not None and int(recorded) != int(action_repeat):
        raise ConfigError(f"imitate.dataset was recorded at action repeat {recorded}, the env acts every "
                          f"{action_repeat} frames; set env.action_repeat={recorded}")


def with_rl_encoder(cfg: Config, obs_shape: tuple, run_dir: Path) -> Config:
    """``cfg`` with an RL run dir in ``encoder.checkpoint`` replaced by the encoder file exported from it.

    The run's ``config.yaml`` is pointed at that file too (the file's header names the RL checkpoint), so
    ``visrep eval`` and ``--resume`` build the same encoder without reading the RL run again."""
    from visrep.imitation.rl_encoder import export_rl_encoder, is_rl_run
    from visrep.rundir import load_run_config

    source = getattr(cfg.encoder, "checkpoint", "")
    if not source or not is_rl_run(source):
        return cfg
    file = export_rl_encoder(source, cfg.encoder, obs_shape, Path(run_dir) / "source_encoder")
    if (Path(run_dir) / "config.yaml").is_file():
        load_run_config(run_dir, [f"encoder.checkpoint={file}"])
    return cfg.with_section("encoder", dataclasses.replace(cfg.encoder, checkpoint=str(file)))


class ImitationTrainer:
    def __init__(self, cfg: Config, run_dir: Path):
        from visrep.imitation.embed import dataset_hash

        self.cfg, self.run_dir = cfg, Path(run_dir)
        self.session = Session(cfg, run_dir)
        self.device = resolve_device(cfg.device)
        self.eval_env = build_eval_env(cfg)
        space = self.eval_env.observation_space
        self.frame_stack = int(self.eval_env.get_wrapper_attr("frame_stack"))
        if cfg.agent.name not in POLICIES:
            raise ConfigError(f"paradigm=imitation trains an imitation policy, not agent.name={cfg.agent.name}; "
                              f"choose agent.name={' or '.join(POLICIES)}")
        self.demos = load_dataset(cfg.imitate)
        check_fits(self.demos, cfg, space.shape, self.eval_env.action_space.shape, self.frame_stack,
                   int(self.eval_env.get_wrapper_attr("action_repeat")))
        self.agent = build_agent(with_rl_encoder(cfg, space.shape, run_dir), space, self.eval_env.action_space,
                                 self.device)
        self.rng = np.random.default_rng(cfg.seed)  # batch rows
        write_json(self.run_dir / "dataset.json", {"path": cfg.imitate.dataset, "steps": len(self.demos),
                                                   "episodes": self.demos.num_episodes,
                                                   "sha256": dataset_hash(self.demos),
                                                   "meta": {k: v for k, v in self.demos.meta.items()
                                                            if isinstance(v, (str, int, float, bool))}})

    def embeddings(self) -> np.ndarray:
        from visrep.imitation.embed import cached_embeddings

        c = self.cfg.imitate
        z, path = cached_embeddings(self.agent.encoder, self.demos, self.frame_stack, c.cache_dir, self.device,
                                    c.embed_batch)
        write_json(self.run_dir / "embeddings.json", {"cache": str(path), "rows": int(z.shape[0]),
                                                      "dim": int(z.shape[1]) if z.ndim == 2 else 0})
        return z

    def save(self) -> Path:
        return self.session.save(self.agent, {"batch_rng": generator_state(self.rng)})

    def run(self, resume: bool = False) -> dict:
        s, c, cfg = self.session, self.session.counters, self.cfg
        state = s.start(self.agent, resume, self.device)
        if state is not None:
            set_generator_state(self.rng, state["batch_rng"])
        features = None
        if cfg.imitate.probe and state is None:  # the encoder the policy starts from (imitation/probe.py)
            from visrep.imitation.probe import probe_report

            cached = not self.agent.trains or self.agent.on_features  # frozen features: the loop's cache
            write_json(self.run_dir / "probe.json", probe_report(
                self.agent.encoder, self.demos, self.frame_stack, device=self.device,
                batch_size=cfg.imitate.embed_batch, cache_dir=cfg.imitate.cache_dir if cached else None))
        if not self.agent.trains:  # nearest neighbour: index once, evaluate once
            self.agent.index(self.embeddings(), self.demos.actions)
        elif self.agent.on_features:  # BC on a frozen encoder without augmentation: encode once
            features = torch.as_tensor(self.embeddings())
        s.open_bar("imitate")
        try:
            with s.stop as stop:
                logged = defaultdict(list)
                while True:
                    s.evaluate_if_due(self.agent, self.eval_env)
                    if c["frame"] >= cfg.frames or not self.agent.trains:
                        break
                    for key, value in self._step(features).items():
                        logged[key].append(value)
                    if c["frame"] % cfg.log_every_frames == 0 or c["frame"] >= cfg.frames:
                        s.logger.log("train", c["frame"], {"step": c["step"], "steps_per_s": s.fps(),
                                                           **{k: float(np.mean(v)) for k, v in logged.items()}})
                        logged.clear()
                    if s.checkpoint_due() or stop.requested:
                        self.save()
                    if stop.requested:
                        s.bar.write(s.stopped_message(), file=sys.stderr)
                        return {"stopped": True, "frame": c["frame"]}
                self.save()
        finally:
            s.close()
            self.eval_env.close()
        return {"stopped": False, "frame": c["frame"], "eval": s.last_eval}

    def _step(self, features: torch.Tensor | None) -> dict[str, float]:
        """One BC gradient step on a uniformly drawn batch of demonstration steps."""
        rows = self.rng.integers(0, len(self.demos), self.cfg.agent.batch_size)
        action = torch.as_tensor(self.demos.actions[rows])
        if features is not None:
            metrics = self.agent.update_features(features[rows], action, self.session.counters["step"])
        else:
            obs = torch.as_tensor(self.demos.stacks(self.frame_stack, rows))
            reward = torch.as_tensor(self.demos.rewards[rows])[:, None]
            # BC reads obs and action only; next_obs is not assembled
            batch = Batch(obs, action, reward, torch.ones_like(reward), obs)
            metrics = self.agent.update(batch, self.session.counters["step"])
        self.session.check(metrics)
        self.session.add_frames(1)  # one gradient step (see the module docstring)
        return metrics


def run(cfg: Config, run_dir: Path, resume: bool = False) -> dict:
    return ImitationTrainer(cfg, run_dir).run(resume=resume)
