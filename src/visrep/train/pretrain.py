"""``visrep pretrain PRESET [key=value ...]``: train an encoder with an objective on a frame
dataset.

Generic over encoders and objectives (docs/methods/decoupled.md): the encoder gets its own optimizer
(``pretrain.optimizer`` adam | adamw, ``pretrain.lr``, ``pretrain.weight_decay``), the objective steps
its heads with ``make_optimizer``; ``pretrain.schedule`` (constant | cosine, after
``pretrain.warmup_epochs`` of linear warm-up) scales every optimizer's learning rate; each iteration
is one ``objectives.step.objective_step`` on the raw batch (the objective builds its views). Batches are stacks of
``pretrain.stack`` frames spaced ``pretrain.spacing`` apart and their successors ``pretrain.offset``
frames later. Writes into a run dir: ``encoder.safetensors`` (for ``encoder.checkpoint=``),
``train.csv`` (per-epoch means, or means over every ``pretrain.log_every`` steps), ``loss.png``,
``reconstructions.png`` (objectives that reconstruct), ``pretrain.json`` (summary); ``runs/<run_name>/latest``
points at the newest run.
Checkpoints (encoder, objective, optimizers, schedules, RNGs, iteration) every ``pretrain.checkpoint_every_epochs``
epochs, at the end and on SIGINT / SIGTERM; ``visrep pretrain --resume RUN_DIR [pretrain.epochs=N]``
continues (or extends) a run, identically to an uninterrupted one from an epoch-boundary checkpoint."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal


@dataclass(frozen=True)
class PretrainConfig:
    dataset: str = ""  # a `visrep collect` .npz (or the run dir holding dataset.npz)
    epochs: float = 10.0  # passes over the dataset's anchors (study: VAE 2000, InfoMax 5000)
    batch_size: int = 64
    lr: float = 3e-4  # encoder optimizer
    optimizer: Literal["adam", "adamw"] = "adam"  # the encoder's; adamw: decoupled weight decay
    weight_decay: float = 0.0  # encoder only (adam: L2 in the gradient; adamw: decoupled)
    schedule: Literal["constant", "cosine"] = "constant"  # scales every optimizer's lr, per iteration
    warmup_epochs: float = 0.0  # linear warm-up of the lr over these epochs, then the schedule
    grad_clip: float = 0.0  # > 0: clip the global gradient norm of encoder + heads (0: off)
    stack: int = 0  # frames per input; 0: the dataset's frame_stack
    # frames between stacked frames; 0: the dataset's frame_skip (VAE-Frameskip); 1: VAE
    spacing: int = 0
    offset: int = 0  # frames from obs to next_obs; 0: the dataset's frame_skip (one agent step)
    figures: bool = True
    checkpoint_every_epochs: int = 10  # 0: only at the end (and on SIGINT / SIGTERM)
    # gradient steps per train.csv row, each the mean over its steps (the studies' loss curves are per
    # gradient step: imitation Figs. 7-8); 0: one row per epoch
    log_every: int = 0

    def __post_init__(self) -> None:
        if self.checkpoint_every_epochs < 0:
            raise ValueError("pretrain.checkpoint_every_epochs must be >= 0 (0: only at the end)")
        if self.log_every < 0:
            raise ValueError(f"pretrain.log_every={self.log_every}; use a number of gradient steps >= 1, "
                             f"or 0 for one train.csv row per epoch")
        if self.epochs <= 0 or self.batch_size < 2:
            raise ValueError(
                "pretrain.epochs must be > 0 and pretrain.batch_size >= 2 (contrastive negatives)"
            )
        if min(self.stack, self.spacing, self.offset) < 0:
            raise ValueError(
                "pretrain.stack, spacing and offset must be >= 0 (0: from the dataset)"
            )
        if self.optimizer not in ("adam", "adamw") or self.schedule not in ("constant", "cosine"):
            raise ValueError(f"pretrain.optimizer={self.optimizer!r} / pretrain.schedule={self.schedule!r}; "
                             f"choose adam | adamw and constant | cosine")
        if min(self.weight_decay, self.warmup_epochs, self.grad_clip) < 0:
            raise ValueError("pretrain.weight_decay, warmup_epochs and grad_clip must be >= 0 (0: off)")


def dataset_path(spec: str) -> Path:
    """The file (a ``visrep collect`` .npz) or folder (expert demos) that ``pretrain.dataset`` names."""
    if not spec:
        from visrep.config import ConfigError

        raise ConfigError(
            "pretrain.dataset is empty; pass pretrain.dataset=PATH (a `visrep collect` .npz or a "
            "`visrep expert` demos folder)"
        )
    path = Path(spec)
    if is_demos(path) and not (path / "dataset.npz").is_file():
        return path
    return path / "dataset.npz" if path.is_dir() else path


def is_demos(path: Path) -> bool:
    """An expert dataset of ``visrep expert``: a folder with its card (Minari data beside it), or the
    expert's run dir holding ``demos/`` (``data.minari_io``)."""
    from visrep.data.minari_io import CARD

    return path.is_dir() and any((folder / CARD).is_file() for folder in (path, path / "demos"))


