"""The VizDoom Table 1 pools the final evaluation over seeds exactly."""

import csv
import math

import numpy as np

from visrep.analysis.vizdoom_table import build_table, markdown
from visrep.cli import main

EVAL = ["frame", "return_mean", "return_std", "return_min", "return_max", "survival_mean", "survival_std",
        "survival_min", "survival_max"]


def write_run(root, name, seed, episodes_returns, episodes_survival):
    run = root / name / f"seed{seed}" / "t"
    run.mkdir(parents=True)
    (run / "config.yaml").write_text(f"run_name: {name}\nseed: {seed}\n")
    r, s = np.asarray(episodes_returns, float), np.asarray(episodes_survival, float)
    rows = [{"frame": 0, **dict.fromkeys(EVAL[1:], 0.0)},
            {"frame": 1000, "return_mean": r.mean(), "return_std": r.std(), "return_min": r.min(),
             "return_max": r.max(), "survival_mean": s.mean(), "survival_std": s.std(), "survival_min": s.min(),
             "survival_max": s.max()}]
    with (run / "eval.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=EVAL)
        writer.writeheader()
        writer.writerows(rows)
    return run


def test_pooled_statistics_equal_those_of_all_episodes_together(tmp_path):
    a = ([100.0, 300.0, 200.0], [50.0, 80.0, 70.0])
    b = ([400.0, 0.0, 500.0], [90.0, 10.0, 100.0])
    runs = [write_run(tmp_path, "dqn", 1, *a), write_run(tmp_path, "dqn", 2, *b)]
    (row,) = build_table(runs)
    returns, survival = np.array(a[0] + b[0]), np.array(a[1] + b[1])
    assert row["seeds"] == 2 and row["frame"] == 1000
    assert math.isclose(row["return_mean"], returns.mean()) and math.isclose(row["return_std"], returns.std())
    assert (row["return_min"], row["return_max"]) == (0.0, 500.0)
    assert math.isclose(row["survival_std"], survival.std()) and row["survival_max"] == 100.0
    assert "| dqn | 2 | 1000 | 250.0 |" in markdown([row])


def test_report_writes_the_table(tmp_path):
    write_run(tmp_path / "runs", "drq", 1, [10.0, 20.0], [5.0, 6.0])
    assert main(["report", str(tmp_path / "runs"), "--out", str(tmp_path / "out"), "--vizdoom-table"]) == 0
    assert "| drq | 1 | 1000 | 15.0 | 5.0 | 10.0 | 20.0 | 5.5 |" in (tmp_path / "out" / "vizdoom_table.md").read_text()
