"""Imitation policies (docs/methods/imitation.md): VINN nearest neighbour, BC on frozen features, ABC,
the imitation loop through Session and the CLI, an RL run's encoder as the frozen encoder."""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch
from gymnasium import spaces

from visrep import checkpoint, config
from visrep.cli import main
from visrep.data.demos import Demos
from visrep.data.minari_io import EpisodeRecord, save_demos
from visrep.encoders.pretrained import read_header
from visrep.envs.fake import FakeConfig, make_fake
from visrep.errors import ConfigError
from visrep.imitation import bc, knn
from visrep.imitation.embed import cached_embeddings, embed, weights_hash
from visrep.train import imitate
from visrep.train.builders import build_agent, build_eval_env
from visrep.train.evaluate import evaluate
from visrep.types import Batch

FAST = ["progress=false", "tensorboard=false"]
BOX = spaces.Box(-1.0, 1.0, (1,), np.float32)


# ---------------------------------------------------------------- fake-env expert data
@dataclass(frozen=True)
class FakeTask(FakeConfig):
    task: str = "fake"


def expert_records(episodes: int, steps: int = 20, size: int = 16, seed: int = 0) -> list[EpisodeRecord]:
    """Scripted expert ``a = sign(g - p)`` on the fake env; frames are ``env.render()`` (C, H, W)."""
    env = make_fake(FakeConfig(size=size, frame_stack=1, episode_steps=steps), seed)
    out = []
    for e in range(episodes):
        env.reset(seed=seed * 1000 + e)
        frames, states, actions, rewards, done = [], [], [], [], False
        while True:
            inner = env.unwrapped
            frames.append(env.render().transpose(2, 0, 1))
            states.append(np.r_[inner._position, inner._goal].astype(np.float32))
            if done:
                break
            action = np.sign(inner._goal - inner._position).astype(np.float32)
            _, reward, terminated, truncated, _ = env.step(action)
            actions.append(action)
            rewards.append(reward)
            done = terminated or truncated
        t = len(actions)
        out.append(EpisodeRecord(np.stack(frames), np.stack(states), np.stack(actions), np.asarray(rewards, np.float32),
                                 np.zeros(t, bool), np.r_[np.zeros(t - 1, bool), True], seed * 1000 + e))
    return out


def expert_demos(episodes: int = 20, seed: int = 0) -> Demos:
    from visrep.data.minari_io import to_demos

    return to_demos(expert_records(episodes, seed=seed))


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("demos") / "demos"
    save_demos(folder, expert_records(20), "fake", {})
    return folder


def policy_cfg(preset: str = "imitation/fake-bc-debug", *overrides: str):
    return config.load(preset, list(overrides))


def make_policy(cfg):
    env = build_eval_env(cfg)
    return build_agent(cfg, env.observation_space, env.action_space, torch.device("cpu")), env


# ---------------------------------------------------------------- nearest neighbour
def test_1nn_returns_the_exact_demonstration_action_for_a_demonstration_frame():
    torch.manual_seed(0)
    demos = expert_demos(10)
    cfg = policy_cfg("imitation/fake-knn-debug", "agent.weighting=hard")
    policy, _ = make_policy(cfg)
    z = embed(policy.encoder, demos, 2)
    actions = np.linspace(-0.9, 0.9, len(demos), dtype=np.float32)[:, None]  # every row its own action
    policy.index(z, actions)
    got = policy.act_batch(demos.stacks(2)).numpy()
    # identical stacks (a resting point) embed identically: the lowest index among them wins
    first = np.array([np.flatnonzero((z == z[i]).all(axis=1))[0] for i in range(len(z))])
    np.testing.assert_array_equal(got, actions[first])
    assert (first == np.arange(len(z))).sum() > 40  # many rows are unique: the check is not vacuous


