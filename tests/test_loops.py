"""The shared loop parts: paradigms as registry rows, discrete actions, evaluation env wiring, resume rules.

Everything registered here (a toy paradigm, a toy env, a toy discrete agent) is added from this file
through ``visrep.registry`` — no core file knows about it.
"""

from __future__ import annotations

import csv
import dataclasses
from dataclasses import dataclass
from pathlib import Path

import gymnasium
import numpy as np
import pytest
import torch
import yaml
from gymnasium import spaces

from visrep import checkpoint, config, registry, rundir
from visrep.cli import main
from visrep.errors import CheckpointError
from visrep.train import off_policy, on_policy

FAST = ["progress=false", "tensorboard=false"]


def rows(run_dir: Path, kind: str = "eval") -> list[dict[str, str]]:
    path = Path(run_dir) / f"{kind}.csv"
    with path.open() as f:
        return list(csv.DictReader(f))


def eval_frames(run_dir: Path) -> list[tuple[int, float]]:
    return [(int(r["frame"]), float(r["return_mean"])) for r in rows(run_dir)]


# ---------------------------------------------------------------- a paradigm is a registry row
@dataclass(frozen=True)
class ToyConfig:
    steps: int = 2


TOY_CALLS: list[dict] = []


def toy_run(cfg, run_dir, resume=False):
    TOY_CALLS.append({"steps": cfg.toy.steps, "run_dir": Path(run_dir), "resume": resume})
    return {"frame": cfg.toy.steps}


def test_a_toy_paradigm_registered_from_a_test_runs_through_visrep_train(tmp_path, registry_rows):
    registry.register_section("toy", ToyConfig)
    registry.register_paradigm("toy", toy_run, sections=("toy",))
    TOY_CALLS.clear()
    assert main(["train", "debug", "paradigm=toy", "toy.steps=5", f"runs_dir={tmp_path}", *FAST]) == 0
    assert [c["steps"] for c in TOY_CALLS] == [5]
    saved = yaml.safe_load((TOY_CALLS[0]["run_dir"] / "config.yaml").read_text())
    assert saved["paradigm"] == "toy" and saved["toy"] == {"steps": 5}
    # the preset's replay section is kept (the preset names it); a section nobody named is not written
    assert "pretrain" not in saved and "collect" not in saved


def test_config_yaml_holds_only_the_sections_its_paradigm_uses(tmp_path):
    off = config.load("debug", [f"runs_dir={tmp_path}"]).to_dict()
    assert "replay" in off and "pretrain" not in off and "collect" not in off
    ppo = config.load("carracing/ppo-raw-quick").to_dict()
    assert "replay" not in ppo and "pretrain" not in ppo
    pretrain = config.load("carracing/pretrain-vae-quick").to_dict()
    assert "pretrain" in pretrain
    # an unused section still reads as its defaults, and an old config.yaml carrying every section loads
    assert config.load("debug").pretrain.batch_size == 64
    old = {**off, "collect": {}, "pretrain": {"epochs": 3}}
    assert config.from_dict(old).pretrain.epochs == 3


def test_unknown_paradigm_is_one_line_with_the_choices():
    with pytest.raises(config.ConfigError, match="paradigm='of_policy' is not valid.*did you mean 'off_policy'"):
        config.load("debug", ["paradigm=of_policy"])


# ---------------------------------------------------------------- discrete actions in the off-policy loop
@dataclass(frozen=True)
class ToyDiscreteConfig:
    name: str = "toy_discrete"
    batch_size: int = 16


