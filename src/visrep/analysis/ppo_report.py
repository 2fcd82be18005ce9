"""Decoupling-study reports for PPO runs (docs/methods/decoupled.md, "Reports").

- ``parameter_table``: total vs trainable parameters per part (the study's "88% fewer" claim).
- ``memory_table``: measured rollout bytes storing frames vs frozen features (the study's Sec. 2.1).
- the best-agent tables (``study_tables``): each run's ``best.pt`` (``train/best.evaluate_best``) over
  100 consecutive episodes without exploration noise on the raw env reward (the study's Tables 1-2).

``assemble`` puts them together from rebuilt runs and evaluated best agents; the rebuilding and the
evaluation are ``train/best.py`` (``visrep report RUN_DIRS --best-agent 100``, or
``python -m visrep.train.best RUN_DIR [RUN_DIR ...] [--episodes 100] [--json]``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from visrep.data.rollout import RolloutBuffer

# The decoupled study (CarRacing-v0, its tuned setting of Sec. 5.2). Table 2: the best agent of Table 1
# over 100 consecutive trials, beside the leaderboard's external baselines, in the report's order.
STUDY_TABLE2 = {
    "World Models (Ha and Schmidhuber 2018)": "906 ± 21",
    "Raw-Pixel": "904 ± 22",
    "VAE-Frameskip": "786 ± 169",
    "InfoMax-Action-FS1": "762 ± 103",
    "A3C (Jang et al. 2017)": "652 ± 10",
    "InfoMax-Action": "646 ± 164",
    "DQN (Prieur 2017)": "343 ± 18",
    "Random-CNN": "72 ± 38",
}
# Table 1: each seed's best agent over 100 trials; "Total" pools the six seeds' trials.
STUDY_TABLE1_TOTAL = {"Raw-Pixel": "895 ± 46", "VAE-Frameskip": "704 ± 218", "InfoMax-Action": "355 ± 274",
                      "InfoMax-Action-FS1": "429 ± 306", "Random-CNN": "4 ± 65"}


def pooled(rows: list[dict[str, Any]]) -> tuple[float, float]:
    """Mean and std over all trials of several runs' best agents, from each run's mean, std (population)
    and episode count, as Table 1's Total row pools its six seeds."""
    n = sum(r["episodes"] for r in rows)
    mean = sum(r["return_mean"] * r["episodes"] for r in rows) / n
    second = sum((r["return_std"] ** 2 + r["return_mean"] ** 2) * r["episodes"] for r in rows) / n
    return mean, max(second - mean * mean, 0.0) ** 0.5


