"""Study instruments: what a run measures about itself without changing a value of it.

An instrument attaches to a run from the loop (``Session.start``) through one small interface, as
Stable-Baselines3's callbacks and TorchRL's hooks do; agents know nothing of it. Every hook is
optional:

- ``start(session, agent, resumed)``: attach (e.g. a gradient tap, ``visrep/taps.py``) once the
  agent is built and, when ``resumed``, restored;
- ``observe_reward(reward)``: each agent step's reward;
- ``columns(frame, means, bar)``: extra columns for a logged row of update means (a train row per
  episode, a stages row per AIC policy stage);
- ``safe_point(session, agent)``: the loop's safe points (where it evaluates);
- ``rewind(session)``: a resume cut the run back to ``session.counters["frame"]``;
- ``state_dict()`` / ``load_state_dict(state)``: what a checkpoint keeps of it, under ``key``;
- ``close()``: the run ended.

The instruments here: the oscillation indicator (``agent.oscillation_window``; a gradient tap on
the last conv weight of ``agent.parts()["encoder"]``, whose metric reaches the update's metrics),
the parameter trajectory (``trajectory_every_frames``) and the divergence guard (value-based agents:
their config class's ``value_keys``). ``register(factory)`` adds one from outside the package: a
``factory(cfg, agent, action_repeat)`` returning an instrument or None, called for every run.
What needs an update's own tensors (the DR3 feature probe, the critic's gradient norms:
``agent.diagnostics``) stays in the agent (``agents/diagnostics.py``); what needs the replay (Q
against the Monte-Carlo return) in the off-policy loop.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any


class Instrument:
    """The interface; each hook is a no-op here."""

    key = ""  # the checkpoint's key for state_dict() ("": nothing to keep)

    def start(self, session: Any, agent: Any, resumed: bool) -> None:
        pass

    def observe_reward(self, reward: float) -> None:
        pass

    def columns(self, frame: int, means: dict[str, float], bar: Any = None) -> dict[str, float]:
        return {}

    def safe_point(self, session: Any, agent: Any) -> None:
        pass

    def rewind(self, session: Any) -> None:
        pass

    def state_dict(self) -> dict | None:
        return None

    def load_state_dict(self, state: dict) -> None:
        pass

    def close(self) -> None:
        pass


class Oscillation(Instrument):
    """The AIC study's oscillation indicator (``visrep/oscillation.py``) of the encoder the agent's
    losses train: ``agent.parts()["encoder"]`` (AIC: f^o), read by a gradient tap on its last conv
    weight in every step that trains it, before clipping. Its ``diagnostics/oscillation`` arrives in
    the update's metrics. Off (None) with ``agent.oscillation_window=0`` or an encoder without a conv
    layer (state SAC)."""

    def __init__(self, window: int):
        self.window, self.meter, self._detach = int(window), None, None

    @classmethod
    def from_config(cls, cfg: Any, agent: Any, action_repeat: int) -> Oscillation | None:
        window = int(getattr(cfg.agent, "oscillation_window", 0) or 0)
        return cls(window) if window > 0 else None

    def start(self, session: Any, agent: Any, resumed: bool) -> None:
        self.attach(agent)

    def attach(self, agent: Any) -> Any:
        """Tap ``agent``'s encoder (also usable on an agent built without a loop); returns the meter."""
        from visrep.oscillation import attach

        self.close()
        encoder = agent.parts().get("encoder") if hasattr(agent, "parts") else None
        found = attach(encoder, self.window) if encoder is not None else None
        if found is not None:
            self.meter, self._detach = found
        return self.meter

    def close(self) -> None:
        if self._detach is not None:
            self._detach()
        self.meter, self._detach = None, None


