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


def conv_layers_flops(obs_shape=(9, 84, 84), depth: int = 4) -> list[float]:
    """Forward FLOPs (2 x multiply-adds) of each Conv2d of the bench's DrQ encoder for one image, read from
    the output shapes of one pass (so they hold for any geometry the config gives)."""
    from torch import nn

    from visrep.encoders.conv import ConvConfig, make_conv

    encoder, layers, hooks = make_conv(ConvConfig(depth=depth), obs_shape), [], []

    def count(module, _inputs, output):
        per_output = module.in_channels // module.groups * module.kernel_size[0] * module.kernel_size[1]
        layers.append(2.0 * output[0].numel() * per_output)

    for module in encoder.modules():
        if isinstance(module, nn.Conv2d):
            hooks.append(module.register_forward_hook(count))
    with torch.no_grad():
        encoder(torch.zeros(1, *obs_shape, dtype=torch.uint8))
    for hook in hooks:
        hook.remove()
    return layers


# op-name fragments -> the part of the update they belong to (self time of each profiled op)
PROFILE_PARTS = (("conv backward", ("convolution_backward", "conv_backward", "convrelubackward")),
                 ("conv forward", ("convolution", "conv2d", "conv_")),
                 ("matmul (MLP heads)", ("addmm", "aten::mm", "bmm", "matmul")),
                 ("optimizer and target EMA", ("adam", "lerp", "optimizer")))


def _part(op: str) -> str:
    """The ``PROFILE_PARTS`` name of a profiled op (``"other"`` where no fragment matches)."""
    return next((name for name, frags in PROFILE_PARTS if any(f in op.lower() for f in frags)), "other")


def profile_update(precision: str = "bf16", channels_last: bool = True, batch_size: int = 256,
                   repeats: int = 5) -> dict:
    """Where one update's time goes: ``torch.profiler`` over ``repeats`` updates (after a warm-up), each op's
    self time summed into ``PROFILE_PARTS``, in ms per update and as a share of the update, with the
    convolutions' achieved GFLOP/s (their FLOPs from the encoder's shapes: forward passes x batch x
    ``conv_layers_flops``; a backward pass is the weight gradients of every layer and the input gradients
    of all but the first). The ten costliest ops are listed by name, as the profiler names them."""
    from torch.profiler import ProfilerActivity, profile

    agent, batch = _agent(precision, channels_last, batch_size), _batch(batch_size)
    for step in range(2):
        agent.update(batch, step)
    start = time.perf_counter()
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for step in range(repeats):
            agent.update(batch, 2 + step)
    wall_ms = (time.perf_counter() - start) * 1e3 / repeats
    events = [(e.key, e.self_cpu_time_total / 1e3 / repeats, e.count / repeats) for e in prof.key_averages()]
    total = sum(ms for _, ms, _ in events) or 1.0
    parts = {name: 0.0 for name, _ in PROFILE_PARTS} | {"other": 0.0}
    for key, ms, _ in events:
        parts[_part(key)] += ms
    layers = conv_layers_flops()
    out = {"batch_size": batch_size, "setting": f"precision={precision} channels_last={str(channels_last).lower()}",
           "wall_ms_per_update": wall_ms, "profiled_ms_per_update": total,
           "parts": {name: {"ms_per_update": ms, "share": ms / total} for name, ms in parts.items()},
           "top_ops": [{"op": k, "ms_per_update": ms, "calls_per_update": c}
                       for k, ms, c in sorted(events, key=lambda e: -e[1])[:10]],
           "conv_gflop_per_image_forward": sum(layers) / 1e9}
    return out | _conv_rates(events, layers, batch_size)


def _conv_rates(events, layers: list[float], batch_size: int) -> dict:
    """Conv GFLOP/s forward and backward, where the profiled conv ops' call counts are whole passes of
    the encoder (one call per layer per pass); empty where they are not (another kernel's naming)."""
    def busiest(part: str):
        return max(((ms, c) for k, ms, c in events if _part(k) == part), default=(0.0, 0.0))

    back_ms, back_calls = busiest("conv backward")
    fwd_ms, fwd_calls = busiest("conv forward")
    out: dict = {}
    n = len(layers)
    fwd_calls, back_calls = round(fwd_calls), round(back_calls)
    if fwd_ms > 0 and fwd_calls and fwd_calls % n == 0:
        passes = fwd_calls // n
        out["conv_forward_passes_per_update"] = passes
        out["conv_forward_gflops"] = passes * batch_size * sum(layers) / 1e9 / (fwd_ms / 1e3)
    if back_ms > 0 and back_calls and back_calls % n == 0:
        passes = back_calls // n
        flops = passes * batch_size * (2 * sum(layers) - layers[0])  # weight grads all, input grads but the first
        out["conv_backward_passes_per_update"] = passes
        out["conv_backward_gflops"] = flops / 1e9 / (back_ms / 1e3)
    return out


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


def run(batch_size: int = 256, repeats: int = 5, render: bool = True, peak_seconds: float = 10.0,
        profile: bool = False) -> dict:
    """The DrQ update's speed (fp32, bf16 + channels_last) and its share of the matmul peak, replay memory
    and render speed. ``peak_seconds``: the most one matmul-peak round may take (its size shrinks to fit).
    ``profile``: also where the fast update's time goes (``profile_update``), under ``"profile"``."""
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
    if profile:
        result["profile"] = profile_update("bf16", True, batch_size, repeats)
    return result
