"""Experts and expert datasets (issue 13 part 1): Minari round trip, card, refusals, recording, the CLI."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("minari")
pytest.importorskip("h5py")

from visrep import cli  # noqa: E402
from visrep.data.demos import DemosError  # noqa: E402
from visrep.data.minari_io import (  # noqa: E402
    EpisodeRecord,
    content_hash,
    folder_bytes,
    import_minari,
    load_demos,
    save_demos,
)
from visrep.envs.fake import FakeConfig, FakeEnv  # noqa: E402
from visrep.imitation.expert import ExpertConfig  # noqa: E402
from visrep.train.evaluate import episode_seed  # noqa: E402


def random_episodes(lengths=(5, 7), size=84, state_dim=4, action_dim=2, seed=0):
    """Noise frames over the whole uint8 range: a lossy (JPEG) store cannot give them back."""
    rng = np.random.default_rng(seed)
    episodes = []
    for i, t in enumerate(lengths):
        episodes.append(EpisodeRecord(
            frames=rng.integers(0, 256, (t + 1, 3, size, size), dtype=np.uint8),
            states=rng.normal(size=(t + 1, state_dim)).astype(np.float32),
            actions=rng.uniform(-1, 1, (t, action_dim)).astype(np.float32),
            rewards=rng.uniform(0, 1, t).astype(np.float32),
            terminations=np.zeros(t, bool),
            truncations=np.r_[np.zeros(t - 1, bool), True],
            seed=100 + i))
    return episodes


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    folder = tmp_path_factory.mktemp("demos") / "demos"
    episodes = random_episodes()
    card = save_demos(folder, episodes, "cartpole_swingup", {"expert": {"run_dir": "r"}})
    return folder, episodes, card


def copy_of(folder: Path, tmp_path: Path) -> Path:
    import shutil

    return Path(shutil.copytree(folder, tmp_path / "copy"))


def test_round_trip_is_exact_in_every_field(saved):
    folder, episodes, card = saved
    demos = load_demos(folder)
    assert len(demos) == 12 and demos.num_episodes == 2
    # T rows per episode: the observation after the final action is stored in Minari but is no step
    np.testing.assert_array_equal(demos.frames, np.concatenate([e.frames[:-1] for e in episodes]))
    assert demos.frames.dtype == np.uint8
    np.testing.assert_array_equal(demos.states, np.concatenate([e.states[:-1] for e in episodes]))
    np.testing.assert_array_equal(demos.actions, np.concatenate([e.actions for e in episodes]))
    np.testing.assert_array_equal(demos.rewards, np.concatenate([e.rewards for e in episodes]))
    np.testing.assert_array_equal(demos.episode, [0] * 5 + [1] * 7)
    assert demos.meta["hash"] == card["hash"] == content_hash(demos)
    assert demos.meta["task"] == "cartpole_swingup" and demos.meta["expert"] == {"run_dir": "r"}


def test_the_minari_dataset_is_minari_readable_with_single_frames(saved):
    folder, episodes, card = saved
    minari = import_minari()
    dataset = minari.MinariDataset(folder / card["dataset_id"] / "data")
    first = next(dataset.iterate_episodes())
    assert first.observations["pixels"].shape == (6, 3, 84, 84)  # single frames, no stack
    assert first.observations["state"].shape == (6, 4)
    np.testing.assert_array_equal(first.observations["pixels"], episodes[0].frames)
    assert dataset.total_steps == 12
    # Minari JPEG-encodes (H, W, C) uint8 boxes by default (lossy); a CHW box is not one, and the flag is off
    assert json.loads((folder / card["dataset_id"] / "data" / "metadata.json").read_text())["jpeg_encoding"] is False


def test_writing_leaves_minari_root_as_it_was(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", "/somewhere/else")
    save_demos(tmp_path / "a", random_episodes((2,), size=8), "fake", {})
    assert os.environ["MINARI_DATASETS_PATH"] == "/somewhere/else"
    monkeypatch.delenv("MINARI_DATASETS_PATH")
    save_demos(tmp_path / "b", random_episodes((2,), size=8), "fake", {})
    assert "MINARI_DATASETS_PATH" not in os.environ
    assert not (Path.home() / ".minari" / "datasets" / "fake").exists()


def test_a_relative_folder_round_trips(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    episodes = random_episodes((3,), size=8)
    save_demos(Path("runs/x/demos"), episodes, "fake", {})
    np.testing.assert_array_equal(load_demos(Path("runs/x")).frames, episodes[0].frames[:-1])


def test_card_sizes_and_returns(saved):
    folder, episodes, card = saved
    returns = [float(np.sum(e.rewards, dtype=np.float64)) for e in episodes]
    assert card["expert_return_mean"] == pytest.approx(np.mean(returns))
    assert card["expert_return_std"] == pytest.approx(np.std(returns))
    assert (card["episodes"], card["frames"], card["frame_shape"]) == (2, 12, [3, 84, 84])
    assert card["bytes_on_disk"] == folder_bytes(folder / card["dataset_id"])
    assert card["raw_uint8_bytes_per_frame"] == 3 * 84 * 84
    assert card["bytes_per_frame_vs_raw"] == pytest.approx(card["bytes_on_disk"] / 12 / (3 * 84 * 84))
    assert card["episode_seeds"] == [100, 101]
    assert json.loads((folder / "card.json").read_text()) == card


def test_saving_over_a_dataset_is_refused(saved):
    folder, episodes, _ = saved
    with pytest.raises(DemosError, match="already holds"):
        save_demos(folder, episodes, "cartpole_swingup", {})


def one_line_refusal(path, match, **expect):
    with pytest.raises(DemosError, match=match) as info:
        load_demos(path, **expect)
    assert "\n" not in str(info.value)


def test_another_task_and_other_shapes_are_refused(saved):
    folder, _, _ = saved
    one_line_refusal(folder, "recorded on task 'cartpole_swingup', not 'walker_walk'", expect_task="walker_walk")
    one_line_refusal(folder, r"shape \(3, 84, 84\), expected \(3, 64, 64\)", expect_shape=(3, 64, 64))
    assert len(load_demos(folder, expect_task="cartpole_swingup", expect_shape=(3, 84, 84))) == 12


def test_missing_and_malformed_datasets_are_refused(saved, tmp_path):
    folder, _, card = saved
    one_line_refusal(tmp_path / "nothing", "no expert dataset")
    bad_json = copy_of(folder, tmp_path / "json")
    (bad_json / "card.json").write_text("{not json")
    one_line_refusal(bad_json, "not valid JSON")
    missing = copy_of(folder, tmp_path / "missing")
    (missing / "card.json").write_text(json.dumps({k: v for k, v in card.items() if k != "hash"}))
    one_line_refusal(missing, "lacks hash")
    lying = copy_of(folder, tmp_path / "lying")
    (lying / "card.json").write_text(json.dumps({**card, "frames": 13}))
    one_line_refusal(lying, "frames=12 but the card says 13")
    no_data = copy_of(folder, tmp_path / "no_data")
    (no_data / card["dataset_id"] / "data" / "metadata.json").unlink()
    one_line_refusal(no_data, "holds no Minari dataset")


def test_truncated_and_altered_data_are_refused(saved, tmp_path):
    import h5py

    folder, _, card = saved
    truncated = copy_of(folder, tmp_path / "truncated")
    data_file = truncated / card["dataset_id"] / "data" / "main_data.hdf5"
    data_file.write_bytes(data_file.read_bytes()[: data_file.stat().st_size // 2])
    one_line_refusal(truncated, "unreadable or truncated")
    altered = copy_of(folder, tmp_path / "altered")
    with h5py.File(altered / card["dataset_id"] / "data" / "main_data.hdf5", "r+") as f:
        pixels = f["episode_1/observations/pixels"]
        pixels[0, 0, 0, 0] = (int(pixels[0, 0, 0, 0]) + 1) % 256  # one pixel of one frame
    one_line_refusal(altered, "content hash differs")


def test_wrong_observation_fields_are_refused(saved, tmp_path):
    import h5py

    folder, _, card = saved
    renamed = copy_of(folder, tmp_path / "renamed")
    with h5py.File(renamed / card["dataset_id"] / "data" / "main_data.hdf5", "r+") as f:
        for episode in ("episode_0", "episode_1"):
            f.move(f"{episode}/observations/state", f"{episode}/observations/qpos")
    with pytest.raises(DemosError) as info:
        load_demos(renamed)
    assert "\n" not in str(info.value)


def test_minari_is_imported_lazily_and_its_absence_names_the_extra(monkeypatch):
    code = ("import sys, visrep, visrep.cli, visrep.registry, visrep.data.minari_io, visrep.imitation.expert, "
            "visrep.commands.expert; print('minari' in sys.modules, 'h5py' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]
    monkeypatch.setitem(sys.modules, "minari", None)  # as if not installed
    with pytest.raises(ImportError, match=r"pip install 'visrep\[imitation\]'"):
        import_minari()


def fake_frame(state: np.ndarray, size: int) -> np.ndarray:
    """The fake env's render of a state ``concat(p, g)``: (3, size, size)."""
    env = FakeEnv(FakeConfig(from_pixels=True, size=size), seed=0)
    env._position, env._goal = state[:1].astype(np.float64), state[1:].astype(np.float64)
    return env._frame()


