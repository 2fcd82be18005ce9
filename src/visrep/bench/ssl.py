"""Self-supervised pretraining speed: images/s of one ``objective_step`` (views, both branches,
backward, Adam, EMA) in fp32 eager vs bf16 autocast + channels_last on the same batch, and the share
of the bf16 matmul peak the fast path reaches.

``visrep bench ssl --json [--batch-size N --repeats R]``. ResNet-18 (512-d pooled features, as the
SSL presets) on 3 stacked 84x84 RGB frames, the objective's default heads (docs/methods/ssl.md). The
fast path is reached only through ``accel.InputPath`` (modules and batches in channels_last) and
``objective_step(precision="bf16")``; the matmul peak is ``bench.throughput.MatmulPeak``, timed
interleaved with the fast rounds so both see the same load on a shared machine.
"""

from __future__ import annotations

import torch

OBS_SHAPE = (9, 84, 84)


def _parts(objective: str, precision: str, channels_last: bool, batch_size: int):
    from visrep import accel, registry
    from visrep.encoders.resnet import ResNetConfig, make_resnet
    from visrep.types import Batch

    torch.manual_seed(0)
    encoder = make_resnet(ResNetConfig(depth=18, feature_dim=0), OBS_SHAPE)
    cfg = registry.config_class("objective", objective)()
    head = registry.factory("objective", objective)(cfg, encoder, OBS_SHAPE, (6,))
    inputs = accel.InputPath(precision, channels_last, OBS_SHAPE)
    inputs.place(encoder, head)
    optimizers = [torch.optim.Adam(encoder.parameters(), lr=1e-3), head.make_optimizer()]
    g = torch.Generator().manual_seed(0)
    obs = inputs(torch.randint(0, 256, (batch_size, *OBS_SHAPE), dtype=torch.uint8, generator=g))
    batch = Batch(obs=obs, action=torch.zeros(batch_size, 6), reward=torch.zeros(batch_size, 1),
                  discount=torch.ones(batch_size, 1), next_obs=obs)
    return encoder, head, optimizers, batch


def step_speed(objective: str, precision: str, channels_last: bool, batch_size: int, repeats: int,
               rounds: int = 3, between=None) -> float:
    """Images/s: the best of ``rounds`` timings of ``repeats`` steps (``between()`` before each round)."""
    from visrep.bench.common import rate
    from visrep.objectives.step import objective_step

    encoder, head, optimizers, batch = _parts(objective, precision, channels_last, batch_size)
    torch.manual_seed(1)  # the same view draws for every mode; rate's first call warms oneDNN's kernels up
    steps = rate(lambda _: objective_step(head, encoder, batch, optimizers, precision=precision), repeats, rounds,
                 between)
    return batch_size * steps


def step_flops(objective: str, batch_size: int) -> float:
    """FLOPs of one fp32 step (forward + backward of both branches), by torch's FlopCounterMode."""
    from torch.utils.flop_counter import FlopCounterMode

    from visrep.objectives.step import objective_step

    encoder, head, optimizers, batch = _parts(objective, "fp32", False, batch_size)
    with FlopCounterMode(display=False) as counter:
        objective_step(head, encoder, batch, optimizers)
    return float(counter.get_total_flops())


def run(batch_size: int = 32, repeats: int = 3, objective: str = "byol") -> dict:
    from visrep.bench.throughput import MatmulPeak

    result: dict = {"objective": objective, "batch_size": batch_size, "encoder": "resnet-18, 9x84x84, pooled 512",
                    "torch_threads": torch.get_num_threads()}
    result["images_per_s_fp32"] = step_speed(objective, "fp32", False, batch_size, repeats)
    peak = MatmulPeak(torch.bfloat16)
    result["images_per_s_bf16_channels_last"] = step_speed(objective, "bf16", True, batch_size, repeats,
                                                          between=peak)
    result["speedup_bf16_channels_last_vs_fp32"] = (result["images_per_s_bf16_channels_last"]
                                                    / result["images_per_s_fp32"])
    flops = step_flops(objective, batch_size)
    result["step_gflop"] = flops / 1e9
    result["gflops_fp32"] = flops / batch_size * result["images_per_s_fp32"] / 1e9
    result["gflops_bf16_channels_last"] = flops / batch_size * result["images_per_s_bf16_channels_last"] / 1e9
    result["matmul_peak_gflops_bf16"] = peak.best
    result["matmul_gflops_bf16_rounds"] = peak.rounds
    result["bf16_fraction_of_bf16_peak"] = result["gflops_bf16_channels_last"] / peak.best
    return result
