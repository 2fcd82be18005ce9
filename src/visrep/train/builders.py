"""Build the parts a config names: env, encoder, objective, agent. Wiring only."""

from __future__ import annotations

import numpy as np
import torch

from visrep import registry
from visrep.config import Config


def build_env(cfg: Config, seed: int):
    from visrep.envs import make_env

    return make_env(cfg.env, seed)


def build_encoder(cfg: Config, obs_shape: tuple):
    from visrep.encoders import make_encoder

    return make_encoder(cfg.encoder, obs_shape)


def build_agent(cfg: Config, obs_space, action_space, device: torch.device):
    """Encoder -> optional objective -> agent, composed as the config says."""
    obs_shape = tuple(obs_space.shape)
    encoder = build_encoder(cfg, obs_shape)
    action_shape = tuple(action_space.shape) if action_space.shape else (int(action_space.n),)
    objective = registry.factory("objective", cfg.objective.name)(cfg.objective, encoder, obs_shape, action_shape)
    make_agent = registry.factory("agent", cfg.agent.name)
    return make_agent(cfg.agent, encoder, obs_shape, action_space, device, objective=objective,
                      precision=cfg.precision, channels_last=cfg.channels_last)


def frame_shape(obs_shape: tuple, frame_stack: int) -> tuple:
    """Shape of one frame of a stacked observation: (C*S, H, W) -> (C, H, W); vectors keep (D*S,) -> (D,)."""
    if obs_shape[0] % frame_stack:
        raise ValueError(f"observation {obs_shape} does not split into {frame_stack} stacked frames")
    return (obs_shape[0] // frame_stack, *obs_shape[1:])


def random_action(rng: np.random.Generator, action_space) -> np.ndarray:
    low, high = action_space.low, action_space.high
    return rng.uniform(low, high).astype(action_space.dtype)