def test_ties_go_to_the_lower_index_in_hard_and_soft_alike():
    keys = torch.tensor([[1.0, 0.0], [0.0, 1.0], [1.0, 0.0], [-1.0, 0.0]])
    actions = torch.tensor([[0.1], [0.2], [0.3], [0.4]])
    query = torch.zeros(1, 2)  # equidistant from keys 0, 1, 2 (and 3)
    assert knn.knn_actions(query, keys, actions, weighting="hard").item() == pytest.approx(0.1)
    values, index = knn.nearest(knn.pairwise_distances(query, keys, "l2"), k=2)
    assert index.tolist() == [[0, 1]] and values.tolist() == [[1.0, 1.0]]
    assert knn.nearest(knn.pairwise_distances(query, keys, "l2"), k=1)[1].tolist() == [[0]]
    assert knn.knn_actions(query, keys, actions, weighting="soft", k=1).item() == pytest.approx(0.1)


def test_softmin_weights_sum_to_one_and_approach_1nn_as_the_temperature_falls():
    gen = torch.Generator().manual_seed(0)
    keys, query = torch.randn(200, 8, generator=gen), torch.randn(16, 8, generator=gen)
    actions = torch.rand(200, 3, generator=gen) * 2 - 1
    d = knn.pairwise_distances(query, keys, "l2")
    values, _ = knn.nearest(d, k=5)
    for temperature in (10.0, 1.0, 0.1):
        w = knn.softmin_weights(values, temperature)
        torch.testing.assert_close(w.sum(dim=1), torch.ones(16))
        assert (w[:, :-1] >= w[:, 1:]).all()  # nearer neighbours weigh more
    hard = knn.knn_actions(query, keys, actions, weighting="hard")
    cold = knn.knn_actions(query, keys, actions, weighting="soft", k=5, temperature=1e-4)
    warm = knn.knn_actions(query, keys, actions, weighting="soft", k=5, temperature=1e4)
    torch.testing.assert_close(cold, hard)
    torch.testing.assert_close(warm, actions[knn.nearest(d, 5)[1]].mean(dim=1), atol=1e-3, rtol=0)
    assert (warm - hard).abs().max() > 0.1  # a warm softmin is no 1-NN
    # k = 0: weights over the whole dataset sum to 1 too
    assert knn.softmin_weights(knn.nearest(d, 0)[0], 1.0).sum(dim=1).allclose(torch.ones(16))


def test_l1_and_l2_differ_where_they_should():
    keys = torch.tensor([[1.0, 1.0], [1.8, 0.0]])  # L1: 2.0 vs 1.8; L2: 1.414 vs 1.8
    actions = torch.tensor([[-1.0], [1.0]])
    query = torch.zeros(1, 2)
    torch.testing.assert_close(knn.pairwise_distances(query, keys, "l1"), torch.tensor([[2.0, 1.8]]))
    torch.testing.assert_close(knn.pairwise_distances(query, keys, "l2"), torch.tensor([[2.0**0.5, 1.8]]))
    assert knn.knn_actions(query, keys, actions, "l1", "hard").item() == 1.0
    assert knn.knn_actions(query, keys, actions, "l2", "hard").item() == -1.0
    # along one axis the two metrics agree
    axis = torch.tensor([[0.0, 3.0]])
    assert knn.pairwise_distances(query, axis, "l1").item() == knn.pairwise_distances(query, axis, "l2").item()


def test_knn_search_is_exact_for_a_large_index_with_duplicates():
    # the matmul expansion |a|^2 + |b|^2 - 2ab alone leaves a demonstration's distance to itself
    # non-zero (far from the origin, larger than its distance to a near neighbour)
    gen = torch.Generator().manual_seed(0)
    keys = torch.randn(2000, 64, generator=gen) * 0.01 + 1000
    keys[1500:1600] = keys[100]  # a resting point: many identical embeddings
    actions = torch.arange(2000, dtype=torch.float32)[:, None]
    d = knn.pairwise_distances(keys[:40], keys, "l2")
    assert (d.diagonal() == 0).all()
    query = keys[torch.arange(0, 2000, 7)]
    for k in (1, 5):
        values, index = knn.search(query, keys, "l2", k)
        brute_values, brute_index = knn.nearest(knn.pairwise_distances(query, keys, "l2"), k)
        assert torch.equal(index, brute_index)
        torch.testing.assert_close(values, brute_values)
    hard = knn.knn_actions(keys, keys, actions, "l2", "hard")[:, 0]
    expected = torch.arange(2000.0)
    expected[1500:1600] = 100.0  # the lowest index among identical embeddings
    assert torch.equal(hard, expected)


