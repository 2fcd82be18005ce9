"""Lazy name tables: ``name -> "module:ConfigClass"`` and ``"module:factory"``, paradigms, sections.

Nothing here imports a simulator or a model: entries are resolved on first use, so optional suites
(CarRacing, VizDoom, ...) can join by adding one row, and a missing package fails only when asked for.
A row may also be added at run time (``register``, ``register_paradigm``, ``register_section``), e.g.
by a plugin or a test, without editing this file. A row's entries are ``"module:attr"`` strings or the
objects themselves.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from visrep.errors import ConfigError, close_match_hint

# section -> name -> (config class, factory). A section's `name` key picks its row.
TABLES: dict[str, dict[str, tuple[Any, Any]]] = {
    "env": {
        "dmc": ("visrep.envs.dmc:DMCConfig", "visrep.envs.dmc:make_dmc"),
        "fake": ("visrep.envs.fake:FakeConfig", "visrep.envs.fake:make_fake"),
        "car_racing": ("visrep.envs.car_racing:CarRacingConfig", "visrep.envs.car_racing:make_car_racing"),
        "highway": ("visrep.envs.highway:HighwayConfig", "visrep.envs.highway:make_highway"),
        "carla": ("visrep.envs.carla:CarlaConfig", "visrep.envs.carla:make_carla"),
        "vizdoom": ("visrep.envs.vizdoom:VizDoomConfig", "visrep.envs.vizdoom:make_vizdoom"),
    },
    "encoder": {
        "conv": ("visrep.encoders.conv:ConvConfig", "visrep.encoders.conv:make_conv"),
        "conv4": ("visrep.encoders.conv:Conv4Config", "visrep.encoders.conv:make_conv"),
        "identity": ("visrep.encoders.identity:IdentityConfig", "visrep.encoders.identity:make_identity"),
        "resnet": ("visrep.encoders.resnet:ResNetConfig", "visrep.encoders.resnet:make_resnet"),
        "vgg": ("visrep.encoders.vgg:VGGConfig", "visrep.encoders.vgg:make_vgg"),
        "conv6": ("visrep.encoders.conv6:Conv6Config", "visrep.encoders.conv6:make_conv6"),
    },
    "agent": {
        "sac": ("visrep.agents.sac:SACConfig", "visrep.agents.sac:make_sac"),
        "drqv2": ("visrep.agents.drqv2:DrQv2Config", "visrep.agents.drqv2:make_drqv2"),
        "dqn": ("visrep.agents.dqn:DQNConfig", "visrep.agents.dqn:make_dqn"),
        "aic": ("visrep.agents.aic:AICConfig", "visrep.agents.aic:make_aic"),
        "aic_dqn": ("visrep.agents.aic_dqn:AICDQNConfig", "visrep.agents.aic_dqn:make_aic_dqn"),
        "ppo": ("visrep.agents.ppo:PPOConfig", "visrep.agents.ppo:make_ppo"),
        "bc": ("visrep.imitation.bc:BCConfig", "visrep.imitation.bc:make_bc"),
        "knn": ("visrep.imitation.knn:KNNConfig", "visrep.imitation.knn:make_knn"),
    },
    "objective": {
        "none": ("visrep.objectives.base:NoObjectiveConfig", "visrep.objectives.base:make_none"),
        "rae": ("visrep.objectives.autoencoder:RAEConfig", "visrep.objectives.autoencoder:make_rae"),
        "curl": ("visrep.objectives.curl:CURLConfig", "visrep.objectives.curl:make_curl"),
        "vae": ("visrep.objectives.vae:VAEConfig", "visrep.objectives.vae:make_vae"),
        "infomax": ("visrep.objectives.stdim:InfoMaxConfig", "visrep.objectives.stdim:make_infomax"),
        "byol": ("visrep.objectives.byol:BYOLConfig", "visrep.objectives.byol:make_byol"),
        "simclr": ("visrep.objectives.simclr:SimCLRConfig", "visrep.objectives.simclr:make_simclr"),
        "vicreg": ("visrep.objectives.vicreg:VICRegConfig", "visrep.objectives.vicreg:make_vicreg"),
        "sac_aux": ("visrep.objectives.dynamics:SACAuxConfig", "visrep.objectives.dynamics:make_sac_aux"),
        "deepmdp": ("visrep.objectives.deepmdp:DeepMDPConfig", "visrep.objectives.deepmdp:make_deepmdp"),
        "dbc": ("visrep.objectives.bisim:DBCConfig", "visrep.objectives.bisim:make_dbc"),
    },
}


@dataclass(frozen=True)
class Paradigm:
    """One way of training: its loop and the fixed config sections it reads.

    ``run(cfg, run_dir, resume) -> dict`` (a summary with ``frame`` and, if it evaluated, ``eval``);
    ``sections``: names of ``SECTIONS`` rows every config of this paradigm holds (others appear in
    a run's config.yaml only when its preset names them). ``agents``: the ``agent.name`` values its loop
    can drive (empty: any); ``visrep train`` refuses an agent another row lists.
    """

    run: str | Callable
    sections: tuple[str, ...] = ()
    description: str = ""
    agents: tuple[str, ...] = ()


PARADIGMS: dict[str, Paradigm] = {
    "off_policy": Paradigm("visrep.train.off_policy:run", ("replay",),
                           "replay-buffer agents: SAC, DrQ, DrQ-v2, SAC+AE, CURL, SVEA",
                           ("sac", "drqv2", "dqn", "aic", "aic_dqn")),
    "on_policy": Paradigm("visrep.train.on_policy:run", (), "rollout agents: PPO, raw or on a frozen encoder",
                          ("ppo",)),
    "alternating": Paradigm("visrep.train.alternating:run", ("replay", "alternate"),
                            "AIC greedy bootstrapping: ergodic representation epochs, frozen-encoder policy stage, "
                            "collection; or stepping decoupling", ("aic", "aic_dqn")),
    "imitation": Paradigm("visrep.train.imitate:run", ("imitate",),
                          "policies on expert demonstrations: BC, augmented end-to-end BC, VINN nearest neighbour",
                          ("bc", "knn")),
}

# fixed config sections: name -> "module:ConfigClass" (always the same schema, unlike named sections)
SECTIONS: dict[str, str | type] = {
    "replay": "visrep.data.replay:ReplayConfig",
    "collect": "visrep.train.collect:CollectConfig",
    "pretrain": "visrep.train.pretrain:PretrainConfig",
    "imitate": "visrep.train.imitate:ImitateConfig",
    "expert": "visrep.imitation.expert:ExpertConfig",
    "alternate": "visrep.train.alternating:AlternateConfig",
}


def register(section: str, name: str, config_class: str | type, factory: str | Callable) -> None:
    """Add (or replace) a row of a named section's table (env, encoder, agent, objective)."""
    if section not in TABLES:
        raise ConfigError(f"unknown registry section '{section}'{close_match_hint(section, TABLES)}; "
                          f"choose one of: {', '.join(TABLES)}")
    TABLES[section][name] = (config_class, factory)


def register_paradigm(name: str, run: str | Callable, sections: tuple[str, ...] = (),
                      description: str = "", agents: tuple[str, ...] = ()) -> None:
    """Add (or replace) a paradigm row: ``paradigm=<name>`` in a config then runs ``run``."""
    unknown = [s for s in sections if s not in SECTIONS]
    if unknown:
        raise ConfigError(f"paradigm '{name}' names unknown section '{unknown[0]}'; register it first "
                          f"(registry.register_section) or choose from: {', '.join(SECTIONS)}")
    PARADIGMS[name] = Paradigm(run, tuple(sections), description, tuple(agents))


def check_agent(paradigm_name: str, agent_name: str) -> None:
    """Refuse an ``agent.name`` that belongs to another paradigm's loop (a row's ``agents``), naming the
    paradigm that runs it. An agent no row lists (one registered at run time) is let through."""
    allowed = paradigm(paradigm_name).agents
    homes = [name for name, row in PARADIGMS.items() if agent_name in row.agents]
    if not allowed or agent_name in allowed or not homes:
        return
    raise ConfigError(f"agent.name={agent_name} runs in paradigm={' or paradigm='.join(homes)}, not in "
                      f"paradigm={paradigm_name}; set paradigm={homes[0]}, or choose agent.name="
                      f"{' or '.join(allowed)}")


def register_section(name: str, config_class: str | type) -> None:
    """Add (or replace) a fixed config section (``cfg.<name>``, schema ``config_class``)."""
    SECTIONS[name] = config_class


def paradigm(name: str) -> Paradigm:
    if name not in PARADIGMS:
        raise ConfigError(f"paradigm={name!r} is not valid{close_match_hint(name, PARADIGMS)}; "
                          f"choose one of: {', '.join(sorted(PARADIGMS))}")
    return PARADIGMS[name]


def section_class(name: str) -> type:
    return resolve(SECTIONS[name])


def resolve(path: str | Any) -> Any:
    """Import ``"package.module:attr"`` and return the attribute; a non-string entry is itself."""
    if not isinstance(path, str):
        return path
    module_name, _, attr = path.partition(":")
    return getattr(importlib.import_module(module_name), attr)


def names(section: str) -> list[str]:
    return sorted(TABLES[section])


def config_class(section: str, name: str) -> type:
    return resolve(_row(section, name)[0])


def factory(section: str, name: str) -> Any:
    return resolve(_row(section, name)[1])


def _row(section: str, name: str) -> tuple[Any, Any]:
    table = TABLES[section]
    if name not in table:
        hint = close_match_hint(name, table)
        raise ConfigError(f"unknown {section} '{name}'{hint}; choose one of: {', '.join(sorted(table))}")
    return table[name]
