"""Parameter trajectories (AIC study Fig. 10): recording cadence, resume, the weight-space numbers, the figure.

Tiny runs on the fake pixel env of the ``debug`` preset (a 2-layer conv, 8 channels: last conv 8x8x3x3).
"""

from __future__ import annotations

import json
import shutil
import struct
from pathlib import Path

import numpy as np
import pytest
import yaml

from visrep import checkpoint, config, rundir
from visrep.analysis import trajectory
from visrep.cli import main
from visrep.errors import ConfigError
from visrep.oscillation import last_conv_weight
from visrep.train import alternating, off_policy, on_policy

FAST = ["progress=false", "tensorboard=false"]


def tiny_run(root: Path, *overrides: str) -> tuple[config.Config, Path]:
    cfg = config.load("debug", [f"runs_dir={root}", *FAST, *overrides])
    return cfg, rundir.create_run_dir(cfg)


def frames(run_dir: Path) -> list[int]:
    return [f for f, _ in trajectory.snapshots(run_dir)]


# ---------------------------------------------------------------- recording
def test_snapshots_at_frame_zero_and_every_n_frames_hold_the_last_conv_weight(tmp_path):
    cfg, run_dir = tiny_run(tmp_path, "frames=750", "trajectory_every_frames=300")
    trainer = off_policy.OffPolicyTrainer(cfg, run_dir)
    trainer.run()
    assert frames(run_dir) == [0, 300, 600]
    weight = last_conv_weight(trainer.agent.encoder)
    meta = json.loads((run_dir / "trajectory" / "meta.json").read_text())
    assert meta["shape"] == [8, 8, 3, 3] and dict(trainer.agent.encoder.named_parameters())[meta["layer"]] is weight
    first, last = (np.load(p, allow_pickle=False) for p in (trajectory.snapshot_path(run_dir, f) for f in (0, 600)))
    assert first.dtype == np.float32 and first.shape == (8 * 8 * 3 * 3,)
    assert not np.array_equal(first, last)  # the encoder trained between them
    assert not list((run_dir / "trajectory").glob("*.tmp"))  # written whole, renamed into place
    # the checkpoint at 500 (debug: every 500 frames) holds the encoder between snapshots 300 and 600
    ckpt = checkpoint.load(checkpoint.list_checkpoints(run_dir)[0])
    assert ckpt["counters"]["frame"] == 500 and ckpt["counters"]["next_trajectory"] == 600


@pytest.mark.parametrize("preset,overrides", [
    ("vizdoom/fake-dqn", ["frames=300", "seed_frames=100"]),
    ("debug", ["paradigm=on_policy", "agent.name=ppo", "agent.hidden_dim=16", "agent.batch_size=50",
               "agent.epochs=1", "agent.rollout_steps=50", "frames=200"]),
], ids=["dqn", "ppo-pixels"])
def test_dqn_and_pixel_ppo_record_their_conv_encoder(tmp_path, preset, overrides):
    cfg = config.load(preset, [f"runs_dir={tmp_path}", *FAST, *overrides, "eval_episodes=1",
                               "trajectory_every_frames=100"])
    run_dir = rundir.create_run_dir(cfg)
    trainer = (off_policy.OffPolicyTrainer if cfg.paradigm == "off_policy" else on_policy.OnPolicyTrainer)(
        cfg, run_dir)
    trainer.run()
    assert frames(run_dir) == list(range(0, cfg.frames + 1, 100))
    last = np.load(trajectory.snapshot_path(run_dir, cfg.frames))
    assert np.array_equal(last, last_conv_weight(trainer.agent.encoder).detach().reshape(-1).numpy())
    assert not np.array_equal(np.load(trajectory.snapshot_path(run_dir, 0)), last)


def test_off_is_the_default_and_negative_is_one_line(tmp_path):
    cfg, run_dir = tiny_run(tmp_path, "frames=300")
    off_policy.run(cfg, run_dir)
    assert not (run_dir / "trajectory").exists()
    with pytest.raises(ConfigError, match="trajectory_every_frames=-5 must be >= 0"):
        config.load("debug", ["trajectory_every_frames=-5"])


def test_an_encoder_without_a_conv_layer_warns_once_and_records_nothing(tmp_path, capsys):
    cfg = config.load("debug", [
        "paradigm=on_policy", "env.from_pixels=false", "env.frame_stack=1", "env.episode_steps=30",
        "encoder.name=identity", "agent.name=ppo", "agent.hidden_dim=16", "agent.batch_size=50", "agent.epochs=1",
        "agent.rollout_steps=50", "frames=100", "eval_episodes=1", "eval_every_frames=50",
        "trajectory_every_frames=20", f"runs_dir={tmp_path}", *FAST])
    run_dir = rundir.create_run_dir(cfg)
    on_policy.run(cfg, run_dir)
    lines = [line for line in capsys.readouterr().err.splitlines() if "trajectory" in line]
    assert len(lines) == 1 and "no conv layer" in lines[0], lines
    assert not (run_dir / "trajectory").exists()


def test_aic_records_its_online_encoder_in_the_alternating_loop(tmp_path):
    pytest.importorskip("visrep.agents.aic")
    cfg, run_dir = tiny_run(tmp_path, "paradigm=alternating", "agent.name=aic", "agent.batch_size=16",
                            "agent.hidden_dim=32", "agent.dynamics_hidden_dim=32", "encoder.name=conv4",
                            "encoder.feature_dim=16", "env.episode_steps=20", "frames=120", "seed_frames=60",
                            "alternate.collect_frames=60", "alternate.policy_updates=3", "alternate.max_epochs=2",
                            "eval_every_frames=120", "eval_episodes=1", "checkpoint_every_frames=0",
                            "trajectory_every_frames=60")
    trainer = alternating.AlternatingTrainer(cfg, run_dir)
    trainer.run()
    # greedy: the encoder moves only in representation stages, between collections (frames 60, 120)
    assert frames(run_dir) == [0, 60, 120]
    online = last_conv_weight(trainer.agent.encoder).detach().reshape(-1).numpy()
    assert np.array_equal(np.load(trajectory.snapshot_path(run_dir, 120)), online)
    before = np.load(trajectory.snapshot_path(run_dir, 60))
    assert not np.array_equal(before, online)  # the second representation stage trained f^o


