"""Replay buffer: wrap-around, episodes, n-step, memory, save/load (docs/methods/replay.md).

Frames encode (episode, t) in their pixels, so every sampled stack can be decoded and checked
against a pure-Python reference built from the list of episodes.
"""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
import torch

from visrep.data import ReplayBuffer, naive_bytes_per_transition

FRAME_SHAPE = (2, 2, 2)  # channel 0 = episode id, channel 1 = time step within the episode


def frame(episode: int, t: int) -> np.ndarray:
    out = np.empty(FRAME_SHAPE, np.uint8)
    out[0], out[1] = episode, t
    return out


def fill(buffer: ReplayBuffer, episodes: list[dict]) -> None:
    """Write episodes: dicts with `rewards` (list), `end` in {"terminated", "truncated", None}."""
    for e, episode in enumerate(episodes):
        buffer.add_first(frame(e, 0))
        for t, r in enumerate(episode["rewards"]):
            last = t == len(episode["rewards"]) - 1
            buffer.add(
                np.array([e, t], np.float32), r, frame(e, t + 1),
                terminated=last and episode["end"] == "terminated",
                truncated=last and episode["end"] == "truncated",
            )


def reference(episodes: list[dict], capacity: int, stack: int, n: int, gamma: float) -> dict:
    """(episode, t) -> (obs (e, ts), next_obs (e, ts), reward, discount), sampleable ones only."""
    expected, first, total = {}, [], 0
    for episode in episodes:
        first.append(total)
        total += len(episode["rewards"]) + 1
    oldest = max(0, total - capacity)
    for e, episode in enumerate(episodes):
        rewards, length = episode["rewards"], len(episode["rewards"])
        for t in range(length):
            m = min(n, length - t)
            if m < n and episode["end"] is None:
                continue  # the running episode's last n-1 steps are not complete
            if first[e] + max(0, t - stack + 1) < oldest:
                continue  # the stack would read an overwritten frame
            terminal = episode["end"] == "terminated" and t + m == length
            expected[(e, t)] = (
                (e, tuple(max(0, t - k) for k in range(stack - 1, -1, -1))),
                (e, tuple(max(0, t + m - k) for k in range(stack - 1, -1, -1))),
                sum(gamma**k * rewards[t + k] for k in range(m)),
                0.0 if terminal else gamma**m,
            )
    return expected


def decode(obs: torch.Tensor, stack: int) -> list[tuple[int, tuple[int, ...]]]:
    """(B, 2*stack, 2, 2) uint8 -> per row (episode, time steps of the stack, oldest first)."""
    assert obs.dtype == torch.uint8, obs.dtype
    pixels = obs[:, :, 0, 0].reshape(len(obs), stack, 2).numpy().astype(int)
    assert (pixels[:, :, 0] == pixels[:, :1, 0]).all(), "stack mixes episodes"
    return [(int(row[0, 0]), tuple(int(v) for v in row[:, 1])) for row in pixels]


def check_against_reference(buffer: ReplayBuffer, expected: dict, draws: int = 2000) -> set:
    batch = buffer.sample(draws)
    stack = buffer.frame_stack
    obs, next_obs = decode(batch.obs, stack), decode(batch.next_obs, stack)
    seen = set()
    for i, (o, no) in enumerate(zip(obs, next_obs)):
        key = (o[0], o[1][-1])
        assert key in expected, f"sampled unsampleable transition {key}"
        want_obs, want_next, want_reward, want_discount = expected[key]
        assert o == want_obs and no == want_next, (o, no, want_obs, want_next)
        assert batch.reward[i, 0].item() == pytest.approx(want_reward, rel=1e-5, abs=1e-6)
        assert batch.discount[i, 0].item() == pytest.approx(want_discount, rel=1e-5)
        assert batch.action[i].tolist() == [key[0], key[1]]
        seen.add(key)
    return seen


