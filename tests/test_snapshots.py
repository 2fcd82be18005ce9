"""``visrep snapshots`` (task-adaptation study Table 3): the tint and strip on arrays, and the
command end to end on a fake-env run dir with a checkpoint."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
import torch

from visrep import checkpoint, config, rundir
from visrep.analysis.snapshots import parse_times, snapshot_strip, tint
from visrep.commands.snapshots import main


def test_tint_is_a_blend_toward_green():
    frame = np.full((2, 3, 3), 100, dtype=np.uint8)
    assert np.array_equal(tint(frame, 0.0), frame)
    full = tint(frame, 1.0, max_alpha=0.5)
    assert full[0, 0].tolist() == [50, 178, 50]  # 0.5 * 100 + 0.5 * (0, 255, 0), rounded
    assert np.array_equal(tint(frame, 7.0, max_alpha=0.5), full)  # clipped at a full tint
    assert np.array_equal(tint(frame, -1.0), frame)
    half = tint(frame, 0.5, max_alpha=0.5)  # green grows, red and blue fade, with the reward
    assert full[0, 0, 1] > half[0, 0, 1] > frame[0, 0, 1]
    assert full[0, 0, 0] < half[0, 0, 0] < frame[0, 0, 0]


def test_strip_lays_frames_side_by_side():
    frames = np.stack([np.full((4, 5, 3), v, dtype=np.uint8) for v in (10, 20, 30)])
    strip = snapshot_strip(frames, np.array([0.0, 1.0, 2.0]), reward_max=2.0, gap=1)
    assert strip.shape == (4, 3 * 5 + 2, 3) and strip.dtype == np.uint8
    assert np.array_equal(strip[:, :5], frames[0])  # zero reward: untinted
    assert (strip[:, 5] == 255).all() and (strip[:, 11] == 255).all()  # white gaps
    assert np.array_equal(strip[:, 12:], tint(frames[2], 1.0))
    assert np.array_equal(strip[:, 6:11], tint(frames[1], 0.5))


def test_parse_times():
    assert parse_times("200, 0,100,100") == [0, 100, 200]
    with pytest.raises(ValueError):
        parse_times("0,a")
    with pytest.raises(ValueError):
        parse_times("-4")


def test_command_end_to_end(tmp_path):
    from visrep.train.builders import build_agent, build_env

    cfg = config.load("debug", [f"runs_dir={tmp_path}"])
    run_dir = rundir.create_run_dir(cfg, ["test"])
    env = build_env(cfg, cfg.seed)
    agent = build_agent(cfg, env.observation_space, env.action_space, torch.device("cpu"))
    checkpoint.save(run_dir, 0, {"agent": agent.state_dict(), "counters": {"frame": 0}})
    out = tmp_path / "strip.png"
    args = argparse.Namespace(
        run_dir=run_dir, times="0,10,20,1000000", out=out, reward_max=0.0, episode=0, device="cpu"
    )
    assert main(args) == 0
    assert out.is_file() and out.stat().st_size > 0
    record = json.loads(out.with_suffix(".json").read_text())
    assert record["times"] == [0, 10, 20]  # the frame past the episode's end is dropped
    assert len(record["rewards"]) == 3