class ToyDiscreteAgent:
    """Greedy on a learned table of action values for the 1-d fake env (a stand-in for DQN)."""

    def __init__(self, cfg, n: int):
        self.cfg, self.n = cfg, n
        self.q = torch.nn.Linear(2, n)
        self.opt = torch.optim.SGD(self.q.parameters(), lr=0.1)
        self.batches: list[tuple[torch.dtype, tuple]] = []
        self.rng = np.random.default_rng(0)

    def act(self, obs, step, eval_mode):
        if not eval_mode and self.rng.random() < 0.3:
            return np.int64(self.rng.integers(self.n))
        with torch.no_grad():
            return np.int64(self.q(torch.as_tensor(obs, dtype=torch.float32)).argmax().item())

    def update(self, batch, step):
        self.batches.append((batch.action.dtype, tuple(batch.action.shape)))
        q = self.q(batch.obs.float()).gather(1, batch.action.long().view(-1, 1))
        loss = ((q - batch.reward) ** 2).mean()
        self.opt.zero_grad()
        loss.backward()
        self.opt.step()
        return {"toy/loss": loss.item()}

    def parts(self):
        return {"q": self.q}

    def state_dict(self):
        return {"q": self.q.state_dict(), "opt": self.opt.state_dict()}

    def load_state_dict(self, state):
        self.q.load_state_dict(state["q"])
        self.opt.load_state_dict(state["opt"])


def make_toy_discrete(cfg, encoder, obs_shape, action_space, device, objective=None, **_):
    assert isinstance(action_space, spaces.Discrete), action_space
    return ToyDiscreteAgent(cfg, int(action_space.n))


DISCRETE = ["env.name=fake", "env.from_pixels=false", "env.frame_stack=1", "env.discrete=true",
            "env.episode_steps=20", "encoder.name=identity", "agent.name=toy_discrete", "frames=400",
            "seed_frames=60", "eval_every_frames=200", "eval_episodes=2", "checkpoint_every_frames=200"]


def test_discrete_actions_flow_through_the_off_policy_loop(tmp_path, registry_rows):
    registry.register("agent", "toy_discrete", ToyDiscreteConfig, make_toy_discrete)
    cfg = config.load("debug", [f"runs_dir={tmp_path}", *DISCRETE, *FAST])
    trainer = off_policy.OffPolicyTrainer(cfg, rundir.create_run_dir(cfg))
    assert trainer.replay.action_dtype == np.int64 and trainer.replay.action_shape == ()
    result = trainer.run()
    assert result["frame"] == 400 and [f for f, _ in eval_frames(trainer.run_dir)] == [0, 200, 400]
    assert trainer.agent.batches and set(trainer.agent.batches) == {(torch.int64, (16,))}
    actions = trainer.replay.sample(64).action
    assert actions.dtype == torch.int64 and set(actions.tolist()) <= {0, 1, 2}
    assert len(set(actions.tolist())) > 1  # the seed phase draws every index, not a constant


# ---------------------------------------------------------------- the evaluation env, everywhere
@dataclass(frozen=True)
class FlaggedConfig:
    """A fake env whose reward says which config built it: 0 for training, 1 for evaluation."""

    name: str = "flagged"
    evaluation: bool = False
    episode_steps: int = 20

    def for_eval(self):
        return dataclasses.replace(self, evaluation=True)


class _Flagged(gymnasium.Wrapper):
    def __init__(self, env, value):
        super().__init__(env)
        self.value = value

    def step(self, action):
        obs, _, terminated, truncated, info = self.env.step(action)
        return obs, self.value, terminated, truncated, info


def make_flagged(cfg, seed):
    from visrep.envs.fake import FakeConfig, make_fake

    inner = make_fake(FakeConfig(from_pixels=False, frame_stack=1, episode_steps=cfg.episode_steps), seed)
    return _Flagged(inner, 1.0 if cfg.evaluation else 0.0)


