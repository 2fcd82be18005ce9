"""The divergence guard (train/divergence.py, docs/methods/divergence.md): the bound, the loss trend,
one warning per onset, and two runs through ``visrep train``: a toy agent whose Q grows geometrically
(registered from this file through ``visrep.registry``) and the real ``debug`` preset (SAC), which must
not warn."""

from __future__ import annotations

import csv
import math
import typing
from dataclasses import dataclass
from pathlib import Path

import gymnasium
import numpy as np
import pytest
import torch

from visrep import config, registry
from visrep.cli import main
from visrep.errors import ConfigError
from visrep.train import divergence
from visrep.train.divergence import DivergenceGuard, loss_growth, q_bound

FAST = ["progress=false", "tensorboard=false"]


def train_rows(runs_dir: Path) -> list[dict[str, str]]:
    (path,) = Path(runs_dir).rglob("train.csv")
    with path.open() as f:
        return list(csv.DictReader(f))


def warnings(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith("visrep: frame ")]


# ---------------------------------------------------------------- by hand
def test_the_bound_and_the_ratio_by_hand():
    assert q_bound(8.0, 0.99) == pytest.approx(800.0)  # dmc, action repeat 8
    guard = DivergenceGuard("critic/q", "critic/loss", gamma=0.9, r_max=2.0, window=2)
    columns, warning = guard.row(100, {"critic/q": 5.0, "critic/loss": 1.0})
    assert columns["diagnostics/q_bound_ratio"] == pytest.approx(5.0 / 20.0)
    assert columns["diagnostics/divergence"] == 0 and warning is None
    columns, warning = guard.row(200, {"critic/q": 30.0, "critic/loss": 1.0})
    assert columns["diagnostics/q_bound_ratio"] == pytest.approx(1.5) and columns["diagnostics/divergence"] == 1
    assert warning.startswith("visrep: frame 200: mean Q 30.0 is 1.50x the bound r_max/(1-gamma) = 20 ")
    assert "likely causes:" in warning and "tau" in warning and "action repeat" in warning
    # |Q| is bounded both ways: a Q far below -r_max/(1-gamma) diverges too
    low = DivergenceGuard("critic/q", "critic/loss", gamma=0.9, r_max=2.0)
    assert low.row(1, {"critic/q": -25.0})[0]["diagnostics/divergence"] == 1


def test_r_max_is_the_largest_absolute_reward_seen_unless_fixed():
    guard = DivergenceGuard("critic/q", "critic/loss", gamma=0.5)
    columns, warning = guard.row(1, {"critic/q": 3.0})
    assert math.isnan(columns["diagnostics/q_bound_ratio"]) and warning is None  # no reward seen: no bound
    for reward in (0.2, -1.5, 0.7):
        guard.observe_reward(reward)
    assert guard.r_max == 1.5
    assert guard.row(2, {"critic/q": 1.5})[0]["diagnostics/q_bound_ratio"] == pytest.approx(0.5)  # 1.5 / 3
    fixed = DivergenceGuard("critic/q", "critic/loss", gamma=0.5, r_max=4.0)
    fixed.observe_reward(100.0)
    assert fixed.r_max == 4.0


def test_the_loss_trend_by_hand():
    assert math.isnan(loss_growth([1.0, 2.0, 3.0], 2))  # fewer than two windows
    assert loss_growth([1.0, 3.0, 4.0, 8.0], 2) == pytest.approx(6.0 / 2.0)
    assert loss_growth([9.0, 1.0, 3.0, 4.0, 8.0], 2) == pytest.approx(3.0)  # only the last 2 W rows count
    guard = DivergenceGuard("critic/q", "critic/loss", gamma=0.9, r_max=1.0, window=2, loss_factor=3.0)
    seen = [guard.row(i, {"critic/q": 1.0, "critic/loss": loss}) for i, loss in enumerate([1.0, 1.0, 2.0, 2.0])]
    assert seen[-1][0]["diagnostics/critic_loss_growth"] == pytest.approx(2.0) and seen[-1][1] is None
    columns, warning = guard.row(9, {"critic/q": 1.0, "critic/loss": 14.0})  # (2 + 14) / 2 over (1 + 2) / 2
    assert columns["diagnostics/critic_loss_growth"] == pytest.approx(8.0 / 1.5)
    assert columns["diagnostics/divergence"] == 1
    assert warning.startswith("visrep: frame 9: critic loss grew 5.3x over the last 2 rows (factor 3;")


def test_one_warning_per_onset_and_again_after_recovery():
    guard = DivergenceGuard("critic/q", "critic/loss", gamma=0.9, r_max=1.0)  # bound 10
    qs = [1.0, 12.0, 15.0, 30.0, 5.0, 4.0, 11.0, 20.0]
    out = [guard.row(frame, {"critic/q": q}) for frame, q in enumerate(qs)]
    assert [c["diagnostics/divergence"] for c, _ in out] == [0, 1, 1, 1, 0, 0, 1, 1]
    assert [frame for frame, (_, w) in enumerate(out) if w is not None] == [1, 6]
    assert guard.row(99, {"actor/loss": 1.0}) == ({}, None)  # a row without Q (seed phase): no columns


