"""The alternating paradigm (AIC greedy bootstrapping, stepping decoupling) and the ergodic sampler.

A stand-in agent with the AIC protocol (``representation_update``, ``update``, ``set_encoder_trainable``,
``sync_momentum``) is registered from this file; its policy update *would* move the encoder if the
loop left it trainable, so the frozen-policy-stage check has teeth.
"""

from __future__ import annotations

import csv
import math
import os
import signal
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch

from visrep import checkpoint, config, registry, rundir
from visrep.data.replay import ReplayBuffer
from visrep.encoders.pretrained import set_trainable_
from visrep.errors import ConfigError
from visrep.train import alternating
from visrep.train.alternating import AlternateConfig, converged, epoch_batches


# ---------------------------------------------------------------- the ergodic sampler
def filled_buffer(capacity: int, episodes: list[int], stack: int = 2) -> tuple[ReplayBuffer, set[int]]:
    """Episodes of the given lengths; frame value = absolute frame index % 251 in pixel 0, so a batch
    says which transitions it holds. Returns the buffer and the absolute obs indices that must be ready."""
    buffer = ReplayBuffer(capacity, (1, 2, 2), stack, (1,), seed=0)
    frame, spans = 0, []
    for length in episodes:
        start = frame
        buffer.add_first(np.full((1, 2, 2), frame % 251, np.uint8))
        frame += 1
        for step in range(length):
            buffer.add(np.zeros(1, np.float32), 1.0, np.full((1, 2, 2), frame % 251, np.uint8), False,
                       step == length - 1)
            frame += 1
        spans.append((start, frame - 1))
    oldest = frame - capacity  # frames before this one are overwritten
    ready = {t for start, end in spans for t in range(start, end)  # obs at t, next at t + 1, same episode
             if max(start, t - stack + 1) >= oldest}
    return buffer, ready


@pytest.mark.parametrize("episodes", [[7, 5], [9, 4, 12, 6, 3, 8]])  # 14 frames; 48 frames: wrapped 1.5 x
def test_the_ergodic_sampler_visits_every_transition_once_per_epoch(episodes):
    buffer, ready = filled_buffer(32, episodes)
    rng = np.random.default_rng(0)
    orders = [buffer.epoch_indices(rng) for _ in range(2)]
    for order in orders:
        assert len(order) == len(buffer) == len(ready)
        seen = []
        for idx in epoch_batches(order, 5):
            batch = buffer.sample_at(idx)
            obs_latest = batch.obs[:, -1, 0, 0].tolist()
            next_latest = batch.next_obs[:, -1, 0, 0].tolist()
            assert next_latest == [(v + 1) % 251 for v in obs_latest]  # never across an episode boundary
            seen += obs_latest
        assert sorted(seen) == sorted(t % 251 for t in ready)  # each ready transition exactly once
    assert not np.array_equal(orders[0], orders[1])  # shuffled afresh each epoch
    again = buffer.epoch_indices(np.random.default_rng(0))
    assert np.array_equal(again, orders[0])  # the order is the rng's, nothing else


def test_sample_at_refuses_an_overwritten_or_unready_index():
    buffer, ready = filled_buffer(16, [10, 10])
    with pytest.raises(ValueError, match="epoch_indices"):
        buffer.sample_at(np.array([min(ready) - 1]))
    last_of_episode = 10  # obs at the final frame of episode 0: its next frame is another episode's
    with pytest.raises(ValueError, match="epoch_indices"):
        buffer.sample_at(np.array([last_of_episode]))


def test_epoch_batches_cover_the_order_once_without_tiny_remainders():
    order = np.arange(103)
    batches = epoch_batches(order, 25)
    assert len(batches) == 5 and sorted(len(b) for b in batches) == [20, 20, 21, 21, 21]
    assert np.array_equal(np.concatenate(batches), order)


def test_convergence_rule_by_hand():
    cfg = AlternateConfig(min_epochs=2, max_epochs=4, tolerance=0.01)
    assert converged(math.inf, 1.0, 1, cfg) == (False, pytest.approx(math.nan, nan_ok=True))
    assert converged(1.0, 0.995, 2, cfg) == (True, pytest.approx(0.005))  # improved by 0.5 % < 1 %
    assert converged(1.0, 0.9, 2, cfg) == (False, pytest.approx(0.1))
    assert converged(1.0, 0.995, 1, AlternateConfig(min_epochs=3, max_epochs=4))[0] is False
    assert converged(1.0, 0.5, 4, cfg)[0] is True  # the cap