@pytest.mark.parametrize("paradigm", ["off_policy", "on_policy"])
def test_evaluation_uses_the_for_eval_env_in_the_loop_and_in_visrep_eval(tmp_path, registry_rows, paradigm):
    registry.register("env", "flagged", FlaggedConfig, make_flagged)
    agent = ["agent.name=sac", "agent.augment=none", "agent.hidden_dim=32", "agent.batch_size=16", "seed_frames=40"] \
        if paradigm == "off_policy" else ["agent.name=ppo", "agent.hidden_dim=32", "agent.rollout_steps=40",
                                           "agent.batch_size=20", "agent.epochs=1"]
    args = ["train", "debug", f"paradigm={paradigm}", "env.name=flagged", "encoder.name=identity",
            "frames=80", "eval_every_frames=80", "eval_episodes=1", "checkpoint_every_frames=80",
            f"runs_dir={tmp_path}", *agent, *FAST]
    assert main(args) == 0
    run_dir = next(p.parent for p in tmp_path.rglob("config.yaml"))
    assert {r for _, r in eval_frames(run_dir)} == {20.0}  # every eval step rewarded: the eval env
    assert all(float(r["episode_return"]) == 0.0 for r in rows(run_dir, "train") if r.get("episode_return"))
    assert main(["eval", str(run_dir), "episodes=2"]) == 0
    assert yaml.safe_load((run_dir / "eval_2ep.json").read_text())["return_mean"] == 20.0


# ---------------------------------------------------------------- resume rules
def test_resume_with_no_checkpoint_is_refused_in_every_paradigm(tmp_path):
    for i, extra in enumerate([[], ["paradigm=on_policy", "agent.name=ppo", "encoder.name=identity",
                                    "env.from_pixels=false", "env.frame_stack=1"]]):
        cfg = config.load("debug", [f"runs_dir={tmp_path / str(i)}", *extra, *FAST])
        run_dir = rundir.create_run_dir(cfg)
        with pytest.raises(CheckpointError, match="no checkpoint yet"):
            registry.resolve(registry.paradigm(cfg.paradigm).run)(cfg, run_dir, resume=True)


def test_an_evaluation_logged_after_the_last_checkpoint_is_not_counted_twice(tmp_path):
    """A crash after an evaluation but before the next checkpoint: resume cuts eval.csv back."""
    cfg = config.load("debug", [f"runs_dir={tmp_path / 'a'}", "seed=3", *FAST])
    straight = rundir.create_run_dir(cfg)
    off_policy.run(cfg, straight)
    half = config.load("debug", [f"runs_dir={tmp_path / 'b'}", "seed=3", "frames=750", *FAST])
    run_b = rundir.create_run_dir(half)
    off_policy.run(half, run_b)
    # the crash: the checkpoint at 750 is lost; the one at 500 was written before the evaluation at 500
    checkpoint.latest(run_b).unlink()
    assert checkpoint.load(run_b)["counters"]["frame"] == 500
    assert [f for f, _ in eval_frames(run_b)] == [0, 500]
    full = config.from_dict({**half.to_dict(), "frames": cfg.frames})
    off_policy.run(full, run_b, resume=True)
    assert eval_frames(run_b) == eval_frames(straight)
    assert [r["frame"] for r in rows(run_b, "train")] == [r["frame"] for r in rows(straight, "train")]


def test_a_resume_takes_the_configs_learning_rates_and_says_which_changed(tmp_path, capsys):
    """``--resume RUN agent.critic_lr=...`` (a branch ablation from a checkpoint) must train at the new
    rate: torch's ``load_state_dict`` alone would bring the checkpoint's back."""
    cfg = config.load("debug", [f"runs_dir={tmp_path}", "frames=500", *FAST])
    run_dir = rundir.create_run_dir(cfg)
    off_policy.run(cfg, run_dir)
    saved = checkpoint.load(run_dir)["agent"]["critic_opt"]
    assert saved["param_groups"][0]["lr"] == cfg.agent.critic_lr
    capsys.readouterr()
    changed = config.load("debug", [f"runs_dir={tmp_path}", "frames=750", f"agent.critic_lr={cfg.agent.critic_lr / 2}",
                                    *FAST])
    trainer = off_policy.OffPolicyTrainer(changed, run_dir)
    trainer.run(resume=True)
    opt = trainer.agent.critic_opt
    assert opt.param_groups[0]["lr"] == cfg.agent.critic_lr / 2
    assert trainer.agent.actor_opt.param_groups[0]["lr"] == cfg.agent.actor_lr
    assert int(next(iter(opt.state.values()))["step"]) > int(next(iter(saved["state"].values()))["step"])
    err = capsys.readouterr().err
    assert f"critic_opt.lr {cfg.agent.critic_lr!r} -> {cfg.agent.critic_lr / 2!r}" in err
    assert "actor_opt" not in err


