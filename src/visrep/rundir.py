"""Run directories: ``runs/<run_name>/seed<seed>/<timestamp>``, never overwritten.

Each holds ``config.yaml`` (the resolved config), ``manifest.json`` (versions, git commit, command) and
whatever the loop writes (``eval.csv``, ``train.csv``, ``checkpoints/``, ``tb/``, ``videos/``).
"""

from __future__ import annotations

import json
import platform
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from visrep import __version__, config


def create_run_dir(cfg: config.Config, command: list[str] | None = None) -> Path:
    base = Path(cfg.runs_dir) / (cfg.run_name or "run") / f"seed{cfg.seed}"
    stamp = time.strftime("%Y%m%d-%H%M%S")
    for n in range(1000):
        run_dir = base / (stamp if n == 0 else f"{stamp}-{n}")
        try:
            run_dir.mkdir(parents=True, exist_ok=False)
            break
        except FileExistsError:
            continue
    else:  # pragma: no cover - a thousand runs in the same second
        raise RuntimeError(f"could not create a fresh run dir under {base}")
    config.save(cfg, run_dir / "config.yaml")
    write_json(run_dir / "manifest.json", manifest(command or sys.argv))
    return run_dir


def manifest(command: list[str]) -> dict[str, Any]:
    import numpy
    import torch

    info: dict[str, Any] = {
        "visrep": __version__,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "torch": torch.__version__,
        "numpy": numpy.__version__,
        "command": command,
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "git_commit": _git_commit(),
    }
    for pkg in ("gymnasium", "dm_control", "mujoco"):
        try:
            from importlib.metadata import version

            info[pkg] = version(pkg.replace("_", "-"))
        except Exception:  # noqa: BLE001 - a missing optional package is simply not recorded
            info[pkg] = None
    return info


def _git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5,
                             cwd=Path(__file__).resolve().parent)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def write_json(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=str))
    tmp.replace(path)


def point_latest(run_dir: Path) -> None:
    """``runs/<run_name>/latest`` -> this run dir, so presets can name the newest dataset / encoder."""
    link = Path(run_dir).parent.parent / "latest"
    tmp = link.with_name("latest.tmp")
    tmp.unlink(missing_ok=True)
    tmp.symlink_to(Path(run_dir).resolve(), target_is_directory=True)
    tmp.replace(link)


def load_run_config(run_dir: Path, overrides: Sequence[str] = (), save: bool = True) -> config.Config:
    """The run's saved config; ``key=value`` overrides (e.g. a longer budget on resume) are applied
    and, with ``save``, saved back to ``config.yaml`` (an evaluation's env setting is not)."""
    path = Path(run_dir) / "config.yaml"
    if not path.is_file():
        raise config.ConfigError(f"{run_dir} is not a visrep run dir (no config.yaml)")
    import yaml

    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:  # e.g. a !!python tag: safe_load refuses it, the user gets one line
        raise config.ConfigError(f"{path} is not a plain visrep config ({str(err).splitlines()[0]}); "
                                 f"restore it from the run's manifest or start a new run") from None
    if not isinstance(data, dict):
        raise config.ConfigError(f"{path} must be a mapping of keys, got {type(data).__name__}")
    cfg = config.from_dict(data)
    if overrides:
        cfg = config.from_dict(config.merge(cfg.to_dict(), config.parse_overrides(overrides)))
        if save:
            config.save(cfg, path)
    return cfg
