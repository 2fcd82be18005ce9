"""``visrep report --divergence`` (analysis/divergence_report.py): the loss's doubling time and the
summaries by hand, the figure / table / json end to end, and the refusal of a run without a critic."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from visrep.analysis import divergence_report as div
from visrep.cli import main
from visrep.errors import ConfigError

HEADER = ("frame,episode,episode_return,critic/loss,critic/q,alpha/value,diagnostics/q_bound_ratio,"
          "diagnostics/divergence,diagnostics/critic_grad_norm,diagnostics/encoder_grad_norm,diagnostics/feature_dot")


def write_run(root: Path, name: str, seed: int, losses: list[float], returns: list[float],
              flags: list[int] | None = None, mc: list[tuple[float, float]] | None = None) -> Path:
    """A run dir as the off-policy loop leaves it: a seed-phase row without losses, then one row per
    1000 frames; eval.csv every 1000 frames from 0; diagnostics.csv when ``mc`` (Q, MC return) is given."""
    run = root / name / f"seed{seed}" / "20261215-000000"
    run.mkdir(parents=True)
    (run / "config.yaml").write_text(f"run_name: {name}\nseed: {seed}\n")
    flags = flags or [0] * len(losses)
    rows = [HEADER, "500,1,3.0,,,,,,,,"]
    rows += [f"{1000 * (i + 1)},{i + 2},5.0,{loss},{2.0 * (i + 1)},0.1,{0.01 * (i + 1)},{flag},1.0,0.5,{3.0 * (i + 1)}"
             for i, (loss, flag) in enumerate(zip(losses, flags))]
    (run / "train.csv").write_text("\n".join(rows) + "\n")
    (run / "eval.csv").write_text("frame,step,return_mean\n" + "".join(
        f"{1000 * i},{i},{r}\n" for i, r in enumerate(returns)))
    if mc is not None:
        (run / "diagnostics.csv").write_text("frame,step,diagnostics/q,diagnostics/mc_return\n" + "".join(
            f"{1000 * (i + 1)},{i},{q},{g}\n" for i, (q, g) in enumerate(mc)))
    return run


def test_doubling_time_by_hand():
    frames = np.arange(1.0, 9.0) * 1000
    # 2**(frame / 500) doubles every 500 frames; only the second half (frames >= 4500) is fitted
    growing = np.concatenate([np.ones(4), 2.0 ** (frames[4:] / 500)])
    assert div.doubling_frames(frames, growing) == pytest.approx(500.0)
    assert div.doubling_frames(frames, 10.0 / frames) == math.inf  # falling: it does not grow
    assert div.doubling_frames(frames[:3], growing[:3]) == math.inf  # too few points in the second half


def test_summary_of_a_diverging_run(tmp_path):
    losses = [0.1, 0.1, 0.2, 0.4, 0.8, 1.6]  # doubles every 1000 frames from frame 3000 on
    run = write_run(tmp_path, "drq", 1, losses, returns=[10, 50, 200, 120, 40, 30, 20],
                    flags=[0, 0, 0, 0, 1, 1], mc=[(1.0, 2.0), (5.0, 3.0)])
    s = div.summarize(div.read_run(run))
    assert s["eval_peak"] == 200 and s["eval_peak_frame"] == 2000 and s["final_eval"] == 20
    assert s["loss_at_peak"] == pytest.approx(0.1)  # the row logged at frame 2000
    assert s["final_loss"] == pytest.approx(1.6)
    assert s["loss_doubling_frames"] == pytest.approx(1000.0)  # frames 3500..6000: 0.4, 0.8, 1.6
    assert s["final_q_minus_mc"] == pytest.approx(2.0) and s["final_mc_return"] == 3.0
    assert s["max_q_bound_ratio"] == pytest.approx(0.06)
    assert s["guard_onset_frame"] == 5000
    assert s["feature_dot_at_peak"] == pytest.approx(6.0) and s["final_feature_dot"] == pytest.approx(18.0)


def test_report_writes_figure_table_and_strict_json(tmp_path, capsys):
    write_run(tmp_path, "drq", 1, [0.1, 0.2, 0.4, 0.8, 1.6], returns=[0, 90, 60, 30, 10], flags=[0, 0, 1, 1, 1],
              mc=[(1.0, 2.0), (9.0, 4.0)])
    write_run(tmp_path, "drq", 2, [0.5, 0.4, 0.3, 0.2], returns=[0, 40, 80, 120, 160])  # no diagnostics.csv
    out = tmp_path / "report"
    assert main(["report", str(tmp_path / "drq"), "--divergence", "--out", str(out)]) == 0
    assert (out / "divergence.png").stat().st_size > 0
    summary = json.loads((out / "divergence.json").read_text())  # strict JSON: no Infinity
    assert summary["drq/seed1"]["guard_onset_frame"] == 3000
    assert summary["drq/seed2"]["loss_doubling_frames"] is None and "final_q" not in summary["drq/seed2"]
    table = (out / "divergence.md").read_text()
    assert "| drq/seed1 | 90 (1k) | 10 | 0.1 → 1.6 | 1,000 | +5.0 (9.0 / 4.0) | 3 → 15 | 0.05 | 3,000 |" in table
    assert "| drq/seed2 | 160 (4k) | 160 | 0.2 → 0.2 | does not grow | — | 12 → 12 | 0.04 | none |" in table
    assert "| drq/seed1 | 90 (1k)" in capsys.readouterr().out


def test_refuses_a_run_without_critic_losses(tmp_path):
    run = tmp_path / "ppo" / "seed1" / "x"
    run.mkdir(parents=True)
    (run / "train.csv").write_text("frame,episode,episode_return\n1000,1,5.0\n")
    (run / "eval.csv").write_text("frame,step,return_mean\n0,0,1.0\n")
    with pytest.raises(ConfigError, match="no critic/loss values"):
        div.read_run(run)


def test_sweep_run_dirs_keep_their_seeds_apart(tmp_path):
    """A sweep's run dir is ``<trial>/seedN`` itself (no time folder): the table named both seeds of the
    walker sweeps after their trial folder, and one of them was dropped."""
    from visrep.analysis import divergence_report

    runs = []
    for seed in (1, 2):
        run = write_run(tmp_path, "drq", seed, [0.1, 0.2], [10.0, 20.0])
        moved = tmp_path / f"sweep{seed}" / "dmc-walker_walk-drq" / f"seed{seed}"
        moved.parent.mkdir(parents=True)
        run.rename(moved)
        runs.append(moved)
    _, table = divergence_report.report(runs, ["walker-drq-100k"] * 2, tmp_path / "out")
    assert "| walker-drq-100k/seed1 |" in table and "| walker-drq-100k/seed2 |" in table
