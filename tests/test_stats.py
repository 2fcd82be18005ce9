"""Result schema and rliable statistics against values computed by hand; visrep report --stats / --external."""

import csv
import importlib.util

import numpy as np
import pytest

from report_helpers import fake_run
from visrep import cli
from visrep.analysis import results, stats
from visrep.errors import ConfigError

needs_rliable = pytest.mark.skipif(importlib.util.find_spec("rliable") is None,
                                   reason="statistics need rliable: pip install 'visrep[stats]'")
SCALES = {"t1": {"random": 10.0, "expert": 110.0}, "t2": {"random": 0.0, "expert": 10.0}}
CARTPOLE = stats.load_scales()["cartpole_swingup"]


def cartpole(score: float) -> float:
    """The cartpole_swingup return whose normalised score is ``score``."""
    return CARTPOLE["random"] + score * (CARTPOLE["expert"] - CARTPOLE["random"])


def test_normalised_by_the_tasks_published_scale_raw_elsewhere():
    assert stats.normalise(60.0, "t1", SCALES) == pytest.approx(0.5)
    assert stats.normalise(60.0, "unscaled", SCALES) == 60.0
    shipped = stats.load_scales()
    assert len(shipped) == 6 and all(0 <= s["random"] < s["expert"] <= 1000 for s in shipped.values())
    assert stats.normalise(848.0, "cartpole_swingup", shipped) == pytest.approx(1.0)  # CURL Table 1 state SAC


def _row(method, task, seed, frame, value):
    return {"method": method, "task": task, "seed": seed, "frame": frame, "return": value, "hour": 0.0}


def test_score_matrix_takes_each_seeds_last_evaluation_on_the_shared_tasks():
    rows = [_row("a", "t1", 1, 0, 10.0), _row("a", "t1", 1, 100, 60.0), _row("a", "t2", 1, 100, 5.0),
            _row("b", "t1", 1, 100, 110.0), _row("b", "t1", 2, 100, 10.0)]
    scores, tasks = stats.score_matrices(rows, SCALES)
    assert tasks == ["t1"]  # b has no t2
    np.testing.assert_allclose(scores["a"], [[0.5]])
    np.testing.assert_allclose(scores["b"], [[1.0], [0.0]])


@needs_rliable
def test_iqm_mean_median_optimality_gap_by_hand_with_bootstrap_cis():
    spread = np.array([0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 2.0])[:, None]  # 8 runs, one task
    tasks = np.array([[0.0, 0.4, 3.0], [0.2, 0.6, 1.0]])  # 2 runs, 3 tasks: task means 0.1, 0.5, 2.0
    est = stats.aggregates({"spread": spread, "flat": np.full((8, 1), 0.4), "tasks": tasks}, reps=300, seed=0)
    # IQM: drop the 2 lowest and 2 highest of 8 -> mean(0.2..0.5); optimality gap: 1 - mean(min(s, 1));
    # rliable's mean and median are over the per-task means
    expected = {"IQM": 0.35, "mean": 4.1 / 8, "median": 4.1 / 8, "optimality_gap": 1 - 3.1 / 8}
    for metric, value in expected.items():
        point, low, high = est["spread"][metric]
        assert point == pytest.approx(value), metric
        assert low <= point <= high and low < high, (metric, low, high)
    assert est["tasks"]["median"][0] == pytest.approx(0.5)
    assert est["tasks"]["mean"][0] == pytest.approx(2.6 / 3)
    assert est["flat"]["IQM"] == pytest.approx((0.4, 0.4, 0.4))  # no spread: the interval is the point
    assert est["flat"]["optimality_gap"] == pytest.approx((0.6, 0.6, 0.6))
    assert stats.aggregates({"spread": spread}, reps=300, seed=0)["spread"] == est["spread"]  # seeded