def random_episodes(rng: np.random.Generator, count: int, running_last: bool = True) -> list[dict]:
    ends = ["terminated", "truncated"]
    return [
        {
            "rewards": rng.normal(size=int(rng.integers(1, 9))).round(3).tolist(),
            "end": None if (running_last and i == count - 1) else ends[int(rng.integers(2))],
        }
        for i in range(count)
    ]


@pytest.mark.parametrize("capacity", [13, 1000])
def test_matches_reference_with_wraparound(capacity):
    episodes = random_episodes(np.random.default_rng(capacity), 30)
    buffer = ReplayBuffer(capacity, FRAME_SHAPE, 3, action_shape=(2,), n_step=3, gamma=0.9)
    fill(buffer, episodes)
    expected = reference(episodes, capacity, stack=3, n=3, gamma=0.9)
    assert len(buffer) == len(expected)
    assert check_against_reference(buffer, expected) == set(expected)  # every valid one gets drawn


def test_wraparound_never_reads_overwritten_frames_stepwise():
    episodes = random_episodes(np.random.default_rng(7), 40, running_last=False)
    for i in range(1, len(episodes) + 1):  # check after every episode as the ring rolls over
        buffer = ReplayBuffer(9, FRAME_SHAPE, frame_stack=4, action_shape=(2,), n_step=2, gamma=0.5)
        fill(buffer, episodes[:i])
        expected = reference(episodes[:i], 9, stack=4, n=2, gamma=0.5)
        assert len(buffer) == len(expected)
        if expected:
            check_against_reference(buffer, expected, draws=200)


def test_stack_padding_and_episode_boundary():
    episodes = [
        {"rewards": [1.0, 2.0], "end": "truncated"},
        {"rewards": [5.0, 6.0, 7.0], "end": None},
    ]
    buffer = ReplayBuffer(100, FRAME_SHAPE, frame_stack=3, action_shape=(2,), n_step=1, gamma=0.9)
    fill(buffer, episodes)
    batch = buffer.sample(500)
    pairs = set(zip(decode(batch.obs, 3), decode(batch.next_obs, 3)))
    assert pairs == {
        ((0, (0, 0, 0)), (0, (0, 0, 1))),  # reset frame repeated, as FrameStackObservation "reset"
        ((0, (0, 0, 1)), (0, (0, 1, 2))),  # last step of episode 0: next_obs stays in episode 0
        ((1, (0, 0, 0)), (1, (0, 0, 1))),
        ((1, (0, 0, 1)), (1, (0, 1, 2))),
        ((1, (0, 1, 2)), (1, (1, 2, 3))),
    }


def test_n_step_by_hand():
    # ep 0: r = 1, 2, 3, 4, terminated at the end; ep 1: r = 10, 20, truncated at the end
    episodes = [{"rewards": [1.0, 2.0, 3.0, 4.0], "end": "terminated"},
                {"rewards": [10.0, 20.0], "end": "truncated"}]
    buffer = ReplayBuffer(50, FRAME_SHAPE, frame_stack=1, action_shape=(2,), n_step=3, gamma=0.9)
    fill(buffer, episodes)
    hand = {  # (episode, t): (reward, discount, next t)
        (0, 0): (1 + 0.9 * 2 + 0.81 * 3, 0.729, 3),
        (0, 1): (2 + 0.9 * 3 + 0.81 * 4, 0.0, 4),  # terminates on the 3rd step: no bootstrap
        (0, 2): (3 + 0.9 * 4, 0.0, 4),
        (0, 3): (4.0, 0.0, 4),
        (1, 0): (10 + 0.9 * 20, 0.81, 2),  # truncation bootstraps with gamma^m, m = 2
        (1, 1): (20.0, 0.9, 2),
    }
    assert len(buffer) == len(hand)
    batch = buffer.sample(400)
    seen = set()
    for i, ((e, (t,)), (e_next, (t_next,))) in enumerate(
        zip(decode(batch.obs, 1), decode(batch.next_obs, 1))
    ):
        reward, discount, want_next = hand[(e, t)]
        assert batch.reward[i, 0].item() == pytest.approx(reward, rel=1e-6)
        assert batch.discount[i, 0].item() == pytest.approx(discount, rel=1e-6)
        assert (e_next, t_next) == (e, want_next)
        seen.add((e, t))
    assert seen == set(hand)
    assert batch.reward.shape == batch.discount.shape == (400, 1)
    assert batch.reward.dtype == batch.discount.dtype == torch.float32


