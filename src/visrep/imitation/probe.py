"""Linear probe: how well frozen features predict the proprioceptive state (docs/methods/imitation_analysis.md).

Beyond the study (issue 13, part 4b): ridge regression from an encoder's features of the train episodes
to their states, scored by the held-out R² of each state dimension on whole held-out episodes
(``Demos.split_episodes``), and their mean — one number that says whether a representation holds the
state before any policy is trained. Features are standardised with the *train* episodes' mean and std
(so ``alpha`` means the same for every encoder); nothing of the held-out episodes enters the fit.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn

from visrep.data.demos import Demos


def ridge_fit(x: Tensor, y: Tensor, alpha: float) -> tuple[Tensor, Tensor]:
    """Closed-form ridge regression with an unpenalised intercept.

    x: (N, F) features; y: (N, D) targets. Returns weights (F, D) and bias (D,) minimising
    ``|x W + b - y|^2 + alpha |W|^2`` (solved on centred data, in float64).
    """
    x, y = x.double(), y.double()
    x_mean, y_mean = x.mean(0), y.mean(0)
    xc, yc = x - x_mean, y - y_mean
    gram = xc.T @ xc + alpha * torch.eye(x.shape[1], dtype=x.dtype)
    weights = torch.linalg.solve(gram, xc.T @ yc)
    return weights, y_mean - x_mean @ weights


def r2_per_dim(y_true: Tensor, y_pred: Tensor) -> Tensor:
    """(N, D) targets and predictions -> (D,) R² = 1 - SS_res / SS_tot, SS_tot about the targets' own mean.

    A constant target dimension (SS_tot = 0) has no R²: NaN."""
    y_true, y_pred = y_true.double(), y_pred.double()
    ss_res = (y_true - y_pred).pow(2).sum(0)
    ss_tot = (y_true - y_true.mean(0)).pow(2).sum(0)
    return torch.where(ss_tot > 0, 1 - ss_res / ss_tot.clamp_min(1e-300), torch.full_like(ss_tot, float("nan")))


def linear_probe(z_train: np.ndarray, s_train: np.ndarray, z_test: np.ndarray, s_test: np.ndarray,
                 alpha: float = 1.0) -> dict:
    """Ridge on (z_train -> s_train), held-out R² on (z_test, s_test).

    z_*: (N, F) features; s_*: (N, D) states. Returns ``{"r2": [D floats or None], "r2_mean": float}``
    (the mean over dimensions that have an R²; None where none has)."""
    z_tr, z_te = torch.as_tensor(z_train).double(), torch.as_tensor(z_test).double()
    mean, std = z_tr.mean(0), z_tr.std(0, unbiased=False).clamp_min(1e-8)  # train statistics only
    weights, bias = ridge_fit((z_tr - mean) / std, torch.as_tensor(s_train), alpha)
    r2 = r2_per_dim(torch.as_tensor(s_test), ((z_te - mean) / std) @ weights + bias)
    defined = r2[~torch.isnan(r2)]
    return {"r2": [None if np.isnan(v) else float(v) for v in r2.tolist()],
            "r2_mean": float(defined.mean()) if len(defined) else None}


def probe_report(encoder: nn.Module, demos: Demos, frame_stack: int, holdout: int = 0, alpha: float = 1.0,
                 device: torch.device | str = "cpu", batch_size: int = 256, cache_dir: str | Path | None = None
                 ) -> dict:
    """The probe of ``encoder`` on ``demos``: features of every step's stacked observation (eval mode, no
    grad), fit on the first episodes, R² on the last ``holdout`` (0: a fifth of them, at least one).

    ``cache_dir`` (not None): the embeddings come through the imitation loop's cache
    (``imitation/embed.cached_embeddings``), so a frozen encoder is embedded once for probe and policy.
    A dataset of one episode cannot be split: the report says so instead (``r2_mean`` None)."""
    from visrep.imitation.embed import cached_embeddings, embed

    episodes = demos.num_episodes
    holdout = holdout or max(1, episodes // 5)
    report = {"alpha": alpha, "episodes": episodes, "holdout_episodes": holdout, "frame_stack": frame_stack}
    if not 0 < holdout < episodes:
        return {**report, "r2": [], "r2_mean": None,
                "skipped": f"cannot hold out {holdout} of {episodes} episodes; record more episodes"}
    if cache_dir is None:
        z = embed(encoder, demos, frame_stack, device, batch_size)
    else:
        z, _ = cached_embeddings(encoder, demos, frame_stack, cache_dir, device, batch_size)
    held = np.isin(demos.episode, np.unique(demos.episode)[-holdout:])  # as Demos.split_episodes
    result = linear_probe(z[~held], demos.states[~held], z[held], demos.states[held], alpha)
    return {**report, **result, "train_steps": int((~held).sum()), "heldout_steps": int(held.sum()),
            "feature_dim": int(z.shape[1])}
