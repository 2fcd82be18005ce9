"""``visrep report RUN_DIR... [--out DIR]``: learning curves (mean ± std over seeds) and a final table."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", nargs="+", type=Path, help="run dirs, or folders holding run dirs")
    parser.add_argument("--out", type=Path, default=Path("report"), help="output folder (default: ./report)")
    parser.add_argument("--metric", default="return_mean", help="eval.csv column to plot")
    parser.add_argument("--title", default="")
    parser.add_argument("--best-agent", type=int, default=0, metavar="EPISODES",
                        help="also evaluate each run's best agent over EPISODES consecutive episodes without "
                             "exploration noise, with trainable-parameter and rollout-memory tables "
                             "(the CarRacing study's Tables 1-2; e.g. --best-agent 100)")
    parser.add_argument("--imitation-table", action="store_true",
                        help="imitation runs: the visual-imitation study's Table 1 grid (encoder x actor x task, "
                             "mean ± std over seeds, expert row, the study's numbers beside): imitation_table.md/.csv")
    parser.add_argument("--vizdoom-table", action="store_true",
                        help="the AIC study's VizDoom Table 1: return and survival time mean / std / min / max over "
                             "the final evaluation's episodes, pooled over seeds: vizdoom_table.md/.csv")
    parser.add_argument("--trajectory", action="store_true",
                        help="the AIC study's Fig. 10: each run's last-conv-layer weight snapshots (recorded with "
                             "trajectory_every_frames=N) embedded jointly by t-SNE, one panel per weight shape, "
                             "with path length / displacement per run: trajectory.png/.json")
    parser.add_argument("--oscillation", action="store_true",
                        help="the AIC study's Figs. 1b / 8: eval return beside the oscillation indicator of each "
                             "run's encoder (recorded with agent.oscillation_window=T), with its mean over the run "
                             "and its last third per experiment: oscillation.png/.json/.md")
    parser.add_argument("--divergence", action="store_true",
                        help="value-based runs: the critic's health side by side (eval return, critic loss, Q "
                             "against the Monte-Carlo return, alpha, gradient norms, Q / bound) with the loss's "
                             "doubling time and the guard's onset per run: divergence.png/.json/.md")
    parser.add_argument("--stats", action="store_true",
                        help="rliable statistics over seeds (IQM, mean, median, optimality gap with bootstrap CIs, "
                             "IQM over frames, performance profiles, P(improvement)): stats_*.csv/.png")
    parser.add_argument("--html", type=Path, default=None, metavar="DIR",
                        help="also write one self-contained page DIR/index.html (curves, statistics, study tables)")
    parser.add_argument("--external", type=Path, action="append", default=[], metavar="FILE.csv",
                        help="a CSV in visrep's result schema (docs/methods/report.md) to plot beside the runs")
    parser.add_argument("--grid", action="store_true",
                        help="also grid.png: one axes per task, the experiments on that task in it (the "
                             "task-adaptation study's multi-panel figures)")
    parser.add_argument("--reps", type=int, default=2000, help="bootstrap resamples for --stats (default 2000)")


def main(args: argparse.Namespace) -> int:
    from visrep.analysis.curves import aggregate, experiment_names, find_runs, markdown_table, plot

    runs = find_runs(args.runs)
    ssl = _ssl_figures(args.runs, args.out)  # pretrain runs (no eval.csv): the SSL study's Figs. 7-8
    if not runs:
        if ssl:
            print(f"wrote {', '.join(str(p) for p in ssl)}")
            return 0
        print("visrep report: no run dirs with an eval.csv (or pretraining runs with SSL losses) found")
        return 1
    names = experiment_names(runs)  # read once: every table and figure below groups runs by it
    members: dict[str, list[Path]] = {}
    for run, name in names.items():
        members.setdefault(name, []).append(run)
    ordered = [names[run] for run in runs]
    groups = {name: aggregate(runs_of, args.metric) for name, runs_of in members.items()}
    args.out.mkdir(parents=True, exist_ok=True)
    if args.external:  # analysis/results.py: a user's rows beside visrep's runs
        from visrep.analysis.results import curves, read_external

        for path in args.external:
            groups.update({f"{name} ({path.stem})": agg for name, agg in curves(read_external(path)).items()})
    plot(groups, args.out / "curves.png", args.title)
    if args.grid:
        from visrep.analysis.curves import plot_grid, run_task

        tasks = {name: run_task(members[name][0]) if name in members else name for name in groups}
        plot_grid(groups, tasks, args.out / "grid.png", args.title)
    table = markdown_table(groups)
    (args.out / "final_returns.md").write_text(table)
    if args.best_agent > 0:
        from visrep.analysis.ppo_report import markdown
        from visrep.train.best import report

        table += "\n" + markdown(report(runs, episodes=args.best_agent))
        (args.out / "final_returns.md").write_text(table)
    if args.imitation_table:  # analysis/imitation_table.py
        from visrep.analysis import imitation_table

        rows = imitation_table.build_table(runs)
        (args.out / "imitation_table.md").write_text(imitation_table.markdown(rows))
        imitation_table.write_csv(rows, args.out / "imitation_table.csv")
        table += "\n" + imitation_table.markdown(rows)
    if args.vizdoom_table:  # analysis/vizdoom_table.py
        from visrep.analysis import vizdoom_table

        rows = vizdoom_table.build_table(runs)
        (args.out / "vizdoom_table.md").write_text(vizdoom_table.markdown(rows))
        vizdoom_table.write_csv(rows, args.out / "vizdoom_table.csv")
        table += "\n" + vizdoom_table.markdown(rows)
    if args.trajectory:  # analysis/trajectory.py
        from visrep.analysis import trajectory

        png, summary = trajectory.report(runs, ordered, args.out, args.title)
        print(f"wrote {png} and {summary}")
    if args.oscillation:  # analysis/oscillation_report.py
        from visrep.analysis import oscillation_report

        png, _, osc_table = oscillation_report.report(runs, ordered, args.out, args.title)
        table += "\n" + osc_table
        print(f"wrote {png}" if png else osc_table.strip())
    if args.divergence:  # analysis/divergence_report.py
        from visrep.analysis import divergence_report

        png, div_table = divergence_report.report(runs, ordered, args.out, args.title)
        table += "\n" + div_table
        print(f"wrote {png}")
    if args.stats or args.html:  # analysis/stats.py, analysis/html.py
        from visrep.analysis.html import stats_and_html

        table += stats_and_html(runs, args, groups)
    print(table)
    print(f"wrote {args.out / 'curves.png'} and {args.out / 'final_returns.md'}")
    return 0


def _ssl_figures(paths: list[Path], out: Path) -> list[Path]:
    """Figs. 7-8 of the visual-imitation study (VICReg's terms, BYOL vs SimCLR) from the self-supervised
    pretraining runs among ``paths`` (run dirs with a pretrain.json, or folders holding them)."""
    from visrep.analysis.ssl_curves import ssl_loss_figures

    dirs = sorted({p.parent for root in paths for p in
                   ([root / "pretrain.json"] if (root / "pretrain.json").is_file() else root.rglob("pretrain.json"))})
    if not dirs:
        return []
    out.mkdir(parents=True, exist_ok=True)
    return list(ssl_loss_figures(dirs, out))