# ---------------------------------------------------------------- a stand-in agent with the AIC protocol
@dataclass(frozen=True)
class StandInConfig:
    name: str = "standin"
    batch_size: int = 16
    stop_at: str = ""  # "represent:K" / "policy:K": send SIGINT to this process at the K-th such update


class StandInAgent:
    def __init__(self, cfg, encoder, action_dim):
        self.cfg, self.encoder, self.action_dim = cfg, encoder, action_dim
        self.decoder = torch.nn.Linear(encoder.repr_dim, 1)
        self.policy = torch.nn.Linear(encoder.repr_dim, action_dim)
        self.rep_opt = torch.optim.SGD([*encoder.parameters(), *self.decoder.parameters()], lr=0.05)
        # the policy optimizer holds the encoder too: only freezing keeps the policy stage off it
        self.opt = torch.optim.SGD([*encoder.parameters(), *self.policy.parameters()], lr=0.05)
        self.calls: list[tuple[str, bool, int]] = []  # (kind, encoder trainable, batch size)
        self.encoder_seen: list[tuple[str, torch.Tensor]] = []
        self.syncs = 0

    def trainable(self) -> bool:
        return any(p.requires_grad for p in self.encoder.parameters())

    def _maybe_stop(self, kind: str) -> None:
        count = sum(1 for k, _, _ in self.calls if k == kind)
        if self.cfg.stop_at == f"{kind}:{count}":
            os.kill(os.getpid(), signal.SIGINT)

    def representation_update(self, batch, step):
        self.calls.append(("represent", self.trainable(), len(batch.obs)))
        z = self.encoder(batch.obs)
        loss = (self.decoder(z) - batch.obs.float().mean(dim=(1, 2, 3))[:, None] / 255).pow(2).mean()
        self.rep_opt.zero_grad()
        loss.backward()
        self.rep_opt.step()
        self._maybe_stop("represent")
        return {"representation/loss": loss.item()}

    def update(self, batch, step):
        self.calls.append(("policy", self.trainable(), len(batch.obs)))
        self.encoder_seen.append(("policy", torch.cat([p.detach().flatten() for p in self.encoder.parameters()])))
        loss = (self.policy(self.encoder(batch.obs)) - batch.action).pow(2).mean() + batch.reward.mean() * 0
        self.opt.zero_grad()
        loss.backward()
        self.opt.step()
        self._maybe_stop("policy")
        return {"critic/loss": loss.item()}

    def set_encoder_trainable(self, trainable):
        set_trainable_(self.encoder, trainable)

    def sync_momentum(self):
        self.syncs += 1

    def act(self, obs, step, eval_mode):
        with torch.no_grad():
            mean = torch.tanh(self.policy(self.encoder(torch.as_tensor(obs)[None])))[0]
        noise = 0 if eval_mode else 0.3 * torch.randn(self.action_dim)
        return (mean + noise).clamp(-1, 1).numpy().astype(np.float32)

    def parts(self):
        return {"encoder": self.encoder, "actor": self.policy}

    def state_dict(self):
        return {"encoder": self.encoder.state_dict(), "decoder": self.decoder.state_dict(),
                "policy": self.policy.state_dict(), "rep_opt": self.rep_opt.state_dict(), "opt": self.opt.state_dict()}

    def load_state_dict(self, state):
        for name in ("encoder", "decoder", "policy", "rep_opt", "opt"):
            getattr(self, name).load_state_dict(state[name])


def make_standin(cfg, encoder, obs_shape, action_space, device, objective=None, **_):
    return StandInAgent(cfg, encoder, int(action_space.shape[0]))


@pytest.fixture
def standin():
    saved = dict(registry.TABLES["agent"])
    registry.register("agent", "standin", StandInConfig, make_standin)
    yield
    registry.TABLES["agent"].clear()
    registry.TABLES["agent"].update(saved)