def test_running_episode_sampleability():
    buffer = ReplayBuffer(100, FRAME_SHAPE, frame_stack=2, action_shape=(2,), n_step=3)
    fill(buffer, [{"rewards": [0.0, 0.0], "end": None}])
    with pytest.raises(ValueError, match="no complete transition"):
        buffer.sample(1)
    buffer = ReplayBuffer(100, FRAME_SHAPE, frame_stack=2, action_shape=(2,), n_step=3)
    buffer.add_first(frame(0, 0))
    for t in range(5):
        buffer.add(np.array([0, t]), 0.0, frame(0, t + 1), False, False)
    assert len(buffer) == 3  # t = 0, 1, 2 have 3 steps; t = 3, 4 wait for more
    assert {o[1][-1] for o in decode(buffer.sample(300).obs, 2)} == {0, 1, 2}
    buffer.add(np.array([0, 5]), 0.0, frame(0, 6), False, True)
    assert len(buffer) == 6
    with pytest.raises(RuntimeError, match="add_first"):
        buffer.add(np.array([0, 6]), 0.0, frame(0, 7), False, False)


def test_add_first_mid_episode_cuts_it_like_a_time_limit():
    buffer = ReplayBuffer(100, FRAME_SHAPE, frame_stack=1, action_shape=(2,), n_step=3, gamma=0.5)
    buffer.add_first(frame(0, 0))
    buffer.add(np.array([0, 0]), 1.0, frame(0, 1), False, False)
    buffer.add(np.array([0, 1]), 1.0, frame(0, 2), False, False)
    buffer.add_first(frame(1, 0))
    assert len(buffer) == 2
    batch = buffer.sample(100)
    assert {e for e, _ in decode(batch.next_obs, 1)} == {0}
    assert set(batch.discount[:, 0].tolist()) == {0.25, 0.5}


def test_memory_per_transition():
    buffer = ReplayBuffer(10_000, (3, 84, 84), frame_stack=3, action_shape=(6,))
    one_frame = 3 * 84 * 84
    assert buffer.bytes_per_transition <= 1.2 * one_frame
    assert buffer.nbytes == pytest.approx(buffer.bytes_per_transition * 10_000)
    naive = naive_bytes_per_transition((3, 84, 84), 3, (6,))
    assert naive == 6 * one_frame + 6 * 4 + 4 + 1
    assert buffer.bytes_per_transition < naive / 5


def test_pixel_batch_shapes_and_dtypes():
    buffer = ReplayBuffer(64, (3, 8, 8), frame_stack=3, action_shape=(6,))
    buffer.add_first(np.zeros((3, 8, 8), np.uint8))
    for t in range(10):
        buffer.add(np.ones(6), 1.0, np.full((3, 8, 8), t, np.uint8), False, False)
    batch = buffer.sample(5)
    assert batch.obs.shape == batch.next_obs.shape == (5, 9, 8, 8)
    assert batch.obs.dtype == torch.uint8 and batch.action.dtype == torch.float32
    assert batch.action.shape == (5, 6)
    with pytest.raises(ValueError, match="shape"):
        buffer.add(np.ones(6), 0.0, np.zeros((8, 8, 3), np.uint8), False, False)
    with pytest.raises(ValueError, match="dtype"):
        buffer.add(np.ones(6), 0.0, np.zeros((3, 8, 8), np.float32), False, False)


