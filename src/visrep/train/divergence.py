"""The divergence guard of value-based agents (issue 12): mean Q against its bound, the critic-loss trend.

docs/methods/divergence.md. A discounted return cannot exceed ``r_max / (1 - gamma)``, with ``r_max``
the largest |reward| of one *agent* step (action repeat included) and ``gamma`` the per-step discount
(``replay.gamma``). n-step targets do not change the bound: the n-step reward sum is at most
``r_max (1 - gamma**n) / (1 - gamma)`` and it bootstraps with ``gamma**n``, whose fixed point is again
``r_max / (1 - gamma)``. The guard is fed each logged row's update means (one train row per episode,
one stages row per AIC policy stage) and returns the columns to add to that row:

- ``diagnostics/q_bound_ratio``: mean Q / bound (nan while ``r_max`` is still unknown, i.e. 0);
- ``diagnostics/critic_loss_growth``: mean critic loss of the last W rows / that of the W rows before
  (nan until 2 W rows have a loss);
- ``diagnostics/divergence``: 1 while |ratio| > 1 or growth > ``divergence_loss_factor``, else 0;

and one warning line at each onset (0 -> 1), none while the run stays diverged.
"""

from __future__ import annotations

import math
import sys
from collections import deque
from typing import Any

LIKELY_CAUSES = ("critic / encoder tau too high (targets chase the online nets)", "learning rates too high",
                 "batch too small", "reward scale (rewards larger than r_max assumes)",
                 "action repeat (r_max per agent step counts it)")
COLUMNS = ("diagnostics/q_bound_ratio", "diagnostics/critic_loss_growth", "diagnostics/divergence")


def q_bound(r_max: float, gamma: float) -> float:
    """The largest honest |Q|: ``r_max / (1 - gamma)`` (r_max per agent step, gamma per agent step)."""
    return r_max / (1.0 - gamma)


def loss_growth(losses: list[float], window: int) -> float:
    """Mean of the last ``window`` losses / mean of the ``window`` before (nan with fewer than 2 windows)."""
    if len(losses) < 2 * window:
        return math.nan
    recent, before = losses[-window:], losses[-2 * window:-window]
    return (sum(recent) / window) / max(sum(before) / window, 1e-12)


class DivergenceGuard:
    """Keeps the bound ratio and the windowed critic-loss trend of one run; see the module docstring.

    Args:
        q_key, loss_key: the agent's metric keys (its config class's ``value_keys``).
        gamma: the per-step discount (``replay.gamma``).
        r_max: the reward bound per agent step; 0: the largest |reward| fed to ``observe_reward``.
        window: rows per half of the loss trend (``divergence_window``).
        loss_factor: growth above which the loss trend counts as divergence (``divergence_loss_factor``).
    """

    def __init__(self, q_key: str, loss_key: str, gamma: float, r_max: float = 0.0, window: int = 20,
                 loss_factor: float = 10.0):
        if not 0.0 <= gamma < 1.0:
            raise ValueError(f"gamma={gamma} must be in [0, 1) for Q to have a bound")
        self.q_key, self.loss_key, self.gamma = q_key, loss_key, float(gamma)
        self.fixed_r_max, self.window, self.loss_factor = float(r_max), int(window), float(loss_factor)
        self.seen_r_max = 0.0
        self.losses: deque[float] = deque(maxlen=2 * self.window)
        self.diverged = False

    @classmethod
    def from_config(cls, cfg: Any, action_repeat: int) -> DivergenceGuard | None:
        """The run's guard, or None (``divergence_guard=false``, or an agent whose config class declares no
        ``value_keys``: PPO, BC, kNN have no Q to bound). A value-based agent declares on its config class
        where ``update()`` reports its batch-mean Q and critic loss, ``value_keys = ("critic/q", "critic/loss")``;
        no table elsewhere lists it.

        r_max: ``divergence_r_max`` when set; else ``action_repeat`` for dmc (rewards in [0, 1] per env
        frame); else the largest |reward| the loop has seen so far.
        """
        keys = getattr(type(cfg.agent), "value_keys", None)
        if not cfg.divergence_guard or keys is None:
            return None
        r_max = cfg.divergence_r_max or (float(action_repeat) if cfg.env.name == "dmc" else 0.0)
        return cls(*keys, gamma=cfg.replay.gamma, r_max=r_max, window=cfg.divergence_window,
                   loss_factor=cfg.divergence_loss_factor)

    @property
    def r_max(self) -> float:
        return self.fixed_r_max or self.seen_r_max

    def observe_reward(self, reward: float) -> None:
        """One agent step's reward (the running max |reward| is r_max unless it is fixed)."""
        self.seen_r_max = max(self.seen_r_max, abs(float(reward)))

    def row(self, frame: int, means: dict[str, float]) -> tuple[dict[str, float], str | None]:
        """The columns for the row of ``means`` (empty when it has no Q: seed phase, collection) and
        the warning line at a divergence onset (None otherwise)."""
        if self.q_key not in means:
            return {}, None
        q, bound = float(means[self.q_key]), q_bound(self.r_max, self.gamma)
        ratio = q / bound if bound > 0 else math.nan
        if self.loss_key in means:
            self.losses.append(float(means[self.loss_key]))
        growth = loss_growth(list(self.losses), self.window)
        q_over, loss_over = abs(ratio) > 1.0, growth > self.loss_factor  # nan compares False
        onset = (q_over or loss_over) and not self.diverged
        self.diverged = q_over or loss_over
        columns = {COLUMNS[0]: ratio, COLUMNS[1]: growth, COLUMNS[2]: int(self.diverged)}
        if not onset:
            return columns, None
        return columns, self._warning(frame, q, ratio, bound, growth, q_over, loss_over)

    def _warning(self, frame: int, q: float, ratio: float, bound: float, growth: float, q_over: bool,
                 loss_over: bool) -> str:
        figures = []
        if q_over:
            figures.append(f"mean Q {q:.1f} is {ratio:.2f}x the bound r_max/(1-gamma) = {bound:.4g} "
                           f"(r_max {self.r_max:.4g} per agent step, gamma {self.gamma:g})")
        if loss_over:
            figures.append(f"critic loss grew {growth:.1f}x over the last {self.window} rows (factor "
                           f"{self.loss_factor:g}; mean Q {q:.1f}, bound r_max/(1-gamma) = {bound:.4g})")
        return f"visrep: frame {frame}: {' and '.join(figures)}; likely causes: {', '.join(LIKELY_CAUSES)}"

    def columns(self, frame: int, means: dict[str, float], bar: Any = None) -> dict[str, float]:
        """``row``'s columns; its warning, if any, goes to stderr (through the progress bar's ``write``)."""
        columns, warning = self.row(frame, means)
        if warning is not None:
            if bar is not None:
                bar.write(warning, file=sys.stderr)
            else:
                print(warning, file=sys.stderr)
        return columns

    # a checkpoint holds the guard so a resumed run's columns continue exactly
    def state_dict(self) -> dict[str, Any]:
        return {"seen_r_max": self.seen_r_max, "losses": list(self.losses), "diverged": self.diverged}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.seen_r_max = float(state["seen_r_max"])
        self.losses = deque((float(v) for v in state["losses"]), maxlen=2 * self.window)
        self.diverged = bool(state["diverged"])