def test_a_restored_guard_continues_exactly():
    feed = [{"critic/q": 2.0 ** i, "critic/loss": 1.5 ** i} for i in range(12)]
    straight = DivergenceGuard("critic/q", "critic/loss", gamma=0.9, window=3, loss_factor=2.0)
    cut = DivergenceGuard("critic/q", "critic/loss", gamma=0.9, window=3, loss_factor=2.0)
    for guard in (straight, cut):
        guard.observe_reward(3.0)
    expected = [straight.row(i, m) for i, m in enumerate(feed)]
    for i, m in enumerate(feed[:7]):
        cut.row(i, m)
    state = torch.load(_saved(cut.state_dict()), weights_only=True)  # what a checkpoint holds
    resumed = DivergenceGuard("critic/q", "critic/loss", gamma=0.9, window=3, loss_factor=2.0)
    resumed.load_state_dict(state)
    assert [resumed.row(i, m) for i, m in enumerate(feed) if i >= 7] == expected[7:]


def _saved(state):
    import io

    buffer = io.BytesIO()
    torch.save(state, buffer)
    buffer.seek(0)
    return buffer


# ---------------------------------------------------------------- config
def test_the_guard_follows_the_config_and_the_r_max_rule():
    cfg = config.load("debug", ["env.name=dmc", "env.action_repeat=4", "replay.n_step=3"])
    guard = DivergenceGuard.from_config(cfg, action_repeat=4)
    assert guard.r_max == 4.0  # dmc: rewards in [0, 1] per env frame, 4 frames per agent step
    assert q_bound(guard.r_max, guard.gamma) == pytest.approx(4.0 / (1 - 0.99))  # gamma, not gamma**n
    assert DivergenceGuard.from_config(config.load("debug"), action_repeat=1).r_max == 0.0  # fake: seen rewards
    assert DivergenceGuard.from_config(config.load("debug", ["divergence_r_max=2.5"]), 1).r_max == 2.5
    assert DivergenceGuard.from_config(config.load("debug", ["divergence_guard=false"]), 1) is None
    ppo = config.load("debug", ["paradigm=on_policy", "agent.name=ppo"])
    assert DivergenceGuard.from_config(ppo, 1) is None  # no Q to bound


@pytest.mark.parametrize("override", ["divergence_window=0", "divergence_loss_factor=1", "divergence_r_max=-1",
                                      "divergence_r_max=.inf"])
def test_bad_guard_keys_are_one_line_errors_naming_the_key(override):
    with pytest.raises(ConfigError, match=override.split("=")[0]) as err:
        config.load("debug", [override])
    assert "\n" not in str(err.value)


# ---------------------------------------------------------------- a run that diverges, one that does not
@dataclass(frozen=True)
class ToyDivergentConfig:
    value_keys: typing.ClassVar[tuple[str, str]] = ("critic/q", "critic/loss")  # the guard reads these; no table
    name: str = "toy_divergent"
    batch_size: int = 16
    growth: float = 1.05  # critic/q multiplies by this every update


class ToyDivergentAgent:
    """Acts with zeros and reports a mean Q that grows geometrically (a stand-in for a diverging critic)."""

    def __init__(self, cfg, action_shape):
        self.cfg, self.action_shape = cfg, action_shape
        self.q = torch.nn.Linear(1, 1)
        self.updates = 0

    def act(self, obs, step, eval_mode):
        return np.zeros(self.action_shape, np.float32)

    def update(self, batch, step):
        self.updates += 1
        # the loss creeps up by far less than any factor: only the Q bound fires
        return {"critic/q": 0.5 * self.cfg.growth ** self.updates, "critic/loss": 1.0 + 0.01 * self.updates}

    def representation_update(self, batch, step):  # the alternating paradigm's other stage
        return {"representation/loss": 1.0 / (1.0 + self.updates)}

    def set_encoder_trainable(self, trainable):
        pass

    def parts(self):
        return {"critic": self.q}

    def state_dict(self):
        return {"q": self.q.state_dict(), "updates": self.updates}

    def load_state_dict(self, state):
        self.q.load_state_dict(state["q"])
        self.updates = int(state["updates"])


def make_toy_divergent(cfg, encoder, obs_shape, action_space, device, objective=None, **_):
    return ToyDivergentAgent(cfg, action_space.shape)


@dataclass(frozen=True)
class ConstantRewardConfig:
    """The fake state env with a constant reward of -0.5 (so r_max = |r| = 0.5: bound 50 at gamma 0.99)."""

    name: str = "constant_reward"
    episode_steps: int = 20


