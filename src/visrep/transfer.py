"""Cross-task transfer: start a run from named parts of another run (docs/methods/transfer.md).

``visrep train PRESET init_from=RUN_DIR init_parts=encoder,actor,critic`` loads exactly the named
``agent.parts()`` (and the target networks that track them), leaves everything else as freshly
initialised (other parts, optimizer states), and records where it came from in ``init_from.json``.
Besides modules, an agent may name single tensors in ``transferable_tensors()`` (SAC: ``log_alpha``,
the learned temperature; without it a fine-tuned actor starts at ``init_temperature``). Shapes are
checked for every tensor before anything is loaded.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from torch import nn

from visrep import checkpoint
from visrep.config import ConfigError


class TransferError(ConfigError):
    """A bad ``init_from`` / ``init_parts``: one line naming the part, tensor and both shapes."""


def parse_parts(parts: str, valid: list[str]) -> list[str]:
    """``"encoder, critic"`` -> ["encoder", "critic"]; unknown, empty: TransferError."""
    names = [p.strip() for p in parts.split(",") if p.strip()]
    if not names:
        raise TransferError(f"init_parts is empty; choose any of: {', '.join(valid)}")
    unknown = [p for p in names if p not in valid]
    if unknown:
        raise TransferError(
            f"init_parts: unknown part '{unknown[0]}'; valid parts: {', '.join(valid)}"
        )
    return list(dict.fromkeys(names))


def resolve_source(source: str | Path) -> Path:
    """A checkpoint file, a run dir (its latest checkpoint), or a folder of run dirs such as
    ``runs/<run_name>/seed1`` (the newest run in it with a checkpoint) -> the checkpoint file."""
    path = Path(source)
    if path.is_file():
        return path
    if not path.is_dir():
        raise TransferError(f"init_from={source}: no such run dir or checkpoint file")
    found = checkpoint.latest(path)
    if found is None:  # a folder of timestamped run dirs: the newest with a checkpoint
        runs = sorted((p for p in path.iterdir() if (p / "config.yaml").is_file()), reverse=True)
        found = next((c for c in map(checkpoint.latest, runs) if c is not None), None)
    if found is None:
        raise TransferError(f"init_from={source}: no checkpoint in {path}/checkpoints or its runs")
    return found


def expand_seed(source: str, seed: int | None, record_dir: Path | None) -> str:
    """Fill a ``{seed}`` placeholder (presets: ``runs/<source run>/seed{seed}``) with the seed,
    given or read from ``record_dir/config.yaml``."""
    if "{seed}" not in source:
        return source
    if seed is None and record_dir is not None and (Path(record_dir) / "config.yaml").is_file():
        import yaml

        seed = yaml.safe_load((Path(record_dir) / "config.yaml").read_text()).get("seed")
    if seed is None:
        raise TransferError(f"init_from={source} has a {{seed}} placeholder but no seed is known")
    return source.replace("{seed}", str(seed))


def check_shapes(
    part: str, module: nn.Module, state: dict[str, torch.Tensor], source: Path
) -> None:
    """Raise TransferError unless ``state`` has exactly ``module``'s tensors, with its shapes."""
    expected = module.state_dict()
    for key, tensor in expected.items():
        if key not in state:
            raise TransferError(f"init_from: part '{part}' tensor '{key}' is missing from {source}")
        if tuple(state[key].shape) != tuple(tensor.shape):
            raise TransferError(
                f"init_from: part '{part}' tensor '{key}' has shape {tuple(state[key].shape)} in "
                f"{source} but {tuple(tensor.shape)} in this run"
            )
    extra = sorted(set(state) - set(expected))
    if extra:
        raise TransferError(
            f"init_from: part '{part}' tensor '{extra[0]}' from {source} does not exist in this run"
        )


def sync_targets(agent, part: str) -> list[str]:
    """Copy a loaded part into the target networks that track it (the agent's ``target_networks()``,
    if it has targets); returns their attribute names."""
    pairs = agent.target_networks().get(part, []) if hasattr(agent, "target_networks") else []
    names = {id(v): k for k, v in vars(agent).items() if isinstance(v, nn.Module)}
    synced = []
    for target, tracked in pairs:
        target.load_state_dict(tracked.state_dict())
        synced.append(names.get(id(target), f"{part}_target"))
    return synced


def init_from(
    agent, source: str, parts: str, record_dir: Path | None = None, seed: int | None = None
) -> dict:
    """Load ``parts`` (comma list of ``agent.parts()`` keys) from a run dir or checkpoint file.

    ``source`` may hold ``{seed}`` (see ``expand_seed``). Returns and records
    (``record_dir/init_from.json``) {source, checkpoint, parts, targets, frame}.
    """
    agent_parts = agent.parts()
    tensors = agent.transferable_tensors() if hasattr(agent, "transferable_tensors") else {}
    names = parse_parts(parts, list(agent_parts) + list(tensors))
    source = expand_seed(str(source), seed, record_dir)
    path = resolve_source(source)
    state = checkpoint.load(path)
    weights = state.get("agent", {})
    for name in names:  # check everything before changing anything
        if name not in weights:
            raise TransferError(
                f"init_from: part '{name}' is not in {path} (it holds: "
                f"{', '.join(k for k in weights if k in agent_parts) or 'no parts'})"
            )
        if name in tensors:
            if tuple(weights[name].shape) != tuple(tensors[name].shape):
                raise TransferError(f"init_from: '{name}' has shape {tuple(weights[name].shape)} in {path} "
                                    f"but {tuple(tensors[name].shape)} in this run")
        else:
            check_shapes(name, agent_parts[name], weights[name], path)
    targets = []
    for name in names:
        if name in tensors:
            with torch.no_grad():
                tensors[name].copy_(weights[name])
            continue
        agent_parts[name].load_state_dict(weights[name])
        targets += sync_targets(agent, name)
    objective = agent_parts.get("objective")
    if "encoder" in names and "objective" not in names and hasattr(objective, "sync_targets"):
        objective.sync_targets(
            agent_parts["encoder"]
        )  # e.g. CURL's key encoder starts at the loaded encoder
        targets.append("objective")
    record = {
        "source": str(source),
        "checkpoint": str(path),
        "parts": names,
        "targets": targets,
        "frame": _frame(state, path),
    }
    if record_dir is not None:
        Path(record_dir).mkdir(parents=True, exist_ok=True)
        (Path(record_dir) / "init_from.json").write_text(json.dumps(record, indent=2))
    return record


def _frame(state: dict, path: Path) -> int | None:
    counters = state.get("counters", {})
    if "frame" in counters:
        return int(counters["frame"])
    digits = "".join(ch for ch in path.stem if ch.isdigit())
    return int(digits) if digits else None