@pytest.mark.parametrize("stack", [1, 2])
def test_state_vector_buffer(stack):
    buffer = ReplayBuffer(50, (4,), stack, action_shape=(1,), n_step=1, frame_dtype=np.float32)
    buffer.add_first(np.zeros(4, np.float32))
    for t in range(1, 6):
        buffer.add(np.array([0.5]), float(t), np.full(4, t, np.float32), t == 5, False)
    batch = buffer.sample(200)
    assert batch.obs.shape == batch.next_obs.shape == (200, 4 * stack)
    assert batch.obs.dtype == torch.float32
    latest, next_latest = batch.obs[:, -1], batch.next_obs[:, -1]
    assert torch.equal(next_latest, latest + 1)
    assert torch.equal(batch.reward[:, 0], next_latest)  # reward t+1 leads to state t+1
    assert torch.equal(batch.discount[:, 0] == 0, next_latest == 5)
    if stack == 2:
        assert torch.equal(batch.obs[:, 0], (latest - 1).clamp(min=0))


def test_save_load_round_trip(tmp_path):
    episodes = random_episodes(np.random.default_rng(3), 12)
    kwargs = dict(frame_stack=3, action_shape=(2,), n_step=3, gamma=0.9, seed=5)
    original = ReplayBuffer(20, FRAME_SHAPE, **kwargs)
    fill(original, episodes)
    original.sample(7)  # advance the RNG: its state must be restored too
    path = tmp_path / "replay.npz"
    original.save(path)
    restored = ReplayBuffer(20, FRAME_SHAPE, **{**kwargs, "seed": 99})
    restored.load(path)
    assert len(restored) == len(original)
    for step in range(5):
        for buffer in (original, restored):  # continue the running episode identically in both
            buffer.add(np.array([11, 50 + step]), 1.0, frame(11, 50 + step), False, step == 4)
        a, b = original.sample(32), restored.sample(32)
        for name in ("obs", "action", "reward", "discount", "next_obs"):
            assert torch.equal(getattr(a, name), getattr(b, name)), name


def test_load_rejects_malformed_files(tmp_path):
    buffer = ReplayBuffer(20, FRAME_SHAPE, frame_stack=3, action_shape=(2,))
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a zip file at all")
    with pytest.raises(ValueError, match="not a readable .npz"):
        buffer.load(garbage)
    partial = tmp_path / "partial.npz"
    np.savez(partial, frames=np.zeros((20, *FRAME_SHAPE), np.uint8))
    with pytest.raises(ValueError, match="lacks"):
        buffer.load(partial)
    other = tmp_path / "other.npz"
    ReplayBuffer(20, (3, 2, 2), frame_stack=3, action_shape=(2,)).save(other)
    with pytest.raises(ValueError, match=r"frame_shape=\[3, 2, 2\], this buffer \[2, 2, 2\]"):
        buffer.load(other)
    tampered = tmp_path / "tampered.npz"
    buffer.save(tampered)
    with np.load(tampered) as data:
        state = {key: data[key] for key in data.files}
    state["ready"] = state["ready"].astype(np.int64)
    np.savez(tampered, **state)
    with pytest.raises(ValueError, match=r"ready is int64\[0\], expected bool\[0\]"):  # empty: no slot stored
        buffer.load(tampered)
    with pytest.raises(ValueError, match="capacity"):
        ReplayBuffer(3, FRAME_SHAPE, frame_stack=3, action_shape=(2,), n_step=1)