def load_dataset(spec: str) -> Any:
    """``pretrain.dataset`` -> ``FrameDataset``: a ``visrep collect`` .npz (or the run dir holding
    ``dataset.npz``), or expert demonstrations (``minari_io.load_demos``: refused in one line when
    malformed) as one frame per step, the card's env frame stack being the dataset's (0 or absent:
    ``Demos.to_frame_dataset``'s default, visrep's pixel stack); ``pretrain.stack`` overrides it."""
    from visrep.data.datasets import FrameDataset

    path = dataset_path(spec)
    if not is_demos(path):
        return FrameDataset.load(path)
    from visrep.data.minari_io import load_demos

    demos = load_demos(path)
    stack = int((demos.meta.get("env") or {}).get("frame_stack") or 0)
    return demos.to_frame_dataset(stack) if stack else demos.to_frame_dataset()


def resolve_geometry(p: PretrainConfig, dataset: Any) -> tuple[int, int, int]:
    """(stack, spacing, offset) with 0 meaning the dataset's own frame_stack / frame_skip."""
    stack = p.stack or int(dataset.meta.get("frame_stack", 1))
    return stack, p.spacing or dataset.frame_skip, p.offset or dataset.frame_skip


class PretrainParts:
    """What a pretraining run's ``Session`` checkpoints as its "agent": the encoder, the objective and
    their optimizers (attributes, so ``optim.optimizers_of`` finds them for a resume's hyper-parameter
    rule). The schedules are loop state (they are re-stretched to the iteration reached on resume)."""

    def __init__(self, encoder: Any, objective: Any, encoder_opt: Any, objective_opt: Any):
        self.encoder, self.objective = encoder, objective
        self.encoder_opt, self.objective_opt = encoder_opt, objective_opt

    @property
    def optimizers(self) -> list:
        return [o for o in (self.encoder_opt, self.objective_opt) if o is not None]

    def state_dict(self) -> dict[str, Any]:
        return {"encoder": self.encoder.state_dict(), "objective": self.objective.state_dict(),
                "optimizers": [o.state_dict() for o in self.optimizers]}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.encoder.load_state_dict(state["encoder"])
        self.objective.load_state_dict(state["objective"])
        for opt, opt_state in zip(self.optimizers, state["optimizers"]):
            opt.load_state_dict(opt_state)  # moments and steps; the config keeps lr / weight decay


def upgrade_checkpoint(state: dict[str, Any]) -> dict[str, Any]:
    """A pretraining checkpoint written before pretraining ran on ``Session`` (encoder, objective and
    optimizers at the top level, counters in iterations, both RNG states under ``rng``) in today's
    layout; today's are returned as they are."""
    if "agent" in state:
        return state
    counters = state["counters"]
    return {**{k: v for k, v in state.items() if k not in ("encoder", "objective", "optimizers", "counters", "rng")},
            "agent": {key: state[key] for key in ("encoder", "objective", "optimizers")},
            "counters": {"frame": int(counters["iteration"]), "step": int(counters["iteration"]),
                         "seconds": float(counters["seconds"])},
            "rng": state["rng"]["global"], "numpy_rng": state["rng"]["numpy"]}


