"""Lazy name tables: ``name -> "module:ConfigClass"`` and ``"module:factory"``.

Nothing here imports a simulator or a model: entries are resolved on first use, so optional suites
(CarRacing, VizDoom, ...) can join by adding one row, and a missing package fails only when asked for.
"""

from __future__ import annotations

import importlib
from typing import Any

from visrep.errors import ConfigError, close_match_hint

# section -> name -> (config class, factory). A section's `name` key picks its row.
TABLES: dict[str, dict[str, tuple[str, str]]] = {
    "env": {
        "dmc": ("visrep.envs.dmc:DMCConfig", "visrep.envs.dmc:make_dmc"),
        "fake": ("visrep.envs.fake:FakeConfig", "visrep.envs.fake:make_fake"),
        "car_racing": ("visrep.envs.car_racing:CarRacingConfig", "visrep.envs.car_racing:make_car_racing"),
    },
    "encoder": {
        "conv": ("visrep.encoders.conv:ConvConfig", "visrep.encoders.conv:make_conv"),
        "identity": ("visrep.encoders.identity:IdentityConfig", "visrep.encoders.identity:make_identity"),
        "resnet": ("visrep.encoders.resnet:ResNetConfig", "visrep.encoders.resnet:make_resnet"),
        "vgg": ("visrep.encoders.vgg:VGGConfig", "visrep.encoders.vgg:make_vgg"),
        "conv6": ("visrep.encoders.conv6:Conv6Config", "visrep.encoders.conv6:make_conv6"),
    },
    "agent": {
        "sac": ("visrep.agents.sac:SACConfig", "visrep.agents.sac:make_sac"),
        "drqv2": ("visrep.agents.drqv2:DrQv2Config", "visrep.agents.drqv2:make_drqv2"),
        "ppo": ("visrep.agents.ppo:PPOConfig", "visrep.agents.ppo:make_ppo"),
    },
    "objective": {
        "none": ("visrep.objectives.base:NoObjectiveConfig", "visrep.objectives.base:make_none"),
        "rae": ("visrep.objectives.autoencoder:RAEConfig", "visrep.objectives.autoencoder:make_rae"),
        "curl": ("visrep.objectives.curl:CURLConfig", "visrep.objectives.curl:make_curl"),
        "vae": ("visrep.objectives.vae:VAEConfig", "visrep.objectives.vae:make_vae"),
        "infomax": ("visrep.objectives.stdim:InfoMaxConfig", "visrep.objectives.stdim:make_infomax"),
    },
}


def resolve(path: str) -> Any:
    """Import ``"package.module:attr"`` and return the attribute."""
    module_name, _, attr = path.partition(":")
    return getattr(importlib.import_module(module_name), attr)


def names(section: str) -> list[str]:
    return sorted(TABLES[section])


def config_class(section: str, name: str) -> type:
    return resolve(_row(section, name)[0])


def factory(section: str, name: str) -> Any:
    return resolve(_row(section, name)[1])


def _row(section: str, name: str) -> tuple[str, str]:
    table = TABLES[section]
    if name not in table:
        hint = close_match_hint(name, table)
        raise ConfigError(f"unknown {section} '{name}'{hint}; choose one of: {', '.join(sorted(table))}")
    return table[name]