def study_tables(best_agents: list[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    """Table 1 (each seed's best agent, then a Total per run name pooling its seeds) and Table 2 (the best
    seed's agent per run name): the report's two views of the same 100-trial evaluations."""
    by_name: dict[str, list[dict[str, Any]]] = {}
    for row in best_agents:
        by_name.setdefault(row["run_name"], []).append(row)
    table1, table2 = [], []
    for name, rows in by_name.items():
        for row in rows:
            table1.append({"run_name": name, "seed": row.get("seed"), "return_mean": row["return_mean"],
                           "return_std": row["return_std"]})
        mean, std = pooled(rows)
        table1.append({"run_name": name, "seed": "Total", "return_mean": mean, "return_std": std})
        best = max(rows, key=lambda r: r["return_mean"])
        table2.append({"run_name": name, "seed": best.get("seed"), "return_mean": best["return_mean"],
                       "return_std": best["return_std"]})
    return {"table1": table1, "table2": sorted(table2, key=lambda r: -r["return_mean"])}


def parameter_table(agent: Any) -> dict[str, dict[str, int]]:
    """Per part and in total: parameters and the ones the RL update trains (requires_grad)."""
    rows = {}
    for name, module in agent.parts().items():
        params = list(module.parameters())
        rows[name] = {
            "total": sum(p.numel() for p in params),
            "trainable": sum(p.numel() for p in params if p.requires_grad),
        }
    rows["all"] = {k: sum(r[k] for r in rows.values()) for k in ("total", "trainable")}
    rows["all"]["frozen_fraction"] = 1.0 - rows["all"]["trainable"] / max(1, rows["all"]["total"])
    return rows


def memory_table(obs_shape: tuple, repr_dim: int, rollout_steps: int, action_shape: tuple) -> dict:
    """Measured bytes of a full rollout buffer storing uint8 frames vs float32 features."""
    frames = RolloutBuffer(rollout_steps, obs_shape, np.uint8, action_shape, np.float32)
    features = RolloutBuffer(rollout_steps, (repr_dim,), np.float32, action_shape, np.float32)
    return {
        "rollout_steps": rollout_steps,
        "frames_bytes": frames.nbytes,
        "features_bytes": features.nbytes,
        "frames_obs_bytes": frames.obs_nbytes,
        "features_obs_bytes": features.obs_nbytes,
        "ratio": frames.nbytes / features.nbytes,
    }


def markdown(result: dict[str, Any]) -> str:
    lines = ["| run | total params | trainable | frozen |", "|---|---|---|---|"]
    for name, rows in result["parameters"].items():
        a = rows["all"]
        lines.append(
            f"| {name} | {a['total']:,} | {a['trainable']:,} | {100 * a['frozen_fraction']:.1f}% |"
        )
    lines += [
        "",
        "| run | rollout steps | frames (bytes) | features (bytes) | ratio |",
        "|---|---|---|---|---|",
    ]
    for name, m in result["memory"].items():
        lines.append(
            f"| {name} | {m['rollout_steps']} | {m['frames_bytes']:,} | {m['features_bytes']:,} "
            f"| {m['ratio']:.0f}x |"
        )
    if result["best_agents"]:
        lines += [
            "",
            "| run | best at frame | episodes | return (mean ± std) |",
            "|---|---|---|---|",
        ]
        for r in result["best_agents"]:
            lines.append(
                f"| {r['run_name']} ({Path(r['run_dir']).name}) | {r['best_frame']} | "
                f"{r['episodes']} | "
                f"{r['return_mean']:.0f} ± {r['return_std']:.0f} |"
            )
        tables = result if result.get("table1") else study_tables(result["best_agents"])
        lines += ["", "Table 1 view: each seed's best agent over the episodes above, then the seeds' trials pooled "
                  "(Total), beside the study's Total row (CarRacing-v0, 6 seeds; not interchangeable with v3)",
                  "", "| run | seed | return (mean ± std) | study Total |", "|---|---|---|---|"]
        for r in tables["table1"]:
            study = STUDY_TABLE1_TOTAL.get(r["run_name"], "") if r["seed"] == "Total" else ""
            score = f"{r['return_mean']:.0f} ± {r['return_std']:.0f}"
            lines.append(f"| {r['run_name']} | {r['seed']} | {score} | {study} |")
        lines += ["", "Table 2 view: the best seed's agent per run, beside the study's Table 2 (all its rows, the "
                  "external baselines included)", "", "| agent | return (mean ± std) |", "|---|---|"]
        lines += [f"| {r['run_name']} (visrep, seed {r['seed']}) | {r['return_mean']:.0f} ± {r['return_std']:.0f} |"
                  for r in tables["table2"]]
        lines += [f"| {name} (study) | {score} |" for name, score in STUDY_TABLE2.items()]
    return "\n".join(lines)


def assemble(rebuilt: list[tuple[Any, Any]], best_agents: list[dict[str, Any]]) -> dict[str, Any]:
    """Parameters and memory (once per run name) of the rebuilt ``(config, agent)`` pairs, and the
    best-agent table with its study views when ``best_agents`` has rows."""
    out: dict[str, Any] = {"parameters": {}, "memory": {}, "best_agents": list(best_agents)}
    for cfg, agent in rebuilt:
        out["parameters"].setdefault(cfg.run_name, parameter_table(agent))
        out["memory"].setdefault(cfg.run_name, memory_table(
            tuple(agent.encoder.obs_shape), int(agent.encoder.repr_dim), cfg.agent.rollout_steps, agent.action_shape))
    if best_agents:
        out.update(study_tables(out["best_agents"]))
    return out
