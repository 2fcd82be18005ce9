"""``visrep report --divergence``: the critic's health of value-based runs, side by side (issue 12).

What a diverging critic looks like, read from what the runs already write (docs/methods/divergence.md,
docs/methods/sac.md "Divergence audit"):

- train.csv, one row per episode: ``critic/loss``, ``critic/q``, ``alpha/value``, ``actor/entropy``, the
  guard's ``diagnostics/q_bound_ratio`` and ``diagnostics/divergence``, and with ``agent.diagnostics=true``
  the gradient norms (``diagnostics/{critic,encoder,actor}_grad_norm``) and ``diagnostics/z_norm``;
- diagnostics.csv (``agent.diagnostics=true``): the mean Q of sampled replay states beside the discounted
  Monte-Carlo return of their episodes (``diagnostics/q``, ``diagnostics/mc_return``);
- eval.csv: the evaluation return.

``divergence.png``: eight panels over frames, one line per run (eval return; critic loss, log scale; Q
solid against the Monte-Carlo return dashed; α, log scale; critic and encoder gradient norms, log scale;
mean Q / bound; DR3's feature dot product φ(s,a)·φ(s',a'), log scale; its cosine and that of z(s),
z(s')). ``divergence.json`` / ``.md``: per run the eval peak and its frame, the final eval, the critic
loss at the peak's frame and at the end, the loss's doubling time over the second half of the run (a
least-squares fit of log2 loss against frames; ``inf`` when it does not grow), the last Q − MC, φ·φ' at
the peak and at the end (SAC with ``agent.diagnostics=true``), the largest Q / bound and the guard's
first onset frame.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from visrep.analysis.oscillation_report import _finite, _step_at
from visrep.errors import ConfigError
from visrep.log import read_csv

LOSS, Q = "critic/loss", "critic/q"
SERIES = (LOSS, Q, "alpha/value", "actor/entropy", "diagnostics/q_bound_ratio", "diagnostics/divergence",
          "diagnostics/critic_grad_norm", "diagnostics/encoder_grad_norm", "diagnostics/actor_grad_norm",
          "diagnostics/z_norm", "diagnostics/feature_dot", "diagnostics/feature_cos", "diagnostics/z_cos_next")
DOT = "diagnostics/feature_dot"


def read_run(run_dir: Path) -> dict[str, np.ndarray]:
    """Per column, the (frames, values) of train.csv's rows where it is finite; ``mc/*`` from
    diagnostics.csv when the run has one; ``eval`` from eval.csv."""
    run_dir = Path(run_dir)
    train = run_dir / "train.csv"
    rows = read_csv(train) if train.is_file() else []
    if not any(_finite(r.get(LOSS)) for r in rows):
        raise ConfigError(f"{run_dir} has no {LOSS} values in train.csv; --divergence reads value-based runs "
                          "(SAC, DrQ, DrQ-v2, DQN, AIC) that have trained past their seed phase")
    series = {key: _column(rows, key) for key in SERIES}
    diag = run_dir / "diagnostics.csv"
    if diag.is_file():
        drows = read_csv(diag)
        series["mc/q"] = _column(drows, "diagnostics/q")
        series["mc/return"] = _column(drows, "diagnostics/mc_return")
    evals = read_csv(run_dir / "eval.csv") if (run_dir / "eval.csv").is_file() else []
    series["eval"] = _column(evals, "return_mean")
    return series


def doubling_frames(frames: np.ndarray, loss: np.ndarray) -> float:
    """Frames per doubling of the loss over the second half of the run's frames (least squares on log2
    loss); ``inf`` when the fitted slope is not positive or fewer than 3 positive points remain."""
    keep = (frames >= frames.min() + (frames.max() - frames.min()) / 2) & (loss > 0)
    if keep.sum() < 3:
        return math.inf
    slope = np.polyfit(frames[keep], np.log2(loss[keep]), 1)[0]
    return float(1.0 / slope) if slope > 0 else math.inf


def summarize(series: dict[str, np.ndarray]) -> dict[str, float | None]:
    """The table's figures for one run (see the module docstring)."""
    loss_frames, loss = series[LOSS]
    out: dict[str, float | None] = {"final_loss": float(loss[-1]), "loss_doubling_frames": doubling_frames(
        loss_frames, loss)}
    eval_frames, returns = series["eval"]
    if len(returns):
        peak = int(np.argmax(returns))
        out.update(eval_peak=float(returns[peak]), eval_peak_frame=float(eval_frames[peak]),
                   final_eval=float(returns[-1]),
                   loss_at_peak=_held(loss_frames, loss, eval_frames[peak]))
    if "mc/q" in series and len(series["mc/q"][1]):
        out["final_q"], out["final_mc_return"] = float(series["mc/q"][1][-1]), float(series["mc/return"][1][-1])
        out["final_q_minus_mc"] = out["final_q"] - out["final_mc_return"]
    dot_frames, dot = series[DOT]
    if len(dot) and "eval_peak_frame" in out:
        out["feature_dot_at_peak"] = _held(dot_frames, dot, out["eval_peak_frame"])
        out["final_feature_dot"] = float(dot[-1])
    ratio = series["diagnostics/q_bound_ratio"][1]
    out["max_q_bound_ratio"] = float(ratio.max()) if len(ratio) else None
    flag_frames, flags = series["diagnostics/divergence"]
    onsets = flag_frames[flags > 0]
    out["guard_onset_frame"] = float(onsets[0]) if len(onsets) else None
    return out