@pytest.fixture(scope="module")
def expert_run(tmp_path_factory):
    """`visrep expert imitation/fake-expert-debug`: trains a tiny SAC on fake states, records 3 episodes."""
    runs = tmp_path_factory.mktemp("runs")
    assert cli.main(["expert", "imitation/fake-expert-debug", f"runs_dir={runs}", "seed=4"]) == 0
    (run_dir,) = [p.parent for p in runs.rglob("config.yaml")]
    return run_dir


def test_cli_trains_then_records_a_dataset_with_its_card(expert_run):
    demos = load_demos(expert_run, expect_task="fake", expect_shape=(3, 16, 16))
    card = demos.meta
    assert (card["episodes"], card["frames"], demos.num_episodes, len(demos)) == (3, 60, 3, 60)
    assert card["expert"]["run_dir"] == str(expert_run)
    assert Path(card["expert"]["checkpoint"]).is_file() and card["expert"]["frames_trained"] == 300
    assert card["env"]["from_pixels"] is True and card["expert_env"]["from_pixels"] is False
    assert card["action_repeat"] == 1 and card["expert"]["deterministic"] is True
    # seeds derived from the episode index, clear of the training and evaluation seeds
    assert card["episode_seeds"] == [episode_seed(4 + 30_000, i) for i in range(3)]
    assert card["expert_return_mean"] == pytest.approx(demos.episode_returns().mean())