# ---------------------------------------------------------------- BC and ABC
def test_augmentation_bounds_translate_at_most_20_percent_crop_at_least_76_of_84():
    with pytest.raises(ConfigError, match="translate_frac=0.3 must be in"):
        config.load("imitation/fake-abc-debug", ["agent.translate_frac=0.3"])
    shape = (9, 84, 84)
    with pytest.raises(ConfigError, match="crop_pixels=9 crops 84x84 images below 76"):
        bc.build_augmentation(bc.BCConfig(augment="crop", crop_pixels=9), shape)
    crop = bc.build_augmentation(bc.BCConfig(augment="crop"), shape)
    assert crop.keywords == {"min_size": 76}
    # translate: a single bright pixel moves at most 16 of 84 pixels (20 %), and does move that far
    x = torch.zeros(400, 1, 84, 84, dtype=torch.uint8)
    x[:, 0, 42, 42] = 255
    out = bc.build_augmentation(bc.BCConfig(augment="translate"), shape)(x, generator=torch.Generator().manual_seed(0))
    rows, cols = (out[:, 0] == 255).flatten(1).float().argmax(1).div(84, rounding_mode="floor"), \
        (out[:, 0] == 255).flatten(1).float().argmax(1) % 84
    moved = torch.maximum((rows - 42).abs(), (cols - 42).abs())
    assert moved.max() == 16 and (out[:, 0] == 255).flatten(1).sum(1).eq(1).all()


def batch_of(demos: Demos, rows: np.ndarray, frame_stack: int = 2) -> Batch:
    obs = torch.as_tensor(demos.stacks(frame_stack, rows))
    action = torch.as_tensor(demos.actions[rows])
    reward = torch.zeros(len(rows), 1)
    return Batch(obs, action, reward, reward, obs)


def test_bc_on_a_frozen_encoder_leaves_it_alone_and_abc_trains_it():
    demos = expert_demos(4)
    rows = np.arange(64)
    # a BatchNorm encoder: a frozen one must not even move its running statistics
    resnet = ["encoder.name=resnet", "encoder.width=4", "encoder.feature_dim=16", "agent.hidden=[32]"]
    frozen, _ = make_policy(policy_cfg("imitation/fake-bc-debug", *resnet, "encoder.freeze=true"))
    before = {k: v.clone() for k, v in frozen.encoder.state_dict().items()}
    actor_before = [p.clone() for p in frozen.actor.parameters()]
    for step in range(3):
        frozen.update(batch_of(demos, rows), step)
    for key, value in frozen.encoder.state_dict().items():
        torch.testing.assert_close(value, before[key], rtol=0, atol=0, msg=key)
    assert all(p.grad is None for p in frozen.encoder.parameters())
    assert any(not torch.equal(a, p) for a, p in zip(actor_before, frozen.actor.parameters()))

    abc, _ = make_policy(policy_cfg("imitation/fake-abc-debug", "encoder.freeze=false"))
    before = [p.clone() for p in abc.encoder.parameters()]
    abc.update(batch_of(demos, rows), 0)
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in abc.encoder.parameters() if p.ndim > 1)
    assert any(not torch.equal(b, p) for b, p in zip(before, abc.encoder.parameters()))


