"""ResNet-18/34 encoders, no torchvision (docs/methods/encoders.md; He et al. 2016, Table 1).

BasicBlock ResNet with the standard stem (7x7/2 conv, BN, ReLU, 3x3/2 max-pool), taking stacked
frames (in_channels = obs_shape[0]). ``pool="avg"``: global average pool -> trunk 8 * width (512);
``pool="flatten"``: the last feature map flattened (AIC Sec. 4: "before the last pooling layer, the
feature map is flattened"), 512x3x3 = 4608 at 84x84 (512x3x14 = 21,504 at 84x420); ``pool="before_last"``
is the same (the global average pool is the ResNet's last pooling layer), the name the AIC presets use
for every encoder. Head: Linear -> 1024 -> LayerNorm (AIC).
Module names follow torchvision's (``conv1``, ``bn1``, ``layer1.0.conv1`` ...), so a converted
ImageNet state dict loads from a local file (``weights``); its RGB stem is inflated to the stack.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from torch import Tensor, nn

from visrep.encoders.base import Encoder, kaiming_init_, load_trunk_weights

BLOCKS = {18: (2, 2, 2, 2), 34: (3, 4, 6, 3)}  # BasicBlocks per stage (He et al. 2016, Table 1)


@dataclass(frozen=True)
class ResNetConfig:
    name: str = "resnet"
    depth: Literal[18, 34] = 18
    width: int = 64  # channels of the stem and first stage; stages use width * (1, 2, 4, 8)
    feature_dim: int = 1024  # 0: no head
    layer_norm: bool = True
    tanh: bool = False
    pool: Literal["avg", "flatten", "before_last"] = "avg"  # before_last == flatten here
    weights: str = ""  # optional local file (safetensors or torch) with trunk weights
    checkpoint: str = ""  # encoder file from `visrep pretrain` (or its run dir) to load
    freeze: bool = False  # requires_grad False + eval(): the encoder stops learning

    def __post_init__(self) -> None:
        if self.width < 1 or self.feature_dim < 0:
            raise ValueError(f"encoder.width={self.width} must be >= 1, feature_dim >= 0")


def conv3x3(in_channels: int, out_channels: int, stride: int = 1) -> nn.Conv2d:
    return nn.Conv2d(in_channels, out_channels, 3, stride=stride, padding=1, bias=False)


class BasicBlock(nn.Module):
    """Two 3x3 conv-BN layers plus the (projected when shapes change) shortcut, then ReLU."""

    def __init__(self, in_channels: int, out_channels: int, stride: int):
        super().__init__()
        self.conv1 = conv3x3(in_channels, out_channels, stride)
        self.bn1 = nn.BatchNorm2d(out_channels)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = conv3x3(out_channels, out_channels)
        self.bn2 = nn.BatchNorm2d(out_channels)
        self.downsample: nn.Module = nn.Identity()
        if stride != 1 or in_channels != out_channels:
            # projection shortcut, option B of He et al. 2016 Sec. 3.3
            self.downsample = nn.Sequential(
                nn.Conv2d(in_channels, out_channels, 1, stride=stride, bias=False),
                nn.BatchNorm2d(out_channels),
            )

    def forward(self, x: Tensor) -> Tensor:
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + self.downsample(x))


class ResNetTrunk(nn.Module):
    """(B, C, H, W) float in [0, 1] -> (B, 8w, 1, 1) (pool="avg") or (B, 8w, H/32, W/32)."""

    def __init__(self, in_channels: int, depth: int, width: int, pool: str):
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, width, 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, stride=2, padding=1)
        channels = width
        for stage, blocks in enumerate(BLOCKS[depth]):
            out_channels = width * 2**stage
            stride = 1 if stage == 0 else 2
            layer = [BasicBlock(channels if i == 0 else out_channels, out_channels,
                                stride if i == 0 else 1) for i in range(blocks)]
            setattr(self, f"layer{stage + 1}", nn.Sequential(*layer))
            channels = out_channels
        self.avgpool: nn.Module = nn.AdaptiveAvgPool2d(1) if pool == "avg" else nn.Identity()

    def forward(self, x: Tensor) -> Tensor:
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))
        return self.avgpool(x)


class ResNetEncoder(Encoder):
    """ResNet trunk + head: ``forward(obs uint8 (B, C, H, W)) -> z (B, feature_dim)``."""

    first_conv_key = "conv1.weight"

    def __init__(self, cfg: ResNetConfig, obs_shape: tuple):
        assert len(obs_shape) == 3, f"resnet encoder needs (C, H, W) observations, got {obs_shape}"
        trunk = ResNetTrunk(obs_shape[0], cfg.depth, cfg.width, cfg.pool)
        trunk.apply(kaiming_init_)
        super().__init__(obs_shape, trunk, cfg.feature_dim, cfg.layer_norm, cfg.tanh)


def make_resnet(cfg: ResNetConfig, obs_shape: tuple) -> ResNetEncoder:
    """Build a ResNet-18/34 encoder for ``obs_shape`` (C, H, W); load ``cfg.weights`` if set."""
    encoder = ResNetEncoder(cfg, obs_shape)
    if cfg.weights:
        load_trunk_weights(encoder, cfg.weights)
    return encoder
