import dataclasses

import pytest

from visrep import config
from visrep.config import ConfigError


def test_debug_preset_loads_and_overrides():
    cfg = config.load("debug", ["seed=7", "agent.batch_size=16", "agent.critic_lr=3e-4"])
    assert cfg.seed == 7 and cfg.agent.batch_size == 16 and cfg.agent.critic_lr == 3e-4
    assert cfg.env.name == "fake"


def test_config_is_frozen():
    cfg = config.load("debug")
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.seed = 3
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.agent.batch_size = 3


@pytest.mark.parametrize("override, fragment", [
    (["agent.batchsize=3"], "did you mean 'batch_size'"),
    (["seeed=3"], "did you mean 'seed'"),
    (["seed=abc"], "must be an integer"),
    (["precision=fp16"], "choose one of: fp32, bf16"),
    (["agent.name=sacc"], "unknown agent 'sacc'"),
    (["frames=0"], "must be positive"),
    (["novalue"], "key=value"),
])
def test_bad_overrides_give_one_line_errors(override, fragment):
    with pytest.raises(ConfigError) as err:
        config.load("debug", override)
    assert fragment in str(err.value)
    assert "\n" not in str(err.value)


def test_unknown_preset_hint():
    with pytest.raises(ConfigError, match="did you mean 'debug'"):
        config.load("debgu")


def test_every_builtin_preset_resolves():
    for name in config.list_presets():
        cfg = config.load(name)
        assert cfg.frames > 0, name


def test_round_trip_through_dict():
    cfg = config.load("debug", ["seed=3"])
    again = config.from_dict(cfg.to_dict())
    assert again.to_dict() == cfg.to_dict()


def test_switching_agent_schema_drops_old_keys(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("base: debug\nagent: {name: drqv2, batch_size: 8}\n")
    cfg = config.load(str(path))
    assert cfg.agent.name == "drqv2" and cfg.agent.batch_size == 8


@pytest.mark.parametrize("key", ["frames", "eval_every_frames", "update_every_steps", "updates_per_step"])
@pytest.mark.parametrize("value", [0, -5])
def test_budgets_and_intervals_must_be_positive(key, value, tmp_path, capsys):
    with pytest.raises(ConfigError, match=f"{key}={value} must be positive"):
        config.load("debug", [f"{key}={value}"])
    preset = tmp_path / "p.yaml"  # a preset file is refused the same way as an override
    preset.write_text(f"base: debug\n{key}: {value}\n")
    with pytest.raises(ConfigError, match=f"{key}={value} must be positive"):
        config.load(str(preset))
    from visrep.cli import main

    assert main(["train", "debug", f"{key}={value}", f"runs_dir={tmp_path}"]) == 2
    err = capsys.readouterr().err.strip()
    assert f"{key}={value} must be positive" in err and "\n" not in err
    assert not list(tmp_path.rglob("config.yaml"))  # refused before a run dir is made


def test_precision_auto_follows_the_probed_bf16_speed_not_a_feature_list(monkeypatch):
    from visrep.accel import mlp_update
    from visrep.utils import resolve_precision

    monkeypatch.setattr(mlp_update, "bf16_speedup", lambda device_type, n: 0.05)  # an AVX2-only CPU emulates bf16
    assert resolve_precision("auto", "cpu") == "fp32"
    monkeypatch.setattr(mlp_update, "bf16_speedup", lambda device_type, n: 4.9)  # AMX / AVX512-BF16
    assert resolve_precision("auto", "cpu") == "bf16"
    assert resolve_precision("fp32", "cpu") == "fp32" and resolve_precision("bf16", "cpu") == "bf16"
    assert config.load("quick").precision == "auto"
    with pytest.raises(config.ConfigError):
        config.load("quick", ["precision=fp16"])
