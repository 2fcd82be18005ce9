"""Parts the self-supervised objectives share: their MLP heads and their two view pipelines.

Docs: docs/methods/ssl.md. BYOL, SimCLR and VICReg each own a projector (BYOL also a predictor) on the
encoder's output z (ResNet-18 with ``feature_dim=0``: the 512-d pooled features, as VINN's ResNet with
``fc = Identity``), built here as Linear -> BatchNorm1d -> ReLU -> Linear (byol-pytorch's MLP, VINN's
``simclr_projector`` / ``projector``). The views come from ``visrep.views`` (``vinn_view`` for both
views, or BYOL's asymmetric ``byol_views``), built for the raw observation's size.
"""

from __future__ import annotations

from collections.abc import Sequence

from torch import Tensor, nn

from visrep import views
from visrep.errors import ConfigError

VIEW_SETS = ("vinn", "byol")


def mlp(in_dim: int, hidden_dim: int, out_dim: int, out_bias: bool = True) -> nn.Sequential:
    """Linear(in, hidden) -> BatchNorm1d -> ReLU -> Linear(hidden, out): (B, in) -> (B, out)."""
    return nn.Sequential(nn.Linear(in_dim, hidden_dim), nn.BatchNorm1d(hidden_dim), nn.ReLU(inplace=True),
                         nn.Linear(hidden_dim, out_dim, bias=out_bias))


def check_view_set(name: str, value: str) -> None:
    """Refuse an unknown ``objective.views`` in one line (for the configs' __post_init__)."""
    if value not in VIEW_SETS:
        raise ConfigError(f"objective.views={value!r} for {name}; choose one of: {', '.join(VIEW_SETS)}")


def make_views(which: str, obs_shape: Sequence[int], crop_size: int = 0) -> tuple[views.ViewPipeline,
                                                                                  views.ViewPipeline]:
    """The (first, second) view pipelines: ``vinn`` (the same VINN pipeline twice, independent
    draws) or ``byol`` (Grill et al.'s asymmetric pair), cropping to ``crop_size`` pixels (0: the
    observation's height, 84 for the study's frames)."""
    size = crop_size or int(obs_shape[-2])
    if which == "vinn":
        pipeline = views.vinn_view(size)
        return pipeline, pipeline
    return views.byol_views(size)


class TwoViews(nn.Module):
    """Holds an objective's two pipelines and checks, once, that the encoder reads their shape."""

    def __init__(self, which: str, obs_shape: Sequence[int], crop_size: int, encoder: nn.Module):
        super().__init__()
        if len(obs_shape) != 3:
            raise ConfigError(f"self-supervised objectives need pixel observations (C, H, W), got "
                              f"{tuple(obs_shape)}; use a pixel dataset / env")
        self.first, self.second = make_views(which, obs_shape, crop_size)
        views.check_encoder_accepts(encoder, self.first.output_shape(obs_shape))

    def forward(self, obs: Tensor) -> tuple[Tensor, Tensor]:
        """Raw uint8 (B, C, H, W) -> two float views (B, C, s, s); row i of both from image i."""
        return views.two_views(obs, self.first, self.second)
