"""Pixel-RL throughput: replay memory, render speed, update speed fp32 vs fast, achieved GFLOP/s.

``visrep bench throughput --json``. Everything is measured in this run, side by side, on this machine.
"""

from __future__ import annotations

import time

import numpy as np
import torch


def replay_memory(frame_shape=(3, 84, 84), frame_stack: int = 3, capacity: int = 10_000) -> dict:
    from visrep.data.replay import ReplayBuffer, naive_bytes_per_transition

    buffer = ReplayBuffer(capacity, frame_shape, frame_stack, (6,))
    return {"replay_bytes_per_transition": buffer.nbytes / capacity,
            "naive_bytes_per_transition": naive_bytes_per_transition(frame_shape, frame_stack, (6,)),
            "frame_bytes": int(np.prod(frame_shape))}


def render_fps(task: str = "cartpole_swingup", steps: int = 60) -> dict:
    from visrep.envs.dmc import DMCConfig, make_dmc

    out = {}
    for mode in ("standard", "fast"):
        env = make_dmc(DMCConfig(task=task, action_repeat=1, render=mode), seed=0)
        env.reset(seed=0)
        action = np.zeros(env.action_space.shape, np.float32)
        env.step(action)
        start = time.perf_counter()
        for _ in range(steps):
            env.step(action)
        out[f"render_fps_{mode}"] = steps / (time.perf_counter() - start)
        env.close()
    return out


def _agent(precision: str, channels_last: bool, batch_size: int, depth: int = 4):
    import gymnasium as gym

    from visrep.agents.sac import SAC, SACConfig
    from visrep.encoders.conv import ConvConfig, make_conv

    torch.manual_seed(0)
    obs_shape = (9, 84, 84)
    encoder = make_conv(ConvConfig(depth=depth), obs_shape)
    space = gym.spaces.Box(-1, 1, (6,), np.float32)
    cfg = SACConfig(batch_size=batch_size, augment="shift", actor_update_every=1, critic_target_update_every=1)
    return SAC(cfg, encoder, obs_shape, space, torch.device("cpu"), precision=precision,
               channels_last=channels_last)


def _batch(batch_size: int):
    from visrep.types import Batch

    g = torch.Generator().manual_seed(0)
    obs = torch.randint(0, 256, (batch_size, 9, 84, 84), dtype=torch.uint8, generator=g)
    return Batch(obs=obs, action=torch.rand(batch_size, 6) * 2 - 1, reward=torch.rand(batch_size, 1),
                 discount=torch.full((batch_size, 1), 0.99), next_obs=obs.roll(1, 0))


def update_speed(precision: str, channels_last: bool, batch_size: int, repeats: int, rounds: int = 3,
                 between=None, record: list | None = None) -> float:
    """Updates/s: the best of ``rounds`` timings of ``repeats`` updates, measured as ``matmul_peak``
    is (on a shared VM one slow timing says more about the neighbours than about the code).
    ``between()``, if given, runs before each round: the bench times a matmul-peak round there, so
    the update and the peak it is compared with are measured interleaved, under the same load.
    ``record``, if given, receives every round's updates/s (the spread the best is taken from)."""
    from visrep.bench.common import rate

    agent, batch = _agent(precision, channels_last, batch_size), _batch(batch_size)
    # the first call warms up the allocator and oneDNN's kernel selection
    return rate(lambda step: agent.update(batch, step), repeats, rounds, between, record)


def update_flops(batch_size: int) -> float:
    """FLOPs of one full SAC update (critic + actor + alpha), counted by torch's FlopCounterMode."""
    from torch.utils.flop_counter import FlopCounterMode

    agent, batch = _agent("fp32", False, batch_size), _batch(batch_size)
    with FlopCounterMode(display=False) as counter:
        agent.update(batch, 1)
    return float(counter.get_total_flops())