def test_resume_removes_snapshots_after_the_resumed_frame_and_continues_the_cadence(tmp_path):
    cfg, run_dir = tiny_run(tmp_path, "frames=750", "trajectory_every_frames=250")
    off_policy.run(cfg, run_dir)
    assert frames(run_dir) == [0, 250, 500, 750]
    checkpoint.latest(run_dir).unlink()  # the crash: the checkpoint at 750 is lost, 500 remains
    resumed = off_policy.OffPolicyTrainer(cfg.replace(frames=1000), run_dir)
    resumed.session.start(resumed.agent, resume=True)
    assert resumed.counters["frame"] == 500 and frames(run_dir) == [0, 250, 500]
    resumed.session.close()
    off_policy.run(cfg.replace(frames=1000), run_dir, resume=True)
    assert frames(run_dir) == [0, 250, 500, 750, 1000]


# ---------------------------------------------------------------- the weight-space numbers
def test_path_length_and_ratio_by_hand():
    v = np.array([1.0, 2.0, 2.0], np.float32)  # |v| = 3
    line = trajectory.path_stats(np.stack([k * v for k in range(4)]))
    assert line["path_length"] == pytest.approx(9.0) and line["displacement"] == pytest.approx(9.0)
    assert line["ratio"] == pytest.approx(1.0)
    back_and_forth = trajectory.path_stats(np.stack([0 * v, v, 0 * v, v]))  # out, back, out: 3 |v| for |v|
    assert back_and_forth["path_length"] == pytest.approx(9.0) and back_and_forth["ratio"] == pytest.approx(3.0)
    corner = trajectory.path_stats(np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]]))  # 3 + 4 along, 5 across
    assert corner["path_length"] == pytest.approx(7.0) and corner["ratio"] == pytest.approx(1.4)
    assert trajectory.path_stats(np.stack([0 * v, v, 0 * v]))["ratio"] is None  # back where it started
    assert trajectory.path_stats(v[None])["ratio"] is None  # one snapshot: no path


# ---------------------------------------------------------------- the figure
def png_width(path: Path) -> int:
    return struct.unpack(">I", path.read_bytes()[16:20])[0]  # IHDR width


def test_report_trajectory_embeds_runs_jointly_per_weight_shape(tmp_path, capsys):
    cfg8, eight = tiny_run(tmp_path / "a", "frames=500", "trajectory_every_frames=100", "run_name=conv8")
    off_policy.run(cfg8, eight)
    cfg4, four = tiny_run(tmp_path / "b", "frames=500", "trajectory_every_frames=100", "run_name=conv4ch",
                          "encoder.channels=4")
    off_policy.run(cfg4, four)
    # a second method with the 8-channel shape: the same snapshots, moved (it shares the first panel)
    other = tmp_path / "c" / "other" / "seed1" / "x"
    shutil.copytree(eight, other)
    meta = yaml.safe_load((other / "config.yaml").read_text())
    (other / "config.yaml").write_text(yaml.safe_dump({**meta, "run_name": "other"}))
    for _, path in trajectory.snapshots(other):
        np.save(path, np.load(path) + 0.5, allow_pickle=False)
    out = tmp_path / "report"
    assert main(["report", str(tmp_path / "a"), str(tmp_path / "b"), str(tmp_path / "c"), "--trajectory",
                 "--out", str(out)]) == 0
    summary = json.loads((out / "trajectory.json").read_text())
    assert [(g["shape"], len(g["runs"]), g["points"]) for g in summary["groups"]] == [
        ([8, 8, 3, 3], 2, 12), ([4, 4, 3, 3], 1, 6)]
    by_label = {r["label"]: r for r in summary["runs"]}
    assert set(by_label) == {"conv8", "conv4ch", "other"} and by_label["conv4ch"]["snapshots"] == 6
    weights = np.stack([np.load(p) for _, p in trajectory.snapshots(four)])
    assert by_label["conv4ch"]["path_length"] == pytest.approx(trajectory.path_stats(weights)["path_length"])
    assert by_label["other"]["path_length"] == pytest.approx(by_label["conv8"]["path_length"], rel=1e-4)
    assert png_width(out / "trajectory.png") == round(4.6 * 2 * 120)  # two panels


def test_joint_embedding_is_one_tsne_over_every_run_of_a_group():
    calls = []

    def fake_tsne(points, seed=0):
        calls.append(points.shape)
        return points[:, :2]

    runs = [np.arange(10.0).reshape(5, 2), -np.arange(6.0).reshape(3, 2)]
    xy = trajectory.embed(runs, tsne=fake_tsne)
    assert calls == [(8, 2)]  # one fit over both runs, not one per run
    assert [a.tolist() for a in xy] == [r.tolist() for r in runs]


def test_a_run_without_snapshots_is_one_line_naming_the_key(tmp_path, capsys):
    cfg, run_dir = tiny_run(tmp_path, "frames=300")
    off_policy.run(cfg, run_dir)
    with pytest.raises(ConfigError, match="trajectory_every_frames="):
        trajectory.load(run_dir)
    assert main(["report", str(run_dir), "--trajectory", "--out", str(tmp_path / "out")]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "has no trajectory/ snapshots" in err[0] and "trajectory_every_frames=" in err[0]
