"""Frame datasets: exact round trip, validation errors, stack assembly, collection from an env."""

from __future__ import annotations

import numpy as np
import pytest

from visrep import config
from visrep.data.datasets import DatasetError, DatasetWriter, FrameDataset
from visrep.train.collect import collect, record_episode


def _dataset(lengths=(7, 5), shape=(1, 4, 4)) -> FrameDataset:
    rng = np.random.default_rng(0)
    writer = DatasetWriter({"frame_skip": 2, "frame_stack": 2, "env": "test"})
    for n in lengths:
        writer.add_episode(
            rng.integers(0, 255, (n, *shape), dtype=np.uint8),
            rng.standard_normal((n, 3)).astype(np.float32),
            rng.random(n).astype(np.float32),
        )
    return writer.dataset()


def test_round_trip_is_exact(tmp_path):
    ds = _dataset()
    loaded = FrameDataset.load(ds.save(tmp_path / "d.npz"))
    for key in ("frames", "actions", "rewards", "episode_starts"):
        np.testing.assert_array_equal(getattr(loaded, key), getattr(ds, key))
        assert getattr(loaded, key).dtype == getattr(ds, key).dtype
    assert loaded.meta["frame_skip"] == 2 and loaded.meta["episodes"] == 2
    assert loaded.episode_starts.tolist() == [0, 7]


def _write(path, **arrays):
    ds = _dataset()
    base = {
        "frames": ds.frames,
        "actions": ds.actions,
        "rewards": ds.rewards,
        "episode_starts": ds.episode_starts,
        "meta": np.array('{"frame_skip": 2}'),
    }
    base.update(arrays)
    np.savez(path, **{k: v for k, v in base.items() if v is not None})
    return path


@pytest.mark.parametrize(
    "change, message",
    [
        ({"frames": np.zeros((12, 1, 4, 4), np.float32)}, "frames must be uint8"),
        ({"rewards": np.full(12, np.nan, np.float32)}, "rewards contain NaN"),
        ({"actions": np.zeros((11, 3), np.float32)}, "actions must be"),
        ({"episode_starts": np.array([1, 7])}, "episode_starts must be int64"),
        ({"episode_starts": np.array([0, 20])}, "stay below N=12"),
        ({"meta": np.array('{"frame_skip": 0}')}, "frame_skip must be an int"),
        ({"rewards": None}, "lacks arrays"),
    ],
)
def test_malformed_dataset_gives_one_line_error(tmp_path, change, message):
    path = _write(tmp_path / "bad.npz", **change)
    with pytest.raises(DatasetError, match=message) as err:
        FrameDataset.load(path)
    assert "\n" not in str(err.value) and str(path) in str(err.value)


def test_not_a_dataset_file(tmp_path):
    (tmp_path / "x.npz").write_text("hello")
    with pytest.raises(DatasetError, match="not a readable npz"):
        FrameDataset.load(tmp_path / "x.npz")
    with pytest.raises(DatasetError, match="not found"):
        FrameDataset.load(tmp_path / "missing.npz")


def test_stacks_never_cross_episodes_and_match_hand_assembly():
    ds = _dataset()
    anchors = ds.anchors(stack=2, spacing=2, offset=2)
    # episode 0 (0..6): t - 2 >= 0 and t + 2 <= 6 -> 2..4; episode 1 (7..11): 9
    assert anchors.tolist() == [2, 3, 4, 9]
    batch = ds.batch(np.array([3, 9]), stack=2, spacing=2, offset=2)
    np.testing.assert_array_equal(
        batch.obs[0].numpy(), np.concatenate([ds.frames[1], ds.frames[3]])
    )
    np.testing.assert_array_equal(
        batch.next_obs[1].numpy(), np.concatenate([ds.frames[9], ds.frames[11]])
    )
    assert batch.reward[0, 0].item() == pytest.approx(float(ds.rewards[3] + ds.rewards[4]))
    np.testing.assert_array_equal(batch.action[1].numpy(), ds.actions[9])


class _CountingEnv:
    """Frames show the frame index; records the actions it receives."""

    def reset(self, seed=None):
        self.t = 0
        return np.full((1, 2, 2), 0, np.uint8), {}

    def step(self, action):
        self.t += 1
        return np.full((1, 2, 2), self.t, np.uint8), 1.0, False, self.t >= 9, {}


def test_record_episode_acts_every_frame_skip_on_agent_step_stacks():
    seen = []

    def act(obs):
        seen.append(obs[:, 0, 0].tolist())
        return np.array([len(seen)], np.float32)

    frames, actions, rewards = record_episode(
        _CountingEnv(), act, skip=3, stack=2, max_frames=100, seed=0
    )
    assert frames[:, 0, 0, 0].tolist() == list(range(10))
    assert seen == [[0, 0], [0, 3], [3, 6]]  # stacks of agent-step frames, reset frame repeated
    assert actions[:, 0].tolist() == [1, 1, 1, 2, 2, 2, 3, 3, 3, 0]  # held for the frame skip
    assert rewards.tolist() == [1.0] * 9 + [0.0]


def test_collect_from_fake_env_records_frame_rate_and_meta():
    cfg = config.from_dict(
        {
            "env": {
                "name": "fake",
                "size": 16,
                "frame_stack": 2,
                "action_repeat": 2,
                "episode_steps": 12,
            },
            "collect": {"episodes": 2, "max_episode_frames": 50},
        }
    )
    ds = collect(cfg)
    assert ds.frame_skip == 2 and ds.meta["frame_stack"] == 2
    assert len(ds) == 26 and ds.episode_starts.tolist() == [
        0,
        13,
    ]  # 12 steps + the reset frame each
    assert ds.frames.dtype == np.uint8 and ds.frames.shape[2:] == (16, 16)