def test_bc_beats_a_random_policy_on_scripted_expert_demos():
    torch.manual_seed(0)
    torch.set_num_threads(1)
    demos = expert_demos(20)
    cfg = policy_cfg("imitation/fake-abc-debug", "agent.augment=none", "env.episode_steps=50")
    policy, env = make_policy(cfg)
    rng = np.random.default_rng(0)
    for step in range(300):
        metrics = policy.update(batch_of(demos, rng.integers(0, len(demos), 64)), step)
    assert metrics["bc/loss"] < 0.05

    class Random:
        rng = np.random.default_rng(0)

        def act(self, obs, step, eval_mode):
            return self.rng.uniform(-1, 1, 1).astype(np.float32)

    learned = evaluate(policy, env, 10, 0, 0)["return_mean"]
    random = evaluate(Random(), env, 10, 0, 0)["return_mean"]  # the scripted expert scores ~48
    assert learned > random + 5, (learned, random)


# ---------------------------------------------------------------- embedding cache
def test_embeddings_are_cached_by_dataset_and_encoder_weights(tmp_path):
    demos = expert_demos(3)
    policy, _ = make_policy(policy_cfg())
    z, path = cached_embeddings(policy.encoder, demos, 2, tmp_path)
    assert path.is_file() and z.shape == (len(demos), policy.encoder.repr_dim)
    again, same = cached_embeddings(policy.encoder, demos, 2, tmp_path)
    assert same == path and np.array_equal(again, z)
    with torch.no_grad():
        next(policy.encoder.parameters()).add_(1.0)
    moved, other = cached_embeddings(policy.encoder, demos, 2, tmp_path)
    assert other != path and not np.array_equal(moved, z)
    _, subset = cached_embeddings(policy.encoder, demos.select(demos.episode < 2), 2, tmp_path)
    assert subset not in (path, other)
    # BatchNorm's 0-d num_batches_tracked is hashed too (a ResNet encoder)
    norm = torch.nn.BatchNorm2d(3)
    first = weights_hash(norm)
    norm.num_batches_tracked += 1
    assert weights_hash(norm) != first


# ---------------------------------------------------------------- the loop, the CLI, resume
def run_dirs(root: Path) -> list[Path]:
    return sorted(p.parent for p in root.rglob("config.yaml"))


