"""AIC topology distillation L_trans (docs/methods/aic_objectives.md; AIC study Eq. 7-11).

The teacher is the momentum adaptor encoder f^m, the student the online encoder f^o. The teacher's
adjacency A^m holds squared L2 distances of its states, the student's A^o squared distances after a
learned linear map W (Eq. 10); both are divided by their mean (Eq. 9) and matched with an eps-hinged
squared error over all N^2 pairs (Eq. 11). The teacher's states are detached here: "the online main
encoder and auxiliary heads are jointly learned with the adaptor frozen" (Sec. 3.3), and f^m's
momentum weights move only by their EMA (Eq. 2). W is this module's parameter; the AIC agent puts it
in the online encoder's step.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from visrep.objectives.aic_functional import topology_loss


class TopologyDistillation(nn.Module):
    """Owns W (dim x dim, no bias, identity at start: the student's similarity begins as the teacher's
    form ||s_i - s_j||^2); ``loss(z_online, z_teacher)`` is Eq. 11."""

    def __init__(self, dim: int, eps: float):
        super().__init__()
        if dim < 1:
            raise ValueError(f"topology distillation dim={dim} must be >= 1 (the encoder's repr_dim)")
        if eps < 0:
            raise ValueError(f"topology distillation eps={eps} must be >= 0 (the loose factor of Eq. 11)")
        self.eps = eps
        self.map = nn.Linear(dim, dim, bias=False)  # phi(s) = W^T s (Eq. 10)
        with torch.no_grad():
            self.map.weight.copy_(torch.eye(dim))

    def loss(self, z_online: Tensor, z_teacher: Tensor) -> tuple[Tensor, dict[str, float]]:
        """z_online: (N, D) f^o's states with grad; z_teacher: (N, D) f^m's states of the same
        observations (detached here). Returns L_trans and ``topology/*`` metrics."""
        assert z_online.shape == z_teacher.shape, (tuple(z_online.shape), tuple(z_teacher.shape))
        with torch.autocast(z_online.device.type, enabled=False):  # distances in fp32 under bf16
            loss, teacher, student = topology_loss(
                z_teacher.detach().float(), self.map(z_online.float()), self.eps
            )
        gap = (teacher - student).abs().mean()
        return loss, {"topology/loss": loss.item(), "topology/gap": gap.item()}
