"""``visrep report --oscillation`` (analysis/oscillation_report.py): where each agent's indicator is read
from, the summaries by hand, the figure and table end to end, and the refusals."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from visrep.analysis import oscillation_report as osc
from visrep.cli import main
from visrep.errors import ConfigError


def write_run(root: Path, name: str, seed: int, source: str | None, values: list, window: int = 100,
              returns=(10.0, 50.0, 90.0)) -> Path:
    """A run dir as the loops leave it: config.yaml, eval.csv and the indicator in train.csv or epochs.csv
    (``source``), with a blank and a nan row the reader must skip."""
    run = root / name / f"seed{seed}" / "20261215-000000"
    run.mkdir(parents=True)
    (run / "config.yaml").write_text(f"run_name: {name}\nseed: {seed}\nagent:\n  oscillation_window: {window}\n")
    (run / "eval.csv").write_text("frame,step,return_mean\n" + "".join(
        f"{1000 * i},{i},{r}\n" for i, r in enumerate(returns)))
    train = ["frame,episode,episode_return", *(f"{500 * i},{i},1.0" for i in range(1, 5))]
    if source is not None:
        rows = [f"{1000 * (i + 1)},{i},{v}" for i, v in enumerate(values)]
        body = ["frame,episode,diagnostics/oscillation", "100,0,", "200,0,nan", *rows]
        (run / source).write_text("\n".join(body) + "\n")
    if source != "train.csv":
        (run / "train.csv").write_text("\n".join(train) + "\n")
    return run


def test_reads_train_csv_for_sac_and_epochs_csv_for_aic(tmp_path):
    sac = write_run(tmp_path, "sac", 1, "train.csv", [2.0, 3.0])
    aic = write_run(tmp_path, "aic", 1, "epochs.csv", [1.5, 1.2, 1.1])
    frames, values = osc.read_series(sac)
    assert frames.tolist() == [1000.0, 2000.0] and values.tolist() == [2.0, 3.0]  # blank and nan rows skipped
    frames, values = osc.read_series(aic)
    assert frames.tolist() == [1000.0, 2000.0, 3000.0] and values.tolist() == [1.5, 1.2, 1.1]


def test_summaries_by_hand():
    frames, values = np.array([0.0, 10.0, 20.0, 30.0]), np.array([1.0, 2.0, 3.0, 6.0])
    s = osc.summarize(frames, values)
    assert s["mean"] == pytest.approx(3.0)
    assert s["late_mean"] == pytest.approx(4.5)  # frames >= 20: the last third of 0..30
    assert s["points"] == 4
    # the step function holds each value from its frame on
    assert osc._step_at(frames, values, np.array([0.0, 5.0, 10.0, 29.0, 40.0])).tolist() == [1, 1, 2, 3, 6]


def test_report_writes_figure_table_and_json_pooled_over_seeds(tmp_path, capsys):
    write_run(tmp_path, "sac", 1, "train.csv", [2.0, 4.0, 6.0], returns=(0.0, 10.0, 20.0))
    write_run(tmp_path, "sac", 2, "train.csv", [4.0, 4.0, 4.0], returns=(0.0, 10.0, 40.0))
    write_run(tmp_path, "aic", 1, "epochs.csv", [1.0, 1.0, 1.0])
    out = tmp_path / "report"
    assert main(["report", str(tmp_path / "sac"), str(tmp_path / "aic"), "--oscillation", "--out", str(out)]) == 0
    assert (out / "oscillation.png").stat().st_size > 0
    summary = json.loads((out / "oscillation.json").read_text())
    assert summary["sac"]["seeds"] == 2 and summary["sac"]["window"] == 100
    assert summary["sac"]["mean"] == pytest.approx(4.0)  # (4 + 4) / 2
    assert summary["sac"]["late_mean"] == pytest.approx(5.0)  # (6 + 4) / 2: frame 3000 only
    assert summary["sac"]["final_return"] == pytest.approx(30.0)
    assert summary["aic"]["mean"] == pytest.approx(1.0)
    table = (out / "oscillation.md").read_text()
    assert "| sac | 2 | 100 | 4.00 | 5.00 | 30.0 ± 10.0 |" in table
    assert "| sac | 2 | 100 | 4.00" in capsys.readouterr().out


def test_refuses_a_run_without_the_indicator_and_mixed_windows(tmp_path):
    bare = write_run(tmp_path, "plain", 1, None, [])
    with pytest.raises(ConfigError, match="agent.oscillation_window=100"):
        osc.read_series(bare)
    a = write_run(tmp_path, "a", 1, "train.csv", [2.0], window=100)
    b = write_run(tmp_path, "b", 1, "train.csv", [2.0], window=50)
    with pytest.raises(ConfigError, match="different oscillation windows"):
        osc.build([a, b], ["a", "b"])


def test_runs_on_a_frozen_encoder_are_passed_over_and_named(tmp_path):
    write_run(tmp_path, "sac", 1, "train.csv", [2.0, 4.0])
    frozen = write_run(tmp_path, "random", 1, None, [])  # no indicator: its encoder had no gradient
    (frozen / "config.yaml").write_text("run_name: random\nseed: 1\nagent:\n  oscillation_window: 100\n"
                                        "encoder:\n  freeze: true\n")
    out = tmp_path / "report"
    assert main(["report", str(tmp_path / "sac"), str(tmp_path / "random"), "--oscillation", "--out", str(out)]) == 0
    assert set(json.loads((out / "oscillation.json").read_text())) == {"sac"}
    assert "Passed over (frozen encoder: no gradient, no indicator): random" in (out / "oscillation.md").read_text()
    png, summary, table = osc.report([frozen], ["random"], tmp_path / "only")  # nothing to plot: said, not failed
    assert png is None and summary is None and "none. Passed over" in table and not (tmp_path / "only").exists()
