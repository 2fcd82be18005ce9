"""The decoupling study's 6-conv CarRacing encoder (docs/methods/ppo.md; study appendix "Model
Architecture").

Six ReLU convs: 8 4x4/2, 16 3x3/2, 32 3x3/2, 64 3x3/2, 128 3x3/1, 64 3x3/1. On 4x96x96 the spatial
size goes 96 -> 47 -> 23 -> 11 -> 5 -> 3 -> 1, so the trunk output is the 64-d latent itself (no
head by default): 172,472 parameters on a 4-frame stack."""

from __future__ import annotations

from dataclasses import dataclass

from torch import Tensor, nn

from visrep.encoders.base import Encoder, normalise_pixels

KERNELS = (4, 3, 3, 3, 3, 3)
STRIDES = (2, 2, 2, 2, 1, 1)


@dataclass(frozen=True)
class Conv6Config:
    name: str = "conv6"
    channels: tuple[int, ...] = (8, 16, 32, 64, 128, 64)
    # the study: ReLU after every conv; false gives an unbounded latent (the VAE mean)
    final_relu: bool = True
    feature_dim: int = 0  # 0: z is the flattened trunk (64 at 96x96); >0: Linear -> LayerNorm head
    layer_norm: bool = True
    tanh: bool = False
    local_layer: int = 4  # conv whose feature map InfoMax contrasts locally (1-based; 4: 64x5x5)
    checkpoint: str = ""  # encoder file from `visrep pretrain` (or its run dir) to load
    freeze: bool = False  # requires_grad False + eval(): agents then store features, not frames

    def __post_init__(self) -> None:
        if len(self.channels) != len(KERNELS):
            raise ValueError(
                f"encoder.channels needs {len(KERNELS)} values, got {list(self.channels)}"
            )
        if not 1 <= self.local_layer <= len(KERNELS):
            raise ValueError(f"encoder.local_layer={self.local_layer} must be in 1..{len(KERNELS)}")
        if self.feature_dim < 0:
            raise ValueError(f"encoder.feature_dim={self.feature_dim} must be >= 0")


class Conv6Trunk(nn.Module):
    """(B, C, 96, 96) float in [0, 1] -> (B, 64, 1, 1); ``layers`` is indexable for local
    features."""

    def __init__(self, in_channels: int, channels: tuple[int, ...], final_relu: bool):
        super().__init__()
        blocks = []
        widths = (in_channels, *channels)
        for i, (kernel, stride) in enumerate(zip(KERNELS, STRIDES)):
            block: list[nn.Module] = [nn.Conv2d(widths[i], widths[i + 1], kernel, stride=stride)]
            if i < len(KERNELS) - 1 or final_relu:
                block.append(nn.ReLU())
            blocks.append(nn.Sequential(*block))
        self.layers = nn.ModuleList(blocks)
        # xavier-uniform convs with a small positive bias, as the study's public PPO baseline
        for module in self.modules():
            if isinstance(module, nn.Conv2d):
                nn.init.xavier_uniform_(module.weight, gain=nn.init.calculate_gain("relu"))
                nn.init.constant_(module.bias, 0.1)

    def forward(self, x: Tensor, upto: int | None = None) -> Tensor:
        for layer in self.layers[:upto]:
            x = layer(x)
        return x


class Conv6Encoder(Encoder):
    """``forward(obs uint8 (B, C, 96, 96)) -> z (B, 64)``; ``feature_map`` gives local features."""

    first_conv_key = "layers.0.0.weight"

    def __init__(self, cfg: Conv6Config, obs_shape: tuple):
        assert len(obs_shape) == 3, f"conv6 needs (C, H, W) observations, got {obs_shape}"
        trunk = Conv6Trunk(obs_shape[0], tuple(cfg.channels), cfg.final_relu)
        super().__init__(obs_shape, trunk, cfg.feature_dim, cfg.layer_norm, cfg.tanh)
        self.local_layer = cfg.local_layer

    def feature_map(self, obs: Tensor) -> Tensor:
        """obs (B, C, H, W) -> local features (B, C_l, H_l, W_l) after conv ``local_layer``.

        ST-DIM contrasts these per spatial location (Anand et al. 2019, Sec. 3).
        """
        return self.trunk(normalise_pixels(obs), upto=self.local_layer)


def make_conv6(cfg: Conv6Config, obs_shape: tuple) -> Conv6Encoder:
    """Build the 6-conv encoder; ``cfg.checkpoint`` / ``cfg.freeze`` are applied by
    ``visrep.encoders.pretrained.build_encoder`` (the generic path for every encoder)."""
    return Conv6Encoder(cfg, obs_shape)