def read_rows(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return list(csv.DictReader(f))


def test_cli_bc_and_knn_on_the_fake_env_end_to_end(tmp_path, dataset):
    common = [f"imitate.dataset={dataset}", f"imitate.cache_dir={tmp_path / 'cache'}", *FAST]
    assert main(["train", "imitation/fake-bc-debug", f"runs_dir={tmp_path / 'bc'}", *common]) == 0
    (run,) = run_dirs(tmp_path / "bc")
    evals = read_rows(run / "eval.csv")
    assert [int(r["frame"]) for r in evals] == [0, 100, 200] and [int(r["step"]) for r in evals] == [0, 100, 200]
    train = read_rows(run / "train.csv")
    assert [int(r["frame"]) for r in train] == [50, 100, 150, 200] and float(train[-1]["bc/loss"]) < 1.0
    assert (run / "best.pt").is_file() and checkpoint.latest(run).name == "step_0000000200.pt"
    assert json.loads((run / "dataset.json").read_text())["episodes"] == 20

    assert main(["train", "imitation/fake-knn-debug", f"runs_dir={tmp_path / 'knn'}", *common]) == 0
    (run,) = run_dirs(tmp_path / "knn")
    assert [int(r["frame"]) for r in read_rows(run / "eval.csv")] == [0]
    assert main(["eval", str(run), "episodes=1"]) == 0  # the index travels in the checkpoint
    assert json.loads((run / "eval_1ep.json").read_text())["episodes"] == 1


def test_a_dataset_of_another_task_or_image_size_is_refused_in_one_line(tmp_path, dataset, capsys):
    common = [f"imitate.dataset={dataset}", f"runs_dir={tmp_path}", *FAST]
    assert main(["train", "imitation/fake-bc-debug", "env.size=24", *common]) == 2
    assert "frames are (3, 16, 16), the env's are (3, 24, 24); set env.size" in capsys.readouterr().err
    assert main(["train", "imitation/fake-bc-debug", "env.action_dim=2", *common]) == 2
    assert "actions are (1,), the env's (2,)" in capsys.readouterr().err
    assert main(["train", "imitation/fake-bc-debug", f"runs_dir={tmp_path}", *FAST]) == 2
    assert "imitate.dataset is empty" in capsys.readouterr().err
    assert main(["train", "imitation/fake-bc-debug", "agent.name=sac", *common]) == 2
    assert "agent.name=sac runs in paradigm=off_policy" in (err := capsys.readouterr().err)
    assert "choose agent.name=bc or knn" in err
    demos = expert_demos(2)
    demos.meta["task"] = "walker_walk"
    cfg = config.load("imitation/fake-bc-debug")
    with pytest.raises(ConfigError, match="is of task walker_walk, the env is fake"):
        imitate.check_fits(demos, cfg.with_section("env", FakeTask()), (6, 16, 16), (1,), 2)
    demos.meta.update(task="fake", action_repeat=2)
    with pytest.raises(ConfigError, match="recorded at action repeat 2, the env acts every 8 frames"):
        imitate.check_fits(demos, cfg.with_section("env", FakeTask()), (6, 16, 16), (1,), 2, action_repeat=8)
    imitate.check_fits(demos, cfg.with_section("env", FakeTask()), (6, 16, 16), (1,), 2, action_repeat=2)


def test_a_resumed_bc_run_continues_exactly(tmp_path, dataset):
    common = [f"imitate.dataset={dataset}", f"imitate.cache_dir={tmp_path / 'cache'}", "eval_episodes=1", *FAST]
    # ABC with translate: the resumed run must restore the batch rows and torch's augmentation RNG
    assert main(["train", "imitation/fake-abc-debug", "frames=60", "checkpoint_every_frames=30",
                 "log_every_frames=10", "eval_every_frames=30", f"runs_dir={tmp_path / 'whole'}", *common]) == 0
    assert main(["train", "imitation/fake-abc-debug", "frames=30", "checkpoint_every_frames=30",
                 "log_every_frames=10", "eval_every_frames=30", f"runs_dir={tmp_path / 'split'}", *common]) == 0
    (split,) = run_dirs(tmp_path / "split")
    assert main(["train", "--resume", str(split), "frames=60"]) == 0
    (whole,) = run_dirs(tmp_path / "whole")
    a = checkpoint.load(whole)["agent"]
    b = checkpoint.load(split)["agent"]
    for part in ("encoder", "actor"):
        for key in a[part]:
            torch.testing.assert_close(a[part][key], b[part][key], rtol=0, atol=0, msg=f"{part}.{key}")
    losses = [[r["bc/loss"] for r in read_rows(run / "train.csv")] for run in (whole, split)]
    assert losses[0] == losses[1] and len(losses[0]) == 6


def test_an_rl_runs_encoder_is_the_frozen_encoder_of_bc_and_knn(tmp_path, dataset, capsys):
    # the debug preset's SAC encoder is the fake imitation presets' (conv, depth 2, 8 channels, 16 features)
    assert main(["train", "debug", "frames=300", "seed_frames=100", "eval_episodes=0", "checkpoint_every_frames=0",
                 "env.episode_steps=20", f"runs_dir={tmp_path / 'rl'}", *FAST]) == 0
    (rl_run,) = run_dirs(tmp_path / "rl")
    rl_state = checkpoint.load(rl_run)["agent"]
    # the encoder and its EMA target differ, so the test tells which one was taken
    assert any(not torch.equal(v, rl_state["encoder_target"][k]) for k, v in rl_state["encoder"].items())
    common = [f"imitate.dataset={dataset}", f"imitate.cache_dir={tmp_path / 'cache'}", f"encoder.checkpoint={rl_run}",
              "encoder.freeze=true", "eval_episodes=1", *FAST]
    for preset in ("knn", "bc"):  # BC: 20 steps on the frozen RL features leave them as they were
        assert main(["train", f"imitation/fake-{preset}-debug", "frames=20", f"runs_dir={tmp_path / preset}",
                     *common]) == 0
        (run,) = run_dirs(tmp_path / preset)
        encoder = checkpoint.load(run)["agent"]["encoder"]
        for key, value in rl_state["encoder"].items():
            torch.testing.assert_close(encoder[key], value, rtol=0, atol=0, msg=key)
        assert read_header(run / "source_encoder")["source"] == str(checkpoint.latest(rl_run))
    assert main(["eval", str(run), "episodes=1"]) == 0  # the run's config names the exported encoder file
    capsys.readouterr()
    bad = ["train", "imitation/fake-bc-debug", f"runs_dir={tmp_path / 'bad'}", *common, "encoder.channels=4"]
    assert main(bad) == 2
    assert "was trained with other encoder options (channels: run 8 vs config 4)" in capsys.readouterr().err


def test_the_knn_benchmark_reports_latency_and_throughput_for_each_variant():
    from visrep.bench import knn as bench_knn

    result = bench_knn.run(batch_size=8, repeats=1, rows=300, dim=16)
    for name in ("l2_hard", "l2_soft", "l1_hard", "l1_soft"):
        assert result[f"{name}_ms_per_action"] > 0 and result[f"{name}_batched_actions_per_s"] > 0
        assert result[f"{name}_ms_per_action_1thread"] > 0
    assert result["rows"] == 300 and result["l1_batch_size"] == 8
    json.dumps(result)  # `visrep bench knn --json` prints it


def test_abc_in_bf16_channels_last_tracks_fp32_on_the_same_weights_and_batch():
    """BC honours the run's precision like the RL agents: the same step in bf16 + channels_last gives
    the fp32 loss within bf16's rounding, and the encoder moves in both."""
    import copy

    from gymnasium import spaces

    from visrep.encoders.conv import ConvConfig, make_conv
    from visrep.imitation.bc import BCConfig, BCPolicy
    from visrep.types import Batch

    torch.manual_seed(0)
    obs_shape = (6, 32, 32)
    space = spaces.Box(-1.0, 1.0, (2,), np.float32)
    encoder = make_conv(ConvConfig(depth=2, channels=8, feature_dim=16), obs_shape)
    cfg = BCConfig(hidden=(32, 32), augment="none")
    fp32 = BCPolicy(cfg, encoder, obs_shape, space, torch.device("cpu"))
    bf16 = BCPolicy(cfg, copy.deepcopy(encoder), obs_shape, space, torch.device("cpu"), "bf16", True)
    bf16.actor.load_state_dict(fp32.actor.state_dict())
    g = torch.Generator().manual_seed(1)
    obs = torch.randint(0, 256, (16, *obs_shape), generator=g, dtype=torch.uint8)
    batch = Batch(obs, torch.rand(16, 2, generator=g) * 2 - 1, torch.zeros(16, 1), torch.ones(16, 1), obs)
    before = [p.detach().clone() for p in bf16.encoder.parameters()]
    loss32, loss16 = fp32.update(batch, 0)["bc/loss"], bf16.update(batch, 0)["bc/loss"]
    assert abs(loss16 - loss32) <= 0.02 * loss32 + 1e-3, (loss16, loss32)
    assert any(not torch.equal(a, b) for a, b in zip(before, bf16.encoder.parameters()))
    assert bf16.encoder.trunk.convs[0].weight.is_contiguous(memory_format=torch.channels_last)
    assert np.allclose(bf16.act(obs[0].numpy(), 0, True), fp32.act(obs[0].numpy(), 0, True), atol=0.05)
