"""The Python API beside the CLI: ``visrep.train``, ``visrep.load``, ``visrep.make_env``, ``visrep.evaluate``,
and the registries for code outside the package (``register_agent``, ``register_objective``,
``register_encoder``, ``register_env``, ``register_instrument``).

Each is the CLI's own code path (``visrep train`` / ``visrep eval``), callable from a notebook:

    import visrep
    run = visrep.train("debug", seed=3, frames=600)          # progress bar as on the CLI
    run.eval_rows()[-1]["return_mean"]
    policy = visrep.load(run.run_dir)                        # the newest good checkpoint
    env = visrep.make_env("debug", seed=0)
    visrep.evaluate(policy, env, episodes=2)

Overrides are the CLI's ``key=value`` items, given as strings (``"agent.batch_size=64"``) or as keywords,
with ``__`` for the dot (``agent__batch_size=64``).

A name registered here is a value of its config key from then on, in this process: after
``visrep.register_agent("mine", MyConfig, make_mine)``, ``visrep.train("debug", agent__name="mine")``
builds ``make_mine(cfg.agent, encoder, obs_shape, action_space, device, objective, precision=...,
channels_last=...)``. The config class is a dataclass (its fields are the section's keys, checked like
every other); the factories' signatures are the built-in ones' (docs/ARCHITECTURE.md, "A new agent").
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


def _overrides(items: tuple[str, ...], keywords: dict[str, Any]) -> list[str]:
    out = list(items)
    for key, value in keywords.items():
        text = str(value).lower() if isinstance(value, bool) else str(value)
        out.append(f"{key.replace('__', '.')}={text}")
    return out


def _number(text: str) -> Any:
    try:
        return int(text)
    except ValueError:
        try:
            return float(text)
        except ValueError:
            return text


@dataclass
class Run:
    """A finished (or stopped) run: its directory, config and the loop's result."""

    run_dir: Path
    config: Any
    result: dict = field(default_factory=dict)

    def eval_rows(self) -> list[dict[str, Any]]:
        """eval.csv as a list of rows (numbers parsed)."""
        from visrep.log import read_csv

        path = self.run_dir / "eval.csv"
        return [{k: _number(v) for k, v in row.items()} for row in read_csv(path)] if path.is_file() else []

    def load(self) -> Policy:
        return load(self.run_dir)


def train(preset: str = "quick", *overrides: str, resume: str | Path | None = None, **keywords: Any) -> Run:
    """``visrep train PRESET key=value ...`` (or ``--resume RUN_DIR``): the same run dir, logs, checkpoints
    and progress bar. Returns a ``Run``."""
    from visrep import config, registry, rundir
    from visrep.train.dispatch import run as run_paradigm

    items = _overrides(overrides, keywords)
    if resume is not None:
        run_dir = Path(resume)
        cfg = rundir.load_run_config(run_dir, items)
    else:
        cfg = config.load(preset, items)
        registry.check_agent(cfg.paradigm, cfg.agent.name)
        run_dir = rundir.create_run_dir(cfg, ["visrep.train", preset, *items])
    print(f"run dir: {run_dir}", file=sys.stderr)
    result = run_paradigm(cfg, run_dir, resume=resume is not None)
    return Run(Path(run_dir), cfg, result)


@dataclass
class Policy:
    """A run's agent as its newest good checkpoint left it; ``act(obs)`` is the policy mean (greedy)."""

    agent: Any
    config: Any
    checkpoint: Path
    step: int = 0

    def act(self, obs, eval_mode: bool = True):
        return self.agent.act(obs, self.step, eval_mode)


def load(run_dir: str | Path, checkpoint_file: str | Path | None = None, device: str | None = None) -> Policy:
    """The agent and config of ``run_dir`` from its newest good checkpoint (or ``checkpoint_file``), as
    ``visrep eval`` rebuilds it; weights-only load, a damaged newest checkpoint skipped with a warning."""
    from visrep.train.builders import load_run

    run = load_run(Path(run_dir), checkpoint_file, device or _run_device(run_dir),
                   (f"device={device}",) if device else (), warn=lambda m: print(f"visrep.load: {m}", file=sys.stderr))
    run.env.close()
    cfg, path, state, agent = run.cfg, run.path, run.state, run.agent
    return Policy(agent, cfg, Path(path), int(state.get("counters", {}).get("step", 0)))


def _run_device(run_dir: str | Path) -> str:
    from visrep import rundir

    return rundir.load_run_config(Path(run_dir), save=False).device


def make_env(name: str = "quick", *overrides: str, seed: int = 0, evaluation: bool = False, **options: Any):
    """The Gymnasium env as a preset builds it (pixels, action repeat, frame stack). ``name`` is a preset
    (its env section, ``options`` override it: ``make_env("quick", task="walker_walk")``) or an env
    name (``make_env("dmc", task="cartpole_swingup")``), whose options are that env's keys."""
    from visrep import config, registry
    from visrep.train.builders import build_env

    items = [f"env.{item}" for item in _overrides(overrides, options)]
    if name in registry.TABLES["env"]:
        cfg = config.load("debug", [f"env.name={name}", *items])
    else:
        cfg = config.load(name, items)
    return build_env(cfg, seed, evaluation=evaluation)


def evaluate(policy, env, episodes: int = 10, seed: int = 0) -> dict:
    """``episodes`` episodes with the policy mean on ``env`` (``visrep eval``'s function): return
    mean / std / min / max, mean length and the list of returns. ``policy``: a ``Policy`` or an agent."""
    from visrep.train.evaluate import evaluate as run_evaluation

    agent = policy.agent if isinstance(policy, Policy) else policy
    step = policy.step if isinstance(policy, Policy) else 0
    return run_evaluation(agent, env, episodes, seed, step)


# ---------------------------------------------------------------------------- registries
def register_agent(name: str, config_class: type, factory: Any) -> None:
    """``agent.name=<name>``: ``factory(cfg.agent, encoder, obs_shape, action_space, device, objective,
    **speed_options)`` -> an agent (``act``, ``update``, ``parts``, ``state_dict``, ``load_state_dict``).
    A value-based agent declares ``value_keys`` on its config class to get the divergence guard."""
    from visrep import registry

    registry.register("agent", name, config_class, factory)


def register_objective(name: str, config_class: type, factory: Any) -> None:
    """``objective.name=<name>``: ``factory(cfg.objective, encoder, obs_shape, action_shape)`` -> an
    ``objectives.base.Objective`` (``loss``, ``make_optimizer``, ``after_update``)."""
    from visrep import registry

    registry.register("objective", name, config_class, factory)


def register_encoder(name: str, config_class: type, factory: Any) -> None:
    """``encoder.name=<name>``: ``factory(cfg.encoder, obs_shape)`` -> an ``encoders.base.Encoder``."""
    from visrep import registry

    registry.register("encoder", name, config_class, factory)


def register_env(name: str, config_class: type, factory: Any) -> None:
    """``env.name=<name>``: ``factory(cfg.env, seed)`` -> a Gymnasium env (pixels as uint8 (C, H, W)
    stacks or a state vector; ``info["frames"]`` the env frames an agent step took)."""
    from visrep import registry

    registry.register("env", name, config_class, factory)


def register_instrument(factory: Any) -> Any:
    """A study instrument on every run from now on (``train/instruments.py``): ``factory(cfg, agent,
    action_repeat)`` -> an ``Instrument`` or None. Usable as a decorator."""
    from visrep.train import instruments

    return instruments.register(factory)
