"""SAC-AE / DrQ pixel encoder (docs/methods/encoders.md; Yarats et al. 2019, Kostrikov et al. 2020).

``depth`` 3x3 convs with ``channels`` filters, stride ``first_stride`` then ``stride``, an
activation after each; at 9x84x84 with the defaults the trunk is 32x35x35 = 39,200 wide. The head is
Linear(39200, 50) -> LayerNorm -> tanh. The task-adaptation study's appendix also means 4 (SAC-AE's 2 + 2).
``conv4`` (``Conv4Config``) is the AIC study's light "Conv-4" with the head every AIC encoder has:
the map flattened (it has no pooling) -> Linear -> 1024 -> LayerNorm, no tanh (AIC Sec. 4).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from torch import Tensor, nn

from visrep import accel
from visrep.encoders.base import Encoder, delta_orthogonal_init_, load_trunk_weights, normalise_pixels


@dataclass(frozen=True)
class ConvConfig:
    name: str = "conv"
    depth: int = 4  # conv layers: SAC-AE / DrQ 4; the task-adaptation presets 6 (docs/methods/transfer.md)
    channels: int = 32
    kernel: int = 3
    first_stride: int = 2
    stride: int = 1
    feature_dim: int = 50  # 0: no head, z is the flattened trunk
    layer_norm: bool = True
    tanh: bool = True
    activation: Literal["relu", "elu"] = "relu"
    weights: str = ""  # optional local file (safetensors or torch) with trunk weights
    checkpoint: str = ""  # encoder file from `visrep pretrain` (or its run dir) to load
    freeze: bool = False  # requires_grad False + eval(): the encoder stops learning

    def __post_init__(self) -> None:
        for key in ("depth", "channels", "kernel", "first_stride", "stride"):
            if getattr(self, key) < 1:
                raise ValueError(f"encoder.{key}={getattr(self, key)} must be >= 1")
        if self.feature_dim < 0:
            raise ValueError(f"encoder.feature_dim={self.feature_dim} must be >= 0")


@dataclass(frozen=True)
class Conv4Config(ConvConfig):
    """AIC's Conv-4: four 3x3 convs (DrQ geometry) with the AIC head, 1024-d + LayerNorm, no tanh."""

    name: str = "conv4"
    feature_dim: int = 1024
    tanh: bool = False


class ConvTrunk(nn.Module):
    """(B, C, H, W) float in [0, 1] -> (B, channels, H', W') feature map (unpadded convs)."""

    def __init__(self, in_channels: int, depth: int, channels: int, kernel: int, first_stride: int,
                 stride: int, activation: str):
        super().__init__()
        act = {"relu": nn.ReLU, "elu": nn.ELU}[activation]
        layers: list[nn.Module] = []
        for i in range(depth):
            layers.append(nn.Conv2d(in_channels if i == 0 else channels, channels, kernel,
                                    stride=first_stride if i == 0 else stride))
            layers.append(act())
        self.convs = nn.Sequential(*layers)
        self.fuse_relu = activation == "relu"  # conv + ReLU pairs may run as one kernel (visrep.accel)

    def forward(self, x: Tensor) -> Tensor:
        """x: float in [0, 1]."""
        h = accel.conv_relu_stack(self.convs, x) if self.fuse_relu else None
        return self.convs(x) if h is None else h

    def forward_pixels(self, obs: Tensor) -> Tensor:
        """obs: uint8 or float pixel scale [0, 255]. Where the fused kernel applies the 1/255 is folded
        into the first conv's weight (one bf16 cast of the pixels, no scaling pass; integers <= 256 are
        exact in bf16)."""
        h = accel.conv_relu_stack(self.convs, obs, first_scale=1.0 / 255.0) if self.fuse_relu else None
        return self.convs(normalise_pixels(obs)) if h is None else h


class ConvEncoder(Encoder):
    """SAC-AE / DrQ encoder: ``forward(obs uint8 (B, C, H, W)) -> z (B, feature_dim)``."""

    first_conv_key = "convs.0.weight"

    def __init__(self, cfg: ConvConfig, obs_shape: tuple):
        assert len(obs_shape) == 3, f"conv encoder needs (C, H, W) observations, got {obs_shape}"
        trunk = ConvTrunk(obs_shape[0], cfg.depth, cfg.channels, cfg.kernel, cfg.first_stride,
                          cfg.stride, cfg.activation)
        trunk.apply(delta_orthogonal_init_)  # SAC-AE weight_init
        super().__init__(obs_shape, trunk, cfg.feature_dim, cfg.layer_norm, cfg.tanh)


def make_conv(cfg: ConvConfig, obs_shape: tuple) -> ConvEncoder:
    """Build the conv encoder for ``obs_shape`` (C, H, W); load ``cfg.weights`` if set."""
    encoder = ConvEncoder(cfg, obs_shape)
    if cfg.weights:
        load_trunk_weights(encoder, cfg.weights)
    return encoder