TINY = ["paradigm=alternating", "agent.name=standin", "env.episode_steps=20", "frames=180", "seed_frames=60",
        "alternate.collect_frames=60", "alternate.policy_updates=6", "alternate.max_epochs=3",
        "alternate.min_epochs=2", "alternate.tolerance=0.0001", "eval_every_frames=120", "eval_episodes=1",
        "checkpoint_every_frames=0", "progress=false", "tensorboard=false"]


def trainer(tmp_path, *overrides):
    cfg = config.load("debug", [f"runs_dir={tmp_path}", *TINY, *overrides])
    return alternating.AlternatingTrainer(cfg, rundir.create_run_dir(cfg))


def rows(run_dir: Path, kind: str) -> list[dict[str, str]]:
    with (Path(run_dir) / f"{kind}.csv").open() as f:
        return [{k: v for k, v in r.items() if k != "fps"} for r in csv.DictReader(f)]


def test_the_schedule_collect_represent_policy_with_logged_boundaries_and_epochs(tmp_path, standin):
    t = trainer(tmp_path)
    result = t.run()
    assert result["frame"] == 180 and not result["stopped"]
    stages = rows(t.run_dir, "stages")
    names = [(r["stage"], int(r["cycle"])) for r in stages]
    assert names == [("collect", 0), ("represent", 0), ("policy", 0), ("collect", 1), ("represent", 1),
                     ("policy", 1), ("collect", 2), ("represent", 2), ("policy", 2)]
    assert [int(r["frame"]) for r in stages if r["stage"] == "collect"] == [60, 120, 180]
    epochs = rows(t.run_dir, "epochs")
    for cycle, transitions in enumerate((60, 120, 180)):  # 3 episodes of 20 steps per 60 frames
        mine = [r for r in epochs if int(r["cycle"]) == cycle]
        assert 2 <= len(mine) <= 3 and [int(r["epoch"]) for r in mine] == list(range(1, len(mine) + 1))
        assert {int(r["transitions"]) for r in mine} == {transitions}
        assert {int(r["updates"]) for r in mine} == {math.ceil(transitions / 16)}
        assert [int(r["converged"]) for r in mine] == [0] * (len(mine) - 1) + [1]
        assert math.isnan(float(mine[0]["improvement"])) and float(mine[0]["loss"]) > 0
        stage_row = next(r for r in stages if r["stage"] == "represent" and int(r["cycle"]) == cycle)
        assert int(stage_row["epochs"]) == len(mine)
    calls = t.agent.calls
    assert {(k, trainable) for k, trainable, _ in calls} == {("represent", True), ("policy", False)}
    assert sum(k == "policy" for k, _, _ in calls) == 18 and t.agent.syncs == 3
    # every representation batch within one epoch adds up to the whole buffer
    first = [size for k, _, size in calls[:8] if k == "represent"]
    assert sum(first[:4]) == 60 and [int(r["frame"]) for r in rows(t.run_dir, "eval")] == [0, 120]


def test_a_policy_stage_leaves_the_encoder_bit_identical(tmp_path, standin):
    t = trainer(tmp_path)
    t.run()
    seen = [w for _, w in t.agent.encoder_seen]
    stages = [seen[i:i + 6] for i in range(0, len(seen), 6)]
    assert len(stages) == 3
    for weights in stages:
        assert all(torch.equal(weights[0], w) for w in weights[1:])
    assert not torch.equal(stages[0][0], stages[1][0])  # the representation stage between them trains it


@pytest.mark.parametrize("stop_at", ["represent:5", "policy:9", "represent:20"])
def test_a_run_stopped_mid_stage_and_resumed_logs_the_same_rows_and_ends_with_the_same_weights(
        tmp_path, standin, stop_at):
    straight = trainer(tmp_path / "a", "seed=4")
    straight.run()
    half = trainer(tmp_path / "b", "seed=4", f"agent.stop_at={stop_at}")
    assert half.run()["stopped"]
    stage = checkpoint.load(checkpoint.latest(half.run_dir))["counters"]["stage"]
    assert stage == {"represent": alternating.REPRESENT, "policy": alternating.POLICY}[stop_at.split(":")[0]]
    cfg = config.load(str(half.run_dir / "config.yaml"), ["agent.stop_at="])
    resumed = alternating.AlternatingTrainer(cfg, half.run_dir)
    assert resumed.run(resume=True)["frame"] == 180
    for kind in ("train", "stages", "epochs", "eval"):
        assert rows(resumed.run_dir, kind) == rows(straight.run_dir, kind), kind
    a, b = straight.agent.state_dict(), resumed.agent.state_dict()
    for name in ("encoder", "policy", "decoder"):
        assert all(torch.equal(a[name][k], b[name][k]) for k in a[name]), name