def pretrain(cfg: Any, run_dir: Path, resume: bool = False) -> dict[str, Any]:
    """Train ``cfg.encoder`` with ``cfg.objective`` on ``cfg.pretrain.dataset``; returns a
    summary (``stopped: True`` when a signal ended it early: resume with ``--resume``).

    The run is a ``train.session.Session`` like every loop's (threads, seeds, logger, resume from the
    newest good checkpoint with the logs cut back to it, signals, atomic checkpoints): its frame
    counter counts iterations (train.csv's ``frame`` column and the checkpoint names are iterations)."""
    import numpy as np
    import torch

    from visrep import registry
    from visrep.encoders.pretrained import build_encoder, save_encoder
    from visrep.objectives.step import objective_step
    from visrep.optim import load_schedule, make_optimizer, make_schedule
    from visrep.train.session import Session
    from visrep.utils import generator_state, resolve_device, resolve_precision, set_generator_state

    p = cfg.pretrain
    session = Session(cfg, run_dir, seconds=0.0)  # threads and seeds first, as every loop
    device = resolve_device(cfg.device)
    precision = resolve_precision(cfg.precision, device)
    dataset = load_dataset(p.dataset)
    stack, spacing, offset = resolve_geometry(p, dataset)
    anchors = dataset.anchors(stack, spacing, offset)
    if len(anchors) < p.batch_size:
        session.close()
        raise ValueError(
            f"dataset has {len(anchors)} usable anchors for stack {stack} spacing {spacing} "
            f"offset {offset}, fewer than batch_size {p.batch_size}"
        )
    obs_shape = (stack * dataset.frames.shape[1], *dataset.frames.shape[2:])
    encoder = build_encoder(dataclasses.replace(cfg.encoder, freeze=False), obs_shape).to(device)
    objective = registry.factory("objective", cfg.objective.name)(
        cfg.objective, encoder, obs_shape, tuple(dataset.actions.shape[1:])
    )
    if objective is None:
        session.close()
        raise ValueError("pretraining needs an objective: objective.name=vae | infomax | ...")
    objective = objective.to(device)
    parts = PretrainParts(encoder, objective, make_optimizer(p.optimizer, encoder.parameters(), p.lr, p.weight_decay),
                          objective.make_optimizer())
    optimizers = parts.optimizers
    rng = np.random.default_rng(cfg.seed)
    per_epoch = len(anchors) // p.batch_size
    total = max(1, int(round(p.epochs * per_epoch)))
    warmup = int(round(p.warmup_epochs * per_epoch))
    schedules = [make_schedule(opt, p.schedule, total, warmup) for opt in optimizers]
    sums: dict[str, float] = {}
    row: dict[str, float] = {}
    c = session.counters
    state = session.start(parts, resume, device, instruments=False, upgrade=upgrade_checkpoint)
    if state is not None:
        for schedule, schedule_state in zip(schedules, state.get("schedules") or [None] * len(schedules)):
            # a run extended to more epochs re-stretches its schedule from the iteration reached
            load_schedule(schedule, schedule_state, int(c["frame"]))
        row, sums = state["row"], dict(state["sums"])  # a mid-epoch stop keeps its partial epoch means
        set_generator_state(rng, state["numpy_rng"])
    start, spent = time.time(), float(c["seconds"])

    def save() -> None:
        c["seconds"] = spent + time.time() - start
        session.save(parts, {"schedules": [s.state_dict() for s in schedules], "row": row, "sums": sums,
                             "numpy_rng": generator_state(rng)})

    every = p.checkpoint_every_epochs * per_epoch
    interval = p.log_every or per_epoch  # steps a train.csv row averages over
    bar = session.open_bar("pretrain", total=total, unit="it")
    try:
        with session.stop as stop:  # a signal ends the epoch loop at the next batch; then save()
            while c["frame"] < total and not stop.requested:
                for index in np.array_split(rng.permutation(anchors), per_epoch):
                    it = c["frame"]
                    if it >= total or stop.requested:
                        break
                    if hasattr(objective, "set_epoch"):
                        objective.set_epoch(it / per_epoch)
                    batch = dataset.batch(index[: p.batch_size], stack, spacing, offset).to(device)
                    metrics = objective_step(objective, encoder, batch, optimizers, grad_clip=p.grad_clip,
                                             precision=precision, name="pretrain/loss",
                                             where=f"iteration {it}", run_dir=run_dir)
                    for schedule in schedules:
                        schedule.step()
                    session.add_frames(1)
                    it += 1
                    for key, value in metrics.items():
                        sums[key] = sums.get(key, 0.0) + value
                    if it % interval == 0 or it == total:
                        n = it % interval or interval
                        row = {k: v / n for k, v in sums.items()}
                        session.logger.log(
                            "train", it, {"epoch": it / per_epoch, **row, "seconds": spent + time.time() - start}
                        )
                        bar.set_postfix(loss=f"{row['pretrain/loss']:.4g}")
                        sums = {}
                    if every and it % every == 0 and it < total:
                        save()  # between rows under log_every: the partial sums travel in the checkpoint
        save()  # the end, or the point a signal stopped at
    finally:
        session.close()
    it = c["frame"]
    if it < total:
        print(f"stopped at iteration {it}; continue with: visrep pretrain --resume {run_dir}")
        return {"stopped": True, "iterations": it}
    seconds = spent + time.time() - start
    final = _last_epoch_means(session.logger.read("train"), it, per_epoch) if p.log_every else \
        {k: float(v) for k, v in row.items()}
    summary = {
        "objective": dataclasses.asdict(cfg.objective),
        "dataset": str(dataset_path(p.dataset)),
        "frames": len(dataset),
        "stack": stack,
        "spacing": spacing,
        "offset": offset,
        "iterations": it,
        "epochs": it / per_epoch,
        "seconds": seconds,
        "final": final,
    }
    save_encoder(
        run_dir,
        encoder,
        dataclasses.asdict(cfg.encoder) | {"checkpoint": "", "freeze": False},
        obs_shape,
        extra={"pretrain": summary},
    )
    if p.figures:
        loss_figure(run_dir)
        if hasattr(objective, "reconstruct"):
            sample = dataset.batch(
                anchors[np.linspace(0, len(anchors) - 1, 6).astype(int)], stack, spacing, offset
            )
            with torch.no_grad():
                recon = objective.reconstruct(encoder.eval(), sample.obs.to(device))
            reconstruction_figure(run_dir, sample.obs, recon)
    return summary


