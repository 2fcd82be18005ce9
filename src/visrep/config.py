"""Configuration: YAML presets (``yaml.safe_load``), strict ``key=value`` overrides, frozen dataclasses.

A config is a tree: top-level run keys (``TrainConfig``) plus *sections*. A *named* section (``env``,
``encoder``, ``agent``, ``objective``) picks its schema by its ``name`` key through ``visrep.registry``;
a *fixed* section (``replay``, ``pretrain``, ...) always has the same schema. Every key is checked
against its schema: an unknown key or a wrong value is a one-line ``ConfigError`` naming the fix.
Runtime facts (observation shape, action space) are never written back into a config.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import yaml

from visrep import registry
from visrep.errors import ConfigError, close_match_hint  # noqa: F401 - re-exported


@dataclass(frozen=True)
class TrainConfig:
    """Top-level run keys. Budgets and intervals are in environment frames (action repeat included)."""

    paradigm: str = "off_policy"  # a row of registry.PARADIGMS (off_policy | on_policy | ...)
    seed: int = 1
    device: str = "cpu"  # cpu | cuda | cuda:N | auto
    precision: Literal["fp32", "bf16", "auto"] = "fp32"  # bf16 autocast for network passes (CPU and GPU);
    # auto: bf16 where this device runs it faster than fp32 (probed, utils.resolve_precision), else fp32
    channels_last: bool = False
    frames: int = 100_000
    seed_frames: int = 4_000  # random-policy frames before learning starts
    update_every_steps: int = 1  # agent steps between updates
    updates_per_step: int = 1
    eval_every_frames: int = 10_000
    eval_episodes: int = 10
    eval_sampled_episodes: int = 0  # > 0: each evaluation also runs this many sampled-policy episodes; 0: off
    checkpoint_every_frames: int = 50_000  # 0: only at the end (and on SIGINT/SIGTERM)
    keep_checkpoints: int = 2
    keep_replays: int = 0  # > 0: only the newest N checkpoints keep their replay file (0: every kept one)
    log_every_frames: int = 1_000
    save_video: bool = False
    tensorboard: bool = True
    progress: bool = True
    torch_threads: int = 0  # 0: leave torch's default
    flush_denormal: bool = False  # CPU: denormal floats as zero (Adam's second moments of tiny gradients
    # drift into them and cost ~4x per op; docs/methods/sac.md "The fast state update"); no-op where unsupported
    runs_dir: str = "runs"
    run_name: str = ""  # default: the preset name
    init_from: str = ""  # run dir (or checkpoint file) to initialise weights from
    init_parts: str = "encoder,actor,critic"
    checkpoint_replay: bool = True  # store the replay buffer with each checkpoint (needed for exact resume)
    trajectory_every_frames: int = 0  # last conv weight to trajectory/ every N frames (AIC Fig. 10); 0: off
    # the divergence guard of value-based agents (train/divergence.py, docs/methods/divergence.md)
    divergence_guard: bool = True
    divergence_window: int = 20  # logged rows per half of the critic-loss trend
    divergence_loss_factor: float = 10.0  # warn when the loss mean grows by more than this over a window
    divergence_r_max: float = 0.0  # reward bound per agent step; 0: action_repeat (dmc), else the max |r| seen

    def __post_init__(self):
        for key in ("frames", "eval_every_frames", "update_every_steps", "updates_per_step", "keep_checkpoints"):
            if getattr(self, key) <= 0:
                raise ValueError(f"{key}={getattr(self, key)} must be positive")
        for key in ("seed_frames", "eval_episodes", "eval_sampled_episodes", "checkpoint_every_frames", "torch_threads",
                    "trajectory_every_frames"):
            if getattr(self, key) < 0:
                raise ValueError(f"{key}={getattr(self, key)} must be >= 0")
        if self.divergence_window < 1:
            raise ValueError(f"divergence_window={self.divergence_window} must be >= 1 (rows per half of the trend)")
        if not self.divergence_loss_factor > 1.0:  # nan fails too
            raise ValueError(f"divergence_loss_factor={self.divergence_loss_factor} must be > 1 (a growth factor)")
        if not 0.0 <= self.divergence_r_max < float("inf"):
            raise ValueError(f"divergence_r_max={self.divergence_r_max} must be a finite number >= 0 (0: derive it)")


NAMED_SECTIONS = ("env", "encoder", "agent", "objective")
DEFAULT_NAMES = {"env": "dmc", "encoder": "conv", "agent": "sac", "objective": "none"}


class Config:
    """Frozen view of a resolved config: ``cfg.seed``, ``cfg.agent.lr`` ... Use ``to_dict`` to save.

    It holds the named sections, the fixed sections its paradigm declares (``registry.PARADIGMS``)
    and those its preset names; any other registered fixed section reads as its defaults
    (``cfg.pretrain`` of a run that never pretrains) without being written to ``config.yaml``.
    """

    __slots__ = ("_top", "_sections")

    def __init__(self, top: TrainConfig, sections: dict[str, Any]):
        object.__setattr__(self, "_top", top)
        object.__setattr__(self, "_sections", dict(sections))

    def __getattr__(self, key: str) -> Any:
        sections = object.__getattribute__(self, "_sections")
        if key in sections:
            return sections[key]
        if key in registry.SECTIONS:
            return registry.section_class(key)()
        return getattr(object.__getattribute__(self, "_top"), key)

    def has_section(self, name: str) -> bool:
        return name in self._sections

    def __setattr__(self, key: str, value: Any) -> None:
        raise dataclasses.FrozenInstanceError(f"config is frozen; cannot set '{key}'")

    def replace(self, **top_changes: Any) -> Config:
        return Config(dataclasses.replace(self._top, **top_changes), self._sections)

    def with_section(self, name: str, section: Any) -> Config:
        """A copy with section ``name`` replaced (e.g. ``dataclasses.replace(cfg.encoder, ...)``)."""
        return Config(self._top, {**self._sections, name: section})

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self._top)
        for name, section in self._sections.items():
            out[name] = _section_to_dict(section)
        return out


def _section_to_dict(section: Any) -> dict[str, Any]:
    data = dataclasses.asdict(section)
    return {k: list(v) if isinstance(v, tuple) else v for k, v in data.items()}


# ---------------------------------------------------------------- presets
def preset_root() -> Path:
    return Path(str(resources.files("visrep") / "presets"))


def list_presets() -> list[str]:
    root = preset_root()
    return sorted(p.relative_to(root).with_suffix("").as_posix() for p in root.rglob("*.yaml"))


def find_preset(name: str) -> Path:
    """A preset by builtin name (``quick``, ``dmc/cartpole_swingup-drq`` or its unique basename) or path."""
    path = Path(name)
    if path.suffix in (".yaml", ".yml") and path.is_file():
        return path
    available = list_presets()
    if name in available:
        return preset_root() / f"{name}.yaml"
    by_base = [p for p in available if p.rsplit("/", 1)[-1] == name]
    if len(by_base) == 1:
        return preset_root() / f"{by_base[0]}.yaml"
    hint = close_match_hint(name, available + [p.rsplit("/", 1)[-1] for p in available])
    raise ConfigError(f"unknown preset '{name}'{hint}; run `visrep list` to see presets, or pass a .yaml path")


def read_preset(name: str, _seen: tuple[str, ...] = ()) -> dict[str, Any]:
    """Read a preset YAML, following ``base:`` (another preset) recursively."""
    path = find_preset(name)
    if str(path) in _seen:
        raise ConfigError(f"preset '{name}' inherits from itself through 'base:'")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as err:
        raise ConfigError(f"preset {path} is not valid YAML: {str(err).splitlines()[0]}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"preset {path} must be a mapping of keys, got {type(data).__name__}")
    data.pop("description", None)
    base = data.pop("base", None)
    if base is None:
        return data
    return merge(read_preset(base, (*_seen, str(path))), data)


def merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``over`` on top of ``base``, section by section (presets' ``base:``, resume overrides)."""
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            # switching a named section's schema drops the old schema's keys
            if "name" in value and value["name"] != out[key].get("name"):
                out[key] = dict(value)
            else:
                out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out


