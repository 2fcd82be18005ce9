"""Expert-dataset storage: bytes per frame on disk against raw uint8, and load speed, as JSON.

``python benchmarks/bench_dataset.py [DATASET ...] [--json]``: each DATASET is a folder written by
``visrep expert`` (or its run dir). Without one, a dataset of 50 episodes x 125 steps of 84x84 noise
frames (as cartpole_swingup at action repeat 8) is written to a temporary folder and measured.
"raw" is the frames alone (3 * H * W bytes); "raw_step" adds the float32 state, action and reward.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np


def measure(path: Path) -> dict[str, Any]:
    """Sizes from the files on disk and one timed ``load_demos`` (hash check included)."""
    from visrep.data.minari_io import folder_bytes, load_demos, read_card

    card = read_card(Path(path))
    start = time.perf_counter()
    demos = load_demos(Path(path))
    seconds = time.perf_counter() - start
    on_disk = folder_bytes(find_data(Path(path), card))
    frame = int(np.prod(card["frame_shape"]))
    step = frame + 4 * (card["state_dim"] + card["action_dim"] + 1)
    return {"dataset": str(path), "task": card["task"], "episodes": card["episodes"], "frames": len(demos),
            "bytes_on_disk": on_disk, "bytes_per_frame": on_disk / len(demos), "raw_uint8_bytes_per_frame": frame,
            "bytes_per_frame_vs_raw": on_disk / len(demos) / frame, "raw_step_bytes": step,
            "bytes_per_frame_vs_raw_step": on_disk / len(demos) / step, "load_s": seconds,
            "load_frames_per_s": len(demos) / seconds}


def find_data(path: Path, card: dict[str, Any]) -> Path:
    from visrep.data.minari_io import find_card

    return find_card(path).parent / card["dataset_id"]


def synthetic(folder: Path, episodes: int = 50, steps: int = 125, seed: int = 0) -> Path:
    from visrep.data.minari_io import EpisodeRecord, save_demos

    rng = np.random.default_rng(seed)
    records = [EpisodeRecord(rng.integers(0, 256, (steps + 1, 3, 84, 84), dtype=np.uint8),
                             rng.normal(size=(steps + 1, 5)).astype(np.float32),
                             rng.uniform(-1, 1, (steps, 1)).astype(np.float32),
                             rng.uniform(0, 1, steps).astype(np.float32), np.zeros(steps, bool),
                             np.r_[np.zeros(steps - 1, bool), True], i) for i in range(episodes)]
    save_demos(folder, records, "synthetic_noise", {})
    return folder


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("datasets", nargs="*", type=Path)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        paths = args.datasets or [synthetic(Path(tmp) / "demos")]
        results = [measure(p) for p in paths]
    if args.json:
        print(json.dumps(results))
    else:
        for result in results:
            print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