@needs_rliable
def test_probability_of_improvement_by_hand():
    x = np.array([[1.0, 3.0], [2.0, 3.0]])
    y = np.array([[0.0, 1.0], [2.0, 1.0]])
    # task 1: pairs (1>0, 1<2, 2>0, 2=2) -> (1 + 0 + 1 + 0.5) / 4 = 0.625; task 2: always better -> 1
    (name_x, name_y, p, low, high), = stats.improvement({"x": x, "y": y}, reps=300)
    assert (name_x, name_y) == ("x", "y")
    assert p == pytest.approx((0.625 + 1.0) / 2)
    assert 0 <= low <= p <= high <= 1


@needs_rliable
def test_sample_efficiency_iqm_at_each_frame_and_performance_profile_by_hand():
    first, last = [10.0, 20.0, 30.0, 40.0], [60.0, 70.0, 80.0, 200.0]  # t1: (r - 10) / 100
    rows = [_row("m", "t1", s, 0, v) for s, v in enumerate(first)] + \
           [_row("m", "t1", s, 100, v) for s, v in enumerate(last)]
    curve = stats.efficiency_curves(rows, SCALES, reps=200)["m"]
    assert list(curve["frames"]) == [0, 100]
    np.testing.assert_allclose(curve["iqm"], [0.15, 0.65])  # means of the middle two runs
    assert np.all(curve["low"] <= curve["iqm"]) and np.all(curve["iqm"] <= curve["high"])
    scores = {"m": np.array([[0.1], [0.5], [0.9], [1.3]])}
    profile = stats.performance_profiles(scores, np.array([0.0, 0.6, 1.0, 2.0]), reps=200)["m"]
    np.testing.assert_allclose(profile["fraction"], [1.0, 0.5, 0.25, 0.0])  # runs scoring above tau


def test_run_rows_follow_the_schema_with_hours_from_train_fps(tmp_path):
    run = fake_run(tmp_path, "sac", 3, [1.0, 2.0, 3.0], fps=100.0)
    rows = results.run_rows(run)
    assert [(r["method"], r["task"], r["seed"], r["frame"], r["return"]) for r in rows] == [
        ("sac-shift/conv", "cartpole_swingup", 3, f, v) for f, v in ((0, 1.0), (100, 2.0), (200, 3.0))]
    np.testing.assert_allclose([r["hour"] for r in rows], [0, 1 / 3600, 2 / 3600])  # 100 frames at 100 fps
    assert rows[0]["length_mean"] == 1000.0 and "return_mean" not in rows[0]  # extras kept, metric renamed
    results.write_rows(rows, tmp_path / "rows.csv")
    assert (tmp_path / "rows.csv").read_text().splitlines()[0].startswith("method,task,seed,frame,hour,return,")