def test_checkpoint_replay_false_resumes_with_an_empty_buffer(tmp_path):
    cfg = config.load("debug", [f"runs_dir={tmp_path}", "checkpoint_replay=false", "frames=750", *FAST])
    run_dir = rundir.create_run_dir(cfg)
    off_policy.run(cfg, run_dir)
    assert not list((run_dir / "checkpoints").glob("*.replay.npz"))
    trainer = off_policy.OffPolicyTrainer(cfg.replace(frames=1000), run_dir)
    trainer.run(resume=True)
    assert trainer.counters["frame"] == 1000
    assert len(trainer.replay) == 250  # only the 5 episodes of 50 steps collected after the resume, not 1000
    # and a run that checkpoints its replay refuses to resume without the file
    cfg2 = config.load("debug", [f"runs_dir={tmp_path / 'b'}", "frames=500", *FAST])
    run2 = rundir.create_run_dir(cfg2)
    off_policy.run(cfg2, run2)
    for f in (run2 / "checkpoints").glob("*.replay.npz"):
        f.unlink()
    with pytest.raises(CheckpointError, match="checkpoint_replay=false"):
        off_policy.run(cfg2.replace(frames=750), run2, resume=True)


def _ppo_cfg(tmp_path, *overrides):
    base = ["paradigm=on_policy", "env.name=fake", "env.from_pixels=false", "env.frame_stack=1",
            "env.episode_steps=30", "encoder.name=identity", "agent.name=ppo", "agent.hidden_dim=32",
            "agent.batch_size=50", "agent.epochs=2", "agent.rollout_steps=100", "eval_episodes=2",
            "eval_every_frames=250", "checkpoint_every_frames=100", "seed=4", f"runs_dir={tmp_path}", *FAST]
    return config.load("debug", [*base, *overrides])


def _weights(run_dir: Path) -> dict[str, torch.Tensor]:
    state = checkpoint.load(run_dir)["agent"]
    return {f"{part}.{k}": v for part, sd in state.items() if isinstance(sd, dict) for k, v in sd.items()
            if isinstance(v, torch.Tensor)}


def test_ppo_resume_mid_episode_and_mid_rollout_equals_an_uninterrupted_run(tmp_path):
    """Stopped at 250 frames (mid-rollout, mid-episode: episodes are 30, rollouts 100 steps), resumed to 500."""
    straight_cfg = _ppo_cfg(tmp_path / "a", "frames=500")
    straight = rundir.create_run_dir(straight_cfg)
    on_policy.run(straight_cfg, straight)
    half_cfg = _ppo_cfg(tmp_path / "b", "frames=250")
    half = rundir.create_run_dir(half_cfg)
    summary = on_policy.run(half_cfg, half)
    assert summary["frame"] == 250
    assert checkpoint.load(half)["counters"]["frame"] == 200  # the last rollout boundary
    assert len(checkpoint.load(half)["episode_actions"]) == 200 - 6 * 30  # 20 steps into episode 7
    on_policy.run(half_cfg.replace(frames=500), half, resume=True)
    assert eval_frames(half) == eval_frames(straight)
    assert rows(half, "train") == rows(straight, "train") or \
        [(r["frame"], r.get("episode_return")) for r in rows(half, "train")] == \
        [(r["frame"], r.get("episode_return")) for r in rows(straight, "train")]
    a, b = _weights(straight), _weights(half)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    best = torch.load(half / "best.pt", weights_only=True)
    assert best["return_mean"] == max(r for _, r in eval_frames(straight))


