"""PPO throughput on CarRacing: env alone, visrep raw pixels, visrep frozen features, SB3 CnnPolicy.

All four run in one process on the same env build and machine, at the study's PPO settings (batch
128,
10 epochs) with rollouts of ``steps // 2`` agent steps, so each PPO measure includes two updates.
``visrep bench ppo [--steps 512] [--json]`` (or ``python benchmarks/bench_ppo.py``).
stable-baselines3 is optional (``pip install 'visrep[bench]'``); without it its entry says skipped.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import torch


def _env(seed: int):
    from visrep.envs.car_racing import CarRacingConfig, make_car_racing

    return make_car_racing(CarRacingConfig(), seed)


def bench_env(steps: int, seed: int) -> dict[str, float]:
    """Random actions through the full wrapper stack (frame skip 8, grey, stack 4)."""
    env = _env(seed)
    env.reset(seed=seed)
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    seconds = time.perf_counter() - start
    env.close()
    return {"steps_per_s": steps / seconds, "frames_per_s": 8 * steps / seconds}


def bench_visrep(steps: int, seed: int, frozen: bool) -> dict[str, float]:
    """visrep PPO acting + rollout + updates for ``steps`` agent steps (two updates)."""
    from visrep.agents.ppo import PPOConfig, make_ppo
    from visrep.data.rollout import RolloutBuffer
    from visrep.encoders.conv6 import Conv6Config, make_conv6
    from visrep.encoders.pretrained import freeze_

    env = _env(seed)
    encoder = make_conv6(Conv6Config(), env.observation_space.shape)
    if frozen:
        freeze_(encoder)
    cfg = PPOConfig(rollout_steps=steps // 2)
    agent = make_ppo(cfg, encoder, env.observation_space.shape, env.action_space, "cpu")
    buffer = RolloutBuffer(
        cfg.rollout_steps,
        agent.stored_shape,
        agent.stored_dtype,
        agent.action_shape,
        agent.action_dtype,
    )
    obs, _ = env.reset(seed=seed)
    stored = agent.store(obs)
    update_seconds = 0.0
    start = time.perf_counter()
    for step in range(steps):
        action, sample, log_prob = agent.explore(stored)
        obs, reward, terminated, truncated, _ = env.step(action)
        next_stored = agent.store(obs)
        buffer.add(stored, sample, log_prob, reward, terminated, truncated, next_stored)
        stored = agent.store(env.reset()[0]) if terminated or truncated else next_stored
        if buffer.full:
            t0 = time.perf_counter()
            agent.update(buffer.tensors(), step)
            update_seconds += time.perf_counter() - t0
            buffer.reset()
    seconds = time.perf_counter() - start
    env.close()
    return {
        "steps_per_s": steps / seconds,
        "frames_per_s": 8 * steps / seconds,
        "update_seconds_each": update_seconds / 2,
        "rollout_obs_bytes": buffer.obs_nbytes,
    }


def bench_sb3(steps: int, seed: int) -> dict[str, Any]:
    """stable-baselines3 PPO (CnnPolicy: NatureCNN + 512 fc, Gaussian actions) on the same env."""
    try:
        from stable_baselines3 import PPO
    except ImportError:
        return {"skipped": "stable-baselines3 not installed: pip install 'visrep[bench]'"}
    import stable_baselines3

    env = _env(seed)
    model = PPO(
        "CnnPolicy",
        env,
        n_steps=steps // 2,
        batch_size=128,
        n_epochs=10,
        learning_rate=1e-3,
        gamma=0.99,
        clip_range=0.1,
        vf_coef=2.0,
        ent_coef=1e-4,
        seed=seed,
        device="cpu",
        verbose=0,
    )
    start = time.perf_counter()
    model.learn(total_timesteps=steps)
    seconds = time.perf_counter() - start
    env.close()
    return {
        "steps_per_s": steps / seconds,
        "frames_per_s": 8 * steps / seconds,
        "version": stable_baselines3.__version__,
    }


def run_ppo_bench(steps: int = 512, seed: int = 0, sb3: bool = True) -> dict[str, Any]:
    """All measures as one flat-ish dict (JSON-ready) with the machine facts needed to compare."""
    import gymnasium

    result: dict[str, Any] = {
        "steps": steps,
        "torch_threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "gymnasium": gymnasium.__version__,
        "env": "CarRacing-v3 grey 96x96, frame skip 8, stack 4",
    }
    result["env_only"] = bench_env(steps, seed)
    result["visrep_raw_pixels"] = bench_visrep(steps, seed, frozen=False)
    result["visrep_frozen_features"] = bench_visrep(steps, seed, frozen=True)
    result["sb3_cnn_policy"] = bench_sb3(steps, seed) if sb3 else {"skipped": "disabled"}
    return result


def run(steps: int = 512, seed: int = 0, sb3: bool = True) -> dict[str, Any]:
    return run_ppo_bench(steps, seed, sb3)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=512, help="agent steps per measure (even)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-sb3", action="store_true")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    result = run_ppo_bench(args.steps, args.seed, not args.no_sb3)
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key:>24}: {value}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