def test_external_csv_is_read_in_the_schema_and_a_missing_column_named(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("method,task,frame,return\nx,t1,0,1\n")
    with pytest.raises(ConfigError, match="seed"):
        results.read_external(bad)
    good = tmp_path / "theirs.csv"
    good.write_text("method,task,seed,frame,hour,return\ntheirs,t1,1,0,,1.5\ntheirs,t1,1,100,0.5,2.5\n")
    rows = results.read_external(good)
    assert [(r["seed"], r["frame"], r["return"]) for r in rows] == [(1, 0, 1.5), (1, 100, 2.5)]
    assert np.isnan(rows[0]["hour"]) and rows[1]["hour"] == 0.5
    np.testing.assert_allclose(results.curves(rows)["theirs · t1"]["mean"], [1.5, 2.5])


@needs_rliable
def test_report_stats_writes_tables_and_figures_with_external_rows(tmp_path, capsys):
    for seed, (a, b) in enumerate(((0.2, 0.6), (0.4, 0.8), (0.6, 1.0)), start=1):
        fake_run(tmp_path / "runs", "sac", seed, [cartpole(0.0), cartpole(a)])
        fake_run(tmp_path / "runs", "drqv2", seed, [cartpole(0.0), cartpole(b)], augment="none")
    external = tmp_path / "theirs.csv"
    external.write_text("method,task,seed,frame,hour,return\n" + "".join(
        f"theirs,cartpole_swingup,{s},{f},,{cartpole(v)}\n" for s in (1, 2) for f, v in ((0, 0.0), (100, 0.1))))
    out = tmp_path / "report"
    assert cli.main(["report", str(tmp_path / "runs"), "--out", str(out), "--stats", "--reps", "200",
                     "--external", str(external)]) == 0
    for name in ("results.csv", "stats_aggregates.csv", "stats_efficiency.csv", "stats_profiles.csv",
                 "stats_improvement.csv", "stats_aggregates.png", "stats_efficiency.png", "stats_profiles.png"):
        assert (out / name).is_file(), name
    with open(out / "stats_aggregates.csv") as f:
        means = {r["method"]: float(r["estimate"]) for r in csv.DictReader(f) if r["metric"] == "mean"}
    assert means == pytest.approx({"sac-shift/conv": 0.4, "drqv2/conv": 0.8, "theirs": 0.1})
    with open(out / "stats_improvement.csv") as f:
        pairs = {(r["x"], r["y"]): float(r["probability"]) for r in csv.DictReader(f)}
    assert pairs[("drqv2/conv", "sac-shift/conv")] == pytest.approx(8.5 / 9)  # 0.6 vs 0.6 is the one tie: half a win
    printed = capsys.readouterr().out
    assert "normalised score" in printed and "theirs" in printed


def test_a_sweeps_grid_points_of_one_method_stay_apart_in_the_statistics(tmp_path):
    """Two grid points read the same method (``knn/resnet``); the rows must not pool their seeds."""
    import yaml

    runs = []
    for point, value in (("grid-metric=l1", 1.0), ("grid-metric=l2", 3.0)):
        for seed in (1, 2):
            run = fake_run(tmp_path / point, "knn", seed, [0.0, value + seed / 10])
            cfg = yaml.safe_load((run / "config.yaml").read_text())
            (run / "config.yaml").write_text(yaml.safe_dump({**cfg, "run_name": point}))
            runs.append(run)
    rows = results.read_runs(runs)
    methods = sorted({r["method"] for r in rows})
    assert methods == ["knn-shift/conv · l1", "knn-shift/conv · l2"]  # the common prefix cut
    finals = {(r["method"], r["seed"]): r["return"] for r in rows if r["frame"] == 100}
    assert finals == {("knn-shift/conv · l1", 1): 1.1, ("knn-shift/conv · l1", 2): 1.2,
                      ("knn-shift/conv · l2", 1): 3.1, ("knn-shift/conv · l2", 2): 3.2}
    one = results.read_runs(runs[:2])  # one experiment only: the method is left as it was
    assert {r["method"] for r in one} == {"knn-shift/conv"}


def test_imitation_rows_are_normalised_by_their_own_experts_return(tmp_path):
    """The visual-imitation study scores imitators against the expert they imitate: a run's dataset.json
    (the dataset card's expert_return_mean) travels into its rows and replaces the RL table's expert."""
    import json

    from visrep.analysis import results, stats

    run = tmp_path / "run"
    run.mkdir()
    (run / "config.yaml").write_text("seed: 1\nenv: {name: dmc, task: cartpole_swingup}\nagent: {name: knn}\n")
    (run / "eval.csv").write_text("frame,return_mean\n0,100.0\n")
    (run / "dataset.json").write_text(json.dumps({"meta": {"expert_return_mean": 421.9, "task": "cartpole_swingup"}}))
    rows = results.run_rows(run)
    assert rows[0]["expert_return"] == 421.9
    scales = {"cartpole_swingup": {"random": 21.9, "expert": 848.0}}
    table = stats.score_table(rows, scales)
    assert abs(table[rows[0]["method"]]["cartpole_swingup"][1] - (100 - 21.9) / (421.9 - 21.9)) < 1e-12
    rl = [dict(rows[0], expert_return=None)]  # an RL run of the task: the published scale
    assert abs(stats.score_table(rl, scales)[rows[0]["method"]]["cartpole_swingup"][1] - (100 - 21.9) / 826.1) < 1e-12


def test_an_external_method_named_as_a_runs_method_stays_apart(tmp_path):
    """A recorded ``sac/resnet`` beside a run of ``sac/resnet`` (another experiment, same label): before
    the fix the external seeds replaced the run's in the score table; now each keeps its own."""
    runs = [fake_run(tmp_path / "runs", "sac", seed, [0.0, cartpole(0.5)], augment="none") for seed in (1, 2)]
    rows = results.read_runs(runs)
    method = rows[0]["method"]
    external = tmp_path / "finals.csv"
    external.write_text("method,task,seed,frame,hour,return\n" + "".join(
        f"{method},cartpole_swingup,{s},100,,{cartpole(0.1)}\nother,cartpole_swingup,{s},100,,1\n" for s in (1, 2)))
    merged = results.add_external(rows, external)
    assert {r["method"] for r in merged} == {method, f"{method} (finals)", "other"}  # no clash, no rename
    scores, _ = stats.score_matrices(merged, stats.load_scales())
    np.testing.assert_allclose(scores[method], [[0.5], [0.5]])
    np.testing.assert_allclose(scores[f"{method} (finals)"], [[0.1], [0.1]])


def test_method_names_say_augment_objective_encoder_and_a_frozen_encoder():
    assert results.method_name({"agent": {"name": "sac", "augment": "shift"}, "encoder": {"name": "conv"}}) == \
        "sac-shift/conv"
    assert results.method_name({"agent": {"name": "ppo"}, "objective": {"name": "vae"},
                                "encoder": {"name": "conv6"}}) == "ppo+vae/conv6"
    # a Random-CNN control is not the method that trains the same encoder
    assert results.method_name({"agent": {"name": "sac", "augment": "none"},
                                "encoder": {"name": "resnet", "freeze": True}}) == "sac/resnet-frozen"
    assert results.method_name({"paradigm": "off_policy"}) == "off_policy"


def test_same_named_runs_with_other_settings_are_other_experiments(tmp_path):
    """Two sweeps of one preset, one with ``agent.reward_scale=0.01``: same run_name and method, so before
    the fix their seeds pooled in the curves and the statistics. Settings that only say how a run was
    carried out (threads, checkpoints) or where a seed's inputs lie (paths) do not split an experiment."""
    import yaml

    from visrep.analysis.curves import experiment_names, group_runs

    runs = []
    for root, scale, threads, value in (("plain", 1.0, 1, 0.2), ("plain", 1.0, 2, 0.4), ("scaled", 0.01, 1, 0.8)):
        seed = len(runs) + 1
        run = fake_run(tmp_path / root, "sac", seed, [0.0, cartpole(value)])
        cfg = yaml.safe_load((run / "config.yaml").read_text())
        cfg["agent"]["reward_scale"], cfg["torch_threads"] = scale, threads
        cfg["init_from"] = f"/runs/stand/seed{seed}"  # a per-seed input path: one experiment still
        if seed == 2:
            cfg["agent"]["mlp_precision"] = "fp32"  # a key older code did not write: not a setting apart
        (run / "config.yaml").write_text(yaml.safe_dump(cfg))
        runs.append(run)
    names = experiment_names(runs)
    base = "sac-shift-cartpole_swingup"
    assert [names[r] for r in runs] == [f"{base} [agent.reward_scale=1.0]"] * 2 + [f"{base} [agent.reward_scale=0.01]"]
    assert sorted(len(m) for m in group_runs(runs).values()) == [1, 2]
    rows = results.read_runs(runs)
    scores, _ = stats.score_matrices(rows, stats.load_scales())
    assert sorted(scores) == ["sac-shift/conv · [agent.reward_scale=0.01]", "sac-shift/conv · [agent.reward_scale=1.0]"]
    np.testing.assert_allclose(sorted(scores["sac-shift/conv · [agent.reward_scale=1.0]"].ravel()), [0.2, 0.4])
    assert experiment_names(runs[:2]) == {runs[0]: base, runs[1]: base}  # threads alone: one experiment


def test_a_path_setting_splits_experiments_by_what_it_names_not_by_seed(tmp_path):
    """``encoder.checkpoint`` of two pretrained encoders, one file per seed (``.../byol/seed3``): two
    experiments of three seeds each. A dataset every seed shares, though its path names seed 1, and
    inputs named per seed in a form the seed rule does not know (``demos-a.npz``) split nothing."""
    import yaml

    from visrep.analysis.curves import experiment_names

    runs = []
    for encoder in ("byol", "simclr"):
        for seed, tag in ((1, "a"), (2, "b"), (3, "c")):
            run = fake_run(tmp_path / encoder, "sac", seed, [0.0, cartpole(0.1 * seed)])
            cfg = yaml.safe_load((run / "config.yaml").read_text())
            cfg["encoder"]["checkpoint"] = f"/runs/pretrain-{encoder}/seed{seed}"
            cfg["imitate"] = {"dataset": "/runs/expert/seed1/demos.npz", "extra": f"/runs/demos-{tag}.npz"}
            (run / "config.yaml").write_text(yaml.safe_dump(cfg))
            runs.append(run)
    names = experiment_names(runs)
    base = "sac-shift-cartpole_swingup"
    assert [names[r] for r in runs] == [f"{base} [encoder.checkpoint=pretrain-byol/seed{{seed}}]"] * 3 + \
        [f"{base} [encoder.checkpoint=pretrain-simclr/seed{{seed}}]"] * 3
    assert set(experiment_names(runs[:3]).values()) == {base}  # one encoder's seeds: one experiment
    # one seed of each encoder: still two experiments (the path does not follow the seed), also when the
    # two seeds' numbers differ (each path then names one seed, but by a word, not a tag)
    assert len(set(experiment_names([runs[0], runs[3]]).values())) == 2
    assert len(set(experiment_names([runs[0], runs[4]]).values())) == 2
    from visrep.analysis.curves import _tags_only

    assert _tags_only({"/r/stand/seed{seed}/20261220-101010", "/r/stand/seed{seed}/20261221-090909"})
    assert not _tags_only({"/r/pretrain-byol/m.pt", "/r/pretrain-simclr/m.pt"}) and not _tags_only({"/a/b", "/a/b/c"})


def test_the_stats_table_says_when_methods_stand_at_unequal_budgets(tmp_path):
    """Arm A extended to 60k frames beside arms recorded at 30k: the table must say the budgets differ;
    finals a few frames apart (episodes ending off the eval grid) are one budget and say nothing."""
    rows = [{"method": m, "task": "cartpole_swingup", "seed": s, "frame": f, "return": r}
            for m, f in (("long", 60000), ("short", 30000)) for s, r in ((1, 100.0), (2, 200.0), (3, 150.0))]
    rows += [{"method": "long", "task": "cartpole_swingup", "seed": 1, "frame": 30000, "return": 50.0}]
    assert stats.final_frames(rows, ["cartpole_swingup"]) == {"long": [60000], "short": [30000]}
    text = stats.markdown(stats.compute(rows, reps=50))
    assert "**Unequal budgets** (final frames): long at 60,000; short at 30,000." in text
    near = [dict(r, frame=r["frame"] + 170 * r["seed"]) for r in rows if r["method"] == "short"]
    near += [dict(r, method="other", frame=30000) for r in rows if r["method"] == "short"]
    assert "Unequal budgets" not in stats.markdown(stats.compute(near, reps=50))
