"""AIC's momentum adaptor encoder f^m (docs/methods/aic.md; AIC Sec. 3.2, Eq. 1-2).

f^m is a momentum copy theta^m of the online encoder f^o in which every 3x3 conv gets a parallel 1x1
conv adaptor beta_l: x_{l+1} = theta^m_l * x_l + beta_l * x_l (Eq. 1). The copy keeps f^o's exact
architecture and state-dict keys (each 3x3 conv is swapped for an ``AdaptedConv2d`` holding the same
parameters), so Eq. 2 is one ``visrep.ops.soft_update_`` of the copy towards f^o and a loaded encoder
part syncs into it (``target_networks``). The adaptors are registered beside it (``adaptors``). They
start at zero, so f^m equals its momentum copy at the start (the paper states no initialisation; zero
is the adapter convention that leaves the copied network's function intact). Only the adaptors take
gradients: theta^m moves by EMA alone. The fused conv + ReLU kernel reads a conv's weight directly and
would skip the adaptor, so the copy's trunk runs its eager path (``fuse_relu`` off).
"""

from __future__ import annotations

import copy
from typing import Literal

import torch
from torch import Tensor, nn
from torch.nn import functional

from visrep.ops import soft_update_

Convention = Literal["printed", "usual"]


def momentum_source_weight(tau: float, convention: Convention) -> float:
    """The weight of the *online* weights theta^o in one Eq. 2 step, i.e. ``soft_update_``'s tau.

    printed: theta^m <- tau theta^m + (1 - tau) theta^o, as Eq. 2 is printed (tau = 0.05 keeps 5 % of
    the old momentum weights per step) -> source weight 1 - tau. usual: theta^m <- (1 - tau) theta^m +
    tau theta^o, the MoCo / BYOL / CURL reading of a "momentum factor" of 0.05 -> source weight tau.
    """
    if not 0.0 <= tau <= 1.0:
        raise ValueError(f"momentum tau={tau} must lie in [0, 1]")
    if convention == "printed":
        return 1.0 - tau
    if convention == "usual":
        return tau
    raise ValueError(f"momentum_convention={convention!r}; choose printed or usual")


class _Held:
    """Holds a module without registering it (the adaptor is registered once, in ``adaptors``), so the
    adapted conv keeps exactly the parameters and state-dict keys of the conv it replaces. Plain
    attributes: ``copy.deepcopy`` of the encoder maps it to the same copied adaptor (one memo)."""

    def __init__(self, module: nn.Module):
        self.module = module


class AdaptedConv2d(nn.Conv2d):
    """A 3x3 ``nn.Conv2d`` (same parameters, same keys) computing theta * x + beta * x (Eq. 1), with
    beta a bias-free 1x1 conv at the conv's stride reading the input on the conv's output grid.

    With a graph to build for beta, the two convs run side by side (beta's weight gradient is a 1x1
    one). Without one (target, teacher and acting passes) beta is folded into the centre tap: one
    conv with theta + pad(beta), the same sum by linearity, no second pass over x. An unpadded conv's
    centre tap reads the input offset by one pixel, which is the crop the side-by-side form applies.
    """

    def attach(self, adaptor: nn.Conv2d) -> AdaptedConv2d:
        assert self.kernel_size == (3, 3) and self.dilation == (1, 1) and self.groups == 1, self
        assert self.padding in ((0, 0), (1, 1)), f"adaptors take 3x3 convs with padding 0 or 1, got {self.padding}"
        self.held = _Held(adaptor)
        self.crop = 1 - int(self.padding[0])
        return self

    def forward(self, x: Tensor) -> Tensor:
        beta = self.held.module.weight
        if torch.is_grad_enabled() and beta.requires_grad:
            out = self._conv_forward(x, self.weight, self.bias)
            window = x[..., self.crop:-self.crop, self.crop:-self.crop] if self.crop else x
            return out + functional.conv2d(window, beta, None, self.stride)
        return self._conv_forward(x, self.weight + functional.pad(beta, (1, 1, 1, 1)), self.bias)


def adaptable_convs(module: nn.Module) -> list[tuple[str, nn.Conv2d]]:
    """The 3x3 convs of ``module`` (named, in module order) that Eq. 1 pairs with an adaptor; 1x1
    downsample shortcuts and a ResNet's 7x7 stem are not 3x3 and get none."""
    return [(name, m) for name, m in module.named_modules()
            if isinstance(m, nn.Conv2d) and tuple(m.kernel_size) == (3, 3)]


class MomentumAdaptorEncoder(nn.Module):
    """f^m(obs; theta^m, beta) -> s^m (B, repr_dim): the momentum copy with 1x1 adaptors (Eq. 1).

    Attributes: ``momentum`` (theta^m, f^o's architecture, no gradients), ``adaptors`` (beta, one
    zero-initialised bias-free 1x1 conv per 3x3 conv, in module order), ``adaptor_names`` (the conv
    each adaptor sits beside), ``repr_dim``. ``forward`` and ``encode_trunk`` follow the Encoder contract.
    The copy runs in eval mode (BatchNorm on the running statistics copied from f^o by each EMA step).
    """

    def __init__(self, online: nn.Module):
        super().__init__()
        self.momentum = copy.deepcopy(online).requires_grad_(False).eval()
        for module in self.momentum.modules():
            if hasattr(module, "fuse_relu"):
                module.fuse_relu = False  # the fused kernel would skip the adaptors
        convs = adaptable_convs(self.momentum)
        if not convs:
            raise ValueError(f"{type(online).__name__} has no 3x3 conv to attach an adaptor to (AIC Eq. 1)")
        self.adaptor_names = [name for name, _ in convs]
        self.adaptors = nn.ModuleList()
        for name, conv in convs:
            adaptor = nn.Conv2d(conv.in_channels, conv.out_channels, 1, stride=conv.stride, bias=False,
                                device=conv.weight.device)
            nn.init.zeros_(adaptor.weight)  # f^m starts as the momentum copy itself
            self.adaptors.append(adaptor)
            adapted = AdaptedConv2d(conv.in_channels, conv.out_channels, 3, conv.stride, conv.padding,
                                    bias=conv.bias is not None, device=conv.weight.device).attach(adaptor)
            adapted.load_state_dict(conv.state_dict())
            parent, _, child = name.rpartition(".")
            setattr(self.momentum.get_submodule(parent) if parent else self.momentum, child, adapted)
        self.momentum.requires_grad_(False).eval()
        self.repr_dim = int(online.repr_dim)

    def train(self, mode: bool = True) -> MomentumAdaptorEncoder:
        super().train(mode)
        self.momentum.eval()  # always: its statistics are f^o's, copied by the EMA
        return self

    def encode_trunk(self, obs: Tensor) -> Tensor:
        return self.momentum.encode_trunk(obs)

    def forward(self, obs: Tensor) -> Tensor:
        """obs (B, *obs_shape) uint8 or pixel-scale float -> s^m (B, repr_dim)."""
        return self.momentum(obs)

    @torch.no_grad()
    def update_momentum(self, online: nn.Module, tau: float, convention: Convention) -> float:
        """One Eq. 2 step of theta^m towards ``online``'s weights (buffers copied); returns the weight
        the online weights got (``momentum_source_weight``)."""
        weight = momentum_source_weight(tau, convention)
        soft_update_(self.momentum, online, weight)
        return weight
