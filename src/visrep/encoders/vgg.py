"""VGG-11 encoder, no torchvision (docs/methods/encoders.md; Simonyan & Zisserman 2015, Table 1 A).

Conv config [64, M, 128, M, 256, 256, M, 512, 512, M, 512, 512, M] of 3x3 pad-1 convs (+ BN if
``batch_norm``) and ReLU; five 2x2 max-pools take 84x84 to a 512x2x2 map. ``pool="avg"``: adaptive
average pool to 1x1 -> trunk 512; ``pool="flatten"``: the 2x2 map flattened -> 2048;
``pool="before_last"``: the fifth max-pool dropped and the 512x5x5 map flattened -> 12,800 (AIC Sec. 4
read literally: "before the last pooling layer the feature map is flattened"; 66,560 at 84x420).
The classifier is dropped; the head is Linear -> 1024 -> LayerNorm (AIC). Module names follow
torchvision's (``features.0.weight`` ...), so a converted state dict loads from a local file.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from torch import Tensor, nn

from visrep.encoders.base import Encoder, kaiming_init_, load_trunk_weights

LAYERS: dict[int, tuple[int | str, ...]] = {
    11: (64, "M", 128, "M", 256, 256, "M", 512, 512, "M", 512, 512, "M"),  # configuration "A"
}


@dataclass(frozen=True)
class VGGConfig:
    name: str = "vgg"
    depth: Literal[11] = 11
    feature_dim: int = 1024  # 0: no head
    layer_norm: bool = True
    tanh: bool = False
    batch_norm: bool = False
    pool: Literal["avg", "flatten", "before_last"] = "avg"
    weights: str = ""  # optional local file (safetensors or torch) with trunk weights
    checkpoint: str = ""  # encoder file from `visrep pretrain` (or its run dir) to load
    freeze: bool = False  # requires_grad False + eval(): the encoder stops learning

    def __post_init__(self) -> None:
        if self.feature_dim < 0:
            raise ValueError(f"encoder.feature_dim={self.feature_dim} must be >= 0")


class VGGTrunk(nn.Module):
    """(B, C, H, W) float in [0, 1] -> (B, 512, 1, 1) (pool="avg"), (B, 512, H/32, W/32) ("flatten")
    or (B, 512, H/16, W/16) ("before_last": the last max-pool is not built, the earlier indices keep
    torchvision's names)."""

    def __init__(self, in_channels: int, depth: int, batch_norm: bool, pool: str):
        super().__init__()
        layers: list[nn.Module] = []
        channels = in_channels
        table = LAYERS[depth][:-1] if pool == "before_last" else LAYERS[depth]  # the table ends in "M"
        for v in table:
            if v == "M":
                layers.append(nn.MaxPool2d(2, stride=2))
                continue
            layers.append(nn.Conv2d(channels, int(v), 3, padding=1))
            if batch_norm:
                layers.append(nn.BatchNorm2d(int(v)))
            layers.append(nn.ReLU(inplace=True))
            channels = int(v)
        self.features = nn.Sequential(*layers)
        self.avgpool: nn.Module = nn.AdaptiveAvgPool2d(1) if pool == "avg" else nn.Identity()

    def forward(self, x: Tensor) -> Tensor:
        return self.avgpool(self.features(x))


class VGGEncoder(Encoder):
    """VGG trunk + head: ``forward(obs uint8 (B, C, H, W)) -> z (B, feature_dim)``."""

    first_conv_key = "features.0.weight"

    def __init__(self, cfg: VGGConfig, obs_shape: tuple):
        assert len(obs_shape) == 3, f"vgg encoder needs (C, H, W) observations, got {obs_shape}"
        trunk = VGGTrunk(obs_shape[0], cfg.depth, cfg.batch_norm, cfg.pool)
        trunk.apply(kaiming_init_)
        super().__init__(obs_shape, trunk, cfg.feature_dim, cfg.layer_norm, cfg.tanh)


def make_vgg(cfg: VGGConfig, obs_shape: tuple) -> VGGEncoder:
    """Build a VGG-11 encoder for ``obs_shape`` (C, H, W); load ``cfg.weights`` if set."""
    encoder = VGGEncoder(cfg, obs_shape)
    if cfg.weights:
        load_trunk_weights(encoder, cfg.weights)
    return encoder
