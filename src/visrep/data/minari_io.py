"""Expert datasets on disk as Minari datasets, with a card (docs/methods/imitation_data.md).

One folder per dataset (``<run_dir>/demos`` by default)::

    demos/card.json                          task, env configs, expert, returns, sizes, content hash
    demos/<task>/expert-v0/data/             the Minari dataset (HDF5, metadata.json)

Each Minari episode holds T steps: observations ``{pixels: uint8 (T+1, 3, H, W), state: float32
(T+1, D)}`` (channels first, as visrep envs emit pixels; the last one is the observation after the
final action), actions ``float32 (T, A)``, rewards, terminations, truncations. Pixels are stored raw
(``jpeg_encoding=False``: Minari's default JPEG is lossy) and one frame per step: stacks are built at
load time by ``Demos.stacks``. ``minari`` is imported only here, when a dataset is written or read.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from visrep.data.demos import Demos, DemosError

MINARI_HINT = "expert datasets need: pip install 'visrep[imitation]'"
CARD = "card.json"
DATASET_VERSION = "expert-v0"
CARD_FIELDS = ("task", "dataset_id", "episodes", "frames", "frame_shape", "state_dim", "action_dim", "hash")


@dataclass
class EpisodeRecord:
    """One recorded episode of T steps.

    frames: uint8 (T+1, 3, H, W), the render of each state (the last after the final action).
    states: float32 (T+1, D), the proprioceptive state the expert acted on.
    actions: float32 (T, A); rewards: float32 (T,); terminations, truncations: bool (T,).
    seed: the reset seed of the episode.
    """

    frames: np.ndarray
    states: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminations: np.ndarray
    truncations: np.ndarray
    seed: int


def import_minari() -> Any:
    try:
        import minari
    except ImportError as err:
        raise ImportError(f"{MINARI_HINT} ({err})") from err
    return minari


@contextlib.contextmanager
def minari_root(folder: Path) -> Iterator[None]:
    """Point Minari's local root (``MINARI_DATASETS_PATH``) at ``folder`` for the block, then restore it."""
    previous = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(folder)
    try:
        yield
    finally:
        if previous is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = previous


def to_demos(episodes: Sequence[EpisodeRecord], meta: dict[str, Any] | None = None) -> Demos:
    """Concatenate episodes into ``Demos``: T rows per episode (the final observation is dropped)."""
    if not episodes:
        raise DemosError("demos: no episodes recorded (episodes must be >= 1)")
    steps = [len(e.actions) for e in episodes]
    return Demos(
        frames=np.concatenate([e.frames[:t] for e, t in zip(episodes, steps)]),
        states=np.concatenate([e.states[:t] for e, t in zip(episodes, steps)]).astype(np.float32),
        actions=np.concatenate([e.actions for e in episodes]).astype(np.float32),
        rewards=np.concatenate([e.rewards for e in episodes]).astype(np.float32),
        episode=np.repeat(np.arange(len(episodes), dtype=np.int64), steps),
        meta=dict(meta or {}),
    )


def content_hash(demos: Demos) -> str:
    """sha256 over the arrays' bytes, dtypes and shapes (what the nearest-neighbour cache keys on)."""
    digest = hashlib.sha256()
    for name in ("frames", "states", "actions", "rewards", "episode"):
        value = np.ascontiguousarray(getattr(demos, name))
        digest.update(f"{name}:{value.dtype.str}:{value.shape};".encode())
        digest.update(value.tobytes())
    return digest.hexdigest()


def folder_bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in Path(folder).rglob("*") if p.is_file())


