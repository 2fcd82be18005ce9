"""Demos: stacks assembled at load time never cross an episode; malformed fields are refused."""

import numpy as np
import pytest

from visrep.data.demos import Demos, DemosError


def demos(lengths=(3, 2)) -> Demos:
    n = sum(lengths)
    frames = np.arange(n, dtype=np.uint8)[:, None, None, None] * np.ones((1, 3, 2, 2), np.uint8)
    episode = np.repeat(np.arange(len(lengths)), lengths)
    return Demos(frames, np.zeros((n, 4), np.float32), np.zeros((n, 1), np.float32),
                 np.arange(n, dtype=np.float32), episode, {"task": "toy"})


def test_stacks_repeat_the_first_frame_of_each_episode_and_never_cross():
    d = demos()
    assert d.stack_indices(3).tolist() == [[0, 0, 0], [0, 0, 1], [0, 1, 2], [3, 3, 3], [3, 3, 4]]
    stacks = d.stacks(3)
    assert stacks.shape == (5, 9, 2, 2) and stacks.dtype == np.uint8
    assert stacks[4, :, 0, 0].tolist() == [3, 3, 3, 3, 3, 3, 4, 4, 4]  # oldest frame first, 3 channels each
    assert d.stacks(2, rows=np.array([2]))[0, :, 0, 0].tolist() == [1, 1, 1, 2, 2, 2]


def test_returns_and_episode_split():
    d = demos()
    assert d.episode_returns().tolist() == [0 + 1 + 2, 3 + 4]
    train, held = d.split_episodes(1)
    assert len(train) == 3 and len(held) == 2 and held.stacks(2)[0, :, 0, 0].tolist() == [3] * 6


@pytest.mark.parametrize("field,value,match", [
    ("frames", np.zeros((5, 3, 2, 2), np.float32), "frames must be uint8"),
    ("actions", np.zeros((4, 1), np.float32), "actions has shape"),
    ("episode", np.array([0, 1, 0, 1, 1]), "non-decreasing"),
    ("rewards", np.array([0, 1, np.nan, 1, 1], np.float32), "rewards holds NaN"),
])
def test_malformed_fields_are_refused_in_one_line(field, value, match):
    d = demos()
    fields = {k: getattr(d, k) for k in ("frames", "states", "actions", "rewards", "episode")}
    fields[field] = value
    with pytest.raises(DemosError, match=match):
        Demos(**fields)


def test_demos_become_a_frame_dataset_whose_stacks_match():
    d = demos()
    dataset = d.to_frame_dataset(frame_stack=2)
    assert dataset.episode_starts.tolist() == [0, 3] and dataset.frame_skip == 1
    anchors = dataset.anchors(2, 1, 1)
    assert np.array_equal(dataset.stacks(anchors, 2, 1), d.stacks(2, rows=anchors))