def test_each_frame_is_the_render_of_the_state_the_expert_acted_on(expert_run):
    demos = load_demos(expert_run)
    for row in (0, 1, 19, 20, 59):
        np.testing.assert_array_equal(demos.frames[row], fake_frame(demos.states[row], 16))
    # and the stored reward is the one the stored action earned from the stored state
    p, g = demos.states[0, 0], demos.states[0, 1]
    moved = np.clip(p + 0.25 * np.clip(demos.actions[0, 0], -1, 1), -1, 1)
    assert demos.rewards[0] == pytest.approx(1 - abs(moved - g) / 2, abs=1e-6)


def test_stacks_built_at_load_never_cross_episodes(expert_run):
    demos = load_demos(expert_run)
    stacks = demos.stacks(3).reshape(len(demos), 3, 3, 16, 16)
    starts = np.flatnonzero(np.r_[True, np.diff(demos.episode) != 0])
    assert list(starts) == [0, 20, 40]
    for row in range(len(demos)):
        first = starts[starts <= row].max()
        expected = [demos.frames[max(row - k, first)] for k in (2, 1, 0)]
        np.testing.assert_array_equal(stacks[row], np.stack(expected))
    # the first stack of episode 1 repeats its own first frame, not episode 0's last frames
    assert not np.array_equal(stacks[20, 0], demos.frames[19])