def test_a_saved_buffer_holds_only_its_written_slots_and_loads_back_exactly(tmp_path):
    def filled(steps):
        buffer = ReplayBuffer(50, FRAME_SHAPE, frame_stack=3, action_shape=(2,), seed=3)
        buffer.add_first(np.zeros(FRAME_SHAPE, np.uint8))
        for t in range(steps):
            buffer.add(np.full(2, t, np.float32), float(t), np.full(FRAME_SHAPE, t % 250, np.uint8), False, t % 7 == 6)
            if t % 7 == 6:
                buffer.add_first(np.zeros(FRAME_SHAPE, np.uint8))
        return buffer

    for steps in (10, 120):  # before the ring wraps (a prefix is stored) and after (all of it)
        buffer = filled(steps)
        buffer.save(tmp_path / f"b{steps}.npz")
        with np.load(tmp_path / f"b{steps}.npz") as data:
            assert len(data["frames"]) == min(steps + 1 + steps // 7, 50)
        assert (tmp_path / f"b{steps}.npz").stat().st_size <= buffer.saved_nbytes
        back = ReplayBuffer(50, FRAME_SHAPE, frame_stack=3, action_shape=(2,), seed=99)
        back.load(tmp_path / f"b{steps}.npz")
        for name in ("frames", "ep_start", "action", "reward", "terminated", "ended", "ready"):
            assert np.array_equal(getattr(back, "_" + name), getattr(buffer, "_" + name)), name
        a, b = buffer.sample(16), back.sample(16)  # the sampling stream goes on identically
        assert torch.equal(a.obs, b.obs) and torch.equal(a.reward, b.reward)


def test_tight_ring_samples_only_complete_stacks():
    # capacity = S + n: only the newest complete transition fits (exercises the fallback draw)
    buffer = ReplayBuffer(12, (1,), 10, action_shape=(), n_step=2, frame_dtype=np.float32,
                          action_dtype=np.int64)
    buffer.add_first(np.zeros(1, np.float32))
    for t in range(100):
        buffer.add(t, 0.0, np.full(1, t + 1, np.float32), False, False)
    assert len(buffer) == 1
    batch = buffer.sample(64)
    assert (batch.obs == torch.arange(89.0, 99.0)).all()  # frames 89..98, all still in the ring
    assert (batch.next_obs == torch.arange(91.0, 101.0)).all()
    assert batch.action.dtype == torch.int64 and (batch.action == 98).all()


class _Counting(gymnasium.Env):
    """State = physics steps taken; reward 1, 2, 4, ... per physics step; ends after ``length`` steps."""

    observation_space = gymnasium.spaces.Box(0, 100, (1,), np.float32)
    action_space = gymnasium.spaces.Box(-1, 1, (1,), np.float32)

    def __init__(self, length: int, end: str):
        self.length, self.end, self.t = length, end, 0

    def reset(self, *, seed=None, options=None):
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        last = self.t == self.length
        return (np.full(1, self.t, np.float32), float(2 ** (self.t - 1)), last and self.end == "terminated",
                last and self.end == "truncated", {})


@pytest.mark.parametrize("end", ["terminated", "truncated"])
@pytest.mark.parametrize("n", [1, 2])
def test_an_episode_ending_mid_action_repeat_is_stored_as_stepped(end, n):
    """7 physics steps at repeat 3: agent steps of 3, 3 and 1 frames, written as the loop writes them."""
    from visrep.envs.wrappers import ActionRepeat

    env, gamma = ActionRepeat(_Counting(length=7, end=end), repeat=3), 0.9
    buffer = ReplayBuffer(64, (1,), 1, action_shape=(1,), n_step=n, gamma=gamma, frame_dtype=np.float32)
    for _ in range(2):  # two episodes: n-step sums must not run into the next one
        obs, _ = env.reset()
        buffer.add_first(obs)
        done = False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(np.zeros(1, np.float32))
            buffer.add(np.zeros(1, np.float32), reward, obs, terminated, truncated)
            done = terminated or truncated
    batch = buffer.sample(300)
    seen = {(float(o), float(x), round(float(r), 4), round(float(d), 4)) for o, x, r, d in
            zip(batch.obs[:, 0], batch.next_obs[:, 0], batch.reward[:, 0], batch.discount[:, 0])}
    last_discount = 0.0 if end == "terminated" else gamma
    rewards = {0: 1 + 2 + 4, 3: 8 + 16 + 32, 6: 64}  # per agent step: only the rewards it saw
    if n == 1:
        expected = {(0, 3, rewards[0], gamma), (3, 6, rewards[3], gamma), (6, 7, rewards[6], last_discount)}
    else:
        expected = {(0, 6, rewards[0] + gamma * rewards[3], gamma**2),
                    (3, 7, rewards[3] + gamma * rewards[6], 0.0 if end == "terminated" else gamma**2),
                    (6, 7, rewards[6], last_discount)}
    assert seen == {(float(o), float(x), round(r, 4), round(d, 4)) for o, x, r, d in expected}
