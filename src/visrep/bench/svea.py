"""SVEA's cost on the fast path: its update against RAD's (the same SAC without the random-conv stream)
and against SVEA with PyTorch's grouped random conv, and the random conv alone, compiled vs PyTorch
(docs/methods/svea.md, "Speed").

``visrep bench svea --json [--batch-size 128]``. One process, one batch, bf16 + channels_last, the
cartpole presets' network (4-layer conv, 50-d LN + tanh, hidden 1024, actor and targets every 2
updates); every rate is the best of a few interleaved rounds (on a shared VM one slow round says more
about the neighbours than the code).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import torch

from visrep.bench.common import pixel_batch

OBS_SHAPE = (9, 84, 84)


def _agent(batch_size: int, svea: bool):
    import gymnasium as gym

    from visrep.agents.sac import SAC, SACConfig
    from visrep.encoders.conv import ConvConfig, make_conv

    torch.manual_seed(0)
    encoder = make_conv(ConvConfig(depth=4, layer_norm=True, tanh=True), OBS_SHAPE)
    cfg = SACConfig(batch_size=batch_size, augment="shift", hidden_dim=1024, svea=svea)
    return SAC(cfg, encoder, OBS_SHAPE, gym.spaces.Box(-1, 1, (1,), np.float32), torch.device("cpu"),
               precision="bf16", channels_last=True)


def run(batch_size: int = 128, repeats: int = 4, rounds: int = 4) -> dict:
    """Updates/s of RAD, SVEA and SVEA with PyTorch's random conv, and random convs/s compiled vs
    PyTorch, measured round-robin; ratios side by side."""
    from visrep import augment
    from visrep.accel import inputs, native

    batch = pixel_batch(batch_size, OBS_SHAPE, 1)
    rad, svea, svea_torch = (_agent(batch_size, s) for s in (False, True, True))
    svea_torch.svea_aug = augment.random_conv  # the plain PyTorch strong view: grouped conv, float32
    view = inputs.shift(batch.obs, 4, channels_last=True, dtype=torch.bfloat16)  # the clean stream
    steps: dict[str, Callable[[int], object]] = {
        "rad_updates_per_s": lambda i: rad.update(batch, i),
        "svea_updates_per_s": lambda i: svea.update(batch, i),
        "svea_torch_conv_updates_per_s": lambda i: svea_torch.update(batch, i),
        "random_conv_per_s_native": lambda i: inputs.random_conv(view),
        "random_conv_per_s_torch": lambda i: augment.random_conv(view),
    }
    for step in steps.values():
        step(0)  # warm-up: allocator, kernel selection, the first compile of the native kernels
    best = dict.fromkeys(steps, 0.0)
    for _ in range(rounds):  # round-robin: each contender's best round, under the same load
        for key, step in steps.items():
            start = time.perf_counter()
            for i in range(repeats):
                step(i)
            best[key] = max(best[key], repeats / (time.perf_counter() - start))
    return {"batch_size": batch_size, "torch_threads": torch.get_num_threads(), "repeats": repeats,
            "rounds": rounds, "native_kernels": native.status(), **best,
            "svea_over_rad_time": best["rad_updates_per_s"] / best["svea_updates_per_s"],
            "svea_speedup_from_native_conv": best["svea_updates_per_s"] / best["svea_torch_conv_updates_per_s"],
            "random_conv_speedup_native": best["random_conv_per_s_native"] / best["random_conv_per_s_torch"]}
