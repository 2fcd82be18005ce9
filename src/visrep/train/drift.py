"""Feature drift across a representation stage (AIC issue 29, item 4): how far the states the policy
reads move while its heads stay as the last policy stage left them.

A fixed probe batch is encoded at the start of each representation stage and again after each epoch;
``drift_columns`` compares the two: linear CKA of the features (Kornblith et al. 2019, Eq. 5: 1 for a
rotation or rescaling, near 0 for unrelated features), their relative change in norm, and how the
policy's greedy actions on the probe changed (discrete: the fraction that agree; continuous: the RMS of
the change of the deterministic action). The loop writes them to epochs.csv.
"""

from __future__ import annotations

from torch import Tensor


def linear_cka(x: Tensor, y: Tensor) -> float:
    """Linear CKA of two feature matrices of the same N rows (N, D1), (N, D2):
    ||Y_c^T X_c||_F^2 / (||X_c^T X_c||_F ||Y_c^T Y_c||_F), with column-centred X_c, Y_c. In [0, 1]."""
    x = x.double() - x.double().mean(0, keepdim=True)
    y = y.double() - y.double().mean(0, keepdim=True)
    denominator = (x.T @ x).norm() * (y.T @ y).norm()
    if denominator == 0:
        return float("nan")
    return float((y.T @ x).norm() ** 2 / denominator)


def drift_columns(before: tuple[Tensor, Tensor], after: tuple[Tensor, Tensor]) -> dict[str, float]:
    """(features, greedy actions) at the stage start and now -> the drift/* columns."""
    (z0, a0), (z1, a1) = before, after
    columns = {"drift/cka": linear_cka(z0, z1),
               "drift/feature_change": float((z1 - z0).norm() / z0.norm().clamp_min(1e-12))}
    if a0.dtype.is_floating_point:
        columns["drift/action_rms"] = float((a1 - a0).pow(2).mean().sqrt())
    else:
        columns["drift/action_agreement"] = float((a1 == a0).double().mean())
    return columns
