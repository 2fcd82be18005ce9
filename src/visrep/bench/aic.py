"""AIC speed: ResNet-18 SAC update and AIC representation step, bf16 + channels_last vs fp32, the share
of the bf16 matmul peak, and the momentum adaptor pass against the online pass (docs/methods/aic.md).

``visrep bench aic --json``. One process, one batch, every figure measured side by side; each rate is
the best of a few rounds (on a shared VM one slow round says more about the neighbours than the code),
and the matmul peak is timed between the bf16 rounds, under the same load.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from visrep.bench.common import pixel_batch, rate
from visrep.bench.throughput import MatmulPeak, matmul_peak

OBS_SHAPE = (9, 84, 84)
ACTION_DIM = 6
SETTINGS = {"fp32": ("fp32", False), "bf16_channels_last": ("bf16", True)}


def _encoder():
    from visrep.encoders.resnet import ResNetConfig, make_resnet

    return make_resnet(ResNetConfig(depth=18, pool="before_last", feature_dim=1024), OBS_SHAPE)  # AIC Sec. 4


def _space():
    import gymnasium as gym

    return gym.spaces.Box(-1, 1, (ACTION_DIM,), np.float32)


def _sac(precision: str, channels_last: bool, batch_size: int):
    from visrep.agents.sac import SAC, SACConfig

    torch.manual_seed(0)
    cfg = SACConfig(batch_size=batch_size, actor_update_every=1, critic_target_update_every=1)
    return SAC(cfg, _encoder(), OBS_SHAPE, _space(), torch.device("cpu"), precision=precision,
               channels_last=channels_last)


def _aic(precision: str, channels_last: bool, batch_size: int):
    from visrep.agents.aic import AICConfig, make_aic

    torch.manual_seed(0)
    cfg = AICConfig(batch_size=batch_size, actor_update_every=1, critic_target_update_every=1)
    return make_aic(cfg, _encoder(), OBS_SHAPE, _space(), torch.device("cpu"), precision=precision,
                    channels_last=channels_last)


def _flops(step: Callable[[], object]) -> float:
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as counter:
        step()
    return float(counter.get_total_flops())


def _encoder_pass(agent, module, obs: torch.Tensor) -> Callable[[int], object]:
    def step(_: int):
        with torch.no_grad():
            return agent._encode(module, obs)
    return step


def run(batch_size: int = 32, repeats: int = 3, rounds: int = 3) -> dict:
    """SAC update and AIC representation step per setting, their GFLOP/s and share of the bf16 peak,
    and the f^m / f^o forward-time ratio, on one ResNet-18 (9x84x84, flattened 4608 -> 1024 + LN)."""
    batch = pixel_batch(batch_size, OBS_SHAPE, ACTION_DIM)
    result: dict = {"batch_size": batch_size, "encoder": "resnet18 9x84x84 pool=before_last -> 1024 + LN",
                    "torch_threads": torch.get_num_threads(), "repeats": repeats, "rounds": rounds}
    peak = MatmulPeak(torch.bfloat16)
    sac_flops = _flops(lambda: _sac("fp32", False, batch_size).update(batch, 1))
    rep_flops = _flops(lambda: _aic("fp32", False, batch_size).representation_update(batch, 1))
    result["sac_update_gflop"], result["aic_representation_gflop"] = sac_flops / 1e9, rep_flops / 1e9
    for label, (precision, channels_last) in SETTINGS.items():
        between = peak if precision == "bf16" else None
        sac = _sac(precision, channels_last, batch_size)
        result[f"sac_updates_per_s_{label}"] = rate(lambda i, a=sac: a.update(batch, i), repeats, rounds, between)
        aic = _aic(precision, channels_last, batch_size)
        result[f"aic_representation_steps_per_s_{label}"] = rate(
            lambda i, a=aic: a.representation_update(batch, i), repeats, rounds, between)
        with torch.no_grad():  # nonzero adaptors: the pass as it runs after training starts
            for adaptor in aic.momentum.adaptors:
                adaptor.weight.normal_(0, 0.01)
        obs = aic.inputs.shared(batch.obs)
        online = rate(_encoder_pass(aic, aic.encoder.eval(), obs), repeats, rounds)
        momentum = rate(_encoder_pass(aic, aic.momentum, obs), repeats, rounds)
        result[f"online_pass_ms_{label}"] = 1e3 / online
        result[f"momentum_adaptor_pass_ms_{label}"] = 1e3 / momentum
        result[f"momentum_adaptor_pass_cost_vs_online_{label}"] = online / momentum
        result["adaptor_parameters"] = sum(p.numel() for p in aic.momentum.adaptors.parameters())
        result["online_encoder_parameters"] = sum(p.numel() for p in aic.encoder.parameters())
        for name, flops in (("sac_update", sac_flops), ("aic_representation", rep_flops)):
            key = "sac_updates_per_s" if name == "sac_update" else "aic_representation_steps_per_s"
            result[f"{name}_gflops_{label}"] = flops * result[f"{key}_{label}"] / 1e9
    result["matmul_peak_gflops_bf16"] = peak.best
    result["matmul_gflops_bf16_rounds"] = peak.rounds
    result["matmul_peak_gflops_fp32"] = matmul_peak(torch.float32)
    for name in ("sac_update", "aic_representation"):
        result[f"{name}_fraction_of_bf16_peak_bf16_channels_last"] = (
            result[f"{name}_gflops_bf16_channels_last"] / result["matmul_peak_gflops_bf16"])
    result["sac_speedup_bf16_vs_fp32"] = (result["sac_updates_per_s_bf16_channels_last"]
                                          / result["sac_updates_per_s_fp32"])
    result["aic_representation_speedup_bf16_vs_fp32"] = (result["aic_representation_steps_per_s_bf16_channels_last"]
                                                         / result["aic_representation_steps_per_s_fp32"])
    return result
