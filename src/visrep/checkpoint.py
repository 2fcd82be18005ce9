"""Atomic, weights_only-loadable checkpoints; the last ``keep`` survive, a crash never eats the last good one.

A checkpoint is ``checkpoints/step_<frame>.pt`` (torch.save of tensors / plain Python only, loaded with
``weights_only=True``) plus an optional sibling ``step_<frame>.replay.npz`` (loaded with
``allow_pickle=False``). ``latest`` is found by listing, so a half-written file (``*.tmp``) is ignored.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

import torch

from visrep.errors import CheckpointError  # noqa: F401 - re-exported

_PATTERN = re.compile(r"step_(\d+)\.pt$")


def checkpoint_dir(run_dir: Path) -> Path:
    return Path(run_dir) / "checkpoints"


def save(run_dir: Path, frame: int, state: dict[str, Any], replay=None, keep: int = 2) -> Path:
    """Write ``state`` (and ``replay.save(path)`` if given) atomically, then prune to ``keep`` newest."""
    folder = checkpoint_dir(run_dir)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"step_{frame:010d}.pt"
    if replay is not None:
        replay_path = path.with_suffix(".replay.npz")
        tmp = replay_path.with_name(replay_path.name + ".tmp.npz")
        replay.save(tmp)
        os.replace(tmp, replay_path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        torch.save(state, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)  # the checkpoint exists only once it is whole
    for old in list_checkpoints(run_dir)[:-keep] if keep > 0 else []:
        old.unlink(missing_ok=True)
        old.with_suffix(".replay.npz").unlink(missing_ok=True)
    return path


def list_checkpoints(run_dir: Path) -> list[Path]:
    folder = checkpoint_dir(run_dir)
    if not folder.is_dir():
        return []
    found = [p for p in folder.iterdir() if _PATTERN.search(p.name)]
    return sorted(found, key=lambda p: int(_PATTERN.search(p.name).group(1)))


def latest(run_dir: Path) -> Path | None:
    found = list_checkpoints(run_dir)
    return found[-1] if found else None


def load(path: Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    path = Path(path)
    if path.is_dir():
        found = latest(path)
        if found is None:
            raise CheckpointError(f"no checkpoint in {path}/checkpoints; was the run saved? (checkpoint_every_frames)")
        path = found
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except Exception as err:  # noqa: BLE001 - any unpickling failure means a bad file
        raise CheckpointError(
            f"cannot load checkpoint {path}: {type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"
            " (is it a visrep weights_only checkpoint? an older one may still be in the same folder)"
        ) from None


def load_newest_good(run_dir: Path, map_location: str | torch.device = "cpu",
                     warn=None) -> tuple[Path, dict[str, Any]] | None:
    """The newest checkpoint of ``run_dir`` that loads, and its state; None when there is none at all.

    A damaged one (truncated, garbage, unloadable) is skipped with one line through ``warn`` naming the
    file and the one used instead — ``keep_checkpoints`` keeps older ones for this. Raises
    ``CheckpointError`` when checkpoints exist but none loads.
    """
    found = list_checkpoints(run_dir)
    if not found:
        return None
    errors = []
    for path in reversed(found):
        try:
            state = load(path, map_location=map_location)
        except CheckpointError as err:
            errors.append(str(err))
            continue
        if errors and warn is not None:
            warn(f"{errors[0]}; using the newest checkpoint that loads instead: {path}")
        return path, state
    raise CheckpointError(f"no checkpoint in {checkpoint_dir(run_dir)} loads ({len(found)} tried; newest: "
                          f"{errors[0]})")


def replay_path(checkpoint_path: Path) -> Path:
    return Path(checkpoint_path).with_suffix(".replay.npz")