def test_recording_from_a_run_is_deterministic_and_takes_options(expert_run, tmp_path):
    first = load_demos(expert_run)
    out = tmp_path / "again"
    assert cli.main(["expert", "--from", str(expert_run), "episodes=2", f"out={out}"]) == 0
    again = load_demos(out)
    assert again.num_episodes == 2
    np.testing.assert_array_equal(again.frames, first.frames[:40])  # same seeds, policy mean: same data
    np.testing.assert_array_equal(again.actions, first.actions[:40])
    sampled = tmp_path / "sampled"
    assert cli.main(["expert", "--from", str(expert_run), "expert.episodes=2", "deterministic=false",
                     f"out={sampled}"]) == 0
    assert not np.array_equal(load_demos(sampled).actions, again.actions)


def test_min_return_keeps_only_the_episodes_that_reach_it_and_the_card_names_the_rest(expert_run, tmp_path, capsys):
    every = tmp_path / "every"
    assert cli.main(["expert", "--from", str(expert_run), "episodes=6", f"out={every}"]) == 0
    first = load_demos(every)
    returns, seeds = first.meta["expert_returns"], first.meta["episode_seeds"]
    bar = sorted(returns)[2]
    kept = [i for i, r in enumerate(returns) if r >= bar]
    assert 0 < len(kept) < 6, returns  # the fake expert's returns differ by seed
    out = tmp_path / "kept"
    assert cli.main(["expert", "--from", str(expert_run), f"episodes={len(kept)}", f"min_return={bar}",
                     "max_attempts=6", f"out={out}"]) == 0
    demos = load_demos(out)
    assert demos.meta["episode_seeds"] == [seeds[i] for i in kept]  # the same seeds, in order, the failures skipped
    assert demos.meta["min_return"] == bar and min(demos.meta["expert_returns"]) >= bar
    assert demos.meta["rejected"] == [{"seed": seeds[i], "return": pytest.approx(returns[i])}
                                      for i in range(6) if i not in kept]
    ids = np.unique(first.episode)
    np.testing.assert_array_equal(demos.actions, np.concatenate([first.actions[first.episode == ids[i]] for i in kept]))
    capsys.readouterr()
    assert cli.main(["expert", "--from", str(expert_run), "episodes=2", f"min_return={max(returns) + 1}",
                     "max_attempts=3", f"out={tmp_path / 'none'}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "expert.min_return" in err[0] and "in 0 of 3 episodes" in err[0], err
    assert "train the expert longer" in err[0] and not (tmp_path / "none").exists()
    with pytest.raises(ValueError, match="max_attempts=2"):
        ExpertConfig(episodes=3, max_attempts=2)


def test_cli_refuses_bad_options_and_datasets_in_one_line(expert_run, tmp_path, capsys):
    assert cli.main(["expert", "--from", str(expert_run), "episode=2"]) == 2
    assert cli.main(["expert", "--from", str(expert_run), f"out={expert_run / 'demos'}"]) == 2
    assert cli.main(["expert", "--from", str(tmp_path)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 3, lines
    assert "unknown key 'expert.episode'" in lines[0] and "episodes" in lines[0]
    assert "already holds an expert dataset" in lines[1]
    assert "not a visrep run dir" in lines[2]


def test_dmc_recording_stores_the_pixel_envs_frames():
    """A state env's render is the pixel env's observation of the same physics state and seed."""
    pytest.importorskip("dm_control")
    from visrep.envs.dmc import DMCConfig, make_dmc
    from visrep.imitation.expert import record

    class Constant:
        def act(self, obs, step, eval_mode):
            return np.full(1, 0.5, np.float32)

    state_env = make_dmc(DMCConfig(task="cartpole_swingup", from_pixels=False, action_repeat=8), seed=3)
    pixel_env = make_dmc(DMCConfig(task="cartpole_swingup", from_pixels=True, frame_stack=1, action_repeat=8),
                         seed=3)
    (episode,) = record(Constant(), state_env, episodes=1, seed=11)
    assert episode.frames.shape == (126, 3, 84, 84) and episode.states.shape == (126, 5)  # 1000 / 8 steps
    assert episode.truncations[-1] and not episode.terminations.any()
    obs, _ = pixel_env.reset(seed=episode_seed(11, 0))
    np.testing.assert_array_equal(episode.frames[0], obs)
    for t in range(3):
        obs, reward, *_ = pixel_env.step(episode.actions[t])
        np.testing.assert_array_equal(episode.frames[t + 1], obs)
        assert reward == pytest.approx(episode.rewards[t])
    state_env.close()
    pixel_env.close()


def test_dataset_benchmark_prints_bytes_per_frame_against_raw(saved, capsys):
    from visrep.bench.dataset import main

    folder, _, card = saved
    assert main([str(folder), "--json"]) == 0
    (result,) = json.loads(capsys.readouterr().out)
    assert result["frames"] == 12 and result["raw_uint8_bytes_per_frame"] == 3 * 84 * 84
    assert result["bytes_per_frame_vs_raw"] == pytest.approx(card["bytes_per_frame_vs_raw"])
    assert result["raw_step_bytes"] == 3 * 84 * 84 + 4 * (4 + 2 + 1)


def test_the_study_protocol_presets_act_every_env_step_and_the_quick_ones_at_the_planet_rate():
    """The visual-imitation report's expert is SB3 SAC on state, one action per env step (1,000-step
    episodes): the paper presets of expert and imitators run at action repeat 1; the CPU-scale -quick
    presets keep the PlaNet rates (8 / 2 / 4) their recorded numbers ran at (docs/methods/imitation.md)."""
    from visrep import config

    for task, planet in {"cartpole_swingup": 8, "walker_walk": 2, "reacher_easy": 4}.items():
        for kind in ("expert", "bc", "knn", "abc-crop", "abc-translate"):
            assert config.load(f"imitation/{task}-{kind}").env.action_repeat == 1
            assert config.load(f"imitation/{task}-{kind}-quick").env.action_repeat == planet
    assert config.load("imitation/fake-expert-debug").env.action_repeat == 1  # the end-to-end chain's tests


def test_a_stopped_expert_records_nothing_and_resume_continues_it_then_records(expert_run, tmp_path, monkeypatch,
                                                                              capsys):
    """``visrep expert --resume RUN``: a stopped expert (Ctrl-C, SIGTERM, a sweep or reproduce stopped) keeps
    its checkpoint and records no demos from the half-trained policy; resuming trains on to the budget and
    records as a straight run does (same seed, same data as ``expert_run``)."""
    from visrep.train import dispatch

    runs = tmp_path / "runs"
    real = dispatch.run
    monkeypatch.setattr(dispatch, "run", lambda cfg, run_dir, resume=False: {"stopped": True, "frame": 200})
    assert cli.main(["expert", "imitation/fake-expert-debug", f"runs_dir={runs}", "seed=4"]) == 0
    (run_dir,) = [p.parent for p in runs.rglob("config.yaml")]
    assert not (run_dir / "demos").exists() and "expert --resume" in capsys.readouterr().err
    monkeypatch.setattr(dispatch, "run", real)
    # a run that stopped at 200 of its 300 frames, with a checkpoint there
    assert cli.main(["train", "imitation/fake-expert-debug", f"runs_dir={tmp_path / 'part'}", "seed=4",
                     "frames=200", "checkpoint_every_frames=100"]) == 0
    (part,) = [p.parent for p in (tmp_path / "part").rglob("config.yaml")]
    assert cli.main(["expert", "--resume", str(part), "frames=300"]) == 0
    resumed, straight = load_demos(part), load_demos(expert_run)
    assert resumed.meta["expert"]["frames_trained"] == 300
    np.testing.assert_array_equal(resumed.actions, straight.actions)
