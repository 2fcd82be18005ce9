"""The visual-imitation study's Figures 7-8 from `visrep pretrain` runs (docs/methods/ssl.md).

Fig. 7: VICReg's three unweighted terms — S(Z, Z'), V(Z) + V(Z'), C(Z) + C(Z') — against the gradient
step; Fig. 8: the BYOL and SimCLR losses against the step. Both read the runs' ``train.csv`` (per-epoch
means; its ``frame`` column is the gradient step), one line per run, labelled by run name and seed.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

VICREG_TERMS = ("vicreg/invariance", "vicreg/variance", "vicreg/covariance")
CONTRASTIVE = ("byol/loss", "simclr/loss")


def _curves(run_dirs: Sequence[Path], column: str) -> list[tuple[str, list[float], list[float]]]:
    """(label, steps, values) of every run whose train.csv has ``column``."""
    from visrep.analysis.curves import seed_label
    from visrep.log import read_csv

    out = []
    for run_dir in map(Path, run_dirs):
        rows = read_csv(run_dir / "train.csv") if (run_dir / "train.csv").is_file() else []
        rows = [r for r in rows if r.get(column)]
        if rows:
            label = seed_label(run_dir)
            out.append((label, [float(r["frame"]) for r in rows], [float(r[column]) for r in rows]))
    return out


def ssl_loss_figures(run_dirs: Sequence[Path], out: Path) -> list[Path]:
    """Write ``ssl_vicreg_terms.png`` (Fig. 7) and ``ssl_byol_simclr.png`` (Fig. 8) into ``out`` for
    the runs that logged those columns; returns the files written (none when no run has them)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    written = []
    for name, columns, title in (("ssl_vicreg_terms.png", VICREG_TERMS, "VICReg terms (study Fig. 7)"),
                                 ("ssl_byol_simclr.png", CONTRASTIVE, "BYOL and SimCLR (study Fig. 8)")):
        panels = [(c, _curves(run_dirs, c)) for c in columns]
        panels = [(c, curves) for c, curves in panels if curves]
        if not panels:
            continue
        fig, axes = plt.subplots(1, len(panels), figsize=(3.6 * len(panels), 2.9), squeeze=False)
        for ax, (column, curves) in zip(axes[0], panels):
            for label, steps, values in curves:
                ax.plot(steps, values, label=label)
            ax.set_title(column, fontsize=9)
            ax.set_xlabel("gradient step")
            ax.legend(fontsize=6)
        fig.suptitle(title, fontsize=9)
        fig.tight_layout()
        out.mkdir(parents=True, exist_ok=True)
        fig.savefig(out / name, dpi=100)
        plt.close(fig)
        written.append(out / name)
    return written