class _Constant(gymnasium.Wrapper):
    def step(self, action):
        obs, _, terminated, truncated, info = self.env.step(action)
        return obs, -0.5, terminated, truncated, info


def make_constant_reward(cfg, seed):
    from visrep.envs.fake import FakeConfig, make_fake

    return _Constant(make_fake(FakeConfig(from_pixels=False, frame_stack=1, episode_steps=cfg.episode_steps), seed))


TOY_RUN = ["env.name=constant_reward", "encoder.name=identity", "agent.name=toy_divergent", "seed_frames=40",
           "eval_episodes=0", "checkpoint_every_frames=0", "divergence_window=3", *FAST]


@pytest.fixture
def toy_rows(registry_rows, monkeypatch):
    registry.register("agent", "toy_divergent", ToyDivergentConfig, make_toy_divergent)
    registry.register("env", "constant_reward", ConstantRewardConfig, make_constant_reward)


def test_a_run_whose_q_grows_geometrically_warns_once_naming_the_frame_and_the_bound(tmp_path, toy_rows, capsys):
    assert main(["train", "debug", *TOY_RUN, "frames=400", f"runs_dir={tmp_path}"]) == 0
    rows = train_rows(tmp_path)
    flags = [r["diagnostics/divergence"] for r in rows]
    assert flags[0] == ""  # the seed phase has no Q: no columns
    first = flags.index("1")
    assert first > 2 and set(flags[1:first]) == {"0"} and set(flags[first:]) == {"1"}  # it turns 1 and stays there
    assert float(rows[first]["diagnostics/q_bound_ratio"]) > 1 >= float(rows[first - 1]["diagnostics/q_bound_ratio"])
    (line,) = warnings(capsys.readouterr().err)
    assert line.startswith(f"visrep: frame {rows[first]['frame']}: mean Q ")
    assert "the bound r_max/(1-gamma) = 50 (r_max 0.5 per agent step, gamma 0.99)" in line


def test_the_debug_run_has_the_columns_and_no_warning(tmp_path, capsys):
    args = ["frames=750", "eval_episodes=0", "checkpoint_every_frames=0", "divergence_window=3",
            f"runs_dir={tmp_path}", *FAST]
    assert main(["train", "debug", *args]) == 0
    rows = [r for r in train_rows(tmp_path) if r["critic/q"]]
    assert len(rows) >= 6  # two windows: the loss trend is defined in the last row
    assert {r["diagnostics/divergence"] for r in rows} == {"0"}
    assert all(0 <= abs(float(r["diagnostics/q_bound_ratio"])) < 1 for r in rows)
    assert math.isfinite(float(rows[-1]["diagnostics/critic_loss_growth"]))
    assert warnings(capsys.readouterr().err) == []


def test_a_resumed_run_continues_the_guard_exactly(tmp_path, toy_rows, capsys):
    """Stopped at frame 200 (after the onset at ~140), resumed to 400: the same columns, no second warning."""
    from visrep import rundir
    from visrep.train import off_policy

    straight = config.load("debug", [*TOY_RUN, "frames=400", f"runs_dir={tmp_path / 'a'}"])
    off_policy.run(straight, rundir.create_run_dir(straight))
    half = config.load("debug", [*TOY_RUN, "frames=200", f"runs_dir={tmp_path / 'b'}"])
    run_b = rundir.create_run_dir(half)
    off_policy.run(half, run_b)
    off_policy.run(config.from_dict({**half.to_dict(), "frames": 400}), run_b, resume=True)
    assert len(warnings(capsys.readouterr().err)) == 2  # one per run: the straight one, the stopped one
    def columns(runs_dir):
        return [[r["frame"], *(r[k] for k in divergence.COLUMNS)] for r in train_rows(runs_dir)]
    assert columns(tmp_path / "b") == columns(tmp_path / "a")


@pytest.mark.parametrize("mode, kind", [("greedy", "stages"), ("stepping", "train")])
def test_the_alternating_loop_logs_the_columns_where_its_policy_updates_log(tmp_path, toy_rows, capsys, mode, kind):
    """Greedy: one stages.csv row per policy stage (60 updates: Q 9.3, then 174 > 50); stepping: train.csv."""
    args = [*TOY_RUN, "paradigm=alternating", f"alternate.mode={mode}", "frames=180", "seed_frames=60",
            "alternate.collect_frames=60", "alternate.policy_updates=60", "alternate.max_epochs=2",
            f"runs_dir={tmp_path}"]
    assert main(["train", "debug", *args]) == 0
    (path,) = Path(tmp_path).rglob(f"{kind}.csv")
    with path.open() as f:
        flags = [r["diagnostics/divergence"] for r in csv.DictReader(f) if r.get("critic/q")]
    assert flags[0] == "0" and flags[-1] == "1"
    assert len(warnings(capsys.readouterr().err)) == 1