class Trajectory(Instrument):
    """The last conv weight of the agent's encoder at frame 0 and every ``trajectory_every_frames``
    after (the AIC study's Fig. 10; ``analysis/trajectory.py`` writes and draws them), at the loop's
    safe points; on resume the snapshots above the resumed frame go (they are recorded again). Its
    schedule is the session counter ``next_trajectory`` (checkpointed with the counters)."""

    def __init__(self, every: int):
        self.every, self.on = int(every), False

    @classmethod
    def from_config(cls, cfg: Any, agent: Any, action_repeat: int) -> Trajectory | None:
        return cls(cfg.trajectory_every_frames) if cfg.trajectory_every_frames > 0 else None

    def start(self, session: Any, agent: Any, resumed: bool) -> None:
        from visrep.analysis import trajectory

        self.on = trajectory.conv_weight(agent) is not None
        if not self.on:
            _warn(f"trajectory_every_frames={self.every}: the encoder has no conv layer; no parameter "
                  "trajectory is recorded")
        else:
            trajectory.write_meta(session.run_dir, agent)

    def rewind(self, session: Any) -> None:
        from visrep.analysis import trajectory

        trajectory.remove_after(session.run_dir, session.counters["frame"])

    def safe_point(self, session: Any, agent: Any) -> Path | None:
        from visrep.analysis import trajectory

        c = session.counters
        if not self.on or c["frame"] < c["next_trajectory"]:
            return None
        path = trajectory.save_snapshot(session.run_dir, c["frame"], trajectory.conv_weight(agent))
        while c["next_trajectory"] <= c["frame"]:
            c["next_trajectory"] += self.every
        return path


class Divergence(Instrument):
    """The divergence guard of value-based agents (``train/divergence.py``): mean Q against its bound
    and the critic-loss trend, three columns per row and one warning at each onset."""

    key = "divergence_guard"

    def __init__(self, guard: Any):
        self.guard = guard

    @classmethod
    def from_config(cls, cfg: Any, agent: Any, action_repeat: int) -> Divergence | None:
        from visrep.train.divergence import DivergenceGuard

        guard = DivergenceGuard.from_config(cfg, action_repeat)  # None: no Q to bound
        return cls(guard) if guard is not None else None

    def observe_reward(self, reward: float) -> None:
        self.guard.observe_reward(reward)

    def columns(self, frame: int, means: dict[str, float], bar: Any = None) -> dict[str, float]:
        return self.guard.columns(frame, means, bar)

    def state_dict(self) -> dict:
        return self.guard.state_dict()

    def load_state_dict(self, state: dict) -> None:
        self.guard.load_state_dict(state)


Factory = Callable[[Any, Any, int], "Instrument | None"]
FACTORIES: list[Factory] = [Oscillation.from_config, Trajectory.from_config, Divergence.from_config]


def register(factory: Factory) -> Factory:
    """Add an instrument to every run from now on: ``factory(cfg, agent, action_repeat)`` -> an
    ``Instrument`` or None (not for this run). Usable as a decorator."""
    if factory not in FACTORIES:
        FACTORIES.append(factory)
    return factory


class Instruments(Instrument):
    """A run's instruments, each hook fanned out in order; the columns of all of them merged."""

    def __init__(self, members: list[Instrument]):
        self.members = members

    @classmethod
    def build(cls, cfg: Any, agent: Any, action_repeat: int = 1) -> Instruments:
        return cls([inst for factory in FACTORIES if (inst := factory(cfg, agent, action_repeat)) is not None])

    def start(self, session: Any, agent: Any, resumed: bool) -> None:
        for m in self.members:
            m.start(session, agent, resumed)

    def observe_reward(self, reward: float) -> None:
        for m in self.members:
            m.observe_reward(reward)

    def columns(self, frame: int, means: dict[str, float], bar: Any = None) -> dict[str, float]:
        out: dict[str, float] = {}
        for m in self.members:
            out.update(m.columns(frame, means, bar))
        return out

    def safe_point(self, session: Any, agent: Any) -> None:
        for m in self.members:
            m.safe_point(session, agent)

    def rewind(self, session: Any) -> None:
        for m in self.members:
            m.rewind(session)

    def checkpoint_state(self) -> dict[str, dict]:
        """key -> state of each member that keeps one (top-level keys of the checkpoint)."""
        return {m.key: state for m in self.members if m.key and (state := m.state_dict()) is not None}

    def load_checkpoint_state(self, state: dict) -> None:
        for m in self.members:
            if m.key and m.key in state:  # checkpoints from before an instrument existed lack its key
                m.load_state_dict(state[m.key])

    def close(self) -> None:
        for m in self.members:
            m.close()


def _warn(message: str) -> None:
    print(f"visrep: {message}", file=sys.stderr)