def save_demos(folder: Path, episodes: Sequence[EpisodeRecord], task: str, card: dict[str, Any]) -> dict[str, Any]:
    """Write ``episodes`` as a Minari dataset in ``folder`` with ``card.json``; returns the card.

    ``card`` holds what the caller knows (env configs, expert run, checkpoint); sizes, returns and the
    content hash are added here. ``folder`` must not hold a dataset yet.
    """
    minari = import_minari()
    from gymnasium import spaces
    from minari.data_collector import EpisodeBuffer

    folder = Path(folder).absolute()  # Minari joins a relative root with its own paths: give it an absolute one
    if (folder / CARD).exists():
        raise DemosError(f"{folder} already holds an expert dataset; choose another out= or remove it")
    demos = to_demos(episodes)
    frame_shape, state_dim = demos.frames.shape[1:], demos.states.shape[1]
    observation_space = spaces.Dict({
        "pixels": spaces.Box(0, 255, frame_shape, np.uint8),
        "state": spaces.Box(-np.inf, np.inf, (state_dim,), np.float32),
    })
    action_space = spaces.Box(-1.0, 1.0, (demos.actions.shape[1],), np.float32)
    buffers = [EpisodeBuffer(id=i, seed=int(e.seed),
                             observations={"pixels": e.frames, "state": e.states.astype(np.float32)},
                             actions=e.actions.astype(np.float32), rewards=list(map(float, e.rewards)),
                             terminations=list(map(bool, e.terminations)),
                             truncations=list(map(bool, e.truncations)), infos={})
               for i, e in enumerate(episodes)]
    dataset_id = f"{task}/{DATASET_VERSION}"
    folder.mkdir(parents=True, exist_ok=True)
    with minari_root(folder), warnings.catch_warnings():
        # Minari warns about metadata a local dataset does not need (author e-mail, eval env, env spec)
        warnings.simplefilter("ignore", UserWarning)
        minari.create_dataset_from_buffers(
            dataset_id, buffers, observation_space=observation_space, action_space=action_space,
            algorithm_name="visrep SAC expert (state)", author="visrep",
            description=f"visrep expert demonstrations on {task}",
            jpeg_encoding=False)  # exact pixels: Minari's default JPEG is lossy
    returns = demos.episode_returns()
    data_bytes = folder_bytes(folder / dataset_id)
    raw_bytes = demos.frames[0].nbytes
    card = {
        **card,
        "task": task,
        "dataset_id": dataset_id,
        "format": "minari",
        "pixels_layout": "CHW",
        "episodes": len(episodes),
        "frames": len(demos),
        "frame_shape": list(frame_shape),
        "state_dim": int(state_dim),
        "action_dim": int(demos.actions.shape[1]),
        "expert_return_mean": float(returns.mean()),
        "expert_return_std": float(returns.std()),
        "expert_returns": [float(r) for r in returns],
        "episode_seeds": [int(e.seed) for e in episodes],
        "bytes_on_disk": data_bytes,
        "bytes_per_frame": data_bytes / len(demos),
        "raw_uint8_bytes_per_frame": raw_bytes,
        "bytes_per_frame_vs_raw": data_bytes / len(demos) / raw_bytes,
        "hash": content_hash(demos),
    }
    (folder / CARD).write_text(json.dumps(card, indent=2) + "\n")
    return card


def find_card(path: Path) -> Path:
    """The ``card.json`` of a dataset folder or of a run dir holding ``demos/``."""
    path = Path(path)
    for candidate in (path / CARD, path / "demos" / CARD, path):
        if candidate.name == CARD and candidate.is_file():
            return candidate
    raise DemosError(f"no expert dataset at {path} (no {CARD}); record one with `visrep expert`")


