"""``visrep report --grid``: one axes per task (the task-adaptation study's multi-panel figures), and the
task-adaptation reproduce items it draws for."""

from __future__ import annotations

from report_helpers import fake_run
from visrep import cli


def test_grid_draws_one_axes_per_task_with_that_tasks_experiments(tmp_path, monkeypatch):
    from visrep.analysis import curves

    for seed in (1, 2):
        for task in ("walker_stand", "walker_walk", "walker_run"):
            fake_run(tmp_path / "runs", "sac", seed, [10.0 * seed, 50.0, 90.0], task=task)
            fake_run(tmp_path / "runs", "svea", seed, [5.0, 20.0 * seed, 40.0], task=task)
    drawn = {}
    real = curves.plot_grid

    def spy(groups, tasks, out, title=""):
        drawn.update(tasks)
        real(groups, tasks, out, title)

    monkeypatch.setattr(curves, "plot_grid", spy)
    assert cli.main(["report", str(tmp_path / "runs"), "--out", str(tmp_path / "out"), "--grid"]) == 0
    assert (tmp_path / "out" / "grid.png").stat().st_size > 10_000
    assert sorted(set(drawn.values())) == ["walker_run", "walker_stand", "walker_walk"]
    assert sum(task == "walker_walk" for task in drawn.values()) == 2  # SAC and SVEA on one axes


def test_every_task_adaptation_grid_has_its_reproduce_item():
    from visrep.commands import studies

    for domain in ("walker", "humanoid"):
        for method in ("state-sac", "sacae", "svea"):
            spec = studies.STUDIES[f"transfer/{domain}-{method}"]
            names = [st["name"] for st in spec["quick"]["stages"]]
            assert names == ["stand", "walk", "run", "walk-from-stand", "run-from-stand", "run-from-walk"]
            assert "--grid" in spec["report"]
