"""State SAC, visrep vs Stable-Baselines3, on the same DMC task, budget and thread count (issue 19).

``visrep bench sac-state [--steps 6000] [--seed-steps 1000] [--preset PRESET] [--json]``. Each contender
runs the whole training loop (random seed steps, then one update per env step, batch 256, 256-unit MLPs,
lr 3e-4, no evaluation) on visrep's own dm_control env of the preset (default ``cartpole_swingup``;
``--preset dmc/walker_walk-state-sac`` for walker; 1,000-step episodes, no action repeat), in this
process, one after the other, at the same torch thread count:

- ``visrep``: the preset ``dmc/cartpole_swingup-state-sac`` as shipped (the compiled functional
  update, wide layers in bf16 where the CPU's bf16 is fast: ``agent.mlp_precision=auto``);
- ``visrep_modules``: the same with ``agent.update_path=modules`` (the plain module path);
- ``sb3``: stable-baselines3 SAC (``MlpPolicy``, net_arch 256-256, ``ent_coef='auto'``, ``train_freq=1``),
  an optional extra (``pip install 'visrep[bench]'``); skipped with the reason when missing.

Figures: steps/s over the whole run (``steps_per_s``; visrep's includes the one-off torch.compile,
given as ``compile_s``), over the steady part (``steady_steps_per_s``: from the end of the first
episode after the seed steps to the end) and the median of the steady part's per-episode rates
(``median_episode_steps_per_s``: a neighbour's burst on a shared machine moves one episode, not the
figure); ``ratio`` is the steady visrep / sb3 rate.

``--rounds N`` (N > 1) times visrep and SB3 N times each, alternating which goes first (ABBA...), so
that a load that drifts over minutes falls on both; ``ratio`` is then the median of the rounds'
ratios, each round's listed under ``rounds``. The module path runs once (the first round).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import torch

PRESET = "dmc/cartpole_swingup-state-sac"
EPISODE = 1000  # cartpole_swingup's episode length in env steps (action repeat 1)


def _steady(marks: list[tuple[int, float]], start_step: int) -> float:
    """Steps/s between the first mark at or after ``start_step`` and the last mark."""
    marks = [m for m in marks if m[0] >= start_step]
    if len(marks) < 2:
        return float("nan")
    (s0, t0), (s1, t1) = marks[0], marks[-1]
    return (s1 - s0) / (t1 - t0)


def _median_episode(marks: list[tuple[int, float]], start_step: int) -> float:
    """The median of the per-episode steps/s between consecutive marks at or after ``start_step``."""
    import statistics

    marks = [m for m in marks if m[0] >= start_step]
    rates = [(s1 - s0) / (t1 - t0) for (s0, t0), (s1, t1) in zip(marks, marks[1:]) if t1 > t0]
    return statistics.median(rates) if rates else float("nan")


def bench_visrep(steps: int, seed_steps: int, seed: int, threads: int, overrides: tuple[str, ...] = (),
                 preset: str = PRESET) -> dict:
    """The visrep off-policy loop on the state preset; episode-end times from a wrapped logger."""
    from visrep import config
    from visrep.train.off_policy import OffPolicyTrainer

    with tempfile.TemporaryDirectory() as tmp:
        cfg = config.load(preset, [f"frames={steps}", f"seed_frames={seed_steps}", "eval_episodes=0",
                                   "checkpoint_every_frames=0", "checkpoint_replay=false", "progress=false",
                                   "tensorboard=false", f"torch_threads={threads}", f"seed={seed}",
                                   f"runs_dir={tmp}", *overrides])
        run_dir = Path(tmp) / "run"
        run_dir.mkdir()
        trainer = OffPolicyTrainer(cfg, run_dir)
        marks: list[tuple[int, float]] = []
        log = trainer.session.logger.log

        def timed_log(kind, frame, row):
            if kind == "train":
                marks.append((int(frame), time.perf_counter()))
            return log(kind, frame, row)

        trainer.session.logger.log = timed_log
        start = time.perf_counter()
        trainer.run()
        seconds = time.perf_counter() - start
        fast = getattr(trainer.agent, "fast", None)
        return {"steps_per_s": steps / seconds, "seconds": seconds,
                "steady_steps_per_s": _steady(marks, seed_steps + EPISODE),
                "median_episode_steps_per_s": _median_episode(marks, seed_steps + EPISODE),
                "update_path": fast.path if fast is not None else "modules",
                "mlp_precision": fast.precision_name if fast is not None else "fp32",
                "compile_s": round(fast.compile_seconds, 2) if fast is not None else 0.0}


def bench_sb3(steps: int, seed_steps: int, seed: int, threads: int, flush_denormal: bool = False,
              preset: str = PRESET) -> dict[str, Any]:
    """stable-baselines3 SAC with the preset's hyper-parameters on the same env build."""
    try:
        import stable_baselines3
        from stable_baselines3 import SAC
        from stable_baselines3.common.callbacks import BaseCallback
    except ImportError:
        return {"skipped": "stable-baselines3 not installed: pip install 'visrep[bench]'"}
    from visrep import config
    from visrep.train.builders import build_env

    cfg = config.load(preset, [f"seed={seed}"])
    env = build_env(cfg, seed)
    torch.set_num_threads(threads)
    torch.set_flush_denormal(flush_denormal)  # as stable-baselines3 runs by default: False
    marks: list[tuple[int, float]] = []

    class Marks(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % EPISODE == 0:
                marks.append((self.num_timesteps, time.perf_counter()))
            return True

    model = SAC("MlpPolicy", env, learning_rate=3e-4, buffer_size=1_000_000, learning_starts=seed_steps,
                batch_size=256, tau=0.005, gamma=0.99, train_freq=1, gradient_steps=1, ent_coef="auto",
                policy_kwargs={"net_arch": [256, 256]}, seed=seed, device="cpu", verbose=0)
    start = time.perf_counter()
    model.learn(total_timesteps=steps, callback=Marks())
    seconds = time.perf_counter() - start
    env.close()
    return {"steps_per_s": steps / seconds, "seconds": seconds,
            "steady_steps_per_s": _steady(marks, seed_steps + EPISODE),
            "median_episode_steps_per_s": _median_episode(marks, seed_steps + EPISODE),
            "version": stable_baselines3.__version__, "flush_denormal": flush_denormal}


def run(steps: int = 6000, seed_steps: int = 1000, threads: int = 1, sb3: bool = True, modules: bool = True,
        seed: int = 0, sb3_flush_denormal: bool = False, preset: str = PRESET, rounds: int = 1) -> dict[str, Any]:
    """All contenders as one JSON-ready dict. ``preset``: a state-SAC preset with 1,000-step episodes at
    action repeat 1 (``dmc/<task>-state-sac``); ``rounds``: see the module docstring."""
    import statistics

    if steps < seed_steps + 3 * EPISODE:
        raise ValueError(f"--steps {steps} must be at least --seed-steps + {3 * EPISODE} for a steady window")
    if rounds < 1:
        raise ValueError(f"--rounds {rounds} must be >= 1")
    result: dict[str, Any] = {"preset": preset, "steps": steps, "seed_steps": seed_steps, "torch_threads": threads,
                              "torch": torch.__version__, "rounds_run": rounds}
    ours = lambda: bench_visrep(steps, seed_steps, seed, threads, preset=preset)  # noqa: E731
    theirs = lambda: bench_sb3(steps, seed_steps, seed, threads, preset=preset)  # noqa: E731
    result["visrep"] = ours()
    if modules:
        result["visrep_modules"] = bench_visrep(steps, seed_steps, seed, threads, ("agent.update_path=modules",
                                                                                    "agent.mlp_precision=fp32"), preset)
        result["speedup_vs_modules"] = (result["visrep"]["steady_steps_per_s"]
                                        / result["visrep_modules"]["steady_steps_per_s"])
    result["sb3"] = theirs() if sb3 else {"skipped": "disabled"}
    if sb3 and sb3_flush_denormal:  # the same SB3 with visrep's denormal setting, to separate the two gains
        result["sb3_flush_denormal"] = bench_sb3(steps, seed_steps, seed, threads, True, preset)
    if "steady_steps_per_s" not in result["sb3"]:
        return result
    pairs = [(result["visrep"], result["sb3"])]
    for r in range(1, rounds):  # round 1 runs SB3 first, round 2 visrep first, ...
        if r % 2:
            b = theirs()
            pairs.append((ours(), b))
        else:
            a = ours()
            pairs.append((a, theirs()))
    ratios = [a["steady_steps_per_s"] / b["steady_steps_per_s"] for a, b in pairs]
    episode_ratios = [a["median_episode_steps_per_s"] / b["median_episode_steps_per_s"] for a, b in pairs]
    result["ratio"] = statistics.median(ratios)
    result["ratio_median_episode"] = statistics.median(episode_ratios)
    result["ratio_including_compile"] = result["visrep"]["steps_per_s"] / result["sb3"]["steps_per_s"]
    if rounds > 1:
        result["rounds"] = [{"visrep_steady": a["steady_steps_per_s"], "sb3_steady": b["steady_steps_per_s"],
                             "ratio": ra, "ratio_median_episode": re}
                            for (a, b), ra, re in zip(pairs, ratios, episode_ratios)]
    return result