def read_card(path: Path) -> dict[str, Any]:
    card_path = find_card(path)
    try:
        card = json.loads(card_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise DemosError(f"{card_path} is not valid JSON ({err}); re-record the dataset with `visrep expert`") from None
    if not isinstance(card, dict):
        raise DemosError(f"{card_path} must hold a JSON object; re-record the dataset with `visrep expert`")
    missing = [k for k in CARD_FIELDS if k not in card]
    if missing:
        raise DemosError(f"{card_path} lacks {', '.join(missing)}; re-record the dataset with `visrep expert`")
    return card


def load_demos(path: Path, expect_task: str | None = None, expect_shape: Sequence[int] | None = None) -> Demos:
    """Read a dataset written by ``save_demos`` (its folder, or a run dir holding ``demos/``).

    Args:
        path: the dataset folder (holding ``card.json``) or the expert's run dir.
        expect_task: refuse a dataset recorded on another task.
        expect_shape: refuse frames of another ``(C, H, W)``.

    Returns:
        ``Demos`` with T rows per episode and ``meta`` = the card (``meta["hash"]``: the content hash).

    Raises:
        DemosError: one line naming the cause and the fix, for a missing, malformed, truncated or
            altered dataset, another task or mismatched shapes.
    """
    card_path = find_card(path)
    card = read_card(card_path)
    if expect_task is not None and card["task"] != expect_task:
        raise DemosError(f"{card_path.parent} was recorded on task '{card['task']}', not '{expect_task}'; "
                         f"record one for '{expect_task}' with `visrep expert`")
    if expect_shape is not None and tuple(card["frame_shape"]) != tuple(expect_shape):
        raise DemosError(f"{card_path.parent} holds frames of shape {tuple(card['frame_shape'])}, expected "
                         f"{tuple(expect_shape)}; record at that size (size=...) or match the env to the dataset")
    episodes = read_episodes(card_path.parent / card["dataset_id"] / "data")
    demos = to_demos(episodes, meta=card)
    check_against_card(demos, card, card_path)
    return demos


def read_episodes(data_path: Path) -> list[EpisodeRecord]:
    """Every episode of the Minari dataset at ``data_path``; unreadable data is a ``DemosError``."""
    import_minari()
    from minari import MinariDataset

    if not (data_path / "metadata.json").is_file():
        raise DemosError(f"{data_path} holds no Minari dataset (metadata.json missing); re-record it with "
                         "`visrep expert`")
    try:
        dataset = MinariDataset(data_path)
        episodes = [episode_record(e) for e in dataset.iterate_episodes()]
    except (OSError, KeyError, ValueError, TypeError, AssertionError) as err:
        first = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise DemosError(f"{data_path} is unreadable or truncated ({first}); re-record it with "
                         "`visrep expert`") from None
    return episodes


def episode_record(episode: Any) -> EpisodeRecord:
    observations = episode.observations
    if not isinstance(observations, dict) or set(observations) != {"pixels", "state"}:
        keys = sorted(observations) if isinstance(observations, dict) else type(observations).__name__
        raise DemosError(f"dataset observations must be {{pixels, state}}, got {keys}; re-record it with "
                         "`visrep expert`")
    frames = np.asarray(observations["pixels"])
    if frames.dtype != np.uint8 or frames.ndim != 4:
        raise DemosError(f"dataset pixels must be uint8 (T+1, C, H, W), got {frames.dtype} {frames.shape}; "
                         "re-record it with `visrep expert`")
    actions = np.asarray(episode.actions, np.float32)
    return EpisodeRecord(frames, np.asarray(observations["state"], np.float32),
                         actions.reshape(len(actions), -1), np.asarray(episode.rewards, np.float32),
                         np.asarray(episode.terminations, bool), np.asarray(episode.truncations, bool),
                         seed=-1)  # Minari keeps no reset seed per episode: the card's episode_seeds do


def check_against_card(demos: Demos, card: dict[str, Any], card_path: Path) -> None:
    """The data must be what the card describes: counts, shapes and content hash."""
    facts = {"episodes": demos.num_episodes, "frames": len(demos), "frame_shape": list(demos.frames.shape[1:]),
             "state_dim": demos.states.shape[1], "action_dim": demos.actions.shape[1]}
    for key, value in facts.items():
        if card[key] != value:
            raise DemosError(f"{card_path.parent}: the data has {key}={value} but the card says {card[key]}; "
                             "the dataset is altered or mismatched, re-record it with `visrep expert`")
    if content_hash(demos) != card["hash"]:
        raise DemosError(f"{card_path.parent}: content hash differs from the card's; the data was altered, "
                         "re-record it with `visrep expert`")
