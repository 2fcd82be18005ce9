"""ViZDoom medikit (envs/vizdoom.py): events from recorded game variables give the configured reward
totals; a real scripted episode for the wiring (spaces, frames, survival, termination vs truncation);
evaluate() reports survival time; a missing package fails with the install hint."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from visrep.envs.vizdoom import VIZDOOM_HINT, Events, VizDoomConfig, event_reward, tic_events

WEIGHTS = dict(alive_reward=2.0, medikit_reward=30.0, vial_reward=-50.0, death_reward=-7.0)

# per-step (HEALTH, ITEMCOUNT) before the step and after each of its 4 tics, as recorded from the game:
# acid bites 8 every 32 tics, a medikit gives +20 (capped at 100), a poison vial is a counted item
RECORDED = [
    ([92, 92, 84, 84, 84], [0, 0, 0, 0, 0], False),  # acid only
    ([44, 44, 64, 64, 56], [0, 0, 0, 0, 0], False),  # a medikit, then acid in the same step
    ([84, 84, 54, 54, 54], [0, 0, 1, 1, 1], False),  # a vial
    ([60, 80, 80, 60, 60], [0, 0, 0, 1, 1], False),  # a medikit and a vial
    ([8, 8, 0, 0, 0], [1, 1, 1, 1, 1], True),  # death on the acid
]


def test_events_from_recorded_game_variables_give_the_configured_totals():
    cfg = VizDoomConfig(**WEIGHTS)
    events = [tic_events(np.array(h), np.array(i), died) for h, i, died in RECORDED]
    assert events == [Events(0, 0, False), Events(1, 0, False), Events(0, 1, False), Events(1, 1, False),
                      Events(0, 0, True)]
    rewards = [event_reward(cfg, e) for e in events]
    # alive on the 4 steps before death, 2 medikits, 2 vials, one death (no alive pay on the fatal step)
    assert rewards == [2.0, 32.0, -48.0, -18.0, -7.0]
    assert sum(rewards) == 4 * 2.0 + 2 * 30.0 + 2 * -50.0 - 7.0
    default = VizDoomConfig()
    assert event_reward(default, Events(1, 0, False)) == 101.0  # a medikit pays (the printed -100 would punish it)
    assert event_reward(default, Events(0, 1, False)) == -99.0


def test_missing_package_names_the_extra(monkeypatch):
    from visrep.envs.vizdoom import make_vizdoom

    monkeypatch.setitem(sys.modules, "vizdoom", None)
    with pytest.raises(ImportError, match=r"pip install 'visrep\[vizdoom\]'") as info:
        make_vizdoom(VizDoomConfig(), 0)
    assert str(info.value) == VIZDOOM_HINT


def scripted_episode(env, action: int, seed: int):
    obs, _ = env.reset(seed=seed)
    total, infos, done = 0.0, [], False
    while not done:
        obs, reward, terminated, truncated, info = env.step(action)
        total += reward
        infos.append(info)
        done = terminated or truncated
    return obs, total, terminated, truncated, infos


def test_real_scripted_episode_wiring():
    pytest.importorskip("vizdoom")
    from visrep.envs.vizdoom import make_vizdoom

    cfg = VizDoomConfig(size=32, frame_stack=2, action_repeat=5, **WEIGHTS)
    env = make_vizdoom(cfg, seed=0)
    assert env.observation_space.shape == (6, 32, 32) and env.action_space.n == 4
    assert env.get_wrapper_attr("frame_stack") == 2 and env.get_wrapper_attr("action_repeat") == 5
    # turning in place on the acid: the agent dies, picking up whatever spawns on it
    obs, total, terminated, truncated, infos = scripted_episode(env, action=2, seed=1)
    assert obs.dtype == np.uint8 and obs.shape == (6, 32, 32), (obs.dtype, obs.shape)
    assert terminated and not truncated
    steps = len(infos)
    medikits, vials = sum(i["medikits"] for i in infos), sum(i["vials"] for i in infos)
    assert total == (steps - 1) * 2.0 + 30.0 * medikits - 50.0 * vials - 7.0
    # survival: agent steps, and game tics = steps * frame skip (the fatal step may end early)
    assert [i["survival_steps"] for i in infos] == list(range(1, steps + 1))
    assert infos[-1]["survival_frames"] == sum(i["frames"] for i in infos)
    assert all(i["frames"] == 5 for i in infos[:-1]) and 1 <= infos[-1]["frames"] <= 5
    assert env.render().shape == (32, 32, 3)
    env.close()


def test_timeout_truncates_and_evaluate_reports_survival():
    pytest.importorskip("vizdoom")
    from visrep.envs.vizdoom import make_vizdoom
    from visrep.train.evaluate import evaluate

    env = make_vizdoom(VizDoomConfig(size=16, frame_stack=1, action_repeat=4, episode_tics=40), seed=0)

    class TurnLeft:
        def act(self, obs, step, eval_mode):
            return np.asarray(2)

    _, _, terminated, truncated, infos = scripted_episode(env, action=2, seed=0)
    assert truncated and not terminated  # a time limit, bootstrapped through
    result = evaluate(TurnLeft(), env, episodes=2, seed=0, step=0)
    assert result["survival_mean"] == result["survival_min"] == result["survival_max"] == len(infos) == 10
    assert result["survival_std"] == 0.0
    env.close()


def test_evaluate_reports_no_survival_for_envs_without_it():
    from visrep import config
    from visrep.train import builders
    from visrep.train.evaluate import evaluate

    cfg = config.load("vizdoom/fake-dqn", [])
    env = builders.build_eval_env(cfg)

    class Stay:
        def act(self, obs, step, eval_mode):
            return np.asarray(0)

    assert "survival_mean" not in evaluate(Stay(), env, 1, 0, 0)


def test_medikit_preset_trains_end_to_end_and_logs_survival(tmp_path, monkeypatch):
    """`visrep train vizdoom/medikit-dqn-quick` on the real game, shrunk (32x32, a small conv, 400
    frames): eval.csv carries the survival columns beside the return."""
    pytest.importorskip("vizdoom")
    import csv

    from visrep import cli

    monkeypatch.chdir(tmp_path)
    assert cli.main(["train", "vizdoom/medikit-dqn-quick", "env.size=32", "env.episode_tics=200",
                     "encoder.name=conv", "encoder.depth=2", "encoder.channels=8", "encoder.feature_dim=16",
                     "agent.hidden_dim=32", "precision=fp32", "channels_last=false", "frames=400",
                     "seed_frames=200", "eval_every_frames=400", "eval_episodes=1", "checkpoint_every_frames=400",
                     "run_name=medikit", "progress=false", "tensorboard=false", "torch_threads=1"]) == 0
    rows = list(csv.DictReader(open(next(tmp_path.rglob("eval.csv")))))
    assert rows and {"return_mean", "survival_mean", "survival_std", "survival_min", "survival_max"} <= set(rows[-1])
    assert 1 <= float(rows[-1]["survival_mean"]) <= 50  # at most 200 tics / frame skip 4


def test_bench_replay_bytes_store_each_frame_once():
    # the replay figure of `visrep bench vizdoom`: one 3x84x84 frame plus the slot's metadata (int64
    # action and episode start, float32 reward, three flags), against 2 x 3 stacked frames stored naively
    pytest.importorskip("vizdoom")
    from visrep.bench.vizdoom import replay_bytes
    from visrep.envs.vizdoom import make_vizdoom

    env = make_vizdoom(VizDoomConfig(), seed=0)
    try:
        result = replay_bytes(env, capacity=64)
    finally:
        env.close()
    assert result["frame_bytes"] == 3 * 84 * 84
    assert result["replay_bytes_per_transition"] == 3 * 84 * 84 + 8 + 8 + 4 + 3
    assert result["naive_stacked_bytes_per_transition"] == 6 * 3 * 84 * 84 + 4 + 4 + 1
    assert result["replay_vs_naive"] == pytest.approx(result["replay_bytes_per_transition"] / (6 * 21168 + 9))