# ---------------------------------------------------------------- overrides and validation
def parse_overrides(items: typing.Sequence[str]) -> dict[str, Any]:
    tree: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"override '{item}' must look like key=value (e.g. seed=3 or agent.lr=3e-4)")
        try:
            value = yaml.safe_load(raw) if raw != "" else ""
        except yaml.YAMLError:
            value = raw
        node = tree
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"override '{item}': '{part}' is not a section")
        node[parts[-1]] = value
    return tree


def load(preset: str = "quick", overrides: typing.Sequence[str] = ()) -> Config:
    """Resolve a preset plus ``key=value`` overrides into a frozen, validated Config."""
    data = merge(read_preset(preset), parse_overrides(overrides))
    if not data.get("run_name"):
        data["run_name"] = Path(preset).stem if preset.endswith((".yaml", ".yml")) else preset.replace("/", "-")
    return from_dict(data)


def from_dict(data: dict[str, Any]) -> Config:
    data = dict(data)
    sections: dict[str, Any] = {}
    for section in NAMED_SECTIONS:
        raw = dict(data.pop(section, None) or {})
        name = str(raw.get("name", DEFAULT_NAMES[section]))
        raw["name"] = name
        sections[section] = build_dataclass(registry.config_class(section, name), raw, section)
    paradigm = registry.paradigm(str(data.get("paradigm", TrainConfig.paradigm)))
    for section in list(registry.SECTIONS):
        if section in data or section in paradigm.sections:
            raw = data.pop(section, None) or {}
            sections[section] = build_dataclass(registry.section_class(section), raw, section)
    top = build_dataclass(TrainConfig, data, "")
    return Config(top, sections)


