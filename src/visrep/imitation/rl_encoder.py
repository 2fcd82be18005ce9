"""An RL run's encoder as the frozen encoder of an imitation policy (issue 13, part 4a).

``encoder.checkpoint=RUN_DIR`` in an imitation run may name a visrep RL run (DrQ, SAC+AE, SVEA, CURL,
DrQ-v2, PPO: any run whose checkpoints hold ``agent.encoder``) instead of a ``visrep pretrain``
encoder file. ``encoders/pretrained.py`` reads only encoder files, so the imitation loop first
exports the run's encoder weights into one (``export_rl_encoder``), with a header naming the source
checkpoint, and builds from that file; the encoder options must match the RL run's (one line names
each difference).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import yaml

from visrep import checkpoint, registry
from visrep.encoders.base import load_state_checked
from visrep.encoders.pretrained import FILE_NAME, save_encoder
from visrep.errors import CheckpointError, ConfigError


def is_rl_run(path: str | Path) -> bool:
    """True for a run dir with checkpoints (or a checkpoint ``.pt`` file) rather than an encoder file."""
    path = Path(path)
    if path.is_file():
        return path.suffix == ".pt"
    return path.is_dir() and not (path / FILE_NAME).is_file() and checkpoint.latest(path) is not None


def export_rl_encoder(source: str | Path, encoder_cfg: Any, obs_shape: tuple, out_dir: Path) -> Path:
    """Write the encoder of ``source`` (RL run dir or checkpoint file) to ``out_dir/encoder.safetensors``.

    ``encoder_cfg``: this run's encoder section; it must match the RL run's encoder options (saved in its
    ``config.yaml``) apart from ``checkpoint`` / ``freeze``. Returns the written file.
    """
    source = Path(source)
    path = source if source.is_file() else checkpoint.latest(source)
    if path is None:
        raise CheckpointError(f"encoder.checkpoint={source}: no checkpoint in {source}/checkpoints")
    weights = checkpoint.load(path).get("agent", {}).get("encoder")
    if not isinstance(weights, dict):
        raise CheckpointError(f"encoder.checkpoint={source}: {path} holds no agent.encoder weights "
                              "(is it a visrep RL run?)")
    run_config = path.parent.parent / "config.yaml"
    options = {k: v for k, v in dataclasses.asdict(encoder_cfg).items() if k not in ("checkpoint", "freeze")}
    if run_config.is_file():
        saved = (yaml.safe_load(run_config.read_text()) or {}).get("encoder", {})
        differ = [f"{k}: run {saved[k]!r} vs config {_plain(v)!r}" for k, v in options.items()
                  if k in saved and saved[k] != _plain(v)]
        if differ:
            raise ConfigError(f"encoder.checkpoint={source} was trained with other encoder options "
                              f"({'; '.join(differ)}); set them to the run's values")
    encoder = registry.factory("encoder", encoder_cfg.name)(
        dataclasses.replace(encoder_cfg, checkpoint="", freeze=False), tuple(obs_shape))
    load_state_checked(encoder, weights, str(path))
    out_dir.mkdir(parents=True, exist_ok=True)
    return save_encoder(out_dir, encoder, {**options, "checkpoint": "", "freeze": False}, obs_shape,
                        {"source": str(path), "trained_by": "rl"})


def _plain(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value
