"""Pretrained encoder files: save, load, freeze (docs/methods/decoupled.md, "Encoder files").

A file is ``encoder.safetensors``: the encoder's state dict plus a JSON header in the safetensors
metadata (key ``visrep``) naming the encoder config, the observation shape and how it was trained.
``encoder.checkpoint=PATH`` accepts the file or the ``visrep pretrain`` run dir that holds it.
Loading checks the encoder name and observation shape first, so a mismatch is one line naming both.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from torch import nn

from visrep import registry
from visrep.encoders.base import load_state_checked

FILE_NAME = "encoder.safetensors"
META_KEY = "visrep"


def encoder_file(path: str | Path) -> Path:
    """``path`` itself if it is a file, else ``path/encoder.safetensors``; one-line error if
    absent."""
    path = Path(path)
    candidate = path / FILE_NAME if path.is_dir() else path
    if not candidate.is_file():
        raise FileNotFoundError(
            f"no encoder file at {candidate}; pass a file or run dir written by `visrep pretrain`"
        )
    return candidate


def save_encoder(
    path: str | Path,
    encoder: nn.Module,
    cfg_dict: dict[str, Any],
    obs_shape: tuple,
    extra: dict[str, Any] | None = None,
) -> Path:
    """Write ``encoder.state_dict()`` and a metadata header to ``path`` (a file or a directory).

    Args:
        path: target file, or a directory (the file is then ``path/encoder.safetensors``).
        encoder: the module to save.
        cfg_dict: the encoder config as a plain dict (``dataclasses.asdict``), ``name`` included.
        obs_shape: (C, H, W) the encoder was trained on.
        extra: plain JSON facts to record (objective, dataset, final loss ...).
    """
    from safetensors.torch import save_file

    path = Path(path)
    path = path / FILE_NAME if path.is_dir() else path
    header = {
        "encoder": {k: list(v) if isinstance(v, tuple) else v for k, v in cfg_dict.items()},
        "obs_shape": [int(s) for s in obs_shape],
        **(extra or {}),
    }
    state = {k: v.detach().cpu().contiguous() for k, v in encoder.state_dict().items()}
    tmp = path.with_name(path.name + ".tmp")
    save_file(state, str(tmp), metadata={META_KEY: json.dumps(header, default=str)})
    tmp.replace(path)
    return path


def read_header(path: str | Path) -> dict[str, Any]:
    """The JSON header of an encoder file (``encoder``, ``obs_shape`` and any extra facts)."""
    from safetensors import safe_open

    file = encoder_file(path)
    with safe_open(str(file), framework="pt") as f:
        meta = f.metadata() or {}
    if META_KEY not in meta:
        raise ValueError(f"{file} has no visrep header; was it written by `visrep pretrain`?")
    return json.loads(meta[META_KEY])


def load_encoder_weights(encoder: nn.Module, path: str | Path) -> dict[str, Any]:
    """Load an encoder file into ``encoder`` (strict); returns its header.

    Raises ``ValueError`` when the file's observation shape differs from ``encoder``'s, or when any
    parameter key or shape does not fit.
    """
    from safetensors.torch import load_file

    file = encoder_file(path)
    header = read_header(file)
    obs_shape = tuple(getattr(encoder, "obs_shape", ()))
    if obs_shape and tuple(header["obs_shape"]) != obs_shape:
        raise ValueError(
            f"encoder file {file} was trained on observations {tuple(header['obs_shape'])}, "
            f"the env gives {obs_shape}"
        )
    load_state_checked(encoder, load_file(str(file)), str(file))
    return header


def set_trainable_(encoder: nn.Module, trainable: bool) -> nn.Module:
    """``requires_grad`` and train / eval mode of every encoder parameter and module, in place: a
    frozen (untrainable) encoder neither learns nor updates statistics (BatchNorm uses its running
    ones)."""
    encoder.requires_grad_(trainable)
    encoder.train(trainable)
    return encoder


def freeze_(encoder: nn.Module) -> nn.Module:
    """No gradients and eval mode, in place: a frozen encoder neither learns nor updates
    statistics."""
    return set_trainable_(encoder, False)


def encoder_frozen(encoder: nn.Module | None) -> bool:
    """True when the encoder has parameters and none requires a gradient (agents then learn on
    stored features / encode under ``no_grad``).

    The one definition (PPO, SAC, DrQ-v2): an encoder without parameters (``identity``, or None) is
    not frozen, as there is nothing to freeze; agents then simply pass its features through."""
    if encoder is None:
        return False
    params = list(encoder.parameters())
    return bool(params) and not any(p.requires_grad for p in params)


def build_encoder(cfg: Any, obs_shape: tuple) -> nn.Module:
    """Factory of ``cfg.name``, then ``cfg.checkpoint`` loaded and ``cfg.freeze`` applied if set.

    This is the generic path behind ``encoder.checkpoint=PATH encoder.freeze=true|false`` for any
    encoder whose config has those fields; a Random-CNN baseline is ``freeze=true`` with no
    checkpoint."""
    encoder = registry.factory("encoder", cfg.name)(cfg, tuple(obs_shape))
    checkpoint = getattr(cfg, "checkpoint", "")
    if checkpoint:
        header = read_header(checkpoint)
        if header["encoder"].get("name") != cfg.name:
            raise ValueError(
                f"encoder file {checkpoint} holds a '{header['encoder'].get('name')}' encoder, "
                f"the config asks for '{cfg.name}'"
            )
        _check_same_architecture(header["encoder"], cfg, checkpoint)
        load_encoder_weights(encoder, checkpoint)
    if getattr(cfg, "freeze", False):
        freeze_(encoder)
    return encoder


def _check_same_architecture(saved: dict[str, Any], cfg: Any, source: str) -> None:
    # options such as final_relu change behaviour without changing parameter shapes: compare them
    # all
    import dataclasses

    current = {
        k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(cfg).items()
    }
    differ = [
        f"{k}: file {saved[k]!r} vs config {current[k]!r}"
        for k in sorted(set(saved) & set(current))
        if k not in ("checkpoint", "freeze") and saved[k] != current[k]
    ]
    if differ:
        raise ValueError(
            f"encoder file {source} was trained with other encoder options ({'; '.join(differ)}); "
            f"set them to the file's values"
        )
