"""Heavy encoders at the settings their presets run: each path's step rate, GFLOP/s and share of the matmul
peak of the dtype it computes in, on the path the preset picks (``precision: auto`` probed, as a run
resolves it) beside the plain PyTorch fp32 path (issue 30).

``visrep bench heavy --json [--paper] [--repeats R]``. Paths (quick presets, their own batch sizes):
SAC with the quarter-width ResNet-18 (``aic/cartpole_swingup-sac-resnet18-quick``), AIC's representation
step on it (``aic/cartpole_swingup-aic-resnet18-quick``), DQN on VizDoom's quarter-width ResNet-18
(``vizdoom/medikit-dqn-quick``), BYOL on the imitation demos' quarter-width ResNet-18
(``imitation/pretrain-byol-cartpole_swingup-quick``); ``--paper`` adds the full-width versions at the
study's batch sizes (minutes on a 2-core CPU). Agents are built from the presets by ``train/builders.py``
with spaces from the preset's env facts (no simulator is started); batches are synthetic
(``bench/common.py``). Each rate is the best of ``rounds`` timings; the matmul peak of each dtype is timed
between the rounds of the paths that use it (``bench.throughput.MatmulPeak``) and reported as best and
median, since on a shared VM the rounds vary about 2×.
"""

from __future__ import annotations

import statistics
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

# (label, preset, overrides, step): step "update" (the agent's update), "representation" (AIC's
# representation step) or "ssl" (one objective_step of the preset's objective on its encoder)
QUICK = (
    ("sac_resnet18_quarter", "aic/cartpole_swingup-sac-resnet18-quick", (), "update"),
    ("aic_representation_resnet18_quarter", "aic/cartpole_swingup-aic-resnet18-quick", (), "representation"),
    ("dqn_resnet18_quarter", "vizdoom/medikit-dqn-quick", (), "update"),
    ("byol_resnet18_quarter", "imitation/pretrain-byol-cartpole_swingup-quick", (), "ssl"),
    ("byol_resnet18_quarter_joint_pass", "imitation/pretrain-byol-cartpole_swingup-quick",
     ("objective.joint_pass=true",), "ssl"),
)
PAPER = (
    ("sac_resnet18_paper", "aic/cartpole_swingup-sac-resnet18-quick",
     ("encoder.width=64", "encoder.feature_dim=1024", "agent.batch_size=128"), "update"),
    ("aic_representation_resnet18_paper", "aic/cartpole_swingup-aic-resnet18-quick",
     ("encoder.width=64", "encoder.feature_dim=1024", "agent.batch_size=128"), "representation"),
    ("dqn_resnet18_paper", "vizdoom/medikit-dqn", (), "update"),
    ("byol_resnet18_paper", "imitation/pretrain-byol-cartpole_swingup", (), "ssl"),
)
SSL_OBS = (9, 84, 84)  # the demos' 3 stacked 84x84 RGB frames


def spaces_of(cfg: Any) -> tuple[tuple[int, ...], Any]:
    """(observation shape, action space) the preset's env would give, from its config alone."""
    import gymnasium as gym

    env = cfg.env
    name = env.name
    if name == "dmc":
        from dm_control import suite  # specs only: no renderer is made

        from visrep.envs.dmc import resolved, split_task

        stack = resolved(env)["frame_stack"]
        dims = int(np.prod(suite.load(*split_task(env.task)).action_spec().shape))
        return (3 * stack, env.size, env.size), gym.spaces.Box(-1, 1, (dims,), np.float32)
    if name == "vizdoom":
        from visrep.envs.vizdoom import ACTIONS

        return (3 * int(env.frame_stack), int(env.size), int(env.size)), gym.spaces.Discrete(len(ACTIONS))
    raise ValueError(f"bench heavy has no space rule for env {name!r}")


def _agent(cfg: Any, precision: str, channels_last: bool):
    from visrep.train.builders import build_agent

    torch.manual_seed(0)
    obs_shape, space = spaces_of(cfg)
    cfg = cfg.replace(precision=precision, channels_last=channels_last, device="cpu")
    return build_agent(cfg, obs_shape, space, torch.device("cpu")), obs_shape, space


def _batch(obs_shape: tuple, space: Any, batch_size: int):
    import dataclasses

    from visrep.bench.common import pixel_batch

    if hasattr(space, "n"):  # Discrete: int64 (B,) actions
        g = torch.Generator().manual_seed(1)
        return dataclasses.replace(pixel_batch(batch_size, obs_shape, 1),
                                   action=torch.randint(0, int(space.n), (batch_size,), generator=g))
    return pixel_batch(batch_size, obs_shape, int(np.prod(space.shape)))