def build_dataclass(cls: type, raw: dict[str, Any], where: str) -> Any:
    if not isinstance(raw, dict):
        raise ConfigError(f"'{where}' must be a mapping of keys, got {raw!r}")
    hints = typing.get_type_hints(cls)
    valid = [f.name for f in dataclasses.fields(cls)]
    prefix = f"{where}." if where else ""
    known = valid + ([] if where else list(NAMED_SECTIONS) + list(registry.SECTIONS))
    kwargs = {}
    for key, value in raw.items():
        if key not in valid:
            raise ConfigError(
                f"unknown key '{prefix}{key}'{close_match_hint(key, known)}; valid keys: {', '.join(valid)}"
            )
        kwargs[key] = coerce(value, hints[key], f"{prefix}{key}")
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (TypeError, ValueError) as err:  # "key=value must ..." from a __post_init__: name it section.key
        named = prefix and str(err).split("=")[0] in valid
        raise ConfigError(f"{prefix}{err}" if named else f"bad value in '{where or 'top level'}': {err}") from None


def coerce(value: Any, hint: Any, key: str) -> Any:
    """Check (and gently convert) ``value`` against a type hint; raise a one-line ConfigError."""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin is Literal:
        if value not in args:
            raise ConfigError(f"{key}={value!r} is not valid; choose one of: {', '.join(map(str, args))}")
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return coerce(value, arg, key)
            except ConfigError as err:
                errors.append(str(err))
        raise ConfigError(errors[0])
    if origin is tuple:
        if isinstance(value, (int, float, str)) and not isinstance(value, bool):
            value = [value]
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}={value!r} must be a list, e.g. {key}=[256,256]")
        item = args[0] if args else Any
        return tuple(coerce(v, item, key) for v in value)
    if hint is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{key}={value!r} must be true or false")
    if hint is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
        raise ConfigError(f"{key}={value!r} must be an integer")
    if hint is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        if isinstance(value, str):
            try:
                return float(value)
            except ValueError:
                pass
        raise ConfigError(f"{key}={value!r} must be a number")
    if hint is str:
        if isinstance(value, (dict, list)):
            raise ConfigError(f"{key}={value!r} must be a string")
        return "" if value is None else str(value)
    return value


def save(cfg: Config, path: Path) -> None:
    path.write_text(yaml.safe_dump(cfg.to_dict(), sort_keys=False))
