"""ViZDoom medikit speed: env steps/s with and without rendering at the training resolution, and the
DQN update with ResNet-18 in bf16 + channels_last against fp32 (docs/methods/dqn.md).

Also the replay's bytes per transition against one frame (frames stored once, stacks rebuilt).
``visrep bench vizdoom --json [--batch-size 16 --steps 512]``. One process, every figure side by side;
each rate is the best of ``repeats`` rounds (a shared VM's slow round says more about the neighbours).
"Without rendering" is ``env.step`` alone (the game still draws the last tic of each step: that frame is
the observation); "with" adds ``env.render()`` per step, as a video recorder does.
"""

from __future__ import annotations

import time

import numpy as np
import torch

SETTINGS = {"fp32": ("fp32", False), "bf16_channels_last": ("bf16", True)}


def env_rates(steps: int, repeats: int) -> dict[str, float]:
    from visrep.envs.vizdoom import VizDoomConfig, make_vizdoom

    cfg = VizDoomConfig()  # 84x84 RGB, 3 stacked frames, frame skip 4: the training resolution
    env = make_vizdoom(cfg, seed=0)
    rng = np.random.default_rng(0)
    rates = {}
    for render in (False, True):
        best = 0.0
        for _ in range(repeats):
            env.reset(seed=int(rng.integers(2**31)))
            start = time.perf_counter()
            for _ in range(steps):
                _, _, terminated, truncated, _ = env.step(int(rng.integers(4)))
                if render:
                    env.render()
                if terminated or truncated:
                    env.reset()
            best = max(best, steps / (time.perf_counter() - start))
        rates["env_steps_per_s_render" if render else "env_steps_per_s"] = best
    rates.update(replay_bytes(env))
    env.close()
    rates["env_frames_per_s"] = rates["env_steps_per_s"] * cfg.action_repeat
    return rates


def replay_bytes(env, capacity: int = 4096) -> dict[str, float]:
    """Replay bytes per transition for this env (as ``build_replay`` sizes it: each frame stored once,
    stacks rebuilt at sampling), against one frame and against storing obs and next_obs stacks."""
    from visrep.config import load
    from visrep.data.replay import naive_bytes_per_transition
    from visrep.train.builders import build_replay

    buffer = build_replay(load("vizdoom/medikit-dqn", [f"replay.capacity={capacity}"]), env)
    frame = float(np.prod(buffer.frame_shape) * buffer.frame_dtype.itemsize)
    per_transition = buffer.bytes_per_transition
    naive = naive_bytes_per_transition(buffer.frame_shape, buffer.frame_stack, (1,))
    return {"replay_bytes_per_transition": per_transition, "frame_bytes": frame,
            "replay_bytes_per_transition_vs_frame": per_transition / frame,
            "naive_stacked_bytes_per_transition": naive, "replay_vs_naive": per_transition / naive}


def dqn_update_rates(batch_size: int, repeats: int) -> dict[str, float]:
    import gymnasium as gym

    from visrep.agents.dqn import DQNConfig, make_dqn
    from visrep.encoders.resnet import ResNetConfig, make_resnet
    from visrep.types import Batch

    obs_shape = (9, 84, 84)
    g = torch.Generator().manual_seed(0)
    obs = torch.randint(0, 256, (batch_size + 1, *obs_shape), dtype=torch.uint8, generator=g)
    batch = Batch(obs[:-1], torch.randint(0, 4, (batch_size,), generator=g), torch.rand(batch_size, 1, generator=g),
                  torch.full((batch_size, 1), 0.99), obs[1:])
    rates = {}
    for name, (precision, channels_last) in SETTINGS.items():
        torch.manual_seed(0)
        encoder = make_resnet(ResNetConfig(depth=18, pool="before_last", feature_dim=256), obs_shape)
        agent = make_dqn(DQNConfig(batch_size=batch_size, double_q=True), encoder, obs_shape, gym.spaces.Discrete(4),
                         torch.device("cpu"), precision=precision, channels_last=channels_last)
        agent.update(batch, 0)  # warm-up: kernel selection, allocator
        best = 0.0
        for step in range(repeats):
            start = time.perf_counter()
            agent.update(batch, step + 1)
            best = max(best, 1.0 / (time.perf_counter() - start))
        rates[f"dqn_updates_per_s_{name}"] = best
    fast, slow = rates["dqn_updates_per_s_bf16_channels_last"], rates["dqn_updates_per_s_fp32"]
    rates["dqn_bf16_channels_last_speedup"] = fast / slow
    return rates


def run(batch_size: int = 16, repeats: int = 3, steps: int = 512) -> dict:
    """Env steps/s (with / without render) and DQN ResNet-18 updates/s (fp32 vs bf16 + channels_last)."""
    return {"batch_size": batch_size, "torch_threads": torch.get_num_threads(), **env_rates(steps, repeats),
            **dqn_update_rates(batch_size, repeats)}
