"""Frame-efficient replay buffer: frames stored once, stacks and n-step returns built when sampled.

Layout, stack padding and n-step semantics: docs/methods/replay.md. The n-step return is Sutton &
Barto (2018, Eq. 7.1); time limits are not terminals, so truncation bootstraps (Pardo et al. 2018).
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from visrep.errors import check_env_step, check_sizes
from visrep.types import Batch


@dataclass(frozen=True)
class ReplayConfig:
    """The ``replay`` config section of the off-policy paradigm."""

    capacity: int = 100_000  # transitions
    n_step: int = 1
    gamma: float = 0.99

    def __post_init__(self) -> None:
        check_sizes(self, "replay", ("capacity", "n_step"))


# Rejection rounds before drawing the still-unready leftovers straight from the ready set.
_MAX_REJECTION_ROUNDS = 8
_ARRAYS = ("frames", "ep_start", "action", "reward", "terminated", "ended", "ready")
_COUNTERS = ("num_frames", "count", "episode_start", "running")


def naive_bytes_per_transition(
    frame_shape: tuple[int, ...],
    frame_stack: int,
    action_shape: tuple[int, ...],
    frame_dtype=np.uint8,
) -> int:
    """Bytes per transition when stacked obs and next_obs are stored, plus action, reward and done.

    frame_shape: one frame, e.g. (3, 84, 84). Returns 2*stack frames + 4*prod(action_shape) + 4 + 1.
    """
    frame = int(np.prod(frame_shape)) * np.dtype(frame_dtype).itemsize
    return 2 * frame_stack * frame + 4 * int(np.prod(action_shape)) + 4 + 1


class ReplayBuffer:
    """Ring of `capacity` single frames plus per-frame metadata; see docs/methods/replay.md.

    Absolute frame index a (0, 1, 2, ... over the buffer's life) lives in slot a % capacity. Per
    slot: `frames` the frame; `ep_start` the absolute index of its episode's first frame; `action`,
    `reward`, `terminated`, `ended` the env step that *arrived* at this frame (unused for a first
    frame); `ready` whether the transition whose obs ends at this frame may be sampled. `ready` is
    kept exact on every write, so `len()` is O(1) and sampling only has to reject unready slots.
    """

    def __init__(
        self,
        capacity: int,
        frame_shape: tuple[int, ...],
        frame_stack: int,
        action_shape: tuple[int, ...],
        n_step: int = 1,
        gamma: float = 0.99,
        frame_dtype=np.uint8,
        action_dtype=np.float32,
        seed: int = 0,
        source: str = "the env",
        one_step_view: bool = True,
    ) -> None:
        if frame_stack < 1 or n_step < 1:
            raise ValueError(f"frame_stack and n_step must be >= 1, got {frame_stack} and {n_step}")
        # a ready transition needs its S stack frames and n later frames alive at once
        if capacity < frame_stack + n_step:
            raise ValueError(
                f"capacity={capacity} must be >= frame_stack + n_step = {frame_stack + n_step}"
            )
        self.capacity = int(capacity)
        self.frame_shape = tuple(int(d) for d in frame_shape)
        self.frame_stack = int(frame_stack)
        self.action_shape = tuple(int(d) for d in action_shape)
        self.n_step = int(n_step)
        self.gamma = float(gamma)
        self.frame_dtype = np.dtype(frame_dtype)
        self.source = source  # named by the non-finite guard in add()
        # n > 1: batches also carry the one-step view (Batch.transition) that dynamics heads read
        self.one_step_view = bool(one_step_view) and self.n_step > 1
        self.action_dtype = np.dtype(action_dtype)
        self._frames = np.zeros((capacity, *self.frame_shape), self.frame_dtype)
        self._ep_start = np.zeros(capacity, np.int64)
        self._action = np.zeros((capacity, *self.action_shape), self.action_dtype)
        self._reward = np.zeros(capacity, np.float32)
        self._terminated = np.zeros(capacity, bool)
        self._ended = np.zeros(capacity, bool)
        self._ready = np.zeros(capacity, bool)
        self._num_frames = 0  # absolute index of the next frame to write
        self._count = 0  # number of ready transitions
        self._episode_start = 0  # absolute index of the current episode's first frame
        self._running = False  # add_first called and the episode has not ended
        self._rng = np.random.default_rng(seed)

    # ---------------------------------------------------------------- size
    def __len__(self) -> int:
        return self._count

    @property
    def nbytes(self) -> int:
        """Bytes allocated by all storage arrays."""
        return sum(getattr(self, "_" + name).nbytes for name in _ARRAYS)

    @property
    def bytes_per_transition(self) -> float:
        """nbytes / capacity: one frame plus a few dozen bytes of metadata."""
        return self.nbytes / self.capacity

    # ---------------------------------------------------------------- writing
    def add_first(self, frame: np.ndarray) -> None:
        """Start an episode with its reset frame (latest frame of the reset obs), frame_shape."""
        frame = self._check_frame(frame)
        if self._running:
            # the caller cut the episode, not the MDP: treat it like a time limit and bootstrap
            self._cut_running_episode()
        self._episode_start = self._num_frames
        self._write_frame(frame)
        self._running = True

    def add(
        self, action, reward: float, next_frame: np.ndarray, terminated: bool, truncated: bool
    ) -> None:
        """Record one env step: `action` at the latest frame led to `next_frame` and `reward`."""
        if not self._running:
            raise RuntimeError("add() needs a running episode: call add_first(reset_frame) first")
        frame = self._check_frame(next_frame)
        check_env_step(float(reward), frame, self.source)
        action = np.asarray(action, dtype=self.action_dtype)
        if action.shape != self.action_shape:
            raise ValueError(f"action has shape {action.shape}, expected {self.action_shape}")
        new = self._num_frames
        slot = self._write_frame(frame)
        ended = bool(terminated) or bool(truncated)
        self._action[slot] = action
        self._reward[slot] = reward
        self._terminated[slot] = bool(terminated)
        self._ended[slot] = ended
        start, n = self._episode_start, self.n_step
        if ended:  # every pending transition of the episode now has its m <= n steps
            self._mark_ready(max(start, new - n), new - 1)
            self._running = False
        elif new - n >= start:  # the transition n steps back now has all n steps
            self._mark_ready(new - n, new - n)

    def _check_frame(self, frame: np.ndarray) -> np.ndarray:
        frame = np.asarray(frame)
        if frame.shape != self.frame_shape:
            raise ValueError(f"frame has shape {frame.shape}, expected {self.frame_shape}")
        if not np.can_cast(frame.dtype, self.frame_dtype, "same_kind"):
            raise ValueError(f"frame has dtype {frame.dtype}, expected {self.frame_dtype}")
        return frame

    def _write_frame(self, frame: np.ndarray) -> int:
        """Write the next absolute frame of the current episode, forgetting the one overwritten."""
        new = self._num_frames
        if new >= self.capacity:
            self._forget(new - self.capacity)
        slot = new % self.capacity
        self._frames[slot] = frame
        self._ep_start[slot] = self._episode_start
        self._terminated[slot] = self._ended[slot] = False
        self._num_frames = new + 1
        return slot

    def _forget(self, old: int) -> None:
        """Un-ready every transition whose stack reads absolute frame `old`, soon overwritten.

        Those are the transitions f in [old, old + S - 1] of old's own episode: their stacks start
        at max(ep_start, f - S + 1) <= old. Later transitions, or other episodes', never read it.
        """
        f = np.arange(old, min(old + self.frame_stack, self._num_frames))
        slots = f % self.capacity
        slots = slots[self._ep_start[slots] == self._ep_start[old % self.capacity]]
        self._count -= int(self._ready[slots].sum())
        self._ready[slots] = False

    def _mark_ready(self, lo: int, hi: int) -> None:
        """Make transitions with obs at absolute frames lo..hi (inclusive) sampleable."""
        slots = np.arange(lo, hi + 1) % self.capacity
        self._count += int((~self._ready[slots]).sum())
        self._ready[slots] = True

    def _cut_running_episode(self) -> None:
        last = self._num_frames - 1
        if last > self._episode_start:
            self._ended[last % self.capacity] = True
            self._mark_ready(max(self._episode_start, last - self.n_step + 1), last - 1)
        self._running = False

    # ---------------------------------------------------------------- sampling
    def sample(self, batch_size: int) -> Batch:
        """A uniform batch of n-step transitions as CPU tensors (with n > 1, ``one_step`` holds the
        one-step view of the same transitions, ``Batch.transition()``).

        obs, next_obs: frame_dtype (B, C*S, H, W) for (C, H, W) frames, (B, D*S) for (D,) frames,
        oldest frame first. action: (B, *action_shape). reward, discount: float32 (B, 1).
        """
        return self.sample_at(self._sample_indices(batch_size))

    def epoch_indices(self, rng: np.random.Generator) -> np.ndarray:
        """Every ready transition exactly once, in an order shuffled by ``rng`` (ergodic sampling).

        AIC's greedy representation stage iterates the whole buffer per epoch (docs/methods/alternating.md).
        Returns int64 (len(self),) absolute indices for ``sample_at``; valid until the next write.
        """
        used = min(self._num_frames, self.capacity)
        slots = np.flatnonzero(self._ready[:used])
        newest = self._num_frames - 1
        return rng.permutation(newest - (newest - slots) % self.capacity)

    def sample_at(self, idx: np.ndarray) -> Batch:
        """The transitions at absolute indices ``idx`` (B,) (from ``epoch_indices``), as ``sample`` builds them."""
        idx = self._check_indices(idx)
        slots = idx % self.capacity
        ep_start = self._ep_start[slots]
        reward, discount, steps = self._n_step(idx)
        ends = [idx, idx + steps]
        if self.one_step_view:  # the one-step view of the same indices: o_{t+1} beside o_{t+n}
            reward1, discount1, steps1 = self._n_step(idx, 1)
            ends.append(idx + steps1)
        # one gather for obs and next_obs (and o_{t+1}): a single allocation, split into contiguous parts
        parts = np.split(self._stack(np.concatenate(ends), np.concatenate([ep_start] * len(ends))), len(ends))
        obs, action = torch.from_numpy(parts[0]), torch.from_numpy(self._action[(idx + 1) % self.capacity])
        one_step = None
        if self.one_step_view:
            one_step = Batch(obs=obs, action=action, reward=torch.from_numpy(reward1[:, None]),
                             discount=torch.from_numpy(discount1[:, None]), next_obs=torch.from_numpy(parts[2]))
        return Batch(
            obs=obs,
            action=action,
            reward=torch.from_numpy(reward[:, None]),
            discount=torch.from_numpy(discount[:, None]),
            next_obs=torch.from_numpy(parts[1]),
            one_step=one_step,
        )

    def mc_returns(self, idx: np.ndarray) -> np.ndarray:
        """The discounted Monte-Carlo return sum_{k>=0} gamma^k r_{t+k} of each transition's episode from
        its position t to the episode's end, at absolute indices ``idx`` (B,) (from ``epoch_indices``).

        NaN for a transition of the episode still running (its end is not yet seen). The sum stops at
        the episode's end either way: after a termination it is the exact return, after a time limit
        (every DMC episode) it omits gamma^(T-t) V(s_T), so compare it with Q far from the end.
        Returns float64 (B,). Diagnostics only (issue 12): walks each episode, not for every update.
        """
        idx = self._check_indices(idx)
        total = np.zeros(len(idx), np.float64)
        weight = np.ones(len(idx), np.float64)
        alive = np.ones(len(idx), bool)  # the episode has not ended before this frame
        frame = idx + 1  # step t+k arrives at frame t+k+1
        while alive.any():
            unseen = alive & (frame >= self._num_frames)  # reached the newest frame: still running
            total[unseen], alive = np.nan, alive & ~unseen
            slot = frame % self.capacity
            total += np.where(alive, weight * self._reward[slot], 0.0)
            alive &= ~self._ended[slot]
            weight, frame = weight * self.gamma, frame + 1
        return total

    def _check_indices(self, idx: np.ndarray) -> np.ndarray:
        idx = np.asarray(idx, dtype=np.int64)
        slots = idx % self.capacity
        if idx.size == 0 or not self._ready[slots].all() or (idx < self._num_frames - self.capacity).any():
            raise ValueError("sample_at needs indices of ready transitions still in the buffer (epoch_indices)")
        return idx

    def _sample_indices(self, batch_size: int) -> np.ndarray:
        """(B,) absolute indices drawn uniformly from the ready transitions (rejection sampling)."""
        if self._count == 0:
            raise ValueError("cannot sample: the buffer holds no complete transition (len == 0)")
        used = min(self._num_frames, self.capacity)
        slots = self._rng.integers(0, used, size=batch_size)
        for _ in range(_MAX_REJECTION_ROUNDS):
            bad = np.flatnonzero(~self._ready[slots])
            if bad.size == 0:
                break
            slots[bad] = self._rng.integers(0, used, size=bad.size)
        else:  # a mostly unready ring (very early on): draw the leftovers from the ready set
            bad = np.flatnonzero(~self._ready[slots])
            slots[bad] = self._rng.choice(np.flatnonzero(self._ready[:used]), size=bad.size)
        newest = self._num_frames - 1
        return newest - (newest - slots) % self.capacity

    def _stack(self, idx: np.ndarray, ep_start: np.ndarray) -> np.ndarray:
        """Stacks ending at absolute frames idx (B,), padded with the episode's first frame.

        Same padding as gymnasium FrameStackObservation(padding_type="reset").
        Returns (B, S * frame_shape[0], *frame_shape[1:]).
        """
        offsets = np.arange(1 - self.frame_stack, 1)
        frame_idx = np.maximum(idx[:, None] + offsets, ep_start[:, None]) % self.capacity  # (B, S)
        frames = self._frames[frame_idx]  # (B, S, *frame_shape), a fresh contiguous copy
        return frames.reshape(len(idx), -1, *self.frame_shape[1:])

    def _n_step(self, idx: np.ndarray, n: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """n-step reward, discount and step count m for transitions at absolute frames idx (B,)
        (n: the buffer's ``n_step`` unless given; 1 builds the one-step view).

        reward = sum_{k<m} gamma^k r_{t+k}, m = min(n, steps to the episode's end); discount =
        gamma^m, or 0 if the episode terminated within the m steps.
        Returns float32 (B,), float32 (B,), int64 (B,).
        """
        reward = np.zeros(len(idx), np.float64)
        steps = np.zeros(len(idx), np.int64)
        alive = np.ones(len(idx), bool)  # the episode has not ended before step k
        terminal = np.zeros(len(idx), bool)
        for k in range(self.n_step if n is None else n):  # a loop over n, not over the batch
            slot = (idx + k + 1) % self.capacity  # step t+k arrives at frame t+k+1
            reward += np.where(alive, self.gamma**k * self._reward[slot], 0.0)
            steps += alive
            terminal |= alive & self._terminated[slot]
            alive &= ~self._ended[slot]
        discount = np.where(terminal, 0.0, self.gamma**steps)
        return reward.astype(np.float32), discount.astype(np.float32), steps

    # ---------------------------------------------------------------- persistence
    def _config(self) -> dict[str, np.ndarray]:
        return {
            "capacity": np.array(self.capacity),
            "frame_shape": np.array(self.frame_shape, np.int64),
            "frame_stack": np.array(self.frame_stack),
            "action_shape": np.array(self.action_shape, np.int64),
            "n_step": np.array(self.n_step),
            "gamma": np.array(self.gamma),
            "frame_dtype": np.array(self.frame_dtype.str),
            "action_dtype": np.array(self.action_dtype.str),
        }

    def save(self, path: str | os.PathLike) -> None:
        """Write arrays, counters, config and RNG state, uncompressed .npz, at exactly `path`."""
        used = self.slots_used  # slots never written are zeros in a fresh buffer: not stored
        state = {**self._config(), **{name: getattr(self, "_" + name)[:used] for name in _ARRAYS}}
        state.update({name: np.array(getattr(self, "_" + name)) for name in _COUNTERS})
        state["rng_state"] = np.array(json.dumps(self._rng.bit_generator.state))
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        try:
            with open(tmp, "wb") as f:  # a file object keeps numpy from appending ".npz"
                np.savez(f, **state)
                f.flush()
                os.fsync(f.fileno())
        except BaseException:
            tmp.unlink(missing_ok=True)  # a full disk leaves no half file behind
            raise
        os.replace(tmp, path)  # atomic: a crash mid-save never leaves a half-written buffer

    @property
    def slots_used(self) -> int:
        """Slots written so far (all of them once the ring has wrapped)."""
        return min(self._num_frames, self.capacity)

    @property
    def saved_nbytes(self) -> int:
        """About the size of the file ``save`` writes now: the written slots' bytes (a disk check's need)."""
        return int(self.bytes_per_transition * self.slots_used) + 65536  # + the archive's headers, RNG state

    def load(self, path: str | os.PathLike) -> None:
        """Restore a buffer that `save` wrote with the same configuration; ValueError if not."""
        state = _read_npz(path)
        self._validate(state, path)
        for name in _ARRAYS:  # a file holds the written slots only; the rest of the ring is zeros
            full = np.zeros_like(getattr(self, "_" + name))
            full[: len(state[name])] = state[name]
            setattr(self, "_" + name, full)
        self._num_frames = int(state["num_frames"])
        self._count = int(state["count"])
        self._episode_start = int(state["episode_start"])
        self._running = bool(state["running"])
        self._rng.bit_generator.state = json.loads(str(state["rng_state"]))

    def _validate(self, state: dict[str, np.ndarray], path) -> None:
        """Check a loaded state against this buffer before anything is overwritten."""
        config = self._config()
        required = (*config, *_ARRAYS, *_COUNTERS, "rng_state")
        missing = [key for key in required if key not in state]
        if missing:
            raise ValueError(f"replay file {path} lacks {missing}: not a visrep replay buffer")
        for key, expected in config.items():
            if state[key].shape != expected.shape or not np.array_equal(state[key], expected):
                raise ValueError(
                    f"replay file {path} has {key}={state[key].tolist()}, "
                    f"this buffer {expected.tolist()}"
                )
        used = min(int(state["num_frames"]), self.capacity) if state["num_frames"].shape == () else -1
        for name in _ARRAYS:
            got, want = state[name], getattr(self, "_" + name)
            if got.shape[1:] != want.shape[1:] or got.dtype != want.dtype or len(got) not in (used, self.capacity):
                raise ValueError(
                    f"replay file {path}: {name} is {got.dtype}{list(got.shape)}, "
                    f"expected {want.dtype}{[used, *want.shape[1:]]}"
                )
        if int(state["count"]) != int(state["ready"].sum()):
            raise ValueError(f"replay file {path}: count={int(state['count'])} contradicts ready")
        try:
            np.random.default_rng().bit_generator.state = json.loads(str(state["rng_state"]))
        except (ValueError, TypeError, KeyError) as e:
            raise ValueError(f"replay file {path}: unreadable rng_state ({e})") from e


def _read_npz(path) -> dict[str, np.ndarray]:
    """All arrays of an .npz file, read without pickle; ValueError naming the path if it is not."""
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
        raise ValueError(f"replay file {path} is not a readable .npz archive ({e})") from e
    if not isinstance(data, np.lib.npyio.NpzFile):
        raise ValueError(f"replay file {path} holds a single array, not a replay .npz archive")
    try:
        with data:
            return {key: data[key] for key in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
        raise ValueError(f"replay file {path} is a damaged .npz archive ({e})") from e