def markdown(summaries: dict[str, dict]) -> str:
    lines = ["| run | eval peak (frame) | final eval | critic loss at peak → end | loss doubles every (frames) | "
             "Q − MC at the end (Q / MC) | φ·φ' at peak → end | max Q / bound | guard onset |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, s in summaries.items():
        peak = f"{s['eval_peak']:.0f} ({s['eval_peak_frame'] / 1000:.0f}k)" if "eval_peak" in s else "—"
        final = f"{s['final_eval']:.0f}" if "final_eval" in s else "—"
        loss = f"{s.get('loss_at_peak', float('nan')):.3g} → {s['final_loss']:.3g}"
        doubling = "does not grow" if math.isinf(s["loss_doubling_frames"]) else f"{s['loss_doubling_frames']:,.0f}"
        gap = (f"{s['final_q_minus_mc']:+.1f} ({s['final_q']:.1f} / {s['final_mc_return']:.1f})"
               if "final_q_minus_mc" in s else "—")
        dot = (f"{s['feature_dot_at_peak']:.3g} → {s['final_feature_dot']:.3g}" if "final_feature_dot" in s
               else "—")
        ratio = "—" if s["max_q_bound_ratio"] is None else f"{s['max_q_bound_ratio']:.2f}"
        onset = "none" if s["guard_onset_frame"] is None else f"{s['guard_onset_frame']:,.0f}"
        lines.append(f"| {name} | {peak} | {final} | {loss} | {doubling} | {gap} | {dot} | {ratio} | {onset} |")
    return "\n".join(lines) + "\n"


def plot(runs: dict[str, dict[str, np.ndarray]], out: Path, title: str = "") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 4, figsize=(19, 7.5), dpi=110)
    panels = [("eval", "eval return", False), (LOSS, "critic loss", True), (Q, "Q (solid) vs MC return (dashed)",
              False), ("alpha/value", "α", True), ("diagnostics/critic_grad_norm", "grad norm: critic (solid), "
              "encoder (dotted)", True), ("diagnostics/q_bound_ratio", "mean Q / (r_max / (1 − γ))", False),
              (DOT, "φ(s,a)·φ(s',a') of Q1's last hidden layer (DR3)", True),
              ("diagnostics/feature_cos", "cos(φ, φ') (solid), cos(z(s), z(s')) (dotted)", False)]
    for i, (name, series) in enumerate(runs.items()):
        color = f"C{i % 10}"
        for ax, (key, label, log) in zip(axes.flat, panels):
            if key == Q and "mc/q" in series:  # the sampled states' Q against their episodes' returns
                ax.plot(*series["mc/q"], color=color, label=name)
                ax.plot(*series["mc/return"], color=color, linestyle="--")
            else:
                ax.plot(*series[key], color=color, label=name)
            if key == "diagnostics/feature_cos":
                ax.plot(*series["diagnostics/z_cos_next"], color=color, linestyle=":")
            if key == "diagnostics/critic_grad_norm":
                ax.plot(*series["diagnostics/encoder_grad_norm"], color=color, linestyle=":")
            ax.set_title(label, fontsize=9)
            if log:
                ax.set_yscale("log")
    for ax in axes.flat:
        ax.set_xlabel("environment frames", fontsize=8)
        ax.grid(alpha=0.3)
    axes.flat[0].legend(fontsize=7)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)


def report(runs: list[Path], names: list[str], out: Path, title: str = "") -> tuple[Path, str]:
    """Write divergence.png / .json / .md into ``out``; returns the png and the table. A run is named
    ``experiment/seedN`` (its config's seed: a ``visrep train`` run dir sits in ``seedN/<time>``, a sweep's
    is ``seedN`` itself), so seeds of one experiment stay apart; a name taken twice gains ``(2)``."""
    from visrep.analysis.curves import seed_label

    data: dict[str, dict[str, np.ndarray]] = {}
    for run, name in zip(runs, names):
        label = seed_label(run, name)
        taken = sum(1 for key in data if key == label or key.startswith(f"{label} ("))
        data[label if not taken else f"{label} ({taken + 1})"] = read_run(run)
    summaries = {name: summarize(series) for name, series in data.items()}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    plot(data, out / "divergence.png", title)
    table = markdown(summaries)
    (out / "divergence.md").write_text(table)
    strict = {name: {k: None if isinstance(v, float) and math.isinf(v) else v for k, v in s.items()}
              for name, s in summaries.items()}  # JSON has no inf: a loss that does not grow is null
    (out / "divergence.json").write_text(json.dumps(strict, indent=2))
    return out / "divergence.png", table


def _column(rows: list[dict[str, str]], key: str) -> tuple[np.ndarray, np.ndarray]:
    kept = [r for r in rows if _finite(r.get(key))]
    return np.array([float(r["frame"]) for r in kept]), np.array([float(r[key]) for r in kept])


def _held(frames: np.ndarray, values: np.ndarray, at: float) -> float:
    """The last value logged at or before frame ``at`` (the first one before any): the step function."""
    return float(_step_at(frames, values, np.array([at]))[0])