def _last_epoch_means(rows: list[dict[str, str]], total: int, per_epoch: int) -> dict[str, float]:
    """``final`` under ``log_every``: each loss column's mean over the last epoch's steps, from the train.csv
    rows that cover them, each weighted by its steps inside that epoch (a row that straddles the epoch's
    start counts for its share), so ``final`` means the same with and without ``log_every``."""
    start, sums, weight, prev = total - per_epoch, {}, 0, 0
    for r in rows:
        frame = int(r["frame"])
        share = min(frame, total) - max(prev, start)
        prev = frame
        if share <= 0:
            continue
        weight += share
        for k, v in r.items():
            if k not in ("frame", "epoch", "seconds") and v != "":
                sums[k] = sums.get(k, 0.0) + share * float(v)
    return {k: v / weight for k, v in sums.items()}


def loss_figure(run_dir: Path) -> Path:
    """``loss.png``: every loss column of ``train.csv`` (a row per epoch, or per ``log_every`` steps) against epochs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from visrep.log import read_csv

    rows = read_csv(run_dir / "train.csv")
    keys = [k for k in rows[0] if k not in ("frame", "epoch", "seconds") and not k.endswith("beta")]
    fig, axes = plt.subplots(1, len(keys), figsize=(3.2 * len(keys), 2.8), squeeze=False)
    epochs = [float(r["epoch"]) for r in rows]
    for ax, key in zip(axes[0], keys):
        ax.plot(epochs, [float(r[key]) if r[key] else float("nan") for r in rows])
        ax.set_title(key, fontsize=9)
        ax.set_xlabel("epoch")
    fig.tight_layout()
    fig.savefig(run_dir / "loss.png", dpi=100)
    plt.close(fig)
    return run_dir / "loss.png"


def reconstruction_figure(run_dir: Path, obs: Any, recon: Any) -> Path:
    """``reconstructions.png``: each stacked frame of a few inputs (top) over its reconstruction
    (bottom)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    obs, recon = obs.float().cpu().numpy() / 255.0, recon.float().cpu().numpy()
    n, c = obs.shape[:2]
    fig, axes = plt.subplots(2 * n, c, figsize=(1.3 * c, 2.6 * n), squeeze=False)
    for i in range(n):
        for j in range(c):
            for row, image in ((2 * i, obs[i, j]), (2 * i + 1, recon[i, j])):
                axes[row, j].imshow(image, cmap="gray", vmin=0, vmax=1)
                axes[row, j].axis("off")
    fig.suptitle(
        "input (odd rows) / reconstruction (even rows), one column per stacked frame", fontsize=8
    )
    fig.tight_layout()
    fig.savefig(run_dir / "reconstructions.png", dpi=80)
    plt.close(fig)
    return run_dir / "reconstructions.png"
