"""The visual-imitation study's analyses (docs/methods/imitation_analysis.md): the linear probe, the
figures of Figs. 9-11 on synthetic arrays, the top-k softmin mass, Table 1 from run dirs, and
``visrep analyze`` end to end on a fake-env imitation run."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from tests.test_imitation import expert_records
from torch import nn

from visrep.analysis import imitation as figures
from visrep.analysis import imitation_table
from visrep.cli import main
from visrep.data.demos import Demos
from visrep.imitation.probe import linear_probe, probe_report, r2_per_dim

FAST = ["progress=false", "tensorboard=false"]
PNG = b"\x89PNG\r\n\x1a\n"


# ---------------------------------------------------------------- linear probe
class RowLookup(nn.Module):
    """A stand-in encoder: each frame's three pixels hold its row index (base 256), the output is that
    row of ``table`` — so the probe sees exactly the features the test chose."""

    def __init__(self, table: np.ndarray):
        super().__init__()
        self.register_buffer("table", torch.as_tensor(table, dtype=torch.float32))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        assert obs.dtype == torch.uint8, obs.dtype
        digits = obs[:, :3, 0, 0].long()
        return self.table[digits[:, 0] * 65536 + digits[:, 1] * 256 + digits[:, 2]]


def probe_demos(episodes: int = 10, steps: int = 30, seed: int = 0) -> Demos:
    rng = np.random.default_rng(seed)
    n = episodes * steps
    index = np.arange(n)
    frames = np.stack([index // 65536, index // 256 % 256, index % 256], 1).astype(np.uint8)[:, :, None, None]
    states = (5.0 * rng.standard_normal((n, 3)) + np.array([10.0, -3.0, 0.0])).astype(np.float32)
    return Demos(frames, states, np.zeros((n, 1), np.float32), np.zeros(n, np.float32),
                 np.repeat(np.arange(episodes), steps))


def test_r2_matches_its_definition_by_hand():
    y = torch.tensor([[1.0, 5.0], [2.0, 5.0], [3.0, 5.0]])
    pred = torch.tensor([[1.0, 4.0], [2.0, 6.0], [4.0, 5.0]])
    r2 = r2_per_dim(y, pred)  # dim 0: SS_res 1, SS_tot 2 about its own mean -> 0.5; dim 1 constant: none
    assert r2[0].item() == pytest.approx(0.5) and torch.isnan(r2[1])


def test_probe_r2_is_near_1_on_linear_features_and_near_0_on_noise_held_out():
    demos = probe_demos()
    rng = np.random.default_rng(1)
    linear = demos.states @ rng.standard_normal((3, 16)) + 0.01 * rng.standard_normal((len(demos), 16))
    good = probe_report(RowLookup(linear), demos, frame_stack=1, holdout=2, alpha=1e-3)
    assert good["holdout_episodes"] == 2 and good["heldout_steps"] == 60 and good["train_steps"] == 240
    assert len(good["r2"]) == 3 and min(good["r2"]) > 0.99
    # 200 noise features for 240 train rows: a fit that also saw the held-out rows would score them well
    noise = probe_report(RowLookup(rng.standard_normal((len(demos), 200))), demos, frame_stack=1, holdout=2,
                         alpha=1e-3)
    assert noise["r2_mean"] < 0.2


def test_probe_of_a_one_episode_dataset_says_why_it_has_no_score():
    demos = probe_demos(episodes=1)
    report = probe_report(RowLookup(np.zeros((len(demos), 4))), demos, frame_stack=1)
    assert report["r2_mean"] is None and "cannot hold out 1 of 1 episodes" in report["skipped"]


def test_linear_probe_standardises_with_train_statistics_only():
    # held-out features shifted by a constant: train-only statistics keep the map, R² stays high
    rng = np.random.default_rng(2)
    s_train, s_test = rng.standard_normal((200, 2)), rng.standard_normal((50, 2))
    w = rng.standard_normal((2, 8))
    result = linear_probe(s_train @ w, s_train, s_test @ w, s_test, alpha=1e-6)
    assert min(result["r2"]) > 0.999 and result["r2_mean"] == pytest.approx(np.mean(result["r2"]))


# ---------------------------------------------------------------- figures and their numbers
def is_png(path: Path) -> bool:
    return path.is_file() and path.read_bytes()[:8] == PNG and path.stat().st_size > 1000


def test_adjacent_and_nearest_distances_by_hand():
    z = np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 4.0]], np.float32)
    obs = np.zeros((3, 1, 1, 2), np.uint8)
    obs[1, 0, 0, 0] = 255
    repr_dist, pixel_dist = figures.adjacent_distances(z, obs)
    np.testing.assert_allclose(repr_dist, [5.0, 0.0])
    np.testing.assert_allclose(pixel_dist, [1.0, 1.0])
    expert_z = np.array([[10.0, 10.0], [0.0, 1.0], [3.0, 3.0]], np.float32)
    expert_obs = np.zeros((3, 1, 1, 2), np.uint8)
    expert_obs[2, 0, 0, 1] = 255
    nearest = figures.nearest_expert(z, expert_z, obs, lambda rows: expert_obs[rows])
    np.testing.assert_array_equal(nearest["index"], [1, 2, 2])
    np.testing.assert_allclose(nearest["repr"], [1.0, 1.0, 1.0])
    np.testing.assert_allclose(nearest["pixel"], [0.0, np.sqrt(2.0), 1.0], rtol=1e-6)


def test_topk_softmin_mass_is_the_sum_of_the_largest_weights_over_the_whole_dataset():
    rng = np.random.default_rng(3)
    z, expert_z = rng.standard_normal((4, 3)), rng.standard_normal((12, 3))
    mass = figures.topk_softmin_mass(z, expert_z, (1, 5, 10, 12), temperature=0.7)
    d = np.linalg.norm(z[:, None] - expert_z[None], axis=2)
    w = np.exp(-d / 0.7)
    w /= w.sum(1, keepdims=True)
    desc = -np.sort(-w, axis=1)
    for k in (1, 5, 10):
        np.testing.assert_allclose(mass[k], desc[:, :k].sum(1), rtol=1e-6)
    np.testing.assert_allclose(mass[12], 1.0, rtol=1e-9)  # the whole dataset sums to 1
    assert np.all(mass[1] < mass[5]) and np.all(mass[5] < mass[10]) and np.all(mass[10] < 1.0)


def test_each_figure_function_writes_a_png(tmp_path):
    rng = np.random.default_rng(4)
    steps = np.arange(50)
    assert is_png(figures.plot_adjacent_distances(rng.random(49), rng.random(49) * 40, tmp_path / "adjacent.png"))
    nearest = {"index": np.zeros(50, int), "repr": rng.random(50), "pixel": rng.random(50) * 30}
    mass = {1: rng.random(50) * 0.1, 5: rng.random(50) * 0.3, 10: rng.random(50) * 0.5}
    assert is_png(figures.plot_nearest(nearest, mass, tmp_path / "nearest.png"))
    assert is_png(figures.plot_bc_loss({"bc": (steps, np.exp(-steps / 10)), "abc": (steps, 1 / (1 + steps))},
                                       tmp_path / "bc_loss.png"))
    pytest.importorskip("sklearn")
    points = figures.tsne(rng.standard_normal((40, 8)), seed=0)
    assert points.shape == (40, 2) and np.isfinite(points).all()
    assert is_png(figures.plot_tsne(points[:10], points[10:], np.repeat([0, 1, 2], 10), tmp_path / "tsne.png"))


# ---------------------------------------------------------------- Table 1 from run dirs
def fake_run(root: Path, name: str, seed: int, agent: dict, returns: list[float], encoder: dict) -> Path:
    run = root / name / f"seed{seed}" / "20250101-000000"
    run.mkdir(parents=True)
    cfg = {"run_name": name, "seed": seed, "paradigm": "imitation", "agent": agent, "encoder": encoder,
           "env": {"name": "dmc", "task": "cartpole_swingup"}}
    (run / "config.yaml").write_text(yaml.safe_dump(cfg))
    lines = ["frame,step,return_mean"] + [f"{1000 * i},{1000 * i},{r}" for i, r in enumerate(returns)]
    (run / "eval.csv").write_text("\n".join(lines) + "\n")
    meta = {"task": "cartpole_swingup", "expert_return_mean": 861.7, "expert_return_std": 0.2}
    (run / "dataset.json").write_text(json.dumps({"meta": meta}))
    return run


def test_the_imitation_table_is_mean_and_std_of_final_returns_over_seeds_beside_the_study(tmp_path):
    byol = {"name": "resnet", "checkpoint": "runs/imitation-cartpole_swingup-pretrain-byol/latest", "freeze": True}
    for seed, (bc_final, nn_final) in enumerate([(100.0, 30.0), (120.0, 50.0)], start=1):
        fake_run(tmp_path, "bc", seed, {"name": "bc", "augment": "none"}, [5.0, bc_final], byol)
        fake_run(tmp_path, "knn", seed, {"name": "knn", "metric": "l1", "weighting": "hard"}, [nn_final], byol)
        fake_run(tmp_path, "abc", seed, {"name": "bc", "augment": "crop"}, [0.0, 70.0 + 10 * seed],
                 {"name": "conv", "freeze": False})
    out = tmp_path / "report"
    assert main(["report", str(tmp_path), "--out", str(out), "--imitation-table"]) == 0
    table = (out / "imitation_table.md").read_text()
    assert "| BYOL | BC | 110.0 ± 10.0 (n=2) | 124 ± 47 |" in table  # finals 100, 120 (not the first rows)
    assert "| BYOL | NN-Manhattan-Hard | 40.0 ± 10.0 (n=2) | 98 ± 70 |" in table
    assert "| End-to-End | Augmented-BC-Crop | 85.0 ± 5.0 (n=2) | 75 ± 1 |" in table
    assert "| Proprioceptive | SAC | 861.7 ± 0.2 (card) | 808 ± 15 |" in table
    with (out / "imitation_table.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [(r["encoder"], r["actor"], r["seeds"]) for r in rows] == [
        ("BYOL", "BC", "2"), ("BYOL", "NN-Manhattan-Hard", "2"), ("End-to-End", "Augmented-BC-Crop", "2"),
        ("Proprioceptive", "SAC", "0")]
    assert float(rows[0]["mean"]) == 110.0 and float(rows[0]["study_mean"]) == 124.0


def test_the_published_table_has_every_cell_of_the_study():
    study = imitation_table.published()
    assert len(study) == 18 * 3
    assert study[("SIMCLR", "NN-Euclidean-Soft", "cartpole_swingup")] == (170.0, 11.0)
    assert study[("End-to-End", "Augmented-BC-Crop", "reacher_easy")] == (407.0, 317.0)


# ---------------------------------------------------------------- visrep analyze end to end
def test_visrep_analyze_on_a_tiny_fake_bc_run_writes_the_figures_and_the_probe(tmp_path):
    from visrep.data.minari_io import save_demos

    pytest.importorskip("minari")
    dataset = tmp_path / "demos"
    save_demos(dataset, expert_records(6), "fake", {})
    assert main(["train", "imitation/fake-bc-debug", f"imitate.dataset={dataset}", f"runs_dir={tmp_path / 'runs'}",
                 f"imitate.cache_dir={tmp_path / 'cache'}", "frames=20", "eval_every_frames=20",
                 "checkpoint_every_frames=20", "log_every_frames=10", "eval_episodes=1", *FAST]) == 0
    (run,) = sorted(p.parent for p in (tmp_path / "runs").rglob("config.yaml"))
    probe = json.loads((run / "probe.json").read_text())
    assert probe["holdout_episodes"] == 1 and len(probe["r2"]) == 2 and probe["heldout_steps"] == 20
    out = tmp_path / "analysis"
    args = ["analyze", str(run), "--out", str(out)]
    if __import__("importlib").util.find_spec("sklearn") is None:
        args.append("--no-tsne")
    assert main(args) == 0
    for name in ("adjacent.png", "nearest.png", "bc_loss.png") + (() if "--no-tsne" in args else ("tsne.png",)):
        assert is_png(out / name), name
    summary = json.loads((out / "analysis.json").read_text())
    assert summary["episode_steps"] == 20 and summary["probe"]["r2"] == probe["r2"]
    assert 0 < summary["top1_mass_mean"] < summary["top5_mass_mean"] < summary["top10_mass_mean"] <= 1


def test_run_labels_of_long_sweep_trials_fit_a_file_name_and_stay_distinct(tmp_path):
    from visrep.commands.analyze import MAX_LABEL, run_label

    name = "imitation-knn-quick-encoder.checkpoint=" + "runs_s7_pretrain-vicreg-quick_seed1_20261214-233802" * 3
    labels = []
    for seed in (1, 2):
        run_dir = tmp_path / "sweep" / name / f"seed{seed}"  # a sweep trial: SWEEP/<trial name>/seed<N>
        run_dir.mkdir(parents=True)
        (run_dir / "config.yaml").write_text(f"run_name: {name}\n")
        labels.append(run_label(run_dir))
        (tmp_path / labels[-1]).mkdir()  # the file system takes it
    assert all(len(label) <= MAX_LABEL for label in labels) and labels[0] != labels[1]
    assert labels[0].endswith("seed1") and labels[1].endswith("seed2")
    short = tmp_path / "runs" / "bc" / "seed1" / "20261215-000000"
    short.mkdir(parents=True)
    assert run_label(short) == "bc-seed1-20261215-000000"  # a plain run dir: name, seed, stamp, unchanged