def make_step(cfg: Any, kind: str, precision: str, channels_last: bool) -> tuple[Callable[[int], object], int]:
    """(step(i), samples per step) of one path at one setting."""
    if kind == "ssl":
        from visrep import accel, registry
        from visrep.objectives.step import objective_step
        from visrep.train.builders import build_encoder
        from visrep.types import Batch

        torch.manual_seed(0)
        encoder = build_encoder(cfg, SSL_OBS)
        head = registry.factory("objective", cfg.objective.name)(cfg.objective, encoder, SSL_OBS, (6,))
        inputs = accel.InputPath(precision, channels_last, SSL_OBS)
        inputs.place(encoder, head)
        optimizers = [torch.optim.Adam(encoder.parameters(), lr=1e-3), head.make_optimizer()]
        size = int(cfg.pretrain.batch_size)
        g = torch.Generator().manual_seed(0)
        obs = inputs(torch.randint(0, 256, (size, *SSL_OBS), dtype=torch.uint8, generator=g))
        batch = Batch(obs=obs, action=torch.zeros(size, 6), reward=torch.zeros(size, 1),
                      discount=torch.ones(size, 1), next_obs=obs)
        return (lambda i: objective_step(head, encoder, batch, optimizers, precision=precision)), size
    agent, obs_shape, space = _agent(cfg, precision, channels_last)
    batch = _batch(obs_shape, space, int(cfg.agent.batch_size))
    method = agent.representation_update if kind == "representation" else agent.update
    return (lambda i: method(batch, i + 1)), int(cfg.agent.batch_size)


def _flops(step: Callable[[int], object]) -> float:
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as counter:
        step(0)
    return float(counter.get_total_flops())


def run(repeats: int = 2, rounds: int = 3, paper: bool = False, only: tuple[str, ...] = (), threads: int = 1) -> dict:
    """Every path of ``QUICK`` (and ``PAPER``), or those named in ``only``, on ``threads`` torch threads (one
    by default, as sweep trials run: two threads beside another job oversubscribe a 2-core machine)."""
    from visrep import config
    from visrep.bench import common
    from visrep.bench.throughput import MatmulPeak
    from visrep.utils import resolve_precision

    if threads > 0:
        torch.set_num_threads(threads)

    paths = [p for p in (*QUICK, *(PAPER if paper else ())) if not only or p[0] in only]
    peaks = {"fp32": MatmulPeak(torch.float32), "bf16": MatmulPeak(torch.bfloat16)}
    result: dict[str, Any] = {"torch_threads": torch.get_num_threads(), "repeats": repeats, "rounds": rounds,
                              "paths": {}}
    for label, preset, overrides, kind in paths:
        cfg = config.load(preset, [*overrides, "device=cpu"])
        probed = resolve_precision(cfg.precision, torch.device("cpu"))
        settings = {"probed": (probed, bool(cfg.channels_last)), "plain_fp32": ("fp32", False)}
        flops = _flops(make_step(cfg, kind, "fp32", False)[0])
        row: dict[str, Any] = {"preset": preset, "overrides": list(overrides), "step": kind,
                               "precision_config": cfg.precision, "precision_probed": probed,
                               "channels_last": bool(cfg.channels_last), "gflop_per_step": flops / 1e9}
        for name, (precision, channels_last) in settings.items():
            step, samples = make_step(cfg, kind, precision, channels_last)
            rate = common.rate(step, repeats, rounds, between=peaks[precision])
            row[f"steps_per_s_{name}"] = rate
            row[f"samples_per_s_{name}"] = rate * samples
            row[f"gflops_{name}"] = flops * rate / 1e9
            row[f"dtype_{name}"] = precision
        row["speedup_probed_vs_plain"] = row["steps_per_s_probed"] / row["steps_per_s_plain_fp32"]
        result["paths"][label] = row
    for dtype, peak in peaks.items():
        if not peak.rounds:
            peak()
        result[f"matmul_peak_gflops_{dtype}_best"] = peak.best
        result[f"matmul_peak_gflops_{dtype}_median"] = statistics.median(peak.rounds)
        result[f"matmul_peak_{dtype}_rounds"] = peak.rounds
    for row in result["paths"].values():
        for name in ("probed", "plain_fp32"):
            dtype = row[f"dtype_{name}"]
            row[f"fraction_of_{dtype}_peak_{name}"] = row[f"gflops_{name}"] / result[f"matmul_peak_gflops_{dtype}_best"]
            row[f"fraction_of_{dtype}_median_peak_{name}"] = (
                row[f"gflops_{name}"] / result[f"matmul_peak_gflops_{dtype}_median"])
    return result