def test_ppo_init_from_checks_shapes_like_every_paradigm(tmp_path):
    src_cfg = _ppo_cfg(tmp_path / "src", "frames=100", "agent.hidden_dim=16")
    src = rundir.create_run_dir(src_cfg)
    on_policy.run(src_cfg, src)
    cfg = _ppo_cfg(tmp_path / "dst", "frames=100", f"init_from={src}", "init_parts=actor")
    with pytest.raises(config.ConfigError, match="part 'actor' tensor .* has shape"):
        on_policy.run(cfg, rundir.create_run_dir(cfg))
    ok = _ppo_cfg(tmp_path / "ok", "frames=100", "agent.hidden_dim=16", f"init_from={src}", "init_parts=actor")
    run_dir = rundir.create_run_dir(ok)
    on_policy.run(ok, run_dir)
    assert yaml.safe_load((run_dir / "init_from.json").read_text())["parts"] == ["actor"]


def test_pruning_removes_the_sibling_replay_file_and_keep_zero_keeps_all(tmp_path):
    class Replay:
        def save(self, path):
            np.savez(path, x=np.zeros(1))

    for frame in (1, 2, 3):
        checkpoint.save(tmp_path / "two", frame, {"x": torch.zeros(1)}, replay=Replay(), keep=2)
        checkpoint.save(tmp_path / "all", frame, {"x": torch.zeros(1)}, replay=Replay(), keep=0)
    two = sorted(p.name for p in (tmp_path / "two" / "checkpoints").iterdir())
    assert two == ["step_0000000002.pt", "step_0000000002.replay.npz", "step_0000000003.pt",
                   "step_0000000003.replay.npz"]
    assert len(list((tmp_path / "all" / "checkpoints").iterdir())) == 6


def test_a_damaged_latest_checkpoint_is_named_and_the_newest_good_one_resumes(tmp_path, capsys):
    cfg = config.load("debug", [f"runs_dir={tmp_path / 'a'}", "seed=5", *FAST])
    straight = rundir.create_run_dir(cfg)
    off_policy.run(cfg, straight)
    half = config.load("debug", [f"runs_dir={tmp_path / 'b'}", "seed=5", "frames=1000", *FAST])
    run_b = rundir.create_run_dir(half)
    off_policy.run(half, run_b)
    damaged = checkpoint.latest(run_b)  # frame 1000; the one at 500 is kept (keep_checkpoints=2)
    damaged.write_bytes(damaged.read_bytes()[:100])  # truncated mid-write by a full disk, say
    assert main(["eval", str(run_b), "episodes=1"]) == 0
    assert f"cannot load checkpoint {damaged}" in capsys.readouterr().err
    off_policy.run(config.from_dict({**half.to_dict(), "frames": cfg.frames}), run_b, resume=True)
    err = capsys.readouterr().err
    assert f"cannot load checkpoint {damaged}" in err and "step_0000000500.pt" in err
    assert eval_frames(run_b) == eval_frames(straight)
    for path in checkpoint.list_checkpoints(run_b):
        path.write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="no checkpoint in .* loads"):
        off_policy.run(config.from_dict({**half.to_dict(), "frames": 2000}), run_b, resume=True)


@pytest.mark.parametrize("paradigm", ["off_policy", "alternating"])
def test_a_run_closes_its_envs_when_it_ends(tmp_path, monkeypatch, paradigm):
    """``Parts.close`` runs when a loop ends (the envs' renderers and simulators go with the run)."""
    from visrep.train import builders

    closed = []
    monkeypatch.setattr(builders.Parts, "close", lambda self: closed.append((self.env, self.eval_env)))
    extra = (["paradigm=alternating", "agent.name=aic", "agent.batch_size=16", "agent.hidden_dim=32",
              "agent.dynamics_hidden_dim=32", "encoder.name=conv4", "encoder.feature_dim=16", "env.episode_steps=20",
              "alternate.collect_frames=60", "alternate.policy_updates=3", "alternate.max_epochs=2",
              "alternate.min_epochs=2"] if paradigm == "alternating" else [])
    code = main(["train", "debug", f"runs_dir={tmp_path}", "frames=300", "seed_frames=100", "eval_every_frames=300",
                 "eval_episodes=1", "checkpoint_every_frames=0", *FAST, *extra])
    assert code == 0 and len(closed) == 1 and all(env is not None for env in closed[0])
