"""Atomic, weights_only-loadable checkpoints; the last ``keep`` survive, a crash never eats the last good one.

A checkpoint is ``checkpoints/step_<frame>.pt`` (torch.save of tensors / plain Python only, loaded with
``weights_only=True``) plus an optional sibling ``step_<frame>.replay.npz`` (loaded with
``allow_pickle=False``). ``latest`` is found by listing, so a half-written file (``*.tmp``) is ignored.
"""

from __future__ import annotations

import errno
import os
import re
import shutil
from pathlib import Path
from typing import Any

import torch

from visrep.errors import CheckpointError, DiskSpaceError  # noqa: F401 - re-exported

_PATTERN = re.compile(r"step_(\d+)\.pt$")


def checkpoint_dir(run_dir: Path) -> Path:
    return Path(run_dir) / "checkpoints"


# Headroom a checkpoint needs beyond its own bytes (the logs, best.pt, the file system's own blocks):
# 64 MiB, or 2 % of a smaller file system.
HEADROOM = 64 * 2**20
_FULL = (errno.ENOSPC, errno.EDQUOT)


def save(run_dir: Path, frame: int, state: dict[str, Any], replay=None, keep: int = 2,
         keep_replays: int = 0) -> Path:
    """Write ``state`` (and ``replay.save(path)`` if given) atomically, then prune to ``keep`` newest
    (``keep_replays`` > 0: only the newest that many keep their replay file).

    The space it needs is checked first; when it is short, older checkpoints and replays go (never the
    newest whole one) and, if that is not enough, ``DiskSpaceError`` names the file and the space before
    anything is written. A write that still meets a full disk removes its partial files and raises the same.
    """
    folder = checkpoint_dir(run_dir)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"step_{frame:010d}.pt"
    need = state_nbytes(state) + int(getattr(replay, "saved_nbytes", 0) or 0)  # any object with save(path)
    make_room(run_dir, path, need)
    replay_file = path.with_suffix(".replay.npz")
    tmp = path.with_name(path.name + ".tmp")
    try:
        if replay is not None:
            replay_tmp = replay_file.with_name(replay_file.name + ".tmp.npz")
            replay.save(replay_tmp)  # removes its own partial file when the disk fills
            os.replace(replay_tmp, replay_file)
        with open(tmp, "wb") as f:
            torch.save(state, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)  # the checkpoint exists only once it is whole
    except (OSError, RuntimeError) as err:
        for partial in (tmp, replay_file.with_name(replay_file.name + ".tmp.npz"),
                        replay_file.with_name(replay_file.name + ".tmp.npz.tmp")):
            partial.unlink(missing_ok=True)
        if not path.exists():
            replay_file.unlink(missing_ok=True)
        if not disk_full(err, folder, need):
            raise
        kept = latest(run_dir)
        what = f"{err.strerror} writing {Path(err.filename).name}" if isinstance(err, OSError) and err.filename else (
            "the disk filled while writing it")
        raise DiskSpaceError(path, need + headroom(folder), free_bytes(folder),
                             f" ({what}; the last good checkpoint stays: {kept})") from None
    prune(run_dir, keep, keep_replays)
    return path


def prune(run_dir: Path, keep: int, keep_replays: int = 0) -> None:
    """Keep the ``keep`` newest checkpoints (``keep`` <= 0: all); ``keep_replays`` > 0: only the newest
    that many keep their replay file."""
    found = list_checkpoints(run_dir)
    for old in found[:-keep] if keep > 0 else []:
        old.unlink(missing_ok=True)
        old.with_suffix(".replay.npz").unlink(missing_ok=True)
    if keep_replays > 0:
        for old in list_checkpoints(run_dir)[:-keep_replays]:
            old.with_suffix(".replay.npz").unlink(missing_ok=True)


def drop_replays(run_dir: Path) -> int:
    """Delete every checkpoint's replay file (a finished run does not resume); returns the bytes freed."""
    freed = 0
    for path in list_checkpoints(run_dir):
        replay_file = path.with_suffix(".replay.npz")
        if replay_file.is_file():
            freed += replay_file.stat().st_size
            replay_file.unlink()
    return freed


def state_nbytes(state: Any) -> int:
    """About the bytes ``torch.save`` writes for ``state``: its tensors' bytes plus a margin for the rest."""
    total = 0
    stack = [state]
    while stack:
        item = stack.pop()
        if isinstance(item, torch.Tensor):
            total += item.numel() * item.element_size()
        elif isinstance(item, dict):
            stack.extend(item.values())
        elif isinstance(item, (list, tuple)):
            stack.extend(item)
    return total + 2**20


def free_bytes(folder: Path) -> int:
    return shutil.disk_usage(folder).free


def headroom(folder: Path) -> int:
    return min(HEADROOM, shutil.disk_usage(folder).total // 50)


def disk_full(err: BaseException, folder: Path, need: int) -> bool:
    """Whether a failed write (its partial file already removed) met a full disk: ENOSPC / EDQUOT, or a
    ``torch.save`` RuntimeError (torch words a short write as "unexpected pos") where less than the write
    needed is free."""
    seen: BaseException | None = err
    while seen is not None:  # torch raises its RuntimeError while handling the OSError of the short write
        if isinstance(seen, OSError) and seen.errno in _FULL:
            return True
        seen = seen.__cause__ or seen.__context__
    return isinstance(err, RuntimeError) and shutil.disk_usage(folder).free < need + headroom(folder)


def make_room(run_dir: Path, path: Path, need: int) -> None:
    """Ensure ``need`` bytes (plus ``headroom``) are free before writing ``path``: when short, drop older
    checkpoints and the replays of all but the newest (the newest whole checkpoint always stays); raise
    ``DiskSpaceError`` when even that is not enough."""
    folder = checkpoint_dir(run_dir)
    need += headroom(folder)
    if free_bytes(folder) >= need:
        return
    prune(run_dir, keep=1)
    if free_bytes(folder) >= need:
        return
    raise DiskSpaceError(path, need, free_bytes(folder),
                         f" (checked before writing; the last good checkpoint stays: {latest(run_dir)})")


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