def test_stepping_decoupling_updates_encoder_then_policy_every_step(tmp_path, standin):
    t = trainer(tmp_path, "alternate.mode=stepping", "frames=100")
    t.run()
    kinds = [(k, trainable) for k, trainable, _ in t.agent.calls]
    assert kinds == [("represent", True), ("policy", False)] * 41  # frames 60..100, as the off-policy loop
    assert not (t.run_dir / "stages.csv").exists() and not (t.run_dir / "epochs.csv").exists()
    assert "representation/loss" in rows(t.run_dir, "train")[-1] and "critic/loss" in rows(t.run_dir, "train")[-1]


def test_initial_decoupling_pretrains_once_on_the_random_frames_then_freezes_the_encoder(tmp_path, standin):
    t = trainer(tmp_path, "alternate.mode=initial", "frames=100", "eval_every_frames=40")
    t.run()
    stages = [(r["stage"], int(r["cycle"]), int(r["frame"])) for r in rows(t.run_dir, "stages")]
    assert stages == [("collect", 0, 60), ("represent", 0, 60)]  # then one long collection to the budget
    kinds = [(k, trainable) for k, trainable, _ in t.agent.calls]
    represent = sum(k == "represent" for k, _ in kinds)
    assert 2 <= represent <= 3 * 4  # 2-3 epochs of 4 batches over the 60 random frames, nothing after
    # one policy update per env step after the seed frames: frames 61..100 (the step reaching 60 ends the seed)
    assert kinds == [("represent", True)] * represent + [("policy", False)] * 40
    seen = [w for _, w in t.agent.encoder_seen]
    assert all(torch.equal(seen[0], w) for w in seen[1:])  # frozen for good after the representation stage
    assert t.agent.syncs == 1
    assert "critic/loss" in rows(t.run_dir, "train")[-1]
    assert [int(r["frame"]) for r in rows(t.run_dir, "eval")] == [0, 60, 80]  # evaluated while it learns


def test_refusals_are_one_line(tmp_path, standin):
    with pytest.raises(ConfigError, match="convergence_key='nope'.*representation/loss"):
        trainer(tmp_path / "a", "alternate.convergence_key=nope").run()
    with pytest.raises(ConfigError, match="seed_frames > 0"):
        trainer(tmp_path / "b", "seed_frames=0")
    with pytest.raises(ConfigError, match="checkpoint_replay=true"):
        trainer(tmp_path / "c", "checkpoint_replay=false")


def test_the_real_aic_agent_runs_the_schedule_and_its_policy_stage_leaves_the_encoder_alone(tmp_path):
    pytest.importorskip("visrep.agents.aic")
    t = trainer(tmp_path, "agent.name=aic", "agent.batch_size=16", "agent.hidden_dim=32",
                "agent.dynamics_hidden_dim=32", "encoder.name=conv4", "encoder.feature_dim=16", "frames=120",
                "alternate.policy_updates=3", "alternate.max_epochs=2")
    seen, update = [], t.agent.update

    def recording_update(batch, step):
        seen.append({k: v.clone() for k, v in t.agent.encoder.state_dict().items()})
        return update(batch, step)

    t.agent.update = recording_update
    assert t.run()["frame"] == 120
    assert len(seen) == 6
    for stage in (seen[:3], seen[3:]):
        assert all(torch.equal(stage[0][k], s[k]) for s in stage[1:] for k in s)
    assert any(not torch.equal(seen[0][k], seen[3][k]) for k in seen[0])  # trained between the stages
    assert {r["stage"] for r in rows(t.run_dir, "stages")} == {"collect", "represent", "policy"}
