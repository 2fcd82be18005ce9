"""The composition root: every paradigm, ``visrep eval`` and the analyses build their parts here.

Env, encoder (its ``checkpoint`` loaded and ``freeze`` applied for every encoder), objective, agent and
replay buffer come from the config's sections through ``visrep.registry``; sizes known only at run
time (observation shape, action space) are passed on as arguments. Wiring only.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from visrep import registry
from visrep.config import Config
from visrep.utils import resolve_precision

EVAL_SEED_OFFSET = 10_000  # evaluation episodes never share a seed with training ones


def env_config(env_cfg: Any, evaluation: bool = False) -> Any:
    """The env section, or for evaluation its ``for_eval()`` (training-only shaping and early cuts
    stripped) where the env defines one."""
    return env_cfg.for_eval() if evaluation and hasattr(env_cfg, "for_eval") else env_cfg


def build_env(cfg: Config, seed: int, evaluation: bool = False):
    """The env ``cfg.env`` names; ``evaluation=True`` gives the one evaluation uses (``env_config``)."""
    from visrep.envs import make_env

    return make_env(env_config(cfg.env, evaluation), seed)


def build_eval_env(cfg: Config, seed: int | None = None):
    """The evaluation env of a run (``for_eval()`` config) for run seed ``seed`` (default ``cfg.seed``), built
    with ``seed + EVAL_SEED_OFFSET``: the one rule the loops, ``visrep eval`` and ``visrep analyze`` share (its
    episodes are ``train.evaluate.episode_seed(seed + EPISODE_SALT, i)``)."""
    return build_env(cfg, (cfg.seed if seed is None else seed) + EVAL_SEED_OFFSET, evaluation=True)


def build_encoder(cfg: Config, obs_shape: tuple):
    from visrep.encoders import make_encoder

    return make_encoder(cfg.encoder, tuple(obs_shape))


def action_spec(action_space) -> tuple[tuple[int, ...], np.dtype]:
    """(shape, dtype) of one action as the replay buffer stores it: Box -> (A,) float32,
    Discrete -> () int64."""
    from gymnasium import spaces

    if isinstance(action_space, spaces.Discrete):
        return (), np.dtype(np.int64)
    return tuple(int(d) for d in action_space.shape), np.dtype(np.float32)


def build_agent(cfg: Config, obs_space, action_space, device: torch.device):
    """Encoder -> optional objective -> agent, composed as the config says.

    ``obs_space``: the env's observation space, or just its shape (a tuple).
    """
    obs_shape = tuple(obs_space) if isinstance(obs_space, tuple) else tuple(obs_space.shape)
    encoder = build_encoder(cfg, obs_shape)
    action_shape = tuple(action_space.shape) if action_space.shape else (int(action_space.n),)
    objective = registry.factory("objective", cfg.objective.name)(cfg.objective, encoder, obs_shape, action_shape)
    make_agent = registry.factory("agent", cfg.agent.name)
    return make_agent(cfg.agent, encoder, obs_shape, action_space, device, objective=objective,
                      precision=resolve_precision(cfg.precision, device), channels_last=cfg.channels_last)


def build_replay(cfg: Config, env):
    """The replay buffer for ``env``'s observations and actions, sized by ``cfg.replay``."""
    from visrep.data.replay import ReplayBuffer

    frame_stack = int(env.get_wrapper_attr("frame_stack"))
    obs_space = env.observation_space
    action_shape, action_dtype = action_spec(env.action_space)
    return ReplayBuffer(cfg.replay.capacity, frame_shape(obs_space.shape, frame_stack), frame_stack, action_shape,
                        n_step=cfg.replay.n_step, gamma=cfg.replay.gamma, frame_dtype=obs_space.dtype,
                        action_dtype=action_dtype, seed=cfg.seed, source=f"env '{cfg.env.name}'",
                        one_step_view=needs_one_step_view(cfg))


# agents whose own representation step has dynamics heads (AIC Eq. 12-13); any objective may have one too
ONE_STEP_AGENTS = ("aic", "aic_dqn")


def needs_one_step_view(cfg: Config) -> bool:
    """Whether sampled n-step batches must carry their one-step view (``Batch.transition``): an agent with
    dynamics heads or any auxiliary objective. Others skip the extra o_{t+1} gather (DrQ-v2 at n = 3)."""
    return cfg.agent.name in ONE_STEP_AGENTS or cfg.objective.name != "none"


@dataclass
class Parts:
    """What a training loop runs on: train env, eval env, agent, device, and the env's frame facts."""

    env: Any
    eval_env: Any
    agent: Any
    device: torch.device
    action_repeat: int
    frame_stack: int

    def close(self) -> None:
        for env in (self.env, self.eval_env):
            env.close()