class MatmulPeak:
    """GFLOP/s of an n x n matmul, one timed round (``repeats`` products) per call; ``best`` is the
    peak so far (so the fraction of it an update reaches is not flattered by one slow timing)."""

    def __init__(self, dtype=torch.bfloat16, n: int = 4096, repeats: int = 5, round_seconds: float = 10.0):
        n = self._size(dtype, n, repeats, round_seconds)
        self.a, self.b = torch.randn(n, n, dtype=dtype), torch.randn(n, n, dtype=dtype)
        self.n, self.repeats = n, repeats
        self.a @ self.b
        self.rounds: list[float] = []

    @staticmethod
    def _size(dtype, n: int, repeats: int, round_seconds: float) -> int:
        """``n``, halved (down to 256) while a round would take over ``round_seconds`` at the rate a 256²
        product runs: on a CPU that emulates bf16 (AVX2 only, ~1 GFLOP/s) a 4096² round takes minutes."""
        small = torch.randn(256, 256, dtype=dtype)
        small @ small
        start = time.perf_counter()
        for _ in range(3):
            small @ small
        rate = 3 * 2 * 256**3 / max(time.perf_counter() - start, 1e-9)  # FLOP/s, a lower bound at large n
        while n > 256 and repeats * 2 * n**3 / rate > round_seconds:
            n //= 2
        return n

    def __call__(self) -> float:
        start = time.perf_counter()
        for _ in range(self.repeats):
            self.a @ self.b
        self.rounds.append(2 * self.n**3 * self.repeats / (time.perf_counter() - start) / 1e9)
        return self.rounds[-1]

    @property
    def best(self) -> float:
        return max(self.rounds)


def matmul_peak(dtype=torch.bfloat16, n: int = 4096, repeats: int = 5, rounds: int = 3,
                round_seconds: float = 10.0) -> float:
    """The best of ``rounds`` MatmulPeak rounds."""
    peak = MatmulPeak(dtype, n, repeats, round_seconds)
    for _ in range(rounds):
        peak()
    return peak.best


def run(batch_size: int = 256, repeats: int = 5, render: bool = True, peak_seconds: float = 10.0) -> dict:
    """The DrQ update's speed (fp32, bf16 + channels_last) and its share of the matmul peak, replay memory
    and render speed. ``peak_seconds``: the most one matmul-peak round may take (its size shrinks to fit)."""
    result: dict = {"batch_size": batch_size, "encoder": "conv depth 4, 32 ch, 9x84x84 (DrQ)",
                    "torch_threads": torch.get_num_threads()}
    result.update(replay_memory())
    if render:
        result.update(render_fps())
    from visrep.allocator import malloc_tuned, tune_malloc

    if not malloc_tuned():  # the default allocator first (same process, same batch), then the tuned one
        result["updates_per_s_fp32_default_malloc"] = update_speed("fp32", False, batch_size, repeats)
        result["updates_per_s_bf16_default_malloc"] = update_speed("bf16", True, batch_size, repeats)
    result["malloc_tuned"] = tune_malloc()
    result["updates_per_s_fp32"] = update_speed("fp32", False, batch_size, repeats)
    peak = MatmulPeak(torch.bfloat16, round_seconds=peak_seconds)  # timed between the fast update's rounds
    fast_rounds: list[float] = []
    fast = {"precision=bf16 channels_last=true": update_speed("bf16", True, batch_size, repeats, rounds=5,
                                                              between=peak, record=fast_rounds)}
    result["updates_per_s_fast_variants"] = fast
    result["fast_setting"] = max(fast, key=fast.get)
    result["updates_per_s_fast"] = fast[result["fast_setting"]]
    result["updates_per_s_fast_rounds"] = fast_rounds  # each timed right after the matmul round listed
    result["speedup_fast_vs_fp32"] = result["updates_per_s_fast"] / result["updates_per_s_fp32"]
    flops = update_flops(batch_size)
    result["update_gflop"] = flops / 1e9
    result["update_gflops_fast"] = flops * result["updates_per_s_fast"] / 1e9
    result["update_gflops_fp32"] = flops * result["updates_per_s_fp32"] / 1e9
    result["matmul_peak_gflops_bf16"] = peak.best
    result["matmul_gflops_bf16_rounds"] = peak.rounds
    result["matmul_peak_gflops_fp32"] = matmul_peak(torch.float32, round_seconds=peak_seconds)
    result["fast_fraction_of_bf16_peak"] = result["update_gflops_fast"] / result["matmul_peak_gflops_bf16"]
    return result
