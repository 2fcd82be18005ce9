"""The Python API (visrep/api.py): ``visrep.train`` is ``visrep train``'s code path (same eval rows), ``load``
rebuilds the agent from its newest checkpoint, ``make_env`` builds a preset's env, ``evaluate`` runs it."""

from __future__ import annotations

import sys

import numpy as np
import pytest

import visrep
from visrep import cli
from visrep.log import read_csv

pytestmark = pytest.mark.usefixtures("one_thread")
TINY = ["frames=600", "seed_frames=200", "eval_every_frames=300", "eval_episodes=1", "checkpoint_every_frames=300",
        "progress=false"]


def test_train_is_the_cli_run_and_load_evaluate_act_on_its_checkpoint(tmp_path):
    run = visrep.train("debug", *TINY, seed=5, runs_dir=str(tmp_path / "api"))
    assert cli.main(["train", "debug", *TINY, "seed=5", f"runs_dir={tmp_path / 'cli'}"]) == 0
    (cli_eval,) = (tmp_path / "cli").rglob("eval.csv")
    rows = run.eval_rows()
    assert [r["frame"] for r in rows] == [0, 300, 600]
    assert [float(r["return_mean"]) for r in read_csv(cli_eval)] == [r["return_mean"] for r in rows]
    policy = visrep.load(run.run_dir)
    env = visrep.make_env("debug", seed=0, evaluation=True)
    obs, _ = env.reset(seed=0)
    action = policy.act(obs)
    assert action.shape == env.action_space.shape and np.array_equal(action, policy.act(obs))
    result = visrep.evaluate(policy, env, episodes=2, seed=3)
    assert len(result["returns"]) == 2 and np.isfinite(result["return_mean"])
    resumed = visrep.train(resume=run.run_dir, frames=900)
    assert [r["frame"] for r in resumed.eval_rows()][-1] == 900


def test_visrep_eval_of_the_final_checkpoint_is_the_loops_last_eval_row(tmp_path, capsys):
    """One evaluation seed rule (train/builders.build_eval_env): ``visrep eval RUN`` with the run's seed and
    episode count replays the loop's last evaluation exactly, and another seed= gives other episodes."""
    import json

    run = visrep.train("debug", *TINY, "eval_episodes=2", seed=2, runs_dir=str(tmp_path))
    last = run.eval_rows()[-1]
    capsys.readouterr()
    assert cli.main(["eval", str(run.run_dir), "episodes=2"]) == 0
    assert json.loads(capsys.readouterr().out)["return_mean"] == last["return_mean"]
    assert cli.main(["eval", str(run.run_dir), "episodes=2", "seed=9"]) == 0
    assert json.loads(capsys.readouterr().out)["return_mean"] != last["return_mean"]


def test_visrep_eval_at_another_frame_skip_than_training_leaves_the_run_config_alone(tmp_path, capsys):
    """The decoupled study's InfoMax-Action-FS1 row: trained at one frame skip, evaluated at another
    (``visrep eval RUN env.action_repeat=1`` on the fake env, ``env.frame_skip=1`` on CarRacing)."""
    import json

    run = visrep.train("debug", *TINY, "env.action_repeat=2", "eval_episodes=1", seed=1, runs_dir=str(tmp_path))
    before = (run.run_dir / "config.yaml").read_text()
    capsys.readouterr()
    assert cli.main(["eval", str(run.run_dir), "episodes=1", "env.action_repeat=1"]) == 0
    fs1 = json.loads(capsys.readouterr().out)
    assert fs1["env_overrides"] == ["env.action_repeat=1"] and fs1["length_mean"] == 50  # 50 agent steps, not 25
    assert (run.run_dir / "eval_1ep_action_repeat=1.json").is_file()
    assert (run.run_dir / "config.yaml").read_text() == before  # training's setting stays the run's
    assert cli.main(["eval", str(run.run_dir), "env.no_such_key=1"]) == 2


def test_make_env_by_env_name_and_bad_input(tmp_path):
    env = visrep.make_env("fake", from_pixels=False, episode_steps=5)
    obs, _ = env.reset(seed=0)
    assert obs.ndim == 1
    from visrep.config import ConfigError

    with pytest.raises(ConfigError, match="no_such_key"):
        visrep.make_env("debug", no_such_key=1)
    with pytest.raises(Exception, match="not a visrep run dir"):
        visrep.load(tmp_path)


def test_import_visrep_stays_light():
    import subprocess

    code = ("import sys, visrep; heavy = [m for m in ('torch', 'visrep.api', 'dm_control') if m in sys.modules]; "
            "print(heavy, visrep.__all__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[] ['train', 'load', 'make_env', 'evaluate']"
    with pytest.raises(AttributeError):
        visrep.no_such_function  # noqa: B018


def test_registries_from_outside_the_package_train_end_to_end(tmp_path, registry_rows):
    """``visrep.register_env / _encoder / _agent / _instrument`` from user code: the names become
    config values, and ``visrep.train`` runs them (here: state SAC on a registered env, through a
    registered encoder name, with a registered instrument counting rewards)."""
    from dataclasses import dataclass

    from visrep.agents.sac import SACConfig, make_sac
    from visrep.encoders.identity import make_identity
    from visrep.envs.fake import FakeConfig, make_fake
    from visrep.objectives.vae import VAEConfig, make_vae
    from visrep.train import instruments

    @dataclass(frozen=True)
    class ShortConfig(FakeConfig):
        episode_steps: int = 25
        from_pixels: bool = False
        frame_stack: int = 1

    @dataclass(frozen=True)
    class MineConfig(SACConfig):
        hidden_dim: int = 16

    seen: list[float] = []

    class Rewards(instruments.Instrument):
        def observe_reward(self, reward):
            seen.append(reward)

    def rewards(cfg, agent, action_repeat):
        return Rewards()

    visrep.register_env("short_fake", ShortConfig, lambda cfg, seed: make_fake(cfg, seed))
    visrep.register_encoder("passthrough", _identity_config(), make_identity)
    visrep.register_agent("mine", MineConfig, make_sac)
    visrep.register_objective("my_vae", VAEConfig, make_vae)
    visrep.register_instrument(rewards)
    try:
        run = visrep.train("debug", "frames=100", "seed_frames=50", "eval_every_frames=100", "eval_episodes=1",
                           "checkpoint_every_frames=100", "progress=false", env__name="short_fake",
                           encoder__name="passthrough", agent__name="mine", agent__augment="none",
                           agent__batch_size=16, runs_dir=str(tmp_path))
    finally:
        instruments.FACTORIES.remove(rewards)
    assert run.config.env.name == "short_fake" and run.config.agent.hidden_dim == 16  # MineConfig's default
    assert [r["frame"] for r in run.eval_rows()] == [0, 100] and len(seen) == 100
    from visrep import registry

    assert registry.factory("objective", "my_vae") is make_vae
    with pytest.raises(Exception, match="unknown"):
        visrep.train("debug", agent__name="not_registered", runs_dir=str(tmp_path))


def _identity_config():
    from visrep import registry

    return registry.config_class("encoder", "identity")
