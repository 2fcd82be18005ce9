"""Recording expert demonstrations from a trained run (``visrep expert``): the wiring between a run dir, its
agent (``train/builders.py``), the recording env (``envs``) and ``imitation/expert.py``'s recorder and card."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from visrep.data.minari_io import save_demos
from visrep.imitation.expert import (
    RECORD_SEED_OFFSET,
    ExpertConfig,
    pixel_env_config,
    record_successes,
    recording_env_config,
    task_name,
)


def load_expert(run_dir: Path, checkpoint_path: Path | None = None, device: Any = "cpu") -> tuple[Any, Any, Path, int]:
    """(config, agent with the checkpoint's weights, checkpoint path, frames trained) of an expert run dir."""
    from visrep import checkpoint
    from visrep.train.builders import load_run

    if checkpoint_path is None and not checkpoint.list_checkpoints(Path(run_dir)):
        raise checkpoint.CheckpointError(f"{run_dir} has no checkpoint to record from; train it first "
                                         "(visrep expert PRESET) or pass --checkpoint FILE")
    run = load_run(Path(run_dir), checkpoint_path, device)
    run.env.close()
    return run.cfg, run.agent, run.path, int(run.state.get("counters", {}).get("frame", -1))


def record_from_run(run_dir: Path, expert: ExpertConfig, checkpoint_path: Path | None = None) -> dict[str, Any]:
    """Record ``expert.episodes`` demonstrations from a trained run and write them with their card."""
    import torch

    from visrep.envs import make_env

    cfg, agent, path, frames_trained = load_expert(run_dir, checkpoint_path, torch.device("cpu"))
    env_cfg = recording_env_config(cfg.env, expert)
    seed = expert.seed if expert.seed >= 0 else cfg.seed + RECORD_SEED_OFFSET
    env = make_env(env_cfg, seed)
    try:
        episodes, rejected = record_successes(agent, env, expert.episodes, seed, expert.deterministic,
                                              expert.min_return, expert.max_attempts)
        action_repeat = int(env.get_wrapper_attr("action_repeat"))
    finally:
        env.close()
    out = Path(expert.out) if expert.out else Path(run_dir) / "demos"
    card = {
        "expert": {"run_dir": str(Path(run_dir).absolute()), "checkpoint": str(path.absolute()),
                   "agent": cfg.agent.name, "frames_trained": frames_trained, "deterministic": expert.deterministic},
        "env": dataclasses.asdict(pixel_env_config(env_cfg)),
        "expert_env": dataclasses.asdict(env_cfg),
        "action_repeat": action_repeat,
        "seed": seed,
    }
    if expert.min_return is not None:
        card["min_return"] = expert.min_return
        card["rejected"] = rejected
    return save_demos(out, episodes, task_name(cfg.env), card)