def build_parts(cfg: Config) -> Parts:
    """Train env (seed ``cfg.seed``), eval env (``build_eval_env``) and agent for ``cfg``."""
    from visrep.utils import resolve_device

    device = resolve_device(cfg.device)
    env = build_env(cfg, cfg.seed)
    eval_env = build_eval_env(cfg)
    agent = build_agent(cfg, env.observation_space, env.action_space, device)
    return Parts(env, eval_env, agent, device, int(env.get_wrapper_attr("action_repeat")),
                 int(env.get_wrapper_attr("frame_stack")))


@dataclass
class LoadedRun:
    """A finished or running run rebuilt from its directory: its config, the agent with a checkpoint's
    weights, the open evaluation env (the caller closes it; None when built for given spaces), the
    checkpoint's path and state."""

    cfg: Config
    agent: Any
    env: Any
    path: Path
    state: dict


def load_run(run_dir: Path, checkpoint_file: Path | None = None, device: str | torch.device = "cpu",
             overrides: tuple[str, ...] = (), seed: int | None = None, warn=None,
             spaces: tuple | None = None, encoder_file: bool = True) -> LoadedRun:
    """The one way to rebuild a run's parts from its directory (``visrep eval``, ``visrep.load``, the
    analyses, the best-agent table, frame collection along a run's checkpoints, the expert recorder):
    ``config.yaml`` with ``overrides`` (not saved back), the evaluation env of run seed ``seed`` (default
    the run's, ``build_eval_env``), the agent built for its spaces and loaded from ``checkpoint_file`` (a
    checkpoint or ``best.pt``) or the newest checkpoint that loads (a damaged newest one skipped with one
    line through ``warn``). ``spaces=(observation shape or space, action space)``: build the agent for
    these and open no env (``env`` is None). ``encoder_file=False``: do not read the encoder's pretrained
    file (``encoder.checkpoint``): the run's own weights hold the encoder, and the file may be gone."""
    from visrep import checkpoint, rundir
    from visrep.utils import resolve_device

    cfg = rundir.load_run_config(Path(run_dir), list(overrides), save=False)
    if not encoder_file and getattr(cfg.encoder, "checkpoint", ""):
        cfg = cfg.with_section("encoder", dataclasses.replace(cfg.encoder, checkpoint=""))
    where = resolve_device(str(device)) if isinstance(device, str) else device
    env = build_eval_env(cfg, seed) if spaces is None else None
    try:
        observation, action = (env.observation_space, env.action_space) if spaces is None else spaces
        agent = build_agent(cfg, observation, action, where)
        if checkpoint_file is not None:
            path, state = Path(checkpoint_file), checkpoint.load(checkpoint_file, map_location=where)
        else:
            found = checkpoint.load_newest_good(Path(run_dir), where, warn=warn)
            if found is None:
                raise checkpoint.CheckpointError(f"{run_dir} has no checkpoint to load; train it first")
            path, state = found
        load_weights(agent, state)
    except BaseException:
        if env is not None:
            env.close()
        raise
    return LoadedRun(cfg, agent, env, Path(path), state)


def load_weights(agent: Any, state: dict) -> None:
    """An agent's weights from a checkpoint's state (``agent.load_state_dict``: the whole agent, optimizers
    included) or from ``best.pt``'s (``session.save_best``: each of ``agent.parts()``' weights only)."""
    weights = state["agent"]
    if "return_mean" in state and set(weights) == set(agent.parts()):  # best.pt
        for name, module in agent.parts().items():
            module.load_state_dict(weights[name])
    else:
        agent.load_state_dict(weights)


def frame_shape(obs_shape: tuple, frame_stack: int) -> tuple:
    """Shape of one frame of a stacked observation: (C*S, H, W) -> (C, H, W); vectors keep (D*S,) -> (D,)."""
    if obs_shape[0] % frame_stack:
        raise ValueError(f"observation {obs_shape} does not split into {frame_stack} stacked frames")
    return (obs_shape[0] // frame_stack, *obs_shape[1:])


def random_action(rng: np.random.Generator, action_space) -> np.ndarray:
    """A uniform random action (the seed phase): in a Box's bounds, or one of a Discrete's ``n``."""
    from gymnasium import spaces

    if isinstance(action_space, spaces.Discrete):
        return np.asarray(int(action_space.start) + int(rng.integers(int(action_space.n))), dtype=np.int64)
    low, high = action_space.low, action_space.high
    return rng.uniform(low, high).astype(action_space.dtype)
